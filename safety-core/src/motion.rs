//! Joint and swing rates from noisy angle samples: a constant-acceleration Kalman filter per
//! channel (state angle, rate, acceleration; white-jerk process noise), Joseph-form update;
//! the three joints, sampled together, share one covariance ([`AngleFilters`]).
//!
//! Why: the swing encoder and the LVDTs arrive at 100 Hz with a few millivolts of noise. A
//! finite difference of two samples turns 1.6 mrad of angle noise into ±0.2 rad/s of rate and
//! ±30 rad/s² of acceleration, and the predicted swing (rate + acceleration × 1 s) into noise:
//! the hardware-in-the-loop run showed EMERGENCY for a worker far behind a machine at rest.
//! The filter's bandwidth is set by the jerk PSD over the angle variance (config); the defaults
//! follow a 1 rad/s² swing start within ≈ 0.15 s while keeping the rate noise at rest below 0.04 rad/s and the acceleration
//! noise below 0.3 rad/s² (test below, with the simulator's noise).

use machine_model::math::wrap_pi;
use nalgebra::{SMatrix, SVector};

type M3 = SMatrix<f32, 3, 3>;
type V3 = SVector<f32, 3>;

/// Parameters of one channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelConfig {
    /// Angle measurement noise σ, rad.
    pub angle_std_rad: f32,
    /// White-jerk power spectral density, rad²/s⁵.
    pub jerk_psd_rad2_s5: f32,
    /// Largest sample gap the filter bridges, s; beyond it the filter restarts.
    pub max_gap_s: f32,
    /// Whether the angle wraps at ±π (the swing) or not (the joints).
    pub wraps: bool,
    /// Accelerations below this are taken as zero, rad/s² (≥ 3× the estimate's noise at rest).
    pub accel_deadband_rad_s2: f32,
}

/// Filter configuration of the swing and the three joints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionConfig {
    /// Swing encoder channel.
    pub swing: ChannelConfig,
    /// Boom, arm, bucket (from the LVDT strokes through the kinematics).
    pub joints: ChannelConfig,
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            // RFC-4800 at 1 mV noise on the 4 V span: 1.6 mrad; 2× for margin
            swing: ChannelConfig {
                angle_std_rad: 0.003,
                jerk_psd_rad2_s5: 1.0,
                max_gap_s: 0.2,
                wraps: true,
                accel_deadband_rad_s2: 0.3,
            },
            // 1.5 mV LVDT noise ≈ 0.15 mm of stroke ≈ 1-2 mrad of joint angle
            joints: ChannelConfig {
                angle_std_rad: 0.002,
                jerk_psd_rad2_s5: 1.0,
                max_gap_s: 0.2,
                wraps: false,
                accel_deadband_rad_s2: 0.3,
            },
        }
    }
}

/// Estimate of one channel.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimate {
    /// Angle, rad.
    pub angle_rad: f32,
    /// Rate, rad/s.
    pub rate_rad_s: f32,
    /// Acceleration, rad/s².
    pub accel_rad_s2: f32,
}

impl Estimate {
    /// The acceleration shrunk towards zero by `deadband` (soft threshold): zero while it is
    /// within the filter's noise, so that a machine at rest is not predicted to start swinging
    /// by itself (the predicted swing is rate + acceleration × 1 s).
    pub fn significant_accel_rad_s2(&self, deadband_rad_s2: f32) -> f32 {
        let a = self.accel_rad_s2;
        let m = (a.abs() - deadband_rad_s2).max(0.0);
        if a < 0.0 {
            -m
        } else {
            m
        }
    }
}

