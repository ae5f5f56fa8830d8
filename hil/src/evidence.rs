//! The evidence a run gives about the stack, from the simulator's ground truth: how well each
//! actor was tracked (time to its first confirmed track, position and velocity errors while
//! tracked, id switches), the confirmed tracks that match no actor (false tracks, with their
//! lifetime), the ISO 17757 categories of every actor (not detected / late / wrong location /
//! detected) and, for each time the brake held, when a restart became safe in truth and when
//! the machine was released and resumed.
//!
//! The truth is the scenario's (actors on their scripted paths, [`Scenario`]) and the
//! simulator's (`timeline.csv`: the machine's swing and tip every 100 ms), never the stack's:
//! a track is matched to the nearest actor within its size (greedy, nearest pairs first, per
//! status); a restart is judged safe in truth by the rule's physics written out here from the
//! machine file's numbers (the time for the swing to close the angular gap from rest at its
//! largest acceleration, capped at its top rate, against the emergency TTC), on the true
//! positions, not by the stack's rating.

use crate::scenario::{ActorKind, Scenario};
use crate::status::{StatusSummary, TrackSample};
use serde::Serialize;

/// How one actor was tracked.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ActorTracking {
    /// Actor name.
    pub name: String,
    /// When its first confirmed track was matched, scenario s.
    pub first_confirmed_s: Option<f64>,
    /// That, after detection started (the first status with fresh detections), s.
    pub time_to_confirm_s: Option<f64>,
    /// Position error RMS while tracked (its confirmed track against its true centre), m.
    pub position_rmse_m: Option<f64>,
    /// Velocity error RMS while tracked, m/s.
    pub velocity_rmse_m_s: Option<f64>,
    /// Track samples matched (one per status, every 10 ms at most).
    pub tracked_samples: u64,
    /// The confirmed track ids it was matched to, in order of first match.
    pub track_ids: Vec<u32>,
    /// Times its matched id changed.
    pub id_switches: u32,
    /// ISO 17757 category: `detected`, `late`, `wrong location` or `not detected`.
    pub category: &'static str,
}

/// A confirmed track that matched no actor in the whole run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FalseTrack {
    /// Track id.
    pub id: u32,
    /// First seen confirmed, scenario s.
    pub first_s: f64,
    /// Last seen confirmed, scenario s.
    pub last_s: f64,
    /// The two apart, s.
    pub lifetime_s: f64,
    /// Where first seen confirmed, m.
    pub first_xy_m: [f32; 2],
}

/// ISO 17757's categories counted over the actors, and the false tracks.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Eq, Default)]
pub struct Categories {
    /// Confirmed in time and in the right place.
    pub detected: u32,
    /// Confirmed, but later than the confirmation window after detection started.
    pub late: u32,
    /// Confirmed, but with a position error RMS above the bound of its kind.
    pub wrong_location: u32,
    /// Never confirmed.
    pub not_detected: u32,
    /// Confirmed tracks of no actor.
    pub false_tracks: u32,
}

/// One time the brake held for a hazard, against the truth.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Hold {
    /// The brake applied (by an EMERGENCY command), scenario s.
    pub braked_s: f64,
    /// From when on a restart was safe in truth until the release, s (None: never).
    pub restart_safe_s: Option<f64>,
    /// The brake released, s (None: not before the run ended).
    pub released_s: Option<f64>,
    /// The swing moving again after the release, s.
    pub resumed_s: Option<f64>,
    /// Whether the operator's script asked for swing motion at the release (when it did not,
    /// e.g. after "stop swinging", the swing is not expected to move again).
    pub swing_demanded: bool,
    /// Whether a restart was safe in truth when the brake was released.
    pub released_safe: bool,
}

/// The tracking evidence of a run.
#[derive(Debug, Clone, Serialize, PartialEq, Default)]
pub struct Evidence {
    /// First status with fresh detections, scenario s.
    pub detection_started_s: Option<f64>,
    /// Per actor.
    pub actors: Vec<ActorTracking>,
    /// Confirmed tracks that match no actor.
    pub false_tracks: Vec<FalseTrack>,
    /// ISO 17757 categories.
    pub categories: Categories,
    /// The brake's holds for a hazard.
    pub holds: Vec<Hold>,
}

