//! Constant-velocity Kalman filter in 3D (thesis 4.3.1).
//!
//! State `[x vx y vy z vz]` (eq. 4-3), measurement `[x y z]` (box centre). The model is
//! linear, so the EKF's Jacobians (eq. 4-4, 4-5) are the constant matrices `F(T)` and `H`;
//! the update uses the Joseph form so that the covariance stays symmetric positive definite
//! in f32 over long runs (eq. 4-10 in the printed form loses symmetry numerically).
//!
//! Process noise: white acceleration per axis with spectral density `q` (m²/s³), the
//! standard discretisation `Q = q·[[T³/3, T²/2], [T²/2, T]]`.

use nalgebra::{SMatrix, SVector};

/// State vector `[x vx y vy z vz]`.
pub type State = SVector<f32, 6>;
/// State covariance.
pub type Cov = SMatrix<f32, 6, 6>;
/// Measurement `[x y z]`.
pub type Meas = SVector<f32, 3>;
/// Measurement-space covariance.
pub type MeasCov = SMatrix<f32, 3, 3>;
/// Kalman gain.
pub type Gain = SMatrix<f32, 6, 3>;

/// Noise parameters (from config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfConfig {
    /// White-acceleration spectral density per axis (x, y, z), m²/s³.
    pub accel_psd: [f32; 3],
    /// Measurement standard deviation per axis, m.
    pub meas_std_m: [f32; 3],
    /// Initial velocity standard deviation of a new track, m/s.
    pub init_vel_std_m_s: f32,
}

impl Default for EkfConfig {
    /// The manoeuvring model of the tracker's IMM: a worker starting, stopping or turning at
    /// walking speeds, q = 4 m²/s³ horizontally, 0.4 vertically (the quiet model is in
    /// `imm::ImmConfig`); box centres from 0.4 m clustering are good to ~0.1 m (VLP-16 ±3 cm
    /// plus cluster shape); a new track's velocity is unknown within ~2 m/s.
    fn default() -> Self {
        Self {
            accel_psd: [4.0, 4.0, 0.4],
            meas_std_m: [0.1, 0.1, 0.1],
            init_vel_std_m_s: 2.0,
        }
    }
}

/// (position, velocity) indices of each axis in the state.
const AXES: [(usize, usize); 3] = [(0, 1), (2, 3), (4, 5)];

fn set<const R: usize, const C: usize>(m: &mut SMatrix<f32, R, C>, r: usize, c: usize, v: f32) {
    if let Some(e) = m.get_mut((r, c)) {
        *e = v;
    }
}

/// `F(T)`, eq. (4-3).
pub fn transition(dt_s: f32) -> Cov {
    let mut f = Cov::identity();
    for (p, v) in AXES {
        set(&mut f, p, v, dt_s);
    }
    f
}

/// Discrete white-acceleration process noise `W_k` of eq. (4-7).
pub fn process_noise(dt_s: f32, cfg: &EkfConfig) -> Cov {
    let mut q = Cov::zeros();
    let (t, t2, t3) = (dt_s, dt_s * dt_s, dt_s * dt_s * dt_s);
    for ((p, v), psd) in AXES.iter().copied().zip(cfg.accel_psd) {
        set(&mut q, p, p, psd * t3 / 3.0);
        set(&mut q, p, v, psd * t2 / 2.0);
        set(&mut q, v, p, psd * t2 / 2.0);
        set(&mut q, v, v, psd * t);
    }
    q
}

/// Observation matrix `H` (eq. 4-5): picks the positions.
pub fn observation() -> SMatrix<f32, 3, 6> {
    let mut h = SMatrix::<f32, 3, 6>::zeros();
    for (row, (p, _)) in AXES.iter().enumerate() {
        set(&mut h, row, *p, 1.0);
    }
    h
}

/// Measurement noise `V_k`.
pub fn meas_noise(cfg: &EkfConfig) -> MeasCov {
    let s = cfg.meas_std_m;
    MeasCov::from_diagonal(&SVector::<f32, 3>::new(
        s[0] * s[0],
        s[1] * s[1],
        s[2] * s[2],
    ))
}

/// Position part of a state.
pub fn position(x: &State) -> Meas {
    Meas::new(x.x, x.z, x.a)
}

/// Velocity part of a state.
pub fn velocity(x: &State) -> Meas {
    Meas::new(x.y, x.w, x.b)
}

