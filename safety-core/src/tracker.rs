//! Multi-object tracker (thesis 4.3.2), time-true: IMM prediction ([`imm`], two
//! constant-velocity models of [`ekf`]), JPDA association and combined update ([`jpda`]), and
//! track management in time.
//!
//! ## Each measurement once, at its own time
//! Perception streams objects: a detection list holds the boxes that closed since the last list
//! (each object once per revolution), every box with its own time of validity, and the list's
//! time says how far the sweep had got. A list is therefore a *partial* scan: a track with no
//! box near it in this list is simply not in it (it is not predicted, nor counted as missed).
//! A track with a box near it is predicted to that box's time (never backwards: a box older
//! than the track's estimate is moved to the estimate's time by the track's velocity), and the
//! association takes each box's innovation at the box's own time.
//!
//! ## Track management in seconds
//! - a track is *confirmed* when it was hit in `confirm_hits` passes of the sweep within the last
//!   `confirm_window_s`; hits less than half a LiDAR period apart are one pass (two boxes of one
//!   split object, or the same object in two lists, never count twice);
//! - a tentative track that is not confirmed within `confirm_window_s` of its birth is deleted;
//! - a confirmed track unseen for more than 1.5 LiDAR periods (it missed a pass) is *coasting*
//!   (still rated), and it is deleted when unseen for `delete_after_s`.
//!
//! So the emission rate of the lists (per packet, per sector, per revolution) changes the
//! latency, not the confirmation or the deletion times. Unassigned and weak boxes start
//! tentative tracks. Ids are stable and never reused (T1, T2, … as in fig. 6.2).

use crate::ekf::{self, Cov, EkfConfig, Meas, MeasCov, State};
use crate::imm::{self, ImmConfig, MODES};
use crate::jpda::{signed_dt_s, Association, JpdaConfig, Prediction};
use ipc_schema::msg::{Detection, TrackState};

/// Tracker parameters (from config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// Filter noise; `accel_psd` is the manoeuvring model's.
    pub ekf: EkfConfig,
    /// The quiet model and the mode switching.
    pub imm: ImmConfig,
    /// Association.
    pub jpda: JpdaConfig,
    /// Passes with a hit needed to confirm (1..=8).
    pub confirm_hits: u8,
    /// Window in which the hits must fall, s.
    pub confirm_window_s: f32,
    /// A track unseen this long is deleted, s.
    pub delete_after_s: f32,
    /// The LiDAR's revolution, s: hits closer than half of it are one pass; a track unseen for
    /// 1.5 of it is coasting.
    pub lidar_period_s: f32,
    /// A detection whose total association probability is below this starts a new track.
    pub weak_beta: f32,
    /// Largest prediction step, s (a longer gap is treated as this long; the input monitor
    /// brakes on stale detections long before).
    pub max_dt_s: f32,
}

impl Default for TrackerConfig {
    /// 3 passes within 0.5 s to confirm (0.2 s at the earliest at 10 Hz), delete after 0.5 s
    /// unseen, the VLP-16 at 10 Hz; weak below 0.1.
    fn default() -> Self {
        Self {
            ekf: EkfConfig::default(),
            imm: ImmConfig::default(),
            jpda: JpdaConfig::default(),
            confirm_hits: 3,
            confirm_window_s: 0.5,
            delete_after_s: 0.5,
            lidar_period_s: 0.1,
            weak_beta: 0.1,
            max_dt_s: 1.0,
        }
    }
}

/// Hit times a track keeps (enough for `confirm_hits ≤ 8`).
const HIT_HISTORY: usize = 8;

fn s_to_ns(s: f32) -> u64 {
    (s.max(0.0) * 1.0e9) as u64
}

/// One track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// Stable id.
    pub id: u32,
    /// Life-cycle state.
    pub state: TrackState,
    /// Combined state estimate at `t_ns`.
    pub x: State,
    /// Combined covariance at `t_ns`.
    pub p: Cov,
    /// Time of the estimate, ns.
    pub t_ns: u64,
    /// Extent `[l w h]` of the last associated box, m.
    pub extent_m: [f32; 3],
    /// Probability of the quiet and the manoeuvring model.
    pub mode_probability: [f32; MODES],
    modes_x: [State; MODES],
    modes_p: [Cov; MODES],
    born_ns: u64,
    last_hit_ns: u64,
    /// Times of the last passes with a hit, newest first; `hit_n` valid.
    hits_ns: [u64; HIT_HISTORY],
    hit_n: u8,
}

