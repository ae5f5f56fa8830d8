//! What `hil run` writes and checks: the safety status recorder (levels and indices per track
//! over time, from the safety core's iceoryx2 status topic), the bus-log analysis (watchdog
//! latency measured on the candump log) and the scenario verdicts.

use crate::sim::run::{parse_candump_line, EmergencyEpisode, SimReport};
use crate::sim::scenario::{Emergency, Scenario};
use ipc_schema::can::{ecu_status, BusFrame};
use ipc_schema::msg::SafetyStatus;
use serde::Serialize;
use std::io::Write;
use std::path::Path;

/// One track's figures in one status.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct TrackSample {
    /// Time since the run's start, s.
    pub t_s: f64,
    /// The status's time of validity (the track's estimate is for it), monotonic ns.
    pub tov_ns: u64,
    /// Track id.
    pub id: u32,
    /// Track state code.
    pub state: u8,
    /// Level code (worst of now and predicted).
    pub level: u8,
    /// Rating code.
    pub rating: u8,
    /// Position, m.
    pub x_m: f32,
    /// m.
    pub y_m: f32,
    /// Velocity, m/s.
    pub vx_m_s: f32,
    /// m/s.
    pub vy_m_s: f32,
    /// Level of a restart of the swing towards it (the restart test).
    pub restart_level: u8,
    /// TTC now, s.
    pub ttc_s: f32,
    /// TTC on the predicted state, s.
    pub ttc_predicted_s: f32,
    /// Warning index.
    pub warning_index: f32,
}

/// One track over the run.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct TrackSummary {
    /// Track id.
    pub id: u32,
    /// First seen, s.
    pub first_s: f64,
    /// Position when first seen, m.
    pub first_xy_m: [f32; 2],
    /// Highest level.
    pub max_level: u8,
    /// Whether its indices were ever computed (rating `Rated`).
    pub ever_rated: bool,
    /// Smallest TTC on the current state, s (`null`: never closing).
    pub min_ttc_s: Option<f32>,
}

/// What the status recorder saw.
#[derive(Debug, Clone, Default, Serialize)]
pub struct StatusSummary {
    /// Status messages received (accepted).
    pub statuses: u64,
    /// Refused by E2E or validation.
    pub refused: u64,
    /// Highest level now.
    pub max_level: u8,
    /// Highest predicted level.
    pub max_predicted_level: u8,
    /// First status with level now SAFE and predicted EMERGENCY, s (the thesis' narrative:
    /// the approaching worker is EMERGENCY on the predicted state while the current is SAFE).
    pub first_safe_now_emergency_predicted_s: Option<f64>,
    /// First status with predicted level ≥ WARNING, s.
    pub first_predicted_warning_s: Option<f64>,
    /// Most tracks at once.
    pub max_tracks: u32,
    /// Distinct track ids seen.
    pub track_ids: Vec<u32>,
    /// Per track.
    pub per_track: Vec<TrackSummary>,
    /// Per sample, the working areas (t, max, actual, predicted reach, swing), for the plots.
    #[serde(skip)]
    pub areas: Vec<[f32; 5]>,
    /// Per track sample.
    #[serde(skip)]
    pub tracks: Vec<TrackSample>,
    /// Level and predicted level over time `(t, now, predicted)`.
    #[serde(skip)]
    pub levels: Vec<(f64, u8, u8)>,
    /// Every status: time of validity, level, brake, why held, the track blocking a restart,
    /// fault bits.
    #[serde(skip)]
    pub samples: Vec<StatusSample>,
}

/// Tracks are sampled from a status at most this often, ns.
const TRACK_SAMPLE_NS: u64 = 10_000_000;

/// One status, for the evidence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusSample {
    /// Time of validity, monotonic ns.
    pub tov_ns: u64,
    /// Level code.
    pub level: u8,
    /// Brake requested.
    pub brake: bool,
    /// `BrakeHold` code.
    pub brake_hold: u32,
    /// Track a restart would be unsafe towards (0: none).
    pub restart_blocked_by: u32,
    /// Fault bits.
    pub fault_reasons: u32,
}

