//! The simulated site: ground (base plane, pits and piles, and the cut the bucket makes),
//! material patches, workers and vehicles as oriented boxes, and ray casting against all of it
//! (machine frame: origin on the swing axis at ground level, x forward, z up).
//!
//! Ray casting is analytic where it can be (the base plane, the boxes) and marches in 4 cm steps,
//! refined by bisection, only over the parts of a ray that cross a pit, a pile or the dug area, so
//! that a full VLP-16 revolution (≈ 29,000 rays) costs a few milliseconds.
//! The machine's own body ([`super::body`]) is in the scene at its latest pose
//! ([`Scene::set_machine`]), so the sensors see it and whatever it hides.

use super::body::{ray_obb, MachineBody, Obb, Part, MACHINE_REFLECTIVITY};
use crate::scenario::{Actor, FeatureKind, Ground, Material, Scenario};

/// Cell size of the dug-ground grid, m.
pub const DIG_CELL_M: f32 = 0.05;
/// Half size of the square dug-ground grid around the swing axis, m.
pub const DIG_HALF_M: f32 = 5.0;
const DIG_N: usize = (2.0 * DIG_HALF_M / DIG_CELL_M) as usize;
const MARCH_STEP_M: f32 = 0.04;
/// Half the span over which the ground's normal is taken, m (one dug cell).
pub const NORMAL_SPAN_M: f32 = DIG_CELL_M;

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) ray, m.
    pub range_m: f32,
    /// The VLP-16's calibrated reflectivity for this return before noise, 0..255 counts: the
    /// ground's from its reflectance, the incidence and the range ([`super::reflect`]), an
    /// actor's or the machine's as given.
    pub reading: f32,
    /// The same seen square-on (cos θ = 1): the ground's reflectance through the range alone;
    /// an actor's or the machine's reading as given.
    pub square_on_reading: f32,
    /// Index of the actor hit, or `None` for the ground or the machine.
    pub actor: Option<usize>,
    /// Index of the material patch hit (the scenario's order), if the ground there is one.
    pub material: Option<usize>,
    /// The part of the machine hit, if it was the machine.
    pub machine: Option<Part>,
}

/// An actor's box at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxNow {
    /// Centre of the footprint, m.
    pub center_m: [f32; 2],
    /// Bottom height, m.
    pub z0_m: f32,
    /// Heading, rad.
    pub heading_rad: f32,
    /// Half length, half width, height, m.
    pub half_m: [f32; 3],
    /// Velocity, m/s.
    pub vel_m_s: [f32; 2],
}

impl BoxNow {
    /// The footprint's four corners, m.
    pub fn corners(&self) -> [[f32; 2]; 4] {
        let (s, c) = self.heading_rad.sin_cos();
        let [hl, hw, _] = self.half_m;
        [[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]].map(|[a, b]| {
            [
                self.center_m[0] + a * c - b * s,
                self.center_m[1] + a * s + b * c,
            ]
        })
    }

    /// Horizontal distance from a point to the footprint (0 inside), m.
    pub fn distance_xy(&self, p: [f32; 2]) -> f32 {
        let (s, c) = self.heading_rad.sin_cos();
        let (dx, dy) = (p[0] - self.center_m[0], p[1] - self.center_m[1]);
        let (lx, ly) = (dx * c + dy * s, -dx * s + dy * c);
        let ex = (lx.abs() - self.half_m[0]).max(0.0);
        let ey = (ly.abs() - self.half_m[1]).max(0.0);
        (ex * ex + ey * ey).sqrt()
    }

