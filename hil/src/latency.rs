//! The latency chain of the safety path, stage by stage, from the stamps every message
//! carries (one monotonic clock on one host): VLP-16 packet sent (simulator) → detections
//! published (perception) → safety received → brake frame written (safety-core's status
//! stamps) → ECU received (simulator). Figures come from HDR histograms (µs, 3 significant
//! digits); the worst chain is broken down by stage.
//!
//! A packet's send time is read just before the send (the receiver's wake-up can preempt the
//! sender inside it). A list's packet is the one holding its newest firing: a list's time of
//! validity is the host time of the newest firing perception examined, and the simulator
//! stamps a packet's firings from the moment it sends it, so that firing and the packet's send
//! stamp are tens of µs apart while packets are 1.3 ms apart: the list's packet is the one sent
//! nearest its time of validity. (Taking the last packet sent *before* it would, when the
//! estimate falls a few µs before the send stamp, time the chain from the previous packet: one
//! packet period too much on most chains, and a whole stall of the simulator after a stall.)
//!
//! Scan-to-brake (the target): from the end of the last packet with an object's points
//! to the brake frame written. The worst case is an object whose points end in the first packet
//! of the window's new data, one window (packet, sector or revolution) minus one packet period
//! before the window's last packet; so `scan_to_brake = brake written − last packet sent +
//! window − packet period`.

use hdrhistogram::Histogram;
use serde::Serialize;
use std::collections::HashMap;

/// Safety cycles a second in the crowded scene: safety-core runs a cycle per detection list and
/// at least every 10 ms; streamed, a list after every packet in which objects closed (≈ 300 a
/// second), per revolution ≈ 110.
pub fn safety_cycles_per_s(per_revolution: bool) -> f64 {
    if per_revolution {
        110.0
    } else {
        300.0
    }
}

/// How long `hil bench-latency` runs to cover `cycles` safety cycles, s: 5 % over, 10 s at least.
pub fn bench_duration_s(cycles: u64, per_revolution: bool) -> f64 {
    (cycles as f64 / safety_cycles_per_s(per_revolution) * 1.05).max(10.0)
}