impl StatusSummary {
    /// Adds one accepted status at `t_s`; `released` says start-up is over.
    pub fn push(&mut self, s: &SafetyStatus, t_s: f64, released: bool) {
        self.statuses += 1;
        self.levels.push((t_s, s.level, s.predicted_level));
        self.samples.push(StatusSample {
            tov_ns: s.header.time_of_validity_ns,
            level: s.level,
            brake: s.brake_request != 0,
            brake_hold: s.brake_hold,
            restart_blocked_by: s.restart_blocked_by,
            fault_reasons: s.fault_reasons,
        });
        let n = (s.track_count as usize).min(s.tracks.len());
        // the tracks of a status every 10 ms at most (statuses come at the list rate, several
        // hundred a second), start-up included (the tracking evidence needs when each object
        // was first confirmed)
        let tov = s.header.time_of_validity_ns;
        let due = self
            .tracks
            .last()
            .is_none_or(|t| tov.saturating_sub(t.tov_ns) >= TRACK_SAMPLE_NS);
        let sampled = if due { &s.tracks[..n] } else { &[] };
        for tr in sampled {
            self.tracks.push(TrackSample {
                t_s,
                tov_ns: s.header.time_of_validity_ns,
                id: tr.id,
                state: tr.state,
                level: tr.level,
                rating: tr.rating,
                x_m: tr.position_m[0],
                y_m: tr.position_m[1],
                vx_m_s: tr.velocity_m_s[0],
                vy_m_s: tr.velocity_m_s[1],
                restart_level: tr.restart_level,
                ttc_s: tr.ttc_s,
                ttc_predicted_s: tr.ttc_predicted_s,
                warning_index: tr.warning_index,
            });
        }
        if !released {
            return;
        }
        self.max_level = self.max_level.max(s.level);
        self.max_predicted_level = self.max_predicted_level.max(s.predicted_level);
        if s.current_level == 0 && s.predicted_level == 2 {
            self.first_safe_now_emergency_predicted_s.get_or_insert(t_s);
        }
        if s.predicted_level >= 1 {
            self.first_predicted_warning_s.get_or_insert(t_s);
        }
        self.max_tracks = self.max_tracks.max(n as u32);
        let w = &s.working_area;
        self.areas.push([
            t_s as f32,
            w.max_reach_m,
            w.actual_reach_m,
            w.predicted_reach_m,
            w.swing_rad,
        ]);
        for tr in &s.tracks[..n] {
            if !self.track_ids.contains(&tr.id) {
                self.track_ids.push(tr.id);
                self.per_track.push(TrackSummary {
                    id: tr.id,
                    first_s: t_s,
                    first_xy_m: [tr.position_m[0], tr.position_m[1]],
                    max_level: 0,
                    ever_rated: false,
                    min_ttc_s: None,
                });
            }
            if let Some(p) = self.per_track.iter_mut().find(|p| p.id == tr.id) {
                p.max_level = p.max_level.max(tr.level);
                p.ever_rated |= tr.rating == ipc_schema::msg::Rating::Rated as u8;
                if tr.ttc_s.is_finite() {
                    p.min_ttc_s = Some(p.min_ttc_s.map_or(tr.ttc_s, |m| m.min(tr.ttc_s)));
                }
            }
        }
    }

    /// Writes `tracks.csv`.
    pub fn write_tracks_csv(&self, path: &Path) -> std::io::Result<()> {
        let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(
            f,
            "t_s,id,state,level,rating,x_m,y_m,ttc_s,ttc_predicted_s,warning_index"
        )?;
        for t in &self.tracks {
            writeln!(
                f,
                "{:.3},{},{},{},{},{:.3},{:.3},{},{},{}",
                t.t_s,
                t.id,
                t.state,
                t.level,
                t.rating,
                t.x_m,
                t.y_m,
                t.ttc_s,
                t.ttc_predicted_s,
                t.warning_index
            )?;
        }
        f.flush()
    }
}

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

/// One verdict.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Verdict {
    /// Short name.
    pub name: String,
    /// Passed, failed, or not checked (with the reason).
    pub outcome: Outcome,
    /// The figures behind it.
    pub detail: String,
}

/// A verdict's outcome.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// Passed.
    Pass,
    /// Failed.
    Fail,
    /// Not checked in this run (the detail says why).
    NotChecked,
}

/// A passed or failed verdict.
pub(crate) fn verdict(name: &str, pass: bool, detail: String) -> Verdict {
    Verdict {
        name: name.into(),
        outcome: if pass { Outcome::Pass } else { Outcome::Fail },
        detail,
    }
}

