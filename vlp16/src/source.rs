//! Packet sources: classic PCAP replay (Ethernet / IPv4 / UDP, via the `pcap-file` and
//! `etherparse` crates — maintained, fuzzed parsers instead of hand-rolled offsets) and the
//! assembly of revolutions on azimuth wrap. Malformed input is counted and reported with its
//! byte offset; processing goes on with the next packet.

use crate::packet::{self, PacketInfo, Point, DATA_PACKET_LEN, POSITION_PACKET_LEN};
use pcap_file::pcap::PcapParser;

/// Default UDP port of VLP-16 data packets.
pub const DATA_PORT: u16 = 2368;
/// Default UDP port of VLP-16 position packets.
pub const POSITION_PORT: u16 = 8308;

/// One malformed item of the input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Malformed {
    /// Byte offset in the file of the record (or of the truncated tail).
    pub offset: usize,
    /// What was wrong.
    pub reason: String,
}

/// What a replay saw.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReplayStats {
    /// PCAP records.
    pub records: u64,
    /// VLP-16 data packets decoded.
    pub data_packets: u64,
    /// Position packets recognised and skipped.
    pub position_packets: u64,
    /// Other UDP or non-UDP records skipped.
    pub other: u64,
    /// Malformed records (first 100 kept in `malformed`).
    pub malformed_count: u64,
    /// The first malformed records.
    pub malformed: Vec<Malformed>,
    /// Bytes not read as records: skipped to resynchronise after a corrupt record header, or
    /// a cut-off tail.
    pub skipped_bytes: u64,
}

impl ReplayStats {
    fn bad(&mut self, offset: usize, reason: String) {
        self.malformed_count += 1;
        if self.malformed.len() < 100 {
            self.malformed.push(Malformed { offset, reason });
        }
    }
}

/// The file itself is not a PCAP.
#[derive(Debug, thiserror::Error)]
#[error("not a classic PCAP file: {0}; pcapng is not supported, convert with `editcap -F pcap`")]
pub struct PcapHeaderError(String);

/// A candidate record this far from the last good record's timestamp is not believed (s).
const RESYNC_TS_WINDOW_S: u64 = 86_400;

/// What a record-header error says, in words.
fn describe(e: &pcap_file::PcapError) -> String {
    match e {
        pcap_file::PcapError::IncompleteBuffer => "its length runs past the end of the file".into(),
        e => e.to_string(),
    }
}

/// Whether `rem` (which does not parse as a record) is a record cut off by the end of the file:
/// less than a header, or a header whose included length is within the snap length but longer
/// than what is left.
fn cut_off(parser: &PcapParser, rem: &[u8]) -> bool {
    let Some(b) = rem.get(8..12).and_then(|b| <[u8; 4]>::try_from(b).ok()) else {
        return true;
    };
    let header = parser.header();
    let incl = match header.endianness {
        pcap_file::Endianness::Big => u32::from_be_bytes(b),
        pcap_file::Endianness::Little => u32::from_le_bytes(b),
    };
    incl <= header.snaplen && incl as usize > rem.len().saturating_sub(16)
}

/// The distance from the start of `rem` to the next believable record header: one that parses,
/// whose record is followed by another that parses (or by the end of the file), both within
/// [`RESYNC_TS_WINDOW_S`] of `last_ts` when there is one. A scan of every offset, each tried in
/// constant time: linear in the file's length. None when there is no such header.
fn resync(
    parser: &PcapParser,
    rem: &[u8],
    last_ts: Option<std::time::Duration>,
) -> Option<usize> {
    let near = |t: std::time::Duration| {
        last_ts.is_none_or(|l| t.as_secs().abs_diff(l.as_secs()) <= RESYNC_TS_WINDOW_S)
    };
    (1..rem.len()).find(|&p| {
        let Some(Ok((after, pkt))) = rem.get(p..).map(|r| parser.next_packet(r)) else {
            return false;
        };
        near(pkt.timestamp)
            && (after.is_empty()
                || matches!(parser.next_packet(after), Ok((_, next)) if near(next.timestamp)))
    })
}

/// A data packet from the replay.
#[derive(Debug, Clone, Copy)]
pub struct DataPacket<'a> {
    /// Byte offset of the record.
    pub offset: usize,
    /// Capture time, ns since the epoch.
    pub capture_ns: u64,
    /// The UDP payload.
    pub payload: &'a [u8],
}

