//! Streaming detection: each object once per revolution, as soon as the sweep has passed it,
//! stamped with its own time.
//!
//! The VLP-16 sweeps its 16 lasers around in azimuth; points arrive in azimuth order, a packet
//! (4.8° at 10 Hz) every 1.33 ms. The detector works on what is new:
//! 1. each packet's returns go to the machine frame, through the region of interest and the
//!    machine's mask, and are classified as ground or obstacle at once against the zone planes
//!    fitted on the previous revolution ([`crate::ground`]; the ground does not change in
//!    0.1 s, the bucket that does change it is masked). A zone bin's sector is a wedge of the
//!    beam's azimuth (for a level sensor the batch detector's wedges, turned by the yaw). The revolution's points are kept to
//!    fit the next revolution's planes when the azimuth wraps. Nothing is detected before the
//!    first full revolution has been fitted.
//! 2. at each emission step (every packet, every so many degrees, or once per revolution: a
//!    latency choice, not a cost multiplier) the obstacle points that are new and those of the
//!    clusters still *open* at the leading edge are clustered together ([`crate::cluster`]):
//!    new points join, extend or merge the open clusters, or start new ones.
//! 3. a point can no longer gain a neighbour once the sweep is past it by the clustering reach:
//!    every future point lies at a sensor azimuth beyond the sweep, so it is at least
//!    `ρ·sin(Δα)` away from a point at horizontal range `ρ` (sensor frame) that the sweep passed
//!    `Δα` ago; with the reach `R` (0.4 m for a level mount; for a tilted one the vertical
//!    tolerance's share too), the point is done after `Δα = asin(R/ρ)` (+0.2° for the azimuth
//!    interpolation). A cluster none of whose points can gain a neighbour is *closed*: it cannot
//!    grow, and it becomes a box, once. The points of open clusters stay only while they can
//!    still link; a cluster spanning 300° of sweep (a ring around the sensor) is closed then,
//!    so that a revolution's points never join the next revolution's.
//!
//! ## Time of validity
//! Each point's time is its firing time on the host's clock: the sensor's firing time (packet
//! timestamp + the firing's offset in the packet) plus the sensor-to-host offset, estimated as
//! the smallest `rx − last firing` seen (a minimum-delay filter: a packet that waited in a
//! queue does not make its points later; the estimate may drift up by 100 ppm, the clocks'
//! worst relative drift; a packet 50 ms later than the estimate is a jump of the sensor's clock,
//! and the estimate starts again from it). A box's time is the middle of its first and last firing: the box is
//! the extent of its points, so its centre is where the sweep was half-way across the object.
//! The median of the firing times would move with the density of returns across the object,
//! the last firing would stamp the box up to the object's sweep time (a person at 2 m: 4 ms)
//! late. A list's time is the firing time of the newest return examined: every object the
//! sweep had passed by then is in this list or an earlier one.
//!
//! ## Where a person stands
//! A LiDAR sees the near side of a body: the box of a person facing it is the front surface,
//! its centre up to half a body depth too near. For a person-sized cluster (at most 1.2 m
//! across the line of sight, level mount) the centre is put at the nearest return's range plus
//! half the width across the line of sight, along the line of sight through the cluster's
//! angular middle (half the seen depth instead, if more depth is seen than width): exact for a
//! round or square body seen from any side (its depth along the line of sight equals its width
//! across it), and the box is grown, centred there, to hold every return. Larger clusters (vehicles) keep their visible box: their depth is not their
//! width, and the near side is the side that matters to the swing.

use crate::cluster::{vertical_tolerance_m, Clusterer, Grid, KeyedPoint};
use crate::detect::{box_of, is_object, to_machine_in_roi, DetectConfig, GroundModel};
use crate::ground::{GroundFit, ZoneBins};
use ipc_schema::msg::Detection;
use vlp16::packet::PacketInfo;
use vlp16::source::{PacketPoints, SensorClock, MAX_REVOLUTION_NS, MAX_REVOLUTION_POINTS};

