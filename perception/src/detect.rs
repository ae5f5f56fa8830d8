//! Detection pipeline (thesis 4.2) on one whole cloud (a revolution, a PCD file): sensor →
//! machine transform, region of interest (4.2.2), the machine's own points removed, ground
//! removal ([`crate::ground`]: MSAC plane or zone-wise), Euclidean clustering with 0.4 m
//! tolerance ([`crate::cluster`]), size limits from "smaller than a human" to "larger than a
//! vehicle", and axis-aligned boxes `[x y z l w h]` from min/max (4.2.3), the nearest to the
//! machine kept when they do not all fit. The live process streams instead
//! ([`crate::stream`]: each object once per revolution, as soon as the sweep has passed it);
//! this batch form serves files, the bench and the tests. All buffers are kept between calls:
//! after the first revolution nothing allocates unless a revolution is larger than any before.

use crate::cluster::Clusterer;
use crate::ground::{GroundFit, ZoneBins};
use ipc_schema::msg::Detection;
use machine_model::config::LidarMount;

/// How the ground is modelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroundModel {
    /// One MSAC plane (thesis 4.2.1): right for flat or uniformly sloped ground.
    Plane,
    /// A plane per concentric-zone bin (Patchwork++-like): right for dug ground, piles, steps.
    Zones,
}

/// Pipeline parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectConfig {
    /// The sensor's pose in the machine frame (tripod at the boom base, 6.3.1); the machine
    /// file's `[lidar]` section.
    pub mount: LidarMount,
    /// Region of interest: horizontal radius around the sensor, m.
    pub roi_radius_m: f32,
    /// Points closer than this to the sensor are the machine or the tripod, m.
    pub min_range_m: f32,
    /// MSAC inlier threshold: distance to the ground plane, m.
    pub ground_threshold_m: f32,
    /// MSAC iterations (fixed: bounded time).
    pub ground_iterations: u32,
    /// Largest ground tilt accepted, rad.
    pub ground_max_tilt_rad: f32,
    /// Seed of the deterministic sampler.
    pub seed: u64,
    /// Ground model: one MSAC plane, or a plane per zone bin.
    pub ground: GroundModel,
    /// Euclidean clustering tolerance, m (thesis: 0.4 m).
    pub cluster_tolerance_m: f32,
    /// Fewest points in a cluster.
    pub min_points: u32,
    /// Smallest box side kept along each axis (l, w, h), m — smaller than a human is noise.
    pub min_size_m: [f32; 3],
    /// Largest box side, m — larger than a vehicle is a structure or a merge.
    pub max_size_m: [f32; 3],
}

impl Default for DetectConfig {
    fn default() -> Self {
        Self {
            mount: LidarMount::default(),
            roi_radius_m: 30.0,
            min_range_m: 1.0,
            ground_threshold_m: 0.15,
            ground_iterations: 200,
            ground_max_tilt_rad: 25f32.to_radians(),
            seed: 0x5EED_0001,
            ground: GroundModel::Zones,
            cluster_tolerance_m: 0.4,
            min_points: 4,
            min_size_m: [0.0, 0.0, 0.3],
            max_size_m: [12.0, 12.0, 4.5],
        }
    }
}

/// What one run did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DetectStats {
    /// Points in the ROI.
    pub roi_points: u32,
    /// Points removed as the machine's own.
    pub masked_points: u32,
    /// Of those, ground.
    pub ground_points: u32,
    /// Clusters found before the size filter.
    pub clusters: u32,
    /// Boxes kept.
    pub boxes: u32,
    /// Boxes dropped because the output is full.
    pub dropped_boxes: u32,
    /// Fitted ground plane `n·p + d = 0` (unit normal, up).
    pub plane: [f32; 4],
}

/// The batch detector with its reusable buffers.
#[derive(Debug, Default)]
pub struct Detector {
    cfg: DetectConfig,
    pts: Vec<[f32; 3]>,
    obstacle: Vec<u32>,
    /// The obstacle points, contiguous, and their component labels.
    obstacle_pts: Vec<[f32; 3]>,
    labels: Vec<u32>,
    bins: Vec<u32>,
    ground: GroundFit,
    clusterer: Clusterer,
    /// Per component: points, box.
    comp: Vec<(u32, [f32; 3], [f32; 3])>,
    mask: Option<machine_model::envelope::MachineEnvelope>,
    /// Boxes before the output's capacity is applied.
    candidates: Vec<Detection>,
}

