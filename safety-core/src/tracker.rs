//! Multi-object tracker: Kalman prediction, JPDA association and combined update, and track
//! management (thesis 4.3.2): unassigned and weak detections start tentative tracks; a track
//! is confirmed when it was hit in M of its last N frames; a confirmed track that misses becomes
//! coasting and is deleted after K consecutive misses. Ids are stable and never reused
//! (T1, T2, … as in fig. 6.2).

use crate::ekf::{self, Cov, EkfConfig, Meas, State};
use crate::jpda::{Association, JpdaConfig, Prediction};
use ipc_schema::msg::{Detection, TrackState};

/// Tracker parameters (from config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// Filter noise.
    pub ekf: EkfConfig,
    /// Association.
    pub jpda: JpdaConfig,
    /// M of M-of-N confirmation.
    pub confirm_hits: u8,
    /// N of M-of-N confirmation (≤ 8).
    pub confirm_window: u8,
    /// K: consecutive misses after which a confirmed track is deleted.
    pub delete_after_misses: u8,
    /// A detection whose total association probability is below this starts a new track.
    pub weak_beta: f32,
    /// Largest prediction step, s (a longer gap is treated as this long; the input monitor
    /// brakes on stale detections long before).
    pub max_dt_s: f32,
}

impl Default for TrackerConfig {
    /// 3 of 5 frames (0.3 s at 10 Hz) to confirm, delete after 5 misses (0.5 s); weak below 0.1.
    fn default() -> Self {
        Self {
            ekf: EkfConfig::default(),
            jpda: JpdaConfig::default(),
            confirm_hits: 3,
            confirm_window: 5,
            delete_after_misses: 5,
            weak_beta: 0.1,
            max_dt_s: 1.0,
        }
    }
}

/// One track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// Stable id.
    pub id: u32,
    /// Life-cycle state.
    pub state: TrackState,
    /// State estimate at `t_ns`.
    pub x: State,
    /// Covariance at `t_ns`.
    pub p: Cov,
    /// Time of the estimate, ns.
    pub t_ns: u64,
    /// Extent `[l w h]` of the last associated box, m.
    pub extent_m: [f32; 3],
    history: u8,
    frames: u8,
    misses: u8,
}

/// What one update did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UpdateStats {
    /// Tracks started.
    pub started: u32,
    /// Tracks deleted.
    pub deleted: u32,
    /// Detections that needed a new track but found no free slot (a fault: the scene is
    /// more crowded than the configured capacity).
    pub dropped_for_capacity: u32,
    /// JPDA clusters that used the bounded fallback.
    pub fallback_clusters: u32,
}

/// The tracker with capacities `T` tracks and `D` detections per frame (`T + D ≤ 128`).
#[derive(Debug, Clone)]
pub struct Tracker<const T: usize, const D: usize> {
    cfg: TrackerConfig,
    tracks: heapless::Vec<Track, T>,
    next_id: u32,
    assoc: Association<T, D>,
}

impl<const T: usize, const D: usize> Tracker<T, D> {
    /// An empty tracker.
    pub fn new(cfg: TrackerConfig) -> Self {
        Self {
            cfg,
            tracks: heapless::Vec::new(),
            next_id: 1,
            assoc: Association::default(),
        }
    }

    /// Current tracks (estimates at their last update time).
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// A track's state predicted to `t_ns` (no update) and the trace of its position
    /// covariance there, m² (the rest of the covariance is not needed to rate a track).
    pub fn predict_to(&self, tr: &Track, t_ns: u64) -> (State, f32) {
        let dt = (t_ns.saturating_sub(tr.t_ns) as f32 * 1.0e-9).min(self.cfg.max_dt_s);
        (
            ekf::predict_state(&tr.x, dt),
            ekf::predicted_position_var_m2(&tr.p, dt, &self.cfg.ekf),
        )
    }

