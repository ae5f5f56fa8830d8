//! The `CanBus` trait and its backends: SocketCAN (`vcan0`, `can0`; production and HIL tests)
//! and a shared-memory stand-in over iceoryx2 with broadcast semantics, for hosts whose kernel
//! has no CAN. [`open`] picks one and logs which.
use crate::can::{RawFrame, EXTENDED, EXTENDED_ID_MASK, STANDARD_ID_MASK};
use core::time::Duration;

/// A CAN id filter: a frame passes when `frame.id & mask == id & mask` (SocketCAN's rule; ids
/// as [`RawFrame::id`] holds them, with the [`EXTENDED`] flag for 29-bit ones, and the flag in
/// the mask, so that a filter for one kind of id never passes the other kind).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IdFilter {
    /// Id to match.
    pub id: u32,
    /// Bits that must match.
    pub mask: u32,
}

impl IdFilter {
    /// Exactly one id (standard, or extended when its [`EXTENDED`] flag is set).
    pub const fn exact(id: u32) -> Self {
        let bits = if id & EXTENDED != 0 {
            EXTENDED_ID_MASK
        } else {
            STANDARD_ID_MASK
        };
        Self {
            id,
            mask: EXTENDED | bits,
        }
    }
    /// Every extended id whose bits under `mask` (of the 29) are those of `id`: e.g. one
    /// J1939 PGN from any source.
    pub const fn extended(id: u32, mask: u32) -> Self {
        Self {
            id: (id & EXTENDED_ID_MASK) | EXTENDED,
            mask: (mask & EXTENDED_ID_MASK) | EXTENDED,
        }
    }
    /// Whether `id` passes.
    pub fn matches(&self, id: u32) -> bool {
        id & self.mask == self.id & self.mask
    }
}

/// A bus operation failed.
#[derive(Debug, thiserror::Error)]
pub enum CanBusError {
    /// The interface could not be opened.
    #[error("cannot open CAN interface {iface}: {reason}")]
    Open {
        /// Interface name.
        iface: String,
        /// Why.
        reason: String,
    },
    /// A frame could not be sent.
    #[error("cannot send on {iface}: {reason}")]
    Send {
        /// Interface name.
        iface: String,
        /// Why.
        reason: String,
    },
    /// Receiving failed (not a timeout).
    #[error("cannot receive on {iface}: {reason}")]
    Receive {
        /// Interface name.
        iface: String,
        /// Why.
        reason: String,
    },
    /// A frame on the bus is not a classic data frame of at most 8 bytes.
    #[error("{iface}: unsupported frame (remote, error or FD frame) with id {id:#x}")]
    Unsupported {
        /// Interface name.
        iface: String,
        /// The raw id.
        id: u32,
    },
}

/// Send / receive with timeout / filters: what every process needs from a CAN bus.
pub trait CanBus {
    /// Backend and interface, e.g. `socketcan:vcan0` or `shm:vcan0`.
    fn describe(&self) -> String;
    /// Sends one frame (never blocks for long: a full TX queue is an error).
    fn send(&mut self, frame: &RawFrame) -> Result<(), CanBusError>;
    /// Receives the next frame passing the filters, waiting at most `timeout`; `Ok(None)` on
    /// timeout.
    fn receive(&mut self, timeout: Duration) -> Result<Option<RawFrame>, CanBusError>;
    /// Replaces the receive filters (empty: accept all).
    fn set_filters(&mut self, filters: &[IdFilter]) -> Result<(), CanBusError>;
    /// File descriptor to wait on beside other events, where the backend has one.
    fn raw_fd(&self) -> Option<i32> {
        None
    }
}

/// Which backend to use.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusChoice {
    /// SocketCAN if the interface exists, else the shared-memory stand-in (logged).
    Auto(String),
    /// SocketCAN only.
    SocketCan(String),
    /// The shared-memory stand-in only.
    Shm(String),
}