/// Horizontal distance from the swing axis (the machine frame's z axis) to the nearest point of
/// a box's footprint, m: how close the object is to the machine.
pub fn distance_to_machine_m(b: &Detection) -> f32 {
    let gap = |c: f32, half: f32| (c.abs() - 0.5 * half).max(0.0);
    let (gx, gy) = (gap(b.x_m, b.l_m), gap(b.y_m, b.w_m));
    (gx * gx + gy * gy).sqrt()
}

/// Writes as many of `boxes` as fit into `out`, the nearest to the machine first when they do
/// not all fit (a full list must lose the far side of the scene, not whatever comes last in
/// the clustering's order); returns (written, dropped). Ties keep their order.
pub fn keep_nearest(boxes: &mut [Detection], out: &mut [Detection]) -> (usize, u32) {
    if boxes.len() > out.len() {
        boxes.sort_by(|a, b| distance_to_machine_m(a).total_cmp(&distance_to_machine_m(b)));
    }
    let n = boxes.len().min(out.len());
    out[..n].copy_from_slice(&boxes[..n]);
    (n, (boxes.len() - n) as u32)
}

/// Whether a cluster of `count` points with box `lo..hi` is an object (the size limits).
pub(crate) fn is_object(c: &DetectConfig, count: u32, lo: [f32; 3], hi: [f32; 3]) -> bool {
    let size = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    count >= c.min_points
        && (0..3).all(|a| size[a] >= c.min_size_m[a] && size[a] <= c.max_size_m[a])
}

/// The box `[x y z l w h]` of `lo..hi`.
pub(crate) fn box_of(count: u32, lo: [f32; 3], hi: [f32; 3], tov_ns: u64) -> Detection {
    Detection {
        x_m: 0.5 * (lo[0] + hi[0]),
        y_m: 0.5 * (lo[1] + hi[1]),
        z_m: 0.5 * (lo[2] + hi[2]),
        l_m: hi[0] - lo[0],
        w_m: hi[1] - lo[1],
        h_m: hi[2] - lo[2],
        point_count: count,
        yaw_rad: 0.0,
        time_of_validity_ns: tov_ns,
    }
}

/// A sensor-frame point in the machine frame, if it is inside the region of interest (finite,
/// within `roi_radius_m` and beyond `min_range_m` horizontally from the sensor).
pub(crate) fn to_machine_in_roi(
    c: &DetectConfig,
    r: &[[f32; 3]; 3],
    [x, y, z]: [f32; 3],
) -> Option<[f32; 3]> {
    if !(x.is_finite() && y.is_finite() && z.is_finite()) {
        return None;
    }
    let [tx, ty, tz] = c.mount.position_m;
    let p = [
        r[0][0] * x + r[0][1] * y + r[0][2] * z + tx,
        r[1][0] * x + r[1][1] * y + r[1][2] * z + ty,
        r[2][0] * x + r[2][1] * y + r[2][2] * z + tz,
    ];
    // horizontal distance from the sensor in the machine frame (a tilted mount's own x-y plane
    // is not horizontal)
    let r2 = (p[0] - tx).powi(2) + (p[1] - ty).powi(2);
    if r2 > c.roi_radius_m * c.roi_radius_m || r2 < c.min_range_m * c.min_range_m {
        return None;
    }
    Some(p)
}

impl Detector {
    /// A detector.
    pub fn new(cfg: DetectConfig) -> Self {
        Self {
            cfg,
            ..Default::default()
        }
    }

    /// The configuration.
    pub fn config(&self) -> &DetectConfig {
        &self.cfg
    }

    /// The machine's envelope to remove from the next clouds (None: no machine state yet).
    pub fn set_machine_mask(&mut self, mask: Option<machine_model::envelope::MachineEnvelope>) {
        self.mask = mask;
    }

    /// Runs the pipeline on sensor-frame points; writes up to `out.len()` boxes (machine frame,
    /// time of validity 0: a cloud without firing times) and returns how many with the
    /// statistics.
    pub fn detect(
        &mut self,
        sensor_pts: impl Iterator<Item = [f32; 3]>,
        out: &mut [Detection],
    ) -> (usize, DetectStats) {
        let mut st = DetectStats::default();
        self.load(sensor_pts, &mut st);
        self.remove_ground(&mut st);
        let n = self.cluster(out, &mut st);
        (n, st)
    }

