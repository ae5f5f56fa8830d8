//! The perception process's work, callable from tests: packets in; objects streamed out as
//! detection lists ([`crate::stream`]: each object once per revolution, as soon as the sweep
//! has passed it, with its own time) and the cloud published per revolution, through iceoryx2.

use crate::detect::{keep_nearest, DetectConfig};
use crate::stream::{Emit, StreamDetector, StreamStats};
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::{
    CoordFrame, Detection, DetectionList, FrameKind, LidarFrame, LidarPoint, DETECTION_CAPACITY,
    LIDAR_FRAME_CAPACITY,
};
use ipc_schema::transport::{self, Ipc, OpenError, PublishError, TopicPublisher};
use vlp16::packet::{self, PacketError};
use vlp16::source::{Assembler, PacketPoints, Revolution};

/// A list is published at least this often while detection runs, boxes or not (ns): it tells
/// safety-core how far the sweep has looked (its freshness).
pub const KEEPALIVE_NS: u64 = 10_000_000;

/// Counters of the process.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Counters {
    /// Revolutions processed.
    pub revolutions: u64,
    /// Incomplete revolutions (the stream's first, started mid-turn) not published.
    pub partial_revolutions: u64,
    /// Detection lists published.
    pub detection_lists: u64,
    /// Boxes published.
    pub boxes: u64,
    /// Boxes dropped because a list was full (reported in the lists' overflow counts).
    pub overflow_boxes: u64,
    /// Clouds published.
    pub clouds: u64,
    /// Packets the decoder refused.
    pub refused_packets: u64,
    /// Publishes that failed.
    pub publish_errors: u64,
    /// Points beyond the cloud capacity (not published).
    pub points_over_capacity: u64,
    /// The streaming detector's counters.
    pub stream: StreamStats,
}

/// Perception's publishers, assembler and streaming detector.
pub struct Perception {
    asm: Assembler,
    det: StreamDetector,
    emit: Emit,
    detections: TopicPublisher<DetectionList>,
    cloud: TopicPublisher<LidarFrame>,
    boxes: Vec<Detection>,
    out: [Detection; DETECTION_CAPACITY],
    last_list_ns: Option<u64>,
    clock: fn() -> u64,
    /// Counters.
    pub counters: Counters,
}

impl core::fmt::Debug for Perception {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Perception({:?})", self.counters)
    }
}

impl Perception {
    /// Opens the publishers; detections are emitted as `emit` says (clouds per revolution).
    pub fn open(
        ipc: &Ipc,
        cfg: DetectConfig,
        emit: Emit,
        clock: fn() -> u64,
    ) -> Result<Self, OpenError> {
        Ok(Self {
            asm: Assembler::new(),
            det: StreamDetector::new(cfg, emit),
            emit,
            detections: transport::detections(ipc)?.publisher(SourceId::Perception)?,
            cloud: transport::lidar_cloud(ipc)?.publisher(SourceId::Perception)?,
            boxes: Vec::with_capacity(4 * DETECTION_CAPACITY),
            out: [Detection::default(); DETECTION_CAPACITY],
            last_list_ns: None,
            clock,
            counters: Counters::default(),
        })
    }

    /// The machine's current envelope (from the latest machine state), or None when there is
    /// no fresh machine state: then the machine's own points are not removed, and the machine
    /// shows up as an object — the safe direction.
    pub fn set_machine_mask(&mut self, mask: Option<machine_model::envelope::MachineEnvelope>) {
        self.det.set_machine_mask(mask);
    }

    /// One UDP payload received at `rx_ns`.
    pub fn on_packet(&mut self, payload: &[u8], rx_ns: u64) -> Result<(), PacketError> {
        // decode once; the detector and the revolution assembler share the packet
        let (pts, info) = match PacketPoints::decode(payload) {
            Ok(v) => v,
            Err(e) => {
                self.counters.refused_packets += 1;
                return Err(e);
            }
        };
        if let Some(em) = self.det.push(&pts, info, rx_ns) {
            let (index, tov) = (em.index, em.tov_ns);
            self.boxes.extend_from_slice(em.boxes);
            let due = !self.boxes.is_empty()
                || self.emit == Emit::Revolution
                || self
                    .last_list_ns
                    .is_none_or(|t| tov.saturating_sub(t) >= KEEPALIVE_NS);
            if due {
                self.publish_detections(index, tov);
            }
        }
        self.counters.stream = self.det.stats;
        let Self {
            asm,
            cloud,
            clock,
            counters,
            ..
        } = self;
        asm.push_decoded(&pts, info, rx_ns, |rev| {
            if !rev.complete {
                counters.partial_revolutions += 1;
                return;
            }
            counters.revolutions += 1;
            if let Err(e) = publish_cloud(rev, cloud, *clock, counters) {
                counters.publish_errors += 1;
                log::error!("{e}");
            }
        });
        Ok(())
    }

    /// Publishes the boxes closed since the last list (the nearest to the machine when they do
    /// not all fit, the rest counted as overflow).
    fn publish_detections(&mut self, index: u32, tov: u64) {
        let (n, dropped) = keep_nearest(&mut self.boxes, &mut self.out);
        self.boxes.clear();
        let out = &self.out;
        let r = self.detections.publish(tov, (self.clock)(), |m| {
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
                log::error!("{e}");
            }
        }
    }
}

fn publish_cloud(
    rev: &Revolution<'_>,
    cloud: &mut TopicPublisher<LidarFrame>,
    clock: fn() -> u64,
    c: &mut Counters,
) -> Result<(), PublishError> {
    let total = rev.points.len();
    c.points_over_capacity += total.saturating_sub(LIDAR_FRAME_CAPACITY) as u64;
    let first_az = rev.points.first().map_or(0, |p| p.p.azimuth_cdeg);
    let last_az = rev.points.last().map_or(0, |p| p.p.azimuth_cdeg);
    cloud.publish(rev.rx_ns, clock(), |m| {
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
