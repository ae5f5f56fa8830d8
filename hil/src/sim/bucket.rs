//! The bucket as the simulator has it: the machine file's inner profile (`[bucket]`, the CAD
//! model of thesis 5.1.3 as parameters) extruded over `geometry.bucket_width_m`, posed on the
//! simulator's own linkage (bucket joint, tip and bearing from [`super::linkage`]), and the soil
//! it holds. Everything here is the simulator's own code from the machine file's definition of
//! the model frame ([`machine_model::config::BucketShape`]); mapping's bucket measurement is not
//! used, so that its errors show.
//!
//! - The soil the bucket cuts goes into it while the edge is in the ground. Out of the ground
//!   the soil lies level in the world: the bucket holds at most the inner profile's area below
//!   the lower end of its opening (the chord from the back wall's top to the cutting edge)
//!   times the width, and whatever is more runs out over that lip ([`BucketShell::capacity_m3`];
//!   opening the bucket at the dump empties it the same way). Heaping (soil above the lip at
//!   its angle of repose) is not modelled: what the bucket carries is the struck load.
//! - Ray tests, in the model's frame: each profile segment is a strip across the width, the two
//!   side plates are the profile's polygon, the soil's surface is the level line's part inside
//!   the polygon; the opening has no face (the camera sees in).

use machine_model::config::{BucketShape, MachineConfig};

/// Chords of the bucket's circular bottom (the profile has this many + 3 vertices).
pub const ARC_STEPS: usize = 16;
const N: usize = ARC_STEPS + 3;

type V = [f32; 3];

fn dot(a: V, b: V) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: V, b: V) -> V {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The empty bucket: its inner profile in the model frame (x, z), from the top of the back wall
/// over the circular bottom and the floor to the cutting edge; the opening closes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BucketShell {
    /// Profile vertices (x, z), m.
    pub profile_m: [[f32; 2]; N],
    /// Half the inner width, m.
    pub half_width_m: f32,
    /// The bucket joint in the model frame (x, z), m.
    pub joint_m: [f32; 2],
}

/// Area of a closed polygon (shoelace), m², positive whichever way it turns.
fn area(poly: &[[f32; 2]]) -> f32 {
    let n = poly.len();
    let mut a = 0.0f32;
    for i in 0..n {
        let (p, q) = (poly[i], poly[(i + 1) % n]);
        a += p[0] * q[1] - q[0] * p[1];
    }
    0.5 * a.abs()
}

/// Whether (x, z) lies inside the closed polygon (crossing number).
fn inside(poly: &[[f32; 2]], p: [f32; 2]) -> bool {
    let n = poly.len();
    let mut c = false;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if p[0] < x {
                c = !c;
            }
        }
    }
    c
}

impl BucketShell {
    /// The machine file's bucket.
    pub fn new(cfg: &MachineConfig) -> Self {
        let BucketShape {
            radius_m: r,
            floor_m,
            back_height_m,
            back_lean_m,
            joint_in_model_m,
        } = cfg.bucket;
        let mut profile_m = [[0.0f32; 2]; N];
        profile_m[0] = [-r - back_lean_m, r + back_height_m];
        for (i, v) in profile_m[1..=ARC_STEPS + 1].iter_mut().enumerate() {
            // from the back (180°) down to the bottom (270°), centre (0, r)
            let a = std::f32::consts::PI * (1.0 + 0.5 * i as f32 / ARC_STEPS as f32);
            *v = [r * a.cos(), r + r * a.sin()];
        }
        profile_m[N - 1] = [floor_m, 0.0];
        Self {
            profile_m,
            half_width_m: 0.5 * cfg.geometry.bucket_width_m,
            joint_m: joint_in_model_m,
        }
    }

    /// The profile's area below the level `up · p = level` (`up`: the world's up in the model's
    /// x-z plane), m²: the polygon clipped by the half plane (Sutherland-Hodgman), shoelace.
    pub fn area_below_m2(&self, up: [f32; 2], level: f32) -> f32 {
        let f = |p: [f32; 2]| up[0] * p[0] + up[1] * p[1] - level;
        // at most a kept vertex and a crossing per edge: a fixed array, no allocation (this
        // runs ~40 times per bisection, twice per ECU cycle)
        let mut out = [[0.0f32; 2]; 2 * N];
        let mut n = 0;
        for i in 0..N {
            let (a, b) = (self.profile_m[i], self.profile_m[(i + 1) % N]);
            let (fa, fb) = (f(a), f(b));
            if fa <= 0.0 {
                out[n] = a;
                n += 1;
            }
            if (fa <= 0.0) != (fb <= 0.0) {
                let t = fa / (fa - fb);
                out[n] = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                n += 1;
            }
        }
        if n < 3 {
            0.0
        } else {
            area(&out[..n])
        }
    }

