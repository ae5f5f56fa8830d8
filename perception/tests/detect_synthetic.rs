//! The detection pipeline on synthetic VLP-16 scans (ray-cast here with the real laser angles):
//! workers (0.5 × 0.5 × 1.8 m) at 5-30 m and a vehicle (2 × 4 × 2 m), on flat and 10°-sloped
//! ground. Every object is found, each box lies within 10 cm of the true box, its top is within
//! the beam spacing of the true top, and the ground yields no box.
use ipc_schema::msg::Detection;
use perception::detect::{DetectConfig, Detector, GroundModel};
use vlp16::packet::VERTICAL_DEG;

#[derive(Clone, Copy, Debug)]
struct Obj {
    c: [f32; 2],
    size: [f32; 3],
}

const SENSOR_Z: f32 = 1.2;

fn ground_z(slope: f32, x: f32) -> f32 {
    if slope.is_nan() {
        terrace_z(x)
    } else {
        slope.tan() * x
    }
}

/// Dug ground: flat at 0 up to x = 8 m, a 15° ramp to 0.67 m at x = 10.5 m, flat beyond.
/// (`slope = NaN` selects it in `scan`.)
fn terrace_z(x: f32) -> f32 {
    let ramp = 15f32.to_radians().tan();
    if x < 8.0 {
        0.0
    } else if x < 10.5 {
        (x - 8.0) * ramp
    } else {
        2.5 * ramp
    }
}

/// Ray-casts one revolution (0.2° steps) in the sensor frame; ±1 cm deterministic noise.
fn scan(objs: &[Obj], slope: f32) -> Vec<[f32; 3]> {
    let mut out = Vec::new();
    let mut rng = 0x1234_5678_9abc_def1u64;
    let s = [0.0f32, 0.0, SENSOR_Z];
    let n = [-slope.sin(), 0.0, slope.cos()];
    let n = if slope.is_nan() { [0.0, 0.0, 1.0] } else { n };
    for step in 0..1800 {
        let a = (step as f32 * 0.2).to_radians();
        for w_deg in VERTICAL_DEG {
            let w = w_deg.to_radians();
            let d = [w.cos() * a.cos(), -w.cos() * a.sin(), w.sin()];
            let mut best = f32::INFINITY;
            if slope.is_nan() {
                // piecewise ground: z = z0 + k (x − x0) on [x0, x1)
                let ramp = 15f32.to_radians().tan();
                for (x0, x1, z0, k) in [
                    (-1e3f32, 8.0f32, 0.0f32, 0.0f32),
                    (8.0, 10.5, 0.0, ramp),
                    (10.5, 1e3, 2.5 * ramp, 0.0),
                ] {
                    let den = d[2] - k * d[0];
                    if den.abs() < 1e-9 {
                        continue;
                    }
                    let t = (z0 + k * (s[0] - x0) - s[2]) / den;
                    let x = s[0] + t * d[0];
                    if t > 0.0 && x >= x0 && x < x1 {
                        best = best.min(t);
                    }
                }
            } else {
                let nd = n[0] * d[0] + n[1] * d[1] + n[2] * d[2];
                if nd < -1e-6 {
                    let t = -(n[0] * s[0] + n[1] * s[1] + n[2] * s[2]) / nd;
                    if t > 0.0 {
                        best = t;
                    }
                }
            }
            for o in objs {
                let zb = ground_z(slope, o.c[0]);
                let lo = [o.c[0] - o.size[0] / 2.0, o.c[1] - o.size[1] / 2.0, zb];
                let hi = [
                    o.c[0] + o.size[0] / 2.0,
                    o.c[1] + o.size[1] / 2.0,
                    zb + o.size[2],
                ];
                let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
                let mut hit = true;
                for k in 0..3 {
                    if d[k].abs() < 1e-9 {
                        if s[k] < lo[k] || s[k] > hi[k] {
                            hit = false;
                        }
                    } else {
                        let (ta, tb) = ((lo[k] - s[k]) / d[k], (hi[k] - s[k]) / d[k]);
                        t0 = t0.max(ta.min(tb));
                        t1 = t1.min(ta.max(tb));
                    }
                }
                if hit && t0 <= t1 && t0 > 0.0 {
                    best = best.min(t0);
                }
            }
            if best < 100.0 {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                let noise = ((rng % 2001) as f32 / 1000.0 - 1.0) * 0.01;
                let t = best + noise;
                out.push([t * d[0], t * d[1], t * d[2]]);
            }
        }
    }
    out
}

fn check(objs: &[Obj], slope: f32) {
    check_with(objs, slope, GroundModel::Zones);
    check_with(objs, slope, GroundModel::Plane);
}

