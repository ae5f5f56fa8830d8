//! The simulated excavator: boom, arm and bucket driven towards scripted targets at limited
//! joint rates, the swing with a maximum rate and acceleration, the swing brake at the commanded
//! deceleration (capped by the machine's maximum), and a digging load from the soil's
//! mechanics ([`super::soil`]: the fundamental earthmoving equation at the edge's depth, rake
//! and travel) turned into cylinder pressures through the mechanism's own statics
//! ([`Linkage::cylinder_forces_n`]). The mechanism is the simulator's own
//! ([`super::linkage`]: the joint ranges where it stops, the strokes, the links' positions and
//! the operator's tip inverse), from the same machine file as the processes under test but not
//! their kinematics, so that an error in the stack's kinematics is not cancelled here.

use super::bucket::{BucketShell, PosedBucket};
use super::linkage::{Linkage, LinkageError};
use super::scene::{EdgeAt, Scene};
use super::soil::{cutting_force, SoilProperties};
use crate::scenario::{Command, Dig, DigCycle, MachineScript};
use machine_model::config::MachineConfig;
use machine_model::math::wrap_pi;

/// Largest joint rate of boom, arm and bucket, rad/s (a 0.5 t mini excavator's cylinders;
/// ASSUMPTION, the thesis gives none).
pub const JOINT_RATE_MAX_RAD_S: f32 = 0.8;
/// Largest swing acceleration when not braking, rad/s² (ASSUMPTION).
pub const SWING_ACCEL_MAX_RAD_S2: f32 = 1.0;
/// The bucket's absolute angle (joint → tip from the horizontal) while it is carried, deg: the
/// joint → tip line level and pointing back, which puts the machine file's bucket's opening
/// level (its joint lies on the opening's line).
const CARRY_DEG: f32 = -180.0;
/// The measuring cycle turns the lifted bucket this far to the right (away from the stereo
/// camera's side, +y) for the bucket-view scan, deg; mapping takes the scan within its 20° of
/// the dig's bearing.
const PRESENT_TURN_DEG: f32 = 8.0;
/// How much the drag's end (where the bucket curls) lies above its deepest point, m.
const DRAG_RISE_M: f32 = 0.03;
/// Where along the drag (0 where the bucket went in, 1 where it curls) its deepest point
/// lies. An operator's drag is an arc: the bucket goes in, cuts down to its depth while it is
/// pulled back and rises towards the end. Deepest at the entry (as the drag was until this
/// was written), the contact of 6.6.2 — the cycle's lowest point — fell where the tip turned
/// from sinking to dragging, and the load there depended on which 10 ms step the turn fell in
/// (measured: the contact's net force on natural ground 2 read −5670 N under one seed and
/// −11 023 N under another).
const DRAG_DEEPEST_AT: f32 = 0.4;

/// The drag's height at `f` (0 entry … 1 curl) below flat ground at `ground_h`: `depth_m`
/// below it at [`DRAG_DEEPEST_AT`], rising as a parabola to [`DRAG_RISE_M`] above that at the
/// curl (and a share of it at the entry).
fn drag_height_m(ground_h: f32, depth_m: f32, f: f32) -> f32 {
    let u = (f - DRAG_DEEPEST_AT) / (1.0 - DRAG_DEEPEST_AT);
    ground_h - depth_m + DRAG_RISE_M * u * u
}
/// How far ahead of the cutting edge (towards the machine) the soil it faces is taken, m.
const EDGE_AHEAD_M: f32 = 0.1;
/// Rod-side back pressure, Pa.
const BACK_PRESSURE_PA: f32 = 10.0e5;
/// Holding forces of boom, arm, bucket without load, N (the links' weight; ASSUMPTION).
const HOLD_FORCE_N: [f32; 3] = [9_000.0, 3_500.0, 1_200.0];
/// The tip's travel (which sets the edge's rake and the direction of the soil's force) is the
/// direction of its path over the last this many metres, not over one step: where the tip
/// turns from sinking to dragging it moves a fraction of a millimetre per 10 ms step, and one
/// step's direction is then whatever the joints' rate limits make it (measured: in about one
/// dig in six the bucket cylinder's head force at the contact read 2000-4550 N where the same
/// dig read 1500-1700 N under other seeds). Until the tip has moved this far, the last travel
/// stands (at first, a drag towards the machine).
const TRAVEL_SPAN_M: f32 = 0.02;

