//! Geometry the registration methods share: finite points in double precision, normals from
//! nearest neighbours, poses, transformed clouds and pose errors.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};
use std::num::NonZero;

pub(crate) fn finite(c: &[[f32; 3]]) -> Vec<[f64; 3]> {
    c.iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
        .collect()
}

pub(crate) fn v3(p: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(p[0], p[1], p[2])
}

/// Unit normals of `pts` from their `k` nearest neighbours (smallest principal axis).
pub(crate) fn normals(
    pts: &[[f64; 3]],
    tree: &ImmutableKdTree<f64, 3>,
    k: usize,
) -> Vec<Vector3<f64>> {
    pts.iter().map(|p| normal_at(pts, tree, p, k)).collect()
}

/// The unit normal of the surface of `pts` at `p` from its `k` nearest neighbours (the
/// smallest principal axis of their scatter).
pub(crate) fn normal_at(
    pts: &[[f64; 3]],
    tree: &ImmutableKdTree<f64, 3>,
    p: &[f64; 3],
    k: usize,
) -> Vector3<f64> {
    let k = NonZero::new(k.max(3)).unwrap_or(NonZero::<usize>::MIN);
    let nn = tree.nearest_n::<SquaredEuclidean>(p, k);
    let at = |i: u64| pts.get(i as usize).map(v3).unwrap_or_else(Vector3::zeros);
    let mut mean = Vector3::zeros();
    for n in &nn {
        mean += at(n.item);
    }
    mean /= nn.len().max(1) as f64;
    let mut cov = Matrix3::zeros();
    for n in &nn {
        let d = at(n.item) - mean;
        cov += d * d.transpose();
    }
    smallest_axis(&cov)
}

/// The unit eigenvector of the smallest eigenvalue of a symmetric 3×3 matrix (+z when none).
pub(crate) fn smallest_axis(cov: &Matrix3<f64>) -> Vector3<f64> {
    let e = cov.symmetric_eigen();
    let (i, _) =
        e.eigenvalues.iter().enumerate().fold(
            (0, f64::MAX),
            |b, (i, v)| if *v < b.1 { (i, *v) } else { b },
        );
    let n = e.eigenvectors.column(i).into_owned();
    if n.norm() > 0.0 {
        n.normalize()
    } else {
        Vector3::z()
    }
}

/// Finite points in double precision.
pub(crate) type Cloud = Vec<[f64; 3]>;

/// The transform of `x, y, z, roll, pitch, yaw` (m, rad; R = Rz(yaw)·Ry(pitch)·Rx(roll)).
pub fn pose(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Matrix4<f64> {
    let r = Rotation3::from_euler_angles(roll, pitch, yaw).into_inner();
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m[(0, 3)] = x;
    m[(1, 3)] = y;
    m[(2, 3)] = z;
    m
}

/// At most `max` points of `pts`, an even stride through them (all when fewer).
pub fn subsampled(pts: &[[f32; 3]], max: usize) -> Vec<[f32; 3]> {
    let stride = pts.len().div_ceil(max.max(1)).max(1);
    pts.iter().step_by(stride).copied().collect()
}

/// Applies a 4×4 transform to points.
pub fn transformed(pts: &[[f32; 3]], t: &Matrix4<f64>) -> Vec<[f32; 3]> {
    pts.iter()
        .map(|p| {
            let q =
                t * nalgebra::Vector4::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]), 1.0);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect()
}

/// Translation (m) and rotation (rad) between two transforms.
pub fn pose_error(a: &[[f64; 4]; 4], b: &Matrix4<f64>) -> (f64, f64) {
    let ma = Matrix4::from_fn(|i, j| a[i][j]);
    let d = ma.try_inverse().unwrap_or_else(Matrix4::identity) * b;
    let t = Vector3::new(d[(0, 3)], d[(1, 3)], d[(2, 3)]).norm();
    let r = rotation_angle(&d.fixed_view::<3, 3>(0, 0).into_owned());
    (t, r)
}

/// Angle of a rotation matrix, rad (acos of the clamped trace: no NaN from rounding).
pub(crate) fn rotation_angle(r: &Matrix3<f64>) -> f64 {
    ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0).acos()
}
