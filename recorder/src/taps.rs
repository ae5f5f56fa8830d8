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
/// message's bytes by value: a derived JSON message is handed over as encoded, a payload is
/// copied once out of shared memory.
pub trait SinkWrite {
    /// See [`McapSink::write`].
    fn write_message(
        &mut self,
        channel: ChannelId,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: Vec<u8>,
    ) -> Result<(), SinkError>;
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
    /// A derived JSON message could not be encoded.
    #[error("encoding the {channel} message derived from {topic:?}: {reason}")]
    Encode {
        /// The derived channel.
        channel: String,
        /// The topic it is derived from.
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
    derived: Vec<(ChannelId, Derive<M>)>,
    refused: u64,
}

impl<M: Topic> std::fmt::Debug for TopicTap<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TopicTap")
            .field("topic", &M::NAME)
            .field("channel", &self.channel)
            .field("derived", &self.derived.len())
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
            derived: Vec::new(),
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
        self.derived.push((ch, derive));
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
            sink.write_message(self.channel, now, h.publish_time_ns, used.to_vec())?;
            streams.record(M::NAME, h.source, h.sequence);
            for (ch, derive) in &self.derived {
                let json = serde_json::to_vec(&derive(m)).map_err(|e| TapError::Encode {
                    channel: format!("channel {}", ch.index()),
                    topic: M::NAME.into(),
                    reason: e.to_string(),
                })?;
                sink.write_message(*ch, now, h.publish_time_ns, json)?;
            }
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
    /// DBC ([`crate::dbc`]).
    pub fn open<W: Write + Seek>(
        mut bus: Box<dyn CanBus>,
        sink: &mut McapSink<W>,
    ) -> Result<Self, OpenTapError> {
        bus.set_filters(&[])?;
        let channel = sink.add_can_channel(CAN_TOPIC, &bus.describe())?;
        let decoded = crate::dbc::DecodedCan::open(sink)?;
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
            )?;
            let (channel, json) = self.decoded.message(&f, now);
            sink.write_message(channel, now, now, json)?;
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
        sink.write_message(self.channel, now, now, json)?;
        // not counted as taken: a transform is the recorder's own, not a message that arrived
        Ok(0)
    }

    fn refused(&self) -> u64 {
        0
    }
}
