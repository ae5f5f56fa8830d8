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
        })
    }

    /// Drains up to 64 frames and updates the mask; drops the mask when the machine state is
    /// older than [`MASK_MAX_AGE_NS`].
    pub fn poll<O: Outputs>(&mut self, p: &mut Perception<O>, now_ns: u64) {
        let last = &mut self.last_ns;
        self.input.poll(now_ns, FRAMES_PER_POLL, |m| {
            let state = MaskInput {
                stroke_m: m.stroke_m,
                swing_rad: m.swing_rad,
            };
            match p.set_machine_state(Some(state)) {
                Ok(()) => *last = Some(now_ns),
                Err(e) => log::warn!("machine state not usable for the mask: {e}"),
            }
        });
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

/// A PCAP capture's data packets, replayed at the capture's pace or as fast as possible.
#[derive(Debug)]
pub struct Replay {
    packets: Vec<ReplayPacket>,
    paced: bool,
    next: usize,
    /// (clock, capture time) of the first packet, once the replay has started.
    start_ns: Option<(u64, u64)>,
    /// What the capture held (malformed records counted with their offsets).
    pub stats: vlp16::source::ReplayStats,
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
            start_ns: None,
            stats,
        })
    }

    /// The next packet once it is due (sleeping until then when paced), or None at the end.
    fn next_due(&mut self, clock: fn() -> u64) -> Option<&ReplayPacket> {
        let pkt = self.packets.get(self.next)?;
        self.next = self.next.saturating_add(1);
        let (t0, c0) = *self.start_ns.get_or_insert((clock(), pkt.capture_ns));
        if self.paced {
            let due = t0.saturating_add(pkt.capture_ns.saturating_sub(c0));
            let now = clock();
            if due > now {
                std::thread::sleep(Duration::from_nanos(due - now));
            }
        }
        Some(pkt)
    }
}

/// A UDP socket receiving the sensor's data packets.
#[derive(Debug)]
pub struct UdpInput {
    socket: std::net::UdpSocket,
    buf: Box<[u8; 2048]>,
}

impl UdpInput {
    /// Binds `addr` (e.g. `0.0.0.0:2368`); a receive waits at most `poll_timeout` so that the
    /// loop keeps its heartbeat and machine input going without packets.
    pub fn bind(addr: &str, poll_timeout: Duration) -> Result<Self, InputError> {
        let err = |source| InputError::Udp {
            addr: addr.to_string(),
            source,
        };
        let socket = std::net::UdpSocket::bind(addr).map_err(err)?;
        socket.set_read_timeout(Some(poll_timeout)).map_err(err)?;
        Ok(Self {
            socket,
            buf: Box::new([0u8; 2048]),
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
    let end = loop {
        match source {
            PacketSource::Replay(r) => {
                let Some(pkt) = r.next_due(clock) else {
                    break RunEnd::EndOfReplay;
                };
                let now = clock();
                machine.poll(p, now);
                if let Err(e) = p.on_packet(&pkt.payload, now) {
                    log::warn!("packet at byte {} refused: {e}", pkt.offset);
                }
            }
            PacketSource::Udp(u) => {
                machine.poll(p, clock());
                match u.socket.recv_from(&mut u.buf[..]) {
                    Ok((n, from)) => {
                        let payload = u.buf.get(..n).unwrap_or(&[]);
                        if let Err(e) = p.on_packet(payload, clock()) {
                            log::warn!("packet from {from} refused: {e}");
                        }
                    }
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                        ) => {}
                    Err(e) => log::error!("UDP receive: {e}"),
                }
            }
        }
        let now = clock();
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
    if let Err(e) = hb.beat(clock(), ProcessState::Stopping) {
        log::error!("{e}");
    }
    end
}
