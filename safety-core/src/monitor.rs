//! Freshness, integrity and plausibility of the core's two inputs. The shell reports each
//! received input's verdict (accepted with its time of validity, or rejected for
//! E2E/validation); the monitor turns that into `fault` bits at every step. Nothing is trusted
//! before it has been seen. A stroke reading that changes faster than a cylinder moves
//! ([`StrokePlausibility`]) is a transducer fault, latched until the core restarts.

use ipc_schema::msg::fault;

/// Freshness limits (thesis: detections at 10 Hz; machine state at 100 Hz).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonitorConfig {
    /// Oldest detections accepted: 2.5 LiDAR periods at 10 Hz.
    pub detections_max_age_ns: u64,
    /// Oldest machine state accepted.
    pub machine_state_max_age_ns: u64,
    /// How long a rejected input keeps its fault bit set after the last rejection.
    pub fault_hold_ns: u64,
    /// The fastest a cylinder's stroke can change, m/s.
    pub stroke_rate_max_m_s: f32,
}

impl Default for MonitorConfig {
    fn default() -> Self {
        Self {
            detections_max_age_ns: 250_000_000,
            machine_state_max_age_ns: 30_000_000,
            fault_hold_ns: 100_000_000,
            stroke_rate_max_m_s: 1.0,
        }
    }
}

/// What a stroke reading may differ from the last one by beside the cylinder's motion: the
/// LVDTs' noise (1.5 mV σ ≈ 0.15 mm) with a wide margin, m.
pub const STROKE_NOISE_ALLOWANCE_M: f32 = 0.002;
/// Two machine states closer than this (two ECU cycles drained together arrive microseconds
/// apart) are judged as this far apart: half the ECU's 10 ms cycle, ns.
pub const STROKE_MIN_DT_NS: u64 = 5_000_000;

/// Whether consecutive stroke readings could come from a moving cylinder: a change over
/// `stroke_rate_max_m_s × dt + STROKE_NOISE_ALLOWANCE_M` cannot (a broken wire, a transducer
/// jumping to a rail). The first implausible change is kept (latched) until the core restarts:
/// a broken transducer keeps reading a believable constant, which no later check can tell from
/// a cylinder at rest.
#[derive(Debug, Clone, Copy, Default)]
pub struct StrokePlausibility {
    last: Option<(u64, [f32; 3])>,
    /// The first implausible change: (cylinder 0 boom, 1 arm, 2 bucket; its time of validity).
    pub latched: Option<(usize, u64)>,
}

impl StrokePlausibility {
    /// Checks the strokes measured at `tov_ns` against the last ones; the cylinder whose change
    /// is implausible (now or latched before).
    pub fn check(&mut self, tov_ns: u64, stroke_m: [f32; 3], rate_max_m_s: f32) -> Option<usize> {
        if let Some((j, _)) = self.latched {
            return Some(j);
        }
        if let Some((t0, s0)) = self.last {
            if tov_ns > t0 {
                let dt_s = tov_ns.saturating_sub(t0).max(STROKE_MIN_DT_NS) as f32 * 1.0e-9;
                let allowed = rate_max_m_s * dt_s + STROKE_NOISE_ALLOWANCE_M;
                let jumped = (0..3).find(|&j| {
                    let (a, b) = (stroke_m.get(j), s0.get(j));
                    let change_m = match (a, b) {
                        (Some(a), Some(b)) => (a - b).abs(),
                        _ => return false,
                    };
                    // within the allowance, or not (a NaN change is implausible too)
                    !matches!(
                        change_m.partial_cmp(&allowed),
                        Some(core::cmp::Ordering::Less | core::cmp::Ordering::Equal)
                    )
                });
                if let Some(j) = jumped {
                    self.latched = Some((j, tov_ns));
                    return Some(j);
                }
            }
        }
        if self.last.is_none_or(|(t0, _)| tov_ns > t0) {
            self.last = Some((tov_ns, stroke_m));
        }
        None
    }
}

/// Last good time and last fault time of each input.
#[derive(Debug, Clone, Copy)]
pub struct InputMonitor {
    cfg: MonitorConfig,
    detections_tov_ns: Option<u64>,
    machine_tov_ns: Option<u64>,
    detections_bad_ns: Option<u64>,
    machine_bad_ns: Option<u64>,
    invalid_ns: Option<u64>,
    implausible: bool,
}

impl InputMonitor {
    /// Nothing seen yet.
    pub const fn new(cfg: MonitorConfig) -> Self {
        Self {
            cfg,
            detections_tov_ns: None,
            machine_tov_ns: None,
            detections_bad_ns: None,
            machine_bad_ns: None,
            invalid_ns: None,
            implausible: false,
        }
    }

    /// Detections with this time of validity passed E2E and validation.
    pub fn detections_ok(&mut self, tov_ns: u64) {
        self.detections_tov_ns = Some(self.detections_tov_ns.map_or(tov_ns, |t| t.max(tov_ns)));
    }
    /// A detection message failed its E2E check at `now_ns`.
    pub fn detections_e2e_failed(&mut self, now_ns: u64) {
        self.detections_bad_ns = Some(now_ns);
    }
    /// Machine state with this time of validity passed its checks.
    pub fn machine_state_ok(&mut self, tov_ns: u64) {
        self.machine_tov_ns = Some(self.machine_tov_ns.map_or(tov_ns, |t| t.max(tov_ns)));
    }
    /// A machine-state frame failed its CRC or counter check at `now_ns`.
    pub fn machine_state_e2e_failed(&mut self, now_ns: u64) {
        self.machine_bad_ns = Some(now_ns);
    }
    /// A stroke reading changed faster than a cylinder moves: latched until the core restarts.
    pub fn machine_state_implausible(&mut self) {
        self.implausible = true;
    }
    /// An input carried a non-finite or out-of-range value at `now_ns`.
    pub fn input_invalid(&mut self, now_ns: u64) {
        self.invalid_ns = Some(now_ns);
    }

