//! The machine's envelope: the space its own body takes at one instant, for removing the
//! machine's returns from a sensor's cloud (perception before clustering the LiDAR's, mapping
//! before merging the stereo camera's into the elevation map): the boom, arm and bucket as
//! capsules around the links (from the kinematics of the current strokes and swing angle) and
//! the upper structure as a cylinder about the swing axis (the machine file's `body_radius_m`,
//! `body_height_m`). One model for both stages, so that they agree on what is the machine.

use crate::config::MachineConfig;
use crate::kinematics::{Kinematics, KinematicsError};

/// Radius of the envelope's capsules around the links that perception and mapping use, m: the
/// bucket's half width and depth (about 0.2 m) plus the distance the links move between two
/// machine states and the states' latency.
pub const LINK_RADIUS_M: f32 = 0.35;

/// The machine's envelope at one instant, machine frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MachineEnvelope {
    /// Link segments foot→P1, P1→P2, P2→tip, as (start, end), m.
    pub segments: [([f32; 3], [f32; 3]); 3],
    /// Capsule radius around each link, m.
    pub link_radius_m: f32,
    /// Upper structure: radius about the swing axis, m.
    pub body_radius_m: f32,
    /// Upper structure: top height, m.
    pub body_height_m: f32,
}

/// Builds envelopes from strokes and swing angles.
#[derive(Debug, Clone, Copy)]
pub struct EnvelopeBuilder {
    kin: Kinematics,
    body_radius_m: f32,
    body_height_m: f32,
    link_radius_m: f32,
}

impl EnvelopeBuilder {
    /// From the machine file; `link_radius_m` covers the links' width plus margin.
    pub fn new(cfg: &MachineConfig, link_radius_m: f32) -> Result<Self, KinematicsError> {
        Ok(Self {
            kin: Kinematics::new(cfg)?,
            body_radius_m: cfg.geometry.body_radius_m,
            body_height_m: cfg.geometry.body_height_m,
            link_radius_m,
        })
    }

    /// The envelope for the LVDT strokes `stroke_m` (m) and the swing angle (strokes → angles →
    /// main points, turned by the swing).
    pub fn at(
        &self,
        stroke_m: [f32; 3],
        swing_rad: f32,
    ) -> Result<MachineEnvelope, KinematicsError> {
        let q = self.kin.angles_from_strokes(stroke_m)?;
        let [foot, p1, p2, tip] = self.kin.machine_points(&q, swing_rad);
        Ok(MachineEnvelope {
            segments: [(foot, p1), (p1, p2), (p2, tip)],
            link_radius_m: self.link_radius_m,
            body_radius_m: self.body_radius_m,
            body_height_m: self.body_height_m,
        })
    }
}

impl MachineEnvelope {
    /// Whether a machine-frame point belongs to the machine.
    pub fn contains(&self, p: [f32; 3]) -> bool {
        if p[0] * p[0] + p[1] * p[1] <= self.body_radius_m * self.body_radius_m
            && p[2] <= self.body_height_m
        {
            return true;
        }
        let r2 = self.link_radius_m * self.link_radius_m;
        self.segments.iter().any(|(a, b)| {
            let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
            let len2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
            let t = if len2 > 0.0 {
                crate::math::clamp(
                    (ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / len2,
                    0.0,
                    1.0,
                )
            } else {
                0.0
            };
            let d = [ap[0] - t * ab[0], ap[1] - t * ab[1], ap[2] - t * ab[2]];
            d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r2
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// By hand: a boom from (0.25, 0, 0.55) to (1.7, 0, 0.55) with a 0.35 m capsule; a
    /// 0.8 m × 1.6 m upper structure.
    #[test]
    fn points_inside_and_outside_by_hand() {
        let e = MachineEnvelope {
            segments: [
                ([0.25, 0.0, 0.55], [1.7, 0.0, 0.55]),
                ([1.7, 0.0, 0.55], [1.7, 0.0, -0.3]),
                ([1.7, 0.0, -0.3], [1.1, 0.0, -0.3]),
            ],
            link_radius_m: 0.35,
            body_radius_m: 0.8,
            body_height_m: 1.6,
        };
        assert!(e.contains([0.5, 0.5, 1.5])); // in the upper structure (r 0.71)
        assert!(!e.contains([0.5, 0.5, 1.7])); // above it
        assert!(e.contains([1.2, 0.0, 0.89])); // 0.34 above the boom
        assert!(!e.contains([1.2, 0.0, 0.91])); // 0.36 above it
        assert!(e.contains([1.9, 0.2, 0.1])); // √(0.2² + 0.2²) = 0.28 from the arm
        assert!(!e.contains([2.0, 0.2, 0.1])); // √(0.3² + 0.2²) = 0.36 from it
    }

    #[test]
    fn the_envelope_follows_the_strokes_and_the_swing() {
        let cfg = MachineConfig::thesis_default().expect("machine");
        let b = EnvelopeBuilder::new(&cfg, 0.35).expect("builder");
        let kin = Kinematics::new(&cfg).expect("kinematics");
        let q = crate::kinematics::JointAngles::from_array([0.3, -1.6, -1.2]);
        let s = kin.strokes_from_angles(&q);
        let tip = kin.machine_points(&q, 1.0)[3];
        let e = b.at(s, 1.0).expect("envelope");
        assert!(e.contains(tip));
        // the same pose swung back to 0 does not hold that tip
        assert!(!b.at(s, 0.0).expect("envelope").contains(tip));
        assert!(b.at([f32::NAN, 0.1, 0.1], 0.0).is_err());
    }
}
