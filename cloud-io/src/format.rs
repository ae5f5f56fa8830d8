//! A cloud file's format from its extension, and whole-file reading and writing.

use crate::{csv, pcd, ply, Cloud, CloudError, FilePoint};
use std::path::{Path, PathBuf};

/// A point-cloud file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// PCD v0.7 (read ASCII or binary; written binary).
    Pcd,
    /// PLY (read ASCII or binary little endian; written ASCII).
    Ply,
    /// CSV `x,y,z,intensity` (written only).
    Csv,
}

impl Format {
    /// The format of `path` by its extension (`.pcd`, `.ply`, `.csv`, any case).
    pub fn from_path(path: &Path) -> Result<Self, UnknownFormat> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "pcd" => Ok(Self::Pcd),
            "ply" => Ok(Self::Ply),
            "csv" => Ok(Self::Csv),
            _ => Err(UnknownFormat {
                path: path.to_path_buf(),
                extension: ext,
            }),
        }
    }

    /// The format's name, as in messages.
    pub fn name(self) -> &'static str {
        match self {
            Self::Pcd => "PCD",
            Self::Ply => "PLY",
            Self::Csv => "CSV",
        }
    }
}

/// A path whose extension names no cloud format.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}: unknown cloud format `{extension}` (the extension must be pcd, ply or csv)", path.display())]
pub struct UnknownFormat {
    /// The path.
    pub path: PathBuf,
    /// Its extension, lower case (empty when it has none).
    pub extension: String,
}

/// Why a cloud file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadCloudError {
    /// The extension names no format.
    #[error(transparent)]
    Format(#[from] UnknownFormat),
    /// The format is write-only.
    #[error("{}: {} clouds can be written, not read (use pcd or ply)", path.display(), format.name())]
    NotReadable {
        /// The path.
        path: PathBuf,
        /// Its format.
        format: Format,
    },
    /// The file could not be read.
    #[error("reading {}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The file is not a usable cloud of its format.
    #[error("{} is not a usable {} file: {source}", path.display(), format.name())]
    Refused {
        /// The path.
        path: PathBuf,
        /// Its format.
        format: Format,
        /// What is wrong, where.
        source: CloudError,
    },
}

/// Why a cloud file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteCloudError {
    /// The extension names no format.
    #[error(transparent)]
    Format(#[from] UnknownFormat),
    /// The file could not be created or written.
    #[error("writing {}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

/// Reads the cloud at `path` in the format of its extension (PCD or PLY); points with a NaN or
/// an infinity are dropped and counted in the [`Cloud`].
pub fn read_cloud(path: &Path) -> Result<Cloud, ReadCloudError> {
    let format = Format::from_path(path)?;
    if format == Format::Csv {
        return Err(ReadCloudError::NotReadable {
            path: path.to_path_buf(),
            format,
        });
    }
    let bytes = std::fs::read(path).map_err(|source| ReadCloudError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let pts = match format {
        Format::Ply => ply::read_ply(&bytes),
        _ => pcd::read_pcd(&bytes),
    };
    pts.map_err(|source| ReadCloudError::Refused {
        path: path.to_path_buf(),
        format,
        source,
    })
}

/// Writes `pts` to `path` in the format of its extension (PCD binary, PLY ASCII or CSV).
pub fn write_cloud(path: &Path, pts: &[FilePoint]) -> Result<(), WriteCloudError> {
    let format = Format::from_path(path)?;
    let io = |source| WriteCloudError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    match format {
        Format::Pcd => pcd::write_pcd(&mut f, pts),
        Format::Ply => ply::write_ply(&mut f, pts),
        Format::Csv => csv::write_csv(&mut f, pts),
    }
    .map_err(io)?;
    std::io::Write::flush(&mut f).map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extensions_name_formats_and_unknown_ones_are_refused() {
        assert_eq!(Format::from_path(Path::new("a/b.PCD")), Ok(Format::Pcd));
        assert_eq!(Format::from_path(Path::new("b.ply")), Ok(Format::Ply));
        assert_eq!(Format::from_path(Path::new("b.csv")), Ok(Format::Csv));
        let e = Format::from_path(Path::new("scan.xyz")).expect_err("unknown");
        assert_eq!(e.extension, "xyz");
        assert!(
            e.to_string()
                .contains("scan.xyz: unknown cloud format `xyz`"),
            "{e}"
        );
    }

    #[test]
    fn files_round_trip_and_refusals_name_the_file() {
        let dir = std::env::temp_dir().join(format!("cloud-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let pts = vec![[1.0, 2.0, 3.0, 4.0], [-1.5, 0.0, 2.25, 100.0]];
        for ext in ["pcd", "ply"] {
            let p = dir.join(format!("c.{ext}"));
            write_cloud(&p, &pts).expect("write");
            assert_eq!(read_cloud(&p).expect("read").points, pts, "{ext}");
        }
        let csv = dir.join("c.csv");
        write_cloud(&csv, &pts).expect("csv");
        assert!(matches!(
            read_cloud(&csv),
            Err(ReadCloudError::NotReadable { .. })
        ));
        let bad = dir.join("bad.pcd");
        std::fs::write(&bad, b"VERSION 0.7\nFOO 1\n").expect("write");
        let e = read_cloud(&bad).expect_err("refused").to_string();
        assert!(
            e.contains("bad.pcd is not a usable PCD file: header at byte 12"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
