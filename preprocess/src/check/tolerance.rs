//! Positions compared within a tolerance: the tolerance itself (relative to the bounding box),
//! flat triangles, and duplicate vertices found with a hash grid.

use std::collections::HashMap;

use super::topology::UnionFind;
use crate::geometry::{cross, norm2, sub};

/// Positions closer than this fraction of the bounding-box diagonal are the same point; a
/// triangle whose smallest height is below it is degenerate.
pub const RELATIVE_TOLERANCE: f64 = 1e-9;

/// Smallest height of the triangle at or below `tol` (which covers zero-length edges).
pub(super) fn is_flat(p: &[[f64; 3]; 3], tol: f64) -> bool {
    let longest2 = norm2(sub(p[1], p[0])).max(norm2(sub(p[2], p[1]))).max(norm2(sub(p[0], p[2])));
    if longest2 == 0.0 {
        return true;
    }
    let twice_area = norm2(cross(sub(p[1], p[0]), sub(p[2], p[0]))).sqrt();
    twice_area / longest2.sqrt() <= tol
}

/// `relative` times the diagonal of the bounding box of the finite vertices.
pub(super) fn tolerance(vertices: &[[f64; 3]], finite: &[bool], relative: f64) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for (p, _) in vertices.iter().zip(finite).filter(|(_, f)| **f) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    if lo[0] > hi[0] {
        return 0.0;
    }
    relative * norm2(sub(hi, lo)).sqrt()
}

/// For each vertex, the lowest-numbered vertex within `tol` of it (transitively); non-finite
/// vertices map to themselves. A hash grid of cells of size `tol` finds the neighbours.
pub(super) fn duplicate_representatives(vertices: &[[f64; 3]], finite: &[bool], tol: f64) -> Vec<u32> {
    let n = vertices.len();
    let cell = if tol > 0.0 { tol } else { 1.0 };
    // Keys relative to the lowest corner stay small (about 1 / RELATIVE_TOLERANCE at most) even
    // for a small mesh far from the origin.
    let mut lo = [f64::INFINITY; 3];
    for (p, _) in vertices.iter().zip(finite).filter(|(_, f)| **f) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
        }
    }
    let key = |p: &[f64; 3]| [0, 1, 2].map(|k| ((p[k] - lo[k]) / cell).floor() as i64);
    let mut head: HashMap<[i64; 3], u32> = HashMap::with_capacity(n);
    let mut next = vec![u32::MAX; n];
    for (i, p) in vertices.iter().enumerate() {
        if finite[i] {
            let h = head.entry(key(p)).or_insert(u32::MAX);
            next[i] = *h;
            *h = i as u32;
        }
    }
    let mut uf = UnionFind::new(n);
    let tol2 = tol * tol;
    for (i, p) in vertices.iter().enumerate() {
        if !finite[i] {
            continue;
        }
        let k = key(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(&h) =
                        head.get(&[k[0].saturating_add(dx), k[1].saturating_add(dy), k[2].saturating_add(dz)])
                    else {
                        continue;
                    };
                    let mut j = h;
                    while j != u32::MAX {
                        if (j as usize) > i && norm2(sub(vertices[j as usize], *p)) <= tol2 {
                            uf.union(i as u32, j);
                        }
                        j = next[j as usize];
                    }
                }
            }
        }
    }
    let mut lowest = vec![u32::MAX; n];
    (0..n as u32)
        .map(|i| {
            let r = uf.find(i) as usize;
            if lowest[r] == u32::MAX {
                lowest[r] = i;
            }
            lowest[r]
        })
        .collect()
}
