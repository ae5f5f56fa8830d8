//! Working areas (thesis 4.4.1), time to collision (4.4.2) and warning index (4.4.3).
//!
//! ## The physically consistent reading of the printed equations
//! The printed TTC equations (4-18, 4-19) are garbled; this module implements:
//! - range `r = √(x² + y²)` from the swing axis (4-15) and bearing `atan2(y, x)`;
//! - angle to collision `θ_ATC = bearing − φ_sw`, wrapped to (−π, π] (4-16);
//! - the angular half-width that the bucket clearance `B_c` and the object's half extent
//!   subtend, `δ = asin((B_c + e/2)/r)`; the angular gap `g = |θ_ATC| − δ` and the arc
//!   clearance `c = r·g` (4-17);
//! - the closing angular rate `ω_c = (ω_sw − ω_obj)·sign(θ_ATC)`, `ω_obj = (x·v_y − y·v_x)/r²`
//!   from the track's velocity; first-order `TTC = g/ω_c`, infinite when `ω_c ≤ 0` (not closing);
//! - second-order TTC with the current swing acceleration `α` until the swing reaches its
//!   maximum rate (time `t_m`), constant rate after; the reported TTC is the smaller of the two;
//! - braking distance `c_br = r·ω_c²/(2·α_decel,max)` (4-20), safety margin
//!   `c_sm = r·asin((u_sensor + u_control + d_min)/r)` (4-21, an arc of the lumped margins) and
//!   warning index `x = (c − c_sm)/c_br` (4-22), infinite when not closing.
//!
//! Objects radially outside the predicted working area (`r − e/2 > reach + B_c`) cannot be hit
//! by the swing: they are reported as `OutsideWorkingArea` with infinite TTC, index, angle to
//! collision and clearance; the radial test comes first, so their angles are never evaluated.
//!
//! ## The restart test (before the brake is released)
//! [`restart_indices`] rates an object as if the swing restarted now, from rest, towards it, at
//! the machine's largest acceleration `α_max` (worst-case intent: the operator's next command
//! is not known): the same indices with `ω_sw = 0` and `α = α_max` towards the object, so the
//! second-order TTC is `√(2g/α_max)` until the top rate, then linear. With the defaults
//! (`α_max` 1.5 rad/s², top rate 1 rad/s, EMERGENCY at TTC ≤ 1.5 s) a restart is unsafe
//! towards a track in the predicted working area within 1.17 rad (67°) of the boom on either
//! side. `crate::decision::BrakeRelease` keeps the brake while any confirmed track fails it.

use machine_model::kinematics::{JointAngles, Kinematics};
use machine_model::math::wrap_pi;

/// Parameters of the safety indices: the machine file's `[safety.working_area]` section, one
/// type (its fields, units, defaults and the thesis symbols are documented there).
pub type IndexConfig = machine_model::config::WorkingAreaParams;

/// Working-area radii (m).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WorkingAreas {
    /// All links extended.
    pub max_m: f32,
    /// Largest horizontal reach of the main points now.
    pub actual_m: f32,
    /// Largest horizontal reach over the horizon (eq. 4-12..4-14), ≥ actual.
    pub predicted_m: f32,
}