impl BusChoice {
    /// Parses `auto`, `auto:IFACE`, `shm`, `shm:IFACE`, or an interface name (SocketCAN).
    /// The default interface is `vcan0`.
    pub fn parse(s: &str) -> Self {
        let (kind, iface) = match s.split_once(':') {
            Some((k, i)) => (k, i.to_string()),
            None => (s, "vcan0".to_string()),
        };
        match kind {
            "auto" => Self::Auto(iface),
            "shm" => Self::Shm(iface),
            "socketcan" => Self::SocketCan(iface),
            other => Self::SocketCan(other.to_string()),
        }
    }
}

/// Opens a bus. With `Auto`, a SocketCAN failure is logged with its reason and the
/// shared-memory bus of the same name is used instead. `namespace` separates shm buses of
/// different stacks and tests (the iceoryx2 namespace of the process).
pub fn open(choice: &BusChoice, namespace: &str) -> Result<Box<dyn CanBus>, CanBusError> {
    match choice {
        #[cfg(feature = "socketcan")]
        BusChoice::SocketCan(iface) => {
            let bus = socket::SocketCanBus::open(iface)?;
            log::info!("CAN: using {} (kernel SocketCAN)", bus.describe());
            Ok(Box::new(bus))
        }
        #[cfg(not(feature = "socketcan"))]
        BusChoice::SocketCan(iface) => Err(CanBusError::Open {
            iface: iface.clone(),
            reason: "this build has no SocketCAN backend (feature `socketcan`)".into(),
        }),
        #[cfg(feature = "transport")]
        BusChoice::Shm(iface) => {
            let bus = shm::ShmCanBus::open(iface, namespace)?;
            log::info!(
                "CAN: using {} (shared-memory stand-in, no kernel CAN)",
                bus.describe()
            );
            Ok(Box::new(bus))
        }
        #[cfg(not(feature = "transport"))]
        BusChoice::Shm(iface) => Err(CanBusError::Open {
            iface: iface.clone(),
            reason: "this build has no shared-memory bus (feature `transport`)".into(),
        }),
        BusChoice::Auto(iface) => {
            let socket_err = match open(&BusChoice::SocketCan(iface.clone()), namespace) {
                Ok(bus) => return Ok(bus),
                Err(e) => e,
            };
            log::warn!("CAN: {socket_err}; falling back to the shared-memory bus");
            open(&BusChoice::Shm(iface.clone()), namespace)
        }
    }
}

/// Machine state from a CAN bus, for the processes that follow the machine (perception's
/// self-mask, mapping's bucket trajectory): drains what has arrived, without waiting, and
/// decodes complete cycles. Bad frames and bus errors are logged and counted, never fatal.
pub struct MachineStateInput {
    bus: Box<dyn CanBus>,
    decoder: crate::convert::MachineStateDecoder,
    /// Frames the decoder refused (CRC, counter, layout).
    pub refused: u64,
}

impl core::fmt::Debug for MachineStateInput {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("MachineStateInput")
            .field("bus", &self.bus.describe())
            .field("refused", &self.refused)
            .finish()
    }
}

impl MachineStateInput {
    /// Opens the bus `can` (see [`BusChoice::parse`]) for `machine` (two lost cycles allowed).
    pub fn open(
        can: &str,
        namespace: &str,
        machine: machine_model::config::MachineConfig,
    ) -> Result<Self, CanBusError> {
        Ok(Self {
            bus: open(&BusChoice::parse(can), namespace)?,
            decoder: crate::convert::MachineStateDecoder::new(machine, 2),
            refused: 0,
        })
    }

    /// Backend and interface.
    pub fn describe(&self) -> String {
        self.bus.describe()
    }

    /// Takes at most `max_frames` frames that have arrived (received at `now_ns`) and calls
    /// `on_state` with every machine state they complete. Returns the frames taken.
    pub fn poll(
        &mut self,
        now_ns: u64,
        max_frames: usize,
        mut on_state: impl FnMut(&crate::msg::MachineState),
    ) -> usize {
        let mut taken = 0;
        while taken < max_frames {
            match self.bus.receive(Duration::ZERO) {
                Ok(Some(f)) => {
                    taken += 1;
                    match self.decoder.push(&f, now_ns) {
                        Ok(Some(m)) => on_state(&m),
                        Ok(None) => {}
                        Err(e) => {
                            self.refused += 1;
                            log::warn!("machine state: {e}");
                        }
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    log::warn!("CAN: {e}");
                    break;
                }
            }
        }
        taken
    }
}

#[cfg(feature = "socketcan")]
pub mod socket {
    //! SocketCAN backend (the `socketcan` crate: maintained, covers raw sockets, filters and
    //! timeouts without our own `unsafe`).
    use super::*;
    use socketcan::{
        CanFilter, CanFrame, CanSocket, EmbeddedFrame, ExtendedId, Id, Socket, SocketOptions,
        StandardId,
    };
    use std::os::fd::AsRawFd;

