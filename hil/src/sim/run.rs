//! The simulator process (`hil sim`): the machine and its ECU on the CAN bus (100 Hz), the
//! VLP-16 sending UDP packets at the real rate, the stereo camera publishing through iceoryx2,
//! all against one scene in wall-clock time (the processes under test run in real time).
//! It logs every CAN frame it sends and receives in candump `-L` format, records the ground
//! truth (clearances, contacts, cut volume per dig) and writes `sim.json` at the end.

use super::body::MachineBody;
use super::ecu::Ecu;
use super::lidar_tx::LidarTx;
use super::logs::Logs;
use super::machine::MachineSim;
use super::observed::Observed;
use super::scene::Scene;
use super::truth::Truth;
use crate::faults::{FaultKind, Injector};
use crate::scenario::Scenario;
use anyhow::{Context, Result};
use ipc_schema::bus::CanBus;
use ipc_schema::can::RawFrame;
use machine_model::config::MachineConfig;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub use super::lidar_tx::{LIDAR_PASSES_FILE, LIDAR_TX_FILE};
pub use super::observed::EmergencyEpisode;
pub use super::truth::ActorTruth;

/// Brake commands as the ECU received them (`rx_ns,cycle8,level`: the cycle's low 8 bits).
pub const BRAKE_RX_FILE: &str = "brake_rx.csv";
/// ECU cycle, ms.
pub const ECU_PERIOD_MS: u64 = 10;

/// How to run the simulator.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// The scenario.
    pub scenario: Scenario,
    /// The machine.
    pub machine: MachineConfig,
    /// Run length, s.
    pub duration_s: f64,
    /// Where perception listens for VLP-16 packets.
    pub udp_target: String,
    /// iceoryx2 namespace (for the stereo cloud); None: no stereo camera.
    pub namespace: Option<String>,
    /// Output folder (`can.log`, `timeline.csv`, `sim.json`).
    pub out: PathBuf,
}

/// The simulated ECU's SCHED_FIFO priority: below the safety core's 80 (it must not delay the
/// function under test on a shared CPU) and the pause witnesses', above everything else.
pub const ECU_FIFO_PRIORITY: u8 = 70;
/// A run whose simulator kept less than this share of real time (packets sent over packets due)
/// cannot judge timing: its timing verdicts are marked not valid.
pub const MIN_REAL_TIME_FACTOR: f64 = 0.9;

/// Raises the calling thread (the ECU's loop) to SCHED_FIFO [`ECU_FIFO_PRIORITY`]; false, with
/// a line in the log, when that is not permitted.
fn raise_ecu_thread() -> bool {
    process_args::realtime::raise_thread_to_fifo(ECU_FIFO_PRIORITY)
        .inspect_err(|e| log::warn!("simulated ECU: SCHED_FIFO not permitted ({e}); its 10 ms period may slip under load (its lateness is reported)"))
        .is_ok()
}

/// The largest and the 99th percentile of `late_us` (ms), and how many are over 1 ms.
fn lateness(late_us: &mut [u32]) -> (f64, f64, u64) {
    late_us.sort_unstable();
    let max = late_us.last().copied().unwrap_or(0);
    let p99 = late_us
        .get((late_us.len() * 99 / 100).min(late_us.len().saturating_sub(1)))
        .copied()
        .unwrap_or(0);
    let over = late_us.iter().filter(|&&u| u > 1_000).count() as u64;
    (f64::from(max) * 1e-3, f64::from(p99) * 1e-3, over)
}

