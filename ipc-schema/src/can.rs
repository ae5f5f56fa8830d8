//! CAN frames of the machine bus (classic CAN, 11-bit ids, 8 data bytes, little-endian
//! signals), their codec and their end-to-end protection. `can/excavator.dbc` describes the
//! same frames for CAN tools; a test decodes and encodes them with the independent Python
//! `cantools` and compares bit for bit.
//!
//! Every frame follows one layout, after AUTOSAR E2E profile 11 (nibble counter, CRC-8
//! SAE J1850 over the data id and the payload):
//!
//! | byte | content |
//! |---|---|
//! | 0 | CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF) over `id_lo, id_hi, data[1..8]` |
//! | 1 | bits 0-3: alive counter (0..15, +1 per frame, wraps); bits 4-7: frame-specific |
//! | 2-7 | signals |
//!
//! The CAN id is the E2E data id, so a frame copied onto another id fails its CRC.

use crc::{Crc, CRC_8_SAE_J1850};

static CRC8: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);

/// Data length of every frame of this bus.
pub const DLC: usize = 8;

/// 11-bit identifiers of the native profile (as [`RawFrame::id`] holds them: no
/// [`EXTENDED`] flag). Lower id wins arbitration: the brake command has the highest priority.
pub mod id {
    /// Brake command, safety-core → ECU, every safety cycle (≥ 100 Hz).
    pub const BRAKE_COMMAND: u32 = 0x080;
    /// Safety heartbeat, safety-core → ECU, every 10 ms; the ECU brakes after 50 ms without one.
    pub const SAFETY_HEARTBEAT: u32 = 0x081;
    /// Cylinder LVDTs, ECU → all, 100 Hz.
    pub const MACHINE_LVDT: u32 = 0x100;
    /// Head-side pressure transmitters, ECU → all, 100 Hz.
    pub const MACHINE_PRESSURE_HEAD: u32 = 0x101;
    /// Rod-side pressure transmitters, ECU → all, 100 Hz.
    pub const MACHINE_PRESSURE_ROD: u32 = 0x102;
    /// Swing encoder and ECU status, ECU → all, 100 Hz.
    pub const MACHINE_SWING: u32 = 0x103;

    /// One of the four machine-state frames (all from the ECU: every participant sees them in
    /// the same order, whereas frames of several senders may interleave differently).
    pub fn is_machine_state(id: u32) -> bool {
        matches!(
            id,
            MACHINE_LVDT | MACHINE_PRESSURE_HEAD | MACHINE_PRESSURE_ROD | MACHINE_SWING
        )
    }
}

/// Raw value of a voltage signal that means "signal not available" (sensor or ADC fault).
pub const SNA_MV: u16 = 0xFFFF;

/// The flag in [`RawFrame::id`] that marks a 29-bit (extended, J1939) identifier; the same bit
/// as Linux's `CAN_EFF_FLAG`, so that a standard id 0x080 and an extended id 0x080 differ.
pub const EXTENDED: u32 = 0x8000_0000;
/// The bits of a 29-bit identifier.
pub const EXTENDED_ID_MASK: u32 = 0x1FFF_FFFF;
/// The bits of an 11-bit identifier.
pub const STANDARD_ID_MASK: u32 = 0x7FF;

/// A classic CAN data frame as seen on the bus (up to 8 bytes), with a standard (11-bit) or an
/// extended (29-bit) identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RawFrame {
    /// The identifier: an 11-bit id, or a 29-bit id with the [`EXTENDED`] flag set (Linux's
    /// `can_id` convention).
    pub id: u32,
    /// Data length code, 0..=8.
    pub len: u8,
    /// Data; bytes beyond `len` are 0.
    pub data: [u8; 8],
}

