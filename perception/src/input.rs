//! The live process's inputs and its loop, callable from tests: VLP-16 data packets from a UDP
//! socket or a PCAP replay (at the capture's own pace or as fast as possible), the machine state
//! from the CAN bus turned into the mask of the machine's own points, and the heartbeat.
//! `main.rs` opens them from its arguments and calls [`run`]; the clock is passed in.

use crate::process::{MaskInput, Outputs, Perception};
use core::time::Duration;
use ipc_schema::msg::ProcessState;
use ipc_schema::transport::ProcessHeartbeat;
use std::path::Path;

/// A machine state older than this no longer masks (the machine then shows up as an object:
/// the safe direction), ns.
pub const MASK_MAX_AGE_NS: u64 = 100_000_000;
/// The heartbeat's period, ns.
pub const HEARTBEAT_NS: u64 = 100_000_000;
/// Machine-state frames drained per loop pass at most (the ECU sends five per 10 ms cycle).
const FRAMES_PER_POLL: usize = 64;

/// Why an input could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// The PCAP file could not be read.
    #[error("cannot read the PCAP {path}: {source}; pass --pcap with an existing capture")]
    ReadPcap {
        /// The path given.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not a classic PCAP.
    #[error("{path}: {source}")]
    Pcap {
        /// The path given.
        path: String,
        /// The parser's refusal.
        source: vlp16::source::PcapHeaderError,
    },
    /// The UDP socket could not be bound or configured.
    #[error("cannot listen on UDP {addr}: {source}; pass --udp with a free local address")]
    Udp {
        /// The address given.
        addr: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The CAN input could not be opened.
    #[error("machine-state input: {0}")]
    Can(#[from] ipc_schema::bus::CanBusError),
    /// A publisher could not be opened.
    #[error(transparent)]
    Ipc(#[from] ipc_schema::transport::OpenError),
    /// The machine file's geometry does not give a kinematics for the mask.
    #[error("machine mask: {0}")]
    Mask(#[from] machine_model::kinematics::KinematicsError),
}

/// The machine state from the CAN bus, handed to perception for the mask of the machine's own
/// points.
#[derive(Debug)]
pub struct MachineInput {
    input: ipc_schema::bus::MachineStateInput,
    last_ns: Option<u64>,
    unusable: process_args::LogBudget,
}

impl MachineInput {
    /// Opens the CAN input (`auto[:IFACE]`, `shm[:IFACE]` or an interface) for this machine.
    pub fn open(
        can: &str,
        namespace: &str,
        machine: machine_model::config::MachineConfig,
    ) -> Result<Self, InputError> {
        Ok(Self {
            input: ipc_schema::bus::MachineStateInput::open(can, namespace, machine)?,
            last_ns: None,
            unusable: process_args::LogBudget::per_second(),
        })
    }

    /// Drains up to 64 frames and updates the mask; drops the mask when the machine state is
    /// older than [`MASK_MAX_AGE_NS`].
    pub fn poll<O: Outputs>(&mut self, p: &mut Perception<O>, now_ns: u64) {
        let (last, unusable) = (&mut self.last_ns, &mut self.unusable);
        self.input.poll(now_ns, FRAMES_PER_POLL, |m| {
            let state = MaskInput {
                stroke_m: m.stroke_m,
                swing_rad: m.swing_rad,
            };
            match p.set_machine_state(Some(state)) {
                Ok(()) => *last = Some(now_ns),
                Err(e) if unusable.allow(now_ns) => {
                    log::warn!("machine state not usable for the mask: {e}")
                }
                Err(_) => {}
            }
        });
        if let Some(n) = self.unusable.summary(now_ns) {
            log::warn!("{n} more machine states not usable for the mask, not logged one by one");
        }
        if matches!(self.last_ns, Some(t) if now_ns.saturating_sub(t) > MASK_MAX_AGE_NS) {
            // clearing cannot fail
            let _ = p.set_machine_state(None);
            self.last_ns = None;
        }
    }
}

/// One data packet of a replay, copied out of the capture.
#[derive(Debug)]
struct ReplayPacket {
    /// Byte offset of its record in the file (for error messages).
    offset: usize,
    /// Capture time, ns.
    capture_ns: u64,
    payload: Vec<u8>,
}

/// A paced replay never waits longer than this for a packet, ns: a longer gap in the capture
/// (the recording paused, a corrupt timestamp) is shortened to it, counted and logged.
pub const REPLAY_GAP_MAX_NS: u64 = 1_000_000_000;
/// The longest single sleep of a paced replay, ns: between two, the loop polls the machine
/// input, beats the heartbeat and checks for a stop (a signal), as it does for UDP.
pub const REPLAY_SLICE_NS: u64 = 50_000_000;

/// A PCAP capture's data packets, replayed at the capture's pace or as fast as possible.
#[derive(Debug)]
pub struct Replay {
    packets: Vec<ReplayPacket>,
    paced: bool,
    next: usize,
    /// When the next packet is due on the replay's clock (paced; None before the first).
    due_ns: Option<u64>,
    /// Gaps of the capture shortened to [`REPLAY_GAP_MAX_NS`].
    pub gaps_shortened: u64,
    /// What the capture held (malformed records counted with their offsets).
    pub stats: vlp16::source::ReplayStats,
}

/// What a replay has now.
#[derive(Debug)]
enum Due<'a> {
    /// This packet, due now.
    Packet(&'a ReplayPacket),
    /// Nothing yet (the replay slept up to [`REPLAY_SLICE_NS`]).
    Wait,
    /// No packet left.
    End,
}

impl Replay {
    /// Reads the capture at `path`; `paced` replays it at the capture's own pace.
    pub fn open(path: &Path, paced: bool) -> Result<Self, InputError> {
        let data = std::fs::read(path).map_err(|source| InputError::ReadPcap {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_pcap(&data, paced).map_err(|source| InputError::Pcap {
            path: path.display().to_string(),
            source,
        })
    }

    /// The data packets of a PCAP image.
    pub fn from_pcap(data: &[u8], paced: bool) -> Result<Self, vlp16::source::PcapHeaderError> {
        let mut packets = Vec::new();
        let stats = vlp16::source::replay(data, vlp16::source::DATA_PORT, |pkt| {
            packets.push(ReplayPacket {
                offset: pkt.offset,
                capture_ns: pkt.capture_ns,
                payload: pkt.payload.to_vec(),
            })
        })?;
        Ok(Self {
            packets,
            paced,
            next: 0,
            due_ns: None,
            gaps_shortened: 0,
            stats,
        })
    }

    /// The wait before packet `k + 1` once packet `k` has gone: the capture's gap between them,
    /// at most [`REPLAY_GAP_MAX_NS`] (a capture time going back: none); and the capture's gap
    /// when it was longer.
    fn gap_after(&self, k: usize) -> (u64, Option<u64>) {
        let (Some(a), Some(b)) = (self.packets.get(k), self.packets.get(k + 1)) else {
            return (0, None);
        };
        let gap = b.capture_ns.saturating_sub(a.capture_ns);
        if gap > REPLAY_GAP_MAX_NS {
            (REPLAY_GAP_MAX_NS, Some(gap))
        } else {
            (gap, None)
        }
    }

    /// The next packet once it is due; when paced and it is not due yet, sleeps up to
    /// [`REPLAY_SLICE_NS`] and says to wait.
    fn next_due(&mut self, clock: fn() -> u64) -> Due<'_> {
        let k = self.next;
        if k >= self.packets.len() {
            return Due::End;
        }
        if self.paced {
            let now = clock();
            let due = *self.due_ns.get_or_insert(now);
            if due > now {
                std::thread::sleep(Duration::from_nanos((due - now).min(REPLAY_SLICE_NS)));
                return Due::Wait;
            }
            let (wait, long) = self.gap_after(k);
            if let Some(gap) = long {
                self.gaps_shortened += 1;
                log::info!(
                    "the capture pauses {:.3} s before the record at byte {}: replayed after {} s",
                    gap as f64 * 1e-9,
                    self.packets.get(k + 1).map_or(0, |p| p.offset),
                    REPLAY_GAP_MAX_NS / 1_000_000_000
                );
            }
            self.due_ns = Some(due.saturating_add(wait));
        }
        self.next = k + 1;
        self.packets.get(k).map_or(Due::End, Due::Packet)
    }

    /// When each packet is due, paced, from the first's (ns): the schedule [`Replay::next_due`]
    /// keeps.
    pub fn schedule_ns(&self) -> Vec<u64> {
        let mut at = 0u64;
        let mut out = Vec::with_capacity(self.packets.len());
        for k in 0..self.packets.len() {
            out.push(at);
            at = at.saturating_add(self.gap_after(k).0);
        }
        out
    }
}

/// A UDP socket receiving the sensor's data packets.
#[derive(Debug)]
pub struct UdpInput {
    socket: std::net::UdpSocket,
    buf: Box<[u8; 2048]>,
    /// The sensor's address: datagrams from any other are ignored (None: from any address).
    source: Option<std::net::IpAddr>,
    /// Datagrams ignored for coming from another address than `source`.
    pub foreign: u64,
}

impl UdpInput {
    /// Binds `addr` (e.g. `0.0.0.0:2368`, or the controller's address on the sensor's network);
    /// a receive waits at most `poll_timeout` so that the loop keeps its heartbeat and machine
    /// input going without packets. With `source`, only the sensor's datagrams are processed.
    pub fn bind(
        addr: &str,
        poll_timeout: Duration,
        source: Option<std::net::IpAddr>,
    ) -> Result<Self, InputError> {
        let err = |source| InputError::Udp {
            addr: addr.to_string(),
            source,
        };
        let socket = std::net::UdpSocket::bind(addr).map_err(err)?;
        socket.set_read_timeout(Some(poll_timeout)).map_err(err)?;
        Ok(Self {
            socket,
            buf: Box::new([0u8; 2048]),
            source,
            foreign: 0,
        })
    }
}

/// Where the packets come from.
#[derive(Debug)]
pub enum PacketSource {
    /// A capture.
    Replay(Replay),
    /// The live sensor.
    Udp(UdpInput),
}

/// Why [`run`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunEnd {
    /// `stop` said so (a signal, the duration).
    Stopped,
    /// The replay has no packet left.
    EndOfReplay,
}

/// The process's loop: each pass polls the machine input, takes one packet (a refused one is
/// logged with where it came from and counted by [`Perception`]), and beats the heartbeat every
/// [`HEARTBEAT_NS`]; it returns when `stop(now)` is true or a replay ends, after a last
/// `Stopping` heartbeat.
pub fn run<O: Outputs>(
    source: &mut PacketSource,
    p: &mut Perception<O>,
    machine: &mut MachineInput,
    hb: &mut ProcessHeartbeat,
    clock: fn() -> u64,
    mut stop: impl FnMut(u64) -> bool,
) -> RunEnd {
    let mut last_beat_ns: Option<u64> = None;
    // a refused datagram is logged, five a second; the rest are counted and summed up
    let mut refusals = process_args::LogBudget::per_second();
    let mut receive_errors = process_args::LogBudget::per_second();
    let mut foreign = process_args::LogBudget::per_second();
    let end = loop {
        match source {
            PacketSource::Replay(r) => match r.next_due(clock) {
                Due::End => break RunEnd::EndOfReplay,
                Due::Wait => machine.poll(p, clock()),
                Due::Packet(pkt) => {
                    let now = clock();
                    machine.poll(p, now);
                    if let Err(e) = p.on_packet(&pkt.payload, now) {
                        if refusals.allow(now) {
                            log::warn!("packet at byte {} refused: {e}", pkt.offset);
                        }
                    }
                }
            },
            PacketSource::Udp(u) => {
                machine.poll(p, clock());
                match u.socket.recv_from(&mut u.buf[..]) {
                    Ok((_, from)) if u.source.is_some_and(|s| s != from.ip()) => {
                        u.foreign += 1;
                        if foreign.allow(clock()) {
                            log::warn!(
                                "datagram from {from} ignored: not the sensor's address {}",
                                u.source.map_or(String::new(), |s| s.to_string())
                            );
                        }
                    }
                    Ok((n, from)) => {
                        let payload = u.buf.get(..n).unwrap_or(&[]);
                        let now = clock();
                        if let Err(e) = p.on_packet(payload, now) {
                            if refusals.allow(now) {
                                log::warn!("packet from {from} refused: {e}");
                            }
                        }
                    }
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::WouldBlock
                                | std::io::ErrorKind::TimedOut
                                | std::io::ErrorKind::Interrupted
                        ) => {}
                    Err(e) if receive_errors.allow(clock()) => log::error!("UDP receive: {e}"),
                    Err(_) => {}
                }
            }
        }
        let now = clock();
        sum_up(&mut refusals, &mut receive_errors, p, now);
        if let Some(n) = foreign.summary(now) {
            log::warn!("{n} more datagrams from other addresses than the sensor's ignored");
        }
        if last_beat_ns.is_none_or(|t| now.saturating_sub(t) >= HEARTBEAT_NS) {
            last_beat_ns = Some(now);
            if let Err(e) = hb.beat(now, ProcessState::Running) {
                log::error!("{e}");
            }
        }
        if stop(now) {
            break RunEnd::Stopped;
        }
    };
    // what the last window counted is said before the process ends
    sum_up(&mut refusals, &mut receive_errors, p, u64::MAX);
    if let Some(n) = foreign.summary(u64::MAX) {
        log::warn!("{n} more datagrams from other addresses than the sensor's ignored");
    }
    if let Err(e) = hb.beat(clock(), ProcessState::Stopping) {
        log::error!("{e}");
    }
    end
}

/// Logs what the budgets counted and did not log, once their window has passed at `now`.
fn sum_up<O: Outputs>(
    refusals: &mut process_args::LogBudget,
    receive_errors: &mut process_args::LogBudget,
    p: &Perception<O>,
    now: u64,
) {
    if let Some(n) = refusals.summary(now) {
        let c = &p.counters;
        log::warn!(
            "{n} more packets refused, not logged one by one (since the start: {} not VLP-16 data, {:?})",
            c.refused_packets,
            c.sweep_faults
        );
    }
    if let Some(n) = receive_errors.summary(now) {
        log::error!("{n} more UDP receive errors, not logged one by one");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAPTURE: &[u8] = include_bytes!("../tests/data/VLP_16_Single.pcap");

    /// The capture with every record from the 400th on stamped 10^6 s later (its seconds field:
    /// bytes 0..4 of a record header, little endian; records walked by hand).
    fn with_a_long_pause() -> (Vec<u8>, u64) {
        let mut data = CAPTURE.to_vec();
        let (mut at, mut k) = (24usize, 0usize);
        let mut first_late_capture_ns = 0;
        while at + 16 <= data.len() {
            let field =
                |d: &[u8], i: usize| u32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]]);
            let incl = field(&data, at + 8) as usize;
            if k >= 400 {
                let sec = field(&data, at) + 1_000_000;
                if k == 400 {
                    first_late_capture_ns =
                        u64::from(sec) * 1_000_000_000 + u64::from(field(&data, at + 4)) * 1_000;
                }
                data[at..at + 4].copy_from_slice(&sec.to_le_bytes());
            }
            at += 16 + incl;
            k += 1;
        }
        (data, first_late_capture_ns)
    }

    /// A capture that pauses 10^6 s (perception slept for days and ignored SIGTERM): the wait
    /// is shortened to a second; the capture's other gaps are kept exactly.
    #[test]
    fn a_long_pause_in_a_capture_is_replayed_as_a_second() {
        let (data, late_ns) = with_a_long_pause();
        let r = Replay::from_pcap(&data, true).expect("capture");
        let at = r.schedule_ns();
        let k = r
            .packets
            .iter()
            .position(|p| p.capture_ns >= late_ns)
            .expect("a packet after the pause");
        let capture = |i: usize| r.packets[i].capture_ns;
        assert_eq!(at[k] - at[k - 1], REPLAY_GAP_MAX_NS);
        assert_eq!(at[k - 1], capture(k - 1) - capture(0));
        let last = r.packets.len() - 1;
        assert_eq!(
            at[last] - at[k],
            capture(last) - capture(k),
            "the gaps after the pause are the capture's"
        );
        // the whole replay: the capture's 1.1 s of packets, the pause replaced by a second
        let pause = capture(k) - capture(k - 1);
        assert_eq!(
            at[last],
            capture(last) - capture(0) - pause + REPLAY_GAP_MAX_NS
        );
    }

    /// A paced replay never sleeps more than a slice: the loop gets to check for a stop.
    #[test]
    fn a_paced_replay_waits_in_slices() {
        let (data, _) = with_a_long_pause();
        let mut r = Replay::from_pcap(&data, true).expect("capture");
        let clock = ipc_schema::clock::monotonic_ns;
        let mut released = 0usize;
        let mut waits = 0usize;
        let mut longest_wait_ns = 0u64;
        loop {
            let t = clock();
            match r.next_due(clock) {
                Due::End => break,
                Due::Packet(_) => released += 1,
                Due::Wait => {
                    waits += 1;
                    longest_wait_ns = longest_wait_ns.max(clock() - t);
                }
            }
        }
        assert_eq!(released, r.packets.len());
        assert_eq!(r.gaps_shortened, 1);
        // the second's pause is waited for in slices of at most 50 ms (+ the scheduler's slack)
        assert!(waits >= 20, "{waits} waits");
        assert!(
            longest_wait_ns < 4 * REPLAY_SLICE_NS,
            "{longest_wait_ns} ns"
        );
    }
}
