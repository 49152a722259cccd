//! The label interfaces (the voxel faces between two labels, mapped through the volume's
//! affine) and how far a labelled mesh's region boundaries lie from them.

use std::collections::BTreeMap;

use rayon::prelude::*;

use super::cut::CutCounts;
use crate::import::LabelVolume;
use crate::spatial::TriangleGrid;
use crate::stuffing::TetMeshOut;

type Tri = [[f64; 3]; 3];

/// How far one label pair's region boundary lies from its label interface.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InterfaceFigures {
    /// Mesh faces between a tetrahedron of each label.
    pub faces: usize,
    /// Largest distance from a vertex of those faces to the label interface.
    pub vertex_max: f64,
    /// Mean distance from the vertices of those faces to the label interface.
    pub vertex_mean: f64,
    /// Largest distance from a face centroid to the label interface (how far the flat faces
    /// stray from the staircase of voxel faces).
    pub centroid_max: f64,
}

/// One label pair's interface, before and after cutting.
#[derive(Clone, Debug, PartialEq)]
pub struct PairInterface {
    /// The two labels, smaller first.
    pub labels: [i64; 2],
    /// Voxel faces between them (the label interface).
    pub voxel_faces: usize,
    /// The region boundary of the uncut mesh, each tetrahedron labelled at its centroid.
    pub before: InterfaceFigures,
    /// The region boundary of the cut mesh.
    pub after: InterfaceFigures,
}

/// The label interfaces before and after cutting the lattice by them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InterfaceReport {
    /// Per label pair that meets in the mesh or in the voxels.
    pub pairs: Vec<PairInterface>,
    /// What cutting did (`None`: not cut, `interfaces = "centroid"`).
    pub counts: Option<CutCounts>,
    /// The mesher's dihedral range before cutting, degrees (cutting keeps every piece within
    /// the mesher's bound or its tetrahedron's own range, so the cut mesh's range is within
    /// this and the bound).
    pub uncut_dihedral_deg: (f64, f64),
}

impl InterfaceReport {
    /// The report's lines.
    pub fn lines(&self) -> String {
        let Some(c) = &self.counts else {
            let s = "label interfaces not cut (interfaces = \"centroid\": each tetrahedron labelled at its centroid); region boundary to the voxel faces between the two labels:".to_string();
            let lines: Vec<(f64, String)> = self
                .pairs
                .iter()
                .filter(|p| p.voxel_faces > 0)
                .map(|p| {
                    let b = &p.before;
                    let line = format!(
                        "{}|{}: {} mesh faces ({} voxel faces); vertices max {:.3}, mean {:.3}; face centroids max {:.3}",
                        p.labels[0], p.labels[1], b.faces, p.voxel_faces, b.vertex_max, b.vertex_mean, b.centroid_max
                    );
                    (p.voxel_faces as f64, line)
                })
                .collect();
            return s + &crate::listing::capped_lines(&lines, "voxel faces");
        };
        let s = format!(
            "label interfaces (the lattice cut by them; region boundary to the voxel faces between the two labels, before -> after): {} nodes warped onto an interface and {} left where they are with the interface through them, {} cut points, {} tetrahedra split between two labels and {} coned from their centroid (three labels meet, or a third label lies between two nodes'), {} tetrahedra after cutting (dihedral angles before cutting {:.1} .. {:.1} degrees)",
            c.warped,
            c.in_place,
            c.cut_points,
            c.split,
            c.coned,
            c.tets,
            self.uncut_dihedral_deg.0,
            self.uncut_dihedral_deg.1
        );
        let mut lines: Vec<(f64, String)> = Vec::with_capacity(self.pairs.len());
        for p in &self.pairs {
            let (b, a) = (&p.before, &p.after);
            if p.voxel_faces == 0 {
                let line = format!(
                    "{}|{}: {} mesh faces before, {} after; no voxel face between them (a label between the two, or one excluded)",
                    p.labels[0], p.labels[1], b.faces, a.faces
                );
                lines.push((0.0, line));
                continue;
            }
            let line = format!(
                "{}|{}: {} mesh faces ({} voxel faces); vertices max {:.3} -> {:.3}, mean {:.3} -> {:.3}; face centroids max {:.3} -> {:.3}",
                p.labels[0],
                p.labels[1],
                a.faces,
                p.voxel_faces,
                b.vertex_max,
                a.vertex_max,
                b.vertex_mean,
                a.vertex_mean,
                b.centroid_max,
                a.centroid_max
            );
            lines.push((p.voxel_faces as f64, line));
        }
        s + &crate::listing::capped_lines(&lines, "voxel faces")
    }
}

/// The voxel faces between two included labels, per label pair (smaller label first), in the
/// volume's world frame (two triangles per face).
pub(super) fn voxel_interfaces(v: &LabelVolume, included: &dyn Fn(i64) -> bool) -> BTreeMap<(i64, i64), Vec<Tri>> {
    let [nx, ny, nz] = v.dims;
    let at = |p: [usize; 3]| v.label(p[0], p[1], p[2]);
    // Corner c of the voxel grid is at voxel coordinates c - 1/2.
    let world = |c: [usize; 3]| -> [f64; 3] {
        let q = c.map(|x| x as f64 - 0.5);
        std::array::from_fn(|r| v.affine[r][0] * q[0] + v.affine[r][1] * q[1] + v.affine[r][2] * q[2] + v.affine[r][3])
    };
    let mut out: BTreeMap<(i64, i64), Vec<Tri>> = BTreeMap::new();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let p = [i, j, k];
                let l = at(p);
                if !included(l) {
                    continue;
                }
                for a in 0..3 {
                    let mut q = p;
                    q[a] += 1;
                    if q[a] >= v.dims[a] {
                        continue;
                    }
                    let m = at(q);
                    if m == l || !included(m) {
                        continue;
                    }
                    let (b, c) = ((a + 1) % 3, (a + 2) % 3);
                    let corner = |db: usize, dc: usize| {
                        let mut x = q;
                        x[b] += db;
                        x[c] += dc;
                        world(x)
                    };
                    let quad = [corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)];
                    let e = out.entry((l.min(m), l.max(m))).or_default();
                    e.push([quad[0], quad[1], quad[2]]);
                    e.push([quad[0], quad[2], quad[3]]);
                }
            }
        }
    }
    out
}

