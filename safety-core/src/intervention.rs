//! The graded intervention (ISO 21815-1 and -3: warn, slow down, stop, prevent motion, then
//! reactivation) on top of the thesis' levels (eq. 4-15..4-22, [`crate::decision`]), which stay
//! the core of the decision: the level says how bad, this module says what the machine is asked
//! to do about it, per swing direction. The rules:
//!
//! 1. **EMERGENCY stops** the swing at the brake's deceleration (as the native profile's brake
//!    does) while it moves. A fault, or inputs still settling, stops it and prevents motion
//!    both ways (everything doubtful resolves to BRAKE).
//! 2. **Prevent motion is per direction.** Once the swing stands (below
//!    `standstill_rate_rad_s`) and the level is EMERGENCY for a hazard (its hold, or a restart
//!    found unsafe), a start *towards* the hazard is prevented, a start away from it is not:
//!    the directions inhibited are those in which a track rates EMERGENCY now, those in which
//!    the restart test ([`crate::indices::restart_indices`]) fails, and those held since the
//!    stop; until the level leaves EMERGENCY by [`crate::decision::BrakeRelease`]'s rule.
//! 3. **WARNING slows the swing**, per direction: the limit is the rate from which, after the
//!    response time (`response_time_s`) at that rate, the brake (`swing_decel_max_rad_s2`, α)
//!    still stops the swing short of every rated track's clearance less its margin (c − c_sm,
//!    eq. 4-17, 4-21) on that side: with D = c − c_sm and range r, the arc
//!    `r·(ω·t_r + ω²/2α) ≤ D`, so `ω ≤ α·(√(t_r² + 2D/(α·r)) − t_r)` ([`stoppable_rate`]). A
//!    WARNING whose limits do not bind (above the top rate) only warns.
//! 4. **Operator intent.** Where the machine reports the operator's lever, a lever pushed
//!    towards a track that a start at the commanded rate would rate EMERGENCY is refused
//!    before the swing starts: motion that way is prevented, at the level the tracks have
//!    (a start that never happened is no EMERGENCY).
//! 5. **Reactivation** needs the lever back at neutral (from the machine's reply) after a stop
//!    or a prevent-motion: until then the last inhibits stand, even once the level is lower.
//!    Without a lever on the bus (the native profile) the lever counts as at neutral.
//! 6. **The keyed override** (ISO/TS 21815-2 §6, the reply's override switch): a key-on turns
//!    every stop and prevent-motion into the creep-speed limit (`creep_rate_rad_s`) that way,
//!    for at most `override_max_s`; then it ends by itself and needs the key off and on again.
//!    Each start and end is an [`Event`], counted, in the status and on the bus: it never acts
//!    silently.
//!
//! Index 0 of every per-direction pair is counter-clockwise (towards + swing), 1 clockwise.

pub use ipc_schema::j1939::cxd::{Event, Intervention as Kind};
use ipc_schema::msg::{BrakeHold, SafetyLevel};
use machine_model::intervention::InterventionParams;

/// Counter-clockwise (+ swing) and clockwise (− swing).
pub type PerDirection<T> = [T; 2];

/// The direction index of an angle or a rate: 0 for ≥ 0 (counter-clockwise), 1 below.
pub fn direction_of(v: f32) -> usize {
    usize::from(v < 0.0)
}

/// What the tracks say per direction, for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hazards {
    /// WARNING's limit per direction, rad/s (+inf: no rated track that way).
    pub stoppable_rad_s: PerDirection<f32>,
    /// A restart from rest that way would rate EMERGENCY.
    pub restart_blocked: PerDirection<bool>,
    /// A track that way rates EMERGENCY in this cycle.
    pub emergency: PerDirection<bool>,
    /// The operator's lever pushes that way towards a track a start would rate EMERGENCY.
    pub intent_refused: PerDirection<bool>,
}

