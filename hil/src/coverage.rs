//! The detection coverage grid (ISO 16001's way of testing an object detection system): a
//! worker-sized test body is placed, one position at a time, on rings around the machine and
//! radial lines every few degrees, and each position says whether the stack confirmed a track on
//! it, how long after the body arrived, and how far from the body's centre. A scenario asks for
//! it with `[coverage]`; [`CoverageGrid::test_body`] turns that into an actor that jumps from
//! position to position, [`evaluate`] reads the recorded safety status against it, and
//! `coverage.png` draws the result from above (`crate::plots::coverage`).

use crate::scenario::{Actor, ActorKind};
use crate::status::StatusSummary;
use serde::{Deserialize, Serialize};

/// Name of the test body the grid adds to the scenario's actors.
pub const TEST_BODY: &str = "test body";

/// Where the test body goes (`[coverage]` in a scenario).
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CoverageGrid {
    /// Ring radii from the swing axis, m.
    pub rings_m: Vec<f32>,
    /// Angle between the radial lines, deg.
    pub bearing_step_deg: f32,
    /// Time the body stands at each position, s.
    pub dwell_s: f32,
    /// When the first position is taken (after the machine's start-up), s.
    pub start_s: f32,
}

/// One position's result.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PositionResult {
    /// Ring, m.
    pub ring_m: f32,
    /// Bearing, deg (counter-clockwise from the machine's x axis).
    pub bearing_deg: f32,
    /// The body's centre, machine frame, m.
    pub x_m: f32,
    /// m.
    pub y_m: f32,
    /// A confirmed track on the body while it stood there.
    pub detected: bool,
    /// From the body's arrival to the first confirmed track on it, s.
    pub time_to_confirm_s: Option<f64>,
    /// Distance of the confirmed track from the body's centre, RMS over the dwell, m.
    pub position_error_m: Option<f64>,
}

impl CoverageGrid {
    /// What is wrong with the grid's values, if anything: (key, why).
    pub fn invalid(&self) -> Option<(&'static str, &'static str)> {
        if self.rings_m.is_empty() || self.rings_m.iter().any(|r| !(*r >= 0.5 && *r <= 30.0)) {
            return Some(("coverage.rings_m", "at least one ring, each in [0.5, 30] m"));
        }
        if !(self.bearing_step_deg >= 1.0 && self.bearing_step_deg <= 180.0) {
            return Some(("coverage.bearing_step_deg", "in [1, 180] deg"));
        }
        if !(self.dwell_s >= 0.5 && self.dwell_s <= 30.0) {
            return Some(("coverage.dwell_s", "in [0.5, 30] s"));
        }
        if !(self.start_s >= 0.0 && self.start_s <= 60.0) || self.positions().len() > 2000 {
            return Some((
                "coverage.start_s",
                "in [0, 60] s, and at most 2000 positions in all",
            ));
        }
        None
    }

    /// Every position (ring, bearing deg, x, y), ring by ring from the inside; on a ring the
    /// lines are visited a quarter turn or more apart (line k·s mod n, s the first step from
    /// n/4 on that shares no factor with n: 7 of 24 at 15°), so that consecutive positions are
    /// metres apart and the track of the last one, coasting until it is deleted, is not taken
    /// for this one.
    pub fn positions(&self) -> Vec<(f32, f32, [f32; 2])> {
        let lines = (360.0 / self.bearing_step_deg).round().max(1.0) as usize;
        let gcd = |mut a: usize, mut b: usize| {
            while b != 0 {
                (a, b) = (b, a % b);
            }
            a
        };
        let step = (lines / 4..=lines)
            .find(|&s| s > 0 && gcd(s, lines) == 1)
            .unwrap_or(1);
        let mut out = Vec::with_capacity(self.rings_m.len() * lines);
        for &r in &self.rings_m {
            for i in 0..lines {
                let k = (i * step) % lines;
                let b = k as f32 * self.bearing_step_deg;
                let (s, c) = b.to_radians().sin_cos();
                out.push((r, b, [r * c, r * s]));
            }
        }
        out
    }

