//! The refusal of a cloud file.

/// A refused PCD or PLY file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CloudError {
    /// A header line is missing, out of order or malformed.
    #[error("header at byte {offset}: {what}")]
    Header {
        /// Byte offset of the line.
        offset: usize,
        /// What is wrong.
        what: String,
    },
    /// The data section is shorter than the header says, or a value does not parse.
    #[error("data at byte {offset}: {what}")]
    Data {
        /// Byte offset.
        offset: usize,
        /// What is wrong.
        what: String,
    },
}
