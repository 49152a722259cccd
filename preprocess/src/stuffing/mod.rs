//! Filling the inside of a surface with tetrahedra: isosurface stuffing (Labelle and Shewchuk
//! 2007, "Isosurface stuffing: fast tetrahedral meshes with good dihedral angles"), uniform
//! body-centred cubic (BCC) version.
//!
//! 1. **Sign.** The lattice points are the corners and the centres of cubic cells of side `h`.
//!    Each is inside or outside by the winding number of the surface ([`crate::inside`]),
//!    computed exactly for whole vertical columns at once: along a column the winding number
//!    changes by the sign of each triangle it crosses, so one sorted list of crossings classifies
//!    all the points of the column. Points with a non-zero winding number are inside, so
//!    self-touching and self-overlapping scans (a pial surface) mesh as the union of what they
//!    enclose, and an inward-oriented surface meshes the same as an outward one. An open surface
//!    (a scan with holes) is classified by its generalised winding number at 1/2 instead
//!    ([`crate::winding`]), point by point: the shape it nearly encloses.
//! 2. **Cut points.** The BCC edges are the 6 axis-aligned "long" edges from each lattice point
//!    to its neighbours of the same kind (length `h`) and the 8 "short" diagonal edges between a
//!    centre and the corners of its cell (length `h sqrt(3) / 2`). On each edge with an inside
//!    and an outside end, the cut point is where the surface leaves the inside along the edge:
//!    the first crossing (exact segment-triangle tests against triangles binned in a grid) at
//!    which the winding number, followed from the inside end, reaches zero (across a hole of an
//!    open surface, where no triangle is crossed: bisection on the inside test).
//! 3. **Warping.** A lattice point closer to a cut point on one of its edges than
//!    [`ALPHA_LONG`] (long edges) or [`ALPHA_SHORT`] (short edges) times the edge length is
//!    moved onto the nearest such cut point and marked "on the surface"; the cut points of its
//!    edges are dropped.
//! 4. **Stencils.** Each BCC tetrahedron (two adjacent cell centres and two adjacent corners of
//!    their shared face) is filled according to the signs of its vertices (+ inside, - outside,
//!    0 on the surface): none if it has no + vertex, whole if it has no - vertex (an all-0 one
//!    only when its centroid is inside and it meets the quality bound below, which the paper's
//!    proof does not extend to it), otherwise the part on the inside of its cut points,
//!    split into 1, 2 or 3 tetrahedra. Where that part has a quadrilateral face on a face of the
//!    lattice tetrahedron (two + vertices and two cut points), the face is shared with the
//!    neighbouring lattice tetrahedron and both must split it along the same diagonal: a
//!    quadrilateral whose + vertices span a short edge takes the diagonal to the cut point on
//!    the face's long edge; one whose + vertices span a long edge takes the diagonal given by a
//!    parity rule on the lattice coordinates (`diagonal_from_first`), which alternates around
//!    the long edge so that the two such faces of one lattice tetrahedron with two + and two -
//!    vertices are split from opposite ends, as the paper's stencil requires. The mesh is
//!    conforming: every face is shared by two tetrahedra or lies on the boundary.
//! 5. **Pinches and fragments.** Where the lattice joins two parts of the volume at a vertex or
//!    along an edge only (gyral blades a sulcus apart), the smaller side of each pinch goes
//!    ([`close_pinches`]), and detached pieces under [`FRAGMENT_VOLUME_FRACTION`] of the volume
//!    are dropped ([`drop_fragments`]); the report counts both. Measured at 10,000 nodes: 271
//!    tetrahedra (0.6% of the volume) and 6 fragments on the S1 white surface, 109 (0.2%) on
//!    its pial surface, none on the head and inner-skull surfaces.
//!
//! **Quality.** With the paper's parameters for the uniform lattice, `ALPHA_LONG = 0.24999` and
//! `ALPHA_SHORT = 0.41189`, the paper proves every dihedral angle of the output lies between
//! [`MIN_DIHEDRAL_DEG`] = 10.7 and [`MAX_DIHEDRAL_DEG`] = 164.8 degrees, whatever the surface
//! (the tests check it on analytic and real surfaces). Tetrahedra inside, away from the
//! boundary, are the lattice's own: 60 and 90 degrees. The mesh boundary interpolates the
//! surface: its vertices lie on the surface (but where a pinch was closed, which exposes
//! lattice points within a spacing of it); features thinner than the lattice spacing (sulci)
//! are bridged or cut off, which [`MeshReport`] measures. Measured volume errors at 10,000
//! nodes: 0.1-0.3% on smooth surfaces (sphere, torus, the head, inner skull and MNI152 brain),
//! +5% on a pial surface (sulci narrower than the 5 mm spacing are filled), -9% on a white
//! matter surface (thin gyral blades are cut); at 100,000 nodes +3% and -1%.
//!
//! **Grading** ([`mesh_graded`]): the lattice refined toward a region (the fissure band, an
//! instrument's path) by conforming longest-edge bisection, 2 to 16 times finer there, then
//! stuffed by general stencils; its angle bound is measured, not proven
//! ([`GRADED_MIN_DIHEDRAL_DEG`]). A band around the Sylvian fissure of the S1 white surface at
//! 9,400 coarse nodes, 4 times finer: 1.36 times the uniform mesh's nodes, and the band's
//! surface 0.60 mm at most from the mesh boundary, against 5.3 mm on the uniform mesh.
//!
//! Every long step reports to a [`Progress`] and stops when it asks ([`mesh_with`]).