/// A thread that keeps a core busy (`hil bench-latency --stress`) until dropped.
#[derive(Debug)]
pub struct BusyCore {
    done: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl BusyCore {
    /// Starts spinning.
    pub fn start() -> Self {
        let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let d = std::sync::Arc::clone(&done);
        let thread = std::thread::spawn(move || {
            let mut x = 0u64;
            while !d.load(std::sync::atomic::Ordering::Relaxed) {
                x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
            }
        });
        Self {
            done,
            thread: Some(thread),
        }
    }
}

impl Drop for BusyCore {
    fn drop(&mut self) {
        self.done.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A detection list as recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct DetRecord {
    /// Time of validity, ns.
    pub tov_ns: u64,
    /// Publish time, ns.
    pub publish_ns: u64,
    /// Its boxes: centre x, y (m) and time of validity (ns).
    pub boxes: Vec<(f32, f32, u64)>,
}

/// The sweep's pass over one actor, from the simulator: the send times of the first and the
/// last packet with a return from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pass {
    /// Actor index (the scenario's order).
    pub actor: usize,
    /// First packet with a return from it, sent at, ns.
    pub first_tx_ns: u64,
    /// Last packet with a return from it, sent at, ns.
    pub last_tx_ns: u64,
    /// Actors in the object this pass is part of (1: the actor alone; see `object_passes`).
    pub members: u8,
}

/// The passes as perception's objects: actors whose footprints come within `tolerance_m` of
/// each other (`gap_m(a, b, t_ns)`, at the other pass's last return) during overlapping passes
/// are one cluster, so the object's last return is the later of theirs (transitively: a
/// chain of neighbours is one object). Each pass stays one pass of its actor, its
/// `last_tx_ns` the object's and `members` the number of actors in it.
pub fn object_passes(
    passes: &[Pass],
    mut gap_m: impl FnMut(usize, usize, u64) -> f32,
    tolerance_m: f32,
) -> Vec<Pass> {
    // a pass lasts a few ms (a vehicle near the sensor: ~10); neighbours overlap in time
    const OVERLAP_NS: u64 = 2_000_000;
    const LONGEST_PASS_NS: u64 = 200_000_000;
    let mut by_first: Vec<&Pass> = passes.iter().collect();
    by_first.sort_by_key(|p| p.first_tx_ns);
    let mut out = Vec::with_capacity(passes.len());
    let mut group: Vec<&Pass> = Vec::new();
    for p in &by_first {
        group.clear();
        group.push(p);
        let mut last = p.last_tx_ns;
        let lo = by_first.partition_point(|q| q.first_tx_ns + LONGEST_PASS_NS < p.first_tx_ns);
        let mut grown = true;
        while grown {
            grown = false;
            let mut k = lo;
            while let Some(q) = by_first
                .get(k)
                .filter(|q| q.first_tx_ns <= last + OVERLAP_NS)
            {
                k += 1;
                let overlaps = q.last_tx_ns + OVERLAP_NS >= p.first_tx_ns;
                if !overlaps || group.iter().any(|m| m.actor == q.actor) {
                    continue;
                }
                if group
                    .iter()
                    .any(|m| gap_m(m.actor, q.actor, q.last_tx_ns) < tolerance_m)
                {
                    group.push(q);
                    last = last.max(q.last_tx_ns);
                    grown = true;
                }
            }
        }
        out.push(Pass {
            last_tx_ns: last,
            members: group.len().min(255) as u8,
            ..**p
        });
    }
    out
}

/// "Last return of an object → brake frame written": per pass of the sweep over an actor, from
/// the send time of the packet with the actor's last return to the brake command written in
/// the first safety cycle that had the list holding the actor's box.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ObjectLatency {
    /// The stage's figures over the matched passes, µs.
    pub stats: StageStats,
    /// Passes matched to a box.
    pub matched: u64,
    /// Of those, passes of an object of several actors.
    pub merged: u64,
    /// Passes after detection started with no box of the actor (occluded, out of range, not
    /// clustered): not in the figures.
    pub unmatched: u64,
    /// Targets: p99.9 and max, ms.
    pub target_p999_ms: f64,
    /// Max target, ms.
    pub target_max_ms: f64,
    /// Both targets met.
    pub target_met: bool,
    /// The targets apply (they are the streamed mode's; per revolution an object waits up to a
    /// revolution by design, and `target_met` is false).
    pub judged: bool,
    /// The slowest passes, slowest first, each broken down: where the time went.
    pub slowest: Vec<SlowPass>,
    /// Matched passes that a pause of the machine (`sim::witness`) overlapped.
    pub paused_passes: u64,
    /// The figures of the passes no witnessed pause overlapped (the targets are judged on all).
    pub unpaused: StageStats,
}

/// How many of the slowest passes the report breaks down.
pub const SLOWEST_PASSES: usize = 8;

/// One pass of the sweep over an actor, broken down from its last return to the brake frame.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct SlowPass {
    /// Actor index (the scenario's order).
    pub actor: usize,
    /// The packet with its last return sent at, ns (monotonic; the run's start is in sim.json).
    pub last_tx_ns: u64,
    /// Actors in its object (1: alone).
    pub members: u8,
    /// The actor's true distance from the swing axis then, m (a near object waits longer for
    /// the sweep to pass it by the clustering reach).
    pub distance_m: f32,
    /// Last return's packet sent → the list holding its box published, µs.
    pub to_published_us: f64,
    /// Published → received by the safety cycle that wrote the brake frame, µs.
    pub to_received_us: f64,
    /// Received → brake frame written, µs.
    pub to_written_us: f64,
    /// In all, µs.
    pub total_us: f64,
    /// Of that, the time the machine was seen paused (`sim::witness`), µs.
    pub paused_us: f64,
}

/// p99.9 target of the last-return-to-brake stage, ms.
pub const OBJECT_P999_TARGET_MS: f64 = 5.0;
/// Max target of the last-return-to-brake stage, ms.
pub const OBJECT_MAX_TARGET_MS: f64 = 8.0;

