//! iceoryx2 transport: one function per topic opens its service with the shared settings, a
//! publisher that writes payloads in place and seals them, and a subscriber that runs the E2E
//! checker and validation on every sample.
//!
//! ## Per-topic settings (one table, [`Topic::QOS`])
//! Every topic uses *safe overflow*: a full subscriber queue drops its oldest sample instead of
//! blocking the publisher (perception and the safety core must never wait for a slow reader).
//! A dropped sample is never silent: the sequence counter in the E2E header makes the next
//! accepted sample report `OK-SOME-LOST`, or `WRONG-SEQUENCE` beyond the allowed gap, and
//! safety-core treats the latter as a fault. History is 0 for sensor and safety data (a late
//! joiner must not act on an old sample) and 1 for reports (a late joiner gets the last map).
//!
//! Each topic has a companion event service (`<topic>/event`): publishers notify after every
//! send, subscribers attach the listener to a `WaitSet` (with `attach_deadline` to detect a
//! silent publisher) instead of polling.

use crate::e2e::{E2eChecker, E2eStatus, Message, SourceCheckers, SourceId, Verdicts};
use crate::msg;
use crate::validate::ValidationError;
use core::fmt::Debug;
use core::time::Duration;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

/// The iceoryx2 service flavour used by every process (inter-process, shared memory).
pub type Svc = ipc::Service;

/// Queue and connection settings of one topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples a late subscriber receives on connection.
    pub history: usize,
    /// Samples queued per subscriber before the oldest is dropped.
    pub subscriber_buffer: usize,
    /// Publishers allowed at once.
    pub max_publishers: usize,
    /// Subscribers allowed at once.
    pub max_subscribers: usize,
    /// Largest sequence gap still accepted as `OK-SOME-LOST`.
    pub max_lost: u64,
    /// Oldest time of validity a subscriber accepts by default, ns.
    pub max_age_ns: u64,
}

/// A payload with its topic name and settings.
pub trait Topic: Message + ZeroCopySend + Debug + 'static {
    /// Service name below the namespace.
    const NAME: &'static str;
    /// Settings.
    const QOS: Qos;
}

const MS: u64 = 1_000_000;

macro_rules! topic {
    ($t:ty, $name:literal, $qos:expr, $open:ident, $doc:literal) => {
        impl Topic for $t {
            const NAME: &'static str = $name;
            const QOS: Qos = $qos;
        }
        #[doc = $doc]
        pub fn $open(ipc: &Ipc) -> Result<TopicService<$t>, OpenError> {
            TopicService::open(ipc)
        }
    };
}

