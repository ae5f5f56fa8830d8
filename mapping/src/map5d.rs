//! The 5D map (thesis 5.3, 6.6): per cell the ground height (stereo geometry), the LiDAR
//! intensity, and the force index of the bucket cylinder — head force P_H·A_H and net force
//! P_H·A_H − P_R·A_R (eq. 3-2) at the digging contact point, the lowest point of the bucket
//! trajectory in each excavation cycle (6.6.2) — with the digging depth; and a material
//! classifier over those features.
//!
//! The classifier is Gaussian naive Bayes (per class and feature a robust centre and spread,
//! learnt from a labelled CSV): small, explainable (each feature's log-likelihood is its share
//! of the decision, see [`Classifier::explain`]), gives per-cell class probabilities, and
//! skips a feature a cell does not have (a cell the bucket never dug has no force) instead of
//! guessing it. It is not a hard-coded threshold table.

use crate::grid::{ElevationGrid, GridSpec};
use ipc_schema::msg::MachineState;
use machine_model::config::CylinderCal;
use machine_model::kinematics::{Kinematics, KinematicsError};

/// The digging contact of one excavation cycle.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Contact {
    /// Time of the machine state, ns.
    pub t_ns: u64,
    /// Tip position, machine frame, m.
    pub position_m: [f32; 3],
    /// Bucket cylinder head force P_H·A_H, N.
    pub head_force_n: f32,
    /// Bucket cylinder net force P_H·A_H − P_R·A_R, N.
    pub net_force_n: f32,
    /// Digging depth: the tip's height relative to the ground level, m (negative below).
    pub depth_m: f32,
}

/// Finds the contact of each excavation cycle from the machine states: a cycle starts when
/// the tip goes below the ground level and ends when it comes back above it by `lift_m`; its
/// contact is its lowest tip point.
///
/// The force index is read at that point, averaged over `window` machine states either side
/// of it (the thesis reads it "at that time"; one sample of a pressure transmitter carries its
/// full noise — at 100 Hz a window of 10 is ±0.1 s, over which the bucket moves a few
/// centimetres). `window` 0 takes the single sample.
#[derive(Debug, Clone)]
pub struct ContactFinder {
    kin: Kinematics,
    bucket: CylinderCal,
    ground_m: f32,
    lift_m: f32,
    window: usize,
    /// The last `window` (head, net) forces, oldest first (a ring; allocated at start).
    recent: std::collections::VecDeque<(f32, f32)>,
    best: Option<Contact>,
    /// Force sums and count around the best so far, and the states still to add after it.
    sum: (f64, f64, u32),
    after: usize,
}

impl ContactFinder {
    /// A finder for this machine (`bucket`: its bucket cylinder) over ground at `ground_m`,
    /// averaging the force index over `window` states either side of the contact.
    pub fn new(
        kin: Kinematics,
        bucket: CylinderCal,
        ground_m: f32,
        lift_m: f32,
        window: usize,
    ) -> Self {
        Self {
            kin,
            bucket,
            ground_m,
            lift_m,
            window,
            recent: std::collections::VecDeque::with_capacity(window + 1),
            best: None,
            sum: (0.0, 0.0, 0),
            after: 0,
        }
    }

    /// Feeds one machine state; returns the contact when a cycle ends.
    pub fn push(&mut self, m: &MachineState) -> Result<Option<Contact>, KinematicsError> {
        let q = self.kin.angles_from_strokes(m.stroke_m)?;
        let tip = self.kin.machine_points(&q, m.swing_rad)[3];
        let depth = tip[2] - self.ground_m;
        let head = m.head_pressure_pa[2] * self.bucket.head_area_m2;
        let net = machine_model::calibration::cylinder_force_n(
            &self.bucket,
            m.head_pressure_pa[2],
            m.rod_pressure_pa[2],
        );
        let mut out = None;
        if depth < 0.0 && self.best.is_none_or(|b| depth < b.depth_m) {
            // a new lowest point: the window restarts around it
            self.best = Some(Contact {
                t_ns: m.header.time_of_validity_ns,
                position_m: tip,
                head_force_n: head,
                net_force_n: net,
                depth_m: depth,
            });
            let (h, n) = self.recent.iter().fold((0.0, 0.0), |(a, b), (h, n)| {
                (a + f64::from(*h), b + f64::from(*n))
            });
            self.sum = (
                h + f64::from(head),
                n + f64::from(net),
                self.recent.len() as u32 + 1,
            );
            self.after = self.window;
        } else if self.best.is_some() && self.after > 0 {
            self.sum.0 += f64::from(head);
            self.sum.1 += f64::from(net);
            self.sum.2 += 1;
            self.after -= 1;
        }
        if depth > self.lift_m {
            out = self.best.take().map(|mut c| {
                let k = f64::from(self.sum.2.max(1));
                c.head_force_n = (self.sum.0 / k) as f32;
                c.net_force_n = (self.sum.1 / k) as f32;
                c
            });
            self.after = 0;
        }
        if self.window > 0 {
            if self.recent.len() == self.window {
                self.recent.pop_front();
            }
            self.recent.push_back((head, net));
        }
        Ok(out)
    }
}

