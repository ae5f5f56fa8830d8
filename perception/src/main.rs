//! perception binary: command line → library. `run` wires the iceoryx2 node, the CAN bus, the
//! clock and the machine file to `perception::input::run`; `decode` and `detect` are file tools.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use core::time::Duration;
use ipc_schema::clock::monotonic_ns;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::ProcessKind;
use ipc_schema::transport::{Ipc, ProcessHeartbeat};
use perception::detect::DetectConfig;
use perception::input::{MachineInput, PacketSource, Replay, UdpInput};
use perception::process::Perception;
use process_args::{MachineArgs, ProcessArgs};
use std::path::PathBuf;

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
        #[command(flatten)]
        process: ProcessArgs,
        /// Replay this PCAP instead of listening on UDP.
        #[arg(long)]
        pcap: Option<PathBuf>,
        /// Replay as fast as possible instead of at the capture's pace.
        #[arg(long)]
        fast: bool,
        /// UDP address to listen on for data packets (live sensor): on a controller, its address
        /// on the sensor's network, not every interface.
        #[arg(long, default_value = "0.0.0.0:2368")]
        udp: String,
        /// The sensor's IP address: datagrams from any other address are ignored and counted
        /// (without it, any sender on the network is taken for the sensor).
        #[arg(long)]
        lidar_source: Option<std::net::IpAddr>,
        /// When to emit the objects the sweep has passed: `packet` (every 1.33 ms, the least
        /// latency), `revolution` (once per turn), or a number of degrees (e.g. `36`: every 10 ms
        /// at 10 Hz). Each object is reported once per revolution whatever is chosen.
        #[arg(long, default_value = "packet", value_parser = perception::stream::Emit::parse)]
        emit: perception::stream::Emit,
        /// Stop after this many seconds (default: until SIGINT/SIGTERM, or the end of a PCAP).
        #[arg(long, value_parser = process_args::parse_positive_seconds)]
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
        /// The machine file (its `[lidar]` mount places the sensor).
        #[command(flatten)]
        machine: MachineArgs,
    },
}

fn read(path: &std::path::Path) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("reading {}", path.display()))
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Run {
            process,
            pcap,
            fast,
            udp,
            lidar_source,
            emit,
            duration_s,
        } => {
            process.init_logging();
            let ipc = Ipc::open("perception", &process.namespace)?;
            let _log_lines =
                process.forward_logs("perception", ProcessKind::Perception, SourceId::Perception);
            let machine = process.load_machine("perception")?;
            let mut machine_in = MachineInput::open(&process.can, &process.namespace, machine)?;
            let detect = DetectConfig {
                mount: machine.lidar,
                ..DetectConfig::default()
            };
            let mut p = Perception::open(&ipc, detect, emit, &machine, monotonic_ns)?;
            let mut hb =
                ProcessHeartbeat::open(&ipc, ProcessKind::Perception, SourceId::Perception)?;
            let mut source = match pcap {
                Some(path) => {
                    let r = Replay::open(&path, !fast)?;
                    log::info!(
                        "replaying {} ({} data packets, {} malformed records){}",
                        path.display(),
                        r.stats.data_packets,
                        r.stats.malformed_count,
                        if fast { ", as fast as possible" } else { "" }
                    );
                    for m in &r.stats.malformed {
                        log::warn!("{}: byte {}: {}", path.display(), m.offset, m.reason);
                    }
                    PacketSource::Replay(r)
                }
                None => {
                    let u = UdpInput::bind(&udp, Duration::from_millis(50), lidar_source)?;
                    match lidar_source {
                        Some(s) => log::info!("listening for VLP-16 data on UDP {udp} from {s}"),
                        None => log::warn!(
                            "listening for VLP-16 data on UDP {udp} from any address: give --lidar-source with the sensor's address on a controller"
                        ),
                    }
                    PacketSource::Udp(u)
                }
            };
            let stop_at = duration_s.map(|s| process_args::deadline_ns(monotonic_ns(), s));
            let end = perception::input::run(
                &mut source,
                &mut p,
                &mut machine_in,
                &mut hb,
                monotonic_ns,
                |now| {
                    ipc.node().wait(Duration::ZERO).is_err()
                        || matches!(stop_at, Some(t) if now >= t)
                },
            );
            if let PacketSource::Udp(u) = &source {
                if u.foreign > 0 {
                    log::warn!(
                        "{} datagrams from other addresses than the sensor's were ignored",
                        u.foreign
                    );
                }
            }
            log::info!("stopping ({end:?}): {:?}", p.counters);
            Ok(())
        }
        Cmd::Decode { pcap, out } => {
            process_args::init_logging(None);
            let data = read(&pcap)?;
            let format = cloud_io::Format::from_path(&out)?;
            if format != cloud_io::Format::Csv {
                let (st, pts) = perception::pcap_points(&data)?;
                cloud_io::write_cloud(&out, &pts)?;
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
        Cmd::Detect {
            pcap,
            pcd,
            out,
            machine,
        } => {
            process_args::init_logging(None);
            let cfg = DetectConfig {
                mount: machine.load("perception")?.lidar,
                ..DetectConfig::default()
            };
            let mut f = std::io::BufWriter::new(
                std::fs::File::create(&out)
                    .with_context(|| format!("creating {}", out.display()))?,
            );
            let n = match (pcap, pcd) {
                (Some(p), None) => {
                    let (_, revs) = perception::pcap_revolutions(&read(&p)?)?;
                    let clouds = revs.iter().enumerate();
                    perception::detect_csv(
                        clouds.map(|(k, r)| (k as u32, r.as_slice())),
                        cfg,
                        &mut f,
                    )?
                }
                (None, Some(p)) => {
                    let c = cloud_io::pcd::read_pcd(&read(&p)?)
                        .with_context(|| format!("{} is not a usable PCD file", p.display()))?;
                    if c.not_finite_dropped > 0 {
                        log::warn!(
                            "{}: {} of its {} points have a NaN or infinite value and are left out",
                            p.display(),
                            c.not_finite_dropped,
                            c.read()
                        );
                    }
                    let pts = c.points.as_slice();
                    perception::detect_csv(std::iter::once((0u32, pts)), cfg, &mut f)?
                }
                _ => anyhow::bail!("give --pcap or --pcd"),
            };
            println!("{n} boxes written to {}", out.display());
            Ok(())
        }
    }
}
