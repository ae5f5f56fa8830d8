//! SocketCAN tests on a real kernel `vcan0`, inside the project's VM (this host's kernel has no
//! CAN). On the host, `main` builds the process binaries and re-executes this test binary under
//! `hil/vm/run-in-vm.sh`; inside (`EXC_VM_GUEST` set) it runs the tests below.
//!
//! The independent client is can-utils (`candump`, `cansend`), from the host's Debian packages.
use ipc_schema::bus::socket::SocketCanBus;
use ipc_schema::bus::{CanBus, IdFilter};
use ipc_schema::can::{self, BusFrame, RawFrame};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn hex(d: &[u8]) -> String {
    d.iter().map(|b| format!("{b:02X}")).collect()
}

/// Parses a `candump -L` line: `(1699999999.123456) vcan0 080#0102030405060708`.
fn parse_candump_line(line: &str) -> Option<RawFrame> {
    let mut it = line.split_whitespace();
    let _ts = it.next()?;
    let _iface = it.next()?;
    let (id, data) = it.next()?.split_once('#')?;
    // candump writes 3 hex digits for an 11-bit id, 8 (the extended flag's frame) for 29
    let extended = id.len() == 8;
    let id = u32::from_str_radix(id, 16).ok()?;
    let bytes: Vec<u8> = (0..data.len() / 2)
        .map(|i| u8::from_str_radix(data.get(2 * i..2 * i + 2)?, 16).ok())
        .collect::<Option<_>>()?;
    let mut d = [0u8; 8];
    d.get_mut(..bytes.len())?.copy_from_slice(&bytes);
    let len = bytes.len() as u8;
    Some(if extended {
        RawFrame::extended(id, len, d)
    } else {
        RawFrame { id, len, data: d }
    })
}

fn socketcan_to_candump() -> Result<(), String> {
    let dump = Command::new("candump")
        .args(["-L", "-n", "3", "vcan0"])
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| format!("candump: {e} (apt-get install can-utils)"))?;
    std::thread::sleep(Duration::from_millis(300));
    let mut bus = SocketCanBus::open("vcan0").map_err(|e| e.to_string())?;
    let frames = [
        BusFrame::Brake(can::BrakeCommand {
            counter: 1,
            level: 2,
            brake: true,
            brake_hold: 1,
            decel_mrad_s2: 1500,
            fault_reasons: 0x20,
            cycle: 9,
        })
        .encode(),
        BusFrame::Heartbeat(can::SafetyHeartbeat {
            counter: 2,
            state: 2,
            cycle: 10,
        })
        .encode(),
        BusFrame::Lvdt(can::Triple {
            counter: 3,
            mv: [1, 2, 3],
        })
        .encode(),
    ];
    for f in &frames {
        bus.send(f).map_err(|e| e.to_string())?;
    }
    let out = dump.wait_with_output().map_err(|e| e.to_string())?;
    let text = String::from_utf8_lossy(&out.stdout);
    let got: Vec<RawFrame> = text.lines().filter_map(parse_candump_line).collect();
    if got != frames {
        return Err(format!("candump saw {got:?}\nraw:\n{text}"));
    }
    for f in &got {
        BusFrame::decode(f).map_err(|e| format!("frame from candump does not decode: {e}"))?;
    }
    Ok(())
}

fn cansend_to_socketcan_with_filters() -> Result<(), String> {
    let mut bus = SocketCanBus::open("vcan0").map_err(|e| e.to_string())?;
    bus.set_filters(&[IdFilter::exact(can::id::MACHINE_SWING)])
        .map_err(|e| e.to_string())?;
    let swing = BusFrame::Swing(can::SwingFrame {
        counter: 5,
        encoder_mv: 2500,
        ecu_status: 1,
        ecu_time_ms: 77,
    })
    .encode();
    let lvdt = BusFrame::Lvdt(can::Triple {
        counter: 5,
        mv: [10, 20, 30],
    })
    .encode();
    for f in [&lvdt, &swing] {
        let arg = format!("{:03X}#{}", f.id, hex(f.bytes()));
        let st = Command::new("cansend")
            .args(["vcan0", &arg])
            .status()
            .map_err(|e| format!("cansend: {e}"))?;
        if !st.success() {
            return Err(format!("cansend {arg} failed"));
        }
    }
    let got = bus
        .receive(Duration::from_secs(2))
        .map_err(|e| e.to_string())?;
    if got != Some(swing) {
        return Err(format!(
            "expected the swing frame (LVDT filtered out), got {got:?}"
        ));
    }
    match BusFrame::decode(&swing) {
        Ok(BusFrame::Swing(s)) if s.encoder_mv == 2500 => {}
        other => return Err(format!("decode: {other:?}")),
    }
    let more = bus
        .receive(Duration::from_millis(200))
        .map_err(|e| e.to_string())?;
    if more.is_some() {
        return Err(format!("filter let through {more:?}"));
    }
    // A truncated frame from cansend is refused by the codec with its reason.
    let st = Command::new("cansend")
        .args(["vcan0", "103#0102"])
        .status()
        .map_err(|e| e.to_string())?;
    if !st.success() {
        return Err("cansend short frame failed".into());
    }
    let short = bus
        .receive(Duration::from_secs(2))
        .map_err(|e| e.to_string())?
        .ok_or("short frame not received")?;
    match BusFrame::decode(&short) {
        Err(can::CanDecodeError::WrongLength {
            len: 2,
            expected: 8,
            ..
        }) => Ok(()),
        other => Err(format!("short frame: {other:?}")),
    }
}

