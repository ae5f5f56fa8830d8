//! perception process: VLP-16 packets from a live UDP socket or a PCAP replay, through the
//! library's assembler and detector, published on iceoryx2; and the `decode` tool.
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use core::time::Duration;
use ipc_schema::clock::monotonic_ns;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::{ProcessKind, ProcessState};
use ipc_schema::transport::{Ipc, ProcessHeartbeat};
use perception::detect::DetectConfig;
use perception::process::Perception;
use std::path::{Path, PathBuf};

#[derive(Parser, Debug)]
#[command(
    name = "perception",
    version,
    about = "VLP-16 perception for the excavator"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run the perception process.
    Run {
        /// iceoryx2 namespace.
        #[arg(long, default_value = "exc")]
        namespace: String,
        /// Replay this PCAP instead of listening on UDP.
        #[arg(long)]
        pcap: Option<PathBuf>,
        /// Replay as fast as possible instead of at the capture's pace.
        #[arg(long)]
        fast: bool,
        /// UDP address to listen on for data packets (live sensor).
        #[arg(long, default_value = "0.0.0.0:2368")]
        udp: String,
        /// CAN bus with the machine state (to mask the machine's own points): auto[:IFACE], shm[:IFACE] or an interface.
        #[arg(long, default_value = "auto:vcan0")]
        can: String,
        /// Machine configuration (TOML); the built-in thesis machine when omitted.
        #[arg(long)]
        config: Option<PathBuf>,
        /// When to emit the objects the sweep has passed: `packet` (every 1.33 ms, the least
        /// latency), `revolution` (once per turn), or a number of degrees (e.g. `36`: every 10 ms
        /// at 10 Hz). Each object is reported once per revolution whatever is chosen.
        #[arg(long, default_value = "packet", value_parser = perception::stream::Emit::parse)]
        emit: perception::stream::Emit,
        /// Stop after this many seconds (default: until SIGINT/SIGTERM, or the end of a PCAP).
        #[arg(long)]
        duration_s: Option<f64>,
    },
    /// Decode a VLP-16 PCAP capture to points: `.csv` (revolution,x,y,z,intensity,ring,azimuth_deg,time_offset_us), `.pcd` or `.ply`.
    Decode {
        /// Classic PCAP file (Ethernet/IPv4/UDP, data on port 2368).
        #[arg(long)]
        pcap: PathBuf,
        /// Output file; the extension picks the format.
        #[arg(long)]
        out: PathBuf,
    },
    /// Detect objects in a PCAP (per revolution) or a PCD cloud: CSV revolution,id,x,y,z,l,w,h,points.
    Detect {
        /// Classic PCAP file.
        #[arg(long, conflicts_with = "pcd")]
        pcap: Option<PathBuf>,
        /// PCD file (one cloud, sensor frame).
        #[arg(long)]
        pcd: Option<PathBuf>,
        /// Output CSV.
        #[arg(long)]
        out: PathBuf,
        /// Machine configuration (TOML; its `[lidar]` mount places the sensor); the built-in
        /// thesis machine when omitted.
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

fn load_machine(config: Option<&Path>) -> Result<machine_model::config::MachineConfig> {
    Ok(machine_model::config::MachineConfig::load_for_process(
        config,
        "perception",
    )?)
}

const HEARTBEAT_NS: u64 = 100_000_000;
/// A machine state older than this no longer masks (the machine then shows up as an object).
const MASK_MAX_AGE_NS: u64 = 100_000_000;

/// Machine state from the CAN bus, turned into the mask of the machine's own points.
struct MachineInput {
    input: ipc_schema::bus::MachineStateInput,
    masks: perception::mask::MaskBuilder,
    last_ns: Option<u64>,
}

impl MachineInput {
    fn open(
        can: &str,
        namespace: &str,
        machine: machine_model::config::MachineConfig,
    ) -> Result<Self> {
        Ok(Self {
            input: ipc_schema::bus::MachineStateInput::open(can, namespace, machine)?,
            masks: perception::mask::MaskBuilder::new(&machine, 0.35)?,
            last_ns: None,
        })
    }

    /// Drains up to 64 frames; updates the mask; drops it when the machine state is stale.
    fn poll(&mut self, p: &mut Perception, now: u64) {
        let masks = &self.masks;
        let last = &mut self.last_ns;
        self.input.poll(now, 64, |m| match masks.mask(m) {
            Ok(mask) => {
                p.set_machine_mask(Some(mask));
                *last = Some(now);
            }
            Err(e) => log::warn!("machine state not usable for the mask: {e}"),
        });
        if matches!(self.last_ns, Some(t) if now.saturating_sub(t) > MASK_MAX_AGE_NS) {
            p.set_machine_mask(None);
            self.last_ns = None;
        }
    }
}

fn main() -> Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info")).init();
    match Cli::parse().cmd {
        Cmd::Detect {
            pcap,
            pcd,
            out,
            config,
        } => {
            let cfg = DetectConfig {
                mount: load_machine(config.as_deref())?.lidar,
                ..DetectConfig::default()
            };
            let mut f = std::io::BufWriter::new(
                std::fs::File::create(&out)
                    .with_context(|| format!("creating {}", out.display()))?,
            );
            let n = match (pcap, pcd) {
                (Some(p), None) => {
                    let data =
                        std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
                    let mut revs: Vec<Vec<[f32; 4]>> = Vec::new();
                    let mut asm = vlp16::source::Assembler::new();
                    vlp16::source::replay(&data, vlp16::source::DATA_PORT, |pkt| {
                        let _ = asm.push(pkt.payload, pkt.capture_ns, |r| {
                            revs.push(
                                r.points
                                    .iter()
                                    .map(|q| [q.p.x_m, q.p.y_m, q.p.z_m, f32::from(q.p.intensity)])
                                    .collect(),
                            )
                        });
                    })?;
                    perception::detect_csv(
                        revs.iter()
                            .enumerate()
                            .map(|(k, r)| (k as u32, r.as_slice())),
                        cfg,
                        &mut f,
                    )?
                }
                (None, Some(p)) => {
                    let data =
                        std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
                    let pts = cloud_io::pcd::read_pcd(&data)
                        .with_context(|| format!("{} is not a usable PCD file", p.display()))?;
                    perception::detect_csv(std::iter::once((0u32, pts.as_slice())), cfg, &mut f)?
                }
                _ => anyhow::bail!("give --pcap or --pcd"),
            };
            println!("{n} boxes written to {}", out.display());
            Ok(())
        }
        Cmd::Decode { pcap, out } => {
            let data =
                std::fs::read(&pcap).with_context(|| format!("reading {}", pcap.display()))?;
            let ext = out
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or("csv")
                .to_ascii_lowercase();
            if ext == "pcd" || ext == "ply" {
                let (st, pts) = perception::pcap_points(&data)?;
                let mut f = std::io::BufWriter::new(
                    std::fs::File::create(&out)
                        .with_context(|| format!("creating {}", out.display()))?,
                );
                if ext == "pcd" {
                    cloud_io::pcd::write_pcd(&mut f, &pts)?;
                } else {
                    cloud_io::ply::write_ply(&mut f, &pts)?;
                }
                println!(
                    "{}: {} points written to {} ({} malformed)",
                    pcap.display(),
                    pts.len(),
                    out.display(),
                    st.malformed_count
                );
                return Ok(());
            }
            let mut f = std::fs::File::create(&out)
                .with_context(|| format!("creating {}", out.display()))?;
            let (st, revs) = perception::decode_pcap_csv(&data, &mut f)?;
            println!(
                "{}: {} records, {} data packets, {} position packets skipped, {} other, {} revolutions, {} malformed",
                pcap.display(),
                st.records,
                st.data_packets,
                st.position_packets,
                st.other,
                revs,
                st.malformed_count
            );
            for m in &st.malformed {
                println!("  malformed at byte {}: {}", m.offset, m.reason);
            }
            Ok(())
        }
        Cmd::Run {
            namespace,
            pcap,
            fast,
            udp,
            can,
            config,
            emit,
            duration_s,
        } => {
            let ipc = Ipc::open("perception", &namespace)?;
            let machine = load_machine(config.as_deref())?;
            let mut machine_in = MachineInput::open(&can, &namespace, machine)?;
            let mut p = Perception::open(
                &ipc,
                DetectConfig {
                    mount: machine.lidar,
                    ..DetectConfig::default()
                },
                emit,
                monotonic_ns,
            )?;
            let mut hb =
                ProcessHeartbeat::open(&ipc, ProcessKind::Perception, SourceId::Perception)?;
            let stop_at = duration_s.map(|s| monotonic_ns() + (s * 1e9) as u64);
            let mut last_hb = 0u64;
            let mut beat = |hb: &mut ProcessHeartbeat, now: u64| {
                if now.saturating_sub(last_hb) >= HEARTBEAT_NS {
                    last_hb = now;
                    if let Err(e) = hb.beat(now, ProcessState::Running) {
                        log::error!("{e}");
                    }
                }
            };
            let stop = |ipc: &Ipc, now: u64| {
                ipc.node().wait(Duration::ZERO).is_err() || matches!(stop_at, Some(t) if now >= t)
            };
            if let Some(path) = pcap {
                let data =
                    std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
                let mut packets = Vec::new();
                let st = vlp16::source::replay(&data, vlp16::source::DATA_PORT, |pkt| {
                    packets.push(pkt)
                })?;
                log::info!(
                    "replaying {} ({} data packets, {} malformed records){}",
                    path.display(),
                    st.data_packets,
                    st.malformed_count,
                    if fast { ", as fast as possible" } else { "" }
                );
                let t0 = monotonic_ns();
                let c0 = packets.first().map_or(0, |p| p.capture_ns);
                for pkt in &packets {
                    if !fast {
                        let due = t0 + pkt.capture_ns.saturating_sub(c0);
                        let now = monotonic_ns();
                        if due > now {
                            std::thread::sleep(Duration::from_nanos(due - now));
                        }
                    }
                    let now = monotonic_ns();
                    machine_in.poll(&mut p, now);
                    if let Err(e) = p.on_packet(pkt.payload, now) {
                        log::warn!("packet at byte {} refused: {e}", pkt.offset);
                    }
                    beat(&mut hb, now);
                    if stop(&ipc, now) {
                        break;
                    }
                }
            } else {
                let sock = std::net::UdpSocket::bind(&udp)
                    .with_context(|| format!("binding UDP {udp}"))?;
                sock.set_read_timeout(Some(Duration::from_millis(50)))?;
                log::info!("listening for VLP-16 data on UDP {udp}");
                let mut buf = [0u8; 2048];
                loop {
                    let now = monotonic_ns();
                    machine_in.poll(&mut p, now);
                    match sock.recv_from(&mut buf) {
                        Ok((n, from)) => {
                            if let Err(e) = p.on_packet(&buf[..n], monotonic_ns()) {
                                log::warn!("packet from {from} refused: {e}");
                            }
                        }
                        Err(e)
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                            ) => {}
                        Err(e) => log::error!("UDP receive: {e}"),
                    }
                    beat(&mut hb, now);
                    if stop(&ipc, now) {
                        break;
                    }
                }
            }
            let _ = hb.beat(monotonic_ns(), ProcessState::Stopping);
            log::info!("stopping: {:?}", p.counters);
            Ok(())
        }
    }
}
