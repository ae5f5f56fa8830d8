//! Dig cycles from the bucket trajectory, and the excavated volume of each from the stereo
//! clouds before and after it.
//!
//! The bucket tip comes from the machine state through machine-model's kinematics (the same code
//! and machine file). A dig starts when the tip goes below the ground (the map's height at the
//! tip, or the machine's ground plane where the map has nothing) and ends when the tip is back
//! above it by [`DigConfig::lift_m`] and the swing has left the dig bearing by
//! [`DigConfig::away_rad`] (the bucket is carried to the dump). The ground is compared only
//! where the bucket went (within [`DigConfig::roi_m`] of the tip's path below ground): it
//! cannot have changed elsewhere, and the rest of the map only adds sensor noise.
//!
//! The stereo camera sees the machine too: a cloud's points inside the machine's envelope at the
//! latest machine state (machine-model's `envelope`, the same as perception's) are dropped
//! before merging, and counted.
//!
//! Clouds are merged into the "current" grid whenever no dig is under way; at a dig's start the
//! current grid becomes the reference, and [`DigConfig::after_frames`] clouds after the dig's end
//! give the volume.

use crate::grid::{ElevationGrid, GridSpec};
use crate::volume::{volume, EmptyCells, VolumeError, VolumeOptions, VolumeResult};
use ipc_schema::msg::MachineState;
use machine_model::config::MachineConfig;
use machine_model::envelope::{EnvelopeBuilder, MachineEnvelope, LINK_RADIUS_M};
use machine_model::kinematics::{Kinematics, KinematicsError};
use machine_model::math::wrap_pi;

/// Tunables.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DigConfig {
    /// The tip this far below the ground starts a dig, m.
    pub below_m: f32,
    /// The tip this far above the ground (with the swing away) ends it, m.
    pub lift_m: f32,
    /// Swing away from the dig bearing that ends it, rad.
    pub away_rad: f32,
    /// Ground compared within this distance of the tip's path below ground, m.
    pub roi_m: f32,
    /// Clouds merged after a dig before its volume is computed.
    pub after_frames: u32,
}

impl Default for DigConfig {
    fn default() -> Self {
        Self {
            below_m: 0.03,
            lift_m: 0.2,
            away_rad: 20f32.to_radians(),
            roi_m: 0.4,
            after_frames: 10,
        }
    }
}

/// One finished dig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DigReport {
    /// 1, 2, …
    pub index: u32,
    /// Machine-state time the dig started and ended, ns.
    pub start_ns: u64,
    /// ns.
    pub end_ns: u64,
    /// The volume (positive: removed).
    pub volume: VolumeResult,
    /// Lowest tip height during the dig, m.
    pub lowest_tip_m: f32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Idle,
    Digging { bearing_rad: f32 },
    After { frames: u32 },
}

/// The dig tracker and its grids.
#[derive(Debug, Clone)]
pub struct DigTracker {
    cfg: DigConfig,
    phase: Phase,
    current: ElevationGrid,
    reference: ElevationGrid,
    roi: Vec<bool>,
    start_ns: u64,
    end_ns: u64,
    lowest_m: f32,
    digs: u32,
    /// Ground removed by all digs so far, m³.
    pub cumulative_m3: f64,
    /// Clouds merged.
    pub frames_merged: u64,
    envelopes: EnvelopeBuilder,
    /// The machine's envelope at the latest usable machine state.
    machine_now: Option<MachineEnvelope>,
    /// A cloud without the machine's points (reused).
    ground_pts: Vec<[f32; 3]>,
    /// Cloud points dropped as the machine's own.
    pub machine_points_dropped: u64,
}

/// The tip in the machine frame, m (machine-model's kinematics).
pub fn tip_m(kin: &Kinematics, m: &MachineState) -> Result<[f32; 3], KinematicsError> {
    let q = kin.angles_from_strokes(m.stroke_m)?;
    Ok(kin.machine_points(&q, m.swing_rad)[3])
}

