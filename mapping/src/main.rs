//! mapping process shell and command line: wires iceoryx2, CAN, clock and config to the
//! library (`mapping::dig`, `mapping::volume`).
use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use core::time::Duration;
use ipc_schema::clock::monotonic_ns;
use ipc_schema::config::MachineConfig;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::{MapReport, ProcessKind, MAP_GRID_SIDE};
use ipc_schema::transport::{self, Ipc, ProcessHeartbeat, Topic, TopicSubscriber};
use mapping::dig::{DigConfig, DigReport, DigTracker};
use mapping::grid::{ElevationGrid, GridSpec};
use mapping::volume::{volume, EmptyCells, VolumeOptions};
use mapping::InputCounts;
use std::path::{Path, PathBuf};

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

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Empty {
    /// Leave cells one scan did not see out of the sum.
    Leave,
    /// Interpolate them from the same scan's neighbours when surrounded.
    Interpolate,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum RegMethod {
    /// Point-to-point ICP.
    Icp,
    /// Point-to-plane ICP.
    P2plane,
    /// Point-to-distribution NDT (multi-resolution).
    Ndt,
    /// Rigid coherent point drift.
    Cpd,
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
enum VolReg {
    /// The scans share a frame.
    None,
    /// Point-distribution NDT.
    Ndt,
    /// Point-to-point ICP.
    Icp,
    /// Point-to-plane ICP.
    P2plane,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Register SOURCE onto TARGET (PCD): JSON with transform (4×4, row-major, source → target
    /// frame), converged (and the reason when not), iterations, fitness, rmse_m, time_ms.
    Register {
        /// Cloud to move.
        #[arg(long)]
        source: PathBuf,
        /// Reference cloud.
        #[arg(long)]
        target: PathBuf,
        /// Method.
        #[arg(long, value_enum, default_value_t = RegMethod::Icp)]
        method: RegMethod,
        /// Initial guess x,y,z,roll,pitch,yaw (m, rad), e.g. from odometry.
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
        init: Option<Vec<f64>>,
        /// Largest partner distance, m.
        #[arg(long, default_value_t = 0.5)]
        max_correspondence: f64,
    },
    /// Excavation progress from a dig log (CSV: ground_m3,bucket_m3 per dig, or
    /// accumulated_ground_m3,accumulated_bucket_m3): JSON rows as tables 6.1/6.2 (rates as
    /// shares), the ground-bucket line and the offset used.
    Progress {
        /// The dig log.
        #[arg(long)]
        log: PathBuf,
        /// Planned (initial) ground volume of the job, m³.
        #[arg(long)]
        planned: f64,
        /// Ground-bucket offset for the bucket-based rate: `fit` (intercept of the line),
        /// `mean` (mean difference) or a value in m³.
        #[arg(long, default_value = "fit")]
        offset: String,
    },
    /// Soil in the bucket from a scan of the filled bucket (PCD): registered onto the bucket
    /// model, gaps triangulated; JSON volume (volume_m3, coverage, cells) and registration.
    BucketVolume {
        /// Scan of the filled bucket (roughly in the model's frame, or see --init).
        #[arg(long)]
        scan: PathBuf,
        /// Bucket model (STL, m, opening +z); the parametric thesis bucket when omitted.
        #[arg(long)]
        model: Option<PathBuf>,
        /// Initial guess scan → model x,y,z,roll,pitch,yaw (m, rad), e.g. from the kinematics.
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
        init: Option<Vec<f64>>,
        /// Height-field cell, m.
        #[arg(long, default_value_t = 0.01)]
        cell: f64,
    },
    /// Preprocess a cloud (fig. 1.3): tilt removal (eq. 5-1), statistical outlier removal,
    /// voxel down-sampling, in that order; writes PCD, PLY or CSV by extension and prints JSON
    /// counts.
    Preprocess {
        /// Input (PCD or PLY).
        #[arg(long = "in")]
        input: PathBuf,
        /// Output (.pcd, .ply or .csv; intensity is kept unless --outliers or --voxel merge or
        /// drop points).
        #[arg(long)]
        out: PathBuf,
        /// Camera-tilt removal angles ax,ay,az in degrees (eq. 5-1: Rx·Ry·Rz, row vectors).
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
        tilt_deg: Option<Vec<f64>>,
        /// Statistical outlier removal: K neighbours, standard-deviation ratio, e.g. 8,1.0.
        #[arg(long, value_delimiter = ',')]
        outliers: Option<Vec<f64>>,
        /// Voxel size, m.
        #[arg(long)]
        voxel: Option<f32>,
    },
    /// Fill the ground the sensor could not see from the bucket trajectory (thesis 5.2, 6.5):
    /// writes the merged map as PLY (cell centres with height, source, visibility) and prints
    /// JSON (occluded, filled, filled fraction, unseen, in-air cells).
    Occlusion {
        /// Ground scan (PCD or PLY, machine frame) after the digging.
        #[arg(long)]
        ground: PathBuf,
        /// Ground scan before the digging (the reference the bucket is compared with); the
        /// ground scan itself when omitted.
        #[arg(long)]
        reference: Option<PathBuf>,
        /// Machine log (CSV): t_s, swing_rad and boom/arm/bucket_stroke_m or _lvdt_v.
        #[arg(long)]
        machine: PathBuf,
        /// Sensor position x,y,z in the machine frame, m.
        #[arg(
            long,
            value_delimiter = ',',
            allow_negative_numbers = true,
            default_value = "0.3,0,1.0"
        )]
        sensor: Vec<f32>,
        /// Output PLY.
        #[arg(long)]
        out: PathBuf,
        /// Machine configuration (TOML); the built-in thesis machine when omitted.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Cell size, m.
        #[arg(long, default_value_t = 0.05)]
        cell: f32,
    },
    /// The 5D map (5.3, 6.6): ground heights, LiDAR intensity, the bucket force index at each
    /// dig's contact point and the digging depth per cell, classified by a Gaussian naive Bayes
    /// model trained from a labelled CSV; PLY (custom properties) or CSV by extension.
    Map5d {
        /// Ground scan (PCD or PLY), machine frame.
        #[arg(long)]
        ground: PathBuf,
        /// LiDAR cloud with intensity (PCD or PLY), already in the machine frame.
        #[arg(long)]
        lidar: PathBuf,
        /// Machine log (CSV): t_s, swing_rad, strokes (see `occlusion`), bucket_head_pa,
        /// bucket_rod_pa.
        #[arg(long)]
        machine: PathBuf,
        /// Labelled training rows: class plus any of intensity, head_force_n, net_force_n,
        /// depth_m. Without it, no classes.
        #[arg(long)]
        train: Option<PathBuf>,
        /// Output (.ply or .csv).
        #[arg(long)]
        out: PathBuf,
        /// Machine configuration (TOML); the built-in thesis machine when omitted.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Cell size, m.
        #[arg(long, default_value_t = 0.05)]
        cell: f32,
        /// Ground level for the digging depth, m (machine frame).
        #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
        ground_level: f32,
        /// Machine states either side of the contact the force index is averaged over (0: the
        /// contact's sample alone).
        #[arg(long, default_value_t = mapping::map5d::CONTACT_WINDOW)]
        force_window: usize,
        /// Soil image classifier (ONNX, 1×3×224×224 float in, one value per class out); its
        /// class is fused into every cell's. A missing or broken model is reported and the
        /// map is made without it.
        #[arg(long)]
        image_model: Option<PathBuf>,
        /// The image model's class names, in its output order.
        #[arg(long, value_delimiter = ',')]
        image_classes: Vec<String>,
        /// The image of the dig area: raw little-endian float32, NCHW 1×3×224×224.
        #[arg(long)]
        image: Option<PathBuf>,
    },
    /// Write the parametric thesis bucket (0.381 m wide) as a binary STL.
    BucketModel {
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Run the mapping process.
    Run(RunArgs),
    /// Excavated volume between two ground scans (PCD): JSON with volume_m3 (net, positive
    /// when removed), cut_m3, fill_m3, coverage, uncertainty_m3, transform (after → before).
    Volume {
        /// Scan before digging.
        #[arg(long)]
        before: PathBuf,
        /// Scan after digging.
        #[arg(long)]
        after: PathBuf,
        /// Cell size, m.
        #[arg(long, default_value_t = 0.05)]
        cell: f32,
        /// Cells one scan did not see.
        #[arg(long, value_enum, default_value_t = Empty::Interpolate)]
        empty: Empty,
        /// Register AFTER onto BEFORE first (scans from different poses); `none` when both are
        /// in one frame already.
        #[arg(long, value_enum, default_value_t = VolReg::None)]
        register: VolReg,
        /// NDT cube sizes for --register ndt, coarse to fine, m (dig-area scale).
        #[arg(long, value_delimiter = ',', default_value = "1.0,0.5,0.25")]
        ndt_resolution: Vec<f64>,
    },
}

fn drain<M: Topic>(
    sub: &TopicSubscriber<M>,
    now: u64,
    ok: &mut u64,
    rejected: &mut u64,
    mut f: impl FnMut(&M),
) {
    // The queue holds at most a few samples (Topic::QOS); bound the loop anyway.
    for _ in 0..64 {
        match sub.receive(now) {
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

/// The machine file given with `--config`, or the built-in thesis machine.
fn load_machine(config: Option<PathBuf>) -> Result<MachineConfig> {
    Ok(match config {
        Some(p) => {
            MachineConfig::load(&p).with_context(|| format!("machine config {}", p.display()))?
        }
        None => MachineConfig::thesis_default()?,
    })
}

/// `--init x,y,z,roll,pitch,yaw` as a transform (identity when absent).
fn parse_init(v: Option<&[f64]>) -> Result<nalgebra::Matrix4<f64>> {
    Ok(match v {
        Some([x, y, z, r, p, w]) => mapping::registration::pose(*x, *y, *z, *r, *p, *w),
        Some(v) => anyhow::bail!(
            "--init needs six numbers x,y,z,roll,pitch,yaw, got {}",
            v.len()
        ),
        None => nalgebra::Matrix4::identity(),
    })
}

fn read_cloud(path: &Path) -> Result<Vec<[f32; 3]>> {
    Ok(read_cloud_i(path)?
        .into_iter()
        .map(|p| [p[0], p[1], p[2]])
        .collect())
}

/// A PCD or PLY cloud with intensity (the format from the extension).
fn read_cloud_i(path: &Path) -> Result<Vec<[f32; 4]>> {
    let pts = cloud_io::read_cloud(path)?;
    if pts.is_empty() {
        anyhow::bail!("{} holds no points: nothing to measure", path.display());
    }
    Ok(pts)
}

/// The dig area's grid in the machine frame: 0.5..4.5 m ahead, ±2.5 m across (fits the
/// 128 × 128 cells of a map report at 5 cm... and up to 4 cm).
fn dig_area(cell: f32) -> Result<GridSpec> {
    Ok(GridSpec::covering(0.5, -2.5, 4.5, 2.5, cell)?)
}

fn fill_report(r: &mut MapReport, d: &DigReport, cumulative: f64, grid: &ElevationGrid) {
    r.dig_index = d.index;
    r.excavated_volume_m3 = d.volume.volume_m3 as f32;
    r.cumulative_volume_m3 = cumulative as f32;
    let s = grid.spec();
    r.grid_origin_x_m = s.origin_m[0];
    r.grid_origin_y_m = s.origin_m[1];
    r.cell_size_m = s.cell_m;
    let (cols, rows) = (s.cols.min(MAP_GRID_SIDE), s.rows.min(MAP_GRID_SIDE));
    r.cols = cols as u16;
    r.rows = rows as u16;
    for row in 0..rows {
        for col in 0..cols {
            if let Some(c) = grid.cell(col, row).filter(|c| c.observed()) {
                let k = row * MAP_GRID_SIDE + col;
                r.elevation_m[k] = c.mean_m;
                r.known[k / 32] |= 1 << (k % 32);
            }
        }
    }
}

/// `mapping run`.
#[derive(clap::Args, Debug)]
struct RunArgs {
    /// iceoryx2 namespace.
    #[arg(long, default_value = "exc")]
    namespace: String,
    /// CAN bus with the machine state (dig cycles from the bucket trajectory): auto[:IFACE], shm[:IFACE] or an interface.
    #[arg(long, default_value = "auto:vcan0")]
    can: String,
    /// Machine configuration (TOML); the built-in thesis machine when omitted.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Elevation grid cell, m.
    #[arg(long, default_value_t = 0.05)]
    cell: f32,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Folder for the 5D map (`map5d.ply`, `map5d.csv`, rewritten after each dig) and
    /// `digs.jsonl` (one line per dig: volume and digging contact). None: not written.
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// Labelled training rows for the 5D map's material classes (see `map5d --train`).
    #[arg(long)]
    train: Option<PathBuf>,
    /// Ground level for the digging depth, m (machine frame).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    ground_level: f32,
}

fn read_classifier(path: &Path) -> Result<mapping::map5d::Classifier> {
    use mapping::map5d::Classifier;
    let t = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let rows = Classifier::read_labelled(&t)
        .with_context(|| format!("{} is not a usable labelled CSV", path.display()))?;
    Classifier::train(&rows).with_context(|| format!("training from {}", path.display()))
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

fn run(a: RunArgs) -> Result<()> {
    let RunArgs {
        namespace,
        can,
        config,
        cell,
        duration_s,
        out_dir,
        train,
        ground_level,
    } = a;
    let machine = load_machine(config)?;
    let classifier = train.as_deref().map(read_classifier).transpose()?;
    if let Some(d) = &out_dir {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let ipc = Ipc::open("mapping", &namespace)?;
    let lidar = transport::lidar_cloud(&ipc)?.subscriber()?;
    let stereo = transport::stereo_cloud(&ipc)?.subscriber()?;
    let mut report = transport::map_report(&ipc)?.publisher(SourceId::Mapping)?;
    let mut hb = ProcessHeartbeat::open(&ipc, ProcessKind::Mapping, SourceId::Mapping)?;
    let mut machine_in = ipc_schema::bus::MachineStateInput::open(&can, &namespace, machine)?;
    let mut tracker = DigTracker::new(&machine, dig_area(cell)?, DigConfig::default())?;
    let mut live =
        mapping::map5d::LiveMap5d::new(&machine, dig_area(cell)?, ground_level, classifier)?;
    log::info!(
        "mapping: elevation grid {:?}, machine state from {}",
        tracker.current().spec(),
        machine_in.describe()
    );
    let stop_at = duration_s.map(|s| monotonic_ns() + (s * 1e9) as u64);
    let mut counts = InputCounts::default();
    let mut cloud: Vec<[f32; 3]> = Vec::with_capacity(ipc_schema::msg::STEREO_CAPACITY);
    let mut reports: Vec<DigReport> = Vec::new();
    let end = transport::run_periodic(&ipc, &mut hb, Duration::from_millis(20), stop_at, |now| {
        // machine state first: the dig phase decides whether a cloud is merged
        machine_in.poll(now, 256, |m| {
            if let Err(e) = tracker.on_machine_state(m) {
                log::warn!("machine state not usable for the bucket trajectory: {e}");
            }
            match live.on_machine_state(m) {
                Ok(Some(c)) => log::info!(
                    "digging contact at ({:.2}, {:.2}, {:.2}) m: head force {:.0} N, net force {:.0} N, depth {:.3} m",
                    c.position_m[0], c.position_m[1], c.position_m[2], c.head_force_n, c.net_force_n, c.depth_m
                ),
                Ok(None) => {}
                Err(e) => log::warn!("machine state not usable for the force index: {e}"),
            }
        });
        drain(
            &lidar,
            now,
            &mut counts.lidar_ok,
            &mut counts.rejected,
            |m| {
                let n = (m.point_count as usize).min(m.points.len());
                let pts = m.points[..n]
                    .iter()
                    .map(|p| [p.x_m, p.y_m, p.z_m, f32::from(p.intensity)]);
                let sensor_frame = m.frame != ipc_schema::msg::CoordFrame::Machine as u8;
                live.on_lidar(pts, sensor_frame, tracker.current());
            },
        );
        let mut done: Vec<DigReport> = Vec::new();
        drain(
            &stereo,
            now,
            &mut counts.stereo_ok,
            &mut counts.rejected,
            |m| {
                cloud.clear();
                let n = (m.point_count as usize).min(m.points.len());
                cloud.extend(m.points[..n].iter().map(|p| [p.x_m, p.y_m, p.z_m]));
                match tracker.on_cloud(&cloud) {
                    Some(Ok(d)) => done.push(d),
                    Some(Err(e)) => log::warn!("dig volume not computed: {e}"),
                    None => {}
                }
            },
        );
        for d in done {
            log::info!(
                "dig {}: excavated {:.4} m³ (cut {:.4}, fill {:.4}, coverage {:.2}, ±{:.4}), cumulative {:.4} m³",
                d.index, d.volume.volume_m3, d.volume.cut_m3, d.volume.fill_m3, d.volume.coverage,
                d.volume.uncertainty_m3, tracker.cumulative_m3
            );
            let cumulative = tracker.cumulative_m3;
            let grid = tracker.current();
            if let Err(e) = report.publish(now, monotonic_ns(), |r| {
                fill_report(r, &d, cumulative, grid)
            }) {
                log::error!("map report not published: {e}");
            }
            if let Some(dir) = &out_dir {
                match export_dig(dir, &live, grid, &d, cumulative) {
                    Ok(()) => {
                        log::info!("5D map after dig {} written to {}", d.index, dir.display())
                    }
                    Err(e) => log::error!("5D map after dig {} not written: {e:#}", d.index),
                }
            }
            reports.push(d);
        }
    });
    log::info!(
        "stopping ({end:?}); received {counts:?}; {} digs",
        reports.len()
    );
    Ok(())
}

/// The image classifier's verdict, or why there is none (never fatal: the map goes on).
fn image_evidence(
    model: &Path,
    image: &Path,
    classes: Vec<String>,
) -> std::result::Result<Option<mapping::map5d::ImageEvidence>, String> {
    #[cfg(feature = "onnx")]
    {
        let bytes =
            std::fs::read(model).map_err(|e| format!("image model {}: {e}", model.display()))?;
        let m = mapping::soil_image::SoilImageClassifier::load(&bytes, [1, 3, 224, 224], classes)
            .map_err(|e| format!("image model {}: {e}", model.display()))?;
        let raw = std::fs::read(image).map_err(|e| format!("image {}: {e}", image.display()))?;
        if raw.len() % 4 != 0 {
            return Err(format!(
                "image {}: {} bytes is not a whole number of float32 values",
                image.display(),
                raw.len()
            ));
        }
        let px: Vec<f32> = raw
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let probs = m
            .classify(&px)
            .map_err(|e| format!("image {}: {e}", image.display()))?;
        Ok(Some(mapping::map5d::ImageEvidence {
            probs,
            classes: m.classes.clone(),
        }))
    }
    #[cfg(not(feature = "onnx"))]
    {
        let _ = (image, classes);
        Err(format!(
            "image model {}: this build has no ONNX runtime (feature `onnx`)",
            model.display()
        ))
    }
}

#[allow(clippy::too_many_arguments)]
fn map5d(
    ground: &Path,
    lidar: &Path,
    machine_csv: &Path,
    train: Option<&Path>,
    out: &Path,
    config: Option<PathBuf>,
    cell: f32,
    (ground_level, force_window): (f32, usize),
    image: std::result::Result<Option<mapping::map5d::ImageEvidence>, String>,
) -> Result<()> {
    use mapping::map5d::{build, ContactFinder};
    let (image, image_error) = match image {
        Ok(e) => (e, None),
        Err(e) => {
            log::warn!("{e}; the map is made without the image class");
            (None, Some(e))
        }
    };
    let machine = load_machine(config)?;
    let g = read_cloud(ground)?;
    let l = read_cloud_i(lidar)?;
    let text = std::fs::read_to_string(machine_csv)
        .with_context(|| format!("reading {}", machine_csv.display()))?;
    let states = mapping::occlusion::read_machine_log(&text, &machine)
        .with_context(|| format!("{} is not a usable machine log", machine_csv.display()))?;
    let kin = safety_core::kinematics::Kinematics::new(&machine)?;
    let mut finder = ContactFinder::new(
        kin,
        machine.cylinders.as_array()[2],
        ground_level,
        mapping::map5d::CONTACT_LIFT_M,
        force_window,
    );
    let mut contacts = Vec::new();
    for m in &states {
        match finder.push(m) {
            Ok(Some(c)) => contacts.push(c),
            Ok(None) => {}
            Err(e) => log::warn!(
                "machine state at {} ns not usable: {e}",
                m.header.time_of_validity_ns
            ),
        }
    }
    let classifier = train.map(read_classifier).transpose()?;
    let spec = GridSpec::around([g.as_slice()], cell)?;
    let mut grid = ElevationGrid::new(spec);
    grid.insert(&g);
    let mut intensity = mapping::map5d::IntensityGrid::new(spec);
    intensity.insert(&l, Some(&grid));
    if intensity.rejected > 0 {
        log::info!(
            "{} of {} LiDAR returns left out of the intensity (off the ground, or outside the ground scan)",
            intensity.rejected,
            l.len()
        );
    }
    let map = build(
        &grid,
        &intensity,
        &contacts,
        machine.geometry.bucket_width_m,
        classifier.as_ref(),
        image.as_ref(),
    );
    let classes = classifier
        .as_ref()
        .map(|c| c.classes.clone())
        .unwrap_or_default();
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?,
    );
    let ext = out
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "ply" => mapping::map5d::write_ply(&mut f, &map, &classes),
        "csv" => mapping::map5d::write_csv(&mut f, &map, &classes),
        other => anyhow::bail!(
            "{}: unknown output format `{other}` (ply or csv)",
            out.display()
        ),
    }
    .with_context(|| format!("writing {}", out.display()))?;
    let mut per_class = vec![0usize; classes.len()];
    for c in &map {
        if let Some((i, _)) = c.class {
            if let Some(n) = per_class.get_mut(i) {
                *n += 1;
            }
        }
    }
    println!(
        "{}",
        serde_json::to_string_pretty(&serde_json::json!({
            "cells": map.iter().filter(|c| c.height_m.is_finite()).count(),
            "contacts": contacts,
            "classes": classes,
            "cells_per_class": per_class,
            "image_probs": image.as_ref().map(|i| &i.probs),
            "image_error": image_error,
        }))?
    );
    Ok(())
}

fn occlusion(
    ground: &Path,
    reference: Option<&Path>,
    machine_csv: &Path,
    sensor: &[f32],
    out: &Path,
    config: Option<PathBuf>,
    cell: f32,
) -> Result<()> {
    use mapping::occlusion::{
        merge, read_machine_log, visibility, BucketSweep, Source, Visibility,
    };
    let [sx, sy, sz] = sensor else {
        anyhow::bail!("--sensor needs x,y,z, got {} values", sensor.len());
    };
    let machine = load_machine(config)?;
    let after = read_cloud(ground)?;
    let before = match reference {
        Some(r) => read_cloud(r)?,
        None => after.clone(),
    };
    let text = std::fs::read_to_string(machine_csv)
        .with_context(|| format!("reading {}", machine_csv.display()))?;
    let states = read_machine_log(&text, &machine)
        .with_context(|| format!("{} is not a usable machine log", machine_csv.display()))?;
    let kin = safety_core::kinematics::Kinematics::new(&machine)?;
    // the map where the bucket worked and up to the sensor (1 m around both): only there can
    // the trajectory fill anything or something stand in the way, and a LiDAR cloud's whole
    // extent at 5 cm would be millions of cells to ray-cast
    let tips: Vec<[f32; 3]> = states
        .iter()
        .filter_map(|m| {
            let q = kin.angles_from_strokes(m.stroke_m).ok()?;
            Some(kin.machine_points(&q, m.swing_rad)[3])
        })
        .collect();
    let spec = if tips.is_empty() {
        GridSpec::around([after.as_slice(), before.as_slice()], cell)?
    } else {
        // and the sensor: what stands between it and the dig must be in the map
        let (mut lo, mut hi) = ([*sx, *sy], [*sx, *sy]);
        for t in &tips {
            for k in 0..2 {
                lo[k] = lo[k].min(t[k]);
                hi[k] = hi[k].max(t[k]);
            }
        }
        GridSpec::covering(lo[0] - 1.0, lo[1] - 1.0, hi[0] + 1.0, hi[1] + 1.0, cell)?
    };
    let (mut ga, mut gb) = (ElevationGrid::new(spec), ElevationGrid::new(spec));
    ga.insert(&after);
    gb.insert(&before);
    let vis = visibility(&ga, [*sx, *sy, *sz]);
    let mut sweep = BucketSweep::new(spec, kin, machine.geometry.bucket_width_m);
    let mut refused = 0usize;
    for m in &states {
        if let Err(e) = sweep.push(m) {
            refused += 1;
            sweep.break_stroke();
            log::warn!(
                "machine state at {} ns not usable: {e}",
                m.header.time_of_validity_ns
            );
        }
    }
    let (map, rep) = merge(&ga, &gb, &vis, &sweep, 0.03);
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?,
    );
    use std::io::Write as _;
    let known: Vec<(usize, &mapping::occlusion::MergedCell)> = map
        .iter()
        .enumerate()
        .filter(|(_, c)| c.height_m.is_finite())
        .collect();
    cloud_io::ply::write_header(
        &mut f,
        &["source: 1 exteroceptive, 2 proprioceptive, 3 both; visibility: 0 observed, 1 occluded, 2 unseen"],
        known.len(),
        &[
            ("float", "x"),
            ("float", "y"),
            ("float", "z"),
            ("uchar", "source"),
            ("uchar", "visibility"),
        ],
    )?;
    for (k, c) in known {
        let x = spec.origin_m[0] + ((k % spec.cols) as f32 + 0.5) * spec.cell_m;
        let y = spec.origin_m[1] + ((k / spec.cols) as f32 + 0.5) * spec.cell_m;
        let s = match c.source {
            Source::None => 0,
            Source::Exteroceptive => 1,
            Source::Proprioceptive => 2,
            Source::Both => 3,
        };
        let v = match c.visibility {
            Visibility::Observed => 0,
            Visibility::Occluded => 1,
            Visibility::Unseen => 2,
        };
        writeln!(f, "{x:.3} {y:.3} {:.4} {s} {v}", c.height_m)?;
    }
    f.flush()
        .with_context(|| format!("writing {}", out.display()))?;
    let mut j = serde_json::to_value(&rep)?;
    j["machine_states"] = serde_json::json!(states.len());
    j["machine_states_refused"] = serde_json::json!(refused);
    j["cell_m"] = serde_json::json!(cell);
    println!("{}", serde_json::to_string_pretty(&j)?);
    Ok(())
}

fn main() -> Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info")).init();
    match Cli::parse().cmd {
        Cmd::Run(a) => run(a),
        Cmd::Register {
            source,
            target,
            method,
            init,
            max_correspondence,
        } => {
            let (s, t) = (read_cloud(&source)?, read_cloud(&target)?);
            let init = parse_init(init.as_deref())?;
            let mut cfg = mapping::registration::RegisterConfig::default();
            cfg.icp.max_correspondence_m = max_correspondence;
            let m = match method {
                RegMethod::Icp => mapping::registration::Method::Icp,
                RegMethod::P2plane => mapping::registration::Method::PointToPlane,
                RegMethod::Ndt => mapping::registration::Method::Ndt,
                RegMethod::Cpd => mapping::registration::Method::Cpd,
            };
            let t0 = std::time::Instant::now();
            let mut r = mapping::registration::register(&s, &t, m, init, &cfg)
                .with_context(|| format!("{} onto {}", source.display(), target.display()))?;
            r.time_ms = t0.elapsed().as_secs_f64() * 1e3;
            println!("{}", serde_json::to_string_pretty(&r)?);
            Ok(())
        }
        Cmd::Preprocess {
            input,
            out,
            tilt_deg,
            outliers,
            voxel,
        } => {
            use mapping::cloud;
            let src = read_cloud_i(&input)?;
            let n_in = src.len();
            let mut pts: Vec<[f32; 3]> = src.iter().map(|p| [p[0], p[1], p[2]]).collect();
            if let Some(t) = tilt_deg.as_deref() {
                let [ax, ay, az] = t else {
                    anyhow::bail!("--tilt-deg needs three angles ax,ay,az, got {}", t.len());
                };
                let m = cloud::tilt_removal(ax.to_radians(), ay.to_radians(), az.to_radians());
                pts = mapping::registration::transformed(&pts, &cloud::to_column(&m));
            }
            let mut removed = 0;
            if let Some(o) = outliers.as_deref() {
                let [k, ratio] = o else {
                    anyhow::bail!(
                        "--outliers needs K,STD_RATIO (e.g. 8,1.0), got {} values",
                        o.len()
                    );
                };
                if !(*k >= 1.0 && k.fract() == 0.0 && ratio.is_finite() && *ratio > 0.0) {
                    anyhow::bail!("--outliers: K must be a whole number ≥ 1 and the ratio positive, got {k},{ratio}");
                }
                let (kept, r) = cloud::remove_outliers(&pts, *k as usize, *ratio as f32);
                pts = kept;
                removed = r;
            }
            let mut dropped = 0;
            if let Some(v) = voxel {
                if !(v.is_finite() && v > 0.0) {
                    anyhow::bail!("--voxel must be a positive size in m, got {v}");
                }
                let (d, n) = cloud::voxel_downsample(&pts, v);
                pts = d;
                dropped = n;
            }
            // intensity survives only where points map one to one
            let fp: Vec<[f32; 4]> = if voxel.is_none() && outliers.is_none() {
                pts.iter()
                    .zip(&src)
                    .map(|(p, s)| [p[0], p[1], p[2], s[3]])
                    .collect()
            } else {
                pts.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect()
            };
            cloud_io::write_cloud(&out, &fp)?;
            println!(
                "{}",
                serde_json::json!({
                    "points_in": n_in,
                    "outliers_removed": removed,
                    "not_finite_dropped": dropped,
                    "points_out": fp.len(),
                })
            );
            Ok(())
        }
        Cmd::Occlusion {
            ground,
            reference,
            machine,
            sensor,
            out,
            config,
            cell,
        } => occlusion(
            &ground,
            reference.as_deref(),
            &machine,
            &sensor,
            &out,
            config,
            cell,
        ),
        Cmd::Map5d {
            ground,
            lidar,
            machine,
            train,
            out,
            config,
            cell,
            ground_level,
            force_window,
            image_model,
            image_classes,
            image,
        } => {
            let evidence = match (image_model, image) {
                (Some(m), Some(i)) => image_evidence(&m, &i, image_classes),
                (None, None) => Ok(None),
                _ => Err("--image-model and --image go together".to_string()),
            };
            map5d(
                &ground,
                &lidar,
                &machine,
                train.as_deref(),
                &out,
                config,
                cell,
                (ground_level, force_window),
                evidence,
            )
        }
        Cmd::BucketModel { out } => {
            let mut f = std::fs::File::create(&out)
                .with_context(|| format!("creating {}", out.display()))?;
            mapping::bucket::BucketParams::default()
                .mesh()
                .write_stl(&mut f)
                .with_context(|| format!("writing {}", out.display()))?;
            Ok(())
        }
        Cmd::BucketVolume {
            scan,
            model,
            init,
            cell,
        } => {
            use mapping::bucket::{measure, BucketOptions, BucketParams, Mesh};
            let mesh = match &model {
                Some(p) => {
                    let bytes =
                        std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
                    Mesh::read_stl(&bytes)
                        .with_context(|| format!("{} is not a usable bucket model", p.display()))?
                }
                None => BucketParams::default().mesh(),
            };
            let s = read_cloud(&scan)?;
            let init = parse_init(init.as_deref())?;
            let opts = BucketOptions {
                cell_m: cell,
                ..Default::default()
            };
            let t0 = std::time::Instant::now();
            let mut m = measure(&mesh, &s, init, &opts).with_context(|| {
                format!(
                    "measuring {} against {}",
                    scan.display(),
                    model
                        .as_ref()
                        .map_or("the parametric bucket".into(), |p| p.display().to_string())
                )
            })?;
            m.registration.time_ms = t0.elapsed().as_secs_f64() * 1e3;
            let mut j = serde_json::to_value(&m.volume)?;
            j["registration"] = serde_json::to_value(&m.registration)?;
            println!("{}", serde_json::to_string_pretty(&j)?);
            Ok(())
        }
        Cmd::Progress {
            log,
            planned,
            offset,
        } => {
            use mapping::progress::{self, Log, Offset};
            let text = std::fs::read_to_string(&log)
                .with_context(|| format!("reading {}", log.display()))?;
            let parsed = progress::parse_log(&text)
                .with_context(|| format!("{} is not a usable dig log", log.display()))?;
            let offset = match offset.as_str() {
                "fit" => Offset::Fitted,
                "mean" => Offset::MeanDifference,
                v => Offset::Given(
                    v.parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .with_context(|| {
                            format!("--offset takes fit, mean or a number of m³, not `{v}`")
                        })?,
                ),
            };
            let p = match parsed {
                Log::PerDig(d) => progress::progress(&d, planned, offset),
                Log::Accumulated(a) => progress::from_accumulated(&a, planned, offset),
            }
            .with_context(|| format!("progress from {}", log.display()))?;
            println!("{}", serde_json::to_string_pretty(&p)?);
            Ok(())
        }
        Cmd::Volume {
            before,
            after,
            cell,
            empty,
            register,
            ndt_resolution,
        } => {
            let (b, mut a) = (read_cloud(&before)?, read_cloud(&after)?);
            let mut transform = nalgebra::Matrix4::<f64>::identity();
            let mut registration = None;
            let method = match register {
                VolReg::None => None,
                VolReg::Ndt => Some(mapping::registration::Method::Ndt),
                VolReg::Icp => Some(mapping::registration::Method::Icp),
                VolReg::P2plane => Some(mapping::registration::Method::PointToPlane),
            };
            if let Some(m) = method {
                let mut cfg = mapping::registration::RegisterConfig::default();
                cfg.ndt.resolutions_m = ndt_resolution;
                // dense stereo clouds: an even subsample carries the shape at a fraction of
                // the time
                let (sa, sb) = (
                    mapping::registration::subsampled(&a, 20_000),
                    mapping::registration::subsampled(&b, 20_000),
                );
                let t0 = std::time::Instant::now();
                let mut r = mapping::registration::register(
                    &sa,
                    &sb,
                    m,
                    nalgebra::Matrix4::identity(),
                    &cfg,
                )
                .with_context(|| {
                    format!("registering {} onto {}", after.display(), before.display())
                })?;
                r.time_ms = t0.elapsed().as_secs_f64() * 1e3;
                if !r.verdict.is_converged() {
                    anyhow::bail!(
                        "registering {} onto {} did not converge ({}); no volume computed. Use --register none if both scans are in one frame, or another --register method",
                        after.display(),
                        before.display(),
                        r.verdict.reason().unwrap_or("no reason given")
                    );
                }
                transform = nalgebra::Matrix4::from_fn(|i, j| r.transform[i][j]);
                a = mapping::registration::transformed(&a, &transform);
                registration = Some(r);
            }
            let spec = GridSpec::around([b.as_slice(), a.as_slice()], cell)?;
            let (mut gb, mut ga) = (ElevationGrid::new(spec), ElevationGrid::new(spec));
            gb.insert(&b);
            ga.insert(&a);
            let opts = VolumeOptions {
                empty: match empty {
                    Empty::Leave => EmptyCells::Leave,
                    Empty::Interpolate => EmptyCells::Interpolate,
                },
                ..Default::default()
            };
            let v = volume(&gb, &ga, &opts)
                .with_context(|| format!("{} vs {}", before.display(), after.display()))?;
            let mut j = serde_json::to_value(v)?;
            j["cell_m"] = serde_json::json!(cell);
            j["points_before"] = serde_json::json!(b.len());
            j["points_after"] = serde_json::json!(a.len());
            let rows: Vec<Vec<f64>> = (0..4)
                .map(|i| (0..4).map(|k| transform[(i, k)]).collect())
                .collect();
            j["transform"] = serde_json::json!(rows);
            if let Some(r) = registration {
                j["registration"] = serde_json::to_value(r)?;
            }
            println!("{}", serde_json::to_string_pretty(&j)?);
            Ok(())
        }
    }
}
