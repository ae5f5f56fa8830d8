//! After start-up the core never touches the heap: a counting global allocator watches
//! 10,000 cycles at full load (64 detections per frame in one crowded cluster, so the JPDA
//! budget and its fallback run, 64 tracks, machine state every cycle) and must count zero.
use ipc_schema::config::MachineConfig;
use ipc_schema::msg::{Detection, DetectionList, MachineState, DETECTION_CAPACITY};
use safety_core::kinematics::{JointAngles, Kinematics};
use safety_core::{CoreConfig, SafetyCore};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// Set on the thread that drives the core, and only there: the test harness's main
    /// thread waits for the test on a channel and allocates its wait context whenever it
    /// first blocks, which under load can fall inside the watched cycles (it did: beside
    /// three busy loops 28 of 40 runs counted 4 allocations that were not the core's). The
    /// core is a `no_std` library: it cannot start a thread, so its allocations are all on
    /// this one.
    static WATCHED: Cell<bool> = const { Cell::new(false) };
}

fn watched() -> bool {
    WATCHED.try_with(Cell::get).unwrap_or(false)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if watched() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if watched() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn ten_thousand_full_load_cycles_allocate_nothing() {
    let k = Kinematics::new(&MachineConfig::thesis_default().expect("cfg")).expect("kin");
    // Start-up: the only allocations allowed (the core lives in a Box, built once).
    let mut core = Box::new(SafetyCore::new(CoreConfig::default(), k));
    let q = JointAngles {
        boom_rad: 0.3,
        arm_rad: -1.6,
        bucket_rad: -1.2,
    };
    let strokes = k.strokes_from_angles(&q);
    let mut dets: Box<DetectionList> = bytemuck::allocation::zeroed_box();
    let mut status: Box<ipc_schema::msg::SafetyStatus> = bytemuck::allocation::zeroed_box();
    let mut machine = MachineState {
        stroke_m: strokes,
        swing_rate_rad_s: 0.3,
        ..Default::default()
    };
    WATCHED.with(|w| w.set(true));
    let mut braked = 0u32;
    let mut most_tracks = 0usize;
    for i in 0..10_000u64 {
        let t = i * 10_000_000;
        machine.header.time_of_validity_ns = t;
        machine.swing_rad = (0.3 * t as f32 * 1e-9) % std::f32::consts::TAU;
        let _ = core.on_machine_state(&machine);
        if i % 10 == 0 {
            dets.header.time_of_validity_ns = t;
            dets.count = DETECTION_CAPACITY as u32;
            for (j, b) in dets.boxes.iter_mut().enumerate() {
                // 64 objects 0.3 m apart around 2.5 m: one crowded cluster
                let a = j as f32 * 0.12;
                *b = Detection {
                    x_m: 2.5 * a.cos(),
                    y_m: 2.5 * a.sin(),
                    z_m: 0.9,
                    l_m: 0.5,
                    w_m: 0.5,
                    h_m: 1.8,
                    point_count: 30,
                    yaw_rad: 0.0,
                    time_of_validity_ns: t,
                };
            }
            let _ = core.on_detections(&dets);
        }
        let d = core.step(t);
        core.fill_status(&d, &mut status);
        braked += u32::from(d.brake);
        most_tracks = most_tracks.max(core.tracker().tracks().len());
    }
    WATCHED.with(|w| w.set(false));
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst),
        0,
        "heap allocations after start-up"
    );
    // boxes 0.3 m apart are more than JPDA resolves: tracks confirm, blur and are replaced;
    // the cycles ran with up to this many
    assert!(
        most_tracks >= 32,
        "crowded scene reached: at most {most_tracks} tracks"
    );
    assert!(braked > 0, "a crowded swing path brakes");
}