/// `max` for values known to be finite (one instruction; `f32::max` also orders NaN).
#[inline]
fn fmax(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

/// Working areas for joint angles `q` moving at `rates` (rad/s).
///
/// Eq. (4-12): `Δθ_i = (θ̇ + 3σ)·i·Δt`; the sign of the `3σ` term is taken both ways for every
/// joint (8 combinations) and the worst reach kept; angles stay within the joint limits.
/// Eq. (4-13), (4-14): displacements `J·Δθ_i` from the analytic Jacobian at `q`.
///
/// A point's displacement `d = Σ_j J_rj·Δθ_j` is a sum of one term per joint, and joint `j`'s
/// two choices are `m_j ± h_j` (their mean and half-difference), so over the 8 sign
/// combinations `d` spans `Σ_j J_rj·m_j ± Σ_j |J_rj|·h_j` and the largest reach `|x + d|` is
/// `|x + Σ_j J_rj·m_j| + Σ_j |J_rj|·h_j`: one expression per point and step instead of eight,
/// the same result (a unit test enumerates the combinations).
pub fn working_areas(
    kin: &Kinematics,
    q: &JointAngles,
    rates: [f32; 3],
    cfg: &IndexConfig,
) -> WorkingAreas {
    let (pts, jac) = kin.points_and_jacobian(q);
    let reach_now = pts.map(|p| p[0]);
    let actual = reach_now.iter().fold(0.0f32, |m, r| fmax(m, r.abs()));
    // columns of the Jacobian (column-major storage: `cols[j][r]`) and their magnitudes
    let cols = jac.data.0;
    let abs_cols = cols.map(|c| c.map(f32::abs));
    let lim = kin.limits_rad();
    let qa = q.as_array();
    let steps = cfg.horizon_steps.max(1);
    let dt = cfg.horizon_s / f32::from(steps);
    let noise = 3.0 * cfg.joint_rate_noise_std_rad_s;
    // Without a joint limit in reach over the horizon, every point's reach is
    // `|x + t·a| + t·b` (a, b fixed): convex in t, so its largest value over the steps is at
    // t = 0 (`actual`) or at the horizon, and only the last step needs evaluating.
    let horizon = f32::from(steps) * dt;
    let free = qa
        .iter()
        .zip(rates.iter())
        .zip(lim)
        .all(|((&th, &rate), [lo, hi])| {
            let (a, b) = (th + (rate - noise) * horizon, th + (rate + noise) * horizon);
            lo <= th.min(a).min(b) && th.max(a).max(b) <= hi
        });
    let first = if free { steps } else { 1 };
    let mut predicted = actual;
    for i in first..=steps {
        let t = f32::from(i) * dt;
        // Δθ_j for −3σ and +3σ within the joint limits, as mean and half-difference
        let mut mean = [0.0f32; 3];
        let mut half = [0.0f32; 3];
        for ((((m, h), &th), &rate), [lo, hi]) in mean
            .iter_mut()
            .zip(half.iter_mut())
            .zip(qa.iter())
            .zip(rates.iter())
            .zip(lim)
        {
            let minus = crate::clamp(th + (rate - noise) * t, lo, hi) - th;
            let plus = crate::clamp(th + (rate + noise) * t, lo, hi) - th;
            *m = 0.5 * (minus + plus);
            *h = 0.5 * (plus - minus).abs();
        }
        let mut centre = reach_now;
        let mut spread = [0.0f32; 4];
        for (((col, abs_col), m), h) in cols.iter().zip(abs_cols.iter()).zip(mean).zip(half) {
            for (((c, s), &jrj), &abs_jrj) in centre
                .iter_mut()
                .zip(spread.iter_mut())
                .zip(col.iter())
                .zip(abs_col.iter())
            {
                *c += jrj * m;
                *s += abs_jrj * h;
            }
        }
        for (c, s) in centre.iter().zip(spread.iter()) {
            predicted = fmax(predicted, c.abs() + s);
        }
    }
    WorkingAreas {
        max_m: kin.max_reach_m(),
        actual_m: actual,
        predicted_m: predicted,
    }
}

/// An object as the indices see it (machine frame, horizontal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Object {
    /// Position x, y, m.
    pub pos_m: [f32; 2],
    /// Velocity, m/s.
    pub vel_m_s: [f32; 2],
    /// Half of the larger horizontal box side, m.
    pub half_extent_m: f32,
}

/// The swing's motion.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Swing {
    /// Angle, rad.
    pub angle_rad: f32,
    /// Rate, rad/s.
    pub rate_rad_s: f32,
    /// Acceleration, rad/s².
    pub accel_rad_s2: f32,
}

/// Indices of one object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Indices {
    /// Radially outside the working area used: the swing cannot reach it.
    pub outside: bool,
    /// Range from the swing axis, m.
    pub range_m: f32,
    /// θ_ATC, rad; +inf when `outside` (no angle brings the swing to it; not evaluated).
    pub angle_to_collision_rad: f32,
    /// Arc clearance c, m; +inf when `outside`.
    pub clearance_m: f32,
    /// Safety margin c_sm, m.
    pub margin_m: f32,
    /// TTC (min of first and second order), s; +inf when not closing.
    pub ttc_s: f32,
    /// First-order TTC, s.
    pub ttc_first_s: f32,
    /// Warning index x; +inf when not closing.
    pub warning_index: f32,
}

impl Indices {
    /// Indices that were not computed (no machine state to rate against): infinite TTC, index
    /// and clearance, so that nothing reads them as a hazard figure; the level comes from the
    /// missing input instead.
    pub fn not_evaluated(range_m: f32) -> Self {
        Self {
            outside: false,
            range_m,
            angle_to_collision_rad: f32::INFINITY,
            clearance_m: f32::INFINITY,
            margin_m: 0.0,
            ttc_s: f32::INFINITY,
            ttc_first_s: f32::INFINITY,
            warning_index: f32::INFINITY,
        }
    }
}

