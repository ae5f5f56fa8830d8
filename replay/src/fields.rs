//! Names for the bytes of a `SafetyStatus` (and of perception's `DetectionList` and
//! `LidarFrame`): the field that holds a byte offset, with both payloads' values of it, so that
//! a difference reads "tracks[3].ttc_s: 2.41 recorded, 2.38 replayed" and not "byte 1,172". The
//! offsets come from the structs (`offset_of!`), so the table cannot drift from the layout.

use core::mem::{offset_of, size_of};
use ipc_schema::msg::{
    CanRead, CycleInputs, Detection, DetectionList, DetectionTake, InterventionStatus, LidarFrame,
    LidarPoint, MapReport, SafetyStatus, TrackStatus, WorkingArea, MAP_GRID_SIDE,
};
use ipc_schema::Header;

/// How a field's bytes read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    U8,
    U16,
    U32,
    U64,
    F32,
}

impl Kind {
    fn size(self) -> usize {
        match self {
            Kind::U8 => 1,
            Kind::U16 => 2,
            Kind::U32 | Kind::F32 => 4,
            Kind::U64 => 8,
        }
    }
    fn show(self, b: &[u8]) -> String {
        let mut a = [0u8; 8];
        if let Some(dst) = a.get_mut(..b.len()) {
            dst.copy_from_slice(b);
        }
        match self {
            Kind::U8 => a[0].to_string(),
            Kind::U16 => u16::from_le_bytes([a[0], a[1]]).to_string(),
            Kind::U32 => u32::from_le_bytes([a[0], a[1], a[2], a[3]]).to_string(),
            Kind::U64 => u64::from_le_bytes(a).to_string(),
            Kind::F32 => format!("{:?}", f32::from_le_bytes([a[0], a[1], a[2], a[3]])),
        }
    }
}

