//! Rigid registration of two clouds (thesis 5.1.1, table 1.2): point-to-point ICP (closed-form
//! SVD step, Arun/Umeyama) and point-to-plane ICP (Gauss-Newton on the linearised plane
//! distances), nearest neighbours from a k-d tree (`kiddo`, a maintained, allocation-light
//! k-d tree: no reason to write one), target normals from the 10 nearest neighbours.
//!
//! The result says honestly whether it converged: the step must have become small, enough of
//! the source must have found partners (fitness), their RMS distance must be small, and the
//! geometry must constrain all six degrees of freedom (the smallest eigenvalue of the
//! point-to-plane information matrix against the largest). A bad initial guess or a featureless
//! pair comes back as "not converged" with the reason, not as a confident wrong pose.
//!
//! NDT ([`crate::ndt`]) shares this module's result type and verdict, so every
//! method is judged by the same rules.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Matrix4, Matrix6, Rotation3, Vector3, Vector6};
use std::num::NonZero;

/// The method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Point-to-point ICP.
    Icp,
    /// Point-to-plane ICP.
    PointToPlane,
    /// Magnusson's point-to-distribution NDT, multi-resolution, Newton steps.
    Ndt,
    /// Rigid coherent point drift (Myronenko & Song), EM over a Gaussian mixture.
    Cpd,
}

/// Parameters of every method and of the verdict.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RegisterConfig {
    /// ICP (both variants).
    pub icp: IcpConfig,
    /// NDT.
    pub ndt: crate::ndt::NdtConfig,
    /// CPD.
    pub cpd: crate::cpd::CpdConfig,
    /// When a result is trusted.
    pub accept: Acceptance,
}

/// When a result is trusted (the same rules for every method).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Acceptance {
    /// Fewest share of source points with a partner for a trusted result.
    pub min_fitness: f64,
    /// Largest RMS partner distance for a trusted result, m.
    pub max_rmse_m: f64,
    /// Smallest ratio of the information matrix's eigenvalues (degeneracy test).
    pub min_conditioning: f64,
    /// Partner distance for the verdict of methods without their own (NDT), m.
    pub partner_m: f64,
}

impl Default for Acceptance {
    fn default() -> Self {
        Self {
            min_fitness: 0.5,
            max_rmse_m: 0.03,
            min_conditioning: 1e-3,
            partner_m: 0.1,
        }
    }
}

/// Parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpConfig {
    /// Iteration limit.
    pub max_iterations: u32,
    /// Pairs farther apart than this are not partners at the start, m; the limit shrinks by
    /// `shrink` every iteration down to `min_correspondence_m` (coarse to fine: far partners
    /// pull a rough guess in, near ones make the fine alignment exact).
    pub max_correspondence_m: f64,
    /// Smallest partner distance limit, m.
    pub min_correspondence_m: f64,
    /// Factor per iteration.
    pub shrink: f64,
    /// Keep the limit at three times the partners' RMS distance while that is larger (Zhang's
    /// rule: a rough start is not cut off too early). Off for partial overlap where the
    /// non-overlapping part sits just off the surface (soil in a bucket): there it would hold
    /// the limit open and let that part pull.
    pub follow_rms: bool,
    /// Converged when a step moves less than this, m …
    pub step_translation_m: f64,
    /// … and turns less than this, rad.
    pub step_rotation_rad: f64,
}

impl Default for IcpConfig {
    fn default() -> Self {
        Self {
            max_iterations: 60,
            max_correspondence_m: 0.5,
            min_correspondence_m: 0.1,
            shrink: 0.85,
            follow_rms: true,
            step_translation_m: 1e-5,
            step_rotation_rad: 1e-6,
        }
    }
}

/// What a registration did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Registration {
    /// 4×4, row-major, maps source points into the target frame.
    pub transform: [[f64; 4]; 4],
    /// Trusted result (see the module docs).
    pub converged: bool,
    /// Why not, when not.
    pub reason: Option<String>,
    /// Iterations run.
    pub iterations: u32,
    /// Share of source points with a partner within the correspondence distance.
    pub fitness: f64,
    /// RMS partner distance, m.
    pub rmse_m: f64,
    /// Partners in the last iteration.
    pub correspondences: usize,
    /// Smallest over largest eigenvalue of the (normalised) point-to-plane information matrix
    /// at the result: near 0 when a direction is unconstrained.
    pub conditioning: f64,
    /// Wall time, ms: set by the caller that timed the call (the library reads no clock).
    pub time_ms: f64,
    /// Method.
    pub method: Method,
}

