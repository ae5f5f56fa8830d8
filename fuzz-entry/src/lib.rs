//! # fuzz-entry — one entry point per decoder of untrusted bytes
//!
//! Every reader of bytes the stack does not control — the VLP-16 packet decoder, the PCAP
//! reader, PCD, PLY and STL files, the CAN frame codecs (native and J1939), the ipc-schema validators and the E2E
//! checker, the machine file, a recording (MCAP) — has one function here taking `&[u8]`. Each
//! calls the reader as the stack does and asserts what must hold of any answer (a refusal, or
//! values that are finite, counts within what the bytes hold, a CAN frame that encodes back to
//! itself). The cargo-fuzz targets in `fuzz/` (nightly, libFuzzer) call them for the long runs
//! (`scripts/fuzz.sh`); `tests/corpus.rs` calls them in CI on a seed corpus and its deterministic
//! mutations, so the smoke needs no nightly toolchain.
//!
//! Why a crate of its own: the fuzz harness must not be a dependency of any stage, and the
//! entry points must be the same for the short and the long runs.
//!
//! What it must never do: catch a panic (a panic is the finding), or check a property with
//! the code under test (the invariants here are the format's, stated independently).

pub mod entries;

pub use entries::{
    can_frame, candump_line, e2e_sequence, j1939_frame, machine_config, mcap_recording, messages,
    pcap, pcd, ply, stl, vlp16_packet, ENTRIES,
};
