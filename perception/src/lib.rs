//! # perception — from VLP-16 packets to detections
//!
//! Decodes VLP-16 data (live UDP or PCAP replay), removes the ground, clusters the remaining
//! points (0.4 m Euclidean, thesis 4.2.2) and publishes boxes `[x y z l w h]` to safety-core
//! and the cloud with intensity to mapping, both through iceoryx2.
//!
//! This crate must never: block on a slow subscriber, allocate per revolution in its hot path
//! after warm-up, or drop malformed input silently (it is counted and reported with its byte
//! offset).
//!
//! State: the process shell opens its endpoints and publishes its heartbeat; decoding and the
//! detection pipeline come with the perception issue. Until then no detections are published,
//! which safety-core treats as stale input (BRAKE).

/// Endpoints the perception process opens (names of its iceoryx2 topics).
pub const PUBLISHES: [&str; 3] = ["detections", "lidar_cloud", "heartbeat"];