/// How the swing is driven.
#[derive(Debug, Clone, Copy, PartialEq)]
enum SwingDrive {
    Rate(f32),
    To(f32),
}

/// The machine's state as its transducers see it (before noise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MachineNow {
    /// Joint angles (boom from the horizontal, arm relative to the boom, bucket relative to
    /// the arm), rad.
    pub joint_rad: [f32; 3],
    /// Cylinder strokes, m.
    pub stroke_m: [f32; 3],
    /// Head and rod pressures, Pa.
    pub head_pa: [f32; 3],
    /// Rod pressures, Pa.
    pub rod_pa: [f32; 3],
    /// Swing angle, rad (any real; the encoder wraps it).
    pub swing_rad: f32,
    /// Swing rate, rad/s.
    pub swing_rate_rad_s: f32,
    /// Bucket tip, machine frame, m.
    pub tip_m: [f32; 3],
    /// The links as segments foot→P1→P2→tip, machine frame, m.
    pub links_m: [[f32; 3]; 4],
    /// Digging force on the bucket edge, N.
    pub dig_force_n: f32,
    /// Soil in the bucket, m³.
    pub bucket_held_m3: f32,
    /// Whether the swing brake is applied.
    pub braking: bool,
}

/// How far the swing must leave the bearing where the bucket was last in the ground before
/// what it carries counts as the dig's load (the truth for mapping's bucket volume), rad.
const CARRIED_AWAY_RAD: f32 = 0.1745; // 10°

/// The simulated machine.
#[derive(Debug, Clone)]
pub struct MachineSim {
    link: Linkage,
    cfg: MachineConfig,
    q: [f32; 3],
    target: [f32; 3],
    swing_rad: f32,
    swing_rate: f32,
    drive: SwingDrive,
    commands: Vec<Command>,
    next_cmd: usize,
    repeat_s: Option<f32>,
    /// Start of the current repetition of the script, s.
    t_offset_s: f32,
    t_s: f32,
    last: MachineNow,
    shell: BucketShell,
    cycle: DigCycle,
    held_m3: f32,
    /// Bearing where the bucket was last in the ground, until its load is counted.
    dig_bearing: Option<f32>,
    /// The cutting edge at the last step (what the next step's motion cuts from).
    last_edge: Option<EdgeAt>,
    /// The tip's last travel in the arm plane (outwards, up), unit.
    travel: [f32; 2],
    /// Where the tip was when the travel was last measured (machine frame), m.
    travel_from: Option<[f32; 3]>,
    /// The digging load's share of each cylinder's force (boom, arm, bucket), N, pushing > 0.
    dig_cylinder_n: [f32; 3],
    /// The load each dig carried away from the dig site, m³ (in the order of the digs).
    pub carried_m3: Vec<f64>,
    /// Soil that ran out over the lip before the bucket left the dig site, m³.
    pub spilled_m3: f64,
}

