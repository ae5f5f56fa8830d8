//! `mapping register`: one cloud registered onto another, the result as JSON.

use super::{parse_init, read_cloud};
use anyhow::{Context, Result};
use clap::ValueEnum;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum RegMethod {
    /// Point-to-point ICP.
    Icp,
    /// Point-to-plane ICP.
    P2plane,
    /// Point-to-distribution NDT (multi-resolution).
    Ndt,
    /// Rigid coherent point drift.
    Cpd,
}

/// The arguments of `mapping register`.
#[derive(clap::Args, Debug)]
pub struct RegisterArgs {
    /// Cloud to move.
    #[arg(long)]
    pub source: PathBuf,
    /// Reference cloud.
    #[arg(long)]
    pub target: PathBuf,
    /// Method.
    #[arg(long, value_enum, default_value_t = RegMethod::Icp)]
    pub method: RegMethod,
    /// Initial guess x,y,z,roll,pitch,yaw (m, rad), e.g. from odometry.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub init: Option<Vec<f64>>,
    /// Largest partner distance, m.
    #[arg(long, default_value_t = 0.5, value_parser = positive_m)]
    pub max_correspondence: f64,
}

fn positive_m(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1e3 => Ok(v),
        Ok(v) => Err(format!("{v} m: give a distance in (0, 1000] m")),
        Err(e) => Err(format!("`{s}`: {e}")),
    }
}

/// `mapping register`.
pub fn run(a: RegisterArgs) -> Result<()> {
    let RegisterArgs {
        source,
        target,
        method,
        init,
        max_correspondence,
    } = a;
    let init = parse_init(init.as_deref())?;
    let (s, t) = (read_cloud(&source)?, read_cloud(&target)?);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_distance_must_be_positive_and_finite_and_init_finite() {
        assert_eq!(positive_m("0.5"), Ok(0.5));
        for bad in ["-0.5", "0", "nan", "inf", "1e9"] {
            assert!(positive_m(bad).is_err(), "{bad}");
        }
        assert!(super::super::parse_init(Some(&[0.0, 0.0, 0.0, 0.0, 0.0, f64::NAN])).is_err());
        assert!(super::super::parse_init(Some(&[0.0; 6])).is_ok());
    }
}
