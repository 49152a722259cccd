//! What is wrong with a triangle surface, and the repairs that are safe to make automatically.
//!
//! [`check`] counts what matters before meshing the inside of a surface: duplicate vertices,
//! degenerate and repeated triangles, boundary and non-manifold edges, holes, non-manifold
//! vertices, inconsistent winding, components, orientation and self-intersections.
//! [`repair`] merges duplicates, drops degenerate and repeated triangles, makes the winding
//! consistent and outward, closes small holes and drops unreferenced vertices. It does not
//! remove self-intersections or split non-manifold edges and vertices: those need a person (or
//! a meshing method that tolerates them) and are left for [`check`] to report.
//!
//! Positions are compared with a tolerance of [`RELATIVE_TOLERANCE`] times the diagonal of the
//! bounding box. The self-intersection test is exact for the given f64 coordinates (adaptive
//! orientation predicates); pairs of triangles that share a vertex are not tested.

use std::collections::HashMap;
use std::fmt;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::Surface;

/// Positions closer than this fraction of the bounding-box diagonal are the same point; a
/// triangle whose smallest height is below it is degenerate.
pub const RELATIVE_TOLERANCE: f64 = 1e-9;

/// [`check`] stops looking for self-intersecting pairs once it has found this many.
pub const MAX_REPORTED_INTERSECTIONS: usize = 10_000;

/// [`repair`] closes holes whose boundary has at most this many edges.
pub const MAX_HOLE_EDGES: usize = 8;

/// Which way a surface faces, from the sign of its signed volume. It means something only for
/// a closed, consistently oriented surface.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Orientation {
    /// Positive signed volume: counter-clockwise seen from outside.
    Outward,
    /// Negative signed volume: the triangles face inwards.
    Inward,
    /// Zero signed volume (or no valid triangles).
    Flat,
}

/// What [`check`] found. Every count refers to the surface as given (before any repair).
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceReport {
    /// Vertices in the surface.
    pub vertices: usize,
    /// Triangles in the surface.
    pub triangles: usize,
    /// Triangles with an index out of range or a NaN/infinite corner; ignored by every other
    /// count.
    pub invalid_triangles: usize,
    /// Vertices no triangle uses.
    pub unreferenced_vertices: usize,
    /// Vertices at the same position (within the tolerance) as another, lower-numbered one:
    /// how many merging would remove.
    pub duplicate_vertices: usize,
    /// Triangles with a repeated index or (nearly) zero area.
    pub degenerate_triangles: usize,
    /// Extra copies of a triangle (same three vertices, either winding).
    pub repeated_triangles: usize,
    /// Distinct edges (triangles with a repeated index are left out of the edge counts).
    pub edges: usize,
    /// Edges used by one triangle.
    pub boundary_edges: usize,
    /// Edges used by more than two triangles.
    pub non_manifold_edges: usize,
    /// Edges used twice (or more) in the same direction: neighbouring triangles wound
    /// inconsistently.
    pub inconsistent_edges: usize,
    /// Holes: independent loops of boundary edges.
    pub holes: usize,
    /// Vertices whose triangles form more than one fan (for example two cones touching at their
    /// tips).
    pub non_manifold_vertices: usize,
    /// Connected components (triangles sharing a vertex are connected).
    pub components: usize,
    /// V - E + F over the referenced vertices (2 for one closed sphere-like surface).
    pub euler_characteristic: i64,
    /// Signed volume enclosed (valid triangles only), measured from the centre of the bounding
    /// box (for an open surface the figure depends on that choice).
    pub signed_volume: f64,
    /// Orientation from the sign of `signed_volume`.
    pub orientation: Orientation,
    /// Pairs of triangles that intersect or touch without sharing a vertex (at most
    /// [`MAX_REPORTED_INTERSECTIONS`]).
    pub self_intersections: usize,
    /// Pairs of neighbouring triangles (sharing a vertex or an edge) that also meet elsewhere:
    /// folds (at most [`MAX_REPORTED_INTERSECTIONS`]).
    pub folded_pairs: usize,
    /// Distinct triangles in either kind of pair (comparable with MeshLab's count of
    /// self-intersecting faces).
    pub self_intersecting_triangles: usize,
    /// Whether a search stopped at [`MAX_REPORTED_INTERSECTIONS`] (then there are more, and
    /// which ones were found depends on timing).
    pub self_intersections_capped: bool,
    /// Absolute tolerance used (the relative tolerance times the bounding-box diagonal).
    pub tolerance: f64,
}

impl SurfaceReport {
    /// No boundary edges (and at least one triangle).
    pub fn is_closed(&self) -> bool {
        self.boundary_edges == 0 && self.triangles > self.invalid_triangles
    }

    /// No non-manifold edges or vertices.
    pub fn is_manifold(&self) -> bool {
        self.non_manifold_edges == 0 && self.non_manifold_vertices == 0
    }

    /// Every edge used at most once in each direction.
    pub fn is_consistently_oriented(&self) -> bool {
        self.inconsistent_edges == 0
    }

    /// Ready to mesh as it is: valid, closed, manifold, consistent, outward, no duplicates,
    /// degenerate or repeated triangles, and no self-intersections.
    pub fn is_clean(&self) -> bool {
        self.invalid_triangles == 0
            && self.duplicate_vertices == 0
            && self.degenerate_triangles == 0
            && self.repeated_triangles == 0
            && self.is_closed()
            && self.is_manifold()
            && self.is_consistently_oriented()
            && self.orientation == Orientation::Outward
            && self.self_intersections == 0
            && self.folded_pairs == 0
    }
}

