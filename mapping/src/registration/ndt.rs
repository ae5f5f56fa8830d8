//! Point-to-distribution NDT (thesis 5.1.1; Magnusson, "The Three-Dimensional
//! Normal-Distributions Transform", 2009, ch. 6), multi-resolution.
//!
//! The target is cut into cubes of one resolution; a cube with at least `min_points` points
//! (3 in the thesis) holds the normal distribution N(q, Σ) of its points, q the mean and
//! Σ = 1/n Σ (x − q)(x − q)ᵀ as the thesis writes it, its small eigenvalues raised to 1 % of the
//! largest (Magnusson 6.2: a flat or linear cube is otherwise singular). A source point x moved
//! by the pose scores −d₁·exp(−d₂/2 · x′ᵀΣ⁻¹x′), x′ = T(x) − q, summed over the distributions
//! of its cube and the six face neighbours (DIRECT7, the default: the score stays smooth where
//! points cross cube faces; [`Neighbourhood::Direct1`], Magnusson's basic form, takes about half
//! the time but stalls on the synthetic dig site of the tests and loses two of the shared
//! capture's 36 cm / 4° pairs), d₁, d₂ from the outlier ratio
//! and the resolution (Magnusson eq. 6.8). The pose is improved by Newton steps with the
//! analytic gradient and Hessian of that score (Magnusson eq. 6.12, 6.13), the Hessian made
//! positive definite (eigenvalues mirrored and floored) and the step shortened until the score
//! improves (to the minimum of the quadratic through the score, its slope and the rejected
//! score; a trial step costs the score alone, the derivatives are taken once a step is), and a
//! shortened step bounds the next one at its accepted length, each step taken whole doubling
//! the bound back (the score's Newton steps tend to overshoot several times in a row: on the
//! shared capture's pairs the bound cut the mean time per pair by 11-17 %).
//! The pose is perturbed on the left, T ← Exp(δ)·T with δ = (v, ω): at δ = 0 the
//! moved point's Jacobian is `[I | −[q]×]` and its second derivatives
//! ∂²q/∂ωᵢ∂ωⱼ = ½(eᵢqⱼ + eⱼqᵢ) − δᵢⱼ q (from `Exp(ω) ≈ I + [ω]× + ½[ω]×²`), which keeps
//! Magnusson's structure without Euler-angle singularities.
//!
//! Coarse to fine: each resolution starts from the previous result (2 m, 1 m, 0.5 m by
//! default, so a guess a metre off is pulled in and the last level is exact; the target is
//! summed into the finest cubes once, and a coarser cube's sums are those of the finest cubes
//! it holds: 5-7 % of the time on the shared capture); the levels use
//! an even subsample of the source (1,000 points at the coarsest, 2,000 at the middle one, 4,000
//! at the finest; on the shared capture's ~10,000-point revolutions that more than halves the
//! time and keeps the error on the known-transform pairs within 2.7 mm / 0.03° (all points:
//! 2.4 mm / 0.04°; 3,000 at the finest lost a 4° pair; 1,000 at both coarse levels moved the
//! synthetic dig site's volume beyond 2 %),
//! and the finest level settles when a step is below 2 mm / 0.02° (a tenth of the accuracy asked
//! of registration, 2 cm / 0.2°, and a fifth of the 1 cm `trans_epsilon` Autoware's
//! `ndt_scan_matcher` stops at; on the shared capture 1 mm / 0.01° took 11-13 % more time on the
//! consecutive revolutions for an error on the known pairs of 2.5 mm / 0.017° instead of
//! 2.7 mm / 0.027°, and the dig site's volume is the same). Averaging the source into
//! voxels was tried and dropped: on VLP-16 rings it biased the pose by 2° (shared capture). The result is judged by the same rules as
//! ICP (the register module's verdict): settled, fitness, RMS, six-DOF conditioning.
//!
//! `rustc-hash` gives the cube index its fast, deterministic hasher (the standard SipHash costs
//! several times more per lookup, and lookups are the inner loop here).

