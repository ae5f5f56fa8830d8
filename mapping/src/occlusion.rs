//! Occlusion filling from the bucket trajectory (thesis 5.2, 6.5).
//!
//! 1. Which cells of the exteroceptive map are *occluded* — hidden behind a pile (or anything
//!    else standing in the grid) as seen from the sensor — as opposed to merely never scanned:
//!    a ray from the sensor to the cell's ground, walked cell by cell over the grid (Amanatides
//!    & Woo's traversal), is blocked where an observed cell's highest point rises above it.
//!    The unknown cell is taken at the ground level of the map (the median observed height):
//!    if ground at that level is hidden, a dug cell below it is hidden too.
//! 2. The bucket sweep: the tip (P3-1) from the LVDT strokes through safety-core's kinematics
//!    (the same code as the safety path), the swing from the encoder, widened across the
//!    bucket (0.381 m: three lines, left edge, centre, right edge, 5.2.2.3) and triangulated
//!    between consecutive samples; each cell keeps the lowest height the bucket passed at.
//! 3. The merge (6.5.2): where the bucket passed below the ground around (the reference: the
//!    mean of the observed cells nearby in the map from before the dig), the ground is at most that height; sweep samples in
//!    the air are not ground and are left out. Each cell says where its height came from.

use crate::grid::{ElevationGrid, GridSpec};
use ipc_schema::msg::MachineState;
use machine_model::kinematics::{Kinematics, KinematicsError};

/// Visibility of a cell from the sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Visibility {
    /// Observed.
    Observed,
    /// Not observed, and hidden behind something taller on the way from the sensor.
    Occluded,
    /// Not observed although in plain view (out of range, no return, not yet scanned).
    Unseen,
}

/// Where a cell's height comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Source {
    /// No height.
    None,
    /// The sensor (LiDAR, stereo).
    Exteroceptive,
    /// The bucket trajectory (machine state).
    Proprioceptive,
    /// Both: the sensor saw it and the bucket passed.
    Both,
}

/// The visibility of every cell of `grid` from a sensor at `sensor_m` (same frame).
pub fn visibility(grid: &ElevationGrid, sensor_m: [f32; 3]) -> Vec<Visibility> {
    let spec = *grid.spec();
    let cells = grid.cells();
    let mut heights: Vec<f32> = cells
        .iter()
        .filter(|c| c.observed())
        .map(|c| c.mean_m)
        .collect();
    heights.sort_by(f32::total_cmp);
    let ground = heights.get(heights.len() / 2).copied().unwrap_or(0.0);
    let mut out = Vec::with_capacity(cells.len());
    for (k, c) in cells.iter().enumerate() {
        if c.observed() {
            out.push(Visibility::Observed);
            continue;
        }
        let (x, y) = centre(&spec, k);
        let blocked = walk(&spec, [sensor_m[0], sensor_m[1]], [x, y], |j, t| {
            // the ray's height where it crosses cell j (t: share of the way to the target)
            let z = sensor_m[2] + (ground - sensor_m[2]) * t;
            cells
                .get(j)
                .is_some_and(|o| o.observed() && o.max_m > z + 0.02)
        });
        out.push(if blocked {
            Visibility::Occluded
        } else {
            Visibility::Unseen
        });
    }
    out
}

fn centre(spec: &GridSpec, k: usize) -> (f32, f32) {
    (
        spec.origin_m[0] + ((k % spec.cols) as f32 + 0.5) * spec.cell_m,
        spec.origin_m[1] + ((k / spec.cols) as f32 + 0.5) * spec.cell_m,
    )
}

