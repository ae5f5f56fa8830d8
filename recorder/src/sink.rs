//! The MCAP file: one channel per topic with the payload's exact `#[repr(C)]` bytes, one for
//! the CAN frames, zstd chunks closed at least every [`SinkOptions::chunk_span_ns`] of log
//! time, and at the end the summary (statistics, chunk and message indexes) so that a reader
//! seeks without scanning.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// The message encoding of the raw payload channels: the producer's `#[repr(C)]` struct as
/// it lay in shared memory, little-endian, up to its used length (see [`RAW_SCHEMA_TEXT`]).
pub const RAW_ENCODING: &str = "x-exc-repr-c";
/// The message encoding of the raw CAN channel: [`CAN_RECORD_LEN`] bytes per frame.
pub const CAN_ENCODING: &str = "x-exc-can-frame";
/// Bytes per recorded CAN frame: the id (u32, little-endian; bit 31 set for a 29-bit id, as
/// Linux's `can_id`), data length (u8), three zero bytes, eight data bytes (unused ones zero).
pub const CAN_RECORD_LEN: usize = 16;

/// What every raw schema record says of its payload (followed by the type's own line).
pub const RAW_SCHEMA_TEXT: &str =
    "A #[repr(C)] payload of ipc-schema (crate ipc-schema, src/msg.rs), \
little-endian, starting with its 32-byte e2e Header (payload_crc32 u32, schema_version u16, \
source u16, sequence u64, time_of_validity_ns u64, publish_time_ns u64). A message holds the \
payload's used bytes (Message::used_len: header, counts and the occupied array slots); the \
rest of the struct is zero. The CRC-32 covers bytes 4..used_len.";

/// How the file is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SinkOptions {
    /// A chunk is closed once it spans this much log time, so that a file cut off by a power
    /// loss loses at most this much (plus what the OS had not written), ns.
    pub chunk_span_ns: u64,
    /// zstd level (1: fast; the recorder must keep up with the LiDAR and stereo clouds).
    pub zstd_level: u32,
}

impl Default for SinkOptions {
    fn default() -> Self {
        Self {
            chunk_span_ns: 500_000_000,
            zstd_level: 1,
        }
    }
}

/// Could not write the file.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    /// Opening or starting the file.
    #[error("cannot start the MCAP file: {0}")]
    Start(String),
    /// A channel could not be added.
    #[error("cannot add the channel for topic {topic:?}: {reason}")]
    Channel {
        /// Topic.
        topic: String,
        /// Why.
        reason: String,
    },
    /// A message could not be written (disk full, I/O error).
    #[error(
        "cannot write a message of topic {topic:?} to the MCAP file: {reason} (is the disk full?)"
    )]
    Write {
        /// Topic.
        topic: String,
        /// Why.
        reason: String,
    },
    /// A JSON channel's message could not be derived from its payload.
    #[error("cannot encode the JSON view of {topic}: {reason}")]
    Encode {
        /// The topic (and derived channel).
        topic: String,
        /// Why.
        reason: String,
    },
    /// Closing a chunk or writing the summary failed.
    #[error("cannot finish the MCAP file: {0}")]
    Finish(String),
}

/// A channel of the sink.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct ChannelId(u16);

impl ChannelId {
    /// Its place among the sink's channels, in the order they were added.
    pub fn index(self) -> usize {
        usize::from(self.0)
    }
}

/// What a channel is, as added (for a live view serving the same channels).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelDescription {
    /// Topic.
    pub topic: String,
    /// Schema name.
    pub schema_name: String,
    /// Schema encoding (`jsonschema`, or the raw ones).
    pub schema_encoding: String,
    /// Schema data.
    pub schema: Vec<u8>,
    /// Message encoding (`json`, or the raw ones).
    pub message_encoding: String,
}

/// A chunk is closed once its uncompressed records pass this size (or its log-time span,
/// whichever first): so no chunk the recorder writes holds more than this and one message.
pub const CHUNK_SIZE_BYTES: u64 = 64 * 1024 * 1024;

/// An MCAP file being written.
pub struct McapSink<W: Write + Seek> {
    writer: mcap::Writer<W>,
    options: SinkOptions,
    /// Per channel (by [`ChannelId::index`]): the file's channel id, topic and messages
    /// written (the MCAP sequence of the next).
    channels: Vec<(u16, String, u32)>,
    descriptions: Vec<ChannelDescription>,
    chunk_started_ns: Option<u64>,
}

