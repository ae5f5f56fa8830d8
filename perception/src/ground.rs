//! Ground removal (thesis 4.2.1): a global MSAC plane (deterministic seed, bounded iterations)
//! and the zone-wise ground in the spirit of Patchwork++: concentric zones split into rings and
//! sectors; in every bin a plane is fitted (PCA) to its lowest points, accepted when it is
//! upright, flat and near the global plane, else the bin falls back to the global plane.
//!
//! Fitting and classifying are separate steps, so that the streaming detector can classify each
//! packet's points at once against the planes fitted on the previous revolution (the ground
//! does not change in 0.1 s; the bucket, which does change it, is masked as the machine), while
//! the batch detector fits and classifies the same cloud. Buffers are kept between calls.

use crate::detect::DetectConfig;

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

/// The zone bins of the ground model around the sensor.
#[derive(Debug, Clone, Copy)]
pub struct ZoneBins {
    sensor_xy: [f32; 2],
    min_range_m: f32,
    roi_radius_m: f32,
}

impl ZoneBins {
    /// The bins of the configuration's sensor position and ROI.
    pub fn new(cfg: &DetectConfig) -> Self {
        let [tx, ty, _] = cfg.mount.position_m;
        Self {
            sensor_xy: [tx, ty],
            min_range_m: cfg.min_range_m,
            roi_radius_m: cfg.roi_radius_m,
        }
    }

    /// Number of bins (the last one takes what falls outside every zone).
    pub fn count() -> usize {
        ZONES.iter().map(|(_, r, s)| r * s).sum::<u32>() as usize + 1
    }

    /// The bin of a machine-frame point.
    pub fn bin_of(&self, p: &[f32; 3]) -> u32 {
        let dirs = &*ZONE_SECTOR_DIRS;
        let (dx, dy) = (p[0] - self.sensor_xy[0], p[1] - self.sensor_xy[1]);
        let r = (dx * dx + dy * dy).sqrt();
        self.bin_with(r, |sectors, zone| {
            sector_of(dx, dy, dirs.get(zone).map_or(&[][..], |d| d.as_slice())).min(sectors - 1)
        })
    }

    /// The bin of a point at horizontal range `range_m` from the sensor whose beam left at
    /// sensor azimuth `azimuth_cdeg` (0.01°): the sectors are wedges of the beam's azimuth, as
    /// the sweep meets them (the streaming detector's binning; for a level sensor the same
    /// wedges as [`Self::bin_of`]'s, turned by the mount's yaw). Integer arithmetic, no angle
    /// from coordinates.
    pub fn bin_of_beam(&self, range_m: f32, azimuth_cdeg: u16) -> u32 {
        let az = u32::from(azimuth_cdeg).min(35_999);
        self.bin_with(range_m, |sectors, _| az * sectors / 36_000)
    }

    fn bin_with(&self, r: f32, sector: impl Fn(u32, usize) -> u32) -> u32 {
        let mut base = 0u32;
        let mut inner = self.min_range_m;
        for (zone, (outer, rings, sectors)) in ZONES.into_iter().enumerate() {
            if r < outer || outer.is_infinite() {
                let outer = if outer.is_infinite() {
                    self.roi_radius_m.max(inner + 1.0)
                } else {
                    outer
                };
                let ring = (((r - inner) / (outer - inner)) * rings as f32)
                    .clamp(0.0, rings as f32 - 1.0) as u32;
                return (base + ring * sectors + sector(sectors, zone))
                    .min(Self::count() as u32 - 1);
            }
            base += rings * sectors;
            inner = outer;
        }
        base.min(Self::count() as u32 - 1)
    }
}

/// The ground planes and the buffers that fit them.
#[derive(Debug, Default)]
pub struct GroundFit {
    /// `n·p + d = 0` (unit normal, up) of each zone bin; empty before the first fit.
    planes: Vec<[f32; 4]>,
    /// The global MSAC plane.
    global: [f32; 4],
    bin_start: Vec<u32>,
    bin_fill: Vec<u32>,
    /// (height, point) grouped by bin (a counting sort: ~500 bins, no comparison sort).
    by_bin: Vec<(f32, u32)>,
    subset: Lanes,
    rng: u64,
}

impl GroundFit {
    /// Whether planes have been fitted.
    pub fn ready(&self) -> bool {
        !self.planes.is_empty()
    }

    /// The global plane of the last fit.
    pub fn global(&self) -> [f32; 4] {
        self.global
    }

