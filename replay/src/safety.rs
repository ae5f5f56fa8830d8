//! The safety stage replayed: each recorded `safety_status` carries its cycle's input journal
//! (which detection messages it took and the clock reading it judged each at, how many
//! machine-state CAN frames each read of the bus took and their stamp, in which order). The
//! replay runs a [`SafetyCycle`] — the process's own code — on exactly those recorded messages
//! and frames at exactly those times, steps it at the status's time of validity, and compares
//! the status it fills with the recorded one byte for byte, and its brake command frame with
//! the one recorded on the bus. Only `brake_written_ns` (a measurement of the CAN write, not an
//! output of the safety function) and the header's stamps (sequence, times: the journal's
//! clock) are taken from the recording.
//!
//! Inputs are matched by identity, not by arrival: a detection message by its sequence number
//! (the latest recorded one published before it was read), CAN frames by their order on the bus
//! (the four machine-state ids, as safety-core's filters pass them). The recorder logs in its own
//! order, so a status may be read before the inputs it took: it waits for them, up to
//! [`INPUT_HORIZON_NS`] of recording time; an input still missing then is an error of its own,
//! never a difference and never "identical".

use crate::fields::{first_difference, FieldDifference};
use crate::recording::{
    payload, BySequence, Recorded, INPUT_HORIZON_NS, KEEP_INPUTS_NS, RECORDING_TAIL_NS,
};
use ipc_schema::can::{id, BusFrame, RawFrame};
use ipc_schema::msg::{CanRead, DetectionList, SafetyStatus};
use ipc_schema::Message;
use machine_model::config::MachineConfig;
use safety_core::cycle::SafetyCycle;
use safety_core::CoreConfig;
use std::collections::VecDeque;

/// A recorded machine-state frame is the one a read began with only if the recorder logged it
/// no earlier than this before the read (safety-core reads the bus every cycle, 10 ms; an
/// identical frame, same counter and values, comes round 160 ms later at the earliest), ns.
pub const FRAME_MATCH_WINDOW_NS: u64 = 50_000_000;
/// How much recording time a status waits for its brake command frame, ns.
pub const BRAKE_FRAME_WAIT_NS: u64 = 1_000_000_000;

/// A replay that could not run to the end.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SafetyReplayError {
    /// A recorded payload does not fit its type.
    #[error("{topic} message at {time_s:.3} s (chunk at byte offset {offset}): {reason}")]
    Payload {
        /// Topic.
        topic: String,
        /// Recording time, s.
        time_s: f64,
        /// The chunk's byte offset.
        offset: u64,
        /// What is wrong.
        reason: String,
    },
    /// An input a status took is not in the recording.
    #[error("the safety status of cycle {cycle} at {time_s:.3} s took {what}, which is not in the recording (the recorder dropped it, or the file is incomplete): it cannot be replayed")]
    MissingInput {
        /// The status's cycle.
        cycle: u64,
        /// Recording time, s.
        time_s: f64,
        /// The input.
        what: String,
    },
    /// The recording starts after safety-core's first cycle.
    #[error("the first safety status in the recording is of cycle {cycle}: a replay starts from safety-core's first cycle (start the recorder before safety-core, as the launcher does)")]
    StartsMidRun {
        /// Its cycle.
        cycle: u64,
    },
    /// A cycle read more than its journal holds.
    #[error("the safety status of cycle {cycle} at {time_s:.3} s says its input journal overflowed ({what}): that cycle cannot be replayed exactly")]
    JournalOverflow {
        /// The cycle.
        cycle: u64,
        /// Recording time, s.
        time_s: f64,
        /// Which part.
        what: String,
    },
    /// The machine file gives no valid geometry.
    #[error("machine geometry: {0}")]
    Geometry(String),
}

/// Where the replay first differs from the recording.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Difference {
    /// Recording time of the message (its time of validity, from the first message), s.
    pub time_s: f64,
    /// Its time of validity, monotonic ns.
    pub time_of_validity_ns: u64,
    /// The topic: `safety_status`, or `can` for the brake command frame.
    pub topic: String,
    /// The status's cycle.
    pub cycle: u64,
    /// The field, with both values.
    #[serde(flatten)]
    pub field: FieldDifference,
}

impl std::fmt::Display for Difference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} at {:.3} s (cycle {}, time of validity {} ns): {} is {} recorded, {} replayed",
            self.topic,
            self.time_s,
            self.cycle,
            self.time_of_validity_ns,
            self.field.field,
            self.field.recorded,
            self.field.replayed
        )
    }
}

