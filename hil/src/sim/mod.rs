//! The simulated machine, site and sensors that `hil sim` runs as one process: the scenario
//! ([`scenario`]), the site and its ray casting ([`scene`]), the excavator ([`machine`]), its ECU
//! on the CAN bus ([`ecu`]) and the VLP-16 ([`lidar`]).

pub mod ecu;
pub mod lidar;
pub mod machine;
pub mod run;
pub mod scenario;
pub mod scene;
