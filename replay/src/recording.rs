//! A recording read as a stream of messages: channel ids resolved to topics, the raw payloads
//! and CAN records as the recorder wrote them, the machine file attached at the start. A
//! damaged or cut-off file ends the stream with an error naming the byte offset.

use std::collections::BTreeMap;
use std::ops::ControlFlow;

/// One recorded message.
#[derive(Debug, Clone, Copy)]
pub struct Recorded<'a> {
    /// The channel's topic.
    pub topic: &'a str,
    /// The recorder's clock when it took the message, ns.
    pub log_time_ns: u64,
    /// The producer's publish stamp, ns.
    pub publish_time_ns: u64,
    /// The bytes as recorded.
    pub data: &'a [u8],
    /// Byte offset of the chunk that holds it.
    pub chunk_offset: u64,
}

/// The recording could not be read to its end.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReadError {
    /// Not an MCAP file.
    #[error(transparent)]
    NotMcap(#[from] recorder::read::NotMcap),
    /// The file is cut off or damaged; everything before `offset` was read.
    #[error("the recording is damaged or cut off: {reason} (read up to byte offset {offset}; `recorder --recover` rewrites what is readable)")]
    Damaged {
        /// Where the readable part ends.
        offset: u64,
        /// What was wrong there.
        reason: String,
    },
}

/// What a stream of the whole file ended with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StreamEnd {
    /// Messages read.
    pub messages: u64,
    /// The reader stopped early (`ControlFlow::Break`).
    pub stopped: bool,
}

/// Calls `visit` for every message in file order (the recorder's log order, chunk by chunk);
/// `attachment(name, bytes)` for each attachment. Stops when `visit` breaks.
pub fn stream(
    src: &[u8],
    mut attachment: impl FnMut(&str, &[u8]),
    mut visit: impl FnMut(Recorded<'_>) -> ControlFlow<()>,
) -> Result<StreamEnd, ReadError> {
    let mut topics: BTreeMap<u16, String> = BTreeMap::new();
    let mut messages = 0u64;
    let mut stopped = false;
    let end = recorder::read::walk(src, |offset, record| {
        match record {
            mcap::records::Record::Channel(c) => {
                topics.insert(c.id, c.topic);
            }
            mcap::records::Record::Message { header, data } => {
                let Some(topic) = topics.get(&header.channel_id) else {
                    return ControlFlow::Continue(());
                };
                messages += 1;
                let flow = visit(Recorded {
                    topic,
                    log_time_ns: header.log_time,
                    publish_time_ns: header.publish_time,
                    data: &data,
                    chunk_offset: offset,
                });
                if flow.is_break() {
                    stopped = true;
                    return flow;
                }
            }
            mcap::records::Record::Attachment { header, data, .. } => {
                attachment(&header.name, &data);
            }
            _ => {}
        }
        ControlFlow::Continue(())
    })?;
    if stopped {
        return Ok(StreamEnd {
            messages,
            stopped: true,
        });
    }
    // a file whose data section is whole reads to its end; its summary is not needed here
    let data_whole = end.complete || end.ended.starts_with("the data section is whole");
    if !data_whole {
        return Err(ReadError::Damaged {
            offset: end.readable_bytes,
            reason: end.ended,
        });
    }
    Ok(StreamEnd {
        messages,
        stopped: false,
    })
}

/// A raw payload as recorded (its used length) back into the whole `#[repr(C)]` struct (the
/// rest is zero, as the publisher left it). `None` if it is longer than the struct.
pub fn payload<M: ipc_schema::Message>(data: &[u8]) -> Option<Box<M>> {
    let mut m: Box<M> = bytemuck::allocation::zeroed_box();
    let bytes = bytemuck::bytes_of_mut(m.as_mut());
    bytes.get_mut(..data.len())?.copy_from_slice(data);
    Some(m)
}

/// How much recording time a replayed message waits for its counterparts (the inputs a journal
/// names, or the other side's output): the recorder logs each topic in its own order, ns.
pub const INPUT_HORIZON_NS: u64 = 5_000_000_000;
/// At the end of a recording (or of a process), its last this much time may lack what the
/// recorder stopped taking first (every process is stopped at once), ns.
pub const RECORDING_TAIL_NS: u64 = 500_000_000;
/// Recorded inputs are kept this long behind what has been replayed, ns.
pub const KEEP_INPUTS_NS: u64 = 10_000_000_000;

/// Recorded messages of one topic kept by sequence number, so that a journal's take finds the
/// very message it took: the latest with that sequence published no later than it was read (a
/// restarted producer repeats sequence numbers; its earlier messages were published before).
pub struct BySequence<M> {
    map: BTreeMap<u64, Vec<Stored<M>>>,
}

struct Stored<M> {
    publish_ns: u64,
    log_ns: u64,
    msg: Box<M>,
}

impl<M> Default for BySequence<M> {
    fn default() -> Self {
        Self {
            map: BTreeMap::new(),
        }
    }
}

impl<M> std::fmt::Debug for BySequence<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "BySequence({} sequence numbers)", self.map.len())
    }
}

