//! Hardware-in-the-loop scenarios: `hil run` starts the real perception, safety-core and
//! mapping processes and the simulator (machine + ECU on the CAN bus, VLP-16 on UDP, stereo on
//! iceoryx2) and writes `report.json`; these tests check the report's verdicts and the facts
//! behind them. They use the shared-memory CAN bus (this host has no kernel CAN); the same
//! runs on vcan0 are `hil run --vm`. One scenario at a time: each one needs both cores.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn out_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("exc-hil-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Runs `hil run` and returns the report and the process output.
fn hil_run(tag: &str, args: &[&str]) -> (Value, String, PathBuf) {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = out_dir(tag);
    let mut all = vec!["run", "--can", "shm"];
    all.extend_from_slice(args);
    let tests::HilRun {
        report: v,
        output: text,
        success,
    } = tests::hil_report(&all, &out);
    assert!(
        success,
        "hil run failed (verdicts: {}); output tail:\n{}",
        v["verdicts"],
        tail(&text)
    );
    (v, text, out)
}

fn tail(s: &str) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(40)..].join("\n")
}

fn verdicts_pass(v: &Value) {
    let vs = v["verdicts"].as_array().expect("verdicts");
    assert!(!vs.is_empty());
    for x in vs {
        assert_ne!(x["outcome"], "fail", "{x}");
    }
}

fn verdict<'a>(v: &'a Value, name_part: &str) -> &'a Value {
    v["verdicts"]
        .as_array()
        .expect("verdicts")
        .iter()
        .find(|x| x["name"].as_str().is_some_and(|n| n.contains(name_part)))
        .unwrap_or_else(|| panic!("no verdict {name_part:?} in {}", v["verdicts"]))
}

fn actor<'a>(v: &'a Value, name_part: &str) -> &'a Value {
    v["sim"]["actors"]
        .as_array()
        .expect("actors")
        .iter()
        .find(|a| a["name"].as_str().is_some_and(|n| n.contains(name_part)))
        .unwrap_or_else(|| panic!("no actor {name_part:?}"))
}

/// The CAN log is candump -L: `(sec.usec) IFACE ID#DATA`, every line.
fn check_candump(path: &Path) -> usize {
    let log = std::fs::read_to_string(path).expect("can.log");
    let mut n = 0;
    for line in log.lines() {
        let parts: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(parts.len(), 3, "{line}");
        assert!(
            parts[0].starts_with('(') && parts[0].ends_with(')'),
            "{line}"
        );
        let (id, data) = parts[2].split_once('#').expect("ID#DATA");
        assert_eq!(id.len(), 3, "{line}");
        assert_eq!(data.len(), 16, "{line}");
        n += 1;
    }
    n
}

/// EMERGENCY episodes with at least one frame for a hazard (not a fault reaction).
fn hazard_episodes(v: &Value) -> usize {
    v["sim"]["emergency"]
        .as_array()
        .expect("emergency episodes")
        .iter()
        .filter(|e| e["hazard_frames"].as_u64().expect("hazard frames") > 0)
        .count()
}

