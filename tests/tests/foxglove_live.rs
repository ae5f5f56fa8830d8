//! The recorder's live view, checked by a real Foxglove WebSocket client: `recorder run
//! --foxglove 127.0.0.1:PORT` on a namespace where this test publishes safety statuses; the
//! Python client (`tests/python/foxglove_client.py`, written from the protocol's specification
//! with the `websockets` package) connects offering the protocol's subprotocols (the SDK's
//! server takes `foxglove.sdk.v1`, the current name of `foxglove.websocket.v1`), gets
//! the server info and the advertised channels, subscribes to `/foxglove/status` and decodes one
//! message, whose values must be those published (the truth: `tests::fill_status`).

use ipc_schema::e2e::SourceId;
use ipc_schema::transport::{self, Ipc};
use serde_json::Value;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

#[test]
fn a_foxglove_client_sees_the_channels_and_decodes_a_status() {
    let ns = tests::unique_namespace("fglive");
    let port = free_tcp_port();
    let dir = std::env::temp_dir().join(format!("fglive-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let mut rec = Command::new(tests::workspace_bin("recorder"))
        .args([
            "run",
            "--namespace",
            &ns,
            "--can",
            "shm",
            "--duration",
            "60",
        ])
        .arg("--out")
        .arg(dir.join("run.mcap"))
        .args(["--foxglove", &format!("127.0.0.1:{port}")])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the recorder");
    // the server is up when it accepts a connection
    let up = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            up.elapsed() < Duration::from_secs(20),
            "the recorder's WebSocket server did not listen on {port}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // statuses every 20 ms while the client runs
    let stop = Arc::new(AtomicBool::new(false));
    let publisher = {
        let (ns, stop) = (ns.clone(), Arc::clone(&stop));
        std::thread::spawn(move || {
            let ipc = Ipc::open("fglive-peer", &ns).expect("node");
            let mut p = transport::safety_status(&ipc)
                .expect("service")
                .publisher(SourceId::SafetyCore)
                .expect("publisher");
            let mut seq = 0u64;
            while !stop.load(Ordering::SeqCst) {
                let now = ipc_schema::clock::monotonic_ns();
                // two tracks in every status, as fill_status(…, 1) makes them
                p.publish(now, now, |m| tests::fill_status(m, 1))
                    .expect("publish");
                seq += 1;
                std::thread::sleep(Duration::from_millis(20));
            }
            seq
        })
    };
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let o = Command::new(&python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/python/foxglove_client.py"
        ))
        .arg(format!("ws://127.0.0.1:{port}"))
        .arg("/foxglove/status")
        .arg("30")
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run {python}: {e} (the README's test command installs `websockets`)")
        });
    stop.store(true, Ordering::SeqCst);
    let published = publisher.join().expect("publisher");
    let _ = Command::new("kill")
        .args(["-TERM", &rec.id().to_string()])
        .status();
    let status = rec.wait().expect("recorder");
    assert!(
        o.status.success(),
        "the client failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(status.success(), "the recorder stopped with {status}");
    assert!(published > 0);
    let r: Value = serde_json::from_slice(&o.stdout).expect("the client prints JSON");
    assert_eq!(r["subprotocol"], "foxglove.sdk.v1", "{r}");
    assert_eq!(r["server_info"]["op"], "serverInfo", "{r}");
    assert_eq!(
        r["server_info"]["name"], "excavator stack (recorder)",
        "{r}"
    );
    let topics: Vec<&str> = r["topics"]
        .as_array()
        .expect("topics")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for t in [
        "/foxglove/status",
        "/foxglove/scene",
        "/foxglove/lidar",
        "/tf",
        "/can/BrakeCommand",
    ] {
        assert!(topics.contains(&t), "{t} not advertised: {topics:?}");
    }
    // the raw channels are not served (no client can decode them)
    assert!(!topics.contains(&"safety_status"), "{topics:?}");
    assert_eq!(
        r["schemas"]["/foxglove/scene"], "foxglove.SceneUpdate",
        "{r}"
    );
    assert_eq!(r["encodings"]["/foxglove/status"], "json", "{r}");
    // the shipped layout names only channels the server advertises, and every panel it lays
    // out is configured
    let layout: Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../docs/foxglove-layout.json"
        ))
        .expect("docs/foxglove-layout.json"),
    )
    .expect("the layout is JSON");
    let configs = layout["configById"].as_object().expect("configById");
    fn leaves<'a>(node: &'a Value, out: &mut Vec<&'a str>) {
        match node {
            Value::String(id) => out.push(id),
            Value::Object(o) => {
                for k in ["first", "second"] {
                    if let Some(n) = o.get(k) {
                        leaves(n, out);
                    }
                }
            }
            _ => {}
        }
    }
    let mut panels = Vec::new();
    leaves(&layout["layout"], &mut panels);
    assert_eq!(panels.len(), configs.len(), "{panels:?}");
    let mut used: Vec<String> = Vec::new();
    for id in &panels {
        let c = configs
            .get(*id)
            .unwrap_or_else(|| panic!("{id} laid out, not configured"));
        if id.starts_with("3D!") {
            used.extend(c["topics"].as_object().expect("3D topics").keys().cloned());
        } else if id.starts_with("Plot!") {
            for p in c["paths"].as_array().expect("paths") {
                let v = p["value"].as_str().expect("path");
                used.push(v.split('.').next().expect("topic").to_string());
            }
        } else if id.starts_with("RawMessages!") {
            used.push(c["topicPath"].as_str().expect("topicPath").to_string());
        } else if id.starts_with("RosOut!") {
            // Foxglove's Log panel
            used.push(
                c["topicToRender"]
                    .as_str()
                    .expect("topicToRender")
                    .to_string(),
            );
        }
    }
    for t in &used {
        assert!(
            topics.contains(&t.as_str()),
            "the layout uses {t}, not advertised: {topics:?}"
        );
    }
    for t in [
        "/foxglove/lidar",
        "/foxglove/scene",
        "/foxglove/detections",
        "/can/BrakeCommand",
        "/foxglove/log",
    ] {
        assert!(used.iter().any(|u| u == t), "the layout shows no {t}");
    }
    // the message is the published status
    let m = &r["message"];
    assert_eq!(m["level"], 1, "WARNING: {m}");
    let tracks = m["tracks"].as_array().expect("tracks");
    assert_eq!(tracks.len(), 2, "{m}");
    assert_eq!(tracks[0]["id"], 1, "{m}");
    assert_eq!(tracks[1]["range_m"].as_f64(), Some(2.0), "{m}");
    assert_eq!(tracks[0]["ttc_s"].as_f64(), Some(2.5), "{m}");
    assert_eq!(tracks[1]["ttc_s"], Value::Null, "{m}");
    assert!(
        m["actual_reach_m"]
            .as_f64()
            .is_some_and(|v| (v - 2.1).abs() < 1e-6),
        "{m}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
