//! Graded isosurface stuffing: the BCC lattice refined toward a region by conforming
//! longest-edge bisection, then stuffed by general stencils.
//!
//! 1. **Lattice.** The uniform lattice's tetrahedra (those with an inside vertex, and those the
//!    region touches) are bisected at their longest edge, the tetrahedra around that edge with
//!    them so that the lattice stays conforming; where a neighbour's own longest edge is longer,
//!    it is bisected first (Rivara's longest-edge propagation path, which ends because each
//!    step moves to a longer edge). Ties between edges of one length are broken by their end
//!    ids, so every tetrahedron names the same edge. A tetrahedron the region touches (its
//!    centroid or a vertex selected) is bisected until it is `3 log2(factor)` bisections deep:
//!    three bisections halve its volume thrice, so its edges are about `factor` times shorter.
//!    The propagation grades the lattice around the region over a few cells. Lattice points
//!    are kept in integer coordinates (the doubled BCC ones times `2^SUB`), so that midpoints
//!    and edge lengths are exact and ties are ties.
//! 2. **Signs and cut points** as on the uniform lattice: winding numbers
//!    column by column, cut points where the surface leaves the inside along an edge.
//! 3. **Warping** as on the uniform lattice, with thresholds for bisection's edges: a point
//!    closer to a cut point on one of its edges than [`ALPHA_LONG`] (axis-aligned edges),
//!    [`ALPHA_FACE`] (face diagonals, which only bisection makes), [`ALPHA_SHORT`] (the body
//!    diagonals of BCC tetrahedra) or [`ALPHA_SHORT_BISECTED`] (those of the others) times the
//!    edge length, and than [`ALPHA_CAP`] times its shortest lattice edge (where the lattice
//!    grades, a coarser neighbour's edge is longer), moves onto it.
//! 4. **Stencils** by the signs, for any tetrahedron: none without an inside vertex, whole
//!    without an outside one, otherwise the part on the inside of its cut points in 1, 2 or 3
//!    tetrahedra. A quadrilateral on a lattice face (two inside vertices and two cut points) is
//!    split by the diagonal from the inside vertex that ranks first, a rule both tetrahedra
//!    sharing the face apply alike; the rank is one total order of the lattice points (the
//!    point farthest from its nearest cut point first, ties by id), so in a prism the first of
//!    its three inside vertices carries two diagonals and the prism splits into three
//!    tetrahedra (Dompierre et al. 1999, "How to subdivide pyramids, prisms and hexahedra into
//!    tetrahedra"). Measured: the farthest-first order gave 6.8-8.6 degrees where the order by
//!    id gave 4.6-8.4. The quadrilateral on the cut surface is split by whichever diagonal
//!    gives the larger smallest dihedral angle.
//!
//! **Quality.** The paper's proof covers the uniform lattice and its own stencils, not this
//! one: the bound here, [`super::GRADED_MIN_DIHEDRAL_DEG`] to [`super::GRADED_MAX_DIHEDRAL_DEG`], is measured
//! (the tests check it on analytic and real surfaces), not proven. The lattice's own
//! tetrahedra away from the surface are BCC ones (60 and 90 degrees) and their bisections.

use std::collections::HashMap;

use rayon::prelude::*;

use super::cutting::{CUT, locate_cut, winding_numbers};
use super::lattice::{Lattice, edge_key};
use super::report::{GradedReport, MeshReport, Stuffed, dihedral_angles};
use super::stencils::{compact, uncut};
use super::{ALPHA_LONG, ALPHA_SHORT, Resolution, StuffingError, TetMeshOut, cancelled};
#[cfg(test)]
use super::{GRADED_MAX_DIHEDRAL_DEG, GRADED_MIN_DIHEDRAL_DEG};
use crate::Surface;
use crate::geometry::tet_signed_volume;
use crate::inside::InsideTest;
use crate::progress::{Progress, Stage};
use crate::spatial::TriangleGrid;

/// Bits of resolution below the doubled BCC coordinates: room for 16 halvings of an edge.
const SUB: u32 = 16;

/// Warping threshold on the face-diagonal edges bisection makes (the lattice's own edges are
/// axis-aligned, [`ALPHA_LONG`], or body diagonals, [`ALPHA_SHORT`]), as a fraction of their
/// length. Measured: 0.41 (as short edges) let two points of one tetrahedron move onto each
/// other (dihedral angles of 1.2 degrees on a white-matter surface at factor 8); 0.1-0.25 give
/// the same angles as 0.2.
pub const ALPHA_FACE: f64 = 0.2;

