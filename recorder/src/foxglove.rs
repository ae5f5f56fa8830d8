//! The Foxglove channels: what Foxglove's 3D and Plot panels draw, in Foxglove's well-known
//! schemas with JSON encoding (the schema records are the JSON Schemas of
//! `@foxglove/schemas` 2.1.0, vendored in `recorder/schemas/`, MIT).
//!
//! JSON rather than protobuf: the payloads are already exact bytes in the raw channels, so
//! these channels are for looking, and JSON needs no code generation, reads in any tool, and
//! Foxglove's JSON Schemas can check every message independently (the test does). A point
//! cloud's `data` is the payload's own point array (base64): its fields are read at their
//! offsets in the `#[repr(C)]` point, so nothing is repacked.
//!
//! | channel | schema | from |
//! |---|---|---|
//! | `/foxglove/lidar` | `foxglove.PointCloud` | `lidar_cloud` (frame `lidar` or `machine`) |
//! | `/foxglove/stereo` | `foxglove.PointCloud` | `stereo_cloud` (frame `machine`) |
//! | `/foxglove/scene` | `foxglove.SceneUpdate` | `safety_status`: one entity per track (stable id `track-N`, a box coloured by level, velocity arrow, predicted position), the working areas as circles (actual, predicted, maximum reach) |
//! | `/foxglove/detections` | `foxglove.SceneUpdate` | `detections`: each box as an entity of its own (`det-LIST-K`, 0.3 s) |
//! | `/foxglove/status` | `exc.SafetyStatusPlot` (own JSON Schema) | `safety_status`: level, brake, per track TTC and warning index (`null` when not closing), for the Plot panel |
//! | `/foxglove/elevation` | `foxglove.Grid` | `map_report`: the elevation map, a FLOAT32 `elevation` per cell (m, NaN where the ground was never seen), its corner at the grid's origin in frame `machine` |
//! | `/foxglove/log` | `foxglove.Log` | `log`: every process's log lines (`name` the process, `file` the Rust module that logged, `line` 0) |
//! | `/tf` | `foxglove.FrameTransform` | the machine file's `[lidar]` mount: `machine` → `lidar`, once a second |

use base64::Engine as _;
use ipc_schema::msg::{
    DetectionList, LidarFrame, LogLevel, LogLine, MapReport, ProcessKind, SafetyStatus, StereoCloud,
};
use serde_json::{json, Value};

/// JSON Schema of `foxglove.PointCloud`.
pub const POINT_CLOUD_SCHEMA: &str = include_str!("../schemas/foxglove.PointCloud.json");
/// JSON Schema of `foxglove.SceneUpdate`.
pub const SCENE_UPDATE_SCHEMA: &str = include_str!("../schemas/foxglove.SceneUpdate.json");
/// JSON Schema of `foxglove.FrameTransform`.
pub const FRAME_TRANSFORM_SCHEMA: &str = include_str!("../schemas/foxglove.FrameTransform.json");
/// JSON Schema of `foxglove.Grid`.
pub const GRID_SCHEMA: &str = include_str!("../schemas/foxglove.Grid.json");
/// JSON Schema of `foxglove.Log`.
pub const LOG_SCHEMA: &str = include_str!("../schemas/foxglove.Log.json");
/// JSON Schema of the status channel (the stack's own).
pub const STATUS_SCHEMA: &str = r#"{
  "title": "exc.SafetyStatusPlot",
  "description": "safety-core's status per cycle, for plotting: levels 0 SAFE, 1 WARNING, 2 EMERGENCY; times in s, null when not closing",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}, "required": ["sec", "nsec"]},
    "level": {"type": "integer", "minimum": 0, "maximum": 2},
    "predicted_level": {"type": "integer", "minimum": 0, "maximum": 2},
    "current_level": {"type": "integer", "minimum": 0, "maximum": 2},
    "brake": {"type": "boolean"},
    "fault_reasons": {"type": "integer", "minimum": 0},
    "actual_reach_m": {"type": "number"},
    "predicted_reach_m": {"type": "number"},
    "tracks": {"type": "array", "items": {"type": "object", "properties": {
      "id": {"type": "integer", "minimum": 0},
      "level": {"type": "integer", "minimum": 0, "maximum": 2},
      "range_m": {"type": "number"},
      "ttc_s": {"type": ["number", "null"]},
      "ttc_predicted_s": {"type": ["number", "null"]},
      "warning_index": {"type": ["number", "null"]}
    }, "required": ["id", "level", "range_m", "ttc_s", "ttc_predicted_s", "warning_index"]}}
  },
  "required": ["timestamp", "level", "predicted_level", "current_level", "brake", "fault_reasons", "actual_reach_m", "predicted_reach_m", "tracks"]
}
"#;

