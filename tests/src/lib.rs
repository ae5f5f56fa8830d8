//! # tests — cross-process, CAN and HIL integration tests
//!
//! Helpers shared by the integration tests in `tests/tests/` and by the `ipc-peer` helper
//! process: deterministic payload contents per topic (so that a sender and a receiver in two
//! processes agree on what must arrive), unique iceoryx2 namespaces per test, the paths of
//! the workspace's process binaries, and `hil` runs with their reports.
//!
//! This crate must never be a dependency of a process of the stack.

use ipc_schema::msg::*;
use std::path::PathBuf;
use std::sync::OnceLock;

/// What a `hil` command left: its `report.json`, its output, whether it exited 0.
#[derive(Debug)]
pub struct HilRun {
    /// `DIR/report.json`.
    pub report: serde_json::Value,
    /// stdout and stderr.
    pub output: String,
    /// Exit status 0.
    pub success: bool,
}

/// Runs `hil ARGS --out DIR` (DIR emptied first) and reads `DIR/report.json`; panics with the
/// output when the run wrote none.
pub fn hil_report(args: &[&str], out: &std::path::Path) -> HilRun {
    let _ = std::fs::remove_dir_all(out);
    let o = std::process::Command::new(workspace_bin("hil"))
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("start hil");
    let output = format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let text = std::fs::read_to_string(out.join("report.json"))
        .unwrap_or_else(|e| panic!("no report.json ({e}); output:\n{output}"));
    HilRun {
        report: serde_json::from_str(&text).expect("report.json is JSON"),
        output,
        success: o.status.success(),
    }
}

/// A namespace no other test (or stack) uses.
pub fn unique_namespace(tag: &str) -> String {
    format!(
        "t{}{}{}",
        tag,
        std::process::id(),
        ipc_schema::clock::monotonic_ns() % 1_000_000_007
    )
}

/// Path of a workspace binary (`safety-core`, `perception`, `mapping`, `hil`), built once on
/// first use with the cargo that runs the tests (so `cargo test --workspace` alone suffices).
///
/// The build asks for the workspace's tests as well as its binaries (`--bins --tests`): that
/// resolves features as `cargo test --workspace` does (dev-dependencies unified), so under it
/// the binaries it built are reused as they are. `--bins` alone resolves without
/// dev-dependencies, which switches features of a few shared crates (bytemuck, rustix) and
/// rebuilds and relinks every binary a second time (1.3 GB more in `target/`, 1.5 min on two
/// cores). Under `cargo test -p tests` it builds the other crates' tests once as well.
/// If the build fails, the error carries the end of cargo's output (the linker's or compiler's
/// own words), since a test's output is all a CI log may keep.
pub fn workspace_bin(name: &str) -> PathBuf {
    static BUILT: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    let dir = BUILT.get_or_init(|| {
        let exe = std::env::current_exe().map_err(|e| e.to_string())?;
        // target/<profile>/deps/<test> → target/<profile>
        let dir = exe
            .parent()
            .and_then(|p| p.parent())
            .ok_or("cannot find the target directory")?
            .to_path_buf();
        if in_vm() {
            // The host built them before starting the VM; the guest's view is read-only.
            return Ok(dir);
        }
        let profile = dir
            .file_name()
            .and_then(|s| s.to_str())
            .unwrap_or("debug")
            .to_string();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = std::process::Command::new(cargo);
        cmd.args(["build", "--workspace", "--bins", "--tests"]);
        if profile == "release" {
            cmd.arg("--release");
        }
        cmd.current_dir(env!("CARGO_MANIFEST_DIR"));
        let out = cmd
            .output()
            .map_err(|e| format!("cannot run cargo build: {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "`cargo build --workspace --bins --tests` failed ({}); the end of its output:\n{}",
                out.status,
                output_tail(&out.stderr, 40)
            ));
        }
        Ok(dir)
    });
    match dir {
        Ok(d) => d.join(name),
        Err(e) => panic!("workspace binaries unavailable: {e}"),
    }
}