/// Fig. 6.2-6.6, the default scenario: the worker walking into the swing is braked for before
/// contact with clearance to spare, the prediction says EMERGENCY while the current state is
/// still SAFE, and the objects beyond the maximum working area are never rated. Against the
/// ground truth: one track id per actor, no false track, the slow walker D within 10 cm RMS,
/// one EMERGENCY episode while C stands in the path, and the release within a second of C
/// leaving (never before).
#[test]
fn multi_object_brakes_for_the_worker_walking_into_the_swing() {
    let (v, _, out) = hil_run("multi", &["--scenario", "multi-object"]);
    verdicts_pass(&v);
    let c = actor(&v, "C worker");
    assert!(c["contact_s"].is_null(), "{c}");
    assert!(
        c["min_clearance_m"].as_f64().expect("clearance") >= 0.5,
        "{c}"
    );
    assert!(v["sim"]["first_emergency_s"].as_f64().is_some());
    assert_eq!(verdict(&v, "A vehicle")["outcome"], "pass");
    assert_eq!(verdict(&v, "B worker")["outcome"], "pass");
    assert_eq!(verdict(&v, "current SAFE")["outcome"], "pass");
    for name in [
        "no more false confirmed tracks",
        "one confirmed track id per actor",
        "D worker (behind): position error RMS",
        "EMERGENCY episodes for a hazard after start-up",
        "released within 1 s of a restart becoming safe",
    ] {
        assert_eq!(
            verdict(&v, name)["outcome"],
            "pass",
            "{}",
            verdict(&v, name)
        );
    }
    // one EMERGENCY episode for the hazard; any other is a fault reaction to a stall the
    // simulator saw itself (its verdict above)
    assert_eq!(hazard_episodes(&v), 1, "{}", v["sim"]);
    let tr = &v["tracking"];
    for a in tr["actors"].as_array().expect("actors") {
        assert_eq!(a["track_ids"].as_array().map(Vec::len), Some(1), "{a}");
        assert_eq!(a["category"], "detected", "{a}");
    }
    let holds = tr["holds"].as_array().expect("holds");
    assert_eq!(holds.len(), 1, "{holds:?}");
    let (safe, released) = (
        holds[0]["restart_safe_s"].as_f64().expect("restart safe"),
        holds[0]["released_s"].as_f64().expect("released"),
    );
    assert!(released - safe <= 1.0 && released > 10.0, "{holds:?}");
    // all four objects were tracked
    assert!(
        v["safety"]["max_tracks"].as_u64().expect("tracks") >= 4,
        "{}",
        v["safety"]
    );
    // the real-rate sensor: ~754 packets/s over 20 s
    let packets = v["sim"]["lidar_packets"].as_u64().expect("packets");
    assert!(packets > 14_000, "{packets}");
    // the bus log holds every frame both ways, in candump format
    let frames = check_candump(&out.join("can.log"));
    let sent = v["sim"]["frames_sent"].as_u64().expect("sent") as usize;
    let rx = v["sim"]["frames_received"].as_u64().expect("rx") as usize;
    assert_eq!(frames, sent + rx);
    assert!(out.join("tracks.csv").is_file() && out.join("timeline.csv").is_file());
    // plots as PNG
    let plots = v["plots"].as_array().expect("plots");
    for name in ["latency.png", "tracks.png", "top_view.png"] {
        assert!(plots.iter().any(|p| p == name), "{name} not in {plots:?}");
        let bytes = std::fs::read(out.join(name)).expect("png");
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name}");
    }
    // the latency chain: every stage measured on most detection lists, in order
    let lat = &v["latency"];
    let chains = lat["chains"].as_u64().expect("chains");
    assert!(chains > 1000, "{lat}");
    assert!(
        lat["unmatched"].as_u64().expect("unmatched") < chains / 10,
        "{lat}"
    );
    let stages = lat["stages"].as_array().expect("stages");
    // packet sent → published → safety received → brake written → ECU received, and end to end
    assert_eq!(stages.len(), 5, "{lat}");
    assert!(
        stages[0]["stage"]
            .as_str()
            .is_some_and(|n| n.starts_with("packet sent")),
        "{lat}"
    );
    for s in stages {
        assert_eq!(s["count"].as_u64(), Some(chains), "{s}");
        let (min, p50, max) = (
            s["min_us"].as_f64().expect("min"),
            s["p50_us"].as_f64().expect("p50"),
            s["max_us"].as_f64().expect("max"),
        );
        assert!(min <= p50 && p50 <= max, "{s}");
    }
    // the objects' passes timed from their last return to the brake (the figures are the
    // bench's; here: every pass of every actor within range has its box)
    let obj = &lat["object"];
    assert!(obj["matched"].as_u64().expect("matched") > 500, "{obj}");
    assert!(
        obj["unmatched"].as_u64().expect("unmatched")
            < obj["matched"].as_u64().expect("matched") / 20,
        "{obj}"
    );
}

