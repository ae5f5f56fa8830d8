//! The real process binaries together: the launcher starts, supervises, restarts and stops
//! them; safety-core fails towards BRAKE on missing, corrupt or out-of-sequence inputs and
//! keeps its heartbeat on the bus.
use ipc_schema::bus::shm::ShmCanBus;
use ipc_schema::bus::CanBus;
use ipc_schema::can::{self, BusFrame};
use ipc_schema::clock::monotonic_ns;
use ipc_schema::convert::{encode_machine_cycle, MachineCycle};
use ipc_schema::msg::{fault, ProcessKind, SafetyStatus};
use ipc_schema::transport::{self, Ipc, TopicSubscriber};
use machine_model::config::MachineConfig;
use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn latest_status(sub: &TopicSubscriber<SafetyStatus>) -> Option<SafetyStatus> {
    let mut last = None;
    while let Some(d) = sub.receive(monotonic_ns()).expect("receive") {
        match d.accepted() {
            Ok(s) => last = Some(*s),
            Err(e) => eprintln!("status rejected: {e}"),
        }
    }
    last
}

#[test]
fn launcher_runs_restarts_and_stops_the_real_processes() {
    let ns = tests::unique_namespace("stack");
    let ipc = Ipc::open("test", &ns).expect("node");
    let hb = transport::heartbeat(&ipc).unwrap().subscriber().unwrap();
    // the recorder writes runs/run.mcap below the launcher's working directory
    let cwd = std::env::temp_dir().join(format!("exc-stack-{ns}"));
    std::fs::create_dir_all(&cwd).expect("working directory");
    let launcher = Command::new(tests::workspace_bin("launcher"))
        .current_dir(&cwd)
        .args([
            "--namespace",
            &ns,
            "--can",
            "shm:vcan0",
            "--config",
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../machine-model/config/machine.toml"
            ),
            "--duration",
            "30",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the launcher");
    // Heartbeats from all four processes, with their pids.
    let mut pids: BTreeMap<u8, u32> = BTreeMap::new();
    let start = Instant::now();
    while pids.len() < 4 && start.elapsed() < Duration::from_secs(20) {
        while let Some(d) = hb.receive(monotonic_ns()).expect("receive") {
            if let Ok(m) = d.accepted() {
                pids.insert(m.process, m.pid);
            }
        }
        hb.wait(Duration::from_millis(50));
    }
    for k in [
        ProcessKind::Recorder,
        ProcessKind::SafetyCore,
        ProcessKind::Perception,
        ProcessKind::Mapping,
    ] {
        assert!(
            pids.contains_key(&(k as u8)),
            "no heartbeat from {k:?}: {pids:?}"
        );
    }
    // SIGKILL safety-core: the launcher restarts it (policy `always`), with a new pid.
    let old = pids[&(ProcessKind::SafetyCore as u8)];
    let pid = rustix::process::Pid::from_raw(old as i32).expect("pid");
    rustix::process::kill_process(pid, rustix::process::Signal::KILL).expect("kill");
    let start = Instant::now();
    let mut new_pid = None;
    while new_pid.is_none() && start.elapsed() < Duration::from_secs(20) {
        while let Some(d) = hb.receive(monotonic_ns()).expect("receive") {
            if let Ok(m) = d.accepted() {
                if m.process == ProcessKind::SafetyCore as u8 && m.pid != old {
                    new_pid = Some(m.pid);
                }
            }
        }
        hb.wait(Duration::from_millis(50));
    }
    assert!(new_pid.is_some(), "safety-core was not restarted");
    // SIGTERM the launcher: everything stops cleanly and quickly.
    let lpid = rustix::process::Pid::from_raw(launcher.id() as i32).expect("pid");
    rustix::process::kill_process(lpid, rustix::process::Signal::TERM).expect("term");
    let t = Instant::now();
    let out = launcher.wait_with_output().expect("wait");
    assert!(
        t.elapsed() < Duration::from_secs(10),
        "shutdown took {:?}",
        t.elapsed()
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "launcher failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("safety-core: started 2x"), "{stdout}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr
            .lines()
            .any(|l| l.starts_with("[perception] ") && l.contains("listening for VLP-16 data")),
        "child logs are forwarded with a prefix:\n{stderr}"
    );
    for name in ["recorder", "safety-core", "perception", "mapping"] {
        assert!(
            stdout
                .lines()
                .any(|l| l.starts_with(&format!("{name}: ")) && l.ends_with("final exit status 0")),
            "{name} did not exit cleanly:\n{stdout}"
        );
    }
    // the recorder closed its file: MCAP's magic at both ends (the summary is written last)
    let mcap = std::fs::read(cwd.join("runs/run.mcap")).expect("runs/run.mcap");
    let magic = b"\x89MCAP0\r\n";
    assert!(
        mcap.starts_with(magic) && mcap.ends_with(magic),
        "{} bytes",
        mcap.len()
    );
    let _ = std::fs::remove_dir_all(&cwd);
    // no process left behind
    for p in pids.values().chain(new_pid.iter()) {
        let pid = rustix::process::Pid::from_raw(*p as i32).expect("pid");
        assert!(
            rustix::process::test_kill_process(pid).is_err(),
            "pid {p} still alive"
        );
    }
}

#[test]
fn safety_core_brakes_on_stale_corrupt_and_jumping_machine_state() {
    let ns = tests::unique_namespace("safe");
    let ipc = Ipc::open("test", &ns).expect("node");
    let status = transport::safety_status(&ipc)
        .unwrap()
        .subscriber()
        .unwrap();
    let mut ecu = ShmCanBus::open("vcan0", &ns).expect("bus");
    let core = Command::new(tests::workspace_bin("safety-core"))
        .args([
            "run",
            "--namespace",
            &ns,
            "--can",
            "shm:vcan0",
            "--duration-s",
            "20",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start safety-core");
    let cfg = MachineConfig::thesis_default().expect("cfg");
    let mut counter = 0u8;
    // the boom's LVDT: 0.2 m, or 0 V (a broken wire: a stroke of 0) from phase 7 on
    let boom_broken = std::cell::Cell::new(false);
    let mut send_cycle = |ecu: &mut ShmCanBus, corrupt: bool, skip: u8| {
        counter = (counter + 1 + skip) & 0x0F;
        let boom_m = if boom_broken.get() { 0.0 } else { 0.2 };
        let cyc = MachineCycle {
            stroke_m: [boom_m, 0.2, 0.2],
            head_pa: [50e5; 3],
            rod_pa: [10e5; 3],
            swing_rad: 0.5,
            ..Default::default()
        };
        let mut frames = encode_machine_cycle(&cfg, counter, &cyc);
        if corrupt {
            frames[2].data[3] ^= 0x40;
        }
        for f in &frames {
            ecu.send(f).expect("send");
        }
    };
    // Phase 1: nothing sent: the core brakes for stale machine state, and says so on the bus.
    let mut seen_brake = 0;
    let mut seen_hb = 0;
    let t = Instant::now();
    while (seen_brake < 20 || seen_hb < 20) && t.elapsed() < Duration::from_secs(20) {
        if let Some(f) = ecu.receive(Duration::from_millis(50)).expect("rx") {
            match BusFrame::decode(&f) {
                Ok(BusFrame::Brake(b)) => {
                    assert!(b.brake);
                    assert_eq!(b.level, 2);
                    seen_brake += 1;
                }
                Ok(BusFrame::Heartbeat(_)) => seen_hb += 1,
                other => panic!("unexpected frame from safety-core: {other:?}"),
            }
        }
    }
    assert!(
        seen_brake >= 20 && seen_hb >= 20,
        "brake {seen_brake}, heartbeat {seen_hb}"
    );
    let s = latest_status(&status).expect("status");
    assert_ne!(
        s.fault_reasons & fault::MACHINE_STATE_STALE,
        0,
        "{:#x}",
        s.fault_reasons
    );
    assert_eq!(s.brake_request, 1);

    // Phase 2: valid cycles at 100 Hz: machine state is fresh (detections still stale).
    let run = |ecu: &mut ShmCanBus, send: &mut dyn FnMut(&mut ShmCanBus), ms: u64| {
        let t = Instant::now();
        while t.elapsed() < Duration::from_millis(ms) {
            send(ecu);
            std::thread::sleep(Duration::from_millis(10));
            while ecu.receive(Duration::ZERO).expect("rx").is_some() {}
        }
    };
    run(&mut ecu, &mut |e| send_cycle(e, false, 0), 300);
    let s = latest_status(&status).expect("status");
    assert_eq!(
        s.fault_reasons & (fault::MACHINE_STATE_STALE | fault::MACHINE_STATE_E2E),
        0,
        "{:#x}",
        s.fault_reasons
    );
    assert_ne!(s.fault_reasons & fault::DETECTIONS_STALE, 0);
    assert_eq!(s.brake_request, 1, "no analysis yet: still BRAKE");

    // Phase 3: one corrupt frame (CRC) → MACHINE_STATE_E2E.
    send_cycle(&mut ecu, true, 0);
    std::thread::sleep(Duration::from_millis(40));
    let s = latest_status(&status).expect("status");
    assert_ne!(
        s.fault_reasons & fault::MACHINE_STATE_E2E,
        0,
        "CRC error not reported: {:#x}",
        s.fault_reasons
    );

    // Phase 4: fault released after the hold time with valid frames, then a counter jump.
    run(&mut ecu, &mut |e| send_cycle(e, false, 0), 400);
    let s = latest_status(&status).expect("status");
    assert_eq!(
        s.fault_reasons & fault::MACHINE_STATE_E2E,
        0,
        "{:#x}",
        s.fault_reasons
    );
    send_cycle(&mut ecu, false, 7);
    std::thread::sleep(Duration::from_millis(40));
    let s = latest_status(&status).expect("status");
    assert_ne!(
        s.fault_reasons & fault::MACHINE_STATE_E2E,
        0,
        "counter jump not reported: {:#x}",
        s.fault_reasons
    );

    // Phase 5: machine state stops: stale again within 30 ms + a cycle.
    std::thread::sleep(Duration::from_millis(200));
    let s = latest_status(&status).expect("status");
    assert_ne!(s.fault_reasons & fault::MACHINE_STATE_STALE, 0);

    // Phase 6: a second of corrupt cycles (100 refusals): braked, and logged within the
    // budget (five lines a second, the rest summed up), checked in the log below.
    run(&mut ecu, &mut |e| send_cycle(e, true, 0), 1_000);
    let s = latest_status(&status).expect("status");
    assert_ne!(s.fault_reasons & fault::MACHINE_STATE_E2E, 0);

    // Phase 7: valid again, then the boom's LVDT wire breaks (0 V: a stroke of 0, a valid
    // reading of a 0-5 V transducer, 0.2 m from the last in 10 ms): MACHINE_STATE_IMPLAUSIBLE,
    // latched while the broken transducer keeps reading a steady 0.
    run(&mut ecu, &mut |e| send_cycle(e, false, 0), 300);
    let s = latest_status(&status).expect("status");
    assert_eq!(s.fault_reasons & fault::MACHINE_STATE_IMPLAUSIBLE, 0);
    boom_broken.set(true);
    run(&mut ecu, &mut |e| send_cycle(e, false, 0), 500);
    let s = latest_status(&status).expect("status");
    assert_ne!(
        s.fault_reasons & fault::MACHINE_STATE_IMPLAUSIBLE,
        0,
        "the broken LVDT is not seen: {:#x}",
        s.fault_reasons
    );
    assert_eq!(s.brake_request, 1);

    let pid = rustix::process::Pid::from_raw(core.id() as i32).expect("pid");
    rustix::process::kill_process(pid, rustix::process::Signal::TERM).expect("term");
    let out = core.wait_with_output().expect("wait");
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains("CRC-8"),
        "the CRC error is logged with its reason:\n{log}"
    );
    assert!(
        log.contains("alive counter"),
        "the counter jump is logged:\n{log}"
    );
    assert!(
        log.contains("the boom stroke changed faster than"),
        "the broken LVDT is named:\n{log}"
    );
    // about 160 refusals (phases 3, 4, 6 and 7's latched cycles), a few lines each second
    let lines = log.lines().filter(|l| l.contains("machine state:")).count();
    let summed: u64 = log
        .lines()
        .filter_map(|l| {
            l.split("machine state: ")
                .nth(1)?
                .split(" more refusals")
                .next()?
                .parse::<u64>()
                .ok()
        })
        .sum();
    assert!(lines <= 30, "{lines} lines for the refusals:\n{log}");
    assert!(summed >= 100, "refusals summed up: {summed}\n{log}");
    let _ = can::id::BRAKE_COMMAND;
}

/// Waits up to `within` for heartbeats naming `want` processes, with their pids (the latest
/// per process).
fn heartbeat_pids(
    hb: &TopicSubscriber<ipc_schema::msg::Heartbeat>,
    want: &[ProcessKind],
    not: &[u32],
    within: Duration,
) -> BTreeMap<u8, u32> {
    let mut pids: BTreeMap<u8, u32> = BTreeMap::new();
    let start = Instant::now();
    while start.elapsed() < within {
        while let Some(d) = hb.receive(monotonic_ns()).expect("receive") {
            if let Ok(m) = d.accepted() {
                if !not.contains(&m.pid) {
                    pids.insert(m.process, m.pid);
                }
            }
        }
        if want.iter().all(|k| pids.contains_key(&(*k as u8))) {
            break;
        }
        hb.wait(Duration::from_millis(50));
    }
    pids
}

fn alive(pid: u32) -> bool {
    rustix::process::Pid::from_raw(pid as i32)
        .is_some_and(|p| rustix::process::test_kill_process(p).is_ok())
}

/// Issue 22, supervision: a hung perception (SIGSTOP: alive, silent) is killed and restarted by
/// the launcher, which reads the heartbeats; when the launcher itself is SIGKILLed, its children
/// stop (they used to run on as orphans), and a new launch in the same namespace starts.
#[test]
fn a_hung_process_is_restarted_and_the_children_die_with_the_launcher() {
    let ns = tests::unique_namespace("hung");
    let ipc = Ipc::open("test", &ns).expect("node");
    let hb = transport::heartbeat(&ipc).unwrap().subscriber().unwrap();
    let cwd = std::env::temp_dir().join(format!("exc-hung-{ns}"));
    std::fs::create_dir_all(&cwd).expect("working directory");
    let launch = |duration: &str| {
        Command::new(tests::workspace_bin("launcher"))
            .current_dir(&cwd)
            .args([
                "--namespace",
                &ns,
                "--can",
                "shm:vcan0",
                "--duration",
                duration,
            ])
            .arg("--config")
            .arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../machine-model/config/machine.toml"
            ))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the launcher")
    };
    let all = [
        ProcessKind::Recorder,
        ProcessKind::SafetyCore,
        ProcessKind::Perception,
        ProcessKind::Mapping,
    ];
    let mut launcher = launch("60");
    let pids = heartbeat_pids(&hb, &all, &[], Duration::from_secs(30));
    assert_eq!(pids.len(), 4, "{pids:?}");
    let stopped = pids[&(ProcessKind::Perception as u8)];
    let pid = rustix::process::Pid::from_raw(stopped as i32).expect("pid");
    rustix::process::kill_process(pid, rustix::process::Signal::STOP).expect("SIGSTOP");
    let t = Instant::now();
    // its 1 s heartbeat timeout, 0.5 s restart delay, its start-up
    let after = heartbeat_pids(
        &hb,
        &[ProcessKind::Perception],
        &[stopped],
        Duration::from_secs(20),
    );
    let restarted = *after
        .get(&(ProcessKind::Perception as u8))
        .unwrap_or_else(|| panic!("perception was not restarted: {after:?}"));
    eprintln!("hung perception replaced after {:?}", t.elapsed());
    assert!(
        !alive(stopped),
        "the hung perception {stopped} is still there"
    );
    // SIGKILL the launcher: nothing of it may stay
    let children: Vec<u32> = pids
        .iter()
        .filter(|(k, _)| **k != ProcessKind::Perception as u8)
        .map(|(_, p)| *p)
        .chain([restarted])
        .collect();
    launcher.kill().expect("SIGKILL the launcher");
    let _ = launcher.wait();
    let t = Instant::now();
    while children.iter().any(|p| alive(*p)) && t.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let left: Vec<_> = children.iter().filter(|p| alive(**p)).collect();
    assert!(
        left.is_empty(),
        "orphans after the launcher's death: {left:?}"
    );
    // a new launch in the same namespace runs and ends cleanly
    let again = launch("4").wait_with_output().expect("second launch");
    let stdout = String::from_utf8_lossy(&again.stdout);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stdout}\n{stderr}");
    assert!(!stderr.contains("ExceedsMaxSupported"), "{stderr}");
    for name in ["recorder", "safety-core", "perception", "mapping"] {
        assert!(
            stdout
                .lines()
                .any(|l| l.starts_with(&format!("{name}: started 1x"))),
            "{name}:\n{stdout}"
        );
    }
    let _ = std::fs::remove_dir_all(&cwd);
}
