//! Interacting multiple models (IMM; Blom & Bar-Shalom 1988, as in Bar-Shalom, Li &
//! Kirubarajan, *Estimation with Applications to Tracking and Navigation*, ch. 11.6) of two
//! constant-velocity models of eq. 4-3 that differ only in their white-acceleration density: a
//! *quiet* one (a person walking steadily, a parked vehicle) and a *manoeuvring* one (starting,
//! stopping, turning). One constant-velocity filter has to choose one density: a low one gives
//! good velocities on steady walkers and lags every manoeuvre, a high one follows manoeuvres and
//! turns measurement noise into velocity noise (the walker's velocity error RMS at 10 Hz with
//! 5 cm noise was 0.18 m/s with q = 1 m²/s³). The IMM runs both, weighs them by how well each
//! predicted the measurements, and mixes them every step.
//!
//! One step of a track (at each measurement time): [`mix`] (mode transition over `dt` and the
//! mixed initial estimates) → predict each model (`ekf::predict` with its own density) → the
//! combined prediction for gating and association ([`combine`]) → update each model with the
//! association's weights → [`update_probabilities`] with each model's likelihood → [`combine`].
//!
//! Mode switches follow a continuous-time Markov chain: a model is left with probability
//! `1 − exp(−dt/τ)` over `dt`, `τ` its mean sojourn time, so that the chain does not depend on
//! how often measurements come.

use crate::ekf::{Cov, State};

/// Number of models: quiet, manoeuvring.
pub const MODES: usize = 2;

/// Index of the quiet model.
pub const QUIET: usize = 0;
/// Index of the manoeuvring model.
pub const MANOEUVRE: usize = 1;

/// Parameters of the two-model IMM (from config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImmConfig {
    /// White-acceleration density of the quiet model per axis, m²/s³ (the manoeuvring model's
    /// is `EkfConfig::accel_psd`).
    pub quiet_accel_psd: [f32; 3],
    /// Mean time in the quiet model before a manoeuvre, s.
    pub quiet_mean_s: f32,
    /// Mean duration of a manoeuvre, s.
    pub manoeuvre_mean_s: f32,
}

impl Default for ImmConfig {
    /// Quiet 0.1 m²/s³ horizontally (0.01 vertically), manoeuvres 1 s long every 3 s on
    /// average: with the manoeuvring model's 4 m²/s³ these gave, in a simulation of the filter
    /// alone (10 Hz, 5 cm noise), a steady walker's velocity error RMS of 0.08 m/s (one
    /// constant-velocity filter with 1 m²/s³: 0.17) and, after a 1.5 m/s walker turned 90°,
    /// 0.65 m/s RMS over the next 1.5 s (the single filter: 0.60). The tracker's tests measure
    /// the same with the whole tracker.
    fn default() -> Self {
        Self {
            quiet_accel_psd: [0.1, 0.1, 0.01],
            quiet_mean_s: 3.0,
            manoeuvre_mean_s: 1.0,
        }
    }
}

/// `[[π_ij]]`: the probability of being in model `j` after `dt_s` having been in `i`.
pub fn transition(dt_s: f32, cfg: &ImmConfig) -> [[f32; MODES]; MODES] {
    let leave = |mean_s: f32| {
        if mean_s > 0.0 && dt_s > 0.0 {
            1.0 - libm::expf(-dt_s / mean_s)
        } else {
            0.0
        }
    };
    let (a, b) = (leave(cfg.quiet_mean_s), leave(cfg.manoeuvre_mean_s));
    [[1.0 - a, a], [b, 1.0 - b]]
}

/// The mixing step: the predicted model probabilities `c_j = Σ_i π_ij μ_i` and each model's
/// mixed initial estimate `x0_j = Σ_i μ_i|j x_i`, `P0_j = Σ_i μ_i|j (P_i + (x_i − x0_j)(…)ᵀ)`,
/// with `μ_i|j = π_ij μ_i / c_j`.
pub fn mix(
    x: &[State; MODES],
    p: &[Cov; MODES],
    mu: &[f32; MODES],
    dt_s: f32,
    cfg: &ImmConfig,
) -> ([f32; MODES], [State; MODES], [Cov; MODES]) {
    let pi = transition(dt_s, cfg);
    let mut c = [0.0f32; MODES];
    for (j, cj) in c.iter_mut().enumerate() {
        *cj = pi
            .iter()
            .zip(mu.iter())
            .map(|(row, &m)| row.get(j).copied().unwrap_or(0.0) * m)
            .sum();
    }
    let mut x0 = *x;
    let mut p0 = *p;
    for j in 0..MODES {
        let cj = c.get(j).copied().unwrap_or(0.0);
        if cj <= 1.0e-12 {
            continue; // a model nobody can be in keeps its own estimate
        }
        let w: [f32; MODES] = core::array::from_fn(|i| {
            pi.get(i).and_then(|r| r.get(j)).copied().unwrap_or(0.0)
                * mu.get(i).copied().unwrap_or(0.0)
                / cj
        });
        let (xm, pm) = combine(x, p, &w);
        if let (Some(xs), Some(ps)) = (x0.get_mut(j), p0.get_mut(j)) {
            *xs = xm;
            *ps = pm;
        }
    }
    (c, x0, p0)
}