impl Track {
    /// When the track was last hit, ns.
    pub fn last_hit_ns(&self) -> u64 {
        self.last_hit_ns
    }

    fn hits_since(&self, t_ns: u64) -> u32 {
        self.hits_ns
            .iter()
            .take(usize::from(self.hit_n))
            .filter(|&&h| h >= t_ns)
            .count() as u32
    }

    /// A hit at `t_ns`: a new pass if it is at least `spacing_ns` after the last counted one.
    fn hit(&mut self, t_ns: u64, spacing_ns: u64) {
        self.last_hit_ns = self.last_hit_ns.max(t_ns);
        let newest = self.hits_ns.first().copied().unwrap_or(0);
        if self.hit_n > 0 && t_ns < newest.saturating_add(spacing_ns) {
            return;
        }
        self.hits_ns.rotate_right(1);
        if let Some(h) = self.hits_ns.first_mut() {
            *h = t_ns;
        }
        self.hit_n = self.hit_n.saturating_add(1).min(HIT_HISTORY as u8);
    }
}

/// What one update did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UpdateStats {
    /// Tracks started.
    pub started: u32,
    /// Tracks deleted.
    pub deleted: u32,
    /// Detections that needed a new track but found no free slot, or that came beyond the
    /// tracker's `D` detections a list (a fault either way: the scene is more crowded than the
    /// configured capacity).
    pub dropped_for_capacity: u32,
    /// JPDA clusters that used the bounded fallback.
    pub fallback_clusters: u32,
    /// Tracks that had a box near them and took part in the association.
    pub associated_tracks: u32,
}

/// A track's models predicted to one time, before the update.
#[derive(Debug, Clone, Copy)]
struct Prior {
    t_ns: u64,
    c: [f32; MODES],
    x: [State; MODES],
    p: [Cov; MODES],
}

/// The tracker with capacities `T` tracks and `D` detections per list (`T + D ≤ 128`).
#[derive(Debug, Clone)]
pub struct Tracker<const T: usize, const D: usize> {
    cfg: TrackerConfig,
    tracks: heapless::Vec<Track, T>,
    next_id: u32,
    assoc: Association<T, D>,
    /// The gate's chi-square quantile (once: 60 bisection steps).
    gate: f32,
}

impl<const T: usize, const D: usize> Tracker<T, D> {
    /// An empty tracker.
    pub fn new(cfg: TrackerConfig) -> Self {
        Self {
            cfg,
            tracks: heapless::Vec::new(),
            next_id: 1,
            assoc: Association::default(),
            gate: crate::jpda::chi2_3_quantile(cfg.jpda.gate_probability),
        }
    }

    /// Current tracks (estimates at their last update time).
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// The model of mode `j` (its own process noise).
    fn mode_cfg(&self, j: usize) -> EkfConfig {
        if j == imm::QUIET {
            EkfConfig {
                accel_psd: self.cfg.imm.quiet_accel_psd,
                ..self.cfg.ekf
            }
        } else {
            self.cfg.ekf
        }
    }

    fn dt_s(&self, to_ns: u64, from_ns: u64) -> f32 {
        (to_ns.saturating_sub(from_ns) as f32 * 1.0e-9).min(self.cfg.max_dt_s)
    }

    /// A track's state predicted to `t_ns` (no update) and the trace of its position
    /// covariance there, m² (the rest of the covariance is not needed to rate a track). The
    /// process noise is the models' mixture by their probabilities.
    pub fn predict_to(&self, tr: &Track, t_ns: u64) -> (State, f32) {
        let dt = self.dt_s(t_ns, tr.t_ns);
        let [mq, mm] = tr.mode_probability;
        let (q, m) = (self.cfg.imm.quiet_accel_psd, self.cfg.ekf.accel_psd);
        let mixed = EkfConfig {
            accel_psd: [0, 1, 2].map(|i| {
                mq * q.get(i).copied().unwrap_or(0.0) + mm * m.get(i).copied().unwrap_or(0.0)
            }),
            ..self.cfg.ekf
        };
        (
            ekf::predict_state(&tr.x, dt),
            ekf::predicted_position_var_m2(&tr.p, dt, &mixed),
        )
    }