/// Issue 21, the recorder: the run folder's `run.mcap`, read by Foxglove's Python `mcap`
/// package (chunk CRCs validated) in `tests/python/read_mcap.py`, holds every topic that had a
/// publisher and the CAN frames; each payload's own CRC holds; every producer's sequence
/// numbers are contiguous (nothing published was lost: the publishers' count, not the
/// recorder's); the summary's counts and the recorder's report agree with what was read.
fn check_recording(out: &Path) {
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let schemas = std::env::var("FOXGLOVE_SCHEMAS").unwrap_or_else(|_| {
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../target/foxglove-schemas.json"
        )
        .into()
    });
    assert!(
        Path::new(&schemas).is_file(),
        "no {schemas}: Foxglove's JSON Schemas from npm, which scripts/test.sh fetches (npm pack @foxglove/schemas@2.1.0)"
    );
    let mcap = out.join("run.mcap");
    let dbc = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../ipc-schema/can/excavator.dbc"
    );
    let o = Command::new(&python)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/python/read_mcap.py"))
        .arg(&mcap)
        .arg(&schemas)
        .arg(dbc)
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run {python}: {e} (the README's test command installs `mcap`)")
        });
    assert!(
        o.status.success(),
        "read_mcap.py on {} failed:\n{}",
        mcap.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    let read: Value = serde_json::from_slice(&o.stdout).expect("read_mcap.py prints JSON");
    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("recorder.json")).expect("recorder.json"),
    )
    .expect("recorder.json is JSON");
    let topics = read["topics"].as_object().expect("topics");
    for topic in [
        "lidar_packets",
        "lidar_cloud",
        "detections",
        "safety_status",
        "stereo_cloud",
        "map_report",
        "mapping_inputs",
        "log",
        "heartbeat",
        "can",
    ] {
        let t = &topics
            .get(topic)
            .unwrap_or_else(|| panic!("no {topic} in {read}"));
        assert!(t["count"].as_u64().expect("count") > 0, "{topic}: {t}");
        assert_eq!(t["bad_crc"], 0, "{topic}: {t}");
        for (source, st) in t["streams"].as_object().expect("streams") {
            assert_eq!(st["gaps"], 0, "{topic} from source {source}: {st}");
        }
        assert_eq!(read["summary_counts"][topic], t["count"], "{topic}");
    }
    // every process of the stack forwards its log lines (perception, safety-core, mapping,
    // recorder: a sequence each)
    let log_sources = topics["log"]["streams"].as_object().expect("log streams");
    assert!(log_sources.len() >= 4, "{:?}", topics["log"]);
    let can_frames = read["can_frames"].as_u64().expect("can");
    assert!(can_frames > 1000, "{read}");
    // the frames decoded per the DBC: one JSON message per frame, cantools (reading the DBC
    // itself) decodes each one's bytes to the same message and signal values
    let mut decoded = 0;
    for m in [
        "BrakeCommand",
        "SafetyHeartbeat",
        "MachineLvdt",
        "MachinePressureHead",
        "MachinePressureRod",
        "MachineSwing",
    ] {
        let topic = format!("/can/{m}");
        let t = &topics.get(&topic).unwrap_or_else(|| panic!("no {topic}"));
        let n = t["count"].as_u64().expect("count");
        assert!(n > 100, "{topic}: {t}");
        assert_eq!(t["dbc_checked"], n, "{topic}: every message checked");
        assert_eq!(t["dbc_mismatch"], 0, "{topic}: {}", t["first_error"]);
        assert_eq!(t["invalid"], 0, "{topic}: {}", t["first_error"]);
        decoded += n;
    }
    let undecodable = topics
        .get("/can/undecodable")
        .map_or(0, |t| t["count"].as_u64().unwrap_or(0));
    assert_eq!(decoded + undecodable, can_frames, "{read}");
    // the Foxglove channels: one message per payload, each valid against Foxglove's own schema
    for (topic, from) in [
        ("/foxglove/lidar", "lidar_cloud"),
        ("/foxglove/stereo", "stereo_cloud"),
        ("/foxglove/scene", "safety_status"),
        ("/foxglove/detections", "detections"),
        ("/foxglove/status", "safety_status"),
        ("/foxglove/elevation", "map_report"),
        ("/foxglove/log", "log"),
        ("/tf", ""),
    ] {
        let t = &topics.get(topic).unwrap_or_else(|| panic!("no {topic}"));
        assert_eq!(t["encoding"], "json", "{topic}");
        assert_eq!(t["invalid"], 0, "{topic}: {}", t["first_error"]);
        assert!(
            t["checked"].as_u64().unwrap_or(0) > 0,
            "{topic}: none checked"
        );
        let n = t["count"].as_u64().expect("count");
        match topics.get(from) {
            Some(raw) => assert_eq!(Some(n), raw["count"].as_u64(), "{topic} vs {from}"),
            // one transform a second over the ~30 s run
            None => assert!((20..=40).contains(&n), "{topic}: {n}"),
        }
    }
    // the recorder's own account says the same
    assert_eq!(report["missed"], 0, "{report}");
    for w in report["written"].as_array().expect("written") {
        let (topic, n) = (w[0].as_str().expect("topic"), w[1].as_u64().expect("n"));
        let read_n = topics
            .get(topic)
            .map_or(0, |t| t["count"].as_u64().unwrap_or(0));
        assert_eq!(
            n, read_n,
            "{topic}: recorder wrote {n}, the reader read {read_n}"
        );
    }
    for d in report["dropped_by_recorder"].as_array().expect("dropped") {
        assert_eq!(d[1], 0, "{d}");
    }
    // cut at 60 % (a power loss), the file is recovered up to its last whole chunk, and the
    // independent reader accepts what `recorder --recover` wrote
    let bytes = std::fs::read(&mcap).expect("run.mcap");
    let cut = out.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).expect("cut.mcap");
    let o = Command::new(tests::workspace_bin("recorder"))
        .arg("--recover")
        .arg(&cut)
        .output()
        .expect("recorder --recover");
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{said}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let found: Value = serde_json::from_str(said.trim()).expect("recover prints JSON");
    assert!(
        found["ended"]
            .as_str()
            .expect("ended")
            .contains("byte offset"),
        "{found}"
    );
    let kept = found["messages"].as_u64().expect("messages");
    let o = Command::new(&python)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/python/read_mcap.py"))
        .arg(out.join("cut.recovered.mcap"))
        .arg(&schemas)
        .output()
        .expect("read_mcap.py");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let again: Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let total: u64 = again["topics"]
        .as_object()
        .expect("topics")
        .values()
        .map(|t| t["count"].as_u64().unwrap_or(0))
        .sum();
    let before: u64 = topics
        .values()
        .map(|t| t["count"].as_u64().unwrap_or(0))
        .sum();
    assert_eq!(total, kept, "{again}");
    assert!(
        total > before * 4 / 10 && total < before,
        "{total} of {before}"
    );
}