/// What the simulator saw.
#[derive(Debug, Clone, Serialize, serde::Deserialize, Default)]
pub struct SimReport {
    /// Scenario name.
    pub scenario: String,
    /// CAN bus used.
    pub can: String,
    /// Simulated (= wall) time run, s.
    pub duration_s: f64,
    /// ECU cycles run.
    pub ecu_cycles: u64,
    /// Machine-state frames sent.
    pub frames_sent: u64,
    /// Frames received.
    pub frames_received: u64,
    /// Safety frames refused by the ECU.
    pub frames_refused: u64,
    /// First refusal's reason.
    pub first_refusal: Option<String>,
    /// Valid brake commands.
    pub brake_frames: u64,
    /// Of those at level EMERGENCY.
    pub emergency_frames: u64,
    /// Of those at level WARNING.
    pub warning_frames: u64,
    /// Episodes (transitions into) WARNING or above.
    pub warning_episodes: u64,
    /// Episodes (transitions into) EMERGENCY.
    pub emergency_episodes: u64,
    /// Every EMERGENCY episode after start-up: when, and whether it was a fault reaction.
    pub emergency: Vec<EmergencyEpisode>,
    /// The simulator's own stalls: its ECU sent a cycle's frames this much later than its
    /// 10 ms tick (only those over 20 ms), `(t_s, late_ms)`. A stalled ECU is an input fault the
    /// safety core must brake for.
    pub ecu_stalls: Vec<(f64, f64)>,
    /// Times the ECU's loop found the log writer's queue full and waited for it (a disk slower
    /// than the run's logging; [`super::logs`]).
    pub log_queue_full: u64,
    /// First EMERGENCY brake frame after start-up (s) — the one that matters for a hazard.
    pub first_emergency_s: Option<f64>,
    /// Start-up: time until the first valid "no brake" command, s.
    pub released_s: Option<f64>,
    /// Watchdog trips after start-up (s from start).
    pub watchdog_trips_s: Vec<f64>,
    /// Each of those trips as the ECU saw it: `[silent since, tripped]`, monotonic ns (the
    /// clock `pauses.csv` is on).
    pub watchdog_silences_ns: Vec<[u64; 2]>,
    /// Longest gap between valid heartbeats after start-up, ms.
    pub max_heartbeat_gap_ms: f64,
    /// Every gap over [`super::observed::LONG_HEARTBEAT_GAP_MS`] after start-up: (the
    /// heartbeat that ended it, monotonic ns; the gap, ms).
    pub long_heartbeat_gaps: Vec<(u64, f64)>,
    /// Per actor.
    pub actors: Vec<ActorTruth>,
    /// Ground removed per dig (and in all), m³.
    pub cut_per_dig_m3: Vec<f64>,
    /// The soil each dig's bucket carried away from the dig site (the truth for mapping's
    /// bucket volume), m³.
    pub carried_per_dig_m3: Vec<f64>,
    /// Soil that ran out over the bucket's lip before it left the dig site, m³.
    pub spilled_m3: f64,
    /// Total cut, m³.
    pub cut_total_m3: f64,
    /// VLP-16 packets sent.
    pub lidar_packets: u64,
    /// Packets sent later than 1 ms after their time.
    pub lidar_late_packets: u64,
    /// LiDAR returns from the machine's own body (which perception must remove).
    pub lidar_machine_returns: u64,
    /// Per material patch (the scenario's order): the median over its 5 cm cells of the mean
    /// noiseless reading of the VLP-16's returns there, counts (its reflectance through
    /// incidence and range; null: no return), the statistic the 5D map's segment figure is.
    pub lidar_reading_by_material: Vec<Option<f64>>,
    /// The same for the reading each return would have had square-on (the reflectance
    /// through the range alone), the truth of the 5D map's incidence-corrected reflectance.
    pub lidar_square_on_by_material: Vec<Option<f64>>,
    /// Stereo clouds published.
    pub stereo_clouds: u64,
    /// The simulated ECU's loop ran SCHED_FIFO ([`ECU_FIFO_PRIORITY`]), as a real ECU on a
    /// CPU of its own keeps its period; false: not permitted, its lateness includes ordinary
    /// scheduling.
    pub ecu_fifo: bool,
    /// How late the ECU's cycles began after their 10 ms tick: the largest, ms.
    pub ecu_late_max_ms: f64,
    /// The 99th percentile, ms.
    pub ecu_late_p99_ms: f64,
    /// Cycles that began more than 1 ms late.
    pub ecu_cycles_late_over_1ms: u64,
    /// The ECU loop's own work per cycle (machine step, ground truth, frames, logs; from the
    /// tick's end of waiting to the next wait), the largest, ms: a cycle whose work exceeds the
    /// 10 ms period makes the next one late whatever the scheduler does.
    pub ecu_work_max_ms: f64,
    /// The 99th percentile of that work, ms.
    pub ecu_work_p99_ms: f64,
    /// VLP-16 packets the simulator sent (or tried to) over those due in the run's time: 1 when
    /// it kept real time; under software emulation (`--vm`) about 0.1. Below
    /// [`MIN_REAL_TIME_FACTOR`] the run's timing verdicts are not valid.
    pub real_time_factor: f64,
    /// Every pause witness ran SCHED_FIFO (`witness`).
    pub witness_fifo: bool,
    /// The CPU each witness was pinned to (null: not pinned).
    pub witness_cpus: Vec<Option<usize>>,
    /// Pauses the witnesses saw in all (their union is in `pauses.csv`).
    pub witness_pauses: u64,
    /// Pauses over the witness's capacity, not in `pauses.csv`.
    pub witness_over_capacity: u64,
    /// The longest pause one witness saw, ms.
    pub witness_longest_ms: f64,
    /// When the scenario's fault was injected by the simulator (its first altered or missing
    /// VLP-16 packet or machine-state frame), CLOCK_MONOTONIC ns; None: no simulator fault.
    pub fault_injected_ns: Option<u64>,
    /// The simulation's t = 0 on the monotonic clock every message is stamped with, ns: a
    /// message's time of validity `tov` is scenario time `(tov − start) / 1e9`.
    pub start_monotonic_ns: u64,
}

