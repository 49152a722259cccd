//! Fissure's preprocessing: from a scanned surface to tetrahedra.
//!
//! Geometry: [`import`] reads surface and volume mesh files, [`check`] reports and repairs what
//! is wrong with a surface, [`volume`] what is wrong with a volume mesh read from a file,
//! [`stuffing`] fills the inside of a surface with tetrahedra, [`labelmesh`] a label volume,
//! [`inside`] tells whether points are inside a surface ([`winding`]: the generalised winding
//! number it uses for open ones), [`progress`] reports long steps. None of
//! these knows the simulation core. [`scenario`] is the glue to it (the one module that uses the
//! core, built without its GPU feature): it meshes what a scenario source asks for and loads its
//! `inside-surface` tests, for the command line, the editor and the tests alike. Units: the
//! importers return the file's numbers as they are, with the unit the caller declares; meshing
//! works in whatever unit it is given.

pub mod check;
pub mod distance;
mod geometry;
pub mod import;
pub mod inside;
pub mod labelmesh;
pub mod listing;
pub mod progress;
pub mod scenario;
mod spatial;
pub mod stuffing;
pub mod volume;
pub mod winding;

/// A triangle surface: vertices and triangles (indices into `vertices`, counter-clockwise seen
/// from outside for a consistently oriented closed surface).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Surface {
    /// Vertex positions.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles.
    pub triangles: Vec<[u32; 3]>,
}

impl Surface {
    /// Signed volume enclosed (positive for an outward-oriented closed surface).
    pub fn signed_volume(&self) -> f64 {
        geometry::enclosed_signed_volume(&self.vertices, &self.triangles)
    }

    /// Axis-aligned bounds `(min, max)`.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        geometry::bounds(&self.vertices)
    }

    /// The distance from each of `points` to the nearest triangle (infinite for a surface with
    /// none), in parallel over a grid of the triangles: what the editor's distance colour map
    /// shows.
    pub fn distances(&self, points: &[[f64; 3]]) -> Vec<f64> {
        self.closest(points).into_iter().map(|(d, _)| d).collect()
    }

    /// For each of `points`, the distance to the nearest triangle and that triangle's index
    /// (infinite and `u32::MAX` for a surface with none). Triangles with an index out of range
    /// or a non-finite corner are left out, as the check leaves them out.
    pub fn closest(&self, points: &[[f64; 3]]) -> Vec<(f64, u32)> {
        use rayon::prelude::*;
        let valid: Vec<u32> = (0..self.triangles.len() as u32)
            .filter(|&t| {
                self.triangles[t as usize]
                    .iter()
                    .all(|&i| self.vertices.get(i as usize).is_some_and(|p| p.iter().all(|x| x.is_finite())))
            })
            .collect();
        let tris: Vec<[[f64; 3]; 3]> =
            valid.iter().map(|&t| self.triangles[t as usize].map(|i| self.vertices[i as usize])).collect();
        let edges: f64 = tris
            .iter()
            .map(|[a, b, c]| geometry::norm(geometry::sub(*a, *b)) + geometry::norm(geometry::sub(*b, *c)))
            .sum();
        let mean_edge = edges / (2 * tris.len()).max(1) as f64;
        let grid = spatial::TriangleGrid::new(tris, (2.0 * mean_edge).max(f64::MIN_POSITIVE));
        points
            .par_iter()
            .map(|&p| {
                let (d, t) = grid.closest(p);
                (d, valid.get(t as usize).copied().unwrap_or(u32::MAX))
            })
            .collect()
    }
}