topic!(
    msg::LidarFrame,
    "lidar_cloud",
    Qos {
        history: 0,
        subscriber_buffer: 2,
        max_publishers: 1,
        max_subscribers: 4,
        max_lost: 10,
        max_age_ns: 500 * MS
    },
    lidar_cloud,
    "LiDAR clouds, perception → mapping and recorder. Buffer 2: mapping may skip frames."
);
topic!(
    msg::LidarPacket,
    "lidar_packets",
    Qos {
        history: 0,
        subscriber_buffer: 256,
        max_publishers: 1,
        max_subscribers: 4,
        max_lost: 0,
        max_age_ns: 1_000 * MS
    },
    lidar_packets,
    "The datagrams perception processed, with its clock reading and machine mask for each: its input journal, perception → recorder (a replay re-runs them). Buffer 256 (a third of a second of VLP-16 packets); no loss allowed: a replay needs every one."
);
topic!(
    msg::DetectionList,
    "detections",
    Qos { history: 0, subscriber_buffer: 32, max_publishers: 1, max_subscribers: 4, max_lost: msg::DETECTIONS_MAX_LOST, max_age_ns: 250 * MS },
    detections,
    "Detections, perception → safety-core, streamed (a list per packet in which objects closed, at least every 10 ms). Buffer 32 (tens of ms of lists); max age 2.5 LiDAR periods (the subscriber takes the machine file's); a gap above 2 lists is a fault: every list's objects are measured once."
);
topic!(
    msg::MachineState,
    "machine_state",
    Qos {
        history: 0,
        subscriber_buffer: 8,
        max_publishers: 2,
        max_subscribers: 8,
        max_lost: 2,
        max_age_ns: 30 * MS
    },
    machine_state,
    "Decoded machine state (from CAN), for processes that do not read the bus themselves."
);
topic!(
    msg::SafetyStatus,
    "safety_status",
    Qos {
        history: 0,
        subscriber_buffer: 8,
        max_publishers: 1,
        max_subscribers: 8,
        max_lost: 10,
        max_age_ns: 100 * MS
    },
    safety_status,
    "Safety status, safety-core → recorder, HMI, hil."
);
topic!(
    msg::StereoCloud,
    "stereo_cloud",
    Qos {
        history: 0,
        subscriber_buffer: 2,
        max_publishers: 1,
        max_subscribers: 4,
        max_lost: 30,
        max_age_ns: 1_000 * MS
    },
    stereo_cloud,
    "Dense stereo ground cloud, camera driver → mapping."
);
topic!(
    msg::MapReport,
    "map_report",
    Qos {
        history: 1,
        subscriber_buffer: 2,
        max_publishers: 1,
        max_subscribers: 8,
        max_lost: 1_000,
        max_age_ns: 60_000 * MS
    },
    map_report,
    "Elevation map and volume report, mapping → recorder, HMI."
);
topic!(
    msg::MappingInputs,
    "mapping_inputs",
    Qos {
        history: 0,
        subscriber_buffer: 64,
        max_publishers: 1,
        max_subscribers: 4,
        max_lost: 0,
        max_age_ns: 1_000 * MS
    },
    mapping_inputs,
    "What each mapping pass read (CAN frames, stereo clouds) with its clock readings: its input journal, mapping → recorder (a replay re-runs the dig tracker). No loss allowed: a replay needs every one."
);
topic!(
    msg::LogLine,
    "log",
    Qos {
        history: 0,
        subscriber_buffer: 256,
        max_publishers: 8,
        max_subscribers: 4,
        max_lost: u64::MAX,
        max_age_ns: 60_000 * MS
    },
    log_lines,
    "The processes' log lines, every process → recorder (foxglove.Log), HMI. Several publishers: a sequence per source."
);
topic!(
    msg::Heartbeat,
    "heartbeat",
    Qos {
        history: 0,
        subscriber_buffer: 32,
        max_publishers: 8,
        max_subscribers: 8,
        max_lost: 10,
        max_age_ns: 1_000 * MS
    },
    heartbeat,
    "Process heartbeats, every process → launcher, hil. Several publishers: check per source."
);