/// Channel names.
pub const LIDAR_CHANNEL: &str = "/foxglove/lidar";
/// Channel names.
pub const STEREO_CHANNEL: &str = "/foxglove/stereo";
/// Channel names.
pub const SCENE_CHANNEL: &str = "/foxglove/scene";
/// Channel names.
pub const DETECTIONS_CHANNEL: &str = "/foxglove/detections";
/// Channel names.
pub const STATUS_CHANNEL: &str = "/foxglove/status";
/// Channel names.
pub const TF_CHANNEL: &str = "/tf";
/// The elevation map.
pub const ELEVATION_CHANNEL: &str = "/foxglove/elevation";
/// The processes' log lines.
pub const LOG_CHANNEL: &str = "/foxglove/log";

/// The machine frame's name (origin on the swing axis at ground level, x forward).
pub const MACHINE_FRAME: &str = "machine";
/// The LiDAR's frame.
pub const LIDAR_FRAME: &str = "lidar";

/// How long a track's or the working areas' entity stays drawn without a newer status, ns
/// (statuses come every 10 ms; a stopped safety core's last picture fades).
const ENTITY_LIFETIME_NS: u64 = 300_000_000;
/// The body drawn for a track (a worker-sized box), m.
const TRACK_BOX_M: [f64; 3] = [0.5, 0.5, 1.8];
/// Segments of a working-area circle.
const CIRCLE_SEGMENTS: usize = 72;

/// Foxglove's time and duration alike: `{sec, nsec}`.
pub(crate) fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn identity_pose() -> Value {
    pose([0.0; 3], [0.0, 0.0, 0.0, 1.0])
}