    /// Horizontal gap between two footprints (0 when they overlap), m: two actors closer than
    /// the clustering tolerance are one object to perception.
    pub fn gap_m(&self, other: &BoxNow) -> f32 {
        // separating axes of two rectangles: their edges' normals
        let axes = [self.heading_rad, other.heading_rad].map(|h| {
            let (s, c) = h.sin_cos();
            [[c, s], [-s, c]]
        });
        let (a, b) = (self.corners(), other.corners());
        let span = |k: &[[f32; 2]; 4], n: [f32; 2]| {
            k.iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
                    let d = p[0] * n[0] + p[1] * n[1];
                    (lo.min(d), hi.max(d))
                })
        };
        let separated = axes.iter().flatten().any(|&n| {
            let (sa, sb) = (span(&a, n), span(&b, n));
            sa.1 < sb.0 || sb.1 < sa.0
        });
        if !separated {
            return 0.0;
        }
        // apart: the nearest pair is a corner of one and the other's outline
        let ab = a.iter().map(|p| other.distance_xy(*p));
        let ba = b.iter().map(|p| self.distance_xy(*p));
        ab.chain(ba).fold(f32::INFINITY, f32::min)
    }
}

/// The site at one instant, plus the ground the bucket has cut so far.
#[derive(Debug, Clone)]
pub struct Scene {
    ground: Ground,
    materials: Vec<Material>,
    actors: Vec<Actor>,
    /// Boxes at the current time.
    boxes: Vec<BoxNow>,
    /// Dug depth per cell (≥ 0), m, row-major from (−half, −half).
    dug_m: Vec<f32>,
    /// Bounding box of dug cells `[x0, y0, x1, y1]`, m.
    dug_bounds: Option<[f32; 4]>,
    /// Volume removed so far, m³.
    cut_m3: f64,
    /// The machine's body at its latest pose (None: not in the scene).
    machine: Option<MachineBody>,
}

/// The bucket's cutting edge at one instant, for [`Scene::cut`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeAt {
    /// The edge's centre (the tip), machine frame, m.
    pub centre_m: [f32; 3],
    /// Unit horizontal direction along the edge.
    pub along: [f32; 2],
}

impl Scene {
    /// The scenario's site at t = 0.
    pub fn new(s: &Scenario) -> Self {
        let mut scene = Self {
            ground: s.ground.clone(),
            materials: s.material.clone(),
            actors: s.actor.clone(),
            boxes: Vec::new(),
            dug_m: vec![0.0; DIG_N * DIG_N],
            dug_bounds: None,
            cut_m3: 0.0,
            machine: None,
        };
        scene.set_time(0.0);
        scene
    }

    /// Moves the actors to time `t_s`.
    pub fn set_time(&mut self, t_s: f32) {
        self.boxes.clear();
        for a in &self.actors {
            let (c, h, v) = a.at(t_s);
            let [l, w, ht] = a.size();
            let z0 = self.base_height(c);
            self.boxes.push(BoxNow {
                center_m: c,
                z0_m: z0,
                heading_rad: h,
                half_m: [l / 2.0, w / 2.0, ht],
                vel_m_s: v,
            });
        }
    }

    /// Puts the machine's body into the scene at its pose now (or takes it out).
    pub fn set_machine(&mut self, body: Option<MachineBody>) {
        self.machine = body;
    }

    /// The actors' boxes now.
    pub fn boxes(&self) -> &[BoxNow] {
        &self.boxes
    }

    fn base_height(&self, p: [f32; 2]) -> f32 {
        self.ground.height_m + self.ground.slope[0] * p[0] + self.ground.slope[1] * p[1]
    }

    fn feature_offset(&self, p: [f32; 2]) -> f32 {
        let mut off = 0.0;
        for f in &self.ground.feature {
            let r = ((p[0] - f.center_m[0]).powi(2) + (p[1] - f.center_m[1]).powi(2)).sqrt();
            if r < f.radius_m {
                let u = r / f.radius_m;
                off += match f.kind {
                    FeatureKind::Pit => {
                        -f.amplitude_m * 0.5 * (1.0 + (std::f32::consts::PI * u).cos())
                    }
                    FeatureKind::Pile => f.amplitude_m * (1.0 - u),
                };
            }
        }
        off
    }

