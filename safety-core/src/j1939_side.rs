//! The J1939 profile's side of a safety cycle: the node's address claim (`j1939-node`), the
//! frames from the machine that are not machine state (its ISO/TS 21815-2 reply, the operator's
//! lever, network management), and the cycle's outputs (the CxD command and status,
//! [`crate::j1939_output`]). Frames in with the clock reading of their read, frames out: the
//! same code in the process and in the replay.
//!
//! Refused and counted, never acted on: a frame of a PGN the profile does not have, a reply
//! that fails its checks (identity, length, CRC, a state in error or not available, or an
//! accepted sequence this node did not send), a lever frame from another address. A lever in
//! error or not available is a fault (`LEVER_UNAVAILABLE`): the intent is then unknown.

use crate::intervention::{Event, MachineSide};
use crate::j1939_output::{J1939Outputs, ReplyError, StatusInputs};
use crate::{Decision, SafetyCore};
use ipc_schema::can::RawFrame;
use ipc_schema::j1939::cxd::MachineReply;
use ipc_schema::j1939::joystick::SwingLever;
use ipc_schema::j1939::{Groups, J1939DecodeError, J1939Id};
use j1939_node::{ClaimStatus, Node, NodeEvent};
use machine_model::bus::J1939Config;

/// Network-management frames a cycle may have to send at most (a claim and an answer).
pub const PENDING_CAPACITY: usize = 4;

/// What became of one frame on the J1939 side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum J1939Outcome {
    /// Network management (an address claim or a request): handled.
    Network(NodeEvent),
    /// A valid reply or lever frame, taken.
    MachineSide,
    /// Refused (counted).
    Refused(J1939InputError),
}

/// Why a frame of the J1939 side was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum J1939InputError {
    /// The frame failed its decoding.
    #[error("J1939: {0}")]
    Decode(#[from] J1939DecodeError),
    /// The reply accepts a command this node did not send.
    #[error("J1939: {0}")]
    Reply(#[from] ReplyError),
}

/// Refusals so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Refusals {
    /// Frames of an unknown PGN, or standard frames on a J1939 bus.
    pub unknown: u32,
    /// Replies refused.
    pub replies: u32,
    /// Lever frames refused (in error, not available, or malformed).
    pub lever: u32,
}

/// The J1939 side of a cycle.
#[derive(Debug, Clone)]
pub struct J1939Side {
    node: Node,
    outputs: J1939Outputs,
    groups: Groups,
    started: bool,
    pending: heapless::Deque<RawFrame, PENDING_CAPACITY>,
    /// Network-management frames dropped because `pending` was full (a flood of requests).
    pub pending_dropped: u32,
    /// Refusals so far.
    pub refused: Refusals,
}

impl J1939Side {
    /// The side for the machine file's `[can.j1939]`.
    pub fn new(c: &J1939Config) -> Self {
        let groups = Groups::from_config(c);
        Self {
            node: Node::new(c),
            outputs: J1939Outputs::new(groups.link, c.status_period_s),
            groups,
            started: false,
            pending: heapless::Deque::new(),
            pending_dropped: 0,
            refused: Refusals::default(),
        }
    }

    /// The node's claim.
    pub fn claim(&self) -> ClaimStatus {
        self.node.status()
    }

    /// The address in the status: the claimed one, 0xFE after Cannot Claim, 0xFF while
    /// claiming.
    pub fn status_address(&self) -> u8 {
        match self.node.status() {
            ClaimStatus::Claimed { address } => address,
            ClaimStatus::CannotClaim => ipc_schema::j1939::id::NULL_ADDRESS,
            ClaimStatus::Idle | ClaimStatus::Claiming { .. } => 0xFF,
        }
    }

    /// The next network-management frame to send.
    pub fn take_pending(&mut self) -> Option<RawFrame> {
        self.pending.pop_front()
    }

    fn push(&mut self, f: Option<RawFrame>) {
        if let Some(f) = f {
            if self.pending.push_back(f).is_err() {
                self.pending_dropped = self.pending_dropped.saturating_add(1);
            }
        }
    }

