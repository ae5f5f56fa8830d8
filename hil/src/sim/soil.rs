//! The soil's resistance to the bucket's cutting edge: the fundamental earthmoving equation
//! (Reece 1964, in McKyes' two-dimensional wedge form, McKyes 1985 ch. 4),
//!
//! `F = w (γ d² N_γ + c d N_c + q d N_q)`,
//!
//! with the bucket's width `w`, the cutting depth `d`, the soil's unit weight `γ`, cohesion `c`
//! and the surcharge `q` on the surface ahead; the N factors follow from the rake angle `α` of
//! the edge, the soil's internal friction angle `φ`, the soil-steel friction angle `δ` and the
//! failure plane's angle `β`, which the soil takes where `F` is least (passive failure):
//!
//! - `N_γ = (cot α + cot β) / (2 [cos(α+δ) + sin(α+δ) cot(β+φ)])`
//! - `N_c = (1 + cot β cot(β+φ)) / (cos(α+δ) + sin(α+δ) cot(β+φ))`
//! - `N_q = (cot α + cot β) / (cos(α+δ) + sin(α+δ) cot(β+φ))`
//!
//! `F` acts on the edge at `δ` from its normal: against the travel `F sin(α+δ)`, and pulling
//! the edge into the ground `F cos(α+δ)`. The adhesion term (soil sticking to steel) and
//! inertia are left out (ASSUMPTION: slow digging in soils of little adhesion).
//!
//! The simulator's own model: the stack never computes a soil force.

/// A soil's mechanical properties.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SoilProperties {
    /// Unit weight γ, N/m³.
    pub unit_weight_n_m3: f32,
    /// Cohesion c, Pa.
    pub cohesion_pa: f32,
    /// Internal friction angle φ, deg.
    pub friction_deg: f32,
    /// Soil-steel friction angle δ, deg.
    pub steel_friction_deg: f32,
}

impl SoilProperties {
    /// The bare ground where a scenario names no material: a sandy loam (Wong, Theory of
    /// Ground Vehicles, 4th ed., table 2.3: c 1.72 kPa, φ 29°; γ 16 kN/m³; δ 2/3 φ).
    pub const DEFAULT_GROUND: Self = Self {
        unit_weight_n_m3: 16_000.0,
        cohesion_pa: 1_720.0,
        friction_deg: 29.0,
        steel_friction_deg: 19.0,
    };

    /// The first property out of its physical range, with the range; None when all are in it.
    pub fn out_of_range(&self) -> Option<(&'static str, &'static str)> {
        let ok = |v: f32, lo: f32, hi: f32| v.is_finite() && v >= lo && v <= hi;
        if !ok(self.unit_weight_n_m3, 5_000.0, 30_000.0) {
            return Some(("unit_weight_n_m3", "in [5000, 30000] N/m³"));
        }
        if !ok(self.cohesion_pa, 0.0, 200_000.0) {
            return Some(("cohesion_pa", "in [0, 200000] Pa"));
        }
        if !ok(self.friction_deg, 0.0, 50.0) {
            return Some(("friction_deg", "in [0, 50]°"));
        }
        if !ok(self.steel_friction_deg, 0.0, self.friction_deg) {
            return Some(("steel_friction_deg", "in [0, friction_deg]°"));
        }
        None
    }
}

/// The soil's force on a cutting edge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CuttingForce {
    /// The whole force `F`, N.
    pub total_n: f64,
    /// Its component against the edge's travel, `F sin(α+δ)`, N.
    pub against_travel_n: f64,
    /// Its component across the travel, into the ground, `F cos(α+δ)`, N.
    pub into_ground_n: f64,
    /// The failure plane's angle β where `F` is least, rad.
    pub failure_rad: f64,
}

/// Rake angles the wedge model is used for, rad: a blade lying flatter than 10° to its travel
/// or leaning back past 150° is outside the model's range (clamped to it).
pub const RAKE_RANGE_RAD: [f64; 2] = [
    10.0 * std::f64::consts::PI / 180.0,
    150.0 * std::f64::consts::PI / 180.0,
];

/// The failure angles searched, rad (0.1° steps from 1° to 89°).
const FAILURE_STEPS: usize = 881;

