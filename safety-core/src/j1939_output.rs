//! The J1939 profile's outputs of a cycle: ISO/TS 21815-2's CxD command every cycle (with its
//! sequence counter and CRC, `ipc_schema::j1939::cxd`) and the CxD status at its own period;
//! and the check of the machine's reply against the commands sent. Nothing is sent while the
//! node holds no address (claiming, or Cannot Claim): the machine side then misses the command
//! and goes to its safe state by its own watchdog.

use crate::intervention::{Command, Events, OverrideState};
use ipc_schema::can::RawFrame;
use ipc_schema::j1939::cxd::{CxdCommand, CxdStatus, Health, Link, MachineReply, RateLimit};
use ipc_schema::msg::{BrakeHold, SafetyLevel};

/// Replies may accept any of the last this many commands sent (a reply comes every ECU cycle,
/// a command every safety cycle and on every detection list: several per ECU cycle).
pub const REPLY_WINDOW: u8 = 32;

/// Why a reply was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ReplyError {
    /// It accepts a sequence this node did not send recently.
    #[error("machine reply accepts command sequence {accepted}, which is not one of the last {REPLY_WINDOW} sent (the last sent: {last_sent}); the reply is refused")]
    UnknownSequence {
        /// The sequence it accepts.
        accepted: u8,
        /// The last one sent.
        last_sent: u8,
    },
}

/// The counters of the two output groups.
#[derive(Debug, Clone, Copy)]
pub struct J1939Outputs {
    link: Link,
    status_period_ns: u64,
    sequence: u8,
    sent_any: bool,
    status_counter: u8,
    last_status_ns: Option<u64>,
}

/// What the status reports beside the command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusInputs {
    /// The fault bits.
    pub faults: u32,
    /// The events so far.
    pub events: Events,
    /// The override.
    pub override_state: OverrideState,
    /// Stopping (the process is shutting down).
    pub stopping: bool,
}

fn limit(l: Option<f32>) -> RateLimit {
    l.map_or(RateLimit::Unlimited, RateLimit::AtMost)
}

impl J1939Outputs {
    /// Outputs on `link` (its CxD address is replaced by the claimed one at each cycle), the
    /// status every `status_period_s`.
    pub fn new(link: Link, status_period_s: f32) -> Self {
        Self {
            link,
            status_period_ns: (f64::from(status_period_s.max(0.0)) * 1.0e9) as u64,
            sequence: 0,
            sent_any: false,
            status_counter: 0,
            last_status_ns: None,
        }
    }

