//! Excavator kinematics (thesis 5.2.2.1, fig. 4.8, fig. 5.9-5.10, table 5.1): cylinder lengths
//! ↔ joint angles, forward kinematics of the main points, and the Jacobian of eq. (4-13).
//!
//! ## Conventions and the corrections to the printed equations
//! - Angles: `θ_b` boom from the horizontal, `θ_a` arm relative to the boom, `θ_k` bucket
//!   relative to the arm (eq. 5-13, 5-14 sum them), radians; joint limits from the machine file
//!   (boom −29..79°, arm −155..−59°, bucket −157..−11°).
//! - Boom, eq. (5-2), (5-3): the law of cosines needs `2·FB·FG` in the denominator (printed
//!   `2·FB·FB`): `Φ_b = acos((FB² + FG² − S_b²)/(2·FB·FG))`, `θ_b = π − β_b − α_b − Φ_b`.
//! - Arm, eq. (5-4), (5-5): `Φ_a = acos((S_a² − HC² − CK²)/(2·HC·CK))` and
//!   `2π − β_a − α_a − Φ_a` give the *magnitude* of the arm angle (59°..155° over the joint
//!   range, which is exactly the table's limits); the arm angle is its negative.
//! - Bucket, eq. (5-6)..(5-12): `β_4` in (5-7) is table 5.1's `β_k`; `NP`, which table 5.1
//!   does not list, is the rocker `NM` (the four-bar is N-M(=P)-Q-D with ground link ND,
//!   rocker NM, coupler PQ, bucket link DQ); (5-9) divides by `2·ND·k1` (printed `2·FB·k1`).
//!   With these readings the table's dimensions map a cylinder length of 0.44..0.72 m
//!   monotonically onto −11°..−157°, the bucket's joint range — the check that they are right.
//! - Cylinder length = retracted pin length + LVDT stroke, the retracted length and the stroke
//!   from the machine file's cylinders (`cylinders.*.closed_length_m`, `stroke_m`); the thesis
//!   gives neither, the shipped values are table 5.1's pin lengths at the joint limits.
//!   [`Kinematics::new`] refuses a machine whose joint limits ask for pin lengths the cylinder
//!   cannot reach (the limits must lie inside the mechanism's travel).
//! - Points in the arm plane: `r` horizontal distance from the swing axis (boom foot at `d`,
//!   fig. 4.8), `h` height relative to the boom foot. P1 arm joint, P2 bucket joint, P3-1
//!   bucket tip, P3-2 bucket midpoint (ASSUMPTION: half the bucket link along it).

use crate::config::MachineConfig;
use nalgebra::SMatrix;

/// Joint angles, rad.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointAngles {
    /// Boom, from the horizontal.
    pub boom_rad: f32,
    /// Arm, relative to the boom.
    pub arm_rad: f32,
    /// Bucket, relative to the arm.
    pub bucket_rad: f32,
}

impl JointAngles {
    /// As an array (boom, arm, bucket).
    pub fn as_array(&self) -> [f32; 3] {
        [self.boom_rad, self.arm_rad, self.bucket_rad]
    }
    /// From an array (boom, arm, bucket).
    pub fn from_array(a: [f32; 3]) -> Self {
        Self {
            boom_rad: a[0],
            arm_rad: a[1],
            bucket_rad: a[2],
        }
    }
}

/// The main points of fig. 4.8 as (horizontal distance from the swing axis, height above the
/// boom foot), m: P1, P2, P3-1 (tip), P3-2 (bucket middle).
pub type MainPoints = [[f32; 2]; 4];

