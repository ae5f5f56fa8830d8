//! Offline mode: the same library on recorded inputs, so that engineers can evaluate the tracker
//! and the indices outside the pipeline (`safety-core track`). Same inputs, byte-identical
//! output: no clock, no randomness, fixed number formatting.
//!
//! Formats (header row, comma-separated, SI units, machine frame):
//! - detections: `t_s,x_m,y_m,z_m,l_m,w_m,h_m`, one row per box; rows sharing `t_s` are one
//!   frame (a frame with no boxes is a row with only `t_s`);
//! - machine: `t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad,swing_rate_rad_s`;
//! - output: `t_s,id,state,x,y,z,vx,vy,vz,px,py,pz,ttc_s,warning_index,level`, one row per
//!   track per detection frame, `p*` the position predicted `predict_ahead_s` ahead.
//!
//! (Compiled only with the `process` feature: it needs `std` for text.)

extern crate std;
use crate::kinematics::Kinematics;
use crate::{CoreConfig, SafetyCore};
use ipc_schema::msg::{
    Detection, DetectionList, MachineState, SafetyLevel, TrackState, DETECTION_CAPACITY,
};
use std::fmt::Write as _;
use std::string::String;
use std::vec::Vec;

/// A malformed input file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OfflineError {
    /// The header row is not the expected one.
    #[error("{file}: header must be `{expected}`, found `{found}`")]
    Header {
        /// Which file.
        file: &'static str,
        /// Expected header.
        expected: &'static str,
        /// Found header.
        found: String,
    },
    /// A field does not parse or is not finite.
    #[error("{file} line {line}: column {column} ({name}) = `{text}` is not a finite number")]
    Field {
        /// Which file.
        file: &'static str,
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
        file: &'static str,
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
        file: &'static str,
        /// 1-based line.
        line: usize,
        /// The time.
        t: f64,
    },
    /// A frame has more boxes than the capacity.
    #[error("detections: frame at t_s {t} has {n} boxes, the capacity is {cap}")]
    Capacity {
        /// Frame time.
        t: f64,
        /// Boxes.
        n: usize,
        /// Capacity.
        cap: usize,
    },
}

const DET_HEADER: &str = "t_s,x_m,y_m,z_m,l_m,w_m,h_m";
const DET_COLS: [&str; 7] = ["t_s", "x_m", "y_m", "z_m", "l_m", "w_m", "h_m"];
const MACH_HEADER: &str =
    "t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad,swing_rate_rad_s";
const MACH_COLS: [&str; 6] = [
    "t_s",
    "boom_stroke_m",
    "arm_stroke_m",
    "bucket_stroke_m",
    "swing_rad",
    "swing_rate_rad_s",
];
/// Header of the output.
pub const OUT_HEADER: &str = "t_s,id,state,x,y,z,vx,vy,vz,px,py,pz,ttc_s,warning_index,level";

