//! The simulated VLP-16's sending thread: a packet of the latest scene at each packet's real
//! time (754 packets/s) over UDP to perception, its send time recorded, and the sweep's passes
//! over each actor (ground truth for the latency from an object's last return).

use super::body::MachineBody;
use super::lidar::{SweepPasses, Vlp16Sim};
use super::scene::Scene;
use crate::faults::FaultKind;
use anyhow::{Context, Result};
use machine_model::config::LidarMount;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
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
pub struct LidarRun {
    /// Packets sent.
    pub sent: u64,
    /// Packets the thread tried to send (also those refused while perception was not yet
    /// listening): its pace against real time.
    pub attempts: u64,
    /// Packets sent more than 1 ms after their time.
    pub late: u64,
    /// Returns from the machine's own body in them.
    pub machine_returns: u64,
    /// Per material patch, the median over its cells of their mean noiseless reading
    /// ([`super::lidar::median_cell_reading`]).
    pub material_readings: Vec<Option<f64>>,
    /// The same of the square-on readings.
    pub material_square_on: Vec<Option<f64>>,
    /// Each packet's send time, monotonic ns.
    pub tx_ns: Vec<u64>,
    /// (actor, first, last) send times of each pass, by first.
    pub passes: Vec<(usize, u64, u64)>,
    /// When the scenario's fault took effect (the first packet withheld or stamped with the
    /// frozen time), monotonic ns.
    pub fault_injected_ns: Option<u64>,
}

impl LidarRun {
    /// Writes [`LIDAR_TX_FILE`] and [`LIDAR_PASSES_FILE`] into `out`.
    pub fn write(&self, out: &Path) -> Result<()> {
        let bytes: Vec<u8> = self.tx_ns.iter().flat_map(|t| t.to_le_bytes()).collect();
        std::fs::write(out.join(LIDAR_TX_FILE), bytes).context("writing the packet send times")?;
        let mut csv = String::from("actor,first_tx_ns,last_tx_ns\n");
        for (a, f, l) in &self.passes {
            csv.push_str(&format!("{a},{f},{l}\n"));
        }
        std::fs::write(out.join(LIDAR_PASSES_FILE), csv).context("writing the sweep's passes")
    }
}

/// Wall-clock µs since the epoch (the VLP-16 stamps its packets in µs past the hour).
pub(crate) fn unix_us() -> u128 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros())
        .unwrap_or(0)
}

/// What the sending thread needs.
#[derive(Debug, Clone)]
pub struct LidarTx {
    /// Where perception listens.
    pub target: String,
    /// The sensor's mount and rotation rate.
    pub mount: LidarMount,
    /// Noise seed.
    pub seed: u64,
    /// Actors in the scene (for their passes).
    pub actors: usize,
    /// A fault of the sensor's (`LidarStopped`, `LidarFrozenTime`) from its time on.
    pub fault: Option<crate::faults::Fault>,
}