/// Why a stroke or geometry was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// The stroke gives a cylinder length the linkage cannot have (acos out of domain).
    #[error("{link} stroke {stroke_m} m is outside what the linkage allows ({min_m}..={max_m} m)")]
    StrokeOutOfRange {
        /// boom, arm or bucket.
        link: &'static str,
        /// The stroke.
        stroke_m: f32,
        /// Smallest valid stroke.
        min_m: f32,
        /// Largest valid stroke.
        max_m: f32,
    },
    /// The configured joint limits need pin lengths outside the cylinder's travel.
    #[error("{link}: the joint limits need pin lengths {needed_min_m}..{needed_max_m} m, the cylinder travels {closed_m}..{open_m} m (closed_length_m + stroke_m); check table 5.1's values, the joint limits and the cylinder's datasheet")]
    GeometryInconsistent {
        /// boom, arm or bucket.
        link: &'static str,
        /// Shortest pin length the joint limits need, m.
        needed_min_m: f32,
        /// Longest pin length the joint limits need, m.
        needed_max_m: f32,
        /// The cylinder's retracted pin length, m.
        closed_m: f32,
        /// The cylinder's extended pin length, m.
        open_m: f32,
    },
}

fn acos_checked(c: f32) -> Option<f32> {
    if c.is_finite() && (-1.0..=1.0).contains(&c) {
        Some(libm::acosf(c))
    } else {
        None
    }
}

const PI: f32 = core::f32::consts::PI;

/// The kinematics of one machine (all constants from its config, derived once). The private
/// fields carry table 5.1's letters so that each formula reads as its equation; the config's
/// named fields they come from are in [`Kinematics::new`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    len_m: [f32; 3],
    limits_rad: [[f32; 2]; 3],
    d_m: f32,
    /// Boom-foot pin height above the ground, m.
    foot_h_m: f32,
    fb: f32,
    fg: f32,
    hc: f32,
    ck: f32,
    ln: f32,
    nm: f32,
    pq: f32,
    dq: f32,
    nd: f32,
    a_b: f32,
    b_b: f32,
    a_a: f32,
    b_a: f32,
    a_k: f32,
    b_k: f32,
    /// Retracted pin length (stroke 0) per cylinder, m.
    retracted_m: [f32; 3],
    /// Largest valid stroke per cylinder, m.
    stroke_max_m: [f32; 3],
}

const LINKS: [&str; 3] = ["boom", "arm", "bucket"];

impl Kinematics {
    /// Derives the kinematics from a validated machine config.
    pub fn new(cfg: &MachineConfig) -> Result<Self, KinematicsError> {
        let g = &cfg.geometry;
        let (b, a, bk) = (&g.boom_cylinder, &g.arm_cylinder, &g.bucket_linkage);
        let l = g.links.as_array();
        let mut k = Self {
            len_m: [l[0].length_m, l[1].length_m, l[2].length_m],
            limits_rad: l.map(|x| [x.limits_deg[0].to_radians(), x.limits_deg[1].to_radians()]),
            d_m: g.boom_foot_offset_m,
            foot_h_m: g.boom_foot_height_m,
            fb: b.foot_to_base_pin_m,
            fg: b.foot_to_rod_pin_m,
            hc: a.joint_to_base_pin_m,
            ck: a.joint_to_rod_pin_m,
            ln: bk.pivot_to_cylinder_base_m,
            nm: bk.rocker_m,
            pq: bk.coupler_m,
            dq: bk.bucket_link_m,
            nd: bk.pivot_to_bucket_joint_m,
            a_b: b.base_pin_angle_deg.to_radians(),
            b_b: b.rod_pin_angle_deg.to_radians(),
            a_a: a.base_pin_angle_deg.to_radians(),
            b_a: a.rod_pin_angle_deg.to_radians(),
            a_k: bk.bucket_link_angle_deg.to_radians(),
            b_k: bk.pivot_angle_deg.to_radians(),
            retracted_m: [0.0; 3],
            stroke_max_m: [0.0; 3],
        };
        let cylinders = cfg.cylinders.as_array();
        for (j, name) in LINKS.iter().enumerate() {
            let lim = k.limits_rad.get(j).copied().unwrap_or([0.0, 0.0]);
            let (s0, s1) = (k.pin_length(j, lim[0]), k.pin_length(j, lim[1]));
            let (lo, hi) = (s0.min(s1), s0.max(s1));
            let (closed_m, stroke_m) = cylinders
                .get(j)
                .map_or((0.0, 0.0), |c| (c.closed_length_m, c.stroke_m));
            let open_m = closed_m + stroke_m;
            // half a millimetre for the rounding of the file's values
            let fits = lo >= closed_m - 5e-4 && hi <= open_m + 5e-4;
            if !(lo.is_finite() && hi.is_finite() && fits) {
                return Err(KinematicsError::GeometryInconsistent {
                    link: name,
                    needed_min_m: lo,
                    needed_max_m: hi,
                    closed_m,
                    open_m,
                });
            }
            if let Some(r) = k.retracted_m.get_mut(j) {
                *r = closed_m;
            }
            if let Some(m) = k.stroke_max_m.get_mut(j) {
                *m = stroke_m;
            }
        }
        Ok(k)
    }

