//! The machine configuration: geometry (thesis 3.3.1, table 5.1) and transducer calibration
//! (3.4). One TOML file per machine (`config/machine.toml` for the thesis mini excavator),
//! loaded and validated once at start ([`MachineConfig::load`], std only); the plain structs
//! are no_std so that safety-core's library takes a validated copy.

/// Error found while checking a configuration.
#[derive(Debug, Clone, thiserror::Error)]
pub enum ConfigError {
    /// A value is missing its physical meaning (non-finite, non-positive, inverted range…).
    #[error("machine config: {field} = {value} is invalid: {why}")]
    Invalid {
        /// Dotted path of the field.
        field: &'static str,
        /// The value found.
        value: f64,
        /// What is expected.
        why: &'static str,
    },
    /// A value outside the range that keeps its meaning (for a safety tunable: the range that
    /// keeps the fail-safe meaningful).
    #[error("machine config: {field} = {} is outside its allowed range [{}, {}] {unit}: {why}; set it within the range", Short(*value), Short(*min), Short(*max))]
    OutOfRange {
        /// Dotted path of the field.
        field: &'static str,
        /// The value found.
        value: f64,
        /// Smallest value allowed (may follow from other values of the file).
        min: f64,
        /// Largest value allowed (may follow from other values of the file).
        max: f64,
        /// Unit of the three numbers.
        unit: &'static str,
        /// Why the range is what it is.
        why: &'static str,
    },
    /// A value of a file was refused: where it is (file, line) and the refusal.
    #[cfg(feature = "std")]
    #[error("{path}{}: {error}", line.map(|l| std::format!(" line {l}")).unwrap_or_default())]
    InFile {
        /// The file (or the origin of the text).
        path: std::string::String,
        /// 1-based line of the key, when it is in the file (absent: a default was used).
        line: Option<usize>,
        /// The refusal.
        error: std::boxed::Box<ConfigError>,
    },
    /// The file could not be read.
    #[cfg(feature = "std")]
    #[error("cannot read machine config {path}: {source}; pass --config with an existing file")]
    Read {
        /// The path.
        path: std::string::String,
        /// The OS error.
        source: std::sync::Arc<std::io::Error>,
    },
    /// The file is not valid TOML for this schema.
    #[cfg(feature = "std")]
    #[error("machine config {path} does not parse: {message}")]
    Parse {
        /// The path.
        path: std::string::String,
        /// The parser's message (line and column included).
        message: std::string::String,
    },
}

/// A number as the machine file would write it: the shortest text that reads back as the same
/// `f32` (`1e30`, `0.25`), not the `f64` expansion of an `f32`.
#[derive(Debug, Clone, Copy)]
struct Short(f64);

impl core::fmt::Display for Short {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{:?}", self.0 as f32)
    }
}

/// Linear voltage calibration of an LVDT (eq. 3-1).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct LvdtCal {
    /// Output at the retracted end, V.
    pub v_min: f32,
    /// Output at the extended end, V.
    pub v_max: f32,
    /// Stroke between the two ends, m.
    pub stroke_max_m: f32,
}

/// Linear calibration of the pressure transmitters (0-10 V → 0-600 bar).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct PressureCal {
    /// Output at 0 bar, V.
    pub v_min: f32,
    /// Output at full scale, V.
    pub v_max: f32,
    /// Full scale, bar.
    pub p_max_bar: f32,
}

/// Calibration of the swing encoder (0.5-4.5 V over 360°).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct SwingCal {
    /// Output at 0°, V.
    pub v_min: f32,
    /// Output at `range_deg`, V.
    pub v_max: f32,
    /// Angle range, degrees.
    pub range_deg: f32,
    /// Angle of the machine's forward direction in encoder degrees.
    pub offset_deg: f32,
}

/// Hydraulic cylinder of one link: bore and rod (areas for eq. 3-2), and where its travel ends
/// (the datasheet's retracted pin-to-pin length and stroke: the joint range is where the
/// linkage puts the pins within them, and LVDT stroke 0 is the retracted length).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct CylinderCal {
    /// Piston (bore) diameter, m.
    pub bore_m: f32,
    /// Rod diameter, m.
    pub rod_m: f32,
    /// Pin-to-pin length fully retracted, m.
    pub closed_length_m: f32,
    /// Stroke from fully retracted to fully extended, m (at most the LVDT's measurement
    /// length).
    pub stroke_m: f32,
    /// Head-side (piston) area A_H, m².
    #[cfg_attr(feature = "serde", serde(skip))]
    pub head_area_m2: f32,
    /// Rod-side (annulus) area A_R, m².
    #[cfg_attr(feature = "serde", serde(skip))]
    pub rod_area_m2: f32,
}

/// Per-link triple in the order boom, arm, bucket.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct PerLink<T> {
    /// Boom.
    pub boom: T,
    /// Arm.
    pub arm: T,
    /// Bucket.
    pub bucket: T,
}

impl<T: Copy> PerLink<T> {
    /// As an array indexed by `msg::Link`.
    pub fn as_array(&self) -> [T; 3] {
        [self.boom, self.arm, self.bucket]
    }
}

/// Transducer calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct SensorCal {
    /// LVDTs.
    pub lvdt: PerLink<LvdtCal>,
    /// Pressure transmitters (all six alike).
    pub pressure: PressureCal,
    /// Swing encoder.
    pub swing: SwingCal,
}

/// Link lengths and joint limits (thesis 3.3.1).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct LinkGeometry {
    /// Link length, m.
    pub length_m: f32,
    /// Joint angle limits [min, max], degrees.
    pub limits_deg: [f32; 2],
}

#[cfg(feature = "serde")]
fn thesis_bucket_width_m() -> f32 {
    0.381
}

/// Machine geometry; the linkage dimensions of table 5.1 are used by the kinematics.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct Geometry {
    /// Boom, arm and bucket.
    pub links: PerLink<LinkGeometry>,
    /// Distance from the swing axis to the boom foot, m ("d" in fig. 4.8).
    pub boom_foot_offset_m: f32,
    /// Height of the boom foot above the ground (machine-frame z), m.
    pub boom_foot_height_m: f32,
    /// Radius of the upper structure (cab, counterweight) around the swing axis, m.
    pub body_radius_m: f32,
    /// Height of the upper structure's top above the ground, m.
    pub body_height_m: f32,
    /// Width of the bucket's cutting edge, m (thesis 6.5.1: 15 in = 0.381 m).
    #[cfg_attr(feature = "serde", serde(default = "thesis_bucket_width_m"))]
    pub bucket_width_m: f32,
    /// The boom cylinder's triangle (table 5.1: FB, FG, α_b, β_b).
    pub boom_cylinder: BoomCylinderMount,
    /// The arm cylinder's triangle (table 5.1: HC, CK, α_a, β_a).
    pub arm_cylinder: ArmCylinderMount,
    /// The bucket's four-bar (table 5.1: LN, NM, PQ, DQ, ND, α_k, β_k).
    pub bucket_linkage: BucketLinkage,
}

/// The boom cylinder's triangle at the boom foot (thesis table 5.1: FB, FG, α_b, β_b; used by
/// eq. 5-2, 5-3). The cylinder's pin-to-pin length `S_b` closes the triangle F-B-G:
///
/// ```text
///              G  rod pin, on the boom
///             /|
///        FG  / |  S_b (cylinder, pin to pin)
///           /  |
///  boom    F---B  base pin, on the upper structure
///  foot       FB
/// ```
///
/// Around F the angles add up to a half turn: `θ_b = π − β_b − α_b − Φ_b` (eq. 5-3), with
/// `Φ_b` the triangle's angle at F. Only the sum `α_b + β_b` enters the kinematics.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct BoomCylinderMount {
    /// FB: boom foot pivot F to the cylinder's base pin B, m.
    pub foot_to_base_pin_m: f32,
    /// FG: boom foot pivot F to the cylinder's rod pin G on the boom, m.
    pub foot_to_rod_pin_m: f32,
    /// α_b: at F, the angle of the base pin's line F-B from the horizontal, degrees.
    pub base_pin_angle_deg: f32,
    /// β_b: at F, the angle between the rod pin's line F-G and the boom's centre line, degrees.
    pub rod_pin_angle_deg: f32,
}

