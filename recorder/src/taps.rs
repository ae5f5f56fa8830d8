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

/// What a tap writes to (the recorder's queue to its writer thread), object-safe.
pub trait SinkWrite {
    /// See [`McapSink::write`].
    fn write_message(
        &mut self,
        channel: ChannelId,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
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
    /// Writing failed.
    #[error(transparent)]
    Sink(#[from] SinkError),
}

/// One iceoryx2 topic.
#[derive(Debug)]
pub struct TopicTap<M: Topic> {
    subscriber: TopicSubscriber<M>,
    channel: ChannelId,
    refused: u64,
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
            refused: 0,
        })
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
            sink.write_message(self.channel, now, h.publish_time_ns, used)?;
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
    /// Records every frame of `bus` (its filters cleared: all ids).
    pub fn open<W: Write + Seek>(
        mut bus: Box<dyn CanBus>,
        sink: &mut McapSink<W>,
    ) -> Result<Self, OpenTapError> {
        bus.set_filters(&[])?;
        let channel = sink.add_can_channel(CAN_TOPIC, &bus.describe())?;
        Ok(Self { bus, channel })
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
            sink.write_message(self.channel, now, now, &can_record(f.id, f.len, &f.data))?;
        }
        Ok(taken)
    }

    fn refused(&self) -> u64 {
        0
    }
}

/// Taps on every topic of ipc-schema (`transport`'s services), each adding its channel to
/// `sink`: LiDAR frames, detections, machine state, safety status, stereo clouds, map
/// reports, heartbeats.
pub fn open_topic_taps<W: Write + Seek>(
    ipc: &Ipc,
    sink: &mut McapSink<W>,
) -> Result<Vec<Box<dyn Tap>>, OpenTapError> {
    use ipc_schema::msg::{
        DetectionList, Heartbeat, LidarFrame, MachineState, MapReport, SafetyStatus, StereoCloud,
    };
    Ok(vec![
        Box::new(TopicTap::<LidarFrame>::open(ipc, sink)?),
        Box::new(TopicTap::<DetectionList>::open(ipc, sink)?),
        Box::new(TopicTap::<MachineState>::open(ipc, sink)?),
        Box::new(TopicTap::<SafetyStatus>::open(ipc, sink)?),
        Box::new(TopicTap::<StereoCloud>::open(ipc, sink)?),
        Box::new(TopicTap::<MapReport>::open(ipc, sink)?),
        Box::new(TopicTap::<Heartbeat>::open(ipc, sink)?),
    ])
}
