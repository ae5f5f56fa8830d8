//! Point-cloud files: PCD v0.7 (ASCII and binary; fields `x y z` and optionally `intensity`,
//! F4) read and written, and PLY (ASCII) written. A corrupt PCD header is refused with the byte
//! offset of the offending line; the data section must hold exactly `POINTS` points.

use std::io::Write;

/// One point of a file: x, y, z, intensity.
pub type FilePoint = [f32; 4];

/// A refused PCD.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PcdError {
    /// A header line is missing, out of order or malformed.
    #[error("PCD header at byte {offset}: {what}")]
    Header {
        /// Byte offset of the line.
        offset: usize,
        /// What is wrong.
        what: String,
    },
    /// The data section is shorter than POINTS says, or a value does not parse.
    #[error("PCD data at byte {offset}: {what}")]
    Data {
        /// Byte offset.
        offset: usize,
        /// What is wrong.
        what: String,
    },
}

/// Reads a PCD file (ASCII or binary, F4 fields, x y z required, intensity optional).
pub fn read_pcd(bytes: &[u8]) -> Result<Vec<FilePoint>, PcdError> {
    let mut off = 0usize;
    let mut fields: Vec<String> = Vec::new();
    let mut sizes: Vec<usize> = Vec::new();
    let mut types: Vec<String> = Vec::new();
    let mut points: Option<usize> = None;
    let mut data_kind: Option<String> = None;
    while data_kind.is_none() {
        let rest = bytes.get(off..).unwrap_or(&[]);
        let Some(nl) = rest.iter().position(|&b| b == b'\n') else {
            return Err(PcdError::Header {
                offset: off,
                what: "header ends before DATA".into(),
            });
        };
        let line = std::str::from_utf8(&rest[..nl])
            .map_err(|_| PcdError::Header {
                offset: off,
                what: "not text".into(),
            })?
            .trim();
        let here = off;
        off += nl + 1;
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut it = line.split_whitespace();
        let key = it.next().unwrap_or("");
        let vals: Vec<&str> = it.collect();
        let bad = |what: &str| PcdError::Header {
            offset: here,
            what: format!("{key}: {what}"),
        };
        match key {
            "VERSION" | "VIEWPOINT" | "WIDTH" | "HEIGHT" => {}
            "FIELDS" => fields = vals.iter().map(|s| s.to_string()).collect(),
            "SIZE" => {
                sizes = vals
                    .iter()
                    .map(|s| s.parse().map_err(|_| bad("not a number")))
                    .collect::<Result<_, _>>()?
            }
            "TYPE" => types = vals.iter().map(|s| s.to_string()).collect(),
            "COUNT" => {
                if vals.iter().any(|v| *v != "1") {
                    return Err(bad("only COUNT 1 fields are supported"));
                }
            }
            "POINTS" => {
                points = Some(
                    vals.first()
                        .and_then(|v| v.parse().ok())
                        .ok_or_else(|| bad("not a number"))?,
                )
            }
            "DATA" => data_kind = Some(vals.first().unwrap_or(&"").to_string()),
            other => {
                return Err(PcdError::Header {
                    offset: here,
                    what: format!("unknown header line `{other}`"),
                })
            }
        }
    }
    let hdr_err = |what: String| PcdError::Header { offset: off, what };
    if fields.is_empty() || fields.len() != sizes.len() || fields.len() != types.len() {
        return Err(hdr_err(
            "FIELDS, SIZE and TYPE must be present and of equal length".into(),
        ));
    }
    if sizes.iter().zip(&types).any(|(s, t)| *s != 4 || t != "F") {
        return Err(hdr_err("only F4 fields are supported".into()));
    }
    let col = |name: &str| fields.iter().position(|f| f == name);
    let (Some(ix), Some(iy), Some(iz)) = (col("x"), col("y"), col("z")) else {
        return Err(hdr_err("fields x, y and z are required".into()));
    };
    let ii = col("intensity");
    let n = points.ok_or_else(|| hdr_err("POINTS missing".into()))?;
    let stride = fields.len();
    let mut out = Vec::with_capacity(n);
    match data_kind.as_deref() {
        Some("binary") => {
            let need = n * stride * 4;
            let data = bytes.get(off..off + need).ok_or_else(|| PcdError::Data {
                offset: off,
                what: format!(
                    "{need} bytes of binary data expected, {} present",
                    bytes.len().saturating_sub(off)
                ),
            })?;
            for k in 0..n {
                let v = |f: usize| {
                    let b = 4 * (k * stride + f);
                    f32::from_le_bytes([data[b], data[b + 1], data[b + 2], data[b + 3]])
                };
                out.push([v(ix), v(iy), v(iz), ii.map_or(0.0, v)]);
            }
        }
        Some("ascii") => {
            let text = std::str::from_utf8(&bytes[off..]).map_err(|_| PcdError::Data {
                offset: off,
                what: "not text".into(),
            })?;
            let mut pos = off;
            for line in text.lines() {
                let here = pos;
                pos += line.len() + 1;
                if line.trim().is_empty() {
                    continue;
                }
                let vals: Vec<f32> = line
                    .split_whitespace()
                    .map(|s| s.parse::<f32>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| PcdError::Data {
                        offset: here,
                        what: format!("`{line}` does not parse"),
                    })?;
                if vals.len() != stride {
                    return Err(PcdError::Data {
                        offset: here,
                        what: format!("{} values, {stride} expected", vals.len()),
                    });
                }
                out.push([vals[ix], vals[iy], vals[iz], ii.map_or(0.0, |i| vals[i])]);
            }
            if out.len() != n {
                return Err(PcdError::Data {
                    offset: pos.min(bytes.len()),
                    what: format!("{} points, POINTS says {n}", out.len()),
                });
            }
        }
        other => {
            return Err(hdr_err(format!(
                "DATA {:?} is not supported (ascii or binary)",
                other.unwrap_or("")
            )))
        }
    }
    Ok(out)
}

