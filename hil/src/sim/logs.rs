//! The simulator's run files — the bus log (`can.log`, candump `-L`) and `timeline.csv` —
//! written by a thread of their own. The ECU's loop formats each line into a buffer in memory
//! and hands a full buffer over through a bounded queue, so a slow disk does not hold a cycle
//! back (a real ECU writes no file; a `write` can block in the kernel while the disk is busy).
//! A full queue is waited on, not dropped — the files are the runs' evidence — and counted; a
//! write error ends the writer and is returned by [`Logs::finish`] (the loop's own writes used
//! to ignore it).

use super::lidar_tx::unix_us;
use super::machine::MachineNow;
use super::run::candump_line;
use super::scene::Scene;
use anyhow::{Context, Result};
use ipc_schema::can::RawFrame;
use std::io::Write;
use std::path::Path;
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};

/// A buffer is handed to the writer once it holds this many bytes.
pub const CHUNK_BYTES: usize = 16 * 1024;
/// Buffers the queue holds (1 MiB: seconds of the babbling node's 200 kB/s).
pub const QUEUE_CHUNKS: usize = 64;

#[derive(Debug, Clone, Copy)]
enum File {
    Can,
    Timeline,
}

/// The files being written.
#[derive(Debug)]
pub struct Logs {
    iface: String,
    can: Vec<u8>,
    timeline: Vec<u8>,
    tx: Option<SyncSender<(File, Vec<u8>)>>,
    writer: Option<std::thread::JoinHandle<Result<()>>>,
    queue_full: u64,
}

impl Logs {
    /// Creates `can.log` and `timeline.csv` (its header from the actors' names) in `out`, and
    /// starts their writer.
    pub fn create(out: &Path, iface: String, actor_names: &[String]) -> Result<Self> {
        let create = |name: &str| -> Result<(std::io::BufWriter<std::fs::File>, String)> {
            let p = out.join(name);
            let f =
                std::fs::File::create(&p).with_context(|| format!("creating {}", p.display()))?;
            Ok((std::io::BufWriter::new(f), p.display().to_string()))
        };
        let mut timeline = Vec::with_capacity(CHUNK_BYTES);
        write!(
            timeline,
            "t_s,swing_rad,swing_rate_rad_s,braking,watchdog,level,tip_x_m,tip_y_m,tip_z_m,reach_m,\
             foot_x_m,foot_y_m,foot_z_m,arm_joint_x_m,arm_joint_y_m,arm_joint_z_m,\
             bucket_joint_x_m,bucket_joint_y_m,bucket_joint_z_m"
        )?;
        for n in actor_names {
            let n = n.replace(',', " ");
            write!(timeline, ",{n}_x_m,{n}_y_m,{n}_clearance_m")?;
        }
        writeln!(timeline)?;
        let (mut can_file, can_path) = create("can.log")?;
        let (mut timeline_file, timeline_path) = create("timeline.csv")?;
        let (tx, rx) = sync_channel::<(File, Vec<u8>)>(QUEUE_CHUNKS);
        let writer = std::thread::Builder::new()
            .name("sim-logs".into())
            .spawn(move || -> Result<()> {
                for (file, buf) in rx {
                    match file {
                        File::Can => can_file
                            .write_all(&buf)
                            .with_context(|| format!("writing {can_path}"))?,
                        File::Timeline => timeline_file
                            .write_all(&buf)
                            .with_context(|| format!("writing {timeline_path}"))?,
                    }
                }
                can_file
                    .flush()
                    .with_context(|| format!("writing {can_path}"))?;
                timeline_file
                    .flush()
                    .with_context(|| format!("writing {timeline_path}"))?;
                Ok(())
            })
            .context("starting the log writer")?;
        Ok(Self {
            iface,
            can: Vec::with_capacity(CHUNK_BYTES),
            timeline,
            tx: Some(tx),
            writer: Some(writer),
            queue_full: 0,
        })
    }

