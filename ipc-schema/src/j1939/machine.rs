//! The machine's state on the J1939 profile: four broadcast groups from the machine ECU every
//! ECU cycle (Proprietary B by default), in physical units (the ECU applies its transducers'
//! calibration, as a J1939 ECU does), each 8 bytes with the [`super::safety_header`] CRC in
//! byte 0 and the cycle's 4-bit counter in byte 1 (the four frames of one cycle share it, as on
//! the native profile, so that a receiver assembles one cycle, never a mix of two).
//!
//! | group | bytes 2-3 | bytes 4-5 | bytes 6-7 |
//! |---|---|---|---|
//! | `MachineStrokes` | `BoomStroke` | `ArmStroke` | `BucketStroke` (0.1 mm/bit) |
//! | `MachinePressureHead` | `BoomHeadPressure` | `ArmHeadPressure` | `BucketHeadPressure` (0.01 bar/bit) |
//! | `MachinePressureRod` | `BoomRodPressure` | `ArmRodPressure` | `BucketRodPressure` (0.01 bar/bit) |
//! | `MachineSwing` | `SwingAngle` (0.0001 rad/bit, 0..2π) | byte 4: `BrakeApplied` bits 0-1, `WatchdogTripped` 2-3, `OperatorEstop` 4-5, `Reserved` 6-7; byte 5: `Reserved` | `EcuTime` (ms, wrapping) |
//!
//! Byte 1's bits 4-7 are `Reserved` (1111). Every word uses J1939's codes: 0xFE00-0xFEFF the
//! ECU's error for that transducer, 0xFF00-0xFFFF not available; either refuses the frame, and
//! so the cycle (the safety core brakes on a machine state it does not have).

use super::cxd::{checked, signal_error};
use super::id::J1939Id;
use super::safety_header;
use super::spn;
use super::J1939DecodeError;
use crate::can::RawFrame;

/// Priority of the machine-state groups (3: control data).
pub const PRIORITY: u8 = 3;
/// Stroke resolution: bits per m (0.1 mm per bit).
pub const STROKE_BITS_PER_M: f32 = 1.0e4;
/// Pressure resolution: bits per Pa (0.01 bar = 1 kPa per bit).
pub const PRESSURE_BITS_PER_PA: f32 = 1.0e-3;
/// Swing angle resolution: bits per rad (0.0001 rad per bit).
pub const SWING_BITS_PER_RAD: f32 = 1.0e4;

/// The four groups' PGNs and the ECU's address.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MachinePgns {
    /// `MachineStrokes`.
    pub strokes: u32,
    /// `MachinePressureHead`.
    pub head_pressure: u32,
    /// `MachinePressureRod`.
    pub rod_pressure: u32,
    /// `MachineSwing`.
    pub swing: u32,
    /// The machine ECU's address (their source).
    pub ecu_address: u8,
}

/// Which of the four groups a frame is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MachineGroup {
    /// Strokes.
    Strokes,
    /// Head-side pressures.
    HeadPressure,
    /// Rod-side pressures.
    RodPressure,
    /// Swing and ECU status.
    Swing,
}

impl MachinePgns {
    /// The group of `pgn`, if it is one of the four.
    pub fn group(&self, pgn: u32) -> Option<MachineGroup> {
        match pgn {
            p if p == self.strokes => Some(MachineGroup::Strokes),
            p if p == self.head_pressure => Some(MachineGroup::HeadPressure),
            p if p == self.rod_pressure => Some(MachineGroup::RodPressure),
            p if p == self.swing => Some(MachineGroup::Swing),
            _ => None,
        }
    }

    fn pgn(&self, g: MachineGroup) -> u32 {
        match g {
            MachineGroup::Strokes => self.strokes,
            MachineGroup::HeadPressure => self.head_pressure,
            MachineGroup::RodPressure => self.rod_pressure,
            MachineGroup::Swing => self.swing,
        }
    }
}

