//! A VLP-16 simulator: ray-casts the scene with the sensor's real vertical angles and firing
//! timing (16 lasers fired 2.304 µs apart, a sequence every 55.296 µs, 12 blocks of two
//! sequences per packet, 600 rpm → 754 packets/s), adds range noise (σ 1.5 cm, clipped at the
//! datasheet's ±3 cm), quantises to 2 mm and writes real-format 1206-byte data packets
//! (strongest return, product id 0x22), which perception decodes exactly as the sensor's.
//! Each laser's ray leaves from its own height (the manual's vertical offsets, ±11.2 mm), as
//! the real head's do. Angles, offsets and timing are perception's constants, so that the two
//! cannot disagree.

use super::scene::Scene;
use machine_model::config::LidarMount;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::collections::HashMap;
use vlp16::packet::{
    DATA_PACKET_LEN, DISTANCE_UNIT_M, FIRING_US, PRODUCT_VLP16, RETURN_STRONGEST, SEQUENCE_US,
    VERTICAL_DEG, VERTICAL_OFFSET_M,
};

/// Range noise σ, m.
pub const RANGE_NOISE_STD_M: f32 = 0.015;
/// Range noise bound, m (VLP-16 datasheet: typical accuracy ±3 cm).
pub const RANGE_NOISE_MAX_M: f32 = 0.03;
/// Largest range reported, m (VLP-16: 100 m).
pub const MAX_RANGE_M: f32 = 100.0;
/// Smallest range reported, m.
pub const MIN_RANGE_M: f32 = 0.3;
/// Time from one data packet to the next, µs (12 blocks × 2 firing sequences per packet; the
/// same at any rotation rate).
pub const PACKET_PERIOD_US: f64 = 24.0 * SEQUENCE_US as f64;

/// The lattice of [`Vlp16Sim::material_cells`], m: the 5D map's cells (mapping's default
/// `--cell`, on the machine frame's multiples of it).
pub const TRUTH_CELL_M: f32 = 0.05;

/// The returns of one [`TRUTH_CELL_M`] cell of a material patch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthCell {
    /// The patch (index in the scenario's order).
    pub patch: usize,
    /// Sum of the noiseless readings, counts.
    pub reading_sum: f64,
    /// Sum of the noiseless readings the returns would have had square-on, counts.
    pub square_on_sum: f64,
    /// Returns.
    pub returns: u64,
}

/// The median over a patch's cells of their mean reading (`sum` picks which), per patch
/// index (`patches` long; None: no return from it).
pub fn median_cell_reading(
    cells: &HashMap<(i32, i32), TruthCell>,
    patches: usize,
    sum: impl Fn(&TruthCell) -> f64,
) -> Vec<Option<f64>> {
    let mut per: Vec<Vec<f64>> = vec![Vec::new(); patches];
    for c in cells.values() {
        if let Some(v) = per.get_mut(c.patch).filter(|_| c.returns > 0) {
            v.push(sum(c) / c.returns as f64);
        }
    }
    per.into_iter().map(crate::materials::median).collect()
}

/// The simulated sensor.
#[derive(Debug)]
pub struct Vlp16Sim {
    position_m: [f32; 3],
    rotation: [[f32; 3]; 3],
    rate_hz: f32,
    /// Azimuth of the next block, deg (any real; wrapped when written).
    azimuth_deg: f64,
    /// Sensor time of the next packet's first firing, µs since start.
    t_us: f64,
    rng: rand::rngs::StdRng,
    noise: Normal<f32>,
    /// Standard normal, for the intensity's noise ([`super::reflect::counts`]).
    unit: Normal<f32>,
    trig: [(f32, f32); 16],
    /// Returns written so far.
    pub returns: u64,
    /// The returns from material patches on a [`TRUTH_CELL_M`] lattice. The truth the 5D
    /// map's intensity and reflectance are judged against, taken as the map takes them (a
    /// mean per cell).
    pub material_cells: HashMap<(i32, i32), TruthCell>,
    /// Of them, returns from the machine's own body.
    pub machine_returns: u64,
}

