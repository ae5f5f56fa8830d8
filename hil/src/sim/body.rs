//! The excavator's own solid body in the scene, so that the simulated VLP-16 and stereo camera
//! see the machine as the real sensors do: the undercarriage (two tracks, fixed in the machine
//! frame), the upper structure (a cylinder about the swing axis of the machine file's
//! `body_radius_m` and `body_height_m`), the boom and arm (capsules along the links) and the
//! bucket (a box along the bucket link, the machine file's `bucket_width_m` wide), posed from
//! the simulator's own mechanism ([`super::linkage`]). The stack's self-mask is never used here:
//! whether perception removes these returns is what the HIL checks.
//!
//! Ray tests are analytic: slabs for the boxes, a quadratic for the cylinder and each capsule's
//! side, spheres for the capsules' ends.

/// Track length, width and height, m, and the distance between the tracks' centre lines, m
/// (a 0.5 t mini excavator's undercarriage; ASSUMPTION, the thesis gives none).
pub const TRACK_SIZE_M: [f32; 3] = [1.1, 0.2, 0.3];
/// Distance between the tracks' centre lines, m (ASSUMPTION).
pub const TRACK_GAUGE_M: f32 = 0.5;
/// Height of the upper structure's underside above the ground (the slewing ring on the
/// undercarriage), m (ASSUMPTION).
pub const UPPER_UNDERSIDE_M: f32 = 0.35;
/// Radius of the boom's and the arm's capsules, m (their plates' half depth; ASSUMPTION).
pub const LINK_RADIUS_M: [f32; 2] = [0.08, 0.06];
/// The machine's reflectivity on the VLP-16's calibrated scale (painted steel; ASSUMPTION).
pub const MACHINE_REFLECTIVITY: u8 = 40;

/// Which part of the machine a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// A track of the undercarriage.
    Track,
    /// The upper structure.
    Upper,
    /// The boom.
    Boom,
    /// The arm.
    Arm,
    /// The bucket's shell.
    Bucket,
    /// The soil in the bucket.
    Load,
}

/// The machine's body at one pose, machine frame (origin on the swing axis at ground level,
/// x forward, z up), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MachineBody {
    /// The tracks' boxes (fixed in the machine frame).
    tracks: [Obb; 2],
    upper_radius_m: f32,
    upper_top_m: f32,
    /// Boom and arm: (start, end) of each capsule's axis.
    links: [([f32; 3], [f32; 3]); 2],
    /// The bucket and its soil.
    bucket: PosedBucket,
}

/// An oriented box: centre, unit axes, half sizes along them (the scene's actors use it too).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Obb {
    pub(crate) center: [f32; 3],
    pub(crate) axes: [[f32; 3]; 3],
    pub(crate) half: [f32; 3],
}

type V = [f32; 3];

use super::bucket::PosedBucket;

fn sub(a: V, b: V) -> V {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: V, b: V) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl MachineBody {
    /// The body with its links at `links_m` (boom foot, arm joint, bucket joint, bucket tip in
    /// the machine frame, as [`super::linkage::Linkage::machine_points`] gives them), the
    /// upper structure of the machine file's radius and height, and the bucket posed on the
    /// last link.
    pub fn new(
        links_m: [[f32; 3]; 4],
        upper_radius_m: f32,
        upper_top_m: f32,
        bucket: PosedBucket,
    ) -> Self {
        let [foot, c, d, _tip] = links_m;
        let half = TRACK_SIZE_M.map(|v| 0.5 * v);
        let track = |side: f32| Obb {
            center: [0.0, side * 0.5 * TRACK_GAUGE_M, half[2]],
            axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            half,
        };
        Self {
            tracks: [track(-1.0), track(1.0)],
            upper_radius_m,
            upper_top_m,
            links: [(foot, c), (c, d)],
            bucket,
        }
    }

    /// The first part of the machine the ray from `o` along the unit vector `d` meets, and
    /// where (distance along the ray, m), if any before `max_m`.
    pub fn cast(&self, o: V, d: V, max_m: f32) -> Option<(f32, Part)> {
        let mut best: Option<(f32, Part)> = None;
        let mut take = |t: Option<f32>, p: Part| {
            if let Some(t) = t.filter(|t| *t > 0.0 && *t < max_m) {
                if best.is_none_or(|(b, _)| t < b) {
                    best = Some((t, p));
                }
            }
        };
        for track in &self.tracks {
            take(ray_obb(o, d, track), Part::Track);
        }
        take(
            ray_vertical_cylinder(
                o,
                d,
                self.upper_radius_m,
                UPPER_UNDERSIDE_M,
                self.upper_top_m,
            ),
            Part::Upper,
        );
        for ((a, b), (r, p)) in self
            .links
            .iter()
            .zip(LINK_RADIUS_M.into_iter().zip([Part::Boom, Part::Arm]))
        {
            take(ray_capsule(o, d, *a, *b, r), p);
        }
        if let Some((t, soil)) = self.bucket.cast(o, d, max_m) {
            take(Some(t), if soil { Part::Load } else { Part::Bucket });
        }
        best
    }
}