/// What a safety replay found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SafetyReport {
    /// Statuses replayed and compared.
    pub statuses_compared: u64,
    /// Of those, identical byte for byte.
    pub statuses_identical: u64,
    /// Brake command frames compared (one per cycle whose write succeeded).
    pub brake_frames_compared: u64,
    /// Of those, identical.
    pub brake_frames_identical: u64,
    /// The first difference, if any.
    pub first_difference: Option<Difference>,
    /// safety-core processes seen in the recording (a restart starts a new one, replayed from
    /// its own first cycle).
    pub safety_core_starts: u32,
    /// Machine-state frames in the recording that safety-core did not read (sent before it
    /// joined the bus, or while it was restarting).
    pub machine_frames_not_read: u64,
    /// Statuses after `--until`, not compared.
    pub statuses_after_until: u64,
    /// Brake command frames written (the status says so) that the recording does not hold:
    /// the recorder joins the bus as one more participant, and a frame sent before it had
    /// connected to safety-core's sender is not delivered to it.
    pub brake_frames_not_recorded: u64,
    /// Statuses of the recording's last 0.5 s whose inputs the recording ended without (the
    /// recorder and safety-core are stopped together), not compared.
    pub statuses_at_end_without_inputs: u64,
}

impl SafetyReport {
    /// Every status and brake frame compared was identical, and at least one was compared.
    pub fn identical(&self) -> bool {
        self.statuses_compared > 0
            && self.statuses_identical == self.statuses_compared
            && self.brake_frames_identical == self.brake_frames_compared
    }
}

/// The replay's state, fed one recorded message at a time.
pub struct SafetyReplay {
    machine: MachineConfig,
    cfg: CoreConfig,
    cycle: Option<Box<SafetyCycle>>,
    detections: BySequence<DetectionList>,
    machine_frames: VecDeque<(u64, RawFrame)>,
    brake_frames: VecDeque<RawFrame>,
    pending: VecDeque<(u64, Box<SafetyStatus>)>,
    start_ns: Option<u64>,
    first_tov_ns: Option<u64>,
    until_ns: Option<u64>,
    latest_log_ns: u64,
    report: SafetyReport,
}

impl std::fmt::Debug for SafetyReplay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SafetyReplay")
            .field("pending", &self.pending.len())
            .field("report", &self.report)
            .finish()
    }
}

impl SafetyReplay {
    /// A replay with `machine`'s geometry and `cfg` (normally `CoreConfig::from_machine`);
    /// statuses later than `until_s` after the first are not compared.
    pub fn new(machine: MachineConfig, cfg: CoreConfig, until_s: Option<f64>) -> Self {
        Self {
            machine,
            cfg,
            cycle: None,
            detections: BySequence::default(),
            machine_frames: VecDeque::new(),
            brake_frames: VecDeque::new(),
            pending: VecDeque::new(),
            start_ns: None,
            first_tov_ns: None,
            until_ns: until_s.map(|s| (s.max(0.0) * 1e9) as u64),
            latest_log_ns: 0,
            report: SafetyReport {
                statuses_compared: 0,
                statuses_identical: 0,
                brake_frames_compared: 0,
                brake_frames_identical: 0,
                first_difference: None,
                safety_core_starts: 0,
                machine_frames_not_read: 0,
                statuses_after_until: 0,
                brake_frames_not_recorded: 0,
                statuses_at_end_without_inputs: 0,
            },
        }
    }

    fn time_s(&self, ns: u64) -> f64 {
        ns.saturating_sub(self.start_ns.unwrap_or(ns)) as f64 * 1e-9
    }

    fn bad_payload(&self, m: &Recorded<'_>, reason: &str) -> SafetyReplayError {
        SafetyReplayError::Payload {
            topic: m.topic.to_string(),
            time_s: self.time_s(m.log_time_ns),
            offset: m.chunk_offset,
            reason: reason.to_string(),
        }
    }