/// The last `lines` lines of a command's output, as text; a line longer than 400 characters
/// (a linker's command line runs to tens of thousands) is cut to its first 200, so that the
/// diagnosis after it survives in a log that keeps only part of the output.
fn output_tail(bytes: &[u8], lines: usize) -> String {
    let text = String::from_utf8_lossy(bytes);
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..]
        .iter()
        .map(|l| match l.char_indices().nth(400) {
            None => l.to_string(),
            Some(_) => {
                let cut: String = l.chars().take(200).collect();
                format!("{cut} [… {} characters left out]", l.chars().count() - 200)
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// True inside the vcan VM (hil/vm/run-in-vm.sh sets `EXC_VM_GUEST`).
pub fn in_vm() -> bool {
    std::env::var_os("EXC_VM_GUEST").is_some()
}

/// Deterministic content of LiDAR frame number `seq`.
pub fn fill_lidar(m: &mut LidarFrame, seq: u64) {
    let n = 1_000 + (seq as usize * 7_919) % 30_000;
    m.revolution = seq as u32;
    m.point_count = n as u32;
    m.start_azimuth_rad = 0.0;
    m.end_azimuth_rad = 6.2;
    m.kind = FrameKind::Revolution as u8;
    m.frame = CoordFrame::Sensor as u8;
    m.return_mode = 0x37;
    m.product_id = 0x22;
    for (i, p) in m.points.iter_mut().take(n).enumerate() {
        let k = (i as u64 + seq) as f32;
        p.x_m = (k * 0.01) % 100.0;
        p.y_m = -((k * 0.02) % 100.0);
        p.z_m = (k * 0.001) % 10.0 - 5.0;
        p.intensity = (i % 256) as u8;
        p.ring = (i % 16) as u8;
        p.time_offset_ns = (i as u32) * 3_000;
    }
}

/// Deterministic content of detection list number `seq`. The boxes' own times are the
/// sender's (they must not be later than the list's, which is stamped at sending): they are
/// left 0 here, set by [`stamp_box_times`] and left out of [`same_body`]'s comparison.
pub fn fill_detections(m: &mut DetectionList, seq: u64) {
    let n = (seq as usize % DETECTION_CAPACITY) + 1;
    m.frame_index = seq as u32;
    m.count = n as u32;
    for (i, b) in m.boxes.iter_mut().take(n).enumerate() {
        let k = i as f32 + seq as f32 * 0.1;
        *b = Detection {
            x_m: k % 50.0,
            y_m: -(k % 30.0),
            z_m: 0.9,
            l_m: 0.5,
            w_m: 0.5,
            h_m: 1.8,
            point_count: 40 + i as u32,
            yaw_rad: 0.1,
            time_of_validity_ns: 0,
        };
    }
}

/// The message as a detection list, if it is one.
fn as_detection_list_mut<M: ipc_schema::Message>(m: &mut M) -> Option<&mut DetectionList> {
    use ipc_schema::Message as _;
    if M::TYPE_NAME == DetectionList::TYPE_NAME {
        bytemuck::try_from_bytes_mut(bytemuck::bytes_of_mut(m)).ok()
    } else {
        None
    }
}

/// Sets every box's time of validity of a detection list to `tov_ns` (the list's own time, as
/// a sender of test content stamps it); other messages are left as they are.
pub fn stamp_box_times<M: ipc_schema::Message>(m: &mut M, tov_ns: u64) {
    if let Some(d) = as_detection_list_mut(m) {
        for b in d.boxes.iter_mut() {
            b.time_of_validity_ns = tov_ns;
        }
    }
}

/// Deterministic content of machine state number `seq`.
pub fn fill_machine(m: &mut MachineState, seq: u64) {
    let s = (seq % 100) as f32 * 0.004;
    m.stroke_m = [s, s * 0.5, s * 0.25];
    m.head_pressure_pa = [100e5, 50e5, 20e5];
    m.rod_pressure_pa = [10e5, 5e5, 2e5];
    m.cylinder_force_n = [1000.0, -200.0, 30.0];
    m.swing_rad = (seq % 628) as f32 * 0.01;
    m.swing_rate_rad_s = 0.3;
    m.alive_counter = (seq % 16) as u32;
}

/// Deterministic content of safety status number `seq`.
pub fn fill_status(m: &mut SafetyStatus, seq: u64) {
    m.cycle = seq;
    m.level = SafetyLevel::Warning as u8;
    m.predicted_level = SafetyLevel::Emergency as u8;
    m.brake_request = 1;
    m.fault_reasons = fault::NO_ANALYSIS;
    m.working_area = WorkingArea {
        max_reach_m: 2.9,
        actual_reach_m: 2.1,
        predicted_reach_m: 2.5,
        swing_rad: 0.3,
        predicted_swing_rad: 0.6,
    };
    let n = (seq as usize % TRACK_CAPACITY) + 1;
    m.track_count = n as u32;
    for (i, t) in m.tracks.iter_mut().take(n).enumerate() {
        t.id = i as u32 + 1;
        t.state = TrackState::Confirmed as u8;
        t.level = SafetyLevel::Warning as u8;
        t.rating = Rating::Rated as u8;
        t.position_m = [i as f32, 1.0, 0.9];
        t.velocity_m_s = [-0.5, 0.0, 0.0];
        t.position_std_m = 0.1;
        t.predicted_position_m = [i as f32 - 0.5, 1.0, 0.9];
        t.ttc_s = if i % 2 == 0 { 2.5 } else { f32::INFINITY };
        t.ttc_predicted_s = 1.5;
        t.warning_index = 0.7;
        t.range_m = 1.0 + i as f32;
    }
}

/// Deterministic content of stereo cloud number `seq`.
pub fn fill_stereo(m: &mut StereoCloud, seq: u64) {
    let n = 10_000 + (seq as usize * 104_729) % 50_000;
    m.frame_index = seq as u32;
    m.point_count = n as u32;
    for (i, p) in m.points.iter_mut().take(n).enumerate() {
        let k = (i as u64 ^ seq) as f32;
        *p = StereoPoint {
            x_m: (k * 0.001) % 5.0,
            y_m: (k * 0.003) % 5.0,
            z_m: -0.2,
            rgba: 0x8040_20FF ^ i as u32,
        };
    }
}

/// Deterministic content of map report number `seq`.
pub fn fill_map(m: &mut MapReport, seq: u64) {
    m.dig_index = seq as u32;
    m.excavated_volume_m3 = 0.05 * seq as f32;
    m.bucket_volume_m3 = 0.04;
    m.cumulative_volume_m3 = 0.05 * seq as f32;
    m.progress_ratio = 0.01 * seq as f32;
    m.grid_origin_x_m = 1.0;
    m.grid_origin_y_m = -3.2;
    m.cell_size_m = 0.05;
    m.rows = MAP_GRID_SIDE as u16;
    m.cols = MAP_GRID_SIDE as u16;
    for (i, h) in m.elevation_m.iter_mut().enumerate() {
        *h = -(((i as u64 + seq) % 100) as f32) * 0.01;
    }
    for (i, w) in m.known.iter_mut().enumerate() {
        *w = (i as u32).wrapping_mul(2_654_435_761) ^ seq as u32;
    }
}

/// Deterministic content of heartbeat number `seq`.
pub fn fill_heartbeat(m: &mut Heartbeat, seq: u64) {
    m.process = ProcessKind::Simulator as u8;
    m.state = ProcessState::Running as u8;
    m.pid = 4242;
    m.cycle_count = seq;
    m.max_cycle_ns = 1_000 + seq;
    m.last_cycle_ns = 900;
}

/// Checks that `got` has exactly the content `fill(seq)` gives (header aside).
pub fn same_body<M: ipc_schema::Message>(
    got: &M,
    fill: impl FnOnce(&mut M, u64),
    seq: u64,
) -> bool {
    let mut want: Box<M> = bytemuck::allocation::zeroed_box();
    fill(&mut want, seq);
    // the boxes' times are the sender's (see `fill_detections`)
    let mut got: Box<M> = Box::new(*got);
    stamp_box_times(got.as_mut(), 0);
    let got = got.as_ref();
    let n = got.used_len();
    let g = bytemuck::bytes_of(got);
    let w = bytemuck::bytes_of(want.as_ref());
    n == want.used_len() && g.get(32..n) == w.get(32..n)
}

#[cfg(test)]
mod output_tail_tests {
    use super::output_tail;

    #[test]
    fn keeps_the_last_lines_and_cuts_a_linker_command_line() {
        let long = "x".repeat(5_000);
        let text = format!("one\n{long}\nthree\nfour");
        let tail = output_tail(text.as_bytes(), 3);
        let lines: Vec<&str> = tail.lines().collect();
        assert_eq!(lines.len(), 3);
        assert!(lines[0].starts_with(&"x".repeat(200)));
        assert!(
            lines[0].ends_with("[… 4800 characters left out]"),
            "{}",
            lines[0]
        );
        assert_eq!(&lines[1..], ["three", "four"]);
        assert_eq!(output_tail(b"a\nb", 10), "a\nb");
    }
}
