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
//!    enclose, and an inward-oriented surface meshes the same as an outward one.
//! 2. **Cut points.** The BCC edges are the 6 axis-aligned "long" edges from each lattice point
//!    to its neighbours of the same kind (length `h`) and the 8 "short" diagonal edges between a
//!    centre and the corners of its cell (length `h sqrt(3) / 2`). On each edge with an inside
//!    and an outside end, the cut point is where the surface leaves the inside along the edge:
//!    the first crossing (exact segment-triangle tests against triangles binned in a grid) at
//!    which the winding number, followed from the inside end, reaches zero.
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
//!
//! **Quality.** With the paper's parameters for the uniform lattice, `ALPHA_LONG = 0.24999` and
//! `ALPHA_SHORT = 0.41189`, the paper proves every dihedral angle of the output lies between
//! [`MIN_DIHEDRAL_DEG`] = 10.7 and [`MAX_DIHEDRAL_DEG`] = 164.8 degrees, whatever the surface
//! (the tests check it on analytic and real surfaces). Tetrahedra inside, away from the
//! boundary, are the lattice's own: 60 and 90 degrees. The mesh boundary interpolates the
//! surface: its vertices lie on the surface; features thinner than the lattice spacing (sulci)
//! are bridged or cut off, which [`MeshReport`] measures. Measured volume errors at 10,000
//! nodes: 0.1-0.3% on smooth surfaces (sphere, torus, the head, inner skull and MNI152 brain),
//! +5% on a pial surface (sulci narrower than the 5 mm spacing are filled), -9% on a white
//! matter surface (thin gyral blades are cut); at 100,000 nodes +3% and -1%.
//!
//! Every long step reports to a [`Progress`] and stops when it asks ([`mesh_with`]).

use rayon::prelude::*;

use crate::Surface;
use crate::inside::InsideTest;
pub use crate::progress::{NoProgress, Progress};
use crate::progress::{Stage, Suffixed};
use crate::spatial::TriangleGrid;

/// Warping threshold on long (axis-aligned) lattice edges, as a fraction of their length.
pub const ALPHA_LONG: f64 = 0.24999;
/// Warping threshold on short (diagonal) lattice edges, as a fraction of their length.
pub const ALPHA_SHORT: f64 = 0.41189;
/// The smallest dihedral angle the paper proves for these thresholds, degrees.
pub const MIN_DIHEDRAL_DEG: f64 = 10.7;
/// The largest dihedral angle the paper proves for these thresholds, degrees.
pub const MAX_DIHEDRAL_DEG: f64 = 164.8;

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

/// Quality and fidelity figures of a mesh. Distances are in the surface's unit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeshReport {
    /// Lattice spacing used.
    pub spacing: f64,
    /// Nodes.
    pub nodes: usize,
    /// Tetrahedra.
    pub tets: usize,
    /// Cut points (where the surface crosses a lattice edge) that became nodes.
    pub cut_points: usize,
    /// Lattice points warped onto the surface.
    pub warped: usize,
    /// Smallest dihedral angle, degrees.
    pub min_dihedral_deg: f64,
    /// Largest dihedral angle, degrees.
    pub max_dihedral_deg: f64,
    /// Radius ratio (3 inradius / circumradius, 1 for a regular tetrahedron) histogram over
    /// [0, 1] in 10 bins.
    pub radius_ratio_histogram: [usize; 10],
    /// Mesh volume.
    pub volume: f64,
    /// Volume the surface encloses (|signed volume|).
    pub surface_volume: f64,
    /// Largest distance from a vertex of the mesh boundary to the surface.
    pub boundary_to_surface_max: f64,
    /// Mean distance from the vertices of the mesh boundary to the surface.
    pub boundary_to_surface_mean: f64,
    /// Largest distance from the centroid of a boundary face to the surface (how far the flat
    /// faces stray from a curved surface).
    pub boundary_centroid_to_surface_max: f64,
    /// Largest distance from a vertex of the surface to the mesh boundary (what the mesh misses:
    /// features thinner than the spacing).
    pub surface_to_boundary_max: f64,
    /// Mean distance from the vertices of the surface to the mesh boundary.
    pub surface_to_boundary_mean: f64,
}

impl std::fmt::Display for MeshReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "isosurface stuffing, BCC spacing {:.4}: {} nodes, {} tetrahedra ({} cut points, {} lattice points warped)",
            self.spacing, self.nodes, self.tets, self.cut_points, self.warped
        )?;
        writeln!(
            f,
            "dihedral angles {:.1} .. {:.1} degrees (bound {MIN_DIHEDRAL_DEG} .. {MAX_DIHEDRAL_DEG})",
            self.min_dihedral_deg, self.max_dihedral_deg
        )?;
        writeln!(f, "radius ratio histogram (0..1 in tenths): {:?}", self.radius_ratio_histogram)?;
        writeln!(
            f,
            "volume {:.6e} vs surface {:.6e} ({:+.2}%)",
            self.volume,
            self.surface_volume,
            100.0 * (self.volume / self.surface_volume - 1.0)
        )?;
        write!(
            f,
            "boundary vertices to surface: max {:.3e}, mean {:.3e} (face centroids: max {:.3e}); \
             surface vertices to boundary: max {:.3e}, mean {:.3e}",
            self.boundary_to_surface_max,
            self.boundary_to_surface_mean,
            self.boundary_centroid_to_surface_max,
            self.surface_to_boundary_max,
            self.surface_to_boundary_mean
        )
    }
}