/// The features a cell can have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Feature {
    /// LiDAR intensity.
    Intensity,
    /// Bucket head force, N.
    HeadForce,
    /// Bucket net force, N.
    NetForce,
    /// Digging depth, m.
    Depth,
    /// LiDAR intensity corrected for the angle of incidence: what the surface is, not how
    /// it is seen (see [`IntensityGrid`]).
    Reflectance,
}

/// The order of the feature vector.
pub const FEATURES: [Feature; 5] = [
    Feature::Intensity,
    Feature::HeadForce,
    Feature::NetForce,
    Feature::Depth,
    Feature::Reflectance,
];

/// The labelled CSV's column of each feature, in [`FEATURES`] order.
pub const FEATURE_COLUMNS: [&str; 5] = [
    "intensity",
    "head_force_n",
    "net_force_n",
    "depth_m",
    "reflectance",
];

/// A cell's features (None: not measured there).
pub type Features = [Option<f64>; 5];

impl From<cloud_io::table::FieldError> for TrainError {
    fn from(e: cloud_io::table::FieldError) -> Self {
        Self::Row {
            line: e.line,
            what: e.what,
        }
    }
}

/// Why a classifier cannot be trained or read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TrainError {
    /// Header lacks a class column or every feature.
    #[error("header `{0}`: needs a `class` column and at least one of intensity, head_force_n, net_force_n, depth_m, reflectance")]
    Header(String),
    /// A bad row.
    #[error("line {line}: {what}")]
    Row {
        /// 1-based line.
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// A class with too few samples of a feature it uses.
    #[error(
        "class `{class}` has {n} samples of {feature:?}; at least 2 are needed for a variance"
    )]
    TooFew {
        /// The class.
        class: String,
        /// The feature.
        feature: Feature,
        /// Samples.
        n: usize,
    },
    /// No rows.
    #[error("no labelled rows")]
    Empty,
}

/// A class's variance of a feature is at least this share of the feature's variance over all
/// training rows (a σ floor of 32 % of the overall spread; cf. scikit-learn's `var_smoothing`,
/// which adds a share of the largest variance). A survey digs each material once, so every
/// cell of a class has one contact's force and depth: the floor stands for how well one
/// contact repeats. Measured in the HIL: the same dig plan under two noise seeds gave contact
/// head forces 12-273 N apart, against an overall spread of 722 N (σ floor 228 N); with a 10 %
/// floor (share 0.01) the soil's cells came out natural ground.
pub const VAR_FLOOR_SHARE: f64 = 0.1;

/// σ of a normal distribution per median absolute deviation.
pub const MAD_TO_SIGMA: f64 = 1.4826;

/// The median of `v` (sorted in place; 0 when empty).
fn median_of(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => 0.0,
        _ if n % 2 == 1 => v.get(n / 2).copied().unwrap_or(0.0),
        _ => {
            0.5 * (v.get(n / 2 - 1).copied().unwrap_or(0.0) + v.get(n / 2).copied().unwrap_or(0.0))
        }
    }
}

/// Gaussian naive Bayes over [`FEATURES`]. Each class's centre and spread of a feature are
/// robust estimates — the median and 1.4826 × the median absolute deviation — not the mean and
/// the standard deviation: some of a patch's cells do not read its material (cells on its
/// border share their area with the next material; on a trench wall the stereo ground's normal
/// is off and so is the reflectance). Measured in the HIL `materials` survey (five seeds): with
/// the plain mean and variance, sand + soil's reflectance σ came out 7.4 counts against 2.9 for
/// natural ground 1, whose mean is 3 counts lower, and 77 % of sand + soil's dug cells went to
/// natural ground 1.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Classifier {
    /// Class names.
    pub classes: Vec<String>,
    /// Per class: per feature (centre, variance: median and squared 1.4826 · MAD), None when
    /// the training data had none.
    pub stats: Vec<[Option<(f64, f64)>; 5]>,
    /// Per class prior (share of the training rows).
    pub prior: Vec<f64>,
}

impl Classifier {
    /// Learns from labelled rows.
    pub fn train(rows: &[(String, Features)]) -> Result<Self, TrainError> {
        if rows.is_empty() {
            return Err(TrainError::Empty);
        }
        let mut classes: Vec<String> = Vec::new();
        for (c, _) in rows {
            if !classes.contains(c) {
                classes.push(c.clone());
            }
        }
        // each feature's variance over all rows: a class's variance is floored at a share of
        // it, so that a class seen at one dig (every cell of its footprint has the same force)
        // does not get a zero-width likelihood that only its exact value could match
        let pooled: [f64; 5] = core::array::from_fn(|f| {
            let v: Vec<f64> = rows.iter().filter_map(|r| r.1[f]).collect();
            let n = v.len().max(1) as f64;
            let m = v.iter().sum::<f64>() / n;
            v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n
        });
        let mut stats = Vec::with_capacity(classes.len());
        let mut prior = Vec::with_capacity(classes.len());
        for c in &classes {
            let mine: Vec<&Features> = rows.iter().filter(|r| &r.0 == c).map(|r| &r.1).collect();
            prior.push(mine.len() as f64 / rows.len() as f64);
            let mut s = [None; 5];
            for (f, slot) in s.iter_mut().enumerate() {
                let v: Vec<f64> = mine.iter().filter_map(|x| x[f]).collect();
                if v.is_empty() {
                    continue;
                }
                if v.len() < 2 {
                    return Err(TrainError::TooFew {
                        class: c.clone(),
                        feature: FEATURES[f],
                        n: v.len(),
                    });
                }
                // robust: the median and 1.4826 × the median absolute deviation (σ of a
                // normal distribution), so that the few cells whose reading is not their
                // material's do not widen the class
                let mut v = v;
                let mean = median_of(&mut v);
                let mut dev: Vec<f64> = v.iter().map(|x| (x - mean).abs()).collect();
                let var = (MAD_TO_SIGMA * median_of(&mut dev)).powi(2);
                // a floor so that one perfectly repeated value does not decide alone
                let floor = (VAR_FLOOR_SHARE * pooled[f]).max(1e-9 * (1.0 + mean * mean));
                *slot = Some((mean, var.max(floor)));
            }
            stats.push(s);
        }
        Ok(Self {
            classes,
            stats,
            prior,
        })
    }

