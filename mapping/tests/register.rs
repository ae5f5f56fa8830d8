//! Registration against known transforms: a real VLP-16 revolution (the shared capture, see
//! perception/tests/data/NOTICE) and a synthetic dig site, moved by a known rigid transform;
//! plus the cases that must come back "not converged" with a reason.

use mapping::registration::{pose, pose_error, register, transformed, Method, RegisterConfig};
use vlp16::source::{self, Assembler};

const CAPTURE: &[u8] = include_bytes!("../../perception/tests/data/VLP_16_Single.pcap");

/// A revolution from the later part of the capture (~14,000 points beyond 1 m: the sensor
/// then sees a larger scene), points beyond 1 m.
fn real_revolution() -> Vec<[f32; 3]> {
    let mut asm = Assembler::new();
    let mut revs: Vec<Vec<[f32; 3]>> = Vec::new();
    source::replay(CAPTURE, source::DATA_PORT, |pkt| {
        let _ = asm.push(pkt.payload, pkt.capture_ns, |r| {
            revs.push(
                r.points
                    .iter()
                    .map(|p| [p.p.x_m, p.p.y_m, p.p.z_m])
                    .filter(|p| p[0] * p[0] + p[1] * p[1] > 1.0)
                    .collect(),
            )
        });
    })
    .expect("capture");
    revs.into_iter().nth(9).expect("ten revolutions")
}

/// Deterministic noise in ±a.
struct Noise(u64);
impl Noise {
    fn next(&mut self, a: f32) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * a
    }
}

/// A dig site: ground with a pit, a pile and two walls at different angles (constrains all six
/// degrees of freedom), ~15,000 points.
fn site() -> Vec<[f32; 3]> {
    let mut v = Vec::new();
    let mut n = Noise(99);
    // jittered samples (a regular grid would let point-to-point ICP lock onto grid offsets)
    for i in 0..100 {
        for j in 0..100 {
            let (x, y) = (
                -5.0 + 0.1 * i as f32 + n.next(0.05),
                -5.0 + 0.1 * j as f32 + n.next(0.05),
            );
            let r = ((x - 1.5).powi(2) + (y - 1.0).powi(2)).sqrt();
            let pit = if r < 1.2 { -0.4 * (1.0 - r / 1.2) } else { 0.0 };
            let rp = ((x + 2.0).powi(2) + (y + 1.5).powi(2)).sqrt();
            let pile = if rp < 1.0 { 0.8 * (1.0 - rp) } else { 0.0 };
            v.push([x, y, pit + pile]);
        }
    }
    for k in 0..50 {
        for h in 0..25 {
            let (s, z) = (
                -2.5 + 0.1 * k as f32 + n.next(0.05),
                0.1 * h as f32 + n.next(0.05),
            );
            v.push([4.0 + 0.3 * s, s, z]); // a wall facing −x
            v.push([s, -4.5 + 0.2 * s, z]); // a wall facing +y
        }
    }
    v
}

fn noisy(pts: &[[f32; 3]], a: f32, seed: u64) -> Vec<[f32; 3]> {
    let mut n = Noise(seed);
    pts.iter()
        .map(|p| [p[0] + n.next(a), p[1] + n.next(a), p[2] + n.next(a)])
        .collect()
}

/// The transform between two revolutions of a slowly moving sensor (or the error left by an
/// odometry guess): 10 cm, 1° yaw.
fn small() -> nalgebra::Matrix4<f64> {
    pose(
        0.10,
        -0.05,
        0.02,
        0.3f64.to_radians(),
        -0.2f64.to_radians(),
        1f64.to_radians(),
    )
}

/// A larger one: 36 cm, 4° yaw.
fn large() -> nalgebra::Matrix4<f64> {
    pose(
        0.30,
        -0.20,
        0.05,
        1f64.to_radians(),
        -0.5f64.to_radians(),
        4f64.to_radians(),
    )
}

