//! The per-element record of a step (METHOD 10): what the element phase computes from the
//! positions and what assembly reads, one record per element, and the pure functions that make
//! and read it. Both backends compute the same record (the GPU's `element.wgsl` mirrors
//! [`element_record`] in f32).

use nalgebra::{Matrix3, Vector3};

use super::{Quaternion, deformation_gradient, pair_index, rotation_warm, stiffness_block};

/// The Lame-scaled constants of one element's stiffness blocks besides its rotated gradients
/// (METHOD 10): `V lambda`, `V mu` and `V mu (g_a . g_b)` for the pairs of [`super::PAIRS`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C)]
pub struct StiffnessCoef {
    /// `V lambda`.
    pub vl: f64,
    /// `V mu`.
    pub vm: f64,
    /// `V mu (g_a . g_b)` for the pairs of [`super::PAIRS`].
    pub gg: [f64; 10],
}

/// What the element phase leaves for assembly, one record per element (read together).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C)]
pub struct ElementState {
    /// Rotated gradients `h_a = R g_a`.
    pub h: [[f64; 3]; 4],
    /// `V R sigma R^T` (xx, yy, zz, xy, xz, yz).
    pub s: [f64; 6],
    /// The element's mask value (1 active, 0 removed).
    pub w: f64,
    /// Padding to 160 bytes.
    pub pad: f64,
}

/// What [`element_record`] found besides the record.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ElementFlags {
    /// `det F <= 0`.
    pub inverted: bool,
    /// `det F` or the stress is not finite.
    pub non_finite: bool,
}

/// The element phase for one element at current node positions `x`: deformation gradient
/// `F = sum_a x_a g_a^T`, rotation `R` (warm-started from `frame`, which is updated), rotated
/// gradients `h_a = R g_a`, and the rotated, volume-scaled corotated stress
/// `S = V R sigma R^T = 2 V mu (sym(F R^T) - I) + V lambda tr(eps) I` with
/// `eps = sym(R^T F) - I` (so `tr(eps) = tr(F R^T) - 3`). `w` is the element's mask value.
pub fn element_record(
    x: &[[f64; 3]; 4],
    grads: &[[f64; 3]; 4],
    coef: &StiffnessCoef,
    w: f64,
    frame: &mut Quaternion,
) -> (ElementState, ElementFlags) {
    let f = deformation_gradient(x, grads);
    let det = f.determinant();
    let (r, _) = rotation_warm(&f, frame);
    let mut out = ElementState { w, ..Default::default() };
    for a in 0..4 {
        let v = r * Vector3::from(grads[a]);
        out.h[a] = [v.x, v.y, v.z];
    }
    out.s = rotated_stress(&f, &r, coef.vl, coef.vm);
    let finite = det.is_finite() && out.s.iter().all(|v| v.is_finite());
    (out, ElementFlags { inverted: det <= 0.0, non_finite: !finite })
}

/// `V R sigma R^T` as (xx, yy, zz, xy, xz, yz) from `F`, `R`, `vl = V lambda`, `vm = V mu`.
#[inline]
pub fn rotated_stress(f: &Matrix3<f64>, r: &Matrix3<f64>, vl: f64, vm: f64) -> [f64; 6] {
    let frt = f * r.transpose();
    let tr = frt.trace() - 3.0; // tr(R^T F) = tr(F R^T)
    let sym = |i: usize, j: usize| 0.5 * (frt[(i, j)] + frt[(j, i)]);
    [
        2.0 * vm * (sym(0, 0) - 1.0) + vl * tr,
        2.0 * vm * (sym(1, 1) - 1.0) + vl * tr,
        2.0 * vm * (sym(2, 2) - 1.0) + vl * tr,
        2.0 * vm * sym(0, 1),
        2.0 * vm * sym(0, 2),
        2.0 * vm * sym(1, 2),
    ]
}

