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
fn resync(parser: &PcapParser, rem: &[u8], last_ts: Option<std::time::Duration>) -> Option<usize> {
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

/// A revolution is cut (ended incomplete) when it has lasted this long in sensor time, ns: a
/// turn at [`ROTATION_MIN_HZ`] with a margin. Azimuth alone would never end one of a sensor
/// whose azimuth creeps or stalls.
pub const MAX_REVOLUTION_NS: u64 = 400_000_000;
/// A revolution is cut when it holds this many returns: a turn at [`ROTATION_MIN_HZ`] in dual
/// return mode (1,508 packets/s × 384 returns / 3 Hz = 193,024) with a margin.
pub const MAX_REVOLUTION_POINTS: usize = 262_144;

/// Assembles revolutions from data packets: a revolution ends where the azimuth wraps, or is cut
/// short (incomplete) at [`MAX_REVOLUTION_NS`] or [`MAX_REVOLUTION_POINTS`].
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
    /// Revolutions cut at [`MAX_REVOLUTION_NS`] or [`MAX_REVOLUTION_POINTS`].
    pub cut: u64,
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
    /// (the sensor was already mid-turn), for one cut at [`MAX_REVOLUTION_NS`] or
    /// [`MAX_REVOLUTION_POINTS`] and the one after it, and for a last one cut short by `finish`.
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
            let too_long = self.start_us.is_some_and(|s| {
                t_us_ns.saturating_sub(s * 1000) > MAX_REVOLUTION_NS
                    || self.points.len() >= MAX_REVOLUTION_POINTS
            });
            if too_long {
                self.cut += 1;
                self.flush(&mut done, true);
                self.started_at_wrap = false;
            }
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

    /// Ends the revolution; `incomplete` when it did not end at a wrap.
    fn flush(&mut self, done: &mut impl FnMut(&Revolution<'_>), incomplete: bool) {
        if let Some(start_us) = self.start_us {
            done(&Revolution {
                index: self.revolution,
                start_us,
                rx_ns: self.start_rx_ns,
                end_rx_ns: self.last_rx_ns,
                complete: self.started_at_wrap && !incomplete,
                points: &self.points,
            });
            self.revolution += 1;
        }
        self.points.clear();
        self.start_us = None;
    }

    /// Returns held for the revolution being assembled.
    pub fn buffered_points(&self) -> usize {
        self.points.len()
    }

    /// Emits the last, possibly partial, revolution.
    pub fn finish(&mut self, mut done: impl FnMut(&Revolution<'_>)) {
        if !self.points.is_empty() {
            self.flush(&mut done, true);
        }
    }
}

/// Slowest rotation accepted, Hz (the VLP-16 turns at 5 to 20 Hz; a margin below).
pub const ROTATION_MIN_HZ: f32 = 3.0;
/// Fastest rotation accepted, Hz (a margin above 20 Hz).
pub const ROTATION_MAX_HZ: f32 = 25.0;
/// The rotation is judged between packets at most this far apart in sensor time, µs: one turn
/// at [`ROTATION_MAX_HZ`], beyond which the azimuth's advance (modulo a turn) no longer tells the
/// rate. Over a longer gap (dropped packets) the next packet is taken as it is.
pub const ROTATION_CHECK_MAX_GAP_US: u32 = 40_000;
const HOUR_US: u32 = 3_600_000_000;

/// Why a well-formed packet does not continue the sweep.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SweepFault {
    /// The same sensor timestamp as the packet before (a frozen sensor clock, or a duplicated
    /// packet).
    #[error("sensor time stalled: timestamp {timestamp_us} µs past the hour again (a frozen sensor clock or a repeated packet)")]
    SensorTimeStalled {
        /// The repeated timestamp.
        timestamp_us: u32,
    },
    /// A sensor timestamp before the packet before's (a reordered packet or a sensor restart).
    #[error("sensor time went back {by_us} µs (a reordered packet or a sensor restart)")]
    SensorTimeBackward {
        /// How far back.
        by_us: u32,
    },
    /// The azimuth advanced at a rate the sensor cannot turn at: a stalled motor (0 Hz), a
    /// reversed one, or a corrupt stream.
    #[error("rotation {rate_hz:.2} Hz over {gap_us} µs is outside {ROTATION_MIN_HZ}..{ROTATION_MAX_HZ} Hz (a stalled or failing motor)")]
    RotationRate {
        /// The rate the two packets give, Hz.
        rate_hz: f32,
        /// Their distance in sensor time, µs.
        gap_us: u32,
    },
}

/// The sweep's continuity, packet to packet: sensor time must advance (modulo the hour) and the
/// azimuth must advance at a rate the sensor can turn at. Each packet is compared with the one
/// before it, refused or not, so a persistent fault keeps being refused and a new timeline (a
/// restarted sensor) is taken from its second packet on.
#[derive(Debug, Clone, Copy, Default)]
pub struct SweepCheck {
    last: Option<(u32, u16)>,
}

impl SweepCheck {
    /// Judges the next decoded packet.
    pub fn check(&mut self, info: &PacketInfo) -> Result<(), SweepFault> {
        let now = (info.timestamp_us, info.first_azimuth_cdeg);
        let Some((t0, az0)) = self.last.replace(now) else {
            return Ok(());
        };
        let forward_us = info.timestamp_us.wrapping_sub(t0).wrapping_add(HOUR_US) % HOUR_US;
        if forward_us == 0 {
            return Err(SweepFault::SensorTimeStalled {
                timestamp_us: info.timestamp_us,
            });
        }
        if forward_us > HOUR_US / 2 {
            return Err(SweepFault::SensorTimeBackward {
                by_us: HOUR_US - forward_us,
            });
        }
        if forward_us > ROTATION_CHECK_MAX_GAP_US {
            return Ok(());
        }
        let advance_cdeg = (i32::from(now.1) - i32::from(az0)).rem_euclid(36_000);
        let rate_hz = advance_cdeg as f32 / 36_000.0 / (forward_us as f32 * 1e-6);
        if (ROTATION_MIN_HZ..=ROTATION_MAX_HZ).contains(&rate_hz) {
            Ok(())
        } else {
            Err(SweepFault::RotationRate {
                rate_hz,
                gap_us: forward_us,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(timestamp_us: u32, az_cdeg: u16) -> PacketInfo {
        PacketInfo {
            timestamp_us,
            return_mode: packet::RETURN_STRONGEST,
            product_id: packet::PRODUCT_VLP16,
            first_azimuth_cdeg: az_cdeg,
        }
    }

    /// 10 Hz: 1,327 µs and 4.78° a packet (hand figures: 24 × 55.296 µs; 360° × 10 Hz × that).
    #[test]
    fn a_turning_sensor_passes_across_the_wrap_and_the_hour() {
        let mut c = SweepCheck::default();
        let mut t = HOUR_US - 50_000;
        let mut az = 35_000u32;
        for _ in 0..200 {
            assert_eq!(c.check(&info(t, az as u16)), Ok(()), "t {t} az {az}");
            t = (t + 1_327) % HOUR_US;
            az = (az + 478) % 36_000;
        }
        // 20 dropped packets: still judged, still 10 Hz
        t = (t + 20 * 1_327) % HOUR_US;
        az = (az + 20 * 478) % 36_000;
        assert_eq!(c.check(&info(t, az as u16)), Ok(()));
        // a second's gap (the rate cannot be told): taken as it is
        assert_eq!(c.check(&info(t + 1_000_000, 7)), Ok(()));
    }

    #[test]
    fn stalled_time_backward_time_and_a_stalled_motor_are_named() {
        let mut c = SweepCheck::default();
        assert_eq!(c.check(&info(1_000_000, 100)), Ok(()));
        assert_eq!(
            c.check(&info(1_000_000, 578)),
            Err(SweepFault::SensorTimeStalled {
                timestamp_us: 1_000_000
            })
        );
        assert_eq!(
            c.check(&info(990_000, 1_056)),
            Err(SweepFault::SensorTimeBackward { by_us: 10_000 })
        );
        // the new timeline goes on from the refused packet
        assert_eq!(c.check(&info(991_327, 1_534)), Ok(()));
        // the motor stops: every packet at the same azimuth is refused, however long
        for k in 1..100u32 {
            let r = c.check(&info(991_327 + k * 1_327, 1_534));
            assert!(
                matches!(r, Err(SweepFault::RotationRate { rate_hz, .. }) if rate_hz == 0.0),
                "{r:?}"
            );
        }
        // turning backwards by 4.78° a packet reads as almost a turn forward: 270 Hz
        let r = c.check(&info(991_327 + 100 * 1_327, 1_534 - 478));
        assert!(
            matches!(r, Err(SweepFault::RotationRate { rate_hz, .. }) if rate_hz > 200.0),
            "{r:?}"
        );
    }
}