/// A frame's line in candump `-L` format (`cloud_io::candump`).
pub fn candump_line(unix_us: u128, iface: &str, f: &RawFrame) -> String {
    cloud_io::candump::format_line(unix_us, iface, f.raw_id(), f.is_extended(), f.bytes())
}

/// Live figures for the progress line.
#[derive(Debug, Clone, Default)]
pub struct Progress {
    /// Simulated time, s.
    pub t_s: f64,
    /// Level of the last brake command.
    pub level: u8,
    /// Brake applied now.
    pub braking: bool,
    /// Emergency episodes so far.
    pub emergencies: u64,
}

/// Receives and classifies the safety core's frames until `tick`.
fn receive_until(
    tick: Instant,
    start: Instant,
    bus: &mut dyn CanBus,
    ecu: &mut Ecu,
    seen: &mut Observed,
    rep: &mut SimReport,
    logs: &mut Logs,
) -> Result<()> {
    loop {
        let now = Instant::now();
        if now >= tick {
            return Ok(());
        }
        match bus.receive(tick - now) {
            Ok(Some(f)) => {
                rep.frames_received += 1;
                logs.frame(&f);
                let t_s = start.elapsed().as_secs_f64();
                let rx_ns = ipc_schema::clock::monotonic_ns();
                let r = ecu.on_frame(&f, rx_ns);
                seen.on_frame(r, t_s, rx_ns, Instant::now(), rep);
            }
            Ok(None) => {}
            Err(e) => anyhow::bail!("CAN receive: {e}"),
        }
    }
}

/// The dug cells' heights after each dig (`after_dig,x_m,y_m,z_m`), in the run folder.
pub const GROUND_TRUTH_FILE: &str = "ground_truth.csv";

fn write_ground_truth(dir: &std::path::Path, rows: &[(usize, [f32; 2], f32)]) -> Result<()> {
    let mut s = String::from("after_dig,x_m,y_m,z_m\n");
    for (k, c, z) in rows {
        s.push_str(&format!("{k},{:.3},{:.3},{z:.5}\n", c[0], c[1]));
    }
    let p = dir.join(GROUND_TRUTH_FILE);
    std::fs::write(&p, s).with_context(|| format!("writing {}", p.display()))
}

