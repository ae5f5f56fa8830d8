//! The simulator's own model of the excavator's mechanism: the cylinders' pin-to-pin lengths
//! and strokes for given joint angles, the joint ranges where the mechanism stops (a cylinder at
//! the end of its travel, or the bucket's four-bar unable to close), the links' positions, and
//! the joint angles that put the bucket tip where the operator wants it. All computed in
//! Cartesian coordinates from the machine file's dimensions, independently of machine-model's
//! kinematics (which the stack inverts with the law of cosines of eq. 5-2..5-12): each pin is
//! placed in its link's frame and a cylinder's length is the distance between its two pins; the
//! four-bar and the two-link inverse are closed by intersecting circles. Only the dimensions are
//! shared with the stack, not the formulas, so an error in either shows up in the cross-check
//! test (`hil/tests/linkage_vs_stack.rs`) instead of cancelling out. This module must never
//! use machine-model's kinematics.
//!
//! Frames (the arm plane, x forward, y up; angles counter-clockwise, as machine-model reads
//! fig. 5.9, see `BoomCylinderMount`, `ArmCylinderMount`, `BucketLinkage`):
//! - boom: the boom foot F at the origin, the boom's centre line at `θ_b`; the base pin B at
//!   `π − α_b` (fixed on the upper structure), the rod pin G at `θ_b + β_b`;
//! - arm: at the arm joint C, the base pin H at `α_a` past the line back along the boom, the rod
//!   pin K at `β_a` before the arm's centre line (which is at `θ_b + θ_a`);
//! - bucket: in the arm's frame with the bucket joint D at the origin and the arm along +x, the
//!   rocker pivot N at `(−ND, 0)`, the cylinder base L at `π − β_k` from N, the bucket's link pin
//!   Q at `θ_k + α_k` from D, the rocker pin M where the rocker (NM, from N) and the coupler
//!   (PQ, from Q) meet, on the side where N, M, Q turn one way around D.

use machine_model::config::MachineConfig;
use std::f64::consts::PI;

/// Joint-angle step of the search for the mechanism's ends, rad (0.05°; the ends are then
/// bisected to 1e-9 rad).
const RANGE_SCAN_RAD: f64 = 0.05 * PI / 180.0;

/// Why the mechanism cannot be built from a machine file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinkageError {
    /// At the middle of its configured limits the joint's mechanism does not close or its
    /// cylinder is beyond its travel, so the simulator cannot find where the joint can move.
    #[error("the simulated {link} cannot be assembled at {angle_deg:.2}° (the middle of geometry.links.{link}.limits_deg): its cylinder would be {length_m:.4} m, outside cylinders.{link}'s travel {closed_m:.4}..{open_m:.4} m, or its four-bar does not close; check table 5.1's values and the cylinder's closed_length_m and stroke_m")]
    CannotAssemble {
        /// boom, arm or bucket.
        link: &'static str,
        /// The joint angle tried, degrees.
        angle_deg: f64,
        /// The cylinder length there (NaN if the four-bar does not close), m.
        length_m: f64,
        /// Retracted pin length, m.
        closed_m: f64,
        /// Extended pin length, m.
        open_m: f64,
    },
}

const LINKS: [&str; 3] = ["boom", "arm", "bucket"];

/// The mechanism's dimensions, m and rad (f64: the model is the reference, not the product),
/// and the joint ranges it allows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linkage {
    /// Boom foot: distance from the swing axis, height above the ground.
    foot_m: [f64; 2],
    /// Boom, arm and bucket (joint to tip) lengths.
    link_m: [f64; 3],
    /// Cylinders' retracted and extended pin lengths.
    travel_m: [[f64; 2]; 3],
    /// Where each joint stops, [low, high], rad.
    range_rad: [[f64; 2]; 3],
    fb: f64,
    fg: f64,
    alpha_b: f64,
    beta_b: f64,
    hc: f64,
    ck: f64,
    alpha_a: f64,
    beta_a: f64,
    ln: f64,
    nm: f64,
    pq: f64,
    dq: f64,
    nd: f64,
    beta_k: f64,
    alpha_k: f64,
}

type P = [f64; 2];

fn dir(a: f64) -> P {
    [a.cos(), a.sin()]
}

fn at(o: P, len: f64, a: f64) -> P {
    let d = dir(a);
    [o[0] + len * d[0], o[1] + len * d[1]]
}

