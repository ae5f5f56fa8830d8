//! The safety-core process shell (feature `process`): wires iceoryx2 (detections in, safety
//! status out), the CAN bus (machine state in, brake command + heartbeat out) and the clock to
//! [`SafetyCore::step`]. A cycle runs on every detection notification and at least every
//! 10 ms (WaitSet interval); the brake command and heartbeat leave in the same cycle. Nothing in
//! a cycle allocates (a test counts), every loop is bounded, and the clock is the one given.

extern crate std;
use crate::cycle::{DetectionOutcome, FrameOutcome, SafetyCycle};
use crate::{CoreConfig, Decision, SafetyCore};
use core::time::Duration;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use iceoryx2_bb_posix::file_descriptor::{FileDescriptor, FileDescriptorBased};
use iceoryx2_bb_posix::file_descriptor_set::SynchronousMultiplexing;
use ipc_schema::bus::{self, BusChoice, CanBus, CanBusError, IdFilter};
use ipc_schema::can;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::{DetectionList, ProcessKind, ProcessState, SafetyStatus};
use ipc_schema::transport::{
    self, Ipc, OpenError, ProcessHeartbeat, TopicPublisher, TopicSubscriber,
};
use machine_model::config::MachineConfig;
use machine_model::kinematics::KinematicsError;
use std::boxed::Box;

/// The CAN socket's fd, borrowed (not closed on drop), for the WaitSet.
#[derive(Debug)]
struct CanFd(FileDescriptor);

impl FileDescriptorBased for CanFd {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.0
    }
}

impl SynchronousMultiplexing for CanFd {}