/// Walks the cells from `a` to `b` (exclusive of `b`'s cell), calling `hit(cell, t)` with the
/// share t ∈ [0, 1) of the way at the cell's entry; true as soon as `hit` is.
fn walk(
    spec: &GridSpec,
    a: [f32; 2],
    b: [f32; 2],
    mut hit: impl FnMut(usize, f32) -> bool,
) -> bool {
    let cs = spec.cell_m;
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len = (dx * dx + dy * dy).sqrt();
    if len < cs {
        return false;
    }
    let cell = |p: [f32; 2]| {
        (
            ((p[0] - spec.origin_m[0]) / cs).floor() as i64,
            ((p[1] - spec.origin_m[1]) / cs).floor() as i64,
        )
    };
    let (mut i, mut j) = cell(a);
    let (ti, tj) = cell(b);
    let (si, sj) = (dx.signum() as i64, dy.signum() as i64);
    // distance (in t) to the next vertical / horizontal cell boundary, and per cell
    let next = |c: i64, s: i64, o: f32, p: f32, d: f32| -> f32 {
        if d == 0.0 {
            f32::INFINITY
        } else {
            let edge = o + (c + i64::from(s > 0)) as f32 * cs;
            (edge - p) / d
        }
    };
    let mut tx = next(i, si, spec.origin_m[0], a[0], dx);
    let mut ty = next(j, sj, spec.origin_m[1], a[1], dy);
    let (dtx, dty) = (
        if dx == 0.0 {
            f32::INFINITY
        } else {
            cs / dx.abs()
        },
        if dy == 0.0 {
            f32::INFINITY
        } else {
            cs / dy.abs()
        },
    );
    let mut t = 0.0f32;
    // bounded: at most the cells between the two ends
    let steps = ((ti - i).abs() + (tj - j).abs() + 2) as usize;
    for _ in 0..steps {
        if (i, j) == (ti, tj) {
            return false;
        }
        if i >= 0 && j >= 0 && (i as usize) < spec.cols && (j as usize) < spec.rows {
            let k = j as usize * spec.cols + i as usize;
            if hit(k, t) {
                return true;
            }
        }
        if tx < ty {
            t = tx;
            tx += dtx;
            i += si;
        } else {
            t = ty;
            ty += dty;
            j += sj;
        }
    }
    false
}

/// The lowest height the bucket passed at, per cell of a grid.
#[derive(Debug, Clone)]
pub struct BucketSweep {
    spec: GridSpec,
    kin: Kinematics,
    width_m: f32,
    low: Vec<f32>,
    covered: Vec<f32>,
    /// Per cell, which of the four points `margin_m` from its centre (±x, ±y) the swept area
    /// covered (bits 0-3).
    around: Vec<u8>,
    margin_m: f32,
    last: Option<[[f32; 3]; 3]>,
    /// Machine states used.
    pub samples: u64,
}

impl BucketSweep {
    /// A sweep over `spec` for a bucket `width_m` wide (0.381 m in the thesis).
    pub fn new(spec: GridSpec, kin: Kinematics, width_m: f32) -> Self {
        Self {
            spec,
            kin,
            width_m,
            low: vec![f32::INFINITY; spec.cols * spec.rows],
            covered: vec![f32::INFINITY; spec.cols * spec.rows],
            around: vec![0; spec.cols * spec.rows],
            margin_m: 0.0,
            last: None,
            samples: 0,
        }
    }

    /// The same sweep, whose [`BucketSweep::inner`] cells have their centre at least
    /// `margin_m` inside the swept area (a tip position's error: where the path ends within
    /// it of a cell's centre, whether the edge passed the centre is not known).
    pub fn with_margin(mut self, margin_m: f32) -> Self {
        self.margin_m = margin_m.max(0.0);
        self
    }

    /// Adds one machine state: the bucket's cutting edge as three points (left, centre,
    /// right), triangulated with the previous state's.
    pub fn push(&mut self, m: &MachineState) -> Result<(), KinematicsError> {
        let q = self.kin.angles_from_strokes(m.stroke_m)?;
        let tip = self.kin.machine_points(&q, m.swing_rad)[3];
        let (s, c) = (m.swing_rad.sin(), m.swing_rad.cos());
        // across the arm plane: (−sin ψ, cos ψ)
        let h = 0.5 * self.width_m;
        let edge = [
            [tip[0] + s * h, tip[1] - c * h, tip[2]],
            tip,
            [tip[0] - s * h, tip[1] + c * h, tip[2]],
        ];
        if let Some(prev) = self.last {
            for k in 0..2 {
                let (a, b, c2, d) = (prev[k], prev[k + 1], edge[k], edge[k + 1]);
                self.triangle(a, b, d);
                self.triangle(a, d, c2);
            }
        } else {
            for p in edge {
                self.point(p);
            }
        }
        self.last = Some(edge);
        self.samples += 1;
        Ok(())
    }

