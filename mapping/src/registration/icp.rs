//! Point-to-point ICP (closed-form SVD step, Arun/Umeyama) and point-to-plane ICP
//! (Gauss-Newton on the linearised plane distances), nearest neighbours from a k-d tree
//! (`kiddo`), target normals from the 10 nearest neighbours; and point-to-plane ICP onto a
//! one-sided surface (the bucket model, [`register_onto_surface`]).

use super::geometry::{finite, normals, rotation_angle, v3, Cloud};
use super::verdict::{
    assess, checked, enough, Acceptance, Method, Pair, RegisterError, Registration,
};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Matrix4, Matrix6, Rotation3, Vector3, Vector6};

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

/// Point-to-point or point-to-plane ICP of `source` onto `target` from `init`.
pub(crate) fn register_icp(
    source: &[[f32; 3]],
    target: &[[f32; 3]],
    method: Method,
    init: Matrix4<f64>,
    cfg: &IcpConfig,
    accept: &Acceptance,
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
        cfg,
        accept,
        |_| true,
    ))
}

/// A one-sided surface to register onto: `points` with outward `normals` (pointing to the
/// side where other things may lie, e.g. the inside of a bucket), and the two rules that keep
/// what lies on that side out of the fit.
#[derive(Debug, Clone, Copy)]
pub struct OneSidedSurface<'a> {
    /// The surface's points.
    pub points: &'a [[f32; 3]],
    /// Their outward normals.
    pub normals: &'a [[f32; 3]],
    /// A source point more than this on the outward side of its partner's plane is not on the
    /// surface (soil in the bucket), m.
    pub inside_m: f64,
    /// A source point whose own surface turns more than this from its partner's is not on it,
    /// rad.
    pub max_normal_angle_rad: f64,
}

/// Point-to-plane ICP of `source` onto a one-sided `surface`. A source point more than
/// `inside_m` on the outward side of its partner's plane is not on the surface and is neither
/// a partner nor counted in the verdict: it must not pull the fit towards the surface; nor is
/// a source point whose own surface (normal from its 20 nearest neighbours) turns more than
/// `max_normal_angle_rad` from its partner's.
pub fn register_onto_surface(
    source: &[[f32; 3]],
    surface: &OneSidedSurface<'_>,
    init: Matrix4<f64>,
    icp: &IcpConfig,
    accept: &Acceptance,
) -> Result<Registration, RegisterError> {
    let OneSidedSurface {
        points: target,
        normals: target_normals,
        inside_m,
        max_normal_angle_rad,
    } = *surface;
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
        icp,
        accept,
        keep,
    ))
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
    cfg: &IcpConfig,
    accept: &Acceptance,
    keep: impl Fn(&Pair<'_>) -> bool,
) -> Registration {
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
        accept,
    )
}
