//! # safety-core — the deterministic safety function of the excavator
//!
//! A pure step function in the copper-rs style: [`SafetyCore::step`] takes the latest inputs
//! and the time (from a clock passed in) and returns the decision and the CAN frames to send in
//! the same cycle (brake command + heartbeat). The process shell (`main.rs`) only wires
//! iceoryx2, CAN and the clock to it.
//!
//! This library must never: allocate (it is `#![no_std]` without `alloc`), panic (no
//! `unwrap`, `expect` or panicking index), loop without a fixed bound, read a clock, socket or
//! the environment, or trust an input that is stale, unchecked, out of range or inconsistent:
//! anything doubtful resolves to BRAKE, with the reason reported.
//!
//! Pipeline of one cycle: [`monitor`] (freshness and E2E verdicts of both inputs) →
//! [`tracker`] ([`ekf`] + [`jpda`], on each new detection frame) → `machine_model::kinematics` (strokes →
//! joint angles, on each machine state) → [`motion`] (filtered joint and swing rates) → [`indices`] (working areas, TTC, warning
//! index per confirmed track, now and 1 s ahead) → [`decision`] (level with hysteresis) →
//! [`output`] (brake command + heartbeat frames). Capacities: `TRACKS` tracks, `DETECTIONS`
//! detections per frame (64 each, the message capacities).
//!
//! Dependencies: `nalgebra` fixed-size matrices (`SMatrix`, no heap; compile-time dimensions),
//! `heapless` fixed-capacity vectors, `libm` for no_std float functions.

#![no_std]
#![forbid(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing,
        clippy::arithmetic_side_effects
    )
)]

pub mod cycle;
pub mod decision;
pub mod ekf;
pub mod imm;
pub mod indices;
pub mod intervention;
pub mod j1939_output;
pub mod j1939_side;
pub mod jpda;
pub mod monitor;
pub mod motion;
#[cfg(feature = "process")]
pub mod offline;
pub mod output;
#[cfg(feature = "process")]
pub mod shell;
pub mod tracker;

pub use monitor::{InputMonitor, MonitorConfig};
pub use output::CanOutputs;

use decision::{BrakeHold, BrakeRelease, Thresholds};
use indices::{IndexConfig, Indices, Object, Swing, WorkingAreas};
use ipc_schema::can::RawFrame;
use ipc_schema::msg::{
    fault, DetectionList, InterventionStatus, MachineState, Rating, SafetyLevel, SafetyStatus,
    TrackState, TrackStatus, DETECTION_CAPACITY, TRACK_CAPACITY,
};
use machine_model::kinematics::{self, JointAngles, Kinematics};
use tracker::{Tracker, TrackerConfig};

/// The one clamp of the safety function (and of the machine model): see
/// [`machine_model::math::clamp`].
pub use machine_model::math::clamp;

/// Track capacity of the core.
pub const TRACKS: usize = TRACK_CAPACITY;
/// The safety cycle's period, ns: the process runs a cycle at least this often (its shell's
/// floor), so an input's staleness is seen within one period.
pub const CYCLE_PERIOD_NS: u64 = 10_000_000;
/// Detections per frame the core takes.
pub const DETECTIONS: usize = DETECTION_CAPACITY;

/// Fixed configuration of the core (from the machine's TOML, validated at start).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoreConfig {
    /// Input freshness limits.
    pub monitor: MonitorConfig,
    /// Tracker.
    pub tracker: TrackerConfig,
    /// Safety indices.
    pub index: IndexConfig,
    /// Level thresholds.
    pub thresholds: Thresholds,
    /// How far ahead the predicted state is evaluated (fig. 6.4: 1 s), s.
    pub predict_ahead_s: f32,
    /// Swing deceleration commanded with BRAKE, rad/s².
    pub brake_decel_rad_s2: f32,
    /// Rate filters of the swing and the joints.
    pub motion: motion::MotionConfig,
    /// The graded intervention and the override.
    pub intervention: machine_model::intervention::InterventionParams,
    /// On the J1939 profile: the machine's reply and the lever are inputs with these timeouts
    /// (None: the native profile, which has neither).
    pub machine_side: Option<MachineSideTimeouts>,
}

/// How fresh the machine's side must be (the J1939 profile's `[can.j1939]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MachineSideTimeouts {
    /// The machine reply's timeout, ns.
    pub reply_ns: u64,
    /// The lever's timeout, ns.
    pub lever_ns: u64,
}

