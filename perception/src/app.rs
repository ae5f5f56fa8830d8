//! The `perception run` process as a library function: its arguments ([`RunArgs`]) and
//! [`run`], which wires the iceoryx2 node, the CAN bus, the clock and the machine file to
//! [`crate::input::run`]. The binary calls it with the process's iceoryx2 outputs; the HIL's
//! faulty perception calls it with an output stage of its own (the same pipeline, a defect
//! injected where the lists leave it).

use crate::detect::DetectConfig;
use crate::input::{InputError, MachineInput, PacketSource, Replay, RunEnd, UdpInput};
use crate::process::{Counters, Outputs, Perception};
use core::time::Duration;
use ipc_schema::clock::monotonic_ns;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::ProcessKind;
use ipc_schema::transport::{Ipc, OpenError, ProcessHeartbeat};
use process_args::ProcessArgs;
use std::path::PathBuf;

/// The arguments of `perception run`.
#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    /// Namespace, CAN bus, machine file, log filter.
    #[command(flatten)]
    pub process: ProcessArgs,
    /// Replay this PCAP instead of listening on UDP.
    #[arg(long)]
    pub pcap: Option<PathBuf>,
    /// Replay as fast as possible instead of at the capture's pace.
    #[arg(long)]
    pub fast: bool,
    /// UDP address to listen on for data packets (live sensor): on a controller, its address
    /// on the sensor's network, not every interface.
    #[arg(long, default_value = "0.0.0.0:2368")]
    pub udp: String,
    /// The sensor's IP address: datagrams from any other address are ignored and counted
    /// (without it, any sender on the network is taken for the sensor).
    #[arg(long)]
    pub lidar_source: Option<std::net::IpAddr>,
    /// When to emit the objects the sweep has passed: `packet` (every 1.33 ms, the least
    /// latency), `revolution` (once per turn), or a number of degrees (e.g. `36`: every 10 ms
    /// at 10 Hz). Each object is reported once per revolution whatever is chosen.
    #[arg(long, default_value = "packet", value_parser = crate::stream::Emit::parse)]
    pub emit: crate::stream::Emit,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM, or the end of a PCAP).
    #[arg(long, value_parser = process_args::parse_positive_seconds)]
    pub duration_s: Option<f64>,
}

/// Why the process could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// An iceoryx2 node, topic or port could not be opened.
    #[error(transparent)]
    Ipc(#[from] OpenError),
    /// The machine file could not be loaded.
    #[error(transparent)]
    Machine(#[from] machine_model::config::ConfigError),
    /// An input (CAN bus, PCAP, UDP socket) could not be opened, or the machine's geometry gives
    /// no mask.
    #[error(transparent)]
    Input(#[from] InputError),
}

/// How the process ended.
#[derive(Debug)]
pub struct Ended {
    /// Why the loop stopped.
    pub end: RunEnd,
    /// What perception did.
    pub counters: Counters,
}

/// Runs perception with `args`, its outputs opened on the process's node by `open_outputs`
/// (stamped with CLOCK_MONOTONIC), until a signal, `--duration-s` or the end of a replay.
pub fn run<O: Outputs>(
    args: &RunArgs,
    open_outputs: impl FnOnce(&Ipc, fn() -> u64) -> Result<O, OpenError>,
) -> Result<Ended, StartError> {
    let process = &args.process;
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
    let outputs = open_outputs(&ipc, monotonic_ns)?;
    let mut p = Perception::new(detect, args.emit, &machine, outputs).map_err(InputError::from)?;
    let mut hb = ProcessHeartbeat::open(&ipc, ProcessKind::Perception, SourceId::Perception)?;
    let mut source = match &args.pcap {
        Some(path) => {
            let r = Replay::open(path, !args.fast)?;
            log::info!(
                "replaying {} ({} data packets, {} malformed records){}",
                path.display(),
                r.stats.data_packets,
                r.stats.malformed_count,
                if args.fast {
                    ", as fast as possible"
                } else {
                    ""
                }
            );
            for m in &r.stats.malformed {
                log::warn!("{}: byte {}: {}", path.display(), m.offset, m.reason);
            }
            PacketSource::Replay(r)
        }
        None => {
            let u = UdpInput::bind(&args.udp, Duration::from_millis(50), args.lidar_source)?;
            match args.lidar_source {
                Some(s) => log::info!("listening for VLP-16 data on UDP {} from {s}", args.udp),
                None => log::warn!(
                    "listening for VLP-16 data on UDP {} from any address: give --lidar-source with the sensor's address on a controller",
                    args.udp
                ),
            }
            PacketSource::Udp(u)
        }
    };
    let stop_at = args
        .duration_s
        .map(|s| process_args::deadline_ns(monotonic_ns(), s));
    let end = crate::input::run(
        &mut source,
        &mut p,
        &mut machine_in,
        &mut hb,
        monotonic_ns,
        |now| ipc.node().wait(Duration::ZERO).is_err() || matches!(stop_at, Some(t) if now >= t),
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
    Ok(Ended {
        end,
        counters: p.counters,
    })
}
