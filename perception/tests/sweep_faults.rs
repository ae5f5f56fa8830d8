//! A sensor whose sweep breaks (issue 22: a stalled motor grew memory without bound, a frozen
//! clock cost quadratic time): perception refuses the packets that do not continue the sweep,
//! names the fault, publishes no detection list while it lasts (safety-core then brakes on the
//! lists' age) and holds a bounded number of returns; the detection comes back when the sweep
//! does. The sensor is the synthetic one of `synthetic/` (real packet encoding, 10 Hz).
use ipc_schema::msg::{DetectionList, LidarFrame};
use ipc_schema::transport::PublishError;
use machine_model::config::MachineConfig;
use perception::process::{MaskInput, Outputs, Perception, Refused};
use perception::stream::Emit;
use vlp16::source::{SweepFault, MAX_REVOLUTION_POINTS};

mod synthetic;
use synthetic::{config, worker, Obj, Sensor};

/// Counts what perception published.
#[derive(Debug, Default)]
struct Counted {
    lists: usize,
    clouds: usize,
    /// The last list's time of validity, ns.
    last_tov_ns: u64,
}

impl Outputs for Counted {
    fn packet(&mut self, _: &[u8], _: u64, _: Option<MaskInput>) -> Result<(), PublishError> {
        Ok(())
    }
    fn detections(
        &mut self,
        tov_ns: u64,
        fill: impl FnOnce(&mut DetectionList),
    ) -> Result<(), PublishError> {
        let mut m: Box<DetectionList> = bytemuck::allocation::zeroed_box();
        fill(&mut m);
        self.lists += 1;
        self.last_tov_ns = tov_ns;
        Ok(())
    }
    fn cloud(&mut self, _: u64, fill: impl FnOnce(&mut LidarFrame)) -> Result<(), PublishError> {
        let mut m: Box<LidarFrame> = bytemuck::allocation::zeroed_box();
        fill(&mut m);
        self.clouds += 1;
        Ok(())
    }
}

/// Packets in one second at 10 Hz (24 firings of 55.296 µs each).
const PACKETS_PER_S: usize = 754;

/// Lists in a second of detection at least: the 10 ms keep-alive gives 100 a second; detection
/// starts after the first two wraps (up to 0.2 s).
const LISTS_PER_S_MIN: usize = 50;

struct Rig {
    p: Perception<Counted>,
    s: Sensor,
    objs: [Obj; 1],
    refused: Vec<Refused>,
    largest_buffer: usize,
    /// Added to every packet's receive time, ns (a link that holds the packets).
    rx_delay_ns: u64,
    /// Receive time − time of validity of the last list published, ns: its age on arrival.
    last_list_age_ns: Option<i64>,
}

impl Rig {
    fn new() -> Self {
        let machine = MachineConfig::thesis_default().expect("the thesis machine");
        let p = Perception::new(config(), Emit::Packet, &machine, Counted::default())
            .expect("perception");
        Self {
            p,
            s: Sensor::new(10.0),
            objs: [worker(5.0, 1.0)],
            refused: Vec::new(),
            largest_buffer: 0,
            rx_delay_ns: 0,
            last_list_age_ns: None,
        }
    }

    /// Feeds `n` packets; returns the lists published meanwhile.
    fn feed(&mut self, n: usize) -> usize {
        let before = self.p.outputs().lists;
        for _ in 0..n {
            let (pkt, rx, _) = self.s.packet(&self.objs);
            let rx = rx + self.rx_delay_ns;
            let lists = self.p.outputs().lists;
            if let Err(e) = self.p.on_packet(&pkt, rx) {
                self.refused.push(e);
            }
            if self.p.outputs().lists > lists {
                self.last_list_age_ns = Some(rx as i64 - self.p.outputs().last_tov_ns as i64);
            }
            self.largest_buffer = self.largest_buffer.max(self.p.buffered_points());
        }
        self.p.outputs().lists - before
    }

    /// Feeds `pairs` pairs of packets each in the wrong order (the second first, the first
    /// right behind it); returns the lists published meanwhile.
    fn feed_swapped(&mut self, pairs: usize) -> usize {
        let before = self.p.outputs().lists;
        for _ in 0..pairs {
            let (first, _, _) = self.s.packet(&self.objs);
            let (second, rx, _) = self.s.packet(&self.objs);
            for (pkt, at) in [(second, rx), (first, rx + 10_000)] {
                if let Err(e) = self.p.on_packet(&pkt, at + self.rx_delay_ns) {
                    self.refused.push(e);
                }
            }
        }
        self.p.outputs().lists - before
    }
}

