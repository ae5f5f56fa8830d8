//! Raw transducer readings → physical values, in one place (thesis eq. 3-1, 3-2), and the
//! assembly of one ECU cycle's CAN frames into a [`MachineState`]. The inverse conversions are
//! here too, for hil's ECU simulator, so that both directions share one calibration.

use crate::can::{self, BusFrame, CanDecodeError, CounterStatus, RawFrame};
use crate::config::{CylinderCal, LvdtCal, MachineConfig, PressureCal, SwingCal};
use crate::msg::MachineState;

const BAR_TO_PA: f32 = 1.0e5;

/// Cylinder stroke from the LVDT voltage, eq. (3-1): `stroke = stroke_max / (V2 − V1) · V_c`.
/// The thesis measures `V_c` from the retracted end (V1 = 0 V on its LVDTs); for a sensor with
/// an offset we use `V_c − V1`, which is the same when V1 = 0. Clamped to `0..=stroke_max`
/// only within 1 % of the ends (ADC noise); beyond that the reading is a sensor fault and NaN
/// is returned so that validation refuses it.
pub fn lvdt_stroke_m(cal: &LvdtCal, volts: f32) -> f32 {
    let s = cal.stroke_max_m / (cal.v_max - cal.v_min) * (volts - cal.v_min);
    clamp_near(s, 0.0, cal.stroke_max_m)
}

/// Inverse of [`lvdt_stroke_m`], V.
pub fn lvdt_volts(cal: &LvdtCal, stroke_m: f32) -> f32 {
    cal.v_min + stroke_m / cal.stroke_max_m * (cal.v_max - cal.v_min)
}

/// Pressure from a transmitter voltage (linear, 0-10 V → 0-600 bar), Pa.
pub fn pressure_pa(cal: &PressureCal, volts: f32) -> f32 {
    let p = (volts - cal.v_min) / (cal.v_max - cal.v_min) * cal.p_max_bar * BAR_TO_PA;
    clamp_near(p, 0.0, cal.p_max_bar * BAR_TO_PA)
}

/// Inverse of [`pressure_pa`], V.
pub fn pressure_volts(cal: &PressureCal, p_pa: f32) -> f32 {
    cal.v_min + p_pa / (cal.p_max_bar * BAR_TO_PA) * (cal.v_max - cal.v_min)
}

/// Net cylinder force, eq. (3-2): `F_cyl = P_H·A_H − P_R·A_R`, N (positive pushes the rod out).
pub fn cylinder_force_n(cyl: &CylinderCal, head_pa: f32, rod_pa: f32) -> f32 {
    head_pa * cyl.head_area_m2 - rod_pa * cyl.rod_area_m2
}

/// Swing angle from the encoder voltage (linear, 0.5-4.5 V over 360°), rad in 0..2π.
pub fn swing_rad(cal: &SwingCal, volts: f32) -> f32 {
    let deg = (volts - cal.v_min) / (cal.v_max - cal.v_min) * cal.range_deg - cal.offset_deg;
    let r = rem_euclid(deg.to_radians(), core::f32::consts::TAU);
    // rem_euclid can round up to exactly TAU
    if r >= core::f32::consts::TAU {
        0.0
    } else {
        r
    }
}

/// Inverse of [`swing_rad`], V.
pub fn swing_volts(cal: &SwingCal, angle_rad: f32) -> f32 {
    let deg = rem_euclid(angle_rad.to_degrees() + cal.offset_deg, cal.range_deg);
    cal.v_min + deg / cal.range_deg * (cal.v_max - cal.v_min)
}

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

/// `a mod b` in `0..b` (no_std has no `f32::rem_euclid`).
fn rem_euclid(a: f32, b: f32) -> f32 {
    a - b * libm::floorf(a / b)
}

fn clamp_near(v: f32, lo: f32, hi: f32) -> f32 {
    let tol = (hi - lo) * 0.01;
    if v < lo - tol || v > hi + tol || v.is_nan() {
        f32::NAN
    } else {
        v.clamp(lo, hi)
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
    fn eq_3_1_hand_worked() {
        let c = cfg();
        // 0.5 m / (5 V − 0 V) × 2.5 V = 0.25 m
        assert!((lvdt_stroke_m(&c.sensors.lvdt.boom, 2.5) - 0.25).abs() < 1e-6);
        assert!(
            lvdt_stroke_m(&c.sensors.lvdt.boom, 5.5).is_nan(),
            "beyond the sensor: fault"
        );
    }

    #[test]
    fn eq_3_2_hand_worked() {
        let c = cfg();
        // boom: bore 50 mm, rod 30 mm → A_H = 1.9635e-3 m², A_R = 1.2566e-3 m²
        // 100 bar head, 20 bar rod → 19 635 N − 2 513 N = 17 122 N
        let f = cylinder_force_n(&c.cylinders.boom, 100e5, 20e5);
        assert!((f - 17_122.0).abs() < 2.0, "{f}");
        // 5 V on the transmitter is 300 bar
        assert!((pressure_pa(&c.sensors.pressure, 5.0) - 300e5).abs() < 1.0);
    }

    #[test]
    fn swing_hand_worked() {
        let c = cfg();
        // 2.5 V is half of 0.5..4.5 V → 180°
        assert!((swing_rad(&c.sensors.swing, 2.5) - core::f32::consts::PI).abs() < 1e-5);
        let v = swing_volts(&c.sensors.swing, 1.0);
        assert!((swing_rad(&c.sensors.swing, v) - 1.0).abs() < 1e-5);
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