/// Why meshing failed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StuffingError {
    /// Nothing to mesh.
    #[error("the surface is empty or encloses no volume ({triangles} triangles, volume {volume:e})")]
    Empty {
        /// Triangles.
        triangles: usize,
        /// Enclosed volume.
        volume: f64,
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
    /// The caller asked to stop ([`Progress::cancelled`]).
    #[error("meshing was cancelled")]
    Cancelled,
}

const MAX_CELLS: u64 = 64_000_000;

/// Meshes the inside of `surface`; see the [module](self) docs.
pub fn mesh(surface: &Surface, resolution: Resolution) -> Result<(TetMeshOut, MeshReport), StuffingError> {
    mesh_with(surface, resolution, &NoProgress)
}

/// [`mesh`], reporting each long step to `progress` and stopping with
/// [`StuffingError::Cancelled`] when it asks to.
pub fn mesh_with(
    surface: &Surface,
    resolution: Resolution,
    progress: &dyn Progress,
) -> Result<(TetMeshOut, MeshReport), StuffingError> {
    if let Some(v) = surface.vertices.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
        return Err(StuffingError::NonFinite { vertex: v });
    }
    let nv = surface.vertices.len();
    if let Some(t) = surface.triangles.iter().position(|t| t.iter().any(|&i| i as usize >= nv)) {
        return Err(StuffingError::BadIndex { triangle: t, vertices: nv });
    }
    let volume = surface.signed_volume().abs();
    if surface.triangles.is_empty() || volume.is_nan() || volume <= 0.0 {
        return Err(StuffingError::Empty { triangles: surface.triangles.len(), volume });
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
    let stuffer = Stuffer::new(surface, &inside, h, progress)?;
    let out = stuffer.stencils(progress)?;
    let report = stuffer.report(&out, surface, volume, progress)?;
    Ok((out, report))
}

/// The BCC lattice: corners `(2i, 2j, 2k)` and centres `(2i+1, 2j+1, 2k+1)` in doubled integer
/// coordinates, at `origin + coordinate * h / 2`; `n` cells along each axis.
struct Lattice {
    origin: [f64; 3],
    h: f64,
    n: [usize; 3],
}

/// Neighbours along long edges, doubled coordinates.
const LONG: [[i64; 3]; 6] = [[2, 0, 0], [-2, 0, 0], [0, 2, 0], [0, -2, 0], [0, 0, 2], [0, 0, -2]];
/// Neighbours along short edges, doubled coordinates.
const SHORT: [[i64; 3]; 8] =
    [[1, 1, 1], [1, 1, -1], [1, -1, 1], [1, -1, -1], [-1, 1, 1], [-1, 1, -1], [-1, -1, 1], [-1, -1, -1]];

