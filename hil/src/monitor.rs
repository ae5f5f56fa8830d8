//! Bus monitor: listens on the CAN bus as the machine's ECU would and checks every frame from
//! the safety core (CRC-8, alive counter, signal ranges). The HIL ECU simulator builds on it;
//! `hil run` prints its summary.

use ipc_schema::bus::CanBus;
use ipc_schema::can::{self, AliveCounter, BusFrame, CounterStatus};
use std::time::{Duration, Instant};

/// What the monitor saw.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BusSummary {
    /// Valid brake command frames.
    pub brake_frames: u64,
    /// Of those, with the brake requested.
    pub brake_requested: u64,
    /// Valid safety heartbeats.
    pub heartbeats: u64,
    /// Frames refused (CRC, length, range), with the first reason.
    pub refused: u64,
    /// First refusal, as text.
    pub first_refusal: Option<String>,
    /// Alive-counter errors (brake or heartbeat).
    pub counter_errors: u64,
    /// Longest gap between two heartbeats, µs (the ECU's watchdog trips at 50 ms).
    pub max_heartbeat_gap_us: u64,
    /// Highest level commanded (0 safe, 1 warning, 2 emergency).
    pub max_level: u8,
    /// Fault bits seen (OR of all brake frames).
    pub fault_bits: u8,
    /// Other frames (machine state from another sender).
    pub other_frames: u64,
}

/// Reads `bus` for `duration` and checks the safety frames.
pub fn watch(bus: &mut dyn CanBus, duration: Duration) -> BusSummary {
    let mut s = BusSummary::default();
    let mut brake_ctr = AliveCounter::new(1);
    let mut hb_ctr = AliveCounter::new(1);
    let start = Instant::now();
    let mut last_hb: Option<Instant> = None;
    while start.elapsed() < duration {
        let left = duration.saturating_sub(start.elapsed());
        let frame = match bus.receive(left.min(Duration::from_millis(20))) {
            Ok(Some(f)) => f,
            Ok(None) => continue,
            Err(e) => {
                s.refused += 1;
                s.first_refusal.get_or_insert_with(|| e.to_string());
                continue;
            }
        };
        match BusFrame::decode(&frame) {
            Ok(BusFrame::Brake(b)) => {
                s.brake_frames += 1;
                s.brake_requested += u64::from(b.brake);
                s.max_level = s.max_level.max(b.level);
                s.fault_bits |= b.fault_reasons;
                if !matches!(brake_ctr.check(b.counter), CounterStatus::Ok) {
                    s.counter_errors += 1;
                }
            }
            Ok(BusFrame::Heartbeat(h)) => {
                s.heartbeats += 1;
                let now = Instant::now();
                if let Some(t) = last_hb {
                    s.max_heartbeat_gap_us =
                        s.max_heartbeat_gap_us.max((now - t).as_micros() as u64);
                }
                last_hb = Some(now);
                if !matches!(hb_ctr.check(h.counter), CounterStatus::Ok) {
                    s.counter_errors += 1;
                }
            }
            Ok(_) => s.other_frames += 1,
            Err(e) => {
                if frame.id == can::id::BRAKE_COMMAND || frame.id == can::id::SAFETY_HEARTBEAT {
                    s.refused += 1;
                    s.first_refusal.get_or_insert_with(|| e.to_string());
                } else {
                    s.other_frames += 1;
                }
            }
        }
    }
    s
}
