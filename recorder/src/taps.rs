//! The recorder's inputs: one subscriber per iceoryx2 topic and one CAN bus participant, each
//! drained into the sink without waiting. A subscriber never slows its publisher (iceoryx2
//! drops a full subscriber queue's oldest sample, and the stream accounts count the gap).

use crate::sink::{can_record, ChannelId, McapSink, SinkError};
use crate::streams::Streams;
use ipc_schema::bus::CanBus;
use ipc_schema::transport::{Ipc, OpenError, Topic, TopicSubscriber};
use std::io::{Seek, Write};
use std::time::Duration;

/// A source drained into the sink.
pub trait Tap {
    /// The channel's topic.
    fn topic(&self) -> &str;
    /// Takes at most `max` messages that have arrived, stamping each with `clock()` read after
    /// the take, and writes them. Returns how many it took.
    fn drain(
        &mut self,
        sink: &mut dyn SinkWrite,
        streams: &mut Streams,
        clock: &mut dyn FnMut() -> u64,
        max: usize,
    ) -> Result<usize, TapError>;
    /// Messages taken that the subscriber's E2E check or validation refused (recorded all the
    /// same: a recording keeps what was on the wire).
    fn refused(&self) -> u64;
}

/// What a tap writes to (the recorder's queue to its writer thread), object-safe. It takes the
/// message's bytes by value (a payload is copied once out of shared memory) and, for a topic
/// with JSON channels, what derives them: they are encoded on the writer thread, never on the
/// poll (a safety status's scene of 19 tracks takes ~0.8 ms to encode, and at 100 Hz that
/// kept the polls so busy that subscriber queues overflowed).
pub trait SinkWrite {
    /// See [`McapSink::write`]; then, on the writer thread, `derived`'s messages from `data`
    /// with the same times.
    fn write_message(
        &mut self,
        channel: ChannelId,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: Vec<u8>,
        derived: Option<Derived>,
    ) -> Result<(), SinkError>;
}

/// The JSON channels derived from one topic's payloads, run on the writer thread.
pub trait DeriveJson: Send + Sync + std::fmt::Debug {
    /// Each derived channel's message from a payload's used bytes (as recorded).
    fn derive(&self, used: &[u8]) -> Result<Vec<(ChannelId, Vec<u8>)>, SinkError>;
}

/// A topic's derivations, shared by its tap and the queued messages.
pub type Derived = std::sync::Arc<dyn DeriveJson>;

/// The derivations of `M`: the payload is rebuilt from its used bytes (the rest zero, as its
/// publisher left it) and each view encoded.
struct TopicDerive<M: Topic> {
    views: Vec<(ChannelId, Derive<M>)>,
}

impl<M: Topic> std::fmt::Debug for TopicDerive<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TopicDerive")
            .field("topic", &M::NAME)
            .field("views", &self.views.len())
            .finish()
    }
}

impl<M: Topic> DeriveJson for TopicDerive<M> {
    fn derive(&self, used: &[u8]) -> Result<Vec<(ChannelId, Vec<u8>)>, SinkError> {
        let mut m: Box<M> = bytemuck::zeroed_box();
        let bytes = bytemuck::bytes_of_mut(&mut *m);
        let Some(head) = bytes.get_mut(..used.len()) else {
            return Err(SinkError::Encode {
                topic: M::NAME.into(),
                reason: format!(
                    "{} bytes recorded, more than the payload's {}",
                    used.len(),
                    std::mem::size_of::<M>()
                ),
            });
        };
        head.copy_from_slice(used);
        self.views
            .iter()
            .map(|(ch, view)| {
                serde_json::to_vec(&view(&m))
                    .map(|json| (*ch, json))
                    .map_err(|e| SinkError::Encode {
                        topic: format!("{} (its channel {})", M::NAME, ch.index()),
                        reason: e.to_string(),
                    })
            })
            .collect()
    }
}

