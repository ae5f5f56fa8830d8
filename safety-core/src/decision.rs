//! Safety level decision (thesis 4.5): SAFE / WARNING / EMERGENCY from TTC and warning index,
//! with hysteresis on the way down, and the rule that releases the brake.
//!
//! The thesis derives its thresholds from experiments without giving numbers. Defaults, and
//! why: EMERGENCY when the warning index is ≤ 1 (the braking distance plus margins already uses
//! up the clearance: braking now at maximum deceleration is the last safe moment) or TTC ≤ 1.5 s
//! (about the swing's stopping time from full speed, 1.0 rad/s ÷ 1.5 rad/s², plus the
//! 100 ms LiDAR period and the bus); WARNING when x ≤ 2 or TTC ≤ 3 s (twice that: time for the
//! operator to react), or when the object is already within the safety margin of the swing
//! path. A level is raised at once and lowered only after the lower level held for 1 s, so that
//! a track's jitter cannot toggle the brake.
//!
//! ## Releasing the brake: only when a restart is safe ([`BrakeRelease`])
//! Once braked, the machine stands: a worker in the swing path is "not closing" (TTC infinite)
//! and would rate SAFE or WARNING, the brake would release, the swing restart towards the
//! worker and brake again — an EMERGENCY every second or two. A collision-avoidance system must
//! not release into a hazard it still sees (ISO 21815-1 asks to prevent motion towards a
//! person, not only to stop it). So EMERGENCY is left only when all of these hold:
//! 1. no input fault now (the monitor holds a refused input's fault for `fault_hold_s`);
//! 2. the detection input has been fault-free for `confirm_window_s`: long enough for every
//!    object present to be confirmed again after a detection fault (or at start);
//! 3. if a hazard caused the EMERGENCY, the hazard has rated below EMERGENCY for
//!    `release_hold_s` (the hysteresis);
//! 4. the restart test ([`crate::indices::restart_indices`]): no confirmed track would rate
//!    EMERGENCY, now or at its predicted position, if the swing restarted from rest towards it
//!    at the machine's largest acceleration (worst-case intent).
//!
//! A fault alone (a late machine-state frame) is followed by the same rule, on purpose, and by
//! nothing more: without a hazard there is no hazard hold, so one late frame brakes for as long
//! as the fault lasts, not for the hazard hold after it.

use crate::indices::Indices;
use ipc_schema::msg::SafetyLevel;

/// Thresholds (from config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    /// TTC at or below which WARNING, s.
    pub warning_ttc_s: f32,
    /// TTC at or below which EMERGENCY, s.
    pub emergency_ttc_s: f32,
    /// Warning index at or below which WARNING.
    pub warning_index: f32,
    /// Warning index at or below which EMERGENCY.
    pub emergency_index: f32,
    /// Time a lower level must hold before the level drops, s.
    pub release_hold_s: f32,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            warning_ttc_s: 3.0,
            emergency_ttc_s: 1.5,
            warning_index: 2.0,
            emergency_index: 1.0,
            release_hold_s: 1.0,
        }
    }
}

/// Level of one object's indices (no hysteresis).
pub fn level_of(i: &Indices, th: &Thresholds) -> SafetyLevel {
    if i.outside {
        return SafetyLevel::Safe;
    }
    if i.ttc_s <= th.emergency_ttc_s || i.warning_index <= th.emergency_index {
        SafetyLevel::Emergency
    } else if i.ttc_s <= th.warning_ttc_s
        || i.warning_index <= th.warning_index
        || i.clearance_m < i.margin_m
    {
        SafetyLevel::Warning
    } else {
        SafetyLevel::Safe
    }
}

/// Raise at once, lower after a hold time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hysteresis {
    level: SafetyLevel,
    lower_since_ns: Option<u64>,
}

impl Default for Hysteresis {
    fn default() -> Self {
        // Start in EMERGENCY: nothing has been checked yet.
        Self {
            level: SafetyLevel::Emergency,
            lower_since_ns: None,
        }
    }
}

impl Hysteresis {
    /// The level after seeing `candidate` at `now_ns`.
    pub fn apply(&mut self, candidate: SafetyLevel, now_ns: u64, hold_s: f32) -> SafetyLevel {
        if candidate >= self.level {
            self.level = candidate;
            self.lower_since_ns = None;
        } else {
            let since = *self.lower_since_ns.get_or_insert(now_ns);
            let hold_ns = (hold_s.max(0.0) * 1.0e9) as u64;
            if now_ns.saturating_sub(since) >= hold_ns {
                self.level = candidate;
                self.lower_since_ns = None;
            }
        }
        self.level
    }
}

/// Why the brake is held (the safety status's `brake_hold` code).
pub use ipc_schema::msg::BrakeHold;

/// The level and the brake release rule (module docs): raise at once; leave EMERGENCY only
/// when no fault, the inputs have settled, the hazard has held below EMERGENCY and a restart is
/// safe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BrakeRelease {
    hazard: Hysteresis,
    level: SafetyLevel,
    detections_good_since_ns: Option<u64>,
    hold: BrakeHold,
}