    /// Stage 1: transform to the machine frame, apply the region of interest and remove the
    /// machine's own points.
    pub fn load(&mut self, sensor_pts: impl Iterator<Item = [f32; 3]>, st: &mut DetectStats) {
        let c = self.cfg;
        let r = c.mount.rotation();
        self.pts.clear();
        for q in sensor_pts {
            let Some(p) = to_machine_in_roi(&c, &r, q) else {
                continue;
            };
            if self.mask.is_some_and(|m| m.contains(p)) {
                st.masked_points += 1;
                continue;
            }
            self.pts.push(p);
        }
        st.roi_points = self.pts.len() as u32;
    }

    /// Stage 2: the ground; keeps the points above it.
    pub fn remove_ground(&mut self, st: &mut DetectStats) {
        let c = self.cfg;
        let pl = self.ground.fit_global(&self.pts, &c);
        st.plane = pl;
        self.obstacle.clear();
        match c.ground {
            GroundModel::Plane => {
                for (i, p) in self.pts.iter().enumerate() {
                    let e = pl[0] * p[0] + pl[1] * p[1] + pl[2] * p[2] + pl[3];
                    if e > c.ground_threshold_m {
                        self.obstacle.push(i as u32);
                    } else {
                        st.ground_points += 1;
                    }
                }
            }
            GroundModel::Zones => {
                let bins = ZoneBins::new(&c);
                self.bins.clear();
                self.bins.extend(self.pts.iter().map(|p| bins.bin_of(p)));
                self.ground.fit_zones(&self.pts, &self.bins, &c);
                for (i, (p, &b)) in self.pts.iter().zip(self.bins.iter()).enumerate() {
                    if self.ground.height_above(b, p) > c.ground_threshold_m {
                        self.obstacle.push(i as u32);
                    } else {
                        st.ground_points += 1;
                    }
                }
            }
        }
    }

