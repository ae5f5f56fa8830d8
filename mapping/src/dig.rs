//! Dig cycles from the bucket trajectory, and the excavated volume of each from the stereo
//! clouds before and after it.
//!
//! The bucket tip comes from the machine state through machine-model's kinematics (the same code
//! and machine file). A dig starts when the tip goes below the ground (the map's height at the
//! tip, or the machine's ground plane where the map has nothing) and ends when the tip is back
//! above it by [`DigConfig::lift_m`] and the swing has left the dig bearing by
//! [`DigConfig::away_rad`] (the bucket is carried to the dump). The ground is compared only
//! where the bucket went (within [`DigConfig::roi_m`] of the tip's path below ground): it
//! cannot have changed elsewhere, and the rest of the map only adds sensor noise.
//!
//! The stereo camera sees the machine too: a cloud's points inside the machine's envelope at the
//! cloud's time of validity (machine-model's `envelope`, the same as perception's; the envelopes
//! of the machine states within [`ENVELOPE_SPAN_NS`] of it, else the nearest) are dropped before
//! merging, and counted. The latest state would not do: a cloud reaches the tracker after the
//! states that followed it, and during a swing the bucket has moved on by then (its points,
//! merged as ground, then read as ground above the tip and started a dig in the HIL).
//!
//! Clouds are merged into the "current" grid whenever no dig is under way; at a dig's start the
//! current grid becomes the reference, and [`DigConfig::after_frames`] clouds after the dig's end
//! give the volume.
//!
//! The bucket volume (5.1.3-5.1.4): while the bucket is lifted out of the ground and held still
//! (the strokes and the swing steady over [`DigConfig::still_s`]) at the dig's bearing, each
//! cloud's points around the bucket (the machine file's bucket model posed by the kinematics)
//! are taken into the model's frame and gathered; when the bucket leaves the dig site they are
//! measured against the model ([`crate::bucket::BucketModel`]): registered onto the empty
//! bucket where the scan constrains the fit, else at the kinematics' pose (the stereo camera's
//! centimetre of noise at the bucket's range leaves few points on the bare walls, and a scan of
//! mostly level soil does not fix all six degrees of freedom — measured in the HIL), then the
//! soil above it.

use crate::bucket::{model_to_machine, BucketModel, BucketOptions, BucketParams, ModelError};
use crate::grid::{ElevationGrid, GridSpec};
use crate::occlusion::BucketSweep;
use crate::volume::{volume, EmptyCells, VolumeError, VolumeOptions, VolumeResult};
use ipc_schema::msg::MachineState;
use machine_model::config::MachineConfig;
use machine_model::envelope::{EnvelopeBuilder, MachineEnvelope, LINK_RADIUS_M};
use machine_model::kinematics::{Kinematics, KinematicsError};
use machine_model::math::wrap_pi;
use nalgebra::{Matrix4, Vector4};
use std::collections::VecDeque;

/// Tunables.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DigConfig {
    /// The tip this far below the ground starts a dig, m.
    pub below_m: f32,
    /// The tip this far above the ground (with the swing away) ends it, m.
    pub lift_m: f32,
    /// Swing away from the dig bearing that ends it, rad.
    pub away_rad: f32,
    /// Ground compared within this distance of the tip's path below ground, m.
    pub roi_m: f32,
    /// Clouds merged after a dig before its volume is computed.
    pub after_frames: u32,
    /// The bucket is still when its strokes moved less than `still_stroke_m` and the swing less
    /// than `still_swing_rad` over this long, s.
    pub still_s: f32,
    /// m.
    pub still_stroke_m: f32,
    /// rad.
    pub still_swing_rad: f32,
    /// Fewest cloud points around the bucket for a bucket scan.
    pub bucket_min_points: usize,
    /// Whether after-scan cells the sensor saw higher than the bucket went are lowered to its
    /// path (6.5.2's merge), not only the hidden ones filled. On by default: seen from the cab,
    /// a trench's near wall hides part of its bottom and its far wall's returns, spread along
    /// the rays, fall into the bottom's cells and read them high; after the edge passed, soil
    /// cannot stand above it. Only the footprint's inner cells (the edge passed over their
    /// whole width, [`PATH_MARGIN_M`]) are lowered, so a cell the edge crossed in part keeps the
    /// camera's height. In the HIL on the ray-cast camera it took `occlusion`'s digs from
    /// −1.8 / −12.0 % to −0.3 / −3.3 % (docs/hil.md).
    pub lower_seen: bool,
}

impl Default for DigConfig {
    fn default() -> Self {
        Self {
            below_m: 0.03,
            lift_m: 0.2,
            away_rad: 20f32.to_radians(),
            roi_m: 0.4,
            after_frames: 10,
            still_s: 0.2,
            still_stroke_m: 0.002,
            still_swing_rad: 0.5f32.to_radians(),
            bucket_min_points: 200,
            lower_seen: true,
        }
    }
}

/// How far inside the bucket's path a cell's centre must lie to be filled from it, m: the tip
/// from the strokes is good to a few millimetres (LVDT resolution, noise), so where a stroke
/// ends within this of a centre it is not known whether the edge passed it. ASSUMPTION (in the
/// HIL, cells the path ended 1-2 mm beyond were filled 0.12-0.3 m too low; the simulator had
/// not cut them).
pub const PATH_MARGIN_M: f32 = 0.01;

/// One finished dig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DigReport {
    /// 1, 2, …
    pub index: u32,
    /// Machine-state time the dig started and ended, ns.
    pub start_ns: u64,
    /// ns.
    pub end_ns: u64,
    /// The volume (positive: removed).
    pub volume: VolumeResult,
    /// Lowest tip height during the dig, m.
    pub lowest_tip_m: f32,
    /// After-scan cells hidden from the sensor whose height came from the bucket's path.
    pub filled_hidden: u32,
    /// After-scan cells the sensor saw higher than the bucket went, lowered to its path.
    pub filled_lowered: u32,
    /// The soil the bucket held when lifted (None: no scan of the lifted bucket measured).
    pub bucket: Option<BucketReport>,
    /// What came of looking for the lifted bucket during this dig.
    pub bucket_attempts: BucketAttempts,
}

/// How a dig's bucket scans went (for the log when none was measured).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct BucketAttempts {
    /// Machine states with the bucket lifted at the dig's bearing.
    pub lifted_states: u32,
    /// … of them with the bucket held still.
    pub still_states: u32,
    /// Clouds that came while it was lifted and still.
    pub clouds: u32,
    /// … with fewer points around the bucket than a scan needs.
    pub too_few_points: u32,
    /// Scans that did not register onto the model, or registered further from the
    /// kinematics' pose than [`REGISTRATION_LIMIT`] (measured at the kinematics' pose).
    pub refused: u32,
}

/// The bucket volume of one dig.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BucketReport {
    /// Soil above the empty bucket, m³.
    pub volume_m3: f64,
    /// Clouds whose points made the scan.
    pub clouds: u32,
    /// Points in the scan.
    pub points: u32,
    /// Whether the scan was registered onto the model (else measured at the kinematics' pose).
    pub registered: bool,
    /// Share of the opening's cells the scan saw.
    pub coverage: f64,
}

