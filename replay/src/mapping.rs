//! The mapping stage replayed: after every pass that read something, mapping publishes its
//! input journal on `mapping_inputs` (the pass's clock reading, where in the bus's frame stream
//! its CAN read began and how many frames it took, each stereo cloud it took with the clock
//! reading it was judged at). The replay runs a [`MappingPass`] — the process's own code — on
//! exactly those recorded frames and clouds at exactly those times, and compares each map
//! report it produces with the recorded one, byte for byte (the header's publish stamp taken
//! from the recording). Differences are counted, the largest volume and elevation differences
//! given, and the first is named by time, dig and field.
//!
//! Not replayed: the 5D map (its files are not a published output) and the LiDAR clouds that
//! only feed it.

use crate::fields::{first_report_difference, FieldDifference};
use crate::recording::{
    payload, BySequence, Recorded, INPUT_HORIZON_NS, KEEP_INPUTS_NS, RECORDING_TAIL_NS,
};
use ipc_schema::can::RawFrame;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::{MapReport, MappingInputs, StereoCloud, MAP_GRID_CELLS};
use ipc_schema::Message;
use machine_model::config::MachineConfig;
use mapping::pass::{fill_report, CloudOutcome, MappingPass};
use std::collections::VecDeque;

/// A pass's first frame is looked for among the frames logged no earlier than this before the
/// pass (a pass can wait behind a dig's volume computation; an identical frame, same id and
/// bytes, comes round much later: the frames carry an alive counter and the sensors' readings), ns.
pub const FRAME_MATCH_WINDOW_NS: u64 = 2_000_000_000;

/// A replay that could not run to the end.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MappingReplayError {
    /// A recorded payload does not fit its type.
    #[error("{topic} message (chunk at byte offset {offset}): {reason}")]
    Payload {
        /// Topic.
        topic: String,
        /// The chunk's byte offset.
        offset: u64,
        /// What is wrong.
        reason: String,
    },
    /// An input a pass took is not in the recording.
    #[error("mapping's pass {pass} at {time_s:.3} s took {what}, which is not in the recording (the recorder dropped it, or the file is incomplete): it cannot be replayed")]
    MissingInput {
        /// The pass.
        pass: u64,
        /// Sensor time from the first pass, s.
        time_s: f64,
        /// The input.
        what: String,
    },
    /// Journal entries are missing.
    #[error("mapping's input journal jumps from entry {expected} to {found}: entries are not in the recording, so what follows cannot be replayed")]
    MissingJournal {
        /// The sequence expected.
        expected: u64,
        /// The sequence found.
        found: u64,
    },
    /// The recording starts after mapping's first pass.
    #[error("the first journal entry of mapping in the recording is of pass {pass}: a replay starts from mapping's first pass (start the recorder before mapping, as the launcher does)")]
    StartsMidRun {
        /// Its pass.
        pass: u64,
    },
    /// A pass took more clouds than its journal holds.
    #[error("mapping's pass {pass} says its journal overflowed: it cannot be replayed exactly")]
    JournalOverflow {
        /// The pass.
        pass: u64,
    },
    /// The recording has map reports but no journal.
    #[error("the recording holds mapping's inputs or outputs but no `mapping_inputs` (its input journal): it was made before mapping journaled its input, or without mapping")]
    NoJournal,
    /// The machine file or the grid gives no dig tracker.
    #[error("mapping: {0}")]
    Setup(String),
}

/// Where the replay first differs from the recording.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ReportDifference {
    /// Time of validity of the report from the first pass, s.
    pub time_s: f64,
    /// Its time of validity, monotonic ns.
    pub time_of_validity_ns: u64,
    /// The dig it reports (recorded).
    pub dig_index: u32,
    /// The field, with both values.
    #[serde(flatten)]
    pub field: FieldDifference,
}

impl std::fmt::Display for ReportDifference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "map_report at {:.3} s (dig {}, time of validity {} ns): {} is {} recorded, {} replayed",
            self.time_s,
            self.dig_index,
            self.time_of_validity_ns,
            self.field.field,
            self.field.recorded,
            self.field.replayed
        )
    }
}

