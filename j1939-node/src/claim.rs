//! J1939-81's address claim for one node, around `sae-j1939-rs`'s `AddressClaimer` (which
//! settles contention by the NAME rule and picks a free address when the node must move): this
//! type adds the contention window's timing from the times passed in, makes the frames (Address
//! Claimed to global, priority 6; Cannot Claim Address from the null address), answers a Request
//! for Address Claimed, and says what happened ([`NodeEvent`]) so that the caller logs it and
//! reports it in its status.

use ipc_schema::can::RawFrame;
use ipc_schema::j1939::id::{J1939Id, ADDRESS_CLAIMED, GLOBAL_ADDRESS, NULL_ADDRESS, REQUEST};
use machine_model::bus::J1939Config;
use sae_j1939_rs::address_claim::{AddressClaimer, ClaimAction, ClaimState};
use sae_j1939_rs::{Address, Name};

/// J1939-81's priority of the Address Claimed message.
pub const CLAIM_PRIORITY: u8 = 6;

/// Where the node stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClaimStatus {
    /// Not started.
    Idle,
    /// The claim is out, its contention window open: the node may send nothing but network
    /// management yet.
    Claiming {
        /// The address claimed.
        address: u8,
    },
    /// The address is held: the node may send from it.
    Claimed {
        /// The address.
        address: u8,
    },
    /// Lost to a lower NAME with nowhere to go: Cannot Claim Address was sent, and the node
    /// stays off the bus (but for answering a request with Cannot Claim again).
    CannotClaim,
}

/// What a network-management frame did to the node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeEvent {
    /// Nothing changed.
    Unchanged,
    /// Another node claimed our address with a higher NAME: we defended it (re-announced).
    Defended {
        /// The other node's NAME.
        by: u64,
    },
    /// A lower NAME took our address: we claimed another one (its window starts now).
    Moved {
        /// The address lost.
        from: u8,
        /// The address claimed instead.
        to: u8,
        /// The NAME that took it.
        by: u64,
    },
    /// A lower NAME took our address and we cannot move: Cannot Claim was sent.
    CannotClaim {
        /// The address lost.
        from: u8,
        /// The NAME that took it.
        by: u64,
    },
    /// A Request for Address Claimed was answered.
    Answered,
}

/// A network-management frame's outcome: what to send, and what happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Handled {
    /// The frame to send now, if any.
    pub send: Option<RawFrame>,
    /// What happened.
    pub event: NodeEvent,
}

/// One node's claim.
#[derive(Debug, Clone)]
pub struct Node {
    claimer: AddressClaimer,
    window_ns: u64,
    claim_sent_ns: u64,
}

fn claim_frame(source: u8, name: Name) -> Option<RawFrame> {
    J1939Id::broadcast(CLAIM_PRIORITY, ADDRESS_CLAIMED, source).frame(8, name.to_bytes())
}

impl Node {
    /// The stack's node from the machine file's `[can.j1939]`.
    pub fn new(cfg: &J1939Config) -> Self {
        Self::with_name(
            crate::name::of(&cfg.name),
            cfg.preferred_address,
            cfg.address_claim_window_s,
        )
    }

    /// A node with `name` that will claim `preferred`, with a contention window of
    /// `window_s` (J1939-81: 0.25 s).
    pub fn with_name(name: Name, preferred: u8, window_s: f32) -> Self {
        let w = if window_s.is_finite() && window_s > 0.0 {
            window_s
        } else {
            0.25
        };
        Self {
            claimer: AddressClaimer::new(name, Address::new(preferred)),
            window_ns: (w * 1.0e9) as u64,
            claim_sent_ns: 0,
        }
    }

    /// The node's NAME.
    pub fn name(&self) -> u64 {
        self.claimer.name().as_u64()
    }

    /// Claims the preferred address at `now_ns`: the Address Claimed frame to send.
    pub fn start(&mut self, now_ns: u64) -> Option<RawFrame> {
        let c = self.claimer.claim();
        self.claim_sent_ns = now_ns;
        claim_frame(c.source.as_u8(), c.name)
    }

