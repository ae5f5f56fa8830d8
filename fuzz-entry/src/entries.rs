//! The entry points, one per decoder; each takes any bytes and panics only when an invariant
//! of the format fails (a finding).

use ipc_schema::e2e::{E2eChecker, E2eStatus, Message, SourceCheckers};
use ipc_schema::msg;

/// An entry point: any bytes in, a panic only for a broken invariant.
pub type Entry = fn(&[u8]);

/// Every entry point by name (the cargo-fuzz target of the same name calls it).
pub const ENTRIES: &[(&str, Entry)] = &[
    ("vlp16_packet", vlp16_packet),
    ("pcap", pcap),
    ("pcd", pcd),
    ("ply", ply),
    ("stl", stl),
    ("can_frame", can_frame),
    ("j1939_frame", j1939_frame),
    ("candump_line", candump_line),
    ("messages", messages),
    ("e2e_sequence", e2e_sequence),
    ("machine_config", machine_config),
    ("mcap_recording", mcap_recording),
];

/// The largest range a VLP-16 return can have: 65,535 × 2 mm.
const VLP16_MAX_RANGE_M: f32 = 131.07;

/// One UDP payload through the VLP-16 decoder: a refusal, or at most 384 returns, each finite,
/// within the sensor's range, on one of its 16 rings, at an azimuth under 360°.
pub fn vlp16_packet(data: &[u8]) {
    let mut n = 0usize;
    let r = vlp16::packet::decode_packet(data, |p| {
        n += 1;
        assert!(
            [p.x_m, p.y_m, p.z_m, p.range_m]
                .iter()
                .all(|v| v.is_finite()),
            "{p:?}"
        );
        assert!(p.range_m > 0.0 && p.range_m <= VLP16_MAX_RANGE_M, "{p:?}");
        assert!(
            p.ring < 16 && p.laser < 16 && p.azimuth_cdeg < 36_000,
            "{p:?}"
        );
    });
    if r.is_ok() {
        assert!(n <= 384, "{n} returns from one packet");
        assert_eq!(data.len(), vlp16::packet::DATA_PACKET_LEN);
    }
}

/// A PCAP image through the replay: every reported offset inside the image, no more bytes
/// skipped than it has, every data packet 1,206 bytes; each packet then through the decoder
/// and the sweep check.
pub fn pcap(data: &[u8]) {
    let mut check = vlp16::source::SweepCheck::default();
    let Ok(st) = vlp16::source::replay(data, vlp16::source::DATA_PORT, |pkt| {
        assert!(pkt.offset < data.len());
        assert_eq!(pkt.payload.len(), vlp16::packet::DATA_PACKET_LEN);
        if let Ok(info) = vlp16::packet::decode_packet(pkt.payload, |_| {}) {
            let _ = check.check(&info);
        }
    }) else {
        return;
    };
    assert!(st.skipped_bytes <= data.len() as u64);
    assert!(st.malformed.len() as u64 <= st.malformed_count);
    assert!(st.malformed.iter().all(|m| m.offset <= data.len()));
    // a record takes 16 bytes of header at least
    assert!(st.records <= data.len() as u64 / 16);
}

fn finite_cloud(c: &cloud_io::Cloud, bytes: usize) {
    assert!(c.points.iter().flatten().all(|v| v.is_finite()));
    // a point takes at least two bytes a field of three (ASCII "0 0 0\n")
    assert!(
        c.read() <= bytes / 2 + 1,
        "{} points from {bytes} bytes",
        c.read()
    );
}

/// A PCD file: a refusal, or finite points no more than the bytes can hold.
pub fn pcd(data: &[u8]) {
    if let Ok(c) = cloud_io::pcd::read_pcd(data) {
        finite_cloud(&c, data.len());
    }
}

/// A PLY file: a refusal, or finite points no more than the bytes can hold.
pub fn ply(data: &[u8]) {
    if let Ok(c) = cloud_io::ply::read_ply(data) {
        finite_cloud(&c, data.len());
    }
}

/// An STL file: a refusal, or finite triangles, no more than a binary STL of that length holds
/// (50 bytes a triangle) or an ASCII one (well over 50 bytes a facet).
pub fn stl(data: &[u8]) {
    if let Ok(t) = cloud_io::stl::read(data) {
        assert!(t.iter().flatten().flatten().all(|v| v.is_finite()));
        assert!(
            t.len() <= data.len() / 50,
            "{} triangles from {} bytes",
            t.len(),
            data.len()
        );
    }
}