/// The last-return-to-brake stage: each pass is matched to the first list (in time order, not
/// before its last return) holding a box within `radius_m(actor)` of the actor's true position
/// at the box's time (`truth(actor, tov_ns)`) and timed from within the pass; the list's brake
/// is that of the first status whose last list is this one or a later one. `pauses` (sorted,
/// `sim::witness`) are the machine's own pauses: each pass says how much of its time they took.
pub fn object_latency(
    stage: &str,
    passes: &[Pass],
    dets: &[DetRecord],
    statuses: &[StatusRecord],
    truth: impl Fn(usize, u64) -> [f32; 2],
    radius_m: impl Fn(usize) -> f32,
    pauses: &[(u64, u64)],
) -> ObjectLatency {
    let new_h = || Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).expect("valid bounds");
    let mut h = new_h();
    let mut h_unpaused = new_h();
    let mut paused_passes = 0u64;
    // lists by time; statuses by the list they had last
    let mut lists: Vec<&DetRecord> = dets.iter().collect();
    lists.sort_by_key(|d| d.tov_ns);
    let mut by_list: Vec<(u64, u64, u64)> = statuses
        .iter()
        .filter(|s| s.det_tov_ns != 0 && s.brake_written_ns != 0)
        .map(|s| (s.det_tov_ns, s.brake_written_ns, s.det_rx_ns))
        .collect();
    by_list.sort_unstable();
    let first_list = lists.first().map_or(u64::MAX, |d| d.tov_ns);
    let (mut matched, mut unmatched, mut merged) = (0u64, 0u64, 0u64);
    let mut slowest: Vec<SlowPass> = Vec::with_capacity(SLOWEST_PASSES + 1);
    for p in passes.iter().filter(|p| p.first_tx_ns > first_list) {
        let from = lists.partition_point(|d| d.tov_ns + 2_000_000 < p.last_tx_ns);
        let hit = lists
            .get(from..)
            .unwrap_or(&[])
            .iter()
            .take_while(|d| d.tov_ns < p.last_tx_ns + 500_000_000)
            .find(|d| {
                d.boxes.iter().any(|&(x, y, tov)| {
                    tov + 3_000_000 >= p.first_tx_ns && tov <= p.last_tx_ns + 1_000_000 && {
                        let q = truth(p.actor, tov);
                        (x - q[0]).hypot(y - q[1]) <= radius_m(p.actor)
                    }
                })
            });
        let Some(list) = hit else {
            unmatched += 1;
            continue;
        };
        let k = by_list.partition_point(|s| s.0 < list.tov_ns);
        let Some(&(_, written, received)) = by_list.get(k) else {
            unmatched += 1;
            continue;
        };
        let v = written.saturating_sub(p.last_tx_ns);
        let _ = h.record((v / 1000).max(1));
        let paused_ns = crate::sim::witness::overlap_ns(pauses, p.last_tx_ns, written);
        if paused_ns > 0 {
            paused_passes += 1;
        } else {
            let _ = h_unpaused.record((v / 1000).max(1));
        }
        matched += 1;
        merged += u64::from(p.members > 1);
        let us = |a: u64, b: u64| b.saturating_sub(a) as f64 / 1e3;
        let pass = SlowPass {
            actor: p.actor,
            last_tx_ns: p.last_tx_ns,
            members: p.members,
            distance_m: {
                let q = truth(p.actor, p.last_tx_ns);
                q[0].hypot(q[1])
            },
            to_published_us: us(p.last_tx_ns, list.publish_ns),
            to_received_us: us(list.publish_ns, received),
            to_written_us: us(received, written),
            total_us: us(p.last_tx_ns, written),
            paused_us: paused_ns as f64 / 1e3,
        };
        let at = slowest.partition_point(|s: &SlowPass| s.total_us >= pass.total_us);
        if at < SLOWEST_PASSES {
            slowest.insert(at, pass);
            slowest.truncate(SLOWEST_PASSES);
        }
    }
    let unpaused = stats(stage, &h_unpaused);
    let stats = stats(stage, &h);
    let target_met = matched > 0
        && stats.p999_us <= OBJECT_P999_TARGET_MS * 1000.0
        && stats.max_us <= OBJECT_MAX_TARGET_MS * 1000.0;
    ObjectLatency {
        stats,
        matched,
        merged,
        unmatched,
        target_p999_ms: OBJECT_P999_TARGET_MS,
        target_max_ms: OBJECT_MAX_TARGET_MS,
        target_met,
        judged: true,
        slowest,
        paused_passes,
        unpaused,
    }
}

