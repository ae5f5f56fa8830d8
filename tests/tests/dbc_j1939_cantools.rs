//! The Rust J1939 codecs (ipc-schema's `j1939`, j1939-node's address claim) and
//! `ipc-schema/can/excavator-j1939.dbc` agree bit for bit, checked with the independent Python
//! `cantools` (decoding Rust's bytes; encoding the same physical values, with the Python `crc`
//! package's CRC-8/SAE-J1850 over the PGN, the source address and the data) — and Rust decodes
//! what cantools encoded to the same message.
use ipc_schema::can::RawFrame;
use ipc_schema::j1939::cxd::{
    CommandStatus, CxdCommand, CxdStatus, Event, Health, Intervention, MachineMode, MachineReply,
    RateLimit,
};
use ipc_schema::j1939::joystick::SwingLever;
use ipc_schema::j1939::machine::{EcuFlags, MachineFrame};
use ipc_schema::j1939::{dbc, Groups, J1939Frame};
use serde_json::{json, Value};
use std::io::Write;
use std::process::{Command, Stdio};

fn groups() -> Groups {
    let c = machine_model::config::MachineConfig::thesis_default().expect("shipped machine");
    Groups::from_config(&c.can.j1939)
}

fn samples(g: &Groups) -> Vec<RawFrame> {
    let link = g.link;
    let moved = ipc_schema::j1939::cxd::Link {
        cxd_address: 0x80,
        ..link
    };
    let cfg = machine_model::config::MachineConfig::thesis_default().expect("machine");
    let mut node = j1939_node::Node::new(&cfg.can.j1939);
    let mut v = vec![node.start(0).expect("address claim")];
    let cmd = CxdCommand {
        sequence: 255,
        intervention: Intervention::Slow,
        brake_hold: 0,
        limit_ccw: RateLimit::AtMost(0.33),
        limit_cw: RateLimit::Unlimited,
        stop_decel_rad_s2: None,
        inhibit_ccw: false,
        inhibit_cw: true,
        inhibit_raise: false,
        inhibit_lower: true,
        level: 1,
    };
    v.push(cmd.encode(&link).expect("command"));
    let stop = CxdCommand {
        sequence: 0,
        intervention: Intervention::Stop,
        brake_hold: 3,
        limit_ccw: RateLimit::AtMost(0.0),
        limit_cw: RateLimit::AtMost(2.5),
        stop_decel_rad_s2: Some(1.5),
        inhibit_ccw: true,
        inhibit_cw: false,
        inhibit_raise: true,
        inhibit_lower: false,
        level: 2,
    };
    v.push(stop.encode(&link).expect("stop"));
    v.push(stop.encode(&moved).expect("from a moved CxD"));
    let reply = MachineReply {
        counter: 17,
        accepted_sequence: 254,
        status: CommandStatus::Executing,
        override_switch: true,
        lever_neutral: true,
        brake_applied: false,
        mode: MachineMode::Override,
        watchdog_tripped: false,
        operator_estop: true,
        ecu_time_ms: 65_535,
    };
    v.push(reply.encode(&link).expect("reply"));
    v.push(
        MachineReply {
            status: CommandStatus::NoCommand,
            mode: MachineMode::SafeState,
            ..reply
        }
        .encode(&moved)
        .expect("reply to a moved CxD"),
    );
    v.push(
        CxdStatus {
            counter: 200,
            health: Health::Degraded,
            intervention: Intervention::PreventMotion,
            override_active: false,
            override_expired: true,
            last_event: Event::OverrideEnd,
            event_counter: 9,
            active_faults: 0xAB_CDEF,
        }
        .encode(&link)
        .expect("status"),
    );
    for m in [
        MachineFrame::Strokes {
            counter: 15,
            stroke_m: [0.0, 0.4321, 6.4255],
        },
        MachineFrame::HeadPressure {
            counter: 0,
            pressure_pa: [1.0e5, 250.0e5, 0.0],
        },
        MachineFrame::RodPressure {
            counter: 7,
            pressure_pa: [10.0e5, 12.34e5, 642.55e5],
        },
        MachineFrame::Swing {
            counter: 3,
            swing_rad: 3.0,
            flags: EcuFlags {
                brake_applied: true,
                watchdog_tripped: true,
                operator_estop: false,
            },
            ecu_time_ms: 1234,
        },
    ] {
        v.push(m.encode(&g.machine).expect("machine frame"));
    }
    for (deflection, neutral) in [(0.0, true), (0.731, false), (-1.0, false)] {
        v.push(
            SwingLever {
                deflection,
                neutral,
            }
            .encode(g.lever_pgn, g.machine.ecu_address)
            .expect("lever"),
        );
    }
    v
}

