//! The fuzz smoke CI runs without a nightly toolchain: every entry point on its seeds (valid
//! inputs made here by the stack's own writers, and the shipped capture's first records), on
//! 2,000 deterministic mutations of each (byte flips, boundary values, cuts, repeats,
//! insertions: a fixed-seed xorshift), and on every file kept in `fuzz/corpus/ENTRY/` and
//! `fuzz/regressions/ENTRY/` (the long runs' corpus and each crash they found). A panic is a
//! finding; the test names the entry, the seed and the mutation.
use std::path::Path;

const CAPTURE: &[u8] = include_bytes!("../../perception/tests/data/VLP_16_Single.pcap");
const MACHINE_TOML: &str = include_str!("../../machine-model/config/machine.toml");
const MUTATIONS_PER_SEED: u32 = 2_000;

/// The capture cut after `records` records (walked by hand: 24-byte file header, 16-byte record
/// headers with the included length at bytes 8..12, little endian).
fn capture_head(records: usize) -> Vec<u8> {
    let mut at = 24;
    for _ in 0..records {
        let incl = u32::from_le_bytes(CAPTURE[at + 8..at + 12].try_into().expect("4")) as usize;
        at += 16 + incl;
    }
    CAPTURE[..at].to_vec()
}

fn first_data_packet() -> Vec<u8> {
    let mut first = None;
    vlp16::source::replay(CAPTURE, vlp16::source::DATA_PORT, |p| {
        first.get_or_insert_with(|| p.payload.to_vec());
    })
    .expect("capture");
    first.expect("a data packet")
}

fn frame_bytes(f: &ipc_schema::can::RawFrame) -> Vec<u8> {
    // the native profile's 11-bit id in two bytes, as the can_frame entry reads it
    let mut b = u16::try_from(f.id)
        .expect("an 11-bit id")
        .to_le_bytes()
        .to_vec();
    b.push(f.len);
    b.extend_from_slice(&f.data);
    b
}

fn tiny_recording() -> Vec<u8> {
    let opts = recorder::sink::SinkOptions {
        chunk_span_ns: 1_000_000,
        zstd_level: 1,
    };
    let mut sink =
        recorder::sink::McapSink::create(std::io::Cursor::new(Vec::new()), opts).expect("sink");
    let ch = sink
        .add_raw_channel(
            "heartbeat",
            "exc::v6::Heartbeat",
            64,
            ipc_schema::SCHEMA_VERSION,
        )
        .expect("channel");
    for k in 0..5u64 {
        let mut m: ipc_schema::msg::Heartbeat = bytemuck::Zeroable::zeroed();
        ipc_schema::Message::stamp(&mut m, ipc_schema::e2e::SourceId::Perception, k, k, k);
        ipc_schema::Message::seal(&mut m);
        sink.write(ch, k * 2_000_000, k, bytemuck::bytes_of(&m))
            .expect("write");
    }
    sink.finish().expect("finish").into_inner()
}