    /// Link lengths (boom, arm, bucket), m.
    pub fn link_lengths_m(&self) -> [f32; 3] {
        self.len_m
    }

    /// Joint limits [min, max] per link, rad.
    pub fn limits_rad(&self) -> [[f32; 2]; 3] {
        self.limits_rad
    }

    /// Largest valid stroke per cylinder, m.
    pub fn stroke_range_m(&self) -> [f32; 3] {
        self.stroke_max_m
    }

    /// Boom angle from the boom cylinder's pin length, eq. (5-2), (5-3) (corrected).
    pub fn boom_angle(&self, s_m: f32) -> Option<f32> {
        let phi = acos_checked(
            (self.fb * self.fb + self.fg * self.fg - s_m * s_m) / (2.0 * self.fb * self.fg),
        )?;
        Some(PI - self.b_b - self.a_b - phi)
    }

    /// Arm angle from the arm cylinder's pin length, eq. (5-4), (5-5) (sign: see module docs).
    pub fn arm_angle(&self, s_m: f32) -> Option<f32> {
        let phi = acos_checked(
            (s_m * s_m - self.hc * self.hc - self.ck * self.ck) / (2.0 * self.hc * self.ck),
        )?;
        Some(-(2.0 * PI - self.b_a - self.a_a - phi))
    }

    /// Bucket angle from the bucket cylinder's pin length, eq. (5-6)..(5-12) (see module docs).
    pub fn bucket_angle(&self, s_m: f32) -> Option<f32> {
        let phi_k = acos_checked(
            (self.ln * self.ln + self.nm * self.nm - s_m * s_m) / (2.0 * self.ln * self.nm),
        )?;
        let mnd = PI - self.b_k - phi_k; // (5-7)
        let k1 = libm::sqrtf(
            self.nm * self.nm + self.nd * self.nd - 2.0 * self.nd * self.nm * libm::cosf(mnd),
        ); // (5-8)
        if k1 <= 0.0 {
            return None;
        }
        let alpha =
            acos_checked((self.nd * self.nd + k1 * k1 - self.nm * self.nm) / (2.0 * self.nd * k1))?; // (5-9)
        let beta =
            acos_checked((k1 * k1 + self.dq * self.dq - self.pq * self.pq) / (2.0 * self.dq * k1))?; // (5-10)
        let mu = alpha + beta; // (5-11)
        let th = 3.0 * PI - mu - self.a_k; // (5-12)

        // to [−3π/2, π/2): contains the joint range and keeps the angle monotonic in S
        let wrapped = th - 2.0 * PI * libm::floorf((th + 1.5 * PI) / (2.0 * PI));
        Some(wrapped)
    }

    fn angle(&self, j: usize, s_m: f32) -> Option<f32> {
        match j {
            0 => self.boom_angle(s_m),
            1 => self.arm_angle(s_m),
            _ => self.bucket_angle(s_m),
        }
    }

