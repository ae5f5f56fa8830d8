//! The assembly of one ECU cycle's CAN frames into a [`MachineState`] (and the encoding of one,
//! for hil's ECU simulator), on either profile of the machine file's `[can] profile`: on the
//! native one, millivolts on the bus, converted with the machine model's calibration
//! (`machine_model::calibration`, thesis eq. 3-1, 3-2); on the J1939 one, the ECU's physical
//! values (`j1939::machine`). Either way one cycle's four frames share a 4-bit counter.

use crate::can::{self, BusFrame, CanDecodeError, CounterStatus, RawFrame};
use crate::msg::MachineState;
use machine_model::calibration::{
    cylinder_force_n, lvdt_stroke_m, lvdt_volts, pressure_pa, pressure_volts, swing_rad,
    swing_volts,
};
use machine_model::config::MachineConfig;

/// Millivolts on the bus to volts.
pub fn mv_to_volts(mv: u16) -> f32 {
    f32::from(mv) * 1.0e-3
}

/// Volts to millivolts on the bus (rounded, saturating).
pub fn volts_to_mv(v: f32) -> u16 {
    let mv = libm::roundf(v * 1.0e3);
    if mv.is_nan() || mv <= 0.0 {
        0
    } else if mv >= 65_534.0 {
        65_534
    } else {
        mv as u16
    }
}

/// Why a machine-state cycle could not be assembled.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum MachineFrameError {
    /// A frame failed its decoding (length, CRC, range).
    #[error(transparent)]
    Decode(#[from] CanDecodeError),
    /// A frame's alive counter is not in sequence.
    #[error("CAN id {id:#05x}: alive counter {status:?}; frames lost or the ECU restarted")]
    Counter {
        /// The id.
        id: u32,
        /// The counter verdict.
        status: CounterStatus,
    },
    /// The cycle's frames carry different counters (a frame of the cycle was lost).
    #[error(
        "machine-state frames of one cycle disagree: counter {first} then {other}; cycle dropped"
    )]
    MixedCycle {
        /// Counter of the cycle's first frame.
        first: u8,
        /// The disagreeing counter.
        other: u8,
    },
    /// The assembled state failed validation.
    #[error("assembled machine state refused: {0}")]
    Invalid(crate::validate::ValidationError),
    /// A J1939 frame failed its decoding (identity, length, CRC, a value in error or not
    /// available).
    #[error(transparent)]
    J1939(#[from] crate::j1939::J1939DecodeError),
}

/// Assembles the four machine-state frames of one ECU cycle (same alive counter) into a
/// validated [`MachineState`], converting with the machine's calibration. Frames that are not
/// machine-state frames are ignored (`Ok(None)`).
#[derive(Debug, Clone)]
pub struct MachineStateDecoder {
    cfg: MachineConfig,
    /// The J1939 profile's groups (None: the native profile).
    j1939: Option<crate::j1939::machine::MachinePgns>,
    counters: [can::AliveCounter; 4],
    have: u8,
    cycle_counter: u8,
    first_rx_ns: u64,
    /// The cycle so far, in physical units.
    cycle: MachineCycle,
    /// Previous cycle: reception time, swing angle, ECU time (ms).
    last_swing: Option<(u64, f32, u16)>,
    sequence: u64,
}

impl MachineStateDecoder {
    /// A decoder for one machine; `max_lost` frames per id may be missing before a counter
    /// jump is an error.
    pub fn new(cfg: MachineConfig, max_lost: u8) -> Self {
        let j1939 = match cfg.can.profile {
            machine_model::bus::CanProfile::Native => None,
            machine_model::bus::CanProfile::J1939 => {
                Some(crate::j1939::Groups::from_config(&cfg.can.j1939).machine)
            }
        };
        Self {
            cfg,
            j1939,
            counters: [can::AliveCounter::new(max_lost); 4],
            have: 0,
            cycle_counter: 0,
            first_rx_ns: 0,
            cycle: MachineCycle::default(),
            last_swing: None,
            sequence: 0,
        }
    }