    /// A raw CAN socket on one interface.
    #[derive(Debug)]
    pub struct SocketCanBus {
        iface: String,
        socket: CanSocket,
    }

    /// How to bring `iface` up: a virtual bus is created, a real one configured.
    fn bring_up_hint(iface: &str) -> String {
        if iface.starts_with("vcan") {
            format!("is it there? `ip link add dev {iface} type vcan && ip link set {iface} up`")
        } else {
            format!("is it there and up? `ip link set {iface} type can bitrate 500000 && ip link set {iface} up`, as deploy/systemd/excavator-can0.service does with the machine's bitrate; a named interface is never replaced by the shared-memory bus, only `auto` does that")
        }
    }

    impl SocketCanBus {
        /// Opens `iface` (e.g. `vcan0`).
        pub fn open(iface: &str) -> Result<Self, CanBusError> {
            let socket = CanSocket::open(iface).map_err(|e| CanBusError::Open {
                iface: iface.into(),
                reason: format!("{e} ({})", bring_up_hint(iface)),
            })?;
            Ok(Self {
                iface: iface.into(),
                socket,
            })
        }
    }

    impl CanBus for SocketCanBus {
        fn describe(&self) -> String {
            format!("socketcan:{}", self.iface)
        }
        fn send(&mut self, frame: &RawFrame) -> Result<(), CanBusError> {
            let bad_id = || CanBusError::Send {
                iface: self.iface.clone(),
                reason: format!("id {:#x} is not an 11-bit or a 29-bit id", frame.id),
            };
            let id = if frame.is_extended() {
                Id::Extended(ExtendedId::new(frame.raw_id()).ok_or_else(bad_id)?)
            } else {
                let raw = u16::try_from(frame.id).map_err(|_| bad_id())?;
                Id::Standard(StandardId::new(raw).ok_or_else(bad_id)?)
            };
            let f = CanFrame::new(id, frame.bytes()).ok_or_else(|| CanBusError::Send {
                iface: self.iface.clone(),
                reason: "more than 8 data bytes".into(),
            })?;
            self.socket.write_frame(&f).map_err(|e| CanBusError::Send {
                iface: self.iface.clone(),
                reason: e.to_string(),
            })
        }
        fn receive(&mut self, timeout: Duration) -> Result<Option<RawFrame>, CanBusError> {
            match self.socket.read_frame_timeout(timeout) {
                Ok(f) => {
                    let raw_id = match f.id() {
                        Id::Standard(s) => u32::from(s.as_raw()),
                        Id::Extended(e) => e.as_raw() | EXTENDED,
                    };
                    if !matches!(f, CanFrame::Data(_)) || f.data().len() > 8 {
                        return Err(CanBusError::Unsupported {
                            iface: self.iface.clone(),
                            id: raw_id,
                        });
                    }
                    let mut data = [0u8; 8];
                    let n = f.data().len().min(8);
                    if let (Some(dst), Some(src)) = (data.get_mut(..n), f.data().get(..n)) {
                        dst.copy_from_slice(src);
                    }
                    Ok(Some(RawFrame {
                        id: raw_id,
                        len: n as u8,
                        data,
                    }))
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    Ok(None)
                }
                Err(e) => Err(CanBusError::Receive {
                    iface: self.iface.clone(),
                    reason: e.to_string(),
                }),
            }
        }
        fn set_filters(&mut self, filters: &[IdFilter]) -> Result<(), CanBusError> {
            let fs: Vec<CanFilter> = filters
                .iter()
                .map(|f| CanFilter::new(f.id, f.mask))
                .collect();
            let r = if fs.is_empty() {
                self.socket.set_filter_accept_all()
            } else {
                self.socket.set_filters(&fs)
            };
            r.map_err(|e| CanBusError::Open {
                iface: self.iface.clone(),
                reason: format!("setting filters: {e}"),
            })
        }
        fn raw_fd(&self) -> Option<i32> {
            Some(self.socket.as_raw_fd())
        }
    }
}

#[cfg(feature = "transport")]
pub mod shm {
    //! The shared-memory stand-in: every participant publishes on and subscribes to one
    //! iceoryx2 service per interface (`<namespace>/can/<iface>`), and drops its own frames,
    //! so that every frame reaches every other participant, as on a bus. Frames carry a
    //! per-sender counter so that an overflowing receive queue is counted, not silent.
    use super::*;
    use crate::clock::monotonic_ns;
    use iceoryx2::port::listener::Listener;
    use iceoryx2::port::notifier::Notifier;
    use iceoryx2::port::publisher::Publisher;
    use iceoryx2::port::subscriber::Subscriber;
    use iceoryx2::prelude::*;
    use std::collections::HashMap;

