//! Offline mode: the same library on recorded inputs, so that engineers can evaluate the tracker
//! and the indices outside the pipeline (`safety-core track`). Same inputs, byte-identical
//! output: no clock, no randomness, fixed number formatting.
//!
//! Formats (header row, comma-separated, SI units, machine frame):
//! - detections: `t_s,x_m,y_m,z_m,l_m,w_m,h_m`, one row per box; rows sharing `t_s` are one
//!   list (a list with no boxes is a row with only `t_s`). An optional eighth column `tov_s`
//!   gives each box its own time of validity (as perception's streaming lists do; absent: the
//!   list's `t_s`); it is never later than the list's `t_s`.
//! - machine: `t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad,swing_rate_rad_s`;
//! - output: [`OUT_HEADER`], one row per track (tentative ones too) per detection list:
//!   `rated` is `yes` (TTC and warning index computed), `outside` (beyond the working area)
//!   or `no` (not confirmed yet, or no machine state), `p*_m` the position predicted
//!   `predict_ahead_s` ahead, `level` the track's level (`emergency` on any input fault).
//!
//! A row the core refuses (a stroke the linkage cannot take, a box out of range) ends the run
//! with an error naming the file, the line and the reason; with `keep_going` it is reported and
//! counted instead, and the run goes on without it.
//!
//! (Compiled only with the `process` feature: it needs `std` for text.)

extern crate std;
use crate::{CoreConfig, InputError, SafetyCore};
use ipc_schema::msg::{
    Detection, DetectionList, MachineState, Rating, SafetyLevel, TrackState, DETECTION_CAPACITY,
};
use machine_model::kinematics::Kinematics;
use std::fmt::Write as _;
use std::string::{String, ToString};
use std::vec::Vec;

/// A malformed or refused input file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OfflineError {
    /// The header row is not the expected one.
    #[error("{file}: header must be `{expected}`, found `{found}`")]
    Header {
        /// Which file.
        file: String,
        /// Expected header (or headers).
        expected: String,
        /// Found header.
        found: String,
    },
    /// A field does not parse or is not finite.
    #[error("{file} line {line}: column {column} ({name}) = `{text}` is not a finite number")]
    Field {
        /// Which file.
        file: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// Column name.
        name: &'static str,
        /// The text.
        text: String,
    },
    /// A row has the wrong number of fields.
    #[error("{file} line {line}: {found} fields, {expected} expected")]
    Width {
        /// Which file.
        file: String,
        /// 1-based line.
        line: usize,
        /// Fields found.
        found: usize,
        /// Fields expected.
        expected: usize,
    },
    /// Times go backwards.
    #[error("{file} line {line}: t_s {t} is earlier than the previous row's")]
    TimeOrder {
        /// Which file.
        file: String,
        /// 1-based line.
        line: usize,
        /// The time.
        t: f64,
    },
    /// A box's own time is later than its list's.
    #[error("{file} line {line}: tov_s {tov} is later than the list's t_s {t}; a box cannot be measured after its list")]
    BoxTime {
        /// Which file.
        file: String,
        /// 1-based line.
        line: usize,
        /// The box's time.
        tov: f64,
        /// The list's time.
        t: f64,
    },
    /// A list has more boxes than the capacity.
    #[error("{file} line {line}: the list at t_s {t} has {n} boxes, the capacity is {cap}")]
    Capacity {
        /// Which file.
        file: String,
        /// 1-based line of the first box too many.
        line: usize,
        /// List time.
        t: f64,
        /// Boxes.
        n: usize,
        /// Capacity.
        cap: usize,
    },
    /// The core refused a row (without `keep_going`).
    #[error(
        "{0}; fix the row, or pass --keep-going to report refused rows and go on without them"
    )]
    Refused(Refusal),
}

/// A row the core refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file} line {line}: refused: {reason}")]
pub struct Refusal {
    /// Which file.
    pub file: String,
    /// 1-based line.
    pub line: usize,
    /// Why.
    pub reason: String,
}

