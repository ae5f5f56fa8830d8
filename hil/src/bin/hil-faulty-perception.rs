//! hil-faulty-perception: `perception run` with a defect in its detection lists from
//! `--at-s` on (hil::faulty_perception), for the fault matrix's detection rows. The launcher
//! runs it in perception's place; every other argument is perception's.

use anyhow::{Context, Result};
use clap::Parser;
use hil::faulty_perception::{Defect, FaultyOutputs};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "hil-faulty-perception",
    version,
    about = "perception with defective detection lists from a given time on (HIL fault injection)"
)]
struct Cli {
    /// The defect.
    #[arg(long, value_enum)]
    defect: Defect,
    /// When the defect starts, s after this process's start.
    #[arg(long, value_parser = process_args::parse_positive_seconds)]
    at_s: f64,
    /// Where the first defective list's publish time is written (CLOCK_MONOTONIC, ns).
    #[arg(long)]
    injection_record: PathBuf,
    /// perception's own arguments.
    #[command(flatten)]
    run: perception::app::RunArgs,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let inject_at_ns = process_args::deadline_ns(ipc_schema::clock::monotonic_ns(), cli.at_s);
    perception::app::run(&cli.run, |ipc, clock| {
        FaultyOutputs::open(
            ipc,
            clock,
            cli.defect,
            inject_at_ns,
            cli.injection_record.clone(),
        )
    })
    .context("hil-faulty-perception")?;
    Ok(())
}