impl RawFrame {
    /// A full 8-byte frame with an 11-bit id (masked to 11 bits).
    pub const fn new(id: u32, data: [u8; 8]) -> Self {
        Self {
            id: id & STANDARD_ID_MASK,
            len: 8,
            data,
        }
    }
    /// A frame with a 29-bit id (masked to 29 bits) and the first `len` (at most 8) bytes of
    /// `data` (the rest zeroed).
    pub const fn extended(id: u32, len: u8, data: [u8; 8]) -> Self {
        let len = if len > 8 { 8 } else { len };
        let mut d = [0u8; 8];
        let mut k = 0;
        while k < len as usize {
            d[k] = data[k];
            k += 1;
        }
        Self {
            id: (id & EXTENDED_ID_MASK) | EXTENDED,
            len,
            data: d,
        }
    }
    /// Whether the id is a 29-bit one.
    pub const fn is_extended(&self) -> bool {
        self.id & EXTENDED != 0
    }
    /// The identifier without the [`EXTENDED`] flag (11 or 29 bits).
    pub const fn raw_id(&self) -> u32 {
        if self.is_extended() {
            self.id & EXTENDED_ID_MASK
        } else {
            self.id & STANDARD_ID_MASK
        }
    }
    /// The used data bytes.
    pub fn bytes(&self) -> &[u8] {
        let n = usize::from(self.len).min(8);
        self.data.get(..n).unwrap_or(&[])
    }
}

/// Why a frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CanDecodeError {
    /// The id is not one of this bus's frames.
    #[error("CAN id {id:#05x} is not defined in excavator.dbc; check the bus wiring or the ECU's firmware")]
    UnknownId {
        /// The id (with the [`EXTENDED`] flag for a 29-bit one).
        id: u32,
    },
    /// The frame is shorter or longer than 8 bytes (truncated on the bus or wrong DLC).
    #[error(
        "CAN id {id:#05x}: {len} data bytes, {expected} expected (truncated or corrupt frame)"
    )]
    WrongLength {
        /// The id.
        id: u32,
        /// Bytes received.
        len: u8,
        /// Bytes expected.
        expected: u8,
    },
    /// The CRC-8 does not match.
    #[error("CAN id {id:#05x}: CRC-8 {stored:#04x} in the frame, {computed:#04x} computed (corrupt frame or wrong sender)")]
    Crc {
        /// The id.
        id: u32,
        /// CRC in byte 0.
        stored: u8,
        /// CRC computed.
        computed: u8,
    },
    /// A signal carries the "not available" code or a value outside its defined range.
    #[error("CAN id {id:#05x}: signal {signal} raw value {raw} is outside its range {min}..={max} (sensor fault or not available)")]
    SignalRange {
        /// The id.
        id: u32,
        /// Signal name as in the DBC.
        signal: &'static str,
        /// Raw value.
        raw: u32,
        /// Smallest raw value allowed.
        min: u32,
        /// Largest raw value allowed.
        max: u32,
    },
}

/// CRC-8 SAE J1850 of a frame (over id low byte, id high byte, data bytes 1..8; the native
/// profile's ids are 11 bits, so two bytes hold them).
pub fn frame_crc(id: u32, data: &[u8; 8]) -> u8 {
    let mut d = CRC8.digest();
    let [lo, hi, _, _] = id.to_le_bytes();
    d.update(&[lo, hi]);
    d.update(data.get(1..).unwrap_or(&[]));
    d.finalize()
}

fn check_frame(frame: &RawFrame, expect_id: u32) -> Result<[u8; 8], CanDecodeError> {
    if frame.id != expect_id {
        return Err(CanDecodeError::UnknownId { id: frame.id });
    }
    if usize::from(frame.len) != DLC {
        return Err(CanDecodeError::WrongLength {
            id: frame.id,
            len: frame.len,
            expected: DLC as u8,
        });
    }
    let computed = frame_crc(frame.id, &frame.data);
    if computed != frame.data[0] {
        return Err(CanDecodeError::Crc {
            id: frame.id,
            stored: frame.data[0],
            computed,
        });
    }
    Ok(frame.data)
}

fn seal(id: u32, mut data: [u8; 8]) -> RawFrame {
    data[0] = frame_crc(id, &data);
    RawFrame::new(id, data)
}

fn u16_at(d: &[u8; 8], i: usize) -> u16 {
    match (d.get(i), d.get(i + 1)) {
        (Some(a), Some(b)) => u16::from_le_bytes([*a, *b]),
        _ => 0,
    }
}