/// Warping threshold on the body diagonals of the tetrahedra bisection makes (those that are
/// not BCC ones). Measured: with [`ALPHA_SHORT`] three points of one such tetrahedron moved
/// onto one plane (3.1 degrees on a pial surface at factor 4); 0.3 gave 4.6 there, 0.25 the same
/// and worse elsewhere.
pub const ALPHA_SHORT_BISECTED: f64 = 0.3;

/// No point moves further than this times its shortest lattice edge. Measured on the white and
/// pial surfaces at factors 4 and 8 (smallest dihedral angle): no cap 1.2-3.0 degrees, 0.41
/// 2.9-5.8, 0.5 3.1-7.7, 0.6 1.2-6.5, 0.8 0.6-3.0.
pub const ALPHA_CAP: f64 = 0.5;

/// The finest grading asked for: 16 times finer (12 bisections of a lattice tetrahedron).
pub const MAX_GRADING_FACTOR: u32 = 16;

/// Where and how much finer to mesh ([`mesh_graded`]).
pub struct Grading<'a> {
    /// How many times finer the lattice is in the region: 2, 4, 8 or 16.
    pub factor: u32,
    /// The region: whether a point (the surface's unit) is in it.
    pub region: &'a (dyn Fn([f64; 3]) -> bool + Sync),
}

/// The lattice, graded: points in integer coordinates and conforming tetrahedra.
struct Graded {
    /// Integer coordinates: the doubled BCC ones times `2^SUB`.
    coords: Vec<[i64; 3]>,
    /// Positively oriented tetrahedra.
    tets: Vec<[u32; 4]>,
}

/// The six edges of a tetrahedron, by corner.
const EDGES: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];

fn len2(a: [i64; 3], b: [i64; 3]) -> i128 {
    (0..3).map(|k| ((a[k] - b[k]) as i128).pow(2)).sum()
}

/// A lattice under conforming longest-edge bisection: its points, every tetrahedron made (the
/// split ones no longer alive) with its bisection depth, and the live ones around each edge.
struct Bisection {
    coords: Vec<[i64; 3]>,
    tets: Vec<[u32; 4]>,
    depth: Vec<u8>,
    alive: Vec<bool>,
    /// The live tetrahedra around each edge.
    around: HashMap<u64, Vec<u32>>,
}

impl Bisection {
    fn new(coords: Vec<[i64; 3]>, tets: Vec<[u32; 4]>) -> Self {
        let mut around: HashMap<u64, Vec<u32>> = HashMap::with_capacity(tets.len() * 7 / 6 + 16);
        for (i, t) in tets.iter().enumerate() {
            for (a, b) in EDGES {
                around.entry(edge_key(t[a], t[b])).or_default().push(i as u32);
            }
        }
        let n = tets.len();
        Self { coords, tets, depth: vec![0; n], alive: vec![true; n], around }
    }

    /// The longest edge of tetrahedron `t` (ties by the larger key), as its key and ends.
    fn longest(&self, t: u32) -> (u64, u32, u32) {
        let v = self.tets[t as usize];
        EDGES
            .iter()
            .map(|&(a, b)| {
                let (p, q) = (v[a], v[b]);
                (len2(self.coords[p as usize], self.coords[q as usize]), edge_key(p, q), p, q)
            })
            .max_by_key(|e| (e.0, e.1))
            .map(|e| (e.1, e.2, e.3))
            .expect("six edges")
    }

    /// Bisects `t`, and whatever the propagation path needs first.
    fn refine(&mut self, t: u32) -> Result<(), StuffingError> {
        let mut path = vec![t];
        while let Some(&u) = path.last() {
            if !self.alive[u as usize] {
                path.pop();
                continue;
            }
            let (key, a, b) = self.longest(u);
            let ring = self.around.get(&key).cloned().unwrap_or_default();
            if let Some(&w) = ring.iter().find(|&&w| self.longest(w).0 != key) {
                path.push(w);
                continue;
            }
            self.bisect(key, a, b, &ring)?;
            path.pop();
        }
        Ok(())
    }