fn pose(p: [f64; 3], q: [f64; 4]) -> Value {
    json!({"position": {"x": p[0], "y": p[1], "z": p[2]},
           "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}})
}

/// Quaternion `[x, y, z, w]` of a rotation by `yaw` about z.
fn yaw_quaternion(yaw_rad: f64) -> [f64; 4] {
    let (s, c) = (yaw_rad / 2.0).sin_cos();
    [0.0, 0.0, s, c]
}

/// Colour per safety level: SAFE green, WARNING amber, EMERGENCY red (unknown codes red).
fn level_colour(level: u8, alpha: f64) -> Value {
    let (r, g, b) = match level {
        0 => (0.2, 0.8, 0.2),
        1 => (1.0, 0.7, 0.0),
        _ => (0.9, 0.1, 0.1),
    };
    json!({"r": r, "g": g, "b": b, "a": alpha})
}

/// A finite value, or `null` (JSON has no infinity; +inf means "not closing").
fn finite_or_null(v: f32) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// `points` as a cloud whose fields are at their offsets in `P`.
fn point_cloud<P: bytemuck::Pod>(
    tov_ns: u64,
    frame_id: &str,
    fields: Value,
    points: &[P],
) -> Value {
    json!({
        "timestamp": time(tov_ns),
        "frame_id": frame_id,
        "pose": identity_pose(),
        "point_stride": std::mem::size_of::<P>(),
        "fields": fields,
        "data": base64::engine::general_purpose::STANDARD.encode(bytemuck::cast_slice::<P, u8>(points)),
    })
}

/// A LiDAR frame as `foxglove.PointCloud`: x, y, z (FLOAT32), intensity and ring (UINT8) at
/// their offsets in `LidarPoint`.
pub fn lidar_point_cloud(f: &LidarFrame) -> Value {
    let frame = if f.frame == ipc_schema::msg::CoordFrame::Machine as u8 {
        MACHINE_FRAME
    } else {
        LIDAR_FRAME
    };
    let fields = json!([
        {"name": "x", "offset": 0, "type": 7},
        {"name": "y", "offset": 4, "type": 7},
        {"name": "z", "offset": 8, "type": 7},
        {"name": "intensity", "offset": 16, "type": 1},
        {"name": "ring", "offset": 17, "type": 1},
    ]);
    point_cloud(
        f.header.time_of_validity_ns,
        frame,
        fields,
        f.valid_points(),
    )
}

/// A process's log line as `foxglove.Log`: `name` is the process, `file` the Rust module that
/// logged it (its `log` target), `line` 0 (not carried); a line cut at the message's capacity
/// ends in "…".
pub fn log_message(l: &LogLine) -> Value {
    let level = match LogLevel::try_from(l.level) {
        Ok(LogLevel::Trace | LogLevel::Debug) => 1,
        Ok(LogLevel::Info) => 2,
        Ok(LogLevel::Warn) => 3,
        Ok(LogLevel::Error) => 4,
        Err(_) => 0,
    };
    let name = match ProcessKind::try_from(l.process) {
        Ok(ProcessKind::Perception) => "perception",
        Ok(ProcessKind::SafetyCore) => "safety-core",
        Ok(ProcessKind::Mapping) => "mapping",
        Ok(ProcessKind::Recorder) => "recorder",
        Ok(ProcessKind::Simulator) => "hil-sim",
        Err(_) => "unknown",
    };
    let mut message = l.text_str().to_string();
    if l.truncated != 0 {
        message.push('…');
    }
    json!({
        "timestamp": time(l.header.time_of_validity_ns),
        "level": level,
        "message": message,
        "name": name,
        "file": l.target_str(),
        "line": 0,
    })
}

/// A map report's elevation map as `foxglove.Grid` in the machine frame: the used rows and
/// columns, row-major with x along a row (as mapping fills it), one FLOAT32 `elevation` per
/// cell, NaN where the cell was never observed (the report's `known` bit clear).
pub fn elevation_grid(r: &MapReport) -> Value {
    use ipc_schema::msg::MAP_GRID_SIDE;
    let (rows, cols) = (
        usize::from(r.rows).min(MAP_GRID_SIDE),
        usize::from(r.cols).min(MAP_GRID_SIDE),
    );
    let mut data = Vec::with_capacity(rows * cols * 4);
    for row in 0..rows {
        for col in 0..cols {
            let k = row * MAP_GRID_SIDE + col;
            let known = r
                .known
                .get(k / 32)
                .is_some_and(|w| w & (1 << (k % 32)) != 0);
            let h = match r.elevation_m.get(k) {
                Some(h) if known => *h,
                _ => f32::NAN,
            };
            data.extend_from_slice(&h.to_le_bytes());
        }
    }
    json!({
        "timestamp": time(r.header.time_of_validity_ns),
        "frame_id": MACHINE_FRAME,
        "pose": pose([f64::from(r.grid_origin_x_m), f64::from(r.grid_origin_y_m), 0.0], [0.0, 0.0, 0.0, 1.0]),
        "column_count": cols,
        "cell_size": {"x": r.cell_size_m, "y": r.cell_size_m},
        "row_stride": cols * 4,
        "cell_stride": 4,
        "fields": [{"name": "elevation", "offset": 0, "type": 7}],
        "data": base64::engine::general_purpose::STANDARD.encode(&data),
    })
}

/// A stereo cloud as `foxglove.PointCloud` in the machine frame: x, y, z (FLOAT32) and the
/// colour's bytes (`rgba` is 0xRRGGBBAA, little-endian: alpha, blue, green, red in memory).
pub fn stereo_point_cloud(c: &StereoCloud) -> Value {
    let fields = json!([
        {"name": "x", "offset": 0, "type": 7},
        {"name": "y", "offset": 4, "type": 7},
        {"name": "z", "offset": 8, "type": 7},
        {"name": "alpha", "offset": 12, "type": 1},
        {"name": "blue", "offset": 13, "type": 1},
        {"name": "green", "offset": 14, "type": 1},
        {"name": "red", "offset": 15, "type": 1},
    ]);
    point_cloud(
        c.header.time_of_validity_ns,
        MACHINE_FRAME,
        fields,
        c.valid_points(),
    )
}

fn entity(id: String, tov_ns: u64) -> Value {
    json!({
        "timestamp": time(tov_ns),
        "frame_id": MACHINE_FRAME,
        "id": id,
        "lifetime": time(ENTITY_LIFETIME_NS),
        "frame_locked": false,
        "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
        "lines": [], "triangles": [], "texts": [], "models": [],
    })
}

fn circle(radius_m: f64, colour: Value) -> Value {
    let points: Vec<Value> = (0..CIRCLE_SEGMENTS)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / CIRCLE_SEGMENTS as f64;
            json!({"x": radius_m * a.cos(), "y": radius_m * a.sin(), "z": 0.0})
        })
        .collect();
    json!({
        "type": 1, "pose": identity_pose(), "thickness": 0.03, "scale_invariant": false,
        "points": points, "color": colour, "colors": [], "indices": [],
    })
}

