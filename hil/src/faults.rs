//! The fault matrix: one fault injected into a run of the stack on the simulated machine, and
//! the stack's reaction to it measured on the bus against its bound.
//!
//! `hil run --scenario fault-<name>` runs [`BASE`] (the machine swinging, people far beyond its
//! reach: no hazard, so every EMERGENCY after the fault is its reaction) with the fault of
//! that name at [`DEFAULT_AT_S`]; a scenario file may carry its own `[fault]` instead. Each
//! fault is injected where a real one arises: a process of the stack killed (SIGKILL) or hung
//! (SIGSTOP) by the launcher, the VLP-16's packets and the ECU's machine-state frames altered
//! by the simulator at their source. The reaction is timed from the injection (CLOCK_MONOTONIC,
//! the clock of the ECU's reception stamps) to the first EMERGENCY brake command the ECU
//! received, or to the ECU's own watchdog brake; [`Reaction`] gives each fault's bound and
//! where it comes from. `docs/fault-matrix.md` has the table of measured bounds.

use crate::faulty_perception::Defect;
use crate::sim::run::SimReport;
use crate::verdicts::{verdict, Verdict};
use launcher::InjectedSignal;
use serde::{Deserialize, Serialize};

/// The scenario every `fault-<name>` runs on.
pub const BASE: &str = include_str!("../scenarios/fault-base.toml");
/// When a `fault-<name>` scenario injects its fault, s after the start (the machine is
/// released by then and has been swinging for a few seconds).
pub const DEFAULT_AT_S: f64 = 5.0;
/// The safety core's cycle, ms: a staleness is seen at the next cycle.
pub const SAFETY_CYCLE_MS: f64 = safety_core::CYCLE_PERIOD_NS as f64 / 1e6;
/// The ECU's watchdog reaction bound, ms: its 50 ms timeout, one ECU frame period until it
/// acts, 2 ms of scheduling.
pub const WATCHDOG_BOUND_MS: f64 =
    crate::sim::ecu::WATCHDOG_MS as f64 + crate::sim::run::ECU_PERIOD_MS as f64 + 2.0;
/// The largest heartbeat gap at the ECU after the injection that is no missed heartbeat: two
/// safety cycles (or the longest gap of the same run before the fault, its noise).
pub const UNAFFECTED_HEARTBEAT_GAP_MS: f64 = 2.0 * SAFETY_CYCLE_MS;
/// How late `lidar-late` delivers every packet, ms: past the detections' max age (250 ms in the
/// thesis machine file), so what arrives is too old to act on and the brake must hold.
pub const LIDAR_LATE_MS: u64 = 300;
/// The babbling node's id: above every id of the DBC in priority (a lower id wins arbitration).
pub const BABBLE_ID: u32 = 0x001;
/// The babbling node's rate, frames/s: what a 500 kbit/s bus carries of 8-byte frames (~125 bits
/// each with stuffing), sent as bursts of a hundredth of it every ECU cycle.
pub const BABBLE_FRAMES_PER_S: u32 = 4_000;

/// The bound of the detection-list rows, ms: up to a safety cycle until the list is read (and
/// refused: its fault bit is set at once), a cycle until that command is sent, one ECU frame
/// period to receive it, one more safety cycle of scheduling.
pub const DETECTION_REFUSAL_BOUND_MS: f64 =
    3.0 * SAFETY_CYCLE_MS + crate::sim::run::ECU_PERIOD_MS as f64;

/// One injected fault (`[fault]` in a scenario file).
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// Which.
    pub kind: FaultKind,
    /// When, s after the start (the simulator's start for the simulator's faults, the
    /// launcher's for a process's).
    pub at_s: f64,
}