mod cutting;
pub mod graded;
mod lattice;
mod report;
mod stencils;

use crate::Surface;
use crate::inside::InsideTest;
use crate::progress::Suffixed;
pub use crate::progress::{NoProgress, Progress};
use cutting::Stuffer;
pub use graded::{ALPHA_FACE, Grading, MAX_GRADING_FACTOR, mesh_graded};
use report::Stuffed;
#[cfg(test)]
pub(crate) use report::sorted_faces;
pub use report::{GradedReport, MeshReport, boundary_faces, dihedral_angles, radius_ratio};
pub(crate) use report::{TetQuality, tet_quality};

/// Warping threshold on long (axis-aligned) lattice edges, as a fraction of their length.
pub const ALPHA_LONG: f64 = 0.24999;
/// Warping threshold on short (diagonal) lattice edges, as a fraction of their length.
pub const ALPHA_SHORT: f64 = 0.41189;
/// The smallest dihedral angle the paper proves for these thresholds, degrees.
pub const MIN_DIHEDRAL_DEG: f64 = 10.7;
/// The largest dihedral angle the paper proves for these thresholds, degrees.
pub const MAX_DIHEDRAL_DEG: f64 = 164.8;

/// The smallest dihedral angle of graded meshes ([`mesh_graded`]): a measured bound, not a
/// proven one; the tests check it on analytic and real surfaces. Measured at about 9,400 coarse
/// nodes, factors 2, 4 and 8, toward a ball or a band: 5.3-9.6 degrees on the S1 white and pial
/// surfaces, 9.7-13.5 on the fsaverage head and inner skull, 5.5-10.3 on the MNI152 brain; the
/// uniform lattice's proven bound is [`MIN_DIHEDRAL_DEG`].
pub const GRADED_MIN_DIHEDRAL_DEG: f64 = 5.0;
/// The largest dihedral angle of graded meshes, as [`GRADED_MIN_DIHEDRAL_DEG`]: measured
/// 154.4-172.4 degrees (the most on the S1 pial surface, factor 4).
pub const GRADED_MAX_DIHEDRAL_DEG: f64 = 173.0;

/// How fine to mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Resolution {
    /// About this many nodes (the spacing is solved for, with one sizing pass).
    TargetNodes(usize),
    /// Lattice spacing (edge length of the cubic cells), in the surface's unit.
    Spacing(f64),
}

/// What meshing produced.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TetMeshOut {
    /// Node positions, in the surface's unit.
    pub nodes: Vec<[f64; 3]>,
    /// Positively oriented tetrahedra.
    pub tets: Vec<[u32; 4]>,
}