impl fmt::Display for SurfaceReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let yes = |b: bool| if b { "yes" } else { "no" };
        writeln!(f, "surface: {} vertices, {} triangles", self.vertices, self.triangles)?;
        if self.invalid_triangles > 0 {
            writeln!(f, "  invalid triangles (bad index or non-finite corner): {}", self.invalid_triangles)?;
        }
        writeln!(f, "  duplicate vertices:       {} (tolerance {:.3e})", self.duplicate_vertices, self.tolerance)?;
        writeln!(f, "  unreferenced vertices:    {}", self.unreferenced_vertices)?;
        writeln!(f, "  degenerate triangles:     {}", self.degenerate_triangles)?;
        writeln!(f, "  repeated triangles:       {}", self.repeated_triangles)?;
        writeln!(
            f,
            "  edges:                    {} ({} boundary, {} non-manifold, {} inconsistently oriented)",
            self.edges, self.boundary_edges, self.non_manifold_edges, self.inconsistent_edges
        )?;
        writeln!(f, "  holes (boundary loops):   {}", self.holes)?;
        writeln!(f, "  non-manifold vertices:    {}", self.non_manifold_vertices)?;
        writeln!(f, "  connected components:     {}", self.components)?;
        writeln!(f, "  Euler characteristic:     {}", self.euler_characteristic)?;
        let orientation = match self.orientation {
            Orientation::Outward => "outward",
            Orientation::Inward => "inward",
            Orientation::Flat => "flat",
        };
        let meaningful = if self.is_closed() && self.is_consistently_oriented() {
            ""
        } else {
            "; not meaningful: the surface is open or inconsistently wound"
        };
        writeln!(f, "  signed volume:            {:.6} ({orientation}{meaningful})", self.signed_volume)?;
        let at_least = if self.self_intersections_capped { "at least " } else { "" };
        writeln!(
            f,
            "  self-intersecting pairs:  {at_least}{} apart, {at_least}{} folded neighbours ({} triangles involved)",
            self.self_intersections, self.folded_pairs, self.self_intersecting_triangles
        )?;
        write!(
            f,
            "  closed: {}, manifold: {}, consistently oriented: {}, clean: {}",
            yes(self.is_closed()),
            yes(self.is_manifold()),
            yes(self.is_consistently_oriented()),
            yes(self.is_clean())
        )
    }
}

/// Counts what is wrong with a surface; see [`SurfaceReport`] for each figure. Never panics,
/// whatever the indices and coordinates.
pub fn check(surface: &Surface) -> SurfaceReport {
    let vertices = &surface.vertices;
    let n = vertices.len();
    let finite: Vec<bool> = vertices.iter().map(|p| p.iter().all(|c| c.is_finite())).collect();
    let tolerance = tolerance(vertices, &finite, RELATIVE_TOLERANCE);

    // Valid triangles (in range, finite), and among them the "topological" ones (distinct
    // indices) that take part in the edge analysis.
    let mut referenced = vec![false; n];
    let mut valid: Vec<[u32; 3]> = Vec::with_capacity(surface.triangles.len());
    for t in &surface.triangles {
        let in_range = t.iter().all(|&i| (i as usize) < n);
        if in_range {
            for &i in t {
                referenced[i as usize] = true;
            }
        }
        if in_range && t.iter().all(|&i| finite[i as usize]) {
            valid.push(*t);
        }
    }
    let invalid_triangles = surface.triangles.len() - valid.len();
    let unreferenced_vertices = referenced.iter().filter(|r| !**r).count();

    let representative = duplicate_representatives(vertices, &finite, tolerance);
    let duplicate_vertices = representative.iter().enumerate().filter(|&(i, &r)| r as usize != i).count();

    let topological: Vec<[u32; 3]> = valid.iter().copied().filter(|t| !repeats_index(t)).collect();
    let flat = topological.iter().filter(|t| is_flat(&t.map(|i| vertices[i as usize]), tolerance)).count();
    let degenerate_triangles = (valid.len() - topological.len()) + flat;

    let repeated_triangles = {
        let mut keys: Vec<[u32; 3]> = topological.iter().map(sorted).collect();
        keys.sort_unstable();
        keys.windows(2).filter(|w| w[0] == w[1]).count()
    };

    let edges = EdgeTable::new(&topological);
    let mut boundary_edges = 0;
    let mut non_manifold_edges = 0;
    let mut inconsistent_edges = 0;
    let mut boundary: Vec<[u32; 2]> = Vec::new();
    for group in edges.groups() {
        let uses = group.len();
        if uses == 1 {
            boundary_edges += 1;
            boundary.push([group[0].lo, group[0].hi]);
        } else if uses > 2 {
            non_manifold_edges += 1;
        }
        let forward = group.iter().filter(|e| e.forward).count();
        if forward > 1 || uses - forward > 1 {
            inconsistent_edges += 1;
        }
    }
    let holes = count_boundary_loops(n, &boundary);
    let non_manifold_vertices = count_non_manifold_vertices(n, &topological);

    let mut uf = UnionFind::new(n);
    let mut used = vec![false; n];
    for t in &topological {
        uf.union(t[0], t[1]);
        uf.union(t[0], t[2]);
        for &i in t {
            used[i as usize] = true;
        }
    }
    let used_count = used.iter().filter(|u| **u).count();
    let components = (0..n as u32).filter(|&i| used[i as usize] && uf.find(i) == i).count();
    let euler_characteristic = used_count as i64 - edges.count() as i64 + topological.len() as i64;

    let signed_volume = signed_volume(vertices, &valid);
    let orientation = if signed_volume > 0.0 {
        Orientation::Outward
    } else if signed_volume < 0.0 {
        Orientation::Inward
    } else {
        Orientation::Flat
    };

    let testable: Vec<[u32; 3]> =
        topological.iter().copied().filter(|t| !is_flat(&t.map(|i| vertices[i as usize]), tolerance)).collect();
    let found = self_intersections(vertices, &testable, MAX_REPORTED_INTERSECTIONS);
    let self_intersecting_triangles = {
        let mut involved: Vec<u32> = found.pairs.iter().chain(&found.folded).flat_map(|&(a, b)| [a, b]).collect();
        involved.sort_unstable();
        involved.dedup();
        involved.len()
    };

    SurfaceReport {
        vertices: n,
        triangles: surface.triangles.len(),
        invalid_triangles,
        unreferenced_vertices,
        duplicate_vertices,
        degenerate_triangles,
        repeated_triangles,
        edges: edges.count(),
        boundary_edges,
        non_manifold_edges,
        inconsistent_edges,
        holes,
        non_manifold_vertices,
        components,
        euler_characteristic,
        signed_volume,
        orientation,
        self_intersections: found.pairs.len(),
        folded_pairs: found.folded.len(),
        self_intersecting_triangles,
        self_intersections_capped: found.capped,
        tolerance,
    }
}

/// Pairs of triangles that meet where they should not, as indices into `surface.triangles`
/// (each pair `(lower, higher)`, sorted).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SelfIntersections {
    /// Pairs that share no vertex and intersect or touch.
    pub pairs: Vec<(u32, u32)>,
    /// Pairs that share a vertex or an edge and also meet elsewhere (folded neighbours).
    pub folded: Vec<(u32, u32)>,
    /// Whether either search stopped at the cap (then each list holds `cap` pairs, and which
    /// ones depends on timing).
    pub capped: bool,
}