    fn cell(p: [f32; 2]) -> Option<usize> {
        let i = ((p[0] + DIG_HALF_M) / DIG_CELL_M).floor();
        let j = ((p[1] + DIG_HALF_M) / DIG_CELL_M).floor();
        if i >= 0.0 && j >= 0.0 && (i as usize) < DIG_N && (j as usize) < DIG_N {
            Some(j as usize * DIG_N + i as usize)
        } else {
            None
        }
    }

    /// Every cell dug so far: its centre and its height now, m.
    pub fn dug_cells(&self) -> Vec<([f32; 2], f32)> {
        self.dug_m
            .iter()
            .enumerate()
            .filter(|(_, d)| **d > 0.0)
            .map(|(k, _)| {
                let c = [
                    (k % DIG_N) as f32 * DIG_CELL_M - DIG_HALF_M + DIG_CELL_M / 2.0,
                    (k / DIG_N) as f32 * DIG_CELL_M - DIG_HALF_M + DIG_CELL_M / 2.0,
                ];
                (c, self.height(c))
            })
            .collect()
    }

    /// Ground height before any digging, m.
    pub fn undug_height(&self, p: [f32; 2]) -> f32 {
        self.base_height(p) + self.feature_offset(p)
    }

    /// Ground height now, m.
    pub fn height(&self, p: [f32; 2]) -> f32 {
        let dug = Self::cell(p).map_or(0.0, |k| self.dug_m[k]);
        self.undug_height(p) - dug
    }

    /// The ground's unit normal at `p`, from its height [`NORMAL_SPAN_M`] to either side.
    pub fn normal(&self, p: [f32; 2]) -> [f32; 3] {
        let h = NORMAL_SPAN_M;
        let dx = (self.height([p[0] + h, p[1]]) - self.height([p[0] - h, p[1]])) / (2.0 * h);
        let dy = (self.height([p[0], p[1] + h]) - self.height([p[0], p[1] - h])) / (2.0 * h);
        let len = (dx * dx + dy * dy + 1.0).sqrt();
        [-dx / len, -dy / len, 1.0 / len]
    }

    /// Material at a ground point (the last patch listed wins), if any.
    pub fn material(&self, p: [f32; 2]) -> Option<&Material> {
        self.material_index(p).and_then(|k| self.materials.get(k))
    }

    /// How many material patches the scene has.
    pub fn material_count(&self) -> usize {
        self.materials.len()
    }

    /// The index of the material patch at a ground point (the last listed wins), if any.
    pub fn material_index(&self, p: [f32; 2]) -> Option<usize> {
        self.materials.iter().rposition(|m| m.contains(p))
    }

    /// Volume removed so far, m³ (the ground truth of the excavation volume).
    pub fn cut_m3(&self) -> f64 {
        self.cut_m3
    }

    /// The bucket's cutting edge moved from `from` to `to` (each: the edge's centre and height,
    /// m, and the unit horizontal direction along the edge), `width_m` wide: every cell whose
    /// centre the edge passed over is lowered to the edge's height there (linear along the
    /// motion) where that is below it. A cell's height is its centre's, so a cell the edge only
    /// grazed keeps its height, and one it crossed is cut whatever the edge's bearing (cutting
    /// only under points of the edge's current line left cells standing between the lines in
    /// a slanted trench). Returns the volume removed by this motion, m³.
    pub fn cut(&mut self, from: EdgeAt, to: EdgeAt, width_m: f32) -> f64 {
        let h = width_m / 2.0;
        let ends = |e: &EdgeAt| {
            [
                [
                    e.centre_m[0] - e.along[0] * h,
                    e.centre_m[1] - e.along[1] * h,
                    e.centre_m[2],
                ],
                [
                    e.centre_m[0] + e.along[0] * h,
                    e.centre_m[1] + e.along[1] * h,
                    e.centre_m[2],
                ],
            ]
        };
        let ([a, b], [d, c]) = (ends(&from), ends(&to));
        self.cut_triangle(a, b, c) + self.cut_triangle(a, c, d)
    }

