//! Tables 6.1 and 6.2 (thesis 6.4.3) from a run: the mapping process's own tables
//! (`mapping/progress.json`, written by `mapping run --planned-m3` after each dig with
//! `mapping::progress`) set beside the simulator's truth — the ground each dig cut
//! (`cut_per_dig_m3`) and the load its bucket carried away (`carried_per_dig_m3`; less than
//! the cut where soil ran out over the lip). Nothing here recomputes the stack's volumes; the
//! rates of the truth columns are the same ratios (accumulated volume over the planned one).

use serde::Serialize;

/// One row: accumulated volumes after a dig, m³, measured and true.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Row {
    /// Dig number, from 1.
    pub dig: u32,
    /// Accumulated ground volume (mapping), m³.
    pub ground_m3: f64,
    /// … the simulator's cut, m³.
    pub ground_truth_m3: f64,
    /// Accumulated bucket volume (mapping), m³.
    pub bucket_m3: f64,
    /// … the loads the simulated bucket carried, m³.
    pub bucket_truth_m3: f64,
    /// Mapping's ground − bucket, m³.
    pub difference_m3: f64,
    /// Table 6.2, mapping: ground rate (A), bucket rate (B), bucket-based ground rate (C).
    pub rates: [f64; 3],
    /// The truth's ground and bucket rates.
    pub truth_rates: [f64; 2],
}

/// The tables of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Tables {
    /// Planned volume, m³.
    pub planned_m3: f64,
    /// The ground-bucket offset mapping used for column C, m³.
    pub offset_m3: f64,
    /// Rows.
    pub rows: Vec<Row>,
}

/// Why the tables are not there.
#[derive(Debug, thiserror::Error)]
pub enum TablesError {
    /// The file is missing or unreadable.
    #[error("{path}: {source}; does the scenario give `planned_m3`?")]
    Read {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The content is not what mapping writes, or mapping wrote its reason.
    #[error("{path}: {what}")]
    Content {
        /// The file.
        path: String,
        /// What.
        what: String,
    },
}

/// Reads `progress.json` at `path` and sets the truth beside it.
pub fn read(
    path: &std::path::Path,
    cut_per_dig_m3: &[f64],
    carried_per_dig_m3: &[f64],
) -> Result<Tables, TablesError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| TablesError::Read {
        path: p.clone(),
        source,
    })?;
    let bad = |what: String| TablesError::Content {
        path: p.clone(),
        what,
    };
    let j: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    if let Some(e) = j.get("error").and_then(|e| e.as_str()) {
        return Err(bad(format!("mapping wrote no tables: {e}")));
    }
    let prog = j
        .get("progress")
        .ok_or_else(|| bad("no `progress`".into()))?;
    let num = |v: &serde_json::Value, k: &str| {
        v.get(k)
            .and_then(serde_json::Value::as_f64)
            .ok_or_else(|| bad(format!("no number `{k}`")))
    };
    let planned_m3 = num(prog, "planned_m3")?;
    let offset_m3 = num(prog, "offset_m3")?;
    let rows_in = prog
        .get("rows")
        .and_then(serde_json::Value::as_array)
        .ok_or_else(|| bad("no `progress.rows`".into()))?;
    let (mut cut, mut carried) = (0.0, 0.0);
    let mut rows = Vec::with_capacity(rows_in.len());
    for (i, r) in rows_in.iter().enumerate() {
        cut += cut_per_dig_m3.get(i).copied().unwrap_or(f64::NAN);
        carried += carried_per_dig_m3.get(i).copied().unwrap_or(f64::NAN);
        rows.push(Row {
            dig: i as u32 + 1,
            ground_m3: num(r, "ground_m3")?,
            ground_truth_m3: cut,
            bucket_m3: num(r, "bucket_m3")?,
            bucket_truth_m3: carried,
            difference_m3: num(r, "difference_m3")?,
            rates: [
                num(r, "ground_rate")?,
                num(r, "bucket_rate")?,
                num(r, "bucket_based_rate")?,
            ],
            truth_rates: [cut / planned_m3, carried / planned_m3],
        });
    }
    Ok(Tables {
        planned_m3,
        offset_m3,
        rows,
    })
}

/// Tables 6.1 and 6.2 as text, truth in brackets.
pub fn table(t: &Tables) -> String {
    let mut s = String::from(
        "table 6.1 (accumulated, m³; [simulator's truth]):\n  dig   ground [cut]        bucket [carried]    difference\n",
    );
    for r in &t.rows {
        s.push_str(&format!(
            "  {:>3}   {:.4} [{:.4}]     {:.4} [{:.4}]     {:.4}\n",
            r.dig, r.ground_m3, r.ground_truth_m3, r.bucket_m3, r.bucket_truth_m3, r.difference_m3
        ));
    }
    s.push_str(&format!(
        "table 6.2 (progress rates over the planned {:.3} m³; C = bucket + offset {:.4} m³; [truth]):\n  dig   A ground      B bucket      C bucket-based   A - C\n",
        t.planned_m3, t.offset_m3
    ));
    for r in &t.rows {
        let pct = |v: f64| v * 100.0;
        s.push_str(&format!(
            "  {:>3}   {:>4.1} % [{:>4.1}]  {:>4.1} % [{:>4.1}]  {:>4.1} %           {:>+5.1} %\n",
            r.dig,
            pct(r.rates[0]),
            pct(r.truth_rates[0]),
            pct(r.rates[1]),
            pct(r.truth_rates[1]),
            pct(r.rates[2]),
            pct(r.rates[0] - r.rates[2])
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file as mapping writes it: the truth accumulates beside the measured rows, and the
    /// truth's rates are its accumulated volumes over the planned one (0.02 / 0.1 = 20 %).
    #[test]
    fn the_truth_accumulates_beside_mappings_rows() {
        let dir = std::env::temp_dir().join(format!("hil-excavation-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let f = dir.join("progress.json");
        let row = |g: f64, b: f64| {
            serde_json::json!({"ground_m3": g, "bucket_m3": b, "difference_m3": g - b,
                "ground_rate": g / 0.1, "bucket_rate": b / 0.1, "bucket_based_rate": (b + 0.002) / 0.1})
        };
        let j = serde_json::json!({"progress": {"planned_m3": 0.1, "offset_m3": 0.002,
            "rows": [row(0.011, 0.009), row(0.021, 0.018)]}});
        std::fs::write(&f, j.to_string()).expect("write");
        let t = read(&f, &[0.01, 0.01], &[0.009, 0.008]).expect("tables");
        assert_eq!(t.rows.len(), 2);
        assert!((t.rows[1].ground_truth_m3 - 0.02).abs() < 1e-12);
        assert!((t.rows[1].bucket_truth_m3 - 0.017).abs() < 1e-12);
        assert!((t.rows[1].truth_rates[0] - 0.2).abs() < 1e-12);
        assert!(table(&t).contains("0.0210 [0.0200]"), "{}", table(&t));
        // mapping's own reason is passed on
        std::fs::write(&f, r#"{"error": "dig 2 has no bucket volume"}"#).expect("write");
        let e = read(&f, &[], &[]).unwrap_err().to_string();
        assert!(e.contains("dig 2 has no bucket volume"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