fn add(a: [i64; 3], b: [i64; 3]) -> [i64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

impl Lattice {
    fn new(surface: &Surface, h: f64) -> Result<Self, StuffingError> {
        let (lo, hi) = surface.bounds();
        // One cell of margin on every side: the lattice's own boundary is outside.
        let origin = [lo[0] - h, lo[1] - h, lo[2] - h];
        let cells = [0, 1, 2].map(|k| ((hi[k] - lo[k]) / h).ceil() + 2.0);
        let count = cells.iter().product::<f64>();
        if count.is_nan() || count > MAX_CELLS as f64 {
            return Err(StuffingError::TooFine {
                spacing: h,
                cells: count.min(u64::MAX as f64) as u64,
                limit: MAX_CELLS,
            });
        }
        Ok(Self { origin, h, n: cells.map(|c| c as usize) })
    }

    fn corners(&self) -> usize {
        (self.n[0] + 1) * (self.n[1] + 1) * (self.n[2] + 1)
    }

    fn total(&self) -> usize {
        self.corners() + self.n[0] * self.n[1] * self.n[2]
    }

    /// Point id (corners first, then centres; `z` varies fastest so that columns are
    /// contiguous), if `c` is a lattice point.
    fn id(&self, c: [i64; 3]) -> Option<u32> {
        let odd = c[0] & 1;
        if c[1] & 1 != odd || c[2] & 1 != odd {
            return None;
        }
        let [n0, n1, n2] = self.n.map(|x| x as i64);
        let [i, j, k] = c.map(|x| (x - odd).div_euclid(2));
        if odd == 0 {
            ((0..=n0).contains(&i) && (0..=n1).contains(&j) && (0..=n2).contains(&k))
                .then(|| (k + (n2 + 1) * (i + (n0 + 1) * j)) as u32)
        } else {
            ((0..n0).contains(&i) && (0..n1).contains(&j) && (0..n2).contains(&k))
                .then(|| (self.corners() as i64 + k + n2 * (i + n0 * j)) as u32)
        }
    }

    fn coord(&self, id: u32) -> [i64; 3] {
        let id = id as usize;
        let [n0, _, n2] = self.n;
        if id < self.corners() {
            let (k, r) = (id % (n2 + 1), id / (n2 + 1));
            [2 * (r % (n0 + 1)), 2 * (r / (n0 + 1)), 2 * k].map(|x| x as i64)
        } else {
            let c = id - self.corners();
            let (k, r) = (c % n2, c / n2);
            [2 * (r % n0) + 1, 2 * (r / n0) + 1, 2 * k + 1].map(|x| x as i64)
        }
    }

    fn position(&self, c: [i64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|k| self.origin[k] + c[k] as f64 * 0.5 * self.h)
    }

    /// The 14 lattice neighbours of `c` that exist, with whether the edge is long.
    fn neighbours(&self, c: [i64; 3]) -> impl Iterator<Item = (u32, bool)> + '_ {
        let long = LONG.iter().map(move |d| (add(c, *d), true));
        let short = SHORT.iter().map(move |d| (add(c, *d), false));
        long.chain(short).filter_map(|(q, l)| self.id(q).map(|id| (id, l)))
    }
}

/// Whether the quadrilateral on the lattice face `(p, q, n)`, with `p`-`q` a long edge whose
/// ends are inside and `n` outside, is split by the diagonal from `p` to the cut point on
/// `q`-`n` (otherwise from `q` to the cut point on `p`-`n`). Swapping `p` and `q` gives the
/// other answer, so both lattice tetrahedra sharing the face agree; and the answer alternates
/// between the four faces around the long edge, so the two that one tetrahedron holds are
/// split from opposite ends.
fn diagonal_from_first(p: [i64; 3], q: [i64; 3], n: [i64; 3]) -> bool {
    let a = (0..3).find(|&k| p[k] != q[k]).unwrap_or(0);
    let (b, c) = ((a + 1) % 3, (a + 2) % 3);
    ((p[a] > q[a]) as u32 + (n[b] > p[b]) as u32 + (n[c] > p[c]) as u32).is_multiple_of(2)
}

/// Marks a node reference as a cut point index rather than a lattice point id.
const CUT: u32 = 1 << 31;

/// A lattice with its signs, cut points and warped points: stages 1-3.
struct Stuffer<'a> {
    lattice: Lattice,
    inside: &'a InsideTest,
    /// +1 inside, -1 outside, 0 warped onto the surface.
    sign: Vec<i8>,
    /// Edge keys (`min id << 32 | max id`) of the cut lattice edges, ascending.
    cut_keys: Vec<u64>,
    cut_points: Vec<[f64; 3]>,
    alive: Vec<bool>,
    /// Warped lattice points and where they went, by id.
    warped: Vec<(u32, [f64; 3])>,
}

fn edge_key(a: u32, b: u32) -> u64 {
    ((a.min(b) as u64) << 32) | a.max(b) as u64
}

fn lerp(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [0, 1, 2].map(|k| a[k] + t * (b[k] - a[k]))
}

fn cancelled() -> StuffingError {
    StuffingError::Cancelled
}

/// Stage 1: the winding number at every lattice point, column by column.
fn winding_numbers(lattice: &Lattice, inside: &InsideTest, progress: &dyn Progress) -> Result<Vec<i32>, StuffingError> {
    let (n, o, h) = (lattice.n, lattice.origin, lattice.h);
    let corner_z: Vec<f64> = (0..=n[2]).map(|k| o[2] + k as f64 * h).collect();
    let centre_z: Vec<f64> = (0..n[2]).map(|k| o[2] + (k as f64 + 0.5) * h).collect();
    let mut winding = vec![0i32; lattice.total()];
    let stage = Stage::new(progress, "winding numbers", (n[0] + 1) * (n[1] + 1) + n[0] * n[1]);
    let (corner_w, centre_w) = winding.split_at_mut(lattice.corners());
    corner_w.par_chunks_mut(n[2] + 1).enumerate().try_for_each_init(Vec::new, |crossings, (c, out)| {
        let (i, j) = (c % (n[0] + 1), c / (n[0] + 1));
        inside.column(o[0] + i as f64 * h, o[1] + j as f64 * h, &corner_z, out, crossings);
        stage.tick(1).then_some(()).ok_or_else(cancelled)
    })?;
    centre_w.par_chunks_mut(n[2]).enumerate().try_for_each_init(Vec::new, |crossings, (c, out)| {
        let (i, j) = (c % n[0], c / n[0]);
        inside.column(o[0] + (i as f64 + 0.5) * h, o[1] + (j as f64 + 0.5) * h, &centre_z, out, crossings);
        stage.tick(1).then_some(()).ok_or_else(cancelled)
    })?;
    stage.finish().then_some(()).ok_or_else(cancelled)?;
    Ok(winding)
}

