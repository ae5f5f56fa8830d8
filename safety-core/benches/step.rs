//! Step-time benchmark of the safety core (figures printed, not asserted).
//!
//! `cargo bench -p safety-core --bench step` runs:
//! - typical: 4 objects (two far static, two moving near the swing), machine state every
//!   10 ms step, detections every 10th step;
//! - worst case: 64 tracks × 64 detections in one crowded cluster on *every* step (the JPDA
//!   event budget is exceeded and the cheap-JPDA fallback runs);
//! - the worst case once more with cold caches, a hundredth as many steps (1,000 by default):
//!   before each one the loop writes to every cache line of a 64 MiB buffer (eight times this
//!   machine's last-level cache), so the step finds none of its data cached, as after
//!   perception and mapping ran on the machine between two cycles.
//!
//! Each over ≥ 100,000 steps: median, p99, p99.9 and max of one step (`on_machine_state` +
//! `on_detections` when due + `step` + `fill_status`; the inputs are written before the clock
//! starts), against the targets
//! (typical ≤ 10 µs p99.9, worst case ≤ 250 µs max).
//!
//! The loop runs as the process does: `mlockall` and SCHED_FIFO when permitted (printed), with
//! a 1 ms pause after every 4 ms of steps (the process steps once per 10 ms; without pauses a
//! real-time loop is throttled by the kernel). A fixed piece of arithmetic as long as each
//! case's median, timed the same way in the same run, shows what the machine itself adds to
//! any task of that length (timer interrupts, the hypervisor).
//!
//! `FTZ=1` sets the processor's flush-to-zero mode first (the control run for subnormal
//! floats, see `ekf::NEGLIGIBLE`).
//!
//! `cargo bench -p safety-core --bench step -- callgrind` runs a single worst-case step after
//! warm-up inside `worst_case_step`, for `safety-core/benches/callgrind.sh`, which counts its
//! instructions with valgrind (deterministic, unlike wall time on a shared machine).
use ipc_schema::msg::{Detection, DetectionList, MachineState, SafetyStatus, DETECTION_CAPACITY};
use machine_model::config::MachineConfig;
use machine_model::kinematics::{JointAngles, Kinematics};
use safety_core::{CoreConfig, SafetyCore};
use std::hint::black_box;
use std::time::Instant;

struct Scene {
    core: Box<SafetyCore>,
    machine: MachineState,
    dets: Box<DetectionList>,
    status: Box<SafetyStatus>,
}

fn scene() -> Scene {
    let k = Kinematics::new(&MachineConfig::thesis_default().expect("cfg")).expect("kin");
    let q = JointAngles {
        boom_rad: 0.3,
        arm_rad: -1.6,
        bucket_rad: -1.2,
    };
    Scene {
        core: Box::new(SafetyCore::new(CoreConfig::default(), k)),
        machine: MachineState {
            stroke_m: k.strokes_from_angles(&q),
            swing_rate_rad_s: 0.3,
            ..Default::default()
        },
        dets: bytemuck::allocation::zeroed_box(),
        status: bytemuck::allocation::zeroed_box(),
    }
}

fn typical_boxes(d: &mut DetectionList, t_s: f32) {
    let tov = d.header.time_of_validity_ns;
    let objs = [
        (6.0, -5.0),
        (-7.0, 4.0),
        (1.2, 1.8 - 0.3 * (t_s % 10.0)),
        (-1.5 + 0.2 * (t_s % 10.0), -1.2),
    ];
    d.count = objs.len() as u32;
    for (b, (x, y)) in d.boxes.iter_mut().zip(objs) {
        *b = Detection {
            x_m: x,
            y_m: y,
            z_m: 0.9,
            l_m: 0.5,
            w_m: 0.5,
            h_m: 1.8,
            point_count: 50,
            yaw_rad: 0.0,
            time_of_validity_ns: tov,
        };
    }
}

fn crowded_boxes(d: &mut DetectionList, i: u64) {
    let tov = d.header.time_of_validity_ns;
    d.count = DETECTION_CAPACITY as u32;
    let jitter = (i % 7) as f32 * 0.01;
    for (j, b) in d.boxes.iter_mut().enumerate() {
        let a = j as f32 * 0.12;
        *b = Detection {
            x_m: 2.5 * a.cos() + jitter,
            y_m: 2.5 * a.sin(),
            z_m: 0.9,
            l_m: 0.5,
            w_m: 0.5,
            h_m: 1.8,
            point_count: 30,
            yaw_rad: 0.0,
            time_of_validity_ns: tov,
        };
    }
}

