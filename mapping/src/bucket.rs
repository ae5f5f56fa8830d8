//! Bucket volume (thesis 5.1.3-5.1.4): the empty bucket as a CAD mesh (STL), sampled to
//! ~10,000 points; a scan of the filled bucket registered onto it; gaps in the soil surface
//! filled by triangulation; the soil volume above the empty bucket's inner surface.
//!
//! Frame of the model: opening up (+z), x from the back wall towards the cutting edge, y across
//! the width, the lowest point of the inner surface at z = 0. Seen from above, every point of
//! the opening has one inner-surface height z_b(x, y) (the highest surface of the mesh there: the
//! inner skin of a CAD solid, the sheet of the parametric model); the soil volume is
//! ∫ max(0, z_soil − z_b) dA over the opening, heaped soil included.
//!
//! Crates: `cloud-io` reads and writes STL (ASCII and binary, its count checked), `spade` does
//! the Delaunay triangulation that fills the soil surface where the scan has holes (robust
//! predicates; no reason to write one).

use crate::registration::{self, Acceptance, RegisterConfig, RegisterError, Registration};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix4, Vector3};
use spade::{DelaunayTriangulation, FloatTriangulation, HasPosition, Point2, Triangulation};

/// The parametric bucket (the thesis' bucket: 15 in = 0.381 m wide; the rest of its profile
/// is not printed, so these are the proportions of a mini-excavator bucket of that width with
/// the link length of table 5.1). Profile in x-z: a flat floor from the cutting edge back to a
/// circular bottom of radius `radius_m`, which turns up into a back wall that leans out by
/// `back_lean_m` over `back_height_m`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BucketParams {
    /// Inner width, m.
    pub width_m: f64,
    /// Radius of the curved bottom, m.
    pub radius_m: f64,
    /// Flat floor from the bottom of the curve to the cutting edge, m.
    pub floor_m: f64,
    /// Straight back wall above the curve, m.
    pub back_height_m: f64,
    /// How far the back wall leans out (towards −x) over its height, m.
    pub back_lean_m: f64,
}

impl Default for BucketParams {
    fn default() -> Self {
        Self {
            width_m: 0.381,
            radius_m: 0.20,
            floor_m: 0.12,
            back_height_m: 0.08,
            back_lean_m: 0.03,
        }
    }
}

impl BucketParams {
    /// The machine file's bucket (`[bucket]` and `geometry.bucket_width_m`).
    pub fn of_machine(cfg: &machine_model::config::MachineConfig) -> Self {
        let b = &cfg.bucket;
        Self {
            width_m: f64::from(cfg.geometry.bucket_width_m),
            radius_m: f64::from(b.radius_m),
            floor_m: f64::from(b.floor_m),
            back_height_m: f64::from(b.back_height_m),
            back_lean_m: f64::from(b.back_lean_m),
        }
    }

    /// The inner profile from the top of the back wall to the cutting edge, (x, z), m.
    pub fn profile(&self, arc_steps: usize) -> Vec<[f64; 2]> {
        let r = self.radius_m;
        let mut v = vec![[-r - self.back_lean_m, r + self.back_height_m]];
        let n = arc_steps.max(2);
        for i in 0..=n {
            // from the back (180°) down to the bottom (270°)
            let a = std::f64::consts::PI * (1.0 + 0.5 * i as f64 / n as f64);
            v.push([r * a.cos(), r + r * a.sin()]);
        }
        v.push([self.floor_m, 0.0]);
        v
    }

    /// The inner surface height at `x`, m (None outside the opening).
    pub fn floor_z(&self, x: f64) -> Option<f64> {
        let r = self.radius_m;
        let xb = -r - self.back_lean_m;
        if x < xb || x > self.floor_m {
            None
        } else if x < -r {
            Some(r + self.back_height_m * (-r - x) / self.back_lean_m.max(1e-9))
        } else if x < 0.0 {
            Some(r - (r * r - x * x).max(0.0).sqrt())
        } else {
            Some(0.0)
        }
    }