impl Default for Hazards {
    fn default() -> Self {
        Self {
            stoppable_rad_s: [f32::INFINITY; 2],
            restart_blocked: [false; 2],
            emergency: [false; 2],
            intent_refused: [false; 2],
        }
    }
}

/// The machine's side of the interface, as the last valid reply said it (None on the native
/// profile, which has no reply).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MachineSide {
    /// The operator's swing lever is at neutral.
    pub lever_neutral: bool,
    /// The keyed override switch is on.
    pub override_switch: bool,
}

/// What the machine is asked to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The grade.
    pub kind: Kind,
    /// The swing-rate limit per direction, rad/s (None: no limit).
    pub limit_rad_s: PerDirection<Option<f32>>,
    /// The deceleration of a stop, rad/s² (None: not a stop).
    pub stop_decel_rad_s2: Option<f32>,
    /// Swing motion prevented per direction.
    pub inhibit: PerDirection<bool>,
    /// Boom and arm motion that raises (index 0) or lowers (1) the linkage prevented.
    pub inhibit_lift: [bool; 2],
}

impl Command {
    /// Nothing asked.
    pub const NONE: Self = Self {
        kind: Kind::None,
        limit_rad_s: [None; 2],
        stop_decel_rad_s2: None,
        inhibit: [false; 2],
        inhibit_lift: [false; 2],
    };

    /// Whether the command holds the machine (a stop or a prevent-motion): what reactivation
    /// follows.
    pub fn holds(&self) -> bool {
        matches!(self.kind, Kind::Stop | Kind::PreventMotion)
    }
}

/// WARNING's swing-rate limit for one track (rule 3): the rate from which, after
/// `response_s` at that rate, deceleration `decel_rad_s2` stops the swing within
/// `allowed_m` of arc at range `range_m`; 0 when nothing is allowed.
pub fn stoppable_rate(allowed_m: f32, range_m: f32, decel_rad_s2: f32, response_s: f32) -> f32 {
    if !(allowed_m > 0.0 && range_m > 0.0 && decel_rad_s2 > 0.0) {
        return 0.0;
    }
    let t = response_s.max(0.0);
    let a = decel_rad_s2;
    a * (libm::sqrtf(t * t + 2.0 * allowed_m / (a * range_m)) - t)
}

/// The override's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OverrideState {
    /// Active since (ns).
    pub active_since_ns: Option<u64>,
    /// It ran out: the key must go off and on again.
    pub expired: bool,
    switch_was_on: bool,
}

/// Events so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Events {
    /// The last one.
    pub last: Event,
    /// How many, wrapping.
    pub count: u8,
}

/// The grading's state: the override, the reactivation latch and the directions held since a
/// stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grader {
    cfg: InterventionParams,
    decel_rad_s2: f32,
    rate_max_rad_s: f32,
    override_state: OverrideState,
    held: PerDirection<bool>,
    awaiting_neutral: bool,
    last: Command,
    events: Events,
}

impl Grader {
    /// A grader for the machine (`decel_rad_s2`: the brake's; `rate_max_rad_s`: the swing's
    /// top rate).
    pub fn new(cfg: InterventionParams, decel_rad_s2: f32, rate_max_rad_s: f32) -> Self {
        Self {
            cfg,
            decel_rad_s2,
            rate_max_rad_s,
            override_state: OverrideState::default(),
            held: [false; 2],
            awaiting_neutral: false,
            last: Command::NONE,
            events: Events {
                last: Event::None,
                count: 0,
            },
        }
    }

    /// The override's state.
    pub fn override_state(&self) -> OverrideState {
        self.override_state
    }

    /// The events so far.
    pub fn events(&self) -> Events {
        self.events
    }

    /// The last command.
    pub fn last(&self) -> Command {
        self.last
    }

    /// After a stop or a prevent-motion, the grading waits for the lever at neutral.
    pub fn awaiting_neutral(&self) -> bool {
        self.awaiting_neutral
    }

    /// Records an event that happened outside the grading (an address change).
    pub fn note(&mut self, e: Event) {
        self.event(e);
    }