/// (name, offset, kind, count): `count` > 1 for an array of that many elements.
type Row = (&'static str, usize, Kind, usize);

fn header_rows() -> [Row; 6] {
    [
        (
            "header.payload_crc32",
            offset_of!(Header, payload_crc32),
            Kind::U32,
            1,
        ),
        (
            "header.schema_version",
            offset_of!(Header, schema_version),
            Kind::U16,
            1,
        ),
        ("header.source", offset_of!(Header, source), Kind::U16, 1),
        (
            "header.sequence",
            offset_of!(Header, sequence),
            Kind::U64,
            1,
        ),
        (
            "header.time_of_validity_ns",
            offset_of!(Header, time_of_validity_ns),
            Kind::U64,
            1,
        ),
        (
            "header.publish_time_ns",
            offset_of!(Header, publish_time_ns),
            Kind::U64,
            1,
        ),
    ]
}

fn status_rows() -> [Row; 26] {
    let wa = offset_of!(SafetyStatus, working_area);
    let iv = offset_of!(SafetyStatus, intervention);
    [
        ("cycle", offset_of!(SafetyStatus, cycle), Kind::U64, 1),
        ("level", offset_of!(SafetyStatus, level), Kind::U8, 1),
        (
            "predicted_level",
            offset_of!(SafetyStatus, predicted_level),
            Kind::U8,
            1,
        ),
        (
            "brake_request",
            offset_of!(SafetyStatus, brake_request),
            Kind::U8,
            1,
        ),
        (
            "current_level",
            offset_of!(SafetyStatus, current_level),
            Kind::U8,
            1,
        ),
        (
            "fault_reasons",
            offset_of!(SafetyStatus, fault_reasons),
            Kind::U32,
            1,
        ),
        (
            "track_count",
            offset_of!(SafetyStatus, track_count),
            Kind::U32,
            1,
        ),
        (
            "restart_blocked_by",
            offset_of!(SafetyStatus, restart_blocked_by),
            Kind::U32,
            1,
        ),
        (
            "detections_tov_ns",
            offset_of!(SafetyStatus, detections_tov_ns),
            Kind::U64,
            1,
        ),
        (
            "detections_rx_ns",
            offset_of!(SafetyStatus, detections_rx_ns),
            Kind::U64,
            1,
        ),
        (
            "brake_written_ns",
            offset_of!(SafetyStatus, brake_written_ns),
            Kind::U64,
            1,
        ),
        (
            "working_area.max_reach_m",
            wa + offset_of!(WorkingArea, max_reach_m),
            Kind::F32,
            1,
        ),
        (
            "working_area.actual_reach_m",
            wa + offset_of!(WorkingArea, actual_reach_m),
            Kind::F32,
            1,
        ),
        (
            "working_area.predicted_reach_m",
            wa + offset_of!(WorkingArea, predicted_reach_m),
            Kind::F32,
            1,
        ),
        (
            "working_area.swing_rad",
            wa + offset_of!(WorkingArea, swing_rad),
            Kind::F32,
            1,
        ),
        (
            "working_area.predicted_swing_rad",
            wa + offset_of!(WorkingArea, predicted_swing_rad),
            Kind::F32,
            1,
        ),
        (
            "brake_hold",
            offset_of!(SafetyStatus, brake_hold),
            Kind::U32,
            1,
        ),
        (
            "intervention.kind",
            iv + offset_of!(InterventionStatus, kind),
            Kind::U8,
            1,
        ),
        (
            "intervention.inhibit",
            iv + offset_of!(InterventionStatus, inhibit),
            Kind::U8,
            1,
        ),
        (
            "intervention.flags",
            iv + offset_of!(InterventionStatus, flags),
            Kind::U8,
            1,
        ),
        (
            "intervention.last_event",
            iv + offset_of!(InterventionStatus, last_event),
            Kind::U8,
            1,
        ),
        (
            "intervention.event_count",
            iv + offset_of!(InterventionStatus, event_count),
            Kind::U32,
            1,
        ),
        (
            "intervention.limit_ccw_rad_s",
            iv + offset_of!(InterventionStatus, limit_ccw_rad_s),
            Kind::F32,
            1,
        ),
        (
            "intervention.limit_cw_rad_s",
            iv + offset_of!(InterventionStatus, limit_cw_rad_s),
            Kind::F32,
            1,
        ),
        (
            "intervention.stop_decel_rad_s2",
            iv + offset_of!(InterventionStatus, stop_decel_rad_s2),
            Kind::F32,
            1,
        ),
        (
            "intervention.address",
            iv + offset_of!(InterventionStatus, address),
            Kind::U8,
            1,
        ),
    ]
}

fn input_rows() -> [Row; 7] {
    [
        (
            "detections_error_read_ns",
            offset_of!(CycleInputs, detections_error_read_ns),
            Kind::U64,
            1,
        ),
        (
            "detections_receive_error",
            offset_of!(CycleInputs, detections_receive_error),
            Kind::U32,
            1,
        ),
        (
            "detection_take_count",
            offset_of!(CycleInputs, detection_take_count),
            Kind::U32,
            1,
        ),
        (
            "can_read_count",
            offset_of!(CycleInputs, can_read_count),
            Kind::U32,
            1,
        ),
        (
            "can_reads_before_detections",
            offset_of!(CycleInputs, can_reads_before_detections),
            Kind::U32,
            1,
        ),
        (
            "journal_overflow",
            offset_of!(CycleInputs, journal_overflow),
            Kind::U32,
            1,
        ),
        ("reserved", offset_of!(CycleInputs, reserved), Kind::U32, 1),
    ]
}

fn track_rows() -> [Row; 13] {
    [
        ("id", offset_of!(TrackStatus, id), Kind::U32, 1),
        ("state", offset_of!(TrackStatus, state), Kind::U8, 1),
        ("level", offset_of!(TrackStatus, level), Kind::U8, 1),
        ("rating", offset_of!(TrackStatus, rating), Kind::U8, 1),
        (
            "restart_level",
            offset_of!(TrackStatus, restart_level),
            Kind::U8,
            1,
        ),
        (
            "position_m",
            offset_of!(TrackStatus, position_m),
            Kind::F32,
            3,
        ),
        (
            "velocity_m_s",
            offset_of!(TrackStatus, velocity_m_s),
            Kind::F32,
            3,
        ),
        (
            "position_std_m",
            offset_of!(TrackStatus, position_std_m),
            Kind::F32,
            1,
        ),
        (
            "predicted_position_m",
            offset_of!(TrackStatus, predicted_position_m),
            Kind::F32,
            3,
        ),
        ("ttc_s", offset_of!(TrackStatus, ttc_s), Kind::F32, 1),
        (
            "ttc_predicted_s",
            offset_of!(TrackStatus, ttc_predicted_s),
            Kind::F32,
            1,
        ),
        (
            "warning_index",
            offset_of!(TrackStatus, warning_index),
            Kind::F32,
            1,
        ),
        ("range_m", offset_of!(TrackStatus, range_m), Kind::F32, 1),
    ]
}

/// A field of a payload, with both values.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct FieldDifference {
    /// Its path, e.g. `tracks[3].ttc_s` or `inputs.can_reads[1].frames`.
    pub field: String,
    /// Its byte offset in the payload.
    pub offset: usize,
    /// The recorded value.
    pub recorded: String,
    /// The replayed value.
    pub replayed: String,
}