    /// Forgets the path (keeps the allocation).
    pub fn reset(&mut self) {
        self.low.fill(f32::INFINITY);
        self.covered.fill(f32::INFINITY);
        self.around.fill(0);
        self.last = None;
        self.samples = 0;
    }

    /// Ends a stroke (the next state does not connect to this one, e.g. after a gap).
    pub fn break_stroke(&mut self) {
        self.last = None;
    }

    fn point(&mut self, p: [f32; 3]) {
        if let Some(k) = self.spec.index(p[0], p[1]) {
            if let Some(l) = self.low.get_mut(k) {
                *l = l.min(p[2]);
            }
        }
    }

    fn triangle(&mut self, a: [f32; 3], b: [f32; 3], c: [f32; 3]) {
        let s = self.spec;
        let d = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
        if d.abs() < 1e-12 {
            // degenerate (no motion): the points still count
            for p in [a, b, c] {
                self.point(p);
            }
            return;
        }
        let m = self.margin_m;
        let lo = |v: f32, o: f32| (((v - m - o) / s.cell_m).floor().max(0.0)) as usize;
        let hi =
            |v: f32, o: f32, n: usize| ((((v + m - o) / s.cell_m).ceil().max(0.0)) as usize).min(n);
        let (i0, i1) = (
            lo(a[0].min(b[0]).min(c[0]), s.origin_m[0]),
            hi(a[0].max(b[0]).max(c[0]), s.origin_m[0], s.cols),
        );
        let (j0, j1) = (
            lo(a[1].min(b[1]).min(c[1]), s.origin_m[1]),
            hi(a[1].max(b[1]).max(c[1]), s.origin_m[1], s.rows),
        );
        // barycentric coordinates of a point in the triangle
        let bary = |px: f32, py: f32| {
            let u = ((px - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (py - a[1])) / d;
            let v = ((b[0] - a[0]) * (py - a[1]) - (px - a[0]) * (b[1] - a[1])) / d;
            (u, v, u >= -1e-6 && v >= -1e-6 && u + v <= 1.0 + 1e-6)
        };
        for j in j0..j1 {
            for i in i0..i1 {
                let k = j * s.cols + i;
                let (px, py) = centre(&s, k);
                let (u, v, inside) = bary(px, py);
                if inside {
                    let z = a[2] + u * (b[2] - a[2]) + v * (c[2] - a[2]);
                    if let Some(l) = self.low.get_mut(k) {
                        *l = l.min(z);
                    }
                    if let Some(l) = self.covered.get_mut(k) {
                        *l = l.min(z);
                    }
                }
                let offsets = [(m, 0.0), (-m, 0.0), (0.0, m), (0.0, -m)];
                for (bit, (dx, dy)) in offsets.into_iter().enumerate() {
                    if bary(px + dx, py + dy).2 {
                        if let Some(f) = self.around.get_mut(k) {
                            *f |= 1 << bit;
                        }
                    }
                }
            }
        }
        for p in [a, b, c] {
            self.point(p);
        }
    }

    /// Lowest bucket height per cell (∞ where it never passed), m: every cell the edge's
    /// triangles cover or its points fall in.
    pub fn lowest_m(&self) -> &[f32] {
        &self.low
    }

    /// Lowest bucket height per cell whose centre the swept area covers (∞ elsewhere), m:
    /// not the cells an edge point only touches (at a stroke's ends those lie beyond the cut).
    pub fn covered_m(&self) -> &[f32] {
        &self.covered
    }

    /// Whether cell `k`'s centre lies at least the margin ([`BucketSweep::with_margin`])
    /// inside the swept area (the centre and the four points the margin from it covered).
    pub fn inner(&self, k: usize) -> bool {
        self.covered.get(k).is_some_and(|z| z.is_finite())
            && self.around.get(k).is_some_and(|f| *f == 0b1111)
    }
}

/// One cell of the merged map.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MergedCell {
    /// Height, m (NaN where nothing is known).
    pub height_m: f32,
    /// Where it came from.
    pub source: Source,
    /// What the sensor could see there.
    pub visibility: Visibility,
}

/// What the merge did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct OcclusionReport {
    /// Cells occluded from the sensor.
    pub occluded_cells: usize,
    /// … of which the bucket trajectory filled.
    pub filled_cells: usize,
    /// filled / occluded.
    pub filled_fraction: f64,
    /// Cells never observed in plain view.
    pub unseen_cells: usize,
    /// Sweep cells left out because the bucket was above the ground there (in the air).
    pub in_air_cells: usize,
    /// Cells the sensor saw where the bucket also passed below the ground.
    pub both_cells: usize,
}