    /// One recorded message (any topic; the replay keeps what the safety stage read and
    /// wrote). `pace(tov_ns)` is called before each status is replayed.
    pub fn feed(
        &mut self,
        m: Recorded<'_>,
        pace: &mut dyn FnMut(u64),
    ) -> Result<(), SafetyReplayError> {
        self.start_ns.get_or_insert(m.log_time_ns);
        self.latest_log_ns = self.latest_log_ns.max(m.log_time_ns);
        match m.topic {
            "detections" => {
                let msg = payload::<DetectionList>(m.data)
                    .ok_or_else(|| self.bad_payload(&m, "longer than a DetectionList"))?;
                let (seq, publish_ns) = (msg.header.sequence, msg.header.publish_time_ns);
                self.detections.insert(seq, publish_ns, m.log_time_ns, msg);
            }
            "can" => {
                let f = recorder::sink::parse_can_record(m.data)
                    .ok_or_else(|| self.bad_payload(&m, "not a CAN record of the recorder"))?;
                if safety_core::cycle::is_input_frame(&self.machine, &f) {
                    self.machine_frames.push_back((m.log_time_ns, f));
                } else if self.is_command(&f) {
                    self.brake_frames.push_back(f);
                }
            }
            "safety_status" => {
                let s = payload::<SafetyStatus>(m.data)
                    .ok_or_else(|| self.bad_payload(&m, "longer than a SafetyStatus"))?;
                self.pending.push_back((m.log_time_ns, s));
            }
            _ => return Ok(()),
        }
        self.replay_ready(false, pace)
    }

    /// The recording has ended: replays what is left (an input still missing is an error)
    /// and reports.
    pub fn finish(mut self, pace: &mut dyn FnMut(u64)) -> Result<SafetyReport, SafetyReplayError> {
        self.replay_ready(true, pace)?;
        Ok(self.report)
    }

    /// The report so far.
    pub fn report(&self) -> &SafetyReport {
        &self.report
    }

    /// The recorded detection message a take refers to: the latest with that sequence number
    /// published no later than it was read (else the one logged nearest to the read).
    fn resolve(&self, sequence: u64, read_ns: u64) -> Option<&DetectionList> {
        self.detections
            .resolve(sequence, read_ns, Some(INPUT_HORIZON_NS))
    }

    /// What the front status still lacks, if anything.
    fn missing(&self, s: &SafetyStatus) -> Option<String> {
        for t in s.inputs.valid_detection_takes() {
            if self.resolve(t.sequence, t.read_ns).is_none() {
                return Some(format!(
                    "the detection list of sequence {} (read at {} ns)",
                    t.sequence, t.read_ns
                ));
            }
        }
        if let Err(what) = self.locate_reads(s.inputs.valid_can_reads()) {
            return Some(what);
        }
        None
    }

    /// The safety core's command frame: the native profile's brake command, or the J1939
    /// profile's CxD command (to the ECU, from whichever address the CxD holds).
    fn is_command(&self, f: &RawFrame) -> bool {
        match self.machine.can.profile {
            machine_model::bus::CanProfile::Native => f.id == id::BRAKE_COMMAND,
            machine_model::bus::CanProfile::J1939 => {
                ipc_schema::j1939::J1939Id::of(f).is_ok_and(|i| {
                    i.pgn == self.machine.can.j1939.command_pgn
                        && i.destination == self.machine.can.j1939.ecu_address
                })
            }
        }
    }

    fn j1939(&self) -> bool {
        self.machine.can.profile == machine_model::bus::CanProfile::J1939
    }

    fn has_brake_frame(&self, cycle: u8) -> bool {
        if self.j1939() {
            // a command's key is its sequence, known once replayed: any recorded one will do
            return !self.brake_frames.is_empty();
        }
        self.brake_frames
            .iter()
            .any(|f| matches!(BusFrame::decode(f), Ok(BusFrame::Brake(b)) if b.cycle == cycle))
    }

    /// The key a recorded command frame is matched by: the native brake command's `Cycle`
    /// (the cycle's low 8 bits), the J1939 command's `Sequence` (byte 1).
    fn frame_key(&self, f: &RawFrame) -> Option<u8> {
        if self.j1939() {
            return Some(f.data[1]);
        }
        match BusFrame::decode(f) {
            Ok(BusFrame::Brake(b)) => Some(b.cycle),
            _ => None,
        }
    }

    /// Where each read's frames begin in the queue of recorded machine-state frames: at the
    /// first frame equal to the one the read began with (id and data, logged no earlier than
    /// [`FRAME_MATCH_WINDOW_NS`] before the read), at or after the previous read's end.
    fn locate_reads(&self, reads: &[CanRead]) -> Result<Vec<usize>, String> {
        let mut pos = 0usize;
        let mut starts = Vec::with_capacity(reads.len());
        for r in reads {
            if r.frames == 0 {
                starts.push(pos);
                continue;
            }
            let earliest = r.read_ns.saturating_sub(FRAME_MATCH_WINDOW_NS);
            let found = self
                .machine_frames
                .iter()
                .enumerate()
                .skip(pos)
                .find(|(_, (log, f))| {
                    *log >= earliest && f.id == r.first_frame_id && f.data == r.first_frame_data
                })
                .map(|(k, _)| k);
            let Some(k) = found else {
                return Err(format!(
                    "the machine-state frame {:#05x} {:02x?} (the first of a read at {} ns)",
                    r.first_frame_id, r.first_frame_data, r.read_ns
                ));
            };
            pos = k + r.frames as usize;
            if pos > self.machine_frames.len() {
                return Err(format!(
                    "{} machine-state frames from a read at {} ns ({} recorded after its first)",
                    r.frames,
                    r.read_ns,
                    self.machine_frames.len() - k
                ));
            }
            starts.push(k);
        }
        Ok(starts)
    }

