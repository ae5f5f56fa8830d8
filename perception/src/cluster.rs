//! Euclidean clustering (thesis 4.2.2, 0.4 m): the connected components of a point set under
//! the neighbour relation "within the tolerance horizontally and within the larger of the two
//! points' vertical tolerances", exactly (independent of the order of the points).
//!
//! Vertically the VLP-16's rings are 2° apart, 0.4 m apart already at 11.5 m: with an isotropic
//! 0.4 m a person further away falls apart into single rings. A point's vertical tolerance
//! therefore grows with its range from the sensor to 1.2 × the ring spacing
//! (`max(tol, 1.2·r·tan 2°)`, [`vertical_tolerance_m`]).
//!
//! Points are sorted into voxels small enough that any two points of one voxel are neighbours
//! (horizontal side tol/√2, height tol): a voxel is one node. Two nearby voxels are joined
//! (union-find) at the first neighbouring pair of points found between them, so a point pair is
//! tested only until its voxels are known to be connected — not once per point of a dense
//! voxel, as a point-by-point flood fill does. The batch detector clusters a revolution's
//! obstacle points with it, the streaming detector the points still open at the sweep's edge.
//! Buffers are kept between calls: nothing allocates unless a set is larger than any before.

/// `tan 2°` × 1.2: the vertical tolerance per metre of range (1.2 × the ring spacing).
const RING_GAP_PER_M: f32 = 0.041_904_923;

/// A point's vertical clustering tolerance at horizontal range `range_m` from the sensor, m.
pub fn vertical_tolerance_m(tol_m: f32, range_m: f32) -> f32 {
    tol_m.max(RING_GAP_PER_M * range_m)
}

/// `⌊v⌋` by truncation and a correction: `f32::floor` is a libm call on baseline x86-64 (no
/// SSE4.1 `roundss`), three per point in the voxel keys. The same value for every finite `v`
/// within the i64 range (beyond 2²³ an f32 is already an integer).
pub(crate) fn floor_i64(v: f32) -> i64 {
    let t = v as i64;
    if (t as f32) > v {
        t - 1
    } else {
        t
    }
}

/// A point ready for clustering: its voxel key and vertical tolerance computed once (the
/// streaming detector keeps its open points this way from step to step).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct KeyedPoint {
    /// Voxel key (x-major, then y, then z).
    pub key: u64,
    /// Machine frame, m.
    pub p: [f32; 3],
    /// Vertical tolerance, m.
    pub tol_z: f32,
}

/// The voxel grid of a tolerance: horizontal side a hair under tol/√2 and height a hair under
/// tol, so that rounding can never put two non-neighbours in one voxel.
#[derive(Debug, Clone, Copy)]
pub struct Grid {
    tol: f32,
    side: f32,
    cell_z: f32,
    sensor_xy: [f32; 2],
}

const KEY_BIAS: i64 = 1 << 20;

fn pack((a, b, c): (i64, i64, i64)) -> u64 {
    (((a + KEY_BIAS) as u64) << 42) | (((b + KEY_BIAS) as u64) << 21) | ((c + KEY_BIAS) as u64)
}

fn unpack(k: u64) -> (i64, i64, i64) {
    (
        ((k >> 42) & 0x1F_FFFF) as i64 - KEY_BIAS,
        ((k >> 21) & 0x1F_FFFF) as i64 - KEY_BIAS,
        (k & 0x1F_FFFF) as i64 - KEY_BIAS,
    )
}

impl Grid {
    /// The grid of horizontal tolerance `tol_m`, vertical tolerances growing with the range
    /// from `sensor_xy`.
    pub fn new(tol_m: f32, sensor_xy: [f32; 2]) -> Self {
        let tol = tol_m.max(0.01);
        Self {
            tol,
            side: tol * core::f32::consts::FRAC_1_SQRT_2 * 0.999,
            cell_z: tol * 0.999,
            sensor_xy,
        }
    }