/// Merges the exteroceptive map `grid` with the bucket sweep (6.5.2). `before`: the ground
/// before digging (the reference the bucket is compared with: a scan from before the dig, or
/// `grid` itself when there is none, which then cannot tell a deep sweep from a shallow one
/// next to a seen part of the pit). `contact_m`: the bucket must be at least this far below
/// that ground to count as touching it (noise).
pub fn merge(
    grid: &ElevationGrid,
    before: &ElevationGrid,
    visibility: &[Visibility],
    sweep: &BucketSweep,
    contact_m: f32,
) -> (Vec<MergedCell>, OcclusionReport) {
    let cells = grid.cells();
    let reference = reference_heights(before);
    let mut out = Vec::with_capacity(cells.len());
    let mut rep = OcclusionReport {
        occluded_cells: 0,
        filled_cells: 0,
        filled_fraction: 0.0,
        unseen_cells: 0,
        in_air_cells: 0,
        both_cells: 0,
    };
    for (k, c) in cells.iter().enumerate() {
        let vis = visibility.get(k).copied().unwrap_or(Visibility::Unseen);
        let low = sweep.lowest_m().get(k).copied().unwrap_or(f32::INFINITY);
        let refh = reference.get(k).copied().unwrap_or(f32::NAN);
        let touched = low.is_finite() && refh.is_finite() && low <= refh - contact_m;
        if low.is_finite() && !touched {
            rep.in_air_cells += 1;
        }
        match vis {
            Visibility::Occluded => rep.occluded_cells += 1,
            Visibility::Unseen => rep.unseen_cells += 1,
            Visibility::Observed => {}
        }
        let cell = if c.observed() {
            if touched {
                rep.both_cells += 1;
            }
            MergedCell {
                height_m: c.mean_m,
                source: if touched {
                    Source::Both
                } else {
                    Source::Exteroceptive
                },
                visibility: vis,
            }
        } else if touched {
            if vis == Visibility::Occluded {
                rep.filled_cells += 1;
            }
            MergedCell {
                height_m: low,
                source: Source::Proprioceptive,
                visibility: vis,
            }
        } else {
            MergedCell {
                height_m: f32::NAN,
                source: Source::None,
                visibility: vis,
            }
        };
        out.push(cell);
    }
    rep.filled_fraction = rep.filled_cells as f64 / rep.occluded_cells.max(1) as f64;
    (out, rep)
}

/// The ground around each cell: the mean of the observed cells within 10 cells (an expanding
/// search), the cell's own mean where observed; NaN where nothing is observed nearby.
fn reference_heights(grid: &ElevationGrid) -> Vec<f32> {
    let spec = grid.spec();
    let cells = grid.cells();
    let (cols, rows) = (spec.cols as i64, spec.rows as i64);
    let mut out = vec![f32::NAN; cells.len()];
    for (k, slot) in out.iter_mut().enumerate() {
        if let Some(c) = cells.get(k).filter(|c| c.observed()) {
            *slot = c.mean_m;
            continue;
        }
        let (ci, cj) = ((k as i64) % cols, (k as i64) / cols);
        for r in 1..=10i64 {
            let (mut s, mut n) = (0.0f32, 0u32);
            for j in (cj - r).max(0)..=(cj + r).min(rows - 1) {
                for i in (ci - r).max(0)..=(ci + r).min(cols - 1) {
                    // the ring at distance r only
                    if (i - ci).abs() != r && (j - cj).abs() != r {
                        continue;
                    }
                    if let Some(o) = cells.get((j * cols + i) as usize).filter(|o| o.observed()) {
                        s += o.mean_m;
                        n += 1;
                    }
                }
            }
            if n > 0 {
                *slot = s / n as f32;
                break;
            }
        }
    }
    out
}

/// Why a machine log cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MachineLogError {
    /// The header lacks the columns.
    #[error("header `{0}`: needs t_s, swing_rad and either boom/arm/bucket_stroke_m (converted) or boom/arm/bucket_lvdt_v (raw LVDT volts)")]
    Header(String),
    /// A bad row.
    #[error("line {line}: {what}")]
    Row {
        /// 1-based line.
        line: usize,
        /// What is wrong.
        what: String,
    },
}

