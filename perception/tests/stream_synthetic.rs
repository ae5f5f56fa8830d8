//! The streaming detector on synthetic VLP-16 packets (ray-cast here, with the real laser
//! angles, vertical offsets and firing times, encoded as real 1206-byte packets): each object
//! once per revolution, with the time of its own points, whatever the emission step; an object
//! across the azimuth wrap stays one object; a person's box centre is the body's, not its front
//! surface's.
use ipc_schema::msg::Detection;
use perception::stream::{Emit, StreamDetector};
use vlp16::packet::SEQUENCE_US;
use vlp16::source::PacketPoints;

mod synthetic;
use synthetic::{config, worker, Obj, Sensor};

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

/// `--emit 360` (documented as valid; issue 22 found it never published): one list a turn,
/// with the objects, as `revolution` gives.
#[test]
fn emitting_every_360_degrees_gives_a_list_a_turn() {
    let objs = [worker(5.0, 1.0), worker(-3.0, 4.0)];
    let every_turn = run(&objs, 6, Emit::EveryDeg(360.0), 10.0);
    let rev = run(&objs, 6, Emit::Revolution, 10.0);
    // six turns from 10°: wraps after 350°, then every 360°; detection from the second wrap
    assert!(
        (4..=6).contains(&every_turn.lists),
        "{} lists",
        every_turn.lists
    );
    assert!(every_turn.boxes.len() >= 2 * 3, "{:?}", every_turn.boxes);
    assert!(every_turn.boxes.len().abs_diff(rev.boxes.len()) <= 2);
}