/// What the verdicts are drawn from.
#[derive(Debug, Clone, Copy)]
pub struct Evidence<'a> {
    /// The scenario run.
    pub scenario: &'a Scenario,
    /// The simulator's ground truth and bus figures.
    pub sim: &'a SimReport,
    /// The safety status as recorded.
    pub status: &'a StatusSummary,
    /// The mapping process's reports: (dig index, excavated m³, cumulative m³).
    pub mapping_digs: &'a [(u32, f32, f32)],
    /// The candump log.
    pub can_log: &'a str,
    /// Whether a process was killed on purpose.
    pub killed: bool,
    /// The machine's configured minimum clearance, m.
    pub d_min_m: f32,
    /// Its maximum working radius, m.
    pub max_reach_m: f32,
    /// The machine's own pauses the simulator's witnesses saw (`sim::witness`), sorted, ns.
    pub pauses_ns: &'a [(u64, u64)],
}

/// The scenario's verdicts from the simulator's ground truth, the status record, the mapping
/// reports and the bus log.
pub fn verdicts(e: &Evidence<'_>) -> Vec<Verdict> {
    let Evidence {
        scenario: sc,
        sim,
        status: st,
        mapping_digs,
        can_log,
        killed,
        d_min_m,
        max_reach_m,
        pauses_ns,
    } = *e;
    let mut v = Vec::new();
    v.push(verdict(
        "machine released after start-up",
        sim.released_s.is_some(),
        format!(
            "first \"no brake\" command at {:?} s (the ECU starts braked until the safety core is alive)",
            sim.released_s
        ),
    ));
    let hazards: Vec<_> = sim
        .actors
        .iter()
        .filter(|a| sc.expect.hazard_actors.is_empty() || sc.expect.hazard_actors.contains(&a.name))
        .collect();
    match sc.expect.emergency {
        Emergency::Required => {
            let first = sim.first_emergency_s;
            let contact = hazards
                .iter()
                .filter_map(|a| a.contact_s)
                .fold(None, |m: Option<f64>, c| Some(m.map_or(c, |m| m.min(c))));
            v.push(verdict(
                "EMERGENCY brake frame before contact",
                first.is_some() && contact.is_none_or(|c| first.is_some_and(|f| f < c)),
                format!("first EMERGENCY at {first:?} s, first contact at {contact:?} s"),
            ));
            for a in &hazards {
                v.push(verdict(
                    &format!("{}: clearance kept ≥ d_min", a.name),
                    a.min_clearance_m >= d_min_m,
                    format!(
                        "smallest clearance {:.2} m (at rest after the brake: {:?}), d_min {d_min_m} m",
                        a.min_clearance_m, a.clearance_at_stop_m
                    ),
                ));
            }
            let detail = format!(
                "first status SAFE now / EMERGENCY predicted at {:?} s; first predicted WARNING at {:?} s",
                st.first_safe_now_emergency_predicted_s, st.first_predicted_warning_s
            );
            if killed && st.first_safe_now_emergency_predicted_s.is_none() {
                // killed before the approach: the restarted core holds the brake while the
                // worker is in the path (a restart towards him is unsafe), so the swing the
                // prediction needs never resumes
                v.push(Verdict {
                    name: "predicted EMERGENCY while current SAFE".into(),
                    outcome: Outcome::NotChecked,
                    detail: format!("{detail}; the safety core was killed before the approach and its successor keeps the machine braked while a restart towards the worker is unsafe"),
                });
            } else {
                v.push(verdict(
                    "predicted EMERGENCY while current SAFE",
                    st.first_safe_now_emergency_predicted_s.is_some(),
                    detail,
                ));
            }
        }
        Emergency::Forbidden => {
            let hazard: u64 = sim.emergency.iter().map(|e| e.hazard_frames).sum();
            v.push(verdict(
                "no EMERGENCY for a hazard (false alarms)",
                hazard == 0,
                format!(
                    "{hazard} EMERGENCY frames for a hazard; {} EMERGENCY frames in {} episodes in all ({} fault reactions); {} WARNING episodes ({} frames)",
                    sim.emergency_frames,
                    sim.emergency_episodes,
                    sim.emergency.iter().filter(|e| e.fault_only()).count(),
                    sim.warning_episodes,
                    sim.warning_frames
                ),
            ));
        }
        Emergency::Any => {}
    }
    // a fail-safe EMERGENCY (every frame with a fault reason, none for a hazard) is right only
    // when the input really failed: here, when the simulated machine's ECU stalled (a paused
    // VM stalls every process; the ECU's frames then come late and the safety core must brake
    // for stale machine state)
    let reactions: Vec<&EmergencyEpisode> =
        sim.emergency.iter().filter(|e| e.fault_only()).collect();
    if !reactions.is_empty() {
        let unexplained = unexplained_fault_reactions(&sim.emergency, &sim.ecu_stalls);
        v.push(verdict(
            "every fail-safe EMERGENCY follows an input fault the simulator saw",
            unexplained.is_empty(),
            format!(
                "{} fault reactions (start s, frames, fault bits): {:?}; the simulated ECU's stalls over 20 ms (t s, ms late): {:?}",
                reactions.len(),
                reactions
                    .iter()
                    .map(|e| (e.start_s, e.frames, e.fault_reasons))
                    .collect::<Vec<_>>(),
                sim.ecu_stalls
            ),
        ));
    }
    // objects that stay beyond the maximum working area are never rated (fig. 6.2-6.6)
    let reach = max_reach_m + 0.3;
    for a in &sc.actor {
        let half = 0.5 * a.size()[0].max(a.size()[1]);
        let beyond = a
            .path
            .iter()
            .all(|w| (w[1] * w[1] + w[2] * w[2]).sqrt() - half > reach + 1.0);
        if !beyond {
            continue;
        }
        // a track belongs to the actor nearest to where it was first seen (in a crowd several
        // actors may be within reach of one track)
        let dist = |b: &crate::sim::scenario::Actor, p: &TrackSummary| {
            let (pos, _, _) = b.at(p.first_s as f32);
            ((p.first_xy_m[0] - pos[0]).powi(2) + (p.first_xy_m[1] - pos[1]).powi(2)).sqrt()
        };
        let matched: Vec<&TrackSummary> = st
            .per_track
            .iter()
            .filter(|p| {
                let d = dist(a, p);
                d < half + 1.0 && sc.actor.iter().all(|b| dist(b, p) >= d)
            })
            .collect();
        v.push(verdict(
            &format!("{}: beyond the maximum working area, never rated", a.name),
            !matched.is_empty() && matched.iter().all(|p| !p.ever_rated && p.max_level == 0),
            format!(
                "tracks {:?} (rated {:?}, max level {:?}); maximum working area {max_reach_m:.2} m",
                matched.iter().map(|p| p.id).collect::<Vec<_>>(),
                matched.iter().map(|p| p.ever_rated).collect::<Vec<_>>(),
                matched.iter().map(|p| p.max_level).collect::<Vec<_>>(),
            ),
        ));
    }
    let events = watchdog_events(can_log, crate::sim::ecu::WATCHDOG_MS as f64);
    let bound = crate::sim::ecu::WATCHDOG_MS as f64 + crate::sim::run::ECU_PERIOD_MS as f64 + 2.0;
    if killed {
        let braked: Vec<WatchdogEvent> = events.iter().filter_map(|(_, e)| *e).collect();
        let missed = events.iter().filter(|(_, e)| e.is_none()).count();
        // in time: within the watchdog and one ECU frame period, or in the first ECU frame
        // after the watchdog expired when the simulated ECU's own frames came late (its 10 ms
        // loop shares the 2 cores with the whole stack; the watchdog logic is what is judged)
        let watchdog = crate::sim::ecu::WATCHDOG_MS as f64;
        let in_time = |e: &WatchdogEvent| {
            e.latency_ms <= bound || e.previous_frame_ms.is_some_and(|p| p <= watchdog + 2.0)
        };
        v.push(verdict(
            "watchdog brakes when the safety core dies",
            !braked.is_empty() && missed == 0 && braked.iter().all(in_time),
            format!(
                "{} silences, watchdog brake on the bus {:?} ms after the last heartbeat, the ECU frame before it at {:?} ms (≤ {bound} ms: 50 ms watchdog + the ECU's 10 ms frame period, or the first ECU frame after the watchdog expired), {missed} without a brake",
                events.len(),
                braked.iter().map(|e| e.latency_ms).collect::<Vec<_>>(),
                braked.iter().map(|e| e.previous_frame_ms).collect::<Vec<_>>(),
            ),
        ));
    } else {
        let timeout_ns = crate::sim::ecu::WATCHDOG_MS * 1_000_000;
        let unexplained =
            unexplained_watchdog_trips(&sim.watchdog_silences_ns, pauses_ns, timeout_ns);
        let paused_ms: Vec<f64> = sim
            .watchdog_silences_ns
            .iter()
            .map(|&[f, t]| crate::sim::witness::overlap_ns(pauses_ns, f, t) as f64 / 1e6)
            .collect();
        v.push(verdict(
            "no watchdog trip without an injected fault (or a witnessed pause of the machine that explains it)",
            unexplained.is_empty() && sim.watchdog_silences_ns.len() == sim.watchdog_trips_s.len(),
            format!(
                "trips at {:?} s, the machine seen paused for {paused_ms:.1?} ms of the silence before each; {} not explained by a pause (a silence less its paused time over the {} ms watchdog); longest heartbeat gap {:.1} ms",
                sim.watchdog_trips_s,
                unexplained.len(),
                crate::sim::ecu::WATCHDOG_MS,
                sim.max_heartbeat_gap_ms
            ),
        ));
        v.push(verdict(
            "every safety frame accepted by the ECU",
            sim.frames_refused == 0,
            format!(
                "{} refused, first: {:?}",
                sim.frames_refused, sim.first_refusal
            ),
        ));
    }
    if !sc.machine.dig.is_empty() {
        // the last dig may end after the run: compare the digs both sides have
        let mut errs = Vec::new();
        let mut ok = !mapping_digs.is_empty();
        for (i, truth) in sim.cut_per_dig_m3.iter().enumerate() {
            let Some((_, measured, _)) = mapping_digs.iter().find(|d| d.0 as usize == i + 1) else {
                continue;
            };
            let rel = (f64::from(*measured) - truth) / truth.max(1e-9);
            ok &= rel.abs() <= 0.05;
            errs.push(format!(
                "dig {}: {measured:.4} vs {truth:.4} m³ ({:+.1} %)",
                i + 1,
                rel * 100.0
            ));
        }
        v.push(verdict(
            "mapping volume per dig within 5 % of the ground truth",
            ok,
            if errs.is_empty() {
                format!(
                    "no map report from the mapping process; ground truth per dig {:?} m³",
                    sim.cut_per_dig_m3
                )
            } else {
                errs.join("; ")
            },
        ));
    }
    v
}

