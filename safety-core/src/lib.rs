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
//! State of this crate: the input monitor (freshness and E2E verdicts of detections and
//! machine state) and the CAN outputs are complete. The hazard analysis of thesis ch. 4
//! (tracking, JPDA, working area, TTC, warning index) is not implemented yet, and the core
//! therefore fails towards safety: it requests BRAKE with `fault::NO_ANALYSIS` in every cycle.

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

pub mod ekf;
pub mod indices;
pub mod jpda;
pub mod kinematics;
pub mod monitor;
pub mod output;
pub mod tracker;

pub use monitor::{InputMonitor, MonitorConfig};
pub use output::CanOutputs;

use ipc_schema::can::RawFrame;
use ipc_schema::msg::{fault, SafetyLevel};

/// Fixed configuration of the core (from the machine's TOML, validated at start).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoreConfig {
    /// Input freshness limits.
    pub monitor: MonitorConfig,
    /// Swing deceleration commanded with BRAKE, rad/s².
    pub brake_decel_rad_s2: f32,
}

impl Default for CoreConfig {
    fn default() -> Self {
        Self {
            monitor: MonitorConfig::default(),
            brake_decel_rad_s2: 1.5,
        }
    }
}

/// Result of one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// Cycle counter.
    pub cycle: u64,
    /// Overall level.
    pub level: SafetyLevel,
    /// Brake requested.
    pub brake: bool,
    /// `ipc_schema::msg::fault` bits.
    pub fault_reasons: u32,
    /// Brake command frame to send now.
    pub brake_frame: RawFrame,
    /// Heartbeat frame to send now.
    pub heartbeat_frame: RawFrame,
}

/// The safety function's state (all of it; fixed size).
#[derive(Debug, Clone)]
pub struct SafetyCore {
    cfg: CoreConfig,
    monitor: InputMonitor,
    outputs: CanOutputs,
    cycle: u64,
}

impl SafetyCore {
    /// A core in its initial state (no input seen: BRAKE until both inputs are fresh).
    pub const fn new(cfg: CoreConfig) -> Self {
        Self {
            monitor: InputMonitor::new(cfg.monitor),
            outputs: CanOutputs::new(),
            cfg,
            cycle: 0,
        }
    }

    /// The input monitor, for the shell to report each received input's verdict.
    pub fn monitor_mut(&mut self) -> &mut InputMonitor {
        &mut self.monitor
    }

    /// One cycle at `now_ns`: evaluates the inputs and returns the decision with its frames.
    pub fn step(&mut self, now_ns: u64) -> Decision {
        let mut reasons = self.monitor.faults(now_ns);
        // Hazard analysis not implemented yet: never report SAFE without it.
        reasons |= fault::NO_ANALYSIS;
        let level = if reasons != 0 {
            SafetyLevel::Emergency
        } else {
            SafetyLevel::Safe
        };
        let brake = level == SafetyLevel::Emergency;
        let cycle = self.cycle;
        self.cycle = self.cycle.wrapping_add(1);
        let (brake_frame, heartbeat_frame) =
            self.outputs
                .frames(cycle, level, brake, self.cfg.brake_decel_rad_s2, reasons);
        Decision {
            cycle,
            level,
            brake,
            fault_reasons: reasons,
            brake_frame,
            heartbeat_frame,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::can::BusFrame;

    #[test]
    fn brakes_without_inputs_and_without_analysis() {
        let mut core = SafetyCore::new(CoreConfig::default());
        let d = core.step(1_000);
        assert!(d.brake);
        assert_eq!(d.level, SafetyLevel::Emergency);
        assert_ne!(d.fault_reasons & fault::DETECTIONS_STALE, 0);
        assert_ne!(d.fault_reasons & fault::MACHINE_STATE_STALE, 0);
        assert_ne!(d.fault_reasons & fault::NO_ANALYSIS, 0);
        match BusFrame::decode(&d.brake_frame) {
            Ok(BusFrame::Brake(b)) => {
                assert!(b.brake);
                assert_eq!(b.level, 2);
                assert_eq!(b.decel_mrad_s2, 1500);
            }
            other => panic!("not a brake frame: {other:?}"),
        }
    }

    #[test]
    fn still_brakes_with_fresh_inputs_until_analysis_exists() {
        let mut core = SafetyCore::new(CoreConfig::default());
        core.monitor_mut().detections_ok(1_000);
        core.monitor_mut().machine_state_ok(1_000);
        let d = core.step(2_000);
        assert_eq!(d.fault_reasons, fault::NO_ANALYSIS);
        assert!(d.brake);
    }
}
