//! Scenario files: the site (ground, features, material patches), the workers and vehicles on
//! their scripted paths, the machine's script (joint targets, swing rates, dig cycles) and what
//! the run must show. Shipped scenarios live in `hil/scenarios/*.toml`, one per thesis test.

use serde::Deserialize;
use std::path::Path;

/// The scenarios shipped with the project, by name (the files in `hil/scenarios/`).
pub const BUILTIN: [(&str, &str); 12] = [
    (
        "single-object",
        include_str!("../scenarios/single-object.toml"),
    ),
    (
        "multi-object",
        include_str!("../scenarios/multi-object.toml"),
    ),
    ("no-hazard", include_str!("../scenarios/no-hazard.toml")),
    (
        "digs-uniform",
        include_str!("../scenarios/digs-uniform.toml"),
    ),
    ("digs-varied", include_str!("../scenarios/digs-varied.toml")),
    ("occlusion", include_str!("../scenarios/occlusion.toml")),
    ("materials", include_str!("../scenarios/materials.toml")),
    ("crowded", include_str!("../scenarios/crowded.toml")),
    (
        "worker-at-bucket",
        include_str!("../scenarios/worker-at-bucket.toml"),
    ),
    (
        "coverage-grid",
        include_str!("../scenarios/coverage-grid.toml"),
    ),
    (
        "materials-survey",
        include_str!("../scenarios/materials-survey.toml"),
    ),
    ("fault-base", crate::faults::BASE),
];

/// Shipped labelled surveys (`train = NAME`), made by `hil labels` from a survey run.
pub const BUILTIN_TRAIN: &[(&str, &str)] = &[(
    "materials-train",
    include_str!("../scenarios/materials-train.csv"),
)];

/// The scenario `hil run` runs without `--scenario` (the thesis' multiple-objects test).
pub const DEFAULT: &str = "multi-object";

/// Why a scenario could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Not a shipped name and not a readable file.
    #[error("scenario {0:?} is neither a shipped scenario ({names}) nor a readable file: {1}", names = builtin_names())]
    NotFound(String, std::io::Error),
    /// TOML syntax or an unknown key.
    #[error("scenario {origin}: {source}")]
    Parse {
        /// File or name.
        origin: String,
        /// The parser's message (line and column).
        source: Box<toml::de::Error>,
    },
    /// A value out of range.
    #[error("scenario {origin}: {field} = {value}: {why}")]
    Invalid {
        /// File or name.
        origin: String,
        /// Which key.
        field: String,
        /// The value given.
        value: String,
        /// What is expected.
        why: &'static str,
    },
}

fn builtin_names() -> String {
    let faults: Vec<String> = crate::faults::FaultKind::ALL
        .iter()
        .map(|k| format!("fault-{}", k.name()))
        .collect();
    BUILTIN
        .iter()
        .map(|(n, _)| (*n).to_string())
        .chain(faults)
        .collect::<Vec<_>>()
        .join(", ")
}