fn dist(a: P, b: P) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// An angle in (−π, π].
fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(2.0 * PI);
    if w > PI {
        w - 2.0 * PI
    } else {
        w
    }
}

fn cross(o: P, a: P, b: P) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// The two points at distance `ra` from `a` and `rb` from `b`, if the circles meet.
fn circles(a: P, ra: f64, b: P, rb: f64) -> Option<[P; 2]> {
    let d = dist(a, b);
    if d.is_nan() || d <= 0.0 || d > ra + rb || d < (ra - rb).abs() {
        return None;
    }
    let along = (ra * ra - rb * rb + d * d) / (2.0 * d);
    let h = (ra * ra - along * along).max(0.0).sqrt();
    let u = [(b[0] - a[0]) / d, (b[1] - a[1]) / d];
    let m = [a[0] + along * u[0], a[1] + along * u[1]];
    Some([
        [m[0] - h * u[1], m[1] + h * u[0]],
        [m[0] + h * u[1], m[1] - h * u[0]],
    ])
}

impl Linkage {
    /// From the machine file: its dimensions, and the joint ranges found by moving each joint
    /// from the middle of its configured limits until the mechanism stops it.
    pub fn new(cfg: &MachineConfig) -> Result<Self, LinkageError> {
        let g = &cfg.geometry;
        let (b, a, k) = (&g.boom_cylinder, &g.arm_cylinder, &g.bucket_linkage);
        let f = f64::from;
        let rad = |d: f32| f64::from(d).to_radians();
        let cyl = cfg.cylinders.as_array();
        let travel = |j: usize| {
            let c = cyl[j];
            [f(c.closed_length_m), f(c.closed_length_m) + f(c.stroke_m)]
        };
        let links = [g.links.boom, g.links.arm, g.links.bucket];
        let mut l = Self {
            foot_m: [f(g.boom_foot_offset_m), f(g.boom_foot_height_m)],
            link_m: links.map(|l| f(l.length_m)),
            travel_m: [travel(0), travel(1), travel(2)],
            range_rad: [[0.0; 2]; 3],
            fb: f(b.foot_to_base_pin_m),
            fg: f(b.foot_to_rod_pin_m),
            alpha_b: rad(b.base_pin_angle_deg),
            beta_b: rad(b.rod_pin_angle_deg),
            hc: f(a.joint_to_base_pin_m),
            ck: f(a.joint_to_rod_pin_m),
            alpha_a: rad(a.base_pin_angle_deg),
            beta_a: rad(a.rod_pin_angle_deg),
            ln: f(k.pivot_to_cylinder_base_m),
            nm: f(k.rocker_m),
            pq: f(k.coupler_m),
            dq: f(k.bucket_link_m),
            nd: f(k.pivot_to_bucket_joint_m),
            beta_k: rad(k.pivot_angle_deg),
            alpha_k: rad(k.bucket_link_angle_deg),
        };
        for j in 0..3 {
            let mid = 0.5 * (rad(links[j].limits_deg[0]) + rad(links[j].limits_deg[1]));
            if !l.movable(j, mid) {
                return Err(LinkageError::CannotAssemble {
                    link: LINKS[j],
                    angle_deg: mid.to_degrees(),
                    length_m: l.cylinder_m(j, mid).unwrap_or(f64::NAN),
                    closed_m: l.travel_m[j][0],
                    open_m: l.travel_m[j][1],
                });
            }
            l.range_rad[j] = [l.stop(j, mid, -1.0), l.stop(j, mid, 1.0)];
        }
        Ok(l)
    }

    /// Cylinder `j`'s (boom, arm, bucket) pin-to-pin length at joint angle `q_rad`, m.
    pub fn cylinder_m(&self, j: usize, q_rad: f64) -> Option<f64> {
        match j {
            0 => Some(self.boom_cylinder_m(q_rad)),
            1 => Some(self.arm_cylinder_m(q_rad)),
            _ => self.bucket_cylinder_m(q_rad),
        }
    }

    /// Whether joint `j` can be at `q_rad`: the mechanism closes and the cylinder is within
    /// its travel; and, for boom and arm, the cylinder's pins are on the side of the joint
    /// they are built on (the cylinder never passes through the joint: that is a lock).
    fn movable(&self, j: usize, q_rad: f64) -> bool {
        let [closed, open] = self.travel_m[j];
        let side_ok = match j {
            0 => cross([0.0, 0.0], self.boom_rod_pin(q_rad), self.boom_base_pin()) > 0.0,
            1 => cross([0.0, 0.0], self.arm_rod_pin(q_rad), self.arm_base_pin()) > 0.0,
            _ => true,
        };
        side_ok
            && self
                .cylinder_m(j, q_rad)
                .is_some_and(|len| (closed..=open).contains(&len))
    }

