//! The perception stage replayed: perception publishes every datagram it processes on
//! `lidar_packets`, with the clock reading it processed it at and the machine state its mask of
//! the machine's own points was built from (its input journal). The replay runs a
//! [`Perception`] — the process's own code — on exactly those datagrams at exactly those times
//! under exactly those masks, and compares every detection list and every cloud it publishes
//! with the recorded one: byte for byte, with the header's publish stamp (a clock reading, not
//! an output) taken from the recording. Differences are counted per topic and the first is
//! named by time, topic, sequence and field.
//!
//! The recorder logs each topic in its own order, so a recorded output may come before or
//! after the packets that produced it: each side waits for the other, up to
//! [`INPUT_HORIZON_NS`] of sensor time; what is still unmatched then is a difference (an output
//! one side has and the other not). A restarted perception (its journal starts again at
//! sequence 0) is replayed by a new [`Perception`], its outputs compared with the new process's.

use crate::fields::{first_frame_difference, first_list_difference, FieldDifference};
use crate::recording::{payload, Recorded, INPUT_HORIZON_NS, RECORDING_TAIL_NS};
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::{DetectionList, LidarFrame, LidarPacket};
use ipc_schema::transport::{PublishError, Topic};
use ipc_schema::Message;
use machine_model::config::MachineConfig;
use perception::detect::DetectConfig;
use perception::process::{MaskInput, Outputs, Perception};
use perception::stream::Emit;
use std::collections::VecDeque;

/// A replay that could not run to the end.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PerceptionReplayError {
    /// A recorded payload does not fit its type.
    #[error("{topic} message at {time_s:.3} s (chunk at byte offset {offset}): {reason}")]
    Payload {
        /// Topic.
        topic: String,
        /// Recording time, s.
        time_s: f64,
        /// The chunk's byte offset.
        offset: u64,
        /// What is wrong.
        reason: String,
    },
    /// Journal records are missing.
    #[error("perception's input journal jumps from packet {expected} to {found} at {time_s:.3} s: {} datagrams are not in the recording (the recorder dropped them, or the file is incomplete), so what follows cannot be replayed", found - expected)]
    MissingPackets {
        /// The sequence expected.
        expected: u64,
        /// The sequence found.
        found: u64,
        /// Recording time, s.
        time_s: f64,
    },
    /// The recording starts after perception's first packet.
    #[error("the first journal record of perception in the recording is packet {sequence}: a replay starts from perception's first packet (start the recorder before perception, as the launcher does)")]
    StartsMidRun {
        /// Its sequence.
        sequence: u64,
    },
    /// The recording has perception's outputs but no input journal.
    #[error("the recording holds {outputs} outputs of perception but no `lidar_packets` (perception's input journal): it was made before perception journaled its input, or without that topic")]
    NoJournal {
        /// Outputs seen.
        outputs: u64,
    },
    /// The machine file gives no valid geometry.
    #[error("machine geometry: {0}")]
    Geometry(String),
}

/// Where the replay first differs from the recording.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct OutputDifference {
    /// Sensor time of the message from the first journaled packet, s.
    pub time_s: f64,
    /// Its time of validity, monotonic ns.
    pub time_of_validity_ns: u64,
    /// `detections` or `lidar_cloud`.
    pub topic: String,
    /// Its sequence number (per perception process).
    pub sequence: u64,
    /// The field, with both values.
    #[serde(flatten)]
    pub field: FieldDifference,
}

impl std::fmt::Display for OutputDifference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} at {:.3} s (sequence {}, time of validity {} ns): {} is {} recorded, {} replayed",
            self.topic,
            self.time_s,
            self.sequence,
            self.time_of_validity_ns,
            self.field.field,
            self.field.recorded,
            self.field.replayed
        )
    }
}

