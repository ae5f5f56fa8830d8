//! The six-segment experiment of thesis 6.6 (fig. 5.17, tables 6.3-6.4) read back from a run:
//! per material patch of the scenario, the LiDAR intensity of its cells in the mapping
//! process's 5D map, the force index and digging depth at the contact the mapping process
//! found in it, and the class the map gives its dug cells — set beside the thesis' numbers,
//! ranked, and checked as the thesis reads them:
//!
//! - table 6.3: sand has the highest intensity; for the three laid-on materials (sand, sand +
//!   soil, soil) intensity, head force and net force rank alike ("linearly proportional");
//! - table 6.4: for the natural grounds the digging depth ranks as the net and head forces
//!   (deeper digs meet more resistance), while intensity does not say anything about it;
//! - with a classifier trained from a labelled survey (a different run, see `hil labels`),
//!   each segment's cells with every index (intensity and a dig's force) get its survey class.
//!
//! Everything here reads files the processes wrote (`mapping/map5d.csv`, `mapping/digs.jsonl`)
//! and the scenario's ground truth; nothing is taken from the simulator's internals.

use crate::scenario::Scenario;
use crate::verdicts::{verdict, Outcome, Verdict};
use serde::Serialize;

/// Table 6.3/6.4 as printed: name, intensity, head force N, net force N, depth m (6.4 only).
pub const THESIS: [(&str, f64, f64, f64, Option<f64>); 6] = [
    ("sand", 70.0, 3205.0, 2050.0, None),
    ("sand + soil", 22.0, 3200.0, 2000.0, None),
    ("soil", 14.0, 3100.0, 1900.0, None),
    ("natural ground 1", 36.0, 3125.0, 1900.0, Some(-0.55)),
    ("natural ground 2", 28.0, 3390.0, 2250.0, Some(-0.65)),
    ("natural ground 3", 22.0, 3180.0, 2200.0, Some(-0.58)),
];

/// Why a run's mapping files cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum MaterialsError {
    /// A file is missing or unreadable.
    #[error("{path}: {source}; did the mapping process run with --out-dir?")]
    Read {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file's content is not what mapping writes.
    #[error("{path} line {line}: {what}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// A run folder's scenario file cannot be loaded (the error names it).
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioError),
}

/// What [`labels_of_runs`] read from one run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunLabels {
    /// Its map file.
    pub map_path: std::path::PathBuf,
    /// The map's cells.
    pub cells: usize,
    /// The labelled rows taken from it.
    pub rows: usize,
}

/// The labelled rows ([`labels`]) of several `hil run` folders (each with `scenario.toml` and
/// `mapping/map5d.csv`) as one CSV with one header, and what each run gave.
pub fn labels_of_runs(
    runs: &[std::path::PathBuf],
) -> Result<(String, Vec<RunLabels>), MaterialsError> {
    let mut all = String::new();
    let mut each = Vec::with_capacity(runs.len());
    for run in runs {
        let sc = Scenario::load(&run.join("scenario.toml").display().to_string())?;
        let map_path = run.join("mapping").join("map5d.csv");
        let shown = map_path.display().to_string();
        let text = std::fs::read_to_string(&map_path).map_err(|source| MaterialsError::Read {
            path: format!("{shown} (was it a run with material patches?)"),
            source,
        })?;
        let map = read_map(&text, &shown)?;
        let rows = labels(&sc, &map);
        append_rows(&mut all, &rows);
        each.push(RunLabels {
            map_path,
            cells: map.len(),
            rows: rows.lines().count().saturating_sub(1),
        });
    }
    Ok((all, each))
}

/// Appends a CSV to `all`, its header only when `all` is empty (the first run's).
fn append_rows(all: &mut String, csv: &str) {
    if all.is_empty() {
        all.push_str(csv);
    } else {
        all.push_str(csv.split_once('\n').map_or("", |(_, body)| body));
    }
}

/// One cell of `map5d.csv`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MapRow {
    /// Cell centre, m.
    pub xy_m: [f32; 2],
    /// Intensity, head force N, net force N, depth m, reflectance (None: not measured).
    pub features: [Option<f64>; 5],
    /// Class and its probability.
    pub class: Option<(String, f64)>,
}

