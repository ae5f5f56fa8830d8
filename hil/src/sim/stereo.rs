//! The simulated stereo camera (ZED-like depth at 5 Hz over the dig area, thesis 3.4.2): the
//! scene's ground seen from the camera with a 2 % range error, published on iceoryx2's
//! `stereo_cloud` topic from a thread of its own.

use super::scene::Scene;
use anyhow::Result;
use ipc_schema::e2e::SourceId;
use ipc_schema::msg::StereoPoint;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Stereo frame period, ms.
pub const STEREO_PERIOD_MS: u64 = 200;
/// Stereo depth error σ, relative (2 % of the range, ch. 3.4.2).
pub const STEREO_DEPTH_ERROR: f32 = 0.02;
/// The camera's position in the machine frame, m.
const CAMERA_M: [f32; 3] = [0.0, 0.0, 2.2];
/// Grid step over the dig area, m.
const STEP_M: f32 = 0.025;

/// One depth cloud of the dig area (0.8..4.0 m ahead, ±2.0 m across, every 2.5 cm: about
/// 20,500 points): the ground's height under each grid point, moved along the camera's ray by
/// a relative range error drawn from `unit` (σ 1) × [`STEREO_DEPTH_ERROR`].
pub fn depth_cloud(
    scene: &Scene,
    rng: &mut impl rand::Rng,
    unit: &Normal<f32>,
) -> Vec<StereoPoint> {
    let cam = CAMERA_M;
    let mut pts: Vec<StereoPoint> = Vec::with_capacity(20_480);
    let mut x = 0.8f32;
    while x < 4.0 {
        let mut y = -2.0f32;
        while y < 2.0 {
            let z = scene.height([x, y]);
            let d = [x - cam[0], y - cam[1], z - cam[2]];
            let e = 1.0 + STEREO_DEPTH_ERROR * unit.sample(rng);
            pts.push(StereoPoint {
                x_m: cam[0] + d[0] * e,
                y_m: cam[1] + d[1] * e,
                z_m: cam[2] + d[2] * e,
                rgba: 0x8B5A2BFF,
            });
            y += STEP_M;
        }
        x += STEP_M;
    }
    pts
}

/// Starts the camera thread on namespace `ns`: a cloud every [`STEREO_PERIOD_MS`] from
/// `start`, of the latest `scene`, until `done`; returns the clouds published.
pub fn spawn(
    ns: String,
    scene: Arc<Mutex<Scene>>,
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
        let mut n_pub = 0u64;
        let mut k = 0u64;
        while !done.load(Ordering::Relaxed) {
            let due = start + Duration::from_millis(k * STEREO_PERIOD_MS);
            k += 1;
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            let snapshot = match scene.lock() {
                Ok(s) => s.clone(),
                Err(_) => anyhow::bail!("scene lock poisoned"),
            };
            let tov = ipc_schema::clock::monotonic_ns();
            let pts = depth_cloud(&snapshot, &mut rng, &unit);
            let n = pts.len().min(ipc_schema::msg::STEREO_CAPACITY);
            let r = publisher.publish(tov, ipc_schema::clock::monotonic_ns(), |m| {
                m.frame_index = k as u32;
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