impl Vlp16Sim {
    /// A sensor mounted at `mount` (the machine file's `[lidar]`) turning at `rate_hz`.
    pub fn new(mount: &LidarMount, rate_hz: f32, seed: u64) -> Self {
        let mut trig = [(0.0, 0.0); 16];
        for (t, v) in trig.iter_mut().zip(VERTICAL_DEG) {
            *t = v.to_radians().sin_cos();
        }
        Self {
            position_m: mount.position_m,
            rotation: mount.rotation(),
            rate_hz,
            azimuth_deg: 0.0,
            t_us: 0.0,
            rng: rand::rngs::StdRng::seed_from_u64(seed),
            noise: Normal::new(0.0, RANGE_NOISE_STD_M).expect("positive σ"),
            unit: Normal::new(0.0, 1.0).expect("positive σ"),
            trig,
            returns: 0,
            material_cells: HashMap::new(),
            machine_returns: 0,
        }
    }

    /// Time from one packet to the next, µs ([`PACKET_PERIOD_US`]).
    pub fn packet_period_us(&self) -> f64 {
        PACKET_PERIOD_US
    }

    /// Sensor time of the next packet's first firing, µs since start.
    pub fn next_time_us(&self) -> f64 {
        self.t_us
    }

    /// Time from a packet's first firing to its last, µs (the sensor sends the packet then).
    pub fn packet_span_us(&self) -> f64 {
        23.0 * f64::from(SEQUENCE_US) + 15.0 * f64::from(FIRING_US)
    }

    /// Writes the next data packet into `out`, ray-casting `scene`; `stamp_us` is the trailer's
    /// timestamp (µs past the top of the hour, the first firing's). Returns the packet's
    /// first-firing time, µs, and the actors it hit (bit k: actor k; actors beyond 64 are not
    /// reported).
    pub fn next_packet(
        &mut self,
        scene: &Scene,
        stamp_us: u32,
        out: &mut [u8; DATA_PACKET_LEN],
    ) -> (f64, u64) {
        let mut hit_actors = 0u64;
        let deg_per_us = f64::from(self.rate_hz) * 360.0 * 1e-6;
        let t0 = self.t_us;
        for b in 0..12 {
            let base = b * 100;
            out[base] = 0xFF;
            out[base + 1] = 0xEE;
            let t_block = f64::from(b as u32) * 2.0 * f64::from(SEQUENCE_US);
            let az_block = self.azimuth_deg + t_block * deg_per_us;
            let az_cdeg = ((az_block.rem_euclid(360.0)) * 100.0).round() as u32 % 36_000;
            out[base + 2..base + 4].copy_from_slice(&(az_cdeg as u16).to_le_bytes());
            for seq in 0..2 {
                for (laser, &off) in VERTICAL_OFFSET_M.iter().enumerate() {
                    let dt = f64::from(seq as u32) * f64::from(SEQUENCE_US)
                        + f64::from(laser as u32) * f64::from(FIRING_US);
                    // the decoder interpolates from the block's (rounded) azimuth: fire there
                    let az = (f64::from(az_cdeg) * 0.01 + dt * deg_per_us).to_radians() as f32;
                    let (sw, cw) = self.trig[laser];
                    // sensor frame as the ROS driver: x forward, y left, azimuth clockwise
                    let (sa, ca) = az.sin_cos();
                    let ds = [cw * ca, -cw * sa, sw];
                    let r = &self.rotation;
                    let d = [0, 1, 2].map(|i| r[i][0] * ds[0] + r[i][1] * ds[1] + r[i][2] * ds[2]);
                    let ch = base + 4 + (seq * 16 + laser) * 3;
                    // the laser's optical origin: its vertical offset along the head's axis
                    let origin = [0, 1, 2].map(|i| self.position_m[i] + r[i][2] * off);
                    let (raw, refl) = match scene.cast(origin, d, MAX_RANGE_M) {
                        Some(h) if h.range_m >= MIN_RANGE_M => {
                            if let Some(a) = h.actor.filter(|&a| a < 64) {
                                hit_actors |= 1 << a;
                            }
                            let n = self
                                .noise
                                .sample(&mut self.rng)
                                .clamp(-RANGE_NOISE_MAX_M, RANGE_NOISE_MAX_M);
                            let r = (h.range_m + n).max(MIN_RANGE_M);
                            self.returns += 1;
                            self.machine_returns += u64::from(h.machine.is_some());
                            if let Some(k) = h.material {
                                let at = |i: usize| {
                                    ((origin[i] + d[i] * h.range_m) / TRUTH_CELL_M).floor() as i32
                                };
                                let c = self.material_cells.entry((at(0), at(1))).or_insert(
                                    TruthCell {
                                        patch: k,
                                        reading_sum: 0.0,
                                        square_on_sum: 0.0,
                                        returns: 0,
                                    },
                                );
                                c.reading_sum += f64::from(h.reading);
                                c.square_on_sum += f64::from(h.square_on_reading);
                                c.returns += 1;
                            }
                            let unit = self.unit.sample(&mut self.rng);
                            (
                                (r / DISTANCE_UNIT_M).round().min(65_535.0) as u16,
                                super::reflect::counts(h.reading, unit),
                            )
                        }
                        _ => (0u16, 0u8),
                    };
                    out[ch..ch + 2].copy_from_slice(&raw.to_le_bytes());
                    out[ch + 2] = refl;
                }
            }
        }
        out[1200..1204].copy_from_slice(&stamp_us.to_le_bytes());
        out[1204] = RETURN_STRONGEST;
        out[1205] = PRODUCT_VLP16;
        let period = self.packet_period_us();
        self.azimuth_deg += period * deg_per_us;
        self.t_us += period;
        (t0, hit_actors)
    }
}