/// The arm cylinder's triangle at the arm joint C (thesis table 5.1: HC, CK, α_a, β_a; used by
/// eq. 5-4, 5-5). The cylinder runs from its base pin H on the boom to its rod pin K on the
/// arm's tail behind C:
///
/// ```text
///   H  base pin, on the boom
///    \
///  HC \      S_a (cylinder H-K)
///      C---K  rod pin, on the arm's tail
///  arm    CK
///  joint
/// ```
///
/// Around C the angles add up to a full turn: the arm angle's magnitude is
/// `2π − β_a − α_a − Φ_a` (eq. 5-5), `Φ_a` the triangle's angle at C.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct ArmCylinderMount {
    /// HC: arm joint C to the cylinder's base pin H on the boom, m.
    pub joint_to_base_pin_m: f32,
    /// CK: arm joint C to the cylinder's rod pin K on the arm, m.
    pub joint_to_rod_pin_m: f32,
    /// α_a: at C, the angle between the boom's centre line and the base pin's line C-H, degrees.
    pub base_pin_angle_deg: f32,
    /// β_a: at C, the angle between the rod pin's line C-K and the arm's centre line, degrees.
    pub rod_pin_angle_deg: f32,
}

/// The bucket's four-bar N-M-Q-D driven by the bucket cylinder L-M (thesis table 5.1: LN, NM,
/// PQ, DQ, ND, α_k, β_k; used by eq. 5-6..5-12; fig. 5.10):
///
/// ```text
///   L  cylinder base pin, on the arm
///    \
///  LN \   S_k (cylinder L-M)
///      N------M  rocker pin (P of eq. 5-8, 5-9: the coupler hangs here)
///  ND  | NM    \
///      |        \ PQ  coupler
///      D--------Q
///  bucket  DQ   bucket link pin, on the bucket
///  joint
/// ```
///
/// N is the rocker's pivot on the arm, ND the four-bar's ground link along the arm.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct BucketLinkage {
    /// LN: rocker pivot N to the bucket cylinder's base pin L on the arm, m.
    pub pivot_to_cylinder_base_m: f32,
    /// NM: the rocker, pivot N to its pin M (cylinder rod and coupler), m.
    pub rocker_m: f32,
    /// PQ: the coupler, rocker pin to the bucket's link pin Q, m.
    pub coupler_m: f32,
    /// DQ: bucket joint D to the bucket's link pin Q, m.
    pub bucket_link_m: f32,
    /// ND: rocker pivot N to the bucket joint D (the four-bar's ground link), m.
    pub pivot_to_bucket_joint_m: f32,
    /// β_k (β_4 of eq. 5-7): at N, the fixed angle that with the cylinder triangle's angle
    /// closes the rocker angle: `MND = π − β_k − Φ_k`, degrees.
    pub pivot_angle_deg: f32,
    /// α_k: at D, the fixed angle between the bucket link D-Q and the bucket's centre line
    /// (`θ_k = 3π − μ − α_k`, eq. 5-12), degrees.
    pub bucket_link_angle_deg: f32,
}

/// Tunables of the safety function, the machine file's `[safety.*]` sections. The groups
/// mirror safety-core's `CoreConfig` (`freshness` → its input monitor, `tracking` and
/// `association` → its tracker, `working_area` → its safety indices, `levels` → its level
/// decision, `rate_filters` → its joint and swing rate filters). The thesis gives no numbers:
/// each default below is the shipped file's, with the reason there; every value is checked at
/// load against the range in [`SafetyParams::ranges`], which says why it is what it is.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct SafetyParams {
    /// `[safety.freshness]`: how old an input may be before the core brakes.
    pub freshness: FreshnessParams,
    /// `[safety.tracking]`: the tracks' Kalman filters and their management.
    pub tracking: TrackingParams,
    /// `[safety.association]`: the JPDA between boxes and tracks.
    pub association: AssociationParams,
    /// `[safety.working_area]`: the working-area prediction, swing and clearances
    /// (eq. 4-12..4-22).
    pub working_area: WorkingAreaParams,
    /// `[safety.levels]`: the safe / warning / emergency thresholds (thesis 4.5).
    pub levels: LevelParams,
    /// `[safety.rate_filters]`: the joint and swing rate filters.
    pub rate_filters: RateFilterParams,
    /// `[safety.intervention]`: the graded intervention and the keyed override
    /// ([`crate::intervention`]); its defaults when absent.
    #[cfg_attr(feature = "serde", serde(default))]
    pub intervention: crate::intervention::InterventionParams,
}

/// Input freshness (safety-core's input monitor).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct FreshnessParams {
    /// Oldest detection frame the core still uses, s (default 0.25: 2.5 LiDAR periods at
    /// 10 Hz).
    pub detections_max_age_s: f32,
    /// Oldest machine state the core still uses, s (default 0.03: three ECU cycles at 100 Hz).
    pub machine_state_max_age_s: f32,
    /// How long a refused input keeps its fault (and the brake) after the last refusal, s
    /// (default 0.1).
    pub fault_hold_s: f32,
    /// The fastest a cylinder's stroke can change, m/s (default 1.0): a faster change between
    /// two machine states is a transducer fault (a broken LVDT wire reads 0 V, a valid
    /// reading of a 0-5 V transducer), latched until the safety core restarts.
    pub stroke_rate_max_m_s: f32,
}

/// The tracks' filters (an IMM of two constant-velocity Kalman models) and track management.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct TrackingParams {
    /// The manoeuvring model's white-acceleration power spectral density per axis (x, y, z),
    /// m²/s³ (default [4, 4, 0.4]).
    pub accel_psd_m2_s3: [f32; 3],
    /// The quiet model's white-acceleration density per axis, m²/s³ (default
    /// [0.1, 0.1, 0.01]; below the manoeuvring model's on every axis).
    pub quiet_accel_psd_m2_s3: [f32; 3],
    /// Mean time between manoeuvres, s (default 3).
    pub quiet_mean_s: f32,
    /// Mean duration of a manoeuvre, s (default 1).
    pub manoeuvre_mean_s: f32,
    /// Standard deviation of a box centre per axis, m (default [0.1, 0.1, 0.1]).
    pub meas_std_m: [f32; 3],
    /// Standard deviation of a new track's velocity, m/s (default 2).
    pub init_vel_std_m_s: f32,
    /// Hits that confirm a track (default 3), within `confirm_window_s`.
    pub confirm_hits: u8,
    /// Window in which `confirm_hits` hits confirm a track, s (default 0.5).
    pub confirm_window_s: f32,
    /// A track unseen this long is deleted, s (default 0.5).
    pub delete_after_s: f32,
    /// A box explained by the tracks with less than this association weight starts a track of
    /// its own (default 0.1).
    pub weak_beta: f32,
}

/// The joint probabilistic data association between boxes and tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct AssociationParams {
    /// Probability that a track's own box falls inside its gate, P_G (default 0.99).
    pub gate_probability: f32,
    /// Probability that a tracked object gives a box in a pass, P_D (default 0.9).
    pub detection_probability: f32,
    /// False boxes per cubic metre (default 0.001), 1/m³.
    pub clutter_density_per_m3: f32,
    /// Joint events enumerated per cluster at most (default 4096: bounded time).
    pub max_joint_events: u32,
}