impl Default for CoreConfig {
    fn default() -> Self {
        let index = IndexConfig::default();
        Self {
            monitor: MonitorConfig::default(),
            tracker: TrackerConfig::default(),
            index,
            thresholds: Thresholds::default(),
            predict_ahead_s: 1.0,
            brake_decel_rad_s2: index.swing_decel_max_rad_s2,
            motion: motion::MotionConfig::default(),
            intervention: machine_model::intervention::InterventionParams::default(),
            machine_side: None,
        }
    }
}

impl CoreConfig {
    /// From the machine file (already validated by `MachineConfig`): its `[safety.*]` sections
    /// and the LiDAR's period.
    pub fn from_machine(m: &machine_model::config::MachineConfig) -> Self {
        let p = &m.safety;
        let s_to_ns = |s: f32| (s.max(0.0) * 1.0e9) as u64;
        let index = p.working_area;
        Self {
            monitor: MonitorConfig {
                detections_max_age_ns: s_to_ns(p.freshness.detections_max_age_s),
                machine_state_max_age_ns: s_to_ns(p.freshness.machine_state_max_age_s),
                fault_hold_ns: s_to_ns(p.freshness.fault_hold_s),
                stroke_rate_max_m_s: p.freshness.stroke_rate_max_m_s,
            },
            tracker: TrackerConfig {
                ekf: ekf::EkfConfig {
                    accel_psd: p.tracking.accel_psd_m2_s3,
                    meas_std_m: p.tracking.meas_std_m,
                    init_vel_std_m_s: p.tracking.init_vel_std_m_s,
                },
                imm: imm::ImmConfig {
                    quiet_accel_psd: p.tracking.quiet_accel_psd_m2_s3,
                    quiet_mean_s: p.tracking.quiet_mean_s,
                    manoeuvre_mean_s: p.tracking.manoeuvre_mean_s,
                },
                jpda: jpda::JpdaConfig {
                    gate_probability: p.association.gate_probability,
                    detection_probability: p.association.detection_probability,
                    clutter_density_per_m3: p.association.clutter_density_per_m3,
                    max_events: p.association.max_joint_events,
                },
                confirm_hits: p.tracking.confirm_hits,
                confirm_window_s: p.tracking.confirm_window_s,
                delete_after_s: p.tracking.delete_after_s,
                lidar_period_s: m.lidar.period_s(),
                weak_beta: p.tracking.weak_beta,
                max_dt_s: TrackerConfig::default().max_dt_s,
            },
            index,
            thresholds: Thresholds {
                warning_ttc_s: p.levels.warning_ttc_s,
                emergency_ttc_s: p.levels.emergency_ttc_s,
                warning_index: p.levels.warning_index,
                emergency_index: p.levels.emergency_index,
                release_hold_s: p.levels.release_hold_s,
            },
            predict_ahead_s: p.levels.predict_ahead_s,
            brake_decel_rad_s2: p.working_area.swing_decel_max_rad_s2,
            intervention: p.intervention,
            machine_side: match m.can.profile {
                machine_model::bus::CanProfile::Native => None,
                machine_model::bus::CanProfile::J1939 => Some(MachineSideTimeouts {
                    reply_ns: s_to_ns(m.can.j1939.reply_timeout_s),
                    lever_ns: s_to_ns(m.can.j1939.lever_timeout_s),
                }),
            },
            motion: {
                let d = motion::MotionConfig::default();
                motion::MotionConfig {
                    swing: motion::ChannelConfig {
                        angle_std_rad: p.rate_filters.swing_angle_std_rad,
                        jerk_psd_rad2_s5: p.rate_filters.swing_jerk_psd_rad2_s5,
                        accel_deadband_rad_s2: p.rate_filters.swing_accel_deadband_rad_s2,
                        ..d.swing
                    },
                    joints: motion::ChannelConfig {
                        angle_std_rad: p.rate_filters.joint_angle_std_rad,
                        jerk_psd_rad2_s5: p.rate_filters.joint_jerk_psd_rad2_s5,
                        ..d.joints
                    },
                }
            },
        }
    }
}

/// Result of one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// Cycle counter.
    pub cycle: u64,
    /// Overall level (with hysteresis; EMERGENCY on any fault).
    pub level: SafetyLevel,
    /// Level on the current state, before hysteresis.
    pub level_now: SafetyLevel,
    /// Level on the predicted state, before hysteresis.
    pub level_predicted: SafetyLevel,
    /// Brake requested.
    pub brake: bool,
    /// `ipc_schema::msg::fault` bits.
    pub fault_reasons: u32,
    /// Brake command frame to send now (the native profile's brake command, every cycle; the
    /// J1939 profile's CxD command, none while the node holds no address).
    pub brake_frame: Option<RawFrame>,
    /// Heartbeat frame to send now (every [`output::HEARTBEAT_PERIOD_NS`] at most: the brake
    /// command goes out every cycle, the heartbeat at its own 10 ms cadence).
    pub heartbeat_frame: Option<RawFrame>,
    /// What the machine is asked to do ([`intervention`]).
    pub command: intervention::Command,
}

