//! The simulator process (`hil sim`): the machine and its ECU on the CAN bus (100 Hz), the
//! VLP-16 sending UDP packets at the real rate, the stereo camera publishing through iceoryx2,
//! all against one scene in wall-clock time (the processes under test run in real time).
//! It logs every CAN frame it sends and receives in candump `-L` format, records the ground
//! truth (clearances, contacts, cut volume per dig) and writes `sim.json` at the end.

use super::ecu::{BrakeReason, Ecu, Received};
use super::lidar::Vlp16Sim;
use super::machine::{MachineNow, MachineSim};
use super::scenario::Scenario;
use super::scene::{BoxNow, Scene};
use anyhow::{Context, Result};
use ipc_schema::bus::CanBus;
use ipc_schema::can::RawFrame;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::StereoPoint;
use machine_model::config::MachineConfig;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Send times of the VLP-16 packets (monotonic ns, little-endian u64 each).
pub const LIDAR_TX_FILE: &str = "lidar_tx_ns.bin";
/// The sweep's passes over each actor: `actor,first_tx_ns,last_tx_ns`, the send times of the
/// first and the last packet holding a return from the actor (ground truth for the latency
/// from an object's last return).
pub const LIDAR_PASSES_FILE: &str = "lidar_passes.csv";
/// Packets without a return from an actor for this long end its pass (one revolution is 100 ms
/// at 10 Hz), ns.
const PASS_GAP_NS: u64 = 20_000_000;

/// What the VLP-16 thread did.
#[derive(Debug, Default)]
struct LidarRun {
    sent: u64,
    late: u64,
    tx_ns: Vec<u64>,
    /// (actor, first, last) send times of each pass, by first.
    passes: Vec<(usize, u64, u64)>,
}
/// Brake commands as the ECU received them (`rx_ns,cycle8,level`: the cycle's low 8 bits).
pub const BRAKE_RX_FILE: &str = "brake_rx.csv";

/// ECU cycle, ms.
pub const ECU_PERIOD_MS: u64 = 10;
/// Stereo frame period, ms (ZED-like depth at 5 Hz over the dig area).
pub const STEREO_PERIOD_MS: u64 = 200;
/// Stereo depth error σ, relative (2 % of the range, ch. 3.4.2).
pub const STEREO_DEPTH_ERROR: f32 = 0.02;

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

/// Per actor, the ground truth.
#[derive(Debug, Clone, Serialize, serde::Deserialize, Default)]
pub struct ActorTruth {
    /// Name.
    pub name: String,
    /// Smallest horizontal clearance between the actor and the arm (links and bucket), m.
    pub min_clearance_m: f32,
    /// When the clearance first reached zero, s.
    pub contact_s: Option<f64>,
    /// Clearance when the machine came to rest after the first EMERGENCY, m.
    pub clearance_at_stop_m: Option<f32>,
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
    /// Per actor.
    pub actors: Vec<ActorTruth>,
    /// Ground removed per dig (and in all), m³.
    pub cut_per_dig_m3: Vec<f64>,
    /// Total cut, m³.
    pub cut_total_m3: f64,
    /// VLP-16 packets sent.
    pub lidar_packets: u64,
    /// Packets sent later than 1 ms after their time.
    pub lidar_late_packets: u64,
    /// Stereo clouds published.
    pub stereo_clouds: u64,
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
    /// The simulation's t = 0 on the monotonic clock every message is stamped with, ns: a
    /// message's time of validity `tov` is scenario time `(tov − start) / 1e9`.
    pub start_monotonic_ns: u64,
}

/// One EMERGENCY episode as the ECU saw it.
#[derive(Debug, Clone, Serialize, serde::Deserialize, Default, PartialEq)]
pub struct EmergencyEpisode {
    /// First EMERGENCY frame, s.
    pub start_s: f64,
    /// Last EMERGENCY frame, s.
    pub end_s: f64,
    /// EMERGENCY frames.
    pub frames: u64,
    /// Of those, frames without a fault reason: the safety core saw a hazard.
    pub hazard_frames: u64,
    /// The fault bits of its frames, or-ed (`ipc_schema::msg::fault`).
    pub fault_reasons: u16,
}

