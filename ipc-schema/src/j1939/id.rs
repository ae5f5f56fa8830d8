//! The 29-bit J1939 identifier of a frame: priority (3 bits), parameter group number (PGN: data
//! page bits and PDU format, and for a PDU2 group the group extension) and source address; a
//! PDU1 group (PDU format < 240) carries the destination address in its PDU-specific byte.
//! Built and taken apart by `sae-j1939-rs`'s `Id` (tested there against known frames; here
//! against hand-computed ones).

use super::J1939DecodeError;
use crate::can::RawFrame;
use sae_j1939_rs::{Address, Id, Pgn, Priority};

/// PGN 60928, Address Claimed (J1939-81): a node's NAME from the address it claims; from the
/// null address, Cannot Claim Address.
pub const ADDRESS_CLAIMED: u32 = 0xEE00;
/// PGN 59904, Request (J1939-21): three data bytes, the requested PGN, little-endian.
pub const REQUEST: u32 = 0xEA00;
/// PGN 61184, Proprietary A (J1939-21): destination-specific, contents the manufacturer's.
pub const PROPRIETARY_A: u32 = 0xEF00;
/// The first Proprietary B PGN (65280); 65280..=65535 are broadcast groups whose contents
/// the manufacturer defines.
pub const PROPRIETARY_B_FIRST: u32 = 0xFF00;
/// PGN 64982, Basic Joystick Message 1 (J1939-71).
pub const BJM1: u32 = 64982;
/// PGN 64983, Extended Joystick Message 1 (J1939-71).
pub const EJM1: u32 = 64983;
/// The global (broadcast) destination address.
pub const GLOBAL_ADDRESS: u8 = 0xFF;
/// The null address: the source of Cannot Claim Address.
pub const NULL_ADDRESS: u8 = 0xFE;
/// The bits of a 29-bit id that hold the PGN (with the PDU-specific byte).
pub const PGN_BITS_OF_ID: u32 = 0x03FF_FF00;

/// A J1939 frame's identity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct J1939Id {
    /// Priority 0 (highest) ..= 7.
    pub priority: u8,
    /// The PGN (for a PDU1 group without the destination: its low byte is 0).
    pub pgn: u32,
    /// The destination address of a PDU1 group; [`GLOBAL_ADDRESS`] for a PDU2 group.
    pub destination: u8,
    /// The source address.
    pub source: u8,
}

impl J1939Id {
    /// A PDU2 (broadcast) group, or a PDU1 group to every node.
    pub const fn broadcast(priority: u8, pgn: u32, source: u8) -> Self {
        Self {
            priority,
            pgn,
            destination: GLOBAL_ADDRESS,
            source,
        }
    }

    /// A PDU1 group to `destination`.
    pub const fn to(priority: u8, pgn: u32, destination: u8, source: u8) -> Self {
        Self {
            priority,
            pgn,
            destination,
            source,
        }
    }

    /// The identity of an extended frame; `NotExtended` for an 11-bit one.
    pub fn of(frame: &RawFrame) -> Result<Self, J1939DecodeError> {
        if !frame.is_extended() {
            return Err(J1939DecodeError::NotExtended { id: frame.id });
        }
        let id = Id::new_masked(frame.raw_id());
        Ok(Self {
            priority: id.priority().as_u8(),
            pgn: id.pgn().as_u32(),
            destination: id
                .destination_address()
                .map_or(GLOBAL_ADDRESS, |a| a.as_u8()),
            source: id.source_address().as_u8(),
        })
    }

    /// The 29-bit id. A PGN that is not one (over 18 bits, or a PDU1 PGN with a low byte), or a
    /// PDU2 group given a specific destination, yields `None`: the caller's configuration is
    /// wrong, which the machine file's validation refuses before any frame is made.
    pub fn raw(&self) -> Option<u32> {
        if Self::is_pdu1(self.pgn) && self.pgn & 0xFF != 0 {
            return None;
        }
        let pgn = Pgn::new(self.pgn).ok()?;
        let priority = Priority::new(self.priority).ok()?;
        let destination = if pgn.is_pdu2() {
            Address::GLOBAL
        } else {
            Address::new(self.destination)
        };
        Id::from_parts(priority, pgn, destination, Address::new(self.source))
            .ok()
            .map(Id::as_u32)
    }

    /// The frame with these `len` bytes of `data` (None: see [`Self::raw`]).
    pub fn frame(&self, len: u8, data: [u8; 8]) -> Option<RawFrame> {
        self.raw().map(|id| RawFrame::extended(id, len, data))
    }

    /// Whether `pgn` is a PDU1 (destination-specific) group.
    pub fn is_pdu1(pgn: u32) -> bool {
        (pgn >> 8) & 0xFF < 0xF0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identifiers_agree_with_hand_computed_ones() {
        // Address Claimed to global from 0x80, priority 6: 6 << 26 | 0xEE << 16 | 0xFF << 8 | 0x80
        let claim = J1939Id::broadcast(6, ADDRESS_CLAIMED, 0x80);
        assert_eq!(claim.raw(), Some(0x18EE_FF80));
        // Proprietary A to 0x27 from 0xA0, priority 3: 0x0C << 24 | 0xEF27A0
        let cmd = J1939Id::to(3, PROPRIETARY_A, 0x27, 0xA0);
        assert_eq!(cmd.raw(), Some(0x0CEF_27A0));
        // Proprietary B group extension 0x10 from 0xA0, priority 6
        let st = J1939Id::broadcast(6, 0xFF10, 0xA0);
        assert_eq!(st.raw(), Some(0x18FF_10A0));
        // BJM1 (0xFDD6) from 0x27, priority 3
        assert_eq!(J1939Id::broadcast(3, BJM1, 0x27).raw(), Some(0x0CFD_D627));
        // and back from frames
        let f = cmd.frame(8, [0; 8]).expect("frame");
        assert!(f.is_extended());
        assert_eq!(J1939Id::of(&f), Ok(cmd));
        let f = st.frame(8, [0; 8]).expect("frame");
        assert_eq!(J1939Id::of(&f), Ok(st));
    }

    #[test]
    fn ids_that_are_not_j1939_are_refused() {
        let std_frame = RawFrame::new(0x080, [0; 8]);
        assert_eq!(
            J1939Id::of(&std_frame),
            Err(J1939DecodeError::NotExtended { id: 0x080 })
        );
        // a PGN over 18 bits, a PDU1 PGN with a low byte, a priority over 7
        assert_eq!(J1939Id::broadcast(6, 0x4_0000, 1).raw(), None);
        assert_eq!(J1939Id::to(6, 0xEF05, 1, 2).raw(), None);
        assert_eq!(J1939Id::broadcast(8, 0xFF10, 1).raw(), None);
        // a PDU2 group ignores a destination (it has none)
        assert_eq!(J1939Id::to(6, 0xFF10, 0x27, 0xA0).raw(), Some(0x18FF_10A0));
    }
}