    /// One frame on the shared-memory bus (32 bytes).
    #[repr(C)]
    #[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
    #[type_name("exc::v6::ShmCanFrame")]
    pub struct ShmCanFrame {
        /// The id as [`RawFrame::id`] holds it (11-bit, or 29-bit with the extended flag).
        pub id: u32,
        /// Per-sender counter.
        pub sender_seq: u32,
        /// Data length.
        pub len: u8,
        /// Reserved.
        pub _reserved: [u8; 7],
        /// Data.
        pub data: [u8; 8],
        /// Send time, CLOCK_MONOTONIC ns.
        pub sent_ns: u64,
    }

    /// Participants per shared-memory bus.
    pub const MAX_PARTICIPANTS: usize = 16;
    /// Frames queued per receiver (1.28 s of the 100 Hz machine-state traffic).
    pub const RX_QUEUE: usize = 512;

    /// A participant on a shared-memory bus.
    pub struct ShmCanBus {
        iface: String,
        _node: Node<ipc::Service>,
        publisher: Publisher<ipc::Service, ShmCanFrame, ()>,
        subscriber: Subscriber<ipc::Service, ShmCanFrame, ()>,
        notifier: Notifier<ipc::Service>,
        listener: Listener<ipc::Service>,
        filters: Vec<IdFilter>,
        seq: u32,
        last_seen: HashMap<u64, u32>,
        lost: u64,
    }

    impl core::fmt::Debug for ShmCanBus {
        fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
            write!(f, "ShmCanBus({})", self.iface)
        }
    }

    fn open_err(iface: &str, e: impl core::fmt::Debug) -> CanBusError {
        CanBusError::Open {
            iface: iface.into(),
            reason: format!("shared-memory bus: {e:?}"),
        }
    }

    impl ShmCanBus {
        /// Joins the bus `iface` in `namespace`.
        pub fn open(iface: &str, namespace: &str) -> Result<Self, CanBusError> {
            set_log_level_from_env_or(LogLevel::Error);
            let node = NodeBuilder::new()
                .create::<ipc::Service>()
                .map_err(|e| open_err(iface, e))?;
            let name = format!("{namespace}/can/{iface}");
            let sname: ServiceName = name.as_str().try_into().map_err(|e| open_err(iface, e))?;
            let svc = node
                .service_builder(&sname)
                .publish_subscribe::<ShmCanFrame>()
                .history_size(0)
                .subscriber_max_buffer_size(RX_QUEUE)
                .max_publishers(MAX_PARTICIPANTS)
                .max_subscribers(MAX_PARTICIPANTS)
                .enable_safe_overflow(true)
                .open_or_create()
                .map_err(|e| open_err(iface, e))?;
            let ename: ServiceName = format!("{name}/event")
                .as_str()
                .try_into()
                .map_err(|e| open_err(iface, e))?;
            let ev = node
                .service_builder(&ename)
                .event()
                .max_notifiers(MAX_PARTICIPANTS)
                .max_listeners(MAX_PARTICIPANTS)
                .open_or_create()
                .map_err(|e| open_err(iface, e))?;
            let publisher = svc
                .publisher_builder()
                .create()
                .map_err(|e| open_err(iface, e))?;
            let subscriber = svc
                .subscriber_builder()
                .create()
                .map_err(|e| open_err(iface, e))?;
            let notifier = ev
                .notifier_builder()
                .create()
                .map_err(|e| open_err(iface, e))?;
            let listener = ev
                .listener_builder()
                .create()
                .map_err(|e| open_err(iface, e))?;
            Ok(Self {
                iface: iface.into(),
                _node: node,
                publisher,
                subscriber,
                notifier,
                listener,
                filters: Vec::new(),
                seq: 0,
                last_seen: HashMap::new(),
                lost: 0,
            })
        }

