//! One safety-core cycle from its inputs as they were received: the E2E check of each detection
//! message, the assembly of the machine-state CAN frames, the core's step, and the journal of
//! what was read at which clock reading ([`CycleInputs`], published in every status). The
//! process shell feeds it from iceoryx2 and the bus; the `replay` tool feeds it the recorded
//! messages and frames at the journal's clock readings. It is the same code either way, so a
//! replay reproduces the output bit for bit (copper-rs's determinism contract).
//!
//! Nothing here reads a clock or allocates: every time is passed in.

use crate::j1939_side::{J1939Outcome, J1939Side};
use crate::{CoreConfig, Decision, InputError, ListOutcome, SafetyCore};
use ipc_schema::can::{self, RawFrame};
use ipc_schema::convert::{MachineFrameError, MachineStateDecoder};
use ipc_schema::e2e::{E2eChecker, Rejection, SourceCheckers};
use ipc_schema::msg::{CanRead, CycleInputs, DetectionList, DetectionTake, SafetyStatus};
use machine_model::config::MachineConfig;
use machine_model::kinematics::{Kinematics, KinematicsError};

/// Whether the safety core reads `f` on `machine`'s bus (the process's bus filters, as the
/// replay applies them to a recording): on the native profile the four machine-state ids; on
/// the J1939 one the machine state's, the reply's and the lever's groups from the ECU's
/// address, and every node's address claims and requests.
pub fn is_input_frame(machine: &MachineConfig, f: &RawFrame) -> bool {
    use ipc_schema::j1939::id::{J1939Id, ADDRESS_CLAIMED, REQUEST};
    match machine.can.profile {
        machine_model::bus::CanProfile::Native => can::id::is_machine_state(f.id),
        machine_model::bus::CanProfile::J1939 => {
            let j = &machine.can.j1939;
            let Ok(id) = J1939Id::of(f) else {
                return false;
            };
            let from_ecu = id.source == j.ecu_address;
            match id.pgn {
                ADDRESS_CLAIMED | REQUEST => true,
                p if p == j.reply_pgn || p == j.lever_pgn => from_ecu,
                p => from_ecu && j.machine_state_pgns.contains(&p),
            }
        }
    }
}

/// Machine-state frames per id that may be missing before a counter jump is an error.
pub const MACHINE_FRAMES_MAX_LOST: u8 = 2;

/// What became of one detection message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DetectionOutcome {
    /// Passed E2E and validation; tracked.
    Tracked(ListOutcome),
    /// The core refused it (validation again, or out of order).
    Refused(InputError),
    /// Its E2E check or validation refused it (a DETECTIONS_E2E or INPUT_INVALID fault).
    Rejected(Rejection),
}

/// What became of one CAN frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrameOutcome {
    /// Not a machine-state frame, or one of a cycle not yet complete.
    Pending,
    /// It completed a machine state, which the core took.
    MachineState,
    /// It completed a machine state, which the core refused.
    Refused(InputError),
    /// The frame was refused (counter, CRC, range): a fault.
    Rejected(MachineFrameError),
    /// The J1939 profile's reply, lever or network management (or their refusal).
    J1939(J1939Outcome),
}

/// The core with its input side: decoder, E2E checkers and the journal of the cycle.
#[derive(Debug, Clone)]
pub struct SafetyCycle {
    core: SafetyCore,
    decoder: MachineStateDecoder,
    detection_checks: SourceCheckers,
    /// Being written: the inputs since the last step.
    journal: CycleInputs,
    /// The inputs of the last step (what its status reports).
    stepped: CycleInputs,
    /// The open CAN read: its clock reading and its journal slot (None: the journal was full).
    can_read_ns: u64,
    can_read_slot: Option<usize>,
    /// The last tracked detection list: its time of validity and when it was read.
    last_detections: (u64, u64),
    /// The J1939 profile's node, reply, lever and outputs (None: the native profile).
    j1939: Option<J1939Side>,
}