/// A digging contact from `digs.jsonl`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, Serialize)]
pub struct ContactRow {
    /// Tip position, m.
    pub position_m: [f32; 3],
    /// N.
    pub head_force_n: f32,
    /// N.
    pub net_force_n: f32,
    /// m (negative below the ground level).
    pub depth_m: f32,
}

/// Reads `map5d.csv` (header-addressed columns, `cloud_io::table`).
pub fn read_map(text: &str, path: &str) -> Result<Vec<MapRow>, MaterialsError> {
    let bad = |line: usize, what: String| MaterialsError::Parse {
        path: path.into(),
        line,
        what,
    };
    let t = cloud_io::table::Table::parse(text)
        .ok_or_else(|| bad(1, "empty file, no header".into()))?;
    let col = |n: &str| {
        t.column(n)
            .ok_or_else(|| bad(1, format!("no `{n}` column in `{}`", t.header)))
    };
    let ix = [col("x_m")?, col("y_m")?];
    // the mapping process's columns (docs/mapping.md), read by name
    let names = [
        "intensity",
        "head_force_n",
        "net_force_n",
        "depth_m",
        "reflectance",
    ];
    let fx = [
        col(names[0])?,
        col(names[1])?,
        col(names[2])?,
        col(names[3])?,
        col(names[4])?,
    ];
    let (cc, cp) = (col("class")?, col("class_prob")?);
    let mut rows = Vec::new();
    for row in t.rows() {
        let num = |k: usize, name: &str| {
            row.optional_number(k, name)
                .map_err(|e| bad(e.line, e.what))
        };
        let x = num(ix[0], "x_m")?.ok_or_else(|| bad(row.line, "no x_m".into()))?;
        let y = num(ix[1], "y_m")?.ok_or_else(|| bad(row.line, "no y_m".into()))?;
        let mut features = [None; 5];
        for (slot, (k, n)) in features.iter_mut().zip(fx.iter().zip(names)) {
            *slot = num(*k, n)?;
        }
        let class = match (row.field(cc), num(cp, "class_prob")?) {
            ("", _) => None,
            (c, Some(p)) => Some((c.to_string(), p)),
            (c, None) => return Err(bad(row.line, format!("class `{c}` without class_prob"))),
        };
        rows.push(MapRow {
            xy_m: [x as f32, y as f32],
            features,
            class,
        });
    }
    Ok(rows)
}

/// Reads the contacts of `digs.jsonl` (digs without a contact are skipped).
pub fn read_contacts(text: &str, path: &str) -> Result<Vec<ContactRow>, MaterialsError> {
    #[derive(serde::Deserialize)]
    struct Line {
        contact: Option<ContactRow>,
    }
    let mut out = Vec::new();
    for (i, l) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let v: Line = serde_json::from_str(l).map_err(|e| MaterialsError::Parse {
            path: path.into(),
            line: i + 1,
            what: e.to_string(),
        })?;
        out.extend(v.contact);
    }
    Ok(out)
}

/// One segment's figures.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Segment {
    /// Patch name.
    pub name: String,
    /// Survey class.
    pub label: String,
    /// Median intensity of the patch's cells (None: the LiDAR saw none).
    pub intensity: Option<f64>,
    /// Cells with an intensity.
    pub intensity_cells: usize,
    /// The simulated VLP-16's mean noiseless reading of its returns from the patch, counts
    /// (the patch's reflectance through incidence and range: the truth for `intensity`).
    pub sensor_reading: Option<f64>,
    /// Median reflectance (intensity over the cosine of incidence) of the patch's cells.
    pub reflectance: Option<f64>,
    /// The simulated VLP-16's noiseless reading of the patch seen square-on (its reflectance
    /// through the range alone: the truth for `reflectance`).
    pub sensor_square_on: Option<f64>,
    /// Contacts found on the patch.
    pub contacts: usize,
    /// Mean over those contacts: head force N, net force N, depth m.
    pub head_force_n: Option<f64>,
    /// N.
    pub net_force_n: Option<f64>,
    /// m.
    pub depth_m: Option<f64>,
    /// The class most of the patch's cells with every index (intensity and a dig's force)
    /// got, with the share of those cells and their mean probability.
    pub class: Option<(String, f64, f64)>,
    /// Cells with every index classified.
    pub classified_cells: usize,
    /// The thesis' row, when the name is one of table 6.3's.
    pub thesis: Option<[Option<f64>; 4]>,
}