impl<'a> Stuffer<'a> {
    fn new(surface: &Surface, inside: &'a InsideTest, h: f64, progress: &dyn Progress) -> Result<Self, StuffingError> {
        let lattice = Lattice::new(surface, h)?;
        let winding = winding_numbers(&lattice, inside, progress)?;
        let mut sign: Vec<i8> = winding.par_iter().map(|&w| if w != 0 { 1 } else { -1 }).collect();

        // 2. Cut points on the edges from an inside point to an outside one.
        let mut cuts: Vec<(u64, u32, u32)> = (0..lattice.total() as u32)
            .into_par_iter()
            .filter(|&v| winding[v as usize] != 0)
            .flat_map_iter(|v| {
                let lattice = &lattice;
                let winding = &winding;
                lattice
                    .neighbours(lattice.coord(v))
                    .filter(move |&(u, _)| winding[u as usize] == 0)
                    .map(move |(u, _)| (edge_key(v, u), v, u))
            })
            .collect();
        cuts.par_sort_unstable_by_key(|c| c.0);
        let tris = surface.triangles.iter().map(|t| t.map(|i| surface.vertices[i as usize])).collect();
        let grid = TriangleGrid::new(tris, 0.5 * h);
        let jitter = inside.jitter();
        let shift = |p: [f64; 3]| [p[0] + jitter[0], p[1] + jitter[1], p[2] + jitter[2]];
        let stage = Stage::new(progress, "cut points", cuts.len());
        let cut_points: Vec<[f64; 3]> = cuts
            .par_iter()
            .map_init(Vec::new, |crossings, &(_, a, b)| {
                // The same offset points the winding numbers were computed at.
                let (pa, pb) = (lattice.position(lattice.coord(a)), lattice.position(lattice.coord(b)));
                let (qa, qb) = (shift(pa), shift(pb));
                grid.crossings(qa, qb, crossings);
                let mut w = winding[a as usize];
                let t = crossings
                    .iter()
                    .find_map(|&(t, s, _)| {
                        w += s;
                        (w == 0).then_some(t)
                    })
                    // Crossings that disagree with the winding numbers (the surface within
                    // rounding of an end): the one nearest the inside end, else bisection.
                    .or_else(|| crossings.first().map(|c| c.0))
                    .unwrap_or_else(|| {
                        let (mut lo, mut hi) = (0.0, 1.0);
                        for _ in 0..50 {
                            let mid = 0.5 * (lo + hi);
                            if inside.contains(lerp(pa, pb, mid)) {
                                lo = mid;
                            } else {
                                hi = mid;
                            }
                        }
                        0.5 * (lo + hi)
                    });
                stage.tick(1).then(|| lerp(qa, qb, t)).ok_or_else(cancelled)
            })
            .collect::<Result<_, _>>()?;
        stage.finish().then_some(()).ok_or_else(cancelled)?;
        drop(winding);
        let cut_keys: Vec<u64> = cuts.iter().map(|c| c.0).collect();
        let mut alive = vec![true; cuts.len()];

        // 3. Warp the lattice points that cut points violate, in id order.
        let mut ends: Vec<u32> = cuts.iter().flat_map(|c| [c.1, c.2]).collect();
        ends.par_sort_unstable();
        ends.dedup();
        let find = |keys: &[u64], a: u32, b: u32| keys.binary_search(&edge_key(a, b)).ok();
        let (long, short) = (ALPHA_LONG * h, ALPHA_SHORT * h * 3f64.sqrt() / 2.0);
        let stage = Stage::new(progress, "warping", ends.len());
        let mut warped = Vec::new();
        for (done, &v) in ends.iter().enumerate() {
            let c = lattice.coord(v);
            let p = lattice.position(c);
            let mut best: Option<(f64, usize)> = None;
            for (u, is_long) in lattice.neighbours(c) {
                if let Some(e) = find(&cut_keys, v, u).filter(|&e| alive[e]) {
                    let q = cut_points[e];
                    let d = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt();
                    if d < if is_long { long } else { short } && best.is_none_or(|b| d < b.0) {
                        best = Some((d, e));
                    }
                }
            }
            if let Some((_, e)) = best {
                sign[v as usize] = 0;
                warped.push((v, cut_points[e]));
                for (u, _) in lattice.neighbours(c) {
                    if let Some(e) = find(&cut_keys, v, u) {
                        alive[e] = false;
                    }
                }
            }
            if done % 1024 == 1023 && !stage.tick(1024) {
                return Err(StuffingError::Cancelled);
            }
        }
        stage.finish().then_some(()).ok_or_else(cancelled)?;
        Ok(Self { lattice, inside, sign, cut_keys, cut_points, alive, warped })
    }

