//! # replay — a stage re-run on a recording, its outputs compared with the recorded ones
//!
//! `replay RUN.mcap` reads a recording of the `recorder` front to back (memory-mapped, record by
//! record through `recorder::read::walk`, so a file larger than memory is fine and a cut-off or
//! damaged one is refused with the byte offset), feeds one stage's recorded inputs through the
//! same library code the process runs, and compares what it produces with what the process
//! published. For safety-core the contract is bit-identical output ([`safety`]): every
//! `safety_status` payload byte for byte and every brake command frame, from the detection
//! messages and CAN frames in the recording and the clock readings in each status's input
//! journal. Perception ([`perception`]) and mapping ([`mapping`]) are replayed from the input
//! journals they publish (`lidar_packets`, `mapping_inputs`), their detection lists, clouds
//! and map reports compared byte for byte and their differences counted. The first differing
//! message is named by time, topic and field ([`fields`]).
//!
//! Why a crate of its own: it depends on a stage's library and on the recording's format, and
//! neither the stage nor the recorder may depend on the other.
//!
//! This crate must never: write to a recording, publish or send anything, read a clock while
//! replaying (time comes from the recording), or call a run identical when an input it needed
//! was missing from the recording (that is an error of its own).

pub mod fields;
pub mod mapping;
pub mod perception;
pub mod recording;
pub mod safety;
