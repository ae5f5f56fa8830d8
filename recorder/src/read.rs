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

/// The most a chunk may hold uncompressed: the recorder closes one past
/// [`crate::sink::CHUNK_SIZE_BYTES`], so with its last message (a LiDAR frame, 655 KB) it is
/// never twice that. A larger claim is damage (a fuzzed header asked for 7·10^18 bytes and
/// aborted the reader on allocation).
pub const CHUNK_UNCOMPRESSED_MAX_BYTES: u64 = 2 * crate::sink::CHUNK_SIZE_BYTES;

/// MCAP opcodes (the format's specification).
mod op {
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const ATTACHMENT: u8 = 0x09;
    pub const DATA_END: u8 = 0x0F;
}

/// The top-level records the walk parses; the rest are skipped by their length.
const TOP_LEVEL_READ: [u8; 4] = [op::CHUNK, op::ATTACHMENT, op::DATA_END, op::FOOTER];
/// The records inside a chunk the walk parses.
const CHUNK_READ: [u8; 3] = [op::SCHEMA, op::CHANNEL, op::MESSAGE];

/// Whether the length-prefixed fields of a record of `opcode` fit in its `body` (MCAP
/// specification: strings and maps with a u32 length, byte arrays with a u32 or u64 length): the
/// parser reserves a field's claimed length before reading it, so a damaged u32 length made it
/// ask for 4 GiB (found by the fuzzer).
fn lengths_fit(opcode: u8, body: &[u8]) -> Result<(), String> {
    struct Fields<'a>(&'a [u8]);
    impl Fields<'_> {
        fn skip(&mut self, n: u64) -> Result<(), String> {
            let n = usize::try_from(n).map_err(|_| format!("a field of {n} bytes"))?;
            self.0 = self
                .0
                .get(n..)
                .ok_or_else(|| format!("a field of {n} bytes runs past the record"))?;
            Ok(())
        }
        fn len32(&mut self) -> Result<(), String> {
            let b = self.0.get(..4).ok_or("a length is cut off")?;
            let n = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            self.skip(4)?;
            self.skip(u64::from(n))
        }
        /// A string map: a u32 byte length, then (string, string) entries filling it exactly.
        fn map32(&mut self) -> Result<(), String> {
            let b = self.0.get(..4).ok_or("a length is cut off")?;
            let n = u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize;
            self.skip(4)?;
            let mut entries = Fields(
                self.0
                    .get(..n)
                    .ok_or_else(|| format!("a map of {n} bytes runs past the record"))?,
            );
            while !entries.0.is_empty() {
                entries.len32()?;
                entries.len32()?;
            }
            self.skip(n as u64)
        }
        fn len64(&mut self) -> Result<(), String> {
            let b = self.0.get(..8).ok_or("a length is cut off")?;
            let mut a = [0u8; 8];
            a.copy_from_slice(b);
            self.skip(8)?;
            self.skip(u64::from_le_bytes(a))
        }
    }
    let mut f = Fields(body);
    match opcode {
        op::SCHEMA => {
            f.skip(2)?;
            f.len32()?;
            f.len32()?;
            f.len32()
        }
        op::CHANNEL => {
            f.skip(4)?;
            f.len32()?;
            f.len32()?;
            f.map32()
        }
        op::MESSAGE => f.skip(22),
        op::CHUNK => {
            f.skip(28)?;
            f.len32()?;
            f.len64()
        }
        op::ATTACHMENT => {
            f.skip(16)?;
            f.len32()?;
            f.len32()?;
            f.len64()?;
            f.skip(4)
        }
        op::DATA_END => f.skip(4),
        op::FOOTER => f.skip(20),
        _ => Ok(()),
    }
}

