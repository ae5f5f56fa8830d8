//! Two-process iceoryx2 tests: every topic type crosses a process boundary and is validated;
//! corrupt payloads are rejected with a named reason; a SIGKILLed publisher's stale resources
//! are cleaned when it restarts.
use ipc_schema::clock::monotonic_ns;
use ipc_schema::e2e::E2eStatus;
use ipc_schema::transport::{self, Ipc, Rejection, Topic, TopicSubscriber};
use ipc_schema::ValidationError;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn peer(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_ipc-peer"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn ipc-peer")
}

fn wait_ready(child: &mut Child) {
    let out = child.stdout.take().expect("stdout");
    let mut line = String::new();
    BufReader::new(out).read_line(&mut line).expect("read");
    assert_eq!(line.trim(), "ready", "ipc-peer did not start");
}

/// Receives until `want` accepted samples or the timeout; every sample must be accepted and
/// carry exactly the content its sequence number defines.
fn collect<M: Topic>(
    sub: &TopicSubscriber<M>,
    fill: fn(&mut M, u64),
    want: usize,
    timeout: Duration,
) -> usize {
    let start = Instant::now();
    let mut ok = 0;
    while ok < want && start.elapsed() < timeout {
        match sub.receive(monotonic_ns()).expect("receive") {
            Some(d) => {
                let m = d
                    .accepted()
                    .unwrap_or_else(|e| panic!("{}: rejected: {e}", M::NAME));
                assert!(
                    tests::same_body(m, fill, m.header().sequence),
                    "{}: content of #{} differs from what was sent",
                    M::NAME,
                    m.header().sequence
                );
                // the peer stands in for each topic's producer
                assert!(
                    M::PRODUCERS.iter().any(|p| *p as u16 == m.header().source),
                    "{}: source {}",
                    M::NAME,
                    m.header().source
                );
                ok += 1;
            }
            None => {
                sub.wait(Duration::from_millis(50));
            }
        }
    }
    ok
}

#[test]
fn every_topic_type_crosses_processes_and_validates() {
    let ns = tests::unique_namespace("all");
    let ipc = Ipc::open("receiver", &ns).expect("node");
    let lidar = transport::lidar_cloud(&ipc).unwrap().subscriber().unwrap();
    let det = transport::detections(&ipc).unwrap().subscriber().unwrap();
    let machine = transport::machine_state(&ipc)
        .unwrap()
        .subscriber()
        .unwrap();
    let status = transport::safety_status(&ipc)
        .unwrap()
        .subscriber()
        .unwrap();
    let stereo = transport::stereo_cloud(&ipc).unwrap().subscriber().unwrap();
    let map = transport::map_report(&ipc).unwrap().subscriber().unwrap();
    let hb = transport::heartbeat(&ipc).unwrap().subscriber().unwrap();
    let mut child = peer(&["all", &ns, "20"]);
    wait_ready(&mut child);
    // Collect in one loop so that no queue overflows while another topic is read.
    let t = Duration::from_secs(20);
    let start = Instant::now();
    let mut got = [0usize; 7];
    while got.iter().any(|&n| n < 5) && start.elapsed() < t {
        let short = Duration::from_millis(1);
        got[0] += collect(&lidar, tests::fill_lidar, 1, short);
        got[1] += collect(&det, tests::fill_detections, 1, short);
        got[2] += collect(&machine, tests::fill_machine, 1, short);
        got[3] += collect(&status, tests::fill_status, 1, short);
        got[4] += collect(&stereo, tests::fill_stereo, 1, short);
        got[5] += collect(&map, tests::fill_map, 1, short);
        got[6] += collect(&hb, tests::fill_heartbeat, 1, short);
    }
    let status_ok = child.wait().expect("wait");
    assert!(status_ok.success(), "ipc-peer failed");
    for (name, n) in [
        "lidar",
        "detections",
        "machine",
        "status",
        "stereo",
        "map",
        "heartbeat",
    ]
    .iter()
    .zip(got)
    {
        assert!(n >= 5, "{name}: only {n} samples received and validated");
    }
}