    /// Splits every tetrahedron of `ring` (all of those around edge `a`-`b`) at its midpoint.
    fn bisect(&mut self, key: u64, a: u32, b: u32, ring: &[u32]) -> Result<(), StuffingError> {
        // Every tetrahedron around the edge splits at once, so the edge is gone after and its
        // midpoint is made once.
        let (ca, cb) = (self.coords[a as usize], self.coords[b as usize]);
        let sum = [0, 1, 2].map(|k| ca[k] + cb[k]);
        if sum.iter().any(|s| s % 2 != 0) {
            // Past 16 halvings of one edge: more than MAX_GRADING_FACTOR allows.
            return Err(StuffingError::BadGrading { factor: 0 });
        }
        let m = self.coords.len() as u32;
        self.coords.push(sum.map(|s| s / 2));
        for &t in ring {
            let v = self.tets[t as usize];
            self.alive[t as usize] = false;
            for (i, j) in EDGES {
                if let Some(list) = self.around.get_mut(&edge_key(v[i], v[j])) {
                    list.retain(|&x| x != t);
                }
            }
            let (i, j) = (v.iter().position(|&x| x == a), v.iter().position(|&x| x == b));
            let (Some(i), Some(j)) = (i, j) else { continue };
            let d = self.depth[t as usize] + 1;
            for replace in [i, j] {
                let mut c = v;
                c[replace] = m;
                let id = self.tets.len() as u32;
                self.tets.push(c);
                self.depth.push(d);
                self.alive.push(true);
                for (p, q) in EDGES {
                    self.around.entry(edge_key(c[p], c[q])).or_default().push(id);
                }
            }
        }
        self.around.remove(&key);
        Ok(())
    }
}

/// The uniform lattice's tetrahedra (two adjacent cell centres and an edge of their shared
/// face), positively oriented, that `keep` keeps.
fn lattice_tets(lattice: &Lattice, keep: impl Fn([u32; 4]) -> bool + Sync) -> Vec<[u32; 4]> {
    (0..lattice.n[2])
        .into_par_iter()
        .flat_map_iter(|k| {
            let mut out = Vec::new();
            lattice.slab_tets(k, |_, mut t| {
                let p = t.map(|x| lattice.position(lattice.coord(x)));
                if tet_signed_volume(p) < 0.0 {
                    t.swap(2, 3);
                }
                if keep(t) {
                    out.push(t);
                }
            });
            out
        })
        .collect()
}

/// Winding numbers at `points` (ascending by x, y, z in integer coordinates), one vertical
/// column at a time.
fn column_windings(points: &[([i64; 3], [f64; 3])], inside: &InsideTest) -> Vec<i32> {
    let columns: Vec<&[([i64; 3], [f64; 3])]> = points.chunk_by(|a, b| a.0[0] == b.0[0] && a.0[1] == b.0[1]).collect();
    columns
        .par_iter()
        .map_init(Vec::new, |crossings, col| {
            let zs: Vec<f64> = col.iter().map(|p| p.1[2]).collect();
            let mut w = vec![0; zs.len()];
            inside.column(col[0].1[0], col[0].1[1], &zs, &mut w, crossings);
            w
        })
        .flatten_iter()
        .collect()
}

