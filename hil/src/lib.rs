//! # hil — the stack on a simulated machine, and the tools around the processes
//!
//! The stack under test is started by the product's own launcher (the `launcher` crate: the
//! same launch file, restart policies and shutdown as on the controller; hil adds a kill on
//! purpose for fault injection). The simulator ([`sim`], the `hil sim` process) is the
//! machine, its ECU on the CAN bus, the site and the sensors; [`runner`] is `hil run`: the
//! stack and the simulator on one namespace and bus, the safety status recorded ([`status`]),
//! then the report with its verdicts ([`verdicts`], [`watchdog`]: the bus-log analysis), the
//! tracking evidence against the truth ([`evidence`]), the detection coverage grid
//! ([`coverage`]), tables 6.1/6.2 beside the truth ([`excavation`]), the occlusion filling against it ([`fill`]), the latency chain ([`latency`]) and the plots ([`plots`]).
//! [`faulty_perception`] is the output stage of `hil-faulty-perception`, the real perception
//! pipeline with defective detection lists for the fault matrix's `detections-*` rows.
//! The simulator's ECU checks every safety frame as the machine's would; `vm/` holds the
//! runner that executes a command inside a small VM whose kernel has vcan.
//!
//! Dependencies: `signal-hook` turns SIGINT/SIGTERM into a flag without our own `unsafe`;
//! `rustix` sends signals to children safely; `toml`/`serde` read scenario files;
//! `rand`/`rand_distr` give seeded, repeatable sensor noise; `hdrhistogram` is the standard
//! latency histogram (bounded memory, exact percentiles to 3 digits); `plotters` draws the
//! PNGs without a system library. The machine file is machine-model's and the VLP-16 constants
//! the vlp16 crate's; the simulator's mechanism is its own (`sim::linkage`), so an error in the
//! stack's kinematics is not cancelled in the loop.
//!
//! This crate must never: be linked into a process of the machine (it is test and bench
//! tooling), or leave a child process running after it returns.

pub mod coverage;
pub mod evidence;
pub mod excavation;
pub mod faults;
pub mod faulty_perception;
pub mod fill;
pub mod latency;
pub mod materials;
pub mod plots;
pub mod runner;
pub mod scenario;
pub mod sim;
pub mod soak;
pub mod status;
pub mod verdicts;
pub mod watchdog;