#[test]
fn corrupt_payloads_are_rejected_with_named_reasons() {
    let ns = tests::unique_namespace("bad");
    let ipc = Ipc::open("receiver", &ns).expect("node");
    let det = transport::detections(&ipc).unwrap().subscriber().unwrap();
    let mut child = peer(&["corrupt", &ns]);
    wait_ready(&mut child);
    let mut verdicts = Vec::new();
    let start = Instant::now();
    while verdicts.len() < 5 && start.elapsed() < Duration::from_secs(10) {
        match det.receive(monotonic_ns()).expect("receive") {
            Some(d) => verdicts.push(
                d.accepted()
                    .map(|_| ())
                    .expect_err("corrupt payload accepted"),
            ),
            None => {
                det.wait(Duration::from_millis(50));
            }
        }
    }
    assert!(child.wait().expect("wait").success());
    assert_eq!(verdicts.len(), 5, "{verdicts:?}");
    assert_eq!(
        verdicts[0],
        Rejection::Invalid(ValidationError::NonFinite {
            field: "boxes.x_m",
            index: 1
        })
    );
    assert_eq!(
        verdicts[1],
        Rejection::Invalid(ValidationError::CountExceedsCapacity {
            field: "count",
            count: 65,
            capacity: 64
        })
    );
    assert!(
        matches!(verdicts[2], Rejection::E2e(E2eStatus::CrcError { .. })),
        "{:?}",
        verdicts[2]
    );
    assert!(
        matches!(verdicts[3], Rejection::E2e(E2eStatus::VersionError { .. })),
        "{:?}",
        verdicts[3]
    );
    // a source that is not the topic's producer (issue 22: never checked)
    assert_eq!(
        verdicts[4],
        Rejection::E2e(E2eStatus::WrongSource { received: 3 })
    );
    // and the messages say what is wrong
    assert!(
        verdicts[1].to_string().contains("exceeds the capacity 64"),
        "{}",
        verdicts[1]
    );
}

#[test]
fn sigkilled_publisher_is_cleaned_and_restarts() {
    let ns = tests::unique_namespace("kill");
    let ipc = Ipc::open("receiver", &ns).expect("node");
    let det = transport::detections(&ipc).unwrap().subscriber().unwrap();
    let mut first = peer(&["loop", &ns]);
    wait_ready(&mut first);
    assert!(collect(&det, tests::fill_detections, 5, Duration::from_secs(10)) >= 5);
    // SIGKILL: no destructor runs, the node's shared memory stays behind.
    first.kill().expect("kill");
    first.wait().expect("wait");
    std::thread::sleep(Duration::from_millis(100));
    while det.receive(monotonic_ns()).expect("drain").is_some() {}

    // detections allows one publisher: the restart only works if the dead one was cleaned.
    let mut second = peer(&["loop", &ns]);
    let err = second.stderr.take().expect("stderr");
    wait_ready(&mut second);
    // the restarted publisher's sequence starts at 0 again: reported, then resynchronised
    let start = Instant::now();
    let mut first_verdict = None;
    let mut accepted_after = 0;
    while accepted_after < 5 && start.elapsed() < Duration::from_secs(10) {
        match det.receive(monotonic_ns()).expect("receive") {
            Some(d) => {
                if first_verdict.is_none() {
                    first_verdict = Some(d.e2e);
                } else if d.accepted().is_ok() {
                    accepted_after += 1;
                }
            }
            None => {
                det.wait(Duration::from_millis(50));
            }
        }
    }
    second.kill().expect("kill");
    second.wait().expect("wait");
    let log: String = BufReader::new(err)
        .lines()
        .map_while(Result::ok)
        .collect::<Vec<_>>()
        .join("\n");
    assert!(
        matches!(
            first_verdict,
            Some(E2eStatus::WrongSequence { received: 0, .. })
        ),
        "first sample after the restart: {first_verdict:?}"
    );
    assert_eq!(accepted_after, 5);
    assert!(
        log.contains("cleaned up 1 dead node"),
        "restarted peer's log:\n{log}"
    );
}