/// Entry distance of a ray into an oriented box (slabs in the box's frame); None if it misses
/// or starts inside.
pub(crate) fn ray_obb(o: V, d: V, b: &Obb) -> Option<f32> {
    let rel = sub(o, b.center);
    let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
    for k in 0..3 {
        let (lo, ld) = (dot(rel, b.axes[k]), dot(d, b.axes[k]));
        let h = b.half[k];
        if ld.abs() < 1e-9 {
            if lo.abs() > h {
                return None;
            }
        } else {
            let (a, c) = ((-h - lo) / ld, (h - lo) / ld);
            t0 = t0.max(a.min(c));
            t1 = t1.min(a.max(c));
        }
    }
    (t0 <= t1 && t0 > 0.0).then_some(t0)
}

/// Entry distance into a closed vertical cylinder about the z axis, radius `r`, from `z0` to
/// `z1`: its side or its top and bottom discs.
fn ray_vertical_cylinder(o: V, d: V, r: f32, z0: f32, z1: f32) -> Option<f32> {
    let mut best: Option<f32> = None;
    let a = d[0] * d[0] + d[1] * d[1];
    if a > 1e-12 {
        let b = o[0] * d[0] + o[1] * d[1];
        let c = o[0] * o[0] + o[1] * o[1] - r * r;
        let h = b * b - a * c;
        if h >= 0.0 {
            let t = (-b - h.sqrt()) / a;
            let z = o[2] + t * d[2];
            if t > 0.0 && z >= z0 && z <= z1 {
                best = Some(t);
            }
        }
    }
    if d[2].abs() > 1e-9 {
        for zc in [z0, z1] {
            let t = (zc - o[2]) / d[2];
            let (x, y) = (o[0] + t * d[0], o[1] + t * d[1]);
            if t > 0.0 && x * x + y * y <= r * r && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        }
    }
    best
}

/// Entry distance into a sphere.
fn ray_sphere(o: V, d: V, c: V, r: f32) -> Option<f32> {
    let oc = sub(o, c);
    let b = dot(oc, d);
    let h = b * b - (dot(oc, oc) - r * r);
    (h >= 0.0).then(|| -b - h.sqrt()).filter(|t| *t > 0.0)
}