/// A label pair's interface: its voxel faces, binned.
pub(super) struct PairGrid {
    grid: TriangleGrid,
    voxel_faces: usize,
}

/// Bins each pair's voxel faces in cells of about `bin` (the voxel size).
pub(super) fn pair_grids(interfaces: BTreeMap<(i64, i64), Vec<Tri>>, bin: f64) -> BTreeMap<(i64, i64), PairGrid> {
    interfaces
        .into_iter()
        .map(|(k, tris)| {
            let voxel_faces = tris.len() / 2;
            (k, PairGrid { grid: TriangleGrid::new(tris, bin), voxel_faces })
        })
        .collect()
}

/// Every face of `mesh` with the tetrahedron it belongs to, sorted by its (sorted) nodes: an
/// inner face is a run of two.
fn faces_with_owners(mesh: &TetMeshOut) -> Vec<([u32; 3], u32)> {
    let mut faces: Vec<([u32; 3], u32)> = mesh
        .tets
        .par_iter()
        .enumerate()
        .flat_map_iter(|(e, t)| {
            [[t[1], t[2], t[3]], [t[0], t[2], t[3]], [t[0], t[1], t[3]], [t[0], t[1], t[2]]].map(|mut f| {
                f.sort_unstable();
                (f, e as u32)
            })
        })
        .collect();
    faces.par_sort_unstable();
    faces
}

/// The faces between two regions, as (sorted nodes, label pair).
fn region_faces(faces: &[([u32; 3], u32)], labels: &[i64]) -> Vec<([u32; 3], (i64, i64))> {
    faces
        .chunk_by(|a, b| a.0 == b.0)
        .filter_map(|run| match run {
            [(f, a), (_, b)] => {
                let (la, lb) = (labels[*a as usize], labels[*b as usize]);
                (la != lb).then_some((*f, (la.min(lb), la.max(lb))))
            }
            _ => None,
        })
        .collect()
}

/// How far the region boundary of `labels` lies from each pair's label interface.
pub(super) fn measure(
    mesh: &TetMeshOut,
    labels: &[i64],
    grids: &BTreeMap<(i64, i64), PairGrid>,
) -> BTreeMap<(i64, i64), InterfaceFigures> {
    let mut by_pair: BTreeMap<(i64, i64), Vec<[u32; 3]>> = BTreeMap::new();
    for (f, pair) in region_faces(&faces_with_owners(mesh), labels) {
        by_pair.entry(pair).or_default().push(f);
    }
    by_pair
        .into_iter()
        .map(|(pair, fs)| {
            let Some(g) = grids.get(&pair) else {
                // Two labels that touch in the mesh but not in the voxels (a tetrahedron that
                // borrowed a label across an excluded voxel): no interface to measure against.
                return (pair, InterfaceFigures { faces: fs.len(), ..Default::default() });
            };
            let mut nodes: Vec<u32> = fs.iter().flatten().copied().collect();
            nodes.par_sort_unstable();
            nodes.dedup();
            let d: Vec<f64> = nodes.par_iter().map(|&n| g.grid.distance(mesh.nodes[n as usize])).collect();
            let centroid_max = fs
                .par_iter()
                .map(|f| {
                    let c = std::array::from_fn(|k| f.iter().map(|&n| mesh.nodes[n as usize][k]).sum::<f64>() / 3.0);
                    g.grid.distance(c)
                })
                .reduce(|| 0.0, f64::max);
            let figures = InterfaceFigures {
                faces: fs.len(),
                vertex_max: d.iter().copied().fold(0.0, f64::max),
                vertex_mean: d.iter().sum::<f64>() / d.len().max(1) as f64,
                centroid_max,
            };
            (pair, figures)
        })
        .collect()
}

/// The report: figures before cutting and after, and what cutting did.
pub(super) fn report(
    before: BTreeMap<(i64, i64), InterfaceFigures>,
    after: BTreeMap<(i64, i64), InterfaceFigures>,
    grids: &BTreeMap<(i64, i64), PairGrid>,
    counts: Option<CutCounts>,
    uncut_dihedral_deg: (f64, f64),
) -> InterfaceReport {
    let mut keys: Vec<(i64, i64)> = grids.keys().chain(before.keys()).chain(after.keys()).copied().collect();
    keys.sort_unstable();
    keys.dedup();
    let pairs = keys
        .into_iter()
        .map(|pair| PairInterface {
            labels: [pair.0, pair.1],
            voxel_faces: grids.get(&pair).map_or(0, |g| g.voxel_faces),
            before: before.get(&pair).copied().unwrap_or_default(),
            after: after.get(&pair).copied().unwrap_or_default(),
        })
        .collect();
    InterfaceReport { pairs, counts, uncut_dihedral_deg }
}