    /// Moves joint `j` from `from_rad` in direction `sign` until the mechanism stops it; the
    /// last angle where it can be, rad.
    fn stop(&self, j: usize, from_rad: f64, sign: f64) -> f64 {
        let mut ok = from_rad;
        let mut bad = from_rad;
        for _ in 0..(2.0 * PI / RANGE_SCAN_RAD) as usize {
            let next = ok + sign * RANGE_SCAN_RAD;
            if !self.movable(j, next) {
                bad = next;
                break;
            }
            ok = next;
        }
        for _ in 0..40 {
            let mid = 0.5 * (ok + bad);
            if self.movable(j, mid) {
                ok = mid;
            } else {
                bad = mid;
            }
        }
        ok
    }

    /// Where each joint stops, [low, high] per joint (boom, arm, bucket), rad.
    pub fn range_rad(&self) -> [[f64; 2]; 3] {
        self.range_rad
    }

    /// The LVDT strokes (extension from retracted) at joint angles `q_rad`, m; None for a
    /// pose the mechanism cannot take.
    pub fn strokes_m(&self, q_rad: [f64; 3]) -> Option<[f64; 3]> {
        let mut s = [0.0; 3];
        for (j, slot) in s.iter_mut().enumerate() {
            *slot = self.cylinder_m(j, q_rad[j])? - self.travel_m[j][0];
        }
        Some(s)
    }

    /// The boom foot F, the arm joint C (P1), the bucket joint D (P2) and the bucket tip
    /// (P3-1) in the arm plane: distance from the swing axis and height above the ground, m.
    pub fn arm_plane_points(&self, q_rad: [f64; 3]) -> [[f64; 2]; 4] {
        let f = self.foot_m;
        let c = at(f, self.link_m[0], q_rad[0]);
        let d = at(c, self.link_m[1], q_rad[0] + q_rad[1]);
        let tip = at(d, self.link_m[2], q_rad[0] + q_rad[1] + q_rad[2]);
        [f, c, d, tip]
    }

    /// [`Self::arm_plane_points`] turned by the swing angle into the machine frame (x forward
    /// at zero swing, y left, z up from the ground), m.
    pub fn machine_points(&self, q_rad: [f64; 3], swing_rad: f64) -> [[f64; 3]; 4] {
        let (s, c) = swing_rad.sin_cos();
        self.arm_plane_points(q_rad).map(|[r, z]| [r * c, r * s, z])
    }

    /// Joint angles that put the bucket tip at distance `r_m` from the swing axis and height
    /// `z_m` above the ground with the bucket (joint to tip) at absolute angle `phi_rad`, the
    /// arm folded under the boom as it hangs; each clamped to where the mechanism stops. A tip
    /// out of reach gets the boom and arm stretched towards it.
    pub fn tip_inverse(&self, r_m: f64, z_m: f64, phi_rad: f64) -> [f64; 3] {
        let f = self.foot_m;
        let wrist = at([r_m, z_m], self.link_m[2], phi_rad + PI);
        let toward = (wrist[1] - f[1]).atan2(wrist[0] - f[0]);
        let (boom, arm) = match circles(f, self.link_m[0], wrist, self.link_m[1]) {
            Some(elbows) => elbows
                .into_iter()
                .map(|c| {
                    let b = (c[1] - f[1]).atan2(c[0] - f[0]);
                    let a = wrap((wrist[1] - c[1]).atan2(wrist[0] - c[0]) - b);
                    (b, a)
                })
                .find(|(_, a)| *a <= 0.0)
                .unwrap_or((toward, 0.0)),
            None => (toward, 0.0),
        };
        let clamp = |v: f64, j: usize| v.clamp(self.range_rad[j][0], self.range_rad[j][1]);
        let (arm, boom) = (clamp(arm, 1), clamp(boom, 0));
        [boom, arm, clamp(wrap(phi_rad - boom - arm), 2)]
    }

    fn boom_base_pin(&self) -> P {
        at([0.0, 0.0], self.fb, PI - self.alpha_b)
    }

