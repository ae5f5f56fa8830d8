//! Helper process for the cross-process tests.
//!
//! - `ipc-peer all NAMESPACE ROUNDS`: publishes every topic ROUNDS times with the deterministic
//!   contents of `tests::fill_*`, pacing 20 ms per round.
//! - `ipc-peer loop NAMESPACE`: publishes detections every 10 ms until killed.
//! - `ipc-peer corrupt NAMESPACE`: sends four bad detection lists raw (NaN, count over
//!   capacity, broken CRC, wrong schema version), 20 ms apart.
use anyhow::{bail, Context, Result};
use bytemuck::Zeroable;
use ipc_schema::clock::monotonic_ns;
use ipc_schema::e2e::{Message, SourceId};
use ipc_schema::msg::DetectionList;
use ipc_schema::transport::{self, Ipc, Topic, TopicPublisher};
use std::time::Duration;

fn publish<M: Topic>(p: &mut TopicPublisher<M>, fill: fn(&mut M, u64)) -> Result<()> {
    let seq = p.next_sequence();
    let now = monotonic_ns();
    p.publish(now, now, |m| {
        fill(m, seq);
        tests::stamp_box_times(m, now);
    })?;
    Ok(())
}

fn main() -> Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info")).init();
    let args: Vec<String> = std::env::args().collect();
    let (Some(mode), Some(ns)) = (args.get(1), args.get(2)) else {
        bail!("usage: ipc-peer all|loop|corrupt NAMESPACE [ROUNDS]");
    };
    let ipc = Ipc::open("ipc-peer", ns)?;
    match mode.as_str() {
        "all" => {
            let rounds: u64 = args.get(3).context("ROUNDS missing")?.parse()?;
            let mut lidar = transport::lidar_cloud(&ipc)?.publisher(SourceId::Perception)?;
            let mut det = transport::detections(&ipc)?.publisher(SourceId::Perception)?;
            let mut machine = transport::machine_state(&ipc)?.publisher(SourceId::Hil)?;
            let mut status = transport::safety_status(&ipc)?.publisher(SourceId::SafetyCore)?;
            let mut stereo = transport::stereo_cloud(&ipc)?.publisher(SourceId::StereoDriver)?;
            let mut map = transport::map_report(&ipc)?.publisher(SourceId::Mapping)?;
            let mut hb = transport::heartbeat(&ipc)?.publisher(SourceId::Hil)?;
            println!("ready");
            for _ in 0..rounds {
                publish(&mut lidar, tests::fill_lidar)?;
                publish(&mut det, tests::fill_detections)?;
                publish(&mut machine, tests::fill_machine)?;
                publish(&mut status, tests::fill_status)?;
                publish(&mut stereo, tests::fill_stereo)?;
                publish(&mut map, tests::fill_map)?;
                publish(&mut hb, tests::fill_heartbeat)?;
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        "loop" => {
            let mut det = transport::detections(&ipc)?.publisher(SourceId::Perception)?;
            println!("ready");
            loop {
                publish(&mut det, tests::fill_detections)?;
                if ipc.node().wait(Duration::from_millis(10)).is_err() {
                    break;
                }
            }
        }
        "corrupt" => {
            let mut det = transport::detections(&ipc)?.publisher(SourceId::Perception)?;
            println!("ready");
            let now = monotonic_ns();
            let base = || {
                let mut m = DetectionList::zeroed();
                tests::fill_detections(&mut m, 3);
                tests::stamp_box_times(&mut m, now);
                m.header.source = SourceId::Perception as u16;
                m.header.time_of_validity_ns = now;
                m.header.publish_time_ns = now;
                m
            };
            let mut nan = base();
            nan.boxes[1].x_m = f32::NAN;
            nan.header.sequence = 0;
            nan.seal();
            let mut over = base();
            over.count = 65;
            over.header.sequence = 1;
            over.seal();
            let mut crc = base();
            crc.header.sequence = 2;
            crc.seal();
            crc.boxes[0].z_m += 1.0;
            let mut version = base();
            version.header.sequence = 3;
            version.seal();
            version.header.schema_version += 1;
            // well formed, but from a process that does not produce detections
            let mut foreign = base();
            foreign.header.source = SourceId::Mapping as u16;
            foreign.header.sequence = 4;
            foreign.seal();
            for m in [nan, over, crc, version, foreign] {
                det.send_raw_for_tests(&m)?;
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        other => bail!("unknown mode {other:?}"),
    }
    // Let subscribers take the last samples before the node goes away.
    std::thread::sleep(Duration::from_millis(200));
    Ok(())
}