/// When the detector emits what closed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Emit {
    /// After every packet (1.33 ms at 10 Hz): the least latency.
    Packet,
    /// At the first packet past every multiple of this many degrees of sweep.
    EveryDeg(f32),
    /// Once per revolution, when the azimuth wraps.
    Revolution,
}

impl Emit {
    /// `packet`, `revolution` or a number of degrees in (0, 360].
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "packet" => Ok(Self::Packet),
            "revolution" => Ok(Self::Revolution),
            deg => match deg.parse::<f32>() {
                Ok(d) if d > 0.0 && d <= 360.0 => Ok(Self::EveryDeg(d)),
                _ => Err(format!(
                    "`{deg}` is none of `packet`, `revolution` or a number of degrees in (0, 360]"
                )),
            },
        }
    }
}

/// What the detector did (counters since the start).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamStats {
    /// Returns in the region of interest.
    pub roi_points: u64,
    /// Of those, the machine's own.
    pub masked_points: u64,
    /// Of those, ground.
    pub ground_points: u64,
    /// Obstacle points.
    pub obstacle_points: u64,
    /// Returns before the first full revolution's ground fit (not classified).
    pub waiting_points: u64,
    /// Emission steps.
    pub steps: u64,
    /// Clusters closed.
    pub closed_clusters: u64,
    /// Boxes (closed clusters within the size limits).
    pub boxes: u64,
    /// Clusters closed because they spanned 300° of sweep.
    pub forced_closes: u64,
    /// Jumps of the sensor's clock back (a restart, a replay from its start): the
    /// sensor-to-host offset started again (the open clusters were dropped at each).
    pub clock_jumps: u64,
    /// Packets later than the sensor-to-host offset says by more than [`CLOCK_JUMP_NS`] while
    /// the sensor's time went on: late (a link or a receiver that held them), stamped on the
    /// offset so that their age shows, never taken as a new offset.
    pub late_packets: u64,
    /// Revolutions cut at [`MAX_REVOLUTION_NS`] or [`MAX_REVOLUTION_POINTS`] without a wrap:
    /// the sweep was lost (detection paused until the azimuth wraps again).
    pub revolutions_cut: u64,
    /// Ground fits (one per revolution).
    pub ground_fits: u64,
    /// Largest number of open points at a step.
    pub max_open_points: u32,
    /// Points clustered over all steps (an open point counts at every step it is open in):
    /// the clustering's work.
    pub clustered_points: u64,
}

/// One emission: the boxes that closed since the last one.
#[derive(Debug)]
pub struct Emission<'a> {
    /// Step counter.
    pub index: u32,
    /// Firing time (host clock) of the newest return examined, ns.
    pub tov_ns: u64,
    /// The boxes, in closing order.
    pub boxes: &'a [Detection],
}

/// A new obstacle point, with what its cluster's summary takes from it.
#[derive(Debug, Clone, Copy)]
struct OpenPoint {
    /// Machine frame, m, with its voxel key and vertical tolerance.
    k: KeyedPoint,
    /// Firing time, host clock, ns.
    t_ns: u64,
    /// Unwrapped sensor azimuth, 0.01°.
    az: i64,
    /// The sweep must pass this azimuth before the point can no longer link.
    close_az: i64,
    /// Horizontal range from the sensor, m.
    range_m: f32,
}

const NONE: u32 = u32::MAX;

/// What a point needs while it is open: when it stops being able to link, its cluster (and,
/// while new, its index among the step's new points).
#[derive(Debug, Clone, Copy)]
struct Meta {
    close_az: i64,
    cluster: u32,
    fresh: u32,
}