/// The moment-matched combination `x = Σ w_j x_j`, `P = Σ w_j (P_j + (x_j − x)(x_j − x)ᵀ)`
/// (weights summing to 1).
///
/// One pass of multiply-adds over the stored columns per model (no temporaries, no
/// symmetrising pass): with symmetric `P_j` every entry equals its mirror bit for bit, and the
/// lower triangle is mirrored at the end so that the result is symmetric whatever comes in.
pub fn combine(x: &[State; MODES], p: &[Cov; MODES], w: &[f32; MODES]) -> (State, Cov) {
    let mut xm = State::zeros();
    for (xi, &wi) in x.iter().zip(w.iter()) {
        xm += xi * wi;
    }
    let mut pm = Cov::zeros();
    for ((xi, pi), &wi) in x.iter().zip(p.iter()).zip(w.iter()) {
        let mut d = xi - xm;
        crate::ekf::flush_negligible(&mut d);
        let [d] = d.data.0;
        for ((out_col, p_col), &d_c) in pm.data.0.iter_mut().zip(pi.data.0.iter()).zip(d.iter()) {
            for ((out, &p_rc), &d_r) in out_col.iter_mut().zip(p_col.iter()).zip(d.iter()) {
                *out += wi * (p_rc + d_r * d_c);
            }
        }
    }
    pm.fill_upper_triangle_with_lower_triangle();
    (xm, pm)
}

/// `μ_j ∝ Λ_j c_j`. When no model explains the data (every likelihood 0 or not finite) the
/// predicted probabilities are kept; a probability never falls below 10⁻⁶, so that a model can
/// always come back.
pub fn update_probabilities(c: [f32; MODES], likelihood: [f64; MODES]) -> [f32; MODES] {
    if likelihood.iter().any(|l| !l.is_finite()) {
        return c;
    }
    let raw: [f64; MODES] = core::array::from_fn(|j| {
        likelihood.get(j).copied().unwrap_or(0.0).max(0.0)
            * f64::from(c.get(j).copied().unwrap_or(0.0))
    });
    let total: f64 = raw.iter().sum();
    if !(total.is_finite() && total > 0.0) {
        return c;
    }
    let floor = 1.0e-6f64;
    let mut mu: [f64; MODES] = raw.map(|r| (r / total).max(floor));
    let s: f64 = mu.iter().sum();
    for m in mu.iter_mut() {
        *m /= s;
    }
    mu.map(|m| m as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transition_rows_are_probabilities_and_depend_on_time_only() {
        let cfg = ImmConfig::default();
        let t = transition(0.1, &cfg);
        for row in t {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        }
        // leaving the manoeuvre within 0.1 s: 1 − e^(−0.1/1) = 0.0952
        assert!((t[1][0] - 0.095_162_58).abs() < 1e-6);
        // two steps of 50 ms leave as often as one of 100 ms (the chain is in time, not steps)
        let h = transition(0.05, &cfg);
        let two = [
            [
                h[0][0] * h[0][0] + h[0][1] * h[1][0],
                h[0][0] * h[0][1] + h[0][1] * h[1][1],
            ],
            [
                h[1][0] * h[0][0] + h[1][1] * h[1][0],
                h[1][0] * h[0][1] + h[1][1] * h[1][1],
            ],
        ];
        // equal up to the chain's own mixing within the step (second order in dt)
        for i in 0..2 {
            for j in 0..2 {
                assert!((two[i][j] - t[i][j]).abs() < 5e-3, "{two:?} vs {t:?}");
            }
        }
        assert_eq!(transition(0.0, &cfg), [[1.0, 0.0], [0.0, 1.0]]);
    }

    #[test]
    fn combination_of_equal_models_is_the_model() {
        let x = State::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0);
        let p = Cov::identity() * 0.3;
        let (xm, pm) = combine(&[x, x], &[p, p], &[0.4, 0.6]);
        assert!((xm - x).abs().max() < 1e-6);
        assert!((pm - p).abs().max() < 1e-6);
        // two models 2 m apart along x, half each: the spread adds (1 m)² to x's variance
        let x2 = State::new(3.0, 2.0, 3.0, 4.0, 5.0, 6.0);
        let (xm, pm) = combine(&[x, x2], &[p, p], &[0.5, 0.5]);
        assert!((xm[0] - 2.0).abs() < 1e-6);
        assert!((pm[(0, 0)] - 1.3).abs() < 1e-5);
    }

    #[test]
    fn probabilities_follow_the_likelihoods() {
        let mu = update_probabilities([0.5, 0.5], [3.0, 1.0]);
        assert!((mu[0] - 0.75).abs() < 1e-6);
        assert_eq!(update_probabilities([0.3, 0.7], [0.0, 0.0]), [0.3, 0.7]);
        assert_eq!(
            update_probabilities([0.3, 0.7], [f64::NAN, 1.0]),
            [0.3, 0.7]
        );
        let mu = update_probabilities([0.5, 0.5], [1.0, 0.0]);
        assert!(mu[1] > 0.0 && mu[1] < 1e-5, "{mu:?}");
    }
}
