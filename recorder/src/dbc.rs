//! The CAN frames decoded per `ipc-schema/can/excavator.dbc` (the native profile) or
//! `excavator-j1939.dbc` (the J1939 profile, `ipc_schema::j1939::dbc`), one JSON channel per DBC
//! message (`/can/BrakeCommand`, `/can/MachineLvdt`, … or `/can/CxdCommand`, `/can/BJM1`, …): a message per frame with its id, its bytes,
//! its `Crc` and every signal as a field of its own in physical units (the names and factors of
//! `BusFrame::dbc_signals`, which the cantools test checks against the DBC), so that Foxglove's
//! Raw Messages and Plot panels read them (`/can/BrakeCommand.SafetyLevel`). A frame that does
//! not decode (unknown id, bad CRC, a value out of range) goes to `/can/undecodable` with the
//! reason. The raw `can` channel stays the record.

use crate::sink::{ChannelId, McapSink, SinkError};
use ipc_schema::can::{
    BrakeCommand, BusFrame, DbcSignals, RawFrame, SafetyHeartbeat, SwingFrame, Triple,
};
use serde_json::{json, Map, Value};
use std::io::{Seek, Write};

/// The channel of frames that do not decode.
pub const UNDECODABLE_TOPIC: &str = "/can/undecodable";

/// One frame of each DBC message (values irrelevant: for the names).
fn one_of_each() -> [BusFrame; 6] {
    let t = Triple::default();
    [
        BusFrame::Brake(BrakeCommand::default()),
        BusFrame::Heartbeat(SafetyHeartbeat::default()),
        BusFrame::Lvdt(t),
        BusFrame::HeadPressure(t),
        BusFrame::RodPressure(t),
        BusFrame::Swing(SwingFrame::default()),
    ]
}