/// A safety status as recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusRecord {
    /// Cycle counter.
    pub cycle: u64,
    /// The detection list used (its time of validity), ns.
    pub det_tov_ns: u64,
    /// When safety-core received it, ns.
    pub det_rx_ns: u64,
    /// When the cycle's brake frame was written, ns.
    pub brake_written_ns: u64,
}

/// Stage names, in chain order; the last is end to end.
pub const STAGES: [&str; 5] = [
    "packet sent → detections published",
    "published → safety received",
    "safety received → brake frame written",
    "brake frame written → ECU received",
    "end to end: packet sent → ECU received",
];

/// Figures of one stage, µs.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StageStats {
    /// Stage.
    pub stage: String,
    /// Samples.
    pub count: u64,
    /// µs.
    pub min_us: f64,
    /// µs.
    pub p50_us: f64,
    /// µs.
    pub p99_us: f64,
    /// µs.
    pub p999_us: f64,
    /// µs.
    pub max_us: f64,
}

/// The whole report.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LatencyReport {
    /// Perception window: sector or revolution, ms.
    pub window_ms: f64,
    /// Chains complete from packet to ECU.
    pub chains: u64,
    /// Detection lists the recorder saw that no status used or whose brake frame was not found.
    pub unmatched: u64,
    /// Per stage.
    pub stages: Vec<StageStats>,
    /// Scan-to-brake (worst placement of the object in the window), µs.
    pub scan_to_brake: StageStats,
    /// Target for the worst scan-to-brake, ms.
    pub target_ms: f64,
    /// Worst scan-to-brake ≤ target.
    pub target_met: bool,
    /// The worst chain's stages, µs (same order as `stages`).
    pub worst_chain_us: Vec<f64>,
    /// Last return of an object → brake frame written, objects as perception must cluster
    /// them (actors within the clustering tolerance of each other are one; `object_passes`):
    /// the figure the targets judge.
    pub object: Option<ObjectLatency>,
    /// The same timed from each actor's own last return (an actor merged with a neighbour
    /// waits for the sweep over the neighbour too).
    pub per_actor: Option<ObjectLatency>,
    /// Every chain's scan-to-brake, ms (for the histogram plot).
    #[serde(skip)]
    pub scan_to_brake_ms: Vec<f64>,
}

fn stats(name: &str, h: &Histogram<u64>) -> StageStats {
    StageStats {
        stage: name.into(),
        count: h.len(),
        min_us: h.min() as f64,
        p50_us: h.value_at_quantile(0.5) as f64,
        p99_us: h.value_at_quantile(0.99) as f64,
        p999_us: h.value_at_quantile(0.999) as f64,
        max_us: h.max() as f64,
    }
}

/// The send time of the packet holding a list's newest firing: the packet sent nearest the
/// list's time of validity (module docs); `None` without packets. `tx_ns` sorted.
pub fn packet_of(tx_ns: &[u64], tov_ns: u64) -> Option<u64> {
    let i = tx_ns.partition_point(|t| *t <= tov_ns);
    let before = i.checked_sub(1).and_then(|k| tx_ns.get(k)).copied();
    let after = tx_ns.get(i).copied();
    match (before, after) {
        (Some(b), Some(a)) => Some(if tov_ns - b <= a - tov_ns { b } else { a }),
        (b, a) => b.or(a),
    }
}

