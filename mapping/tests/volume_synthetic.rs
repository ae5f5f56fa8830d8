//! Excavation volume against a known truth: a flat dig area scanned before and after a pit of
//! known volume was dug, by a stereo-like camera (2 % depth error along each ray) and by a
//! LiDAR-like sensor (±3 cm range noise), through the library and through `mapping volume`.

use mapping::grid::{ElevationGrid, GridSpec};
use mapping::registration::{pose, pose_error, transformed};
use mapping::volume::{volume, VolumeOptions};
use std::process::Command;

/// Deterministic Gaussian noise (sum of 12 uniforms).
struct Noise(u64);
impl Noise {
    fn unit(&mut self) -> f32 {
        let mut s = 0.0;
        for _ in 0..12 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            s += (self.0 >> 40) as f32 / (1u64 << 24) as f32;
        }
        s - 6.0
    }
}

/// A bowl 1.2 m across, 0.3 m deep at its centre (2.5, 0): cosine profile, volume
/// π r² A (1/2 − 2/π²) = 0.3 · π · 0.36 · (0.5 − 0.2026) ≈ 0.1009 m³.
fn bowl(x: f32, y: f32) -> f32 {
    let r = ((x - 2.5).powi(2) + y * y).sqrt();
    if r < 0.6 {
        -0.3 * 0.5 * (1.0 + (std::f32::consts::PI * r / 0.6).cos())
    } else {
        0.0
    }
}

fn bowl_volume_m3() -> f64 {
    let (a, r) = (0.3f64, 0.6f64);
    std::f64::consts::PI * r * r * a * (0.5 - 2.0 / (std::f64::consts::PI * std::f64::consts::PI))
}

/// A dense scan of the dig area (1.0..4.0 m ahead, ±1.5 m, 90,000 points) from a camera at
/// 2.2 m height:
/// every point moved along its ray by `rel_err` × range × noise (stereo) or by `abs_err` ×
/// noise (LiDAR).
fn scan(dug: bool, rel_err: f32, abs_err: f32, seed: u64) -> Vec<[f32; 3]> {
    scan_of(|_, _| 0.0, dug, rel_err, abs_err, seed)
}

/// The dig area with landmarks that stay: a pile (0.5 m cone) and a ridge, on a 3 % slope.
fn landmarks(x: f32, y: f32) -> f32 {
    let rp = ((x - 1.6).powi(2) + (y + 0.9).powi(2)).sqrt();
    let pile = if rp < 0.6 {
        0.5 * (1.0 - rp / 0.6)
    } else {
        0.0
    };
    let ridge = 0.3 * (-((y - 1.15) / 0.15).powi(2)).exp() * (x / 4.0);
    pile + ridge + 0.03 * (x - 1.0)
}

fn scan_of(
    ground: impl Fn(f32, f32) -> f32,
    dug: bool,
    rel_err: f32,
    abs_err: f32,
    seed: u64,
) -> Vec<[f32; 3]> {
    let cam = [0.0f32, 0.0, 2.2];
    let mut n = Noise(seed);
    let mut pts = Vec::new();
    // ~1 cm spacing: a dense stereo cloud of the dig area (a ZED frame has far more)
    let step = 0.01;
    let mut x = 1.0f32;
    while x < 4.0 {
        let mut y = -1.5f32;
        while y < 1.5 {
            let z = ground(x, y) + if dug { bowl(x, y) } else { 0.0 };
            let d = [x - cam[0], y - cam[1], z - cam[2]];
            let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let e = 1.0 + (rel_err * r + abs_err) * n.unit() / r;
            pts.push([cam[0] + d[0] * e, cam[1] + d[1] * e, cam[2] + d[2] * e]);
            y += step;
        }
        x += step;
    }
    pts
}

fn measured(before: &[[f32; 3]], after: &[[f32; 3]]) -> mapping::volume::VolumeResult {
    let spec = GridSpec::around([before, after], 0.05).expect("grid");
    let (mut b, mut a) = (ElevationGrid::new(spec), ElevationGrid::new(spec));
    b.insert(before);
    a.insert(after);
    volume(&b, &a, &VolumeOptions::default()).expect("volume")
}

#[test]
fn stereo_pair_gives_the_pit_volume_within_2_percent() {
    let truth = bowl_volume_m3();
    let v = measured(&scan(false, 0.02, 0.0, 1), &scan(true, 0.02, 0.0, 2));
    let err = (v.volume_m3 - truth) / truth;
    assert!(
        err.abs() <= 0.02,
        "measured {v:?}, truth {truth:.4} m³, error {:.2} %",
        err * 100.0
    );
    assert!(v.coverage > 0.99, "{v:?}");
    // the reported uncertainty covers the error
    assert!(
        v.uncertainty_m3 > 0.0 && (v.volume_m3 - truth).abs() < 3.0 * v.uncertainty_m3 + 1e-4,
        "{v:?}"
    );
}

#[test]
fn lidar_noise_pair_gives_the_pit_volume_within_2_percent() {
    let truth = bowl_volume_m3();
    let v = measured(&scan(false, 0.0, 0.03, 3), &scan(true, 0.0, 0.03, 4));
    let err = (v.volume_m3 - truth) / truth;
    assert!(
        err.abs() <= 0.02,
        "measured {v:?}, truth {truth:.4} m³, error {:.2} %",
        err * 100.0
    );
}

