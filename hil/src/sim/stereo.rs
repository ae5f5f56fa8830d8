//! The simulated stereo camera: a pinhole camera of a ZED's resolution and field of view
//! (thesis table 3.3) casting one ray per sampled pixel into the same scene as the VLP-16 —
//! ground, piles, pits, workers, vehicles and the machine's own body — so that whatever stands
//! between the camera and the ground hides it, as it does for the real camera. Depth noise
//! grows with the square of the depth, as stereo matching's does: a disparity error of
//! `disparity_noise_px` pixels is a depth error of `z² · σ_d / (f · B)` (f the focal length in
//! pixels, B the baseline). The clouds go out in the machine frame (the driver's extrinsic
//! transform applied) on iceoryx2's `stereo_cloud` topic, from a thread of its own.
//!
//! [`CameraModel::Rays`] is the default. [`CameraModel::HeightGrid`] is the earlier model, kept
//! for comparison (`[stereo] model = "height-grid"`): the ground's height sampled on a 2.5 cm
//! grid over the dig area with a 2 % range error, seen through nothing — no wall hides a
//! trench's bottom, nothing is filled from the bucket's path, the bucket is never seen.

use super::body::MachineBody;
use super::scene::Scene;
use anyhow::Result;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::StereoPoint;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::Deserialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How the camera's clouds are made.
#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum CameraModel {
    /// The ground's height sampled on a grid over the dig area, 2 % range error, no occlusion.
    HeightGrid,
    /// The pinhole camera below, ray-cast into the scene.
    #[default]
    Rays,
}

/// The camera a scenario uses (`[stereo]`; every key has the default below).
#[derive(Debug, Clone, Copy, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct StereoCamera {
    /// How the clouds are made (default: the height grid).
    pub model: CameraModel,
    /// Optical centre (the left lens), machine frame, m. Default: on a mast at the front edge
    /// of the cab roof, 2.2 m up, on the cab's side of the boom (0.5 m left of it, where a
    /// mini excavator's cab is), so that the arm does not hide the raised bucket's inside
    /// (ASSUMPTION; the thesis fixed its camera where it saw the dig area and the bucket, fig.
    /// 5.4). On the boom's line (y = 0) the arm hid the middle of the bucket: 194 points in the
    /// opening against 464, and the bucket volume of a 4 L load 14 % high against 5 %.
    pub position_m: [f32; 3],
    /// Heading of the optical axis, deg (counter-clockwise from the machine's x axis).
    pub yaw_deg: f32,
    /// Tilt of the optical axis below the horizontal, deg.
    pub pitch_down_deg: f32,
    /// Image size, pixels (the ZED's 672 × 376 mode, table 3.3).
    pub resolution_px: [u32; 2],
    /// Horizontal and vertical field of view, deg (table 3.3: 90° × 60°).
    pub fov_deg: [f32; 2],
    /// Distance between the lenses, m (the ZED's 120 mm).
    pub baseline_m: f32,
    /// Disparity error σ, pixels (sub-pixel matching; 0.15 px gives 1.1 % at 3 m, inside the
    /// table's "< 2 % up to 3 m").
    pub disparity_noise_px: f32,
    /// Depth range, m (table 3.3: 0.5 to 25 m; 8 m keeps the cloud on the work area).
    pub range_m: [f32; 2],
    /// Frame rate, Hz.
    pub rate_hz: f32,
    /// Every `pixel_step`-th pixel in both directions is cast (the published cloud's density).
    pub pixel_step: u32,
}

impl Default for StereoCamera {
    fn default() -> Self {
        Self {
            model: CameraModel::Rays,
            position_m: [0.85, 0.5, 2.2],
            yaw_deg: 0.0,
            pitch_down_deg: 55.0,
            resolution_px: [672, 376],
            fov_deg: [90.0, 60.0],
            baseline_m: 0.12,
            disparity_noise_px: 0.15,
            range_m: [0.5, 8.0],
            rate_hz: 5.0,
            pixel_step: 3,
        }
    }
}

