//! Rigid coherent point drift (Myronenko & Song, "Point Set Registration: Coherent Point
//! Drift", IEEE TPAMI 2010, fig. 2, rigid case without scaling): the third method of the
//! thesis' table 1.2, here so that its comparison can be re-run.
//!
//! The source points are the centroids of a Gaussian mixture with one variance σ² plus a
//! uniform outlier term of weight `w`; EM alternates the posterior P(m|xₙ) of every
//! target-source pair (E-step) with the closed-form rotation (SVD, reflection excluded) and
//! translation that maximise the expected likelihood, and the new σ² (M-step). Every pair is
//! weighed (no nearest-neighbour cut), which is why CPD is robust to a poor start and slow:
//! O(N·M) per iteration, so both clouds are thinned to `max_points` by an even stride first.
//! The result is judged by the same verdict as ICP and NDT on the full clouds.

use super::geometry;
use super::verdict::{self, Acceptance, Method, RegisterError, Registration};
use nalgebra::{Matrix3, Matrix4, Vector3};

/// CPD parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CpdConfig {
    /// Outlier weight w of the uniform term (0 ≤ w < 1; 0.1 as in the paper's examples).
    pub outlier_weight: f64,
    /// EM iterations at most.
    pub max_iterations: u32,
    /// Stop when σ² changes by less than this share.
    pub tolerance: f64,
    /// Points per cloud in the EM (even stride through each).
    pub max_points: usize,
}

impl Default for CpdConfig {
    fn default() -> Self {
        Self {
            outlier_weight: 0.1,
            max_iterations: 100,
            tolerance: 1e-5,
            max_points: 1500,
        }
    }
}

fn thin(pts: &[[f64; 3]], max: usize) -> Vec<Vector3<f64>> {
    let stride = pts.len().div_ceil(max.max(1)).max(1);
    pts.iter().step_by(stride).map(geometry::v3).collect()
}

/// Registers `source` onto `target` with rigid CPD from `init` (source → target).
pub fn register_cpd(
    source: &[[f32; 3]],
    target: &[[f32; 3]],
    init: Matrix4<f64>,
    cfg: &CpdConfig,
    accept: &Acceptance,
) -> Result<Registration, RegisterError> {
    let (src, tgt) = verdict::checked(source, target)?;
    let x = thin(&tgt, cfg.max_points);
    let y0 = thin(&src, cfg.max_points);
    let (n, m) = (x.len() as f64, y0.len() as f64);
    let mut rot = init.fixed_view::<3, 3>(0, 0).into_owned();
    let mut tr = init.fixed_view::<3, 1>(0, 3).into_owned();
    let moved = |rot: &Matrix3<f64>, tr: &Vector3<f64>| -> Vec<Vector3<f64>> {
        y0.iter().map(|p| rot * p + tr).collect()
    };
    let mut y = moved(&rot, &tr);
    // σ² = Σ‖xₙ − yₘ‖² / (D N M)
    let mut sigma2 = x
        .iter()
        .map(|xn| y.iter().map(|ym| (xn - ym).norm_squared()).sum::<f64>())
        .sum::<f64>()
        / (3.0 * n * m);
    let w = cfg.outlier_weight.clamp(0.0, 0.99);
    let mut iterations = 0;
    let mut settled = false;
    let mut row = vec![0.0f64; y.len()];
    for _ in 0..cfg.max_iterations {
        iterations += 1;
        if !(sigma2.is_finite() && sigma2 > 1e-12) {
            settled = true;
            break;
        }
        // E-step, accumulated straight into the M-step's sums (P is never stored)
        let c = (2.0 * std::f64::consts::PI * sigma2).powf(1.5) * w / (1.0 - w) * m / n;
        let (mut np, mut sx, mut sy) = (0.0, Vector3::zeros(), Vector3::zeros());
        let mut sxy = Matrix3::zeros();
        let mut sxx = 0.0;
        for xn in &x {
            let mut den = c;
            for (r, ym) in row.iter_mut().zip(&y) {
                *r = (-(xn - ym).norm_squared() / (2.0 * sigma2)).exp();
                den += *r;
            }
            if den <= 0.0 {
                continue;
            }
            let mut pn = 0.0;
            for (r, ym0) in row.iter().zip(&y0) {
                let p = r / den;
                if p > 0.0 {
                    pn += p;
                    sy += ym0 * p;
                    sxy += xn * (ym0 * p).transpose();
                }
            }
            np += pn;
            sx += xn * pn;
            sxx += pn * xn.norm_squared();
        }
        if np <= 1e-12 {
            break;
        }
        // M-step: A = X̂ᵀP Ŷ = Σ p xₙ yₘᵀ − Np μx μyᵀ (in the untransformed source frame)
        let (mx, my) = (sx / np, sy / np);
        let a = sxy - mx * my.transpose() * np;
        let svd = a.svd(true, true);
        let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
            break;
        };
        let mut d = Matrix3::identity();
        d[(2, 2)] = (u * vt).determinant().signum();
        rot = u * d * vt;
        tr = mx - rot * my;
        // σ² = (tr(X̂ᵀ d(Pᵀ1) X̂) − tr(AᵀR)) / (Np D)
        let new = ((sxx - np * mx.norm_squared()) - (a.transpose() * rot).trace()) / (3.0 * np);
        y = moved(&rot, &tr);
        let change = (sigma2 - new).abs() / sigma2.max(1e-300);
        sigma2 = new.max(1e-12);
        if change < cfg.tolerance {
            settled = true;
            break;
        }
    }
    let (tree, sample) = verdict::verdict_inputs(&src, &tgt);
    let unsettled = (!settled).then(|| {
        format!(
            "σ² did not settle within {} EM iterations",
            cfg.max_iterations
        )
    });
    Ok(verdict::assess(
        &sample,
        &tree,
        |j, _| geometry::normal_at(&tgt, &tree, tgt.get(j).unwrap_or(&[0.0; 3]), 10),
        |_| true,
        &rot,
        &tr,
        accept.partner_m,
        unsettled,
        iterations,
        Method::Cpd,
        accept,
    ))
}