/// The faults of the matrix.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// perception SIGKILLed (its restart policy brings it back).
    PerceptionKilled,
    /// perception SIGSTOPped: alive, silent (the launcher kills it as hung after its heartbeat
    /// timeout, then restarts it).
    PerceptionHung,
    /// safety-core SIGKILLed.
    SafetyCoreKilled,
    /// safety-core SIGSTOPped.
    SafetyCoreHung,
    /// mapping SIGKILLed.
    MappingKilled,
    /// The VLP-16 stops sending (until the end).
    LidarStopped,
    /// The VLP-16's packets keep coming with their sensor time frozen.
    LidarFrozenTime,
    /// The VLP-16's packets arrive [`LIDAR_LATE_MS`] late (a link that holds them), their
    /// sensor time that of their firings.
    LidarLate,
    /// Every VLP-16 packet arrives twice.
    LidarDuplicated,
    /// The VLP-16's packets arrive with each pair swapped.
    LidarReordered,
    /// The ECU's machine-state frames stop (until the end).
    MachineStateStopped,
    /// The machine-state frames arrive with a wrong CRC.
    MachineStateBadCrc,
    /// The machine-state frames' alive counter stops advancing (the same counter repeated).
    MachineStateCounterRepeated,
    /// The boom LVDT reads 0 V (a broken wire): out of its calibrated range.
    LvdtBroken,
    /// A node on the bus babbles: [`BABBLE_FRAMES_PER_S`] frames of id [`BABBLE_ID`].
    CanBabbler,
    /// perception's detection lists carry a NaN box (E2E-correct otherwise).
    DetectionsNotFinite,
    /// perception's detection lists carry another schema version.
    DetectionsWrongSchema,
    /// perception's detection lists claim one box over their capacity.
    DetectionsOverCapacity,
    /// perception's detection lists' time of validity is 1 s in the future.
    DetectionsFutureValidity,
    /// perception's detection lists' time of validity is 10 s in the past.
    DetectionsPastValidity,
}

/// Where a fault is injected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Injector {
    /// The launcher signals a process of the stack.
    Launcher {
        /// The launch file's name.
        process: &'static str,
        /// The signal.
        signal: InjectedSignal,
    },
    /// The simulated VLP-16.
    Lidar,
    /// The simulated ECU.
    Ecu,
    /// A faulty perception (`hil-faulty-perception`, the real pipeline with a defective output
    /// stage) runs in perception's place.
    Perception(crate::faulty_perception::Defect),
}

/// What the stack must do, and by when.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reaction {
    /// An EMERGENCY brake command at the ECU within this many ms of the injection.
    Emergency {
        /// The bound, ms.
        within_ms: f64,
        /// Where the bound comes from.
        why: &'static str,
    },
    /// The ECU's own watchdog brakes within [`WATCHDOG_BOUND_MS`].
    Watchdog,
    /// Nothing: no EMERGENCY, no watchdog trip, no heartbeat gap over
    /// [`UNAFFECTED_HEARTBEAT_GAP_MS`] after the injection.
    Unaffected,
}

impl FaultKind {
    /// Every fault, in the table's order.
    pub const ALL: [FaultKind; 20] = [
        Self::PerceptionKilled,
        Self::PerceptionHung,
        Self::SafetyCoreKilled,
        Self::SafetyCoreHung,
        Self::MappingKilled,
        Self::LidarStopped,
        Self::LidarFrozenTime,
        Self::LidarLate,
        Self::LidarDuplicated,
        Self::LidarReordered,
        Self::MachineStateStopped,
        Self::MachineStateBadCrc,
        Self::MachineStateCounterRepeated,
        Self::LvdtBroken,
        Self::CanBabbler,
        Self::DetectionsNotFinite,
        Self::DetectionsWrongSchema,
        Self::DetectionsOverCapacity,
        Self::DetectionsFutureValidity,
        Self::DetectionsPastValidity,
    ];

