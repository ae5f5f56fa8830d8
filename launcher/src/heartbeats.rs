//! The stack's heartbeats as the supervisor's [`Liveness`]: every accepted message on the
//! `heartbeat` topic reports its sender's pid. A rejected one (CRC, version, a source that is
//! not one of the stack's processes) is no sign of life.

use crate::supervisor::Liveness;
use ipc_schema::clock::monotonic_ns;
use ipc_schema::msg::Heartbeat;
use ipc_schema::transport::{self, Ipc, OpenError, TopicSubscriber};

/// A subscriber to the `heartbeat` topic of the launcher's namespace.
#[derive(Debug)]
pub struct Heartbeats {
    sub: TopicSubscriber<Heartbeat>,
    /// Heartbeats refused by their E2E check or validation.
    pub rejected: u64,
}

impl Heartbeats {
    /// Subscribes through `ipc`.
    pub fn open(ipc: &Ipc) -> Result<Self, OpenError> {
        Ok(Self {
            sub: transport::heartbeat(ipc)?.subscriber()?,
            rejected: 0,
        })
    }
}

impl Liveness for Heartbeats {
    fn poll(&mut self, _: &[(&str, u32)], beat: &mut dyn FnMut(u32)) {
        // a bounded drain: the queue holds 32
        for _ in 0..64 {
            match self.sub.receive(monotonic_ns()) {
                Ok(Some(d)) => match d.accepted() {
                    Ok(h) => beat(h.pid),
                    Err(_) => self.rejected += 1,
                },
                Ok(None) => break,
                Err(e) => {
                    log::warn!("heartbeats: {e}");
                    break;
                }
            }
        }
    }
}
