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

/// Hydraulic cylinder of one link (areas for eq. 3-2).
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

/// Machine geometry; the four-bar dimensions of table 5.1 are used by the kinematics.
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
    /// Table 5.1 lengths, m: FB, FG, HC, CK, LN, NM, PQ, DQ, ND.
    pub table_5_1_m: Table51Lengths,
    /// Table 5.1 angles, degrees.
    pub table_5_1_deg: Table51Angles,
}

/// Lengths of table 5.1, m.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
#[allow(missing_docs)]
pub struct Table51Lengths {
    pub fb: f32,
    pub fg: f32,
    pub hc: f32,
    pub ck: f32,
    pub ln: f32,
    pub nm: f32,
    pub pq: f32,
    pub dq: f32,
    pub nd: f32,
}

/// Angles of table 5.1, degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
#[allow(missing_docs)]
pub struct Table51Angles {
    pub alpha_b: f32,
    pub beta_b: f32,
    pub alpha_a: f32,
    pub beta_a: f32,
    pub alpha_k: f32,
    pub beta_k: f32,
}

/// Tunables of the safety function (safety-core's `CoreConfig` is built from these; the
/// meaning and the reason for each default are documented there and in the machine file).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
#[allow(missing_docs)]
pub struct SafetyParams {
    pub detections_max_age_s: f32,
    pub machine_state_max_age_s: f32,
    pub fault_hold_s: f32,
    pub accel_psd_m2_s3: [f32; 3],
    pub quiet_accel_psd_m2_s3: [f32; 3],
    pub quiet_mean_s: f32,
    pub manoeuvre_mean_s: f32,
    pub meas_std_m: [f32; 3],
    pub init_vel_std_m_s: f32,
    pub gate_probability: f32,
    pub detection_probability: f32,
    pub clutter_density_per_m3: f32,
    pub max_joint_events: u32,
    pub confirm_hits: u8,
    pub confirm_window_s: f32,
    pub delete_after_s: f32,
    pub weak_beta: f32,
    pub horizon_s: f32,
    pub horizon_steps: u8,
    pub joint_rate_noise_std_rad_s: f32,
    pub bucket_clearance_m: f32,
    pub swing_decel_max_rad_s2: f32,
    pub swing_rate_max_rad_s: f32,
    pub swing_accel_max_rad_s2: f32,
    pub u_sensor_m: f32,
    pub u_control_m: f32,
    pub d_min_m: f32,
    pub warning_ttc_s: f32,
    pub emergency_ttc_s: f32,
    pub warning_index: f32,
    pub emergency_index: f32,
    pub release_hold_s: f32,
    pub predict_ahead_s: f32,
    pub swing_angle_std_rad: f32,
    pub swing_jerk_psd_rad2_s5: f32,
    pub joint_angle_std_rad: f32,
    pub joint_jerk_psd_rad2_s5: f32,
    pub swing_accel_deadband_rad_s2: f32,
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

const fn range(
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
    pub fn ranges(&self, lidar_period_s: f64, bucket_width_m: f64) -> [(Range, f64); 41] {
        let f = f64::from;
        let min3 = |a: [f32; 3]| f(a[0].min(a[1]).min(a[2]));
        let max3 = |a: [f32; 3]| f(a[0].max(a[1]).max(a[2]));
        // time for the swing to stop from its largest rate at the largest deceleration
        let stop_s = f(self.swing_rate_max_rad_s) / f(self.swing_decel_max_rad_s2).max(1e-9);
        [
            (range("safety.detections_max_age_s", 0.02, 2.5 * lidar_period_s, "s",
                "at most 2.5 LiDAR periods ([lidar] rotation_hz), or a dead perception goes unnoticed for longer; at least two safety cycles"),
                f(self.detections_max_age_s)),
            (range("safety.machine_state_max_age_s", 0.015, 0.1, "s",
                "the ECU sends every 10 ms: at least 1.5 ECU periods, at most 0.1 s, or the swing is rated from where it was"),
                f(self.machine_state_max_age_s)),
            (range("safety.fault_hold_s", 0.02, 5.0, "s",
                "a refused input must brake for at least two safety cycles, and not hold the brake for minutes"),
                f(self.fault_hold_s)),
            (range("safety.accel_psd_m2_s3", 0.1, 100.0, "m2/s3",
                "the manoeuvring model: workers and vehicles start, stop and turn within a second (white-acceleration density of each axis)"),
                min3(self.accel_psd_m2_s3)),
            (range("safety.accel_psd_m2_s3", 0.1, 100.0, "m2/s3",
                "the manoeuvring model: workers and vehicles start, stop and turn within a second (white-acceleration density of each axis)"),
                max3(self.accel_psd_m2_s3)),
            (range("safety.quiet_accel_psd_m2_s3", 0.001, min3(self.accel_psd_m2_s3), "m2/s3",
                "the quiet model's density is below the manoeuvring model's (accel_psd_m2_s3) on every axis"),
                f(self.quiet_accel_psd_m2_s3[0].max(self.quiet_accel_psd_m2_s3[1]).max(self.quiet_accel_psd_m2_s3[2]))),
            (range("safety.quiet_accel_psd_m2_s3", 0.001, 100.0, "m2/s3",
                "the quiet model's white-acceleration density of each axis"),
                min3(self.quiet_accel_psd_m2_s3)),
            (range("safety.quiet_mean_s", 0.1, 60.0, "s",
                "mean time between manoeuvres"),
                f(self.quiet_mean_s)),
            (range("safety.manoeuvre_mean_s", 0.1, 10.0, "s",
                "mean duration of a manoeuvre"),
                f(self.manoeuvre_mean_s)),
            (range("safety.meas_std_m", 0.01, 1.0, "m",
                "a box centre is good to centimetres, not better than the VLP-16's ±3 cm, not worse than a metre"),
                min3(self.meas_std_m)),
            (range("safety.meas_std_m", 0.01, 1.0, "m",
                "a box centre is good to centimetres, not better than the VLP-16's ±3 cm, not worse than a metre"),
                max3(self.meas_std_m)),
            (range("safety.init_vel_std_m_s", 0.1, 10.0, "m/s",
                "a new track's speed is unknown within walking and driving speeds"),
                f(self.init_vel_std_m_s)),
            (range("safety.gate_probability", 0.9, 0.99999, "",
                "below 0.9 the gate refuses a tenth of a tracked object's own boxes"),
                f(self.gate_probability)),
            (range("safety.detection_probability", 0.5, 0.999, "",
                "a probability; below 0.5 a miss would be the expected outcome"),
                f(self.detection_probability)),
            (range("safety.clutter_density_per_m3", 1e-6, 1.0, "1/m3",
                "false clusters per cubic metre: from practically none to one per cubic metre"),
                f(self.clutter_density_per_m3)),
            (range("safety.max_joint_events", 1.0, 1.0e6, "",
                "the JPDA event budget per cluster (bounded time)"),
                f64::from(self.max_joint_events)),
            (range("safety.confirm_hits", 1.0, 5.0, "",
                "more than 5 hits keeps an object unrated for half a second or more"),
                f(f32::from(self.confirm_hits))),
            (range("safety.confirm_window_s",
                (f(f32::from(self.confirm_hits)) - 0.5).max(0.5) * lidar_period_s, 2.0, "s",
                "confirm_hits passes of the sweep are (confirm_hits - 1) LiDAR periods apart: the window holds them with half a period to spare; at most 2 s"),
                f(self.confirm_window_s)),
            (range("safety.delete_after_s", 2.0 * lidar_period_s, 5.0, "s",
                "a track must outlive one missed pass (two LiDAR periods) and is not kept for longer than 5 s unseen"),
                f(self.delete_after_s)),
            (range("safety.weak_beta", 0.01, 0.9, "",
                "a box explained by the tracks less than this starts a track of its own"),
                f(self.weak_beta)),
            (range("safety.horizon_s", 0.1, 5.0, "s",
                "the working area is predicted over a horizon of the swing's stopping time"),
                f(self.horizon_s)),
            (range("safety.horizon_steps", 1.0, 100.0, "",
                "steps of the working-area prediction (eq. 4-12)"),
                f(f32::from(self.horizon_steps))),
            (range("safety.joint_rate_noise_std_rad_s", 0.001, 1.0, "rad/s",
                "σ of the joint rates from the LVDTs (eq. 4-12)"),
                f(self.joint_rate_noise_std_rad_s)),
            (range("safety.bucket_clearance_m", 0.5 * bucket_width_m, 3.0, "m",
                "at least half the bucket width (geometry.bucket_width_m): the bucket's own half-width is not a clearance"),
                f(self.bucket_clearance_m)),
            (range("safety.swing_decel_max_rad_s2", 0.1, 5.0, "rad/s2",
                "a swing brake stronger than 5 rad/s2 is not an excavator's: an overstated brake shortens the braking distance (eq. 4-20) and brakes too late"),
                f(self.swing_decel_max_rad_s2)),
            (range("safety.swing_rate_max_rad_s", 0.3, 3.0, "rad/s",
                "an understated top swing rate makes the second-order TTC optimistic"),
                f(self.swing_rate_max_rad_s)),
            (range("safety.swing_accel_max_rad_s2", 0.3, 10.0, "rad/s2",
                "the swing's largest acceleration from rest: an understated one makes a restart look safe"),
                f(self.swing_accel_max_rad_s2)),
            (range("safety.u_sensor_m", 0.03, 1.0, "m",
                "the sensor uncertainty is at least the VLP-16's ±3 cm"),
                f(self.u_sensor_m)),
            (range("safety.u_control_m", 0.0, 1.0, "m",
                "control uncertainty of the swing (eq. 4-21)"),
                f(self.u_control_m)),
            (range("safety.d_min_m", 0.3, 5.0, "m",
                "the minimum clearance to a person: at least 0.3 m"),
                f(self.d_min_m)),
            (range("safety.emergency_ttc_s", stop_s.max(0.5), 10.0, "s",
                "at least the swing's stopping time from its top rate (swing_rate_max_rad_s / swing_decel_max_rad_s2) and 0.5 s"),
                f(self.emergency_ttc_s)),
            (range("safety.warning_ttc_s", f(self.emergency_ttc_s), 20.0, "s",
                "not below the emergency TTC"),
                f(self.warning_ttc_s)),
            (range("safety.emergency_index", 1.0, 10.0, "",
                "below 1 the braking distance plus the margins already exceeds the clearance (eq. 4-22)"),
                f(self.emergency_index)),
            (range("safety.warning_index", f(self.emergency_index), 100.0, "",
                "not below the emergency index"),
                f(self.warning_index)),
            (range("safety.release_hold_s", 0.2, 10.0, "s",
                "a lower level must hold for at least 0.2 s before the level drops"),
                f(self.release_hold_s)),
            (range("safety.predict_ahead_s", 0.5, 5.0, "s",
                "the predicted state looks at least half a second ahead (fig. 6.4: 1 s)"),
                f(self.predict_ahead_s)),
            (range("safety.swing_angle_std_rad", 1e-4, 0.1, "rad",
                "the swing encoder's noise"),
                f(self.swing_angle_std_rad)),
            (range("safety.swing_jerk_psd_rad2_s5", 0.01, 100.0, "rad2/s5",
                "how fast the swing's acceleration may change"),
                f(self.swing_jerk_psd_rad2_s5)),
            (range("safety.joint_angle_std_rad", 1e-4, 0.1, "rad",
                "the joint angles' noise from the LVDTs"),
                f(self.joint_angle_std_rad)),
            (range("safety.joint_jerk_psd_rad2_s5", 0.01, 100.0, "rad2/s5",
                "how fast a joint's acceleration may change"),
                f(self.joint_jerk_psd_rad2_s5)),
            (range("safety.swing_accel_deadband_rad_s2", 0.0, 0.5, "rad/s2",
                "a wider dead band hides a real swing acceleration from the second-order TTC"),
                f(self.swing_accel_deadband_rad_s2)),
        ]
    }

    fn check(&self, lidar_period_s: f64, bucket_width_m: f64) -> Result<(), ConfigError> {
        for (r, v) in self.ranges(lidar_period_s, bucket_width_m) {
            r.check(v)?;
        }
        Ok(())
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
        let t = &g.table_5_1_m;
        for (name, v) in [
            ("fb", t.fb),
            ("fg", t.fg),
            ("hc", t.hc),
            ("ck", t.ck),
            ("ln", t.ln),
            ("nm", t.nm),
            ("pq", t.pq),
            ("dq", t.dq),
            ("nd", t.nd),
        ] {
            let _ = name;
            positive("geometry.table_5_1_m", v)?;
        }
        let a = &g.table_5_1_deg;
        for v in [
            a.alpha_b, a.beta_b, a.alpha_a, a.beta_a, a.alpha_k, a.beta_k,
        ] {
            if !(v.is_finite() && (0.0..=360.0).contains(&v)) {
                return Err(ConfigError::Invalid {
                    field: "geometry.table_5_1_deg",
                    value: f64::from(v),
                    why: "must be an angle in 0..=360 degrees",
                });
            }
        }
        for c in [
            &mut self.cylinders.boom,
            &mut self.cylinders.arm,
            &mut self.cylinders.bucket,
        ] {
            positive("cylinders.bore_m", c.bore_m)?;
            positive("cylinders.rod_m", c.rod_m)?;
            if c.rod_m >= c.bore_m {
                return Err(ConfigError::Invalid {
                    field: "cylinders.rod_m",
                    value: f64::from(c.rod_m),
                    why: "the rod must be thinner than the bore",
                });
            }
            let quarter_pi = core::f32::consts::FRAC_PI_4;
            c.head_area_m2 = quarter_pi * c.bore_m * c.bore_m;
            c.rod_area_m2 = quarter_pi * (c.bore_m * c.bore_m - c.rod_m * c.rod_m);
        }
        let s = &self.sensors;
        for l in s.lvdt.as_array() {
            ordered("sensors.lvdt.v_min/v_max", l.v_min, l.v_max)?;
            positive("sensors.lvdt.stroke_max_m", l.stroke_max_m)?;
        }
        ordered(
            "sensors.pressure.v_min/v_max",
            s.pressure.v_min,
            s.pressure.v_max,
        )?;
        positive("sensors.pressure.p_max_bar", s.pressure.p_max_bar)?;
        ordered("sensors.swing.v_min/v_max", s.swing.v_min, s.swing.v_max)?;
        positive("sensors.swing.range_deg", s.swing.range_deg)?;
        self.lidar.check()?;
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
                return Some(i + 1);
            }
        }
    }
    None
}