/// What a mapping replay found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MappingReport {
    /// Passes replayed.
    pub passes_replayed: u64,
    /// Map reports compared.
    pub reports_compared: u64,
    /// Of those, identical byte for byte.
    pub reports_identical: u64,
    /// Recorded reports the replay did not produce.
    pub recorded_only: u64,
    /// Reports the replay produced that the recording does not hold.
    pub replayed_only: u64,
    /// Largest difference of a dig's excavated volume between recorded and replayed, m³.
    pub largest_volume_difference_m3: f32,
    /// Largest difference of a cell's elevation (cells known in both), m.
    pub largest_elevation_difference_m: f32,
    /// Cells known in one report and not in the other, over all compared reports.
    pub cells_known_in_one_only: u64,
    /// The first difference, if any.
    pub first_difference: Option<ReportDifference>,
    /// Mapping processes seen in the recording (a restart is replayed from its own start).
    pub mapping_starts: u32,
    /// CAN frames in the recording that mapping did not read (before it joined the bus, or
    /// lost from its queue).
    pub frames_not_read: u64,
    /// Journal entries of the recording's last 0.5 s whose inputs it ended without.
    pub passes_at_end_without_inputs: u64,
    /// Passes after `--until`, not replayed.
    pub passes_after_until: u64,
    /// Recorded reports after `--until`, not compared.
    pub reports_after_until: u64,
}

impl MappingReport {
    /// Every report compared was identical, none unmatched, and at least one pass replayed.
    pub fn identical(&self) -> bool {
        self.passes_replayed > 0
            && self.reports_identical == self.reports_compared
            && self.recorded_only == 0
            && self.replayed_only == 0
    }
}

/// The replay's state, fed one recorded message at a time.
pub struct MappingReplay {
    machine: MachineConfig,
    cell_m: f32,
    pass: Option<Box<MappingPass>>,
    generation: u32,
    next_journal: u64,
    frames: VecDeque<(u64, RawFrame)>,
    clouds: BySequence<StereoCloud>,
    pending: VecDeque<(u64, Box<MappingInputs>)>,
    replayed: VecDeque<(u32, Box<MapReport>)>,
    recorded: VecDeque<(u32, Box<MapReport>)>,
    recorded_generation: u32,
    recorded_last_sequence: Option<u64>,
    next_report: u64,
    start_ns: Option<u64>,
    until_ns: Option<u64>,
    latest_log_ns: u64,
    report: MappingReport,
}

impl std::fmt::Debug for MappingReplay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MappingReplay")
            .field("report", &self.report)
            .finish()
    }
}

impl MappingReplay {
    /// A replay with `machine`'s geometry and mapping's grid cell (`mapping run --cell`, 0.05
    /// by default); passes later than `until_s` after the first are not replayed.
    pub fn new(machine: MachineConfig, cell_m: f32, until_s: Option<f64>) -> Self {
        Self {
            machine,
            cell_m,
            pass: None,
            generation: 0,
            next_journal: 0,
            frames: VecDeque::new(),
            clouds: BySequence::default(),
            pending: VecDeque::new(),
            replayed: VecDeque::new(),
            recorded: VecDeque::new(),
            recorded_generation: 0,
            recorded_last_sequence: None,
            next_report: 0,
            start_ns: None,
            until_ns: until_s.map(|s| (s.max(0.0) * 1e9) as u64),
            latest_log_ns: 0,
            report: MappingReport {
                passes_replayed: 0,
                reports_compared: 0,
                reports_identical: 0,
                recorded_only: 0,
                replayed_only: 0,
                largest_volume_difference_m3: 0.0,
                largest_elevation_difference_m: 0.0,
                cells_known_in_one_only: 0,
                first_difference: None,
                mapping_starts: 0,
                frames_not_read: 0,
                passes_at_end_without_inputs: 0,
                passes_after_until: 0,
                reports_after_until: 0,
            },
        }
    }

    fn time_s(&self, ns: u64) -> f64 {
        ns.saturating_sub(self.start_ns.unwrap_or(ns)) as f64 * 1e-9
    }

    fn bad_payload(m: &Recorded<'_>, reason: &str) -> MappingReplayError {
        MappingReplayError::Payload {
            topic: m.topic.to_string(),
            offset: m.chunk_offset,
            reason: reason.to_string(),
        }
    }

