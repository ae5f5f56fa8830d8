//! CAN logs in the `candump -L` line format of can-utils (also read by python-can and
//! cantools): `(seconds.microseconds) INTERFACE ID#DATA`, the id in hex (three digits for a
//! standard 11-bit id, eight for an extended 29-bit one, as J1939 uses), the data as two hex
//! digits a byte (classic CAN: 0-8 bytes).

/// One line of a log.
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    /// The time stamp, s (Unix time as candump writes it).
    pub t_s: f64,
    /// The interface name.
    pub iface: String,
    /// The frame id (11 or 29 bits).
    pub id: u32,
    /// Whether the id is an extended (29-bit) one: written with eight hex digits.
    pub extended: bool,
    /// The data bytes (0-8).
    pub data: Vec<u8>,
}

/// A line that is not a candump `-L` line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("not a candump -L line ({what}): `{line}`")]
pub struct ParseError {
    /// What is wrong.
    pub what: &'static str,
    /// The line.
    pub line: String,
}

/// The line of a frame with `id` (extended: a 29-bit id) and `data` seen at `unix_us` on
/// `iface`.
pub fn format_line(unix_us: u128, iface: &str, id: u32, extended: bool, data: &[u8]) -> String {
    let (secs, micros) = (unix_us / 1_000_000, unix_us % 1_000_000);
    let mut s = if extended {
        format!("({secs}.{micros:06}) {iface} {:08X}#", id & 0x1FFF_FFFF)
    } else {
        format!("({secs}.{micros:06}) {iface} {:03X}#", id & 0x7FF)
    };
    for b in data {
        s.push_str(&format!("{b:02X}"));
    }
    s
}

/// Parses one line.
pub fn parse_line(line: &str) -> Result<Line, ParseError> {
    let bad = |what| ParseError {
        what,
        line: line.into(),
    };
    let mut it = line.split_whitespace();
    let t_s = it
        .next()
        .filter(|t| t.starts_with('(') && t.ends_with(')'))
        .and_then(|t| t.trim_start_matches('(').trim_end_matches(')').parse().ok())
        .ok_or_else(|| bad("no (seconds.microseconds) time stamp"))?;
    let iface = it.next().ok_or_else(|| bad("no interface"))?.to_string();
    let (id, hex) = it
        .next()
        .and_then(|f| f.split_once('#'))
        .ok_or_else(|| bad("no ID#DATA field"))?;
    let extended = id.len() == 8;
    let id_value = u32::from_str_radix(id, 16).map_err(|_| bad("the id is not hex"))?;
    let fits = match id.len() {
        3 => id_value <= 0x7FF,
        8 => id_value <= 0x1FFF_FFFF,
        _ => false,
    };
    if !fits {
        return Err(bad(
            "the id is not an 11-bit id of 3 hex digits or a 29-bit id of 8",
        ));
    }
    if hex.len() % 2 != 0 || hex.len() > 16 {
        return Err(bad("the data is not 0-8 bytes of two hex digits"));
    }
    let data = (0..hex.len() / 2)
        .map(|k| {
            hex.get(2 * k..2 * k + 2)
                .and_then(|b| u8::from_str_radix(b, 16).ok())
        })
        .collect::<Option<Vec<u8>>>()
        .ok_or_else(|| bad("the data is not hex"))?;
    Ok(Line {
        t_s,
        iface,
        id: id_value,
        extended,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_as_candump_writes_them_round_trip() {
        let l = format_line(
            1_700_000_000_123_456,
            "vcan0",
            0x080,
            false,
            &[1, 2, 3, 4, 5, 6, 7, 0xAB],
        );
        // the form of `candump -L vcan0` (can-utils)
        assert_eq!(l, "(1700000000.123456) vcan0 080#01020304050607AB");
        let p = parse_line(&l).expect("parse");
        assert!((p.t_s - 1_700_000_000.123_456).abs() < 1e-6);
        assert_eq!((p.iface.as_str(), p.id), ("vcan0", 0x080));
        assert_eq!(p.data, [1, 2, 3, 4, 5, 6, 7, 0xAB]);
        assert!(!p.extended);
        assert_eq!(
            parse_line("(1.000000) can0 123#").expect("empty").data,
            Vec::<u8>::new()
        );
        // a J1939 address claim as `candump -L` prints an extended frame (can-utils' lib.c:
        // eight hex digits)
        let l = format_line(2_000_000, "vcan0", 0x18EE_FF80, true, &[1, 0, 0xA0, 0x3C]);
        assert_eq!(l, "(2.000000) vcan0 18EEFF80#0100A03C");
        let p = parse_line(&l).expect("parse");
        assert_eq!((p.id, p.extended), (0x18EE_FF80, true));
    }

    #[test]
    fn malformed_lines_say_what_is_wrong() {
        for (l, what) in [
            ("", "no (seconds.microseconds) time stamp"),
            ("1.0 can0 080#00", "no (seconds.microseconds) time stamp"),
            ("(1.0)", "no interface"),
            ("(1.0) can0 08000", "no ID#DATA field"),
            ("(1.0) can0 0x8#00", "the id is not hex"),
            (
                "(1.0) can0 0800#00",
                "the id is not an 11-bit id of 3 hex digits or a 29-bit id of 8",
            ),
            (
                "(1.0) can0 800#00",
                "the id is not an 11-bit id of 3 hex digits or a 29-bit id of 8",
            ),
            (
                "(1.0) can0 20000000#00",
                "the id is not an 11-bit id of 3 hex digits or a 29-bit id of 8",
            ),
            (
                "(1.0) can0 080#0",
                "the data is not 0-8 bytes of two hex digits",
            ),
            (
                "(1.0) can0 080#000102030405060708",
                "the data is not 0-8 bytes of two hex digits",
            ),
            ("(1.0) can0 080#zz", "the data is not hex"),
        ] {
            assert_eq!(parse_line(l).map_err(|e| e.what), Err(what), "{l}");
        }
    }
}
