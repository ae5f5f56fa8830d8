//! Point-cloud files: PCD v0.7 (ASCII and binary; fields `x y z` and optionally `intensity`,
//! F4) read and written, PLY read (ASCII and binary little endian, vertices) and written
//! (ASCII), CSV written. A corrupt header is refused with the byte offset of the offending
//! line; the data section must hold exactly the points the header announces.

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

/// Writes CSV with a header row: `x,y,z,intensity`.
pub fn write_csv(out: &mut impl Write, pts: &[FilePoint]) -> std::io::Result<()> {
    writeln!(out, "x,y,z,intensity")?;
    for p in pts {
        writeln!(out, "{},{},{},{}", p[0], p[1], p[2], p[3])?;
    }
    Ok(())
}

/// Reads the vertices of a PLY file (ASCII or binary little endian; scalar properties of any
/// PLY type; `x y z` required, `intensity` optional). Vertices must be the first element of a
/// binary file (a list property before them cannot be skipped without reading it); other
/// elements after the vertices (faces) are ignored.
pub fn read_ply(bytes: &[u8]) -> Result<Vec<FilePoint>, PcdError> {
    let head_err = |offset: usize, what: &str| PcdError::Header {
        offset,
        what: what.to_string(),
    };
    let mut off = 0usize;
    let line_at = |off: &mut usize| -> Option<(usize, String)> {
        let rest = bytes.get(*off..)?;
        let end = rest.iter().position(|b| *b == b'\n')?;
        let start = *off;
        *off += end + 1;
        Some((
            start,
            String::from_utf8_lossy(&rest[..end]).trim().to_string(),
        ))
    };
    match line_at(&mut off) {
        Some((_, l)) if l == "ply" => {}
        _ => return Err(head_err(0, "not a PLY file (first line must be `ply`)")),
    }
    let mut binary = None;
    let mut vertices: Option<usize> = None;
    let mut in_vertex = false;
    let mut before_vertex = false;
    // (name, type) of the vertex properties, in order
    let mut props: Vec<(String, String)> = Vec::new();
    loop {
        let Some((at, l)) = line_at(&mut off) else {
            return Err(head_err(off, "header ends without `end_header`"));
        };
        let f: Vec<&str> = l.split_whitespace().collect();
        match f.as_slice() {
            ["end_header"] => break,
            ["format", "ascii", _] => binary = Some(false),
            ["format", "binary_little_endian", _] => binary = Some(true),
            ["format", other, ..] => {
                return Err(head_err(
                    at,
                    &format!("format {other} is not supported (ascii, binary_little_endian)"),
                ))
            }
            ["comment", ..] | ["obj_info", ..] => {}
            ["element", "vertex", n] => {
                vertices = Some(
                    n.parse()
                        .map_err(|_| head_err(at, "element vertex: not a count"))?,
                );
                in_vertex = true;
            }
            ["element", _, _] => {
                if vertices.is_none() {
                    before_vertex = true;
                }
                in_vertex = false;
            }
            ["property", "list", ..] if in_vertex => {
                return Err(head_err(at, "a list property on vertices is not supported"))
            }
            ["property", ty, name] if in_vertex => props.push((name.to_string(), ty.to_string())),
            ["property", ..] => {}
            _ => return Err(head_err(at, &format!("unexpected header line `{l}`"))),
        }
    }
    let binary = binary.ok_or_else(|| head_err(0, "no `format` line"))?;
    let n = vertices.ok_or_else(|| head_err(0, "no `element vertex`"))?;
    let pos = |name: &str| props.iter().position(|(p, _)| p == name);
    let (Some(ix), Some(iy), Some(iz)) = (pos("x"), pos("y"), pos("z")) else {
        return Err(head_err(0, "vertex needs properties x, y and z"));
    };
    let ii = pos("intensity");
    let size = |ty: &str| match ty {
        "char" | "uchar" | "int8" | "uint8" => Some(1),
        "short" | "ushort" | "int16" | "uint16" => Some(2),
        "int" | "uint" | "float" | "int32" | "uint32" | "float32" => Some(4),
        "double" | "float64" => Some(8),
        _ => None,
    };
    let mut sizes = Vec::with_capacity(props.len());
    for (name, ty) in &props {
        sizes.push(
            size(ty).ok_or_else(|| head_err(0, &format!("property {name}: unknown type {ty}")))?,
        );
    }
    let mut out = Vec::with_capacity(n.min(50_000_000));
    if binary {
        if before_vertex {
            return Err(head_err(
                0,
                "vertices must be the first element of a binary PLY",
            ));
        }
        let stride: usize = sizes.iter().sum();
        let value = |b: &[u8], ty: &str| -> f64 {
            let a = |k: usize| b.get(..k).unwrap_or(&[]);
            match ty {
                "char" | "int8" => a(1).first().map_or(0.0, |v| f64::from(*v as i8)),
                "uchar" | "uint8" => a(1).first().map_or(0.0, |v| f64::from(*v)),
                "short" | "int16" => a(2)
                    .try_into()
                    .map_or(0.0, |v| f64::from(i16::from_le_bytes(v))),
                "ushort" | "uint16" => a(2)
                    .try_into()
                    .map_or(0.0, |v| f64::from(u16::from_le_bytes(v))),
                "int" | "int32" => a(4)
                    .try_into()
                    .map_or(0.0, |v| f64::from(i32::from_le_bytes(v))),
                "uint" | "uint32" => a(4)
                    .try_into()
                    .map_or(0.0, |v| f64::from(u32::from_le_bytes(v))),
                "float" | "float32" => a(4)
                    .try_into()
                    .map_or(0.0, |v| f64::from(f32::from_le_bytes(v))),
                _ => a(8).try_into().map_or(0.0, f64::from_le_bytes),
            }
        };
        for k in 0..n {
            let start = off + k * stride;
            let Some(rec) = bytes.get(start..start + stride) else {
                return Err(PcdError::Data {
                    offset: start,
                    what: format!("vertex {k} of {n}: the file ends inside it"),
                });
            };
            let mut fields = [0.0f64; 4];
            let mut at = 0;
            for (j, ((_, ty), sz)) in props.iter().zip(&sizes).enumerate() {
                let v = value(rec.get(at..).unwrap_or(&[]), ty);
                for (slot, idx) in [(0, Some(ix)), (1, Some(iy)), (2, Some(iz)), (3, ii)] {
                    if idx == Some(j) {
                        fields[slot] = v;
                    }
                }
                at += sz;
            }
            out.push(fields.map(|v| v as f32));
        }
    } else {
        for k in 0..n {
            let Some((at, l)) = line_at(&mut off) else {
                return Err(PcdError::Data {
                    offset: off,
                    what: format!("vertex {k} of {n}: the file ends before it"),
                });
            };
            let v: Vec<&str> = l.split_whitespace().collect();
            let get = |j: usize| -> Result<f32, PcdError> {
                v.get(j)
                    .and_then(|x| x.parse::<f32>().ok())
                    .ok_or_else(|| PcdError::Data {
                        offset: at,
                        what: format!("vertex {k}: field {} is missing or not a number", j + 1),
                    })
            };
            out.push([
                get(ix)?,
                get(iy)?,
                get(iz)?,
                ii.map(get).transpose()?.unwrap_or(0.0),
            ]);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ply_reads_what_write_ply_writes_and_binary_too() {
        let pts = vec![[1.0, 2.0, 3.0, 4.0], [-1.5, 0.0, 2.25, 100.0]];
        let mut buf = Vec::new();
        write_ply(&mut buf, &pts).expect("write");
        assert_eq!(read_ply(&buf).expect("read"), pts);
        // binary little endian, a double x, an extra uchar, faces after (ignored)
        let mut b = b"ply\nformat binary_little_endian 1.0\ncomment t\nelement vertex 2\nproperty double x\nproperty float y\nproperty float z\nproperty uchar red\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
        for p in &pts {
            b.extend(f64::from(p[0]).to_le_bytes());
            b.extend(p[1].to_le_bytes());
            b.extend(p[2].to_le_bytes());
            b.push(7);
        }
        let got = read_ply(&b).expect("binary");
        assert_eq!(got, vec![[1.0, 2.0, 3.0, 0.0], [-1.5, 0.0, 2.25, 0.0]]);
        // truncated: the byte offset of the vertex that is cut
        let cut = &b[..b.len() - 3];
        assert!(
            matches!(read_ply(cut), Err(PcdError::Data { .. })),
            "{:?}",
            read_ply(cut)
        );
        assert!(matches!(
            read_ply(b"plx\n"),
            Err(PcdError::Header { offset: 0, .. })
        ));
        assert!(read_ply(
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n"
        )
        .is_err());
        let mut csv = Vec::new();
        write_csv(&mut csv, &pts).expect("csv");
        assert!(String::from_utf8_lossy(&csv).starts_with("x,y,z,intensity\n1,2,3,4\n"));
    }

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