/// Keeps the benchmark's duty cycle at 80 %: after 4 ms of steps it sleeps 1 ms (not
/// measured). The process runs one step per 10 ms cycle; a SCHED_FIFO loop that never sleeps
/// is throttled by the kernel (`sched_rt_runtime_us`, 950 ms per second) for ~50 ms, which is
/// the kernel's guard, not a step time.
struct Pacer(Instant);

impl Pacer {
    fn new() -> Self {
        Self(Instant::now())
    }
    fn pause_if_due(&mut self) {
        if self.0.elapsed() >= std::time::Duration::from_millis(4) {
            std::thread::sleep(std::time::Duration::from_millis(1));
            self.0 = Instant::now();
        }
    }
}

/// A fixed amount of arithmetic (no memory traffic), `n` dependent multiply-adds.
#[inline(never)]
fn spin(n: u32) -> f32 {
    let mut x = 1.0f32;
    for _ in 0..n {
        x = black_box(x * 0.999_9 + 1.0e-4);
    }
    x
}

/// The same loop around a fixed piece of arithmetic as long as a typical step's median: what
/// this machine adds to any task of that length (timer interrupts, the hypervisor), printed
/// beside the cases. Its p99.9 is the floor under the typical case's.
fn noise_floor(steps: u64, like_ns: u64) {
    let mut n = 64u32;
    loop {
        let t0 = Instant::now();
        black_box(spin(n));
        if t0.elapsed().as_nanos() as u64 >= like_ns || n >= 1 << 24 {
            break;
        }
        n = n.saturating_mul(2);
    }
    // settle n on the median of a few runs
    let mut probe: Vec<u64> = (0..101)
        .map(|_| {
            let t0 = Instant::now();
            black_box(spin(n));
            t0.elapsed().as_nanos() as u64
        })
        .collect();
    probe.sort_unstable();
    let med = probe.get(50).copied().unwrap_or(1).max(1);
    let n = ((u64::from(n) * like_ns) / med).clamp(1, 1 << 24) as u32;
    let mut pacer = Pacer::new();
    let mut times = Vec::with_capacity(steps as usize);
    for _ in 0..steps {
        pacer.pause_if_due();
        let t0 = Instant::now();
        black_box(spin(n));
        times.push(t0.elapsed().as_nanos() as u64);
    }
    stats(
        "fixed arithmetic (machine)",
        times,
        "none: the floor for a task this long",
    );
}

/// The inputs of step `i` (machine state every step, detections when due), written into the
/// scene before the clock starts: generating them (the swing's `fmodf`, the crowd's
/// `sin`/`cos`) is the simulator's work, not the core's.
fn inputs(s: &mut Scene, i: u64, detections_due: bool, crowded: bool) -> u64 {
    let t = i * 10_000_000;
    s.machine.header.time_of_validity_ns = t;
    s.machine.swing_rad = (0.3 * t as f32 * 1e-9) % std::f32::consts::TAU;
    if detections_due {
        s.dets.header.time_of_validity_ns = t;
        if crowded {
            crowded_boxes(&mut s.dets, i);
        } else {
            typical_boxes(&mut s.dets, t as f32 * 1e-9);
        }
    }
    t
}

/// One timed step at `t`: what the process does per cycle with the inputs of [`inputs`].
#[inline(never)]
fn core_step(s: &mut Scene, t: u64, detections_due: bool) {
    let _ = s.core.on_machine_state(&s.machine);
    if detections_due {
        let _ = s.core.on_detections(&s.dets);
    }
    let d = s.core.step(t);
    s.core.fill_status(&d, &mut s.status);
    black_box(&s.status);
}

fn one_step(s: &mut Scene, i: u64, detections_due: bool, crowded: bool) {
    let t = inputs(s, i, detections_due, crowded);
    core_step(s, t, detections_due);
}

#[inline(never)]
fn worst_case_step(s: &mut Scene, t: u64) {
    core_step(s, t, true);
}

/// The worst-case scene after 100 crowded steps (tracks confirmed): both worst-case runs
/// start here and time steps 100 onwards.
fn crowded_scene_warmed_up() -> Scene {
    let mut s = scene();
    for i in 0..100 {
        one_step(&mut s, i, true, true);
    }
    s
}

/// The worst-case step with cold caches: before each timed step, one write to every cache line
/// of a 64 MiB buffer evicts the core's data (and its TLB entries) from every cache level.
fn worst_cold(steps: u64) {
    let mut s = crowded_scene_warmed_up();
    let mut junk = vec![0u8; 64 << 20];
    let mut times = Vec::with_capacity(steps as usize);
    for i in 100..100 + steps {
        let t = inputs(&mut s, i, true, true);
        for line in junk.chunks_mut(64) {
            if let Some(b) = line.first_mut() {
                *b = b.wrapping_add(1);
            }
        }
        black_box(&junk);
        let t0 = Instant::now();
        worst_case_step(&mut s, t);
        times.push(t0.elapsed().as_nanos() as u64);
    }
    stats(
        "worst case, caches cold",
        times,
        "none: after other work evicted it",
    );
}

