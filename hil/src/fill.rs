//! Occlusion filling (thesis 5.2, 6.5) judged against the simulator: every cell the mapping
//! process gave a height from the bucket's path (`mapping/digs.jsonl` → `filled`: hidden from
//! the camera, or seen above where the bucket went) against the simulator's ground after that
//! dig (`ground_truth.csv`; a cell it never dug has the scenario's undug ground). The cells and
//! heights are the stack's, the truth the simulator's; nothing here is computed twice.

use crate::scenario::Scenario;
use crate::sim::scene::Scene;
use serde::Serialize;
use std::collections::HashMap;

/// One dig's filled cells against the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DigFill {
    /// Dig number, from 1.
    pub dig: u32,
    /// Cells hidden from the camera that took the bucket's height.
    pub hidden: u32,
    /// Cells seen above the bucket's path that were lowered to it.
    pub lowered: u32,
    /// Height error of the filled cells (filled − truth): mean, RMS, largest magnitude, m.
    pub error_m: [f64; 3],
    /// RMS of the hidden cells alone, m (None: none hidden).
    pub hidden_rms_m: Option<f64>,
    /// RMS of what the camera saw in the lowered cells against the truth, m: what the filling
    /// corrected (None: none lowered).
    pub seen_rms_m: Option<f64>,
}

/// Why the filling cannot be judged.
#[derive(Debug, thiserror::Error)]
pub enum FillError {
    /// A file is missing or unreadable.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A line is not what the writer writes.
    #[error("{path} line {line}: {what}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// What.
        what: String,
    },
}

fn key(xy: [f64; 2]) -> (i64, i64) {
    // cell centres on a 5 cm lattice at odd multiples of 2.5 cm: millimetres identify them
    (
        (xy[0] * 1000.0).round() as i64,
        (xy[1] * 1000.0).round() as i64,
    )
}

/// Reads the run folder `out` of scenario `sc`.
pub fn judge(sc: &Scenario, out: &std::path::Path) -> Result<Vec<DigFill>, FillError> {
    let read = |p: std::path::PathBuf| {
        std::fs::read_to_string(&p).map_err(|source| FillError::Read {
            path: p.display().to_string(),
            source,
        })
    };
    let truth_path = out.join(crate::sim::run::GROUND_TRUTH_FILE);
    let tp = truth_path.display().to_string();
    let mut truth: HashMap<(usize, (i64, i64)), f64> = HashMap::new();
    for (i, l) in read(truth_path)?.lines().enumerate().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let bad = |what: &str| FillError::Parse {
            path: tp.clone(),
            line: i + 1,
            what: what.into(),
        };
        if f.len() != 4 {
            return Err(bad("expected after_dig,x_m,y_m,z_m"));
        }
        let k: usize = f[0].parse().map_err(|_| bad("after_dig"))?;
        let v: Vec<f64> = f[1..]
            .iter()
            .map(|s| s.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| bad("a number"))?;
        truth.insert((k, key([v[0], v[1]])), v[2]);
    }
    let scene = Scene::new(sc);
    let digs_path = out.join("mapping").join("digs.jsonl");
    let dp = digs_path.display().to_string();
    let mut res = Vec::new();
    for (i, l) in read(digs_path)?.lines().enumerate() {
        let bad = |what: String| FillError::Parse {
            path: dp.clone(),
            line: i + 1,
            what,
        };
        let j: serde_json::Value = serde_json::from_str(l).map_err(|e| bad(e.to_string()))?;
        let dig = j["dig"].as_u64().ok_or_else(|| bad("no `dig`".into()))? as u32;
        let cells = j["filled"]
            .as_array()
            .ok_or_else(|| bad("no `filled` list".into()))?;
        let (mut errs, mut hidden_sq, mut seen_sq) = (Vec::new(), Vec::new(), Vec::new());
        for c in cells {
            let xy = [
                c["xy_m"][0].as_f64().ok_or_else(|| bad("xy_m".into()))?,
                c["xy_m"][1].as_f64().ok_or_else(|| bad("xy_m".into()))?,
            ];
            let z = c["z_m"].as_f64().ok_or_else(|| bad("z_m".into()))?;
            let t = truth
                .get(&(dig as usize, key(xy)))
                .copied()
                .unwrap_or_else(|| f64::from(scene.undug_height([xy[0] as f32, xy[1] as f32])));
            errs.push(z - t);
            match c["seen_m"].as_f64() {
                None => hidden_sq.push((z - t).powi(2)),
                Some(s) => seen_sq.push((s - t).powi(2)),
            }
        }
        let rms =
            |v: &[f64]| (!v.is_empty()).then(|| (v.iter().sum::<f64>() / v.len() as f64).sqrt());
        let n = errs.len().max(1) as f64;
        res.push(DigFill {
            dig,
            hidden: hidden_sq.len() as u32,
            lowered: seen_sq.len() as u32,
            error_m: [
                errs.iter().sum::<f64>() / n,
                (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
                errs.iter().fold(0.0f64, |m, e| m.max(e.abs())),
            ],
            hidden_rms_m: rms(&hidden_sq),
            seen_rms_m: rms(&seen_sq),
        });
    }
    Ok(res)
}

/// The filling per dig as text.
pub fn table(rows: &[DigFill]) -> String {
    let mut s = String::from(
        "occlusion filling from the bucket's path (5.2) against the simulator's ground:\n  dig  hidden  lowered  error mean / RMS / max (mm)   hidden RMS  seen RMS (before filling)\n",
    );
    let mm = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.1}", v * 1e3));
    for r in rows {
        s.push_str(&format!(
            "  {:>3}  {:>6}  {:>7}  {:>+6.1} / {:>5.1} / {:>5.1}            {:>6}      {:>6}\n",
            r.dig,
            r.hidden,
            r.lowered,
            r.error_m[0] * 1e3,
            r.error_m[1] * 1e3,
            r.error_m[2] * 1e3,
            mm(r.hidden_rms_m),
            mm(r.seen_rms_m)
        ));
    }
    s
}
