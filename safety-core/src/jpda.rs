//! Joint probabilistic data association (thesis 4.3.2), bounded.
//!
//! 1. Gate: detection `d` validates track `t` when the squared Mahalanobis distance of its
//!    innovation, `νᵀ S⁻¹ ν`, is below the chi-square quantile (3 degrees of freedom) of the
//!    configured gate probability `P_G`. Time-true: each detection carries its own time of
//!    validity, and its innovation is taken against the track moved to that time,
//!    `ν = z_d − (ẑ_t + v_t·(t_d − t_t))` (the track's prediction is at `t_t`; the few
//!    milliseconds between the boxes of one list change `S` by `(t_d − t_t)²·P_vv`, under
//!    10⁻⁴ m², which is left out).
//! 2. Validation matrix `Ω` (eq. 4-11): `gated[t][d]`, with the implicit clutter column.
//! 3. Clusters: connected components of tracks and detections through `Ω` (union-find).
//! 4. Per cluster, feasible joint events (each detection to clutter or to one gated track, each
//!    track at most one detection), weighted by the standard JPDA likelihood
//!    `Π_{d→t} P_D·N(ν_td; 0, S_t)/λ · Π_{t unassigned} (1 − P_D·P_G)`; marginals
//!    `β_td = Σ_{events with d→t} w / Σ w`, and `β_0t = 1 − Σ_d β_td`.
//! 5. Budget: before enumerating, the event count is bounded by `Π_d (1 + gates of d)`; when
//!    that exceeds `max_events`, the cluster uses *cheap JPDA* (Fitzgerald 1985),
//!    `β_td = r_td / (R_t + R_d − r_td + 1)` with `r_td = P_D·N/(λ·(1 − P_D·P_G))`, `R_t`, `R_d`
//!    its row and column sums — O(T·D), never an unbounded loop. The enumeration itself also
//!    stops at `max_events` leaves and falls back the same way.
//!
//! All storage lives in [`Association`], allocated once by its owner.

use crate::ekf::{Meas, MeasCov};

/// Association parameters (from config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JpdaConfig {
    /// Gate probability `P_G` (0.5..0.99999).
    pub gate_probability: f32,
    /// Detection probability `P_D` (0..1).
    pub detection_probability: f32,
    /// Clutter (false detection) density `λ`, per m³.
    pub clutter_density_per_m3: f32,
    /// Largest number of joint events enumerated per cluster before the cheap-JPDA fallback.
    pub max_events: u32,
}

impl Default for JpdaConfig {
    /// `P_G` 0.99 (chi-square gate 11.34); `P_D` 0.9 for a VLP-16 at < 30 m; clutter 1e-3 /m³
    /// (about one false cluster per revolution in a 30 m × 30 m × 1 m slab); 4096 events.
    fn default() -> Self {
        Self {
            gate_probability: 0.99,
            detection_probability: 0.9,
            clutter_density_per_m3: 1.0e-3,
            max_events: 4096,
        }
    }
}

/// `(2π)^(3/2)`, the normalisation of a 3-D Gaussian density (a test checks it).
pub(crate) const GAUSS_NORM_3D: f64 = 15.749_609_945_722_419;

/// Predicted measurement and innovation covariance of one track, at its time `t_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// `H x⁻`.
    pub z: Meas,
    /// `S = H P⁻ Hᵀ + V`.
    pub s: MeasCov,
    /// The predicted velocity, m/s (moves `z` to each detection's own time).
    pub velocity: Meas,
    /// Time of the prediction, ns.
    pub t_ns: u64,
}

/// `a − b` in seconds, signed (CLOCK_MONOTONIC ns values are far below `i64::MAX`; a
/// difference beyond ±292 years saturates).
///
/// It runs for every track × detection pair (twice in a 64 × 64 crowd: 8,192 times a step), so
/// it is one integer subtraction and one conversion, not a detour through `f64`.
pub fn signed_dt_s(a_ns: u64, b_ns: u64) -> f32 {
    let d_ns = if a_ns >= b_ns {
        i64::try_from(a_ns.wrapping_sub(b_ns)).unwrap_or(i64::MAX)
    } else {
        i64::try_from(b_ns.wrapping_sub(a_ns)).map_or(i64::MIN, |d| d.wrapping_neg())
    };
    d_ns as f32 * 1.0e-9
}

