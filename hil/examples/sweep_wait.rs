//! Diagnostic (not a benchmark, not a test): how long the streaming detector waits, in sweep
//! time, from an actor's last return to the emission of its box, with no process, no clock
//! and no VM in the way. The simulated VLP-16 ray-casts a scenario (default `crowded`) packet
//! by packet; each packet is handed to the detector as if received the instant its last
//! firing ended. A pass of the sweep over an actor (packets hitting it, gaps under 20 ms) is
//! matched, as `hil bench-latency` does, to the first emission holding a box near the actor.
//!
//! `cargo run --release -p hil --example sweep_wait [scenario] [revolutions]`
use hil::scenario::Scenario;
use hil::sim::lidar::{SweepPasses, Vlp16Sim};
use hil::sim::scene::Scene;
use perception::detect::DetectConfig;
use perception::stream::{Emit, StreamDetector};
use vlp16::source::PacketPoints;

/// A box as the diagnostic keeps it: x, y (m) and time of validity (ns).
type BoxSeen = (f32, f32, u64);

fn main() -> anyhow::Result<()> {
    let name = std::env::args().nth(1).unwrap_or_else(|| "crowded".into());
    let revolutions: usize = std::env::args().nth(2).map_or(Ok(300), |a| a.parse())?;
    let sc = Scenario::load(&name)?;
    let machine = sc.machine(machine_model::config::MachineConfig::thesis_default()?);
    let mut scene = Scene::new(&sc);
    let mut sim = Vlp16Sim::new(&machine.lidar, machine.lidar.rotation_hz, 7);
    let mut det = StreamDetector::new(
        DetectConfig {
            mount: machine.lidar,
            ..DetectConfig::default()
        },
        Emit::Packet,
    );
    let period_ms = sim.packet_period_us() * 1e-3;
    let packets =
        (revolutions as f64 * 1e3 / f64::from(machine.lidar.rotation_hz) / period_ms) as usize;
    let gap = (20.0 / period_ms) as usize;
    let mut pkt = [0u8; vlp16::packet::DATA_PACKET_LEN];
    // the sweep's passes over each actor, by packet index
    let mut sweep = SweepPasses::new(sc.actor.len(), gap as u64);
    // emissions: packet index, boxes (x, y, tov ns)
    let mut emitted: Vec<(usize, Vec<BoxSeen>)> = Vec::new();
    let mut push_us: Vec<(f64, u64)> = Vec::with_capacity(packets);
    for k in 0..packets {
        let t_us = sim.next_time_us();
        scene.set_time((t_us * 1e-6) as f32);
        let (_, hits) = sim.next_packet(&scene, (t_us as u64 % 3_600_000_000) as u32, &mut pkt);
        sweep.record(hits, k as u64);
        let (pts, info) = PacketPoints::decode(&pkt)?;
        let rx_ns = ((t_us + sim.packet_span_us()) * 1e3) as u64;
        let t0 = std::time::Instant::now();
        let boxes: Option<Vec<BoxSeen>> = det.push(&pts, info, rx_ns).map(|e| {
            e.boxes
                .iter()
                .map(|d| (d.x_m, d.y_m, d.time_of_validity_ns))
                .collect()
        });
        push_us.push((t0.elapsed().as_secs_f64() * 1e6, det.stats.ground_fits));
        if let Some(b) = boxes.filter(|b| !b.is_empty()) {
            emitted.push((k, b));
        }
    }
    // the detector's own time per packet (this host, one thread): the packets where the
    // previous revolution's ground was fitted apart
    let (mut fit, mut other): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
    for w in push_us.windows(2) {
        if w[1].1 > w[0].1 {
            fit.push(w[1].0)
        } else {
            other.push(w[1].0)
        }
    }
    for (what, v) in [
        ("ground-fit packets", &mut fit),
        ("other packets", &mut other),
    ] {
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[((v.len() - 1) as f64 * p) as usize];
        println!(
            "{what}: {} packets, µs p50 {:.0} p99 {:.0} p99.9 {:.0} max {:.0}",
            v.len(),
            q(0.5),
            q(0.99),
            q(0.999),
            q(1.0)
        );
    }
    let passes: Vec<(usize, usize, usize)> = sweep
        .finish()
        .into_iter()
        .map(|(a, f, l)| (a, f as usize, l as usize))
        .collect();
    // the first emission after the pass's last packet with a box near the actor at its time
    let mut waits: Vec<(f64, usize, f32, f32)> = Vec::new();
    let mut unmatched = 0;
    for &(a, first, last) in passes.iter().filter(|p| p.1 > 2 * packets / revolutions) {
        let actor = &sc.actor[a];
        let radius = hil::evidence::match_radius_m(actor.size());
        let from = emitted.partition_point(|e| e.0 + 2 < last);
        let hit = emitted[from..]
            .iter()
            .take_while(|e| e.0 < last + gap * 10)
            .find(|e| {
                e.1.iter().any(|&(x, y, tov)| {
                    let t_s = tov as f64 * 1e-9;
                    let q = actor.at(t_s as f32).0;
                    let tov_us = tov as f64 * 1e-3;
                    tov_us + 3e3 >= first as f64 * period_ms * 1e3
                        && tov_us <= (last + 1) as f64 * period_ms * 1e3 + 1e3
                        && (x - q[0]).hypot(y - q[1]) <= radius
                })
            });
        let Some(e) = hit else {
            unmatched += 1;
            continue;
        };
        // the gap to the nearest other actor then (within the clustering tolerance they are
        // one object: its box waits for the sweep over both)
        let t_s = (last as f64 * period_ms * 1e-3) as f32;
        scene.set_time(t_s);
        let boxes = scene.boxes();
        let gap = boxes
            .iter()
            .enumerate()
            .filter(|(b, _)| *b != a)
            .map(|(_, o)| boxes[a].gap_m(o))
            .fold(f32::INFINITY, f32::min);
        let q = boxes[a].center_m;
        waits.push((
            (e.0 as f64 - last as f64) * period_ms,
            a,
            q[0].hypot(q[1]),
            gap,
        ));
    }
    waits.sort_by(|x, y| x.0.total_cmp(&y.0));
    for (what, lo, hi) in [
        ("all", 0.0, f32::INFINITY),
        ("within 0.5 m of another", 0.0, 0.5),
        ("isolated (> 0.5 m)", 0.5, f32::INFINITY),
    ] {
        let v: Vec<f64> = waits
            .iter()
            .filter(|w| w.3 >= lo && w.3 < hi)
            .map(|w| w.0)
            .collect();
        if v.is_empty() {
            continue;
        }
        let q = |p: f64| v[((v.len() - 1) as f64 * p) as usize];
        println!(
            "{name}, {what}: {} passes; sweep wait from the last return's packet to the box (ms): p50 {:.2}, p99 {:.2}, p99.9 {:.2}, max {:.2}",
            v.len(), q(0.5), q(0.99), q(0.999), q(1.0)
        );
    }
    println!("{unmatched} passes with no box near the actor");
    println!("slowest (ms, actor, distance m, gap to the nearest other actor m):");
    for w in waits.iter().rev().take(12) {
        println!(
            "  {:6.2}  {:>12}  {:5.1}  {:5.2}",
            w.0, sc.actor[w.1].name, w.2, w.3
        );
    }
    Ok(())
}
