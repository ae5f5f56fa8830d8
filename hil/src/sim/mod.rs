//! The simulated machine, site and sensors that `hil sim` runs as one process ([`run`]: the
//! orchestration of one run): the site and its ray casting ([`scene`]), the excavator
//! ([`machine`]; its solid body in the scene: [`body`], its bucket and load: [`bucket`]), its ECU on the CAN bus ([`ecu`]; its J1939 side: [`ecu_j1939`]) and what it observed of the safety core
//! ([`observed`]), the VLP-16 ([`lidar`]: the sensor; [`lidar_tx`]: its sending thread;
//! [`reflect`]: what it reads of a surface), the soil's resistance to the bucket ([`soil`]), the
//! stereo camera ([`stereo`]), the ground truth ([`truth`]), the simulator's own
//! mechanism ([`linkage`]: it drives the simulated machine, and `hil/tests/linkage_vs_stack.rs`
//! cross-checks it against the stack's kinematics) and a witness of the machine's own
//! pauses ([`witness`]). The scenarios they play are `crate::scenario`'s.

pub mod body;
pub mod bucket;
pub mod ecu;
pub mod ecu_j1939;
pub mod lidar;
pub mod lidar_tx;
pub mod linkage;
pub mod logs;
pub mod machine;
pub mod observed;
pub mod reflect;
pub mod run;
pub mod scene;
pub mod soil;
pub mod stereo;
pub mod truth;
pub mod witness;