/// A new track's state and covariance from a first measurement.
pub fn initiate(z: &Meas, cfg: &EkfConfig) -> (State, Cov) {
    let x = State::new(z[0], 0.0, z[1], 0.0, z[2], 0.0);
    let mut p = Cov::zeros();
    let vv = cfg.init_vel_std_m_s * cfg.init_vel_std_m_s;
    for ((pi, vi), s) in AXES.iter().copied().zip(cfg.meas_std_m) {
        set(&mut p, pi, pi, s * s);
        set(&mut p, vi, vi, vv);
    }
    (x, p)
}

/// The state part of the prediction, `F(T) x` (eq. 4-6): each position moves by its velocity.
pub fn predict_state(x: &State, dt_s: f32) -> State {
    let mut xp = *x;
    for [pos, vel] in xp.data.0.iter_mut().flat_map(|c| c.as_chunks_mut::<2>().0) {
        *pos += dt_s * *vel;
    }
    xp
}

/// Prediction, eq. (4-6) and (4-7).
///
/// `F = I + T·E`, where `E` moves each velocity into its position (the state interleaves
/// position and velocity per axis, see `AXES`), so `F P Fᵀ` is two passes of row and column
/// additions (36 multiply-adds) instead of two dense 6×6 products (432), and `Q` is added
/// into its twelve entries in place; a unit test compares it with the dense product.
pub fn predict(x: &State, p: &Cov, dt_s: f32, cfg: &EkfConfig) -> (State, Cov) {
    let xp = predict_state(x, dt_s);
    // column-major storage: `a[j][i]` is row i of column j
    let mut a = p.data.0;
    // F P: row p += T · row v
    for [r_p, r_v] in a.iter_mut().flat_map(|c| c.as_chunks_mut::<2>().0) {
        *r_p += dt_s * *r_v;
    }
    // (F P) Fᵀ: column p += T · column v
    for [c_p, c_v] in a.as_chunks_mut::<2>().0 {
        for (e_p, e_v) in c_p.iter_mut().zip(c_v.iter()) {
            *e_p += dt_s * e_v;
        }
    }
    // + Q (eq. 4-7, as `process_noise`), written into each axis's (position, velocity) block
    let (t, t2, t3) = (dt_s, dt_s * dt_s, dt_s * dt_s * dt_s);
    for (axis, ([col_p, col_v], psd)) in a
        .as_chunks_mut::<2>()
        .0
        .iter_mut()
        .zip(cfg.accel_psd)
        .enumerate()
    {
        let (q_pp, q_pv, q_vv) = (psd * t3 / 3.0, psd * t2 / 2.0, psd * t);
        if let Some([pp, vp]) = col_p.as_chunks_mut::<2>().0.get_mut(axis) {
            *pp += q_pp;
            *vp += q_pv;
        }
        if let Some([pv, vv]) = col_v.as_chunks_mut::<2>().0.get_mut(axis) {
            *pv += q_pv;
            *vv += q_vv;
        }
    }
    // the two passes add in different orders above and below the diagonal: the lower
    // triangle is mirrored so that the result is symmetric bit for bit
    let mut pp = Cov::from_data(nalgebra::ArrayStorage(a));
    pp.fill_upper_triangle_with_lower_triangle();
    (xp, pp)
}

/// The trace of the predicted position covariance, m² (what [`predict`] would give in its
/// position block, without the rest): per axis `P_pp + 2T·P_pv + T²·P_vv + q·T³/3`.
pub fn predicted_position_var_m2(p: &Cov, dt_s: f32, cfg: &EkfConfig) -> f32 {
    let c = &p.data.0;
    let [[pxx, pvx, ..], [_, pvv_x, ..], [_, _, pyy, pvy, ..], [_, _, _, pvv_y, ..], [_, _, _, _, pzz, pvz], [_, _, _, _, _, pvv_z]] =
        c;
    let axis = |pp: f32, pv: f32, vv: f32, q: f32| {
        pp + 2.0 * dt_s * pv + dt_s * dt_s * vv + q * dt_s * dt_s * dt_s / 3.0
    };
    let [qx, qy, qz] = cfg.accel_psd;
    axis(*pxx, *pvx, *pvv_x, qx) + axis(*pyy, *pvy, *pvv_y, qy) + axis(*pzz, *pvz, *pvv_z, qz)
}

