//! The CAN outputs of a cycle: brake command and heartbeat, each with its own alive counter
//! and CRC-8 (see `ipc_schema::can`).

use ipc_schema::can::{BrakeCommand, BusFrame, RawFrame, SafetyHeartbeat};
use ipc_schema::msg::{BrakeHold, SafetyLevel};

/// The heartbeat's period, ns: a cycle sends it when this long has passed since the last (9 ms,
/// so that the 10 ms cycle floor sends it every cycle it is not sent earlier; the ECU's watchdog
/// allows 50 ms).
pub const HEARTBEAT_PERIOD_NS: u64 = 9_000_000;

/// Whether the brake command requests the brake at `level`: exactly at EMERGENCY.
pub fn brake_requested(level: SafetyLevel) -> bool {
    level == SafetyLevel::Emergency
}

/// Alive counters of the two output frames.
#[derive(Debug, Clone, Copy, Default)]
pub struct CanOutputs {
    brake_counter: u8,
    heartbeat_counter: u8,
}

/// Heartbeat state codes (`SafetyState` in the DBC).
pub mod state {
    /// Running, no fault.
    pub const RUNNING: u8 = 1;
    /// Running, braking because of a fault.
    pub const DEGRADED: u8 = 2;
}

impl CanOutputs {
    /// Counters at 0.
    pub const fn new() -> Self {
        Self {
            brake_counter: 0,
            heartbeat_counter: 0,
        }
    }

    /// The brake command of cycle `cycle` and, when `heartbeat` says so, the heartbeat;
    /// advances the counter of each frame made (a frame's counter counts that frame, so the
    /// heartbeat can come every 10 ms while the brake command comes every cycle).
    pub fn frames(
        &mut self,
        cycle: u64,
        level: SafetyLevel,
        hold: BrakeHold,
        decel_rad_s2: f32,
        fault_reasons: u32,
        heartbeat: bool,
    ) -> (RawFrame, Option<RawFrame>) {
        let decel = decel_rad_s2 * 1000.0;
        let decel_mrad_s2 = if decel.is_nan() || decel <= 0.0 {
            0
        } else if decel >= 65_534.0 {
            65_534
        } else {
            decel as u16
        };
        let b = BusFrame::Brake(BrakeCommand {
            counter: self.brake_counter,
            level: level as u8,
            brake: brake_requested(level),
            brake_hold: hold as u8,
            decel_mrad_s2,
            fault_reasons: (fault_reasons & 0xFFFF) as u16,
            cycle: (cycle & 0xFF) as u8,
        })
        .encode();
        self.brake_counter = self.brake_counter.wrapping_add(1) & 0x0F;
        let h = heartbeat.then(|| {
            let h = BusFrame::Heartbeat(SafetyHeartbeat {
                counter: self.heartbeat_counter,
                state: if fault_reasons == 0 {
                    state::RUNNING
                } else {
                    state::DEGRADED
                },
                cycle: (cycle & 0xFFFF_FFFF) as u32,
            })
            .encode();
            self.heartbeat_counter = self.heartbeat_counter.wrapping_add(1) & 0x0F;
            h
        });
        (b, h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::can::{AliveCounter, CounterStatus};

    #[test]
    fn counters_advance_and_wrap() {
        let mut o = CanOutputs::new();
        let mut check = AliveCounter::new(0);
        for cycle in 0..40 {
            let (_, h) = o.frames(cycle, SafetyLevel::Safe, BrakeHold::None, 1.0, 0, true);
            let h = h.expect("a heartbeat when asked");
            let Ok(BusFrame::Heartbeat(hb)) = BusFrame::decode(&h) else {
                panic!("heartbeat does not decode");
            };
            assert_eq!(check.check(hb.counter), CounterStatus::Ok);
            assert_eq!(hb.cycle, cycle as u32);
        }
    }
}
