//! VLP-16 decoding on the real capture (`perception/tests/data/VLP_16_Single.pcap`, see its
//! NOTICE) and on crafted malformed input.
use vlp16::packet;
use vlp16::source::{self, Assembler};

const CAPTURE: &[u8] = include_bytes!("../../perception/tests/data/VLP_16_Single.pcap");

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

#[test]
fn capture_decodes_into_full_revolutions() {
    let (st, revs, refused) = revolutions(CAPTURE);
    assert_eq!(
        (
            st.records,
            st.data_packets,
            st.position_packets,
            st.malformed_count
        ),
        (982, 827, 155, 0)
    );
    assert!(refused.is_empty());
    // partial first and last revolutions around 11 full ones
    assert_eq!(revs.len(), 13);
    let full = &revs[1..revs.len() - 1];
    for (k, r) in full.iter().enumerate() {
        let n = r.points.len();
        assert!(
            (10_000..=28_800).contains(&n),
            "revolution {}: {n} points",
            k + 1
        );
        let mut rings = [false; 16];
        let mut last_az = 0u16;
        for p in &r.points {
            rings[p.p.ring as usize] = true;
            assert!(
                p.p.azimuth_cdeg >= last_az,
                "azimuth not monotonic within revolution {}",
                k + 1
            );
            last_az = p.p.azimuth_cdeg;
            assert!(p.p.range_m > 0.0 && p.p.range_m <= 131.07);
        }
        assert!(
            rings.iter().all(|&r| r),
            "revolution {}: not all 16 rings",
            k + 1
        );
        // one revolution at 10 Hz lasts about 100 ms
        let span_ms = r.points.last().map_or(0, |p| p.time_offset_ns) as f64 * 1e-6;
        assert!(
            (90.0..=110.0).contains(&span_ms),
            "revolution {} spans {span_ms} ms",
            k + 1
        );
        println!("revolution {}: {n} points", k + 1);
    }
}

#[test]
fn points_match_a_hand_computation_from_the_raw_bytes() {
    // first record: 24-byte file header, 16-byte record header, 42 bytes Ethernet+IPv4+UDP
    let payload = &CAPTURE[24 + 16 + 42..24 + 16 + 42 + 1206];
    assert_eq!(&payload[0..2], &[0xFF, 0xEE]);
    let az0 = u16::from_le_bytes([payload[2], payload[3]]);
    let mut pts = Vec::new();
    packet::decode_packet(payload, |p| pts.push(p)).expect("decode");
    // laser 0 of block 0 (−15°), if it has a return; else the first laser that has one
    let (laser, raw) = (0..16)
        .map(|l| {
            (
                l,
                u16::from_le_bytes([payload[4 + 3 * l], payload[5 + 3 * l]]),
            )
        })
        .find(|(_, d)| *d != 0)
        .expect("a return in the first sequence");
    let r = f64::from(raw) * 0.002;
    let w = f64::from(packet::VERTICAL_DEG[laser]).to_radians();
    let az1 = u16::from_le_bytes([payload[102], payload[103]]);
    let gap = (f64::from(az1) - f64::from(az0)).rem_euclid(36_000.0);
    let az = (f64::from(az0) + gap * (laser as f64 * 2.304) / 110.592).round() * 0.01;
    let a = az.to_radians();
    // the VLP-16 manual's vertical correction of each laser id, mm (its laser table)
    let correction_mm = [
        11.2, -0.7, 9.7, -2.2, 8.1, -3.7, 6.6, -5.1, 5.1, -6.6, 3.7, -8.1, 2.2, -9.7, 0.7, -11.2,
    ];
    let (x, y, z) = (
        r * w.cos() * a.cos(),
        -r * w.cos() * a.sin(),
        r * w.sin() + correction_mm[laser] * 1e-3,
    );
    let p = pts[0];
    assert_eq!(p.laser as usize, laser);
    assert!(
        (f64::from(p.x_m) - x).abs() < 1e-3
            && (f64::from(p.y_m) - y).abs() < 1e-3
            && (f64::from(p.z_m) - z).abs() < 1e-4,
        "{p:?} vs ({x}, {y}, {z})"
    );
    assert_eq!(p.intensity, payload[4 + 3 * laser + 2]);
    assert_eq!(p.time_offset_ns, (laser as f64 * 2304.0).round() as u32);
}

/// A classic PCAP (µs, little endian) with Ethernet/IPv4/UDP records.
fn pcap(records: &[(u16, Vec<u8>)]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(&0xa1b2_c3d4u32.to_le_bytes());
    out.extend_from_slice(&2u16.to_le_bytes());
    out.extend_from_slice(&4u16.to_le_bytes());
    out.extend_from_slice(&[0; 8]);
    out.extend_from_slice(&65_535u32.to_le_bytes());
    out.extend_from_slice(&1u32.to_le_bytes());
    for (k, (port, payload)) in records.iter().enumerate() {
        let b = etherparse::PacketBuilder::ethernet2([1, 2, 3, 4, 5, 6], [6, 5, 4, 3, 2, 1])
            .ipv4([192, 168, 1, 201], [255, 255, 255, 255], 64)
            .udp(2368, *port);
        let mut frame = Vec::new();
        b.write(&mut frame, payload).expect("build");
        out.extend_from_slice(&(k as u32).to_le_bytes());
        out.extend_from_slice(&0u32.to_le_bytes());
        out.extend_from_slice(&(frame.len() as u32).to_le_bytes());
        out.extend_from_slice(&(frame.len() as u32).to_le_bytes());
        out.extend_from_slice(&frame);
    }
    out
}

