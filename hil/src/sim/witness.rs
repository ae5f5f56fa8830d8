//! A witness of the machine's own pauses: one thread per CPU, pinned to it, at the highest
//! real-time priority of the run, that does nothing but sleep 1 ms and note every wake-up more
//! than 1 ms late. Such a thread wakes within tens of µs; when it does not, nothing else ran on
//! that CPU either (the hypervisor paused the virtual CPU, an interrupt storm), so a latency
//! figure that spans a witnessed pause says where its time went (a process may have been on the
//! other CPU: a pause is a candidate explanation, not a proof). The witness judges nothing: the latency targets are judged on
//! every pass; the report only says which of the slowest passes a pause overlapped.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The witnessed pauses: `from_ns,to_ns` (monotonic, the clock every message is stamped with).
pub const PAUSES_FILE: &str = "pauses.csv";
/// The witness sleeps this long, ns.
pub const PERIOD_NS: u64 = 1_000_000;
/// A wake-up this much later than asked is a pause, ns.
pub const LATE_NS: u64 = 1_000_000;
/// At most this many pauses are kept (the rest are counted, never dropped unsaid).
pub const CAPACITY: usize = 100_000;
/// SCHED_FIFO priority: above the safety core's 80.
pub const FIFO_PRIORITY: u8 = 90;

/// What the witness saw.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WitnessRun {
    /// It ran SCHED_FIFO (without that, its lateness includes ordinary scheduling).
    pub fifo: bool,
    /// The CPU it was pinned to (None: pinning refused, it ran where the kernel put it).
    pub cpu: Option<usize>,
    /// Sleeps made.
    pub wakeups: u64,
    /// Pauses, `(from_ns, to_ns)`: from when it should have woken to when it did.
    pub pauses: Vec<(u64, u64)>,
    /// Pauses over [`CAPACITY`], counted only.
    pub over_capacity: u64,
}

/// The pause a sleep of `period_ns` begun at `slept_ns` and ended at `woke_ns` shows, if its
/// wake-up was more than `late_ns` late: from the time it was due to the time it woke.
pub fn pause_of(slept_ns: u64, woke_ns: u64, period_ns: u64, late_ns: u64) -> Option<(u64, u64)> {
    let due = slept_ns.saturating_add(period_ns);
    (woke_ns.saturating_sub(due) > late_ns).then_some((due, woke_ns))
}

/// How long the pauses (sorted by start, not overlapping) overlap `[from_ns, to_ns]`, ns.
pub fn overlap_ns(pauses: &[(u64, u64)], from_ns: u64, to_ns: u64) -> u64 {
    // the first pause ending after `from_ns`
    let k = pauses.partition_point(|p| p.1 <= from_ns);
    pauses
        .get(k..)
        .unwrap_or(&[])
        .iter()
        .take_while(|p| p.0 < to_ns)
        .map(|p| p.1.min(to_ns).saturating_sub(p.0.max(from_ns)))
        .sum()
}

/// The union of pauses seen on several CPUs, sorted and without overlaps.
pub fn merge(mut pauses: Vec<(u64, u64)>) -> Vec<(u64, u64)> {
    pauses.sort_unstable();
    let mut out: Vec<(u64, u64)> = Vec::with_capacity(pauses.len());
    for p in pauses {
        match out.last_mut() {
            Some(last) if p.0 <= last.1 => last.1 = last.1.max(p.1),
            _ => out.push(p),
        }
    }
    out
}

/// The times the machine itself stood still: its witnessed pauses and its ECU's stalls, each
/// over a minimum length, `(from_ns, to_ns)` on CLOCK_MONOTONIC. What the stack did within one,
/// or within its inputs' max age after it, is the machine's doing, not the stack's.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MachineStops {
    spans_ns: Vec<(u64, u64)>,
}

impl MachineStops {
    /// The pauses (the witnesses') and the ECU's stalls (`(t_s, late_ms)`: the stalled cycle's
    /// time since `start_ns`, s, and how late it began, ms) longer than `min_ns`.
    pub fn new(
        pauses_ns: &[(u64, u64)],
        ecu_stalls: &[(f64, f64)],
        start_ns: u64,
        min_ns: u64,
    ) -> Self {
        let stalls = ecu_stalls.iter().map(|&(t_s, late_ms)| {
            let end = start_ns.saturating_add((t_s * 1e9) as u64);
            (end.saturating_sub((late_ms * 1e6) as u64), end)
        });
        Self {
            spans_ns: pauses_ns
                .iter()
                .copied()
                .chain(stalls)
                .filter(|(from, to)| to.saturating_sub(*from) > min_ns)
                .collect(),
        }
    }

    /// Whether `t_ns` is within a stop or at most `after_ns` after one ended.
    pub fn explain(&self, t_ns: u64, after_ns: u64) -> bool {
        self.spans_ns
            .iter()
            .any(|&(from, to)| t_ns >= from && t_ns <= to.saturating_add(after_ns))
    }
}

/// Starts one witness per CPU of this machine; each runs until `done` and returns what it saw.
pub fn spawn_per_cpu(
    done: &Arc<AtomicBool>,
) -> std::io::Result<Vec<std::thread::JoinHandle<WitnessRun>>> {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    (0..cpus).map(|cpu| spawn(cpu, Arc::clone(done))).collect()
}

