//! The perception process's work, callable from tests and from a replay: packets in; objects
//! streamed out as detection lists ([`crate::stream`]: each object once per revolution, as soon
//! as the sweep has passed it, with its own time) and the cloud published per revolution.
//! Where the outputs go is an [`Outputs`]: iceoryx2 in the process ([`IpcOutputs`], which also
//! publishes every datagram with the clock reading and machine mask it was processed under, the
//! input journal), a comparison with a recording in `replay --stage perception`.

use crate::detect::{keep_nearest, DetectConfig};
use crate::stream::{Emit, StreamDetector, StreamStats};
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::{
    CoordFrame, Detection, DetectionList, FrameKind, LidarFrame, LidarPacket, LidarPoint,
    DETECTION_CAPACITY, LIDAR_FRAME_CAPACITY, LIDAR_PACKET_CAPACITY,
};
use ipc_schema::transport::{self, Ipc, OpenError, PublishError, TopicPublisher};
use machine_model::config::MachineConfig;
use machine_model::envelope::{EnvelopeBuilder, LINK_RADIUS_M};
use machine_model::kinematics::KinematicsError;
use vlp16::packet::{self, PacketError};
use vlp16::source::{Assembler, PacketPoints, Revolution, SweepCheck, SweepFault};

/// A list is published at least this often while detection runs, boxes or not (ns): it tells
/// safety-core how far the sweep has looked (its freshness).
pub const KEEPALIVE_NS: u64 = 10_000_000;

/// Packets lost to the sweep check (time backward, rotation out of range: their returns are
/// not detected on) within [`SWEEP_GAP_WINDOW_NS`] at which the sweep has holes an object can
/// hide in: the lists are withheld until fewer fall in the window, and safety-core brakes on
/// their age. Fewer (a glitch of a packet or two, 4.8° of sweep each) are a gap the tracker
/// coasts over. A repeated packet (time stalled) loses nothing: it does not count.
pub const SWEEP_GAPS_TO_WITHHOLD: usize = 4;
/// The window of [`SWEEP_GAPS_TO_WITHHOLD`], ns: a revolution at 10 Hz.
pub const SWEEP_GAP_WINDOW_NS: u64 = 100_000_000;

/// The machine state the mask of the machine's own points is built from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaskInput {
    /// Cylinder strokes, m.
    pub stroke_m: [f32; 3],
    /// Swing angle, rad.
    pub swing_rad: f32,
}

/// Where perception's outputs go. Each publish fills a zeroed message in place; an error means
/// it was not published (counted, and the stream goes on).
pub trait Outputs {
    /// The datagram about to be processed at `rx_ns`, under `mask` (None: no machine mask).
    fn packet(
        &mut self,
        datagram: &[u8],
        rx_ns: u64,
        mask: Option<MaskInput>,
    ) -> Result<(), PublishError>;
    /// A detection list with time of validity `tov_ns`.
    fn detections(
        &mut self,
        tov_ns: u64,
        fill: impl FnOnce(&mut DetectionList),
    ) -> Result<(), PublishError>;
    /// A revolution's cloud with time of validity `tov_ns`.
    fn cloud(
        &mut self,
        tov_ns: u64,
        fill: impl FnOnce(&mut LidarFrame),
    ) -> Result<(), PublishError>;
}

/// The process's outputs: the three topics, stamped with `clock`.
pub struct IpcOutputs {
    packets: TopicPublisher<LidarPacket>,
    detections: TopicPublisher<DetectionList>,
    cloud: TopicPublisher<LidarFrame>,
    clock: fn() -> u64,
}

impl core::fmt::Debug for IpcOutputs {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("IpcOutputs")
    }
}

