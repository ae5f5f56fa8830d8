//! Detection pipeline (thesis 4.2): sensor → machine transform, region of interest (4.2.2),
//! ground removal by MSAC plane fitting (4.2.1, deterministic seed), Euclidean clustering with
//! 0.4 m tolerance over a sorted voxel grid (not O(n²)), size limits from "smaller than a
//! human" to "larger than a vehicle", and axis-aligned boxes `[x y z l w h]` from min/max
//! (4.2.3).
//!
//! Clustering tolerance: 0.4 m horizontally, as the thesis. Vertically the VLP-16's rings are
//! 2° apart, 0.4 m apart already at 11.5 m: with an isotropic 0.4 m a person further away falls
//! apart into single rings. The vertical tolerance therefore grows with range to 1.2 × the ring
//! spacing (`max(0.4, 1.2·r·tan 2°)`). All buffers are kept between calls: after the first revolution nothing allocates
//! unless a revolution is larger than any before.

use ipc_schema::config::LidarMount;
use ipc_schema::msg::Detection;

/// How the ground is modelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroundModel {
    /// One MSAC plane (thesis 4.2.1): right for flat or uniformly sloped ground.
    Plane,
    /// A plane per concentric-zone bin (Patchwork++-like): right for dug ground, piles, steps.
    Zones,
}

/// Pipeline parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectConfig {
    /// The sensor's pose in the machine frame (tripod at the boom base, 6.3.1); the machine
    /// file's `[lidar]` section.
    pub mount: LidarMount,
    /// Region of interest: horizontal radius around the sensor, m.
    pub roi_radius_m: f32,
    /// Points closer than this to the sensor are the machine or the tripod, m.
    pub min_range_m: f32,
    /// MSAC inlier threshold: distance to the ground plane, m.
    pub ground_threshold_m: f32,
    /// MSAC iterations (fixed: bounded time).
    pub ground_iterations: u32,
    /// Largest ground tilt accepted, rad.
    pub ground_max_tilt_rad: f32,
    /// Seed of the deterministic sampler.
    pub seed: u64,
    /// Ground model: one MSAC plane, or a plane per zone bin.
    pub ground: GroundModel,
    /// Euclidean clustering tolerance, m (thesis: 0.4 m).
    pub cluster_tolerance_m: f32,
    /// Fewest points in a cluster.
    pub min_points: u32,
    /// Smallest box side kept along each axis (l, w, h), m — smaller than a human is noise.
    pub min_size_m: [f32; 3],
    /// Largest box side, m — larger than a vehicle is a structure or a merge.
    pub max_size_m: [f32; 3],
}

impl Default for DetectConfig {
    fn default() -> Self {
        Self {
            mount: LidarMount::default(),
            roi_radius_m: 30.0,
            min_range_m: 1.0,
            ground_threshold_m: 0.15,
            ground_iterations: 200,
            ground_max_tilt_rad: 25f32.to_radians(),
            seed: 0x5EED_0001,
            ground: GroundModel::Zones,
            cluster_tolerance_m: 0.4,
            min_points: 4,
            min_size_m: [0.0, 0.0, 0.3],
            max_size_m: [12.0, 12.0, 4.5],
        }
    }
}

/// What one run did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DetectStats {
    /// Points in the ROI.
    pub roi_points: u32,
    /// Points removed as the machine's own.
    pub masked_points: u32,
    /// Of those, ground.
    pub ground_points: u32,
    /// Clusters found before the size filter.
    pub clusters: u32,
    /// Boxes kept.
    pub boxes: u32,
    /// Boxes dropped because the output is full.
    pub dropped_boxes: u32,
    /// Fitted ground plane `n·p + d = 0` (unit normal, up).
    pub plane: [f32; 4],
}

/// The detector with its reusable buffers.
#[derive(Debug, Default)]
pub struct Detector {
    cfg: DetectConfig,
    pts: Vec<[f32; 3]>,
    obstacle: Vec<u32>,
    keys: Vec<(u64, u32)>,
    /// Zone ground: each point's bin, the bins' starts in `by_bin`, and (height, point) grouped
    /// by bin (a counting sort: ~500 bins, so no comparison sort of the whole cloud).
    bin_of_pt: Vec<u32>,
    bin_start: Vec<u32>,
    bin_fill: Vec<u32>,
    by_bin: Vec<(f32, u32)>,
    /// The obstacle points in `keys` order (contiguous for the neighbour scans).
    sorted: Vec<[f32; 3]>,
    /// Vertical clustering tolerance of each point of `sorted`.
    tol_z: Vec<f32>,
    cells: Vec<Voxel>,
    /// Union-find parent of each voxel.
    parent: Vec<u32>,
    /// Per component root: points, box.
    comp: Vec<(u32, [f32; 3], [f32; 3])>,
    rng: u64,
    mask: Option<crate::mask::MachineMask>,
    /// MSAC's scoring subset.
    subset: Lanes,
    /// Boxes before the output's capacity is applied.
    candidates: Vec<Detection>,
}

