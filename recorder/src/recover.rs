//! A recording cut off (power loss, a killed recorder) has no summary and may end inside a
//! record. [`recover`] walks the file record by record from the start, keeps every whole chunk's
//! schemas, channels and messages and every whole attachment, and writes them to a new file
//! with a summary; it says at which byte offset the readable part ends and why. A file that is
//! not MCAP at all is refused with the offset where it stops being one.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// What [`recover`] found and wrote.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Recovered {
    /// Messages written to the new file.
    pub messages: u64,
    /// Chunks read whole.
    pub chunks: u64,
    /// Attachments kept.
    pub attachments: u64,
    /// Where the readable part of the file ends, bytes from its start (the file's length
    /// when it ended with its footer).
    pub readable_bytes: u64,
    /// Why reading stopped there: `complete` (footer and end magic), or what was wrong.
    pub ended: String,
}

/// The file could not be recovered at all.
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    /// It does not start as an MCAP file.
    #[error("not an MCAP file: no MCAP magic at byte offset 0 (its first bytes are {first:02x?})")]
    NotMcap {
        /// Its first bytes.
        first: Vec<u8>,
    },
    /// It is MCAP but nothing in it can be read: the first record is already damaged.
    #[error("nothing readable after byte offset {offset}: {reason}")]
    Unreadable {
        /// Offset.
        offset: u64,
        /// What was wrong.
        reason: String,
    },
    /// Writing the new file failed.
    #[error("writing the recovered file: {0}")]
    Write(String),
}