/// A safety status as `foxglove.SceneUpdate`: an entity per track (box coloured by its level,
/// velocity arrow, sphere at the position predicted 1 s ahead, its id as text) and one for the
/// working areas (circles of the actual, predicted and maximum reach).
pub fn safety_scene(s: &SafetyStatus) -> Value {
    let tov = s.header.time_of_validity_ns;
    let mut entities: Vec<Value> = Vec::with_capacity(s.valid_tracks().len() + 1);
    for t in s.valid_tracks() {
        let mut e = entity(format!("track-{}", t.id), tov);
        let p = t.position_m.map(f64::from);
        let centre = [p[0], p[1], p[2] + TRACK_BOX_M[2] / 2.0];
        let v = t.velocity_m_s.map(f64::from);
        let speed = v[0].hypot(v[1]);
        e["cubes"] = json!([{
            "pose": pose(centre, [0.0, 0.0, 0.0, 1.0]),
            "size": {"x": TRACK_BOX_M[0], "y": TRACK_BOX_M[1], "z": TRACK_BOX_M[2]},
            "color": level_colour(t.level, 0.6),
        }]);
        if speed > 0.05 {
            e["arrows"] = json!([{
                "pose": pose(centre, yaw_quaternion(v[1].atan2(v[0]))),
                "shaft_length": speed, "shaft_diameter": 0.05,
                "head_length": 0.2, "head_diameter": 0.15,
                "color": level_colour(t.level, 1.0),
            }]);
        }
        let q = t.predicted_position_m.map(f64::from);
        e["spheres"] = json!([{
            "pose": pose([q[0], q[1], q[2] + 0.9], [0.0, 0.0, 0.0, 1.0]),
            "size": {"x": 0.3, "y": 0.3, "z": 0.3},
            "color": level_colour(t.level, 0.35),
        }]);
        e["texts"] = json!([{
            "pose": pose([p[0], p[1], p[2] + TRACK_BOX_M[2] + 0.3], [0.0, 0.0, 0.0, 1.0]),
            "billboard": true, "font_size": 14.0, "scale_invariant": true,
            "color": level_colour(t.level, 1.0), "text": format!("T{}", t.id),
        }]);
        entities.push(e);
    }
    let w = &s.working_area;
    let mut areas = entity("working-areas".to_string(), tov);
    areas["lines"] = json!([
        circle(
            f64::from(w.actual_reach_m),
            level_colour(s.current_level, 0.9)
        ),
        circle(
            f64::from(w.predicted_reach_m),
            level_colour(s.predicted_level, 0.6)
        ),
        circle(
            f64::from(w.max_reach_m),
            json!({"r": 0.6, "g": 0.6, "b": 0.6, "a": 0.5})
        ),
    ]);
    entities.push(areas);
    json!({"deletions": [], "entities": entities})
}