    /// The mesh: the inner sheet (profile across the width) and the two side plates (between
    /// the profile and the strike line from the back top to the cutting edge).
    pub fn mesh(&self) -> Mesh {
        let prof = self.profile(24);
        let h = self.width_m / 2.0;
        let mut t = Vec::new();
        for w in prof.windows(2) {
            let (a, b) = (w[0], w[1]);
            let p = |q: [f64; 2], y: f64| Vector3::new(q[0], y, q[1]);
            t.push([p(a, -h), p(b, -h), p(b, h)]);
            t.push([p(a, -h), p(b, h), p(a, h)]);
        }
        // side plates: a fan from the back top over the profile
        let apex = prof[0];
        for y in [-h, h] {
            for w in prof[1..].windows(2) {
                t.push([
                    Vector3::new(apex[0], y, apex[1]),
                    Vector3::new(w[0][0], y, w[0][1]),
                    Vector3::new(w[1][0], y, w[1][1]),
                ]);
            }
        }
        // every face turned to the inside (the right-hand normal towards a point inside the
        // bucket), as the inner skin of a CAD solid is
        let inside = Vector3::new(
            0.5 * (prof[0][0] + self.floor_m),
            0.0,
            0.5 * (self.radius_m + self.back_height_m),
        );
        for tri in &mut t {
            let n = (tri[1] - tri[0]).cross(&(tri[2] - tri[0]));
            if n.dot(&(inside - tri[0])) < 0.0 {
                tri.swap(1, 2);
            }
        }
        Mesh { triangles: t }
    }
}

/// A triangle mesh, m.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// Triangles.
    pub triangles: Vec<[Vector3<f64>; 3]>,
}

/// Why a model could not be read or used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// Not an STL file, or a binary one whose count does not fit its length.
    #[error(transparent)]
    Stl(#[from] cloud_io::stl::StlError),
    /// No usable triangles.
    #[error("the model has no triangles with area")]
    Empty,
    /// Not finite.
    #[error("the model has a vertex that is not a finite number")]
    NotFinite,
    /// Nothing to measure against.
    #[error("the model has no upward inner surface (opening must face +z)")]
    NoOpening,
}

impl Mesh {
    /// Reads an STL (ASCII or binary), in metres.
    pub fn read_stl(bytes: &[u8]) -> Result<Self, ModelError> {
        let mut triangles = Vec::new();
        for t in cloud_io::stl::read(bytes)? {
            let t = t.map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])));
            if t.iter().any(|q| q.iter().any(|x| !x.is_finite())) {
                return Err(ModelError::NotFinite);
            }
            if (t[1] - t[0]).cross(&(t[2] - t[0])).norm() > 1e-12 {
                triangles.push(t);
            }
        }
        if triangles.is_empty() {
            return Err(ModelError::Empty);
        }
        Ok(Self { triangles })
    }

    /// Writes a binary STL.
    pub fn write_stl(&self, w: &mut impl std::io::Write) -> std::io::Result<()> {
        let f = |v: &Vector3<f64>| [v.x as f32, v.y as f32, v.z as f32];
        let faces: Vec<([f32; 3], cloud_io::stl::Triangle)> = self
            .triangles
            .iter()
            .map(|t| {
                let n = (t[1] - t[0]).cross(&(t[2] - t[0])).normalize();
                (f(&n), [f(&t[0]), f(&t[1]), f(&t[2])])
            })
            .collect();
        cloud_io::stl::write(w, &faces)
    }

    /// About `n` points on the surface, spread by area (5.1.3: the thesis samples its CAD
    /// mesh to ~10,000 points); the same `seed` gives the same points.
    pub fn sample(&self, n: usize, seed: u64) -> Vec<[f32; 3]> {
        self.sample_with_normals(n, seed).0
    }

    /// [`Mesh::sample`] with each point's face normal (right-hand rule: towards the inside of
    /// a bucket whose faces are oriented as a CAD solid's).
    pub fn sample_with_normals(&self, n: usize, seed: u64) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
        let areas: Vec<f64> = self
            .triangles
            .iter()
            .map(|t| 0.5 * (t[1] - t[0]).cross(&(t[2] - t[0])).norm())
            .collect();
        let total: f64 = areas.iter().sum();
        let mut rng = SplitMix(seed);
        let mut out = Vec::with_capacity(n + self.triangles.len());
        let mut normals = Vec::with_capacity(n + self.triangles.len());
        let mut carry = 0.0;
        for (t, a) in self.triangles.iter().zip(&areas) {
            let nv = (t[1] - t[0]).cross(&(t[2] - t[0])).normalize();
            // deterministic share per triangle, the fractions carried over
            carry += a / total.max(1e-300) * n as f64;
            while carry >= 1.0 {
                carry -= 1.0;
                let (mut u, mut v) = (rng.unit(), rng.unit());
                if u + v > 1.0 {
                    (u, v) = (1.0 - u, 1.0 - v);
                }
                let p = t[0] + (t[1] - t[0]) * u + (t[2] - t[0]) * v;
                out.push([p.x as f32, p.y as f32, p.z as f32]);
                normals.push([nv.x as f32, nv.y as f32, nv.z as f32]);
            }
        }
        (out, normals)
    }
}

