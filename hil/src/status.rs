//! The safety status recorder of `hil run`: it subscribes to the safety core's status, the
//! detection lists and the map reports on the run's namespace, prints a progress line every
//! second, and keeps the levels and indices per track over time ([`StatusSummary`]), the
//! stamps of the latency chain and the mapping process's digs.

use crate::latency::{DetRecord, StatusRecord};
use anyhow::Result;
use ipc_schema::msg::{MapReport, SafetyStatus};
use serde::Serialize;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// One track's figures in one status.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Default)]
pub struct TrackSample {
    /// Time since the run's start, s.
    pub t_s: f64,
    /// The status's time of validity (the track's estimate is for it), monotonic ns.
    pub tov_ns: u64,
    /// Track id.
    pub id: u32,
    /// Track state code.
    pub state: u8,
    /// Level code (worst of now and predicted).
    pub level: u8,
    /// Rating code.
    pub rating: u8,
    /// Position, m.
    pub x_m: f32,
    /// m.
    pub y_m: f32,
    /// Velocity, m/s.
    pub vx_m_s: f32,
    /// m/s.
    pub vy_m_s: f32,
    /// Level of a restart of the swing towards it (the restart test).
    pub restart_level: u8,
    /// TTC now, s.
    pub ttc_s: f32,
    /// TTC on the predicted state, s.
    pub ttc_predicted_s: f32,
    /// Warning index.
    pub warning_index: f32,
}

/// One track over the run.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct TrackSummary {
    /// Track id.
    pub id: u32,
    /// First seen, s.
    pub first_s: f64,
    /// Position when first seen, m.
    pub first_xy_m: [f32; 2],
    /// Highest level its evaluation gave (ratings `Rated` and `OutsideWorkingArea`). A track
    /// listed `NotRated` is not evaluated: tentative (SAFE), or listed while an input is
    /// missing, when safety-core gives every track EMERGENCY for the missing input — an input
    /// fault (in the fault episodes), not the object's level.
    pub max_level: u8,
    /// Whether its indices were ever computed (rating `Rated`).
    pub ever_rated: bool,
    /// Smallest TTC on the current state, s (`null`: never closing).
    pub min_ttc_s: Option<f32>,
}

/// What the status recorder saw.
#[derive(Debug, Clone, Default, Serialize)]
pub struct StatusSummary {
    /// Status messages received (accepted).
    pub statuses: u64,
    /// Refused by E2E or validation.
    pub refused: u64,
    /// Highest level now.
    pub max_level: u8,
    /// Highest predicted level.
    pub max_predicted_level: u8,
    /// First status with level now SAFE and predicted EMERGENCY, s (the thesis' narrative:
    /// the approaching worker is EMERGENCY on the predicted state while the current is SAFE).
    pub first_safe_now_emergency_predicted_s: Option<f64>,
    /// First status with predicted level ≥ WARNING, s.
    pub first_predicted_warning_s: Option<f64>,
    /// Most tracks at once.
    pub max_tracks: u32,
    /// Distinct track ids seen.
    pub track_ids: Vec<u32>,
    /// Per track.
    pub per_track: Vec<TrackSummary>,
    /// Per sample, the working areas (t, max, actual, predicted reach, swing), for the plots.
    #[serde(skip)]
    pub areas: Vec<[f32; 5]>,
    /// Per track sample.
    #[serde(skip)]
    pub tracks: Vec<TrackSample>,
    /// Level and predicted level over time `(t, now, predicted)`.
    #[serde(skip)]
    pub levels: Vec<(f64, u8, u8)>,
    /// Every status: time of validity, level, brake, why held, the track blocking a restart,
    /// fault bits.
    #[serde(skip)]
    pub samples: Vec<StatusSample>,
}

/// Tracks are sampled from a status at most this often, ns.
const TRACK_SAMPLE_NS: u64 = 10_000_000;

/// One status, for the evidence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusSample {
    /// Time of validity, monotonic ns.
    pub tov_ns: u64,
    /// Level code.
    pub level: u8,
    /// Brake requested.
    pub brake: bool,
    /// `BrakeHold` code.
    pub brake_hold: u32,
    /// Track a restart would be unsafe towards (0: none).
    pub restart_blocked_by: u32,
    /// Fault bits.
    pub fault_reasons: u32,
}