/// Runs the checker on `frames` (with their Rust signals when `with_signals`).
pub fn cantools(frames: &[Value]) -> Vec<Value> {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let mut child = Command::new(&python)
        .arg(format!("{root}/tests/python/dbc_j1939_check.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e}; install Python 3 with `pip install cantools crc` (the README's test command does)"));
    let body =
        json!({"dbc": format!("{root}/ipc-schema/can/excavator-j1939.dbc"), "frames": frames});
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(body.to_string().as_bytes())
        .expect("write");
    let out = child.wait_with_output().expect("python");
    assert!(
        out.status.success(),
        "dbc_j1939_check.py failed (is `pip install cantools crc` done?):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json")
}

#[test]
fn rust_j1939_codecs_match_the_dbc_via_cantools() {
    let g = groups();
    let frames = samples(&g);
    let sigs: Vec<_> = frames
        .iter()
        .map(|f| dbc::dbc_signals(f, &g).unwrap_or_else(|e| panic!("{f:?}: {e}")))
        .collect();
    let req: Vec<Value> = frames
        .iter()
        .zip(&sigs)
        .map(|(f, s)| {
            let m: serde_json::Map<String, Value> = s
                .signals()
                .iter()
                .map(|(k, x)| (k.to_string(), json!(x)))
                .collect();
            json!({"id": f.raw_id(), "data": f.bytes().to_vec(), "name": s.message, "signals": m})
        })
        .collect();
    let res = cantools(&req);
    assert_eq!(res.len(), frames.len());
    for ((f, s), r) in frames.iter().zip(&sigs).zip(&res) {
        let name = s.message;
        assert_eq!(r["name"], name);
        let decoded = r["decoded"].as_object().expect("decoded");
        let mut dbc_names: Vec<&str> = decoded
            .keys()
            .map(String::as_str)
            .filter(|k| *k != "Crc")
            .collect();
        let mut ours: Vec<&str> = s.signals().iter().map(|(k, _)| *k).collect();
        dbc_names.sort_unstable();
        ours.sort_unstable();
        assert_eq!(ours, dbc_names, "{name}: signals");
        for (k, want) in s.signals() {
            let got = decoded[*k].as_f64().expect("value");
            assert!(
                (got - want).abs() < 1e-9 * want.abs().max(1.0),
                "{name}.{k}: cantools {got}, Rust {want}"
            );
        }
        if dbc::has_crc(name) {
            assert_eq!(
                decoded["Crc"].as_f64(),
                Some(f64::from(f.data[0])),
                "{name}: CRC"
            );
        }
        let enc: Vec<u8> = r["encoded"]
            .as_array()
            .expect("bytes")
            .iter()
            .map(|b| b.as_u64().expect("byte") as u8)
            .collect();
        assert_eq!(
            enc,
            f.bytes().to_vec(),
            "{name}: cantools' bytes differ from Rust's"
        );
        let mut data = [0u8; 8];
        data[..enc.len()].copy_from_slice(&enc);
        let back = RawFrame::extended(f.raw_id(), f.len, data);
        assert_eq!(
            J1939Frame::decode(&back, &g),
            J1939Frame::decode(f, &g),
            "{name}: Rust reads cantools' bytes differently"
        );
    }
    // the stack's NAME, as cantools reads it from the address claim, is the machine file's
    let cfg = machine_model::config::MachineConfig::thesis_default().expect("machine");
    let n = &cfg.can.j1939.name;
    let claim = &res[0]["decoded"];
    assert_eq!(
        claim["IdentityNumber"].as_f64(),
        Some(f64::from(n.identity_number))
    );
    assert_eq!(
        claim["ManufacturerCode"].as_f64(),
        Some(f64::from(n.manufacturer_code))
    );
    assert_eq!(claim["Function"].as_f64(), Some(f64::from(n.function)));
    assert_eq!(claim["IndustryGroup"].as_f64(), Some(3.0));
    assert_eq!(claim["ArbitraryAddressCapable"].as_f64(), Some(1.0));
}