/// A CAN frame (bytes 0-1: the id, 11 bits; byte 2: the length; then the data): a refusal, or a
/// frame that encodes back to a frame decoding to the same values.
pub fn can_frame(data: &[u8]) {
    let (Some(id), Some(len)) = (data.get(..2), data.get(2)) else {
        return;
    };
    let mut frame = ipc_schema::can::RawFrame {
        id: u32::from(u16::from_le_bytes([id[0], id[1]]) & 0x7FF),
        len: len % 9,
        data: [0; 8],
    };
    let n = usize::from(frame.len);
    for (d, s) in frame.data.iter_mut().zip(data.iter().skip(3).take(n)) {
        *d = *s;
    }
    if let Ok(f) = ipc_schema::can::BusFrame::decode(&frame) {
        let again = ipc_schema::can::BusFrame::decode(&f.encode());
        assert_eq!(again, Ok(f), "{frame:?}");
    }
}

/// A J1939 frame (bytes: the 29-bit id little-endian in 4 bytes, the length, the data) through
/// the J1939 profile's decoders, as the bus monitor (`J1939Frame::decode`), the DBC table and the
/// machine-state assembly read it: a refusal, or a decoded frame whose re-encoding decodes to the
/// same values (the codec is a function of the values, whatever bits a sender put in reserved
/// places), every DBC signal finite, and an assembled machine state that passes validation.
pub fn j1939_frame(data: &[u8]) {
    use ipc_schema::j1939::cxd::Link;
    use ipc_schema::j1939::{dbc, Groups, J1939Frame};
    let (Some(id), Some(len)) = (data.get(..4), data.get(4)) else {
        return;
    };
    let id = u32::from_le_bytes([id[0], id[1], id[2], id[3]]);
    let mut bytes = [0u8; 8];
    for (d, s) in bytes.iter_mut().zip(data.iter().skip(5)) {
        *d = *s;
    }
    let frame = ipc_schema::can::RawFrame::extended(id, len % 9, bytes);
    let mut machine = machine_model::config::MachineConfig::thesis_default().expect("machine");
    machine.can.profile = machine_model::bus::CanProfile::J1939;
    let g = Groups::from_config(&machine.can.j1939);
    let mut decoder = ipc_schema::convert::MachineStateDecoder::new(machine, 2);
    if let Ok(Some(m)) = decoder.push(&frame, 1) {
        assert!(m.validate().is_ok(), "{m:?}");
    }
    let Ok(decoded) = J1939Frame::decode(&frame, &g) else {
        return;
    };
    let signals = dbc::dbc_signals(&frame, &g).expect("a decoded frame has its DBC signals");
    for (k, v) in signals.signals() {
        assert!(v.is_finite(), "{k} = {v} in {frame:?}");
    }
    let again = match decoded {
        J1939Frame::Command { source, command } => command.encode(&Link {
            cxd_address: source,
            ..g.link
        }),
        J1939Frame::Reply { destination, reply } => reply.encode(&Link {
            cxd_address: destination,
            ..g.link
        }),
        J1939Frame::Status { source, status } => status.encode(&Link {
            cxd_address: source,
            ..g.link
        }),
        J1939Frame::Machine(m) => m.encode(&g.machine),
        J1939Frame::Lever(l) => l.encode(g.lever_pgn, g.machine.ecu_address),
        J1939Frame::AddressClaimed { .. } | J1939Frame::Request { .. } => return,
    };
    let again = again.expect("a decoded frame encodes");
    let back = J1939Frame::decode(&again, &g).expect("a re-encoded frame decodes");
    match (decoded, back) {
        // the lever's deflection is re-quantised (0.1 %): compare to that
        (J1939Frame::Lever(a), J1939Frame::Lever(b)) => {
            assert!((a.deflection - b.deflection).abs() < 1e-6 && a.neutral == b.neutral)
        }
        (a, b) => assert_eq!(a, b, "{frame:?} → {again:?}"),
    }
}

/// A `candump -L` line: a refusal, or a frame of at most 8 bytes that formats back to a line
/// parsing to the same frame.
pub fn candump_line(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(l) = cloud_io::candump::parse_line(text) else {
        return;
    };
    assert!(l.data.len() <= 8, "{l:?}");
    let again = cloud_io::candump::format_line(0, &l.iface, l.id, l.extended, &l.data);
    let back = cloud_io::candump::parse_line(&again).unwrap_or_else(|e| panic!("{again}: {e}"));
    assert_eq!(
        (back.id, back.extended, back.data),
        (l.id, l.extended, l.data),
        "{again}"
    );
}