/// Finds self-intersections (at most `cap` of each kind); see [`SelfIntersections`]. Triangles
/// that are invalid or degenerate are skipped.
pub fn self_intersecting_pairs(surface: &Surface, cap: usize) -> SelfIntersections {
    let n = surface.vertices.len();
    let finite: Vec<bool> = surface.vertices.iter().map(|p| p.iter().all(|c| c.is_finite())).collect();
    let tolerance = tolerance(&surface.vertices, &finite, RELATIVE_TOLERANCE);
    let ok = |t: &[u32; 3]| {
        t.iter().all(|&i| (i as usize) < n && finite[i as usize])
            && !repeats_index(t)
            && !is_flat(&t.map(|i| surface.vertices[i as usize]), tolerance)
    };
    let ids: Vec<u32> = (0..surface.triangles.len() as u32).filter(|&t| ok(&surface.triangles[t as usize])).collect();
    let tris: Vec<[u32; 3]> = ids.iter().map(|&t| surface.triangles[t as usize]).collect();
    let found = self_intersections(&surface.vertices, &tris, cap);
    let renumber = |list: Vec<(u32, u32)>| {
        let mut pairs: Vec<(u32, u32)> = list.into_iter().map(|(a, b)| (ids[a as usize], ids[b as usize])).collect();
        pairs.sort_unstable();
        pairs
    };
    SelfIntersections { pairs: renumber(found.pairs), folded: renumber(found.folded), capped: found.capped }
}

// ---------------------------------------------------------------------------------------------
// Repair

/// Settings for [`repair_with`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RepairOptions {
    /// Close holes whose boundary has at most this many edges.
    pub max_hole_edges: usize,
    /// Positions closer than this fraction of the bounding-box diagonal are merged.
    pub relative_tolerance: f64,
}

impl Default for RepairOptions {
    fn default() -> Self {
        Self { max_hole_edges: MAX_HOLE_EDGES, relative_tolerance: RELATIVE_TOLERANCE }
    }
}

/// What [`repair`] did, step by step.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RepairLog {
    /// Triangles dropped for an index out of range or a non-finite corner.
    pub invalid_triangles_dropped: usize,
    /// Vertices merged into an earlier vertex at the same position.
    pub vertices_merged: usize,
    /// Degenerate triangles dropped (repeated index after merging, or zero area).
    pub degenerate_triangles_dropped: usize,
    /// Extra copies of a triangle dropped.
    pub repeated_triangles_dropped: usize,
    /// Triangles flipped so that neighbours across manifold edges agree.
    pub triangles_flipped_for_consistency: usize,
    /// Manifold edges where no flip can make the neighbours agree (a non-orientable patch such
    /// as a Möbius strip); left as they are.
    pub orientation_conflicts: usize,
    /// Components flipped because their signed volume was negative.
    pub components_flipped_outward: usize,
    /// Holes closed.
    pub holes_closed: usize,
    /// Holes left open: longer than the limit, pinched, or not fillable without a degenerate
    /// triangle.
    pub holes_left_open: usize,
    /// Triangles added to close holes.
    pub triangles_added: usize,
    /// Vertices added to close holes (one at the centroid of each hole of 4 or more edges).
    pub vertices_added: usize,
    /// Vertices dropped because no triangle used them any more.
    pub unreferenced_vertices_dropped: usize,
}

impl RepairLog {
    /// Whether the repair changed nothing.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

impl fmt::Display for RepairLog {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            return write!(f, "repair: nothing to do");
        }
        write!(f, "repair:")?;
        let lines = [
            (self.invalid_triangles_dropped, "invalid triangles dropped"),
            (self.vertices_merged, "duplicate vertices merged"),
            (self.degenerate_triangles_dropped, "degenerate triangles dropped"),
            (self.repeated_triangles_dropped, "repeated triangles dropped"),
            (self.triangles_flipped_for_consistency, "triangles flipped for consistent winding"),
            (self.orientation_conflicts, "edges left inconsistent (non-orientable)"),
            (self.components_flipped_outward, "components flipped to face outward"),
            (self.holes_closed, "holes closed"),
            (self.holes_left_open, "holes left open"),
            (self.triangles_added, "triangles added"),
            (self.vertices_added, "vertices added"),
            (self.unreferenced_vertices_dropped, "unreferenced vertices dropped"),
        ];
        for (count, what) in lines {
            if count > 0 {
                write!(f, "\n  {what}: {count}")?;
            }
        }
        Ok(())
    }
}

/// Repairs a surface with the default [`RepairOptions`]; see [`repair_with`].
pub fn repair(surface: &Surface) -> (Surface, RepairLog) {
    repair_with(surface, &RepairOptions::default())
}

/// Repairs what can be repaired without judgement, in this order: drops invalid triangles;
/// merges duplicate vertices (each into the lowest-numbered vertex at its position); drops
/// degenerate and repeated triangles; makes the winding consistent in each patch connected
/// through manifold edges (breadth-first, flipping the minority); closes holes of at most
/// `max_hole_edges` edges (one triangle for three edges, otherwise a fan around a new vertex at
/// the loop's centroid); flips each connected component whose signed volume is negative (a
/// hollow object's inner wall is therefore turned outward too); drops unreferenced vertices,
/// keeping the order of the others.
pub fn repair_with(surface: &Surface, options: &RepairOptions) -> (Surface, RepairLog) {
    let mut log = RepairLog::default();
    let n = surface.vertices.len();
    let finite: Vec<bool> = surface.vertices.iter().map(|p| p.iter().all(|c| c.is_finite())).collect();
    let tol = tolerance(&surface.vertices, &finite, options.relative_tolerance);
    let mut vertices = surface.vertices.clone();

    let mut tris: Vec<[u32; 3]> = surface
        .triangles
        .iter()
        .copied()
        .filter(|t| t.iter().all(|&i| (i as usize) < n && finite[i as usize]))
        .collect();
    log.invalid_triangles_dropped = surface.triangles.len() - tris.len();

    let representative = duplicate_representatives(&vertices, &finite, tol);
    log.vertices_merged = representative.iter().enumerate().filter(|&(i, &r)| r as usize != i).count();
    for t in &mut tris {
        *t = t.map(|i| representative[i as usize]);
    }

    let before = tris.len();
    tris.retain(|t| !repeats_index(t) && !is_flat(&t.map(|i| vertices[i as usize]), tol));
    log.degenerate_triangles_dropped = before - tris.len();

    let before = tris.len();
    let mut seen = std::collections::HashSet::with_capacity(tris.len());
    tris.retain(|t| seen.insert(sorted(t)));
    log.repeated_triangles_dropped = before - tris.len();

    let (flipped, conflicts) = orient_consistently(&mut tris);
    log.triangles_flipped_for_consistency = flipped;
    log.orientation_conflicts = conflicts;

    close_holes(&mut vertices, &mut tris, options.max_hole_edges, tol, &mut log);

    log.components_flipped_outward = orient_outward(&vertices, &mut tris);

    let mut new_index = vec![u32::MAX; vertices.len()];
    for t in &tris {
        for &i in t {
            new_index[i as usize] = 0;
        }
    }
    let mut kept = Vec::with_capacity(vertices.len());
    for (i, p) in vertices.iter().enumerate() {
        if new_index[i] == 0 {
            new_index[i] = kept.len() as u32;
            kept.push(*p);
        }
    }
    log.unreferenced_vertices_dropped = vertices.len() - kept.len();
    for t in &mut tris {
        *t = t.map(|i| new_index[i as usize]);
    }
    (Surface { vertices: kept, triangles: tris }, log)
}