impl MachineSim {
    /// The machine at the script's initial pose; dig cycles are expanded into commands.
    pub fn new(cfg: &MachineConfig, script: &MachineScript) -> Result<Self, LinkageError> {
        let link = Linkage::new(cfg)?;
        let p = script.initial;
        let q = [
            p.boom_deg.to_radians(),
            p.arm_deg.to_radians(),
            p.bucket_deg.to_radians(),
        ];
        let mut commands = script.command.clone();
        // a dig at the bearing of earlier ones cuts below their bottom (±5°: the same trench)
        let mut bottoms: Vec<(f32, f32)> = Vec::new();
        for d in &script.dig {
            let below = bottoms
                .iter()
                .filter(|(b, _)| (b - d.swing_deg).abs() <= 5.0)
                .map(|(_, z)| *z)
                .fold(0.0f32, f32::max);
            let total = below + d.depth_m;
            commands.extend(dig_commands(
                &link,
                &Dig {
                    depth_m: total,
                    ..d.clone()
                },
                script.cycle,
            ));
            bottoms.push((d.swing_deg, total));
        }
        commands.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        let repeat_s = script.repeat_s.filter(|p| *p > 0.0);
        let mut m = Self {
            link,
            cfg: *cfg,
            q,
            target: q,
            swing_rad: p.swing_deg.to_radians(),
            swing_rate: 0.0,
            drive: SwingDrive::Rate(0.0),
            commands,
            next_cmd: 0,
            repeat_s,
            t_offset_s: 0.0,
            t_s: 0.0,
            last: MachineNow {
                joint_rad: q,
                stroke_m: [0.0; 3],
                head_pa: [0.0; 3],
                rod_pa: [0.0; 3],
                swing_rad: 0.0,
                swing_rate_rad_s: 0.0,
                tip_m: [0.0; 3],
                links_m: [[0.0; 3]; 4],
                dig_force_n: 0.0,
                bucket_held_m3: 0.0,
                braking: false,
            },
            shell: BucketShell::new(cfg),
            cycle: script.cycle,
            held_m3: 0.0,
            dig_bearing: None,
            last_edge: None,
            travel: [-1.0, 0.0],
            travel_from: None,
            dig_cylinder_n: [0.0; 3],
            carried_m3: Vec::new(),
            spilled_m3: 0.0,
        };
        m.last = m.observe(0.0, false);
        Ok(m)
    }

    /// The state after the last step.
    pub fn now(&self) -> &MachineNow {
        &self.last
    }

