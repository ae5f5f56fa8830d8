//! The perception process's work, callable from tests: packets in, a revolution (or a sector
//! window) assembled, detections and the cloud published through iceoryx2 with the data's time
//! of validity.

use crate::detect::{DetectConfig, DetectStats, Detector};
use crate::source::{Assembler, PacketPoints, Revolution, SectorWindow};
use crate::vlp16::{self, PacketError};
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::{
    CoordFrame, Detection, DetectionList, FrameKind, LidarFrame, LidarPoint, DETECTION_CAPACITY,
    LIDAR_FRAME_CAPACITY,
};
use ipc_schema::transport::{self, Ipc, OpenError, PublishError, TopicPublisher};

/// Counters of the process.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Counters {
    /// Revolutions processed.
    pub revolutions: u64,
    /// Incomplete revolutions (the stream's first, started mid-turn) not published.
    pub partial_revolutions: u64,
    /// Detection lists published.
    pub detection_lists: u64,
    /// Clouds published.
    pub clouds: u64,
    /// Packets the decoder refused.
    pub refused_packets: u64,
    /// Publishes that failed.
    pub publish_errors: u64,
    /// Points beyond the cloud capacity (not published).
    pub points_over_capacity: u64,
    /// Last detection run's pipeline statistics.
    pub last: DetectStats,
}

/// Perception's publishers, assembler, sector window and detector.
pub struct Perception {
    asm: Assembler,
    sectors: Option<SectorWindow>,
    det: Detector,
    detections: TopicPublisher<DetectionList>,
    cloud: TopicPublisher<LidarFrame>,
    boxes: [Detection; DETECTION_CAPACITY],
    clock: fn() -> u64,
    /// Counters.
    pub counters: Counters,
}

impl core::fmt::Debug for Perception {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Perception({:?})", self.counters)
    }
}

#[allow(clippy::too_many_arguments)]
fn publish_detections(
    detections: &mut TopicPublisher<DetectionList>,
    boxes: &[Detection; DETECTION_CAPACITY],
    n: usize,
    dropped: u32,
    frame_index: u32,
    tov: u64,
    now: u64,
    c: &mut Counters,
) {
    let r = detections.publish(tov, now, |m| {
        m.frame_index = frame_index;
        m.count = n as u32;
        m.overflow_count = dropped;
        m.boxes[..n].copy_from_slice(&boxes[..n]);
        for b in m.boxes[..n].iter_mut() {
            b.time_of_validity_ns = tov;
        }
    });
    match r {
        Ok(_) => c.detection_lists += 1,
        Err(e) => {
            c.publish_errors += 1;
            log::error!("{e}");
        }
    }
}

impl Perception {
    /// Opens the publishers. With `sector_deg`, detections are published every sector over a
    /// sliding 360° window (clouds stay per revolution); without, once per revolution.
    pub fn open(
        ipc: &Ipc,
        cfg: DetectConfig,
        sector_deg: Option<f32>,
        clock: fn() -> u64,
    ) -> Result<Self, OpenError> {
        Ok(Self {
            asm: Assembler::new(),
            sectors: sector_deg.map(SectorWindow::new),
            det: Detector::new(cfg),
            detections: transport::detections(ipc)?.publisher(SourceId::Perception)?,
            cloud: transport::lidar_cloud(ipc)?.publisher(SourceId::Perception)?,
            boxes: [Detection::default(); DETECTION_CAPACITY],
            clock,
            counters: Counters::default(),
        })
    }

    /// The machine's current envelope (from the latest machine state), or None when there is
    /// no fresh machine state: then the machine's own points are not removed, and the machine
    /// shows up as an object — the safe direction.
    pub fn set_machine_mask(&mut self, mask: Option<crate::mask::MachineMask>) {
        self.det.set_machine_mask(mask);
    }

    /// One UDP payload received at `rx_ns`.
    pub fn on_packet(&mut self, payload: &[u8], rx_ns: u64) -> Result<(), PacketError> {
        let Self {
            asm,
            sectors,
            det,
            detections,
            cloud,
            boxes,
            clock,
            counters,
        } = self;
        // decode once; the sector window and the revolution assembler share the packet
        let (pts, info) = match PacketPoints::decode(payload) {
            Ok(v) => v,
            Err(e) => {
                counters.refused_packets += 1;
                return Err(e);
            }
        };
        let per_sector = sectors.is_some();
        if let Some(w) = sectors.as_mut() {
            w.push_decoded(&pts, info, rx_ns, |sec| {
                let (n, st) = det.detect(
                    sec.points.iter().map(|p| [p.p.x_m, p.p.y_m, p.p.z_m]),
                    boxes,
                );
                counters.last = st;
                publish_detections(
                    detections,
                    boxes,
                    n,
                    st.dropped_boxes,
                    sec.index,
                    sec.rx_ns,
                    clock(),
                    counters,
                );
            });
        }
        asm.push_decoded(&pts, info, rx_ns, |rev| {
            if !rev.complete {
                counters.partial_revolutions += 1;
                return;
            }
            counters.revolutions += 1;
            if !per_sector {
                let (n, st) = det.detect(
                    rev.points.iter().map(|p| [p.p.x_m, p.p.y_m, p.p.z_m]),
                    boxes,
                );
                counters.last = st;
                publish_detections(
                    detections,
                    boxes,
                    n,
                    st.dropped_boxes,
                    rev.index,
                    // like a sector's: valid when the window's last packet arrived
                    rev.end_rx_ns,
                    clock(),
                    counters,
                );
            }
            if let Err(e) = publish_cloud(rev, cloud, *clock, counters) {
                counters.publish_errors += 1;
                log::error!("{e}");
            }
        });
        Ok(())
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
        m.return_mode = vlp16::RETURN_STRONGEST;
        m.product_id = vlp16::PRODUCT_VLP16;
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