use super::geometry;
use super::verdict::{self, Acceptance, Method, RegisterError, Registration};
use nalgebra::{Matrix3, Matrix4, Matrix6, Rotation3, Vector3, Vector6};
use rustc_hash::FxHashMap;
use std::borrow::Cow;

/// NDT parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct NdtConfig {
    /// Cube sizes, coarse to fine, m.
    pub resolutions_m: Vec<f64>,
    /// Fewest points for a cube to hold a distribution (3 in the thesis).
    pub min_points: usize,
    /// Share of points assumed to be outliers (Magnusson's c; 0.55 as in PCL).
    pub outlier_ratio: f64,
    /// Newton iterations at the finest resolution.
    pub max_iterations: u32,
    /// … and at each coarser one (it only has to bring the pose into the next one's basin).
    pub coarse_iterations: u32,
    /// Settled when a step moves less than this, m …
    pub step_translation_m: f64,
    /// … and turns less than this, rad.
    pub step_rotation_rad: f64,
    /// Source points used at the coarsest resolution (an even stride), when there are three
    /// or more: it only has to bring the pose within the next level's basin and costs the
    /// most per point (a 2 m cube's point is scored against up to seven distributions, and its
    /// Newton steps are the ones most often shortened).
    pub coarsest_points: usize,
    /// Source points used at the other coarser resolutions (an even stride): they only have to
    /// bring the pose into the fine level's basin.
    pub coarse_points: usize,
    /// Source points used at the finest resolution (an even stride; 0 = all).
    pub fine_points: usize,
    /// Source voxel size as a share of the resolution (0 keeps every point: averaging ring
    /// points of a VLP-16 into voxels biases the fit by degrees, measured on the shared capture).
    pub source_leaf_ratio: f64,
    /// Which cubes a point is scored against.
    pub neighbourhood: Neighbourhood,
}

/// Which cubes a point is scored against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Neighbourhood {
    /// The cube it falls in (Magnusson's basic form; fastest, rougher score).
    Direct1,
    /// That cube and its six face neighbours (smoother score across faces).
    Direct7,
}

impl Default for NdtConfig {
    fn default() -> Self {
        Self {
            resolutions_m: vec![2.0, 1.0, 0.5],
            min_points: 3,
            outlier_ratio: 0.55,
            max_iterations: 30,
            coarse_iterations: 10,
            // 2 mm / 0.02° (module docs)
            step_translation_m: 2e-3,
            step_rotation_rad: 3.4e-4,
            coarsest_points: 1000,
            coarse_points: 2000,
            fine_points: 4000,
            source_leaf_ratio: 0.0,
            neighbourhood: Neighbourhood::Direct7,
        }
    }
}

/// One cube's distribution.
#[derive(Debug, Clone, Copy)]
struct Dist {
    mean: Vector3<f64>,
    icov: Matrix3<f64>,
    /// Surface normal (smallest axis) × √planarity, planarity (λ₂ − λ₁)/λ₃ of the sorted
    /// eigenvalues: 1 for a plane, 0 for a line or a blob, whose smallest axis means nothing.
    normal: Vector3<f64>,
    /// Squared distance from the mean beyond which a point's term is below exp(−12) whatever
    /// the direction (xᵀΣ⁻¹x ≥ |x|²/λ_max): such a pair is skipped before the product.
    far2: f64,
}

/// The distributions of one resolution.
/// The distributions a point in one cube is scored against: its own first (if any), then
/// those of the face neighbours, so that a point costs one lookup whatever the neighbourhood.
#[derive(Debug, Clone, Copy)]
struct Near {
    own: Option<u32>,
    list: [u32; 7],
    n: u8,
}

impl Near {
    const EMPTY: Self = Self {
        own: None,
        list: [0; 7],
        n: 0,
    };

    fn get(&self, nb: Neighbourhood) -> &[u32] {
        match nb {
            Neighbourhood::Direct7 => self.list.get(..usize::from(self.n)).unwrap_or(&[]),
            Neighbourhood::Direct1 => match self.own {
                Some(_) => self.list.get(..1).unwrap_or(&[]),
                None => &[],
            },
        }
    }
}

