//! Unit tests of the hierarchy's update for removed terms ([`Amg::subtract`]) and of a
//! refresh in parts ([`Amg::refresh_some`]).

use super::*;
use crate::mesh::generate::SplitMix64;
use crate::solve::vec::dot;
use crate::solve::{CgSettings, CgWorkspace, Projected, pcg};

/// A graph Laplacian with a shift on the 8^3 cube's pattern, times the 3x3 identity: `w`
/// per edge and 0.01 on the diagonal.
fn laplacian() -> (BlockCsr, Vec<[f64; 3]>) {
    crate::sparse::on_cube_pattern(8, |_, i, j, deg| {
        let d = if i == j { deg - 1.0 + 0.01 } else { -1.0 };
        [d, 0.0, 0.0, 0.0, d, 0.0, 0.0, 0.0, d]
    })
}

fn scaled_identity(v: f64) -> Block {
    [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, v]
}

/// The edges `(i, j)` of `a` with `i < j` and a row in `rows`, each as its Laplacian
/// contribution (both diagonal blocks and both couplings).
fn edge_terms(a: &BlockCsr, rows: &[usize], out: &mut Vec<(u32, u32, Block)>) {
    for &i in rows {
        for k in a.row_ptr[i] as usize..a.row_ptr[i + 1] as usize {
            let j = a.cols[k] as usize;
            if j == i || (rows.contains(&j) && j < i) {
                continue;
            }
            let (i, j) = (i as u32, j as u32);
            out.extend([(i, i, scaled_identity(1.0)), (j, j, scaled_identity(1.0))]);
            out.extend([(i, j, scaled_identity(-1.0)), (j, i, scaled_identity(-1.0))]);
        }
    }
}