fn put_u16(d: &mut [u8; 8], i: usize, v: u16) {
    let b = v.to_le_bytes();
    if let Some(s) = d.get_mut(i..i + 2) {
        s.copy_from_slice(&b);
    }
}

fn ranged(
    id: u32,
    signal: &'static str,
    raw: u16,
    min: u16,
    max: u16,
) -> Result<u16, CanDecodeError> {
    if raw < min || raw > max {
        Err(CanDecodeError::SignalRange {
            id,
            signal,
            raw: u32::from(raw),
            min: u32::from(min),
            max: u32::from(max),
        })
    } else {
        Ok(raw)
    }
}

/// Three transducer voltages of one frame (LVDTs or pressure transmitters), mV, in the
/// order boom, arm, bucket.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Triple {
    /// Alive counter 0..15.
    pub counter: u8,
    /// Boom, arm, bucket, mV.
    pub mv: [u16; 3],
}

/// LVDT output range, mV (BTL: 0-5 V).
pub const LVDT_MAX_MV: u16 = 5_000;
/// Pressure transmitter output range, mV (BSP: 0-10 V).
pub const PRESSURE_MAX_MV: u16 = 10_000;
/// Swing encoder output range, mV (RFC-4800: 0.5-4.5 V).
pub const SWING_MIN_MV: u16 = 500;
/// Swing encoder output range, mV.
pub const SWING_MAX_MV: u16 = 4_500;

const LVDT_SIGNALS: [&str; 3] = ["BoomLvdt", "ArmLvdt", "BucketLvdt"];
const HEAD_SIGNALS: [&str; 3] = ["BoomHeadPressure", "ArmHeadPressure", "BucketHeadPressure"];
const ROD_SIGNALS: [&str; 3] = ["BoomRodPressure", "ArmRodPressure", "BucketRodPressure"];

fn encode_triple(id: u32, t: &Triple) -> RawFrame {
    let mut d = [0u8; 8];
    d[1] = t.counter & 0x0F;
    for (k, v) in t.mv.iter().enumerate() {
        put_u16(&mut d, 2 + 2 * k, *v);
    }
    seal(id, d)
}

fn decode_triple(
    frame: &RawFrame,
    id: u32,
    names: &[&'static str; 3],
    max_mv: u16,
) -> Result<Triple, CanDecodeError> {
    let d = check_frame(frame, id)?;
    let mut t = Triple {
        counter: d[1] & 0x0F,
        mv: [0; 3],
    };
    for (k, (slot, name)) in t.mv.iter_mut().zip(names).enumerate() {
        *slot = ranged(id, name, u16_at(&d, 2 + 2 * k), 0, max_mv)?;
    }
    Ok(t)
}

/// ECU status bits (byte 4 of `MachineSwing`).
pub mod ecu_status {
    /// The ECU applies the swing brake (commanded or by its own watchdog).
    pub const BRAKE_APPLIED: u8 = 1 << 0;
    /// The ECU's 50 ms safety-heartbeat watchdog has tripped.
    pub const WATCHDOG_TRIPPED: u8 = 1 << 1;
    /// The operator's emergency stop is pressed.
    pub const OPERATOR_ESTOP: u8 = 1 << 2;
    /// Every defined bit.
    pub const ALL: u8 = 0b111;
}
pub use ecu_status as EcuStatus;

/// `MachineSwing` (0x103).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SwingFrame {
    /// Alive counter 0..15.
    pub counter: u8,
    /// Encoder output, mV (500..=4500).
    pub encoder_mv: u16,
    /// [`ecu_status`] bits.
    pub ecu_status: u8,
    /// ECU time, ms, wrapping (for bus-latency measurements).
    pub ecu_time_ms: u16,
}

/// Levels in the brake command (bits 4-7 of byte 1), same codes as `msg::SafetyLevel`.
pub const MAX_LEVEL: u8 = 2;
/// Brake-hold codes in the brake command (bits 4-7 of byte 2), same codes as `msg::BrakeHold`.
pub const MAX_BRAKE_HOLD: u8 = 4;

