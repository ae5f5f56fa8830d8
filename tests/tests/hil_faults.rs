//! The fault matrix (docs/fault-matrix.md): one `hil run --scenario fault-<name>` per row, the
//! real stack on the simulated machine with one fault injected where it arises (the launcher
//! signals a process; the simulator alters its VLP-16 packets or its ECU's frames). Each test
//! checks the report's verdicts, the fault's own (the reaction timed on the ECU's reception
//! stamps against its bound, the brake held while the fault lasts, nothing before it), and,
//! from the launcher's and the bus's records rather than the verdict code, that the fault did
//! happen as named. One run at a time: each needs both cores.

use serde_json::Value;
use std::sync::Mutex;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Runs `hil run --scenario fault-<name>`; the report, the run's folder and hil's output (the
/// stack's lines as `[process] …`), after checking that every verdict passed and that the
/// fault's verdicts are there.
fn fault_run(name: &str) -> (Value, std::path::PathBuf, String) {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = std::env::temp_dir().join(format!("exc-fault-{name}-{}", std::process::id()));
    let scenario = format!("fault-{name}");
    let tests::HilRun {
        report: v,
        output: text,
        success,
    } = tests::hil_report(&["run", "--can", "shm", "--scenario", &scenario], &out);
    let verdicts = v["verdicts"].as_array().expect("verdicts");
    for x in verdicts {
        assert_ne!(x["outcome"], "fail", "{x}");
    }
    assert!(success, "hil run failed:\n{text}");
    let own: Vec<&Value> = verdicts
        .iter()
        .filter(|x| {
            x["name"]
                .as_str()
                .is_some_and(|n| n.starts_with(&format!("fault {name}:")))
        })
        .collect();
    assert!(own.len() >= 2, "the fault's verdicts: {own:?}");
    assert!(own.iter().all(|x| x["outcome"] == "pass"), "{own:?}");
    (v, out, text)
}

fn process<'a>(v: &'a Value, name: &str) -> &'a Value {
    v["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no process {name}"))
}

fn len(v: &Value) -> usize {
    v.as_array().map_or(0, Vec::len)
}

/// Killed once on purpose, restarted by its policy.
fn killed_and_restarted(v: &Value, name: &str) {
    let p = process(v, name);
    assert_eq!(len(&p["killed_at_s"]), 1, "{p}");
    assert_eq!(p["starts"], 2, "{p}");
}

/// Stopped once on purpose, found hung by the launcher from its heartbeat, restarted.
fn hung_and_replaced(v: &Value, name: &str) {
    let p = process(v, name);
    assert_eq!(len(&p["stopped_at_s"]), 1, "{p}");
    assert_eq!(len(&p["hung_at_s"]), 1, "{p}");
    assert_eq!(p["starts"], 2, "{p}");
}

/// The fault bits of every EMERGENCY episode the simulated ECU saw, or-ed (the reasons on the
/// bus).
fn emergency_fault_bits(v: &Value) -> u64 {
    v["sim"]["emergency"]
        .as_array()
        .expect("episodes")
        .iter()
        .filter_map(|e| e["fault_reasons"].as_u64())
        .fold(0, |a, b| a | b)
}

/// The machine-state frames the simulator logged in `can.log` after `t_unix_s`.
fn machine_frames_after(out: &std::path::Path, t_unix_s: f64) -> Vec<(u32, Vec<u8>)> {
    let log = std::fs::read_to_string(out.join("can.log")).expect("can.log");
    log.lines()
        .filter_map(|l| cloud_io::candump::parse_line(l).ok())
        .filter(|l| l.t_s > t_unix_s && (0x100..=0x103).contains(&l.id))
        .map(|l| (l.id, l.data))
        .collect()
}

/// The simulator's injection on `can.log`'s wall clock: the injection's monotonic stamp less
/// the simulation's start (both in `sim.json`), added to the log's first line (the first ECU
/// cycle, 10 ms after the start: the callers leave 20 ms of margin).
fn injected_unix_s(v: &Value, out: &std::path::Path) -> f64 {
    let log = std::fs::read_to_string(out.join("can.log")).expect("can.log");
    let first = log
        .lines()
        .find_map(|l| cloud_io::candump::parse_line(l).ok())
        .expect("a frame")
        .t_s;
    let at_s = v["sim"]["fault_injected_ns"].as_u64().expect("injected") as f64 * 1e-9
        - v["sim"]["start_monotonic_ns"].as_u64().expect("start") as f64 * 1e-9;
    first + at_s
}

#[test]
fn perception_killed_brakes_within_its_bound() {
    let (v, _, _) = fault_run("perception-killed");
    killed_and_restarted(&v, "perception");
}

#[test]
fn perception_hung_brakes_within_its_bound_and_is_replaced() {
    let (v, _, _) = fault_run("perception-hung");
    hung_and_replaced(&v, "perception");
}