    /// Feeds one received frame (`rx_ns`: reception time). Returns the machine state when the
    /// cycle is complete.
    pub fn push(
        &mut self,
        frame: &RawFrame,
        rx_ns: u64,
    ) -> Result<Option<MachineState>, MachineFrameError> {
        let Some((slot, counter, values)) = self.decode(frame)? else {
            return Ok(None);
        };
        if let Some(c) = self.counters.get_mut(slot) {
            let status = c.check(counter);
            if !matches!(status, CounterStatus::Ok | CounterStatus::OkSomeLost { .. }) {
                self.have = 0;
                return Err(MachineFrameError::Counter {
                    id: frame.id,
                    status,
                });
            }
        }
        if self.have == 0 {
            self.cycle_counter = counter;
            self.first_rx_ns = rx_ns;
        } else if counter != self.cycle_counter {
            let first = self.cycle_counter;
            // start a new cycle with this frame
            self.have = 0;
            self.cycle_counter = counter;
            self.first_rx_ns = rx_ns;
            self.store(values, slot);
            return Err(MachineFrameError::MixedCycle {
                first,
                other: counter,
            });
        }
        self.store(values, slot);
        if self.have != 0b1111 {
            return Ok(None);
        }
        self.have = 0;
        let state = self.assemble();
        state.map(Some)
    }

    /// A machine-state frame of the profile: its slot (0 strokes, 1 head, 2 rod, 3 swing), its
    /// counter and its values in physical units; None for any other frame.
    fn decode(
        &self,
        frame: &RawFrame,
    ) -> Result<Option<(usize, u8, CycleValues)>, MachineFrameError> {
        match &self.j1939 {
            None => self.decode_native(frame),
            Some(pgns) => {
                if !frame.is_extended() {
                    return Ok(None);
                }
                Ok(crate::j1939::machine::MachineFrame::decode(frame, pgns)?.map(j1939_values))
            }
        }
    }

    fn decode_native(
        &self,
        frame: &RawFrame,
    ) -> Result<Option<(usize, u8, CycleValues)>, MachineFrameError> {
        if !can::id::is_machine_state(frame.id) {
            return Ok(None);
        }
        let s = &self.cfg.sensors;
        let d = BusFrame::decode(frame)?;
        let volts3 = |mv: [u16; 3]| mv.map(mv_to_volts);
        let lv = s.lvdt.as_array();
        Ok(Some(match d {
            BusFrame::Lvdt(t) => {
                let v = volts3(t.mv);
                let mut stroke = [0.0f32; 3];
                for ((st, l), v) in stroke.iter_mut().zip(&lv).zip(v) {
                    *st = lvdt_stroke_m(l, v);
                }
                (0, t.counter, CycleValues::Strokes(stroke))
            }
            BusFrame::HeadPressure(t) => (
                1,
                t.counter,
                CycleValues::Head(volts3(t.mv).map(|v| pressure_pa(&s.pressure, v))),
            ),
            BusFrame::RodPressure(t) => (
                2,
                t.counter,
                CycleValues::Rod(volts3(t.mv).map(|v| pressure_pa(&s.pressure, v))),
            ),
            BusFrame::Swing(w) => (
                3,
                w.counter,
                CycleValues::Swing {
                    swing_rad: swing_rad(&s.swing, mv_to_volts(w.encoder_mv)),
                    ecu_status: w.ecu_status,
                    ecu_time_ms: w.ecu_time_ms,
                },
            ),
            BusFrame::Brake(_) | BusFrame::Heartbeat(_) => return Ok(None),
        }))
    }

    fn store(&mut self, v: CycleValues, slot: usize) {
        let c = &mut self.cycle;
        match v {
            CycleValues::Strokes(x) => c.stroke_m = x,
            CycleValues::Head(x) => c.head_pa = x,
            CycleValues::Rod(x) => c.rod_pa = x,
            CycleValues::Swing {
                swing_rad,
                ecu_status,
                ecu_time_ms,
            } => {
                c.swing_rad = swing_rad;
                c.ecu_status = ecu_status;
                c.ecu_time_ms = ecu_time_ms;
            }
        }
        self.have |= 1 << slot;
    }

