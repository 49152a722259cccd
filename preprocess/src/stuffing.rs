//! Filling the inside of a surface with tetrahedra on a body-centred cubic (BCC) lattice.
//!
//! Inside/outside comes from the winding number of the surface, computed exactly for every
//! lattice point by sweeping vertical columns: along a column the winding number changes by the
//! sign of each triangle it crosses, so one sorted list of crossings classifies all the points of
//! the column. Points with a non-zero winding number are inside, so self-touching and
//! self-overlapping scans (a pial surface) mesh as the union of what they enclose, and an
//! inward-oriented surface meshes the same as an outward one. Column positions are offset by a
//! tiny irrational fraction of the spacing so that no column passes through an edge or vertex.
//!
//! BCC tetrahedra (two adjacent cell centres and two adjacent corners of their shared face) are
//! all congruent: dihedral angles 60 and 90 degrees. A tetrahedron is kept when at least three
//! of its vertices are inside. This is the lattice stage of isosurface stuffing (Labelle and
//! Shewchuk 2007) without its boundary warping and cutting stencils: the boundary is the
//! lattice's staircase, within one spacing of the surface, and the quality bound holds
//! trivially.

use crate::Surface;

/// How fine to mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Resolution {
    /// About this many nodes (the spacing is solved for, in two passes).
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

/// Quality and fidelity figures of a mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeshReport {
    /// Lattice spacing used.
    pub spacing: f64,
    /// Nodes.
    pub nodes: usize,
    /// Tetrahedra.
    pub tets: usize,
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
}

impl std::fmt::Display for MeshReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "BCC lattice spacing {:.4}: {} nodes, {} tetrahedra", self.spacing, self.nodes, self.tets)?;
        writeln!(f, "dihedral angles {:.1} .. {:.1} degrees", self.min_dihedral_deg, self.max_dihedral_deg)?;
        writeln!(f, "radius ratio histogram (0..1 in tenths): {:?}", self.radius_ratio_histogram)?;
        write!(
            f,
            "volume {:.6e} vs surface {:.6e} ({:+.2}%); boundary within one spacing of the surface",
            self.volume,
            self.surface_volume,
            100.0 * (self.volume / self.surface_volume - 1.0)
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
}

const MAX_CELLS: u64 = 64_000_000;

/// A lattice tetrahedron is kept when at least this many of its vertices are inside. Three keeps
/// sulci and fissures open (two bridges them: +6 to +12% volume on the pial and white surfaces at
/// 10k-100k nodes, against -4 to -17% with three; the smooth surfaces are within +-5% either way).
const KEEP_INSIDE: usize = 3;

/// Meshes the inside of `surface`.
pub fn mesh(surface: &Surface, resolution: Resolution) -> Result<(TetMeshOut, MeshReport), StuffingError> {
    if let Some(v) = surface.vertices.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
        return Err(StuffingError::NonFinite { vertex: v });
    }
    let nv = surface.vertices.len();
    if let Some(t) = surface.triangles.iter().position(|t| t.iter().any(|&i| i as usize >= nv)) {
        return Err(StuffingError::BadIndex { triangle: t, vertices: nv });
    }
    let volume = surface.signed_volume().abs();
    if surface.triangles.is_empty() || !(volume > 0.0) {
        return Err(StuffingError::Empty { triangles: surface.triangles.len(), volume });
    }
    let spacing = match resolution {
        Resolution::Spacing(h) => h,
        // A BCC lattice has 2 nodes per cell of volume h^3.
        Resolution::TargetNodes(n) => (2.0 * volume / n.max(8) as f64).cbrt(),
    };
    let (mut out, mut h) = (lattice_mesh(surface, spacing)?, spacing);
    if let Resolution::TargetNodes(n) = resolution {
        // One correction for the boundary layer the volume estimate misses.
        h *= (out.nodes.len() as f64 / n as f64).cbrt();
        out = lattice_mesh(surface, h)?;
    }
    let report = report(&out, h, volume);
    Ok((out, report))
}

/// Winding number of `surface` at points on vertical columns: for each column `(x, y)` and each
/// of the heights `zs` (ascending), whether the point is inside (non-zero winding number).
struct ColumnClassifier<'a> {
    surface: &'a Surface,
    lo: [f64; 2],
    bin: f64,
    dims: [usize; 2],
    bins: Vec<Vec<u32>>,
}