    /// A frame on the bus now (received or sent by the simulator).
    pub fn frame(&mut self, f: &RawFrame) {
        // writing to a Vec cannot fail
        let _ = writeln!(self.can, "{}", candump_line(unix_us(), &self.iface, f));
        if self.can.len() >= CHUNK_BYTES {
            self.hand_over(File::Can);
        }
    }

    /// A row of the timeline.
    pub fn timeline_row(
        &mut self,
        t_s: f64,
        now: &MachineNow,
        (braking, tripped, level): (bool, bool, u8),
        scene: &Scene,
        clearance_m: &[f32],
    ) {
        let tl = &mut self.timeline;
        // writing to a Vec cannot fail
        let _ = write!(
            tl,
            "{t_s:.3},{:.4},{:.4},{},{},{level},{:.3},{:.3},{:.3},{:.3}",
            now.swing_rad,
            now.swing_rate_rad_s,
            u8::from(braking),
            u8::from(tripped),
            now.tip_m[0],
            now.tip_m[1],
            now.tip_m[2],
            // the arm's horizontal reach: its farthest link point from the swing axis
            now.links_m
                .iter()
                .map(|p| p[0].hypot(p[1]))
                .fold(0.0f32, f32::max)
        );
        for p in &now.links_m[..3] {
            let _ = write!(tl, ",{:.3},{:.3},{:.3}", p[0], p[1], p[2]);
        }
        for (b, c) in scene.boxes().iter().zip(clearance_m) {
            let _ = write!(tl, ",{:.3},{:.3},{c:.3}", b.center_m[0], b.center_m[1]);
        }
        let _ = writeln!(tl);
        if self.timeline.len() >= CHUNK_BYTES {
            self.hand_over(File::Timeline);
        }
    }

    /// Hands a file's buffer to the writer: waits when the queue is full (counted). When the
    /// writer has ended on an error, the buffer is dropped and the error comes with
    /// [`Self::finish`].
    fn hand_over(&mut self, file: File) {
        let buf = match file {
            File::Can => &mut self.can,
            File::Timeline => &mut self.timeline,
        };
        if buf.is_empty() {
            return;
        }
        let chunk = std::mem::replace(buf, Vec::with_capacity(CHUNK_BYTES));
        let Some(tx) = &self.tx else { return };
        if let Err(TrySendError::Full(m)) = tx.try_send((file, chunk)) {
            self.queue_full += 1;
            let _ = tx.send(m);
        }
    }

    /// Hands the rest over, waits for the writer to write and flush everything; how often the
    /// queue was full, or the writer's error.
    pub fn finish(mut self) -> Result<u64> {
        self.hand_over(File::Can);
        self.hand_over(File::Timeline);
        self.tx = None;
        match self.writer.take().map(std::thread::JoinHandle::join) {
            Some(Ok(r)) => r.map(|()| self.queue_full),
            Some(Err(_)) => anyhow::bail!("the log writer panicked"),
            None => Ok(self.queue_full),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_frame_reaches_the_file_in_order_past_many_chunks() {
        let dir = std::env::temp_dir().join(format!("exc-sim-logs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let mut logs = Logs::create(&dir, "vcan0".into(), &["worker, 1".into()]).expect("logs");
        // ~50 bytes a line: 20,000 lines are ~60 chunks
        for k in 0..20_000u32 {
            let d = k.to_le_bytes();
            logs.frame(&RawFrame::new(0x100, [d[0], d[1], d[2], d[3], 0, 0, 0, 0]));
        }
        logs.finish().expect("finish");
        let text = std::fs::read_to_string(dir.join("can.log")).expect("can.log");
        let ids: Vec<u32> = text
            .lines()
            .map(|l| {
                let (_, _, f) = crate::sim::run::parse_candump_line(l).expect("line");
                u32::from_le_bytes([f.data[0], f.data[1], f.data[2], f.data[3]])
            })
            .collect();
        assert_eq!(ids, (0..20_000).collect::<Vec<_>>());
        let timeline = std::fs::read_to_string(dir.join("timeline.csv")).expect("timeline");
        assert!(
            timeline.starts_with("t_s,") && timeline.trim_end().ends_with("worker  1_clearance_m")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