/// One scenario.
#[derive(Debug, Clone, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name (the file's stem for shipped ones).
    pub name: String,
    /// What it reproduces (thesis section and figure).
    pub description: String,
    /// Default run length, s (`hil run --duration` overrides).
    pub duration_s: f64,
    /// Seed of every random draw (sensor noise), for repeatable runs.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// The ground.
    #[serde(default)]
    pub ground: Ground,
    /// Material patches on the ground (reflectance and soil mechanics).
    #[serde(default)]
    pub material: Vec<Material>,
    /// Workers and vehicles.
    #[serde(default)]
    pub actor: Vec<Actor>,
    /// The machine's script.
    #[serde(default)]
    pub machine: MachineScript,
    /// Where the LiDAR tripod stands for this scenario (the machine file's `[lidar]` is used
    /// when absent). `hil run` writes the resulting machine file into the run folder and gives
    /// it to every process, so sensor, perception and mapping agree.
    #[serde(default)]
    pub lidar: Option<machine_model::config::LidarMount>,
    /// A detection coverage grid (`[coverage]`): a test body placed position by position
    /// (`crate::coverage`); parsing adds it to the actors.
    #[serde(default)]
    pub coverage: Option<crate::coverage::CoverageGrid>,
    /// The stereo camera (`[stereo]`; a ZED on a mast at the cab's front edge when absent).
    #[serde(default)]
    pub stereo: crate::sim::stereo::StereoCamera,
    /// Labelled survey rows for the mapping process's material classifier: a shipped name
    /// (`materials-train`) or a CSV path (`class,intensity,head_force_n,net_force_n,depth_m`;
    /// `hil labels` makes one from a run). None: the 5D map has no classes.
    #[serde(default)]
    pub train: Option<String>,
    /// The job's planned volume, m³ (tables 6.1/6.2: the mapping process's progress rates
    /// are over it). None: no tables.
    #[serde(default)]
    pub planned_m3: Option<f64>,
    /// A fault injected into the run (`[fault]`; `fault-<name>` scenarios have one): its
    /// reaction is judged against its bound (`crate::faults`).
    #[serde(default)]
    pub fault: Option<crate::faults::Fault>,
    /// What the run must show.
    #[serde(default)]
    pub expect: Expect,
}

fn default_seed() -> u64 {
    1
}

/// Base plane `z = height + slope·(x, y)` plus features.
#[derive(Debug, Clone, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Ground {
    /// Height at the swing axis, m (machine frame: 0 is the ground the machine stands on).
    #[serde(default)]
    pub height_m: f32,
    /// dz/dx, dz/dy.
    #[serde(default)]
    pub slope: [f32; 2],
    /// Diffuse reflectance of bare ground at the LiDAR's 905 nm, 0..1 (the simulated sensor
    /// reads it through the incidence and range, `sim::reflect`).
    #[serde(default = "default_ground_reflectance")]
    pub reflectance: f32,
    /// Pits and piles.
    #[serde(default)]
    pub feature: Vec<Feature>,
}

/// A dry loam's 905 nm reflectance (ASSUMPTION: mineral soils lie between 0.1 dark and moist
/// and 0.5 light dry sand in the near infrared).
fn default_ground_reflectance() -> f32 {
    0.25
}

impl Default for Ground {
    fn default() -> Self {
        Self {
            height_m: 0.0,
            slope: [0.0, 0.0],
            reflectance: default_ground_reflectance(),
            feature: Vec::new(),
        }
    }
}

/// Kind of ground feature.
#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum FeatureKind {
    /// A depression with a cosine profile.
    Pit,
    /// A cone of loose material.
    Pile,
}

/// A pit or a pile: round footprint, height offset `±amplitude·profile(r/radius)`.
#[derive(Debug, Clone, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Feature {
    /// Pit or pile.
    pub kind: FeatureKind,
    /// Centre, machine frame, m.
    pub center_m: [f32; 2],
    /// Footprint radius, m.
    pub radius_m: f32,
    /// Depth (pit) or height (pile), m.
    pub amplitude_m: f32,
}

/// A rectangular patch of one material.
#[derive(Debug, Clone, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Name (sand, gravel, clay, …).
    pub name: String,
    /// The class a labelled survey gives this patch (several patches may share one: three
    /// natural grounds are all "natural ground"); the name when absent.
    #[serde(default)]
    pub class: Option<String>,
    /// Patch centre, m.
    pub center_m: [f32; 2],
    /// Half sizes along the patch's own x and y, m.
    pub half_size_m: [f32; 2],
    /// The patch's rotation about z, deg (0: sides along the machine's x and y).
    #[serde(default)]
    pub yaw_deg: f32,
    /// Diffuse reflectance at the LiDAR's 905 nm, 0..1.
    pub reflectance: f32,
    /// The soil's mechanics, which the bucket's cutting force comes from (`sim::soil`).
    pub soil: crate::sim::soil::SoilProperties,
}