/// `F P Fᵀ` for the constant-acceleration transition `F = [[1, T, T²/2], [0, 1, T], [0, 0, 1]]`:
/// `F` adds later rows into earlier ones, so the product is a row pass and a column pass
/// (6 multiply-adds each) instead of two dense 3×3 products (54 multiplications); a unit test
/// compares it with the dense product.
fn transition_congruence(p: &M3, dt_s: f32) -> M3 {
    let h = 0.5 * dt_s * dt_s;
    // column-major storage: `a[j][i]` is row i of column j
    let mut a = p.data.0;
    for [r0, r1, r2] in a.iter_mut() {
        *r0 += dt_s * *r1 + h * *r2;
        *r1 += dt_s * *r2;
    }
    let [c0, c1, c2] = &mut a;
    for ((e0, e1), e2) in c0.iter_mut().zip(c1.iter_mut()).zip(c2.iter()) {
        *e0 += dt_s * *e1 + h * e2;
        *e1 += dt_s * e2;
    }
    M3::from_data(nalgebra::ArrayStorage(a))
}

/// Filters of `N` channels sampled together with one configuration: the swing (`N = 1`) and
/// the three joints, whose angles come from the same machine-state frame (`N = 3`).
///
/// A Kalman filter's covariance and gain depend only on the sample times and the noise
/// parameters, never on the measured values, so channels that share both share them: the
/// covariance is propagated and updated once per sample, and only the states are per
/// channel (the same estimates as `N` separate filters; a unit test compares them).
#[derive(Debug, Clone, Copy)]
pub struct AngleFilters<const N: usize> {
    cfg: ChannelConfig,
    x: [V3; N],
    p: M3,
    last_ns: Option<u64>,
}

/// One channel's filter.
pub type AngleFilter = AngleFilters<1>;

impl<const N: usize> AngleFilters<N> {
    /// Filters that have seen nothing yet.
    pub fn new(cfg: ChannelConfig) -> Self {
        Self {
            cfg,
            x: [V3::zeros(); N],
            p: M3::identity(),
            last_ns: None,
        }
    }

    fn restart(&mut self, z: &[f32; N], t_ns: u64) {
        let r = self.cfg.angle_std_rad * self.cfg.angle_std_rad;
        self.x = z.map(|z| V3::new(z, 0.0, 0.0));
        // rate and acceleration unknown: up to ~1 rad/s and ~2 rad/s² (1 σ)
        self.p = M3::from_diagonal(&V3::new(r, 1.0, 4.0));
        self.last_ns = Some(t_ns);
    }

    /// Feeds the angles `z_rad` measured at `t_ns`; returns the filtered estimates. A sample
    /// not newer than the last one, or one with a non-finite angle, leaves every channel
    /// unchanged (they share one time line).
    pub fn update(&mut self, t_ns: u64, z_rad: [f32; N]) -> [Estimate; N] {
        if !z_rad.iter().all(|z| z.is_finite()) {
            return self.estimate();
        }
        let z = if self.cfg.wraps {
            z_rad.map(wrap_pi)
        } else {
            z_rad
        };
        let dt = match self.last_ns {
            Some(t0) if t_ns > t0 => t_ns.saturating_sub(t0) as f32 * 1.0e-9,
            Some(_) => return self.estimate(),
            None => {
                self.restart(&z, t_ns);
                return self.estimate();
            }
        };
        if dt > self.cfg.max_gap_s || !self.p.iter().all(|v| v.is_finite()) {
            self.restart(&z, t_ns);
            return self.estimate();
        }
        let (dt2, dt3) = (dt * dt, dt * dt * dt);
        let q = self.cfg.jerk_psd_rad2_s5;
        // white-jerk noise `q·[[T⁵/20, T⁴/8, T³/6], [T⁴/8, T³/3, T²/2], [T³/6, T²/2, T]]`
        // (constant reciprocals: no division on the cycle's path)
        let (q5, q4, q3, q2) = (
            q * dt3 * dt2 * (1.0 / 20.0),
            q * dt2 * dt2 * (1.0 / 8.0),
            q * dt3 * (1.0 / 6.0),
            q * dt2 * 0.5,
        );
        let qm = M3::new(q5, q4, q3, q4, q * dt3 * (1.0 / 3.0), q2, q3, q2, q * dt);
        self.p = transition_congruence(&self.p, dt) + qm;
        // update with H = [1 0 0]
        let r = self.cfg.angle_std_rad * self.cfg.angle_std_rad;
        let s = self.p.m11 + r;
        if s <= 0.0 || !s.is_finite() {
            self.restart(&z, t_ns);
            return self.estimate();
        }
        let k = V3::new(self.p.m11, self.p.m21, self.p.m31) * (1.0 / s);
        for (x, &z) in self.x.iter_mut().zip(z.iter()) {
            let [[th, w, a]] = x.data.0;
            *x = V3::new(th + dt * w + 0.5 * dt2 * a, w + dt * a, a);
            let mut y = z - x.x;
            if self.cfg.wraps {
                y = wrap_pi(y);
            }
            *x += k * y;
            if self.cfg.wraps {
                x.x = wrap_pi(x.x);
            }
        }
        // Joseph form: (I − KH) P (I − KH)ᵀ + K R Kᵀ; H = [1 0 0] picks the first row or
        // column, so A P = P − K·(row 0 of P) and (A P) Aᵀ = A P − (column 0 of A P)·Kᵀ
        let ap = self.p - k * nalgebra::RowVector3::new(self.p.m11, self.p.m12, self.p.m13);
        let apa = ap - V3::new(ap.m11, ap.m21, ap.m31) * k.transpose();
        self.p = apa + k * k.transpose() * r;
        self.last_ns = Some(t_ns);
        self.estimate()
    }