impl StatusSummary {
    /// Adds one accepted status at `t_s`; `released` says start-up is over.
    pub fn push(&mut self, s: &SafetyStatus, t_s: f64, released: bool) {
        self.statuses += 1;
        self.levels.push((t_s, s.level, s.predicted_level));
        self.samples.push(StatusSample {
            tov_ns: s.header.time_of_validity_ns,
            level: s.level,
            brake: s.brake_request != 0,
            brake_hold: s.brake_hold,
            restart_blocked_by: s.restart_blocked_by,
            fault_reasons: s.fault_reasons,
        });
        let valid = s.valid_tracks();
        // the tracks of a status every 10 ms at most (statuses come at the list rate, several
        // hundred a second), start-up included (the tracking evidence needs when each object
        // was first confirmed)
        let tov = s.header.time_of_validity_ns;
        let due = self
            .tracks
            .last()
            .is_none_or(|t| tov.saturating_sub(t.tov_ns) >= TRACK_SAMPLE_NS);
        let sampled = if due { valid } else { &[] };
        for tr in sampled {
            self.tracks.push(TrackSample {
                t_s,
                tov_ns: s.header.time_of_validity_ns,
                id: tr.id,
                state: tr.state,
                level: tr.level,
                rating: tr.rating,
                x_m: tr.position_m[0],
                y_m: tr.position_m[1],
                vx_m_s: tr.velocity_m_s[0],
                vy_m_s: tr.velocity_m_s[1],
                restart_level: tr.restart_level,
                ttc_s: tr.ttc_s,
                ttc_predicted_s: tr.ttc_predicted_s,
                warning_index: tr.warning_index,
            });
        }
        if !released {
            return;
        }
        self.max_level = self.max_level.max(s.level);
        self.max_predicted_level = self.max_predicted_level.max(s.predicted_level);
        if s.current_level == 0 && s.predicted_level == 2 {
            self.first_safe_now_emergency_predicted_s.get_or_insert(t_s);
        }
        if s.predicted_level >= 1 {
            self.first_predicted_warning_s.get_or_insert(t_s);
        }
        self.max_tracks = self.max_tracks.max(valid.len() as u32);
        let w = &s.working_area;
        self.areas.push([
            t_s as f32,
            w.max_reach_m,
            w.actual_reach_m,
            w.predicted_reach_m,
            w.swing_rad,
        ]);
        for tr in valid {
            if !self.track_ids.contains(&tr.id) {
                self.track_ids.push(tr.id);
                self.per_track.push(TrackSummary {
                    id: tr.id,
                    first_s: t_s,
                    first_xy_m: [tr.position_m[0], tr.position_m[1]],
                    max_level: 0,
                    ever_rated: false,
                    min_ttc_s: None,
                });
            }
            if let Some(p) = self.per_track.iter_mut().find(|p| p.id == tr.id) {
                if tr.rating != ipc_schema::msg::Rating::NotRated as u8 {
                    p.max_level = p.max_level.max(tr.level);
                }
                p.ever_rated |= tr.rating == ipc_schema::msg::Rating::Rated as u8;
                if tr.ttc_s.is_finite() {
                    p.min_ttc_s = Some(p.min_ttc_s.map_or(tr.ttc_s, |m| m.min(tr.ttc_s)));
                }
            }
        }
    }

    /// Writes `tracks.csv`.
    pub fn write_tracks_csv(&self, path: &Path) -> std::io::Result<()> {
        let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(
            f,
            "t_s,id,state,level,rating,x_m,y_m,ttc_s,ttc_predicted_s,warning_index"
        )?;
        for t in &self.tracks {
            writeln!(
                f,
                "{:.3},{},{},{},{},{:.3},{:.3},{},{},{}",
                t.t_s,
                t.id,
                t.state,
                t.level,
                t.rating,
                t.x_m,
                t.y_m,
                t.ttc_s,
                t.ttc_predicted_s,
                t.warning_index
            )?;
        }
        f.flush()
    }
}

const LEVELS: [&str; 3] = ["SAFE", "WARNING", "EMERGENCY"];

fn level_name(l: u8) -> &'static str {
    LEVELS.get(usize::from(l)).copied().unwrap_or("?")
}

/// One dig as the mapping process reported it (`map_report`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MappingDig {
    /// Dig index (1, 2, …).
    pub dig: u32,
    /// Excavated (ground) volume the mapping process measured, m³.
    pub excavated_m3: f32,
    /// Its cumulative volume, m³.
    pub cumulative_m3: f32,
    /// The soil it measured in the lifted bucket, m³ (None: not measured).
    pub bucket_m3: Option<f32>,
}

/// What the recorder collected.
#[derive(Debug)]
pub struct Recorded {
    /// Levels and indices over time.
    pub summary: StatusSummary,
    /// Map reports, one per dig.
    pub digs: Vec<MappingDig>,
    /// The detection lists' stamps.
    pub dets: Vec<DetRecord>,
    /// The statuses' stamps.
    pub statuses: Vec<StatusRecord>,
}