impl<'a> ColumnClassifier<'a> {
    fn new(surface: &'a Surface, bin: f64) -> Self {
        let (lo, hi) = surface.bounds();
        let dims = [
            (((hi[0] - lo[0]) / bin).floor() as usize + 1).max(1),
            (((hi[1] - lo[1]) / bin).floor() as usize + 1).max(1),
        ];
        let mut bins = vec![Vec::new(); dims[0] * dims[1]];
        for (t, tri) in surface.triangles.iter().enumerate() {
            let p = tri.map(|i| surface.vertices[i as usize]);
            let bx = |v: f64| (((v - lo[0]) / bin).floor().max(0.0) as usize).min(dims[0] - 1);
            let by = |v: f64| (((v - lo[1]) / bin).floor().max(0.0) as usize).min(dims[1] - 1);
            let (x0, x1) = (bx(p[0][0].min(p[1][0]).min(p[2][0])), bx(p[0][0].max(p[1][0]).max(p[2][0])));
            let (y0, y1) = (by(p[0][1].min(p[1][1]).min(p[2][1])), by(p[0][1].max(p[1][1]).max(p[2][1])));
            for i in x0..=x1 {
                for j in y0..=y1 {
                    bins[i + dims[0] * j].push(t as u32);
                }
            }
        }
        Self { surface, lo: [lo[0], lo[1]], bin, dims, bins }
    }