/// Flips triangles so that every manifold edge is used once in each direction where possible.
/// Returns (triangles flipped, conflicting edges).
fn orient_consistently(tris: &mut [[u32; 3]]) -> (usize, usize) {
    let edges = EdgeTable::new(tris);
    // Neighbours across manifold edges, and whether they use the edge in the same direction.
    let mut degree = vec![0u32; tris.len() + 1];
    for g in edges.groups() {
        if g.len() == 2 {
            degree[g[0].tri as usize + 1] += 1;
            degree[g[1].tri as usize + 1] += 1;
        }
    }
    for i in 0..tris.len() {
        degree[i + 1] += degree[i];
    }
    let start = degree;
    let mut fill = start.clone();
    let mut adjacency = vec![(0u32, false); start[tris.len()] as usize];
    for g in edges.groups() {
        if g.len() == 2 {
            let same = g[0].forward == g[1].forward;
            for (a, b) in [(g[0].tri, g[1].tri), (g[1].tri, g[0].tri)] {
                adjacency[fill[a as usize] as usize] = (b, same);
                fill[a as usize] += 1;
            }
        }
    }
    let mut flip = vec![false; tris.len()];
    let mut visited = vec![false; tris.len()];
    let mut conflicts = 0;
    let mut queue = std::collections::VecDeque::new();
    let mut patch = Vec::new();
    for seed in 0..tris.len() {
        if visited[seed] {
            continue;
        }
        visited[seed] = true;
        patch.clear();
        queue.push_back(seed);
        while let Some(t) = queue.pop_front() {
            patch.push(t);
            for &(u, same) in &adjacency[start[t] as usize..start[t + 1] as usize] {
                let u = u as usize;
                let wanted = flip[t] ^ same;
                if !visited[u] {
                    visited[u] = true;
                    flip[u] = wanted;
                    queue.push_back(u);
                } else if flip[u] != wanted && t < u {
                    conflicts += 1;
                }
            }
        }
        // Keep the majority's winding.
        let flipped = patch.iter().filter(|&&t| flip[t]).count();
        if 2 * flipped > patch.len() {
            for &t in &patch {
                flip[t] = !flip[t];
            }
        }
    }
    let mut count = 0;
    for (t, f) in tris.iter_mut().zip(&flip) {
        if *f {
            t.swap(1, 2);
            count += 1;
        }
    }
    (count, conflicts)
}

/// Closes boundary loops of at most `max_edges` edges (after the winding is consistent, so each
/// boundary edge has a direction from its triangle).
fn close_holes(
    vertices: &mut Vec<[f64; 3]>,
    tris: &mut Vec<[u32; 3]>,
    max_edges: usize,
    tol: f64,
    log: &mut RepairLog,
) {
    let edges = EdgeTable::new(tris);
    // Boundary half-edges, directed as their triangle uses them.
    let mut half: Vec<[u32; 2]> = edges
        .groups()
        .filter(|g| g.len() == 1)
        .map(|g| if g[0].forward { [g[0].lo, g[0].hi] } else { [g[0].hi, g[0].lo] })
        .collect();
    if half.is_empty() {
        return;
    }
    half.sort_unstable();
    let out_of = |v: u32| {
        let lo = half.partition_point(|e| e[0] < v);
        let hi = half.partition_point(|e| e[0] <= v);
        lo..hi
    };
    let mut used = vec![false; half.len()];
    let mut new_tris = Vec::new();
    for first in 0..half.len() {
        if used[first] {
            continue;
        }
        used[first] = true;
        let start = half[first][0];
        let mut ring = vec![start];
        let mut cur = half[first][1];
        let mut simple = true;
        while cur != start {
            let outs = out_of(cur);
            if outs.len() != 1 || used[outs.start] {
                simple = false;
                // Use up whatever is left of this chain so that it is counted once.
                for e in outs {
                    used[e] = true;
                }
                break;
            }
            used[outs.start] = true;
            ring.push(cur);
            cur = half[outs.start][1];
        }
        if !simple || ring.len() > max_edges || ring.len() < 3 {
            log.holes_left_open += 1;
            continue;
        }
        // The existing triangles use ring[i] -> ring[i+1]; the patch uses the reverse.
        let k = ring.len();
        let mut patch: Vec<[u32; 3]> = Vec::new();
        let mut extra = None;
        if k == 3 {
            patch.push([ring[2], ring[1], ring[0]]);
        } else {
            let mut c = [0.0; 3];
            for &v in &ring {
                for (a, b) in c.iter_mut().zip(vertices[v as usize]) {
                    *a += b / k as f64;
                }
            }
            let m = vertices.len() as u32;
            extra = Some(c);
            for i in 0..k {
                patch.push([ring[(i + 1) % k], ring[i], m]);
            }
        }
        let new_vertex = vertices.len() as u32;
        let position = |i: u32| match extra {
            Some(c) if i == new_vertex => c,
            _ => vertices[i as usize],
        };
        if patch.iter().any(|t| is_flat(&t.map(position), tol)) {
            log.holes_left_open += 1;
            continue;
        }
        if let Some(c) = extra {
            vertices.push(c);
            log.vertices_added += 1;
        }
        log.holes_closed += 1;
        log.triangles_added += patch.len();
        new_tris.extend(patch);
    }
    tris.extend(new_tris);
}