/// Meshes the inside of `surface` as [`super::mesh_with`] does, on a lattice `grading.factor`
/// times finer in the grading's region (the resolution gives the coarse lattice: a target node
/// count is that of the uniform mesh); see the [module](self) docs.
pub fn mesh_graded(
    surface: &Surface,
    resolution: Resolution,
    grading: &Grading,
    progress: &dyn Progress,
) -> Result<(TetMeshOut, MeshReport), StuffingError> {
    let f = grading.factor;
    if !(2..=MAX_GRADING_FACTOR).contains(&f) || !f.is_power_of_two() {
        return Err(StuffingError::BadGrading { factor: f });
    }
    let (inside, volume, h) = super::prepare(surface, resolution, progress)?;
    let lattice = Lattice::new(surface, h)?;
    let coarse_winding = winding_numbers(&lattice, &inside, progress)?;
    let position = |c: [i64; 3]| {
        let s = 0.5 * h / (1u64 << SUB) as f64;
        [0, 1, 2].map(|k| lattice.origin[k] + c[k] as f64 * s)
    };
    let in_region = |t: [u32; 4], coords: &[[i64; 3]]| {
        let p = t.map(|v| position(coords[v as usize]));
        let c = [0, 1, 2].map(|k| 0.25 * (p[0][k] + p[1][k] + p[2][k] + p[3][k]));
        (grading.region)(c) || p.iter().any(|&q| (grading.region)(q))
    };

    // 1. The lattice, graded.
    progress.update("grading the lattice", 0.0);
    let coords: Vec<[i64; 3]> = (0..lattice.total() as u32).map(|v| lattice.coord(v).map(|x| x << SUB)).collect();
    let start = lattice_tets(&lattice, |t| t.iter().any(|&v| coarse_winding[v as usize] != 0) || in_region(t, &coords));
    let depth = 3 * f.trailing_zeros() as u8;
    let mut bis = Bisection::new(coords, start);
    loop {
        let marked: Vec<u32> = (0..bis.tets.len() as u32)
            .into_par_iter()
            .filter(|&t| {
                bis.alive[t as usize] && bis.depth[t as usize] < depth && in_region(bis.tets[t as usize], &bis.coords)
            })
            .collect();
        if marked.is_empty() {
            break;
        }
        for t in marked {
            if bis.alive[t as usize] {
                bis.refine(t)?;
            }
        }
        if progress.cancelled() {
            return Err(StuffingError::Cancelled);
        }
    }
    let graded = Graded {
        tets: bis.tets.iter().zip(&bis.alive).filter(|(_, a)| **a).map(|(t, _)| *t).collect(),
        coords: bis.coords,
    };
    drop(bis.around);

    // 2. Signs: the coarse points' winding numbers, the new points' by columns.
    let coarse = lattice.total();
    let mut fresh: Vec<(u32, [i64; 3])> =
        (coarse as u32..graded.coords.len() as u32).map(|v| (v, graded.coords[v as usize])).collect();
    fresh.par_sort_unstable_by_key(|p| (p.1[0], p.1[1], p.1[2]));
    let points: Vec<([i64; 3], [f64; 3])> = fresh.iter().map(|p| (p.1, position(p.1))).collect();
    let fresh_winding = column_windings(&points, &inside);
    let mut winding = coarse_winding;
    winding.resize(graded.coords.len(), 0);
    for (p, w) in fresh.iter().zip(fresh_winding) {
        winding[p.0 as usize] = w;
    }
    if progress.cancelled() {
        return Err(StuffingError::Cancelled);
    }
    let stuffer = GradedStuffer::new(surface, &inside, graded, winding, position, h / f as f64, progress)?;
    let out = stuffer.stencils(progress)?;
    let stuffed = Stuffed {
        inside: &inside,
        spacing: h,
        cut_points: stuffer.live_cuts(),
        warped: stuffer.warped.len(),
        region: Some(grading.region),
    };
    let (out, mut report) = super::finish(out, surface, volume, &stuffed, progress)?;
    let volumes = report.graded.take().unwrap_or_default();
    report.graded = Some(GradedReport {
        region_volume: volumes.region_volume,
        region_volume_outside: volumes.region_volume_outside,
        region_volume_missing: volumes.region_volume_missing,
        ..region_report(&out, surface, grading, h)
    });
    Ok((out, report))
}

/// The fidelity figures of the grading's region.
fn region_report(m: &TetMeshOut, surface: &Surface, grading: &Grading, h: f64) -> GradedReport {
    let region_tets = m
        .tets
        .par_iter()
        .filter(|t| {
            let p = t.map(|v| m.nodes[v as usize]);
            (grading.region)([0, 1, 2].map(|k| 0.25 * (p[0][k] + p[1][k] + p[2][k] + p[3][k])))
        })
        .count();
    let mut used = vec![false; surface.vertices.len()];
    surface.triangles.iter().flatten().for_each(|&v| used[v as usize] = true);
    let points: Vec<[f64; 3]> =
        surface.vertices.iter().zip(&used).filter(|(p, u)| **u && (grading.region)(**p)).map(|(p, _)| *p).collect();
    let boundary = Surface { vertices: m.nodes.clone(), triangles: super::boundary_faces(m) };
    let d = if points.is_empty() { Vec::new() } else { boundary.distances(&points) };
    GradedReport {
        factor: grading.factor,
        fine_spacing: h / grading.factor as f64,
        region_tets,
        region_surface_vertices: points.len(),
        region_surface_to_boundary_max: d.iter().fold(0.0f64, |a, &b| a.max(b)),
        region_surface_to_boundary_mean: d.iter().sum::<f64>() / d.len().max(1) as f64,
        ..Default::default()
    }
}

/// The graded lattice with its signs, cut points and warped points.
struct GradedStuffer<'a> {
    inside: &'a InsideTest,
    lattice: Graded,
    /// Where each lattice point lies (before warping).
    positions: Vec<[f64; 3]>,
    sign: Vec<i8>,
    cut_keys: Vec<u64>,
    cut_points: Vec<[f64; 3]>,
    alive: Vec<bool>,
    warped: Vec<(u32, [f64; 3])>,
    /// The order in which + vertices carry quadrilateral diagonals: the point farthest from
    /// its nearest live cut point first (ties by id).
    rank: Vec<u32>,
}

