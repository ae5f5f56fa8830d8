//! The J1939 profile's frames as `can/excavator-j1939.dbc` names them: per message its signals'
//! start bit, length and factor (all little-endian, unsigned), read off a frame's bytes. The
//! recorder writes these as its decoded CAN channels; the cantools test has the DBC itself
//! decode the same bytes, and encode these values back to the same bytes, so this table, the
//! DBC and the codecs of [`super::cxd`], [`super::machine`] and [`super::joystick`] agree bit
//! for bit. The `Crc` signal (byte 0 of the safety-header groups) is left out, as on the native
//! profile.

use super::frame::{Groups, J1939Frame};
use super::J1939DecodeError;
use crate::can::{DbcSignals, RawFrame, DBC_MAX_SIGNALS};

/// One signal of a message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalDef {
    /// The DBC's name.
    pub name: &'static str,
    /// Start bit (little-endian numbering: bit k of the 64-bit little-endian data).
    pub start: u8,
    /// Length, bits.
    pub len: u8,
    /// Physical value per count.
    pub factor: f64,
}

const fn s(name: &'static str, start: u8, len: u8, factor: f64) -> SignalDef {
    SignalDef {
        name,
        start,
        len,
        factor,
    }
}

/// `AddressClaimed` (PGN 60928): the NAME's fields (J1939-81).
pub const ADDRESS_CLAIMED: &[SignalDef] = &[
    s("IdentityNumber", 0, 21, 1.0),
    s("ManufacturerCode", 21, 11, 1.0),
    s("EcuInstance", 32, 3, 1.0),
    s("FunctionInstance", 35, 5, 1.0),
    s("Function", 40, 8, 1.0),
    s("VehicleSystem", 49, 7, 1.0),
    s("VehicleSystemInstance", 56, 4, 1.0),
    s("IndustryGroup", 60, 3, 1.0),
    s("ArbitraryAddressCapable", 63, 1, 1.0),
];
/// `Request` (PGN 59904).
pub const REQUEST: &[SignalDef] = &[s("RequestedPgn", 0, 24, 1.0)];
/// `CxdCommand`.
pub const COMMAND: &[SignalDef] = &[
    s("Sequence", 8, 8, 1.0),
    s("Intervention", 16, 3, 1.0),
    s("BrakeHold", 19, 3, 1.0),
    s("SafetyLevel", 22, 2, 1.0),
    s("SwingRateLimitCcw", 24, 8, 0.01),
    s("SwingRateLimitCw", 32, 8, 0.01),
    s("StopDecel", 40, 16, 0.001),
    s("InhibitCcw", 56, 2, 1.0),
    s("InhibitCw", 58, 2, 1.0),
    s("InhibitRaise", 60, 2, 1.0),
    s("InhibitLower", 62, 2, 1.0),
];
/// `MachineReply`.
pub const REPLY: &[SignalDef] = &[
    s("ReplyCounter", 8, 8, 1.0),
    s("AcceptedSequence", 16, 8, 1.0),
    s("CommandStatus", 24, 2, 1.0),
    s("OverrideSwitch", 26, 2, 1.0),
    s("LeverNeutral", 28, 2, 1.0),
    s("BrakeApplied", 30, 2, 1.0),
    s("MachineMode", 32, 8, 1.0),
    s("WatchdogTripped", 40, 2, 1.0),
    s("OperatorEstop", 42, 2, 1.0),
    s("Reserved", 44, 4, 1.0),
    s("EcuTime", 48, 16, 1.0),
];
/// `CxdStatus`.
pub const STATUS: &[SignalDef] = &[
    s("StatusCounter", 8, 8, 1.0),
    s("Health", 16, 4, 1.0),
    s("Intervention", 20, 4, 1.0),
    s("OverrideActive", 24, 2, 1.0),
    s("OverrideExpired", 26, 2, 1.0),
    s("LastEvent", 28, 4, 1.0),
    s("EventCounter", 32, 8, 1.0),
    s("ActiveFaults", 40, 24, 1.0),
];
/// `MachineStrokes` (m).
pub const STROKES: &[SignalDef] = &[
    s("AliveCounter", 8, 4, 1.0),
    s("Reserved", 12, 4, 1.0),
    s("BoomStroke", 16, 16, 0.0001),
    s("ArmStroke", 32, 16, 0.0001),
    s("BucketStroke", 48, 16, 0.0001),
];
/// `MachinePressureHead` (bar).
pub const HEAD_PRESSURE: &[SignalDef] = &[
    s("AliveCounter", 8, 4, 1.0),
    s("Reserved", 12, 4, 1.0),
    s("BoomHeadPressure", 16, 16, 0.01),
    s("ArmHeadPressure", 32, 16, 0.01),
    s("BucketHeadPressure", 48, 16, 0.01),
];
/// `MachinePressureRod` (bar).
pub const ROD_PRESSURE: &[SignalDef] = &[
    s("AliveCounter", 8, 4, 1.0),
    s("Reserved", 12, 4, 1.0),
    s("BoomRodPressure", 16, 16, 0.01),
    s("ArmRodPressure", 32, 16, 0.01),
    s("BucketRodPressure", 48, 16, 0.01),
];
/// `MachineSwing` (rad).
pub const SWING: &[SignalDef] = &[
    s("AliveCounter", 8, 4, 1.0),
    s("Reserved", 12, 4, 1.0),
    s("SwingAngle", 16, 16, 0.0001),
    s("BrakeApplied", 32, 2, 1.0),
    s("WatchdogTripped", 34, 2, 1.0),
    s("OperatorEstop", 36, 2, 1.0),
    s("Reserved2", 38, 10, 1.0),
    s("EcuTime", 48, 16, 1.0),
];
/// `BJM1` (the X axis of joystick 1; the rest "not available").
pub const BJM1: &[SignalDef] = &[
    s("Joystick1XAxisNeutral", 0, 2, 1.0),
    s("Joystick1XAxisLeftNegative", 2, 2, 1.0),
    s("Joystick1XAxisRightPositive", 4, 2, 1.0),
    s("Joystick1XAxisPosition", 6, 10, 0.1),
    s("NotRead", 16, 48, 1.0),
];