/// Taking a sum of positive semi-definite terms out of a hierarchy leaves every coarse
/// operator the Galerkin product of the kept prolongator and the level above, the block
/// inverses those of the new diagonals (zero for a node left with nothing), and the cycle a
/// symmetric positive definite preconditioner that PCG converges with on the new matrix.
#[test]
fn subtracting_terms_keeps_the_galerkin_chain_and_a_positive_cycle() {
    let (a, rest) = laplacian();
    let n = 3 * a.nrows;
    // The base fixed (a mask for the hierarchy), the cycle in f32 and in f64.
    let mask: Vec<bool> = (0..n).map(|d| rest[d / 3][2] == 0.0).collect();
    for single in [false, true] {
        let settings = AmgSettings { max_coarse_dofs: 60, single_precision: single, ..Default::default() };
        let mut amg = Amg::new(&a, &rest, Some(&mask), settings);
        assert!(amg.levels.len() >= 3, "{:?}", amg.levels());
        // Node `orphan` loses every edge and its shift; nodes around the centre lose theirs.
        let orphan = 4 * 64 + 4 * 8 + 4;
        let mut delta = Vec::new();
        edge_terms(&a, &[orphan, orphan + 1, orphan + 8, orphan + 64], &mut delta);
        delta.push((orphan as u32, orphan as u32, scaled_identity(0.01)));
        let changed = amg.subtract(&delta);
        assert!(changed.iter().all(|&c| c > 0), "{changed:?}");
        // The finest operator is A minus the terms, masked.
        let mut want = a.clone();
        for &(i, j, b) in &delta {
            let k = want.find(i as usize, j as usize).expect("pattern");
            for (v, b) in want.values[k].iter_mut().zip(&b) {
                *v -= b;
            }
        }
        let mut masked = want.clone();
        copy_masked(&want, &mask, &mut masked);
        let worst = |x: &[Block], y: &[Block]| {
            let scale = y.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
            x.iter().flatten().zip(y.iter().flatten()).fold(0.0f64, |m, (p, q)| m.max((p - q).abs())) / scale
        };
        assert!(worst(&amg.levels[0].a.values, &masked.values) < 1e-14);
        // Each coarse operator is R A P of the level above with the kept P.
        for l in 0..amg.levels.len() - 1 {
            let (fine, next) = (&amg.levels[l], &amg.levels[l + 1]);
            let tr = fine.down.as_ref().expect("a transfer");
            let (mut ap, mut c) = (tr.ap.clone(), next.a.clone());
            product::numeric(&fine.a, &tr.p, &mut ap);
            product::numeric(&tr.r, &ap, &mut c);
            apply_mask(0, c.nrows, &c.row_ptr, &c.cols, &next.mask, &mut c.values);
            let w = worst(&next.a.values, &c.values);
            assert!(w < 1e-12, "level {}: {w:e} off its Galerkin product", l + 1);
        }
        // Block inverses of the rows changed; the orphan's is zero.
        let fine = &amg.levels[0];
        assert_eq!(fine.dinv[orphan], [0.0; 9]);
        let i = orphan + 1;
        let d = fine.a.values[fine.a.find(i, i).expect("diagonal")];
        let inv = crate::sparse::invert_block(&d).expect("invertible");
        assert!(fine.dinv[i].iter().zip(&inv).all(|(p, q)| (p - q).abs() <= 1e-14 * q.abs().max(1.0)));
        // A diagonal left with a rounding residue that is not positive definite (stiffness
        // removed up to rounding): its inverse is no larger than the floor allows, and
        // positive semi-definite.
        let j = orphan + 2;
        let kj = amg.levels[0].a.find(j, j).expect("diagonal");
        let dj = amg.levels[0].a.values[kj];
        let residue = [1e-13, 0.0, 0.0, 0.0, -1e-13, 0.0, 0.0, 0.0, 0.5 * dj[8]];
        let gone: Block = std::array::from_fn(|c| dj[c] - residue[c]);
        amg.subtract(&[(j as u32, j as u32, gone)]);
        let inv = nalgebra::Matrix3::from_row_slice(&amg.levels[0].dinv[j]);
        let e = inv.symmetric_eigen().eigenvalues;
        assert!(e.min() >= -1e-12 * e.max().abs(), "positive semi-definite: {e:?}");
        assert!((e.max() - 1.0 / residue[8]).abs() <= 1e-9 * e.max(), "the kept direction inverted: {e:?}");
        assert!(e.iter().filter(|&&v| v.abs() > 1e-9 * e.max()).count() == 1, "the rest dropped: {e:?}");
        // Symmetric and positive on vectors that vanish where the new matrix has nothing.
        let mut held = mask.clone();
        held[3 * orphan..3 * orphan + 3].fill(true);
        let mut rng = SplitMix64(5);
        let mut random = || -> Vec<f64> { (0..n).map(|d| if held[d] { 0.0 } else { rng.next_f64() - 0.5 }).collect() };
        let (u, v) = (random(), random());
        let (mut mu, mut mv) = (vec![0.0; n], vec![0.0; n]);
        amg.vcycle(&u, &mut mu);
        amg.vcycle(&v, &mut mv);
        let tol = if single { 1e-5 } else { 1e-12 };
        let (p, q) = (dot(&mu, &v), dot(&u, &mv));
        assert!((p - q).abs() <= tol * crate::solve::norm(&mu) * crate::solve::norm(&v), "{p:e} vs {q:e}");
        assert!(dot(&mu, &u) > 0.0);
        // PCG on the new matrix, the orphan held, with the updated hierarchy.
        let b = random();
        let mut x = vec![0.0; n];
        let op = Projected { a: &want, constrained: &held };
        let cg = CgSettings { rel_tol: 1e-8, max_iter: 200 };
        let st = pcg(&op, &mut amg, &b, &mut x, cg, 0.0, &mut CgWorkspace::default());
        assert!(st.converged && st.iterations < 40, "{st:?}");
    }
}

/// `a` with a spring 1000 times the diagonal along a fixed normal on each of `nodes`' diagonal
/// blocks (as a sliding contact node carries).
fn with_springs(a: &BlockCsr, nodes: impl Iterator<Item = usize>) -> BlockCsr {
    let mut out = a.clone();
    let n = [0.6, 0.8, 0.0];
    for i in nodes {
        let k = a.find(i, i).expect("diagonal");
        let d = a.values[k][0];
        for (e, v) in out.values[k].iter_mut().enumerate() {
            *v += 1e3 * d * n[e / 3] * n[e % 3];
        }
    }
    out
}