/// Worker or vehicle.
#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum ActorKind {
    /// 0.5 × 0.5 × 1.8 m.
    Worker,
    /// 2 × 4 × 2 m (width × length × height).
    Vehicle,
}

impl ActorKind {
    /// Default size (length along the heading, width, height), m.
    pub fn size_m(self) -> [f32; 3] {
        match self {
            Self::Worker => [0.5, 0.5, 1.8],
            Self::Vehicle => [4.0, 2.0, 2.0],
        }
    }
}

/// An object on a piecewise-linear path.
#[derive(Debug, Clone, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Actor {
    /// Name for the report.
    pub name: String,
    /// Worker or vehicle.
    pub kind: ActorKind,
    /// Size override (length, width, height), m.
    #[serde(default)]
    pub size_m: Option<[f32; 3]>,
    /// Waypoints `[t_s, x_m, y_m]`, in time order; before the first and after the last the actor
    /// stands still.
    pub path: Vec<[f32; 3]>,
    /// Heading when standing still, deg (otherwise the direction of travel).
    #[serde(default)]
    pub heading_deg: f32,
    /// LiDAR reflectivity, 0..255.
    #[serde(default = "default_actor_reflectivity")]
    pub reflectivity: u8,
    /// Walk the path again and again (time modulo the last waypoint's time).
    #[serde(default)]
    pub repeat: bool,
}

fn default_actor_reflectivity() -> u8 {
    60
}

/// Joint angles, deg.
#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    /// Boom from the horizontal.
    pub boom_deg: f32,
    /// Arm relative to the boom.
    pub arm_deg: f32,
    /// Bucket relative to the arm.
    pub bucket_deg: f32,
    /// Swing angle.
    pub swing_deg: f32,
}

impl Default for Pose {
    fn default() -> Self {
        Self {
            boom_deg: 20.0,
            arm_deg: -100.0,
            bucket_deg: -90.0,
            swing_deg: 0.0,
        }
    }
}

/// One command of the operator-like script, effective from `t_s`.
#[derive(Debug, Clone, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Command {
    /// Start time, s.
    pub t_s: f32,
    /// Swing rate demanded, deg/s (held until the next command that sets it).
    #[serde(default)]
    pub swing_rate_deg_s: Option<f32>,
    /// Swing target, deg (the swing goes there at the maximum rate and stops).
    #[serde(default)]
    pub swing_to_deg: Option<f32>,
    /// Boom target, deg.
    #[serde(default)]
    pub boom_deg: Option<f32>,
    /// Arm target, deg.
    #[serde(default)]
    pub arm_deg: Option<f32>,
    /// Bucket target, deg.
    #[serde(default)]
    pub bucket_deg: Option<f32>,
}

/// A dig cycle: swing to the dig site, lower, drag the bucket through the ground to the
/// depth, curl, raise, swing to the dump side, dump, swing back.
#[derive(Debug, Clone, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Dig {
    /// Start time, s.
    pub t_s: f32,
    /// Bearing of the dig site, deg.
    pub swing_deg: f32,
    /// Cut depth, m: below the undisturbed ground, or below the bottom left by earlier digs at
    /// the same bearing (±5°), so that successive digs deepen the trench.
    pub depth_m: f32,
    /// Bearing of the dump site, deg.
    #[serde(default = "default_dump_deg")]
    pub dump_deg: f32,
}

fn default_dump_deg() -> f32 {
    90.0
}

/// The machine's script.
#[derive(Debug, Clone, Deserialize, serde::Serialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct MachineScript {
    /// Pose at t = 0.
    #[serde(default)]
    pub initial: Pose,
    /// Operator commands in time order.
    #[serde(default)]
    pub command: Vec<Command>,
    /// Dig cycles in time order.
    #[serde(default)]
    pub dig: Vec<Dig>,
    /// Repeat the commands with this period, s (for long benchmark runs).
    #[serde(default)]
    pub repeat_s: Option<f32>,
    /// How the operator ends each dig cycle (default: quick).
    #[serde(default)]
    pub cycle: DigCycle,
}