/// CDF of the chi-square distribution with 3 degrees of freedom:
/// `erf(√(x/2)) − √(2x/π)·e^(−x/2)`.
pub fn chi2_3_cdf(x: f32) -> f32 {
    if x <= 0.0 {
        return 0.0;
    }
    let h = x * 0.5;
    libm::erff(libm::sqrtf(h)) - libm::sqrtf(2.0 * x / core::f32::consts::PI) * libm::expf(-h)
}

/// Inverse of [`chi2_3_cdf`] by bisection (60 fixed steps) — the gate threshold for `p`.
pub fn chi2_3_quantile(p: f32) -> f32 {
    let p = crate::clamp(p, 0.0, 0.999_999);
    let (mut lo, mut hi) = (0.0f32, 100.0f32);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if chi2_3_cdf(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The result and working storage of one association (capacities `T` tracks, `D` detections).
#[derive(Debug, Clone)]
pub struct Association<const T: usize, const D: usize> {
    /// `β_td`.
    pub beta: [[f32; D]; T],
    /// `β_0t` (no detection from this track).
    pub beta0: [f32; T],
    /// `Ω` without the clutter column.
    pub gated: [[bool; D]; T],
    /// Innovations `ν_td = z_d − ẑ_t` (valid where gated).
    pub innovation: [[Meas; D]; T],
    /// Clusters that used the cheap-JPDA fallback in the last run.
    pub fallback_clusters: u32,
    /// Joint events enumerated in the last run.
    pub events: u32,
    ratio: [[f64; D]; T],
    /// Per track, the detections it gates (ascending), and how many.
    gated_dets: [[u8; D]; T],
    gated_n: [u8; T],
    /// Per detection, how many tracks gate it.
    det_gates: [u16; D],
    /// Per detection, `Σ_t β_td`.
    det_beta: [f32; D],
    gate_cache: (f32, f32),
    parent: [u16; 128],
    acc: [[f64; D]; T],
}

impl<const T: usize, const D: usize> Default for Association<T, D> {
    fn default() -> Self {
        Self {
            beta: [[0.0; D]; T],
            beta0: [1.0; T],
            gated: [[false; D]; T],
            innovation: [[Meas::zeros(); D]; T],
            fallback_clusters: 0,
            events: 0,
            ratio: [[0.0; D]; T],
            gated_dets: [[0; D]; T],
            gated_n: [0; T],
            det_gates: [0; D],
            det_beta: [0.0; D],
            gate_cache: (f32::NAN, 0.0),
            parent: [0; 128],
            acc: [[0.0; D]; T],
        }
    }
}

/// Per-cluster scratch (fixed size, on the stack of `associate`).
struct Cluster<const T: usize, const D: usize> {
    tracks: [u8; T],
    nt: usize,
    dets: [u8; D],
    nd: usize,
}

/// Track `t`'s gated detections out of the per-track lists and their lengths (a free function
/// so that callers can borrow other fields of [`Association`] mutably beside it).
fn gated_list<'a, const T: usize, const D: usize>(
    lists: &'a [[u8; D]; T],
    lens: &[u8; T],
    t: usize,
) -> Option<&'a [u8]> {
    let n = usize::from(lens.get(t).copied().unwrap_or(0));
    lists.get(t).and_then(|l| l.get(..n))
}

fn find(parent: &mut [u16; 128], mut i: usize) -> usize {
    // Path halving; at most 128 steps (the forest has 128 nodes).
    for _ in 0..128 {
        let p = usize::from(parent.get(i).copied().unwrap_or(0));
        if p == i {
            return i;
        }
        let gp = usize::from(parent.get(p).copied().unwrap_or(0));
        if let Some(slot) = parent.get_mut(i) {
            *slot = gp as u16;
        }
        i = gp;
    }
    i
}

