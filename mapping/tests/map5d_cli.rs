//! `mapping map5d`: a sand strip and a soil strip, one dig in the soil, a labelled training
//! file; the map says which cell is which and where the force index was taken.

mod common;

use machine_model::config::MachineConfig;
use machine_model::kinematics::Kinematics;
use std::fmt::Write as _;

#[test]
fn map5d_cli_classifies_cells_and_names_bad_training_files() {
    let dir = std::env::temp_dir().join(format!("exc-mapping-5d-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let write = |name: &str, pts: &[[f32; 4]]| {
        let p = dir.join(name);
        let mut f = std::fs::File::create(&p).expect("create");
        cloud_io::pcd::write_pcd(&mut f, pts).expect("write");
        p
    };
    let (mut ground, mut lidar) = (Vec::new(), Vec::new());
    for i in 0..60 {
        for j in 0..40 {
            let (x, y) = (1.0 + 0.025 * i as f32, -0.5 + 0.025 * j as f32);
            ground.push([x, y, 0.0, 0.0]);
            // sand (bright) for x < 1.6, soil (dark) beyond
            lidar.push([x, y, 0.0, if x < 1.6 { 70.0 } else { 14.0 }]);
        }
    }
    let g = write("ground.pcd", &ground);
    let l = write("lidar.pcd", &lidar);
    // one dig into the soil at 2.0 m, 20 cm deep, bucket head pressure up while in the ground
    let machine = MachineConfig::thesis_default().expect("machine");
    let kin = Kinematics::new(&machine).expect("kin");
    let foot = machine.geometry.boom_foot_height_m;
    let bucket = machine.cylinders.as_array()[2];
    let mut csv = String::from(
        "t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad,bucket_head_pa,bucket_rod_pa\n",
    );
    for i in 0..=40 {
        let h = 0.3 - 0.5 * (1.0 - ((i as f32 - 20.0) / 20.0).abs());
        let q = kin.tip_inverse(2.0, h - foot, (-80f32).to_radians());
        let s = kin.strokes_from_angles(&q);
        // head force 3100 N at the deepest point, rod 1200 N: net 1900 N (table 6.3, soil)
        let depth = (-h).max(0.0) / 0.2;
        let ph = depth * 3100.0 / bucket.head_area_m2;
        let pr = depth * 1200.0 / bucket.rod_area_m2;
        writeln!(
            csv,
            "{},{},{},{},0,{ph},{pr}",
            i as f32 * 0.01,
            s[0],
            s[1],
            s[2]
        )
        .expect("fmt");
    }
    let m = dir.join("machine.csv");
    std::fs::write(&m, csv).expect("write");
    let mut train = String::from("class,intensity,head_force_n,net_force_n\n");
    for k in 0..10 {
        let e = k as f32 / 9.0 * 2.0 - 1.0;
        writeln!(
            train,
            "sand,{},{},{}",
            70.0 + 2.0 * e,
            3205.0 + 20.0 * e,
            2050.0 - 20.0 * e
        )
        .expect("fmt");
        writeln!(
            train,
            "soil,{},{},{}",
            14.0 + 2.0 * e,
            3100.0 + 20.0 * e,
            1900.0 - 20.0 * e
        )
        .expect("fmt");
    }
    let t = dir.join("labels.csv");
    std::fs::write(&t, train).expect("write");
    let out = dir.join("map.csv");
    let run = |train: &std::path::Path| {
        std::process::Command::new(env!("CARGO_BIN_EXE_mapping"))
            .args(["map5d", "--ground"])
            .arg(&g)
            .arg("--lidar")
            .arg(&l)
            .arg("--machine")
            .arg(&m)
            .arg("--train")
            .arg(train)
            .arg("--out")
            .arg(&out)
            // the contact's own sample: its force is checked exactly below
            .args(["--force-window", "0"])
            .output()
            .expect("run")
    };
    let o = run(&t);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let contacts = j["contacts"].as_array().expect("contacts");
    assert_eq!(contacts.len(), 1, "{j}");
    let net = contacts[0]["net_force_n"].as_f64().expect("net");
    assert!((net - 1900.0).abs() < 5.0, "{j}");
    let text = std::fs::read_to_string(&out).expect("map");
    let mut sand = 0;
    let mut soil_dug = 0;
    let header: Vec<&str> = text.lines().next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (class_col, net_col) = (col("class"), col("net_force_n"));
    for l in text.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let x: f32 = f[0].parse().expect("x");
        let class = f[class_col];
        if x < 1.55 {
            assert_eq!(class, "sand", "{l}");
            sand += 1;
        }
        if !f[net_col].is_empty() {
            // the force index only where the bucket dug, and there it is soil
            assert!((x - 2.0).abs() < 0.25, "{l}");
            assert_eq!(class, "soil", "{l}");
            soil_dug += 1;
        }
    }
    assert!(sand >= 200 && soil_dug > 10, "{sand} {soil_dug}");
    // a missing image model is reported and the map is made without it
    let out2 = dir.join("map2.ply");
    let files = common::Map5dFiles {
        ground: &g,
        lidar: &l,
        machine: &m,
        train: &t,
        out: &out2,
    };
    let o = common::map5d_with_image(&files, &dir.join("missing.onnx"), &dir.join("missing.bin"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let why = j["image_error"].as_str().expect("image_error");
    assert!(why.contains("missing.onnx"), "{j}");
    assert!(j["cells_per_class"][0].as_u64().expect("count") > 0, "{j}");
    let bad = dir.join("bad_labels.csv");
    std::fs::write(&bad, "class,intensity\nsand,bright\n").expect("w");
    let o = run(&bad);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("bad_labels.csv") && e.contains("line 2"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