/// How a dig cycle ends after the drag.
#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DigCycle {
    /// Curl while lifting and swing to the dump at once (the soil runs out of the half-open
    /// bucket as it leaves the trench: little is carried).
    #[default]
    Quick,
    /// Curl in the ground until the opening faces up, lift, hold the bucket still in front of
    /// the stereo camera for the bucket-view scan, then swing to dump (15 s as well).
    Measuring,
}

impl MachineScript {
    /// Whether the operator asks for swing motion at `t_s`: the latest command at or before it
    /// that drives the swing demands a rate other than zero or a target (a target may be
    /// reached already: counted as asking), or the script digs (its cycles swing). A released
    /// brake is followed by motion only when this holds.
    pub fn swing_demanded_at(&self, t_s: f32) -> bool {
        if !self.dig.is_empty() {
            return true;
        }
        let t = match self.repeat_s {
            Some(p) if p > 0.0 => t_s.rem_euclid(p),
            _ => t_s,
        };
        self.command
            .iter()
            .rev()
            .filter(|c| c.t_s <= t)
            .find_map(|c| match (c.swing_rate_deg_s, c.swing_to_deg) {
                (_, Some(_)) => Some(true),
                (Some(r), None) => Some(r != 0.0),
                (None, None) => None,
            })
            .unwrap_or(false)
    }
}

/// Whether a run must, must not, or may show EMERGENCY.
#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Emergency {
    /// An EMERGENCY brake frame before any contact.
    Required,
    /// Not one EMERGENCY frame (false alarms are counted).
    Forbidden,
    /// No verdict on it.
    #[default]
    Any,
}

/// What the run must show.
#[derive(Debug, Clone, Deserialize, serde::Serialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct Expect {
    /// EMERGENCY verdict.
    #[serde(default)]
    pub emergency: Emergency,
    /// Actors whose approach must be braked for (by name); empty: any.
    #[serde(default)]
    pub hazard_actors: Vec<String>,
    /// At most this many confirmed tracks that match no actor.
    #[serde(default)]
    pub false_tracks_max: Option<u32>,
    /// Every actor is one confirmed track id (no switches, no splits).
    #[serde(default)]
    pub one_track_id_per_actor: bool,
    /// At most this many EMERGENCY episodes for a hazard after start-up (fault reactions, every
    /// frame with a fault reason, are judged by their own verdict).
    #[serde(default)]
    pub emergency_episodes_max: Option<u32>,
    /// After a hold, the machine is released and moves again within this long of a restart
    /// becoming safe in truth, s.
    #[serde(default)]
    pub resume_within_s: Option<f64>,
    /// Position error bounds of single actors while tracked.
    #[serde(default)]
    pub position_rmse: Vec<RmseBound>,
}

/// An actor's position error bound.
#[derive(Debug, Clone, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RmseBound {
    /// Actor name.
    pub actor: String,
    /// Largest position error RMS while tracked, m.
    pub max_m: f64,
}

impl Material {
    /// The survey label: `class`, or the name.
    pub fn label(&self) -> &str {
        self.class.as_deref().unwrap_or(&self.name)
    }

    /// Whether `p` (machine frame, m) is on this patch.
    pub fn contains(&self, p: [f32; 2]) -> bool {
        let (s, c) = self.yaw_deg.to_radians().sin_cos();
        let (dx, dy) = (p[0] - self.center_m[0], p[1] - self.center_m[1]);
        // into the patch's frame
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        u.abs() <= self.half_size_m[0] && v.abs() <= self.half_size_m[1]
    }
}

impl Scenario {
    /// The labelled survey's text, if the scenario names one: a shipped survey by name, or a
    /// file.
    pub fn train_csv(&self) -> Result<Option<String>, ScenarioError> {
        let Some(t) = &self.train else {
            return Ok(None);
        };
        if let Some((_, text)) = BUILTIN_TRAIN.iter().find(|(n, _)| n == t) {
            return Ok(Some((*text).to_string()));
        }
        std::fs::read_to_string(t)
            .map(Some)
            .map_err(|e| ScenarioError::NotFound(t.clone(), e))
    }