impl<'a> GradedStuffer<'a> {
    fn new(
        surface: &Surface,
        inside: &'a InsideTest,
        lattice: Graded,
        winding: Vec<i32>,
        position: impl Fn([i64; 3]) -> [f64; 3] + Sync,
        bin: f64,
        progress: &dyn Progress,
    ) -> Result<Self, StuffingError> {
        let positions: Vec<[f64; 3]> = lattice.coords.par_iter().map(|&c| position(c)).collect();
        let mut sign: Vec<i8> = winding.iter().map(|&w| if w != 0 { 1 } else { -1 }).collect();
        // Cut edges: from an inside end to an outside one, (key, inside end, outside end).
        let mut cuts: Vec<(u64, u32, u32)> = lattice
            .tets
            .par_iter()
            .flat_map_iter(|t| {
                let winding = &winding;
                EDGES.iter().filter_map(move |&(i, j)| {
                    let (a, b) = (t[i], t[j]);
                    match (winding[a as usize] != 0, winding[b as usize] != 0) {
                        (true, false) => Some((edge_key(a, b), a, b)),
                        (false, true) => Some((edge_key(a, b), b, a)),
                        _ => None,
                    }
                })
            })
            .collect();
        cuts.par_sort_unstable_by_key(|c| c.0);
        cuts.dedup_by_key(|c| c.0);
        let tris = surface.triangles.iter().map(|t| t.map(|i| surface.vertices[i as usize])).collect();
        let grid = TriangleGrid::new(tris, bin);
        let stage = Stage::new(progress, "cut points", cuts.len());
        let cut_points: Vec<[f64; 3]> = cuts
            .par_iter()
            .map_init(Vec::new, |crossings, &(_, a, b)| {
                let q = locate_cut(
                    &grid,
                    inside,
                    winding[a as usize],
                    positions[a as usize],
                    positions[b as usize],
                    crossings,
                );
                stage.tick(1).then_some(q).ok_or_else(cancelled)
            })
            .collect::<Result<_, _>>()?;
        stage.finish().then_some(()).ok_or_else(cancelled)?;
        let cut_keys: Vec<u64> = cuts.iter().map(|c| c.0).collect();
        let mut alive = vec![true; cuts.len()];

        // 3. Warping, in id order: each end of a cut edge, against the live cut points on its
        // cut edges.
        // Cut edges of a tetrahedron that is not a BCC one (bisection's shapes).
        let mut bisected = vec![false; cuts.len()];
        for t in &lattice.tets {
            let axis_edges = EDGES
                .iter()
                .filter(|&&(i, j)| {
                    let (a, b) = (lattice.coords[t[i] as usize], lattice.coords[t[j] as usize]);
                    (0..3).filter(|&k| a[k] != b[k]).count() == 1
                })
                .count();
            let faces = EDGES.iter().any(|&(i, j)| {
                let (a, b) = (lattice.coords[t[i] as usize], lattice.coords[t[j] as usize]);
                (0..3).filter(|&k| a[k] != b[k]).count() == 2
            });
            if axis_edges != 2 || faces {
                for (i, j) in EDGES {
                    if let Ok(e) = cut_keys.binary_search(&edge_key(t[i], t[j])) {
                        bisected[e] = true;
                    }
                }
            }
        }
        let mut incident: Vec<(u32, u32)> =
            cuts.iter().enumerate().flat_map(|(e, c)| [(c.1, e as u32), (c.2, e as u32)]).collect();
        incident.par_sort_unstable();
        // Each point's shortest lattice edge: no point moves further than ALPHA_CAP times it,
        // where a longer edge of a coarser neighbour would let it.
        let mut shortest = vec![f64::INFINITY; positions.len()];
        for t in &lattice.tets {
            for (i, j) in EDGES {
                let l = crate::geometry::norm(crate::geometry::sub(positions[t[i] as usize], positions[t[j] as usize]));
                for v in [t[i], t[j]] {
                    shortest[v as usize] = shortest[v as usize].min(l);
                }
            }
        }
        let stage = Stage::new(progress, "warping", incident.len());
        let mut warped = Vec::new();
        for run in incident.chunk_by(|a, b| a.0 == b.0) {
            let v = run[0].0;
            let p = positions[v as usize];
            let mut best: Option<(f64, usize)> = None;
            for &(_, e) in run {
                let e = e as usize;
                if !alive[e] {
                    continue;
                }
                let (a, b) = (cuts[e].1, cuts[e].2);
                let (ca, cb) = (lattice.coords[a as usize], lattice.coords[b as usize]);
                let axes = (0..3).filter(|&k| ca[k] != cb[k]).count();
                let length = crate::geometry::norm(crate::geometry::sub(positions[a as usize], positions[b as usize]));
                let alpha = match (axes, bisected[e]) {
                    (1, _) => ALPHA_LONG,
                    (2, _) => ALPHA_FACE,
                    (_, false) => ALPHA_SHORT,
                    (_, true) => ALPHA_SHORT_BISECTED,
                };
                let d = crate::geometry::norm(crate::geometry::sub(cut_points[e], p));
                if d < (alpha * length).min(ALPHA_CAP * shortest[v as usize]) && best.is_none_or(|x| d < x.0) {
                    best = Some((d, e));
                }
            }
            if let Some((_, e)) = best {
                sign[v as usize] = 0;
                warped.push((v, cut_points[e]));
                for &(_, e) in run {
                    alive[e as usize] = false;
                }
            }
            if !stage.tick(run.len()) {
                return Err(StuffingError::Cancelled);
            }
        }
        stage.finish().then_some(()).ok_or_else(cancelled)?;
        let mut near = vec![f64::INFINITY; positions.len()];
        for &(v, e) in &incident {
            if alive[e as usize] {
                let d = crate::geometry::norm(crate::geometry::sub(cut_points[e as usize], positions[v as usize]));
                near[v as usize] = near[v as usize].min(d);
            }
        }
        let mut order: Vec<u32> = (0..positions.len() as u32).collect();
        order.par_sort_unstable_by(|&a, &b| near[b as usize].total_cmp(&near[a as usize]).then(a.cmp(&b)));
        let mut rank = vec![0u32; positions.len()];
        for (r, &v) in order.iter().enumerate() {
            rank[v as usize] = r as u32;
        }
        Ok(Self { inside, lattice, positions, sign, cut_keys, cut_points, alive, warped, rank })
    }