    /// The level where soil starts to run out: the lower end of the opening, m along `up`.
    fn lip_level(&self, up: [f32; 2]) -> f32 {
        let h = |p: [f32; 2]| up[0] * p[0] + up[1] * p[1];
        h(self.profile_m[0]).min(h(self.profile_m[N - 1]))
    }

    /// What the bucket holds with the world's up at `up` (model x-z), m³.
    pub fn capacity_m3(&self, up: [f32; 2]) -> f32 {
        self.area_below_m2(up, self.lip_level(up)) * 2.0 * self.half_width_m
    }

    /// The soil's level for `held_m3` (None: empty), m along `up`, bisected to 0.1 mm; never
    /// above the lip.
    pub fn level_for(&self, up: [f32; 2], held_m3: f32) -> Option<f32> {
        if held_m3 <= 0.0 {
            return None;
        }
        let w = 2.0 * self.half_width_m;
        let lo0 = self
            .profile_m
            .iter()
            .map(|p| up[0] * p[0] + up[1] * p[1])
            .fold(f32::MAX, f32::min);
        let (mut lo, mut hi) = (lo0, self.lip_level(up));
        if self.area_below_m2(up, hi) * w <= held_m3 {
            return Some(hi);
        }
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if self.area_below_m2(up, mid) * w < held_m3 {
                lo = mid;
            } else {
                hi = mid;
            }
            if hi - lo < 1e-4 {
                break;
            }
        }
        Some(0.5 * (lo + hi))
    }
}

/// The bucket at one pose with its soil.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosedBucket {
    shell: BucketShell,
    /// Model axes x, y, z in the machine frame (columns of model → machine).
    axes: [V; 3],
    /// Model origin in the machine frame, m.
    origin: V,
    /// The soil's level along `up` (model x-z), if any soil.
    soil: Option<([f32; 2], f32)>,
    /// Bounding sphere in the model frame: centre, radius², for a quick miss.
    bound: (V, f32),
}