impl IpcOutputs {
    /// Opens the publishers of `lidar_packets`, `detections` and `lidar_cloud`.
    pub fn open(ipc: &Ipc, clock: fn() -> u64) -> Result<Self, OpenError> {
        Ok(Self {
            packets: transport::lidar_packets(ipc)?.publisher(SourceId::Perception)?,
            detections: transport::detections(ipc)?.publisher(SourceId::Perception)?,
            cloud: transport::lidar_cloud(ipc)?.publisher(SourceId::Perception)?,
            clock,
        })
    }

    /// The `detections` publisher, for an output stage built on this one that sends its own
    /// lists (the HIL's faulty perception); the topic admits one publisher.
    pub fn detections_publisher(&mut self) -> &mut TopicPublisher<DetectionList> {
        &mut self.detections
    }

    /// The clock the messages are stamped with.
    pub fn clock(&self) -> fn() -> u64 {
        self.clock
    }
}

/// Fills a journal record of one datagram (the bytes past the capacity are not kept; the length
/// says so).
pub fn fill_packet(m: &mut LidarPacket, datagram: &[u8], mask: Option<MaskInput>) {
    let n = datagram.len().min(LIDAR_PACKET_CAPACITY);
    m.datagram_len = u32::try_from(datagram.len()).unwrap_or(u32::MAX);
    if let (Some(dst), Some(src)) = (m.payload.get_mut(..n), datagram.get(..n)) {
        dst.copy_from_slice(src);
    }
    if let Some(k) = mask {
        m.mask_valid = 1;
        m.mask_stroke_m = k.stroke_m;
        m.mask_swing_rad = k.swing_rad;
    }
}

impl Outputs for IpcOutputs {
    fn packet(
        &mut self,
        datagram: &[u8],
        rx_ns: u64,
        mask: Option<MaskInput>,
    ) -> Result<(), PublishError> {
        self.packets
            .publish(rx_ns, (self.clock)(), |m| fill_packet(m, datagram, mask))
            .map(|_| ())
    }
    fn detections(
        &mut self,
        tov_ns: u64,
        fill: impl FnOnce(&mut DetectionList),
    ) -> Result<(), PublishError> {
        self.detections
            .publish(tov_ns, (self.clock)(), fill)
            .map(|_| ())
    }
    fn cloud(
        &mut self,
        tov_ns: u64,
        fill: impl FnOnce(&mut LidarFrame),
    ) -> Result<(), PublishError> {
        self.cloud.publish(tov_ns, (self.clock)(), fill).map(|_| ())
    }
}

/// Why a datagram was not processed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Refused {
    /// It is not a VLP-16 data packet.
    #[error(transparent)]
    Decode(#[from] PacketError),
    /// It does not continue the sweep (its time or azimuth): nothing of it is detected, so a
    /// persistent fault stops the detection lists and safety-core brakes on their age.
    #[error(transparent)]
    Sweep(#[from] SweepFault),
}

/// Packets refused for not continuing the sweep, by fault.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SweepFaults {
    /// The sensor timestamp did not advance.
    pub time_stalled: u64,
    /// The sensor timestamp went back.
    pub time_backward: u64,
    /// The azimuth advanced at a rate the sensor cannot turn at.
    pub rotation_rate: u64,
}

/// Counters of the process.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Counters {
    /// Revolutions processed.
    pub revolutions: u64,
    /// Incomplete revolutions (the stream's first, started mid-turn) not published.
    pub partial_revolutions: u64,
    /// Detection lists published.
    pub detection_lists: u64,
    /// Detection lists not published because the sweep had holes ([`SWEEP_GAPS_TO_WITHHOLD`]).
    pub lists_withheld: u64,
    /// Boxes published.
    pub boxes: u64,
    /// Boxes dropped because a list was full (reported in the lists' overflow counts).
    pub overflow_boxes: u64,
    /// Clouds published.
    pub clouds: u64,
    /// Packets the decoder refused.
    pub refused_packets: u64,
    /// Decoded packets refused for not continuing the sweep.
    pub sweep_faults: SweepFaults,
    /// Publishes that failed.
    pub publish_errors: u64,
    /// Input-journal records (`lidar_packets`) that could not be published: a replay of this
    /// run cannot be exact.
    pub journal_errors: u64,
    /// Machine states whose mask could not be built (the previous mask stayed).
    pub mask_errors: u64,
    /// Points beyond the cloud capacity (not published).
    pub points_over_capacity: u64,
    /// The streaming detector's counters.
    pub stream: StreamStats,
}

