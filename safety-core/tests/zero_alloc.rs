//! After start-up the core never touches the heap: a counting global allocator watches
//! 10,000 cycles at full load (64 detections per frame in one crowded cluster, so the JPDA
//! budget and its fallback run, 64 tracks, machine state every cycle) and must count zero.
use ipc_schema::msg::{Detection, DetectionList, MachineState, DETECTION_CAPACITY};
use machine_model::config::MachineConfig;
use machine_model::kinematics::{JointAngles, Kinematics};
use safety_core::{CoreConfig, SafetyCore};

#[global_allocator]
static GLOBAL: alloc_count::Counting = alloc_count::Counting;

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
    // the thread that drives the core, and only it (see alloc_count)
    alloc_count::watch_this_thread(true);
    let before = alloc_count::allocations();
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
    alloc_count::watch_this_thread(false);
    assert_eq!(
        alloc_count::allocations() - before,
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