impl StereoCamera {
    /// What is wrong with the camera's values, if anything: (key, why).
    pub fn invalid(&self) -> Option<(&'static str, &'static str)> {
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if !finite(&self.position_m) {
            return Some(("stereo.position_m", "must be finite"));
        }
        if !(finite(&[self.yaw_deg]) && (-90.0..=90.0).contains(&self.pitch_down_deg)) {
            return Some((
                "stereo.pitch_down_deg",
                "yaw finite, pitch in [-90, 90] deg",
            ));
        }
        if self.resolution_px.iter().any(|r| !(16..=4096).contains(r)) {
            return Some(("stereo.resolution_px", "each in 16..=4096 pixels"));
        }
        if self.fov_deg.iter().any(|f| !(*f > 1.0 && *f < 170.0)) {
            return Some(("stereo.fov_deg", "each in (1, 170) deg"));
        }
        if !(self.baseline_m > 0.01 && self.baseline_m < 2.0) {
            return Some(("stereo.baseline_m", "in (0.01, 2) m"));
        }
        if !(self.disparity_noise_px >= 0.0 && self.disparity_noise_px < 5.0) {
            return Some(("stereo.disparity_noise_px", "in [0, 5) pixels"));
        }
        let [near, far] = self.range_m;
        if !(near > 0.0 && far > near && far <= 100.0) {
            return Some(("stereo.range_m", "0 < near < far ≤ 100 m"));
        }
        if !(self.rate_hz > 0.1 && self.rate_hz <= 100.0) {
            return Some(("stereo.rate_hz", "in (0.1, 100] Hz"));
        }
        let rays = (self.resolution_px[0] / self.pixel_step.max(1)) as usize
            * (self.resolution_px[1] / self.pixel_step.max(1)) as usize;
        if self.pixel_step == 0 || rays > ipc_schema::msg::STEREO_CAPACITY {
            return Some((
                "stereo.pixel_step",
                "at least 1, and few enough rays for one stereo message (65,536)",
            ));
        }
        None
    }

    /// Focal length, pixels (from the horizontal field of view).
    pub fn focal_px(&self) -> f32 {
        0.5 * self.resolution_px[0] as f32 / (0.5 * self.fov_deg[0]).to_radians().tan()
    }

    /// The depth error σ at depth `z_m`, m.
    pub fn depth_sigma_m(&self, z_m: f32) -> f32 {
        z_m * z_m * self.disparity_noise_px / (self.focal_px() * self.baseline_m)
    }

    /// The camera's axes in the machine frame: forward (optical axis), left, up.
    fn axes(&self) -> [[f32; 3]; 3] {
        let (sy, cy) = self.yaw_deg.to_radians().sin_cos();
        let (sp, cp) = self.pitch_down_deg.to_radians().sin_cos();
        let forward = [cp * cy, cp * sy, -sp];
        let left = [-sy, cy, 0.0];
        let up = [sp * cy, sp * sy, cp];
        [forward, left, up]
    }

    /// Unit ray through pixel (`u`, `v`) (0, 0 top left), machine frame, and its depth per
    /// unit of range (the cosine to the optical axis).
    fn ray(&self, u: f32, v: f32) -> ([f32; 3], f32) {
        let f = self.focal_px();
        let [w, h] = self.resolution_px.map(|p| p as f32);
        let (x, y) = ((0.5 * w - u) / f, (0.5 * h - v) / f); // left, up per unit depth
        let [fw, l, up] = self.axes();
        let d = [0, 1, 2].map(|i| fw[i] + x * l[i] + y * up[i]);
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        (d.map(|c| c / n), 1.0 / n)
    }
}

/// One depth cloud: a ray per `pixel_step`-th pixel into `scene` (its machine body included),
/// the first surface hit within the depth range, moved along its ray by a depth error drawn
/// from `unit` (σ 1) × [`StereoCamera::depth_sigma_m`]. Pixels that see nothing (sky, beyond
/// the range) give no point, as the camera's invalid depths. Points in the machine frame.
pub fn depth_cloud(
    cam: &StereoCamera,
    scene: &Scene,
    rng: &mut impl rand::Rng,
    unit: &Normal<f32>,
) -> Vec<StereoPoint> {
    let step = cam.pixel_step.max(1);
    let [w, h] = cam.resolution_px;
    let mut pts: Vec<StereoPoint> = Vec::with_capacity(((w / step) * (h / step)) as usize);
    let o = cam.position_m;
    let [near, far] = cam.range_m;
    for row in (step / 2..h).step_by(step as usize) {
        for col in (step / 2..w).step_by(step as usize) {
            let (d, depth_per_m) = cam.ray(col as f32 + 0.5, row as f32 + 0.5);
            let Some(hit) = scene.cast(o, d, far / depth_per_m) else {
                continue;
            };
            let z = hit.range_m * depth_per_m;
            if z < near {
                continue;
            }
            let z_noisy = (z + cam.depth_sigma_m(z) * unit.sample(rng)).max(near);
            let r = z_noisy / depth_per_m;
            let rgba = if hit.machine.is_some() {
                0xD4A017FF // the machine's yellow
            } else if hit.actor.is_some() {
                0xFF6600FF // a high-visibility vest
            } else {
                0x8B5A2BFF // soil
            };
            pts.push(StereoPoint {
                x_m: o[0] + d[0] * r,
                y_m: o[1] + d[1] * r,
                z_m: o[2] + d[2] * r,
                rgba,
            });
        }
    }
    pts
}

