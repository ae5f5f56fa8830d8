//! `replay RUN.mcap`: re-runs a stage on a recording's inputs and compares its outputs with the
//! recorded ones; exit 0 when identical, 1 when they differ, 2 when the replay could not run
//! (damaged file, missing input, bad machine file). The work is the library's.

use anyhow::{bail, Context, Result};
use clap::{Parser, ValueEnum};
use machine_model::config::MachineConfig;
use replay::recording::stream;
use replay::safety::SafetyReplay;
use safety_core::CoreConfig;
use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Parser, Debug)]
#[command(
    name = "replay",
    version,
    about = "Re-runs a stage on a recording's inputs and compares its outputs with the recorded ones"
)]
struct Cli {
    /// The recording (`run.mcap` of a `hil run` folder, or the recorder's `--out`).
    recording: PathBuf,
    /// The stage to re-run.
    #[arg(long, value_enum, default_value_t = Stage::Safety)]
    stage: Stage,
    /// The machine file to replay with (default: the one attached to the recording, else the
    /// built-in thesis machine). Change one value to see which output it changes.
    #[arg(long)]
    config: Option<PathBuf>,
    /// `max`: as fast as it goes; `1`: at the recording's pace.
    #[arg(long, default_value = "max", value_parser = parse_speed)]
    speed: Speed,
    /// Compare only the first S seconds of the stage's output.
    #[arg(long, value_name = "S", value_parser = parse_until)]
    until: Option<f64>,
    /// Also write the report (JSON) here.
    #[arg(long)]
    report: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Stage {
    /// safety-core: bit-identical statuses and brake frames.
    Safety,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Speed {
    Max,
    RealTime,
}

fn parse_speed(s: &str) -> Result<Speed, String> {
    match s {
        "max" => Ok(Speed::Max),
        "1" => Ok(Speed::RealTime),
        _ => Err(format!("{s:?}: give `1` (the recording's pace) or `max`")),
    }
}

fn parse_until(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{s:?}: give a number of seconds, 0 or more")),
    }
}

fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(true) => std::process::ExitCode::SUCCESS,
        Ok(false) => std::process::ExitCode::from(1),
        Err(e) => {
            eprintln!("replay: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<bool> {
    let Stage::Safety = cli.stage;
    let file = std::fs::File::open(&cli.recording)
        .with_context(|| format!("opening {}", cli.recording.display()))?;
    // SAFETY: the map is read only; a recording is not written once closed (the recorder
    // creates a new file per run and never reopens one). A file truncated by another process
    // while mapped would fault, which no reader can prevent.
    #[allow(unsafe_code)]
    let src = unsafe { memmap2::Mmap::map(&file) }
        .with_context(|| format!("mapping {}", cli.recording.display()))?;
    // the machine file: given, else attached, else the built-in one
    let mut attached: Option<Vec<u8>> = None;
    if cli.config.is_none() {
        let _ = stream(
            &src,
            |name, bytes| {
                if name == "machine.toml" && attached.is_none() {
                    attached = Some(bytes.to_vec());
                }
            },
            |_| ControlFlow::Break(()),
        );
    }
    let (machine, origin) = match (&cli.config, attached) {
        (Some(p), _) => (MachineConfig::load(p)?, p.display().to_string()),
        (None, Some(b)) => {
            let text = String::from_utf8(b).context("the attached machine.toml is not UTF-8")?;
            let origin = format!("{} (attached machine.toml)", cli.recording.display());
            (MachineConfig::from_toml(&text, &origin)?, origin)
        }
        (None, None) => (
            MachineConfig::thesis_default()?,
            "the built-in thesis machine (none attached)".to_string(),
        ),
    };
    eprintln!(
        "replay: safety stage of {} with {origin}",
        cli.recording.display()
    );
    let mut replay = SafetyReplay::new(machine, CoreConfig::from_machine(&machine), cli.until);
    let total = src.len().max(1);
    let show_progress = std::io::stderr().is_terminal();
    let mut last_shown = Instant::now();
    let mut paced: Option<(Instant, u64)> = None;
    let mut pace = |tov_ns: u64| {
        if cli.speed == Speed::RealTime {
            let (t0, tov0) = *paced.get_or_insert((Instant::now(), tov_ns));
            let due = t0 + Duration::from_nanos(tov_ns.saturating_sub(tov0));
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
    };
    let mut failed = None;
    let end = stream(
        &src,
        |_, _| {},
        |m| {
            if show_progress && last_shown.elapsed() > Duration::from_millis(500) {
                last_shown = Instant::now();
                eprint!(
                    "\rreplay: {:3} % of {} MB",
                    m.chunk_offset as usize * 100 / total,
                    total >> 20
                );
            }
            match replay.feed(m, &mut pace) {
                Ok(()) => ControlFlow::Continue(()),
                Err(e) => {
                    failed = Some(e);
                    ControlFlow::Break(())
                }
            }
        },
    );
    if show_progress {
        eprintln!();
    }
    if let Some(e) = failed {
        bail!(e);
    }
    let end = end?;
    let report = replay.finish(&mut pace)?;
    let json = serde_json::to_string_pretty(&report)?;
    println!("{json}");
    if let Some(p) = &cli.report {
        std::fs::write(p, &json).with_context(|| format!("writing {}", p.display()))?;
    }
    match &report.first_difference {
        Some(d) => eprintln!("replay: DIFFERS: first difference {d}"),
        None if report.identical() => eprintln!(
            "replay: identical: {} safety statuses and {} brake command frames, byte for byte ({} messages read)",
            report.statuses_compared, report.brake_frames_compared, end.messages
        ),
        None => eprintln!("replay: nothing compared: the recording holds no safety status"),
    }
    Ok(report.identical())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
        let c = Cli::try_parse_from(["replay", "r.mcap", "--speed", "1", "--until", "2.5"])
            .expect("parse");
        assert_eq!((c.speed, c.until), (Speed::RealTime, Some(2.5)));
        for bad in [["--speed", "2"], ["--until", "nan"], ["--until", "-1"]] {
            assert!(
                Cli::try_parse_from(["replay", "r.mcap", bad[0], bad[1]]).is_err(),
                "{bad:?}"
            );
        }
    }
}
