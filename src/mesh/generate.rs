//! Structured meshes generated in code: the paper's benchmark cubes (5 tetrahedra per hexahedron)
//! and boxes for tests and the demo.

use super::{NodeId, TetMesh};

/// A box `[0, size]` filled with a grid of `nodes[0] x nodes[1] x nodes[2]` nodes, each hexahedral
/// cell split into 5 tetrahedra. Neighbouring cells use mirrored splits so that face diagonals
/// match and the mesh is conforming. Node `(i, j, k)` has index `i + nx * (j + ny * k)`.
///
/// `n^3` nodes give `5 (n-1)^3` tetrahedra: 25^3 = 15,625 nodes and 69,120 tetrahedra (the
/// paper's assembly benchmark), 15x15x21 = 4,725 nodes and 19,600 tetrahedra.
pub fn box_grid(nodes: [usize; 3], size_m: [f64; 3]) -> TetMesh {
    let [nx, ny, nz] = nodes;
    assert!(nx >= 2 && ny >= 2 && nz >= 2, "a box grid needs at least 2 nodes per side");
    let mut rest = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                rest.push([
                    size_m[0] * i as f64 / (nx - 1) as f64,
                    size_m[1] * j as f64 / (ny - 1) as f64,
                    size_m[2] * k as f64 / (nz - 1) as f64,
                ]);
            }
        }
    }
    let id = |i: usize, j: usize, k: usize| (i + nx * (j + ny * k)) as NodeId;
    let mut tets = Vec::with_capacity(5 * (nx - 1) * (ny - 1) * (nz - 1));
    for k in 0..nz - 1 {
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                // c[a][b][c] is the corner at offset (a, b, c).
                let c = |a: usize, b: usize, d: usize| id(i + a, j + b, k + d);
                let even = (i + j + k) % 2 == 0;
                // Corners of one parity form the central tetrahedron; each corner of the other
                // parity cuts off a corner tetrahedron with its three neighbours.
                let (centre, corners) = if even {
                    ([(0, 0, 0), (1, 1, 0), (1, 0, 1), (0, 1, 1)], [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1)])
                } else {
                    ([(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1)], [(0, 0, 0), (1, 1, 0), (1, 0, 1), (0, 1, 1)])
                };
                tets.push(centre.map(|(a, b, d)| c(a, b, d)));
                for (a, b, d) in corners {
                    let nb = [(1 - a, b, d), (a, 1 - b, d), (a, b, 1 - d)];
                    tets.push([
                        c(a, b, d),
                        c(nb[0].0, nb[0].1, nb[0].2),
                        c(nb[1].0, nb[1].1, nb[1].2),
                        c(nb[2].0, nb[2].1, nb[2].2),
                    ]);
                }
            }
        }
    }
    let mut mesh = TetMesh::new(rest, tets);
    mesh.fix_orientation();
    mesh
}

/// A cube of `n^3` nodes and side `side_m`.
pub fn cube(n: usize, side_m: f64) -> TetMesh {
    box_grid([n, n, n], [side_m; 3])
}

/// Moves every node not on the box's boundary by up to `fraction` of the grid spacing in each
/// direction (deterministic for a given `seed`), giving an irregular mesh for patch tests.
pub fn jitter_interior(mesh: &mut TetMesh, fraction: f64, seed: u64) {
    let (lo, hi) = mesh.bounds();
    let mut rng = SplitMix64(seed);
    // Grid spacing estimate: the shortest edge of the first tetrahedron.
    let t = mesh.tets[0].map(|n| mesh.rest[n as usize]);
    let mut h = f64::INFINITY;
    for a in 0..4 {
        for b in a + 1..4 {
            let e = super::sub(t[a], t[b]);
            h = h.min(super::dot(e, e).sqrt());
        }
    }
    let eps = 1e-9 * h;
    for p in &mut mesh.rest {
        let boundary = (0..3).any(|k| (p[k] - lo[k]).abs() < eps || (p[k] - hi[k]).abs() < eps);
        if !boundary {
            for q in p.iter_mut() {
                *q += fraction * h * (2.0 * rng.next_f64() - 1.0);
            }
        }
    }
}

/// A small deterministic generator (SplitMix64) for reproducible test meshes.
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_counts_volume_and_conformity() {
        let m = cube(5, 1.0);
        assert_eq!(m.num_nodes(), 125);
        assert_eq!(m.num_tets(), 5 * 64);
        m.validate().expect("valid");
        let v: f64 = (0..m.num_tets()).map(|t| m.tet_volume(t)).sum();
        assert!((v - 1.0).abs() < 1e-12, "volume {v}");
        // Conforming: every interior face is shared by exactly two tetrahedra.
        let mut faces = std::collections::HashMap::new();
        for t in &m.tets {
            for skip in 0..4 {
                let mut f: Vec<u32> = (0..4).filter(|&i| i != skip).map(|i| t[i]).collect();
                f.sort();
                *faces.entry(f).or_insert(0) += 1;
            }
        }
        let boundary = faces.values().filter(|&&c| c == 1).count();
        assert!(faces.values().all(|&c| c <= 2));
        // 6 faces, 4x4 quads each, 2 triangles per quad.
        assert_eq!(boundary, 6 * 16 * 2);
    }
}