/// Why registration could not run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RegisterError {
    /// Too few points.
    #[error("{which} cloud has {n} finite points; registration needs at least 10")]
    TooFew {
        /// "source" or "target".
        which: &'static str,
        /// Finite points.
        n: usize,
    },
}

pub(crate) fn finite(c: &[[f32; 3]]) -> Vec<[f64; 3]> {
    c.iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
        .collect()
}

pub(crate) fn v3(p: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(p[0], p[1], p[2])
}

/// Unit normals of `pts` from their `k` nearest neighbours (smallest principal axis).
fn normals(pts: &[[f64; 3]], tree: &ImmutableKdTree<f64, 3>, k: usize) -> Vec<Vector3<f64>> {
    pts.iter().map(|p| normal_at(pts, tree, p, k)).collect()
}

/// The unit normal of the surface of `pts` at `p` from its `k` nearest neighbours (the
/// smallest principal axis of their scatter).
pub(crate) fn normal_at(
    pts: &[[f64; 3]],
    tree: &ImmutableKdTree<f64, 3>,
    p: &[f64; 3],
    k: usize,
) -> Vector3<f64> {
    let k = NonZero::new(k.max(3)).unwrap_or(NonZero::<usize>::MIN);
    let nn = tree.nearest_n::<SquaredEuclidean>(p, k);
    let at = |i: u64| pts.get(i as usize).map(v3).unwrap_or_else(Vector3::zeros);
    let mut mean = Vector3::zeros();
    for n in &nn {
        mean += at(n.item);
    }
    mean /= nn.len().max(1) as f64;
    let mut cov = Matrix3::zeros();
    for n in &nn {
        let d = at(n.item) - mean;
        cov += d * d.transpose();
    }
    smallest_axis(&cov)
}

/// The unit eigenvector of the smallest eigenvalue of a symmetric 3×3 matrix (+z when none).
pub(crate) fn smallest_axis(cov: &Matrix3<f64>) -> Vector3<f64> {
    let e = cov.symmetric_eigen();
    let (i, _) =
        e.eigenvalues.iter().enumerate().fold(
            (0, f64::MAX),
            |b, (i, v)| if *v < b.1 { (i, *v) } else { b },
        );
    let n = e.eigenvectors.column(i).into_owned();
    if n.norm() > 0.0 {
        n.normalize()
    } else {
        Vector3::z()
    }
}

/// Finite points in double precision.
pub(crate) type Cloud = Vec<[f64; 3]>;

/// Whether both clouds have enough finite points to register (10).
fn enough(source: usize, target: usize) -> Result<(), RegisterError> {
    for (which, n) in [("source", source), ("target", target)] {
        if n < 10 {
            return Err(RegisterError::TooFew { which, n });
        }
    }
    Ok(())
}

/// The finite points of both clouds, or why there are too few.
pub(crate) fn checked(
    source: &[[f32; 3]],
    target: &[[f32; 3]],
) -> Result<(Cloud, Cloud), RegisterError> {
    let src = finite(source);
    let tgt = finite(target);
    enough(src.len(), tgt.len())?;
    Ok((src, tgt))
}

/// Registers `source` onto `target` from the initial guess `init` (source → target).
pub fn register(
    source: &[[f32; 3]],
    target: &[[f32; 3]],
    method: Method,
    init: Matrix4<f64>,
    cfg: &RegisterConfig,
) -> Result<Registration, RegisterError> {
    match method {
        Method::Icp | Method::PointToPlane => icp(source, target, method, init, cfg),
        Method::Ndt => crate::ndt::register_ndt(source, target, init, &cfg.ndt, &cfg.accept),
        Method::Cpd => crate::cpd::register_cpd(source, target, init, &cfg.cpd, &cfg.accept),
    }
}

fn icp(
    source: &[[f32; 3]],
    target: &[[f32; 3]],
    method: Method,
    init: Matrix4<f64>,
    rcfg: &RegisterConfig,
) -> Result<Registration, RegisterError> {
    let (src, tgt) = checked(source, target)?;
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&tgt);
    let nrm = normals(&tgt, &tree, 10);
    Ok(icp_core(
        &src,
        &tgt,
        &tree,
        &nrm,
        method,
        init,
        rcfg,
        |_| true,
    ))
}