impl<W: Write + Seek> std::fmt::Debug for McapSink<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapSink")
            .field("options", &self.options)
            .field("channels", &self.channels)
            .finish()
    }
}

impl<W: Write + Seek> McapSink<W> {
    /// Starts an MCAP file on `w` (profile `exc`, the recorder as library).
    pub fn create(w: W, options: SinkOptions) -> Result<Self, SinkError> {
        let writer = mcap::WriteOptions::new()
            .profile("exc")
            .library(concat!("exc recorder ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.zstd_level)
            // chunks are closed by log time (below), not by size alone: a large cap
            .chunk_size(Some(CHUNK_SIZE_BYTES))
            .create(w)
            .map_err(|e| SinkError::Start(e.to_string()))?;
        Ok(Self {
            writer,
            options,
            channels: Vec::new(),
            descriptions: Vec::new(),
            chunk_started_ns: None,
        })
    }

    /// Adds a raw payload channel `topic` whose schema is the payload type `type_name` of
    /// `size_bytes` bytes at `schema_version`.
    pub fn add_raw_channel(
        &mut self,
        topic: &str,
        type_name: &str,
        size_bytes: usize,
        schema_version: u16,
    ) -> Result<ChannelId, SinkError> {
        let text = format!(
            "{type_name}: {size_bytes} bytes, schema version {schema_version}.\n{RAW_SCHEMA_TEXT}\n"
        );
        let meta = BTreeMap::from([
            ("size_bytes".to_string(), size_bytes.to_string()),
            ("schema_version".to_string(), schema_version.to_string()),
        ]);
        self.add(
            topic,
            type_name,
            RAW_ENCODING,
            text.as_bytes(),
            RAW_ENCODING,
            meta,
        )
    }

    /// Adds a JSON channel `topic` whose schema is `schema_name` with the JSON Schema
    /// `schema_json` (Foxglove's encoding names: `jsonschema` and `json`).
    pub fn add_json_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_json: &str,
    ) -> Result<ChannelId, SinkError> {
        self.add(
            topic,
            schema_name,
            "jsonschema",
            schema_json.as_bytes(),
            "json",
            BTreeMap::new(),
        )
    }

    /// Adds the raw CAN channel `topic` for the bus `bus` (its description).
    pub fn add_can_channel(&mut self, topic: &str, bus: &str) -> Result<ChannelId, SinkError> {
        let text = format!(
            "A classic CAN data frame, {CAN_RECORD_LEN} bytes: the id (u32 little-endian; bit 31 \
             set for an extended 29-bit id, the 11- or 29-bit id in the low bits), data length \
             (u8), three zero bytes, 8 data bytes (unused ones zero). Frames and signals: \
             ipc-schema/can/excavator.dbc (native profile), ipc-schema/can/excavator-j1939.dbc \
             (J1939 profile).\n"
        );
        let meta = BTreeMap::from([("bus".to_string(), bus.to_string())]);
        self.add(
            topic,
            "exc.CanFrame",
            CAN_ENCODING,
            text.as_bytes(),
            CAN_ENCODING,
            meta,
        )
    }

    fn add(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_encoding: &str,
        schema: &[u8],
        message_encoding: &str,
        meta: BTreeMap<String, String>,
    ) -> Result<ChannelId, SinkError> {
        let err = |e: mcap::McapError| SinkError::Channel {
            topic: topic.to_string(),
            reason: e.to_string(),
        };
        let schema_id = self
            .writer
            .add_schema(schema_name, schema_encoding, schema)
            .map_err(err)?;
        let id = self
            .writer
            .add_channel(schema_id, topic, message_encoding, &meta)
            .map_err(err)?;
        let index = u16::try_from(self.channels.len()).map_err(|_| SinkError::Channel {
            topic: topic.to_string(),
            reason: "more than 65535 channels".into(),
        })?;
        self.channels.push((id, topic.to_string(), 0));
        self.descriptions.push(ChannelDescription {
            topic: topic.to_string(),
            schema_name: schema_name.to_string(),
            schema_encoding: schema_encoding.to_string(),
            schema: schema.to_vec(),
            message_encoding: message_encoding.to_string(),
        });
        Ok(ChannelId(index))
    }

    /// Writes one message on `channel`, received at `log_time_ns` and published at
    /// `publish_time_ns`. Closes the open chunk first when it spans the chunk span.
    pub fn write(
        &mut self,
        channel: ChannelId,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), SinkError> {
        let Some((file_id, topic, sequence)) = self.channels.get_mut(channel.index()) else {
            return Err(SinkError::Write {
                topic: format!("channel {}", channel.0),
                reason: "no such channel".into(),
            });
        };
        let header = mcap::records::MessageHeader {
            channel_id: *file_id,
            sequence: *sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        *sequence = sequence.wrapping_add(1);
        let topic = topic.clone();
        let started = *self.chunk_started_ns.get_or_insert(log_time_ns);
        if log_time_ns.saturating_sub(started) >= self.options.chunk_span_ns {
            self.writer.flush().map_err(|e| SinkError::Write {
                topic: topic.clone(),
                reason: e.to_string(),
            })?;
            self.chunk_started_ns = Some(log_time_ns);
        }
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| SinkError::Write {
                topic,
                reason: e.to_string(),
            })
    }

    /// Attaches a file (the machine file a run was given, say) as `name` of `media_type`.
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        time_ns: u64,
        data: &[u8],
    ) -> Result<(), SinkError> {
        self.writer
            .attach(&mcap::Attachment {
                log_time: time_ns,
                create_time: time_ns,
                name: name.to_string(),
                media_type: media_type.to_string(),
                data: std::borrow::Cow::Borrowed(data),
            })
            .map_err(|e| SinkError::Write {
                topic: format!("attachment {name}"),
                reason: e.to_string(),
            })
    }

