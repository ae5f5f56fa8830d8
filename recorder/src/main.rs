//! The `recorder` process: records every iceoryx2 topic and the CAN bus of a namespace to an
//! MCAP file until SIGINT/SIGTERM or `--duration`, then writes the summary and prints (and
//! with `--report`, writes) what it recorded and what it missed. The work is the library's.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use ipc_schema::clock::monotonic_ns;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::{ProcessKind, ProcessState};
use ipc_schema::transport::{Ipc, ProcessHeartbeat};
use recorder::sink::{McapSink, SinkOptions};
use recorder::taps::{open_topic_taps, CanTap, TransformTap};
use recorder::{unused_path, Recorder, QUEUE_CAPACITY_BYTES};
use std::path::PathBuf;
use std::time::Duration;

/// How often the taps are drained (subscriber queues hold tens of ms of the busiest topic).
const POLL_PERIOD: Duration = Duration::from_millis(2);
/// How often the recorder's heartbeat goes out, ns (a poll every 2 ms needs no 500 Hz beat).
const HEARTBEAT_PERIOD_NS: u64 = 50_000_000;

#[derive(Parser, Debug)]
#[command(
    name = "recorder",
    version,
    about = "Records the stack's topics and CAN bus to MCAP",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    /// Rewrite a cut-off recording (power loss, a killed recorder) with a summary: its whole
    /// chunks and attachments go to `--recovered` (default `RUN.recovered.mcap`); prints JSON
    /// with the messages kept and the byte offset where the readable part ends.
    #[arg(long, value_name = "RUN.mcap")]
    recover: Option<PathBuf>,
    /// Where `--recover` writes.
    #[arg(long, requires = "recover")]
    recovered: Option<PathBuf>,
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Record until SIGINT/SIGTERM (or `--duration`).
    Run(RunArgs),
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    #[command(flatten)]
    process: process_args::ProcessArgs,
    /// The MCAP file; if it exists, `NAME.1.mcap`, `NAME.2.mcap`, … (never overwritten).
    #[arg(long, default_value = "run.mcap")]
    out: PathBuf,
    /// Also write the end-of-recording report (JSON) here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Stop after this many seconds.
    #[arg(long, value_parser = process_args::parse_positive_seconds)]
    duration: Option<f64>,
    /// Also serve the Foxglove channels live over the Foxglove WebSocket protocol on HOST:PORT
    /// (open it in the Foxglove app: "Open connection", ws://HOST:PORT).
    #[arg(long, value_name = "HOST:PORT")]
    foxglove: Option<String>,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    if let Some(src) = cli.recover {
        process_args::init_logging(None);
        return recover_file(&src, cli.recovered);
    }
    match cli.cmd {
        Some(Cmd::Run(a)) => record(a),
        None => anyhow::bail!(
            "nothing to do: give `recorder run …` or `recorder --recover RUN.mcap` (see --help)"
        ),
    }
}

fn recover_file(src: &std::path::Path, out: Option<PathBuf>) -> Result<()> {
    let out = out.unwrap_or_else(|| src.with_extension("recovered.mcap"));
    let bytes = std::fs::read(src).with_context(|| format!("reading {}", src.display()))?;
    let file = std::fs::File::create_new(&out)
        .with_context(|| format!("creating {} (it must not exist yet)", out.display()))?;
    let found = recorder::recover::recover(&bytes, std::io::BufWriter::new(file))
        .with_context(|| format!("recovering {}", src.display()));
    let found = match found {
        Ok(f) => f,
        Err(e) => {
            let _ = std::fs::remove_file(&out);
            return Err(e);
        }
    };
    log::info!(
        "{}: {} messages in {} chunks kept in {}; readable up to byte {} ({})",
        src.display(),
        found.messages,
        found.chunks,
        out.display(),
        found.readable_bytes,
        found.ended
    );
    println!("{}", serde_json::to_string(&found)?);
    Ok(())
}

