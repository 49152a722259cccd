//! A label volume to a multi-region tetrahedral mesh: the boundary of the included voxels (the
//! exact surface of their union, mapped through the volume's affine) is meshed by isosurface
//! stuffing, then the lattice is cut by the label interfaces ([`cut`]): each node takes the
//! label of the smoothed label map at it (the label with the largest trilinear weight among the
//! 8 voxel centres around it, so that an interface is the half-way contour marching cubes would
//! draw, not the staircase of voxel faces), nodes a cut crowds warp onto it, and the
//! tetrahedra across an interface are split along it. The regions conform to the label map,
//! within the mesher's dihedral bound.
//!
//! The report gives each label's voxel volume beside its meshed volume before cutting (each
//! tetrahedron labelled at its centroid, a staircase of whole tetrahedra) and after, and per
//! label pair how far the region boundary lies from the voxel faces between the two labels
//! ([`InterfaceReport`]). Points in excluded voxels at the boundary take the nearest included
//! label within 3 voxels.

pub mod cut;
mod interface;

pub use cut::{CUT_ALPHA, CutCounts};
pub use interface::{InterfaceFigures, InterfaceReport, PairInterface};

use std::collections::HashMap;

use crate::Surface;
use crate::geometry::tet_signed_volume;
use crate::import::LabelVolume;
use crate::progress::Progress;
use crate::stuffing::{self, MeshReport, Resolution, StuffingError, TetMeshOut};
pub use fissure::scenario::LabelInterfaces;

/// A meshed label volume.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelMesh {
    /// Nodes (millimetres, world frame of the volume) and positive tetrahedra.
    pub mesh: TetMeshOut,
    /// The label of each tetrahedron.
    pub labels: Vec<i64>,
    /// The mesher's report (quality, and distances to the voxel surface).
    pub report: MeshReport,
    /// Per included label: voxel volume and meshed volume (mm^3).
    pub volumes: Vec<(i64, f64, f64)>,
    /// Per included label, its meshed volume before cutting, each tetrahedron labelled at its
    /// centroid (mm^3), in the order of `volumes`.
    pub volumes_before: Vec<f64>,
    /// The label interfaces before and after cutting.
    pub interfaces: InterfaceReport,
    /// Tetrahedra whose centroid fell in an excluded voxel and took a neighbour's label.
    pub borrowed: usize,
}

impl LabelMesh {
    /// The per-label lines of the report.
    pub fn volume_lines(&self) -> String {
        let mut s = format!(
            "labels (voxel volume vs meshed volume, mm^3; {} tetrahedra at the boundary took a neighbouring voxel's label):",
            self.borrowed
        );
        let pct = |meshed: f64, voxels: f64| if voxels > 0.0 { 100.0 * (meshed / voxels - 1.0) } else { f64::NAN };
        let cut = self.interfaces.counts.is_some();
        let lines: Vec<(f64, String)> = self
            .volumes
            .iter()
            .zip(&self.volumes_before)
            .map(|((l, voxels, meshed), before)| {
                let mut line = format!("{l}: {voxels:.1} vs {meshed:.1} ({:+.1}%", pct(*meshed, *voxels));
                if cut {
                    line +=
                        &format!("; {before:.1}, {:+.1}%, labelled at centroids before cutting", pct(*before, *voxels));
                }
                (*voxels, line + ")")
            })
            .collect();
        s += &crate::listing::capped_lines(&lines, "mm^3 of voxels");
        s + "\n" + &self.interfaces.lines()
    }
}

