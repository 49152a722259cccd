//! Per-element kernels for the corotational linear tetrahedron (METHOD sections 1 and 10).
//!
//! Pure functions of one element's data; the global sparse layer knows nothing of them.
//! Notation: rest edge matrix `Dm = [X1-X0, X2-X0, X3-X0]`, shape-function gradients `g_1..g_3`
//! (the rows of `Dm^-1`) and `g_0 = -(g_1 + g_2 + g_3)`, so that `F = sum_a x_a g_a^T`.

pub mod lanes;
pub mod record;
pub mod rotation;

use nalgebra::{Matrix3, SMatrix, Vector3};

pub use lanes::{ElementInputs, element_records};
pub use record::{
    ElementFlags, ElementState, StiffnessCoef, element_record, node_force, rotated_block, rotated_block_rows,
    rotated_stress,
};
pub use rotation::{Quaternion, rotation, rotation_warm};

/// The node pairs `(a, b)`, `a <= b`, of one element's upper-triangular 3x3 blocks, in the order
/// used by [`pair_index`] and by the precomputed `g_a . g_b` table.
pub const PAIRS: [(usize, usize); 10] =
    [(0, 0), (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3)];

/// [`pair_index`] of the nodes `(a, b)` at `4 a + b` (a slot's low four bits).
pub const PAIR_OF_SLOT: [u8; 16] = {
    let mut t = [0u8; 16];
    let mut k = 0;
    while k < 16 {
        t[k] = pair_index(k / 4, k % 4) as u8;
        k += 1;
    }
    t
};

/// Index of the pair `(a, b)` (either order) in [`PAIRS`].
pub const fn pair_index(a: usize, b: usize) -> usize {
    let (a, b) = if a <= b { (a, b) } else { (b, a) };
    // Row a of the upper triangle starts at a*4 - a(a-1)/2.
    a * 4 - (a * (a.saturating_sub(1))) / 2 + (b - a)
}

/// Rest data of one tetrahedron: shape-function gradients and rest volume.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RestElement {
    /// `g_0..g_3`, metres^-1.
    pub grads: [[f64; 3]; 4],
    /// Rest volume `V = |det Dm| / 6`, m^3.
    pub volume: f64,
}

/// Precomputes `Dm^-1` (as gradients) and the rest volume; `None` for a degenerate element.
pub fn rest_element(x: [[f64; 3]; 4]) -> Option<RestElement> {
    let col = |k: usize| Vector3::new(x[k][0] - x[0][0], x[k][1] - x[0][1], x[k][2] - x[0][2]);
    let dm = Matrix3::from_columns(&[col(1), col(2), col(3)]);
    let det = dm.determinant();
    let inv = dm.try_inverse()?;
    if !det.is_finite() || det == 0.0 {
        return None;
    }
    let row = |k: usize| [inv[(k, 0)], inv[(k, 1)], inv[(k, 2)]];
    let (g1, g2, g3) = (row(0), row(1), row(2));
    let g0 = [-(g1[0] + g2[0] + g3[0]), -(g1[1] + g2[1] + g3[1]), -(g1[2] + g2[2] + g3[2])];
    Some(RestElement { grads: [g0, g1, g2, g3], volume: det.abs() / 6.0 })
}

/// Deformation gradient `F = sum_a x_a g_a^T`.
#[inline]
pub fn deformation_gradient(x: &[[f64; 3]; 4], grads: &[[f64; 3]; 4]) -> Matrix3<f64> {
    let mut f = Matrix3::zeros();
    for a in 0..4 {
        for i in 0..3 {
            for j in 0..3 {
                f[(i, j)] += x[a][i] * grads[a][j];
            }
        }
    }
    f
}

/// Corotated small-strain stress `sigma = lambda tr(eps) I + 2 mu eps` with
/// `eps = (Fr + Fr^T)/2 - I`, `Fr = R^T F` (in the element's rotated frame).
#[inline]
pub fn corotated_stress(f: &Matrix3<f64>, r: &Matrix3<f64>, lambda: f64, mu: f64) -> Matrix3<f64> {
    let fr = r.transpose() * f;
    let eps = (fr + fr.transpose()) * 0.5 - Matrix3::identity();
    Matrix3::identity() * (lambda * eps.trace()) + eps * (2.0 * mu)
}

