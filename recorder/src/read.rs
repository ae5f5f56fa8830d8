//! Reading a recording record by record, with the byte offset of each: the one MCAP walk that
//! `recorder --recover` and the `replay` tool share. A chunk is read whole or not at all; the
//! walk stops at the first record that is cut off or damaged and says where and why, so a
//! reader can refuse or recover a file with the offset named.

use std::ops::ControlFlow;

/// Bytes of a record's opcode and length.
const RECORD_PREFIX: usize = 9;

/// The file is not MCAP at all.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("not an MCAP file: no MCAP magic at byte offset 0 (its first bytes are {first:02x?})")]
pub struct NotMcap {
    /// Its first bytes.
    pub first: Vec<u8>,
}

/// Where and why a walk ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WalkEnd {
    /// Chunks read whole.
    pub chunks: u64,
    /// Where the readable part of the file ends, bytes from its start (the file's length
    /// when it ended with its footer).
    pub readable_bytes: u64,
    /// Why reading stopped there: `complete` (footer and end magic), what was wrong, or
    /// `stopped by the reader`.
    pub ended: String,
    /// The data section and the summary are whole.
    pub complete: bool,
}

/// Calls `visit(offset, record)` for every record inside each whole chunk (`offset`: the
/// chunk's byte offset) and for every top-level attachment (its own offset), in file order,
/// until the data section ends, a record is cut off or damaged, or `visit` breaks.
pub fn walk(
    src: &[u8],
    mut visit: impl FnMut(u64, mcap::records::Record<'_>) -> ControlFlow<()>,
) -> Result<WalkEnd, NotMcap> {
    if !src.starts_with(mcap::MAGIC) {
        return Err(NotMcap {
            first: src.iter().take(8).copied().collect(),
        });
    }
    let mut end = WalkEnd {
        chunks: 0,
        readable_bytes: mcap::MAGIC.len() as u64,
        ended: String::new(),
        complete: false,
    };
    let mut at = mcap::MAGIC.len();
    end.ended = loop {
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
        let offset = at as u64;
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
                let mut stopped = false;
                for r in inner {
                    if visit(offset, r).is_break() {
                        stopped = true;
                        break;
                    }
                }
                if stopped {
                    break "stopped by the reader".to_string();
                }
                end.chunks += 1;
            }
            r @ mcap::records::Record::Attachment { .. } => {
                let flow = visit(offset, r);
                if flow.is_break() {
                    break "stopped by the reader".to_string();
                }
            }
            mcap::records::Record::DataEnd(_) | mcap::records::Record::Footer(_) => {
                // every message is before the data end
                end.readable_bytes = (body_start + body.len()) as u64;
                break if src.len() > 2 * mcap::MAGIC.len() && src.ends_with(mcap::MAGIC) {
                    end.complete = true;
                    "complete".to_string()
                } else {
                    format!(
                        "the data section is whole; the summary after byte offset {} is cut off",
                        end.readable_bytes
                    )
                };
            }
            _ => {}
        }
        at = body_start + body.len();
        end.readable_bytes = at as u64;
    };
    Ok(end)
}