/// The experiment.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MaterialsReport {
    /// Per segment, in the scenario's order.
    pub segments: Vec<Segment>,
    /// Whether the map carried classes (a classifier was trained).
    pub classified: bool,
}

/// The median: the patch's own value, whatever share of its edge cells also caught returns
/// from the ground beside it (the simulator's truth takes the same statistic).
pub fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => v.get(n / 2).copied(),
        _ => Some(0.5 * (v.get(n / 2 - 1)? + v.get(n / 2)?)),
    }
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

/// The segments' figures from the map and the contacts; `sensor_readings` and
/// `sensor_square_on` are the simulator's readings per patch (in the scenario's order).
pub fn analyse(
    sc: &Scenario,
    map: &[MapRow],
    contacts: &[ContactRow],
    sensor_readings: &[Option<f64>],
    sensor_square_on: &[Option<f64>],
) -> MaterialsReport {
    let segments = sc
        .material
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let cells: Vec<&MapRow> = map.iter().filter(|r| m.contains(r.xy_m)).collect();
            let inten: Vec<f64> = cells.iter().filter_map(|r| r.features[0]).collect();
            let refl: Vec<f64> = cells.iter().filter_map(|r| r.features[4]).collect();
            let mine: Vec<&ContactRow> = contacts
                .iter()
                .filter(|c| m.contains([c.position_m[0], c.position_m[1]]))
                .collect();
            // the cells with every index: a LiDAR reflectance and the force of a dig (the
            // thesis tells soil from natural ground 1 by intensity alone: their forces are
            // alike)
            let dug: Vec<&(String, f64)> = cells
                .iter()
                .filter(|r| r.features[4].is_some() && r.features[2].is_some())
                .filter_map(|r| r.class.as_ref())
                .collect();
            let mut votes: Vec<(&str, usize, f64)> = Vec::new();
            for (c, p) in &dug {
                match votes.iter_mut().find(|v| v.0 == c.as_str()) {
                    Some(v) => {
                        v.1 += 1;
                        v.2 += p;
                    }
                    None => votes.push((c.as_str(), 1, *p)),
                }
            }
            let class = votes.iter().max_by_key(|v| v.1).map(|v| {
                (
                    v.0.to_string(),
                    v.1 as f64 / dug.len() as f64,
                    v.2 / v.1 as f64,
                )
            });
            Segment {
                name: m.name.clone(),
                label: m.label().to_string(),
                intensity: median(inten.clone()),
                intensity_cells: inten.len(),
                sensor_reading: sensor_readings.get(k).copied().flatten(),
                reflectance: median(refl),
                sensor_square_on: sensor_square_on.get(k).copied().flatten(),
                contacts: mine.len(),
                head_force_n: mean(mine.iter().map(|c| f64::from(c.head_force_n))),
                net_force_n: mean(mine.iter().map(|c| f64::from(c.net_force_n))),
                depth_m: mean(mine.iter().map(|c| f64::from(c.depth_m))),
                class,
                classified_cells: dug.len(),
                thesis: THESIS
                    .iter()
                    .find(|t| t.0 == m.name)
                    .map(|t| [Some(t.1), Some(t.2), Some(t.3), t.4]),
            }
        })
        .collect();
    MaterialsReport {
        segments,
        classified: map.iter().any(|r| r.class.is_some()),
    }
}

/// Indices of `v` from largest to smallest; None when a value is missing (nothing to rank).
fn order(v: &[Option<f64>]) -> Option<Vec<usize>> {
    let vals: Vec<f64> = v.iter().copied().collect::<Option<Vec<f64>>>()?;
    let mut i: Vec<usize> = (0..vals.len()).collect();
    i.sort_by(|&a, &b| vals[b].total_cmp(&vals[a]));
    Some(i)
}

fn names_of(s: &[&Segment], idx: &Option<Vec<usize>>) -> String {
    idx.as_ref().map_or_else(
        || "not measured on every segment".to_string(),
        |i| names(s, i),
    )
}