/// Range error σ of the height-grid model, relative (2 % of the range, ch. 3.4.2).
pub const HEIGHT_GRID_ERROR: f32 = 0.02;
/// Where the height-grid model looks from, machine frame, m.
const HEIGHT_GRID_CAMERA_M: [f32; 3] = [0.0, 0.0, 2.2];
/// Grid step of the height-grid model over the dig area, m.
const HEIGHT_GRID_STEP_M: f32 = 0.025;

/// One cloud of the height-grid model ([`CameraModel::HeightGrid`]): the dig area (0.8..4.0 m
/// ahead, ±2.0 m across, every 2.5 cm: about 20,500 points), the ground's height under each
/// grid point moved along the line from the camera by a relative range error drawn from `unit`
/// (σ 1) × [`HEIGHT_GRID_ERROR`]. Nothing hides anything.
pub fn height_grid_cloud(
    scene: &Scene,
    rng: &mut impl rand::Rng,
    unit: &Normal<f32>,
) -> Vec<StereoPoint> {
    let cam = HEIGHT_GRID_CAMERA_M;
    let mut pts: Vec<StereoPoint> = Vec::with_capacity(20_480);
    let mut x = 0.8f32;
    while x < 4.0 {
        let mut y = -2.0f32;
        while y < 2.0 {
            let z = scene.height([x, y]);
            let d = [x - cam[0], y - cam[1], z - cam[2]];
            let e = 1.0 + HEIGHT_GRID_ERROR * unit.sample(rng);
            pts.push(StereoPoint {
                x_m: cam[0] + d[0] * e,
                y_m: cam[1] + d[1] * e,
                z_m: cam[2] + d[2] * e,
                rgba: 0x8B5A2BFF,
            });
            y += HEIGHT_GRID_STEP_M;
        }
        x += HEIGHT_GRID_STEP_M;
    }
    pts
}