    /// One recorded message (any topic; the replay keeps what mapping read and wrote).
    /// `pace(tov_ns)` is called before each pass is replayed.
    pub fn feed(
        &mut self,
        m: Recorded<'_>,
        pace: &mut dyn FnMut(u64),
    ) -> Result<(), MappingReplayError> {
        self.latest_log_ns = self.latest_log_ns.max(m.log_time_ns);
        match m.topic {
            "can" => {
                let f = recorder::sink::parse_can_record(m.data)
                    .ok_or_else(|| Self::bad_payload(&m, "not a CAN record of the recorder"))?;
                // the pass counts the machine-state frames only (one sender: one order)
                if ipc_schema::can::id::is_machine_state(f.id) {
                    self.frames.push_back((m.log_time_ns, f));
                }
            }
            "stereo_cloud" => {
                let msg = payload::<StereoCloud>(m.data)
                    .ok_or_else(|| Self::bad_payload(&m, "longer than a StereoCloud"))?;
                if self.pass.is_none() && self.pending.is_empty() && self.clouds.len() > 64 {
                    // a megabyte each: not kept for a journal that is not coming
                    return Err(MappingReplayError::NoJournal);
                }
                let (seq, publish_ns) = (msg.header.sequence, msg.header.publish_time_ns);
                self.clouds.insert(seq, publish_ns, m.log_time_ns, msg);
            }
            "mapping_inputs" => {
                let j = payload::<MappingInputs>(m.data)
                    .ok_or_else(|| Self::bad_payload(&m, "longer than a MappingInputs"))?;
                self.pending.push_back((m.log_time_ns, j));
            }
            "map_report" => {
                let r = payload::<MapReport>(m.data)
                    .ok_or_else(|| Self::bad_payload(&m, "longer than a MapReport"))?;
                let seq = r.header.sequence;
                let tov = r.header.time_of_validity_ns;
                if let (Some(u), Some(t0)) = (self.until_ns, self.start_ns) {
                    if tov.saturating_sub(t0) > u {
                        self.report.reports_after_until += 1;
                        return Ok(());
                    }
                }
                if self.recorded_last_sequence.is_some_and(|s| seq <= s) {
                    self.recorded_generation += 1;
                }
                self.recorded_last_sequence = Some(seq);
                self.recorded.push_back((self.recorded_generation, r));
            }
            _ => return Ok(()),
        }
        self.replay_ready(false, pace)?;
        self.compare(false);
        Ok(())
    }

    /// The recording has ended: replays what is left and reports.
    pub fn finish(
        mut self,
        pace: &mut dyn FnMut(u64),
    ) -> Result<MappingReport, MappingReplayError> {
        if self.pass.is_none() && self.pending.is_empty() && !self.recorded.is_empty() {
            return Err(MappingReplayError::NoJournal);
        }
        self.replay_ready(true, pace)?;
        self.compare(true);
        Ok(self.report)
    }

    /// Where the pass's frames begin in the queue of recorded frames: the first frame equal to
    /// the one the read began with (id and bytes), logged no earlier than
    /// [`FRAME_MATCH_WINDOW_NS`] before the pass. `Err` names what is not (yet) there.
    fn locate(&self, j: &MappingInputs) -> Result<usize, String> {
        let r = &j.can_read;
        if r.frames == 0 {
            return Ok(0);
        }
        let earliest = r.read_ns.saturating_sub(FRAME_MATCH_WINDOW_NS);
        let k = self
            .frames
            .iter()
            .position(|(log, f)| {
                *log >= earliest && f.id == r.first_frame_id && f.data == r.first_frame_data
            })
            .ok_or_else(|| {
                format!(
                    "the CAN frame {:#05x} {:02x?} (the first of its read)",
                    r.first_frame_id, r.first_frame_data
                )
            })?;
        if k + r.frames as usize > self.frames.len() {
            return Err(format!(
                "{} CAN frames ({} recorded after the first)",
                r.frames,
                self.frames.len() - k
            ));
        }
        Ok(k)
    }

    /// The recorded stereo cloud a take refers to: the latest with that sequence published no
    /// later than it was read.
    fn resolve(&self, sequence: u64, read_ns: u64) -> Option<&StereoCloud> {
        self.clouds.resolve(sequence, read_ns, None)
    }

