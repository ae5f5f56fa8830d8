//! After warm-up the hot path (decode, assemble, detect; the streaming detector per packet)
//! allocates nothing per revolution: all buffers are reused. A counting allocator watches the
//! last pass over the capture.
use ipc_schema::msg::Detection;
use perception::detect::{DetectConfig, Detector};
use perception::stream::{Emit, StreamDetector};
use vlp16::source::{self, Assembler, PacketPoints};

// counted on the thread that runs the hot path only (see alloc_count)
#[global_allocator]
static A: alloc_count::Counting = alloc_count::Counting;

const CAPTURE: &[u8] = include_bytes!("data/VLP_16_Single.pcap");

#[test]
fn second_pass_over_the_capture_allocates_nothing() {
    let mut packets = Vec::new();
    source::replay(CAPTURE, source::DATA_PORT, |p| packets.push(p.payload)).expect("capture");
    let cfg = DetectConfig {
        mount: machine_model::config::LidarMount {
            position_m: [0.0, 0.0, 0.0],
            ..Default::default()
        },
        min_range_m: 0.3,
        ..DetectConfig::default()
    };
    let mut det = Detector::new(cfg);
    let mut stream = StreamDetector::new(cfg, Emit::Packet);
    let mut asm = Assembler::new();
    let mut out = [Detection::default(); 64];
    let (mut revolutions, mut boxes, mut rx) = (0, 0, 1_000_000_000u64);
    for pass in 0..3 {
        alloc_count::watch_this_thread(pass == 2);
        for p in &packets {
            let _ = asm.push(p, 0, |r| {
                det.detect(
                    r.points.iter().map(|q| [q.p.x_m, q.p.y_m, q.p.z_m]),
                    &mut out,
                );
                revolutions += 1;
            });
            rx += 1_327_104;
            if let Ok((pts, info)) = PacketPoints::decode(p) {
                if let Some(e) = stream.push(&pts, info, rx) {
                    boxes += e.boxes.len();
                }
            }
        }
        alloc_count::watch_this_thread(false);
    }
    assert!(revolutions >= 30);
    assert!(boxes > 30, "{boxes} streamed boxes");
    assert_eq!(
        alloc_count::allocations(),
        0,
        "allocations in the second pass"
    );
}