    /// Advances by `dt_s`. `brake_decel` is the deceleration the ECU applies (None: released);
    /// while braking, the swing decelerates and the other joints hold. Cuts the ground where
    /// the bucket edge is below it.
    pub fn step(&mut self, dt_s: f32, brake_decel: Option<f32>, scene: &mut Scene) -> &MachineNow {
        self.t_s += dt_s;
        if let Some(p) = self.repeat_s {
            if self.t_s - self.t_offset_s >= p {
                self.t_offset_s += p;
                self.next_cmd = 0;
            }
        }
        while let Some(c) = self.commands.get(self.next_cmd) {
            if c.t_s + self.t_offset_s > self.t_s {
                break;
            }
            for (j, v) in [c.boom_deg, c.arm_deg, c.bucket_deg]
                .into_iter()
                .enumerate()
            {
                if let Some(d) = v {
                    self.target[j] = d.to_radians();
                }
            }
            if let Some(r) = c.swing_rate_deg_s {
                self.drive = SwingDrive::Rate(r.to_radians());
            }
            if let Some(a) = c.swing_to_deg {
                self.drive = SwingDrive::To(a.to_radians());
            }
            self.next_cmd += 1;
        }
        let s = &self.cfg.safety;
        let braking = brake_decel.is_some();
        if let Some(decel) = brake_decel {
            let a = decel.clamp(0.0, s.working_area.swing_decel_max_rad_s2) * dt_s;
            self.swing_rate = if self.swing_rate.abs() <= a {
                0.0
            } else {
                self.swing_rate - a * self.swing_rate.signum()
            };
        } else {
            let rate_max = s.working_area.swing_rate_max_rad_s;
            let want = match self.drive {
                SwingDrive::Rate(r) => r.clamp(-rate_max, rate_max),
                SwingDrive::To(a) => {
                    let err = wrap_pi(a - self.swing_rad);
                    let v = (2.0 * SWING_ACCEL_MAX_RAD_S2 * err.abs() * 0.9).sqrt();
                    if err.abs() < 1e-3 {
                        0.0
                    } else {
                        v.min(rate_max) * err.signum()
                    }
                }
            };
            let dv = (want - self.swing_rate).clamp(
                -SWING_ACCEL_MAX_RAD_S2 * dt_s,
                SWING_ACCEL_MAX_RAD_S2 * dt_s,
            );
            self.swing_rate += dv;
            let lim = self.link.range_rad();
            // an operator's levers: each joint at its own rate limit towards its target; the
            // measuring cycle is a controller's, whose joints move together (the one with the
            // farthest to go at the rate limit, the others in proportion, all arriving at
            // once: the tip stays on the line between targets, which the curl about the tip
            // in the ground needs)
            let step = JOINT_RATE_MAX_RAD_S * dt_s;
            let err: [f32; 3] = [0, 1, 2]
                .map(|j| self.target[j].clamp(lim[j][0] as f32, lim[j][1] as f32) - self.q[j]);
            let scale = err.iter().fold(0.0f32, |m, e| m.max(e.abs())) / step;
            for (q, e) in self.q.iter_mut().zip(err) {
                *q += match self.cycle {
                    DigCycle::Measuring if scale > 1.0 => e / scale,
                    DigCycle::Measuring => e,
                    DigCycle::Quick => e.clamp(-step, step),
                };
            }
        }
        self.swing_rad += self.swing_rate * dt_s;
        // the bucket edge cuts where it is below the ground; the load is the soil the edge
        // faces: it is embedded to the depth of the uncut ground just ahead of it (the drag
        // runs towards the machine), so that it meets resistance from the moment it enters,
        // not only where it cuts a new slice
        let tip = self.tip3();
        let ground = scene.height([tip[0], tip[1]]);
        let mut force = 0.0;
        // the load stays in the bucket while it is in its trench (below the ground as it was
        // before any digging); above that, level soil runs out over the lip
        let in_trench = tip[2] < scene.undug_height([tip[0], tip[1]]);
        let (sn, cs) = self.swing_rad.sin_cos();
        let edge = EdgeAt {
            centre_m: tip,
            along: [-sn, cs],
        };
        let width_m = self.cfg.geometry.bucket_width_m;
        // the edge cuts wherever it passes below the ground (in the air it cuts nothing)
        let removed = self
            .last_edge
            .map_or(0.0, |from| scene.cut(from, edge, width_m));
        self.last_edge = Some(edge);
        self.held_m3 += removed as f32;
        // the load is the soil the edge faces: it is embedded to the depth of the uncut ground
        // just ahead of it (the drag runs towards the machine), so that it meets resistance
        // from the moment it enters, not only where it cuts a new slice
        let ahead = [tip[0] - EDGE_AHEAD_M * cs, tip[1] - EDGE_AHEAD_M * sn];
        let embedded_m = ground.max(scene.height(ahead)) - tip[2];
        if embedded_m > 0.0 || removed > 0.0 {
            self.dig_bearing = Some(self.swing_rad);
        }
        // the tip's travel in the arm plane, over the last TRAVEL_SPAN_M of its path
        let from = *self.travel_from.get_or_insert(tip);
        let d_r = (tip[0] - from[0]) * cs + (tip[1] - from[1]) * sn;
        let d_z = tip[2] - from[2];
        let moved = d_r.hypot(d_z);
        if moved >= TRAVEL_SPAN_M && moved.is_finite() {
            self.travel = [d_r / moved, d_z / moved];
            self.travel_from = Some(tip);
        }
        self.dig_cylinder_n = [0.0; 3];
        if embedded_m > 0.0 {
            let soil = scene
                .material([tip[0], tip[1]])
                .map_or(SoilProperties::DEFAULT_GROUND, |m| m.soil);
            let links = self.links();
            let plane = |p: [f32; 3]| [p[0] * cs + p[1] * sn, p[2]];
            let (joint, edge) = (plane(links[2]), plane(links[3]));
            // the rake: between the edge's face (edge → bucket joint, ASSUMPTION: the bucket's
            // lip plate lies along it) and the travel
            let face = [joint[0] - edge[0], joint[1] - edge[1]];
            let u = self.travel;
            let rake = (face[0] * u[1] - face[1] * u[0])
                .abs()
                .atan2(face[0] * u[0] + face[1] * u[1]);
            let cut = cutting_force(
                &soil,
                f64::from(width_m),
                f64::from(embedded_m),
                f64::from(rake),
                0.0,
            );
            force = cut.total_n as f32;
            // against the travel, and across it into the ground (the normal pointing down)
            let n = if u[0] >= 0.0 {
                [u[1], -u[0]]
            } else {
                [-u[1], u[0]]
            };
            let (against, into) = (cut.against_travel_n as f32, cut.into_ground_n as f32);
            let on_tip = [-against * u[0] + into * n[0], -against * u[1] + into * n[1]];
            if let Some(f) = self
                .link
                .cylinder_forces_n(self.q.map(f64::from), on_tip.map(f64::from))
            {
                self.dig_cylinder_n = f.map(|v| v as f32);
            }
        }
        if !in_trench {
            // out of the ground the soil lies level: what is above the lip runs out
            let cap = self.bucket().capacity_m3();
            if self.held_m3 > cap {
                if self.dig_bearing.is_some() {
                    self.spilled_m3 += f64::from(self.held_m3 - cap);
                }
                self.held_m3 = cap;
            }
            if let Some(b) = self.dig_bearing {
                if wrap_pi(self.swing_rad - b).abs() > CARRIED_AWAY_RAD {
                    self.carried_m3.push(f64::from(self.held_m3));
                    self.dig_bearing = None;
                }
            }
        }
        self.last = self.observe(force, braking);
        &self.last
    }