    /// Per-class log-likelihood of each present feature (rows: classes, columns: features;
    /// None where the cell or the class lacks the feature): why a cell got its class.
    pub fn explain(&self, x: &Features) -> Vec<[Option<f64>; 5]> {
        self.stats
            .iter()
            .map(|s| {
                let mut out = [None; 5];
                for (f, o) in out.iter_mut().enumerate() {
                    if let (Some(v), Some((m, var))) = (x[f], s[f]) {
                        *o = Some(
                            -0.5 * (v - m).powi(2) / var
                                - 0.5 * (2.0 * std::f64::consts::PI * var).ln(),
                        );
                    }
                }
                out
            })
            .collect()
    }

    /// Class probabilities of a cell (sum 1), over the features it has.
    pub fn predict(&self, x: &Features) -> Vec<f64> {
        let ll: Vec<f64> = self
            .explain(x)
            .iter()
            .zip(&self.prior)
            .map(|(e, p)| p.ln() + e.iter().flatten().sum::<f64>())
            .collect();
        let top = ll.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let w: Vec<f64> = ll.iter().map(|l| (l - top).exp()).collect();
        let s: f64 = w.iter().sum();
        w.iter().map(|v| v / s.max(f64::MIN_POSITIVE)).collect()
    }

    /// Reads labelled rows: CSV with a `class` column and any of [`FEATURE_COLUMNS`] (empty
    /// field: not measured). The classifier learns the features the CSV has.
    pub fn read_labelled(text: &str) -> Result<Vec<(String, Features)>, TrainError> {
        let t =
            cloud_io::table::Table::parse(text).ok_or_else(|| TrainError::Header(String::new()))?;
        let names = FEATURE_COLUMNS;
        let idx = names.map(|n| t.column(n));
        let Some(ic) = t.column("class") else {
            return Err(TrainError::Header(t.header.to_string()));
        };
        if idx.iter().all(Option::is_none) {
            return Err(TrainError::Header(t.header.to_string()));
        }
        let mut rows = Vec::new();
        for r in t.rows() {
            let class = r.field(ic);
            if class.is_empty() {
                return Err(r.error("no class").into());
            }
            let mut x = [None; 5];
            for ((slot, col), name) in x.iter_mut().zip(idx).zip(names) {
                if let Some(c) = col {
                    *slot = r.optional_number(c, name)?;
                }
            }
            rows.push((class.to_string(), x));
        }
        Ok(rows)
    }
}

/// Fuses a cell's class probabilities with an image's (independent evidence: the product,
/// renormalised), matching classes by name; classes the image model does not know keep
/// their probability times the mean image probability (no evidence either way).
pub fn fuse(
    cell: &[f64],
    cell_classes: &[String],
    image: &[f32],
    image_classes: &[String],
) -> Vec<f64> {
    let mean = 1.0 / image.len().max(1) as f64;
    let w: Vec<f64> = cell
        .iter()
        .zip(cell_classes)
        .map(|(p, c)| {
            let q = image_classes
                .iter()
                .position(|n| n == c)
                .and_then(|i| image.get(i))
                .map_or(mean, |q| f64::from(*q));
            p * q
        })
        .collect();
    let s: f64 = w.iter().sum();
    if s > 0.0 {
        w.iter().map(|v| v / s).collect()
    } else {
        cell.to_vec()
    }
}

/// An image classifier's verdict on the area (5.3.3), fused into every cell's classes.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageEvidence {
    /// Probabilities, in `classes` order.
    pub probs: Vec<f32>,
    /// The image model's class names.
    pub classes: Vec<String>,
}

/// One cell of the 5D map.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Cell5 {
    /// x, y of the cell centre, m.
    pub xy_m: [f32; 2],
    /// Ground height, m (stereo geometry; NaN where never observed).
    pub height_m: f32,
    /// The features (intensity mean of the LiDAR points in the cell; force and depth of the
    /// contact whose bucket footprint covers it).
    pub features: Features,
    /// Most probable class (index into the classifier's classes) and its probability.
    pub class: Option<(usize, f64)>,
}

/// The most grazing incidence a return may have to count in a cell's reflectance: cos θ of
/// 0.25 (75.5° from the surface normal). The reflectance divides the count by cos θ, so a
/// grazing return multiplies the count's noise (±1 count and more) and the error of the normal
/// (from 5 cm cells of stereo heights) by 4 or more; such returns still count in the intensity.
pub const MIN_COS_INCIDENCE: f32 = 0.25;