/// Why meshing failed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StuffingError {
    /// No faces at all.
    #[error("the surface has no faces ({vertices} vertices, 0 triangles): nothing encloses a volume")]
    NoFaces {
        /// Vertices.
        vertices: usize,
    },
    /// Faces that enclose no volume: a flat or open sheet, or faces wound against each other so
    /// that their volumes cancel.
    #[error(
        "the {triangles} faces enclose no volume (signed volume {volume:e}); {flipped} edges join faces wound against each other (flipped faces cancel the volume) and {open} edges are open (a sheet encloses nothing)"
    )]
    NoVolume {
        /// Triangles.
        triangles: usize,
        /// Signed enclosed volume.
        volume: f64,
        /// Edges used twice in the same direction.
        flipped: usize,
        /// Edges used once.
        open: usize,
    },
    /// The coordinates are finite but so large that the enclosed volume overflows.
    #[error(
        "the surface's coordinates reach {largest:e}: its volume overflows a 64-bit float; expected coordinates in millimetres or metres"
    )]
    Overflow {
        /// Largest coordinate magnitude.
        largest: f64,
    },
    /// No lattice point fell inside the surface: it is thinner than the spacing everywhere.
    #[error(
        "no tetrahedron at spacing {spacing:e}: the surface is thinner than the spacing (its thinnest extent is {thinnest:e}); ask for more nodes or a spacing below {thinnest:e}"
    )]
    NothingInside {
        /// Spacing used.
        spacing: f64,
        /// The smallest extent of the surface's bounding box.
        thinnest: f64,
    },
    /// The lattice would be too large.
    #[error("spacing {spacing:e} needs {cells} lattice cells (limit {limit}); ask for fewer nodes")]
    TooFine {
        /// Spacing.
        spacing: f64,
        /// Cells needed.
        cells: u64,
        /// Limit.
        limit: u64,
    },
    /// The requested spacing is not a positive number.
    #[error("spacing {spacing} is not a positive number")]
    BadSpacing {
        /// Spacing.
        spacing: f64,
    },
    /// A triangle names a vertex that does not exist.
    #[error("triangle {triangle} names a vertex out of range ({vertices} vertices)")]
    BadIndex {
        /// Triangle.
        triangle: usize,
        /// Vertex count.
        vertices: usize,
    },
    /// A vertex coordinate is not finite.
    #[error("vertex {vertex} is not finite")]
    NonFinite {
        /// Vertex.
        vertex: usize,
    },
    /// A grading factor that is not 2, 4, 8 or 16 (0: a refinement past 16 halvings).
    #[error("grading factor {factor}: expected 2, 4, 8 or 16 (how many times finer the region's cells are)")]
    BadGrading {
        /// The factor asked for.
        factor: u32,
    },
    /// The caller asked to stop ([`Progress::cancelled`]).
    #[error("meshing was cancelled")]
    Cancelled,
}

/// Meshes the inside of `surface`; see the [module](self) docs.
pub fn mesh(surface: &Surface, resolution: Resolution) -> Result<(TetMeshOut, MeshReport), StuffingError> {
    mesh_with(surface, resolution, &NoProgress)
}

/// The volume of the surface's bounding box (the scale "no volume" is measured against).
fn bounding_volume(surface: &Surface) -> f64 {
    let (lo, hi) = surface.bounds();
    (0..3).map(|k| (hi[k] - lo[k]).max(0.0)).product()
}

/// Edges used twice in the same direction (neighbours wound against each other) and edges used
/// once (open), counted only to explain a surface that encloses no volume.
fn edge_faults(triangles: &[[u32; 3]]) -> (usize, usize) {
    let mut directed: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
    for t in triangles {
        for k in 0..3 {
            *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
        }
    }
    let flipped = directed
        .iter()
        .filter(|&(&(a, b), &c)| a < b && (c > 1 || directed.get(&(b, a)).copied().unwrap_or(0) > 1))
        .count();
    let open = directed.keys().filter(|&&(a, b)| !directed.contains_key(&(b, a))).count();
    (flipped, open)
}

/// [`mesh`], reporting each long step to `progress` and stopping with
/// [`StuffingError::Cancelled`] when it asks to.
pub fn mesh_with(
    surface: &Surface,
    resolution: Resolution,
    progress: &dyn Progress,
) -> Result<(TetMeshOut, MeshReport), StuffingError> {
    let (inside, volume, h) = prepare(surface, resolution, progress)?;
    let stuffer = Stuffer::new(surface, &inside, h, progress)?;
    let out = stuffer.stencils(progress)?;
    let stuffed = Stuffed {
        inside: &inside,
        spacing: h,
        cut_points: stuffer.alive.iter().filter(|&&a| a).count(),
        warped: stuffer.warped.len(),
        region: None,
    };
    finish(out, surface, volume, &stuffed, progress)
}

/// The last stages of every mesher, on the stencils' output `out`: the pinches closed, the
/// fragments dropped (an error if nothing is left), and the report.
fn finish(
    out: TetMeshOut,
    surface: &Surface,
    volume: f64,
    stuffed: &Stuffed,
    progress: &dyn Progress,
) -> Result<(TetMeshOut, MeshReport), StuffingError> {
    if out.tets.is_empty() {
        return Err(nothing_inside(surface, stuffed.spacing));
    }
    progress.update("closing pinches", 0.0);
    let (out, pinch) = close_pinches(out);
    let (out, fragments) = drop_fragments(out);
    if out.tets.is_empty() {
        return Err(nothing_inside(surface, stuffed.spacing));
    }
    let mut report = report::measure(stuffed, &out, surface, volume, progress)?;
    report.pinch_tets = pinch.tets;
    report.pinch_volume = pinch.volume;
    report.fragments = fragments;
    Ok((out, report))
}

