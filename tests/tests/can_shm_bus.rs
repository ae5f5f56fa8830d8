//! The shared-memory CAN stand-in behaves like a bus: broadcast to every other participant,
//! never back to the sender, filters per receiver, and bad frames refused.
use ipc_schema::bus::shm::ShmCanBus;
use ipc_schema::bus::{self, BusChoice, CanBus, IdFilter};
use ipc_schema::can::{self, BusFrame, RawFrame};
use std::time::Duration;

const T: Duration = Duration::from_millis(500);

#[test]
fn broadcast_without_echo_and_with_filters() {
    let ns = tests::unique_namespace("bus");
    let mut a = ShmCanBus::open("vcan7", &ns).expect("a");
    let mut b = ShmCanBus::open("vcan7", &ns).expect("b");
    let mut c = ShmCanBus::open("vcan7", &ns).expect("c");
    c.set_filters(&[IdFilter::exact(can::id::BRAKE_COMMAND)])
        .expect("filter");
    let hb = BusFrame::Heartbeat(can::SafetyHeartbeat {
        counter: 1,
        state: 1,
        cycle: 7,
    })
    .encode();
    let brake = BusFrame::Brake(can::BrakeCommand {
        counter: 2,
        level: 2,
        brake: true,
        ..Default::default()
    })
    .encode();
    a.send(&hb).expect("send");
    a.send(&brake).expect("send");
    assert_eq!(b.receive(T).expect("rx"), Some(hb));
    assert_eq!(b.receive(T).expect("rx"), Some(brake));
    assert_eq!(
        c.receive(T).expect("rx"),
        Some(brake),
        "filter passes only the brake command"
    );
    assert_eq!(c.receive(Duration::from_millis(50)).expect("rx"), None);
    assert_eq!(
        a.receive(Duration::from_millis(50)).expect("rx"),
        None,
        "no echo to the sender"
    );
    // b answers, a hears it
    b.send(&hb).expect("send");
    assert_eq!(a.receive(T).expect("rx"), Some(hb));
    assert_eq!(a.frames_lost(), 0);
}

#[test]
fn another_namespace_is_another_bus() {
    let mut a = ShmCanBus::open("vcan0", &tests::unique_namespace("x")).expect("a");
    let mut b = ShmCanBus::open("vcan0", &tests::unique_namespace("y")).expect("b");
    a.send(&RawFrame::new(0x100, [0; 8])).expect("send");
    assert_eq!(b.receive(Duration::from_millis(50)).expect("rx"), None);
}

#[test]
fn invalid_frames_are_refused_at_send() {
    let mut a = ShmCanBus::open("vcan0", &tests::unique_namespace("inv")).expect("a");
    let e = a
        .send(&RawFrame {
            id: 0x800,
            len: 8,
            data: [0; 8],
        })
        .unwrap_err();
    assert!(e.to_string().contains("not a classic CAN frame"), "{e}");
}

#[test]
fn auto_falls_back_to_shm_without_kernel_can() {
    // On this host there is no `vcan-missing` interface: auto must fall back and say so.
    let ns = tests::unique_namespace("auto");
    let bus = bus::open(&BusChoice::parse("auto:vcan-missing"), &ns).expect("auto");
    assert_eq!(bus.describe(), "shm:vcan-missing");
    let e = bus::open(&BusChoice::parse("vcan-missing"), &ns)
        .err()
        .expect("socketcan only must fail");
    assert!(e.to_string().contains("vcan-missing"), "{e}");
}

#[test]
fn a_waiting_receiver_wakes_for_a_frame_and_otherwise_waits_its_whole_timeout() {
    let ns = tests::unique_namespace("wake");
    let mut b = ShmCanBus::open("vcan0", &ns).expect("b");
    // silence: no frame, and not before the timeout (the wait is on the listener's
    // descriptor; a signal or a spurious wake-up must not end it early)
    let quiet = Duration::from_millis(30);
    let t0 = std::time::Instant::now();
    assert_eq!(b.receive(quiet).expect("rx"), None);
    assert!(t0.elapsed() >= quiet, "returned after {:?}", t0.elapsed());
    // a frame sent while the receiver waits ends the wait with that frame
    let hb = BusFrame::Heartbeat(can::SafetyHeartbeat {
        counter: 3,
        state: 1,
        cycle: 9,
    })
    .encode();
    // (iceoryx2 ports stay on the thread that made them: the sender joins the bus there)
    let (joined_tx, joined) = std::sync::mpsc::channel();
    let sender = std::thread::spawn(move || {
        let mut a = ShmCanBus::open("vcan0", &ns).expect("a");
        joined_tx.send(()).expect("joined");
        std::thread::sleep(Duration::from_millis(20));
        a.send(&hb).expect("send");
        assert_eq!(a.receive(Duration::ZERO).expect("rx"), None, "no echo");
    });
    joined.recv().expect("the sender joined");
    assert_eq!(b.receive(Duration::from_secs(5)).expect("rx"), Some(hb));
    sender.join().expect("sender");
    // the wake-up was consumed: the next wait sleeps, it does not spin on a readable
    // descriptor (a spin would use the whole 300 ms of CPU; counted in the kernel's 10 ms ticks)
    let long = Duration::from_millis(300);
    let (cpu_before, t0) = (thread_cpu_ticks(), std::time::Instant::now());
    assert_eq!(b.receive(long).expect("rx"), None);
    assert!(t0.elapsed() >= long);
    let cpu_ticks = thread_cpu_ticks() - cpu_before;
    assert!(cpu_ticks < 10, "{cpu_ticks} ticks of CPU in a 300 ms wait");
}

/// This thread's user + system CPU time so far, in clock ticks (`/proc/thread-self/stat`
/// fields 14 and 15).
fn thread_cpu_ticks() -> u64 {
    use process_args::proc_stat::field;
    let stat = std::fs::read_to_string("/proc/thread-self/stat").expect("stat");
    field::<u64>(&stat, 14).expect("utime") + field::<u64>(&stat, 15).expect("stime")
}