    /// Pin length that gives joint angle `theta` (inverse of the angle functions): closed
    /// form for boom and arm, 48 bisection steps for the bucket four-bar.
    pub fn pin_length(&self, j: usize, theta: f32) -> f32 {
        match j {
            0 => {
                let phi = PI - self.b_b - self.a_b - theta;
                libm::sqrtf(
                    self.fb * self.fb + self.fg * self.fg
                        - 2.0 * self.fb * self.fg * libm::cosf(phi),
                )
            }
            1 => {
                let phi = 2.0 * PI - self.b_a - self.a_a + theta;
                libm::sqrtf(
                    self.hc * self.hc
                        + self.ck * self.ck
                        + 2.0 * self.hc * self.ck * libm::cosf(phi),
                )
            }
            _ => {
                // bucket angle decreases monotonically with pin length over LN−NM..LN+NM
                let (mut lo, mut hi) = ((self.ln - self.nm).abs() + 1e-4, self.ln + self.nm - 1e-4);
                for _ in 0..48 {
                    let mid = 0.5 * (lo + hi);
                    match self.bucket_angle(mid) {
                        Some(a) if a > theta => lo = mid,
                        Some(_) => hi = mid,
                        None => lo = mid,
                    }
                }
                0.5 * (lo + hi)
            }
        }
    }

    /// Joint angles from the three LVDT strokes (m). Refuses a stroke outside the linkage's
    /// range (beyond 2 mm of rounding) instead of returning NaN.
    pub fn angles_from_strokes(&self, stroke_m: [f32; 3]) -> Result<JointAngles, KinematicsError> {
        let mut out = [0.0f32; 3];
        for (j, name) in LINKS.iter().enumerate() {
            let s = stroke_m.get(j).copied().unwrap_or(f32::NAN);
            let max = self.stroke_max_m.get(j).copied().unwrap_or(0.0);
            let err = KinematicsError::StrokeOutOfRange {
                link: name,
                stroke_m: s,
                min_m: 0.0,
                max_m: max,
            };
            if !s.is_finite() || s < -0.002 || s > max + 0.002 {
                return Err(err);
            }
            let pin =
                self.retracted_m.get(j).copied().unwrap_or(0.0) + crate::math::clamp(s, 0.0, max);
            let a = self.angle(j, pin).ok_or(err)?;
            let lim = self.limits_rad.get(j).copied().unwrap_or([a, a]);
            if let Some(o) = out.get_mut(j) {
                *o = crate::math::clamp(a, lim[0], lim[1]);
            }
        }
        Ok(JointAngles::from_array(out))
    }

    /// Strokes (m) that give `angles` (inverse, for the simulator and the round-trip tests).
    pub fn strokes_from_angles(&self, angles: &JointAngles) -> [f32; 3] {
        let a = angles.as_array();
        let mut s = [0.0f32; 3];
        for (j, slot) in s.iter_mut().enumerate() {
            let th = a.get(j).copied().unwrap_or(0.0);
            *slot = self.pin_length(j, th) - self.retracted_m.get(j).copied().unwrap_or(0.0);
        }
        s
    }

    /// Sines and cosines of the absolute link angles θ_b, θ_b + θ_a, θ_b + θ_a + θ_k (one
    /// `sincosf` each, shared by the points and the Jacobian).
    fn link_sin_cos(q: &JointAngles) -> [(f32, f32); 3] {
        let c1 = q.boom_rad;
        let c2 = c1 + q.arm_rad;
        let c3 = c2 + q.bucket_rad;
        [libm::sincosf(c1), libm::sincosf(c2), libm::sincosf(c3)]
    }

    fn points_from(&self, sc: &[(f32, f32); 3]) -> MainPoints {
        let [lb, la, lk] = self.len_m;
        let [(s1, c1), (s2, c2), (s3, c3)] = *sc;
        let p1 = [self.d_m + lb * c1, lb * s1];
        let p2 = [p1[0] + la * c2, p1[1] + la * s2];
        let tip = [p2[0] + lk * c3, p2[1] + lk * s3];
        let mid = [p2[0] + 0.5 * lk * c3, p2[1] + 0.5 * lk * s3];
        [p1, p2, tip, mid]
    }