/// Any bytes as each message type (byte 0 picks it, the rest fill the payload from its start):
/// validation, the CRC and the E2E check answer, and the used length stays within the struct.
pub fn messages(data: &[u8]) {
    let Some((&pick, body)) = data.split_first() else {
        return;
    };
    match pick % 10 {
        0 => drop(one::<msg::LidarFrame>(body)),
        1 => drop(one::<msg::LidarPacket>(body)),
        2 => {
            let m = one::<msg::DetectionList>(body);
            assert!(m.valid_boxes().len() <= msg::DETECTION_CAPACITY);
        }
        3 => drop(one::<msg::MachineState>(body)),
        4 => drop(one::<msg::SafetyStatus>(body)),
        5 => drop(one::<msg::StereoCloud>(body)),
        6 => drop(one::<msg::MapReport>(body)),
        7 => drop(one::<msg::MappingInputs>(body)),
        8 => drop(one::<msg::Heartbeat>(body)),
        _ => drop(one::<msg::LogLine>(body)),
    }
}

fn one<M: Message>(body: &[u8]) -> Box<M> {
    let mut m: Box<M> = bytemuck::allocation::zeroed_box();
    let bytes = bytemuck::bytes_of_mut(m.as_mut());
    let n = body.len().min(bytes.len());
    bytes[..n].copy_from_slice(&body[..n]);
    assert!(m.used_len() <= core::mem::size_of::<M>());
    let _ = m.validate();
    let _ = m.compute_crc();
    let mut checkers = SourceCheckers::new(E2eChecker::new(3, 1_000_000_000));
    let now = m.header().time_of_validity_ns;
    let _ = checkers.classify(m.as_ref(), now);
    m
}

/// The stack's process source codes (`SourceId` 1..=6), stated here: the producers of a
/// heartbeat.
const PROCESS_SOURCES: core::ops::RangeInclusive<u16> = 1..=6;

/// A stream of heartbeats (13 bytes each: source, sequence, age) through one subscriber's
/// checkers: a source that is not a process is always WRONG-SOURCE, a gap reported as lost is
/// within the allowed 1..=3, and what is usable is what is in sequence from a process.
pub fn e2e_sequence(data: &[u8]) {
    let mut checkers = SourceCheckers::new(E2eChecker::new(3, 1_000_000_000));
    let now = 10_000_000_000u64;
    for c in data.chunks_exact(13) {
        let source = u16::from(c[0] % 9);
        let sequence = u64::from_le_bytes([c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8]]);
        let age_ms = u64::from(u32::from_le_bytes([c[9], c[10], c[11], c[12]]) % 2_000);
        let mut m: msg::Heartbeat = bytemuck::Zeroable::zeroed();
        m.header.source = source;
        m.header.sequence = sequence;
        m.header.time_of_validity_ns = now - age_ms * 1_000_000;
        m.process = msg::ProcessKind::Perception as u8;
        m.seal();
        let v = checkers.classify(&m, now);
        if !PROCESS_SOURCES.contains(&source) {
            assert_eq!(v.e2e, E2eStatus::WrongSource { received: source });
            continue;
        }
        match v.e2e {
            E2eStatus::OkSomeLost { lost } => assert!((1..=3).contains(&lost), "{lost}"),
            E2eStatus::Stale { age_ns, .. } => assert!(age_ns > 1_000_000_000, "{age_ns}"),
            E2eStatus::WrongSource { .. } => panic!("source {source} is a process"),
            _ => {}
        }
    }
}

/// A machine file's text: a refusal naming what is wrong, or a machine whose every checked value
/// is finite.
pub fn machine_config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(m) = machine_model::config::MachineConfig::from_toml(text, "fuzz") {
        assert!(m.lidar.position_m.iter().all(|v| v.is_finite()));
        assert!(m.cylinders.as_array().iter().all(|c| [
            c.bore_m,
            c.rod_m,
            c.closed_length_m,
            c.stroke_m,
            c.head_area_m2
        ]
        .iter()
        .all(|v| v.is_finite() && *v > 0.0)));
    }
}

/// A recording through the replay's reader: its messages, then the end or an error with an
/// offset within the file.
pub fn mcap_recording(data: &[u8]) {
    let mut seen = 0u64;
    let r = replay::recording::stream(
        data,
        |_, _| {},
        |m| {
            seen += 1;
            assert!(m.data.len() <= data.len());
            core::ops::ControlFlow::Continue(())
        },
    );
    match r {
        Ok(end) => assert_eq!(end.messages, seen),
        Err(replay::recording::ReadError::Damaged { offset, .. }) => {
            assert!(offset <= data.len() as u64)
        }
        Err(_) => {}
    }
}
