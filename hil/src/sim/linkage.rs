//! The simulator's own linkage model (issue 20, first step): the cylinders' pin-to-pin lengths
//! for given joint angles, computed in Cartesian coordinates from the machine file's dimensions,
//! independently of machine-model's kinematics (which the stack inverts with the law of cosines
//! of eq. 5-2..5-12). Each pin is placed in its link's frame and the cylinder length is the
//! distance between its two pins; the bucket's four-bar is closed by intersecting two circles.
//! Only the dimensions are shared with the stack, not the formulas, so an error in either shows
//! up in the cross-check test below instead of cancelling out.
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

use machine_model::config::Geometry;

/// The linkage dimensions, m and rad (f64: the model is the reference, not the product).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linkage {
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
    /// From the machine file's geometry.
    pub fn new(g: &Geometry) -> Self {
        let (b, a, k) = (&g.boom_cylinder, &g.arm_cylinder, &g.bucket_linkage);
        let f = f64::from;
        let rad = |d: f32| f64::from(d).to_radians();
        Self {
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
        }
    }

    /// The boom cylinder's pin-to-pin length at boom angle `boom_rad` (from the horizontal), m.
    pub fn boom_cylinder_m(&self, boom_rad: f64) -> f64 {
        let base = at([0.0, 0.0], self.fb, std::f64::consts::PI - self.alpha_b);
        let rod = at([0.0, 0.0], self.fg, boom_rad + self.beta_b);
        dist(base, rod)
    }

    /// The arm cylinder's pin-to-pin length at arm angle `arm_rad` (relative to the boom,
    /// negative over the joint range), m. It does not depend on the boom angle.
    pub fn arm_cylinder_m(&self, arm_rad: f64) -> f64 {
        let c = [0.0, 0.0];
        let base = at(c, self.hc, std::f64::consts::PI + self.alpha_a);
        let rod = at(c, self.ck, arm_rad - self.beta_a);
        dist(base, rod)
    }

    /// The bucket cylinder's pin-to-pin length at bucket angle `bucket_rad` (relative to the
    /// arm), m; None where the four-bar cannot close (the coupler and rocker do not meet, or
    /// meet only on the wrong side).
    pub fn bucket_cylinder_m(&self, bucket_rad: f64) -> Option<f64> {
        let d = [0.0, 0.0];
        let n = [-self.nd, 0.0];
        let l = at(n, self.ln, std::f64::consts::PI - self.beta_k);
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use machine_model::config::MachineConfig;
    use machine_model::kinematics::Kinematics;

    /// The cross-check of issue 20: over each joint's range in 0.25° steps, the simulator's
    /// Cartesian linkage and the stack's law-of-cosines kinematics give the same cylinder
    /// length within 1 mm, and the stack's angle from this model's length is within 0.05° of
    /// the angle put in.
    #[test]
    fn the_cartesian_linkage_agrees_with_the_stacks_kinematics_over_the_joint_ranges() {
        let cfg = MachineConfig::thesis_default().expect("machine");
        let kin = Kinematics::new(&cfg).expect("kinematics");
        let link = Linkage::new(&cfg.geometry);
        let limits = kin.limits_rad();
        let (mut worst_m, mut worst_deg) = ([0.0f64; 3], [0.0f64; 3]);
        for (j, lim) in limits.iter().enumerate() {
            let (lo, hi) = (f64::from(lim[0]), f64::from(lim[1]));
            let steps = ((hi - lo).to_degrees() / 0.25).ceil() as usize;
            for s in 0..=steps {
                let th = lo + (hi - lo) * s as f64 / steps as f64;
                let ours = match j {
                    0 => link.boom_cylinder_m(th),
                    1 => link.arm_cylinder_m(th),
                    _ => link
                        .bucket_cylinder_m(th)
                        .expect("the four-bar closes in its range"),
                };
                let theirs = f64::from(kin.pin_length(j, th as f32));
                worst_m[j] = worst_m[j].max((ours - theirs).abs());
                let back = match j {
                    0 => kin.boom_angle(ours as f32),
                    1 => kin.arm_angle(ours as f32),
                    _ => kin.bucket_angle(ours as f32),
                }
                .expect("the stack's angle of this length");
                let e = machine_model::math::wrap_pi(back - th as f32).abs();
                worst_deg[j] = worst_deg[j].max(f64::from(e).to_degrees());
            }
        }
        println!("largest differences (boom, arm, bucket): {worst_m:?} m, {worst_deg:?} deg");
        for j in 0..3 {
            assert!(
                worst_m[j] < 1e-3,
                "joint {j}: lengths differ by up to {} m",
                worst_m[j]
            );
            assert!(
                worst_deg[j] < 0.05,
                "joint {j}: angles differ by up to {}°",
                worst_deg[j]
            );
        }
    }

    /// By hand, boom: at θ_b = 44° the angle at F between the pins is 180 − 45 − 31 − 44 = 60°,
    /// so the length is √(0.175² + 0.576² − 2·0.175·0.576·cos 60°) = 0.511469 m (the same
    /// triangle as machine-model's eq. 5-2 test, reached here by coordinates).
    #[test]
    fn boom_by_hand() {
        let cfg = MachineConfig::thesis_default().expect("machine");
        let l = Linkage::new(&cfg.geometry).boom_cylinder_m(44f64.to_radians());
        assert!((l - 0.511_469).abs() < 1e-6, "{l}");
    }
}