/// Why an input was refused by the core.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InputError {
    /// The strokes do not fit the linkage.
    #[error("machine state refused: {0}")]
    Kinematics(#[from] kinematics::KinematicsError),
    /// The payload failed validation.
    #[error("input refused: {0}")]
    Invalid(#[from] ipc_schema::ValidationError),
    /// A cylinder's stroke changed faster than the cylinder moves (a transducer fault),
    /// now or before (latched until the core restarts).
    #[error("machine state refused: the {cylinder} stroke changed faster than {rate_max_m_s} m/s at {since_ns} ns (a transducer fault, e.g. a broken LVDT wire; latched until safety-core restarts)")]
    StrokeImplausible {
        /// boom, arm or bucket.
        cylinder: &'static str,
        /// The limit, m/s.
        rate_max_m_s: f32,
        /// When the implausible change was seen (its time of validity), ns.
        since_ns: u64,
    },
    /// A detection list older than one already tracked (replayed or reordered): its boxes were
    /// measured before what the tracks already hold, and a measurement is applied once.
    #[error("detection list refused: its time of validity {tov_ns} ns is before the last tracked list's {last_ns} ns (replayed or reordered input)")]
    OutOfOrder {
        /// The list's time.
        tov_ns: u64,
        /// The last tracked list's time.
        last_ns: u64,
    },
}

/// What a tracked detection list said.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ListOutcome {
    /// Boxes perception dropped from this list for capacity (non-zero: a fault, braked on).
    pub overflow_count: u32,
    /// The tracker's figures.
    pub stats: tracker::UpdateStats,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct MachineSample {
    tov_ns: u64,
    angles: JointAngles,
    rates: [f32; 3],
    swing: Swing,
}

/// One rated track of the last cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RatedTrack {
    /// Track id.
    pub id: u32,
    /// Life cycle.
    pub state: TrackState,
    /// Rating.
    pub rating: Rating,
    /// Position now, m.
    pub position_m: [f32; 3],
    /// Velocity, m/s.
    pub velocity_m_s: [f32; 3],
    /// √ of the largest position variance (upper bound: the trace), m.
    pub position_std_m: f32,
    /// Predicted position (`predict_ahead_s`), m.
    pub predicted_m: [f32; 3],
    /// Indices now.
    pub now: Indices,
    /// Indices on the predicted state.
    pub predicted: Indices,
    /// Level of this track (worst of now and predicted).
    pub level: SafetyLevel,
    /// Level of this track if the swing restarted towards it from rest (the restart test;
    /// SAFE for a track that is not rated).
    pub restart_level: SafetyLevel,
}

/// The safety function's state (all of it; fixed size, no heap).
#[derive(Debug, Clone)]
pub struct SafetyCore {
    cfg: CoreConfig,
    kin: Kinematics,
    monitor: InputMonitor,
    strokes: monitor::StrokePlausibility,
    outputs: CanOutputs,
    tracker: Tracker<TRACKS, DETECTIONS>,
    machine: Option<MachineSample>,
    swing_filter: motion::AngleFilter,
    joint_filters: motion::AngleFilters<3>,
    release: BrakeRelease,
    /// The restart test of the last cycle: the first track that fails it.
    restart_blocked_by: Option<u32>,
    capacity_fault_ns: Option<u64>,
    overflow_fault_ns: Option<u64>,
    last_list_ns: Option<u64>,
    last_heartbeat_ns: Option<u64>,
    rated: heapless::Vec<RatedTrack, TRACKS>,
    areas: WorkingAreas,
    swing_predicted_rad: f32,
    cycle: u64,
    grader: intervention::Grader,
    hazards: intervention::Hazards,
    /// The machine's last valid reply and when it came (J1939 profile).
    reply: Option<(intervention::MachineSide, u64)>,
    /// The operator's lever deflection (−1..1) and when it came; None while unavailable.
    lever: Option<(f32, u64)>,
    /// When the lever was last refused (in error or not available).
    lever_refused_ns: Option<u64>,
    /// The J1939 node holds an address (always on the native profile).
    address_held: bool,
}

fn worst(a: SafetyLevel, b: SafetyLevel) -> SafetyLevel {
    a.max(b)
}

