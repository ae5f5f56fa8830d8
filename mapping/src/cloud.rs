//! Point-cloud basics of the thesis' preprocessing (fig. 1.3, appendix A, eq. 5-1): the 3D
//! affine matrices of appendix A.1 in the thesis' row-vector form, the camera-tilt removal of
//! eq. 5-1, voxel down-sampling and statistical outlier removal.
//!
//! Appendix A writes points as row vectors, p′ = p · M with the translation in the last row;
//! this module builds those matrices as printed and [`to_column`] turns one into the usual
//! column form (p′ = Mᵀ p) that [`crate::registration::transformed`] applies.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Matrix4;
use rustc_hash::FxHashMap;
use std::num::NonZero;

/// Appendix A.1, translation (row form: translation in the last row).
pub fn translation(tx: f64, ty: f64, tz: f64) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m[(3, 0)] = tx;
    m[(3, 1)] = ty;
    m[(3, 2)] = tz;
    m
}

/// Appendix A.1, scale.
pub fn scale(sx: f64, sy: f64, sz: f64) -> Matrix4<f64> {
    Matrix4::from_diagonal(&nalgebra::Vector4::new(sx, sy, sz, 1.0))
}

/// Appendix A.1, x,y shear: x′ = x + a z, y′ = y + b z.
pub fn shear_xy(a: f64, b: f64) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m[(2, 0)] = a;
    m[(2, 1)] = b;
    m
}

/// Appendix A.1, rotation about x by `a` rad (row form: p′ = p · Rx).
pub fn rot_x(a: f64) -> Matrix4<f64> {
    let (s, c) = a.sin_cos();
    let mut m = Matrix4::identity();
    m[(1, 1)] = c;
    m[(1, 2)] = s;
    m[(2, 1)] = -s;
    m[(2, 2)] = c;
    m
}

/// Appendix A.1, rotation about y.
pub fn rot_y(a: f64) -> Matrix4<f64> {
    let (s, c) = a.sin_cos();
    let mut m = Matrix4::identity();
    m[(0, 0)] = c;
    m[(0, 2)] = -s;
    m[(2, 0)] = s;
    m[(2, 2)] = c;
    m
}

/// Appendix A.1, rotation about z.
pub fn rot_z(a: f64) -> Matrix4<f64> {
    let (s, c) = a.sin_cos();
    let mut m = Matrix4::identity();
    m[(0, 0)] = c;
    m[(0, 1)] = s;
    m[(1, 0)] = -s;
    m[(1, 1)] = c;
    m
}

/// Eq. 5-1, the camera-tilt removal T = Rx(a_x) · Ry(a_y) · Rz(a_z) in row form. The thesis
/// prints one angle `a` in all three factors; a tilted camera has its own angle per axis, so
/// each is a parameter here (pass the same value thrice for the printed form).
pub fn tilt_removal(ax: f64, ay: f64, az: f64) -> Matrix4<f64> {
    rot_x(ax) * rot_y(ay) * rot_z(az)
}

/// The column form (p′ = M p) of a row-form matrix (p′ = p M): its transpose.
pub fn to_column(row_form: &Matrix4<f64>) -> Matrix4<f64> {
    row_form.transpose()
}

/// Voxel down-sampling: the centroid of the points in each `leaf_m` cube, in a deterministic
/// order (by cube). Non-finite points are dropped and counted in the second value.
pub fn voxel_downsample(pts: &[[f32; 3]], leaf_m: f32) -> (Vec<[f32; 3]>, usize) {
    let leaf = f64::from(leaf_m.max(1e-6));
    let mut acc: FxHashMap<[i64; 3], (u32, [f64; 3])> = FxHashMap::default();
    let mut dropped = 0;
    for p in pts {
        if !p.iter().all(|v| v.is_finite()) {
            dropped += 1;
            continue;
        }
        let k = p.map(|v| (f64::from(v) / leaf).floor() as i64);
        let e = acc.entry(k).or_insert((0, [0.0; 3]));
        e.0 += 1;
        for (s, v) in e.1.iter_mut().zip(p) {
            *s += f64::from(*v);
        }
    }
    let mut v: Vec<_> = acc.into_iter().collect();
    v.sort_by_key(|(k, _)| *k);
    (
        v.into_iter()
            .map(|(_, (n, s))| s.map(|x| (x / f64::from(n)) as f32))
            .collect(),
        dropped,
    )
}

