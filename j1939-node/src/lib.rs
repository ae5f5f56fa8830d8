//! # j1939-node — the stack's node on a J1939 bus
//!
//! What makes the safety core (and the simulated machine ECU) a J1939 node: a NAME built from
//! the machine file ([`name`]), and J1939-81's network management ([`claim`]): the Address
//! Claimed at start, the 250 ms contention window, contention settled by the NAME rule (the
//! lower NAME keeps the address; the loser moves if it is arbitrary-address capable, else sends
//! Cannot Claim Address and stays off the bus), and the answer to a Request for Address
//! Claimed. Sans-IO in the copper-rs way: frames in with the time they arrived, frames out;
//! the bus and the clock are the caller's, so it behaves the same on SocketCAN and on the
//! shared-memory stand-in, and replays bit for bit.
//!
//! Why a crate of its own: the message layouts are ipc-schema's (one source of truth for the
//! bytes), but a node's claim is state that a process owns and that changes with time, which
//! ipc-schema must never hold; and both the safety core and the simulator need it, which must
//! not depend on each other.
//!
//! Chosen, and why: `sae-j1939-rs` (0.4, MIT OR Apache-2.0) for the 29-bit identifier, the
//! NAME and the address-claim state machine: `no_std`, no allocation, sans-IO, no clock of its
//! own, one small dependency (`embedded-can`), tested there against known frames. Not
//! `kinavis-j1939` (it brings its own kernel of time types and a serde with `alloc`), not the
//! GPL `j1939` crate. What it lacks, this crate adds: the contention window's timing, the
//! frames, Cannot Claim's silence, and the status a safety function reports. It is checked
//! here against hand-made frames and in the vcan VM against the Linux kernel's own J1939
//! stack and can-utils' `j1939acd`.
//!
//! This crate must never: allocate, panic, read a clock, or let the node send anything but
//! network management before its claim has held through the contention window, or anything
//! at all (but Cannot Claim) after it has lost its address.

#![no_std]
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

pub mod claim;
pub mod name;

pub use claim::{ClaimStatus, Node, NodeEvent};
