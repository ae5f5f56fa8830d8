//! ISO/TS 21815-2's three parameter groups between the collision-avoidance device (CxD: this
//! stack's safety core) and the machine, with this project's layouts (the standard leaves them
//! to the CxD maker and the OEM). Every frame is 8 bytes with the [`super::safety_header`] in
//! byte 0 (CRC-8) and a counter in byte 1.
//!
//! **CxD command** (CxD → machine ECU, Proprietary A by default, every safety cycle):
//!
//! | byte | signal |
//! |---|---|
//! | 0 | `Crc` |
//! | 1 | `Sequence`: 0-255, +1 per command; the ECU refuses a repeat, the reply echoes it |
//! | 2 | bits 0-2 `Intervention` ([`Intervention`] code); bits 3-5 `BrakeHold` (`msg::BrakeHold`); bits 6-7 `SafetyLevel` (0 safe, 1 warning, 2 emergency) |
//! | 3 | `SwingRateLimitCcw`: 0.01 rad/s/bit, 0-2.5 rad/s; 0xFF: no limit (to + swing, counter-clockwise seen from above) |
//! | 4 | `SwingRateLimitCw`: the same towards − swing (clockwise) |
//! | 5-6 | `StopDecel`: 0.001 rad/s²/bit, the deceleration of a stop; 0xFFFF: not a stop |
//! | 7 | motion prevented (2-bit states, 01: prevented): bits 0-1 `InhibitCcw` (swing towards +), bits 2-3 `InhibitCw` (towards −), bits 4-5 `InhibitRaise` (boom and arm motion that raises the linkage), bits 6-7 `InhibitLower` (that lowers it) |
//!
//! A stop brakes the swing and holds the boom, arm and bucket (the machine's hydraulics lock):
//! a virtual wall's height ceiling or depth floor is kept by a stop, then by `InhibitRaise` or
//! `InhibitLower`, as a swing hazard is by a stop, then by the swing's inhibits.
//!
//! **Machine reply** (machine ECU → CxD, Proprietary A by default, every ECU cycle):
//!
//! | byte | signal |
//! |---|---|
//! | 0 | `Crc` |
//! | 1 | `ReplyCounter`: 0-255, +1 per reply |
//! | 2 | `AcceptedSequence`: the sequence of the last command the ECU accepted |
//! | 3 | bits 0-1 `CommandStatus` ([`CommandStatus`]), bits 2-3 `OverrideSwitch`, bits 4-5 `LeverNeutral`, bits 6-7 `BrakeApplied` (2-bit states) |
//! | 4 | `MachineMode` ([`MachineMode`] code) |
//! | 5 | bits 0-1 `WatchdogTripped`, bits 2-3 `OperatorEstop`, bits 4-7 `Reserved` (1111) |
//! | 6-7 | `EcuTime`: ms, wrapping (for bus-latency measurements) |
//!
//! **CxD status** (CxD → all, Proprietary B by default, every 100 ms):
//!
//! | byte | signal |
//! |---|---|
//! | 0 | `Crc` |
//! | 1 | `StatusCounter`: 0-255 |
//! | 2 | bits 0-3 `Health` ([`Health`]), bits 4-7 `Intervention` |
//! | 3 | bits 0-1 `OverrideActive`, bits 2-3 `OverrideExpired`, bits 4-7 `LastEvent` ([`Event`] code) |
//! | 4 | `EventCounter`: 0-255, +1 per event (so that none is missed between two statuses) |
//! | 5-7 | `ActiveFaults`: the low 24 bits of `msg::fault` |

use super::id::J1939Id;
use super::safety_header;
use super::spn::{self, Unusable};
use super::J1939DecodeError;
use crate::can::RawFrame;

/// Every group of this module is 8 bytes.
pub const DLC: u8 = 8;
/// Priority of the command and the reply (3: above the J1939 default 6, as control is).
pub const CONTROL_PRIORITY: u8 = 3;
/// Priority of the status (6, J1939's default for information).
pub const STATUS_PRIORITY: u8 = 6;
/// Swing-rate limit resolution: bits per rad/s (0.01 rad/s per bit).
pub const RATE_LIMIT_BITS_PER_RAD_S: f32 = 100.0;
/// Largest swing-rate limit the command carries, rad/s (250 bits).
pub const RATE_LIMIT_MAX_RAD_S: f32 = 2.5;
/// Stop deceleration resolution: bits per rad/s² (0.001 rad/s² per bit).
pub const DECEL_BITS_PER_RAD_S2: f32 = 1000.0;