/// Working-area prediction (eq. 4-12), the swing and the clearances (eq. 4-17, 4-20, 4-21).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct WorkingAreaParams {
    /// Horizon of the working-area prediction, s (default 1).
    pub horizon_s: f32,
    /// Steps of the prediction over the horizon (eq. 4-12's `i`; default 10).
    pub horizon_steps: u8,
    /// Standard deviation of the joint rates from the LVDTs (eq. 4-12), rad/s (default 0.02).
    pub joint_rate_noise_std_rad_s: f32,
    /// Bucket clearance `B_c`, m (default 0.3; at least half the bucket width).
    pub bucket_clearance_m: f32,
    /// The swing brake's deceleration `α_decel,max`, rad/s² (default 1.5; also the
    /// deceleration the brake command asks for).
    pub swing_decel_max_rad_s2: f32,
    /// The swing's top rate, rad/s (default 1).
    pub swing_rate_max_rad_s: f32,
    /// The swing's largest acceleration from rest, rad/s² (default 1.5): a restart towards a
    /// track is rated with it before the brake is released.
    pub swing_accel_max_rad_s2: f32,
    /// Sensor uncertainty `u_sensor` of eq. 4-21, m (default 0.05).
    pub u_sensor_m: f32,
    /// Control uncertainty `u_control` of eq. 4-21, m (default 0.1).
    pub u_control_m: f32,
    /// Minimum clearance to a person `d_min` of eq. 4-21, m (default 0.5).
    pub d_min_m: f32,
}

impl Default for WorkingAreaParams {
    /// The shipped machine file's values (a test holds the two together): 1 s horizon in 10
    /// steps (fig. 6.4 predicts 1 s); σ 0.02 rad/s (LVDT-derived rates); B_c 0.3 m (half a
    /// bucket width); mini-excavator swing: 1.0 rad/s max, 1.5 rad/s² braking and as the
    /// largest acceleration from rest; u_sensor 0.05 m (VLP-16 ±3 cm + box), u_control 0.1 m,
    /// d_min 0.5 m.
    fn default() -> Self {
        Self {
            horizon_s: 1.0,
            horizon_steps: 10,
            joint_rate_noise_std_rad_s: 0.02,
            bucket_clearance_m: 0.3,
            swing_decel_max_rad_s2: 1.5,
            swing_rate_max_rad_s: 1.0,
            swing_accel_max_rad_s2: 1.5,
            u_sensor_m: 0.05,
            u_control_m: 0.1,
            d_min_m: 0.5,
        }
    }
}

/// Level thresholds (thesis 4.5) and the prediction look-ahead (fig. 6.4).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct LevelParams {
    /// Time to collision below which the level is warning, s (default 3).
    pub warning_ttc_s: f32,
    /// Time to collision below which the level is emergency (brake), s (default 1.5).
    pub emergency_ttc_s: f32,
    /// Warning index (eq. 4-22) below which the level is warning (default 2).
    pub warning_index: f32,
    /// Warning index below which the level is emergency (default 1).
    pub emergency_index: f32,
    /// A lower level must hold this long before the level drops, s (default 1).
    pub release_hold_s: f32,
    /// How far ahead the predicted state is rated, s (default 1, fig. 6.4).
    pub predict_ahead_s: f32,
}

/// Rate filters (one constant-acceleration Kalman filter per channel).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct RateFilterParams {
    /// The swing encoder's angle noise, rad (default 0.003).
    pub swing_angle_std_rad: f32,
    /// The swing's jerk power spectral density, rad²/s⁵ (default 1).
    pub swing_jerk_psd_rad2_s5: f32,
    /// Swing accelerations below this are taken as zero, rad/s² (default 0.3), so that a
    /// machine at rest is not predicted to start swinging by itself.
    pub swing_accel_deadband_rad_s2: f32,
    /// The joint angles' noise from the LVDTs, rad (default 0.002).
    pub joint_angle_std_rad: f32,
    /// A joint's jerk power spectral density, rad²/s⁵ (default 1).
    pub joint_jerk_psd_rad2_s5: f32,
}

/// A safety tunable's allowed range, and why: the bounds keep the fail-safe meaningful (a
/// freshness limit so long that a dead input is never noticed, a brake claimed stronger than
/// any swing brake, thresholds so low that the brake comes too late are refused at load).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// Key path in the machine file.
    pub field: &'static str,
    /// Smallest value allowed.
    pub min: f64,
    /// Largest value allowed.
    pub max: f64,
    /// Unit.
    pub unit: &'static str,
    /// Why the range is what it is.
    pub why: &'static str,
}

impl Range {
    /// `v` if it is finite and within the range, else the refusal naming key, value and range.
    pub fn check(&self, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v >= self.min && v <= self.max {
            Ok(())
        } else {
            Err(ConfigError::OutOfRange {
                field: self.field,
                value: v,
                min: self.min,
                max: self.max,
                unit: self.unit,
                why: self.why,
            })
        }
    }
}

/// A [`Range`] (a `const fn` for the tables of allowed ranges).
pub(crate) const fn range(
    field: &'static str,
    min: f64,
    max: f64,
    unit: &'static str,
    why: &'static str,
) -> Range {
    Range {
        field,
        min,
        max,
        unit,
        why,
    }
}

