//! The bus-log analysis of the ECU's watchdog: the heartbeat silences in the candump log with
//! the ECU's watchdog brake after each (its latency measured on the log), and which trips the
//! machine's witnessed pauses explain.

use crate::sim::run::parse_candump_line;
use ipc_schema::can::{ecu_status, BusFrame};
use serde::Serialize;

/// A watchdog event found in the bus log.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct WatchdogEvent {
    /// Time of the last valid heartbeat before the silence (unix s).
    pub last_heartbeat_unix_s: f64,
    /// Time of the first ECU frame reporting the watchdog brake (unix s).
    pub brake_frame_unix_s: f64,
    /// The two apart, ms.
    pub latency_ms: f64,
    /// The ECU frame before the brake frame, ms after the last heartbeat (`None` when the ECU
    /// sent none since it): at most the watchdog time when the brake came in the first frame
    /// after the watchdog expired.
    pub previous_frame_ms: Option<f64>,
}

/// Reads a candump log and finds every silence of the safety heartbeat longer than
/// `silence_ms` (seen when the next heartbeat comes late, or while it is still missing), with
/// the first ECU swing frame that reports `WATCHDOG_TRIPPED` after it (`None`: no such frame
/// within `silence_ms` + 20 ms of the last heartbeat).
pub fn watchdog_events(log: &str, silence_ms: f64) -> Vec<(f64, Option<WatchdogEvent>)> {
    let mut out = Vec::new();
    let mut last_hb: Option<f64> = None;
    // the heartbeat before an open silence, and before the last one closed
    let mut pending: Option<f64> = None;
    let mut closed: Option<f64> = None;
    let mut last_swing: Option<f64> = None;
    for line in log.lines() {
        let Some((t, _, f)) = parse_candump_line(line) else {
            continue;
        };
        match BusFrame::decode(&f) {
            Ok(BusFrame::Heartbeat(_)) => {
                if let Some(h) = last_hb {
                    if pending.is_none() && closed != Some(h) && (t - h) * 1e3 > silence_ms {
                        pending = Some(h);
                    }
                }
                last_hb = Some(t);
            }
            Ok(BusFrame::Swing(s)) => {
                let previous = last_swing.replace(t);
                if pending.is_none() {
                    if let Some(h) = last_hb {
                        if closed != Some(h) && (t - h) * 1e3 > silence_ms {
                            pending = Some(h);
                        }
                    }
                }
                let Some(h) = pending else { continue };
                let gap_ms = (t - h) * 1e3;
                if s.ecu_status & ecu_status::WATCHDOG_TRIPPED != 0 {
                    out.push((
                        h,
                        Some(WatchdogEvent {
                            last_heartbeat_unix_s: h,
                            brake_frame_unix_s: t,
                            latency_ms: gap_ms,
                            previous_frame_ms: previous.filter(|&p| p > h).map(|p| (p - h) * 1e3),
                        }),
                    ));
                    closed = pending.take();
                } else if gap_ms > silence_ms + 20.0 {
                    out.push((h, None));
                    closed = pending.take();
                }
            }
            _ => {}
        }
    }
    out
}