/// The checks every mesher makes of `surface` and `resolution`, the inside test, the enclosed
/// volume and the lattice spacing (a target node count solved for with one sizing pass).
fn prepare(
    surface: &Surface,
    resolution: Resolution,
    progress: &dyn Progress,
) -> Result<(InsideTest, f64, f64), StuffingError> {
    if let Some(v) = surface.vertices.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
        return Err(StuffingError::NonFinite { vertex: v });
    }
    let nv = surface.vertices.len();
    if let Some(t) = surface.triangles.iter().position(|t| t.iter().any(|&i| i as usize >= nv)) {
        return Err(StuffingError::BadIndex { triangle: t, vertices: nv });
    }
    let volume = surface.signed_volume().abs();
    if !surface.triangles.is_empty() && !volume.is_finite() {
        let largest = surface.vertices.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
        return Err(StuffingError::Overflow { largest });
    }
    if surface.triangles.is_empty() {
        return Err(StuffingError::NoFaces { vertices: nv });
    }
    if volume.is_nan() || volume <= 1e-12 * bounding_volume(surface) {
        let (flipped, open) = edge_faults(&surface.triangles);
        return Err(StuffingError::NoVolume {
            triangles: surface.triangles.len(),
            volume: surface.signed_volume(),
            flipped,
            open,
        });
    }
    if let Resolution::Spacing(h) = resolution
        && (!h.is_finite() || h <= 0.0)
    {
        return Err(StuffingError::BadSpacing { spacing: h });
    }
    progress.update("binning the surface", 0.0);
    let inside = InsideTest::new(surface);
    if progress.cancelled() {
        return Err(StuffingError::Cancelled);
    }
    let h = match resolution {
        Resolution::Spacing(h) => h,
        Resolution::TargetNodes(n) => {
            // A BCC lattice has 2 points per cell of volume h^3; one pass at that spacing
            // measures the boundary layer the estimate misses, and the node count scales as
            // h^-3 from there.
            let n = n.max(8);
            let h0 = (2.0 * volume / n as f64).cbrt();
            let sizing = Suffixed { inner: progress, suffix: " (sizing pass)" };
            let count = Stuffer::new(surface, &inside, h0, &sizing)?.node_count();
            h0 * (count.max(1) as f64 / n as f64).cbrt()
        }
    };
    Ok((inside, volume, h))
}

/// The error of a lattice of spacing `h` with nothing inside `surface`.
fn nothing_inside(surface: &Surface, h: f64) -> StuffingError {
    let (lo, hi) = surface.bounds();
    let thinnest = (0..3).map(|k| hi[k] - lo[k]).fold(f64::INFINITY, f64::min);
    StuffingError::NothingInside { spacing: h, thinnest }
}

/// What [`close_pinches`] removed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pinches {
    /// Tetrahedra removed.
    pub tets: usize,
    /// Their volume, in the mesh's unit cubed.
    pub volume: f64,
    /// Nodes no tetrahedron used after that, dropped.
    pub nodes: usize,
}

/// Removes the mesh's pinches: where parts of the volume touch at a vertex or along an edge
/// only (two gyral blades a sulcus apart that the lattice joins at one corner, a tetrahedron
/// hanging by an edge), the smaller side by volume of each goes, by the fracture stage's own
/// rule ([`fissure::fracture::close_mesh_singularities`]), and the nodes left unused are
/// dropped (the rest keep their order). Such a part turns about its pinch at no elastic cost:
/// only its mass holds it, which slows every solver, lets an iterative one stop far from the
/// answer, and breaks the fracture stage's assumption that the mesh starts without
/// singularities.
pub fn close_pinches(mut mesh: TetMeshOut) -> (TetMeshOut, Pinches) {
    let (removal, volumes) = pinch_removal(&mesh);
    if removal.removed.is_empty() {
        return (mesh, Pinches::default());
    }
    let volume = removal.removed.iter().map(|&t| volumes[t as usize]).sum();
    let mut gone = vec![false; mesh.tets.len()];
    for &t in &removal.removed {
        gone[t as usize] = true;
    }
    let nodes = remove_tets(&mut mesh, &gone);
    (mesh, Pinches { tets: removal.removed.len(), volume, nodes })
}

