//! The simulated machine ECU's side of the J1939 profile (issue 39), the machine the safety
//! core is tested against: its own NAME and address claim, the CxD's address learned from the
//! CxD's Address Claimed (by the CxD's NAME in the machine file, as an OEM's ECU does), the
//! ISO/TS 21815-2 command checked as the ECU must (from the CxD's address, to ours, its CRC,
//! a sequence that is not a repeat), its watchdog (no valid command within
//! `command_timeout_s`: the machine's safe state), and what the machine must obey now
//! ([`Constraint`]). Its swing dynamics under a constraint are [`swing_rate_step`].
//!
//! The machine state, the reply and BJM1 are encoded with ipc-schema's J1939 codecs, so the
//! truth of these tests is the codecs' own hand-checked layouts and the simulator's dynamics,
//! not the safety core.

use ipc_schema::can::RawFrame;
use ipc_schema::j1939::cxd::{CxdCommand, Intervention, Link, RateLimit};
use ipc_schema::j1939::id::{J1939Id, ADDRESS_CLAIMED};
use ipc_schema::j1939::Groups;
use machine_model::config::MachineConfig;

/// What the machine must obey this ECU cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Constraint {
    /// Brake the swing at this deceleration (a stop, or the safe state), rad/s².
    pub stop_decel_rad_s2: Option<f32>,
    /// The swing rate's limit per direction (counter-clockwise, clockwise), rad/s; 0: no motion
    /// that way.
    pub limit_rad_s: [Option<f32>; 2],
    /// Hold the boom, arm and bucket (a stop, or the safe state).
    pub hold_joints: bool,
    /// Joint motion that raises (0) or lowers (1) the linkage prevented.
    pub inhibit_lift: [bool; 2],
    /// Why.
    pub reason: ConstraintReason,
}

/// Why the machine is constrained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConstraintReason {
    /// Free.
    None,
    /// The CxD's command.
    Commanded,
    /// No valid command within the timeout (or the CxD cannot claim an address): the safe
    /// state.
    SafeState,
}

impl Constraint {
    /// No constraint.
    pub const FREE: Self = Self {
        stop_decel_rad_s2: None,
        limit_rad_s: [None; 2],
        hold_joints: false,
        inhibit_lift: [false; 2],
        reason: ConstraintReason::None,
    };

    /// The machine's safe state: brake at `decel`, hold everything.
    pub fn safe_state(decel_rad_s2: f32) -> Self {
        Self {
            stop_decel_rad_s2: Some(decel_rad_s2),
            limit_rad_s: [Some(0.0); 2],
            hold_joints: true,
            inhibit_lift: [true; 2],
            reason: ConstraintReason::SafeState,
        }
    }

    /// What a command asks of the machine (a stop's deceleration capped at the machine's).
    pub fn of(c: &CxdCommand, decel_max_rad_s2: f32) -> Self {
        let lim = |l: RateLimit, inhibit: bool| match (inhibit, l) {
            (true, _) => Some(0.0),
            (false, RateLimit::Unlimited) => None,
            (false, RateLimit::AtMost(r)) => Some(r),
        };
        let stop = c.intervention == Intervention::Stop;
        Self {
            stop_decel_rad_s2: if stop {
                c.stop_decel_rad_s2.map(|a| a.min(decel_max_rad_s2))
            } else {
                None
            },
            limit_rad_s: [
                lim(c.limit_ccw, c.inhibit_ccw),
                lim(c.limit_cw, c.inhibit_cw),
            ],
            hold_joints: stop,
            inhibit_lift: [c.inhibit_raise, c.inhibit_lower],
            reason: ConstraintReason::Commanded,
        }
    }
}

/// The swing rate after `dt_s`: towards the operator's `want_rad_s` at `accel_rad_s2`, within
/// the constraint's per-direction limits; a rate over its direction's limit falls at the
/// machine's deceleration `decel_rad_s2` (the valve closes, the brake acts); a stop brakes to
/// rest at its deceleration whatever the operator wants.
pub fn swing_rate_step(
    rate_rad_s: f32,
    want_rad_s: f32,
    c: &Constraint,
    dt_s: f32,
    accel_rad_s2: f32,
    decel_rad_s2: f32,
) -> f32 {
    let toward = |from: f32, to: f32, step: f32| {
        if (to - from).abs() <= step {
            to
        } else {
            from + step * (to - from).signum()
        }
    };
    if let Some(a) = c.stop_decel_rad_s2 {
        return toward(rate_rad_s, 0.0, a * dt_s);
    }
    let [ccw, cw] = c.limit_rad_s;
    let hi = ccw.unwrap_or(f32::INFINITY).max(0.0);
    let lo = -cw.unwrap_or(f32::INFINITY).max(0.0);
    let want = want_rad_s.clamp(lo, hi);
    if rate_rad_s > hi || rate_rad_s < lo {
        // over a limit: decelerate to it
        let target = rate_rad_s.clamp(lo, hi);
        return toward(rate_rad_s, target, decel_rad_s2 * dt_s);
    }
    toward(rate_rad_s, want, accel_rad_s2 * dt_s)
}

