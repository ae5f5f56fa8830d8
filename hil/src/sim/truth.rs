//! The simulator's ground truth, from the scene and the machine as they are: each actor's
//! clearance to the arm (its smallest, when it first reached contact, what was left when the
//! machine stopped after the first EMERGENCY) and the ground cut per dig.

use super::ecu::BrakeReason;
use super::machine::MachineNow;
use super::scene::{BoxNow, Scene};
use serde::Serialize;

/// Per actor, the ground truth.
#[derive(Debug, Clone, Serialize, serde::Deserialize, Default)]
pub struct ActorTruth {
    /// Name.
    pub name: String,
    /// Smallest horizontal clearance between the actor and the arm (links and bucket), m.
    pub min_clearance_m: f32,
    /// When the clearance first reached zero, s.
    pub contact_s: Option<f64>,
    /// Clearance when the machine came to rest after the first EMERGENCY, m.
    pub clearance_at_stop_m: Option<f32>,
}

/// Horizontal clearance between a box and the arm: the links foot→P1→P2→tip as segments
/// widened by half the bucket width (`bucket_width_m`), m (≤ 0: contact).
pub fn clearance_m(b: &BoxNow, m: &MachineNow, bucket_width_m: f32) -> f32 {
    let mut best = f32::INFINITY;
    let corners = b.corners();
    for w in m.links_m.windows(2) {
        let (a, c) = ([w[0][0], w[0][1]], [w[1][0], w[1][1]]);
        // distance between the segment and the rectangle: min of segment points to the
        // rectangle and of the rectangle's corners to the segment, 0 when they cross
        for k in 0..=8 {
            let t = k as f32 / 8.0;
            let p = [a[0] + (c[0] - a[0]) * t, a[1] + (c[1] - a[1]) * t];
            best = best.min(b.distance_xy(p));
        }
        for q in corners {
            best = best.min(seg_dist(q, a, c));
        }
    }
    best - bucket_width_m / 2.0
}

fn seg_dist(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let ap = [p[0] - a[0], p[1] - a[1]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if l2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let d = [ap[0] - t * ab[0], ap[1] - t * ab[1]];
    (d[0] * d[0] + d[1] * d[1]).sqrt()
}

/// The ground truth being recorded over a run.
#[derive(Debug, Clone)]
pub struct Truth {
    /// Per actor, in the scenario's order.
    pub actors: Vec<ActorTruth>,
    /// This cycle's clearance per actor, m (for the timeline).
    pub clearance_m: Vec<f32>,
    bucket_width_m: f32,
    stopped_after_emergency: bool,
    dig_starts_s: Vec<f64>,
    cut_at_dig_start_m3: Vec<f64>,
    /// The dug cells after each dig (taken when the next one starts, the last at the run's
    /// end): (dig, cell centre, height), m.
    pub ground_after_digs: Vec<(usize, [f32; 2], f32)>,
    snapshots: usize,
}

impl Truth {
    /// For these actors and digs (start times, s).
    pub fn new(actor_names: &[String], dig_starts_s: Vec<f64>, bucket_width_m: f32) -> Self {
        Self {
            actors: actor_names
                .iter()
                .map(|n| ActorTruth {
                    name: n.clone(),
                    min_clearance_m: f32::MAX,
                    ..Default::default()
                })
                .collect(),
            clearance_m: Vec::with_capacity(actor_names.len()),
            bucket_width_m,
            stopped_after_emergency: false,
            cut_at_dig_start_m3: vec![0.0; dig_starts_s.len()],
            dig_starts_s,
            ground_after_digs: Vec::new(),
            snapshots: 0,
        }
    }

    /// One cycle at `t_s`: the scene's boxes against the machine `now`; `emergency_seen` once
    /// the ECU has had an EMERGENCY, `brake` what it applies.
    pub fn update(
        &mut self,
        t_s: f64,
        scene: &Scene,
        now: &MachineNow,
        emergency_seen: bool,
        brake: Option<BrakeReason>,
    ) {
        self.clearance_m.clear();
        for (b, a) in scene.boxes().iter().zip(self.actors.iter_mut()) {
            let c = clearance_m(b, now, self.bucket_width_m);
            self.clearance_m.push(c);
            a.min_clearance_m = a.min_clearance_m.min(c);
            if c <= 0.0 && a.contact_s.is_none() {
                a.contact_s = Some(t_s);
            }
        }
        if emergency_seen
            && !self.stopped_after_emergency
            && now.swing_rate_rad_s.abs() < 1e-3
            && matches!(brake, Some(BrakeReason::Commanded))
        {
            self.stopped_after_emergency = true;
            for (a, c) in self.actors.iter_mut().zip(&self.clearance_m) {
                a.clearance_at_stop_m = Some(*c);
            }
        }
        // the ground after dig k is the ground when dig k + 1 starts
        while let Some(&next) = self.dig_starts_s.get(self.snapshots + 1) {
            if t_s < next {
                break;
            }
            self.snapshot(scene);
        }
        for (s, cut) in self
            .dig_starts_s
            .iter()
            .zip(self.cut_at_dig_start_m3.iter_mut())
        {
            if t_s < *s {
                *cut = scene.cut_m3();
            }
        }
    }

    /// Records the dug cells as the ground after the next dig in line.
    fn snapshot(&mut self, scene: &Scene) {
        self.snapshots += 1;
        let k = self.snapshots;
        self.ground_after_digs
            .extend(scene.dug_cells().into_iter().map(|(c, z)| (k, c, z)));
    }

    /// At the run's end: the ground after the last dig (and any dig not followed by another).
    pub fn finish(&mut self, scene: &Scene) {
        while self.snapshots < self.dig_starts_s.len() {
            self.snapshot(scene);
        }
    }

    /// Ground removed per dig, m³, given the run's total cut.
    pub fn cut_per_dig_m3(&self, total_m3: f64) -> Vec<f64> {
        let c = &self.cut_at_dig_start_m3;
        (0..c.len())
            .map(|i| (c.get(i + 1).copied().unwrap_or(total_m3) - c[i]).max(0.0))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// By hand: the box's near edge is 0.75 m from the arm's line (y = 0), less half the
    /// bucket width; moved onto the line it touches.
    #[test]
    fn clearance_is_zero_when_the_bucket_touches() {
        let m = MachineNow {
            joint_rad: [0.0; 3],
            stroke_m: [0.0; 3],
            head_pa: [0.0; 3],
            rod_pa: [0.0; 3],
            swing_rad: 0.0,
            swing_rate_rad_s: 0.0,
            tip_m: [3.0, 0.0, 0.0],
            links_m: [
                [0.25, 0.0, 0.5],
                [1.5, 0.0, 1.0],
                [2.5, 0.0, 0.5],
                [3.0, 0.0, 0.0],
            ],
            dig_force_n: 0.0,
            bucket_held_m3: 0.0,
            braking: false,
        };
        let mut b = BoxNow {
            center_m: [2.0, 1.0],
            z0_m: 0.0,
            heading_rad: 0.0,
            half_m: [0.25, 0.25, 1.8],
            vel_m_s: [0.0; 2],
        };
        assert!((clearance_m(&b, &m, 0.381) - (0.75 - 0.381 / 2.0)).abs() < 1e-4);
        b.center_m = [2.0, 0.1];
        assert!(clearance_m(&b, &m, 0.381) < 0.0);
    }
}
