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
    cells: Vec<Voxel>,
    /// Neighbour voxels of every visited voxel (`Voxel::nbrs` indexes into it).
    nbr_list: Vec<u32>,
    cell_of: Vec<u32>,
    queue: Vec<u32>,
    rng: u64,
    mask: Option<crate::mask::MachineMask>,
    /// MSAC's scoring subset.
    subset: Lanes,
}

/// Points by coordinate in blocks of [`LANES`] (the last block padded with copies of the first
/// point, counted apart), so that the MSAC score runs in SIMD lanes.
#[derive(Debug, Default)]
struct Lanes {
    x: Vec<[f32; LANES]>,
    y: Vec<[f32; LANES]>,
    z: Vec<[f32; LANES]>,
    /// Padding entries in the last block.
    pad: usize,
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
/// 0.004 rad, far inside the narrowest sector of 0.116 rad), then corrected by the sign of the
/// cross product with the boundaries on either side. The bin is that of the exact angle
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
    let guess = ((a * (n as f32 / TAU)) as usize).min(n - 1);
    // the direction is counter-clockwise of (or on) boundary k
    let past = |k: usize| dirs.get(k % n).is_none_or(|b| b[0] * dy - b[1] * dx >= 0.0);
    let k = if !past(guess) {
        (guess + n - 1) % n
    } else if past(guess + 1) {
        (guess + 1) % n
    } else {
        guess
    };
    k as u32
}

/// Lanes of the MSAC score (eight: two SSE registers, one AVX register).
const LANES: usize = 8;

impl Lanes {
    fn load<'a>(&mut self, pts: impl Iterator<Item = &'a [f32; 3]>) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.pad = 0;
        let mut first = None;
        let mut k = LANES;
        for p in pts {
            if k == LANES {
                let f = *first.get_or_insert(*p);
                self.x.push([f[0]; LANES]);
                self.y.push([f[1]; LANES]);
                self.z.push([f[2]; LANES]);
                k = 0;
            }
            if let (Some(x), Some(y), Some(z)) =
                (self.x.last_mut(), self.y.last_mut(), self.z.last_mut())
            {
                x[k] = p[0];
                y[k] = p[1];
                z[k] = p[2];
            }
            k += 1;
        }
        if !self.x.is_empty() {
            self.pad = LANES - k;
        }
    }
}

