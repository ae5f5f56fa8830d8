//! The safety header of the J1939 profile's safety-relevant groups (after SAE J1939-76's idea:
//! a sequence counter and a CRC that covers the group's identity as well as its data, so that a
//! frame repeated, lost, corrupted, or sent under another PGN or from another address is
//! caught by the receiver). It sits inside the frame: byte 0 is a CRC-8/SAE-J1850 (the same
//! catalogued CRC as the native profile's) over the PGN (three bytes, little-endian), the
//! source address and data bytes 1..8; each group puts its counter in byte 1.

use super::J1939DecodeError;
use crc::{Crc, CRC_8_SAE_J1850};

static CRC8: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);

/// The CRC of a frame of group `pgn` from `source` with `data` (byte 0 not covered).
pub fn crc(pgn: u32, source: u8, data: &[u8; 8]) -> u8 {
    let [p0, p1, p2, _] = pgn.to_le_bytes();
    let mut d = CRC8.digest();
    d.update(&[p0, p1, p2, source]);
    d.update(data.get(1..).unwrap_or(&[]));
    d.finalize()
}

/// `data` with its CRC in byte 0.
pub fn seal(pgn: u32, source: u8, mut data: [u8; 8]) -> [u8; 8] {
    data[0] = crc(pgn, source, &data);
    data
}

/// Checks byte 0 against the CRC.
pub fn check(pgn: u32, source: u8, data: &[u8; 8]) -> Result<(), J1939DecodeError> {
    let computed = crc(pgn, source, data);
    if computed == data[0] {
        Ok(())
    } else {
        Err(J1939DecodeError::Crc {
            pgn,
            sender: source,
            stored: data[0],
            computed,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crc_covers_pgn_source_and_data() {
        let data = seal(0xEF00, 0xA0, [0, 1, 2, 3, 4, 5, 6, 7]);
        assert_eq!(check(0xEF00, 0xA0, &data), Ok(()));
        // by hand: CRC-8/SAE-J1850 of 00 EF 00 A0 01 02 03 04 05 06 07, from the catalogue's
        // definition (poly 0x1D, init 0xFF, xor-out 0xFF, no reflection)
        let mut c = 0xFFu8;
        for b in [0x00u8, 0xEF, 0x00, 0xA0, 1, 2, 3, 4, 5, 6, 7] {
            c ^= b;
            for _ in 0..8 {
                c = if c & 0x80 != 0 {
                    (c << 1) ^ 0x1D
                } else {
                    c << 1
                };
            }
        }
        assert_eq!(data[0], c ^ 0xFF);
        assert!(check(0xEF00, 0xA1, &data).is_err(), "another source");
        assert!(check(0xFF10, 0xA0, &data).is_err(), "another PGN");
        for byte in 0..8 {
            let mut bad = data;
            bad[byte] ^= 0x10;
            assert!(check(0xEF00, 0xA0, &bad).is_err(), "byte {byte}");
        }
    }
}
