//! Vector kernels for CG: parallel, allocation-free once warm, and deterministic (dot products
//! sum fixed-size chunks in a fixed order, so the result does not depend on the thread count).

use rayon::prelude::*;

use crate::sparse::Block;

/// Entries per chunk of a parallel reduction (a multiple of 3, so chunks hold whole nodes).
pub(crate) const CHUNK: usize = 3 * 2048;

fn partials_for(len: usize, partials: &mut Vec<f64>) -> &mut [f64] {
    let n = len.div_ceil(CHUNK).max(1);
    if partials.len() < n {
        partials.resize(n, 0.0);
    }
    &mut partials[..n]
}

/// `a . b` (deterministic).
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut p = Vec::new();
    dot_with(a, b, &mut p)
}

/// `|a|`.
pub fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// `y += alpha x`.
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    y.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(|(y, x)| {
        for (yi, xi) in y.iter_mut().zip(x) {
            *yi += alpha * xi;
        }
    });
}

/// `a . b` with a caller-kept scratch buffer.
pub(crate) fn dot_with(a: &[f64], b: &[f64], partials: &mut Vec<f64>) -> f64 {
    let p = partials_for(a.len(), partials);
    p.par_iter_mut().zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK))).for_each(|(p, (a, b))| {
        *p = a.iter().zip(b).map(|(x, y)| x * y).sum();
    });
    p.iter().sum()
}

/// `x += alpha p; r -= alpha q`; returns `r . r`.
pub(crate) fn cg_update(
    alpha: f64,
    p: &[f64],
    q: &[f64],
    x: &mut [f64],
    r: &mut [f64],
    partials: &mut Vec<f64>,
) -> f64 {
    let s = partials_for(x.len(), partials);
    s.par_iter_mut()
        .zip(x.par_chunks_mut(CHUNK).zip(r.par_chunks_mut(CHUNK)))
        .zip(p.par_chunks(CHUNK).zip(q.par_chunks(CHUNK)))
        .for_each(|((s, (x, r)), (p, q))| {
            let mut acc = 0.0;
            for i in 0..x.len() {
                x[i] += alpha * p[i];
                r[i] -= alpha * q[i];
                acc += r[i] * r[i];
            }
            *s = acc;
        });
    s.iter().sum()
}

/// `p = z + beta p`.
pub(crate) fn xpby(z: &[f64], beta: f64, p: &mut [f64]) {
    p.par_chunks_mut(CHUNK).zip(z.par_chunks(CHUNK)).for_each(|(p, z)| {
        for (pi, zi) in p.iter_mut().zip(z) {
            *pi = zi + beta * *pi;
        }
    });
}

/// `z_i = inv_i r_i` per node; returns `r . z`.
pub(crate) fn block_diag_apply_with(inv: &[Block], r: &[f64], z: &mut [f64], partials: &mut Vec<f64>) -> f64 {
    let s = partials_for(r.len(), partials);
    s.par_iter_mut().zip(z.par_chunks_mut(CHUNK).zip(r.par_chunks(CHUNK))).enumerate().for_each(|(c, (s, (z, r)))| {
        let first = c * CHUNK / 3;
        let mut acc = 0.0;
        for (k, (zi, ri)) in z.chunks_exact_mut(3).zip(r.chunks_exact(3)).enumerate() {
            let m = &inv[first + k];
            zi[0] = m[0] * ri[0] + m[1] * ri[1] + m[2] * ri[2];
            zi[1] = m[3] * ri[0] + m[4] * ri[1] + m[5] * ri[2];
            zi[2] = m[6] * ri[0] + m[7] * ri[1] + m[8] * ri[2];
            acc += zi[0] * ri[0] + zi[1] * ri[1] + zi[2] * ri[2];
        }
        *s = acc;
    });
    s.iter().sum()
}
