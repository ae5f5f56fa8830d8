//! The safety cycle on the J1939 profile, fed frames as the bus would carry them: the address
//! claim at start and its window, the CxD command from the claimed address, the reply checked
//! against the commands sent, contention by the NAME rule, the lever's codes and the frames
//! refused. Expected identifiers and bytes are worked by hand from J1939-21/-81.
use ipc_schema::can::RawFrame;
use ipc_schema::j1939::cxd::{
    CommandStatus, CxdCommand, Intervention, Link, MachineMode, MachineReply,
};
use ipc_schema::j1939::id::{J1939Id, ADDRESS_CLAIMED};
use ipc_schema::j1939::joystick::SwingLever;
use ipc_schema::j1939::Groups;
use ipc_schema::msg::fault;
use machine_model::bus::CanProfile;
use machine_model::config::MachineConfig;
use safety_core::cycle::{FrameOutcome, SafetyCycle};
use safety_core::j1939_side::{J1939InputError, J1939Outcome};
use safety_core::CoreConfig;

const MS: u64 = 1_000_000;

fn machine() -> MachineConfig {
    let mut m = MachineConfig::thesis_default().expect("machine");
    m.can.profile = CanProfile::J1939;
    m
}

fn cycle() -> (SafetyCycle, Groups) {
    let m = machine();
    let c = SafetyCycle::new(m, CoreConfig::from_machine(&m)).expect("cycle");
    (c, Groups::from_config(&m.can.j1939))
}

fn reply(g: &Groups, cxd: u8, accepted: u8, counter: u8) -> RawFrame {
    MachineReply {
        counter,
        accepted_sequence: accepted,
        status: CommandStatus::Executing,
        override_switch: false,
        lever_neutral: true,
        brake_applied: true,
        mode: MachineMode::Operator,
        watchdog_tripped: false,
        operator_estop: false,
        ecu_time_ms: 0,
    }
    .encode(&Link {
        cxd_address: cxd,
        ..g.link
    })
    .expect("reply")
}

fn feed(c: &mut SafetyCycle, at_ns: u64, f: &RawFrame) -> FrameOutcome {
    c.begin_can_read(at_ns);
    let o = c.on_can_frame(f);
    c.end_read_without_step();
    o
}

#[test]
fn the_node_claims_then_commands_and_checks_the_replies() {
    let (mut c, g) = cycle();
    let d = c.step(0);
    // Address Claimed: priority 6, PGN 0xEE00 to global, from the preferred 0xA0
    let claim = c.take_network_frame().expect("the claim");
    assert_eq!(claim.raw_id(), 0x18EE_FFA0);
    assert_eq!(d.brake_frame, None, "nothing but the claim in the window");
    assert_ne!(d.fault_reasons & fault::ADDRESS_LOST, 0);
    let d = c.step(240 * MS);
    assert_eq!(d.brake_frame, None);
    let d = c.step(250 * MS);
    let cmd = d.brake_frame.expect("a command once the window has passed");
    assert_eq!(
        cmd.raw_id(),
        0x0CEF_27A0,
        "Proprietary A to the ECU 0x27 from 0xA0"
    );
    let cmd = CxdCommand::decode(&cmd, &g.link).expect("a valid command");
    assert_eq!(cmd.sequence, 0);
    // no input yet: a stop that prevents every motion
    assert_eq!(cmd.intervention, Intervention::Stop);
    assert!(cmd.inhibit_ccw && cmd.inhibit_cw);
    assert_eq!(d.fault_reasons & fault::ADDRESS_LOST, 0);
    assert_ne!(
        d.fault_reasons & fault::MACHINE_REPLY_STALE,
        0,
        "no reply yet"
    );
    // a reply accepting the command sent is taken; one accepting an unsent sequence is not
    assert_eq!(
        feed(&mut c, 255 * MS, &reply(&g, 0xA0, 0, 1)),
        FrameOutcome::J1939(J1939Outcome::MachineSide)
    );
    assert!(matches!(
        feed(&mut c, 256 * MS, &reply(&g, 0xA0, 200, 2)),
        FrameOutcome::J1939(J1939Outcome::Refused(J1939InputError::Reply(_)))
    ));
    let d = c.step(260 * MS);
    assert_eq!(d.fault_reasons & fault::MACHINE_REPLY_STALE, 0);
    // a reply with a bad CRC is refused and counted
    let mut bad = reply(&g, 0xA0, 1, 3);
    bad.data[4] ^= 0x01;
    assert!(matches!(
        feed(&mut c, 265 * MS, &bad),
        FrameOutcome::J1939(J1939Outcome::Refused(J1939InputError::Decode(_)))
    ));
    assert_eq!(c.j1939().expect("j1939").refused.replies, 2);
    // 60 ms later without a valid reply (the timeout is 50 ms): stale again
    let d = c.step(316 * MS);
    assert_ne!(d.fault_reasons & fault::MACHINE_REPLY_STALE, 0);
}

