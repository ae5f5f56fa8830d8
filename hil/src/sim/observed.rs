//! What the simulated ECU observed of the safety core on the bus: brake commands (levels,
//! warning and EMERGENCY episodes, the first release at start-up), heartbeats (the longest gap)
//! and refused frames, written into the run's [`SimReport`].

use super::ecu::Received;
use super::run::SimReport;
use ipc_schema::msg::BrakeHold;
use serde::Serialize;
use std::time::Instant;

/// Heartbeat gaps longer than this are kept with their time (`SimReport::long_heartbeat_gaps`),
/// ms: one and a half of the safety core's 10 ms periods.
pub const LONG_HEARTBEAT_GAP_MS: f64 = 15.0;

/// One EMERGENCY episode as the ECU saw it.
#[derive(Debug, Clone, Serialize, serde::Deserialize, Default, PartialEq)]
pub struct EmergencyEpisode {
    /// First EMERGENCY frame, s.
    pub start_s: f64,
    /// Last EMERGENCY frame, s.
    pub end_s: f64,
    /// EMERGENCY frames.
    pub frames: u64,
    /// Of those, frames held for a hazard (the frame's brake hold: a hazard's hold, or a restart
    /// towards a track that would be EMERGENCY): the safety core saw a hazard. A fault's frames
    /// and those of the detection input settling after it (no fault bit left, the objects being
    /// confirmed again) are not.
    pub hazard_frames: u64,
    /// The fault bits of its frames, or-ed (`ipc_schema::msg::fault`).
    pub fault_reasons: u16,
}

impl EmergencyEpisode {
    /// A fault reaction: every frame says an input fault, none a hazard.
    pub fn fault_only(&self) -> bool {
        self.hazard_frames == 0 && self.fault_reasons != 0
    }
}

/// The ECU's view of the safety core's frames over a run.
#[derive(Debug)]
pub struct Observed {
    /// Level of the last brake command after start-up.
    pub last_level: u8,
    last_heartbeat: Option<Instant>,
    /// Brake commands as received: (rx ns, the cycle's low 8 bits, level).
    pub brake_rx: Vec<(u64, u8, u8)>,
}

impl Default for Observed {
    fn default() -> Self {
        Self {
            last_level: 0,
            last_heartbeat: None,
            brake_rx: Vec::with_capacity(1 << 14),
        }
    }
}

impl Observed {
    /// One frame as the ECU classified it, received at `t_s` (run time) / `rx_ns` (monotonic)
    /// / `now`. Episodes count from the first release (start-up holds the brake by design).
    pub fn on_frame(
        &mut self,
        r: Received,
        t_s: f64,
        rx_ns: u64,
        now: Instant,
        rep: &mut SimReport,
    ) {
        match r {
            Received::Brake(b) => {
                self.brake_rx.push((rx_ns, b.cycle, b.level));
                rep.brake_frames += 1;
                if rep.released_s.is_none() && !b.brake {
                    rep.released_s = Some(t_s);
                }
                if rep.released_s.is_none() {
                    return;
                }
                if b.level >= 1 && self.last_level == 0 {
                    rep.warning_episodes += 1;
                }
                if b.level >= 2 && self.last_level < 2 {
                    rep.emergency_episodes += 1;
                    rep.first_emergency_s.get_or_insert(t_s);
                    rep.emergency.push(EmergencyEpisode {
                        start_s: t_s,
                        ..Default::default()
                    });
                }
                if b.level >= 2 {
                    if let Some(e) = rep.emergency.last_mut() {
                        e.end_s = t_s;
                        e.frames += 1;
                        e.hazard_frames += u64::from(matches!(
                            BrakeHold::try_from(b.brake_hold),
                            Ok(BrakeHold::HazardHold | BrakeHold::RestartUnsafe)
                        ));
                        e.fault_reasons |= b.fault_reasons;
                    }
                }
                match b.level {
                    2 => rep.emergency_frames += 1,
                    1 => rep.warning_frames += 1,
                    _ => {}
                }
                self.last_level = b.level;
            }
            Received::Heartbeat => {
                if let (Some(t), Some(_)) = (self.last_heartbeat, rep.released_s) {
                    let gap_ms = (now - t).as_secs_f64() * 1e3;
                    rep.max_heartbeat_gap_ms = rep.max_heartbeat_gap_ms.max(gap_ms);
                    if gap_ms > LONG_HEARTBEAT_GAP_MS {
                        rep.long_heartbeat_gaps.push((rx_ns, gap_ms));
                    }
                }
                self.last_heartbeat = Some(now);
            }
            Received::Refused(why) => {
                rep.frames_refused += 1;
                rep.first_refusal.get_or_insert_with(|| why.to_string());
            }
            Received::Other => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::can::BrakeCommand;
    use ipc_schema::msg::fault;

    fn frame(level: u8, hold: BrakeHold, fault_reasons: u16) -> Received {
        Received::Brake(BrakeCommand {
            level,
            brake: level == 2,
            brake_hold: hold as u8,
            fault_reasons,
            ..Default::default()
        })
    }

    /// A detection fault, the inputs settling after it (no fault bit left) and the release: one
    /// fault reaction, no hazard frame. A hazard after it: a second episode, all hazard frames.
    #[test]
    fn settling_after_a_fault_is_no_hazard() {
        let (mut o, mut rep, now) = (Observed::default(), SimReport::default(), Instant::now());
        let frames = [
            frame(0, BrakeHold::None, 0),
            frame(2, BrakeHold::Fault, fault::DETECTIONS_E2E as u16),
            frame(2, BrakeHold::InputsSettling, 0),
            frame(2, BrakeHold::InputsSettling, 0),
            frame(0, BrakeHold::None, 0),
            frame(2, BrakeHold::HazardHold, 0),
            frame(2, BrakeHold::RestartUnsafe, 0),
            frame(0, BrakeHold::None, 0),
        ];
        for (k, f) in frames.into_iter().enumerate() {
            o.on_frame(f, k as f64 * 0.01, k as u64, now, &mut rep);
        }
        assert_eq!(rep.emergency_episodes, 2);
        let [fault_reaction, hazard] = &rep.emergency[..] else {
            panic!("two episodes: {:?}", rep.emergency);
        };
        assert_eq!(
            (fault_reaction.frames, fault_reaction.hazard_frames),
            (3, 0)
        );
        assert!(fault_reaction.fault_only());
        assert_eq!((hazard.frames, hazard.hazard_frames), (2, 2));
        assert!(!hazard.fault_only());
    }
}