/// The ECU status bits of `MachineSwing`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EcuFlags {
    /// The swing brake is applied.
    pub brake_applied: bool,
    /// The ECU's CxD watchdog has tripped.
    pub watchdog_tripped: bool,
    /// The operator's emergency stop is pressed.
    pub operator_estop: bool,
}

/// One machine-state frame's contents, in physical units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MachineFrame {
    /// Boom, arm, bucket strokes, m.
    Strokes {
        /// 4-bit cycle counter.
        counter: u8,
        /// m.
        stroke_m: [f32; 3],
    },
    /// Boom, arm, bucket head-side pressures, Pa.
    HeadPressure {
        /// 4-bit cycle counter.
        counter: u8,
        /// Pa.
        pressure_pa: [f32; 3],
    },
    /// Rod-side pressures, Pa.
    RodPressure {
        /// 4-bit cycle counter.
        counter: u8,
        /// Pa.
        pressure_pa: [f32; 3],
    },
    /// Swing angle and the ECU's status.
    Swing {
        /// 4-bit cycle counter.
        counter: u8,
        /// Swing angle, rad, 0..2π.
        swing_rad: f32,
        /// Status bits.
        flags: EcuFlags,
        /// ECU time, ms, wrapping.
        ecu_time_ms: u16,
    },
}

const STROKE_SIGNALS: [&str; 3] = ["BoomStroke", "ArmStroke", "BucketStroke"];
const HEAD_SIGNALS: [&str; 3] = ["BoomHeadPressure", "ArmHeadPressure", "BucketHeadPressure"];
const ROD_SIGNALS: [&str; 3] = ["BoomRodPressure", "ArmRodPressure", "BucketRodPressure"];

/// A physical value in steps of `1 / bits_per_unit`, rounded, clamped to J1939's value range
/// (a negative or NaN value is 0: the ECU sends what its transducer reads, never a code by
/// accident).
fn counts(v: f32, bits_per_unit: f32) -> u16 {
    let c = v * bits_per_unit + 0.5;
    if c.is_nan() || c <= 0.0 {
        0
    } else if c >= f32::from(spn::U16_MAX_VALUE) {
        spn::U16_MAX_VALUE
    } else {
        c as u16
    }
}

impl MachineFrame {
    /// The group.
    pub fn group(&self) -> MachineGroup {
        match self {
            Self::Strokes { .. } => MachineGroup::Strokes,
            Self::HeadPressure { .. } => MachineGroup::HeadPressure,
            Self::RodPressure { .. } => MachineGroup::RodPressure,
            Self::Swing { .. } => MachineGroup::Swing,
        }
    }

    /// The cycle counter.
    pub fn counter(&self) -> u8 {
        match self {
            Self::Strokes { counter, .. }
            | Self::HeadPressure { counter, .. }
            | Self::RodPressure { counter, .. }
            | Self::Swing { counter, .. } => *counter,
        }
    }

    /// The frame from the ECU's address.
    pub fn encode(&self, pgns: &MachinePgns) -> Option<RawFrame> {
        let mut d = [0u8; 8];
        d[1] = (self.counter() & 0x0F) | 0xF0;
        let put3 = |d: &mut [u8; 8], v: &[f32; 3], bits_per_unit: f32| {
            for (k, x) in v.iter().enumerate() {
                let c = counts(*x, bits_per_unit).to_le_bytes();
                if let Some(slot) = d.get_mut(2 + 2 * k..4 + 2 * k) {
                    slot.copy_from_slice(&c);
                }
            }
        };
        match self {
            Self::Strokes { stroke_m, .. } => put3(&mut d, stroke_m, STROKE_BITS_PER_M),
            Self::HeadPressure { pressure_pa, .. } | Self::RodPressure { pressure_pa, .. } => {
                put3(&mut d, pressure_pa, PRESSURE_BITS_PER_PA)
            }
            Self::Swing {
                swing_rad,
                flags,
                ecu_time_ms,
                ..
            } => {
                let tau = core::f32::consts::TAU;
                let a = swing_rad - tau * libm::floorf(swing_rad / tau);
                let c = counts(a, SWING_BITS_PER_RAD).min(62_831);
                d[2..4].copy_from_slice(&c.to_le_bytes());
                d[4] = spn::state_code(flags.brake_applied)
                    | (spn::state_code(flags.watchdog_tripped) << 2)
                    | (spn::state_code(flags.operator_estop) << 4)
                    | 0xC0;
                d[5] = 0xFF;
                d[6..8].copy_from_slice(&ecu_time_ms.to_le_bytes());
            }
        }
        let pgn = pgns.pgn(self.group());
        let data = safety_header::seal(pgn, pgns.ecu_address, d);
        J1939Id::broadcast(PRIORITY, pgn, pgns.ecu_address).frame(8, data)
    }

