//! # recorder — every topic and every CAN frame of the stack, to MCAP
//!
//! A product process of its own (binary `recorder`): it subscribes to every iceoryx2 topic of
//! ipc-schema and joins the CAN bus as one more participant, and writes what it receives to an
//! MCAP file (`mcap` crate: zstd chunks closed every 0.5 s of log time, a summary with
//! statistics, chunk and message indexes). Each topic is one channel holding the payload's
//! exact `#[repr(C)]` bytes (its used length), with the payload type and schema version as the
//! schema record, for replay; the CAN frames are one channel of 16-byte records. Log time is
//! the recorder's monotonic clock when it took the message, publish time the producer's stamp.
//! Beside them, Foxglove channels in Foxglove's well-known JSON schemas ([`foxglove`]): the
//! clouds, the tracks and working areas as a scene, a status for plotting, the LiDAR's mount;
//! and the CAN frames decoded per the DBC ([`dbc`]). With a [`live::LiveView`] the writer thread
//! also serves the JSON channels over the Foxglove WebSocket protocol.
//!
//! Why a crate of its own: recording is neither a stage (it must never be a dependency of
//! perception, safety-core or mapping) nor a message layout (ipc-schema); it is the one process
//! that writes files of the bus.
//!
//! This crate must never: publish on a topic or send a CAN frame, wait on a publisher (it only
//! drains what has arrived), drop a message silently (every publisher numbers its messages, and
//! [`streams`] counts the gaps), or decide anything for the machine.

pub mod dbc;
pub mod foxglove;
pub mod live;
pub mod queue;
pub mod read;
pub mod recover;
pub mod sink;
pub mod streams;
pub mod taps;

use queue::{QueueSink, WriterThread};
use sink::{McapSink, SinkError};
use std::io::{Seek, Write};
use streams::{StreamAccount, Streams};
use taps::{Tap, TapError};

/// Messages a tap takes per poll at most, so that one busy topic cannot starve the others.
pub const MAX_PER_POLL: usize = 256;

/// Bytes of messages taken and not yet written that the recorder holds at most (about 25 s
/// of the LiDAR and stereo clouds at their rates): past it a message is counted as dropped
/// by the recorder, never blocking a poll.
pub const QUEUE_CAPACITY_BYTES: usize = 256 * 1024 * 1024;

/// The recorder: its taps on the polling side, the file on a writer thread of its own (so
/// that compressing a chunk never delays a poll and lets a subscriber's queue overflow).
pub struct Recorder {
    taps: Vec<Box<dyn Tap>>,
    streams: Streams,
    queue: QueueSink,
    writer: WriterThread,
    topics: Vec<String>,
    timing: PollTiming,
}

/// How the polls went: a subscriber queue overflows when the time between two drains of it
/// exceeds its buffer's worth of messages, so the report says how long the longest gap and
/// the longest poll were (log-clock ns) and which tap took longest.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PollTiming {
    /// Polls made.
    pub polls: u64,
    /// The longest time from one poll's start to the next's, ns.
    pub gap_max_ns: u64,
    /// The longest poll, ns.
    pub poll_max_ns: u64,
    /// The longest single tap drain, ns, and its topic.
    pub tap_max_ns: u64,
    /// The topic of that drain.
    pub tap_max_topic: String,
    /// Polls that started more than 20 ms after the one before.
    pub gaps_over_20_ms: u64,
    /// Time spent draining each tap over the run, ns (topic, ns): where the polls' time goes.
    pub drain_total_ns: Vec<(String, u64)>,
    #[serde(skip)]
    last_start_ns: Option<u64>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field(
                "taps",
                &self.taps.iter().map(|t| t.topic()).collect::<Vec<_>>(),
            )
            .field("queue", &self.queue)
            .finish()
    }
}

/// What was recorded, at the end.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RecordReport {
    /// Messages written per channel (topic, count).
    pub written: Vec<(String, u64)>,
    /// Messages taken but dropped because the writer was [`QUEUE_CAPACITY_BYTES`] behind, per
    /// channel (topic, count).
    pub dropped_by_recorder: Vec<(String, u64)>,
    /// Per stream (topic and producer): recorded, first and last sequence, missed, restarts.
    pub streams: Vec<StreamReport>,
    /// Sequences missed over all streams: published and never taken (a subscriber queue
    /// overflowed).
    pub missed: u64,
    /// Messages recorded that the E2E check or validation refused, per topic.
    pub refused: Vec<(String, u64)>,
    /// How the polls went (what lets a subscriber queue overflow).
    pub polls: PollTiming,
}

impl RecordReport {
    /// Messages published and not in the file: missed by the subscribers plus dropped by the
    /// recorder's queue.
    pub fn lost(&self) -> u64 {
        self.missed + self.dropped_by_recorder.iter().map(|(_, n)| n).sum::<u64>()
    }
}

/// One stream in the report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StreamReport {
    /// Topic.
    pub topic: String,
    /// Producer (`SourceId` code).
    pub source: u16,
    /// Its account.
    #[serde(flatten)]
    pub account: StreamAccount,
}

