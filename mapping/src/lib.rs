//! # mapping — what the ground looks like and how much has been dug
//!
//! Registers LiDAR and stereo clouds (NDT, ICP), keeps the elevation and 5D maps (xyz,
//! intensity, bucket-cylinder force index), computes excavation and bucket volumes and the
//! progress rate (thesis ch. 5), and publishes map/volume reports through iceoryx2.
//!
//! This crate must never: share a lock or a buffer with the safety path, or hold up a
//! publisher (it reads with bounded queues and skips frames when late, counting them).
//!
//! State: the process shell subscribes to its inputs, counts what it receives and publishes its
//! heartbeat; the algorithms come with the mapping issues.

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
