//! Detection on the real capture (`tests/data/VLP_16_Single.pcap`, see its NOTICE): batch and
//! streaming.
use vlp16::source::{self, Assembler};

const CAPTURE: &[u8] = include_bytes!("data/VLP_16_Single.pcap");

struct Rev {
    points: Vec<source::RevPoint>,
}

fn revolutions(data: &[u8]) -> (source::ReplayStats, Vec<Rev>, Vec<(usize, String)>) {
    let mut asm = Assembler::new();
    let mut revs = Vec::new();
    let mut refused = Vec::new();
    let st = source::replay(data, source::DATA_PORT, |pkt| {
        if let Err(e) = asm.push(pkt.payload, pkt.capture_ns, |r| {
            revs.push(Rev {
                points: r.points.to_vec(),
            })
        }) {
            refused.push((pkt.offset, e.to_string()));
        }
    })
    .expect("pcap header");
    asm.finish(|r| {
        revs.push(Rev {
            points: r.points.to_vec(),
        })
    });
    (st, revs, refused)
}

/// The capture is of a moving, tilted sensor (median range 0.7 m in the first revolutions,
/// 2.5 m later; heights spread to ±8 m): its cluster counts change legitimately. The test
/// reports them and checks that the pipeline is deterministic on real data and finds objects.
#[test]
fn detections_on_the_capture_are_reported_and_deterministic() {
    use ipc_schema::msg::Detection;
    use perception::detect::{DetectConfig, Detector};
    let (_, revs, _) = revolutions(CAPTURE);
    // The capture's mount is unknown: sensor frame as machine frame, a short-range scene.
    let cfg = DetectConfig {
        mount: machine_model::config::LidarMount {
            position_m: [0.0, 0.0, 0.0],
            ..Default::default()
        },
        min_range_m: 0.3,
        ..DetectConfig::default()
    };
    let run = || {
        let mut det = Detector::new(cfg);
        let mut counts = Vec::new();
        for r in &revs[1..revs.len() - 1] {
            let mut out = [Detection::default(); 64];
            let (n, st) = det.detect(
                r.points.iter().map(|p| [p.p.x_m, p.p.y_m, p.p.z_m]),
                &mut out,
            );
            counts.push((n, st.clusters, st.ground_points, st.roi_points));
        }
        counts
    };
    let counts = run();
    println!("boxes, clusters, ground points, ROI points per full revolution: {counts:?}");
    assert_eq!(counts, run(), "same revolutions, same result");
    assert!(
        counts.iter().all(|c| c.0 >= 1),
        "a revolution without any object"
    );
    assert!(
        counts.iter().all(|c| c.2 > c.3 / 3),
        "ground not found in a revolution"
    );
}

/// Streaming over the capture: detection starts after the first full revolution; every
/// emission step's boxes are no later than their list and no older than a revolution; the
/// streamed boxes per revolution are about the batch detector's (the stream keeps an object
/// across the azimuth wrap whole, and classifies each revolution against the previous one's
/// ground, so the counts may differ by a box or two).
#[test]
fn streaming_over_the_capture() {
    use perception::stream::{Emit, StreamDetector};
    let mut packets = Vec::new();
    source::replay(CAPTURE, source::DATA_PORT, |p| packets.push(p.payload)).expect("capture");
    let (_, revs, _) = revolutions(CAPTURE);
    let cfg = perception::detect::DetectConfig {
        mount: machine_model::config::LidarMount {
            position_m: [0.0, 0.0, 0.0],
            ..Default::default()
        },
        min_range_m: 0.3,
        ..Default::default()
    };
    let mut det = StreamDetector::new(cfg, Emit::Packet);
    let (mut boxes, mut lists) = (0usize, 0usize);
    for (k, p) in packets.iter().enumerate() {
        let rx = 1_000_000_000 + k as u64 * 1_327_104;
        let (pts, info) = source::PacketPoints::decode(p).expect("decode");
        if let Some(e) = det.push(&pts, info, rx) {
            lists += 1;
            for b in e.boxes {
                assert!(b.time_of_validity_ns <= e.tov_ns);
                assert!(e.tov_ns - b.time_of_validity_ns < 120_000_000, "{b:?}");
            }
            boxes += e.boxes.len();
        }
    }
    assert!(det.running());
    assert!(lists > 500, "{lists} emission steps");
    // the batch detector on the same full revolutions
    let mut batch = perception::detect::Detector::new(cfg);
    let mut out = [ipc_schema::msg::Detection::default(); 64];
    let batch_boxes: usize = revs[2..revs.len() - 1]
        .iter()
        .map(|r| {
            batch
                .detect(
                    r.points.iter().map(|q| [q.p.x_m, q.p.y_m, q.p.z_m]),
                    &mut out,
                )
                .0
        })
        .sum();
    let streamed_revs = revs.len() - 3;
    println!("streamed {boxes} boxes in {lists} steps; batch {batch_boxes} over {streamed_revs} revolutions; {:?}", det.stats);
    let per_rev = |n: usize| n as f64 / streamed_revs as f64;
    assert!(
        (per_rev(boxes) - per_rev(batch_boxes)).abs() <= 2.0,
        "streamed {} per revolution, batch {}",
        per_rev(boxes),
        per_rev(batch_boxes)
    );
}
