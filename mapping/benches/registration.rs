//! Registration on real VLP-16 clouds of the shipped capture (~14,000 points beyond 1 m), one
//! thread: our NDT and ICP against small_gicp's GICP and Open3D 0.20's NDT on the same pairs
//! (`registration_peers.py`, run in the same bench), with the time ratio; plus the elevation
//! map update from a 30,000-point cloud. Figures are printed, not asserted.
//!
//! `cargo bench -p mapping --bench registration` (`PYTHON=venv/bin/python` with
//! `pip install small-gicp open3d==0.20.0 numpy`; `REPEATS=N`, default 5; `ONLY=ndt,icp,cpd,
//! peers,grid` runs some parts).
//!
//! Pairs: every full revolution moved by a known transform (10 cm / 1°, and 36 cm / 4°), and
//! consecutive revolutions (no ground truth: the methods' answers are compared).
use mapping::grid::{ElevationGrid, GridSpec};
use mapping::registration::ndt::Neighbourhood;
use mapping::registration::{pose, pose_error, register, transformed, Method, RegisterConfig};
use nalgebra::Matrix4;
use std::time::Instant;
use vlp16::source::{self, Assembler};

const CAPTURE: &[u8] = include_bytes!("../../perception/tests/data/VLP_16_Single.pcap");

fn revolutions() -> Vec<Vec<[f32; 3]>> {
    let mut asm = Assembler::new();
    let mut revs = Vec::new();
    source::replay(CAPTURE, source::DATA_PORT, |pkt| {
        let _ = asm.push(pkt.payload, pkt.capture_ns, |r| {
            if r.complete {
                revs.push(
                    r.points
                        .iter()
                        .map(|p| [p.p.x_m, p.p.y_m, p.p.z_m])
                        .filter(|p| p[0] * p[0] + p[1] * p[1] > 1.0)
                        .collect::<Vec<_>>(),
                );
            }
        });
    })
    .expect("capture");
    revs
}

struct Pair {
    kind: &'static str,
    source: Vec<[f32; 3]>,
    target: Vec<[f32; 3]>,
    truth: Option<Matrix4<f64>>,
}

fn quantile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 - 1.0) * p) as usize]
}

#[derive(Default)]
struct Tally {
    times: Vec<f64>,
    err_m: Vec<f64>,
    err_deg: Vec<f64>,
    converged: usize,
    n: usize,
    /// consecutive pairs: the transform found, for comparing methods
    found: Vec<Matrix4<f64>>,
}

impl Tally {
    fn print(&mut self, name: &str, kind: &str) -> f64 {
        let med = quantile(&mut self.times, 0.5);
        let max = quantile(&mut self.times, 1.0);
        if self.err_m.is_empty() {
            println!(
                "{kind:<14} {name:<18} time median {med:>7.2} ms max {max:>7.2} ms  converged {}/{}",
                self.converged, self.n
            );
        } else {
            println!(
                "{kind:<14} {name:<18} time median {med:>7.2} ms max {max:>7.2} ms  error median {:.4} m {:.3}°, max {:.4} m {:.3}°  converged {}/{}",
                quantile(&mut self.err_m, 0.5),
                quantile(&mut self.err_deg, 0.5),
                quantile(&mut self.err_m, 1.0),
                quantile(&mut self.err_deg, 1.0),
                self.converged,
                self.n
            );
        }
        med
    }
}

