//! Selectors: regions of space that pick tetrahedra (by centroid) and nodes (by position) in a
//! scenario's regions, carving and groups, and the point-in-surface tests `inside-surface` loads.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use super::{ScenarioError, ScenarioSource, ToolError};

/// A region of space: selects tetrahedra by centroid, nodes by position.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Selector {
    /// Everything.
    All,
    /// An axis-aligned box.
    Box {
        /// Corner.
        min: [f64; 3],
        /// Corner.
        max: [f64; 3],
    },
    /// A ball.
    Sphere {
        /// Centre.
        centre: [f64; 3],
        /// Radius.
        radius: f64,
    },
    /// An axis-aligned ellipsoid.
    Ellipsoid {
        /// Centre.
        centre: [f64; 3],
        /// Semi-axes.
        radii: [f64; 3],
    },
    /// The side of a plane the normal points away from: `(p - point) . normal <= 0`.
    HalfSpace {
        /// A point on the plane.
        point: [f64; 3],
        /// Outward normal.
        normal: [f64; 3],
    },
    /// Points within `tolerance` of the plane `axis = value` (a face of a box).
    Plane {
        /// 0, 1, 2 for x, y, z.
        axis: usize,
        /// Coordinate.
        value: f64,
        /// Tolerance (default 1e-6 in the file's unit).
        #[serde(default = "default_plane_tol")]
        tolerance: f64,
    },
    /// Points within `radius` of a polyline (a band along a fissure).
    Band {
        /// Polyline vertices.
        polyline: Vec<[f64; 3]>,
        /// Half-thickness of the band.
        radius: f64,
    },
    /// Inside a second closed surface (a file, relative to the scenario), by winding number.
    InsideSurface {
        /// The surface file.
        path: String,
    },
    /// Explicit indices (what the editor's brush writes): tetrahedra for regions and carving,
    /// nodes for groups, in the order of the compiled mesh.
    List(Vec<u32>),
    /// Everything the inner selector does not select.
    Not(Box<Selector>),
}

/// Squared distance from `p` to the segment `a b`.
fn segment_distance2(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
    let t = if l2 > 0.0 { ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / l2).clamp(0.0, 1.0) } else { 0.0 };
    (0..3).map(|k| (ap[k] - t * ab[k]).powi(2)).sum()
}

fn default_plane_tol() -> f64 {
    1e-6
}

/// Point-in-surface tests for the `inside-surface` selectors of a source, by path.
#[derive(Default)]
pub struct SurfaceTests {
    tests: HashMap<String, InsideTest>,
}

/// Whether a point (file unit) is inside a surface.
pub type InsideTest = Box<dyn Fn([f64; 3]) -> bool + Send + Sync>;

/// Loads the inside test of a surface file (the `preprocess` crate provides one).
pub type InsideLoader<'a> = &'a dyn Fn(&std::path::Path) -> Result<InsideTest, ToolError>;

impl SurfaceTests {
    /// Loads a test for every surface `src` names, resolving paths against `base`.
    pub fn load(
        src: &ScenarioSource,
        path: &str,
        base: &std::path::Path,
        loader: Option<InsideLoader>,
    ) -> Result<Self, ScenarioError> {
        let mut tests = HashMap::new();
        for file in src.selector_surfaces() {
            let field = format!("inside-surface '{file}'");
            let Some(loader) = loader else {
                return Err(ScenarioError::Invalid {
                    path: path.into(),
                    field,
                    what: "needs the preprocess surface reader (use the fissure command line)".into(),
                });
            };
            let test =
                loader(&base.join(&file)).map_err(|source| ScenarioError::Tool { path: path.into(), field, source })?;
            tests.insert(file, test);
        }
        Ok(Self { tests })
    }
}

impl Selector {
    /// Whether the item with `index` at position `p` (file unit) is selected. Index lists
    /// match by index; `inside-surface` uses the loaded test (no test loaded: not selected).
    pub fn selects(&self, index: usize, p: [f64; 3], surfaces: &SurfaceTests) -> bool {
        match self {
            Selector::All => true,
            Selector::Box { min, max } => (0..3).all(|k| p[k] >= min[k] && p[k] <= max[k]),
            Selector::Sphere { centre, radius } => {
                (0..3).map(|k| (p[k] - centre[k]).powi(2)).sum::<f64>() <= radius * radius
            }
            Selector::Ellipsoid { centre, radii } => {
                (0..3).map(|k| ((p[k] - centre[k]) / radii[k]).powi(2)).sum::<f64>() <= 1.0
            }
            Selector::HalfSpace { point, normal } => (0..3).map(|k| (p[k] - point[k]) * normal[k]).sum::<f64>() <= 0.0,
            Selector::Plane { axis, value, tolerance } => (p[*axis] - value).abs() <= *tolerance,
            Selector::Band { polyline, radius } => {
                polyline.windows(2).any(|w| segment_distance2(p, w[0], w[1]) <= radius * radius)
                    || (polyline.len() == 1 && segment_distance2(p, polyline[0], polyline[0]) <= radius * radius)
            }
            Selector::InsideSurface { path } => surfaces.tests.get(path).is_some_and(|t| t(p)),
            Selector::List(ids) => ids.contains(&(index as u32)),
            Selector::Not(s) => !s.selects(index, p, surfaces),
        }
    }

    /// [`Selector::selects`] for every item at once (item `i` at `positions[i]`): index lists
    /// mark their indices directly, so a painted list costs its length, not items x length.
    pub fn mask(&self, positions: &[[f64; 3]], surfaces: &SurfaceTests) -> Vec<bool> {
        match self {
            Selector::List(ids) => {
                let mut m = vec![false; positions.len()];
                for &i in ids {
                    if let Some(x) = m.get_mut(i as usize) {
                        *x = true;
                    }
                }
                m
            }
            Selector::Not(s) => s.mask(positions, surfaces).into_iter().map(|x| !x).collect(),
            other => positions.iter().enumerate().map(|(i, &p)| other.selects(i, p, surfaces)).collect(),
        }
    }
}