/// Reads `src` (a whole or cut-off MCAP file) and writes what is readable to `out`.
pub fn recover<W: Write + Seek>(src: &[u8], out: W) -> Result<Recovered, RecoverError> {
    let werr = |e: mcap::McapError| RecoverError::Write(e.to_string());
    let mut w = mcap::WriteOptions::new()
        .profile("exc")
        .library(concat!(
            "exc recorder ",
            env!("CARGO_PKG_VERSION"),
            " (recovered)"
        ))
        .compression(Some(mcap::Compression::Zstd))
        .create(out)
        .map_err(werr)?;
    let mut schemas: BTreeMap<u16, (String, String, Vec<u8>)> = BTreeMap::new();
    let mut channels: BTreeMap<u16, mcap::records::Channel> = BTreeMap::new();
    // the source file's channel id → the new file's
    let mut new_ids: BTreeMap<u16, u16> = BTreeMap::new();
    let mut found = Recovered {
        messages: 0,
        chunks: 0,
        attachments: 0,
        readable_bytes: mcap::MAGIC.len() as u64,
        ended: String::new(),
    };
    let mut failed: Option<RecoverError> = None;
    let end = crate::read::walk(src, |_, record| {
        let result = match record {
            mcap::records::Record::Schema { header, data } => {
                schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
                Ok(())
            }
            mcap::records::Record::Channel(c) => {
                channels.insert(c.id, c);
                Ok(())
            }
            mcap::records::Record::Message { header, data } => {
                let id = match new_ids.get(&header.channel_id) {
                    Some(id) => Some(*id),
                    // a message before its channel: not a recorder file's way
                    None => match channels.get(&header.channel_id) {
                        None => None,
                        Some(c) => {
                            let added = match schemas.get(&c.schema_id) {
                                Some((name, enc, data)) => w.add_schema(name, enc, data),
                                None => Ok(0),
                            }
                            .and_then(|schema_id| {
                                w.add_channel(schema_id, &c.topic, &c.message_encoding, &c.metadata)
                            });
                            match added {
                                Ok(id) => {
                                    new_ids.insert(header.channel_id, id);
                                    Some(id)
                                }
                                Err(e) => {
                                    failed = Some(werr(e));
                                    return std::ops::ControlFlow::Break(());
                                }
                            }
                        }
                    },
                };
                match id {
                    None => Ok(()),
                    Some(id) => {
                        let h = mcap::records::MessageHeader {
                            channel_id: id,
                            ..header
                        };
                        found.messages += 1;
                        w.write_to_known_channel(&h, &data)
                    }
                }
            }
            mcap::records::Record::Attachment { header, data, .. } => {
                found.attachments += 1;
                w.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
            }
            _ => Ok(()),
        };
        match result {
            Ok(()) => std::ops::ControlFlow::Continue(()),
            Err(e) => {
                failed = Some(werr(e));
                std::ops::ControlFlow::Break(())
            }
        }
    })
    .map_err(|crate::read::NotMcap { first }| RecoverError::NotMcap { first })?;
    if let Some(e) = failed {
        return Err(e);
    }
    found.chunks = end.chunks;
    found.readable_bytes = end.readable_bytes;
    found.ended = end.ended;
    if found.chunks == 0 && found.attachments == 0 && found.ended != "complete" {
        return Err(RecoverError::Unreadable {
            offset: found.readable_bytes,
            reason: found.ended,
        });
    }
    w.finish().map_err(werr)?;
    let mut out = w.into_inner();
    out.flush()
        .map_err(|e| RecoverError::Write(e.to_string()))?;
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sink::{McapSink, SinkOptions};
    use std::io::Cursor;

    fn recording(n: u64) -> Vec<u8> {
        let opts = SinkOptions {
            chunk_span_ns: 1_000,
            zstd_level: 1,
        };
        let mut sink = McapSink::create(Cursor::new(Vec::new()), opts).expect("sink");
        sink.attach("machine.toml", "application/toml", 0, b"[machine]")
            .expect("attach");
        let a = sink.add_raw_channel("t", "exc::v6::T", 1024, 4).expect("a");
        // payloads that do not compress away, so that the data section is most of the file
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for k in 0..n {
            let mut m = k.to_le_bytes().to_vec();
            for _ in 0..64 {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                m.extend_from_slice(&x.to_le_bytes());
            }
            sink.write(a, 100 * k, 100 * k, &m).expect("write");
        }
        sink.finish().expect("finish").into_inner()
    }

    /// Cut anywhere, a recording gives back its whole chunks as a file with a summary (which
    /// mcap's own reader then reads, summary and all), and says where the cut was.
    #[test]
    fn a_cut_off_recording_is_recovered_with_a_summary_and_the_cut_named() {
        let whole = recording(200);
        for share in [0.3, 0.55, 0.8] {
            let cut_at = (whole.len() as f64 * share) as usize;
            let mut out = Cursor::new(Vec::new());
            let r = recover(&whole[..cut_at], &mut out).expect("recover");
            assert!(r.messages > 0 && r.messages < 200, "{r:?}");
            assert!(r.readable_bytes <= cut_at as u64, "{r:?}");
            assert!(
                r.ended.contains("byte offset") || r.ended.contains("ends after"),
                "{r:?}"
            );
            assert_eq!(r.attachments, 1);
            let bytes = out.into_inner();
            let summary = mcap::Summary::read(&bytes)
                .expect("summary")
                .expect("a summary");
            assert_eq!(summary.stats.expect("stats").message_count, r.messages);
            // the messages are the first ones, in order, unchanged
            let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
                .expect("stream")
                .collect::<Result<_, _>>()
                .expect("messages");
            for (k, m) in msgs.iter().enumerate() {
                assert_eq!(m.data.get(..8), Some(&(k as u64).to_le_bytes()[..]));
                assert_eq!(m.data.len(), 8 + 64 * 8);
                assert_eq!(m.channel.topic, "t");
            }
        }
        // a whole file reads as complete
        let mut out = Cursor::new(Vec::new());
        let r = recover(&whole, &mut out).expect("recover");
        assert_eq!((r.messages, r.ended.as_str()), (200, "complete"));
    }

    #[test]
    fn what_is_not_mcap_or_has_nothing_readable_is_refused_with_the_offset() {
        let e = recover(b"PK\x03\x04 not mcap", Cursor::new(Vec::new())).unwrap_err();
        assert!(e.to_string().contains("byte offset 0"), "{e}");
        let whole = recording(10);
        // magic, then the header record cut in half
        let e = recover(&whole[..12], Cursor::new(Vec::new())).unwrap_err();
        assert!(e.to_string().contains("at byte offset 8"), "{e}");
    }
}
