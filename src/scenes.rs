//! Built-in scenes, generated in code with their size as a parameter.

use serde::Serialize;

use crate::constraints::{ConstraintGroup, Motion};
use crate::material::Material;
use crate::mesh::generate::box_grid;
use crate::model::{Model, ModelError};
use crate::step::{Simulator, StepError, StepSettings};

/// Why a scene could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The model (mesh or materials) is invalid.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The boundary conditions are invalid.
    #[error(transparent)]
    Step(#[from] StepError),
}

/// The paper's benchmark problem: a box grid in a cube, bottom face fixed, top face moved down
/// at a constant speed (the surface nodes of two opposite faces constrained).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CubeProblem {
    /// Nodes per side (x, y, z).
    pub nodes: [usize; 3],
    /// Cube side, metres.
    pub side_m: f64,
    /// Material of the whole cube.
    pub material: Material,
    /// Speed at which the top face is pushed down, m/s.
    pub push_speed_m_per_s: f64,
}

impl Default for CubeProblem {
    /// 25^3 nodes, 48 mm, E 1000 Pa, nu 0.4, rho 1000 kg/m^3, pushed at 5 mm/s.
    fn default() -> Self {
        Self { nodes: [25; 3], side_m: 0.048, material: Material::SOFT_TISSUE, push_speed_m_per_s: 0.005 }
    }
}

/// Nodes at which displacements are reported so that other FEM codes can be compared.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Probes {
    /// The node nearest the cube's centre.
    pub centre: u32,
    /// The node nearest the centre of the lateral face x = side, at mid-height.
    pub lateral: u32,
}

impl CubeProblem {
    /// Builds the simulator: group "base" (z = 0, fixed) and group "top" (z = side, pushed).
    pub fn build(&self, settings: StepSettings) -> Result<Simulator, SceneError> {
        let mesh = box_grid(self.nodes, [self.side_m; 3]);
        let model = Model::new(mesh, vec![self.material])?;
        let tol = 1e-9 * self.side_m;
        let base = model.mesh.nodes_on_plane(2, 0.0, tol);
        let top = model.mesh.nodes_on_plane(2, self.side_m, tol);
        let mut top_group = ConstraintGroup::new(
            "top",
            top,
            Motion::Translate { velocity_m_per_s: [0.0, 0.0, -self.push_speed_m_per_s] },
        );
        top_group.torque_point_m = [self.side_m / 2.0, self.side_m / 2.0, self.side_m];
        let groups = vec![ConstraintGroup::new("base", base, Motion::Fixed), top_group];
        Ok(Simulator::new(model, groups, settings)?)
    }

    /// The probe nodes of this problem's mesh.
    pub fn probes(&self, model: &Model) -> Probes {
        let h = self.side_m / 2.0;
        Probes { centre: model.mesh.nearest_node([h, h, h]), lateral: model.mesh.nearest_node([self.side_m, h, h]) }
    }
}

/// The default demo scene (until instruments land): a block of tissue, 40 x 40 x 30 mm, on a
/// fixed base, pressed from above by a prescribed plate moving down at 5 mm/s.
pub fn demo_block() -> Result<Simulator, SceneError> {
    let (w, h) = (0.040, 0.030);
    let mesh = box_grid([11, 11, 9], [w, w, h]);
    let model = Model::new(mesh, vec![Material::SOFT_TISSUE])?;
    let tol = 1e-9;
    let base = model.mesh.nodes_on_plane(2, 0.0, tol);
    // The plate covers the middle of the top face.
    let plate: Vec<u32> = model
        .mesh
        .nodes_on_plane(2, h, tol)
        .into_iter()
        .filter(|&n| {
            let p = model.mesh.rest[n as usize];
            (p[0] - w / 2.0).abs() <= w / 4.0 + tol && (p[1] - w / 2.0).abs() <= w / 4.0 + tol
        })
        .collect();
    let mut plate_group =
        ConstraintGroup::new("plate", plate, Motion::Translate { velocity_m_per_s: [0.0, 0.0, -0.005] });
    plate_group.torque_point_m = [w / 2.0, w / 2.0, h];
    let groups = vec![ConstraintGroup::new("base", base, Motion::Fixed), plate_group];
    let settings = StepSettings::default();
    Ok(Simulator::new(model, groups, settings)?)
}