/// The LiDAR intensity per cell: a running mean of the returns that fell in each cell,
/// kept between clouds (a cloud of one VLP-16 revolution lays only a few rings over the dig
/// area). Returns off the ground — the arm, the bucket, a worker over the cell — are not the
/// material's and are left out: only returns within [`IntensityGrid::ground_band_m`] of the
/// cell's ground height count. Allocated once; merging allocates nothing.
///
/// Beside it, the **reflectance** per cell: each return's intensity divided by the cosine of
/// its incidence on the ground (the ray from the sensor's optical centre against the ground
/// grid's normal at the cell, [`ElevationGrid::normal`]). A diffuse surface returns in
/// proportion to that cosine, and the VLP-16's calibration compensates the range but not the
/// angle (user manual 9.1), so the same sand reads 15 on a trench wall turned away from the
/// sensor and 43 on one facing it; divided by the cosine it reads the same. Only with a ground
/// grid and a sensor position; returns more grazing than [`MIN_COS_INCIDENCE`] are left out
/// of it and counted in [`IntensityGrid::grazing`].
#[derive(Debug, Clone)]
pub struct IntensityGrid {
    spec: GridSpec,
    sum: Vec<f64>,
    count: Vec<u32>,
    reflectance_sum: Vec<f64>,
    reflectance_count: Vec<u32>,
    /// Largest height difference from the ground a return may have to count, m.
    pub ground_band_m: f32,
    /// Returns left out (off the ground, outside the grid, no ground there, not finite).
    pub rejected: u64,
    /// Returns in the intensity but left out of the reflectance: too grazing.
    pub grazing: u64,
}

impl IntensityGrid {
    /// An empty grid over `spec`; returns within 0.1 m of the ground count.
    pub fn new(spec: GridSpec) -> Self {
        let n = spec.cols * spec.rows;
        Self {
            spec,
            sum: vec![0.0; n],
            count: vec![0; n],
            reflectance_sum: vec![0.0; n],
            reflectance_count: vec![0; n],
            ground_band_m: 0.1,
            rejected: 0,
            grazing: 0,
        }
    }

    /// The grid.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Merges returns (x, y, z, intensity; the grid's frame). With `ground`, only returns
    /// near its height at their cell count; without, every return in the grid does. With
    /// `ground` and `sensor_m` (the optical centre in the grid's frame), the reflectance is
    /// merged too.
    pub fn insert(
        &mut self,
        pts: &[[f32; 4]],
        ground: Option<&ElevationGrid>,
        sensor_m: Option<[f32; 3]>,
    ) {
        for p in pts {
            let k = p
                .iter()
                .all(|v| v.is_finite())
                .then(|| self.spec.index(p[0], p[1]))
                .flatten();
            // the ground cell under the return, when it is near that cell's height
            let ground_cell = ground.and_then(|g| {
                let s = g.spec();
                let j = s.index(p[0], p[1])?;
                let c = g.cells().get(j)?;
                (c.observed() && (p[2] - c.mean_m).abs() <= self.ground_band_m).then_some((
                    g,
                    j % s.cols,
                    j / s.cols,
                ))
            });
            let Some(k) = k.filter(|_| ground.is_none() || ground_cell.is_some()) else {
                self.rejected += 1;
                continue;
            };
            if let (Some(s), Some(c)) = (self.sum.get_mut(k), self.count.get_mut(k)) {
                *s += f64::from(p[3]);
                *c += 1;
            }
            let cos = ground_cell.zip(sensor_m).and_then(|((g, col, row), o)| {
                let n = g.normal(col, row)?;
                let r = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
                let len = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                (len > 0.0).then(|| (r[0] * n[0] + r[1] * n[1] + r[2] * n[2]).abs() / len)
            });
            match cos {
                Some(cos) if cos >= MIN_COS_INCIDENCE => {
                    if let (Some(s), Some(c)) = (
                        self.reflectance_sum.get_mut(k),
                        self.reflectance_count.get_mut(k),
                    ) {
                        *s += f64::from(p[3]) / f64::from(cos);
                        *c += 1;
                    }
                }
                Some(_) => self.grazing += 1,
                None => {}
            }
        }
    }

    /// Mean intensity at a point, if any return fell in its cell.
    pub fn at(&self, x: f32, y: f32) -> Option<f64> {
        self.mean_at(&self.sum, &self.count, x, y)
    }

    fn mean_at(&self, sum: &[f64], count: &[u32], x: f32, y: f32) -> Option<f64> {
        let k = self.spec.index(x, y)?;
        let c = *count.get(k)?;
        (c > 0)
            .then(|| sum.get(k).map(|s| s / f64::from(c)))
            .flatten()
    }

    /// Mean reflectance (intensity over the cosine of incidence) at a point, if any return
    /// counted in its cell's reflectance.
    pub fn reflectance_at(&self, x: f32, y: f32) -> Option<f64> {
        self.mean_at(&self.reflectance_sum, &self.reflectance_count, x, y)
    }

    /// Cells with at least one return.
    pub fn observed(&self) -> usize {
        self.count.iter().filter(|c| **c > 0).count()
    }
}

