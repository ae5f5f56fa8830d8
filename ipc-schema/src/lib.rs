//! # ipc-schema — the one source of truth for every message in the stack
//!
//! Every byte that crosses a process boundary is defined here: the iceoryx2 topic payloads
//! (`#[repr(C)]`, fixed capacity, no pointers, each with its end-to-end [`Header`]), the
//! receiver-side E2E checker, the CAN frames of the machine bus with their codec (which agrees
//! bit for bit with `can/excavator.dbc`), and the conversion of raw transducer readings to
//! strokes, pressures, forces and angles with machine-model's calibration (thesis eq. 3-1, 3-2).
//!
//! The core of this crate is `#![no_std]` without `alloc`, so that safety-core's deterministic
//! library uses exactly the same types. The std-only parts sit behind features:
//! `zero-copy` (iceoryx2's `ZeroCopySend` derive), `std` (the bus, logging, machine-model's loader),
//! `transport` (iceoryx2 topics, process clock, shared-memory CAN stand-in) and `socketcan`.
//!
//! ## Dependencies, and why
//! - `bytemuck`: its `Pod` derive proves at compile time that a payload has no padding and
//!   that any bit pattern (so all-zero) is valid; that is what makes the CRC over raw bytes and
//!   the in-place zeroing of a loaned sample sound, without hand-written `unsafe` layout code.
//! - `crc`: catalogued, tested CRC-32/ISO-HDLC and CRC-8/SAE-J1850 (`no_std`, table driven);
//!   no hand-rolled polynomials.
//! - `libm`: `no_std` float functions (the core has no `std` maths).
//! - `thiserror`: one error enum per operation, `no_std` capable.
//! - `iceoryx2` (feature `transport`): zero-copy shared-memory pub/sub, events, WaitSets.
//! - `socketcan` (feature `socketcan`): raw CAN sockets with filters and timeouts, no own `unsafe`.
//! - `rustix`: safe `clock_gettime(CLOCK_MONOTONIC)`.
//! - `machine-model`: the machine configuration and the calibration that [`convert`] applies.
//!
//! This crate must never: hold state that belongs to a process, read a clock in its no_std
//! core, allocate in its no_std core, or let a message leave a publisher without a valid CRC
//! and a passed [`Message::validate`].

#![cfg_attr(not(feature = "std"), no_std)]
#![deny(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod can;
pub mod convert;
pub mod e2e;
pub mod j1939;
pub mod msg;
pub mod validate;

#[cfg(feature = "std")]
pub mod bus;
#[cfg(feature = "transport")]
pub mod clock;
#[cfg(feature = "transport")]
pub mod transport;

pub use e2e::{E2eChecker, E2eStatus, Header, Message};
pub use validate::ValidationError;

/// Schema version of every payload in this crate. Bump it (and the `vN` in every
/// `type_name`) whenever any layout changes: iceoryx2 then refuses to connect processes
/// built from different schemas, and the E2E checker reports `VersionError`.
pub const SCHEMA_VERSION: u16 = 6;