    /// Main points, eq. (5-13), (5-14) with the boom-foot offset `d` of fig. 4.8.
    pub fn points(&self, q: &JointAngles) -> MainPoints {
        self.points_from(&Self::link_sin_cos(q))
    }

    /// [`Self::points`] and [`Self::jacobian`] at `q` from one set of link sines and cosines
    /// (the working area needs both every cycle).
    pub fn points_and_jacobian(&self, q: &JointAngles) -> (MainPoints, SMatrix<f32, 4, 3>) {
        let sc = Self::link_sin_cos(q);
        (self.points_from(&sc), self.jacobian_from(&sc))
    }

    /// The boom foot and the main points P1, P2, P3-1 (tip) in the machine frame (x forward
    /// at zero swing, y left, z up from the ground), m: the arm-plane points of [`Self::points`]
    /// (radius from the swing axis, height above the boom foot) turned by the swing angle
    /// and lifted by the foot height. The one place where arm-plane points become 3D (the
    /// perception self-mask, mapping's dig tracker and the simulator all use it).
    pub fn machine_points(&self, q: &JointAngles, swing_rad: f32) -> [[f32; 3]; 4] {
        let p = self.points(q);
        let (s, c) = (libm::sinf(swing_rad), libm::cosf(swing_rad));
        let to3 = |rh: [f32; 2]| [rh[0] * c, rh[0] * s, rh[1] + self.foot_h_m];
        [to3([self.d_m, 0.0]), to3(p[0]), to3(p[1]), to3(p[2])]
    }

    /// Joint angles that put the tip (P3-1) at radius `r_m` from the swing axis and height
    /// `h_m` above the boom foot, with the bucket link at absolute angle `phi_rad` (the inverse
    /// of [`Self::points`] for P3-1, elbow down as the arm hangs), clamped to the joint limits:
    /// for the simulator's operator and for tests that need a bucket path.
    pub fn tip_inverse(&self, r_m: f32, h_m: f32, phi_rad: f32) -> JointAngles {
        let [l1, l2, l3] = self.len_m;
        let x = r_m - l3 * libm::cosf(phi_rad) - self.d_m;
        let y = h_m - l3 * libm::sinf(phi_rad);
        let c = crate::math::clamp(
            (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2),
            -1.0,
            1.0,
        );
        let lim = self.limits_rad;
        let clamp = |v: f32, j: usize| {
            let l = lim.get(j).copied().unwrap_or([v, v]);
            crate::math::clamp(v, l[0].min(l[1]), l[0].max(l[1]))
        };
        let a = clamp(-libm::acosf(c), 1);
        let b = clamp(
            libm::atan2f(y, x) - libm::atan2f(l2 * libm::sinf(a), l1 + l2 * libm::cosf(a)),
            0,
        );
        let k = clamp(phi_rad - a - b, 2);
        JointAngles {
            boom_rad: b,
            arm_rad: a,
            bucket_rad: k,
        }
    }

    /// Jacobian of the main points' horizontal distances with respect to (θ_b, θ_a, θ_k),
    /// eq. (4-13), analytic. Rows: P1, P2, P3-1, P3-2.
    pub fn jacobian(&self, q: &JointAngles) -> SMatrix<f32, 4, 3> {
        self.jacobian_from(&Self::link_sin_cos(q))
    }

    fn jacobian_from(&self, sc: &[(f32, f32); 3]) -> SMatrix<f32, 4, 3> {
        let [lb, la, lk] = self.len_m;
        let [(s1, _), (s2, _), (s3, _)] = *sc;
        let (s1, s2, s3) = (lb * s1, la * s2, lk * s3);
        SMatrix::<f32, 4, 3>::new(
            -s1,
            0.0,
            0.0, //
            -s1 - s2,
            -s2,
            0.0, //
            -s1 - s2 - s3,
            -s2 - s3,
            -s3, //
            -s1 - s2 - 0.5 * s3,
            -s2 - 0.5 * s3,
            -0.5 * s3,
        )
    }