/// A detection list as `foxglove.SceneUpdate`: one entity per box (`det-LIST-K`; a list holds
/// only the boxes that closed in its emission, so each box lives its 0.3 s on its own), a grey
/// wire-frame-like box at the box's pose and size.
pub fn detection_scene(d: &DetectionList) -> Value {
    let entities: Vec<Value> = d
        .valid_boxes()
        .iter()
        .enumerate()
        .map(|(k, b)| {
            let mut e = entity(format!("det-{}-{k}", d.frame_index), b.time_of_validity_ns);
            e["cubes"] = json!([{
                "pose": pose(
                    [f64::from(b.x_m), f64::from(b.y_m), f64::from(b.z_m)],
                    yaw_quaternion(f64::from(b.yaw_rad)),
                ),
                "size": {"x": b.l_m, "y": b.w_m, "z": b.h_m},
                "color": {"r": 0.7, "g": 0.7, "b": 0.75, "a": 0.35},
            }]);
            e
        })
        .collect();
    json!({"deletions": [], "entities": entities})
}

/// A safety status for the Plot panel ([`STATUS_SCHEMA`]).
pub fn safety_plot(s: &SafetyStatus) -> Value {
    let tracks: Vec<Value> = s
        .valid_tracks()
        .iter()
        .map(|t| {
            json!({
                "id": t.id, "level": t.level, "range_m": t.range_m,
                "ttc_s": finite_or_null(t.ttc_s),
                "ttc_predicted_s": finite_or_null(t.ttc_predicted_s),
                "warning_index": finite_or_null(t.warning_index),
            })
        })
        .collect();
    json!({
        "timestamp": time(s.header.time_of_validity_ns),
        "level": s.level, "predicted_level": s.predicted_level,
        "current_level": s.current_level, "brake": s.brake_request != 0,
        "fault_reasons": s.fault_reasons,
        "actual_reach_m": s.working_area.actual_reach_m,
        "predicted_reach_m": s.working_area.predicted_reach_m,
        "tracks": tracks,
    })
}