/// Compared messages of one topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct TopicComparison {
    /// Pairs compared.
    pub compared: u64,
    /// Of those, identical byte for byte.
    pub identical: u64,
    /// Recorded with no replayed counterpart.
    pub recorded_only: u64,
    /// Replayed with no recorded counterpart (outside a process's stop tail).
    pub replayed_only: u64,
}

impl TopicComparison {
    fn same(&self) -> bool {
        self.identical == self.compared && self.recorded_only == 0 && self.replayed_only == 0
    }
}

/// What a perception replay found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PerceptionReport {
    /// Journaled datagrams replayed.
    pub packets_replayed: u64,
    /// Detection lists.
    pub detections: TopicComparison,
    /// Clouds.
    pub lidar_cloud: TopicComparison,
    /// The first difference, if any.
    pub first_difference: Option<OutputDifference>,
    /// Perception processes seen in the recording (a restart is replayed from its own start).
    pub perception_starts: u32,
    /// Outputs after `--until`, not compared.
    pub outputs_after_until: u64,
    /// Replayed outputs of a process's last 0.5 s that the recording does not hold (stopped
    /// between journaling a packet and publishing its result), not compared.
    pub outputs_at_stop_not_recorded: u64,
    /// Publishes the replay refused as the process would have (validation): not outputs.
    pub refused_publishes: u64,
}

impl PerceptionReport {
    /// Every output compared was identical, none was unmatched, and at least one list was
    /// compared.
    pub fn identical(&self) -> bool {
        self.detections.compared > 0 && self.detections.same() && self.lidar_cloud.same()
    }
}

/// A replayed or recorded output: the process generation it belongs to, and the payload.
struct Output<M> {
    generation: u32,
    msg: Box<M>,
}

/// The outputs the replayed [`Perception`] publishes, stamped and validated as the publisher
/// would (an invalid payload is not an output and does not take a sequence number).
pub struct Collected {
    generation: u32,
    lists: VecDeque<Output<DetectionList>>,
    clouds: VecDeque<Output<LidarFrame>>,
    next_list: u64,
    next_cloud: u64,
    refused: u64,
}

impl std::fmt::Debug for Collected {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Collected({} lists, {} clouds)",
            self.lists.len(),
            self.clouds.len()
        )
    }
}

fn publish_into<M: Topic>(
    queue: &mut VecDeque<Output<M>>,
    generation: u32,
    sequence: &mut u64,
    tov_ns: u64,
    fill: impl FnOnce(&mut M),
) -> Result<(), PublishError> {
    let mut m: Box<M> = bytemuck::allocation::zeroed_box();
    fill(&mut m);
    m.stamp(SourceId::Perception, *sequence, tov_ns, 0);
    m.validate().map_err(|source| PublishError::Invalid {
        service: M::NAME,
        source,
    })?;
    *sequence = sequence.wrapping_add(1);
    queue.push_back(Output { generation, msg: m });
    Ok(())
}

impl Outputs for Collected {
    fn packet(&mut self, _: &[u8], _: u64, _: Option<MaskInput>) -> Result<(), PublishError> {
        Ok(())
    }
    fn detections(
        &mut self,
        tov_ns: u64,
        fill: impl FnOnce(&mut DetectionList),
    ) -> Result<(), PublishError> {
        let r = publish_into(
            &mut self.lists,
            self.generation,
            &mut self.next_list,
            tov_ns,
            fill,
        );
        self.refused += u64::from(r.is_err());
        r
    }
    fn cloud(
        &mut self,
        tov_ns: u64,
        fill: impl FnOnce(&mut LidarFrame),
    ) -> Result<(), PublishError> {
        let r = publish_into(
            &mut self.clouds,
            self.generation,
            &mut self.next_cloud,
            tov_ns,
            fill,
        );
        self.refused += u64::from(r.is_err());
        r
    }
}

/// Recorded outputs of one topic, by process generation (sequence 0 again: a new process).
struct RecordedOutputs<M> {
    queue: VecDeque<Output<M>>,
    generation: u32,
    last_sequence: Option<u64>,
}