    /// Nodes the stencils will make: lattice points inside or on the surface, and cut points.
    fn node_count(&self) -> usize {
        self.sign.iter().filter(|&&s| s >= 0).count() + self.alive.iter().filter(|&&a| a).count()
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
            self.lattice.position(self.lattice.coord(v))
        }
    }

    fn position(&self, r: u32) -> [f64; 3] {
        if r & CUT != 0 { self.cut_points[(r & !CUT) as usize] } else { self.lattice_position(r) }
    }

    /// Stage 4: the output tetrahedra of each lattice tetrahedron, compacted and oriented.
    fn stencils(&self, progress: &dyn Progress) -> Result<TetMeshOut, StuffingError> {
        let n = self.lattice.n;
        let stage = Stage::new(progress, "stencils", n[2]);
        let slabs: Vec<Vec<[u32; 4]>> = (0..n[2])
            .into_par_iter()
            .map(|k| {
                let mut out = Vec::new();
                for j in 0..n[1] {
                    for i in 0..n[0] {
                        let c1 = [2 * i + 1, 2 * j + 1, 2 * k + 1].map(|x| x as i64);
                        for a in 0..3 {
                            let mut c2 = c1;
                            c2[a] += 2;
                            let Some(v2) = self.lattice.id(c2) else { continue };
                            let v1 = self.lattice.id(c1).expect("a cell centre");
                            // The square of the shared face, in order around it.
                            let (b, c) = ((a + 1) % 3, (a + 2) % 3);
                            let square = [(-1, -1), (1, -1), (1, 1), (-1, 1)].map(|(db, dc)| {
                                let mut q = c1;
                                q[a] += 1;
                                q[b] += db;
                                q[c] += dc;
                                q
                            });
                            for e in 0..4 {
                                let cs = [c1, c2, square[e], square[(e + 1) % 4]];
                                let s0 = self.lattice.id(cs[2]).expect("a corner");
                                let s1 = self.lattice.id(cs[3]).expect("a corner");
                                self.fill(cs, [v1, v2, s0, s1], &mut out);
                            }
                        }
                    }
                }
                stage.tick(1).then_some(out).ok_or_else(cancelled)
            })
            .collect::<Result<_, _>>()?;
        stage.finish().then_some(()).ok_or_else(cancelled)?;

        // Compact: nodes in order of first use.
        let mut lattice_node = vec![u32::MAX; self.lattice.total()];
        let mut cut_node = vec![u32::MAX; self.cut_points.len()];
        let mut nodes = Vec::new();
        let mut tets = Vec::with_capacity(slabs.iter().map(Vec::len).sum());
        for t in slabs.into_iter().flatten() {
            let mut q = t.map(|r| {
                let slot =
                    if r & CUT != 0 { &mut cut_node[(r & !CUT) as usize] } else { &mut lattice_node[r as usize] };
                if *slot == u32::MAX {
                    *slot = nodes.len() as u32;
                    nodes.push(self.position(r));
                }
                *slot
            });
            if signed_volume(q.map(|v| nodes[v as usize])) < 0.0 {
                q.swap(2, 3);
            }
            tets.push(q);
        }
        Ok(TetMeshOut { nodes, tets })
    }

    /// The stencil of one lattice tetrahedron: vertices `v` at lattice coordinates `cs`, where
    /// `v[0]`-`v[1]` and `v[2]`-`v[3]` are its long edges. Pushes node references.
    fn fill(&self, cs: [[i64; 3]; 4], v: [u32; 4], out: &mut Vec<[u32; 4]>) {
        let s = v.map(|x| self.sign[x as usize]);
        let (np, nn) = (s.iter().filter(|&&x| x > 0).count(), s.iter().filter(|&&x| x < 0).count());
        if np == 0 && nn > 0 {
            return;
        }
        if nn == 0 {
            if np == 0 {
                // All four on the surface: inside or outside by the centroid. The paper's bound
                // does not cover these (they can be slivers): one outside it is left out, a
                // dent between points of the surface.
                let p = v.map(|x| self.lattice_position(x));
                let c = [0, 1, 2].map(|k| 0.25 * (p[0][k] + p[1][k] + p[2][k] + p[3][k]));
                let good = dihedral_angles(p).iter().all(|d| (MIN_DIHEDRAL_DEG..=MAX_DIHEDRAL_DEG).contains(d));
                if !good || !self.inside.contains(c) {
                    return;
                }
            }
            out.push(v);
            return;
        }
        let cut = |a: usize, b: usize| self.cut(v[a], v[b]);
        // The other end of the long edge at `i`.
        let partner = |i: usize| i ^ 1;
        let mut positive = [0usize; 4];
        for (slot, i) in positive.iter_mut().zip((0..4).filter(|&i| s[i] > 0)) {
            *slot = i;
        }
        match np {
            1 => {
                let p = positive[0];
                let mut t = v;
                for o in 0..4 {
                    if s[o] < 0 {
                        t[o] = cut(p, o);
                    }
                }
                out.push(t);
            }
            3 => {
                // + + + -: a prism between the face of the three + and the three cut points.
                // `n` is the - vertex, `m` its long-edge partner, `p`-`q` the other long edge.
                let n = (0..4).find(|&i| s[i] < 0).unwrap_or(0);
                let (m, mut p, mut q) = (partner(n), n ^ 2, n ^ 3);
                if diagonal_from_first(cs[p], cs[q], cs[n]) {
                    std::mem::swap(&mut p, &mut q);
                }
                let (cpn, cqn, cmn) = (cut(p, n), cut(q, n), cut(m, n));
                out.push([v[p], v[q], v[m], cmn]);
                out.push([v[p], v[q], cpn, cmn]);
                out.push([v[q], cpn, cqn, cmn]);
            }
            _ => {
                let (a, b) = (positive[0], positive[1]);
                match (partner(a) == b, nn) {
                    (true, 2) => {
                        // + + on one long edge, - - on the other: a prism along the + edge.
                        let (mut p, mut q, n, k) = (a, b, a ^ 2, a ^ 3);
                        if diagonal_from_first(cs[p], cs[q], cs[n]) {
                            std::mem::swap(&mut p, &mut q);
                        }
                        debug_assert!(diagonal_from_first(cs[p], cs[q], cs[k]));
                        let (cpn, cqn, cpk, cqk) = (cut(p, n), cut(q, n), cut(p, k), cut(q, k));
                        out.push([v[p], v[q], cpn, cqk]);
                        out.push([v[q], cpn, cqk, cqn]);
                        out.push([v[p], cpn, cpk, cqk]);
                    }
                    (true, _) => {
                        // + + on one long edge, 0 and - on the other: a pyramid from the 0.
                        let (mut p, mut q) = (a, b);
                        let (z, n) = if s[a ^ 2] == 0 { (a ^ 2, a ^ 3) } else { (a ^ 3, a ^ 2) };
                        if diagonal_from_first(cs[p], cs[q], cs[n]) {
                            std::mem::swap(&mut p, &mut q);
                        }
                        let (cpn, cqn) = (cut(p, n), cut(q, n));
                        out.push([v[z], v[p], v[q], cpn]);
                        out.push([v[z], v[q], cqn, cpn]);
                    }
                    (false, 2) => {
                        // + + on a short edge, each with a - long-edge partner.
                        let (b_, d) = (partner(a), partner(b));
                        let (cab, cad, ccb, ccd) = (cut(a, b_), cut(a, d), cut(b, b_), cut(b, d));
                        out.push([v[a], cad, cab, ccd]);
                        out.push([v[b], ccb, cab, ccd]);
                        out.push([v[a], v[b], cab, ccd]);
                    }
                    (false, _) => {
                        // + + on a short edge; `x`'s partner is the 0, `y`'s the -.
                        let (x, y) = if s[partner(a)] == 0 { (a, b) } else { (b, a) };
                        let (z, n) = (partner(x), partner(y));
                        let (cyn, cxn) = (cut(y, n), cut(x, n));
                        out.push([v[z], v[x], v[y], cyn]);
                        out.push([v[z], v[x], cyn, cxn]);
                    }
                }
            }
        }
    }

    fn report(
        &self,
        m: &TetMeshOut,
        surface: &Surface,
        surface_volume: f64,
        progress: &dyn Progress,
    ) -> Result<MeshReport, StuffingError> {
        progress.update("quality", 0.0);
        let quality = m
            .tets
            .par_iter()
            .fold(
                || (f64::INFINITY, f64::NEG_INFINITY, [0usize; 10], 0.0),
                |(lo, hi, mut hist, vol), t| {
                    let p = t.map(|v| m.nodes[v as usize]);
                    let d = dihedral_angles(p);
                    let (dl, dh) = d.iter().fold((lo, hi), |(l, h), &x| (l.min(x), h.max(x)));
                    hist[((radius_ratio(p) * 10.0) as usize).min(9)] += 1;
                    (dl, dh, hist, vol + signed_volume(p))
                },
            )
            .reduce(
                || (f64::INFINITY, f64::NEG_INFINITY, [0usize; 10], 0.0),
                |a, b| (a.0.min(b.0), a.1.max(b.1), std::array::from_fn(|i| a.2[i] + b.2[i]), a.3 + b.3),
            );
        if progress.cancelled() {
            return Err(StuffingError::Cancelled);
        }
        let boundary = boundary_faces(m);
        let mut vertices: Vec<u32> = boundary.iter().flatten().copied().collect();
        vertices.par_sort_unstable();
        vertices.dedup();
        let used = {
            let mut used = vec![false; surface.vertices.len()];
            for t in &surface.triangles {
                for &i in t {
                    used[i as usize] = true;
                }
            }
            used
        };
        let surface_points: Vec<[f64; 3]> =
            surface.vertices.iter().zip(&used).filter(|(_, u)| **u).map(|(p, _)| *p).collect();
        let stage = Stage::new(progress, "boundary distance", vertices.len() + boundary.len() + surface_points.len());
        const CHUNK: usize = 4096;
        let distances = |points: &[[f64; 3]], grid: &TriangleGrid| -> Result<(f64, f64), StuffingError> {
            let (max, sum) = points
                .par_chunks(CHUNK)
                .map(|chunk| {
                    let d = chunk.iter().map(|&p| grid.distance(p)).fold((0.0f64, 0.0), |(m, s), d| (m.max(d), s + d));
                    stage.tick(chunk.len()).then_some(d).ok_or_else(cancelled)
                })
                .try_reduce(|| (0.0, 0.0), |a, b| Ok((a.0.max(b.0), a.1 + b.1)))?;
            Ok((max, sum / points.len().max(1) as f64))
        };
        // Cells of a few triangles for the distance to the surface.
        let edges: f64 = surface
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| surface.vertices[i as usize]);
                norm(sub(a, b)) + norm(sub(b, c)) + norm(sub(c, a))
            })
            .sum();
        let mean_edge = edges / (3 * surface.triangles.len()).max(1) as f64;
        let tris = surface.triangles.iter().map(|t| t.map(|i| surface.vertices[i as usize])).collect();
        let surface_grid = TriangleGrid::new(tris, (2.0 * mean_edge).max(self.lattice.h / 8.0));
        let vertex_points: Vec<[f64; 3]> = vertices.iter().map(|&v| m.nodes[v as usize]).collect();
        let (b_max, b_mean) = distances(&vertex_points, &surface_grid)?;
        let faces: Vec<[[f64; 3]; 3]> = boundary.iter().map(|f| f.map(|v| m.nodes[v as usize])).collect();
        let centroids: Vec<[f64; 3]> =
            faces.iter().map(|f| [0, 1, 2].map(|k| (f[0][k] + f[1][k] + f[2][k]) / 3.0)).collect();
        let (c_max, _) = distances(&centroids, &surface_grid)?;
        let boundary_grid = TriangleGrid::new(faces, self.lattice.h);
        let (s_max, s_mean) = distances(&surface_points, &boundary_grid)?;
        stage.finish().then_some(()).ok_or_else(cancelled)?;
        Ok(MeshReport {
            spacing: self.lattice.h,
            nodes: m.nodes.len(),
            tets: m.tets.len(),
            cut_points: self.alive.iter().filter(|&&a| a).count(),
            warped: self.warped.len(),
            min_dihedral_deg: quality.0,
            max_dihedral_deg: quality.1,
            radius_ratio_histogram: quality.2,
            volume: quality.3,
            surface_volume,
            boundary_to_surface_max: b_max,
            boundary_to_surface_mean: b_mean,
            boundary_centroid_to_surface_max: c_max,
            surface_to_boundary_max: s_max,
            surface_to_boundary_mean: s_mean,
        })
    }
}

