//! `replay RUN.mcap`: re-runs a stage on a recording's inputs and compares its outputs with the
//! recorded ones; exit 0 when identical, 1 when they differ, 2 when the replay could not run
//! (damaged file, missing input, bad machine file). The work is the library's.

use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};
use machine_model::config::MachineConfig;
use replay::mapping::MappingReplay;
use replay::perception::PerceptionReplay;
use replay::recording::{stream, Recorded};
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
    /// Mapping's `--cell` in the recorded run, m.
    #[arg(long, default_value_t = 0.05, value_parser = parse_cell)]
    cell: f32,
    /// Perception's `--emit` in the recorded run (`hil run --revolution`: `revolution`).
    #[arg(long, default_value = "packet", value_parser = perception::stream::Emit::parse)]
    emit: perception::stream::Emit,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Stage {
    /// safety-core: bit-identical statuses and brake frames.
    Safety,
    /// perception: its detection lists and clouds from its journaled datagrams, compared
    /// byte for byte, differences counted.
    Perception,
    /// mapping: its map reports from its journaled CAN frames and stereo clouds, compared byte
    /// for byte, the largest volume and elevation differences given.
    Mapping,
}

/// The stage being replayed.
enum Replayer {
    Safety(Box<SafetyReplay>),
    Perception(Box<PerceptionReplay>),
    Mapping(Box<MappingReplay>),
}

impl Replayer {
    fn feed(&mut self, m: Recorded<'_>, pace: &mut dyn FnMut(u64)) -> Result<()> {
        match self {
            Self::Safety(r) => r.feed(m, pace)?,
            Self::Perception(r) => r.feed(m, pace)?,
            Self::Mapping(r) => r.feed(m, pace)?,
        }
        Ok(())
    }

    /// The report as JSON, whether it is identical, and the line that says so.
    fn finish(self, pace: &mut dyn FnMut(u64), messages: u64) -> Result<(String, bool, String)> {
        Ok(match self {
            Self::Safety(r) => {
                let report = r.finish(pace)?;
                let line = match &report.first_difference {
                    Some(d) => format!("DIFFERS: first difference {d}"),
                    None if report.identical() => format!(
                        "identical: {} safety statuses and {} brake command frames, byte for byte ({messages} messages read)",
                        report.statuses_compared, report.brake_frames_compared
                    ),
                    None => "nothing compared: the recording holds no safety status".into(),
                };
                (
                    serde_json::to_string_pretty(&report)?,
                    report.identical(),
                    line,
                )
            }
            Self::Perception(r) => {
                let report = r.finish()?;
                let (l, c) = (report.detections, report.lidar_cloud);
                let line = match &report.first_difference {
                    Some(d) => format!(
                        "DIFFERS: {} of {} detection lists and {} of {} clouds differ, {} + {} unmatched; first difference {d}",
                        l.compared - l.identical, l.compared, c.compared - c.identical, c.compared,
                        l.recorded_only + l.replayed_only, c.recorded_only + c.replayed_only
                    ),
                    None if report.identical() => format!(
                        "identical: {} detection lists and {} clouds from {} datagrams, byte for byte ({messages} messages read)",
                        l.compared, c.compared, report.packets_replayed
                    ),
                    None => "nothing compared: the recording holds no detection list".into(),
                };
                (
                    serde_json::to_string_pretty(&report)?,
                    report.identical(),
                    line,
                )
            }
            Self::Mapping(r) => {
                let report = r.finish(pace)?;
                let line = match &report.first_difference {
                    Some(d) => format!(
                        "DIFFERS: {} of {} map reports differ, {} unmatched (largest volume difference {:.5} m³, elevation {:.4} m); first difference {d}",
                        report.reports_compared - report.reports_identical, report.reports_compared,
                        report.recorded_only + report.replayed_only,
                        report.largest_volume_difference_m3, report.largest_elevation_difference_m
                    ),
                    None if report.identical() => format!(
                        "identical: {} map reports from {} passes, byte for byte ({messages} messages read)",
                        report.reports_compared, report.passes_replayed
                    ),
                    None => "nothing compared: the recording holds no pass of mapping".into(),
                };
                (
                    serde_json::to_string_pretty(&report)?,
                    report.identical(),
                    line,
                )
            }
        })
    }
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

fn parse_cell(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1.0 => Ok(v),
        _ => Err(format!("{s:?}: give the grid cell in metres, in (0, 1]")),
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
    let mut replay = match cli.stage {
        Stage::Safety => Replayer::Safety(Box::new(SafetyReplay::new(
            machine,
            CoreConfig::from_machine(&machine),
            cli.until,
        ))),
        Stage::Perception => Replayer::Perception(Box::new(PerceptionReplay::new(
            machine, cli.emit, cli.until,
        ))),
        Stage::Mapping => {
            Replayer::Mapping(Box::new(MappingReplay::new(machine, cli.cell, cli.until)))
        }
    };
    eprintln!(
        "replay: {:?} stage of {} with {origin}",
        cli.stage,
        cli.recording.display()
    );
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
        return Err(e);
    }
    let end = end?;
    let (json, identical, line) = replay.finish(&mut pace, end.messages)?;
    println!("{json}");
    if let Some(p) = &cli.report {
        std::fs::write(p, &json).with_context(|| format!("writing {}", p.display()))?;
    }
    eprintln!("replay: {line}");
    Ok(identical)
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
        for bad in [
            ["--speed", "2"],
            ["--until", "nan"],
            ["--until", "-1"],
            ["--cell", "0"],
            ["--cell", "nan"],
            ["--emit", "400"],
        ] {
            assert!(
                Cli::try_parse_from(["replay", "r.mcap", bad[0], bad[1]]).is_err(),
                "{bad:?}"
            );
        }
    }
}