/// A cluster still open at the sweep's edge: what its points have given so far.
#[derive(Debug, Clone, Copy)]
struct OpenCluster {
    count: u32,
    lo: [f32; 3],
    hi: [f32; 3],
    t_first_ns: u64,
    t_last_ns: u64,
    az_first: i64,
    az_min: i64,
    az_max: i64,
    near_m: f32,
    far_m: f32,
    alive: bool,
    /// Points still able to link, counted at each step.
    active: u32,
}

impl OpenCluster {
    fn of(q: &OpenPoint) -> Self {
        Self {
            count: 1,
            lo: q.k.p,
            hi: q.k.p,
            t_first_ns: q.t_ns,
            t_last_ns: q.t_ns,
            az_first: q.az,
            az_min: q.az,
            az_max: q.az,
            near_m: q.range_m,
            far_m: q.range_m,
            alive: true,
            active: 0,
        }
    }

    fn add(&mut self, q: &OpenPoint) {
        self.merge(&Self::of(q));
    }

    fn merge(&mut self, o: &Self) {
        self.count += o.count;
        for a in 0..3 {
            self.lo[a] = self.lo[a].min(o.lo[a]);
            self.hi[a] = self.hi[a].max(o.hi[a]);
        }
        self.t_first_ns = self.t_first_ns.min(o.t_first_ns);
        self.t_last_ns = self.t_last_ns.max(o.t_last_ns);
        self.az_first = self.az_first.min(o.az_first);
        self.az_min = self.az_min.min(o.az_min);
        self.az_max = self.az_max.max(o.az_max);
        self.near_m = self.near_m.min(o.near_m);
        self.far_m = self.far_m.max(o.far_m);
    }
}

/// A cluster spanning this much sweep is closed (0.01°): a revolution never joins the next.
const MAX_SPAN_CDEG: i64 = 30_000;
/// A packet this much later than the sensor-to-host offset says (ns) is either a jump of the
/// sensor's clock back — its time before the packet before's: the estimate starts again from it
/// — or, when the sensor's time went on, a late packet, stamped on the estimate so that its age
/// shows (a delay taken as a new offset would make old data look fresh). A packet late by less
/// is stamped on the estimate too, which is a minimum.
pub const CLOCK_JUMP_NS: i64 = 50_000_000;
/// Largest sweep of one clustering sub-step, 0.01°.
const QUARTER_CDEG: i64 = 9_000;
/// Azimuth margin of the closing test, 0.01° (the firing azimuths are interpolated).
const CLOSE_MARGIN_CDEG: i64 = 20;
/// Largest width across the line of sight of a "person-sized" cluster, m.
const PERSON_WIDTH_MAX_M: f32 = 1.2;
/// Largest tilt of the sensor's axis from the vertical for which sensor azimuths are machine
/// azimuths (the visible-surface correction needs that), rad.
const LEVEL_TILT_MAX_RAD: f32 = 0.087;

