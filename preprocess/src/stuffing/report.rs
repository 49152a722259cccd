//! What meshing reports: the [`MeshReport`] (quality, volume, distances between the mesh
//! boundary and the surface), and the tetrahedron measures it uses ([`dihedral_angles`],
//! [`radius_ratio`], [`boundary_faces`]).

use rayon::prelude::*;

use super::{
    GRADED_MAX_DIHEDRAL_DEG, GRADED_MIN_DIHEDRAL_DEG, MAX_DIHEDRAL_DEG, MIN_DIHEDRAL_DEG, StuffingError, TetMeshOut,
    cancelled,
};
use crate::Surface;
use crate::geometry::{cross, dot, norm, sub, tet_signed_volume};
use crate::inside::InsideTest;
use crate::progress::{Progress, Stage};
use crate::spatial::TriangleGrid;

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
    /// Mesh volume outside the surface (where the boundary bridges a sulcus).
    pub volume_outside: f64,
    /// Volume inside the surface the mesh misses (a thin gyrus cut off). `volume -
    /// surface_volume` is `volume_outside - volume_missing`, to the columns' sampling.
    pub volume_missing: f64,
    /// Per mesh node, how far the boundary and the surface are apart there, both ways
    /// ([`crate::distance::BoundaryDistances::per_node`]); NaN off the boundary.
    pub boundary_distance: Vec<f32>,
    /// Tetrahedra removed to close pinches ([`super::close_pinches`]).
    pub pinch_tets: usize,
    /// Their volume.
    pub pinch_volume: f64,
    /// The detached fragments dropped ([`super::drop_fragments`]).
    pub fragments: super::Fragments,
    /// Where the lattice was graded ([`super::mesh_graded`]): how much finer, and the fidelity
    /// there. `None` for the uniform lattice.
    pub graded: Option<GradedReport>,
}

/// The figures of a graded mesh's finer region.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GradedReport {
    /// How many times finer the lattice is in the region (edge lengths over the coarse ones).
    pub factor: u32,
    /// The region's lattice spacing: the coarse spacing over `factor`.
    pub fine_spacing: f64,
    /// Output tetrahedra whose centroid is in the region.
    pub region_tets: usize,
    /// Surface vertices in the region.
    pub region_surface_vertices: usize,
    /// Largest distance from a surface vertex in the region to the mesh boundary.
    pub region_surface_to_boundary_max: f64,
    /// Mean distance from the surface vertices in the region to the mesh boundary.
    pub region_surface_to_boundary_mean: f64,
    /// The volume the surface encloses within the region.
    pub region_volume: f64,
    /// Mesh volume outside the surface within the region ([`MeshReport::volume_outside`] there).
    pub region_volume_outside: f64,
    /// Tissue inside the surface the mesh misses within the region.
    pub region_volume_missing: f64,
}

impl std::fmt::Display for MeshReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "isosurface stuffing, BCC spacing {:.4}: {} nodes, {} tetrahedra ({} cut points, {} lattice points warped)",
            self.spacing, self.nodes, self.tets, self.cut_points, self.warped
        )?;
        if let Some(g) = &self.graded {
            writeln!(
                f,
                "graded: {}x finer (spacing {:.4}) in the region: {} tetrahedra there; its {} surface vertices to the boundary: max {:.3e}, mean {:.3e}",
                g.factor,
                g.fine_spacing,
                g.region_tets,
                g.region_surface_vertices,
                g.region_surface_to_boundary_max,
                g.region_surface_to_boundary_mean
            )?;
            let pct = |v: f64| if g.region_volume > 0.0 { 100.0 * v / g.region_volume } else { f64::NAN };
            writeln!(
                f,
                "in the region: the surface encloses {:.6e}; mesh volume outside it {:.6e} ({:.2}%), tissue missing {:.6e} ({:.2}%)",
                g.region_volume,
                g.region_volume_outside,
                pct(g.region_volume_outside),
                g.region_volume_missing,
                pct(g.region_volume_missing)
            )?;
            writeln!(
                f,
                "dihedral angles {:.1} .. {:.1} degrees (graded lattice: measured bound {GRADED_MIN_DIHEDRAL_DEG} .. {GRADED_MAX_DIHEDRAL_DEG}, not proven)",
                self.min_dihedral_deg, self.max_dihedral_deg
            )?;
        } else {
            writeln!(
                f,
                "dihedral angles {:.1} .. {:.1} degrees (bound {MIN_DIHEDRAL_DEG} .. {MAX_DIHEDRAL_DEG})",
                self.min_dihedral_deg, self.max_dihedral_deg
            )?;
        }
        writeln!(f, "radius ratio histogram (0..1 in tenths): {:?}", self.radius_ratio_histogram)?;
        writeln!(
            f,
            "volume {:.6e} vs surface {:.6e} ({:+.2}%)",
            self.volume,
            self.surface_volume,
            100.0 * (self.volume / self.surface_volume - 1.0)
        )?;
        writeln!(
            f,
            "mesh volume outside the surface {:.6e} ({:.2}% of the surface's), tissue missing {:.6e} ({:.2}%)",
            self.volume_outside,
            100.0 * self.volume_outside / self.surface_volume,
            self.volume_missing,
            100.0 * self.volume_missing / self.surface_volume
        )?;
        if self.pinch_tets > 0 {
            writeln!(
                f,
                "pinches closed: {} tetrahedra removed ({:.3e}, {:.3}% of the mesh volume) where parts of the volume touched at a vertex or along an edge only",
                self.pinch_tets,
                self.pinch_volume,
                100.0 * self.pinch_volume / (self.volume + self.pinch_volume)
            )?;
        } else {
            writeln!(f, "pinches: none (no parts of the volume touch at a vertex or along an edge only)")?;
        }
        let g = &self.fragments;
        if g.pieces > 0 {
            let whole = self.volume + self.pinch_volume + g.volume;
            writeln!(
                f,
                "fragments dropped: {} detached pieces under {}% of the volume each ({} tetrahedra, {:.3}% of the volume): tips of features thinner than the spacing, cut off from the body (a finer spacing keeps more of them attached)",
                g.pieces,
                100.0 * super::FRAGMENT_VOLUME_FRACTION,
                g.tets,
                100.0 * g.volume / whole
            )?;
        }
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

