//! `mapping bucket-volume` (soil in the bucket against its model) and `mapping bucket-model`
//! (the parametric thesis bucket as STL).

use super::{parse_init, read_cloud};
use anyhow::{Context, Result};
use std::path::PathBuf;

/// The arguments of `mapping bucket-volume`.
#[derive(clap::Args, Debug)]
pub struct BucketVolumeArgs {
    /// Scan of the filled bucket (roughly in the model's frame, or see --init).
    #[arg(long)]
    pub scan: PathBuf,
    /// Bucket model (STL, m, opening +z); the parametric thesis bucket when omitted.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Initial guess scan → model x,y,z,roll,pitch,yaw (m, rad), e.g. from the kinematics.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub init: Option<Vec<f64>>,
    /// Height-field cell, m.
    #[arg(long, default_value_t = 0.01)]
    pub cell: f64,
}

/// `mapping bucket-volume`.
pub fn volume(a: BucketVolumeArgs) -> Result<()> {
    let BucketVolumeArgs {
        scan,
        model,
        init,
        cell,
    } = a;
    use mapping::bucket::{measure, BucketOptions, BucketParams, Mesh};
    let mesh = match &model {
        Some(p) => {
            let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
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

/// The arguments of `mapping bucket-model`.
#[derive(clap::Args, Debug)]
pub struct BucketModelArgs {
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
}

/// `mapping bucket-model`.
pub fn model(a: BucketModelArgs) -> Result<()> {
    let BucketModelArgs { out } = a;
    let mut f =
        std::fs::File::create(&out).with_context(|| format!("creating {}", out.display()))?;
    mapping::bucket::BucketParams::default()
        .mesh()
        .write_stl(&mut f)
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}