fn main() {
    let repeats: usize = std::env::var("REPEATS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let revs = revolutions();
    let small = pose(
        0.10,
        -0.05,
        0.02,
        0.3f64.to_radians(),
        -0.2f64.to_radians(),
        1f64.to_radians(),
    );
    let large = pose(
        0.30,
        -0.20,
        0.05,
        1f64.to_radians(),
        -0.5f64.to_radians(),
        4f64.to_radians(),
    );
    let mut pairs = Vec::new();
    for (kind, t) in [("known 10cm/1°", small), ("known 36cm/4°", large)] {
        for r in &revs {
            pairs.push(Pair {
                kind,
                source: transformed(r, &t.try_inverse().expect("invertible")),
                target: r.clone(),
                truth: Some(t),
            });
        }
    }
    for w in revs.windows(2) {
        pairs.push(Pair {
            kind: "consecutive",
            source: w[1].clone(),
            target: w[0].clone(),
            truth: None,
        });
    }
    let mean_pts = pairs.iter().map(|p| p.source.len()).sum::<usize>() / pairs.len().max(1);
    println!(
        "registration: {} pairs from {} revolutions of VLP_16_Single.pcap (~{mean_pts} points each), x {repeats}, one thread",
        pairs.len(),
        revs.len()
    );
    let kinds = ["known 10cm/1°", "known 36cm/4°", "consecutive"];
    let mut ndt7 = RegisterConfig::default();
    ndt7.ndt.neighbourhood = Neighbourhood::Direct7;
    let mut ndt1 = RegisterConfig::default();
    ndt1.ndt.neighbourhood = Neighbourhood::Direct1;
    let ours: [(&str, Method, RegisterConfig); 5] = [
        ("ours NDT (DIRECT7)", Method::Ndt, ndt7),
        ("ours NDT (DIRECT1)", Method::Ndt, ndt1),
        ("ours ICP p2p", Method::Icp, RegisterConfig::default()),
        (
            "ours ICP p2plane",
            Method::PointToPlane,
            RegisterConfig::default(),
        ),
        ("ours CPD", Method::Cpd, RegisterConfig::default()),
    ];
    // ONLY=ndt,icp,cpd,peers,grid picks parts (default: all)
    let only = std::env::var("ONLY").unwrap_or_default();
    // REASONS=1 prints why each result our verdict refused was refused
    let reasons = std::env::var_os("REASONS").is_some();
    let wanted = |part: &str| only.is_empty() || only.split(',').any(|o| part.contains(o));
    let mut our_ndt_median = std::collections::HashMap::new();
    let mut consecutive: Vec<(String, Vec<Matrix4<f64>>)> = Vec::new();
    for (name, method, cfg) in &ours {
        if !wanted(&name.to_lowercase()) {
            continue;
        }
        for kind in kinds {
            let mut t = Tally::default();
            for p in pairs.iter().filter(|p| p.kind == kind) {
                let mut times = Vec::new();
                let mut last = None;
                for _ in 0..repeats {
                    let t0 = Instant::now();
                    let r = register(&p.source, &p.target, *method, Matrix4::identity(), cfg)
                        .expect("registration");
                    times.push(t0.elapsed().as_secs_f64() * 1e3);
                    last = Some(r);
                }
                let r = last.expect("ran");
                t.times.push(quantile(&mut times, 0.5));
                t.n += 1;
                t.converged += usize::from(r.verdict.is_converged());
                if let (Some(why), true) = (r.verdict.reason(), reasons) {
                    println!("    {name} {kind}: not converged: {why}");
                }
                let m = Matrix4::from_fn(|i, j| r.transform[i][j]);
                match p.truth {
                    Some(truth) => {
                        let (dt, dr) = pose_error(&r.transform, &truth);
                        t.err_m.push(dt);
                        t.err_deg.push(dr.to_degrees());
                    }
                    None => t.found.push(m),
                }
            }
            let med = t.print(name, kind);
            if *method == Method::Ndt && name.contains("DIRECT7") {
                our_ndt_median.insert(kind, med);
            }
            if kind == "consecutive" {
                consecutive.push((name.to_string(), std::mem::take(&mut t.found)));
            }
        }
    }

    // the peers, on the same pairs
    let dir = std::env::temp_dir().join(format!("exc-reg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let mut manifest = String::new();
    for (i, p) in pairs.iter().enumerate() {
        let w = |pts: &[[f32; 3]], which: &str| {
            let b: Vec<u8> = pts
                .iter()
                .flat_map(|q| q.iter().flat_map(|v| v.to_le_bytes()))
                .collect();
            std::fs::write(dir.join(format!("pair_{i}_{which}.bin")), b).expect("write");
        };
        w(&p.source, "src");
        w(&p.target, "tgt");
        manifest.push_str(&format!("{i} {}\n", p.kind.replace(' ', "_")));
    }
    std::fs::write(dir.join("pairs.txt"), manifest).expect("write");
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/registration_peers.py");
    let peers = if wanted("peers") {
        std::process::Command::new(&python)
            .arg(script)
            .arg(&dir)
            .arg(repeats.to_string())
            .output()
    } else {
        Err(std::io::Error::other("not asked for (ONLY)"))
    };
    match peers {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            let mut by: std::collections::BTreeMap<(String, &str), Tally> = Default::default();
            let mut peer_consecutive: std::collections::BTreeMap<String, Vec<Matrix4<f64>>> =
                Default::default();
            for l in text.lines() {
                let f: Vec<&str> = l.split_whitespace().collect();
                if f.len() != 21 || f[0] != "peer" {
                    continue;
                }
                let (Ok(i), Ok(ms), Ok(ok)) =
                    (f[1].parse::<usize>(), f[3].parse::<f64>(), f[4].parse::<u8>())
                else {
                    continue;
                };
                let v: Vec<f64> = f[5..].iter().filter_map(|x| x.parse().ok()).collect();
                let Some(p) = pairs.get(i) else { continue };
                if v.len() != 16 {
                    continue;
                }
                let mut a = [[0.0; 4]; 4];
                for (k, x) in v.iter().enumerate() {
                    a[k / 4][k % 4] = *x;
                }
                let t = by.entry((f[2].to_string(), p.kind)).or_default();
                t.times.push(ms);
                t.n += 1;
                t.converged += usize::from(ok == 1);
                match p.truth {
                    Some(truth) => {
                        let (dt, dr) = pose_error(&a, &truth);
                        t.err_m.push(dt);
                        t.err_deg.push(dr.to_degrees());
                    }
                    None => peer_consecutive
                        .entry(f[2].to_string())
                        .or_default()
                        .push(Matrix4::from_fn(|r, c| a[r][c])),
                }
            }
            for kind in kinds {
                for ((name, k), t) in by.iter_mut() {
                    if *k != kind {
                        continue;
                    }
                    let med = t.print(name, kind);
                    if let Some(ours) = our_ndt_median.get(kind) {
                        println!(
                            "{:<14} ratio: ours NDT (DIRECT7) / {name} = {:.2} (target <= 1 against small_gicp GICP)",
                            "",
                            ours / med
                        );
                    }
                }
            }
            consecutive.extend(peer_consecutive);
        }
        Ok(o) => println!(
            "peers not measured: {} (pip install small-gicp open3d==0.20.0 numpy; PYTHON=that python)",
            String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or("")
        ),
        Err(e) => println!("peers not measured: cannot run {python}: {e}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
    // consecutive revolutions: how far apart the methods' answers are (no ground truth)
    if let Some((ref_name, reference)) = consecutive.first().cloned() {
        for (name, found) in &consecutive {
            let (mut dm, mut dd): (Vec<f64>, Vec<f64>) = reference
                .iter()
                .zip(found)
                .map(|(a, b)| {
                    let arr = [0, 1, 2, 3].map(|i| [0, 1, 2, 3].map(|j| a[(i, j)]));
                    let (t, r) = pose_error(&arr, b);
                    (t, r.to_degrees())
                })
                .unzip();
            let moved: Vec<f64> = found
                .iter()
                .map(|m| (m[(0, 3)].powi(2) + m[(1, 3)].powi(2) + m[(2, 3)].powi(2)).sqrt())
                .collect();
            println!(
                "consecutive    {name:<18} vs {ref_name}: median {:.4} m {:.3}°, max {:.4} m {:.3}°; its translations {:.4}..{:.4} m",
                quantile(&mut dm, 0.5),
                quantile(&mut dd, 0.5),
                quantile(&mut dm, 1.0),
                quantile(&mut dd, 1.0),
                moved.iter().copied().fold(f64::MAX, f64::min),
                moved.iter().copied().fold(0.0, f64::max),
            );
        }
    }

    if !wanted("grid") {
        return;
    }
    // elevation map update from a 30,000-point cloud (a dense stereo frame of the dig area)
    let mut pts = Vec::with_capacity(30_000);
    let mut s = 1u64;
    for _ in 0..30_000 {
        let mut u = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        };
        let (x, y) = (0.5 + 4.0 * u(), -2.5 + 5.0 * u());
        pts.push([x, y, 0.05 * (x * 3.0).sin() + 0.02 * u()]);
    }
    let spec = GridSpec::covering(0.5, -2.5, 4.5, 2.5, 0.05).expect("grid");
    let mut grid = ElevationGrid::new(spec);
    let mut t = Vec::new();
    for _ in 0..200 {
        let t0 = Instant::now();
        grid.insert(std::hint::black_box(&pts));
        t.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    println!(
        "elevation update (30,000 points, 5 cm cells): median {:.3} ms, max {:.3} ms (target <= 5 ms)",
        quantile(&mut t.clone(), 0.5),
        quantile(&mut t, 1.0)
    );
}