/// Heaped soil rises at most this far above the bucket's opening, m (a heap at the angle of
/// repose over a 0.45 m opening; ASSUMPTION). Above it the camera sees the arm, not soil.
pub const HEAP_M: f32 = 0.12;
/// Cloud points this close to the arm's axis are the arm, not the bucket's load, m (the arm's
/// half depth with the camera's noise).
pub const ARM_CLEARANCE_M: f32 = 0.12;

/// How far a bucket registration may move the scan from the kinematics' pose: m, rad.
pub const REGISTRATION_LIMIT: (f64, f64) = (0.02, 0.035);

/// Whether a registration (scan → model, row-major 4 × 4) stays within
/// [`REGISTRATION_LIMIT`] of the pose the scan was taken in with.
fn within_kinematics(t: &[[f64; 4]; 4]) -> bool {
    let shift = (t[0][3] * t[0][3] + t[1][3] * t[1][3] + t[2][3] * t[2][3]).sqrt();
    let cos = ((t[0][0] + t[1][1] + t[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0);
    shift <= REGISTRATION_LIMIT.0 && cos.acos() <= REGISTRATION_LIMIT.1
}

/// A cell with fewer points than this was not seen.
pub const MIN_SEEN_POINTS: u32 = 3;
/// The bucket's path counts where it went this far below the ground, m (the sensor's noise).
pub const FILL_BELOW_M: f32 = 0.02;
/// A cell the sensor saw higher than this above the bucket's path is lowered to it
/// ([`DigConfig::lower_seen`]), m: after the edge passed, soil cannot stand above it, so a
/// higher reading is the bias of a wall's returns; a few millimetres leave the noise of a seen
/// bottom alone.
pub const LOWER_ABOVE_M: f32 = 0.005;

/// Most points a dig's bucket scan gathers.
pub const BUCKET_SCAN_CAPACITY: usize = 50_000;
/// Machine envelopes kept for the clouds still to come (at 100 Hz, 1.28 s: a cloud older
/// than that is cleaned with the oldest).
pub const ENVELOPE_HISTORY: usize = 128;
/// A cloud is cleaned with the envelopes of every machine state this close to its time of
/// validity, ns (the states' period is 10 ms: the two around it at least).
pub const ENVELOPE_SPAN_NS: u64 = 15_000_000;
/// A cloud with no machine state this close to its time is not merged (counted in
/// [`DigTracker::clouds_unposed`]): where the machine stood is not known, so its points cannot
/// be told from the ground, ns. Seen in the HIL: while a dig's volume and bucket were computed
/// the machine states queued on the bus overflowed, the newest one left was 0.17-0.55 s older
/// than the next clouds, the arm's points were merged as ground 1.1 m high, and the tip passing
/// under them on the way to the dump started a dig.
pub const ENVELOPE_MAX_GAP_NS: u64 = 50_000_000;

/// A cell of the after-scan whose height the bucket's path gave (thesis 5.2, 6.5.2: where the
/// bucket passed below the ground, the ground is at most as high as the bucket went).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FilledCell {
    /// Cell centre, m.
    pub xy_m: [f32; 2],
    /// The height used: the lowest the cutting edge passed there, m.
    pub z_m: f32,
    /// What the sensor saw there (None: nothing, the cell was hidden from it), m.
    pub seen_m: Option<f32>,
}

/// Why the dig tracker cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum DigTrackerError {
    /// The kinematics refused the machine file.
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// The bucket model could not be built.
    #[error("the machine file's bucket: {0}")]
    Bucket(#[from] ModelError),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Idle,
    Digging { bearing_rad: f32 },
    After { frames: u32 },
}

/// The dig tracker and its grids.
#[derive(Debug, Clone)]
pub struct DigTracker {
    cfg: DigConfig,
    phase: Phase,
    current: ElevationGrid,
    reference: ElevationGrid,
    roi: Vec<bool>,
    start_ns: u64,
    end_ns: u64,
    lowest_m: f32,
    digs: u32,
    /// Ground removed by all digs so far, m³.
    pub cumulative_m3: f64,
    /// Clouds merged.
    pub frames_merged: u64,
    envelopes: EnvelopeBuilder,
    /// The machine's envelopes at the recent usable machine states (time of validity ns),
    /// oldest first, at most [`ENVELOPE_HISTORY`].
    envelopes_recent: VecDeque<(u64, MachineEnvelope)>,
    /// A cloud without the machine's points (reused).
    ground_pts: Vec<[f32; 3]>,
    /// Cloud points dropped as the machine's own.
    pub machine_points_dropped: u64,
    /// Clouds not merged: no machine state within [`ENVELOPE_MAX_GAP_NS`] of their time.
    pub clouds_unposed: u64,
    bucket: BucketModel,
    shape: machine_model::config::BucketShape,
    /// The model's box where soil and bucket points can be, model frame: min, max, m.
    bucket_box_m: [[f32; 3]; 2],
    /// The opening's line in the model's x-z plane: a point on it and its unit normal out of
    /// the bucket; points more than [`HEAP_M`] above it are not the bucket's load.
    opening: ([f32; 2], [f32; 2]),
    /// The arm's axis (arm joint → bucket joint) at the lifted pose, machine frame.
    arm_axis: ([f32; 3], [f32; 3]),
    /// Recent (time ns, strokes, swing) for the stillness test.
    recent: VecDeque<(u64, [f32; 3], f32)>,
    /// Model → machine while the bucket is lifted and still at the dig's bearing.
    bucket_pose: Option<Matrix4<f64>>,
    /// The lifted bucket's points in the model's frame, gathered over the still clouds.
    bucket_scan: Vec<[f32; 3]>,
    bucket_clouds: u32,
    attempts: BucketAttempts,
    /// The bucket volume of the dig under way, once measured.
    bucket_result: Option<BucketReport>,
    /// The bucket's path below the ground during the dig under way (5.2).
    /// The bucket's path at its full width: the cells whose centres it covered are the dig's
    /// footprint, and their heights the filling's.
    sweep: BucketSweep,
    /// The last dig's cells whose after-scan height came from the bucket's path.
    pub filled: Vec<FilledCell>,
    /// Per cell, the height the tracker holds for it (∞: none), used in later digs' before- and
    /// after-scans until the bucket passes there again: a dig's filling, whose camera view (the
    /// wall's returns, or none) is no better in the next dig than in the one that filled it,
    /// and a dig's region cells outside its footprint, which keep their before-scan height (the
    /// bucket did not pass there; the new wall's returns, spread along the rays, fall into the
    /// cells at the trench's edge and read them low: `digs-uniform` dig 4, −6.6 % without).
    /// ASSUMPTION: between digs, nothing but the bucket changes the ground in a dig's region
    /// (the dump is away from it).
    pinned_m: Vec<f32>,
}

/// The tip in the machine frame, m (machine-model's kinematics).
pub fn tip_m(kin: &Kinematics, m: &MachineState) -> Result<[f32; 3], KinematicsError> {
    let q = kin.angles_from_strokes(m.stroke_m)?;
    Ok(kin.machine_points(&q, m.swing_rad)[3])
}

impl DigTracker {
    /// A tracker over `spec` for this machine.
    pub fn new(
        machine: &MachineConfig,
        spec: GridSpec,
        cfg: DigConfig,
    ) -> Result<Self, DigTrackerError> {
        let params = BucketParams::of_machine(machine);
        let bucket = BucketModel::new(&params.mesh(), &BucketOptions::default())?;
        let b = &machine.bucket;
        let half_w = 0.5 * machine.geometry.bucket_width_m;
        // the opening's outline with a margin, and room for heaped soil above the rim
        let margin = 0.03;
        let bucket_box_m = [
            [
                b.back_top_in_model_m()[0] - margin,
                -half_w - margin,
                -margin,
            ],
            [
                b.floor_m + margin,
                half_w + margin,
                b.back_top_in_model_m()[1] + 0.25,
            ],
        ];
        let (bt, edge) = (b.back_top_in_model_m(), b.edge_in_model_m());
        let along = [edge[0] - bt[0], edge[1] - bt[1]];
        let len = along[0].hypot(along[1]).max(1e-6);
        let opening = (edge, [-along[1] / len, along[0] / len]);
        Ok(Self {
            cfg,
            phase: Phase::Idle,
            current: ElevationGrid::new(spec),
            reference: ElevationGrid::new(spec),
            roi: vec![false; spec.cols * spec.rows],
            start_ns: 0,
            end_ns: 0,
            lowest_m: f32::MAX,
            digs: 0,
            cumulative_m3: 0.0,
            frames_merged: 0,
            envelopes: EnvelopeBuilder::new(machine, LINK_RADIUS_M)?,
            envelopes_recent: VecDeque::with_capacity(ENVELOPE_HISTORY),
            ground_pts: Vec::new(),
            machine_points_dropped: 0,
            clouds_unposed: 0,
            bucket,
            shape: machine.bucket,
            bucket_box_m,
            opening,
            arm_axis: ([0.0; 3], [0.0; 3]),
            recent: VecDeque::new(),
            bucket_pose: None,
            bucket_scan: Vec::new(),
            bucket_clouds: 0,
            attempts: BucketAttempts::default(),
            bucket_result: None,
            sweep: BucketSweep::new(
                spec,
                Kinematics::new(machine)?,
                machine.geometry.bucket_width_m,
            )
            .with_margin(PATH_MARGIN_M),
            filled: Vec::new(),
            pinned_m: vec![f32::INFINITY; spec.cols * spec.rows],
        })
    }

    fn push_sweeps(&mut self, m: &MachineState) {
        if let Err(e) = self.sweep.push(m) {
            log::debug!("machine state not usable for the bucket's path: {e}");
        }
    }

    /// Whether strokes and swing held still over the last [`DigConfig::still_s`].
    fn still(&mut self, t_ns: u64, stroke_m: [f32; 3], swing_rad: f32) -> bool {
        let window_ns = (f64::from(self.cfg.still_s) * 1e9) as u64;
        self.recent.push_back((t_ns, stroke_m, swing_rad));
        while self
            .recent
            .front()
            .is_some_and(|f| t_ns.saturating_sub(f.0) > window_ns || f.0 > t_ns)
        {
            self.recent.pop_front();
        }
        // bounded: a window of samples, never more than a few seconds of 100 Hz states
        while self.recent.len() > 1024 {
            self.recent.pop_front();
        }
        let spans = self
            .recent
            .front()
            .is_some_and(|f| t_ns.saturating_sub(f.0) * 10 >= window_ns * 9);
        spans
            && self.recent.iter().all(|(_, s, w)| {
                s.iter()
                    .zip(stroke_m)
                    .all(|(a, b)| (a - b).abs() <= self.cfg.still_stroke_m)
                    && wrap_pi(w - swing_rad).abs() <= self.cfg.still_swing_rad
            })
    }

    /// One cloud's view of the lifted bucket: its points around the bucket, in the model's
    /// frame, added to the dig's bucket scan (at most [`BUCKET_SCAN_CAPACITY`] points).
    fn scan_bucket(&mut self, pts: &[[f32; 3]], pose: &Matrix4<f64>) {
        let Some(inv) = pose.try_inverse() else {
            return;
        };
        let [lo, hi] = self.bucket_box_m;
        let (on, n) = self.opening;
        let (a, b) = self.arm_axis;
        let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let ab2 = (ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2]).max(1e-12);
        let near_arm = |p: &[f32; 3]| {
            let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
            let t = ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / ab2).clamp(0.0, 1.0);
            let d = [0, 1, 2].map(|k| ap[k] - t * ab[k]);
            d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= ARM_CLEARANCE_M * ARM_CLEARANCE_M
        };
        let before = self.bucket_scan.len();
        let room = BUCKET_SCAN_CAPACITY.saturating_sub(before);
        self.bucket_scan.extend(
            pts.iter()
                .filter(|p| !near_arm(p))
                .filter_map(|p| {
                    let v =
                        inv * Vector4::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]), 1.0);
                    let m = [v.x as f32, v.y as f32, v.z as f32];
                    let above = n[0] * (m[0] - on[0]) + n[1] * (m[2] - on[1]);
                    ((0..3).all(|k| m[k] >= lo[k] && m[k] <= hi[k]) && above <= HEAP_M).then_some(m)
                })
                .take(room),
        );
        self.attempts.clouds += 1;
        if self.bucket_scan.len() - before < self.cfg.bucket_min_points / 4 {
            self.attempts.too_few_points += 1;
        } else {
            self.bucket_clouds += 1;
        }
    }

    /// The gathered scan measured: registered where it constrains the fit, else as posed.
    fn measure_bucket(&mut self) -> Option<BucketReport> {
        let n = self.bucket_scan.len();
        if n < self.cfg.bucket_min_points {
            self.attempts.too_few_points += u32::from(n > 0);
            return None;
        }
        let (volume, registered) = match self.bucket.measure(&self.bucket_scan, Matrix4::identity())
        {
            // the kinematics place the bucket to a centimetre: a registration that moved it
            // further slid along the level soil (seen in the HIL: a quarter of the volume)
            Ok(m) if within_kinematics(&m.registration.transform) => (m.volume, true),
            Ok(_) => {
                self.attempts.refused += 1;
                log::debug!("bucket scan of {n} points registered too far from the kinematics' pose, measured as posed");
                (self.bucket.volume_as_posed(&self.bucket_scan), false)
            }
            Err(e) => {
                self.attempts.refused += 1;
                log::debug!("bucket scan of {n} points not registered, measured as posed: {e}");
                (self.bucket.volume_as_posed(&self.bucket_scan), false)
            }
        };
        Some(BucketReport {
            volume_m3: volume.volume_m3,
            clouds: self.bucket_clouds,
            points: n as u32,
            registered,
            coverage: volume.coverage,
        })
    }

    /// The map merged since the last dig.
    pub fn current(&self) -> &ElevationGrid {
        &self.current
    }

    /// Digs finished.
    pub fn digs(&self) -> u32 {
        self.digs
    }

    fn ground_at(&self, x: f32, y: f32) -> f32 {
        let g = if self.current.observed() > 0 {
            &self.current
        } else {
            &self.reference
        };
        g.spec()
            .index(x, y)
            .and_then(|k| g.cells().get(k))
            .filter(|c| c.count >= 3)
            .map_or(0.0, |c| c.mean_m)
    }

    /// One machine state; the phase moves on with the bucket.
    pub fn on_machine_state(&mut self, m: &MachineState) -> Result<(), KinematicsError> {
        // one pass through the kinematics: the envelope's last link ends at the tip
        let env = self.envelopes.at(m.stroke_m, m.swing_rad)?;
        let (joint, tip) = env.segments[2];
        let arm = env.segments[1];
        let t = m.header.time_of_validity_ns;
        if self.envelopes_recent.len() >= ENVELOPE_HISTORY {
            self.envelopes_recent.pop_front();
        }
        self.envelopes_recent.push_back((t, env));
        let ground = self.ground_at(tip[0], tip[1]);
        let still = self.still(t, m.stroke_m, m.swing_rad);
        self.bucket_pose = None;
        match self.phase {
            Phase::Idle | Phase::After { .. } if tip[2] < ground - self.cfg.below_m => {
                // a dig starts: what was merged since the last one is the reference
                if let Phase::After { .. } = self.phase {
                    // the previous dig's volume was not computed yet: too few clouds came
                    log::warn!("a dig started before the previous one's after-scan was complete");
                }
                log::info!(
                    "dig {} starts at {:.3} s: tip at ({:.2}, {:.2}, {:.3}) m, {:.3} m below the ground there",
                    self.digs + 1,
                    t as f64 * 1e-9,
                    tip[0],
                    tip[1],
                    tip[2],
                    ground - tip[2]
                );
                std::mem::swap(&mut self.reference, &mut self.current);
                self.current.clear();
                self.roi.fill(false);
                self.start_ns = t;
                self.lowest_m = tip[2];
                self.bucket_scan.clear();
                self.bucket_clouds = 0;
                self.attempts = BucketAttempts::default();
                self.bucket_result = None;
                self.sweep.reset();
                self.phase = Phase::Digging {
                    bearing_rad: m.swing_rad,
                };
                self.mark_roi(tip);
                self.push_sweeps(m);
            }
            Phase::Digging { bearing_rad } => {
                self.lowest_m = self.lowest_m.min(tip[2]);
                // the bucket's path where it is below the ground around (the reference): in
                // the air it is not the ground, and a stroke never joins across the air
                if tip[2] < ground {
                    // (the raw states: a mean of the last 100 ms cut the noise but lagged
                    // off the path in the quick cycle's fast curl, 0.1-0.2 m low at its end)
                    self.push_sweeps(m);
                } else {
                    self.sweep.break_stroke();
                }
                if tip[2] < ground + 0.05 {
                    self.mark_roi(tip);
                }
                let away = wrap_pi(m.swing_rad - bearing_rad).abs() > self.cfg.away_rad;
                let lifted = tip[2] > ground + self.cfg.lift_m;
                if lifted && !away {
                    self.attempts.lifted_states += 1;
                    self.attempts.still_states += u32::from(still);
                }
                if lifted && still && !away {
                    self.bucket_pose = Some(model_to_machine(&self.shape, joint, tip, m.swing_rad));
                    self.arm_axis = arm;
                }
                if away && lifted {
                    self.bucket_result = self.measure_bucket();
                    self.end_ns = t;
                    self.phase = Phase::After { frames: 0 };
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn mark_roi(&mut self, tip: [f32; 3]) {
        let s = *self.current.spec();
        let r = (self.cfg.roi_m / s.cell_m).ceil() as i64;
        let Some(k) = s.index(tip[0], tip[1]) else {
            return;
        };
        let (c0, r0) = ((k % s.cols) as i64, (k / s.cols) as i64);
        for dr in -r..=r {
            for dc in -r..=r {
                let (c, rr) = (c0 + dc, r0 + dr);
                if c >= 0
                    && rr >= 0
                    && (c as usize) < s.cols
                    && (rr as usize) < s.rows
                    && dr * dr + dc * dc <= r * r
                {
                    self.roi[rr as usize * s.cols + c as usize] = true;
                }
            }
        }
    }

    /// The machine's envelopes at time `t_ns`: those within [`ENVELOPE_SPAN_NS`], else the
    /// nearest in time; none before the first machine state.
    fn envelopes_at(&self, t_ns: u64) -> impl Iterator<Item = &MachineEnvelope> {
        let near = move |e: &&(u64, MachineEnvelope)| e.0.abs_diff(t_ns) <= ENVELOPE_SPAN_NS;
        let nearest = if self.envelopes_recent.iter().any(|e| near(&e)) {
            None
        } else {
            self.envelopes_recent
                .iter()
                .min_by_key(|e| e.0.abs_diff(t_ns))
        };
        self.envelopes_recent
            .iter()
            .filter(near)
            .chain(nearest)
            .map(|(_, e)| e)
    }

    /// Whether the machine's pose at `t_ns` is known: some state within
    /// [`ENVELOPE_MAX_GAP_NS`] of it, or no state ever (a tracker without machine states
    /// merges every point).
    fn posed_at(&self, t_ns: u64) -> bool {
        self.envelopes_recent.is_empty()
            || self
                .envelopes_recent
                .iter()
                .any(|e| e.0.abs_diff(t_ns) <= ENVELOPE_MAX_GAP_NS)
    }

    /// One ground cloud (machine frame) whose time of validity is `time_ns`. Returns a
    /// finished dig's report when this cloud completed its after-scan.
    pub fn on_cloud(
        &mut self,
        pts: &[[f32; 3]],
        time_ns: u64,
    ) -> Option<Result<DigReport, VolumeError>> {
        if let Phase::Digging { .. } = self.phase {
            if let Some(pose) = self.bucket_pose {
                self.scan_bucket(pts, &pose);
            }
            return None; // the ground is changing under the bucket
        }
        if !self.posed_at(time_ns) {
            self.clouds_unposed += 1;
            return None;
        }
        let mut ground_pts = std::mem::take(&mut self.ground_pts);
        ground_pts.clear();
        ground_pts.extend(
            pts.iter()
                .filter(|p| !self.envelopes_at(time_ns).any(|e| e.contains(**p)))
                .copied(),
        );
        self.machine_points_dropped += (pts.len() - ground_pts.len()) as u64;
        self.ground_pts = ground_pts;
        self.current.insert(&self.ground_pts);
        self.frames_merged += 1;
        let Phase::After { frames } = self.phase else {
            return None;
        };
        let frames = frames + 1;
        if frames < self.cfg.after_frames {
            self.phase = Phase::After { frames };
            return None;
        }
        self.phase = Phase::Idle;
        self.digs += 1;
        let r = self.roi_volume().map(|v| {
            let hidden = self.filled.iter().filter(|c| c.seen_m.is_none()).count() as u32;
            self.cumulative_m3 += v.volume_m3;
            DigReport {
                index: self.digs,
                start_ns: self.start_ns,
                end_ns: self.end_ns,
                volume: v,
                lowest_tip_m: self.lowest_m,
                filled_hidden: hidden,
                filled_lowered: self.filled.len() as u32 - hidden,
                bucket: self.bucket_result,
                bucket_attempts: self.attempts,
            }
        });
        Some(r)
    }

    /// 6.5.2 in the after-scan: where the cutting edge passed more than
    /// [`FILL_BELOW_M`] below the reference ground, the ground is at most as high as it went.
    /// Of the footprint's cells (those whose centre the full-width edge passed over, by at
    /// least [`PATH_MARGIN_M`]: a cell's height is its centre's), one the sensor did not see (fewer than [`MIN_SEEN_POINTS`]
    /// points: hidden behind a trench wall or a pile) takes the edge's height; with
    /// [`DigConfig::lower_seen`] one it saw higher (a trench wall's returns falling into the
    /// cells along it) is lowered to it. A cell filled by an earlier dig and not dug since keeps
    /// that height ([`DigTracker::pinned_m`]).
    fn fill_from_sweep(&mut self, before: &ElevationGrid, after: &mut ElevationGrid) {
        self.filled.clear();
        let spec = *after.spec();
        let low = self.sweep.covered_m();
        for (k, inside) in self.roi.iter().enumerate() {
            if !inside {
                continue;
            }
            let Some(before_m) = seen_height(before, k) else {
                continue;
            };
            let seen = seen_height(after, k);
            // where the edge passed the centre; filled from only where it passed the whole cell
            let passed = low.get(k).copied().unwrap_or(f32::INFINITY);
            let path = if self.sweep.inner(k) {
                passed
            } else {
                f32::INFINITY
            };
            let z = match seen {
                None => Some(path),
                Some(h) if self.cfg.lower_seen && h > path + LOWER_ABOVE_M => Some(path),
                Some(_) => None,
            };
            let xy_m = cell_centre(&spec, k);
            let pin = self.pinned_m.get(k).copied().unwrap_or(f32::INFINITY);
            let Some(z) = z.filter(|&z| z.is_finite() && z < before_m - FILL_BELOW_M) else {
                if pin.is_finite() && passed >= pin - FILL_BELOW_M {
                    // filled by an earlier dig and not dug since: held
                    set_cell(after, k, xy_m, pin);
                } else if let Some(p) = self.pinned_m.get_mut(k) {
                    // dug again and seen well enough: the camera's height stands
                    *p = f32::INFINITY;
                }
                continue;
            };
            set_cell(after, k, xy_m, z);
            if let Some(p) = self.pinned_m.get_mut(k) {
                *p = z;
            }
            self.filled.push(FilledCell {
                xy_m,
                z_m: z,
                seen_m: seen,
            });
        }
    }

    /// The dig's volume: the before- and after-scans compared over its footprint (the cells
    /// whose centre the bucket's edge passed over, within the region around the tip's path).
    /// Outside the footprint the dig cannot have lowered the ground; comparing the cells along
    /// the trench's sides only adds the camera's bias there (a wall's returns, noisy along the
    /// ray, fall into the cells on either side of it: the HIL's `no-hazard` digs read +3.7 /
    /// +5.8 % with the whole region, ASSUMPTION: no wall collapses into the trench). Without a
    /// footprint (no usable machine states) the whole region is compared.
    fn roi_volume(&mut self) -> Result<VolumeResult, VolumeError> {
        let mut before = self.reference.clone();
        let mut after = self.current.clone();
        let spec = *before.spec();
        let footprint = self.sweep.covered_m();
        let any_footprint = self
            .roi
            .iter()
            .zip(footprint)
            .any(|(inside, z)| *inside && z.is_finite());
        for (k, inside) in self.roi.iter().enumerate() {
            let in_footprint = footprint.get(k).is_some_and(|z| z.is_finite());
            if *inside && any_footprint && !in_footprint {
                // not dug: its before-scan height holds for the next dig
                if let (Some(p), Some(c)) = (self.pinned_m.get_mut(k), before.cells().get(k)) {
                    if !p.is_finite() && c.count >= MIN_SEEN_POINTS {
                        *p = c.mean_m;
                    }
                }
            }
            if !inside || (any_footprint && !in_footprint) {
                before.forget(k);
                after.forget(k);
            } else if let Some(&pin) = self.pinned_m.get(k).filter(|p| p.is_finite()) {
                // an earlier dig's filling: the before-scan is that dig's after-scan
                set_cell(&mut before, k, cell_centre(&spec, k), pin);
            }
        }
        // A footprint cell the camera saw in neither scan (beyond the image's edge, or hidden
        // throughout) held no volume: its ground before the dig is taken from the cells seen
        // around it in the before-scan (the undug ground, smooth at this scale), so that the
        // bucket's path fills its after-scan (5.2). Seen in the HIL: the ±40° digs of
        // `materials` lost 4-5 cells at the trench's near corner, under the image's lower edge
        // (0.7-1.3 l, 3-4 % of the cut).
        for k in 0..spec.cols * spec.rows {
            let in_footprint = footprint.get(k).is_some_and(|z| z.is_finite());
            let inside = self.roi.get(k).copied().unwrap_or(false);
            if !(inside && in_footprint)
                || seen_height(&before, k).is_some()
                || seen_height(&after, k).is_some()
            {
                continue;
            }
            let (c0, r0) = ((k % spec.cols) as i64, (k / spec.cols) as i64);
            let (mut sum, mut n) = (0.0f32, 0u32);
            for dr in -UNSEEN_NEIGHBOURS..=UNSEEN_NEIGHBOURS {
                for dc in -UNSEEN_NEIGHBOURS..=UNSEEN_NEIGHBOURS {
                    let (c, r) = (c0 + dc, r0 + dr);
                    if c < 0 || r < 0 || c as usize >= spec.cols || r as usize >= spec.rows {
                        continue;
                    }
                    if let Some(z) =
                        seen_height(&self.reference, r as usize * spec.cols + c as usize)
                    {
                        sum += z;
                        n += 1;
                    }
                }
            }
            if n >= UNSEEN_MIN_NEIGHBOURS {
                set_cell(&mut before, k, cell_centre(&spec, k), sum / n as f32);
            }
        }
        self.fill_from_sweep(&before, &mut after);
        volume(
            &before,
            &after,
            &VolumeOptions {
                empty: EmptyCells::Interpolate,
                // the bucket's path is the region of change: no significance mask inside it
                // (in a deep trench the walls' variance would hide a shallow new cut)
                change_sigma: None,
                ..Default::default()
            },
        )
    }
}

/// How many cells around a footprint cell seen in neither scan its before-height is taken from
/// (each way).
const UNSEEN_NEIGHBOURS: i64 = 2;
/// … and how many of those cells must have been seen for it to be filled (fewer: it stays
/// empty; a count of cells, not of points as [`MIN_SEEN_POINTS`]).
const UNSEEN_MIN_NEIGHBOURS: u32 = 3;

/// Cell `k`'s mean height, if the camera saw it (at least [`MIN_SEEN_POINTS`] points).
fn seen_height(g: &ElevationGrid, k: usize) -> Option<f32> {
    g.cells()
        .get(k)
        .filter(|c| c.count >= MIN_SEEN_POINTS)
        .map(|c| c.mean_m)
}

/// The centre of cell `k`, m.
fn cell_centre(spec: &GridSpec, k: usize) -> [f32; 2] {
    [
        spec.origin_m[0] + ((k % spec.cols) as f32 + 0.5) * spec.cell_m,
        spec.origin_m[1] + ((k / spec.cols) as f32 + 0.5) * spec.cell_m,
    ]
}

/// Replaces cell `k`'s heights by one height (as [`MIN_SEEN_POINTS`] points: seen).
fn set_cell(g: &mut ElevationGrid, k: usize, xy_m: [f32; 2], z_m: f32) {
    g.forget(k);
    g.insert(&[[xy_m[0], xy_m[1], z_m]; MIN_SEEN_POINTS as usize]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use machine_model::kinematics::JointAngles;
    use nalgebra::Vector4;

    fn state(kin: &Kinematics, t_ms: u64, q_deg: [f32; 3], swing_deg: f32) -> MachineState {
        let q = JointAngles::from_array(q_deg.map(f32::to_radians));
        let mut m = MachineState {
            stroke_m: kin.strokes_from_angles(&q),
            swing_rad: swing_deg.to_radians(),
            ..Default::default()
        };
        m.header.time_of_validity_ns = t_ms * 1_000_000;
        m
    }

    /// Joint angles A, B (boom bisected so that arm −80°, bucket −60° puts the tip 10 cm deep;
    /// the tip falls as the boom lowers; B with the arm at −72°) and their tips.
    fn drag_10_cm_deep(kin: &Kinematics) -> ([[f32; 3]; 2], [[f32; 3]; 2]) {
        let tip_at = |q: [f32; 3]| tip_m(kin, &state(kin, 0, q, 0.0)).expect("tip");
        let (mut lo, mut hi) = (-29.0f32, 60.0f32);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if tip_at([mid, -80.0, -60.0])[2] < -0.1 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let (pa, pb) = ([lo, -80.0, -60.0], [lo, -72.0, -60.0]);
        ([pa, pb], [tip_at(pa), tip_at(pb)])
    }

    /// Before-scans of `before` with the bucket high, then a dig from A to B, lifted and swung
    /// 40° away (the dig ends; the after-scan begins).
    fn dig_from_to(
        d: &mut DigTracker,
        kin: &Kinematics,
        before: &[[f32; 3]],
        pa: [f32; 3],
        pb: [f32; 3],
    ) {
        let high = [35.0, -80.0, -120.0];
        d.on_machine_state(&state(kin, 0, high, 0.0))
            .expect("state");
        for _ in 0..3 {
            assert!(d.on_cloud(before, 0).is_none());
        }
        d.on_machine_state(&state(kin, 10, pa, 0.0)).expect("dig");
        d.on_machine_state(&state(kin, 20, pb, 0.0)).expect("dig");
        d.on_machine_state(&state(kin, 30, high, 0.0)).expect("up");
        d.on_machine_state(&state(kin, 40, high, 40.0))
            .expect("away");
    }

    fn ground(trench: Option<([f32; 2], f32)>) -> Vec<[f32; 3]> {
        let mut v = Vec::new();
        for i in 0..160 {
            for j in 0..200 {
                let (x, y) = (
                    0.5 + 0.0125 + 0.025 * i as f32,
                    -2.5 + 0.0125 + 0.025 * j as f32,
                );
                let z = match trench {
                    Some((c, d)) if (x - c[0]).abs() < 0.2 && (y - c[1]).abs() < 0.2 => -d,
                    _ => 0.0,
                };
                v.push([x, y, z]);
            }
        }
        v
    }

    #[test]
    fn a_dig_is_found_from_the_bucket_and_its_volume_measured() {
        let machine = MachineConfig::thesis_default().expect("machine");
        let spec = GridSpec::covering(0.5, -2.5, 4.5, 2.5, 0.05).expect("spec");
        let mut d = DigTracker::new(&machine, spec, DigConfig::default()).expect("tracker");
        let kin = Kinematics::new(&machine).expect("kin");
        let (low, high) = ([-10.0, -75.0, -60.0], [35.0, -80.0, -120.0]);
        let tip = tip_m(&kin, &state(&kin, 0, low, 0.0)).expect("tip");
        assert!(
            tip[2] < -0.1,
            "the test pose must reach below the ground: {tip:?}"
        );
        let up = tip_m(&kin, &state(&kin, 0, high, 0.0)).expect("tip");
        assert!(up[2] > 0.3, "{up:?}");
        // idle above the ground; clouds merged
        d.on_machine_state(&state(&kin, 0, high, 0.0))
            .expect("state");
        for _ in 0..5 {
            assert!(d.on_cloud(&ground(None), 0).is_none());
        }
        // the dig: the bucket goes down (clouds during it are not merged), lifts, swings away
        d.on_machine_state(&state(&kin, 10, low, 0.0))
            .expect("state");
        assert!(d.on_cloud(&ground(None), 10_000_000).is_none());
        d.on_machine_state(&state(&kin, 20, high, 0.0))
            .expect("state");
        d.on_machine_state(&state(&kin, 30, high, 40.0))
            .expect("state");
        // the after-scan: a 0.4 x 0.4 m trench where the tip was, as deep as it went (a
        // shallower one would be lowered to the bucket's path: the ground is at most there)
        let depth = -tip[2];
        let trench = Some(([tip[0], tip[1]], depth));
        let mut report = None;
        for k in 0..DigConfig::default().after_frames {
            let r = d.on_cloud(&ground(trench), 30_000_000);
            if k + 1 < DigConfig::default().after_frames {
                assert!(r.is_none());
            } else {
                report = r;
            }
        }
        let r = report
            .expect("a report after the after-scan")
            .expect("a volume");
        assert_eq!(r.index, 1);
        let want = 0.16 * f64::from(depth);
        assert!(
            (r.volume.volume_m3 - want).abs() < 0.03 * want,
            "{r:?} vs {want}"
        );
        assert_eq!(r.filled_hidden + r.filled_lowered, 0, "{r:?}");
        assert!((d.cumulative_m3 - r.volume.volume_m3).abs() < 1e-12);
        assert!(r.lowest_tip_m < -0.1);
        assert_eq!((r.start_ns, r.end_ns), (10_000_000, 30_000_000));
    }

    /// 6.5.2 in the after-scan: the bucket's edge passes between two poses below the ground
    /// (tips A and B from the kinematics, 4-10 cm deep); the after-scan hides the band between
    /// them where y > 0 (no points: a pile in the camera's way) and shows it where y < 0 at only
    /// −1 cm (a trench wall's returns). Every cell the edge crossed takes a height between A's
    /// and B's, and the hidden ones are told apart from those seen above the path.
    #[test]
    fn cells_hidden_or_seen_above_the_buckets_path_take_its_height() {
        let machine = MachineConfig::thesis_default().expect("machine");
        let spec = GridSpec::covering(0.5, -2.5, 4.5, 2.5, 0.05).expect("spec");
        let cfg = DigConfig {
            lower_seen: true,
            ..Default::default()
        };
        let mut d = DigTracker::new(&machine, spec, cfg).expect("tracker");
        let kin = Kinematics::new(&machine).expect("kin");
        let ([pa, pb], [a, b]) = drag_10_cm_deep(&kin);
        assert!(
            a[2] < -0.04 && b[2] < -0.04 && (a[0] - b[0]).abs() > 0.15,
            "{a:?} {b:?}"
        );
        dig_from_to(&mut d, &kin, &ground(None), pa, pb);
        let (x0, x1) = (a[0].min(b[0]) + 0.03, a[0].max(b[0]) - 0.03);
        let band = |p: &[f32; 3]| p[0] > x0 && p[0] < x1 && p[1].abs() < 0.12;
        let after: Vec<[f32; 3]> = ground(None)
            .into_iter()
            .filter(|p| !(band(p) && p[1] > 0.0))
            .map(|p| if band(&p) { [p[0], p[1], -0.01] } else { p })
            .collect();
        let mut report = None;
        for _ in 0..DigConfig::default().after_frames {
            report = d.on_cloud(&after, 40_000_000).or(report);
        }
        let r = report.expect("report").expect("volume");
        assert!(r.filled_hidden >= 3 && r.filled_lowered >= 3, "{r:?}");
        let (zlo, zhi) = (a[2].min(b[2]) - 1e-3, a[2].max(b[2]) + 1e-3);
        for c in &d.filled {
            assert!(c.z_m >= zlo && c.z_m <= zhi, "{c:?} vs {a:?} {b:?}");
            let p = [c.xy_m[0], c.xy_m[1], 0.0];
            match c.seen_m {
                // hidden: only where the after-scan had no points
                None => assert!(band(&p) && p[1] > 0.0, "{c:?}"),
                // seen above the path: the wall's −1 cm in the band, the flat ground beside it
                // (the bucket is wider than the band)
                // (a cell on the band's border has both)
                Some(s) => assert!((-0.0101..=1e-4).contains(&s), "{c:?}"),
            }
        }
    }

    /// A strip of the bucket's path that the camera saw in neither scan (beyond the image's
    /// edge) is filled from the path too, with the ground before it from the cells seen around
    /// it: the tip went 4-10 cm deep there (by the kinematics), so each such cell holds at least
    /// its area times the shallower depth.
    #[test]
    fn path_cells_seen_in_neither_scan_are_filled_from_the_path() {
        let machine = MachineConfig::thesis_default().expect("machine");
        let spec = GridSpec::covering(0.5, -2.5, 4.5, 2.5, 0.05).expect("spec");
        let mut d = DigTracker::new(&machine, spec, DigConfig::default()).expect("tracker");
        let kin = Kinematics::new(&machine).expect("kin");
        let ([pa, pb], [a, b]) = drag_10_cm_deep(&kin);
        let (x0, x1) = (a[0].min(b[0]) + 0.03, a[0].max(b[0]) - 0.03);
        let unseen = |p: &[f32; 3]| p[0] > x0 && p[0] < x1 && p[1] > 0.0 && p[1] < 0.15;
        let view: Vec<[f32; 3]> = ground(None).into_iter().filter(|p| !unseen(p)).collect();
        dig_from_to(&mut d, &kin, &view, pa, pb);
        let mut report = None;
        for _ in 0..DigConfig::default().after_frames {
            report = d.on_cloud(&view, 40_000_000).or(report);
        }
        let r = report.expect("report").expect("volume");
        let hidden: Vec<&FilledCell> = d.filled.iter().filter(|c| c.seen_m.is_none()).collect();
        assert!(hidden.len() >= 3, "{r:?} {:?}", d.filled);
        let (zlo, zhi) = (a[2].min(b[2]) - 1e-3, a[2].max(b[2]) + 1e-3);
        for c in &hidden {
            // a cell of the strip (the clouds add up: a cell it covers in part is seen)
            let [x, y] = c.xy_m;
            assert!(
                x > x0 - 0.05 && x < x1 + 0.05 && y > 0.0 && y < 0.15,
                "{c:?}"
            );
            assert!(c.z_m >= zlo && c.z_m <= zhi, "{c:?} vs {a:?} {b:?}");
        }
        let least = hidden.len() as f64 * 0.05 * 0.05 * f64::from(-a[2].max(b[2]));
        assert!(
            r.volume.volume_m3 >= least,
            "{} < {least}",
            r.volume.volume_m3
        );
    }

    /// The lifted bucket's scan is measured: soil level at 0.1 m in the model's frame holds, by
    /// hand, 0.381 × (0.12 × 0.1 + ∫₋₀.₁₇₃₂⁰ (√(0.04 − x²) − 0.1) dx) = 0.381 × 0.024284 =
    /// 0.009252 m³. The scan (the bare inner surface above the soil, the soil surface every
    /// centimetre) is posed at the lifted pose; scans come only once the bucket has held still.
    #[test]
    fn the_lifted_bucket_is_scanned_and_its_soil_measured() {
        let machine = MachineConfig::thesis_default().expect("machine");
        let spec = GridSpec::covering(0.5, -2.5, 4.5, 2.5, 0.05).expect("spec");
        let mut d = DigTracker::new(&machine, spec, DigConfig::default()).expect("tracker");
        let kin = Kinematics::new(&machine).expect("kin");
        let (low, high) = ([-10.0, -75.0, -60.0], [35.0, -80.0, -120.0]);
        let level = 0.1f32;
        let params = BucketParams::of_machine(&machine);
        let mut model: Vec<[f32; 3]> = params
            .mesh()
            .sample(6000, 3)
            .into_iter()
            .filter(|p| p[2] > level + 0.005)
            .collect();
        for i in 0..60 {
            for j in 0..39 {
                let (x, y) = (
                    -0.3 + 0.005 + 0.01 * f64::from(i),
                    -0.19 + 0.01 * f64::from(j),
                );
                if params.floor_z(x).is_some_and(|z| z < f64::from(level)) {
                    model.push([x as f32, y as f32, level]);
                }
            }
        }
        let hi_state = |t_ms: u64| state(&kin, t_ms, high, 0.0);
        let q = kin
            .angles_from_strokes(hi_state(0).stroke_m)
            .expect("angles");
        let [_, _, joint, tip] = kin.machine_points(&q, 0.0);
        let pose = model_to_machine(&machine.bucket, joint, tip, 0.0);
        let scan: Vec<[f32; 3]> = model
            .iter()
            .map(|p| {
                let v = pose * Vector4::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]), 1.0);
                [v.x as f32, v.y as f32, v.z as f32]
            })
            .collect();
        d.on_machine_state(&hi_state(0)).expect("state");
        for _ in 0..3 {
            assert!(d.on_cloud(&ground(None), 0).is_none());
        }
        d.on_machine_state(&state(&kin, 10, low, 0.0)).expect("dig");
        // lifted, but only just: not still yet, so no scan is taken
        d.on_machine_state(&hi_state(20)).expect("state");
        assert!(d.on_cloud(&scan, 20_000_000).is_none());
        assert!(d.bucket_scan.is_empty());
        for t in (30..=300).step_by(10) {
            d.on_machine_state(&hi_state(t)).expect("state");
        }
        for _ in 0..3 {
            assert!(d.on_cloud(&scan, 300_000_000).is_none());
        }
        assert!(d.bucket_scan.len() > 3 * 1000, "{}", d.bucket_scan.len());
        d.on_machine_state(&state(&kin, 310, high, 40.0))
            .expect("away");
        let mut report = None;
        for _ in 0..DigConfig::default().after_frames {
            report = d.on_cloud(&ground(None), 310_000_000).or(report);
        }
        let r = report.expect("report").expect("volume");
        let b = r.bucket.expect("a bucket volume");
        assert_eq!(b.clouds, 3, "{b:?}");
        assert!(b.registered, "{b:?}");
        let truth = 0.009252;
        assert!(
            (b.volume_m3 - truth).abs() / truth < 0.03,
            "{b:?} vs {truth}"
        );
    }

    /// The stereo camera's view of the arm hanging over the ground is not ground: points 0.1 m
    /// from the arm's line (inside the envelope) are dropped and counted, the ground under the
    /// arm keeps its height; without a machine state nothing is dropped.
    #[test]
    fn the_machines_own_points_are_not_merged_as_ground() {
        let machine = MachineConfig::thesis_default().expect("machine");
        let spec = GridSpec::covering(0.5, -2.5, 4.5, 2.5, 0.05).expect("spec");
        let kin = Kinematics::new(&machine).expect("kin");
        let high = [35.0, -80.0, -120.0];
        let m = state(&kin, 0, high, 0.0);
        let q = kin.angles_from_strokes(m.stroke_m).expect("angles");
        let [_, p1, p2, _] = kin.machine_points(&q, 0.0);
        // 40 points along the arm (P1 → P2), 0.1 m to its side
        let arm: Vec<[f32; 3]> = (0..40)
            .map(|k| {
                let t = k as f32 / 39.0;
                [
                    p1[0] + t * (p2[0] - p1[0]),
                    0.1,
                    p1[2] + t * (p2[2] - p1[2]),
                ]
            })
            .collect();
        assert!(
            arm.iter().all(|p| p[2] > 0.3),
            "the arm is above the ground"
        );
        let mut cloud = ground(None);
        cloud.extend(&arm);
        let mut d = DigTracker::new(&machine, spec, DigConfig::default()).expect("tracker");
        d.on_machine_state(&m).expect("state");
        assert!(d.on_cloud(&cloud, 0).is_none());
        // and the ground under the upper structure (within its 0.8 m radius), which no sensor
        // sees on a real machine
        let under_body = ground(None)
            .iter()
            .filter(|p| p[0].hypot(p[1]) <= 0.8)
            .count() as u64;
        assert_eq!(d.machine_points_dropped, 40 + under_body);
        let g = d.current();
        let k = g.spec().index(p2[0], 0.1).expect("in the grid");
        assert!(g.cells()[k].mean_m.abs() < 1e-6, "{:?}", g.cells()[k]);
        // no machine state yet: every point is merged, the arm's too
        let mut blind = DigTracker::new(&machine, spec, DigConfig::default()).expect("tracker");
        assert!(blind.on_cloud(&cloud, 0).is_none());
        assert_eq!(blind.machine_points_dropped, 0);
        let k = blind
            .current()
            .spec()
            .index(p2[0], 0.1)
            .expect("in the grid");
        assert!(blind.current().cells()[k].mean_m > 0.1);
    }
    /// A cloud is cleaned of the machine as it stood at the cloud's time, not at the latest
    /// state: the arm's points from before a swing are dropped though the states that came
    /// after have the arm 40° away, and the same points in a cloud stamped after the swing are
    /// ground (nothing of the machine is there by then).
    #[test]
    fn a_cloud_is_cleaned_with_the_machine_at_its_own_time() {
        let machine = MachineConfig::thesis_default().expect("machine");
        let spec = GridSpec::covering(0.5, -2.5, 4.5, 2.5, 0.05).expect("spec");
        let kin = Kinematics::new(&machine).expect("kin");
        let high = [35.0, -80.0, -120.0];
        let q = kin
            .angles_from_strokes(state(&kin, 0, high, 0.0).stroke_m)
            .expect("angles");
        let [_, p1, p2, _] = kin.machine_points(&q, 0.0);
        // 40 points along the arm at swing 0, 0.1 m to its side, all outside the upper
        // structure's radius
        let arm: Vec<[f32; 3]> = (0..40)
            .map(|k| {
                let t = k as f32 / 39.0;
                [
                    p1[0] + t * (p2[0] - p1[0]),
                    0.1,
                    p1[2] + t * (p2[2] - p1[2]),
                ]
            })
            .collect();
        assert!(arm.iter().all(|p| p[0].hypot(p[1]) > 1.0 && p[2] > 0.3));
        let mut d = DigTracker::new(&machine, spec, DigConfig::default()).expect("tracker");
        // the swing from 0° to 40° in 200 ms, every 10 ms
        for k in 0..=20u64 {
            d.on_machine_state(&state(&kin, 10 * k, high, 2.0 * k as f32))
                .expect("state");
        }
        assert!(d.on_cloud(&arm, 0).is_none());
        assert_eq!(d.machine_points_dropped, 40, "stamped before the swing");
        assert!(d.on_cloud(&arm, 200_000_000).is_none());
        assert_eq!(d.machine_points_dropped, 40, "stamped after it: ground");
        // no state within 50 ms of the cloud (older than the history, or newer than the last
        // state by more): not merged, counted
        let mut late = DigTracker::new(&machine, spec, DigConfig::default()).expect("tracker");
        for k in 0..(ENVELOPE_HISTORY as u64 + 20) {
            let swing_deg = if k < 20 { 0.0 } else { 40.0 };
            late.on_machine_state(&state(&kin, 10 * k, high, swing_deg))
                .expect("state");
        }
        let merged = late.frames_merged;
        assert!(late.on_cloud(&arm, 0).is_none());
        let newest_ns = 10 * (ENVELOPE_HISTORY as u64 + 19) * 1_000_000;
        assert!(late.on_cloud(&arm, newest_ns + 60_000_000).is_none());
        assert_eq!(late.clouds_unposed, 2);
        assert_eq!(late.frames_merged, merged, "nothing merged");
        // 40 ms after the newest state: posed, cleaned with it (the arm has swung away)
        assert!(late.on_cloud(&arm, newest_ns + 40_000_000).is_none());
        assert_eq!(late.frames_merged, merged + 1);
        assert_eq!(late.machine_points_dropped, 0);
    }
}