impl EmergencyEpisode {
    /// A fault reaction: every frame says an input fault, none a hazard.
    pub fn fault_only(&self) -> bool {
        self.hazard_frames == 0 && self.fault_reasons != 0
    }
}

/// A frame's line in candump `-L` format (`cloud_io::candump`).
pub fn candump_line(unix_us: u128, iface: &str, f: &RawFrame) -> String {
    cloud_io::candump::format_line(unix_us, iface, u32::from(f.id), f.bytes())
}

fn unix_us() -> u128 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros())
        .unwrap_or(0)
}

/// Horizontal clearance between a box and the arm: the links foot→P1→P2→tip as segments
/// widened by half the bucket width (`bucket_width_m`), m (≤ 0: contact).
pub fn clearance_m(b: &BoxNow, m: &MachineNow, bucket_width_m: f32) -> f32 {
    let mut best = f32::INFINITY;
    let corners = b.corners();
    for w in m.links_m.windows(2) {
        let (a, c) = ([w[0][0], w[0][1]], [w[1][0], w[1][1]]);
        // distance between the segment and the rectangle: min of segment points to the
        // rectangle and of the rectangle's corners to the segment, 0 when they cross
        for k in 0..=8 {
            let t = k as f32 / 8.0;
            let p = [a[0] + (c[0] - a[0]) * t, a[1] + (c[1] - a[1]) * t];
            best = best.min(b.distance_xy(p));
        }
        for q in corners {
            best = best.min(seg_dist(q, a, c));
        }
    }
    best - bucket_width_m / 2.0
}

