//! The streaming detector on synthetic VLP-16 packets (ray-cast here, with the real laser
//! angles, vertical offsets and firing times, encoded as real 1206-byte packets): each object
//! once per revolution, with the time of its own points, whatever the emission step; an object
//! across the azimuth wrap stays one object; a person's box centre is the body's, not its front
//! surface's.
use ipc_schema::msg::Detection;
use machine_model::config::LidarMount;
use perception::detect::DetectConfig;
use perception::stream::{Emit, StreamDetector};
use vlp16::packet::{
    DATA_PACKET_LEN, DISTANCE_UNIT_M, FIRING_US, PRODUCT_VLP16, RETURN_STRONGEST, SEQUENCE_US,
    VERTICAL_DEG, VERTICAL_OFFSET_M,
};
use vlp16::source::PacketPoints;

const SENSOR_Z: f32 = 1.8;
/// Host clock = sensor clock + this, and a packet arrives this long after its last firing.
const LATENCY_NS: u64 = 200_000;

/// A box standing on the ground: centre x, y and size l, w, h (axis-aligned).
#[derive(Debug, Clone, Copy)]
struct Obj {
    c: [f32; 2],
    size: [f32; 3],
}

fn worker(x: f32, y: f32) -> Obj {
    Obj {
        c: [x, y],
        size: [0.5, 0.5, 1.8],
    }
}

