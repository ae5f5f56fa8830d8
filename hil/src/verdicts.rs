//! The scenario verdicts of `hil run`: from the simulator's ground truth, the recorded safety
//! status, the mapping reports and the bus log, each with the figures behind it.

use crate::scenario::{Emergency, Scenario};
use crate::sim::run::{EmergencyEpisode, SimReport};
use crate::status::{StatusSummary, TrackSummary};
use crate::watchdog::{unexplained_watchdog_trips, watchdog_events, WatchdogEvent};
use serde::Serialize;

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

/// Verdicts whose truth does not depend on the simulator keeping real time: the rest are not
/// valid in a run below [`crate::sim::run::MIN_REAL_TIME_FACTOR`].
pub const TIMING_INDEPENDENT: &[&str] = &[
    "every process ran to the end",
    "every safety frame accepted by the ECU",
    "the recording is whole",
    "no confirmed track on the machine's own body",
];

/// Marks every timing verdict of a run that ran at `factor` of real time (packets sent over
/// packets due) as not valid, with why, when `factor` is below `min` (a VM under software
/// emulation ran at 0.1: its watchdog trips and its "collision" said nothing about the stack).
pub fn invalidate_timing(v: &mut [Verdict], factor: f64, min: f64) {
    if factor >= min {
        return;
    }
    for x in v.iter_mut() {
        if TIMING_INDEPENDENT.iter().any(|n| x.name.starts_with(n)) {
            continue;
        }
        x.detail = format!(
            "NOT VALID: the simulator ran at {factor:.2} of real time (below {min}), so timing says nothing about the stack; it would have been {:?}: {}",
            x.outcome, x.detail
        );
        x.outcome = Outcome::NotChecked;
    }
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
    /// The mapping process's reports, one per dig.
    pub mapping_digs: &'a [crate::status::MappingDig],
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
    // (a run with an injected fault judges its reactions by the fault's own verdicts)
    if !reactions.is_empty() && sc.fault.is_none() {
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
        let dist = |b: &crate::scenario::Actor, p: &TrackSummary| {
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
            let Some(measured) = mapping_digs
                .iter()
                .find(|d| d.dig as usize == i + 1)
                .map(|d| d.excavated_m3)
            else {
                continue;
            };
            let rel = (f64::from(measured) - truth) / truth.max(1e-9);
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
        // the bucket-view scan needs a camera that sees into the bucket (the ray-cast one) and a
        // cycle that holds the loaded bucket in its view (the quick cycle spills the load as it
        // swings away: nothing is carried to measure)
        if sc.stereo.model == crate::sim::stereo::CameraModel::Rays
            && sc.machine.cycle == crate::scenario::DigCycle::Measuring
        {
            let mut errs = Vec::new();
            let mut ok = !mapping_digs.is_empty();
            for (i, truth) in sim.carried_per_dig_m3.iter().enumerate() {
                let Some(d) = mapping_digs.iter().find(|d| d.dig as usize == i + 1) else {
                    continue;
                };
                match d.bucket_m3 {
                    Some(b) => {
                        let rel = (f64::from(b) - truth) / truth.max(1e-9);
                        ok &= rel.abs() <= 0.05;
                        errs.push(format!(
                            "dig {}: {b:.4} vs {truth:.4} m³ ({:+.1} %)",
                            i + 1,
                            rel * 100.0
                        ));
                    }
                    None => {
                        ok = false;
                        errs.push(format!("dig {}: not measured (truth {truth:.4} m³)", i + 1));
                    }
                }
            }
            v.push(verdict(
                "bucket volume per dig within 5 % of the load the simulated bucket carried",
                ok,
                if errs.is_empty() {
                    format!(
                        "no map report from the mapping process; loads carried {:?} m³",
                        sim.carried_per_dig_m3
                    )
                } else {
                    errs.join("; ")
                },
            ));
        }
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

#[cfg(test)]
mod timing_tests {
    use super::*;

    #[test]
    fn a_slow_run_marks_its_timing_verdicts_not_valid_and_keeps_the_others() {
        let mk = |n: &str, pass: bool| verdict(n, pass, "d".into());
        let mut v = vec![
            mk("every process ran to the end", true),
            mk("EMERGENCY brake frame before contact", false),
            mk("the recording is whole (run.mcap: …)", true),
        ];
        let keep = v.clone();
        invalidate_timing(&mut v, 0.95, 0.9);
        assert_eq!(v, keep, "a run at real time is judged as it is");
        invalidate_timing(&mut v, 0.1, 0.9);
        assert_eq!(v[0], keep[0]);
        assert_eq!(v[2], keep[2]);
        assert_eq!(v[1].outcome, Outcome::NotChecked);
        assert!(v[1]
            .detail
            .starts_with("NOT VALID: the simulator ran at 0.10 of real time"));
        assert!(v[1].detail.contains("Fail"), "{}", v[1].detail);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