/// splitmix64 (Steele et al.): a few lines, fixed by its seed; enough to spread samples.
struct SplitMix(u64);
impl SplitMix {
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / u64::MAX as f64
    }
}

/// The inner surface as a height field over the opening.
#[derive(Debug, Clone)]
pub struct HeightField {
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
    z: Vec<Option<f64>>,
}

impl HeightField {
    /// Rasterises the upward-facing surfaces of `mesh` (the highest at each cell centre).
    pub fn of(mesh: &Mesh, cell_m: f64) -> Result<Self, ModelError> {
        let cell = cell_m.max(1e-4);
        let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
        for t in &mesh.triangles {
            for v in t {
                lo = lo.inf(v);
                hi = hi.sup(v);
            }
        }
        let nx = (((hi.x - lo.x) / cell).ceil() as usize).clamp(1, 4096);
        let ny = (((hi.y - lo.y) / cell).ceil() as usize).clamp(1, 4096);
        let mut z = vec![None::<f64>; nx * ny];
        for t in &mesh.triangles {
            let (a, b, c) = (t[0], t[1], t[2]);
            let d = (b.x - a.x) * (c.y - a.y) - (c.x - a.x) * (b.y - a.y);
            // vertical faces (side plates) have no height field
            if d.abs() < 1e-12 {
                continue;
            }
            let i0 = (((a.x.min(b.x).min(c.x) - lo.x) / cell).floor().max(0.0)) as usize;
            let i1 = (((a.x.max(b.x).max(c.x) - lo.x) / cell).ceil() as usize).min(nx);
            let j0 = (((a.y.min(b.y).min(c.y) - lo.y) / cell).floor().max(0.0)) as usize;
            let j1 = (((a.y.max(b.y).max(c.y) - lo.y) / cell).ceil() as usize).min(ny);
            for j in j0..j1 {
                for i in i0..i1 {
                    let (px, py) = (
                        lo.x + (i as f64 + 0.5) * cell,
                        lo.y + (j as f64 + 0.5) * cell,
                    );
                    let u = ((px - a.x) * (c.y - a.y) - (c.x - a.x) * (py - a.y)) / d;
                    let v = ((b.x - a.x) * (py - a.y) - (px - a.x) * (b.y - a.y)) / d;
                    let eps = -1e-9;
                    if u >= eps && v >= eps && u + v <= 1.0 - eps {
                        let h = a.z + u * (b.z - a.z) + v * (c.z - a.z);
                        if let Some(slot) = z.get_mut(j * nx + i) {
                            *slot = Some(slot.map_or(h, |o: f64| o.max(h)));
                        }
                    }
                }
            }
        }
        if z.iter().all(Option::is_none) {
            return Err(ModelError::NoOpening);
        }
        Ok(Self {
            x0: lo.x,
            y0: lo.y,
            cell,
            nx,
            ny,
            z,
        })
    }

    fn index(&self, x: f64, y: f64) -> Option<usize> {
        let i = ((x - self.x0) / self.cell).floor();
        let j = ((y - self.y0) / self.cell).floor();
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.nx && (j as usize) < self.ny)
            .then(|| j as usize * self.nx + i as usize)
    }

    fn centre(&self, k: usize) -> (f64, f64) {
        (
            self.x0 + ((k % self.nx) as f64 + 0.5) * self.cell,
            self.y0 + ((k / self.nx) as f64 + 0.5) * self.cell,
        )
    }
}

