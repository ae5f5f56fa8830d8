//! End-to-end protection of topic payloads, in the spirit of AUTOSAR E2E: every payload starts
//! with a [`Header`] carrying schema version, source, sequence counter, time of validity and a
//! CRC-32; the receiver runs an [`E2eChecker`] per subscription.
//!
//! The CRC-32 (ISO-HDLC, the Ethernet/zip polynomial) covers every byte of the payload after
//! the CRC field itself up to [`Message::used_len`]: the rest of the header (so a corrupted
//! sequence or time stamp is caught too) and the used part of the body. Unused array slots
//! beyond a count are not covered; receivers must never read them. Bytes are hashed in native
//! byte order: both ends of a shared-memory topic are on the same machine.

use crate::validate::ValidationError;
use bytemuck::Pod;
use crc::{Crc, Table, CRC_32_ISO_HDLC};
#[cfg(feature = "zero-copy")]
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Slice-by-16 table: ~4× the throughput of the byte-wise table, which matters for the
/// 650 KB LiDAR frames (a few hundred µs per frame otherwise).
static CRC32: Crc<u32, Table<16>> = Crc::<u32, Table<16>>::new(&CRC_32_ISO_HDLC);

/// Identifies the producer of a message (the `source` field of the [`Header`]).
#[repr(u16)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceId {
    /// Not set (a payload straight from `loan`): receivers refuse it via validation.
    Unset = 0,
    /// The perception process.
    Perception = 1,
    /// The safety-core process.
    SafetyCore = 2,
    /// The mapping process.
    Mapping = 3,
    /// A stereo camera driver (or hil's stereo simulator).
    StereoDriver = 4,
    /// The hil simulator or its ECU model.
    Hil = 5,
    /// The recorder.
    Recorder = 6,
    /// A test harness.
    Test = 7,
}

impl TryFrom<u16> for SourceId {
    type Error = u16;
    fn try_from(v: u16) -> Result<Self, u16> {
        Ok(match v {
            0 => Self::Unset,
            1 => Self::Perception,
            2 => Self::SafetyCore,
            3 => Self::Mapping,
            4 => Self::StereoDriver,
            5 => Self::Hil,
            6 => Self::Recorder,
            7 => Self::Test,
            other => return Err(other),
        })
    }
}

/// The common header at offset 0 of every topic payload (32 bytes, no padding).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
#[cfg_attr(feature = "zero-copy", derive(iceoryx2_bb_derive_macros::ZeroCopySend))]
#[cfg_attr(feature = "zero-copy", type_name("exc::v6::Header"))]
pub struct Header {
    /// CRC-32 over bytes `4..used_len` of the payload (see the module docs). First, so that
    /// it is the only byte range the CRC does not cover.
    pub payload_crc32: u32,
    /// [`crate::SCHEMA_VERSION`] of the producer.
    pub schema_version: u16,
    /// [`SourceId`] of the producer.
    pub source: u16,
    /// Per-publisher counter, +1 per message, starting at 0.
    pub sequence: u64,
    /// When the data was measured (CLOCK_MONOTONIC, ns): for a LiDAR frame the first packet's
    /// time, for detections the frame's, for the safety status the newest input's.
    pub time_of_validity_ns: u64,
    /// When the producer published the message (CLOCK_MONOTONIC, ns); with
    /// `time_of_validity_ns` it gives each stage's latency.
    pub publish_time_ns: u64,
}

/// A topic payload: `#[repr(C)]`, `Pod` (no padding, any bit pattern valid, all-zero valid),
/// starting with a [`Header`].
pub trait Message: Pod {
    /// The iceoryx2 type name (equal to the `#[type_name]` literal; a test checks it).
    const TYPE_NAME: &'static str;
    /// The producers whose messages of this type a receiver accepts (`header.source`); any
    /// other source is WRONG-SOURCE.
    const PRODUCERS: &'static [SourceId];
    /// The header.
    fn header(&self) -> &Header;
    /// The header, mutably.
    fn header_mut(&mut self) -> &mut Header;
    /// Bytes from the start of the payload that carry data (the rest are unused array slots).
    /// Never more than `size_of::<Self>()`, even for a corrupt count.
    fn used_len(&self) -> usize {
        core::mem::size_of::<Self>()
    }
    /// Checks counts against capacities, floats for finiteness, values against their
    /// physical ranges and enum codes against their definitions.
    fn validate(&self) -> Result<(), ValidationError>;

    /// The CRC-32 of this payload as it is now (see the module docs for the covered bytes).
    fn compute_crc(&self) -> u32 {
        let bytes = bytemuck::bytes_of(self);
        let end = self.used_len().min(bytes.len());
        bytes.get(4..end).map_or(0, |b| CRC32.checksum(b))
    }

