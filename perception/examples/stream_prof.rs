//! Profiling aid (not a benchmark): the streaming or the batch detector over the shipped
//! capture N times (`stream_prof packet|36|rev|batch [N]`), for `perf record` or
//! `valgrind --tool=callgrind` (instruction counts, repeatable on this VM).
use ipc_schema::msg::Detection;
use perception::detect::{DetectConfig, Detector};
use perception::stream::{Emit, StreamDetector};
use vlp16::source::{self, Assembler, PacketPoints};
const CAPTURE: &[u8] = include_bytes!("../tests/data/VLP_16_Single.pcap");
fn main() {
    let mode = std::env::args().nth(1).unwrap_or_else(|| "packet".into());
    let n: usize = std::env::args()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or(200);
    let mut packets = Vec::new();
    source::replay(CAPTURE, source::DATA_PORT, |p| packets.push(p.payload)).expect("capture");
    let decoded: Vec<_> = packets
        .iter()
        .map(|p| PacketPoints::decode(p).expect("decode"))
        .collect();
    let cfg = DetectConfig {
        mount: machine_model::config::LidarMount {
            position_m: [0.0, 0.0, 0.0],
            ..Default::default()
        },
        min_range_m: std::env::var("MIN_RANGE")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(0.3),
        ..DetectConfig::default()
    };
    if mode == "batch" {
        let mut revs: Vec<Vec<[f32; 3]>> = Vec::new();
        let mut asm = Assembler::new();
        for p in &packets {
            let _ = asm.push(p, 0, |r| {
                if r.complete {
                    revs.push(
                        r.points
                            .iter()
                            .map(|q| [q.p.x_m, q.p.y_m, q.p.z_m])
                            .collect(),
                    )
                }
            });
        }
        let mut det = Detector::new(cfg);
        let mut out = [Detection::default(); 64];
        let mut boxes = 0;
        for _ in 0..n {
            for r in &revs {
                boxes += det.detect(r.iter().copied(), &mut out).0;
            }
        }
        println!("batch: {boxes} boxes over {} revolutions", n * revs.len());
        return;
    }
    let emit = match mode.as_str() {
        "rev" => Emit::Revolution,
        "36" => Emit::EveryDeg(36.0),
        _ => Emit::Packet,
    };
    let mut det = StreamDetector::new(cfg, emit);
    let mut rx = 1_000_000_000u64;
    let mut boxes = 0usize;
    for _ in 0..n {
        for (pts, info) in &decoded {
            rx += 1_327_104;
            if let Some(e) = det.push(pts, *info, rx) {
                boxes += e.boxes.len();
            }
        }
    }
    println!("{mode}: {boxes} boxes; {:?}", det.stats);
}