    fn missing(&self, j: &MappingInputs) -> Option<String> {
        if let Err(what) = self.locate(j) {
            return Some(what);
        }
        j.valid_stereo_takes()
            .iter()
            .find(|t| self.resolve(t.sequence, t.read_ns).is_none())
            .map(|t| {
                format!(
                    "the stereo cloud of sequence {} (read at {} ns)",
                    t.sequence, t.read_ns
                )
            })
    }

    fn replay_ready(
        &mut self,
        end: bool,
        pace: &mut dyn FnMut(u64),
    ) -> Result<(), MappingReplayError> {
        while let Some((log_ns, j)) = self.pending.front() {
            let (log_ns, pass) = (*log_ns, j.pass);
            if let Some(what) = self.missing(j) {
                if end && log_ns.saturating_add(RECORDING_TAIL_NS) >= self.latest_log_ns {
                    self.report.passes_at_end_without_inputs += self.pending.len() as u64;
                    self.pending.clear();
                    return Ok(());
                }
                if end || self.latest_log_ns > log_ns.saturating_add(INPUT_HORIZON_NS) {
                    return Err(MappingReplayError::MissingInput {
                        pass,
                        time_s: self.time_s(j.header.time_of_validity_ns),
                        what,
                    });
                }
                return Ok(());
            }
            let Some((_, j)) = self.pending.pop_front() else {
                break;
            };
            self.replay_one(&j, pace)?;
        }
        Ok(())
    }

    fn replay_one(
        &mut self,
        j: &MappingInputs,
        pace: &mut dyn FnMut(u64),
    ) -> Result<(), MappingReplayError> {
        let seq = j.header.sequence;
        let tov = j.header.time_of_validity_ns;
        if self.pass.is_none() || seq == 0 {
            if j.pass != 0 || seq != 0 {
                return Err(MappingReplayError::StartsMidRun { pass: j.pass });
            }
            if self.pass.is_some() {
                self.generation += 1;
            }
            let p = MappingPass::new(&self.machine, self.cell_m)
                .map_err(|e| MappingReplayError::Setup(e.to_string()))?;
            self.pass = Some(Box::new(p));
            self.next_journal = 0;
            self.next_report = 0;
            self.report.mapping_starts += 1;
        } else if seq != self.next_journal {
            return Err(MappingReplayError::MissingJournal {
                expected: self.next_journal,
                found: seq,
            });
        }
        self.next_journal = seq + 1;
        self.start_ns.get_or_insert(tov);
        if j.journal_overflow != 0 {
            return Err(MappingReplayError::JournalOverflow { pass: j.pass });
        }
        let k = self
            .locate(j)
            .map_err(|what| MappingReplayError::MissingInput {
                pass: j.pass,
                time_s: self.time_s(tov),
                what,
            })?;
        let n = j.can_read.frames as usize;
        let frames: Vec<RawFrame> = self
            .frames
            .iter()
            .skip(k)
            .take(n)
            .map(|(_, f)| *f)
            .collect();
        if n > 0 {
            self.frames.drain(..k + n);
            self.report.frames_not_read += k as u64;
        }
        // every cloud the pass took is there (else the pass cannot be replayed); they are fed
        // from the store below, not copied (a megabyte each)
        if let Some(t) = j
            .valid_stereo_takes()
            .iter()
            .find(|t| self.resolve(t.sequence, t.read_ns).is_none())
        {
            return Err(MappingReplayError::MissingInput {
                pass: j.pass,
                time_s: self.time_s(tov),
                what: format!("the stereo cloud of sequence {}", t.sequence),
            });
        }
        if self
            .until_ns
            .is_some_and(|u| tov.saturating_sub(self.start_ns.unwrap_or(tov)) > u)
        {
            self.report.passes_after_until += 1;
            return Ok(());
        }
        pace(tov);
        let Some(pass) = self.pass.as_mut() else {
            return Ok(());
        };
        pass.begin(j.can_read.read_ns);
        for f in &frames {
            let _ = pass.on_can_frame(f);
        }
        if j.can_read.receive_error != 0 {
            pass.on_can_receive_error();
        }
        let mut digs = Vec::new();
        for t in j.valid_stereo_takes() {
            let Some(c) = self.clouds.resolve(t.sequence, t.read_ns, None) else {
                continue; // checked above
            };
            if let CloudOutcome::Dig(Ok(d)) = pass.on_stereo(c, t.read_ns) {
                digs.push(d);
            }
        }
        if j.stereo_receive_error != 0 {
            pass.on_stereo_receive_error();
        }
        let _ = pass.end();
        for d in &digs {
            let mut r: Box<MapReport> = bytemuck::allocation::zeroed_box();
            fill_report(
                &mut r,
                d,
                pass.tracker.cumulative_m3,
                pass.tracker.current(),
            );
            r.stamp(SourceId::Mapping, self.next_report, tov, 0);
            if r.validate().is_ok() {
                self.next_report += 1;
                self.replayed.push_back((self.generation, r));
            }
        }
        self.report.passes_replayed += 1;
        if self.report.passes_replayed.is_multiple_of(256) {
            let horizon = tov.saturating_sub(KEEP_INPUTS_NS);
            self.clouds.forget_before(horizon);
        }
        Ok(())
    }

