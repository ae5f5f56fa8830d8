//! The CAN frames decoded per `ipc-schema/can/excavator.dbc`, one JSON channel per DBC message
//! (`/can/BrakeCommand`, `/can/MachineLvdt`, …): a message per frame with its id, its bytes,
//! its `Crc` and every signal as a field of its own in physical units (the names and factors of
//! `BusFrame::dbc_signals`, which the cantools test checks against the DBC), so that Foxglove's
//! Raw Messages and Plot panels read them (`/can/BrakeCommand.SafetyLevel`). A frame that does
//! not decode (unknown id, bad CRC, a value out of range) goes to `/can/undecodable` with the
//! reason. The raw `can` channel stays the record.

use crate::sink::{ChannelId, McapSink, SinkError};
use ipc_schema::can::{BrakeCommand, BusFrame, RawFrame, SafetyHeartbeat, SwingFrame, Triple};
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

fn schema(message: &str, signals: &[&str]) -> String {
    let mut props = Map::new();
    props.insert(
        "timestamp".into(),
        json!({"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}, "required": ["sec", "nsec"]}),
    );
    props.insert(
        "id".into(),
        json!({"type": "integer", "description": "11-bit CAN id"}),
    );
    props.insert(
        "data".into(),
        json!({"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 255}, "maxItems": 8, "description": "the frame's bytes"}),
    );
    props.insert(
        "Crc".into(),
        json!({"type": "integer", "minimum": 0, "maximum": 255}),
    );
    for s in signals {
        props.insert((*s).into(), json!({"type": "number"}));
    }
    let mut required: Vec<&str> = vec!["timestamp", "id", "data", "Crc"];
    required.extend(signals);
    json!({
        "title": format!("exc.can.{message}"),
        "description": format!("The CAN message {message} of excavator.dbc, decoded: every signal in physical units"),
        "type": "object",
        "properties": props,
        "required": required,
    })
    .to_string()
}

const UNDECODABLE_SCHEMA: &str = r#"{"title": "exc.can.Undecodable", "description": "A CAN frame that does not decode per excavator.dbc, with the reason", "type": "object", "properties": {"timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}, "required": ["sec", "nsec"]}, "id": {"type": "integer"}, "data": {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 255}, "maxItems": 8}, "error": {"type": "string"}}, "required": ["timestamp", "id", "data", "error"]}"#;

/// The decoded channels of one recording.
#[derive(Debug, Clone)]
pub struct DecodedCan {
    /// (DBC message name, channel).
    channels: Vec<(&'static str, ChannelId)>,
    undecodable: ChannelId,
}

impl DecodedCan {
    /// Adds a channel per DBC message and the undecodable channel.
    pub fn open<W: Write + Seek>(sink: &mut McapSink<W>) -> Result<Self, SinkError> {
        let mut channels = Vec::new();
        for f in one_of_each() {
            let d = f.dbc_signals();
            let names: Vec<&str> = d.signals().iter().map(|(n, _)| *n).collect();
            let ch = sink.add_json_channel(
                &format!("/can/{}", d.message),
                &format!("exc.can.{}", d.message),
                &schema(d.message, &names),
            )?;
            channels.push((d.message, ch));
        }
        let undecodable =
            sink.add_json_channel(UNDECODABLE_TOPIC, "exc.can.Undecodable", UNDECODABLE_SCHEMA)?;
        Ok(Self {
            channels,
            undecodable,
        })
    }

    /// The channel and JSON message of `frame`, received at `time_ns`.
    pub fn message(&self, frame: &RawFrame, time_ns: u64) -> (ChannelId, Vec<u8>) {
        let data: Vec<u8> = frame
            .data
            .get(..usize::from(frame.len))
            .unwrap_or(&frame.data)
            .to_vec();
        let decoded = BusFrame::decode(frame).map(|b| b.dbc_signals());
        let found = decoded.as_ref().ok().and_then(|d| {
            self.channels
                .iter()
                .find(|(m, _)| *m == d.message)
                .map(|(_, ch)| (*ch, d))
        });
        let (channel, v) = match (found, &decoded) {
            (Some((ch, d)), _) => {
                let mut m = Map::new();
                m.insert("timestamp".into(), crate::foxglove::time(time_ns));
                m.insert("id".into(), json!(frame.id));
                m.insert("data".into(), json!(data));
                m.insert("Crc".into(), json!(frame.data[0]));
                for (k, x) in d.signals() {
                    m.insert((*k).into(), json!(x));
                }
                (ch, Value::Object(m))
            }
            (None, Err(e)) => (
                self.undecodable,
                json!({"timestamp": crate::foxglove::time(time_ns), "id": frame.id, "data": data, "error": e.to_string()}),
            ),
            (None, Ok(d)) => (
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
        let d = DecodedCan::open(&mut sink).expect("open");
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
}