/// Prints the figures; returns the median, ns.
fn stats(name: &str, mut ns: Vec<u64>, target: &str) -> u64 {
    ns.sort_unstable();
    let q = |p: f64| ns[((ns.len() as f64 - 1.0) * p) as usize] as f64 / 1000.0;
    println!(
        "{name:<28} n={:>7}  median {:>8.2} µs  p99 {:>8.2} µs  p99.9 {:>8.2} µs  max {:>8.2} µs   target {target}",
        ns.len(),
        q(0.5),
        q(0.99),
        q(0.999),
        *ns.last().unwrap_or(&0) as f64 / 1000.0
    );
    ns[(ns.len() - 1) / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "callgrind") {
        let mut s = scene();
        for i in 0..=50 {
            let t = inputs(&mut s, i, true, true);
            worst_case_step(&mut s, t);
        }
        return;
    }
    let steps: u64 = std::env::var("STEPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000);
    // CASE=typical|worst runs one case only (for a profiler)
    let case = std::env::var("CASE").unwrap_or_default();
    if std::env::var("FTZ").is_ok() {
        flush_to_zero_mode();
    }
    println!("safety-core step time, {steps} steps per case (one thread; wall clock, noisy on shared machines)");
    // as the process runs: memory locked and SCHED_FIFO when permitted
    let rt = safety_core::shell::realtime::lock_memory_and_raise_priority();
    println!(
        "real-time set-up as the process: mlockall {}, SCHED_FIFO {}",
        if rt.memory_locked {
            "yes"
        } else {
            "not permitted"
        },
        if rt.fifo { "yes" } else { "not permitted" }
    );
    if case != "worst" {
        let median_ns = typical(steps);
        noise_floor(steps, median_ns);
    }
    if case != "typical" {
        let median_ns = worst(steps);
        noise_floor(steps, median_ns);
        worst_cold((steps / 100).max(1));
    }
}

/// `FTZ=1`: sets the processor's flush-to-zero and denormals-are-zero modes (x86-64 MXCSR
/// bits 15 and 6) for this thread, the control run for `ekf::NEGLIGIBLE`: equal figures with
/// and without it show that the step makes no subnormal floats (with them the typical
/// detection step took 20 µs instead of 3.4).
fn flush_to_zero_mode() {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: writes two mode bits of this thread's floating-point control register
        // (what `-ffast-math` start-up code does); no memory is touched.
        #[allow(deprecated)]
        unsafe {
            std::arch::x86_64::_mm_setcsr(std::arch::x86_64::_mm_getcsr() | 0x8040)
        };
        println!("flush-to-zero mode set (FTZ=1)");
    }
    #[cfg(not(target_arch = "x86_64"))]
    println!("FTZ=1 is for x86-64 only: ignored");
}

fn typical(steps: u64) -> u64 {
    let mut s = scene();
    for i in 0..1_000 {
        one_step(&mut s, i, i % 10 == 0, false);
    }
    let mut times = Vec::with_capacity(steps as usize);
    let mut with_dets = Vec::with_capacity(steps as usize / 10 + 1);
    let mut pacer = Pacer::new();
    for i in 1_000..1_000 + steps {
        let due = i % 10 == 0;
        pacer.pause_if_due();
        let t = inputs(&mut s, i, due, false);
        let t0 = Instant::now();
        core_step(&mut s, t, due);
        let dt = t0.elapsed().as_nanos() as u64;
        times.push(dt);
        if due {
            with_dets.push(dt);
        }
    }
    let median_ns = stats("typical (4 objects)", times, "p99.9 <= 10 µs");
    stats(
        "  of which detection steps",
        with_dets,
        "(tracker + JPDA + indices)",
    );
    println!("  tracks at the end: {}", s.core.tracker().tracks().len());
    median_ns
}

fn worst(steps: u64) -> u64 {
    let mut s = crowded_scene_warmed_up();
    let mut times = Vec::with_capacity(steps as usize);
    let mut pacer = Pacer::new();
    for i in 100..100 + steps {
        pacer.pause_if_due();
        let t = inputs(&mut s, i, true, true);
        let t0 = Instant::now();
        worst_case_step(&mut s, t);
        times.push(t0.elapsed().as_nanos() as u64);
    }
    let median_ns = stats("worst case (64 x 64 crowd)", times, "max <= 250 µs");
    println!("  tracks at the end: {}", s.core.tracker().tracks().len());
    median_ns
}