/// Why a command was refused by the ECU.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Its sequence repeats the last accepted one.
    RepeatedSequence,
    /// It failed its decoding (CRC, length, values, source).
    Invalid,
    /// No CxD has claimed an address yet.
    NoCxd,
}

/// What a received frame was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EcuRx {
    /// A valid command, accepted.
    Command(CxdCommand),
    /// Refused.
    Refused(Refusal),
    /// The CxD's address claim: its address learned (0xFE: Cannot Claim).
    CxdClaimed(u8),
    /// Not for the ECU.
    Other,
}

/// The ECU's J1939 side.
#[derive(Debug, Clone)]
pub struct EcuJ1939 {
    groups: Groups,
    cxd_name: u64,
    cxd_address: Option<u8>,
    last_sequence: Option<u8>,
    last_command: Option<(CxdCommand, u64)>,
    timeout_ns: u64,
    decel_max_rad_s2: f32,
    /// Commands refused.
    pub refused: u64,
}

impl EcuJ1939 {
    /// The ECU of `cfg`'s J1939 profile.
    pub fn new(cfg: &MachineConfig) -> Self {
        let j = &cfg.can.j1939;
        Self {
            groups: Groups::from_config(j),
            cxd_name: j.name.raw(),
            cxd_address: None,
            last_sequence: None,
            last_command: None,
            timeout_ns: (f64::from(j.command_timeout_s.max(0.0)) * 1e9) as u64,
            decel_max_rad_s2: cfg.safety.working_area.swing_decel_max_rad_s2,
            refused: 0,
        }
    }

    /// The CxD's address, as its last Address Claimed said.
    pub fn cxd_address(&self) -> Option<u8> {
        self.cxd_address
    }

    /// The last accepted command's sequence (what the reply echoes).
    pub fn accepted_sequence(&self) -> Option<u8> {
        self.last_sequence
    }

    /// One frame from the bus at `now_ns`.
    pub fn on_frame(&mut self, f: &RawFrame, now_ns: u64) -> EcuRx {
        let Ok(id) = J1939Id::of(f) else {
            return EcuRx::Other;
        };
        if id.pgn == ADDRESS_CLAIMED && f.len == 8 && u64::from_le_bytes(f.data) == self.cxd_name {
            self.cxd_address =
                (id.source != ipc_schema::j1939::id::NULL_ADDRESS).then_some(id.source);
            return EcuRx::CxdClaimed(id.source);
        }
        let g = self.groups;
        if id.pgn != g.link.command_pgn || id.destination != g.link.ecu_address {
            return EcuRx::Other;
        }
        let Some(cxd) = self.cxd_address else {
            self.refused += 1;
            return EcuRx::Refused(Refusal::NoCxd);
        };
        let link = Link {
            cxd_address: cxd,
            ..g.link
        };
        match CxdCommand::decode(f, &link) {
            Ok(c) if Some(c.sequence) == self.last_sequence => {
                self.refused += 1;
                EcuRx::Refused(Refusal::RepeatedSequence)
            }
            Ok(c) => {
                self.last_sequence = Some(c.sequence);
                self.last_command = Some((c, now_ns));
                EcuRx::Command(c)
            }
            Err(_) => {
                self.refused += 1;
                EcuRx::Refused(Refusal::Invalid)
            }
        }
    }