impl<const T: usize, const D: usize> Association<T, D> {
    /// Associates `dets` (≤ D), measured at `det_t_ns` (a detection without a time is taken at
    /// each track's prediction time), with `tracks` (≤ T); extra entries are ignored (the
    /// caller's capacities are the same constants). `T + D` must not exceed 128.
    pub fn associate(
        &mut self,
        tracks: &[Prediction],
        dets: &[Meas],
        det_t_ns: &[u64],
        cfg: &JpdaConfig,
    ) {
        let nt = tracks.len().min(T);
        let nd = dets.len().min(D).min(128usize.saturating_sub(nt));
        let pd = f64::from(crate::clamp(cfg.detection_probability, 0.0, 1.0));
        let pg = f64::from(crate::clamp(cfg.gate_probability, 0.0, 1.0));
        let lambda = f64::from(cfg.clutter_density_per_m3.max(1.0e-9));
        let miss = (1.0 - pd * pg).max(1.0e-9);
        // the chi-square quantile (60 bisection steps) only when the probability changes
        if self.gate_cache.0.to_bits() != cfg.gate_probability.to_bits() {
            self.gate_cache = (cfg.gate_probability, chi2_3_quantile(cfg.gate_probability));
        }
        let gate = self.gate_cache.1;
        self.fallback_clusters = 0;
        self.events = 0;
        for (i, p) in self.parent.iter_mut().enumerate() {
            *p = i as u16;
        }
        // 1-2: gate, likelihood ratios, validation matrix
        // Only the used corner is cleared: every reader is bounded by the same `nt`, `nd`.
        // (row slices: the compiler turns each into a fill)
        self.beta0.iter_mut().take(nt).for_each(|b| *b = 1.0);
        self.gated_n.iter_mut().take(nt).for_each(|n| *n = 0);
        self.det_gates.iter_mut().take(nd).for_each(|n| *n = 0);
        self.det_beta.iter_mut().take(nd).for_each(|b| *b = 0.0);
        for ((g, r), b) in self
            .gated
            .iter_mut()
            .zip(self.ratio.iter_mut())
            .zip(self.beta.iter_mut())
            .take(nt)
        {
            g.iter_mut().take(nd).for_each(|v| *v = false);
            r.iter_mut().take(nd).for_each(|v| *v = 0.0);
            b.iter_mut().take(nd).for_each(|v| *v = 0.0);
        }
        for (t, pr) in tracks.iter().take(nt).enumerate() {
            let Some(s_inv) = pr.s.try_inverse() else {
                continue;
            };
            let det_s = f64::from(pr.s.determinant()).max(1.0e-30);
            // likelihood ratio `P_D·N(ν; 0, S) / (λ·(1 − P_D·P_G))`: all but the exponential
            // per track
            let scale = pd / (lambda * miss * GAUSS_NORM_3D * libm::sqrt(det_s));
            // νᵀS⁻¹ν ≥ |ν|²/λ_max(S) ≥ |ν|²/tr(S) for a positive definite S: a detection
            // farther than this cannot pass the gate (exact, only skips the quadratic form)
            let reach2 = gate * pr.s.trace();
            for (d, z) in dets.iter().take(nd).enumerate() {
                let dt = det_t_ns.get(d).map_or(0.0, |&td| signed_dt_s(td, pr.t_ns));
                let nu = z - (pr.z + pr.velocity * dt);
                if nu.norm_squared() > reach2 {
                    continue;
                }
                let d2 = (nu.transpose() * s_inv * nu).x;
                if d2.is_finite() && d2 <= gate {
                    // d2 ≤ gate: the exponential is far inside f32's range
                    let e = f64::from(libm::expf(-0.5 * d2));
                    self.set_td(t, d, true, scale * e);
                    if let (Some(list), Some(len)) =
                        (self.gated_dets.get_mut(t), self.gated_n.get_mut(t))
                    {
                        if let Some(slot) = list.get_mut(usize::from(*len)) {
                            *slot = d as u8;
                            *len = len.saturating_add(1);
                        }
                    }
                    if let Some(g) = self.det_gates.get_mut(d) {
                        *g = g.saturating_add(1);
                    }
                    if let Some(row) = self.innovation.get_mut(t) {
                        if let Some(v) = row.get_mut(d) {
                            *v = nu;
                        }
                    }
                    let (a, b) = (
                        find(&mut self.parent, t),
                        find(&mut self.parent, nt.saturating_add(d)),
                    );
                    if let Some(slot) = self.parent.get_mut(a) {
                        *slot = b as u16;
                    }
                }
            }
        }
        // 3-5: clusters. Each node's root once, then each cluster's members by a walk over
        // the nodes that share its root (O(T + D) per cluster that has a detection).
        let mut root_of = [0u8; 128];
        let mut has_det = [false; 128];
        let nodes = nt.saturating_add(nd).min(128);
        for i in 0..nodes {
            let r = find(&mut self.parent, i);
            if let Some(slot) = root_of.get_mut(i) {
                *slot = r as u8;
            }
            if i >= nt {
                if let Some(f) = has_det.get_mut(r) {
                    *f = true;
                }
            }
        }
        let mut done = [false; 128];
        for root_t in 0..nt {
            let root = usize::from(root_of.get(root_t).copied().unwrap_or(0));
            if done.get(root).copied().unwrap_or(true) {
                continue;
            }
            if let Some(f) = done.get_mut(root) {
                *f = true;
            }
            if !has_det.get(root).copied().unwrap_or(false) {
                continue; // isolated track: β0 = 1
            }
            let mut c = Cluster::<T, D> {
                tracks: [0; T],
                nt: 0,
                dets: [0; D],
                nd: 0,
            };
            for (i, &r) in root_of.iter().enumerate().take(nodes) {
                if usize::from(r) != root {
                    continue;
                }
                if i < nt {
                    if let Some(s) = c.tracks.get_mut(c.nt) {
                        *s = i as u8;
                        c.nt = c.nt.saturating_add(1);
                    }
                } else if let Some(s) = c.dets.get_mut(c.nd) {
                    *s = i.saturating_sub(nt) as u8;
                    c.nd = c.nd.saturating_add(1);
                }
            }
            if c.nd == 0 {
                continue;
            }
            if c.nt == 1 || c.nd == 1 {
                self.single_sided(&c);
                continue;
            }
            // every track that gates a detection is in the detection's cluster
            let mut bound = 1.0f64;
            for &d in c.dets.iter().take(c.nd) {
                let g = self.det_gates.get(usize::from(d)).copied().unwrap_or(0);
                bound *= 1.0 + f64::from(g);
            }
            let exact = bound <= f64::from(cfg.max_events)
                && c.nt <= 64
                && self.enumerate(&c, cfg.max_events);
            if !exact {
                self.fallback_clusters = self.fallback_clusters.saturating_add(1);
                self.cheap(&c);
            }
        }
        for t in 0..nt {
            let (Some(list), Some(row)) = (
                gated_list(&self.gated_dets, &self.gated_n, t),
                self.beta.get(t),
            ) else {
                continue;
            };
            for &d in list {
                let d = usize::from(d);
                if let (Some(sum), Some(&b)) = (self.det_beta.get_mut(d), row.get(d)) {
                    *sum += b;
                }
            }
        }
    }