/// Could not start the process.
#[derive(Debug, thiserror::Error)]
pub enum ShellError {
    /// iceoryx2.
    #[error(transparent)]
    Ipc(#[from] OpenError),
    /// CAN.
    #[error(transparent)]
    Can(#[from] CanBusError),
    /// Machine geometry.
    #[error("machine geometry: {0}")]
    Geometry(#[from] KinematicsError),
    /// The WaitSet.
    #[error("iceoryx2 WaitSet: {0}")]
    WaitSet(std::string::String),
}

/// What the safety core takes from the bus: on the native profile the four machine-state ids;
/// on the J1939 one the machine state's, the reply's and the lever's groups from the ECU's
/// address, and every node's address claims and requests (the node must see contention).
pub fn bus_filters(machine: &MachineConfig) -> std::vec::Vec<IdFilter> {
    use ipc_schema::j1939::id::{ADDRESS_CLAIMED, REQUEST};
    match machine.can.profile {
        machine_model::bus::CanProfile::Native => std::vec![
            IdFilter::exact(can::id::MACHINE_LVDT),
            IdFilter::exact(can::id::MACHINE_PRESSURE_HEAD),
            IdFilter::exact(can::id::MACHINE_PRESSURE_ROD),
            IdFilter::exact(can::id::MACHINE_SWING),
        ],
        machine_model::bus::CanProfile::J1939 => {
            let j = &machine.can.j1939;
            let ecu = u32::from(j.ecu_address);
            // PGN and source (priority free); PDU format and source (destination free); PDU
            // format only (any node)
            let pgn_from = |pgn: u32| IdFilter::extended((pgn << 8) | ecu, 0x03FF_FFFF);
            let pf_from = |pgn: u32| IdFilter::extended((pgn << 8) | ecu, 0x03FF_00FF);
            let pf_any = |pgn: u32| IdFilter::extended(pgn << 8, 0x03FF_0000);
            let mut v: std::vec::Vec<IdFilter> =
                j.machine_state_pgns.iter().map(|&p| pgn_from(p)).collect();
            v.push(pf_from(j.reply_pgn));
            v.push(pgn_from(j.lever_pgn));
            v.push(pf_any(ADDRESS_CLAIMED));
            v.push(pf_any(REQUEST));
            v
        }
    }
}

/// Frames handled per cycle at most (4 machine frames per 10 ms; the rest waits a cycle).
const MAX_FRAMES_PER_CYCLE: usize = 64;
/// Detection lists handled per cycle at most (the topic queue holds 32; perception streams a
/// list per packet when objects close, every 10 ms when none do).
const MAX_DETECTIONS_PER_CYCLE: usize = ipc_schema::msg::DETECTION_TAKES_PER_CYCLE;
/// The safety cycle's floor: a cycle runs at least this often.
pub const CYCLE: Duration = Duration::from_nanos(crate::CYCLE_PERIOD_NS);
const HEARTBEAT_EVERY_CYCLES: u64 = 10;
/// Wake-ups (cycles) before `run` reports the process ready.
const WARM_UP_WAKEUPS: u32 = 20;

/// The process around the core: its CAN bus and publishers; the core with its input side is a
/// [`SafetyCycle`], which the replay tool runs the same way on recorded inputs.
#[allow(missing_debug_implementations)] // holds a `dyn CanBus` and iceoryx2 ports
pub struct Shell {
    cycle: Box<SafetyCycle>,
    clock: fn() -> u64,
    status: TopicPublisher<SafetyStatus>,
    heartbeat: ProcessHeartbeat,
    bus: Box<dyn CanBus>,
    can_tx_failed: bool,
    shm_bus: bool,
    loans: u32,
    /// Refused detection lists and machine-state frames are logged within a budget (five lines
    /// a second each, the rest counted and summed up): a fault at 100 Hz is not a log flood.
    detections_log: process_args::LogBudget,
    machine_log: process_args::LogBudget,
}

impl Shell {
    /// One cycle: drains detections and CAN frames (bounded), steps the core, sends the brake
    /// command and heartbeat, publishes the status (and every 10th cycle the heartbeat topic).
    pub fn cycle(&mut self, detections: &TopicSubscriber<DetectionList>) -> Decision {
        let start = (self.clock)();
        self.drain_detections(detections);
        let now = (self.clock)();
        self.drain_can(now);
        self.step_and_send(start, now)
    }

    /// A cycle woken by the CAN socket: drains the frames and steps only if they completed a
    /// machine state (the 10 ms interval still guarantees the heartbeat).
    pub fn cycle_on_can(
        &mut self,
        detections: &TopicSubscriber<DetectionList>,
    ) -> Option<Decision> {
        let start = (self.clock)();
        if self.drain_can(start) == 0 {
            self.cycle.end_read_without_step();
            return None;
        }
        self.drain_detections(detections);
        Some(self.step_and_send(start, (self.clock)()))
    }

    /// Takes up to [`MAX_DETECTIONS_PER_CYCLE`] lists, each judged at the clock read just after
    /// it is taken: with the cycle's start time, a list published after it (the thread preempted
    /// between the clock read and the take, 2 ms under a hypervisor pause in the HIL's
    /// `digs-uniform`) would look stamped in the future and be refused as STALE.
    fn drain_detections(&mut self, detections: &TopicSubscriber<DetectionList>) {
        self.cycle.begin_detections();
        for _ in 0..MAX_DETECTIONS_PER_CYCLE {
            match detections.take_then_read(self.clock) {
                Ok(Some((taken, now))) => match self.cycle.on_detections(taken.payload(), now) {
                    DetectionOutcome::Tracked(o) => {
                        if o.overflow_count > 0 {
                            log::warn!(
                                "perception dropped {} boxes beyond the list's capacity (the farthest from the machine): braking (DETECTIONS_OVERFLOW)",
                                o.overflow_count
                            );
                        }
                    }
                    DetectionOutcome::Refused(e) => {
                        if self.detections_log.allow(now) {
                            log::warn!("detections rejected: {e}");
                        }
                    }
                    DetectionOutcome::Rejected(r) => {
                        if self.detections_log.allow(now) {
                            log::warn!("detections rejected: {r}");
                        }
                    }
                },
                Ok(None) => break,
                Err(e) => {
                    log::error!("{e}");
                    // nothing was taken: the clock was not read
                    self.cycle.on_detections_receive_error((self.clock)());
                    break;
                }
            }
        }
        if let Some(n) = self.detections_log.summary((self.clock)()) {
            log::warn!("detections rejected: {n} more in the last second (not logged one by one)");
        }
    }

    /// Drains up to 64 CAN frames, stamped `now`; returns how many machine states they
    /// completed.
    fn drain_can(&mut self, now: u64) -> u32 {
        let mut states = 0u32;
        self.cycle.begin_can_read(now);
        for _ in 0..MAX_FRAMES_PER_CYCLE {
            match self.bus.receive(Duration::ZERO) {
                Ok(Some(frame)) => match self.cycle.on_can_frame(&frame) {
                    FrameOutcome::MachineState => states = states.saturating_add(1),
                    FrameOutcome::Pending => {}
                    FrameOutcome::Refused(e) => {
                        states = states.saturating_add(1);
                        if self.machine_log.allow(now) {
                            log::warn!("machine state: {e}");
                        }
                    }
                    FrameOutcome::Rejected(e) => {
                        if self.machine_log.allow(now) {
                            log::warn!("machine state: {e}");
                        }
                    }
                    FrameOutcome::J1939(o) => self.log_j1939(&o, now),
                },
                Ok(None) => break,
                Err(e) => {
                    log::error!("{e}");
                    self.cycle.on_can_receive_error();
                    break;
                }
            }
        }
        if let Some(n) = self.machine_log.summary(now) {
            log::warn!(
                "machine state: {n} more refusals in the last second (not logged one by one)"
            );
        }
        states
    }

    fn step_and_send(&mut self, start: u64, now: u64) -> Decision {
        let d = self.cycle.step(now);
        let mut loans = 0u32;
        let mut tx_ok = true;
        let mut brake_written_ns = 0u64;
        for (k, f) in d
            .brake_frame
            .iter()
            .chain(d.heartbeat_frame.as_ref())
            .enumerate()
        {
            loans = loans.saturating_add(u32::from(self.shm_bus));
            match self.bus.send(f) {
                Ok(()) if k == 0 && d.brake_frame.is_some() => brake_written_ns = (self.clock)(),
                Ok(()) => {}
                Err(e) => {
                    tx_ok = false;
                    if !self.can_tx_failed {
                        log::error!("{e}; the ECU watchdog will brake");
                    }
                }
            }
        }
        while let Some(f) = self.cycle.take_network_frame() {
            loans = loans.saturating_add(u32::from(self.shm_bus));
            if let Err(e) = self.bus.send(&f) {
                tx_ok = false;
                log::error!("J1939 network management frame not sent: {e}");
            }
        }
        self.can_tx_failed = !tx_ok;
        let cycle = &self.cycle;
        // Tracks are predicted to the cycle time: that is the status's time of validity.
        loans = loans.saturating_add(1);
        let published = self.status.publish(now, (self.clock)(), |s| {
            cycle.fill_status(&d, s);
            s.brake_written_ns = brake_written_ns;
        });
        if let Err(e) = published {
            log::error!("{e}");
        }
        let end = (self.clock)();
        self.heartbeat.cycle_done(end.saturating_sub(start));
        if d.cycle.is_multiple_of(HEARTBEAT_EVERY_CYCLES) {
            let state = if d.fault_reasons == 0 {
                ProcessState::Running
            } else {
                ProcessState::Degraded
            };
            loans = loans.saturating_add(1);
            if let Err(e) = self.heartbeat.beat(end, state) {
                log::error!("{e}");
            }
        }
        self.loans = loans;
        d
    }

    /// A J1939 frame's outcome in the log: network events always (they are rare and each one
    /// matters), refusals within the machine-state log budget.
    fn log_j1939(&mut self, o: &crate::j1939_side::J1939Outcome, now: u64) {
        use crate::j1939_side::J1939Outcome;
        use j1939_node::NodeEvent;
        match o {
            J1939Outcome::Network(NodeEvent::Moved { from, to, by }) => log::warn!(
                "J1939: address {from:#04x} lost to NAME {by:#018x} (lower than ours): claiming {to:#04x}; no command until its window has passed"
            ),
            J1939Outcome::Network(NodeEvent::CannotClaim { from, by }) => log::error!(
                "J1939: address {from:#04x} lost to NAME {by:#018x} and no other can be claimed: Cannot Claim Address sent, off the bus (ADDRESS_LOST); the machine goes to its safe state"
            ),
            J1939Outcome::Network(NodeEvent::Defended { by }) => {
                log::warn!("J1939: our address contested by NAME {by:#018x} (higher): defended")
            }
            J1939Outcome::Network(_) | J1939Outcome::MachineSide => {}
            J1939Outcome::Refused(e) => {
                if self.machine_log.allow(now) {
                    log::warn!("machine side: {e}");
                }
            }
        }
    }

    /// iceoryx2 sample loans made by the last cycle. iceoryx2 0.10 allocates one 48-byte
    /// reference-counted handle per loan (freed when the sample is sent); it is the only heap
    /// use in a cycle, and the process-level allocation test pins the count to this number.
    pub fn ipc_loans_last_cycle(&self) -> u32 {
        self.loans
    }
}

impl Shell {
    /// Opens the endpoints and the bus; returns the shell and the detection subscriber (kept
    /// apart: a WaitSet guard borrows the subscriber's listener while the shell runs).
    pub fn open(
        ipc: &Ipc,
        can: &BusChoice,
        machine: MachineConfig,
        core_cfg: CoreConfig,
        clock: fn() -> u64,
    ) -> Result<(Self, TopicSubscriber<DetectionList>), ShellError> {
        // the E2E checker's max age is the machine file's freshness limit, not the topic's
        // default (one number for the monitor and the checker)
        // (the cycle runs the E2E checks: the subscriber's own are not used)
        let detections = transport::detections(ipc)?.subscriber()?;
        let status = transport::safety_status(ipc)?.publisher(SourceId::SafetyCore)?;
        let heartbeat = ProcessHeartbeat::open(ipc, ProcessKind::SafetyCore, SourceId::SafetyCore)?;
        let mut bus = bus::open(can, ipc.namespace())?;
        let shm_bus = bus.describe().starts_with("shm:");
        bus.set_filters(&bus_filters(&machine))?;
        let shell = Self {
            cycle: Box::new(SafetyCycle::new(machine, core_cfg)?),
            clock,
            status,
            heartbeat,
            bus,
            can_tx_failed: false,
            shm_bus,
            loans: 0,
            detections_log: process_args::LogBudget::per_second(),
            machine_log: process_args::LogBudget::per_second(),
        };
        Ok((shell, detections))
    }

    /// Cycles run since start.
    pub fn cycles(&self) -> u64 {
        self.heartbeat.cycles()
    }

    /// The core (read-only).
    pub fn core(&self) -> &SafetyCore {
        self.cycle.core()
    }

    /// Runs cycles until `stop_at_ns` (by the shell's clock) or SIGINT/SIGTERM. `on_ready` is
    /// called once everything is set up, after the first 20 wake-ups (iceoryx2 allocates its
    /// connection state lazily at the first sends; the process switches its allocator to the
    /// static pool there). A subscriber that connects later makes iceoryx2 allocate again; the
    /// process counts and reports that at exit.
    pub fn run(
        &mut self,
        detections: &TopicSubscriber<DetectionList>,
        stop_at_ns: Option<u64>,
        on_ready: &dyn Fn(),
    ) -> Result<WaitSetRunResult, ShellError> {
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| ShellError::WaitSet(std::format!("create: {e:?}")))?;
        let tick = waitset
            .attach_interval(CYCLE)
            .map_err(|e| ShellError::WaitSet(std::format!("interval: {e:?}")))?;
        let deadline =
            Duration::from_nanos(self.cycle.core().config().monitor.detections_max_age_ns);
        let det_guard = waitset
            .attach_deadline(detections.listener(), deadline)
            .map_err(|e| ShellError::WaitSet(std::format!("deadline: {e:?}")))?;
        // The CAN socket (SocketCAN) waits beside the detections: a machine state is acted on
        // when it arrives, not at the next tick. The shm stand-in has no fd and is polled.
        let can_fd = self
            .bus
            .raw_fd()
            .and_then(FileDescriptor::non_owning_new)
            .map(CanFd);
        let can_guard = match &can_fd {
            Some(fd) => Some(
                waitset
                    .attach_notification(fd)
                    .map_err(|e| ShellError::WaitSet(std::format!("CAN fd: {e:?}")))?,
            ),
            None => None,
        };
        log::info!(
            "running: cycle {CYCLE:?}, detections deadline {deadline:?}, CAN {}",
            if can_guard.is_some() {
                "in the WaitSet"
            } else {
                "polled every cycle"
            }
        );
        let clock = self.clock;
        let mut missed_logged = false;
        let mut wakeups = 0u32;
        let on_event = |id: WaitSetAttachmentId<ipc::Service>| {
            // After the first cycles iceoryx2 has set up its connections to the current
            // subscribers (it allocates that state lazily, at the first sends).
            wakeups = wakeups.saturating_add(1);
            if wakeups == WARM_UP_WAKEUPS {
                on_ready();
            }
            if id.has_event_from(&det_guard) {
                detections.drain_events();
                missed_logged = false;
                self.cycle(detections);
            } else if id.has_missed_deadline(&det_guard) {
                if !missed_logged {
                    log::warn!("no detections for {deadline:?}: braking (DETECTIONS_STALE)");
                    missed_logged = true;
                }
                self.cycle(detections);
            } else if id.has_event_from(&tick) {
                self.cycle(detections);
            } else if can_guard.as_ref().is_some_and(|g| id.has_event_from(g)) {
                let _ = self.cycle_on_can(detections);
            }
            match stop_at_ns {
                Some(t) if clock() >= t => CallbackProgression::Stop,
                _ => CallbackProgression::Continue,
            }
        };
        let result = waitset
            .wait_and_process(on_event)
            .map_err(|e| ShellError::WaitSet(std::format!("wait: {e:?}")))?;
        drop(can_guard);
        drop(det_guard);
        drop(tick);
        let _ = self.heartbeat.beat(clock(), ProcessState::Stopping);
        Ok(result)
    }
}

pub mod realtime {
    //! Memory locking and real-time scheduling, when the process is permitted (the process
    //! and the step-time benchmark both use it, so the benchmark measures what runs).

    /// What [`lock_memory_and_raise_priority`] got.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub struct RealtimeStatus {
        /// `mlockall` succeeded.
        pub memory_locked: bool,
        /// The calling thread runs SCHED_FIFO.
        pub fifo: bool,
    }

    /// SCHED_FIFO priority of the safety thread.
    pub const FIFO_PRIORITY: u8 = 80;

    /// The calling thread's page faults so far, (minor, major), from `/proc/thread-self/stat`
    /// (fields 10 and 12, after the command name in parentheses); None where there is no such
    /// file. It reads a file: call it outside the cycles (at start-up and at exit).
    pub fn thread_page_faults() -> Option<(u64, u64)> {
        let stat = super::std::fs::read_to_string("/proc/thread-self/stat").ok()?;
        parse_page_faults(&stat)
    }

    /// (minor, major) page faults of a `/proc/…/stat` line (fields 10 and 12).
    pub fn parse_page_faults(stat: &str) -> Option<(u64, u64)> {
        use process_args::proc_stat::field;
        Some((field(stat, 10)?, field(stat, 12)?))
    }

    /// `mlockall(CURRENT | FUTURE)` (no page fault in a cycle) and SCHED_FIFO for the calling
    /// thread; each says in the log whether it worked.
    pub fn lock_memory_and_raise_priority() -> RealtimeStatus {
        use rustix::mm::{mlockall, MlockAllFlags};
        let memory_locked = mlockall(MlockAllFlags::CURRENT | MlockAllFlags::FUTURE)
            .inspect(|()| log::info!("memory locked (mlockall)"))
            .inspect_err(|e| log::warn!("mlockall not permitted ({e}); running with pageable memory (give CAP_IPC_LOCK or raise RLIMIT_MEMLOCK)"))
            .is_ok();
        let fifo = process_args::realtime::raise_thread_to_fifo(FIFO_PRIORITY)
            .inspect(|()| log::info!("scheduling: SCHED_FIFO"))
            .inspect_err(|e| log::warn!("SCHED_FIFO not permitted ({e}); running with the default scheduler (give CAP_SYS_NICE or an rtprio limit)"))
        .is_ok();
        RealtimeStatus {
            memory_locked,
            fifo,
        }
    }
}

#[cfg(test)]
mod realtime_tests {
    #[test]
    fn page_faults_come_from_fields_10_and_12() {
        // a stat line as the kernel writes it (proc(5)), a command name with a space and a ')'
        let line =
            "4242 (safety core)) S 1 4242 4242 0 -1 4194560 173 0 2 0 5 3 0 0 20 0 1 0 100 1000 50";
        assert_eq!(super::realtime::parse_page_faults(line), Some((173, 2)));
        assert_eq!(super::realtime::parse_page_faults("1 (x) S 1"), None);
        assert!(super::realtime::thread_page_faults().is_some());
    }
}