/// Points by coordinate in blocks of [`LANES`], the last < [`LANES`] points apart, so that
/// the MSAC score runs in SIMD lanes.
#[derive(Debug, Default)]
struct Lanes {
    x: Vec<[f32; LANES]>,
    y: Vec<[f32; LANES]>,
    z: Vec<[f32; LANES]>,
    /// The points after the last full block.
    rest: Vec<[f32; 3]>,
}

/// (outer radius, rings, sectors) per zone of the zone ground, after Patchwork++'s concentric
/// zone model.
const ZONES: [(f32, u32, u32); 4] = [
    (4.0, 2, 16),
    (12.0, 4, 32),
    (22.0, 4, 54),
    (f32::INFINITY, 4, 32),
];

/// Per zone, the unit vectors of its sector boundaries (at 2πk/n from +x, counter-clockwise).
static ZONE_SECTOR_DIRS: std::sync::LazyLock<[Vec<[f32; 2]>; 4]> = std::sync::LazyLock::new(|| {
    ZONES.map(|(_, _, n)| {
        (0..n)
            .map(|k| {
                let a = std::f64::consts::TAU * f64::from(k) / f64::from(n);
                [a.cos() as f32, a.sin() as f32]
            })
            .collect()
    })
});

/// The sector `⌊θ·n/τ⌋` of the direction (dx, dy), θ = atan2(dy, dx) in [0, τ), among the
/// `n` sectors whose boundaries are `dirs`: a first guess from a cheap arctangent (within
/// 0.004 rad, far inside the narrowest sector of 0.116 rad), taken as it is when it lies
/// farther than that from both boundaries, else corrected by the sign of the cross product
/// with the boundaries on either side. The bin is that of the exact angle
/// without a libm `atan2f` per point (which took a third of the zone ground's time).
fn sector_of(dx: f32, dy: f32, dirs: &[[f32; 2]]) -> u32 {
    use core::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};
    let n = dirs.len();
    if n == 0 {
        return 0;
    }
    let (ax, ay) = (dx.abs(), dy.abs());
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    if hi.is_nan() || hi <= 0.0 {
        return 0; // no direction: the first sector, as atan2(0, 0) = 0
    }
    let t = lo / hi;
    // atan(t) on [0, 1], error below 0.004 rad
    let mut a = t * (FRAC_PI_4 + 0.273 * (1.0 - t));
    if ay > ax {
        a = FRAC_PI_2 - a;
    }
    if dx < 0.0 {
        a = PI - a;
    }
    if dy < 0.0 {
        a = TAU - a;
    }
    // i32, not usize: f32 <-> u64 conversions are instruction sequences on x86-64, i32 ones
    // single instructions (n is at most a few hundred)
    let n_i = n.min(1 << 16) as i32;
    let per_rad = n_i as f32 / TAU;
    let f = a * per_rad;
    let guess_i = (f as i32).clamp(0, n_i - 1);
    // farther from both boundaries than the guess can be off (0.0038 rad; 0.005 with the
    // rounding): the guess is the sector, no table lookups (most points)
    let margin = 0.005 * per_rad;
    let frac = f - guess_i as f32;
    if frac > margin && frac < 1.0 - margin {
        return guess_i as u32;
    }
    let guess = guess_i as usize;
    // the direction is counter-clockwise of (or on) boundary k
    // (k ≤ n here: boundary n is boundary 0; no integer division in this per-point path)
    let wrap = |k: usize| if k >= n { k - n } else { k };
    let past = |k: usize| {
        dirs.get(wrap(k))
            .is_none_or(|b| b[0] * dy - b[1] * dx >= 0.0)
    };
    let k = if !past(guess) {
        wrap(guess + n - 1)
    } else if past(guess + 1) {
        wrap(guess + 1)
    } else {
        guess
    };
    k as u32
}

/// `⌊v⌋` by truncation and a correction: `f32::floor` is a libm call on baseline x86-64 (no
/// SSE4.1 `roundss`), three per point in the clustering's voxel keys. The same value for every
/// finite `v` within the i64 range (beyond 2²³ an f32 is already an integer).
fn floor_i64(v: f32) -> i64 {
    let t = v as i64;
    if (t as f32) > v {
        t - 1
    } else {
        t
    }
}

/// Horizontal distance from the swing axis (the machine frame's z axis) to the nearest point of
/// a box's footprint, m: how close the object is to the machine.
pub fn distance_to_machine_m(b: &Detection) -> f32 {
    let gap = |c: f32, half: f32| (c.abs() - 0.5 * half).max(0.0);
    let (gx, gy) = (gap(b.x_m, b.l_m), gap(b.y_m, b.w_m));
    (gx * gx + gy * gy).sqrt()
}

/// Writes as many of `boxes` as fit into `out`, the nearest to the machine first when they do
/// not all fit (a full list must lose the far side of the scene, not whatever comes last in
/// the clustering's order); returns (written, dropped). Ties keep their order.
pub fn keep_nearest(boxes: &mut [Detection], out: &mut [Detection]) -> (usize, u32) {
    if boxes.len() > out.len() {
        boxes.sort_by(|a, b| distance_to_machine_m(a).total_cmp(&distance_to_machine_m(b)));
    }
    let n = boxes.len().min(out.len());
    out[..n].copy_from_slice(&boxes[..n]);
    (n, (boxes.len() - n) as u32)
}

