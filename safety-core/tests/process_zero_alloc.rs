//! The real process loop (`safety_core::shell::Shell::cycle`: iceoryx2 detections in, CAN
//! machine state in, core step, brake + heartbeat frames out, safety status and heartbeat
//! published), 10,000 cycles at full load (64 detections every 10th cycle, a machine-state
//! cycle every cycle), with the process's own global allocator (`src/pool_alloc.rs`).
//!
//! iceoryx2 0.10 allocates one 48-byte reference-counted handle per loaned sample
//! (`ChunkMutSharedState::new`), freed at send; the process serves those from its static pool
//! after start-up. The test proves: zero system-heap allocations after start-up, exactly one
//! pool block per iceoryx2 loan (nothing of the stack's own code allocates), and a small,
//! constant peak of blocks in use. The library step alone is proven allocation-free (no pool at
//! all) in `zero_alloc.rs`.
//!
//! It runs without the test harness (`harness = false` in Cargo.toml): the harness's main
//! thread allocates its channel wait context when it first blocks, and with one global pool
//! that allocation could land inside a measured cycle under load. Here the process has the one
//! thread the shell runs on, as the real process does; a failed check panics and the exit code
//! tells cargo.
use ipc_schema::bus::shm::ShmCanBus;
use ipc_schema::bus::{BusChoice, CanBus};
use ipc_schema::convert::{encode_machine_cycle, MachineCycle};
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::{Detection, DETECTION_CAPACITY};
use ipc_schema::transport::{self, Ipc};
use machine_model::config::MachineConfig;
use machine_model::kinematics::{JointAngles, Kinematics};
use safety_core::shell::Shell;
use safety_core::CoreConfig;
use std::sync::atomic::{AtomicU64, Ordering};

#[path = "../src/pool_alloc.rs"]
#[allow(dead_code)]
mod pool_alloc;

#[global_allocator]
static POOL: pool_alloc::PoolAlloc = pool_alloc::PoolAlloc::new();

/// Simulated time: the test advances it 10 ms per cycle (the shell takes its clock as an
/// argument, so the loop runs as fast as the machine allows with realistic time stamps).
static SIM_NS: AtomicU64 = AtomicU64::new(1_000_000_000);
fn sim_clock() -> u64 {
    SIM_NS.load(Ordering::SeqCst)
}

fn main() {
    ten_thousand_process_cycles_never_touch_the_system_heap();
    println!("process_zero_alloc: 10,000 full-load cycles, no system-heap allocation: ok");
}

fn ten_thousand_process_cycles_never_touch_the_system_heap() {
    let _ = env_logger::builder().is_test(true).try_init();
    let ns = format!("za{}", std::process::id());
    let machine = MachineConfig::thesis_default().expect("cfg");
    let kin = Kinematics::new(&machine).expect("kin");
    let ipc = Ipc::open("safety-core", &ns).expect("node");
    let (mut shell, detections) = Shell::open(
        &ipc,
        &BusChoice::Shm("vcan0".into()),
        machine,
        CoreConfig::default(),
        sim_clock,
    )
    .expect("shell");
    // the other side: perception and the ECU
    let peer = Ipc::open("peer", &ns).expect("node");
    let mut det_pub = transport::detections(&peer)
        .unwrap()
        .publisher(SourceId::Perception)
        .unwrap();
    let mut ecu = ShmCanBus::open("vcan0", &ns).expect("ecu bus");
    let q = JointAngles {
        boom_rad: 0.3,
        arm_rad: -1.6,
        bucket_rad: -1.2,
    };
    let cyc = MachineCycle {
        stroke_m: kin.strokes_from_angles(&q),
        swing_rad: 0.0,
        ..Default::default()
    };
    // the process locks its memory; so does this test when permitted: then no page fault on
    // this thread from the warm-up to the end (the cycles and the inputs this test makes for
    // them), counted from /proc before and after
    let locked = rustix::mm::mlockall(
        rustix::mm::MlockAllFlags::CURRENT | rustix::mm::MlockAllFlags::FUTURE,
    )
    .is_ok();
    let mut faults_at_warm_up = None;
    let mut faults_in_cycles = (0u64, 0u64);
    let mut loans_total = 0u64;
    let mut served_at_start = 0u64;
    let mut brakes = 0u64;
    let mut most_tracks = 0usize;
    for i in 0..10_200u64 {
        // inputs (not counted)
        for f in &encode_machine_cycle(
            &machine,
            (i % 16) as u8,
            &MachineCycle {
                swing_rad: (i as f32 * 0.003) % 6.2,
                ..cyc
            },
        ) {
            ecu.send(f).expect("ecu send");
        }
        SIM_NS.fetch_add(10_000_000, Ordering::SeqCst);
        if i % 10 == 0 {
            let now = sim_clock();
            det_pub
                .publish(now, now, |d| {
                    d.count = DETECTION_CAPACITY as u32;
                    for (j, b) in d.boxes.iter_mut().enumerate() {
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
                            time_of_validity_ns: now,
                        };
                    }
                })
                .expect("publish detections");
        }
        // after a warm-up of 200 cycles, start-up is over: the pool takes small allocations
        if i == 200 {
            faults_at_warm_up = safety_core::shell::realtime::thread_page_faults();
            POOL.activate();
        }
        let before = POOL.served();
        let d = shell.cycle(&detections);
        if i >= 200 {
            let loans = u64::from(shell.ipc_loans_last_cycle());
            assert!(loans <= 4, "cycle {i}: {loans} loans");
            assert_eq!(
                POOL.served() - before,
                loans,
                "cycle {i}: allocations other than iceoryx2's loan handles"
            );
            loans_total += loans;
        } else {
            served_at_start = POOL.served();
        }
        brakes += u64::from(d.brake);
        most_tracks = most_tracks.max(shell.core().tracker().tracks().len());
        while ecu
            .receive(std::time::Duration::ZERO)
            .expect("ecu rx")
            .is_some()
        {}
    }
    POOL.deactivate();
    if let (Some((a0, b0)), Some((a1, b1))) = (
        faults_at_warm_up,
        safety_core::shell::realtime::thread_page_faults(),
    ) {
        faults_in_cycles = (a1 - a0, b1 - b0);
    }
    println!(
        "process_zero_alloc: page faults on the cycles' thread after the warm-up: {} minor, {} major over 10,000 cycles (memory locked: {locked})",
        faults_in_cycles.0, faults_in_cycles.1
    );
    if locked {
        assert_eq!(faults_in_cycles, (0, 0), "page faults with memory locked");
    }
    assert_eq!(served_at_start, 0, "pool inactive during start-up");
    assert_eq!(
        POOL.system_allocations_while_active(),
        0,
        "system-heap allocations after start-up"
    );
    assert!(
        POOL.peak_blocks() <= 8,
        "peak pool blocks {}",
        POOL.peak_blocks()
    );
    assert!(
        loans_total >= 30_000,
        "status + 2 CAN frames (shm bus) every cycle: {loans_total}"
    );
    // the 64 boxes 0.3 m apart (closer than the clustering's 0.4 m: a stress case, not a
    // scene) are more than JPDA resolves: tracks are confirmed, blur and are replaced in a
    // cycle of about a second; the cycles ran with up to this many
    assert!(most_tracks >= 32, "full load: at most {most_tracks} tracks");
    assert!(brakes > 0);
}