impl<M> RecordedOutputs<M> {
    fn new() -> Self {
        Self {
            queue: VecDeque::new(),
            generation: 0,
            last_sequence: None,
        }
    }
    fn push(&mut self, msg: Box<M>, sequence: u64) {
        if self.last_sequence.is_some_and(|s| sequence <= s) {
            self.generation += 1;
        }
        self.last_sequence = Some(sequence);
        self.queue.push_back(Output {
            generation: self.generation,
            msg,
        });
    }
}

/// The replay's state, fed one recorded message at a time.
pub struct PerceptionReplay {
    machine: MachineConfig,
    detect: DetectConfig,
    emit: Emit,
    perception: Option<Perception<Collected>>,
    generation: u32,
    next_packet: u64,
    recorded_lists: RecordedOutputs<DetectionList>,
    recorded_clouds: RecordedOutputs<LidarFrame>,
    /// Sensor time of the first journaled packet, and of the latest one (per generation).
    start_ns: Option<u64>,
    latest_ns: u64,
    generation_end_ns: Vec<u64>,
    until_ns: Option<u64>,
    outputs_seen: u64,
    report: PerceptionReport,
}

impl std::fmt::Debug for PerceptionReplay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PerceptionReplay")
            .field("report", &self.report)
            .finish()
    }
}

impl PerceptionReplay {
    /// A replay with `machine`'s geometry (its mount places the sensor, its links the mask)
    /// and perception's `emit` setting; outputs later than `until_s` after the first packet
    /// are not compared.
    pub fn new(machine: MachineConfig, emit: Emit, until_s: Option<f64>) -> Self {
        Self {
            machine,
            detect: DetectConfig {
                mount: machine.lidar,
                ..DetectConfig::default()
            },
            emit,
            perception: None,
            generation: 0,
            next_packet: 0,
            recorded_lists: RecordedOutputs::new(),
            recorded_clouds: RecordedOutputs::new(),
            start_ns: None,
            latest_ns: 0,
            generation_end_ns: Vec::new(),
            until_ns: until_s.map(|s| (s.max(0.0) * 1e9) as u64),
            outputs_seen: 0,
            report: PerceptionReport {
                packets_replayed: 0,
                detections: TopicComparison::default(),
                lidar_cloud: TopicComparison::default(),
                first_difference: None,
                perception_starts: 0,
                outputs_after_until: 0,
                outputs_at_stop_not_recorded: 0,
                refused_publishes: 0,
            },
        }
    }

    fn time_s(&self, ns: u64) -> f64 {
        ns.saturating_sub(self.start_ns.unwrap_or(ns)) as f64 * 1e-9
    }

    fn after_until(&self, tov_ns: u64) -> bool {
        match (self.until_ns, self.start_ns) {
            (Some(u), Some(s)) => tov_ns > s.saturating_add(u),
            _ => false,
        }
    }

    fn bad_payload(&self, m: &Recorded<'_>, reason: &str) -> PerceptionReplayError {
        PerceptionReplayError::Payload {
            topic: m.topic.to_string(),
            time_s: m.log_time_ns as f64 * 1e-9,
            offset: m.chunk_offset,
            reason: reason.to_string(),
        }
    }

