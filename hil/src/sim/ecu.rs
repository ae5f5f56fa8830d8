//! The simulated machine ECU: every 10 ms it sends the four machine-state frames of the
//! project's DBC (LVDT, head and rod pressures as transmitter voltages, swing encoder with the
//! ECU status), with transducer noise; it receives the safety core's brake commands and
//! heartbeats, checks their CRC and alive counters, and runs its own watchdog: no valid
//! heartbeat or brake command for [`WATCHDOG_MS`] → it brakes by itself at the maximum
//! deceleration. It releases only after [`RELEASE_AFTER_HEARTBEATS`] consecutive valid
//! heartbeats with a fresh "no brake" command (so a restarting safety core cannot release the
//! brake with its first frame).

use super::machine::MachineNow;
use ipc_schema::can::{
    ecu_status, AliveCounter, BrakeCommand, BusFrame, CounterStatus, RawFrame, SwingFrame, Triple,
};
use ipc_schema::convert::volts_to_mv;
use machine_model::calibration::{lvdt_volts, pressure_volts, swing_volts};
use machine_model::config::MachineConfig;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// Heartbeat watchdog, ms (the ECU brakes when the safety core is silent this long).
pub const WATCHDOG_MS: u64 = 50;
/// Consecutive valid heartbeats needed to release the watchdog brake.
pub const RELEASE_AFTER_HEARTBEATS: u32 = 3;
/// Transducer noise σ, mV: LVDT, pressure, swing encoder (ASSUMPTION: typical analogue noise
/// after the ECU's filtering).
pub const NOISE_MV: [f32; 3] = [1.5, 8.0, 1.0];

/// What a received frame was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received {
    /// A valid brake command.
    Brake(BrakeCommand),
    /// A valid heartbeat.
    Heartbeat,
    /// A safety frame refused (CRC, range, counter), with its reason.
    Refused(&'static str),
    /// Not for the ECU.
    Other,
}

/// Why the ECU brakes now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BrakeReason {
    /// The safety core commands it.
    Commanded,
    /// The watchdog tripped.
    Watchdog,
}

/// The ECU.
#[derive(Debug)]
pub struct Ecu {
    cfg: MachineConfig,
    counter: u8,
    hb_counter: AliveCounter,
    brake_counter: AliveCounter,
    last_hb_ns: Option<u64>,
    last_brake_ns: Option<u64>,
    last_brake: Option<BrakeCommand>,
    good_heartbeats: u32,
    tripped: bool,
    /// Times the watchdog tripped.
    pub watchdog_trips: u64,
    /// Each trip: since when the bus was silent (the older of the last valid heartbeat and the
    /// last valid brake command) and when it tripped, ns.
    pub trips_ns: Vec<(u64, u64)>,
    rng: rand::rngs::StdRng,
    noise: [Normal<f32>; 3],
    /// Fault injection: the alive counter stops advancing (every cycle repeats it).
    pub counter_frozen: bool,
    /// Fault injection: the boom LVDT reads 0 V (a broken wire).
    pub boom_lvdt_broken: bool,
}

impl Ecu {
    /// An ECU for this machine; `seed` makes the noise repeatable.
    pub fn new(cfg: &MachineConfig, seed: u64) -> Self {
        let n =
            |s: f32| Normal::new(0.0, s).unwrap_or_else(|_| Normal::new(0.0, 1.0).expect("σ=1"));
        Self {
            cfg: *cfg,
            counter: 0,
            hb_counter: AliveCounter::new(1),
            brake_counter: AliveCounter::new(1),
            last_hb_ns: None,
            last_brake_ns: None,
            last_brake: None,
            good_heartbeats: 0,
            tripped: true,
            watchdog_trips: 0,
            trips_ns: Vec::new(),
            rng: rand::rngs::StdRng::seed_from_u64(seed),
            noise: [n(NOISE_MV[0]), n(NOISE_MV[1]), n(NOISE_MV[2])],
            counter_frozen: false,
            boom_lvdt_broken: false,
        }
    }

    /// One frame from the bus at `now_ns`. The watchdog is evaluated first, so that a silence
    /// longer than [`WATCHDOG_MS`] trips it even when the next heartbeat arrives between two
    /// ECU cycles.
    pub fn on_frame(&mut self, f: &RawFrame, now_ns: u64) -> Received {
        self.watchdog(now_ns);
        match BusFrame::decode(f) {
            Ok(BusFrame::Heartbeat(h)) => match self.hb_counter.check(h.counter) {
                CounterStatus::Ok | CounterStatus::OkSomeLost { .. } => {
                    self.last_hb_ns = Some(now_ns);
                    self.good_heartbeats = self.good_heartbeats.saturating_add(1);
                    Received::Heartbeat
                }
                _ => {
                    self.good_heartbeats = 0;
                    Received::Refused("heartbeat alive counter out of sequence")
                }
            },
            Ok(BusFrame::Brake(b)) => match self.brake_counter.check(b.counter) {
                CounterStatus::Ok | CounterStatus::OkSomeLost { .. } => {
                    self.last_brake_ns = Some(now_ns);
                    self.last_brake = Some(b);
                    Received::Brake(b)
                }
                _ => Received::Refused("brake command alive counter out of sequence"),
            },
            Ok(_) => Received::Other,
            Err(_)
                if matches!(
                    f.id,
                    ipc_schema::can::id::BRAKE_COMMAND | ipc_schema::can::id::SAFETY_HEARTBEAT
                ) =>
            {
                self.good_heartbeats = 0;
                Received::Refused("safety frame failed CRC, length or range check")
            }
            Err(_) => Received::Other,
        }
    }