impl SafetyCore {
    /// A core in its initial state (no input seen: BRAKE until both inputs are fresh).
    pub fn new(cfg: CoreConfig, kin: Kinematics) -> Self {
        Self {
            monitor: InputMonitor::new(cfg.monitor),
            strokes: monitor::StrokePlausibility::default(),
            outputs: CanOutputs::new(),
            tracker: Tracker::new(cfg.tracker),
            machine: None,
            swing_filter: motion::AngleFilter::new(cfg.motion.swing),
            joint_filters: motion::AngleFilters::new(cfg.motion.joints),
            release: BrakeRelease::default(),
            restart_blocked_by: None,
            capacity_fault_ns: None,
            overflow_fault_ns: None,
            last_list_ns: None,
            last_heartbeat_ns: None,
            rated: heapless::Vec::new(),
            areas: WorkingAreas::default(),
            swing_predicted_rad: 0.0,
            grader: intervention::Grader::new(
                cfg.intervention,
                cfg.brake_decel_rad_s2,
                cfg.index.swing_rate_max_rad_s,
            ),
            hazards: intervention::Hazards::default(),
            reply: None,
            lever: None,
            lever_refused_ns: None,
            address_held: true,
            cfg,
            kin,
            cycle: 0,
        }
    }

    /// A valid machine reply received at `rx_ns` (J1939 profile): the lever's neutral and the
    /// override switch.
    pub fn on_machine_reply(&mut self, side: intervention::MachineSide, rx_ns: u64) {
        self.reply = Some((side, rx_ns));
    }

    /// The operator's lever received at `rx_ns`: its deflection (−1 full clockwise ..= +1 full
    /// counter-clockwise), or None when it is in error or not available (a fault).
    pub fn on_lever(&mut self, deflection: Option<f32>, rx_ns: u64) {
        match deflection.filter(|d| d.is_finite() && d.abs() <= 1.0) {
            Some(d) => self.lever = Some((d, rx_ns)),
            None => {
                self.lever = None;
                self.lever_refused_ns = Some(rx_ns);
            }
        }
    }

    /// The machine's side as the intervention sees it at `now_ns`: None on the native profile
    /// or while the reply is stale.
    fn machine_side(&self, now_ns: u64) -> Option<intervention::MachineSide> {
        let t = self.cfg.machine_side?;
        self.reply
            .filter(|(_, rx)| now_ns.saturating_sub(*rx) <= t.reply_ns)
            .map(|(m, _)| m)
    }

    /// The machine-side faults at `now_ns` (J1939 profile): a stale reply, a lever stale or
    /// refused within the fault hold.
    fn machine_side_faults(&self, now_ns: u64) -> u32 {
        let Some(t) = self.cfg.machine_side else {
            return 0;
        };
        let stale =
            |rx: Option<u64>, limit: u64| rx.is_none_or(|r| now_ns.saturating_sub(r) > limit);
        let mut f = 0;
        if stale(self.reply.map(|r| r.1), t.reply_ns) {
            f |= fault::MACHINE_REPLY_STALE;
        }
        let refused_recently = self
            .lever_refused_ns
            .is_some_and(|r| now_ns.saturating_sub(r) <= self.cfg.monitor.fault_hold_ns);
        if stale(self.lever.map(|l| l.1), t.lever_ns) || refused_recently {
            f |= fault::LEVER_UNAVAILABLE;
        }
        f
    }

    /// The operator's commanded swing rate (lever × top rate), rad/s, while the lever is fresh.
    fn intent_rate_rad_s(&self, now_ns: u64) -> Option<f32> {
        let t = self.cfg.machine_side?;
        self.lever
            .filter(|(_, rx)| now_ns.saturating_sub(*rx) <= t.lever_ns)
            .map(|(d, _)| d * self.cfg.index.swing_rate_max_rad_s)
    }

    /// The grading's state (override, events).
    pub fn grader(&self) -> &intervention::Grader {
        &self.grader
    }

    /// Records an event from outside the grading (the J1939 address changed).
    pub fn note_event(&mut self, e: intervention::Event) {
        self.grader.note(e);
    }

    /// Whether the J1939 node holds an address this cycle (without one: `ADDRESS_LOST`).
    pub fn set_address_held(&mut self, held: bool) {
        self.address_held = held;
    }

    /// The configuration.
    pub fn config(&self) -> &CoreConfig {
        &self.cfg
    }

    /// The input monitor, for the shell to report rejected inputs.
    pub fn monitor_mut(&mut self) -> &mut InputMonitor {
        &mut self.monitor
    }

    /// The tracker (read-only).
    pub fn tracker(&self) -> &Tracker<TRACKS, DETECTIONS> {
        &self.tracker
    }

    /// Tracks rated in the last cycle.
    pub fn rated(&self) -> &[RatedTrack] {
        &self.rated
    }

