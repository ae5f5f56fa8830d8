//! Scenario tests after thesis ch. 6, driving the library's step function with synthetic
//! machine states (100 Hz) and detections (10 Hz).
use ipc_schema::msg::{Detection, DetectionList, MachineState, Rating, SafetyLevel};
use machine_model::config::MachineConfig;
use machine_model::kinematics::{JointAngles, Kinematics};
use safety_core::{CoreConfig, SafetyCore};

const MS: u64 = 1_000_000;

fn kin() -> Kinematics {
    Kinematics::new(&MachineConfig::thesis_default().expect("cfg")).expect("kin")
}

fn machine(k: &Kinematics, t_ns: u64, seq: u64, swing: f32, rate: f32) -> MachineState {
    let q = JointAngles {
        boom_rad: 20f32.to_radians(),
        arm_rad: -100f32.to_radians(),
        bucket_rad: -90f32.to_radians(),
    };
    let mut m = MachineState {
        stroke_m: k.strokes_from_angles(&q),
        swing_rad: swing.rem_euclid(std::f32::consts::TAU),
        swing_rate_rad_s: rate,
        ..Default::default()
    };
    m.header.sequence = seq;
    m.header.time_of_validity_ns = t_ns;
    m
}

fn detections(t_ns: u64, seq: u64, objs: &[(f32, f32)]) -> DetectionList {
    let mut d: DetectionList = bytemuck::Zeroable::zeroed();
    d.header.time_of_validity_ns = t_ns;
    d.header.sequence = seq;
    d.count = objs.len() as u32;
    for (b, (x, y)) in d.boxes.iter_mut().zip(objs) {
        *b = Detection {
            x_m: *x,
            y_m: *y,
            z_m: 0.9,
            l_m: 0.5,
            w_m: 0.5,
            h_m: 1.8,
            point_count: 60,
            yaw_rad: 0.0,
            time_of_validity_ns: t_ns,
        };
    }
    d
}

#[test]
fn no_inputs_means_brake() {
    let mut core = SafetyCore::new(CoreConfig::default(), kin());
    let d = core.step(0);
    assert!(d.brake);
    assert_ne!(d.fault_reasons, 0);
}

#[test]
fn empty_site_becomes_safe_after_the_hold() {
    let k = kin();
    let mut core = SafetyCore::new(CoreConfig::default(), k);
    let mut last = None;
    for i in 0..300u64 {
        let t = i * 10 * MS;
        core.on_machine_state(&machine(&k, t, i, 0.0, 0.0))
            .expect("machine");
        if i % 10 == 0 {
            core.on_detections(&detections(t, i / 10, &[]))
                .expect("dets");
        }
        last = Some(core.step(t));
    }
    let d = last.expect("ran");
    assert_eq!(d.fault_reasons, 0);
    assert_eq!(d.level, SafetyLevel::Safe);
    assert!(!d.brake);
}

/// Fig. 6.7-6.8: a worker walks towards the machine while it swings towards them. The
/// predicted state raises WARNING and EMERGENCY while the current state is still SAFE, and the
/// brake comes before contact.
#[test]
fn single_worker_walking_into_the_predicted_working_area() {
    let k = kin();
    let mut core = SafetyCore::new(CoreConfig::default(), k);
    let rate = 0.3f32; // rad/s, counter-clockwise
    let bearing = 1.6f32; // worker's bearing, rad
    let (mut first_pred_warning, mut first_emergency, mut contact) = (None, None, None);
    let mut now_at_first_pred_warning = None;
    for i in 0..800u64 {
        let t = i * 10 * MS;
        let ts = t as f32 * 1e-9;
        let swing = rate * ts;
        core.on_machine_state(&machine(&k, t, i, swing, rate))
            .expect("machine");
        // walks from 6 m towards the swing axis at 0.6 m/s, stops at 1.8 m
        let r = (6.0 - 0.6 * ts).max(1.8);
        let (x, y) = (r * bearing.cos(), r * bearing.sin());
        if i % 10 == 0 {
            core.on_detections(&detections(t, i / 10, &[(x, y)]))
                .expect("dets");
        }
        let d = core.step(t);
        if i < 150 {
            continue; // start-up: hysteresis from the initial EMERGENCY
        }
        let angle_gap = bearing - swing.min(bearing);
        if contact.is_none() && angle_gap < 0.3 && r < 2.5 {
            contact = Some(t);
        }
        if first_pred_warning.is_none() && d.level_predicted >= SafetyLevel::Warning {
            first_pred_warning = Some(t);
            now_at_first_pred_warning = Some(d.level_now);
        }
        if first_emergency.is_none() && d.brake {
            first_emergency = Some(t);
        }
    }
    let (w, e, c) = (
        first_pred_warning.expect("predicted warning"),
        first_emergency.expect("brake"),
        contact.expect("contact"),
    );
    assert!(w <= e, "warning {w} before emergency {e}");
    assert!(
        e < c,
        "brake at {} ms must come before contact at {} ms",
        e / MS,
        c / MS
    );
    assert_eq!(
        now_at_first_pred_warning,
        Some(SafetyLevel::Safe),
        "current state still SAFE when the prediction warns"
    );
}

