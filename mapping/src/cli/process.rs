//! `mapping run`: the mapping process. Wires iceoryx2, the CAN bus, the clock and the machine
//! file to the library's dig tracker and live 5D map; publishes a map report after each dig.

use super::map5d::read_classifier;
use anyhow::{Context, Result};
use core::time::Duration;
use ipc_schema::clock::monotonic_ns;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::ProcessKind;
use ipc_schema::transport::{self, Ipc, ProcessHeartbeat, Topic, TopicSubscriber};
use mapping::dig::DigReport;
use mapping::grid::ElevationGrid;
use mapping::pass::{dig_area, fill_report, CloudOutcome, FrameOutcome, MappingPass};
use mapping::InputCounts;
use std::path::{Path, PathBuf};

/// `mapping run`.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// Namespace, CAN bus (the machine state gives the dig cycles from the bucket trajectory),
    /// machine file, log filter.
    #[command(flatten)]
    pub process: process_args::ProcessArgs,
    /// Elevation grid cell, m.
    #[arg(long, default_value_t = 0.05)]
    pub cell: f32,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long, value_parser = process_args::parse_positive_seconds)]
    pub duration_s: Option<f64>,
    /// Folder for the 5D map (`map5d.ply`, `map5d.csv`, rewritten after each dig) and
    /// `digs.jsonl` (one line per dig: volume and digging contact). None: not written.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Labelled training rows for the 5D map's material classes (see `map5d --train`).
    #[arg(long)]
    pub train: Option<PathBuf>,
    /// Ground level for the digging depth, m (machine frame).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub ground_level: f32,
    /// The job's planned volume, m³: with it, tables 6.1/6.2 (accumulated ground and bucket
    /// volumes, progress rates) are rewritten to `progress.json` in --out-dir after each dig.
    #[arg(long, value_parser = positive_m3)]
    pub planned_m3: Option<f64>,
}

fn positive_m3(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v < 1e6 => Ok(v),
        Ok(v) => Err(format!(
            "{v} m³: the planned volume must be a finite number in (0, 1e6)"
        )),
        Err(e) => Err(format!("`{s}`: {e}")),
    }
}

/// Tables 6.1/6.2 over the digs so far (mapping::progress, the mean ground-bucket difference
/// as the offset, as table 6.1's last column gives it); an error entry when a dig has no
/// bucket volume, since the tables need both.
fn progress_json(reports: &[DigReport], planned_m3: f64) -> serde_json::Value {
    use mapping::progress::{progress, DigVolumes, Offset};
    let mut volumes = Vec::with_capacity(reports.len());
    for d in reports {
        match d.bucket {
            Some(b) => volumes.push(DigVolumes {
                ground_m3: d.volume.volume_m3,
                bucket_m3: b.volume_m3,
            }),
            None => {
                return serde_json::json!({
                    "error": format!("dig {} has no bucket volume ({:?}); the tables need both volumes of every dig", d.index, d.bucket_attempts),
                })
            }
        }
    }
    match progress(&volumes, planned_m3, Offset::MeanDifference) {
        Ok(p) => serde_json::json!({ "per_dig": volumes, "progress": p }),
        Err(e) => serde_json::json!({ "error": e.to_string() }),
    }
}

/// CAN frames one pass takes at most (the ECU sends five per 10 ms cycle).
const MAX_FRAMES_PER_PASS: usize = 256;
/// Stereo clouds one pass takes at most: what its journal holds.
const STEREO_TAKES_PER_PASS: usize = ipc_schema::msg::STEREO_TAKES_PER_PASS;