    fn live_cuts(&self) -> usize {
        self.alive.iter().filter(|&&a| a).count()
    }

    fn cut(&self, a: u32, b: u32) -> u32 {
        let e = self.cut_keys.binary_search(&edge_key(a, b)).expect("a cut point on every edge from + to -");
        debug_assert!(self.alive[e]);
        CUT | e as u32
    }

    fn lattice_position(&self, v: u32) -> [f64; 3] {
        if self.sign[v as usize] == 0 {
            let w = self.warped.binary_search_by_key(&v, |w| w.0).expect("warped points are listed");
            self.warped[w].1
        } else {
            self.positions[v as usize]
        }
    }

    fn position(&self, r: u32) -> [f64; 3] {
        if r & CUT != 0 { self.cut_points[(r & !CUT) as usize] } else { self.lattice_position(r) }
    }

    /// Stage 4: every lattice tetrahedron's stencil, compacted and oriented.
    fn stencils(&self, progress: &dyn Progress) -> Result<TetMeshOut, StuffingError> {
        const CHUNK: usize = 8192;
        let stage = Stage::new(progress, "stencils", self.lattice.tets.len());
        let parts: Vec<Vec<[u32; 4]>> = self
            .lattice
            .tets
            .par_chunks(CHUNK)
            .map(|chunk| {
                let mut out = Vec::new();
                for &t in chunk {
                    self.fill(t, &mut out);
                }
                stage.tick(chunk.len()).then_some(out).ok_or_else(cancelled)
            })
            .collect::<Result<_, _>>()?;
        stage.finish().then_some(()).ok_or_else(cancelled)?;
        Ok(compact(parts, self.lattice.coords.len(), self.cut_points.len(), |r| self.position(r)))
    }

    /// The smallest dihedral angle of node references `t`.
    fn worst_angle(&self, t: [u32; 4]) -> f64 {
        let d = dihedral_angles(t.map(|r| self.position(r)));
        d.iter().fold(180.0f64, |a, &b| a.min(b)).min(180.0 - d.iter().fold(0.0f64, |a, &b| a.max(b)))
    }