fn record(a: RunArgs) -> Result<()> {
    a.process.init_logging();
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the folder {} for the recording", dir.display()))?;
    }
    let out = unused_path(&a.out);
    let file = std::fs::File::create_new(&out).with_context(|| {
        format!(
            "creating {} (is its folder there and writable?)",
            out.display()
        )
    })?;
    let mut sink = McapSink::create(
        std::io::BufWriter::with_capacity(1 << 20, file),
        SinkOptions::default(),
    )?;
    if let Some(cfg) = &a.process.machine.config {
        let bytes = std::fs::read(cfg).with_context(|| format!("reading {}", cfg.display()))?;
        sink.attach("machine.toml", "application/toml", monotonic_ns(), &bytes)?;
    }
    let machine = a.process.load_machine("recorder")?;
    let ns = &a.process.namespace;
    let ipc = Ipc::open("recorder", ns)?;
    let _log_lines = a
        .process
        .forward_logs("recorder", ProcessKind::Recorder, SourceId::Recorder);
    let mut taps = open_topic_taps(&ipc, &mut sink)?;
    let bus = ipc_schema::bus::open(&ipc_schema::bus::BusChoice::parse(&a.process.can), ns)?;
    let j1939 = (machine.can.profile == machine_model::bus::CanProfile::J1939)
        .then(|| ipc_schema::j1939::Groups::from_config(&machine.can.j1939));
    taps.push(Box::new(CanTap::open(bus, &mut sink, j1939)?));
    taps.push(Box::new(TransformTap::open(machine.lidar, &mut sink)?));
    let live = match &a.foxglove {
        Some(addr) => {
            let l = recorder::live::LiveView::start(addr, sink.descriptions())?;
            log::info!(
                "serving the Foxglove channels on ws://{}:{} (foxglove.websocket.v1)",
                recorder::live::parse_address(addr)?.0,
                l.port()
            );
            Some(l)
        }
        None => None,
    };
    let mut rec = Recorder::start(sink, taps, QUEUE_CAPACITY_BYTES, live)?;
    let mut hb = ProcessHeartbeat::open(&ipc, ProcessKind::Recorder, SourceId::Recorder)?;
    log::info!(
        "recording namespace {ns:?} and CAN {:?} to {}",
        a.process.can,
        out.display()
    );
    let stop_at = a
        .duration
        .map(|s| process_args::deadline_ns(monotonic_ns(), s));
    let mut clock = monotonic_ns;
    let mut failure = None;
    let mut last_beat_ns = 0;
    // subscribed to every topic and the bus: the supervisor may start the others
    if let Err(e) = process_args::notify_ready(&format!("recording to {}", out.display())) {
        log::warn!("could not tell the supervisor that the recorder is ready: {e}");
    }
    // until a signal (the node's wait fails), the duration or a failed write
    while ipc.node().wait(POLL_PERIOD).is_ok() {
        let start = monotonic_ns();
        if let Err(e) = rec.poll(&mut clock) {
            failure = Some(e);
            break;
        }
        let end = monotonic_ns();
        hb.cycle_done(end.saturating_sub(start));
        if end.saturating_sub(last_beat_ns) >= HEARTBEAT_PERIOD_NS {
            last_beat_ns = end;
            if let Err(e) = hb.beat(end, ProcessState::Running) {
                log::warn!("{e}");
            }
        }
        if stop_at.is_some_and(|t| end >= t) {
            break;
        }
    }
    let _ = hb.beat(monotonic_ns(), ProcessState::Stopping);
    let report = rec.finish(&mut clock, 100)?;
    if let Some(p) = &a.report {
        let json = serde_json::to_string_pretty(&report)?;
        std::fs::write(p, json).with_context(|| format!("writing {}", p.display()))?;
    }
    let per_topic: Vec<String> = report
        .written
        .iter()
        .map(|(t, n)| format!("{t} {n}"))
        .collect();
    println!(
        "recorded to {}: {}; {} published and not recorded",
        out.display(),
        per_topic.join(", "),
        report.lost()
    );
    match failure {
        Some(e) => Err(anyhow::Error::new(e).context(format!("recording to {}", out.display()))),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// clap's own consistency checks of the command line (they run only in debug builds, so a
    /// release build would not say so).
    #[test]
    fn the_command_line_is_consistent_and_parses_both_forms() {
        Cli::command().debug_assert();
        let c = Cli::try_parse_from(["recorder", "--recover", "a.mcap"]).expect("recover");
        assert_eq!(c.recover, Some(PathBuf::from("a.mcap")));
        let c = Cli::try_parse_from(["recorder", "run", "--out", "x.mcap"]).expect("run");
        assert!(matches!(c.cmd, Some(Cmd::Run(a)) if a.out == std::path::Path::new("x.mcap")));
        assert!(Cli::try_parse_from(["recorder", "--recover", "a.mcap", "run"]).is_err());
    }
}