/// Could not open a node, service or port.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// A name is not a valid iceoryx2 name.
    #[error("invalid iceoryx2 name {name:?}: {reason}")]
    Name {
        /// The name.
        name: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// iceoryx2 refused to create the node.
    #[error("cannot create iceoryx2 node {name:?}: {reason}")]
    Node {
        /// The node name.
        name: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// iceoryx2 refused to open or create the service.
    #[error("cannot open iceoryx2 service {service:?}: {reason}; a process built from another schema version, or a service with other settings, may hold it")]
    Service {
        /// The service name.
        service: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// iceoryx2 refused to create a port.
    #[error("cannot create {port} on {service:?}: {reason}; too many ports of this kind (see Topic::QOS) or a dead process still holds one")]
    Port {
        /// Which port.
        port: &'static str,
        /// The service name.
        service: String,
        /// What iceoryx2 said.
        reason: String,
    },
}

/// A publish was refused.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    /// No sample could be loaned (all in use by slow subscribers).
    #[error("cannot loan a sample on {service}: {reason}")]
    Loan {
        /// The service name.
        service: &'static str,
        /// What iceoryx2 said.
        reason: String,
    },
    /// The payload failed validation and was not sent.
    #[error("payload for {service} refused before sending: {source}")]
    Invalid {
        /// The service name.
        service: &'static str,
        /// Why.
        source: ValidationError,
    },
    /// iceoryx2 failed to deliver.
    #[error("cannot send on {service}: {reason}")]
    Send {
        /// The service name.
        service: &'static str,
        /// What iceoryx2 said.
        reason: String,
    },
}

/// A receive failed in the transport itself (not a payload verdict).
#[derive(Debug, thiserror::Error)]
#[error("cannot receive on {service}: {reason}")]
pub struct ReceiveError {
    /// The service name.
    pub service: &'static str,
    /// What iceoryx2 said.
    pub reason: String,
}

/// Waiting for a listener's notification failed.
#[derive(Debug, thiserror::Error)]
#[error("waiting for an iceoryx2 notification: {reason}")]
pub struct WaitError {
    /// What iceoryx2 said.
    pub reason: String,
}

/// Waits up to `timeout` for a notification on `listener`, to the microsecond; true if one
/// arrived (all pending ones are consumed), false on the timeout or a signal (the caller looks
/// at its deadline and stop flag again). Not the listener's own `timed_wait`: iceoryx2 0.10's
/// Unix-datagram listener waits with the socket's `SO_RCVTIMEO`, which the kernel counts in
/// scheduler ticks (4 ms at `HZ=250`), so a wait until a 10 ms tick overshot it by up to a tick
/// each time (the simulated ECU's cycles began 4-18 ms late, and safety-core saw its machine
/// state go stale). `select` on the listener's descriptor is an hrtimer wait.
pub fn wait_for_notification(
    listener: &Listener<Svc>,
    timeout: Duration,
) -> Result<bool, WaitError> {
    use iceoryx2_bb_posix::file_descriptor_set::{
        FileDescriptorSet, FileDescriptorSetWaitError, FileEvent,
    };
    let set = FileDescriptorSet::new();
    let guard = set
        .add(listener)
        .map_err(|e| WaitError { reason: err_str(e) })?;
    let woken = match set.timed_wait(timeout, FileEvent::Read, |_| {}) {
        Ok(n) => n,
        Err(FileDescriptorSetWaitError::Interrupt) => 0,
        Err(e) => return Err(WaitError { reason: err_str(e) }),
    };
    drop(guard);
    if woken == 0 {
        return Ok(false);
    }
    // consume the notifications, or the descriptor stays readable
    listener
        .try_wait(|_| {})
        .map(|n| n > 0)
        .map_err(|e| WaitError { reason: err_str(e) })
}

fn err_str(e: impl Debug) -> String {
    format!("{e:?}")
}

/// A process's iceoryx2 node and namespace (services are named `<namespace>/<topic>`, so that
/// tests and several stacks on one machine stay apart).
#[derive(Debug)]
pub struct Ipc {
    node: Node<Svc>,
    namespace: String,
}

impl Ipc {
    /// Creates the node `name` (dead nodes' stale resources are cleaned on creation; the
    /// number cleaned is logged). iceoryx2's own log is set to errors only unless
    /// `IOX2_LOG_LEVEL` says otherwise (its default-config notice would open every log).
    pub fn open(name: &str, namespace: &str) -> Result<Self, OpenError> {
        set_log_level_from_env_or(LogLevel::Error);
        let node_name: NodeName = name.try_into().map_err(|e| OpenError::Name {
            name: name.into(),
            reason: err_str(e),
        })?;
        // Clean the stale resources of dead nodes (processes that were SIGKILLed or crashed)
        // explicitly before joining, so that their ports no longer count against the
        // services' limits, and say how many there were.
        let mut cleaned = 0u32;
        let mut failed = 0u32;
        let listed = Node::<Svc>::list(Config::global_config(), |state| {
            if let NodeState::Dead(view) = state {
                match view.try_remove_stale_resources() {
                    Ok(()) => cleaned += 1,
                    Err(_) => failed += 1,
                }
            }
            CallbackProgression::Continue
        });
        if let Err(e) = listed {
            log::warn!("iceoryx2: cannot list nodes to clean dead ones: {e:?}");
        }
        if cleaned > 0 || failed > 0 {
            log::info!("iceoryx2: cleaned up {cleaned} dead node(s) ({failed} failed)");
        }
        let node = NodeBuilder::new()
            .name(&node_name)
            .create::<Svc>()
            .map_err(|e| OpenError::Node {
                name: name.into(),
                reason: err_str(e),
            })?;
        Ok(Self {
            node,
            namespace: namespace.into(),
        })
    }

    /// The node (for WaitSets and `node.wait`).
    pub fn node(&self) -> &Node<Svc> {
        &self.node
    }

    /// The namespace.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// Full service name of `topic`.
    pub fn service_name(&self, topic: &str) -> String {
        format!("{}/{}", self.namespace, topic)
    }
}

fn service_name(s: &str) -> Result<ServiceName, OpenError> {
    s.try_into().map_err(|e| OpenError::Name {
        name: s.into(),
        reason: err_str(e),
    })
}

/// An opened topic: the data service and its event service.
#[derive(Debug)]
pub struct TopicService<M: Topic> {
    name: String,
    data: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, M, ()>,
    event: iceoryx2::service::port_factory::event::PortFactory<Svc>,
}

impl<M: Topic> TopicService<M> {
    /// Opens (or creates) the topic with its [`Topic::QOS`].
    pub fn open(ipc: &Ipc) -> Result<Self, OpenError> {
        let name = ipc.service_name(M::NAME);
        let q = M::QOS;
        let data = ipc
            .node
            .service_builder(&service_name(&name)?)
            .publish_subscribe::<M>()
            .history_size(q.history)
            .subscriber_max_buffer_size(q.subscriber_buffer.max(q.history))
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| OpenError::Service {
                service: name.clone(),
                reason: err_str(e),
            })?;
        let ev_name = format!("{name}/event");
        let event = ipc
            .node
            .service_builder(&service_name(&ev_name)?)
            .event()
            .max_notifiers(q.max_publishers)
            .max_listeners(q.max_subscribers)
            .open_or_create()
            .map_err(|e| OpenError::Service {
                service: ev_name,
                reason: err_str(e),
            })?;
        Ok(Self { name, data, event })
    }

    /// A publisher stamping `source` into every header.
    pub fn publisher(&self, source: SourceId) -> Result<TopicPublisher<M>, OpenError> {
        let publisher = self
            .data
            .publisher_builder()
            .create()
            .map_err(|e| OpenError::Port {
                port: "publisher",
                service: self.name.clone(),
                reason: err_str(e),
            })?;
        let notifier = self
            .event
            .notifier_builder()
            .create()
            .map_err(|e| OpenError::Port {
                port: "notifier",
                service: self.name.clone(),
                reason: err_str(e),
            })?;
        Ok(TopicPublisher {
            publisher,
            notifier,
            source,
            sequence: 0,
        })
    }

    /// A subscriber with the topic's default E2E limits.
    pub fn subscriber(&self) -> Result<TopicSubscriber<M>, OpenError> {
        self.subscriber_with(E2eChecker::new(M::QOS.max_lost, M::QOS.max_age_ns))
    }

    /// A subscriber with an explicit E2E checker (e.g. a configured maximum age).
    pub fn subscriber_with(&self, checker: E2eChecker) -> Result<TopicSubscriber<M>, OpenError> {
        let subscriber = self
            .data
            .subscriber_builder()
            .create()
            .map_err(|e| OpenError::Port {
                port: "subscriber",
                service: self.name.clone(),
                reason: err_str(e),
            })?;
        let listener = self
            .event
            .listener_builder()
            .create()
            .map_err(|e| OpenError::Port {
                port: "listener",
                service: self.name.clone(),
                reason: err_str(e),
            })?;
        Ok(TopicSubscriber {
            subscriber,
            listener,
            checkers: core::cell::Cell::new(SourceCheckers::new(checker)),
        })
    }
}