    fn cut_triangle(&mut self, a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> f64 {
        let det = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
        if det.abs() < 1e-9 {
            return 0.0; // no area swept
        }
        let index = |v: f32| ((v + DIG_HALF_M) / DIG_CELL_M - 0.5).floor() as i64;
        let (i0, i1) = (
            index(a[0].min(b[0]).min(c[0])),
            index(a[0].max(b[0]).max(c[0])) + 1,
        );
        let (j0, j1) = (
            index(a[1].min(b[1]).min(c[1])),
            index(a[1].max(b[1]).max(c[1])) + 1,
        );
        let mut removed = 0.0f64;
        for j in j0.max(0)..=j1.min(DIG_N as i64 - 1) {
            for i in i0.max(0)..=i1.min(DIG_N as i64 - 1) {
                let (i, j) = (i as usize, j as usize);
                let cx = i as f32 * DIG_CELL_M - DIG_HALF_M + DIG_CELL_M / 2.0;
                let cy = j as f32 * DIG_CELL_M - DIG_HALF_M + DIG_CELL_M / 2.0;
                // barycentric coordinates of the centre
                let u = ((cx - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (cy - a[1])) / det;
                let v = ((b[0] - a[0]) * (cy - a[1]) - (cx - a[0]) * (b[1] - a[1])) / det;
                if u < 0.0 || v < 0.0 || u + v > 1.0 {
                    continue;
                }
                let z = a[2] + u * (b[2] - a[2]) + v * (c[2] - a[2]);
                let idx = j * DIG_N + i;
                let want = (self.undug_height([cx, cy]) - z).max(0.0);
                if want > self.dug_m[idx] {
                    removed +=
                        f64::from(want - self.dug_m[idx]) * f64::from(DIG_CELL_M * DIG_CELL_M);
                    self.dug_m[idx] = want;
                    let (x0, y0) = (cx - DIG_CELL_M, cy - DIG_CELL_M);
                    let (x1, y1) = (cx + DIG_CELL_M, cy + DIG_CELL_M);
                    self.dug_bounds = Some(match self.dug_bounds {
                        None => [x0, y0, x1, y1],
                        Some(b) => [b[0].min(x0), b[1].min(y0), b[2].max(x1), b[3].max(y1)],
                    });
                }
            }
        }
        self.cut_m3 += removed;
        removed
    }

    /// Casts a ray from `o` along the unit vector `d` up to `max_m`.
    pub fn cast(&self, o: [f32; 3], d: [f32; 3], max_m: f32) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut tmax = max_m;
        if let Some((t, part)) = self.machine.as_ref().and_then(|m| m.cast(o, d, tmax)) {
            tmax = t;
            best = Some(Hit {
                range_m: t,
                reading: f32::from(MACHINE_REFLECTIVITY),
                square_on_reading: f32::from(MACHINE_REFLECTIVITY),
                actor: None,
                material: None,
                machine: Some(part),
            });
        }
        for (k, b) in self.boxes.iter().enumerate() {
            if let Some(t) = ray_box(o, d, b) {
                if t < tmax {
                    tmax = t;
                    best = Some(Hit {
                        range_m: t,
                        reading: f32::from(self.actors[k].reflectivity),
                        square_on_reading: f32::from(self.actors[k].reflectivity),
                        actor: Some(k),
                        material: None,
                        machine: None,
                    });
                }
            }
        }
        if let Some(t) = self.cast_ground(o, d, tmax) {
            let p = [o[0] + d[0] * t, o[1] + d[1] * t];
            let n = self.normal(p);
            let cos = -(d[0] * n[0] + d[1] * n[1] + d[2] * n[2]);
            let material = self.material_index(p);
            let rho = material
                .and_then(|k| self.materials.get(k))
                .map_or(self.ground.reflectance, |m| m.reflectance);
            best = Some(Hit {
                range_m: t,
                reading: super::reflect::diffuse_reading(rho, cos, t),
                square_on_reading: super::reflect::diffuse_reading(rho, 1.0, t),
                actor: None,
                material,
                machine: None,
            });
        }
        best
    }

    /// Regions `[x0, y0, x1, y1]` where the ground departs from the base plane.
    fn bumps(&self) -> impl Iterator<Item = [f32; 4]> + '_ {
        self.ground
            .feature
            .iter()
            .map(|f| {
                [
                    f.center_m[0] - f.radius_m,
                    f.center_m[1] - f.radius_m,
                    f.center_m[0] + f.radius_m,
                    f.center_m[1] + f.radius_m,
                ]
            })
            .chain(self.dug_bounds)
    }