/// Builds the 5D map: heights from `ground`, intensity from `intensity` at each cell's
/// centre, the force index of each contact over the cells within half a bucket width of it,
/// classes from `classifier` when given.
pub fn build(
    ground: &ElevationGrid,
    intensity: &IntensityGrid,
    contacts: &[Contact],
    bucket_width_m: f32,
    classifier: Option<&Classifier>,
    image: Option<&ImageEvidence>,
) -> Vec<Cell5> {
    let spec = *ground.spec();
    let n = spec.cols * spec.rows;
    let h = 0.5 * bucket_width_m;
    let mut out = Vec::with_capacity(n);
    for (k, c) in ground.cells().iter().enumerate() {
        let xy = [
            spec.origin_m[0] + ((k % spec.cols) as f32 + 0.5) * spec.cell_m,
            spec.origin_m[1] + ((k / spec.cols) as f32 + 0.5) * spec.cell_m,
        ];
        let mut f: Features = [None; 5];
        f[0] = intensity.at(xy[0], xy[1]);
        f[4] = intensity.reflectance_at(xy[0], xy[1]);
        // the nearest contact whose footprint covers the cell
        let near = contacts
            .iter()
            .filter(|ct| {
                (ct.position_m[0] - xy[0]).abs() <= h && (ct.position_m[1] - xy[1]).abs() <= h
            })
            .min_by(|a, b| {
                let d = |ct: &Contact| {
                    (ct.position_m[0] - xy[0]).powi(2) + (ct.position_m[1] - xy[1]).powi(2)
                };
                d(a).total_cmp(&d(b))
            });
        if let Some(ct) = near {
            f[1] = Some(f64::from(ct.head_force_n));
            f[2] = Some(f64::from(ct.net_force_n));
            f[3] = Some(f64::from(ct.depth_m));
        }
        let class = classifier
            .filter(|_| f.iter().any(Option::is_some))
            .map(|cl| {
                let mut p = cl.predict(&f);
                if let Some(im) = image {
                    p = fuse(&p, &cl.classes, &im.probs, &im.classes);
                }
                p.iter()
                    .enumerate()
                    .fold((0, 0.0), |b, (i, v)| if *v > b.1 { (i, *v) } else { b })
            });
        out.push(Cell5 {
            xy_m: xy,
            height_m: if c.observed() { c.mean_m } else { f32::NAN },
            features: f,
            class,
        });
    }
    out
}

/// Machine states either side of the contact the force index is averaged over (±0.1 s at
/// 100 Hz).
pub const CONTACT_WINDOW: usize = 10;

/// A dig cycle ends when the tip is back this far above the ground level (the hysteresis that
/// keeps the tip's noise at the surface from splitting one dig into several), m.
pub const CONTACT_LIFT_M: f32 = 0.1;

/// The 5D map as the mapping process keeps it between digs: the intensity grid fed by every
/// LiDAR cloud, the contact of every excavation cycle from the machine states, and the
/// classifier; [`LiveMap5d::map`] makes the map over the current ground at the end of a dig.
/// Buffers are allocated at start (the LiDAR scratch grows to the largest cloud once).
#[derive(Debug, Clone)]
pub struct LiveMap5d {
    /// LiDAR intensity per cell.
    pub intensity: IntensityGrid,
    finder: ContactFinder,
    /// Contacts so far, in time order.
    pub contacts: Vec<Contact>,
    classifier: Option<Classifier>,
    bucket_width_m: f32,
    mount: machine_model::config::LidarMount,
    scratch: Vec<[f32; 4]>,
}

impl LiveMap5d {
    /// Over `spec` for `machine` (kinematics, bucket cylinder and width, LiDAR mount), with
    /// the digging depth measured from `ground_level_m`.
    pub fn new(
        machine: &machine_model::config::MachineConfig,
        spec: GridSpec,
        ground_level_m: f32,
        classifier: Option<Classifier>,
    ) -> Result<Self, KinematicsError> {
        let kin = Kinematics::new(machine)?;
        Ok(Self {
            intensity: IntensityGrid::new(spec),
            finder: ContactFinder::new(
                kin,
                machine.cylinders.as_array()[2],
                ground_level_m,
                CONTACT_LIFT_M,
                CONTACT_WINDOW,
            ),
            contacts: Vec::with_capacity(64),
            classifier,
            bucket_width_m: machine.geometry.bucket_width_m,
            mount: machine.lidar,
            scratch: Vec::new(),
        })
    }

    /// Feeds a machine state; returns the cycle's contact when one ends.
    pub fn on_machine_state(
        &mut self,
        m: &MachineState,
    ) -> Result<Option<Contact>, KinematicsError> {
        let c = self.finder.push(m)?;
        if let Some(c) = c {
            self.contacts.push(c);
        }
        Ok(c)
    }

    /// Merges a LiDAR cloud (x, y, z, intensity) into the intensity grid, keeping returns
    /// near `ground`; a sensor-frame cloud (`sensor_frame`) goes through the machine file's
    /// mount first.
    pub fn on_lidar(
        &mut self,
        pts: impl Iterator<Item = [f32; 4]>,
        sensor_frame: bool,
        ground: &ElevationGrid,
    ) {
        self.scratch.clear();
        let m = self.mount;
        self.scratch.extend(pts.map(|p| {
            if sensor_frame {
                let q = m.to_machine([p[0], p[1], p[2]]);
                [q[0], q[1], q[2], p[3]]
            } else {
                p
            }
        }));
        self.intensity
            .insert(&self.scratch, Some(ground), Some(m.position_m));
    }