    /// Why the brake is held (the last cycle), and the first track a restart would be unsafe
    /// towards.
    pub fn brake_hold(&self) -> (BrakeHold, Option<u32>) {
        (self.release.hold(), self.restart_blocked_by)
    }

    /// A detection list that passed its E2E check: validated again, then tracked. Boxes that
    /// perception could not fit (`overflow_count`) are a fault: the objects they were go
    /// unrated, so the core brakes (`fault::DETECTIONS_OVERFLOW`) for the fault hold time.
    pub fn on_detections(&mut self, d: &DetectionList) -> Result<ListOutcome, InputError> {
        use ipc_schema::Message;
        let tov = d.header.time_of_validity_ns;
        if let Err(e) = d.validate() {
            self.monitor.input_invalid(tov);
            return Err(e.into());
        }
        if let Some(last) = self.last_list_ns.filter(|&l| tov < l) {
            self.monitor.input_invalid(last);
            return Err(InputError::OutOfOrder {
                tov_ns: tov,
                last_ns: last,
            });
        }
        self.last_list_ns = Some(tov);
        let n = (d.count as usize).min(DETECTIONS);
        let stats = self.tracker.update(tov, d.boxes.get(..n).unwrap_or(&[]));
        if stats.dropped_for_capacity > 0 {
            self.capacity_fault_ns = Some(tov);
        }
        if d.overflow_count > 0 {
            self.overflow_fault_ns = Some(tov);
        }
        self.monitor.detections_ok(tov);
        Ok(ListOutcome {
            overflow_count: d.overflow_count,
            stats,
        })
    }

    /// A machine state that passed its CAN checks: strokes → angles, rates from the previous
    /// sample.
    pub fn on_machine_state(&mut self, m: &MachineState) -> Result<(), InputError> {
        use ipc_schema::Message;
        let tov = m.header.time_of_validity_ns;
        if let Err(e) = m.validate() {
            self.monitor.input_invalid(tov);
            return Err(e.into());
        }
        let rate_max_m_s = self.cfg.monitor.stroke_rate_max_m_s;
        if let Some(j) = self.strokes.check(tov, m.stroke_m, rate_max_m_s) {
            self.monitor.machine_state_implausible();
            return Err(InputError::StrokeImplausible {
                cylinder: ["boom", "arm", "bucket"].get(j).copied().unwrap_or("a"),
                rate_max_m_s,
                since_ns: self.strokes.latched.map_or(tov, |l| l.1),
            });
        }
        let angles = match self.kin.angles_from_strokes(m.stroke_m) {
            Ok(a) => a,
            Err(e) => {
                self.monitor.input_invalid(tov);
                return Err(e.into());
            }
        };
        // rates from the filters (a finite difference of two noisy samples is noise)
        let rates = self
            .joint_filters
            .update(tov, angles.as_array())
            .map(|e| e.rate_rad_s);
        let [sw] = self.swing_filter.update(tov, [m.swing_rad]);
        self.machine = Some(MachineSample {
            tov_ns: tov,
            angles,
            rates,
            swing: Swing {
                angle_rad: m.swing_rad,
                rate_rad_s: sw.rate_rad_s,
                accel_rad_s2: sw
                    .significant_accel_rad_s2(self.cfg.motion.swing.accel_deadband_rad_s2),
            },
        });
        self.monitor.machine_state_ok(tov);
        Ok(())
    }

    /// The swing 1 s ahead (`predict_ahead_s`): from the operator's commanded rate where the
    /// lever is on the bus (reached at the largest acceleration), else from the filtered rate
    /// and acceleration.
    fn predicted_swing(&self, m: &MachineSample, intent_rad_s: Option<f32>) -> Swing {
        let cfg = &self.cfg;
        let t = cfg.predict_ahead_s;
        let w_max = cfg.index.swing_rate_max_rad_s;
        let w = m.swing.rate_rad_s;
        let (w_pred, accel) = match intent_rad_s {
            Some(w_cmd) => {
                let reach = cfg.index.swing_accel_max_rad_s2 * t;
                let dv = clamp(w_cmd - w, -reach, reach);
                let accel = if (w_cmd - w).abs() > reach {
                    cfg.index.swing_accel_max_rad_s2 * if dv < 0.0 { -1.0 } else { 1.0 }
                } else {
                    0.0
                };
                (clamp(w + dv, -w_max, w_max), accel)
            }
            None => (
                clamp(w + m.swing.accel_rad_s2 * t, -w_max, w_max),
                m.swing.accel_rad_s2,
            ),
        };
        Swing {
            angle_rad: m.swing.angle_rad + 0.5 * (w + w_pred) * t,
            rate_rad_s: w_pred,
            accel_rad_s2: accel,
        }
    }