    /// Closes the contention window once it has passed.
    pub fn poll(&mut self, now_ns: u64) {
        if self.claimer.state() == ClaimState::Claiming
            && now_ns.saturating_sub(self.claim_sent_ns) >= self.window_ns
        {
            self.claimer.contention_window_elapsed();
        }
    }

    /// Where the node stands.
    pub fn status(&self) -> ClaimStatus {
        let address = self.claimer.address().as_u8();
        match self.claimer.state() {
            ClaimState::Idle => ClaimStatus::Idle,
            ClaimState::Claiming => ClaimStatus::Claiming { address },
            ClaimState::Claimed => ClaimStatus::Claimed { address },
            ClaimState::CannotClaim => ClaimStatus::CannotClaim,
        }
    }

    /// The address the node may send from now (None while claiming or after losing).
    pub fn address(&self) -> Option<u8> {
        match self.status() {
            ClaimStatus::Claimed { address } => Some(address),
            _ => None,
        }
    }

    /// A frame from the bus at `now_ns`: an Address Claimed or a Request for it is handled
    /// (`Some`); any other frame is not network management (`None`).
    pub fn on_frame(&mut self, f: &RawFrame, now_ns: u64) -> Option<Handled> {
        let id = J1939Id::of(f).ok()?;
        match id.pgn {
            ADDRESS_CLAIMED if f.len == 8 => {
                Some(self.on_claim(id.source, Name::from_bytes(&f.data), now_ns))
            }
            REQUEST if f.len >= 3 => {
                let asked = u32::from_le_bytes([f.data[0], f.data[1], f.data[2], 0]);
                let ours = self.claimer.address().as_u8();
                let to_us = id.destination == GLOBAL_ADDRESS || id.destination == ours;
                if asked != ADDRESS_CLAIMED || !to_us || self.claimer.state() == ClaimState::Idle {
                    return Some(Handled {
                        send: None,
                        event: NodeEvent::Unchanged,
                    });
                }
                let send = match self.claimer.on_request() {
                    ClaimAction::Announce(c) => claim_frame(c.source.as_u8(), c.name),
                    ClaimAction::Idle => None,
                };
                Some(Handled {
                    send,
                    event: NodeEvent::Answered,
                })
            }
            _ => None,
        }
    }