fn check_with(objs: &[Obj], slope: f32, ground: GroundModel) {
    let cfg = DetectConfig {
        mount: machine_model::config::LidarMount {
            position_m: [0.0, 0.0, SENSOR_Z],
            ..Default::default()
        },
        ground,
        ..DetectConfig::default()
    };
    let mut det = Detector::new(cfg);
    let pts = scan(objs, slope);
    let mut out = [Detection::default(); 64];
    let (n, st) = det.detect(pts.iter().copied(), &mut out);
    let boxes = &out[..n];
    assert_eq!(n, objs.len(), "boxes {boxes:#?}\nstats {st:?}");
    for o in objs {
        let zb = ground_z(slope, o.c[0]);
        let b = boxes
            .iter()
            .find(|b| (b.x_m - o.c[0]).abs() < o.size[0] && (b.y_m - o.c[1]).abs() < o.size[1])
            .unwrap_or_else(|| panic!("{o:?} not detected: {boxes:#?}"));
        let (blo, bhi) = (
            [
                b.x_m - b.l_m / 2.0,
                b.y_m - b.w_m / 2.0,
                b.z_m - b.h_m / 2.0,
            ],
            [
                b.x_m + b.l_m / 2.0,
                b.y_m + b.w_m / 2.0,
                b.z_m + b.h_m / 2.0,
            ],
        );
        let (tlo, thi) = (
            [o.c[0] - o.size[0] / 2.0, o.c[1] - o.size[1] / 2.0, zb],
            [
                o.c[0] + o.size[0] / 2.0,
                o.c[1] + o.size[1] / 2.0,
                zb + o.size[2],
            ],
        );
        for k in 0..3 {
            assert!(
                blo[k] >= tlo[k] - 0.1 && bhi[k] <= thi[k] + 0.1,
                "{o:?}: box {b:?} not within 10 cm of the true box (axis {k})"
            );
        }
        let range = (o.c[0].powi(2) + o.c[1].powi(2)).sqrt();
        let beam_gap = range * 2f32.to_radians().tan() + 0.1;
        if range <= 15.0 {
            // near objects are seen down to the ground threshold (plus a ring gap)
            assert!(
                blo[2] - tlo[2] <= 0.15 + beam_gap,
                "{o:?}: bottom {} vs {} with {ground:?}",
                blo[2],
                tlo[2]
            );
        }
        assert!(
            thi[2] - bhi[2] <= beam_gap,
            "{o:?}: top {} vs {} (beam gap {beam_gap})",
            bhi[2],
            thi[2]
        );
    }
}

fn worker(x: f32, y: f32) -> Obj {
    Obj {
        c: [x, y],
        size: [0.5, 0.5, 1.8],
    }
}

fn scene() -> Vec<Obj> {
    vec![
        worker(5.0, 0.0),
        worker(0.0, 10.0),
        worker(-14.0, -14.0),
        worker(20.0, -3.0),
        worker(-29.5, 2.0),
        Obj {
            c: [3.0, -12.0],
            size: [2.0, 4.0, 2.0],
        },
    ]
}

#[test]
fn workers_and_a_vehicle_on_flat_ground() {
    check(&scene(), 0.0);
}

#[test]
fn workers_and_a_vehicle_on_a_10_degree_slope() {
    check(&scene(), 10f32.to_radians());
}

#[test]
fn empty_ground_gives_no_box() {
    for slope in [0.0, 10f32.to_radians()] {
        let mut det = Detector::new(DetectConfig {
            mount: machine_model::config::LidarMount {
                position_m: [0.0, 0.0, SENSOR_Z],
                ..Default::default()
            },
            ..DetectConfig::default()
        });
        let mut out = [Detection::default(); 64];
        let (n, st) = det.detect(scan(&[], slope).into_iter(), &mut out);
        assert_eq!(
            n,
            0,
            "ground false positives at slope {slope}: {:?} {st:?}",
            &out[..n]
        );
    }
}

#[test]
fn same_scan_same_boxes() {
    let pts = scan(&scene(), 0.0);
    let run = || {
        let mut det = Detector::new(DetectConfig {
            mount: machine_model::config::LidarMount {
                position_m: [0.0, 0.0, SENSOR_Z],
                ..Default::default()
            },
            ..DetectConfig::default()
        });
        let mut out = [Detection::default(); 64];
        let (n, _) = det.detect(pts.iter().copied(), &mut out);
        out[..n].to_vec()
    };
    assert_eq!(run(), run());
}