/// Lanes of the MSAC score (eight: two SSE registers, one AVX register).
const LANES: usize = 8;

impl Lanes {
    fn load<'a>(&mut self, pts: impl Iterator<Item = &'a [f32; 3]>) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.rest.clear();
        for p in pts {
            self.rest.push(*p);
            if self.rest.len() == LANES {
                let (mut x, mut y, mut z) = ([0.0; LANES], [0.0; LANES], [0.0; LANES]);
                for (l, q) in self.rest.iter().enumerate() {
                    (x[l], y[l], z[l]) = (q[0], q[1], q[2]);
                }
                self.x.push(x);
                self.y.push(y);
                self.z.push(z);
                self.rest.clear();
            }
        }
    }
}

/// MSAC cost Σ min(e², t²) of the plane `pl` (`n·p + d`, unit `n`) over `pts`; stops as soon
/// as the sum reaches `bound` (terms are never negative, so such a plane cannot beat the
/// best so far) and returns the partial sum, which is then ≥ `bound`.
fn msac_cost(pts: &Lanes, pl: [f32; 4], t2: f32, bound: f32) -> f32 {
    /// Blocks between two checks against the bound.
    const CHECK_EVERY: usize = 16;
    let term = |x: f32, y: f32, z: f32| {
        let e = pl[0] * x + pl[1] * y + pl[2] * z + pl[3];
        let e2 = e * e;
        if e2 < t2 {
            e2
        } else {
            t2
        }
    };
    let mut acc = [0.0f32; LANES];
    let blocks = pts.x.iter().zip(pts.y.iter()).zip(pts.z.iter());
    for (b, ((x, y), z)) in blocks.enumerate() {
        for l in 0..LANES {
            acc[l] += term(x[l], y[l], z[l]);
        }
        if (b + 1) % CHECK_EVERY == 0 && acc.iter().sum::<f32>() >= bound {
            return acc.iter().sum();
        }
    }
    acc.iter().sum::<f32>() + pts.rest.iter().map(|p| term(p[0], p[1], p[2])).sum::<f32>()
}

fn xorshift(s: &mut u64) -> u64 {
    let mut x = *s;
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    *s = x;
    x
}

#[derive(Debug, Clone, Copy, Default)]
struct Voxel {
    key: u64,
    start: u32,
    end: u32,
    /// Box of its points.
    lo: [f32; 3],
    hi: [f32; 3],
    /// Largest vertical tolerance of its points, m.
    tol_z: f32,
}

impl Detector {
    /// A detector.
    pub fn new(cfg: DetectConfig) -> Self {
        Self {
            cfg,
            ..Default::default()
        }
    }

    /// The configuration.
    pub fn config(&self) -> &DetectConfig {
        &self.cfg
    }

    /// The machine's envelope to remove from the next clouds (None: no machine state yet).
    pub fn set_machine_mask(&mut self, mask: Option<crate::mask::MachineMask>) {
        self.mask = mask;
    }

    /// Runs the pipeline on sensor-frame points; writes up to `out.len()` boxes (machine frame)
    /// and returns how many with the statistics.
    pub fn detect(
        &mut self,
        sensor_pts: impl Iterator<Item = [f32; 3]>,
        out: &mut [Detection],
    ) -> (usize, DetectStats) {
        let mut st = DetectStats::default();
        self.load(sensor_pts, &mut st);
        self.remove_ground(&mut st);
        let n = self.cluster(out, &mut st);
        (n, st)
    }

