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
/// vertices map to themselves. Vertices at exactly one position join its first vertex at once
/// (a file's unused vertices all at the origin, say); a hash grid of cells of size `tol` over
/// the distinct positions finds the neighbours. (Each vertex walked its cell's whole list:
/// 300,000 vertices at one point did not finish in a minute.)
pub(super) fn duplicate_representatives(vertices: &[[f64; 3]], finite: &[bool], tol: f64) -> Vec<u32> {
    let n = vertices.len();
    let mut uf = UnionFind::new(n);
    // `+ 0.0` makes -0 and 0 one key.
    let bits = |p: &[f64; 3]| p.map(|c| (c + 0.0).to_bits());
    let mut first: HashMap<[u64; 3], u32> = HashMap::with_capacity(n);
    let mut distinct = Vec::with_capacity(n);
    for (i, p) in vertices.iter().enumerate() {
        if finite[i] {
            match first.entry(bits(p)) {
                std::collections::hash_map::Entry::Occupied(e) => uf.union(*e.get(), i as u32),
                std::collections::hash_map::Entry::Vacant(e) => {
                    e.insert(i as u32);
                    distinct.push(i as u32);
                }
            }
        }
    }
    drop(first);
    let cell = if tol > 0.0 { tol } else { 1.0 };
    // Keys relative to the lowest corner stay small (about 1 / RELATIVE_TOLERANCE at most) even
    // for a small mesh far from the origin.
    let mut lo = [f64::INFINITY; 3];
    for &i in &distinct {
        for k in 0..3 {
            lo[k] = lo[k].min(vertices[i as usize][k]);
        }
    }
    let key = |p: &[f64; 3]| [0, 1, 2].map(|k| ((p[k] - lo[k]) / cell).floor() as i64);
    let mut head: HashMap<[i64; 3], u32> = HashMap::with_capacity(distinct.len());
    let mut next = vec![u32::MAX; n];
    for &i in &distinct {
        let h = head.entry(key(&vertices[i as usize])).or_insert(u32::MAX);
        next[i as usize] = *h;
        *h = i;
    }
    let tol2 = tol * tol;
    for &i in &distinct {
        let p = &vertices[i as usize];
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
                        if j > i && norm2(sub(vertices[j as usize], *p)) <= tol2 {
                            uf.union(i, j);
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

/// Points at the position of a lower-numbered point, within [`RELATIVE_TOLERANCE`] of the
/// bounding-box diagonal (all points finite).
pub(crate) fn coincident_points(points: &[[f64; 3]]) -> usize {
    let finite = vec![true; points.len()];
    let tol = tolerance(points, &finite, RELATIVE_TOLERANCE);
    duplicate_representatives(points, &finite, tol).iter().enumerate().filter(|&(i, &r)| r as usize != i).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lowest-numbered vertex of each vertex's class, by comparing every pair.
    fn brute_force(vertices: &[[f64; 3]], finite: &[bool], tol: f64) -> Vec<u32> {
        let n = vertices.len();
        let mut uf = UnionFind::new(n);
        for i in 0..n {
            for j in i + 1..n {
                if finite[i] && finite[j] && norm2(sub(vertices[i], vertices[j])) <= tol * tol {
                    uf.union(i as u32, j as u32);
                }
            }
        }
        // The union-find keeps the lowest index as the root.
        (0..n as u32).map(|i| uf.find(i)).collect()
    }

    #[test]
    fn duplicates_match_every_pair_compared_and_a_crowd_at_one_point_is_one_class() {
        let mut state = 7u64;
        let mut rnd = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let tol = 1e-3;
        let mut vertices: Vec<[f64; 3]> = (0..400).map(|_| [rnd(), rnd(), rnd()]).collect();
        // Near copies (within and beyond the tolerance), exact copies, -0 against 0, and a chain
        // of points each within the tolerance of the next.
        for i in 0..60 {
            let p = vertices[i * 5];
            let d = if i % 2 == 0 { 0.4 * tol } else { 1.5 * tol };
            vertices.push([p[0] + d, p[1], p[2]]);
            vertices.push(p);
        }
        vertices.extend([[0.0, 0.5, 0.5], [-0.0, 0.5, 0.5]]);
        vertices.extend((0..5).map(|k| [2.0 + 0.9 * tol * k as f64, 0.0, 0.0]));
        vertices.push([f64::NAN, 0.0, 0.0]);
        let finite: Vec<bool> = vertices.iter().map(|p| p.iter().all(|c| c.is_finite())).collect();
        let got = duplicate_representatives(&vertices, &finite, tol);
        assert_eq!(got, brute_force(&vertices, &finite, tol));
        let chain = vertices.len() - 6;
        assert!(got[chain..chain + 5].iter().all(|&r| r == chain as u32), "{:?}", &got[chain..chain + 5]);
        assert_eq!(got[vertices.len() - 1], vertices.len() as u32 - 1, "a non-finite vertex maps to itself");

        // 300,000 vertices at the origin besides a few others: one class (when each vertex
        // walked its cell's list, this took minutes).
        let mut crowd: Vec<[f64; 3]> = vec![[1.0, 1.0, 1.0], [2.0, 0.0, 0.0]];
        crowd.extend(std::iter::repeat_n([0.0; 3], 300_000));
        let finite = vec![true; crowd.len()];
        let got = duplicate_representatives(&crowd, &finite, 1e-9);
        assert!(got[2..].iter().all(|&r| r == 2) && got[..2] == [0, 1]);
    }
}