/// Fig. 6.2-6.6: two static objects outside the maximum working area and two moving ones;
/// only the moving ones are rated, and the one walking into the swing's path (the T16-like
/// case) is EMERGENCY.
#[test]
fn multi_object_only_reachable_objects_are_rated() {
    use std::collections::BTreeMap;
    let k = kin();
    let mut core = SafetyCore::new(CoreConfig::default(), k);
    let rate = 0.4f32;
    let mut max_level: BTreeMap<u32, SafetyLevel> = BTreeMap::new();
    let mut ever_rated: BTreeMap<u32, bool> = BTreeMap::new();
    let mut braked = false;
    for i in 0..400u64 {
        let t = i * 10 * MS;
        let ts = t as f32 * 1e-9;
        core.on_machine_state(&machine(&k, t, i, rate * ts, rate))
            .expect("machine");
        if i % 10 == 0 {
            let a = (6.0f32, -5.0f32); // static, beyond the maximum working area
            let b = (-7.0f32, 4.0f32); // static, beyond the maximum working area
            let c = (1.2f32, 1.8 - 0.3 * ts); // walks into the swing's path ahead of the boom
            let dd = (-1.5f32 + 0.2 * ts, -1.2f32); // moves behind the machine, swing turning away
            core.on_detections(&detections(t, i / 10, &[a, b, c, dd]))
                .expect("dets");
        }
        let d = core.step(t);
        if i < 150 {
            continue; // start-up hysteresis
        }
        braked |= d.brake;
        for r in core.rated() {
            let e = max_level.entry(r.id).or_insert(SafetyLevel::Safe);
            *e = (*e).max(r.level);
            *ever_rated.entry(r.id).or_insert(false) |= r.rating == Rating::Rated;
        }
    }
    assert_eq!(ever_rated.get(&1), Some(&false), "far static object rated");
    assert_eq!(ever_rated.get(&2), Some(&false), "far static object rated");
    assert_eq!(ever_rated.get(&3), Some(&true));
    assert_eq!(ever_rated.get(&4), Some(&true));
    assert_eq!(max_level.get(&1), Some(&SafetyLevel::Safe));
    assert_eq!(max_level.get(&2), Some(&SafetyLevel::Safe));
    assert_eq!(
        max_level.get(&3),
        Some(&SafetyLevel::Emergency),
        "{max_level:?}"
    );
    assert!(braked);
}

/// Fail-safe: a NaN in a box or in a stroke is refused with its reason and brakes; the fault
/// is released only after the hold time with good inputs.
#[test]
fn nan_inputs_are_refused_and_brake() {
    let k = kin();
    let mut core = SafetyCore::new(CoreConfig::default(), k);
    // settle to SAFE on an empty site
    for i in 0..200u64 {
        let t = i * 10 * MS;
        core.on_machine_state(&machine(&k, t, i, 0.0, 0.0))
            .expect("machine");
        if i % 10 == 0 {
            core.on_detections(&detections(t, i / 10, &[]))
                .expect("dets");
        }
        core.step(t);
    }
    let t = 200 * 10 * MS;
    assert!(!core.step(t).brake);
    let mut bad = detections(t, 20, &[(3.0, 0.0)]);
    bad.boxes[0].x_m = f32::NAN;
    let e = core.on_detections(&bad).unwrap_err();
    assert!(e.to_string().contains("boxes.x_m"), "{e}");
    let d = core.step(t + MS);
    assert!(d.brake);
    assert_ne!(d.fault_reasons & ipc_schema::msg::fault::INPUT_INVALID, 0);

    let mut m = machine(&k, t + 2 * MS, 201, 0.0, 0.0);
    m.stroke_m[1] = f32::NAN;
    let e = core.on_machine_state(&m).unwrap_err();
    assert!(e.to_string().contains("stroke_m"), "{e}");
    // a stroke beyond the linkage: refused by the kinematics, not NaN angles
    let mut m = machine(&k, t + 3 * MS, 202, 0.0, 0.0);
    m.stroke_m[0] = 0.45;
    let e = core.on_machine_state(&m).unwrap_err();
    assert!(e.to_string().contains("boom stroke"), "{e}");
    assert!(core.step(t + 4 * MS).brake);
}

/// The defaults in the code and the shipped machine file agree (one source of truth for the
/// numbers a safety engineer reviews: the file; the code's defaults document them).
#[test]
fn shipped_safety_params_equal_the_documented_defaults() {
    let cfg = MachineConfig::thesis_default().expect("cfg");
    assert_eq!(CoreConfig::from_machine(&cfg), CoreConfig::default());
}

