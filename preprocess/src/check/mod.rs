//! What is wrong with a triangle surface, and the repairs that are safe to make automatically.
//!
//! [`check`] counts what matters before meshing the inside of a surface: duplicate vertices,
//! degenerate and repeated triangles, boundary and non-manifold edges, holes, non-manifold
//! vertices, inconsistent winding, components, orientation and self-intersections.
//! [`repair()`] merges duplicates, drops degenerate and repeated triangles, makes the winding
//! consistent and outward, closes small holes and drops unreferenced vertices. It does not
//! remove self-intersections or split non-manifold edges and vertices: those need a person (or
//! a meshing method that tolerates them) and are left for [`check`] to report.
//!
//! Positions are compared with a tolerance of [`RELATIVE_TOLERANCE`] times the diagonal of the
//! bounding box. The self-intersection test is exact for the given f64 coordinates (adaptive
//! orientation predicates); pairs of triangles that share a vertex are not tested.

mod intersection;
mod repair;
mod report;
mod tolerance;
mod topology;

pub use intersection::{SelfIntersections, self_intersecting_pairs};
pub use repair::{MAX_HOLE_EDGES, RepairLog, RepairOptions, repair, repair_with};
pub use report::{MAX_REPORTED_INTERSECTIONS, Orientation, SurfaceReport, check};
pub use tolerance::RELATIVE_TOLERANCE;
pub(crate) use tolerance::coincident_representatives;