/// Perception's assembler, streaming detector and machine mask, with its outputs.
pub struct Perception<O: Outputs> {
    asm: Assembler,
    sweep: SweepCheck,
    det: StreamDetector,
    emit: Emit,
    masks: EnvelopeBuilder,
    mask_input: Option<MaskInput>,
    outputs: O,
    boxes: Vec<Detection>,
    out: [Detection; DETECTION_CAPACITY],
    last_list_ns: Option<u64>,
    /// Receive times of the last packets lost to the sweep check, a ring.
    sweep_gaps_ns: [u64; SWEEP_GAPS_TO_WITHHOLD],
    sweep_gap_next: usize,
    /// Whether lists are being withheld now (a change of it is logged, five a second).
    withholding: bool,
    withhold_log: process_args::LogBudget,
    /// Failed publishes are logged five a second, the rest counted (the counters have them all).
    publish_log: process_args::LogBudget,
    /// Counters.
    pub counters: Counters,
}

impl<O: Outputs> core::fmt::Debug for Perception<O> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Perception({:?})", self.counters)
    }
}

impl Perception<IpcOutputs> {
    /// The process's perception: publishes through iceoryx2, stamped with `clock`.
    pub fn open(
        ipc: &Ipc,
        cfg: DetectConfig,
        emit: Emit,
        machine: &MachineConfig,
        clock: fn() -> u64,
    ) -> Result<Self, crate::input::InputError> {
        let outputs = IpcOutputs::open(ipc, clock)?;
        Ok(Self::new(cfg, emit, machine, outputs)?)
    }
}

impl<O: Outputs> Perception<O> {
    /// Detections emitted as `emit` says (clouds per revolution), the machine's own points
    /// masked with `machine`'s geometry, everything sent to `outputs`.
    pub fn new(
        cfg: DetectConfig,
        emit: Emit,
        machine: &MachineConfig,
        outputs: O,
    ) -> Result<Self, KinematicsError> {
        Ok(Self {
            asm: Assembler::new(),
            sweep: SweepCheck::default(),
            det: StreamDetector::new(cfg, emit),
            emit,
            masks: EnvelopeBuilder::new(machine, LINK_RADIUS_M)?,
            mask_input: None,
            outputs,
            boxes: Vec::with_capacity(4 * DETECTION_CAPACITY),
            out: [Detection::default(); DETECTION_CAPACITY],
            last_list_ns: None,
            sweep_gaps_ns: [0; SWEEP_GAPS_TO_WITHHOLD],
            sweep_gap_next: 0,
            withholding: false,
            withhold_log: process_args::LogBudget::per_second(),
            publish_log: process_args::LogBudget::per_second(),
            counters: Counters::default(),
        })
    }

    /// The outputs (a replay reads what it compared).
    pub fn outputs(&self) -> &O {
        &self.outputs
    }

    /// The outputs, to take what was collected.
    pub fn outputs_mut(&mut self) -> &mut O {
        &mut self.outputs
    }

    /// The machine state the mask of the machine's own points is built from, or None when
    /// there is no fresh machine state: then nothing is removed and the machine shows up as an
    /// object — the safe direction. A state that gives no envelope leaves the previous mask
    /// and is counted.
    pub fn set_machine_state(&mut self, state: Option<MaskInput>) -> Result<(), KinematicsError> {
        if state == self.mask_input {
            return Ok(());
        }
        let Some(s) = state else {
            self.mask_input = None;
            self.det.set_machine_mask(None);
            return Ok(());
        };
        match self.masks.at(s.stroke_m, s.swing_rad) {
            Ok(mask) => {
                self.mask_input = Some(s);
                self.det.set_machine_mask(Some(mask));
                Ok(())
            }
            Err(e) => {
                self.counters.mask_errors += 1;
                Err(e)
            }
        }
    }

