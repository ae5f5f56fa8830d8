//! After warm-up the hot path (decode, assemble, detect; the streaming detector per packet)
//! allocates nothing per revolution: all buffers are reused. A counting allocator watches the
//! last pass over the capture.
use ipc_schema::msg::Detection;
use perception::detect::{DetectConfig, Detector};
use perception::stream::{Emit, StreamDetector};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use vlp16::source::{self, Assembler, PacketPoints};

struct Counting;
static N: AtomicU64 = AtomicU64::new(0);
thread_local! {
    /// Set on the thread that runs the hot path, and only there: the test harness's main
    /// thread allocates its channel wait context whenever it first blocks, which under load
    /// can fall inside the watched pass (the same counter in safety-core's `zero_alloc` test
    /// failed 28 of 40 runs beside three busy loops). Decode, assembly and detection run on
    /// the calling thread.
    static ON: Cell<bool> = const { Cell::new(false) };
}
fn on() -> bool {
    ON.try_with(Cell::get).unwrap_or(false)
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if on() {
            N.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if on() {
            N.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}
#[global_allocator]
static A: Counting = Counting;

const CAPTURE: &[u8] = include_bytes!("data/VLP_16_Single.pcap");

#[test]
fn second_pass_over_the_capture_allocates_nothing() {
    let mut packets = Vec::new();
    source::replay(CAPTURE, source::DATA_PORT, |p| packets.push(p.payload)).expect("capture");
    let cfg = DetectConfig {
        mount: ipc_schema::config::LidarMount {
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
        ON.with(|o| o.set(pass == 2));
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
        ON.with(|o| o.set(false));
    }
    assert!(revolutions >= 30);
    assert!(boxes > 30, "{boxes} streamed boxes");
    assert_eq!(
        N.load(Ordering::SeqCst),
        0,
        "allocations in the second pass"
    );
}
