//! Per-revolution cost of the perception pipeline on the shipped capture (the batch detector on
//! whole revolutions, and the streaming detector fed packet by packet as the process runs it),
//! one thread, against
//! Patchwork++ ground segmentation alone on the same revolutions (its Python package
//! `pypatchworkpp`, run by `patchwork_bench.py` in the same bench run), with the ratio.
//! Figures are printed, not asserted. `cargo bench -p perception --bench pipeline`
//! (`REPEATS=N` repeats the 11 revolutions; default 50).
use ipc_schema::msg::Detection;
use perception::detect::{DetectConfig, DetectStats, Detector, GroundModel};
use std::time::Instant;
use vlp16::source::{self, Assembler};

const CAPTURE: &[u8] = include_bytes!("../tests/data/VLP_16_Single.pcap");

fn q(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 - 1.0) * p) as usize]
}

fn line(name: &str, v: &mut [f64]) -> f64 {
    let med = q(v, 0.5);
    println!(
        "{name:<22} median {:>8.3} ms  p99 {:>8.3} ms  max {:>8.3} ms  (n={})",
        med,
        q(v, 0.99),
        q(v, 1.0),
        v.len()
    );
    med
}

fn main() {
    let repeats: usize = std::env::var("REPEATS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50);
    // the packets of each full revolution
    let mut packets = Vec::new();
    source::replay(CAPTURE, source::DATA_PORT, |p| packets.push(p.payload)).expect("capture");
    let mut revs: Vec<Vec<[f32; 4]>> = Vec::new();
    let mut asm = Assembler::new();
    for p in &packets {
        let _ = asm.push(p, 0, |r| {
            if r.complete {
                revs.push(
                    r.points
                        .iter()
                        .map(|q| [q.p.x_m, q.p.y_m, q.p.z_m, f32::from(q.p.intensity)])
                        .collect(),
                );
            }
        });
    }
    println!(
        "perception pipeline on {} full revolutions of VLP_16_Single.pcap x {repeats}",
        revs.len()
    );
    let per_rev = packets.len() / revs.len().max(1);
    let mut t_dec = vec![];
    for _ in 0..repeats {
        // decode: one revolution's worth of packets through the assembler
        let mut a = Assembler::new();
        for chunk in packets.chunks(per_rev) {
            let t0 = Instant::now();
            for p in chunk {
                let _ = a.push(p, 0, |r| {
                    std::hint::black_box(r.points.len());
                });
            }
            t_dec.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let dec = line("decode (per revolution)", &mut t_dec);
    let mut total = 0.0;
    for model in [GroundModel::Zones, GroundModel::Plane] {
        println!("-- ground model {model:?}");
        let cfg = DetectConfig {
            mount: machine_model::config::LidarMount {
                position_m: [0.0, 0.0, 0.0],
                ..Default::default()
            },
            min_range_m: 0.3,
            ground: model,
            ..DetectConfig::default()
        };
        let mut det = Detector::new(cfg);
        let mut out = [Detection::default(); 64];
        let (mut t_load, mut t_ground, mut t_cluster, mut t_total) =
            (vec![], vec![], vec![], vec![]);
        for _ in 0..repeats {
            for r in &revs {
                let mut st = DetectStats::default();
                let t0 = Instant::now();
                det.load(r.iter().map(|p| [p[0], p[1], p[2]]), &mut st);
                let t1 = Instant::now();
                det.remove_ground(&mut st);
                let t2 = Instant::now();
                std::hint::black_box(det.cluster(&mut out, &mut st));
                let t3 = Instant::now();
                t_load.push((t1 - t0).as_secs_f64() * 1e3);
                t_ground.push((t2 - t1).as_secs_f64() * 1e3);
                t_cluster.push((t3 - t2).as_secs_f64() * 1e3);
                t_total.push((t3 - t0).as_secs_f64() * 1e3);
            }
        }
        line("transform + ROI", &mut t_load);
        line("ground", &mut t_ground);
        line("clustering + boxes", &mut t_cluster);
        let det_med = line("detect total", &mut t_total);
        let t = dec + det_med;
        println!("pipeline total (median decode + median detect): {t:.3} ms per revolution");
        if model == GroundModel::Zones {
            total = t; // the default model is the one compared with Patchwork++
        }
    }

    // the live path: the streaming detector, per packet; what it costs per revolution in
    // each emission mode, and the longest single packet (the latency it adds)
    let mut stream_per_rev = 0.0;
    {
        use perception::stream::{Emit, StreamDetector};
        use vlp16::source::PacketPoints;
        let cfg = DetectConfig {
            mount: machine_model::config::LidarMount {
                position_m: [0.0, 0.0, 0.0],
                ..Default::default()
            },
            min_range_m: 0.3,
            ..DetectConfig::default()
        };
        let decoded: Vec<_> = packets
            .iter()
            .map(|p| PacketPoints::decode(p).expect("decode"))
            .collect();
        for (name, emit) in [
            ("per packet", Emit::Packet),
            ("per 36°", Emit::EveryDeg(36.0)),
            ("per revolution", Emit::Revolution),
        ] {
            let mut det = StreamDetector::new(cfg, emit);
            let (mut t_packet, mut per_rev) = (vec![], vec![]);
            let mut rx = 1_000_000_000u64;
            for pass in 0..repeats {
                let t0 = Instant::now();
                for (pts, info) in &decoded {
                    rx += 1_327_104;
                    let t = Instant::now();
                    std::hint::black_box(det.push(pts, *info, rx).map(|e| e.boxes.len()));
                    if pass > 0 {
                        t_packet.push(t.elapsed().as_secs_f64() * 1e3);
                    }
                }
                if pass > 0 {
                    // the capture turns 11.4 revolutions
                    per_rev.push(t0.elapsed().as_secs_f64() * 1e3 / (decoded.len() as f64 / 75.4));
                }
            }
            println!("-- streaming, emission {name}");
            let med = line("  detect per revolution", &mut per_rev);
            line("  detect per packet", &mut t_packet);
            if emit == Emit::Packet {
                stream_per_rev = med;
            }
        }
        println!(
            "streaming pipeline (median decode + median per-packet detection per revolution): {:.3} ms per revolution",
            dec + stream_per_rev
        );
    }

    // Patchwork++ on the same revolutions
    let dir = std::env::temp_dir().join(format!("exc-pw-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    for (k, r) in revs.iter().enumerate() {
        let bytes: Vec<u8> = r
            .iter()
            .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
            .collect();
        std::fs::write(dir.join(format!("rev_{k:03}.bin")), bytes).expect("write");
    }
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/patchwork_bench.py");
    match std::process::Command::new(&python)
        .arg(script)
        .arg(&dir)
        .arg(repeats.to_string())
        .output()
    {
        Ok(o) if o.status.success() => {
            let s = String::from_utf8_lossy(&o.stdout);
            let f: Vec<f64> = s
                .split_whitespace()
                .skip(1)
                .filter_map(|x| x.parse().ok())
                .collect();
            if let [med, p99, max, n] = f[..] {
                println!(
                    "{:<22} median {med:>8.3} ms  p99 {p99:>8.3} ms  max {max:>8.3} ms  (n={n})",
                    "Patchwork++ ground"
                );
                println!(
                    "ratio: our whole pipeline (zones) / Patchwork++ ground alone = {:.2} (target <= 1)",
                    total / med
                );
                println!(
                    "ratio: the streaming pipeline per packet / Patchwork++ ground alone = {:.2} (target <= 1)",
                    (dec + stream_per_rev) / med
                );
            }
        }
        Ok(o) => println!(
            "Patchwork++ not measured: {}(pip install pypatchworkpp numpy)",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        ),
        Err(e) => println!("Patchwork++ not measured: cannot run {python}: {e}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
    if let Ok(status) = std::fs::read_to_string("/proc/self/status") {
        if let Some(l) = status.lines().find(|l| l.starts_with("VmHWM")) {
            println!(
                "peak RSS of this bench process: {}",
                l.trim_start_matches("VmHWM:").trim()
            );
        }
    }
}