/// Publishes one topic; payloads are written in place in shared memory.
#[derive(Debug)]
pub struct TopicPublisher<M: Topic> {
    publisher: Publisher<Svc, M, ()>,
    notifier: Notifier<Svc>,
    source: SourceId,
    sequence: u64,
}

impl<M: Topic> TopicPublisher<M> {
    /// Loans a sample, zeroes it in place, lets `fill` write the payload (never built on the
    /// stack: a LiDAR frame is 655 KB), stamps the header (source, sequence, times), validates,
    /// seals and sends it, then notifies listeners. An invalid payload is not sent and does
    /// not consume a sequence number. Returns the sequence number sent.
    pub fn publish(
        &mut self,
        time_of_validity_ns: u64,
        publish_time_ns: u64,
        fill: impl FnOnce(&mut M),
    ) -> Result<u64, PublishError> {
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| PublishError::Loan {
                service: M::NAME,
                reason: err_str(e),
            })?;
        // SAFETY: `M: Message` requires `bytemuck::Pod`, whose derive proves that every field is
        // plain data for which the all-zero bit pattern is a valid value; the pointer comes
        // from iceoryx2's loan and points to exactly one `M` of properly aligned memory.
        #[allow(unsafe_code)]
        let mut sample = unsafe {
            sample.payload_mut().as_mut_ptr().write_bytes(0, 1);
            sample.assume_init()
        };
        let msg = sample.payload_mut();
        fill(msg);
        msg.stamp(
            self.source,
            self.sequence,
            time_of_validity_ns,
            publish_time_ns,
        );
        msg.validate().map_err(|source| PublishError::Invalid {
            service: M::NAME,
            source,
        })?;
        msg.seal();
        sample.send().map_err(|e| PublishError::Send {
            service: M::NAME,
            reason: err_str(e),
        })?;
        let seq = self.sequence;
        self.sequence = self.sequence.wrapping_add(1);
        // A failed notification only delays a waiting subscriber until its next wake-up or
        // deadline; the sample itself is delivered.
        if let Err(e) = self.notifier.notify() {
            log::warn!("{}: sample sent but listeners not notified: {e:?}", M::NAME);
        }
        Ok(seq)
    }

    /// Sends an already complete payload as is (no stamping, no validation, no sealing): for
    /// tests and the HIL's faulty perception, which must put corrupt messages on the wire.
    /// Never use it in a process of the stack.
    #[doc(hidden)]
    pub fn send_raw_for_tests(&mut self, payload: &M) -> Result<(), PublishError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| PublishError::Loan {
                service: M::NAME,
                reason: err_str(e),
            })?;
        let sample = sample.write_payload(*payload);
        sample.send().map_err(|e| PublishError::Send {
            service: M::NAME,
            reason: err_str(e),
        })?;
        let _ = self.notifier.notify();
        Ok(())
    }

    /// Next sequence number.
    pub fn next_sequence(&self) -> u64 {
        self.sequence
    }
}

