//! Freshness and integrity of the core's two inputs. The shell reports each received input's
//! verdict (accepted with its time of validity, or rejected for E2E/validation); the monitor
//! turns that into `fault` bits at every step. Nothing is trusted before it has been seen.

use ipc_schema::msg::fault;

/// Freshness limits (thesis: detections at 10 Hz; machine state at 100 Hz).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MonitorConfig {
    /// Oldest detections accepted: 2.5 LiDAR periods at 10 Hz.
    pub detections_max_age_ns: u64,
    /// Oldest machine state accepted.
    pub machine_state_max_age_ns: u64,
    /// How long a rejected input keeps its fault bit set after the last rejection.
    pub fault_hold_ns: u64,
}

impl Default for MonitorConfig {
    fn default() -> Self {
        Self {
            detections_max_age_ns: 250_000_000,
            machine_state_max_age_ns: 30_000_000,
            fault_hold_ns: 100_000_000,
        }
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