    /// Rule 4 of [`intervention`]: whether a start at the commanded rate `w_cmd` from a
    /// standing swing would rate `obj` EMERGENCY (the second-order TTC towards the commanded
    /// rate, reached at the largest acceleration).
    fn intent_refused(&self, obj: &Object, m: &MachineSample, w_cmd: f32) -> bool {
        let cfg = &self.cfg;
        let start = Swing {
            angle_rad: m.swing.angle_rad,
            rate_rad_s: m.swing.rate_rad_s,
            accel_rad_s2: cfg.index.swing_accel_max_rad_s2 * if w_cmd < 0.0 { -1.0 } else { 1.0 },
        };
        let capped = IndexConfig {
            swing_rate_max_rad_s: w_cmd.abs(),
            ..cfg.index
        };
        let i = indices::indices(obj, &start, self.areas.predicted_m, &capped);
        decision::level_of(&i, &cfg.thresholds) == SafetyLevel::Emergency
    }

    fn rate_tracks(&mut self, now_ns: u64, m: &MachineSample) -> (SafetyLevel, SafetyLevel) {
        let intent = self.intent_rate_rad_s(now_ns);
        self.areas = indices::working_areas(&self.kin, &m.angles, m.rates, &self.cfg.index);
        let swing_pred = self.predicted_swing(m, intent);
        let standing = m.swing.rate_rad_s.abs() <= self.cfg.intervention.standstill_rate_rad_s;
        let start_intent =
            intent.filter(|w| standing && w.abs() > self.cfg.intervention.standstill_rate_rad_s);
        let cfg = &self.cfg;
        let t = cfg.predict_ahead_s;
        self.swing_predicted_rad = swing_pred.angle_rad;
        let (mut now_level, mut pred_level) = (SafetyLevel::Safe, SafetyLevel::Safe);
        let mut hazards = intervention::Hazards::default();
        self.rated.clear();
        self.restart_blocked_by = None;
        for tr in self.tracker.tracks() {
            let (x, position_var_m2) = self.tracker.predict_to(tr, now_ns);
            let pos = ekf::position(&x);
            let vel = ekf::velocity(&x);
            let half = 0.5 * tr.extent_m[0].max(tr.extent_m[1]);
            let obj = Object {
                pos_m: [pos.x, pos.y],
                vel_m_s: [vel.x, vel.y],
                half_extent_m: half,
            };
            let ahead = [pos.x + vel.x * t, pos.y + vel.y * t, pos.z + vel.z * t];
            let obj_pred = Object {
                pos_m: [ahead[0], ahead[1]],
                ..obj
            };
            let i_now = indices::indices(&obj, &m.swing, self.areas.predicted_m, &cfg.index);
            let i_pred =
                indices::indices(&obj_pred, &swing_pred, self.areas.predicted_m, &cfg.index);
            let rated = tr.state != TrackState::Tentative;
            let (l_now, l_pred) = if rated {
                (
                    decision::level_of(&i_now, &cfg.thresholds),
                    decision::level_of(&i_pred, &cfg.thresholds),
                )
            } else {
                (SafetyLevel::Safe, SafetyLevel::Safe)
            };
            // the restart test, now and at the predicted position
            let l_restart = if rated {
                let reach = self.areas.predicted_m;
                let r_now = indices::restart_indices(&obj, m.swing.angle_rad, reach, &cfg.index);
                let r_pred =
                    indices::restart_indices(&obj_pred, m.swing.angle_rad, reach, &cfg.index);
                worst(
                    decision::level_of(&r_now, &cfg.thresholds),
                    decision::level_of(&r_pred, &cfg.thresholds),
                )
            } else {
                SafetyLevel::Safe
            };
            if l_restart == SafetyLevel::Emergency && self.restart_blocked_by.is_none() {
                self.restart_blocked_by = Some(tr.id);
            }
            if rated && !i_now.outside {
                let side = intervention::direction_of(i_now.angle_to_collision_rad);
                self.note_hazard(&mut hazards, side, &i_now, [l_now, l_pred, l_restart]);
                if let Some(w_cmd) = start_intent {
                    if self.intent_refused(&obj, m, w_cmd)
                        || self.intent_refused(&obj_pred, m, w_cmd)
                    {
                        if let Some(r) = hazards
                            .intent_refused
                            .get_mut(intervention::direction_of(w_cmd))
                        {
                            *r = true;
                        }
                    }
                }
            }
            now_level = worst(now_level, l_now);
            pred_level = worst(pred_level, l_pred);
            let _ = self.rated.push(RatedTrack {
                id: tr.id,
                state: tr.state,
                rating: if !rated {
                    Rating::NotRated
                } else if i_now.outside && i_pred.outside {
                    Rating::OutsideWorkingArea
                } else {
                    Rating::Rated
                },
                position_m: [pos.x, pos.y, pos.z],
                velocity_m_s: [vel.x, vel.y, vel.z],
                position_std_m: libm::sqrtf(position_var_m2.max(0.0)),
                predicted_m: ahead,
                now: i_now,
                predicted: i_pred,
                level: worst(l_now, l_pred),
                restart_level: l_restart,
            });
        }
        self.hazards = hazards;
        (now_level, pred_level)
    }