fn rows(
    text: &str,
    file: &'static str,
    header: &'static str,
    cols: &'static [&'static str],
    allow_short: usize,
) -> Result<Vec<(usize, Vec<f64>)>, OfflineError> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let found = lines.next().map(|(_, l)| l.trim()).unwrap_or("");
    if found != header {
        return Err(OfflineError::Header {
            file,
            expected: header,
            found: found.into(),
        });
    }
    let mut out = Vec::new();
    let mut last_t = f64::NEG_INFINITY;
    for (i, l) in lines {
        let line = i.saturating_add(1);
        let fields: Vec<&str> = l.split(',').map(str::trim).collect();
        if fields.len() != cols.len() && fields.len() != allow_short {
            return Err(OfflineError::Width {
                file,
                line,
                found: fields.len(),
                expected: cols.len(),
            });
        }
        let mut v = Vec::with_capacity(fields.len());
        for (c, (f, name)) in fields.iter().zip(cols).enumerate() {
            match f.parse::<f64>() {
                Ok(x) if x.is_finite() => v.push(x),
                _ => {
                    return Err(OfflineError::Field {
                        file,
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
            return Err(OfflineError::TimeOrder { file, line, t });
        }
        last_t = t;
        out.push((line, v));
    }
    Ok(out)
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

/// Runs the core over recorded inputs and returns the output CSV.
pub fn track(
    detections_csv: &str,
    machine_csv: &str,
    kin: Kinematics,
    cfg: CoreConfig,
) -> Result<String, OfflineError> {
    let dets = rows(detections_csv, "detections", DET_HEADER, &DET_COLS, 1)?;
    let mach = rows(machine_csv, "machine", MACH_HEADER, &MACH_COLS, usize::MAX)?;
    let mut core = std::boxed::Box::new(SafetyCore::new(cfg, kin));
    let mut out = String::from(OUT_HEADER);
    out.push('\n');
    let mut mi = 0usize;
    let mut di = 0usize;
    let mut frame: std::boxed::Box<DetectionList> =
        std::boxed::Box::new(bytemuck::Zeroable::zeroed());
    let mut seq = 0u64;
    while di < dets.len() {
        let t = dets
            .get(di)
            .and_then(|(_, v)| v.first())
            .copied()
            .unwrap_or(0.0);
        // every machine row up to this frame
        while let Some((_, m)) = mach.get(mi) {
            if m.first().copied().unwrap_or(0.0) > t {
                break;
            }
            let mut s = MachineState::default();
            s.header.time_of_validity_ns = ns(m.first().copied().unwrap_or(0.0));
            s.header.sequence = mi as u64;
            s.stroke_m = [col(m, 1), col(m, 2), col(m, 3)];
            s.swing_rad = (col(m, 4)).rem_euclid(core::f32::consts::TAU);
            s.swing_rate_rad_s = col(m, 5);
            let _ = core.on_machine_state(&s); // a refused row shows as a fault in `level`
            mi = mi.saturating_add(1);
        }
        frame.header.time_of_validity_ns = ns(t);
        frame.header.sequence = seq;
        seq = seq.wrapping_add(1);
        let mut n = 0usize;
        while let Some((_, v)) = dets.get(di) {
            if v.first().copied() != Some(t) {
                break;
            }
            if v.len() == DET_COLS.len() {
                if n >= DETECTION_CAPACITY {
                    return Err(OfflineError::Capacity {
                        t,
                        n: n.saturating_add(1),
                        cap: DETECTION_CAPACITY,
                    });
                }
                if let Some(b) = frame.boxes.get_mut(n) {
                    *b = Detection {
                        x_m: col(v, 1),
                        y_m: col(v, 2),
                        z_m: col(v, 3),
                        l_m: col(v, 4),
                        w_m: col(v, 5),
                        h_m: col(v, 6),
                        point_count: 0,
                        yaw_rad: 0.0,
                    };
                }
                n = n.saturating_add(1);
            }
            di = di.saturating_add(1);
        }
        frame.count = n as u32;
        let _ = core.on_detections(&frame);
        let d = core.step(ns(t));
        for r in core.rated() {
            let _ = write!(out, "{t:.6},{}", r.id);
            out.push_str(match r.state {
                TrackState::Tentative => ",tentative",
                TrackState::Confirmed => ",confirmed",
                TrackState::Coasting => ",coasting",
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
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::config::MachineConfig;
    use std::string::ToString;

    fn kin() -> Kinematics {
        Kinematics::new(&MachineConfig::thesis_default().expect("cfg")).expect("kin")
    }

    fn inputs() -> (String, String) {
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
                let _ = writeln!(m, "{tm:.2},0.1,0.1,0.1,{:.4},0.2", 0.2 * tm);
            }
        }
        (d, m)
    }

    #[test]
    fn same_inputs_same_bytes() {
        let (d, m) = inputs();
        let a = track(&d, &m, kin(), CoreConfig::default()).expect("run");
        let b = track(&d, &m, kin(), CoreConfig::default()).expect("run");
        assert_eq!(a, b);
        assert!(a.lines().count() > 100, "{a}");
        assert!(a.lines().any(|l| l.contains(",confirmed,")), "{a}");
        assert!(a.starts_with(OUT_HEADER));
    }

    #[test]
    fn malformed_input_names_line_and_column() {
        let (d, m) = inputs();
        let bad = d.replacen("0.5,0.5,1.8", "0.5,NaN,1.8", 1);
        let e = track(&bad, &m, kin(), CoreConfig::default()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "detections line 2: column 6 (w_m) = `NaN` is not a finite number"
        );
        let e = track("t,x\n", &m, kin(), CoreConfig::default()).unwrap_err();
        assert!(matches!(e, OfflineError::Header { .. }));
        let short = m.replacen("0.1,0.1,0.1", "0.1,0.1", 1);
        let e = track(&d, &short, kin(), CoreConfig::default()).unwrap_err();
        assert!(
            matches!(
                e,
                OfflineError::Width {
                    file: "machine",
                    line: 2,
                    found: 5,
                    expected: 6
                }
            ),
            "{e}"
        );
    }
}