/// Whether the message's first byte is the safety header's CRC.
pub fn has_crc(message: &str) -> bool {
    !matches!(message, "AddressClaimed" | "Request" | "BJM1")
}

/// The DBC message of a decoded frame.
pub fn message_of(f: &J1939Frame) -> (&'static str, &'static [SignalDef]) {
    use super::machine::MachineFrame as M;
    match f {
        J1939Frame::AddressClaimed { .. } => ("AddressClaimed", ADDRESS_CLAIMED),
        J1939Frame::Request { .. } => ("Request", REQUEST),
        J1939Frame::Command { .. } => ("CxdCommand", COMMAND),
        J1939Frame::Reply { .. } => ("MachineReply", REPLY),
        J1939Frame::Status { .. } => ("CxdStatus", STATUS),
        J1939Frame::Machine(M::Strokes { .. }) => ("MachineStrokes", STROKES),
        J1939Frame::Machine(M::HeadPressure { .. }) => ("MachinePressureHead", HEAD_PRESSURE),
        J1939Frame::Machine(M::RodPressure { .. }) => ("MachinePressureRod", ROD_PRESSURE),
        J1939Frame::Machine(M::Swing { .. }) => ("MachineSwing", SWING),
        J1939Frame::Lever(_) => ("BJM1", BJM1),
    }
}

/// The raw value of `d` in `frame`'s data.
pub fn raw_value(data: &[u8; 8], d: &SignalDef) -> u64 {
    let bits = u64::from_le_bytes(*data);
    let mask = if d.len >= 64 {
        u64::MAX
    } else {
        (1u64 << d.len) - 1
    };
    (bits >> d.start) & mask
}

/// The frame's DBC message and its signals' physical values, after the frame decoded (CRC,
/// length, values) per `g`.
pub fn dbc_signals(frame: &RawFrame, g: &Groups) -> Result<DbcSignals, J1939DecodeError> {
    let decoded = J1939Frame::decode(frame, g)?;
    let (message, defs) = message_of(&decoded);
    let mut list = [("", 0.0f64); DBC_MAX_SIGNALS];
    for (slot, d) in list.iter_mut().zip(defs) {
        *slot = (d.name, raw_value(&frame.data, d) as f64 * d.factor);
    }
    let n = defs.len().min(DBC_MAX_SIGNALS);
    Ok(DbcSignals::new(message, list.get(..n).unwrap_or(&[])))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every message's signals tile its bytes (after the CRC byte where it has one) without
    /// overlap, so that each bit of a frame is a signal's.
    #[test]
    fn signals_tile_their_frames() {
        for (name, defs, bytes) in [
            ("AddressClaimed", ADDRESS_CLAIMED, 8),
            ("Request", REQUEST, 3),
            ("CxdCommand", COMMAND, 8),
            ("MachineReply", REPLY, 8),
            ("CxdStatus", STATUS, 8),
            ("MachineStrokes", STROKES, 8),
            ("MachinePressureHead", HEAD_PRESSURE, 8),
            ("MachinePressureRod", ROD_PRESSURE, 8),
            ("MachineSwing", SWING, 8),
            ("BJM1", BJM1, 8),
        ] {
            let mut used = 0u64;
            if has_crc(name) {
                used |= 0xFF;
            }
            if name == "AddressClaimed" {
                used |= 1 << 48; // the NAME's reserved bit
            }
            for d in defs {
                let m = ((1u128 << d.len) - 1) << d.start;
                let m = m as u64;
                assert_eq!(used & m, 0, "{name}.{} overlaps", d.name);
                used |= m;
            }
            let all = if bytes == 8 {
                u64::MAX
            } else {
                (1u64 << (8 * bytes)) - 1
            };
            assert_eq!(used, all, "{name}: bits without a signal");
            assert!(defs.len() <= DBC_MAX_SIGNALS);
        }
    }
}