    /// One recorded message (any topic; the replay keeps what perception read and wrote).
    /// `pace(tov_ns)` is called before each datagram is replayed.
    pub fn feed(
        &mut self,
        m: Recorded<'_>,
        pace: &mut dyn FnMut(u64),
    ) -> Result<(), PerceptionReplayError> {
        match m.topic {
            "lidar_packets" => {
                let pkt = payload::<LidarPacket>(m.data)
                    .ok_or_else(|| self.bad_payload(&m, "longer than a LidarPacket"))?;
                self.replay_packet(&pkt, pace)?;
            }
            "detections" => {
                let msg = payload::<DetectionList>(m.data)
                    .ok_or_else(|| self.bad_payload(&m, "longer than a DetectionList"))?;
                self.outputs_seen += 1;
                let seq = msg.header.sequence;
                self.recorded_lists.push(msg, seq);
            }
            "lidar_cloud" => {
                let msg = payload::<LidarFrame>(m.data)
                    .ok_or_else(|| self.bad_payload(&m, "longer than a LidarFrame"))?;
                self.outputs_seen += 1;
                let seq = msg.header.sequence;
                self.recorded_clouds.push(msg, seq);
            }
            _ => return Ok(()),
        }
        if self.perception.is_none() && self.outputs_seen > 64 {
            return Err(PerceptionReplayError::NoJournal {
                outputs: self.outputs_seen,
            });
        }
        self.compare(false);
        Ok(())
    }

    fn replay_packet(
        &mut self,
        pkt: &LidarPacket,
        pace: &mut dyn FnMut(u64),
    ) -> Result<(), PerceptionReplayError> {
        let seq = pkt.header.sequence;
        let tov = pkt.header.time_of_validity_ns;
        let restart = self.perception.is_some() && seq == 0;
        if self.perception.is_none() || restart {
            if seq != 0 {
                return Err(PerceptionReplayError::StartsMidRun { sequence: seq });
            }
            if restart {
                self.generation_end_ns.push(self.latest_ns);
                self.generation += 1;
            }
            let outputs = Collected {
                generation: self.generation,
                lists: self.perception.as_mut().map_or_else(VecDeque::new, |p| {
                    std::mem::take(&mut p.outputs_mut().lists)
                }),
                clouds: self.perception.as_mut().map_or_else(VecDeque::new, |p| {
                    std::mem::take(&mut p.outputs_mut().clouds)
                }),
                next_list: 0,
                next_cloud: 0,
                refused: 0,
            };
            let p = Perception::new(self.detect, self.emit, &self.machine, outputs)
                .map_err(|e| PerceptionReplayError::Geometry(e.to_string()))?;
            self.perception = Some(p);
            self.next_packet = 0;
            self.report.perception_starts += 1;
        } else if seq != self.next_packet {
            return Err(PerceptionReplayError::MissingPackets {
                expected: self.next_packet,
                found: seq,
                time_s: self.time_s(tov),
            });
        }
        self.start_ns.get_or_insert(tov);
        self.latest_ns = tov;
        self.next_packet = seq.wrapping_add(1);
        if self.after_until(tov) {
            return Ok(());
        }
        pace(tov);
        let mask = (pkt.mask_valid == 1).then_some(MaskInput {
            stroke_m: pkt.mask_stroke_m,
            swing_rad: pkt.mask_swing_rad,
        });
        if let Some(p) = self.perception.as_mut() {
            // as the process: a state that gives no envelope keeps the previous mask, and a
            // refused datagram is counted; neither is an output
            let _ = p.set_machine_state(mask);
            let _ = p.on_packet(pkt.datagram(), tov);
            self.report.refused_publishes = p.outputs().refused;
        }
        self.report.packets_replayed += 1;
        Ok(())
    }

    /// The end of a generation the replayed output belongs to (None: the current one).
    fn generation_end(&self, generation: u32) -> Option<u64> {
        self.generation_end_ns.get(generation as usize).copied()
    }

    fn note(&mut self, d: OutputDifference) {
        if self.report.first_difference.is_none() {
            self.report.first_difference = Some(d);
        }
    }