/// The LiDAR's mount as `foxglove.FrameTransform` (`machine` → `lidar`): machine = R · sensor
/// + position, R = Rz(yaw) · Ry(pitch) · Rx(roll) as in machine-model's `LidarMount`.
pub fn lidar_transform(mount: &machine_model::config::LidarMount, time_ns: u64) -> Value {
    let half = |deg: f32| (f64::from(deg).to_radians() / 2.0).sin_cos();
    let (sr, cr) = half(mount.roll_deg);
    let (sp, cp) = half(mount.pitch_deg);
    let (sy, cy) = half(mount.yaw_deg);
    // q = qz(yaw) · qy(pitch) · qx(roll)
    let q = [
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
        cy * cp * cr + sy * sp * sr,
    ];
    let p = mount.position_m.map(f64::from);
    json!({
        "timestamp": time(time_ns),
        "parent_frame_id": MACHINE_FRAME,
        "child_frame_id": LIDAR_FRAME,
        "translation": {"x": p[0], "y": p[1], "z": p[2]},
        "rotation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]},
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytemuck::Zeroable;

    /// The grid holds the used rows and columns with x along a row, NaN where the cell was
    /// never seen (values set by hand here, read back from the base64 bytes).
    #[test]
    fn the_elevation_grid_is_the_reports_cells() {
        use ipc_schema::msg::MAP_GRID_SIDE;
        let mut r = MapReport::zeroed();
        r.header.time_of_validity_ns = 2_000_000_000;
        (r.rows, r.cols, r.cell_size_m) = (2, 3, 0.25);
        (r.grid_origin_x_m, r.grid_origin_y_m) = (1.0, -0.5);
        for (row, col, h) in [(0, 0, 0.5f32), (0, 2, -0.25), (1, 1, 1.5)] {
            let k = row * MAP_GRID_SIDE + col;
            r.elevation_m[k] = h;
            r.known[k / 32] |= 1 << (k % 32);
        }
        // a value in a cell not marked known is not shown
        r.elevation_m[MAP_GRID_SIDE] = 9.0;
        let g = elevation_grid(&r);
        assert_eq!(
            (g["column_count"].as_u64(), g["row_stride"].as_u64()),
            (Some(3), Some(12))
        );
        assert_eq!(g["frame_id"], "machine");
        assert_eq!(g["pose"]["position"]["x"], 1.0);
        assert_eq!(g["pose"]["position"]["y"], -0.5);
        assert_eq!(g["cell_size"]["x"], 0.25);
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(g["data"].as_str().expect("data"))
            .expect("base64");
        let h: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        assert_eq!(h.len(), 6);
        assert_eq!((h[0], h[2], h[4]), (0.5, -0.25, 1.5));
        for k in [1, 3, 5] {
            assert!(h[k].is_nan(), "cell {k}: {}", h[k]);
        }
    }

    /// The transform's quaternion turns a sensor point as machine-model's rotation matrix does
    /// (an independent path: the quaternion product by hand against the matrix).
    #[test]
    fn the_lidar_transform_rotates_as_the_mount_does() {
        let mount = machine_model::config::LidarMount {
            position_m: [4.0, 0.5, 1.5],
            roll_deg: 10.0,
            pitch_deg: 35.0,
            yaw_deg: 180.0,
            rotation_hz: 10.0,
        };
        let t = lidar_transform(&mount, 1_500_000_000);
        assert_eq!(t["timestamp"], json!({"sec": 1, "nsec": 500_000_000}));
        let r = &t["rotation"];
        let q = ["x", "y", "z", "w"].map(|k| r[k].as_f64().expect("q"));
        let p = [0.3f64, -1.2, 2.0];
        // v' = q v q*, written out
        let (x, y, z, w) = (q[0], q[1], q[2], q[3]);
        let rot = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - z * w),
                2.0 * (x * z + y * w),
            ],
            [
                2.0 * (x * y + z * w),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - x * w),
            ],
            [
                2.0 * (x * z - y * w),
                2.0 * (y * z + x * w),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        let by_q: Vec<f64> = (0..3)
            .map(|i| {
                rot[i][0] * p[0]
                    + rot[i][1] * p[1]
                    + rot[i][2] * p[2]
                    + f64::from(mount.position_m[i])
            })
            .collect();
        let by_mount = mount.to_machine(p.map(|v| v as f32));
        for i in 0..3 {
            assert!(
                (by_q[i] - f64::from(by_mount[i])).abs() < 1e-5,
                "{by_q:?} vs {by_mount:?}"
            );
        }
    }

    /// A log line keeps its process, level (Foxglove's numbering: WARNING is 3), module and
    /// text; a cut line says so.
    #[test]
    fn a_log_line_maps_to_foxglove_log() {
        let mut l: LogLine = bytemuck::Zeroable::zeroed();
        l.header.time_of_validity_ns = 3_500_000_001;
        let long = "x".repeat(500);
        l.fill(
            ProcessKind::Mapping,
            LogLevel::Warn,
            "mapping::pass",
            &long,
            0,
        );
        let v = log_message(&l);
        assert_eq!(v["level"], 3);
        assert_eq!(v["name"], "mapping");
        assert_eq!(v["file"], "mapping::pass");
        assert_eq!(v["timestamp"]["sec"], 3);
        assert_eq!(v["timestamp"]["nsec"], 500_000_001);
        let m = v["message"].as_str().expect("message");
        assert!(m.ends_with('…') && m.starts_with("xxx"), "{m}");
        l.fill(
            ProcessKind::SafetyCore,
            LogLevel::Error,
            "safety_core",
            "brake",
            2,
        );
        let v = log_message(&l);
        assert_eq!(
            (v["level"].clone(), v["message"].clone()),
            (4.into(), "brake".into())
        );
    }

    /// A cloud's data is its points' own bytes, and the fields' offsets read them back.
    #[test]
    fn a_lidar_cloud_carries_its_points_bytes_at_the_fields_offsets() {
        let mut f = LidarFrame::zeroed();
        f.point_count = 2;
        f.points[1].x_m = 1.5;
        f.points[1].intensity = 200;
        f.header.time_of_validity_ns = 7;
        let v = lidar_point_cloud(&f);
        assert_eq!(v["frame_id"], LIDAR_FRAME);
        assert_eq!(v["point_stride"], 20);
        let data = base64::engine::general_purpose::STANDARD
            .decode(v["data"].as_str().expect("data"))
            .expect("base64");
        assert_eq!(data.len(), 40);
        assert_eq!(data[20..24], 1.5f32.to_le_bytes());
        assert_eq!(data[20 + 16], 200);
    }

    /// Each box is an entity of its own with the box's size and yaw.
    #[test]
    fn detection_boxes_become_entities() {
        let mut d = DetectionList::zeroed();
        d.frame_index = 9;
        d.count = 2;
        d.boxes[1].l_m = 0.6;
        d.boxes[1].yaw_rad = std::f32::consts::FRAC_PI_2;
        let e = &detection_scene(&d)["entities"];
        assert_eq!(e.as_array().expect("entities").len(), 2);
        assert_eq!(e[1]["id"], "det-9-1");
        let c = &e[1]["cubes"][0];
        assert!((c["size"]["x"].as_f64().expect("x") - 0.6).abs() < 1e-6);
        // a quarter turn: z = w = sin 45°
        let q = &c["pose"]["orientation"];
        assert!((q["z"].as_f64().expect("z") - q["w"].as_f64().expect("w")).abs() < 1e-6);
    }

    /// Tracks keep their id as the entity id, take their level's colour, and a track that is
    /// not closing plots null, not infinity.
    #[test]
    fn tracks_become_entities_and_plot_rows() {
        let mut s = SafetyStatus::zeroed();
        s.track_count = 1;
        s.tracks[0].id = 4;
        s.tracks[0].level = 2;
        s.tracks[0].velocity_m_s = [1.0, 0.0, 0.0];
        s.tracks[0].ttc_s = f32::INFINITY;
        s.tracks[0].warning_index = 0.5;
        s.working_area.actual_reach_m = 2.0;
        let scene = safety_scene(&s);
        let e = &scene["entities"];
        assert_eq!(e[0]["id"], "track-4");
        assert_eq!(e[0]["cubes"][0]["color"]["r"], 0.9);
        assert_eq!(e[0]["arrows"][0]["shaft_length"], 1.0);
        assert_eq!(e[1]["id"], "working-areas");
        assert_eq!(
            e[1]["lines"][0]["points"].as_array().expect("points").len(),
            72
        );
        let plot = safety_plot(&s);
        assert_eq!(plot["tracks"][0]["ttc_s"], Value::Null);
        assert_eq!(plot["tracks"][0]["warning_index"], 0.5);
    }
}