impl DigTracker {
    /// A tracker over `spec` for this machine.
    pub fn new(
        machine: &MachineConfig,
        spec: GridSpec,
        cfg: DigConfig,
    ) -> Result<Self, KinematicsError> {
        Ok(Self {
            cfg,
            phase: Phase::Idle,
            current: ElevationGrid::new(spec),
            reference: ElevationGrid::new(spec),
            roi: vec![false; spec.cols * spec.rows],
            start_ns: 0,
            end_ns: 0,
            lowest_m: f32::MAX,
            digs: 0,
            cumulative_m3: 0.0,
            frames_merged: 0,
            envelopes: EnvelopeBuilder::new(machine, LINK_RADIUS_M)?,
            machine_now: None,
            ground_pts: Vec::new(),
            machine_points_dropped: 0,
        })
    }

    /// The map merged since the last dig.
    pub fn current(&self) -> &ElevationGrid {
        &self.current
    }

    /// Digs finished.
    pub fn digs(&self) -> u32 {
        self.digs
    }

    fn ground_at(&self, x: f32, y: f32) -> f32 {
        let g = if self.current.observed() > 0 {
            &self.current
        } else {
            &self.reference
        };
        g.spec()
            .index(x, y)
            .and_then(|k| g.cells().get(k))
            .filter(|c| c.count >= 3)
            .map_or(0.0, |c| c.mean_m)
    }