impl From<cloud_io::table::FieldError> for MachineLogError {
    fn from(e: cloud_io::table::FieldError) -> Self {
        Self::Row {
            line: e.line,
            what: e.what,
        }
    }
}

/// Reads a machine log (CSV, header row): `t_s`, `swing_rad` and the strokes converted
/// (`boom_stroke_m,arm_stroke_m,bucket_stroke_m`, as safety-core's offline machine file) or raw
/// (`boom_lvdt_v,arm_lvdt_v,bucket_lvdt_v`, converted with the machine's LVDT calibration);
/// optional cylinder pressures `boom_head_pa,…,bucket_rod_pa` (the force index of the 5D map);
/// other columns are ignored. A row that is not numbers is refused with its line.
pub fn read_machine_log(
    text: &str,
    machine: &machine_model::config::MachineConfig,
) -> Result<Vec<MachineState>, MachineLogError> {
    let table = cloud_io::table::Table::parse(text)
        .ok_or_else(|| MachineLogError::Header(String::new()))?;
    let header = table.header;
    let find = |n: &str| table.column(n);
    let (Some(it), Some(isw)) = (find("t_s"), find("swing_rad")) else {
        return Err(MachineLogError::Header(header.to_string()));
    };
    let conv = ["boom_stroke_m", "arm_stroke_m", "bucket_stroke_m"].map(&find);
    let raw = ["boom_lvdt_v", "arm_lvdt_v", "bucket_lvdt_v"].map(find);
    let (idx, is_raw) = match (conv, raw) {
        ([Some(a), Some(b), Some(c)], _) => ([a, b, c], false),
        (_, [Some(a), Some(b), Some(c)]) => ([a, b, c], true),
        _ => return Err(MachineLogError::Header(header.to_string())),
    };
    let cal = machine.sensors.lvdt.as_array();
    let links = ["boom", "arm", "bucket"];
    let head = links.map(|l| find(&format!("{l}_head_pa")));
    let rod = links.map(|l| find(&format!("{l}_rod_pa")));
    let mut out = Vec::new();
    for row in table.rows() {
        let num = |k: usize| -> Result<f64, MachineLogError> { Ok(row.number(k, table.name(k))?) };
        let t = num(it)?;
        if t < 0.0 {
            return Err(row.error(format!("t_s {t} is negative")).into());
        }
        let mut stroke = [0.0f32; 3];
        for (j, s) in stroke.iter_mut().enumerate() {
            let v = num(idx[j])? as f32;
            *s = if is_raw {
                cal.get(j)
                    .map_or(v, |c| machine_model::calibration::lvdt_stroke_m(c, v))
            } else {
                v
            };
        }
        let mut m = MachineState {
            stroke_m: stroke,
            swing_rad: num(isw)? as f32,
            ..Default::default()
        };
        for j in 0..3 {
            if let Some(c) = head[j] {
                m.head_pressure_pa[j] = num(c)? as f32;
            }
            if let Some(c) = rod[j] {
                m.rod_pressure_pa[j] = num(c)? as f32;
            }
        }
        m.header.time_of_validity_ns = (t * 1e9) as u64;
        out.push(m);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wall_hides_what_is_behind_it_not_what_is_beside_it() {
        let spec = GridSpec::covering(0.0, -1.0, 4.0, 1.0, 0.1).expect("spec");
        let mut g = ElevationGrid::new(spec);
        // flat ground seen everywhere but a patch behind a wall at x = 2 (|y| < 0.3)
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..20 {
                let (x, y) = (0.05 + 0.1 * i as f32, -0.95 + 0.1 * j as f32);
                let behind = x > 2.1 && x < 3.0 && y.abs() < 0.3;
                let far_side = x > 3.5 && y > 0.6; // just not scanned
                if !behind && !far_side {
                    let z = if (x - 2.05).abs() < 0.06 && y.abs() < 0.3 {
                        1.0
                    } else {
                        0.0
                    };
                    pts.push([x, y, z]);
                }
            }
        }
        g.insert(&pts);
        let v = visibility(&g, [0.0, 0.0, 1.5]);
        let at = |x: f32, y: f32| v[spec.index(x, y).expect("inside")];
        assert_eq!(at(2.5, 0.0), Visibility::Occluded);
        assert_eq!(at(3.8, 0.8), Visibility::Unseen);
        assert_eq!(at(1.0, 0.0), Visibility::Observed);
    }

    /// A straight drag at swing 0: the edge sweeps the rectangle between the two tips' x, ±half
    /// the width in y (hand calculation from the two tip positions). Covered: the cells whose
    /// centre lies in it; inner: those whose centre lies the margin inside it.
    #[test]
    fn the_footprint_is_the_cells_whose_centre_the_edge_passed() {
        use machine_model::kinematics::JointAngles;
        let m = machine_model::config::MachineConfig::thesis_default().expect("machine");
        let kin = Kinematics::new(&m).expect("kinematics");
        let spec = GridSpec::covering(0.0, -1.0, 8.0, 1.0, 0.05).expect("spec");
        let (width_m, margin_m) = (0.4, 0.01);
        let mut sweep = BucketSweep::new(spec, kin, width_m).with_margin(margin_m);
        let mut tips = Vec::new();
        for arm_deg in [-100.0f32, -60.0] {
            let q = JointAngles::from_array([10.0, arm_deg, -40.0].map(f32::to_radians));
            let state = MachineState {
                stroke_m: kin.strokes_from_angles(&q),
                ..Default::default()
            };
            tips.push(kin.machine_points(&q, 0.0)[3]);
            sweep.push(&state).expect("in range");
        }
        let (x0, x1) = (tips[0][0].min(tips[1][0]), tips[0][0].max(tips[1][0]));
        assert!(x1 - x0 > 0.3, "the drag is long enough to test: {tips:?}");
        let h = 0.5 * width_m;
        let (mut covered, mut inner) = (0, 0);
        for k in 0..spec.cols * spec.rows {
            let (x, y) = centre(&spec, k);
            let in_rect = |d: f32| x > x0 + d && x < x1 - d && y.abs() < h - d;
            // centres 1 mm from the rectangle's edge are not judged: f32 rounding of the tips
            let near_edge = in_rect(-0.001) && !in_rect(0.001);
            let near_margin = in_rect(margin_m - 0.001) && !in_rect(margin_m + 0.001);
            if !near_edge {
                assert_eq!(
                    sweep.covered_m()[k].is_finite(),
                    in_rect(0.0),
                    "cell {k} at ({x}, {y})"
                );
                covered += usize::from(in_rect(0.0));
            }
            if !near_edge && !near_margin {
                assert_eq!(sweep.inner(k), in_rect(margin_m), "cell {k} at ({x}, {y})");
                inner += usize::from(in_rect(margin_m));
            }
        }
        // 8 columns across the 0.4 m (centres at ±0.025 … ±0.175), fewer inner than covered
        assert!(
            covered > 0 && inner > 0 && inner <= covered,
            "{covered} {inner}"
        );
    }

    #[test]
    fn machine_logs_are_read_converted_or_raw_and_bad_rows_named() {
        let m = machine_model::config::MachineConfig::thesis_default().expect("machine");
        let v = read_machine_log(
            "t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad,swing_rate_rad_s\n0.01,0.1,0.2,0.15,0.5,0\n",
            &m,
        )
        .expect("converted");
        assert_eq!(v.len(), 1);
        assert_eq!(v[0].stroke_m, [0.1, 0.2, 0.15]);
        assert_eq!(v[0].header.time_of_validity_ns, 10_000_000);
        let c = m.sensors.lvdt.as_array()[0];
        let raw = format!(
            "t_s,swing_rad,boom_lvdt_v,arm_lvdt_v,bucket_lvdt_v\n0,0,{},{},{}\n",
            c.v_max, c.v_min, c.v_min
        );
        let v = read_machine_log(&raw, &m).expect("raw");
        assert!((v[0].stroke_m[0] - c.stroke_max_m).abs() < 1e-5);
        assert!(matches!(
            read_machine_log("t_s,x\n", &m),
            Err(MachineLogError::Header(_))
        ));
        let e = read_machine_log(
            "t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad\n0,0.1,0.1,0.1,0\n0.01,0.1,nan,0.1,0\n",
            &m,
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("line 3") && e.to_string().contains("arm_stroke_m"),
            "{e}"
        );
    }
}