/// Flips every connected component whose signed volume is negative; returns how many.
fn orient_outward(vertices: &[[f64; 3]], tris: &mut [[u32; 3]]) -> usize {
    let mut uf = UnionFind::new(vertices.len());
    for t in tris.iter() {
        uf.union(t[0], t[1]);
        uf.union(t[0], t[2]);
    }
    // Measured from a vertex of the component (its root): exact for a closed component wherever
    // it is, and without the cancellation of measuring from a far-away origin.
    let mut volume: HashMap<u32, f64> = HashMap::new();
    for t in tris.iter() {
        let root = uf.find(t[0]);
        *volume.entry(root).or_default() += tet_volume(&t.map(|i| vertices[i as usize]), vertices[root as usize]);
    }
    for t in tris.iter_mut() {
        if volume.get(&uf.find(t[0])).is_some_and(|v| *v < 0.0) {
            t.swap(1, 2);
        }
    }
    volume.values().filter(|v| **v < 0.0).count()
}

// ---------------------------------------------------------------------------------------------
// Shared pieces

fn repeats_index(t: &[u32; 3]) -> bool {
    t[0] == t[1] || t[1] == t[2] || t[0] == t[2]
}

fn sorted(t: &[u32; 3]) -> [u32; 3] {
    let mut s = *t;
    s.sort_unstable();
    s
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn norm2(a: [f64; 3]) -> f64 {
    a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
}

/// Smallest height of the triangle at or below `tol` (which covers zero-length edges).
fn is_flat(p: &[[f64; 3]; 3], tol: f64) -> bool {
    let longest2 = norm2(sub(p[1], p[0])).max(norm2(sub(p[2], p[1]))).max(norm2(sub(p[0], p[2])));
    if longest2 == 0.0 {
        return true;
    }
    let twice_area = norm2(cross(sub(p[1], p[0]), sub(p[2], p[0]))).sqrt();
    twice_area / longest2.sqrt() <= tol
}

/// Signed volume of the tetrahedron from `o` to the triangle: det(a - o, b - o, c - o) / 6.
fn tet_volume(p: &[[f64; 3]; 3], o: [f64; 3]) -> f64 {
    let [a, b, c] = p.map(|q| sub(q, o));
    (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0])) / 6.0
}

/// Signed volume measured from the centre of the triangles' bounding box (the same as from the
/// origin for a closed surface, with less cancellation far from it).
fn signed_volume(vertices: &[[f64; 3]], tris: &[[u32; 3]]) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &i in tris.iter().flatten() {
        for k in 0..3 {
            lo[k] = lo[k].min(vertices[i as usize][k]);
            hi[k] = hi[k].max(vertices[i as usize][k]);
        }
    }
    let o = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    tris.iter().map(|t| tet_volume(&t.map(|i| vertices[i as usize]), o)).sum()
}

/// `relative` times the diagonal of the bounding box of the finite vertices.
fn tolerance(vertices: &[[f64; 3]], finite: &[bool], relative: f64) -> f64 {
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
fn duplicate_representatives(vertices: &[[f64; 3]], finite: &[bool], tol: f64) -> Vec<u32> {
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

struct UnionFind {
    parent: Vec<u32>,
}

impl UnionFind {
    fn new(n: usize) -> Self {
        Self { parent: (0..n as u32).collect() }
    }

    fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let p = self.parent[x as usize];
            self.parent[x as usize] = self.parent[p as usize];
            x = self.parent[x as usize];
        }
        x
    }

    fn union(&mut self, a: u32, b: u32) {
        let (a, b) = (self.find(a), self.find(b));
        if a != b {
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            self.parent[hi as usize] = lo;
        }
    }
}

/// One use of an undirected edge `lo < hi` by triangle `tri`, in the direction lo -> hi
/// (`forward`) or hi -> lo.
#[derive(Clone, Copy)]
struct EdgeUse {
    lo: u32,
    hi: u32,
    tri: u32,
    forward: bool,
}

/// Every edge use of a triangle list, sorted so that the uses of one edge are adjacent.
struct EdgeTable {
    uses: Vec<EdgeUse>,
}

impl EdgeTable {
    fn new(tris: &[[u32; 3]]) -> Self {
        let mut uses = Vec::with_capacity(3 * tris.len());
        for (t, tri) in tris.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                if a == b {
                    continue;
                }
                uses.push(EdgeUse { lo: a.min(b), hi: a.max(b), tri: t as u32, forward: a < b });
            }
        }
        uses.sort_unstable_by_key(|e| (u64::from(e.lo) << 32) | u64::from(e.hi));
        Self { uses }
    }

    fn groups(&self) -> impl Iterator<Item = &[EdgeUse]> {
        self.uses.chunk_by(|a, b| a.lo == b.lo && a.hi == b.hi)
    }

    fn count(&self) -> usize {
        self.groups().count()
    }
}

/// Independent loops in the graph of boundary edges: per connected piece, its cyclomatic number
/// E - V + 1, and at least one.
fn count_boundary_loops(n: usize, boundary: &[[u32; 2]]) -> usize {
    if boundary.is_empty() {
        return 0;
    }
    let mut uf = UnionFind::new(n);
    for e in boundary {
        uf.union(e[0], e[1]);
    }
    let mut pieces: HashMap<u32, (i64, i64)> = HashMap::new(); // root -> (edges, vertices)
    for e in boundary {
        pieces.entry(uf.find(e[0])).or_default().0 += 1;
    }
    let mut counted = vec![false; n];
    for e in boundary {
        for &v in e {
            if !counted[v as usize] {
                counted[v as usize] = true;
                pieces.entry(uf.find(v)).or_default().1 += 1;
            }
        }
    }
    pieces.values().map(|&(e, v)| (e - v + 1).max(1) as usize).sum()
}