/// Point-to-plane ICP of `source` onto a one-sided surface: `target` points with outward
/// `target_normals` (pointing to the side where other things may lie, e.g. the inside of a
/// bucket). A source point more than `inside_m` on that side of its partner's plane is not on
/// the surface (soil in the bucket) and is neither a partner nor counted in the verdict: it
/// must not pull the fit towards the surface; nor is a source point whose own surface (normal
/// from its 20 nearest neighbours) turns more than `max_normal_angle_rad` from its partner's.
pub fn register_onto_surface(
    source: &[[f32; 3]],
    target: &[[f32; 3]],
    target_normals: &[[f32; 3]],
    init: Matrix4<f64>,
    cfg: &RegisterConfig,
    inside_m: f64,
    max_normal_angle_rad: f64,
) -> Result<Registration, RegisterError> {
    let src = finite(source);
    let (tgt, nrm): (Cloud, Vec<Vector3<f64>>) = target
        .iter()
        .zip(target_normals)
        .filter(|(p, n)| p.iter().chain(n.iter()).all(|v| v.is_finite()))
        .filter_map(|(p, n)| {
            let n = Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]));
            (n.norm() > 0.0).then(|| {
                (
                    [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])],
                    n.normalize(),
                )
            })
        })
        .unzip();
    enough(src.len(), tgt.len())?;
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&tgt);
    // the band follows the partner limit down to `inside_m`: a tight band from the start
    // would keep only the surface that the first guess happens to put outside, and bias it
    // and a partner's surface must face the way the source's does (soil meeting a wall lies
    // within the band of the wall but faces up: it must not pull the scan into the wall)
    let src_tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&src);
    let src_nrm = normals(&src, &src_tree, 20);
    let cos_min = max_normal_angle_rad.cos();
    let keep = |p: &Pair<'_>| match (tgt.get(p.target), nrm.get(p.target), src_nrm.get(p.source)) {
        (Some(t), Some(n), Some(ns)) => {
            (p.moved - v3(t)).dot(n) <= inside_m.max(0.5 * p.limit)
                && (p.rot * ns).dot(n).abs() >= cos_min
        }
        _ => false,
    };
    Ok(icp_core(
        &src,
        &tgt,
        &tree,
        &nrm,
        Method::PointToPlane,
        init,
        cfg,
        keep,
    ))
}

/// A candidate partner pair, for a method's own filter.
pub(crate) struct Pair<'a> {
    /// Index into the source.
    pub source: usize,
    /// Index into the target.
    pub target: usize,
    /// The source point moved by the current pose.
    pub moved: &'a Vector3<f64>,
    /// The current rotation.
    pub rot: &'a Matrix3<f64>,
    /// The current partner distance limit, m.
    pub limit: f64,
}