fn asin_clamped(v: f32) -> f32 {
    libm::asinf(crate::clamp(v, 0.0, 1.0))
}

/// Second-order time to cover `gap` rad from rate `w` with acceleration `a`, the rate capped at
/// `w_max`.
fn ttc_second_order(gap: f32, w: f32, a: f32, w_max: f32) -> f32 {
    if gap <= 0.0 {
        return 0.0;
    }
    if a.abs() < 1e-6 {
        return if w > 0.0 { gap / w } else { f32::INFINITY };
    }
    if a > 0.0 {
        let t_m = ((w_max - w) / a).max(0.0);
        let gap_m = w * t_m + 0.5 * a * t_m * t_m;
        if gap <= gap_m {
            (-w + libm::sqrtf(w * w + 2.0 * a * gap)) / a
        } else if w_max > 0.0 {
            t_m + (gap - gap_m) / w_max
        } else {
            f32::INFINITY
        }
    } else {
        let disc = w * w + 2.0 * a * gap;
        if w <= 0.0 || disc < 0.0 {
            f32::INFINITY
        } else {
            (w - libm::sqrtf(disc)) / -a
        }
    }
}

/// The indices of `obj` against the swing, with working radius `reach_m`.
pub fn indices(obj: &Object, swing: &Swing, reach_m: f32, cfg: &IndexConfig) -> Indices {
    let [x, y] = obj.pos_m;
    let [vx, vy] = obj.vel_m_s;
    // detections are validated (|x|, |y| <= 200 m) and predicted 1 s ahead: x² + y² is far
    // from f32 overflow, so the plain root (hypot scales against it, at a cost)
    let r = libm::sqrtf(x * x + y * y).max(1.0e-3); // (4-15)

    // (4-21); then the radial test: an object the swing cannot reach needs no angle
    let c_sm = r * asin_clamped((cfg.u_sensor_m + cfg.u_control_m + cfg.d_min_m) / r);
    let outside = r - obj.half_extent_m > reach_m + cfg.bucket_clearance_m;
    if outside {
        return Indices {
            outside,
            range_m: r,
            angle_to_collision_rad: f32::INFINITY,
            clearance_m: f32::INFINITY,
            margin_m: c_sm,
            ttc_s: f32::INFINITY,
            ttc_first_s: f32::INFINITY,
            warning_index: f32::INFINITY,
        };
    }
    let theta = wrap_pi(libm::atan2f(y, x) - swing.angle_rad); // (4-16)
    let delta = asin_clamped((cfg.bucket_clearance_m + obj.half_extent_m) / r);
    let gap = (theta.abs() - delta).max(0.0);
    let c = r * gap; // (4-17)
    let dir = if theta >= 0.0 { 1.0 } else { -1.0 };
    let w_obj = (x * vy - y * vx) / (r * r);
    let w_c = (swing.rate_rad_s - w_obj) * dir;
    let a_c = swing.accel_rad_s2 * dir;
    let ttc1 = if gap <= 0.0 {
        0.0
    } else if w_c > 0.0 {
        gap / w_c
    } else {
        f32::INFINITY
    };
    let ttc2 = ttc_second_order(gap, w_c, a_c, cfg.swing_rate_max_rad_s);
    let c_br = r * w_c * w_c / (2.0 * cfg.swing_decel_max_rad_s2.max(1.0e-3)); // (4-20)
    let x_idx = if w_c > 0.0 && c_br > 1.0e-6 {
        (c - c_sm) / c_br
    } else {
        f32::INFINITY
    }; // (4-22)
    Indices {
        outside,
        range_m: r,
        angle_to_collision_rad: theta,
        clearance_m: c,
        margin_m: c_sm,
        ttc_s: ttc1.min(ttc2),
        ttc_first_s: ttc1,
        warning_index: x_idx,
    }
}

