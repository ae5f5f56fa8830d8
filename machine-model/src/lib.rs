//! # machine-model — what the stack knows about the excavator itself
//!
//! One home for the machine: its configuration file and the validation of every value in it
//! ([`config`]: geometry of thesis 3.3.1 and table 5.1, transducer calibration of 3.4, the
//! safety function's tunables, the LiDAR mount; [`bus`]: the CAN profile, J1939 node, groups, rates
//! and timeouts), the transducer conversions ([`calibration`],
//! eq. 3-1, 3-2), the linkage kinematics ([`kinematics`], eq. 5-2..5-14 and the Jacobian of
//! eq. 4-13), the machine's envelope for removing its own returns from the sensors' clouds
//! ([`envelope`]) and the scalar helpers they share ([`math`]). safety-core, perception, mapping,
//! ipc-schema's CAN decoder and hil's simulator all take the machine from here, so that no
//! stage imports the safety function to learn the geometry, and the safety function's API is
//! not shaped by its users.
//!
//! Why a crate of its own: the machine model is neither a message (ipc-schema) nor part of the
//! safety decision (safety-core); both depend on it, and so do stages that must not depend on
//! each other (copper-rs keeps `cu_transform` apart from its tasks for the same reason).
//!
//! This crate must never: allocate or use `std` in its core (`#![no_std]` without `alloc`; it
//! builds for `thumbv7em-none-eabihf`), panic (no `unwrap`, `expect`, panicking index or
//! unchecked arithmetic outside tests), hold state, or hand out a configuration that has not
//! passed [`config::MachineConfig::validated`]. Loading the TOML file and logging where it came
//! from are behind the `std` feature.
//!
//! Dependencies: `nalgebra` (the fixed-size Jacobian, no heap), `libm` (no_std float
//! functions), `thiserror` (no_std error enums), and with `std`: `serde` + `toml` (the machine
//! file), `log` (where the configuration came from).

#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing,
        clippy::arithmetic_side_effects
    )
)]

pub mod bus;
pub mod calibration;
pub mod config;
pub mod envelope;
pub mod intervention;
pub mod kinematics;
pub mod math;