    /// The links as segments foot→P1→P2→tip, machine frame, m.
    fn links(&self) -> [[f32; 3]; 4] {
        self.link
            .machine_points(self.q.map(f64::from), f64::from(self.swing_rad))
            .map(|p| p.map(|v| v as f32))
    }

    fn tip3(&self) -> [f32; 3] {
        self.links()[3]
    }

    /// The bucket at the current pose with its soil.
    pub fn bucket(&self) -> PosedBucket {
        let l = self.links();
        PosedBucket::new(&self.shell, l[2], l[3], self.swing_rad, self.held_m3)
    }

    fn observe(&self, dig_force_n: f32, braking: bool) -> MachineNow {
        let links = self.links();
        // the joints never leave the mechanism's range (their targets are clamped to it), so
        // the strokes exist; the last ones stand in if rounding ever says otherwise
        let stroke_m = self
            .link
            .strokes_m(self.q.map(f64::from))
            .map_or(self.last.stroke_m, |s| s.map(|v| v as f32));
        let mut head = [0.0; 3];
        let mut rod = [0.0; 3];
        for j in 0..3 {
            let cyl = self.cfg.cylinders.as_array()[j];
            let f = HOLD_FORCE_N[j] + self.dig_cylinder_n[j];
            let p_max = self.cfg.sensors.pressure.p_max_bar * 0.95e5;
            // the valve pressurises the side the load needs; the other holds the back pressure
            if f >= 0.0 {
                rod[j] = BACK_PRESSURE_PA;
                head[j] =
                    ((f + BACK_PRESSURE_PA * cyl.rod_area_m2) / cyl.head_area_m2).clamp(0.0, p_max);
            } else {
                head[j] = BACK_PRESSURE_PA;
                rod[j] = ((-f + BACK_PRESSURE_PA * cyl.head_area_m2) / cyl.rod_area_m2)
                    .clamp(0.0, p_max);
            }
        }
        MachineNow {
            joint_rad: self.q,
            stroke_m,
            head_pa: head,
            rod_pa: rod,
            swing_rad: self.swing_rad,
            swing_rate_rad_s: self.swing_rate,
            tip_m: links[3],
            links_m: links,
            dig_force_n,
            bucket_held_m3: self.held_m3,
            braking,
        }
    }
}