    fn assemble(&mut self) -> Result<MachineState, MachineFrameError> {
        use crate::Message;
        let cyl = self.cfg.cylinders.as_array();
        let cy = self.cycle;
        let mut m = MachineState {
            stroke_m: cy.stroke_m,
            head_pressure_pa: cy.head_pa,
            rod_pressure_pa: cy.rod_pa,
            ..MachineState::default()
        };
        for (((f, c), ph), pr) in m
            .cylinder_force_n
            .iter_mut()
            .zip(&cyl)
            .zip(cy.head_pa)
            .zip(cy.rod_pa)
        {
            *f = cylinder_force_n(c, ph, pr);
        }
        // both profiles: 0..2π (the J1939 group's range; the encoder's with the shipped
        // calibration), less the encoder's offset on the native one
        let angle = cy.swing_rad;
        m.swing_rad = angle;
        // The rate's time base is the ECU's own clock (ms, wrapping), not the reception time:
        // two cycles drained together arrive microseconds apart, and a difference over that
        // would be nonsense. Without a usable ECU time the reception times are used, but never
        // less than half the 10 ms cycle apart.
        let ecu_ms = cy.ecu_time_ms;
        m.swing_rate_rad_s = match self.last_swing {
            Some((t0, a0, e0)) if self.first_rx_ns > t0 => {
                let de_ms = ecu_ms.wrapping_sub(e0);
                let dt_s = if (1..=1000).contains(&de_ms) {
                    f32::from(de_ms) * 1.0e-3
                } else {
                    ((self.first_rx_ns - t0) as f32 * 1.0e-9).max(0.005)
                };
                // shortest signed angle difference
                let mut d = angle - a0;
                let pi = core::f32::consts::PI;
                if d > pi {
                    d -= 2.0 * pi;
                } else if d < -pi {
                    d += 2.0 * pi;
                }
                d / dt_s
            }
            _ => 0.0,
        };
        self.last_swing = Some((self.first_rx_ns, angle, ecu_ms));
        m.ecu_status = u32::from(cy.ecu_status);
        m.alive_counter = u32::from(self.cycle_counter);
        m.header.source = crate::e2e::SourceId::Hil as u16;
        m.header.sequence = self.sequence;
        m.header.time_of_validity_ns = self.first_rx_ns;
        self.sequence = self.sequence.wrapping_add(1);
        m.validate().map_err(MachineFrameError::Invalid)?;
        Ok(m)
    }
}

/// One machine-state frame's values, in physical units.
#[derive(Debug, Clone, Copy, PartialEq)]
enum CycleValues {
    Strokes([f32; 3]),
    Head([f32; 3]),
    Rod([f32; 3]),
    Swing {
        swing_rad: f32,
        ecu_status: u8,
        ecu_time_ms: u16,
    },
}

/// A J1939 machine-state frame as the decoder's slot, counter and values (its ECU flags as
/// the native profile's `can::ecu_status` bits).
fn j1939_values(f: crate::j1939::machine::MachineFrame) -> (usize, u8, CycleValues) {
    use crate::j1939::machine::MachineFrame as F;
    match f {
        F::Strokes { counter, stroke_m } => (0, counter, CycleValues::Strokes(stroke_m)),
        F::HeadPressure {
            counter,
            pressure_pa,
        } => (1, counter, CycleValues::Head(pressure_pa)),
        F::RodPressure {
            counter,
            pressure_pa,
        } => (2, counter, CycleValues::Rod(pressure_pa)),
        F::Swing {
            counter,
            swing_rad,
            flags,
            ecu_time_ms,
        } => {
            let bit = |on: bool, b: u8| if on { b } else { 0 };
            let ecu_status = bit(flags.brake_applied, can::ecu_status::BRAKE_APPLIED)
                | bit(flags.watchdog_tripped, can::ecu_status::WATCHDOG_TRIPPED)
                | bit(flags.operator_estop, can::ecu_status::OPERATOR_ESTOP);
            (
                3,
                counter,
                CycleValues::Swing {
                    swing_rad,
                    ecu_status,
                    ecu_time_ms,
                },
            )
        }
    }
}

/// Physical values of one ECU cycle, as the transducers measure them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MachineCycle {
    /// Cylinder strokes (boom, arm, bucket), m.
    pub stroke_m: [f32; 3],
    /// Head-side pressures, Pa.
    pub head_pa: [f32; 3],
    /// Rod-side pressures, Pa.
    pub rod_pa: [f32; 3],
    /// Swing angle, rad.
    pub swing_rad: f32,
    /// `can::ecu_status` bits.
    pub ecu_status: u8,
    /// ECU time, ms (wrapping).
    pub ecu_time_ms: u16,
}