    /// When the body arrives at position `k`, s.
    pub fn arrival_s(&self, k: usize) -> f32 {
        self.start_s + k as f32 * self.dwell_s
    }

    /// The run's length: every position's dwell after the start, plus one dwell, s.
    pub fn duration_s(&self) -> f64 {
        f64::from(self.arrival_s(self.positions().len() + 1))
    }

    /// The test body: a worker who stands at each position for the dwell and moves to the next
    /// in 1 ms (before the start: far away, outside the sensor's region of interest).
    pub fn test_body(&self) -> Actor {
        let mut path = vec![[0.0, 40.0, 40.0], [self.start_s - 0.001, 40.0, 40.0]];
        for (k, (_, _, p)) in self.positions().into_iter().enumerate() {
            let t = self.arrival_s(k);
            path.push([t, p[0], p[1]]);
            path.push([t + self.dwell_s - 0.001, p[0], p[1]]);
        }
        Actor {
            name: TEST_BODY.into(),
            kind: ActorKind::Worker,
            size_m: None,
            path,
            heading_deg: 0.0,
            reflectivity: 60,
            repeat: false,
        }
    }
}

/// Each position's result from the recorded safety status: the confirmed tracks within
/// `match_radius_m` of the body's centre while it stood there (times from `start_ns`, the
/// simulator's start on the monotonic clock).
pub fn evaluate(
    grid: &CoverageGrid,
    st: &StatusSummary,
    start_ns: u64,
    match_radius_m: f32,
) -> Vec<PositionResult> {
    let tentative = ipc_schema::msg::TrackState::Tentative as u8;
    grid.positions()
        .into_iter()
        .enumerate()
        .map(|(k, (ring_m, bearing_deg, p))| {
            let t0 = f64::from(grid.arrival_s(k));
            let t1 = t0 + f64::from(grid.dwell_s);
            let mut first = None;
            let (mut e2, mut n) = (0.0f64, 0u32);
            for tr in &st.tracks {
                let t = (tr.tov_ns as f64 - start_ns as f64) * 1e-9;
                if tr.state == tentative || t < t0 || t >= t1 {
                    continue;
                }
                let d = (tr.x_m - p[0]).hypot(tr.y_m - p[1]);
                if d <= match_radius_m {
                    first.get_or_insert(t - t0);
                    e2 += f64::from(d * d);
                    n += 1;
                }
            }
            PositionResult {
                ring_m,
                bearing_deg,
                x_m: p[0],
                y_m: p[1],
                detected: first.is_some(),
                time_to_confirm_s: first,
                position_error_m: (n > 0).then(|| (e2 / f64::from(n)).sqrt()),
            }
        })
        .collect()
}

/// `coverage.csv`: one line per position.
pub fn to_csv(rows: &[PositionResult]) -> String {
    let mut s =
        String::from("ring_m,bearing_deg,x_m,y_m,detected,time_to_confirm_s,position_error_m\n");
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.3}"));
    for r in rows {
        s.push_str(&format!(
            "{},{},{:.3},{:.3},{},{},{}\n",
            r.ring_m,
            r.bearing_deg,
            r.x_m,
            r.y_m,
            u8::from(r.detected),
            opt(r.time_to_confirm_s),
            opt(r.position_error_m)
        ));
    }
    s
}