    /// One frame from the bus read at `now_ns`; None for a machine-state frame (the cycle's
    /// decoder takes those).
    pub fn on_frame(
        &mut self,
        core: &mut SafetyCore,
        f: &RawFrame,
        now_ns: u64,
    ) -> Option<J1939Outcome> {
        let Ok(id) = J1939Id::of(f) else {
            self.refused.unknown = self.refused.unknown.saturating_add(1);
            return Some(J1939Outcome::Refused(J1939InputError::Decode(
                J1939DecodeError::NotExtended { id: f.id },
            )));
        };
        if let Some(h) = self.node.on_frame(f, now_ns) {
            self.push(h.send);
            if matches!(
                h.event,
                NodeEvent::Moved { .. } | NodeEvent::CannotClaim { .. }
            ) {
                core.note_event(Event::AddressChanged);
            }
            return Some(J1939Outcome::Network(h.event));
        }
        let g = self.groups;
        let ecu = g.link.ecu_address;
        if id.pgn == g.link.reply_pgn && id.source == ecu {
            return Some(self.on_reply(core, f, now_ns));
        }
        if id.pgn == g.lever_pgn {
            return Some(self.on_lever(core, f, now_ns));
        }
        if g.machine.group(id.pgn).is_some() {
            return None;
        }
        self.refused.unknown = self.refused.unknown.saturating_add(1);
        Some(J1939Outcome::Refused(J1939InputError::Decode(
            J1939DecodeError::UnknownPgn {
                pgn: id.pgn,
                sender: id.source,
            },
        )))
    }

    fn on_reply(&mut self, core: &mut SafetyCore, f: &RawFrame, now_ns: u64) -> J1939Outcome {
        let checked = MachineReply::decode(f, &self.outputs.link())
            .map_err(J1939InputError::from)
            .and_then(|r| {
                self.outputs
                    .check_reply(&r)
                    .map(|()| r)
                    .map_err(J1939InputError::from)
            });
        match checked {
            Ok(r) => {
                core.on_machine_reply(
                    MachineSide {
                        lever_neutral: r.lever_neutral,
                        override_switch: r.override_switch,
                    },
                    now_ns,
                );
                J1939Outcome::MachineSide
            }
            Err(e) => {
                self.refused.replies = self.refused.replies.saturating_add(1);
                J1939Outcome::Refused(e)
            }
        }
    }

    fn on_lever(&mut self, core: &mut SafetyCore, f: &RawFrame, now_ns: u64) -> J1939Outcome {
        let g = self.groups;
        match SwingLever::decode(f, g.lever_pgn, g.link.ecu_address) {
            Ok(l) => {
                core.on_lever(Some(l.deflection), now_ns);
                J1939Outcome::MachineSide
            }
            Err(e) => {
                self.refused.lever = self.refused.lever.saturating_add(1);
                if matches!(e, J1939DecodeError::Signal { .. }) {
                    // the machine says it has no lever reading: the intent is unknown
                    core.on_lever(None, now_ns);
                }
                J1939Outcome::Refused(e.into())
            }
        }
    }

    /// Before the core's step at `now_ns`: the claim at the first cycle, the contention
    /// window, and whether the node holds an address (without one, `ADDRESS_LOST`).
    pub fn before_step(&mut self, core: &mut SafetyCore, now_ns: u64) {
        if !self.started {
            self.started = true;
            let f = self.node.start(now_ns);
            self.push(f);
        }
        self.node.poll(now_ns);
        core.set_address_held(self.node.address().is_some());
    }

    /// After the step: the decision's frames are the command and (at its period) the status,
    /// nothing without an address.
    pub fn outputs(&mut self, core: &SafetyCore, d: &mut Decision, now_ns: u64) {
        let (hold, _) = core.brake_hold();
        let g = core.grader();
        let status = StatusInputs {
            faults: d.fault_reasons,
            events: g.events(),
            override_state: g.override_state(),
            stopping: false,
        };
        let (c, s) = self.outputs.frames(
            self.node.address(),
            d.level,
            hold,
            &d.command,
            &status,
            now_ns,
        );
        d.brake_frame = c;
        d.heartbeat_frame = s;
    }
}