    /// The point with its key and vertical tolerance.
    pub fn keyed(&self, p: [f32; 3]) -> KeyedPoint {
        let [tx, ty] = self.sensor_xy;
        let range = ((p[0] - tx).powi(2) + (p[1] - ty).powi(2)).sqrt();
        KeyedPoint {
            key: pack((
                floor_i64(p[0] / self.side),
                floor_i64(p[1] / self.side),
                floor_i64(p[2] / self.cell_z),
            )),
            p,
            tol_z: vertical_tolerance_m(self.tol, range),
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Voxel {
    key: u64,
    start: u32,
    end: u32,
    /// Box of its points.
    lo: [f32; 3],
    hi: [f32; 3],
    /// Largest vertical tolerance of its points, m.
    tol_z: f32,
    /// Holds a point not clustered before (the others' pairs are known).
    fresh: bool,
}

/// The clustering and its reusable buffers.
#[derive(Debug, Default)]
pub struct Clusterer {
    keyed: Vec<KeyedPoint>,
    sorted: Vec<KeyedPoint>,
    order: Vec<u32>,
    cells: Vec<Voxel>,
    /// Union-find parent of each voxel.
    parent: Vec<u32>,
    /// Component index of each voxel root (`u32::MAX`: not a root).
    comp_of_root: Vec<u32>,
    /// Per group id, the first voxel holding a point of that group (`u32::MAX`: none yet).
    group_voxel: Vec<u32>,
    sorted_labels: Vec<u32>,
}

fn find(parent: &mut [u32], mut v: u32) -> u32 {
    while parent[v as usize] != v {
        let up = parent[parent[v as usize] as usize];
        parent[v as usize] = up; // path halving
        v = up;
    }
    v
}

fn join(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
        parent[hi as usize] = lo;
    }
}

impl Clusterer {
    /// The components of `pts` (machine frame) with horizontal tolerance `tol_m`, the vertical
    /// tolerance growing with the horizontal range from `sensor_xy`: writes each point's
    /// component (`0..n`) into `labels` and returns `n`.
    pub fn components(
        &mut self,
        pts: &[[f32; 3]],
        sensor_xy: [f32; 2],
        tol_m: f32,
        labels: &mut Vec<u32>,
    ) -> u32 {
        let grid = Grid::new(tol_m, sensor_xy);
        self.keyed.clear();
        self.keyed.extend(pts.iter().map(|&p| grid.keyed(p)));
        // by key only: the order within a voxel changes nothing (components are exact)
        self.order.clear();
        self.order.extend(0..pts.len() as u32);
        let keyed = &self.keyed;
        self.order.sort_unstable_by_key(|&i| keyed[i as usize].key);
        let mut sorted = core::mem::take(&mut self.sorted);
        sorted.clear();
        sorted.extend(self.order.iter().map(|&i| self.keyed[i as usize]));
        let mut sorted_labels = core::mem::take(&mut self.sorted_labels);
        let n = self.components_sorted(&grid, &sorted, &[], &mut sorted_labels);
        labels.clear();
        labels.resize(pts.len(), 0);
        for (&i, &l) in self.order.iter().zip(sorted_labels.iter()) {
            labels[i as usize] = l;
        }
        self.sorted = sorted;
        self.sorted_labels = sorted_labels;
        n
    }

    /// The components of `sorted` (ascending by key), some of whose points were clustered
    /// before: `old` lists them as (index into `sorted`, group), ascending by index, the group
    /// naming the component each already belongs to (the streaming detector's open cluster).
    /// Writes each point's component (`0..n`) into `labels`, in `sorted`'s order, and returns
    /// `n`; the result is that of clustering every point anew, as long as each group is
    /// connected through points clustered before (which is what a group is).
    ///
    /// The old points' voxels start joined by group, and only voxels holding a new point are
    /// scanned: against their whole neighbourhood (both ways in key order) when there are old
    /// points, against the later half only when every point is new (the plain clustering). Two
    /// new voxels are tested from the earlier one; two old-only voxels never.
    pub fn components_sorted(
        &mut self,
        grid: &Grid,
        sorted: &[KeyedPoint],
        old: &[(u32, u32)],
        labels: &mut Vec<u32>,
    ) -> u32 {
        let old_groups = old;
        // voxels: [start, end) into `sorted`, the box of their points, their largest tol_z
        self.cells.clear();
        let mut i = 0;
        let mut og = old_groups.iter().peekable();
        while i < sorted.len() {
            let k = sorted[i].key;
            let mut v = Voxel {
                key: k,
                start: i as u32,
                end: i as u32,
                lo: sorted[i].p,
                hi: sorted[i].p,
                tol_z: 0.0,
                fresh: false,
            };
            while i < sorted.len() && sorted[i].key == k {
                let q = &sorted[i];
                for ((lo, hi), x) in v.lo.iter_mut().zip(v.hi.iter_mut()).zip(q.p) {
                    *lo = lo.min(x);
                    *hi = hi.max(x);
                }
                v.tol_z = v.tol_z.max(q.tol_z);
                if og.peek().is_some_and(|&&(j, _)| j as usize == i) {
                    og.next();
                } else {
                    v.fresh = true;
                }
                i += 1;
            }
            v.end = i as u32;
            self.cells.push(v);
        }
        // union-find over voxels, the old points' voxels joined by group
        self.parent.clear();
        self.parent.extend(0..self.cells.len() as u32);
        let any_old = !old_groups.is_empty();
        if any_old {
            self.group_voxel.clear();
            let mut v = 0usize;
            for &(j, g) in old_groups {
                while v < self.cells.len() && self.cells[v].end <= j {
                    v += 1;
                }
                if v >= self.cells.len() || g == u32::MAX {
                    continue;
                }
                if self.group_voxel.len() <= g as usize {
                    self.group_voxel.resize(g as usize + 1, u32::MAX);
                }
                let first = self.group_voxel[g as usize];
                if first == u32::MAX {
                    self.group_voxel[g as usize] = v as u32;
                } else {
                    join(&mut self.parent, first, v as u32);
                }
            }
        }
        let tol = grid.tol;
        let tol2 = tol * tol;
        let (side, cell_z) = (grid.side, grid.cell_z);
        // horizontal reach in voxels (neighbours can be two columns away), and the range a
        // voxel two columns out can add to the vertical tolerance
        let reach = (tol / side).ceil() as i64;
        let ring_slack = RING_GAP_PER_M * (reach + 1) as f32 * side * core::f32::consts::SQRT_2;
        let back = if any_old { -reach } else { 0 };
        for a in 0..self.cells.len() {
            let va = self.cells[a];
            if !va.fresh {
                continue;
            }
            let (cx, cy, cz) = unpack(va.key);
            let kz = ((va.tol_z + ring_slack) / cell_z).ceil() as i64;
            for dx in back..=reach {
                let k_lo = pack((cx + dx, cy - reach, cz - kz));
                let k_hi = pack((cx + dx, cy + reach, cz + kz));
                let mut b = self.cells.partition_point(|v| v.key < k_lo);
                while b < self.cells.len() && self.cells[b].key <= k_hi {
                    let (bi, vb) = (b, self.cells[b]);
                    b += 1;
                    // each pair once: a new voxel's pair with a later new voxel from here,
                    // with an earlier new voxel from there; old voxels only from here
                    if bi == a || (vb.fresh && bi < a) {
                        continue;
                    }
                    let (_, _, bz) = unpack(vb.key);
                    if (bz - cz).abs() > kz {
                        continue;
                    }
                    // the boxes of the points: too far apart for any pair
                    let gap = |i: usize| (va.lo[i] - vb.hi[i]).max(vb.lo[i] - va.hi[i]).max(0.0);
                    let (gx, gy, gz) = (gap(0), gap(1), gap(2));
                    if gx * gx + gy * gy > tol2 || gz > va.tol_z.max(vb.tol_z) {
                        continue;
                    }
                    let (ra, rb) = (
                        find(&mut self.parent, a as u32),
                        find(&mut self.parent, bi as u32),
                    );
                    if ra == rb {
                        continue;
                    }
                    let mut joined = false;
                    'pairs: for pa in &sorted[va.start as usize..va.end as usize] {
                        for pb in &sorted[vb.start as usize..vb.end as usize] {
                            let (p, q) = (pa.p, pb.p);
                            let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
                            if d2 <= tol2 && (q[2] - p[2]).abs() <= pa.tol_z.max(pb.tol_z) {
                                joined = true;
                                break 'pairs;
                            }
                        }
                    }
                    if joined {
                        let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
                        self.parent[hi as usize] = lo;
                    }
                }
            }
        }
        // each voxel's component; each point's label through its voxel
        self.comp_of_root.clear();
        self.comp_of_root.resize(self.cells.len(), u32::MAX);
        labels.clear();
        labels.resize(sorted.len(), 0);
        let mut n = 0u32;
        for v in 0..self.cells.len() {
            let r = find(&mut self.parent, v as u32) as usize;
            if self.comp_of_root[r] == u32::MAX {
                self.comp_of_root[r] = n;
                n += 1;
            }
            let c = self.comp_of_root[r];
            let cell = self.cells[v];
            for l in &mut labels[cell.start as usize..cell.end as usize] {
                *l = c;
            }
        }
        n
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

    /// The components of the definition: every pair of points tested, neighbours joined.
    fn brute_force(pts: &[[f32; 3]], tol: f32) -> Vec<usize> {
        let tz = |p: &[f32; 3]| vertical_tolerance_m(tol, (p[0] * p[0] + p[1] * p[1]).sqrt());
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
        (0..pts.len()).map(|i| root(&mut parent, i)).collect()
    }

    /// The voxel union-find finds exactly the components of the definition (as a partition:
    /// two points share a label iff they share a root), on random scenes of blobs and far
    /// sparse points, where the vertical tolerance grows with range.
    #[test]
    fn components_equal_the_pairwise_definition() {
        let mut s = 99u64;
        let mut u = move || (xorshift(&mut s) % 1_000_000) as f32 / 1_000_000.0;
        let mut c = Clusterer::default();
        let mut labels = Vec::new();
        for scene in 0..10 {
            let mut pts = Vec::new();
            for _ in 0..(5 + scene) {
                let (cx, cy) = (60.0 * u() - 30.0, 60.0 * u() - 30.0);
                let (sx, sy, sz) = (2.0 * u(), 2.0 * u(), 2.5 * u());
                for _ in 0..5 + (u() * 80.0) as usize {
                    pts.push([cx + sx * u(), cy + sy * u(), sz * u() - 0.5]);
                }
            }
            for _ in 0..200 {
                pts.push([60.0 * u() - 30.0, 60.0 * u() - 30.0, 3.0 * u()]);
            }
            let n = c.components(&pts, [0.0, 0.0], 0.4, &mut labels);
            let want = brute_force(&pts, 0.4);
            assert!(labels.iter().all(|&l| l < n));
            for i in 0..pts.len() {
                for j in i + 1..pts.len() {
                    assert_eq!(
                        labels[i] == labels[j],
                        want[i] == want[j],
                        "scene {scene}: points {i} and {j}"
                    );
                }
            }
        }
        assert_eq!(c.components(&[], [0.0, 0.0], 0.4, &mut labels), 0);
        assert!(labels.is_empty());
    }

    /// Clustering the second half of a point set against the first half's components (old
    /// points with their groups, as the streaming detector's open clusters) gives the
    /// components of clustering everything at once.
    #[test]
    fn incremental_components_equal_the_whole() {
        let mut s = 7u64;
        let mut u = move || (xorshift(&mut s) % 1_000_000) as f32 / 1_000_000.0;
        let mut c = Clusterer::default();
        let grid = Grid::new(0.4, [0.0, 0.0]);
        let (mut first, mut all, mut inc) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..8 {
            let pts: Vec<[f32; 3]> = (0..600)
                .map(|_| [20.0 * u() - 10.0, 20.0 * u() - 10.0, 2.0 * u()])
                .collect();
            let half = pts.len() / 2;
            c.components(&pts[..half], [0.0, 0.0], 0.4, &mut first);
            let n = c.components(&pts, [0.0, 0.0], 0.4, &mut all);
            // the step's sorted set: every point keyed, the first half old with its group
            let mut order: Vec<usize> = (0..pts.len()).collect();
            order.sort_by_key(|&i| grid.keyed(pts[i]).key);
            let sorted: Vec<KeyedPoint> = order.iter().map(|&i| grid.keyed(pts[i])).collect();
            let old: Vec<(u32, u32)> = order
                .iter()
                .enumerate()
                .filter(|(_, &i)| i < half)
                .map(|(k, &i)| (k as u32, first[i]))
                .collect();
            let m = c.components_sorted(&grid, &sorted, &old, &mut inc);
            assert_eq!(n, m);
            for a in 0..pts.len() {
                for b in a + 1..pts.len() {
                    let (ia, ib) = (order[a], order[b]);
                    assert_eq!(all[ia] == all[ib], inc[a] == inc[b], "points {ia} and {ib}");
                }
            }
        }
    }

    #[test]
    fn floor_i64_is_floor() {
        for v in [
            0.0f32,
            -0.0,
            0.4,
            -0.4,
            1.0,
            -1.0,
            2.5,
            -2.5,
            -0.999_999,
            1e-30,
            -1e-30,
            8_388_607.5,
            -8_388_607.5,
            3e9,
            -3e9,
        ] {
            assert_eq!(floor_i64(v), v.floor() as i64, "{v}");
        }
        let mut s = 3u64;
        for _ in 0..100_000 {
            let v = ((xorshift(&mut s) % 2_000_000) as f32 - 1_000_000.0) / 997.0;
            assert_eq!(floor_i64(v), v.floor() as i64, "{v}");
        }
    }

    #[test]
    fn ring_gap_is_1_2_tan_2_degrees() {
        assert!((RING_GAP_PER_M - 1.2 * 2f32.to_radians().tan()).abs() < 1e-7);
    }
}
