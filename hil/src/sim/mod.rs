//! The simulated machine, site and sensors that `hil sim` runs as one process: the scenario
//! ([`scenario`]), the site and its ray casting ([`scene`]), the excavator ([`machine`]), its ECU
//! on the CAN bus ([`ecu`]), the VLP-16 ([`lidar`]) and a witness of the machine's own pauses
//! ([`witness`]).

pub mod ecu;
pub mod lidar;
pub mod machine;
pub mod run;
pub mod scenario;
pub mod scene;
pub mod witness;
