//! Raw transducer readings → physical values (thesis eq. 3-1, 3-2, and the swing encoder of
//! 3.4.5), and their inverses for hil's ECU simulator, so that both directions share one
//! calibration. The frames that carry the readings are ipc-schema's (`convert` assembles them
//! into a `MachineState` with these functions).

use crate::config::{CylinderCal, LvdtCal, PressureCal, SwingCal};

const BAR_TO_PA: f32 = 1.0e5;

/// Cylinder stroke from the LVDT voltage, eq. (3-1): `stroke = stroke_max / (V2 − V1) · V_c`.
/// The thesis measures `V_c` from the retracted end (V1 = 0 V on its LVDTs); for a sensor with
/// an offset we use `V_c − V1`, which is the same when V1 = 0. Clamped to `0..=stroke_max`
/// only within 1 % of the ends (ADC noise); beyond that the reading is a sensor fault and NaN
/// is returned so that validation refuses it.
pub fn lvdt_stroke_m(cal: &LvdtCal, volts: f32) -> f32 {
    let s = cal.stroke_max_m / (cal.v_max - cal.v_min) * (volts - cal.v_min);
    clamp_near(s, 0.0, cal.stroke_max_m)
}

/// Inverse of [`lvdt_stroke_m`], V.
pub fn lvdt_volts(cal: &LvdtCal, stroke_m: f32) -> f32 {
    cal.v_min + stroke_m / cal.stroke_max_m * (cal.v_max - cal.v_min)
}

/// Pressure from a transmitter voltage (linear, 0-10 V → 0-600 bar), Pa.
pub fn pressure_pa(cal: &PressureCal, volts: f32) -> f32 {
    let p = (volts - cal.v_min) / (cal.v_max - cal.v_min) * cal.p_max_bar * BAR_TO_PA;
    clamp_near(p, 0.0, cal.p_max_bar * BAR_TO_PA)
}

/// Inverse of [`pressure_pa`], V.
pub fn pressure_volts(cal: &PressureCal, p_pa: f32) -> f32 {
    cal.v_min + p_pa / (cal.p_max_bar * BAR_TO_PA) * (cal.v_max - cal.v_min)
}

/// Net cylinder force, eq. (3-2): `F_cyl = P_H·A_H − P_R·A_R`, N (positive pushes the rod out).
pub fn cylinder_force_n(cyl: &CylinderCal, head_pa: f32, rod_pa: f32) -> f32 {
    head_pa * cyl.head_area_m2 - rod_pa * cyl.rod_area_m2
}

/// Swing angle from the encoder voltage (linear, 0.5-4.5 V over 360°), rad in 0..2π.
pub fn swing_rad(cal: &SwingCal, volts: f32) -> f32 {
    let deg = (volts - cal.v_min) / (cal.v_max - cal.v_min) * cal.range_deg - cal.offset_deg;
    let r = rem_euclid(deg.to_radians(), core::f32::consts::TAU);
    // rem_euclid can round up to exactly TAU
    if r >= core::f32::consts::TAU {
        0.0
    } else {
        r
    }
}

/// Inverse of [`swing_rad`], V.
pub fn swing_volts(cal: &SwingCal, angle_rad: f32) -> f32 {
    let deg = rem_euclid(angle_rad.to_degrees() + cal.offset_deg, cal.range_deg);
    cal.v_min + deg / cal.range_deg * (cal.v_max - cal.v_min)
}

/// `a mod b` in `0..b` (no_std has no `f32::rem_euclid`).
fn rem_euclid(a: f32, b: f32) -> f32 {
    a - b * libm::floorf(a / b)
}

fn clamp_near(v: f32, lo: f32, hi: f32) -> f32 {
    let tol = (hi - lo) * 0.01;
    if v < lo - tol || v > hi + tol || v.is_nan() {
        f32::NAN
    } else {
        crate::math::clamp(v, lo, hi)
    }
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;
    use crate::config::MachineConfig;

    fn cfg() -> MachineConfig {
        MachineConfig::thesis_default().expect("config")
    }

    #[test]
    fn eq_3_1_hand_worked() {
        let c = cfg();
        // 0.5 m / (5 V − 0 V) × 2.5 V = 0.25 m
        assert!((lvdt_stroke_m(&c.sensors.lvdt.boom, 2.5) - 0.25).abs() < 1e-6);
        assert!(
            lvdt_stroke_m(&c.sensors.lvdt.boom, 5.5).is_nan(),
            "beyond the sensor: fault"
        );
    }

    #[test]
    fn eq_3_2_hand_worked() {
        let c = cfg();
        // boom: bore 50 mm, rod 30 mm → A_H = 1.9635e-3 m², A_R = 1.2566e-3 m²
        // 100 bar head, 20 bar rod → 19 635 N − 2 513 N = 17 122 N
        let f = cylinder_force_n(&c.cylinders.boom, 100e5, 20e5);
        assert!((f - 17_122.0).abs() < 2.0, "{f}");
        // 5 V on the transmitter is 300 bar
        assert!((pressure_pa(&c.sensors.pressure, 5.0) - 300e5).abs() < 1.0);
    }

    #[test]
    fn swing_hand_worked() {
        let c = cfg();
        // 2.5 V is half of 0.5..4.5 V → 180°
        assert!((swing_rad(&c.sensors.swing, 2.5) - core::f32::consts::PI).abs() < 1e-5);
        let v = swing_volts(&c.sensors.swing, 1.0);
        assert!((swing_rad(&c.sensors.swing, v) - 1.0).abs() < 1e-5);
    }
}