/// Starts the camera thread on namespace `ns`: a cloud at the camera's rate from `start`, of
/// the latest `scene` with the machine's body at its latest pose (`machine`), until `done`;
/// returns the clouds published.
pub fn spawn(
    ns: String,
    cam: StereoCamera,
    scene: Arc<Mutex<Scene>>,
    machine: Arc<Mutex<Option<MachineBody>>>,
    done: Arc<AtomicBool>,
    start: Instant,
    seed: u64,
) -> JoinHandle<Result<u64>> {
    std::thread::spawn(move || -> Result<u64> {
        let ipc = ipc_schema::transport::Ipc::open("hil-stereo", &ns)?;
        let mut publisher =
            ipc_schema::transport::stereo_cloud(&ipc)?.publisher(SourceId::StereoDriver)?;
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed ^ 0x57E2);
        let unit = Normal::new(0.0f32, 1.0)?;
        let period = Duration::from_secs_f64(1.0 / f64::from(cam.rate_hz));
        let mut n_pub = 0u64;
        let mut k = 0u32;
        while !done.load(Ordering::Relaxed) {
            let due = start + period * k;
            k += 1;
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            let mut snapshot = match scene.lock() {
                Ok(s) => s.clone(),
                Err(_) => anyhow::bail!("scene lock poisoned"),
            };
            if let Ok(body) = machine.lock() {
                snapshot.set_machine(*body);
            }
            snapshot.set_time(start.elapsed().as_secs_f32());
            let tov = ipc_schema::clock::monotonic_ns();
            let pts = match cam.model {
                CameraModel::Rays => depth_cloud(&cam, &snapshot, &mut rng, &unit),
                CameraModel::HeightGrid => height_grid_cloud(&snapshot, &mut rng, &unit),
            };
            let n = pts.len().min(ipc_schema::msg::STEREO_CAPACITY);
            let r = publisher.publish(tov, ipc_schema::clock::monotonic_ns(), |m| {
                m.frame_index = k;
                m.point_count = n as u32;
                m.points[..n].copy_from_slice(&pts[..n]);
            });
            match r {
                Ok(_) => n_pub += 1,
                Err(e) => log::warn!("stereo cloud not published: {e}"),
            }
        }
        Ok(n_pub)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    fn flat() -> Scenario {
        Scenario::parse("name='t'\ndescription='t'\nduration_s=1\n", "t").expect("scenario")
    }

    /// By hand: the ZED's focal length at 672 px over 90° is 336 px, so 0.15 px of disparity
    /// error at 3 m is 9 × 0.15 / (336 × 0.12) = 3.35 cm (1.1 %), and a quarter of that at 1.5 m.
    #[test]
    fn depth_error_grows_with_the_square_of_the_depth() {
        let c = StereoCamera::default();
        assert!((c.focal_px() - 336.0).abs() < 1e-3);
        assert!((c.depth_sigma_m(3.0) - 0.033_482).abs() < 1e-5);
        assert!((c.depth_sigma_m(1.5) * 4.0 - c.depth_sigma_m(3.0)).abs() < 1e-6);
    }

    /// The centre pixel looks along the optical axis: pitched 55° down from 2.2 m, it meets
    /// flat ground 2.2 / tan 55° = 1.540 m ahead of the camera; without noise, exactly.
    #[test]
    fn the_centre_ray_meets_the_ground_where_the_pitch_says() {
        let cam = StereoCamera {
            disparity_noise_px: 0.0,
            ..Default::default()
        };
        let (d, depth_per_m) = cam.ray(336.0, 188.0);
        assert!((depth_per_m - 1.0).abs() < 1e-6);
        let scene = Scene::new(&flat());
        let hit = scene.cast(cam.position_m, d, 100.0).expect("ground");
        let x = cam.position_m[0] + d[0] * hit.range_m;
        assert!(
            (x - (0.85 + 2.2 / 55f32.to_radians().tan())).abs() < 1e-3,
            "{x}"
        );
        // and the noise-free cloud of flat ground lies on it
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let unit = Normal::new(0.0f32, 1.0).expect("σ");
        let pts = depth_cloud(&cam, &scene, &mut rng, &unit);
        assert!(pts.len() > 20_000, "{}", pts.len());
        assert!(pts.iter().all(|p| p.z_m.abs() < 1e-3), "all on the ground");
    }

    /// A worker in front of the camera hides the ground behind him: the cloud has points on
    /// him (his colour) and none on the ground in his shadow, which it has without him.
    #[test]
    fn a_worker_hides_the_ground_behind_him() {
        let cam = StereoCamera {
            disparity_noise_px: 0.0,
            position_m: [0.85, 0.0, 2.2],
            ..Default::default()
        };
        let with = Scenario::parse(
            "name='t'\ndescription='t'\nduration_s=1\n[[actor]]\nname='w'\nkind='worker'\npath=[[0, 2.5, 0.0]]\n",
            "t",
        )
        .expect("scenario");
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let unit = Normal::new(0.0f32, 1.0).expect("σ");
        // the shadow: ground from 3.0 to 3.5 m ahead, |y| < 0.1 (the ray over his top front
        // edge, 1.8 m up at x = 2.25, meets the ground 0.85 + 2.2 × 1.4 / 0.4 = 8.55 m out)
        let in_shadow = |p: &StereoPoint| {
            p.z_m.abs() < 0.05 && (3.0..3.5).contains(&p.x_m) && p.y_m.abs() < 0.1
        };
        let open = depth_cloud(&cam, &Scene::new(&flat()), &mut rng, &unit);
        assert!(open.iter().filter(|p| in_shadow(p)).count() > 20);
        let hidden = depth_cloud(&cam, &Scene::new(&with), &mut rng, &unit);
        assert_eq!(hidden.iter().filter(|p| in_shadow(p)).count(), 0);
        assert!(hidden.iter().filter(|p| p.rgba == 0xFF6600FF).count() > 100);
    }
}