/// The positions not detected, as "ring m @ bearing°" (the blind zones).
pub fn blind_spots(rows: &[PositionResult]) -> Vec<String> {
    rows.iter()
        .filter(|r| !r.detected)
        .map(|r| format!("{} m @ {}°", r.ring_m, r.bearing_deg))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::status::TrackSample;

    fn grid() -> CoverageGrid {
        CoverageGrid {
            rings_m: vec![1.0, 3.0],
            bearing_step_deg: 90.0,
            dwell_s: 2.0,
            start_s: 4.0,
        }
    }

    /// By hand: two rings × four bearings, ring by ring (four lines: step 1, in order); the body
    /// at (0, 3) from 4 + 5 × 2 = 14 s to 16 s; the run ends a dwell after the last (4 + 9 × 2 =
    /// 22 s). At 15° the lines go 0, 105, 210, 315, 60, …°: every one once, 105° apart.
    #[test]
    fn positions_and_the_test_bodys_path() {
        let g = grid();
        let p = g.positions();
        assert_eq!(p.len(), 8);
        assert_eq!((p[5].0, p[5].1), (3.0, 90.0));
        assert!(p[5].2[0].abs() < 1e-6 && (p[5].2[1] - 3.0).abs() < 1e-6);
        assert_eq!(g.arrival_s(5), 14.0);
        assert_eq!(g.duration_s(), 22.0);
        let a = g.test_body();
        let (at, _, _) = a.at(15.0);
        assert!(at[0].abs() < 1e-3 && (at[1] - 3.0).abs() < 1e-3, "{at:?}");
        let (before, _, _) = a.at(1.0);
        assert!(before[0] > 30.0, "far away before the start: {before:?}");
        assert!(g.invalid().is_none());
        let bad = CoverageGrid {
            dwell_s: 0.1,
            ..grid()
        };
        assert_eq!(bad.invalid().map(|b| b.0), Some("coverage.dwell_s"));
        let fine = CoverageGrid {
            rings_m: vec![2.0],
            bearing_step_deg: 15.0,
            ..grid()
        };
        let b: Vec<f32> = fine.positions().iter().map(|p| p.1).collect();
        assert_eq!(&b[..5], &[0.0, 105.0, 210.0, 315.0, 60.0]);
        let mut all = b.clone();
        all.sort_by(f32::total_cmp);
        all.dedup();
        assert_eq!(all.len(), 24);
    }

    fn sample(t_s: f64, id: u32, state: u8, x: f32, y: f32) -> TrackSample {
        TrackSample {
            t_s,
            tov_ns: (t_s * 1e9) as u64,
            id,
            state,
            x_m: x,
            y_m: y,
            ..Default::default()
        }
    }

    /// A confirmed track 0.2 m from the body at (3, 0) from 0.5 s after its arrival: detected,
    /// 0.5 s, 0.2 m; a tentative one at (0, 3) does not count; nothing at the rest.
    #[test]
    fn positions_are_judged_from_the_confirmed_tracks() {
        let g = grid();
        let confirmed = ipc_schema::msg::TrackState::Confirmed as u8;
        let tentative = ipc_schema::msg::TrackState::Tentative as u8;
        let st = StatusSummary {
            tracks: vec![
                sample(12.5, 1, confirmed, 3.2, 0.0),
                sample(13.0, 1, confirmed, 3.2, 0.0),
                sample(15.0, 2, tentative, 0.0, 3.0),
            ],
            ..Default::default()
        };
        let r = evaluate(&g, &st, 0, 1.0);
        let at = |ring: f32, b: f32| {
            r.iter()
                .find(|p| p.ring_m == ring && p.bearing_deg == b)
                .expect("position")
        };
        let hit = at(3.0, 0.0);
        assert!(hit.detected);
        assert!((hit.time_to_confirm_s.expect("t") - 0.5).abs() < 1e-6);
        assert!((hit.position_error_m.expect("e") - 0.2).abs() < 1e-6);
        assert!(!at(3.0, 90.0).detected);
        assert_eq!(r.iter().filter(|p| p.detected).count(), 1);
        assert_eq!(blind_spots(&r).len(), 7);
        assert!(to_csv(&r)
            .lines()
            .nth(5)
            .expect("line")
            .starts_with("3,0,3.000,0.000,1,0.500,0.200"));
    }
}