#[test]
fn a_lower_name_moves_the_node_and_its_command() {
    let (mut c, g) = cycle();
    c.step(0);
    let _ = c.take_network_frame();
    c.step(300 * MS);
    // another node claims 0xA0 with NAME 1 (lower than any with industry group 3)
    let other = J1939Id::broadcast(6, ADDRESS_CLAIMED, 0xA0)
        .frame(8, 1u64.to_le_bytes())
        .expect("claim");
    assert!(matches!(
        feed(&mut c, 310 * MS, &other),
        FrameOutcome::J1939(J1939Outcome::Network(j1939_node::NodeEvent::Moved {
            from: 0xA0,
            to: 0x80,
            ..
        }))
    ));
    let d = c.step(320 * MS);
    assert_eq!(
        c.take_network_frame().map(|f| f.raw_id()),
        Some(0x18EE_FF80),
        "the claim of the lowest free address of 128-247"
    );
    assert_eq!(d.brake_frame, None, "silent in the new window");
    assert_ne!(d.fault_reasons & fault::ADDRESS_LOST, 0);
    let d = c.step(570 * MS);
    let cmd = d.brake_frame.expect("commands again");
    assert_eq!(cmd.raw_id(), 0x0CEF_2780);
    let moved = Link {
        cxd_address: 0x80,
        ..g.link
    };
    assert!(CxdCommand::decode(&cmd, &moved).is_ok());
    // the event is in the status
    let mut s: ipc_schema::msg::SafetyStatus = bytemuck::Zeroable::zeroed();
    c.fill_status(&d, &mut s);
    assert_eq!(s.intervention.address, 0x80);
    assert_eq!(
        s.intervention.last_event,
        ipc_schema::j1939::cxd::Event::AddressChanged as u8
    );
}

#[test]
fn frames_that_are_not_the_profiles_and_a_lever_not_available_are_refused() {
    let (mut c, g) = cycle();
    c.step(0);
    let native = RawFrame::new(0x100, [0; 8]);
    assert!(matches!(
        feed(&mut c, MS, &native),
        FrameOutcome::J1939(J1939Outcome::Refused(_))
    ));
    let unknown = J1939Id::broadcast(6, 0xFF77, 0x27)
        .frame(8, [0; 8])
        .expect("f");
    assert!(matches!(
        feed(&mut c, MS, &unknown),
        FrameOutcome::J1939(J1939Outcome::Refused(J1939InputError::Decode(
            ipc_schema::j1939::J1939DecodeError::UnknownPgn { pgn: 0xFF77, .. }
        )))
    ));
    assert_eq!(c.j1939().expect("j1939").refused.unknown, 2);
    let lever = SwingLever {
        deflection: 0.3,
        neutral: false,
    }
    .encode(g.lever_pgn, 0x27)
    .expect("lever");
    assert_eq!(
        feed(&mut c, 2 * MS, &lever),
        FrameOutcome::J1939(J1939Outcome::MachineSide)
    );
    let d = c.step(3 * MS);
    assert_eq!(d.fault_reasons & fault::LEVER_UNAVAILABLE, 0);
    // the position "not available" (1023): a fault
    let mut na = lever;
    na.data[0] |= 0xC0;
    na.data[1] = 0xFF;
    assert!(matches!(
        feed(&mut c, 4 * MS, &na),
        FrameOutcome::J1939(J1939Outcome::Refused(_))
    ));
    let d = c.step(5 * MS);
    assert_ne!(d.fault_reasons & fault::LEVER_UNAVAILABLE, 0);
}

/// What the process lets through its bus filters on the J1939 profile: the ECU's machine
/// state, reply (to any CxD address: ours may move) and lever, and everyone's network
/// management; not another node's machine state, nor our own command or status.
#[test]
fn the_bus_filters_take_what_the_cycle_reads() {
    let m = machine();
    let filters = safety_core::shell::bus_filters(&m);
    // the process's filters and the replay's predicate agree on every frame
    let passes = |id: u32| {
        let raw = id | ipc_schema::can::EXTENDED;
        let by_filter = filters.iter().any(|f| f.matches(raw));
        let frame = RawFrame::extended(id, 8, [0; 8]);
        assert_eq!(
            by_filter,
            safety_core::cycle::is_input_frame(&m, &frame),
            "{id:#010x}: the filters and is_input_frame disagree"
        );
        by_filter
    };
    for id in [
        0x0CFF_2027u32, // strokes from the ECU
        0x0CFF_2327,    // swing
        0x0CEF_A027,    // reply to 0xA0
        0x0CEF_8027,    // reply to a moved CxD at 0x80
        0x0CFD_D627,    // BJM1
        0x18EE_FF33,    // an address claim from anyone
        0x18EE_FFFE,    // Cannot Claim
        0x18EA_FF27,    // a request to global
        0x18FF_2027,    // strokes at another priority
    ] {
        assert!(passes(id), "{id:#010x} must pass");
    }
    for id in [
        0x0CFF_2028u32, // strokes from another node
        0x0CEF_27A0,    // our own command
        0x18FF_10A0,    // our own status
        0x0CFD_D628,    // a lever from another node
    ] {
        assert!(!passes(id), "{id:#010x} must not pass");
    }
    assert!(
        !filters.iter().any(|f| f.matches(0x100)),
        "a native 11-bit frame"
    );
}