/// What the CxD asks of the machine (ISO 21815-1/-3's graded intervention).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Intervention {
    /// Nothing.
    #[default]
    None = 0,
    /// Warn the operator; motion unchanged.
    Warn = 1,
    /// Limit the swing rate per direction.
    Slow = 2,
    /// Stop the swing at the commanded deceleration.
    Stop = 3,
    /// Standing: prevent motion in the inhibited direction(s).
    PreventMotion = 4,
}

impl Intervention {
    /// From its code.
    pub fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Self::None,
            1 => Self::Warn,
            2 => Self::Slow,
            3 => Self::Stop,
            4 => Self::PreventMotion,
            _ => return None,
        })
    }
}

/// A swing-rate limit in one direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RateLimit {
    /// No limit that way.
    Unlimited,
    /// At most this rate, rad/s (0..=2.5; encoded in 0.01 rad/s steps, rounded down).
    AtMost(f32),
}

/// The CxD command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CxdCommand {
    /// 0-255, +1 per command.
    pub sequence: u8,
    /// The intervention.
    pub intervention: Intervention,
    /// Why the brake is held (`msg::BrakeHold` code, 0..=4).
    pub brake_hold: u8,
    /// The limit towards + swing (counter-clockwise).
    pub limit_ccw: RateLimit,
    /// The limit towards − swing (clockwise).
    pub limit_cw: RateLimit,
    /// The deceleration of a stop, rad/s² (None: not a stop).
    pub stop_decel_rad_s2: Option<f32>,
    /// Motion towards + swing prevented.
    pub inhibit_ccw: bool,
    /// Motion towards − swing prevented.
    pub inhibit_cw: bool,
    /// Boom and arm motion that raises the linkage prevented.
    pub inhibit_raise: bool,
    /// Boom and arm motion that lowers the linkage prevented.
    pub inhibit_lower: bool,
    /// The safety level (0 safe, 1 warning, 2 emergency).
    pub level: u8,
}

/// Where the command goes, and from where the replies come: the group and the two addresses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Link {
    /// The command's PGN (a PDU1 group).
    pub command_pgn: u32,
    /// The reply's PGN (a PDU1 group).
    pub reply_pgn: u32,
    /// The status's PGN (a PDU2 group).
    pub status_pgn: u32,
    /// The CxD's (this stack's) current address.
    pub cxd_address: u8,
    /// The machine ECU's address.
    pub ecu_address: u8,
}

fn rate_code(l: RateLimit) -> u8 {
    match l {
        RateLimit::Unlimited => spn::U8_NOT_AVAILABLE,
        RateLimit::AtMost(r) if r.is_finite() && r > 0.0 => {
            let bits = r * RATE_LIMIT_BITS_PER_RAD_S + 1e-3;
            if bits >= 250.0 {
                250
            } else {
                bits as u8
            }
        }
        // NaN or ≤ 0: no motion that way
        RateLimit::AtMost(_) => 0,
    }
}

fn rate_of(pgn: u32, signal: &'static str, raw: u8) -> Result<RateLimit, J1939DecodeError> {
    if raw == spn::U8_NOT_AVAILABLE {
        return Ok(RateLimit::Unlimited);
    }
    spn::byte(raw, 250)
        .map(|b| RateLimit::AtMost(f32::from(b) / RATE_LIMIT_BITS_PER_RAD_S))
        .map_err(|state| signal_error(pgn, signal, u32::from(raw), state))
}

pub(crate) fn signal_error(
    pgn: u32,
    signal: &'static str,
    raw: u32,
    state: Unusable,
) -> J1939DecodeError {
    J1939DecodeError::Signal {
        pgn,
        signal,
        raw,
        state,
    }
}