/// Joint angles (boom, arm, bucket), deg, that put the bucket tip at horizontal distance `r_m`
/// from the swing axis and height `z_m` above the ground with the bucket at absolute angle
/// `phi_deg`; clamped to where the mechanism stops.
pub fn tip_ik(link: &Linkage, r_m: f32, z_m: f32, phi_deg: f32) -> [f32; 3] {
    link.tip_inverse(
        f64::from(r_m),
        f64::from(z_m),
        f64::from(phi_deg).to_radians(),
    )
    .map(|q| q.to_degrees() as f32)
}

/// A dig cycle as operator commands (15 s): swing to the site and reach out, penetrate to the
/// depth, drag towards the machine, then ([`DigCycle`]) curl while lifting and swing to the
/// dump side at once, or curl in the ground, lift and hold still for the bucket-view scan before
/// swinging; dump, swing back.
pub fn dig_commands(link: &Linkage, d: &Dig, cycle: DigCycle) -> Vec<Command> {
    let ground_h = 0.0; // flat ground at the dig site
    let (r_far, r_near) = (2.1f32, 1.4f32);
    let pose = |t: f32, r: f32, h: f32, phi: f32| {
        let [b, a, k] = tip_ik(link, r, h, phi);
        Command {
            t_s: t,
            swing_rate_deg_s: None,
            swing_to_deg: None,
            boom_deg: Some(b),
            arm_deg: Some(a),
            bucket_deg: Some(k),
        }
    };
    let t = d.t_s;
    let mut v = vec![Command {
        swing_to_deg: Some(d.swing_deg),
        ..pose(t, r_far, ground_h + 0.4, -80.0)
    }];
    v.push(pose(
        t + 3.0,
        r_far,
        drag_height_m(ground_h, d.depth_m, 0.0),
        -80.0,
    ));
    let n = 12;
    for i in 1..=n {
        let f = i as f32 / n as f32;
        v.push(pose(
            t + 4.0 + 3.0 * f,
            r_far + (r_near - r_far) * f,
            // an arc, as an operator's drag is: the cycle's deepest point (the contact of
            // 6.6.2) lies in the steady drag, not where the bucket went in
            drag_height_m(ground_h, d.depth_m, f),
            -80.0 - 40.0 * f,
        ));
    }
    match cycle {
        DigCycle::Quick => {
            v.push(pose(t + 7.5, r_near + 0.2, ground_h + 0.7, -170.0));
            v.push(Command {
                t_s: t + 8.5,
                swing_to_deg: Some(d.dump_deg),
                ..Default::default()
            });
            v.push(Command {
                t_s: t + 11.0,
                bucket_deg: Some(-15.0),
                ..Default::default()
            });
            v.push(Command {
                swing_to_deg: Some(d.swing_deg),
                ..pose(t + 12.0, r_far, ground_h + 0.4, -80.0)
            });
        }
        DigCycle::Measuring => {
            // curl in the ground (the tip stays where the drag ended) until the bucket's opening
            // faces up, so that the soil stays in it when it comes out; then lift and hold still a
            // moment in front of the stereo camera (the bucket-view scan) before swinging to dump
            // (in small steps: the joints each run at their own rate between targets, and one big step
            // would swing the tip through the ground or tip the bucket open on the way)
            let end_h = drag_height_m(ground_h, d.depth_m, 1.0);
            let steps = 8;
            for i in 1..=steps {
                let f = i as f32 / steps as f32;
                v.push(pose(
                    t + 7.0 + 1.2 * f,
                    r_near,
                    end_h,
                    -120.0 + (CARRY_DEG + 120.0) * f,
                ));
            }
            for i in 1..=steps {
                let f = i as f32 / steps as f32;
                v.push(pose(
                    t + 8.3 + 1.0 * f,
                    r_near + 0.2 * f,
                    end_h + (ground_h + 0.7 - end_h) * f,
                    CARRY_DEG,
                ));
            }
            // halfway up, out of the ground, present the opening to the camera: turn away from
            // the camera's side of the cab so that the arm does not stand between the two (the
            // thesis set its camera where it saw the whole bucket; held at the dig's bearing,
            // digs-varied's +10° dig had 38-52 % of the opening hidden by the arm and its bucket
            // volume read +2…+6.6 %)
            v.push(Command {
                t_s: t + 8.8,
                swing_to_deg: Some(d.swing_deg - PRESENT_TURN_DEG),
                ..Default::default()
            });
            // held 1.7 s: 8 clouds of the 5 Hz camera once the bucket is still (1 s gave 4,
            // and the bucket volume scattered ±2 % more from run to run)
            v.push(Command {
                t_s: t + 11.0,
                swing_to_deg: Some(d.dump_deg),
                ..Default::default()
            });
            v.push(Command {
                t_s: t + 13.5,
                bucket_deg: Some(-15.0),
                ..Default::default()
            });
            v.push(Command {
                swing_to_deg: Some(d.swing_deg),
                ..pose(t + 14.2, r_far, ground_h + 0.4, -80.0)
            });
        }
    }
    v
}