    fn event(&mut self, e: Event) {
        self.events.last = e;
        self.events.count = self.events.count.wrapping_add(1);
    }

    /// The command of a cycle at `now_ns`: the level and why it is held, the tracks' hazards,
    /// the swing's rate, and the machine's side (None: the native profile).
    pub fn grade(
        &mut self,
        level: SafetyLevel,
        hold: BrakeHold,
        hazards: &Hazards,
        swing_rate_rad_s: f32,
        machine: Option<MachineSide>,
        now_ns: u64,
    ) -> Command {
        self.track_override(machine, now_ns);
        let base = self.base(level, hold, hazards, swing_rate_rad_s);
        let reactivated = self.reactivation(base, machine);
        let cmd = self.apply_override(reactivated);
        if cmd.kind == Kind::Stop && self.last.kind != Kind::Stop {
            self.event(Event::Stop);
        }
        if hazards.intent_refused != [false; 2]
            && hazards.intent_refused != self.last_refused(hazards)
        {
            self.event(Event::IntentRefused);
        }
        self.last = cmd;
        cmd
    }

    /// Whether the last command already prevented every direction now refused (an intent
    /// refusal is an event once, not every cycle).
    fn last_refused(&self, hazards: &Hazards) -> PerDirection<bool> {
        let l = self.last.inhibit;
        [
            l[0] && hazards.intent_refused[0],
            l[1] && hazards.intent_refused[1],
        ]
    }

    /// Rules 1-4.
    fn base(
        &mut self,
        level: SafetyLevel,
        hold: BrakeHold,
        hazards: &Hazards,
        swing_rate_rad_s: f32,
    ) -> Command {
        let moving = swing_rate_rad_s.abs() > self.cfg.standstill_rate_rad_s;
        let or = |a: PerDirection<bool>, b: PerDirection<bool>| [a[0] || b[0], a[1] || b[1]];
        if level != SafetyLevel::Emergency {
            self.held = [false; 2];
        }
        match (level, hold) {
            (SafetyLevel::Emergency, BrakeHold::Fault | BrakeHold::InputsSettling) => Command {
                kind: Kind::Stop,
                stop_decel_rad_s2: Some(self.decel_rad_s2),
                limit_rad_s: [Some(0.0); 2],
                inhibit: [true; 2],
                inhibit_lift: [true; 2],
            },
            (SafetyLevel::Emergency, _) => {
                let mut dirs = or(or(hazards.emergency, hazards.restart_blocked), self.held);
                if dirs == [false; 2] {
                    // a hazard's hold with no direction known yet: both, until one is
                    dirs = [true; 2];
                }
                self.held = dirs;
                let stop = moving;
                Command {
                    kind: if stop {
                        Kind::Stop
                    } else {
                        Kind::PreventMotion
                    },
                    stop_decel_rad_s2: stop.then_some(self.decel_rad_s2),
                    limit_rad_s: dirs.map(|d| d.then_some(0.0)),
                    inhibit: dirs,
                    inhibit_lift: [stop; 2],
                }
            }
            (level, _) => self.slow_or_warn(level, hazards),
        }
    }

    /// WARNING's limits (rule 3) and the refused intent (rule 4), below EMERGENCY.
    fn slow_or_warn(&self, level: SafetyLevel, hazards: &Hazards) -> Command {
        let refused = hazards.intent_refused;
        let mut limit = [None; 2];
        if level == SafetyLevel::Warning {
            for (l, s) in limit.iter_mut().zip(hazards.stoppable_rad_s) {
                if s < self.rate_max_rad_s {
                    *l = Some(s.max(0.0));
                }
            }
        }
        for (l, r) in limit.iter_mut().zip(refused) {
            if r {
                *l = Some(0.0);
            }
        }
        let kind = if refused != [false; 2] {
            Kind::PreventMotion
        } else if limit != [None; 2] {
            Kind::Slow
        } else if level == SafetyLevel::Warning {
            Kind::Warn
        } else {
            Kind::None
        };
        Command {
            kind,
            limit_rad_s: limit,
            stop_decel_rad_s2: None,
            inhibit: refused,
            inhibit_lift: [false; 2],
        }
    }