/// What the bucket holds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BucketVolume {
    /// Soil above the inner surface, m³.
    pub volume_m3: f64,
    /// Share of the opening's cells the scan saw.
    pub coverage: f64,
    /// Cells filled from the triangulated soil surface.
    pub interpolated_cells: usize,
    /// Cells neither seen nor inside the triangulation (given the nearest seen cell's depth).
    pub missing_cells: usize,
    /// Scan points inside the opening.
    pub points_used: usize,
    /// Cell size, m.
    pub cell_m: f64,
}

struct Depth {
    p: Point2<f64>,
    d: f64,
}
impl HasPosition for Depth {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.p
    }
}

/// The soil volume of a scan already in the model's frame. `on_model(p)` says whether a point
/// lies on the bucket itself (bare inner surface, side plates, rim): such points show a cell
/// is seen but hold no soil, and never stand for the soil surface (a side plate's points rise
/// to the rim inside the outermost cells).
pub fn volume_in_frame(
    field: &HeightField,
    scan: &[[f32; 3]],
    on_model: impl Fn(&[f32; 3]) -> bool,
) -> BucketVolume {
    let n = field.z.len();
    // (cell, soil point height): a cell's soil surface is its points' median height
    let mut heights: Vec<(usize, f64)> = Vec::with_capacity(scan.len());
    let mut bare = vec![false; n];
    let mut used = 0;
    for p in scan {
        let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            continue;
        }
        if let Some(k) = field.index(x, y) {
            if field.z.get(k).copied().flatten().is_some() {
                used += 1;
                if on_model(p) {
                    bare[k] = true;
                } else {
                    heights.push((k, z));
                }
            }
        }
    }
    // The soil surface per cell: the median of its points' heights, not the mean. The stereo
    // camera's range noise (1-3 cm at the lifted bucket, growing with the square of the range)
    // carries points of the side plates and the back wall along their rays into the soil's
    // cells, all of them higher than the soil; the mean rose with them (digs-varied: +3 to
    // +6 % at the digs seen from the side), the median stands where most of the points are.
    heights.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut surface = vec![None::<f64>; n];
    for cell in heights.chunk_by(|a, b| a.0 == b.0) {
        let m = cell.len() / 2;
        let median = if cell.len() % 2 == 1 {
            cell[m].1
        } else {
            0.5 * (cell[m - 1].1 + cell[m].1)
        };
        if let Some(slot) = surface.get_mut(cell[0].0) {
            *slot = Some(median);
        }
    }
    let mut depth = vec![None::<f64>; n];
    let mut tri = DelaunayTriangulation::<Depth>::new();
    let (mut opening, mut seen) = (0usize, 0usize);
    for k in 0..n {
        let Some(zb) = field.z.get(k).copied().flatten() else {
            continue;
        };
        opening += 1;
        if surface[k].is_some() || bare[k] {
            seen += 1;
            // signed: where the soil thins out (or a seen cell is bare) the estimate scatters
            // around zero, and cutting each cell's negative side off summed the noise into
            // volume (+2 % on a 7 l load in the HIL); only the total is bounded below
            let d = surface[k].map_or(0.0, |h| h - zb);
            depth[k] = Some(d);
            let (x, y) = field.centre(k);
            // a failed insertion (a duplicate position) only loses a support point
            let _ = tri.insert(Depth {
                p: Point2::new(x, y),
                d,
            });
        }
    }
    let bary = tri.barycentric();
    let (mut vol, mut interp, mut missing) = (0.0, 0usize, 0usize);
    let area = field.cell * field.cell;
    for (k, seen_depth) in depth.iter().enumerate() {
        if field.z.get(k).copied().flatten().is_none() {
            continue;
        }
        let d = match *seen_depth {
            Some(d) => d,
            None => {
                let (x, y) = field.centre(k);
                match bary.interpolate(|v| v.data().d, Point2::new(x, y)) {
                    Some(d) => {
                        interp += 1;
                        d
                    }
                    // outside the seen cells' hull (a strip hidden by a side plate or the arm
                    // at the opening's edge): the nearest seen cell's depth, soil or bare
                    None => {
                        missing += 1;
                        tri.nearest_neighbor(Point2::new(x, y))
                            .map_or(0.0, |v| v.data().d)
                    }
                }
            }
        };
        vol += d * area;
    }
    BucketVolume {
        volume_m3: vol.max(0.0),
        coverage: seen as f64 / opening.max(1) as f64,
        interpolated_cells: interp,
        missing_cells: missing,
        points_used: used,
        cell_m: field.cell,
    }
}