/// A chunk's records as bytes: decompressed (zstd, or stored) into at most the size its header
/// claims, which must be what it holds, with its CRC checked when it has one.
fn chunk_content<'a>(
    header: &mcap::records::ChunkHeader,
    data: &'a [u8],
) -> Result<std::borrow::Cow<'a, [u8]>, String> {
    let size = usize::try_from(header.uncompressed_size)
        .map_err(|_| format!("{} bytes uncompressed", header.uncompressed_size))?;
    let content: std::borrow::Cow<'a, [u8]> = match header.compression.as_str() {
        "" => std::borrow::Cow::Borrowed(data),
        "zstd" => std::borrow::Cow::Owned(
            zstd::bulk::decompress(data, size).map_err(|e| format!("zstd: {e}"))?,
        ),
        other => return Err(format!("compression {other:?} (this recorder writes zstd)")),
    };
    if content.len() != size {
        return Err(format!(
            "{} bytes uncompressed, its header says {size}",
            content.len()
        ));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&content) != header.uncompressed_crc {
        return Err("its records' CRC does not match".into());
    }
    Ok(content)
}

/// How a record at an offset does not fit in the bytes left.
enum CutOff {
    /// Fewer than the opcode and the length are left.
    Prefix,
    /// The body its length claims runs past the end.
    Body { opcode: u8, len: u64 },
}

/// The record at `at` of `buf` (a file's data section or a chunk's records): its opcode and
/// its body, the length checked against the bytes left before anything is sliced.
fn record_at(buf: &[u8], at: usize) -> Result<(u8, &[u8]), CutOff> {
    let prefix = at
        .checked_add(RECORD_PREFIX)
        .and_then(|end| buf.get(at..end))
        .ok_or(CutOff::Prefix)?;
    let (&opcode, len_bytes) = prefix.split_first().ok_or(CutOff::Prefix)?;
    let len = u64::from_le_bytes(len_bytes.try_into().map_err(|_| CutOff::Prefix)?);
    let start = at + RECORD_PREFIX;
    usize::try_from(len)
        .ok()
        .and_then(|n| start.checked_add(n))
        .and_then(|end| buf.get(start..end))
        .map(|body| (opcode, body))
        .ok_or(CutOff::Body { opcode, len })
}