impl PosedBucket {
    /// `shell` at the bucket joint `joint` and tip `tip` (machine frame, m) on bearing
    /// `swing_rad`, holding `held_m3`. The model's x-z plane is the arm plane, mirrored against
    /// the machine's side view (outwards, up) as the machine file defines it: the side view is
    /// taken as (inwards, up); the in-plane angle turns the model's joint → cutting edge onto
    /// joint → tip.
    pub fn new(shell: &BucketShell, joint: V, tip: V, swing_rad: f32, held_m3: f32) -> Self {
        let (s, c) = swing_rad.sin_cos();
        let inwards = [-c, -s, 0.0];
        let up = [0.0, 0.0, 1.0];
        let a = [tip[0] - joint[0], tip[1] - joint[1], tip[2] - joint[2]];
        let edge = shell.profile_m[N - 1];
        let j = shell.joint_m;
        let theta = dot(a, up).atan2(dot(a, inwards)) - (edge[1] - j[1]).atan2(edge[0] - j[0]);
        let (st, ct) = theta.sin_cos();
        let x = [0, 1, 2].map(|k| inwards[k] * ct + up[k] * st);
        let z = [0, 1, 2].map(|k| -inwards[k] * st + up[k] * ct);
        let y = cross(z, x);
        let axes = [x, y, z];
        // origin = joint − R · (jx, 0, jz)
        let origin = [0, 1, 2].map(|k| joint[k] - (x[k] * j[0] + z[k] * j[1]));
        // the world's up in the model frame: (x · up, z · up)
        let up_m = [x[2], z[2]];
        let soil = shell.level_for(up_m, held_m3).map(|l| (up_m, l));
        let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
        for p in &shell.profile_m {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let centre = [0.5 * (lo[0] + hi[0]), 0.0, 0.5 * (lo[1] + hi[1])];
        let r2 =
            0.25 * ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2)) + shell.half_width_m.powi(2);
        Self {
            shell: *shell,
            axes,
            origin,
            soil,
            bound: (centre, r2),
        }
    }

    /// What the bucket holds at this pose, m³.
    pub fn capacity_m3(&self) -> f32 {
        let [x, _, z] = self.axes;
        self.shell.capacity_m3([x[2], z[2]])
    }

    /// Model → machine: a model-frame point in the machine frame.
    pub fn to_machine(&self, p: V) -> V {
        let [x, y, z] = self.axes;
        [0, 1, 2].map(|k| self.origin[k] + x[k] * p[0] + y[k] * p[1] + z[k] * p[2])
    }

    /// The first surface of the bucket or its soil the ray from `o` along the unit `d` meets
    /// before `max_m`: (distance, whether it is soil).
    pub fn cast(&self, o: V, d: V, max_m: f32) -> Option<(f32, bool)> {
        let rel = [0, 1, 2].map(|k| o[k] - self.origin[k]);
        let om = self.axes.map(|a| dot(rel, a));
        let dm = self.axes.map(|a| dot(d, a));
        // quick miss: the ray passes the bounding sphere
        let (c, r2) = self.bound;
        let oc = [0, 1, 2].map(|k| om[k] - c[k]);
        let b = dot(oc, dm);
        if dot(oc, oc) - b * b > r2 || (b > 0.0 && dot(oc, oc) > r2) {
            return None;
        }
        let hw = self.shell.half_width_m;
        let poly = &self.shell.profile_m;
        let mut best: Option<(f32, bool)> = None;
        let mut take = |t: f32, soil: bool| {
            if t > 1e-5 && t < max_m && best.is_none_or(|(b, _)| t < b) {
                best = Some((t, soil));
            }
        };
        let at = |t: f32| [0, 1, 2].map(|k| om[k] + t * dm[k]);
        // the inner sheet: a strip across the width per profile segment (not the opening)
        for w in poly.windows(2) {
            let (a, b) = (w[0], w[1]);
            let e = [b[0] - a[0], b[1] - a[1]];
            let n = [-e[1], e[0]];
            let den = n[0] * dm[0] + n[1] * dm[2];
            if den.abs() < 1e-9 {
                continue;
            }
            let t = (n[0] * (a[0] - om[0]) + n[1] * (a[1] - om[2])) / den;
            let h = at(t);
            let s = ((h[0] - a[0]) * e[0] + (h[2] - a[1]) * e[1]) / (e[0] * e[0] + e[1] * e[1]);
            if (0.0..=1.0).contains(&s) && h[1].abs() <= hw {
                take(t, false);
            }
        }
        // the side plates
        if dm[1].abs() > 1e-9 {
            for y in [-hw, hw] {
                let t = (y - om[1]) / dm[1];
                let h = at(t);
                if inside(poly, [h[0], h[2]]) {
                    take(t, false);
                }
            }
        }
        // the soil's level surface
        if let Some((up, level)) = self.soil {
            let den = up[0] * dm[0] + up[1] * dm[2];
            if den.abs() > 1e-9 {
                let t = (level - (up[0] * om[0] + up[1] * om[2])) / den;
                let h = at(t);
                if h[1].abs() <= hw && inside(poly, [h[0], h[2]]) {
                    take(t, true);
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shell() -> BucketShell {
        BucketShell::new(&MachineConfig::thesis_default().expect("machine"))
    }

    /// By hand, for the machine file's bucket (r 0.2, floor 0.12, back wall 0.08 leaning
    /// 0.03, 0.381 wide), upright (model z up), below z = 0.1: the circle part from
    /// x = −0.1732 (0.2 − √(0.04 − x²) = 0.1) to 0 is −0.01732 + (0.0866 × 0.1 + 0.02 ×
    /// asin(0.866)) = 0.012284 m² (the opening's chord from (−0.23, 0.28) to (0.12, 0) is above
    /// 0.1 there but for the last 5 mm: −1e-5), and over the floor only the triangle under the
    /// chord, 0.5 × 0.12 × 0.096 = 0.00576 m²: 0.018034 m² in all.
    #[test]
    fn the_profile_area_and_the_soil_level_agree_with_a_hand_calculation() {
        let b = shell();
        let a = b.area_below_m2([0.0, 1.0], 0.1);
        // the polygon's chords cut the circle: within 0.5 %
        assert!((a - 0.018034).abs() < 0.005 * 0.018034, "{a}");
        // upright the lip (the cutting edge) is at z = 0: the level never rises above it
        assert_eq!(b.level_for([0.0, 1.0], a * 0.381), Some(0.0));
        // tilted back 30°, half the capacity: a level below the lip that holds it
        let up = [0.5, 0.75f32.sqrt()];
        let v = 0.5 * b.capacity_m3(up);
        let l = b.level_for(up, v).expect("level");
        assert!(
            l < 0.06 && (b.area_below_m2(up, l) * 0.381 - v).abs() < 1e-3 * v,
            "{l}"
        );
        // the whole polygon: the shoelace of its vertices equals the clipped area far above
        assert!((b.area_below_m2([0.0, 1.0], 10.0) - area(&b.profile_m)).abs() < 1e-7);
        assert_eq!(b.level_for([0.0, 1.0], 0.0), None);
    }

    /// The capacity at a tilt against a count of 1 mm cells inside the profile (crossing test)
    /// and below the lip: upright, the cutting edge is the lip's lower end at the bottom's
    /// height and nothing stays; tilted back, some; with the opening's chord level, the whole
    /// profile; upside down, nothing.
    #[test]
    fn the_bucket_holds_what_stays_below_its_lip() {
        let b = shell();
        let count = |up: [f32; 2]| {
            let h = |p: [f32; 2]| up[0] * p[0] + up[1] * p[1];
            let lip = h(b.profile_m[0]).min(h(b.profile_m[N - 1]));
            let mut n = 0u32;
            for i in 0..400 {
                for k in 0..400 {
                    let p = [-0.3 + 0.001 * (i as f32 + 0.5), 0.001 * (k as f32 + 0.5)];
                    if inside(&b.profile_m, p) && h(p) <= lip {
                        n += 1;
                    }
                }
            }
            n as f32 * 1e-6 * 0.381
        };
        assert!(b.capacity_m3([0.0, 1.0]) < 1e-6);
        assert!(b.capacity_m3([0.0, -1.0]) < 1e-6);
        let chord = [
            b.profile_m[N - 1][0] - b.profile_m[0][0],
            b.profile_m[N - 1][1] - b.profile_m[0][1],
        ];
        let len = chord[0].hypot(chord[1]);
        // the chord's normal away from the shell: the chord turned left
        let level = [-chord[1] / len, chord[0] / len];
        let full = area(&b.profile_m) * 0.381;
        assert!((b.capacity_m3(level) - full).abs() < 1e-6 * 0.381);
        for deg in [15f32, 30.0, 45.0] {
            let t = deg.to_radians();
            let up = [t.sin(), t.cos()];
            let (c, n) = (b.capacity_m3(up), count(up));
            assert!(c > 0.001 && c <= full, "{deg}°: {c}");
            assert!((c - n).abs() < 0.01 * n, "{deg}°: {c} vs {n} counted");
        }
    }

    /// A ray straight down into the opening of a bucket posed with its opening up meets the
    /// soil at its level; one beside the bucket meets nothing; one from below meets the shell.
    #[test]
    fn rays_meet_the_soil_inside_and_the_shell_outside() {
        let b = shell();
        // pose the joint → tip line so that the model is not turned: tip = joint + (model
        // joint → edge) mirrored, on bearing 0 (model x points at the swing axis)
        let joint = [2.0, 0.0, 1.5];
        let e = b.profile_m[N - 1];
        let j = b.joint_m;
        let tip = [joint[0] - (e[0] - j[0]), 0.0, joint[2] + (e[1] - j[1])];
        let empty = PosedBucket::new(&b, joint, tip, 0.0, 0.0);
        // the model's lowest inner point lies where the definition puts it
        let low = empty.to_machine([0.0, 0.0, 0.0]);
        assert!(
            (low[0] - (joint[0] + j[0])).abs() < 1e-5 && (low[2] - (joint[2] - j[1])).abs() < 1e-5
        );
        // tilt back so it holds soil: a held volume of 5 litres
        let held = 0.005;
        let tilted_tip = {
            // turn the joint → tip vector 30° about the y axis (edge up)
            let (s, c) = 30f32.to_radians().sin_cos();
            let a = [tip[0] - joint[0], tip[2] - joint[2]];
            [
                joint[0] + a[0] * c + a[1] * s,
                0.0,
                joint[2] - a[0] * s + a[1] * c,
            ]
        };
        let pb = PosedBucket::new(&b, joint, tilted_tip, 0.0, held);
        let (up, level) = pb.soil.expect("soil");
        let area = b.area_below_m2(up, level);
        assert!((area * 0.381 - held).abs() < 2e-5);
        // the bucket's lowest inner point, in the machine frame, and a ray down onto it
        let bottom = pb.to_machine([0.0, 0.0, 0.0]);
        let o = [bottom[0], 0.0, bottom[2] + 2.0];
        let (t, soil) = pb.cast(o, [0.0, 0.0, -1.0], 10.0).expect("hit");
        assert!(soil, "the soil lies over the bottom");
        assert!(t < 2.0 && t > 1.7, "{t}");
        // the soil's surface is level: a ray 2 cm beside meets it at the same height
        let (t2, _) = pb
            .cast([o[0] + 0.02, 0.0, o[2]], [0.0, 0.0, -1.0], 10.0)
            .expect("hit");
        assert!((t - t2).abs() < 1e-4, "{t} {t2}");
        // beside the bucket (1 m across): nothing
        assert!(pb.cast([o[0], 1.0, o[2]], [0.0, 0.0, -1.0], 10.0).is_none());
        // from below, up: the shell's underside, below the soil
        let (tu, soil_u) = pb
            .cast([bottom[0], 0.0, bottom[2] - 1.0], [0.0, 0.0, 1.0], 10.0)
            .expect("hit");
        assert!(!soil_u && (tu - 1.0).abs() < 0.01, "{tu}");
    }
}