    /// One UDP payload received at `rx_ns`: journaled, decoded, checked for the sweep's
    /// continuity, then detected on and assembled into the revolution's cloud.
    pub fn on_packet(&mut self, payload: &[u8], rx_ns: u64) -> Result<(), Refused> {
        if let Err(e) = self.outputs.packet(payload, rx_ns, self.mask_input) {
            self.counters.journal_errors += 1;
            if self.publish_log.allow(rx_ns) {
                log::error!("input journal: {e}");
            }
        }
        if let Some(n) = self.publish_log.summary(rx_ns) {
            log::error!(
                "{n} more failed publishes, not logged one by one (since the start: {} journal, {} detections or clouds)",
                self.counters.journal_errors,
                self.counters.publish_errors
            );
        }
        // decode once; the detector and the revolution assembler share the packet
        let (pts, info) = match PacketPoints::decode(payload) {
            Ok(v) => v,
            Err(e) => {
                self.counters.refused_packets += 1;
                return Err(e.into());
            }
        };
        if let Err(fault) = self.sweep.check(&info) {
            let f = &mut self.counters.sweep_faults;
            let lost = match fault {
                SweepFault::SensorTimeStalled { .. } => {
                    f.time_stalled += 1;
                    false
                }
                SweepFault::SensorTimeBackward { .. } => {
                    f.time_backward += 1;
                    true
                }
                SweepFault::RotationRate { .. } => {
                    f.rotation_rate += 1;
                    true
                }
            };
            if lost {
                self.sweep_gaps_ns[self.sweep_gap_next] = rx_ns.max(1);
                self.sweep_gap_next = (self.sweep_gap_next + 1) % SWEEP_GAPS_TO_WITHHOLD;
            }
            return Err(fault.into());
        }
        let cut_before = self.det.stats.revolutions_cut;
        if let Some(em) = self.det.push(&pts, info, rx_ns) {
            let (index, tov) = (em.index, em.tov_ns);
            self.boxes.extend_from_slice(em.boxes);
            let due = !self.boxes.is_empty()
                || self.emit == Emit::Revolution
                || self
                    .last_list_ns
                    .is_none_or(|t| tov.saturating_sub(t) >= KEEPALIVE_NS);
            if due {
                if self.sweep_has_holes(rx_ns) {
                    self.boxes.clear();
                    self.counters.lists_withheld += 1;
                } else {
                    self.publish_detections(index, tov);
                }
            }
        }
        self.counters.stream = self.det.stats;
        if self.det.stats.revolutions_cut > cut_before {
            log::warn!(
                "no full turn of the sensor in {} ms: detection paused until the azimuth wraps ({} times so far)",
                vlp16::source::MAX_REVOLUTION_NS / 1_000_000,
                self.det.stats.revolutions_cut
            );
        }
        let Self {
            asm,
            outputs,
            counters,
            publish_log,
            ..
        } = self;
        asm.push_decoded(&pts, info, rx_ns, |rev| {
            if !rev.complete {
                counters.partial_revolutions += 1;
                return;
            }
            counters.revolutions += 1;
            if let Err(e) = publish_cloud(rev, outputs, counters) {
                counters.publish_errors += 1;
                if publish_log.allow(rx_ns) {
                    log::error!("cloud: {e}");
                }
            }
        });
        Ok(())
    }