/// `BrakeCommand` (0x080).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BrakeCommand {
    /// Alive counter 0..15.
    pub counter: u8,
    /// Overall safety level (0 safe, 1 warning, 2 emergency).
    pub level: u8,
    /// true: brake the swing at `decel_mrad_s2`.
    pub brake: bool,
    /// Why the brake is held (`msg::BrakeHold` code, 0..=[`MAX_BRAKE_HOLD`]): an input fault,
    /// the detection input settling after one, a hazard's hold, or an unsafe restart. With it
    /// the ECU (and the HIL) tells a fault reaction from a hazard without the IPC status.
    pub brake_hold: u8,
    /// Commanded swing deceleration, mrad/s² (0..=65534).
    pub decel_mrad_s2: u16,
    /// `msg::fault` bits (low 16), why the brake is requested without a hazard.
    pub fault_reasons: u16,
    /// Safety cycle counter (low 8 bits).
    pub cycle: u8,
}

/// `SafetyHeartbeat` (0x081).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SafetyHeartbeat {
    /// Alive counter 0..15.
    pub counter: u8,
    /// 0 starting, 1 running, 2 degraded (braking on a fault), 3 stopping.
    pub state: u8,
    /// Safety cycle counter (low 32 bits).
    pub cycle: u32,
}

/// Any frame of this bus, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BusFrame {
    /// 0x080.
    Brake(BrakeCommand),
    /// 0x081.
    Heartbeat(SafetyHeartbeat),
    /// 0x100.
    Lvdt(Triple),
    /// 0x101.
    HeadPressure(Triple),
    /// 0x102.
    RodPressure(Triple),
    /// 0x103.
    Swing(SwingFrame),
}

impl BusFrame {
    /// Encodes with counter and CRC.
    pub fn encode(&self) -> RawFrame {
        match self {
            Self::Lvdt(t) => encode_triple(id::MACHINE_LVDT, t),
            Self::HeadPressure(t) => encode_triple(id::MACHINE_PRESSURE_HEAD, t),
            Self::RodPressure(t) => encode_triple(id::MACHINE_PRESSURE_ROD, t),
            Self::Swing(s) => {
                let mut d = [0u8; 8];
                d[1] = s.counter & 0x0F;
                put_u16(&mut d, 2, s.encoder_mv);
                d[4] = s.ecu_status;
                put_u16(&mut d, 6, s.ecu_time_ms);
                seal(id::MACHINE_SWING, d)
            }
            Self::Brake(b) => {
                let mut d = [0u8; 8];
                d[1] = (b.counter & 0x0F) | ((b.level & 0x0F) << 4);
                d[2] = u8::from(b.brake) | ((b.brake_hold & 0x0F) << 4);
                put_u16(&mut d, 3, b.decel_mrad_s2);
                put_u16(&mut d, 5, b.fault_reasons);
                d[7] = b.cycle;
                seal(id::BRAKE_COMMAND, d)
            }
            Self::Heartbeat(h) => {
                let mut d = [0u8; 8];
                d[1] = (h.counter & 0x0F) | ((h.state & 0x0F) << 4);
                if let Some(s) = d.get_mut(4..8) {
                    s.copy_from_slice(&h.cycle.to_le_bytes());
                }
                seal(id::SAFETY_HEARTBEAT, d)
            }
        }
    }

