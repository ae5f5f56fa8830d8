//! `mapping preprocess`: tilt removal, outlier removal, voxel grid (fig. 1.3).

use super::read_cloud_i;
use anyhow::Result;
use std::path::PathBuf;

/// The arguments of `mapping preprocess`.
#[derive(clap::Args, Debug)]
pub struct PreprocessArgs {
    /// Input (PCD or PLY).
    #[arg(long = "in")]
    pub input: PathBuf,
    /// Output (.pcd, .ply or .csv; intensity is kept unless --outliers or --voxel merge or
    /// drop points).
    #[arg(long)]
    pub out: PathBuf,
    /// Camera-tilt removal angles ax,ay,az in degrees (eq. 5-1: Rx·Ry·Rz, row vectors).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub tilt_deg: Option<Vec<f64>>,
    /// Statistical outlier removal: K neighbours, standard-deviation ratio, e.g. 8,1.0.
    #[arg(long, value_delimiter = ',')]
    pub outliers: Option<Vec<f64>>,
    /// Voxel size, m.
    #[arg(long)]
    pub voxel: Option<f32>,
}

/// `mapping preprocess`.
pub fn run(a: PreprocessArgs) -> Result<()> {
    let PreprocessArgs {
        input,
        out,
        tilt_deg,
        outliers,
        voxel,
    } = a;
    use mapping::cloud;
    let read = read_cloud_i(&input)?;
    let (src, not_finite_read) = (read.points, read.not_finite_dropped);
    let n_in = src.len() + not_finite_read;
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
            anyhow::bail!(
                "--outliers: K must be a whole number ≥ 1 and the ratio positive, got {k},{ratio}"
            );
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
            "not_finite_dropped": not_finite_read + dropped,
            "points_out": fp.len(),
        })
    );
    Ok(())
}