/// Writes a binary PCD with fields x y z intensity.
pub fn write_pcd(out: &mut impl Write, pts: &[FilePoint]) -> std::io::Result<()> {
    write!(
        out,
        "# .PCD v0.7 - excavator-stack\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n",
        n = pts.len()
    )?;
    for p in pts {
        for v in p {
            out.write_all(&v.to_le_bytes())?;
        }
    }
    Ok(())
}

/// Writes an ASCII PLY with x y z intensity.
pub fn write_ply(out: &mut impl Write, pts: &[FilePoint]) -> std::io::Result<()> {
    write!(out, "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty float intensity\nend_header\n", pts.len())?;
    for p in pts {
        writeln!(out, "{:.3} {:.3} {:.3} {}", p[0], p[1], p[2], p[3])?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_round_trip() {
        let pts = vec![[1.0, 2.0, 3.0, 4.0], [-1.5, 0.0, 2.25, 100.0]];
        let mut buf = Vec::new();
        write_pcd(&mut buf, &pts).expect("write");
        assert_eq!(read_pcd(&buf).expect("read"), pts);
    }

    #[test]
    fn ascii_and_errors() {
        let ok = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n";
        assert_eq!(
            read_pcd(ok).expect("read"),
            vec![[1.0, 2.0, 3.0, 0.0], [4.0, 5.0, 6.0, 0.0]]
        );
        let bad = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 x\n";
        assert_eq!(
            read_pcd(bad),
            Err(PcdError::Header {
                offset: 25,
                what: "SIZE: not a number".into()
            })
        );
        let short = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 3\nDATA binary\n\0\0\0\0";
        assert!(
            matches!(read_pcd(short), Err(PcdError::Data { offset: 80, .. })),
            "{:?}",
            read_pcd(short)
        );
        let unknown = b"VERSION 0.7\nFOO 1\n";
        assert!(matches!(
            read_pcd(unknown),
            Err(PcdError::Header { offset: 12, .. })
        ));
    }
}