/// A tap failed.
#[derive(Debug, thiserror::Error)]
pub enum TapError {
    /// The subscriber or the bus could not take a message.
    #[error("receiving from {topic:?}: {reason}")]
    Receive {
        /// Topic.
        topic: String,
        /// Why.
        reason: String,
    },
    /// The recorder's own message could not be encoded.
    #[error("encoding the {channel} message derived from {topic}: {reason}")]
    Encode {
        /// The derived channel.
        channel: String,
        /// What it is derived from.
        topic: String,
        /// Why.
        reason: String,
    },
    /// Writing failed.
    #[error(transparent)]
    Sink(#[from] SinkError),
}

/// A view of a payload for another channel (a Foxglove message, say).
pub type Derive<M> = fn(&M) -> serde_json::Value;

/// One iceoryx2 topic, with the JSON channels derived from it.
pub struct TopicTap<M: Topic> {
    subscriber: TopicSubscriber<M>,
    channel: ChannelId,
    views: Vec<(ChannelId, Derive<M>)>,
    derived: Option<Derived>,
    refused: u64,
}

impl<M: Topic> std::fmt::Debug for TopicTap<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TopicTap")
            .field("topic", &M::NAME)
            .field("channel", &self.channel)
            .field("views", &self.views.len())
            .finish()
    }
}

impl<M: Topic> TopicTap<M> {
    /// Subscribes to `M`'s topic on `ipc` and adds its raw channel to `sink`.
    pub fn open<W: Write + Seek>(ipc: &Ipc, sink: &mut McapSink<W>) -> Result<Self, OpenTapError> {
        let subscriber = ipc_schema::transport::TopicService::<M>::open(ipc)?.subscriber()?;
        let channel = sink.add_raw_channel(
            M::NAME,
            M::TYPE_NAME,
            std::mem::size_of::<M>(),
            ipc_schema::SCHEMA_VERSION,
        )?;
        Ok(Self {
            subscriber,
            channel,
            views: Vec::new(),
            derived: None,
            refused: 0,
        })
    }

    /// Also writes `derive(payload)` to a JSON channel `topic` of schema `schema_name`
    /// (`schema_json`), for every message.
    pub fn with_json<W: Write + Seek>(
        mut self,
        sink: &mut McapSink<W>,
        topic: &str,
        schema_name: &str,
        schema_json: &str,
        derive: Derive<M>,
    ) -> Result<Self, OpenTapError> {
        let ch = sink.add_json_channel(topic, schema_name, schema_json)?;
        self.views.push((ch, derive));
        self.derived = Some(std::sync::Arc::new(TopicDerive::<M> {
            views: self.views.clone(),
        }));
        Ok(self)
    }
}

/// A tap could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenTapError {
    /// The topic's service or subscriber.
    #[error(transparent)]
    Ipc(#[from] OpenError),
    /// The CAN bus.
    #[error(transparent)]
    Can(#[from] ipc_schema::bus::CanBusError),
    /// The sink's channel.
    #[error(transparent)]
    Sink(#[from] SinkError),
}

impl<M: Topic> Tap for TopicTap<M> {
    fn topic(&self) -> &str {
        M::NAME
    }

    fn drain(
        &mut self,
        sink: &mut dyn SinkWrite,
        streams: &mut Streams,
        clock: &mut dyn FnMut() -> u64,
        max: usize,
    ) -> Result<usize, TapError> {
        let mut taken = 0;
        while taken < max {
            let mut now = 0;
            let got = self
                .subscriber
                .receive_then_read(|| {
                    now = clock();
                    now
                })
                .map_err(|e| TapError::Receive {
                    topic: M::NAME.into(),
                    reason: e.to_string(),
                })?;
            let Some(d) = got else { break };
            taken += 1;
            if d.accepted().is_err() {
                self.refused += 1;
            }
            let m = d.unchecked();
            let h = *m.header();
            let bytes = bytemuck::bytes_of(m);
            let used = bytes.get(..m.used_len()).unwrap_or(bytes);
            sink.write_message(
                self.channel,
                now,
                h.publish_time_ns,
                used.to_vec(),
                self.derived.clone(),
            )?;
            streams.record(M::NAME, h.source, h.sequence);
        }
        Ok(taken)
    }

    fn refused(&self) -> u64 {
        self.refused
    }
}

/// The CAN topic's name in the file.
pub const CAN_TOPIC: &str = "can";

/// The CAN bus, as one more participant.
pub struct CanTap {
    bus: Box<dyn CanBus>,
    channel: ChannelId,
    decoded: crate::dbc::DecodedCan,
}

impl std::fmt::Debug for CanTap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CanTap")
            .field("bus", &self.bus.describe())
            .field("channel", &self.channel)
            .finish()
    }
}