/// The elastic force of an element on its node `a`: `f_a = -w S h_a` with `S = V R sigma R^T`
/// (equal to `-V R sigma g_a`, METHOD 10), scaled by the mask value `w`.
#[inline]
pub fn node_force(st: &ElementState, a: usize) -> [f64; 3] {
    let (s, ha, w) = (&st.s, &st.h[a], -st.w);
    [
        w * (s[0] * ha[0] + s[3] * ha[1] + s[4] * ha[2]),
        w * (s[3] * ha[0] + s[1] * ha[1] + s[5] * ha[2]),
        w * (s[4] * ha[0] + s[5] * ha[1] + s[2] * ha[2]),
    ]
}

/// Block `(a, b)` of the rotated element stiffness scaled by `scale` (the system's `c_k`) and
/// the mask value: `scale w V (lambda h_a h_b^T + mu (g_a . g_b) I + mu h_b h_a^T)`.
#[inline]
pub fn rotated_block(st: &ElementState, k: &StiffnessCoef, a: usize, b: usize, scale: f64) -> [f64; 9] {
    let s = scale * st.w;
    stiffness_block(&st.h[a], &st.h[b], s * k.vl, s * k.vm, s * k.gg[pair_index(a, b)])
}

/// [`rotated_block`] as three rows of four, the same bits: what assembly sums (the sparse
/// layer's `BlockRows`). The fourth entry of each row is padding, `p 0 + q 0`: zero, of either
/// sign, for finite data, and never read. `pair` is [`pair_index`]`(a, b)`.
#[inline(always)]
pub fn rotated_block_rows(
    st: &ElementState,
    k: &StiffnessCoef,
    a: usize,
    b: usize,
    pair: usize,
    scale: f64,
) -> [[f64; 4]; 3] {
    let s = scale * st.w;
    let (vl, vm, gab) = (s * k.vl, s * k.vm, s * k.gg[pair]);
    let (ha, hb) = (st.h[a], st.h[b]);
    let (ha4, hb4) = ([ha[0], ha[1], ha[2], 0.0], [hb[0], hb[1], hb[2], 0.0]);
    let mut rows = [[0.0; 4]; 3];
    for i in 0..3 {
        // As `stiffness_block`: (vl ha_i) hb_j + (vm hb_i) ha_j, then the diagonal.
        let (p, q) = (vl * ha[i], vm * hb[i]);
        for j in 0..4 {
            rows[i][j] = p * hb4[j] + q * ha4[j];
        }
        rows[i][i] += gab;
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::element::{PAIRS, corotated_stress, elastic_forces, k0_btdb, rest_element};
    use crate::mesh::generate::SplitMix64;

    fn coef(g: &[[f64; 3]; 4], volume: f64, lambda: f64, mu: f64) -> StiffnessCoef {
        StiffnessCoef {
            vl: volume * lambda,
            vm: volume * mu,
            gg: PAIRS.map(|(a, b)| volume * mu * (g[a][0] * g[b][0] + g[a][1] * g[b][1] + g[a][2] * g[b][2])),
        }
    }

    fn random_element(rng: &mut SplitMix64) -> ([[f64; 3]; 4], [[f64; 3]; 4]) {
        let rest = [[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [0.2, 1.1, 0.1], [0.1, 0.2, 0.9]];
        let x = rest.map(|p| p.map(|v| 1.3 * v + 0.4 * (rng.next_f64() - 0.5)));
        (rest, x)
    }

    #[test]
    fn node_forces_match_the_element_force_formula() {
        let mut rng = SplitMix64(7);
        for _ in 0..50 {
            let (rest, x) = random_element(&mut rng);
            let re = rest_element(rest).expect("regular");
            let (lambda, mu) = (300.0, 200.0);
            let c = coef(&re.grads, re.volume, lambda, mu);
            let mut frame = [1.0, 0.0, 0.0, 0.0];
            let (st, flags) = element_record(&x, &re.grads, &c, 1.0, &mut frame);
            assert!(!flags.non_finite);
            let (r, _) = crate::element::rotation(&deformation_gradient(&x, &re.grads), &mut Matrix3::identity());
            let want = elastic_forces(&x, &re, &r, lambda, mu);
            for a in 0..4 {
                let got = node_force(&st, a);
                for k in 0..3 {
                    assert!((got[k] - want[a][k]).abs() <= 1e-9 * (1.0 + want[a][k].abs()), "{got:?} {:?}", want[a]);
                }
            }
            // The stored stress is V R sigma R^T.
            let s = r * corotated_stress(&deformation_gradient(&x, &re.grads), &r, lambda, mu) * r.transpose();
            let s = s * re.volume;
            let stored = [s[(0, 0)], s[(1, 1)], s[(2, 2)], s[(0, 1)], s[(0, 2)], s[(1, 2)]];
            for (g, w) in st.s.iter().zip(stored) {
                assert!((g - w).abs() <= 1e-9 * (1.0 + w.abs()));
            }
        }
    }

    #[test]
    fn rotated_blocks_are_r_k0_rt_and_vanish_when_masked() {
        let mut rng = SplitMix64(11);
        let (rest, x) = random_element(&mut rng);
        let re = rest_element(rest).expect("regular");
        let (lambda, mu) = (500.0, 100.0);
        let c = coef(&re.grads, re.volume, lambda, mu);
        let mut frame = [1.0, 0.0, 0.0, 0.0];
        let (st, _) = element_record(&x, &re.grads, &c, 1.0, &mut frame);
        let (r, _) = crate::element::rotation(&deformation_gradient(&x, &re.grads), &mut Matrix3::identity());
        let k0 = k0_btdb(&re, lambda, mu);
        for (a, b) in PAIRS {
            let blk = rotated_block(&st, &c, a, b, 2.0);
            let k0ab = k0.fixed_view::<3, 3>(3 * a, 3 * b).into_owned();
            let want = r * k0ab * r.transpose() * 2.0;
            for i in 0..3 {
                for j in 0..3 {
                    assert!((blk[3 * i + j] - want[(i, j)]).abs() <= 1e-9 * (1.0 + want.norm()));
                }
            }
        }
        // The rows of four assembly sums hold the same bits (the padding is not read).
        for (k, (a, b)) in PAIRS.into_iter().enumerate() {
            for (x, y) in [(a, b), (b, a)] {
                let rows = rotated_block_rows(&st, &c, x, y, crate::element::PAIR_OF_SLOT[4 * x + y] as usize, 2.0);
                let blk = rotated_block(&st, &c, x, y, 2.0);
                for i in 0..3 {
                    for j in 0..3 {
                        assert_eq!(rows[i][j].to_bits(), blk[3 * i + j].to_bits(), "pair {k}, ({x}, {y}), {i}{j}");
                    }
                }
            }
        }
        let masked = ElementState { w: 0.0, ..st };
        assert!(rotated_block(&masked, &c, 0, 1, 1.0).iter().all(|&v| v == 0.0));
        assert!(node_force(&masked, 2).iter().all(|&v| v == 0.0));
    }

    #[test]
    fn inverted_and_non_finite_elements_are_flagged() {
        let rest = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let re = rest_element(rest).expect("regular");
        let c = coef(&re.grads, re.volume, 1.0, 1.0);
        let inverted = [rest[0], rest[1], rest[2], [0.0, 0.0, -1.0]];
        let (_, f) = element_record(&inverted, &re.grads, &c, 1.0, &mut [1.0, 0.0, 0.0, 0.0]);
        assert!(f.inverted && !f.non_finite);
        let bad = [rest[0], rest[1], rest[2], [0.0, f64::NAN, 1.0]];
        let (_, f) = element_record(&bad, &re.grads, &c, 1.0, &mut [1.0, 0.0, 0.0, 0.0]);
        assert!(f.non_finite);
    }
}