fn find(rows: &[Row], off: usize) -> Option<(String, usize, Kind)> {
    rows.iter().find_map(|&(name, start, kind, count)| {
        let len = kind.size() * count;
        (off >= start && off < start + len).then(|| {
            let k = (off - start) / kind.size();
            let name = if count > 1 {
                format!("{name}[{k}]")
            } else {
                name.to_string()
            };
            (name, start + k * kind.size(), kind)
        })
    })
}

fn locate(off: usize) -> (String, usize, Kind) {
    let inputs = offset_of!(SafetyStatus, inputs);
    let tracks = offset_of!(SafetyStatus, tracks);
    if off >= tracks {
        let k = (off - tracks) / size_of::<TrackStatus>();
        let base = tracks + k * size_of::<TrackStatus>();
        if let Some((name, at, kind)) = find(&track_rows(), off - base) {
            return (format!("tracks[{k}].{name}"), base + at, kind);
        }
    } else if off >= inputs {
        let rel = off - inputs;
        let takes = offset_of!(CycleInputs, detection_takes);
        let reads = offset_of!(CycleInputs, can_reads);
        let sub = if rel >= reads {
            let k = (rel - reads) / size_of::<CanRead>();
            let base = reads + k * size_of::<CanRead>();
            let rows: [Row; 3] = [
                ("read_ns", offset_of!(CanRead, read_ns), Kind::U64, 1),
                ("frames", offset_of!(CanRead, frames), Kind::U32, 1),
                (
                    "receive_error",
                    offset_of!(CanRead, receive_error),
                    Kind::U32,
                    1,
                ),
            ];
            find(&rows, rel - base)
                .map(|(n, at, kind)| (format!("can_reads[{k}].{n}"), base + at, kind))
        } else if rel >= takes {
            let k = (rel - takes) / size_of::<DetectionTake>();
            let base = takes + k * size_of::<DetectionTake>();
            let rows: [Row; 2] = [
                (
                    "sequence",
                    offset_of!(DetectionTake, sequence),
                    Kind::U64,
                    1,
                ),
                ("read_ns", offset_of!(DetectionTake, read_ns), Kind::U64, 1),
            ];
            find(&rows, rel - base)
                .map(|(n, at, kind)| (format!("detection_takes[{k}].{n}"), base + at, kind))
        } else {
            find(&input_rows(), rel)
        };
        if let Some((name, at, kind)) = sub {
            return (format!("inputs.{name}"), inputs + at, kind);
        }
    } else if let Some(found) = find(&header_rows(), off).or_else(|| find(&status_rows(), off)) {
        return found;
    }
    (format!("byte {off}"), off, Kind::U8)
}

/// The first field in which two `SafetyStatus` payloads differ (the header's CRC last: it only
/// follows the rest), or `None` if they are identical.
pub fn first_difference(
    recorded: &SafetyStatus,
    replayed: &SafetyStatus,
) -> Option<FieldDifference> {
    first_difference_by(
        bytemuck::bytes_of(recorded),
        bytemuck::bytes_of(replayed),
        locate,
    )
}