    /// Runs the watchdog at `now_ns` and says whether and why the swing brake is applied, and
    /// at what deceleration (rad/s²).
    pub fn brake(&mut self, now_ns: u64) -> Option<(BrakeReason, f32)> {
        self.watchdog(now_ns);
        let max = self.cfg.safety.working_area.swing_decel_max_rad_s2;
        if self.tripped {
            return Some((BrakeReason::Watchdog, max));
        }
        match self.last_brake {
            Some(b) if b.brake => Some((
                BrakeReason::Commanded,
                (f32::from(b.decel_mrad_s2) * 1e-3).min(max),
            )),
            _ => None,
        }
    }

    /// Trips (or releases) the watchdog at `now_ns`.
    fn watchdog(&mut self, now_ns: u64) {
        let fresh =
            |t: Option<u64>| t.is_some_and(|t| now_ns.saturating_sub(t) <= WATCHDOG_MS * 1_000_000);
        let alive = fresh(self.last_hb_ns) && fresh(self.last_brake_ns);
        if !alive {
            if !self.tripped {
                self.tripped = true;
                self.watchdog_trips += 1;
                let since = self
                    .last_hb_ns
                    .unwrap_or(0)
                    .min(self.last_brake_ns.unwrap_or(0));
                self.trips_ns.push((since, now_ns));
            }
            self.good_heartbeats = 0;
        } else if self.tripped && self.good_heartbeats >= RELEASE_AFTER_HEARTBEATS {
            self.tripped = false;
        }
    }

    /// Whether the watchdog holds the brake.
    pub fn tripped(&self) -> bool {
        self.tripped
    }