    /// Stamps the header as a publisher does: the producer, its sequence number, the time of
    /// validity and the publish time (then [`Self::validate`] and [`Self::seal`]).
    fn stamp(
        &mut self,
        source: SourceId,
        sequence: u64,
        time_of_validity_ns: u64,
        publish_ns: u64,
    ) {
        let h = self.header_mut();
        h.source = source as u16;
        h.sequence = sequence;
        h.time_of_validity_ns = time_of_validity_ns;
        h.publish_time_ns = publish_ns;
    }

    /// Sets the schema version and the CRC; call after the last write, right before sending.
    fn seal(&mut self) {
        self.header_mut().schema_version = crate::SCHEMA_VERSION;
        let crc = self.compute_crc();
        self.header_mut().payload_crc32 = crc;
    }
}

/// Verdict of the [`E2eChecker`] for one received message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum E2eStatus {
    /// Next in sequence, CRC right, fresh.
    Ok,
    /// Same sequence number as the previous message: no new data.
    Repeated,
    /// In sequence after `lost` missing messages (within the allowed gap).
    OkSomeLost {
        /// How many sequence numbers were skipped.
        lost: u64,
    },
    /// Sequence went backwards or jumped further than allowed (e.g. the publisher restarted).
    /// The checker resynchronises on this message, so the next one in sequence is `Ok`.
    WrongSequence {
        /// The sequence number expected.
        expected: u64,
        /// The sequence number received.
        received: u64,
    },
    /// The CRC does not match the payload.
    CrcError {
        /// CRC in the header.
        stored: u32,
        /// CRC computed over the payload.
        computed: u32,
    },
    /// Produced with another schema version.
    VersionError {
        /// Version this receiver understands.
        expected: u16,
        /// Version in the header.
        received: u16,
    },
    /// Published by a source that is not one of the message's producers ([`Message::PRODUCERS`]):
    /// another process, or a test harness, is publishing on the topic.
    WrongSource {
        /// The `header.source` code received.
        received: u16,
    },
    /// Time of validity older than allowed (or further in the future than the clock
    /// tolerance, which means the producer's clock or stamp is wrong).
    Stale {
        /// `now - time_of_validity` (negative: in the future), ns.
        age_ns: i64,
        /// The configured maximum age, ns.
        max_age_ns: u64,
    },
}

impl E2eStatus {
    /// True for the two verdicts whose data may be used (`Ok`, `OkSomeLost`).
    pub fn is_usable(&self) -> bool {
        matches!(self, Self::Ok | Self::OkSomeLost { .. })
    }
}

impl core::fmt::Display for E2eStatus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Ok => write!(f, "OK"),
            Self::Repeated => write!(f, "REPEATED (same sequence number again, no new data)"),
            Self::OkSomeLost { lost } => write!(f, "OK-SOME-LOST ({lost} messages missing)"),
            Self::WrongSequence { expected, received } => write!(
                f,
                "WRONG-SEQUENCE (expected {expected}, received {received}; publisher restarted or messages lost beyond the allowed gap)"
            ),
            Self::CrcError { stored, computed } => write!(
                f,
                "CRC-ERROR (header says {stored:#010x}, payload gives {computed:#010x}; memory corruption or a producer that wrote after sealing)"
            ),
            Self::VersionError { expected, received } => write!(
                f,
                "VERSION-ERROR (schema v{received} received, v{expected} expected; rebuild both processes from the same ipc-schema)"
            ),
            Self::WrongSource { received } => write!(
                f,
                "WRONG-SOURCE (source code {received} is not a producer of this topic; another process publishes on it)"
            ),
            Self::Stale { age_ns, max_age_ns } => write!(
                f,
                "STALE (age {age_ns} ns, allowed {max_age_ns} ns; the producer is late or its clock is wrong)"
            ),
        }
    }
}

/// Receiver-side E2E state for one subscription (one publisher).
#[derive(Debug, Clone, Copy)]
pub struct E2eChecker {
    last_sequence: Option<u64>,
    max_lost: u64,
    max_age_ns: u64,
    future_tolerance_ns: u64,
}

impl E2eChecker {
    /// `max_lost`: largest gap still reported as `OkSomeLost`; `max_age_ns`: oldest time of
    /// validity accepted. A time of validity up to 1 ms in the future is tolerated (stamps of
    /// two processes reading the same monotonic clock).
    pub const fn new(max_lost: u64, max_age_ns: u64) -> Self {
        Self {
            last_sequence: None,
            max_lost,
            max_age_ns,
            future_tolerance_ns: 1_000_000,
        }
    }