    /// The IMM prior of a track at `t_ns` (mixing and each model's prediction).
    fn prior(&self, tr: &Track, t_ns: u64) -> Prior {
        let t = t_ns.max(tr.t_ns);
        let dt = self.dt_s(t, tr.t_ns);
        let (c, x0, p0) = imm::mix(
            &tr.modes_x,
            &tr.modes_p,
            &tr.mode_probability,
            dt,
            &self.cfg.imm,
        );
        let mut x = x0;
        let mut p = p0;
        for (j, (xj, pj)) in x.iter_mut().zip(p.iter_mut()).enumerate() {
            let (a, b) = ekf::predict(xj, pj, dt, &self.mode_cfg(j));
            *xj = a;
            *pj = b;
        }
        Prior { t_ns: t, c, x, p }
    }

    /// Processes one detection list whose sweep reached `list_tov_ns` (boxes carry their own
    /// times, none later than the list's).
    pub fn update(&mut self, list_tov_ns: u64, dets: &[Detection]) -> UpdateStats {
        let cfg = self.cfg;
        let mut stats = UpdateStats::default();
        let gate = self.gate;
        let meas_var: f32 = cfg.ekf.meas_std_m.iter().map(|s| s * s).sum();
        let n_dets = dets.len().min(D);
        // a list longer than the capacity is not cut short in silence
        stats.dropped_for_capacity =
            u32::try_from(dets.len().saturating_sub(n_dets)).unwrap_or(u32::MAX);
        let mut meas: heapless::Vec<Meas, D> = heapless::Vec::new();
        let mut meas_t: heapless::Vec<u64, D> = heapless::Vec::new();
        for d in dets.iter().take(n_dets) {
            let _ = meas.push(Meas::new(d.x_m, d.y_m, d.z_m));
            let _ = meas_t.push(d.time_of_validity_ns.min(list_tov_ns));
        }
        // 1. the tracks with a box near them, predicted to that box's time
        let mut priors: heapless::Vec<Prior, T> = heapless::Vec::new();
        let mut preds: heapless::Vec<Prediction, T> = heapless::Vec::new();
        let mut slot_of: [Option<u8>; T] = [None; T];
        for (ti, tr) in self.tracks.iter().enumerate() {
            let pos = ekf::position(&tr.x);
            let vel = ekf::velocity(&tr.x);
            let mut nearest: Option<(f32, u64)> = None;
            for (z, &tz) in meas.iter().zip(meas_t.iter()) {
                let dt = signed_dt_s(tz, tr.t_ns);
                let d2 = (z - (pos + vel * dt)).norm_squared();
                if nearest.is_none_or(|(b, _)| d2 < b) {
                    nearest = Some((d2, tz));
                }
            }
            let Some((d2, tz)) = nearest else {
                continue;
            };
            // νᵀS⁻¹ν ≥ |ν|²/tr(S): a box farther than this cannot pass the gate
            let reach2 = gate
                * (ekf::predicted_position_var_m2(&tr.p, self.dt_s(tz, tr.t_ns), &cfg.ekf)
                    + meas_var);
            let may_gate = d2 <= reach2;
            if !may_gate {
                continue;
            }
            let pr = self.prior(tr, tz);
            let (xc, pc) = imm::combine(&pr.x, &pr.p, &pr.c);
            let k = preds.len();
            if preds
                .push(Prediction {
                    z: ekf::position(&xc),
                    s: ekf::innovation_cov(&pc, &cfg.ekf),
                    velocity: ekf::velocity(&xc),
                    t_ns: pr.t_ns,
                })
                .is_ok()
                && priors.push(pr).is_ok()
            {
                if let Some(s) = slot_of.get_mut(ti) {
                    *s = Some(k as u8);
                }
            }
        }
        stats.associated_tracks = preds.len() as u32;
        // 2. association of those tracks with every box of the list
        self.assoc.associate(&preds, &meas, &meas_t, &cfg.jpda);
        stats.fallback_clusters = self.assoc.fallback_clusters;

        // 3. IMM-JPDA update of each associated track
        let spacing_ns = s_to_ns(0.5 * cfg.lidar_period_s);
        let pd = f64::from(crate::clamp(cfg.jpda.detection_probability, 0.0, 1.0));
        let pg = f64::from(crate::clamp(cfg.jpda.gate_probability, 0.0, 1.0));
        let lambda = f64::from(cfg.jpda.clutter_density_per_m3.max(1.0e-9));
        for (ti, tr) in self.tracks.iter_mut().enumerate() {
            let Some(k) = slot_of.get(ti).copied().flatten().map(usize::from) else {
                continue;
            };
            let (Some(pr), Some(beta), Some(&beta0)) = (
                priors.get(k),
                self.assoc.beta.get(k),
                self.assoc.beta0.get(k),
            ) else {
                continue;
            };
            let gated = self.assoc.gated_of(k).unwrap_or(&[]);
            let mut best: Option<(f32, usize)> = None;
            for &d in gated {
                let d = usize::from(d);
                let b = beta.get(d).copied().unwrap_or(0.0);
                if b > 0.0 && best.is_none_or(|(bb, _)| b > bb) {
                    best = Some((b, d));
                }
            }
            let mut xs = pr.x;
            let mut ps = pr.p;
            let mut lik = [1.0f64; MODES];
            if best.is_some() {
                for j in 0..MODES {
                    let mcfg = if j == imm::QUIET {
                        EkfConfig {
                            accel_psd: cfg.imm.quiet_accel_psd,
                            ..cfg.ekf
                        }
                    } else {
                        cfg.ekf
                    };
                    let (Some(xj), Some(pj)) = (pr.x.get(j), pr.p.get(j)) else {
                        continue;
                    };
                    let zj = ekf::position(xj);
                    let vj = ekf::velocity(xj);
                    let s = ekf::innovation_cov(pj, &mcfg);
                    let Some((k_gain, s_inv)) = ekf::gain_and_inverse(pj, &s) else {
                        continue;
                    };
                    let det_s = f64::from(s.determinant()).max(1.0e-30);
                    let norm = 1.0 / (crate::jpda::GAUSS_NORM_3D * libm::sqrt(det_s));
                    let mut nu_bar = Meas::zeros();
                    let mut spread = MeasCov::zeros();
                    // the PDA likelihood of the model (Bar-Shalom & Li): the no-detection term
                    // and each gated box's density, as the association weighs them
                    let mut l = 1.0 - pd * pg;
                    for &d in gated {
                        let d = usize::from(d);
                        let (Some(z), Some(&td)) = (meas.get(d), meas_t.get(d)) else {
                            continue;
                        };
                        let mut nu = z - (zj + vj * signed_dt_s(td, pr.t_ns));
                        ekf::flush_negligible(&mut nu);
                        let m2 = (nu.transpose() * s_inv * nu).x;
                        if m2.is_finite() {
                            l += pd / lambda * norm * f64::from(libm::expf(-0.5 * m2.min(80.0)));
                        }
                        let b = beta.get(d).copied().unwrap_or(0.0);
                        if b > 0.0 {
                            nu_bar += nu * b;
                            spread += nu * nu.transpose() * b;
                        }
                    }
                    spread -= nu_bar * nu_bar.transpose();
                    if let (Some(xo), Some(po), Some(lo)) =
                        (xs.get_mut(j), ps.get_mut(j), lik.get_mut(j))
                    {
                        *xo = xj + k_gain * nu_bar;
                        *po = ekf::jpda_posterior_cov(pj, &k_gain, beta0, &spread, &mcfg);
                        *lo = l;
                    }
                }
            }
            let mu = if best.is_some() {
                imm::update_probabilities(pr.c, lik)
            } else {
                pr.c
            };
            // no subnormal float is stored (see `ekf::NEGLIGIBLE`)
            for m in xs.iter_mut() {
                ekf::flush_negligible(m);
            }
            for m in ps.iter_mut() {
                ekf::flush_negligible(m);
            }
            let (mut xc, mut pc) = imm::combine(&xs, &ps, &mu);
            ekf::flush_negligible(&mut xc);
            ekf::flush_negligible(&mut pc);
            tr.modes_x = xs;
            tr.modes_p = ps;
            tr.mode_probability = mu;
            tr.x = xc;
            tr.p = pc;
            tr.t_ns = pr.t_ns;
            if let Some((b, d)) = best {
                if let Some(det) = dets.get(d) {
                    tr.extent_m = [det.l_m, det.w_m, det.h_m];
                }
                if b >= cfg.weak_beta {
                    tr.hit(meas_t.get(d).copied().unwrap_or(pr.t_ns), spacing_ns);
                }
            }
        }

        // 4. management in time, at the list's time
        for tr in self.tracks.iter_mut() {
            Self::manage(tr, list_tov_ns, &cfg);
        }
        let before = self.tracks.len();
        self.tracks
            .retain(|tr| !Self::is_dead(tr, list_tov_ns, &cfg));
        stats.deleted = (before.saturating_sub(self.tracks.len())) as u32;

        // 5. unassigned and weak detections start tentative tracks, at their own time
        for (d, det) in dets.iter().enumerate().take(meas.len()) {
            if self.assoc.detection_beta(d) >= cfg.weak_beta {
                continue;
            }
            let t = meas_t.get(d).copied().unwrap_or(list_tov_ns);
            let z = Meas::new(det.x_m, det.y_m, det.z_m);
            let (x, p) = ekf::initiate(&z, &cfg.ekf);
            let mut tr = Track {
                id: self.next_id,
                state: TrackState::Tentative,
                x,
                p,
                t_ns: t,
                extent_m: [det.l_m, det.w_m, det.h_m],
                mode_probability: [0.5, 0.5],
                modes_x: [x; MODES],
                modes_p: [p; MODES],
                born_ns: t,
                last_hit_ns: t,
                hits_ns: [0; HIT_HISTORY],
                hit_n: 0,
            };
            tr.hit(t, spacing_ns);
            Self::manage(&mut tr, list_tov_ns, &cfg);
            if self.tracks.push(tr).is_ok() {
                self.next_id = self.next_id.wrapping_add(1).max(1);
                stats.started = stats.started.saturating_add(1);
            } else {
                stats.dropped_for_capacity = stats.dropped_for_capacity.saturating_add(1);
            }
        }
        stats
    }

