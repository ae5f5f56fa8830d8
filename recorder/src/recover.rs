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

/// Bytes of a record's opcode and length.
const RECORD_PREFIX: usize = 9;

/// Reads `src` (a whole or cut-off MCAP file) and writes what is readable to `out`.
pub fn recover<W: Write + Seek>(src: &[u8], out: W) -> Result<Recovered, RecoverError> {
    if !src.starts_with(mcap::MAGIC) {
        return Err(RecoverError::NotMcap {
            first: src.iter().take(8).copied().collect(),
        });
    }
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
    let mut at = mcap::MAGIC.len();
    found.ended = loop {
        let Some(prefix) = src.get(at..at + RECORD_PREFIX) else {
            break if at == src.len() {
                "the file ends after a whole record, without its footer".to_string()
            } else {
                format!("a record's opcode and length are cut off at byte offset {at}")
            };
        };
        let opcode = prefix[0];
        let mut len = [0u8; 8];
        len.copy_from_slice(&prefix[1..]);
        let len = u64::from_le_bytes(len);
        let body_start = at + RECORD_PREFIX;
        let Some(body) = usize::try_from(len)
            .ok()
            .and_then(|n| body_start.checked_add(n))
            .and_then(|end| src.get(body_start..end))
        else {
            break format!(
                "a record (opcode {opcode:#04x}) of {len} bytes at byte offset {at} runs past the end of the file ({} bytes)",
                src.len()
            );
        };
        let record = match mcap::parse_record(opcode, body) {
            Ok(r) => r,
            Err(e) => {
                break format!("a damaged record (opcode {opcode:#04x}) at byte offset {at}: {e}")
            }
        };
        match record {
            mcap::records::Record::Chunk { header, data } => {
                // a chunk is kept whole or not at all
                let inner: Result<Vec<_>, _> = match mcap::read::ChunkReader::new(header, &data) {
                    Ok(r) => r.collect(),
                    Err(e) => Err(e),
                };
                let inner = match inner {
                    Ok(v) => v,
                    Err(e) => break format!("a damaged chunk at byte offset {at}: {e}"),
                };
                for r in inner {
                    match r {
                        mcap::records::Record::Schema { header, data } => {
                            schemas.insert(
                                header.id,
                                (header.name, header.encoding, data.into_owned()),
                            );
                        }
                        mcap::records::Record::Channel(c) => {
                            channels.insert(c.id, c);
                        }
                        mcap::records::Record::Message { header, data } => {
                            let id = match new_ids.get(&header.channel_id) {
                                Some(id) => *id,
                                None => {
                                    let Some(c) = channels.get(&header.channel_id) else {
                                        // a message before its channel: not a recorder file's way
                                        continue;
                                    };
                                    let schema_id = match schemas.get(&c.schema_id) {
                                        Some((name, enc, data)) => {
                                            w.add_schema(name, enc, data).map_err(werr)?
                                        }
                                        None => 0,
                                    };
                                    let id = w
                                        .add_channel(
                                            schema_id,
                                            &c.topic,
                                            &c.message_encoding,
                                            &c.metadata,
                                        )
                                        .map_err(werr)?;
                                    new_ids.insert(header.channel_id, id);
                                    id
                                }
                            };
                            let h = mcap::records::MessageHeader {
                                channel_id: id,
                                ..header
                            };
                            w.write_to_known_channel(&h, &data).map_err(werr)?;
                            found.messages += 1;
                        }
                        _ => {}
                    }
                }
                found.chunks += 1;
            }
            mcap::records::Record::Attachment { header, data, .. } => {
                w.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
                .map_err(werr)?;
                found.attachments += 1;
            }
            mcap::records::Record::DataEnd(_) | mcap::records::Record::Footer(_) => {
                // every message is before the data end; the summary after it is rewritten
                found.readable_bytes = (body_start + body.len()) as u64;
                break if src.len() > 2 * mcap::MAGIC.len() && src.ends_with(mcap::MAGIC) {
                    "complete".to_string()
                } else {
                    format!(
                        "the data section is whole; the summary after byte offset {} is cut off",
                        found.readable_bytes
                    )
                };
            }
            _ => {}
        }
        at = body_start + body.len();
        found.readable_bytes = at as u64;
    };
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
        let a = sink.add_raw_channel("t", "exc::v4::T", 1024, 4).expect("a");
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