/// The frame's data after the identity, length and safety-header checks: from `source`, to
/// `destination` (None: a broadcast group).
pub(crate) fn checked(
    frame: &RawFrame,
    pgn: u32,
    source: u8,
    destination: Option<u8>,
) -> Result<[u8; 8], J1939DecodeError> {
    let id = J1939Id::of(frame)?;
    if id.pgn != pgn {
        return Err(J1939DecodeError::UnexpectedPgn {
            pgn: id.pgn,
            expected: pgn,
        });
    }
    if frame.len != DLC {
        return Err(J1939DecodeError::WrongLength {
            pgn,
            len: frame.len,
            expected: DLC,
        });
    }
    if id.source != source {
        return Err(J1939DecodeError::UnexpectedSource {
            pgn,
            sender: id.source,
            expected: source,
        });
    }
    if let Some(d) = destination.filter(|&d| d != id.destination) {
        return Err(J1939DecodeError::NotForUs {
            pgn,
            destination: id.destination,
            expected: d,
        });
    }
    safety_header::check(pgn, source, &frame.data)?;
    Ok(frame.data)
}

impl CxdCommand {
    /// The frame on `link`, from the CxD to the ECU (None: the link's PGN is not a PDU1
    /// group; the machine file refuses that at load).
    pub fn encode(&self, link: &Link) -> Option<RawFrame> {
        let mut d = [0u8; 8];
        d[1] = self.sequence;
        d[2] = (self.intervention as u8 & 0b111)
            | ((self.brake_hold & 0b111) << 3)
            | ((self.level & 0b11) << 6);
        d[3] = rate_code(self.limit_ccw);
        d[4] = rate_code(self.limit_cw);
        let decel = match self.stop_decel_rad_s2 {
            Some(a) if a.is_finite() && a > 0.0 => {
                let bits = a * DECEL_BITS_PER_RAD_S2 + 0.5;
                if bits >= f32::from(spn::U16_MAX_VALUE) {
                    spn::U16_MAX_VALUE
                } else {
                    bits as u16
                }
            }
            Some(_) => 0,
            None => spn::U16_NOT_AVAILABLE,
        };
        d[5..7].copy_from_slice(&decel.to_le_bytes());
        d[7] = spn::state_code(self.inhibit_ccw)
            | (spn::state_code(self.inhibit_cw) << 2)
            | (spn::state_code(self.inhibit_raise) << 4)
            | (spn::state_code(self.inhibit_lower) << 6);
        let data = safety_header::seal(link.command_pgn, link.cxd_address, d);
        J1939Id::to(
            CONTROL_PRIORITY,
            link.command_pgn,
            link.ecu_address,
            link.cxd_address,
        )
        .frame(DLC, data)
    }

    /// Decodes a command the ECU received on `link` (from the CxD's address, to the ECU's).
    pub fn decode(frame: &RawFrame, link: &Link) -> Result<Self, J1939DecodeError> {
        let pgn = link.command_pgn;
        let d = checked(frame, pgn, link.cxd_address, Some(link.ecu_address))?;
        let bad = |signal, raw: u8, state| signal_error(pgn, signal, u32::from(raw), state);
        let intervention = Intervention::from_code(d[2] & 0b111).ok_or_else(|| {
            bad(
                "Intervention",
                d[2] & 0b111,
                Unusable::OutOfRange { max: 4 },
            )
        })?;
        let brake_hold = (d[2] >> 3) & 0b111;
        if brake_hold > crate::can::MAX_BRAKE_HOLD {
            return Err(bad(
                "BrakeHold",
                brake_hold,
                Unusable::OutOfRange {
                    max: u32::from(crate::can::MAX_BRAKE_HOLD),
                },
            ));
        }
        let decel_raw = u16::from_le_bytes([d[5], d[6]]);
        let stop_decel_rad_s2 = if decel_raw == spn::U16_NOT_AVAILABLE {
            None
        } else {
            let v = spn::word(decel_raw, spn::U16_MAX_VALUE)
                .map_err(|s| signal_error(pgn, "StopDecel", u32::from(decel_raw), s))?;
            Some(f32::from(v) / DECEL_BITS_PER_RAD_S2)
        };
        let inhibit_ccw = spn::state(d[7]).map_err(|s| bad("InhibitCcw", d[7] & 3, s))?;
        let inhibit_cw = spn::state(d[7] >> 2).map_err(|s| bad("InhibitCw", (d[7] >> 2) & 3, s))?;
        let inhibit_raise =
            spn::state(d[7] >> 4).map_err(|s| bad("InhibitRaise", (d[7] >> 4) & 3, s))?;
        let inhibit_lower =
            spn::state(d[7] >> 6).map_err(|s| bad("InhibitLower", (d[7] >> 6) & 3, s))?;
        let level = d[2] >> 6;
        if level > crate::can::MAX_LEVEL {
            return Err(bad(
                "SafetyLevel",
                level,
                Unusable::OutOfRange {
                    max: u32::from(crate::can::MAX_LEVEL),
                },
            ));
        }
        let cmd = Self {
            sequence: d[1],
            intervention,
            brake_hold,
            limit_ccw: rate_of(pgn, "SwingRateLimitCcw", d[3])?,
            limit_cw: rate_of(pgn, "SwingRateLimitCw", d[4])?,
            stop_decel_rad_s2,
            inhibit_ccw,
            inhibit_cw,
            inhibit_raise,
            inhibit_lower,
            level,
        };
        cmd.consistent(pgn)
    }

