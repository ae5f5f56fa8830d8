//! The real process loop (`safety_core::shell::Shell::cycle`: iceoryx2 detections in, CAN
//! machine state in, core step, brake + heartbeat frames out, safety status and heartbeat
//! published) under a counting global allocator, 10,000 cycles at full load (64 detections every
//! 10th cycle, a machine-state cycle every cycle).
//!
//! Known limitation: iceoryx2 0.10 allocates one 48-byte reference-counted handle per loaned
//! sample (`ChunkMutSharedState::new`), freed at send. So the test pins every cycle's
//! allocations to exactly the number of iceoryx2 loans the shell made — nothing of the stack's
//! own (E2E checks, decoding, tracking, JPDA, kinematics, indices, CAN codec) allocates, and
//! nothing grows with load. The library step alone is proven allocation-free in `zero_alloc.rs`.
use ipc_schema::bus::shm::ShmCanBus;
use ipc_schema::bus::{BusChoice, CanBus};
use ipc_schema::config::MachineConfig;
use ipc_schema::convert::{encode_machine_cycle, MachineCycle};
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::{Detection, DETECTION_CAPACITY};
use ipc_schema::transport::{self, Ipc};
use safety_core::kinematics::{JointAngles, Kinematics};
use safety_core::shell::Shell;
use safety_core::CoreConfig;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Simulated time: the test advances it 10 ms per cycle (the shell takes its clock as an
/// argument, so the loop runs as fast as the machine allows with realistic time stamps).
static SIM_NS: AtomicU64 = AtomicU64::new(1_000_000_000);
fn sim_clock() -> u64 {
    SIM_NS.load(Ordering::SeqCst)
}

#[test]
fn ten_thousand_process_cycles_allocate_only_iceoryx2_loan_handles() {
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
    let mut allocs_beyond_loans = 0u64;
    let mut loans_total = 0u64;
    let mut brakes = 0u64;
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
                        };
                    }
                })
                .expect("publish detections");
        }
        // the process cycle (counted after a warm-up of 200 cycles)
        let warm = i >= 200;
        ALLOCS.store(0, Ordering::SeqCst);
        COUNTING.store(warm, Ordering::SeqCst);
        let d = shell.cycle(&detections);
        COUNTING.store(false, Ordering::SeqCst);
        if warm {
            let loans = u64::from(shell.ipc_loans_last_cycle());
            assert!(loans <= 4, "cycle {i}: {loans} loans");
            loans_total += loans;
            allocs_beyond_loans += ALLOCS.load(Ordering::SeqCst).abs_diff(loans);
        }
        brakes += u64::from(d.brake);
        while ecu
            .receive(std::time::Duration::ZERO)
            .expect("ecu rx")
            .is_some()
        {}
    }
    assert_eq!(
        allocs_beyond_loans, 0,
        "heap allocations other than iceoryx2's per-loan handle in 10,000 process cycles"
    );
    assert!(
        loans_total >= 30_000,
        "status + 2 CAN frames (shm bus) every cycle: {loans_total}"
    );
    assert!(
        shell.core().tracker().tracks().len() >= 32,
        "full load: {} tracks",
        shell.core().tracker().tracks().len()
    );
    assert!(brakes > 0);
}