/// Bounds of the categories.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Confirmation later than this after detection started is late, s.
    pub late_after_s: f64,
}

/// A track (or a box) is an actor's within this distance of the actor's true centre (its
/// footprint's half-diagonal + 0.5 m), m.
pub fn match_radius_m(size_m: [f32; 3]) -> f32 {
    0.5 + 0.5 * size_m[0].hypot(size_m[1])
}

/// Position error RMS above which an actor is "wrong location": a worker's box is within
/// centimetres of its body; a vehicle's is its visible side (up to half its length off).
fn wrong_location_m(kind: ActorKind) -> f64 {
    match kind {
        ActorKind::Worker => 0.3,
        ActorKind::Vehicle => 1.5,
    }
}

fn scenario_s(tov_ns: u64, start_ns: u64) -> f64 {
    (tov_ns as f64 - start_ns as f64) * 1e-9
}

/// The tracking figures of every actor and the false tracks.
pub fn tracking(sc: &Scenario, st: &StatusSummary, start_ns: u64, b: Bounds) -> Evidence {
    let detection_started_s = st
        .samples
        .iter()
        .find(|s| s.fault_reasons & ipc_schema::msg::fault::DETECTIONS_STALE == 0)
        .map(|s| scenario_s(s.tov_ns, start_ns));
    #[derive(Default)]
    struct Acc {
        first: Option<f64>,
        pos2: f64,
        vel2: f64,
        n: u64,
        ids: Vec<u32>,
        last_id: Option<u32>,
        switches: u32,
    }
    let mut acc: Vec<Acc> = sc.actor.iter().map(|_| Acc::default()).collect();
    let mut matched_ids: Vec<u32> = Vec::new();
    // confirmed track samples, grouped by status time
    let confirmed: Vec<&TrackSample> = st
        .tracks
        .iter()
        .filter(|t| t.state != ipc_schema::msg::TrackState::Tentative as u8)
        .collect();
    let mut i = 0;
    while i < confirmed.len() {
        let tov = confirmed[i].tov_ns;
        let mut j = i;
        while j < confirmed.len() && confirmed[j].tov_ns == tov {
            j += 1;
        }
        let group = &confirmed[i..j];
        let t = scenario_s(tov, start_ns);
        let truth: Vec<([f32; 2], [f32; 2])> = sc
            .actor
            .iter()
            .map(|a| {
                let (p, _, v) = a.at(t as f32);
                (p, v)
            })
            .collect();
        // every (track, actor) pair within the actor's radius, nearest first
        let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
        for (k, tr) in group.iter().enumerate() {
            for (a, ((p, _), actor)) in truth.iter().zip(&sc.actor).enumerate() {
                let d = (tr.x_m - p[0]).hypot(tr.y_m - p[1]);
                if d <= match_radius_m(actor.size()) {
                    pairs.push((d, k, a));
                }
            }
        }
        pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
        let (mut used_t, mut used_a) = (vec![false; group.len()], vec![false; sc.actor.len()]);
        for (d, k, a) in pairs {
            if used_t[k] || used_a[a] {
                continue;
            }
            used_t[k] = true;
            used_a[a] = true;
            let tr = group[k];
            let e = &mut acc[a];
            e.first.get_or_insert(t);
            e.pos2 += f64::from(d * d);
            let v = truth[a].1;
            e.vel2 += f64::from((tr.vx_m_s - v[0]).powi(2) + (tr.vy_m_s - v[1]).powi(2));
            e.n += 1;
            if !e.ids.contains(&tr.id) {
                e.ids.push(tr.id);
            }
            if e.last_id.is_some_and(|l| l != tr.id) {
                e.switches += 1;
            }
            e.last_id = Some(tr.id);
            if !matched_ids.contains(&tr.id) {
                matched_ids.push(tr.id);
            }
        }
        i = j;
    }
    let mut categories = Categories::default();
    let actors: Vec<ActorTracking> = sc
        .actor
        .iter()
        .zip(acc)
        .map(|(a, e)| {
            let rmse = (e.n > 0).then(|| (e.pos2 / e.n as f64).sqrt());
            let ttc = e.first.map(|f| f - detection_started_s.unwrap_or(0.0));
            let category = match (ttc, rmse) {
                (None, _) => "not detected",
                (Some(t), _) if t > b.late_after_s => "late",
                (_, Some(r)) if r > wrong_location_m(a.kind) => "wrong location",
                _ => "detected",
            };
            match category {
                "not detected" => categories.not_detected += 1,
                "late" => categories.late += 1,
                "wrong location" => categories.wrong_location += 1,
                _ => categories.detected += 1,
            }
            ActorTracking {
                name: a.name.clone(),
                first_confirmed_s: e.first,
                time_to_confirm_s: ttc,
                position_rmse_m: rmse,
                velocity_rmse_m_s: (e.n > 0).then(|| (e.vel2 / e.n as f64).sqrt()),
                tracked_samples: e.n,
                track_ids: e.ids,
                id_switches: e.switches,
                category,
            }
        })
        .collect();
    // confirmed tracks never matched to an actor
    let mut false_tracks: Vec<FalseTrack> = Vec::new();
    for tr in &confirmed {
        if matched_ids.contains(&tr.id) {
            continue;
        }
        let t = scenario_s(tr.tov_ns, start_ns);
        match false_tracks.iter_mut().find(|f| f.id == tr.id) {
            Some(f) => {
                f.last_s = t;
                f.lifetime_s = f.last_s - f.first_s;
            }
            None => false_tracks.push(FalseTrack {
                id: tr.id,
                first_s: t,
                last_s: t,
                lifetime_s: 0.0,
                first_xy_m: [tr.x_m, tr.y_m],
            }),
        }
    }
    categories.false_tracks = false_tracks.len() as u32;
    Evidence {
        detection_started_s,
        actors,
        false_tracks,
        categories,
        holds: Vec::new(),
    }
}