impl CanTap {
    /// Records every frame of `bus` (its filters cleared: all ids), raw and decoded per the
    /// DBC of the profile ([`crate::dbc`]; `j1939`: the J1939 profile's groups).
    pub fn open<W: Write + Seek>(
        mut bus: Box<dyn CanBus>,
        sink: &mut McapSink<W>,
        j1939: Option<ipc_schema::j1939::Groups>,
    ) -> Result<Self, OpenTapError> {
        bus.set_filters(&[])?;
        let channel = sink.add_can_channel(CAN_TOPIC, &bus.describe())?;
        let decoded = crate::dbc::DecodedCan::open(sink, j1939)?;
        Ok(Self {
            bus,
            channel,
            decoded,
        })
    }
}

impl Tap for CanTap {
    fn topic(&self) -> &str {
        CAN_TOPIC
    }

    fn drain(
        &mut self,
        sink: &mut dyn SinkWrite,
        _streams: &mut Streams,
        clock: &mut dyn FnMut() -> u64,
        max: usize,
    ) -> Result<usize, TapError> {
        let mut taken = 0;
        while taken < max {
            let f = self
                .bus
                .receive(Duration::ZERO)
                .map_err(|e| TapError::Receive {
                    topic: CAN_TOPIC.into(),
                    reason: e.to_string(),
                })?;
            let Some(f) = f else { break };
            taken += 1;
            let now = clock();
            sink.write_message(
                self.channel,
                now,
                now,
                can_record(f.id, f.len, &f.data).to_vec(),
                None,
            )?;
            // a frame's DBC decoding is a few µs: done here, where its decoder's state is
            let (channel, json) = self.decoded.message(&f, now);
            sink.write_message(channel, now, now, json, None)?;
        }
        Ok(taken)
    }

    fn refused(&self) -> u64 {
        0
    }
}

/// Taps on every topic of ipc-schema (`transport`'s services), each adding its channel to
/// `sink`: perception's journaled datagrams (first, so that a packet is mostly logged before
/// what it produced), LiDAR frames, detections, machine state, safety status, stereo clouds,
/// map reports, mapping's input journal, log lines, heartbeats.
pub fn open_topic_taps<W: Write + Seek>(
    ipc: &Ipc,
    sink: &mut McapSink<W>,
) -> Result<Vec<Box<dyn Tap>>, OpenTapError> {
    use crate::foxglove as fg;
    use ipc_schema::msg::{
        DetectionList, Heartbeat, LidarFrame, LidarPacket, LogLine, MachineState, MapReport,
        MappingInputs, SafetyStatus, StereoCloud,
    };
    Ok(vec![
        Box::new(TopicTap::<LidarPacket>::open(ipc, sink)?),
        Box::new(TopicTap::<LidarFrame>::open(ipc, sink)?.with_json(
            sink,
            fg::LIDAR_CHANNEL,
            "foxglove.PointCloud",
            fg::POINT_CLOUD_SCHEMA,
            fg::lidar_point_cloud,
        )?),
        Box::new(TopicTap::<DetectionList>::open(ipc, sink)?.with_json(
            sink,
            fg::DETECTIONS_CHANNEL,
            "foxglove.SceneUpdate",
            fg::SCENE_UPDATE_SCHEMA,
            fg::detection_scene,
        )?),
        Box::new(TopicTap::<MachineState>::open(ipc, sink)?),
        Box::new(
            TopicTap::<SafetyStatus>::open(ipc, sink)?
                .with_json(
                    sink,
                    fg::SCENE_CHANNEL,
                    "foxglove.SceneUpdate",
                    fg::SCENE_UPDATE_SCHEMA,
                    fg::safety_scene,
                )?
                .with_json(
                    sink,
                    fg::STATUS_CHANNEL,
                    "exc.SafetyStatusPlot",
                    fg::STATUS_SCHEMA,
                    fg::safety_plot,
                )?,
        ),
        Box::new(TopicTap::<StereoCloud>::open(ipc, sink)?.with_json(
            sink,
            fg::STEREO_CHANNEL,
            "foxglove.PointCloud",
            fg::POINT_CLOUD_SCHEMA,
            fg::stereo_point_cloud,
        )?),
        Box::new(TopicTap::<MapReport>::open(ipc, sink)?.with_json(
            sink,
            fg::ELEVATION_CHANNEL,
            "foxglove.Grid",
            fg::GRID_SCHEMA,
            fg::elevation_grid,
        )?),
        Box::new(TopicTap::<MappingInputs>::open(ipc, sink)?),
        Box::new(TopicTap::<LogLine>::open(ipc, sink)?.with_json(
            sink,
            fg::LOG_CHANNEL,
            "foxglove.Log",
            fg::LOG_SCHEMA,
            fg::log_message,
        )?),
        Box::new(TopicTap::<Heartbeat>::open(ipc, sink)?),
    ])
}