/// `config/machine.toml` as compiled in.
pub const DEFAULT_MACHINE_TOML: &str = include_str!("../../config/machine.toml");

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;

    #[test]
    fn shipped_config_is_valid() {
        let c = MachineConfig::thesis_default().expect("shipped config");
        assert_eq!(c.geometry.links.boom.length_m, 1.4605);
        assert!(c.cylinders.boom.head_area_m2 > c.cylinders.boom.rod_area_m2);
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
                "safety.detections_max_age_s = 1e30 is outside its allowed range [0.02, 0.25] s",
            ),
            (
                "machine_state_max_age_s = 0.03",
                "machine_state_max_age_s = 0.5",
                "safety.machine_state_max_age_s = 0.5 is outside its allowed range [0.015, 0.1] s",
            ),
            (
                "swing_decel_max_rad_s2 = 1.5",
                "swing_decel_max_rad_s2 = 1e-30",
                "safety.swing_decel_max_rad_s2 = 1e-30 is outside its allowed range [0.1, 5.0] rad/s2",
            ),
            (
                "emergency_ttc_s = 1.5",
                "emergency_ttc_s = 0.001",
                "safety.emergency_ttc_s = 0.001 is outside its allowed range [0.6666667, 10.0] s",
            ),
            (
                "emergency_index = 1.0",
                "emergency_index = 0.0001",
                "safety.emergency_index = 0.0001 is outside its allowed range [1.0, 10.0]",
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
        let bad = DEFAULT_MACHINE_TOML.replace("stroke_max_m = 0.5", "stroke_max_m = -1.0");
        let e = MachineConfig::from_toml(&bad, "t").unwrap_err();
        assert!(e.to_string().contains("sensors.lvdt.stroke_max_m"), "{e}");
        let bad = DEFAULT_MACHINE_TOML.replace("confirm_hits = 3", "confirm_hits = 6");
        let e = MachineConfig::from_toml(&bad, "t").unwrap_err();
        assert!(e.to_string().contains("safety.confirm_hits"), "{e}");
        let bad = DEFAULT_MACHINE_TOML.replace("gate_probability = 0.99", "gate_probability = 1.5");
        let e = MachineConfig::from_toml(&bad, "t").unwrap_err();
        assert!(e.to_string().contains("safety.gate_probability"), "{e}");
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
        let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/machine.toml");
        assert_eq!(
            MachineConfig::load_for_process(Some(std::path::Path::new(shipped)), "test")
                .expect("the shipped file"),
            MachineConfig::load_for_process(None, "test").expect("built in")
        );
    }
}
