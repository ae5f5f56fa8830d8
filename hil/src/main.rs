//! `hil`: launch the stack, run it against the (simulated) machine, and the vcan VM.
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use hil::launcher::{self, LaunchEnd, LaunchFile, LaunchOptions};
use ipc_schema::bus::{self, BusChoice};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "hil",
    version,
    about = "Run the excavator stack hardware-in-the-loop"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Start the processes of a launch file and supervise them.
    Launch {
        /// Launch file (default: the built-in hil/launch/default.toml).
        #[arg(long)]
        file: Option<PathBuf>,
        /// iceoryx2 namespace for every process.
        #[arg(long, default_value = "exc")]
        namespace: String,
        /// CAN bus for every process: auto[:IFACE], shm[:IFACE] or an interface.
        #[arg(long, default_value = "auto:vcan0")]
        can: String,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
    },
    /// Run the stack on the default scenario and check the safety frames on the bus.
    Run {
        /// Scenario (only the built-in default until the HIL simulator lands).
        #[arg(long)]
        scenario: Option<String>,
        /// CAN bus: auto, vcan0 (SocketCAN) or shm.
        #[arg(long, default_value = "auto")]
        can: String,
        /// Seconds to run.
        #[arg(long, default_value_t = 5.0)]
        duration: f64,
    },
}

fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    Ok(stop)
}

fn bin_dir() -> Option<PathBuf> {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(PathBuf::from))
}

fn can_arg(s: &str) -> String {
    match s {
        "auto" => "auto:vcan0".into(),
        "shm" => "shm:vcan0".into(),
        other => other.into(),
    }
}

fn main() -> Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info")).init();
    match Cli::parse().cmd {
        Cmd::Launch {
            file,
            namespace,
            can,
            duration,
        } => {
            let f = match file {
                Some(p) => LaunchFile::load(&p)?,
                None => LaunchFile::builtin_default()?,
            };
            let opts = LaunchOptions {
                namespace,
                can,
                duration: duration.map(Duration::from_secs_f64),
                bin_dir: bin_dir(),
                stop: stop_flag()?,
            };
            let r = launcher::launch(&f, &opts)?;
            for p in &r.processes {
                println!(
                    "{}: started {}x, unexpected exits {:?}, final {}",
                    p.name, p.starts, p.unexpected_exits, p.final_status
                );
            }
            if let LaunchEnd::CriticalFailure(name) = &r.end {
                anyhow::bail!("critical process {name} failed for good; see its log above");
            }
            Ok(())
        }
        Cmd::Run {
            scenario,
            can,
            duration,
        } => {
            if let Some(s) = scenario {
                anyhow::bail!("scenario {s:?}: the HIL simulator is not in this build yet; run without --scenario");
            }
            println!("hil run: the simulated machine, site and sensors are not in this build yet.");
            println!("Running the real processes for {duration} s and checking the safety frames on the bus as the ECU would. Without the simulator nobody sends machine state or detections, so safety-core must brake (faults DETECTIONS_STALE and MACHINE_STATE_STALE).");
            let namespace = format!("hil{}", std::process::id());
            let can = can_arg(&can);
            let f = LaunchFile::builtin_default()?;
            let opts = LaunchOptions {
                namespace: namespace.clone(),
                can: can.clone(),
                duration: Some(Duration::from_secs_f64(duration)),
                bin_dir: bin_dir(),
                stop: stop_flag()?,
            };
            let (bus_can, bus_ns) = (can.clone(), namespace.clone());
            // The bus is opened in the monitor's thread: iceoryx2 ports are single-threaded.
            let watcher = std::thread::spawn(move || -> Result<hil::monitor::BusSummary> {
                let mut ecu_bus = bus::open(&BusChoice::parse(&bus_can), &bus_ns)?;
                Ok(hil::monitor::watch(
                    ecu_bus.as_mut(),
                    Duration::from_secs_f64(duration),
                ))
            });
            let r = launcher::launch(&f, &opts)?;
            let s = watcher
                .join()
                .map_err(|_| anyhow::anyhow!("bus monitor thread panicked"))??;
            for p in &r.processes {
                println!(
                    "{}: started {}x, unexpected exits {:?}, final {}",
                    p.name, p.starts, p.unexpected_exits, p.final_status
                );
            }
            println!(
                "bus ({can}): {} brake frames ({} requesting BRAKE, max level {}, fault bits {:#04x}), {} heartbeats (max gap {:.1} ms), {} refused, {} counter errors",
                s.brake_frames, s.brake_requested, s.max_level, s.fault_bits, s.heartbeats,
                s.max_heartbeat_gap_us as f64 / 1000.0, s.refused, s.counter_errors
            );
            if let Some(why) = &s.first_refusal {
                println!("first refused frame: {why}");
            }
            if s.heartbeats == 0 {
                anyhow::bail!("no safety heartbeat on the bus: the ECU watchdog would brake");
            }
            Ok(())
        }
    }
}