/// Whether three rankings exist and agree.
fn alike(a: &Option<Vec<usize>>, b: &Option<Vec<usize>>, c: &Option<Vec<usize>>) -> bool {
    a.is_some() && a == b && b == c
}

fn names(s: &[&Segment], idx: &[usize]) -> String {
    idx.iter()
        .filter_map(|&i| s.get(i).map(|x| x.name.as_str()))
        .collect::<Vec<_>>()
        .join(" > ")
}

/// A segment's intensity in the map may differ from the sensor's mean reading of the patch by
/// this share (or [`INTENSITY_SLACK_COUNTS`], whichever is more): the map's is the median of
/// its cells' means, the sensor's the mean over returns, and near cells catch more returns at
/// steeper incidence.
pub const INTENSITY_SLACK: f64 = 0.1;
/// … or this many counts (the whole counts the VLP-16 reports, and their noise).
pub const INTENSITY_SLACK_COUNTS: f64 = 2.0;

/// A segment's reflectance in the map may differ from the sensor's square-on reading of the
/// patch by this share (or [`INTENSITY_SLACK_COUNTS`], whichever is more): on top of the
/// intensity's differences, the map's cosine comes from the normal of 5 cm cells of stereo
/// heights, the sensor's from the true surface.
pub const REFLECTANCE_SLACK: f64 = 0.15;

/// Compared, not judged: the simulator's soil mechanics and reflectances come from the
/// literature, not from the thesis' table, so its ranking need not come out as the thesis'.
fn compared(name: &str, as_thesis: bool, detail: String) -> Verdict {
    Verdict {
        name: name.into(),
        outcome: Outcome::NotChecked,
        detail: format!(
            "compared with the thesis, not judged (the physics is not tuned to its table): {} the thesis' ranking; {detail}",
            if as_thesis { "as" } else { "unlike" }
        ),
    }
}

/// Whether every segment's figure in the map (`pick`'s first) is within `slack` of the
/// sensor's truth (its second), or [`INTENSITY_SLACK_COUNTS`], whichever is more; a figure or
/// truth missing fails.
fn reading_verdict(
    name: &str,
    r: &MaterialsReport,
    pick: impl Fn(&Segment) -> (Option<f64>, Option<f64>),
    slack: f64,
) -> Verdict {
    let off: Vec<String> = r
        .segments
        .iter()
        .filter_map(|s| match pick(s) {
            (Some(i), Some(t)) if (i - t).abs() <= (slack * t).max(INTENSITY_SLACK_COUNTS) => None,
            (i, t) => Some(format!("{}: map {i:.1?} vs sensor {t:.1?}", s.name)),
        })
        .collect();
    verdict(
        name,
        off.is_empty() && !r.segments.is_empty(),
        if off.is_empty() {
            r.segments
                .iter()
                .map(|s| {
                    let (i, t) = pick(s);
                    format!(
                        "{} {:.1} vs {:.1}",
                        s.name,
                        i.unwrap_or(f64::NAN),
                        t.unwrap_or(f64::NAN)
                    )
                })
                .collect::<Vec<_>>()
                .join("; ")
        } else {
            format!(
                "off by more than {:.0} % or {INTENSITY_SLACK_COUNTS} counts: {}",
                slack * 100.0,
                off.join("; ")
            )
        },
    )
}