    /// Whether [`SWEEP_GAPS_TO_WITHHOLD`] packets were lost to the sweep check within
    /// [`SWEEP_GAP_WINDOW_NS`] before `now_ns` (the ring's oldest is that recent); logs when
    /// withholding starts and ends.
    fn sweep_has_holes(&mut self, now_ns: u64) -> bool {
        let oldest = self.sweep_gaps_ns[self.sweep_gap_next];
        let holes = oldest > 0 && now_ns.saturating_sub(oldest) <= SWEEP_GAP_WINDOW_NS;
        if holes != self.withholding {
            self.withholding = holes;
            if !self.withhold_log.allow(now_ns) {
                return holes;
            }
            if holes {
                log::warn!(
                    "detection lists withheld: {SWEEP_GAPS_TO_WITHHOLD} packets lost to the sweep check within {} ms (out of order or off the sweep; since the start {:?}); safety-core brakes on the lists' age",
                    SWEEP_GAP_WINDOW_NS / 1_000_000,
                    self.counters.sweep_faults
                );
            } else {
                log::info!(
                    "detection lists resumed ({} withheld since the start)",
                    self.counters.lists_withheld
                );
            }
        }
        holes
    }

    /// Returns held now (the detector's and the cloud's revolution): bounded by a revolution's
    /// worth whatever the stream does.
    pub fn buffered_points(&self) -> usize {
        self.det.buffered_points() + self.asm.buffered_points()
    }

    /// Publishes the boxes closed since the last list (the nearest to the machine when they do
    /// not all fit, the rest counted as overflow).
    fn publish_detections(&mut self, index: u32, tov: u64) {
        let (n, dropped) = keep_nearest(&mut self.boxes, &mut self.out);
        self.boxes.clear();
        let out = &self.out;
        let r = self.outputs.detections(tov, |m| {
            m.frame_index = index;
            m.count = n as u32;
            m.overflow_count = dropped;
            m.boxes[..n].copy_from_slice(&out[..n]);
        });
        match r {
            Ok(_) => {
                self.counters.detection_lists += 1;
                self.counters.boxes += n as u64;
                self.counters.overflow_boxes += u64::from(dropped);
                self.last_list_ns = Some(tov);
            }
            Err(e) => {
                self.counters.publish_errors += 1;
                if self.publish_log.allow(tov) {
                    log::error!("detections: {e}");
                }
            }
        }
    }
}

fn publish_cloud(
    rev: &Revolution<'_>,
    outputs: &mut impl Outputs,
    c: &mut Counters,
) -> Result<(), PublishError> {
    let total = rev.points.len();
    c.points_over_capacity += total.saturating_sub(LIDAR_FRAME_CAPACITY) as u64;
    let first_az = rev.points.first().map_or(0, |p| p.p.azimuth_cdeg);
    let last_az = rev.points.last().map_or(0, |p| p.p.azimuth_cdeg);
    outputs.cloud(rev.rx_ns, |m| {
        m.revolution = rev.index;
        m.kind = FrameKind::Revolution as u8;
        m.frame = CoordFrame::Sensor as u8;
        m.return_mode = packet::RETURN_STRONGEST;
        m.product_id = packet::PRODUCT_VLP16;
        m.start_azimuth_rad = (f32::from(first_az) * 0.01)
            .to_radians()
            .min(core::f32::consts::TAU);
        m.end_azimuth_rad = (f32::from(last_az) * 0.01)
            .to_radians()
            .min(core::f32::consts::TAU);
        let mut k = 0usize;
        for (slot, p) in m.points.iter_mut().zip(rev.points.iter()) {
            *slot = LidarPoint {
                x_m: p.p.x_m,
                y_m: p.p.y_m,
                z_m: p.p.z_m,
                time_offset_ns: p.time_offset_ns.min(u64::from(u32::MAX)) as u32,
                intensity: p.p.intensity,
                ring: p.p.ring,
                _reserved: [0; 2],
            };
            k += 1;
        }
        m.point_count = k as u32;
    })?;
    c.clouds += 1;
    Ok(())
}