    /// The classifier's class names (empty without one).
    pub fn classes(&self) -> &[String] {
        self.classifier.as_ref().map_or(&[], |c| &c.classes)
    }

    /// The 5D map over `ground` now.
    pub fn map(&self, ground: &ElevationGrid, image: Option<&ImageEvidence>) -> Vec<Cell5> {
        build(
            ground,
            &self.intensity,
            &self.contacts,
            self.bucket_width_m,
            self.classifier.as_ref(),
            image,
        )
    }
}

/// Writes the 5D map as ASCII PLY with the custom properties `intensity`, `head_force_n`,
/// `net_force_n`, `depth_m`, `reflectance`, `class` (index, −1 none) and `class_prob` (NaN where unknown);
/// cells without a height are left out.
pub fn write_ply(
    out: &mut impl std::io::Write,
    cells: &[Cell5],
    classes: &[String],
) -> std::io::Result<()> {
    let known: Vec<&Cell5> = cells.iter().filter(|c| c.height_m.is_finite()).collect();
    let comments: Vec<String> = classes
        .iter()
        .enumerate()
        .map(|(i, c)| format!("class {i} {c}"))
        .collect();
    let comments: Vec<&str> = comments.iter().map(String::as_str).collect();
    cloud_io::ply::write_header(
        out,
        &comments,
        known.len(),
        &[
            ("float", "x"),
            ("float", "y"),
            ("float", "z"),
            ("float", "intensity"),
            ("float", "head_force_n"),
            ("float", "net_force_n"),
            ("float", "depth_m"),
            ("float", "reflectance"),
            ("int", "class"),
            ("float", "class_prob"),
        ],
    )?;
    let v = |o: Option<f64>| o.map_or(f64::NAN, |x| x);
    for c in known {
        let (ci, cp) = c.class.map_or((-1i64, f64::NAN), |(i, p)| (i as i64, p));
        writeln!(
            out,
            "{:.3} {:.3} {:.4} {} {} {} {} {} {ci} {cp:.4}",
            c.xy_m[0],
            c.xy_m[1],
            c.height_m,
            v(c.features[0]),
            v(c.features[1]),
            v(c.features[2]),
            v(c.features[3]),
            v(c.features[4]),
        )?;
    }
    Ok(())
}