#[test]
fn a_stalled_motor_is_refused_as_such_and_detection_resumes_after_it() {
    let mut r = Rig::new();
    assert!(
        r.feed(PACKETS_PER_S) > LISTS_PER_S_MIN,
        "lists while turning"
    );
    assert!(
        r.refused.is_empty(),
        "{:?}",
        &r.refused[..r.refused.len().min(3)]
    );
    r.s.motor_stalled = true;
    let during = r.feed(5 * PACKETS_PER_S);
    // the first stalled packet still advanced from the last turning one
    assert!(during <= 1, "{during} lists while the motor stood");
    assert!(
        r.refused.len() >= 5 * PACKETS_PER_S - 1,
        "{}",
        r.refused.len()
    );
    assert!(r.refused.iter().all(|e| matches!(
        e,
        Refused::Sweep(SweepFault::RotationRate { rate_hz, .. }) if *rate_hz == 0.0
    )));
    assert_eq!(
        r.p.counters.sweep_faults.rotation_rate,
        r.refused.len() as u64
    );
    // nothing of the stalled packets was kept: a revolution's worth at most
    assert!(
        r.largest_buffer < 40_000,
        "{} returns held",
        r.largest_buffer
    );
    r.s.motor_stalled = false;
    r.refused.clear();
    // the ground fit was kept; the first list comes with the first packet that turns again
    assert!(
        r.feed(PACKETS_PER_S) > LISTS_PER_S_MIN,
        "lists after the motor turned again"
    );
    assert!(r.refused.len() <= 1, "{:?}", r.refused);
}

#[test]
fn a_frozen_sensor_clock_is_refused_and_its_packets_not_kept() {
    let mut r = Rig::new();
    r.feed(PACKETS_PER_S);
    r.s.clock_frozen = true;
    // the first packet after freezing still has its own time (the clock stopped after it)
    let during = r.feed(5 * PACKETS_PER_S);
    assert!(during <= 1, "{during} lists while the clock stood");
    assert_eq!(r.refused.len(), 5 * PACKETS_PER_S - 1);
    assert!(r
        .refused
        .iter()
        .all(|e| matches!(e, Refused::Sweep(SweepFault::SensorTimeStalled { .. }))));
    assert_eq!(
        r.p.counters.sweep_faults.time_stalled,
        r.refused.len() as u64
    );
    assert!(
        r.largest_buffer < 40_000,
        "{} returns held",
        r.largest_buffer
    );
    r.s.clock_frozen = false;
    r.refused.clear();
    assert!(r.feed(PACKETS_PER_S) > LISTS_PER_S_MIN);
    // the first packet after still bears the frozen time
    assert!(r.refused.len() <= 1, "{:?}", r.refused);
}

/// A sensor restart (its clock back to an earlier time) costs one packet: the new timeline is
/// taken from the packet after.
#[test]
fn a_clock_that_jumps_back_costs_one_packet() {
    let mut r = Rig::new();
    r.feed(2 * PACKETS_PER_S);
    r.s.set_clock_us(1_000_000.0);
    assert!(r.feed(PACKETS_PER_S) > LISTS_PER_S_MIN);
    assert_eq!(r.refused.len(), 1, "{:?}", r.refused);
    assert!(matches!(
        r.refused[0],
        Refused::Sweep(SweepFault::SensorTimeBackward { by_us }) if (by_us as f64 - 2e6).abs() < 2e3
    ));
    assert_eq!(r.p.counters.sweep_faults.time_backward, 1);
    // the sensor-to-host offset started again: what comes after is as fresh as before
    assert_eq!(r.p.counters.stream.clock_jumps, 1);
    assert_eq!(r.p.counters.stream.late_packets, 0);
}

/// Packets that arrive 300 ms late with the sensor's time going on (a link that holds them) are
/// stamped with their firings' time: the lists' age on arrival grows by the 300 ms, and no clock
/// jump is taken (which would make the old data look fresh).
#[test]
fn late_packets_keep_their_age() {
    let mut r = Rig::new();
    r.feed(2 * PACKETS_PER_S);
    let before = r.last_list_age_ns.expect("lists before");
    r.rx_delay_ns = 300_000_000;
    assert!(r.feed(PACKETS_PER_S) > LISTS_PER_S_MIN, "lists while late");
    let late = r.last_list_age_ns.expect("lists while late");
    let grew_ms = (late - before) as f64 / 1e6;
    assert!(
        (299.0..=301.0).contains(&grew_ms),
        "age grew by {grew_ms} ms"
    );
    assert!(
        r.refused.is_empty(),
        "{:?}",
        &r.refused[..r.refused.len().min(3)]
    );
    assert_eq!(r.p.counters.stream.clock_jumps, 0);
    assert!(
        r.p.counters.stream.late_packets >= PACKETS_PER_S as u64 - 1,
        "{} late",
        r.p.counters.stream.late_packets
    );
}

