//! The assembly of one ECU cycle's CAN frames into a [`MachineState`] (and the encoding of one,
//! for hil's ECU simulator): millivolts on the bus, converted with the machine model's
//! calibration (`machine_model::calibration`, thesis eq. 3-1, 3-2).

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
        id: u16,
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
}

/// Assembles the four machine-state frames of one ECU cycle (same alive counter) into a
/// validated [`MachineState`], converting with the machine's calibration. Frames that are not
/// machine-state frames are ignored (`Ok(None)`).
#[derive(Debug, Clone)]
pub struct MachineStateDecoder {
    cfg: MachineConfig,
    counters: [can::AliveCounter; 4],
    have: u8,
    cycle_counter: u8,
    first_rx_ns: u64,
    lvdt: [u16; 3],
    head: [u16; 3],
    rod: [u16; 3],
    swing: can::SwingFrame,
    /// Previous cycle: reception time, swing angle, ECU time (ms).
    last_swing: Option<(u64, f32, u16)>,
    sequence: u64,
}

impl MachineStateDecoder {
    /// A decoder for one machine; `max_lost` frames per id may be missing before a counter
    /// jump is an error.
    pub fn new(cfg: MachineConfig, max_lost: u8) -> Self {
        Self {
            cfg,
            counters: [can::AliveCounter::new(max_lost); 4],
            have: 0,
            cycle_counter: 0,
            first_rx_ns: 0,
            lvdt: [0; 3],
            head: [0; 3],
            rod: [0; 3],
            swing: can::SwingFrame::default(),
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
        let slot = match frame.id {
            can::id::MACHINE_LVDT => 0,
            can::id::MACHINE_PRESSURE_HEAD => 1,
            can::id::MACHINE_PRESSURE_ROD => 2,
            can::id::MACHINE_SWING => 3,
            _ => return Ok(None),
        };
        let decoded = BusFrame::decode(frame)?;
        let counter = decoded.counter();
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
            self.store(&decoded, slot);
            return Err(MachineFrameError::MixedCycle {
                first,
                other: counter,
            });
        }
        self.store(&decoded, slot);
        if self.have != 0b1111 {
            return Ok(None);
        }
        self.have = 0;
        let state = self.assemble();
        state.map(Some)
    }

    fn store(&mut self, f: &BusFrame, slot: usize) {
        match f {
            BusFrame::Lvdt(t) => self.lvdt = t.mv,
            BusFrame::HeadPressure(t) => self.head = t.mv,
            BusFrame::RodPressure(t) => self.rod = t.mv,
            BusFrame::Swing(s) => self.swing = *s,
            _ => return,
        }
        self.have |= 1 << slot;
    }

    fn assemble(&mut self) -> Result<MachineState, MachineFrameError> {
        use crate::Message;
        let s = &self.cfg.sensors;
        let lv = s.lvdt.as_array();
        let cyl = self.cfg.cylinders.as_array();
        let mut m = MachineState::default();
        for i in 0..3 {
            let (Some(l), Some(c)) = (lv.get(i), cyl.get(i)) else {
                continue;
            };
            let stroke = lvdt_stroke_m(l, mv_to_volts(self.lvdt.get(i).copied().unwrap_or(0)));
            let ph = pressure_pa(
                &s.pressure,
                mv_to_volts(self.head.get(i).copied().unwrap_or(0)),
            );
            let pr = pressure_pa(
                &s.pressure,
                mv_to_volts(self.rod.get(i).copied().unwrap_or(0)),
            );
            if let Some(v) = m.stroke_m.get_mut(i) {
                *v = stroke;
            }
            if let Some(v) = m.head_pressure_pa.get_mut(i) {
                *v = ph;
            }
            if let Some(v) = m.rod_pressure_pa.get_mut(i) {
                *v = pr;
            }
            if let Some(v) = m.cylinder_force_n.get_mut(i) {
                *v = cylinder_force_n(c, ph, pr);
            }
        }
        let angle = swing_rad(&s.swing, mv_to_volts(self.swing.encoder_mv));
        m.swing_rad = angle;
        // The rate's time base is the ECU's own clock (ms, wrapping), not the reception time:
        // two cycles drained together arrive microseconds apart, and a difference over that
        // would be nonsense. Without a usable ECU time the reception times are used, but never
        // less than half the 10 ms cycle apart.
        let ecu_ms = self.swing.ecu_time_ms;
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
        m.ecu_status = u32::from(self.swing.ecu_status);
        m.alive_counter = u32::from(self.cycle_counter);
        m.header.source = crate::e2e::SourceId::Hil as u16;
        m.header.sequence = self.sequence;
        m.header.time_of_validity_ns = self.first_rx_ns;
        self.sequence = self.sequence.wrapping_add(1);
        m.validate().map_err(MachineFrameError::Invalid)?;
        Ok(m)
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

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;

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