    /// Decodes a frame of one of the four groups (from the ECU's address, 8 bytes, its CRC,
    /// every value a value); `Ok(None)` for a frame of another group.
    pub fn decode(frame: &RawFrame, pgns: &MachinePgns) -> Result<Option<Self>, J1939DecodeError> {
        let id = J1939Id::of(frame)?;
        let Some(group) = pgns.group(id.pgn) else {
            return Ok(None);
        };
        let pgn = id.pgn;
        let d = checked(frame, pgn, pgns.ecu_address, None)?;
        let counter = d[1] & 0x0F;
        let words = |names: &[&'static str; 3], bits_per_unit: f32| {
            let mut out = [0.0f32; 3];
            for (k, (slot, name)) in out.iter_mut().zip(names).enumerate() {
                let raw = u16::from_le_bytes([d[2 + 2 * k], d[3 + 2 * k]]);
                let v = spn::word(raw, spn::U16_MAX_VALUE)
                    .map_err(|s| signal_error(pgn, name, u32::from(raw), s))?;
                *slot = f32::from(v) / bits_per_unit;
            }
            Ok::<_, J1939DecodeError>(out)
        };
        Ok(Some(match group {
            MachineGroup::Strokes => Self::Strokes {
                counter,
                stroke_m: words(&STROKE_SIGNALS, STROKE_BITS_PER_M)?,
            },
            MachineGroup::HeadPressure => Self::HeadPressure {
                counter,
                pressure_pa: words(&HEAD_SIGNALS, PRESSURE_BITS_PER_PA)?,
            },
            MachineGroup::RodPressure => Self::RodPressure {
                counter,
                pressure_pa: words(&ROD_SIGNALS, PRESSURE_BITS_PER_PA)?,
            },
            MachineGroup::Swing => {
                let raw = u16::from_le_bytes([d[2], d[3]]);
                let a = spn::word(raw, 62_831)
                    .map_err(|s| signal_error(pgn, "SwingAngle", u32::from(raw), s))?;
                let state = |signal, raw: u8| {
                    spn::state(raw).map_err(|s| signal_error(pgn, signal, u32::from(raw & 3), s))
                };
                Self::Swing {
                    counter,
                    swing_rad: f32::from(a) / SWING_BITS_PER_RAD,
                    flags: EcuFlags {
                        brake_applied: state("BrakeApplied", d[4])?,
                        watchdog_tripped: state("WatchdogTripped", d[4] >> 2)?,
                        operator_estop: state("OperatorEstop", d[4] >> 4)?,
                    },
                    ecu_time_ms: u16::from_le_bytes([d[6], d[7]]),
                }
            }
        }))
    }
}