/// Takes the topic's samples (at most 64), each judged fresh at the clock read just after it
/// is taken (with one time for the whole drain, samples published meanwhile would look
/// stamped in the future and be refused as STALE: the HIL saw clouds refused 45-244 ms "in
/// the future").
fn drain<M: Topic>(
    sub: &TopicSubscriber<M>,
    clock: fn() -> u64,
    ok: &mut u64,
    rejected: &mut u64,
    mut f: impl FnMut(&M),
) {
    // The queue holds at most a few samples (Topic::QOS); bound the loop anyway.
    for _ in 0..64 {
        match sub.receive_then_read(clock) {
            Ok(Some(d)) => match d.accepted() {
                Ok(m) => {
                    *ok += 1;
                    f(m);
                }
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

/// Writes `bytes` to `path` through a temporary file and a rename, so that a reader never
/// sees half a map.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))
}

/// After a dig: the 5D map over the current ground as PLY and CSV, and the dig's line in
/// `digs.jsonl`.
fn export_dig(
    dir: &Path,
    live: &mapping::map5d::LiveMap5d,
    grid: &ElevationGrid,
    d: &DigReport,
    cumulative_m3: f64,
    filled: &[mapping::dig::FilledCell],
) -> Result<()> {
    let map = live.map(grid, None);
    let classes = live.classes();
    let mut ply = Vec::new();
    mapping::map5d::write_ply(&mut ply, &map, classes)?;
    write_atomic(&dir.join("map5d.ply"), &ply)?;
    let mut csv = Vec::new();
    mapping::map5d::write_csv(&mut csv, &map, classes)?;
    write_atomic(&dir.join("map5d.csv"), &csv)?;
    // the contact of this dig: the last one that ended by the dig's end
    let contact = live
        .contacts
        .iter()
        .rev()
        .find(|c| c.t_ns >= d.start_ns && c.t_ns <= d.end_ns);
    let line = serde_json::json!({
        "dig": d.index,
        "start_ns": d.start_ns,
        "end_ns": d.end_ns,
        "volume_m3": d.volume.volume_m3,
        "cut_m3": d.volume.cut_m3,
        "fill_m3": d.volume.fill_m3,
        "coverage": d.volume.coverage,
        "cumulative_m3": cumulative_m3,
        "lowest_tip_m": d.lowest_tip_m,
        "filled_hidden": d.filled_hidden,
        "filled_lowered": d.filled_lowered,
        "filled": filled,
        "bucket": d.bucket,
        "bucket_attempts": d.bucket_attempts,
        "contact": contact,
        "intensity_cells": live.intensity.observed(),
        "map_cells": map.iter().filter(|c| c.height_m.is_finite()).count(),
    });
    use std::io::Write;
    let path = dir.join("digs.jsonl");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    writeln!(f, "{line}").with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

pub fn run(a: RunArgs) -> Result<()> {
    let RunArgs {
        process,
        cell,
        duration_s,
        out_dir,
        train,
        ground_level,
        planned_m3,
    } = a;
    let machine = process.load_machine("mapping")?;
    let (namespace, can) = (&process.namespace, &process.can);
    let classifier = train.as_deref().map(read_classifier).transpose()?;
    if let Some(d) = &out_dir {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let ipc = Ipc::open("mapping", namespace)?;
    let _log_lines = process.forward_logs("mapping", ProcessKind::Mapping, SourceId::Mapping);
    let lidar = transport::lidar_cloud(&ipc)?.subscriber()?;
    let stereo = transport::stereo_cloud(&ipc)?.subscriber()?;
    let mut report = transport::map_report(&ipc)?.publisher(SourceId::Mapping)?;
    let mut journal = transport::mapping_inputs(&ipc)?.publisher(SourceId::Mapping)?;
    let mut hb = ProcessHeartbeat::open(&ipc, ProcessKind::Mapping, SourceId::Mapping)?;
    let mut bus = ipc_schema::bus::open(&ipc_schema::bus::BusChoice::parse(can), namespace)?;
    let mut pass = MappingPass::new(&machine, cell)?;
    let mut live =
        mapping::map5d::LiveMap5d::new(&machine, dig_area(cell)?, ground_level, classifier)?;
    log::info!(
        "mapping: elevation grid {:?}, machine state from {}",
        pass.tracker.current().spec(),
        bus.describe()
    );
    let stop_at = duration_s.map(|s| process_args::deadline_ns(monotonic_ns(), s));
    let mut counts = InputCounts::default();
    let mut reports: Vec<DigReport> = Vec::new();
    let end = transport::run_periodic(&ipc, &mut hb, Duration::from_millis(20), stop_at, |now| {
        pass.begin(now);
        // machine state first: the dig phase decides whether a cloud is merged
        for _ in 0..MAX_FRAMES_PER_PASS {
            let f = match bus.receive(Duration::ZERO) {
                Ok(Some(f)) => f,
                Ok(None) => break,
                Err(e) => {
                    log::warn!("CAN: {e}");
                    pass.on_can_receive_error();
                    break;
                }
            };
            match pass.on_can_frame(&f) {
                FrameOutcome::Pending => {}
                FrameOutcome::Refused(e) => log::warn!("machine state: {e}"),
                FrameOutcome::State(m, used) => {
                    if let Err(e) = used {
                        log::warn!("machine state not usable for the bucket trajectory: {e}");
                    }
                    match live.on_machine_state(&m) {
                        Ok(Some(c)) => log::info!(
                            "digging contact at ({:.2}, {:.2}, {:.2}) m: head force {:.0} N, net force {:.0} N, depth {:.3} m",
                            c.position_m[0], c.position_m[1], c.position_m[2], c.head_force_n, c.net_force_n, c.depth_m
                        ),
                        Ok(None) => {}
                        Err(e) => log::warn!("machine state not usable for the force index: {e}"),
                    }
                }
            }
        }
        drain(
            &lidar,
            monotonic_ns,
            &mut counts.lidar_ok,
            &mut counts.rejected,
            |m| {
                let pts = m
                    .valid_points()
                    .iter()
                    .map(|p| [p.x_m, p.y_m, p.z_m, f32::from(p.intensity)]);
                let sensor_frame = m.frame != ipc_schema::msg::CoordFrame::Machine as u8;
                live.on_lidar(pts, sensor_frame, pass.tracker.current());
            },
        );
        let mut done: Vec<DigReport> = Vec::new();
        // stereo clouds, each judged at the clock read after its take; after a dig (its
        // volumes took long) the pass ends, so that the machine states queued meanwhile are
        // read before the next cloud
        for _ in 0..STEREO_TAKES_PER_PASS {
            let (taken, read_ns) = match stereo.take_then_read(monotonic_ns) {
                Ok(Some(t)) => t,
                Ok(None) => break,
                Err(e) => {
                    log::error!("{e}");
                    pass.on_stereo_receive_error();
                    break;
                }
            };
            match pass.on_stereo(taken.payload(), read_ns) {
                CloudOutcome::Rejected(e) => {
                    counts.rejected += 1;
                    log::warn!("{}: {e}", ipc_schema::msg::StereoCloud::NAME);
                }
                CloudOutcome::Merged => counts.stereo_ok += 1,
                CloudOutcome::Dig(r) => {
                    counts.stereo_ok += 1;
                    match r {
                        Ok(d) => done.push(d),
                        Err(e) => log::warn!("dig volume not computed: {e}"),
                    }
                    break;
                }
            }
        }
        if let Some(j) = pass.end() {
            let j = *j;
            if let Err(e) = journal.publish(now, monotonic_ns(), |m| *m = j) {
                log::error!("mapping's input journal not published (a replay of this run cannot be exact): {e}");
            }
        }
        let tracker = &pass.tracker;
        for d in done {
            log::info!(
                "dig {}: excavated {:.4} m³ (cut {:.4}, fill {:.4}, coverage {:.2}, ±{:.4}), cumulative {:.4} m³",
                d.index, d.volume.volume_m3, d.volume.cut_m3, d.volume.fill_m3, d.volume.coverage,
                d.volume.uncertainty_m3, tracker.cumulative_m3
            );
            log::info!(
                "dig {}: {} cells hidden from the camera and {} seen above the bucket's path took their height from the path (5.2)",
                d.index, d.filled_hidden, d.filled_lowered
            );
            match d.bucket {
                Some(b) => log::info!(
                    "dig {}: bucket held {:.4} m³ ({} points from {} clouds, coverage {:.2}, {})",
                    d.index, b.volume_m3, b.points, b.clouds, b.coverage,
                    if b.registered { "registered onto the model" } else { "at the kinematics' pose: the scan did not constrain a registration" }
                ),
                None => log::info!(
                    "dig {}: no scan of the lifted bucket measured ({:?}: the bucket is scanned while lifted at the dig's bearing and still, from clouds with enough points around it)",
                    d.index, d.bucket_attempts
                ),
            }
            let cumulative = tracker.cumulative_m3;
            let grid = tracker.current();
            if let Err(e) = report.publish(now, monotonic_ns(), |r| {
                fill_report(r, &d, cumulative, grid)
            }) {
                log::error!("map report not published: {e}");
            }
            if let Some(dir) = &out_dir {
                match export_dig(dir, &live, grid, &d, cumulative, &tracker.filled) {
                    Ok(()) => {
                        log::info!("5D map after dig {} written to {}", d.index, dir.display())
                    }
                    Err(e) => log::error!("5D map after dig {} not written: {e:#}", d.index),
                }
            }
            reports.push(d);
            if let (Some(dir), Some(planned)) = (&out_dir, planned_m3) {
                let j = progress_json(&reports, planned);
                if let Err(e) = serde_json::to_vec_pretty(&j)
                    .map_err(anyhow::Error::from)
                    .and_then(|b| write_atomic(&dir.join("progress.json"), &b))
                {
                    log::error!("progress.json not written: {e:#}");
                }
            }
        }
    });
    log::info!(
        "stopping ({end:?}); received {counts:?}; {} digs; {} stereo points dropped as the machine's own; {} stereo clouds not merged (no machine state within {} ms of their time)",
        reports.len(),
        pass.tracker.machine_points_dropped,
        pass.tracker.clouds_unposed,
        mapping::dig::ENVELOPE_MAX_GAP_NS / 1_000_000
    );
    Ok(())
}
