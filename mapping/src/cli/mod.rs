//! The `mapping` command line, binary side: one module per subcommand, each an argument
//! struct (clap) and a `run` that reads the files, calls the library and prints or writes the
//! result (errors as `anyhow`, with the file they concern); the work is the library's.

pub mod bucket;
pub mod map5d;
pub mod occlusion;
pub mod preprocess;
pub mod process;
pub mod progress;
pub mod register;
pub mod volume;

use anyhow::Result;
use std::path::Path;

/// `--init x,y,z,roll,pitch,yaw` as a transform (identity when absent).
pub(crate) fn parse_init(v: Option<&[f64]>) -> Result<nalgebra::Matrix4<f64>> {
    if let Some(k) = v.and_then(|v| v.iter().position(|x| !x.is_finite())) {
        anyhow::bail!(
            "--init: value {} of x,y,z,roll,pitch,yaw is not a finite number; give six finite numbers (m, rad)",
            k + 1
        );
    }
    Ok(match v {
        Some([x, y, z, r, p, w]) => mapping::registration::pose(*x, *y, *z, *r, *p, *w),
        Some(v) => anyhow::bail!(
            "--init needs six numbers x,y,z,roll,pitch,yaw, got {}",
            v.len()
        ),
        None => nalgebra::Matrix4::identity(),
    })
}

/// A PCD or PLY cloud's positions (the format from the extension), finite only.
pub(crate) fn read_cloud(path: &Path) -> Result<Vec<[f32; 3]>> {
    Ok(read_cloud_i(path)?
        .points
        .into_iter()
        .map(|p| [p[0], p[1], p[2]])
        .collect())
}

/// A PCD or PLY cloud with intensity (the format from the extension): its finite points, and
/// how many were dropped for a NaN or an infinity (said in the log too). A file with no finite
/// point is refused.
pub(crate) fn read_cloud_i(path: &Path) -> Result<cloud_io::Cloud> {
    let c = cloud_io::read_cloud(path)?;
    if c.not_finite_dropped > 0 {
        log::warn!(
            "{}: {} of its {} points have a NaN or infinite value and are left out",
            path.display(),
            c.not_finite_dropped,
            c.read()
        );
    }
    if c.read() == 0 {
        anyhow::bail!("{} holds no points: nothing to measure", path.display());
    }
    if c.points.is_empty() {
        anyhow::bail!(
            "{} holds no finite points ({} read, each with a NaN or an infinity): nothing to measure",
            path.display(),
            c.read()
        );
    }
    Ok(c)
}