/// Iterates the VLP-16 data packets of a PCAP image (`data_port` filters the UDP port).
pub fn replay<'a>(
    data: &'a [u8],
    data_port: u16,
    mut each: impl FnMut(DataPacket<'a>),
) -> Result<ReplayStats, PcapHeaderError> {
    let (mut rem, parser) = PcapParser::new(data).map_err(|e| PcapHeaderError(e.to_string()))?;
    let mut st = ReplayStats::default();
    let mut last_ts: Option<std::time::Duration> = None;
    while !rem.is_empty() {
        let offset = data.len() - rem.len();
        match parser.next_packet(rem) {
            Ok((next, pkt)) => {
                rem = next;
                st.records += 1;
                last_ts = Some(pkt.timestamp);
                let bytes: &'a [u8] = match pkt.data {
                    std::borrow::Cow::Borrowed(b) => b,
                    std::borrow::Cow::Owned(_) => {
                        st.bad(offset, "record data not borrowable".into());
                        continue;
                    }
                };
                // Lax slicing: VLP-16 position packets carry a wrong IPv4 total length (a known
                // firmware quirk); the UDP header and payload are still good.
                let sliced = match etherparse::LaxSlicedPacket::from_ethernet(bytes) {
                    Ok(s) => s,
                    Err(e) => {
                        st.bad(offset, format!("not Ethernet/IP: {e}"));
                        continue;
                    }
                };
                let Some(etherparse::TransportSlice::Udp(udp)) = sliced.transport else {
                    st.other += 1;
                    continue;
                };
                let payload = udp.payload();
                let port = udp.destination_port();
                if port == data_port {
                    if payload.len() != DATA_PACKET_LEN {
                        st.bad(
                            offset,
                            format!(
                                "short or long data packet: {} bytes, 1206 expected",
                                payload.len()
                            ),
                        );
                        continue;
                    }
                    st.data_packets += 1;
                    each(DataPacket {
                        offset,
                        capture_ns: pkt.timestamp.as_nanos() as u64,
                        payload,
                    });
                } else if port == POSITION_PORT && payload.len() == POSITION_PACKET_LEN {
                    st.position_packets += 1;
                } else {
                    st.other += 1;
                }
            }
            Err(e) => {
                // a damaged record header: look for the next record further on (a header that
                // parses and is followed by another one, both near the last good timestamp)
                if let Some(skip) = resync(&parser, rem, last_ts) {
                    st.bad(
                        offset,
                        format!(
                            "corrupt record header ({}): {skip} bytes skipped to the next valid record at byte {}",
                            describe(&e),
                            offset + skip
                        ),
                    );
                    st.skipped_bytes += skip as u64;
                    rem = rem.get(skip..).unwrap_or(&[]);
                    continue;
                }
                let reason = match e {
                    // a plausible header the file ends inside of: the capture was cut off
                    pcap_file::PcapError::IncompleteBuffer if cut_off(&parser, rem) => {
                        format!("truncated record: {} bytes left", rem.len())
                    }
                    e => format!(
                        "corrupt record header ({}) and no valid record after it: the last {} bytes are not read",
                        describe(&e),
                        rem.len()
                    ),
                };
                st.skipped_bytes += rem.len() as u64;
                st.bad(offset, reason);
                break;
            }
        }
    }
    Ok(st)
}

/// Returns of one packet, decoded into a fixed buffer (a refused packet yields nothing).
/// Decode once and feed the same packet to several consumers (`push_decoded`).
#[derive(Debug)]
pub struct PacketPoints {
    buf: [Option<Point>; 384],
    n: usize,
}

impl PacketPoints {
    /// Decodes a data packet.
    pub fn decode(payload: &[u8]) -> Result<(Self, PacketInfo), packet::PacketError> {
        let mut pp = Self {
            buf: [None; 384],
            n: 0,
        };
        let info = packet::decode_packet(payload, |p| {
            if let Some(slot) = pp.buf.get_mut(pp.n) {
                *slot = Some(p);
                pp.n += 1;
            }
        })?;
        Ok((pp, info))
    }

    /// The returns in firing order.
    pub fn iter(&self) -> impl Iterator<Item = &Point> {
        self.buf.iter().take(self.n).flatten()
    }
}

/// The sensor's "µs past the hour" timestamps made monotonic across the top of the hour.
#[derive(Debug, Default, Clone, Copy)]
pub struct SensorClock {
    hour_base_us: u64,
    last_ts_us: Option<u32>,
}

