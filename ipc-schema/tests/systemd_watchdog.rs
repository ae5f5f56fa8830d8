//! systemd's watchdog as the heartbeat kicks it: `WATCHDOG=1` to `NOTIFY_SOCKET` at most every
//! quarter of `WATCHDOG_USEC`, nothing without it or for another process's `WATCHDOG_PID`. One
//! test in its own binary: it sets the process's environment.
use ipc_schema::transport::SystemdWatchdog;

#[test]
fn the_watchdog_is_kicked_a_quarter_period_apart_and_only_when_asked_for() {
    let dir = std::env::temp_dir().join(format!("watchdog-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("notify.sock");
    let _ = std::fs::remove_file(&path);
    let rx = std::os::unix::net::UnixDatagram::bind(&path).expect("bind");
    rx.set_nonblocking(true).expect("nonblocking");
    let received = || {
        let mut got = Vec::new();
        let mut buf = [0u8; 64];
        while let Ok(n) = rx.recv(&mut buf) {
            got.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        got
    };
    // (edition 2021: set_var is safe; this binary has no other test)
    std::env::set_var("NOTIFY_SOCKET", &path);
    std::env::remove_var("WATCHDOG_USEC");
    let mut w = SystemdWatchdog::from_env();
    w.kick(0);
    assert!(
        !w.active() && received().is_empty(),
        "no WATCHDOG_USEC: nothing"
    );
    // a 400 ms watchdog: a kick at most every 100 ms (hand figures)
    std::env::set_var("WATCHDOG_USEC", "400000");
    std::env::set_var("WATCHDOG_PID", std::process::id().to_string());
    let mut w = SystemdWatchdog::from_env();
    assert!(w.active());
    for t_ms in [0u64, 50, 99, 100, 150, 230, 260] {
        w.kick(t_ms * 1_000_000);
    }
    assert_eq!(
        received(),
        vec!["WATCHDOG=1\n"; 3],
        "kicks at 0, 100 and 230 ms"
    );
    // another process's watchdog
    std::env::set_var("WATCHDOG_PID", "1");
    let mut w = SystemdWatchdog::from_env();
    w.kick(0);
    assert!(!w.active() && received().is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}