    fn replay_ready(
        &mut self,
        end: bool,
        pace: &mut dyn FnMut(u64),
    ) -> Result<(), SafetyReplayError> {
        while let Some((log_ns, s)) = self.pending.front() {
            let (log_ns, cycle) = (*log_ns, s.cycle);
            let restarted = s.header.sequence == 0 && self.cycle.is_some();
            let after_until = match (self.until_ns, self.first_tov_ns) {
                (Some(u), Some(t0)) => s.header.time_of_validity_ns.saturating_sub(t0) > u,
                _ => false,
            };
            if restarted {
                // a new process: replayed from its own first cycle
                self.cycle = None;
            }
            if after_until {
                self.report.statuses_after_until += 1;
                self.pending.pop_front();
                continue;
            }
            if let Some(what) = self.missing(s) {
                if end && log_ns.saturating_add(RECORDING_TAIL_NS) >= self.latest_log_ns {
                    // the tail: this status and every later one
                    self.report.statuses_at_end_without_inputs += self.pending.len() as u64;
                    self.pending.clear();
                    return Ok(());
                }
                if end || self.latest_log_ns > log_ns.saturating_add(INPUT_HORIZON_NS) {
                    return Err(SafetyReplayError::MissingInput {
                        cycle,
                        time_s: self.time_s(log_ns),
                        what,
                    });
                }
                return Ok(());
            }
            // its brake frame may be logged after the status: wait for it a while (a frame the
            // recorder never got is counted, not waited for without end)
            let frame_due = s.brake_written_ns != 0 && !self.has_brake_frame(cycle as u8);
            if frame_due && !end && self.latest_log_ns <= log_ns.saturating_add(BRAKE_FRAME_WAIT_NS)
            {
                return Ok(());
            }
            let Some((_, s)) = self.pending.pop_front() else {
                break;
            };
            pace(s.header.time_of_validity_ns);
            self.replay_one(&s)?;
        }
        Ok(())
    }

    /// The recorded brake frame of this cycle, found by its `Cycle` signal (the cycle's low 8
    /// bits; on the J1939 profile the command's `Sequence`): earlier recorded frames of cycles
    /// already replayed are skipped, and a cycle whose frame is not in the recording is
    /// counted, not compared.
    fn compare_brake_frame(&mut self, rec: &SafetyStatus, replayed: &RawFrame, time_s: f64) {
        let want = self
            .frame_key(replayed)
            .filter(|_| self.j1939())
            .unwrap_or(rec.cycle as u8);
        let recorded = loop {
            let Some(f) = self.brake_frames.front().copied() else {
                break None;
            };
            // not decodable: compared as it is, so that the difference is shown
            let cycle = self.frame_key(&f).unwrap_or(want);
            let behind = want.wrapping_sub(cycle);
            if behind == 0 {
                self.brake_frames.pop_front();
                break Some(f);
            }
            if behind < 128 {
                // a frame of a cycle before this one: its status was compared already
                self.brake_frames.pop_front();
                continue;
            }
            // the front is of a later cycle: this cycle's frame was not recorded
            break None;
        };
        let Some(f) = recorded else {
            self.report.brake_frames_not_recorded += 1;
            return;
        };
        self.report.brake_frames_compared += 1;
        let b = replayed;
        if (f.id, f.len, f.data) == (b.id, b.len, b.data) {
            self.report.brake_frames_identical += 1;
        } else if self.report.first_difference.is_none() {
            let k = f
                .data
                .iter()
                .zip(&b.data)
                .position(|(x, y)| x != y)
                .unwrap_or(0);
            let shown = |r: &RawFrame| {
                format!(
                    "{:02x?}",
                    r.data.get(..usize::from(r.len)).unwrap_or(&r.data)
                )
            };
            self.report.first_difference = Some(Difference {
                time_s,
                time_of_validity_ns: rec.header.time_of_validity_ns,
                topic: "can".into(),
                cycle: rec.cycle,
                field: FieldDifference {
                    field: format!("brake command (id {:#05x}) data[{k}]", id::BRAKE_COMMAND),
                    offset: k,
                    recorded: shown(&f),
                    replayed: shown(b),
                },
            });
        }
    }