impl SafetyCycle {
    /// A cycle for `machine` in its initial state (BRAKE until both inputs are fresh).
    pub fn new(machine: MachineConfig, cfg: CoreConfig) -> Result<Self, KinematicsError> {
        let kin = Kinematics::new(&machine)?;
        Ok(Self {
            core: SafetyCore::new(cfg, kin),
            decoder: MachineStateDecoder::new(machine, MACHINE_FRAMES_MAX_LOST),
            detection_checks: SourceCheckers::new(E2eChecker::new(
                ipc_schema::msg::DETECTIONS_MAX_LOST,
                cfg.monitor.detections_max_age_ns,
            )),
            journal: empty_journal(),
            stepped: empty_journal(),
            can_read_ns: 0,
            can_read_slot: None,
            last_detections: (0, 0),
            j1939: match machine.can.profile {
                machine_model::bus::CanProfile::Native => None,
                machine_model::bus::CanProfile::J1939 => Some(J1939Side::new(&machine.can.j1939)),
            },
        })
    }

    /// The J1939 side (None on the native profile).
    pub fn j1939(&self) -> Option<&J1939Side> {
        self.j1939.as_ref()
    }

    /// The next network-management frame (address claim, answer) the shell must send.
    pub fn take_network_frame(&mut self) -> Option<RawFrame> {
        self.j1939.as_mut()?.take_pending()
    }

    /// The core (read-only).
    pub fn core(&self) -> &SafetyCore {
        &self.core
    }

    /// The shell is about to take detections: CAN reads journalled so far came before them.
    pub fn begin_detections(&mut self) {
        self.journal.can_reads_before_detections = self.journal.can_read_count;
    }

    /// A detection message taken from the subscriber, judged at `read_ns` (the clock read just
    /// after the take).
    pub fn on_detections(&mut self, msg: &DetectionList, read_ns: u64) -> DetectionOutcome {
        let n = self.journal.detection_take_count as usize;
        match self.journal.detection_takes.get_mut(n) {
            Some(slot) => {
                *slot = DetectionTake {
                    sequence: msg.header.sequence,
                    read_ns,
                };
                self.journal.detection_take_count =
                    self.journal.detection_take_count.saturating_add(1);
            }
            None => self.journal.journal_overflow = 1,
        }
        let verdicts = self.detection_checks.classify(msg, read_ns);
        match verdicts.usable() {
            Ok(()) => match self.core.on_detections(msg) {
                Ok(o) => {
                    self.last_detections = (msg.header.time_of_validity_ns, read_ns);
                    DetectionOutcome::Tracked(o)
                }
                Err(e) => DetectionOutcome::Refused(e),
            },
            Err(r) => {
                match r {
                    Rejection::E2e(_) => self.core.monitor_mut().detections_e2e_failed(read_ns),
                    Rejection::Invalid(_) => self.core.monitor_mut().input_invalid(read_ns),
                }
                DetectionOutcome::Rejected(r)
            }
        }
    }

    /// Taking a detection message failed at `read_ns` (nothing was taken): a DETECTIONS_E2E
    /// fault.
    pub fn on_detections_receive_error(&mut self, read_ns: u64) {
        self.journal.detections_receive_error = 1;
        self.journal.detections_error_read_ns = read_ns;
        self.core.monitor_mut().detections_e2e_failed(read_ns);
    }

    /// A read of the CAN bus starts; its frames are stamped `read_ns`.
    pub fn begin_can_read(&mut self, read_ns: u64) {
        self.can_read_ns = read_ns;
        let n = self.journal.can_read_count as usize;
        self.can_read_slot = match self.journal.can_reads.get_mut(n) {
            Some(slot) => {
                *slot = CanRead {
                    read_ns,
                    ..CanRead::default()
                };
                self.journal.can_read_count = self.journal.can_read_count.saturating_add(1);
                Some(n)
            }
            None => {
                self.journal.journal_overflow = 1;
                None
            }
        };
    }

    fn open_read(&mut self) -> Option<&mut CanRead> {
        self.journal.can_reads.get_mut(self.can_read_slot?)
    }