fn schema(message: &str, signals: &[&str], crc: bool, dbc: &str) -> String {
    let mut props = Map::new();
    props.insert(
        "timestamp".into(),
        json!({"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}, "required": ["sec", "nsec"]}),
    );
    props.insert(
        "id".into(),
        json!({"type": "integer", "description": "the CAN id (11 bits, or 29 with bit 31 set on the J1939 profile)"}),
    );
    props.insert(
        "data".into(),
        json!({"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 255}, "maxItems": 8, "description": "the frame's bytes"}),
    );
    if crc {
        props.insert(
            "Crc".into(),
            json!({"type": "integer", "minimum": 0, "maximum": 255}),
        );
    }
    for s in signals {
        props.insert((*s).into(), json!({"type": "number"}));
    }
    let mut required: Vec<&str> = vec!["timestamp", "id", "data"];
    if crc {
        required.push("Crc");
    }
    required.extend(signals);
    json!({
        "title": format!("exc.can.{message}"),
        "description": format!("The CAN message {message} of {dbc}, decoded: every signal in physical units"),
        "type": "object",
        "properties": props,
        "required": required,
    })
    .to_string()
}

const UNDECODABLE_SCHEMA: &str = r#"{"title": "exc.can.Undecodable", "description": "A CAN frame that does not decode per excavator.dbc, with the reason", "type": "object", "properties": {"timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}, "required": ["sec", "nsec"]}, "id": {"type": "integer"}, "data": {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 255}, "maxItems": 8}, "error": {"type": "string"}}, "required": ["timestamp", "id", "data", "error"]}"#;

/// The J1939 profile's DBC messages and their signal tables.
fn j1939_messages() -> [(&'static str, &'static [ipc_schema::j1939::dbc::SignalDef]); 10] {
    use ipc_schema::j1939::dbc as d;
    [
        ("AddressClaimed", d::ADDRESS_CLAIMED),
        ("Request", d::REQUEST),
        ("CxdCommand", d::COMMAND),
        ("MachineReply", d::REPLY),
        ("CxdStatus", d::STATUS),
        ("MachineStrokes", d::STROKES),
        ("MachinePressureHead", d::HEAD_PRESSURE),
        ("MachinePressureRod", d::ROD_PRESSURE),
        ("MachineSwing", d::SWING),
        ("BJM1", d::BJM1),
    ]
}

/// The decoded channels of one recording.
#[derive(Debug, Clone)]
pub struct DecodedCan {
    /// (DBC message name, channel).
    channels: Vec<(&'static str, ChannelId)>,
    undecodable: ChannelId,
    /// The J1939 profile's groups (None: the native profile).
    j1939: Option<ipc_schema::j1939::Groups>,
}

impl DecodedCan {
    /// Adds a channel per DBC message of the profile (`j1939`: the J1939 profile's groups;
    /// None: the native profile) and the undecodable channel.
    pub fn open<W: Write + Seek>(
        sink: &mut McapSink<W>,
        j1939: Option<ipc_schema::j1939::Groups>,
    ) -> Result<Self, SinkError> {
        let mut channels = Vec::new();
        let mut add = |message: &'static str, names: Vec<&str>, crc: bool, dbc: &str| {
            let ch = sink.add_json_channel(
                &format!("/can/{message}"),
                &format!("exc.can.{message}"),
                &schema(message, &names, crc, dbc),
            )?;
            channels.push((message, ch));
            Ok::<(), SinkError>(())
        };
        if j1939.is_some() {
            for (message, defs) in j1939_messages() {
                let names = defs.iter().map(|d| d.name).collect();
                let crc = ipc_schema::j1939::dbc::has_crc(message);
                add(message, names, crc, "excavator-j1939.dbc")?;
            }
        } else {
            for f in one_of_each() {
                let d = f.dbc_signals();
                let names = d.signals().iter().map(|(n, _)| *n).collect();
                add(d.message, names, true, "excavator.dbc")?;
            }
        }
        let undecodable =
            sink.add_json_channel(UNDECODABLE_TOPIC, "exc.can.Undecodable", UNDECODABLE_SCHEMA)?;
        Ok(Self {
            channels,
            undecodable,
            j1939,
        })
    }

    /// The frame's DBC message and signals, or why it does not decode.
    fn decode(&self, frame: &RawFrame) -> Result<(DbcSignals, bool), String> {
        match &self.j1939 {
            Some(g) => ipc_schema::j1939::dbc::dbc_signals(frame, g)
                .map(|d| {
                    let crc = ipc_schema::j1939::dbc::has_crc(d.message);
                    (d, crc)
                })
                .map_err(|e| e.to_string()),
            None => BusFrame::decode(frame)
                .map(|b| (b.dbc_signals(), true))
                .map_err(|e| e.to_string()),
        }
    }

    /// The channel and JSON message of `frame`, received at `time_ns`.
    pub fn message(&self, frame: &RawFrame, time_ns: u64) -> (ChannelId, Vec<u8>) {
        let data: Vec<u8> = frame
            .data
            .get(..usize::from(frame.len))
            .unwrap_or(&frame.data)
            .to_vec();
        let decoded = self.decode(frame);
        let found = decoded.as_ref().ok().and_then(|(d, crc)| {
            self.channels
                .iter()
                .find(|(m, _)| *m == d.message)
                .map(|(_, ch)| (*ch, d, *crc))
        });
        let (channel, v) = match (found, &decoded) {
            (Some((ch, d, crc)), _) => {
                let mut m = Map::new();
                m.insert("timestamp".into(), crate::foxglove::time(time_ns));
                m.insert("id".into(), json!(frame.id));
                m.insert("data".into(), json!(data));
                if crc {
                    m.insert("Crc".into(), json!(frame.data[0]));
                }
                for (k, x) in d.signals() {
                    m.insert((*k).into(), json!(x));
                }
                (ch, Value::Object(m))
            }
            (None, Err(e)) => (
                self.undecodable,
                json!({"timestamp": crate::foxglove::time(time_ns), "id": frame.id, "data": data, "error": e}),
            ),
            (None, Ok((d, _))) => (
                self.undecodable,
                json!({"timestamp": crate::foxglove::time(time_ns), "id": frame.id, "data": data, "error": format!("no channel for the DBC message {}", d.message)}),
            ),
        };
        (channel, v.to_string().into_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    #[test]
    fn a_frame_goes_to_its_message_channel_with_its_signals() {
        let mut sink =
            McapSink::create(Cursor::new(Vec::new()), crate::sink::SinkOptions::default())
                .expect("sink");
        let d = DecodedCan::open(&mut sink, None).expect("open");
        let f = BusFrame::Brake(BrakeCommand {
            counter: 3,
            level: 2,
            brake: true,
            brake_hold: 1,
            decel_mrad_s2: 1500,
            fault_reasons: 4,
            cycle: 9,
        })
        .encode();
        let (ch, bytes) = d.message(&f, 1_500_000_000);
        let v: Value = serde_json::from_slice(&bytes).expect("json");
        assert_eq!(ch, d.channels[0].1);
        assert_eq!(v["id"], 0x080);
        assert_eq!(v["SafetyLevel"], 2.0);
        assert_eq!(v["SwingDecel"], 1.5);
        assert_eq!(v["Cycle"], 9.0);
        assert_eq!(v["timestamp"], json!({"sec": 1, "nsec": 500_000_000}));
        let mut bad = f;
        bad.data[0] ^= 0xFF;
        let (ch, bytes) = d.message(&bad, 0);
        assert_eq!(ch, d.undecodable);
        let v: Value = serde_json::from_slice(&bytes).expect("json");
        assert!(
            v["error"]
                .as_str()
                .expect("error")
                .to_lowercase()
                .contains("crc"),
            "{v}"
        );
    }

    /// On the J1939 profile: a CxD command to its channel with its DBC signals, a lever
    /// without a Crc field, and a frame of an unknown PGN to the undecodable channel.
    #[test]
    fn j1939_frames_go_to_their_messages() {
        let mut sink =
            McapSink::create(Cursor::new(Vec::new()), crate::sink::SinkOptions::default())
                .expect("sink");
        let c = machine_model::config::MachineConfig::thesis_default().expect("machine");
        let g = ipc_schema::j1939::Groups::from_config(&c.can.j1939);
        let d = DecodedCan::open(&mut sink, Some(g)).expect("open");
        let cmd = ipc_schema::j1939::cxd::CxdCommand {
            sequence: 7,
            intervention: ipc_schema::j1939::cxd::Intervention::Slow,
            brake_hold: 0,
            limit_ccw: ipc_schema::j1939::cxd::RateLimit::AtMost(0.5),
            limit_cw: ipc_schema::j1939::cxd::RateLimit::Unlimited,
            stop_decel_rad_s2: None,
            inhibit_ccw: false,
            inhibit_cw: false,
            inhibit_raise: false,
            inhibit_lower: false,
            level: 1,
        }
        .encode(&g.link)
        .expect("command");
        let (ch, bytes) = d.message(&cmd, 0);
        let v: Value = serde_json::from_slice(&bytes).expect("json");
        assert_eq!(ch, d.channels[2].1, "CxdCommand's channel");
        assert_eq!(v["Sequence"], 7.0);
        assert_eq!(v["Intervention"], 2.0);
        assert_eq!(v["SwingRateLimitCcw"], 0.5);
        assert_eq!(v["Crc"], cmd.data[0]);
        let lever = ipc_schema::j1939::joystick::SwingLever {
            deflection: 0.5,
            neutral: false,
        }
        .encode(g.lever_pgn, g.machine.ecu_address)
        .expect("lever");
        let (_, bytes) = d.message(&lever, 0);
        let v: Value = serde_json::from_slice(&bytes).expect("json");
        assert_eq!(v["Joystick1XAxisPosition"], 50.0);
        assert!(v.get("Crc").is_none(), "BJM1 has no CRC");
        let other = ipc_schema::j1939::J1939Id::broadcast(6, 0xFF99, 0x33)
            .frame(8, [0; 8])
            .expect("f");
        let (ch, bytes) = d.message(&other, 0);
        assert_eq!(ch, d.undecodable);
        let v: Value = serde_json::from_slice(&bytes).expect("json");
        assert!(
            v["error"].as_str().expect("error").contains("0xff99"),
            "{v}"
        );
    }
}