    fn cast_ground(&self, o: [f32; 3], d: [f32; 3], tmax: f32) -> Option<f32> {
        let above = |t: f32| {
            let p = [o[0] + d[0] * t, o[1] + d[1] * t];
            o[2] + d[2] * t - self.height(p)
        };
        let mut best: Option<f32> = None;
        let mut in_bump_at_plane = false;
        // the base plane, analytically
        let g = &self.ground;
        let denom = d[2] - g.slope[0] * d[0] - g.slope[1] * d[1];
        let plane_t = if denom < -1e-6 {
            let t = (g.height_m + g.slope[0] * o[0] + g.slope[1] * o[1] - o[2]) / denom;
            (t > 0.0 && t < tmax).then_some(t)
        } else {
            None
        };
        let mut limit = tmax;
        for r in self.bumps() {
            let Some((t0, t1)) = slab_xy(o, d, r, limit) else {
                continue;
            };
            if let Some(pt) = plane_t {
                let p = [o[0] + d[0] * pt, o[1] + d[1] * pt];
                if p[0] >= r[0] && p[0] <= r[2] && p[1] >= r[1] && p[1] <= r[3] {
                    in_bump_at_plane = true;
                }
            }
            if let Some(t) = march(&above, t0, t1) {
                if t < limit {
                    limit = t;
                    best = Some(t);
                }
            }
        }
        if !in_bump_at_plane {
            if let Some(pt) = plane_t {
                if best.is_none_or(|b| pt < b) {
                    best = Some(pt);
                }
            }
        }
        best
    }
}

/// First zero crossing (above → below) of `f` over `[t0, t1]`, refined by bisection.
fn march(f: &impl Fn(f32) -> f32, t0: f32, t1: f32) -> Option<f32> {
    let mut a = t0;
    let mut fa = f(a);
    if fa <= 0.0 {
        return (t0 > 0.0).then_some(t0);
    }
    while a < t1 {
        let b = (a + MARCH_STEP_M).min(t1);
        let fb = f(b);
        if fb <= 0.0 {
            let (mut lo, mut hi) = (a, b);
            for _ in 0..10 {
                let m = 0.5 * (lo + hi);
                if f(m) > 0.0 {
                    lo = m;
                } else {
                    hi = m;
                }
            }
            return Some(0.5 * (lo + hi));
        }
        a = b;
        fa = fb;
    }
    let _ = fa;
    None
}