/// The closed surface of the voxels `include` accepts, in world millimetres (outward whatever
/// the affine's handedness).
pub fn voxel_surface(v: &LabelVolume, include: &dyn Fn(i64) -> bool) -> Surface {
    let [nx, ny, nz] = v.dims;
    let inside = |i: isize, j: isize, k: isize| {
        i >= 0
            && j >= 0
            && k >= 0
            && (i as usize) < nx
            && (j as usize) < ny
            && (k as usize) < nz
            && include(v.label(i as usize, j as usize, k as usize))
    };
    let flip = det3(&v.affine) < 0.0;
    let mut index: HashMap<[isize; 3], u32> = HashMap::new();
    let mut vertices = Vec::new();
    let mut corner = |c: [isize; 3]| -> u32 {
        *index.entry(c).or_insert_with(|| {
            // Corner c of the voxel grid is at voxel coordinates c - 1/2.
            let q = c.map(|x| x as f64 - 0.5);
            vertices.push(std::array::from_fn(|r| {
                v.affine[r][0] * q[0] + v.affine[r][1] * q[1] + v.affine[r][2] * q[2] + v.affine[r][3]
            }));
            vertices.len() as u32 - 1
        })
    };
    let mut triangles = Vec::new();
    for k in 0..nz as isize {
        for j in 0..ny as isize {
            for i in 0..nx as isize {
                if !inside(i, j, k) {
                    continue;
                }
                let p = [i, j, k];
                for a in 0..3 {
                    for s in [1isize, -1] {
                        let mut q = p;
                        q[a] += s;
                        if inside(q[0], q[1], q[2]) {
                            continue;
                        }
                        // The face on side s of axis a, corners ordered so that its normal is
                        // s e_a (b, c the next axes cyclically).
                        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
                        let mut base = p;
                        if s > 0 {
                            base[a] += 1;
                        }
                        let at = |db: isize, dc: isize| {
                            let mut x = base;
                            x[b] += db;
                            x[c] += dc;
                            x
                        };
                        let mut quad = [corner(at(0, 0)), corner(at(1, 0)), corner(at(1, 1)), corner(at(0, 1))];
                        if (s < 0) != flip {
                            quad.reverse();
                        }
                        triangles.push([quad[0], quad[1], quad[2]]);
                        triangles.push([quad[0], quad[2], quad[3]]);
                    }
                }
            }
        }
    }
    Surface { vertices, triangles }
}

/// The determinant of the affine's 3 x 3 part.
fn det3(a: &[[f64; 4]; 3]) -> f64 {
    let row = |r: usize| [a[r][0], a[r][1], a[r][2]];
    crate::geometry::det3(row(0), row(1), row(2))
}

/// World millimetres to voxel coordinates: the affine's inverse.
fn to_voxel(a: &[[f64; 4]; 3]) -> impl Fn([f64; 3]) -> [f64; 3] + '_ {
    let d = det3(a);
    let m = |r: usize, c: usize| a[r][c];
    // The inverse of the 3 x 3 part by cofactors.
    let inv: [[f64; 3]; 3] = std::array::from_fn(|r| {
        std::array::from_fn(|c| {
            let (r1, r2, c1, c2) = ((c + 1) % 3, (c + 2) % 3, (r + 1) % 3, (r + 2) % 3);
            (m(r1, c1) * m(r2, c2) - m(r1, c2) * m(r2, c1)) / d
        })
    });
    move |p| {
        let q = [p[0] - a[0][3], p[1] - a[1][3], p[2] - a[2][3]];
        std::array::from_fn(|r| inv[r][0] * q[0] + inv[r][1] * q[1] + inv[r][2] * q[2])
    }
}