/// A full detection list that says perception dropped boxes (`overflow_count`) is tracked,
/// and the core brakes with `DETECTIONS_OVERFLOW` for the fault hold: the dropped objects are
/// not rated. A list older than one already tracked is refused (a measurement is applied once).
#[test]
fn overflow_brakes_and_an_old_list_is_refused() {
    let k = kin();
    let mut core = SafetyCore::new(CoreConfig::default(), k);
    for i in 0..200u64 {
        let t = i * 10 * MS;
        core.on_machine_state(&machine(&k, t, i, 0.0, 0.0))
            .expect("machine");
        if i % 10 == 0 {
            core.on_detections(&detections(t, i / 10, &[]))
                .expect("dets");
        }
        core.step(t);
    }
    let t = 200 * 10 * MS;
    core.on_machine_state(&machine(&k, t, 200, 0.0, 0.0))
        .expect("machine");
    assert!(!core.step(t).brake, "settled to SAFE");
    let far: Vec<(f32, f32)> = (0..64).map(|i| (20.0 + 0.6 * i as f32, 15.0)).collect();
    let mut full = detections(t, 20, &far);
    full.overflow_count = 7;
    let o = core.on_detections(&full).expect("tracked");
    assert_eq!(o.overflow_count, 7);
    let d = core.step(t + MS);
    assert!(d.brake);
    assert_eq!(d.fault_reasons, ipc_schema::msg::fault::DETECTIONS_OVERFLOW);
    // an older list is refused, naming both times
    let e = core
        .on_detections(&detections(t - 50 * MS, 21, &[]))
        .unwrap_err();
    assert!(
        e.to_string().contains("before the last tracked list's"),
        "{e}"
    );
}

/// The brake chatter of `multi-object`, with a machine that obeys the brake: the swing turns
/// towards a worker standing in its path, brakes, and stands while the worker is there (one
/// EMERGENCY episode, not one every second or two); the worker walks away, and the brake is
/// released within a second of a restart becoming safe. The machine here is the test's own:
/// 0.4 rad/s commanded, braking at 1.5 rad/s², accelerating at 1.5 rad/s² back to the command.
#[test]
fn a_worker_in_the_swing_path_holds_the_brake_until_the_path_is_clear() {
    let k = kin();
    let mut core = SafetyCore::new(CoreConfig::default(), k);
    let (mut swing, mut rate) = (0.0f32, 0.0f32);
    let mut episodes = 0;
    let mut was_emergency = false;
    let (mut released_at, mut clear_at) = (None, None);
    let dt = 0.01f32;
    for i in 0..2_400u64 {
        let t = i * 10 * MS;
        let ts = t as f32 * 1e-9;
        core.on_machine_state(&machine(&k, t, i, swing, rate))
            .expect("machine");
        // the worker stands 2.2 m out at 1.2 rad until 12 s, then walks away at 1 m/s
        let walk = (ts - 12.0).max(0.0);
        let (x, y) = (2.2 * 1.2f32.cos() - walk, 2.2 * 1.2f32.sin() + walk);
        if i % 10 == 0 {
            core.on_detections(&detections(t, i / 10, &[(x, y)]))
                .expect("dets");
        }
        let d = core.step(t);
        // the machine: braked, it decelerates; released, it accelerates to the command
        let command = if ts >= 2.0 { 0.4 } else { 0.0 };
        rate = if d.brake {
            (rate - 1.5 * dt).max(0.0)
        } else {
            (rate + 1.5 * dt).min(command)
        };
        swing += rate * dt;
        if i < 150 {
            continue; // start-up
        }
        let emergency = d.level == SafetyLevel::Emergency;
        if emergency && !was_emergency {
            episodes += 1;
        }
        was_emergency = emergency;
        // a restart is safe once the worker is more than 67° from the boom or out of reach
        let bearing = y.atan2(x);
        let r = x.hypot(y);
        if clear_at.is_none() && episodes > 0 && ((bearing - swing).abs() > 1.3 || r > 3.6) {
            clear_at = Some(ts);
        }
        if episodes > 0 && !d.brake && released_at.is_none() {
            released_at = Some(ts);
        }
    }
    assert_eq!(
        episodes, 1,
        "one EMERGENCY episode for the worker in the path"
    );
    let (c, r) = (
        clear_at.expect("path clear"),
        released_at.expect("released"),
    );
    assert!(c > 12.0, "the path clears when the worker walks: {c}");
    assert!(
        r >= c - 0.3 && r <= c + 1.0,
        "released at {r} s, path clear at {c} s"
    );
    assert!(rate > 0.0, "the swing resumed");
}