/// Elastic force on the element's nodes: `f_a = -V R sigma g_a`, equal to
/// `-Re K0_e (Re^T x_e - x0_e)` and to minus the gradient of [`corotated_energy`].
pub fn elastic_forces(x: &[[f64; 3]; 4], rest: &RestElement, r: &Matrix3<f64>, lambda: f64, mu: f64) -> [[f64; 3]; 4] {
    let f = deformation_gradient(x, &rest.grads);
    let p = r * corotated_stress(&f, r, lambda, mu) * rest.volume;
    rest.grads.map(|g| {
        let v = -(p * Vector3::from(g));
        [v.x, v.y, v.z]
    })
}

/// Corotational energy `V (mu eps:eps + lambda/2 tr(eps)^2)` with `eps = sym(R^T F) - I`.
pub fn corotated_energy(f: &Matrix3<f64>, r: &Matrix3<f64>, volume: f64, lambda: f64, mu: f64) -> f64 {
    let fr = r.transpose() * f;
    let eps = (fr + fr.transpose()) * 0.5 - Matrix3::identity();
    volume * (mu * eps.norm_squared() + 0.5 * lambda * eps.trace() * eps.trace())
}

/// One 3x3 block of the rotated element stiffness (METHOD 10):
/// `K_ab = V (lambda h_a h_b^T + mu (g_a . g_b) I + mu h_b h_a^T)`, `h_a = R g_a`.
/// `vl = V lambda`, `vm = V mu`, `gab = V mu (g_a . g_b)`.
#[inline]
pub fn stiffness_block(ha: &[f64; 3], hb: &[f64; 3], vl: f64, vm: f64, gab: f64) -> [f64; 9] {
    let mut k = [0.0; 9];
    for i in 0..3 {
        for j in 0..3 {
            k[3 * i + j] = vl * ha[i] * hb[j] + vm * hb[i] * ha[j];
        }
        k[4 * i] += gab;
    }
    k
}

/// The 12x12 rest stiffness `K0_e = V B^T D B` built the textbook way (Voigt strain with
/// engineering shears, isotropic `D`). Used to check the block formula and as the paper's `K0_e`.
pub fn k0_btdb(rest: &RestElement, lambda: f64, mu: f64) -> SMatrix<f64, 12, 12> {
    let mut b = SMatrix::<f64, 6, 12>::zeros();
    for a in 0..4 {
        let g = rest.grads[a];
        let c = 3 * a;
        b[(0, c)] = g[0];
        b[(1, c + 1)] = g[1];
        b[(2, c + 2)] = g[2];
        b[(3, c)] = g[1];
        b[(3, c + 1)] = g[0];
        b[(4, c + 1)] = g[2];
        b[(4, c + 2)] = g[1];
        b[(5, c)] = g[2];
        b[(5, c + 2)] = g[0];
    }
    let mut d = SMatrix::<f64, 6, 6>::zeros();
    for i in 0..3 {
        for j in 0..3 {
            d[(i, j)] = lambda;
        }
        d[(i, i)] += 2.0 * mu;
        d[(i + 3, i + 3)] = mu;
    }
    b.transpose() * d * b * rest.volume
}

/// The 78 unique values of `K0_e` (upper triangle, row-major), as the paper stores them.
pub fn k0_upper(rest: &RestElement, lambda: f64, mu: f64) -> [f64; 78] {
    let k = k0_btdb(rest, lambda, mu);
    let mut out = [0.0; 78];
    let mut n = 0;
    for i in 0..12 {
        for j in i..12 {
            out[n] = k[(i, j)];
            n += 1;
        }
    }
    out
}

/// Principal stresses (eigenvalues, ascending) of a symmetric stress given as
/// (xx, yy, zz, xy, xz, yz), by nalgebra's symmetric eigen-solver (METHOD 7).
pub fn principal_stresses(s: &[f64; 6]) -> [f64; 3] {
    let m = Matrix3::new(s[0], s[3], s[4], s[3], s[1], s[5], s[4], s[5], s[2]);
    let mut e: [f64; 3] = m.symmetric_eigenvalues().into();
    e.sort_by(f64::total_cmp);
    e
}

