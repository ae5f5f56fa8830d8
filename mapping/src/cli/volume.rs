//! `mapping volume`: excavated volume between two ground scans (eq. 6-1).

use super::read_cloud;
use anyhow::{Context, Result};
use clap::ValueEnum;
use mapping::grid::{ElevationGrid, GridSpec};
use mapping::volume::{volume, EmptyCells, VolumeOptions};
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Empty {
    /// Leave cells one scan did not see out of the sum.
    Leave,
    /// Interpolate them from the same scan's neighbours when surrounded.
    Interpolate,
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum VolReg {
    /// The scans share a frame.
    None,
    /// Point-distribution NDT.
    Ndt,
    /// Point-to-point ICP.
    Icp,
    /// Point-to-plane ICP.
    P2plane,
}

/// The arguments of `mapping volume`.
#[derive(clap::Args, Debug)]
pub struct VolumeArgs {
    /// Scan before digging.
    #[arg(long)]
    pub before: PathBuf,
    /// Scan after digging.
    #[arg(long)]
    pub after: PathBuf,
    /// Cell size, m.
    #[arg(long, default_value_t = 0.05)]
    pub cell: f32,
    /// Cells one scan did not see.
    #[arg(long, value_enum, default_value_t = Empty::Interpolate)]
    pub empty: Empty,
    /// Register AFTER onto BEFORE first (scans from different poses); `none` when both are
    /// in one frame already.
    #[arg(long, value_enum, default_value_t = VolReg::None)]
    pub register: VolReg,
    /// NDT cube sizes for --register ndt, coarse to fine, m (dig-area scale).
    #[arg(long, value_delimiter = ',', default_value = "1.0,0.5,0.25")]
    pub ndt_resolution: Vec<f64>,
}

/// `mapping volume`.
pub fn run(a: VolumeArgs) -> Result<()> {
    let VolumeArgs {
        before,
        after,
        cell,
        empty,
        register,
        ndt_resolution,
    } = a;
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
        let mut r =
            mapping::registration::register(&sa, &sb, m, nalgebra::Matrix4::identity(), &cfg)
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
