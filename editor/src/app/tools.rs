//! The tools sub-state: what a left drag in the viewport does, the brush, the material it
//! paints and the stroke being painted.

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
}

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
}

impl Default for ToolState {
    fn default() -> Self {
        Self {
            tool: Tool::Orbit,
            brush: Brush { radius_m: 4e-3, depth_m: 4e-3 },
            paint_material: 0,
            stroke: Vec::new(),
        }
    }
}
