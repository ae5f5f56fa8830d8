//! `hil soak`: the stack on the crowded scene for a long run, watched for what only time shows —
//! memory that grows (every process's resident set sampled from `/proc`), a latency tail that
//! grows (the end-to-end chain's p99 and maximum per window, from the same stamps as the run's
//! latency report), and lost messages (the recorder's account, the run's own verdict). The run
//! is bounded (`--minutes`) and stops by itself; its figures are in `report.json` (`soak`) and
//! the summary.

use crate::latency::{DetRecord, LatencyReport};
use crate::verdicts::{verdict, Verdict};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Memory growth allowed from the first window after warm-up to the last, per process: a
/// relative share and a constant (allocator arenas and caches settle in steps), KiB.
pub const RSS_GROWTH_SHARE: f64 = 0.05;
/// See [`RSS_GROWTH_SHARE`].
pub const RSS_GROWTH_KIB: u64 = 4 * 1024;
/// Growth of the latency tail allowed from the first window to any later one: p99 at most this
/// factor of the first window's plus [`LATENCY_GROWTH_US`] (a 2-core VM's noise), µs.
pub const LATENCY_GROWTH_FACTOR: f64 = 2.0;
/// See [`LATENCY_GROWTH_FACTOR`].
pub const LATENCY_GROWTH_US: f64 = 500.0;

/// The simulator's process (`hil sim`): sampled and reported, not judged — it is the test
/// equipment, and it keeps the run's ground truth in memory by design (8 bytes per VLP-16 packet
/// sent, 16 per brake command received, 8 per ECU cycle: about 21 MB in 30 minutes).
pub const SIMULATOR_PROCESS: &str = "hil";

/// How to watch a soak.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoakOptions {
    /// The latency and memory windows, s.
    pub window_s: f64,
    /// How often every process's resident set is read, s.
    pub rss_every_s: f64,
}

/// The longest soak, minutes: a soak is bounded and stops by itself.
pub const MAX_MINUTES: f64 = 60.0;

/// A soak's length or window cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("--minutes {minutes} with --window-minutes {window_minutes}: a soak lasts at most {MAX_MINUTES} minutes and longer than one window, both finite and above 0")]
pub struct SoakLengthError {
    /// As asked.
    pub minutes: f64,
    /// As asked.
    pub window_minutes: f64,
}

impl SoakOptions {
    /// A soak of `minutes` judged per `window_minutes`: its duration, s, and how to watch it
    /// (30 readings of every process's memory a window, every 0.5 to 10 s).
    pub fn for_minutes(minutes: f64, window_minutes: f64) -> Result<(f64, Self), SoakLengthError> {
        let ok = minutes.is_finite()
            && window_minutes.is_finite()
            && window_minutes > 0.0
            && window_minutes < minutes
            && minutes <= MAX_MINUTES;
        if !ok {
            return Err(SoakLengthError {
                minutes,
                window_minutes,
            });
        }
        let window_s = window_minutes * 60.0;
        Ok((
            minutes * 60.0,
            Self {
                window_s,
                rss_every_s: (window_s / 30.0).clamp(0.5, 10.0),
            },
        ))
    }
}

/// One reading of a process's resident set.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RssSample {
    /// Since the sampler started, s.
    pub t_s: f64,
    /// Its name (`/proc/PID/stat`'s command).
    pub process: String,
    /// Its pid (a restarted process has a new one).
    pub pid: u32,
    /// `VmRSS`, KiB.
    pub rss_kib: u64,
}

/// The command name and the parent pid from a `/proc/PID/stat` line.
pub fn parse_stat(stat: &str) -> Option<(String, u32)> {
    use process_args::proc_stat::{command, field};
    Some((command(stat)?.to_string(), field(stat, 4)?))
}