/// The output of a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrackRun {
    /// The output CSV.
    pub csv: String,
    /// Rows refused and skipped (only with `keep_going`; otherwise the first ends the run).
    pub refused: Vec<Refusal>,
}

/// The two input files: their text and the names the messages use for them (their paths).
#[derive(Debug, Clone, Copy)]
pub struct Inputs<'a> {
    /// Detections CSV text.
    pub detections_csv: &'a str,
    /// Its name in messages.
    pub detections_name: &'a str,
    /// Machine CSV text.
    pub machine_csv: &'a str,
    /// Its name in messages.
    pub machine_name: &'a str,
}

const DET_COLS: [&str; 8] = ["t_s", "x_m", "y_m", "z_m", "l_m", "w_m", "h_m", "tov_s"];
const MACH_COLS: [&str; 6] = [
    "t_s",
    "boom_stroke_m",
    "arm_stroke_m",
    "bucket_stroke_m",
    "swing_rad",
    "swing_rate_rad_s",
];
/// Header of the output.
pub const OUT_HEADER: &str =
    "t_s,id,state,rated,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,px_m,py_m,pz_m,ttc_s,warning_index,level";

/// One parsed row: its 1-based line and its values.
type Row = (usize, Vec<f64>);

/// Parses a CSV whose header is `cols` (all of them, or the first `cols.len() - 1` when the
/// last column is optional); returns the rows and the number of columns in use. A row may
/// also be `allow_short` wide.
fn rows(
    text: &str,
    file: &str,
    cols: &'static [&'static str],
    last_optional: bool,
    allow_short: usize,
) -> Result<(Vec<Row>, usize), OfflineError> {
    let table = cloud_io::table::Table::parse(text);
    let found = table.as_ref().map_or("", |t| t.header.trim());
    let full = cols.join(",");
    let short = cols
        .get(..cols.len().saturating_sub(1))
        .unwrap_or(&[])
        .join(",");
    let width = if found == full {
        cols.len()
    } else if last_optional && found == short {
        cols.len().saturating_sub(1)
    } else {
        return Err(OfflineError::Header {
            file: file.into(),
            expected: if last_optional {
                std::format!("{short}` or `{full}")
            } else {
                full
            },
            found: found.into(),
        });
    };
    let mut out = Vec::new();
    let mut last_t = f64::NEG_INFINITY;
    for row in table.iter().flat_map(|t| t.rows()) {
        let line = row.line;
        if row.len() != width && row.len() != allow_short {
            return Err(OfflineError::Width {
                file: file.into(),
                line,
                found: row.len(),
                expected: width,
            });
        }
        let mut v = Vec::with_capacity(row.len());
        for (c, (f, name)) in row.fields().iter().zip(cols).enumerate() {
            match f.parse::<f64>() {
                Ok(x) if x.is_finite() => v.push(x),
                _ => {
                    return Err(OfflineError::Field {
                        file: file.into(),
                        line,
                        column: c.saturating_add(1),
                        name,
                        text: (*f).into(),
                    })
                }
            }
        }
        let t = v.first().copied().unwrap_or(0.0);
        if t < last_t {
            return Err(OfflineError::TimeOrder {
                file: file.into(),
                line,
                t,
            });
        }
        last_t = t;
        out.push((line, v));
    }
    Ok((out, width))
}

/// Column `i` of a row whose width was checked.
fn col(v: &[f64], i: usize) -> f32 {
    v.get(i).copied().unwrap_or(0.0) as f32
}