        /// Frames other senders sent that this receiver's full queue dropped.
        pub fn frames_lost(&self) -> u64 {
            self.lost
        }

        fn try_take(&mut self) -> Result<Option<RawFrame>, CanBusError> {
            let own = self.publisher.id();
            loop {
                let sample = self
                    .subscriber
                    .receive()
                    .map_err(|e| CanBusError::Receive {
                        iface: self.iface.clone(),
                        reason: format!("{e:?}"),
                    })?;
                let Some(sample) = sample else {
                    return Ok(None);
                };
                if sample.origin() == own {
                    continue;
                }
                let f = *sample.payload();
                let key = sample.origin().value() as u64;
                if let Some(prev) = self.last_seen.insert(key, f.sender_seq) {
                    let gap = f.sender_seq.wrapping_sub(prev).wrapping_sub(1);
                    if gap > 0 && gap < u32::MAX / 2 {
                        self.lost += u64::from(gap);
                        log::warn!(
                            "{}: receive queue overflowed, {gap} frame(s) lost",
                            self.describe()
                        );
                    }
                }
                if !self.filters.is_empty() && !self.filters.iter().any(|fl| fl.matches(f.id)) {
                    continue;
                }
                return Ok(Some(RawFrame {
                    id: f.id,
                    len: f.len.min(8),
                    data: f.data,
                }));
            }
        }
    }

    impl CanBus for ShmCanBus {
        fn describe(&self) -> String {
            format!("shm:{}", self.iface)
        }
        fn send(&mut self, frame: &RawFrame) -> Result<(), CanBusError> {
            let id_ok = if frame.is_extended() {
                frame.id & !(EXTENDED | EXTENDED_ID_MASK) == 0
            } else {
                frame.id <= STANDARD_ID_MASK
            };
            if !id_ok || frame.len > 8 {
                return Err(CanBusError::Send {
                    iface: self.iface.clone(),
                    reason: format!(
                        "id {:#x} / length {} is not a classic CAN frame",
                        frame.id, frame.len
                    ),
                });
            }
            let f = ShmCanFrame {
                id: frame.id,
                len: frame.len,
                _reserved: [0; 7],
                sender_seq: self.seq,
                data: frame.data,
                sent_ns: monotonic_ns(),
            };
            self.seq = self.seq.wrapping_add(1);
            self.publisher.send_copy(f).map_err(|e| CanBusError::Send {
                iface: self.iface.clone(),
                reason: format!("{e:?}"),
            })?;
            let _ = self.notifier.notify();
            Ok(())
        }
        fn receive(&mut self, timeout: Duration) -> Result<Option<RawFrame>, CanBusError> {
            let deadline = std::time::Instant::now() + timeout;
            loop {
                if let Some(f) = self.try_take()? {
                    return Ok(Some(f));
                }
                let now = std::time::Instant::now();
                if now >= deadline {
                    return Ok(None);
                }
                crate::transport::wait_for_notification(&self.listener, deadline - now).map_err(
                    |e| CanBusError::Receive {
                        iface: self.iface.clone(),
                        reason: e.to_string(),
                    },
                )?;
            }
        }
        fn set_filters(&mut self, filters: &[IdFilter]) -> Result<(), CanBusError> {
            self.filters = filters.to_vec();
            Ok(())
        }
    }
}