fn seg_dist(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let ap = [p[0] - a[0], p[1] - a[1]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if l2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let d = [ap[0] - t * ab[0], ap[1] - t * ab[1]];
    (d[0] * d[0] + d[1] * d[1]).sqrt()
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

/// Runs the simulator until `duration_s` or `stop`; the ECU runs on `bus`.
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
    let can_log_path = opts.out.join("can.log");
    let mut can_log = std::io::BufWriter::new(
        std::fs::File::create(&can_log_path)
            .with_context(|| format!("creating {}", can_log_path.display()))?,
    );
    let tl_path = opts.out.join("timeline.csv");
    let mut timeline = std::io::BufWriter::new(
        std::fs::File::create(&tl_path)
            .with_context(|| format!("creating {}", tl_path.display()))?,
    );
    let names: Vec<String> = opts.scenario.actor.iter().map(|a| a.name.clone()).collect();
    write!(
        timeline,
        "t_s,swing_rad,swing_rate_rad_s,braking,watchdog,level,tip_x_m,tip_y_m,tip_z_m,reach_m"
    )?;
    for n in &names {
        let n = n.replace(',', " ");
        write!(timeline, ",{n}_x_m,{n}_y_m,{n}_clearance_m")?;
    }
    writeln!(timeline)?;

    let mut machine = MachineSim::new(&opts.machine, &opts.scenario.machine)
        .context("the machine file's kinematics")?;
    let mut scene = Scene::new(&opts.scenario);
    let mut ecu = Ecu::new(&opts.machine, opts.scenario.seed);
    let shared_scene = Arc::new(Mutex::new(scene.clone()));
    let done = Arc::new(AtomicBool::new(false));
    let start = Instant::now();
    let start_monotonic_ns = ipc_schema::clock::monotonic_ns();
    let duration = Duration::from_secs_f64(opts.duration_s);

    let witnesses = super::witness::spawn_per_cpu(&done).context("starting the pause witnesses")?;
    // VLP-16 thread
    let lidar = {
        let shared = Arc::clone(&shared_scene);
        let done = Arc::clone(&done);
        let target = opts.udp_target.clone();
        let (mount, seed) = (opts.machine.lidar, opts.scenario.seed);
        let rotation_hz = opts.machine.lidar.rotation_hz;
        let actors = opts.scenario.actor.len();
        std::thread::Builder::new()
            .name("vlp16-sim".into())
            .spawn(move || -> Result<LidarRun> {
                let sock = std::net::UdpSocket::bind("127.0.0.1:0")
                    .context("binding the simulator's UDP socket")?;
                sock.connect(&target)
                    .with_context(|| format!("UDP target {target}"))?;
                let mut sim = Vlp16Sim::new(&mount, rotation_hz, seed ^ 0x11DA);
                let span = Duration::from_secs_f64(sim.packet_span_us() * 1e-6);
                let mut local = shared
                    .lock()
                    .map_err(|_| anyhow::anyhow!("scene lock poisoned"))?
                    .clone();
                let mut pkt = [0u8; vlp16::packet::DATA_PACKET_LEN];
                let mut run = LidarRun {
                    tx_ns: Vec::with_capacity(1 << 16),
                    ..Default::default()
                };
                // the sweep's passes over each actor, by send time
                let mut passes = super::lidar::SweepPasses::new(actors, PASS_GAP_NS);
                let mut refreshed = Instant::now();
                while !done.load(Ordering::Relaxed) {
                    // the sensor fires from `first`; the packet leaves after its last firing
                    let first = start + Duration::from_secs_f64(sim.next_time_us() * 1e-6);
                    let due = first + span;
                    let now = Instant::now();
                    if due > now {
                        std::thread::sleep(due - now);
                    } else if now - due > Duration::from_millis(1) {
                        run.late += 1;
                    }
                    if refreshed.elapsed() > Duration::from_millis(50) {
                        if let Ok(s) = shared.lock() {
                            local.clone_from(&s);
                        }
                        refreshed = Instant::now();
                    }
                    // the scene when the packet's firings began; the trailer's time is theirs
                    local.set_time((first - start).as_secs_f32());
                    let stamp = ((unix_us() - span.as_micros()) % 3_600_000_000) as u32;
                    let (_, hits) = sim.next_packet(&local, stamp, &mut pkt);
                    // stamped before the send: the receiver's wake-up may preempt this thread
                    // inside `send`, so a stamp read after it can be later than perception's
                    // processing of the packet (seen on 2 cores: up to 0.13 ms)
                    let t = ipc_schema::clock::monotonic_ns();
                    match sock.send(&pkt) {
                        Ok(_) => {
                            run.sent += 1;
                            run.tx_ns.push(t);
                            passes.record(hits, t);
                        }
                        // nobody listening yet (perception starting): the sensor sends anyway
                        Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {}
                        Err(e) => return Err(e).context("sending a VLP-16 packet"),
                    }
                }
                run.passes = passes.finish();
                Ok(run)
            })
            .context("starting the VLP-16 thread")?
    };

    // stereo camera thread
    let stereo = opts.namespace.clone().map(|ns| {
        let shared = Arc::clone(&shared_scene);
        let done = Arc::clone(&done);
        let seed = opts.scenario.seed;
        std::thread::spawn(move || -> Result<u64> {
            let ipc = ipc_schema::transport::Ipc::open("hil-stereo", &ns)?;
            let mut publisher =
                ipc_schema::transport::stereo_cloud(&ipc)?.publisher(SourceId::StereoDriver)?;
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x57E2);
            let unit = Normal::new(0.0f32, 1.0).expect("σ 1");
            let cam = [0.0f32, 0.0, 2.2];
            let mut n_pub = 0u64;
            let mut k = 0u64;
            while !done.load(Ordering::Relaxed) {
                let due = start + Duration::from_millis(k * STEREO_PERIOD_MS);
                k += 1;
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                }
                let snapshot = match shared.lock() {
                    Ok(s) => s.clone(),
                    Err(_) => anyhow::bail!("scene lock poisoned"),
                };
                let tov = ipc_schema::clock::monotonic_ns();
                // dig area: 0.8..4.0 m ahead, ±2.0 m across, every 2.5 cm (≈ 20,500 points)
                let mut pts: Vec<StereoPoint> = Vec::with_capacity(20_480);
                let step = 0.025f32;
                let mut x = 0.8f32;
                while x < 4.0 {
                    let mut y = -2.0f32;
                    while y < 2.0 {
                        let z = snapshot.height([x, y]);
                        let d = [x - cam[0], y - cam[1], z - cam[2]];
                        let e = 1.0 + STEREO_DEPTH_ERROR * unit.sample(&mut rng);
                        pts.push(StereoPoint {
                            x_m: cam[0] + d[0] * e,
                            y_m: cam[1] + d[1] * e,
                            z_m: cam[2] + d[2] * e,
                            rgba: 0x8B5A2BFF,
                        });
                        y += step;
                    }
                    x += step;
                }
                let n = pts.len().min(ipc_schema::msg::STEREO_CAPACITY);
                let r = publisher.publish(tov, ipc_schema::clock::monotonic_ns(), |m| {
                    m.frame_index = k as u32;
                    m.point_count = n as u32;
                    m.points[..n].copy_from_slice(&pts[..n]);
                });
                match r {
                    Ok(_) => n_pub += 1,
                    Err(e) => log::warn!("stereo cloud not published: {e}"),
                }
            }
            Ok(n_pub)
        })
    });

    let mut rep = SimReport {
        start_monotonic_ns,
        scenario: opts.scenario.name.clone(),
        can: bus.describe(),
        actors: names
            .iter()
            .map(|n| ActorTruth {
                name: n.clone(),
                min_clearance_m: f32::MAX,
                ..Default::default()
            })
            .collect(),
        ..Default::default()
    };
    let dig_starts: Vec<f64> = opts
        .scenario
        .machine
        .dig
        .iter()
        .map(|d| f64::from(d.t_s))
        .collect();
    let mut dig_cut_at_start = vec![0.0f64; dig_starts.len()];
    let mut last_level = 0u8;
    let mut last_hb: Option<Instant> = None;
    let mut stopped_after_emergency = false;
    let mut cycle = 0u64;
    let mut last_t = 0.0f64;
    let mut result = Ok(());
    // brake commands as the ECU received them: (rx ns, cycle low 8 bits, level)
    let mut brake_rx: Vec<(u64, u8, u8)> = Vec::with_capacity(1 << 14);
    while start.elapsed() < duration && !stop.load(Ordering::Relaxed) {
        cycle += 1;
        // trips seen in this cycle, on a frame's arrival or at the tick
        let trips_before = ecu.watchdog_trips;
        let tick = start + Duration::from_millis(cycle * ECU_PERIOD_MS);
        // receive until the tick
        loop {
            let now = Instant::now();
            if now >= tick {
                break;
            }
            match bus.receive(tick - now) {
                Ok(Some(f)) => {
                    rep.frames_received += 1;
                    let _ = writeln!(can_log, "{}", candump_line(unix_us(), &iface, &f));
                    let t_s = start.elapsed().as_secs_f64();
                    let rx_ns = ipc_schema::clock::monotonic_ns();
                    match ecu.on_frame(&f, rx_ns) {
                        Received::Brake(b) => {
                            brake_rx.push((rx_ns, b.cycle, b.level));
                            rep.brake_frames += 1;
                            if rep.released_s.is_none() && !b.brake {
                                rep.released_s = Some(t_s);
                            }
                            if rep.released_s.is_some() {
                                if b.level >= 1 && last_level == 0 {
                                    rep.warning_episodes += 1;
                                }
                                if b.level >= 2 && last_level < 2 {
                                    rep.emergency_episodes += 1;
                                    rep.first_emergency_s.get_or_insert(t_s);
                                    rep.emergency.push(EmergencyEpisode {
                                        start_s: t_s,
                                        ..Default::default()
                                    });
                                }
                                if b.level >= 2 {
                                    if let Some(e) = rep.emergency.last_mut() {
                                        e.end_s = t_s;
                                        e.frames += 1;
                                        e.hazard_frames += u64::from(b.fault_reasons == 0);
                                        e.fault_reasons |= b.fault_reasons;
                                    }
                                }
                                match b.level {
                                    2 => rep.emergency_frames += 1,
                                    1 => rep.warning_frames += 1,
                                    _ => {}
                                }
                                last_level = b.level;
                            }
                        }
                        Received::Heartbeat => {
                            let now = Instant::now();
                            if let (Some(t), Some(_)) = (last_hb, rep.released_s) {
                                rep.max_heartbeat_gap_ms =
                                    rep.max_heartbeat_gap_ms.max((now - t).as_secs_f64() * 1e3);
                            }
                            last_hb = Some(now);
                        }
                        Received::Refused(why) => {
                            rep.frames_refused += 1;
                            rep.first_refusal.get_or_insert_with(|| why.to_string());
                        }
                        Received::Other => {}
                    }
                }
                Ok(None) => {}
                Err(e) => {
                    result = Err(anyhow::anyhow!("CAN receive: {e}"));
                    break;
                }
            }
        }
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
        let late_ms = tick.elapsed().as_secs_f64() * 1e3;
        if late_ms > 20.0 {
            rep.ecu_stalls.push((t_s, late_ms));
        }
        scene.set_time(t_s as f32);
        let now = *machine.step(dt, brake.map(|b| b.1), &mut scene);
        for f in ecu.frames(&now, brake.map(|b| b.0), now_ns) {
            match bus.send(&f) {
                Ok(()) => {
                    rep.frames_sent += 1;
                    let _ = writeln!(can_log, "{}", candump_line(unix_us(), &iface, &f));
                }
                Err(e) => log::warn!("ECU frame not sent: {e}"),
            }
        }
        // ground truth
        let mut clear = Vec::with_capacity(scene.boxes().len());
        for (k, b) in scene.boxes().iter().enumerate() {
            let c = clearance_m(b, &now, opts.machine.geometry.bucket_width_m);
            clear.push(c);
            let a = &mut rep.actors[k];
            a.min_clearance_m = a.min_clearance_m.min(c);
            if c <= 0.0 && a.contact_s.is_none() {
                a.contact_s = Some(t_s);
            }
        }
        if rep.first_emergency_s.is_some()
            && !stopped_after_emergency
            && now.swing_rate_rad_s.abs() < 1e-3
            && matches!(brake, Some((BrakeReason::Commanded, _)))
        {
            stopped_after_emergency = true;
            for (a, c) in rep.actors.iter_mut().zip(&clear) {
                a.clearance_at_stop_m = Some(*c);
            }
        }
        for (i, s) in dig_starts.iter().enumerate() {
            if t_s < *s {
                dig_cut_at_start[i] = scene.cut_m3();
            }
        }
        if cycle.is_multiple_of(10) {
            if let Ok(mut s) = shared_scene.lock() {
                s.clone_from(&scene);
            }
            let _ = write!(
                timeline,
                "{t_s:.3},{:.4},{:.4},{},{},{last_level},{:.3},{:.3},{:.3},{:.3}",
                now.swing_rad,
                now.swing_rate_rad_s,
                u8::from(brake.is_some()),
                u8::from(ecu.tripped()),
                now.tip_m[0],
                now.tip_m[1],
                now.tip_m[2],
                // the arm's horizontal reach: its farthest link point from the swing axis
                now.links_m
                    .iter()
                    .map(|p| p[0].hypot(p[1]))
                    .fold(0.0f32, f32::max)
            );
            for (b, c) in scene.boxes().iter().zip(&clear) {
                let _ = write!(
                    timeline,
                    ",{:.3},{:.3},{c:.3}",
                    b.center_m[0], b.center_m[1]
                );
            }
            let _ = writeln!(timeline);
            if let Ok(mut p) = progress.lock() {
                *p = Progress {
                    t_s,
                    level: last_level,
                    braking: brake.is_some(),
                    emergencies: rep.emergency_episodes,
                };
            }
        }
    }
    done.store(true, Ordering::Relaxed);
    rep.duration_s = start.elapsed().as_secs_f64();
    rep.ecu_cycles = cycle;
    let total = scene.cut_m3();
    rep.cut_total_m3 = total;
    for i in 0..dig_cut_at_start.len() {
        let end = dig_cut_at_start.get(i + 1).copied().unwrap_or(total);
        rep.cut_per_dig_m3
            .push((end - dig_cut_at_start[i]).max(0.0));
    }
    match lidar.join() {
        Ok(Ok(run)) => {
            rep.lidar_packets = run.sent;
            rep.lidar_late_packets = run.late;
            let bytes: Vec<u8> = run.tx_ns.iter().flat_map(|t| t.to_le_bytes()).collect();
            std::fs::write(opts.out.join(LIDAR_TX_FILE), bytes)
                .context("writing the packet send times")?;
            let mut csv = String::from("actor,first_tx_ns,last_tx_ns\n");
            for (a, f, l) in run.passes {
                csv.push_str(&format!("{a},{f},{l}\n"));
            }
            std::fs::write(opts.out.join(LIDAR_PASSES_FILE), csv)
                .context("writing the sweep's passes")?;
        }
        Ok(Err(e)) => return Err(e.context("VLP-16 simulator")),
        Err(_) => anyhow::bail!("VLP-16 simulator thread panicked"),
    }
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
        opts.out.join(super::witness::PAUSES_FILE),
        super::witness::to_csv(&super::witness::merge(pauses)),
    )
    .context("writing the witnessed pauses")?;
    if let Some(h) = stereo {
        match h.join() {
            Ok(Ok(n)) => rep.stereo_clouds = n,
            Ok(Err(e)) => log::warn!("stereo simulator: {e:#}"),
            Err(_) => anyhow::bail!("stereo simulator thread panicked"),
        }
    }
    can_log.flush()?;
    timeline.flush()?;
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(opts.out.join(BRAKE_RX_FILE)).context("creating brake_rx.csv")?,
    );
    writeln!(f, "rx_ns,cycle8,level")?;
    for (t, c, l) in &brake_rx {
        writeln!(f, "{t},{c},{l}")?;
    }
    f.flush()?;
    result?;
    let json = serde_json::to_string_pretty(&rep)?;
    std::fs::write(opts.out.join("sim.json"), json).context("writing sim.json")?;
    Ok(rep)
}