/// The safety stage of a recorded run, replayed: every status and brake frame identical byte
/// for byte; with one value of the machine file changed (the prediction look-ahead, which
/// moves every moving track's predicted position) the replay differs and names the first
/// differing message and field; a recording cut in its data section is refused with the byte
/// offset where it stops being readable. The truth is the recording of the running process,
/// not the replay's own code.
fn check_replay(out: &Path) {
    let mcap = out.join("run.mcap");
    let replay = |extra: &[&str]| {
        let o = Command::new(tests::workspace_bin("replay"))
            .arg(&mcap)
            .args(extra)
            .output()
            .expect("run replay");
        let stderr = String::from_utf8_lossy(&o.stderr).to_string();
        let report: Option<Value> = serde_json::from_slice(&o.stdout).ok();
        (o.status.code(), report, stderr)
    };
    let (code, report, stderr) = replay(&[]);
    let r = report.unwrap_or_else(|| panic!("replay printed no report: {stderr}"));
    assert_eq!(code, Some(0), "{r}\n{stderr}");
    let compared = r["statuses_compared"].as_u64().expect("statuses_compared");
    // 32 s at 100 Hz or more (detections wake cycles too)
    assert!(compared > 3_000, "{r}");
    assert_eq!(r["statuses_identical"], compared, "{r}");
    let brakes = r["brake_frames_compared"].as_u64().expect("brake frames");
    assert!(brakes > 3_000, "{r}");
    assert_eq!(r["brake_frames_identical"], brakes, "{r}");
    assert_eq!(r["safety_core_starts"], 1, "{r}");
    // one value changed
    let machine = std::fs::read_to_string(out.join("machine.toml")).expect("machine.toml");
    assert!(machine.contains("predict_ahead_s = 1.0"), "{machine}");
    let changed = out.join("machine-changed.toml");
    std::fs::write(
        &changed,
        machine.replace("predict_ahead_s = 1.0", "predict_ahead_s = 1.5"),
    )
    .expect("write");
    let (code, report, stderr) = replay(&["--config", changed.to_str().expect("utf-8")]);
    let r = report.unwrap_or_else(|| panic!("replay printed no report: {stderr}"));
    assert_eq!(
        code,
        Some(1),
        "a changed look-ahead must differ: {r}\n{stderr}"
    );
    let d = &r["first_difference"];
    assert_eq!(d["topic"], "safety_status", "{r}");
    let field = d["field"].as_str().expect("field");
    assert!(
        field.contains("predicted") || field.ends_with("level"),
        "the look-ahead changes a prediction first: {field} ({d})"
    );
    assert_ne!(d["recorded"], d["replayed"], "{d}");
    assert!(d["time_s"].as_f64().expect("time_s") >= 0.0, "{d}");
    assert!(
        stderr.contains("DIFFERS") && stderr.contains(field),
        "{stderr}"
    );
    // cut in the data section
    let bytes = std::fs::read(&mcap).expect("read");
    let cut = out.join("cut-for-replay.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
    let o = Command::new(tests::workspace_bin("replay"))
        .arg(&cut)
        .output()
        .expect("run replay");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("byte offset") && stderr.contains("--recover"),
        "{stderr}"
    );
    // perception: every list and cloud the process published, from its journaled datagrams
    let (code, report, stderr) = replay(&["--stage", "perception"]);
    let r = report.unwrap_or_else(|| panic!("replay printed no report: {stderr}"));
    assert_eq!(code, Some(0), "{r}\n{stderr}");
    let lists = r["detections"]["compared"].as_u64().expect("lists");
    // a list at least every 10 ms of the 32 s
    assert!(lists > 2_500, "{r}");
    assert_eq!(r["detections"]["identical"], lists, "{r}");
    let clouds = r["lidar_cloud"]["compared"].as_u64().expect("clouds");
    assert!(clouds > 250, "{r}");
    assert_eq!(r["lidar_cloud"]["identical"], clouds, "{r}");
    assert_eq!(r["perception_starts"], 1, "{r}");
    // the sensor mounted at 1.9 m instead of 1.8 m (the only `position_m` is the [lidar]
    // mount's): the boxes in the machine frame move
    let lines: Vec<String> = machine
        .lines()
        .map(|l| match l.starts_with("position_m = ") {
            true => "position_m = [0.0, 0.0, 1.9]".to_string(),
            false => l.to_string(),
        })
        .collect();
    assert_eq!(machine.matches("position_m = ").count(), 1, "{machine}");
    assert!(
        machine.contains("position_m = [0.0, 0.0, 1.79999"),
        "{machine}"
    );
    let moved = out.join("machine-lidar-moved.toml");
    std::fs::write(&moved, lines.join("\n")).expect("write");
    let args = [
        "--stage",
        "perception",
        "--config",
        moved.to_str().expect("utf-8"),
    ];
    let (code, report, stderr) = replay(&args);
    let r = report.unwrap_or_else(|| panic!("replay printed no report: {stderr}"));
    assert_eq!(code, Some(1), "a moved sensor must differ: {r}\n{stderr}");
    let d = &r["first_difference"];
    assert_eq!(
        d["topic"], "detections",
        "the clouds are in the sensor frame: {r}"
    );
    assert_eq!(r["lidar_cloud"]["identical"], clouds, "sensor frame: {r}");
    let field = d["field"].as_str().expect("field");
    assert!(
        field.starts_with("boxes[") || field == "count",
        "the boxes move: {d}"
    );
    assert_ne!(d["recorded"], d["replayed"], "{d}");
    assert!(stderr.contains("DIFFERS"), "{stderr}");
    // mapping: both digs' map reports, from its journaled CAN frames and stereo clouds
    let (code, report, stderr) = replay(&["--stage", "mapping"]);
    let r = report.unwrap_or_else(|| panic!("replay printed no report: {stderr}"));
    assert_eq!(code, Some(0), "{r}\n{stderr}");
    assert_eq!(r["reports_compared"], 2, "{r}");
    assert_eq!(r["reports_identical"], 2, "{r}");
    assert!(
        r["passes_replayed"].as_u64().expect("passes") > 1_000,
        "{r}"
    );
    assert_eq!(r["mapping_starts"], 1, "{r}");
    // a 4 cm grid instead of the run's 5 cm: the report's grid differs, and says by how much
    let (code, report, stderr) = replay(&["--stage", "mapping", "--cell", "0.04"]);
    let r = report.unwrap_or_else(|| panic!("replay printed no report: {stderr}"));
    assert_eq!(code, Some(1), "another grid must differ: {r}\n{stderr}");
    let d = &r["first_difference"];
    assert_ne!(d["recorded"], d["replayed"], "{d}");
    assert!(
        r["largest_volume_difference_m3"].as_f64().expect("dv") > 0.0,
        "{r}"
    );
    assert!(stderr.contains("DIFFERS"), "{stderr}");
}