/// A sweep that creeps (0.01° per packet, packets 61.3 ms apart: too far apart for the sweep
/// check to tell the rate) never wraps: its revolution is cut on time, the lists stop, and
/// nothing grows.
#[test]
fn a_creeping_sweep_is_cut_on_time_and_stays_bounded() {
    let mut r = Rig::new();
    r.feed(PACKETS_PER_S);
    r.s.packet_gap_us = 60_000.0;
    // 0.01° in one packet's 1,327.1 µs plus the gap
    r.s.rate_hz = 0.01 / 360.0 / 61_327.1e-6;
    // until the first cut the sweep is not known to be lost (a list a packet, as each moves
    // the time of validity on by more than the 10 ms keep-alive), from then on no list
    assert!(r.feed(7) <= 7);
    let during = r.feed(2_993);
    assert!(
        r.refused.is_empty(),
        "{:?}",
        &r.refused[..r.refused.len().min(3)]
    );
    let cut = r.p.counters.stream.revolutions_cut;
    // by hand: the 7th packet after a revolution's first is 7 × 61.3 = 429 ms on (> 400 ms,
    // the 6th is at 368 ms), so a cut every 7 packets: 3,000 / 7 = 428
    assert!((427..=429).contains(&cut), "{cut} revolutions cut");
    assert_eq!(during, 0, "lists while the sweep crept");
    assert!(
        r.largest_buffer < MAX_REVOLUTION_POINTS,
        "{} returns held",
        r.largest_buffer
    );
}

/// A stream with every pair of packets swapped loses every second packet to the sweep check
/// (time backward): holes of 4.8° in every revolution, where a worker can hide. The lists are
/// withheld while it lasts (safety-core then brakes on their age) and come back with the order.
#[test]
fn a_reordered_stream_withholds_the_lists_until_it_is_in_order_again() {
    let mut r = Rig::new();
    r.feed(PACKETS_PER_S);
    let during = r.feed_swapped(PACKETS_PER_S / 2);
    // the first few swapped pairs come before the holes count up (4 within 100 ms)
    assert!(during <= 4, "{during} lists while out of order");
    assert!(
        r.p.counters.lists_withheld > 300,
        "{}",
        r.p.counters.lists_withheld
    );
    assert_eq!(r.refused.len(), PACKETS_PER_S / 2);
    assert!(r
        .refused
        .iter()
        .all(|e| matches!(e, Refused::Sweep(SweepFault::SensorTimeBackward { .. }))));
    r.refused.clear();
    // in order again: the holes age out of the 100 ms window, then lists as before
    assert!(r.feed(PACKETS_PER_S) > LISTS_PER_S_MIN);
    assert!(
        r.refused.is_empty(),
        "{:?}",
        &r.refused[..r.refused.len().min(3)]
    );
}

/// One swapped pair (a glitch) costs one packet and withholds nothing: a gap the tracker
/// coasts over.
#[test]
fn one_swapped_pair_withholds_nothing() {
    let mut r = Rig::new();
    r.feed(PACKETS_PER_S);
    r.feed_swapped(1);
    assert!(r.feed(PACKETS_PER_S) > LISTS_PER_S_MIN);
    assert_eq!(r.refused.len(), 1, "{:?}", r.refused);
    assert_eq!(r.p.counters.lists_withheld, 0);
}

/// Every packet twice loses nothing (each copy is refused as a repeat): no list withheld.
#[test]
fn duplicated_packets_withhold_nothing() {
    let mut r = Rig::new();
    r.feed(PACKETS_PER_S);
    let before = r.p.outputs().lists;
    for _ in 0..PACKETS_PER_S {
        let (pkt, rx, _) = r.s.packet(&r.objs);
        for at in [rx, rx + 10_000] {
            if let Err(e) = r.p.on_packet(&pkt, at) {
                r.refused.push(e);
            }
        }
    }
    assert!(r.p.outputs().lists - before > LISTS_PER_S_MIN);
    assert_eq!(r.refused.len(), PACKETS_PER_S);
    assert_eq!(r.p.counters.lists_withheld, 0);
}