    /// Maximum working radius: every link fully extended (`x_{3-1}` of fig. 4.8), m.
    pub fn max_reach_m(&self) -> f32 {
        self.d_m + self.len_m.iter().sum::<f32>()
    }
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;

    fn kin() -> Kinematics {
        Kinematics::new(&MachineConfig::thesis_default().expect("cfg")).expect("kinematics")
    }

    #[test]
    fn joint_limits_beyond_the_cylinders_travel_are_refused() {
        // the arm's pin lengths over −155..−59° are 0.5175..0.7321 m: a cylinder retracted at
        // 0.520 m cannot reach the −59° end (nor one of 0.2 m stroke the −155° end)
        for (from, to) in [
            ("closed_length_m = 0.5175", "closed_length_m = 0.520"),
            ("stroke_m = 0.2147", "stroke_m = 0.2"),
        ] {
            let text = crate::config::DEFAULT_MACHINE_TOML.replace(from, to);
            let cfg = MachineConfig::from_toml(&text, "t").expect("valid file");
            match Kinematics::new(&cfg) {
                Err(KinematicsError::GeometryInconsistent {
                    link,
                    needed_min_m,
                    needed_max_m,
                    ..
                }) => {
                    assert_eq!(link, "arm");
                    assert!((needed_min_m - 0.5175).abs() < 1e-3, "{needed_min_m}");
                    assert!((needed_max_m - 0.7321).abs() < 1e-3, "{needed_max_m}");
                }
                other => panic!("{to}: {other:?}"),
            }
        }
    }

    #[test]
    fn eq_5_2_hand_worked() {
        // Φ_b = 60°: S² = 0.175² + 0.576² − 2·0.175·0.576·0.5 = 0.261601 → S = 0.511469 m;
        // θ_b = 180° − 31° − 45° − 60° = 44°.
        let k = kin();
        let th = k.boom_angle(0.511_469).expect("in range");
        assert!((th.to_degrees() - 44.0).abs() < 0.05, "{}", th.to_degrees());
    }

    #[test]
    fn arm_and_bucket_ranges_match_the_joint_limits() {
        let k = kin();
        let r = k.stroke_range_m();
        for (j, s) in r.iter().enumerate() {
            assert!(*s > 0.1 && *s <= 0.5, "link {j}: stroke range {s} m");
        }
        let lo = k.angles_from_strokes([0.0; 3]).expect("stroke 0");
        let hi = k.angles_from_strokes(r).expect("full stroke");
        let deg = |a: &JointAngles| a.as_array().map(f32::to_degrees);
        let (lo, hi) = (deg(&lo), deg(&hi));
        // each end of the stroke is one end of the joint range
        let lims = [[-29.0, 79.0], [-155.0, -59.0], [-157.0, -11.0]];
        for j in 0..3 {
            let ends = [lo[j].min(hi[j]), lo[j].max(hi[j])];
            assert!(
                (ends[0] - lims[j][0]).abs() < 0.3 && (ends[1] - lims[j][1]).abs() < 0.3,
                "link {j}: {ends:?}"
            );
        }
    }

