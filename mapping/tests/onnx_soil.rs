//! The ONNX soil-image path against onnxruntime: `tests/onnx/make_soil_model.py` builds a tiny
//! classifier (weights fixed by seed; nothing downloaded) and records onnxruntime's outputs on
//! four images; tract must give the same to 1e-4. Needs `onnx` and `onnxruntime` in
//! `$PYTHON` (scripts/test.sh installs them in target/pyenv).
#![cfg(feature = "onnx")]

mod common;

use mapping::soil_image::SoilImageClassifier;
use std::path::PathBuf;

fn make_model(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("exc-mapping-onnx-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/onnx/make_soil_model.py");
    let o = std::process::Command::new(&python)
        .arg(script)
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e}"));
    assert!(
        o.status.success(),
        "{python} {script} failed (pip install onnx onnxruntime numpy; scripts/test.sh does): {}",
        String::from_utf8_lossy(&o.stderr)
    );
    dir
}

fn classes() -> Vec<String> {
    ["sand", "soil", "gravel"].map(String::from).to_vec()
}

#[test]
fn tract_matches_onnxruntime_on_the_generated_model() {
    let dir = make_model("tract");
    let bytes = std::fs::read(dir.join("soil_tiny.onnx")).expect("model");
    let m = SoilImageClassifier::load(&bytes, [1, 3, 224, 224], classes()).expect("load");
    let raw = std::fs::read(dir.join("inputs.bin")).expect("inputs");
    let floats: Vec<f32> = raw
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let per = 3 * 224 * 224;
    let want = std::fs::read_to_string(dir.join("ort_probs.txt")).expect("reference");
    let mut worst = 0.0f32;
    for (k, line) in want.lines().enumerate() {
        let r: Vec<f32> = line
            .split_whitespace()
            .map(|v| v.parse().expect("number"))
            .collect();
        let got = m
            .classify(&floats[k * per..(k + 1) * per])
            .expect("classify");
        for (a, b) in got.iter().zip(&r) {
            worst = worst.max((a - b).abs());
        }
    }
    println!("worst difference to onnxruntime: {worst:e}");
    assert!(worst <= 1e-4, "{worst}");
    // a wrong image size is an error, not a panic
    assert!(m.classify(&[0.0; 10]).is_err());
    // class names that do not match the outputs are refused at load
    assert!(SoilImageClassifier::load(&bytes, [1, 3, 224, 224], vec!["a".into()]).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn map5d_fuses_the_image_class_from_the_model() {
    let dir = make_model("map5d");
    let pcd = |name: &str, i: f32| {
        let p = dir.join(name);
        let pts: Vec<[f32; 4]> = (0..400)
            .map(|k| [1.0 + 0.05 * (k % 20) as f32, 0.05 * (k / 20) as f32, 0.0, i])
            .collect();
        let mut f = std::fs::File::create(&p).expect("create");
        cloud_io::pcd::write_pcd(&mut f, &pts).expect("write");
        p
    };
    let (g, l) = (pcd("ground.pcd", 0.0), pcd("lidar.pcd", 40.0));
    let m = dir.join("machine.csv");
    std::fs::write(
        &m,
        "t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad\n0,0.2,0.2,0.2,0\n",
    )
    .expect("w");
    let t = dir.join("labels.csv");
    // intensity 40 lies between sand (70) and soil (14): the image decides
    std::fs::write(
        &t,
        "class,intensity\nsand,68\nsand,72\nsoil,12\nsoil,16\ngravel,40\ngravel,44\n",
    )
    .expect("w");
    // image 3 of the generated set (onnxruntime: gravel 0.92)
    let raw = std::fs::read(dir.join("inputs.bin")).expect("inputs");
    let per = 3 * 224 * 224 * 4;
    let img = dir.join("image.bin");
    std::fs::write(&img, &raw[3 * per..4 * per]).expect("w");
    let out = dir.join("map.csv");
    let files = common::Map5dFiles {
        ground: &g,
        lidar: &l,
        machine: &m,
        train: &t,
        out: &out,
    };
    let o = common::map5d_with_image(&files, &dir.join("soil_tiny.onnx"), &img);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let want = std::fs::read_to_string(dir.join("ort_probs.txt")).expect("reference");
    let r: Vec<f64> = want
        .lines()
        .nth(3)
        .expect("line")
        .split_whitespace()
        .map(|v| v.parse().expect("number"))
        .collect();
    let got: Vec<f64> = j["image_probs"]
        .as_array()
        .expect("image_probs")
        .iter()
        .map(|v| v.as_f64().expect("number"))
        .collect();
    for (a, b) in got.iter().zip(&r) {
        assert!((a - b).abs() <= 1e-4, "{got:?} vs {r:?}");
    }
    assert!(j["image_error"].is_null(), "{j}");
    let per_class = j["cells_per_class"].as_array().expect("counts");
    let classes = j["classes"].as_array().expect("classes");
    let gravel = classes.iter().position(|c| c == "gravel").expect("gravel");
    assert_eq!(per_class[gravel], j["cells"], "every cell gravel: {j}");
    let _ = std::fs::remove_dir_all(&dir);
}
