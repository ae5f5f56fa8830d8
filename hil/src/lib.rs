//! # hil — the stack on a simulated machine, and the tools around the processes
//!
//! The launcher ([`launcher`]) starts perception, safety-core and mapping (and later the
//! recorder) as separate OS processes from one TOML file, forwards their logs with a prefix,
//! restarts or stops them per policy and shuts all down cleanly on SIGINT/SIGTERM. The bus
//! monitor ([`monitor`]) listens on the CAN bus as the machine's ECU would and checks every
//! safety frame. The simulated excavator, site and sensors come with the HIL issue; `vm/`
//! holds the runner that executes a command inside a small VM whose kernel has vcan.
//!
//! Dependencies: `signal-hook` turns SIGINT/SIGTERM into a flag without our own `unsafe`;
//! `rustix` sends signals to children safely; `toml`/`serde` read launch files.
//!
//! This crate must never: be linked into a process of the machine (it is test and bench
//! tooling), or leave a child process running after it returns.

pub mod latency;
pub mod launcher;
pub mod monitor;
pub mod plots;
pub mod report;
pub mod runner;
pub mod sim;