/// Source = target moved by T⁻¹: registration from `init` must find T.
fn check_recovers(
    target: &[[f32; 3]],
    method: Method,
    noise_m: f32,
    t: nalgebra::Matrix4<f64>,
    init: nalgebra::Matrix4<f64>,
) {
    let inv = t.try_inverse().expect("invertible");
    let source = noisy(&transformed(target, &inv), noise_m, 11);
    let r =
        register(&source, target, method, init, &RegisterConfig::default()).expect("registration");
    let (dt, dr) = pose_error(&r.transform, &t);
    assert!(r.verdict.is_converged(), "{method:?}: {r:?}");
    assert!(
        dt <= 0.02 && dr <= 0.2f64.to_radians(),
        "{method:?}: error {dt:.4} m {:.3}°; {r:?}",
        dr.to_degrees()
    );
}

#[test]
fn icp_recovers_a_known_transform_on_a_real_vlp16_revolution() {
    let rev = real_revolution();
    assert!(rev.len() > 12_000, "{}", rev.len());
    check_recovers(
        &rev,
        Method::Icp,
        0.0,
        small(),
        nalgebra::Matrix4::identity(),
    );
}

#[test]
fn ndt_recovers_known_transforms_on_a_real_vlp16_revolution() {
    let rev = real_revolution();
    let id = nalgebra::Matrix4::identity();
    check_recovers(&rev, Method::Ndt, 0.0, small(), id);
    // multi-resolution: the coarse cubes pull in an offset outside ICP's basin, from zero
    check_recovers(&rev, Method::Ndt, 0.0, large(), id);
    // and with ±3 cm range-like noise on every coordinate
    check_recovers(&rev, Method::Ndt, 0.03, small(), id);
}

#[test]
fn point_to_plane_recovers_a_known_transform_on_a_real_vlp16_revolution() {
    check_recovers(
        &real_revolution(),
        Method::PointToPlane,
        0.0,
        small(),
        nalgebra::Matrix4::identity(),
    );
}

/// On VLP-16 rings a 36 cm / 4° offset is outside ICP's basin: the result says so (not a
/// confident wrong pose), and an initial guess from odometry (off by 2 cm, 0.3°) brings it in.
#[test]
fn a_large_offset_on_real_rings_is_not_converged_until_odometry_helps() {
    let rev = real_revolution();
    let t = large();
    let source = transformed(&rev, &t.try_inverse().expect("inv"));
    for m in [Method::Icp, Method::PointToPlane] {
        let r = register(
            &source,
            &rev,
            m,
            nalgebra::Matrix4::identity(),
            &RegisterConfig::default(),
        )
        .expect("registration");
        let (dt, dr) = pose_error(&r.transform, &t);
        assert!(
            !r.verdict.is_converged() || (dt <= 0.02 && dr <= 0.2f64.to_radians()),
            "{m:?} claims convergence {dt:.3} m {:.2}° off: {r:?}",
            dr.to_degrees()
        );
    }
    let odometry = large() * pose(0.02, 0.0, 0.0, 0.0, 0.0, 0.3f64.to_radians());
    check_recovers(&rev, Method::PointToPlane, 0.0, t, odometry);
    check_recovers(&rev, Method::Icp, 0.0, t, odometry);
}

#[test]
fn both_methods_recover_a_known_transform_on_a_noisy_dig_site() {
    let s = site();
    check_recovers(
        &s,
        Method::Icp,
        0.01,
        large(),
        nalgebra::Matrix4::identity(),
    );
    check_recovers(
        &s,
        Method::PointToPlane,
        0.01,
        large(),
        nalgebra::Matrix4::identity(),
    );
    check_recovers(
        &s,
        Method::Ndt,
        0.01,
        large(),
        nalgebra::Matrix4::identity(),
    );
}

/// CPD (table 1.2's third method) on the dig site: it weighs every pair, so it needs no
/// partner distance; it is thinned to 1,500 points per cloud, which bounds its precision.
#[test]
fn cpd_recovers_a_known_transform_on_a_noisy_dig_site() {
    check_recovers(
        &site(),
        Method::Cpd,
        0.01,
        large(),
        nalgebra::Matrix4::identity(),
    );
}