    /// Forgets the sequence history (e.g. after the publisher was seen to restart).
    pub fn reset(&mut self) {
        self.last_sequence = None;
    }

    /// Classifies `msg` received at `now_ns` (same clock as the header's stamps). The checks run
    /// in the order version → CRC → freshness → sequence; only a message that passes the first
    /// two moves the sequence state.
    pub fn check<M: Message>(&mut self, msg: &M, now_ns: u64) -> E2eStatus {
        let h = msg.header();
        if h.schema_version != crate::SCHEMA_VERSION {
            return E2eStatus::VersionError {
                expected: crate::SCHEMA_VERSION,
                received: h.schema_version,
            };
        }
        let computed = msg.compute_crc();
        if computed != h.payload_crc32 {
            return E2eStatus::CrcError {
                stored: h.payload_crc32,
                computed,
            };
        }
        let seq_status = self.sequence(h.sequence);
        let age_ns = (i128::from(now_ns) - i128::from(h.time_of_validity_ns))
            .clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64;
        if age_ns > self.max_age_ns as i64 || age_ns < -(self.future_tolerance_ns as i64) {
            return E2eStatus::Stale {
                age_ns,
                max_age_ns: self.max_age_ns,
            };
        }
        seq_status
    }

    fn sequence(&mut self, received: u64) -> E2eStatus {
        let status = match self.last_sequence {
            None => E2eStatus::Ok,
            Some(last) if received == last => E2eStatus::Repeated,
            Some(last) => {
                let expected = last.wrapping_add(1);
                let gap = received.wrapping_sub(expected);
                if gap == 0 {
                    E2eStatus::Ok
                } else if received > last && gap <= self.max_lost {
                    E2eStatus::OkSomeLost { lost: gap }
                } else {
                    E2eStatus::WrongSequence { expected, received }
                }
            }
        };
        self.last_sequence = Some(received);
        status
    }
}

/// Checker slots of [`SourceCheckers`]: one per `SourceId` code 0..=7 and one for undefined
/// codes.
pub const SOURCE_SLOTS: usize = 9;

/// One [`E2eChecker`] per producer of a topic (`header.source`), so that a topic with several
/// publishers (heartbeats) keeps one sequence per stream and a restarted producer is reported
/// as WRONG-SEQUENCE. The last slot serves undefined source codes. The subscriber of
/// `transport` and a replay of recorded messages classify with the same one.
#[derive(Debug, Clone, Copy)]
pub struct SourceCheckers {
    checkers: [E2eChecker; SOURCE_SLOTS],
}

/// Whether `source` is one of `producers`.
fn is_producer(producers: &[SourceId], source: u16) -> bool {
    producers.iter().any(|p| *p as u16 == source)
}

impl SourceCheckers {
    /// Every producer starts with a copy of `checker` (nothing seen yet).
    pub const fn new(checker: E2eChecker) -> Self {
        Self {
            checkers: [checker; SOURCE_SLOTS],
        }
    }

    /// The E2E verdict and the validation verdict of `msg` received at `now_ns`. A message
    /// from a source that is not one of `M::PRODUCERS` is WRONG-SOURCE and leaves the sequence
    /// state of the producers alone.
    pub fn classify<M: Message>(&mut self, msg: &M, now_ns: u64) -> Verdicts {
        let received = msg.header().source;
        let source = usize::from(received).min(SOURCE_SLOTS - 1);
        let e2e = match self.checkers.get_mut(source) {
            Some(_) if !is_producer(M::PRODUCERS, received) => E2eStatus::WrongSource { received },
            Some(c) => c.check(msg, now_ns),
            None => E2eStatus::WrongSequence {
                expected: 0,
                received: msg.header().sequence,
            },
        };
        Verdicts {
            e2e,
            validation: msg.validate(),
        }
    }
}

/// Why a received payload may not be used.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Rejection {
    /// The E2E checker refused it.
    #[error("E2E check: {0}")]
    E2e(E2eStatus),
    /// Validation refused it.
    #[error("validation: {0}")]
    Invalid(crate::ValidationError),
}

/// The two verdicts on one received payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdicts {
    /// E2E verdict.
    pub e2e: E2eStatus,
    /// Validation verdict.
    pub validation: Result<(), crate::ValidationError>,
}

