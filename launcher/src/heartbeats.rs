//! The stack's heartbeats as the supervisor's [`Liveness`]: every accepted message on the
//! `heartbeat` topic reports its sender's pid. A rejected one (CRC, version, a source that is
//! not one of the stack's processes) is no sign of life: it is counted and logged with its
//! reason, five lines a second and the rest summed up (a process publishing bad heartbeats is
//! about to be taken for hung, and the log says why).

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
    log: process_args::LogBudget,
}

impl Heartbeats {
    /// Subscribes through `ipc`.
    pub fn open(ipc: &Ipc) -> Result<Self, OpenError> {
        Ok(Self {
            sub: transport::heartbeat(ipc)?.subscriber()?,
            rejected: 0,
            log: process_args::LogBudget::per_second(),
        })
    }
}

impl Liveness for Heartbeats {
    fn poll(&mut self, _: &[(&str, u32)], beat: &mut dyn FnMut(u32)) {
        // a bounded drain (the queue holds 32), judged at one reading of the clock
        let now_ns = monotonic_ns();
        for _ in 0..64 {
            match self.sub.receive(now_ns) {
                Ok(Some(d)) => match d.accepted() {
                    Ok(h) => beat(h.pid),
                    Err(r) => {
                        self.rejected += 1;
                        if self.log.allow(now_ns) {
                            log::warn!(
                                "a heartbeat rejected (no sign of life for its sender, pid {}): {r}",
                                d.unchecked().pid
                            );
                        }
                    }
                },
                Ok(None) => break,
                Err(e) => {
                    log::warn!("heartbeats: {e}");
                    break;
                }
            }
        }
        if let Some(n) = self.log.summary(now_ns) {
            log::warn!(
                "{n} more heartbeats rejected, not logged one by one ({} since the start)",
                self.rejected
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::e2e::{Message, SourceId};
    use ipc_schema::msg::{ProcessKind, ProcessState};

    #[test]
    fn a_corrupt_heartbeat_is_counted_and_is_no_sign_of_life() {
        let ns = format!("lhb{}", std::process::id());
        let ipc = Ipc::open("heartbeats-test", &ns).expect("node");
        let mut hb = Heartbeats::open(&ipc).expect("subscriber");
        let mut publisher = transport::heartbeat(&ipc)
            .expect("topic")
            .publisher(SourceId::Perception)
            .expect("publisher");
        let now = monotonic_ns();
        let beat = |pid: u32, m: &mut Heartbeat| {
            m.process = ProcessKind::Perception as u8;
            m.state = ProcessState::Running as u8;
            m.pid = pid;
        };
        publisher.publish(now, now, |m| beat(111, m)).expect("good");
        // pid 222's heartbeat with its CRC broken after sealing
        let mut bad: Heartbeat = bytemuck::Zeroable::zeroed();
        beat(222, &mut bad);
        bad.stamp(SourceId::Perception, 1, now, now);
        bad.seal();
        bad.header.payload_crc32 ^= 1;
        publisher.send_raw_for_tests(&bad).expect("bad");
        let mut alive = Vec::new();
        hb.poll(&[], &mut |pid| alive.push(pid));
        assert_eq!(alive, vec![111]);
        assert_eq!(hb.rejected, 1);
    }
}
