//! safety-core binary: command line, configuration, memory locking and scheduling; the
//! process loop itself is `safety_core::shell` (tested directly).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use ipc_schema::bus::BusChoice;
use ipc_schema::clock::monotonic_ns;
use ipc_schema::transport::Ipc;
use machine_model::kinematics::Kinematics;
use process_args::{MachineArgs, ProcessArgs};
use safety_core::shell::Shell;
use safety_core::CoreConfig;
use std::path::PathBuf;

mod pool_alloc;

/// The process's allocator: the system heap during start-up, a static fixed-block pool for
/// small allocations after (`pool_alloc`), so that a cycle never reaches the system heap.
#[global_allocator]
static ALLOC: pool_alloc::PoolAlloc = pool_alloc::PoolAlloc::new();

#[derive(Parser, Debug)]
#[command(
    name = "safety-core",
    version,
    about = "Deterministic predictive safety for the excavator"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run the safety process.
    Run {
        /// Namespace, CAN bus, machine file, log filter.
        #[command(flatten)]
        process: ProcessArgs,
        /// Stop after this many seconds (default: until SIGINT/SIGTERM).
        #[arg(long, value_parser = process_args::parse_positive_seconds)]
        duration_s: Option<f64>,
    },
    /// Run the tracker and safety indices offline on recorded inputs (deterministic).
    Track {
        /// Detections CSV: t_s,x_m,y_m,z_m,l_m,w_m,h_m.
        #[arg(long)]
        detections: PathBuf,
        /// Machine CSV: t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad,swing_rate_rad_s.
        #[arg(long)]
        machine: PathBuf,
        /// Output CSV.
        #[arg(long)]
        out: PathBuf,
        /// The machine file: `--config`.
        #[command(flatten)]
        config: MachineArgs,
        /// Report a refused row on stderr, count it and go on (default: the first refused row
        /// ends the run with its file, line and reason).
        #[arg(long)]
        keep_going: bool,
    },
}

fn main() -> Result<()> {
    let (process, duration_s) = match Cli::parse().cmd {
        Cmd::Run {
            process,
            duration_s,
        } => (process, duration_s),
        Cmd::Track {
            detections,
            machine,
            out,
            config,
            keep_going,
        } => {
            process_args::init_logging(None);
            let cfg = config.load("safety-core track")?;
            let kin = Kinematics::new(&cfg).context("machine geometry")?;
            let read = |p: &PathBuf| {
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))
            };
            let (dn, mn) = (
                detections.display().to_string(),
                machine.display().to_string(),
            );
            let run = safety_core::offline::track(
                safety_core::offline::Inputs {
                    detections_csv: &read(&detections)?,
                    detections_name: &dn,
                    machine_csv: &read(&machine)?,
                    machine_name: &mn,
                },
                kin,
                CoreConfig::from_machine(&cfg),
                keep_going,
            )?;
            for r in &run.refused {
                eprintln!("{r}");
            }
            if !run.refused.is_empty() {
                eprintln!(
                    "{} rows refused and skipped (--keep-going)",
                    run.refused.len()
                );
            }
            std::fs::write(&out, run.csv).with_context(|| format!("writing {}", out.display()))?;
            return Ok(());
        }
    };
    process.init_logging();
    let machine = process.load_machine("safety-core")?;
    let ipc = Ipc::open("safety-core", &process.namespace)?;
    let _log_lines = process.forward_logs(
        "safety-core",
        ipc_schema::msg::ProcessKind::SafetyCore,
        ipc_schema::e2e::SourceId::SafetyCore,
    );
    let (mut shell, detections) = Shell::open(
        &ipc,
        &BusChoice::parse(&process.can),
        machine,
        CoreConfig::from_machine(&machine),
        monotonic_ns,
    )
    .context("starting safety-core")?;
    let rt = safety_core::shell::realtime::lock_memory_and_raise_priority();
    let stop_at = duration_s.map(|s| process_args::deadline_ns(monotonic_ns(), s));
    // the safety thread's page faults once start-up is over, and at exit (read outside cycles)
    let faults_at_ready = std::cell::Cell::new(None);
    let result = shell.run(&detections, stop_at, &|| {
        faults_at_ready.set(safety_core::shell::realtime::thread_page_faults());
        ALLOC.activate();
    });
    ALLOC.deactivate();
    if let (Some((min0, maj0)), Some((min1, maj1))) = (
        faults_at_ready.get(),
        safety_core::shell::realtime::thread_page_faults(),
    ) {
        log::info!(
            "page faults on the safety thread after start-up: {} minor, {} major over {} cycles (memory locked: {}, SCHED_FIFO: {})",
            min1.saturating_sub(min0),
            maj1.saturating_sub(maj0),
            shell.cycles(),
            rt.memory_locked,
            rt.fifo
        );
    }
    log::info!(
        "stopping ({result:?}); after start-up {} allocations came from the static pool (peak {} of {} blocks), {} from the system heap (log lines, late subscribers)",
        ALLOC.served(),
        ALLOC.peak_blocks(),
        pool_alloc::BLOCKS,
        ALLOC.system_allocations_while_active()
    );
    result?;
    Ok(())
}