/// What the report needs of a stuffing: its inside test, coarsest spacing and counts.
pub(super) struct Stuffed<'a> {
    /// The surface's inside test.
    pub(super) inside: &'a InsideTest,
    /// The lattice spacing (the coarsest, where the lattice is graded).
    pub(super) spacing: f64,
    /// Cut points that became nodes.
    pub(super) cut_points: usize,
    /// Lattice points warped onto the surface.
    pub(super) warped: usize,
    /// The graded region, whose volume figures are measured on their own (`None`: uniform).
    pub(super) region: Option<&'a (dyn Fn([f64; 3]) -> bool + Sync)>,
}

/// The quality and fidelity figures of `m`, the mesh of `surface` (enclosing `surface_volume`)
/// that `stuffed` made.
pub(super) fn measure(
    stuffed: &Stuffed,
    m: &TetMeshOut,
    surface: &Surface,
    surface_volume: f64,
    progress: &dyn Progress,
) -> Result<MeshReport, StuffingError> {
    {
        progress.update("quality", 0.0);
        let quality = tet_quality(m, 0.0);
        if progress.cancelled() {
            return Err(StuffingError::Cancelled);
        }
        // Both ways, per boundary node (what the compile report gives per material).
        progress.update("boundary distance", 0.0);
        let apart = crate::distance::boundary_distances(surface, &m.nodes, &m.tets);
        if progress.cancelled() {
            return Err(StuffingError::Cancelled);
        }
        let boundary = boundary_faces(m);
        let stage = Stage::new(progress, "boundary face distance", boundary.len());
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
        let surface_grid = TriangleGrid::new(tris, (2.0 * mean_edge).max(stuffed.spacing / 8.0));
        let faces: Vec<[[f64; 3]; 3]> = boundary.iter().map(|f| f.map(|v| m.nodes[v as usize])).collect();
        let centroids: Vec<[f64; 3]> =
            faces.iter().map(|f| [0, 1, 2].map(|k| (f[0][k] + f[1][k] + f[2][k]) / 3.0)).collect();
        let (c_max, _) = distances(&centroids, &surface_grid)?;
        stage.finish().then_some(()).ok_or_else(cancelled)?;
        // Outside and missing volume, by columns an eighth of the lattice spacing apart; an open
        // surface, whose inside is the generalised winding number sampled point by point, at
        // the lattice spacing (about as many queries as classifying the lattice took).
        progress.update("volume outside and missing", 0.0);
        let column = if stuffed.inside.is_open() { stuffed.spacing } else { stuffed.spacing / 8.0 };
        let mesh_inside =
            InsideTest::new(&Surface { vertices: m.nodes.clone(), triangles: oriented_boundary_faces(m) });
        let (lo_m, hi_m) = crate::geometry::bounds(&m.nodes);
        let (lo_s, hi_s) = surface.bounds();
        let (lo, hi) = ([0, 1, 2].map(|k| lo_m[k].min(lo_s[k])), [0, 1, 2].map(|k| hi_m[k].max(hi_s[k])));
        let difference =
            crate::inside::volume_difference_within(&mesh_inside, stuffed.inside, lo, hi, column, stuffed.region);
        let (volume_outside, volume_missing) = (difference.a_only, difference.b_only);
        // The region's volumes, for the graded report the graded mesher completes.
        let graded = stuffed.region.map(|_| {
            let [outside, missing, volume] = difference.in_region;
            GradedReport {
                region_volume: volume,
                region_volume_outside: outside,
                region_volume_missing: missing,
                ..Default::default()
            }
        });
        if progress.cancelled() {
            return Err(StuffingError::Cancelled);
        }
        Ok(MeshReport {
            spacing: stuffed.spacing,
            nodes: m.nodes.len(),
            tets: m.tets.len(),
            cut_points: stuffed.cut_points,
            warped: stuffed.warped,
            min_dihedral_deg: quality.min_dihedral_deg,
            max_dihedral_deg: quality.max_dihedral_deg,
            radius_ratio_histogram: quality.radius_ratio_histogram,
            volume: quality.volume,
            surface_volume,
            boundary_to_surface_max: apart.boundary_to_surface_max,
            boundary_to_surface_mean: apart.boundary_to_surface_mean,
            boundary_centroid_to_surface_max: c_max,
            surface_to_boundary_max: apart.surface_to_boundary_max,
            surface_to_boundary_mean: apart.surface_to_boundary_mean,
            boundary_distance: apart.per_node,
            volume_outside,
            volume_missing,
            pinch_tets: 0,
            pinch_volume: 0.0,
            fragments: super::Fragments::default(),
            graded,
        })
    }
}

