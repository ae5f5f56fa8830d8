//! The controller's systemd units (`deploy/systemd/`, docs/deployment.md): `systemd-analyze
//! verify` accepts them (with the install paths pointed at this build's binaries and the
//! environment file beside them), and they say what the stack needs of the system: a dedicated
//! user, iceoryx2's shared memory kept (`RemoveIPC=no`), locked memory, the safety core
//! restarted at once on its own core at a real-time priority, the recorder first.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const UNITS: [&str; 5] = [
    "excavator-can0.service",
    "excavator-recorder.service",
    "excavator-safety-core.service",
    "excavator-perception.service",
    "excavator-mapping.service",
];

fn deploy_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/systemd")
}

/// `key=value` lines of a unit, by section (a key given twice keeps every value).
fn settings(text: &str) -> BTreeMap<(String, String), Vec<String>> {
    let mut out: BTreeMap<(String, String), Vec<String>> = BTreeMap::new();
    let mut section = String::new();
    for line in text.lines().map(str::trim) {
        if line.starts_with('#') || line.is_empty() {
            continue;
        }
        if let Some(s) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = s.to_string();
        } else if let Some((k, v)) = line.split_once('=') {
            out.entry((section.clone(), k.trim().to_string()))
                .or_default()
                .push(v.trim().to_string());
        }
    }
    out
}

fn get<'a>(
    s: &'a BTreeMap<(String, String), Vec<String>>,
    section: &str,
    key: &str,
) -> &'a [String] {
    s.get(&(section.to_string(), key.to_string()))
        .map_or(&[], Vec::as_slice)
}

#[test]
fn systemd_accepts_the_units_and_they_set_what_the_stack_needs() {
    let dir = deploy_dir();
    let tmp = std::env::temp_dir().join(format!("exc-deploy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).expect("temp dir");
    std::fs::copy(dir.join("stack.env"), tmp.join("stack.env")).expect("stack.env");
    let mut files = Vec::new();
    for name in UNITS.iter().chain(&["excavator.target"]) {
        let mut text = std::fs::read_to_string(dir.join(name)).expect(name);
        for bin in ["recorder", "safety-core", "perception", "mapping"] {
            let built = tests::workspace_bin(bin);
            text = text.replace(
                &format!("/opt/excavator/bin/{bin} "),
                &format!("{} ", built.display()),
            );
        }
        text = text.replace(
            "/etc/excavator/stack.env",
            &tmp.join("stack.env").display().to_string(),
        );
        let path = tmp.join(name);
        std::fs::write(&path, text).expect("write unit");
        files.push(path);
    }
    let o = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .args(&files)
        .output()
        .expect("systemd-analyze (package systemd) is needed for this test");
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    // a misspelt key is only a warning to systemd: any word from it fails here
    assert!(o.status.success() && said.trim().is_empty(), "{said}");

    let unit = |name: &str| settings(&std::fs::read_to_string(dir.join(name)).expect(name));
    for name in &UNITS[1..] {
        let s = unit(name);
        assert_eq!(get(&s, "Service", "User"), ["excavator"], "{name}");
        assert_eq!(get(&s, "Service", "RemoveIPC"), ["no"], "{name}");
        assert_eq!(get(&s, "Service", "LimitMEMLOCK"), ["infinity"], "{name}");
        assert!(
            get(&s, "Unit", "After")
                .iter()
                .any(|a| a.contains("excavator-can0.service")),
            "{name}: after the CAN interface"
        );
        assert_eq!(get(&s, "Unit", "PartOf"), ["excavator.target"], "{name}");
        let exec = get(&s, "Service", "ExecStart").join(" ");
        assert!(
            exec.contains("--config /etc/excavator/machine.toml"),
            "{name}: {exec}"
        );
    }
    let safety = unit("excavator-safety-core.service");
    assert_eq!(get(&safety, "Service", "Restart"), ["always"]);
    assert_eq!(get(&safety, "Service", "RestartSec"), ["0"]);
    assert_eq!(get(&safety, "Service", "CPUSchedulingPolicy"), ["fifo"]);
    assert_eq!(get(&safety, "Service", "LimitRTPRIO"), ["99"]);
    assert_eq!(get(&safety, "Service", "CPUAffinity"), ["1"]);
    // nothing else runs on the safety core's CPU
    for name in ["excavator-perception.service", "excavator-mapping.service"] {
        assert_ne!(get(&unit(name), "Service", "CPUAffinity"), ["1"], "{name}");
    }
    // the recorder comes first
    let rec = unit("excavator-recorder.service");
    let before = get(&rec, "Unit", "Before").join(" ");
    for name in &UNITS[2..] {
        assert!(
            before.contains(name),
            "the recorder before {name}: {before}"
        );
    }
    // under systemd a hung process is killed as under the launcher: each unit's watchdog is its
    // process's heartbeat timeout in the launch file (the heartbeat kicks it)
    let launch = launcher::LaunchFile::builtin_default().expect("default launch file");
    for p in &launch.process {
        let name = format!("excavator-{}.service", p.name);
        let timeout_s = p
            .heartbeat_timeout_s
            .unwrap_or_else(|| panic!("{}: no heartbeat_timeout_s", p.name));
        let wd = get(&unit(&name), "Service", "WatchdogSec").join(" ");
        let wd_s = match wd.strip_suffix("ms") {
            Some(ms) => ms.parse::<f64>().map(|v| v / 1000.0),
            None => wd.trim_end_matches('s').parse::<f64>(),
        }
        .unwrap_or_else(|e| panic!("{name}: WatchdogSec={wd}: {e}"));
        assert_eq!(wd_s, timeout_s, "{name}: WatchdogSec={wd}");
    }
    // the target pulls in every unit
    let target = unit("excavator.target");
    let wants = get(&target, "Unit", "Wants").join(" ");
    for name in UNITS {
        assert!(wants.contains(name), "{name} in excavator.target: {wants}");
    }
    let _ = std::fs::remove_dir_all(&tmp);
}