/// Digging with nobody near: not one EMERGENCY; the mapping process measures each dig's volume
/// within 5 % of the simulator's ground truth; the run is recorded whole ([`check_recording`]).
#[test]
fn no_hazard_digging_raises_no_false_emergency() {
    let (v, _, out) = hil_run("nohazard", &["--scenario", "no-hazard"]);
    verdicts_pass(&v);
    check_recording(&out);
    check_replay(&out);
    assert_eq!(hazard_episodes(&v), 0, "{}", v["sim"]);
    let cuts = v["sim"]["cut_per_dig_m3"].as_array().expect("cuts");
    assert_eq!(cuts.len(), 2);
    for c in cuts {
        assert!(c.as_f64().expect("m³") > 0.01, "{cuts:?}");
    }
    // the mapping process found both digs from the bucket trajectory and measured each from
    // the stereo clouds within 5 % of the simulator's ground truth
    let digs = v["mapping_digs"].as_array().expect("mapping_digs");
    assert_eq!(digs.len(), 2, "{digs:?}");
    for (d, truth) in digs.iter().zip(cuts) {
        let (m, t) = (
            d["excavated_m3"].as_f64().expect("m³"),
            truth.as_f64().expect("m³"),
        );
        assert!(((m - t) / t).abs() <= 0.05, "measured {m} vs truth {t}");
    }
    assert_eq!(verdict(&v, "mapping volume")["outcome"], "pass");
}

