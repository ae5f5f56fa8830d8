//! # mapping — what the ground looks like and how much has been dug
//!
//! Registers LiDAR and stereo clouds (NDT, ICP), keeps the elevation and 5D maps (xyz,
//! intensity, bucket-cylinder force index), computes excavation and bucket volumes and the
//! progress rate (thesis ch. 5), and publishes map/volume reports through iceoryx2.
//!
//! This crate must never: share a lock or a buffer with the safety path, or hold up a
//! publisher (it reads with bounded queues and skips frames when late, counting them).
//!
//! In this build: the elevation grid ([`grid`]), two-scan excavation volume with cut, fill,
//! coverage and uncertainty ([`volume`], eq. 6-1), and dig cycles from the bucket trajectory with
//! a volume per dig ([`dig`]); registration ([`registration`]: point-to-point and
//! point-to-plane ICP, multi-resolution point-to-distribution NDT and rigid CPD, so that table
//! 1.2's comparison can be re-run, all judged by one honest convergence verdict); the process
//! merges the stereo clouds and publishes a map report after each dig. Bucket volume against
//! an STL model ([`bucket`]) and progress rates from a dig log ([`progress`], tables
//! 6.1-6.2); the preprocessing of fig. 1.3 ([`cloud`]); occluded cells found by ray casting
//! over the grid and filled from the bucket trajectory ([`occlusion`], 5.2, 6.5); the 5D map
//! with a naive Bayes material classifier ([`map5d`], 5.3, 6.6) and the ONNX soil-image class
//! (`soil_image`, feature `onnx`, 5.3.3). The process's input side — CAN frames and stereo
//! clouds into the dig tracker, with the journal a replay re-runs — is [`pass`].
//!
//! Dependencies: safety-core's kinematics (the same code and machine file as the safety path;
//! the library is `no_std` and shares nothing at run time), `cloud-io` for every file format
//! (PCD, PLY, STL, the header CSV tables), `serde_json` for the CLI's JSON, `kiddo` for nearest
//! neighbours, `rustc-hash` for NDT's cube index, `spade` for the bucket model
//! (see [`bucket`]), `tract-onnx` for the image classifier (pure Rust: no runtime to
//! download), `nalgebra` for the small dense algebra (SVD, Cholesky, eigenvalues).

pub mod bucket;
pub mod cloud;
pub mod dig;
pub mod grid;
pub mod map5d;
pub mod occlusion;
pub mod pass;
pub mod progress;
pub mod registration;
#[cfg(feature = "onnx")]
pub mod soil_image;
pub mod volume;

/// Counts of what the process received, per input.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct InputCounts {
    /// LiDAR frames accepted.
    pub lidar_ok: u64,
    /// Stereo clouds accepted.
    pub stereo_ok: u64,
    /// Messages rejected (E2E or validation).
    pub rejected: u64,
}