/// Meshes the voxels whose label is in `include` (empty: every label but 0) at `resolution`, on
/// a lattice graded toward `grading`'s region where one is given ([`stuffing::mesh_graded`]),
/// the regions following the label interfaces as `interfaces` says.
pub fn mesh_labels(
    v: &LabelVolume,
    include: &[i64],
    resolution: Resolution,
    grading: Option<&stuffing::Grading>,
    interfaces: LabelInterfaces,
    progress: &dyn Progress,
) -> Result<LabelMesh, StuffingError> {
    let included = |l: i64| if include.is_empty() { l != 0 } else { include.contains(&l) };
    progress.begin("the surface of the labelled voxels");
    let surface = voxel_surface(v, &included);
    let (mesh, mut report) = match grading {
        None => stuffing::mesh_with(&surface, resolution, progress)?,
        Some(g) => stuffing::mesh_graded(&surface, resolution, g, progress)?,
    };
    let voxel = to_voxel(&v.affine);
    let [nx, ny, nz] = v.dims;
    let label_at = |i: isize, j: isize, k: isize| -> Option<i64> {
        (i >= 0 && j >= 0 && k >= 0 && (i as usize) < nx && (j as usize) < ny && (k as usize) < nz)
            .then(|| v.label(i as usize, j as usize, k as usize))
            .filter(|&l| included(l))
    };
    let first = v.label_counts().into_iter().map(|(l, _)| l).find(|&l| included(l)).unwrap_or(0);
    let voxel_of = |p: [f64; 3]| voxel(p).map(|x| x.round() as isize);
    let point_label = |p: [f64; 3]| {
        let q = voxel_of(p);
        label_at(q[0], q[1], q[2])
    };
    // A point in an excluded voxel (at the boundary) takes the nearest included label within
    // 3 voxels.
    let near_label = |p: [f64; 3]| {
        let q = voxel_of(p);
        (1..=3isize)
            .find_map(|r| {
                (-r..=r).find_map(|dk| {
                    (-r..=r).find_map(|dj| (-r..=r).find_map(|di| label_at(q[0] + di, q[1] + dj, q[2] + dk)))
                })
            })
            .unwrap_or(first)
    };
    let any_label = |p: [f64; 3]| point_label(p).unwrap_or_else(|| near_label(p));
    // The label map smoothed: the included label with the largest trilinear weight among the
    // 8 voxel centres around a point (ties to the smaller label), so that an interface is the
    // half-way contour between voxel centres, as marching cubes draws it, rather than the
    // staircase of voxel faces; at a voxel centre, that voxel's label. Excluded voxels do not
    // vote: where one outweighs the included ones (near a convex edge of the union, inside the
    // mesh), the interfaces keep their place up to the surface. `None` only where all 8 voxels
    // are excluded.
    let smooth_included = |p: [f64; 3]| -> Option<i64> {
        let q = voxel(p);
        let base = q.map(|x| x.floor() as isize);
        let f: [f64; 3] = std::array::from_fn(|k| q[k] - base[k] as f64);
        let mut votes = [(0i64, 0.0f64); 8];
        let mut n = 0;
        for c in 0..8 {
            let d = [c & 1, (c >> 1) & 1, (c >> 2) & 1];
            let w: f64 = (0..3).map(|k| if d[k] == 1 { f[k] } else { 1.0 - f[k] }).product();
            let Some(l) = label_at(base[0] + d[0] as isize, base[1] + d[1] as isize, base[2] + d[2] as isize) else {
                continue;
            };
            match votes[..n].iter_mut().find(|v| v.0 == l) {
                Some(v) => v.1 += w,
                None => {
                    votes[n] = (l, w);
                    n += 1;
                }
            }
        }
        votes[..n].iter().max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0))).map(|v| v.0)
    };
    // Outside the included voxels (a boundary node), else the nearest included label.
    let smooth_any = |p: [f64; 3]| smooth_included(p).unwrap_or_else(|| near_label(p));
    let centroid = |mesh: &TetMeshOut, t: &[u32; 4]| -> [f64; 3] {
        std::array::from_fn(|k| t.iter().map(|&n| mesh.nodes[n as usize][k]).sum::<f64>() / 4.0)
    };
    let voxel_volume = det3(&v.affine).abs();
    let volumes_of = |mesh: &TetMeshOut, labels: &[i64]| {
        let mut volumes: std::collections::BTreeMap<i64, (f64, f64)> = std::collections::BTreeMap::new();
        for (l, n) in v.label_counts() {
            if included(l) {
                volumes.entry(l).or_default().0 = n as f64 * voxel_volume;
            }
        }
        for (t, &l) in mesh.tets.iter().zip(labels) {
            volumes.entry(l).or_default().1 += tet_signed_volume(t.map(|n| mesh.nodes[n as usize]));
        }
        volumes
    };
    let first_labels: Vec<i64> = mesh.tets.iter().map(|t| any_label(centroid(&mesh, t))).collect();
    let before_volumes = volumes_of(&mesh, &first_labels);
    progress.begin("cutting the lattice by the label interfaces");
    let voxel_size = (0..3).map(|c| (0..3).map(|r| v.affine[r][c].powi(2)).sum::<f64>().sqrt()).fold(0.0, f64::max);
    let grids = interface::pair_grids(interface::voxel_interfaces(v, &included), voxel_size);
    let before = interface::measure(&mesh, &first_labels, &grids);
    let bound = if grading.is_some() {
        (stuffing::GRADED_MIN_DIHEDRAL_DEG, stuffing::GRADED_MAX_DIHEDRAL_DEG)
    } else {
        (stuffing::MIN_DIHEDRAL_DEG, stuffing::MAX_DIHEDRAL_DEG)
    };
    let (mesh, labels, counts) = if interfaces == LabelInterfaces::Cut {
        let node_labels: Vec<i64> = mesh.nodes.iter().map(|&p| smooth_any(p)).collect();
        let boundary = stuffing::boundary_faces(&mesh);
        let input = cut::CutInput {
            mesh: &mesh,
            node_labels: &node_labels,
            label_at: &smooth_included,
            centroid_label: &smooth_any,
            boundary: &boundary,
            bound,
        };
        let (cut_mesh, labels, counts) = cut::cut(&input);
        (cut_mesh, labels, Some(counts))
    } else {
        (mesh, first_labels, None)
    };
    let after = interface::measure(&mesh, &labels, &grids);
    let uncut = (report.min_dihedral_deg, report.max_dihedral_deg);
    let interfaces = interface::report(before, after, &grids, counts, uncut);
    let borrowed = mesh.tets.iter().filter(|t| point_label(centroid(&mesh, t)).is_none()).count();
    // Cut and warped: the tetrahedra changed, their total volume and the boundary's shape did
    // not (boundary nodes warp only within a flat patch of it; cuts subdivide its faces), but
    // its nodes did: their distances to the voxel surface are measured again.
    let quality = stuffing::tet_quality(&mesh, 0.0);
    if interfaces.counts.is_some() {
        let apart = crate::distance::boundary_distances(&surface, &mesh.nodes, &mesh.tets);
        report.boundary_distance = apart.per_node;
        report.boundary_to_surface_max = apart.boundary_to_surface_max;
        report.boundary_to_surface_mean = apart.boundary_to_surface_mean;
        report.surface_to_boundary_max = apart.surface_to_boundary_max;
        report.surface_to_boundary_mean = apart.surface_to_boundary_mean;
    }
    if let (Some(g), Some(r)) = (grading, report.graded.as_mut()) {
        r.region_tets = mesh.tets.iter().filter(|t| (g.region)(centroid(&mesh, t))).count();
    }
    report.nodes = mesh.nodes.len();
    report.tets = mesh.tets.len();
    report.min_dihedral_deg = quality.min_dihedral_deg;
    report.max_dihedral_deg = quality.max_dihedral_deg;
    report.radius_ratio_histogram = quality.radius_ratio_histogram;
    // Both volume columns over the labels of either (a label the cut lost is still listed).
    let mut after_volumes = volumes_of(&mesh, &labels);
    for (&l, &(voxels, _)) in &before_volumes {
        after_volumes.entry(l).or_insert((voxels, 0.0));
    }
    let volumes: Vec<(i64, f64, f64)> = after_volumes.into_iter().map(|(l, (a, b))| (l, a, b)).collect();
    let volumes_before = volumes.iter().map(|(l, _, _)| before_volumes.get(l).map_or(0.0, |v| v.1)).collect();
    Ok(LabelMesh { mesh, labels, report, volumes, volumes_before, interfaces, borrowed })
}

