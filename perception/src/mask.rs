//! The machine's own points: the boom, arm and bucket (capsules around the links from the
//! kinematics of the current strokes and swing angle) and the upper structure (a cylinder about
//! the swing axis) are removed before clustering, so that the machine does not detect itself.
//! Kinematics are safety-core's (the same code, from the same machine file).

use ipc_schema::msg::MachineState;
use machine_model::config::MachineConfig;
use machine_model::kinematics::{Kinematics, KinematicsError};

/// The machine's envelope at one instant, machine frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MachineMask {
    /// Link segments foot→P1, P1→P2, P2→tip, as (start, end), m.
    pub segments: [([f32; 3], [f32; 3]); 3],
    /// Capsule radius around each link, m.
    pub link_radius_m: f32,
    /// Upper structure: radius about the swing axis, m.
    pub body_radius_m: f32,
    /// Upper structure: top height, m.
    pub body_height_m: f32,
}

/// Builds masks from machine states.
#[derive(Debug, Clone, Copy)]
pub struct MaskBuilder {
    kin: Kinematics,
    body_radius_m: f32,
    body_height_m: f32,
    link_radius_m: f32,
}

impl MaskBuilder {
    /// From the machine file; `link_radius_m` covers the links' width plus margin.
    pub fn new(cfg: &MachineConfig, link_radius_m: f32) -> Result<Self, KinematicsError> {
        Ok(Self {
            kin: Kinematics::new(cfg)?,
            body_radius_m: cfg.geometry.body_radius_m,
            body_height_m: cfg.geometry.body_height_m,
            link_radius_m,
        })
    }

    /// The mask for one machine state (strokes → angles → main points, rotated by the swing).
    pub fn mask(&self, m: &MachineState) -> Result<MachineMask, KinematicsError> {
        let q = self.kin.angles_from_strokes(m.stroke_m)?;
        let [foot, p1, p2, tip] = self.kin.machine_points(&q, m.swing_rad);
        Ok(MachineMask {
            segments: [(foot, p1), (p1, p2), (p2, tip)],
            link_radius_m: self.link_radius_m,
            body_radius_m: self.body_radius_m,
            body_height_m: self.body_height_m,
        })
    }
}

impl MachineMask {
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
                ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let d = [ap[0] - t * ab[0], ap[1] - t * ab[1], ap[2] - t * ab[2]];
            d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r2
        })
    }
}