pub use crate::e2e::Rejection;

/// One received sample with its verdicts.
#[derive(Debug)]
pub struct Delivery<M: Topic> {
    sample: Sample<Svc, M, ()>,
    /// E2E verdict.
    pub e2e: E2eStatus,
    /// Validation verdict.
    pub validation: Result<(), ValidationError>,
}

impl<M: Topic> Delivery<M> {
    /// The payload if both verdicts allow its use (`OK` or `OK-SOME-LOST`, and valid).
    pub fn accepted(&self) -> Result<&M, Rejection> {
        Verdicts {
            e2e: self.e2e,
            validation: self.validation,
        }
        .usable()?;
        Ok(self.sample.payload())
    }

    /// The payload regardless of verdicts, for diagnostics and recording only.
    pub fn unchecked(&self) -> &M {
        self.sample.payload()
    }
}

/// One sample taken without verdicts (see [`TopicSubscriber::take_then_read`]).
#[derive(Debug)]
pub struct Taken<M: Topic>(Sample<Svc, M, ()>);

impl<M: Topic> Taken<M> {
    /// The payload, unchecked: classify it before use.
    pub fn payload(&self) -> &M {
        self.0.payload()
    }
}

/// Subscribes to one topic.
#[derive(Debug)]
pub struct TopicSubscriber<M: Topic> {
    subscriber: Subscriber<Svc, M, ()>,
    listener: Listener<Svc>,
    // A Cell so that `receive` takes `&self`: a WaitSet guard borrows the listener while the
    // callback receives.
    checkers: core::cell::Cell<SourceCheckers>,
}

impl<M: Topic> TopicSubscriber<M> {
    /// Takes the next queued sample, if any, and classifies it at `now_ns`.
    pub fn receive(&self, now_ns: u64) -> Result<Option<Delivery<M>>, ReceiveError> {
        self.receive_then_read(|| now_ns)
    }

    /// Takes the next queued sample, if any, then reads `clock` and classifies the sample at
    /// that time. A consumer's time read before the take can be older than a sample published
    /// just before the take (the thread preempted in between), which then looks stamped in the
    /// future; a time read after the take cannot be.
    pub fn receive_then_read(
        &self,
        clock: impl FnOnce() -> u64,
    ) -> Result<Option<Delivery<M>>, ReceiveError> {
        let Some((Taken(sample), now_ns)) = self.take_then_read(clock)? else {
            return Ok(None);
        };
        let mut checkers = self.checkers.get();
        let Verdicts { e2e, validation } = checkers.classify(sample.payload(), now_ns);
        self.checkers.set(checkers);
        Ok(Some(Delivery {
            sample,
            e2e,
            validation,
        }))
    }