/// The tetrahedra closing `mesh`'s pinches would remove
/// ([`fissure::fracture::close_mesh_singularities`], the smaller side by volume), and every
/// tetrahedron's volume.
pub(crate) fn pinch_removal(mesh: &TetMeshOut) -> (fissure::fracture::Removal, Vec<f64>) {
    use fissure::fracture::{Incidence, SideRule, close_mesh_singularities};
    let volumes: Vec<f64> =
        mesh.tets.iter().map(|t| crate::geometry::tet_signed_volume(t.map(|n| mesh.nodes[n as usize])).abs()).collect();
    let incidence = Incidence::new(mesh.nodes.len(), &mesh.tets);
    let active = vec![1.0; mesh.tets.len()];
    let removal =
        close_mesh_singularities(&mesh.tets, &incidence, &active, &SideRule { volume: &volumes, protected: &[] });
    (removal, volumes)
}

/// Removes the tetrahedra marked `gone` and the nodes no tetrahedron uses after that (the rest
/// keep their order); returns how many nodes were dropped.
fn remove_tets(mesh: &mut TetMeshOut, gone: &[bool]) -> usize {
    let mut keep = gone.iter().map(|g| !g);
    mesh.tets.retain(|_| keep.next().unwrap_or(true));
    let mut index = vec![u32::MAX; mesh.nodes.len()];
    for t in &mesh.tets {
        for &n in t {
            index[n as usize] = 0;
        }
    }
    let mut next = 0u32;
    for i in index.iter_mut().filter(|i| **i == 0) {
        *i = next;
        next += 1;
    }
    let dropped = mesh.nodes.len() - next as usize;
    let mut k = 0;
    mesh.nodes.retain(|_| {
        k += 1;
        index[k - 1] != u32::MAX
    });
    for t in &mut mesh.tets {
        *t = t.map(|n| index[n as usize]);
    }
    dropped
}

/// A detached piece whose volume is under this fraction of the mesh's is a fragment (see
/// [`drop_fragments`]).
pub const FRAGMENT_VOLUME_FRACTION: f64 = 0.01;

/// What [`drop_fragments`] removed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Fragments {
    /// Pieces dropped.
    pub pieces: usize,
    /// Their tetrahedra.
    pub tets: usize,
    /// Their volume, in the mesh's unit cubed.
    pub volume: f64,
}

/// Drops the detached pieces (connected through shared nodes) each holding less than
/// [`FRAGMENT_VOLUME_FRACTION`] of the mesh volume: the tips of features thinner than the
/// lattice spacing, cut off from the body (a white-matter surface's gyral blades). Nothing
/// holds such a piece but its own mass, so it floats, unattached, wherever the tissue moves.
/// Pieces of a comparable size (two hemispheres in one file) are all kept.
pub fn drop_fragments(mut mesh: TetMeshOut) -> (TetMeshOut, Fragments) {
    let pieces = fissure::scene::components_of(mesh.nodes.len(), &mesh.tets);
    let volumes: Vec<f64> =
        mesh.tets.iter().map(|t| crate::geometry::tet_signed_volume(t.map(|n| mesh.nodes[n as usize])).abs()).collect();
    let piece: Vec<usize> = mesh.tets.iter().map(|t| pieces.of_node[t[0] as usize] as usize).collect();
    let mut piece_volume = vec![0.0; pieces.count];
    for (&p, v) in piece.iter().zip(&volumes) {
        piece_volume[p] += v;
    }
    let total: f64 = volumes.iter().sum();
    let small: Vec<bool> = piece_volume.iter().map(|&v| v < FRAGMENT_VOLUME_FRACTION * total).collect();
    let gone: Vec<bool> = piece.iter().map(|&p| small[p]).collect();
    if !gone.iter().any(|&g| g) {
        return (mesh, Fragments::default());
    }
    let fragments = Fragments {
        pieces: small.iter().filter(|&&s| s).count(),
        tets: gone.iter().filter(|&&g| g).count(),
        volume: gone.iter().zip(&volumes).filter(|(g, _)| **g).map(|(_, v)| v).sum(),
    };
    remove_tets(&mut mesh, &gone);
    (mesh, fragments)
}