/// The checks of the materials run: every segment mapped, each intensity against the sensor's
/// truth, the brightest material brightest, the survey's classes; tables 6.3-6.4's rankings
/// set beside the thesis' (see [`compared`]).
pub fn verdicts(r: &MaterialsReport) -> Vec<Verdict> {
    let mut out = Vec::new();
    let seg = |n: &str| r.segments.iter().find(|s| s.name == n);
    let missing: Vec<&str> = r
        .segments
        .iter()
        .filter(|s| s.intensity.is_none() || s.net_force_n.is_none())
        .map(|s| s.name.as_str())
        .collect();
    out.push(verdict(
        "every segment has an intensity and a digging contact in the 5D map",
        missing.is_empty() && !r.segments.is_empty(),
        if missing.is_empty() {
            format!("{} segments", r.segments.len())
        } else {
            format!("missing for: {}", missing.join(", "))
        },
    ));
    out.push(reading_verdict(
        "each segment's intensity in the 5D map is the simulated sensor's reading of it",
        r,
        |s| (s.intensity, s.sensor_reading),
        INTENSITY_SLACK,
    ));
    out.push(reading_verdict(
        "each segment's reflectance in the 5D map is the simulated sensor's square-on reading of it",
        r,
        |s| (s.reflectance, s.sensor_square_on),
        REFLECTANCE_SLACK,
    ));
    let all: Vec<&Segment> = r.segments.iter().collect();
    let by_i = order(&all.iter().map(|s| s.intensity).collect::<Vec<_>>());
    out.push(verdict(
        "sand has the highest LiDAR intensity (table 6.3)",
        by_i.as_ref()
            .and_then(|o| o.first())
            .and_then(|&i| all.get(i))
            .is_some_and(|s| s.name == "sand"),
        format!("intensity: {}", names_of(&all, &by_i)),
    ));
    let laid: Vec<&Segment> = ["sand", "sand + soil", "soil"]
        .iter()
        .filter_map(|n| seg(n))
        .collect();
    if laid.len() == 3 {
        let i = order(&laid.iter().map(|s| s.intensity).collect::<Vec<_>>());
        let h = order(&laid.iter().map(|s| s.head_force_n).collect::<Vec<_>>());
        let n = order(&laid.iter().map(|s| s.net_force_n).collect::<Vec<_>>());
        out.push(compared(
            "sand, sand + soil, soil: intensity, head force and net force rank alike (table 6.3)",
            alike(&i, &h, &n),
            format!(
                "intensity {}; head force {}; net force {}",
                names_of(&laid, &i),
                names_of(&laid, &h),
                names_of(&laid, &n)
            ),
        ));
    }
    let natural: Vec<&Segment> = ["natural ground 1", "natural ground 2", "natural ground 3"]
        .iter()
        .filter_map(|n| seg(n))
        .collect();
    if natural.len() == 3 {
        // deeper first: the most negative depth ranks highest
        let d = order(
            &natural
                .iter()
                .map(|s| s.depth_m.map(|v| -v))
                .collect::<Vec<_>>(),
        );
        let h = order(&natural.iter().map(|s| s.head_force_n).collect::<Vec<_>>());
        let n = order(&natural.iter().map(|s| s.net_force_n).collect::<Vec<_>>());
        out.push(compared(
            "natural grounds: digging depth ranks as net and head force (table 6.4)",
            alike(&d, &h, &n),
            format!(
                "depth {}; net force {}; head force {}",
                names_of(&natural, &d),
                names_of(&natural, &n),
                names_of(&natural, &h)
            ),
        ));
    }
    if r.classified {
        let wrong: Vec<String> = r
            .segments
            .iter()
            .filter(|s| s.class.as_ref().is_none_or(|c| c.0 != s.label))
            .map(|s| {
                format!(
                    "{} → {}",
                    s.name,
                    s.class.as_ref().map_or("nothing", |c| c.0.as_str())
                )
            })
            .collect();
        out.push(verdict(
            "each segment's cells with every index get its survey class",
            wrong.is_empty(),
            if wrong.is_empty() {
                r.segments
                    .iter()
                    .map(|s| {
                        let (c, share, p) = s.class.clone().unwrap_or_default();
                        format!(
                            "{}: {c} ({:.0} % of cells, p {p:.2})",
                            s.name,
                            share * 100.0
                        )
                    })
                    .collect::<Vec<_>>()
                    .join("; ")
            } else {
                format!("misclassified: {}", wrong.join(", "))
            },
        ));
    } else {
        out.push(Verdict {
            name: "each segment's cells with every index get its survey class".into(),
            outcome: Outcome::NotChecked,
            detail: "no classifier: the scenario names no labelled survey (`train`)".into(),
        });
    }
    out
}

