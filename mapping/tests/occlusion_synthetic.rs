//! Occlusion filling against a known truth (thesis 6.5): a pile in front of the sensor, a dig
//! behind it. The sensor's scan (ray-cast) misses the pit; the bucket trajectory (strokes from
//! safety-core's inverse kinematics at 100 Hz, as the ECU would report them) fills it.

use ipc_schema::msg::MachineState;
use machine_model::config::MachineConfig;
use machine_model::kinematics::Kinematics;
use mapping::grid::{ElevationGrid, GridSpec};
use mapping::occlusion::{merge, visibility, BucketSweep, Source, Visibility};

/// A LiDAR on a tripod (6.3.1), low enough that the mound hides the dig behind it.
const SENSOR: [f32; 3] = [0.3, 0.0, 0.7];
const WIDTH_M: f32 = 0.381;

/// A mound 0.5 m high at 0.95 m, flat top 0.15 m round, flanks out to 0.4 m.
fn pile(x: f32, y: f32) -> f32 {
    let r = ((x - 0.95).powi(2) + y * y).sqrt();
    (0.5 * (1.0 - (r - 0.15) / 0.25)).clamp(0.0, 0.5)
}

/// The dig (as the simulator's operator digs): reach out to 2.1 m above the ground, penetrate
/// to 15 cm, drag in to 1.5 m, lift; as (time s, tip radius m, tip height above ground m).
fn path() -> Vec<(f32, f32, f32)> {
    let key = [
        (0.0, 2.1, 0.3),
        (1.0, 2.1, -0.15),
        (4.0, 1.5, -0.15),
        (5.0, 1.5, 0.35),
    ];
    let mut v = Vec::new();
    for w in key.windows(2) {
        let (a, b) = (w[0], w[1]);
        let n = ((b.0 - a.0) * 100.0) as usize;
        for i in 0..n {
            let f = i as f32 / n as f32;
            v.push((
                a.0 + f * (b.0 - a.0),
                a.1 + f * (b.1 - a.1),
                a.2 + f * (b.2 - a.2),
            ));
        }
    }
    v
}

/// Machine states along the path (swing 0), then 2 s of swinging away 0.35 m above the
/// ground (in the air: not ground).
fn states(kin: &Kinematics, foot_h: f32, p: &[(f32, f32, f32)]) -> Vec<MachineState> {
    let transit = (0..200).map(|i| (5.0 + 0.01 * i as f32, 1.5, 0.35, 0.005 * i as f32));
    p.iter()
        .map(|&(t, r, h)| (t, r, h, 0.0))
        .chain(transit)
        .map(|(t, r, h, swing)| {
            // the bucket link as steep as needed for the joint limits (an operator curls in)
            let q = (0..=12)
                .map(|i| kin.tip_inverse(r, h - foot_h, (-70.0 - 5.0 * i as f32).to_radians()))
                .find(|q| {
                    let p = kin.points(q)[2];
                    (p[0] - r).abs() < 0.005 && (p[1] - (h - foot_h)).abs() < 0.005
                })
                .unwrap_or_else(|| kin.tip_inverse(r, h - foot_h, (-80f32).to_radians()));
            let mut m = MachineState {
                stroke_m: kin.strokes_from_angles(&q),
                swing_rad: swing,
                ..Default::default()
            };
            m.header.time_of_validity_ns = (t * 1e9) as u64;
            m
        })
        .collect()
}

/// The cut the bucket leaves: per 1 mm of x, the lowest tip height over the (densified) path,
/// never above the ground; across the bucket's width (swing 0: along y).
struct Cut(Vec<f32>);
impl Cut {
    fn of(tips: &[[f32; 3]]) -> Self {
        let mut low = vec![0.0f32; 5000];
        for w in tips.windows(2) {
            for s in 0..20 {
                let f = s as f32 / 20.0;
                let px = w[0][0] + f * (w[1][0] - w[0][0]);
                let pz = w[0][2] + f * (w[1][2] - w[0][2]);
                if let Some(l) = low.get_mut((px * 1000.0).round() as usize) {
                    *l = l.min(pz);
                }
            }
        }
        Self(low)
    }
    fn at(&self, x: f32, y: f32) -> f32 {
        if y.abs() > WIDTH_M / 2.0 || x < 0.0 {
            return 0.0;
        }
        self.0
            .get((x * 1000.0).round() as usize)
            .copied()
            .unwrap_or(0.0)
    }
}

/// What the sensor sees of `terrain` on a 3 cm grid: points whose line of sight is clear.
fn scan(terrain: &dyn Fn(f32, f32) -> f32) -> Vec<[f32; 3]> {
    let mut v = Vec::new();
    let step = 0.03;
    let mut x = 0.5 + step / 2.0;
    while x < 4.5 {
        let mut y = -2.5 + step / 2.0;
        while y < 2.5 {
            let z = terrain(x, y);
            let d = [x - SENSOR[0], y - SENSOR[1], z - SENSOR[2]];
            let len = (d[0] * d[0] + d[1] * d[1]).sqrt();
            let n = (len / 0.01) as usize;
            let clear = (1..n).all(|i| {
                let f = i as f32 / n as f32;
                let (px, py, pz) = (
                    SENSOR[0] + f * d[0],
                    SENSOR[1] + f * d[1],
                    SENSOR[2] + f * d[2],
                );
                terrain(px, py) <= pz + 0.002
            });
            if clear {
                v.push([x, y, z]);
            }
            y += step;
        }
        x += step;
    }
    v
}