impl Default for BrakeRelease {
    fn default() -> Self {
        Self {
            // a hazard is raised when seen; nothing has been seen
            hazard: Hysteresis {
                level: SafetyLevel::Safe,
                lower_since_ns: None,
            },
            // braked until the inputs are good and settled
            level: SafetyLevel::Emergency,
            detections_good_since_ns: None,
            hold: BrakeHold::Fault,
        }
    }
}

/// Fault bits about the detection input (after one, objects must be confirmed again).
const DETECTION_FAULTS: u32 = ipc_schema::msg::fault::DETECTIONS_STALE
    | ipc_schema::msg::fault::DETECTIONS_E2E
    | ipc_schema::msg::fault::DETECTIONS_OVERFLOW
    | ipc_schema::msg::fault::INPUT_INVALID;

impl BrakeRelease {
    /// The level at `now_ns` from the hazard level of the tracks (worst of now and predicted),
    /// the fault bits, and whether a restart would be safe; `release_hold_s` is the hazard's
    /// hold, `settle_s` the time the detection input must be good after a detection fault.
    pub fn apply(
        &mut self,
        hazard: SafetyLevel,
        faults: u32,
        restart_safe: bool,
        now_ns: u64,
        release_hold_s: f32,
        settle_s: f32,
    ) -> SafetyLevel {
        let hazard_level = self.hazard.apply(hazard, now_ns, release_hold_s);
        if faults & DETECTION_FAULTS != 0 {
            self.detections_good_since_ns = None;
        } else {
            self.detections_good_since_ns.get_or_insert(now_ns);
        }
        let settle_ns = (settle_s.max(0.0) * 1.0e9) as u64;
        let settled = self
            .detections_good_since_ns
            .is_some_and(|t| now_ns.saturating_sub(t) >= settle_ns);
        let (proposed, hold) = if faults != 0 {
            (SafetyLevel::Emergency, BrakeHold::Fault)
        } else if !settled {
            (SafetyLevel::Emergency, BrakeHold::InputsSettling)
        } else if hazard_level == SafetyLevel::Emergency {
            (SafetyLevel::Emergency, BrakeHold::HazardHold)
        } else {
            (hazard_level, BrakeHold::None)
        };
        let (level, hold) = if self.level == SafetyLevel::Emergency
            && proposed < SafetyLevel::Emergency
            && !restart_safe
        {
            (SafetyLevel::Emergency, BrakeHold::RestartUnsafe)
        } else {
            (proposed, hold)
        };
        self.level = level;
        self.hold = hold;
        level
    }