#[derive(Debug)]
struct Level {
    res: f64,
    index: FxHashMap<[i32; 3], Near>,
    dists: Vec<Dist>,
    d1: f64,
    d2: f64,
}

fn key(p: &Vector3<f64>, res: f64) -> Option<[i32; 3]> {
    let inv = 1.0 / res;
    let k = |v: f64| {
        let c = v * inv;
        // floor by truncation and a correction: `f64::floor` is a libm call on baseline x86-64
        // (no SSE4.1 `roundsd`), a twentieth of the whole registration in the profile
        (c.abs() < f64::from(i32::MAX / 2)).then(|| {
            let t = c as i32;
            if f64::from(t) > c {
                t - 1
            } else {
                t
            }
        })
    };
    Some([k(p.x)?, k(p.y)?, k(p.z)?])
}

/// A coarse level has settled when a step moves less than this share of its cube size …
const COARSE_SETTLE_M_PER_M: f64 = 0.01;
/// … and turns less than this per metre of cube (0.11° at 1 m, 0.23° at 2 m).
const COARSE_SETTLE_RAD_PER_M: f64 = 0.002;

/// A pair whose exponent d₂/2 · x′ᵀΣ⁻¹x′ reaches this adds nothing (e⁻¹² against the near
/// pairs' ~1).
const SKIP_EXPONENT: f64 = 12.0;

/// Face neighbours and the cube itself (DIRECT7).
const NEIGHBOURS: [[i32; 3]; 7] = [
    [0, 0, 0],
    [1, 0, 0],
    [-1, 0, 0],
    [0, 1, 0],
    [0, -1, 0],
    [0, 0, 1],
    [0, 0, -1],
];

/// n, Σx, Σxxᵀ of the points of each cube.
type CubeSums = FxHashMap<[i32; 3], (usize, Vector3<f64>, Matrix3<f64>)>;

/// The sums of the points in each cube of size `res`.
fn cube_sums(pts: &[[f64; 3]], res: f64) -> CubeSums {
    let mut acc = CubeSums::default();
    for p in pts {
        let v = geometry::v3(p);
        if let Some(k) = key(&v, res) {
            let e = acc
                .entry(k)
                .or_insert((0, Vector3::zeros(), Matrix3::zeros()));
            e.0 += 1;
            e.1 += v;
            e.2 += v * v.transpose();
        }
    }
    acc
}

/// The sums of cubes `m` times as large, from those of the small cubes (they nest: a point's
/// large cube is its small cube's index divided by `m`, rounded down), without a pass over the
/// points.
fn nested_sums(small: &CubeSums, m: i32) -> CubeSums {
    let mut acc = CubeSums::default();
    for (k, (n, s, ss)) in small {
        let e = acc.entry(k.map(|c| c.div_euclid(m))).or_insert((
            0,
            Vector3::zeros(),
            Matrix3::zeros(),
        ));
        e.0 += n;
        e.1 += s;
        e.2 += ss;
    }
    acc
}

impl Level {
    #[cfg(test)]
    fn build(pts: &[[f64; 3]], res: f64, cfg: &NdtConfig) -> Self {
        Self::from_sums(&cube_sums(pts, res), res, cfg)
    }