    /// Stage 1: transform to the machine frame and apply the region of interest.
    pub fn load(&mut self, sensor_pts: impl Iterator<Item = [f32; 3]>, st: &mut DetectStats) {
        let c = self.cfg;
        let r = c.mount.rotation();
        let [tx, ty, tz] = c.mount.position_m;
        self.pts.clear();
        for [x, y, z] in sensor_pts {
            if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                continue;
            }
            let p = [
                r[0][0] * x + r[0][1] * y + r[0][2] * z + tx,
                r[1][0] * x + r[1][1] * y + r[1][2] * z + ty,
                r[2][0] * x + r[2][1] * y + r[2][2] * z + tz,
            ];
            // horizontal distance from the sensor in the machine frame (a tilted mount's own
            // x-y plane is not horizontal)
            let r2 = (p[0] - tx).powi(2) + (p[1] - ty).powi(2);
            if r2 > c.roi_radius_m * c.roi_radius_m || r2 < c.min_range_m * c.min_range_m {
                continue;
            }
            if self.mask.is_some_and(|m| m.contains(p)) {
                st.masked_points += 1;
                continue;
            }
            self.pts.push(p);
        }
        st.roi_points = self.pts.len() as u32;
    }

    /// Stage 2: MSAC ground plane; keeps the points above it.
    pub fn remove_ground(&mut self, st: &mut DetectStats) {
        let c = self.cfg;
        // MSAC ground plane (deterministic): best of `ground_iterations` 3-point samples
        self.rng = c.seed | 1;
        let n = self.pts.len();
        let t2 = c.ground_threshold_m * c.ground_threshold_m;
        let mut best = (f32::INFINITY, [0.0f32, 0.0, 1.0, 0.0]);
        let cos_tilt = c.ground_max_tilt_rad.cos();
        if n >= 3 {
            // score on a bounded, evenly spaced subset for speed, laid out by coordinate
            let stride = (n / 2_000).max(1);
            self.subset.load(self.pts.iter().step_by(stride));
            for _ in 0..c.ground_iterations {
                let i = (xorshift(&mut self.rng) % n as u64) as usize;
                let j = (xorshift(&mut self.rng) % n as u64) as usize;
                let k = (xorshift(&mut self.rng) % n as u64) as usize;
                let (a, b, cc) = (self.pts[i], self.pts[j], self.pts[k]);
                let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                let v = [cc[0] - a[0], cc[1] - a[1], cc[2] - a[2]];
                let mut nrm = [
                    u[1] * v[2] - u[2] * v[1],
                    u[2] * v[0] - u[0] * v[2],
                    u[0] * v[1] - u[1] * v[0],
                ];
                let len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]).sqrt();
                if len < 1e-6 {
                    continue;
                }
                if nrm[2] < 0.0 {
                    nrm = [-nrm[0], -nrm[1], -nrm[2]];
                }
                let nrm = [nrm[0] / len, nrm[1] / len, nrm[2] / len];
                if nrm[2] < cos_tilt {
                    continue; // a wall, not the ground
                }
                let d = -(nrm[0] * a[0] + nrm[1] * a[1] + nrm[2] * a[2]);
                let cost = msac_cost(&self.subset, [nrm[0], nrm[1], nrm[2], d], t2, best.0);
                if cost < best.0 {
                    best = (cost, [nrm[0], nrm[1], nrm[2], d]);
                }
            }
        }
        let pl = best.1;
        st.plane = pl;
        self.obstacle.clear();
        match c.ground {
            GroundModel::Plane => {
                for (i, p) in self.pts.iter().enumerate() {
                    let e = pl[0] * p[0] + pl[1] * p[1] + pl[2] * p[2] + pl[3];
                    if e > c.ground_threshold_m {
                        self.obstacle.push(i as u32);
                    } else {
                        st.ground_points += 1;
                    }
                }
            }
            GroundModel::Zones => self.zone_ground(pl, st),
        }
    }

    /// Zone-wise ground (in the spirit of Patchwork++): concentric zones split into rings and
    /// sectors; in every bin a plane is fitted (PCA) to its lowest points, accepted when it is
    /// upright and flat, and the bin's points within the threshold of it are ground. A bin with
    /// too few points, or whose plane is rejected, falls back to the global MSAC plane.
    fn zone_ground(&mut self, global: [f32; 4], st: &mut DetectStats) {
        let c = self.cfg;
        let [tx, ty, _] = c.mount.position_m;
        let dirs = &*ZONE_SECTOR_DIRS;
        let bin_of = |p: &[f32; 3]| -> u32 {
            let (dx, dy) = (p[0] - tx, p[1] - ty);
            let r = (dx * dx + dy * dy).sqrt();
            let mut base = 0u32;
            let mut inner = c.min_range_m;
            for ((outer, rings, sectors), zone_dirs) in ZONES.into_iter().zip(dirs.iter()) {
                if r < outer || outer.is_infinite() {
                    let outer = if outer.is_infinite() {
                        c.roi_radius_m.max(inner + 1.0)
                    } else {
                        outer
                    };
                    let ring = (((r - inner) / (outer - inner)) * rings as f32)
                        .clamp(0.0, rings as f32 - 1.0) as u32;
                    let sector = sector_of(dx, dy, zone_dirs).min(sectors - 1);
                    return base + ring * sectors + sector;
                }
                base += rings * sectors;
                inner = outer;
            }
            base
        };
        // counting sort of the points by bin
        let nbins = ZONES.iter().map(|(_, r, s)| r * s).sum::<u32>() as usize + 1;
        self.bin_of_pt.clear();
        self.bin_of_pt
            .extend(self.pts.iter().map(|p| bin_of(p).min(nbins as u32 - 1)));
        self.bin_start.clear();
        self.bin_start.resize(nbins + 1, 0);
        for &b in &self.bin_of_pt {
            self.bin_start[b as usize + 1] += 1;
        }
        for b in 0..nbins {
            self.bin_start[b + 1] += self.bin_start[b];
        }
        self.by_bin.clear();
        self.by_bin.resize(self.pts.len(), (0.0, 0));
        self.bin_fill.clear();
        self.bin_fill.extend_from_slice(&self.bin_start[..nbins]);
        for (i, &b) in self.bin_of_pt.iter().enumerate() {
            let at = &mut self.bin_fill[b as usize];
            self.by_bin[*at as usize] = (self.pts[i][2], i as u32);
            *at += 1;
        }
        let thr = c.ground_threshold_m;
        let cos_up = 45f32.to_radians().cos();
        for bin in 0..nbins {
            let (i, j) = (
                self.bin_start[bin] as usize,
                self.bin_start[bin + 1] as usize,
            );
            let n = j - i;
            if n == 0 {
                continue;
            }
            let pts_of_bin = &mut self.by_bin[i..j];
            // seeds (as Patchwork++): points no higher than the mean of the lowest 20 % + 0.35 m
            // (a 2 m bin on a 10° slope spans 0.35 m); the lowest 20 % by selection, not a sort
            let lpr_n = (n / 5).max(1).min(n);
            if lpr_n < n {
                pts_of_bin.select_nth_unstable_by(lpr_n - 1, |a, b| a.0.total_cmp(&b.0));
            }
            let lpr: f32 = pts_of_bin[..lpr_n].iter().map(|e| e.0).sum::<f32>() / lpr_n as f32;
            // the seeds first (in-place partition)
            let mut seeds = 0;
            for k in 0..n {
                if pts_of_bin[k].0 <= lpr + 0.35 {
                    pts_of_bin.swap(k, seeds);
                    seeds += 1;
                }
            }
            let seeds = seeds.max(1);
            let mut plane = global;
            if seeds >= 6 {
                let mut mean = [0.0f32; 3];
                for e in &self.by_bin[i..i + seeds] {
                    let p = self.pts[e.1 as usize];
                    for a in 0..3 {
                        mean[a] += p[a] / seeds as f32;
                    }
                }
                let mut cov = nalgebra::Matrix3::<f32>::zeros();
                for e in &self.by_bin[i..i + seeds] {
                    let p = self.pts[e.1 as usize];
                    let d = nalgebra::Vector3::new(p[0] - mean[0], p[1] - mean[1], p[2] - mean[2]);
                    cov += d * d.transpose();
                }
                let eig = nalgebra::SymmetricEigen::new(cov / seeds as f32);
                let k = eig.eigenvalues.imin();
                let mut nrm = eig.eigenvectors.column(k).into_owned();
                if nrm.z < 0.0 {
                    nrm = -nrm;
                }
                let flat = eig.eigenvalues[k] < (thr * thr);
                // the seeds must span an area: one ring's arc is a line, its "plane" is arbitrary
                let mut ev = [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]];
                ev.sort_by(f32::total_cmp);
                let flat = flat && ev[1] > 0.05 * 0.05;
                // a local plane must also stay near the global ground (not a roof or a table)
                let near_global =
                    (global[0] * mean[0] + global[1] * mean[1] + global[2] * mean[2] + global[3])
                        .abs()
                        < 1.5;
                if nrm.z >= cos_up && flat && near_global {
                    plane = [
                        nrm.x,
                        nrm.y,
                        nrm.z,
                        -(nrm.x * mean[0] + nrm.y * mean[1] + nrm.z * mean[2]),
                    ];
                }
            }
            for e in &self.by_bin[i..j] {
                let p = self.pts[e.1 as usize];
                let d = plane[0] * p[0] + plane[1] * p[1] + plane[2] * p[2] + plane[3];
                if d > thr {
                    self.obstacle.push(e.1);
                } else {
                    st.ground_points += 1;
                }
            }
        }
    }

    /// Stage 3: Euclidean clustering and boxes; returns the number of boxes written.
    ///
    /// Two points are neighbours when they are within the tolerance horizontally and within
    /// the larger of their two vertical tolerances; a cluster is a connected set of
    /// neighbours (exact Euclidean clustering, independent of the order of the points).
    ///
    /// Points are sorted into voxels small enough that any two points of one voxel are
    /// neighbours (horizontal side tol/√2, height tol): a voxel is one node. Two nearby voxels
    /// are joined (union-find) at the first neighbouring pair of points found between them, so
    /// a point pair is tested only until its voxels are known to be connected — not once per
    /// point of a dense voxel, as a point-by-point flood fill does.
    pub fn cluster(&mut self, out: &mut [Detection], st: &mut DetectStats) -> usize {
        let c = self.cfg;
        let [tx, ty, _] = c.mount.position_m;
        let tol = c.cluster_tolerance_m.max(0.01);
        let ring_gap = 2f32.to_radians().tan() * 1.2;
        let range_of = |x: f32, y: f32| ((x - tx).powi(2) + (y - ty).powi(2)).sqrt();
        // a hair under tol/√2 and tol: rounding can never put two non-neighbours in one voxel
        let side = tol * core::f32::consts::FRAC_1_SQRT_2 * 0.999;
        let cell_z = tol * 0.999;
        let key = |(a, b, cc): (i64, i64, i64)| -> u64 {
            (((a + (1 << 20)) as u64) << 42)
                | (((b + (1 << 20)) as u64) << 21)
                | ((cc + (1 << 20)) as u64)
        };
        let unpack = |k: u64| -> (i64, i64, i64) {
            (
                ((k >> 42) & 0x1F_FFFF) as i64 - (1 << 20),
                ((k >> 21) & 0x1F_FFFF) as i64 - (1 << 20),
                (k & 0x1F_FFFF) as i64 - (1 << 20),
            )
        };
        // points sorted by voxel key, each with its vertical tolerance
        self.keys.clear();
        for &i in &self.obstacle {
            let p = self.pts[i as usize];
            let k = key((
                floor_i64(p[0] / side),
                floor_i64(p[1] / side),
                floor_i64(p[2] / cell_z),
            ));
            self.keys.push((k, i));
        }
        // by key only: the order within a voxel changes nothing (components are exact)
        self.keys.sort_unstable_by_key(|e| e.0);
        self.sorted.clear();
        self.sorted
            .extend(self.keys.iter().map(|e| self.pts[e.1 as usize]));
        self.tol_z.clear();
        self.tol_z.extend(
            self.sorted
                .iter()
                .map(|p| tol.max(ring_gap * range_of(p[0], p[1]))),
        );
        // voxels: [start, end) into `sorted`, the box of their points, their largest tol_z
        self.cells.clear();
        let mut i = 0;
        while i < self.keys.len() {
            let k = self.keys[i].0;
            let mut v = Voxel {
                key: k,
                start: i as u32,
                end: i as u32,
                lo: self.sorted[i],
                hi: self.sorted[i],
                tol_z: 0.0,
            };
            while i < self.keys.len() && self.keys[i].0 == k {
                let p = self.sorted[i];
                for ((lo, hi), x) in v.lo.iter_mut().zip(v.hi.iter_mut()).zip(p) {
                    *lo = lo.min(x);
                    *hi = hi.max(x);
                }
                v.tol_z = v.tol_z.max(self.tol_z[i]);
                i += 1;
            }
            v.end = i as u32;
            self.cells.push(v);
        }
        // union-find over voxels; a root is its component's first voxel in key order
        self.parent.clear();
        self.parent.extend(0..self.cells.len() as u32);
        fn find(parent: &mut [u32], mut v: u32) -> u32 {
            while parent[v as usize] != v {
                let up = parent[parent[v as usize] as usize];
                parent[v as usize] = up; // path halving
                v = up;
            }
            v
        }
        let tol2 = tol * tol;
        // horizontal reach in voxels (neighbours can be two columns away), and the range a
        // voxel two columns out can add to the vertical tolerance
        let reach = (tol / side).ceil() as i64;
        let ring_slack = ring_gap * (reach + 1) as f32 * side * core::f32::consts::SQRT_2;
        for a in 0..self.cells.len() {
            let va = self.cells[a];
            let (cx, cy, cz) = unpack(va.key);
            // only voxels after this one in key order: each pair is looked at once, so the
            // vertical reach covers the larger tolerance of both
            let kz = ((va.tol_z + ring_slack) / cell_z).ceil() as i64;
            for dx in 0..=reach {
                let k_lo = key((cx + dx, cy - reach, cz - kz)).max(va.key + 1);
                let k_hi = key((cx + dx, cy + reach, cz + kz));
                let mut b = self.cells.partition_point(|v| v.key < k_lo);
                while b < self.cells.len() && self.cells[b].key <= k_hi {
                    let (bi, vb) = (b, self.cells[b]);
                    b += 1;
                    let (_, _, bz) = unpack(vb.key);
                    if (bz - cz).abs() > kz {
                        continue;
                    }
                    // the boxes of the points: too far apart for any pair
                    let gap = |i: usize| (va.lo[i] - vb.hi[i]).max(vb.lo[i] - va.hi[i]).max(0.0);
                    let (gx, gy, gz) = (gap(0), gap(1), gap(2));
                    if gx * gx + gy * gy > tol2 || gz > va.tol_z.max(vb.tol_z) {
                        continue;
                    }
                    let (ra, rb) = (
                        find(&mut self.parent, a as u32),
                        find(&mut self.parent, bi as u32),
                    );
                    if ra == rb {
                        continue;
                    }
                    let mut joined = false;
                    'pairs: for pa in va.start as usize..va.end as usize {
                        let p = self.sorted[pa];
                        let tza = self.tol_z[pa];
                        for pb in vb.start as usize..vb.end as usize {
                            let q = self.sorted[pb];
                            let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
                            if d2 <= tol2 && (q[2] - p[2]).abs() <= tza.max(self.tol_z[pb]) {
                                joined = true;
                                break 'pairs;
                            }
                        }
                    }
                    if joined {
                        let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
                        self.parent[hi as usize] = lo;
                    }
                }
            }
        }
        // components: point count and box, gathered at the root
        self.comp.clear();
        self.comp.resize(self.cells.len(), (0, [0.0; 3], [0.0; 3]));
        for v in 0..self.cells.len() {
            let r = find(&mut self.parent, v as u32) as usize;
            let cell = self.cells[v];
            let e = &mut self.comp[r];
            if e.0 == 0 {
                (e.1, e.2) = (cell.lo, cell.hi);
            }
            e.0 += cell.end - cell.start;
            for a in 0..3 {
                e.1[a] = e.1[a].min(cell.lo[a]);
                e.2[a] = e.2[a].max(cell.hi[a]);
            }
        }
        self.candidates.clear();
        for r in 0..self.cells.len() {
            if self.parent[r] as usize != r {
                continue;
            }
            let (count, lo, hi) = self.comp[r];
            st.clusters += 1;
            let size = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
            let ok = count >= c.min_points
                && (0..3).all(|a| size[a] >= c.min_size_m[a] && size[a] <= c.max_size_m[a]);
            if !ok {
                continue;
            }
            self.candidates.push(Detection {
                x_m: 0.5 * (lo[0] + hi[0]),
                y_m: 0.5 * (lo[1] + hi[1]),
                z_m: 0.5 * (lo[2] + hi[2]),
                l_m: size[0],
                w_m: size[1],
                h_m: size[2],
                point_count: count,
                yaw_rad: 0.0,
                time_of_validity_ns: 0,
            });
        }
        let (nboxes, dropped) = keep_nearest(&mut self.candidates, out);
        st.dropped_boxes += dropped;
        st.boxes = nboxes as u32;
        nboxes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize) -> Vec<[f32; 3]> {
        let mut s = 7u64;
        (0..n)
            .map(|_| {
                let mut u = || (xorshift(&mut s) % 10_000) as f32 / 10_000.0;
                [20.0 * u() - 10.0, 20.0 * u() - 10.0, 0.5 * u() - 0.25]
            })
            .collect()
    }

    fn direct(pts: &[[f32; 3]], pl: [f32; 4], t2: f32) -> f32 {
        pts.iter()
            .map(|p| {
                let e = pl[0] * p[0] + pl[1] * p[1] + pl[2] * p[2] + pl[3];
                (e * e).min(t2)
            })
            .sum()
    }

    /// The sector from the boundaries' cross products is that of `atan2` wherever the
    /// direction is not within rounding of a boundary.
    #[test]
    fn sector_of_matches_atan2_binning() {
        use core::f32::consts::TAU;
        let mut s = 11u64;
        for (zi, dirs) in ZONE_SECTOR_DIRS.iter().enumerate() {
            let n = dirs.len() as u32;
            assert_eq!(n, ZONES[zi].2);
            let mut checked = 0;
            for i in 0..20_000u32 {
                // every boundary exactly, then random directions and lengths
                let (dx, dy) = if i < n {
                    let a = f64::from(i) * std::f64::consts::TAU / f64::from(n) + 1e-4;
                    (a.cos() as f32 * 7.0, a.sin() as f32 * 7.0)
                } else {
                    let u = (xorshift(&mut s) % 1_000_000) as f32 / 1_000_000.0;
                    let r = 0.5 + (xorshift(&mut s) % 30_000) as f32 / 1_000.0;
                    ((u * TAU).cos() * r, (u * TAU).sin() * r)
                };
                let a = dy.atan2(dx).rem_euclid(TAU);
                let f = a / TAU * n as f32;
                if (f - f.round()).abs() < 1e-4 {
                    continue; // on a boundary within rounding: either side is right
                }
                let want = (f as u32).min(n - 1);
                assert_eq!(sector_of(dx, dy, dirs), want, "zone {zi} ({dx}, {dy})");
                checked += 1;
            }
            assert!(checked > 19_000, "{checked}");
        }
        // the axes and the origin
        let d = &ZONE_SECTOR_DIRS[0];
        assert_eq!(sector_of(1.0, 0.0, d), 0);
        assert_eq!(sector_of(0.0, 1.0, d), 4);
        assert_eq!(sector_of(-1.0, 0.0, d), 8);
        assert_eq!(sector_of(0.0, -1.0, d), 12);
        assert_eq!(sector_of(0.0, 0.0, d), 0);
    }

    /// The clusters of the definition: every pair of points tested, neighbours joined
    /// (union-find), components' boxes; sorted for comparison.
    fn brute_force_boxes(det: &Detector, pts: &[[f32; 3]]) -> Vec<[i64; 7]> {
        let c = det.cfg;
        let [tx, ty, _] = c.mount.position_m;
        let tol = c.cluster_tolerance_m;
        let tz = |p: &[f32; 3]| {
            let r = ((p[0] - tx).powi(2) + (p[1] - ty).powi(2)).sqrt();
            tol.max(2f32.to_radians().tan() * 1.2 * r)
        };
        let mut parent: Vec<usize> = (0..pts.len()).collect();
        fn root(p: &mut [usize], mut v: usize) -> usize {
            while p[v] != v {
                v = p[v];
            }
            v
        }
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                let (p, q) = (pts[i], pts[j]);
                let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
                if d2 <= tol * tol && (p[2] - q[2]).abs() <= tz(&p).max(tz(&q)) {
                    let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
        let mut comps: std::collections::BTreeMap<usize, (u32, [f32; 3], [f32; 3])> =
            Default::default();
        for (i, p) in pts.iter().enumerate() {
            let r = root(&mut parent, i);
            let e = comps.entry(r).or_insert((0, *p, *p));
            e.0 += 1;
            for ((lo, hi), x) in e.1.iter_mut().zip(e.2.iter_mut()).zip(p) {
                *lo = lo.min(*x);
                *hi = hi.max(*x);
            }
        }
        let mut v: Vec<[i64; 7]> = comps
            .values()
            .filter(|(n, lo, hi)| {
                *n >= c.min_points
                    && (0..3).all(|a| {
                        let s = hi[a] - lo[a];
                        s >= c.min_size_m[a] && s <= c.max_size_m[a]
                    })
            })
            .map(|(n, lo, hi)| {
                let mm = |v: f32| (v * 1000.0).round() as i64;
                [
                    mm(lo[0]),
                    mm(lo[1]),
                    mm(lo[2]),
                    mm(hi[0]),
                    mm(hi[1]),
                    mm(hi[2]),
                    i64::from(*n),
                ]
            })
            .collect();
        v.sort_unstable();
        v
    }

    /// The voxel union-find clustering finds exactly the clusters of the definition, on
    /// random scenes of blobs, thin poles and far sparse points (where the vertical tolerance
    /// grows with range).
    #[test]
    fn clustering_equals_the_pairwise_definition() {
        let mut s = 99u64;
        let mut u = move || (xorshift(&mut s) % 1_000_000) as f32 / 1_000_000.0;
        for scene in 0..12 {
            let mut pts = Vec::new();
            for _ in 0..(5 + scene) {
                let (cx, cy) = (60.0 * u() - 30.0, 60.0 * u() - 30.0);
                let (sx, sy, sz) = (2.0 * u(), 2.0 * u(), 2.5 * u());
                let n = 5 + (u() * 120.0) as usize;
                for _ in 0..n {
                    pts.push([cx + sx * u(), cy + sy * u(), sz * u() - 0.5]);
                }
            }
            // sparse points: some connect, most not
            for _ in 0..300 {
                pts.push([60.0 * u() - 30.0, 60.0 * u() - 30.0, 3.0 * u()]);
            }
            let mut det = Detector::new(DetectConfig {
                min_points: 1,
                min_size_m: [0.0; 3],
                ..DetectConfig::default()
            });
            det.pts = pts.clone();
            det.obstacle = (0..pts.len() as u32).collect();
            let mut out = vec![Detection::default(); 4096];
            let mut st = DetectStats::default();
            let n = det.cluster(&mut out, &mut st);
            let mut got: Vec<[i64; 7]> = out[..n]
                .iter()
                .map(|d| {
                    let mm = |v: f32| (v * 1000.0).round() as i64;
                    [
                        mm(d.x_m - 0.5 * d.l_m),
                        mm(d.y_m - 0.5 * d.w_m),
                        mm(d.z_m - 0.5 * d.h_m),
                        mm(d.x_m + 0.5 * d.l_m),
                        mm(d.y_m + 0.5 * d.w_m),
                        mm(d.z_m + 0.5 * d.h_m),
                        i64::from(d.point_count),
                    ]
                })
                .collect();
            got.sort_unstable();
            let want = brute_force_boxes(&det, &pts);
            assert!(want.len() > 20, "scene {scene}: {}", want.len());
            assert_eq!(got.len(), want.len(), "scene {scene}");
            for (g, w) in got.iter().zip(&want) {
                // centre ± half size round trips to within a millimetre
                assert!(
                    g[6] == w[6] && g.iter().zip(w).take(6).all(|(a, b)| (a - b).abs() <= 1),
                    "scene {scene}: {g:?} vs {w:?}"
                );
            }
        }
    }

    #[test]
    fn floor_i64_is_floor() {
        for v in [
            0.0f32,
            -0.0,
            0.4,
            -0.4,
            1.0,
            -1.0,
            2.5,
            -2.5,
            -0.999_999,
            1e-30,
            -1e-30,
            8_388_607.5,
            -8_388_607.5,
            3e9,
            -3e9,
        ] {
            assert_eq!(floor_i64(v), v.floor() as i64, "{v}");
        }
        let mut s = 3u64;
        for _ in 0..100_000 {
            let v = ((xorshift(&mut s) % 2_000_000) as f32 - 1_000_000.0) / 997.0;
            assert_eq!(floor_i64(v), v.floor() as i64, "{v}");
        }
    }

    /// The lane-wise score equals the plain sum, whatever is left after the last full block;
    /// a score stopped at the bound is still at least the bound.
    #[test]
    fn msac_cost_equals_the_plain_sum_and_stops_only_above_the_bound() {
        let t2 = 0.15f32 * 0.15;
        let pl = [0.0, 0.0, 1.0, 0.05];
        for n in [1, 7, 8, 9, 127, 128, 129, 2_000, 2_003] {
            let pts = cloud(n);
            let mut lanes = Lanes::default();
            lanes.load(pts.iter());
            let want = direct(&pts, pl, t2);
            let got = msac_cost(&lanes, pl, t2, f32::INFINITY);
            assert!(
                (got - want).abs() <= 1e-4 * want.max(1.0),
                "{n}: {got} vs {want}"
            );
            // a bound below the true cost: the result is still not below the bound
            let bound = 0.5 * want;
            assert!(msac_cost(&lanes, pl, t2, bound) >= bound, "{n}");
            // a bound above it: the full cost
            let full = msac_cost(&lanes, pl, t2, 2.0 * want + 1.0);
            assert!((full - want).abs() <= 1e-4 * want.max(1.0), "{n}");
        }
        let mut empty = Lanes::default();
        empty.load([].iter());
        assert_eq!(msac_cost(&empty, pl, t2, 1.0), 0.0);
    }
}