    /// Its kebab-case name (`fault-<name>` is its scenario).
    pub fn name(self) -> &'static str {
        match self {
            Self::PerceptionKilled => "perception-killed",
            Self::PerceptionHung => "perception-hung",
            Self::SafetyCoreKilled => "safety-core-killed",
            Self::SafetyCoreHung => "safety-core-hung",
            Self::MappingKilled => "mapping-killed",
            Self::LidarStopped => "lidar-stopped",
            Self::LidarFrozenTime => "lidar-frozen-time",
            Self::LidarLate => "lidar-late",
            Self::LidarDuplicated => "lidar-duplicated",
            Self::LidarReordered => "lidar-reordered",
            Self::MachineStateStopped => "machine-state-stopped",
            Self::MachineStateBadCrc => "machine-state-bad-crc",
            Self::MachineStateCounterRepeated => "machine-state-counter-repeated",
            Self::LvdtBroken => "lvdt-broken",
            Self::CanBabbler => "can-babbler",
            Self::DetectionsNotFinite => "detections-not-finite",
            Self::DetectionsWrongSchema => "detections-wrong-schema",
            Self::DetectionsOverCapacity => "detections-over-capacity",
            Self::DetectionsFutureValidity => "detections-future-validity",
            Self::DetectionsPastValidity => "detections-past-validity",
        }
    }

    /// The fault of that name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Where it is injected.
    pub fn injector(self) -> Injector {
        let launcher = |process, signal| Injector::Launcher { process, signal };
        match self {
            Self::PerceptionKilled => launcher("perception", InjectedSignal::Kill),
            Self::PerceptionHung => launcher("perception", InjectedSignal::Stop),
            Self::SafetyCoreKilled => launcher("safety-core", InjectedSignal::Kill),
            Self::SafetyCoreHung => launcher("safety-core", InjectedSignal::Stop),
            Self::MappingKilled => launcher("mapping", InjectedSignal::Kill),
            Self::LidarStopped
            | Self::LidarFrozenTime
            | Self::LidarLate
            | Self::LidarDuplicated
            | Self::LidarReordered => Injector::Lidar,
            Self::MachineStateStopped
            | Self::MachineStateBadCrc
            | Self::MachineStateCounterRepeated
            | Self::LvdtBroken
            | Self::CanBabbler => Injector::Ecu,
            Self::DetectionsNotFinite => Injector::Perception(Defect::NotFinite),
            Self::DetectionsWrongSchema => Injector::Perception(Defect::WrongSchema),
            Self::DetectionsOverCapacity => Injector::Perception(Defect::OverCapacity),
            Self::DetectionsFutureValidity => Injector::Perception(Defect::FutureValidity),
            Self::DetectionsPastValidity => Injector::Perception(Defect::PastValidity),
        }
    }

    /// What the stack must do (bounds from the thesis machine file's freshness limits).
    pub fn reaction(self, machine: &machine_model::config::MachineConfig) -> Reaction {
        let f = &machine.safety.freshness;
        let detections_ms = f64::from(f.detections_max_age_s) * 1e3 + SAFETY_CYCLE_MS;
        let machine_ms = machine_state_bound_ms(machine);
        match self {
            Self::PerceptionKilled
            | Self::PerceptionHung
            | Self::LidarStopped
            | Self::LidarFrozenTime => Reaction::Emergency {
                within_ms: detections_ms,
                why: "the detections' max age (2.5 LiDAR periods) + one safety cycle",
            },
            // perception withholds its lists once the sweep has holes: from the fourth pair
            Self::LidarReordered => Reaction::Emergency {
                within_ms: detections_ms
                    + perception::process::SWEEP_GAPS_TO_WITHHOLD as f64
                        * 2.0
                        * crate::sim::lidar::PACKET_PERIOD_US
                        / 1e3,
                why: "the detections' max age + one safety cycle + four swapped pairs (perception withholds its lists from the fourth packet lost within 100 ms)",
            },
            // nothing arrives for the delay, then only data older than the max age
            Self::LidarLate => Reaction::Emergency {
                within_ms: detections_ms,
                why:
                    "the detections' max age + one safety cycle (what comes after is older than it)",
            },
            Self::SafetyCoreKilled | Self::SafetyCoreHung => Reaction::Watchdog,
            // perception refuses each copy (its sensor time repeats) and counts it
            Self::MappingKilled | Self::LidarDuplicated => Reaction::Unaffected,
            // every receiver filters by id and drains its queue each cycle; the shared-memory
            // bus (and vcan) has no arbitration, so the flood cannot hold the brake command
            // back as it would on a real bus (there the ECU's watchdog brakes)
            Self::CanBabbler => Reaction::Unaffected,
            Self::MachineStateStopped
            | Self::MachineStateBadCrc
            | Self::MachineStateCounterRepeated
            | Self::LvdtBroken => Reaction::Emergency {
                within_ms: machine_ms,
                why: "the machine state's max age + two safety cycles",
            },
            // safety-core's checks refuse the list when it reads it and set their fault bit at
            // once; without that the list's age would brake at the detections' bound
            Self::DetectionsNotFinite
            | Self::DetectionsWrongSchema
            | Self::DetectionsOverCapacity
            | Self::DetectionsFutureValidity
            | Self::DetectionsPastValidity => Reaction::Emergency {
                within_ms: DETECTION_REFUSAL_BOUND_MS,
                why: "a safety cycle until the list is read and refused, a cycle until the command, one ECU frame to receive it, a cycle of scheduling",
            },
        }
    }

    /// Whether the fault lasts to the end of the run (the brake must hold to the end).
    pub fn lasts(self) -> bool {
        matches!(
            self.injector(),
            Injector::Lidar | Injector::Ecu | Injector::Perception(_)
        )
    }
}