fn seeds(entry: &str) -> Vec<Vec<u8>> {
    let pts = [
        [1.0, 2.0, 3.0, 4.0],
        [-1.5, 0.0, 2.25, 100.0],
        [0.0, 0.0, 0.0, 0.0],
    ];
    match entry {
        "vlp16_packet" => {
            let p = first_data_packet();
            let mut empty = p.clone();
            for b in 0..12 {
                for c in 0..32 {
                    empty[b * 100 + 4 + c * 3] = 0;
                    empty[b * 100 + 5 + c * 3] = 0;
                }
            }
            vec![p, empty]
        }
        "pcap" => vec![capture_head(12), capture_head(1)],
        "pcd" => {
            let mut b = Vec::new();
            cloud_io::pcd::write_pcd(&mut b, &pts).expect("pcd");
            let ascii = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n".to_vec();
            vec![b, ascii]
        }
        "ply" => {
            let mut b = Vec::new();
            cloud_io::ply::write_ply(&mut b, &pts).expect("ply");
            let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty double x\nproperty float y\nproperty float z\nend_header\n".to_vec();
            for p in &pts[..2] {
                bin.extend(f64::from(p[0]).to_le_bytes());
                bin.extend(p[1].to_le_bytes());
                bin.extend(p[2].to_le_bytes());
            }
            vec![b, bin]
        }
        "stl" => {
            let t = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
            let mut b = Vec::new();
            cloud_io::stl::write(&mut b, &[([0.0, 0.0, 1.0], t), ([0.0, 0.0, -1.0], t)])
                .expect("stl");
            let ascii = b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n".to_vec();
            vec![b, ascii]
        }
        "j1939_frame" => {
            let mut cfg = machine_model::config::MachineConfig::thesis_default().expect("machine");
            cfg.can.profile = machine_model::bus::CanProfile::J1939;
            let g = ipc_schema::j1939::Groups::from_config(&cfg.can.j1939);
            let cycle = ipc_schema::convert::MachineCycle {
                stroke_m: [0.2, 0.3, 0.1],
                head_pa: [50e5; 3],
                rod_pa: [10e5; 3],
                swing_rad: 0.5,
                ..Default::default()
            };
            let mut frames: Vec<ipc_schema::can::RawFrame> =
                ipc_schema::convert::encode_machine_cycle_j1939(&g.machine, 3, &cycle)
                    .expect("frames")
                    .to_vec();
            frames.push(
                ipc_schema::j1939::joystick::SwingLever {
                    deflection: -0.4,
                    neutral: false,
                }
                .encode(g.lever_pgn, g.machine.ecu_address)
                .expect("lever"),
            );
            frames
                .iter()
                .map(|f| {
                    let mut b = f.raw_id().to_le_bytes().to_vec();
                    b.push(f.len);
                    b.extend_from_slice(f.bytes());
                    b
                })
                .collect()
        }
        "can_frame" | "candump_line" => {
            let cfg = machine_model::config::MachineConfig::thesis_default().expect("machine");
            let cycle = ipc_schema::convert::MachineCycle {
                stroke_m: [0.2, 0.3, 0.1],
                head_pa: [50e5; 3],
                rod_pa: [10e5; 3],
                swing_rad: 0.5,
                ..Default::default()
            };
            let frames = ipc_schema::convert::encode_machine_cycle(&cfg, 3, &cycle);
            if entry == "can_frame" {
                frames.iter().map(frame_bytes).collect()
            } else {
                frames
                    .iter()
                    .map(|f| {
                        cloud_io::candump::format_line(
                            1_700_000_000_123_456,
                            "vcan0",
                            f.raw_id(),
                            f.is_extended(),
                            f.bytes(),
                        )
                        .into_bytes()
                    })
                    .collect()
            }
        }
        "messages" => {
            let mut hb: ipc_schema::msg::Heartbeat = bytemuck::Zeroable::zeroed();
            ipc_schema::Message::stamp(&mut hb, ipc_schema::e2e::SourceId::Mapping, 7, 9, 9);
            ipc_schema::Message::seal(&mut hb);
            let mut v: Vec<Vec<u8>> = (0..10u8).map(|k| vec![k; 1]).collect();
            let mut sealed = vec![8u8];
            sealed.extend_from_slice(bytemuck::bytes_of(&hb));
            v.push(sealed);
            v
        }
        "e2e_sequence" => {
            let mut b = Vec::new();
            for (k, src) in [1u8, 1, 1, 7, 1, 2, 2, 1, 0, 1].iter().enumerate() {
                b.push(*src);
                b.extend((k as u64 * 2).to_le_bytes());
                b.extend((k as u32 * 300).to_le_bytes());
            }
            vec![b]
        }
        "machine_config" => vec![MACHINE_TOML.as_bytes().to_vec()],
        "mcap_recording" => vec![tiny_recording()],
        other => panic!("no seeds for {other}"),
    }
}

/// xorshift64*: the mutations are the same in every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn mutate(seed: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..=rng.below(4) {
        let at = rng.below(b.len());
        match rng.below(6) {
            0 if !b.is_empty() => b[at] ^= 1 << rng.below(8),
            1 if !b.is_empty() => b[at] = [0u8, 0xFF, 0x7F, 0x80, b'\n', b' '][rng.below(6)],
            2 => b.truncate(at),
            3 if !b.is_empty() => {
                let end = (at + 1 + rng.below(64)).min(b.len());
                let piece = b[at..end].to_vec();
                b.splice(at..at, piece);
            }
            4 => {
                let n = 1 + rng.below(16);
                let noise: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
                b.splice(at..at, noise);
            }
            _ if b.len() >= 4 => {
                let at = rng.below(b.len() - 3);
                let v = [0u32, u32::MAX, 0x7FFF_FFFF, b.len() as u32, 1 << 31][rng.below(5)];
                b[at..at + 4].copy_from_slice(&v.to_le_bytes());
            }
            _ => {}
        }
    }
    b
}