/// Runs the simulator until `duration_s` or `stop`; the ECU runs on `bus`. The VLP-16 and
/// the stereo camera run in threads of their own against a copy of the scene refreshed every
/// 100 ms of the ECU's loop; the ECU's loop steps the machine every 10 ms.
pub fn run(
    opts: &SimOptions,
    bus: &mut dyn CanBus,
    stop: &AtomicBool,
    progress: &Mutex<Progress>,
) -> Result<SimReport> {
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating the output folder {}", opts.out.display()))?;
    let iface = bus
        .describe()
        .rsplit(':')
        .next()
        .unwrap_or("vcan0")
        .to_string();
    let names: Vec<String> = opts.scenario.actor.iter().map(|a| a.name.clone()).collect();
    let mut logs = Logs::create(&opts.out, iface, &names)?;

    let mut machine = MachineSim::new(&opts.machine, &opts.scenario.machine)
        .context("building the simulated mechanism from the machine file")?;
    let mut scene = Scene::new(&opts.scenario);
    let mut ecu = Ecu::new(&opts.machine, opts.scenario.seed);
    let geometry = opts.machine.geometry;
    let body = |m: &MachineSim| {
        MachineBody::new(
            m.now().links_m,
            geometry.body_radius_m,
            geometry.body_height_m,
            m.bucket(),
        )
    };
    scene.set_machine(Some(body(&machine)));
    let shared_scene = Arc::new(Mutex::new(scene.clone()));
    let shared_body = Arc::new(Mutex::new(Some(body(&machine))));
    let done = Arc::new(AtomicBool::new(false));
    let start = Instant::now();
    let start_monotonic_ns = ipc_schema::clock::monotonic_ns();
    let duration = Duration::from_secs_f64(opts.duration_s);

    let witnesses = super::witness::spawn_per_cpu(&done).context("starting the pause witnesses")?;
    let lidar = super::lidar_tx::spawn(
        LidarTx {
            target: opts.udp_target.clone(),
            mount: opts.machine.lidar,
            seed: opts.scenario.seed,
            actors: names.len(),
            fault: opts
                .scenario
                .fault
                .filter(|f| f.kind.injector() == Injector::Lidar),
        },
        Arc::clone(&shared_scene),
        Arc::clone(&shared_body),
        Arc::clone(&done),
        start,
    )?;
    let stereo = opts.namespace.clone().map(|ns| {
        let (scene, done) = (Arc::clone(&shared_scene), Arc::clone(&done));
        let body = Arc::clone(&shared_body);
        let cam = opts.scenario.stereo;
        super::stereo::spawn(ns, cam, scene, body, done, start, opts.scenario.seed)
    });

    let mut rep = SimReport {
        start_monotonic_ns,
        scenario: opts.scenario.name.clone(),
        can: bus.describe(),
        ..Default::default()
    };
    let dig_starts_s = opts
        .scenario
        .machine
        .dig
        .iter()
        .map(|d| f64::from(d.t_s))
        .collect();
    let mut truth = Truth::new(&names, dig_starts_s, opts.machine.geometry.bucket_width_m);
    let mut seen = Observed::default();
    let mut cycle = 0u64;
    let mut last_t = 0.0f64;
    let mut result = Ok(());
    // raised after the other threads are started (they would inherit the policy)
    rep.ecu_fifo = raise_ecu_thread();
    let mut late_us: Vec<u32> = Vec::with_capacity((opts.duration_s * 100.0) as usize + 16);
    let mut work_us: Vec<u32> = Vec::with_capacity(late_us.capacity());
    let ecu_fault = opts
        .scenario
        .fault
        .filter(|f| f.kind.injector() == Injector::Ecu);
    while start.elapsed() < duration && !stop.load(Ordering::Relaxed) {
        cycle += 1;
        // trips seen in this cycle, on a frame's arrival or at the tick
        let trips_before = ecu.watchdog_trips;
        let tick = start + Duration::from_millis(cycle * ECU_PERIOD_MS);
        result = receive_until(tick, start, bus, &mut ecu, &mut seen, &mut rep, &mut logs);
        if result.is_err() {
            break;
        }
        let t_s = start.elapsed().as_secs_f64();
        let dt = (t_s - last_t) as f32;
        last_t = t_s;
        let now_ns = ipc_schema::clock::monotonic_ns();
        let brake = ecu.brake(now_ns);
        if ecu.watchdog_trips > trips_before && rep.released_s.is_some() {
            rep.watchdog_trips_s.push(t_s);
            if let Some(&(since, at)) = ecu.trips_ns.last() {
                rep.watchdog_silences_ns.push([since, at]);
            }
        }
        let work_start = Instant::now();
        let late = work_start.saturating_duration_since(tick);
        late_us.push(u32::try_from(late.as_micros()).unwrap_or(u32::MAX));
        let late_ms = late.as_secs_f64() * 1e3;
        if late_ms > 20.0 {
            rep.ecu_stalls.push((t_s, late_ms));
        }
        scene.set_time(t_s as f32);
        let now = *machine.step(dt, brake.map(|b| b.1), &mut scene);
        let posed = body(&machine);
        scene.set_machine(Some(posed));
        if let Ok(mut b) = shared_body.lock() {
            *b = Some(posed);
        }
        let fault = ecu_fault.filter(|f| t_s >= f.at_s).map(|f| f.kind);
        if fault.is_some() {
            rep.fault_injected_ns.get_or_insert(now_ns);
        }
        ecu.counter_frozen = fault == Some(FaultKind::MachineStateCounterRepeated);
        ecu.boom_lvdt_broken = fault == Some(FaultKind::LvdtBroken);
        for mut f in ecu.frames(&now, brake.map(|b| b.0), now_ns) {
            match fault {
                Some(FaultKind::MachineStateStopped) => continue,
                Some(FaultKind::MachineStateBadCrc) => f.data[0] ^= 0xA5,
                _ => {}
            }
            match bus.send(&f) {
                Ok(()) => {
                    rep.frames_sent += 1;
                    logs.frame(&f);
                }
                Err(e) => log::warn!("ECU frame not sent: {e}"),
            }
        }
        if fault == Some(FaultKind::CanBabbler) {
            let babble = ipc_schema::can::RawFrame {
                id: crate::faults::BABBLE_ID,
                len: 8,
                data: [0xFF; 8],
            };
            for _ in 0..crate::faults::BABBLE_FRAMES_PER_S / (1000 / ECU_PERIOD_MS as u32) {
                match bus.send(&babble) {
                    Ok(()) => {
                        rep.frames_sent += 1;
                        logs.frame(&babble);
                    }
                    Err(e) => {
                        log::warn!("babbling frame not sent (the rest of this cycle's too): {e}");
                        break;
                    }
                }
            }
        }
        let emergency_seen = rep.first_emergency_s.is_some();
        truth.update(t_s, &scene, &now, emergency_seen, brake.map(|b| b.0));
        if cycle.is_multiple_of(10) {
            if let Ok(mut s) = shared_scene.lock() {
                s.clone_from(&scene);
            }
            let state = (brake.is_some(), ecu.tripped(), seen.last_level);
            logs.timeline_row(t_s, &now, state, &scene, &truth.clearance_m);
            if let Ok(mut p) = progress.lock() {
                *p = Progress {
                    t_s,
                    level: seen.last_level,
                    braking: brake.is_some(),
                    emergencies: rep.emergency_episodes,
                };
            }
        }
        work_us.push(u32::try_from(work_start.elapsed().as_micros()).unwrap_or(u32::MAX));
    }
    done.store(true, Ordering::Relaxed);
    rep.duration_s = start.elapsed().as_secs_f64();
    rep.ecu_cycles = cycle;
    (
        rep.ecu_late_max_ms,
        rep.ecu_late_p99_ms,
        rep.ecu_cycles_late_over_1ms,
    ) = lateness(&mut late_us);
    (rep.ecu_work_max_ms, rep.ecu_work_p99_ms, _) = lateness(&mut work_us);
    rep.cut_total_m3 = scene.cut_m3();
    rep.cut_per_dig_m3 = truth.cut_per_dig_m3(rep.cut_total_m3);
    truth.finish(&scene);
    if let Err(e) = write_ground_truth(&opts.out, &truth.ground_after_digs) {
        log::warn!("{GROUND_TRUTH_FILE} not written: {e:#}");
    }
    rep.carried_per_dig_m3 = machine.carried_m3.clone();
    rep.spilled_m3 = machine.spilled_m3;
    rep.actors = truth.actors;
    match lidar.join() {
        Ok(Ok(run)) => {
            rep.lidar_packets = run.sent;
            rep.lidar_late_packets = run.late;
            let due = rep.duration_s * 1e6 / (24.0 * f64::from(vlp16::packet::SEQUENCE_US));
            rep.real_time_factor = if due > 0.0 {
                run.attempts as f64 / due
            } else {
                0.0
            };
            rep.lidar_machine_returns = run.machine_returns;
            if run.fault_injected_ns.is_some() {
                rep.fault_injected_ns = run.fault_injected_ns;
            }
            rep.lidar_reading_by_material = run.material_readings.clone();
            rep.lidar_square_on_by_material = run.material_square_on.clone();
            run.write(&opts.out)?;
        }
        Ok(Err(e)) => return Err(e.context("VLP-16 simulator")),
        Err(_) => anyhow::bail!("VLP-16 simulator thread panicked"),
    }
    join_witnesses(witnesses, &mut rep, &opts.out)?;
    if let Some(h) = stereo {
        match h.join() {
            Ok(Ok(n)) => rep.stereo_clouds = n,
            Ok(Err(e)) => log::warn!("stereo simulator: {e:#}"),
            Err(_) => anyhow::bail!("stereo simulator thread panicked"),
        }
    }
    rep.log_queue_full = logs.finish()?;
    if rep.log_queue_full > 0 {
        log::warn!(
            "the log writer fell behind {} times: the ECU's loop waited for it (a slow disk)",
            rep.log_queue_full
        );
    }
    write_brake_rx(&opts.out, &seen.brake_rx)?;
    result?;
    let json = serde_json::to_string_pretty(&rep)?;
    std::fs::write(opts.out.join("sim.json"), json).context("writing sim.json")?;
    Ok(rep)
}