    /// The command of this cycle and, when its period has passed, the status; nothing without
    /// an `address`.
    pub fn frames(
        &mut self,
        address: Option<u8>,
        level: SafetyLevel,
        hold: BrakeHold,
        cmd: &Command,
        status: &StatusInputs,
        now_ns: u64,
    ) -> (Option<RawFrame>, Option<RawFrame>) {
        let Some(a) = address else {
            return (None, None);
        };
        self.link.cxd_address = a;
        let c = CxdCommand {
            sequence: self.sequence,
            intervention: cmd.kind,
            brake_hold: hold as u8,
            limit_ccw: limit(cmd.limit_rad_s[0]),
            limit_cw: limit(cmd.limit_rad_s[1]),
            stop_decel_rad_s2: cmd.stop_decel_rad_s2,
            inhibit_ccw: cmd.inhibit[0],
            inhibit_cw: cmd.inhibit[1],
            inhibit_raise: cmd.inhibit_lift[0],
            inhibit_lower: cmd.inhibit_lift[1],
            level: level as u8,
        }
        .encode(&self.link);
        if c.is_some() {
            self.sent_any = true;
            self.sequence = self.sequence.wrapping_add(1);
        }
        let due = self
            .last_status_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= self.status_period_ns);
        let s = if due {
            self.last_status_ns = Some(now_ns);
            let health = if status.stopping {
                Health::Stopping
            } else if status.faults != 0 {
                Health::Degraded
            } else {
                Health::Running
            };
            let f = CxdStatus {
                counter: self.status_counter,
                health,
                intervention: cmd.kind,
                override_active: status.override_state.active_since_ns.is_some(),
                override_expired: status.override_state.expired,
                last_event: status.events.last,
                event_counter: status.events.count,
                active_faults: status.faults & 0x00FF_FFFF,
            }
            .encode(&self.link);
            self.status_counter = self.status_counter.wrapping_add(1);
            f
        } else {
            None
        };
        (c, s)
    }

    /// The link as it stands (the CxD's current address).
    pub fn link(&self) -> Link {
        self.link
    }

    /// Checks a decoded reply: it must accept one of the last [`REPLY_WINDOW`] commands sent.
    pub fn check_reply(&self, r: &MachineReply) -> Result<(), ReplyError> {
        let last_sent = self.sequence.wrapping_sub(1);
        let age = last_sent.wrapping_sub(r.accepted_sequence);
        if self.sent_any && age < REPLY_WINDOW {
            Ok(())
        } else {
            Err(ReplyError::UnknownSequence {
                accepted: r.accepted_sequence,
                last_sent,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::j1939::cxd::{CommandStatus, Event, Intervention, MachineMode};

    const LINK: Link = Link {
        command_pgn: 0xEF00,
        reply_pgn: 0xEF00,
        status_pgn: 0xFF10,
        cxd_address: 0xA0,
        ecu_address: 0x27,
    };

    fn status() -> StatusInputs {
        StatusInputs {
            faults: 0,
            events: Events {
                last: Event::None,
                count: 0,
            },
            override_state: OverrideState::default(),
            stopping: false,
        }
    }

    fn reply(accepted: u8) -> MachineReply {
        MachineReply {
            counter: 0,
            accepted_sequence: accepted,
            status: CommandStatus::Accepted,
            override_switch: false,
            lever_neutral: true,
            brake_applied: false,
            mode: MachineMode::Operator,
            watchdog_tripped: false,
            operator_estop: false,
            ecu_time_ms: 0,
        }
    }

    #[test]
    fn a_command_each_cycle_a_status_each_period_and_none_without_an_address() {
        let mut o = J1939Outputs::new(LINK, 0.1);
        let ms = 1_000_000;
        let (c, s) = o.frames(
            None,
            SafetyLevel::Safe,
            BrakeHold::None,
            &Command::NONE,
            &status(),
            0,
        );
        assert_eq!((c, s), (None, None), "off the bus without an address");
        let mut statuses = 0;
        for k in 0..30u64 {
            let (c, s) = o.frames(
                Some(0x80),
                SafetyLevel::Safe,
                BrakeHold::None,
                &Command::NONE,
                &status(),
                k * 10 * ms,
            );
            let c = c.expect("a command every cycle");
            // from the claimed address, to the ECU
            assert_eq!(c.raw_id(), 0x0CEF_2780);
            let d = CxdCommand::decode(&c, &o.link()).expect("decodes");
            assert_eq!(d.sequence, k as u8);
            assert_eq!(d.intervention, Intervention::None);
            statuses += usize::from(s.is_some());
        }
        assert_eq!(statuses, 3, "every 100 ms over 300 ms");
    }

    #[test]
    fn a_reply_must_accept_a_command_sent() {
        let mut o = J1939Outputs::new(LINK, 0.1);
        assert!(o.check_reply(&reply(0)).is_err(), "nothing sent yet");
        for k in 0..40u64 {
            o.frames(
                Some(0xA0),
                SafetyLevel::Safe,
                BrakeHold::None,
                &Command::NONE,
                &status(),
                k,
            );
        }
        // sent 0..=39: the last 32 are 8..=39
        assert!(o.check_reply(&reply(39)).is_ok());
        assert!(o.check_reply(&reply(8)).is_ok());
        assert_eq!(
            o.check_reply(&reply(7)),
            Err(ReplyError::UnknownSequence {
                accepted: 7,
                last_sent: 39
            })
        );
        assert!(o.check_reply(&reply(40)).is_err(), "not sent yet");
    }
}