/// The watchdog trips (`[silent since, tripped]`, ns) that the machine's witnessed pauses do
/// not explain: a trip is explained when its silence, less the time the machine was seen paused
/// within it, is shorter than the watchdog's timeout (had the machine run, the heartbeat would
/// have come in time). A trip with no pause in its silence is never explained.
pub fn unexplained_watchdog_trips(
    silences_ns: &[[u64; 2]],
    pauses_ns: &[(u64, u64)],
    timeout_ns: u64,
) -> Vec<[u64; 2]> {
    silences_ns
        .iter()
        .copied()
        .filter(|&[from, to]| {
            let paused = crate::sim::witness::overlap_ns(pauses_ns, from, to);
            paused == 0 || to.saturating_sub(from).saturating_sub(paused) >= timeout_ns
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::run::candump_line;
    use ipc_schema::can::{SafetyHeartbeat, SwingFrame};

    fn hb(us: u128, c: u8) -> String {
        candump_line(
            us,
            "vcan0",
            &BusFrame::Heartbeat(SafetyHeartbeat {
                counter: c,
                state: 1,
                cycle: 0,
            })
            .encode(),
        )
    }

    fn swing(us: u128, c: u8, status: u8) -> String {
        candump_line(
            us,
            "vcan0",
            &BusFrame::Swing(SwingFrame {
                counter: c,
                encoder_mv: 1000,
                ecu_status: status,
                ecu_time_ms: 0,
            })
            .encode(),
        )
    }

    #[test]
    fn watchdog_latency_is_measured_on_the_bus_log() {
        let t0 = 1_000_000_000u128;
        let mut lines = Vec::new();
        for k in 0..10u8 {
            lines.push(hb(t0 + u128::from(k) * 10_000, k));
            lines.push(swing(t0 + u128::from(k) * 10_000 + 5_000, k, 0));
        }
        // silence from 90 ms; the ECU reports the trip at 145 ms
        let last = t0 + 90_000;
        for k in 10..20u8 {
            let t = t0 + u128::from(k) * 10_000 + 5_000;
            let status = if t >= last + 55_000 {
                ecu_status::WATCHDOG_TRIPPED | ecu_status::BRAKE_APPLIED
            } else {
                0
            };
            lines.push(swing(t, k, status));
        }
        let log = lines.join("\n");
        let ev = watchdog_events(&log, 50.0);
        assert_eq!(ev.len(), 1, "{ev:?}");
        let e = ev[0].1.expect("braked");
        assert!((e.latency_ms - 55.0).abs() < 0.01, "{e:?}");
        // the ECU frame before the brake: 45 ms after the heartbeat, inside the watchdog
        assert!(
            (e.previous_frame_ms.expect("a frame before") - 45.0).abs() < 0.01,
            "{e:?}"
        );
        // the same silence without a watchdog frame is reported as missed
        let log2: Vec<_> = lines
            .iter()
            .take(20)
            .cloned()
            .chain((10..20u8).map(|k| swing(t0 + u128::from(k) * 10_000 + 5_000, k, 0)))
            .collect();
        let ev = watchdog_events(&log2.join("\n"), 50.0);
        assert_eq!(ev.len(), 1);
        assert!(ev[0].1.is_none());
        // a heartbeat 51 ms late (the restarted safety core), the trip shown 6 ms after it
        let mut l3: Vec<String> = (0..5u8)
            .map(|k| hb(t0 + u128::from(k) * 10_000, k))
            .collect();
        l3.push(hb(t0 + 40_000 + 51_000, 0));
        l3.push(swing(t0 + 40_000 + 57_000, 1, ecu_status::WATCHDOG_TRIPPED));
        let ev = watchdog_events(&l3.join("\n"), 50.0);
        assert_eq!(ev.len(), 1, "{ev:?}");
        assert!((ev[0].1.expect("braked").latency_ms - 57.0).abs() < 0.01);
    }

    /// The CI run that tripped: 72.1 ms of silence before the trip, 69.1 ms of it a witnessed
    /// pause: 3 ms of running time, far under the 50 ms watchdog: explained. The same silence
    /// with a 10 ms pause leaves 62 ms: not explained; with no pause: never.
    #[test]
    fn a_watchdog_trip_is_excused_only_by_a_pause_that_explains_its_silence() {
        const MS: u64 = 1_000_000;
        let trip = [[1_000 * MS, 1_000 * MS + 72_060_000]];
        let long = [(1_001 * MS, 1_001 * MS + 69_110_000)];
        assert!(unexplained_watchdog_trips(&trip, &long, 50 * MS).is_empty());
        let short = [(1_001 * MS, 1_011 * MS)];
        assert_eq!(
            unexplained_watchdog_trips(&trip, &short, 50 * MS),
            trip.to_vec()
        );
        assert_eq!(
            unexplained_watchdog_trips(&trip, &[], 50 * MS),
            trip.to_vec()
        );
        // a pause outside the silence explains nothing
        let before = [(900 * MS, 990 * MS)];
        assert_eq!(
            unexplained_watchdog_trips(&trip, &before, 50 * MS),
            trip.to_vec()
        );
    }
}