/// The pause witnesses' findings into the report, their union into `pauses.csv`.
fn join_witnesses(
    witnesses: Vec<std::thread::JoinHandle<super::witness::WitnessRun>>,
    rep: &mut SimReport,
    out: &Path,
) -> Result<()> {
    let mut pauses = Vec::new();
    rep.witness_fifo = true;
    for h in witnesses {
        let w = h
            .join()
            .map_err(|_| anyhow::anyhow!("pause witness thread panicked"))?;
        rep.witness_fifo &= w.fifo;
        rep.witness_cpus.push(w.cpu);
        rep.witness_pauses += w.pauses.len() as u64 + w.over_capacity;
        rep.witness_over_capacity += w.over_capacity;
        let longest = w.pauses.iter().map(|p| p.1 - p.0).max().unwrap_or(0) as f64 / 1e6;
        rep.witness_longest_ms = rep.witness_longest_ms.max(longest);
        pauses.extend(w.pauses);
    }
    std::fs::write(
        out.join(super::witness::PAUSES_FILE),
        super::witness::to_csv(&super::witness::merge(pauses)),
    )
    .context("writing the witnessed pauses")
}

fn write_brake_rx(out: &Path, brake_rx: &[(u64, u8, u8)]) -> Result<()> {
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(out.join(BRAKE_RX_FILE)).context("creating brake_rx.csv")?,
    );
    writeln!(f, "rx_ns,cycle8,level")?;
    for (t, c, l) in brake_rx {
        writeln!(f, "{t},{c},{l}")?;
    }
    f.flush()?;
    Ok(())
}

