//! mapping process shell.
use anyhow::Result;
use clap::{Parser, Subcommand};
use core::time::Duration;
use ipc_schema::clock::monotonic_ns;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::ProcessKind;
use ipc_schema::transport::{self, Ipc, ProcessHeartbeat, Topic, TopicSubscriber};
use mapping::InputCounts;

#[derive(Parser, Debug)]
#[command(
    name = "mapping",
    version,
    about = "Ground mapping and excavation progress"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run the mapping process.
    Run {
        /// iceoryx2 namespace.
        #[arg(long, default_value = "exc")]
        namespace: String,
        /// Stop after this many seconds (default: until SIGINT/SIGTERM).
        #[arg(long)]
        duration_s: Option<f64>,
    },
}

fn drain<M: Topic>(sub: &TopicSubscriber<M>, now: u64, ok: &mut u64, rejected: &mut u64) {
    // The queue holds at most a few samples (Topic::QOS); bound the loop anyway.
    for _ in 0..64 {
        match sub.receive(now) {
            Ok(Some(d)) => match d.accepted() {
                Ok(_) => *ok += 1,
                Err(e) => {
                    *rejected += 1;
                    log::warn!("{}: {e}", M::NAME);
                }
            },
            Ok(None) => break,
            Err(e) => {
                log::error!("{e}");
                break;
            }
        }
    }
}

fn main() -> Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info")).init();
    let Cmd::Run {
        namespace,
        duration_s,
    } = Cli::parse().cmd;
    let ipc = Ipc::open("mapping", &namespace)?;
    let lidar = transport::lidar_cloud(&ipc)?.subscriber()?;
    let stereo = transport::stereo_cloud(&ipc)?.subscriber()?;
    let _report = transport::map_report(&ipc)?.publisher(SourceId::Mapping)?;
    let mut hb = ProcessHeartbeat::open(&ipc, ProcessKind::Mapping, SourceId::Mapping)?;
    log::info!("endpoints open; no mapping algorithms in this build yet");
    let stop_at = duration_s.map(|s| monotonic_ns() + (s * 1e9) as u64);
    let mut counts = InputCounts::default();
    let end = transport::run_periodic(&ipc, &mut hb, Duration::from_millis(100), stop_at, |now| {
        drain(&lidar, now, &mut counts.lidar_ok, &mut counts.rejected);
        drain(&stereo, now, &mut counts.stereo_ok, &mut counts.rejected);
    });
    log::info!("stopping ({end:?}); received {counts:?}");
    Ok(())
}
