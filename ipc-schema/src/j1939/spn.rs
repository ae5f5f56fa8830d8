//! J1939's codes for a parameter (SPN) whose value is not there (J1939-71): in a byte, 0xFE
//! says the sender has an error for it and 0xFF that it is not available (0xFB-0xFD reserved);
//! in a 16-bit word, 0xFE00-0xFEFF and 0xFF00-0xFFFF; in a 2-bit state, 10 and 11; in a 10-bit
//! percentage (the joystick's), this project reads 1022 and 1023 the same way, with 0-1000 the
//! values. Where the safety decision needs the value, either code is a fault: the decoders
//! return it as [`Unusable`], and the safety core brakes on it.

/// Why a raw value is not a value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unusable {
    /// The sender's error code (0xFE…, 10).
    Error,
    /// The sender's "not available" code (0xFF…, 11).
    NotAvailable,
    /// A value in the reserved range, or above the signal's own maximum.
    OutOfRange {
        /// The largest raw value the signal takes.
        max: u32,
    },
}

impl core::fmt::Display for Unusable {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Error => f.write_str("J1939's error code (the sender reports a fault)"),
            Self::NotAvailable => f.write_str("J1939's not-available code (no value sent)"),
            Self::OutOfRange { max } => write!(f, "outside its range 0..={max}"),
        }
    }
}

/// Largest value of a byte parameter (0xFA).
pub const U8_MAX_VALUE: u8 = 0xFA;
/// Largest value of a word parameter (0xFAFF).
pub const U16_MAX_VALUE: u16 = 0xFAFF;
/// A byte parameter that is not available.
pub const U8_NOT_AVAILABLE: u8 = 0xFF;
/// A word parameter that is not available.
pub const U16_NOT_AVAILABLE: u16 = 0xFFFF;
/// A byte parameter in error.
pub const U8_ERROR: u8 = 0xFE;
/// A word parameter in error.
pub const U16_ERROR: u16 = 0xFE00;
/// A 2-bit state: off.
pub const STATE_OFF: u8 = 0b00;
/// A 2-bit state: on.
pub const STATE_ON: u8 = 0b01;
/// A 2-bit state in error.
pub const STATE_ERROR: u8 = 0b10;
/// A 2-bit state that is not available.
pub const STATE_NOT_AVAILABLE: u8 = 0b11;

/// A byte parameter's value, at most `max` (≤ 0xFA).
pub fn byte(raw: u8, max: u8) -> Result<u8, Unusable> {
    match raw {
        U8_ERROR => Err(Unusable::Error),
        U8_NOT_AVAILABLE => Err(Unusable::NotAvailable),
        v if v <= max.min(U8_MAX_VALUE) => Ok(v),
        _ => Err(Unusable::OutOfRange {
            max: u32::from(max.min(U8_MAX_VALUE)),
        }),
    }
}

/// A word parameter's value, at most `max` (≤ 0xFAFF).
pub fn word(raw: u16, max: u16) -> Result<u16, Unusable> {
    match raw {
        0xFE00..=0xFEFF => Err(Unusable::Error),
        0xFF00..=0xFFFF => Err(Unusable::NotAvailable),
        v if v <= max.min(U16_MAX_VALUE) => Ok(v),
        _ => Err(Unusable::OutOfRange {
            max: u32::from(max.min(U16_MAX_VALUE)),
        }),
    }
}

/// A 2-bit state (only the low two bits of `raw` are read).
pub fn state(raw: u8) -> Result<bool, Unusable> {
    match raw & 0b11 {
        STATE_OFF => Ok(false),
        STATE_ON => Ok(true),
        STATE_ERROR => Err(Unusable::Error),
        _ => Err(Unusable::NotAvailable),
    }
}

/// A 2-bit state's code.
pub const fn state_code(on: bool) -> u8 {
    if on {
        STATE_ON
    } else {
        STATE_OFF
    }
}

/// A 10-bit percentage in 0.1 % steps (0..=1000; 1022 error, 1023 not available).
pub fn permille(raw: u16) -> Result<u16, Unusable> {
    match raw & 0x3FF {
        1022 => Err(Unusable::Error),
        1023 => Err(Unusable::NotAvailable),
        v if v <= 1000 => Ok(v),
        _ => Err(Unusable::OutOfRange { max: 1000 }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_codes_of_j1939_71() {
        assert_eq!(byte(0, 250), Ok(0));
        assert_eq!(byte(250, 250), Ok(250));
        assert_eq!(byte(0xFB, 255), Err(Unusable::OutOfRange { max: 250 }));
        assert_eq!(byte(0xFE, 250), Err(Unusable::Error));
        assert_eq!(byte(0xFF, 250), Err(Unusable::NotAvailable));
        assert_eq!(byte(101, 100), Err(Unusable::OutOfRange { max: 100 }));
        assert_eq!(word(0xFAFF, 0xFFFF), Ok(0xFAFF));
        assert_eq!(
            word(0xFB00, 0xFFFF),
            Err(Unusable::OutOfRange { max: 0xFAFF })
        );
        assert_eq!(word(0xFE12, 0xFAFF), Err(Unusable::Error));
        assert_eq!(word(0xFF00, 0xFAFF), Err(Unusable::NotAvailable));
        assert_eq!(state(0b00), Ok(false));
        assert_eq!(state(0b01), Ok(true));
        assert_eq!(state(0b10), Err(Unusable::Error));
        assert_eq!(state(0b11), Err(Unusable::NotAvailable));
        assert_eq!(permille(1000), Ok(1000));
        assert_eq!(permille(1001), Err(Unusable::OutOfRange { max: 1000 }));
        assert_eq!(permille(1022), Err(Unusable::Error));
        assert_eq!(permille(1023), Err(Unusable::NotAvailable));
    }
}
