//! [`check`] and the [`SurfaceReport`] it returns: every count of what is wrong with a surface.

use std::fmt;

use super::intersection::self_intersections;
use super::tolerance::{RELATIVE_TOLERANCE, duplicate_representatives, is_flat, tolerance};
use super::topology::{EdgeTable, UnionFind, count_boundary_loops, count_non_manifold_vertices, repeats_index, sorted};
use crate::Surface;
use crate::geometry::enclosed_signed_volume_about_centre;

/// [`check`] stops looking for self-intersecting pairs once it has found this many.
pub const MAX_REPORTED_INTERSECTIONS: usize = 10_000;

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

    let signed_volume = enclosed_signed_volume_about_centre(vertices, &valid);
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
