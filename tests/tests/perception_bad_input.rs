//! A flood of garbage datagrams at perception's UDP port (issue 22: 20,000 in a second gave
//! 13,838 log lines): the real process logs a few a second and sums up the rest, and its
//! counters have every one.
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const DATAGRAMS: usize = 20_000;

#[test]
fn a_flood_of_garbage_costs_a_few_log_lines_and_every_datagram_is_counted() {
    let ns = tests::unique_namespace("flood");
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("a free port")
        .port();
    let addr = format!("127.0.0.1:{port}");
    let mut child = Command::new(tests::workspace_bin("perception"))
        .args([
            "run",
            "--namespace",
            &ns,
            "--can",
            &format!("shm:{ns}"),
            "--udp",
            &addr,
            "--duration-s",
            "6",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn perception");
    let stderr = child.stderr.take().expect("stderr");
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let mut lines = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while !lines
        .iter()
        .any(|l: &String| l.contains("listening for VLP-16 data"))
    {
        assert!(
            Instant::now() < deadline,
            "perception did not start: {lines:?}"
        );
        if let Ok(l) = rx.recv_timeout(Duration::from_millis(100)) {
            lines.push(l);
        }
    }
    let before = lines.len();
    // 20,000 datagrams of 10 bytes in about a second, in bursts the socket's buffer holds
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").expect("sender");
    for burst in 0..(DATAGRAMS / 50) {
        for k in 0..50 {
            let b = [(burst % 256) as u8, k as u8, 1, 2, 3, 4, 5, 6, 7, 8];
            sock.send_to(&b, &addr).expect("send");
        }
        std::thread::sleep(Duration::from_micros(2_500));
    }
    let status = child.wait().expect("wait");
    reader.join().expect("reader");
    lines.extend(rx.try_iter());
    assert!(status.success(), "{status:?}: {lines:?}");
    let flood = &lines[before..];
    let one_by_one = flood.iter().filter(|l| l.contains(" refused: ")).count();
    let summed: u64 = flood
        .iter()
        .filter_map(|l| {
            let (_, rest) = l.split_once("WARN  perception::input] ")?;
            rest.split_once(" more packets refused")?
                .0
                .parse::<u64>()
                .ok()
        })
        .sum();
    let refused: u64 = lines
        .iter()
        .find_map(|l| {
            l.split_once("refused_packets: ")?
                .1
                .split(',')
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no counters in the last line: {lines:?}"));
    // what the process counted is what it logged, one by one or summed up
    assert_eq!(one_by_one as u64 + summed, refused, "{flood:?}");
    // the loopback socket may drop some when the process is descheduled; nearly all arrive
    assert!(refused >= (DATAGRAMS as u64) * 9 / 10, "{refused} refused");
    // about 1 s of flood (a few seconds on a crowded machine): 5 lines + 1 sum a second
    assert!(flood.len() <= 40, "{} lines: {flood:?}", flood.len());
}

/// The shipped capture with every record from the 400th on stamped 10^6 s later (a record
/// header's seconds: its bytes 0..4, little endian; records walked by hand).
fn capture_with_a_long_pause() -> Vec<u8> {
    let mut data = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../perception/tests/data/VLP_16_Single.pcap"
    ))
    .expect("the shipped capture");
    let (mut at, mut k) = (24usize, 0usize);
    while at + 16 <= data.len() {
        let field = |d: &[u8], i: usize| u32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]]);
        let incl = field(&data, at + 8) as usize;
        if k >= 400 {
            let sec = field(&data, at) + 1_000_000;
            data[at..at + 4].copy_from_slice(&sec.to_le_bytes());
        }
        at += 16 + incl;
        k += 1;
    }
    data
}

/// A paced replay of a capture that pauses 10^6 s (perception slept for days and ignored
/// SIGTERM): the pause is replayed as a second, and SIGTERM during it ends the process at once.
#[test]
fn a_paced_replay_through_a_long_pause_hears_sigterm_and_finishes() {
    let dir = std::env::temp_dir().join(format!("exc-pause-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let pcap = dir.join("paused.pcap");
    std::fs::write(&pcap, capture_with_a_long_pause()).expect("write");
    let bin = tests::workspace_bin("perception");
    let run = |ns: &str| {
        Command::new(&bin)
            .args([
                "run",
                "--namespace",
                ns,
                "--can",
                &format!("shm:{ns}"),
                "--pcap",
            ])
            .arg(&pcap)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn perception")
    };
    // left alone, it replays the whole capture: 1.1 s of packets and the one-second pause
    let ns = tests::unique_namespace("pause");
    let t0 = Instant::now();
    let out = run(&ns).wait_with_output().expect("output");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("the capture pauses 1000000.") && err.contains("replayed after 1 s"),
        "{err}"
    );
    assert!(err.contains("stopping (EndOfReplay)"), "{err}");
    // the boxes open across the pause are dropped, not published with a stamp from before it
    assert!(!err.contains("refused before sending"), "{err}");
    // a bound on a hang, not a speed target: days before
    assert!(t0.elapsed() < Duration::from_secs(30), "{:?}", t0.elapsed());
    // SIGTERM in the pause (0.6 s of packets come before it)
    let ns = tests::unique_namespace("pause-term");
    let child = run(&ns);
    std::thread::sleep(Duration::from_millis(800));
    let t1 = Instant::now();
    let pid = rustix::process::Pid::from_child(&child);
    rustix::process::kill_process(pid, rustix::process::Signal::TERM).expect("SIGTERM");
    let out = child.wait_with_output().expect("output");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("stopping (Stopped)"), "{err}");
    assert!(t1.elapsed() < Duration::from_secs(5), "{:?}", t1.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}

/// With `--lidar-source`, only the sensor's datagrams are processed: another sender's are
/// ignored and counted, not taken for the sensor's (issue 22: no source filter).
#[test]
fn datagrams_from_another_address_than_the_sensors_are_ignored_and_counted() {
    let ns = tests::unique_namespace("source");
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("a free port")
        .port();
    let addr = format!("127.0.0.1:{port}");
    let child = Command::new(tests::workspace_bin("perception"))
        .args(["run", "--namespace", &ns, "--can", &format!("shm:{ns}")])
        .args([
            "--udp",
            &addr,
            "--lidar-source",
            "127.0.0.1",
            "--duration-s",
            "4",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn perception");
    std::thread::sleep(Duration::from_millis(1_500));
    let sensor = std::net::UdpSocket::bind("127.0.0.1:0").expect("the sensor's socket");
    let intruder = std::net::UdpSocket::bind("127.0.0.3:0").expect("another address");
    for k in 0..1_000u32 {
        sensor.send_to(&k.to_le_bytes(), &addr).expect("send");
        intruder.send_to(&k.to_le_bytes(), &addr).expect("send");
        // 40 datagrams per 5 ms: far from filling the socket's buffer, none is lost
        if k % 20 == 19 {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    let out = child.wait_with_output().expect("output");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("UDP 127.0.0.1"), "{err}");
    assert!(
        err.contains("1000 datagrams from other addresses than the sensor's were ignored"),
        "{err}"
    );
    assert!(err.contains("refused_packets: 1000,"), "{err}");
    assert!(err.contains("not the sensor's address 127.0.0.1"), "{err}");
}