/// Statistical outlier removal (as PCL's StatisticalOutlierRemoval): a point whose mean
/// distance to its `k` nearest neighbours is more than `std_ratio` standard deviations above
/// the mean of that figure over the cloud is an outlier. Returns the kept points and the
/// number removed (non-finite points count as removed).
pub fn remove_outliers(pts: &[[f32; 3]], k: usize, std_ratio: f32) -> (Vec<[f32; 3]>, usize) {
    let finite: Vec<[f32; 3]> = pts
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .copied()
        .collect();
    let nonfinite = pts.len() - finite.len();
    if finite.len() <= k.max(1) {
        return (finite, nonfinite);
    }
    let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&finite);
    // k + 1: the point itself comes back first
    let kk = NonZero::new(k.max(1) + 1).unwrap_or(NonZero::<usize>::MIN);
    let mean_d: Vec<f64> = finite
        .iter()
        .map(|p| {
            let nn = tree.nearest_n::<SquaredEuclidean>(p, kk);
            let s: f64 = nn
                .iter()
                .skip(1)
                .map(|n| f64::from(n.distance).sqrt())
                .sum();
            s / (nn.len().saturating_sub(1)).max(1) as f64
        })
        .collect();
    let n = mean_d.len() as f64;
    let mu = mean_d.iter().sum::<f64>() / n;
    let sd = (mean_d.iter().map(|d| (d - mu).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    let limit = mu + f64::from(std_ratio) * sd;
    let kept: Vec<[f32; 3]> = finite
        .iter()
        .zip(&mean_d)
        .filter(|(_, d)| **d <= limit)
        .map(|(p, _)| *p)
        .collect();
    let removed = pts.len() - kept.len();
    (kept, removed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{RowVector4, Vector4};

    #[test]
    fn appendix_a_matrices_act_on_row_vectors_as_printed() {
        let p = RowVector4::new(1.0, 2.0, 3.0, 1.0);
        let q = p * translation(0.5, -1.0, 2.0);
        assert_eq!(q, RowVector4::new(1.5, 1.0, 5.0, 1.0));
        let q = p * shear_xy(0.1, 0.2);
        assert!((q[0] - 1.3).abs() < 1e-12 && (q[1] - 2.6).abs() < 1e-12 && q[2] == 3.0);
        // row-form Rz(a) turns +x by −a (the printed sign: sin in the first row)
        let a = 0.3f64;
        let q = RowVector4::new(1.0, 0.0, 0.0, 1.0) * rot_z(a);
        assert!((q[0] - a.cos()).abs() < 1e-12 && (q[1] - a.sin()).abs() < 1e-12);
        // the column form does the same to column vectors
        let m = tilt_removal(0.1, -0.2, 0.3) * translation(1.0, 2.0, 3.0);
        let r = p * m;
        let c = to_column(&m) * Vector4::new(1.0, 2.0, 3.0, 1.0);
        for i in 0..4 {
            assert!((r[i] - c[i]).abs() < 1e-12);
        }
        // a rotation stays a rotation
        let t = tilt_removal(0.2, 0.2, 0.2);
        let r3 = t.fixed_view::<3, 3>(0, 0);
        assert!((r3 * r3.transpose() - nalgebra::Matrix3::identity()).norm() < 1e-12);
        assert!((r3.determinant() - 1.0).abs() < 1e-12);
        assert_eq!(
            scale(2.0, 3.0, 4.0) * Vector4::new(1.0, 1.0, 1.0, 1.0),
            Vector4::new(2.0, 3.0, 4.0, 1.0)
        );
    }

    #[test]
    fn voxels_average_and_outliers_go() {
        let pts = [
            [0.01, 0.01, 0.0],
            [0.03, 0.03, 0.0],
            [0.5, 0.5, 0.5],
            [f32::NAN, 0.0, 0.0],
        ];
        let (v, dropped) = voxel_downsample(&pts, 0.1);
        assert_eq!(dropped, 1);
        assert_eq!(v.len(), 2);
        assert!((v[0][0] - 0.02).abs() < 1e-6);
        // a plane of 400 points and two far strays
        let mut p: Vec<[f32; 3]> = (0..400)
            .map(|i| [(i % 20) as f32 * 0.05, (i / 20) as f32 * 0.05, 0.0])
            .collect();
        p.push([0.5, 0.5, 3.0]);
        p.push([5.0, 0.5, 0.0]);
        let (kept, removed) = remove_outliers(&p, 8, 1.0);
        assert_eq!(removed, 2, "{}", kept.len());
        assert!(kept.iter().all(|q| q[2] == 0.0 && q[0] <= 1.0));
    }
}