    /// What the machine must obey at `now_ns`: the last valid command while it is fresh, else
    /// the safe state.
    pub fn constraint(&self, now_ns: u64) -> Constraint {
        match self.last_command {
            Some((c, t)) if now_ns.saturating_sub(t) <= self.timeout_ns => {
                Constraint::of(&c, self.decel_max_rad_s2)
            }
            _ => Constraint::safe_state(self.decel_max_rad_s2),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_schema::j1939::cxd::RateLimit;

    const MS: u64 = 1_000_000;

    fn cfg() -> MachineConfig {
        let mut c = MachineConfig::thesis_default().expect("machine");
        c.can.profile = machine_model::bus::CanProfile::J1939;
        c
    }

    fn command(sequence: u8, intervention: Intervention) -> CxdCommand {
        CxdCommand {
            sequence,
            intervention,
            brake_hold: 0,
            limit_ccw: RateLimit::AtMost(0.2),
            limit_cw: RateLimit::Unlimited,
            stop_decel_rad_s2: (intervention == Intervention::Stop).then_some(1.5),
            inhibit_ccw: false,
            inhibit_cw: intervention == Intervention::PreventMotion,
            inhibit_raise: false,
            inhibit_lower: false,
            level: 1,
        }
    }

    fn claim(c: &MachineConfig, address: u8) -> RawFrame {
        J1939Id::broadcast(6, ADDRESS_CLAIMED, address)
            .frame(8, c.can.j1939.name.raw().to_le_bytes())
            .expect("claim")
    }

    #[test]
    fn the_ecu_takes_commands_from_the_claimed_cxd_only_and_refuses_repeats() {
        let c = cfg();
        let mut e = EcuJ1939::new(&c);
        let g = Groups::from_config(&c.can.j1939);
        let f = command(1, Intervention::Slow).encode(&g.link).expect("f");
        assert_eq!(e.on_frame(&f, 0), EcuRx::Refused(Refusal::NoCxd));
        assert_eq!(e.on_frame(&claim(&c, 0xA0), 0), EcuRx::CxdClaimed(0xA0));
        assert!(matches!(e.on_frame(&f, MS), EcuRx::Command(_)));
        assert_eq!(
            e.on_frame(&f, 2 * MS),
            EcuRx::Refused(Refusal::RepeatedSequence)
        );
        let mut bad = command(2, Intervention::Slow).encode(&g.link).expect("f");
        bad.data[0] ^= 1;
        assert_eq!(e.on_frame(&bad, 3 * MS), EcuRx::Refused(Refusal::Invalid));
        // the CxD moves to 0x80: its commands from there are taken, from 0xA0 no longer
        assert_eq!(
            e.on_frame(&claim(&c, 0x80), 4 * MS),
            EcuRx::CxdClaimed(0x80)
        );
        let moved = Link {
            cxd_address: 0x80,
            ..g.link
        };
        let f = command(3, Intervention::Slow).encode(&moved).expect("f");
        assert!(matches!(e.on_frame(&f, 5 * MS), EcuRx::Command(_)));
        let old = command(4, Intervention::Slow).encode(&g.link).expect("f");
        assert_eq!(e.on_frame(&old, 6 * MS), EcuRx::Refused(Refusal::Invalid));
        assert_eq!(e.refused, 4);
    }

    #[test]
    fn without_a_fresh_command_the_machine_is_in_its_safe_state() {
        let c = cfg();
        let mut e = EcuJ1939::new(&c);
        let g = Groups::from_config(&c.can.j1939);
        assert_eq!(e.constraint(0).reason, ConstraintReason::SafeState);
        e.on_frame(&claim(&c, 0xA0), 0);
        let f = command(1, Intervention::Slow).encode(&g.link).expect("f");
        e.on_frame(&f, 10 * MS);
        let k = e.constraint(60 * MS);
        assert_eq!(k.reason, ConstraintReason::Commanded);
        assert_eq!(k.limit_rad_s, [Some(0.2), None]);
        // the timeout is the machine file's 50 ms
        let k = e.constraint(61 * MS);
        assert_eq!(k, Constraint::safe_state(1.5));
    }

    /// By hand, dt 10 ms, acceleration 1 rad/s², deceleration 1.5 rad/s²: a rate of 0.5 over a
    /// limit of 0.2 falls by 0.015 a step and reaches 0.2 after 20 steps (0.2 s); a stop brakes
    /// to rest; a prevented direction allows the other.
    #[test]
    fn the_swing_obeys_limits_stops_and_inhibits() {
        let limit = Constraint {
            limit_rad_s: [Some(0.2), None],
            reason: ConstraintReason::Commanded,
            ..Constraint::FREE
        };
        let mut w = 0.5;
        let mut steps = 0;
        while w > 0.2 + 1e-6 {
            w = swing_rate_step(w, 0.5, &limit, 0.01, 1.0, 1.5);
            steps += 1;
        }
        assert_eq!(steps, 20);
        // held at the limit while the operator still wants 0.5
        assert!((swing_rate_step(w, 0.5, &limit, 0.01, 1.0, 1.5) - 0.2).abs() < 1e-6);
        // the other way is free
        assert!((swing_rate_step(0.0, -0.5, &limit, 0.01, 1.0, 1.5) + 0.01).abs() < 1e-6);
        let stop = Constraint::safe_state(1.5);
        let mut w = 0.3;
        for _ in 0..20 {
            w = swing_rate_step(w, 0.5, &stop, 0.01, 1.0, 1.5);
        }
        assert!(
            w.abs() < 1e-6,
            "0.3 rad/s stops within 0.2 s at 1.5 rad/s²: {w}"
        );
        assert_eq!(
            swing_rate_step(w, 0.5, &stop, 0.01, 1.0, 1.5),
            0.0,
            "and stays at rest"
        );
        let inhibit_ccw = Constraint::of(
            &CxdCommand {
                inhibit_ccw: true,
                inhibit_cw: false,
                limit_ccw: RateLimit::AtMost(0.0),
                ..command(1, Intervention::PreventMotion)
            },
            1.5,
        );
        assert_eq!(swing_rate_step(0.0, 0.5, &inhibit_ccw, 0.01, 1.0, 1.5), 0.0);
        assert!(swing_rate_step(0.0, -0.5, &inhibit_ccw, 0.01, 1.0, 1.5) < 0.0);
    }
}