/// MSAC cost Σ min(e², t²) of the plane `pl` (`n·p + d`, unit `n`) over `pts`; stops as soon
/// as the sum reaches `bound` (terms are never negative, so such a plane cannot beat the
/// best so far) and returns the partial sum, which is then ≥ `bound`.
fn msac_cost(pts: &Lanes, pl: [f32; 4], t2: f32, bound: f32) -> f32 {
    /// Blocks between two checks against the bound.
    const CHECK_EVERY: usize = 16;
    let mut acc = [0.0f32; LANES];
    // the last block (with the padding) is never checked: its padding would count
    let last = pts.x.len().saturating_sub(1);
    let blocks = pts.x.iter().zip(pts.y.iter()).zip(pts.z.iter());
    for (b, ((x, y), z)) in blocks.enumerate() {
        for l in 0..LANES {
            let e = pl[0] * x[l] + pl[1] * y[l] + pl[2] * z[l] + pl[3];
            let e2 = e * e;
            acc[l] += if e2 < t2 { e2 } else { t2 };
        }
        if (b + 1) % CHECK_EVERY == 0 && b < last && acc.iter().sum::<f32>() >= bound {
            return acc.iter().sum();
        }
    }
    // the padding repeats the first point: take its term out again
    let first = match (pts.x.first(), pts.y.first(), pts.z.first()) {
        (Some(x), Some(y), Some(z)) => {
            let e = pl[0] * x[0] + pl[1] * y[0] + pl[2] * z[0] + pl[3];
            (e * e).min(t2)
        }
        _ => 0.0,
    };
    (acc.iter().sum::<f32>() - pts.pad as f32 * first).max(0.0)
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
    cursor: u32,
    /// `[start, end)` of this voxel's neighbours in `Detector::nbr_list`, once visited.
    nbrs: Option<(u32, u32)>,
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
    /// Points are sorted by voxel (tol × tol × tol_z,max); each voxel keeps a cursor that
    /// separates its labelled points from the unlabelled ones, so that a point is examined by
    /// a neighbour search only while it is still unlabelled, and each voxel's 27 neighbours are
    /// looked up once. Exact Euclidean clustering, near-linear on dense scans.
    pub fn cluster(&mut self, out: &mut [Detection], st: &mut DetectStats) -> usize {
        let c = self.cfg;
        let [tx, ty, _] = c.mount.position_m;
        let tol = c.cluster_tolerance_m.max(0.01);
        let ring_gap = 2f32.to_radians().tan() * 1.2;
        let tol_z_of = |p: &[f32; 3]| -> f32 {
            let r = ((p[0] - tx).powi(2) + (p[1] - ty).powi(2)).sqrt();
            tol.max(ring_gap * r)
        };
        // voxels as tall as the smallest vertical tolerance; a voxel looks as many voxels up and
        // down as the largest vertical tolerance in it needs (far voxels: more). Tall voxels
        // (one per column) made every point rescan the column's unlabelled points above and
        // below it: 145 distance tests per point on the capture.
        let cell_z = tol;
        let cell = |p: &[f32; 3]| -> (i64, i64, i64) {
            (
                (p[0] / tol).floor() as i64,
                (p[1] / tol).floor() as i64,
                (p[2] / cell_z).floor() as i64,
            )
        };
        let key = |(a, b, cc): (i64, i64, i64)| -> u64 {
            (((a + (1 << 20)) as u64) << 42)
                | (((b + (1 << 20)) as u64) << 21)
                | ((cc + (1 << 20)) as u64)
        };
        // points sorted by voxel key
        self.keys.clear();
        for &i in &self.obstacle {
            self.keys.push((key(cell(&self.pts[i as usize])), i));
        }
        self.keys.sort_unstable();
        self.sorted.clear();
        self.sorted
            .extend(self.keys.iter().map(|e| self.pts[e.1 as usize]));
        // voxels: [start, end) ranges into `keys`, a cursor (first unlabelled), neighbours
        self.cells.clear();
        let mut i = 0;
        while i < self.keys.len() {
            let k = self.keys[i].0;
            let mut j = i;
            while j < self.keys.len() && self.keys[j].0 == k {
                j += 1;
            }
            self.cells.push(Voxel {
                key: k,
                start: i as u32,
                end: j as u32,
                cursor: i as u32,
                nbrs: None,
            });
            i = j;
        }
        self.nbr_list.clear();
        // slot of each key entry's voxel
        self.cell_of.clear();
        self.cell_of.resize(self.keys.len(), 0);
        for (ci, v) in self.cells.iter().enumerate() {
            for e in v.start..v.end {
                self.cell_of[e as usize] = ci as u32;
            }
        }
        let unpack = |k: u64| -> (i64, i64, i64) {
            (
                ((k >> 42) & 0x1F_FFFF) as i64 - (1 << 20),
                ((k >> 21) & 0x1F_FFFF) as i64 - (1 << 20),
                (k & 0x1F_FFFF) as i64 - (1 << 20),
            )
        };
        let mut nboxes = 0usize;
        let tol2 = tol * tol;
        for seed_cell in 0..self.cells.len() {
            while self.cells[seed_cell].cursor < self.cells[seed_cell].end {
                // take the first unlabelled point of this voxel as a new cluster's seed
                let v = self.cells[seed_cell];
                let seed_entry = v.cursor as usize;
                self.cells[seed_cell].cursor += 1;
                let id = st.clusters;
                st.clusters += 1;
                self.queue.clear();
                self.queue.push(seed_entry as u32);
                let mut lo = self.sorted[seed_entry];
                let mut hi = lo;
                let mut count = 0u32;
                let mut qi = 0;
                while qi < self.queue.len() {
                    let e = self.queue[qi] as usize;
                    qi += 1;
                    let p = self.sorted[e];
                    count += 1;
                    for a in 0..3 {
                        lo[a] = lo[a].min(p[a]);
                        hi[a] = hi[a].max(p[a]);
                    }
                    let tz = tol_z_of(&p);
                    let ci = self.cell_of[e] as usize;
                    let (n0, n1) = match self.cells[ci].nbrs {
                        Some(r) => r,
                        None => {
                            let (cx, cy, cz) = unpack(self.cells[ci].key);
                            // farthest horizontal distance of this voxel from the sensor
                            let far = |v: i64, t: f32| {
                                let lo = v as f32 * tol - t;
                                lo.abs().max((lo + tol).abs())
                            };
                            let r_far = (far(cx, tx).powi(2) + far(cy, ty).powi(2)).sqrt();
                            let kz = (tol.max(ring_gap * r_far) / cell_z).ceil().max(1.0) as i64;
                            let n0 = self.nbr_list.len() as u32;
                            for dx in -1..=1 {
                                for dy in -1..=1 {
                                    // one column of voxels is one contiguous key range
                                    let k_lo = key((cx + dx, cy + dy, cz - kz));
                                    let k_hi = key((cx + dx, cy + dy, cz + kz));
                                    let mut at = self.cells.partition_point(|v| v.key < k_lo);
                                    while at < self.cells.len() && self.cells[at].key <= k_hi {
                                        self.nbr_list.push(at as u32);
                                        at += 1;
                                    }
                                }
                            }
                            let r = (n0, self.nbr_list.len() as u32);
                            self.cells[ci].nbrs = Some(r);
                            r
                        }
                    };
                    let _ = id;
                    for slot in n0..n1 {
                        let nc = self.nbr_list[slot as usize];
                        let nc = nc as usize;
                        if self.cells[nc].cursor >= self.cells[nc].end {
                            continue; // every point of that voxel is labelled
                        }
                        // skip a voxel whose box is farther than the tolerance from `p`
                        let (vx, vy, vz) = unpack(self.cells[nc].key);
                        let gap = |v: i64, size: f32, x: f32| -> f32 {
                            let lo = v as f32 * size;
                            (lo - x).max(x - (lo + size)).max(0.0)
                        };
                        let (gx, gy, gz) = (
                            gap(vx, tol, p[0]),
                            gap(vy, tol, p[1]),
                            gap(vz, cell_z, p[2]),
                        );
                        if gx * gx + gy * gy > tol2 || gz > tz {
                            continue;
                        }
                        let first = self.cells[nc].cursor as usize;
                        let end = self.cells[nc].end as usize;
                        let mut cur = first;
                        for m in first..end {
                            let q = self.sorted[m];
                            let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
                            if d2 <= tol2 && (q[2] - p[2]).abs() <= tz {
                                // label: swap to the cursor, advance it, enqueue
                                self.keys.swap(m, cur);
                                self.sorted.swap(m, cur);
                                self.queue.push(cur as u32);
                                cur += 1;
                            }
                        }
                        self.cells[nc].cursor = cur as u32;
                    }
                }
                let size = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
                let ok = count >= c.min_points
                    && (0..3).all(|a| size[a] >= c.min_size_m[a] && size[a] <= c.max_size_m[a]);
                if !ok {
                    continue;
                }
                match out.get_mut(nboxes) {
                    Some(slot) => {
                        *slot = Detection {
                            x_m: 0.5 * (lo[0] + hi[0]),
                            y_m: 0.5 * (lo[1] + hi[1]),
                            z_m: 0.5 * (lo[2] + hi[2]),
                            l_m: size[0],
                            w_m: size[1],
                            h_m: size[2],
                            point_count: count,
                            yaw_rad: 0.0,
                        };
                        nboxes += 1;
                    }
                    None => st.dropped_boxes += 1,
                }
            }
        }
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

    /// The lane-wise score equals the plain sum, whatever the padding of the last block; a
    /// score stopped at the bound is still at least the bound.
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
