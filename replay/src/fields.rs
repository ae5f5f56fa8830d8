//! Names for the bytes of a `SafetyStatus`: the field that holds a byte offset, with both
//! payloads' values of it, so that a difference reads "tracks[3].ttc_s: 2.41 recorded, 2.38
//! replayed" and not "byte 1,172". The offsets come from the structs (`offset_of!`), so the
//! table cannot drift from the layout.

use core::mem::{offset_of, size_of};
use ipc_schema::msg::{
    CanRead, CycleInputs, DetectionTake, SafetyStatus, TrackStatus, WorkingArea,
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

fn status_rows() -> [Row; 17] {
    let wa = offset_of!(SafetyStatus, working_area);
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
    let a = bytemuck::bytes_of(recorded);
    let b = bytemuck::bytes_of(replayed);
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
}