    fn from_sums(acc: &CubeSums, res: f64, cfg: &NdtConfig) -> Self {
        // Magnusson eq. 6.8: a mixture of a normal and a uniform (outlier) distribution,
        // approximated by a Gaussian with these factors
        let c = cfg.outlier_ratio.clamp(1e-6, 1.0 - 1e-6);
        let c1 = 10.0 * (1.0 - c);
        let c2 = c / (res * res * res);
        let d3 = -c2.ln();
        let d1 = -(c1 + c2).ln() - d3;
        let d2 = -2.0 * ((-(c1 * (-0.5f64).exp() + c2).ln() - d3) / d1).ln();
        let mut index = FxHashMap::default();
        let mut dists = Vec::new();
        // FxHash has no random seed: the map's order, and so every sum below, is the same
        // from run to run without sorting the cubes
        for (k, &(n, s, ss)) in acc {
            if n < cfg.min_points.max(3) {
                continue;
            }
            let nf = n as f64;
            let mean = s / nf;
            let cov = ss / nf - mean * mean.transpose();
            let e = cov.symmetric_eigen();
            let max = e.eigenvalues.max();
            if !(max.is_finite() && max > 1e-12) {
                continue;
            }
            let floor = 0.01 * max;
            let inv = Vector3::from_fn(|i, _| 1.0 / e.eigenvalues[i].max(floor));
            let icov = e.eigenvectors * Matrix3::from_diagonal(&inv) * e.eigenvectors.transpose();
            let mut l = [e.eigenvalues[0], e.eigenvalues[1], e.eigenvalues[2]];
            l.sort_by(f64::total_cmp);
            let planarity = ((l[1] - l[0]) / l[2]).clamp(0.0, 1.0);
            // the smallest axis from the same decomposition (not a second one)
            let smallest = e.eigenvalues.imin();
            let axis = e.eigenvectors.column(smallest);
            let normal = if axis.norm() > 0.0 {
                axis.normalize()
            } else {
                Vector3::z()
            } * planarity.sqrt();
            let id = dists.len() as u32;
            dists.push(Dist {
                mean,
                icov,
                normal,
                far2: 2.0 * SKIP_EXPONENT * max / d2,
            });
            // this distribution is in the neighbourhood of its own cube and of the six around
            for o in NEIGHBOURS {
                let c = [k[0] - o[0], k[1] - o[1], k[2] - o[2]];
                let e = index.entry(c).or_insert(Near::EMPTY);
                if o == [0, 0, 0] {
                    // own first: Direct1 takes the head of the list
                    e.own = Some(id);
                    if let Some(first) = e.list.first().copied() {
                        if e.n > 0 {
                            if let Some(slot) = e.list.get_mut(usize::from(e.n)) {
                                *slot = first;
                            }
                        }
                    }
                    if let Some(slot) = e.list.first_mut() {
                        *slot = id;
                    }
                    e.n = (e.n + 1).min(7);
                } else if let Some(slot) = e.list.get_mut(usize::from(e.n)) {
                    *slot = id;
                    e.n += 1;
                }
            }
        }
        Self {
            res,
            index,
            dists,
            d1,
            d2,
        }
    }

