//! The cross-check of issue 20: the simulator's own mechanism (`hil::sim::linkage`, Cartesian
//! pins and circle intersections) against the stack's kinematics (machine-model, the law of
//! cosines of eq. 5-2..5-14). Each is the other's independent model; they share only the
//! machine file's dimensions. It lives here, outside `hil/src/sim/`, so that nothing in the
//! simulator imports the stack's kinematics.

use hil::sim::linkage::Linkage;
use machine_model::config::MachineConfig;
use machine_model::kinematics::{JointAngles, Kinematics};
use machine_model::math::wrap_pi;

fn models() -> (MachineConfig, Kinematics, Linkage) {
    let cfg = MachineConfig::thesis_default().expect("machine");
    let kin = Kinematics::new(&cfg).expect("kinematics");
    let link = Linkage::new(&cfg).expect("linkage");
    (cfg, kin, link)
}

/// Where the mechanism stops contains the file's joint limits (which the stack clamps to), and
/// goes beyond them by less than a degree (the cylinder lengths were rounded outwards to the
/// 0.1 mm from the limits).
#[test]
fn the_mechanisms_ranges_hold_the_configured_joint_limits() {
    let (cfg, _, link) = models();
    let limits = [
        cfg.geometry.links.boom,
        cfg.geometry.links.arm,
        cfg.geometry.links.bucket,
    ]
    .map(|l| l.limits_deg);
    for (j, r) in link.range_rad().iter().enumerate() {
        let r = r.map(f64::to_degrees);
        let lim = limits[j].map(f64::from);
        println!(
            "joint {j}: mechanism {:.3}..{:.3}°, file {:?}°",
            r[0], r[1], lim
        );
        assert!(
            r[0] <= lim[0] + 1e-3 && r[1] >= lim[1] - 1e-3,
            "joint {j}: {r:?} vs {lim:?}"
        );
        assert!(
            lim[0] - r[0] < 1.0 && r[1] - lim[1] < 1.0,
            "joint {j}: {r:?} vs {lim:?}"
        );
    }
}

/// Over each joint's mechanism range in 0.25° steps: the same cylinder length within 1 mm, the
/// stack's angle from this model's length within 0.05° of the angle put in, and the same LVDT
/// stroke within 1 mm.
#[test]
fn the_cartesian_linkage_agrees_with_the_stacks_kinematics_over_the_joint_ranges() {
    let (_, kin, link) = models();
    let (mut worst_m, mut worst_deg, mut worst_stroke_m) = ([0.0f64; 3], [0.0f64; 3], [0.0f64; 3]);
    let mut samples = 0;
    for (j, [lo, hi]) in link.range_rad().into_iter().enumerate() {
        let steps = ((hi - lo).to_degrees() / 0.25).ceil() as usize;
        for s in 0..=steps {
            let th = lo + (hi - lo) * s as f64 / steps as f64;
            let ours = link
                .cylinder_m(j, th)
                .expect("the mechanism closes in its range");
            let theirs = f64::from(kin.pin_length(j, th as f32));
            worst_m[j] = worst_m[j].max((ours - theirs).abs());
            let back = match j {
                0 => kin.boom_angle(ours as f32),
                1 => kin.arm_angle(ours as f32),
                _ => kin.bucket_angle(ours as f32),
            }
            .expect("the stack's angle of this length");
            let e = wrap_pi(back - th as f32).abs();
            worst_deg[j] = worst_deg[j].max(f64::from(e).to_degrees());
            let mut q = [0.0f64; 3];
            for (i, r) in link.range_rad().iter().enumerate() {
                q[i] = 0.5 * (r[0] + r[1]);
            }
            q[j] = th;
            let ours = link.strokes_m(q).expect("strokes")[j];
            let theirs = kin.strokes_from_angles(&JointAngles::from_array(q.map(|v| v as f32)))[j];
            worst_stroke_m[j] = worst_stroke_m[j].max((ours - f64::from(theirs)).abs());
            samples += 1;
        }
    }
    println!(
        "{samples} poses; largest differences (boom, arm, bucket): length {worst_m:?} m, \
         angle {worst_deg:?}°, stroke {worst_stroke_m:?} m"
    );
    for j in 0..3 {
        assert!(
            worst_m[j] < 1e-3,
            "joint {j}: lengths differ by up to {} m",
            worst_m[j]
        );
        assert!(
            worst_deg[j] < 0.05,
            "joint {j}: angles differ by up to {}°",
            worst_deg[j]
        );
        assert!(
            worst_stroke_m[j] < 1e-3,
            "joint {j}: strokes differ by {} m",
            worst_stroke_m[j]
        );
    }
}

/// The links' positions in the machine frame: the same within 1 mm over a grid of poses and
/// swing angles.
#[test]
fn the_forward_models_agree() {
    let (_, kin, link) = models();
    let r = link.range_rad();
    let mut worst = 0.0f64;
    let n = 8;
    for a in 0..=n {
        for b in 0..=n {
            for c in 0..=n {
                let f = |j: usize, i: usize| r[j][0] + (r[j][1] - r[j][0]) * i as f64 / n as f64;
                let q = [f(0, a), f(1, b), f(2, c)];
                for swing in [-2.0, 0.0, 0.7, 3.0] {
                    let ours = link.machine_points(q, swing);
                    let theirs = kin.machine_points(
                        &JointAngles::from_array(q.map(|v| v as f32)),
                        swing as f32,
                    );
                    for (p, t) in ours.iter().zip(theirs) {
                        for k in 0..3 {
                            worst = worst.max((p[k] - f64::from(t[k])).abs());
                        }
                    }
                }
            }
        }
    }
    println!("largest point difference {worst} m");
    assert!(worst < 1e-3, "{worst} m");
}