    fn compare(&mut self, at_end: bool) {
        let Some(p) = self.perception.as_mut() else {
            return;
        };
        let mut lists = std::mem::take(&mut p.outputs_mut().lists);
        let mut clouds = std::mem::take(&mut p.outputs_mut().clouds);
        let mut recorded_lists = std::mem::take(&mut self.recorded_lists.queue);
        let mut recorded_clouds = std::mem::take(&mut self.recorded_clouds.queue);
        let mut c = self.report.detections;
        self.compare_topic(
            "detections",
            &mut lists,
            &mut recorded_lists,
            &mut c,
            at_end,
            first_list_difference,
        );
        self.report.detections = c;
        let mut c = self.report.lidar_cloud;
        self.compare_topic(
            "lidar_cloud",
            &mut clouds,
            &mut recorded_clouds,
            &mut c,
            at_end,
            first_frame_difference,
        );
        self.report.lidar_cloud = c;
        self.recorded_lists.queue = recorded_lists;
        self.recorded_clouds.queue = recorded_clouds;
        if let Some(p) = self.perception.as_mut() {
            p.outputs_mut().lists = lists;
            p.outputs_mut().clouds = clouds;
        }
    }

    /// Compares the matched fronts of both queues; an unmatched front older than the horizon
    /// (or any, at the end) is counted.
    fn compare_topic<M: Message>(
        &mut self,
        topic: &str,
        replayed: &mut VecDeque<Output<M>>,
        recorded: &mut VecDeque<Output<M>>,
        counts: &mut TopicComparison,
        at_end: bool,
        differ: fn(&M, &M) -> Option<FieldDifference>,
    ) {
        loop {
            // recorded outputs past --until are not compared
            if let Some(r) = recorded.front() {
                if self.after_until(r.msg.header().time_of_validity_ns) {
                    recorded.pop_front();
                    self.report.outputs_after_until += 1;
                    continue;
                }
            }
            let horizon_passed = |o: &Output<M>| {
                at_end
                    || self
                        .latest_ns
                        .saturating_sub(o.msg.header().time_of_validity_ns)
                        > INPUT_HORIZON_NS
            };
            // which front is unmatched, if either: a newer process's output on the other side
            // means this one's counterpart will not come; else wait for the horizon
            let (replayed_only, recorded_only) = match (replayed.front(), recorded.front()) {
                (Some(a), Some(b)) if a.generation == b.generation => (false, false),
                (Some(a), Some(b)) => (a.generation < b.generation, a.generation > b.generation),
                (Some(a), None) => (horizon_passed(a), false),
                (None, Some(b)) => (false, horizon_passed(b)),
                (None, None) => break,
            };
            if replayed_only {
                let Some(a) = replayed.pop_front() else { break };
                let h = *a.msg.header();
                let end = self.generation_end(a.generation);
                let process_stopped = end.is_some() || at_end;
                let last = end.unwrap_or(self.latest_ns);
                if process_stopped
                    && last.saturating_sub(h.time_of_validity_ns) <= RECORDING_TAIL_NS
                {
                    self.report.outputs_at_stop_not_recorded += 1;
                    continue;
                }
                counts.replayed_only += 1;
                self.note(self.whole_message(topic, &h, "absent", "published"));
                continue;
            }
            if recorded_only {
                let Some(b) = recorded.pop_front() else { break };
                counts.recorded_only += 1;
                self.note(self.whole_message(topic, b.msg.header(), "published", "absent"));
                continue;
            }
            if replayed.is_empty() || recorded.is_empty() {
                // one side is waiting for its counterpart
                break;
            }
            let (Some(mut a), Some(b)) = (replayed.pop_front(), recorded.pop_front()) else {
                break;
            };
            let h = *b.msg.header();
            a.msg.header_mut().publish_time_ns = h.publish_time_ns;
            a.msg.seal();
            counts.compared += 1;
            match differ(&b.msg, &a.msg) {
                None => counts.identical += 1,
                Some(field) => {
                    let d = OutputDifference {
                        time_s: self.time_s(h.time_of_validity_ns),
                        time_of_validity_ns: h.time_of_validity_ns,
                        topic: topic.to_string(),
                        sequence: h.sequence,
                        field,
                    };
                    self.note(d);
                }
            }
        }
    }