    /// One frame of the open read (see [`Self::begin_can_read`]).
    pub fn on_can_frame(&mut self, frame: &RawFrame) -> FrameOutcome {
        if let Some(r) = self.open_read() {
            if r.frames == 0 {
                r.first_frame_id = frame.id;
                r.first_frame_data = frame.data;
            }
            r.frames = r.frames.saturating_add(1);
        }
        let now = self.can_read_ns;
        if let Some(j) = self.j1939.as_mut() {
            if let Some(o) = j.on_frame(&mut self.core, frame, now) {
                return FrameOutcome::J1939(o);
            }
        }
        match self.decoder.push(frame, now) {
            Ok(Some(m)) => match self.core.on_machine_state(&m) {
                Ok(()) => FrameOutcome::MachineState,
                Err(e) => FrameOutcome::Refused(e),
            },
            Ok(None) => FrameOutcome::Pending,
            Err(e) => {
                match e {
                    MachineFrameError::Invalid(_)
                    | MachineFrameError::Decode(can::CanDecodeError::SignalRange { .. }) => {
                        self.core.monitor_mut().input_invalid(now)
                    }
                    _ => self.core.monitor_mut().machine_state_e2e_failed(now),
                }
                FrameOutcome::Rejected(e)
            }
        }
    }

    /// The open read ended on a bus error: a MACHINE_STATE_E2E fault.
    pub fn on_can_receive_error(&mut self) {
        if let Some(r) = self.open_read() {
            r.receive_error = 1;
        }
        let now = self.can_read_ns;
        self.core.monitor_mut().machine_state_e2e_failed(now);
    }

    /// A wake-up that read the bus but did not step (no machine state completed): its read
    /// stays in the journal of the next step, unless it found nothing (then it is forgotten,
    /// so that empty wake-ups do not fill the journal).
    pub fn end_read_without_step(&mut self) {
        let empty = self
            .open_read()
            .is_some_and(|r| r.frames == 0 && r.receive_error == 0);
        if empty {
            self.journal.can_read_count = self.journal.can_read_count.saturating_sub(1);
        }
        self.can_read_slot = None;
    }

    /// The cycle's step at `now_ns`; the journal of its inputs moves to the status.
    pub fn step(&mut self, now_ns: u64) -> Decision {
        if let Some(j) = self.j1939.as_mut() {
            j.before_step(&mut self.core, now_ns);
        }
        let mut d = self.core.step(now_ns);
        if let Some(j) = self.j1939.as_mut() {
            j.outputs(&self.core, &mut d, now_ns);
        }
        self.stepped = self.journal;
        self.journal = empty_journal();
        self.can_read_slot = None;
        d
    }

    /// The last step's status (header left to the publisher, `brake_written_ns` to the shell).
    pub fn fill_status(&self, d: &Decision, s: &mut SafetyStatus) {
        self.core.fill_status(d, s);
        let (tov, read) = self.last_detections;
        s.detections_tov_ns = tov;
        s.detections_rx_ns = read;
        s.inputs = self.stepped;
        if let Some(j) = &self.j1939 {
            s.intervention.address = j.status_address();
        }
    }
}