    fn boom_rod_pin(&self, boom_rad: f64) -> P {
        at([0.0, 0.0], self.fg, boom_rad + self.beta_b)
    }

    fn arm_base_pin(&self) -> P {
        at([0.0, 0.0], self.hc, PI + self.alpha_a)
    }

    fn arm_rod_pin(&self, arm_rad: f64) -> P {
        at([0.0, 0.0], self.ck, arm_rad - self.beta_a)
    }

    /// The boom cylinder's pin-to-pin length at boom angle `boom_rad` (from the horizontal), m.
    pub fn boom_cylinder_m(&self, boom_rad: f64) -> f64 {
        dist(self.boom_base_pin(), self.boom_rod_pin(boom_rad))
    }

    /// The arm cylinder's pin-to-pin length at arm angle `arm_rad` (relative to the boom,
    /// negative over the joint range), m. It does not depend on the boom angle.
    pub fn arm_cylinder_m(&self, arm_rad: f64) -> f64 {
        dist(self.arm_base_pin(), self.arm_rod_pin(arm_rad))
    }

    /// The bucket cylinder's pin-to-pin length at bucket angle `bucket_rad` (relative to the
    /// arm), m; None where the four-bar cannot close (the coupler and rocker do not meet, or
    /// meet only on the wrong side).
    pub fn bucket_cylinder_m(&self, bucket_rad: f64) -> Option<f64> {
        let d = [0.0, 0.0];
        let n = [-self.nd, 0.0];
        let l = at(n, self.ln, PI - self.beta_k);
        let q = at(d, self.dq, bucket_rad + self.alpha_k);
        let [m1, m2] = circles(n, self.nm, q, self.pq)?;
        // N → M → Q turn clockwise around D (D→M is D→N turned by −α, D→Q by −(α + β))
        let fits = |m: P| cross(d, n, m) <= 0.0 && cross(d, m, q) <= 0.0;
        let m = match (fits(m1), fits(m2)) {
            (true, false) => m1,
            (false, true) => m2,
            _ => return None,
        };
        Some(dist(l, m))
    }