/// A layered label map made from a closed surface, on cubic voxels of `voxel_mm` covering it with
/// a voxel to spare: label 0 outside, inside the first label of `layers` (depth below the
/// surface, label; deepest first) whose depth the voxel centre lies deeper than, else `shell`.
/// Measurements and tests use it for a label map with a real surface's folding (the project
/// ships no segmentation); a clinician's comes from NIfTI or MGZ ([`crate::import::read_labels`]).
pub fn layered_labels(surface: &Surface, voxel_mm: f64, layers: &[(f64, i32)], shell: i32) -> LabelVolume {
    let h = voxel_mm;
    let (lo, hi) = crate::geometry::bounds(&surface.vertices);
    let dims: [usize; 3] = std::array::from_fn(|k| ((hi[k] - lo[k]) / h).ceil() as usize + 3);
    let origin: [f64; 3] = std::array::from_fn(|k| lo[k] - h);
    let inside = crate::inside::InsideTest::new(surface);
    let centres: Vec<[f64; 3]> = (0..dims[0] * dims[1] * dims[2])
        .map(|i| {
            let (x, y, z) = (i % dims[0], (i / dims[0]) % dims[1], i / (dims[0] * dims[1]));
            [origin[0] + x as f64 * h, origin[1] + y as f64 * h, origin[2] + z as f64 * h]
        })
        .collect();
    let is_in: Vec<bool> = centres.iter().map(|&p| inside.contains(p)).collect();
    let inner: Vec<[f64; 3]> = centres.iter().zip(&is_in).filter(|(_, i)| **i).map(|(p, _)| *p).collect();
    let mut depth = surface.distances(&inner).into_iter();
    let labels = is_in
        .iter()
        .map(|&i| {
            if !i {
                return 0;
            }
            let d = depth.next().unwrap_or(0.0);
            layers.iter().find(|(at, _)| d > *at).map_or(shell, |&(_, l)| l)
        })
        .collect();
    LabelVolume {
        dims,
        voxel_mm: [h; 3],
        affine: [[h, 0.0, 0.0, origin[0]], [0.0, h, 0.0, origin[1]], [0.0, 0.0, h, origin[2]]],
        frame: "the surface's".into(),
        labels,
        notes: Vec::new(),
    }
}