    /// Processes one detection frame measured at `t_ns`.
    pub fn update(&mut self, t_ns: u64, dets: &[Detection]) -> UpdateStats {
        let cfg = self.cfg;
        let mut stats = UpdateStats::default();
        // predict every track to the frame time
        let mut preds: heapless::Vec<Prediction, T> = heapless::Vec::new();
        for tr in self.tracks.iter_mut() {
            let dt = (t_ns.saturating_sub(tr.t_ns) as f32 * 1.0e-9).min(cfg.max_dt_s);
            let (x, p) = ekf::predict(&tr.x, &tr.p, dt, &cfg.ekf);
            tr.x = x;
            tr.p = p;
            tr.t_ns = t_ns.max(tr.t_ns);
            let _ = preds.push(Prediction {
                z: ekf::position(&x),
                s: ekf::innovation_cov(&p, &cfg.ekf),
            });
        }
        let mut meas: heapless::Vec<Meas, D> = heapless::Vec::new();
        for d in dets.iter().take(D) {
            let _ = meas.push(Meas::new(d.x_m, d.y_m, d.z_m));
        }
        self.assoc.associate(&preds, &meas, &cfg.jpda);
        stats.fallback_clusters = self.assoc.fallback_clusters;

        // combined (JPDA) update of every track
        for (t, tr) in self.tracks.iter_mut().enumerate() {
            let (Some(beta), Some(&beta0), Some(nus), Some(pred)) = (
                self.assoc.beta.get(t),
                self.assoc.beta0.get(t),
                self.assoc.innovation.get(t),
                preds.get(t),
            ) else {
                continue;
            };
            let mut nu_bar = Meas::zeros();
            let mut spread = ekf::MeasCov::zeros();
            let mut best: Option<(f32, usize)> = None;
            // only the gated detections can have β > 0 (ascending, as the full row)
            for &d in self.assoc.gated_of(t).unwrap_or(&[]) {
                let d = usize::from(d);
                let (Some(&b), Some(nu)) = (beta.get(d), nus.get(d)) else {
                    continue;
                };
                if b > 0.0 {
                    nu_bar += nu * b;
                    spread += nu * nu.transpose() * b;
                    if best.is_none_or(|(bb, _)| b > bb) {
                        best = Some((b, d));
                    }
                }
            }
            let hit = matches!(best, Some((b, _)) if b >= cfg.weak_beta);
            if best.is_some() {
                if let Some(k) = ekf::gain(&tr.p, &pred.s) {
                    spread -= nu_bar * nu_bar.transpose();
                    tr.x += k * nu_bar;
                    tr.p = ekf::jpda_posterior_cov(&tr.p, &k, beta0, &spread, &cfg.ekf);
                }
            }
            if let Some((_, d)) = best {
                if let Some(det) = dets.get(d) {
                    tr.extent_m = [det.l_m, det.w_m, det.h_m];
                }
            }
            Self::manage(tr, hit, &cfg);
        }
        let before = self.tracks.len();
        self.tracks.retain(|tr| !Self::is_dead(tr, &cfg));
        stats.deleted = (before.saturating_sub(self.tracks.len())) as u32;

        // unassigned and weak detections start tentative tracks
        for (d, det) in dets.iter().enumerate().take(meas.len()) {
            if self.assoc.detection_beta(d) >= cfg.weak_beta {
                continue;
            }
            let z = Meas::new(det.x_m, det.y_m, det.z_m);
            let (x, p) = ekf::initiate(&z, &cfg.ekf);
            let tr = Track {
                id: self.next_id,
                state: TrackState::Tentative,
                x,
                p,
                t_ns,
                extent_m: [det.l_m, det.w_m, det.h_m],
                history: 1,
                frames: 1,
                misses: 0,
            };
            if self.tracks.push(tr).is_ok() {
                self.next_id = self.next_id.wrapping_add(1).max(1);
                stats.started = stats.started.saturating_add(1);
            } else {
                stats.dropped_for_capacity = stats.dropped_for_capacity.saturating_add(1);
            }
        }
        stats
    }

    fn manage(tr: &mut Track, hit: bool, cfg: &TrackerConfig) {
        tr.history = (tr.history << 1) | u8::from(hit);
        tr.frames = tr.frames.saturating_add(1);
        let window = cfg.confirm_window.clamp(1, 8);
        let mask = if window >= 8 {
            u8::MAX
        } else {
            (1u8 << window).wrapping_sub(1)
        };
        match tr.state {
            TrackState::Tentative => {
                if (tr.history & mask).count_ones() >= u32::from(cfg.confirm_hits) {
                    tr.state = TrackState::Confirmed;
                    tr.misses = 0;
                } else if !hit {
                    tr.misses = tr.misses.saturating_add(1);
                }
            }
            TrackState::Confirmed | TrackState::Coasting => {
                if hit {
                    tr.state = TrackState::Confirmed;
                    tr.misses = 0;
                } else {
                    tr.state = TrackState::Coasting;
                    tr.misses = tr.misses.saturating_add(1);
                }
            }
        }
    }

