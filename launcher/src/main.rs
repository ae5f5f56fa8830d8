//! launcher binary: `launcher --config MACHINE.toml [--file LAUNCH.toml]` starts the stack's
//! processes and supervises them until SIGINT/SIGTERM, the duration, or a critical failure.

use anyhow::{Context, Result};
use clap::Parser;
use launcher::{LaunchEnd, LaunchFile, LaunchOptions};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

/// Start the processes of a launch file and supervise them.
#[derive(Parser, Debug)]
#[command(name = "launcher", version)]
struct Cli {
    /// Launch file (default: the built-in launcher/launch/default.toml).
    #[arg(long)]
    file: Option<PathBuf>,
    /// iceoryx2 namespace for every process.
    #[arg(long, default_value = process_args::DEFAULT_NAMESPACE)]
    namespace: String,
    /// CAN bus for every process: auto[:IFACE], shm[:IFACE] or an interface.
    #[arg(long, default_value = process_args::DEFAULT_CAN)]
    can: String,
    /// The machine file every process runs with (e.g. machine-model/config/machine.toml):
    /// required, so that a launched stack never runs with the built-in thesis geometry unnoticed.
    #[arg(long)]
    config: PathBuf,
    /// Stop after this many seconds.
    #[arg(long, value_parser = process_args::parse_positive_seconds)]
    duration: Option<f64>,
    /// Log filter (env_logger syntax); RUST_LOG when omitted, else `info`.
    #[arg(long)]
    log: Option<String>,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    process_args::init_logging(cli.log.as_deref());
    let file = match &cli.file {
        Some(p) => LaunchFile::load(p)?,
        None => LaunchFile::builtin_default()?,
    };
    // refused here, once, rather than by three processes at their start
    machine_model::config::MachineConfig::load(&cli.config)?;
    // the heartbeats' node first: its signal handlers are then chained behind the flags below
    let ipc = ipc_schema::transport::Ipc::open("launcher", &cli.namespace)?;
    let mut beats = launcher::heartbeats::Heartbeats::open(&ipc)?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    let opts = LaunchOptions {
        namespace: cli.namespace,
        can: cli.can,
        config: cli.config,
        duration: cli.duration.map(Duration::from_secs_f64),
        // commands without a slash are looked up beside this executable first
        bin_dir: std::env::current_exe()
            .ok()
            .and_then(|p| p.parent().map(PathBuf::from)),
        stop,
        faults: Vec::new(),
    };
    let report = launcher::launch_watched(&file, &opts, &mut beats)?;
    for p in &report.processes {
        println!(
            "{}: started {}x, unexpected exits {:?}, hung at {:?} s, final {}",
            p.name, p.starts, p.unexpected_exits, p.hung_at_s, p.final_status
        );
    }
    if let LaunchEnd::CriticalFailure(name) = &report.end {
        anyhow::bail!("critical process {name} failed for good; see its log above");
    }
    Ok(())
}