impl Default for Command {
    fn default() -> Self {
        Self {
            t_s: 0.0,
            swing_rate_deg_s: None,
            swing_to_deg: None,
            boom_deg: None,
            arm_deg: None,
            bucket_deg: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    fn cfg() -> MachineConfig {
        MachineConfig::thesis_default().expect("cfg")
    }

    #[test]
    fn the_brake_stops_the_swing_at_the_deceleration() {
        let c = cfg();
        let s = Scenario::parse(
            "name='t'\ndescription='t'\nduration_s=5\n[[machine.command]]\nt_s=0\nswing_rate_deg_s=40\n",
            "t",
        )
        .expect("scenario");
        let mut m = MachineSim::new(&c, &s.machine).expect("machine");
        let mut scene = Scene::new(&s);
        for _ in 0..300 {
            m.step(0.01, None, &mut scene);
        }
        let w0 = m.now().swing_rate_rad_s;
        assert!(
            (w0 - c
                .safety
                .working_area
                .swing_rate_max_rad_s
                .min(40f32.to_radians()))
            .abs()
                < 1e-3
        );
        let mut steps = 0;
        while m.now().swing_rate_rad_s > 0.0 {
            m.step(
                0.01,
                Some(c.safety.working_area.swing_decel_max_rad_s2),
                &mut scene,
            );
            steps += 1;
        }
        let expect = w0 / c.safety.working_area.swing_decel_max_rad_s2 / 0.01;
        assert!((steps as f32 - expect).abs() <= 1.5, "{steps} vs {expect}");
        // a deceleration above the machine's maximum is capped
        let mut m2 = MachineSim::new(&c, &s.machine).expect("machine");
        for _ in 0..300 {
            m2.step(0.01, None, &mut scene);
        }
        m2.step(0.01, Some(100.0), &mut scene);
        assert!(m2.now().swing_rate_rad_s > 0.0);
    }

    #[test]
    fn a_dig_cycle_cuts_the_ground_and_loads_the_cylinders() {
        let c = cfg();
        let s = Scenario::parse(
            "name='t'\ndescription='t'\nduration_s=15\n[[machine.dig]]\nt_s=0\nswing_deg=0\ndepth_m=0.15\n",
            "t",
        )
        .expect("scenario");
        let mut m = MachineSim::new(&c, &s.machine).expect("machine");
        let mut scene = Scene::new(&s);
        let mut max_force = 0.0f32;
        let mut min_tip = f32::MAX;
        let idle_head = m.now().head_pa[2];
        let mut max_head = 0.0f32;
        let mut reach_at_min_m = 0.0f32;
        for _ in 0..1700 {
            let n = m.step(0.01, None, &mut scene);
            max_force = max_force.max(n.dig_force_n);
            if n.tip_m[2] < min_tip {
                min_tip = n.tip_m[2];
                reach_at_min_m = n.tip_m[0].hypot(n.tip_m[1]);
            }
            max_head = max_head.max(n.head_pa[2]);
        }
        assert!(min_tip < -0.1 && min_tip > -0.2, "tip went to {min_tip}");
        // the deepest point is in the drag (2.1 → 1.4 m, deepest 40 % along it: 1.82 m), not
        // where the bucket went in at 2.1 m
        assert!(
            (1.7..1.95).contains(&reach_at_min_m),
            "deepest at {reach_at_min_m} m reach"
        );
        let v = scene.cut_m3();
        // a 0.381 m wide, ≈0.7 m long, ≈0.15 m deep trench
        assert!(v > 0.01 && v < 0.08, "cut {v} m³");
        assert!(max_force > 1000.0);
        assert!(max_head > idle_head * 1.2, "{max_head} vs {idle_head}");
        // and it swung to the dump side and back
        assert!(
            wrap_pi(m.now().swing_rad).abs() < 0.05,
            "{}",
            m.now().swing_rad
        );
        // a second dig at the same place cuts about as much again, deeper
        let s2 = Scenario::parse(
            "name='t'\ndescription='t'\nduration_s=30\n[[machine.dig]]\nt_s=0\nswing_deg=0\ndepth_m=0.15\n[[machine.dig]]\nt_s=15\nswing_deg=2\ndepth_m=0.15\n",
            "t",
        )
        .expect("scenario");
        let mut m = MachineSim::new(&c, &s2.machine).expect("machine");
        let mut scene = Scene::new(&s2);
        let mut min_tip = f32::MAX;
        for _ in 0..3000 {
            min_tip = min_tip.min(m.step(0.01, None, &mut scene).tip_m[2]);
        }
        let v2 = scene.cut_m3() - v;
        assert!(v2 > 0.5 * v && v2 < 2.0 * v, "second dig {v2} vs first {v}");
        assert!(min_tip < -0.25, "{min_tip}");
    }

    /// The soil a dig cuts goes into the bucket: a shallow dig's load (less than the bucket
    /// holds curled) is carried away whole, a deep dig's only up to what the curled bucket
    /// holds — the rest runs out at the dig site — and dumping empties the bucket.
    #[test]
    fn the_bucket_carries_what_it_cut_up_to_what_it_holds() {
        let c = cfg();
        let run = |depth: f32| {
            let s = Scenario::parse(
                &format!("name='t'\ndescription='t'\nduration_s=17\n[machine]\ncycle='measuring'\n[[machine.dig]]\nt_s=0\nswing_deg=0\ndepth_m={depth}\n"),
                "t",
            )
            .expect("scenario");
            let mut m = MachineSim::new(&c, &s.machine).expect("machine");
            let mut scene = Scene::new(&s);
            let mut carry_capacity = 0.0f32;
            for k in 0..1700 {
                let n = *m.step(0.01, None, &mut scene);
                if k == 1000 {
                    // lifted and held in front of the camera (t = 10 s)
                    assert!(n.tip_m[2] > 0.5, "{:?}", n.tip_m);
                    carry_capacity = m.bucket().capacity_m3();
                }
            }
            assert_eq!(m.carried_m3.len(), 1);
            assert_eq!(m.now().bucket_held_m3, 0.0, "dumped");
            (
                scene.cut_m3(),
                m.carried_m3[0],
                m.spilled_m3,
                f64::from(carry_capacity),
            )
        };
        let (cut, carried, spilled, cap) = run(0.03);
        assert!(cut < cap, "the shallow dig must fit: {cut} vs {cap}");
        assert!(
            (carried - cut).abs() < 1e-6 * cut.max(1e-3) + 1e-7 && spilled < 1e-9,
            "{cut} {carried} {spilled}"
        );
        let (cut, carried, spilled, cap) = run(0.15);
        assert!(cut > cap, "{cut} vs {cap}");
        assert!(
            carried <= cap + 1e-6 && carried > 0.5 * cap,
            "{carried} vs {cap}"
        );
        assert!(
            (carried + spilled - cut).abs() < 1e-4 * cut,
            "{cut} = {carried} + {spilled}"
        );
    }
}
