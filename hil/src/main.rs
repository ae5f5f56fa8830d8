//! `hil`: launch the stack, run it against the (simulated) machine, and the vcan VM.
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use ipc_schema::bus::{self, BusChoice};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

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
    /// Run the stack against the simulated machine and site: writes a JSON report, the CAN log
    /// (candump -L), the timeline and the tracks to DIR, and checks the scenario's verdicts.
    Run {
        /// Scenario: a shipped name (single-object, multi-object, no-hazard, digs-uniform,
        /// digs-varied, occlusion, materials) or a TOML file. Default: multi-object.
        #[arg(long)]
        scenario: Option<String>,
        /// CAN bus: auto (vcan0 if the kernel has it, else the shared-memory bus), vcan0 or shm.
        #[arg(long, default_value = "auto")]
        can: String,
        /// Seconds to run (default: the scenario's).
        #[arg(long, value_parser = process_args::parse_positive_seconds)]
        duration: Option<f64>,
        /// Output folder (default: a new folder under runs/).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Perception emits the objects once per revolution instead of after every packet.
        #[arg(long)]
        per_revolution: bool,
        /// Fault injection: SIGKILL the safety-core process this many seconds after the start.
        #[arg(long, value_parser = process_args::parse_seconds)]
        kill_safety_at: Option<f64>,
        /// Run the whole thing inside the project's vcan VM (kernel CAN on vcan0).
        #[arg(long)]
        vm: bool,
        /// Watch it live in the Foxglove app: the recorder serves its Foxglove channels on
        /// HOST:PORT over the Foxglove WebSocket protocol (default 127.0.0.1:8765 when given
        /// without a value; open ws://127.0.0.1:8765 with docs/foxglove-layout.json).
        #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
        foxglove: Option<String>,
    },
    /// The latency benchmark: a long crowded run (≥ 100,000 safety cycles by default), the
    /// latency chain per stage from HDR histograms, against the scan-to-brake target.
    BenchLatency {
        /// Safety cycles to cover (the crowded run lasts about cycles / 300 s streamed, cycles / 110 s
        /// per revolution).
        #[arg(long, default_value_t = 100_000)]
        cycles: u64,
        /// Scenario (default: crowded).
        #[arg(long, default_value = "crowded")]
        scenario: String,
        /// Perception emits once per revolution instead of after every packet.
        #[arg(long)]
        per_revolution: bool,
        /// Keep the other core busy with a spinning thread meanwhile.
        #[arg(long)]
        stress: bool,
        /// CAN bus: auto, vcan0 or shm.
        #[arg(long, default_value = "auto")]
        can: String,
        /// Output folder (default: a new folder under runs/).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// A soak: the stack on the crowded scene for MINUTES (at most 60), every process's resident
    /// set sampled and the latency tail per window; verdicts: no memory growth, no growing
    /// tail, nothing lost (the recorder's account), beside the run's own.
    Soak {
        /// How long, minutes.
        #[arg(long, value_parser = process_args::parse_positive_seconds)]
        minutes: f64,
        /// The windows memory and latency are compared in, minutes.
        #[arg(long, default_value_t = 5.0, value_parser = process_args::parse_positive_seconds)]
        window_minutes: f64,
        /// Scenario.
        #[arg(long, default_value = "crowded")]
        scenario: String,
        /// CAN bus: auto, vcan0 or shm.
        #[arg(long, default_value = "auto")]
        can: String,
        /// Output folder (default: a new folder under runs/).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The simulator process alone (started by `hil run`): machine + ECU on CAN, VLP-16 on UDP,
    /// stereo camera on iceoryx2.
    Sim {
        /// Scenario name or file.
        #[arg(long, default_value = hil::scenario::DEFAULT)]
        scenario: String,
        /// iceoryx2 namespace.
        #[arg(long, default_value = "exc")]
        namespace: String,
        /// CAN bus: auto[:IFACE], shm[:IFACE] or an interface.
        #[arg(long, default_value = "auto:vcan0")]
        can: String,
        /// Where perception listens.
        #[arg(long, default_value = "127.0.0.1:2368")]
        udp: String,
        /// Seconds to run (default: the scenario's).
        #[arg(long, value_parser = process_args::parse_positive_seconds)]
        duration: Option<f64>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Machine configuration (TOML); the built-in thesis machine when omitted.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Labelled survey rows from a run's 5D map: every cell on a material patch of the run's
    /// scenario, labelled with the patch's class (`class` or name). Train the mapping
    /// process's classifier with them (`mapping run --train`, a scenario's `train`).
    Labels {
        /// `hil run` output folders (each one's `scenario.toml` and `mapping/map5d.csv`): their
        /// rows go out together (a survey under several noise seeds teaches the classifier how
        /// much one contact's force repeats).
        #[arg(long, num_args = 1.., required = true)]
        run: Vec<PathBuf>,
        /// Output CSV.
        #[arg(long)]
        out: PathBuf,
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
        Cmd::Run {
            scenario,
            can,
            duration,
            out,
            per_revolution,
            kill_safety_at,
            vm,
            foxglove,
        } => {
            if vm {
                return run_in_vm();
            }
            let sc = hil::scenario::Scenario::load(
                scenario.as_deref().unwrap_or(hil::scenario::DEFAULT),
            )?;
            let duration_s = duration.unwrap_or(sc.duration_s);
            let out = out.unwrap_or_else(hil::runner::default_out);
            let opts = hil::runner::RunOptions {
                per_revolution,
                kill_safety_at_s: kill_safety_at,
                foxglove,
                ..hil::runner::RunOptions::new(sc, duration_s, can_arg(&can), out, bin_dir())
            };
            let r = hil::runner::run(&opts, stop_flag()?)?;
            print!("{}", r.summary());
            if !r.passed() {
                anyhow::bail!(
                    "scenario {}: verdicts failed (report in {})",
                    opts.scenario.name,
                    opts.out.display()
                );
            }
            Ok(())
        }
        Cmd::Soak {
            minutes,
            window_minutes,
            scenario,
            can,
            out,
        } => {
            let mut sc = hil::scenario::Scenario::load(&scenario)?;
            let (duration_s, soak) = hil::soak::SoakOptions::for_minutes(minutes, window_minutes)?;
            sc.duration_s = duration_s;
            let out = out.unwrap_or_else(hil::runner::default_out);
            let opts = hil::runner::RunOptions {
                soak: Some(soak),
                ..hil::runner::RunOptions::new(sc, duration_s, can_arg(&can), out, bin_dir())
            };
            let r = hil::runner::run(&opts, stop_flag()?)?;
            print!("{}", r.summary());
            anyhow::ensure!(
                r.passed(),
                "soak on {}: verdicts failed (report in {})",
                opts.scenario.name,
                opts.out.display()
            );
            Ok(())
        }
        Cmd::BenchLatency {
            cycles,
            scenario,
            per_revolution,
            stress,
            can,
            out,
        } => {
            let mut sc = hil::scenario::Scenario::load(&scenario)?;
            let duration_s = hil::latency::bench_duration_s(cycles, per_revolution);
            sc.duration_s = duration_s;
            let out = out.unwrap_or_else(hil::runner::default_out);
            let opts = hil::runner::RunOptions {
                per_revolution,
                ..hil::runner::RunOptions::new(sc, duration_s, can_arg(&can), out, bin_dir())
            };
            println!(
                "hil bench-latency: {} for {duration_s:.0} s (≈ {cycles} safety cycles), perception {}, {}",
                opts.scenario.name,
                if per_revolution { "per revolution" } else { "streamed after every packet" },
                if stress { "the other core kept busy" } else { "no extra load" }
            );
            let busy = stress.then(hil::latency::BusyCore::start);
            let r = hil::runner::run(&opts, stop_flag()?);
            drop(busy);
            let r = r?;
            print!("{}", r.latency.table());
            println!(
                "safety statuses recorded: {} (asked for ≥ {cycles}); report: {}/report.json",
                r.safety.statuses, r.out
            );
            Ok(())
        }
        Cmd::Labels { run, out } => {
            let (all, each) = hil::materials::labels_of_runs(&run)?;
            for r in &each {
                println!(
                    "{} labelled rows from {} cells of {}",
                    r.rows,
                    r.cells,
                    r.map_path.display()
                );
            }
            std::fs::write(&out, &all).with_context(|| format!("writing {}", out.display()))?;
            println!(
                "{} labelled rows → {}",
                all.lines().count().saturating_sub(1),
                out.display()
            );
            Ok(())
        }
        Cmd::Sim {
            scenario,
            namespace,
            can,
            udp,
            duration,
            out,
            config,
        } => {
            let sc = hil::scenario::Scenario::load(&scenario)?;
            let machine = sc.machine(machine_model::config::MachineConfig::load_for_process(
                config.as_deref(),
                "hil sim",
            )?);
            let opts = hil::sim::run::SimOptions {
                duration_s: duration.unwrap_or(sc.duration_s),
                scenario: sc,
                machine,
                udp_target: udp,
                namespace: Some(namespace.clone()),
                out,
            };
            let mut ecu_bus = bus::open(&BusChoice::parse(&can), &namespace)?;
            log::info!("ECU on {}", ecu_bus.describe());
            let progress = std::sync::Mutex::new(hil::sim::run::Progress::default());
            let stop = stop_flag()?;
            let r = hil::sim::run::run(&opts, ecu_bus.as_mut(), &stop, &progress)?;
            log::info!(
                "simulated {:.1} s: {} ECU cycles, {} VLP-16 packets ({} late), {} stereo clouds, {} EMERGENCY episodes",
                r.duration_s, r.ecu_cycles, r.lidar_packets, r.lidar_late_packets, r.stereo_clouds, r.emergency_episodes
            );
            log::info!(
                "pause witnesses (one per CPU, pinned {:?}, SCHED_FIFO {}): {} wake-ups over 1 ms late, the longest {:.1} ms",
                r.witness_cpus, r.witness_fifo, r.witness_pauses, r.witness_longest_ms
            );
            Ok(())
        }
    }
}

/// `hil run --vm …`: the same command inside the vcan VM, on vcan0.
fn run_in_vm() -> Result<()> {
    let exe = std::env::current_exe().context("locating the hil executable")?;
    let mut args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--vm").collect();
    // the VM has kernel CAN: use it
    if let Some(i) = args.iter().position(|a| a == "--can") {
        args.drain(i..(i + 2).min(args.len()));
    }
    args.retain(|a| !a.starts_with("--can="));
    args.extend(["--can".into(), "vcan0".into()]);
    let script = exe
        .ancestors()
        .find_map(|d| {
            let p = d.join("hil/vm/run-in-vm.sh");
            p.is_file().then_some(p)
        })
        .or_else(|| {
            let p = PathBuf::from("hil/vm/run-in-vm.sh");
            p.is_file().then_some(p)
        })
        .context("hil/vm/run-in-vm.sh not found: run from the repository")?;
    let status = std::process::Command::new(script)
        .arg("--")
        .arg(&exe)
        .args(&args)
        .status()
        .context("starting the vcan VM")?;
    if !status.success() {
        anyhow::bail!("hil run in the VM failed: {status}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
        let fox = |args: &[&str]| match Cli::try_parse_from(args).expect("parse").cmd {
            Cmd::Run { foxglove, .. } => foxglove,
            _ => panic!("not run"),
        };
        assert_eq!(fox(&["hil", "run"]), None);
        assert_eq!(
            fox(&["hil", "run", "--foxglove"]).as_deref(),
            Some("127.0.0.1:8765")
        );
        assert_eq!(
            fox(&["hil", "run", "--foxglove", "0.0.0.0:9000"]).as_deref(),
            Some("0.0.0.0:9000")
        );
    }
}