/// An element of an array of structs at `array` (element rows `rows`), or None past it.
fn in_array<T>(
    off: usize,
    array: usize,
    len: usize,
    name: &str,
    rows: &[Row],
) -> Option<(String, usize, Kind)> {
    let rel = off.checked_sub(array)?;
    let k = rel / size_of::<T>();
    if k >= len {
        return None;
    }
    let base = array + k * size_of::<T>();
    find(rows, off - base).map(|(n, at, kind)| (format!("{name}[{k}].{n}"), base + at, kind))
}

fn locate_list(off: usize) -> (String, usize, Kind) {
    let rows: [Row; 4] = [
        (
            "frame_index",
            offset_of!(DetectionList, frame_index),
            Kind::U32,
            1,
        ),
        ("count", offset_of!(DetectionList, count), Kind::U32, 1),
        (
            "overflow_count",
            offset_of!(DetectionList, overflow_count),
            Kind::U32,
            1,
        ),
        (
            "_reserved",
            offset_of!(DetectionList, _reserved),
            Kind::U32,
            1,
        ),
    ];
    let boxes: [Row; 9] = [
        ("x_m", offset_of!(Detection, x_m), Kind::F32, 1),
        ("y_m", offset_of!(Detection, y_m), Kind::F32, 1),
        ("z_m", offset_of!(Detection, z_m), Kind::F32, 1),
        ("l_m", offset_of!(Detection, l_m), Kind::F32, 1),
        ("w_m", offset_of!(Detection, w_m), Kind::F32, 1),
        ("h_m", offset_of!(Detection, h_m), Kind::F32, 1),
        (
            "point_count",
            offset_of!(Detection, point_count),
            Kind::U32,
            1,
        ),
        ("yaw_rad", offset_of!(Detection, yaw_rad), Kind::F32, 1),
        (
            "time_of_validity_ns",
            offset_of!(Detection, time_of_validity_ns),
            Kind::U64,
            1,
        ),
    ];
    let array = offset_of!(DetectionList, boxes);
    in_array::<Detection>(
        off,
        array,
        ipc_schema::msg::DETECTION_CAPACITY,
        "boxes",
        &boxes,
    )
    .or_else(|| find(&header_rows(), off))
    .or_else(|| find(&rows, off))
    .unwrap_or_else(|| (format!("byte {off}"), off, Kind::U8))
}

fn locate_frame(off: usize) -> (String, usize, Kind) {
    let rows: [Row; 9] = [
        (
            "revolution",
            offset_of!(LidarFrame, revolution),
            Kind::U32,
            1,
        ),
        (
            "point_count",
            offset_of!(LidarFrame, point_count),
            Kind::U32,
            1,
        ),
        (
            "start_azimuth_rad",
            offset_of!(LidarFrame, start_azimuth_rad),
            Kind::F32,
            1,
        ),
        (
            "end_azimuth_rad",
            offset_of!(LidarFrame, end_azimuth_rad),
            Kind::F32,
            1,
        ),
        ("kind", offset_of!(LidarFrame, kind), Kind::U8, 1),
        ("frame", offset_of!(LidarFrame, frame), Kind::U8, 1),
        (
            "return_mode",
            offset_of!(LidarFrame, return_mode),
            Kind::U8,
            1,
        ),
        (
            "product_id",
            offset_of!(LidarFrame, product_id),
            Kind::U8,
            1,
        ),
        ("_reserved", offset_of!(LidarFrame, _reserved), Kind::U32, 1),
    ];
    let points: [Row; 7] = [
        ("x_m", offset_of!(LidarPoint, x_m), Kind::F32, 1),
        ("y_m", offset_of!(LidarPoint, y_m), Kind::F32, 1),
        ("z_m", offset_of!(LidarPoint, z_m), Kind::F32, 1),
        (
            "time_offset_ns",
            offset_of!(LidarPoint, time_offset_ns),
            Kind::U32,
            1,
        ),
        ("intensity", offset_of!(LidarPoint, intensity), Kind::U8, 1),
        ("ring", offset_of!(LidarPoint, ring), Kind::U8, 1),
        ("_reserved", offset_of!(LidarPoint, _reserved), Kind::U8, 2),
    ];
    let array = offset_of!(LidarFrame, points);
    let capacity = ipc_schema::msg::LIDAR_FRAME_CAPACITY;
    in_array::<LidarPoint>(off, array, capacity, "points", &points)
        .or_else(|| find(&header_rows(), off))
        .or_else(|| find(&rows, off))
        .unwrap_or_else(|| (format!("byte {off}"), off, Kind::U8))
}

