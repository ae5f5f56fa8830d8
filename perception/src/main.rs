//! perception process shell.
use anyhow::Result;
use clap::{Parser, Subcommand};
use core::time::Duration;
use ipc_schema::clock::monotonic_ns;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::ProcessKind;
use ipc_schema::transport::{self, Ipc, ProcessHeartbeat};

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
        /// Stop after this many seconds (default: until SIGINT/SIGTERM).
        #[arg(long)]
        duration_s: Option<f64>,
    },
    /// Decode a VLP-16 PCAP capture to points (CSV: revolution,x,y,z,intensity,ring,azimuth_deg,time_offset_us).
    Decode {
        /// Classic PCAP file (Ethernet/IPv4/UDP, data on port 2368).
        #[arg(long)]
        pcap: std::path::PathBuf,
        /// Output CSV.
        #[arg(long)]
        out: std::path::PathBuf,
    },
}

fn main() -> Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info")).init();
    let (namespace, duration_s) = match Cli::parse().cmd {
        Cmd::Run {
            namespace,
            duration_s,
        } => (namespace, duration_s),
        Cmd::Decode { pcap, out } => {
            use anyhow::Context as _;
            let data =
                std::fs::read(&pcap).with_context(|| format!("reading {}", pcap.display()))?;
            let mut f = std::fs::File::create(&out)
                .with_context(|| format!("creating {}", out.display()))?;
            let (st, revs) = perception::decode_pcap_csv(&data, &mut f)?;
            println!(
                "{}: {} records, {} data packets, {} position packets skipped, {} other, {} revolutions, {} malformed",
                pcap.display(), st.records, st.data_packets, st.position_packets, st.other, revs, st.malformed_count
            );
            for m in &st.malformed {
                println!("  malformed at byte {}: {}", m.offset, m.reason);
            }
            return Ok(());
        }
    };
    let ipc = Ipc::open("perception", &namespace)?;
    let _detections = transport::detections(&ipc)?.publisher(SourceId::Perception)?;
    let _cloud = transport::lidar_cloud(&ipc)?.publisher(SourceId::Perception)?;
    let mut hb = ProcessHeartbeat::open(&ipc, ProcessKind::Perception, SourceId::Perception)?;
    log::info!(
        "endpoints open ({:?}); no LiDAR pipeline in this build yet",
        perception::PUBLISHES
    );
    let stop_at = duration_s.map(|s| monotonic_ns() + (s * 1e9) as u64);
    let end = transport::run_periodic(&ipc, &mut hb, Duration::from_millis(100), stop_at, |_| {});
    log::info!("stopping ({end:?})");
    Ok(())
}