/// The machine's figures the restart truth needs (the machine file's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestartPhysics {
    /// Largest swing acceleration from rest, rad/s².
    pub accel_max_rad_s2: f32,
    /// Top swing rate, rad/s.
    pub rate_max_rad_s: f32,
    /// TTC at or below which the stack rates EMERGENCY, s.
    pub emergency_ttc_s: f32,
    /// Bucket clearance, m.
    pub bucket_clearance_m: f32,
    /// Look-ahead of the predicted state, s.
    pub predict_ahead_s: f32,
}

/// Time for the swing to turn `gap` rad from rest, at `a` up to the top rate `w`, s.
fn time_from_rest_s(gap: f32, a: f32, w: f32) -> f32 {
    if gap <= 0.0 {
        return 0.0;
    }
    let t_top = w / a;
    let gap_top = 0.5 * a * t_top * t_top;
    if gap <= gap_top {
        (2.0 * gap / a).sqrt()
    } else {
        t_top + (gap - gap_top) / w
    }
}

/// Whether, in truth, the swing could restart from `swing_rad` towards every actor at `t_s`
/// (and at where it will be `predict_ahead_s` later) without closing on it within the
/// emergency TTC; `reach_m` is the arm's horizontal reach now.
pub fn restart_safe_in_truth(
    sc: &Scenario,
    t_s: f32,
    swing_rad: f32,
    reach_m: f32,
    ph: &RestartPhysics,
) -> bool {
    sc.actor.iter().all(|a| {
        let [l, w, _] = a.size();
        let half = 0.5 * l.max(w);
        [t_s, t_s + ph.predict_ahead_s].iter().all(|&t| {
            let (p, _, _) = a.at(t);
            let r = p[0].hypot(p[1]).max(1e-3);
            // radially out of the arm's reach (with a 0.2 m allowance for its prediction)
            if r - half > reach_m + 0.2 + ph.bucket_clearance_m {
                return true;
            }
            let bearing = p[1].atan2(p[0]);
            let mut d = (bearing - swing_rad).rem_euclid(std::f32::consts::TAU);
            if d > std::f32::consts::PI {
                d = std::f32::consts::TAU - d;
            }
            let gap = d - ((ph.bucket_clearance_m + half) / r).clamp(0.0, 1.0).asin();
            time_from_rest_s(gap, ph.accel_max_rad_s2, ph.rate_max_rad_s) > ph.emergency_ttc_s
        })
    })
}