/// Vertices whose incident triangles fall into more than one fan (triangles around the vertex
/// connected through the edges at the vertex).
fn count_non_manifold_vertices(n: usize, tris: &[[u32; 3]]) -> usize {
    let mut start = vec![0u32; n + 1];
    for t in tris {
        for &i in t {
            start[i as usize + 1] += 1;
        }
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut around = vec![0u32; start[n] as usize];
    for (ti, t) in tris.iter().enumerate() {
        for &i in t {
            around[fill[i as usize] as usize] = ti as u32;
            fill[i as usize] += 1;
        }
    }
    let mut count = 0;
    let mut spokes: Vec<(u32, u32)> = Vec::new();
    let mut parent: Vec<u32> = Vec::new();
    for v in 0..n {
        let incident = &around[start[v] as usize..start[v + 1] as usize];
        if incident.len() < 2 {
            continue;
        }
        spokes.clear();
        for (local, &t) in incident.iter().enumerate() {
            for &w in &tris[t as usize] {
                if w as usize != v {
                    spokes.push((w, local as u32));
                }
            }
        }
        spokes.sort_unstable();
        parent.clear();
        parent.extend(0..incident.len() as u32);
        fn root(parent: &mut [u32], mut x: u32) -> u32 {
            while parent[x as usize] != x {
                parent[x as usize] = parent[parent[x as usize] as usize];
                x = parent[x as usize];
            }
            x
        }
        for w in spokes.windows(2) {
            if w[0].0 == w[1].0 {
                let (a, b) = (root(&mut parent, w[0].1), root(&mut parent, w[1].1));
                if a != b {
                    parent[a.max(b) as usize] = a.min(b);
                }
            }
        }
        let fans = (0..incident.len() as u32).filter(|&i| root(&mut parent, i) == i).count();
        if fans > 1 {
            count += 1;
        }
    }
    count
}

// ---------------------------------------------------------------------------------------------
// Self-intersections: a bounding-volume hierarchy over the triangles, traversed against itself,
// and an exact triangle-triangle test on the candidate pairs.

const LEAF_SIZE: usize = 4;
const PARALLEL_DEPTH: u32 = 10;

#[derive(Clone, Copy)]
struct BvhNode {
    lo: [f64; 3],
    hi: [f64; 3],
    /// Leaf: range in `order`; inner: `start` is the left child, `end` the right child.
    start: u32,
    end: u32,
    leaf: bool,
}

struct Bvh {
    nodes: Vec<BvhNode>,
    order: Vec<u32>,
}

fn overlaps(alo: &[f64; 3], ahi: &[f64; 3], blo: &[f64; 3], bhi: &[f64; 3]) -> bool {
    (0..3).all(|k| alo[k] <= bhi[k] && blo[k] <= ahi[k])
}

impl Bvh {
    fn new(boxes: &[([f64; 3], [f64; 3])]) -> Self {
        let centre: Vec<[f64; 3]> = boxes.iter().map(|(lo, hi)| [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]))).collect();
        let mut bvh = Self {
            nodes: Vec::with_capacity(2 * boxes.len() / LEAF_SIZE + 1),
            order: (0..boxes.len() as u32).collect(),
        };
        if !boxes.is_empty() {
            bvh.build(boxes, &centre, 0, boxes.len());
        }
        bvh
    }

    fn build(&mut self, boxes: &[([f64; 3], [f64; 3])], centre: &[[f64; 3]], start: usize, end: usize) -> u32 {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        let mut clo = [f64::INFINITY; 3];
        let mut chi = [f64::NEG_INFINITY; 3];
        for &i in &self.order[start..end] {
            let (blo, bhi) = boxes[i as usize];
            for k in 0..3 {
                lo[k] = lo[k].min(blo[k]);
                hi[k] = hi[k].max(bhi[k]);
                clo[k] = clo[k].min(centre[i as usize][k]);
                chi[k] = chi[k].max(centre[i as usize][k]);
            }
        }
        let id = self.nodes.len() as u32;
        self.nodes.push(BvhNode { lo, hi, start: start as u32, end: end as u32, leaf: true });
        if end - start <= LEAF_SIZE {
            return id;
        }
        let axis = (0..3).fold(0, |best, k| if chi[k] - clo[k] > chi[best] - clo[best] { k } else { best });
        let mid = (start + end) / 2;
        self.order[start..end].select_nth_unstable_by(mid - start, |&a, &b| {
            centre[a as usize][axis].total_cmp(&centre[b as usize][axis])
        });
        let left = self.build(boxes, centre, start, mid);
        let right = self.build(boxes, centre, mid, end);
        self.nodes[id as usize] = BvhNode { lo, hi, start: left, end: right, leaf: false };
        id
    }
}

struct Search<'a> {
    vertices: &'a [[f64; 3]],
    tris: &'a [[u32; 3]],
    boxes: &'a [([f64; 3], [f64; 3])],
    bvh: &'a Bvh,
    found: Mutex<Vec<(u32, u32)>>,
    folded: Mutex<Vec<(u32, u32)>>,
    count: AtomicUsize,
    folded_count: AtomicUsize,
    cap: usize,
}

