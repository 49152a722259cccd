//! The built-in scenes, generated in code with their size as a parameter: the paper's cube
//! benchmark, blunt dissection, brain retraction and a demo block.

use serde::Serialize;

use crate::backend::Simulator;
use crate::constraints::{ConstraintGroup, Motion};
use crate::material::Material;
use crate::mesh::compact;
use crate::mesh::generate::box_grid;
use crate::model::Model;
use crate::scene::{SceneError, SceneSpec};
use crate::step::StepSettings;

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

/// Names of the built-in scenes.
pub const BUILT_IN: [&str; 3] = ["blunt-dissection", "brain-retraction", "demo-block"];

/// A built-in scene by name, at the given size scale (1 = the paper's size).
pub fn built_in(name: &str, scale: f64) -> Option<Result<SceneSpec, SceneError>> {
    match name {
        "blunt-dissection" => Some(blunt_dissection(scale)),
        "brain-retraction" => Some(brain_retraction(scale)),
        "demo-block" => Some(demo_block().map(|sim| SceneSpec {
            name: "demo-block".into(),
            groups: sim.groups.clone(),
            settings: sim.settings,
            model: sim.model,
            instruments: Vec::new(),
            surface_nodes: None,
        })),
        _ => None,
    }
}

/// Materials of the blunt-dissection scene (METHOD 8): body E 1000 Pa, nu 0.4, threshold 1000 Pa;
/// connective tissue E 100 Pa, nu 0.4, threshold 100 Pa.
pub fn dissection_materials() -> Vec<Material> {
    vec![
        Material { fracture_threshold_pa: Some(1000.0), ..Material::SOFT_TISSUE },
        Material { young_modulus_pa: 100.0, fracture_threshold_pa: Some(100.0), ..Material::SOFT_TISSUE },
    ]
}

/// The paper's blunt-dissection scene: a 48 mm block on a fixed base, split from the top to a
/// third of its height by a fissure two cells wide filled with connective tissue (region 1).
/// Two spatula tips (2 mm thick, 16 mm wide) sit in the fissure and open apart at 5 mm/s
/// (2.5 mm/s each). `scale` 1 gives 15 x 15 x 21 nodes (4,725 nodes, 19,600 tetrahedra); node
/// counts per side scale with it.
pub fn blunt_dissection(scale: f64) -> Result<SceneSpec, SceneError> {
    use crate::contact::{Friction, Instrument, InstrumentMotion, InstrumentPose};
    let side = 0.048;
    let n = |k: usize| ((k as f64 - 1.0) * scale).round().max(4.0) as usize + 1;
    // Keep an even number of cells across x so that the mid-plane is a node plane.
    let nx = {
        let c = n(15) - 1;
        (c + c % 2) + 1
    };
    let nodes = [nx, n(15), n(21)];
    let mut mesh = box_grid(nodes, [side; 3]);
    let hx = side / (nodes[0] - 1) as f64;
    let fissure_bottom = side / 3.0;
    for t in 0..mesh.num_tets() {
        let c = centroid(&mesh, t);
        if (c[0] - side / 2.0).abs() < hx && c[2] > fissure_bottom {
            mesh.region[t] = 1;
        }
    }
    let model = Model::new(mesh, dissection_materials())?;
    let base = model.mesh.nodes_on_plane(2, 0.0, 1e-9);
    let thickness = (0.6 * hx).min(0.002);
    let offset = 0.5 * hx; // blade centres between the mid-plane and the fissure walls
    let blade = |name: &str, sign: f64| Instrument {
        name: name.into(),
        length_m: 0.030,
        width_m: 0.016,
        thickness_m: thickness,
        motion: InstrumentMotion::Velocity {
            start: InstrumentPose::aligned(
                [side / 2.0 + sign * offset, side / 2.0, side - 0.020 + 0.015],
                [0.0, 0.0, 1.0],
                [1.0, 0.0, 0.0],
            ),
            velocity_m_per_s: [sign * 0.0025, 0.0, 0.0],
            angular_velocity_rad_per_s: [0.0; 3],
        },
        friction: Friction::default(),
    };
    Ok(SceneSpec {
        name: "blunt-dissection".into(),
        model,
        groups: vec![ConstraintGroup::new("base", base, Motion::Fixed)],
        instruments: vec![blade("spatula-left", -1.0), blade("spatula-right", 1.0)],
        settings: StepSettings::default(),
        surface_nodes: None,
    })
}