    /// Messages written per channel, as (topic, count).
    /// Every channel added, in [`ChannelId`] order.
    pub fn descriptions(&self) -> &[ChannelDescription] {
        &self.descriptions
    }

    /// Messages written per channel (topic, count), in [`ChannelId`] order.
    pub fn counts(&self) -> Vec<(String, u64)> {
        self.channels
            .iter()
            .map(|(_, t, n)| (t.clone(), u64::from(*n)))
            .collect()
    }

    /// Closes the last chunk, writes the summary and footer and flushes the writer.
    pub fn finish(mut self) -> Result<W, SinkError> {
        self.writer
            .finish()
            .map_err(|e| SinkError::Finish(e.to_string()))?;
        let mut w = self.writer.into_inner();
        w.flush().map_err(|e| SinkError::Finish(e.to_string()))?;
        Ok(w)
    }
}

/// One CAN frame as the raw CAN channel records it.
pub fn can_record(id: u32, len: u8, data: &[u8; 8]) -> [u8; CAN_RECORD_LEN] {
    let mut r = [0u8; CAN_RECORD_LEN];
    r[..4].copy_from_slice(&id.to_le_bytes());
    r[4] = len;
    r[8..].copy_from_slice(data);
    r
}

/// A CAN channel's record read back (the inverse of [`can_record`]); `None` if it is not
/// [`CAN_RECORD_LEN`] bytes, its length is over 8 or its unused bytes are not zero.
pub fn parse_can_record(r: &[u8]) -> Option<ipc_schema::can::RawFrame> {
    use ipc_schema::can::{EXTENDED, EXTENDED_ID_MASK, STANDARD_ID_MASK};
    let r: &[u8; CAN_RECORD_LEN] = r.try_into().ok()?;
    let id = u32::from_le_bytes([r[0], r[1], r[2], r[3]]);
    let id_ok = if id & EXTENDED != 0 {
        id & !(EXTENDED | EXTENDED_ID_MASK) == 0
    } else {
        id <= STANDARD_ID_MASK
    };
    let len = r[4];
    let mut data = [0u8; 8];
    data.copy_from_slice(&r[8..]);
    let unused_zero = data.iter().skip(usize::from(len)).all(|&b| b == 0);
    (id_ok && len <= 8 && r[5..8] == [0, 0, 0] && unused_zero)
        .then_some(ipc_schema::can::RawFrame { id, len, data })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    #[test]
    fn a_can_record_reads_back() {
        let r = can_record(0x103, 6, &[1, 2, 3, 4, 5, 6, 0, 0]);
        let f = parse_can_record(&r).expect("record");
        assert_eq!((f.id, f.len, f.data), (0x103, 6, [1, 2, 3, 4, 5, 6, 0, 0]));
        // the layout by hand: id 0x103 LE in bytes 0-3, length in 4, data from 8
        assert_eq!(r[..9], [0x03, 0x01, 0, 0, 6, 0, 0, 0, 1]);
        assert_eq!(parse_can_record(&r[..15]), None);
        let mut bad = r;
        bad[4] = 9;
        assert_eq!(parse_can_record(&bad), None);
        let mut bad = r;
        bad[1] = 0x08; // 0x803: not an 11-bit id, and no extended flag
        assert_eq!(parse_can_record(&bad), None);
        // a J1939 address claim, 29-bit id with the extended flag
        let id = 0x18EE_FF80 | ipc_schema::can::EXTENDED;
        let r = can_record(id, 8, &[1; 8]);
        assert_eq!(r[..4], [0x80, 0xFF, 0xEE, 0x98]);
        let f = parse_can_record(&r).expect("extended record");
        assert!(f.is_extended() && f.raw_id() == 0x18EE_FF80);
    }

    /// What the sink writes reads back through mcap's own reader (messages, channels,
    /// schemas and the summary's statistics), and a chunk is closed once it spans the span.
    #[test]
    fn written_messages_read_back_with_their_channels_and_summary() {
        let opts = SinkOptions {
            chunk_span_ns: 1_000,
            zstd_level: 1,
        };
        let mut sink = McapSink::create(Cursor::new(Vec::new()), opts).expect("sink");
        let a = sink
            .add_raw_channel("lidar_cloud", "exc::v6::LidarFrame", 64, 4)
            .expect("a");
        let can = sink.add_can_channel("can", "shm:vcan0").expect("can");
        for k in 0..10u64 {
            sink.write(a, 500 * k, 400 * k, &[k as u8; 40])
                .expect("write");
            let rec = can_record(0x080, 8, &[1, 2, 3, 4, 5, 6, 7, k as u8]);
            sink.write(can, 500 * k + 1, 500 * k, &rec).expect("write");
        }
        assert_eq!(
            sink.counts(),
            [("lidar_cloud".to_string(), 10), ("can".to_string(), 10)]
        );
        let bytes = sink.finish().expect("finish").into_inner();
        let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
            .expect("stream")
            .collect::<Result<_, _>>()
            .expect("messages");
        assert_eq!(msgs.len(), 20);
        let first = &msgs[0];
        assert_eq!(first.channel.topic, "lidar_cloud");
        assert_eq!(first.channel.message_encoding, RAW_ENCODING);
        let schema = first.channel.schema.as_ref().expect("schema");
        assert_eq!(schema.name, "exc::v6::LidarFrame");
        assert!(String::from_utf8_lossy(&schema.data).contains("64 bytes, schema version 4"));
        let can_msgs: Vec<_> = msgs.iter().filter(|m| m.channel.topic == "can").collect();
        assert_eq!(
            can_msgs[3].data.as_ref(),
            &can_record(0x080, 8, &[1, 2, 3, 4, 5, 6, 7, 3])
        );
        assert_eq!(can_msgs[3].log_time, 1501);
        assert_eq!(can_msgs[3].publish_time, 1500);
        let summary = mcap::Summary::read(&bytes)
            .expect("summary")
            .expect("a summary");
        let stats = summary.stats.expect("statistics");
        assert_eq!(stats.message_count, 20);
        // 10 × 500 ns of log time in chunks of at most 1000 ns: at least 4 chunks
        assert!(
            summary.chunk_indexes.len() >= 4,
            "{}",
            summary.chunk_indexes.len()
        );
    }

    /// A file cut off in the middle (power loss) still gives its closed chunks' messages to a
    /// reader that does not need the summary.
    #[test]
    fn a_cut_off_file_keeps_its_closed_chunks() {
        let opts = SinkOptions {
            chunk_span_ns: 1_000,
            zstd_level: 1,
        };
        let mut sink = McapSink::create(Cursor::new(Vec::new()), opts).expect("sink");
        let a = sink.add_raw_channel("t", "exc::v6::T", 8, 4).expect("a");
        for k in 0..100u64 {
            sink.write(a, 100 * k, 100 * k, &k.to_le_bytes())
                .expect("write");
        }
        let bytes = sink.finish().expect("finish").into_inner();
        let cut = &bytes[..bytes.len() * 2 / 3];
        let mut n = 0;
        for m in
            mcap::MessageStream::new_with_options(cut, mcap::read::Options::IgnoreEndMagic.into())
                .expect("stream")
        {
            match m {
                Ok(_) => n += 1,
                Err(_) => break,
            }
        }
        assert!(n > 30 && n < 100, "{n} messages before the cut");
    }
}