impl Search<'_> {
    fn full(&self) -> bool {
        self.count.load(Ordering::Relaxed) >= self.cap && self.folded_count.load(Ordering::Relaxed) >= self.cap
    }

    fn record(&self, list: &Mutex<Vec<(u32, u32)>>, count: &AtomicUsize, a: u32, b: u32) {
        if count.fetch_add(1, Ordering::Relaxed) < self.cap {
            list.lock().unwrap_or_else(|e| e.into_inner()).push((a.min(b), a.max(b)));
        }
    }

    fn test(&self, a: u32, b: u32) {
        let (ta, tb) = (self.tris[a as usize], self.tris[b as usize]);
        let shared = ta.iter().filter(|v| tb.contains(v)).count();
        if shared == 3 {
            return;
        }
        let (alo, ahi) = &self.boxes[a as usize];
        let (blo, bhi) = &self.boxes[b as usize];
        if !overlaps(alo, ahi, blo, bhi) {
            return;
        }
        if shared == 0 {
            let pa = ta.map(|i| self.vertices[i as usize]);
            let pb = tb.map(|i| self.vertices[i as usize]);
            if triangles_intersect(&pa, &pb) {
                self.record(&self.found, &self.count, a, b);
            }
        } else if neighbours_overlap(self.vertices, ta, tb) {
            self.record(&self.folded, &self.folded_count, a, b);
        }
    }

    fn leaf_items(&self, node: &BvhNode) -> &[u32] {
        &self.bvh.order[node.start as usize..node.end as usize]
    }

    fn within(&self, n: u32, depth: u32) {
        if self.full() {
            return;
        }
        let node = self.bvh.nodes[n as usize];
        if node.leaf {
            let items = self.leaf_items(&node);
            for (k, &a) in items.iter().enumerate() {
                for &b in &items[k + 1..] {
                    self.test(a, b);
                }
            }
            return;
        }
        if depth < PARALLEL_DEPTH {
            rayon::join(
                || rayon::join(|| self.within(node.start, depth + 1), || self.within(node.end, depth + 1)),
                || self.between(node.start, node.end, depth + 1),
            );
        } else {
            self.within(node.start, depth + 1);
            self.within(node.end, depth + 1);
            self.between(node.start, node.end, depth + 1);
        }
    }

    fn between(&self, a: u32, b: u32, depth: u32) {
        if self.full() {
            return;
        }
        let (na, nb) = (self.bvh.nodes[a as usize], self.bvh.nodes[b as usize]);
        if !overlaps(&na.lo, &na.hi, &nb.lo, &nb.hi) {
            return;
        }
        if na.leaf && nb.leaf {
            for &x in self.leaf_items(&na) {
                for &y in self.leaf_items(&nb) {
                    self.test(x, y);
                }
            }
            return;
        }
        let size = |n: &BvhNode| norm2(sub(n.hi, n.lo));
        let split_a = !na.leaf && (nb.leaf || size(&na) >= size(&nb));
        let ((a1, b1), (a2, b2)) = if split_a { ((na.start, b), (na.end, b)) } else { ((a, nb.start), (a, nb.end)) };
        if depth < PARALLEL_DEPTH {
            rayon::join(|| self.between(a1, b1, depth + 1), || self.between(a2, b2, depth + 1));
        } else {
            self.between(a1, b1, depth + 1);
            self.between(a2, b2, depth + 1);
        }
    }
}

/// Intersecting pairs among `tris` (all valid and non-degenerate), as indices into `tris`.
fn self_intersections(vertices: &[[f64; 3]], tris: &[[u32; 3]], cap: usize) -> SelfIntersections {
    if cap == 0 || tris.len() < 2 {
        return SelfIntersections::default();
    }
    let boxes: Vec<([f64; 3], [f64; 3])> = tris
        .iter()
        .map(|t| {
            let p = t.map(|i| vertices[i as usize]);
            let lo = [0, 1, 2].map(|k| p[0][k].min(p[1][k]).min(p[2][k]));
            let hi = [0, 1, 2].map(|k| p[0][k].max(p[1][k]).max(p[2][k]));
            (lo, hi)
        })
        .collect();
    let bvh = Bvh::new(&boxes);
    let search = Search {
        vertices,
        tris,
        boxes: &boxes,
        bvh: &bvh,
        found: Mutex::new(Vec::new()),
        folded: Mutex::new(Vec::new()),
        count: AtomicUsize::new(0),
        folded_count: AtomicUsize::new(0),
        cap,
    };
    search.within(0, 0);
    let capped = search.count.load(Ordering::Relaxed) >= cap || search.folded_count.load(Ordering::Relaxed) >= cap;
    let take = |list: Mutex<Vec<(u32, u32)>>| {
        let mut pairs = list.into_inner().unwrap_or_else(|e| e.into_inner());
        pairs.sort_unstable();
        pairs
    };
    SelfIntersections { pairs: take(search.found), folded: take(search.folded), capped }
}

/// Two triangles that share one vertex or one edge meet somewhere else too: a fold. Sharing a
/// vertex v (not coplanar): the edge opposite v of one meets the other. Coplanar: the wedges at
/// v share a ray. Sharing an edge: they are coplanar and on the same side of it.
fn neighbours_overlap(vertices: &[[f64; 3]], ta: [u32; 3], tb: [u32; 3]) -> bool {
    let p = |i: u32| vertices[i as usize];
    let (pa, pb) = (ta.map(p), tb.map(p));
    let shared: Vec<u32> = ta.iter().copied().filter(|v| tb.contains(v)).collect();
    let others = |t: [u32; 3]| -> Vec<u32> { t.iter().copied().filter(|v| !shared.contains(v)).collect() };
    let (oa, ob) = (others(ta), others(tb));
    let drop_axis = |t: &[[f64; 3]; 3]| {
        let n = cross(sub(t[1], t[0]), sub(t[2], t[0]));
        let k = (0..3).fold(0, |best, k| if n[k].abs() > n[best].abs() { k } else { best });
        move |q: [f64; 3]| match k {
            0 => [q[1], q[2]],
            1 => [q[0], q[2]],
            _ => [q[0], q[1]],
        }
    };
    match (shared.as_slice(), oa.as_slice(), ob.as_slice()) {
        (&[a, b], &[c1], &[c2]) => {
            if orient3d(p(a), p(b), p(c1), p(c2)) != 0.0 {
                return false;
            }
            let q = drop_axis(&pa);
            sign(orient2d(q(p(a)), q(p(b)), q(p(c1)))) == sign(orient2d(q(p(a)), q(p(b)), q(p(c2))))
        }
        (&[v], &[a1, a2], &[b1, b2]) => {
            let db = [b1, b2].map(|i| sign(orient3d(pa[0], pa[1], pa[2], p(i))));
            if db == [0, 0] {
                // Coplanar: does a boundary ray of one wedge lie in the other (closed) wedge?
                let q = drop_axis(&pa);
                let (v, a1, a2, b1, b2) = (q(p(v)), q(p(a1)), q(p(a2)), q(p(b1)), q(p(b2)));
                let in_wedge = |d: [f64; 2], w1: [f64; 2], w2: [f64; 2]| {
                    let turn = sign(orient2d(v, w1, w2));
                    let s1 = sign(orient2d(v, w1, d));
                    let s2 = sign(orient2d(v, d, w2));
                    // On the line of one side, the other test tells the ray from its opposite.
                    (s1 == turn || s1 == 0) && (s2 == turn || s2 == 0)
                };
                return in_wedge(b1, a1, a2) || in_wedge(b2, a1, a2) || in_wedge(a1, b1, b2) || in_wedge(a2, b1, b2);
            }
            let da = [a1, a2].map(|i| sign(orient3d(pb[0], pb[1], pb[2], p(i))));
            let crosses = |d: [i8; 2]| d[0] * d[1] <= 0 && d != [0, 0];
            (crosses(da) && segment_hits_triangle(p(a1), p(a2), &pb))
                || (crosses(db) && segment_hits_triangle(p(b1), p(b2), &pa))
        }
        _ => false,
    }
}

