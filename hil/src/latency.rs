//! The latency chain of the safety path, stage by stage, from the stamps every message
//! carries (one monotonic clock on one host): VLP-16 packet sent (simulator) → sector or
//! revolution assembled (perception's reception of its last packet = the detection list's time
//! of validity) → detections published → safety received → brake frame written (safety-core's
//! status stamps) → ECU received (simulator). Figures come from HDR histograms (µs, 3
//! significant digits); the worst chain is broken down by stage.
//!
//! Scan-to-brake (the target): from the end of the last packet with an object's points
//! to the brake frame written. The worst case is an object whose points end in the first packet
//! of the window's new data, one window (sector or revolution) minus one packet period before
//! the window's last packet; so `scan_to_brake = brake written − last packet sent + window −
//! packet period`.

use hdrhistogram::Histogram;
use serde::Serialize;
use std::collections::HashMap;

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
    /// Passes after detection started with no box of the actor (occluded, out of range, not
    /// clustered): not in the figures.
    pub unmatched: u64,
    /// Targets: p99.9 and max, ms.
    pub target_p999_ms: f64,
    /// Max target, ms.
    pub target_max_ms: f64,
    /// Both targets met.
    pub target_met: bool,
    /// The passes' figures, ms (for the plot).
    #[serde(skip)]
    pub samples_ms: Vec<f64>,
}

/// p99.9 target of the last-return-to-brake stage, ms.
pub const OBJECT_P999_TARGET_MS: f64 = 5.0;
/// Max target of the last-return-to-brake stage, ms.
pub const OBJECT_MAX_TARGET_MS: f64 = 8.0;

/// The last-return-to-brake stage: each pass is matched to the first list (in time order, not
/// before its last return) holding a box within `radius_m(actor)` of the actor's true position
/// at the box's time (`truth(actor, tov_ns)`) and timed from within the pass; the list's brake
/// is that of the first status whose last list is this one or a later one.
pub fn object_latency(
    passes: &[Pass],
    dets: &[DetRecord],
    statuses: &[StatusRecord],
    truth: impl Fn(usize, u64) -> [f32; 2],
    radius_m: impl Fn(usize) -> f32,
) -> ObjectLatency {
    let new_h = || Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).expect("valid bounds");
    let mut h = new_h();
    // lists by time; statuses by the list they had last
    let mut lists: Vec<&DetRecord> = dets.iter().collect();
    lists.sort_by_key(|d| d.tov_ns);
    let mut by_list: Vec<(u64, u64)> = statuses
        .iter()
        .filter(|s| s.det_tov_ns != 0 && s.brake_written_ns != 0)
        .map(|s| (s.det_tov_ns, s.brake_written_ns))
        .collect();
    by_list.sort_unstable();
    let first_list = lists.first().map_or(u64::MAX, |d| d.tov_ns);
    let (mut matched, mut unmatched) = (0u64, 0u64);
    let mut samples = Vec::new();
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
        let Some(&(_, written)) = by_list.get(k) else {
            unmatched += 1;
            continue;
        };
        let v = written.saturating_sub(p.last_tx_ns);
        let _ = h.record((v / 1000).max(1));
        samples.push(v as f64 / 1e6);
        matched += 1;
    }
    let stats = stats("last return of an object → brake frame written", &h);
    let target_met = matched > 0
        && stats.p999_us <= OBJECT_P999_TARGET_MS * 1000.0
        && stats.max_us <= OBJECT_MAX_TARGET_MS * 1000.0;
    ObjectLatency {
        stats,
        matched,
        unmatched,
        target_p999_ms: OBJECT_P999_TARGET_MS,
        target_max_ms: OBJECT_MAX_TARGET_MS,
        target_met,
        samples_ms: samples,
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
pub const STAGES: [&str; 6] = [
    "packet sent → window assembled",
    "assembled → detections published",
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
    /// Last return of an object → brake frame written.
    pub object: Option<ObjectLatency>,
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
        // the last packet sent before perception received the window's last packet
        let i = tx_ns.partition_point(|t| *t <= d.tov_ns);
        let Some(&sent) = i.checked_sub(1).and_then(|k| tx_ns.get(k)) else {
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
        let pts = [sent, d.tov_ns, d.publish_ns, s.det_rx_ns, w, ecu];
        if pts.windows(2).any(|p| p[1] < p[0]) {
            unmatched += 1;
            continue;
        }
        let st: Vec<u64> = pts.windows(2).map(|p| p[1] - p[0]).collect();
        for (h, v) in hs.iter_mut().zip(st.iter()) {
            let _ = h.record((*v / 1000).max(1));
        }
        let e2e = ecu - sent;
        let _ = hs[5].record((e2e / 1000).max(1));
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
                "  {:<48} {:>8} {:>9.0} {:>9.0} {:>9.0} {:>9.0} {:>9.0}\n  last return → brake: p99.9 {:.2} ms (target {:.1}), max {:.2} ms (target {:.1}): {}; {} passes matched, {} without a box\n",
                s.stage, s.count, s.min_us, s.p50_us, s.p99_us, s.p999_us, s.max_us,
                s.p999_us / 1000.0, o.target_p999_ms, s.max_us / 1000.0, o.target_max_ms,
                if o.target_met { "met" } else { "NOT met" }, o.matched, o.unmatched
            ));
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        for (got, want) in us.iter().zip([50.0, 5950.0, 1000.0, 20.0, 70.0, 7090.0]) {
            assert!((got - want).abs() <= want * 1e-3 + 0.5, "{us:?}");
        }
        // 7.02 ms from the last packet to the brake + 10 ms window − one packet
        assert!(
            (r.scan_to_brake.max_us - (7020.0 + 10_000.0 - 1327.0)).abs() < 20.0,
            "{r:?}"
        );
        assert!(r.target_met);
        assert_eq!(r.worst_chain_us.len(), 6);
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
            },
            Pass {
                actor: 0,
                first_tx_ns: 200 * MS,
                last_tx_ns: 203 * MS,
            },
            Pass {
                actor: 1,
                first_tx_ns: 150 * MS,
                last_tx_ns: 151 * MS,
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
                publish_ns: 0,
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
                publish_ns: 0,
                boxes: vec![(4.1, 1.0, 201 * MS)],
            },
        ];
        let st = |det_ns: u64, written_ns: u64| StatusRecord {
            cycle: 0,
            det_tov_ns: det_ns,
            det_rx_ns: 0,
            brake_written_ns: written_ns,
        };
        // the status with the 105 ms list writes its brake at 106.5 ms; the 206 ms list comes
        // with a later one in the same cycle, written at 209 ms (statuses in any order)
        let statuses = [
            st(105 * MS, 106_500_000),
            st(50 * MS, 60 * MS),
            st(153 * MS, 154 * MS),
            st(207 * MS, 209 * MS),
        ];
        let truth = |a: usize, _t: u64| if a == 0 { [4.0, 1.0] } else { [10.0, 10.0] };
        let o = object_latency(&passes, &dets, &statuses, truth, |_| 0.85);
        assert_eq!((o.matched, o.unmatched), (2, 1));
        let mut s = o.samples_ms.clone();
        s.sort_by(f64::total_cmp);
        assert!(
            (s[0] - 3.5).abs() < 1e-9 && (s[1] - 6.0).abs() < 1e-9,
            "{s:?}"
        );
    }
}
