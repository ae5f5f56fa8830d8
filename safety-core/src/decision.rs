//! Safety level decision (thesis 4.5): SAFE / WARNING / EMERGENCY from TTC and warning index,
//! with hysteresis on the way down.
//!
//! The thesis derives its thresholds from experiments without giving numbers. Defaults, and
//! why: EMERGENCY when the warning index is ≤ 1 (the braking distance plus margins already uses
//! up the clearance: braking now at maximum deceleration is the last safe moment) or TTC ≤ 1.5 s
//! (about the swing's stopping time from full speed, 1.0 rad/s ÷ 1.5 rad/s², plus the
//! 100 ms LiDAR period and the bus); WARNING when x ≤ 2 or TTC ≤ 3 s (twice that: time for the
//! operator to react), or when the object is already within the safety margin of the swing
//! path. A level is raised at once and lowered only after the lower level held for 1 s, so that
//! a track's jitter cannot toggle the brake.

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
}