/// Rows `H M` of a 6-column matrix: its position rows (0, 2, 4).
fn position_rows(m: &Cov) -> SMatrix<f32, 3, 6> {
    SMatrix::from_data(nalgebra::ArrayStorage(
        m.data.0.map(|[e0, _, e2, _, e4, _]| [e0, e2, e4]),
    ))
}

/// Columns `M Hᵀ` of a 6-row matrix: its position columns (0, 2, 4).
fn position_cols(m: &Cov) -> Gain {
    let [c0, _, c2, _, c4, _] = m.data.0;
    Gain::from_data(nalgebra::ArrayStorage([c0, c2, c4]))
}

/// Predicted measurement and innovation covariance `S = H P Hᵀ + V` (H picks the position
/// rows and columns).
pub fn innovation_cov(p: &Cov, cfg: &EkfConfig) -> MeasCov {
    let [c0, _, c2, _, c4, _] = position_rows(p).data.0;
    let s = MeasCov::from_data(nalgebra::ArrayStorage([c0, c2, c4])) + meas_noise(cfg);
    (s + s.transpose()) * 0.5
}

/// Kalman gain, eq. (4-8); `None` if `S` is not invertible (never for a PSD `P` and `V > 0`).
pub fn gain(p: &Cov, s: &MeasCov) -> Option<Gain> {
    gain_and_inverse(p, s).map(|(k, _)| k)
}

/// The Kalman gain of eq. (4-8) and the `S⁻¹` it was made with (the likelihoods need it too:
/// one inversion, not two).
pub fn gain_and_inverse(p: &Cov, s: &MeasCov) -> Option<(Gain, MeasCov)> {
    let s_inv = s.try_inverse()?;
    Some((position_cols(p) * s_inv, s_inv))
}

/// Joseph-form update with one measurement, eq. (4-9) and (4-10):
/// `P⁺ = (I − K H) P⁻ (I − K H)ᵀ + K V Kᵀ`.
pub fn update(x: &State, p: &Cov, z: &Meas, cfg: &EkfConfig) -> Option<(State, Cov)> {
    let s = innovation_cov(p, cfg);
    let k = gain(p, &s)?;
    let nu = z - observation() * x;
    Some((x + k * nu, joseph(p, &k, cfg)))
}

/// The Joseph-form posterior covariance for gain `k`.
///
/// With `A = I − K H`: `A P = P − K (H P)` and `(A P) Aᵀ = A P − (A P Hᵀ) Kᵀ`, where `H`
/// only picks rows or columns (324 multiplications instead of 702 for the dense form; a unit
/// test compares both).
pub fn joseph(p: &Cov, k: &Gain, cfg: &EkfConfig) -> Cov {
    let ap = p - k * position_rows(p);
    let apa = ap - position_cols(&ap) * k.transpose();
    symmetrize(&(apa + k * meas_noise(cfg) * k.transpose()))
}

/// The JPDA posterior covariance (thesis 4.3.2, combined innovation):
/// `β₀·P + (1 − β₀)·P_c + K P̃ Kᵀ`, with `P_c` the Joseph-form posterior of one measurement and
/// `P̃ = Σ_j β_j ν_j ν_jᵀ − ν̄ ν̄ᵀ` the spread of the innovations (`spread`, positive
/// semi-definite because `Σ_j β_j ≤ 1`).
///
/// `P_c`'s `K V Kᵀ` term and the spread share the gain on both sides, so they are taken as
/// one product `K ((1 − β₀) V + P̃) Kᵀ`; every term stays a non-negative multiple or a
/// congruence of a positive semi-definite matrix, as in the Joseph form (a unit test compares
/// it with the two products, a property test keeps tracks positive definite).
///
/// The result is symmetric, so only its lower triangle is computed, as rank-one updates
/// (`syger`: `(A P) Aᵀ = A P − Σ_m (A P Hᵀ)_m K_mᵀ`, `K N Kᵀ = Σ_m (K N)_m K_mᵀ` over the
/// three measurement columns) and mirrored: about half the multiplications of the full
/// products, and no symmetrising pass.
pub fn jpda_posterior_cov(p: &Cov, k: &Gain, beta0: f32, spread: &MeasCov, cfg: &EkfConfig) -> Cov {
    let w = 1.0 - beta0;
    let ap = p - k * position_rows(p);
    let ap_h = position_cols(&ap);
    let kn = k * (meas_noise(cfg) * w + spread);
    let mut out = p * beta0 + ap * w;
    for ((a, n), kc) in ap_h
        .column_iter()
        .zip(kn.column_iter())
        .zip(k.column_iter())
    {
        out.syger(-w, &a, &kc, 1.0);
        out.syger(1.0, &n, &kc, 1.0);
    }
    out.fill_upper_triangle_with_lower_triangle();
    out
}