/// Builds the chains and their statistics. `tx_ns` sorted; `brake_rx` in reception order
/// (rx ns, cycle low 8 bits, as the brake frame carries it). `window_ns` is the sector (or revolution) duration.
pub fn analyse(
    tx_ns: &[u64],
    dets: &[DetRecord],
    statuses: &[StatusRecord],
    brake_rx: &[(u64, u8)],
    window_ns: u64,
    packet_period_ns: u64,
    target_ms: f64,
) -> LatencyReport {
    let new_h = || Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).expect("valid bounds");
    let mut hs: Vec<Histogram<u64>> = (0..STAGES.len()).map(|_| new_h()).collect();
    let mut s2b = new_h();
    // first status that used each detection list
    let mut first_use: HashMap<u64, StatusRecord> = HashMap::new();
    for s in statuses {
        if s.det_tov_ns != 0 {
            first_use.entry(s.det_tov_ns).or_insert(*s);
        }
    }
    let (mut chains, mut unmatched) = (0u64, 0u64);
    let mut worst: (u64, Vec<f64>) = (0, Vec::new());
    let mut samples_ms = Vec::with_capacity(dets.len());
    for d in dets {
        let Some(s) = first_use.get(&d.tov_ns) else {
            unmatched += 1;
            continue;
        };
        let Some(sent) = packet_of(tx_ns, d.tov_ns) else {
            unmatched += 1;
            continue;
        };
        let w = s.brake_written_ns;
        let c8 = (s.cycle & 0xFF) as u8;
        let j = brake_rx.partition_point(|(t, _)| *t < w);
        let ecu = brake_rx
            .get(j..)
            .unwrap_or(&[])
            .iter()
            .take(16)
            .find(|(t, c)| *c == c8 && *t >= w && *t - w < 100_000_000)
            .map(|(t, _)| *t);
        let Some(ecu) = ecu.filter(|_| w != 0) else {
            unmatched += 1;
            continue;
        };
        let pts = [sent, d.publish_ns, s.det_rx_ns, w, ecu];
        if pts.windows(2).any(|p| p[1] < p[0]) {
            unmatched += 1;
            continue;
        }
        let st: Vec<u64> = pts.windows(2).map(|p| p[1] - p[0]).collect();
        for (h, v) in hs.iter_mut().zip(st.iter()) {
            let _ = h.record((*v / 1000).max(1));
        }
        let e2e = ecu - sent;
        let _ = hs[STAGES.len() - 1].record((e2e / 1000).max(1));
        let scan = (w - sent) + window_ns.saturating_sub(packet_period_ns);
        let _ = s2b.record((scan / 1000).max(1));
        samples_ms.push(scan as f64 / 1e6);
        if e2e > worst.0 {
            let mut v: Vec<f64> = st.iter().map(|x| *x as f64 / 1000.0).collect();
            v.push(e2e as f64 / 1000.0);
            worst = (e2e, v);
        }
        chains += 1;
    }
    let scan_to_brake = stats("scan to brake (worst placement in the window)", &s2b);
    LatencyReport {
        window_ms: window_ns as f64 / 1e6,
        chains,
        unmatched,
        stages: STAGES.iter().zip(&hs).map(|(n, h)| stats(n, h)).collect(),
        target_met: chains > 0 && scan_to_brake.max_us <= target_ms * 1000.0,
        scan_to_brake,
        target_ms,
        worst_chain_us: worst.1,
        object: None,
        per_actor: None,
        scan_to_brake_ms: samples_ms,
    }
}

