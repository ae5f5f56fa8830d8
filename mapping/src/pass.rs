//! The mapping process's input side, pure, as safety-core's `SafetyCycle`: one pass reads the
//! CAN bus (every frame into the machine-state decoder, each complete state into the dig
//! tracker) and takes stereo clouds (each judged by the E2E checkers at the clock reading
//! after its take, an accepted one merged, a finished dig returned), and keeps the journal of
//! what it read ([`MappingInputs`]). The process feeds it from iceoryx2 and the bus and
//! publishes the journal; `replay --stage mapping` feeds it the recorded frames and clouds at
//! the journaled times, and compares the map reports ([`fill_report`]). Nothing here reads a
//! clock.
//!
//! The LiDAR clouds (the 5D map's intensity) are not part of it: they change no published
//! output, only the 5D map files.

use crate::dig::{DigConfig, DigReport, DigTracker};
use crate::grid::{ElevationGrid, GridError, GridSpec};
use crate::volume::VolumeError;
use ipc_schema::can::RawFrame;
use ipc_schema::convert::{MachineFrameError, MachineStateDecoder};
use ipc_schema::e2e::{E2eChecker, Rejection, SourceCheckers};
use ipc_schema::msg::{
    DetectionTake, MachineState, MapReport, MappingInputs, StereoCloud, MAP_GRID_SIDE,
};
use ipc_schema::transport::Topic;
use machine_model::config::MachineConfig;
use machine_model::kinematics::KinematicsError;

/// The dig area's grid in the machine frame: 0.5..4.5 m ahead, ±2.5 m across (fits the
/// 128 × 128 cells of a map report at 5 cm... and up to 4 cm).
pub fn dig_area(cell_m: f32) -> Result<GridSpec, GridError> {
    GridSpec::covering(0.5, -2.5, 4.5, 2.5, cell_m)
}

/// The pass could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum PassError {
    /// The grid cell is unusable.
    #[error("elevation grid: {0}")]
    Grid(#[from] GridError),
    /// The dig tracker cannot be built for this machine.
    #[error("dig tracker: {0}")]
    Tracker(#[from] crate::dig::DigTrackerError),
}

/// What a CAN frame did.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameOutcome {
    /// Not a machine-state frame, or the cycle is not complete yet.
    Pending,
    /// It completed this machine state, which the tracker took (or could not use: the error).
    State(MachineState, Result<(), KinematicsError>),
    /// The decoder refused it (CRC, counter, layout).
    Refused(MachineFrameError),
}

/// What a stereo cloud did.
#[derive(Debug)]
pub enum CloudOutcome {
    /// The E2E check or validation refused it.
    Rejected(Rejection),
    /// Merged (or waiting for a dig phase); no dig finished.
    Merged,
    /// It finished a dig: its report, or why its volume could not be computed.
    Dig(Result<DigReport, VolumeError>),
}

/// The mapping process's dig tracker with its machine-state decoder, input checks and journal.
pub struct MappingPass {
    /// The dig tracker (its grid, cumulative volume, filled cells).
    pub tracker: DigTracker,
    decoder: MachineStateDecoder,
    stereo: SourceCheckers,
    cloud: Vec<[f32; 3]>,
    journal: MappingInputs,
    passes: u64,
    read_ns: u64,
}

impl core::fmt::Debug for MappingPass {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "MappingPass(pass {})", self.passes)
    }
}

impl MappingPass {
    /// A pass for `machine` with a grid of `cell_m` cells over [`dig_area`].
    pub fn new(machine: &MachineConfig, cell_m: f32) -> Result<Self, PassError> {
        let q = StereoCloud::QOS;
        Ok(Self {
            tracker: DigTracker::new(machine, dig_area(cell_m)?, DigConfig::default())?,
            decoder: MachineStateDecoder::new(*machine, 2),
            stereo: SourceCheckers::new(E2eChecker::new(q.max_lost, q.max_age_ns)),
            cloud: Vec::with_capacity(ipc_schema::msg::STEREO_CAPACITY),
            journal: bytemuck::Zeroable::zeroed(),
            passes: 0,
            read_ns: 0,
        })
    }

    /// Starts a pass at the clock reading `now_ns` (its CAN frames are stamped with it).
    pub fn begin(&mut self, now_ns: u64) {
        self.journal = bytemuck::Zeroable::zeroed();
        self.journal.pass = self.passes;
        self.journal.can_read.read_ns = now_ns;
        self.read_ns = now_ns;
    }