    /// The current estimates.
    pub fn estimate(&self) -> [Estimate; N] {
        self.x.map(|x| Estimate {
            angle_rad: x.x,
            rate_rad_s: x.y,
            accel_rad_s2: x.z,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic Gaussian-ish noise (sum of uniforms) without std.
    pub(super) struct Lcg(pub(super) u64);
    impl Lcg {
        pub(super) fn unit(&mut self) -> f32 {
            let mut s = 0.0;
            for _ in 0..12 {
                self.0 = self
                    .0
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                s += (self.0 >> 40) as f32 / (1u64 << 24) as f32;
            }
            s - 6.0
        }
    }

    /// Swing profile like the simulator's: rest, 1 rad/s² start to 0.4 rad/s, brake at 1.5.
    pub(super) fn truth(t: f32) -> (f32, f32) {
        let (t0, a, w) = (1.0f32, 1.0f32, 0.4f32);
        let t1 = t0 + w / a; // at speed
        let tb = 4.0f32; // brake
        let d = 1.5f32;
        if t < t0 {
            (0.0, 0.0)
        } else if t < t1 {
            (0.5 * a * (t - t0) * (t - t0), a * (t - t0))
        } else if t < tb {
            (0.5 * a * (t1 - t0) * (t1 - t0) + w * (t - t1), w)
        } else {
            let th_b = 0.5 * a * (t1 - t0) * (t1 - t0) + w * (tb - t1);
            let tt = (t - tb).min(w / d);
            (th_b + w * tt - 0.5 * d * tt * tt, (w - d * tt).max(0.0))
        }
    }

    #[test]
    fn rates_are_smooth_and_follow_the_swing() {
        let cfg = MotionConfig::default().swing;
        let mut f = AngleFilter::new(cfg);
        let mut rng = Lcg(7);
        let (mut max_rest_rate, mut max_rest_accel, mut max_lag_err) = (0.0f32, 0.0f32, 0.0f32);
        for i in 0..700u64 {
            let t = i as f32 * 0.01;
            let (th, w) = truth(t);
            let [e] = f.update(i * 10_000_000, [th + 0.0016 * rng.unit()]);
            if (0.3..1.0).contains(&t) {
                max_rest_rate = max_rest_rate.max(e.rate_rad_s.abs());
                max_rest_accel = max_rest_accel.max(e.accel_rad_s2.abs());
            }
            // 0.25 s after each change of manoeuvre the estimate is within 0.06 rad/s
            let settling = [1.0f32, 1.4, 4.0, 4.27];
            if t > 0.3 && settling.iter().all(|s| !(*s..*s + 0.25).contains(&t)) {
                max_lag_err = max_lag_err.max((e.rate_rad_s - w).abs());
            }
        }
        // the raw finite difference of the same samples: σ ≈ 0.23 rad/s, ≈ 30 rad/s²
        assert!(max_rest_rate < 0.04, "rate noise at rest {max_rest_rate}");
        assert!(
            max_rest_accel < 0.3,
            "acceleration noise at rest {max_rest_accel}"
        );
        assert!(max_lag_err < 0.06, "rate error {max_lag_err}");
        // at rest the significant acceleration is zero; during the start it is not
        let mut f = AngleFilter::new(cfg);
        let mut rng = Lcg(9);
        for i in 0..300u64 {
            let t = i as f32 * 0.01;
            let [e] = f.update(i * 10_000_000, [truth(t).0 + 0.0016 * rng.unit()]);
            if (0.5..1.0).contains(&t) {
                assert_eq!(
                    e.significant_accel_rad_s2(cfg.accel_deadband_rad_s2),
                    0.0,
                    "{e:?} at {t}"
                );
            }
            if (1.2..1.4).contains(&t) {
                assert!(
                    e.significant_accel_rad_s2(cfg.accel_deadband_rad_s2) > 0.3,
                    "{e:?} at {t}"
                );
            }
        }
    }

    #[test]
    fn transition_congruence_equals_the_dense_product() {
        let mut rng = Lcg(3);
        for dt in [0.0f32, 0.01, 0.013, 0.2] {
            let a = M3::from_fn(|_, _| rng.unit());
            let p = a * a.transpose();
            let f = M3::new(1.0, dt, 0.5 * dt * dt, 0.0, 1.0, dt, 0.0, 0.0, 1.0);
            let dense = f * p * f.transpose();
            let fast = transition_congruence(&p, dt);
            assert!((dense - fast).amax() < 1e-5, "{dense} vs {fast}");
        }
    }

    /// Three channels with one covariance give each channel's estimate of a filter of its
    /// own, through restarts (first sample, a gap) and a stale sample.
    #[test]
    fn shared_covariance_equals_separate_filters() {
        let cfg = MotionConfig::default().joints;
        let mut shared = AngleFilters::<3>::new(cfg);
        let mut single = [AngleFilter::new(cfg); 3];
        let mut rng = Lcg(11);
        let mut t_ns = 0u64;
        for i in 0..400u64 {
            t_ns += match i {
                150 => 500_000_000, // beyond max_gap_s: restart
                200 => 0,           // not newer: ignored
                _ => 10_000_000 + (i % 3) * 1_000_000,
            };
            let t = t_ns as f32 * 1e-9;
            let z = [
                0.3 + 0.2 * libm::sinf(t) + 0.002 * rng.unit(),
                -1.6 + 0.1 * t + 0.002 * rng.unit(),
                -1.2 - 0.3 * libm::cosf(2.0 * t) + 0.002 * rng.unit(),
            ];
            let got = shared.update(t_ns, z);
            for ((f, &zj), g) in single.iter_mut().zip(z.iter()).zip(got.iter()) {
                let [want] = f.update(t_ns, [zj]);
                assert_eq!(*g, want, "step {i}");
            }
        }
    }

    #[test]
    fn wraps_across_pi_and_restarts_after_a_gap() {
        let mut f = AngleFilter::new(MotionConfig::default().swing);
        let w = 0.5f32;
        let mut e = Estimate::default();
        for i in 0..300u64 {
            let a = 3.0 + w * i as f32 * 0.01; // through π
            [e] = f.update(i * 10_000_000, [wrap_pi(a)]);
        }
        assert!((e.rate_rad_s - w).abs() < 0.02, "{e:?}");
        // a gap above max_gap_s: restart at the new angle with zero rate
        let [e] = f.update(300 * 10_000_000 + 500_000_000, [1.0]);
        assert_eq!(e.rate_rad_s, 0.0);
        assert_eq!(e.angle_rad, 1.0);
        // NaN and old samples change nothing
        assert_eq!(f.update(400 * 10_000_000, [f32::NAN]), [e]);
        assert_eq!(f.update(1, [2.0]), [e]);
    }
}