#[test]
fn flat_ground_is_reported_as_featureless_not_as_a_pose() {
    let flat: Vec<[f32; 3]> = (0..10_000)
        .map(|k| {
            [
                -5.0 + 0.1 * (k % 100) as f32,
                -5.0 + 0.1 * (k / 100) as f32,
                0.0,
            ]
        })
        .collect();
    let moved = transformed(&flat, &pose(0.3, 0.2, 0.0, 0.0, 0.0, 0.0));
    for m in [Method::Icp, Method::PointToPlane, Method::Ndt, Method::Cpd] {
        let r = register(
            &moved,
            &flat,
            m,
            nalgebra::Matrix4::identity(),
            &RegisterConfig::default(),
        )
        .expect("registration");
        assert!(!r.verdict.is_converged(), "{m:?}: {r:?}");
        let why = r.verdict.reason().expect("a reason");
        assert!(why.contains("six degrees of freedom"), "{why}");
    }
}

#[test]
fn a_bad_initial_guess_is_reported_as_not_converged() {
    let s = site();
    let t = pose(0.3, -0.2, 0.0, 0.0, 0.0, 0.05);
    let source = transformed(&s, &t.try_inverse().expect("inv"));
    // 3 m and 120° off
    let init = pose(3.0, 0.0, 0.0, 0.0, 0.0, 120f64.to_radians());
    for m in [Method::Icp, Method::PointToPlane, Method::Ndt, Method::Cpd] {
        let r = register(&source, &s, m, init, &RegisterConfig::default()).expect("registration");
        let (dt, dr) = pose_error(&r.transform, &t);
        // not converged, or (CPD weighs every pair and may find its way back) right
        assert!(
            !r.verdict.is_converged() || (dt <= 0.02 && dr <= 0.2f64.to_radians()),
            "{m:?}: {r:?}"
        );
        assert!(r.verdict.is_converged() || r.verdict.reason().is_some());
    }
    // too few points is an error, not a result
    assert!(register(
        &[[0.0; 3]; 3],
        &s,
        Method::Icp,
        init,
        &RegisterConfig::default()
    )
    .is_err());
}

#[test]
fn register_cli_prints_the_transform_as_json() {
    let dir = std::env::temp_dir().join(format!("exc-mapping-reg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let s = site();
    let t = large();
    let write = |name: &str, pts: &[[f32; 3]]| {
        let p = dir.join(name);
        let fp: Vec<[f32; 4]> = pts.iter().map(|q| [q[0], q[1], q[2], 0.0]).collect();
        let mut f = std::fs::File::create(&p).expect("create");
        cloud_io::pcd::write_pcd(&mut f, &fp).expect("write");
        p
    };
    let src = write(
        "source.pcd",
        &transformed(&s, &t.try_inverse().expect("inv")),
    );
    let tgt = write("target.pcd", &s);
    for (method, init) in [
        ("p2plane", None),
        ("ndt", None),
        ("icp", Some("0.25,-0.2,0.05,0,0,0.07")),
    ] {
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_mapping"));
        cmd.args(["register", "--source"])
            .arg(&src)
            .arg("--target")
            .arg(&tgt)
            .args(["--method", method]);
        if let Some(i) = init {
            cmd.args(["--init", i]);
        }
        let o = cmd.output().expect("run mapping register");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
        assert_eq!(j["converged"], true, "{j}");
        let m = j["transform"].as_array().expect("transform");
        let mut a = [[0.0f64; 4]; 4];
        for (i, row) in m.iter().enumerate() {
            for (k, v) in row.as_array().expect("row").iter().enumerate() {
                a[i][k] = v.as_f64().expect("number");
            }
        }
        let (dt, dr) = pose_error(&a, &t);
        assert!(
            dt <= 0.02 && dr <= 0.2f64.to_radians(),
            "{method}: {dt} m {dr} rad"
        );
        for k in ["iterations", "fitness", "time_ms"] {
            assert!(j[k].is_number(), "{k} in {j}");
        }
    }
    // a wrong --init is refused with what is expected
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_mapping"))
        .args(["register", "--source"])
        .arg(&src)
        .arg("--target")
        .arg(&tgt)
        .args(["--init", "1,2,3"])
        .output()
        .expect("run");
    assert!(!o.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}