    /// One CAN frame of the pass's read. Only the machine-state frames count (the journal
    /// holds where in their stream the read began): the others change nothing here, and
    /// frames of several senders can interleave differently for each participant.
    pub fn on_can_frame(&mut self, f: &RawFrame) -> FrameOutcome {
        if !ipc_schema::can::id::is_machine_state(f.id) {
            return FrameOutcome::Pending;
        }
        let r = &mut self.journal.can_read;
        if r.frames == 0 {
            r.first_frame_id = f.id;
            r.first_frame_data = f.data;
        }
        r.frames = r.frames.saturating_add(1);
        match self.decoder.push(f, self.read_ns) {
            Ok(Some(m)) => {
                let used = self.tracker.on_machine_state(&m);
                FrameOutcome::State(m, used)
            }
            Ok(None) => FrameOutcome::Pending,
            Err(e) => FrameOutcome::Refused(e),
        }
    }

    /// The pass's read of the bus ended on an error.
    pub fn on_can_receive_error(&mut self) {
        self.journal.can_read.receive_error = 1;
    }

    /// One stereo cloud taken, judged at `read_ns` (the clock read after the take).
    pub fn on_stereo(&mut self, m: &StereoCloud, read_ns: u64) -> CloudOutcome {
        let n = self.journal.stereo_take_count as usize;
        match self.journal.stereo_takes.get_mut(n) {
            Some(t) => {
                *t = DetectionTake {
                    sequence: m.header.sequence,
                    read_ns,
                };
                self.journal.stereo_take_count += 1;
            }
            None => self.journal.journal_overflow = 1,
        }
        if let Err(e) = self.stereo.classify(m, read_ns).usable() {
            return CloudOutcome::Rejected(e);
        }
        self.cloud.clear();
        self.cloud
            .extend(m.valid_points().iter().map(|p| [p.x_m, p.y_m, p.z_m]));
        match self
            .tracker
            .on_cloud(&self.cloud, m.header.time_of_validity_ns)
        {
            Some(r) => CloudOutcome::Dig(r),
            None => CloudOutcome::Merged,
        }
    }

    /// Taking stereo clouds ended on a subscriber error.
    pub fn on_stereo_receive_error(&mut self) {
        self.journal.stereo_receive_error = 1;
    }

    /// Ends the pass: its journal, if it read anything (a pass that read nothing has none and
    /// does not count).
    pub fn end(&mut self) -> Option<&MappingInputs> {
        let j = &self.journal;
        let read = j.can_read.frames > 0
            || j.can_read.receive_error != 0
            || j.stereo_take_count > 0
            || j.stereo_receive_error != 0
            || j.journal_overflow != 0;
        if !read {
            return None;
        }
        self.passes += 1;
        Some(&self.journal)
    }
}

/// A dig's map report: its volumes, the cumulative volume and the elevation grid's used cells.
pub fn fill_report(r: &mut MapReport, d: &DigReport, cumulative_m3: f64, grid: &ElevationGrid) {
    r.dig_index = d.index;
    r.excavated_volume_m3 = d.volume.volume_m3 as f32;
    if let Some(b) = d.bucket.filter(|b| (0.0..100.0).contains(&b.volume_m3)) {
        r.bucket_volume_m3 = b.volume_m3 as f32;
        r.flags |= MapReport::BUCKET_MEASURED;
    }
    r.cumulative_volume_m3 = cumulative_m3 as f32;
    let s = grid.spec();
    r.grid_origin_x_m = s.origin_m[0];
    r.grid_origin_y_m = s.origin_m[1];
    r.cell_size_m = s.cell_m;
    let (cols, rows) = (s.cols.min(MAP_GRID_SIDE), s.rows.min(MAP_GRID_SIDE));
    r.cols = cols as u16;
    r.rows = rows as u16;
    for row in 0..rows {
        for col in 0..cols {
            if let Some(c) = grid.cell(col, row).filter(|c| c.observed()) {
                let k = row * MAP_GRID_SIDE + col;
                if let Some(e) = r.elevation_m.get_mut(k) {
                    *e = c.mean_m;
                }
                if let Some(w) = r.known.get_mut(k / 32) {
                    *w |= 1 << (k % 32);
                }
            }
        }
    }
}
