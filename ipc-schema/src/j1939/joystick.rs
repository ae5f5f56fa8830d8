//! The operator's swing lever: SAE J1939-71's Basic Joystick Message 1 (BJM1, PGN 64982),
//! joystick 1's X axis, from the machine ECU (the node the joystick is wired to). The layout of
//! its first two bytes, after J1939-71 (SPNs 2660-2663):
//!
//! | bits | signal |
//! |---|---|
//! | 0-1 | `Joystick1XAxisNeutral` (2-bit state) |
//! | 2-3 | `Joystick1XAxisLeftNegative` (2-bit state: the lever is left of neutral) |
//! | 4-5 | `Joystick1XAxisRightPositive` (2-bit state: right of neutral) |
//! | 6-15 | `Joystick1XAxisPosition`: 0.1 %/bit, 0-100 % of full travel that way |
//!
//! Bytes 2-3 are the Y axis in the same form (not read: the swing is the X axis), byte 4 the
//! detents and bytes 5-7 the buttons, all sent as "not available" (1s) by the simulator. BJM1
//! carries no CRC (it is J1939-71's message): the lever is the operator's intent, which the
//! safety core uses only to be more careful (to refuse a start towards a hazard), never to
//! release anything; the neutral that reactivation needs comes from the machine's reply,
//! which has the safety header.
//!
//! The swing's sense: the lever to the left (X negative) swings counter-clockwise seen from
//! above, the machine frame's + swing; to the right, clockwise (− swing).

use super::cxd::signal_error;
use super::id::J1939Id;
use super::spn::{self, Unusable};
use super::J1939DecodeError;
use crate::can::RawFrame;

/// BJM1's priority (3, J1939-71's default for it).
pub const PRIORITY: u8 = 3;

/// The swing lever as the operator holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingLever {
    /// Deflection, −1 (full right, clockwise) ..= +1 (full left, counter-clockwise); 0 at
    /// neutral.
    pub deflection: f32,
    /// The joystick's own neutral switch.
    pub neutral: bool,
}

impl SwingLever {
    /// BJM1 (or the machine file's `lever_pgn`) from `source` (bytes 2-7 "not available").
    pub fn encode(&self, pgn: u32, source: u8) -> Option<RawFrame> {
        let d = if self.deflection.is_finite() {
            self.deflection.clamp(-1.0, 1.0)
        } else {
            0.0
        };
        let pos = libm::roundf(libm::fabsf(d) * 1000.0) as u16;
        let left = d > 0.0 && pos > 0;
        let right = d < 0.0 && pos > 0;
        let b0 = spn::state_code(self.neutral)
            | (spn::state_code(left) << 2)
            | (spn::state_code(right) << 4)
            | (((pos & 0b11) as u8) << 6);
        let b1 = (pos >> 2) as u8;
        let data = [b0, b1, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF];
        J1939Id::broadcast(PRIORITY, pgn, source).frame(8, data)
    }

    /// Decodes BJM1 from `source`. A state or a position in error or not available, or a lever
    /// that says it is both left and right, is refused: the prediction needs the intent.
    pub fn decode(frame: &RawFrame, pgn: u32, source: u8) -> Result<Self, J1939DecodeError> {
        let id = J1939Id::of(frame)?;
        if id.pgn != pgn {
            return Err(J1939DecodeError::UnexpectedPgn {
                pgn: id.pgn,
                expected: pgn,
            });
        }
        if frame.len != 8 {
            return Err(J1939DecodeError::WrongLength {
                pgn,
                len: frame.len,
                expected: 8,
            });
        }
        if id.source != source {
            return Err(J1939DecodeError::UnexpectedSource {
                pgn,
                sender: id.source,
                expected: source,
            });
        }
        let b0 = frame.data[0];
        let state = |signal, raw: u8| {
            spn::state(raw).map_err(|s| signal_error(pgn, signal, u32::from(raw & 3), s))
        };
        let neutral = state("Joystick1XAxisNeutral", b0)?;
        let left = state("Joystick1XAxisLeftNegative", b0 >> 2)?;
        let right = state("Joystick1XAxisRightPositive", b0 >> 4)?;
        let raw = (u16::from(frame.data[1]) << 2) | u16::from(b0 >> 6);
        let pos = spn::permille(raw)
            .map_err(|s| signal_error(pgn, "Joystick1XAxisPosition", u32::from(raw), s))?;
        if left && right {
            return Err(signal_error(
                pgn,
                "Joystick1XAxisLeftNegative",
                1,
                Unusable::OutOfRange { max: 0 },
            ));
        }
        let magnitude = f32::from(pos) / 1000.0;
        let deflection = if left {
            magnitude
        } else if right {
            -magnitude
        } else {
            0.0
        };
        Ok(Self {
            deflection,
            neutral,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::j1939::id::BJM1;

    #[test]
    fn the_lever_round_trips_and_its_bits_are_j1939_71s() {
        let left = SwingLever {
            deflection: 0.5,
            neutral: false,
        };
        let f = left.encode(BJM1, 0x27).expect("frame");
        assert_eq!(f.raw_id(), 0x0CFD_D627);
        // by hand: neutral 00, left 01, right 00, position 500 = 0b01_1111_0100: low two bits 00
        // in bits 6-7, the high eight 0b0111_1101 in byte 1
        assert_eq!(f.data[..2], [0b0000_0100, 0b0111_1101]);
        assert_eq!(SwingLever::decode(&f, BJM1, 0x27), Ok(left));
        let right = SwingLever {
            deflection: -1.0,
            neutral: false,
        };
        let back =
            SwingLever::decode(&right.encode(BJM1, 0x27).expect("f"), BJM1, 0x27).expect("decode");
        assert_eq!(back, right);
        let idle = SwingLever {
            deflection: 0.0,
            neutral: true,
        };
        assert_eq!(
            SwingLever::decode(&idle.encode(BJM1, 0x27).expect("f"), BJM1, 0x27),
            Ok(idle)
        );
    }

    #[test]
    fn a_lever_not_available_or_in_error_is_refused() {
        let mut f = SwingLever {
            deflection: 0.2,
            neutral: false,
        }
        .encode(BJM1, 0x27)
        .expect("frame");
        f.data[1] = 0xFF;
        f.data[0] |= 0xC0; // position 1023: not available
        assert!(matches!(
            SwingLever::decode(&f, BJM1, 0x27),
            Err(J1939DecodeError::Signal {
                signal: "Joystick1XAxisPosition",
                state: Unusable::NotAvailable,
                ..
            })
        ));
        let mut f = SwingLever {
            deflection: 0.2,
            neutral: false,
        }
        .encode(BJM1, 0x27)
        .expect("frame");
        f.data[0] = (f.data[0] & !0b11) | spn::STATE_ERROR;
        assert!(matches!(
            SwingLever::decode(&f, BJM1, 0x27),
            Err(J1939DecodeError::Signal {
                signal: "Joystick1XAxisNeutral",
                state: Unusable::Error,
                ..
            })
        ));
        let f = SwingLever {
            deflection: 0.2,
            neutral: false,
        }
        .encode(BJM1, 0x30)
        .expect("frame");
        assert!(matches!(
            SwingLever::decode(&f, BJM1, 0x27),
            Err(J1939DecodeError::UnexpectedSource { sender: 0x30, .. })
        ));
    }
}
