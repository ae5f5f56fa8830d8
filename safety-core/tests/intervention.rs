//! The graded intervention through the core's step, on synthetic machine states (100 Hz) and
//! detections (10 Hz), with the expected figures worked by hand from the geometry (not from
//! the indices' code).
use ipc_schema::msg::{Detection, DetectionList, MachineState, SafetyLevel};
use machine_model::config::MachineConfig;
use machine_model::kinematics::{JointAngles, Kinematics};
use safety_core::intervention::Kind;
use safety_core::{CoreConfig, SafetyCore};

const MS: u64 = 1_000_000;

fn kin() -> Kinematics {
    Kinematics::new(&MachineConfig::thesis_default().expect("cfg")).expect("kin")
}

fn machine(k: &Kinematics, t_ns: u64, seq: u64, swing: f32) -> MachineState {
    let q = JointAngles {
        boom_rad: 20f32.to_radians(),
        arm_rad: -100f32.to_radians(),
        bucket_rad: -90f32.to_radians(),
    };
    let mut m = MachineState {
        stroke_m: k.strokes_from_angles(&q),
        swing_rad: swing.rem_euclid(std::f32::consts::TAU),
        ..Default::default()
    };
    m.header.sequence = seq;
    m.header.time_of_validity_ns = t_ns;
    m
}

fn detections(t_ns: u64, seq: u64, (x, y): (f32, f32)) -> DetectionList {
    let mut d: DetectionList = bytemuck::Zeroable::zeroed();
    d.header.time_of_validity_ns = t_ns;
    d.header.sequence = seq;
    d.count = 1;
    d.boxes[0] = Detection {
        x_m: x,
        y_m: y,
        z_m: 0.9,
        l_m: 0.5,
        w_m: 0.5,
        h_m: 1.8,
        point_count: 60,
        yaw_rad: 0.0,
        time_of_validity_ns: t_ns,
    };
    d
}

/// The worker's range from the swing axis, m: inside the predicted working area of the
/// machine's pose here (boom 20°, arm −100°, bucket −90°).
const R: f32 = 2.0;

/// A worker stands 2 m out at 60° counter-clockwise of the boom; the swing turns towards
/// him at 0.5 rad/s from t = 3 s. The core stops the swing (the simulated brake decelerates at
/// 1.5 rad/s²); once it stands, only a swing towards the worker is prevented, away from him it
/// is allowed, the level still EMERGENCY (one episode).
#[test]
fn an_emergency_stops_then_prevents_only_the_motion_towards_the_worker() {
    let k = kin();
    let mut core = SafetyCore::new(CoreConfig::default(), k);
    let bearing = 60f32.to_radians();
    let worker = (R * bearing.cos(), R * bearing.sin());
    let (mut swing, mut rate) = (0.0f32, 0.0f32);
    let mut braking = false;
    let mut stopped_at = None;
    let mut commands = Vec::new();
    for i in 0..700u64 {
        let t = i * 10 * MS;
        if i >= 300 && !braking {
            rate = 0.5;
        }
        if braking {
            rate = (rate - 1.5 * 0.01).max(0.0);
            if rate == 0.0 && stopped_at.is_none() {
                stopped_at = Some(i);
            }
        }
        swing += rate * 0.01;
        core.on_machine_state(&machine(&k, t, i, swing))
            .expect("machine");
        if i % 10 == 0 {
            core.on_detections(&detections(t, i / 10, worker))
                .expect("dets");
        }
        let d = core.step(t);
        if i >= 300 && d.command.kind == Kind::Stop {
            braking = true;
        }
        if i >= 300 {
            commands.push((i, d.level, d.command));
        }
    }
    let first_stop = commands
        .iter()
        .find(|(_, _, c)| c.kind == Kind::Stop)
        .expect("a stop");
    assert_eq!(first_stop.2.stop_decel_rad_s2, Some(1.5));
    assert!(first_stop.2.inhibit[0], "towards the worker (+ swing)");
    let stopped = stopped_at.expect("the swing stood");
    // from 0.3 s after the swing stands (the rate filter's settling): prevent motion towards
    // the worker only, at EMERGENCY
    let standing: Vec<_> = commands
        .iter()
        .filter(|(i, _, _)| *i > stopped + 30)
        .collect();
    assert!(!standing.is_empty());
    for (i, level, c) in standing {
        assert_eq!(c.kind, Kind::PreventMotion, "cycle {i}: {c:?}");
        assert_eq!(
            c.inhibit,
            [true, false],
            "cycle {i}: towards the worker only"
        );
        assert_eq!(c.limit_rad_s[1], None, "cycle {i}: swinging away is free");
        assert_eq!(*level, SafetyLevel::Emergency, "cycle {i}");
    }
}

/// A worker stands 2 m out, 1.5 rad counter-clockwise of the boom (far enough for the start-up
/// release: a restart from rest towards him rates 1.61 s), while the swing turns slowly
/// towards him (up to 0.25 rad/s): WARNING by TTC (≤ 3 s) while neither now nor 1 s ahead rates
/// EMERGENCY, and there the command limits the swing towards him. By hand at each WARNING (θ = bearing − swing; B_c 0.3 m, half the box 0.25 m, margins
/// 0.05 + 0.1 + 0.5 m): δ = asin(0.55/2) = 0.27862 rad, the gap θ − δ, c = 2·gap, the margin
/// c_sm = 2·asin(0.65/2) = 0.66202 m, D = c − c_sm and ω = 1.5·(√(0.1² + 2D/(1.5·2)) − 0.1).
#[test]
fn a_warning_limits_the_swing_towards_the_worker_to_a_stoppable_rate() {
    let k = kin();
    let mut core = SafetyCore::new(CoreConfig::default(), k);
    let bearing = 1.5f32;
    let worker = (R * bearing.cos(), R * bearing.sin());
    let mut swing = 0.0f32;
    let mut checked = 0;
    for i in 0..900u64 {
        let t = i * 10 * MS;
        // an operator's start: 0.2 rad/s² (under the rate filter's acceleration dead band) up
        // to 0.25 rad/s
        let rate = safety_core::clamp(0.2 * (i as f32 - 300.0) * 0.01, 0.0, 0.25);
        swing += rate * 0.01;
        core.on_machine_state(&machine(&k, t, i, swing))
            .expect("machine");
        if i % 10 == 0 {
            core.on_detections(&detections(t, i / 10, worker))
                .expect("dets");
        }
        let d = core.step(t);
        if i < 400 || d.level != SafetyLevel::Warning || d.command.kind != Kind::Slow {
            continue;
        }
        let gap = (bearing - swing) - (0.55f32 / R).asin();
        let allowed = R * gap - R * (0.65f32 / R).asin();
        let want = 1.5 * ((0.01 + 2.0 * allowed / (1.5 * R)).sqrt() - 0.1);
        let got = d.command.limit_rad_s[0].expect("a limit towards the worker");
        // the track's position from the exact detections: within a few mm of the truth
        assert!(
            (got - want).abs() < 0.01,
            "cycle {i}: limit {got}, by hand {want}"
        );
        assert_eq!(d.command.limit_rad_s[1], None, "nothing the other way");
        assert_eq!(d.command.inhibit, [false, false]);
        checked += 1;
    }
    assert!(
        checked > 20,
        "WARNING with a limit for {checked} cycles only"
    );
}