    fn replay_one(&mut self, rec: &SafetyStatus) -> Result<(), SafetyReplayError> {
        let tov = rec.header.time_of_validity_ns;
        let time_s = self.time_s(tov);
        if self.cycle.is_none() {
            if rec.cycle != 0 {
                return Err(SafetyReplayError::StartsMidRun { cycle: rec.cycle });
            }
            let c = SafetyCycle::new(self.machine, self.cfg)
                .map_err(|e| SafetyReplayError::Geometry(e.to_string()))?;
            self.cycle = Some(Box::new(c));
            self.report.safety_core_starts += 1;
            self.first_tov_ns.get_or_insert(tov);
        }
        let j = rec.inputs;
        if j.journal_overflow != 0 {
            return Err(SafetyReplayError::JournalOverflow {
                cycle: rec.cycle,
                time_s,
                what: "more CAN reads or detection takes than the journal holds".into(),
            });
        }
        let reads = j.valid_can_reads();
        let before = (j.can_reads_before_detections as usize).min(reads.len());
        let last = reads.len().checked_sub(1);
        let starts = self
            .locate_reads(reads)
            .map_err(|what| SafetyReplayError::MissingInput {
                cycle: rec.cycle,
                time_s,
                what,
            })?;
        let mut batches: Vec<(usize, CanRead, Vec<RawFrame>)> = Vec::with_capacity(reads.len());
        let mut end = 0usize;
        let mut taken = 0usize;
        for (k, (r, start)) in reads.iter().zip(&starts).enumerate() {
            let n = r.frames as usize;
            let frames: Vec<RawFrame> = self
                .machine_frames
                .iter()
                .skip(*start)
                .take(n)
                .map(|(_, f)| *f)
                .collect();
            if n > 0 {
                end = start + n;
                taken += n;
            }
            batches.push((k, *r, frames));
        }
        self.machine_frames.drain(..end);
        self.report.machine_frames_not_read += (end - taken) as u64;
        let mut lists: Vec<(DetectionList, u64)> = Vec::new();
        for t in j.valid_detection_takes() {
            let Some(l) = self.resolve(t.sequence, t.read_ns) else {
                return Err(SafetyReplayError::MissingInput {
                    cycle: rec.cycle,
                    time_s,
                    what: format!("the detection list of sequence {}", t.sequence),
                });
            };
            lists.push((*l, t.read_ns));
        }
        let Some(cycle) = self.cycle.as_mut() else {
            return Ok(());
        };
        let apply = |cycle: &mut SafetyCycle, (k, r, frames): &(usize, CanRead, Vec<RawFrame>)| {
            cycle.begin_can_read(r.read_ns);
            for f in frames {
                let _ = cycle.on_can_frame(f);
            }
            if r.receive_error != 0 {
                cycle.on_can_receive_error();
            }
            if Some(*k) != last {
                cycle.end_read_without_step();
            }
        };
        for b in batches.iter().take(before) {
            apply(cycle, b);
        }
        cycle.begin_detections();
        for (l, read_ns) in &lists {
            let _ = cycle.on_detections(l, *read_ns);
        }
        if j.detections_receive_error != 0 {
            cycle.on_detections_receive_error(j.detections_error_read_ns);
        }
        for b in batches.iter().skip(before) {
            apply(cycle, b);
        }
        let d = cycle.step(tov);
        let mut out: Box<SafetyStatus> = bytemuck::allocation::zeroed_box();
        cycle.fill_status(&d, &mut out);
        out.brake_written_ns = rec.brake_written_ns;
        out.header = rec.header;
        out.seal();
        self.report.statuses_compared += 1;
        let used = rec.used_len().max(out.used_len());
        let same =
            bytemuck::bytes_of(rec).get(..used) == bytemuck::bytes_of(out.as_ref()).get(..used);
        if same {
            self.report.statuses_identical += 1;
        } else if self.report.first_difference.is_none() {
            self.report.first_difference = first_difference(rec, &out).map(|field| Difference {
                time_s,
                time_of_validity_ns: tov,
                topic: "safety_status".into(),
                cycle: rec.cycle,
                field,
            });
        }
        if rec.brake_written_ns != 0 {
            if let Some(f) = &d.brake_frame {
                self.compare_brake_frame(rec, f, time_s);
            }
        }
        if self.report.statuses_compared.is_multiple_of(128) {
            let horizon = tov.saturating_sub(KEEP_INPUTS_NS);
            self.detections.forget_before(horizon);
        }
        Ok(())
    }
}
