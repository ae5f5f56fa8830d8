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
//! NDT ([`ndt`]) and CPD ([`cpd`]) share the result type and the verdict ([`verdict`]), so
//! every method is judged by the same rules.
//!
//! Layers (imports run one way): [`geometry`] ← [`verdict`] ← [`icp`], [`ndt`], [`cpd`] ← this
//! module's dispatch ([`register`]).

pub mod cpd;
pub mod geometry;
pub mod icp;
pub mod ndt;
pub mod verdict;

pub use geometry::{pose, pose_error, subsampled, transformed};
pub use icp::{register_onto_surface, IcpConfig, OneSidedSurface};
pub use verdict::{Acceptance, Method, RegisterError, Registration, Verdict};

use nalgebra::Matrix4;

/// Parameters of every method and of the verdict.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RegisterConfig {
    /// ICP (both variants).
    pub icp: IcpConfig,
    /// NDT.
    pub ndt: ndt::NdtConfig,
    /// CPD.
    pub cpd: cpd::CpdConfig,
    /// When a result is trusted.
    pub accept: Acceptance,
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
        Method::Icp | Method::PointToPlane => {
            icp::register_icp(source, target, method, init, &cfg.icp, &cfg.accept)
        }
        Method::Ndt => ndt::register_ndt(source, target, init, &cfg.ndt, &cfg.accept),
        Method::Cpd => cpd::register_cpd(source, target, init, &cfg.cpd, &cfg.accept),
    }
}