/// Entry distance into a capsule (the segment `a`-`b` swept by a ball of radius `r`): the
/// first of its side (a cylinder between the ends) and its two end spheres.
fn ray_capsule(o: V, d: V, a: V, b: V, r: f32) -> Option<f32> {
    let ba = sub(b, a);
    let oa = sub(o, a);
    let baba = dot(ba, ba);
    let bard = dot(ba, d);
    let baoa = dot(ba, oa);
    let k2 = baba - bard * bard;
    let mut best: Option<f32> = None;
    if k2 > 1e-12 && baba > 1e-12 {
        let k1 = baba * dot(oa, d) - baoa * bard;
        let k0 = baba * dot(oa, oa) - baoa * baoa - r * r * baba;
        let h = k1 * k1 - k2 * k0;
        if h >= 0.0 {
            let t = (-k1 - h.sqrt()) / k2;
            let y = baoa + t * bard;
            if t > 0.0 && y > 0.0 && y < baba {
                best = Some(t);
            }
        }
    }
    for c in [a, b] {
        if let Some(t) = ray_sphere(o, d, c, r) {
            if best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bucket() -> PosedBucket {
        let shell = super::super::bucket::BucketShell::new(
            &machine_model::config::MachineConfig::thesis_default().expect("machine"),
        );
        PosedBucket::new(&shell, [1.7, 0.0, -0.3], [1.1, 0.0, -0.3], 0.0, 0.0)
    }

    fn body() -> MachineBody {
        // boom foot at 0.25 m, boom level to 1.7 m, arm straight down, bucket pointing back
        MachineBody::new(
            [
                [0.25, 0.0, 0.55],
                [1.7, 0.0, 0.55],
                [1.7, 0.0, -0.3],
                [1.1, 0.0, -0.3],
            ],
            0.8,
            1.6,
            bucket(),
        )
    }

    /// By hand: rays at each part, and the ranges they must give.
    #[test]
    fn rays_hit_each_part_where_a_hand_calculation_says() {
        let b = body();
        // past everything, along y at x = 3
        assert!(b.cast([3.0, -3.0, 1.0], [0.0, 1.0, 0.0], 100.0).is_none());
        // horizontally at the upper structure's side from 3 m behind: 3 − 0.8
        let h = b
            .cast([-3.0, 0.0, 1.0], [1.0, 0.0, 0.0], 100.0)
            .expect("upper");
        assert_eq!(h.1, Part::Upper);
        assert!((h.0 - 2.2).abs() < 1e-5, "{h:?}");
        // down onto its roof from 3 m above the axis: 3 − 1.6
        let h = b
            .cast([0.0, 0.0, 3.0], [0.0, 0.0, -1.0], 100.0)
            .expect("roof");
        assert_eq!(h.1, Part::Upper);
        assert!((h.0 - 1.4).abs() < 1e-5, "{h:?}");
        // down onto the boom at x = 1.2: its top is 0.55 + 0.08
        let h = b
            .cast([1.2, 0.0, 3.0], [0.0, 0.0, -1.0], 100.0)
            .expect("boom");
        assert_eq!(h.1, Part::Boom);
        assert!((h.0 - (3.0 - 0.63)).abs() < 1e-5, "{h:?}");
        // along y at the arm's middle: the arm's capsule side, 0.06 before its axis
        let h = b
            .cast([1.7, -2.0, 0.1], [0.0, 1.0, 0.0], 100.0)
            .expect("arm");
        assert_eq!(h.1, Part::Arm);
        assert!((h.0 - (2.0 - 0.06)).abs() < 1e-5, "{h:?}");
        // up under the bucket at its lowest inner point (the pose's own tests place it by
        // hand): the shell is met there
        let low = bucket().to_machine([0.0, 0.0, 0.0]);
        let h = b
            .cast([low[0], 0.0, -2.0], [0.0, 0.0, 1.0], 100.0)
            .expect("bucket");
        assert_eq!(h.1, Part::Bucket);
        assert!((h.0 - (2.0 + low[2])).abs() < 1e-4, "{h:?} {low:?}");
        // and across it, inside the profile: a side plate, half the width (0.381 m) in
        let mid = bucket().to_machine([-0.05, 0.0, 0.1]);
        let h = b
            .cast([mid[0], -2.0, mid[2]], [0.0, 1.0, 0.0], 100.0)
            .expect("bucket");
        assert_eq!(h.1, Part::Bucket);
        assert!((h.0 - (2.0 - 0.1905)).abs() < 1e-5, "{h:?}");
        // along x at the tracks' height from behind: the upper structure is above them, the
        // track's back end is at −0.55
        let h = b
            .cast([-3.0, 0.25, 0.1], [1.0, 0.0, 0.0], 100.0)
            .expect("track");
        assert_eq!(h.1, Part::Track);
        assert!((h.0 - 2.45).abs() < 1e-5, "{h:?}");
        // a ray passing above everything
        assert!(b.cast([-3.0, 0.0, 2.5], [1.0, 0.0, 0.0], 100.0).is_none());
        // nothing beyond max_m
        assert!(b.cast([-3.0, 0.0, 1.0], [1.0, 0.0, 0.0], 2.0).is_none());
    }

    /// The capsule's end spheres: a ray along the boom's axis from behind the foot enters the
    /// sphere at the foot, r before it.
    #[test]
    fn capsule_ends_are_round() {
        let t = ray_capsule(
            [-1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            0.1,
        )
        .expect("hit");
        assert!((t - 0.9).abs() < 1e-6, "{t}");
        // grazing past the end sphere at 0.11 from the axis: a miss
        assert!(ray_capsule(
            [1.05, -1.0, 0.11],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            0.1
        )
        .is_none());
    }
}