    /// Rule 5: after a stop or a prevent-motion, a weaker command waits for the lever at
    /// neutral; the last inhibits stand meanwhile.
    fn reactivation(&mut self, base: Command, machine: Option<MachineSide>) -> Command {
        let neutral = machine.is_none_or(|m| m.lever_neutral);
        if base.holds() {
            self.awaiting_neutral = true;
            return base;
        }
        if self.awaiting_neutral && !neutral {
            // the last command's inhibits (`held` was cleared with the level already)
            let last = self.last;
            return Command {
                kind: Kind::PreventMotion,
                stop_decel_rad_s2: None,
                limit_rad_s: [
                    if last.inhibit[0] {
                        Some(0.0)
                    } else {
                        base.limit_rad_s[0]
                    },
                    if last.inhibit[1] {
                        Some(0.0)
                    } else {
                        base.limit_rad_s[1]
                    },
                ],
                inhibit: [
                    last.inhibit[0] || base.inhibit[0],
                    last.inhibit[1] || base.inhibit[1],
                ],
                inhibit_lift: [false; 2],
            };
        }
        self.awaiting_neutral = false;
        base
    }

    /// Rule 6's state: key-on starts it, key-off or its time ends it.
    fn track_override(&mut self, machine: Option<MachineSide>, now_ns: u64) {
        let on = machine.is_some_and(|m| m.override_switch);
        let max_ns = (f64::from(self.cfg.override_max_s.max(0.0)) * 1.0e9) as u64;
        let s = self.override_state;
        let rising = on && !s.switch_was_on;
        self.override_state.switch_was_on = on;
        match s.active_since_ns {
            Some(t) if !on || now_ns.saturating_sub(t) >= max_ns => {
                self.override_state.active_since_ns = None;
                self.override_state.expired = on;
                self.event(Event::OverrideEnd);
            }
            Some(_) => {}
            None if rising => {
                self.override_state.active_since_ns = Some(now_ns);
                self.override_state.expired = false;
                self.event(Event::OverrideStart);
            }
            None => {
                if !on {
                    self.override_state.expired = false;
                }
            }
        }
    }