/// Dug ground (a ramp up to a 0.67 m terrace): one plane cannot hold it — the ramp and the
/// terrace rise above the plane's threshold and become obstacle points — while the zone-wise
/// model keeps them as ground and still finds every object.
#[test]
fn dug_ground_needs_the_zone_model() {
    let objs = [worker(14.0, 2.0), worker(5.0, -2.0), worker(0.0, 9.0)];
    check_with(&objs, f32::NAN, GroundModel::Zones);
    let ground_of = |model| {
        let cfg = DetectConfig {
            mount: machine_model::config::LidarMount {
                position_m: [0.0, 0.0, SENSOR_Z],
                ..Default::default()
            },
            ground: model,
            ..DetectConfig::default()
        };
        let mut det = Detector::new(cfg);
        let mut out = [Detection::default(); 64];
        let (n, st) = det.detect(scan(&[], f32::NAN).into_iter(), &mut out);
        (n, st.ground_points, st.roi_points)
    };
    let (zn, zg, roi) = ground_of(GroundModel::Zones);
    let (_, pg, _) = ground_of(GroundModel::Plane);
    assert_eq!(zn, 0, "the empty terrace gives no box with zones");
    assert!(
        zg > pg,
        "zones keep more of the dug ground as ground: {zg} vs {pg} of {roi}"
    );
    println!("terrace ground points: zones {zg}, one plane {pg}, of {roi}");
    assert!(
        zg as f32 > 0.9 * roi as f32,
        "zones: {zg} of {roi} ground points"
    );
}

/// The machine does not detect itself: the arm (boxes rasterised along the links of the
/// current pose) is masked from the kinematics of the machine state; a worker beside it is
/// still found.
#[test]
fn the_machines_own_arm_is_masked() {
    use ipc_schema::msg::MachineState;
    use machine_model::config::MachineConfig;
    use machine_model::envelope::EnvelopeBuilder;
    use machine_model::kinematics::{JointAngles, Kinematics};
    let cfg = MachineConfig::thesis_default().expect("cfg");
    let kin = Kinematics::new(&cfg).expect("kin");
    let q = JointAngles {
        boom_rad: 30f32.to_radians(),
        arm_rad: -100f32.to_radians(),
        bucket_rad: -60f32.to_radians(),
    };
    let state = MachineState {
        stroke_m: kin.strokes_from_angles(&q),
        swing_rad: 0.0,
        ..Default::default()
    };
    let mask = EnvelopeBuilder::new(&cfg, 0.35)
        .expect("mask")
        .at(state.stroke_m, state.swing_rad)
        .expect("pose");
    // The sensor stands 2 m to the side of the swing axis (machine frame y = 2), so that it
    // sees the arm from the side. Objects are given to `scan` relative to the sensor.
    let off = [0.0f32, 2.0f32];
    // the arm as 0.2 m columns along the three links (swing 0: along +x)
    let mut objs = vec![worker(3.0 - off[0], -3.0 - off[1])];
    for (a, b) in mask.segments {
        for k in 0..=10 {
            let t = k as f32 / 10.0;
            let c = [
                a[0] + t * (b[0] - a[0]),
                a[1] + t * (b[1] - a[1]),
                a[2] + t * (b[2] - a[2]),
            ];
            // an AABB floating at height c[2]: emulate with a box from the ground cut by `scan`
            objs.push(Obj {
                c: [c[0] - off[0], c[1] - off[1]],
                size: [0.2, 0.2, c[2] + 0.1],
            });
        }
    }
    let pts = scan(&objs, 0.0);
    let run = |m| {
        let cfg = DetectConfig {
            mount: machine_model::config::LidarMount {
                position_m: [off[0], off[1], SENSOR_Z],
                ..Default::default()
            },
            ..DetectConfig::default()
        };
        let mut det = Detector::new(cfg);
        det.set_machine_mask(m);
        let mut out = [Detection::default(); 64];
        let (n, st) = det.detect(pts.iter().copied(), &mut out);
        (out[..n].to_vec(), st)
    };
    let near_arm = |b: &Detection| b.y_m.abs() < 0.6 && b.x_m > 0.0 && b.x_m < 3.5;
    let (unmasked, _) = run(None);
    assert!(
        unmasked.iter().any(near_arm),
        "without the mask the arm is an object: {unmasked:#?}"
    );
    let (masked, st) = run(Some(mask));
    assert!(st.masked_points > 0);
    assert!(
        !masked.iter().any(near_arm),
        "the arm is detected despite the mask: {masked:#?}"
    );
    assert!(
        masked
            .iter()
            .any(|b| (b.x_m - 3.0).abs() < 0.5 && (b.y_m + 3.0).abs() < 0.5),
        "worker lost: {masked:#?}"
    );
}
