//! PLY point clouds (Stanford polygon format): the vertices read from ASCII and binary
//! little-endian files with any scalar properties, written as ASCII; [`write_header`] for
//! writers of their own vertex properties (the 5D map, the occlusion map).

use crate::{Cloud, CloudError, FilePoint};
use std::io::Write;

/// Writes an ASCII PLY with x y z intensity.
pub fn write_ply(out: &mut impl Write, pts: &[FilePoint]) -> std::io::Result<()> {
    write_header(
        out,
        &[],
        pts.len(),
        &[
            ("float", "x"),
            ("float", "y"),
            ("float", "z"),
            ("float", "intensity"),
        ],
    )?;
    for p in pts {
        writeln!(out, "{:.3} {:.3} {:.3} {}", p[0], p[1], p[2], p[3])?;
    }
    Ok(())
}

/// Writes an ASCII PLY header for `vertices` vertices with the scalar `properties`
/// (`(type, name)`, e.g. `("float", "x")`) and optional comment lines; the rows follow,
/// one per vertex, values separated by spaces in the properties' order.
pub fn write_header(
    out: &mut impl Write,
    comments: &[&str],
    vertices: usize,
    properties: &[(&str, &str)],
) -> std::io::Result<()> {
    writeln!(out, "ply\nformat ascii 1.0")?;
    for c in comments {
        writeln!(out, "comment {c}")?;
    }
    writeln!(out, "element vertex {vertices}")?;
    for (ty, name) in properties {
        writeln!(out, "property {ty} {name}")?;
    }
    writeln!(out, "end_header")
}

/// Reads the vertices of a PLY file (ASCII or binary little endian; scalar properties of any
/// PLY type; `x y z` required, `intensity` optional). Vertices must be the first element of a
/// binary file (a list property before them cannot be skipped without reading it); other
/// elements after the vertices (faces) are ignored.
///
/// Points with a NaN or an infinity (a double beyond the `f32` range becomes one) are dropped and
/// counted.
pub fn read_ply(bytes: &[u8]) -> Result<Cloud, CloudError> {
    let head_err = |offset: usize, what: &str| CloudError::Header {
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
    let present = bytes.len().saturating_sub(off);
    let mut out = Cloud::default();
    if binary {
        if before_vertex {
            return Err(head_err(
                0,
                "vertices must be the first element of a binary PLY",
            ));
        }
        let stride: usize = sizes.iter().sum();
        // the count is checked against the bytes present before anything is allocated
        if n.checked_mul(stride).is_none_or(|need| need > present) {
            return Err(CloudError::Data {
                offset: off,
                what: format!("element vertex {n} × {stride} bytes expected, {present} present"),
            });
        }
        out.points.reserve_exact(n);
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
                return Err(CloudError::Data {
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
        // a vertex takes at least two bytes a property ("0 0 0\n")
        out.points
            .reserve(n.min(present / (2 * props.len()).max(1)));
        for k in 0..n {
            let Some((at, l)) = line_at(&mut off) else {
                return Err(CloudError::Data {
                    offset: off,
                    what: format!("vertex {k} of {n}: the file ends before it"),
                });
            };
            let v: Vec<&str> = l.split_whitespace().collect();
            let get = |j: usize| -> Result<f32, CloudError> {
                v.get(j)
                    .and_then(|x| x.parse::<f32>().ok())
                    .ok_or_else(|| CloudError::Data {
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
        assert!(buf.starts_with(b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty float intensity\nend_header\n1.000 2.000 3.000 4\n"));
        assert_eq!(read_ply(&buf).expect("read").points, pts);
        // binary little endian, a double x, an extra uchar, faces after (ignored)
        let mut b = b"ply\nformat binary_little_endian 1.0\ncomment t\nelement vertex 2\nproperty double x\nproperty float y\nproperty float z\nproperty uchar red\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
        for p in &pts {
            b.extend(f64::from(p[0]).to_le_bytes());
            b.extend(p[1].to_le_bytes());
            b.extend(p[2].to_le_bytes());
            b.push(7);
        }
        let got = read_ply(&b).expect("binary").points;
        assert_eq!(got, vec![[1.0, 2.0, 3.0, 0.0], [-1.5, 0.0, 2.25, 0.0]]);
        // truncated: refused before reading (the count does not fit the bytes)
        let cut = &b[..b.len() - 3];
        assert!(
            matches!(read_ply(cut), Err(CloudError::Data { .. })),
            "{:?}",
            read_ply(cut)
        );
        assert!(matches!(
            read_ply(b"plx\n"),
            Err(CloudError::Header { offset: 0, .. })
        ));
        assert!(read_ply(
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n"
        )
        .is_err());
    }

    /// A header claiming billions of vertices is refused from the bytes present, before any
    /// allocation (a 4e9-vertex reservation was 800 MB; 2^64 − 1 overflowed the size).
    #[test]
    fn huge_vertex_counts_are_refused_without_allocating() {
        for n in ["4000000000", "18446744073709551615", "1152921504606846976"] {
            for fmt in ["binary_little_endian", "ascii"] {
                let head = format!("ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n");
                let r = read_ply(head.as_bytes());
                assert!(
                    matches!(r, Err(CloudError::Data { .. })),
                    "{fmt} {n}: {r:?}"
                );
            }
        }
    }

    /// NaN and infinite vertices were accepted: dropped and counted now, in ASCII and in binary
    /// (where a double beyond the `f32` range is an infinity once read).
    #[test]
    fn vertices_that_are_not_finite_are_dropped_and_counted() {
        let ascii = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\nnan 1 1\n1 -inf 1\n";
        let c = read_ply(ascii).expect("read");
        assert_eq!(
            (c.points, c.not_finite_dropped),
            (vec![[1.0, 2.0, 3.0, 0.0]], 2)
        );
        let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\nend_header\n".to_vec();
        for v in [[1.0, 2.0, 3.0], [1e300, 0.0, 0.0], [f64::NAN, 0.0, 0.0]] {
            for x in v {
                b.extend(f64::to_le_bytes(x));
            }
        }
        let c = read_ply(&b).expect("read");
        assert_eq!(
            (c.points, c.not_finite_dropped),
            (vec![[1.0, 2.0, 3.0, 0.0]], 2)
        );
    }

    #[test]
    fn a_header_of_own_properties() {
        let mut b = Vec::new();
        write_header(
            &mut b,
            &["made here"],
            3,
            &[("float", "x"), ("uchar", "class")],
        )
        .expect("write");
        assert_eq!(
            String::from_utf8_lossy(&b),
            "ply\nformat ascii 1.0\ncomment made here\nelement vertex 3\nproperty float x\nproperty uchar class\nend_header\n"
        );
    }
}