/// Records the safety status (and the detection lists' stamps) until `done`; prints a progress
/// line every second.
pub fn record(namespace: &str, done: &AtomicBool, duration_s: f64) -> Result<Recorded> {
    let ipc = ipc_schema::transport::Ipc::open("hil-run", namespace)?;
    let sub = ipc_schema::transport::safety_status(&ipc)?.subscriber()?;
    let det_sub = ipc_schema::transport::detections(&ipc)?.subscriber()?;
    let map_sub = ipc_schema::transport::map_report(&ipc)?.subscriber()?;
    let mut digs = Vec::new();
    let mut dets: Vec<DetRecord> = Vec::new();
    let mut statuses: Vec<StatusRecord> = Vec::new();
    let mut sum = StatusSummary::default();
    let start = Instant::now();
    let mut released = false;
    let mut next_print = 1.0;
    let mut last = (0u8, 0u8, 0u32, 0u8, 0u8);
    while !done.load(Ordering::Relaxed) {
        sub.wait(Duration::from_millis(50));
        loop {
            match sub.receive(ipc_schema::clock::monotonic_ns()) {
                Ok(Some(d)) => match d.accepted() {
                    Ok(s) => {
                        let t = start.elapsed().as_secs_f64();
                        released |= s.brake_request == 0;
                        sum.push(s, t, released);
                        statuses.push(StatusRecord {
                            cycle: s.cycle,
                            det_tov_ns: s.detections_tov_ns,
                            det_rx_ns: s.detections_rx_ns,
                            brake_written_ns: s.brake_written_ns,
                        });
                        last = (
                            s.level,
                            s.predicted_level,
                            s.track_count,
                            s.brake_request,
                            s.current_level,
                        );
                    }
                    Err(_) => sum.refused += 1,
                },
                Ok(None) => break,
                Err(_) => {
                    sum.refused += 1;
                    break;
                }
            }
        }
        while let Ok(Some(d)) = det_sub.receive(ipc_schema::clock::monotonic_ns()) {
            if let Ok(m) = d.accepted() {
                dets.push(DetRecord {
                    tov_ns: m.header.time_of_validity_ns,
                    publish_ns: m.header.publish_time_ns,
                    boxes: m
                        .valid_boxes()
                        .iter()
                        .map(|b| (b.x_m, b.y_m, b.time_of_validity_ns))
                        .collect(),
                });
            }
        }
        while let Ok(Some(d)) = map_sub.receive(ipc_schema::clock::monotonic_ns()) {
            if let Ok(m) = d.accepted() {
                digs.push(MappingDig {
                    dig: m.dig_index,
                    excavated_m3: m.excavated_volume_m3,
                    cumulative_m3: m.cumulative_volume_m3,
                    bucket_m3: (m.flags & MapReport::BUCKET_MEASURED != 0)
                        .then_some(m.bucket_volume_m3),
                });
            }
        }
        let t = start.elapsed().as_secs_f64();
        if t >= next_print {
            next_print += 1.0;
            eprintln!(
                "hil: t = {t:5.1} / {duration_s:.0} s   level {:9} (current {:9} predicted {:9}) tracks {:2}  brake {}",
                level_name(last.0),
                level_name(last.4),
                level_name(last.1),
                last.2,
                if last.3 != 0 { "ON" } else { "off" }
            );
        }
    }
    Ok(Recorded {
        summary: sum,
        digs,
        dets,
        statuses,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::msg::{Rating, SafetyStatus};

    fn status(rating: Rating, level: u8) -> SafetyStatus {
        let mut s: SafetyStatus = bytemuck::Zeroable::zeroed();
        s.track_count = 1;
        s.tracks[0].id = 7;
        s.tracks[0].rating = rating as u8;
        s.tracks[0].level = level;
        s.level = level;
        s
    }

    #[test]
    fn a_track_listed_unrated_for_a_missing_input_keeps_its_evaluated_level() {
        let mut sum = StatusSummary::default();
        // listed while the machine state is missing: EMERGENCY for the input, not the object
        sum.push(&status(Rating::NotRated, 2), 1.0, true);
        assert_eq!(sum.per_track[0].max_level, 0);
        // evaluated outside the working area: SAFE; then rated at WARNING
        sum.push(&status(Rating::OutsideWorkingArea, 0), 1.1, true);
        assert_eq!(sum.per_track[0].max_level, 0);
        sum.push(&status(Rating::Rated, 1), 1.2, true);
        assert_eq!(sum.per_track[0].max_level, 1);
        assert!(sum.per_track[0].ever_rated);
        // the run's own level counts every frame, the input fault's EMERGENCY included
        assert_eq!(sum.max_level, 2);
    }
}
