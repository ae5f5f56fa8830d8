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
    pub meas_std_m: [f32; 3],
    pub init_vel_std_m_s: f32,
    pub gate_probability: f32,
    pub detection_probability: f32,
    pub clutter_density_per_m3: f32,
    pub max_joint_events: u32,
    pub confirm_hits: u8,
    pub confirm_window: u8,
    pub delete_after_misses: u8,
    pub weak_beta: f32,
    pub horizon_s: f32,
    pub horizon_steps: u8,
    pub joint_rate_noise_std_rad_s: f32,
    pub bucket_clearance_m: f32,
    pub swing_decel_max_rad_s2: f32,
    pub swing_rate_max_rad_s: f32,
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

impl SafetyParams {
    fn check(&self) -> Result<(), ConfigError> {
        let min3 = |a: [f32; 3]| a[0].min(a[1]).min(a[2]);
        let pos: [(&'static str, f32); 27] = [
            ("safety.detections_max_age_s", self.detections_max_age_s),
            (
                "safety.machine_state_max_age_s",
                self.machine_state_max_age_s,
            ),
            ("safety.fault_hold_s", self.fault_hold_s),
            ("safety.accel_psd_m2_s3", min3(self.accel_psd_m2_s3)),
            ("safety.meas_std_m", min3(self.meas_std_m)),
            ("safety.init_vel_std_m_s", self.init_vel_std_m_s),
            ("safety.clutter_density_per_m3", self.clutter_density_per_m3),
            ("safety.weak_beta", self.weak_beta),
            ("safety.horizon_s", self.horizon_s),
            (
                "safety.joint_rate_noise_std_rad_s",
                self.joint_rate_noise_std_rad_s,
            ),
            ("safety.bucket_clearance_m", self.bucket_clearance_m),
            ("safety.swing_decel_max_rad_s2", self.swing_decel_max_rad_s2),
            ("safety.swing_rate_max_rad_s", self.swing_rate_max_rad_s),
            ("safety.u_sensor_m", self.u_sensor_m),
            ("safety.u_control_m", self.u_control_m),
            ("safety.d_min_m", self.d_min_m),
            ("safety.warning_ttc_s", self.warning_ttc_s),
            ("safety.emergency_ttc_s", self.emergency_ttc_s),
            ("safety.warning_index", self.warning_index),
            ("safety.emergency_index", self.emergency_index),
            ("safety.release_hold_s", self.release_hold_s),
            ("safety.predict_ahead_s", self.predict_ahead_s),
            ("safety.swing_angle_std_rad", self.swing_angle_std_rad),
            ("safety.swing_jerk_psd_rad2_s5", self.swing_jerk_psd_rad2_s5),
            ("safety.joint_angle_std_rad", self.joint_angle_std_rad),
            ("safety.joint_jerk_psd_rad2_s5", self.joint_jerk_psd_rad2_s5),
            (
                "safety.swing_accel_deadband_rad_s2",
                self.swing_accel_deadband_rad_s2,
            ),
        ];
        for (field, v) in pos {
            positive(field, v)?;
        }
        for (field, v) in [
            ("safety.gate_probability", self.gate_probability),
            ("safety.detection_probability", self.detection_probability),
        ] {
            if !(v > 0.0 && v < 1.0) {
                return Err(ConfigError::Invalid {
                    field,
                    value: f64::from(v),
                    why: "must be a probability strictly between 0 and 1",
                });
            }
        }
        if self.warning_ttc_s < self.emergency_ttc_s || self.warning_index < self.emergency_index {
            return Err(ConfigError::Invalid {
                field: "safety.warning_*",
                value: f64::from(self.warning_ttc_s),
                why: "warning thresholds must not be stricter than the emergency ones",
            });
        }
        let ints = [
            (
                "safety.max_joint_events",
                self.max_joint_events,
                1,
                1_000_000,
            ),
            ("safety.confirm_hits", u32::from(self.confirm_hits), 1, 8),
            (
                "safety.confirm_window",
                u32::from(self.confirm_window),
                1,
                8,
            ),
            (
                "safety.delete_after_misses",
                u32::from(self.delete_after_misses),
                1,
                255,
            ),
            (
                "safety.horizon_steps",
                u32::from(self.horizon_steps),
                1,
                100,
            ),
        ];
        for (field, v, lo, hi) in ints {
            if v < lo || v > hi {
                return Err(ConfigError::Invalid {
                    field,
                    value: f64::from(v),
                    why: "out of its allowed range",
                });
            }
        }
        if self.confirm_hits > self.confirm_window {
            return Err(ConfigError::Invalid {
                field: "safety.confirm_hits",
                value: f64::from(self.confirm_hits),
                why: "M of M-of-N cannot exceed N (confirm_window)",
            });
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
}

impl Default for LidarMount {
    fn default() -> Self {
        Self {
            position_m: [0.0, 0.0, 1.8],
            roll_deg: 0.0,
            pitch_deg: 0.0,
            yaw_deg: 0.0,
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
        Ok(())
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
        self.safety.check()?;
        self.lidar.check()?;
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
        c.validated()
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
}