    /// Decodes and checks length, CRC and signal ranges. The alive counter is returned for a
    /// stateful [`AliveCounter`] check by the receiver.
    pub fn decode(frame: &RawFrame) -> Result<Self, CanDecodeError> {
        match frame.id {
            id::MACHINE_LVDT => {
                decode_triple(frame, id::MACHINE_LVDT, &LVDT_SIGNALS, LVDT_MAX_MV).map(Self::Lvdt)
            }
            id::MACHINE_PRESSURE_HEAD => {
                decode_triple(frame, frame.id, &HEAD_SIGNALS, PRESSURE_MAX_MV)
                    .map(Self::HeadPressure)
            }
            id::MACHINE_PRESSURE_ROD => {
                decode_triple(frame, frame.id, &ROD_SIGNALS, PRESSURE_MAX_MV).map(Self::RodPressure)
            }
            id::MACHINE_SWING => {
                let d = check_frame(frame, frame.id)?;
                let encoder_mv = ranged(
                    frame.id,
                    "SwingEncoder",
                    u16_at(&d, 2),
                    SWING_MIN_MV,
                    SWING_MAX_MV,
                )?;
                let status = ranged(
                    frame.id,
                    "EcuStatus",
                    u16::from(d[4]),
                    0,
                    u16::from(ecu_status::ALL),
                )?;
                Ok(Self::Swing(SwingFrame {
                    counter: d[1] & 0x0F,
                    encoder_mv,
                    ecu_status: status as u8,
                    ecu_time_ms: u16_at(&d, 6),
                }))
            }
            id::BRAKE_COMMAND => {
                let d = check_frame(frame, frame.id)?;
                let level = ranged(
                    frame.id,
                    "SafetyLevel",
                    u16::from(d[1] >> 4),
                    0,
                    u16::from(MAX_LEVEL),
                )?;
                let brake = ranged(frame.id, "BrakeRequest", u16::from(d[2] & 0x0F), 0, 1)?;
                let hold = ranged(
                    frame.id,
                    "BrakeHold",
                    u16::from(d[2] >> 4),
                    0,
                    u16::from(MAX_BRAKE_HOLD),
                )?;
                Ok(Self::Brake(BrakeCommand {
                    counter: d[1] & 0x0F,
                    level: level as u8,
                    brake: brake == 1,
                    brake_hold: hold as u8,
                    decel_mrad_s2: ranged(frame.id, "SwingDecel", u16_at(&d, 3), 0, 0xFFFE)?,
                    fault_reasons: u16_at(&d, 5),
                    cycle: d[7],
                }))
            }
            id::SAFETY_HEARTBEAT => {
                let d = check_frame(frame, frame.id)?;
                let state = ranged(frame.id, "SafetyState", u16::from(d[1] >> 4), 0, 3)?;
                Ok(Self::Heartbeat(SafetyHeartbeat {
                    counter: d[1] & 0x0F,
                    state: state as u8,
                    cycle: u32::from_le_bytes([d[4], d[5], d[6], d[7]]),
                }))
            }
            other => Err(CanDecodeError::UnknownId { id: other }),
        }
    }

    /// The frame's alive counter.
    pub fn counter(&self) -> u8 {
        match self {
            Self::Brake(b) => b.counter,
            Self::Heartbeat(h) => h.counter,
            Self::Lvdt(t) | Self::HeadPressure(t) | Self::RodPressure(t) => t.counter,
            Self::Swing(s) => s.counter,
        }
    }
}

/// Verdict of an [`AliveCounter`] for one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CounterStatus {
    /// First frame, or counter +1.
    Ok,
    /// Same counter again (a repeated frame: no new data).
    Repeated,
    /// `lost` frames missing, within the allowed gap.
    OkSomeLost {
        /// Frames missing.
        lost: u8,
    },
    /// A jump larger than allowed.
    WrongSequence {
        /// Counter expected.
        expected: u8,
        /// Counter received.
        received: u8,
    },
}

/// Receiver-side 4-bit alive-counter check for one CAN id (E2E profile 11 semantics).
#[derive(Debug, Clone, Copy)]
pub struct AliveCounter {
    last: Option<u8>,
    max_lost: u8,
}

impl AliveCounter {
    /// `max_lost` ≤ 14: largest number of missing frames still accepted.
    pub const fn new(max_lost: u8) -> Self {
        Self {
            last: None,
            max_lost: if max_lost > 14 { 14 } else { max_lost },
        }
    }
    /// Classifies `counter` and moves the state to it.
    pub fn check(&mut self, counter: u8) -> CounterStatus {
        let counter = counter & 0x0F;
        let s = match self.last {
            None => CounterStatus::Ok,
            Some(last) => {
                let delta = counter.wrapping_sub(last) & 0x0F;
                if delta == 0 {
                    CounterStatus::Repeated
                } else if delta == 1 {
                    CounterStatus::Ok
                } else if delta - 1 <= self.max_lost {
                    CounterStatus::OkSomeLost { lost: delta - 1 }
                } else {
                    CounterStatus::WrongSequence {
                        expected: (last + 1) & 0x0F,
                        received: counter,
                    }
                }
            }
        };
        self.last = Some(counter);
        s
    }
}