fn empty_journal() -> CycleInputs {
    CycleInputs {
        detections_error_read_ns: 0,
        detections_receive_error: 0,
        detection_take_count: 0,
        can_read_count: 0,
        can_reads_before_detections: 0,
        journal_overflow: 0,
        reserved: 0,
        detection_takes: [DetectionTake::default(); ipc_schema::msg::DETECTION_TAKES_PER_CYCLE],
        can_reads: [CanRead::default(); ipc_schema::msg::CAN_READS_PER_CYCLE],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::convert::{encode_machine_cycle, MachineCycle};
    use ipc_schema::e2e::E2eStatus;
    use ipc_schema::msg::fault;
    use ipc_schema::Message;

    const MS: u64 = 1_000_000;

    fn cycle() -> (SafetyCycle, MachineConfig) {
        let machine = MachineConfig::thesis_default().expect("machine");
        let c = SafetyCycle::new(machine, CoreConfig::from_machine(&machine)).expect("cycle");
        (c, machine)
    }

    fn list(sequence: u64, tov_ns: u64) -> DetectionList {
        let mut d: DetectionList = bytemuck::Zeroable::zeroed();
        d.header.source = ipc_schema::e2e::SourceId::Perception as u16;
        d.header.sequence = sequence;
        d.header.time_of_validity_ns = tov_ns;
        d.header.publish_time_ns = tov_ns;
        d.seal();
        d
    }

    fn frames(machine: &MachineConfig) -> [RawFrame; 4] {
        let kin = Kinematics::new(machine).expect("kin");
        let q = machine_model::kinematics::JointAngles {
            boom_rad: 0.3,
            arm_rad: -1.6,
            bucket_rad: -1.2,
        };
        let m = MachineCycle {
            stroke_m: kin.strokes_from_angles(&q),
            ..Default::default()
        };
        encode_machine_cycle(machine, 1, &m)
    }

    #[test]
    fn the_status_journals_what_was_read_and_when() {
        let (mut c, machine) = cycle();
        let f = frames(&machine);
        // a wake-up by the CAN socket with two of the four frames: no step, kept
        c.begin_can_read(100 * MS);
        assert_eq!(c.on_can_frame(&f[0]), FrameOutcome::Pending);
        assert_eq!(c.on_can_frame(&f[1]), FrameOutcome::Pending);
        c.end_read_without_step();
        // a wake-up that found nothing: forgotten
        c.begin_can_read(101 * MS);
        c.end_read_without_step();
        // the periodic cycle: detections first, then the bus
        c.begin_detections();
        assert!(matches!(
            c.on_detections(&list(7, 95 * MS), 102 * MS),
            DetectionOutcome::Tracked(_)
        ));
        c.begin_can_read(103 * MS);
        assert_eq!(c.on_can_frame(&f[2]), FrameOutcome::Pending);
        assert_eq!(c.on_can_frame(&f[3]), FrameOutcome::MachineState);
        let d = c.step(103 * MS);
        let mut s: SafetyStatus = bytemuck::Zeroable::zeroed();
        c.fill_status(&d, &mut s);
        let j = &s.inputs;
        assert_eq!(
            j.valid_detection_takes(),
            [DetectionTake {
                sequence: 7,
                read_ns: 102 * MS
            }]
        );
        assert_eq!(
            j.valid_can_reads(),
            [
                CanRead {
                    read_ns: 100 * MS,
                    frames: 2,
                    first_frame_id: f[0].id,
                    first_frame_data: f[0].data,
                    ..CanRead::default()
                },
                CanRead {
                    read_ns: 103 * MS,
                    frames: 2,
                    first_frame_id: f[2].id,
                    first_frame_data: f[2].data,
                    ..CanRead::default()
                }
            ]
        );
        assert_eq!(j.can_reads_before_detections, 1);
        assert_eq!((j.journal_overflow, j.detections_receive_error), (0, 0));
        assert_eq!(
            (s.detections_tov_ns, s.detections_rx_ns),
            (95 * MS, 102 * MS)
        );
        // the machine state's time is the first frame's read, 100 ms: fresh at 103 ms
        assert_eq!(d.fault_reasons & fault::MACHINE_STATE_STALE, 0);
        // the next step starts an empty journal
        let d = c.step(104 * MS);
        c.fill_status(&d, &mut s);
        assert_eq!(
            (s.inputs.detection_take_count, s.inputs.can_read_count),
            (0, 0)
        );
    }

    #[test]
    fn a_list_is_judged_at_its_read_time_not_its_step_time() {
        let (mut c, _) = cycle();
        c.begin_detections();
        // 251 ms old when read: over the 250 ms limit
        let out = c.on_detections(&list(0, 10 * MS), 261 * MS);
        assert!(
            matches!(
                out,
                DetectionOutcome::Rejected(Rejection::E2e(E2eStatus::Stale { .. }))
            ),
            "{out:?}"
        );
        let d = c.step(262 * MS);
        assert_ne!(d.fault_reasons & fault::DETECTIONS_E2E, 0);
        // 1 ms old when read: accepted, whatever the step's time
        let (mut c, _) = cycle();
        c.begin_detections();
        assert!(matches!(
            c.on_detections(&list(0, 10 * MS), 11 * MS),
            DetectionOutcome::Tracked(_)
        ));
    }

    #[test]
    fn more_reads_than_the_journal_holds_are_flagged() {
        let (mut c, machine) = cycle();
        let f = frames(&machine);
        for k in 0..=ipc_schema::msg::CAN_READS_PER_CYCLE as u64 {
            c.begin_can_read(k * MS);
            let _ = c.on_can_frame(&f[0]);
            c.end_read_without_step();
        }
        let d = c.step(20 * MS);
        let mut s: SafetyStatus = bytemuck::Zeroable::zeroed();
        c.fill_status(&d, &mut s);
        assert_eq!(s.inputs.journal_overflow, 1);
        assert_eq!(
            s.inputs.can_read_count as usize,
            ipc_schema::msg::CAN_READS_PER_CYCLE
        );
    }
}
