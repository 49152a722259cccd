//! Inversion-safe rotation of a deformation gradient (METHOD section 1).
//!
//! `R = U C V^T` from the SVD `F = U S V^T`, with `C = diag(1, 1, det(U V^T))`: the rotation
//! nearest to `F` in SO(3) (it maximises `tr(R^T F)`). It is a proper rotation (det +1) for
//! inverted, flat and exactly singular `F` too.
//!
//! `V` and `S^2` come from a cyclic Jacobi eigen-decomposition of `F^T F`, warm-started from the
//! previous step's `V`, so that a step usually needs one sweep. `U` is not taken from
//! `F V S^-1` (which breaks when a singular value vanishes): its first two columns come from
//! `F v1` and `F v2` by Gram-Schmidt, with a fallback when they vanish, and the third is their
//! cross product, so `R = u1 v1^T + u2 v2^T + (u1 x u2)(v1 x v2)^T` is exactly a rotation.

use nalgebra::{Matrix3, Vector3};

/// Largest number of Jacobi sweeps (cold starts converge in 4-6 in f64).
const MAX_SWEEPS: usize = 16;

/// Sweeps stop when `sum of off-diagonal^2 <= OFF_TOL2 * sum of diagonal^2` of `V^T F^T F V`:
/// off-diagonal entries below 1e-13 of the diagonal, which leaves `R` accurate to about 1e-13
/// (Jacobi converges quadratically, so the last sweep usually lands far below).
const OFF_TOL2: f64 = 1e-26;

/// Most Newton iterations of [`rotation_warm`] before it falls back to the SVD.
pub(crate) const MAX_NEWTON: u32 = 6;

/// [`rotation_warm`] stops once a Newton step's squared length `|w|^2` is at most this: the
/// error left after that step is of order `|w|^2`.
pub(crate) const NEWTON_STOP: f64 = 1e-13;

/// Rotation of `f`; `frame` is the warm-start eigenbasis of `F^T F` (any rotation, e.g. the
/// identity, for a cold start) and is updated in place. Returns the rotation and the sweeps used.
pub fn rotation(f: &Matrix3<f64>, frame: &mut Matrix3<f64>) -> (Matrix3<f64>, u32) {
    // Re-orthonormalise the warm start so rounding cannot accumulate over many steps.
    let mut v = orthonormalize(frame);
    // B = V^T (F^T F) V, symmetric; stored as its 6 unique entries.
    let fv = f * v;
    let mut b = [[0.0f64; 3]; 3];
    for i in 0..3 {
        for j in i..3 {
            let d = fv.column(i).dot(&fv.column(j));
            b[i][j] = d;
            b[j][i] = d;
        }
    }
    let mut sweeps = 0;
    for _ in 0..MAX_SWEEPS {
        let off = b[0][1] * b[0][1] + b[0][2] * b[0][2] + b[1][2] * b[1][2];
        let diag = b[0][0] * b[0][0] + b[1][1] * b[1][1] + b[2][2] * b[2][2];
        if off <= OFF_TOL2 * diag || off == 0.0 {
            break;
        }
        sweeps += 1;
        jacobi_rotate::<0, 1, 2>(&mut b, &mut v);
        jacobi_rotate::<0, 2, 1>(&mut b, &mut v);
        jacobi_rotate::<1, 2, 0>(&mut b, &mut v);
    }
    *frame = v;
    // Eigenvalues of F^T F are the squared singular values: order them.
    let lam = [b[0][0], b[1][1], b[2][2]];
    // Indices of the largest and the middle eigenvalue.
    let i1 = if lam[0] >= lam[1] && lam[0] >= lam[2] {
        0
    } else if lam[1] >= lam[2] {
        1
    } else {
        2
    };
    let (j, k) = ((i1 + 1) % 3, (i1 + 2) % 3);
    let i2 = if lam[j] >= lam[k] { j } else { k };
    let v1: Vector3<f64> = v.column(i1).into();
    let v2: Vector3<f64> = v.column(i2).into();
    let f1 = f * v1;
    let n1 = f1.norm();
    let scale = f.norm();
    if !(n1 > 1e-150 * (1.0 + scale)) || !n1.is_finite() {
        // F is zero (or not finite): no direction is preferred; R = I keeps the element finite.
        return (Matrix3::identity(), sweeps);
    }
    let u1 = f1 / n1;
    let f2 = f * v2;
    let mut w = f2 - u1 * u1.dot(&f2);
    if w.norm() <= 1e-12 * n1 {
        // Rank one: take the direction of v2 orthogonal to u1, or any orthogonal direction.
        w = v2 - u1 * u1.dot(&v2);
        if w.norm() <= 1e-6 {
            w = any_orthogonal(&u1);
        }
    }
    let u2 = w.normalize();
    let u3 = u1.cross(&u2);
    let v3 = v1.cross(&v2);
    (u1 * v1.transpose() + u2 * v2.transpose() + u3 * v3.transpose(), sweeps)
}