    fn whole_message(
        &self,
        topic: &str,
        h: &ipc_schema::Header,
        recorded: &str,
        replayed: &str,
    ) -> OutputDifference {
        OutputDifference {
            time_s: self.time_s(h.time_of_validity_ns),
            time_of_validity_ns: h.time_of_validity_ns,
            topic: topic.to_string(),
            sequence: h.sequence,
            field: FieldDifference {
                field: "(the message)".into(),
                offset: 0,
                recorded: recorded.into(),
                replayed: replayed.into(),
            },
        }
    }

    /// The recording has ended: compares what is left and reports.
    pub fn finish(mut self) -> Result<PerceptionReport, PerceptionReplayError> {
        if self.perception.is_none() && self.outputs_seen > 0 {
            return Err(PerceptionReplayError::NoJournal {
                outputs: self.outputs_seen,
            });
        }
        self.compare(true);
        Ok(self.report)
    }
}

#[cfg(test)]
mod tests {
    //! The comparison machinery on a recording made here: a [`Perception`] (the code under
    //! replay, so these tests check the journal, the alignment and the naming, not perception;
    //! the HIL test compares with the real process) runs the VLP-16 capture of the test data
    //! and writes its journal and outputs as the recorder would.
    use super::*;
    use crate::recording::stream;
    use recorder::sink::{ChannelId, McapSink, SinkOptions};
    use std::io::Cursor;
    use std::ops::ControlFlow;

    const CAPTURE: &[u8] = include_bytes!("../../perception/tests/data/VLP_16_Single.pcap");

    /// Writes what it is given to three raw channels, stamped and sealed as a publisher does.
    struct Recording {
        sink: McapSink<Cursor<Vec<u8>>>,
        channels: [ChannelId; 3],
        sequences: [u64; 3],
        /// (channel, sequence) of a detection list to alter before writing: its frame index.
        alter: Option<(usize, u64)>,
        /// Journal sequences not written.
        skip_packet: Option<u64>,
    }

    impl Recording {
        fn write<M: Message>(&mut self, k: usize, tov: u64, fill: impl FnOnce(&mut M)) {
            let mut m: Box<M> = bytemuck::allocation::zeroed_box();
            fill(&mut m);
            let seq = self.sequences[k];
            self.sequences[k] += 1;
            m.stamp(SourceId::Perception, seq, tov, tov + 1_000);
            let b = bytemuck::bytes_of_mut(m.as_mut());
            if self.alter == Some((k, seq)) && k == 1 {
                let at = core::mem::offset_of!(DetectionList, frame_index);
                b[at] ^= 1;
            }
            m.seal();
            if k == 0 && self.skip_packet == Some(seq) {
                return;
            }
            let used = m.used_len();
            let bytes = &bytemuck::bytes_of(m.as_ref())[..used];
            self.sink
                .write(self.channels[k], tov + 2_000, tov + 1_000, bytes)
                .expect("write");
        }
    }

    impl Outputs for Recording {
        fn packet(
            &mut self,
            datagram: &[u8],
            rx_ns: u64,
            mask: Option<MaskInput>,
        ) -> Result<(), PublishError> {
            self.write::<LidarPacket>(0, rx_ns, |m| {
                perception::process::fill_packet(m, datagram, mask)
            });
            Ok(())
        }
        fn detections(
            &mut self,
            tov_ns: u64,
            fill: impl FnOnce(&mut DetectionList),
        ) -> Result<(), PublishError> {
            self.write(1, tov_ns, fill);
            Ok(())
        }
        fn cloud(
            &mut self,
            tov_ns: u64,
            fill: impl FnOnce(&mut LidarFrame),
        ) -> Result<(), PublishError> {
            self.write(2, tov_ns, fill);
            Ok(())
        }
    }

    fn machine() -> MachineConfig {
        MachineConfig::thesis_default().expect("machine")
    }