fn ns(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

fn f(out: &mut String, v: f32) {
    if v.is_finite() {
        let _ = write!(out, ",{v:.4}");
    } else {
        out.push_str(",inf");
    }
}

/// Machine row number `index` as the CAN decoder would deliver it.
fn machine_state(m: &[f64], index: usize) -> MachineState {
    let mut s = MachineState::default();
    s.header.time_of_validity_ns = ns(m.first().copied().unwrap_or(0.0));
    s.header.sequence = index as u64;
    s.stroke_m = [col(m, 1), col(m, 2), col(m, 3)];
    s.swing_rad = (col(m, 4)).rem_euclid(core::f32::consts::TAU);
    s.swing_rate_rad_s = col(m, 5);
    s
}

/// The index of the box a refusal is about (the validation names it), if any.
fn box_index(e: &InputError) -> Option<usize> {
    use ipc_schema::ValidationError as V;
    match e {
        InputError::Invalid(V::NonFinite { index, .. } | V::OutOfRange { index, .. }) => {
            Some(*index as usize)
        }
        _ => None,
    }
}

/// Runs the core over recorded inputs; returns the output CSV and the refused rows.
pub fn track(
    inputs: Inputs<'_>,
    kin: Kinematics,
    cfg: CoreConfig,
    keep_going: bool,
) -> Result<TrackRun, OfflineError> {
    let (dname, mname) = (inputs.detections_name, inputs.machine_name);
    let (dets, det_width) = rows(inputs.detections_csv, dname, &DET_COLS, true, 1)?;
    let (mach, _) = rows(inputs.machine_csv, mname, &MACH_COLS, false, usize::MAX)?;
    let mut core = std::boxed::Box::new(SafetyCore::new(cfg, kin));
    let mut out = String::from(OUT_HEADER);
    out.push('\n');
    let mut refused: Vec<Refusal> = Vec::new();
    let mut refuse = |file: &str, line: usize, reason: String| -> Result<(), OfflineError> {
        let r = Refusal {
            file: file.into(),
            line,
            reason,
        };
        if keep_going {
            refused.push(r);
            Ok(())
        } else {
            Err(OfflineError::Refused(r))
        }
    };
    let mut mi = 0usize;
    let mut di = 0usize;
    let mut list: std::boxed::Box<DetectionList> =
        std::boxed::Box::new(bytemuck::Zeroable::zeroed());
    let mut seq = 0u64;
    while di < dets.len() {
        let t = dets
            .get(di)
            .and_then(|(_, v)| v.first())
            .copied()
            .unwrap_or(0.0);
        // every machine row up to this list
        while let Some((line, m)) = mach.get(mi) {
            if m.first().copied().unwrap_or(0.0) > t {
                break;
            }
            if let Err(e) = core.on_machine_state(&machine_state(m, mi)) {
                refuse(mname, *line, e.to_string())?;
            }
            mi = mi.saturating_add(1);
        }
        *list = bytemuck::Zeroable::zeroed();
        list.header.time_of_validity_ns = ns(t);
        list.header.sequence = seq;
        seq = seq.wrapping_add(1);
        let first_line = dets.get(di).map_or(0, |(l, _)| *l);
        let mut lines = [0usize; DETECTION_CAPACITY];
        let mut n = 0usize;
        while let Some((line, v)) = dets.get(di) {
            if v.first().copied() != Some(t) {
                break;
            }
            if v.len() >= 7 {
                if n >= DETECTION_CAPACITY {
                    return Err(OfflineError::Capacity {
                        file: dname.into(),
                        line: *line,
                        t,
                        n: n.saturating_add(1),
                        cap: DETECTION_CAPACITY,
                    });
                }
                let tov = if det_width == DET_COLS.len() {
                    v.get(7).copied().unwrap_or(t)
                } else {
                    t
                };
                if tov > t {
                    return Err(OfflineError::BoxTime {
                        file: dname.into(),
                        line: *line,
                        tov,
                        t,
                    });
                }
                if let (Some(b), Some(l)) = (list.boxes.get_mut(n), lines.get_mut(n)) {
                    *b = Detection {
                        x_m: col(v, 1),
                        y_m: col(v, 2),
                        z_m: col(v, 3),
                        l_m: col(v, 4),
                        w_m: col(v, 5),
                        h_m: col(v, 6),
                        point_count: 0,
                        yaw_rad: 0.0,
                        time_of_validity_ns: ns(tov),
                    };
                    *l = *line;
                }
                n = n.saturating_add(1);
            }
            di = di.saturating_add(1);
        }
        list.count = n as u32;
        if let Err(e) = core.on_detections(&list) {
            let line = box_index(&e)
                .and_then(|i| lines.get(i).copied())
                .unwrap_or(first_line);
            refuse(dname, line, e.to_string())?;
        }
        let d = core.step(ns(t));
        for r in core.rated() {
            let _ = write!(out, "{t:.6},{}", r.id);
            out.push_str(match r.state {
                TrackState::Tentative => ",tentative",
                TrackState::Confirmed => ",confirmed",
                TrackState::Coasting => ",coasting",
            });
            out.push_str(match r.rating {
                Rating::Rated => ",yes",
                Rating::OutsideWorkingArea => ",outside",
                Rating::NotRated => ",no",
            });
            for v in r
                .position_m
                .iter()
                .chain(&r.velocity_m_s)
                .chain(&r.predicted_m)
            {
                f(&mut out, *v);
            }
            f(&mut out, r.now.ttc_s);
            f(&mut out, r.now.warning_index);
            let level = if d.fault_reasons != 0 {
                SafetyLevel::Emergency
            } else {
                r.level
            };
            out.push_str(match level {
                SafetyLevel::Safe => ",safe\n",
                SafetyLevel::Warning => ",warning\n",
                SafetyLevel::Emergency => ",emergency\n",
            });
        }
    }
    // machine rows after the last list change no output row, but are checked all the same:
    // a refused row is never passed over in silence
    while let Some((line, m)) = mach.get(mi) {
        if let Err(e) = core.on_machine_state(&machine_state(m, mi)) {
            refuse(mname, *line, e.to_string())?;
        }
        mi = mi.saturating_add(1);
    }
    Ok(TrackRun { csv: out, refused })
}

#[cfg(test)]
mod tests {
    use super::*;
    use machine_model::config::MachineConfig;

    const DET_HEADER: &str = "t_s,x_m,y_m,z_m,l_m,w_m,h_m";
    const MACH_HEADER: &str =
        "t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad,swing_rate_rad_s";

    fn kin() -> Kinematics {
        Kinematics::new(&MachineConfig::thesis_default().expect("cfg")).expect("kin")
    }

    fn inputs_with(stroke: &str) -> (String, String) {
        let mut d = String::from(DET_HEADER);
        d.push('\n');
        let mut m = String::from(MACH_HEADER);
        m.push('\n');
        for k in 0..60 {
            let t = k as f64 * 0.1;
            let _ = writeln!(d, "{t:.1},{:.3},1.0,0.9,0.5,0.5,1.8", 5.0 - 0.5 * t);
            let _ = writeln!(d, "{t:.1},-6.0,-6.0,0.9,2.0,4.0,2.0");
            for j in 0..10 {
                let tm = t + j as f64 * 0.01;
                let (b, a) = if stroke == "0.1" {
                    ("0.1", "0.1")
                } else {
                    (stroke, stroke)
                };
                let _ = writeln!(m, "{tm:.2},{stroke},{b},{a},{:.4},0.2", 0.2 * tm);
            }
        }
        (d, m)
    }

    fn inputs() -> (String, String) {
        inputs_with("0.1")
    }

    fn run(d: &str, m: &str, keep_going: bool) -> Result<TrackRun, OfflineError> {
        track(
            Inputs {
                detections_csv: d,
                detections_name: "d.csv",
                machine_csv: m,
                machine_name: "m.csv",
            },
            kin(),
            CoreConfig::default(),
            keep_going,
        )
    }

    #[test]
    fn same_inputs_same_bytes() {
        let (d, m) = inputs();
        let a = run(&d, &m, false).expect("run");
        let b = run(&d, &m, false).expect("run");
        assert_eq!(a, b);
        assert!(a.refused.is_empty());
        assert!(a.csv.lines().count() > 100, "{}", a.csv);
        assert!(
            a.csv.lines().any(|l| l.contains(",confirmed,yes,")),
            "{}",
            a.csv
        );
        assert!(a.csv.starts_with(OUT_HEADER));
    }

    #[test]
    fn malformed_input_names_file_line_and_column() {
        let (d, m) = inputs();
        let bad = d.replacen("0.5,0.5,1.8", "0.5,NaN,1.8", 1);
        let e = run(&bad, &m, false).unwrap_err();
        assert_eq!(
            e.to_string(),
            "d.csv line 2: column 6 (w_m) = `NaN` is not a finite number"
        );
        let e = run("t,x\n", &m, false).unwrap_err();
        assert!(matches!(e, OfflineError::Header { .. }));
        let short = m.replacen("0.1,0.1,0.1", "0.1,0.1", 1);
        let e = run(&d, &short, false).unwrap_err();
        assert_eq!(
            e,
            OfflineError::Width {
                file: "m.csv".into(),
                line: 2,
                found: 5,
                expected: 6
            }
        );
    }

    /// A stroke outside the cylinders' range (0.25 m and 0.9 m on every row: the thesis arm
    /// linkage takes 0-0.215 m, the transducers 0-0.5 m) ends the run naming the file, the first such row and the
    /// reason; with `keep_going` every refused row is counted, and the tracks are written
    /// anyway, not rated (there is no machine state to rate them against).
    #[test]
    fn refused_rows_end_the_run_or_are_counted() {
        for stroke in ["0.25", "0.9"] {
            let (d, m) = inputs_with(stroke);
            let e = run(&d, &m, false).unwrap_err().to_string();
            assert!(e.starts_with("m.csv line 2: refused: "), "{e}");
            assert!(e.contains("stroke") && e.contains("outside"), "{e}");
            assert!(
                e.ends_with("or pass --keep-going to report refused rows and go on without them"),
                "{e}"
            );
            let r = run(&d, &m, true).expect("keep going");
            assert_eq!(r.refused.len(), 600, "every machine row refused");
            assert_eq!(r.refused[0].line, 2);
            assert_eq!(r.refused[599].line, 601);
            // both boxes of every list become tracks, written unrated
            assert!(r.csv.lines().count() > 100, "{}", r.csv);
            assert!(
                r.csv.lines().skip(1).all(|l| l.contains(",no,")),
                "{}",
                r.csv
            );
            assert!(
                r.csv.lines().skip(1).all(|l| l.ends_with(",emergency")),
                "{}",
                r.csv
            );
        }
        // a refused box names its own row
        let (d, m) = inputs();
        let bad = d.replacen(
            "-6.0,-6.0,0.9,2.0,4.0,2.0",
            "-6.0,-6.0,0.9,2.0,400.0,2.0",
            1,
        );
        let e = run(&bad, &m, false).unwrap_err().to_string();
        assert!(
            e.starts_with("d.csv line 3: refused: input refused: boxes.w_m[1] = 400"),
            "{e}"
        );
    }

    /// The optional `tov_s` column gives each box its own time: a box measured 40 ms before its
    /// list updates the track there, not at the list's time, so a constant-speed walker's
    /// position estimate has no lag of that size.
    #[test]
    fn per_box_time_of_validity_is_used() {
        let mut d = String::from("t_s,x_m,y_m,z_m,l_m,w_m,h_m,tov_s\n");
        let mut m = String::from(MACH_HEADER);
        m.push('\n');
        for k in 0..40 {
            let t = k as f64 * 0.1;
            let tov = t - 0.04;
            // 1 m/s along x, seen at tov
            let _ = writeln!(d, "{t:.2},{:.4},3.0,0.9,0.5,0.5,1.8,{tov:.2}", 1.0 + tov);
            for j in 0..10 {
                let tm = t + j as f64 * 0.01;
                let _ = writeln!(m, "{tm:.2},0.1,0.1,0.1,0.0,0.0");
            }
        }
        let r = run(&d, &m, false).expect("run");
        let last = r.csv.lines().last().expect("a row");
        let x: f64 = last.split(',').nth(4).expect("x").parse().expect("x");
        // the row is at t = 3.9 s: the walker is at 1 + 3.9 = 4.9 m then
        assert!((x - 4.9).abs() < 0.02, "{last}");
        let bad = d.replacen(",-0.04\n", ",0.05\n", 1);
        let e = run(&bad, &m, false).unwrap_err();
        assert!(matches!(e, OfflineError::BoxTime { line: 2, .. }), "{e}");
    }
}