    /// The machine this scenario runs: `base` with the scenario's LiDAR mount, if it has one.
    pub fn machine(
        &self,
        base: machine_model::config::MachineConfig,
    ) -> machine_model::config::MachineConfig {
        machine_model::config::MachineConfig {
            lidar: self.lidar.unwrap_or(base.lidar),
            ..base
        }
    }

    /// A shipped scenario by name, or a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self, ScenarioError> {
        if let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return Self::parse(text, name_or_path);
        }
        if let Some(text) = crate::faults::scenario_text(name_or_path) {
            return Self::parse(&text, name_or_path);
        }
        let text = std::fs::read_to_string(Path::new(name_or_path))
            .map_err(|e| ScenarioError::NotFound(name_or_path.into(), e))?;
        Self::parse(&text, name_or_path)
    }

    /// Parses and validates.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        let mut s: Self = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            origin: origin.into(),
            source: Box::new(e),
        })?;
        if let Some(g) = &s.coverage {
            if let Some((field, why)) = g.invalid() {
                return Err(ScenarioError::Invalid {
                    origin: origin.into(),
                    field: field.into(),
                    value: format!("{g:?}"),
                    why,
                });
            }
            if s.duration_s < g.duration_s() {
                return Err(ScenarioError::Invalid {
                    origin: origin.into(),
                    field: "duration_s".into(),
                    value: s.duration_s.to_string(),
                    why:
                        "shorter than the coverage grid needs (start_s + (positions + 1) × dwell_s)",
                });
            }
            s.actor.push(g.test_body());
        }
        s.validate(origin)?;
        Ok(s)
    }

    fn validate(&self, origin: &str) -> Result<(), ScenarioError> {
        let bad = |field: String, value: String, why| {
            Err(ScenarioError::Invalid {
                origin: origin.into(),
                field,
                value,
                why,
            })
        };
        if !(self.duration_s.is_finite() && self.duration_s > 0.0 && self.duration_s <= 3600.0) {
            return bad(
                "duration_s".into(),
                self.duration_s.to_string(),
                "must be in (0, 3600] s",
            );
        }
        if let Some(f) = &self.fault {
            if !(f.at_s.is_finite() && f.at_s > 0.0 && f.at_s < self.duration_s) {
                return bad(
                    "fault.at_s".into(),
                    f.at_s.to_string(),
                    "must be within the run: in (0, duration_s) s",
                );
            }
        }
        let g = &self.ground;
        if !g.height_m.is_finite() || g.slope.iter().any(|s| !s.is_finite() || s.abs() > 1.0) {
            return bad(
                "ground".into(),
                format!("{g:?}"),
                "height must be finite and |slope| ≤ 1",
            );
        }
        if !(g.reflectance >= 0.0 && g.reflectance <= 1.0) {
            return bad(
                "ground.reflectance".into(),
                format!("{}", g.reflectance),
                "in [0, 1]",
            );
        }
        for (i, f) in g.feature.iter().enumerate() {
            let radius_ok = f.radius_m > 0.1 && f.radius_m < 50.0;
            let amplitude_ok = f.amplitude_m >= 0.0 && f.amplitude_m < 5.0;
            if !radius_ok || !amplitude_ok || f.center_m.iter().any(|c| !c.is_finite()) {
                return bad(
                    format!("ground.feature[{i}]"),
                    format!("{f:?}"),
                    "radius in (0.1, 50) m, amplitude in [0, 5) m, finite centre",
                );
            }
        }
        for (i, m) in self.material.iter().enumerate() {
            if m.half_size_m.iter().any(|h| !(*h > 0.0 && h.is_finite()))
                || !(m.reflectance >= 0.0 && m.reflectance <= 1.0)
            {
                return bad(
                    format!("material[{i}] ({})", m.name),
                    format!("{m:?}"),
                    "half sizes > 0, reflectance in [0, 1]",
                );
            }
            if let Some((key, range)) = m.soil.out_of_range() {
                return bad(
                    format!("material[{i}] ({}).soil.{key}", m.name),
                    format!("{:?}", m.soil),
                    range,
                );
            }
        }
        for (i, a) in self.actor.iter().enumerate() {
            if a.path.is_empty() {
                return bad(
                    format!("actor[{i}] ({}).path", a.name),
                    "[]".into(),
                    "needs at least one waypoint [t_s, x_m, y_m]",
                );
            }
            if a.path.iter().flatten().any(|v| !v.is_finite())
                || a.path.windows(2).any(|w| w[1][0] < w[0][0])
            {
                return bad(
                    format!("actor[{i}] ({}).path", a.name),
                    format!("{:?}", a.path),
                    "waypoints must be finite and in time order",
                );
            }
            if let Some(sz) = a.size_m {
                if sz.iter().any(|v| !(*v > 0.05 && *v < 20.0)) {
                    return bad(
                        format!("actor[{i}] ({}).size_m", a.name),
                        format!("{sz:?}"),
                        "each side in (0.05, 20) m",
                    );
                }
            }
        }
        if let Some((field, why)) = self.stereo.invalid() {
            return bad(field.into(), format!("{:?}", self.stereo), why);
        }
        if let Some(v) = self
            .planned_m3
            .filter(|v| !(v.is_finite() && *v > 0.0 && *v < 1e6))
        {
            return bad(
                "planned_m3".into(),
                v.to_string(),
                "a finite volume in (0, 1e6) m³",
            );
        }
        let m = &self.machine;
        if m.command.windows(2).any(|w| w[1].t_s < w[0].t_s)
            || m.dig.windows(2).any(|w| w[1].t_s < w[0].t_s)
        {
            return bad(
                "machine".into(),
                "commands/digs".into(),
                "commands and digs must be in time order",
            );
        }
        for (i, d) in m.dig.iter().enumerate() {
            if !(d.depth_m > 0.0 && d.depth_m <= 0.5) {
                return bad(
                    format!("machine.dig[{i}].depth_m"),
                    d.depth_m.to_string(),
                    "must be in (0, 0.5] m",
                );
            }
        }
        for b in &self.expect.position_rmse {
            let bound_ok = b.max_m > 0.0;
            if !self.actor.iter().any(|a| a.name == b.actor) || !bound_ok {
                return bad(
                    "expect.position_rmse".into(),
                    format!("{b:?}"),
                    "names no actor of this scenario, or its bound is not > 0",
                );
            }
        }
        if self.actor.len() > 64 {
            return bad(
                "actor".into(),
                self.actor.len().to_string(),
                "at most 64 actors (the simulator reports which ones each packet hit in 64 bits)",
            );
        }
        for name in &self.expect.hazard_actors {
            if !self.actor.iter().any(|a| &a.name == name) {
                return bad(
                    "expect.hazard_actors".into(),
                    name.clone(),
                    "names no actor of this scenario",
                );
            }
        }
        Ok(())
    }
}