impl Recorder {
    /// Starts the writer thread on `sink` and records from `taps` (each has added its channel
    /// to the sink), holding at most `capacity_bytes` in between.
    pub fn start<W: Write + Seek + Send + 'static>(
        sink: McapSink<W>,
        taps: Vec<Box<dyn Tap>>,
        capacity_bytes: usize,
        live: Option<live::LiveView>,
    ) -> Result<Self, SinkError> {
        let topics = sink.counts().into_iter().map(|(t, _)| t).collect();
        let (queue, writer) = queue::start(sink, capacity_bytes, live)?;
        Ok(Self {
            taps,
            streams: Streams::default(),
            queue,
            writer,
            topics,
            timing: PollTiming::default(),
        })
    }

    /// Drains every tap once (at most [`MAX_PER_POLL`] each), stamping with `clock`. Returns
    /// the messages taken.
    pub fn poll(&mut self, clock: &mut dyn FnMut() -> u64) -> Result<usize, TapError> {
        let start = clock();
        let timing = &mut self.timing;
        if let Some(last) = timing.last_start_ns {
            let gap = start.saturating_sub(last);
            timing.gap_max_ns = timing.gap_max_ns.max(gap);
            timing.gaps_over_20_ms += u64::from(gap > 20_000_000);
        }
        timing.last_start_ns = Some(start);
        timing.polls += 1;
        let mut n = 0;
        let mut tap_start = start;
        if timing.drain_total_ns.len() != self.taps.len() {
            timing.drain_total_ns = self
                .taps
                .iter()
                .map(|t| (t.topic().to_string(), 0))
                .collect();
        }
        for (t, total) in self.taps.iter_mut().zip(&mut timing.drain_total_ns) {
            n += t.drain(&mut self.queue, &mut self.streams, clock, MAX_PER_POLL)?;
            let tap_end = clock();
            let took = tap_end.saturating_sub(tap_start);
            total.1 += took;
            if took > timing.tap_max_ns {
                timing.tap_max_ns = took;
                timing.tap_max_topic = t.topic().to_string();
            }
            tap_start = tap_end;
        }
        timing.poll_max_ns = timing.poll_max_ns.max(tap_start.saturating_sub(start));
        Ok(n)
    }

    /// Drains until nothing more arrives (at most `rounds` polls), lets the writer write what
    /// it holds and closes the file (summary and footer).
    pub fn finish(
        mut self,
        clock: &mut dyn FnMut() -> u64,
        rounds: usize,
    ) -> Result<RecordReport, FinishError> {
        for _ in 0..rounds {
            if self.poll(clock)? == 0 {
                break;
            }
        }
        let dropped = self.queue.dropped().to_vec();
        let refused = self
            .taps
            .iter()
            .map(|t| (t.topic().to_string(), t.refused()))
            .collect();
        drop(self.queue);
        let written = self.writer.finish()?;
        let by_topic = |counts: &[u64]| -> Vec<(String, u64)> {
            self.topics
                .iter()
                .enumerate()
                .map(|(i, t)| (t.clone(), counts.get(i).copied().unwrap_or(0)))
                .collect()
        };
        Ok(RecordReport {
            written,
            dropped_by_recorder: by_topic(&dropped),
            streams: self
                .streams
                .accounts()
                .map(|(t, s, a)| StreamReport {
                    topic: t.to_string(),
                    source: s,
                    account: *a,
                })
                .collect(),
            missed: self.streams.missed(),
            refused,
            polls: self.timing,
        })
    }
}

/// The recording could not be closed.
#[derive(Debug, thiserror::Error)]
pub enum FinishError {
    /// The last drain failed.
    #[error(transparent)]
    Tap(#[from] TapError),
    /// Writing a message or the summary failed.
    #[error(transparent)]
    Sink(#[from] SinkError),
}

/// `path`, or the first of `stem.1.ext`, `stem.2.ext`, … that does not exist yet: a restarted
/// recorder never writes over the file of the run before it.
pub fn unused_path(path: &std::path::Path) -> std::path::PathBuf {
    if !path.exists() {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .map_or_else(|| "run".into(), |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map_or_else(String::new, |e| format!(".{}", e.to_string_lossy()));
    (1u32..)
        .map(|k| path.with_file_name(format!("{stem}.{k}{ext}")))
        .find(|p| !p.exists())
        .unwrap_or_else(|| path.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_used_path_gets_the_next_free_number() {
        let dir = std::env::temp_dir().join(format!("exc-recorder-path-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let p = dir.join("run.mcap");
        assert_eq!(unused_path(&p), p);
        std::fs::write(&p, b"x").expect("write");
        assert_eq!(unused_path(&p), dir.join("run.1.mcap"));
        std::fs::write(dir.join("run.1.mcap"), b"x").expect("write");
        assert_eq!(unused_path(&p), dir.join("run.2.mcap"));
        std::fs::remove_dir_all(&dir).expect("clean");
    }
}