/// Fracture criterion: `max |s_i| / s_max` (an element breaks when this exceeds 1).
pub fn fracture_ratio(s: &[f64; 6], threshold_pa: f64) -> f64 {
    let p = principal_stresses(s);
    p[0].abs().max(p[2].abs()) / threshold_pa
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::SplitMix64;

    fn random_tet(rng: &mut SplitMix64) -> [[f64; 3]; 4] {
        loop {
            let x = [(); 4].map(|_| [rng.next_f64(), rng.next_f64(), rng.next_f64()]);
            let v = crate::mesh::signed_volume(x[0], x[1], x[2], x[3]);
            if v > 0.02 {
                return x;
            }
        }
    }

    #[test]
    fn principal_stresses_of_a_rotated_diagonal_stress() {
        let r = *nalgebra::Rotation3::from_euler_angles(0.3, -1.1, 0.7).matrix();
        let d = Matrix3::from_diagonal(&Vector3::new(-250.0, 40.0, 900.0));
        let m = r * d * r.transpose();
        let s = [m[(0, 0)], m[(1, 1)], m[(2, 2)], m[(0, 1)], m[(0, 2)], m[(1, 2)]];
        let p = principal_stresses(&s);
        for (a, b) in p.iter().zip([-250.0, 40.0, 900.0]) {
            assert!((a - b).abs() < 1e-9, "{p:?}");
        }
        assert!((fracture_ratio(&s, 1000.0) - 0.9).abs() < 1e-12);
    }

    #[test]
    fn pair_index_matches_table() {
        for (i, &(a, b)) in PAIRS.iter().enumerate() {
            assert_eq!(pair_index(a, b), i);
            assert_eq!(pair_index(b, a), i);
        }
    }

    #[test]
    fn block_formula_equals_btdb_and_k0_upper_is_its_triangle() {
        let mut rng = SplitMix64(5);
        let (lambda, mu) = (3.0, 1.7);
        for _ in 0..20 {
            let rest = rest_element(random_tet(&mut rng)).expect("valid");
            let k = k0_btdb(&rest, lambda, mu);
            for a in 0..4 {
                for b in 0..4 {
                    let gab = rest.volume * mu * Vector3::from(rest.grads[a]).dot(&Vector3::from(rest.grads[b]));
                    let blk =
                        stiffness_block(&rest.grads[a], &rest.grads[b], rest.volume * lambda, rest.volume * mu, gab);
                    for i in 0..3 {
                        for j in 0..3 {
                            let e = k[(3 * a + i, 3 * b + j)];
                            assert!((blk[3 * i + j] - e).abs() < 1e-12 * k.norm(), "{a}{b} {i}{j}");
                        }
                    }
                }
            }
            let up = k0_upper(&rest, lambda, mu);
            assert_eq!(up[0], k[(0, 0)]);
            assert_eq!(up[77], k[(11, 11)]);
            assert_eq!(up[12], k[(1, 1)]);
        }
    }

    #[test]
    fn forces_are_minus_energy_gradient() {
        let mut rng = SplitMix64(9);
        let (lambda, mu) = (2.3, 0.9);
        for case in 0..20 {
            let x0 = random_tet(&mut rng);
            let rest = rest_element(x0).expect("valid");
            let mut x = x0;
            for p in x.iter_mut() {
                for q in p.iter_mut() {
                    *q += 0.15 * (rng.next_f64() - 0.5) + if case % 2 == 0 { 0.0 } else { 0.4 * q.sin() };
                }
            }
            let energy = |x: &[[f64; 3]; 4]| {
                let f = deformation_gradient(x, &rest.grads);
                let (r, _) = rotation(&f, &mut Matrix3::identity());
                corotated_energy(&f, &r, rest.volume, lambda, mu)
            };
            let f = deformation_gradient(&x, &rest.grads);
            let (r, _) = rotation(&f, &mut Matrix3::identity());
            let force = elastic_forces(&x, &rest, &r, lambda, mu);
            let h = 1e-6;
            for a in 0..4 {
                for i in 0..3 {
                    let (mut xp, mut xm) = (x, x);
                    xp[a][i] += h;
                    xm[a][i] -= h;
                    let fd = -(energy(&xp) - energy(&xm)) / (2.0 * h);
                    assert!(
                        (fd - force[a][i]).abs() < 1e-6 * (1.0 + force[a][i].abs()),
                        "case {case} node {a} dof {i}: fd {fd} vs {}",
                        force[a][i]
                    );
                }
            }
        }
    }
}