impl SensorClock {
    /// Sensor time of a packet's first firing, µs.
    pub fn packet_us(&mut self, ts_us: u32) -> u64 {
        if let Some(prev) = self.last_ts_us {
            if ts_us < prev && prev - ts_us > 1_800_000_000 {
                self.hour_base_us += 3_600_000_000;
            }
        }
        self.last_ts_us = Some(ts_us);
        self.hour_base_us + u64::from(ts_us)
    }
}

/// A point of a revolution with its time from the revolution's first firing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RevPoint {
    /// The point.
    pub p: Point,
    /// ns after the revolution's first firing.
    pub time_offset_ns: u64,
}

/// Assembles revolutions from data packets: a revolution ends where the azimuth wraps.
#[derive(Debug, Default)]
pub struct Assembler {
    points: Vec<RevPoint>,
    revolution: u32,
    start_us: Option<u64>,
    last_az: Option<u16>,
    clock: SensorClock,
    start_rx_ns: u64,
    last_rx_ns: u64,
    started_at_wrap: bool,
    /// Packets refused by the decoder.
    pub refused: u64,
}

/// A complete revolution (borrowed from the assembler).
#[derive(Debug)]
pub struct Revolution<'a> {
    /// Index in the stream, from 0.
    pub index: u32,
    /// Sensor time of the first firing, µs (monotonic across hour wraps).
    pub start_us: u64,
    /// Receive time (the caller's clock) of the packet holding the first firing, ns.
    pub rx_ns: u64,
    /// Receive time of the packet holding the last firing, ns: when the revolution was
    /// complete (the time of validity of detections made from it, as for a sector).
    pub end_rx_ns: u64,
    /// False for the stream's first revolution when it did not start at the azimuth wrap
    /// (the sensor was already mid-turn), and for a last one cut short by `finish`.
    pub complete: bool,
    /// Points in firing order.
    pub points: &'a [RevPoint],
}

impl Assembler {
    /// An assembler with room for one revolution (28,800 firings) reserved up front.
    pub fn new() -> Self {
        Self {
            points: Vec::with_capacity(32_768),
            ..Default::default()
        }
    }

    /// Feeds one data packet received at `rx_ns` (the caller's clock); calls `done` for
    /// each revolution it completes.
    pub fn push(
        &mut self,
        payload: &[u8],
        rx_ns: u64,
        mut done: impl FnMut(&Revolution<'_>),
    ) -> Result<PacketInfo, packet::PacketError> {
        let (pts, info) = match PacketPoints::decode(payload) {
            Ok(v) => v,
            Err(e) => {
                self.refused += 1;
                return Err(e);
            }
        };
        self.push_decoded(&pts, info, rx_ns, &mut done);
        Ok(info)
    }

    /// Feeds one already decoded packet.
    pub fn push_decoded(
        &mut self,
        pts: &PacketPoints,
        info: PacketInfo,
        rx_ns: u64,
        mut done: impl FnMut(&Revolution<'_>),
    ) {
        let packet_us = self.clock.packet_us(info.timestamp_us);
        for p in pts.iter() {
            if let Some(last) = self.last_az {
                if p.azimuth_cdeg + 18_000 < last {
                    self.flush(&mut done, false);
                    self.started_at_wrap = true;
                }
            }
            self.last_az = Some(p.azimuth_cdeg);
            let t_us_ns = packet_us * 1000 + u64::from(p.time_offset_ns);
            if self.start_us.is_none() {
                self.start_rx_ns = rx_ns;
            }
            let start_ns = *self.start_us.get_or_insert(t_us_ns / 1000) * 1000;
            self.points.push(RevPoint {
                p: *p,
                time_offset_ns: t_us_ns.saturating_sub(start_ns),
            });
            self.last_rx_ns = rx_ns;
        }
    }

    fn flush(&mut self, done: &mut impl FnMut(&Revolution<'_>), at_end: bool) {
        if let Some(start_us) = self.start_us {
            done(&Revolution {
                index: self.revolution,
                start_us,
                rx_ns: self.start_rx_ns,
                end_rx_ns: self.last_rx_ns,
                complete: self.started_at_wrap && !at_end,
                points: &self.points,
            });
            self.revolution += 1;
        }
        self.points.clear();
        self.start_us = None;
    }

    /// Emits the last, possibly partial, revolution.
    pub fn finish(&mut self, mut done: impl FnMut(&Revolution<'_>)) {
        if !self.points.is_empty() {
            self.flush(&mut done, true);
        }
    }
}