fn safety_core_process_on_vcan0() -> Result<(), String> {
    use ipc_schema::clock::monotonic_ns;
    use ipc_schema::convert::{encode_machine_cycle, MachineCycle};
    use ipc_schema::msg::fault;
    use ipc_schema::transport::{self, Ipc};
    use machine_model::config::MachineConfig;
    let ns = tests::unique_namespace("vm");
    let ipc = Ipc::open("vm-test", &ns).map_err(|e| e.to_string())?;
    let status = transport::safety_status(&ipc)
        .and_then(|t| t.subscriber())
        .map_err(|e| e.to_string())?;
    let mut bus = SocketCanBus::open("vcan0").map_err(|e| e.to_string())?;
    bus.set_filters(&[
        IdFilter::exact(can::id::BRAKE_COMMAND),
        IdFilter::exact(can::id::SAFETY_HEARTBEAT),
    ])
    .map_err(|e| e.to_string())?;
    let core = Command::new(tests::workspace_bin("safety-core"))
        .args([
            "run",
            "--namespace",
            &ns,
            "--can",
            "vcan0",
            "--duration-s",
            "4",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("safety-core: {e}"))?;
    // act as the ECU: machine-state cycles at 100 Hz on vcan0
    let cfg = MachineConfig::thesis_default().map_err(|e| e.to_string())?;
    let cyc = MachineCycle {
        stroke_m: [0.2; 3],
        head_pa: [50e5; 3],
        rod_pa: [10e5; 3],
        swing_rad: 0.5,
        ..Default::default()
    };
    let mut brakes = 0;
    let mut beats = 0;
    let mut fresh_machine = 0;
    let mut counter = 0u8;
    let mut next_ecu = Instant::now();
    let t = Instant::now();
    while (beats < 100 || fresh_machine < 5) && t.elapsed() < Duration::from_secs(30) {
        if Instant::now() >= next_ecu {
            counter = (counter + 1) & 0x0F;
            for f in &encode_machine_cycle(&cfg, counter, &cyc) {
                bus.send(f).map_err(|e| e.to_string())?;
            }
            next_ecu += Duration::from_millis(10);
        }
        if let Some(f) = bus
            .receive(Duration::from_millis(2))
            .map_err(|e| e.to_string())?
        {
            match BusFrame::decode(&f) {
                Ok(BusFrame::Brake(b)) if b.brake => brakes += 1,
                Ok(BusFrame::Heartbeat(_)) => beats += 1,
                other => return Err(format!("unexpected frame {other:?}")),
            }
        }
        while let Some(d) = status.receive(monotonic_ns()).map_err(|e| e.to_string())? {
            if let Ok(s) = d.accepted() {
                if s.fault_reasons & fault::MACHINE_STATE_STALE == 0
                    && s.fault_reasons & fault::MACHINE_STATE_E2E == 0
                {
                    fresh_machine += 1;
                }
            }
        }
    }
    let out = core.wait_with_output().map_err(|e| e.to_string())?;
    let log = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        return Err(format!("safety-core failed:\n{log}"));
    }
    if !log.contains("using socketcan:vcan0") || !log.contains("CAN in the WaitSet") {
        return Err(format!(
            "safety-core did not wait on the SocketCAN fd:\n{log}"
        ));
    }
    if beats < 100 || brakes < 50 {
        return Err(format!(
            "{beats} heartbeats and {brakes} brake frames on vcan0"
        ));
    }
    if fresh_machine < 5 {
        return Err(format!("machine state sent on vcan0 never reached the core ({fresh_machine} fresh statuses):\n{log}"));
    }
    Ok(())
}

fn guest() -> i32 {
    type Case = (&'static str, fn() -> Result<(), String>);
    let tests: [Case; 3] = [
        ("socketcan_to_candump", socketcan_to_candump),
        (
            "cansend_to_socketcan_with_filters",
            cansend_to_socketcan_with_filters,
        ),
        ("safety_core_process_on_vcan0", safety_core_process_on_vcan0),
    ];
    let (mut passed, mut failed) = (0, 0);
    for (name, f) in tests {
        match f() {
            Ok(()) => {
                println!("test {name} ... ok");
                passed += 1;
            }
            Err(e) => {
                println!("test {name} ... FAILED\n{e}");
                failed += 1;
            }
        }
    }
    println!("vcan_vm: {passed} passed, {failed} failed");
    i32::from(failed > 0)
}

fn main() {
    if tests::in_vm() {
        std::process::exit(guest());
    }
    // Host: make sure the process binaries exist, then run this binary inside the VM.
    let _ = tests::workspace_bin("safety-core");
    let exe = std::env::current_exe().expect("current exe");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../hil/vm/run-in-vm.sh");
    println!("vcan_vm: running inside the vcan VM ({script})");
    let status = Command::new(script)
        .arg("--")
        .arg(&exe)
        .status()
        .unwrap_or_else(|e| {
            eprintln!("vcan_vm: cannot run {script}: {e}");
            std::process::exit(2)
        });
    std::process::exit(status.code().unwrap_or(1));
}
