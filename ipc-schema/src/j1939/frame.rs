//! Any frame of the J1939 profile, decoded as a bus monitor reads it: the recorder's decoded
//! channels, the bus-log checks and the fuzz target. A monitor does not know which address the
//! CxD holds (it may move in contention), so the command's and the reply's CxD address are
//! taken from the frame itself (the command is whatever goes to the ECU, the reply whatever
//! comes from it); the CRC, the length and every value are checked as the nodes check them.
//! The nodes themselves use the strict decoders ([`super::cxd`], [`super::machine`],
//! [`super::joystick`]), which also refuse a frame from an unexpected address.

use super::cxd::{CxdCommand, CxdStatus, Link, MachineReply};
use super::id::{J1939Id, ADDRESS_CLAIMED, REQUEST};
use super::joystick::SwingLever;
use super::machine::{MachineFrame, MachinePgns};
use super::J1939DecodeError;
use crate::can::RawFrame;

/// The profile's parameter groups and the ECU's address (from the machine file).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Groups {
    /// The CxD command, reply and status, with the CxD's (preferred) address.
    pub link: Link,
    /// The machine state's groups.
    pub machine: MachinePgns,
    /// The operator's lever (BJM1 by default).
    pub lever_pgn: u32,
}

impl Groups {
    /// From the machine file's `[can.j1939]`.
    pub fn from_config(c: &machine_model::bus::J1939Config) -> Self {
        let [strokes, head_pressure, rod_pressure, swing] = c.machine_state_pgns;
        Self {
            link: Link {
                command_pgn: c.command_pgn,
                reply_pgn: c.reply_pgn,
                status_pgn: c.status_pgn,
                cxd_address: c.preferred_address,
                ecu_address: c.ecu_address,
            },
            machine: MachinePgns {
                strokes,
                head_pressure,
                rod_pressure,
                swing,
                ecu_address: c.ecu_address,
            },
            lever_pgn: c.lever_pgn,
        }
    }
}

/// A decoded frame of the profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum J1939Frame {
    /// Address Claimed (from the null address: Cannot Claim Address).
    AddressClaimed {
        /// The claimed address (0xFE: cannot claim).
        source: u8,
        /// The claimant's NAME.
        name: u64,
    },
    /// A Request.
    Request {
        /// The requester.
        source: u8,
        /// To whom (0xFF: everyone).
        destination: u8,
        /// The PGN requested.
        requested_pgn: u32,
    },
    /// ISO/TS 21815-2's CxD command, from `source`.
    Command {
        /// The CxD's address.
        source: u8,
        /// The command.
        command: CxdCommand,
    },
    /// The machine's reply, to `destination`.
    Reply {
        /// The CxD's address it answers.
        destination: u8,
        /// The reply.
        reply: MachineReply,
    },
    /// The CxD status, from `source`.
    Status {
        /// The CxD's address.
        source: u8,
        /// The status.
        status: CxdStatus,
    },
    /// A machine-state group.
    Machine(MachineFrame),
    /// The operator's lever.
    Lever(SwingLever),
}

impl J1939Frame {
    /// Decodes `f` per `g`; a PGN of none of the groups is `UnknownPgn`.
    pub fn decode(f: &RawFrame, g: &Groups) -> Result<Self, J1939DecodeError> {
        let id = J1939Id::of(f)?;
        let ecu = g.link.ecu_address;
        let wrong_len = |expected| J1939DecodeError::WrongLength {
            pgn: id.pgn,
            len: f.len,
            expected,
        };
        match id.pgn {
            ADDRESS_CLAIMED => {
                if f.len != 8 {
                    return Err(wrong_len(8));
                }
                Ok(Self::AddressClaimed {
                    source: id.source,
                    name: u64::from_le_bytes(f.data),
                })
            }
            REQUEST => {
                if f.len < 3 {
                    return Err(wrong_len(3));
                }
                Ok(Self::Request {
                    source: id.source,
                    destination: id.destination,
                    requested_pgn: u32::from_le_bytes([f.data[0], f.data[1], f.data[2], 0]),
                })
            }
            p if p == g.link.reply_pgn && id.source == ecu => {
                let link = Link {
                    cxd_address: id.destination,
                    ..g.link
                };
                MachineReply::decode(f, &link).map(|reply| Self::Reply {
                    destination: id.destination,
                    reply,
                })
            }
            p if p == g.link.command_pgn && id.destination == ecu => {
                let link = Link {
                    cxd_address: id.source,
                    ..g.link
                };
                CxdCommand::decode(f, &link).map(|command| Self::Command {
                    source: id.source,
                    command,
                })
            }
            p if p == g.link.status_pgn => {
                let link = Link {
                    cxd_address: id.source,
                    ..g.link
                };
                CxdStatus::decode(f, &link).map(|status| Self::Status {
                    source: id.source,
                    status,
                })
            }
            p if p == g.lever_pgn => SwingLever::decode(f, p, ecu).map(Self::Lever),
            p => match MachineFrame::decode(f, &g.machine)? {
                Some(m) => Ok(Self::Machine(m)),
                None => Err(J1939DecodeError::UnknownPgn {
                    pgn: p,
                    sender: id.source,
                }),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_group_is_told_apart() {
        let c = machine_model::bus::J1939Config::default();
        let g = Groups::from_config(&c);
        let claim = J1939Id::broadcast(6, ADDRESS_CLAIMED, 0x80)
            .frame(8, 42u64.to_le_bytes())
            .expect("claim");
        assert_eq!(
            J1939Frame::decode(&claim, &g),
            Ok(J1939Frame::AddressClaimed {
                source: 0x80,
                name: 42
            })
        );
        let unknown = J1939Id::broadcast(6, 0xFF99, 0x27)
            .frame(8, [0; 8])
            .expect("f");
        assert_eq!(
            J1939Frame::decode(&unknown, &g),
            Err(J1939DecodeError::UnknownPgn {
                pgn: 0xFF99,
                sender: 0x27
            })
        );
        // a command from a CxD that moved to 0x80 is still a command to the ECU
        let link = Link {
            cxd_address: 0x80,
            ..g.link
        };
        let cmd = CxdCommand {
            sequence: 1,
            intervention: super::super::cxd::Intervention::None,
            brake_hold: 0,
            limit_ccw: super::super::cxd::RateLimit::Unlimited,
            limit_cw: super::super::cxd::RateLimit::Unlimited,
            stop_decel_rad_s2: None,
            inhibit_ccw: false,
            inhibit_cw: false,
            inhibit_raise: false,
            inhibit_lower: false,
            level: 0,
        };
        let f = cmd.encode(&link).expect("command");
        assert_eq!(
            J1939Frame::decode(&f, &g),
            Ok(J1939Frame::Command {
                source: 0x80,
                command: cmd
            })
        );
    }
}
