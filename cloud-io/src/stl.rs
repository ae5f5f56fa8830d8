//! STL meshes (ASCII and binary) as triangles of vertex positions, through `stl_io`, with the
//! binary triangle count checked against the file's length first.

use std::io::Write;

/// A triangle: three vertex positions.
pub type Triangle = [[f32; 3]; 3];

/// A refused STL file.
#[derive(Debug, thiserror::Error)]
pub enum StlError {
    /// A binary STL whose triangle count does not match its length.
    #[error(
        "binary STL: the header announces {triangles} triangles ({expected} bytes), the file has {len} bytes"
    )]
    Count {
        /// Triangles announced.
        triangles: u32,
        /// The length that count needs, bytes.
        expected: u64,
        /// The file's length, bytes.
        len: usize,
    },
    /// A vertex with a NaN or an infinity (a mesh is a model: one bad vertex spoils its volume).
    #[error("triangle {triangle}: a vertex coordinate is not finite ({value}); fix the mesh in its CAD tool")]
    NotFinite {
        /// Index of the triangle, from 0.
        triangle: usize,
        /// The value.
        value: f32,
    },
    /// Not readable as ASCII or binary STL.
    #[error("not a readable STL file (ASCII or binary): {0}")]
    Parse(#[from] std::io::Error),
}

/// The triangles of an STL file. A file is binary when its length is exactly the 84 + 50·n
/// bytes its count announces; otherwise it must be ASCII (begin with `solid`), and a file that
/// is neither is refused with the count and the length.
pub fn read(bytes: &[u8]) -> Result<Vec<Triangle>, StlError> {
    let count = bytes
        .get(80..84)
        .and_then(|b| <[u8; 4]>::try_from(b).ok())
        .map(u32::from_le_bytes);
    let binary_len = count.map(|n| 84 + 50 * u64::from(n));
    let is_binary = binary_len == Some(bytes.len() as u64);
    if !is_binary && !bytes.starts_with(b"solid") {
        if let (Some(triangles), Some(expected)) = (count, binary_len) {
            return Err(StlError::Count {
                triangles,
                expected,
                len: bytes.len(),
            });
        }
    }
    let mut c = std::io::Cursor::new(bytes);
    let m = stl_io::read_stl(&mut c)?;
    let vertex = |i: usize| -> Result<[f32; 3], StlError> {
        m.vertices
            .get(i)
            .map(|v| [v[0], v[1], v[2]])
            .ok_or_else(|| {
                StlError::Parse(std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    format!("a face names vertex {i} of {}", m.vertices.len()),
                ))
            })
    };
    m.faces
        .iter()
        .enumerate()
        .map(|(triangle, f)| {
            let t = [
                vertex(f.vertices[0])?,
                vertex(f.vertices[1])?,
                vertex(f.vertices[2])?,
            ];
            match t.iter().flatten().find(|v| !v.is_finite()) {
                Some(&value) => Err(StlError::NotFinite { triangle, value }),
                None => Ok(t),
            }
        })
        .collect()
}

/// Writes a binary STL of `(normal, triangle)` pairs (the normal is written as given).
pub fn write(w: &mut impl Write, faces: &[([f32; 3], Triangle)]) -> std::io::Result<()> {
    let tris: Vec<stl_io::Triangle> = faces
        .iter()
        .map(|(n, t)| stl_io::Triangle {
            normal: stl_io::Vector::new(*n),
            vertices: t.map(stl_io::Vector::new),
        })
        .collect();
    stl_io::write_stl(w, tris.iter())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> Vec<Triangle> {
        let (a, b, c, d) = (
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        );
        vec![[a, c, b], [a, b, d], [a, d, c], [b, c, d]]
    }

    fn faces() -> Vec<([f32; 3], Triangle)> {
        tetra().into_iter().map(|t| ([0.0, 0.0, 1.0], t)).collect()
    }

    #[test]
    fn binary_round_trip() {
        let mut b = Vec::new();
        write(&mut b, &faces()).expect("write");
        assert_eq!(b.len(), 84 + 50 * 4);
        assert_eq!(read(&b).expect("read"), tetra());
    }

    /// A binary STL a few triangles short of its count was accepted as long as `stl_io` could
    /// read something; the count and the length now have to agree.
    #[test]
    fn a_count_that_does_not_fit_the_length_is_refused() {
        let mut b = Vec::new();
        write(&mut b, &faces()).expect("write");
        b[80..84].copy_from_slice(&7u32.to_le_bytes());
        let e = read(&b).expect_err("refused");
        assert!(
            matches!(
                e,
                StlError::Count {
                    triangles: 7,
                    expected: 434,
                    len: 284
                }
            ),
            "{e}"
        );
        assert!(read(b"not an stl").is_err());
    }

    #[test]
    fn a_vertex_that_is_not_finite_is_refused_with_its_triangle() {
        let mut f = faces();
        f[2].1[1][0] = f32::NAN;
        let mut b = Vec::new();
        write(&mut b, &f).expect("write");
        let e = read(&b).expect_err("refused");
        assert!(matches!(e, StlError::NotFinite { triangle: 2, .. }), "{e}");
    }

    #[test]
    fn ascii_is_read() {
        let s = b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
        assert_eq!(
            read(s).expect("ascii"),
            vec![[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]
        );
    }
}