    /// The values a command needs: a stop has its deceleration, a slow-down a limit.
    fn consistent(self, pgn: u32) -> Result<Self, J1939DecodeError> {
        let missing = |signal| signal_error(pgn, signal, 0xFFFF, Unusable::NotAvailable);
        match self.intervention {
            Intervention::Stop if self.stop_decel_rad_s2.is_none() => Err(missing("StopDecel")),
            Intervention::Slow
                if self.limit_ccw == RateLimit::Unlimited
                    && self.limit_cw == RateLimit::Unlimited =>
            {
                Err(missing("SwingRateLimitCcw"))
            }
            _ => Ok(self),
        }
    }
}

/// The ECU's verdict on the last command (2 bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum CommandStatus {
    /// Accepted; nothing to execute (none or warn).
    Accepted = 0,
    /// Accepted and being executed (a limit, a stop, an inhibit).
    Executing = 1,
    /// Refused (its check failed): the ECU is in its safe state.
    Refused = 2,
    /// No command received yet, or the watchdog has tripped.
    NoCommand = 3,
}

/// The machine's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MachineMode {
    /// The operator drives; the CxD supervises.
    Operator = 0,
    /// The keyed override is on: the CxD's stops are a creep-speed limit.
    Override = 1,
    /// The CxD is absent (no valid command within the timeout, or it cannot claim an address):
    /// the machine is in its configured safe state.
    SafeState = 2,
}

impl MachineMode {
    /// From its code.
    pub fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Self::Operator,
            1 => Self::Override,
            2 => Self::SafeState,
            _ => return None,
        })
    }
}

/// The machine's reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MachineReply {
    /// 0-255, +1 per reply.
    pub counter: u8,
    /// The sequence of the last command accepted.
    pub accepted_sequence: u8,
    /// The ECU's verdict.
    pub status: CommandStatus,
    /// The keyed override switch is on.
    pub override_switch: bool,
    /// The operator's swing lever is at neutral.
    pub lever_neutral: bool,
    /// The swing brake is applied.
    pub brake_applied: bool,
    /// The machine's mode.
    pub mode: MachineMode,
    /// The ECU's CxD watchdog has tripped.
    pub watchdog_tripped: bool,
    /// The operator's emergency stop is pressed.
    pub operator_estop: bool,
    /// ECU time, ms, wrapping.
    pub ecu_time_ms: u16,
}

impl MachineReply {
    /// The frame on `link`, from the ECU to the CxD.
    pub fn encode(&self, link: &Link) -> Option<RawFrame> {
        let mut d = [0u8; 8];
        d[1] = self.counter;
        d[2] = self.accepted_sequence;
        d[3] = (self.status as u8)
            | (spn::state_code(self.override_switch) << 2)
            | (spn::state_code(self.lever_neutral) << 4)
            | (spn::state_code(self.brake_applied) << 6);
        d[4] = self.mode as u8;
        d[5] = spn::state_code(self.watchdog_tripped)
            | (spn::state_code(self.operator_estop) << 2)
            | 0xF0;
        d[6..8].copy_from_slice(&self.ecu_time_ms.to_le_bytes());
        let data = safety_header::seal(link.reply_pgn, link.ecu_address, d);
        J1939Id::to(
            CONTROL_PRIORITY,
            link.reply_pgn,
            link.cxd_address,
            link.ecu_address,
        )
        .frame(DLC, data)
    }