    /// Track `t`'s gated detections, its likelihood ratios and its β row.
    fn track_rows(&mut self, t: usize) -> Option<(&[u8], &[f64; D], &mut [f32; D])> {
        Some((
            gated_list(&self.gated_dets, &self.gated_n, t)?,
            self.ratio.get(t)?,
            self.beta.get_mut(t)?,
        ))
    }

    /// The detections track `t` gates, ascending (valid after [`Self::associate`]).
    pub fn gated_of(&self, t: usize) -> Option<&[u8]> {
        gated_list(&self.gated_dets, &self.gated_n, t)
    }

    /// `Σ_t β_td` of detection `d`: how much of it the tracks explain (0 for a detection no
    /// track gates).
    pub fn detection_beta(&self, d: usize) -> f32 {
        self.det_beta.get(d).copied().unwrap_or(0.0)
    }

    fn set_td(&mut self, t: usize, d: usize, g: bool, r: f64) {
        if let Some(v) = self.gated.get_mut(t).and_then(|row| row.get_mut(d)) {
            *v = g;
        }
        if let Some(v) = self.ratio.get_mut(t).and_then(|row| row.get_mut(d)) {
            *v = r;
        }
        if let Some(v) = self.beta.get_mut(t).and_then(|row| row.get_mut(d)) {
            *v = 0.0;
        }
    }

    fn is_gated(&self, t: usize, d: usize) -> bool {
        self.gated
            .get(t)
            .and_then(|r| r.get(d))
            .copied()
            .unwrap_or(false)
    }

    fn ratio_of(&self, t: usize, d: usize) -> f64 {
        self.ratio
            .get(t)
            .and_then(|r| r.get(d))
            .copied()
            .unwrap_or(0.0)
    }