/// A frame whose value is J1939's error code, for tests and the fault injection: `value`
/// replaces word `k` (0-2) of a machine-state frame, resealed.
pub fn with_word(frame: &RawFrame, k: usize, value: u16, pgns: &MachinePgns) -> Option<RawFrame> {
    let id = J1939Id::of(frame).ok()?;
    let mut d = frame.data;
    d.get_mut(2 + 2 * k..4 + 2 * k)?
        .copy_from_slice(&value.to_le_bytes());
    let data = safety_header::seal(id.pgn, pgns.ecu_address, d);
    id.frame(frame.len, data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::j1939::spn::Unusable;

    const PGNS: MachinePgns = MachinePgns {
        strokes: 0xFF20,
        head_pressure: 0xFF21,
        rod_pressure: 0xFF22,
        swing: 0xFF23,
        ecu_address: 0x27,
    };

    #[test]
    fn every_group_round_trips_within_its_resolution() {
        let frames = [
            MachineFrame::Strokes {
                counter: 5,
                stroke_m: [0.5123, 0.0, 0.3],
            },
            MachineFrame::HeadPressure {
                counter: 5,
                pressure_pa: [12.0e6, 1.0e5, 0.0],
            },
            MachineFrame::RodPressure {
                counter: 5,
                pressure_pa: [1.0e6, 2.5e6, 3.0e5],
            },
            MachineFrame::Swing {
                counter: 5,
                swing_rad: 1.2345,
                flags: EcuFlags {
                    brake_applied: true,
                    ..EcuFlags::default()
                },
                ecu_time_ms: 4242,
            },
        ];
        for f in frames {
            let raw = f.encode(&PGNS).expect("frame");
            let back = MachineFrame::decode(&raw, &PGNS)
                .expect("decode")
                .expect("a group");
            assert_eq!(back.group(), f.group());
            assert_eq!(back.counter(), 5);
            match (f, back) {
                (
                    MachineFrame::Strokes { stroke_m: a, .. },
                    MachineFrame::Strokes { stroke_m: b, .. },
                ) => {
                    // by hand: 0.5123 m = 5123 counts of 0.1 mm
                    assert_eq!(raw.data[2..4], 5123u16.to_le_bytes());
                    for k in 0..3 {
                        assert!((a[k] - b[k]).abs() <= 0.5e-4, "{a:?} {b:?}");
                    }
                }
                (
                    MachineFrame::Swing { swing_rad: a, .. },
                    MachineFrame::Swing {
                        swing_rad: b,
                        flags,
                        ..
                    },
                ) => {
                    assert!((a - b).abs() <= 0.5e-4);
                    assert!(flags.brake_applied && !flags.watchdog_tripped);
                }
                _ => {}
            }
        }
        // a negative swing angle is sent wrapped to 0..2π
        let raw = MachineFrame::Swing {
            counter: 0,
            swing_rad: -0.5,
            flags: EcuFlags::default(),
            ecu_time_ms: 0,
        }
        .encode(&PGNS)
        .expect("frame");
        let Ok(Some(MachineFrame::Swing { swing_rad, .. })) = MachineFrame::decode(&raw, &PGNS)
        else {
            panic!("swing");
        };
        assert!((swing_rad - (core::f32::consts::TAU - 0.5)).abs() < 1e-3);
    }

    #[test]
    fn an_error_or_not_available_value_refuses_the_frame() {
        let raw = MachineFrame::Strokes {
            counter: 1,
            stroke_m: [0.1, 0.2, 0.3],
        }
        .encode(&PGNS)
        .expect("frame");
        for (code, state) in [
            (0xFE00u16, Unusable::Error),
            (0xFFFF, Unusable::NotAvailable),
        ] {
            let bad = with_word(&raw, 1, code, &PGNS).expect("frame");
            assert_eq!(
                MachineFrame::decode(&bad, &PGNS),
                Err(J1939DecodeError::Signal {
                    pgn: 0xFF20,
                    signal: "ArmStroke",
                    raw: u32::from(code),
                    state
                })
            );
        }
        // another group is not ours; another source is refused
        let other = J1939Id::broadcast(6, 0xFF30, 0x27)
            .frame(8, [0; 8])
            .expect("f");
        assert_eq!(MachineFrame::decode(&other, &PGNS), Ok(None));
        let mut moved = PGNS;
        moved.ecu_address = 0x28;
        assert!(matches!(
            MachineFrame::decode(&raw, &moved),
            Err(J1939DecodeError::UnexpectedSource { .. })
        ));
    }
}