    fn manage(tr: &mut Track, now_ns: u64, cfg: &TrackerConfig) {
        let window = s_to_ns(cfg.confirm_window_s);
        let unseen = now_ns.saturating_sub(tr.last_hit_ns);
        let coast_after = s_to_ns(1.5 * cfg.lidar_period_s);
        match tr.state {
            TrackState::Tentative => {
                if tr.hits_since(now_ns.saturating_sub(window)) >= u32::from(cfg.confirm_hits) {
                    tr.state = TrackState::Confirmed;
                }
            }
            TrackState::Confirmed | TrackState::Coasting => {
                tr.state = if unseen > coast_after {
                    TrackState::Coasting
                } else {
                    TrackState::Confirmed
                };
            }
        }
    }

    fn is_dead(tr: &Track, now_ns: u64, cfg: &TrackerConfig) -> bool {
        match tr.state {
            // not confirmed within the window after its birth
            TrackState::Tentative => {
                now_ns.saturating_sub(tr.born_ns) > s_to_ns(cfg.confirm_window_s)
            }
            _ => now_ns.saturating_sub(tr.last_hit_ns) > s_to_ns(cfg.delete_after_s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    extern crate std;
    use std::{println, vec};

    fn det_at(x: f32, y: f32, t_ns: u64) -> Detection {
        Detection {
            x_m: x,
            y_m: y,
            z_m: 0.9,
            l_m: 0.5,
            w_m: 0.5,
            h_m: 1.8,
            point_count: 50,
            yaw_rad: 0.0,
            time_of_validity_ns: t_ns,
        }
    }

    const MS: u64 = 1_000_000;
    const DT: u64 = 100 * MS;

    #[test]
    fn confirm_after_three_passes_then_coast_and_delete_in_time() {
        let mut t = Tracker::<8, 8>::new(TrackerConfig::default());
        t.update(0, &[det_at(5.0, 0.0, 0)]);
        assert_eq!(t.tracks()[0].state, TrackState::Tentative);
        t.update(DT, &[det_at(5.0, 0.1, DT)]);
        assert_eq!(t.tracks()[0].state, TrackState::Tentative);
        t.update(2 * DT, &[det_at(5.0, 0.2, 2 * DT)]);
        assert_eq!(t.tracks()[0].state, TrackState::Confirmed);
        assert_eq!(t.tracks()[0].id, 1);
        // lists without it (other parts of the sweep) every 10 ms: it coasts once it missed a
        // pass (1.5 periods unseen), and is deleted after 0.5 s unseen
        let mut deleted_at = None;
        for k in 21..100u64 {
            let now = k * 10 * MS;
            let s = t.update(now, &[]);
            let unseen = now - 2 * DT;
            if s.deleted > 0 {
                deleted_at = Some(unseen);
                break;
            }
            let want = if unseen > 150 * MS {
                TrackState::Coasting
            } else {
                TrackState::Confirmed
            };
            assert_eq!(t.tracks()[0].state, want, "unseen {} ms", unseen / MS);
        }
        assert_eq!(
            deleted_at,
            Some(510 * MS),
            "deleted once unseen for more than 0.5 s"
        );
    }

    /// The same points in three consecutive 10 ms lists (a split or a re-detection): one pass,
    /// not three; the track is not confirmed in 30 ms.
    #[test]
    fn repeated_boxes_within_a_pass_count_once() {
        let mut t = Tracker::<8, 8>::new(TrackerConfig::default());
        for k in 0..3u64 {
            t.update(k * 10 * MS, &[det_at(5.0, 0.0, k * 10 * MS)]);
        }
        assert_eq!(t.tracks().len(), 1);
        assert_eq!(t.tracks()[0].state, TrackState::Tentative);
        // two halves of one split object in one list: one pass
        let mut t = Tracker::<8, 8>::new(TrackerConfig::default());
        for k in 0..3u64 {
            t.update(
                k * DT,
                &[det_at(5.0, -0.2, k * DT), det_at(5.0, 0.25, k * DT + MS)],
            );
        }
        assert!(t.tracks().iter().all(|tr| tr.hit_n <= 3));
    }

    /// The emission rate changes nothing but latency: an object seen once per revolution
    /// confirms at the same time whether the lists come every revolution or every 10 ms.
    #[test]
    fn confirmation_does_not_depend_on_the_list_rate() {
        let confirmed_at = |list_every_ms: u64| {
            let mut t = Tracker::<8, 8>::new(TrackerConfig::default());
            let every = list_every_ms * MS;
            let mut now = every;
            loop {
                // the object is swept 37 ms into every revolution; a list holds what the sweep
                // passed since the last list
                let k = (now / DT) * DT + 37 * MS;
                let tov = if k <= now { k } else { k.saturating_sub(DT) };
                let boxes = if tov + every > now {
                    vec![det_at(4.0, 1.0, tov)]
                } else {
                    vec![]
                };
                t.update(now, &boxes);
                if t.tracks()
                    .iter()
                    .any(|tr| tr.state == TrackState::Confirmed)
                {
                    return (t.tracks()[0].last_hit_ns(), now);
                }
                now += every;
                assert!(now < 5_000 * MS, "never confirmed");
            }
        };
        // the third pass confirms, whatever the list rate; only the list that says so comes
        // later with fewer lists
        let (fast, slow) = (confirmed_at(10), confirmed_at(100));
        assert_eq!(fast.0, 237 * MS);
        assert_eq!(slow.0, 237 * MS);
        assert_eq!((fast.1, slow.1), (240 * MS, 300 * MS));
    }

    #[test]
    fn clutter_does_not_confirm() {
        let mut t = Tracker::<8, 8>::new(TrackerConfig::default());
        // a detection that jumps around: never 3 hits on one track
        let pts = [
            (5.0, 0.0),
            (10.0, 5.0),
            (-3.0, 8.0),
            (0.0, -9.0),
            (7.0, 7.0),
            (-8.0, -2.0),
        ];
        for (k, (x, y)) in pts.iter().enumerate() {
            let now = k as u64 * DT;
            t.update(now, &[det_at(*x, *y, now)]);
            assert!(t
                .tracks()
                .iter()
                .all(|tr| tr.state == TrackState::Tentative));
        }
    }

    /// A reproducible normal deviate (Box-Muller over a xorshift).
    fn normal(s: &mut u64) -> f32 {
        let mut u = || {
            *s ^= *s << 13;
            *s ^= *s >> 7;
            *s ^= *s << 17;
            ((*s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        ((-2.0 * a.ln()).sqrt() * (core::f64::consts::TAU * b).cos()) as f32
    }

    /// Velocity accuracy (the target): walkers at constant velocity (1-1.5 m/s, any
    /// heading), seen at 10 Hz with 5 cm noise per axis; after 2 s the velocity error RMS is
    /// at most 0.15 m/s. The truth is the walkers' own straight paths.
    #[test]
    fn constant_velocity_walker_velocity_error_after_two_seconds() {
        let mut s = 0x5EED_u64;
        let (mut sum2, mut n) = (0.0f64, 0u32);
        for w in 0..40 {
            let heading = w as f32 * 0.7;
            let speed = 1.0 + 0.0125 * w as f32;
            let (vx, vy) = (speed * heading.cos(), speed * heading.sin());
            let mut t = Tracker::<8, 8>::new(TrackerConfig::default());
            for k in 0..60u64 {
                let ts = k as f32 * 0.1;
                let (x, y) = (3.0 + vx * ts, -2.0 + vy * ts);
                let d = det_at(x + 0.05 * normal(&mut s), y + 0.05 * normal(&mut s), k * DT);
                t.update(k * DT, &[d]);
                if ts >= 2.0 {
                    assert_eq!(t.tracks().len(), 1, "walker {w} at {ts} s");
                    let v = ekf::velocity(&t.tracks()[0].x);
                    sum2 += f64::from((v.x - vx).powi(2) + (v.y - vy).powi(2));
                    n += 1;
                }
            }
        }
        let rms = (sum2 / f64::from(n)).sqrt();
        println!("velocity error RMS after 2 s: {rms:.3} m/s over {n} samples");
        assert!(rms <= 0.15, "{rms}");
    }

    /// Two walkers cross 1.6 m apart at 1 m/s in opposite directions with 5 cm noise: each
    /// keeps its id, and the position error RMS stays near the noise.
    #[test]
    fn crossing_walkers_keep_their_ids() {
        let mut s = 0xC055_u64;
        let mut t = Tracker::<8, 8>::new(TrackerConfig::default());
        let (mut sum2, mut n) = (0.0f64, 0u32);
        for k in 0..50u64 {
            let ts = k as f32 * 0.1;
            let a = (-2.5 + ts, 0.8);
            let b = (2.5 - ts, -0.8);
            let mut noisy = |p: (f32, f32), dt_ms: u64| {
                det_at(
                    p.0 + 0.05 * normal(&mut s),
                    p.1 + 0.05 * normal(&mut s),
                    k * DT + dt_ms * MS,
                )
            };
            // swept 30 ms apart within the revolution, in one list
            let dets = [noisy(a, 0), noisy((b.0 - 0.03, b.1), 30)];
            t.update(k * DT + 40 * MS, &dets);
            if k >= 10 {
                for (id, truth) in [(1u32, a), (2u32, b)] {
                    let tr = t.tracks().iter().find(|tr| tr.id == id).expect("track");
                    let (x, _) = t.predict_to(tr, k * DT);
                    sum2 += f64::from((x[0] - truth.0).powi(2) + (x[2] - truth.1).powi(2));
                    n += 1;
                }
            }
        }
        let a = t.tracks().iter().find(|tr| tr.id == 1).expect("track 1");
        let b = t.tracks().iter().find(|tr| tr.id == 2).expect("track 2");
        assert!(
            a.x[1] > 0.5 && a.x[2] > 0.5,
            "T1 stays the +x walker: {:?}",
            a.x
        );
        assert!(
            b.x[1] < -0.5 && b.x[2] < -0.5,
            "T2 stays the −x walker: {:?}",
            b.x
        );
        assert_eq!(t.tracks().len(), 2);
        let rms = (sum2 / f64::from(n)).sqrt();
        println!("crossing walkers: position RMSE {rms:.3} m");
        assert!(rms < 0.07, "{rms}");
    }

    /// A box measured before the track's last update (a split part emitted later than a part
    /// seen after it) never moves the estimate back in time.
    #[test]
    fn an_older_box_never_predicts_backwards() {
        let mut t = Tracker::<8, 8>::new(TrackerConfig::default());
        t.update(100 * MS, &[det_at(5.0, 0.0, 100 * MS)]);
        t.update(110 * MS, &[det_at(5.0, 0.05, 90 * MS)]);
        assert_eq!(t.tracks()[0].t_ns, 100 * MS);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 128, rng_seed: proptest::test_runner::RngSeed::Fixed(0x7AC5), ..proptest::prelude::ProptestConfig::default() })]
        /// Walkers seen through clutter: every list gives each of up to four walkers zero to
        /// three detections within ±0.5 m (so tracks share detections and the JPDA spread
        /// term is active), at 50-200 ms, each box 0-40 ms before its list; every track's
        /// combined and per-model covariances stay symmetric positive definite.
        #[test]
        fn jpda_updates_keep_covariances_positive_definite(
            frames in proptest::collection::vec(
                (50u64..200, proptest::collection::vec((0usize..4, -0.5f32..0.5, -0.5f32..0.5, 0u64..40), 0..10)),
                1..60,
            )
        ) {
            let mut t = Tracker::<16, 16>::new(TrackerConfig::default());
            let mut now = 0u64;
            for (k, (dt_ms, hits)) in frames.iter().enumerate() {
                now += dt_ms * MS;
                let s = k as f32 * 0.1;
                let walkers = [(2.0 + s, 0.5), (2.0 - s, -0.5), (-3.0, 1.0 + s), (0.5 * s, 4.0)];
                let mut dets: heapless::Vec<Detection, 16> = heapless::Vec::new();
                for &(w, dx, dy, age_ms) in hits {
                    let (x, y) = walkers[w];
                    dets.push(det_at(x + dx, y + dy, now - age_ms * MS)).expect("at most 10 per list");
                }
                t.update(now, &dets);
                for tr in t.tracks() {
                    for p in [tr.p, tr.modes_p[0], tr.modes_p[1]] {
                        let sym = (p - p.transpose()).abs().max() <= 1e-4 * p.abs().max().max(1.0);
                        proptest::prop_assert!(sym, "not symmetric: {}", p);
                        proptest::prop_assert!(nalgebra::Cholesky::new(p).is_some(), "not positive definite: {}", p);
                    }
                    let mu: f32 = tr.mode_probability.iter().sum();
                    proptest::prop_assert!((mu - 1.0).abs() < 1e-4, "{:?}", tr.mode_probability);
                }
            }
        }
    }

    /// Three boxes 10 m apart, each far outside the others' gates: three tracks wanted.
    fn three_far_boxes() -> [Detection; 3] {
        [
            det_at(0.0, 0.0, 0),
            det_at(10.0, 0.0, 0),
            det_at(20.0, 0.0, 0),
        ]
    }

    #[test]
    fn capacity_overflow_is_counted() {
        let mut t = Tracker::<2, 4>::new(TrackerConfig::default());
        let s = t.update(0, &three_far_boxes());
        assert_eq!(s.started, 2);
        assert_eq!(s.dropped_for_capacity, 1);
    }

    #[test]
    fn detections_beyond_the_list_capacity_are_counted() {
        // room for 8 tracks but 2 detections a list: of 3 boxes far apart, 2 start tracks and
        // the third is counted, not cut off unseen
        let mut t = Tracker::<8, 2>::new(TrackerConfig::default());
        let s = t.update(0, &three_far_boxes());
        assert_eq!(s.started, 2);
        assert_eq!(s.dropped_for_capacity, 1);
    }

    fn subnormals(tr: &Track) -> usize {
        let models = (tr.modes_x.iter().flat_map(|x| x.iter()))
            .chain(tr.modes_p.iter().flat_map(|p| p.iter()));
        (tr.x.iter().chain(tr.p.iter()).chain(models))
            .filter(|v| v.is_subnormal())
            .count()
    }

    /// A parked vehicle measured at exactly the same place every pass (as the same points
    /// give the same box centre): its velocity and cross-axis covariances decay towards zero
    /// geometrically and would pass through IEEE subnormal floats, which x86 handles in
    /// microcode (about a hundred times slower), so a step's time would depend on how long
    /// an object stood still. The IEEE classification (`f32::is_subnormal`) is the truth.
    #[test]
    fn a_still_object_leaves_no_subnormal_float_in_its_track() {
        let mut t = Tracker::<4, 4>::new(TrackerConfig::default());
        let mut worst = 0;
        for k in 0..3_000u64 {
            let now = k * DT;
            t.update(now, &[det_at(6.0, -5.0, now), det_at(-7.0, 4.0, now)]);
            for tr in t.tracks() {
                worst = worst.max(subnormals(tr));
            }
        }
        assert_eq!(t.tracks().len(), 2);
        assert_eq!(
            worst, 0,
            "subnormal floats in a track's state or covariances"
        );
    }
}