    /// Exact JPDA of a cluster with one track or one detection, in closed form. Its feasible
    /// events are "nothing assigned" (weight 1) and one per gated pair (weight `r_td`: with one
    /// track it can take at most one detection, with one detection at most one track takes
    /// it), so `β_td = r_td / (1 + Σ r)` and `β_0t = 1 − Σ_d β_td`: what the enumeration gives
    /// (a test compares both), without its search.
    fn single_sided(&mut self, c: &Cluster<T, D>) {
        let mut total = 1.0f64;
        for &t in c.tracks.iter().take(c.nt) {
            let t = usize::from(t);
            let (Some(list), Some(ratios)) = (self.gated_of(t), self.ratio.get(t)) else {
                continue;
            };
            for &d in list {
                total += ratios.get(usize::from(d)).copied().unwrap_or(0.0);
            }
            self.events = self.events.saturating_add(list.len() as u32);
        }
        self.events = self.events.saturating_add(1);
        for &t in c.tracks.iter().take(c.nt) {
            let t = usize::from(t);
            let Some((list, ratios, betas)) = self.track_rows(t) else {
                continue;
            };
            let mut sum = 0.0f32;
            for &d in list {
                let d = usize::from(d);
                let b = (ratios.get(d).copied().unwrap_or(0.0) / total) as f32;
                if let Some(slot) = betas.get_mut(d) {
                    *slot = b;
                }
                sum += b;
            }
            if let Some(b0) = self.beta0.get_mut(t) {
                *b0 = (1.0 - sum).max(0.0);
            }
        }
    }

    /// Exact enumeration by depth-first search over the cluster's detections; false if the
    /// leaf budget ran out (the caller then falls back).
    fn enumerate(&mut self, c: &Cluster<T, D>, budget: u32) -> bool {
        // only the cluster's own (track, detection) entries are read below
        for &t in c.tracks.iter().take(c.nt) {
            if let Some(row) = self.acc.get_mut(usize::from(t)) {
                for &d in c.dets.iter().take(c.nd) {
                    if let Some(v) = row.get_mut(usize::from(d)) {
                        *v = 0.0;
                    }
                }
            }
        }
        let mut assign = [u8::MAX; D];
        let mut total = 0.0f64;
        let mut leaves = 0u32;
        let ok = self.dfs(
            c,
            0,
            0u64,
            1.0,
            &mut assign,
            &mut total,
            &mut leaves,
            budget,
        );
        self.events = self.events.saturating_add(leaves);
        if !ok || total <= 0.0 || !total.is_finite() {
            return false;
        }
        for &t in c.tracks.iter().take(c.nt) {
            let t = usize::from(t);
            let mut sum = 0.0f32;
            for &d in c.dets.iter().take(c.nd) {
                let d = usize::from(d);
                let b = (self
                    .acc
                    .get(t)
                    .and_then(|r| r.get(d))
                    .copied()
                    .unwrap_or(0.0)
                    / total) as f32;
                if let Some(v) = self.beta.get_mut(t).and_then(|r| r.get_mut(d)) {
                    *v = b;
                }
                sum += b;
            }
            if let Some(b0) = self.beta0.get_mut(t) {
                *b0 = (1.0 - sum).max(0.0);
            }
        }
        true
    }

    #[allow(clippy::too_many_arguments)]
    fn dfs(
        &mut self,
        c: &Cluster<T, D>,
        k: usize,
        used: u64,
        w: f64,
        assign: &mut [u8; D],
        total: &mut f64,
        leaves: &mut u32,
        budget: u32,
    ) -> bool {
        if k >= c.nd {
            *leaves = leaves.saturating_add(1);
            if *leaves > budget {
                return false;
            }
            *total += w;
            for (slot, &d) in assign.iter().zip(c.dets.iter()).take(c.nd) {
                if let Some(&t) = c.tracks.get(usize::from(*slot)) {
                    if let Some(v) = self
                        .acc
                        .get_mut(usize::from(t))
                        .and_then(|r| r.get_mut(usize::from(d)))
                    {
                        *v += w;
                    }
                }
            }
            return true;
        }
        let d = usize::from(c.dets.get(k).copied().unwrap_or(0));
        // detection k is clutter
        if let Some(a) = assign.get_mut(k) {
            *a = u8::MAX;
        }
        if !self.dfs(
            c,
            k.saturating_add(1),
            used,
            w,
            assign,
            total,
            leaves,
            budget,
        ) {
            return false;
        }
        // or it belongs to a free gated track
        for (li, &t) in c.tracks.iter().take(c.nt).enumerate() {
            let bit = 1u64.checked_shl(li as u32).unwrap_or(0);
            let t = usize::from(t);
            if used & bit != 0 || !self.is_gated(t, d) {
                continue;
            }
            if let Some(a) = assign.get_mut(k) {
                *a = li as u8;
            }
            let r = self.ratio_of(t, d);
            if !self.dfs(
                c,
                k.saturating_add(1),
                used | bit,
                w * r,
                assign,
                total,
                leaves,
                budget,
            ) {
                return false;
            }
        }
        if let Some(a) = assign.get_mut(k) {
            *a = u8::MAX;
        }
        true
    }