fn kept_files(entry: &str) -> Vec<(String, Vec<u8>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz");
    let mut out = Vec::new();
    for kind in ["corpus", "regressions"] {
        let Ok(rd) = std::fs::read_dir(root.join(kind).join(entry)) else {
            continue;
        };
        for e in rd.flatten() {
            if let Ok(bytes) = std::fs::read(e.path()) {
                out.push((e.path().display().to_string(), bytes));
            }
        }
    }
    out
}

#[test]
fn every_entry_point_survives_its_seeds_their_mutations_and_the_kept_corpus() {
    let mut ran = 0u64;
    for (name, entry) in fuzz_entry::ENTRIES {
        let seeds = seeds(name);
        assert!(!seeds.is_empty(), "{name}");
        for (s, seed) in seeds.iter().enumerate() {
            entry(seed);
            let mut rng = Rng(0x9E37_79B9_7F4A_7C15 ^ (s as u64 + 1) ^ name.len() as u64);
            for k in 0..MUTATIONS_PER_SEED {
                let m = mutate(seed, &mut rng);
                let r = std::panic::catch_unwind(|| entry(&m));
                assert!(
                    r.is_ok(),
                    "{name}: seed {s}, mutation {k} panicked; input ({} bytes) starts {:02x?}",
                    m.len(),
                    &m[..m.len().min(64)]
                );
                ran += 1;
            }
        }
        for (path, bytes) in kept_files(name) {
            let r = std::panic::catch_unwind(|| entry(&bytes));
            assert!(r.is_ok(), "{name}: {path} panicked");
            ran += 1;
        }
    }
    eprintln!(
        "{ran} inputs through {} entry points",
        fuzz_entry::ENTRIES.len()
    );
}

/// With `FUZZ_WRITE_SEEDS=DIR`, writes every entry's seeds to `DIR/ENTRY/seed-K`: the long
/// runs start from them (`scripts/fuzz.sh`), so that libFuzzer begins inside each format (a
/// VLP-16 packet is exactly 1,206 bytes: from nothing it never found one).
#[test]
fn seeds_are_written_out_when_asked() {
    let Some(dir) = std::env::var_os("FUZZ_WRITE_SEEDS") else {
        return;
    };
    for (name, _) in fuzz_entry::ENTRIES {
        let d = Path::new(&dir).join(name);
        std::fs::create_dir_all(&d).expect("seed folder");
        for (k, seed) in seeds(name).iter().enumerate() {
            std::fs::write(d.join(format!("seed-{k}")), seed).expect("seed");
        }
    }
}

/// The seeds are what they say: valid inputs each decoder accepts (so the mutations start from
/// the inside of each format, not from its refusals).
#[test]
fn the_seeds_are_accepted() {
    assert!(vlp16::packet::decode_packet(&seeds("vlp16_packet")[0], |_| {}).is_ok());
    let st = vlp16::source::replay(&seeds("pcap")[0], 2368, |_| {}).expect("pcap");
    assert_eq!((st.records, st.malformed_count), (12, 0));
    assert_eq!(
        cloud_io::pcd::read_pcd(&seeds("pcd")[0])
            .expect("pcd")
            .points
            .len(),
        3
    );
    assert_eq!(
        cloud_io::ply::read_ply(&seeds("ply")[1])
            .expect("ply")
            .points
            .len(),
        2
    );
    assert_eq!(cloud_io::stl::read(&seeds("stl")[0]).expect("stl").len(), 2);
    for f in seeds("can_frame") {
        let mut d = [0u8; 8];
        d.copy_from_slice(&f[3..11]);
        let raw = ipc_schema::can::RawFrame {
            id: u32::from(u16::from_le_bytes([f[0], f[1]])),
            len: f[2],
            data: d,
        };
        assert!(ipc_schema::can::BusFrame::decode(&raw).is_ok(), "{raw:?}");
    }
    assert!(machine_model::config::MachineConfig::from_toml(MACHINE_TOML, "t").is_ok());
    let end = replay::recording::stream(
        &seeds("mcap_recording")[0],
        |_, _| {},
        |_| std::ops::ControlFlow::Continue(()),
    )
    .expect("a whole recording");
    assert_eq!(end.messages, 5);
}