/// The boundary of `m`: the faces that belong to one tetrahedron only, each with its node ids
/// ascending (so without orientation).
pub fn boundary_faces(m: &TetMeshOut) -> Vec<[u32; 3]> {
    let mut faces: Vec<[u32; 3]> = m
        .tets
        .par_iter()
        .flat_map_iter(|t| {
            [[t[1], t[2], t[3]], [t[0], t[2], t[3]], [t[0], t[1], t[3]], [t[0], t[1], t[2]]].map(|mut f| {
                f.sort_unstable();
                f
            })
        })
        .collect();
    faces.par_sort_unstable();
    let mut out = Vec::new();
    let mut i = 0;
    while i < faces.len() {
        let mut j = i + 1;
        while j < faces.len() && faces[j] == faces[i] {
            j += 1;
        }
        if j - i == 1 {
            out.push(faces[i]);
        }
        i = j;
    }
    out
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

fn signed_volume(p: [[f64; 3]; 4]) -> f64 {
    dot(sub(p[1], p[0]), cross(sub(p[2], p[0]), sub(p[3], p[0]))) / 6.0
}

/// Dihedral angles (degrees) of a tetrahedron at its 6 edges, in the order 01, 02, 03, 12, 13, 23.
pub fn dihedral_angles(p: [[f64; 3]; 4]) -> [f64; 6] {
    // At edge a-b, the angle between the other two vertices seen along the edge.
    const EDGES: [[usize; 4]; 6] = [[0, 1, 2, 3], [0, 2, 1, 3], [0, 3, 1, 2], [1, 2, 0, 3], [1, 3, 0, 2], [2, 3, 0, 1]];
    EDGES.map(|[a, b, c, d]| {
        let e = sub(p[b], p[a]);
        let ee = dot(e, e);
        let across = |q: [f64; 3]| {
            let w = sub(q, p[a]);
            let s = dot(w, e) / ee;
            [w[0] - s * e[0], w[1] - s * e[1], w[2] - s * e[2]]
        };
        let (u, v) = (across(p[c]), across(p[d]));
        norm(cross(u, v)).atan2(dot(u, v)).to_degrees()
    })
}

/// Radius ratio `3 r_in / r_circ` (1 for a regular tetrahedron, 0 for a flat one).
pub fn radius_ratio(p: [[f64; 3]; 4]) -> f64 {
    let v = signed_volume(p).abs();
    let area = |a: usize, b: usize, c: usize| 0.5 * norm(cross(sub(p[b], p[a]), sub(p[c], p[a])));
    let s = area(1, 2, 3) + area(0, 2, 3) + area(0, 1, 3) + area(0, 1, 2);
    let r_in = 3.0 * v / s;
    // Circumradius from the edge lengths: R = sqrt((aA+bB+cC)(aA+bB-cC)(aA-bB+cC)(-aA+bB+cC)) / (24 V).
    let l = |i: usize, j: usize| norm(sub(p[i], p[j]));
    let (a, b, c) = (l(0, 1) * l(2, 3), l(0, 2) * l(1, 3), l(0, 3) * l(1, 2));
    let prod = (a + b + c) * (a + b - c) * (a - b + c) * (-a + b + c);
    let r_circ = prod.max(0.0).sqrt() / (24.0 * v);
    3.0 * r_in / r_circ
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;

    use super::*;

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

    #[test]
    fn sphere_meets_the_bound_and_interior_tetrahedra_are_the_lattice_s() {
        let s = sphere(1.0, 48, 96);
        assert!(s.signed_volume() > 0.0);
        let h = 0.15;
        let (m, r) = mesh(&s, Resolution::Spacing(h)).expect("mesh");
        println!("{r}");
        assert!(r.min_dihedral_deg >= MIN_DIHEDRAL_DEG && r.max_dihedral_deg <= MAX_DIHEDRAL_DEG, "{r}");
        assert!(m.tets.iter().all(|t| signed_volume(t.map(|v| m.nodes[v as usize])) > 0.0));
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
        assert!(matches!(mesh(&Surface::default(), Resolution::TargetNodes(100)), Err(StuffingError::Empty { .. })));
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
    }

    #[test]
    fn lattice_classification_matches_the_inside_test() {
        let a = sphere(1.0, 24, 48);
        let mut two = a.clone();
        let off = two.vertices.len() as u32;
        // A second, inward sphere overlapping the first: winding numbers -1, 0 and 1.
        two.vertices.extend(a.vertices.iter().map(|p| [0.7 * p[0] + 0.6, 0.7 * p[1], 0.7 * p[2] + 0.2]));
        two.triangles.extend(a.triangles.iter().map(|t| [t[0] + off, t[2] + off, t[1] + off]));
        let inside = InsideTest::new(&two);
        let lattice = Lattice::new(&two, 0.07).expect("lattice");
        let w = winding_numbers(&lattice, &inside, &NoProgress).expect("winding");
        let mut seen = [0usize; 3];
        for (v, &w) in w.iter().enumerate() {
            let p = lattice.position(lattice.coord(v as u32));
            assert_eq!(w, inside.winding(p), "lattice point {v} at {p:?}");
            seen[(w + 1).clamp(0, 2) as usize] += 1;
        }
        assert!(seen.iter().all(|&n| n > 100), "{seen:?}");
        // Ids and coordinates are inverse.
        for v in (0..lattice.total() as u32).step_by(97) {
            assert_eq!(lattice.id(lattice.coord(v)), Some(v));
        }
    }

    #[test]
    fn the_parity_rule_is_symmetric_and_alternates_around_a_long_edge() {
        for (p, q) in [([0, 0, 0], [2, 0, 0]), ([1, 1, 1], [1, 3, 1]), ([4, 2, 6], [4, 2, 4])] {
            let a = (0..3).find(|&k| p[k] != q[k]).expect("a long edge");
            let (b, c) = ((a + 1) % 3, (a + 2) % 3);
            // The four lattice points around the edge, in order.
            let ring: Vec<[i64; 3]> = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
                .iter()
                .map(|&(db, dc)| {
                    let mut n = p;
                    n[a] = (p[a] + q[a]) / 2;
                    n[b] += db;
                    n[c] += dc;
                    n
                })
                .collect();
            for i in 0..4 {
                let (n, next) = (ring[i], ring[(i + 1) % 4]);
                assert_ne!(diagonal_from_first(p, q, n), diagonal_from_first(q, p, n));
                assert_ne!(diagonal_from_first(p, q, n), diagonal_from_first(p, q, next));
            }
        }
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