/// The indices of `obj` if the swing restarted now from rest at `swing_angle_rad`, towards the
/// object, at the largest acceleration (module docs: the restart test).
pub fn restart_indices(
    obj: &Object,
    swing_angle_rad: f32,
    reach_m: f32,
    cfg: &IndexConfig,
) -> Indices {
    let [x, y] = obj.pos_m;
    let theta = wrap_pi(libm::atan2f(y, x) - swing_angle_rad);
    let towards = if theta >= 0.0 { 1.0 } else { -1.0 };
    let restart = Swing {
        angle_rad: swing_angle_rad,
        rate_rad_s: 0.0,
        accel_rad_s2: towards * cfg.swing_accel_max_rad_s2,
    };
    indices(obj, &restart, reach_m, cfg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use machine_model::config::MachineConfig;

    /// Hand-worked restart test: a static worker 2 m out at 30° from the boom, the swing at rest.
    /// δ = asin((0.3 + 0.25)/2) = 0.27862 rad, gap = 0.52360 − 0.27862 = 0.24498 rad; from rest
    /// at 1.5 rad/s² the top rate (1 rad/s) comes after 0.667 s and 0.333 rad, beyond the gap:
    /// TTC = √(2·0.24498/1.5) = 0.5715 s. At 120° the gap is 1.815 rad: 0.667 s + (1.815 −
    /// 0.333)/1 = 2.149 s.
    #[test]
    fn restart_ttc_hand_worked() {
        let cfg = IndexConfig::default();
        for (deg, want) in [(30.0f32, 0.5715f32), (-30.0, 0.5715), (120.0, 2.1486)] {
            let a = deg.to_radians();
            let obj = Object {
                pos_m: [2.0 * a.cos(), 2.0 * a.sin()],
                vel_m_s: [0.0, 0.0],
                half_extent_m: 0.25,
            };
            let i = restart_indices(&obj, 0.0, 3.0, &cfg);
            assert!(
                (i.ttc_s - want).abs() < 2e-3,
                "{deg}°: {} vs {want}",
                i.ttc_s
            );
            // the swing standing still: not closing at all
            let still = indices(&obj, &Swing::default(), 3.0, &cfg);
            assert!(still.ttc_s.is_infinite());
        }
    }

    fn kin() -> Kinematics {
        Kinematics::new(&MachineConfig::thesis_default().expect("cfg")).expect("kin")
    }

    #[test]
    fn ttc_hand_worked() {
        // Object at 2 m, 90° left of the boom, static, half extent 0.25 m; swing at 0.5 rad/s
        // towards it, no acceleration. δ = asin((0.3 + 0.25)/2) = 0.27862 rad,
        // gap = π/2 − 0.27862 = 1.29218 rad → TTC = 2.58435 s;
        // c = 2·1.29218 = 2.58435 m, c_br = 2·0.25/3 = 0.16667 m,
        // c_sm = 2·asin(0.65/2) = 0.66217 m → x = (2.58435 − 0.66217)/0.16667 = 11.533.
        let cfg = IndexConfig::default();
        let obj = Object {
            pos_m: [0.0, 2.0],
            vel_m_s: [0.0, 0.0],
            half_extent_m: 0.25,
        };
        let sw = Swing {
            angle_rad: 0.0,
            rate_rad_s: 0.5,
            accel_rad_s2: 0.0,
        };
        let i = indices(&obj, &sw, 3.0, &cfg);
        assert!(!i.outside);
        assert!((i.ttc_s - 2.584_35).abs() < 1e-3, "{}", i.ttc_s);
        assert!(
            (i.warning_index - 11.533).abs() < 0.01,
            "{}",
            i.warning_index
        );
        // swinging away: never
        let away = Swing {
            rate_rad_s: -0.5,
            ..sw
        };
        let i = indices(&obj, &away, 3.0, &cfg);
        assert_eq!(i.ttc_s, f32::INFINITY);
        assert_eq!(i.warning_index, f32::INFINITY);
    }

    #[test]
    fn object_walking_into_a_static_swing_closes() {
        // boom at 0 rad, object at (2, 1) walking in −y at 1 m/s: its angle decreases towards
        // the boom, so ω_c = (0 − ω_obj)·(+1) > 0.
        let cfg = IndexConfig::default();
        let obj = Object {
            pos_m: [2.0, 1.0],
            vel_m_s: [0.0, -1.0],
            half_extent_m: 0.25,
        };
        let i = indices(&obj, &Swing::default(), 3.0, &cfg);
        assert!(i.ttc_s.is_finite() && i.ttc_s > 0.0, "{i:?}");
    }

    #[test]
    fn second_order_accelerating_swing_is_sooner() {
        let cfg = IndexConfig::default();
        let obj = Object {
            pos_m: [0.0, 2.0],
            vel_m_s: [0.0, 0.0],
            half_extent_m: 0.25,
        };
        let sw = Swing {
            angle_rad: 0.0,
            rate_rad_s: 0.2,
            accel_rad_s2: 0.5,
        };
        let i = indices(&obj, &sw, 3.0, &cfg);
        assert!(i.ttc_s < i.ttc_first_s, "{i:?}");
        // hand-worked: gap 1.29218, w 0.2, a 0.5, w_max 1 → t_m = 1.6 s covers 0.96 rad;
        // rest 0.33218 rad at 1 rad/s → 1.93218 s
        assert!((i.ttc_s - 1.932_18).abs() < 1e-3, "{}", i.ttc_s);
    }

    #[test]
    fn outside_the_working_area_is_not_rated() {
        let cfg = IndexConfig::default();
        let obj = Object {
            pos_m: [8.0, 0.5],
            vel_m_s: [0.0, 0.0],
            half_extent_m: 0.25,
        };
        let sw = Swing {
            angle_rad: 0.0,
            rate_rad_s: 1.0,
            accel_rad_s2: 0.0,
        };
        let i = indices(&obj, &sw, 3.2, &cfg);
        assert!(i.outside);
        assert_eq!(i.ttc_s, f32::INFINITY);
        assert_eq!(i.warning_index, f32::INFINITY);
        assert_eq!(i.clearance_m, f32::INFINITY);
        assert!((i.range_m - 8.0156).abs() < 1e-3);
        // just inside the same reach (r − e/2 = 3.45 < 3.2 + 0.3 + 0.01) it is rated
        let near = Object {
            pos_m: [3.7, 0.0],
            ..obj
        };
        let j = indices(&near, &sw, 3.21, &cfg);
        assert!(!j.outside && j.clearance_m.is_finite() && j.ttc_s.is_finite());
    }

    #[test]
    fn working_areas_grow_with_extending_motion() {
        let k = kin();
        let cfg = IndexConfig::default();
        let q = JointAngles {
            boom_rad: 0.5,
            arm_rad: -1.8,
            bucket_rad: -1.2,
        };
        let still = working_areas(&k, &q, [0.0; 3], &cfg);
        assert!(still.actual_m > 0.0 && still.actual_m <= still.max_m);
        assert!(still.predicted_m >= still.actual_m);
        // opening the arm (towards −59°) extends the reach
        let moving = working_areas(&k, &q, [0.0, 0.5, 0.0], &cfg);
        assert!(
            moving.predicted_m > still.predicted_m + 0.1,
            "{moving:?} vs {still:?}"
        );
        assert!(moving.predicted_m <= moving.max_m + 1e-3);
    }

    /// The separable bound equals the enumeration of the 8 sign combinations of eq. (4-12).
    #[test]
    fn working_area_bound_equals_the_eight_sign_combinations() {
        let k = kin();
        let cfg = IndexConfig::default();
        for (q, rates) in [
            ((0.5, -1.8, -1.2), [0.0, 0.5, 0.0]),
            ((0.1, -1.1, -0.4), [-0.3, 0.2, 0.6]),
            ((1.2, -2.5, -2.6), [0.4, -0.4, -0.5]),
            ((-0.4, -1.0, -0.2), [-0.6, 0.6, 0.6]),
            // boom high and lowering, links above the horizontal: the Jacobian is negative
            ((1.3, -1.1, -0.2), [-0.3, 0.2, 0.3]),
        ] {
            let q = JointAngles {
                boom_rad: q.0,
                arm_rad: q.1,
                bucket_rad: q.2,
            };
            let pts = k.points(&q);
            let jac = k.jacobian(&q);
            let lim = k.limits_rad();
            let qa = q.as_array();
            let noise = 3.0 * cfg.joint_rate_noise_std_rad_s;
            let mut reference = pts.iter().map(|p| p[0].abs()).fold(0.0f32, f32::max);
            for i in 1..=cfg.horizon_steps {
                let t = f32::from(i) * cfg.horizon_s / f32::from(cfg.horizon_steps);
                for signs in 0u8..8 {
                    let mut dq = nalgebra::SVector::<f32, 3>::zeros();
                    for j in 0..3 {
                        let s = if signs & (1 << j) != 0 { 1.0 } else { -1.0 };
                        let target =
                            crate::clamp(qa[j] + (rates[j] + s * noise) * t, lim[j][0], lim[j][1]);
                        dq[j] = target - qa[j];
                    }
                    let dx = jac * dq;
                    for (p, d) in pts.iter().zip(dx.iter()) {
                        reference = reference.max((p[0] + d).abs());
                    }
                }
            }
            let got = working_areas(&k, &q, rates, &cfg).predicted_m;
            assert!((got - reference).abs() < 1e-5, "{got} vs {reference}");
        }
    }
}