/// The LiDAR's mount as a transform (`/tf`), written once a second of the clock so that a
/// reader that seeks anywhere has one close before.
#[derive(Debug)]
pub struct TransformTap {
    channel: ChannelId,
    mount: machine_model::config::LidarMount,
    last_ns: Option<u64>,
}

/// Between two transforms, ns.
const TRANSFORM_PERIOD_NS: u64 = 1_000_000_000;

impl TransformTap {
    /// Adds the `/tf` channel for `mount`.
    pub fn open<W: Write + Seek>(
        mount: machine_model::config::LidarMount,
        sink: &mut McapSink<W>,
    ) -> Result<Self, OpenTapError> {
        let channel = sink.add_json_channel(
            crate::foxglove::TF_CHANNEL,
            "foxglove.FrameTransform",
            crate::foxglove::FRAME_TRANSFORM_SCHEMA,
        )?;
        Ok(Self {
            channel,
            mount,
            last_ns: None,
        })
    }
}

impl Tap for TransformTap {
    fn topic(&self) -> &str {
        crate::foxglove::TF_CHANNEL
    }

    fn drain(
        &mut self,
        sink: &mut dyn SinkWrite,
        _streams: &mut Streams,
        clock: &mut dyn FnMut() -> u64,
        _max: usize,
    ) -> Result<usize, TapError> {
        let now = clock();
        if self
            .last_ns
            .is_some_and(|t| now.saturating_sub(t) < TRANSFORM_PERIOD_NS)
        {
            return Ok(0);
        }
        self.last_ns = Some(now);
        let json = serde_json::to_vec(&crate::foxglove::lidar_transform(&self.mount, now))
            .map_err(|e| TapError::Encode {
                channel: crate::foxglove::TF_CHANNEL.into(),
                topic: "the machine file's [lidar] mount".into(),
                reason: e.to_string(),
            })?;
        sink.write_message(self.channel, now, now, json, None)?;
        // not counted as taken: a transform is the recorder's own, not a message that arrived
        Ok(0)
    }

    fn refused(&self) -> u64 {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sink::{McapSink, SinkOptions};
    use bytemuck::Zeroable;
    use ipc_schema::e2e::Message;
    use ipc_schema::msg::SafetyStatus;

    fn status_with_track_4() -> SafetyStatus {
        let mut s = SafetyStatus::zeroed();
        s.track_count = 1;
        s.tracks[0].id = 4;
        s.tracks[0].level = 2;
        s
    }

    /// The writer rebuilds a payload from its used bytes alone (a status of one track records
    /// far less than its size) and encodes each view of it.
    #[test]
    fn a_view_is_encoded_from_the_recorded_bytes_alone() {
        let mut sink = McapSink::create(std::io::Cursor::new(Vec::new()), SinkOptions::default())
            .expect("sink");
        let ch = sink
            .add_json_channel("/scene", "foxglove.SceneUpdate", "{}")
            .expect("channel");
        let d = TopicDerive::<SafetyStatus> {
            views: vec![(ch, crate::foxglove::safety_scene)],
        };
        let s = status_with_track_4();
        let used = &bytemuck::bytes_of(&s)[..s.used_len()];
        assert!(used.len() < std::mem::size_of::<SafetyStatus>());
        let out = d.derive(used).expect("derive");
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].0, ch);
        let v: serde_json::Value = serde_json::from_slice(&out[0].1).expect("JSON");
        let ids: Vec<&str> = v["entities"]
            .as_array()
            .expect("entities")
            .iter()
            .filter_map(|e| e["id"].as_str())
            .collect();
        assert_eq!(ids, ["track-4", "working-areas"]);
    }

    /// More bytes than the payload holds (a corrupt record) is an error naming the topic, not
    /// a panic.
    #[test]
    fn more_bytes_than_the_payload_is_an_error() {
        let d = TopicDerive::<SafetyStatus> { views: Vec::new() };
        let too_long = vec![0u8; std::mem::size_of::<SafetyStatus>() + 1];
        let e = d.derive(&too_long).expect_err("too long").to_string();
        assert!(e.contains("safety_status"), "{e}");
    }
}