    /// Decodes a reply the CxD received on `link`. A state in error or not available (the
    /// override switch, the lever's neutral) is refused: the safety core needs each.
    pub fn decode(frame: &RawFrame, link: &Link) -> Result<Self, J1939DecodeError> {
        let pgn = link.reply_pgn;
        let d = checked(frame, pgn, link.ecu_address, Some(link.cxd_address))?;
        let state = |signal, raw: u8| {
            spn::state(raw).map_err(|s| signal_error(pgn, signal, u32::from(raw & 3), s))
        };
        let status = match d[3] & 0b11 {
            0 => CommandStatus::Accepted,
            1 => CommandStatus::Executing,
            2 => CommandStatus::Refused,
            _ => CommandStatus::NoCommand,
        };
        let mode = MachineMode::from_code(d[4]).ok_or_else(|| {
            signal_error(
                pgn,
                "MachineMode",
                u32::from(d[4]),
                match d[4] {
                    spn::U8_ERROR => Unusable::Error,
                    spn::U8_NOT_AVAILABLE => Unusable::NotAvailable,
                    _ => Unusable::OutOfRange { max: 2 },
                },
            )
        })?;
        Ok(Self {
            counter: d[1],
            accepted_sequence: d[2],
            status,
            override_switch: state("OverrideSwitch", d[3] >> 2)?,
            lever_neutral: state("LeverNeutral", d[3] >> 4)?,
            brake_applied: state("BrakeApplied", d[3] >> 6)?,
            mode,
            watchdog_tripped: state("WatchdogTripped", d[5])?,
            operator_estop: state("OperatorEstop", d[5] >> 2)?,
            ecu_time_ms: u16::from_le_bytes([d[6], d[7]]),
        })
    }
}

/// The CxD's health (the status's 4-bit code).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Health {
    /// Starting: the inputs are not yet settled (the machine is held).
    Starting = 0,
    /// Running, no fault.
    Running = 1,
    /// Running, braking on a fault.
    Degraded = 2,
    /// Stopping.
    Stopping = 3,
}

/// An event the status reports (4-bit code; each also counted in `EventCounter`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Event {
    /// None yet.
    None = 0,
    /// The keyed override began.
    OverrideStart = 1,
    /// The keyed override ended (key off, or its time ran out).
    OverrideEnd = 2,
    /// A virtual wall was approached (warn or slow).
    ZoneIncursion = 3,
    /// The swing was stopped (a hazard or a wall).
    Stop = 4,
    /// A lever pushed towards a hazard was refused before the swing started.
    IntentRefused = 5,
    /// The address was lost to a node with a lower NAME and another one claimed.
    AddressChanged = 6,
}

impl Event {
    /// From its code.
    pub fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Self::None,
            1 => Self::OverrideStart,
            2 => Self::OverrideEnd,
            3 => Self::ZoneIncursion,
            4 => Self::Stop,
            5 => Self::IntentRefused,
            6 => Self::AddressChanged,
            _ => return None,
        })
    }
}

/// The CxD status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CxdStatus {
    /// 0-255, +1 per status.
    pub counter: u8,
    /// Health.
    pub health: Health,
    /// The intervention in force.
    pub intervention: Intervention,
    /// The override is active.
    pub override_active: bool,
    /// The override has run out and needs a new key-on.
    pub override_expired: bool,
    /// The last event.
    pub last_event: Event,
    /// Events so far, wrapping.
    pub event_counter: u8,
    /// The low 24 bits of `msg::fault`.
    pub active_faults: u32,
}

