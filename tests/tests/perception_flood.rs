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