/// Calls `each` for every record of `buf` (a chunk's records), each length checked against the
/// bytes left first.
fn records_in<'a>(
    buf: &'a [u8],
    mut each: impl FnMut(mcap::records::Record<'a>),
) -> Result<(), String> {
    let mut at = 0usize;
    while at < buf.len() {
        let (opcode, body) = record_at(buf, at).map_err(|e| match e {
            CutOff::Prefix => format!("a record's opcode and length are cut off at {at}"),
            CutOff::Body { opcode, len } => format!(
                "a record (opcode {opcode:#04x}) of {len} bytes at {at} runs past its end ({} bytes)",
                buf.len()
            ),
        })?;
        let start = at + RECORD_PREFIX;
        if CHUNK_READ.contains(&opcode) {
            let r = lengths_fit(opcode, body)
                .and_then(|()| mcap::parse_record(opcode, body).map_err(|e| e.to_string()))
                .map_err(|e| format!("a damaged record (opcode {opcode:#04x}) at {at}: {e}"))?;
            each(r);
        }
        at = start + body.len();
    }
    Ok(())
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
        let (opcode, body) = match record_at(src, at) {
            Ok(r) => r,
            Err(CutOff::Prefix) if at == src.len() => {
                break "the file ends after a whole record, without its footer".to_string()
            }
            Err(CutOff::Prefix) => {
                break format!("a record's opcode and length are cut off at byte offset {at}")
            }
            Err(CutOff::Body { opcode, len }) => break format!(
                "a record (opcode {opcode:#04x}) of {len} bytes at byte offset {at} runs past the end of the file ({} bytes)",
                src.len()
            ),
        };
        let body_start = at + RECORD_PREFIX;
        // only the records the walk hands on are parsed (the summary's indexes and the header
        // are skipped unread), each after its length fields are checked against its body
        if !TOP_LEVEL_READ.contains(&opcode) {
            at = body_start + body.len();
            end.readable_bytes = at as u64;
            continue;
        }
        let record = match lengths_fit(opcode, body)
            .and_then(|()| mcap::parse_record(opcode, body).map_err(|e| e.to_string()))
        {
            Ok(r) => r,
            Err(e) => {
                break format!("a damaged record (opcode {opcode:#04x}) at byte offset {at}: {e}")
            }
        };
        let offset = at as u64;
        match record {
            mcap::records::Record::Chunk { header, .. }
                if header.uncompressed_size > CHUNK_UNCOMPRESSED_MAX_BYTES =>
            {
                // decompressing would allocate what the (damaged) header says, up to 2^64 bytes
                break format!(
                    "a damaged chunk at byte offset {at}: it claims {} bytes uncompressed, more than the {CHUNK_UNCOMPRESSED_MAX_BYTES} a chunk of this recorder can hold",
                    header.uncompressed_size
                );
            }
            mcap::records::Record::Chunk { header, data } => {
                // a chunk is kept whole or not at all
                let content = match chunk_content(&header, &data) {
                    Ok(c) => c,
                    Err(e) => break format!("a damaged chunk at byte offset {at}: {e}"),
                };
                let mut inner = Vec::new();
                if let Err(e) = records_in(&content, |r| inner.push(r)) {
                    break format!("a damaged chunk at byte offset {at}: {e}");
                }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A chunk record by hand (MCAP spec: start and end time, uncompressed size and CRC, the
    /// compression string, the records' length, the records).
    fn file_with_chunk(records: &[u8], uncompressed_size: u64, compression: &str) -> Vec<u8> {
        let mut body = Vec::new();
        body.extend(0u64.to_le_bytes());
        body.extend(1u64.to_le_bytes());
        body.extend(uncompressed_size.to_le_bytes());
        body.extend(0u32.to_le_bytes());
        body.extend((compression.len() as u32).to_le_bytes());
        body.extend(compression.as_bytes());
        body.extend((records.len() as u64).to_le_bytes());
        body.extend(records);
        let mut f = mcap::MAGIC.to_vec();
        f.push(0x06);
        f.extend((body.len() as u64).to_le_bytes());
        f.extend(body);
        f
    }

    /// A record is an opcode byte and a little-endian u64 length, then that many bytes (the
    /// MCAP specification's record layout), written here by hand.
    #[test]
    fn a_record_is_split_only_when_its_claimed_length_is_there() {
        let rec = [0x05, 3, 0, 0, 0, 0, 0, 0, 0, 0xAA, 0xBB, 0xCC, 0x01];
        let Ok((opcode, body)) = record_at(&rec, 0) else {
            panic!("a whole record")
        };
        assert_eq!((opcode, body), (0x05, &[0xAA, 0xBB, 0xCC][..]));
        // the next record's prefix: 1 byte of 9
        assert!(matches!(record_at(&rec, 12), Err(CutOff::Prefix)));
        assert!(matches!(record_at(&rec, rec.len()), Err(CutOff::Prefix)));
        assert!(matches!(record_at(&rec, usize::MAX), Err(CutOff::Prefix)));
        // a body one byte short, and a length no file holds
        let short = [0x05, 4, 0, 0, 0, 0, 0, 0, 0, 0xAA, 0xBB, 0xCC];
        assert!(matches!(
            record_at(&short, 0),
            Err(CutOff::Body {
                opcode: 0x05,
                len: 4
            })
        ));
        let huge = [0x06, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0];
        assert!(matches!(
            record_at(&huge, 0),
            Err(CutOff::Body {
                opcode: 0x06,
                len: u64::MAX
            })
        ));
    }

    /// The fuzz smoke's finding: a chunk whose inner record claims 7·10^18 bytes aborted the
    /// reader on allocation (mcap's ChunkReader reserved the claim); a chunk claiming more than
    /// the recorder can write, or another compression, is refused with its offset.
    /// The fuzzer's second finding (`fuzz/regressions/mcap_recording/oom-…`): an attachment
    /// index whose name claims 4 GiB made the parser reserve it; now the summary's records are
    /// skipped unread, and a string that claims more than its record holds is damage.
    #[test]
    fn a_string_longer_than_its_record_is_damage_not_an_allocation() {
        let regression = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../fuzz/regressions/mcap_recording/oom-db09a2b76c14e38cf83d944955afffcc7fa103d6"
        ))
        .expect("the fuzzer's input");
        let _ = walk(&regression, |_, _| ControlFlow::Continue(()));
        // an attachment whose name claims u32::MAX bytes
        let mut body = vec![0u8; 16];
        body.extend(u32::MAX.to_le_bytes());
        let mut f = mcap::MAGIC.to_vec();
        f.push(0x09);
        f.extend((body.len() as u64).to_le_bytes());
        f.extend(body);
        let end = walk(&f, |_, _| ControlFlow::Continue(())).expect("MCAP");
        assert!(
            end.ended.contains(
                "(opcode 0x09) at byte offset 8: a field of 4294967295 bytes runs past the record"
            ),
            "{}",
            end.ended
        );
    }

    /// The long fuzz run's third finding: a channel's metadata map holding a key that claims
    /// 3.4 GB; each entry's strings are now checked against the map's bytes.
    #[test]
    fn a_map_entry_longer_than_its_map_is_damage() {
        let mut body = vec![0u8; 4]; // channel id, schema id
        body.extend(1u32.to_le_bytes());
        body.push(b't'); // topic
        body.extend(0u32.to_le_bytes()); // message encoding
        let mut map = 3_361_942_879u32.to_le_bytes().to_vec(); // a key's claimed length
        map.extend([0u8; 4]);
        body.extend((map.len() as u32).to_le_bytes());
        body.extend(&map);
        let err = lengths_fit(op::CHANNEL, &body).expect_err("refused");
        assert!(err.contains("3361942879 bytes runs past"), "{err}");
        // a whole, well-formed map passes
        let mut ok = vec![0u8; 4];
        ok.extend(0u32.to_le_bytes());
        ok.extend(0u32.to_le_bytes());
        let mut m = 1u32.to_le_bytes().to_vec();
        m.push(b'k');
        m.extend(1u32.to_le_bytes());
        m.push(b'v');
        ok.extend((m.len() as u32).to_le_bytes());
        ok.extend(&m);
        assert_eq!(lengths_fit(op::CHANNEL, &ok), Ok(()));
        assert!(mcap::parse_record(op::CHANNEL, &ok).is_ok());
    }

    #[test]
    fn a_chunk_that_claims_too_much_is_damage_not_an_allocation() {
        let mut rec = vec![0x05u8];
        rec.extend(7_277_864_723_507_314_706u64.to_le_bytes());
        let f = file_with_chunk(&rec, rec.len() as u64, "");
        let end = walk(&f, |_, _| ControlFlow::Continue(())).expect("MCAP");
        assert!(!end.complete);
        assert!(
            end.ended.starts_with("a damaged chunk at byte offset 8: a record (opcode 0x05) of 7277864723507314706 bytes"),
            "{}",
            end.ended
        );
        let big = file_with_chunk(&[], 1 << 40, "zstd");
        let end = walk(&big, |_, _| ControlFlow::Continue(())).expect("MCAP");
        assert!(
            end.ended
                .contains("claims 1099511627776 bytes uncompressed"),
            "{}",
            end.ended
        );
        let lz4 = file_with_chunk(&[], 0, "lz4");
        let end = walk(&lz4, |_, _| ControlFlow::Continue(())).expect("MCAP");
        assert!(end.ended.contains("compression \"lz4\""), "{}", end.ended);
    }
}