    /// Score (to minimise), gradient and Hessian at δ = 0 of the points
    /// `pts` moved by (`rot`, `tr`); also how many point-distribution pairs contributed.
    /// Without `derivatives` only the score (gradient and Hessian zero): the line search's
    /// trial of a halved step needs no more.
    fn evaluate(
        &self,
        pts: &[Vector3<f64>],
        rot: &Matrix3<f64>,
        tr: &Vector3<f64>,
        neighbourhood: Neighbourhood,
        derivatives: bool,
    ) -> (f64, Vector6<f64>, Matrix6<f64>, usize) {
        let mut f = 0.0;
        let mut g = Vector6::zeros();
        let mut h = Matrix6::zeros();
        let mut pairs = 0;
        let (d1, d2) = (self.d1, self.d2);
        for x in pts {
            let q = rot * x + tr;
            let Some(k) = key(&q, self.res) else {
                continue;
            };
            let Some(near) = self.index.get(&k) else {
                continue;
            };
            // per point, summed over its pairs (J depends on the point only):
            // K = Σ w (Σ⁻¹ − d₂ a aᵀ), A = Σ w a, with w = −d₁ d₂ e and a = Σ⁻¹ x′, so that
            // g = Jᵀ A and H = Jᵀ K J + [0 0; 0 Σ w aᵀ∂²q/∂ω²]
            let mut kk = Matrix3::zeros();
            let mut aw = Vector3::zeros();
            let mut any = false;
            for &i in near.get(neighbourhood) {
                let Some(d) = self.dists.get(i as usize) else {
                    continue;
                };
                let xp = q - d.mean;
                // beyond exp(−12) a pair adds nothing a double can hold against the near ones
                if xp.norm_squared() >= d.far2 {
                    continue;
                }
                let a = d.icov * xp;
                let s = xp.dot(&a);
                if !(s.is_finite() && 0.5 * d2 * s < SKIP_EXPONENT) {
                    continue;
                }
                let e = (-0.5 * d2 * s).exp();
                pairs += 1;
                f += d1 * e;
                if !derivatives {
                    continue;
                }
                let w = -d1 * d2 * e;
                kk += (d.icov - a * a.transpose() * d2) * w;
                aw += a * w;
                any = true;
            }
            if any {
                // Jᵀ A = [A ; q × A] with J = [I | −[q]×]
                let qa = q.cross(&aw);
                g += Vector6::new(aw.x, aw.y, aw.z, qa.x, qa.y, qa.z);
                let qx = q.cross_matrix();
                let kj = kk * (-qx);
                // Σ w aᵀ ∂²q/∂ωᵢ∂ωⱼ = ½(Aᵢqⱼ + Aⱼqᵢ) − δᵢⱼ A·q
                let aq = aw * q.transpose();
                let second = (aq + aq.transpose()) * 0.5 - Matrix3::identity() * aw.dot(&q);
                let mut tl = h.fixed_view_mut::<3, 3>(0, 0);
                tl += kk;
                let mut tr_ = h.fixed_view_mut::<3, 3>(0, 3);
                tr_ += kj;
                let mut bl = h.fixed_view_mut::<3, 3>(3, 0);
                bl += kj.transpose();
                let mut br = h.fixed_view_mut::<3, 3>(3, 3);
                br += qx.transpose() * kj * -1.0 + second;
            }
        }
        (f, g, h, pairs)
    }
}

impl Level {
    /// The weighted normal of the cube holding `q` (zero where there is no distribution).
    fn normal_at(&self, q: &Vector3<f64>) -> Vector3<f64> {
        key(q, self.res)
            .and_then(|k| self.index.get(&k))
            .and_then(|n| n.own)
            .and_then(|i| self.dists.get(i as usize))
            .map_or_else(Vector3::zeros, |d| d.normal)
    }
}

/// Voxel centroids of `pts` at `leaf` (all points when `leaf` is 0), in a deterministic order.
fn downsampled(pts: &[[f64; 3]], leaf: f64) -> Vec<Vector3<f64>> {
    if leaf <= 0.0 {
        return pts.iter().map(geometry::v3).collect();
    }
    let mut acc: FxHashMap<[i32; 3], (usize, Vector3<f64>)> = FxHashMap::default();
    for p in pts {
        let v = geometry::v3(p);
        if let Some(k) = key(&v, leaf) {
            let e = acc.entry(k).or_insert((0, Vector3::zeros()));
            e.0 += 1;
            e.1 += v;
        }
    }
    let mut v: Vec<_> = acc.into_iter().collect();
    v.sort_by_key(|(k, _)| *k);
    v.into_iter().map(|(_, (n, s))| s / n as f64).collect()
}

/// The Newton direction −H⁻¹g with H made positive definite (eigenvalues mirrored, floored).
fn newton_step(g: &Vector6<f64>, h: &Matrix6<f64>) -> Vector6<f64> {
    let e = h.symmetric_eigen();
    let top = e.eigenvalues.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let floor = (top * 1e-6).max(1e-9);
    let gv = e.eigenvectors.transpose() * g;
    let scaled = Vector6::from_fn(|i, _| -gv[i] / e.eigenvalues[i].abs().max(floor));
    e.eigenvectors * scaled
}