    /// The four machine-state frames of this cycle, with noise.
    pub fn frames(
        &mut self,
        m: &MachineNow,
        brake: Option<BrakeReason>,
        now_ns: u64,
    ) -> [RawFrame; 4] {
        let s = &self.cfg.sensors;
        let lv = s.lvdt.as_array();
        let mut noisy = |v: f32, k: usize, lo: u16, hi: u16| -> u16 {
            let mv = volts_to_mv(v) as f32 + self.noise[k].sample(&mut self.rng);
            (mv.round().max(0.0) as u16).clamp(lo, hi)
        };
        let c = self.counter;
        if !self.counter_frozen {
            self.counter = (self.counter + 1) & 0x0F;
        }
        let mut lvdt = [0u16; 3];
        let mut head = [0u16; 3];
        let mut rod = [0u16; 3];
        for j in 0..3 {
            lvdt[j] = noisy(
                lvdt_volts(&lv[j], m.stroke_m[j]),
                0,
                0,
                ipc_schema::can::LVDT_MAX_MV,
            );
            head[j] = noisy(
                pressure_volts(&s.pressure, m.head_pa[j]),
                1,
                0,
                ipc_schema::can::PRESSURE_MAX_MV,
            );
            rod[j] = noisy(
                pressure_volts(&s.pressure, m.rod_pa[j]),
                1,
                0,
                ipc_schema::can::PRESSURE_MAX_MV,
            );
        }
        if self.boom_lvdt_broken {
            lvdt[0] = 0;
        }
        let enc = noisy(
            swing_volts(&s.swing, m.swing_rad),
            2,
            ipc_schema::can::SWING_MIN_MV,
            ipc_schema::can::SWING_MAX_MV,
        );
        let mut status = 0u8;
        if brake.is_some() {
            status |= ecu_status::BRAKE_APPLIED;
        }
        if self.tripped {
            status |= ecu_status::WATCHDOG_TRIPPED;
        }
        [
            BusFrame::Lvdt(Triple {
                counter: c,
                mv: lvdt,
            })
            .encode(),
            BusFrame::HeadPressure(Triple {
                counter: c,
                mv: head,
            })
            .encode(),
            BusFrame::RodPressure(Triple {
                counter: c,
                mv: rod,
            })
            .encode(),
            BusFrame::Swing(SwingFrame {
                counter: c,
                encoder_mv: enc,
                ecu_status: status,
                ecu_time_ms: ((now_ns / 1_000_000) & 0xFFFF) as u16,
            })
            .encode(),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use crate::sim::machine::MachineSim;
    use crate::sim::scene::Scene;
    use ipc_schema::can::SafetyHeartbeat;
    use ipc_schema::convert::MachineStateDecoder;

    const MS: u64 = 1_000_000;

    fn setup() -> (MachineConfig, MachineSim) {
        let cfg = MachineConfig::thesis_default().expect("cfg");
        let s = Scenario::parse("name='t'\ndescription='t'\nduration_s=1\n", "t").expect("s");
        (cfg, MachineSim::new(&cfg, &s.machine).expect("m"))
    }

    #[test]
    fn frames_decode_to_the_simulated_state() {
        let (cfg, mut m) = setup();
        let s = Scenario::parse("name='t'\ndescription='t'\nduration_s=1\n", "t").expect("s");
        let mut scene = Scene::new(&s);
        let mut ecu = Ecu::new(&cfg, 7);
        let mut dec = MachineStateDecoder::new(cfg, 1);
        let mut got = None;
        for i in 0..5u64 {
            let now = m.step(0.01, None, &mut scene).to_owned();
            for f in ecu.frames(&now, None, i * 10 * MS) {
                if let Some(st) = dec.push(&f, i * 10 * MS).expect("valid frames") {
                    got = Some((st, now));
                }
            }
        }
        let (st, now) = got.expect("a complete cycle");
        for j in 0..3 {
            assert!(
                (st.stroke_m[j] - now.stroke_m[j]).abs() < 0.001,
                "{st:?} {now:?}"
            );
            assert!((st.head_pressure_pa[j] - now.head_pa[j]).abs() < 0.5e5);
        }
        assert!(wrap(st.swing_rad - now.swing_rad).abs() < 0.01);
    }

    fn wrap(a: f32) -> f32 {
        machine_model::math::wrap_pi(a)
    }

    fn hb(counter: u8) -> RawFrame {
        BusFrame::Heartbeat(SafetyHeartbeat {
            counter,
            state: 1,
            cycle: 0,
        })
        .encode()
    }

    fn brake(counter: u8, on: bool) -> RawFrame {
        BusFrame::Brake(BrakeCommand {
            counter,
            level: 0,
            brake: on,
            brake_hold: 0,
            decel_mrad_s2: 1500,
            fault_reasons: 0,
            cycle: 0,
        })
        .encode()
    }

    #[test]
    fn watchdog_brakes_after_50_ms_of_silence_and_releases_on_heartbeats() {
        let cfg = MachineConfig::thesis_default().expect("cfg");
        let mut ecu = Ecu::new(&cfg, 1);
        // starts braked: nobody has said anything yet
        assert_eq!(ecu.brake(0).map(|b| b.0), Some(BrakeReason::Watchdog));
        let mut t = 0;
        for c in 0..5u8 {
            t = u64::from(c) * 10 * MS;
            ecu.on_frame(&hb(c), t);
            ecu.on_frame(&brake(c, false), t);
        }
        assert_eq!(ecu.brake(t), None, "released after valid heartbeats");
        // silence: still released at 50 ms, braked just after
        assert_eq!(ecu.brake(t + 50 * MS), None);
        assert_eq!(
            ecu.brake(t + 51 * MS).map(|b| b.0),
            Some(BrakeReason::Watchdog)
        );
        assert_eq!(ecu.watchdog_trips, 1);
        // a heartbeat arriving 51 ms after the last one trips the watchdog on arrival, even
        // though no ECU cycle ran in between
        let t2 = t + 200 * MS;
        for c in 0..5u8 {
            ecu.on_frame(&hb(c + 6), t2 + u64::from(c) * 10 * MS);
            ecu.on_frame(&brake(c + 6, false), t2 + u64::from(c) * 10 * MS);
        }
        assert_eq!(ecu.brake(t2 + 40 * MS), None);
        let before = ecu.watchdog_trips;
        ecu.on_frame(&hb(11), t2 + 40 * MS + 51 * MS);
        assert_eq!(ecu.watchdog_trips, before + 1);
        assert_eq!(
            ecu.brake(t2 + 92 * MS).map(|b| b.0),
            Some(BrakeReason::Watchdog)
        );
        // a corrupted heartbeat does not count
        let mut bad = hb(5);
        bad.data[7] ^= 0x5A;
        assert!(matches!(
            ecu.on_frame(&bad, t + 60 * MS),
            Received::Refused(_)
        ));
    }

    #[test]
    fn commanded_brake_uses_the_commanded_deceleration() {
        let cfg = MachineConfig::thesis_default().expect("cfg");
        let mut ecu = Ecu::new(&cfg, 1);
        for c in 0..4u8 {
            ecu.on_frame(&hb(c), u64::from(c) * MS);
            ecu.on_frame(&brake(c, c == 3), u64::from(c) * MS);
        }
        let b = ecu.brake(4 * MS).expect("brake");
        assert_eq!(b.0, BrakeReason::Commanded);
        assert!((b.1 - 1.5).abs() < 1e-6);
    }
}