/// Magnitude below which a state or covariance entry is set to zero (SI units: m, m/s, m²,
/// m²/s, m²/s²): a micrometre's variance is 10⁻¹² m², against a measurement noise of
/// (0.1 m)², so nothing physical is lost.
///
/// Why at all: a still object measured at the same place every pass (the same points give the
/// same box centre) has velocities and cross-axis covariances that decay geometrically towards
/// zero and would pass through IEEE subnormal floats, which x86 processors handle in microcode
/// about a hundred times slower. The safety step's time must not depend on how long an object
/// stood still (the step benchmark's typical case: detection steps of 20 µs median with
/// subnormals, 3.4 µs with the processor's flush-to-zero mode set). The processor's mode needs
/// `unsafe` and differs per architecture, so the filter flushes its own values; products of two
/// entries at or above this, and of three, stay normal (10⁻³⁶ > 1.2·10⁻³⁸). A threshold of
/// 10⁻¹⁵ left the benchmark's detection steps at 6.9 µs: triple products (a gain's cross-axis
/// term times a difference times `1 − β₀`) still went subnormal.
pub const NEGLIGIBLE: f32 = 1.0e-12;

/// Sets every entry of `m` smaller in magnitude than [`NEGLIGIBLE`] to zero (NaN stays NaN).
pub fn flush_negligible<const R: usize, const C: usize>(m: &mut SMatrix<f32, R, C>) {
    for v in m.iter_mut() {
        // a select, not a branch: the same instructions whatever the values
        *v = if v.abs() < NEGLIGIBLE { 0.0 } else { *v };
    }
}