fn locate_report(off: usize) -> (String, usize, Kind) {
    let rows: [Row; 11] = [
        ("dig_index", offset_of!(MapReport, dig_index), Kind::U32, 1),
        ("flags", offset_of!(MapReport, flags), Kind::U32, 1),
        (
            "excavated_volume_m3",
            offset_of!(MapReport, excavated_volume_m3),
            Kind::F32,
            1,
        ),
        (
            "bucket_volume_m3",
            offset_of!(MapReport, bucket_volume_m3),
            Kind::F32,
            1,
        ),
        (
            "cumulative_volume_m3",
            offset_of!(MapReport, cumulative_volume_m3),
            Kind::F32,
            1,
        ),
        (
            "progress_ratio",
            offset_of!(MapReport, progress_ratio),
            Kind::F32,
            1,
        ),
        (
            "grid_origin_x_m",
            offset_of!(MapReport, grid_origin_x_m),
            Kind::F32,
            1,
        ),
        (
            "grid_origin_y_m",
            offset_of!(MapReport, grid_origin_y_m),
            Kind::F32,
            1,
        ),
        (
            "cell_size_m",
            offset_of!(MapReport, cell_size_m),
            Kind::F32,
            1,
        ),
        ("rows", offset_of!(MapReport, rows), Kind::U16, 1),
        ("cols", offset_of!(MapReport, cols), Kind::U16, 1),
    ];
    let elevation = offset_of!(MapReport, elevation_m);
    let known = offset_of!(MapReport, known);
    if off >= known {
        let k = (off - known) / 4;
        return (format!("known[{k}]"), known + 4 * k, Kind::U32);
    }
    if off >= elevation {
        let k = (off - elevation) / 4;
        let (row, col) = (k / MAP_GRID_SIDE, k % MAP_GRID_SIDE);
        return (
            format!("elevation_m[{k}] (row {row}, column {col})"),
            elevation + 4 * k,
            Kind::F32,
        );
    }
    find(&header_rows(), off)
        .or_else(|| find(&rows, off))
        .unwrap_or_else(|| (format!("byte {off}"), off, Kind::U8))
}

/// The first field in which two map reports differ (the CRC last), or `None`.
pub fn first_report_difference(
    recorded: &MapReport,
    replayed: &MapReport,
) -> Option<FieldDifference> {
    first_difference_by(
        bytemuck::bytes_of(recorded),
        bytemuck::bytes_of(replayed),
        locate_report,
    )
}

/// The first field in which two detection lists differ (the CRC last), or `None`.
pub fn first_list_difference(
    recorded: &DetectionList,
    replayed: &DetectionList,
) -> Option<FieldDifference> {
    first_difference_by(
        bytemuck::bytes_of(recorded),
        bytemuck::bytes_of(replayed),
        locate_list,
    )
}

/// The first field in which two LiDAR frames differ (the CRC last), or `None`.
pub fn first_frame_difference(
    recorded: &LidarFrame,
    replayed: &LidarFrame,
) -> Option<FieldDifference> {
    first_difference_by(
        bytemuck::bytes_of(recorded),
        bytemuck::bytes_of(replayed),
        locate_frame,
    )
}