/// The fault reactions (EMERGENCY episodes with a fault reason on every frame) that no input
/// fault explains: a fault other than stale input, or stale input without a stall of the
/// simulated ECU from half a second before the episode to 0.1 s after it (the safety core
/// reports stale machine state up to its age limit after the stall began).
pub fn unexplained_fault_reactions<'a>(
    episodes: &'a [EmergencyEpisode],
    ecu_stalls: &[(f64, f64)],
) -> Vec<&'a EmergencyEpisode> {
    let stale =
        ipc_schema::msg::fault::MACHINE_STATE_STALE | ipc_schema::msg::fault::DETECTIONS_STALE;
    episodes
        .iter()
        .filter(|e| e.fault_only())
        .filter(|e| {
            let only_stale = u32::from(e.fault_reasons) & !stale == 0;
            let stalled = ecu_stalls
                .iter()
                .any(|&(t, _)| t >= e.start_s - 0.5 && t <= e.end_s + 0.1);
            !(only_stale && stalled)
        })
        .collect()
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
    fn a_fault_reaction_is_explained_only_by_a_stall_of_stale_input() {
        use ipc_schema::msg::fault;
        let ep = |start_s: f64, hazard_frames: u64, bits: u32| EmergencyEpisode {
            start_s,
            end_s: start_s + 0.02,
            frames: 2,
            hazard_frames,
            fault_reasons: bits as u16,
        };
        let stale = ep(5.0, 0, fault::MACHINE_STATE_STALE);
        let invalid = ep(8.0, 0, fault::INPUT_INVALID);
        let hazard = ep(12.0, 2, 0);
        let late_stale = ep(15.0, 0, fault::DETECTIONS_STALE);
        // the ECU stalled 40 ms at 4.97 s (before the first frame) and at 8.0 s
        let stalls = [(4.97, 40.0), (8.0, 35.0)];
        let episodes = [stale.clone(), invalid.clone(), hazard, late_stale.clone()];
        let unexplained = unexplained_fault_reactions(&episodes, &stalls);
        // a hazard episode is not a fault reaction; an invalid input is never a stall's doing;
        // stale input with no stall near it is unexplained
        assert_eq!(unexplained, vec![&invalid, &late_stale]);
        assert!(unexplained_fault_reactions(&[stale], &[(3.0, 50.0)]).len() == 1);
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