/// Decodes a candump `-L` line back into a frame of the stack's bus (an 11-bit or a 29-bit
/// id, 0-8 data bytes), for tests and the report; `None` for any other line.
pub fn parse_candump_line(line: &str) -> Option<(f64, String, RawFrame)> {
    let l = cloud_io::candump::parse_line(line).ok()?;
    let len = u8::try_from(l.data.len()).ok().filter(|&n| n <= 8)?;
    let mut data = [0u8; 8];
    data.get_mut(..l.data.len())?.copy_from_slice(&l.data);
    let frame = if l.extended {
        RawFrame::extended(l.id, len, data)
    } else {
        RawFrame {
            len,
            ..RawFrame::new(l.id, data)
        }
    };
    Some((l.t_s, l.iface, frame))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lateness_is_its_maximum_percentile_and_count_over_a_millisecond() {
        // hand figures: 100 cycles, 0..99 × 30 µs late; the 99th value (index 99) is 2.97 ms
        let mut late: Vec<u32> = (0..100u32).rev().map(|k| k * 30).collect();
        let (max, p99, over) = super::lateness(&mut late);
        assert_eq!((max, p99), (2.97, 2.97));
        // over 1 ms: 34 × 30 = 1,020 µs and up: k = 34..=99
        assert_eq!(over, 66);
        assert_eq!(super::lateness(&mut []), (0.0, 0.0, 0));
    }

    #[test]
    fn candump_lines_round_trip() {
        let f = RawFrame::new(0x080, [1, 2, 3, 4, 5, 6, 7, 0xAB]);
        let l = candump_line(1_700_000_000_123_456, "vcan0", &f);
        assert_eq!(l, "(1700000000.123456) vcan0 080#01020304050607AB");
        let (t, i, g) = parse_candump_line(&l).expect("parse");
        assert!((t - 1_700_000_000.123456).abs() < 1e-6);
        assert_eq!(i, "vcan0");
        assert_eq!(g, f);
    }
}