    /// Cheap JPDA for one cluster, over its gated pairs only (every other ratio is 0 and every
    /// other β was cleared).
    fn cheap(&mut self, c: &Cluster<T, D>) {
        // column sums R_d and row sums R_t of the ratios
        let mut col = [0.0f64; D];
        for &t in c.tracks.iter().take(c.nt) {
            let t = usize::from(t);
            let (Some(list), Some(ratios)) = (self.gated_of(t), self.ratio.get(t)) else {
                continue;
            };
            for &d in list {
                let d = usize::from(d);
                if let (Some(cs), Some(&r)) = (col.get_mut(d), ratios.get(d)) {
                    *cs += r;
                }
            }
        }
        for &t in c.tracks.iter().take(c.nt) {
            let t = usize::from(t);
            let Some((list, ratios, betas)) = self.track_rows(t) else {
                continue;
            };
            let row: f64 = list
                .iter()
                .map(|&d| ratios.get(usize::from(d)).copied().unwrap_or(0.0))
                .sum();
            let mut b = [0.0f64; D];
            let mut sum = 0.0f64;
            for &d in list {
                let d = usize::from(d);
                let r = ratios.get(d).copied().unwrap_or(0.0);
                if r > 0.0 {
                    let cd = col.get(d).copied().unwrap_or(0.0);
                    let v = r / (row + cd - r + 1.0);
                    if let Some(slot) = b.get_mut(d) {
                        *slot = v;
                    }
                    sum += v;
                }
            }
            // Σβ ≤ 1 by construction up to rounding; renormalise so that β0 + Σβ = 1 exactly.
            let scale = if sum > 1.0 { 1.0 / sum } else { 1.0 };
            let mut total = 0.0f32;
            for &d in list {
                let d = usize::from(d);
                let v = (b.get(d).copied().unwrap_or(0.0) * scale) as f32;
                if let Some(slot) = betas.get_mut(d) {
                    *slot = v;
                }
                total += v;
            }
            if let Some(b0) = self.beta0.get_mut(t) {
                *b0 = (1.0 - total).max(0.0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pred(x: f32, y: f32, var: f32) -> Prediction {
        Prediction {
            z: Meas::new(x, y, 0.0),
            s: MeasCov::identity() * var,
            velocity: Meas::zeros(),
            t_ns: 0,
        }
    }

    /// A detection measured 50 ms after the track's prediction gates against the track moved
    /// by its velocity for those 50 ms: at 2 m/s the unmoved prediction is 10 cm off, the moved
    /// one exact.
    #[test]
    fn innovations_are_taken_at_each_detection_time() {
        let cfg = JpdaConfig::default();
        let p = Prediction {
            velocity: Meas::new(2.0, 0.0, 0.0),
            t_ns: 1_000_000_000,
            ..pred(0.0, 0.0, 0.01)
        };
        let mut a = Association::<2, 2>::default();
        a.associate(&[p], &[Meas::new(0.1, 0.0, 0.0)], &[1_050_000_000], &cfg);
        assert!(a.innovation[0][0].norm() < 1e-5, "{}", a.innovation[0][0]);
        a.associate(&[p], &[Meas::new(0.1, 0.0, 0.0)], &[], &cfg);
        assert!((a.innovation[0][0].x - 0.1).abs() < 1e-6);
        assert!((signed_dt_s(1, 2) + 1e-9).abs() < 1e-15);
        assert_eq!(signed_dt_s(3_500_000_000, 1_000_000_000), 2.5);
        assert_eq!(signed_dt_s(1_000_000_000, 3_500_000_000), -2.5);
        // beyond i64: saturates with the right sign (2^63 ns = 9.22e9 s)
        assert!((signed_dt_s(u64::MAX, 0) - 9.223_372e9).abs() < 1e3);
        assert!((signed_dt_s(0, u64::MAX) + 9.223_372e9).abs() < 1e3);
    }

    #[test]
    fn chi2_quantiles_match_tables() {
        // chi-square, 3 dof: 0.95 → 7.815, 0.99 → 11.345, 0.999 → 16.266
        assert!((chi2_3_quantile(0.95) - 7.815).abs() < 0.01);
        assert!((chi2_3_quantile(0.99) - 11.345).abs() < 0.01);
        assert!((chi2_3_quantile(0.999) - 16.266).abs() < 0.02);
    }

    #[test]
    fn fig_4_6_validation_matrix() {
        // T1 gates D1, D2; T2 gates D2, D3 → Ω of eq. (4-11), one cluster.
        let tracks = [pred(0.0, 0.0, 0.1), pred(2.0, 0.0, 0.1)];
        let dets = [
            Meas::new(-0.6, 0.0, 0.0),
            Meas::new(1.0, 0.0, 0.0),
            Meas::new(2.6, 0.0, 0.0),
        ];
        let mut a = Association::<4, 4>::default();
        a.associate(&tracks, &dets, &[], &JpdaConfig::default());
        assert_eq!(a.gated[0][..3], [true, true, false]);
        assert_eq!(a.gated[1][..3], [false, true, true]);
        assert_eq!(a.fallback_clusters, 0);
        // events: (c,c,c) (1,c,c) (c,1,c) (c,2,c) (c,c,2) (1,2,c) (1,c,2) (c,1,2) → 8
        assert_eq!(a.events, 8);
        for t in 0..2 {
            let s: f32 = a.beta[t][..3].iter().sum::<f32>() + a.beta0[t];
            assert!((s - 1.0).abs() < 1e-5);
        }
        // the nearer detections dominate
        assert!(a.beta[0][0] > a.beta[0][1]);
        assert!(a.beta[1][2] > a.beta[1][1]);
    }

    #[test]
    fn single_track_single_detection_hand_worked() {
        // One track, one gated detection at the predicted point, S = I:
        // r = P_D·N(0)/(λ(1−P_D P_G)); events: clutter (w = 1), assigned (w = r) → β = r/(1+r).
        let cfg = JpdaConfig::default();
        let mut a = Association::<2, 2>::default();
        a.associate(
            &[pred(0.0, 0.0, 1.0)],
            &[Meas::new(0.0, 0.0, 0.0)],
            &[],
            &cfg,
        );
        let n = 1.0 / (2.0 * core::f64::consts::PI).powf(1.5);
        let r = 0.9 * n / (1e-3 * (1.0 - 0.9 * 0.99));
        let want = (r / (1.0 + r)) as f32;
        assert!(
            (a.beta[0][0] - want).abs() < 1e-5,
            "{} vs {want}",
            a.beta[0][0]
        );
    }

    #[test]
    fn crowded_cluster_hits_the_budget_and_falls_back() {
        let mut tracks = [pred(0.0, 0.0, 1.0); 64];
        let mut dets = [Meas::zeros(); 64];
        for i in 0..64 {
            tracks[i] = pred(i as f32 * 0.3, 0.0, 1.0);
            dets[i] = Meas::new(i as f32 * 0.3 + 0.05, 0.0, 0.0);
        }
        let mut a = Association::<64, 64>::default();
        a.associate(&tracks, &dets, &[], &JpdaConfig::default());
        assert_eq!(a.fallback_clusters, 1);
        for t in 0..64 {
            let s: f32 = a.beta[t].iter().sum::<f32>() + a.beta0[t];
            assert!((s - 1.0).abs() < 1e-4, "track {t}: {s}");
        }
    }

    #[test]
    fn gaussian_normalisation_is_two_pi_to_the_three_halves() {
        let exact = libm::pow(2.0 * core::f64::consts::PI, 1.5);
        assert!((GAUSS_NORM_3D - exact).abs() < 1e-12 * exact);
    }

    /// The association's β for the one cluster of `tracks` and `dets`, and the same cluster
    /// enumerated event by event.
    fn closed_form_and_enumeration(
        tracks: &[Prediction],
        dets: &[Meas],
    ) -> ([[f32; 9]; 9], [[f32; 9]; 9], u32) {
        let mut a = Association::<9, 9>::default();
        a.associate(tracks, dets, &[], &JpdaConfig::default());
        let closed = a.beta;
        let events = a.events;
        let mut c = Cluster::<9, 9> {
            tracks: [0; 9],
            nt: 0,
            dets: [0; 9],
            nd: 0,
        };
        for t in 0..tracks.len() {
            if a.gated_n[t] > 0 {
                c.tracks[c.nt] = t as u8;
                c.nt += 1;
            }
        }
        for d in 0..dets.len() {
            if a.det_gates[d] > 0 {
                c.dets[c.nd] = d as u8;
                c.nd += 1;
            }
        }
        a.events = 0;
        assert!(a.enumerate(&c, 1 << 20));
        assert_eq!(a.events, events, "the closed form counts the same events");
        (closed, a.beta, events)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 200, rng_seed: proptest::test_runner::RngSeed::Fixed(0x1DA), ..ProptestConfig::default() })]
        /// One track among up to 8 detections, or one detection among up to 8 tracks (all
        /// within each other's gate): the closed form equals the enumeration.
        #[test]
        fn single_sided_clusters_equal_the_enumeration(
            offsets in proptest::collection::vec((-0.3f32..0.3, -0.3f32..0.3), 1..9),
            one_track in any::<bool>(),
        ) {
            let near: heapless::Vec<(f32, f32), 8> = offsets.iter().copied().collect();
            let (closed, enumerated, events) = if one_track {
                let dets: heapless::Vec<Meas, 8> = near.iter().map(|&(x, y)| Meas::new(x, y, 0.0)).collect();
                closed_form_and_enumeration(&[pred(0.0, 0.0, 0.1)], &dets)
            } else {
                let tracks: heapless::Vec<Prediction, 8> = near.iter().map(|&(x, y)| pred(x, y, 0.1)).collect();
                closed_form_and_enumeration(&tracks, &[Meas::zeros()])
            };
            prop_assert_eq!(events as usize, near.len() + 1);
            for (rc, re) in closed.iter().zip(enumerated.iter()) {
                for (bc, be) in rc.iter().zip(re.iter()) {
                    prop_assert!((bc - be).abs() < 1e-6, "{} vs {}", bc, be);
                }
            }
        }

        /// For any scene, every track's β over its detections plus β0 is 1, every β is a
        /// probability, and no detection is shared beyond certainty.
        #[test]
        fn betas_sum_to_one(
            tr in proptest::collection::vec((-5.0f32..5.0, -5.0f32..5.0, 0.05f32..2.0), 0..12),
            de in proptest::collection::vec((-5.0f32..5.0, -5.0f32..5.0), 0..12),
            budget in 1u32..5000,
        ) {
            let tracks: heapless::Vec<Prediction, 16> = tr.iter().map(|&(x, y, v)| pred(x, y, v)).collect();
            let dets: heapless::Vec<Meas, 16> = de.iter().map(|&(x, y)| Meas::new(x, y, 0.0)).collect();
            let cfg = JpdaConfig { max_events: budget, ..JpdaConfig::default() };
            let mut a = Association::<16, 16>::default();
            a.associate(&tracks, &dets, &[], &cfg);
            for t in 0..tracks.len() {
                let s: f32 = a.beta[t].iter().sum::<f32>() + a.beta0[t];
                prop_assert!((s - 1.0).abs() < 1e-4, "track {}: {}", t, s);
                for d in 0..dets.len() {
                    prop_assert!((0.0..=1.0 + 1e-6).contains(&a.beta[t][d]));
                    prop_assert!(a.gated[t][d] || a.beta[t][d] == 0.0);
                }
            }
            for d in 0..dets.len() {
                let s: f32 = (0..tracks.len()).map(|t| a.beta[t][d]).sum();
                prop_assert!(s <= 1.0 + 1e-3, "detection {} shared {}", d, s);
            }
        }
    }
}