    /// Why the last level is EMERGENCY, if it is.
    pub fn hold(&self) -> BrakeHold {
        self.hold
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ind(ttc: f32, x: f32) -> Indices {
        Indices {
            outside: false,
            range_m: 2.0,
            angle_to_collision_rad: 1.0,
            clearance_m: 2.0,
            margin_m: 0.6,
            ttc_s: ttc,
            ttc_first_s: ttc,
            warning_index: x,
        }
    }

    #[test]
    fn thresholds() {
        let th = Thresholds::default();
        assert_eq!(
            level_of(&ind(f32::INFINITY, f32::INFINITY), &th),
            SafetyLevel::Safe
        );
        assert_eq!(level_of(&ind(2.5, 10.0), &th), SafetyLevel::Warning);
        assert_eq!(level_of(&ind(10.0, 1.5), &th), SafetyLevel::Warning);
        assert_eq!(level_of(&ind(1.0, 10.0), &th), SafetyLevel::Emergency);
        assert_eq!(level_of(&ind(10.0, 0.5), &th), SafetyLevel::Emergency);
        let mut near = ind(f32::INFINITY, f32::INFINITY);
        near.clearance_m = 0.3;
        assert_eq!(
            level_of(&near, &th),
            SafetyLevel::Warning,
            "inside the margin, not moving"
        );
        let out = Indices {
            outside: true,
            ..ind(0.1, 0.1)
        };
        assert_eq!(level_of(&out, &th), SafetyLevel::Safe);
    }

    #[test]
    fn hysteresis_raises_at_once_and_lowers_after_the_hold() {
        let mut h = Hysteresis::default();
        let s = 1_000_000_000;
        assert_eq!(h.apply(SafetyLevel::Safe, 0, 1.0), SafetyLevel::Emergency);
        assert_eq!(
            h.apply(SafetyLevel::Safe, s / 2, 1.0),
            SafetyLevel::Emergency
        );
        assert_eq!(h.apply(SafetyLevel::Safe, s, 1.0), SafetyLevel::Safe);
        assert_eq!(
            h.apply(SafetyLevel::Warning, s + 1, 1.0),
            SafetyLevel::Warning
        );
        assert_eq!(
            h.apply(SafetyLevel::Emergency, s + 2, 1.0),
            SafetyLevel::Emergency
        );
        // a flicker back to SAFE does not release
        assert_eq!(
            h.apply(SafetyLevel::Safe, s + 3, 1.0),
            SafetyLevel::Emergency
        );
        assert_eq!(
            h.apply(SafetyLevel::Emergency, s + 4, 1.0),
            SafetyLevel::Emergency
        );
        assert_eq!(
            h.apply(SafetyLevel::Safe, 2 * s, 1.0),
            SafetyLevel::Emergency
        );
        assert_eq!(h.apply(SafetyLevel::Safe, 3 * s, 1.0), SafetyLevel::Safe);
    }

    const MS: u64 = 1_000_000;

    /// Start-up: braked until the inputs are good for the settle time, then released when a
    /// restart is safe.
    #[test]
    fn starts_braked_and_releases_once_settled() {
        let mut r = BrakeRelease::default();
        let f = ipc_schema::msg::fault::DETECTIONS_STALE;
        assert_eq!(
            r.apply(SafetyLevel::Safe, f, true, 0, 1.0, 0.5),
            SafetyLevel::Emergency
        );
        assert_eq!(r.hold(), BrakeHold::Fault);
        assert_eq!(
            r.apply(SafetyLevel::Safe, 0, true, 100 * MS, 1.0, 0.5),
            SafetyLevel::Emergency
        );
        assert_eq!(r.hold(), BrakeHold::InputsSettling);
        assert_eq!(
            r.apply(SafetyLevel::Safe, 0, true, 600 * MS, 1.0, 0.5),
            SafetyLevel::Safe
        );
        assert_eq!(r.hold(), BrakeHold::None);
    }

    /// The multi-object chatter: a worker in the swing path brakes the swing; once the machine
    /// stands the worker rates WARNING only, but the restart test holds the brake until the
    /// worker has left (the old hysteresis released after 1 s, into the worker).
    #[test]
    fn a_hazard_holds_until_a_restart_is_safe() {
        let mut r = BrakeRelease::default();
        r.apply(SafetyLevel::Safe, 0, true, 0, 1.0, 0.5);
        assert_eq!(
            r.apply(SafetyLevel::Safe, 0, true, 600 * MS, 1.0, 0.5),
            SafetyLevel::Safe
        );
        // EMERGENCY: the swing closes on the worker
        let t0 = 1_000 * MS;
        assert_eq!(
            r.apply(SafetyLevel::Emergency, 0, false, t0, 1.0, 0.5),
            SafetyLevel::Emergency
        );
        // stopped: the worker rates WARNING; the hazard holds 1 s from the first lower rating
        // (at 100 ms), then the restart test
        for k in 1..=30u64 {
            let t = t0 + k * 100 * MS;
            let l = r.apply(SafetyLevel::Warning, 0, false, t, 1.0, 0.5);
            assert_eq!(l, SafetyLevel::Emergency, "at {k}00 ms");
            let want = if k * 100 < 1_100 {
                BrakeHold::HazardHold
            } else {
                BrakeHold::RestartUnsafe
            };
            assert_eq!(r.hold(), want, "at {k}00 ms");
        }
        // the worker has left the swing path: released at once
        let t = t0 + 3_100 * MS;
        assert_eq!(
            r.apply(SafetyLevel::Warning, 0, true, t, 1.0, 0.5),
            SafetyLevel::Warning
        );
        assert_eq!(r.hold(), BrakeHold::None);
    }

    /// Three late machine-state frames and no hazard: braked for the fault, released when it
    /// clears (no 1 s hazard hold after a fault; the detection input was good throughout).
    #[test]
    fn a_cleared_fault_without_a_hazard_releases_at_once() {
        let mut r = BrakeRelease::default();
        r.apply(SafetyLevel::Safe, 0, true, 0, 1.0, 0.5);
        r.apply(SafetyLevel::Safe, 0, true, 600 * MS, 1.0, 0.5);
        let stale = ipc_schema::msg::fault::MACHINE_STATE_STALE;
        for k in 0..3u64 {
            let t = 1_000 * MS + k * 10 * MS;
            assert_eq!(
                r.apply(SafetyLevel::Safe, stale, true, t, 1.0, 0.5),
                SafetyLevel::Emergency
            );
        }
        assert_eq!(
            r.apply(SafetyLevel::Safe, 0, true, 1_030 * MS, 1.0, 0.5),
            SafetyLevel::Safe
        );
        // a detection fault instead: the objects must be confirmed again first
        let d = ipc_schema::msg::fault::DETECTIONS_STALE;
        r.apply(SafetyLevel::Safe, d, true, 2_000 * MS, 1.0, 0.5);
        assert_eq!(
            r.apply(SafetyLevel::Safe, 0, true, 2_100 * MS, 1.0, 0.5),
            SafetyLevel::Emergency
        );
        assert_eq!(
            r.apply(SafetyLevel::Safe, 0, true, 2_600 * MS, 1.0, 0.5),
            SafetyLevel::Safe
        );
    }
}