impl LatencyReport {
    /// A table for the terminal.
    pub fn table(&self) -> String {
        let mut t = format!(
            "latency over {} chains ({} unmatched), window {:.1} ms, µs:\n  {:<48} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
            self.chains, self.unmatched, self.window_ms, "stage", "count", "min", "p50", "p99", "p99.9", "max"
        );
        for s in self
            .stages
            .iter()
            .chain(std::iter::once(&self.scan_to_brake))
        {
            t.push_str(&format!(
                "  {:<48} {:>8} {:>9.0} {:>9.0} {:>9.0} {:>9.0} {:>9.0}\n",
                s.stage, s.count, s.min_us, s.p50_us, s.p99_us, s.p999_us, s.max_us
            ));
        }
        t.push_str(&format!(
            "  worst chain (µs per stage): {:?}\n  scan-to-brake worst {:.2} ms vs target {:.1} ms: {}\n",
            self.worst_chain_us,
            self.scan_to_brake.max_us / 1000.0,
            self.target_ms,
            if self.target_met { "met" } else { "NOT met" }
        ));
        if let Some(o) = &self.object {
            let s = &o.stats;
            t.push_str(&format!(
                "  {:<48} {:>8} {:>9.0} {:>9.0} {:>9.0} {:>9.0} {:>9.0}\n",
                s.stage, s.count, s.min_us, s.p50_us, s.p99_us, s.p999_us, s.max_us,
            ));
            if let Some(a) = &self.per_actor {
                let s = &a.stats;
                t.push_str(&format!(
                    "  {:<48} {:>8} {:>9.0} {:>9.0} {:>9.0} {:>9.0} {:>9.0}\n",
                    s.stage, s.count, s.min_us, s.p50_us, s.p99_us, s.p999_us, s.max_us,
                ));
            }
            t.push_str(&format!(
                "  last return of an object → brake: p99.9 {:.2} ms (target {:.1}), max {:.2} ms (target {:.1}): {}; {} passes matched ({} of an object of several actors), {} without a box\n",
                o.stats.p999_us / 1000.0, o.target_p999_ms, o.stats.max_us / 1000.0, o.target_max_ms,
                match (o.judged, o.target_met) {
                    (false, _) => "not judged (the targets are the streamed mode's)",
                    (true, true) => "met",
                    (true, false) => "NOT met",
                },
                o.matched, o.merged, o.unmatched
            ));
            t.push_str(&format!(
                "  of those, {} overlapped a witnessed pause of the machine; the others: p99.9 {:.2} ms, max {:.2} ms\n",
                o.paused_passes,
                o.unpaused.p999_us / 1000.0,
                o.unpaused.max_us / 1000.0
            ));
            t.push_str("  slowest (actor, actors in its object, distance m, ms: to published + to safety + to brake = total; of it paused):\n");
            for p in &o.slowest {
                t.push_str(&format!(
                    "    {:>3} {:>2} {:>5.1}  {:>6.2} + {:>6.2} + {:>6.2} = {:>6.2}; {:>6.2}\n",
                    p.actor,
                    p.members,
                    p.distance_m,
                    p.to_published_us / 1e3,
                    p.to_received_us / 1e3,
                    p.to_written_us / 1e3,
                    p.total_us / 1e3,
                    p.paused_us / 1e3
                ));
            }
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bench_covers_its_cycles_with_5_percent_to_spare() {
        // 100,000 cycles at 300/s streamed: 333.3 s, + 5 % = 350 s; at 110/s: 954.5 s
        assert!((bench_duration_s(100_000, false) - 350.0).abs() < 1e-9);
        assert!((bench_duration_s(100_000, true) - 954.545_454_545).abs() < 1e-6);
        // a short one runs 10 s all the same
        assert_eq!(bench_duration_s(100, false), 10.0);
    }

    #[test]
    fn chains_are_matched_and_measured() {
        const MS: u64 = 1_000_000;
        // packets every 1.327 ms; a window closes at the packet received at 100 ms
        let tx: Vec<u64> = (0..100).map(|k| k * 1_327_000).collect();
        let last = tx[75];
        let dets = [DetRecord {
            tov_ns: last + 50_000,
            publish_ns: last + 6 * MS,
            boxes: vec![],
        }];
        let st = [
            StatusRecord {
                cycle: 70_000,
                det_tov_ns: 0,
                det_rx_ns: 0,
                brake_written_ns: last,
            },
            StatusRecord {
                cycle: 70_001,
                det_tov_ns: last + 50_000,
                det_rx_ns: last + 7 * MS,
                brake_written_ns: last + 7 * MS + 20_000,
            },
        ];
        let rx = [
            (last + 1000, (70_000u64 & 0xFF) as u8),
            (last + 7 * MS + 90_000, (70_001u64 & 0xFF) as u8),
        ];
        let r = analyse(&tx, &dets, &st, &rx, 10 * MS, 1_327_000, 16.0);
        assert_eq!((r.chains, r.unmatched), (1, 0));
        let us: Vec<f64> = r.stages.iter().map(|s| s.max_us).collect();
        // HDR histograms keep 3 significant digits
        for (got, want) in us.iter().zip([6000.0, 1000.0, 20.0, 70.0, 7090.0]) {
            assert!((got - want).abs() <= want * 1e-3 + 0.5, "{us:?}");
        }
        // 7.02 ms from the last packet to the brake + 10 ms window − one packet
        assert!(
            (r.scan_to_brake.max_us - (7020.0 + 10_000.0 - 1327.0)).abs() < 20.0,
            "{r:?}"
        );
        assert!(r.target_met);
        assert_eq!(r.worst_chain_us.len(), STAGES.len());
        // a list no status used is counted, not dropped silently
        let r = analyse(
            &tx,
            &[DetRecord {
                tov_ns: 5,
                publish_ns: 6,
                boxes: vec![],
            }],
            &st,
            &rx,
            10 * MS,
            1,
            15.0,
        );
        assert_eq!((r.chains, r.unmatched), (0, 1));
        assert!(!r.target_met);
    }

    /// The list's packet is the one sent nearest its newest firing, whether the send stamp was
    /// read just before or just after that time, and after a stall of the simulator too.
    #[test]
    fn a_list_is_timed_from_the_packet_holding_its_newest_firing() {
        // packets every 1.327 ms; the simulator stalled 30 ms before the packet at 60 ms
        let mut tx: Vec<u64> = (0..20).map(|k| k * 1_327_000).collect();
        let stalled = tx[19] + 30_000_000;
        tx.extend((0..5).map(|k| stalled + k * 1_327_000));
        // send stamp read 20 µs after the firing / 30 µs before it
        assert_eq!(packet_of(&tx, tx[5] - 20_000), Some(tx[5]));
        assert_eq!(packet_of(&tx, tx[5] + 30_000), Some(tx[5]));
        // after the stall: the packet sent after it, not the one 30 ms before
        assert_eq!(packet_of(&tx, stalled - 20_000), Some(stalled));
        assert_eq!(packet_of(&tx, 0), Some(0));
        assert_eq!(packet_of(&tx, u64::MAX), tx.last().copied());
        assert_eq!(packet_of(&[], 5), None);
    }

    /// Two workers touching are one object, timed from the later last return; a third one
    /// touching the second joins them; one far off, or one touching but swept a revolution
    /// later, stays alone.
    #[test]
    fn actors_within_the_clustering_tolerance_are_one_object() {
        const MS: u64 = 1_000_000;
        let pass = |actor, first, last| Pass {
            actor,
            first_tx_ns: first * MS,
            last_tx_ns: last * MS,
            members: 1,
        };
        let passes = [
            pass(0, 100, 102),
            pass(1, 101, 104),
            pass(2, 104, 106),
            pass(3, 101, 103),
            pass(1, 200, 203),
        ];
        // footprint gaps: 0-1 0.2 m, 1-2 0.3 m, 0-2 0.8 m, 3 is 5 m from everyone
        let gap = |a: usize, b: usize, _t: u64| match (a.min(b), a.max(b)) {
            (0, 1) => 0.2,
            (1, 2) => 0.3,
            (0, 2) => 0.8,
            _ => 5.0,
        };
        let o = object_passes(&passes, gap, 0.46);
        let got: Vec<(usize, u64, u64, u8)> = o
            .iter()
            .map(|p| (p.actor, p.first_tx_ns / MS, p.last_tx_ns / MS, p.members))
            .collect();
        assert_eq!(
            got,
            vec![
                (0, 100, 106, 3),
                (1, 101, 106, 3),
                (3, 101, 103, 1),
                (2, 104, 106, 3),
                (1, 200, 203, 1),
            ]
        );
    }

    /// A pass is timed from its last packet to the brake of the first status that had the list
    /// with the actor's box; a pass with no box of the actor is counted, not timed.
    #[test]
    fn object_latency_is_timed_from_the_last_return() {
        const MS: u64 = 1_000_000;
        let passes = [
            Pass {
                actor: 0,
                first_tx_ns: 100 * MS,
                last_tx_ns: 103 * MS,
                members: 1,
            },
            Pass {
                actor: 0,
                first_tx_ns: 200 * MS,
                last_tx_ns: 203 * MS,
                members: 1,
            },
            Pass {
                actor: 1,
                first_tx_ns: 150 * MS,
                last_tx_ns: 151 * MS,
                members: 1,
            },
        ];
        let dets = [
            DetRecord {
                tov_ns: 50 * MS,
                publish_ns: 0,
                boxes: vec![],
            },
            // the box of pass 1 (its time the middle of its returns), in the list at 105 ms
            DetRecord {
                tov_ns: 105 * MS,
                publish_ns: 105_200_000,
                boxes: vec![(4.0, 1.0, 101 * MS)],
            },
            // a box elsewhere: pass 3 (actor 1 at 10, 10) has none
            DetRecord {
                tov_ns: 153 * MS,
                publish_ns: 0,
                boxes: vec![(0.0, -5.0, 150 * MS)],
            },
            DetRecord {
                tov_ns: 206 * MS,
                publish_ns: 206_300_000,
                boxes: vec![(4.1, 1.0, 201 * MS)],
            },
        ];
        let st = |det_ns: u64, rx_ns: u64, written_ns: u64| StatusRecord {
            cycle: 0,
            det_tov_ns: det_ns,
            det_rx_ns: rx_ns,
            brake_written_ns: written_ns,
        };
        // the status with the 105 ms list writes its brake at 106.5 ms; the 206 ms list comes
        // with a later one in the same cycle, written at 209 ms (statuses in any order)
        let statuses = [
            st(105 * MS, 105_400_000, 106_500_000),
            st(50 * MS, 51 * MS, 60 * MS),
            st(153 * MS, 153_500_000, 154 * MS),
            st(207 * MS, 207_500_000, 209 * MS),
        ];
        let truth = |a: usize, _t: u64| if a == 0 { [4.0, 1.0] } else { [10.0, 10.0] };
        // the machine was seen paused from 204 to 205.5 ms (inside the second pass's 203-209
        // ms) and at 300 ms (after both)
        let pauses = [(204 * MS, 205_500_000), (300 * MS, 302 * MS)];
        let o = object_latency("t", &passes, &dets, &statuses, truth, |_| 0.85, &pauses);
        assert_eq!((o.matched, o.unmatched), (2, 1));
        // the first pass alone is unpaused: its 3.5 ms is all the unpaused figures hold
        assert_eq!(o.paused_passes, 1);
        assert_eq!(o.unpaused.count, 1);
        // (the histogram's 3 significant digits)
        assert!(
            (o.unpaused.max_us - 3500.0).abs() <= 3.5,
            "{:?}",
            o.unpaused
        );
        // every matched pass's time, ms (two passes: both among the slowest eight)
        let mut s: Vec<f64> = o.slowest.iter().map(|p| p.total_us / 1e3).collect();
        s.sort_by(f64::total_cmp);
        assert!(
            (s[0] - 3.5).abs() < 1e-9 && (s[1] - 6.0).abs() < 1e-9,
            "{s:?}"
        );
        // the slowest first, broken down: 203 ms → published 206.3 → received (with the later
        // list) 207.5 → written 209
        let slow: Vec<[f64; 4]> = o
            .slowest
            .iter()
            .map(|p| {
                [
                    p.to_published_us,
                    p.to_received_us,
                    p.to_written_us,
                    p.total_us,
                ]
            })
            .collect();
        let want = [
            [3300.0, 1200.0, 1500.0, 6000.0],
            [2200.0, 200.0, 1100.0, 3500.0],
        ];
        assert_eq!(slow.len(), 2, "{slow:?}");
        for (got, want) in slow.iter().zip(want) {
            for (g, w) in got.iter().zip(want) {
                assert!((g - w).abs() < 1e-6, "{slow:?}");
            }
        }
        assert_eq!(o.slowest[0].last_tx_ns, 203 * MS);
        assert_eq!(
            (o.slowest[0].paused_us, o.slowest[1].paused_us),
            (1500.0, 0.0)
        );
    }
}