/// `VmRSS` in KiB from a `/proc/PID/status` text.
pub fn parse_vm_rss_kib(status: &str) -> Option<u64> {
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The children of `parent` now: (pid, name).
fn children_of(parent: u32) -> Vec<(u32, String)> {
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    dir.filter_map(|e| {
        let pid: u32 = e.ok()?.file_name().to_str()?.parse().ok()?;
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
        let (comm, ppid) = parse_stat(&stat)?;
        (ppid == parent).then_some((pid, comm))
    })
    .collect()
}

/// Reads the resident set of every child of this process every `every` until `done`.
pub fn spawn_rss_sampler(every: Duration, done: Arc<AtomicBool>) -> JoinHandle<Vec<RssSample>> {
    std::thread::spawn(move || {
        let (me, start) = (std::process::id(), Instant::now());
        let mut samples = Vec::new();
        let mut next = start;
        while !done.load(Ordering::Relaxed) {
            if Instant::now() >= next {
                let t_s = start.elapsed().as_secs_f64();
                for (pid, process) in children_of(me) {
                    let status = std::fs::read_to_string(format!("/proc/{pid}/status"));
                    if let Some(rss_kib) = status.ok().as_deref().and_then(parse_vm_rss_kib) {
                        samples.push(RssSample {
                            t_s,
                            process,
                            pid,
                            rss_kib,
                        });
                    }
                }
                next += every;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        samples
    })
}

/// One process's memory over the soak.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ProcessMemory {
    /// Name.
    pub process: String,
    /// Median resident set of the first window after warm-up, KiB.
    pub first_kib: u64,
    /// Median of the last window, KiB.
    pub last_kib: u64,
    /// The largest reading, KiB.
    pub max_kib: u64,
    /// Readings.
    pub samples: usize,
    /// Pids seen (more than one: restarted).
    pub pids: usize,
}

fn median(mut v: Vec<u64>) -> u64 {
    v.sort_unstable();
    v.get(v.len() / 2).copied().unwrap_or(0)
}

/// Per process: the median of its first full window after the first (warm-up), and of its
/// last window. Processes are grouped by name (a restart keeps it).
pub fn memory(samples: &[RssSample], window_s: f64) -> Vec<ProcessMemory> {
    let mut names: Vec<&str> = samples.iter().map(|s| s.process.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    let end_s = samples.iter().map(|s| s.t_s).fold(0.0, f64::max);
    names
        .into_iter()
        .map(|name| {
            let mine: Vec<&RssSample> = samples.iter().filter(|s| s.process == name).collect();
            let within = |from: f64, to: f64| -> Vec<u64> {
                mine.iter()
                    .filter(|s| s.t_s >= from && s.t_s < to)
                    .map(|s| s.rss_kib)
                    .collect()
            };
            let mut pids: Vec<u32> = mine.iter().map(|s| s.pid).collect();
            pids.sort_unstable();
            pids.dedup();
            ProcessMemory {
                process: name.to_string(),
                first_kib: median(within(window_s, 2.0 * window_s)),
                last_kib: median(within(end_s - window_s, end_s + 1.0)),
                max_kib: mine.iter().map(|s| s.rss_kib).max().unwrap_or(0),
                samples: mine.len(),
                pids: pids.len(),
            }
        })
        .collect()
}

/// The latency of one window.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct WindowLatency {
    /// Start, s after the simulation's start.
    pub from_s: f64,
    /// End, s.
    pub to_s: f64,
    /// Chains complete from packet to ECU.
    pub chains: u64,
    /// End to end (packet sent → ECU received): p99, µs.
    pub end_to_end_p99_us: f64,
    /// Its maximum, µs.
    pub end_to_end_max_us: f64,
    /// Scan-to-brake (worst placement in the window): p99, µs.
    pub scan_to_brake_p99_us: f64,
    /// Its maximum, µs.
    pub scan_to_brake_max_us: f64,
}

/// The run's latency chain per window of `window_s` (detection lists by their time of validity;
/// `analyse` is the run's own latency analysis on each window's lists): whole windows, the
/// run's last fraction of one added to the last.
pub fn window_latency(
    analyse: &dyn Fn(&[DetRecord]) -> LatencyReport,
    dets: &[DetRecord],
    start_ns: u64,
    duration_s: f64,
    window_s: f64,
) -> Vec<WindowLatency> {
    // whole windows; the remainder (the run's last fraction of a window) joins the last one
    let n = ((duration_s / window_s) + 1e-6).floor().max(1.0) as usize;
    (0..n)
        .map(|k| {
            let from_s = k as f64 * window_s;
            let to_s = if k + 1 == n {
                duration_s.max(from_s + window_s)
            } else {
                (k + 1) as f64 * window_s
            };
            let ns = |s: f64| start_ns + (s * 1e9) as u64;
            let mine: Vec<DetRecord> = dets
                .iter()
                .filter(|d| d.tov_ns >= ns(from_s) && d.tov_ns < ns(to_s))
                .cloned()
                .collect();
            let r = analyse(&mine);
            let e2e = r.stages.iter().find(|s| s.stage.starts_with("end to end"));
            WindowLatency {
                from_s,
                to_s,
                chains: r.chains,
                end_to_end_p99_us: e2e.map_or(0.0, |s| s.p99_us),
                end_to_end_max_us: e2e.map_or(0.0, |s| s.max_us),
                scan_to_brake_p99_us: r.scan_to_brake.p99_us,
                scan_to_brake_max_us: r.scan_to_brake.max_us,
            }
        })
        .collect()
}

/// A soak's figures (`report.json`'s `soak`).
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    /// The windows, s.
    pub window_s: f64,
    /// Per process.
    pub memory: Vec<ProcessMemory>,
    /// Per window.
    pub latency: Vec<WindowLatency>,
    /// Every reading.
    pub rss: Vec<RssSample>,
}

/// The summary's lines: memory per process, latency per window.
pub fn summary(r: &SoakReport) -> String {
    let mut t = format!(
        "soak: resident set per process, median of the second {:.0}-minute window → of the last (max), MiB\n",
        r.window_s / 60.0
    );
    let mib = |k: u64| k as f64 / 1024.0;
    for m in &r.memory {
        t.push_str(&format!(
            "  {:<14} {:>8.1} → {:>8.1} ({:.1}); {} readings, {} pid(s)\n",
            m.process,
            mib(m.first_kib),
            mib(m.last_kib),
            mib(m.max_kib),
            m.samples,
            m.pids
        ));
    }
    t.push_str(
        "soak: latency per window, µs: chains, end to end p99 / max, scan-to-brake p99 / max\n",
    );
    for w in &r.latency {
        t.push_str(&format!(
            "  {:>7.0}-{:<7.0} s {:>8} {:>8.0} {:>8.0} {:>8.0} {:>8.0}\n",
            w.from_s,
            w.to_s,
            w.chains,
            w.end_to_end_p99_us,
            w.end_to_end_max_us,
            w.scan_to_brake_p99_us,
            w.scan_to_brake_max_us
        ));
    }
    t
}

/// The soak's verdicts: no process's memory grows, no window's latency tail grows.
pub fn verdicts(r: &SoakReport) -> Vec<Verdict> {
    let grown: Vec<String> = r
        .memory
        .iter()
        .filter(|m| m.process != SIMULATOR_PROCESS)
        .filter(|m| {
            let allowed = m.first_kib as f64 * (1.0 + RSS_GROWTH_SHARE) + RSS_GROWTH_KIB as f64;
            m.first_kib == 0 || m.last_kib as f64 > allowed
        })
        .map(|m| format!("{}: {} → {} KiB", m.process, m.first_kib, m.last_kib))
        .collect();
    let mem = r
        .memory
        .iter()
        .map(|m| format!("{} {}→{} KiB", m.process, m.first_kib, m.last_kib))
        .collect::<Vec<_>>()
        .join(", ");
    let stack = r
        .memory
        .iter()
        .filter(|m| m.process != SIMULATOR_PROCESS)
        .count();
    let mut v = vec![verdict(
        "soak: no process's memory grows",
        stack > 0 && grown.is_empty(),
        format!(
            "resident set, median of the second window → of the last: {mem} (the simulator, `{SIMULATOR_PROCESS}`, not judged: it keeps the run's ground truth); allowed +{:.0} % + {} MiB; grown or unread: {grown:?}",
            RSS_GROWTH_SHARE * 100.0,
            RSS_GROWTH_KIB / 1024
        ),
    )];
    let first = r.latency.first();
    let bound = first.map_or(0.0, |f| {
        f.end_to_end_p99_us * LATENCY_GROWTH_FACTOR + LATENCY_GROWTH_US
    });
    let worse: Vec<(f64, f64)> = r
        .latency
        .iter()
        .filter(|w| w.chains == 0 || w.end_to_end_p99_us > bound)
        .map(|w| (w.from_s, w.end_to_end_p99_us))
        .collect();
    v.push(verdict(
        "soak: the latency tail does not grow",
        r.latency.len() >= 2 && worse.is_empty(),
        format!(
            "end-to-end p99 per window (µs): {:?}; bound {bound:.0} µs ({LATENCY_GROWTH_FACTOR} × the first window's + {LATENCY_GROWTH_US} µs); windows over it or without a chain: {worse:?}",
            r.latency.iter().map(|w| w.end_to_end_p99_us.round()).collect::<Vec<_>>()
        ),
    ));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// By hand: 30 minutes in 5-minute windows read memory every 10 s (300 / 30); the CI
    /// smoke's 0.75 in 0.25 every 0.5 s (15 / 30, the floor).
    #[test]
    fn a_soak_length_gives_its_windows_or_an_error() {
        let (d, o) = SoakOptions::for_minutes(30.0, 5.0).expect("30 in 5");
        assert_eq!((d, o.window_s, o.rss_every_s), (1800.0, 300.0, 10.0));
        let (d, o) = SoakOptions::for_minutes(0.75, 0.25).expect("smoke");
        assert_eq!((d, o.window_s, o.rss_every_s), (45.0, 15.0, 0.5));
        for (m, w) in [
            (61.0, 5.0),
            (5.0, 5.0),
            (f64::NAN, 1.0),
            (10.0, 0.0),
            (10.0, -1.0),
        ] {
            let e = SoakOptions::for_minutes(m, w).expect_err("refused");
            assert!(e.to_string().contains("at most 60 minutes"), "{e}");
        }
    }

    #[test]
    fn proc_lines_are_read() {
        // a command with spaces and parentheses: the last ')' ends it
        let stat = "4242 (my (odd) name) S 17 4242 4242 0 -1 4194560";
        assert_eq!(parse_stat(stat), Some(("my (odd) name".into(), 17)));
        assert_eq!(parse_stat("garbage"), None);
        let status = "Name:\tperception\nVmPeak:\t  20000 kB\nVmRSS:\t   12345 kB\n";
        assert_eq!(parse_vm_rss_kib(status), Some(12_345));
        assert_eq!(parse_vm_rss_kib("Name:\tx\n"), None);
        // this very process: a reading of our own, and our parent's pid
        let me = std::fs::read_to_string("/proc/self/stat").expect("stat");
        let (_, ppid) = parse_stat(&me).expect("parsed");
        assert_eq!(ppid, std::os::unix::process::parent_id());
    }

    fn s(t_s: f64, process: &str, pid: u32, rss_kib: u64) -> RssSample {
        RssSample {
            t_s,
            process: process.into(),
            pid,
            rss_kib,
        }
    }

    /// Hand figures: readings every 10 s over 60 s, windows of 20 s.
    #[test]
    fn memory_is_the_second_window_against_the_last() {
        let mut v = Vec::new();
        for k in 0..=6u32 {
            let t = f64::from(k) * 10.0;
            // flat after a warm-up step
            v.push(s(t, "safety-core", 10, if k == 0 { 1_000 } else { 50_000 }));
            // grows 10 MiB a reading
            v.push(s(t, "leaky", 11, 100_000 + u64::from(k) * 10_240));
            // the simulator grows as it records: reported, not judged
            v.push(s(t, SIMULATOR_PROCESS, 12, 20_000 + u64::from(k) * 10_240));
        }
        let m = memory(&v, 20.0);
        let core = m.iter().find(|m| m.process == "safety-core").expect("core");
        assert_eq!(
            (core.first_kib, core.last_kib, core.samples),
            (50_000, 50_000, 7)
        );
        let leaky = m.iter().find(|m| m.process == "leaky").expect("leaky");
        // second window: readings at 20 and 30 s (the median of two is the upper), last: 40-60
        assert_eq!(leaky.first_kib, 100_000 + 3 * 10_240);
        assert_eq!(leaky.last_kib, 100_000 + 5 * 10_240);
        let r = SoakReport {
            window_s: 20.0,
            memory: m,
            latency: vec![],
            rss: v,
        };
        let verdicts = verdicts(&r);
        assert_eq!(verdicts[0].outcome, crate::verdicts::Outcome::Fail);
        assert!(
            verdicts[0].detail.contains("leaky"),
            "{}",
            verdicts[0].detail
        );
        assert!(!verdicts[0].detail.contains("grown or unread: [\"safety"));
        assert!(!verdicts[0].detail.contains("grown or unread: [\"hil"));
        // without the leak: passes, the simulator's growth notwithstanding
        let mut r = r;
        r.memory.retain(|m| m.process != "leaky");
        assert_eq!(
            super::verdicts(&r)[0].outcome,
            crate::verdicts::Outcome::Pass
        );
    }

    fn w(from_s: f64, p99: f64, chains: u64) -> WindowLatency {
        WindowLatency {
            from_s,
            to_s: from_s + 300.0,
            chains,
            end_to_end_p99_us: p99,
            end_to_end_max_us: p99 * 2.0,
            scan_to_brake_p99_us: p99,
            scan_to_brake_max_us: p99,
        }
    }

    #[test]
    fn windows_are_whole_and_the_remainder_joins_the_last() {
        let dets: Vec<DetRecord> = (0..70u64)
            .map(|k| DetRecord {
                tov_ns: 1_000 + k * 1_000_000_000,
                publish_ns: 0,
                boxes: vec![],
            })
            .collect();
        // a stand-in for the run's analysis: one chain per list
        let analyse = |d: &[DetRecord]| {
            let mut r = crate::latency::analyse(&[], &[], &[], &[], 1, 1, 1.0);
            r.chains = d.len() as u64;
            r
        };
        let w = window_latency(&analyse, &dets, 1_000, 70.4, 20.0);
        let spans: Vec<(f64, f64, u64)> = w.iter().map(|w| (w.from_s, w.to_s, w.chains)).collect();
        assert_eq!(
            spans,
            vec![(0.0, 20.0, 20), (20.0, 40.0, 20), (40.0, 70.4, 30)]
        );
    }

    #[test]
    fn a_latency_tail_that_grows_fails() {
        let report = |latency| SoakReport {
            window_s: 300.0,
            memory: vec![],
            latency,
            rss: vec![],
        };
        // bound 2 × 900 + 500 = 2,300 µs
        let ok = verdicts(&report(vec![w(0.0, 900.0, 10), w(300.0, 2_300.0, 10)]));
        assert_eq!(ok[1].outcome, crate::verdicts::Outcome::Pass, "{ok:?}");
        let grown = verdicts(&report(vec![w(0.0, 900.0, 10), w(300.0, 2_400.0, 10)]));
        assert_eq!(grown[1].outcome, crate::verdicts::Outcome::Fail);
        let empty = verdicts(&report(vec![w(0.0, 900.0, 10), w(300.0, 0.0, 0)]));
        assert_eq!(
            empty[1].outcome,
            crate::verdicts::Outcome::Fail,
            "a window without a chain"
        );
        let one = verdicts(&report(vec![w(0.0, 900.0, 10)]));
        assert_eq!(
            one[1].outcome,
            crate::verdicts::Outcome::Fail,
            "one window shows no trend"
        );
    }
}
