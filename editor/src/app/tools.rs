//! The tools sub-state: what a left drag in the viewport does, the brush, the material it
//! paints and the stroke being painted; the instrument being placed and the timeline time its
//! keyframes snap to; the ruler's points and the lasso.

use fissure::scenario::PoseSource;

use crate::geometry::Brush;

/// What a left drag in the viewport does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tool {
    /// Orbit the camera.
    Orbit,
    /// Paint the selected region's material onto tetrahedra.
    PaintRegion,
    /// Paint nodes into the fixed group.
    PaintFixed,
    /// Drive the live instrument with the mouse (stands in for the haptic device).
    Drive,
    /// Click the surface to place a spatula there (its blade along the surface normal); with an
    /// instrument selected, its keyframe at the timeline time moves there. The gizmo moves and
    /// turns the selected instrument's pose.
    Place,
    /// Click two points of the surface: the distance between them.
    Ruler,
    /// Drag a lasso (or, with Shift held at the start, a rectangle) around surface nodes or
    /// tetrahedra: they become fixed, or take the selected material.
    Lasso,
    /// Click the surface: the connected piece of the region under the pointer takes the
    /// selected material.
    Fill,
    /// Click the surface: the mesh panel's finer ball (the graded lattice's region) is centred
    /// there, for the next re-mesh.
    BallCentre,
}

/// Which direction a placed blade's width follows (projected onto the surface's tangent plane).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WidthAlong {
    /// The view's horizontal (the camera's right).
    View,
    /// A world axis.
    Axis(usize),
}

/// What the lasso selects.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LassoTarget {
    /// Surface nodes, added to the fixed group.
    FixedNodes,
    /// Tetrahedra (by centroid), given the selected material.
    RegionTets,
}

/// A gizmo handle: translate along, or rotate about, one of the blade's axes (0 length, 1
/// width, 2 thickness).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Handle {
    /// Move along the axis.
    Translate(usize),
    /// Turn about the axis.
    Rotate(usize),
}

/// A gizmo drag in progress: the handle, the pose and the document when it started.
#[derive(Clone, Debug)]
pub(crate) struct GizmoDrag {
    pub(crate) handle: Handle,
    pub(crate) start: PoseSource,
    pub(crate) before: fissure::scenario::ScenarioSource,
    /// Where the pointer was pressed, viewport coordinates.
    pub(crate) from: [f32; 2],
}

/// The keyframe depths and the instruments and mesh (its grid's address) they were computed for.
pub(crate) type DepthCache =
    ((Vec<fissure::scenario::InstrumentSource>, Option<usize>), Vec<Vec<super::authoring::KeyDepth>>);

/// The current tool and its settings.
#[derive(Clone, Debug)]
pub struct ToolState {
    /// Current tool.
    pub tool: Tool,
    /// Brush size.
    pub brush: Brush,
    /// Material the region brush paints (index).
    pub paint_material: usize,
    /// The open stroke: tetrahedra (region brush) or nodes (fixed brush) of the tagged mesh,
    /// sorted; committed when the drag ends.
    pub(crate) stroke: Vec<u32>,
    /// The instrument the place tool and the gizmo act on (index), if any.
    pub selected_instrument: Option<usize>,
    /// The timeline time, seconds: instruments are drawn at it while no preview runs, and
    /// placing or the gizmo sets the selected instrument's keyframe at it.
    pub timeline_s: f64,
    /// Which way a placed blade's width runs.
    pub width_along: WidthAlong,
    /// How far a newly placed spatula presses in along the normal by its second keyframe, in
    /// the file's unit (none: a third of its length).
    pub press: Option<f64>,
    /// The ruler's picked points (0 to 2), metres.
    pub ruler: Vec<[f64; 3]>,
    /// What the lasso selects.
    pub lasso_target: LassoTarget,
    /// The lasso also takes what is hidden behind the surface (else only nodes facing the view).
    pub lasso_through: bool,
    /// The lasso being drawn, viewport pixels; a rectangle when `lasso_rect`.
    pub(crate) lasso: Vec<[f32; 2]>,
    pub(crate) lasso_rect: bool,
    /// The gizmo drag in progress.
    pub(crate) gizmo: Option<GizmoDrag>,
    /// How deep each keyframe puts its blade into the tissue, for the instruments it was
    /// computed for.
    pub(crate) depths: Option<DepthCache>,
}

impl Default for ToolState {
    fn default() -> Self {
        Self {
            tool: Tool::Orbit,
            brush: Brush { radius_m: 4e-3, depth_m: 4e-3 },
            paint_material: 0,
            stroke: Vec::new(),
            selected_instrument: None,
            timeline_s: 0.0,
            width_along: WidthAlong::View,
            press: None,
            ruler: Vec::new(),
            lasso_target: LassoTarget::FixedNodes,
            lasso_through: false,
            lasso: Vec::new(),
            lasso_rect: false,
            gizmo: None,
            depths: None,
        }
    }
}