impl SafetyParams {
    /// Every key's allowed range. `lidar_period_s` (from `[lidar] rotation_hz`) and the
    /// geometry give the bounds that depend on the machine; a few bounds depend on other keys of
    /// this section (the warning thresholds on the emergency ones, the emergency TTC on the
    /// swing's stopping time).
    pub fn ranges(&self, lidar_period_s: f64, bucket_width_m: f64) -> [(Range, f64); 42] {
        let f = f64::from;
        let min3 = |a: [f32; 3]| f(a[0].min(a[1]).min(a[2]));
        let max3 = |a: [f32; 3]| f(a[0].max(a[1]).max(a[2]));
        // time for the swing to stop from its largest rate at the largest deceleration
        let stop_s = f(self.working_area.swing_rate_max_rad_s)
            / f(self.working_area.swing_decel_max_rad_s2).max(1e-9);
        [
            (range("safety.freshness.detections_max_age_s", 0.02, 2.5 * lidar_period_s, "s",
                "at most 2.5 LiDAR periods ([lidar] rotation_hz), or a dead perception goes unnoticed for longer; at least two safety cycles"),
                f(self.freshness.detections_max_age_s)),
            (range("safety.freshness.machine_state_max_age_s", 0.015, 0.1, "s",
                "the ECU sends every 10 ms: at least 1.5 ECU periods, at most 0.1 s, or the swing is rated from where it was"),
                f(self.freshness.machine_state_max_age_s)),
            (range("safety.freshness.fault_hold_s", 0.02, 5.0, "s",
                "a refused input must brake for at least two safety cycles, and not hold the brake for minutes"),
                f(self.freshness.fault_hold_s)),
            (range("safety.freshness.stroke_rate_max_m_s", 0.2, 5.0, "m/s",
                "above the cylinders' fastest rod speed (a mini excavator's: under 0.5 m/s), below what a broken wire's jump to 0 V looks like in one 10 ms cycle"),
                f(self.freshness.stroke_rate_max_m_s)),
            (range("safety.tracking.accel_psd_m2_s3", 0.1, 100.0, "m2/s3",
                "the manoeuvring model: workers and vehicles start, stop and turn within a second (white-acceleration density of each axis)"),
                min3(self.tracking.accel_psd_m2_s3)),
            (range("safety.tracking.accel_psd_m2_s3", 0.1, 100.0, "m2/s3",
                "the manoeuvring model: workers and vehicles start, stop and turn within a second (white-acceleration density of each axis)"),
                max3(self.tracking.accel_psd_m2_s3)),
            (range("safety.tracking.quiet_accel_psd_m2_s3", 0.001, min3(self.tracking.accel_psd_m2_s3), "m2/s3",
                "the quiet model's density is below the manoeuvring model's (accel_psd_m2_s3) on every axis"),
                f(self.tracking.quiet_accel_psd_m2_s3[0].max(self.tracking.quiet_accel_psd_m2_s3[1]).max(self.tracking.quiet_accel_psd_m2_s3[2]))),
            (range("safety.tracking.quiet_accel_psd_m2_s3", 0.001, 100.0, "m2/s3",
                "the quiet model's white-acceleration density of each axis"),
                min3(self.tracking.quiet_accel_psd_m2_s3)),
            (range("safety.tracking.quiet_mean_s", 0.1, 60.0, "s",
                "mean time between manoeuvres"),
                f(self.tracking.quiet_mean_s)),
            (range("safety.tracking.manoeuvre_mean_s", 0.1, 10.0, "s",
                "mean duration of a manoeuvre"),
                f(self.tracking.manoeuvre_mean_s)),
            (range("safety.tracking.meas_std_m", 0.01, 1.0, "m",
                "a box centre is good to centimetres, not better than the VLP-16's ±3 cm, not worse than a metre"),
                min3(self.tracking.meas_std_m)),
            (range("safety.tracking.meas_std_m", 0.01, 1.0, "m",
                "a box centre is good to centimetres, not better than the VLP-16's ±3 cm, not worse than a metre"),
                max3(self.tracking.meas_std_m)),
            (range("safety.tracking.init_vel_std_m_s", 0.1, 10.0, "m/s",
                "a new track's speed is unknown within walking and driving speeds"),
                f(self.tracking.init_vel_std_m_s)),
            (range("safety.association.gate_probability", 0.9, 0.99999, "",
                "below 0.9 the gate refuses a tenth of a tracked object's own boxes"),
                f(self.association.gate_probability)),
            (range("safety.association.detection_probability", 0.5, 0.999, "",
                "a probability; below 0.5 a miss would be the expected outcome"),
                f(self.association.detection_probability)),
            (range("safety.association.clutter_density_per_m3", 1e-6, 1.0, "1/m3",
                "false clusters per cubic metre: from practically none to one per cubic metre"),
                f(self.association.clutter_density_per_m3)),
            (range("safety.association.max_joint_events", 1.0, 1.0e6, "",
                "the JPDA event budget per cluster (bounded time)"),
                f64::from(self.association.max_joint_events)),
            (range("safety.tracking.confirm_hits", 1.0, 5.0, "",
                "more than 5 hits keeps an object unrated for half a second or more"),
                f(f32::from(self.tracking.confirm_hits))),
            (range("safety.tracking.confirm_window_s",
                (f(f32::from(self.tracking.confirm_hits)) - 0.5).max(0.5) * lidar_period_s, 2.0, "s",
                "confirm_hits passes of the sweep are (confirm_hits - 1) LiDAR periods apart: the window holds them with half a period to spare; at most 2 s"),
                f(self.tracking.confirm_window_s)),
            (range("safety.tracking.delete_after_s", 2.0 * lidar_period_s, 5.0, "s",
                "a track must outlive one missed pass (two LiDAR periods) and is not kept for longer than 5 s unseen"),
                f(self.tracking.delete_after_s)),
            (range("safety.tracking.weak_beta", 0.01, 0.9, "",
                "a box explained by the tracks less than this starts a track of its own"),
                f(self.tracking.weak_beta)),
            (range("safety.working_area.horizon_s", 0.1, 5.0, "s",
                "the working area is predicted over a horizon of the swing's stopping time"),
                f(self.working_area.horizon_s)),
            (range("safety.working_area.horizon_steps", 1.0, 100.0, "",
                "steps of the working-area prediction (eq. 4-12)"),
                f(f32::from(self.working_area.horizon_steps))),
            (range("safety.working_area.joint_rate_noise_std_rad_s", 0.001, 1.0, "rad/s",
                "σ of the joint rates from the LVDTs (eq. 4-12)"),
                f(self.working_area.joint_rate_noise_std_rad_s)),
            (range("safety.working_area.bucket_clearance_m", 0.5 * bucket_width_m, 3.0, "m",
                "at least half the bucket width (geometry.bucket_width_m): the bucket's own half-width is not a clearance"),
                f(self.working_area.bucket_clearance_m)),
            (range("safety.working_area.swing_decel_max_rad_s2", 0.1, 5.0, "rad/s2",
                "a swing brake stronger than 5 rad/s2 is not an excavator's: an overstated brake shortens the braking distance (eq. 4-20) and brakes too late"),
                f(self.working_area.swing_decel_max_rad_s2)),
            (range("safety.working_area.swing_rate_max_rad_s", 0.3, 3.0, "rad/s",
                "an understated top swing rate makes the second-order TTC optimistic"),
                f(self.working_area.swing_rate_max_rad_s)),
            (range("safety.working_area.swing_accel_max_rad_s2", 0.3, 10.0, "rad/s2",
                "the swing's largest acceleration from rest: an understated one makes a restart look safe"),
                f(self.working_area.swing_accel_max_rad_s2)),
            (range("safety.working_area.u_sensor_m", 0.03, 1.0, "m",
                "the sensor uncertainty is at least the VLP-16's ±3 cm"),
                f(self.working_area.u_sensor_m)),
            (range("safety.working_area.u_control_m", 0.0, 1.0, "m",
                "control uncertainty of the swing (eq. 4-21)"),
                f(self.working_area.u_control_m)),
            (range("safety.working_area.d_min_m", 0.3, 5.0, "m",
                "the minimum clearance to a person: at least 0.3 m"),
                f(self.working_area.d_min_m)),
            (range("safety.levels.emergency_ttc_s", stop_s.max(0.5), 10.0, "s",
                "at least the swing's stopping time from its top rate (swing_rate_max_rad_s / swing_decel_max_rad_s2) and 0.5 s"),
                f(self.levels.emergency_ttc_s)),
            (range("safety.levels.warning_ttc_s", f(self.levels.emergency_ttc_s), 20.0, "s",
                "not below the emergency TTC"),
                f(self.levels.warning_ttc_s)),
            (range("safety.levels.emergency_index", 1.0, 10.0, "",
                "below 1 the braking distance plus the margins already exceeds the clearance (eq. 4-22)"),
                f(self.levels.emergency_index)),
            (range("safety.levels.warning_index", f(self.levels.emergency_index), 100.0, "",
                "not below the emergency index"),
                f(self.levels.warning_index)),
            (range("safety.levels.release_hold_s", 0.2, 10.0, "s",
                "a lower level must hold for at least 0.2 s before the level drops"),
                f(self.levels.release_hold_s)),
            (range("safety.levels.predict_ahead_s", 0.5, 5.0, "s",
                "the predicted state looks at least half a second ahead (fig. 6.4: 1 s)"),
                f(self.levels.predict_ahead_s)),
            (range("safety.rate_filters.swing_angle_std_rad", 1e-4, 0.1, "rad",
                "the swing encoder's noise"),
                f(self.rate_filters.swing_angle_std_rad)),
            (range("safety.rate_filters.swing_jerk_psd_rad2_s5", 0.01, 100.0, "rad2/s5",
                "how fast the swing's acceleration may change"),
                f(self.rate_filters.swing_jerk_psd_rad2_s5)),
            (range("safety.rate_filters.joint_angle_std_rad", 1e-4, 0.1, "rad",
                "the joint angles' noise from the LVDTs"),
                f(self.rate_filters.joint_angle_std_rad)),
            (range("safety.rate_filters.joint_jerk_psd_rad2_s5", 0.01, 100.0, "rad2/s5",
                "how fast a joint's acceleration may change"),
                f(self.rate_filters.joint_jerk_psd_rad2_s5)),
            (range("safety.rate_filters.swing_accel_deadband_rad_s2", 0.0, 0.5, "rad/s2",
                "a wider dead band hides a real swing acceleration from the second-order TTC"),
                f(self.rate_filters.swing_accel_deadband_rad_s2)),
        ]
    }