/// Issue 20, live bucket volume: on the ray-cast camera the mapping process measures each dig's
/// ground volume from the scans before and after it and the soil in the lifted bucket from the
/// scan of it, each within 5 % of the simulator's truth (the ground it cut, the load its bucket
/// carried: its own bucket shape and spill, not mapping's), and writes tables 6.1/6.2, which the
/// report sets beside the truth.
#[test]
fn digs_varied_measures_ground_and_bucket_volume_and_prints_tables_6_1_and_6_2() {
    let (v, stdout, _) = hil_run("digsvaried", &["--scenario", "digs-varied"]);
    verdicts_pass(&v);
    assert_eq!(verdict(&v, "bucket volume per dig")["outcome"], "pass");
    let carried = v["sim"]["carried_per_dig_m3"].as_array().expect("carried");
    assert_eq!(carried.len(), 5, "{carried:?}");
    let digs = v["mapping_digs"].as_array().expect("mapping_digs");
    assert_eq!(digs.len(), 5, "{digs:?}");
    for (d, truth) in digs.iter().zip(carried) {
        let (b, t) = (
            d["bucket_m3"].as_f64().expect("a bucket volume"),
            truth.as_f64().expect("m³"),
        );
        assert!(
            t > 0.005 && ((b - t) / t).abs() <= 0.05,
            "bucket {b} vs carried {t}"
        );
    }
    let rows = v["excavation"]["rows"].as_array().expect("tables");
    assert_eq!(rows.len(), 5);
    let last = &rows[4];
    let (g, gt) = (
        last["ground_m3"].as_f64().expect("m³"),
        last["ground_truth_m3"].as_f64().expect("m³"),
    );
    assert!(((g - gt) / gt).abs() <= 0.05, "accumulated {g} vs {gt}");
    assert!(
        stdout.contains("table 6.1") && stdout.contains("table 6.2"),
        "{}",
        tail(&stdout)
    );
}