/// `F` for an edge of `width_m` at `depth_m` and rake `rake_rad` (between the edge's face and
/// its travel, measured in the soil: 90° a vertical blade) in `soil` with `surcharge_pa` on the
/// surface ahead. Zero at zero depth or width.
pub fn cutting_force(
    soil: &SoilProperties,
    width_m: f64,
    depth_m: f64,
    rake_rad: f64,
    surcharge_pa: f64,
) -> CuttingForce {
    let none = CuttingForce {
        total_n: 0.0,
        against_travel_n: 0.0,
        into_ground_n: 0.0,
        failure_rad: 0.0,
    };
    if !(depth_m > 0.0 && width_m > 0.0 && rake_rad.is_finite()) {
        return none;
    }
    let alpha = rake_rad.clamp(RAKE_RANGE_RAD[0], RAKE_RANGE_RAD[1]);
    let phi = f64::from(soil.friction_deg).to_radians();
    let delta = f64::from(soil.steel_friction_deg).to_radians();
    let (gamma, c) = (
        f64::from(soil.unit_weight_n_m3),
        f64::from(soil.cohesion_pa),
    );
    let q = surcharge_pa.max(0.0);
    let cot = |x: f64| x.cos() / x.sin();
    let mut best: Option<(f64, f64)> = None;
    for k in 0..FAILURE_STEPS {
        let beta = (1.0 + 0.1 * k as f64).to_radians();
        let den = (alpha + delta).cos() + (alpha + delta).sin() * cot(beta + phi);
        if !(den > 1e-9 && beta + phi < std::f64::consts::PI) {
            continue;
        }
        let n_gamma = (cot(alpha) + cot(beta)) / (2.0 * den);
        let n_c = (1.0 + cot(beta) * cot(beta + phi)) / den;
        let n_q = (cot(alpha) + cot(beta)) / den;
        let f =
            width_m * (gamma * depth_m * depth_m * n_gamma + c * depth_m * n_c + q * depth_m * n_q);
        if f.is_finite() && f > 0.0 && best.is_none_or(|(b, _)| f < b) {
            best = Some((f, beta));
        }
    }
    let Some((f, beta)) = best else {
        return none;
    };
    CuttingForce {
        total_n: f,
        against_travel_n: f * (alpha + delta).sin(),
        into_ground_n: f * (alpha + delta).cos(),
        failure_rad: beta,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn soil(c_pa: f32, phi_deg: f32, delta_deg: f32) -> SoilProperties {
        SoilProperties {
            unit_weight_n_m3: 18_000.0,
            cohesion_pa: c_pa,
            friction_deg: phi_deg,
            steel_friction_deg: delta_deg,
        }
    }

    /// A smooth vertical wall pushed into the soil is Rankine's passive case (an independent
    /// closed form): `F/w = ½ γ d² K_p + 2 c d √K_p`, `K_p = tan²(45° + φ/2)`, the failure plane
    /// at 45° − φ/2 from the horizontal. φ 30°: K_p = 3.
    #[test]
    fn a_smooth_vertical_blade_meets_rankines_passive_pressure() {
        let (d, w) = (0.3, 0.5);
        let dry = cutting_force(&soil(0.0, 30.0, 0.0), w, d, 90f64.to_radians(), 0.0);
        let rankine = w * 0.5 * 18_000.0 * d * d * 3.0;
        assert!(
            (dry.total_n - rankine).abs() < 1e-3 * rankine,
            "{dry:?} vs {rankine}"
        );
        assert!(
            (dry.failure_rad.to_degrees() - 30.0).abs() < 0.15,
            "{dry:?}"
        );
        // all of it against the travel, none into the ground (δ = 0 on a vertical face)
        assert!((dry.against_travel_n - dry.total_n).abs() < 1e-9);
        assert!(dry.into_ground_n.abs() < 1e-6 * dry.total_n);
        let with_c = cutting_force(&soil(5_000.0, 30.0, 0.0), w, d, 90f64.to_radians(), 0.0);
        let rankine_c = rankine + w * 2.0 * 5_000.0 * d * 3f64.sqrt();
        assert!(
            (with_c.total_n - rankine_c).abs() < 1e-3 * rankine_c,
            "{with_c:?} vs {rankine_c}"
        );
        // a surcharge q on the surface: Rankine's q d K_p
        let with_q = cutting_force(&soil(0.0, 30.0, 0.0), w, d, 90f64.to_radians(), 2_000.0);
        let rankine_q = rankine + w * 2_000.0 * d * 3.0;
        assert!((with_q.total_n - rankine_q).abs() < 1e-3 * rankine_q);
    }

    /// The force grows with the square of the depth in cohesionless soil and linearly in purely
    /// cohesive soil; wall friction and a steeper blade cost more; no depth, no force.
    #[test]
    fn the_force_scales_as_the_equation_says() {
        let s = soil(0.0, 30.0, 20.0);
        let a = 60f64.to_radians();
        let f1 = cutting_force(&s, 0.5, 0.1, a, 0.0).total_n;
        let f2 = cutting_force(&s, 0.5, 0.2, a, 0.0).total_n;
        assert!((f2 / f1 - 4.0).abs() < 1e-9, "{f1} {f2}");
        let clay = soil(10_000.0, 0.0, 0.0);
        let g1 = cutting_force(
            &SoilProperties {
                unit_weight_n_m3: 5_000.0,
                ..clay
            },
            0.5,
            0.001,
            a,
            0.0,
        )
        .total_n;
        let g2 = cutting_force(
            &SoilProperties {
                unit_weight_n_m3: 5_000.0,
                ..clay
            },
            0.5,
            0.002,
            a,
            0.0,
        )
        .total_n;
        assert!((g2 / g1 - 2.0).abs() < 0.01, "{g1} {g2}");
        let rough = cutting_force(&soil(1_000.0, 30.0, 20.0), 0.5, 0.1, a, 0.0).total_n;
        let smooth = cutting_force(&soil(1_000.0, 30.0, 0.0), 0.5, 0.1, a, 0.0).total_n;
        assert!(rough > smooth);
        let steep = cutting_force(&s, 0.5, 0.1, 90f64.to_radians(), 0.0).total_n;
        assert!(steep > f1);
        assert_eq!(cutting_force(&s, 0.5, 0.0, a, 0.0).total_n, 0.0);
        assert_eq!(cutting_force(&s, 0.5, -0.1, a, 0.0).total_n, 0.0);
        assert_eq!(cutting_force(&s, 0.5, 0.1, f64::NAN, 0.0).total_n, 0.0);
    }
}