/// The quality figures of a tetrahedral mesh, in one parallel pass.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct TetQuality {
    /// Smallest dihedral angle, degrees.
    pub(crate) min_dihedral_deg: f64,
    /// Largest dihedral angle, degrees.
    pub(crate) max_dihedral_deg: f64,
    /// Radius ratio histogram over [0, 1] in 10 bins.
    pub(crate) radius_ratio_histogram: [usize; 10],
    /// Total signed volume.
    pub(crate) volume: f64,
    /// Tetrahedra with a dihedral angle under the threshold given.
    pub(crate) slivers: usize,
}

/// [`TetQuality`] of `m`, counting as slivers the tetrahedra with a dihedral angle under
/// `sliver_deg`.
pub(crate) fn tet_quality(m: &TetMeshOut, sliver_deg: f64) -> TetQuality {
    let empty = TetQuality {
        min_dihedral_deg: f64::INFINITY,
        max_dihedral_deg: f64::NEG_INFINITY,
        radius_ratio_histogram: [0; 10],
        volume: 0.0,
        slivers: 0,
    };
    m.tets
        .par_iter()
        .fold(
            || empty,
            |mut q, t| {
                let p = t.map(|v| m.nodes[v as usize]);
                let (lo, hi) = dihedral_angles(p)
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
                q.min_dihedral_deg = q.min_dihedral_deg.min(lo);
                q.max_dihedral_deg = q.max_dihedral_deg.max(hi);
                q.slivers += usize::from(lo < sliver_deg);
                q.radius_ratio_histogram[((radius_ratio(p) * 10.0) as usize).min(9)] += 1;
                q.volume += tet_signed_volume(p);
                q
            },
        )
        .reduce(
            || empty,
            |a, b| TetQuality {
                min_dihedral_deg: a.min_dihedral_deg.min(b.min_dihedral_deg),
                max_dihedral_deg: a.max_dihedral_deg.max(b.max_dihedral_deg),
                radius_ratio_histogram: std::array::from_fn(|i| {
                    a.radius_ratio_histogram[i] + b.radius_ratio_histogram[i]
                }),
                volume: a.volume + b.volume,
                slivers: a.slivers + b.slivers,
            },
        )
}

/// The boundary of `m`: the faces that belong to one tetrahedron only, each with its node ids
/// ascending (so without orientation).
pub fn boundary_faces(m: &TetMeshOut) -> Vec<[u32; 3]> {
    sorted_faces(&m.tets).chunk_by(|a, b| a == b).filter(|run| run.len() == 1).map(|run| run[0]).collect()
}

/// The boundary of `m` oriented outward (its tetrahedra are positive): what an inside test of the
/// mesh's own volume needs.
pub(crate) fn oriented_boundary_faces(m: &TetMeshOut) -> Vec<[u32; 3]> {
    let mut faces: Vec<([u32; 3], [u32; 3])> = m
        .tets
        .par_iter()
        .flat_map_iter(|&[a, b, c, d]| {
            // Opposite a, b, c, d in turn, each wound so its normal points away from that node.
            [[b, c, d], [a, d, c], [a, b, d], [a, c, b]].map(|f| {
                let mut key = f;
                key.sort_unstable();
                (key, f)
            })
        })
        .collect();
    faces.par_sort_unstable_by_key(|f| f.0);
    faces.chunk_by(|a, b| a.0 == b.0).filter(|run| run.len() == 1).map(|run| run[0].1).collect()
}

/// Every face of `tets` (four per tetrahedron) with its node ids ascending, sorted: a face shared
/// by `k` tetrahedra is a run of `k` equal entries.
pub(crate) fn sorted_faces(tets: &[[u32; 4]]) -> Vec<[u32; 3]> {
    let mut faces: Vec<[u32; 3]> = tets
        .par_iter()
        .flat_map_iter(|t| {
            [[t[1], t[2], t[3]], [t[0], t[2], t[3]], [t[0], t[1], t[3]], [t[0], t[1], t[2]]].map(|mut f| {
                f.sort_unstable();
                f
            })
        })
        .collect();
    faces.par_sort_unstable();
    faces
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
    let v = tet_signed_volume(p).abs();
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