/// The streaming detector with its reusable buffers.
#[derive(Debug)]
pub struct StreamDetector {
    cfg: DetectConfig,
    emit: Emit,
    rot: [[f32; 3]; 3],
    bins: ZoneBins,
    ground: GroundFit,
    mask: Option<machine_model::envelope::MachineEnvelope>,
    /// Horizontal reach of a point's possible neighbours in the sensor frame, m.
    reach_m: f32,
    /// The sensor's axis is vertical (within 5°).
    level: bool,
    // the revolution being collected for the next ground fit
    rev_pts: Vec<[f32; 3]>,
    rev_bins: Vec<u32>,
    rev_full: bool,
    /// Sensor time of the collected revolution's first return, ns.
    rev_start_sensor_ns: Option<u64>,
    /// The revolution was cut: the sweep is lost until the azimuth wraps (nothing is emitted,
    /// no obstacle point kept).
    sweep_lost: bool,
    // the sweep
    clock: SensorClock,
    host_offset_ns: Option<i64>,
    last_firing_sensor_ns: u64,
    last_az: Option<u16>,
    turns: i64,
    wrapped_in_packet: bool,
    frontier_az: i64,
    frontier_ns: u64,
    next_step_az: i64,
    // clustering: the open points (key order), as keyed points and their clusters
    open_k: Vec<KeyedPoint>,
    open_meta: Vec<Meta>,
    /// Obstacle points since the last step, in azimuth order.
    pending: Vec<OpenPoint>,
    /// The part of `pending` a sub-step clusters.
    fresh: Vec<OpenPoint>,
    /// (key, index in `fresh`), sorted.
    fresh_order: Vec<(u64, u32)>,
    /// A sub-step's points, open and new, in key order.
    merged_k: Vec<KeyedPoint>,
    merged_meta: Vec<Meta>,
    /// The open points among them: (index in `merged_k`, open cluster).
    old: Vec<(u32, u32)>,
    labels: Vec<u32>,
    grid: Grid,
    clusterer: Clusterer,
    clusters: Vec<OpenCluster>,
    free: Vec<u32>,
    /// Slots freed by this step's merges: reusable only from the next step (a point may still
    /// name the merged cluster until it is resolved to the root).
    freed: Vec<u32>,
    parent: Vec<u32>,
    comp_cluster: Vec<u32>,
    // output
    closed: Vec<Detection>,
    steps: u32,
    /// Counters.
    pub stats: StreamStats,
}

fn find(parent: &mut [u32], mut k: u32) -> u32 {
    while parent[k as usize] != k {
        let up = parent[parent[k as usize] as usize];
        parent[k as usize] = up;
        k = up;
    }
    k
}