/// A refresh in parts, in any split (a new mask, new values and new springs), gives the
/// hierarchy of one refresh to the bit: every level's operator, block inverses, spectral
/// estimate and prolongator, and the cycle's output.
#[test]
fn a_refresh_in_parts_is_the_refresh_to_the_bit() {
    let (a, rest) = laplacian();
    let n = 3 * a.nrows;
    let mask: Vec<bool> = (0..n).map(|d| rest[d / 3][2] == 0.0).collect();
    // New values (a stiffer half, springs on some free nodes) and another mask (one more face
    // held).
    let mut a2 = with_springs(&a, (100..160).step_by(7));
    for i in 0..a.nrows / 2 {
        for k in a.row_ptr[i] as usize..a.row_ptr[i + 1] as usize {
            a2.values[k] = a2.values[k].map(|v| 3.0 * v);
        }
    }
    let mask2: Vec<bool> = (0..n).map(|d| mask[d] || rest[d / 3][0] == 0.0).collect();
    for single in [false, true] {
        let settings = AmgSettings { max_coarse_dofs: 60, single_precision: single, ..Default::default() };
        let built = Amg::new(&a, &rest, Some(&mask), settings);
        let mut whole = built.clone();
        whole.refresh(&a2, Some(&mask2));
        let parts = built.refresh_parts();
        assert!(parts.parts.len() >= 9, "{:?}", parts.parts);
        for shares in [vec![1.0], vec![0.0, 0.3, 0.6, 1.0], vec![0.01, 0.02, 0.5, 0.99, 1.0]] {
            let mut amg = built.clone();
            let mut job = amg.refresh_parts();
            let mut before = 0.0;
            for &s in &shares {
                let done = amg.refresh_some(&mut job, &a2, Some(&mask2), s);
                assert!(job.fraction_done() >= s.min(1.0) && job.fraction_done() >= before, "{shares:?}");
                assert_eq!(done, job.finished());
                before = job.fraction_done();
            }
            assert!(job.finished());
            for (l, (p, q)) in amg.levels.iter().zip(&whole.levels).enumerate() {
                assert_eq!(p.a.values, q.a.values, "level {l}, {shares:?}");
                assert_eq!(p.mask, q.mask, "level {l}");
                assert_eq!(p.dinv, q.dinv, "level {l}");
                assert_eq!(p.lambda.to_bits(), q.lambda.to_bits(), "level {l}");
                if let (Some(s), Some(t)) = (&p.down, &q.down) {
                    assert_eq!((&s.t.values, &s.p.values, &s.r.values), (&t.t.values, &t.p.values, &t.r.values));
                }
            }
            let mut rng = SplitMix64(9);
            let r: Vec<f64> = (0..n).map(|d| if mask2[d] { 0.0 } else { rng.next_f64() - 0.5 }).collect();
            let (mut z1, mut z2) = (vec![0.0; n], vec![0.0; n]);
            amg.vcycle(&r, &mut z1);
            whole.clone().vcycle(&r, &mut z2);
            assert_eq!(z1, z2, "{shares:?}");
        }
    }
}

/// Springs alone (the same mask) refit the tentative prolongators at a refresh, and their
/// going refits them back to the setup's, to the bit.
#[test]
fn springs_that_come_and_go_refit_the_tentative_prolongators() {
    let (a, rest) = laplacian();
    let mask: Vec<bool> = (0..3 * a.nrows).map(|d| rest[d / 3][2] == 0.0).collect();
    let built = Amg::new(&a, &rest, Some(&mask), AmgSettings { max_coarse_dofs: 60, ..Default::default() });
    let finest_t = |amg: &Amg| amg.levels[0].down.as_ref().expect("two levels").t.values.clone();
    let mut amg = built.clone();
    amg.refresh(&with_springs(&a, (100..160).step_by(7)), Some(&mask));
    assert_ne!(finest_t(&amg), finest_t(&built), "the springs change the near-null space");
    amg.refresh(&a, Some(&mask));
    assert_eq!(finest_t(&amg), finest_t(&built));
    assert_eq!(amg.levels[1].modes, built.levels[1].modes);
}
