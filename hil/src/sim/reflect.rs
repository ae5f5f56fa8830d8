//! What the simulated VLP-16 reports as a return's intensity: its calibrated reflectivity
//! (0-100 for diffuse reflectors, the fraction of the laser light a white Lambertian target of
//! that reflectance would return; 101-255 retro-reflectors; VLP-16 user manual, 9.1), from the
//! surface's diffuse reflectance at 905 nm, the angle of incidence and the range:
//!
//! `reading = 100 · ρ · cos θ · η(r)`, plus noise.
//!
//! - `ρ cos θ`: a Lambertian surface returns in proportion to the cosine of the incidence angle;
//!   the sensor's calibration compensates the range, not the angle, so a grazing ray reads low.
//! - `η(r) = 1 − exp(−r / NEAR_FIELD_M)`: the receiver's optics see less of a return very close
//!   to the head (ASSUMPTION: Velodyne publishes no near-field curve; a 0.7 m scale keeps
//!   η ≥ 0.94 beyond 2 m).
//! - noise: Gaussian, [`NOISE_COUNTS`] plus [`NOISE_FRACTION`] of the reading (ASSUMPTION:
//!   speckle and detector noise; the VLP-16 reports whole counts).
//!
//! The simulator's own model: the stack only reads the counts.

/// The near-field scale of η(r), m.
pub const NEAR_FIELD_M: f32 = 0.7;
/// Noise floor, counts (1σ).
pub const NOISE_COUNTS: f32 = 1.0;
/// Noise proportional to the reading (1σ).
pub const NOISE_FRACTION: f32 = 0.05;

/// The noiseless calibrated reading of a diffuse surface of `reflectance` (0..1) hit at
/// `cos_incidence` (the cosine between the ray and the surface normal) from `range_m`.
pub fn diffuse_reading(reflectance: f32, cos_incidence: f32, range_m: f32) -> f32 {
    let rho = if reflectance.is_finite() {
        reflectance.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let cos = if cos_incidence.is_finite() {
        cos_incidence.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let near = 1.0 - (-range_m.max(0.0) / NEAR_FIELD_M).exp();
    100.0 * rho * cos * near
}

/// The reported count for a noiseless `reading` and a standard normal sample `unit`: the
/// reading plus its noise, rounded, within 0..=255.
pub fn counts(reading: f32, unit: f32) -> u8 {
    let sigma = NOISE_COUNTS + NOISE_FRACTION * reading.max(0.0);
    let v = reading + sigma * if unit.is_finite() { unit } else { 0.0 };
    v.round().clamp(0.0, 255.0) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    /// By hand: a 50 % surface seen square-on from 10 m reads 100 · 0.5 · 1 · (1 − e^(−10/0.7))
    /// ≈ 50.0; at 60° from its normal, half; edge-on, nothing; out-of-range inputs are held to
    /// the physical range, not passed through.
    #[test]
    fn a_lambertian_surface_reads_its_reflectance_times_the_cosine() {
        assert!((diffuse_reading(0.5, 1.0, 10.0) - 50.0).abs() < 1e-3);
        assert!((diffuse_reading(0.5, 0.5, 10.0) - 25.0).abs() < 1e-3);
        assert_eq!(diffuse_reading(0.5, 0.0, 10.0), 0.0);
        let near = diffuse_reading(0.5, 1.0, 0.7);
        assert!(
            (near - 50.0 * (1.0 - (-1.0f32).exp())).abs() < 1e-3,
            "{near}"
        );
        assert_eq!(
            diffuse_reading(2.0, 1.0, 100.0),
            diffuse_reading(1.0, 1.0, 100.0)
        );
        assert_eq!(diffuse_reading(f32::NAN, 1.0, 10.0), 0.0);
        assert_eq!(diffuse_reading(0.5, -1.0, 10.0), 0.0);
    }

    #[test]
    fn counts_round_and_saturate() {
        assert_eq!(counts(22.4, 0.0), 22);
        // 1σ at a reading of 20 is 1 + 1 = 2 counts
        assert_eq!(counts(20.0, 1.0), 22);
        assert_eq!(counts(20.0, -30.0), 0);
        assert_eq!(counts(300.0, 0.0), 255);
        assert_eq!(counts(20.0, f32::NAN), 20);
    }
}