/// `(A + Aᵀ)/2`.
pub fn symmetrize(a: &Cov) -> Cov {
    (a + a.transpose()) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn eq_4_3_moves_position_by_velocity() {
        let x = State::new(1.0, 2.0, 3.0, -1.0, 0.5, 0.0);
        let xp = transition(0.1) * x;
        assert!((xp[0] - 1.2).abs() < 1e-6);
        assert!((xp[2] - 2.9).abs() < 1e-6);
        assert!((xp[4] - 0.5).abs() < 1e-6);
        assert_eq!(velocity(&xp), velocity(&x));
    }

    #[test]
    fn hand_worked_1d_update() {
        // x axis only: P = diag(1, 1) on (x, vx), R = 1 → K = [0.5, 0], x⁺ = 0.5 z.
        let cfg = EkfConfig {
            accel_psd: [0.0; 3],
            meas_std_m: [1.0; 3],
            init_vel_std_m_s: 1.0,
        };
        let x = State::zeros();
        let p = Cov::identity();
        let (x1, p1) = update(&x, &p, &Meas::new(2.0, 0.0, 0.0), &cfg).expect("update");
        assert!((x1[0] - 1.0).abs() < 1e-6);
        assert!(x1[1].abs() < 1e-6);
        assert!(
            (p1[(0, 0)] - 0.5).abs() < 1e-6,
            "(1 − 0.5)²·1 + 0.5²·1 = 0.5"
        );
        assert!((p1[(1, 1)] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn converges_on_constant_velocity() {
        let cfg = EkfConfig::default();
        let (mut x, mut p) = initiate(&Meas::new(10.0, 0.0, 0.9), &cfg);
        for k in 1..50 {
            let t = k as f32 * 0.1;
            let (xp, pp) = predict(&x, &p, 0.1, &cfg);
            let z = Meas::new(10.0 - 1.0 * t, 0.5 * t, 0.9);
            (x, p) = update(&xp, &pp, &z, &cfg).expect("update");
        }
        assert!((x[1] + 1.0).abs() < 0.1, "vx {}", x[1]);
        assert!((x[3] - 0.5).abs() < 0.1, "vy {}", x[3]);
    }

    /// A full SPD covariance with cross-axis terms (what JPDA's spread term leaves).
    fn coupled_cov() -> Cov {
        let a = SMatrix::<f32, 6, 6>::from_fn(|i, j| ((i * 7 + j * 3) % 5) as f32 * 0.1 - 0.2);
        a * a.transpose() + Cov::identity() * 0.05
    }

    fn close(a: &Cov, b: &Cov) -> bool {
        (a - b).abs().max() <= 1e-5 * b.abs().max().max(1.0)
    }

    #[test]
    fn structured_prediction_is_the_dense_product() {
        let cfg = EkfConfig::default();
        let p = coupled_cov();
        let x = State::new(1.0, 2.0, 3.0, -1.0, 0.5, 0.25);
        for dt in [0.0, 0.01, 0.1, 0.7] {
            let f = transition(dt);
            let dense = symmetrize(&(f * p * f.transpose() + process_noise(dt, &cfg)));
            let (xp, pp) = predict(&x, &p, dt, &cfg);
            assert!((xp - f * x).abs().max() < 1e-6);
            assert!(close(&pp, &dense), "dt {dt}: {pp} vs {dense}");
            let trace = dense[(0, 0)] + dense[(2, 2)] + dense[(4, 4)];
            assert!((predicted_position_var_m2(&p, dt, &cfg) - trace).abs() < 1e-5 * trace);
        }
    }

    #[test]
    fn structured_update_is_the_dense_joseph_form() {
        let cfg = EkfConfig::default();
        let p = coupled_cov();
        let h = observation();
        let s_dense = h * p * h.transpose() + meas_noise(&cfg);
        let s = innovation_cov(&p, &cfg);
        assert!((s - s_dense).abs().max() < 1e-6);
        let k = gain(&p, &s).expect("S invertible");
        let k_dense = p * h.transpose() * s_dense.try_inverse().expect("inverse");
        assert!((k - k_dense).abs().max() < 1e-5);
        let i_kh = Cov::identity() - k * h;
        let dense =
            symmetrize(&(i_kh * p * i_kh.transpose() + k * meas_noise(&cfg) * k.transpose()));
        assert!(close(&joseph(&p, &k, &cfg), &dense));
    }

    #[test]
    fn jpda_covariance_is_the_mixture_of_its_terms() {
        let cfg = EkfConfig::default();
        let p = coupled_cov();
        let k = gain(&p, &innovation_cov(&p, &cfg)).expect("S invertible");
        let nu = [Meas::new(0.3, -0.1, 0.05), Meas::new(-0.2, 0.25, 0.0)];
        let beta = [0.5f32, 0.3];
        let beta0 = 1.0 - beta.iter().sum::<f32>();
        let nu_bar = nu[0] * beta[0] + nu[1] * beta[1];
        let spread = nu[0] * nu[0].transpose() * beta[0] + nu[1] * nu[1].transpose() * beta[1]
            - nu_bar * nu_bar.transpose();
        for b0 in [beta0, 0.0, 1.0] {
            let reference = symmetrize(
                &(p * b0 + joseph(&p, &k, &cfg) * (1.0 - b0) + k * spread * k.transpose()),
            );
            assert!(close(
                &jpda_posterior_cov(&p, &k, b0, &spread, &cfg),
                &reference
            ));
        }
    }

    fn is_spd(p: &Cov) -> bool {
        let sym = (p - p.transpose()).abs().max() <= 1e-4 * p.abs().max().max(1.0);
        sym && nalgebra::Cholesky::new(*p).is_some()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, rng_seed: proptest::test_runner::RngSeed::Fixed(0x5AFE), ..ProptestConfig::default() })]
        /// Over random sequences of predictions (dt 1 ms..0.5 s) and measurements (±50 m,
        /// sometimes missing), the covariance stays symmetric positive definite.
        #[test]
        fn covariance_stays_spd(steps in proptest::collection::vec((0.001f32..0.5, -50.0f32..50.0, -50.0f32..50.0, -2.0f32..3.0, any::<bool>()), 1..200)) {
            let cfg = EkfConfig::default();
            let (mut x, mut p) = initiate(&Meas::new(0.0, 0.0, 0.0), &cfg);
            for (dt, mx, my, mz, measured) in steps {
                let (xp, pp) = predict(&x, &p, dt, &cfg);
                prop_assert!(is_spd(&pp), "prior not SPD: {pp}");
                (x, p) = if measured {
                    update(&xp, &pp, &Meas::new(mx, my, mz), &cfg).expect("S invertible")
                } else {
                    (xp, pp)
                };
                prop_assert!(is_spd(&p), "posterior not SPD: {p}");
            }
        }
    }
}