    /// The stencil of lattice tetrahedron `v`: pushes node references.
    fn fill(&self, v: [u32; 4], out: &mut Vec<[u32; 4]>) {
        let s = v.map(|x| self.sign[x as usize]);
        if let Some(keep) = uncut(s, || v.map(|x| self.lattice_position(x)), self.inside) {
            if keep {
                out.push(v);
            }
            return;
        }
        let np = s.iter().filter(|&&x| x > 0).count();
        let nn = s.iter().filter(|&&x| x < 0).count();
        // The + vertices in rank order, the - and 0 ones.
        let mut plus: Vec<u32> = (0..4).filter(|&i| s[i] > 0).map(|i| v[i]).collect();
        plus.sort_unstable_by_key(|&x| self.rank[x as usize]);
        let minus: Vec<u32> = (0..4).filter(|&i| s[i] < 0).map(|i| v[i]).collect();
        let zero: Vec<u32> = (0..4).filter(|&i| s[i] == 0).map(|i| v[i]).collect();
        let cut = |p: u32, n: u32| self.cut(p, n);
        match (np, nn) {
            (1, _) => {
                let p = plus[0];
                out.push(v.map(|x| if self.sign[x as usize] < 0 { cut(p, x) } else { x }));
            }
            (3, _) => {
                // A prism between the + face and the three cut points; `a`, the smallest id,
                // carries the diagonals of both its quadrilaterals, `b` that of the third.
                let (a, b, c, n) = (plus[0], plus[1], plus[2], minus[0]);
                let (ca, cb, cc) = (cut(a, n), cut(b, n), cut(c, n));
                out.push([a, b, c, cc]);
                out.push([a, b, cb, cc]);
                out.push([a, ca, cb, cc]);
            }
            (2, 2) => {
                // A prism along the + edge: the tetrahedron from `a` (the smaller id) to `b`'s
                // cut triangle, and a pyramid from `a` over the quadrilateral on the cut
                // surface, split by the diagonal that gives the better angles.
                let (a, b, n1, n2) = (plus[0], plus[1], minus[0], minus[1]);
                let (a1, a2, b1, b2) = (cut(a, n1), cut(a, n2), cut(b, n1), cut(b, n2));
                out.push([a, b, b1, b2]);
                let one = [[a, a1, a2, b2], [a, a1, b2, b1]];
                let two = [[a, a1, a2, b1], [a, a2, b2, b1]];
                let worst = |pair: &[[u32; 4]; 2]| self.worst_angle(pair[0]).min(self.worst_angle(pair[1]));
                out.extend(if worst(&one) >= worst(&two) { one } else { two });
            }
            _ => {
                // (2, 1): a pyramid from the 0 over the quadrilateral on the face of the + edge
                // and the -, split from `a`.
                let (a, b, z, n) = (plus[0], plus[1], zero[0], minus[0]);
                let (ca, cb) = (cut(a, n), cut(b, n));
                out.push([z, a, b, cb]);
                out.push([z, a, cb, ca]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{norm, sub};
    use crate::progress::NoProgress;
    use crate::stuffing::sorted_faces;
    use crate::stuffing::tests::sphere;

    /// Every face is shared by at most two tetrahedra, and every boundary edge by exactly two
    /// boundary faces: the mesh is conforming, its boundary closed.
    fn assert_conforming(m: &TetMeshOut) {
        let faces = sorted_faces(&m.tets);
        let mut boundary = Vec::new();
        for run in faces.chunk_by(|a, b| a == b) {
            assert!(run.len() <= 2, "face {:?} in {} tetrahedra", run[0], run.len());
            if run.len() == 1 {
                boundary.push(run[0]);
            }
        }
        let mut edges: Vec<u64> = boundary
            .iter()
            .flat_map(|f| [(f[0], f[1]), (f[0], f[2]), (f[1], f[2])])
            .map(|(a, b)| edge_key(a, b))
            .collect();
        edges.sort_unstable();
        for run in edges.chunk_by(|a, b| a == b) {
            assert!(run.len() % 2 == 0, "boundary edge {:x} in {} boundary faces", run[0], run.len());
        }
    }

    /// Mean edge length of the tetrahedra whose centroid `pick` selects.
    fn mean_edge(m: &TetMeshOut, pick: impl Fn([f64; 3]) -> bool) -> f64 {
        let (mut sum, mut n) = (0.0, 0usize);
        for t in &m.tets {
            let p = t.map(|v| m.nodes[v as usize]);
            let c = [0, 1, 2].map(|k| 0.25 * (p[0][k] + p[1][k] + p[2][k] + p[3][k]));
            if pick(c) {
                for (a, b) in EDGES {
                    sum += norm(sub(p[a], p[b]));
                    n += 1;
                }
            }
        }
        sum / n.max(1) as f64
    }

    #[test]
    fn a_sphere_graded_toward_a_cap_is_conforming_finer_there_and_within_the_bound() {
        let s = sphere(1.0, 64, 128);
        let region = |p: [f64; 3]| p[0] > 0.5;
        let h = 0.2;
        let (uniform, ur) = super::super::mesh(&s, Resolution::Spacing(h)).expect("uniform");
        let coarse = mean_edge(&uniform, |_| true);
        for factor in [2, 4] {
            let grading = Grading { factor, region: &region };
            let (m, r) = mesh_graded(&s, Resolution::Spacing(h), &grading, &NoProgress).expect("graded");
            println!(
                "factor {factor}: {} nodes, {:.2}x the uniform {}\n{r}",
                m.nodes.len(),
                m.nodes.len() as f64 / uniform.nodes.len() as f64,
                uniform.nodes.len()
            );
            assert!(m.tets.iter().all(|t| tet_signed_volume(t.map(|v| m.nodes[v as usize])) > 0.0));
            assert_conforming(&m);
            assert!(
                r.min_dihedral_deg >= GRADED_MIN_DIHEDRAL_DEG && r.max_dihedral_deg <= GRADED_MAX_DIHEDRAL_DEG,
                "{r}"
            );
            // Finer by the factor inside the region, the coarse lattice's away from it.
            let (fine, far) = (mean_edge(&m, |c| c[0] > 0.6), mean_edge(&m, |c| c[0] < 0.0));
            println!("mean edge {fine:.4} in the region, {far:.4} away ({coarse:.4} uniform)");
            assert!((coarse / fine / factor as f64 - 1.0).abs() < 0.1, "{fine} in the region against {coarse}");
            assert!((far / coarse - 1.0).abs() < 0.02, "{far} away against {coarse}");
            // The boundary interpolates the surface, and the region's surface is closer to it.
            assert!(r.boundary_to_surface_max < 1e-9 && r.pinch_tets == 0, "{r}");
            assert!((r.volume / r.surface_volume - 1.0).abs() < 0.01, "{r}");
            let g = r.graded.as_ref().expect("graded figures");
            assert_eq!((g.factor, g.fine_spacing), (factor, h / factor as f64));
            assert!(g.region_surface_to_boundary_max < 0.05 * g.fine_spacing, "{g:?}");
            assert!(
                g.region_surface_to_boundary_max < ur.surface_to_boundary_max / factor as f64,
                "{g:?} against {ur}"
            );
            // The region's volume figures: the cap x > 0.5 of the unit ball (5 pi / 24), what
            // the mesh adds and misses there a part of the whole mesh's, and less of the cap's
            // volume than the whole mesh's of the ball.
            let cap = 5.0 * std::f64::consts::PI / 24.0;
            assert!((g.region_volume / cap - 1.0).abs() < 0.01, "{g:?}");
            assert!(
                g.region_volume_outside <= r.volume_outside && g.region_volume_missing <= r.volume_missing,
                "{g:?}"
            );
            assert!(
                g.region_volume_missing / g.region_volume < r.volume_missing / r.surface_volume,
                "{g:?} against {r}"
            );
            assert!(m.nodes.len() > uniform.nodes.len());
        }
    }

    #[test]
    fn a_factor_that_is_not_a_power_of_two_up_to_16_is_refused() {
        let s = sphere(1.0, 16, 32);
        let everywhere = |_: [f64; 3]| true;
        for factor in [0, 1, 3, 6, 32] {
            let grading = Grading { factor, region: &everywhere };
            let err = mesh_graded(&s, Resolution::Spacing(0.3), &grading, &NoProgress).expect_err("refused");
            assert_eq!(err, StuffingError::BadGrading { factor });
            assert!(err.to_string().contains("expected 2, 4, 8 or 16"), "{err}");
        }
    }

    #[test]
    fn an_empty_region_gives_the_uniform_lattice_s_mesh() {
        let s = sphere(1.0, 32, 64);
        let nowhere = |_: [f64; 3]| false;
        let (u, _) = super::super::mesh(&s, Resolution::Spacing(0.25)).expect("uniform");
        let (g, r) = mesh_graded(&s, Resolution::Spacing(0.25), &Grading { factor: 4, region: &nowhere }, &NoProgress)
            .expect("graded");
        // The same lattice and signs; only the stencils' diagonals may differ.
        assert_eq!(g.nodes.len(), u.nodes.len());
        let volume =
            |m: &TetMeshOut| m.tets.iter().map(|t| tet_signed_volume(t.map(|v| m.nodes[v as usize]))).sum::<f64>();
        assert!((volume(&g) / volume(&u) - 1.0).abs() < 1e-9, "{r}");
        assert_eq!(r.graded.as_ref().map(|g| g.region_tets), Some(0));
    }
}
