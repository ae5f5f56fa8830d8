//! A process's log lines reach the `log` topic: the perception process replaying the shipped
//! capture logs what it replays, and another process receives that line, validated, with the
//! process, level and module that logged it (the recorder turns these into `foxglove.Log`).
use ipc_schema::clock::monotonic_ns;
use ipc_schema::msg::{LogLevel, ProcessKind};
use ipc_schema::transport::{self, Ipc};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn perception_forwards_its_log_lines_to_the_log_topic() {
    let ns = tests::unique_namespace("logs");
    let ipc = Ipc::open("test", &ns).expect("node");
    let lines = transport::log_lines(&ipc).unwrap().subscriber().unwrap();
    let pcap = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../perception/tests/data/VLP_16_Single.pcap"
    );
    let mut child = Command::new(tests::workspace_bin("perception"))
        .args([
            "run",
            "--namespace",
            &ns,
            "--pcap",
            pcap,
            "--duration-s",
            "3",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn perception");
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while Instant::now() < deadline {
        while let Some(d) = lines.receive(monotonic_ns()).expect("receive") {
            let l = d.accepted().expect("a valid, fresh log line");
            got.push((
                l.process,
                l.level,
                l.target_str().to_string(),
                l.text_str().to_string(),
            ));
        }
        if child.try_wait().expect("wait").is_some() {
            // what the thread flushed when the process ended
            std::thread::sleep(Duration::from_millis(50));
            while let Some(d) = lines.receive(monotonic_ns()).expect("receive") {
                let l = d.unchecked();
                got.push((
                    l.process,
                    l.level,
                    l.target_str().to_string(),
                    l.text_str().to_string(),
                ));
            }
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let out = child.wait_with_output().expect("output");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let replaying = got
        .iter()
        .find(|(_, _, _, text)| text.starts_with("replaying "))
        .unwrap_or_else(|| panic!("no `replaying` line among {got:?}; stderr:\n{stderr}"));
    assert_eq!(replaying.0, ProcessKind::Perception as u8, "{replaying:?}");
    assert_eq!(replaying.1, LogLevel::Info as u8, "{replaying:?}");
    assert!(replaying.2.starts_with("perception"), "{replaying:?}");
    // the same line went to stderr too
    assert!(stderr.contains(&replaying.3), "{stderr}");
    // the last line, logged as the process stops, was flushed by the thread
    assert!(
        got.iter().any(|(_, _, _, t)| t.starts_with("stopping")),
        "{got:?}"
    );
}