    fn check(&self, lidar_period_s: f64, bucket_width_m: f64) -> Result<(), ConfigError> {
        for (r, v) in self.ranges(lidar_period_s, bucket_width_m) {
            r.check(v)?;
        }
        self.intervention
            .check(f64::from(self.working_area.swing_rate_max_rad_s))
    }
}

/// One machine's configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct MachineConfig {
    /// Geometry.
    pub geometry: Geometry,
    /// Cylinders.
    pub cylinders: PerLink<CylinderCal>,
    /// Transducers.
    pub sensors: SensorCal,
    /// Safety-function tunables.
    pub safety: SafetyParams,
    /// Where the LiDAR is (thesis 6.3.1: a tripod at a fixed, calibrated pose); the default
    /// when the section is absent is 1.8 m above the swing axis, level, facing forward.
    #[cfg_attr(feature = "serde", serde(default))]
    pub lidar: LidarMount,
    /// The bucket's inner shape and where it hangs on the bucket joint (the CAD model of thesis
    /// 5.1.3 as parameters); the thesis bucket when the section is absent.
    #[cfg_attr(feature = "serde", serde(default))]
    pub bucket: BucketShape,
    /// The machine bus: its profile (native or J1939) and the J1939 node, groups, rates and
    /// timeouts ([`crate::bus`]); the native profile when the section is absent.
    #[cfg_attr(feature = "serde", serde(default))]
    pub can: crate::bus::CanConfig,
}

/// The safety cycle's period, s: safety-core runs a cycle at least this often (its
/// `CYCLE_PERIOD_NS`), and the J1939 command follows it, so its timeout's lower bound does.
pub const SAFETY_CYCLE_S: f64 = 0.01;

/// The bucket's inner profile, extruded over `geometry.bucket_width_m` (thesis 5.1.3: the
/// empty bucket's CAD model; the thesis prints only the 15 in width, so the rest are the
/// proportions of a mini-excavator bucket of that width). Model frame: x from the back wall
/// towards the cutting edge, z up with the opening, the lowest inner point at the origin. The
/// profile, from the top of the back wall to the cutting edge:
///
/// ```text
///   back top (−r−lean, r+back_height)
///      \
///       \  back wall (leans out)
///        (−r, r)
///         \_  circular bottom, radius r, centre (0, r)
///            \______________ floor ______ cutting edge (floor, 0)
///           (0, 0)
/// ```
///
/// The opening is the chord from the back top to the cutting edge. `joint_in_model_m` places the
/// bucket joint (D in fig. 5.10, where the bucket link starts) in this frame, so that the
/// kinematics' joint → tip line poses the model: its distance to the cutting edge is the bucket
/// link's length (checked to 5 mm). Seen in the machine's side view (outwards to the right, up),
/// the opening lies to the right of the joint → tip direction: facing the machine while digging,
/// up when curled.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct BucketShape {
    /// Radius of the curved bottom, m.
    pub radius_m: f32,
    /// Flat floor from the bottom of the curve to the cutting edge, m.
    pub floor_m: f32,
    /// Straight back wall above the curve, m.
    pub back_height_m: f32,
    /// How far the back wall leans out (towards −x) over its height, m.
    pub back_lean_m: f32,
    /// The bucket joint D in the model frame (x, z), m.
    pub joint_in_model_m: [f32; 2],
}

impl Default for BucketShape {
    fn default() -> Self {
        Self {
            radius_m: 0.20,
            floor_m: 0.12,
            back_height_m: 0.08,
            back_lean_m: 0.03,
            joint_in_model_m: [-0.361, 0.385],
        }
    }
}

impl BucketShape {
    /// The cutting edge in the model frame (x, z), m.
    pub fn edge_in_model_m(&self) -> [f32; 2] {
        [self.floor_m, 0.0]
    }

    /// The top of the back wall in the model frame (x, z), m.
    pub fn back_top_in_model_m(&self) -> [f32; 2] {
        [
            -self.radius_m - self.back_lean_m,
            self.radius_m + self.back_height_m,
        ]
    }

    fn check(&self, bucket_link_m: f32) -> Result<(), ConfigError> {
        positive("bucket.radius_m", self.radius_m)?;
        for (field, v) in [
            ("bucket.floor_m", self.floor_m),
            ("bucket.back_height_m", self.back_height_m),
            ("bucket.back_lean_m", self.back_lean_m),
        ] {
            if !(v.is_finite() && (0.0..=2.0).contains(&v)) {
                return Err(ConfigError::Invalid {
                    field,
                    value: f64::from(v),
                    why: "must be finite and in 0..=2 m",
                });
            }
        }
        let [jx, jz] = self.joint_in_model_m;
        let [ex, ez] = self.edge_in_model_m();
        let d = libm::hypotf(jx - ex, jz - ez);
        if !(d.is_finite() && (d - bucket_link_m).abs() <= 0.005) {
            return Err(ConfigError::Invalid {
                field: "bucket.joint_in_model_m",
                value: f64::from(d),
                why: "the joint's distance to the cutting edge (floor_m, 0) must be geometry.links.bucket.length_m within 5 mm",
            });
        }
        Ok(())
    }
}

/// The LiDAR's pose in the machine frame: a point p in the sensor frame (ROS velodyne
/// convention: x forward, y left, z up) is `R · p + position_m` in the machine frame, with
/// R = Rz(yaw) · Ry(pitch) · Rx(roll) (roll about x first, then pitch about y, then yaw
/// about z; a positive pitch tilts the sensor's forward axis down). Perception, mapping and
/// the simulator all take the mount from here, so they cannot disagree.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct LidarMount {
    /// Optical centre in the machine frame, m.
    pub position_m: [f32; 3],
    /// Rotation about the sensor's x axis, deg.
    pub roll_deg: f32,
    /// Rotation about y, deg (positive: forward axis down).
    pub pitch_deg: f32,
    /// Rotation about z, deg (positive: counter-clockwise seen from above).
    pub yaw_deg: f32,
    /// Rotation rate of the sensor head, Hz (VLP-16: 5-20 Hz, set in the sensor's web
    /// interface; the thesis ran it at 10 Hz). The LiDAR period bounds the detection freshness
    /// limit and times the tracker's hit counting.
    #[cfg_attr(feature = "serde", serde(default = "default_rotation_hz"))]
    pub rotation_hz: f32,
}

#[cfg(feature = "serde")]
fn default_rotation_hz() -> f32 {
    10.0
}

impl Default for LidarMount {
    fn default() -> Self {
        Self {
            position_m: [0.0, 0.0, 1.8],
            roll_deg: 0.0,
            pitch_deg: 0.0,
            yaw_deg: 0.0,
            rotation_hz: 10.0,
        }
    }
}

impl LidarMount {
    /// R (row-major): machine = R · sensor + position.
    pub fn rotation(&self) -> [[f32; 3]; 3] {
        // libm: the core is no_std
        let (sr, cr) = libm::sincosf(self.roll_deg.to_radians());
        let (sp, cp) = libm::sincosf(self.pitch_deg.to_radians());
        let (sy, cy) = libm::sincosf(self.yaw_deg.to_radians());
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    }

    /// One revolution of the sensor head, s.
    pub fn period_s(&self) -> f32 {
        1.0 / self.rotation_hz
    }