/// Issue 20, the machine in its own scene: the simulated VLP-16 sees the machine's body (the
/// simulator counts those returns), perception removes them (no confirmed track on the machine)
/// and still detects a worker standing 0.3 m beside the raised bucket, as one track.
#[test]
fn a_worker_beside_the_bucket_is_detected_and_the_machine_itself_is_not() {
    let (v, _, _) = hil_run("atbucket", &["--scenario", "worker-at-bucket"]);
    verdicts_pass(&v);
    let seen = v["sim"]["lidar_machine_returns"]
        .as_u64()
        .expect("machine returns");
    assert!(seen > 1000, "the LiDAR saw the machine {seen} times");
    assert_eq!(
        verdict(&v, "machine's own body")["outcome"],
        "pass",
        "{}",
        v["verdicts"]
    );
    assert_eq!(
        verdict(&v, "worker beside the bucket: position error")["outcome"],
        "pass"
    );
}

/// The coverage grid end to end, on a small grid (one ring at 3 m, four lines; the shipped
/// `coverage-grid` is the 3.5 min run): every position reported, the test body detected at all
/// four, `coverage.csv` and `coverage.png` written.
#[test]
fn a_small_coverage_grid_reports_every_position() {
    let dir = out_dir("coverage-file");
    std::fs::create_dir_all(&dir).expect("dir");
    let file = dir.join("small-grid.toml");
    std::fs::write(
        &file,
        "name = 'small-grid'\ndescription = 'four positions'\nduration_s = 9.5\nseed = 5\n\
         [coverage]\nrings_m = [3.0]\nbearing_step_deg = 90.0\ndwell_s = 1.2\nstart_s = 3.0\n",
    )
    .expect("scenario file");
    let (v, _, out) = hil_run("coverage", &["--scenario", file.to_str().expect("path")]);
    verdicts_pass(&v);
    let rows = v["coverage"].as_array().expect("coverage rows");
    assert_eq!(rows.len(), 4, "{rows:?}");
    for r in rows {
        assert_eq!(r["detected"], true, "{r}");
        let t = r["time_to_confirm_s"].as_f64().expect("time to confirm");
        assert!(t > 0.0 && t < 1.2, "{r}");
    }
    let csv = std::fs::read_to_string(out.join("coverage.csv")).expect("coverage.csv");
    assert_eq!(csv.lines().count(), 5);
    assert!(out.join("coverage.png").exists());
}