impl StreamDetector {
    /// A detector emitting as `emit` says. The ground model is the zone model whatever
    /// `cfg.ground` says (the one-plane model has no bins to stream).
    pub fn new(cfg: DetectConfig, emit: Emit) -> Self {
        let cfg = DetectConfig {
            ground: GroundModel::Zones,
            ..cfg
        };
        let rot = cfg.mount.rotation();
        // the sensor's z axis in the machine frame: its tilt from the vertical
        let tilt = rot[2][2].clamp(-1.0, 1.0).acos();
        let tol = cfg.cluster_tolerance_m.max(0.01);
        let tol_z_max = vertical_tolerance_m(tol, cfg.roi_radius_m);
        Self {
            reach_m: tol + tol_z_max * tilt.sin(),
            level: tilt <= LEVEL_TILT_MAX_RAD,
            bins: ZoneBins::new(&cfg),
            ground: GroundFit::default(),
            mask: None,
            rot,
            cfg,
            emit,
            rev_pts: Vec::with_capacity(32_768),
            rev_bins: Vec::with_capacity(32_768),
            rev_full: false,
            rev_start_sensor_ns: None,
            sweep_lost: false,
            clock: SensorClock::default(),
            host_offset_ns: None,
            last_firing_sensor_ns: 0,
            last_az: None,
            turns: 0,
            wrapped_in_packet: false,
            frontier_az: 0,
            frontier_ns: 0,
            next_step_az: i64::MIN,
            open_k: Vec::new(),
            open_meta: Vec::new(),
            pending: Vec::new(),
            fresh: Vec::new(),
            fresh_order: Vec::new(),
            merged_k: Vec::new(),
            merged_meta: Vec::new(),
            old: Vec::new(),
            labels: Vec::new(),
            grid: Grid::new(
                cfg.cluster_tolerance_m,
                [cfg.mount.position_m[0], cfg.mount.position_m[1]],
            ),
            clusterer: Clusterer::default(),
            clusters: Vec::new(),
            free: Vec::new(),
            freed: Vec::new(),
            parent: Vec::new(),
            comp_cluster: Vec::new(),
            closed: Vec::new(),
            steps: 0,
            stats: StreamStats::default(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &DetectConfig {
        &self.cfg
    }

    /// The machine's envelope to remove from the next returns (None: no machine state).
    pub fn set_machine_mask(&mut self, mask: Option<machine_model::envelope::MachineEnvelope>) {
        self.mask = mask;
    }

    /// Whether the ground has been fitted on a full revolution (detection runs).
    pub fn running(&self) -> bool {
        self.ground.ready()
    }

    /// Open points and clusters now (the work carried to the next step).
    pub fn open_sizes(&self) -> (usize, usize) {
        (
            self.open_k.len(),
            self.clusters.iter().filter(|c| c.alive).count(),
        )
    }

    /// Feeds one decoded packet received at `rx_ns` (host clock); returns the emission when
    /// this packet ends an emission step and detection is running.
    pub fn push(
        &mut self,
        pts: &PacketPoints,
        info: PacketInfo,
        rx_ns: u64,
    ) -> Option<Emission<'_>> {
        let packet_ns = self.clock.packet_us(info.timestamp_us).saturating_mul(1000);
        let last_offset = pts.iter().map(|p| p.time_offset_ns).max().unwrap_or(0);
        let last_firing = packet_ns.saturating_add(u64::from(last_offset));
        // minimum-delay estimate of host − sensor
        let sample = rx_ns as i64 - last_firing as i64;
        let drift = (last_firing.saturating_sub(self.last_firing_sensor_ns) / 10_000) as i64;
        let went_back = last_firing < self.last_firing_sensor_ns;
        self.host_offset_ns = Some(match self.host_offset_ns {
            // later than the estimate by more than a clock jump's threshold, and the sensor's
            // clock went back (a restart, a replay from its start): start again; what is open
            // was stamped on the old offset and cannot join what comes now
            Some(o) if sample > o + drift + CLOCK_JUMP_NS && went_back => {
                self.stats.clock_jumps += 1;
                self.drop_open();
                sample
            }
            // as late, with the sensor's time going on: the packet is late, not the clock
            Some(o) if sample > o + drift + CLOCK_JUMP_NS => {
                self.stats.late_packets += 1;
                o + drift
            }
            Some(o) if self.last_firing_sensor_ns > 0 => (o + drift).min(sample),
            _ => sample,
        });
        self.last_firing_sensor_ns = last_firing;
        let offset = self.host_offset_ns.unwrap_or(sample);
        self.wrapped_in_packet = false;
        for p in pts.iter() {
            if let Some(last) = self.last_az {
                if p.azimuth_cdeg + 18_000 < last {
                    self.wrap();
                }
            }
            self.last_az = Some(p.azimuth_cdeg);
            let az = self.turns * 36_000 + i64::from(p.azimuth_cdeg);
            let sensor_ns = packet_ns.saturating_add(u64::from(p.time_offset_ns));
            let start = *self.rev_start_sensor_ns.get_or_insert(sensor_ns);
            if sensor_ns.saturating_sub(start) > MAX_REVOLUTION_NS
                || self.rev_pts.len() >= MAX_REVOLUTION_POINTS
            {
                self.cut_revolution(sensor_ns);
            }
            let t_ns = (sensor_ns as i64 + offset).max(0) as u64;
            self.frontier_az = az;
            self.frontier_ns = self.frontier_ns.max(t_ns);
            let Some(m) = to_machine_in_roi(&self.cfg, &self.rot, [p.x_m, p.y_m, p.z_m]) else {
                continue;
            };
            self.stats.roi_points += 1;
            if self.mask.is_some_and(|k| k.contains(m)) {
                self.stats.masked_points += 1;
                continue;
            }
            let [tx, ty, _] = self.cfg.mount.position_m;
            let range_m = ((m[0] - tx).powi(2) + (m[1] - ty).powi(2)).sqrt();
            let bin = self.bins.bin_of_beam(range_m, p.azimuth_cdeg);
            self.rev_pts.push(m);
            self.rev_bins.push(bin);
            if !self.ground.ready() || self.sweep_lost {
                self.stats.waiting_points += 1;
                continue;
            }
            if self.ground.height_above(bin, &m) <= self.cfg.ground_threshold_m {
                self.stats.ground_points += 1;
                continue;
            }
            self.stats.obstacle_points += 1;
            // distance from the sensor's own axis (sensor frame)
            let rho = (p.x_m * p.x_m + p.y_m * p.y_m).sqrt();
            let reach_cdeg = if self.reach_m < rho {
                ((self.reach_m / rho).asin().to_degrees() * 100.0).ceil() as i64
            } else {
                36_000
            };
            self.pending.push(OpenPoint {
                k: self.grid.keyed(m),
                t_ns,
                az,
                close_az: az + reach_cdeg + CLOSE_MARGIN_CDEG,
                range_m,
            });
        }
        let due = match self.emit {
            Emit::Packet => true,
            Emit::Revolution => self.wrapped_in_packet,
            Emit::EveryDeg(d) => {
                let step = ((d.clamp(0.1, 360.0) * 100.0) as i64).max(1);
                if self.frontier_az >= self.next_step_az {
                    self.next_step_az = (self.frontier_az / step + 1) * step;
                    true
                } else {
                    false
                }
            }
        };
        if !due || !self.ground.ready() || self.sweep_lost {
            return None;
        }
        self.step();
        self.steps = self.steps.wrapping_add(1);
        Some(Emission {
            index: self.steps,
            tov_ns: self.frontier_ns,
            boxes: &self.closed,
        })
    }

    /// The azimuth wrapped: the revolution just completed fits the next one's ground.
    fn wrap(&mut self) {
        self.turns += 1;
        self.wrapped_in_packet = true;
        if self.rev_full {
            self.ground.fit_global(&self.rev_pts, &self.cfg);
            self.ground
                .fit_zones(&self.rev_pts, &self.rev_bins, &self.cfg);
            self.stats.ground_fits += 1;
        }
        self.rev_pts.clear();
        self.rev_bins.clear();
        self.rev_full = true;
        self.rev_start_sensor_ns = None;
        self.sweep_lost = false;
    }

    /// The revolution has lasted [`MAX_REVOLUTION_NS`] or holds [`MAX_REVOLUTION_POINTS`]
    /// without the azimuth wrapping (a sweep that creeps over gaps too long for the sweep check
    /// to tell its rate): the sweep is lost. Its points are dropped (they fit no ground, nor does
    /// the part-turn after them), and so are the open and waiting obstacle points: nothing is
    /// emitted until the azimuth wraps, so the lists stop (safety-core brakes on their age)
    /// instead of claiming a look at a scene that was not swept, and nothing grows without bound.
    fn cut_revolution(&mut self, sensor_ns: u64) {
        self.stats.revolutions_cut += 1;
        self.sweep_lost = true;
        self.rev_pts.clear();
        self.rev_bins.clear();
        self.rev_full = false;
        self.rev_start_sensor_ns = Some(sensor_ns);
        self.drop_open();
    }

    /// Drops the obstacle points waiting for a step and the open clusters (their boxes are not
    /// emitted).
    fn drop_open(&mut self) {
        self.pending.clear();
        self.open_k.clear();
        self.open_meta.clear();
        for (k, c) in self.clusters.iter_mut().enumerate() {
            if c.alive {
                c.alive = false;
                self.free.push(k as u32);
            }
        }
    }

    /// Returns held now: the revolution collected for the next ground fit, the obstacle points
    /// waiting for the next step and the open ones (each bounded by a revolution's worth).
    pub fn buffered_points(&self) -> usize {
        self.rev_pts.len() + self.pending.len() + self.open_k.len()
    }

    fn alloc_cluster(&mut self, q: &OpenPoint) -> u32 {
        let c = OpenCluster::of(q);
        match self.free.pop() {
            Some(k) => {
                self.clusters[k as usize] = c;
                self.parent[k as usize] = k;
                k
            }
            None => {
                self.clusters.push(c);
                self.parent.push(self.clusters.len() as u32 - 1);
                self.clusters.len() as u32 - 1
            }
        }
    }

    /// One emission step: cluster the new points with the open ones, close what can no longer
    /// grow into `closed`. A step covering more than a quarter turn (the revolution mode) is
    /// done in quarter-turn sub-steps, so that an open point has always retired (within its
    /// reach, at most 90°) before the sweep comes round to it again: a revolution's points
    /// never join the next revolution's.
    fn step(&mut self) {
        self.stats.steps += 1;
        self.closed.clear();
        let mut a = 0;
        while a < self.pending.len() {
            let start = self.pending[a].az;
            let mut b = a;
            while b < self.pending.len() && self.pending[b].az - start <= QUARTER_CDEG {
                b += 1;
            }
            // the sub-step's sweep reached its last point (or, for the last, the frontier)
            let frontier = if b < self.pending.len() {
                self.pending[b - 1].az
            } else {
                self.frontier_az
            };
            self.fresh.clear();
            self.fresh.extend_from_slice(&self.pending[a..b]);
            self.sub_step(frontier);
            a = b;
        }
        if self.pending.is_empty() {
            self.sub_step(self.frontier_az);
        }
        self.pending.clear();
    }

    fn sub_step(&mut self, frontier: i64) {
        // the step's points in key order: the open ones are kept sorted, the new ones sorted
        // here and merged in (the open points' keys and tolerances were computed once)
        // (sorting keys and indices, not the points: a point is 56 bytes to move)
        self.fresh_order.clear();
        self.fresh_order.extend(
            self.fresh
                .iter()
                .enumerate()
                .map(|(i, q)| (q.k.key, i as u32)),
        );
        self.fresh_order.sort_unstable_by_key(|e| e.0);
        self.merged_k.clear();
        self.merged_meta.clear();
        self.old.clear();
        let (mut a, mut b) = (0, 0);
        while a < self.open_k.len() || b < self.fresh_order.len() {
            let take_old = b >= self.fresh_order.len()
                || (a < self.open_k.len() && self.open_k[a].key <= self.fresh_order[b].0);
            if take_old {
                let m = self.open_meta[a];
                self.old.push((self.merged_k.len() as u32, m.cluster));
                self.merged_k.push(self.open_k[a]);
                self.merged_meta.push(m);
                a += 1;
            } else {
                let f = self.fresh_order[b].1;
                let q = &self.fresh[f as usize];
                self.merged_k.push(q.k);
                self.merged_meta.push(Meta {
                    close_az: q.close_az,
                    cluster: NONE,
                    fresh: f,
                });
                b += 1;
            }
        }
        self.stats.clustered_points += self.merged_k.len() as u64;
        let n_comp = self.clusterer.components_sorted(
            &self.grid,
            &self.merged_k,
            &self.old,
            &mut self.labels,
        ) as usize;
        self.comp_cluster.clear();
        self.comp_cluster.resize(n_comp, NONE);
        for (k, c) in self.clusters.iter().enumerate() {
            if c.alive {
                self.parent[k] = k as u32;
            }
        }
        // the open points tie their components to their clusters, merging clusters that a new
        // point now connects
        for &(i, cluster) in &self.old {
            let l = self.labels[i as usize] as usize;
            let k = find(&mut self.parent, cluster);
            match self.comp_cluster[l] {
                NONE => self.comp_cluster[l] = k,
                root => {
                    let root = find(&mut self.parent, root);
                    if root != k {
                        let merged = self.clusters[k as usize];
                        self.clusters[root as usize].merge(&merged);
                        self.clusters[k as usize].alive = false;
                        self.parent[k as usize] = root;
                        self.freed.push(k);
                    }
                }
            }
        }
        // the new points join their component's cluster or start one
        for i in 0..self.merged_meta.len() {
            let m = self.merged_meta[i];
            if m.cluster != NONE {
                continue;
            }
            let l = self.labels[i] as usize;
            let q = self.fresh[m.fresh as usize];
            let k = match self.comp_cluster[l] {
                NONE => {
                    let k = self.alloc_cluster(&q);
                    self.comp_cluster[l] = k;
                    k
                }
                root => {
                    let k = find(&mut self.parent, root);
                    self.clusters[k as usize].add(&q);
                    k
                }
            };
            self.merged_meta[i].cluster = k;
        }
        // the points that can still link stay open (still in key order)
        for c in self.clusters.iter_mut() {
            c.active = 0;
        }
        self.open_k.clear();
        self.open_meta.clear();
        for (k, m) in self.merged_k.iter().zip(self.merged_meta.iter()) {
            let cluster = find(&mut self.parent, m.cluster);
            let c = &mut self.clusters[cluster as usize];
            if m.close_az > frontier && frontier - c.az_first < MAX_SPAN_CDEG {
                c.active += 1;
                self.open_k.push(*k);
                self.open_meta.push(Meta {
                    close_az: m.close_az,
                    cluster,
                    fresh: NONE,
                });
            }
        }
        self.fresh.clear();
        self.stats.max_open_points = self.stats.max_open_points.max(self.open_k.len() as u32);
        // a cluster none of whose points can link is closed: its box, once
        for k in 0..self.clusters.len() {
            if !self.clusters[k].alive || self.clusters[k].active > 0 {
                continue;
            }
            let c = self.clusters[k];
            if frontier - c.az_first >= MAX_SPAN_CDEG {
                self.stats.forced_closes += 1;
            }
            self.clusters[k].alive = false;
            self.freed.push(k as u32);
            self.stats.closed_clusters += 1;
            if is_object(&self.cfg, c.count, c.lo, c.hi) {
                let b = self.box_of(&c);
                self.closed.push(b);
                self.stats.boxes += 1;
            }
        }
        self.free.append(&mut self.freed);
    }

    /// The box of a closed cluster, its time the middle of its first and last firing, its
    /// centre moved behind the visible surface for a person-sized cluster (module docs).
    fn box_of(&self, c: &OpenCluster) -> Detection {
        let tov = c.t_first_ns + (c.t_last_ns - c.t_first_ns) / 2;
        let mut b = box_of(c.count, c.lo, c.hi, tov);
        if !self.level {
            return b;
        }
        let span_rad = ((c.az_max - c.az_min) as f32 * 0.01).to_radians();
        let across_m = 2.0 * c.near_m * (0.5 * span_rad).sin();
        if !(across_m > 0.0 && across_m <= PERSON_WIDTH_MAX_M) {
            return b;
        }
        // the line of sight through the angular middle, in the machine frame
        let mid = ((c.az_min + c.az_max) as f64 * 0.5 * 0.01).to_radians() as f32;
        let s = [mid.cos(), -mid.sin(), 0.0];
        let r = &self.rot;
        let d = [
            r[0][0] * s[0] + r[0][1] * s[1],
            r[1][0] * s[0] + r[1][1] * s[1],
        ];
        let len = (d[0] * d[0] + d[1] * d[1]).sqrt();
        if len <= 0.0 {
            return b;
        }
        // the body's depth along the line of sight taken as its width across it, unless more
        // of it is seen
        let range = c.near_m + 0.5 * across_m.max(c.far_m - c.near_m);
        let [tx, ty, _] = self.cfg.mount.position_m;
        let (cx, cy) = (tx + d[0] / len * range, ty + d[1] / len * range);
        b.x_m = cx;
        b.y_m = cy;
        b.l_m = 2.0 * (cx - c.lo[0]).max(c.hi[0] - cx).max(0.5 * b.l_m);
        b.w_m = 2.0 * (cy - c.lo[1]).max(c.hi[1] - cy).max(0.5 * b.w_m);
        b
    }
}
