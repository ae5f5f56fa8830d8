//! What a registration did and whether it is trusted: the result ([`Registration`] with its
//! [`Verdict`]), the acceptance rules ([`Acceptance`]) and [`assess`], the one verdict every
//! method gets at its final pose, so that all are judged by the same rules.

use super::geometry::{finite, v3, Cloud};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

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

/// What a registration did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Registration {
    /// 4×4, row-major, maps source points into the target frame.
    pub transform: [[f64; 4]; 4],
    /// Whether the result is trusted, and why not (serialised as `converged` and `reason`).
    #[serde(flatten)]
    pub verdict: Verdict,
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

/// Whether a registration is trusted (module docs), and why not: one verdict, not a flag and
/// an optional reason that could disagree.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// Every acceptance rule holds.
    Converged,
    /// A rule failed: which, with its figures.
    NotConverged {
        /// What failed.
        reason: String,
    },
}

impl Verdict {
    /// Whether the result is trusted.
    pub fn is_converged(&self) -> bool {
        matches!(self, Self::Converged)
    }

    /// Why it is not trusted (`None` when it is).
    pub fn reason(&self) -> Option<&str> {
        match self {
            Self::Converged => None,
            Self::NotConverged { reason } => Some(reason),
        }
    }
}

/// As the fields `converged` (bool) and `reason` (string or null), the JSON `mapping register`
/// has always printed.
impl serde::Serialize for Verdict {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("Verdict", 2)?;
        st.serialize_field("converged", &self.is_converged())?;
        st.serialize_field("reason", &self.reason())?;
        st.end()
    }
}

/// Whether both clouds have enough finite points to register (10).
pub(crate) fn enough(source: usize, target: usize) -> Result<(), RegisterError> {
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
        verdict: reason.map_or(Verdict::Converged, |reason| Verdict::NotConverged {
            reason,
        }),
        iterations,
        fitness,
        rmse_m: rmse,
        correspondences: partners,
        conditioning,
        time_ms: 0.0,
        method,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The verdict prints as the two fields `mapping register` has always printed.
    #[test]
    fn a_verdict_serialises_as_converged_and_reason() {
        let r = |verdict| Registration {
            transform: [[0.0; 4]; 4],
            verdict,
            iterations: 3,
            fitness: 1.0,
            rmse_m: 0.0,
            correspondences: 10,
            conditioning: 0.5,
            time_ms: 0.0,
            method: Method::Ndt,
        };
        let ok = serde_json::to_value(r(Verdict::Converged)).expect("json");
        assert_eq!(
            (ok["converged"].clone(), ok["reason"].clone()),
            (true.into(), serde_json::Value::Null)
        );
        let no = serde_json::to_value(r(Verdict::NotConverged {
            reason: "flat".into(),
        }))
        .expect("json");
        assert_eq!(
            (no["converged"].clone(), no["reason"].clone()),
            (false.into(), "flat".into())
        );
        assert!(no.get("verdict").is_none());
    }
}
