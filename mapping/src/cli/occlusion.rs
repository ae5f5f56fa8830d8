//! `mapping occlusion`: the ground the sensor could not see, filled from the bucket
//! trajectory (5.2, 6.5).

use super::read_cloud;
use anyhow::{Context, Result};
use mapping::grid::{ElevationGrid, GridSpec};
use std::path::{Path, PathBuf};

/// The arguments of `mapping occlusion`.
#[derive(clap::Args, Debug)]
pub struct OcclusionArgs {
    /// Ground scan (PCD or PLY, machine frame) after the digging.
    #[arg(long)]
    pub ground: PathBuf,
    /// Ground scan before the digging (the reference the bucket is compared with); the
    /// ground scan itself when omitted.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Machine log (CSV): t_s, swing_rad and boom/arm/bucket_stroke_m or _lvdt_v.
    #[arg(long)]
    pub machine: PathBuf,
    /// Sensor position x,y,z in the machine frame, m.
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        default_value = "0.3,0,1.0"
    )]
    pub sensor: Vec<f32>,
    /// Output PLY.
    #[arg(long)]
    pub out: PathBuf,
    /// The machine file (kinematics, bucket width, LiDAR mount): `--config`.
    #[command(flatten)]
    pub config: process_args::MachineArgs,
    /// Cell size, m.
    #[arg(long, default_value_t = 0.05)]
    pub cell: f32,
}

/// `mapping occlusion`.
pub fn run(a: OcclusionArgs) -> Result<()> {
    let OcclusionArgs {
        ground,
        reference,
        machine,
        sensor,
        out,
        config,
        cell,
    } = a;
    occlusion(
        &ground,
        reference.as_deref(),
        &machine,
        &sensor,
        &out,
        config,
        cell,
    )
}

fn occlusion(
    ground: &Path,
    reference: Option<&Path>,
    machine_csv: &Path,
    sensor: &[f32],
    out: &Path,
    config: process_args::MachineArgs,
    cell: f32,
) -> Result<()> {
    use mapping::occlusion::{
        merge, read_machine_log, visibility, BucketSweep, Source, Visibility,
    };
    let [sx, sy, sz] = sensor else {
        anyhow::bail!("--sensor needs x,y,z, got {} values", sensor.len());
    };
    let machine = config.load("mapping")?;
    let after = read_cloud(ground)?;
    let before = match reference {
        Some(r) => read_cloud(r)?,
        None => after.clone(),
    };
    let text = std::fs::read_to_string(machine_csv)
        .with_context(|| format!("reading {}", machine_csv.display()))?;
    let states = read_machine_log(&text, &machine)
        .with_context(|| format!("{} is not a usable machine log", machine_csv.display()))?;
    let kin = machine_model::kinematics::Kinematics::new(&machine)?;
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