fn first_difference_by(
    a: &[u8],
    b: &[u8],
    locate: fn(usize) -> (String, usize, Kind),
) -> Option<FieldDifference> {
    let crc = size_of::<u32>();
    let off = a
        .iter()
        .zip(b)
        .enumerate()
        .skip(crc)
        .find(|(_, (x, y))| x != y)
        .map(|(k, _)| k)
        .or_else(|| a.iter().zip(b).position(|(x, y)| x != y))?;
    let (field, at, kind) = locate(off);
    let end = at + kind.size();
    Some(FieldDifference {
        field,
        offset: at,
        recorded: kind.show(a.get(at..end).unwrap_or(&[])),
        replayed: kind.show(b.get(at..end).unwrap_or(&[])),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status() -> Box<SafetyStatus> {
        bytemuck::allocation::zeroed_box()
    }

    #[test]
    fn a_changed_value_is_named_by_its_field() {
        let a = status();
        assert_eq!(first_difference(&a, &a), None);
        let mut b = a.clone();
        b.tracks[3].ttc_s = 2.5;
        let d = first_difference(&a, &b).expect("differs");
        assert_eq!(d.field, "tracks[3].ttc_s");
        assert_eq!((d.recorded.as_str(), d.replayed.as_str()), ("0.0", "2.5"));
        let mut b = a.clone();
        b.tracks[0].position_m[2] = 1.0;
        assert_eq!(
            first_difference(&a, &b).expect("d").field,
            "tracks[0].position_m[2]"
        );
        let mut b = a.clone();
        b.level = 2;
        b.header.payload_crc32 = 7;
        // the CRC only follows the fields: the field is named
        let d = first_difference(&a, &b).expect("d");
        assert_eq!((d.field.as_str(), d.replayed.as_str()), ("level", "2"));
        let mut b = a.clone();
        b.inputs.can_reads[1].frames = 4;
        assert_eq!(
            first_difference(&a, &b).expect("d").field,
            "inputs.can_reads[1].frames"
        );
        let mut b = a.clone();
        b.inputs.detection_takes[2].read_ns = 9;
        assert_eq!(
            first_difference(&a, &b).expect("d").field,
            "inputs.detection_takes[2].read_ns"
        );
        let mut b = a.clone();
        b.working_area.predicted_reach_m = 3.0;
        assert_eq!(
            first_difference(&a, &b).expect("d").field,
            "working_area.predicted_reach_m"
        );
        let mut b = a.clone();
        b.header.payload_crc32 = 1;
        assert_eq!(
            first_difference(&a, &b).expect("d").field,
            "header.payload_crc32"
        );
    }

    #[test]
    fn perception_outputs_are_named_by_their_fields() {
        let a: Box<DetectionList> = bytemuck::allocation::zeroed_box();
        assert_eq!(first_list_difference(&a, &a), None);
        let mut b = a.clone();
        b.boxes[5].time_of_validity_ns = 7;
        let d = first_list_difference(&a, &b).expect("d");
        assert_eq!(
            (d.field.as_str(), d.replayed.as_str()),
            ("boxes[5].time_of_validity_ns", "7")
        );
        let mut b = a.clone();
        b.count = 2;
        assert_eq!(first_list_difference(&a, &b).expect("d").field, "count");
        let mut b = a.clone();
        b.header.time_of_validity_ns = 3;
        assert_eq!(
            first_list_difference(&a, &b).expect("d").field,
            "header.time_of_validity_ns"
        );
        let f: Box<LidarFrame> = bytemuck::allocation::zeroed_box();
        let mut g = f.clone();
        g.points[32_767].ring = 15;
        let d = first_frame_difference(&f, &g).expect("d");
        assert_eq!(
            (d.field.as_str(), d.replayed.as_str()),
            ("points[32767].ring", "15")
        );
        let mut g = f.clone();
        g.points[2].y_m = 1.5;
        assert_eq!(
            first_frame_difference(&f, &g).expect("d").field,
            "points[2].y_m"
        );
        let r: Box<MapReport> = bytemuck::allocation::zeroed_box();
        let mut q = r.clone();
        q.elevation_m[129] = 0.25;
        let d = first_report_difference(&r, &q).expect("d");
        assert_eq!(d.field, "elevation_m[129] (row 1, column 1)");
        let mut q = r.clone();
        q.cumulative_volume_m3 = 0.5;
        assert_eq!(
            first_report_difference(&r, &q).expect("d").field,
            "cumulative_volume_m3"
        );
        let mut g = f.clone();
        g.end_azimuth_rad = 1.0;
        assert_eq!(
            first_frame_difference(&f, &g).expect("d").field,
            "end_azimuth_rad"
        );
    }
}