/// The sweep's passes over each actor, from the actors each packet hit ([`Vlp16Sim::next_packet`]):
/// a pass is the run of packets hitting the actor with gaps of at most `gap` between them (in
/// whatever unit the packet times are: ns live, packet indices offline). A pass is
/// `(actor, first, last)`.
#[derive(Debug, Clone)]
pub struct SweepPasses {
    gap: u64,
    open: Vec<Option<(u64, u64)>>,
    /// The passes ended so far.
    pub closed: Vec<(usize, u64, u64)>,
}

impl SweepPasses {
    /// Passes of up to `actors` actors (at most 64: the hit mask's bits).
    pub fn new(actors: usize, gap: u64) -> Self {
        Self {
            gap,
            open: vec![None; actors.min(64)],
            closed: Vec::new(),
        }
    }

    /// A packet at `t` that hit the actors of mask `hits`.
    pub fn record(&mut self, hits: u64, t: u64) {
        for (a, pass) in self.open.iter_mut().enumerate() {
            let hit = hits & (1u64 << a) != 0;
            match (*pass, hit) {
                (Some((f, l)), true) if t.saturating_sub(l) <= self.gap => *pass = Some((f, t)),
                (Some((f, l)), true) => {
                    self.closed.push((a, f, l));
                    *pass = Some((t, t));
                }
                (None, true) => *pass = Some((t, t)),
                (Some((f, l)), false) if t.saturating_sub(l) > self.gap => {
                    self.closed.push((a, f, l));
                    *pass = None;
                }
                _ => {}
            }
        }
    }