    /// Takes the next queued sample without classifying it, then reads `clock`: for a consumer
    /// that classifies with its own [`SourceCheckers`] (safety-core's cycle, whose replay must
    /// run the very same checks on the recorded messages).
    pub fn take_then_read(
        &self,
        clock: impl FnOnce() -> u64,
    ) -> Result<Option<(Taken<M>, u64)>, ReceiveError> {
        let Some(sample) = self.subscriber.receive().map_err(|e| ReceiveError {
            service: M::NAME,
            reason: err_str(e),
        })?
        else {
            return Ok(None);
        };
        Ok(Some((Taken(sample), clock())))
    }

    /// The event listener, to attach to a `WaitSet` (`attach_notification` or
    /// `attach_deadline`).
    pub fn listener(&self) -> &Listener<Svc> {
        &self.listener
    }

    /// Consumes pending wake-up events (call after a WaitSet woke on this listener).
    pub fn drain_events(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    /// Blocks up to `timeout` for a notification; true if one arrived. For simple consumers
    /// and tests; processes use a `WaitSet`.
    pub fn wait(&self, timeout: Duration) -> bool {
        matches!(wait_for_notification(&self.listener, timeout), Ok(true))
    }
}

/// Where systemd listens for a service's notifications (`NOTIFY_SOCKET`: a path, or an abstract
/// name after `@`).
#[derive(Debug)]
enum NotifyTarget {
    Path(std::path::PathBuf),
    Abstract(std::os::unix::net::SocketAddr),
}

impl NotifyTarget {
    fn from_env() -> std::io::Result<Option<Self>> {
        let Some(target) = std::env::var_os("NOTIFY_SOCKET") else {
            return Ok(None);
        };
        Ok(Some(match target.as_encoded_bytes().strip_prefix(b"@") {
            Some(name) => {
                use std::os::linux::net::SocketAddrExt;
                Self::Abstract(std::os::unix::net::SocketAddr::from_abstract_name(name)?)
            }
            None => Self::Path(target.into()),
        }))
    }

    fn send(&self, socket: &std::os::unix::net::UnixDatagram, bytes: &[u8]) -> std::io::Result<()> {
        match self {
            Self::Path(p) => socket.send_to(bytes, p).map(|_| ()),
            Self::Abstract(a) => socket.send_to_addr(bytes, a).map(|_| ()),
        }
    }
}

/// Sends one `sd_notify` message (`READY=1\nSTATUS=…\n`) to the socket `NOTIFY_SOCKET` names;
/// false when there is none (not started by systemd or the launcher).
pub fn sd_notify(message: &str) -> std::io::Result<bool> {
    let Some(target) = NotifyTarget::from_env()? else {
        return Ok(false);
    };
    let socket = std::os::unix::net::UnixDatagram::unbound()?;
    target.send(&socket, message.as_bytes())?;
    Ok(true)
}

/// systemd's service watchdog (`WatchdogSec=` in a unit: systemd sets `WATCHDOG_USEC` and
/// `NOTIFY_SOCKET`), kicked by each heartbeat: `WATCHDOG=1` at most every quarter of the
/// period, so that under systemd a hung process (no heartbeat) is killed and restarted by its
/// unit's rules, as the launcher does with the heartbeats. Without `WATCHDOG_USEC` (the
/// launcher, a shell, a test), or with a `WATCHDOG_PID` that is another process's, it does
/// nothing. The socket is opened once and never blocks.
#[derive(Debug)]
pub struct SystemdWatchdog {
    to: Option<(std::os::unix::net::UnixDatagram, NotifyTarget)>,
    every_ns: u64,
    last_ns: Option<u64>,
}

impl SystemdWatchdog {
    /// The watchdog the environment asks for (or none).
    pub fn from_env() -> Self {
        let off = Self {
            to: None,
            every_ns: u64::MAX,
            last_ns: None,
        };
        let usec = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|v| v.parse::<u64>().ok())
            .filter(|&u| u > 0);
        let ours = std::env::var("WATCHDOG_PID")
            .ok()
            .is_none_or(|p| p.parse::<u32>().ok() == Some(std::process::id()));
        let (Some(usec), true) = (usec, ours) else {
            return off;
        };
        let socket = std::os::unix::net::UnixDatagram::unbound()
            .and_then(|s| s.set_nonblocking(true).map(|()| s));
        match (socket, NotifyTarget::from_env()) {
            (Ok(s), Ok(Some(t))) => Self {
                to: Some((s, t)),
                every_ns: usec.saturating_mul(1_000) / 4,
                last_ns: None,
            },
            (s, t) => {
                log::error!(
                    "WATCHDOG_USEC is set but systemd cannot be told: socket {:?}, NOTIFY_SOCKET {:?}",
                    s.err(),
                    t.err()
                );
                off
            }
        }
    }