/// Decodes a candump `-L` line back into a frame of the stack's bus (an 11-bit id, 8 data
/// bytes: the only frames on it), for tests and the report; `None` for any other line.
pub fn parse_candump_line(line: &str) -> Option<(f64, String, RawFrame)> {
    let l = cloud_io::candump::parse_line(line).ok()?;
    let id = u16::try_from(l.id).ok().filter(|&id| id <= 0x7FF)?;
    let data: [u8; 8] = l.data.try_into().ok()?;
    Some((l.t_s, l.iface, RawFrame::new(id, data)))
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn clearance_is_zero_when_the_bucket_touches() {
        let m = MachineNow {
            q: Default::default(),
            stroke_m: [0.0; 3],
            head_pa: [0.0; 3],
            rod_pa: [0.0; 3],
            swing_rad: 0.0,
            swing_rate_rad_s: 0.0,
            tip_m: [3.0, 0.0, 0.0],
            links_m: [
                [0.25, 0.0, 0.5],
                [1.5, 0.0, 1.0],
                [2.5, 0.0, 0.5],
                [3.0, 0.0, 0.0],
            ],
            dig_force_n: 0.0,
            braking: false,
        };
        let mut b = BoxNow {
            center_m: [2.0, 1.0],
            z0_m: 0.0,
            heading_rad: 0.0,
            half_m: [0.25, 0.25, 1.8],
            vel_m_s: [0.0; 2],
        };
        assert!((clearance_m(&b, &m, 0.381) - (0.75 - 0.381 / 2.0)).abs() < 1e-4);
        b.center_m = [2.0, 0.1];
        assert!(clearance_m(&b, &m, 0.381) < 0.0);
    }
}