    /// Every pass, the open ones ended, sorted by first packet (then actor).
    pub fn finish(mut self) -> Vec<(usize, u64, u64)> {
        for (a, pass) in self.open.iter().enumerate() {
            if let Some((f, l)) = pass {
                self.closed.push((a, *f, *l));
            }
        }
        self.closed.sort_by_key(|p| (p.1, p.0));
        self.closed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use vlp16::packet::decode_packet;

    #[test]
    fn packets_decode_to_points_on_the_scene() {
        let s = Scenario::parse(
            "name='t'\ndescription='t'\nduration_s=1\n[[actor]]\nname='w'\nkind='worker'\npath=[[0, 4.0, 1.0]]\n",
            "t",
        )
        .expect("s");
        let scene = Scene::new(&s);
        let pos = [0.0, 0.0, 1.8];
        let mut sim = Vlp16Sim::new(&LidarMount::default(), 10.0, 3);
        let mut pkt = [0u8; DATA_PACKET_LEN];
        let (mut ground, mut worker, mut n) = (0, 0, 0);
        // one revolution
        for _ in 0..75 {
            sim.next_packet(&scene, 0, &mut pkt);
            decode_packet(&pkt, |p| {
                n += 1;
                let m = [p.x_m + pos[0], p.y_m + pos[1], p.z_m + pos[2]];
                if (m[2] - scene.height([m[0], m[1]])).abs() < 0.05 {
                    ground += 1;
                } else if (m[0] - 4.0).abs() < 0.3 && (m[1] - 1.0).abs() < 0.3 && m[2] < 1.85 {
                    worker += 1;
                }
            })
            .expect("a valid packet");
        }
        // every return is on the ground or on the worker, within the noise
        assert_eq!(ground + worker, n, "{ground} + {worker} != {n}");
        assert!(worker > 30, "{worker} returns on the worker");
        // 7 of the 8 downward lasers reach the ground within 100 m (−1° meets it at 103 m):
        // 7/16 of 75·384 firings
        assert!(n > 12_000 && n < 13_500, "{n}");
        // 75 packets: the azimuth advanced by just under 360° (75.4 packets per turn)
        assert!((sim.azimuth_deg - 358.3).abs() < 0.5, "{}", sim.azimuth_deg);
    }

    /// Every ring's decoded points lie on the flat ground on average (each laser casts from its
    /// own height, the decoder adds the same offset back): the mean vertical residual per ring
    /// is under 2 mm, where the ±11.2 mm of the outer lasers would show without the offsets.
    #[test]
    fn each_ring_lands_on_the_ground_with_its_vertical_offset() {
        let s = Scenario::parse("name='t'\ndescription='t'\nduration_s=1\n", "t").expect("s");
        let scene = Scene::new(&s);
        let mount = LidarMount::default();
        let mut sim = Vlp16Sim::new(&mount, 10.0, 9);
        let mut pkt = [0u8; DATA_PACKET_LEN];
        let mut sum = [(0.0f64, 0u32); 16];
        for _ in 0..300 {
            sim.next_packet(&scene, 0, &mut pkt);
            decode_packet(&pkt, |p| {
                let m = mount.to_machine([p.x_m, p.y_m, p.z_m]);
                // the residual along the ray's vertical: range noise scaled by sin(elevation)
                let e = &mut sum[usize::from(p.laser)];
                e.0 += f64::from(m[2] - scene.height([m[0], m[1]]));
                e.1 += 1;
            })
            .expect("a valid packet");
        }
        for (laser, (s, n)) in sum.iter().enumerate() {
            if *n == 0 {
                continue; // an upward laser: no ground
            }
            let mean = s / f64::from(*n);
            assert!(
                mean.abs() < 0.002,
                "laser {laser}: mean residual {mean} m over {n}"
            );
        }
        assert!(sum[0].1 > 1000, "the −15° laser sees the ground");
    }

    /// A tripod behind the dig area, facing the machine and tilted down: the mount's transform
    /// (the one perception and mapping use) puts every decoded return back on the ground, and
    /// the tilt brings the rings onto the near ground that a level sensor cannot see.
    #[test]
    fn tilted_mount_returns_land_on_the_ground_through_the_config_transform() {
        let s = Scenario::parse("name='t'\ndescription='t'\nduration_s=1\n", "t").expect("s");
        let scene = Scene::new(&s);
        let mount = LidarMount {
            position_m: [4.0, 0.0, 1.5],
            roll_deg: 0.0,
            pitch_deg: 35.0,
            yaw_deg: 180.0,
            rotation_hz: 10.0,
        };
        let mut sim = Vlp16Sim::new(&mount, 10.0, 5);
        let mut pkt = [0u8; DATA_PACKET_LEN];
        let (mut n, mut near, mut worst) = (0, 0, 0.0f32);
        for _ in 0..75 {
            sim.next_packet(&scene, 0, &mut pkt);
            decode_packet(&pkt, |p| {
                let m = mount.to_machine([p.x_m, p.y_m, p.z_m]);
                worst = worst.max((m[2] - scene.height([m[0], m[1]])).abs());
                n += 1;
                if m[0].hypot(m[1]) < 2.5 {
                    near += 1;
                }
            })
            .expect("a valid packet");
        }
        // ±3 cm range noise along rays at least ~20° from grazing
        assert!(worst < 0.05, "a return {worst} m off the ground");
        assert!(n > 10_000, "{n}");
        assert!(
            near > 1_000,
            "{near} returns within 2.5 m of the swing axis"
        );
    }

    /// Actor 0 hit at 0, 1, 2, then 10 (a gap of 8 > 3: a new pass); actor 1 at 1 and 2, then
    /// unseen; actor 2 never. Both first passes end at t = 7, the first packet more than 3
    /// after their last hit (at t = 3 the gap is 1).
    #[test]
    fn passes_are_runs_of_hits_split_by_the_gap() {
        let mut p = SweepPasses::new(3, 3);
        for (t, hits) in [
            (0, 0b001),
            (1, 0b011),
            (2, 0b011),
            (3, 0),
            (7, 0),
            (10, 0b001),
        ] {
            p.record(hits, t);
        }
        assert_eq!(p.closed, vec![(0, 0, 2), (1, 1, 2)]);
        assert_eq!(p.finish(), vec![(0, 0, 2), (1, 1, 2), (0, 10, 10)]);
    }
}