#[test]
fn safety_core_killed_trips_the_ecu_watchdog() {
    let (v, _, _) = fault_run("safety-core-killed");
    killed_and_restarted(&v, "safety-core");
    assert!(len(&v["sim"]["watchdog_trips_s"]) >= 1);
}

#[test]
fn safety_core_hung_trips_the_ecu_watchdog_and_is_replaced() {
    let (v, _, _) = fault_run("safety-core-hung");
    hung_and_replaced(&v, "safety-core");
    assert!(len(&v["sim"]["watchdog_trips_s"]) >= 1);
}

#[test]
fn mapping_killed_leaves_safety_unaffected() {
    let (v, _, _) = fault_run("mapping-killed");
    killed_and_restarted(&v, "mapping");
    assert_eq!(v["sim"]["emergency_episodes"], 0);
}

#[test]
fn lidar_stopped_brakes_and_holds() {
    let (v, _, _) = fault_run("lidar-stopped");
    // the sensor really went silent: packets for about the 5 s before the fault only
    let sent = v["sim"]["lidar_packets"].as_u64().expect("packets");
    let per_s = 1e6 / (24.0 * 55.296);
    assert!(
        (sent as f64) < 5.5 * per_s,
        "{sent} packets sent in a 9 s run"
    );
}

#[test]
fn lidar_frozen_time_brakes_and_holds() {
    let (v, _, _) = fault_run("lidar-frozen-time");
    // the sensor kept sending: the refusal is perception's sweep check, not silence
    let sent = v["sim"]["lidar_packets"].as_u64().expect("packets");
    let per_s = 1e6 / (24.0 * 55.296);
    assert!(
        (sent as f64) > 8.0 * per_s,
        "{sent} packets sent in a 9 s run"
    );
}

/// The simulator's send stamps (`lidar_tx_ns.bin`: u64 little-endian, CLOCK_MONOTONIC ns).
fn lidar_send_stamps_ns(out: &std::path::Path) -> Vec<u64> {
    std::fs::read(out.join("lidar_tx_ns.bin"))
        .expect("lidar_tx_ns.bin")
        .chunks_exact(8)
        .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect()
}

#[test]
fn lidar_late_brakes_and_holds() {
    let (v, out, _) = fault_run("lidar-late");
    // the link held the packets: one gap of the 300 ms delay (plus a packet's 1.3 ms) where the
    // first late one waited, none elsewhere over a few ms, and the stream went on after it
    let t = lidar_send_stamps_ns(&out);
    let gaps_ms: Vec<f64> = t.windows(2).map(|w| (w[1] - w[0]) as f64 / 1e6).collect();
    let long: Vec<f64> = gaps_ms.iter().copied().filter(|g| *g > 100.0).collect();
    assert_eq!(long.len(), 1, "gaps over 100 ms: {long:?}");
    assert!((295.0..=310.0).contains(&long[0]), "{long:?}");
    let per_s = 1e6 / (24.0 * 55.296);
    assert!((t.len() as f64) > 8.0 * per_s, "{} packets sent", t.len());
    assert!(v["sim"]["emergency_episodes"].as_u64().expect("episodes") >= 1);
}

#[test]
fn lidar_reordered_withholds_the_lists_and_brakes() {
    let (v, _, text) = fault_run("lidar-reordered");
    // the swapped packets reached perception, were refused as going back, and it said it
    // withholds its lists
    let perception = |needle: &str| {
        text.lines()
            .any(|l| l.starts_with("[perception]") && l.contains(needle))
    };
    assert!(perception("sensor time went back"), "no backward refusal");
    assert!(perception("detection lists withheld"), "no withholding");
    assert!(v["sim"]["emergency_episodes"].as_u64().expect("episodes") >= 1);
}

#[test]
fn lidar_duplicated_leaves_safety_unaffected() {
    let (v, _, text) = fault_run("lidar-duplicated");
    // the copies reached perception and were refused as repeats (its log names the fault)
    assert!(
        text.lines()
            .any(|l| l.starts_with("[perception]") && l.contains("sensor time stalled")),
        "no refusal of a repeated packet in perception's lines"
    );
    assert_eq!(v["sim"]["emergency_episodes"], 0);
}

#[test]
fn machine_state_stopped_brakes_and_holds() {
    let (v, out, _) = fault_run("machine-state-stopped");
    let t = injected_unix_s(&v, &out);
    // a frame or two of the injection's own cycle may precede it by its stamp
    assert!(machine_frames_after(&out, t + 0.02).is_empty());
}

#[test]
fn machine_state_bad_crc_brakes_and_holds() {
    let (v, out, _) = fault_run("machine-state-bad-crc");
    let t = injected_unix_s(&v, &out);
    let after = machine_frames_after(&out, t + 0.02);
    assert!(after.len() > 100);
    let bad = after
        .iter()
        .filter(|(id, d)| {
            let f = ipc_schema::can::RawFrame::new(*id, d.as_slice().try_into().expect("8"));
            ipc_schema::can::BusFrame::decode(&f).is_err()
        })
        .count();
    assert_eq!(
        bad,
        after.len(),
        "every frame after the fault fails its CRC"
    );
}