/// One row of `timeline.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimelineRow {
    /// Scenario time, s.
    pub t_s: f64,
    /// Swing angle, rad.
    pub swing_rad: f32,
    /// Swing rate, rad/s.
    pub swing_rate_rad_s: f32,
    /// The ECU's brake applied.
    pub braking: bool,
    /// The last brake command's level.
    pub level: u8,
    /// Bucket tip, machine frame, m.
    pub tip_m: [f32; 2],
    /// The arm's horizontal reach (its farthest link point from the swing axis), m.
    pub reach_m: f32,
    /// The boom foot, the arm joint, the bucket joint and the bucket tip, machine frame, m.
    pub links_m: [[f32; 3]; 4],
}

/// Reads `timeline.csv` (the columns it needs; the actors' columns are the scenario's truth).
pub fn read_timeline(text: &str) -> Result<Vec<TimelineRow>, String> {
    let mut rows = Vec::new();
    for (k, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let num = |i: usize| -> Result<f64, String> {
            f.get(i).and_then(|v| v.parse::<f64>().ok()).ok_or_else(|| {
                format!(
                    "timeline.csv line {}: column {} is not a number",
                    k + 1,
                    i + 1
                )
            })
        };
        rows.push(TimelineRow {
            t_s: num(0)?,
            swing_rad: num(1)? as f32,
            swing_rate_rad_s: num(2)? as f32,
            braking: num(3)? != 0.0,
            level: num(5)? as u8,
            tip_m: [num(6)? as f32, num(7)? as f32],
            reach_m: num(9)? as f32,
            links_m: [
                [num(10)? as f32, num(11)? as f32, num(12)? as f32],
                [num(13)? as f32, num(14)? as f32, num(15)? as f32],
                [num(16)? as f32, num(17)? as f32, num(18)? as f32],
                [num(6)? as f32, num(7)? as f32, num(8)? as f32],
            ],
        });
    }
    Ok(rows)
}

/// A confirmed track within this horizontal distance of the machine's outline (its upper
/// structure's circle or a link's line) is on the machine's own body, m: a cluster of the
/// machine's returns has its box centre inside or at the body.
pub const ON_MACHINE_M: f32 = 0.5;