    /// Rule 6: while the override is active, a stop or a prevent-motion becomes the creep
    /// speed in the directions it would have held.
    fn apply_override(&self, cmd: Command) -> Command {
        if self.override_state.active_since_ns.is_none() || !cmd.holds() {
            return cmd;
        }
        let creep = self.cfg.creep_rate_rad_s;
        Command {
            kind: Kind::Slow,
            limit_rad_s: cmd.inhibit.map(|i| i.then_some(creep)),
            stop_decel_rad_s2: None,
            inhibit: [false; 2],
            inhibit_lift: [false; 2],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn grader() -> Grader {
        Grader::new(InterventionParams::default(), 1.5, 1.0)
    }

    fn hazards() -> Hazards {
        Hazards::default()
    }

    /// By hand: D = 1 m at r = 4 m, α = 1.5 rad/s², t_r = 0.1 s:
    /// ω = 1.5·(√(0.01 + 2·1/(1.5·4)) − 0.1) = 1.5·(√0.34333 − 0.1) = 1.5·0.48594 = 0.72891;
    /// check: 4·(0.72891·0.1 + 0.72891²/3) = 4·(0.072891 + 0.177107) = 1.0000 m.
    #[test]
    fn the_slow_down_limit_stops_within_the_clearance() {
        let w = stoppable_rate(1.0, 4.0, 1.5, 0.1);
        assert!((w - 0.72891).abs() < 1e-4, "{w}");
        let arc = 4.0 * (w * 0.1 + w * w / 3.0);
        assert!((arc - 1.0).abs() < 1e-4, "{arc}");
        assert_eq!(
            stoppable_rate(-0.2, 4.0, 1.5, 0.1),
            0.0,
            "inside the margin"
        );
        assert_eq!(stoppable_rate(f32::NAN, 4.0, 1.5, 0.1), 0.0);
    }

    #[test]
    fn warning_slows_only_the_direction_of_the_track() {
        let mut g = grader();
        let h = Hazards {
            stoppable_rad_s: [0.4, f32::INFINITY],
            ..hazards()
        };
        let c = g.grade(SafetyLevel::Warning, BrakeHold::None, &h, 0.3, None, 0);
        assert_eq!(c.kind, Kind::Slow);
        assert_eq!(c.limit_rad_s, [Some(0.4), None]);
        assert_eq!(c.inhibit, [false; 2]);
        // a limit above the top rate does not bind: a warning only
        let h = Hazards {
            stoppable_rad_s: [1.2, f32::INFINITY],
            ..hazards()
        };
        let c = g.grade(SafetyLevel::Warning, BrakeHold::None, &h, 0.3, None, 0);
        assert_eq!((c.kind, c.limit_rad_s), (Kind::Warn, [None, None]));
        let c = g.grade(SafetyLevel::Safe, BrakeHold::None, &hazards(), 0.3, None, 0);
        assert_eq!(c, Command::NONE);
    }

    #[test]
    fn an_emergency_stops_then_prevents_motion_towards_the_hazard_only() {
        let mut g = grader();
        let h = Hazards {
            emergency: [true, false],
            restart_blocked: [true, false],
            ..hazards()
        };
        let c = g.grade(
            SafetyLevel::Emergency,
            BrakeHold::HazardHold,
            &h,
            0.4,
            None,
            0,
        );
        assert_eq!(c.kind, Kind::Stop);
        assert_eq!(c.stop_decel_rad_s2, Some(1.5));
        assert_eq!(c.inhibit, [true, false]);
        assert_eq!(g.events().last, Event::Stop);
        // standing, the track no longer rates EMERGENCY but its restart does: towards it only
        let h = Hazards {
            restart_blocked: [true, false],
            ..hazards()
        };
        let c = g.grade(
            SafetyLevel::Emergency,
            BrakeHold::RestartUnsafe,
            &h,
            0.0,
            None,
            MS,
        );
        assert_eq!(c.kind, Kind::PreventMotion);
        assert_eq!(
            (c.inhibit, c.limit_rad_s),
            ([true, false], [Some(0.0), None])
        );
        assert_eq!(c.stop_decel_rad_s2, None);
        // the hold with nothing failing any more keeps the direction held since the stop
        let c = g.grade(
            SafetyLevel::Emergency,
            BrakeHold::HazardHold,
            &hazards(),
            0.0,
            None,
            2 * MS,
        );
        assert_eq!(c.inhibit, [true, false]);
        // released by the level: motion allowed both ways (no lever on this bus: neutral)
        let c = g.grade(
            SafetyLevel::Warning,
            BrakeHold::None,
            &hazards(),
            0.0,
            None,
            3 * MS,
        );
        assert_eq!(c.kind, Kind::Warn);
    }

    #[test]
    fn a_fault_stops_and_prevents_every_motion() {
        let mut g = grader();
        let c = g.grade(
            SafetyLevel::Emergency,
            BrakeHold::Fault,
            &hazards(),
            0.0,
            None,
            0,
        );
        assert_eq!(c.kind, Kind::Stop);
        assert_eq!((c.inhibit, c.inhibit_lift), ([true; 2], [true; 2]));
    }

    #[test]
    fn reactivation_waits_for_the_lever_at_neutral() {
        let mut g = grader();
        let pushed = Some(MachineSide {
            lever_neutral: false,
            override_switch: false,
        });
        let neutral = Some(MachineSide {
            lever_neutral: true,
            override_switch: false,
        });
        let h = Hazards {
            restart_blocked: [false, true],
            ..hazards()
        };
        g.grade(
            SafetyLevel::Emergency,
            BrakeHold::RestartUnsafe,
            &h,
            0.0,
            pushed,
            0,
        );
        // the hazard has gone, the operator still pushes the lever: still prevented that way
        let c = g.grade(
            SafetyLevel::Safe,
            BrakeHold::None,
            &hazards(),
            0.0,
            pushed,
            MS,
        );
        assert_eq!((c.kind, c.inhibit), (Kind::PreventMotion, [false, true]));
        let c = g.grade(
            SafetyLevel::Safe,
            BrakeHold::None,
            &hazards(),
            0.0,
            pushed,
            2 * MS,
        );
        assert_eq!(c.kind, Kind::PreventMotion);
        let c = g.grade(
            SafetyLevel::Safe,
            BrakeHold::None,
            &hazards(),
            0.0,
            neutral,
            3 * MS,
        );
        assert_eq!(c, Command::NONE);
        // and once reactivated, a pushed lever does not hold anything
        let c = g.grade(
            SafetyLevel::Safe,
            BrakeHold::None,
            &hazards(),
            0.0,
            pushed,
            4 * MS,
        );
        assert_eq!(c, Command::NONE);
    }

    #[test]
    fn a_refused_intent_prevents_that_direction_once() {
        let mut g = grader();
        let h = Hazards {
            intent_refused: [true, false],
            ..hazards()
        };
        let c = g.grade(SafetyLevel::Safe, BrakeHold::None, &h, 0.0, None, 0);
        assert_eq!((c.kind, c.inhibit), (Kind::PreventMotion, [true, false]));
        assert_eq!(
            g.events(),
            Events {
                last: Event::IntentRefused,
                count: 1
            }
        );
        g.grade(SafetyLevel::Safe, BrakeHold::None, &h, 0.0, None, MS);
        assert_eq!(g.events().count, 1, "one event, not one per cycle");
    }

    #[test]
    fn the_override_creeps_instead_of_stopping_and_expires() {
        let mut g = grader();
        let key = |on| {
            Some(MachineSide {
                lever_neutral: true,
                override_switch: on,
            })
        };
        let h = Hazards {
            emergency: [true, false],
            ..hazards()
        };
        let s = 1_000 * MS;
        let c = g.grade(
            SafetyLevel::Emergency,
            BrakeHold::HazardHold,
            &h,
            0.0,
            key(false),
            0,
        );
        assert_eq!(c.kind, Kind::PreventMotion);
        let c = g.grade(
            SafetyLevel::Emergency,
            BrakeHold::HazardHold,
            &h,
            0.0,
            key(true),
            s,
        );
        assert_eq!(c.kind, Kind::Slow);
        assert_eq!(c.limit_rad_s, [Some(0.05), None]);
        assert_eq!(c.inhibit, [false; 2]);
        assert_eq!(g.events().last, Event::OverrideStart);
        // 60 s later it ends by itself, and the stop is a stop again
        let c = g.grade(
            SafetyLevel::Emergency,
            BrakeHold::HazardHold,
            &h,
            0.0,
            key(true),
            61 * s,
        );
        assert_eq!(c.kind, Kind::PreventMotion);
        assert_eq!(g.events().last, Event::OverrideEnd);
        assert!(g.override_state().expired);
        // the key held on does not start it again; off and on does
        let c = g.grade(
            SafetyLevel::Emergency,
            BrakeHold::HazardHold,
            &h,
            0.0,
            key(true),
            62 * s,
        );
        assert_eq!(c.kind, Kind::PreventMotion);
        g.grade(
            SafetyLevel::Emergency,
            BrakeHold::HazardHold,
            &h,
            0.0,
            key(false),
            63 * s,
        );
        assert!(!g.override_state().expired);
        let c = g.grade(
            SafetyLevel::Emergency,
            BrakeHold::HazardHold,
            &h,
            0.0,
            key(true),
            64 * s,
        );
        assert_eq!(c.kind, Kind::Slow);
        assert_eq!(g.events().count, 3, "start, end, start");
    }
}
