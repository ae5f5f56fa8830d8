//! PCD v0.7 point clouds (the Point Cloud Library's format): ASCII and binary, fields
//! `x y z` and optionally `intensity`, F4. A corrupt header is refused with the byte offset of
//! the offending line; the data section must hold exactly the points the header announces.

use crate::{Cloud, CloudError, FilePoint};
use std::io::Write;

/// Reads a PCD file (ASCII or binary, F4 fields, x y z required, intensity optional); points
/// with a NaN or an infinity are dropped and counted.
pub fn read_pcd(bytes: &[u8]) -> Result<Cloud, CloudError> {
    let mut off = 0usize;
    let mut fields: Vec<String> = Vec::new();
    let mut sizes: Vec<usize> = Vec::new();
    let mut types: Vec<String> = Vec::new();
    let mut points: Option<usize> = None;
    let mut data_kind: Option<String> = None;
    while data_kind.is_none() {
        let rest = bytes.get(off..).unwrap_or(&[]);
        let Some(nl) = rest.iter().position(|&b| b == b'\n') else {
            return Err(CloudError::Header {
                offset: off,
                what: "header ends before DATA".into(),
            });
        };
        let line = std::str::from_utf8(&rest[..nl])
            .map_err(|_| CloudError::Header {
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
        let bad = |what: &str| CloudError::Header {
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
                return Err(CloudError::Header {
                    offset: here,
                    what: format!("unknown header line `{other}`"),
                })
            }
        }
    }
    let hdr_err = |what: String| CloudError::Header { offset: off, what };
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
    let present = bytes.len().saturating_sub(off);
    let mut out = Cloud::default();
    match data_kind.as_deref() {
        Some("binary") => {
            // the count is checked against the bytes present before anything is allocated
            let need = n.checked_mul(stride * 4);
            let data = need
                .and_then(|need| bytes.get(off..off.checked_add(need)?))
                .ok_or_else(|| CloudError::Data {
                    offset: off,
                    what: format!(
                        "POINTS {n} × {stride} fields × 4 bytes of binary data expected, {present} present"
                    ),
                })?;
            out.points.reserve_exact(n);
            for k in 0..n {
                let v = |f: usize| {
                    let b = 4 * (k * stride + f);
                    f32::from_le_bytes([data[b], data[b + 1], data[b + 2], data[b + 3]])
                };
                out.push([v(ix), v(iy), v(iz), ii.map_or(0.0, v)]);
            }
        }
        Some("ascii") => {
            // a point takes at least two bytes a field ("0 0 0\n"): never more room than that
            out.points.reserve(n.min(present / (2 * stride).max(1)));
            let text = std::str::from_utf8(&bytes[off..]).map_err(|_| CloudError::Data {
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
                    .map_err(|_| CloudError::Data {
                        offset: here,
                        what: format!("`{line}` does not parse"),
                    })?;
                if vals.len() != stride {
                    return Err(CloudError::Data {
                        offset: here,
                        what: format!("{} values, {stride} expected", vals.len()),
                    });
                }
                out.push([vals[ix], vals[iy], vals[iz], ii.map_or(0.0, |i| vals[i])]);
            }
            if out.read() != n {
                return Err(CloudError::Data {
                    offset: pos.min(bytes.len()),
                    what: format!("{} points, POINTS says {n}", out.read()),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_round_trip() {
        let pts = vec![[1.0, 2.0, 3.0, 4.0], [-1.5, 0.0, 2.25, 100.0]];
        let mut buf = Vec::new();
        write_pcd(&mut buf, &pts).expect("write");
        assert_eq!(read_pcd(&buf).expect("read").points, pts);
    }

    #[test]
    fn ascii_and_errors() {
        let ok = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n";
        assert_eq!(
            read_pcd(ok).expect("read").points,
            vec![[1.0, 2.0, 3.0, 0.0], [4.0, 5.0, 6.0, 0.0]]
        );
        let bad = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 x\n";
        assert_eq!(
            read_pcd(bad),
            Err(CloudError::Header {
                offset: 25,
                what: "SIZE: not a number".into()
            })
        );
        let short = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 3\nDATA binary\n\0\0\0\0";
        assert!(
            matches!(read_pcd(short), Err(CloudError::Data { offset: 80, .. })),
            "{:?}",
            read_pcd(short)
        );
        let unknown = b"VERSION 0.7\nFOO 1\n";
        assert!(matches!(
            read_pcd(unknown),
            Err(CloudError::Header { offset: 12, .. })
        ));
    }

    /// POINTS of 1e12, 2^59 or 2^64 − 1 is refused from the bytes present, before any
    /// allocation (they aborted or panicked on allocation when the count was trusted).
    #[test]
    fn huge_point_counts_are_refused_without_allocating() {
        for n in [
            "1000000000000",
            "576460752303423488",
            "18446744073709551615",
        ] {
            for kind in ["binary", "ascii"] {
                let f = format!("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS {n}\nDATA {kind}\n1 2 3\n");
                let r = read_pcd(f.as_bytes());
                assert!(
                    matches!(r, Err(CloudError::Data { .. })),
                    "{kind} {n}: {r:?}"
                );
            }
        }
    }

    /// NaN and infinite points (ASCII `nan`/`inf`, binary NaN bits) were passed on: now dropped
    /// and counted, the finite ones kept in order.
    #[test]
    fn points_that_are_not_finite_are_dropped_and_counted() {
        let ascii = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 4\nDATA ascii\n1 2 3\nnan 0 0\n0 inf 0\n4 5 6\n";
        let c = read_pcd(ascii).expect("read");
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0, 0.0], [4.0, 5.0, 6.0, 0.0]]);
        assert_eq!(c.not_finite_dropped, 2);
        let pts = vec![
            [1.0, 2.0, 3.0, 4.0],
            [f32::NAN, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0, f32::NEG_INFINITY],
        ];
        let mut buf = Vec::new();
        write_pcd(&mut buf, &pts).expect("write");
        let c = read_pcd(&buf).expect("read");
        assert_eq!((c.points, c.not_finite_dropped), (vec![pts[0]], 2));
    }
}