/// Nearest hit along the ray: (range, index of the object hit or None for the ground).
fn cast(o: [f32; 3], d: [f32; 3], objs: &[Obj]) -> Option<(f32, Option<usize>)> {
    let mut best: Option<(f32, Option<usize>)> = None;
    if d[2] < -1e-6 {
        let t = -o[2] / d[2];
        best = Some((t, None));
    }
    for (k, ob) in objs.iter().enumerate() {
        let lo = [ob.c[0] - ob.size[0] / 2.0, ob.c[1] - ob.size[1] / 2.0, 0.0];
        let hi = [
            ob.c[0] + ob.size[0] / 2.0,
            ob.c[1] + ob.size[1] / 2.0,
            ob.size[2],
        ];
        let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
        let mut hit = true;
        for a in 0..3 {
            if d[a].abs() < 1e-9 {
                if o[a] < lo[a] || o[a] > hi[a] {
                    hit = false;
                }
            } else {
                let (ta, tb) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        if hit && t0 <= t1 && t0 > 0.0 && best.is_none_or(|(b, _)| t0 < b) {
            best = Some((t0, Some(k)));
        }
    }
    best.filter(|(t, _)| *t < 100.0)
}

/// A VLP-16 turning at 10 Hz over a flat ground with `objs`, level at `SENSOR_Z`.
struct Sensor {
    /// Sensor time of the next packet's first firing, µs.
    t_us: f64,
    /// Azimuth of the next packet's first block, deg.
    az_deg: f64,
    noise: u64,
}

/// Host times of an object's returns in one packet: (object, first, last), ns.
type Hits = Vec<(usize, u64, u64)>;

impl Sensor {
    fn new(az_deg: f64) -> Self {
        Self {
            t_us: 1_000_000.0,
            az_deg,
            noise: 0x1234_5678_9abc_def1,
        }
    }

    /// The next packet, its receive time (host ns) and the host times of its hits per object.
    fn packet(&mut self, objs: &[Obj]) -> ([u8; DATA_PACKET_LEN], u64, Hits) {
        let deg_per_us = 10.0 * 360.0 * 1e-6;
        let mut out = [0u8; DATA_PACKET_LEN];
        let mut hits: Hits = Vec::new();
        let mut last_firing_us = self.t_us;
        for b in 0..12 {
            let base = b * 100;
            out[base] = 0xFF;
            out[base + 1] = 0xEE;
            let t_block = b as f64 * 2.0 * f64::from(SEQUENCE_US);
            let az_block = self.az_deg + t_block * deg_per_us;
            let az_cdeg = ((az_block.rem_euclid(360.0)) * 100.0).round() as u32 % 36_000;
            out[base + 2..base + 4].copy_from_slice(&(az_cdeg as u16).to_le_bytes());
            for seq in 0..2 {
                for laser in 0..16 {
                    let dt =
                        seq as f64 * f64::from(SEQUENCE_US) + laser as f64 * f64::from(FIRING_US);
                    // fire where the decoder will put the point (0.01° steps)
                    let az = ((f64::from(az_cdeg) + dt * deg_per_us * 100.0).round() * 0.01)
                        .to_radians() as f32;
                    let w = VERTICAL_DEG[laser].to_radians();
                    let d = [w.cos() * az.cos(), -w.cos() * az.sin(), w.sin()];
                    let o = [0.0, 0.0, SENSOR_Z + VERTICAL_OFFSET_M[laser]];
                    let ch = base + 4 + (seq * 16 + laser) * 3;
                    let firing_us = self.t_us + t_block + dt;
                    if let Some((r, what)) = cast(o, d, objs) {
                        self.noise ^= self.noise << 13;
                        self.noise ^= self.noise >> 7;
                        self.noise ^= self.noise << 17;
                        let n = ((self.noise % 2001) as f32 / 1000.0 - 1.0) * 0.01;
                        let raw = ((r + n) / DISTANCE_UNIT_M).round() as u16;
                        out[ch..ch + 2].copy_from_slice(&raw.to_le_bytes());
                        out[ch + 2] = 50;
                        last_firing_us = firing_us;
                        if let Some(k) = what {
                            let t = (firing_us * 1000.0) as u64 + LATENCY_NS;
                            match hits.iter_mut().find(|h| h.0 == k) {
                                Some(h) => h.2 = t,
                                None => hits.push((k, t, t)),
                            }
                        }
                    }
                }
            }
        }
        let stamp = (self.t_us as u64 % 3_600_000_000) as u32;
        out[1200..1204].copy_from_slice(&stamp.to_le_bytes());
        out[1204] = RETURN_STRONGEST;
        out[1205] = PRODUCT_VLP16;
        let period = 24.0 * f64::from(SEQUENCE_US);
        let rx = (last_firing_us * 1000.0) as u64 + LATENCY_NS;
        self.t_us += period;
        self.az_deg += period * deg_per_us;
        (out, rx, hits)
    }
}

fn config() -> DetectConfig {
    DetectConfig {
        mount: LidarMount {
            position_m: [0.0, 0.0, SENSOR_Z],
            ..Default::default()
        },
        ..DetectConfig::default()
    }
}

/// Runs `revs` revolutions; returns every emitted box with the index of the revolution it
/// came in, and the host times of each object's returns per revolution (by the revolution in
/// which the sweep ends at 360°: packets are counted from the start).
struct Run {
    boxes: Vec<(usize, Detection)>,
    /// (revolution, object, first, last) host times of hits.
    hits: Vec<(usize, usize, u64, u64)>,
    lists: usize,
    max_open: u32,
}

fn run(objs: &[Obj], revs: usize, emit: Emit, start_az_deg: f64) -> Run {
    let mut det = StreamDetector::new(config(), emit);
    let mut s = Sensor::new(start_az_deg);
    let mut r = Run {
        boxes: Vec::new(),
        hits: Vec::new(),
        lists: 0,
        max_open: 0,
    };
    let packets =
        (revs as f64 * 360.0 / (24.0 * f64::from(SEQUENCE_US) * 10.0 * 360.0 * 1e-6)) as usize;
    for k in 0..packets {
        let (pkt, rx, hits) = s.packet(objs);
        let rev = (k as f64 * 24.0 * f64::from(SEQUENCE_US) * 3.6e-3 / 360.0) as usize;
        for (o, a, b) in hits {
            match r.hits.iter_mut().find(|h| h.0 == rev && h.1 == o) {
                Some(h) => h.3 = b,
                None => r.hits.push((rev, o, a, b)),
            }
        }
        let (pts, info) = PacketPoints::decode(&pkt).expect("a valid packet");
        if let Some(e) = det.push(&pts, info, rx) {
            r.lists += 1;
            for b in e.boxes {
                assert!(b.time_of_validity_ns <= e.tov_ns, "box after its list");
                r.boxes.push((k, *b));
            }
        }
    }
    r.max_open = det.stats.max_open_points;
    r
}

fn near(b: &Detection, o: &Obj, within_m: f32) -> bool {
    (b.x_m - o.c[0]).hypot(b.y_m - o.c[1]) < within_m
}

/// The regression test: a scene with one static object fed packet by packet yields one
/// detection of it per revolution (the old sliding window re-detected it ten times), with the
/// time of its own points: the middle of its first and last return's firing, host clock.
#[test]
fn one_static_object_one_box_per_revolution_with_its_points_time() {
    let objs = [worker(5.0, 1.0)];
    let r = run(&objs, 8, Emit::Packet, 10.0);
    let boxes: Vec<&(usize, Detection)> = r
        .boxes
        .iter()
        .filter(|(_, b)| near(b, &objs[0], 0.6))
        .collect();
    assert_eq!(boxes.len(), r.boxes.len(), "only the worker: {:?}", r.boxes);
    // detection starts once a full revolution has fitted the ground (the second wrap)
    assert!(
        (5..=7).contains(&boxes.len()),
        "{} boxes in 8 revolutions: {boxes:?}",
        boxes.len()
    );
    // consecutive boxes one revolution (100 ms) apart
    for w in boxes.windows(2) {
        let dt = w[1].1.time_of_validity_ns - w[0].1.time_of_validity_ns;
        assert!((dt as i64 - 100_000_000).abs() < 200_000, "{dt} ns apart");
    }
    // each box's time is the middle of the worker's returns of that pass
    for (_, b) in &boxes {
        let (first, last) = r
            .hits
            .iter()
            .filter(|h| h.1 == 0)
            .map(|h| (h.2, h.3))
            .find(|(a, z)| *a <= b.time_of_validity_ns && b.time_of_validity_ns <= *z)
            .unwrap_or_else(|| {
                panic!(
                    "box time {} not within a pass: {:?}",
                    b.time_of_validity_ns, r.hits
                )
            });
        let mid = first + (last - first) / 2;
        assert!(
            (b.time_of_validity_ns as i64 - mid as i64).abs() < 60_000,
            "box at {} vs the middle of its returns {mid}",
            b.time_of_validity_ns
        );
    }
    // many lists (one per packet), few boxes: nothing re-detected
    assert!(r.lists > 400, "{} lists", r.lists);
}

/// The emission step is a latency choice: every packet, every 36° or once per revolution, the
/// same boxes come out (same points, same times); only the list they come in differs.
#[test]
fn the_emission_step_changes_latency_not_the_boxes() {
    let objs = [
        worker(5.0, 1.0),
        worker(-3.0, 4.0),
        worker(0.0, -8.0),
        Obj {
            c: [9.0, -6.0],
            size: [4.0, 2.0, 2.0],
        },
        worker(12.0, 0.4),
    ];
    let key = |r: &Run| {
        let mut v: Vec<[i64; 7]> = r
            .boxes
            .iter()
            .map(|(_, b)| {
                let mm = |x: f32| (x * 1000.0).round() as i64;
                [
                    mm(b.x_m),
                    mm(b.y_m),
                    mm(b.z_m),
                    mm(b.l_m),
                    mm(b.w_m),
                    i64::from(b.point_count),
                    b.time_of_validity_ns as i64,
                ]
            })
            .collect();
        v.sort_unstable();
        v
    };
    let packet = run(&objs, 6, Emit::Packet, 10.0);
    let sector = run(&objs, 6, Emit::EveryDeg(36.0), 10.0);
    let rev = run(&objs, 6, Emit::Revolution, 10.0);
    assert!(packet.boxes.len() >= 5 * 3, "{:?}", packet.boxes);
    // the revolution mode holds back the objects still open at its last wrap
    let (kp, ks, kr) = (key(&packet), key(&sector), key(&rev));
    assert!(ks.iter().all(|b| kp.contains(b)) && kr.iter().all(|b| kp.contains(b)));
    assert!(kp.len() - ks.len() <= 5 && kp.len() - kr.len() <= 5);
    // the same objects, the same passes: per object, the packet mode's boxes come first
    assert!(packet.lists > sector.lists && sector.lists > rev.lists);
    // what is carried from step to step stays a small part of a revolution's obstacle points
    assert!(packet.max_open < 2_000, "{} open points", packet.max_open);
}

/// A worker standing across the azimuth wrap (the sensor's 0°) is one object, not two halves
/// (after the first pass: detection starts at a wrap, half-way across this worker).
#[test]
fn an_object_across_the_wrap_is_one_box() {
    let objs = [worker(6.0, 0.0)];
    let mut r = run(&objs, 6, Emit::Packet, 350.0);
    r.boxes.remove(0);
    assert!(!r.boxes.is_empty());
    for (_, b) in &r.boxes {
        assert!(near(b, &objs[0], 0.2), "{b:?}");
        assert!(b.w_m > 0.4, "a half: {b:?}");
    }
    let first = r.boxes[0].1.time_of_validity_ns;
    let n = r.boxes.len();
    let last = r.boxes[n - 1].1.time_of_validity_ns;
    assert!(
        ((last - first) as f64 / (n - 1) as f64 - 1e8).abs() < 1e6,
        "one box per revolution"
    );
}

/// The sensor sees a worker's front: the box centre is the body's, within 5 cm, from any side
/// (face-on, at 45°), not the front surface's (25 cm too near face-on).
#[test]
fn a_persons_box_is_centred_on_the_body() {
    for (x, y) in [(5.0f32, 0.0f32), (3.0, 3.0), (0.0, -4.0), (-6.0, 2.0)] {
        let objs = [worker(x, y)];
        let r = run(&objs, 4, Emit::Packet, 10.0);
        assert!(r.boxes.len() >= 2);
        // the first pass of the worker across the wrap at (5, 0) is half-seen (detection
        // starts at the wrap)
        for (_, b) in &r.boxes[1..] {
            let err = (b.x_m - x).hypot(b.y_m - y);
            assert!(
                err < 0.05,
                "worker at ({x}, {y}): box centre {err} m off: {b:?}"
            );
            // the box still holds what was seen
            assert!(b.l_m >= 0.45 && b.w_m >= 0.45, "{b:?}");
        }
    }
    // a vehicle keeps its seen box (its depth is not its width across)
    let car = Obj {
        c: [8.0, 0.0],
        size: [2.0, 4.0, 2.0],
    };
    let r = run(&[car], 4, Emit::Packet, 10.0);
    for (_, b) in &r.boxes {
        assert!(b.x_m < 7.5, "the vehicle's near side: {b:?}");
    }
}
