//! Ground excavation volume from two elevation grids (thesis 5.1.2, 6.4, eq. 6-1):
//! `V = Σ cell area × (height before − height after)`, with cut (material removed) and fill
//! (material added) kept apart, the coverage (share of the compared area where both scans
//! saw the ground), and an uncertainty from the cells' variances and from the area neither
//! scan covered, because on sparse scans coverage dominates the error.
//!
//! Only cells whose change is significant (beyond 3 σ of their noise), with a margin of a few
//! cells around them, are summed: elsewhere the ground did not change measurably and summing
//! would only add noise (the level-of-detection idea of M3C2-style change detection).
//! Cells seen by one scan only are left out, or interpolated from the same scan's observed
//! neighbours when those surround the cell (inside the local hull); the policy is reported.

use crate::grid::{ElevationGrid, GridSpec};
use serde::Serialize;

/// What to do with a cell one scan did not see.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EmptyCells {
    /// Leave it out (counted in `cells_missing`, reflected in coverage and uncertainty).
    Leave,
    /// Interpolate its height from observed neighbours of the same scan within
    /// [`VolumeOptions::radius_cells`], when they lie on at least three sides.
    #[default]
    Interpolate,
}

/// Options of the volume computation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VolumeOptions {
    /// Empty-cell policy.
    pub empty: EmptyCells,
    /// Neighbourhood for interpolation, cells.
    pub radius_cells: usize,
    /// Change detection: only cells whose height change exceeds this many σ (from the cells'
    /// variances), dilated by `dilate_cells`, are summed; the rest changed by less than the
    /// noise and would only add it. `None`: sum every compared cell.
    pub change_sigma: Option<f32>,
    /// Dilation of the change mask, cells (keeps the shallow rim of a pit in).
    pub dilate_cells: usize,
}

impl Default for VolumeOptions {
    fn default() -> Self {
        Self {
            empty: EmptyCells::Interpolate,
            radius_cells: 3,
            change_sigma: Some(3.0),
            dilate_cells: 3,
        }
    }
}

/// The result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VolumeResult {
    /// Net excavated volume, m³: positive when material was removed (cut − fill).
    pub volume_m3: f64,
    /// Material removed, m³.
    pub cut_m3: f64,
    /// Material added, m³.
    pub fill_m3: f64,
    /// Share of the cells seen by either scan that both (after interpolation) have, 0..1.
    pub coverage: f64,
    /// One-σ uncertainty of `volume_m3`, m³: cell noise plus the uncovered area times the mean
    /// height change.
    pub uncertainty_m3: f64,
    /// Cells compared.
    pub cells_compared: usize,
    /// Of those, cells in the change mask (summed).
    pub cells_changed: usize,
    /// Of those, cells whose height was interpolated in one scan.
    pub cells_interpolated: usize,
    /// Cells seen by one scan only and left out.
    pub cells_missing: usize,
    /// The empty-cell policy used.
    pub empty_cells: EmptyCells,
}

/// Why no volume.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VolumeError {
    /// The grids differ.
    #[error("the two grids differ ({0:?} vs {1:?}); build both over the same GridSpec")]
    SpecMismatch(GridSpec, GridSpec),
    /// Nothing in common.
    #[error(
        "the two scans have no cell in common: nothing to compare (are they in the same frame?)"
    )]
    NoOverlap,
}

/// Height of cell `k` of `g`, or an interpolation from its observed neighbours.
fn height_or_interp(g: &ElevationGrid, k: usize, opts: &VolumeOptions) -> Option<(f32, bool)> {
    let c = &g.cells()[k];
    if c.observed() {
        return Some((c.mean_m, false));
    }
    if opts.empty != EmptyCells::Interpolate {
        return None;
    }
    let s = g.spec();
    let (col, row) = ((k % s.cols) as i64, (k / s.cols) as i64);
    let r = opts.radius_cells as i64;
    let (mut wsum, mut zsum) = (0.0f64, 0.0f64);
    let mut sides = [false; 4];
    for dr in -r..=r {
        for dc in -r..=r {
            if dr == 0 && dc == 0 {
                continue;
            }
            let (cc, rr) = (col + dc, row + dr);
            if cc < 0 || rr < 0 || cc >= s.cols as i64 || rr >= s.rows as i64 {
                continue;
            }
            let n = &g.cells()[(rr as usize) * s.cols + cc as usize];
            if !n.observed() {
                continue;
            }
            let d2 = (dr * dr + dc * dc) as f64;
            wsum += 1.0 / d2;
            zsum += f64::from(n.mean_m) / d2;
            if dc > 0 {
                sides[0] = true;
            }
            if dc < 0 {
                sides[1] = true;
            }
            if dr > 0 {
                sides[2] = true;
            }
            if dr < 0 {
                sides[3] = true;
            }
        }
    }
    (sides.iter().filter(|s| **s).count() >= 3 && wsum > 0.0).then(|| ((zsum / wsum) as f32, true))
}