/// Unit quaternion `(w, x, y, z)` of a rotation warm start; `[1, 0, 0, 0]` is the identity.
pub type Quaternion = [f64; 4];

/// The same rotation as [`rotation`], warm-started from the previous step's rotation (stored as
/// a unit quaternion, updated in place) by Newton's method on `max tr(R^T F)` over SO(3).
///
/// With `M = R_k^T F`, the gradient of `tr((R_k exp[w]x)^T F)` at `w = 0` is the axial vector
/// `a` of `M - M^T` and the Hessian is `-(tr(M) I - sym(M))`, so the step is
/// `w = (tr(M) I - sym(M))^-1 a`, applied as a Cayley rotation (quaternion `(1, w/2)`). The
/// Hessian is positive definite at the SVD rotation whenever the two smallest singular values
/// (the smallest signed, for inverted elements) do not sum to zero, so near the answer Newton
/// converges quadratically: one to three iterations per step. When the Hessian is not safely
/// positive definite (a collinear or zero `F`, or a warm start far from the answer) or Newton
/// has not converged after a few iterations, this falls back to the Jacobi SVD, cold-started.
/// Returns the rotation and the iterations used (`u32::MAX` marks a fallback).
pub fn rotation_warm(f: &Matrix3<f64>, q: &mut Quaternion) -> (Matrix3<f64>, u32) {
    match newton(f, q, MAX_NEWTON) {
        (r, NewtonEnd::Converged(it)) => (r, it),
        _ => {
            let (r, cold) = rotation_cold(f);
            *q = cold;
            (r, u32::MAX)
        }
    }
}

/// How the Newton iterations of [`rotation_warm`] ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum NewtonEnd {
    /// Converged after this many iterations.
    Converged(u32),
    /// The Hessian was not safely positive definite.
    NotDefinite,
    /// A step was longer than 1 rad, or not finite.
    TooLong,
    /// Not converged after the most iterations allowed ([`MAX_NEWTON`]).
    Exhausted,
}

