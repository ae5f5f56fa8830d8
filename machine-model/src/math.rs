//! The two scalar helpers every geometric formula of the stack shares: a clamp that cannot
//! panic and the one angle wrap.

/// `x` limited to `[lo, hi]` without `f32::clamp`'s panic when `lo > hi` or a bound is NaN
/// (a misconfigured limit must not stop the safety function): `lo` wins when `x < lo`, else
/// `hi` when `x > hi`; a NaN `x` stays NaN, as with `f32::clamp` (every input is checked
/// finite before it gets here). Two compare-selects, no NaN ordering. Every clamp in
/// safety-core and this crate goes through it (clippy's `disallowed-methods` refuses
/// `f32::clamp` there).
#[inline]
pub fn clamp(x: f32, lo: f32, hi: f32) -> f32 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// `a` wrapped to (−π, π], rad (the one angle wrap of the stack: safety-core's indices,
/// mapping's dig cycles and hil's simulator use it).
pub fn wrap_pi(a: f32) -> f32 {
    let tau = 2.0 * core::f32::consts::PI;
    let w = a - tau * libm::floorf((a + core::f32::consts::PI) / tau);
    if w <= -core::f32::consts::PI {
        w + tau
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::PI;

    #[test]
    fn clamp_never_panics_and_lo_wins_an_inverted_range() {
        assert_eq!(clamp(5.0, 0.0, 1.0), 1.0);
        assert_eq!(clamp(-5.0, 0.0, 1.0), 0.0);
        assert_eq!(clamp(0.5, 0.0, 1.0), 0.5);
        // inverted bounds (f32::clamp panics): x < lo gives lo, else x > hi gives hi
        assert_eq!(clamp(0.5, 1.0, 0.0), 1.0);
        assert_eq!(clamp(0.5, f32::NAN, 1.0), 0.5);
        assert!(clamp(f32::NAN, 0.0, 1.0).is_nan());
    }

    #[test]
    fn wrap_pi_hand_values() {
        // by hand: 3π/2 ≡ −π/2, −3π/2 ≡ π/2, −π ≡ π (the half-open end), 6.5π ≡ π/2
        let cases = [
            (1.5 * PI, -0.5 * PI),
            (-1.5 * PI, 0.5 * PI),
            (-PI, PI),
            (PI, PI),
            (6.5 * PI, 0.5 * PI),
            (0.25, 0.25),
        ];
        for (a, want) in cases {
            let w = wrap_pi(a);
            assert!((w - want).abs() < 1e-5, "wrap_pi({a}) = {w}, want {want}");
            assert!(w > -PI && w <= PI + 1e-6);
        }
    }
}