    /// A sensor-frame point in the machine frame.
    pub fn to_machine(&self, p: [f32; 3]) -> [f32; 3] {
        let r = self.rotation();
        let t = self.position_m;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
        ]
    }

    fn check(&self) -> Result<(), ConfigError> {
        for v in self.position_m {
            if !(v.is_finite() && v.abs() <= 100.0) {
                return Err(ConfigError::Invalid {
                    field: "lidar.position_m",
                    value: f64::from(v),
                    why: "must be finite and within 100 m of the swing axis",
                });
            }
        }
        for (field, v) in [
            ("lidar.roll_deg", self.roll_deg),
            ("lidar.pitch_deg", self.pitch_deg),
            ("lidar.yaw_deg", self.yaw_deg),
        ] {
            if !(v.is_finite() && v.abs() <= 360.0) {
                return Err(ConfigError::Invalid {
                    field,
                    value: f64::from(v),
                    why: "must be an angle within ±360 degrees",
                });
            }
        }
        range(
            "lidar.rotation_hz",
            5.0,
            20.0,
            "Hz",
            "the VLP-16 turns at 5 to 20 Hz",
        )
        .check(f64::from(self.rotation_hz))
    }
}

fn positive(field: &'static str, v: f32) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            field,
            value: f64::from(v),
            why: "must be finite and > 0",
        })
    }
}

fn ordered(field: &'static str, lo: f32, hi: f32) -> Result<(), ConfigError> {
    if lo.is_finite() && hi.is_finite() && hi > lo {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            field,
            value: f64::from(hi),
            why: "the upper value must be finite and greater than the lower one",
        })
    }
}

impl MachineConfig {
    /// Checks every value and derives the cylinder areas. Call once after parsing.
    pub fn validated(mut self) -> Result<Self, ConfigError> {
        let g = &self.geometry;
        for (name, l) in [
            ("geometry.links.boom", g.links.boom),
            ("geometry.links.arm", g.links.arm),
            ("geometry.links.bucket", g.links.bucket),
        ] {
            positive(name, l.length_m)?;
            ordered(name, l.limits_deg[0], l.limits_deg[1])?;
        }
        positive("geometry.boom_foot_height_m", g.boom_foot_height_m)?;
        positive("geometry.body_radius_m", g.body_radius_m)?;
        positive("geometry.body_height_m", g.body_height_m)?;
        positive("geometry.bucket_width_m", g.bucket_width_m)?;
        if !(g.boom_foot_offset_m.is_finite() && g.boom_foot_offset_m >= 0.0) {
            return Err(ConfigError::Invalid {
                field: "geometry.boom_foot_offset_m",
                value: f64::from(g.boom_foot_offset_m),
                why: "must be finite and >= 0",
            });
        }
        let (b, a, k) = (&g.boom_cylinder, &g.arm_cylinder, &g.bucket_linkage);
        for (field, v) in [
            (
                "geometry.boom_cylinder.foot_to_base_pin_m",
                b.foot_to_base_pin_m,
            ),
            (
                "geometry.boom_cylinder.foot_to_rod_pin_m",
                b.foot_to_rod_pin_m,
            ),
            (
                "geometry.arm_cylinder.joint_to_base_pin_m",
                a.joint_to_base_pin_m,
            ),
            (
                "geometry.arm_cylinder.joint_to_rod_pin_m",
                a.joint_to_rod_pin_m,
            ),
            (
                "geometry.bucket_linkage.pivot_to_cylinder_base_m",
                k.pivot_to_cylinder_base_m,
            ),
            ("geometry.bucket_linkage.rocker_m", k.rocker_m),
            ("geometry.bucket_linkage.coupler_m", k.coupler_m),
            ("geometry.bucket_linkage.bucket_link_m", k.bucket_link_m),
            (
                "geometry.bucket_linkage.pivot_to_bucket_joint_m",
                k.pivot_to_bucket_joint_m,
            ),
        ] {
            positive(field, v)?;
        }
        for (field, v) in [
            (
                "geometry.boom_cylinder.base_pin_angle_deg",
                b.base_pin_angle_deg,
            ),
            (
                "geometry.boom_cylinder.rod_pin_angle_deg",
                b.rod_pin_angle_deg,
            ),
            (
                "geometry.arm_cylinder.base_pin_angle_deg",
                a.base_pin_angle_deg,
            ),
            (
                "geometry.arm_cylinder.rod_pin_angle_deg",
                a.rod_pin_angle_deg,
            ),
            ("geometry.bucket_linkage.pivot_angle_deg", k.pivot_angle_deg),
            (
                "geometry.bucket_linkage.bucket_link_angle_deg",
                k.bucket_link_angle_deg,
            ),
        ] {
            if !(v.is_finite() && (0.0..=360.0).contains(&v)) {
                return Err(ConfigError::Invalid {
                    field,
                    value: f64::from(v),
                    why: "must be an angle in 0..=360 degrees",
                });
            }
        }
        for (c, lvdt, [bore, rod, closed, stroke]) in [
            (
                &mut self.cylinders.boom,
                &self.sensors.lvdt.boom,
                [
                    "cylinders.boom.bore_m",
                    "cylinders.boom.rod_m",
                    "cylinders.boom.closed_length_m",
                    "cylinders.boom.stroke_m",
                ],
            ),
            (
                &mut self.cylinders.arm,
                &self.sensors.lvdt.arm,
                [
                    "cylinders.arm.bore_m",
                    "cylinders.arm.rod_m",
                    "cylinders.arm.closed_length_m",
                    "cylinders.arm.stroke_m",
                ],
            ),
            (
                &mut self.cylinders.bucket,
                &self.sensors.lvdt.bucket,
                [
                    "cylinders.bucket.bore_m",
                    "cylinders.bucket.rod_m",
                    "cylinders.bucket.closed_length_m",
                    "cylinders.bucket.stroke_m",
                ],
            ),
        ] {
            positive(closed, c.closed_length_m)?;
            positive(stroke, c.stroke_m)?;
            // (a bad LVDT length itself is refused below, under its own key)
            if lvdt.stroke_max_m > 0.0 && c.stroke_m > lvdt.stroke_max_m {
                return Err(ConfigError::Invalid {
                    field: stroke,
                    value: f64::from(c.stroke_m),
                    why: "the LVDT cannot measure the whole stroke: it must not exceed the LVDT's stroke_max_m",
                });
            }
            positive(bore, c.bore_m)?;
            positive(rod, c.rod_m)?;
            if c.rod_m >= c.bore_m {
                return Err(ConfigError::Invalid {
                    field: rod,
                    value: f64::from(c.rod_m),
                    why: "the rod must be thinner than the bore",
                });
            }
            let quarter_pi = core::f32::consts::FRAC_PI_4;
            c.head_area_m2 = quarter_pi * c.bore_m * c.bore_m;
            c.rod_area_m2 = quarter_pi * (c.bore_m * c.bore_m - c.rod_m * c.rod_m);
        }
        for (l, v, stroke) in [
            (
                &self.sensors.lvdt.boom,
                "sensors.lvdt.boom.v_max",
                "sensors.lvdt.boom.stroke_max_m",
            ),
            (
                &self.sensors.lvdt.arm,
                "sensors.lvdt.arm.v_max",
                "sensors.lvdt.arm.stroke_max_m",
            ),
            (
                &self.sensors.lvdt.bucket,
                "sensors.lvdt.bucket.v_max",
                "sensors.lvdt.bucket.stroke_max_m",
            ),
        ] {
            ordered(v, l.v_min, l.v_max)?;
            positive(stroke, l.stroke_max_m)?;
        }
        let s = &self.sensors;
        ordered("sensors.pressure.v_max", s.pressure.v_min, s.pressure.v_max)?;
        positive("sensors.pressure.p_max_bar", s.pressure.p_max_bar)?;
        ordered("sensors.swing.v_max", s.swing.v_min, s.swing.v_max)?;
        positive("sensors.swing.range_deg", s.swing.range_deg)?;
        self.lidar.check()?;
        self.can.j1939.check(SAFETY_CYCLE_S)?;
        self.bucket.check(g.links.bucket.length_m)?;
        self.safety.check(
            f64::from(self.lidar.period_s()),
            f64::from(g.bucket_width_m),
        )?;
        if !s.swing.offset_deg.is_finite() {
            return Err(ConfigError::Invalid {
                field: "sensors.swing.offset_deg",
                value: f64::from(s.swing.offset_deg),
                why: "must be finite",
            });
        }
        Ok(self)
    }