    /// Inside flags for heights `zs` (ascending) on the column through `(x, y)`.
    fn column(&self, x: f64, y: f64, zs: &[f64], out: &mut Vec<bool>, crossings: &mut Vec<(f64, i32)>) {
        out.clear();
        crossings.clear();
        let (i, j) = ((x - self.lo[0]) / self.bin, (y - self.lo[1]) / self.bin);
        if i >= 0.0 && j >= 0.0 && (i as usize) < self.dims[0] && (j as usize) < self.dims[1] {
            for &t in &self.bins[i as usize + self.dims[0] * j as usize] {
                let [a, b, c] = self.surface.triangles[t as usize].map(|k| self.surface.vertices[k as usize]);
                // Barycentric coordinates of (x, y) in the projected triangle.
                let d = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
                if d == 0.0 {
                    continue;
                }
                let l1 = ((x - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (y - a[1])) / d;
                let l2 = ((b[0] - a[0]) * (y - a[1]) - (x - a[0]) * (b[1] - a[1])) / d;
                let l0 = 1.0 - l1 - l2;
                if l0 < 0.0 || l1 < 0.0 || l2 < 0.0 {
                    continue;
                }
                let z = l0 * a[2] + l1 * b[2] + l2 * c[2];
                // Projected area > 0: the normal points up, so going up we leave the volume.
                crossings.push((z, if d > 0.0 { -1 } else { 1 }));
            }
        }
        crossings.sort_by(|p, q| p.0.total_cmp(&q.0));
        let (mut w, mut k) = (0i32, 0usize);
        for &z in zs {
            while k < crossings.len() && crossings[k].0 < z {
                w += crossings[k].1;
                k += 1;
            }
            out.push(w != 0);
        }
    }
}

fn lattice_mesh(surface: &Surface, h: f64) -> Result<TetMeshOut, StuffingError> {
    let (lo, hi) = surface.bounds();
    // One cell of margin on every side.
    let origin = [lo[0] - h, lo[1] - h, lo[2] - h];
    let n = [0, 1, 2].map(|k| ((hi[k] - lo[k]) / h).ceil() as usize + 2);
    let cells = n.iter().map(|&c| c as u64).product::<u64>();
    if cells > MAX_CELLS {
        return Err(StuffingError::TooFine { spacing: h, cells, limit: MAX_CELLS });
    }
    let classifier = ColumnClassifier::new(surface, h);
    // Irrational offsets keep columns off edges and vertices.
    let (ox, oy) = (h * 1.234_567e-7, h * 7.654_321e-8);
    let corner_z: Vec<f64> = (0..=n[2]).map(|k| origin[2] + k as f64 * h).collect();
    let centre_z: Vec<f64> = (0..n[2]).map(|k| origin[2] + (k as f64 + 0.5) * h).collect();
    let corner = |i: usize, j: usize, k: usize| i + (n[0] + 1) * (j + (n[1] + 1) * k);
    let corner_count = (n[0] + 1) * (n[1] + 1) * (n[2] + 1);
    let centre = |i: usize, j: usize, k: usize| corner_count + i + n[0] * (j + n[1] * k);
    let total = corner_count + n[0] * n[1] * n[2];
    let mut inside = vec![false; total];
    let (mut flags, mut crossings) = (Vec::new(), Vec::new());
    for j in 0..=n[1] {
        for i in 0..=n[0] {
            classifier.column(
                origin[0] + i as f64 * h + ox,
                origin[1] + j as f64 * h + oy,
                &corner_z,
                &mut flags,
                &mut crossings,
            );
            for (k, &f) in flags.iter().enumerate() {
                inside[corner(i, j, k)] = f;
            }
        }
    }
    for j in 0..n[1] {
        for i in 0..n[0] {
            let (x, y) = (origin[0] + (i as f64 + 0.5) * h + ox, origin[1] + (j as f64 + 0.5) * h + oy);
            classifier.column(x, y, &centre_z, &mut flags, &mut crossings);
            for (k, &f) in flags.iter().enumerate() {
                inside[centre(i, j, k)] = f;
            }
        }
    }
    let position = |v: usize| -> [f64; 3] {
        if v < corner_count {
            let (i, r) = (v % (n[0] + 1), v / (n[0] + 1));
            let (j, k) = (r % (n[1] + 1), r / (n[1] + 1));
            [origin[0] + i as f64 * h, origin[1] + j as f64 * h, origin[2] + k as f64 * h]
        } else {
            let c = v - corner_count;
            let (i, r) = (c % n[0], c / n[0]);
            let (j, k) = (r % n[1], r / n[1]);
            [origin[0] + (i as f64 + 0.5) * h, origin[1] + (j as f64 + 0.5) * h, origin[2] + (k as f64 + 0.5) * h]
        }
    };
    // For each pair of face-adjacent cells: the edge between their centres and the 4 edges of
    // the shared face's square give 4 tetrahedra.
    let mut tets: Vec<[usize; 4]> = Vec::new();
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let c1 = centre(i, j, k);
                for axis in 0..3 {
                    let (mut a, mut b, mut c) = (i, j, k);
                    match axis {
                        0 => a += 1,
                        1 => b += 1,
                        _ => c += 1,
                    }
                    if a >= n[0] || b >= n[1] || c >= n[2] {
                        continue;
                    }
                    let c2 = centre(a, b, c);
                    // The shared face lies at the far side of cell (i, j, k) along `axis`.
                    let square: [usize; 4] = match axis {
                        0 => [
                            corner(i + 1, j, k),
                            corner(i + 1, j + 1, k),
                            corner(i + 1, j + 1, k + 1),
                            corner(i + 1, j, k + 1),
                        ],
                        1 => [
                            corner(i, j + 1, k),
                            corner(i + 1, j + 1, k),
                            corner(i + 1, j + 1, k + 1),
                            corner(i, j + 1, k + 1),
                        ],
                        _ => [
                            corner(i, j, k + 1),
                            corner(i + 1, j, k + 1),
                            corner(i + 1, j + 1, k + 1),
                            corner(i, j + 1, k + 1),
                        ],
                    };
                    for e in 0..4 {
                        let t = [c1, c2, square[e], square[(e + 1) % 4]];
                        if t.iter().filter(|&&v| inside[v]).count() >= KEEP_INSIDE {
                            tets.push(t);
                        }
                    }
                }
            }
        }
    }
    // Compact the used nodes and orient positively.
    let mut index = vec![u32::MAX; total];
    let mut nodes = Vec::new();
    let mut out_tets = Vec::with_capacity(tets.len());
    for t in tets {
        let mut q = t.map(|v| {
            if index[v] == u32::MAX {
                index[v] = nodes.len() as u32;
                nodes.push(position(v));
            }
            index[v]
        });
        if signed_volume(q.map(|v| nodes[v as usize])) < 0.0 {
            q.swap(2, 3);
        }
        out_tets.push(q);
    }
    Ok(TetMeshOut { nodes, tets: out_tets })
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

