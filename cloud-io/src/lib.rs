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
//! the bytes present; pass on a point with a NaN or an infinity (each reader drops and counts it,
//! [`Cloud`]); panic or loop on any input (a refusal names the byte offset or line and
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

/// A cloud as read from a file: the points whose every value is finite, and how many points were
/// dropped for a NaN or an infinity (a PCL "organized" cloud marks its missing returns with NaN;
/// a double too large for an `f32` becomes one), so that a tool can report the count truthfully
/// and never passes a NaN on.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Cloud {
    /// The points, in file order.
    pub points: Vec<FilePoint>,
    /// Points dropped for a value that is not finite.
    pub not_finite_dropped: usize,
}

impl Cloud {
    /// Keeps `p` if all its values are finite, else counts it.
    fn push(&mut self, p: FilePoint) {
        if p.iter().all(|v| v.is_finite()) {
            self.points.push(p);
        } else {
            self.not_finite_dropped += 1;
        }
    }

    /// Points the file held: kept and dropped.
    pub fn read(&self) -> usize {
        self.points.len() + self.not_finite_dropped
    }
}
