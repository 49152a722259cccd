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
/// vertices map to themselves.
///
/// Vertices at exactly one position join its first vertex at once (a file's unused vertices
/// all at the origin, say). The distinct positions are then sorted into cells of a grid of size
/// `tol` and, inside each cell, into groups by a finer grid of size `tol / 2`: two
/// positions in one fine cell are within `tol`, so a group joins at once, and the positions of
/// two groups are compared only where the groups are in different classes still and their
/// bounding boxes within `tol` (the first pair within `tol` joins them). A crowd of positions
/// spread within the tolerance is then a few groups, not a quadratic number of pairs: 300,000
/// positions jittered by a tenth of the tolerance around one point (CAD output, a scan's
/// repeated samples) were 4.5e10 comparisons in a grid of size `tol` alone (40,000 took 4.3 s,
/// now 9 ms; a clean 200,000-vertex surface 0.8-0.9 of the time before). Only an arrangement
/// made to defeat it, two groups close as boxes with no pair close, compares pair by pair.
/// (Before the exact copies joined at once, 300,000 vertices at one point did not finish in a
/// minute.)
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
    if tol > 0.0 && distinct.len() > 1 {
        join_within(vertices, &distinct, tol, &mut uf);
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

/// The side of the fine grid's cells, relative to `tol`: the diagonal of a fine cell, `sqrt(3)`
/// sides, is 0.87 `tol`, with room for the rounding of `p - lo` and of the cell keys to spare
/// (relative 1e-16 of keys up to 1e12). At the bound `tol / sqrt(3)` (0.57735) the room was
/// 5e-7: keys of about 1e10 (a tolerance of 1e-10 of the diagonal) put two positions 1.00000013
/// `tol` apart in one fine cell.
const FINE_CELL: f64 = 0.5;

/// Positions of one fine cell inside one cell: all within `tol` of each other.
struct Group {
    /// Range in the sorted positions.
    start: usize,
    end: usize,
    lo: [f64; 3],
    hi: [f64; 3],
}

/// Joins in `uf` the distinct positions `distinct` (indices into `vertices`) within `tol` of
/// each other; see [`duplicate_representatives`].
fn join_within(vertices: &[[f64; 3]], distinct: &[u32], tol: f64, uf: &mut UnionFind) {
    // Keys relative to the lowest corner stay small (about 1 / RELATIVE_TOLERANCE at most) even
    // for a small mesh far from the origin.
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &i in distinct {
        for k in 0..3 {
            lo[k] = lo[k].min(vertices[i as usize][k]);
            hi[k] = hi[k].max(vertices[i as usize][k]);
        }
    }
    let fine = FINE_CELL * tol;
    // Keys beyond about 1e12 cells would lose the rounding margin the fine cells rely on (a
    // tolerance far below the relative one): then each position is its own group.
    let fine_keys = (0..3).all(|k| (hi[k] - lo[k]) / fine < 1e12);
    let key = |p: &[f64; 3], cell: f64| [0, 1, 2].map(|k| ((p[k] - lo[k]) / cell).floor() as i64);
    let mut sorted: Vec<([i64; 3], [i64; 3], u32)> = distinct
        .iter()
        .map(|&i| {
            let p = &vertices[i as usize];
            let f = if fine_keys { key(p, fine) } else { [i64::from(i), 0, 0] };
            (key(p, tol), f, i)
        })
        .collect();
    sorted.sort_unstable();
    // Cells (runs of one coarse key) and their groups (runs of one fine key).
    let mut groups: Vec<Group> = Vec::new();
    let mut cells: HashMap<[i64; 3], (usize, usize)> = HashMap::new();
    let mut s = 0;
    while s < sorted.len() {
        let first_group = groups.len();
        let mut e = s;
        while e < sorted.len() && sorted[e].0 == sorted[s].0 {
            let g0 = e;
            let (mut glo, mut ghi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            while e < sorted.len() && sorted[e].0 == sorted[s].0 && sorted[e].1 == sorted[g0].1 {
                let p = &vertices[sorted[e].2 as usize];
                for k in 0..3 {
                    glo[k] = glo[k].min(p[k]);
                    ghi[k] = ghi[k].max(p[k]);
                }
                uf.union(sorted[g0].2, sorted[e].2);
                e += 1;
            }
            groups.push(Group { start: g0, end: e, lo: glo, hi: ghi });
        }
        cells.insert(sorted[s].0, (first_group, groups.len()));
        s = e;
    }
    let tol2 = tol * tol;
    // The gap between two boxes, squared.
    let gap2 =
        |a: &Group, b: &Group| (0..3).map(|k| (a.lo[k] - b.hi[k]).max(b.lo[k] - a.hi[k]).max(0.0).powi(2)).sum::<f64>();
    for (&k, &(a0, a1)) in &cells {
        for dx in -1..=1i64 {
            for dy in -1..=1i64 {
                for dz in -1..=1i64 {
                    // Each pair of cells once: this one and the 13 neighbours after it.
                    if (dx, dy, dz) < (0, 0, 0) {
                        continue;
                    }
                    let other = [k[0].saturating_add(dx), k[1].saturating_add(dy), k[2].saturating_add(dz)];
                    let Some(&(b0, b1)) = cells.get(&other) else { continue };
                    for ga in a0..a1 {
                        let from = if (dx, dy, dz) == (0, 0, 0) { ga + 1 } else { b0 };
                        for gb in from..b1 {
                            let (g, h) = (&groups[ga], &groups[gb]);
                            if uf.find(sorted[g.start].2) == uf.find(sorted[h.start].2) || gap2(g, h) > tol2 {
                                continue;
                            }
                            'pairs: for x in &sorted[g.start..g.end] {
                                let p = vertices[x.2 as usize];
                                for y in &sorted[h.start..h.end] {
                                    if norm2(sub(vertices[y.2 as usize], p)) <= tol2 {
                                        uf.union(x.2, y.2);
                                        break 'pairs;
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

/// Each point's lowest-numbered point at its position, within [`RELATIVE_TOLERANCE`] of the
/// bounding-box diagonal (all points finite): itself where no lower one is there.
pub(crate) fn coincident_representatives(points: &[[f64; 3]]) -> Vec<u32> {
    let finite = vec![true; points.len()];
    let tol = tolerance(points, &finite, RELATIVE_TOLERANCE);
    duplicate_representatives(points, &finite, tol)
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

    /// Numbers in [0, 1) from a linear congruential generator seeded with `seed`.
    fn uniform(mut state: u64) -> impl FnMut() -> f64 {
        move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn duplicates_match_every_pair_compared_and_a_crowd_at_one_point_is_one_class() {
        let mut rnd = uniform(7);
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

    /// Positions jittered within the tolerance, clusters near each other and a chain through
    /// crowded cells: the same classes as comparing every pair; and 300,000 positions jittered
    /// around one point (4.5e10 pairs in one cell before the fine groups) are one class.
    #[test]
    fn crowds_spread_within_the_tolerance_match_every_pair_compared() {
        let mut rnd = uniform(11);
        let tol = 1e-3;
        let mut vertices: Vec<[f64; 3]> = Vec::new();
        // Crowds of 200 around 8 centres, each spread over 0.3, 1 or 3 times the tolerance
        // (the last ones several classes), two centres 1.2 tol apart.
        let centres = [[0.2, 0.2, 0.2], [0.2 + 1.2e-3, 0.2, 0.2], [0.5, 0.5, 0.5], [0.7, 0.1, 0.3]];
        for (c, spread) in centres.iter().flat_map(|c| [0.3, 1.0, 3.0].map(|s| (c, s))) {
            for _ in 0..200 {
                vertices.push([0, 1, 2].map(|k| c[k] + spread * tol * (rnd() - 0.5)));
            }
        }
        vertices.extend((0..40).map(|k| [0.9 + 0.95 * tol * k as f64, 0.9, 0.9]));
        vertices.extend((0..300).map(|_| [rnd(), rnd(), rnd()]));
        // Pairs apart along a diagonal just beyond and just within the tolerance, alone (a fine
        // cell 0.9 of the tolerance wide joins some of the first).
        for d in [1.02, 0.98] {
            for _ in 0..3000 {
                let p = [rnd(), rnd(), rnd()].map(|c| 2.0 + 50.0 * c);
                vertices.push(p);
                vertices.push(p.map(|c| c + d * tol / 3f64.sqrt()));
            }
        }
        let finite = vec![true; vertices.len()];
        assert_eq!(duplicate_representatives(&vertices, &finite, tol), brute_force(&vertices, &finite, tol));

        // A pair 1.00000013 tol apart along the diagonal at a tolerance of 1e-10 of the diagonal
        // (keys about 1e10): one fine cell of side tol / sqrt(3) held them, after rounding.
        let (lo, hi) = (-0.5321770564298876, 0.46782294357011245);
        let (a, b) = (0.014553896956627068, 0.014553897056627074);
        let pair = [[lo; 3], [hi; 3], [a; 3], [b; 3]];
        let finite = vec![true; 4];
        let tol = tolerance(&pair, &finite, 1e-10);
        assert!(norm2(sub(pair[3], pair[2])) > tol * tol);
        assert_eq!(duplicate_representatives(&pair, &finite, tol), [0, 1, 2, 3]);

        let mut crowd: Vec<[f64; 3]> = vec![[1.0, 1.0, 1.0], [2.0, 0.0, 0.0]];
        let tol = 1e-9;
        crowd.extend((0..300_000).map(|_| [0, 1, 2].map(|_| 0.1 * tol * (rnd() - 0.5))));
        let finite = vec![true; crowd.len()];
        let got = duplicate_representatives(&crowd, &finite, tol);
        assert!(got[2..].iter().all(|&r| r == 2) && got[..2] == [0, 1]);
    }
}