    fn note(&mut self, d: ReportDifference) {
        if self.report.first_difference.is_none() {
            self.report.first_difference = Some(d);
        }
    }

    fn whole(&self, r: &MapReport, recorded: &str, replayed: &str) -> ReportDifference {
        ReportDifference {
            time_s: self.time_s(r.header.time_of_validity_ns),
            time_of_validity_ns: r.header.time_of_validity_ns,
            dig_index: r.dig_index,
            field: FieldDifference {
                field: "(the report)".into(),
                offset: 0,
                recorded: recorded.into(),
                replayed: replayed.into(),
            },
        }
    }

    /// Compares the fronts of the same process; an unmatched one (a newer process's report on
    /// the other side, or the recording's end) is counted.
    fn compare(&mut self, at_end: bool) {
        loop {
            let (a, b) = match (self.replayed.front(), self.recorded.front()) {
                (Some(a), Some(b)) => (Some(a.0), Some(b.0)),
                (Some(a), None) => (Some(a.0), None),
                (None, Some(b)) => (None, Some(b.0)),
                (None, None) => break,
            };
            match (a, b) {
                (Some(ga), Some(gb)) if ga == gb => {
                    let (Some((_, mut x)), Some((_, y))) =
                        (self.replayed.pop_front(), self.recorded.pop_front())
                    else {
                        break;
                    };
                    x.header_mut().publish_time_ns = y.header.publish_time_ns;
                    x.seal();
                    self.compare_pair(&y, &x);
                }
                (Some(ga), gb) if at_end || gb.is_some_and(|gb| gb > ga) => {
                    let Some((_, x)) = self.replayed.pop_front() else {
                        break;
                    };
                    self.report.replayed_only += 1;
                    let d = self.whole(&x, "absent", "published");
                    self.note(d);
                }
                (ga, Some(gb)) if at_end || ga.is_some_and(|ga| ga > gb) => {
                    let Some((_, y)) = self.recorded.pop_front() else {
                        break;
                    };
                    self.report.recorded_only += 1;
                    let d = self.whole(&y, "published", "absent");
                    self.note(d);
                }
                _ => break,
            }
        }
    }