    /// The cylinder forces (boom, arm, bucket; N, positive pushing) that hold the mechanism
    /// at joint angles `q_rad` against `tip_force_n` acting on the bucket tip (arm plane:
    /// outwards from the swing axis, up), by virtual work: the force's moment about joint j,
    /// `τ_j = (tip − joint_j) × F` (the tip turns about joint j when q_j alone moves), balances
    /// the cylinder's `f_j · dL_j/dq_j` (the length's rate from [`Self::cylinder_m`], through
    /// the four-bar for the bucket). None where a cylinder's length does not change with its
    /// joint (a lock) or the mechanism does not close.
    pub fn cylinder_forces_n(&self, q_rad: [f64; 3], tip_force_n: [f64; 2]) -> Option<[f64; 3]> {
        const H: f64 = 1e-6;
        let p = self.arm_plane_points(q_rad);
        let tip = p[3];
        let mut f = [0.0; 3];
        for (j, slot) in f.iter_mut().enumerate() {
            let lever = [tip[0] - p[j][0], tip[1] - p[j][1]];
            let moment = lever[0] * tip_force_n[1] - lever[1] * tip_force_n[0];
            let rate =
                (self.cylinder_m(j, q_rad[j] + H)? - self.cylinder_m(j, q_rad[j] - H)?) / (2.0 * H);
            if rate.abs() < 1e-6 {
                return None;
            }
            *slot = -moment / rate;
        }
        Some(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn linkage() -> Linkage {
        Linkage::new(&MachineConfig::thesis_default().expect("machine")).expect("linkage")
    }

    /// The cylinder forces balance the tip force by work, not by the lever arms the statics
    /// use: moving each joint a little, the cylinders' work `f_j ΔL_j` plus the tip force's
    /// work on the tip's displacement (positions from the forward model) is zero.
    #[test]
    fn cylinder_forces_balance_the_tip_force_by_work() {
        let l = linkage();
        let r = l.range_rad();
        let f_tip = [2_500.0, -1_200.0];
        for k in 1..10 {
            let t = f64::from(k) / 10.0;
            let q = [0, 1, 2].map(|j| r[j][0] + t * (r[j][1] - r[j][0]));
            let f = l.cylinder_forces_n(q, f_tip).expect("statics");
            for j in 0..3 {
                let h = 1e-5;
                let mut up = q;
                up[j] += h;
                let mut down = q;
                down[j] -= h;
                let d_len =
                    l.cylinder_m(j, up[j]).expect("len") - l.cylinder_m(j, down[j]).expect("len");
                let (a, b) = (l.arm_plane_points(up)[3], l.arm_plane_points(down)[3]);
                let tip_work = f_tip[0] * (a[0] - b[0]) + f_tip[1] * (a[1] - b[1]);
                let work = f[j] * d_len + tip_work;
                assert!(
                    work.abs() < 1e-6 * tip_work.abs().max(1e-3),
                    "joint {j} at {t}: cylinder {} N over {d_len} m, tip work {tip_work}",
                    f[j]
                );
            }
        }
    }

    /// By hand, boom: at θ_b = 44° the angle at F between the pins is 180 − 45 − 31 − 44 = 60°,
    /// so the length is √(0.175² + 0.576² − 2·0.175·0.576·cos 60°) = 0.511469 m.
    #[test]
    fn boom_by_hand() {
        let l = linkage().boom_cylinder_m(44f64.to_radians());
        assert!((l - 0.511_469).abs() < 1e-6, "{l}");
    }

    /// By hand, forward: boom level, arm straight down, bucket pointing back towards the
    /// machine: C = F + (1.4605, 0), D = C − (0, 0.86995), tip = D − (0.61595, 0).
    #[test]
    fn forward_by_hand() {
        let l = linkage();
        let [f, c, d, tip] = l.arm_plane_points([0.0, -PI / 2.0, -PI / 2.0]);
        let near =
            |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6;
        assert!(near(f, [0.25, 0.55]), "{f:?}");
        assert!(near(c, [1.7105, 0.55]), "{c:?}");
        assert!(near(d, [1.7105, 0.55 - 0.86995]), "{d:?}");
        assert!(near(tip, [1.7105 - 0.61595, 0.55 - 0.86995]), "{tip:?}");
        let p = l.machine_points([0.0, -PI / 2.0, -PI / 2.0], PI / 2.0);
        assert!(
            p[1][0].abs() < 1e-6 && (p[1][1] - 1.7105).abs() < 1e-6,
            "{:?}",
            p[1]
        );
    }

    /// The inverse puts the tip where it was asked (checked with the forward model, whose own
    /// truth is the hand calculation above), for reachable tips over the digging area.
    #[test]
    fn tip_inverse_reaches_the_tip() {
        let l = linkage();
        for (r, z, phi) in [
            (2.35, -0.25, -80.0),
            (1.65, -0.15, -120.0),
            (2.05, 0.55, -100.0),
        ] {
            let q = l.tip_inverse(r, z, f64::to_radians(phi));
            let tip = l.arm_plane_points(q)[3];
            assert!(
                (tip[0] - r).abs() < 1e-6 && (tip[1] - z).abs() < 1e-6,
                "{q:?} {tip:?}"
            );
            let abs = q.iter().sum::<f64>().to_degrees();
            assert!((abs - phi).abs() < 1e-6, "{abs}");
        }
    }

    /// The joint ranges are where the cylinders run out of travel: at each end, one cylinder
    /// is fully retracted or fully extended (the shipped file's bucket does not reach a
    /// four-bar lock before its cylinder's end).
    #[test]
    fn the_ranges_end_where_a_cylinder_runs_out_of_travel() {
        let l = linkage();
        for j in 0..3 {
            for end in l.range_rad()[j] {
                let len = l.cylinder_m(j, end).expect("closes at its end");
                let [closed, open] = l.travel_m[j];
                let gap = (len - closed).abs().min((len - open).abs());
                assert!(gap < 1e-6, "joint {j} at {}°: {len} m", end.to_degrees());
            }
        }
    }

    #[test]
    fn a_cylinder_too_short_for_the_mechanism_is_refused() {
        let text = machine_model::config::DEFAULT_MACHINE_TOML
            .replace("closed_length_m = 0.4238", "closed_length_m = 0.8");
        // machine-model's own check refuses this file too; the simulator must not rely on it
        let mut cfg = MachineConfig::thesis_default().expect("machine");
        cfg.cylinders.boom.closed_length_m = 0.8;
        assert!(MachineConfig::from_toml(&text, "t").is_ok());
        let e = Linkage::new(&cfg).unwrap_err().to_string();
        assert!(
            e.contains("simulated boom") && e.contains("closed_length_m"),
            "{e}"
        );
    }
}