impl CxdStatus {
    /// The frame, broadcast from the CxD's address.
    pub fn encode(&self, link: &Link) -> Option<RawFrame> {
        let mut d = [0u8; 8];
        d[1] = self.counter;
        d[2] = (self.health as u8) | ((self.intervention as u8) << 4);
        d[3] = spn::state_code(self.override_active)
            | (spn::state_code(self.override_expired) << 2)
            | ((self.last_event as u8) << 4);
        d[4] = self.event_counter;
        let f = self.active_faults.to_le_bytes();
        d[5..8].copy_from_slice(&f[..3]);
        let data = safety_header::seal(link.status_pgn, link.cxd_address, d);
        J1939Id::broadcast(STATUS_PRIORITY, link.status_pgn, link.cxd_address).frame(DLC, data)
    }

    /// Decodes a status from the CxD's address.
    pub fn decode(frame: &RawFrame, link: &Link) -> Result<Self, J1939DecodeError> {
        let pgn = link.status_pgn;
        let d = checked(frame, pgn, link.cxd_address, None)?;
        let range = |signal, raw: u8, max| {
            signal_error(pgn, signal, u32::from(raw), Unusable::OutOfRange { max })
        };
        let health = match d[2] & 0x0F {
            0 => Health::Starting,
            1 => Health::Running,
            2 => Health::Degraded,
            3 => Health::Stopping,
            h => return Err(range("Health", h, 3)),
        };
        let intervention = Intervention::from_code(d[2] >> 4)
            .ok_or_else(|| range("Intervention", d[2] >> 4, 4))?;
        let state = |signal, raw: u8| {
            spn::state(raw).map_err(|s| signal_error(pgn, signal, u32::from(raw & 3), s))
        };
        Ok(Self {
            counter: d[1],
            health,
            intervention,
            override_active: state("OverrideActive", d[3])?,
            override_expired: state("OverrideExpired", d[3] >> 2)?,
            last_event: Event::from_code(d[3] >> 4)
                .ok_or_else(|| range("LastEvent", d[3] >> 4, 6))?,
            event_counter: d[4],
            active_faults: u32::from_le_bytes([d[5], d[6], d[7], 0]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LINK: Link = Link {
        command_pgn: super::super::id::PROPRIETARY_A,
        reply_pgn: super::super::id::PROPRIETARY_A,
        status_pgn: 0xFF10,
        cxd_address: 0xA0,
        ecu_address: 0x27,
    };

    fn slow() -> CxdCommand {
        CxdCommand {
            sequence: 200,
            intervention: Intervention::Slow,
            brake_hold: 0,
            limit_ccw: RateLimit::AtMost(0.25),
            limit_cw: RateLimit::Unlimited,
            stop_decel_rad_s2: None,
            inhibit_ccw: false,
            inhibit_cw: false,
            inhibit_raise: false,
            inhibit_lower: false,
            level: 1,
        }
    }

    #[test]
    fn a_command_round_trips_and_its_bytes_are_the_documented_ones() {
        let f = slow().encode(&LINK).expect("frame");
        assert_eq!(f.raw_id(), 0x0CEF_27A0);
        // by hand: seq 200; intervention 2 | hold 0 << 3 | level 1 << 6 = 0x42; 25 (0.25 rad/s),
        // 0xFF (no limit), decel not available; no inhibit
        assert_eq!(f.data[1..], [200, 0x42, 25, 0xFF, 0xFF, 0xFF, 0x00]);
        assert_eq!(CxdCommand::decode(&f, &LINK), Ok(slow()));
        let stop = CxdCommand {
            intervention: Intervention::Stop,
            stop_decel_rad_s2: Some(1.5),
            brake_hold: 3,
            level: 2,
            inhibit_ccw: true,
            inhibit_raise: true,
            ..slow()
        };
        let f = stop.encode(&LINK).expect("frame");
        assert_eq!(f.data[5..7], 1500u16.to_le_bytes());
        // intervention 3 | hold 3 << 3 | level 2 << 6; inhibit ccw 01, raise 01 << 4
        assert_eq!(f.data[2], 0b1001_1011);
        assert_eq!(f.data[7], 0b0001_0001);
        let back = CxdCommand::decode(&f, &LINK).expect("decode");
        assert_eq!(back.stop_decel_rad_s2, Some(1.5));
        assert_eq!(back, stop);
    }

    #[test]
    fn a_command_that_lacks_what_its_intervention_needs_is_refused() {
        let no_decel = CxdCommand {
            intervention: Intervention::Stop,
            ..slow()
        };
        let f = no_decel.encode(&LINK).expect("frame");
        assert!(matches!(
            CxdCommand::decode(&f, &LINK),
            Err(J1939DecodeError::Signal {
                signal: "StopDecel",
                state: Unusable::NotAvailable,
                ..
            })
        ));
        let no_limit = CxdCommand {
            limit_ccw: RateLimit::Unlimited,
            ..slow()
        };
        let f = no_limit.encode(&LINK).expect("frame");
        assert!(CxdCommand::decode(&f, &LINK).is_err());
        // an inhibit state in error
        let mut f = slow().encode(&LINK).expect("frame");
        f.data[7] = (f.data[7] & !0b11) | spn::STATE_ERROR;
        f.data[0] = safety_header::crc(LINK.command_pgn, LINK.cxd_address, &f.data);
        assert!(matches!(
            CxdCommand::decode(&f, &LINK),
            Err(J1939DecodeError::Signal {
                signal: "InhibitCcw",
                state: Unusable::Error,
                ..
            })
        ));
    }

    #[test]
    fn frames_from_the_wrong_node_length_or_group_are_refused() {
        let f = slow().encode(&LINK).expect("frame");
        let other_source = Link {
            cxd_address: 0xA1,
            ..LINK
        };
        assert!(matches!(
            CxdCommand::decode(&f, &other_source),
            Err(J1939DecodeError::UnexpectedSource { sender: 0xA0, .. })
        ));
        let other_ecu = Link {
            ecu_address: 0x28,
            ..LINK
        };
        assert!(matches!(
            CxdCommand::decode(&f, &other_ecu),
            Err(J1939DecodeError::NotForUs {
                destination: 0x27,
                ..
            })
        ));
        let mut short = f;
        short.len = 7;
        assert!(matches!(
            CxdCommand::decode(&short, &LINK),
            Err(J1939DecodeError::WrongLength { len: 7, .. })
        ));
        let mut bad = f;
        bad.data[3] ^= 1;
        assert!(matches!(
            CxdCommand::decode(&bad, &LINK),
            Err(J1939DecodeError::Crc { .. })
        ));
        let status = CxdStatus {
            counter: 1,
            health: Health::Running,
            intervention: Intervention::None,
            override_active: false,
            override_expired: false,
            last_event: Event::None,
            event_counter: 0,
            active_faults: 0,
        }
        .encode(&LINK)
        .expect("status");
        assert!(matches!(
            CxdCommand::decode(&status, &LINK),
            Err(J1939DecodeError::UnexpectedPgn { pgn: 0xFF10, .. })
        ));
    }

    #[test]
    fn reply_and_status_round_trip() {
        let r = MachineReply {
            counter: 9,
            accepted_sequence: 200,
            status: CommandStatus::Executing,
            override_switch: true,
            lever_neutral: false,
            brake_applied: true,
            mode: MachineMode::Override,
            watchdog_tripped: false,
            operator_estop: false,
            ecu_time_ms: 65_000,
        };
        let f = r.encode(&LINK).expect("reply");
        assert_eq!(f.raw_id(), 0x0CEF_A027);
        assert_eq!(f.data[3], 0b0100_0101);
        assert_eq!(MachineReply::decode(&f, &LINK), Ok(r));
        // the lever's neutral not available: refused
        let mut na = f;
        na.data[3] |= 0b0011_0000;
        na.data[0] = safety_header::crc(LINK.reply_pgn, LINK.ecu_address, &na.data);
        assert!(matches!(
            MachineReply::decode(&na, &LINK),
            Err(J1939DecodeError::Signal {
                signal: "LeverNeutral",
                state: Unusable::NotAvailable,
                ..
            })
        ));
        let s = CxdStatus {
            counter: 77,
            health: Health::Degraded,
            intervention: Intervention::PreventMotion,
            override_active: true,
            override_expired: false,
            last_event: Event::OverrideStart,
            event_counter: 3,
            active_faults: 0x12_3456,
        };
        let f = s.encode(&LINK).expect("status");
        assert_eq!(f.raw_id(), 0x18FF_10A0);
        assert_eq!(CxdStatus::decode(&f, &LINK), Ok(s));
    }
}