impl Verdicts {
    /// `Ok` if both verdicts allow the payload's use (`OK` or `OK-SOME-LOST`, and valid).
    pub fn usable(&self) -> Result<(), Rejection> {
        if !self.e2e.is_usable() {
            return Err(Rejection::E2e(self.e2e));
        }
        self.validation.map_err(Rejection::Invalid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::Heartbeat;

    fn hb(seq: u64, tov: u64) -> Heartbeat {
        let mut m: Heartbeat = bytemuck::Zeroable::zeroed();
        m.header.source = SourceId::Test as u16;
        m.header.sequence = seq;
        m.header.time_of_validity_ns = tov;
        m.process = crate::msg::ProcessKind::SafetyCore as u8;
        m.seal();
        m
    }

    #[test]
    fn sequence_classes() {
        let mut c = E2eChecker::new(3, 1_000_000_000);
        assert_eq!(c.check(&hb(10, 5), 10), E2eStatus::Ok);
        assert_eq!(c.check(&hb(11, 5), 10), E2eStatus::Ok);
        assert_eq!(c.check(&hb(11, 5), 10), E2eStatus::Repeated);
        assert_eq!(c.check(&hb(14, 5), 10), E2eStatus::OkSomeLost { lost: 2 });
        assert_eq!(
            c.check(&hb(19, 5), 10),
            E2eStatus::WrongSequence {
                expected: 15,
                received: 19
            }
        );
        // resynchronised on 19
        assert_eq!(c.check(&hb(20, 5), 10), E2eStatus::Ok);
        assert_eq!(
            c.check(&hb(2, 5), 10),
            E2eStatus::WrongSequence {
                expected: 21,
                received: 2
            }
        );
    }

    /// A message from a source that is not a producer of its topic is WRONG-SOURCE, and does
    /// not move the producer's sequence (issue 22: `header.source` was never checked).
    #[test]
    fn a_source_that_is_not_a_producer_is_refused() {
        let from = |source: SourceId, seq: u64| {
            let mut m = hb(seq, 5);
            m.header.source = source as u16;
            m.seal();
            m
        };
        let mut c = SourceCheckers::new(E2eChecker::new(3, 1_000_000_000));
        // heartbeats: every process of the stack, not a test harness
        assert_eq!(
            c.classify(&from(SourceId::Perception, 0), 10).e2e,
            E2eStatus::Ok
        );
        assert_eq!(
            c.classify(&from(SourceId::Recorder, 7), 10).e2e,
            E2eStatus::Ok
        );
        for s in [SourceId::Test, SourceId::Unset] {
            assert_eq!(
                c.classify(&from(s, 1), 10).e2e,
                E2eStatus::WrongSource { received: s as u16 }
            );
        }
        // the producer's sequence went on undisturbed
        assert_eq!(
            c.classify(&from(SourceId::Perception, 1), 10).e2e,
            E2eStatus::Ok
        );
        // detections: perception only
        let mut d: crate::msg::DetectionList = bytemuck::Zeroable::zeroed();
        d.header.source = SourceId::Mapping as u16;
        d.header.time_of_validity_ns = 5;
        d.seal();
        let mut c = SourceCheckers::new(E2eChecker::new(3, 1_000_000_000));
        let v = c.classify(&d, 10);
        assert_eq!(v.e2e, E2eStatus::WrongSource { received: 3 });
        assert!(v.usable().is_err());
        assert!(v.e2e.to_string().starts_with("WRONG-SOURCE (source code 3"));
    }

    #[test]
    fn crc_error_on_any_flipped_covered_byte() {
        let good = hb(1, 5);
        let n = good.used_len();
        for i in 4..n {
            let mut bad = good;
            bytemuck::bytes_of_mut(&mut bad)[i] ^= 0x01;
            let mut c = E2eChecker::new(3, u64::MAX / 4);
            match c.check(&bad, 10) {
                E2eStatus::CrcError { stored, computed } => assert_ne!(stored, computed),
                // byte 4..6 is the schema version: reported as such first
                E2eStatus::VersionError { .. } => assert!((4..6).contains(&i)),
                other => panic!("byte {i}: expected CRC-ERROR, got {other:?}"),
            }
        }
    }

    #[test]
    fn version_and_stale() {
        let mut m = hb(1, 5);
        m.header.schema_version = crate::SCHEMA_VERSION + 1;
        let mut c = E2eChecker::new(3, 100);
        assert_eq!(
            c.check(&m, 10),
            E2eStatus::VersionError {
                expected: crate::SCHEMA_VERSION,
                received: crate::SCHEMA_VERSION + 1
            }
        );
        let m = hb(1, 1_000);
        assert_eq!(
            c.check(&m, 1_200),
            E2eStatus::Stale {
                age_ns: 200,
                max_age_ns: 100
            }
        );
        // 2 ms in the future: wrong clock
        assert!(matches!(
            c.check(&hb(2, 3_000_000), 1_000),
            E2eStatus::Stale { .. }
        ));
        assert_eq!(c.check(&hb(3, 1_000), 1_050), E2eStatus::Ok);
    }
}