    fn compare_pair(&mut self, recorded: &MapReport, replayed: &MapReport) {
        self.report.reports_compared += 1;
        let dv = (recorded.excavated_volume_m3 - replayed.excavated_volume_m3).abs();
        let rep = &mut self.report;
        rep.largest_volume_difference_m3 = rep.largest_volume_difference_m3.max(dv);
        for k in 0..MAP_GRID_CELLS {
            let known = |r: &MapReport| r.known.get(k / 32).is_some_and(|w| w >> (k % 32) & 1 == 1);
            match (known(recorded), known(replayed)) {
                (true, true) => {
                    let (a, b) = (recorded.elevation_m.get(k), replayed.elevation_m.get(k));
                    if let (Some(a), Some(b)) = (a, b) {
                        rep.largest_elevation_difference_m =
                            rep.largest_elevation_difference_m.max((a - b).abs());
                    }
                }
                (false, false) => {}
                _ => rep.cells_known_in_one_only += 1,
            }
        }
        match first_report_difference(recorded, replayed) {
            None => self.report.reports_identical += 1,
            Some(field) => {
                let d = ReportDifference {
                    time_s: self.time_s(recorded.header.time_of_validity_ns),
                    time_of_validity_ns: recorded.header.time_of_validity_ns,
                    dig_index: recorded.dig_index,
                    field,
                };
                self.note(d);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    //! The replay's refusals on recordings made here; that it reproduces the process's reports
    //! is the HIL test's (the real mapping process against its recording).
    use super::*;
    use crate::recording::stream;
    use recorder::sink::{can_record, McapSink, SinkOptions};
    use std::io::Cursor;
    use std::ops::ControlFlow;

    const MS: u64 = 1_000_000;

    /// Journal entries (sequence, pass, frames taken, first frame) and recorded CAN frames.
    fn recording(entries: &[(u64, u64, u32, [u8; 8])], frames: &[[u8; 8]]) -> Vec<u8> {
        let opts = SinkOptions {
            chunk_span_ns: 100 * MS,
            zstd_level: 1,
        };
        let mut sink = McapSink::create(Cursor::new(Vec::new()), opts).expect("sink");
        let v = ipc_schema::SCHEMA_VERSION;
        let j = sink
            .add_raw_channel("mapping_inputs", MappingInputs::TYPE_NAME, 336, v)
            .expect("channel");
        let can = sink.add_can_channel("can", "test").expect("can");
        for (k, data) in frames.iter().enumerate() {
            let t = 1_000 * MS + k as u64 * MS;
            let r = can_record(ipc_schema::can::id::MACHINE_LVDT, 8, data);
            sink.write(can, t, t, &r).expect("write");
        }
        // the recording goes on for 10 s: what is missing is not its tail
        let r = can_record(ipc_schema::can::id::MACHINE_LVDT, 8, &[7; 8]);
        sink.write(can, 10_000 * MS, 10_000 * MS, &r)
            .expect("write");
        for (k, &(seq, pass, n, first)) in entries.iter().enumerate() {
            let mut m: MappingInputs = bytemuck::Zeroable::zeroed();
            let t = 1_000 * MS + 20 * MS * k as u64;
            m.header.sequence = seq;
            m.header.time_of_validity_ns = t;
            m.pass = pass;
            m.can_read.read_ns = t;
            m.can_read.frames = n;
            m.can_read.first_frame_id = ipc_schema::can::id::MACHINE_LVDT;
            m.can_read.first_frame_data = first;
            m.seal();
            let b = &bytemuck::bytes_of(&m)[..m.used_len()];
            sink.write(j, t + MS, t, b).expect("write");
        }
        sink.finish().expect("finish").into_inner()
    }

    fn replay(file: &[u8]) -> Result<MappingReport, MappingReplayError> {
        let machine = MachineConfig::thesis_default().expect("machine");
        let mut r = MappingReplay::new(machine, 0.05, None);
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
            None => r.finish(&mut |_| {}),
        }
    }

    #[test]
    fn missing_frames_a_journal_gap_and_a_late_start_are_refused() {
        let (a, b, c) = ([1u8; 8], [2u8; 8], [3u8; 8]);
        // two passes taking the recorded frames a, b then c: replayed, nothing to compare
        let ok = replay(&recording(&[(0, 0, 2, a), (1, 1, 1, c)], &[a, b, c])).expect("replay");
        assert_eq!((ok.passes_replayed, ok.reports_compared), (2, 0));
        assert_eq!(ok.frames_not_read, 0);
        // the second pass began with a frame the recording does not hold
        match replay(&recording(&[(0, 0, 1, a), (1, 1, 1, [9; 8])], &[a, b, c])) {
            Err(MappingReplayError::MissingInput { pass: 1, what, .. }) => {
                assert!(what.contains("0x100"), "{what}")
            }
            other => panic!("{other:?}"),
        }
        match replay(&recording(&[(0, 0, 1, a), (2, 2, 1, b)], &[a, b, c])) {
            Err(MappingReplayError::MissingJournal {
                expected: 1,
                found: 2,
            }) => {}
            other => panic!("{other:?}"),
        }
        match replay(&recording(&[(5, 5, 1, a)], &[a, b, c])) {
            Err(MappingReplayError::StartsMidRun { pass: 5 }) => {}
            other => panic!("{other:?}"),
        }
    }
}