/// The table printed after a run: ours beside the thesis'.
pub fn table(r: &MaterialsReport) -> String {
    let f = |v: Option<f64>, p: usize| v.map_or("—".to_string(), |x| format!("{x:.p$}"));
    let mut s = String::from(
        "segment              intensity (sensor)  reflectance (sensor)  head force N  net force N  depth m   class (share, p)          | thesis: intensity  head N  net N  depth m\n",
    );
    for g in &r.segments {
        let class = g.class.as_ref().map_or("—".to_string(), |(c, share, p)| {
            format!("{c} ({:.0} %, {p:.2})", share * 100.0)
        });
        let t = g.thesis.unwrap_or([None; 4]);
        s.push_str(&format!(
            "{:<20} {:>9} {:>8} {:>11} {:>8} {:>13} {:>12} {:>8}   {:<25} | {:>17} {:>7} {:>6} {:>8}\n",
            g.name,
            f(g.intensity, 1),
            format!("({})", f(g.sensor_reading, 1)),
            f(g.reflectance, 1),
            format!("({})", f(g.sensor_square_on, 1)),
            f(g.head_force_n, 0),
            f(g.net_force_n, 0),
            f(g.depth_m, 3),
            class,
            f(t[0], 0),
            f(t[1], 0),
            f(t[2], 0),
            f(t[3], 2),
        ));
    }
    s
}