/// Why a bucket volume could not be measured.
#[derive(Debug, thiserror::Error)]
pub enum BucketError {
    /// The model.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Registration could not run.
    #[error(transparent)]
    Register(#[from] RegisterError),
    /// Registration ran but is not trusted.
    #[error("the scan did not register onto the bucket model ({}); give a better --init (the bucket pose from the kinematics)", .0.verdict.reason().unwrap_or("no reason"))]
    NotConverged(Box<Registration>),
}

/// Options of a bucket measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct BucketOptions {
    /// Model sample count (5.1.3: ~10,000).
    pub samples: usize,
    /// Height-field cell, m.
    pub cell_m: f64,
    /// A scan point this close to the model's samples is the bucket, not soil, m (a few
    /// times the scan noise plus the sample spacing: soil thinner than this is not seen).
    pub on_model_m: f32,
    /// A scan point is a partner only where its surface faces within this angle of the
    /// model's there, rad: soil meeting the back wall lies within `on_model_m` of it but faces
    /// up, and without this test it pulled the fit 8 mm / 0.5° into the wall (10 % of the
    /// volume, measured on the synthetic bucket).
    pub max_normal_angle_rad: f64,
    /// Registration: point-to-plane ICP onto the one-sided inner surface (a scan point inside
    /// the bucket by more than `on_model_m`, or facing another way, is soil: no partner), a
    /// tight final partner distance, and a low fitness bar (much of a full bucket's scan is
    /// soil).
    pub register: RegisterConfig,
}

impl Default for BucketOptions {
    fn default() -> Self {
        let mut register = RegisterConfig::default();
        register.icp.max_correspondence_m = 0.05;
        register.icp.min_correspondence_m = 0.008;
        register.icp.max_iterations = 80;
        register.icp.follow_rms = false;
        // the partner set changes at the edge of the soil every step: settle at 0.05 mm
        register.icp.step_translation_m = 5e-5;
        register.icp.step_rotation_rad = 5e-5;
        register.accept = Acceptance {
            min_fitness: 0.15,
            max_rmse_m: 0.01,
            ..Acceptance::default()
        };
        Self {
            samples: 10_000,
            cell_m: 0.01,
            on_model_m: 0.008,
            max_normal_angle_rad: 25f64.to_radians(),
            register,
        }
    }
}

/// A measured bucket: volume and the registration that put the scan into the model's frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BucketMeasurement {
    /// Volume.
    pub volume: BucketVolume,
    /// Registration (scan → model).
    pub registration: Registration,
}

/// A bucket model ready to measure scans: its height field and samples made once.
#[derive(Debug, Clone)]
pub struct BucketModel {
    field: HeightField,
    samples: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    tree: ImmutableKdTree<f32, 3>,
    opts: BucketOptions,
}

impl BucketModel {
    /// The model of `mesh` under `opts`.
    pub fn new(mesh: &Mesh, opts: &BucketOptions) -> Result<Self, ModelError> {
        let field = HeightField::of(mesh, opts.cell_m)?;
        let (samples, normals) = mesh.sample_with_normals(opts.samples, 1);
        let tree = ImmutableKdTree::new_from_slice(&samples);
        Ok(Self {
            field,
            samples,
            normals,
            tree,
            opts: opts.clone(),
        })
    }

    /// Registers `scan` (from `init`, scan → model) onto the model's samples and measures the
    /// soil.
    pub fn measure(
        &self,
        scan: &[[f32; 3]],
        init: Matrix4<f64>,
    ) -> Result<BucketMeasurement, BucketError> {
        let opts = &self.opts;
        let surface = registration::OneSidedSurface {
            points: &self.samples,
            normals: &self.normals,
            inside_m: f64::from(opts.on_model_m),
            max_normal_angle_rad: opts.max_normal_angle_rad,
        };
        let reg = registration::register_onto_surface(
            scan,
            &surface,
            init,
            &opts.register.icp,
            &opts.register.accept,
        )?;
        if !reg.verdict.is_converged() {
            return Err(BucketError::NotConverged(Box::new(reg)));
        }
        let t = Matrix4::from_fn(|i, j| reg.transform[i][j]);
        let moved = registration::transformed(scan, &t);
        Ok(BucketMeasurement {
            volume: self.volume_as_posed(&moved),
            registration: reg,
        })
    }