    #[test]
    fn round_trip_angles_strokes_angles_over_the_joint_range() {
        let k = kin();
        let lim = k.limits_rad();
        let n = 25;
        for i in 0..=n {
            for j in 0..=n {
                for m in 0..=n {
                    let f = |l: [f32; 2], t: usize| l[0] + (l[1] - l[0]) * t as f32 / n as f32;
                    let q = JointAngles {
                        boom_rad: f(lim[0], i),
                        arm_rad: f(lim[1], j),
                        bucket_rad: f(lim[2], m),
                    };
                    let s = k.strokes_from_angles(&q);
                    let back = k.angles_from_strokes(s).expect("valid strokes");
                    for (a, b) in q.as_array().iter().zip(back.as_array()) {
                        assert!((a - b).abs() < 2e-3, "{q:?} → {s:?} → {back:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn bad_strokes_are_refused_not_nan() {
        let k = kin();
        assert!(matches!(
            k.angles_from_strokes([0.6, 0.1, 0.1]),
            Err(KinematicsError::StrokeOutOfRange { link: "boom", .. })
        ));
        assert!(matches!(
            k.angles_from_strokes([0.1, f32::NAN, 0.1]),
            Err(KinematicsError::StrokeOutOfRange { link: "arm", .. })
        ));
    }

    #[test]
    fn forward_kinematics_hand_worked_and_max_reach() {
        let k = kin();
        // all links horizontal: tip at d + 1.4605 + 0.86995 + 0.61595 = 0.25 + 2.9464
        let q = JointAngles::default();
        let p = k.points(&q);
        assert!((p[2][0] - 3.196_4).abs() < 1e-4);
        assert!((k.max_reach_m() - 3.196_4).abs() < 1e-4);
        // boom at 90°, arm −90°, bucket 0: P1 = (d, 1.4605), P2 = (d + 0.86995, 1.4605)
        let q = JointAngles {
            boom_rad: PI / 2.0,
            arm_rad: -PI / 2.0,
            bucket_rad: 0.0,
        };
        let p = k.points(&q);
        assert!((p[0][0] - 0.25).abs() < 1e-5 && (p[0][1] - 1.4605).abs() < 1e-5);
        assert!((p[1][0] - 1.119_95).abs() < 1e-5 && (p[1][1] - 1.4605).abs() < 1e-5);
        assert!((p[3][0] - (1.119_95 + 0.307_975)).abs() < 1e-5);
    }

    #[test]
    fn tip_inverse_puts_the_tip_where_asked() {
        let k = kin();
        for (r, h, phi) in [
            (2.1f32, -0.8f32, -80f32),
            (1.5, -0.7, -120.0),
            (1.8, 0.0, -100.0),
        ] {
            let q = k.tip_inverse(r, h, phi.to_radians());
            let p = k.points(&q)[2];
            assert!(
                (p[0] - r).abs() < 1e-3 && (p[1] - h).abs() < 1e-3,
                "{r} {h}: {p:?}"
            );
        }
    }

    #[test]
    fn machine_points_turn_with_the_swing_and_stand_on_the_foot() {
        let k = kin();
        let cfg = MachineConfig::thesis_default().expect("cfg");
        let h = cfg.geometry.boom_foot_height_m;
        let q = JointAngles {
            boom_rad: PI / 2.0,
            arm_rad: -PI / 2.0,
            bucket_rad: 0.0,
        };
        // swing 0: x = radius, z = height + foot height
        let [foot, p1, _, tip] = k.machine_points(&q, 0.0);
        assert!((foot[0] - 0.25).abs() < 1e-5 && (foot[2] - h).abs() < 1e-6 && foot[1] == 0.0);
        assert!((p1[2] - (1.4605 + h)).abs() < 1e-5);
        let r = k.points(&q)[2][0];
        assert!((tip[0] - r).abs() < 1e-5);
        // swing 90° (left): the same radius along +y
        let [_, _, _, tip] = k.machine_points(&q, PI / 2.0);
        assert!(tip[0].abs() < 1e-5 && (tip[1] - r).abs() < 1e-5);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let k = kin();
        let q = JointAngles {
            boom_rad: 0.4,
            arm_rad: -1.5,
            bucket_rad: -1.0,
        };
        let jac = k.jacobian(&q);
        let h = 1e-3;
        for c in 0..3 {
            let mut a = q.as_array();
            a[c] += h;
            let plus = k.points(&JointAngles::from_array(a));
            a[c] -= 2.0 * h;
            let minus = k.points(&JointAngles::from_array(a));
            for r in 0..4 {
                let fd = (plus[r][0] - minus[r][0]) / (2.0 * h);
                assert!(
                    (jac[(r, c)] - fd).abs() < 2e-3,
                    "J[{r},{c}] = {} vs {fd}",
                    jac[(r, c)]
                );
            }
        }
    }
}