/// Encodes one ECU cycle (the four machine-state frames) from physical values; used by hil's
/// ECU simulator and by tests. `counter` is the cycle's alive counter.
pub fn encode_machine_cycle(
    cfg: &MachineConfig,
    counter: u8,
    cycle: &MachineCycle,
) -> [RawFrame; 4] {
    let MachineCycle {
        stroke_m,
        head_pa,
        rod_pa,
        swing_rad: swing_angle_rad,
        ecu_status,
        ecu_time_ms,
    } = *cycle;
    let s = &cfg.sensors;
    let lv = s.lvdt.as_array();
    let mut lvdt = [0u16; 3];
    for ((mv, l), st) in lvdt.iter_mut().zip(&lv).zip(&stroke_m) {
        *mv = volts_to_mv(lvdt_volts(l, *st));
    }
    let head = head_pa.map(|p| volts_to_mv(pressure_volts(&s.pressure, p)));
    let rod = rod_pa.map(|p| volts_to_mv(pressure_volts(&s.pressure, p)));
    let c = counter & 0x0F;
    [
        BusFrame::Lvdt(can::Triple {
            counter: c,
            mv: lvdt,
        })
        .encode(),
        BusFrame::HeadPressure(can::Triple {
            counter: c,
            mv: head,
        })
        .encode(),
        BusFrame::RodPressure(can::Triple {
            counter: c,
            mv: rod,
        })
        .encode(),
        BusFrame::Swing(can::SwingFrame {
            counter: c,
            encoder_mv: volts_to_mv(swing_volts(&s.swing, swing_angle_rad)),
            ecu_status,
            ecu_time_ms,
        })
        .encode(),
    ]
}

