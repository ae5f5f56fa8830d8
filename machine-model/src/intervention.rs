//! The machine file's `[safety.intervention]`: the graded intervention's figures (ISO 21815-1
//! and -3: warn, slow down, stop, prevent motion, reactivation) and the keyed override's
//! (ISO/TS 21815-2 §6). Optional in the file; the defaults below when absent.

use crate::config::{ConfigError, Range};

/// `[safety.intervention]`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields, default)
)]
pub struct InterventionParams {
    /// From the command leaving the safety core to the swing decelerating: one ECU cycle, the
    /// valve's and the brake's response, s (default 0.1). WARNING's swing-rate limit leaves the
    /// machine this long at the limit before it brakes.
    pub response_time_s: f32,
    /// The swing is standing below this rate, rad/s (default 0.02): a stop then becomes a
    /// per-direction prevent-motion.
    pub standstill_rate_rad_s: f32,
    /// The keyed override's creep-speed limit: what a stop becomes while the override is on,
    /// rad/s (default 0.05).
    pub creep_rate_rad_s: f32,
    /// The override ends by itself this long after its key-on, and needs a new key-on, s
    /// (default 60).
    pub override_max_s: f32,
}

impl Default for InterventionParams {
    fn default() -> Self {
        Self {
            response_time_s: 0.1,
            standstill_rate_rad_s: 0.02,
            creep_rate_rad_s: 0.05,
            override_max_s: 60.0,
        }
    }
}

impl InterventionParams {
    /// Every key's allowed range (`swing_rate_max_rad_s`: the machine's top swing rate).
    pub fn ranges(&self, swing_rate_max_rad_s: f64) -> [(Range, f64); 4] {
        let f = f64::from;
        [
            (
                Range {
                    field: "safety.intervention.response_time_s",
                    min: 0.01,
                    max: 0.5,
                    unit: "s",
                    why: "at least the ECU's cycle; a slower response makes the slow-down limit too low to work with",
                },
                f(self.response_time_s),
            ),
            (
                Range {
                    field: "safety.intervention.standstill_rate_rad_s",
                    min: 0.001,
                    max: 0.1,
                    unit: "rad/s",
                    why: "above the swing encoder's noise, below a motion anyone would call moving",
                },
                f(self.standstill_rate_rad_s),
            ),
            (
                Range {
                    field: "safety.intervention.creep_rate_rad_s",
                    min: 0.0,
                    max: 0.2 * swing_rate_max_rad_s,
                    unit: "rad/s",
                    why: "a creep speed: at most a fifth of the swing's top rate (safety.working_area.swing_rate_max_rad_s)",
                },
                f(self.creep_rate_rad_s),
            ),
            (
                Range {
                    field: "safety.intervention.override_max_s",
                    min: 1.0,
                    max: 600.0,
                    unit: "s",
                    why: "an override is for moving the machine out of a stop, not for working under it: at most 10 minutes a key-on",
                },
                f(self.override_max_s),
            ),
        ]
    }

    /// Checks every value.
    pub fn check(&self, swing_rate_max_rad_s: f64) -> Result<(), ConfigError> {
        for (r, v) in self.ranges(swing_rate_max_rad_s) {
            r.check(v)?;
        }
        Ok(())
    }
}