    fn is_dead(tr: &Track, cfg: &TrackerConfig) -> bool {
        match tr.state {
            // a tentative track that can no longer reach M hits within its first N frames
            TrackState::Tentative => tr.frames >= cfg.confirm_window.clamp(1, 8),
            _ => tr.misses >= cfg.delete_after_misses,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(x: f32, y: f32) -> Detection {
        Detection {
            x_m: x,
            y_m: y,
            z_m: 0.9,
            l_m: 0.5,
            w_m: 0.5,
            h_m: 1.8,
            point_count: 50,
            yaw_rad: 0.0,
        }
    }

    const DT: u64 = 100_000_000;

    #[test]
    fn confirm_after_three_of_five_then_coast_and_delete() {
        let mut t = Tracker::<8, 8>::new(TrackerConfig::default());
        t.update(0, &[det(5.0, 0.0)]);
        assert_eq!(t.tracks()[0].state, TrackState::Tentative);
        t.update(DT, &[det(5.0, 0.1)]);
        assert_eq!(t.tracks()[0].state, TrackState::Tentative);
        t.update(2 * DT, &[det(5.0, 0.2)]);
        assert_eq!(t.tracks()[0].state, TrackState::Confirmed);
        assert_eq!(t.tracks()[0].id, 1);
        for k in 3..7 {
            t.update(k * DT, &[]);
            assert_eq!(t.tracks()[0].state, TrackState::Coasting);
        }
        let s = t.update(7 * DT, &[]);
        assert_eq!(s.deleted, 1);
        assert!(t.tracks().is_empty());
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
            t.update(k as u64 * DT, &[det(*x, *y)]);
            assert!(t
                .tracks()
                .iter()
                .all(|tr| tr.state == TrackState::Tentative));
        }
    }

    #[test]
    fn two_walkers_keep_their_ids_when_passing() {
        let mut t = Tracker::<8, 8>::new(TrackerConfig::default());
        // A walks +x at 1 m/s along y = 0.8, B walks −x along y = −0.8; they pass at t = 2.5 s.
        for k in 0..50u64 {
            let s = k as f32 * 0.1;
            t.update(k * DT, &[det(-2.5 + s, 0.8), det(2.5 - s, -0.8)]);
        }
        let a = t.tracks().iter().find(|tr| tr.id == 1).expect("track 1");
        let b = t.tracks().iter().find(|tr| tr.id == 2).expect("track 2");
        assert!(
            a.x[2] > 0.0 && a.x[1] > 0.5,
            "T1 stays the +x walker: {:?}",
            a.x
        );
        assert!(
            b.x[2] < 0.0 && b.x[1] < -0.5,
            "T2 stays the −x walker: {:?}",
            b.x
        );
        assert_eq!(t.tracks().len(), 2);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 128, rng_seed: proptest::test_runner::RngSeed::Fixed(0x7AC5), ..proptest::prelude::ProptestConfig::default() })]
        /// Walkers seen through clutter: every frame gives each of up to four walkers zero to
        /// three detections within ±0.5 m (so tracks share detections and the JPDA spread
        /// term is active), at 50-200 ms; every track's covariance stays symmetric positive
        /// definite.
        #[test]
        fn jpda_updates_keep_covariances_positive_definite(
            frames in proptest::collection::vec(
                (50u64..200, proptest::collection::vec((0usize..4, -0.5f32..0.5, -0.5f32..0.5), 0..10)),
                1..60,
            )
        ) {
            let mut t = Tracker::<16, 16>::new(TrackerConfig::default());
            let mut now = 0u64;
            for (k, (dt_ms, hits)) in frames.iter().enumerate() {
                now += dt_ms * 1_000_000;
                let s = k as f32 * 0.1;
                let walkers = [(2.0 + s, 0.5), (2.0 - s, -0.5), (-3.0, 1.0 + s), (0.5 * s, 4.0)];
                let mut dets: heapless::Vec<Detection, 16> = heapless::Vec::new();
                for &(w, dx, dy) in hits {
                    let (x, y) = walkers[w];
                    dets.push(det(x + dx, y + dy)).expect("at most 10 per frame");
                }
                t.update(now, &dets);
                for tr in t.tracks() {
                    let sym = (tr.p - tr.p.transpose()).abs().max() <= 1e-4 * tr.p.abs().max().max(1.0);
                    proptest::prop_assert!(sym, "not symmetric: {}", tr.p);
                    proptest::prop_assert!(nalgebra::Cholesky::new(tr.p).is_some(), "not positive definite: {}", tr.p);
                }
            }
        }
    }

    #[test]
    fn capacity_overflow_is_counted() {
        let mut t = Tracker::<2, 4>::new(TrackerConfig::default());
        let s = t.update(0, &[det(0.0, 0.0), det(10.0, 0.0), det(20.0, 0.0)]);
        assert_eq!(s.started, 2);
        assert_eq!(s.dropped_for_capacity, 1);
    }
}