    /// The soil of a scan already in the model's frame (no registration: the pose it was taken
    /// into the frame with is trusted).
    pub fn volume_as_posed(&self, scan: &[[f32; 3]]) -> BucketVolume {
        let tol2 = self.opts.on_model_m * self.opts.on_model_m;
        let on_model = |p: &[f32; 3]| self.tree.nearest_one::<SquaredEuclidean>(p).distance <= tol2;
        volume_in_frame(&self.field, scan, on_model)
    }
}

/// Registers `scan` (from `init`, scan → model) onto the model's samples and measures the soil.
pub fn measure(
    mesh: &Mesh,
    scan: &[[f32; 3]],
    init: Matrix4<f64>,
    opts: &BucketOptions,
) -> Result<BucketMeasurement, BucketError> {
    BucketModel::new(mesh, opts)?.measure(scan, init)
}

/// The bucket model's pose in the machine frame (model → machine) from the kinematics' bucket
/// joint and tip and the swing angle. The model's x-z plane is the arm plane; seen in the
/// machine's side view (outwards to the right, up) the model is mirrored (its opening lies to
/// the right of the joint → tip line, [`machine_model::config::BucketShape`]), so the side
/// view's coordinates are taken as (inwards, up) and the model's y points the other way than
/// the machine's left: the pose is a proper rotation. The in-plane angle turns the model's
/// joint → edge vector onto the kinematics' joint → tip vector.
pub fn model_to_machine(
    shape: &machine_model::config::BucketShape,
    joint_m: [f32; 3],
    tip_m: [f32; 3],
    swing_rad: f32,
) -> Matrix4<f64> {
    let (s, c) = f64::from(swing_rad).sin_cos();
    let radial = Vector3::new(c, s, 0.0);
    let up = Vector3::new(0.0, 0.0, 1.0);
    let inwards = -radial;
    let j = Vector3::new(
        f64::from(joint_m[0]),
        f64::from(joint_m[1]),
        f64::from(joint_m[2]),
    );
    let a = Vector3::new(
        f64::from(tip_m[0]),
        f64::from(tip_m[1]),
        f64::from(tip_m[2]),
    ) - j;
    let [jx, jz] = shape.joint_in_model_m.map(f64::from);
    let [ex, ez] = shape.edge_in_model_m().map(f64::from);
    let theta = a.dot(&up).atan2(a.dot(&inwards)) - (ez - jz).atan2(ex - jx);
    let (st, ct) = theta.sin_cos();
    let x = inwards * ct + up * st;
    let z = -inwards * st + up * ct;
    let y = z.cross(&x);
    let mut m = Matrix4::identity();
    for r in 0..3 {
        m[(r, 0)] = x[r];
        m[(r, 1)] = y[r];
        m[(r, 2)] = z[r];
    }
    let joint_model = Vector3::new(jx, 0.0, jz);
    let rot = m.fixed_view::<3, 3>(0, 0).into_owned();
    let t = j - rot * joint_model;
    for r in 0..3 {
        m[(r, 3)] = t[r];
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_parametric_bucket_round_trips_through_stl_and_samples_by_area() {
        let m = BucketParams::default().mesh();
        let mut buf = Vec::new();
        m.write_stl(&mut buf).expect("write");
        let back = Mesh::read_stl(&buf).expect("read");
        assert_eq!(back.triangles.len(), m.triangles.len());
        let s = back.sample(10_000, 7);
        assert!((9_990..=10_000).contains(&s.len()), "{}", s.len());
        assert_eq!(s, back.sample(10_000, 7));
        // every sample on the model: inside the width, above the inner surface's lowest point
        assert!(s
            .iter()
            .all(|p| p[1].abs() <= 0.191 && p[2] >= -1e-6 && p[2] <= 0.281));
    }

    #[test]
    fn the_default_bucket_is_the_machine_files() {
        let cfg = machine_model::config::MachineConfig::thesis_default().expect("machine");
        let (a, b) = (BucketParams::of_machine(&cfg), BucketParams::default());
        for (x, y) in [
            (a.width_m, b.width_m),
            (a.radius_m, b.radius_m),
            (a.floor_m, b.floor_m),
            (a.back_height_m, b.back_height_m),
            (a.back_lean_m, b.back_lean_m),
        ] {
            assert!((x - y).abs() < 1e-7, "{a:?} vs {b:?}");
        }
    }

    /// By hand: with the joint → tip vector pointing inwards and down as the model's joint →
    /// edge vector (0.481, −0.385) does in its own x-z plane, the model is not turned: its x
    /// points at the swing axis, its z up, and the edge lands on the tip. With the tip straight
    /// below the joint (a digging bucket) the opening (model z) faces the machine and up:
    /// turned by 90° − 38.7° = 51.3°, z = 0.781 · inwards + 0.625 · up.
    #[test]
    fn the_bucket_model_is_posed_on_the_joint_and_tip() {
        let shape = machine_model::config::BucketShape::default();
        let joint = [2.0f32, 0.0, 1.0];
        let m = model_to_machine(&shape, joint, [2.0 - 0.481, 0.0, 1.0 - 0.385], 0.0);
        let at = |m: &Matrix4<f64>, p: [f64; 3]| {
            let v = m * nalgebra::Vector4::new(p[0], p[1], p[2], 1.0);
            [v.x, v.y, v.z]
        };
        let edge = at(&m, [0.12, 0.0, 0.0]);
        for (a, b) in edge.iter().zip([2.0 - 0.481, 0.0, 1.0 - 0.385]) {
            assert!((a - b).abs() < 1e-6, "{edge:?}");
        }
        assert!((m[(0, 0)] + 1.0).abs() < 1e-9 && (m[(2, 2)] - 1.0).abs() < 1e-9);
        // the lowest inner point: 0.481 − 0.12 further in than the joint → edge line's end
        let low = at(&m, [0.0, 0.0, 0.0]);
        assert!((low[0] - (2.0 - 0.361)).abs() < 1e-6 && (low[2] - (1.0 - 0.385)).abs() < 1e-6);
        // digging, swung 30°: z faces the machine and up; a proper rotation; edge on the tip
        let s = 30f32.to_radians();
        let j = [1.5 * s.cos(), 1.5 * s.sin(), 0.5];
        let tip = [j[0], j[1], j[2] - 0.616];
        let m = model_to_machine(&shape, j, tip, s);
        let inwards = [-f64::from(s.cos()), -f64::from(s.sin()), 0.0];
        let z = [m[(0, 2)], m[(1, 2)], m[(2, 2)]];
        let zi = z[0] * inwards[0] + z[1] * inwards[1];
        assert!(
            (zi - 0.781).abs() < 2e-3 && (z[2] - 0.625).abs() < 2e-3,
            "{z:?}"
        );
        let r = m.fixed_view::<3, 3>(0, 0).into_owned();
        assert!((r.determinant() - 1.0).abs() < 1e-9);
        assert!((r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-9);
        let e = at(&m, [0.12, 0.0, 0.0]);
        let d = (0..3)
            .map(|k| (e[k] - f64::from(tip[k])).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d < 2e-4, "edge {e:?} vs tip {tip:?}");
    }

    #[test]
    fn the_height_field_is_the_inner_profile() {
        let b = BucketParams::default();
        let f = HeightField::of(&b.mesh(), 0.005).expect("field");
        for x in [-0.21, -0.15, -0.05, 0.0, 0.06] {
            let k = f.index(x, 0.0).expect("inside");
            let (cx, _) = f.centre(k);
            let z = f.z[k].expect("surface");
            let truth = b.floor_z(cx).expect("profile");
            // the mesh is the profile in 24 chords: within a millimetre
            assert!((z - truth).abs() < 1e-3, "x {cx}: {z} vs {truth}");
        }
    }

    #[test]
    fn corrupt_models_are_refused() {
        assert!(matches!(
            Mesh::read_stl(b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0\n"),
            Err(ModelError::Stl(_))
        ));
        assert!(Mesh::read_stl(&[0u8; 10]).is_err());
        // a mesh with only vertical faces has no opening
        let wall = Mesh {
            triangles: vec![[
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(1.0, 0.0, 0.0),
                Vector3::new(0.0, 0.0, 1.0),
            ]],
        };
        assert!(matches!(
            HeightField::of(&wall, 0.01),
            Err(ModelError::NoOpening)
        ));
    }
}
