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
mod geometry;
pub mod import;
pub mod inside;
pub mod labelmesh;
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
}