impl<M> BySequence<M> {
    /// Keeps a message with its sequence number, publish stamp and the recorder's log time.
    pub fn insert(&mut self, sequence: u64, publish_ns: u64, log_ns: u64, msg: Box<M>) {
        self.map.entry(sequence).or_default().push(Stored {
            publish_ns,
            log_ns,
            msg,
        });
    }

    /// The message a take of `sequence` at `read_ns` refers to; with `nearest_within_ns`, when
    /// none was published by then (clocks of two processes read a few µs apart), the one logged
    /// nearest to the read within that window.
    pub fn resolve(
        &self,
        sequence: u64,
        read_ns: u64,
        nearest_within_ns: Option<u64>,
    ) -> Option<&M> {
        let c = self.map.get(&sequence)?;
        c.iter()
            .filter(|l| l.publish_ns <= read_ns)
            .max_by_key(|l| l.publish_ns)
            .or_else(|| {
                let w = nearest_within_ns?;
                c.iter()
                    .filter(|l| l.log_ns.abs_diff(read_ns) < w)
                    .min_by_key(|l| l.log_ns.abs_diff(read_ns))
            })
            .map(|l| l.msg.as_ref())
    }

    /// Forgets what was logged before `log_ns`.
    pub fn forget_before(&mut self, log_ns: u64) {
        self.map.retain(|_, v| {
            v.retain(|l| l.log_ns >= log_ns);
            !v.is_empty()
        });
    }

    /// Sequence numbers kept.
    pub fn len(&self) -> usize {
        self.map.len()
    }

    /// Nothing kept.
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use recorder::sink::{McapSink, SinkOptions};
    use std::io::Cursor;

    fn file() -> Vec<u8> {
        let opts = SinkOptions {
            chunk_span_ns: 1_000,
            zstd_level: 1,
        };
        let mut sink = McapSink::create(Cursor::new(Vec::new()), opts).expect("sink");
        sink.attach("machine.toml", "application/toml", 0, b"[x]")
            .expect("attach");
        let a = sink.add_raw_channel("t", "exc::v6::T", 64, 5).expect("a");
        for k in 0..100u64 {
            sink.write(a, 500 * k, 400 * k, &[k as u8; 40])
                .expect("write");
        }
        sink.finish().expect("finish").into_inner()
    }

    #[test]
    fn every_message_in_order_then_a_cut_file_names_its_offset() {
        let f = file();
        let mut seen = Vec::new();
        let mut attached = Vec::new();
        let end = stream(
            &f,
            |name, bytes| attached.push((name.to_string(), bytes.to_vec())),
            |m| {
                seen.push((m.topic.to_string(), m.log_time_ns, m.data[0]));
                ControlFlow::Continue(())
            },
        )
        .expect("whole file");
        assert_eq!(end.messages, 100);
        assert_eq!(attached, [("machine.toml".to_string(), b"[x]".to_vec())]);
        assert!(seen
            .iter()
            .enumerate()
            .all(|(k, s)| s == &("t".to_string(), 500 * k as u64, k as u8)));
        let cut = &f[..f.len() / 4];
        match stream(cut, |_, _| {}, |_| ControlFlow::Continue(())) {
            Err(ReadError::Damaged { offset, reason }) => {
                assert!(offset > 8 && (offset as usize) < cut.len(), "{offset}");
                assert!(reason.contains("byte offset"), "{reason}");
            }
            other => panic!("a cut file must be refused: {other:?}"),
        }
        assert!(matches!(
            stream(b"not mcap at all", |_, _| {}, |_| ControlFlow::Continue(())),
            Err(ReadError::NotMcap(_))
        ));
    }
}
