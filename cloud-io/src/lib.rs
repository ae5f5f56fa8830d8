//! The stack's file formats, in one crate of their own so that the stages that read and write
//! them (perception, mapping, the offline safety tracker, the HIL) never depend on each other
//! for a file format (as copper-rs keeps its payload formats apart from its tasks):
//! - point clouds: [`pcd`] (v0.7, ASCII and binary), [`ply`] (ASCII and binary little endian
//!   read, ASCII written, with any scalar vertex properties), [`csv`] (written), and
//!   [`format`]: the format from a file's extension, [`read_cloud`] / [`write_cloud`];
//! - meshes: [`stl`] (ASCII and binary);
//! - tables: [`table`], the header-addressed CSV of the stack's logs and labelled maps;
//! - CAN logs: [`candump`], the `candump -L` line format.
//!
//! What it must never do: allocate from a count a file declares before checking it against
//! the bytes present; panic or loop on any input (a refusal names the byte offset or line and
//! what is wrong); know about the stages (no dependency on any other crate of the workspace).

pub mod candump;
pub mod csv;
pub mod error;
pub mod format;
pub mod pcd;
pub mod ply;
pub mod stl;
pub mod table;

pub use error::CloudError;
pub use format::{read_cloud, write_cloud, Format};

/// One point of a cloud file: x, y, z, intensity (0 when the file has none).
pub type FilePoint = [f32; 4];