/// ICP proper: pairs are nearest neighbours within the shrinking limit that `keep` accepts.
#[allow(clippy::too_many_arguments)]
fn icp_core(
    src: &[[f64; 3]],
    tgt: &[[f64; 3]],
    tree: &ImmutableKdTree<f64, 3>,
    nrm: &[Vector3<f64>],
    method: Method,
    init: Matrix4<f64>,
    rcfg: &RegisterConfig,
    keep: impl Fn(&Pair<'_>) -> bool,
) -> Registration {
    let cfg = &rcfg.icp;
    let mut rot = init.fixed_view::<3, 3>(0, 0).into_owned();
    let mut tr = init.fixed_view::<3, 1>(0, 3).into_owned();
    let mut limit = cfg.max_correspondence_m;
    let mut pairs: Vec<(Vector3<f64>, usize)> = Vec::with_capacity(src.len());
    let mut iterations = 0;
    let mut small_step = false;
    for _ in 0..cfg.max_iterations {
        iterations += 1;
        let max_d2 = limit * limit;
        pairs.clear();
        for (i, p) in src.iter().enumerate() {
            let q = rot * v3(p) + tr;
            let nn = tree.nearest_one::<SquaredEuclidean>(&[q.x, q.y, q.z]);
            let pair = Pair {
                source: i,
                target: nn.item as usize,
                moved: &q,
                rot: &rot,
                limit,
            };
            if nn.distance <= max_d2 && keep(&pair) {
                pairs.push((q, nn.item as usize));
            }
        }
        if pairs.len() < 6 {
            break;
        }
        // adaptive partner distance: a few times the current RMS (Zhang's rule), never below the
        // floor nor above the start, shrinking by at most `shrink` per iteration
        let rms = (pairs
            .iter()
            .map(|(q, j)| (q - v3(&tgt[*j])).norm_squared())
            .sum::<f64>()
            / pairs.len() as f64)
            .sqrt();
        let floor = cfg.min_correspondence_m.min(cfg.max_correspondence_m);
        limit = if cfg.follow_rms {
            (3.0 * rms)
                .clamp(floor, cfg.max_correspondence_m)
                .max(limit * cfg.shrink)
        } else {
            (limit * cfg.shrink).max(floor)
        };
        let (d_rot, d_tr) = match method {
            Method::Icp => {
                let n = pairs.len() as f64;
                let cs = pairs.iter().map(|(q, _)| *q).sum::<Vector3<f64>>() / n;
                let ct = pairs
                    .iter()
                    .map(|(_, j)| v3(&tgt[*j]))
                    .sum::<Vector3<f64>>()
                    / n;
                let mut h = Matrix3::zeros();
                for (q, j) in &pairs {
                    h += (q - cs) * (v3(&tgt[*j]) - ct).transpose();
                }
                let svd = h.svd(true, true);
                let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
                    break;
                };
                let mut d = Matrix3::identity();
                if (vt.transpose() * u.transpose()).determinant() < 0.0 {
                    d[(2, 2)] = -1.0;
                }
                let r = vt.transpose() * d * u.transpose();
                (r, ct - r * cs)
            }
            Method::PointToPlane | Method::Ndt | Method::Cpd => {
                let mut a = Matrix6::zeros();
                let mut b = Vector6::zeros();
                for (q, j) in &pairs {
                    let n = nrm[*j];
                    let r = (q - v3(&tgt[*j])).dot(&n);
                    let c = q.cross(&n);
                    let jrow = Vector6::new(c.x, c.y, c.z, n.x, n.y, n.z);
                    a += jrow * jrow.transpose();
                    b -= jrow * r;
                }
                let Some(x) = a.cholesky().map(|c| c.solve(&b)) else {
                    break;
                };
                let r = Rotation3::from_scaled_axis(Vector3::new(x[0], x[1], x[2])).into_inner();
                (r, Vector3::new(x[3], x[4], x[5]))
            }
        };
        rot = d_rot * rot;
        tr = d_rot * tr + d_tr;
        let angle = rotation_angle(&d_rot);
        if d_tr.norm() < cfg.step_translation_m && angle < cfg.step_rotation_rad {
            small_step = true;
            break;
        }
    }
    let why_not_settled = (!small_step).then(|| {
        format!(
            "the step did not settle within {} iterations",
            cfg.max_iterations
        )
    });
    assess(
        src,
        tree,
        |j, _| nrm.get(j).copied().unwrap_or_else(Vector3::zeros),
        &keep,
        &rot,
        &tr,
        limit,
        why_not_settled,
        iterations,
        method,
        &rcfg.accept,
    )
}

/// At most this many source points are judged by [`assess`] (the verdict is statistics, not
/// the fit).
pub(crate) const VERDICT_POINTS: usize = 2000;

/// What [`assess`] needs of the clouds for the methods without a k-d tree of their own: the
/// target's tree and an evenly strided sample of at most [`VERDICT_POINTS`] source points.
pub(crate) fn verdict_inputs(
    src: &[[f64; 3]],
    tgt: &[[f64; 3]],
) -> (ImmutableKdTree<f64, 3>, Vec<[f64; 3]>) {
    let stride = src.len().div_ceil(VERDICT_POINTS).max(1);
    (
        ImmutableKdTree::new_from_slice(tgt),
        src.iter().step_by(stride).copied().collect(),
    )
}