    /// Stage 3: Euclidean clustering ([`Clusterer`]) and boxes; returns the number of boxes
    /// written.
    pub fn cluster(&mut self, out: &mut [Detection], st: &mut DetectStats) -> usize {
        let c = self.cfg;
        let [tx, ty, _] = c.mount.position_m;
        self.obstacle_pts.clear();
        self.obstacle_pts
            .extend(self.obstacle.iter().map(|&i| self.pts[i as usize]));
        let n = self.clusterer.components(
            &self.obstacle_pts,
            [tx, ty],
            c.cluster_tolerance_m,
            &mut self.labels,
        ) as usize;
        // components: point count and box
        self.comp.clear();
        self.comp.resize(n, (0, [0.0; 3], [0.0; 3]));
        for (p, &l) in self.obstacle_pts.iter().zip(self.labels.iter()) {
            let e = &mut self.comp[l as usize];
            if e.0 == 0 {
                (e.1, e.2) = (*p, *p);
            }
            e.0 += 1;
            for ((lo, hi), &x) in e.1.iter_mut().zip(e.2.iter_mut()).zip(p) {
                *lo = lo.min(x);
                *hi = hi.max(x);
            }
        }
        self.candidates.clear();
        for &(count, lo, hi) in &self.comp {
            st.clusters += 1;
            if is_object(&c, count, lo, hi) {
                self.candidates.push(box_of(count, lo, hi, 0));
            }
        }
        let (nboxes, dropped) = keep_nearest(&mut self.candidates, out);
        st.dropped_boxes += dropped;
        st.boxes = nboxes as u32;
        nboxes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn xorshift(s: &mut u64) -> u64 {
        let mut x = *s;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        *s = x;
        x
    }

    /// The clusters of the definition: every pair of points tested, neighbours joined
    /// (union-find), components' boxes; sorted for comparison.
    fn brute_force_boxes(det: &Detector, pts: &[[f32; 3]]) -> Vec<[i64; 7]> {
        let c = det.cfg;
        let [tx, ty, _] = c.mount.position_m;
        let tol = c.cluster_tolerance_m;
        let tz = |p: &[f32; 3]| {
            let r = ((p[0] - tx).powi(2) + (p[1] - ty).powi(2)).sqrt();
            tol.max(2f32.to_radians().tan() * 1.2 * r)
        };
        let mut parent: Vec<usize> = (0..pts.len()).collect();
        fn root(p: &mut [usize], mut v: usize) -> usize {
            while p[v] != v {
                v = p[v];
            }
            v
        }
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                let (p, q) = (pts[i], pts[j]);
                let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
                if d2 <= tol * tol && (p[2] - q[2]).abs() <= tz(&p).max(tz(&q)) {
                    let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
        let mut comps: std::collections::BTreeMap<usize, (u32, [f32; 3], [f32; 3])> =
            Default::default();
        for (i, p) in pts.iter().enumerate() {
            let r = root(&mut parent, i);
            let e = comps.entry(r).or_insert((0, *p, *p));
            e.0 += 1;
            for ((lo, hi), x) in e.1.iter_mut().zip(e.2.iter_mut()).zip(p) {
                *lo = lo.min(*x);
                *hi = hi.max(*x);
            }
        }
        let mut v: Vec<[i64; 7]> = comps
            .values()
            .filter(|(n, lo, hi)| {
                *n >= c.min_points
                    && (0..3).all(|a| {
                        let s = hi[a] - lo[a];
                        s >= c.min_size_m[a] && s <= c.max_size_m[a]
                    })
            })
            .map(|(n, lo, hi)| {
                let mm = |v: f32| (v * 1000.0).round() as i64;
                [
                    mm(lo[0]),
                    mm(lo[1]),
                    mm(lo[2]),
                    mm(hi[0]),
                    mm(hi[1]),
                    mm(hi[2]),
                    i64::from(*n),
                ]
            })
            .collect();
        v.sort_unstable();
        v
    }

    /// The voxel union-find clustering finds exactly the clusters of the definition, on
    /// random scenes of blobs, thin poles and far sparse points (where the vertical tolerance
    /// grows with range).
    #[test]
    fn clustering_equals_the_pairwise_definition() {
        let mut s = 99u64;
        let mut u = move || (xorshift(&mut s) % 1_000_000) as f32 / 1_000_000.0;
        for scene in 0..12 {
            let mut pts = Vec::new();
            for _ in 0..(5 + scene) {
                let (cx, cy) = (60.0 * u() - 30.0, 60.0 * u() - 30.0);
                let (sx, sy, sz) = (2.0 * u(), 2.0 * u(), 2.5 * u());
                let n = 5 + (u() * 120.0) as usize;
                for _ in 0..n {
                    pts.push([cx + sx * u(), cy + sy * u(), sz * u() - 0.5]);
                }
            }
            // sparse points: some connect, most not
            for _ in 0..300 {
                pts.push([60.0 * u() - 30.0, 60.0 * u() - 30.0, 3.0 * u()]);
            }
            let mut det = Detector::new(DetectConfig {
                min_points: 1,
                min_size_m: [0.0; 3],
                ..DetectConfig::default()
            });
            det.pts = pts.clone();
            det.obstacle = (0..pts.len() as u32).collect();
            let mut out = vec![Detection::default(); 4096];
            let mut st = DetectStats::default();
            let n = det.cluster(&mut out, &mut st);
            let mut got: Vec<[i64; 7]> = out[..n]
                .iter()
                .map(|d| {
                    let mm = |v: f32| (v * 1000.0).round() as i64;
                    [
                        mm(d.x_m - 0.5 * d.l_m),
                        mm(d.y_m - 0.5 * d.w_m),
                        mm(d.z_m - 0.5 * d.h_m),
                        mm(d.x_m + 0.5 * d.l_m),
                        mm(d.y_m + 0.5 * d.w_m),
                        mm(d.z_m + 0.5 * d.h_m),
                        i64::from(d.point_count),
                    ]
                })
                .collect();
            got.sort_unstable();
            let want = brute_force_boxes(&det, &pts);
            assert!(want.len() > 20, "scene {scene}: {}", want.len());
            assert_eq!(got.len(), want.len(), "scene {scene}");
            for (g, w) in got.iter().zip(&want) {
                // centre ± half size round trips to within a millimetre
                assert!(
                    g[6] == w[6] && g.iter().zip(w).take(6).all(|(a, b)| (a - b).abs() <= 1),
                    "scene {scene}: {g:?} vs {w:?}"
                );
            }
        }
    }

    /// More objects than the output holds: the nearest to the machine are kept (whatever side
    /// of the scene the clustering happens to list first), the rest are counted.
    #[test]
    fn over_capacity_keeps_the_nearest() {
        let mut boxes: Vec<Detection> = (0..10)
            .map(|i| {
                box_of(
                    5,
                    [10.0 - i as f32, 0.0, 0.0],
                    [10.5 - i as f32, 0.5, 1.8],
                    0,
                )
            })
            .collect();
        let mut out = [Detection::default(); 4];
        let (n, dropped) = keep_nearest(&mut boxes, &mut out);
        assert_eq!((n, dropped), (4, 6));
        let near: Vec<f32> = out.iter().map(|b| b.x_m).collect();
        assert_eq!(near, vec![1.25, 2.25, 3.25, 4.25]);
        assert!((distance_to_machine_m(&out[0]) - 1.0).abs() < 1e-6);
    }
}