    /// Whether it sends anything.
    pub fn active(&self) -> bool {
        self.to.is_some()
    }

    /// A sign of life at `now_ns`.
    pub fn kick(&mut self, now_ns: u64) {
        let Some((socket, target)) = &self.to else {
            return;
        };
        if self
            .last_ns
            .is_some_and(|t| now_ns.saturating_sub(t) < self.every_ns)
        {
            return;
        }
        self.last_ns = Some(now_ns);
        // a full socket drops this kick; the next one comes within a quarter period
        let _ = target.send(socket, b"WATCHDOG=1\n");
    }
}

/// A process's heartbeat publisher with its cycle statistics; each `Running` beat also kicks
/// systemd's watchdog when the unit has one ([`SystemdWatchdog`]).
#[derive(Debug)]
pub struct ProcessHeartbeat {
    publisher: TopicPublisher<msg::Heartbeat>,
    process: msg::ProcessKind,
    cycles: u64,
    max_cycle_ns: u64,
    last_cycle_ns: u64,
    watchdog: SystemdWatchdog,
}

impl ProcessHeartbeat {
    /// Opens the heartbeat topic for `process`.
    pub fn open(ipc: &Ipc, process: msg::ProcessKind, source: SourceId) -> Result<Self, OpenError> {
        Ok(Self {
            publisher: heartbeat(ipc)?.publisher(source)?,
            process,
            cycles: 0,
            max_cycle_ns: 0,
            last_cycle_ns: 0,
            watchdog: SystemdWatchdog::from_env(),
        })
    }

    /// Work cycles recorded since start.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Records one work cycle's duration.
    pub fn cycle_done(&mut self, duration_ns: u64) {
        self.cycles = self.cycles.wrapping_add(1);
        self.last_cycle_ns = duration_ns;
        self.max_cycle_ns = self.max_cycle_ns.max(duration_ns);
    }

    /// Publishes a heartbeat stamped `now_ns`.
    pub fn beat(&mut self, now_ns: u64, state: msg::ProcessState) -> Result<u64, PublishError> {
        let (process, cycles, max, last) = (
            self.process,
            self.cycles,
            self.max_cycle_ns,
            self.last_cycle_ns,
        );
        let seq = self.publisher.publish(now_ns, now_ns, |m| {
            m.process = process as u8;
            m.state = state as u8;
            m.pid = std::process::id();
            m.cycle_count = cycles;
            m.max_cycle_ns = max;
            m.last_cycle_ns = last;
        })?;
        if state == msg::ProcessState::Running {
            self.watchdog.kick(now_ns);
        }
        Ok(seq)
    }
}

/// Why [`run_periodic`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopEnd {
    /// The requested duration passed.
    DurationElapsed,
    /// SIGINT or SIGTERM (iceoryx2's node handles both).
    Signal,
}

/// The process loop of a process without a safety deadline: every `period` it calls `each`
/// with the time and publishes a heartbeat, until `stop_at_ns` or a termination signal.
pub fn run_periodic(
    ipc: &Ipc,
    heartbeat: &mut ProcessHeartbeat,
    period: Duration,
    stop_at_ns: Option<u64>,
    mut each: impl FnMut(u64),
) -> LoopEnd {
    loop {
        if ipc.node().wait(period).is_err() {
            let _ = heartbeat.beat(crate::clock::monotonic_ns(), msg::ProcessState::Stopping);
            return LoopEnd::Signal;
        }
        let start = crate::clock::monotonic_ns();
        each(start);
        let end = crate::clock::monotonic_ns();
        heartbeat.cycle_done(end.saturating_sub(start));
        if let Err(e) = heartbeat.beat(end, msg::ProcessState::Running) {
            log::error!("{e}");
        }
        if matches!(stop_at_ns, Some(t) if end >= t) {
            let _ = heartbeat.beat(end, msg::ProcessState::Stopping);
            return LoopEnd::DurationElapsed;
        }
    }
}
