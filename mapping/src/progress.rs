//! Excavation progress (thesis 6.4.3, tables 6.1-6.2): accumulated ground volume per dig,
//! accumulated bucket volume, the linear relation between them, and the progress rates.
//!
//! - ground-based rate = accumulated cut ground volume / planned volume (table 6.2, column A);
//! - bucket rate = accumulated internal bucket volume / planned volume (column B);
//! - bucket-based rate = (accumulated bucket volume + offset) / planned volume (column C), the
//!   offset between ground and bucket volume taken from the data: the intercept of the
//!   least-squares line ground = offset + slope · bucket (fig. 6.22), the mean of the
//!   differences (table 6.1's last column), or a given value.
//!
//! The thesis' own numbers: table 6.2 follows from table 6.1 with a planned volume of 0.14 m³
//! and an offset of 0.010 m³, which is neither the mean difference of table 6.1 (0.018 m³) nor
//! the fitted intercept (0.017 m³); the test reproduces all three so the choice stays visible.

/// One dig's volumes (not accumulated), m³.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DigVolumes {
    /// Cut ground volume of this dig (ground scans before/after, eq. 6-1).
    pub ground_m3: f64,
    /// Soil in the bucket after this dig (bucket scan against the empty bucket).
    pub bucket_m3: f64,
}

/// How the ground-bucket offset is found.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Offset {
    /// Intercept of the least-squares line (needs two digs with different bucket volumes).
    Fitted,
    /// Mean of accumulated ground − accumulated bucket.
    MeanDifference,
    /// This value, m³.
    Given(f64),
}

/// One row of tables 6.1/6.2.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ProgressRow {
    /// Dig number, from 1.
    pub dig: u32,
    /// Accumulated ground volume, m³.
    pub ground_m3: f64,
    /// Accumulated bucket volume, m³.
    pub bucket_m3: f64,
    /// ground − bucket, m³.
    pub difference_m3: f64,
    /// ground / planned (column A), share (1 = 100 %).
    pub ground_rate: f64,
    /// bucket / planned (column B).
    pub bucket_rate: f64,
    /// (bucket + offset) / planned (column C).
    pub bucket_based_rate: f64,
}

/// Progress of a job.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Progress {
    /// Planned (initial) ground volume, m³.
    pub planned_m3: f64,
    /// Rows, one per dig.
    pub rows: Vec<ProgressRow>,
    /// Fitted line ground = offset + slope · bucket: offset, m³ (None with too few digs).
    pub fit_offset_m3: Option<f64>,
    /// … and slope.
    pub fit_slope: Option<f64>,
    /// Mean of the differences, m³.
    pub mean_difference_m3: f64,
    /// The offset used for the bucket-based rate, m³.
    pub offset_m3: f64,
    /// How it was chosen.
    pub offset: Offset,
}

/// Why progress cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProgressError {
    /// No digs.
    #[error("no digs: the log holds no volumes")]
    Empty,
    /// Bad planned volume.
    #[error("planned volume {0} m³ must be finite and positive")]
    Planned(f64),
    /// A volume that is not a finite number.
    #[error("dig {dig}: {what} {value} is not a finite number of m³")]
    NotFinite {
        /// Dig number (from 1).
        dig: usize,
        /// Which column.
        what: &'static str,
        /// The value.
        value: f64,
    },
    /// A fit that the data cannot give.
    #[error("the ground-bucket line needs at least two digs with different bucket volumes; give the offset instead")]
    NoFit,
}