/// The error of a stage the caller stopped (for `ok_or_else`).
fn cancelled() -> StuffingError {
    StuffingError::Cancelled
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;

    use super::*;
    use crate::geometry::tet_signed_volume;

    /// A UV sphere of radius `r`, outward oriented.
    pub(crate) fn sphere(r: f64, rings: usize, segments: usize) -> Surface {
        let mut vertices = vec![[0.0, 0.0, r]];
        for i in 1..rings {
            let th = std::f64::consts::PI * i as f64 / rings as f64;
            for j in 0..segments {
                let ph = 2.0 * std::f64::consts::PI * j as f64 / segments as f64;
                vertices.push([r * th.sin() * ph.cos(), r * th.sin() * ph.sin(), r * th.cos()]);
            }
        }
        vertices.push([0.0, 0.0, -r]);
        let south = (vertices.len() - 1) as u32;
        let ring = |i: usize, j: usize| (1 + (i - 1) * segments + j % segments) as u32;
        let mut triangles = Vec::new();
        for j in 0..segments {
            triangles.push([0, ring(1, j), ring(1, j + 1)]);
            triangles.push([south, ring(rings - 1, j + 1), ring(rings - 1, j)]);
        }
        for i in 1..rings - 1 {
            for j in 0..segments {
                triangles.push([ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)]);
                triangles.push([ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)]);
            }
        }
        Surface { vertices, triangles }
    }

    /// A 3 x 3 x 3 node box grid of side 2 (node 26 is the corner (2, 2, 2), node 25 is
    /// (1, 2, 2)), with `extra` nodes and tetrahedra (indices from 27) added.
    fn box_with(extra_nodes: &[[f64; 3]], extra_tets: &[[u32; 4]]) -> TetMeshOut {
        let b = fissure::mesh::generate::box_grid([3, 3, 3], [2.0; 3]);
        let mut m = TetMeshOut { nodes: b.rest, tets: b.tets };
        m.nodes.extend_from_slice(extra_nodes);
        m.tets.extend_from_slice(extra_tets);
        m
    }

    #[test]
    fn pinches_at_a_vertex_and_along_an_edge_lose_the_small_side() {
        let clean = box_with(&[], &[]);
        let (same, none) = close_pinches(clean.clone());
        assert_eq!((same, none), (clean.clone(), Pinches::default()));
        // A tetrahedron on the corner vertex only, and one on the edge 25-26 only.
        let at_vertex = box_with(&[[3.0, 2.0, 2.0], [2.0, 3.0, 2.0], [2.0, 2.0, 3.0]], &[[26, 27, 28, 29]]);
        let along_edge = box_with(&[[1.5, 2.8, 2.2], [1.5, 2.2, 2.8]], &[[25, 26, 27, 28]]);
        for (name, m, nodes) in [("vertex", at_vertex, 3), ("edge", along_edge, 2)] {
            let (out, p) = close_pinches(m.clone());
            assert_eq!((p.tets, p.nodes), (1, nodes), "{name}: {p:?}");
            let hanging = m.tets.last().expect("added").map(|n| m.nodes[n as usize]);
            assert!((p.volume - tet_signed_volume(hanging).abs()).abs() < 1e-12, "{name}: {p:?}");
            assert_eq!(out, clean, "{name}: the box is left as it was, its nodes in their order");
        }
    }

    #[test]
    fn detached_fragments_go_and_pieces_of_a_size_stay() {
        let clean = box_with(&[], &[]);
        let far = [[10.0, 0.0, 0.0], [10.5, 0.0, 0.0], [10.0, 0.5, 0.0], [10.0, 0.0, 0.5]];
        let (out, f) = drop_fragments(box_with(&far, &[[27, 28, 29, 30]]));
        assert_eq!((f.pieces, f.tets), (1, 1), "{f:?}");
        assert!((f.volume - 0.5f64.powi(3) / 6.0).abs() < 1e-12);
        assert_eq!(out, clean);
        // Two boxes of the same size, apart: both stay.
        let mut two = clean.clone();
        let n = two.nodes.len() as u32;
        two.nodes.extend(clean.nodes.iter().map(|p| [p[0] + 5.0, p[1], p[2]]));
        two.tets.extend(clean.tets.iter().map(|t| t.map(|i| i + n)));
        let (kept, none) = drop_fragments(two.clone());
        assert_eq!((kept, none), (two, Fragments::default()));
    }

    #[test]
    fn sphere_meets_the_bound_and_interior_tetrahedra_are_the_lattice_s() {
        let s = sphere(1.0, 48, 96);
        assert!(s.signed_volume() > 0.0);
        let h = 0.15;
        let (m, r) = mesh(&s, Resolution::Spacing(h)).expect("mesh");
        println!("{r}");
        assert!(r.min_dihedral_deg >= MIN_DIHEDRAL_DEG && r.max_dihedral_deg <= MAX_DIHEDRAL_DEG, "{r}");
        assert!(m.tets.iter().all(|t| tet_signed_volume(t.map(|v| m.nodes[v as usize])) > 0.0));
        // Tetrahedra with all four nodes on the lattice are BCC ones: 60 and 90 degrees.
        let origin = s.bounds().0.map(|x| x - h);
        let on_lattice = |p: [f64; 3]| {
            let c = [0, 1, 2].map(|k| (p[k] - origin[k]) / (0.5 * h));
            c.iter().all(|x| (x - x.round()).abs() < 1e-9)
        };
        let mut lattice_tets = 0;
        for t in &m.tets {
            let p = t.map(|v| m.nodes[v as usize]);
            if p.iter().all(|&q| on_lattice(q)) {
                lattice_tets += 1;
                for d in dihedral_angles(p) {
                    assert!((d - 60.0).abs() < 1e-6 || (d - 90.0).abs() < 1e-6, "{d}");
                }
            }
        }
        assert!(lattice_tets > m.tets.len() / 3, "{lattice_tets} of {}", m.tets.len());
        assert!((r.volume / r.surface_volume - 1.0).abs() < 0.01, "{r}");
        assert!(r.boundary_to_surface_max < 1e-9, "{r}");
        assert!(r.surface_to_boundary_max < 0.1 * h, "{r}");
        assert!(r.cut_points > 0 && r.warped > 0);
    }

    #[test]
    fn target_node_count_is_met_and_volume_converges() {
        let s = sphere(1.0, 64, 128);
        let mut last = f64::INFINITY;
        for target in [2_000, 10_000, 50_000] {
            let (m, r) = mesh(&s, Resolution::TargetNodes(target)).expect("mesh");
            let err = (r.volume / r.surface_volume - 1.0).abs();
            println!(
                "target {target}: {} nodes, spacing {:.4}, volume error {:.3}%, dihedral {:.1}..{:.1}",
                m.nodes.len(),
                r.spacing,
                100.0 * err,
                r.min_dihedral_deg,
                r.max_dihedral_deg
            );
            assert!((m.nodes.len() as f64 / target as f64 - 1.0).abs() < 0.1, "{} nodes for {target}", m.nodes.len());
            assert!(err < last, "volume error must fall with refinement");
            assert!(err < 0.02);
            last = err;
        }
    }

    #[test]
    fn inward_orientation_and_overlap_mesh_as_the_union() {
        let a = sphere(1.0, 32, 64);
        let mut flipped = a.clone();
        for t in &mut flipped.triangles {
            t.swap(1, 2);
        }
        let (ma, _) = mesh(&a, Resolution::Spacing(0.25)).expect("mesh");
        let (mb, _) = mesh(&flipped, Resolution::Spacing(0.25)).expect("mesh");
        assert_eq!(ma.tets.len(), mb.tets.len());
        // Two overlapping spheres in one surface: the union, counted once.
        let mut two = a.clone();
        let off = two.vertices.len() as u32;
        two.vertices.extend(a.vertices.iter().map(|p| [p[0] + 0.5, p[1], p[2]]));
        two.triangles.extend(a.triangles.iter().map(|t| t.map(|v| v + off)));
        let (mu, ru) = mesh(&two, Resolution::Spacing(0.1)).expect("mesh");
        // Union of two unit spheres 0.5 apart: 2 (4/3 pi) - lens; lens volume for d = 0.5.
        let d: f64 = 0.5;
        let lens = std::f64::consts::PI * (4.0 + d) * (2.0 - d).powi(2) / 12.0;
        let union = 2.0 * 4.0 / 3.0 * std::f64::consts::PI - lens;
        println!("union mesh volume {:.4} vs exact {union:.4} ({} tets)\n{ru}", ru.volume, mu.tets.len());
        assert!((ru.volume / union - 1.0).abs() < 0.01);
        assert!(ru.min_dihedral_deg >= MIN_DIHEDRAL_DEG && ru.max_dihedral_deg <= MAX_DIHEDRAL_DEG, "{ru}");
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(matches!(mesh(&Surface::default(), Resolution::TargetNodes(100)), Err(StuffingError::NoFaces { .. })));
        let mut s = sphere(1.0, 8, 8);
        s.vertices[3][1] = f64::NAN;
        assert_eq!(mesh(&s, Resolution::Spacing(0.1)), Err(StuffingError::NonFinite { vertex: 3 }));
        let s = sphere(1.0, 8, 8);
        assert!(matches!(mesh(&s, Resolution::Spacing(1e-4)), Err(StuffingError::TooFine { .. })));
        for h in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(mesh(&s, Resolution::Spacing(h)), Err(StuffingError::BadSpacing { .. })));
        }
        let mut s = sphere(1.0, 8, 8);
        s.triangles[2][0] = 1000;
        assert!(matches!(mesh(&s, Resolution::Spacing(0.1)), Err(StuffingError::BadIndex { triangle: 2, .. })));
        // Coordinates of 1e300: finite, but the volume overflows; its own message.
        let mut s = sphere(1.0, 8, 8);
        s.vertices.iter_mut().flatten().for_each(|x| *x *= 1e300);
        assert!(matches!(mesh(&s, Resolution::Spacing(0.1)), Err(StuffingError::Overflow { .. })));
    }

    /// A plate thinner than the spacing has no lattice point inside: an error that says so and
    /// what to ask for, not an empty mesh (before: 0 nodes, 0 tetrahedra, no error).
    #[test]
    fn a_plate_thinner_than_the_spacing_is_an_error_that_says_so() {
        let (lo, hi) = ([0.0, 0.0, 0.0], [1.0, 1.0, 0.001]);
        let v: Vec<[f64; 3]> = (0..8).map(|i| [0, 1, 2].map(|k| if i >> k & 1 == 1 { hi[k] } else { lo[k] })).collect();
        // The box's twelve outward triangles (vertex i has bit k set when at hi on axis k).
        let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
        let triangles = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
        let plate = Surface { vertices: v, triangles };
        assert!((plate.signed_volume() - 0.001).abs() < 1e-12, "outward: {}", plate.signed_volume());
        let err = mesh(&plate, Resolution::Spacing(0.1)).expect_err("nothing inside");
        assert!(
            matches!(err, StuffingError::NothingInside { thinnest, .. } if (thinnest - 0.001).abs() < 1e-12),
            "{err}"
        );
        assert!(err.to_string().contains("thinner than the spacing"), "{err}");
    }

    #[test]
    fn one_thread_and_many_give_the_same_mesh() {
        let s = sphere(1.0, 32, 64);
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
        let four = rayon::ThreadPoolBuilder::new().num_threads(4).build().expect("pool");
        let (m1, r1) = one.install(|| mesh(&s, Resolution::TargetNodes(5_000))).expect("mesh");
        let (m4, r4) = four.install(|| mesh(&s, Resolution::TargetNodes(5_000))).expect("mesh");
        assert_eq!(m1, m4);
        assert_eq!(
            (r1.min_dihedral_deg, r1.max_dihedral_deg, r1.radius_ratio_histogram),
            (r4.min_dihedral_deg, r4.max_dihedral_deg, r4.radius_ratio_histogram)
        );
        // Sums may add up in another order.
        assert!((r1.volume - r4.volume).abs() < 1e-12 * r1.volume);
        assert_eq!(r1.surface_to_boundary_max, r4.surface_to_boundary_max);
    }

    /// Records every update; cancels after `cancel_after` of them.
    struct Recorder {
        log: Mutex<Vec<(String, f64)>>,
        cancel_after: usize,
    }

    impl Progress for Recorder {
        fn update(&self, stage: &str, fraction: f64) {
            if let Ok(mut l) = self.log.lock() {
                l.push((stage.to_string(), fraction));
            }
        }
        fn cancelled(&self) -> bool {
            self.log.lock().map(|l| l.len() > self.cancel_after).unwrap_or(true)
        }
    }

    #[test]
    fn progress_is_reported_and_cancel_stops() {
        let s = sphere(1.0, 32, 64);
        let rec = Recorder { log: Mutex::new(Vec::new()), cancel_after: usize::MAX };
        mesh_with(&s, Resolution::TargetNodes(20_000), &rec).expect("mesh");
        let log = rec.log.into_inner().expect("log");
        for stage in ["winding numbers (sizing pass)", "winding numbers", "cut points", "warping", "stencils"] {
            let f: Vec<f64> = log.iter().filter(|(s, _)| s == stage).map(|(_, f)| *f).collect();
            assert!(f.len() >= 2, "{stage}: {f:?}");
            assert!(f.iter().all(|x| (0.0..=1.0).contains(x)) && f[f.len() - 1] == 1.0, "{stage}: {f:?}");
        }
        assert!(log.iter().any(|(s, _)| s == "boundary distance"));
        for after in [0, 3, 30, 200] {
            let rec = Recorder { log: Mutex::new(Vec::new()), cancel_after: after };
            assert_eq!(mesh_with(&s, Resolution::TargetNodes(20_000), &rec), Err(StuffingError::Cancelled), "{after}");
        }
    }
}