    /// Parses and validates TOML text. `origin` names the source in error messages.
    #[cfg(feature = "std")]
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let c: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.into(),
            message: e.to_string(),
        })?;
        c.validated().map_err(|e| {
            let line = e.field().and_then(|f| key_line(text, f));
            ConfigError::InFile {
                path: origin.into(),
                line,
                error: std::boxed::Box::new(e),
            }
        })
    }

    /// Reads, parses and validates a machine file.
    #[cfg(feature = "std")]
    pub fn load(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            path: path.display().to_string(),
            source: std::sync::Arc::new(e),
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The thesis mini excavator, as shipped in `config/machine.toml` (compiled in, so that
    /// tools and tests have the default without a path).
    #[cfg(feature = "std")]
    pub fn thesis_default() -> Result<Self, ConfigError> {
        Self::from_toml(DEFAULT_MACHINE_TOML, "config/machine.toml (built in)")
    }

    /// The machine file a process was given (`--config`), or, without one, the built-in
    /// thesis machine; either way the log says which (`process` names the one asking). Without
    /// a file the log line is a warning that names the consequence: a stack on a real
    /// controller must never run with the thesis geometry and limits unnoticed. The one
    /// loader every binary uses.
    #[cfg(feature = "std")]
    pub fn load_for_process(
        path: Option<&std::path::Path>,
        process: &str,
    ) -> Result<Self, ConfigError> {
        match path {
            Some(p) => {
                let c = Self::load(p)?;
                log::info!("{process}: machine configuration from {}", p.display());
                Ok(c)
            }
            None => {
                let c = Self::thesis_default()?;
                log::warn!(
                    "{process}: no --config given: running with the BUILT-IN THESIS MACHINE (its geometry, cylinder ranges and safety limits); pass --config FILE for any real machine"
                );
                Ok(c)
            }
        }
    }
}

impl ConfigError {
    /// The dotted key path the error is about, if it is about one value.
    pub fn field(&self) -> Option<&'static str> {
        match self {
            Self::Invalid { field, .. } | Self::OutOfRange { field, .. } => Some(field),
            #[cfg(feature = "std")]
            Self::InFile { error, .. } => error.field(),
            #[cfg(feature = "std")]
            Self::Read { .. } | Self::Parse { .. } => None,
        }
    }
}

/// The 1-based line of `section.key` in TOML text (the key's line after its `[section]`
/// header, before the next header), for error messages. Nested sections (`a.b.key`) are found
/// under `[a.b]`.
#[cfg(feature = "std")]
fn key_line(text: &str, path: &str) -> Option<usize> {
    let (section, key) = path.rsplit_once('.')?;
    let mut inside = false;
    for (i, l) in text.lines().enumerate() {
        let t = l.trim();
        if let Some(h) = t.strip_prefix('[') {
            inside = h.trim_end_matches(']').trim() == section;
            continue;
        }
        if inside {
            let name = t.split('=').next().unwrap_or("").trim();
            if name == key {
                return i.checked_add(1);
            }
        }
    }
    None
}