/// Least-squares line y = a + b x; None when x does not vary.
fn fit(x: &[f64], y: &[f64]) -> Option<(f64, f64)> {
    let n = x.len() as f64;
    if x.len() < 2 {
        return None;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxx: f64 = x.iter().map(|v| (v - mx) * (v - mx)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    if sxx <= f64::EPSILON * (1.0 + mx * mx) {
        return None;
    }
    let b = sxy / sxx;
    Some((my - b * mx, b))
}

/// Progress from per-dig volumes (accumulated here).
pub fn progress(
    digs: &[DigVolumes],
    planned_m3: f64,
    offset: Offset,
) -> Result<Progress, ProgressError> {
    if digs.is_empty() {
        return Err(ProgressError::Empty);
    }
    if !(planned_m3.is_finite() && planned_m3 > 0.0) {
        return Err(ProgressError::Planned(planned_m3));
    }
    let (mut g, mut b) = (0.0, 0.0);
    let mut acc = Vec::with_capacity(digs.len());
    for (i, d) in digs.iter().enumerate() {
        for (what, v) in [("ground_m3", d.ground_m3), ("bucket_m3", d.bucket_m3)] {
            if !v.is_finite() {
                return Err(ProgressError::NotFinite {
                    dig: i + 1,
                    what,
                    value: v,
                });
            }
        }
        g += d.ground_m3;
        b += d.bucket_m3;
        acc.push((g, b));
    }
    from_accumulated(&acc, planned_m3, offset)
}

/// Progress from accumulated (ground, bucket) volumes per dig, as tables 6.1 lists them.
pub fn from_accumulated(
    acc: &[(f64, f64)],
    planned_m3: f64,
    offset: Offset,
) -> Result<Progress, ProgressError> {
    if acc.is_empty() {
        return Err(ProgressError::Empty);
    }
    if !(planned_m3.is_finite() && planned_m3 > 0.0) {
        return Err(ProgressError::Planned(planned_m3));
    }
    let xs: Vec<f64> = acc.iter().map(|a| a.1).collect();
    let ys: Vec<f64> = acc.iter().map(|a| a.0).collect();
    let line = fit(&xs, &ys);
    let mean_difference_m3 = acc.iter().map(|(g, b)| g - b).sum::<f64>() / acc.len() as f64;
    let offset_m3 = match offset {
        Offset::Fitted => line.ok_or(ProgressError::NoFit)?.0,
        Offset::MeanDifference => mean_difference_m3,
        Offset::Given(v) => v,
    };
    let rows = acc
        .iter()
        .enumerate()
        .map(|(i, &(g, b))| ProgressRow {
            dig: i as u32 + 1,
            ground_m3: g,
            bucket_m3: b,
            difference_m3: g - b,
            ground_rate: g / planned_m3,
            bucket_rate: b / planned_m3,
            bucket_based_rate: (b + offset_m3) / planned_m3,
        })
        .collect();
    Ok(Progress {
        planned_m3,
        rows,
        fit_offset_m3: line.map(|l| l.0),
        fit_slope: line.map(|l| l.1),
        mean_difference_m3,
        offset_m3,
        offset,
    })
}

/// A dig log: per-dig volumes (`ground_m3,bucket_m3`) or accumulated ones
/// (`accumulated_ground_m3,accumulated_bucket_m3`, as table 6.1); other columns are ignored.
#[derive(Debug, Clone, PartialEq)]
pub enum Log {
    /// One row per dig, this dig's volumes.
    PerDig(Vec<DigVolumes>),
    /// One row per dig, accumulated (ground, bucket).
    Accumulated(Vec<(f64, f64)>),
}

/// Why a dig log cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LogError {
    /// The header lacks the columns.
    #[error("the header `{0}` has neither ground_m3,bucket_m3 nor accumulated_ground_m3,accumulated_bucket_m3 columns")]
    Header(String),
    /// A row that is not numbers.
    #[error("line {line}: {what}")]
    Row {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        what: String,
    },
}

impl From<cloud_io::table::FieldError> for LogError {
    fn from(e: cloud_io::table::FieldError) -> Self {
        Self::Row {
            line: e.line,
            what: e.what,
        }
    }
}

/// Reads a dig log (CSV with a header row).
pub fn parse_log(text: &str) -> Result<Log, LogError> {
    let t = cloud_io::table::Table::parse(text).ok_or_else(|| LogError::Header(String::new()))?;
    let (gi, bi, accumulated) = match (t.column("ground_m3"), t.column("bucket_m3")) {
        (Some(g), Some(b)) => (g, b, false),
        _ => match (
            t.column("accumulated_ground_m3"),
            t.column("accumulated_bucket_m3"),
        ) {
            (Some(g), Some(b)) => (g, b, true),
            _ => return Err(LogError::Header(t.header.to_string())),
        },
    };
    let (gn, bn) = if accumulated {
        ("accumulated_ground_m3", "accumulated_bucket_m3")
    } else {
        ("ground_m3", "bucket_m3")
    };
    let mut rows = Vec::new();
    for r in t.rows() {
        rows.push((r.number(gi, gn)?, r.number(bi, bn)?));
    }
    Ok(if accumulated {
        Log::Accumulated(rows)
    } else {
        Log::PerDig(
            rows.into_iter()
                .map(|(g, b)| DigVolumes {
                    ground_m3: g,
                    bucket_m3: b,
                })
                .collect(),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Table 6.1: accumulated ground and bucket volume, m³.
    const TABLE_6_1: [(f64, f64, f64); 15] = [
        (0.018, 0.009, 0.009),
        (0.034, 0.016, 0.018),
        (0.049, 0.03, 0.019),
        (0.05, 0.031, 0.019),
        (0.06, 0.033, 0.027),
        (0.069, 0.055, 0.014),
        (0.073, 0.054, 0.019),
        (0.074, 0.053, 0.021),
        (0.083, 0.065, 0.018),
        (0.086, 0.071, 0.015),
        (0.092, 0.078, 0.014),
        (0.098, 0.083, 0.015),
        (0.11, 0.085, 0.025),
        (0.12, 0.095, 0.025),
        (0.13, 0.116, 0.014),
    ];
    /// Table 6.2: A, B, C in %.
    const TABLE_6_2: [(f64, f64, f64); 15] = [
        (13.0, 6.0, 14.0),
        (24.0, 11.0, 19.0),
        (35.0, 21.0, 29.0),
        (36.0, 22.0, 29.0),
        (43.0, 24.0, 31.0),
        (49.0, 39.0, 46.0),
        (52.0, 39.0, 46.0),
        (53.0, 38.0, 45.0),
        (59.0, 46.0, 54.0),
        (61.0, 51.0, 58.0),
        (66.0, 56.0, 63.0),
        (70.0, 59.0, 66.0),
        (79.0, 61.0, 68.0),
        (86.0, 68.0, 75.0),
        (93.0, 83.0, 90.0),
    ];

    #[test]
    fn tables_6_1_and_6_2_follow_from_their_own_numbers() {
        let acc: Vec<(f64, f64)> = TABLE_6_1.iter().map(|r| (r.0, r.1)).collect();
        let p = from_accumulated(&acc, 0.14, Offset::Given(0.010)).expect("progress");
        for (i, (row, t1, t2)) in p
            .rows
            .iter()
            .zip(TABLE_6_1)
            .zip(TABLE_6_2)
            .map(|((r, a), b)| (r, a, b))
            .enumerate()
        {
            assert!((row.difference_m3 - t1.2).abs() < 1e-9, "dig {}", i + 1);
            // the table rounds to whole per cent
            assert_eq!((row.ground_rate * 100.0).round(), t2.0, "A, dig {}", i + 1);
            assert_eq!((row.bucket_rate * 100.0).round(), t2.1, "B, dig {}", i + 1);
            assert_eq!(
                (row.bucket_based_rate * 100.0).round(),
                t2.2,
                "C, dig {}",
                i + 1
            );
        }
        // the table's "average offset" is not the mean of its differences nor the intercept
        assert!((p.mean_difference_m3 - 0.272 / 15.0).abs() < 1e-12);
        let (a, b) = (p.fit_offset_m3.expect("fit"), p.fit_slope.expect("fit"));
        assert!(
            (a - 0.01735).abs() < 1e-4 && (b - 1.0134).abs() < 1e-3,
            "{a} {b}"
        );
        let fitted = from_accumulated(&acc, 0.14, Offset::Fitted).expect("fit");
        assert!((fitted.offset_m3 - a).abs() < 1e-15);
        // with the fitted offset, column C is within 7 points of column A for every dig
        for r in &fitted.rows {
            assert!((r.bucket_based_rate - r.ground_rate).abs() < 0.07, "{r:?}");
        }
    }

    #[test]
    fn per_dig_volumes_accumulate() {
        let d = [
            DigVolumes {
                ground_m3: 0.018,
                bucket_m3: 0.009,
            },
            DigVolumes {
                ground_m3: 0.016,
                bucket_m3: 0.007,
            },
        ];
        let p = progress(&d, 0.14, Offset::MeanDifference).expect("progress");
        assert!((p.rows[1].ground_m3 - 0.034).abs() < 1e-12);
        assert!((p.rows[1].bucket_m3 - 0.016).abs() < 1e-12);
        assert!((p.offset_m3 - (0.009 + 0.018) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn logs_are_read_by_header_and_bad_rows_named() {
        let l = parse_log("dig,ground_m3,bucket_m3\n1,0.018,0.009\n2,0.016,0.007\n").expect("log");
        assert_eq!(
            l,
            Log::PerDig(vec![
                DigVolumes {
                    ground_m3: 0.018,
                    bucket_m3: 0.009
                },
                DigVolumes {
                    ground_m3: 0.016,
                    bucket_m3: 0.007
                }
            ])
        );
        let l =
            parse_log("accumulated_bucket_m3,accumulated_ground_m3\n0.009,0.018\n").expect("log");
        assert_eq!(l, Log::Accumulated(vec![(0.018, 0.009)]));
        assert!(matches!(parse_log("a,b\n1,2"), Err(LogError::Header(_))));
        let e = parse_log("ground_m3,bucket_m3\n0.1,0.2\n0.1,x\n").unwrap_err();
        assert!(
            e.to_string().contains("line 3") && e.to_string().contains("`x`"),
            "{e}"
        );
    }

    #[test]
    fn bad_input_is_refused_with_the_reason() {
        assert_eq!(
            progress(&[], 0.14, Offset::Fitted),
            Err(ProgressError::Empty)
        );
        let d = [DigVolumes {
            ground_m3: 0.01,
            bucket_m3: f64::NAN,
        }];
        assert!(matches!(
            progress(&d, 0.14, Offset::Fitted),
            Err(ProgressError::NotFinite { dig: 1, .. })
        ));
        let d = [DigVolumes {
            ground_m3: 0.01,
            bucket_m3: 0.005,
        }];
        assert_eq!(
            progress(&d, 0.0, Offset::Fitted),
            Err(ProgressError::Planned(0.0))
        );
        assert_eq!(
            progress(&d, 0.14, Offset::Fitted),
            Err(ProgressError::NoFit)
        );
    }
}