#[test]
fn malformed_input_is_counted_with_offsets_and_skipped() {
    let good = CAPTURE[24 + 16 + 42..24 + 16 + 42 + 1206].to_vec();
    let mut bad_flag = good.clone();
    bad_flag[500] = 0x12; // block 5's flag
    let mut other_model = good.clone();
    other_model[1205] = 0x28;
    let file = pcap(&[
        (2368, good.clone()),
        (2368, vec![0u8; 100]),
        (2368, bad_flag),
        (2368, other_model),
        (2368, good),
    ]);
    let (st, _revs, refused) = revolutions(&file);
    assert_eq!(st.records, 5);
    assert_eq!(st.data_packets, 4, "the short packet is not a data packet");
    assert_eq!(st.malformed_count, 1);
    let record = |k: usize| 24 + k * (16 + 14 + 20 + 8 + 1206);
    assert_eq!(st.malformed[0].offset, record(1));
    assert!(
        st.malformed[0].reason.contains("100 bytes"),
        "{:?}",
        st.malformed[0]
    );
    assert_eq!(refused.len(), 2);
    let short_len = 16 + 14 + 20 + 8 + 100;
    assert_eq!(refused[0].0, record(1) + short_len);
    assert!(
        refused[0].1.contains("block 5") && refused[0].1.contains("0x12ee"),
        "{}",
        refused[0].1
    );
    assert!(refused[1].1.contains("0x28 (VLP-32C)"), "{}", refused[1].1);
}

#[test]
fn truncated_capture_keeps_what_came_before() {
    let cut = &CAPTURE[..CAPTURE.len() - 500];
    let (st, revs, _) = revolutions(cut);
    assert_eq!(st.malformed_count, 1);
    assert!(
        st.malformed[0].reason.contains("truncated"),
        "{:?}",
        st.malformed[0]
    );
    assert!(st.malformed[0].offset > CAPTURE.len() - 2_000);
    assert!(st.data_packets >= 826);
    assert!(revs.len() >= 12);
    assert!(source::replay(b"not a pcap at all", 2368, |_| {}).is_err());
}

/// Byte offsets of the capture's records, walked here from the classic PCAP layout (a 24-byte
/// file header, then per record 16 bytes of header with the included length at bytes 8..12,
/// little endian in this capture) — independently of the reader under test.
fn record_offsets(data: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut at = 24;
    while at + 16 <= data.len() {
        let incl = u32::from_le_bytes(data[at + 8..at + 12].try_into().expect("4 bytes")) as usize;
        out.push((at, incl));
        at += 16 + incl;
    }
    out
}

/// A corrupt record header mid-file used to end the replay there ("truncated", exit 0): now
/// the reader names the offset, skips exactly that record and reads every record after it.
#[test]
fn a_corrupt_record_header_mid_file_is_skipped_and_the_rest_read() {
    let recs = record_offsets(CAPTURE);
    assert_eq!(recs.len(), 982, "the capture's records, walked by hand");
    for (k, field, value) in [
        (400usize, 8usize, 0x7FFF_FFF0u32), // included length past the end of the file
        (401, 8, 70_000),                   // included length over the snap length
        (500, 4, 2_000_000),                // microseconds over a second
        (700, 12, 10),                      // original length under the included length
    ] {
        let (at, incl) = recs[k];
        let mut bad = CAPTURE.to_vec();
        bad[at + field..at + field + 4].copy_from_slice(&value.to_le_bytes());
        let (st, _, _) = revolutions(&bad);
        assert_eq!(st.records, 981, "record {k}: every other record read");
        assert_eq!(st.malformed_count, 1, "record {k}: {:?}", st.malformed);
        assert_eq!(st.malformed[0].offset, at, "record {k}");
        let why = &st.malformed[0].reason;
        let next = at + 16 + incl;
        assert!(
            why.contains("corrupt record header") && why.contains(&format!("at byte {next}")),
            "record {k}: {why}"
        );
        assert_eq!(st.skipped_bytes, (16 + incl) as u64, "record {k}");
        assert!(st.data_packets >= 826, "record {k}: {}", st.data_packets);
    }
}

/// Garbage after the last good record (no believable header anywhere after it) is reported
/// with its offset and length, and what came before is kept.
#[test]
fn garbage_after_the_records_is_named_not_read() {
    let mut bad = CAPTURE.to_vec();
    let end = bad.len();
    bad.extend(std::iter::repeat_n(0xA5u8, 3_000));
    let (st, _, _) = revolutions(&bad);
    assert_eq!(st.records, 982);
    assert_eq!(st.malformed_count, 1);
    assert_eq!(st.malformed[0].offset, end);
    assert!(
        st.malformed[0].reason.contains("no valid record after it")
            && st.malformed[0].reason.contains("3000 bytes"),
        "{:?}",
        st.malformed[0]
    );
    assert_eq!(st.skipped_bytes, 3_000);
}

/// The real capture is one continuous sweep: every data packet passes the sweep check.
#[test]
fn the_capture_is_one_continuous_sweep() {
    let mut check = source::SweepCheck::default();
    let mut faults = Vec::new();
    let st = source::replay(CAPTURE, source::DATA_PORT, |pkt| {
        if let Ok(info) = packet::decode_packet(pkt.payload, |_| {}) {
            if let Err(e) = check.check(&info) {
                faults.push((pkt.offset, e));
            }
        }
    })
    .expect("pcap header");
    assert_eq!(st.data_packets, 827);
    assert!(faults.is_empty(), "{faults:?}");
}
