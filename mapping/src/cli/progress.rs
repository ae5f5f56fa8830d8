//! `mapping progress`: excavation progress rates from a dig log (tables 6.1-6.2).

use anyhow::{Context, Result};
use std::path::PathBuf;

/// The arguments of `mapping progress`.
#[derive(clap::Args, Debug)]
pub struct ProgressArgs {
    /// The dig log.
    #[arg(long)]
    pub log: PathBuf,
    /// Planned (initial) ground volume of the job, m³.
    #[arg(long)]
    pub planned: f64,
    /// Ground-bucket offset for the bucket-based rate: `fit` (intercept of the line),
    /// `mean` (mean difference) or a value in m³.
    #[arg(long, default_value = "fit")]
    pub offset: String,
}

/// `mapping progress`.
pub fn run(a: ProgressArgs) -> Result<()> {
    let ProgressArgs {
        log,
        planned,
        offset,
    } = a;
    use mapping::progress::{self, Log, Offset};
    let text =
        std::fs::read_to_string(&log).with_context(|| format!("reading {}", log.display()))?;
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
