//! The `mapping` binary: parses the command line and hands each subcommand to its module in
//! `cli/` (the process itself is `cli::process`); the work is the `mapping` library's.
mod cli;

use anyhow::Result;
use clap::{Parser, Subcommand};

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

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Register SOURCE onto TARGET (PCD): JSON with transform (4×4, row-major, source → target
    /// frame), converged (and the reason when not), iterations, fitness, rmse_m, time_ms.
    Register(cli::register::RegisterArgs),
    /// Excavation progress from a dig log (CSV: ground_m3,bucket_m3 per dig, or
    /// accumulated_ground_m3,accumulated_bucket_m3): JSON rows as tables 6.1/6.2 (rates as
    /// shares), the ground-bucket line and the offset used.
    Progress(cli::progress::ProgressArgs),
    /// Soil in the bucket from a scan of the filled bucket (PCD): registered onto the bucket
    /// model, gaps triangulated; JSON volume (volume_m3, coverage, cells) and registration.
    BucketVolume(cli::bucket::BucketVolumeArgs),
    /// Preprocess a cloud (fig. 1.3): tilt removal (eq. 5-1), statistical outlier removal,
    /// voxel down-sampling, in that order; writes PCD, PLY or CSV by extension and prints JSON
    /// counts.
    Preprocess(cli::preprocess::PreprocessArgs),
    /// Fill the ground the sensor could not see from the bucket trajectory (thesis 5.2, 6.5):
    /// writes the merged map as PLY (cell centres with height, source, visibility) and prints
    /// JSON (occluded, filled, filled fraction, unseen, in-air cells).
    Occlusion(cli::occlusion::OcclusionArgs),
    /// The 5D map (5.3, 6.6): ground heights, LiDAR intensity, the bucket force index at each
    /// dig's contact point and the digging depth per cell, classified by a Gaussian naive Bayes
    /// model trained from a labelled CSV; PLY (custom properties) or CSV by extension.
    Map5d(cli::map5d::Map5dArgs),
    /// Write the parametric thesis bucket (0.381 m wide) as a binary STL.
    BucketModel(cli::bucket::BucketModelArgs),
    /// Run the mapping process.
    Run(cli::process::RunArgs),
    /// Excavated volume between two ground scans (PCD): JSON with volume_m3 (net, positive
    /// when removed), cut_m3, fill_m3, coverage, uncertainty_m3, transform (after → before).
    Volume(cli::volume::VolumeArgs),
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match &cli.cmd {
        Cmd::Run(a) => a.process.init_logging(),
        _ => process_args::init_logging(None),
    }
    match cli.cmd {
        Cmd::Register(a) => cli::register::run(a),
        Cmd::Progress(a) => cli::progress::run(a),
        Cmd::BucketVolume(a) => cli::bucket::volume(a),
        Cmd::Preprocess(a) => cli::preprocess::run(a),
        Cmd::Occlusion(a) => cli::occlusion::run(a),
        Cmd::Map5d(a) => cli::map5d::run(a),
        Cmd::BucketModel(a) => cli::bucket::model(a),
        Cmd::Run(a) => cli::process::run(a),
        Cmd::Volume(a) => cli::volume::run(a),
    }
}