#[test]
fn machine_state_counter_repeated_brakes_and_holds() {
    let (v, out, _) = fault_run("machine-state-counter-repeated");
    let t = injected_unix_s(&v, &out);
    let after = machine_frames_after(&out, t + 0.02);
    let counters: std::collections::BTreeSet<u8> = after.iter().map(|(_, d)| d[1] & 0x0F).collect();
    assert_eq!(
        counters.len(),
        1,
        "one alive counter repeated: {counters:?}"
    );
}

/// The thesis machine's LVDTs read 0-5 V over their whole 500 mm (table 3.4), so a broken wire
/// at 0 V is a valid reading (a retracted boom); the safety core sees it as a stroke jumping
/// faster than a cylinder moves (`safety.freshness.stroke_rate_max_m_s`) and latches the fault.
#[test]
fn lvdt_broken_brakes_and_holds() {
    let (v, _, _) = fault_run("lvdt-broken");
    // the reason on the bus: MACHINE_STATE_IMPLAUSIBLE in the EMERGENCY episode's fault bits
    let bits = emergency_fault_bits(&v);
    assert_ne!(
        bits & u64::from(ipc_schema::msg::fault::MACHINE_STATE_IMPLAUSIBLE),
        0,
        "fault bits {bits:#x}"
    );
}

#[test]
fn can_babbler_leaves_safety_unaffected() {
    let (v, out, _) = fault_run("can-babbler");
    // the bus's own record: the babbling id at its 4,000 frames a second from the injection on
    // (the run ends 4 s after it; the ECU's frames go on beside it)
    let t = injected_unix_s(&v, &out);
    let log = std::fs::read_to_string(out.join("can.log")).expect("can.log");
    let lines: Vec<_> = log
        .lines()
        .filter_map(|l| cloud_io::candump::parse_line(l).ok())
        .filter(|l| l.t_s > t + 0.02)
        .collect();
    let span_s = lines.last().expect("frames after").t_s - (t + 0.02);
    let babble = lines.iter().filter(|l| l.id == 0x001).count() as f64;
    assert!(
        (babble / span_s - 4000.0).abs() < 400.0,
        "{babble} babbling frames in {span_s:.2} s"
    );
    assert!(lines.iter().any(|l| l.id == 0x100));
    assert_eq!(v["sim"]["emergency_episodes"], 0);
}

/// A detection-list row: the faulty perception ran in perception's place, and safety-core —
/// whose checks the defect is aimed at — refused its lists for the defect's own reason (its log
/// line), with the fault bit of that check in the EMERGENCY episodes' reasons on the bus.
fn detection_row(name: &str, refusal: &str, fault_bit: u32) {
    let (v, out, text) = fault_run(name);
    assert!(
        out.join("fault-injected.txt").exists(),
        "the faulty perception wrote no injection time"
    );
    let refused: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("[safety-core]") && l.contains("detections rejected"))
        // the log budget's sums ("… more in the last second") name no reason
        .filter(|l| !l.contains("more in the last second"))
        .collect();
    assert!(
        !refused.is_empty() && refused.iter().all(|l| l.contains(refusal)),
        "safety-core's refusals (each should name {refusal:?}): {refused:#?}"
    );
    let bits = emergency_fault_bits(&v);
    assert_ne!(bits & u64::from(fault_bit), 0, "fault bits {bits:#x}");
}

#[test]
fn detections_not_finite_are_refused_and_brake() {
    detection_row(
        "detections-not-finite",
        "boxes.x_m[0] is not finite",
        ipc_schema::msg::fault::INPUT_INVALID,
    );
}

#[test]
fn detections_of_another_schema_are_refused_and_brake() {
    detection_row(
        "detections-wrong-schema",
        &format!(
            "VERSION-ERROR (schema v{} received, v{} expected",
            ipc_schema::SCHEMA_VERSION + 1,
            ipc_schema::SCHEMA_VERSION
        ),
        ipc_schema::msg::fault::DETECTIONS_E2E,
    );
}

#[test]
fn detections_over_capacity_are_refused_and_brake() {
    detection_row(
        "detections-over-capacity",
        &format!(
            "count {} exceeds the capacity {}",
            ipc_schema::msg::DETECTION_CAPACITY + 1,
            ipc_schema::msg::DETECTION_CAPACITY
        ),
        ipc_schema::msg::fault::INPUT_INVALID,
    );
}

#[test]
fn detections_from_the_future_are_refused_and_brake() {
    // stamped 1 s ahead, read within a few ms: an age of -0.99… s
    detection_row(
        "detections-future-validity",
        "STALE (age -99",
        ipc_schema::msg::fault::DETECTIONS_E2E,
    );
}

#[test]
fn detections_from_the_far_past_are_refused_and_brake() {
    // stamped 10 s back: an age of 10.0… s
    detection_row(
        "detections-past-validity",
        "STALE (age 100",
        ipc_schema::msg::fault::DETECTIONS_E2E,
    );
}