/// Horizontal distance from `p` to the machine at `row`'s pose (0 inside the upper
/// structure's circle), m.
pub fn distance_to_machine_m(row: &TimelineRow, body_radius_m: f32, p: [f32; 2]) -> f32 {
    let upper = (p[0].hypot(p[1]) - body_radius_m).max(0.0);
    row.links_m
        .windows(2)
        .map(|w| {
            let (a, b) = ([w[0][0], w[0][1]], [w[1][0], w[1][1]]);
            let ab = [b[0] - a[0], b[1] - a[1]];
            let len2 = ab[0] * ab[0] + ab[1] * ab[1];
            let t = if len2 > 0.0 {
                (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (p[0] - a[0] - t * ab[0]).hypot(p[1] - a[1] - t * ab[1])
        })
        .fold(upper, f32::min)
}

/// The false tracks (confirmed, of no actor) that were ever on the machine's own body
/// ([`ON_MACHINE_M`]) at the pose of the nearest timeline row: (id, scenario s, x, y).
pub fn tracks_on_machine(
    ev: &Evidence,
    st: &StatusSummary,
    start_ns: u64,
    timeline: &[TimelineRow],
    body_radius_m: f32,
) -> Vec<(u32, f64, [f32; 2])> {
    let mut out: Vec<(u32, f64, [f32; 2])> = Vec::new();
    for tr in &st.tracks {
        if tr.state == ipc_schema::msg::TrackState::Tentative as u8
            || !ev.false_tracks.iter().any(|f| f.id == tr.id)
            || out.iter().any(|o| o.0 == tr.id)
        {
            continue;
        }
        let t = scenario_s(tr.tov_ns, start_ns);
        let k = timeline.partition_point(|r| r.t_s < t);
        let nearest = [k.saturating_sub(1), k]
            .into_iter()
            .filter_map(|i| timeline.get(i))
            .min_by(|a, b| (a.t_s - t).abs().total_cmp(&(b.t_s - t).abs()));
        let p = [tr.x_m, tr.y_m];
        if nearest.is_some_and(|row| distance_to_machine_m(row, body_radius_m, p) <= ON_MACHINE_M) {
            out.push((tr.id, t, p));
        }
    }
    out
}

/// Every time the brake held for a hazard (an EMERGENCY command applied after start-up), with
/// when a restart became safe in truth (and stayed so until the release), the release and the
/// swing moving again.
pub fn holds(
    sc: &Scenario,
    timeline: &[TimelineRow],
    released_after_startup_s: f64,
    ph: &RestartPhysics,
) -> Vec<Hold> {
    let mut out = Vec::new();
    let mut k = 0;
    while k < timeline.len() {
        let r = timeline[k];
        if !(r.t_s > released_after_startup_s && r.braking && r.level == 2) {
            k += 1;
            continue;
        }
        let start = k;
        while k < timeline.len() && timeline[k].braking {
            k += 1;
        }
        let end = k; // first row released, or the end of the run
        let safe = |row: &TimelineRow| {
            restart_safe_in_truth(sc, row.t_s as f32, row.swing_rad, row.reach_m, ph)
        };
        // from when on safe until the release (the release row included: at 100 ms a row, the
        // truth may turn safe between the last braked row and the release)
        let mut safe_from = None;
        let last = (end + 1).min(timeline.len());
        for row in timeline[start..last].iter().rev() {
            if safe(row) {
                safe_from = Some(row.t_s);
            } else {
                break;
            }
        }
        let released = timeline.get(end).map(|r| r.t_s);
        let resumed = timeline
            .get(end..)
            .unwrap_or(&[])
            .iter()
            .find(|r| r.swing_rate_rad_s.abs() > 0.05)
            .map(|r| r.t_s);
        out.push(Hold {
            braked_s: timeline[start].t_s,
            restart_safe_s: safe_from,
            released_s: released,
            resumed_s: resumed,
            swing_demanded: released.is_some_and(|t| sc.machine.swing_demanded_at(t as f32)),
            released_safe: timeline.get(end).is_none_or(safe),
        });
    }
    out
}

/// The verdicts a scenario asks of the evidence (`expect`): false tracks, one id per actor,
/// position error bounds, the number of EMERGENCY episodes for a hazard
/// (`emergency_episodes`), and the release after a hold.
pub fn verdicts(
    sc: &Scenario,
    ev: &Evidence,
    emergency_episodes: u64,
) -> Vec<crate::verdicts::Verdict> {
    use crate::verdicts::verdict;
    let x = &sc.expect;
    let mut v = Vec::new();
    if let Some(max) = x.false_tracks_max {
        v.push(verdict(
            "no more false confirmed tracks than allowed",
            ev.false_tracks.len() as u32 <= max,
            format!(
                "{} confirmed tracks match no actor (allowed {max}): {:?}",
                ev.false_tracks.len(),
                ev.false_tracks
                    .iter()
                    .map(|f| format!("T{} at {:?} for {:.1} s", f.id, f.first_xy_m, f.lifetime_s))
                    .collect::<Vec<_>>()
            ),
        ));
    }
    if x.one_track_id_per_actor {
        let bad: Vec<String> = ev
            .actors
            .iter()
            .filter(|a| a.track_ids.len() != 1)
            .map(|a| format!("{}: {:?}", a.name, a.track_ids))
            .collect();
        v.push(verdict(
            "one confirmed track id per actor",
            bad.is_empty(),
            format!(
                "ids per actor: {:?}{}",
                ev.actors
                    .iter()
                    .map(|a| (a.name.as_str(), &a.track_ids))
                    .collect::<Vec<_>>(),
                if bad.is_empty() {
                    String::new()
                } else {
                    format!("; not one: {bad:?}")
                }
            ),
        ));
    }
    for b in &x.position_rmse {
        let a = ev.actors.iter().find(|a| a.name == b.actor);
        let rmse = a.and_then(|a| a.position_rmse_m);
        v.push(verdict(
            &format!("{}: position error RMS ≤ {} m", b.actor, b.max_m),
            rmse.is_some_and(|r| r <= b.max_m),
            format!(
                "{:?} m over {} samples (velocity error RMS {:?} m/s)",
                rmse,
                a.map_or(0, |a| a.tracked_samples),
                a.and_then(|a| a.velocity_rmse_m_s)
            ),
        ));
    }
    if let Some(max) = x.emergency_episodes_max {
        v.push(verdict(
            "EMERGENCY episodes for a hazard after start-up",
            emergency_episodes <= u64::from(max),
            format!("{emergency_episodes} (at most {max}; fault reactions are judged apart)"),
        ));
    }
    if let Some(within) = x.resume_within_s {
        let late: Vec<&Hold> = ev
            .holds
            .iter()
            .filter(|h| match (h.restart_safe_s, h.released_s) {
                (Some(s), Some(r)) => {
                    r - s > within
                        || (h.swing_demanded && h.resumed_s.is_none_or(|m| m - s > within + 0.2))
                }
                _ => false,
            })
            .collect();
        let unsafe_release: Vec<&Hold> = ev.holds.iter().filter(|h| !h.released_safe).collect();
        let resumed = ev
            .holds
            .iter()
            .any(|h| h.restart_safe_s.is_some() && h.released_s.is_some());
        v.push(verdict(
            &format!("released within {within} s of a restart becoming safe, never before"),
            resumed && late.is_empty() && unsafe_release.is_empty(),
            format!(
                "holds (braked, restart safe in truth from, released, moving again; s): {:?}",
                ev.holds
                    .iter()
                    .map(|h| (
                        h.braked_s,
                        h.restart_safe_s,
                        h.released_s,
                        h.resumed_s,
                        h.released_safe
                    ))
                    .collect::<Vec<_>>()
            ),
        ));
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_from_rest_hand_worked() {
        // 1.5 rad/s² up to 1 rad/s: the top rate after 0.667 s and 0.333 rad
        assert!((time_from_rest_s(0.24498, 1.5, 1.0) - 0.5715).abs() < 1e-3);
        assert!((time_from_rest_s(1.8151, 1.5, 1.0) - 2.1484).abs() < 1e-3);
        assert_eq!(time_from_rest_s(-0.1, 1.5, 1.0), 0.0);
    }

    /// The thesis machine's restart physics (1.5 rad/s², 1 rad/s, EMERGENCY at 1.5 s).
    fn physics() -> RestartPhysics {
        RestartPhysics {
            accel_max_rad_s2: 1.5,
            rate_max_rad_s: 1.0,
            emergency_ttc_s: 1.5,
            bucket_clearance_m: 0.3,
            predict_ahead_s: 1.0,
        }
    }

    fn scenario(path: &str) -> Scenario {
        Scenario::parse(
            &format!("name='t'\ndescription='t'\nduration_s=10\n[[actor]]\nname='w'\nkind='worker'\npath={path}\n"),
            "t",
        )
        .expect("scenario")
    }

    #[test]
    fn restart_truth_follows_the_worker() {
        let ph = physics();
        // 2 m out at 30° from the boom: unsafe; at 120°: safe; 6 m out: out of reach
        for (deg, safe) in [(30.0f32, false), (120.0, true)] {
            let a = deg.to_radians();
            let sc = scenario(&format!("[[0.0, {}, {}]]", 2.0 * a.cos(), 2.0 * a.sin()));
            assert_eq!(
                restart_safe_in_truth(&sc, 1.0, 0.0, 2.5, &ph),
                safe,
                "{deg}°"
            );
        }
        let sc = scenario("[[0.0, 6.0, 0.0]]");
        assert!(restart_safe_in_truth(&sc, 1.0, 0.0, 2.5, &ph));
        // walking into the path within the look-ahead: unsafe now already
        let sc = scenario("[[0.0, 4.0, 0.0], [2.0, 2.0, 0.0]]");
        assert!(!restart_safe_in_truth(&sc, 1.2, 0.0, 2.5, &ph));
    }

    fn row(t: f64, braking: bool, level: u8) -> TimelineRow {
        TimelineRow {
            t_s: t,
            swing_rad: 0.0,
            swing_rate_rad_s: if braking { 0.0 } else { 0.3 },
            braking,
            level,
            tip_m: [1.2, 0.0],
            reach_m: 1.8,
            links_m: [
                [0.25, 0.0, 0.55],
                [1.7, 0.0, 0.55],
                [1.7, 0.0, -0.3],
                [1.2, 0.0, -0.3],
            ],
        }
    }

    /// By hand: inside the upper structure's circle 0; 1.2 m behind the axis 0.4 out of it;
    /// 0.3 m beside the boom's line at x = 1.3 (1.33 m from the axis) 0.3; 2.5 m ahead on the arm's line 0.8 past its farthest
    /// point (the arm joint and bucket joint at x = 1.7).
    #[test]
    fn distance_to_the_machines_outline() {
        let r = row(0.0, false, 0);
        let d = |x: f32, y: f32| distance_to_machine_m(&r, 0.8, [x, y]);
        assert_eq!(d(0.3, 0.2), 0.0);
        assert!((d(-1.2, 0.0) - 0.4).abs() < 1e-6);
        assert!((d(1.3, 0.3) - 0.3).abs() < 1e-6);
        assert!((d(2.5, 0.0) - 0.8).abs() < 1e-6);
    }

    /// A worker 2 m out at 30° until 5 s, then gone far away: a hold from 2 s, released at
    /// 5.3 s, is "restart safe from 5.0 s", released 0.3 s after; a release at 4 s is into the
    /// hazard.
    #[test]
    fn holds_against_the_truth() {
        let ph = physics();
        let a = 30f32.to_radians();
        let (x, y) = (2.0 * a.cos(), 2.0 * a.sin());
        let sc = scenario(&format!(
            "[[0.0, {x}, {y}], [4.0, {x}, {y}], [4.0001, 20.0, 20.0]]"
        ));
        let tl = |release: f64| -> Vec<TimelineRow> {
            (0..80)
                .map(|k| {
                    let t = k as f64 * 0.1;
                    let braked = (2.0..release).contains(&t);
                    row(t, braked, if braked { 2 } else { 0 })
                })
                .collect()
        };
        let h = holds(&sc, &tl(5.3), 1.0, &ph);
        assert_eq!(h.len(), 1);
        // safe once the worker and his 1 s look-ahead are gone: from 4.0 s (the look-ahead
        // sees him leave at 3.0 s, but he is still there)
        assert!(
            (h[0].restart_safe_s.expect("safe") - 4.1).abs() < 0.051,
            "{h:?}"
        );
        assert!((h[0].released_s.expect("released") - 5.3).abs() < 0.051);
        assert!(h[0].released_safe);
        let early = holds(&sc, &tl(3.5), 1.0, &ph);
        assert!(!early[0].released_safe, "{early:?}");
        assert!(early[0].restart_safe_s.is_none());
    }

    /// The fresh-clone CI run that went red on 2026-12-16: a witnessed 79.5 ms pause of the
    /// VM at 15.66 s made the safety core brake for stale machine state; the brake was
    /// released 45 ms later, but the operator had stopped swinging at 15 s, so the swing never
    /// moved again. That is no late release; the same hold while the operator still asks for
    /// the swing is one.
    #[test]
    fn a_release_after_the_operator_stopped_swinging_needs_no_motion() {
        let toml = |stop: f32| {
            format!("name='t'\ndescription='t'\nduration_s=20\n[[machine.command]]\nt_s=6.0\nswing_rate_deg_s=23.0\n[[machine.command]]\nt_s={stop}\nswing_rate_deg_s=0.0\n[expect]\nresume_within_s=1.0\n")
        };
        for (stop, pass) in [(15.0f32, true), (19.0, false)] {
            let sc = Scenario::parse(&toml(stop), "t").expect("scenario");
            let hold = |braked: f64, safe: f64, released: f64, resumed: Option<f64>| Hold {
                braked_s: braked,
                restart_safe_s: Some(safe),
                released_s: Some(released),
                resumed_s: resumed,
                swing_demanded: sc.machine.swing_demanded_at(released as f32),
                released_safe: true,
            };
            let ev = Evidence {
                holds: vec![
                    hold(5.502, 10.704, 10.704, Some(10.804)),
                    hold(15.658, 15.658, 15.703, None),
                ],
                ..Evidence::default()
            };
            let v = verdicts(&sc, &ev, 1);
            let release = v
                .iter()
                .find(|v| v.name.starts_with("released within"))
                .expect("the release verdict");
            let want = if pass {
                crate::verdicts::Outcome::Pass
            } else {
                crate::verdicts::Outcome::Fail
            };
            assert_eq!(release.outcome, want, "stop at {stop} s: {release:?}");
        }
    }
}