fn write_pcd(path: &std::path::Path, pts: &[[f32; 3]]) {
    let fp: Vec<[f32; 4]> = pts.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
    let mut f = std::fs::File::create(path).expect("create pcd");
    cloud_io::pcd::write_pcd(&mut f, &fp).expect("write pcd");
}

fn mapping_bin() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_BIN_EXE_mapping"))
}

#[test]
fn volume_cli_prints_json_and_refuses_bad_files_by_name() {
    let dir = std::env::temp_dir().join(format!("exc-mapping-vol-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let (a, b) = (dir.join("before.pcd"), dir.join("after.pcd"));
    write_pcd(&a, &scan(false, 0.02, 0.0, 5));
    write_pcd(&b, &scan(true, 0.02, 0.0, 6));
    let o = Command::new(mapping_bin())
        .args(["volume", "--before"])
        .arg(&a)
        .arg("--after")
        .arg(&b)
        .output()
        .expect("run mapping volume");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let truth = bowl_volume_m3();
    let v = j["volume_m3"].as_f64().expect("volume_m3");
    assert!(((v - truth) / truth).abs() <= 0.02, "{j}");
    for k in ["cut_m3", "fill_m3", "coverage", "uncertainty_m3"] {
        assert!(j[k].is_number(), "{k} missing in {j}");
    }
    // a corrupt header and an empty cloud: errors that name the file
    let bad = dir.join("corrupt.pcd");
    std::fs::write(&bad, b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4\n").expect("write");
    let empty = dir.join("empty.pcd");
    write_pcd(&empty, &[]);
    for (f, what) in [(&bad, "not a usable PCD"), (&empty, "no points")] {
        let o = Command::new(mapping_bin())
            .args(["volume", "--before"])
            .arg(f)
            .arg("--after")
            .arg(&b)
            .output()
            .expect("run");
        assert!(!o.status.success());
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(&*f.to_string_lossy()) && e.contains(what), "{e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The second scan from another pose (6 cm, 1.5° yaw, tilted 0.4°/0.6°): without registration
/// the volume is far off; `--register ndt` (the thesis' method) recovers the pose and the
/// volume within 2 %. On flat featureless ground the registration says it cannot, and no
/// volume is printed.
#[test]
fn volume_cli_registers_a_misaligned_pair_with_ndt_first() {
    let dir = std::env::temp_dir().join(format!("exc-mapping-volreg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let t = pose(
        0.06,
        -0.04,
        0.03,
        0.4f64.to_radians(),
        -0.6f64.to_radians(),
        1.5f64.to_radians(),
    );
    let (a, b) = (dir.join("before.pcd"), dir.join("after.pcd"));
    write_pcd(&a, &scan_of(landmarks, false, 0.02, 0.0, 21));
    let after = scan_of(landmarks, true, 0.02, 0.0, 22);
    write_pcd(&b, &transformed(&after, &t.try_inverse().expect("inv")));
    let truth = bowl_volume_m3();
    let run = |extra: &[&str]| {
        let o = Command::new(mapping_bin())
            .args(["volume", "--before"])
            .arg(&a)
            .arg("--after")
            .arg(&b)
            .args(extra)
            .output()
            .expect("run mapping volume");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).expect("JSON")
    };
    let raw = run(&[]);
    let v = raw["volume_m3"].as_f64().expect("volume");
    assert!(
        ((v - truth) / truth).abs() > 0.10,
        "unregistered should be far off: {v} vs {truth}"
    );
    let j = run(&["--register", "ndt"]);
    let v = j["volume_m3"].as_f64().expect("volume");
    let err = (v - truth) / truth;
    assert!(err.abs() <= 0.02, "{:.2} %: {j}", err * 100.0);
    let m = j["transform"].as_array().expect("transform");
    let mut tm = [[0.0f64; 4]; 4];
    for (i, row) in m.iter().enumerate() {
        for (k, x) in row.as_array().expect("row").iter().enumerate() {
            tm[i][k] = x.as_f64().expect("number");
        }
    }
    let (dt, dr) = pose_error(&tm, &t);
    assert!(
        dt <= 0.02 && dr <= 0.2f64.to_radians(),
        "{dt} m {dr} rad: {j}"
    );
    assert_eq!(j["registration"]["converged"], true, "{j}");
    // featureless: flat ground slides, so no volume from a guessed pose
    let (fa, fb) = (dir.join("flat_a.pcd"), dir.join("flat_b.pcd"));
    write_pcd(&fa, &scan(false, 0.02, 0.0, 23));
    write_pcd(&fb, &transformed(&scan(true, 0.02, 0.0, 24), &t));
    let o = Command::new(mapping_bin())
        .args(["volume", "--before"])
        .arg(&fa)
        .arg("--after")
        .arg(&fb)
        .args(["--register", "ndt"])
        .output()
        .expect("run");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "{e} {}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert!(
        e.contains("did not converge") && e.contains("flat_b.pcd"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