    fn on_claim(&mut self, source: u8, name: Name, now_ns: u64) -> Handled {
        let before = self.claimer.address().as_u8();
        let by = name.as_u64();
        let unchanged = Handled {
            send: None,
            event: NodeEvent::Unchanged,
        };
        if source == NULL_ADDRESS {
            return unchanged;
        }
        let ClaimAction::Announce(c) = self.claimer.on_address_claimed(Address::new(source), name)
        else {
            return unchanged;
        };
        let send = claim_frame(c.source.as_u8(), c.name);
        let event = if c.is_cannot_claim() {
            NodeEvent::CannotClaim { from: before, by }
        } else if c.source.as_u8() != before {
            self.claim_sent_ns = now_ns;
            NodeEvent::Moved {
                from: before,
                to: c.source.as_u8(),
                by,
            }
        } else {
            NodeEvent::Defended { by }
        };
        Handled { send, event }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn node(identity: u32, capable: bool) -> Node {
        let name = Name::new()
            .with_identity_number(identity)
            .with_manufacturer_code(2047)
            .with_industry_group(3)
            .with_arbitrary_address_capable(capable);
        Node::with_name(name, 0xA0, 0.25)
    }

    fn claim_from(source: u8, name: Name) -> RawFrame {
        claim_frame(source, name).expect("frame")
    }

    #[test]
    fn the_claim_holds_after_its_window() {
        let mut n = node(10, true);
        let f = n.start(0).expect("claim");
        // by hand: priority 6, PGN 0xEE00 to global, from 0xA0; the NAME little-endian
        assert_eq!(f.raw_id(), 0x18EE_FFA0);
        assert_eq!(u64::from_le_bytes(f.data), n.name());
        assert_eq!(n.status(), ClaimStatus::Claiming { address: 0xA0 });
        n.poll(249 * MS);
        assert_eq!(n.address(), None, "nothing may be sent in the window");
        n.poll(250 * MS);
        assert_eq!(n.address(), Some(0xA0));
    }

    #[test]
    fn a_lower_name_takes_the_address_and_a_higher_one_is_defended() {
        let mut n = node(10, true);
        n.start(0);
        n.poll(300 * MS);
        let higher = Name::from_u64(n.name() + 1);
        let h = n
            .on_frame(&claim_from(0xA0, higher), 400 * MS)
            .expect("handled");
        assert_eq!(
            h.event,
            NodeEvent::Defended {
                by: higher.as_u64()
            }
        );
        assert_eq!(h.send.map(|f| f.raw_id()), Some(0x18EE_FFA0));
        assert_eq!(n.address(), Some(0xA0));
        let lower = Name::from_u64(n.name() - 1);
        let h = n
            .on_frame(&claim_from(0xA0, lower), 500 * MS)
            .expect("handled");
        // the lowest free address of the self-configurable range (128-247)
        assert_eq!(
            h.event,
            NodeEvent::Moved {
                from: 0xA0,
                to: 128,
                by: lower.as_u64()
            }
        );
        assert_eq!(h.send.map(|f| f.raw_id()), Some(0x18EE_FF80));
        assert_eq!(n.address(), None, "a new window");
        n.poll(749 * MS);
        assert_eq!(n.address(), None);
        n.poll(750 * MS);
        assert_eq!(n.address(), Some(128));
        // a claim of another address does not concern us
        let h = n
            .on_frame(&claim_from(0x33, lower), 800 * MS)
            .expect("handled");
        assert_eq!(h.event, NodeEvent::Unchanged);
    }

    #[test]
    fn a_node_that_cannot_move_goes_silent_with_cannot_claim() {
        let mut n = node(10, false);
        n.start(0);
        n.poll(300 * MS);
        let lower = Name::from_u64(n.name() - 1);
        let h = n
            .on_frame(&claim_from(0xA0, lower), 400 * MS)
            .expect("handled");
        assert_eq!(
            h.event,
            NodeEvent::CannotClaim {
                from: 0xA0,
                by: lower.as_u64()
            }
        );
        // Cannot Claim Address: the same PGN from the null address
        assert_eq!(h.send.map(|f| f.raw_id()), Some(0x18EE_FFFE));
        assert_eq!(n.status(), ClaimStatus::CannotClaim);
        assert_eq!(n.address(), None);
        n.poll(10_000 * MS);
        assert_eq!(n.address(), None, "it never sends again");
    }

    #[test]
    fn a_request_for_address_claimed_is_answered() {
        let mut n = node(10, true);
        // PGN 59904 to global from 0x27, asking for 0x00EE00 (little-endian)
        let req = J1939Id::broadcast(6, REQUEST, 0x27)
            .frame(3, [0x00, 0xEE, 0x00, 0, 0, 0, 0, 0])
            .expect("request");
        assert_eq!(req.raw_id(), 0x18EA_FF27);
        let h = n.on_frame(&req, 0).expect("handled");
        assert_eq!(h.send, None, "not started: nothing to announce yet");
        n.start(0);
        let h = n.on_frame(&req, MS).expect("handled");
        assert_eq!(h.event, NodeEvent::Answered);
        assert_eq!(h.send.map(|f| f.raw_id()), Some(0x18EE_FFA0));
        // a request for another PGN, or to another node, is not ours to answer
        let other = J1939Id::broadcast(6, REQUEST, 0x27)
            .frame(3, [0xCA, 0xFE, 0x00, 0, 0, 0, 0, 0])
            .expect("request");
        assert_eq!(n.on_frame(&other, MS).and_then(|h| h.send), None);
        let elsewhere = J1939Id::to(6, REQUEST, 0x33, 0x27)
            .frame(3, [0x00, 0xEE, 0x00, 0, 0, 0, 0, 0])
            .expect("request");
        assert_eq!(n.on_frame(&elsewhere, MS).and_then(|h| h.send), None);
        // not network management
        let f = J1939Id::broadcast(6, 0xFF10, 0x27)
            .frame(8, [0; 8])
            .expect("f");
        assert_eq!(n.on_frame(&f, MS), None);
    }
}
