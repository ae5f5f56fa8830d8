//! `mapping preprocess`: a tilted plane with strays in, level plane out; PLY in, CSV/PCD out.

use std::process::Command;

#[test]
fn preprocess_levels_a_tilted_scan_removes_strays_and_thins() {
    let dir = std::env::temp_dir().join(format!("exc-mapping-pre-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    // a 2 m × 2 m plane tilted by 10° about x (row form: p′ = p · Rx(−10°) tilts it), 1 cm grid
    let a = (-10f32).to_radians();
    let mut pts: Vec<[f32; 4]> = Vec::new();
    for i in 0..200 {
        for j in 0..200 {
            let (x, y) = (i as f32 * 0.01, j as f32 * 0.01);
            // row vector [x y h] times Rx(a): y′ = y cos a − h sin a, z′ = y sin a + h cos a
            // (h = 12 mm: level, the plane lies inside one layer of 5 cm voxels)
            let h = 0.012;
            pts.push([x, y * a.cos() - h * a.sin(), y * a.sin() + h * a.cos(), 7.0]);
        }
    }
    pts.push([1.0, 1.0, 5.0, 0.0]);
    pts.push([-4.0, 1.0, 0.0, 0.0]);
    let input = dir.join("tilted.ply");
    let mut f = std::fs::File::create(&input).expect("create");
    cloud_io::ply::write_ply(&mut f, &pts).expect("write");
    drop(f);
    let bin = env!("CARGO_BIN_EXE_mapping");
    let out = dir.join("level.csv");
    let o = Command::new(bin)
        .args(["preprocess", "--in"])
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .args([
            "--tilt-deg",
            "10,0,0",
            "--outliers",
            "8,1.0",
            "--voxel",
            "0.05",
        ])
        .output()
        .expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(j["points_in"], 40_002, "{j}");
    assert_eq!(j["outliers_removed"], 2, "{j}");
    let n = j["points_out"].as_u64().expect("points_out");
    assert!((1_600..=1_800).contains(&n), "{j}");
    let csv = std::fs::read_to_string(&out).expect("csv");
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("x,y,z,intensity"));
    for l in lines {
        let z: f32 = l.split(',').nth(2).expect("z").parse().expect("number");
        assert!((z - 0.012).abs() < 2e-3, "not level: {l}");
    }
    // a bad option and a broken input are named
    let o = Command::new(bin)
        .args(["preprocess", "--in"])
        .arg(&input)
        .arg("--out")
        .arg(dir.join("x.xyz"))
        .output()
        .expect("run");
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("x.xyz"));
    let broken = dir.join("broken.ply");
    std::fs::write(&broken, b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5\n").expect("w");
    let o = Command::new(bin)
        .args(["preprocess", "--in"])
        .arg(&broken)
        .arg("--out")
        .arg(dir.join("y.pcd"))
        .output()
        .expect("run");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("broken.ply") && e.contains("not a usable PLY"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// NaN and infinite points in (issue 22: written out as NaN while `"not_finite_dropped": 0` was
/// reported): left out of the output, counted in the report, said in the log; a cloud of
/// nothing but NaN is refused.
#[test]
fn points_that_are_not_finite_are_left_out_and_counted() {
    let dir = std::env::temp_dir().join(format!("exc-mapping-nan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let input = dir.join("nan.pcd");
    let pts = [
        [0.0, 0.0, 0.0, 1.0],
        [f32::NAN, 0.0, 0.0, 1.0],
        [1.0, 0.0, f32::INFINITY, 1.0],
        [1.0, 1.0, 0.0, 1.0],
    ];
    let mut f = std::fs::File::create(&input).expect("create");
    cloud_io::pcd::write_pcd(&mut f, &pts).expect("write");
    drop(f);
    let out = dir.join("out.csv");
    let bin = env!("CARGO_BIN_EXE_mapping");
    let o = Command::new(bin)
        .args(["preprocess", "--in"])
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(j["points_in"], 4, "{j}");
    assert_eq!(j["not_finite_dropped"], 2, "{j}");
    assert_eq!(j["points_out"], 2, "{j}");
    let csv = std::fs::read_to_string(&out).expect("csv");
    assert!(!csv.contains("NaN") && !csv.contains("inf"), "{csv}");
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("2 of its 4 points have a NaN or infinite value"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let all_nan = dir.join("all-nan.pcd");
    let mut f = std::fs::File::create(&all_nan).expect("create");
    cloud_io::pcd::write_pcd(&mut f, &[[f32::NAN; 4]; 3]).expect("write");
    drop(f);
    let o = Command::new(bin)
        .args(["preprocess", "--in"])
        .arg(&all_nan)
        .arg("--out")
        .arg(dir.join("z.csv"))
        .output()
        .expect("run");
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && e.contains("no finite points (3 read, each with a NaN or an infinity)"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