#[test]
fn the_bucket_trajectory_fills_the_pit_the_pile_hides() {
    let machine = MachineConfig::thesis_default().expect("machine");
    let kin = Kinematics::new(&machine).expect("kinematics");
    let foot_h = machine.geometry.boom_foot_height_m;
    let p = path();
    let st = states(&kin, foot_h, &p);
    let tips: Vec<[f32; 3]> = st
        .iter()
        .map(|m| {
            let q = kin.angles_from_strokes(m.stroke_m).expect("strokes");
            kin.machine_points(&q, m.swing_rad)[3]
        })
        .collect();
    // the strokes follow the path (within the joint limits; the truth below uses the tips)
    for (t, q) in tips.iter().zip(&p) {
        assert!(
            (t[0] - q.1).abs() < 0.01 && (t[2] - q.2).abs() < 0.01,
            "tip {t:?} for {q:?}"
        );
    }
    let cut = Cut::of(&tips);
    let before = |x: f32, y: f32| pile(x, y);
    let after = |x: f32, y: f32| pile(x, y) + cut.at(x, y);
    let spec = GridSpec::covering(0.5, -2.5, 4.5, 2.5, 0.05).expect("spec");
    let (mut g_before, mut g_after) = (ElevationGrid::new(spec), ElevationGrid::new(spec));
    g_before.insert(&scan(&before));
    g_after.insert(&scan(&after));
    let vis = visibility(&g_after, SENSOR);
    let mut sweep = BucketSweep::new(spec, kin, WIDTH_M);
    for m in &st {
        sweep.push(m).expect("state");
    }
    let (map, rep) = merge(&g_after, &g_before, &vis, &sweep, 0.03);
    // the occluded dug cells: how many were filled, how close to the truth
    let (mut dug_hidden, mut filled, mut worst) = (0usize, 0usize, 0.0f32);
    for (k, c) in map.iter().enumerate() {
        let x = spec.origin_m[0] + ((k % spec.cols) as f32 + 0.5) * spec.cell_m;
        let y = spec.origin_m[1] + ((k / spec.cols) as f32 + 0.5) * spec.cell_m;
        let truth = after(x, y);
        if c.visibility == Visibility::Occluded && cut.at(x, y) < -0.02 {
            dug_hidden += 1;
            if c.source == Source::Proprioceptive {
                filled += 1;
                worst = worst.max((c.height_m - truth).abs());
            }
        }
    }
    println!(
        "{rep:?}; dug and hidden {dug_hidden}, filled {filled}, worst height error {worst:.3} m"
    );
    assert!(
        dug_hidden > 60,
        "the pile must hide most of the pit: {dug_hidden} ({rep:?})"
    );
    assert!(
        filled as f64 >= 0.9 * dug_hidden as f64,
        "{filled} of {dug_hidden}: {rep:?}"
    );
    assert!(worst <= 0.05, "worst height error {worst} m");
    // the bucket in the air over the pile's shadow is not ground
    assert!(rep.in_air_cells > 0, "{rep:?}");
    assert!(map
        .iter()
        .all(|c| c.source != Source::Proprioceptive || c.height_m < 0.0));
}

#[test]
fn occlusion_cli_writes_the_merged_map_and_names_bad_logs() {
    let machine = MachineConfig::thesis_default().expect("machine");
    let kin = Kinematics::new(&machine).expect("kinematics");
    let foot_h = machine.geometry.boom_foot_height_m;
    let st = states(&kin, foot_h, &path());
    let tips: Vec<[f32; 3]> = st
        .iter()
        .map(|m| {
            let q = kin.angles_from_strokes(m.stroke_m).expect("strokes");
            kin.machine_points(&q, m.swing_rad)[3]
        })
        .collect();
    let dir = std::env::temp_dir().join(format!("exc-mapping-occ-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let write = |name: &str, pts: &[[f32; 3]]| {
        let p = dir.join(name);
        let fp: Vec<[f32; 4]> = pts.iter().map(|q| [q[0], q[1], q[2], 0.0]).collect();
        let mut f = std::fs::File::create(&p).expect("create");
        cloud_io::pcd::write_pcd(&mut f, &fp).expect("write");
        p
    };
    let cut = Cut::of(&tips);
    let g = write("after.pcd", &scan(&|x, y| pile(x, y) + cut.at(x, y)));
    let r = write("before.pcd", &scan(&pile));
    let mut csv = String::from("t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad\n");
    for m in &st {
        csv.push_str(&format!(
            "{},{},{},{},{}\n",
            m.header.time_of_validity_ns as f64 * 1e-9,
            m.stroke_m[0],
            m.stroke_m[1],
            m.stroke_m[2],
            m.swing_rad
        ));
    }
    let log = dir.join("machine.csv");
    std::fs::write(&log, &csv).expect("write");
    let out = dir.join("map.ply");
    let run = |log: &std::path::Path| {
        std::process::Command::new(env!("CARGO_BIN_EXE_mapping"))
            .args(["occlusion", "--ground"])
            .arg(&g)
            .arg("--reference")
            .arg(&r)
            .arg("--machine")
            .arg(log)
            .arg("--out")
            .arg(&out)
            .args(["--sensor", "0.3,0,0.7"])
            .output()
            .expect("run")
    };
    let o = run(&log);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert!(j["filled_cells"].as_u64().expect("filled") > 100, "{j}");
    let ply = std::fs::read(&out).expect("ply");
    let pts = cloud_io::ply::read_ply(&ply)
        .expect("a readable PLY")
        .points;
    assert!(pts.len() > 1_000, "{}", pts.len());
    let bad = dir.join("bad.csv");
    std::fs::write(
        &bad,
        "t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad\n0,0.1,0.1,x,0\n",
    )
    .expect("w");
    let o = run(&bad);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("bad.csv") && e.contains("line 2"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