    /// One rated track's part of the cycle's [`intervention::Hazards`], on its `side` of the
    /// boom: its EMERGENCY (now or predicted), its restart test, and WARNING's limit from its
    /// clearance less its margin (eq. 4-17, 4-21).
    fn note_hazard(
        &self,
        h: &mut intervention::Hazards,
        side: usize,
        i: &Indices,
        [l_now, l_pred, l_restart]: [SafetyLevel; 3],
    ) {
        let emergency = SafetyLevel::Emergency;
        if let Some(e) = h.emergency.get_mut(side) {
            *e |= l_now == emergency || l_pred == emergency;
        }
        if let Some(r) = h.restart_blocked.get_mut(side) {
            *r |= l_restart == emergency;
        }
        let w = intervention::stoppable_rate(
            i.clearance_m - i.margin_m,
            i.range_m,
            self.cfg.brake_decel_rad_s2,
            self.cfg.intervention.response_time_s,
        );
        if let Some(s) = h.stoppable_rad_s.get_mut(side) {
            *s = s.min(w);
        }
    }

    /// Without a machine state nothing can be rated: every track is listed (so that it is
    /// reported and recorded), not rated; the level is EMERGENCY by the missing input.
    fn list_unrated(&mut self, now_ns: u64) {
        self.rated.clear();
        self.hazards = intervention::Hazards::default();
        for tr in self.tracker.tracks() {
            let (x, position_var_m2) = self.tracker.predict_to(tr, now_ns);
            let (pos, vel) = (ekf::position(&x), ekf::velocity(&x));
            let t = self.cfg.predict_ahead_s;
            let range_m = libm::sqrtf(pos.x * pos.x + pos.y * pos.y);
            let _ = self.rated.push(RatedTrack {
                id: tr.id,
                state: tr.state,
                rating: Rating::NotRated,
                position_m: [pos.x, pos.y, pos.z],
                velocity_m_s: [vel.x, vel.y, vel.z],
                position_std_m: libm::sqrtf(position_var_m2.max(0.0)),
                predicted_m: [pos.x + vel.x * t, pos.y + vel.y * t, pos.z + vel.z * t],
                now: Indices::not_evaluated(range_m),
                predicted: Indices::not_evaluated(range_m),
                level: SafetyLevel::Emergency,
                restart_level: SafetyLevel::Emergency,
            });
        }
    }