/// The verdict every method gets at its final pose `rot`, `tr`: fitness (share of the source
/// with a target partner within `limit`), RMS partner distance, and the conditioning of the
/// point-to-plane information matrix of the partners (rotations about the cloud's centre
/// scaled by its radius, so that turning and sliding compare in metres), from the target
/// surface normal `normal(partner index, moved source point)`, scaled by how much it can be
/// trusted (length ≤ 1); `unsettled` is the method's own reason when its iterations did not
/// settle.
#[allow(clippy::too_many_arguments)]
pub(crate) fn assess(
    src: &[[f64; 3]],
    tree: &ImmutableKdTree<f64, 3>,
    normal: impl Fn(usize, &Vector3<f64>) -> Vector3<f64>,
    keep: impl Fn(&Pair<'_>) -> bool,
    rot: &Matrix3<f64>,
    tr: &Vector3<f64>,
    limit: f64,
    unsettled: Option<String>,
    iterations: u32,
    method: Method,
    cfg: &Acceptance,
) -> Registration {
    let max_d2 = limit * limit;
    let mut partners = 0usize;
    let mut sq = 0.0;
    let mut info = Matrix6::<f64>::zeros();
    // rotations about the cloud's centroid, scaled by its RMS radius, so that turning and
    // sliding are compared in the same unit (metres at the cloud's size)
    let centre = src.iter().map(v3).sum::<Vector3<f64>>() / src.len().max(1) as f64;
    let centre = rot * centre + tr;
    let radius = (src
        .iter()
        .map(|p| (rot * v3(p) + tr - centre).norm_squared())
        .sum::<f64>()
        / src.len().max(1) as f64)
        .sqrt()
        .max(1e-6);
    for (i, p) in src.iter().enumerate() {
        let q = rot * v3(p) + tr;
        let nn = tree.nearest_one::<SquaredEuclidean>(&[q.x, q.y, q.z]);
        let pair = Pair {
            source: i,
            target: nn.item as usize,
            moved: &q,
            rot,
            limit,
        };
        if nn.distance <= max_d2 && keep(&pair) {
            sq += nn.distance;
            let n = normal(nn.item as usize, &q);
            let c = (q - centre).cross(&n) / radius;
            let jrow = Vector6::new(c.x, c.y, c.z, n.x, n.y, n.z);
            info += jrow * jrow.transpose();
            partners += 1;
        }
    }
    let fitness = partners as f64 / src.len().max(1) as f64;
    let rmse = if partners == 0 {
        f64::INFINITY
    } else {
        (sq / partners as f64).sqrt()
    };
    let eig = info.symmetric_eigen().eigenvalues;
    let (lo, hi) = eig
        .iter()
        .fold((f64::MAX, 0.0f64), |(l, h), v| (l.min(*v), h.max(*v)));
    let conditioning = if hi > 0.0 { lo / hi } else { 0.0 };
    let reason = if conditioning < cfg.min_conditioning {
        Some(format!(
            "the geometry does not constrain all six degrees of freedom (eigenvalue ratio {conditioning:.1e} < {:.0e}): a featureless pair, e.g. flat ground slides",
            cfg.min_conditioning
        ))
    } else if let Some(why) = unsettled {
        Some(why)
    } else if fitness < cfg.min_fitness {
        Some(format!(
            "only {:.0} % of the source found a partner within {} m (need {:.0} %): a bad initial guess or too little overlap",
            fitness * 100.0,
            limit,
            cfg.min_fitness * 100.0
        ))
    } else if rmse > cfg.max_rmse_m {
        Some(format!(
            "RMS partner distance {rmse:.3} m is above {} m",
            cfg.max_rmse_m
        ))
    } else {
        None
    };
    let mut m = [[0.0; 4]; 4];
    for (i, row) in m.iter_mut().enumerate().take(3) {
        for (j, v) in row.iter_mut().enumerate().take(3) {
            *v = rot[(i, j)];
        }
        row[3] = tr[i];
    }
    m[3][3] = 1.0;
    Registration {
        transform: m,
        converged: reason.is_none(),
        reason,
        iterations,
        fitness,
        rmse_m: rmse,
        correspondences: partners,
        conditioning,
        time_ms: 0.0,
        method,
    }
}

/// The transform of `x, y, z, roll, pitch, yaw` (m, rad; R = Rz(yaw)·Ry(pitch)·Rx(roll)).
pub fn pose(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Matrix4<f64> {
    let r = Rotation3::from_euler_angles(roll, pitch, yaw).into_inner();
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m[(0, 3)] = x;
    m[(1, 3)] = y;
    m[(2, 3)] = z;
    m
}

/// At most `max` points of `pts`, an even stride through them (all when fewer).
pub fn subsampled(pts: &[[f32; 3]], max: usize) -> Vec<[f32; 3]> {
    let stride = pts.len().div_ceil(max.max(1)).max(1);
    pts.iter().step_by(stride).copied().collect()
}

/// Applies a 4×4 transform to points.
pub fn transformed(pts: &[[f32; 3]], t: &Matrix4<f64>) -> Vec<[f32; 3]> {
    pts.iter()
        .map(|p| {
            let q =
                t * nalgebra::Vector4::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]), 1.0);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect()
}

/// Translation (m) and rotation (rad) between two transforms.
pub fn pose_error(a: &[[f64; 4]; 4], b: &Matrix4<f64>) -> (f64, f64) {
    let ma = Matrix4::from_fn(|i, j| a[i][j]);
    let d = ma.try_inverse().unwrap_or_else(Matrix4::identity) * b;
    let t = Vector3::new(d[(0, 3)], d[(1, 3)], d[(2, 3)]).norm();
    let r = rotation_angle(&d.fixed_view::<3, 3>(0, 0).into_owned());
    (t, r)
}

/// Angle of a rotation matrix, rad (acos of the clamped trace: no NaN from rounding).
pub(crate) fn rotation_angle(r: &Matrix3<f64>) -> f64 {
    ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0).acos()
}
