//! Excavation volume against a known truth: a flat dig area scanned before and after a pit of
//! known volume was dug, by a stereo-like camera (2 % depth error along each ray) and by a
//! LiDAR-like sensor (±3 cm range noise), through the library and through `mapping volume`.

use mapping::grid::{ElevationGrid, GridSpec};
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
    let cam = [0.0f32, 0.0, 2.2];
    let mut n = Noise(seed);
    let mut pts = Vec::new();
    // ~1 cm spacing: a dense stereo cloud of the dig area (a ZED frame has far more)
    let step = 0.01;
    let mut x = 1.0f32;
    while x < 4.0 {
        let mut y = -1.5f32;
        while y < 1.5 {
            let z = if dug { bowl(x, y) } else { 0.0 };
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
    perception::cloud_io::write_pcd(&mut f, &fp).expect("write pcd");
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