/// Labelled rows for the classifier from a run's map: every cell on a patch with a feature,
/// labelled with the patch's survey class
/// (`class,reflectance,head_force_n,net_force_n,depth_m`). The raw intensity is left out: it
/// is the reflectance times the cosine of incidence, so the classifier would count the same
/// evidence twice, and the cosine (how the trench wall faces the sensor) says nothing of the
/// material.
pub fn labels(sc: &Scenario, map: &[MapRow]) -> String {
    let mut s = String::from("class,reflectance,head_force_n,net_force_n,depth_m\n");
    let v = |o: Option<f64>| o.map_or(String::new(), |x| format!("{x:.4}"));
    for r in map {
        if r.features[1..].iter().all(Option::is_none) {
            continue;
        }
        if let Some(m) = sc.material.iter().rev().find(|m| m.contains(r.xy_m)) {
            s.push_str(&format!(
                "{},{},{},{},{}\n",
                m.label(),
                v(r.features[4]),
                v(r.features[1]),
                v(r.features[2]),
                v(r.features[3])
            ));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_runs_rows_share_one_header() {
        let mut all = String::new();
        super::append_rows(&mut all, "h\n1\n2\n");
        super::append_rows(&mut all, "h\n3\n");
        super::append_rows(&mut all, "h\n");
        assert_eq!(all, "h\n1\n2\n3\n");
    }

    use super::*;

    fn scenario() -> Scenario {
        Scenario::load("materials").expect("shipped")
    }

    /// A map with the thesis' own numbers on each patch's centre cell reproduces the thesis'
    /// readings; swapping two forces breaks exactly the verdict that depends on them.
    #[test]
    fn thesis_numbers_pass_and_a_swap_fails() {
        let sc = scenario();
        let mut map = Vec::new();
        let mut contacts = Vec::new();
        for (m, t) in sc.material.iter().zip(THESIS) {
            map.push(MapRow {
                xy_m: m.center_m,
                features: [Some(t.1), Some(t.2), Some(t.3), t.4, Some(t.1)],
                class: Some((m.label().to_string(), 0.9)),
            });
            contacts.push(ContactRow {
                position_m: [m.center_m[0], m.center_m[1], -0.1],
                head_force_n: t.2 as f32,
                net_force_n: t.3 as f32,
                depth_m: t.4.unwrap_or(-0.1) as f32,
            });
        }
        // the sensor read each patch as the thesis' intensity (within the slack below)
        let truth: Vec<Option<f64>> = THESIS.iter().map(|t| Some(t.1 + 1.5)).collect();
        let r = analyse(&sc, &map, &contacts, &truth, &truth);
        let v = verdicts(&r);
        let judged: Vec<&Verdict> = v
            .iter()
            .filter(|x| x.outcome != Outcome::NotChecked)
            .collect();
        assert!(judged.iter().all(|x| x.outcome == Outcome::Pass), "{v:#?}");
        assert_eq!(judged.len(), 5, "{v:#?}");
        // the thesis' own numbers rank as the thesis: compared, and said to be alike
        for name in ["rank alike (table 6.3)", "table 6.4"] {
            let x = v.iter().find(|x| x.name.contains(name)).expect("verdict");
            assert_eq!(x.outcome, Outcome::NotChecked, "{x:?}");
            assert!(x.detail.contains(": as the thesis"), "{x:?}");
        }
        assert!(table(&r).contains("natural ground 2"));
        // swap the net forces of natural grounds 1 and 2: table 6.4 is then unlike the thesis,
        // and nothing judged fails for it
        let (a, b) = (contacts[3].net_force_n, contacts[4].net_force_n);
        contacts[3].net_force_n = b;
        contacts[4].net_force_n = a;
        let v = verdicts(&analyse(&sc, &map, &contacts, &truth, &truth));
        assert!(v.iter().all(|x| x.outcome != Outcome::Fail), "{v:#?}");
        let x = v
            .iter()
            .find(|x| x.name.contains("table 6.4"))
            .expect("verdict");
        assert!(x.detail.contains(": unlike the thesis"), "{x:?}");
        let failed_names = |v: &[Verdict]| -> Vec<String> {
            v.iter()
                .filter(|x| x.outcome == Outcome::Fail)
                .map(|x| x.name.clone())
                .collect()
        };
        // a segment whose map intensity is 3 counts (> 10 % of 22, > 2 counts) off the sensor's
        let mut off = truth.clone();
        off[1] = Some(THESIS[1].1 + 3.0);
        let v = verdicts(&analyse(&sc, &map, &contacts, &off, &truth));
        let failed = failed_names(&v);
        assert_eq!(
            failed,
            ["each segment's intensity in the 5D map is the simulated sensor's reading of it"]
        );
        // a reflectance 4 counts (> 15 % of 22) off the square-on reading fails its own verdict
        let mut off = truth.clone();
        off[1] = Some(THESIS[1].1 + 4.0);
        let v = verdicts(&analyse(&sc, &map, &contacts, &truth, &off));
        let failed = failed_names(&v);
        assert_eq!(failed, ["each segment's reflectance in the 5D map is the simulated sensor's square-on reading of it"]);
        // no contacts at all, no sensor truth: nothing passes by default
        let v = verdicts(&analyse(&sc, &map, &[], &[], &[]));
        for name in ["every segment", "sensor's reading", "square-on reading"] {
            let x = v.iter().find(|x| x.name.contains(name)).expect("verdict");
            assert_eq!(x.outcome, Outcome::Fail, "{x:?}");
        }
    }

    #[test]
    fn map_csv_and_contacts_are_read_and_errors_named() {
        let text = "x_m,y_m,height_m,intensity,head_force_n,net_force_n,depth_m,reflectance,class,class_prob\n\
                    1.341,-1.125,0.0,70,,,,75,sand,0.8\n1.0,0.0,0.0,,,,,,,\n";
        let m = read_map(text, "m.csv").expect("map");
        assert_eq!(m.len(), 2);
        assert_eq!(m[0].features[0], Some(70.0));
        assert_eq!(m[0].features[4], Some(75.0));
        assert_eq!(m[0].class, Some(("sand".into(), 0.8)));
        assert!(m[1].class.is_none());
        let e = read_map("x_m,y_m\n", "m.csv").unwrap_err().to_string();
        assert!(e.contains("intensity"), "{e}");
        let e = read_map(&text.replace("70", "x"), "m.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2"), "{e}");
        let c = read_contacts(
            "{\"dig\":1,\"contact\":{\"t_ns\":1,\"position_m\":[1,2,-0.1],\"head_force_n\":3000,\"net_force_n\":2000,\"depth_m\":-0.1}}\n{\"dig\":2,\"contact\":null}\n",
            "d.jsonl",
        )
        .expect("contacts");
        assert_eq!(c.len(), 1);
        assert!(read_contacts("{", "d.jsonl").is_err());
        let l = labels(&scenario(), &m);
        assert_eq!(l.lines().count(), 2, "{l}");
        assert!(
            l.lines()
                .nth(1)
                .is_some_and(|r| r.starts_with("sand,75.0000,")),
            "{l}"
        );
    }
}