/// The Newton iterations of [`rotation_warm`] from `q` (updated in place, and to be replaced by
/// the caller unless they converged), at most `max_newton` of them; the rotation of the last
/// `q`. (Newton from a step of at most 1 rad converges within five iterations on a million
/// random cases, so only a lower cap, in tests, reaches [`NewtonEnd::Exhausted`].)
pub(crate) fn newton(f: &Matrix3<f64>, q: &mut Quaternion, max_newton: u32) -> (Matrix3<f64>, NewtonEnd) {
    let mut r = quat_to_matrix(q);
    let scale = f.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    for it in 1..=max_newton {
        let m = r.transpose() * f;
        let a = Vector3::new(m[(2, 1)] - m[(1, 2)], m[(0, 2)] - m[(2, 0)], m[(1, 0)] - m[(0, 1)]);
        let tr = m.trace();
        // H = tr(M) I - sym(M), symmetric.
        let h00 = tr - m[(0, 0)];
        let h11 = tr - m[(1, 1)];
        let h22 = tr - m[(2, 2)];
        let h01 = -0.5 * (m[(0, 1)] + m[(1, 0)]);
        let h02 = -0.5 * (m[(0, 2)] + m[(2, 0)]);
        let h12 = -0.5 * (m[(1, 2)] + m[(2, 1)]);
        // Adjugate and determinant; positive leading minors mean H is positive definite.
        let c00 = h11 * h22 - h12 * h12;
        let c01 = h02 * h12 - h01 * h22;
        let c02 = h01 * h12 - h02 * h11;
        let c11 = h00 * h22 - h02 * h02;
        let c12 = h01 * h02 - h00 * h12;
        let c22 = h00 * h11 - h01 * h01;
        let det = h00 * c00 + h01 * c01 + h02 * c02;
        let floor = 1e-6 * scale;
        if !(h00 > floor && c22 > floor * floor && det > floor * floor * floor) {
            return (r, NewtonEnd::NotDefinite);
        }
        let inv = 1.0 / det;
        let w = Vector3::new(
            (c00 * a.x + c01 * a.y + c02 * a.z) * inv,
            (c01 * a.x + c11 * a.y + c12 * a.z) * inv,
            (c02 * a.x + c12 * a.y + c22 * a.z) * inv,
        );
        let w2 = w.norm_squared();
        if !w2.is_finite() || w2 > 1.0 {
            return (r, NewtonEnd::TooLong); // far from the answer: leave it to the SVD
        }
        // q <- q (1, w/2), normalised.
        let (hx, hy, hz) = (0.5 * w.x, 0.5 * w.y, 0.5 * w.z);
        let [qw, qx, qy, qz] = *q;
        let mut n = [
            qw - qx * hx - qy * hy - qz * hz,
            qx + qw * hx + qy * hz - qz * hy,
            qy + qw * hy + qz * hx - qx * hz,
            qz + qw * hz + qx * hy - qy * hx,
        ];
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2] + n[3] * n[3]).sqrt();
        for c in &mut n {
            *c /= len;
        }
        *q = n;
        r = quat_to_matrix(q);
        // The error left after this step is of order |w|^2.
        if w2 <= NEWTON_STOP {
            return (r, NewtonEnd::Converged(it));
        }
    }
    (r, NewtonEnd::Exhausted)
}

/// The fallback of [`rotation_warm`]: the Jacobi SVD's rotation from a cold start, and its
/// quaternion.
pub(crate) fn rotation_cold(f: &Matrix3<f64>) -> (Matrix3<f64>, Quaternion) {
    let mut frame = Matrix3::identity();
    let (r, _) = rotation(f, &mut frame);
    (r, matrix_to_quat(&r))
}

/// Rotation matrix of a unit quaternion.
#[inline]
pub fn quat_to_matrix(q: &Quaternion) -> Matrix3<f64> {
    let [w, x, y, z] = *q;
    Matrix3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

/// Unit quaternion of a rotation matrix (Shepperd's method).
pub fn matrix_to_quat(r: &Matrix3<f64>) -> Quaternion {
    let q = nalgebra::UnitQuaternion::from_matrix(r);
    [q.w, q.i, q.j, q.k]
}

/// One Jacobi rotation zeroing `b[p][q]` (Numerical Recipes' formulation), accumulated into `v`;
/// `R` is the third index.
#[inline(always)]
fn jacobi_rotate<const P: usize, const Q: usize, const R: usize>(b: &mut [[f64; 3]; 3], v: &mut Matrix3<f64>) {
    let (p, q, r) = (P, Q, R);
    let bpq = b[p][q];
    if bpq == 0.0 || bpq.abs() <= 1e-18 * (b[p][p].abs() + b[q][q].abs()) {
        b[p][q] = 0.0;
        b[q][p] = 0.0;
        return;
    }
    let theta = (b[q][q] - b[p][p]) / (2.0 * bpq);
    let t =
        if theta.abs() > 1e150 { 0.5 / theta } else { theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt()) };
    let c = 1.0 / (t * t + 1.0).sqrt();
    let s = t * c;
    let (brp, brq) = (b[r][p], b[r][q]);
    b[p][p] -= t * bpq;
    b[q][q] += t * bpq;
    b[p][q] = 0.0;
    b[q][p] = 0.0;
    b[r][p] = c * brp - s * brq;
    b[p][r] = b[r][p];
    b[r][q] = s * brp + c * brq;
    b[q][r] = b[r][q];
    for k in 0..3 {
        let (vp, vq) = (v[(k, p)], v[(k, q)]);
        v[(k, p)] = c * vp - s * vq;
        v[(k, q)] = s * vp + c * vq;
    }
}