/// Dihedral angles (degrees) of a tetrahedron at its 6 edges.
pub fn dihedral_angles(p: [[f64; 3]; 4]) -> [f64; 6] {
    // Face normals (outward-agnostic): face k is opposite vertex k.
    let faces = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]];
    let normal = |f: [usize; 3]| {
        let n = cross(sub(p[f[1]], p[f[0]]), sub(p[f[2]], p[f[0]]));
        let l = norm(n);
        [n[0] / l, n[1] / l, n[2] / l]
    };
    let mut out = [0.0; 6];
    let mut k = 0;
    for a in 0..4 {
        for b in a + 1..4 {
            // The edge shared by the faces opposite the two other vertices.
            let others: Vec<usize> = (0..4).filter(|&v| v != a && v != b).collect();
            let (f1, f2) = (faces[others[0]], faces[others[1]]);
            let (mut n1, mut n2) = (normal(f1), normal(f2));
            // Orient both normals outward.
            let c = [0, 1, 2].map(|i| 0.25 * (p[0][i] + p[1][i] + p[2][i] + p[3][i]));
            if dot(n1, sub(p[f1[0]], c)) < 0.0 {
                n1 = n1.map(|x| -x);
            }
            if dot(n2, sub(p[f2[0]], c)) < 0.0 {
                n2 = n2.map(|x| -x);
            }
            out[k] = 180.0 - dot(n1, n2).clamp(-1.0, 1.0).acos().to_degrees();
            k += 1;
        }
    }
    out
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

fn report(m: &TetMeshOut, h: f64, surface_volume: f64) -> MeshReport {
    let mut r = MeshReport {
        spacing: h,
        nodes: m.nodes.len(),
        tets: m.tets.len(),
        min_dihedral_deg: 180.0,
        max_dihedral_deg: 0.0,
        surface_volume,
        ..Default::default()
    };
    for t in &m.tets {
        let p = t.map(|v| m.nodes[v as usize]);
        for d in dihedral_angles(p) {
            r.min_dihedral_deg = r.min_dihedral_deg.min(d);
            r.max_dihedral_deg = r.max_dihedral_deg.max(d);
        }
        let rr = radius_ratio(p);
        r.radius_ratio_histogram[((rr * 10.0) as usize).min(9)] += 1;
        r.volume += signed_volume(p);
    }
    r
}

#[cfg(test)]
mod tests {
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
    fn bcc_tetrahedra_have_the_lattice_angles() {
        let s = sphere(1.0, 24, 48);
        assert!(s.signed_volume() > 0.0);
        let (m, r) = mesh(&s, Resolution::Spacing(0.2)).expect("mesh");
        println!("{r}");
        assert!((r.min_dihedral_deg - 60.0).abs() < 1e-6 && (r.max_dihedral_deg - 90.0).abs() < 1e-6);
        assert!(m.tets.iter().all(|t| signed_volume(t.map(|v| m.nodes[v as usize])) > 0.0));
        assert!((r.volume / r.surface_volume - 1.0).abs() < 0.15, "{r}");
    }

    #[test]
    fn target_node_count_is_met_and_volume_converges() {
        let s = sphere(1.0, 48, 96);
        let mut last = f64::INFINITY;
        for target in [2_000, 10_000, 50_000] {
            let (m, r) = mesh(&s, Resolution::TargetNodes(target)).expect("mesh");
            let err = (r.volume / r.surface_volume - 1.0).abs();
            println!(
                "target {target}: {} nodes, spacing {:.4}, volume error {:.2}%",
                m.nodes.len(),
                r.spacing,
                100.0 * err
            );
            assert!((m.nodes.len() as f64 / target as f64 - 1.0).abs() < 0.15, "{} nodes for {target}", m.nodes.len());
            assert!(err < last, "volume error must fall with refinement");
            last = err;
        }
    }

    #[test]
    fn inward_orientation_and_overlap_mesh_as_the_union() {
        let a = sphere(1.0, 16, 32);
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
        println!("union mesh volume {:.4} vs exact {union:.4} ({} tets)", ru.volume, mu.tets.len());
        assert!((ru.volume / union - 1.0).abs() < 0.08);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(matches!(mesh(&Surface::default(), Resolution::TargetNodes(100)), Err(StuffingError::Empty { .. })));
        let mut s = sphere(1.0, 8, 8);
        s.vertices[3][1] = f64::NAN;
        assert_eq!(mesh(&s, Resolution::Spacing(0.1)), Err(StuffingError::NonFinite { vertex: 3 }));
        let s = sphere(1.0, 8, 8);
        assert!(matches!(mesh(&s, Resolution::Spacing(1e-4)), Err(StuffingError::TooFine { .. })));
    }
}
