//! A synthetic VLP-16 for the perception tests: ray-cast over a flat ground with boxes, with the
//! real laser angles, vertical offsets and firing times, encoded as real 1206-byte packets; its
//! rotation rate, and whether its clock or its motor is frozen, can be set.
#![allow(dead_code)]

use machine_model::config::LidarMount;
use perception::detect::DetectConfig;
use vlp16::packet::{
    DATA_PACKET_LEN, DISTANCE_UNIT_M, FIRING_US, PRODUCT_VLP16, RETURN_STRONGEST, SEQUENCE_US,
    VERTICAL_DEG, VERTICAL_OFFSET_M,
};

pub const SENSOR_Z: f32 = 1.8;
/// Host clock = sensor clock + this, and a packet arrives this long after its last firing.
pub const LATENCY_NS: u64 = 200_000;

/// A box standing on the ground: centre x, y and size l, w, h (axis-aligned).
#[derive(Debug, Clone, Copy)]
pub struct Obj {
    pub c: [f32; 2],
    pub size: [f32; 3],
}

pub fn worker(x: f32, y: f32) -> Obj {
    Obj {
        c: [x, y],
        size: [0.5, 0.5, 1.8],
    }
}

/// Nearest hit along the ray: (range, index of the object hit or None for the ground).
fn cast(o: [f32; 3], d: [f32; 3], objs: &[Obj]) -> Option<(f32, Option<usize>)> {
    let mut best: Option<(f32, Option<usize>)> = None;
    if d[2] < -1e-6 {
        let t = -o[2] / d[2];
        best = Some((t, None));
    }
    for (k, ob) in objs.iter().enumerate() {
        let lo = [ob.c[0] - ob.size[0] / 2.0, ob.c[1] - ob.size[1] / 2.0, 0.0];
        let hi = [
            ob.c[0] + ob.size[0] / 2.0,
            ob.c[1] + ob.size[1] / 2.0,
            ob.size[2],
        ];
        let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
        let mut hit = true;
        for a in 0..3 {
            if d[a].abs() < 1e-9 {
                if o[a] < lo[a] || o[a] > hi[a] {
                    hit = false;
                }
            } else {
                let (ta, tb) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        if hit && t0 <= t1 && t0 > 0.0 && best.is_none_or(|(b, _)| t0 < b) {
            best = Some((t0, Some(k)));
        }
    }
    best.filter(|(t, _)| *t < 100.0)
}

/// A VLP-16 turning at 10 Hz over a flat ground with `objs`, level at `SENSOR_Z`.
pub struct Sensor {
    /// Sensor time of the next packet's first firing, µs.
    t_us: f64,
    /// Azimuth of the next packet's first block, deg.
    az_deg: f64,
    noise: u64,
    /// Turns per second.
    pub rate_hz: f64,
    /// The motor stands still: the azimuth stops advancing (time goes on).
    pub motor_stalled: bool,
    /// The sensor's clock is frozen: every packet has the same timestamp (the turn goes on).
    pub clock_frozen: bool,
    /// Sensor time between one packet's end and the next one's start beyond the usual, µs (as
    /// if the packets between were lost).
    pub packet_gap_us: f64,
    /// Host time that passed while the clock was frozen, µs.
    host_extra_us: f64,
}

/// Host times of an object's returns in one packet: (object, first, last), ns.
pub type Hits = Vec<(usize, u64, u64)>;

impl Sensor {
    pub fn new(az_deg: f64) -> Self {
        Self {
            t_us: 1_000_000.0,
            az_deg,
            noise: 0x1234_5678_9abc_def1,
            rate_hz: 10.0,
            motor_stalled: false,
            clock_frozen: false,
            host_extra_us: 0.0,
            packet_gap_us: 0.0,
        }
    }

    /// Sets the sensor's clock (a restart), µs; the host clock goes on.
    pub fn set_clock_us(&mut self, t_us: f64) {
        self.host_extra_us += self.t_us - t_us;
        self.t_us = t_us;
    }

    /// The next packet, its receive time (host ns) and the host times of its hits per object.
    pub fn packet(&mut self, objs: &[Obj]) -> ([u8; DATA_PACKET_LEN], u64, Hits) {
        let deg_per_us = if self.motor_stalled {
            0.0
        } else {
            self.rate_hz * 360.0 * 1e-6
        };
        let mut out = [0u8; DATA_PACKET_LEN];
        let mut hits: Hits = Vec::new();
        let mut last_firing_us = self.t_us;
        for b in 0..12 {
            let base = b * 100;
            out[base] = 0xFF;
            out[base + 1] = 0xEE;
            let t_block = b as f64 * 2.0 * f64::from(SEQUENCE_US);
            let az_block = self.az_deg + t_block * deg_per_us;
            let az_cdeg = ((az_block.rem_euclid(360.0)) * 100.0).round() as u32 % 36_000;
            out[base + 2..base + 4].copy_from_slice(&(az_cdeg as u16).to_le_bytes());
            for seq in 0..2 {
                for laser in 0..16 {
                    let dt =
                        seq as f64 * f64::from(SEQUENCE_US) + laser as f64 * f64::from(FIRING_US);
                    // fire where the decoder will put the point (0.01° steps)
                    let az = ((f64::from(az_cdeg) + dt * deg_per_us * 100.0).round() * 0.01)
                        .to_radians() as f32;
                    let w = VERTICAL_DEG[laser].to_radians();
                    let d = [w.cos() * az.cos(), -w.cos() * az.sin(), w.sin()];
                    let o = [0.0, 0.0, SENSOR_Z + VERTICAL_OFFSET_M[laser]];
                    let ch = base + 4 + (seq * 16 + laser) * 3;
                    let firing_us = self.t_us + t_block + dt;
                    if let Some((r, what)) = cast(o, d, objs) {
                        self.noise ^= self.noise << 13;
                        self.noise ^= self.noise >> 7;
                        self.noise ^= self.noise << 17;
                        let n = ((self.noise % 2001) as f32 / 1000.0 - 1.0) * 0.01;
                        let raw = ((r + n) / DISTANCE_UNIT_M).round() as u16;
                        out[ch..ch + 2].copy_from_slice(&raw.to_le_bytes());
                        out[ch + 2] = 50;
                        last_firing_us = firing_us;
                        if let Some(k) = what {
                            let t = (firing_us * 1000.0) as u64 + LATENCY_NS;
                            match hits.iter_mut().find(|h| h.0 == k) {
                                Some(h) => h.2 = t,
                                None => hits.push((k, t, t)),
                            }
                        }
                    }
                }
            }
        }
        let stamp = (self.t_us as u64 % 3_600_000_000) as u32;
        out[1200..1204].copy_from_slice(&stamp.to_le_bytes());
        out[1204] = RETURN_STRONGEST;
        out[1205] = PRODUCT_VLP16;
        let period = 24.0 * f64::from(SEQUENCE_US) + self.packet_gap_us;
        let rx = ((last_firing_us + self.host_extra_us) * 1000.0) as u64 + LATENCY_NS;
        if self.clock_frozen {
            self.host_extra_us += period;
        } else {
            self.t_us += period;
        }
        self.az_deg += period * deg_per_us;
        (out, rx, hits)
    }
}

pub fn config() -> DetectConfig {
    DetectConfig {
        mount: LidarMount {
            position_m: [0.0, 0.0, SENSOR_Z],
            ..Default::default()
        },
        ..DetectConfig::default()
    }
}