/// Starts the thread: packets from `start` until `done`, each of `scene` as it was at most
/// 50 ms ago (its actors at the time of the packet's first firing) with the machine's body at
/// its latest pose (`machine`, updated every ECU cycle).
pub fn spawn(
    tx: LidarTx,
    scene: Arc<Mutex<Scene>>,
    machine: Arc<Mutex<Option<MachineBody>>>,
    done: Arc<AtomicBool>,
    start: Instant,
) -> Result<JoinHandle<Result<LidarRun>>> {
    std::thread::Builder::new()
        .name("vlp16-sim".into())
        .spawn(move || -> Result<LidarRun> {
            let sock = std::net::UdpSocket::bind("127.0.0.1:0")
                .context("binding the simulator's UDP socket")?;
            sock.connect(&tx.target)
                .with_context(|| format!("UDP target {}", tx.target))?;
            let mut sim = Vlp16Sim::new(&tx.mount, tx.mount.rotation_hz, tx.seed ^ 0x11DA);
            let span = Duration::from_secs_f64(sim.packet_span_us() * 1e-6);
            let mut local = scene
                .lock()
                .map_err(|_| anyhow::anyhow!("scene lock poisoned"))?
                .clone();
            let mut pkt = [0u8; vlp16::packet::DATA_PACKET_LEN];
            // the wall clock at `start`: the sensor's clock, which stamps each packet with its
            // first firing's time whenever the packet leaves (as the VLP-16's own clock does)
            let start_unix_us = unix_us().saturating_sub(start.elapsed().as_micros());
            let mut run = LidarRun {
                tx_ns: Vec::with_capacity(1 << 16),
                ..Default::default()
            };
            // the sweep's passes over each actor, by send time
            let mut passes = SweepPasses::new(tx.actors, PASS_GAP_NS);
            let mut refreshed = Instant::now();
            let mut frozen_stamp = 0u32;
            // reordered: the packet held back to leave after the next one
            let mut held: Option<([u8; vlp16::packet::DATA_PACKET_LEN], u64)> = None;
            while !done.load(Ordering::Relaxed) {
                // the sensor fires from `first`; the packet leaves after its last firing
                let first_us = sim.next_time_us();
                let first = start + Duration::from_secs_f64(first_us * 1e-6);
                let due = first + span;
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                } else if now - due > Duration::from_millis(1) {
                    run.late += 1;
                }
                // the firing's time, not the send's: a late send (this thread preempted) does
                // not move the sensor's clock, which perception's sweep check relies on
                let mut stamp = ((start_unix_us + first_us as u128) % 3_600_000_000) as u32;
                let fault = tx
                    .fault
                    .filter(|f| first_us * 1e-6 >= f.at_s)
                    .map(|f| f.kind);
                if fault.is_some() && run.fault_injected_ns.is_none() {
                    // when the first altered packet was due to leave
                    run.fault_injected_ns = Some(ipc_schema::clock::monotonic_ns());
                    frozen_stamp = stamp;
                }
                if fault == Some(FaultKind::LidarLate) {
                    // the link holds the packet: it leaves on time and arrives this late
                    let arrives = due + Duration::from_millis(crate::faults::LIDAR_LATE_MS);
                    if let Some(wait) = arrives.checked_duration_since(Instant::now()) {
                        std::thread::sleep(wait);
                    }
                }
                if refreshed.elapsed() > Duration::from_millis(50) {
                    if let Ok(s) = scene.lock() {
                        local.clone_from(&s);
                    }
                    refreshed = Instant::now();
                }
                // the scene when the packet's firings began; the trailer's time is theirs
                local.set_time((first - start).as_secs_f32());
                if let Ok(body) = machine.lock() {
                    local.set_machine(*body);
                }
                match fault {
                    Some(FaultKind::LidarStopped) => {
                        // the sensor is silent: the packet's time passes unsent
                        sim.next_packet(&local, stamp, &mut pkt);
                        run.attempts += 1;
                        continue;
                    }
                    Some(FaultKind::LidarFrozenTime) => stamp = frozen_stamp,
                    _ => {}
                }
                let (_, hits) = sim.next_packet(&local, stamp, &mut pkt);
                run.attempts += 1;
                let copies = if fault == Some(FaultKind::LidarDuplicated) {
                    2
                } else {
                    1
                };
                // what leaves now, in order: this packet, and when reordered the one held
                // back before it (each pair swapped)
                let mut batch = [Some((pkt, hits)), None];
                if fault == Some(FaultKind::LidarReordered) {
                    match held.take() {
                        None => {
                            held = Some((pkt, hits));
                            continue;
                        }
                        Some(first) => batch[1] = Some(first),
                    }
                }
                for (out, out_hits) in batch.into_iter().flatten() {
                    // stamped before the send: the receiver's wake-up may preempt this thread
                    // inside `send`, so a stamp read after it can be later than perception's
                    // processing of the packet (seen on 2 cores: up to 0.13 ms)
                    let t = ipc_schema::clock::monotonic_ns();
                    // a duplicate is the same datagram again, right behind it
                    match (0..copies).try_for_each(|_| sock.send(&out).map(|_| ())) {
                        Ok(()) => {
                            run.sent += 1;
                            run.tx_ns.push(t);
                            passes.record(out_hits, t);
                        }
                        // nobody listening yet (perception starting): the sensor sends anyway
                        Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {}
                        Err(e) => return Err(e).context("sending a VLP-16 packet"),
                    }
                }
            }
            run.passes = passes.finish();
            run.machine_returns = sim.machine_returns;
            run.material_readings = super::lidar::median_cell_reading(
                &sim.material_cells,
                local.material_count(),
                |c| c.reading_sum,
            );
            run.material_square_on = super::lidar::median_cell_reading(
                &sim.material_cells,
                local.material_count(),
                |c| c.square_on_sum,
            );
            Ok(run)
        })
        .context("starting the VLP-16 thread")
}