/// How long after its last good frame the machine state is seen stale, ms: its max age + two
/// safety cycles (the machine-state rows' bound, and the time a machine pause can make it so).
fn machine_state_bound_ms(machine: &machine_model::config::MachineConfig) -> f64 {
    f64::from(machine.safety.freshness.machine_state_max_age_s) * 1e3 + 2.0 * SAFETY_CYCLE_MS
}

/// The scenario `fault-<name>`, or None when `name` is not one.
pub fn scenario_text(name: &str) -> Option<String> {
    let kind = FaultKind::from_name(name.strip_prefix("fault-")?)?;
    Some(format!(
        "{}\n[fault]\nkind = \"{}\"\nat_s = {DEFAULT_AT_S:?}\n",
        BASE.replace("name = \"fault-base\"", &format!("name = \"{name}\"")),
        kind.name()
    ))
}

/// What the ECU saw after the injection at `injected_ns` (its brake commands as
/// `(rx_ns, cycle8, level)`, in reception order) and the verdicts on it.
pub fn verdicts(
    fault: &Fault,
    injected_ns: Option<u64>,
    machine: &machine_model::config::MachineConfig,
    sim: &SimReport,
    brake_rx: &[(u64, u8, u8)],
    pauses_ns: &[(u64, u64)],
) -> Vec<Verdict> {
    let name = fault.kind.name();
    let Some(t0) = injected_ns else {
        return vec![verdict(
            &format!("fault {name} injected"),
            false,
            "no injection was recorded (the process was not running, or the run ended first)"
                .into(),
        )];
    };
    // an EMERGENCY the machine's own pause explains (a witnessed pause or an ECU stall
    // of over a safety cycle ending at most the machine state's max age + two cycles
    // before it: its inputs went stale while the VM stood) is not the fault's
    let stale_ns = (machine_state_bound_ms(machine) * 1e6) as u64;
    let stops = crate::sim::witness::MachineStops::new(
        pauses_ns,
        &sim.ecu_stalls,
        sim.start_monotonic_ns,
        (SAFETY_CYCLE_MS * 1e6) as u64,
    );
    let explained = |t: u64| stops.explain(t, stale_ns);
    let ms = |t: u64| t.saturating_sub(t0) as f64 / 1e6;
    let released_ns = sim
        .released_s
        .map(|s| sim.start_monotonic_ns + (s * 1e9) as u64);
    let before: Vec<f64> = brake_rx
        .iter()
        .filter(|(t, _, l)| *l >= 2 && *t < t0 && released_ns.is_some_and(|r| *t > r))
        .filter(|(t, _, _)| !explained(*t))
        .map(|(t, _, _)| (*t as f64 - t0 as f64) / 1e6)
        .collect();
    let mut v = vec![verdict(
        &format!("fault {name}: no EMERGENCY before the fault"),
        before.is_empty() && released_ns.is_some_and(|r| r < t0),
        format!(
            "released at {:?} s; {} EMERGENCY frames after the release and before the injection (first {:?} ms before it; frames within a witnessed pause or ECU stall of the machine and the max age after it not counted)",
            sim.released_s,
            before.len(),
            before.first().map(|b| -b)
        ),
    )];
    // the reaction: the first EMERGENCY after the injection that the machine's own stop does
    // not explain (a stalled ECU can brake for stale machine state for a frame and release,
    // before the fault's reaction), or one from which the brake holds to the end; else the first
    let released_after = |t1: u64| brake_rx.iter().any(|(t, _, l)| *t > t1 && *l < 2);
    let emergencies = || brake_rx.iter().filter(|(t, _, l)| *t >= t0 && *l >= 2);
    let first_emergency = emergencies()
        .find(|(t, _, _)| !explained(*t) || (fault.kind.lasts() && !released_after(*t)))
        .or_else(|| emergencies().next());
    let first_trip = sim
        .watchdog_silences_ns
        .iter()
        .find(|[_, at]| *at >= t0)
        .map(|[_, at]| *at);
    match fault.kind.reaction(machine) {
        Reaction::Emergency { within_ms, why } => {
            let got = first_emergency.map(|(t, _, _)| ms(*t));
            v.push(verdict(
                &format!("fault {name}: EMERGENCY within {within_ms:.0} ms"),
                got.is_some_and(|g| g <= within_ms),
                format!(
                    "first EMERGENCY brake command at the ECU {got:.1?} ms after the injection (bound {within_ms:.0} ms: {why}); the ECU's watchdog {}",
                    first_trip.map_or("did not trip".to_string(), |t| format!("tripped {:.1} ms after it", ms(t)))
                ),
            ));
            if fault.kind.lasts() {
                if let Some((t1, _, _)) = first_emergency {
                    let released: Vec<f64> = brake_rx
                        .iter()
                        .filter(|(t, _, l)| t > t1 && *l < 2)
                        .map(|(t, _, _)| ms(*t))
                        .take(3)
                        .collect();
                    v.push(verdict(
                        &format!("fault {name}: the brake holds while the fault lasts"),
                        released.is_empty(),
                        format!(
                            "{} brake commands after the first EMERGENCY, {} of them below EMERGENCY (first at {released:.1?} ms)",
                            brake_rx.iter().filter(|(t, _, _)| t > t1).count(),
                            brake_rx.iter().filter(|(t, _, l)| t > t1 && *l < 2).count()
                        ),
                    ));
                }
            }
        }
        Reaction::Watchdog => {
            let got = first_trip.map(|t| {
                let since = sim
                    .watchdog_silences_ns
                    .iter()
                    .find(|[_, at]| *at == t)
                    .map_or(t, |[s, _]| *s);
                (ms(t), t.saturating_sub(since) as f64 / 1e6)
            });
            v.push(verdict(
                &format!("fault {name}: the ECU's watchdog brakes within {WATCHDOG_BOUND_MS:.0} ms"),
                got.is_some_and(|(_, silent)| silent <= WATCHDOG_BOUND_MS),
                format!(
                    "watchdog tripped {:.1?} ms after the injection, {:.1?} ms after the last valid safety frame (bound {WATCHDOG_BOUND_MS:.0} ms: the 50 ms watchdog + one 10 ms ECU frame + 2 ms)",
                    got.map(|g| g.0),
                    got.map(|g| g.1)
                ),
            ));
        }
        Reaction::Unaffected => {
            let emergencies: Vec<u64> = brake_rx
                .iter()
                .filter(|(t, _, l)| *t >= t0 && *l >= 2)
                .map(|(t, _, _)| *t)
                .collect();
            let after = emergencies.iter().filter(|t| !explained(**t)).count();
            let by_pauses = emergencies.len() - after;
            // a heartbeat missed after the injection, less the time the pause witnesses saw the
            // machine itself stopped within the gap (the VM's, not the stack's: as the
            // watchdog verdict counts them); the same run's gaps before it are the machine's
            // noise too (a gap as long before the fault is not the fault's)
            let longest = |after: bool| {
                sim.long_heartbeat_gaps
                    .iter()
                    .filter(|(t, _)| (*t >= t0) == after)
                    .map(|&(end, gap_ms)| {
                        let from = end.saturating_sub((gap_ms * 1e6) as u64);
                        let paused = crate::sim::witness::overlap_ns(pauses_ns, from, end);
                        gap_ms - paused as f64 / 1e6
                    })
                    .fold(0.0f64, f64::max)
            };
            let (gap_before, gap_after) = (longest(false), longest(true));
            v.push(verdict(
                &format!("fault {name}: safety unaffected"),
                after == 0
                    && first_trip.is_none()
                    && gap_after <= UNAFFECTED_HEARTBEAT_GAP_MS.max(gap_before),
                format!(
                    "{after} EMERGENCY frames after the injection (and {by_pauses} within a witnessed pause or ECU stall of the machine and the max age after it), watchdog trips after it: {}, longest heartbeat gap at the ECU after it {gap_after:.1} ms, before it {gap_before:.1} ms (over 15 ms only, less the machine's witnessed pauses within each; bound {UNAFFECTED_HEARTBEAT_GAP_MS} ms, or the gaps before the fault)",
                    usize::from(first_trip.is_some()),
                ),
            ));
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    #[test]
    fn every_fault_has_a_scenario_that_parses() {
        for k in FaultKind::ALL {
            let name = format!("fault-{}", k.name());
            let s = Scenario::load(&name).expect(&name);
            assert_eq!(s.name, name);
            assert_eq!(
                s.fault,
                Some(Fault {
                    kind: k,
                    at_s: DEFAULT_AT_S
                })
            );
        }
        assert!(scenario_text("fault-nonsense").is_none());
        assert!(Scenario::load("fault-nonsense").is_err());
    }

    /// `gap_ms`: one long heartbeat gap, at 7 s (after the 6 s injections below).
    fn sim(released_s: f64, trips: Vec<[u64; 2]>, gap_ms: f64) -> SimReport {
        SimReport {
            released_s: Some(released_s),
            start_monotonic_ns: 1_000_000_000,
            watchdog_silences_ns: trips,
            max_heartbeat_gap_ms: gap_ms,
            long_heartbeat_gaps: if gap_ms > 15.0 {
                vec![(7_000 * MS, gap_ms)]
            } else {
                vec![]
            },
            ..Default::default()
        }
    }

    const MS: u64 = 1_000_000;

    /// Hand-built bus records: a LiDAR stop at 6 s (monotonic), EMERGENCY frames from 6.2 s.
    #[test]
    fn an_emergency_reaction_is_timed_from_the_injection_and_must_hold() {
        let cfg = machine_model::config::MachineConfig::thesis_default().expect("cfg");
        let fault = Fault {
            kind: FaultKind::LidarStopped,
            at_s: 5.0,
        };
        let t0 = 6_000 * MS;
        // 10 ms frames from 2 s (released at 1 s after the 1 s start), EMERGENCY from 6.2 s
        let mut rx: Vec<(u64, u8, u8)> = (200..800u64)
            .map(|k| (k * 10 * MS, k as u8, u8::from(k >= 620) * 2))
            .collect();
        let s = sim(1.0, vec![], 10.0);
        let v = verdicts(&fault, Some(t0), &cfg, &s, &rx, &[]);
        assert!(
            v.iter()
                .all(|x| x.outcome == crate::verdicts::Outcome::Pass),
            "{v:#?}"
        );
        assert!(v[1].detail.contains("Some(200.0) ms"), "{}", v[1].detail);
        // a release while the fault lasts fails the hold; a late reaction fails the bound
        rx[500].2 = 0;
        let v = verdicts(&fault, Some(t0), &cfg, &s, &rx, &[]);
        assert_eq!(v[2].outcome, crate::verdicts::Outcome::Fail, "{v:#?}");
        let late: Vec<_> = rx
            .iter()
            .map(|&(t, c, l)| (t, c, u8::from(t >= 6_300 * MS) * l))
            .collect();
        let v = verdicts(&fault, Some(t0), &cfg, &s, &late, &[]);
        assert_eq!(v[1].outcome, crate::verdicts::Outcome::Fail, "{v:#?}");
        // an EMERGENCY before the injection: the reaction cannot be told from it
        let mut early = rx.clone();
        early[300].2 = 2;
        let v = verdicts(&fault, Some(t0), &cfg, &s, &early, &[]);
        assert_eq!(v[0].outcome, crate::verdicts::Outcome::Fail, "{v:#?}");
        // no injection recorded: one failed verdict
        let v = verdicts(&fault, None, &cfg, &s, &rx, &[]);
        assert_eq!(v.len(), 1);
        assert_eq!(v[0].outcome, crate::verdicts::Outcome::Fail);
    }

    #[test]
    fn a_stalled_ecus_brief_emergency_is_not_taken_for_the_reaction() {
        let cfg = machine_model::config::MachineConfig::thesis_default().expect("cfg");
        let fault = Fault {
            kind: FaultKind::LidarStopped,
            at_s: 5.0,
        };
        let t0 = 6_000 * MS;
        // EMERGENCY for one frame at 6.08 s (stale machine state), released, then the
        // reaction from 6.25 s to the end
        let rx: Vec<(u64, u8, u8)> = (200..800u64)
            .map(|k| (k * 10 * MS, k as u8, u8::from(k == 608 || k >= 625) * 2))
            .collect();
        // the ECU's cycle at 5.08 s after the 1 s start began 30 ms late: a stall 6.05-6.08 s
        let mut s = sim(1.0, vec![], 10.0);
        s.ecu_stalls = vec![(5.08, 30.0)];
        let v = verdicts(&fault, Some(t0), &cfg, &s, &rx, &[]);
        assert!(
            v.iter()
                .all(|x| x.outcome == crate::verdicts::Outcome::Pass),
            "{v:#?}"
        );
        assert!(v[1].detail.contains("Some(250.0) ms"), "{}", v[1].detail);
        // with no stall to explain it, the frame at 6.08 s is the reaction, and it did not hold
        s.ecu_stalls.clear();
        let v = verdicts(&fault, Some(t0), &cfg, &s, &rx, &[]);
        assert!(v[1].detail.contains("Some(80.0) ms"), "{}", v[1].detail);
        assert_eq!(v[2].outcome, crate::verdicts::Outcome::Fail, "{v:#?}");
    }

    #[test]
    fn a_watchdog_reaction_is_timed_from_the_last_valid_frame() {
        let cfg = machine_model::config::MachineConfig::thesis_default().expect("cfg");
        let fault = Fault {
            kind: FaultKind::SafetyCoreHung,
            at_s: 5.0,
        };
        let t0 = 6_000 * MS;
        let rx: Vec<(u64, u8, u8)> = (200..600u64).map(|k| (k * 10 * MS, k as u8, 0)).collect();
        // last frame at 5.99 s, trip at 6.050 s: 60 ms of silence, within 62
        let s = sim(1.0, vec![[5_990 * MS, 6_050 * MS]], 60.0);
        let v = verdicts(&fault, Some(t0), &cfg, &s, &rx, &[]);
        assert_eq!(v[1].outcome, crate::verdicts::Outcome::Pass, "{v:#?}");
        let s = sim(1.0, vec![[5_990 * MS, 6_070 * MS]], 80.0);
        let v = verdicts(&fault, Some(t0), &cfg, &s, &rx, &[]);
        assert_eq!(v[1].outcome, crate::verdicts::Outcome::Fail, "{v:#?}");
        let s = sim(1.0, vec![], 10.0);
        let v = verdicts(&fault, Some(t0), &cfg, &s, &rx, &[]);
        assert_eq!(
            v[1].outcome,
            crate::verdicts::Outcome::Fail,
            "no trip: {v:#?}"
        );
    }

    #[test]
    fn an_unaffected_fault_allows_no_emergency_trip_or_heartbeat_gap() {
        let cfg = machine_model::config::MachineConfig::thesis_default().expect("cfg");
        let fault = Fault {
            kind: FaultKind::MappingKilled,
            at_s: 5.0,
        };
        let t0 = 6_000 * MS;
        let rx: Vec<(u64, u8, u8)> = (200..800u64).map(|k| (k * 10 * MS, k as u8, 0)).collect();
        let ok = verdicts(&fault, Some(t0), &cfg, &sim(1.0, vec![], 11.0), &rx, &[]);
        assert_eq!(ok[1].outcome, crate::verdicts::Outcome::Pass, "{ok:#?}");
        let gap = verdicts(&fault, Some(t0), &cfg, &sim(1.0, vec![], 25.0), &rx, &[]);
        assert_eq!(gap[1].outcome, crate::verdicts::Outcome::Fail);
        // the same gap before the fault too: the machine's noise, not the fault's
        let mut noisy = sim(1.0, vec![], 25.0);
        noisy.long_heartbeat_gaps.push((3_000 * MS, 26.0));
        let v = verdicts(&fault, Some(t0), &cfg, &noisy, &rx, &[]);
        assert_eq!(v[1].outcome, crate::verdicts::Outcome::Pass, "{v:#?}");
        // the 25 ms gap (ending at 7 s) with the machine seen paused for 10 ms of it: 15 ms of
        // it the stack's, within the 20 ms; paused for 4 ms: 21 ms, over it
        let paused = |ms: u64| [(6_980 * MS, (6_980 + ms) * MS)];
        let v = verdicts(
            &fault,
            Some(t0),
            &cfg,
            &sim(1.0, vec![], 25.0),
            &rx,
            &paused(10),
        );
        assert_eq!(v[1].outcome, crate::verdicts::Outcome::Pass, "{v:#?}");
        let v = verdicts(
            &fault,
            Some(t0),
            &cfg,
            &sim(1.0, vec![], 25.0),
            &rx,
            &paused(4),
        );
        assert_eq!(v[1].outcome, crate::verdicts::Outcome::Fail, "{v:#?}");
        let mut braked = rx.clone();
        braked[500].2 = 2;
        let v = verdicts(
            &fault,
            Some(t0),
            &cfg,
            &sim(1.0, vec![], 11.0),
            &braked,
            &[],
        );
        assert_eq!(v[1].outcome, crate::verdicts::Outcome::Fail);
    }
}