/// Gram-Schmidt on the first two columns, the third their cross product (a rotation).
fn orthonormalize(m: &Matrix3<f64>) -> Matrix3<f64> {
    let a: Vector3<f64> = m.column(0).into();
    let b: Vector3<f64> = m.column(1).into();
    let na = a.norm();
    if !(na > 1e-6) || !na.is_finite() {
        return Matrix3::identity();
    }
    let a = a / na;
    let mut b = b - a * a.dot(&b);
    if !(b.norm() > 1e-6) {
        b = any_orthogonal(&a);
    }
    let b = b.normalize();
    Matrix3::from_columns(&[a, b, a.cross(&b)])
}

/// A unit vector orthogonal to the unit vector `a`.
fn any_orthogonal(a: &Vector3<f64>) -> Vector3<f64> {
    let axis = if a.x.abs() <= a.y.abs() && a.x.abs() <= a.z.abs() {
        Vector3::x()
    } else if a.y.abs() <= a.z.abs() {
        Vector3::y()
    } else {
        Vector3::z()
    };
    a.cross(&axis).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::SplitMix64;
    use nalgebra::{Rotation3, Unit};

    fn random_rotation(rng: &mut SplitMix64) -> Matrix3<f64> {
        let axis = Vector3::new(rng.next_f64() - 0.5, rng.next_f64() - 0.5, rng.next_f64() - 0.5);
        let angle = 6.0 * rng.next_f64() - 3.0;
        *Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle).matrix()
    }

    /// The reference: nalgebra's SVD with the sign of the smallest singular value flipped.
    fn reference(f: &Matrix3<f64>) -> Matrix3<f64> {
        let svd = f.svd(true, true);
        let (mut u, v_t, s) = (svd.u.expect("u"), svd.v_t.expect("v"), svd.singular_values);
        let v = v_t.transpose();
        let k = s.imin();
        if (u * v.transpose()).determinant() < 0.0 {
            u.column_mut(k).neg_mut();
        }
        u * v.transpose()
    }

    fn check_rotation(r: &Matrix3<f64>) {
        assert!(r.iter().all(|x| x.is_finite()), "{r}");
        assert!((r.determinant() - 1.0).abs() < 1e-12, "det {}", r.determinant());
        assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
    }

    #[test]
    fn matches_svd_reference_on_random_stretched_and_inverted() {
        let mut rng = SplitMix64(7);
        for case in 0..2000 {
            let q = random_rotation(&mut rng);
            let w = random_rotation(&mut rng);
            let mut s =
                Vector3::new(0.2 + 2.0 * rng.next_f64(), 0.2 + 2.0 * rng.next_f64(), 0.2 + 2.0 * rng.next_f64());
            if case % 3 == 0 {
                s.z = -s.z; // inverted
            }
            let f = q * Matrix3::from_diagonal(&s) * w.transpose();
            let mut frame = if case % 2 == 0 { Matrix3::identity() } else { w };
            let (r, _) = rotation(&f, &mut frame);
            check_rotation(&r);
            let r_ref = reference(&f);
            assert!((r - r_ref).norm() < 1e-9, "case {case}: {r} vs {r_ref}, s {s}");
        }
    }

    #[test]
    fn flat_collinear_zero_and_pure_rotation() {
        let mut rng = SplitMix64(11);
        for _ in 0..200 {
            let q = random_rotation(&mut rng);
            let w = random_rotation(&mut rng);
            for s in [
                Vector3::new(1.3, 0.7, 0.0),
                Vector3::new(1.0, 0.0, 0.0),
                Vector3::zeros(),
                Vector3::new(1.0, 1.0, 1.0),
            ] {
                let f = q * Matrix3::from_diagonal(&s) * w.transpose();
                let mut frame = Matrix3::identity();
                let (r, _) = rotation(&f, &mut frame);
                check_rotation(&r);
                if s.z == 0.0 && s.y != 0.0 {
                    // Flat: R must still map the two stretched directions correctly.
                    assert!((r - reference(&f)).norm() < 1e-8);
                }
                if s == Vector3::new(1.0, 1.0, 1.0) {
                    assert!((r - q * w.transpose()).norm() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn newton_warm_start_matches_svd_including_inverted_and_flat() {
        let mut rng = SplitMix64(21);
        let mut fallbacks = 0;
        for case in 0..2000 {
            let qr = random_rotation(&mut rng);
            let w = random_rotation(&mut rng);
            let mut s =
                Vector3::new(0.2 + 2.0 * rng.next_f64(), 0.2 + 2.0 * rng.next_f64(), 0.2 + 2.0 * rng.next_f64());
            match case % 4 {
                0 => s.z *= -0.3, // inverted
                1 => s.z = 0.0,   // flat
                _ => {}
            }
            let f = qr * Matrix3::from_diagonal(&s) * w.transpose();
            let r_ref = reference(&f);
            // Warm start near the answer (as after a step) or the identity (cold).
            let start = if case % 2 == 0 {
                r_ref * *Rotation3::from_euler_angles(0.01, -0.02, 0.005).matrix()
            } else {
                Matrix3::identity()
            };
            let mut q = matrix_to_quat(&start);
            let (r, it) = rotation_warm(&f, &mut q);
            fallbacks += usize::from(it == u32::MAX);
            check_rotation(&r);
            let s_sorted = {
                let mut v = [s.x.abs(), s.y.abs(), s.z.abs()];
                v.sort_by(f64::total_cmp);
                v
            };
            if s_sorted[1] - s_sorted[0] > 1e-3 {
                assert!((r - r_ref).norm() < 1e-9, "case {case}: it {it}, {r} vs {r_ref}, s {s}");
            }
            assert!((quat_to_matrix(&q) - r).norm() < 1e-12);
        }
        println!("{fallbacks} of 2000 fell back to the SVD");
        // Collinear and zero F fall back and stay finite.
        for s in [Vector3::new(1.0, 0.0, 0.0), Vector3::zeros()] {
            let mut q = [1.0, 0.0, 0.0, 0.0];
            let (r, it) = rotation_warm(&Matrix3::from_diagonal(&s), &mut q);
            check_rotation(&r);
            assert_eq!(it, u32::MAX);
        }
    }

    #[test]
    fn warm_start_converges_in_one_or_two_sweeps() {
        let mut rng = SplitMix64(3);
        let q = random_rotation(&mut rng);
        let w = random_rotation(&mut rng);
        let f0 = q * Matrix3::from_diagonal(&Vector3::new(1.2, 0.9, 0.8)) * w.transpose();
        let mut frame = Matrix3::identity();
        let _ = rotation(&f0, &mut frame);
        let f1 = f0 + Matrix3::from_fn(|i, j| 1e-3 * ((i + 2 * j) as f64).sin());
        let (r, sweeps) = rotation(&f1, &mut frame);
        assert!(sweeps <= 2, "{sweeps} sweeps");
        assert!((r - reference(&f1)).norm() < 1e-10);
    }
}