/// Signals per DBC message at most (the Crc signal not counted).
pub const DBC_MAX_SIGNALS: usize = 12;

/// A decoded frame as `can/excavator.dbc` names it: the message and its signals' physical
/// values (the DBC's factor applied: volts, rad/s², counts), the `Crc` signal left out (the
/// frame's first byte). The recorder writes these as the decoded CAN channels; the cantools
/// test checks them against the DBC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DbcSignals {
    /// The DBC message name (`BO_`).
    pub message: &'static str,
    signals: [(&'static str, f64); DBC_MAX_SIGNALS],
    count: usize,
}

impl DbcSignals {
    pub(crate) fn new(message: &'static str, list: &[(&'static str, f64)]) -> Self {
        let mut signals = [("", 0.0); DBC_MAX_SIGNALS];
        for (slot, s) in signals.iter_mut().zip(list) {
            *slot = *s;
        }
        Self {
            message,
            signals,
            count: list.len().min(DBC_MAX_SIGNALS),
        }
    }

    /// (signal name, physical value), in the DBC's order.
    pub fn signals(&self) -> &[(&'static str, f64)] {
        self.signals.get(..self.count).unwrap_or(&[])
    }
}

fn volts(mv: u16) -> f64 {
    f64::from(mv) / 1000.0
}

fn triple_signals(message: &'static str, names: [&'static str; 3], t: &Triple) -> DbcSignals {
    DbcSignals::new(
        message,
        &[
            ("AliveCounter", f64::from(t.counter)),
            (names[0], volts(t.mv[0])),
            (names[1], volts(t.mv[1])),
            (names[2], volts(t.mv[2])),
        ],
    )
}

