//! The Rust CAN codec and `ipc-schema/can/excavator.dbc` agree bit for bit, checked with the
//! independent Python `cantools` (decoding Rust's bytes, encoding the same values) and the
//! Python `crc` package (CRC-8 SAE J1850).
use ipc_schema::can::*;
use serde_json::{json, Value};
use std::io::Write;
use std::process::{Command, Stdio};

/// Message name and physical signal values, as ipc-schema names them for the DBC (the
/// recorder's decoded channels): cantools, reading the DBC itself, must agree.
fn signals(f: &BusFrame) -> (String, Vec<(String, f64)>) {
    let d = f.dbc_signals();
    (
        d.message.to_string(),
        d.signals()
            .iter()
            .map(|(k, v)| (k.to_string(), *v))
            .collect(),
    )
}

fn samples() -> Vec<BusFrame> {
    let mut v = Vec::new();
    for (k, mv) in [[0u16, 0, 0], [5000, 2500, 1], [1234, 4321, 4999]]
        .iter()
        .enumerate()
    {
        v.push(BusFrame::Lvdt(Triple {
            counter: k as u8 * 7,
            mv: *mv,
        }));
    }
    v.push(BusFrame::HeadPressure(Triple {
        counter: 15,
        mv: [10_000, 0, 5_555],
    }));
    v.push(BusFrame::RodPressure(Triple {
        counter: 8,
        mv: [1, 9_999, 3_000],
    }));
    v.push(BusFrame::Swing(SwingFrame {
        counter: 0,
        encoder_mv: 500,
        ecu_status: 0,
        ecu_time_ms: 0,
    }));
    v.push(BusFrame::Swing(SwingFrame {
        counter: 13,
        encoder_mv: 4500,
        ecu_status: 7,
        ecu_time_ms: 65_535,
    }));
    v.push(BusFrame::Brake(BrakeCommand {
        counter: 3,
        level: 2,
        brake: true,
        brake_hold: 4,
        decel_mrad_s2: 65_534,
        fault_reasons: 0xFFFF,
        cycle: 255,
    }));
    v.push(BusFrame::Brake(BrakeCommand {
        counter: 4,
        level: 0,
        brake: false,
        brake_hold: 0,
        decel_mrad_s2: 0,
        fault_reasons: 0,
        cycle: 0,
    }));
    v.push(BusFrame::Heartbeat(SafetyHeartbeat {
        counter: 9,
        state: 3,
        cycle: u32::MAX,
    }));
    v.push(BusFrame::Heartbeat(SafetyHeartbeat {
        counter: 10,
        state: 1,
        cycle: 123_456,
    }));
    v
}

#[test]
fn rust_codec_matches_dbc_via_cantools() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let frames = samples();
    let req: Vec<Value> = frames
        .iter()
        .map(|f| {
            let raw = f.encode();
            let (name, sig) = signals(f);
            let sig: serde_json::Map<String, Value> =
                sig.into_iter().map(|(k, x)| (k, json!(x))).collect();
            json!({"id": raw.id, "data": raw.data.to_vec(), "name": name, "signals": sig})
        })
        .collect();
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let mut child = Command::new(&python)
        .arg(format!("{root}/tests/python/dbc_check.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e}; install Python 3 with `pip install cantools crc` (the README's test command does)"));
    let body = json!({"dbc": format!("{root}/ipc-schema/can/excavator.dbc"), "frames": req});
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(body.to_string().as_bytes())
        .expect("write");
    let out = child.wait_with_output().expect("python");
    assert!(
        out.status.success(),
        "dbc_check.py failed (is `pip install cantools crc` done?):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let res: Vec<Value> = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(res.len(), frames.len());
    for (f, r) in frames.iter().zip(&res) {
        let raw = f.encode();
        let (name, sig) = signals(f);
        // the names are the DBC's, every signal of the message (its Crc apart)
        let mut dbc_names: Vec<&str> = r["decoded"]
            .as_object()
            .expect("decoded")
            .keys()
            .map(String::as_str)
            .filter(|k| *k != "Crc")
            .collect();
        let mut ours: Vec<&str> = sig.iter().map(|(k, _)| k.as_str()).collect();
        dbc_names.sort_unstable();
        ours.sort_unstable();
        assert_eq!(ours, dbc_names, "{name}: signals");
        // cantools decodes Rust's bytes to the same physical values
        for (k, want) in &sig {
            let got = r["decoded"][k]
                .as_f64()
                .unwrap_or_else(|| panic!("{name}: {k} missing"));
            assert!(
                (got - want).abs() < 1e-9,
                "{name}.{k}: cantools {got}, Rust {want}"
            );
        }
        assert_eq!(
            r["decoded"]["Crc"].as_f64(),
            Some(f64::from(raw.data[0])),
            "{name}: CRC signal"
        );
        // cantools + python crc encode the same values to the same bytes
        let enc: Vec<u8> = r["encoded"]
            .as_array()
            .expect("bytes")
            .iter()
            .map(|b| b.as_u64().expect("byte") as u8)
            .collect();
        assert_eq!(
            enc,
            raw.data.to_vec(),
            "{name}: bytes differ from the Rust codec"
        );
        assert_eq!(
            r["crc"].as_u64(),
            Some(u64::from(frame_crc(raw.id, &raw.data))),
            "{name}: CRC-8"
        );
        // and Rust decodes what cantools encoded
        let mut data = [0u8; 8];
        data.copy_from_slice(&enc);
        assert_eq!(BusFrame::decode(&RawFrame::new(raw.id, data)), Ok(*f));
    }
}
