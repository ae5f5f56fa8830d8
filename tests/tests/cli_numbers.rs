//! Numbers on the command line that no run can mean (NaN, negative, beyond a year of seconds)
//! are refused before anything starts, with what was given and what to give: a clear error in
//! bounded time, never a panic or an instant exit that looks like success (issue 22's list).
use std::process::Command;
use std::time::{Duration, Instant};

fn refused(bin: &str, args: &[&str], says: &str) {
    let exe = tests::workspace_bin(bin);
    let t0 = Instant::now();
    let o = Command::new(exe).args(args).output().expect("run");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && o.status.code().is_some(),
        "{bin} {args:?}: {:?}\n{stderr}",
        o.status
    );
    assert!(!stderr.contains("panicked"), "{bin} {args:?}: {stderr}");
    assert!(stderr.contains(says), "{bin} {args:?}: {stderr}");
    assert!(t0.elapsed() < Duration::from_secs(10), "{bin} {args:?}");
}

#[test]
fn impossible_numbers_are_refused_with_a_reason() {
    // `--flag=-1`: as `--flag -1`, clap would refuse "-1" as an unknown flag before the value
    // parser saw it
    for d in ["nan", "-1", "inf", "1e20"] {
        let a = |flag: &str| format!("{flag}={d}");
        refused("hil", &["run", &a("--duration")], "seconds");
        refused("safety-core", &["run", &a("--duration-s")], "seconds");
        refused("perception", &["run", &a("--duration-s")], "seconds");
        refused("mapping", &["run", &a("--duration-s")], "seconds");
        let out = ["run", "--out", "/nonexistent/x.mcap"];
        refused(
            "recorder",
            &[&out[..], &[a("--duration").as_str()]].concat(),
            "seconds",
        );
        refused("hil", &["run", &a("--kill-safety-at")], "seconds");
    }
    let reg = ["register", "--source", "a.pcd", "--target", "b.pcd"];
    let with = |extra: &[&'static str]| -> Vec<&str> { reg.iter().chain(extra).copied().collect() };
    refused("mapping", &with(&["--init", "0,0,0,0,0,nan"]), "finite");
    refused("mapping", &with(&["--max-correspondence=-0.5"]), "distance");
}

/// On a controller the CAN interface is named (`--can can0`, as the systemd units give it): a
/// missing one is a start-up error naming it, never the shared-memory fallback that `auto` takes
/// on a development host (issue 22, exposure). This host has no kernel CAN.
#[test]
fn a_named_can_interface_that_is_missing_is_a_start_up_error() {
    if std::path::Path::new("/sys/class/net/can7").exists() {
        return;
    }
    for bin in ["safety-core", "perception", "mapping"] {
        refused(
            bin,
            &["run", "--can", "can7"],
            "cannot open CAN interface can7",
        );
        refused(
            bin,
            &["run", "--can", "can7"],
            "never replaced by the shared-memory bus",
        );
    }
}