/// `config/machine.toml` as compiled in.
pub const DEFAULT_MACHINE_TOML: &str = include_str!("../config/machine.toml");

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;

    /// safety-core's built-in working-area parameters are the shipped file's.
    #[test]
    fn working_area_default_is_the_shipped_files() {
        let c = MachineConfig::thesis_default().expect("shipped config");
        assert_eq!(c.safety.working_area, WorkingAreaParams::default());
    }

    /// The intervention's defaults in the code are the shipped file's; a creep speed above a
    /// fifth of the top swing rate is refused by key.
    #[test]
    fn the_intervention_section_is_the_shipped_files() {
        let c = MachineConfig::thesis_default().expect("shipped config");
        assert_eq!(
            c.safety.intervention,
            crate::intervention::InterventionParams::default()
        );
        let bad = DEFAULT_MACHINE_TOML.replace("creep_rate_rad_s = 0.05", "creep_rate_rad_s = 0.5");
        let e = MachineConfig::from_toml(&bad, "m.toml").expect_err("too fast a creep");
        assert_eq!(e.field(), Some("safety.intervention.creep_rate_rad_s"));
    }

    /// The J1939 defaults in the code are the shipped file's, and the file's profile is read.
    #[test]
    fn the_can_section_is_the_shipped_files() {
        let c = MachineConfig::thesis_default().expect("shipped config");
        assert_eq!(c.can.j1939, crate::bus::J1939Config::default());
        assert_eq!(c.can.profile, crate::bus::CanProfile::Native);
        let j = DEFAULT_MACHINE_TOML.replace("profile = \"native\"", "profile = \"j1939\"");
        let c = MachineConfig::from_toml(&j, "t").expect("j1939 profile");
        assert_eq!(c.can.profile, crate::bus::CanProfile::J1939);
        // a bad group is refused with its key and its line
        let bad = DEFAULT_MACHINE_TOML.replace("command_pgn = 0xEF00", "command_pgn = 0xFF00");
        let e = MachineConfig::from_toml(&bad, "m.toml").expect_err("a PDU2 command");
        let line = DEFAULT_MACHINE_TOML
            .lines()
            .position(|l| l.starts_with("command_pgn"))
            .expect("the key")
            + 1;
        let text = e.to_string();
        assert!(
            text.starts_with(&format!("m.toml line {line}: "))
                && text.contains("can.j1939.command_pgn"),
            "{text}"
        );
        let bad = DEFAULT_MACHINE_TOML.replace("profile = \"native\"", "profile = \"canopen\"");
        assert!(MachineConfig::from_toml(&bad, "m.toml").is_err());
    }

    #[test]
    fn shipped_config_is_valid() {
        let c = MachineConfig::thesis_default().expect("shipped config");
        assert_eq!(c.geometry.links.boom.length_m, 1.4605);
        assert!(c.cylinders.boom.head_area_m2 > c.cylinders.boom.rod_area_m2);
    }

    /// By hand: the joint (−0.361, 0.385) is √(0.481² + 0.385²) = 0.6161 m from the edge
    /// (0.12, 0), within 5 mm of the bucket link's 0.61595 m; moved 2 cm it is refused, and the
    /// message names the key's line in the file.
    #[test]
    fn the_bucket_hangs_at_the_bucket_links_length_from_its_edge() {
        let c = MachineConfig::thesis_default().unwrap();
        assert_eq!(c.bucket, BucketShape::default());
        let bad = DEFAULT_MACHINE_TOML.replace(
            "joint_in_model_m = [-0.361, 0.385]",
            "joint_in_model_m = [-0.361, 0.405]",
        );
        assert_ne!(bad, DEFAULT_MACHINE_TOML);
        let e = MachineConfig::from_toml(&bad, "m.toml").unwrap_err();
        assert_eq!(e.field(), Some("bucket.joint_in_model_m"));
        let line = bad
            .lines()
            .position(|l| l.starts_with("joint_in_model_m"))
            .unwrap()
            + 1;
        assert!(e.to_string().contains(&format!("line {line}")), "{e}");
    }

    #[test]
    fn lidar_mount_rotates_then_translates() {
        let level = LidarMount::default();
        assert_eq!(level.to_machine([1.0, 0.0, 0.0]), [1.0, 0.0, 1.8]);
        // facing back (yaw 180°) and tilted 30° down: forward is −x and down
        let m = LidarMount {
            position_m: [5.0, 0.0, 2.0],
            roll_deg: 0.0,
            pitch_deg: 30.0,
            yaw_deg: 180.0,
            rotation_hz: 10.0,
        };
        let p = m.to_machine([1.0, 0.0, 0.0]);
        let want = [5.0 - 30f32.to_radians().cos(), 0.0, 2.0 - 0.5];
        for (a, b) in p.iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "{p:?} vs {want:?}");
        }
        // the left axis stays horizontal under pitch
        let l = m.to_machine([0.0, 1.0, 0.0]);
        assert!((l[2] - 2.0).abs() < 1e-6, "{l:?}");
        // R is a rotation: orthonormal rows
        let r = LidarMount {
            roll_deg: 12.0,
            ..m
        }
        .rotation();
        for i in 0..3 {
            for j in 0..3 {
                let d: f32 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((d - want).abs() < 1e-6, "{r:?}");
            }
        }
    }

    #[test]
    fn config_round_trips_through_toml() {
        let mut c = MachineConfig::thesis_default().unwrap();
        c.lidar.position_m = [4.0, 0.5, 1.2];
        c.lidar.pitch_deg = 25.0;
        let text = toml::to_string(&c).unwrap();
        let back = MachineConfig::from_toml(&text, "round trip").unwrap();
        assert_eq!(back, c);
        let bad = DEFAULT_MACHINE_TOML
            .replace("position_m = [0.0, 0.0, 1.8]", "position_m = [0, 0, 1e9]");
        let e = MachineConfig::from_toml(&bad, "t").unwrap_err();
        assert!(e.to_string().contains("lidar.position_m"), "{e}");
    }

    /// Limits that would switch the fail-safe off are refused at load, naming the file, the
    /// line, the key, the value and the allowed range (the ranges are the machine file's
    /// physics: 2.5 LiDAR periods at 10 Hz is 0.25 s; the swing stops from 1 rad/s at
    /// 1.5 rad/s² in 0.667 s).
    #[test]
    fn limits_that_switch_the_fail_safe_off_are_refused() {
        let cases = [
            (
                "detections_max_age_s = 0.25",
                "detections_max_age_s = 1e30",
                "safety.freshness.detections_max_age_s = 1e30 is outside its allowed range [0.02, 0.25] s",
            ),
            (
                "machine_state_max_age_s = 0.03",
                "machine_state_max_age_s = 0.5",
                "safety.freshness.machine_state_max_age_s = 0.5 is outside its allowed range [0.015, 0.1] s",
            ),
            (
                "swing_decel_max_rad_s2 = 1.5",
                "swing_decel_max_rad_s2 = 1e-30",
                "safety.working_area.swing_decel_max_rad_s2 = 1e-30 is outside its allowed range [0.1, 5.0] rad/s2",
            ),
            (
                "emergency_ttc_s = 1.5",
                "emergency_ttc_s = 0.001",
                "safety.levels.emergency_ttc_s = 0.001 is outside its allowed range [0.6666667, 10.0] s",
            ),
            (
                "emergency_index = 1.0",
                "emergency_index = 0.0001",
                "safety.levels.emergency_index = 0.0001 is outside its allowed range [1.0, 10.0]",
            ),
            (
                "rotation_hz = 10.0",
                "rotation_hz = 0.001",
                "lidar.rotation_hz = 0.001 is outside its allowed range [5.0, 20.0] Hz",
            ),
        ];
        for (from, to, want) in cases {
            assert!(DEFAULT_MACHINE_TOML.contains(from), "{from}");
            let text = DEFAULT_MACHINE_TOML.replace(from, to);
            let line = text
                .lines()
                .position(|l| l.trim_start().starts_with(to))
                .expect("the changed line")
                + 1;
            let e = MachineConfig::from_toml(&text, "m.toml")
                .unwrap_err()
                .to_string();
            assert!(
                e.starts_with(&format!("m.toml line {line}: machine config: {want}")),
                "{e}"
            );
            assert!(e.ends_with("; set it within the range"), "{e}");
        }
        // at 20 Hz the freshness limit is 2.5 × 50 ms
        let fast = DEFAULT_MACHINE_TOML.replace("rotation_hz = 10.0", "rotation_hz = 20.0");
        let e = MachineConfig::from_toml(&fast, "m.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("[0.02, 0.125] s"), "{e}");
        // every value of the shipped file is within its range, and no range is empty
        let c = MachineConfig::thesis_default().unwrap();
        for (r, v) in c.safety.ranges(0.1, 0.381) {
            assert!(r.min <= r.max, "{r:?}");
            assert!(r.check(v).is_ok(), "{r:?}: {v}");
        }
    }

    #[test]
    fn bad_values_are_named() {
        let bad = DEFAULT_MACHINE_TOML.replace("stroke_m = 0.2147", "stroke_m = 0.6");
        let e = MachineConfig::from_toml(&bad, "t").unwrap_err().to_string();
        assert!(
            e.contains("cylinders.arm.stroke_m") && e.contains("LVDT"),
            "{e}"
        );
        let bad = DEFAULT_MACHINE_TOML.replace("closed_length_m = 0.4407", "closed_length_m = 0");
        let e = MachineConfig::from_toml(&bad, "t").unwrap_err().to_string();
        assert!(e.contains("cylinders.bucket.closed_length_m"), "{e}");
        let bad = DEFAULT_MACHINE_TOML.replace("stroke_max_m = 0.5", "stroke_max_m = -1.0");
        let e = MachineConfig::from_toml(&bad, "t").unwrap_err();
        assert!(
            e.to_string().contains("sensors.lvdt.boom.stroke_max_m"),
            "{e}"
        );
        let bad = DEFAULT_MACHINE_TOML.replace("confirm_hits = 3", "confirm_hits = 6");
        let e = MachineConfig::from_toml(&bad, "t").unwrap_err();
        assert!(
            e.to_string().contains("safety.tracking.confirm_hits"),
            "{e}"
        );
        let bad = DEFAULT_MACHINE_TOML.replace("gate_probability = 0.99", "gate_probability = 1.5");
        let e = MachineConfig::from_toml(&bad, "t").unwrap_err();
        assert!(
            e.to_string()
                .contains("safety.association.gate_probability"),
            "{e}"
        );
        let bad = DEFAULT_MACHINE_TOML.replace("rocker_m = 0.298", "rocker_m = -0.298");
        let e = MachineConfig::from_toml(&bad, "t").unwrap_err().to_string();
        let line = bad
            .lines()
            .position(|l| l.starts_with("rocker_m = -0.298"))
            .unwrap()
            + 1;
        assert!(
            e.starts_with(&format!(
                "t line {line}: machine config: geometry.bucket_linkage.rocker_m = -0.298"
            )),
            "{e}"
        );
        let bad = DEFAULT_MACHINE_TOML.replace("[sensors.swing]", "[sensors.swing]\nbogus = 1");
        let e = MachineConfig::from_toml(&bad, "t").unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
    }

    /// A file that cannot be read is an error, never the built-in machine instead; no file is
    /// the built-in machine (said in the log).
    #[test]
    fn a_process_gets_its_file_or_the_builtin_machine_never_a_silent_swap() {
        let missing = std::path::Path::new("/nonexistent/machine.toml");
        let e = MachineConfig::load_for_process(Some(missing), "test").expect_err("missing file");
        assert!(matches!(e, ConfigError::Read { .. }), "{e}");
        let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/config/machine.toml");
        assert_eq!(
            MachineConfig::load_for_process(Some(std::path::Path::new(shipped)), "test")
                .expect("the shipped file"),
            MachineConfig::load_for_process(None, "test").expect("built in")
        );
    }
}
