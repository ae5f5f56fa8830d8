//! Topic payloads. Every type is `#[repr(C)]`, `Pod` (the derive proves at compile time that
//! there is no padding), self-contained (fixed-capacity arrays, no pointers) and starts with the
//! E2E [`Header`]. Sizes and field offsets are pinned by `tests::layout`; the message table of
//! `docs/ipc-schema.md` states them too. Frames: sensor frame is the VLP-16's (x forward, y
//! left, z up, azimuth 0 along +x); machine frame has its origin on the swing axis at ground
//! level, x along the undercarriage forward, z up.

use crate::e2e::{Header, Message, SourceId};
use crate::validate::{self, ValidationError};
use bytemuck::{Pod, Zeroable};
use core::mem::{offset_of, size_of};

#[cfg(feature = "zero-copy")]
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Points in one [`LidarFrame`]: a VLP-16 revolution is 28,800 firings at 10 Hz.
pub const LIDAR_FRAME_CAPACITY: usize = 32_768;
/// Boxes in one [`DetectionList`].
pub const DETECTION_CAPACITY: usize = 64;
/// Tracks in one [`SafetyStatus`].
pub const TRACK_CAPACITY: usize = 64;
/// Points in one [`StereoCloud`] (the dig-area crop of a ZED depth image).
pub const STEREO_CAPACITY: usize = 65_536;
/// Rows and columns of the elevation grid in a [`MapReport`].
pub const MAP_GRID_SIDE: usize = 128;
/// Cells of the elevation grid.
pub const MAP_GRID_CELLS: usize = MAP_GRID_SIDE * MAP_GRID_SIDE;

/// Largest coordinate magnitude accepted anywhere (VLP-16 range 100 m plus mounting offsets).
pub const MAX_COORD_M: f32 = 200.0;

macro_rules! message {
    ($t:ty, $name:literal, $producers:expr) => {
        impl Message for $t {
            const TYPE_NAME: &'static str = $name;
            const PRODUCERS: &'static [SourceId] = $producers;
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
            fn used_len(&self) -> usize {
                self.used_bytes().min(size_of::<Self>())
            }
            fn validate(&self) -> Result<(), ValidationError> {
                self.check()
            }
        }
    };
}

/// The stack's processes, the producers of the topics every process publishes on (heartbeats,
/// log lines). A test harness (`SourceId::Test`) and an unset source are none of them.
pub const STACK_PROCESSES: &[SourceId] = &[
    SourceId::Perception,
    SourceId::SafetyCore,
    SourceId::Mapping,
    SourceId::StereoDriver,
    SourceId::Hil,
    SourceId::Recorder,
];