/// Registers `source` onto `target` with NDT from `init` (source → target).
pub fn register_ndt(
    source: &[[f32; 3]],
    target: &[[f32; 3]],
    init: Matrix4<f64>,
    cfg: &NdtConfig,
    accept: &Acceptance,
) -> Result<Registration, RegisterError> {
    let (src, tgt) = verdict::checked(source, target)?;
    let mut rot = init.fixed_view::<3, 3>(0, 0).into_owned();
    let mut tr = init.fixed_view::<3, 1>(0, 3).into_owned();
    let mut iterations = 0;
    let mut settled = false;
    let mut resolutions: Vec<f64> = cfg
        .resolutions_m
        .iter()
        .copied()
        .filter(|r| r.is_finite() && *r > 0.0)
        .collect();
    if resolutions.is_empty() {
        resolutions.push(1.0);
    }
    let levels = resolutions.len();
    let finest = resolutions.last().copied().unwrap_or(1.0);
    let mut last_level = None;
    // the finest cubes' sums once (the finest level takes them as they are); a coarser level
    // whose cube is a whole multiple of the finest one sums them (the default 2 m and 1 m
    // levels), any other sums the points
    let finest_sums = cube_sums(&tgt, finest);
    let sums_at = |res: f64| {
        let m = res / finest;
        let whole = m.round();
        let exact = (m - whole).abs() < 1e-9;
        if exact && whole == 1.0 {
            Cow::Borrowed(&finest_sums)
        } else if exact && (2.0..=1024.0).contains(&whole) {
            // a whole number from 2 to 1024: the cast is exact
            Cow::Owned(nested_sums(&finest_sums, whole as i32))
        } else {
            Cow::Owned(cube_sums(&tgt, res))
        }
    };
    for (li, &res) in resolutions.iter().enumerate() {
        let level = Level::from_sums(&sums_at(res), res, cfg);
        let mut pts = downsampled(&src, res * cfg.source_leaf_ratio);
        let cap = if li == 0 && levels > 2 {
            cfg.coarsest_points
        } else if li + 1 < levels {
            cfg.coarse_points
        } else {
            cfg.fine_points
        };
        if cap > 0 && pts.len() > cap {
            let stride = pts.len().div_ceil(cap);
            pts = pts.into_iter().step_by(stride).collect();
        }
        let nb = cfg.neighbourhood;
        // a coarse level settles at a far coarser step: it only has to bring the pose into
        // the next level's basin (a fraction of its cube)
        let (tol_t, tol_r) = if li + 1 < levels {
            (COARSE_SETTLE_M_PER_M * res, COARSE_SETTLE_RAD_PER_M * res)
        } else {
            (cfg.step_translation_m, cfg.step_rotation_rad)
        };
        let (mut f, mut g, mut h, _) = level.evaluate(&pts, &rot, &tr, nb, true);
        settled = false;
        let budget = if li + 1 < levels {
            cfg.coarse_iterations.min(cfg.max_iterations)
        } else {
            cfg.max_iterations
        };
        // a step's size against the longest one allowed, half a cube or 0.1 rad (~6°)
        let size = |d: &Vector6<f64>| {
            (d.fixed_rows::<3>(0).norm() / (0.5 * res)).max(d.fixed_rows::<3>(3).norm() / 0.1)
        };
        // the next step's bound, a share of that longest one: a step that had to be shortened
        // bounds the next at its accepted size, and each step taken whole doubles the bound
        // back (the Newton step of this score often overshoots several times in a row; without
        // the bound each overshoot costs a wasted derivative evaluation and a backtrack)
        let mut bound = 1.0f64;
        for _ in 0..budget {
            iterations += 1;
            let mut delta = newton_step(&g, &h);
            delta *= (1.0 / size(&delta).max(1e-12)).min(1.0);
            if delta.fixed_rows::<3>(0).norm() < tol_t && delta.fixed_rows::<3>(3).norm() < tol_r {
                // Newton says the optimum is this close: taking the step changes nothing (judged
                // before the bound, so that a short bound never passes for settling)
                settled = true;
                break;
            }
            let s = size(&delta);
            if s > bound {
                delta *= bound / s;
            }
            let mut shortened = false;
            let mut accepted = None;
            for trial in 0..6 {
                let r =
                    Rotation3::from_scaled_axis(delta.fixed_rows::<3>(3).into_owned()).into_inner();
                let v = delta.fixed_rows::<3>(0).into_owned();
                let (nr, nt) = (r * rot, r * tr + v);
                // the full step: derivatives with the score (it is usually taken); a halved
                // one: the score alone, the derivatives once it is taken
                let (nf, ng, nh, _) = level.evaluate(&pts, &nr, &nt, nb, trial == 0);
                if nf <= f {
                    shortened = trial > 0;
                    accepted = Some(if trial == 0 {
                        (nr, nt, nf, ng, nh)
                    } else {
                        let (nf, ng, nh, _) = level.evaluate(&pts, &nr, &nt, nb, true);
                        (nr, nt, nf, ng, nh)
                    });
                    break;
                }
                // backtrack to the minimum of the quadratic through f, its slope along δ and
                // the rejected score (kept within a tenth and a half of this step): one
                // rejection, not several halvings, when the Newton step overshoots
                let slope = g.dot(&delta);
                let curv = nf - f - slope;
                let shrink = if slope < 0.0 && curv > 0.0 {
                    (-slope / (2.0 * curv)).clamp(0.1, 0.5)
                } else {
                    0.5
                };
                delta *= shrink;
            }
            let Some((nr, nt, nf, ng, nh)) = accepted else {
                // no descent along the Newton direction: at the optimum of this level
                settled = true;
                break;
            };
            (rot, tr, f, g, h) = (nr, nt, nf, ng, nh);
            bound = if shortened {
                size(&delta)
            } else {
                (2.0 * bound).min(1.0)
            };
            if delta.fixed_rows::<3>(0).norm() < tol_t && delta.fixed_rows::<3>(3).norm() < tol_r {
                settled = true;
                break;
            }
        }
        last_level = Some(level);
    }
    // the verdict, on at most `VERDICT_POINTS` source points; the normals from
    // the finest cubes weighted by their planarity (k-nearest normals of a noisy dense stereo
    // cloud point anywhere; a cube's distribution averages the noise)
    // (the finest level's cubes when they are 0.5 m or larger: no second build)
    let finest_level = match last_level {
        Some(l) if l.res >= 0.5 => l,
        _ => Level::from_sums(&sums_at(finest.max(0.5)), finest.max(0.5), cfg),
    };
    let (tree, sample) = verdict::verdict_inputs(&src, &tgt);
    let unsettled = (!settled).then(|| {
        format!(
            "the Newton steps did not settle within {} iterations at {} m",
            cfg.max_iterations, finest
        )
    });
    Ok(verdict::assess(
        &sample,
        &tree,
        |_, q| finest_level.normal_at(q),
        |_| true,
        &rot,
        &tr,
        accept.partner_m,
        unsettled,
        iterations,
        Method::Ndt,
        accept,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cloud with structure in all directions: a paraboloid bowl and two walls.
    fn scene() -> Vec<[f32; 3]> {
        let mut v = Vec::new();
        for i in 0..60 {
            for j in 0..60 {
                let (x, y) = (-3.0 + 0.1 * i as f32, -3.0 + 0.1 * j as f32);
                v.push([x, y, 0.05 * (x * x + 0.5 * y * y)]);
            }
        }
        for i in 0..60 {
            for h in 0..20 {
                let (s, z) = (-3.0 + 0.1 * i as f32, 0.1 * h as f32);
                v.push([3.0, s, z]);
                v.push([s, 3.0 + 0.3 * s, z]);
            }
        }
        v
    }

    /// Finite differences of the score confirm the analytic gradient and Hessian.
    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        let tgt: Vec<[f64; 3]> = scene()
            .iter()
            .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
            .collect();
        let cfg = NdtConfig::default();
        // cubes large enough that no point changes cube within the differences (the score
        // jumps where a point crosses a cube face)
        let level = Level::build(&tgt, 4.0, &cfg);
        let pts: Vec<Vector3<f64>> = tgt
            .iter()
            .step_by(7)
            .map(|p| geometry::v3(p) + Vector3::new(0.07, -0.04, 0.03))
            .collect();
        let rot = Rotation3::from_euler_angles(0.01, -0.02, 0.03).into_inner();
        let tr = Vector3::new(0.02, 0.01, -0.01);
        let (_, g, h, pairs) = level.evaluate(&pts, &rot, &tr, Neighbourhood::Direct7, true);
        assert!(pairs > 100, "{pairs}");
        let at = |d: &Vector6<f64>| {
            let r = Rotation3::from_scaled_axis(d.fixed_rows::<3>(3).into_owned()).into_inner();
            let v = d.fixed_rows::<3>(0).into_owned();
            level.evaluate(
                &pts,
                &(r * rot),
                &(r * tr + v),
                Neighbourhood::Direct7,
                true,
            )
        };
        let f = |d: &Vector6<f64>| at(d).0;
        let unit = |i: usize, e: f64| {
            let mut d = Vector6::zeros();
            d[i] = e;
            d
        };
        let eps = 1e-6;
        for i in 0..6 {
            let num = (f(&unit(i, eps)) - f(&unit(i, -eps))) / (2.0 * eps);
            assert!(
                (num - g[i]).abs() <= 1e-4 * (1.0 + g[i].abs()),
                "gradient {i}: {num} vs {}",
                g[i]
            );
        }
        // second differences of the score itself in δ (the local gradients at moved poses are
        // in other tangent spaces, so differencing them would not give this Hessian)
        let eps = 2e-5;
        for i in 0..6 {
            for j in 0..6 {
                let (a, b) = (unit(i, eps), unit(j, eps));
                let num =
                    (f(&(a + b)) - f(&(a - b)) - f(&(b - a)) + f(&(-a - b))) / (4.0 * eps * eps);
                assert!(
                    (num - h[(i, j)]).abs() <= 1e-3 * (1.0 + h[(i, j)].abs()),
                    "hessian {i},{j}: {num} vs {}",
                    h[(i, j)]
                );
            }
        }
    }

    /// The 2 m and 1 m cubes summed from the 0.5 m cubes are the cubes summed from the points:
    /// the same cubes, counts and sums (to rounding), negative coordinates included.
    #[test]
    fn nested_cube_sums_equal_the_sums_of_the_points() {
        let pts: Vec<[f64; 3]> = scene()
            .iter()
            .map(|p| {
                [
                    f64::from(p[0]) - 0.3,
                    f64::from(p[1]) + 0.17,
                    f64::from(p[2]) - 1.1,
                ]
            })
            .collect();
        let small = cube_sums(&pts, 0.5);
        for (m, res) in [(2, 1.0), (4, 2.0)] {
            let nested = nested_sums(&small, m);
            let direct = cube_sums(&pts, res);
            assert_eq!(nested.len(), direct.len(), "{res} m");
            assert!(direct.len() > 20, "{}", direct.len());
            for (k, (n, s, ss)) in &direct {
                let (nn, ns, nss) = nested.get(k).expect("the same cube");
                assert_eq!(n, nn, "{k:?}");
                assert!((s - ns).norm() <= 1e-9 * (1.0 + s.norm()), "{k:?}");
                assert!((ss - nss).norm() <= 1e-9 * (1.0 + ss.norm()), "{k:?}");
            }
        }
    }

    #[test]
    fn cubes_with_fewer_than_three_points_hold_no_distribution() {
        let pts = [[0.1, 0.1, 0.1], [0.2, 0.2, 0.1], [5.1, 5.1, 0.0]];
        let level = Level::build(&pts, 1.0, &NdtConfig::default());
        assert!(level.dists.is_empty());
        let mut more = pts.to_vec();
        more.push([0.3, 0.1, 0.2]);
        let level = Level::build(&more, 1.0, &NdtConfig::default());
        assert_eq!(level.dists.len(), 1);
        let m = level.dists[0].mean;
        assert!((m - Vector3::new(0.2, 0.4 / 3.0, 0.4 / 3.0)).norm() < 1e-12);
    }
}