impl BusFrame {
    /// The frame's DBC message and signal values.
    pub fn dbc_signals(&self) -> DbcSignals {
        match self {
            Self::Lvdt(t) => {
                triple_signals("MachineLvdt", ["BoomLvdt", "ArmLvdt", "BucketLvdt"], t)
            }
            Self::HeadPressure(t) => triple_signals(
                "MachinePressureHead",
                ["BoomHeadPressure", "ArmHeadPressure", "BucketHeadPressure"],
                t,
            ),
            Self::RodPressure(t) => triple_signals(
                "MachinePressureRod",
                ["BoomRodPressure", "ArmRodPressure", "BucketRodPressure"],
                t,
            ),
            Self::Swing(s) => DbcSignals::new(
                "MachineSwing",
                &[
                    ("AliveCounter", f64::from(s.counter)),
                    ("SwingEncoder", volts(s.encoder_mv)),
                    ("EcuStatus", f64::from(s.ecu_status)),
                    ("EcuTime", f64::from(s.ecu_time_ms)),
                ],
            ),
            Self::Brake(b) => DbcSignals::new(
                "BrakeCommand",
                &[
                    ("AliveCounter", f64::from(b.counter)),
                    ("SafetyLevel", f64::from(b.level)),
                    ("BrakeRequest", f64::from(u8::from(b.brake))),
                    ("BrakeHold", f64::from(b.brake_hold)),
                    ("SwingDecel", f64::from(b.decel_mrad_s2) / 1000.0),
                    ("FaultReasons", f64::from(b.fault_reasons)),
                    ("Cycle", f64::from(b.cycle)),
                ],
            ),
            Self::Heartbeat(h) => DbcSignals::new(
                "SafetyHeartbeat",
                &[
                    ("AliveCounter", f64::from(h.counter)),
                    ("SafetyState", f64::from(h.state)),
                    ("Cycle", f64::from(h.cycle)),
                ],
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc8_j1850_check_value() {
        // The catalogue check value of CRC-8/SAE-J1850 over "123456789".
        assert_eq!(CRC8.checksum(b"123456789"), 0x4B);
    }

    fn samples() -> [BusFrame; 6] {
        [
            BusFrame::Lvdt(Triple {
                counter: 3,
                mv: [1234, 0, 5000],
            }),
            BusFrame::HeadPressure(Triple {
                counter: 15,
                mv: [10_000, 42, 7],
            }),
            BusFrame::RodPressure(Triple {
                counter: 0,
                mv: [1, 2, 3],
            }),
            BusFrame::Swing(SwingFrame {
                counter: 9,
                encoder_mv: 2500,
                ecu_status: 0b101,
                ecu_time_ms: 65_000,
            }),
            BusFrame::Brake(BrakeCommand {
                counter: 7,
                level: 2,
                brake: true,
                brake_hold: 2,
                decel_mrad_s2: 1500,
                fault_reasons: 0x121,
                cycle: 242,
            }),
            BusFrame::Heartbeat(SafetyHeartbeat {
                counter: 12,
                state: 1,
                cycle: 0xDEAD_BEEF,
            }),
        ]
    }

    #[test]
    fn round_trip_every_frame() {
        for f in samples() {
            let raw = f.encode();
            assert_eq!(raw.len, 8);
            assert_eq!(BusFrame::decode(&raw), Ok(f));
        }
    }

    #[test]
    fn truncated_frame_is_refused() {
        for f in samples() {
            let mut raw = f.encode();
            raw.len = 5;
            assert!(matches!(
                BusFrame::decode(&raw),
                Err(CanDecodeError::WrongLength {
                    len: 5,
                    expected: 8,
                    ..
                })
            ));
        }
    }

    #[test]
    fn any_bit_flip_is_refused() {
        for f in samples() {
            let raw = f.encode();
            for byte in 0..8 {
                for bit in 0..8 {
                    let mut bad = raw;
                    bad.data[byte] ^= 1 << bit;
                    assert!(
                        matches!(BusFrame::decode(&bad), Err(CanDecodeError::Crc { .. })),
                        "{f:?} byte {byte} bit {bit}"
                    );
                }
            }
        }
    }

    #[test]
    fn frame_on_wrong_id_fails_crc() {
        let mut raw = samples()[1].encode();
        raw.id = id::MACHINE_PRESSURE_ROD;
        assert!(matches!(
            BusFrame::decode(&raw),
            Err(CanDecodeError::Crc { .. })
        ));
        raw.id = 0x555;
        assert_eq!(
            BusFrame::decode(&raw),
            Err(CanDecodeError::UnknownId { id: 0x555 })
        );
    }

    #[test]
    fn signal_not_available_is_refused() {
        let raw = BusFrame::Lvdt(Triple {
            counter: 1,
            mv: [100, SNA_MV, 100],
        })
        .encode();
        assert_eq!(
            BusFrame::decode(&raw),
            Err(CanDecodeError::SignalRange {
                id: id::MACHINE_LVDT,
                signal: "ArmLvdt",
                raw: 0xFFFF,
                min: 0,
                max: 5000
            })
        );
        let raw = BusFrame::Swing(SwingFrame {
            counter: 1,
            encoder_mv: 300,
            ecu_status: 0,
            ecu_time_ms: 0,
        })
        .encode();
        assert!(matches!(
            BusFrame::decode(&raw),
            Err(CanDecodeError::SignalRange {
                signal: "SwingEncoder",
                ..
            })
        ));
    }

    #[test]
    fn alive_counter() {
        let mut c = AliveCounter::new(2);
        assert_eq!(c.check(14), CounterStatus::Ok);
        assert_eq!(c.check(15), CounterStatus::Ok);
        assert_eq!(c.check(0), CounterStatus::Ok, "wraps 15 → 0");
        assert_eq!(c.check(0), CounterStatus::Repeated);
        assert_eq!(c.check(3), CounterStatus::OkSomeLost { lost: 2 });
        assert_eq!(
            c.check(9),
            CounterStatus::WrongSequence {
                expected: 4,
                received: 9
            }
        );
        assert_eq!(c.check(10), CounterStatus::Ok);
    }
}