    /// The capture through a perception whose mask is set half-way, recorded.
    fn record(alter: Option<(usize, u64)>, skip_packet: Option<u64>) -> Vec<u8> {
        let opts = SinkOptions {
            chunk_span_ns: 100_000_000,
            zstd_level: 1,
        };
        let mut sink = McapSink::create(Cursor::new(Vec::new()), opts).expect("sink");
        let v = ipc_schema::SCHEMA_VERSION;
        let channels = [
            sink.add_raw_channel("lidar_packets", LidarPacket::TYPE_NAME, 1_304, v),
            sink.add_raw_channel("detections", DetectionList::TYPE_NAME, 2_608, v),
            sink.add_raw_channel("lidar_cloud", LidarFrame::TYPE_NAME, 655_416, v),
        ]
        .map(|c| c.expect("channel"));
        let rec = Recording {
            sink,
            channels,
            sequences: [0; 3],
            alter,
            skip_packet,
        };
        let m = machine();
        let cfg = DetectConfig {
            mount: m.lidar,
            ..DetectConfig::default()
        };
        let mut p = Perception::new(cfg, Emit::Packet, &m, rec).expect("perception");
        let mut packets = Vec::new();
        vlp16::source::replay(CAPTURE, vlp16::source::DATA_PORT, |d| {
            packets.push((d.capture_ns, d.payload.to_vec()))
        })
        .expect("capture");
        let half = packets.len() / 2;
        for (k, (t, payload)) in packets.iter().enumerate() {
            if k == half {
                let mask = MaskInput {
                    stroke_m: [0.15, 0.1, 0.12],
                    swing_rad: 0.3,
                };
                p.set_machine_state(Some(mask)).expect("mask");
            }
            let _ = p.on_packet(payload, *t);
        }
        let Recording { sink, .. } = std::mem::replace(
            p.outputs_mut(),
            Recording {
                sink: McapSink::create(Cursor::new(Vec::new()), opts).expect("sink"),
                channels,
                sequences: [0; 3],
                alter: None,
                skip_packet: None,
            },
        );
        sink.finish().expect("finish").into_inner()
    }

    fn replay(file: &[u8]) -> Result<PerceptionReport, PerceptionReplayError> {
        let mut r = PerceptionReplay::new(machine(), Emit::Packet, None);
        let mut failed = None;
        stream(
            file,
            |_, _| {},
            |m| match r.feed(m, &mut |_| {}) {
                Ok(()) => ControlFlow::Continue(()),
                Err(e) => {
                    failed = Some(e);
                    ControlFlow::Break(())
                }
            },
        )
        .expect("stream");
        match failed {
            Some(e) => Err(e),
            None => r.finish(),
        }
    }

    #[test]
    fn the_journal_replays_every_list_and_cloud_byte_for_byte() {
        let report = replay(&record(None, None)).expect("replay");
        assert!(report.identical(), "{report:?}");
        assert!(report.detections.compared > 10, "{report:?}");
        assert!(report.lidar_cloud.compared >= 1, "{report:?}");
        assert_eq!(report.perception_starts, 1);
    }

    #[test]
    fn a_changed_list_is_named_and_a_lost_datagram_is_an_error() {
        let report = replay(&record(Some((1, 40)), None)).expect("replay");
        assert!(!report.identical());
        let d = report.first_difference.expect("a difference");
        assert_eq!((d.topic.as_str(), d.sequence), ("detections", 40), "{d}");
        assert_eq!(d.field.field, "frame_index", "{d}");
        assert_eq!(report.detections.compared - report.detections.identical, 1);
        match replay(&record(None, Some(100))) {
            Err(PerceptionReplayError::MissingPackets {
                expected: 100,
                found: 101,
                ..
            }) => {}
            other => panic!("a lost datagram must stop the replay: {other:?}"),
        }
    }
}