/// Writes the 5D map as CSV (header row; empty fields where unknown).
pub fn write_csv(
    out: &mut impl std::io::Write,
    cells: &[Cell5],
    classes: &[String],
) -> std::io::Result<()> {
    writeln!(
        out,
        "x_m,y_m,height_m,intensity,head_force_n,net_force_n,depth_m,reflectance,class,class_prob"
    )?;
    let v = |o: Option<f64>| o.map_or(String::new(), |x| x.to_string());
    for c in cells.iter().filter(|c| c.height_m.is_finite()) {
        let (cn, cp) = c.class.map_or((String::new(), String::new()), |(i, p)| {
            (
                classes.get(i).cloned().unwrap_or_default(),
                format!("{p:.4}"),
            )
        });
        writeln!(
            out,
            "{:.3},{:.3},{:.4},{},{},{},{},{},{cn},{cp}",
            c.xy_m[0],
            c.xy_m[1],
            c.height_m,
            v(c.features[0]),
            v(c.features[1]),
            v(c.features[2]),
            v(c.features[3]),
            v(c.features[4])
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Table 6.3 (intensity, head force N, net force N) and table 6.4's depths, m.
    const SEGMENTS: [(&str, f64, f64, f64, Option<f64>); 6] = [
        ("sand", 70.0, 3205.0, 2050.0, None),
        ("sand+soil", 22.0, 3200.0, 2000.0, None),
        ("soil", 14.0, 3100.0, 1900.0, None),
        ("natural-1", 36.0, 3125.0, 1900.0, Some(-0.55)),
        ("natural-2", 28.0, 3390.0, 2250.0, Some(-0.65)),
        ("natural-3", 22.0, 3180.0, 2200.0, Some(-0.58)),
    ];

    /// Labelled samples around the table's values (deterministic spread: intensity ±2, forces
    /// ±20 N, depth ±1 cm).
    fn labelled() -> Vec<(String, Features)> {
        let mut v = Vec::new();
        for (name, i, h, n, d) in SEGMENTS {
            for k in 0..12 {
                let e = (k as f64 / 11.0) * 2.0 - 1.0;
                v.push((
                    name.to_string(),
                    [
                        Some(i + 2.0 * e),
                        Some(h + 20.0 * e),
                        Some(n - 20.0 * e),
                        d.map(|d| d + 0.01 * e),
                        None,
                    ],
                ));
            }
        }
        v
    }

    #[test]
    fn the_six_segments_classify_as_themselves_and_keep_the_thesis_relations() {
        let cl = Classifier::train(&labelled()).expect("train");
        for (k, (name, i, h, n, d)) in SEGMENTS.iter().enumerate() {
            let p = cl.predict(&[Some(*i), Some(*h), Some(*n), *d, None]);
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            let best = p
                .iter()
                .enumerate()
                .fold((0, 0.0), |b, (j, v)| if *v > b.1 { (j, *v) } else { b });
            assert_eq!(cl.classes[best.0], *name, "{name}: {p:?}");
            assert!(best.1 > 0.9, "{name}: {p:?}");
            let _ = k;
        }
        // sand is the brightest class (table 6.3)
        let mean = |c: &str, f: usize| {
            let i = cl.classes.iter().position(|x| x == c).expect("class");
            cl.stats[i][f].expect("feature").0
        };
        assert!(["sand+soil", "soil", "natural-1", "natural-2", "natural-3"]
            .iter()
            .all(|c| mean("sand", 0) > mean(c, 0)));
        // natural ground: depth ranks as net force (table 6.4), intensity does not
        let nat = ["natural-1", "natural-2", "natural-3"];
        let order = |f: usize, rev: bool| {
            let mut v: Vec<(&str, f64)> = nat.iter().map(|c| (*c, mean(c, f))).collect();
            v.sort_by(|a, b| {
                if rev {
                    b.1.total_cmp(&a.1)
                } else {
                    a.1.total_cmp(&b.1)
                }
            });
            v.into_iter().map(|x| x.0).collect::<Vec<_>>()
        };
        assert_eq!(
            order(2, true),
            order(3, false),
            "deeper digs, larger net force"
        );
        assert_ne!(
            order(0, true),
            order(2, true),
            "intensity does not rank the resistance"
        );
        // without force (a cell never dug), intensity alone still tells sand from soil
        let p = cl.predict(&[Some(70.0), None, None, None, None]);
        assert_eq!(
            cl.classes[p
                .iter()
                .enumerate()
                .fold((0, 0.0), |b, (j, v)| if *v > b.1 { (j, *v) } else { b })
                .0],
            "sand"
        );
    }

    /// Pressure noise on a steady drag: the windowed force index is closer to the true force
    /// than the single sample at the lowest point, and still the lowest point's position.
    #[test]
    fn the_force_index_is_averaged_around_the_contact() {
        let machine = machine_model::config::MachineConfig::thesis_default().expect("machine");
        let kin = Kinematics::new(&machine).expect("kinematics");
        let bucket = machine.cylinders.as_array()[2];
        let foot = machine.geometry.boom_foot_height_m;
        let true_head_pa = 4e6_f32;
        let run = |window: usize| {
            let mut f = ContactFinder::new(kin, bucket, 0.0, CONTACT_LIFT_M, window);
            let mut rng = 0x2545_F491_4F6C_DD1Du64;
            let mut out = None;
            for i in 0..200 {
                // down to −0.15 m at sample 100, then up; the pressure steady while below
                let h = -0.15 + 0.004 * (i as f32 - 100.0).abs();
                let q = kin.tip_inverse(2.0, h - foot, (-80f32).to_radians());
                let mut m = MachineState {
                    stroke_m: kin.strokes_from_angles(&q),
                    ..Default::default()
                };
                m.header.time_of_validity_ns = i as u64 * 10_000_000;
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                let u = (rng >> 11) as f32 / (1u64 << 53) as f32 - 0.5;
                m.head_pressure_pa[2] = true_head_pa + 4e5 * u;
                m.rod_pressure_pa[2] = 1e5;
                if let Some(c) = f.push(&m).expect("state") {
                    out = Some(c);
                }
            }
            out.expect("one contact")
        };
        let (single, avg) = (run(0), run(10));
        assert_eq!(single.t_ns, avg.t_ns, "the same contact point");
        let truth = true_head_pa * bucket.head_area_m2;
        let e1 = (single.head_force_n - truth).abs();
        let e2 = (avg.head_force_n - truth).abs();
        assert!(
            e2 < 0.35 * 0.5 * 4e5 * bucket.head_area_m2,
            "averaged error {e2} N"
        );
        assert!(e2 < e1 || e1 < 1.0, "averaged {e2} N vs single {e1} N");
    }

    #[test]
    fn the_contact_is_the_lowest_tip_of_a_cycle_and_its_force_lands_on_the_map() {
        use crate::grid::GridSpec;
        let cfg = machine_model::config::MachineConfig::thesis_default().expect("machine");
        let kin = Kinematics::new(&cfg).expect("kin");
        let foot = cfg.geometry.boom_foot_height_m;
        let bucket = cfg.cylinders.as_array()[2];
        let mut f = ContactFinder::new(kin, bucket, 0.0, CONTACT_LIFT_M, 0);
        // down to −0.2 m at 2.0 m and up again; pressure rises with depth
        let heights: Vec<f32> = (0..=40)
            .map(|i| 0.3 - 0.5 * (1.0 - ((i as f32 - 20.0) / 20.0).abs()))
            .collect();
        let mut found = Vec::new();
        for (i, h) in heights.iter().enumerate() {
            let q = kin.tip_inverse(2.0, h - foot, (-80f32).to_radians());
            let mut m = MachineState {
                stroke_m: kin.strokes_from_angles(&q),
                ..Default::default()
            };
            m.header.time_of_validity_ns = i as u64 * 10_000_000;
            m.head_pressure_pa[2] = 5e6 * (-h).max(0.0) / 0.2;
            m.rod_pressure_pa[2] = 1e5;
            if let Some(c) = f.push(&m).expect("state") {
                found.push(c);
            }
        }
        assert_eq!(found.len(), 1, "{found:?}");
        let c = found[0];
        assert_eq!(c.t_ns, 200_000_000);
        assert!(
            (c.depth_m + 0.2).abs() < 0.01 && (c.position_m[0] - 2.0).abs() < 0.01,
            "{c:?}"
        );
        assert!((c.head_force_n - 5e6 * bucket.head_area_m2).abs() < 1.0);
        assert!(
            (c.net_force_n - (5e6 * bucket.head_area_m2 - 1e5 * bucket.rod_area_m2)).abs() < 1.0
        );
        // the map: intensity everywhere, force only under the bucket around the contact
        let spec = GridSpec::covering(1.0, -1.0, 3.0, 1.0, 0.1).expect("spec");
        let mut g = ElevationGrid::new(spec);
        let mut lidar = Vec::new();
        let mut pts = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                let (x, y) = (1.05 + 0.1 * i as f32, -0.95 + 0.1 * j as f32);
                pts.push([x, y, 0.0]);
                lidar.push([x, y, 0.0, if x < 2.0 { 70.0 } else { 14.0 }]);
            }
        }
        g.insert(&pts);
        let rows = labelled();
        let cl = Classifier::train(&rows).expect("train");
        let mut inten = IntensityGrid::new(spec);
        // a return on the bucket 0.5 m above the ground is not the ground's material
        lidar.push([1.25, 0.85, 0.5, 250.0]);
        inten.insert(&lidar, Some(&g), None);
        assert_eq!(inten.rejected, 1);
        assert_eq!(inten.observed(), 400);
        let map = build(&g, &inten, &found, 0.381, Some(&cl), None);
        let at = |x: f32, y: f32| &map[spec.index(x, y).expect("inside")];
        assert!(at(2.05, 0.05).features[2].is_some());
        assert!(at(1.25, 0.85).features[2].is_none());
        assert_eq!(at(1.25, 0.85).features[0], Some(70.0));
        let (ci, _) = at(1.25, 0.85).class.expect("class");
        assert_eq!(cl.classes[ci], "sand");
        let mut ply = Vec::new();
        write_ply(&mut ply, &map, &cl.classes).expect("ply");
        let back = cloud_io::ply::read_ply(&ply).expect("readable PLY").points;
        assert_eq!(back.len(), 400);
        assert_eq!(
            back[0][3], 70.0,
            "intensity is the PLY's intensity property"
        );
        let mut csv = Vec::new();
        write_csv(&mut csv, &map, &cl.classes).expect("csv");
        assert_eq!(String::from_utf8_lossy(&csv).lines().count(), 401);
    }

    /// By hand: a class of twenty cells reading 9.0, 9.1 … 10.9 and three border cells reading
    /// 40 has its centre at the 12th of the 23 sorted values, 10.1 (the mean would be 14.1),
    /// and its spread from the median absolute deviation, 0.6 (the 12th of the sorted
    /// deviations 0, 0.1, 0.1, 0.2, 0.2 …) × 1.4826 = 0.89 (the standard deviation would be
    /// 10.0), unless the floor (a share of the spread of all rows) is wider.
    #[test]
    fn class_centre_and_spread_are_robust_to_a_few_stray_cells() {
        let mut rows: Vec<(String, Features)> = (0..20)
            .map(|k| {
                let mut f: Features = [None; 5];
                f[4] = Some(9.0 + 0.1 * k as f64);
                ("a".to_string(), f)
            })
            .collect();
        for _ in 0..3 {
            let mut f: Features = [None; 5];
            f[4] = Some(40.0);
            rows.push(("a".to_string(), f));
        }
        let cl = Classifier::train(&rows).expect("train");
        let (centre, var) = cl.stats[0][4].expect("reflectance");
        assert!((centre - 10.1).abs() < 1e-9, "{centre}");
        let pooled = {
            let v: Vec<f64> = rows.iter().filter_map(|r| r.1[4]).collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64
        };
        let want = (0.6f64 * 1.4826).powi(2).max(VAR_FLOOR_SHARE * pooled);
        assert!((var - want).abs() < 1e-6, "{var} vs {want}");
        assert!(
            cl.stats[0][0].is_none(),
            "no intensity column, no intensity"
        );
    }

    #[test]
    fn labelled_csv_is_read_and_bad_rows_named() {
        let rows = Classifier::read_labelled(
            "class,intensity,net_force_n\nsand,70,2050\nsand,71,\nsoil,14,1900\n",
        )
        .expect("rows");
        assert_eq!(rows.len(), 3);
        assert_eq!(rows[1].1, [Some(71.0), None, None, None, None]);
        assert!(matches!(
            Classifier::read_labelled("x,y\n1,2\n"),
            Err(TrainError::Header(_))
        ));
        let e = Classifier::read_labelled("class,intensity\nsand,x\n").unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
        assert!(matches!(
            Classifier::train(&rows),
            Err(TrainError::TooFew { .. })
        ));
    }

    #[test]
    fn fusion_multiplies_evidence_and_keeps_unknown_classes_neutral() {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let f = fuse(
            &[0.5, 0.5, 0.0],
            &names(&["sand", "soil", "natural"]),
            &[0.9, 0.1],
            &names(&["sand", "soil"]),
        );
        assert!((f.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!((f[0] - 0.9).abs() < 1e-6 && f[2] == 0.0, "{f:?}");
    }
}