/// Volume between `before` and `after` (same grid spec).
pub fn volume(
    before: &ElevationGrid,
    after: &ElevationGrid,
    opts: &VolumeOptions,
) -> Result<VolumeResult, VolumeError> {
    if before.spec() != after.spec() {
        return Err(VolumeError::SpecMismatch(*before.spec(), *after.spec()));
    }
    let spec = *before.spec();
    let area = spec.cell_area_m2();
    // typical variance of one height, for cells with a single point
    let mut vars: Vec<f32> = before
        .cells()
        .iter()
        .chain(after.cells())
        .filter(|c| c.count > 1)
        .map(|c| c.variance_m2())
        .collect();
    vars.sort_by(f32::total_cmp);
    let typical_var = f64::from(vars.get(vars.len() / 2).copied().unwrap_or(0.0));
    let var_of_mean = |c: &crate::grid::Cell| {
        if c.count > 1 {
            f64::from(c.variance_m2()) / f64::from(c.count)
        } else {
            typical_var
        }
    };
    // pass 1: height change and its σ per compared cell
    let n = before.cells().len();
    let mut dh = vec![f64::NAN; n];
    let mut var = vec![0.0f64; n];
    let (mut compared, mut interpolated, mut missing) = (0usize, 0usize, 0usize);
    for k in 0..n {
        let (b, a) = (&before.cells()[k], &after.cells()[k]);
        if !b.observed() && !a.observed() {
            continue;
        }
        let (Some((hb, ib)), Some((ha, ia))) = (
            height_or_interp(before, k, opts),
            height_or_interp(after, k, opts),
        ) else {
            missing += 1;
            continue;
        };
        compared += 1;
        if ib || ia {
            interpolated += 1;
        }
        dh[k] = f64::from(hb) - f64::from(ha);
        var[k] = var_of_mean(b) + var_of_mean(a);
    }
    if compared == 0 {
        return Err(VolumeError::NoOverlap);
    }
    // pass 2: the change mask (significant cells, dilated), or every compared cell
    let mut mask = vec![true; n];
    if let Some(k_sigma) = opts.change_sigma {
        let sig: Vec<bool> = (0..n)
            .map(|k| dh[k].is_finite() && dh[k].abs() > f64::from(k_sigma) * var[k].sqrt())
            .collect();
        let r = opts.dilate_cells as i64;
        for (k, m) in mask.iter_mut().enumerate() {
            let (c0, r0) = ((k % spec.cols) as i64, (k / spec.cols) as i64);
            *m = false;
            'find: for dr in -r..=r {
                for dc in -r..=r {
                    let (c, rr) = (c0 + dc, r0 + dr);
                    let inside =
                        c >= 0 && rr >= 0 && (c as usize) < spec.cols && (rr as usize) < spec.rows;
                    if inside && sig[rr as usize * spec.cols + c as usize] {
                        *m = true;
                        break 'find;
                    }
                }
            }
        }
    }
    let (mut cut, mut fill, mut var_sum, mut sum_abs, mut changed) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0usize);
    for k in 0..n {
        if !dh[k].is_finite() || !mask[k] {
            continue;
        }
        changed += 1;
        if dh[k] > 0.0 {
            cut += dh[k] * area;
        } else {
            fill -= dh[k] * area;
        }
        sum_abs += dh[k].abs();
        var_sum += area * area * var[k];
    }
    let mean_abs = if changed > 0 {
        sum_abs / changed as f64
    } else {
        0.0
    };
    let uncovered = missing as f64 * area * mean_abs;
    Ok(VolumeResult {
        volume_m3: cut - fill,
        cut_m3: cut,
        fill_m3: fill,
        coverage: compared as f64 / (compared + missing) as f64,
        uncertainty_m3: var_sum.sqrt() + uncovered,
        cells_compared: compared,
        cells_changed: changed,
        cells_interpolated: interpolated,
        cells_missing: missing,
        empty_cells: opts.empty,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> GridSpec {
        GridSpec::covering(0.0, 0.0, 2.0, 2.0, 0.05).expect("spec")
    }

    fn surface(
        spec: GridSpec,
        z: impl Fn(f32, f32) -> f32,
        skip: impl Fn(f32, f32) -> bool,
    ) -> ElevationGrid {
        let mut g = ElevationGrid::new(spec);
        let mut pts = Vec::new();
        for i in 0..80 {
            for j in 0..80 {
                let (x, y) = (0.0125 + 0.025 * i as f32, 0.0125 + 0.025 * j as f32);
                if !skip(x, y) {
                    pts.push([x, y, z(x, y)]);
                }
            }
        }
        g.insert(&pts);
        g
    }

    #[test]
    fn a_box_pit_has_its_volume_and_cut_and_fill_are_apart() {
        let s = grid();
        let before = surface(s, |_, _| 0.0, |_, _| false);
        // 0.5 x 0.5 x 0.2 m pit, and a 0.25 x 0.5 x 0.1 m heap
        let after = surface(
            s,
            |x, y| {
                if (0.5..1.0).contains(&x) && (0.5..1.0).contains(&y) {
                    -0.2
                } else if (1.5..1.75).contains(&x) && (0.5..1.0).contains(&y) {
                    0.1
                } else {
                    0.0
                }
            },
            |_, _| false,
        );
        let v = volume(&before, &after, &VolumeOptions::default()).expect("volume");
        assert!((v.cut_m3 - 0.05).abs() < 1e-6, "{v:?}");
        assert!((v.fill_m3 - 0.0125).abs() < 1e-6, "{v:?}");
        assert!((v.volume_m3 - 0.0375).abs() < 1e-6);
        assert_eq!(v.coverage, 1.0);
        assert_eq!(v.cells_missing, 0);
    }

    #[test]
    fn holes_are_interpolated_inside_and_reported_outside() {
        let s = grid();
        let before = surface(s, |_, _| 0.0, |_, _| false);
        // the after scan misses a 0.1 m hole in the middle of a 0.2 m deep pit
        let pit = |x: f32, y: f32| (0.5..1.5).contains(&x) && (0.5..1.5).contains(&y);
        let after = surface(
            s,
            |x, y| if pit(x, y) { -0.2 } else { 0.0 },
            |x, y| (0.95..1.05).contains(&x) && (0.95..1.05).contains(&y),
        );
        let v = volume(&before, &after, &VolumeOptions::default()).expect("volume");
        assert!((v.volume_m3 - 0.2).abs() < 1e-4, "{v:?}");
        assert!(v.cells_interpolated > 0 && v.cells_missing == 0);
        let leave = VolumeOptions {
            empty: EmptyCells::Leave,
            ..Default::default()
        };
        let v = volume(&before, &after, &leave).expect("volume");
        assert_eq!(v.cells_missing, 4);
        assert!(v.volume_m3 < 0.2 && v.coverage < 1.0);
        // the 4 uncovered cells times the mean change over the change mask (the pit and its
        // dilated margin: ≈ 0.12 m)
        assert!(v.uncertainty_m3 >= 4.0 * 0.0025 * 0.1, "{v:?}");
    }

    #[test]
    fn mismatched_or_disjoint_grids_are_errors() {
        let a = ElevationGrid::new(grid());
        let b = ElevationGrid::new(GridSpec::covering(0.0, 0.0, 1.0, 1.0, 0.05).expect("spec"));
        assert!(matches!(
            volume(&a, &b, &VolumeOptions::default()),
            Err(VolumeError::SpecMismatch(..))
        ));
        assert_eq!(
            volume(&a, &a, &VolumeOptions::default()),
            Err(VolumeError::NoOverlap)
        );
    }
}