    /// The plane of `bin` (the global plane for a bin without its own).
    pub fn plane(&self, bin: u32) -> [f32; 4] {
        self.planes
            .get(bin as usize)
            .copied()
            .unwrap_or(self.global)
    }

    /// Height of a point above the ground of its bin (the plane's signed distance), m.
    pub fn height_above(&self, bin: u32, p: &[f32; 3]) -> f32 {
        let pl = self.plane(bin);
        pl[0] * p[0] + pl[1] * p[1] + pl[2] * p[2] + pl[3]
    }

    /// The global MSAC plane: the best of `ground_iterations` 3-point samples (deterministic
    /// from the seed), scored on a bounded, evenly spaced subset; planes tilted more than
    /// `ground_max_tilt_rad` are walls, not ground. `[0, 0, 1, 0]` for fewer than 3 points.
    pub fn fit_global(&mut self, pts: &[[f32; 3]], c: &DetectConfig) -> [f32; 4] {
        self.rng = c.seed | 1;
        let n = pts.len();
        let t2 = c.ground_threshold_m * c.ground_threshold_m;
        let mut best = (f32::INFINITY, [0.0f32, 0.0, 1.0, 0.0]);
        let cos_tilt = c.ground_max_tilt_rad.cos();
        if n >= 3 {
            // score on a bounded, evenly spaced subset for speed, laid out by coordinate
            let stride = (n / 2_000).max(1);
            self.subset.load(pts.iter().step_by(stride));
            for _ in 0..c.ground_iterations {
                let i = (xorshift(&mut self.rng) % n as u64) as usize;
                let j = (xorshift(&mut self.rng) % n as u64) as usize;
                let k = (xorshift(&mut self.rng) % n as u64) as usize;
                let (a, b, cc) = (pts[i], pts[j], pts[k]);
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
        self.global = best.1;
        best.1
    }

    /// Fits every zone bin's plane to its points (`bins[i]` the bin of `pts[i]`), with the
    /// global plane `global` as the fallback and the sanity reference: seeds (as Patchwork++)
    /// are the points no higher than the mean of the bin's lowest 20 % + 0.35 m (a 2 m bin on a
    /// 10° slope spans 0.35 m); the PCA plane of the seeds is the bin's when it is upright
    /// (within 45°), flat (smallest eigenvalue below the threshold², the seeds spanning an area,
    /// not one ring's arc) and within 1.5 m of the global plane (not a roof or a table).
    pub fn fit_zones(&mut self, pts: &[[f32; 3]], bins: &[u32], c: &DetectConfig) {
        let global = self.global;
        let nbins = ZoneBins::count();
        self.bin_start.clear();
        self.bin_start.resize(nbins + 1, 0);
        for &b in bins {
            self.bin_start[(b as usize).min(nbins - 1) + 1] += 1;
        }
        for b in 0..nbins {
            self.bin_start[b + 1] += self.bin_start[b];
        }
        self.by_bin.clear();
        self.by_bin.resize(bins.len(), (0.0, 0));
        self.bin_fill.clear();
        self.bin_fill.extend_from_slice(&self.bin_start[..nbins]);
        for (i, &b) in bins.iter().enumerate() {
            let at = &mut self.bin_fill[(b as usize).min(nbins - 1)];
            self.by_bin[*at as usize] = (pts[i][2], i as u32);
            *at += 1;
        }
        self.planes.clear();
        self.planes.resize(nbins, global);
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
            // the lowest 20 % by selection, not a sort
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
            if seeds < 6 {
                continue;
            }
            let mut mean = [0.0f32; 3];
            for e in &self.by_bin[i..i + seeds] {
                let p = pts[e.1 as usize];
                for a in 0..3 {
                    mean[a] += p[a] / seeds as f32;
                }
            }
            let mut cov = nalgebra::Matrix3::<f32>::zeros();
            for e in &self.by_bin[i..i + seeds] {
                let p = pts[e.1 as usize];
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
            let near_global =
                (global[0] * mean[0] + global[1] * mean[1] + global[2] * mean[2] + global[3]).abs()
                    < 1.5;
            if nrm.z >= cos_up && flat && near_global {
                self.planes[bin] = [
                    nrm.x,
                    nrm.y,
                    nrm.z,
                    -(nrm.x * mean[0] + nrm.y * mean[1] + nrm.z * mean[2]),
                ];
            }
        }
    }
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