    fn stale(tov: Option<u64>, now_ns: u64, max_age_ns: u64) -> bool {
        match tov {
            None => true,
            Some(t) => now_ns.saturating_sub(t) > max_age_ns,
        }
    }

    fn held(t: Option<u64>, now_ns: u64, hold_ns: u64) -> bool {
        matches!(t, Some(t) if now_ns.saturating_sub(t) <= hold_ns)
    }

    /// Fault bits at `now_ns`.
    pub fn faults(&self, now_ns: u64) -> u32 {
        let c = &self.cfg;
        let mut f = 0;
        if Self::stale(self.detections_tov_ns, now_ns, c.detections_max_age_ns) {
            f |= fault::DETECTIONS_STALE;
        }
        if Self::stale(self.machine_tov_ns, now_ns, c.machine_state_max_age_ns) {
            f |= fault::MACHINE_STATE_STALE;
        }
        if Self::held(self.detections_bad_ns, now_ns, c.fault_hold_ns) {
            f |= fault::DETECTIONS_E2E;
        }
        if Self::held(self.machine_bad_ns, now_ns, c.fault_hold_ns) {
            f |= fault::MACHINE_STATE_E2E;
        }
        if Self::held(self.invalid_ns, now_ns, c.fault_hold_ns) {
            f |= fault::INPUT_INVALID;
        }
        if self.implausible {
            f |= fault::MACHINE_STATE_IMPLAUSIBLE;
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn staleness_per_input() {
        let mut m = InputMonitor::new(MonitorConfig::default());
        assert_eq!(
            m.faults(0),
            fault::DETECTIONS_STALE | fault::MACHINE_STATE_STALE
        );
        m.detections_ok(100 * MS);
        m.machine_state_ok(100 * MS);
        assert_eq!(m.faults(120 * MS), 0);
        // machine state older than 30 ms
        assert_eq!(m.faults(131 * MS), fault::MACHINE_STATE_STALE);
        // detections older than 250 ms
        assert_eq!(
            m.faults(351 * MS),
            fault::MACHINE_STATE_STALE | fault::DETECTIONS_STALE
        );
    }

    /// Hand figures: 1 m/s over 10 ms allows 10 mm + 2 mm of noise.
    #[test]
    fn a_stroke_faster_than_a_cylinder_is_latched() {
        let mut p = StrokePlausibility::default();
        let s = [0.140, 0.100, 0.050];
        assert_eq!(
            p.check(0, s, 1.0),
            None,
            "the first reading has nothing to differ from"
        );
        // 11.9 mm in 10 ms: within 12 mm
        assert_eq!(p.check(10 * MS, [0.1519, 0.100, 0.050], 1.0), None);
        // two cycles drained together (1 µs apart) are judged as 5 ms apart: 7 mm allowed
        assert_eq!(p.check(10 * MS + 1_000, [0.1519, 0.1069, 0.050], 1.0), None);
        // the boom's wire breaks: 0 V, a stroke of 0 from 0.152 m in 10 ms
        assert_eq!(p.check(20 * MS, [0.0, 0.1069, 0.050], 1.0), Some(0));
        // latched: the broken transducer's steady 0 stays refused, as does everything after
        assert_eq!(p.check(30 * MS, [0.0, 0.1069, 0.050], 1.0), Some(0));
        assert_eq!(p.latched, Some((0, 20 * MS)));
        // a NaN is no plausible change either
        let mut q = StrokePlausibility::default();
        q.check(0, s, 1.0);
        assert_eq!(q.check(10 * MS, [0.14, f32::NAN, 0.05], 1.0), Some(1));
        // after a long silence a large change is possible: 1 s allows 1 m
        let mut r = StrokePlausibility::default();
        r.check(0, s, 1.0);
        assert_eq!(r.check(1_000 * MS, [0.0, 0.0, 0.0], 1.0), None);
    }

    #[test]
    fn an_implausible_stroke_holds_its_fault_for_good() {
        let mut m = InputMonitor::new(MonitorConfig::default());
        m.detections_ok(0);
        m.machine_state_ok(0);
        m.machine_state_implausible();
        m.detections_ok(10_000 * MS);
        m.machine_state_ok(10_000 * MS);
        assert_eq!(m.faults(10_001 * MS), fault::MACHINE_STATE_IMPLAUSIBLE);
    }

    #[test]
    fn rejections_hold_their_fault() {
        let mut m = InputMonitor::new(MonitorConfig::default());
        m.detections_ok(0);
        m.machine_state_ok(0);
        m.machine_state_e2e_failed(5 * MS);
        m.input_invalid(5 * MS);
        assert_eq!(
            m.faults(10 * MS),
            fault::MACHINE_STATE_E2E | fault::INPUT_INVALID
        );
        m.machine_state_ok(200 * MS);
        m.detections_ok(200 * MS);
        assert_eq!(m.faults(210 * MS), 0, "fault released after the hold time");
    }
}