fn orient3d(a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3]) -> f64 {
    let p = |q: [f64; 3]| robust::Coord3D { x: q[0], y: q[1], z: q[2] };
    robust::orient3d(p(a), p(b), p(c), p(d))
}

fn orient2d(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let p = |q: [f64; 2]| robust::Coord { x: q[0], y: q[1] };
    robust::orient2d(p(a), p(b), p(c))
}

fn sign(x: f64) -> i8 {
    if x > 0.0 {
        1
    } else if x < 0.0 {
        -1
    } else {
        0
    }
}

/// Whether two non-degenerate triangles share at least one point (closed triangles), decided
/// exactly. Non-coplanar: some edge of one meets the other (an edge lying in the other's plane
/// can be skipped, the edges next to it find the contact). Coplanar: a 2D test in the
/// projection that drops the normal's largest axis.
pub(crate) fn triangles_intersect(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> bool {
    let db = [0, 1, 2].map(|i| sign(orient3d(a[0], a[1], a[2], b[i])));
    if db.iter().all(|&s| s > 0) || db.iter().all(|&s| s < 0) {
        return false;
    }
    let da = [0, 1, 2].map(|i| sign(orient3d(b[0], b[1], b[2], a[i])));
    if da.iter().all(|&s| s > 0) || da.iter().all(|&s| s < 0) {
        return false;
    }
    if db == [0, 0, 0] {
        return coplanar_intersect(a, b);
    }
    let edge_hits = |t: &[[f64; 3]; 3], d: &[i8; 3], other: &[[f64; 3]; 3]| {
        (0..3).any(|i| {
            let j = (i + 1) % 3;
            let (si, sj) = (d[i], d[j]);
            !(si == 0 && sj == 0) && si * sj <= 0 && segment_hits_triangle(t[i], t[j], other)
        })
    };
    edge_hits(a, &da, b) || edge_hits(b, &db, a)
}

/// The segment s-t, which touches or crosses the plane of `tri` (and does not lie in it), meets
/// the triangle: the line through it passes inside or on the triangle's boundary.
fn segment_hits_triangle(s: [f64; 3], t: [f64; 3], tri: &[[f64; 3]; 3]) -> bool {
    let o = [0, 1, 2].map(|i| sign(orient3d(s, t, tri[i], tri[(i + 1) % 3])));
    o.iter().all(|&x| x >= 0) || o.iter().all(|&x| x <= 0)
}

fn coplanar_intersect(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> bool {
    let n = cross(sub(a[1], a[0]), sub(a[2], a[0]));
    let drop = (0..3).fold(0, |best, k| if n[k].abs() > n[best].abs() { k } else { best });
    let (u, v) = match drop {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let pa = a.map(|p| [p[u], p[v]]);
    let pb = b.map(|p| [p[u], p[v]]);
    for i in 0..3 {
        for j in 0..3 {
            if segments_intersect_2d(pa[i], pa[(i + 1) % 3], pb[j], pb[(j + 1) % 3]) {
                return true;
            }
        }
    }
    point_in_triangle_2d(pa[0], &pb) || point_in_triangle_2d(pb[0], &pa)
}

fn segments_intersect_2d(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> bool {
    let d1 = sign(orient2d(q1, q2, p1));
    let d2 = sign(orient2d(q1, q2, p2));
    let d3 = sign(orient2d(p1, p2, q1));
    let d4 = sign(orient2d(p1, p2, q2));
    if d1 * d2 < 0 && d3 * d4 < 0 {
        return true;
    }
    let on = |a: [f64; 2], b: [f64; 2], p: [f64; 2]| {
        a[0].min(b[0]) <= p[0] && p[0] <= a[0].max(b[0]) && a[1].min(b[1]) <= p[1] && p[1] <= a[1].max(b[1])
    };
    (d1 == 0 && on(q1, q2, p1))
        || (d2 == 0 && on(q1, q2, p2))
        || (d3 == 0 && on(p1, p2, q1))
        || (d4 == 0 && on(p1, p2, q2))
}

fn point_in_triangle_2d(p: [f64; 2], t: &[[f64; 2]; 3]) -> bool {
    let s = [0, 1, 2].map(|i| sign(orient2d(t[i], t[(i + 1) % 3], p)));
    s.iter().all(|&x| x >= 0) || s.iter().all(|&x| x <= 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangle_pairs() {
        let a = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        // Crossing through the middle.
        assert!(triangles_intersect(&a, &[[0.2, 0.2, -1.0], [0.2, 0.2, 1.0], [0.3, 0.1, 1.0]]));
        // Above.
        assert!(!triangles_intersect(&a, &[[0.2, 0.2, 0.5], [0.2, 0.3, 1.0], [0.3, 0.1, 1.0]]));
        // Touching at a vertex lying inside a.
        assert!(triangles_intersect(&a, &[[0.2, 0.2, 0.0], [0.2, 0.3, 1.0], [0.3, 0.1, 1.0]]));
        // Passing beside the hypotenuse.
        assert!(!triangles_intersect(&a, &[[0.6, 0.6, -1.0], [0.6, 0.6, 1.0], [0.9, 0.9, 0.0]]));
        // Coplanar, overlapping and disjoint.
        assert!(triangles_intersect(&a, &[[0.5, 0.5, 0.0], [-0.5, 0.2, 0.0], [0.2, -0.5, 0.0]]));
        assert!(!triangles_intersect(&a, &[[0.6, 0.6, 0.0], [1.6, 0.6, 0.0], [0.6, 1.6, 0.0]]));
        // Coplanar, one inside the other.
        assert!(triangles_intersect(&a, &[[0.1, 0.1, 0.0], [0.2, 0.1, 0.0], [0.1, 0.2, 0.0]]));
        // An edge of b lying in a's plane and crossing a.
        assert!(triangles_intersect(&a, &[[-0.5, 0.25, 0.0], [1.5, 0.25, 0.0], [0.5, 0.25, 1.0]]));
        // An edge of b lying in a's plane, outside a.
        assert!(!triangles_intersect(&a, &[[-0.5, 1.25, 0.0], [1.5, 1.25, 0.0], [0.5, 1.25, 1.0]]));
    }
}