/// Kill the safety core mid-swing: the ECU's watchdog brakes within 50 ms of silence (plus
/// at most one 10 ms ECU frame period until the bus shows it), measured on the bus log; the
/// launcher restarts the safety core, which keeps the machine braked while a restart of the
/// swing towards the approaching worker is unsafe.
#[test]
fn killing_safety_core_mid_swing_trips_the_ecu_watchdog() {
    let (v, text, _) = hil_run(
        "kill",
        &[
            "--scenario",
            "single-object",
            "--duration",
            "9",
            "--kill-safety-at",
            "5.0",
        ],
    );
    verdicts_pass(&v);
    let w = verdict(&v, "watchdog brakes");
    assert_eq!(w["outcome"], "pass", "{w}");
    assert!(
        text.contains("fault injection: SIGKILL safety-core"),
        "{}",
        tail(&text)
    );
    let p = v["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .find(|p| p["name"] == "safety-core")
        .expect("safety-core");
    assert_eq!(p["starts"], 2, "{p}");
    assert_eq!(p["killed_at_s"].as_array().map(Vec::len), Some(1));
    assert_eq!(
        v["sim"]["watchdog_trips_s"].as_array().map(Vec::len),
        Some(1)
    );
}

/// Thesis 6.6, the six segments: the real mapping process, fed by the simulated VLP-16 (on a
/// tilted tripod: the scenario's mount reaches every process through the run's machine file),
/// the stereo camera and the machine state on the bus, writes its 5D map after each dig; read
/// back, each segment's intensity is what the simulated sensor read of it (reflectance through
/// incidence and range: the simulator's physics, not the scenario's numbers), its reflectance
/// (the intensity over the cosine of incidence, from the stereo ground's normal) is what the
/// sensor would read square-on, sand (the brightest reflectance) is the brightest, and the
/// classifier trained from the survey run
/// gives each segment's dug cells its class. Tables 6.3-6.4's rankings are set beside the
/// thesis' (compared, not judged: the soil mechanics are not tuned to the table).
#[test]
fn material_segments_rank_and_classify_as_tables_6_3_and_6_4() {
    let (v, text, out) = hil_run("materials", &["--scenario", "materials"]);
    verdicts_pass(&v);
    for name in [
        "every segment has an intensity",
        "simulated sensor's reading",
        "square-on reading",
        "sand has the highest",
        "survey class",
    ] {
        assert_eq!(
            verdict(&v, name)["outcome"],
            "pass",
            "{}",
            verdict(&v, name)
        );
    }
    let segs = v["materials"]["segments"].as_array().expect("segments");
    assert_eq!(segs.len(), 6);
    for s in segs {
        assert_eq!(s["contacts"], 1, "one dig per segment: {s}");
        assert!(s["intensity_cells"].as_u64().expect("cells") >= 5, "{s}");
        let i = s["intensity"].as_f64().expect("intensity");
        // the simulated VLP-16's mean reading of the patch, through decode and the mount
        let truth = s["sensor_reading"].as_f64().expect("sensor reading");
        assert!((i - truth).abs() <= (0.1 * truth).max(2.0), "{s}");
        let r = s["reflectance"].as_f64().expect("reflectance");
        let square_on = s["sensor_square_on"].as_f64().expect("square-on reading");
        assert!((r - square_on).abs() <= (0.15 * square_on).max(2.0), "{s}");
    }
    for name in ["rank alike (table 6.3)", "table 6.4"] {
        assert_eq!(
            verdict(&v, name)["outcome"],
            "not-checked",
            "{}",
            verdict(&v, name)
        );
    }
    // the numbers are shown beside the thesis'
    assert!(text.contains("beside tables 6.3-6.4"), "{}", tail(&text));
    // the process's own exports: PLY with the custom properties, and one line per dig
    let ply = std::fs::read_to_string(out.join("mapping/map5d.ply")).expect("map5d.ply");
    for p in [
        "intensity",
        "head_force_n",
        "net_force_n",
        "depth_m",
        "reflectance",
        "class",
        "class_prob",
    ] {
        assert!(
            ply.lines()
                .any(|l| l.starts_with("property") && l.ends_with(&format!(" {p}"))),
            "{p}"
        );
    }
    let digs = std::fs::read_to_string(out.join("mapping/digs.jsonl")).expect("digs.jsonl");
    assert_eq!(digs.lines().count(), 6, "{digs}");
}