    /// One machine state; the phase moves on with the bucket.
    pub fn on_machine_state(&mut self, m: &MachineState) -> Result<(), KinematicsError> {
        // one pass through the kinematics: the envelope's last link ends at the tip
        let env = self.envelopes.at(m.stroke_m, m.swing_rad)?;
        let tip = env.segments[2].1;
        self.machine_now = Some(env);
        let ground = self.ground_at(tip[0], tip[1]);
        let t = m.header.time_of_validity_ns;
        match self.phase {
            Phase::Idle | Phase::After { .. } if tip[2] < ground - self.cfg.below_m => {
                // a dig starts: what was merged since the last one is the reference
                if let Phase::After { .. } = self.phase {
                    // the previous dig's volume was not computed yet: too few clouds came
                    log::warn!("a dig started before the previous one's after-scan was complete");
                }
                std::mem::swap(&mut self.reference, &mut self.current);
                self.current.clear();
                self.roi.fill(false);
                self.start_ns = t;
                self.lowest_m = tip[2];
                self.phase = Phase::Digging {
                    bearing_rad: m.swing_rad,
                };
                self.mark_roi(tip);
            }
            Phase::Digging { bearing_rad } => {
                self.lowest_m = self.lowest_m.min(tip[2]);
                if tip[2] < ground + 0.05 {
                    self.mark_roi(tip);
                }
                let away = wrap_pi(m.swing_rad - bearing_rad).abs() > self.cfg.away_rad;
                if away && tip[2] > ground + self.cfg.lift_m {
                    self.end_ns = t;
                    self.phase = Phase::After { frames: 0 };
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn mark_roi(&mut self, tip: [f32; 3]) {
        let s = *self.current.spec();
        let r = (self.cfg.roi_m / s.cell_m).ceil() as i64;
        let Some(k) = s.index(tip[0], tip[1]) else {
            return;
        };
        let (c0, r0) = ((k % s.cols) as i64, (k / s.cols) as i64);
        for dr in -r..=r {
            for dc in -r..=r {
                let (c, rr) = (c0 + dc, r0 + dr);
                if c >= 0
                    && rr >= 0
                    && (c as usize) < s.cols
                    && (rr as usize) < s.rows
                    && dr * dr + dc * dc <= r * r
                {
                    self.roi[rr as usize * s.cols + c as usize] = true;
                }
            }
        }
    }

    /// One ground cloud (machine frame). Returns a finished dig's report when this cloud
    /// completed its after-scan.
    pub fn on_cloud(&mut self, pts: &[[f32; 3]]) -> Option<Result<DigReport, VolumeError>> {
        if let Phase::Digging { .. } = self.phase {
            return None; // the ground is changing under the bucket
        }
        self.ground_pts.clear();
        match &self.machine_now {
            Some(env) => {
                self.ground_pts
                    .extend(pts.iter().filter(|p| !env.contains(**p)).copied());
                self.machine_points_dropped += (pts.len() - self.ground_pts.len()) as u64;
            }
            None => self.ground_pts.extend_from_slice(pts),
        }
        self.current.insert(&self.ground_pts);
        self.frames_merged += 1;
        let Phase::After { frames } = self.phase else {
            return None;
        };
        let frames = frames + 1;
        if frames < self.cfg.after_frames {
            self.phase = Phase::After { frames };
            return None;
        }
        self.phase = Phase::Idle;
        self.digs += 1;
        let r = self.roi_volume().map(|v| {
            self.cumulative_m3 += v.volume_m3;
            DigReport {
                index: self.digs,
                start_ns: self.start_ns,
                end_ns: self.end_ns,
                volume: v,
                lowest_tip_m: self.lowest_m,
            }
        });
        Some(r)
    }

    fn roi_volume(&self) -> Result<VolumeResult, VolumeError> {
        let mut before = self.reference.clone();
        let mut after = self.current.clone();
        for (k, inside) in self.roi.iter().enumerate() {
            if !inside {
                before.forget(k);
                after.forget(k);
            }
        }
        volume(
            &before,
            &after,
            &VolumeOptions {
                empty: EmptyCells::Interpolate,
                // the bucket's path is the region of change: no significance mask inside it
                // (in a deep trench the walls' variance would hide a shallow new cut)
                change_sigma: None,
                ..Default::default()
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use machine_model::kinematics::JointAngles;

    fn state(kin: &Kinematics, t_ms: u64, q_deg: [f32; 3], swing_deg: f32) -> MachineState {
        let q = JointAngles::from_array(q_deg.map(f32::to_radians));
        let mut m = MachineState {
            stroke_m: kin.strokes_from_angles(&q),
            swing_rad: swing_deg.to_radians(),
            ..Default::default()
        };
        m.header.time_of_validity_ns = t_ms * 1_000_000;
        m
    }

    fn ground(trench: Option<([f32; 2], f32)>) -> Vec<[f32; 3]> {
        let mut v = Vec::new();
        for i in 0..160 {
            for j in 0..200 {
                let (x, y) = (
                    0.5 + 0.0125 + 0.025 * i as f32,
                    -2.5 + 0.0125 + 0.025 * j as f32,
                );
                let z = match trench {
                    Some((c, d)) if (x - c[0]).abs() < 0.2 && (y - c[1]).abs() < 0.2 => -d,
                    _ => 0.0,
                };
                v.push([x, y, z]);
            }
        }
        v
    }

    #[test]
    fn a_dig_is_found_from_the_bucket_and_its_volume_measured() {
        let machine = MachineConfig::thesis_default().expect("machine");
        let spec = GridSpec::covering(0.5, -2.5, 4.5, 2.5, 0.05).expect("spec");
        let mut d = DigTracker::new(&machine, spec, DigConfig::default()).expect("tracker");
        let kin = Kinematics::new(&machine).expect("kin");
        let (low, high) = ([-10.0, -75.0, -60.0], [35.0, -80.0, -120.0]);
        let tip = tip_m(&kin, &state(&kin, 0, low, 0.0)).expect("tip");
        assert!(
            tip[2] < -0.1,
            "the test pose must reach below the ground: {tip:?}"
        );
        let up = tip_m(&kin, &state(&kin, 0, high, 0.0)).expect("tip");
        assert!(up[2] > 0.3, "{up:?}");
        // idle above the ground; clouds merged
        d.on_machine_state(&state(&kin, 0, high, 0.0))
            .expect("state");
        for _ in 0..5 {
            assert!(d.on_cloud(&ground(None)).is_none());
        }
        // the dig: the bucket goes down (clouds during it are not merged), lifts, swings away
        d.on_machine_state(&state(&kin, 10, low, 0.0))
            .expect("state");
        assert!(d.on_cloud(&ground(None)).is_none());
        d.on_machine_state(&state(&kin, 20, high, 0.0))
            .expect("state");
        d.on_machine_state(&state(&kin, 30, high, 40.0))
            .expect("state");
        // the after-scan: a 0.4 x 0.4 x 0.1 m trench where the tip was
        let trench = Some(([tip[0], tip[1]], 0.1));
        let mut report = None;
        for k in 0..DigConfig::default().after_frames {
            let r = d.on_cloud(&ground(trench));
            if k + 1 < DigConfig::default().after_frames {
                assert!(r.is_none());
            } else {
                report = r;
            }
        }
        let r = report
            .expect("a report after the after-scan")
            .expect("a volume");
        assert_eq!(r.index, 1);
        assert!((r.volume.volume_m3 - 0.016).abs() < 0.0005, "{r:?}");
        assert!((d.cumulative_m3 - r.volume.volume_m3).abs() < 1e-12);
        assert!(r.lowest_tip_m < -0.1);
        assert_eq!((r.start_ns, r.end_ns), (10_000_000, 30_000_000));
    }

    /// The stereo camera's view of the arm hanging over the ground is not ground: points 0.1 m
    /// from the arm's line (inside the envelope) are dropped and counted, the ground under the
    /// arm keeps its height; without a machine state nothing is dropped.
    #[test]
    fn the_machines_own_points_are_not_merged_as_ground() {
        let machine = MachineConfig::thesis_default().expect("machine");
        let spec = GridSpec::covering(0.5, -2.5, 4.5, 2.5, 0.05).expect("spec");
        let kin = Kinematics::new(&machine).expect("kin");
        let high = [35.0, -80.0, -120.0];
        let m = state(&kin, 0, high, 0.0);
        let q = kin.angles_from_strokes(m.stroke_m).expect("angles");
        let [_, p1, p2, _] = kin.machine_points(&q, 0.0);
        // 40 points along the arm (P1 → P2), 0.1 m to its side
        let arm: Vec<[f32; 3]> = (0..40)
            .map(|k| {
                let t = k as f32 / 39.0;
                [
                    p1[0] + t * (p2[0] - p1[0]),
                    0.1,
                    p1[2] + t * (p2[2] - p1[2]),
                ]
            })
            .collect();
        assert!(
            arm.iter().all(|p| p[2] > 0.3),
            "the arm is above the ground"
        );
        let mut cloud = ground(None);
        cloud.extend(&arm);
        let mut d = DigTracker::new(&machine, spec, DigConfig::default()).expect("tracker");
        d.on_machine_state(&m).expect("state");
        assert!(d.on_cloud(&cloud).is_none());
        // and the ground under the upper structure (within its 0.8 m radius), which no sensor
        // sees on a real machine
        let under_body = ground(None)
            .iter()
            .filter(|p| p[0].hypot(p[1]) <= 0.8)
            .count() as u64;
        assert_eq!(d.machine_points_dropped, 40 + under_body);
        let g = d.current();
        let k = g.spec().index(p2[0], 0.1).expect("in the grid");
        assert!(g.cells()[k].mean_m.abs() < 1e-6, "{:?}", g.cells()[k]);
        // no machine state yet: every point is merged, the arm's too
        let mut blind = DigTracker::new(&machine, spec, DigConfig::default()).expect("tracker");
        assert!(blind.on_cloud(&cloud).is_none());
        assert_eq!(blind.machine_points_dropped, 0);
        let k = blind
            .current()
            .spec()
            .index(p2[0], 0.1)
            .expect("in the grid");
        assert!(blind.current().cells()[k].mean_m > 0.1);
    }
}
