//! Bucket volume against a known truth: the parametric thesis bucket filled with a heaped soil
//! surface, scanned from above (±2 mm, a hole, thinned), 1.5 cm / 2° off the model's frame.

use mapping::bucket::{measure, BucketOptions, BucketParams};
use mapping::registration::{pose, pose_error, transformed};

/// Soil surface: a level fill with a heap in the middle, m.
fn soil(x: f64, y: f64) -> f64 {
    0.09 + 0.05 * (-((x + 0.06).powi(2) + y * y) / 0.012).exp()
}

/// ∫ max(0, soil − inner surface) dA on a 1 mm grid.
fn truth_m3(b: &BucketParams) -> f64 {
    let (x0, x1) = (-b.radius_m - b.back_lean_m, b.floor_m);
    let h = b.width_m / 2.0;
    let d = 0.001;
    let mut v = 0.0;
    let mut x = x0 + d / 2.0;
    while x < x1 {
        let zb = b.floor_z(x).expect("inside");
        let mut y = -h + d / 2.0;
        while y < h {
            v += (soil(x, y) - zb).max(0.0) * d * d;
            y += d;
        }
        x += d;
    }
    v
}

/// The strike line from the top of the back wall to the cutting edge.
fn strike(b: &BucketParams, x: f64) -> f64 {
    let (xb, zt) = (-b.radius_m - b.back_lean_m, b.radius_m + b.back_height_m);
    zt * (b.floor_m - x) / (b.floor_m - xb)
}

struct Noise(u64);
impl Noise {
    fn next(&mut self, a: f64) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * a
    }
}

/// What a camera above sees: the soil or the bare inner surface, and the side plates' inner
/// faces above the soil; every 7th point lost, a 6 cm hole, ±2 mm noise.
fn scan(b: &BucketParams) -> Vec<[f32; 3]> {
    let mut n = Noise(5);
    let mut v = Vec::new();
    let (x0, x1) = (-b.radius_m - b.back_lean_m, b.floor_m);
    let h = b.width_m / 2.0;
    let s = 0.004;
    let mut k = 0u32;
    let mut keep = |x: f64, y: f64, z: f64, v: &mut Vec<[f32; 3]>, n: &mut Noise| {
        k += 1;
        let hole = (x + 0.10).abs() < 0.03 && (y - 0.05).abs() < 0.03;
        if !k.is_multiple_of(7) && !hole {
            v.push([
                (x + n.next(0.002)) as f32,
                (y + n.next(0.002)) as f32,
                (z + n.next(0.002)) as f32,
            ]);
        }
    };
    let mut x = x0 + s / 2.0;
    while x < x1 {
        let zb = b.floor_z(x).expect("inside");
        let mut y = -h + s / 2.0;
        while y < h {
            keep(x, y, soil(x, y).max(zb), &mut v, &mut n);
            y += s;
        }
        for side in [-h, h] {
            let mut z = soil(x, side).max(zb) + s;
            while z < strike(b, x) {
                keep(x, side, z, &mut v, &mut n);
                z += s;
            }
        }
        x += s;
    }
    v
}

#[test]
fn a_filled_bucket_scan_gives_its_soil_volume_within_5_percent() {
    let b = BucketParams::default();
    let truth = truth_m3(&b);
    assert!(truth > 0.005 && truth < 0.03, "{truth}");
    let t = pose(
        0.015,
        -0.01,
        0.01,
        1.5f64.to_radians(),
        -1f64.to_radians(),
        2f64.to_radians(),
    );
    let seen = transformed(&scan(&b), &t.try_inverse().expect("inv"));
    let m = measure(
        &b.mesh(),
        &seen,
        nalgebra::Matrix4::identity(),
        &BucketOptions::default(),
    )
    .expect("measure");
    let (dt, dr) = pose_error(&m.registration.transform, &t);
    let err = (m.volume.volume_m3 - truth) / truth;
    assert!(
        err.abs() <= 0.05,
        "volume {:.5} vs {truth:.5} m³ ({:.1} %), pose off {dt:.4} m {:.2}°: {m:?}",
        m.volume.volume_m3,
        err * 100.0,
        dr.to_degrees()
    );
    assert!(m.volume.interpolated_cells > 0, "the hole is filled: {m:?}");
    assert!(m.volume.coverage > 0.8 && m.volume.coverage < 1.0, "{m:?}");
}

#[test]
fn an_empty_bucket_holds_nothing_and_a_scan_far_off_is_refused() {
    let b = BucketParams::default();
    let mesh = b.mesh();
    let empty = transformed(&mesh.sample(8000, 3), &pose(0.0, 0.0, 0.0, 0.0, 0.0, 0.0));
    let m = measure(
        &mesh,
        &empty,
        nalgebra::Matrix4::identity(),
        &BucketOptions::default(),
    )
    .expect("measure");
    assert!(m.volume.volume_m3 < 2e-4, "{m:?}");
    // 40 cm and 90° away: not converged, no volume
    let far = transformed(
        &scan(&b),
        &pose(0.4, 0.3, 0.0, 0.0, 0.0, 90f64.to_radians()),
    );
    let r = measure(
        &mesh,
        &far,
        nalgebra::Matrix4::identity(),
        &BucketOptions::default(),
    );
    assert!(
        matches!(r, Err(mapping::bucket::BucketError::NotConverged(_))),
        "{r:?}"
    );
}

#[test]
fn bucket_cli_writes_the_model_measures_a_scan_and_names_bad_models() {
    let dir = std::env::temp_dir().join(format!("exc-mapping-bucket-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let bin = env!("CARGO_BIN_EXE_mapping");
    let model = dir.join("bucket.stl");
    let o = std::process::Command::new(bin)
        .args(["bucket-model", "--out"])
        .arg(&model)
        .output()
        .expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let b = BucketParams::default();
    let scan_path = dir.join("scan.pcd");
    let t = pose(
        0.01,
        0.005,
        -0.005,
        0.5f64.to_radians(),
        0.0,
        1f64.to_radians(),
    );
    let pts: Vec<[f32; 4]> = transformed(&scan(&b), &t.try_inverse().expect("inv"))
        .iter()
        .map(|p| [p[0], p[1], p[2], 0.0])
        .collect();
    let mut f = std::fs::File::create(&scan_path).expect("create");
    cloud_io::pcd::write_pcd(&mut f, &pts).expect("write");
    let run = |model: &std::path::Path| {
        std::process::Command::new(bin)
            .args(["bucket-volume", "--scan"])
            .arg(&scan_path)
            .arg("--model")
            .arg(model)
            .output()
            .expect("run")
    };
    let o = run(&model);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let truth = truth_m3(&b);
    let v = j["volume_m3"].as_f64().expect("volume_m3");
    assert!(((v - truth) / truth).abs() <= 0.05, "{v} vs {truth}: {j}");
    assert_eq!(j["registration"]["converged"], true, "{j}");
    // a corrupt model: the error names the file and says what is wrong
    let bad = dir.join("broken.stl");
    std::fs::write(
        &bad,
        b"solid x\nfacet normal 0 0 1\n  outer loop\n  vertex 1 2\n",
    )
    .expect("w");
    let o = run(&bad);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("broken.stl") && e.contains("not a usable bucket model"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