/// A brain-hemisphere-like solid (a half-ellipsoid, 70 x 120 x 45 mm) with a deep fissure (a
/// slot two cells wide along y, down to 40% of the height), already dissected as in the
/// paper; bottom nodes fixed; two spatulas in the fissure retract its banks apart on a
/// keyframed path. No fracture. `scale` 1 gives about 8,600 nodes and 32,600 tetrahedra.
pub fn brain_retraction(scale: f64) -> Result<SceneSpec, SceneError> {
    use crate::contact::{Friction, Instrument, InstrumentMotion, InstrumentPose, Keyframe};
    let (a, b, c) = (0.035, 0.060, 0.045);
    let h = 0.00308 / scale;
    let cells = |len: f64| ((len / h).round() as usize).max(4);
    // An even number of cells across x keeps the mid-plane a node plane.
    let cx = {
        let k = cells(2.0 * a);
        k + k % 2
    };
    let counts = [cx, cells(2.0 * b), cells(c)];
    let size = [cx as f64 * h, counts[1] as f64 * h, counts[2] as f64 * h];
    let grid = box_grid([counts[0] + 1, counts[1] + 1, counts[2] + 1], size);
    let (ox, oy) = (size[0] / 2.0, size[1] / 2.0);
    let slot_bottom = 0.6 * c;
    let keep: Vec<bool> = (0..grid.num_tets())
        .map(|t| {
            let p = centroid(&grid, t);
            let (x, y, z) = ((p[0] - ox) / a, (p[1] - oy) / b, p[2] / c);
            let inside = x * x + y * y + z * z <= 1.0;
            let in_slot = (p[0] - ox).abs() < h && p[2] > slot_bottom;
            inside && !in_slot
        })
        .collect();
    let mesh = compact(&grid, &keep);
    let model = Model::new(mesh, vec![Material::SOFT_TISSUE])?;
    let base = model.mesh.nodes_on_plane(2, 0.0, 1e-9);
    let thickness = 0.6 * h;
    let blade = |name: &str, sign: f64| {
        let at = |dx: f64| {
            InstrumentPose::aligned(
                [ox + sign * (0.5 * h + dx), oy, c - 0.012 + 0.015],
                [0.0, 0.0, 1.0],
                [1.0, 0.0, 0.0],
            )
        };
        Instrument {
            name: name.into(),
            length_m: 0.030,
            width_m: 0.020,
            thickness_m: thickness,
            motion: InstrumentMotion::Keyframes(vec![
                Keyframe { time_s: 0.0, pose: at(0.0) },
                Keyframe { time_s: 2.0, pose: at(0.004) },
                Keyframe { time_s: 4.0, pose: at(0.008) },
                Keyframe { time_s: 6.0, pose: at(0.008) },
            ]),
            friction: Friction::default(),
        }
    };
    Ok(SceneSpec {
        name: "brain-retraction".into(),
        model,
        groups: vec![ConstraintGroup::new("base", base, Motion::Fixed)],
        instruments: vec![blade("spatula-left", -1.0), blade("spatula-right", 1.0)],
        settings: StepSettings::default(),
        surface_nodes: None,
    })
}

fn centroid(mesh: &crate::mesh::TetMesh, t: usize) -> [f64; 3] {
    let mut c = [0.0; 3];
    for &n in &mesh.tets[t] {
        for k in 0..3 {
            c[k] += 0.25 * mesh.rest[n as usize][k];
        }
    }
    c
}