    /// One cycle at `now_ns`: evaluates the inputs and returns the decision with its frames.
    pub fn step(&mut self, now_ns: u64) -> Decision {
        let mut reasons = self.monitor.faults(now_ns) | self.machine_side_faults(now_ns);
        if !self.address_held {
            reasons |= fault::ADDRESS_LOST;
        }
        let hold = self.cfg.monitor.fault_hold_ns;
        if matches!(self.capacity_fault_ns, Some(t) if now_ns.saturating_sub(t) <= hold) {
            reasons |= fault::TRACK_CAPACITY;
        }
        if matches!(self.overflow_fault_ns, Some(t) if now_ns.saturating_sub(t) <= hold) {
            reasons |= fault::DETECTIONS_OVERFLOW;
        }
        let (level_now, level_predicted) = match self.machine {
            Some(m) => self.rate_tracks(now_ns, &m),
            None => {
                self.list_unrated(now_ns);
                (SafetyLevel::Emergency, SafetyLevel::Emergency)
            }
        };
        // without a machine state nothing is rated: the fault brakes, and no restart is safe
        let restart_safe = self.machine.is_some() && self.restart_blocked_by.is_none();
        let level = self.release.apply(
            worst(level_now, level_predicted),
            reasons,
            restart_safe,
            now_ns,
            self.cfg.thresholds.release_hold_s,
            self.cfg.tracker.confirm_window_s,
        );
        let swing_rate = self.machine.map_or(0.0, |m| m.swing.rate_rad_s);
        let machine_side = self.machine_side(now_ns);
        let command = self.grader.grade(
            level,
            self.release.hold(),
            &self.hazards,
            swing_rate,
            machine_side,
            now_ns,
        );
        let brake = output::brake_requested(level);
        let cycle = self.cycle;
        self.cycle = self.cycle.wrapping_add(1);
        let heartbeat = self
            .last_heartbeat_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= output::HEARTBEAT_PERIOD_NS);
        if heartbeat {
            self.last_heartbeat_ns = Some(now_ns);
        }
        let (brake_frame, heartbeat_frame) = self.outputs.frames(
            cycle,
            level,
            self.release.hold(),
            self.cfg.brake_decel_rad_s2,
            reasons,
            heartbeat,
        );
        Decision {
            cycle,
            level,
            level_now,
            level_predicted,
            brake,
            fault_reasons: reasons,
            brake_frame: Some(brake_frame),
            heartbeat_frame,
            command,
        }
    }

    /// The status of a command (the J1939 address is the shell's, left at 255 here).
    pub fn intervention_status(&self, c: &intervention::Command) -> InterventionStatus {
        use ipc_schema::msg::intervention_bits as b;
        let bit = |on: bool, v: u8| if on { v } else { 0 };
        let o = self.grader.override_state();
        let e = self.grader.events();
        InterventionStatus {
            kind: c.kind as u8,
            inhibit: bit(c.inhibit[0], b::INHIBIT_CCW)
                | bit(c.inhibit[1], b::INHIBIT_CW)
                | bit(c.inhibit_lift[0], b::INHIBIT_RAISE)
                | bit(c.inhibit_lift[1], b::INHIBIT_LOWER),
            flags: bit(o.active_since_ns.is_some(), b::OVERRIDE_ACTIVE)
                | bit(o.expired, b::OVERRIDE_EXPIRED)
                | bit(self.grader.awaiting_neutral(), b::AWAITING_NEUTRAL),
            last_event: e.last as u8,
            event_count: u32::from(e.count),
            limit_ccw_rad_s: c.limit_rad_s[0].unwrap_or(f32::INFINITY),
            limit_cw_rad_s: c.limit_rad_s[1].unwrap_or(f32::INFINITY),
            stop_decel_rad_s2: c.stop_decel_rad_s2.unwrap_or(0.0),
            address: 0xFF,
            reserved: [0; 3],
        }
    }

    /// Writes the last cycle's results into a status payload (header left to the publisher).
    pub fn fill_status(&self, d: &Decision, s: &mut SafetyStatus) {
        s.cycle = d.cycle;
        s.level = d.level as u8;
        s.predicted_level = d.level_predicted as u8;
        s.current_level = d.level_now as u8;
        s.brake_request = u8::from(d.brake);
        s.fault_reasons = d.fault_reasons;
        let (hold, blocked_by) = self.brake_hold();
        s.brake_hold = u32::from(hold as u8);
        s.restart_blocked_by = blocked_by.unwrap_or(0);
        s.intervention = self.intervention_status(&d.command);
        let wa = &self.areas;
        let swing = self.machine.map_or(0.0, |m| m.swing.angle_rad);
        let tau = 2.0 * core::f32::consts::PI;
        s.working_area.max_reach_m = wa.max_m;
        s.working_area.actual_reach_m = wa.actual_m;
        s.working_area.predicted_reach_m = wa.predicted_m;
        s.working_area.swing_rad = swing;
        s.working_area.predicted_swing_rad = clamp(self.swing_predicted_rad, -tau, 2.0 * tau);
        let mut n = 0u32;
        for (slot, r) in s.tracks.iter_mut().zip(self.rated.iter()) {
            let finite_or_zero = |v: f32| {
                if v.is_finite() {
                    clamp(v, -200.0, 200.0)
                } else {
                    0.0
                }
            };
            *slot = TrackStatus {
                id: r.id,
                state: r.state as u8,
                level: r.level as u8,
                rating: r.rating as u8,
                restart_level: r.restart_level as u8,
                position_m: r.position_m.map(finite_or_zero),
                velocity_m_s: r.velocity_m_s.map(|v| {
                    if v.is_finite() {
                        clamp(v, -100.0, 100.0)
                    } else {
                        0.0
                    }
                }),
                position_std_m: clamp(r.position_std_m, 0.0, 1.0e3),
                predicted_position_m: r.predicted_m.map(finite_or_zero),
                ttc_s: r.now.ttc_s,
                ttc_predicted_s: r.predicted.ttc_s,
                warning_index: r.now.warning_index,
                range_m: clamp(r.now.range_m, 0.0, 400.0),
            };
            n = n.saturating_add(1);
        }
        s.track_count = n;
    }
}