/// Encodes one ECU cycle on the J1939 profile (the four machine-state groups from the ECU's
/// address), from physical values; `None` when a group's PGN is not one (the machine file's
/// validation refuses that at load).
pub fn encode_machine_cycle_j1939(
    pgns: &crate::j1939::machine::MachinePgns,
    counter: u8,
    cycle: &MachineCycle,
) -> Option<[RawFrame; 4]> {
    use crate::j1939::machine::{EcuFlags, MachineFrame as F};
    let counter = counter & 0x0F;
    let st = cycle.ecu_status;
    let flags = EcuFlags {
        brake_applied: st & can::ecu_status::BRAKE_APPLIED != 0,
        watchdog_tripped: st & can::ecu_status::WATCHDOG_TRIPPED != 0,
        operator_estop: st & can::ecu_status::OPERATOR_ESTOP != 0,
    };
    Some([
        F::Strokes {
            counter,
            stroke_m: cycle.stroke_m,
        }
        .encode(pgns)?,
        F::HeadPressure {
            counter,
            pressure_pa: cycle.head_pa,
        }
        .encode(pgns)?,
        F::RodPressure {
            counter,
            pressure_pa: cycle.rod_pa,
        }
        .encode(pgns)?,
        F::Swing {
            counter,
            swing_rad: cycle.swing_rad,
            flags,
            ecu_time_ms: cycle.ecu_time_ms,
        }
        .encode(pgns)?,
    ])
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;

    /// The J1939 profile: the same decoder assembles the four groups (physical values, to
    /// their resolution) into the same machine state, and ignores the native frames.
    #[test]
    fn the_j1939_profile_assembles_the_same_state() {
        let mut c = cfg();
        c.can.profile = machine_model::bus::CanProfile::J1939;
        let pgns = crate::j1939::Groups::from_config(&c.can.j1939).machine;
        let mut d = MachineStateDecoder::new(c, 2);
        let cyc = MachineCycle {
            stroke_m: [0.1, 0.2, 0.3],
            head_pa: [100e5, 50e5, 0.0],
            rod_pa: [10e5, 0.0, 600e5],
            swing_rad: 1.0,
            ecu_status: can::ecu_status::BRAKE_APPLIED,
            ecu_time_ms: 0,
        };
        for f in encode_machine_cycle(&c, 1, &cyc) {
            assert_eq!(
                d.push(&f, 500),
                Ok(None),
                "a native frame is not this profile's"
            );
        }
        let frames = encode_machine_cycle_j1939(&pgns, 5, &cyc).expect("frames");
        let mut out = None;
        for (k, f) in frames.iter().enumerate() {
            assert!(f.is_extended());
            out = d.push(f, 1_000 + k as u64).expect("valid");
        }
        let m = out.expect("complete cycle");
        for j in 0..3 {
            assert!((m.stroke_m[j] - cyc.stroke_m[j]).abs() <= 0.5e-4);
            assert!((m.head_pressure_pa[j] - cyc.head_pa[j]).abs() <= 500.0);
        }
        assert!((m.swing_rad - 1.0).abs() <= 0.5e-4);
        assert_eq!(m.ecu_status, u32::from(can::ecu_status::BRAKE_APPLIED));
        assert_eq!((m.alive_counter, m.header.time_of_validity_ns), (5, 1_000));
        // a value not available refuses the frame, and so the cycle
        let bad = crate::j1939::machine::with_word(&frames[0], 0, 0xFFFF, &pgns).expect("f");
        assert!(matches!(
            d.push(&bad, 2_000),
            Err(MachineFrameError::J1939(
                crate::j1939::J1939DecodeError::Signal { .. }
            ))
        ));
    }

    fn cfg() -> MachineConfig {
        MachineConfig::thesis_default().expect("config")
    }

    #[test]
    fn assemble_cycle_round_trip() {
        let c = cfg();
        let mut d = MachineStateDecoder::new(c, 2);
        let cyc = MachineCycle {
            stroke_m: [0.1, 0.2, 0.3],
            head_pa: [100e5, 50e5, 0.0],
            rod_pa: [10e5, 0.0, 600e5],
            swing_rad: 1.0,
            ..Default::default()
        };
        let frames = encode_machine_cycle(&c, 5, &cyc);
        let mut out = None;
        for (k, f) in frames.iter().enumerate() {
            out = d.push(f, 1_000 + k as u64).expect("valid");
        }
        let m = out.expect("complete cycle");
        assert!((m.stroke_m[1] - 0.2).abs() < 1e-3);
        assert!((m.rod_pressure_pa[2] - 600e5).abs() < 1e3);
        assert!((m.swing_rad - 1.0).abs() < 2e-3);
        assert_eq!(m.alive_counter, 5);
        assert_eq!(m.header.time_of_validity_ns, 1_000);
        // next cycle 10 ms later, swung by 0.01 rad → 1 rad/s
        let cyc = MachineCycle {
            stroke_m: [0.1; 3],
            swing_rad: 1.01,
            ecu_time_ms: 10,
            ..Default::default()
        };
        let frames = encode_machine_cycle(&c, 6, &cyc);
        let mut out = None;
        for f in &frames {
            out = d.push(f, 10_001_000).expect("valid");
        }
        let m = out.expect("complete");
        assert!(
            (m.swing_rate_rad_s - 1.0).abs() < 0.2,
            "{}",
            m.swing_rate_rad_s
        );
        // the next cycle drained together with it, 2 µs later by reception but 10 ms later by
        // the ECU's clock: still 1 rad/s, not 5,000
        let cyc = MachineCycle {
            stroke_m: [0.1; 3],
            swing_rad: 1.02,
            ecu_time_ms: 20,
            ..Default::default()
        };
        let frames = encode_machine_cycle(&c, 7, &cyc);
        let mut out = None;
        for f in &frames {
            out = d.push(f, 10_003_000).expect("valid");
        }
        let m = out.expect("complete");
        assert!(
            (m.swing_rate_rad_s - 1.0).abs() < 0.2,
            "{}",
            m.swing_rate_rad_s
        );
    }

    #[test]
    fn counter_jump_and_mixed_cycle_are_named() {
        let c = cfg();
        let mut d = MachineStateDecoder::new(c, 1);
        let cyc = MachineCycle {
            stroke_m: [0.1; 3],
            ..Default::default()
        };
        let a = encode_machine_cycle(&c, 1, &cyc);
        let b = encode_machine_cycle(&c, 9, &cyc);
        assert_eq!(d.push(&a[0], 0), Ok(None));
        assert!(matches!(
            d.push(&b[0], 0),
            Err(MachineFrameError::Counter { id: 0x100, .. })
        ));
        let mut d = MachineStateDecoder::new(c, 15);
        assert_eq!(d.push(&a[0], 0), Ok(None));
        assert!(matches!(
            d.push(&b[1], 0),
            Err(MachineFrameError::MixedCycle { first: 1, other: 9 })
        ));
    }
}