macro_rules! code_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $n:literal),+ $(,)? }) => {
        $(#[$m])*
        #[repr(u8)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
        pub enum $name { $($(#[$vm])* $v = $n),+ }
        impl TryFrom<u8> for $name {
            type Error = u8;
            fn try_from(v: u8) -> Result<Self, u8> {
                match v { $($n => Ok(Self::$v),)+ other => Err(other) }
            }
        }
    };
}

// ---------------------------------------------------------------------------------------------
// LiDAR cloud

/// One LiDAR return (20 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::LidarPoint"))]
pub struct LidarPoint {
    /// Position in the frame given by [`LidarFrame::frame`], m.
    pub x_m: f32,
    /// m.
    pub y_m: f32,
    /// m.
    pub z_m: f32,
    /// Firing time after the frame's time of validity, ns.
    pub time_offset_ns: u32,
    /// Calibrated reflectivity 0-255.
    pub intensity: u8,
    /// Laser ring 0-15 (VLP-16: 0 is the lowest beam, −15°).
    pub ring: u8,
    /// Reserved, 0.
    pub _reserved: [u8; 2],
}

code_enum!(
    /// Which part of a revolution a [`LidarFrame`] holds.
    FrameKind {
        /// A whole revolution of the sweep.
        Revolution = 0,
        /// A sector of it.
        Sector = 1,
    }
);
code_enum!(
    /// Coordinate frame of points.
    CoordFrame {
        /// The VLP-16's frame (x forward, y left, z up, azimuth 0 along +x).
        Sensor = 0,
        /// The machine frame (origin on the swing axis at ground level, x forward).
        Machine = 1,
    }
);

/// A LiDAR point cloud: one revolution or one sector (655,416 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::LidarFrame"))]
pub struct LidarFrame {
    /// E2E header; time of validity = first firing of the frame.
    pub header: Header,
    /// Revolution counter of the sensor stream.
    pub revolution: u32,
    /// Valid entries in `points`.
    pub point_count: u32,
    /// Azimuth of the first firing, rad, 0..2π.
    pub start_azimuth_rad: f32,
    /// Azimuth of the last firing, rad, 0..2π.
    pub end_azimuth_rad: f32,
    /// [`FrameKind`] code.
    pub kind: u8,
    /// [`CoordFrame`] code.
    pub frame: u8,
    /// Factory byte "return mode" of the sensor (0x37 strongest, 0x38 last, 0x39 dual).
    pub return_mode: u8,
    /// Factory byte "product id" (0x22 VLP-16).
    pub product_id: u8,
    /// Reserved, 0.
    pub _reserved: u32,
    /// Points; only `..point_count` are valid.
    pub points: [LidarPoint; LIDAR_FRAME_CAPACITY],
}
message!(LidarFrame, "exc::v6::LidarFrame", &[SourceId::Perception]);

impl LidarFrame {
    /// The valid entries of `points`: the first `point_count`, never more than the array holds
    /// (a corrupt count gives the whole array, which validation refuses).
    pub fn valid_points(&self) -> &[LidarPoint] {
        let n = (self.point_count as usize).min(self.points.len());
        self.points.get(..n).unwrap_or(&[])
    }
    fn used_bytes(&self) -> usize {
        offset_of!(Self, points)
            + (self.point_count as usize).min(LIDAR_FRAME_CAPACITY) * size_of::<LidarPoint>()
    }
    fn check(&self) -> Result<(), ValidationError> {
        let n = validate::count("point_count", self.point_count, LIDAR_FRAME_CAPACITY)?;
        validate::code::<FrameKind>("kind", self.kind)?;
        validate::code::<CoordFrame>("frame", self.frame)?;
        let tau = core::f32::consts::TAU;
        validate::in_range("start_azimuth_rad", 0, self.start_azimuth_rad, 0.0, tau)?;
        validate::in_range("end_azimuth_rad", 0, self.end_azimuth_rad, 0.0, tau)?;
        for (i, p) in self.points.iter().take(n).enumerate() {
            validate::in_range("points.x_m", i, p.x_m, -MAX_COORD_M, MAX_COORD_M)?;
            validate::in_range("points.y_m", i, p.y_m, -MAX_COORD_M, MAX_COORD_M)?;
            validate::in_range("points.z_m", i, p.z_m, -MAX_COORD_M, MAX_COORD_M)?;
            if p.ring >= 128 {
                return Err(ValidationError::OutOfRange {
                    field: "points.ring",
                    index: i as u32,
                    value: f64::from(p.ring),
                    min: 0.0,
                    max: 127.0,
                });
            }
            if p.time_offset_ns > 1_000_000_000 {
                return Err(ValidationError::OutOfRange {
                    field: "points.time_offset_ns",
                    index: i as u32,
                    value: f64::from(p.time_offset_ns),
                    min: 0.0,
                    max: 1e9,
                });
            }
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// LiDAR packets (perception's input journal)

/// Bytes of a datagram a [`LidarPacket`] keeps (a VLP-16 data packet is 1,206).
pub const LIDAR_PACKET_CAPACITY: usize = 1_248;

/// One datagram perception processed, as it processed it (1,304 bytes): the bytes, the clock
/// reading it was processed at and the machine state its machine mask was built from. The
/// input journal a replay of perception re-runs (in the manner of a ROS `velodyne_packets`
/// topic); perception publishes one per datagram, before processing it.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::LidarPacket"))]
pub struct LidarPacket {
    /// E2E header; time of validity = the clock reading perception processed the datagram at
    /// (its receive time for the streaming detector).
    pub header: Header,
    /// Bytes received; above [`LIDAR_PACKET_CAPACITY`] only the first that many are kept (such
    /// a datagram is no VLP-16 packet, and perception refuses it for its length).
    pub datagram_len: u32,
    /// 1: the machine's own points were removed with the envelope at `mask_stroke_m` and
    /// `mask_swing_rad`; 0: no machine state was fresh, nothing was removed.
    pub mask_valid: u8,
    /// Reserved, 0.
    pub _reserved: [u8; 3],
    /// Cylinder strokes the mask was built from, m.
    pub mask_stroke_m: [f32; 3],
    /// Swing angle the mask was built from, rad.
    pub mask_swing_rad: f32,
    /// The datagram's bytes; only `..min(datagram_len, capacity)` are valid.
    pub payload: [u8; LIDAR_PACKET_CAPACITY],
}
message!(LidarPacket, "exc::v6::LidarPacket", &[SourceId::Perception]);

impl LidarPacket {
    /// The datagram's bytes kept.
    pub fn datagram(&self) -> &[u8] {
        let n = (self.datagram_len as usize).min(LIDAR_PACKET_CAPACITY);
        self.payload.get(..n).unwrap_or(&[])
    }
    fn used_bytes(&self) -> usize {
        offset_of!(Self, payload) + (self.datagram_len as usize).min(LIDAR_PACKET_CAPACITY)
    }
    fn check(&self) -> Result<(), ValidationError> {
        if self.mask_valid > 1 {
            return Err(ValidationError::InvalidCode {
                field: "mask_valid",
                value: u32::from(self.mask_valid),
            });
        }
        if self.mask_valid == 1 {
            for (i, s) in self.mask_stroke_m.iter().enumerate() {
                validate::in_range("mask_stroke_m", i, *s, 0.0, MAX_STROKE_M)?;
            }
            let tau = core::f32::consts::TAU;
            validate::in_range("mask_swing_rad", 0, self.mask_swing_rad, 0.0, tau)?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Detections

/// One axis-aligned (or yaw-oriented) box `[x y z l w h]` (thesis 4.2.3) with its own time of
/// validity, 40 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::Detection"))]
pub struct Detection {
    /// Box centre in the machine frame, m.
    pub x_m: f32,
    /// m.
    pub y_m: f32,
    /// m.
    pub z_m: f32,
    /// Extent along x (or along the yaw direction), m.
    pub l_m: f32,
    /// Extent along y, m.
    pub w_m: f32,
    /// Extent along z, m.
    pub h_m: f32,
    /// Points in the cluster.
    pub point_count: u32,
    /// Box yaw about z, rad (0 for axis-aligned boxes).
    pub yaw_rad: f32,
    /// When the object was where the box says (CLOCK_MONOTONIC, ns): the middle of the firing
    /// times of the cluster's first and last points (the box is the extent of its points, so its
    /// centre is where the sweep was half-way across it). Never later than the list's time of
    /// validity.
    pub time_of_validity_ns: u64,
}

/// Oldest a box may be relative to its list's time of validity, ns (a cluster spans at most one
/// revolution; 1 s allows 5 Hz sensors and more).
pub const MAX_BOX_AGE_NS: u64 = 1_000_000_000;

/// Boxes of the part of the sweep that the list covers (2,608 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::DetectionList"))]
pub struct DetectionList {
    /// E2E header; time of validity = the firing time of the newest return examined: every
    /// object the sweep had passed by then is in this list or an earlier one (the list says
    /// "the scene was looked at up to here", also when it holds no box).
    pub header: Header,
    /// Emission counter of the producer (per packet step, sector or revolution).
    pub frame_index: u32,
    /// Valid entries in `boxes`.
    pub count: u32,
    /// Boxes that closed in this emission but did not fit: the nearest to the machine are
    /// kept, this many farther ones were dropped. Non-zero means some objects go unreported;
    /// safety-core brakes on it (`fault::DETECTIONS_OVERFLOW`).
    pub overflow_count: u32,
    /// Reserved, 0.
    pub _reserved: u32,
    /// Boxes; only `..count` are valid, nearest to the machine first when the list is full.
    pub boxes: [Detection; DETECTION_CAPACITY],
}
message!(
    DetectionList,
    "exc::v6::DetectionList",
    &[SourceId::Perception]
);

/// Largest box side accepted, m (larger than any site vehicle).
pub const MAX_BOX_SIDE_M: f32 = 50.0;

impl DetectionList {
    /// The valid entries of `boxes`: the first `count`, never more than the array holds
    /// (a corrupt count gives the whole array, which validation refuses).
    pub fn valid_boxes(&self) -> &[Detection] {
        let n = (self.count as usize).min(self.boxes.len());
        self.boxes.get(..n).unwrap_or(&[])
    }
    fn used_bytes(&self) -> usize {
        offset_of!(Self, boxes)
            + (self.count as usize).min(DETECTION_CAPACITY) * size_of::<Detection>()
    }
    fn check(&self) -> Result<(), ValidationError> {
        let n = validate::count("count", self.count, DETECTION_CAPACITY)?;
        if self.overflow_count > 0 && n < DETECTION_CAPACITY {
            // boxes dropped while there was room: the producer's ranking is broken
            return Err(ValidationError::OutOfRange {
                field: "overflow_count",
                index: 0,
                value: f64::from(self.overflow_count),
                min: 0.0,
                max: 0.0,
            });
        }
        let tov = self.header.time_of_validity_ns;
        for (i, b) in self.boxes.iter().take(n).enumerate() {
            if b.time_of_validity_ns > tov
                || tov.saturating_sub(b.time_of_validity_ns) > MAX_BOX_AGE_NS
            {
                return Err(ValidationError::OutOfRange {
                    field: "boxes.time_of_validity_ns",
                    index: i as u32,
                    value: b.time_of_validity_ns as f64,
                    min: tov.saturating_sub(MAX_BOX_AGE_NS) as f64,
                    max: tov as f64,
                });
            }
            validate::in_range("boxes.x_m", i, b.x_m, -MAX_COORD_M, MAX_COORD_M)?;
            validate::in_range("boxes.y_m", i, b.y_m, -MAX_COORD_M, MAX_COORD_M)?;
            validate::in_range("boxes.z_m", i, b.z_m, -MAX_COORD_M, MAX_COORD_M)?;
            validate::in_range("boxes.l_m", i, b.l_m, 0.0, MAX_BOX_SIDE_M)?;
            validate::in_range("boxes.w_m", i, b.w_m, 0.0, MAX_BOX_SIDE_M)?;
            validate::in_range("boxes.h_m", i, b.h_m, 0.0, MAX_BOX_SIDE_M)?;
            let pi = core::f32::consts::PI;
            validate::in_range("boxes.yaw_rad", i, b.yaw_rad, -pi, pi)?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Machine state

/// Index of a link in the per-link arrays of [`MachineState`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// Boom (index 0).
    Boom = 0,
    /// Arm (index 1).
    Arm = 1,
    /// Bucket (index 2).
    Bucket = 2,
}

/// Largest cylinder pressure accepted, Pa (the BSP00H6 transmitters' 600 bar).
pub const MAX_PRESSURE_PA: f32 = 600.0e5;
/// Largest cylinder stroke accepted, m (the BTL LVDTs' 500 mm measurement length).
pub const MAX_STROKE_M: f32 = 0.5;
/// Largest cylinder force magnitude accepted, N.
pub const MAX_FORCE_N: f32 = 1.0e7;
/// Largest swing rate magnitude accepted, rad/s.
pub const MAX_SWING_RATE_RAD_S: f32 = 10.0;

/// Decoded machine sensors of one 10 ms ECU cycle (96 bytes). Arrays are indexed by [`Link`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::MachineState"))]
pub struct MachineState {
    /// E2E header; time of validity = reception of the cycle's first CAN frame.
    pub header: Header,
    /// Cylinder strokes (eq. 3-1), m.
    pub stroke_m: [f32; 3],
    /// Head-side pressures, Pa.
    pub head_pressure_pa: [f32; 3],
    /// Rod-side pressures, Pa.
    pub rod_pressure_pa: [f32; 3],
    /// Net cylinder forces `P_H·A_H − P_R·A_R` (eq. 3-2), N.
    pub cylinder_force_n: [f32; 3],
    /// Swing (yaw) angle of the upper body, rad, 0..2π.
    pub swing_rad: f32,
    /// Swing rate estimated by the receiver from consecutive angles, rad/s.
    pub swing_rate_rad_s: f32,
    /// ECU status bits ([`crate::can::EcuStatus`]).
    pub ecu_status: u32,
    /// The 4-bit alive counter of the cycle's frames.
    pub alive_counter: u32,
}
message!(MachineState, "exc::v6::MachineState", &[SourceId::Hil]);

impl MachineState {
    fn used_bytes(&self) -> usize {
        size_of::<Self>()
    }
    fn check(&self) -> Result<(), ValidationError> {
        for i in 0..3 {
            let s = self.stroke_m.get(i).copied().unwrap_or(f32::NAN);
            validate::in_range("stroke_m", i, s, 0.0, MAX_STROKE_M)?;
            let p = self.head_pressure_pa.get(i).copied().unwrap_or(f32::NAN);
            validate::in_range("head_pressure_pa", i, p, 0.0, MAX_PRESSURE_PA)?;
            let p = self.rod_pressure_pa.get(i).copied().unwrap_or(f32::NAN);
            validate::in_range("rod_pressure_pa", i, p, 0.0, MAX_PRESSURE_PA)?;
            let f = self.cylinder_force_n.get(i).copied().unwrap_or(f32::NAN);
            validate::in_range("cylinder_force_n", i, f, -MAX_FORCE_N, MAX_FORCE_N)?;
        }
        validate::in_range("swing_rad", 0, self.swing_rad, 0.0, core::f32::consts::TAU)?;
        validate::in_range(
            "swing_rate_rad_s",
            0,
            self.swing_rate_rad_s,
            -MAX_SWING_RATE_RAD_S,
            MAX_SWING_RATE_RAD_S,
        )?;
        if self.alive_counter > 15 {
            return Err(ValidationError::OutOfRange {
                field: "alive_counter",
                index: 0,
                value: f64::from(self.alive_counter),
                min: 0.0,
                max: 15.0,
            });
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Safety status

code_enum!(
    /// Safety level (thesis 4.5), ordered so that `max` gives the worst.
    SafetyLevel {
        /// No hazard: the swing may move.
        Safe = 0,
        /// A hazard is near: warn the operator.
        Warning = 1,
        /// Collision imminent, or an input fault: brake.
        Emergency = 2,
    }
);
code_enum!(
    /// Life cycle of a track (thesis 4.3.2: confirm after M of N, delete after K misses).
    TrackState {
        /// Seen, not yet confirmed (never rated).
        Tentative = 0,
        /// Confirmed by hits in enough passes of the sweep.
        Confirmed = 1,
        /// Confirmed, but unseen for more than 1.5 LiDAR periods (predicted until deleted).
        Coasting = 2,
    }
);
code_enum!(
    /// Whether the safety indices of a track mean anything.
    Rating {
        /// TTC and warning index computed.
        Rated = 0,
        /// Radially outside the predicted working area: the swing cannot reach it.
        OutsideWorkingArea = 1,
        /// Not confirmed yet.
        NotRated = 2,
    }
);

code_enum!(
    /// Why the brake is held (the release rule of safety-core's `decision` module).
    BrakeHold {
        /// Not held: the level is below EMERGENCY.
        None = 0,
        /// An input fault (the fault bits say which).
        Fault = 1,
        /// The detection input has not been good for the confirmation window yet.
        InputsSettling = 2,
        /// A hazard was EMERGENCY less than the release hold ago.
        HazardHold = 3,
        /// A restart of the swing towards a confirmed track would be EMERGENCY.
        RestartUnsafe = 4,
    }
);

/// Why safety-core requests BRAKE although no track demands it (bits of
/// [`SafetyStatus::fault_reasons`]); 0 when every input is good.
pub mod fault {
    /// No detections received yet, or older than allowed.
    pub const DETECTIONS_STALE: u32 = 1 << 0;
    /// No machine state received yet, or older than allowed.
    pub const MACHINE_STATE_STALE: u32 = 1 << 1;
    /// A detection message failed its E2E check.
    pub const DETECTIONS_E2E: u32 = 1 << 2;
    /// A machine-state frame failed its CRC or alive-counter check.
    pub const MACHINE_STATE_E2E: u32 = 1 << 3;
    /// An input carried a value that is not finite or out of range.
    pub const INPUT_INVALID: u32 = 1 << 4;
    /// The hazard analysis is not available in this build (fails towards BRAKE).
    pub const NO_ANALYSIS: u32 = 1 << 5;
    /// The CAN bus refused a frame.
    pub const CAN_TX: u32 = 1 << 6;
    /// More objects than the track capacity: some cannot be rated.
    pub const TRACK_CAPACITY: u32 = 1 << 7;
    /// Perception dropped boxes that did not fit a detection list: objects went unreported.
    pub const DETECTIONS_OVERFLOW: u32 = 1 << 8;
    /// A cylinder's stroke reading changed faster than the cylinder can move (a transducer
    /// fault, e.g. a broken LVDT wire): latched until the safety core restarts.
    pub const MACHINE_STATE_IMPLAUSIBLE: u32 = 1 << 9;
    /// J1939 profile: no valid machine reply (ISO/TS 21815-2) within `reply_timeout_s`.
    pub const MACHINE_REPLY_STALE: u32 = 1 << 10;
    /// J1939 profile: the operator's lever (BJM1) is stale, in error or not available.
    pub const LEVER_UNAVAILABLE: u32 = 1 << 11;
    /// J1939 profile: the stack holds no address (claiming, or it cannot claim one): it may
    /// not send its command, and the machine is in its safe state.
    pub const ADDRESS_LOST: u32 = 1 << 12;
    /// Every defined bit.
    pub const ALL: u32 = (1 << 13) - 1;
}

/// One track as rated by safety-core (64 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::TrackStatus"))]
pub struct TrackStatus {
    /// Stable id (T1, T2, … as in thesis fig. 6.2).
    pub id: u32,
    /// [`TrackState`] code.
    pub state: u8,
    /// [`SafetyLevel`] code (worst of current and predicted).
    pub level: u8,
    /// [`Rating`] code.
    pub rating: u8,
    /// [`SafetyLevel`] code of a restart of the swing towards this track (the restart test).
    pub restart_level: u8,
    /// Estimated position (machine frame), m.
    pub position_m: [f32; 3],
    /// Estimated velocity, m/s.
    pub velocity_m_s: [f32; 3],
    /// Square root of the largest position-covariance eigenvalue, m.
    pub position_std_m: f32,
    /// Position predicted 1 s ahead, m.
    pub predicted_position_m: [f32; 3],
    /// First-order time to collision, s; +inf when not closing.
    pub ttc_s: f32,
    /// Time to collision on the predicted state, s; +inf when not closing.
    pub ttc_predicted_s: f32,
    /// Warning index x (eq. 4-20); +inf when not closing.
    pub warning_index: f32,
    /// Horizontal range from the swing axis, m.
    pub range_m: f32,
}

/// Working areas of the machine (thesis 4.4.1), 20 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::WorkingArea"))]
pub struct WorkingArea {
    /// Radius with every link fully extended, m.
    pub max_reach_m: f32,
    /// Largest horizontal reach of the main points now, m.
    pub actual_reach_m: f32,
    /// Largest horizontal reach over the prediction horizon (eq. 4-12..4-14), m.
    pub predicted_reach_m: f32,
    /// Swing angle now, rad.
    pub swing_rad: f32,
    /// Swing angle at the end of the prediction horizon, rad.
    pub predicted_swing_rad: f32,
}

/// What the machine is asked to do (safety-core's graded intervention, ISO 21815-1/-3), 24
/// bytes: on the J1939 profile exactly what the CxD command carries; on the native profile the
/// brake command carries only the brake (a stop or a prevent-motion).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::InterventionStatus"))]
pub struct InterventionStatus {
    /// `j1939::cxd::Intervention` code: 0 none, 1 warn, 2 slow, 3 stop, 4 prevent motion.
    pub kind: u8,
    /// [`intervention_bits`]: the motion prevented.
    pub inhibit: u8,
    /// [`intervention_bits`]: the override's and the lever's state.
    pub flags: u8,
    /// `j1939::cxd::Event` code of the last event.
    pub last_event: u8,
    /// Events so far (each override start and end, stop, refused intent, address change).
    pub event_count: u32,
    /// Swing-rate limit towards + swing (counter-clockwise), rad/s; +inf: none.
    pub limit_ccw_rad_s: f32,
    /// Swing-rate limit towards − swing (clockwise), rad/s; +inf: none.
    pub limit_cw_rad_s: f32,
    /// The deceleration of a stop, rad/s²; 0: not a stop.
    pub stop_decel_rad_s2: f32,
    /// The stack's J1939 address (255: the native profile or not yet claimed; 254: it cannot
    /// claim one).
    pub address: u8,
    /// Zero.
    pub reserved: [u8; 3],
}

/// The bits of [`InterventionStatus::inhibit`] and [`InterventionStatus::flags`].
pub mod intervention_bits {
    /// `inhibit`: a swing towards + (counter-clockwise) is prevented.
    pub const INHIBIT_CCW: u8 = 1 << 0;
    /// `inhibit`: a swing towards − (clockwise) is prevented.
    pub const INHIBIT_CW: u8 = 1 << 1;
    /// `inhibit`: boom and arm motion that raises the linkage is prevented.
    pub const INHIBIT_RAISE: u8 = 1 << 2;
    /// `inhibit`: boom and arm motion that lowers the linkage is prevented.
    pub const INHIBIT_LOWER: u8 = 1 << 3;
    /// `flags`: the keyed override is active.
    pub const OVERRIDE_ACTIVE: u8 = 1 << 0;
    /// `flags`: the override ran out and needs a new key-on.
    pub const OVERRIDE_EXPIRED: u8 = 1 << 1;
    /// `flags`: after a stop, the machine waits for the lever at neutral before it releases.
    pub const AWAITING_NEUTRAL: u8 = 1 << 2;
    /// Every defined bit of either byte.
    pub const ALL: u8 = 0b1111;
}

/// Largest gap in a producer's detection-list sequence still accepted (`OK-SOME-LOST`): the
/// `detections` topic's `max_lost`, and safety-core's E2E check of each list.
pub const DETECTIONS_MAX_LOST: u64 = 2;
/// Detection lists one safety-core cycle takes at most (the rest wait for the next cycle).
pub const DETECTION_TAKES_PER_CYCLE: usize = 32;
/// CAN reads journalled per safety-core cycle: the cycle's own and those of wake-ups by the
/// CAN socket that completed no machine state. More set [`CycleInputs::journal_overflow`].
pub const CAN_READS_PER_CYCLE: usize = 16;

/// One detection message a safety-core cycle took from its subscriber (16 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::DetectionTake"))]
pub struct DetectionTake {
    /// The message's `header.sequence`, as read (whatever its verdicts).
    pub sequence: u64,
    /// The clock reading it was judged at (its E2E age), monotonic ns.
    pub read_ns: u64,
}

/// One read of the machine's CAN bus by safety-core (24 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::CanRead"))]
pub struct CanRead {
    /// The clock reading the frames were stamped with (the machine-state decoder's reception
    /// time), monotonic ns.
    pub read_ns: u64,
    /// The data of the first frame taken (zero if none): with its id, it says where in the
    /// bus's frame stream the read began, which a replay needs to find the frames of a
    /// process that joined the bus after others (the recorder) were already on it.
    pub first_frame_data: [u8; 8],
    /// Machine-state frames taken (the bus filters the four machine-state ids), in bus order.
    pub frames: u32,
    /// The id of the first frame taken (0 if none), as `can::RawFrame::id` holds it (29-bit
    /// ids with the extended flag).
    pub first_frame_id: u32,
    /// 1 if the read ended on a bus error (a MACHINE_STATE_E2E fault at `read_ns`).
    pub receive_error: u8,
    /// Zero.
    pub reserved: [u8; 7],
}

/// What one safety-core cycle read, with the clock readings it judged each input at: the
/// journal a replay needs to run the cycle again bit for bit from the recorded messages and
/// CAN frames (copper-rs records its clock with each copper list for the same reason). 1,056
/// bytes. v6.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::CycleInputs"))]
pub struct CycleInputs {
    /// Clock reading of a detection receive that failed (a DETECTIONS_E2E fault then), valid
    /// when `detections_receive_error` is 1, monotonic ns.
    pub detections_error_read_ns: u64,
    /// 1 if taking detections ended on a subscriber error.
    pub detections_receive_error: u32,
    /// Valid entries in `detection_takes`.
    pub detection_take_count: u32,
    /// Valid entries in `can_reads`.
    pub can_read_count: u32,
    /// How many of `can_reads` came before the detection takes (the rest came after): a cycle
    /// woken by CAN frames reads them first, a periodic or detection cycle reads the
    /// detections first.
    pub can_reads_before_detections: u32,
    /// 1: more CAN reads happened since the last cycle than `can_reads` holds (the cycle
    /// cannot be replayed exactly; it is reported as such).
    pub journal_overflow: u32,
    /// Zero.
    pub reserved: u32,
    /// Detection messages taken, in order.
    pub detection_takes: [DetectionTake; DETECTION_TAKES_PER_CYCLE],
    /// CAN reads since the previous cycle, in order; the last is this cycle's own.
    pub can_reads: [CanRead; CAN_READS_PER_CYCLE],
}

impl CycleInputs {
    /// The valid detection takes (never more than the array holds).
    pub fn valid_detection_takes(&self) -> &[DetectionTake] {
        let n = (self.detection_take_count as usize).min(DETECTION_TAKES_PER_CYCLE);
        self.detection_takes.get(..n).unwrap_or(&[])
    }
    /// The valid CAN reads (never more than the array holds).
    pub fn valid_can_reads(&self) -> &[CanRead] {
        let n = (self.can_read_count as usize).min(CAN_READS_PER_CYCLE);
        self.can_reads.get(..n).unwrap_or(&[])
    }
    fn check(&self) -> Result<(), ValidationError> {
        validate::count(
            "inputs.detection_take_count",
            self.detection_take_count,
            DETECTION_TAKES_PER_CYCLE,
        )?;
        let reads = validate::count(
            "inputs.can_read_count",
            self.can_read_count,
            CAN_READS_PER_CYCLE,
        )?;
        validate::count(
            "inputs.can_reads_before_detections",
            self.can_reads_before_detections,
            reads,
        )?;
        for (field, v) in [
            (
                "inputs.detections_receive_error",
                self.detections_receive_error,
            ),
            ("inputs.journal_overflow", self.journal_overflow),
        ] {
            if v > 1 {
                return Err(ValidationError::InvalidCode { field, value: v });
            }
        }
        for r in self.valid_can_reads() {
            if r.receive_error > 1 {
                return Err(ValidationError::InvalidCode {
                    field: "inputs.can_reads.receive_error",
                    value: u32::from(r.receive_error),
                });
            }
        }
        Ok(())
    }
}

/// Output of one safety-core cycle (5,280 bytes). v2: the latency-chain stamps; v5: the
/// cycle's input journal; v6: the graded intervention, 29-bit CAN ids in the journal.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::SafetyStatus"))]
pub struct SafetyStatus {
    /// E2E header; time of validity = the cycle time (tracks are predicted to it).
    pub header: Header,
    /// Cycle counter.
    pub cycle: u64,
    /// Overall [`SafetyLevel`] code, with hysteresis (what the brake command follows).
    pub level: u8,
    /// Overall [`SafetyLevel`] code on the predicted state (1 s ahead), before hysteresis.
    pub predicted_level: u8,
    /// 1 when the brake is requested (sent on CAN in the same cycle).
    pub brake_request: u8,
    /// Overall [`SafetyLevel`] code on the current state, before hysteresis (fig. 6.8's
    /// "current" next to the predicted level).
    pub current_level: u8,
    /// [`fault`] bits.
    pub fault_reasons: u32,
    /// Valid entries in `tracks`.
    pub track_count: u32,
    /// The first track a restart of the swing would be EMERGENCY towards (the restart test
    /// that holds the brake); 0 for none.
    pub restart_blocked_by: u32,
    /// Latency chain: time of validity of the detection list the tracks were last updated
    /// with (perception's reception of the list's last packet), monotonic ns; 0 before any.
    pub detections_tov_ns: u64,
    /// Latency chain: when this process received that list, monotonic ns; 0 before any.
    pub detections_rx_ns: u64,
    /// Latency chain: when this cycle's brake command was written to the CAN bus, monotonic ns
    /// (0 if the write failed).
    pub brake_written_ns: u64,
    /// Working areas.
    pub working_area: WorkingArea,
    /// [`BrakeHold`] code: why the level is EMERGENCY (or 0).
    pub brake_hold: u32,
    /// What the machine is asked to do (v6).
    pub intervention: InterventionStatus,
    /// What the cycle read and when: the replay's input journal.
    pub inputs: CycleInputs,
    /// Tracks; only `..track_count` are valid.
    pub tracks: [TrackStatus; TRACK_CAPACITY],
}
message!(
    SafetyStatus,
    "exc::v6::SafetyStatus",
    &[SourceId::SafetyCore]
);

impl InterventionStatus {
    fn check(&self) -> Result<(), ValidationError> {
        let bad = |field, value: u8| {
            Err(ValidationError::InvalidCode {
                field,
                value: u32::from(value),
            })
        };
        if crate::j1939::cxd::Intervention::from_code(self.kind).is_none() {
            return bad("intervention.kind", self.kind);
        }
        if crate::j1939::cxd::Event::from_code(self.last_event).is_none() {
            return bad("intervention.last_event", self.last_event);
        }
        if self.inhibit & !intervention_bits::ALL != 0 {
            return bad("intervention.inhibit", self.inhibit);
        }
        if self.flags & !intervention_bits::ALL != 0 {
            return bad("intervention.flags", self.flags);
        }
        for (field, v) in [
            ("intervention.limit_ccw_rad_s", self.limit_ccw_rad_s),
            ("intervention.limit_cw_rad_s", self.limit_cw_rad_s),
        ] {
            validate::in_range_or_inf(field, 0, v, 0.0, 100.0)?;
        }
        validate::in_range(
            "intervention.stop_decel_rad_s2",
            0,
            self.stop_decel_rad_s2,
            0.0,
            100.0,
        )
    }
}

impl SafetyStatus {
    /// The valid entries of `tracks`: the first `track_count`, never more than the array holds
    /// (a corrupt count gives the whole array, which validation refuses).
    pub fn valid_tracks(&self) -> &[TrackStatus] {
        let n = (self.track_count as usize).min(self.tracks.len());
        self.tracks.get(..n).unwrap_or(&[])
    }
    fn used_bytes(&self) -> usize {
        offset_of!(Self, tracks)
            + (self.track_count as usize).min(TRACK_CAPACITY) * size_of::<TrackStatus>()
    }
    fn check(&self) -> Result<(), ValidationError> {
        validate::code::<SafetyLevel>("level", self.level)?;
        validate::code::<SafetyLevel>("predicted_level", self.predicted_level)?;
        validate::code::<SafetyLevel>("current_level", self.current_level)?;
        if self.brake_request > 1 {
            return Err(ValidationError::InvalidCode {
                field: "brake_request",
                value: u32::from(self.brake_request),
            });
        }
        if self.brake_hold > u32::from(u8::MAX) {
            return Err(ValidationError::InvalidCode {
                field: "brake_hold",
                value: self.brake_hold,
            });
        }
        validate::code::<BrakeHold>("brake_hold", self.brake_hold as u8)?;
        self.intervention.check()?;
        if self.fault_reasons & !fault::ALL != 0 {
            return Err(ValidationError::InvalidCode {
                field: "fault_reasons",
                value: self.fault_reasons,
            });
        }
        let wa = &self.working_area;
        validate::in_range("working_area.max_reach_m", 0, wa.max_reach_m, 0.0, 50.0)?;
        validate::in_range(
            "working_area.actual_reach_m",
            0,
            wa.actual_reach_m,
            0.0,
            50.0,
        )?;
        validate::in_range(
            "working_area.predicted_reach_m",
            0,
            wa.predicted_reach_m,
            0.0,
            50.0,
        )?;
        let tau = core::f32::consts::TAU;
        validate::in_range("working_area.swing_rad", 0, wa.swing_rad, -tau, 2.0 * tau)?;
        validate::in_range(
            "working_area.predicted_swing_rad",
            0,
            wa.predicted_swing_rad,
            -tau,
            2.0 * tau,
        )?;
        self.inputs.check()?;
        let n = validate::count("track_count", self.track_count, TRACK_CAPACITY)?;
        for (i, t) in self.tracks.iter().take(n).enumerate() {
            validate::code::<TrackState>("tracks.state", t.state)?;
            validate::code::<SafetyLevel>("tracks.level", t.level)?;
            validate::code::<Rating>("tracks.rating", t.rating)?;
            validate::code::<SafetyLevel>("tracks.restart_level", t.restart_level)?;
            for v in t.position_m.iter().chain(&t.predicted_position_m) {
                validate::in_range("tracks.position_m", i, *v, -MAX_COORD_M, MAX_COORD_M)?;
            }
            for v in &t.velocity_m_s {
                validate::in_range("tracks.velocity_m_s", i, *v, -100.0, 100.0)?;
            }
            validate::in_range("tracks.position_std_m", i, t.position_std_m, 0.0, 1.0e3)?;
            validate::in_range_or_inf("tracks.ttc_s", i, t.ttc_s, 0.0, f32::MAX)?;
            validate::in_range_or_inf(
                "tracks.ttc_predicted_s",
                i,
                t.ttc_predicted_s,
                0.0,
                f32::MAX,
            )?;
            validate::in_range_or_inf(
                "tracks.warning_index",
                i,
                t.warning_index,
                -f32::MAX,
                f32::MAX,
            )?;
            validate::in_range("tracks.range_m", i, t.range_m, 0.0, 2.0 * MAX_COORD_M)?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Stereo cloud

/// One stereo point with colour (16 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::StereoPoint"))]
pub struct StereoPoint {
    /// Machine frame, m.
    pub x_m: f32,
    /// m.
    pub y_m: f32,
    /// m.
    pub z_m: f32,
    /// Colour, 0xRRGGBBAA.
    pub rgba: u32,
}

/// Dense ground cloud of the dig area from the stereo camera (1,048,616 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::StereoCloud"))]
pub struct StereoCloud {
    /// E2E header; time of validity = image exposure.
    pub header: Header,
    /// Camera frame counter.
    pub frame_index: u32,
    /// Valid entries in `points`.
    pub point_count: u32,
    /// Points; only `..point_count` are valid.
    pub points: [StereoPoint; STEREO_CAPACITY],
}
message!(
    StereoCloud,
    "exc::v6::StereoCloud",
    &[SourceId::StereoDriver]
);

impl StereoCloud {
    /// The valid entries of `points`: the first `point_count`, never more than the array holds
    /// (a corrupt count gives the whole array, which validation refuses).
    pub fn valid_points(&self) -> &[StereoPoint] {
        let n = (self.point_count as usize).min(self.points.len());
        self.points.get(..n).unwrap_or(&[])
    }
    fn used_bytes(&self) -> usize {
        offset_of!(Self, points)
            + (self.point_count as usize).min(STEREO_CAPACITY) * size_of::<StereoPoint>()
    }
    fn check(&self) -> Result<(), ValidationError> {
        let n = validate::count("point_count", self.point_count, STEREO_CAPACITY)?;
        for (i, p) in self.points.iter().take(n).enumerate() {
            validate::in_range("points.x_m", i, p.x_m, -MAX_COORD_M, MAX_COORD_M)?;
            validate::in_range("points.y_m", i, p.y_m, -MAX_COORD_M, MAX_COORD_M)?;
            validate::in_range("points.z_m", i, p.z_m, -MAX_COORD_M, MAX_COORD_M)?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Map / volume report

/// Elevation map and excavation figures from the mapping process (67,656 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::MapReport"))]
pub struct MapReport {
    /// E2E header; time of validity = newest cloud merged.
    pub header: Header,
    /// Dig cycle counter (0 before the first dig).
    pub dig_index: u32,
    /// [`MapReport::BUCKET_MEASURED`]; other bits 0.
    pub flags: u32,
    /// Ground volume removed by the last dig (two-scan difference), m³.
    pub excavated_volume_m3: f32,
    /// Soil volume in the bucket at the last lift (against the bucket model), m³; 0 and
    /// [`MapReport::BUCKET_MEASURED`] clear when no scan of the lifted bucket was measured.
    pub bucket_volume_m3: f32,
    /// Ground volume removed since the start, m³.
    pub cumulative_volume_m3: f32,
    /// Progress: removed volume over the planned volume (0 = none, 1 = done).
    pub progress_ratio: f32,
    /// Machine-frame x of the grid's cell (0, 0) corner, m.
    pub grid_origin_x_m: f32,
    /// Machine-frame y of the grid's cell (0, 0) corner, m.
    pub grid_origin_y_m: f32,
    /// Cell side, m.
    pub cell_size_m: f32,
    /// Used rows (≤ [`MAP_GRID_SIDE`]).
    pub rows: u16,
    /// Used columns (≤ [`MAP_GRID_SIDE`]).
    pub cols: u16,
    /// Ground height per cell, row-major, m (0 where unknown).
    pub elevation_m: [f32; MAP_GRID_CELLS],
    /// One bit per cell, row-major: 1 = observed (or filled from the bucket trajectory).
    pub known: [u32; MAP_GRID_CELLS / 32],
}
message!(MapReport, "exc::v6::MapReport", &[SourceId::Mapping]);

impl MapReport {
    /// `flags` bit: `bucket_volume_m3` was measured for this dig.
    pub const BUCKET_MEASURED: u32 = 1;

    fn used_bytes(&self) -> usize {
        size_of::<Self>()
    }
    fn check(&self) -> Result<(), ValidationError> {
        validate::count("rows", u32::from(self.rows), MAP_GRID_SIDE)?;
        validate::count("cols", u32::from(self.cols), MAP_GRID_SIDE)?;
        if self.flags & !Self::BUCKET_MEASURED != 0 {
            return Err(ValidationError::InvalidCode {
                field: "flags",
                value: self.flags,
            });
        }
        validate::in_range(
            "excavated_volume_m3",
            0,
            self.excavated_volume_m3,
            -1e4,
            1e4,
        )?;
        validate::in_range("bucket_volume_m3", 0, self.bucket_volume_m3, 0.0, 100.0)?;
        validate::in_range(
            "cumulative_volume_m3",
            0,
            self.cumulative_volume_m3,
            -1e6,
            1e6,
        )?;
        validate::in_range("progress_ratio", 0, self.progress_ratio, -10.0, 10.0)?;
        validate::in_range("grid_origin_x_m", 0, self.grid_origin_x_m, -1e4, 1e4)?;
        validate::in_range("grid_origin_y_m", 0, self.grid_origin_y_m, -1e4, 1e4)?;
        validate::in_range("cell_size_m", 0, self.cell_size_m, 0.0, 100.0)?;
        for (i, h) in self.elevation_m.iter().enumerate() {
            validate::in_range("elevation_m", i, *h, -1e3, 1e3)?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Mapping's input journal

/// Stereo clouds one mapping pass journals at most (its subscriber queue holds 2).
pub const STEREO_TAKES_PER_PASS: usize = 16;

/// What one pass of the mapping process read, with the clock readings it judged each input at
/// (344 bytes): the journal a replay runs the dig tracker again from, as safety-core's
/// [`CycleInputs`]. Published on `mapping_inputs` after every pass that read anything.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::MappingInputs"))]
pub struct MappingInputs {
    /// E2E header; time of validity = the pass's clock reading.
    pub header: Header,
    /// Passes since the process started, from 0 (passes that read nothing are not published).
    pub pass: u64,
    /// The pass's one read of the CAN bus (its machine-state frames, in bus order).
    pub can_read: CanRead,
    /// Valid entries in `stereo_takes`.
    pub stereo_take_count: u32,
    /// 1 if taking stereo clouds ended on a subscriber error.
    pub stereo_receive_error: u32,
    /// 1: the pass took more clouds than `stereo_takes` holds (it cannot be replayed exactly).
    pub journal_overflow: u32,
    /// Zero.
    pub reserved: u32,
    /// Stereo clouds taken, in order (their sequence and the clock reading each was judged at).
    pub stereo_takes: [DetectionTake; STEREO_TAKES_PER_PASS],
}
message!(
    MappingInputs,
    "exc::v6::MappingInputs",
    &[SourceId::Mapping]
);

impl MappingInputs {
    /// The valid stereo takes (never more than the array holds).
    pub fn valid_stereo_takes(&self) -> &[DetectionTake] {
        let n = (self.stereo_take_count as usize).min(STEREO_TAKES_PER_PASS);
        self.stereo_takes.get(..n).unwrap_or(&[])
    }
    fn used_bytes(&self) -> usize {
        offset_of!(Self, stereo_takes)
            + (self.stereo_take_count as usize).min(STEREO_TAKES_PER_PASS)
                * size_of::<DetectionTake>()
    }
    fn check(&self) -> Result<(), ValidationError> {
        validate::count(
            "stereo_take_count",
            self.stereo_take_count,
            STEREO_TAKES_PER_PASS,
        )?;
        for (field, v) in [
            ("stereo_receive_error", self.stereo_receive_error),
            ("journal_overflow", self.journal_overflow),
            (
                "can_read.receive_error",
                u32::from(self.can_read.receive_error),
            ),
        ] {
            if v > 1 {
                return Err(ValidationError::InvalidCode { field, value: v });
            }
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Heartbeat

code_enum!(
    /// Which process a [`Heartbeat`] is from.
    ProcessKind {
        /// The perception process.
        Perception = 1,
        /// The safety-core process.
        SafetyCore = 2,
        /// The mapping process.
        Mapping = 3,
        /// The recorder.
        Recorder = 4,
        /// The HIL simulator.
        Simulator = 5,
    }
);
code_enum!(
    /// Life-cycle state in a [`Heartbeat`].
    ProcessState {
        /// Starting up (not yet serving).
        Starting = 0,
        /// Serving normally.
        Running = 1,
        /// Running with an input fault (stale, corrupt or refused input; safety-core brakes).
        Degraded = 2,
        /// Shutting down.
        Stopping = 3,
    }
);

/// Liveness and cycle-time figures of a process (64 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::Heartbeat"))]
pub struct Heartbeat {
    /// E2E header; time of validity = when the heartbeat was produced.
    pub header: Header,
    /// [`ProcessKind`] code.
    pub process: u8,
    /// [`ProcessState`] code.
    pub state: u8,
    /// Reserved, 0.
    pub _reserved: [u8; 2],
    /// OS process id.
    pub pid: u32,
    /// Work cycles since start.
    pub cycle_count: u64,
    /// Longest cycle since start, ns.
    pub max_cycle_ns: u64,
    /// Last cycle, ns.
    pub last_cycle_ns: u64,
}
message!(Heartbeat, "exc::v6::Heartbeat", STACK_PROCESSES);

impl Heartbeat {
    fn used_bytes(&self) -> usize {
        size_of::<Self>()
    }
    fn check(&self) -> Result<(), ValidationError> {
        validate::code::<ProcessKind>("process", self.process)?;
        validate::code::<ProcessState>("state", self.state)?;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Log lines

/// Bytes of a log line's text a [`LogLine`] keeps (a longer line is cut at a character
/// boundary and says so).
pub const LOG_TEXT_CAPACITY: usize = 480;
/// Bytes of the log target (the Rust module path) kept.
pub const LOG_TARGET_CAPACITY: usize = 64;

code_enum!(
    /// Severity of a [`LogLine`] (the `log` crate's levels).
    LogLevel {
        /// Very detailed.
        Trace = 0,
        /// Debugging.
        Debug = 1,
        /// Normal operation.
        Info = 2,
        /// Something is off.
        Warn = 3,
        /// Something failed.
        Error = 4,
    }
);

/// One line a process logged (592 bytes), for the recorder (`foxglove.Log`) and the HMI.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::LogLine"))]
pub struct LogLine {
    /// E2E header; time of validity = when the line was logged.
    pub header: Header,
    /// [`ProcessKind`] code of the process that logged it.
    pub process: u8,
    /// [`LogLevel`] code.
    pub level: u8,
    /// Bytes of `target` used.
    pub target_len: u16,
    /// Bytes of `text` used.
    pub text_len: u16,
    /// 1 if the text was longer than [`LOG_TEXT_CAPACITY`] and was cut.
    pub truncated: u8,
    /// Reserved, 0.
    pub _reserved: u8,
    /// Lines this process could not forward before this one (its queue was full), since start.
    pub lines_dropped: u64,
    /// The log target (module path), UTF-8.
    pub target: [u8; LOG_TARGET_CAPACITY],
    /// The message, UTF-8.
    pub text: [u8; LOG_TEXT_CAPACITY],
}
message!(LogLine, "exc::v6::LogLine", STACK_PROCESSES);

/// The longest prefix of `s` that fits `n` bytes and ends at a character boundary.
fn utf8_prefix(s: &str, n: usize) -> &str {
    let mut end = s.len().min(n);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    s.get(..end).unwrap_or("")
}

impl LogLine {
    /// Fills the line's fields (the header is the publisher's).
    pub fn fill(
        &mut self,
        process: ProcessKind,
        level: LogLevel,
        target: &str,
        text: &str,
        lines_dropped: u64,
    ) {
        self.process = process as u8;
        self.level = level as u8;
        let t = utf8_prefix(target, LOG_TARGET_CAPACITY);
        let x = utf8_prefix(text, LOG_TEXT_CAPACITY);
        if let (Some(d), Some(e)) = (self.target.get_mut(..t.len()), self.text.get_mut(..x.len())) {
            d.copy_from_slice(t.as_bytes());
            e.copy_from_slice(x.as_bytes());
        }
        self.target_len = t.len() as u16;
        self.text_len = x.len() as u16;
        self.truncated = u8::from(x.len() < text.len());
        self.lines_dropped = lines_dropped;
    }
    /// The target (empty if it is not UTF-8: validation refuses that).
    pub fn target_str(&self) -> &str {
        let n = usize::from(self.target_len).min(LOG_TARGET_CAPACITY);
        self.target
            .get(..n)
            .and_then(|b| core::str::from_utf8(b).ok())
            .unwrap_or("")
    }
    /// The text (empty if it is not UTF-8: validation refuses that).
    pub fn text_str(&self) -> &str {
        let n = usize::from(self.text_len).min(LOG_TEXT_CAPACITY);
        self.text
            .get(..n)
            .and_then(|b| core::str::from_utf8(b).ok())
            .unwrap_or("")
    }
    fn used_bytes(&self) -> usize {
        offset_of!(Self, text) + usize::from(self.text_len).min(LOG_TEXT_CAPACITY)
    }
    fn check(&self) -> Result<(), ValidationError> {
        validate::code::<ProcessKind>("process", self.process)?;
        validate::code::<LogLevel>("level", self.level)?;
        validate::count(
            "target_len",
            u32::from(self.target_len),
            LOG_TARGET_CAPACITY,
        )?;
        validate::count("text_len", u32::from(self.text_len), LOG_TEXT_CAPACITY)?;
        let utf8 = |field, b: Option<&[u8]>| match b.map(core::str::from_utf8) {
            Some(Ok(_)) => Ok(()),
            _ => Err(ValidationError::InvalidCode { field, value: 0 }),
        };
        utf8("target", self.target.get(..usize::from(self.target_len)))?;
        utf8("text", self.text.get(..usize::from(self.text_len)))?;
        if self.truncated > 1 {
            return Err(ValidationError::InvalidCode {
                field: "truncated",
                value: u32::from(self.truncated),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sizes and offsets the message table of `docs/ipc-schema.md` promises.
    #[test]
    fn layout() {
        assert_eq!(size_of::<Header>(), 32);
        assert_eq!(offset_of!(Header, payload_crc32), 0);
        assert_eq!(offset_of!(Header, sequence), 8);
        assert_eq!(offset_of!(Header, time_of_validity_ns), 16);
        assert_eq!(offset_of!(Header, publish_time_ns), 24);
        assert_eq!(size_of::<LidarPoint>(), 20);
        assert_eq!(size_of::<LidarFrame>(), 655_416);
        assert_eq!(offset_of!(LidarFrame, points), 56);
        assert_eq!(size_of::<Detection>(), 40);
        assert_eq!(offset_of!(Detection, time_of_validity_ns), 32);
        assert_eq!(size_of::<DetectionList>(), 2_608);
        assert_eq!(offset_of!(DetectionList, boxes), 48);
        assert_eq!(size_of::<MachineState>(), 96);
        assert_eq!(offset_of!(MachineState, swing_rad), 80);
        assert_eq!(size_of::<TrackStatus>(), 64);
        assert_eq!(size_of::<WorkingArea>(), 20);
        assert_eq!(size_of::<SafetyStatus>(), 5_280);
        assert_eq!(size_of::<InterventionStatus>(), 24);
        assert_eq!(size_of::<CycleInputs>(), 1_056);
        assert_eq!(offset_of!(SafetyStatus, detections_tov_ns), 56);
        assert_eq!(offset_of!(SafetyStatus, inputs), 128);
        assert_eq!(offset_of!(SafetyStatus, tracks), 1_184);
        assert_eq!(size_of::<StereoPoint>(), 16);
        assert_eq!(size_of::<StereoCloud>(), 1_048_616);
        assert_eq!(size_of::<MapReport>(), 67_656);
        assert_eq!(offset_of!(MapReport, elevation_m), 72);
        assert_eq!(size_of::<Heartbeat>(), 64);
        assert_eq!(size_of::<LidarPacket>(), 1_304);
        assert_eq!(offset_of!(LidarPacket, payload), 56);
        assert_eq!(size_of::<MappingInputs>(), 344);
        assert_eq!(size_of::<LogLine>(), 592);
        assert_eq!(core::mem::align_of::<LidarFrame>(), 8);
    }

    /// A line longer than the text holds is cut at a character boundary and says so; the
    /// used length covers the text only.
    #[test]
    fn a_log_line_is_cut_on_a_character_and_validated() {
        let mut l: LogLine = Zeroable::zeroed();
        let long = "é".repeat(300); // 600 bytes
        l.fill(
            ProcessKind::Mapping,
            LogLevel::Warn,
            "mapping::pass",
            &long,
            3,
        );
        assert_eq!(l.validate(), Ok(()));
        assert_eq!((l.text_len, l.truncated, l.lines_dropped), (480, 1, 3));
        assert_eq!(l.text_str(), "é".repeat(240));
        assert_eq!(l.target_str(), "mapping::pass");
        assert_eq!(l.used_len(), offset_of!(LogLine, text) + 480);
        let odd = format!("x{}", "é".repeat(300));
        l.fill(ProcessKind::Mapping, LogLevel::Info, "t", &odd, 0);
        assert_eq!((l.text_len, l.text_str().len()), (479, 479));
        l.text[0] = 0xff;
        assert!(l.validate().is_err(), "not UTF-8");
        l.fill(ProcessKind::Recorder, LogLevel::Info, "t", "short", 0);
        l.level = 9;
        assert!(l.validate().is_err());
    }

    fn zeroed_status() -> SafetyStatus {
        Zeroable::zeroed()
    }

    #[test]
    fn count_over_capacity_is_named() {
        let mut d: DetectionList = Zeroable::zeroed();
        d.count = 65;
        assert_eq!(
            d.validate(),
            Err(ValidationError::CountExceedsCapacity {
                field: "count",
                count: 65,
                capacity: 64
            })
        );
        // a corrupt count never makes the CRC read past the payload
        d.count = u32::MAX;
        assert_eq!(d.used_len(), size_of::<DetectionList>());
        let _ = d.compute_crc();
    }

    /// A box newer than its list, or older than a second, is refused; so is an overflow count
    /// on a list that still had room.
    #[test]
    fn box_times_and_overflow_are_checked() {
        let mut d: DetectionList = Zeroable::zeroed();
        d.header.time_of_validity_ns = 5_000_000_000;
        d.count = 2;
        d.boxes[0].time_of_validity_ns = 4_990_000_000;
        d.boxes[1].time_of_validity_ns = 5_000_000_000;
        assert_eq!(d.validate(), Ok(()));
        d.boxes[1].time_of_validity_ns = 5_000_000_001;
        assert!(matches!(
            d.validate(),
            Err(ValidationError::OutOfRange {
                field: "boxes.time_of_validity_ns",
                index: 1,
                ..
            })
        ));
        d.boxes[1].time_of_validity_ns = 3_999_999_999;
        assert!(d.validate().is_err());
        d.boxes[1].time_of_validity_ns = 4_000_000_000;
        assert_eq!(d.validate(), Ok(()));
        d.overflow_count = 3;
        assert!(matches!(
            d.validate(),
            Err(ValidationError::OutOfRange {
                field: "overflow_count",
                ..
            })
        ));
        d.count = DETECTION_CAPACITY as u32;
        for b in d.boxes.iter_mut() {
            b.time_of_validity_ns = 4_990_000_000;
        }
        assert_eq!(d.validate(), Ok(()), "a full list may report dropped boxes");
    }

    #[test]
    fn nan_is_named() {
        let mut d: DetectionList = Zeroable::zeroed();
        d.count = 2;
        d.boxes[1].h_m = f32::NAN;
        assert_eq!(
            d.validate(),
            Err(ValidationError::NonFinite {
                field: "boxes.h_m",
                index: 1
            })
        );
        let mut m = MachineState::default();
        m.head_pressure_pa[2] = f32::INFINITY;
        assert_eq!(
            m.validate(),
            Err(ValidationError::NonFinite {
                field: "head_pressure_pa",
                index: 2
            })
        );
    }

    #[test]
    fn ranges_and_codes() {
        let mut m = MachineState::default();
        m.stroke_m[1] = 0.7;
        assert!(matches!(
            m.validate(),
            Err(ValidationError::OutOfRange {
                field: "stroke_m",
                index: 1,
                ..
            })
        ));
        let mut s = zeroed_status();
        assert_eq!(s.validate(), Ok(()));
        s.level = 3;
        assert_eq!(
            s.validate(),
            Err(ValidationError::InvalidCode {
                field: "level",
                value: 3
            })
        );
        let mut s = zeroed_status();
        s.track_count = 1;
        s.tracks[0].ttc_s = f32::INFINITY;
        s.tracks[0].warning_index = f32::INFINITY;
        assert_eq!(s.validate(), Ok(()), "+inf means 'not closing'");
        s.tracks[0].ttc_s = f32::NAN;
        assert!(s.validate().is_err());
        let mut h = Heartbeat::default();
        assert!(h.validate().is_err(), "process code 0 is undefined");
        h.process = ProcessKind::Mapping as u8;
        assert_eq!(h.validate(), Ok(()));
    }
}
