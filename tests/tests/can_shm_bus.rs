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