/// The ray's parameter interval inside the vertical prism over `r` = `[x0, y0, x1, y1]`.
fn slab_xy(o: [f32; 3], d: [f32; 3], r: [f32; 4], tmax: f32) -> Option<(f32, f32)> {
    let (mut t0, mut t1) = (0.0f32, tmax);
    for (k, (lo, hi)) in [(r[0], r[2]), (r[1], r[3])].into_iter().enumerate() {
        if d[k].abs() < 1e-9 {
            if o[k] < lo || o[k] > hi {
                return None;
            }
        } else {
            let (a, b) = ((lo - o[k]) / d[k], (hi - o[k]) / d[k]);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
    }
    (t0 <= t1).then_some((t0, t1))
}

/// Ray against an actor's box (its footprint turned by its heading, from its bottom up); the
/// entry distance.
fn ray_box(o: [f32; 3], d: [f32; 3], b: &BoxNow) -> Option<f32> {
    let (s, c) = b.heading_rad.sin_cos();
    let half_h = 0.5 * b.half_m[2];
    ray_obb(
        o,
        d,
        &Obb {
            center: [b.center_m[0], b.center_m[1], b.z0_m + half_h],
            axes: [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]],
            half: [b.half_m[0], b.half_m[1], half_h],
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{ActorKind, Feature};

    fn scenario(ground: Ground, actors: Vec<Actor>) -> Scenario {
        Scenario {
            name: "t".into(),
            description: "t".into(),
            duration_s: 1.0,
            seed: 1,
            ground,
            material: vec![],
            actor: actors,
            machine: Default::default(),
            lidar: None,
            stereo: Default::default(),
            coverage: None,
            train: None,
            planned_m3: None,
            fault: None,
            expect: Default::default(),
        }
    }

    fn down(elev_deg: f32, az_deg: f32) -> [f32; 3] {
        let (e, a) = (elev_deg.to_radians(), az_deg.to_radians());
        [e.cos() * a.cos(), e.cos() * a.sin(), e.sin()]
    }

    /// Hand-worked gaps: side by side, corner to corner at 45°, overlapping, crossed.
    #[test]
    fn the_gap_between_footprints() {
        let b = |x: f32, y: f32, heading_deg: f32, hl: f32, hw: f32| BoxNow {
            center_m: [x, y],
            z0_m: 0.0,
            heading_rad: heading_deg.to_radians(),
            half_m: [hl, hw, 1.8],
            vel_m_s: [0.0; 2],
        };
        let w = b(0.0, 0.0, 0.0, 0.25, 0.25);
        // side by side, centres 1 m apart: 0.5 m between the faces
        assert!((w.gap_m(&b(1.0, 0.0, 0.0, 0.25, 0.25)) - 0.5).abs() < 1e-6);
        // the other turned 45° 1 m ahead: its corner (0.25·√2 = 0.354 m from its centre along
        // x) points at w's face at x = 0.25: 1 − 0.354 − 0.25 = 0.396 m
        let d = b(1.0, 0.0, 45.0, 0.25, 0.25);
        let want = 1.0 - 0.25 * 2f32.sqrt() - 0.25;
        assert!((w.gap_m(&d) - want).abs() < 1e-5, "{}", w.gap_m(&d));
        // on the diagonal at (1, 1): its near edge lies on x + y = 2 − 0.354, w's corner
        // (0.25, 0.25) is (2 − 0.354 − 0.5)/√2 = 0.811 m from it
        let d = b(1.0, 1.0, 45.0, 0.25, 0.25);
        let want = (2.0 - 0.25 * 2f32.sqrt() - 0.5) / 2f32.sqrt();
        assert!((w.gap_m(&d) - want).abs() < 1e-5, "{}", w.gap_m(&d));
        assert_eq!(w.gap_m(&d), d.gap_m(&w));
        // overlapping, and a cross (no corner inside the other)
        assert_eq!(w.gap_m(&b(0.3, 0.0, 0.0, 0.25, 0.25)), 0.0);
        assert_eq!(
            b(0.0, 0.0, 0.0, 1.0, 0.1).gap_m(&b(0.0, 0.0, 90.0, 1.0, 0.1)),
            0.0
        );
    }

    #[test]
    fn flat_ground_range_is_height_over_sine() {
        let s = Scene::new(&scenario(Ground::default(), vec![]));
        let h = s
            .cast([0.0, 0.0, 1.8], down(-15.0, 30.0), 100.0)
            .expect("hit");
        assert!(
            (h.range_m - 1.8 / 15f32.to_radians().sin()).abs() < 1e-4,
            "{h:?}"
        );
        assert!(s.cast([0.0, 0.0, 1.8], down(5.0, 0.0), 100.0).is_none());
    }

    #[test]
    fn a_pit_is_deeper_and_a_pile_is_nearer() {
        let mut g = Ground::default();
        g.feature.push(Feature {
            kind: FeatureKind::Pit,
            center_m: [5.0, 0.0],
            radius_m: 1.5,
            amplitude_m: 0.5,
        });
        g.feature.push(Feature {
            kind: FeatureKind::Pile,
            center_m: [-5.0, 0.0],
            radius_m: 1.5,
            amplitude_m: 1.0,
        });
        let s = Scene::new(&scenario(g, vec![]));
        let flat = 1.8 / (1.8f32 / 5.0).atan().sin();
        let e = -(1.8f32 / 5.0).atan().to_degrees();
        let pit = s.cast([0.0, 0.0, 1.8], down(e, 0.0), 100.0).expect("pit");
        assert!(pit.range_m > flat + 0.3, "{pit:?} vs {flat}");
        let p = [pit.range_m * down(e, 0.0)[0], 0.0];
        assert!((1.8 + pit.range_m * down(e, 0.0)[2] - s.height(p)).abs() < 0.01);
        let pile = s
            .cast([0.0, 0.0, 1.8], down(e, 180.0), 100.0)
            .expect("pile");
        assert!(pile.range_m < flat - 0.5, "{pile:?} vs {flat}");
    }

    #[test]
    fn boxes_occlude_the_ground_and_cuts_are_counted() {
        let w = Actor {
            name: "w".into(),
            kind: ActorKind::Worker,
            size_m: None,
            path: vec![[0.0, 4.0, 0.0]],
            heading_deg: 0.0,
            reflectivity: 99,
            repeat: false,
        };
        let mut s = Scene::new(&scenario(Ground::default(), vec![w]));
        let h = s
            .cast([0.0, 0.0, 1.8], down(-10.0, 0.0), 100.0)
            .expect("hit");
        assert_eq!(h.actor, Some(0));
        assert_eq!(h.reading, 99.0);
        assert!(
            (h.range_m * down(-10.0, 0.0)[0] - 3.75).abs() < 1e-3,
            "{h:?}"
        );
        // a 0.4 m wide edge 0.2 m down dragged 0.1 m towards the machine at bearing 0: the
        // cells whose centres it passed over (x 1.925 and 1.975; y −0.175 … 0.175, 8 × 2 cells
        // of 2.5e-3 m²) go 0.2 m down: 8.0e-3 m³ (hand count)
        let at = |x: f32| EdgeAt {
            centre_m: [x, 0.0, -0.2],
            along: [0.0, 1.0],
        };
        let v = s.cut(at(2.0), at(1.9), 0.4);
        assert!((v - 8.0e-3).abs() < 1e-6, "{v}");
        assert!((s.cut_m3() - v).abs() < 1e-12);
        assert!((s.height([1.95, 0.0]) + 0.2).abs() < 1e-6);
        assert_eq!(
            s.height([2.03, 0.0]),
            0.0,
            "a cell only grazed keeps its height"
        );
        // cutting the same place again removes nothing
        assert_eq!(s.cut(at(2.0), at(1.9), 0.4), 0.0);
        // at 15° (a slanted drag), no cell the edge passed over stays standing
        let (sn, cs) = 15f32.to_radians().sin_cos();
        let on = |r: f32| EdgeAt {
            centre_m: [r * cs, r * sn, -0.2],
            along: [-sn, cs],
        };
        let mut r = 3.0;
        while r > 2.5 {
            s.cut(on(r), on(r - 0.003), 0.4);
            r -= 0.003;
        }
        for k in 0..6 {
            let rr = 2.6 + 0.06 * k as f32;
            for lat in [-0.15f32, -0.05, 0.05, 0.15] {
                let p = [rr * cs - lat * sn, rr * sn + lat * cs];
                assert!((s.height(p) + 0.2).abs() < 1e-5, "{p:?}: {}", s.height(p));
            }
        }
        let e = -(1.8f32 / 1.95).atan().to_degrees();
        let dug = s.cast([0.0, 0.0, 1.8], down(e, 0.0), 100.0).expect("dug");
        assert!(
            dug.range_m > 1.8 / (-e).to_radians().sin() + 0.05,
            "{dug:?}"
        );
    }
}