/// Starts the witness pinned to `cpu`; it runs until `done` and returns what it saw.
pub fn spawn(
    cpu: usize,
    done: Arc<AtomicBool>,
) -> std::io::Result<std::thread::JoinHandle<WitnessRun>> {
    std::thread::Builder::new()
        .name(format!("pause-witness-{cpu}"))
        .spawn(move || {
            let mut set = rustix::thread::CpuSet::new();
            set.set(cpu);
            let pinned = rustix::thread::sched_setaffinity(None, &set)
                .inspect_err(|e| log::warn!("pause witness: not pinned to CPU {cpu} ({e})"))
                .is_ok();
            let fifo = process_args::realtime::raise_thread_to_fifo(FIFO_PRIORITY)
                .inspect_err(|e| log::warn!("pause witness: SCHED_FIFO not permitted ({e}); its pauses include ordinary scheduling delays"))
                .is_ok();
            let mut run = WitnessRun {
                fifo,
                cpu: pinned.then_some(cpu),
                pauses: Vec::with_capacity(1024),
                ..Default::default()
            };
            while !done.load(Ordering::Relaxed) {
                let slept = ipc_schema::clock::monotonic_ns();
                std::thread::sleep(Duration::from_nanos(PERIOD_NS));
                let woke = ipc_schema::clock::monotonic_ns();
                run.wakeups += 1;
                if let Some(p) = pause_of(slept, woke, PERIOD_NS, LATE_NS) {
                    if run.pauses.len() < CAPACITY {
                        run.pauses.push(p);
                    } else {
                        run.over_capacity += 1;
                    }
                }
            }
            run
        })
}

/// The pauses as [`PAUSES_FILE`] holds them.
pub fn to_csv(pauses: &[(u64, u64)]) -> String {
    let mut s = String::from("from_ns,to_ns\n");
    for (f, t) in pauses {
        s.push_str(&format!("{f},{t}\n"));
    }
    s
}

/// Reads [`PAUSES_FILE`]'s text; a bad line is an error naming it.
pub fn from_csv(text: &str) -> Result<Vec<(u64, u64)>, String> {
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate().skip(1) {
        let p = line
            .split_once(',')
            .and_then(|(f, t)| Some((f.parse::<u64>().ok()?, t.parse::<u64>().ok()?)))
            .filter(|(f, t)| f <= t)
            .ok_or_else(|| {
                format!(
                    "{PAUSES_FILE} line {}: {line:?} is not from_ns,to_ns",
                    k + 1
                )
            })?;
        out.push(p);
    }
    out.sort_unstable();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wake_up_over_the_threshold_is_a_pause_from_its_due_time() {
        // slept at 10 ms for 1 ms: due at 11 ms
        assert_eq!(pause_of(10_000_000, 11_900_000, PERIOD_NS, LATE_NS), None);
        assert_eq!(pause_of(10_000_000, 12_000_000, PERIOD_NS, LATE_NS), None);
        assert_eq!(
            pause_of(10_000_000, 15_500_000, PERIOD_NS, LATE_NS),
            Some((11_000_000, 15_500_000))
        );
        // a clock that did not move is no pause
        assert_eq!(pause_of(10_000_000, 10_000_000, PERIOD_NS, LATE_NS), None);
    }

    #[test]
    fn overlap_is_the_pause_time_inside_the_interval() {
        let p = [(10, 20), (30, 35), (50, 80)];
        assert_eq!(overlap_ns(&p, 0, 5), 0);
        assert_eq!(overlap_ns(&p, 15, 32), 5 + 2);
        assert_eq!(overlap_ns(&p, 20, 30), 0);
        assert_eq!(overlap_ns(&p, 0, 100), 10 + 5 + 30);
        assert_eq!(overlap_ns(&p, 60, 70), 10);
        assert_eq!(overlap_ns(&[], 0, 100), 0);
    }

    #[test]
    fn pauses_of_several_cpus_merge_into_their_union() {
        let a = vec![(50, 60), (10, 20), (15, 30), (30, 31), (70, 70)];
        assert_eq!(merge(a), vec![(10, 31), (50, 60), (70, 70)]);
        assert_eq!(merge(vec![]), vec![]);
    }

    #[test]
    fn the_file_round_trips_and_refuses_a_bad_line() {
        let p = vec![(1, 2), (5, 9)];
        assert_eq!(from_csv(&to_csv(&p)), Ok(p));
        let e = from_csv("from_ns,to_ns\n1,2\n9,5\n").unwrap_err();
        assert!(e.contains("line 3"), "{e}");
        assert!(from_csv("from_ns,to_ns\nx\n").is_err());
    }
}

#[cfg(test)]
mod stops_tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_stop_explains_what_falls_within_it_and_its_allowance_after() {
        // a witnessed pause 100-125 ms, a 5 ms one (under the 10 ms minimum: none), and the
        // ECU's cycle at 1.000 s since a start at 1 s begun 24 ms late: a stall 1.976-2.000 s
        let stops = MachineStops::new(
            &[(100 * MS, 125 * MS), (300 * MS, 305 * MS)],
            &[(1.0, 24.0)],
            1_000 * MS,
            10 * MS,
        );
        let allowance = 50 * MS;
        assert!(!stops.explain(99 * MS, allowance));
        assert!(stops.explain(100 * MS, allowance));
        assert!(stops.explain(175 * MS, allowance)); // 125 + 50
        assert!(!stops.explain(176 * MS, allowance));
        assert!(!stops.explain(302 * MS, allowance)); // the short pause is no stop
        assert!(!stops.explain(1_975 * MS, allowance));
        assert!(stops.explain(1_976 * MS, allowance));
        assert!(stops.explain(2_050 * MS, allowance));
        assert!(!stops.explain(2_051 * MS, allowance));
    }
}
