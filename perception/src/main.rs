//! perception binary: command line → library. `run` is `perception::app::run` with the
//! process's iceoryx2 outputs; `decode` and `detect` are file tools.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use perception::detect::DetectConfig;
use process_args::MachineArgs;
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "perception",
    version,
    about = "VLP-16 perception for the excavator"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run the perception process.
    Run(perception::app::RunArgs),
    /// Decode a VLP-16 PCAP capture to points: `.csv` (revolution,x,y,z,intensity,ring,azimuth_deg,time_offset_us), `.pcd` or `.ply`.
    Decode {
        /// Classic PCAP file (Ethernet/IPv4/UDP, data on port 2368).
        #[arg(long)]
        pcap: PathBuf,
        /// Output file; the extension picks the format.
        #[arg(long)]
        out: PathBuf,
    },
    /// Detect objects in a PCAP (per revolution) or a PCD cloud: CSV revolution,id,x,y,z,l,w,h,points.
    Detect {
        /// Classic PCAP file.
        #[arg(long, conflicts_with = "pcd")]
        pcap: Option<PathBuf>,
        /// PCD file (one cloud, sensor frame).
        #[arg(long)]
        pcd: Option<PathBuf>,
        /// Output CSV.
        #[arg(long)]
        out: PathBuf,
        /// The machine file (its `[lidar]` mount places the sensor).
        #[command(flatten)]
        machine: MachineArgs,
    },
}

fn read(path: &std::path::Path) -> Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("reading {}", path.display()))
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Run(args) => {
            perception::app::run(&args, |ipc, clock| {
                perception::process::IpcOutputs::open(ipc, clock)
            })?;
            Ok(())
        }
        Cmd::Decode { pcap, out } => {
            process_args::init_logging(None);
            let data = read(&pcap)?;
            let format = cloud_io::Format::from_path(&out)?;
            if format != cloud_io::Format::Csv {
                let (st, pts) = perception::pcap_points(&data)?;
                cloud_io::write_cloud(&out, &pts)?;
                println!(
                    "{}: {} points written to {} ({} malformed)",
                    pcap.display(),
                    pts.len(),
                    out.display(),
                    st.malformed_count
                );
                return Ok(());
            }
            let mut f = std::fs::File::create(&out)
                .with_context(|| format!("creating {}", out.display()))?;
            let (st, revs) = perception::decode_pcap_csv(&data, &mut f)?;
            println!(
                "{}: {} records, {} data packets, {} position packets skipped, {} other, {} revolutions, {} malformed",
                pcap.display(),
                st.records,
                st.data_packets,
                st.position_packets,
                st.other,
                revs,
                st.malformed_count
            );
            for m in &st.malformed {
                println!("  malformed at byte {}: {}", m.offset, m.reason);
            }
            Ok(())
        }
        Cmd::Detect {
            pcap,
            pcd,
            out,
            machine,
        } => {
            process_args::init_logging(None);
            let cfg = DetectConfig {
                mount: machine.load("perception")?.lidar,
                ..DetectConfig::default()
            };
            let mut f = std::io::BufWriter::new(
                std::fs::File::create(&out)
                    .with_context(|| format!("creating {}", out.display()))?,
            );
            let n = match (pcap, pcd) {
                (Some(p), None) => {
                    let (_, revs) = perception::pcap_revolutions(&read(&p)?)?;
                    let clouds = revs.iter().enumerate();
                    perception::detect_csv(
                        clouds.map(|(k, r)| (k as u32, r.as_slice())),
                        cfg,
                        &mut f,
                    )?
                }
                (None, Some(p)) => {
                    let c = cloud_io::pcd::read_pcd(&read(&p)?)
                        .with_context(|| format!("{} is not a usable PCD file", p.display()))?;
                    if c.not_finite_dropped > 0 {
                        log::warn!(
                            "{}: {} of its {} points have a NaN or infinite value and are left out",
                            p.display(),
                            c.not_finite_dropped,
                            c.read()
                        );
                    }
                    let pts = c.points.as_slice();
                    perception::detect_csv(std::iter::once((0u32, pts)), cfg, &mut f)?
                }
                _ => anyhow::bail!("give --pcap or --pcd"),
            };
            println!("{n} boxes written to {}", out.display());
            Ok(())
        }
    }
}