impl Actor {
    /// Size (length, width, height), m.
    pub fn size(&self) -> [f32; 3] {
        self.size_m.unwrap_or_else(|| self.kind.size_m())
    }

    /// Position `[x, y]` and heading (rad) at `t_s`, and velocity `[vx, vy]`.
    pub fn at(&self, t_s: f32) -> ([f32; 2], f32, [f32; 2]) {
        let p = &self.path;
        let period = p[p.len() - 1][0];
        let t_s = if self.repeat && period > 0.0 {
            t_s.rem_euclid(period)
        } else {
            t_s
        };
        let still = self.heading_deg.to_radians();
        let first = p[0];
        if t_s <= first[0] || p.len() == 1 {
            return ([first[1], first[2]], still, [0.0, 0.0]);
        }
        for w in p.windows(2) {
            let (a, b) = (w[0], w[1]);
            if t_s <= b[0] {
                let dt = b[0] - a[0];
                if dt <= 0.0 {
                    return ([b[1], b[2]], still, [0.0, 0.0]);
                }
                let f = (t_s - a[0]) / dt;
                let v = [(b[1] - a[1]) / dt, (b[2] - a[2]) / dt];
                let heading = if v[0] == 0.0 && v[1] == 0.0 {
                    still
                } else {
                    v[1].atan2(v[0])
                };
                return (
                    [a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])],
                    heading,
                    v,
                );
            }
        }
        let last = p[p.len() - 1];
        ([last[1], last[2]], still, [0.0, 0.0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_scenario_parses_and_validates() {
        for (name, _) in BUILTIN {
            let s = Scenario::load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(s.name, name);
        }
        assert!(BUILTIN.iter().any(|(n, _)| *n == DEFAULT));
    }

    #[test]
    fn errors_name_the_key() {
        let e = Scenario::parse(
            "name='x'\ndescription='d'\nduration_s=5\n[[actor]]\nname='w'\nkind='worker'\npath=[]\n",
            "t",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("actor[0] (w).path"), "{e}");
        let e = Scenario::parse("name='x'\ndescription='d'\nduration_s=5\nbogus=1\n", "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bogus"), "{e}");
        let e = Scenario::load("no-such-scenario").unwrap_err().to_string();
        assert!(e.contains("multi-object"), "{e}");
    }

    #[test]
    fn actors_follow_their_paths() {
        let a = Actor {
            name: "w".into(),
            kind: ActorKind::Worker,
            size_m: None,
            path: vec![[1.0, 0.0, 0.0], [3.0, 2.0, 0.0]],
            heading_deg: 90.0,
            reflectivity: 60,
            repeat: false,
        };
        assert_eq!(a.at(0.0).0, [0.0, 0.0]);
        let (p, h, v) = a.at(2.0);
        assert_eq!(p, [1.0, 0.0]);
        assert_eq!(h, 0.0);
        assert_eq!(v, [1.0, 0.0]);
        let (p, h, v) = a.at(9.0);
        assert_eq!(p, [2.0, 0.0]);
        assert!((h - 90f32.to_radians()).abs() < 1e-6);
        assert_eq!(v, [0.0, 0.0]);
    }

    #[test]
    fn swing_demand_follows_the_operator_script() {
        let parse = |machine: &str| {
            Scenario::parse(
                &format!("name='t'\ndescription='t'\nduration_s=20\n{machine}"),
                "t",
            )
            .expect("scenario")
            .machine
        };
        let m = parse("[[machine.command]]\nt_s=6.0\nswing_rate_deg_s=23.0\n[[machine.command]]\nt_s=15.0\nswing_rate_deg_s=0.0\n[[machine.command]]\nt_s=16.0\nboom_deg=10.0\n");
        for (t, want) in [
            (5.0, false),
            (6.0, true),
            (10.0, true),
            (15.7, false),
            (17.0, false),
        ] {
            assert_eq!(m.swing_demanded_at(t), want, "t = {t}");
        }
        let to = parse("[[machine.command]]\nt_s=1.0\nswing_to_deg=90.0\n");
        assert!(!to.swing_demanded_at(0.5) && to.swing_demanded_at(2.0));
        let dig = parse("[[machine.dig]]\nt_s=1.0\nswing_deg=0.0\ndepth_m=0.1\n");
        assert!(dig.swing_demanded_at(0.0));
        let rep = parse("[machine]\nrepeat_s=10.0\n[[machine.command]]\nt_s=0.0\nswing_rate_deg_s=20.0\n[[machine.command]]\nt_s=5.0\nswing_rate_deg_s=0.0\n");
        assert!(rep.swing_demanded_at(12.0) && !rep.swing_demanded_at(17.0));
    }
}
