//! The J1939 profile of the machine bus (`[can] profile = "j1939"` in the machine file): 29-bit
//! identifiers (priority, parameter group, destination and source address, [`id`]), J1939's
//! codes for a value in error or not available ([`spn`]), the safety header of the
//! safety-relevant groups ([`safety_header`]), and the layout of every parameter group the
//! stack and the machine exchange:
//! - [`cxd`]: ISO/TS 21815-2's three groups between the collision-avoidance device (CxD, this
//!   stack) and the machine: the CxD status, the CxD command, the machine's reply;
//! - [`machine`]: the machine's state (cylinder strokes, pressures, swing angle, ECU status);
//! - [`joystick`]: the operator's lever, SAE J1939-71's Basic Joystick Message 1 (BJM1).
//!
//! `can/excavator-j1939.dbc` describes the same frames for CAN tools, at the machine file's
//! default parameter groups and addresses; a test has the independent Python `cantools` decode
//! and encode them and compares bit for bit. ISO/TS 21815-2 leaves its groups' numbers and
//! contents to the CxD maker and the machine maker (and its text is not public): the parameter
//! groups, rates and timeouts are the machine file's (`[can.j1939]`), the defaults are
//! proprietary groups (A, to one address, for the command and the reply; B, broadcast, for the
//! status and the machine state), and the signal layouts are this project's, documented in
//! `docs/ipc-schema.md` for an OEM to map onto theirs.
//!
//! Like the rest of the core: `no_std`, no allocation, nothing that panics. The network
//! management (NAME, address claim) is the `j1939-node` crate's: it holds a process's state.

pub mod cxd;
pub mod dbc;
pub mod frame;
pub mod id;
pub mod joystick;
pub mod machine;
pub mod safety_header;
pub mod spn;

pub use frame::{Groups, J1939Frame};
pub use id::J1939Id;

/// Why a J1939 frame was refused. Every variant names the parameter group, so that a log line
/// says which message of the bus was wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum J1939DecodeError {
    /// A standard (11-bit) frame where a J1939 (29-bit) one was expected.
    #[error("CAN id {id:#05x} is an 11-bit id: the J1939 profile has only 29-bit ids (is the machine on the native profile? see [can] profile in the machine file)")]
    NotExtended {
        /// The id.
        id: u32,
    },
    /// A parameter group other than the one the decoder reads.
    #[error("PGN {pgn:#06x} ({pgn}) is not {expected:#06x} ({expected}), the parameter group expected here")]
    UnexpectedPgn {
        /// The frame's PGN.
        pgn: u32,
        /// The PGN expected.
        expected: u32,
    },
    /// A PGN that is none of the profile's groups.
    #[error("PGN {pgn:#06x} ({pgn}) from {sender:#04x} is not a parameter group of this bus's profile (see [can.j1939] in the machine file)")]
    UnknownPgn {
        /// The frame's PGN.
        pgn: u32,
        /// Its source address.
        sender: u8,
    },
    /// The data length is not the group's.
    #[error("PGN {pgn:#06x}: {len} data bytes, {expected} expected (truncated or corrupt frame)")]
    WrongLength {
        /// The PGN.
        pgn: u32,
        /// Bytes received.
        len: u8,
        /// Bytes expected.
        expected: u8,
    },
    /// The frame came from another address than the one this group is taken from.
    #[error("PGN {pgn:#06x} from source address {sender:#04x}, expected only from {expected:#04x} (another node, or a node that moved address)")]
    UnexpectedSource {
        /// The PGN.
        pgn: u32,
        /// The frame's source address.
        sender: u8,
        /// The address the group is taken from.
        expected: u8,
    },
    /// A destination-specific frame for another address.
    #[error("PGN {pgn:#06x} addressed to {destination:#04x}, not to this node's {expected:#04x}")]
    NotForUs {
        /// The PGN.
        pgn: u32,
        /// The frame's destination address.
        destination: u8,
        /// This node's address.
        expected: u8,
    },
    /// The safety header's CRC does not match.
    #[error("PGN {pgn:#06x} from {sender:#04x}: CRC-8 {stored:#04x} in the frame, {computed:#04x} computed over the PGN, the source address and the data (corrupt frame, or sent for another PGN or address)")]
    Crc {
        /// The PGN.
        pgn: u32,
        /// The source address.
        sender: u8,
        /// CRC in byte 0.
        stored: u8,
        /// CRC computed.
        computed: u8,
    },
    /// A signal carries J1939's "error" or "not available" code, or a value outside its
    /// range, where the decision needs a value.
    #[error("PGN {pgn:#06x}: signal {signal} raw value {raw:#x} is {state}")]
    Signal {
        /// The PGN.
        pgn: u32,
        /// The signal's name, as in the DBC.
        signal: &'static str,
        /// The raw value.
        raw: u32,
        /// What the raw value says.
        state: spn::Unusable,
    },
}
