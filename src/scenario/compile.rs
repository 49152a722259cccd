//! Compiling a source: its mesh (generated, or from the surface mesher), the tags (regions,
//! carving, groups) its selectors give, and the scene with the model's precompute.

use super::{
    InstrumentSource, MeshSource, MotionSource, PoseSource, ScenarioError, ScenarioSource, Selector, SurfaceMesher,
    SurfaceTests, surface_request,
};
use crate::constraints::{ConstraintGroup, Motion};
use crate::contact::{Friction, Instrument, InstrumentMotion, InstrumentPose, Keyframe};
use crate::material::Material;
use crate::mesh::generate::box_grid;
use crate::model::Model;
use crate::scene::SceneSpec;

/// The untagged tetrahedra of the source's `[mesh]` (SI units), with the mesher's report.
pub fn build_grid(
    src: &ScenarioSource,
    path: &str,
    base: &std::path::Path,
    mesher: Option<SurfaceMesher>,
) -> Result<(crate::mesh::TetMesh, Option<String>), ScenarioError> {
    let invalid = |field: &str, what: String| ScenarioError::Invalid { path: path.into(), field: field.into(), what };
    let u = src.units.scale();
    match &src.mesh {
        MeshSource::Box { nodes, size } => {
            if nodes.iter().any(|&n| n < 2) || size.iter().any(|&s| !(s > 0.0 && s.is_finite())) {
                return Err(invalid("mesh", format!("nodes {nodes:?} (each >= 2) and size {size:?} (each > 0)")));
            }
            Ok((box_grid(*nodes, size.map(|s| s * u)), None))
        }
        MeshSource::Surface { path: file, target_nodes, spacing, expect_tets } => {
            let Some(mesher) = mesher else {
                return Err(invalid(
                    "mesh",
                    "a surface mesh needs the preprocess mesher (use the fissure command line)".into(),
                ));
            };
            let req = surface_request(file, *target_nodes, *spacing, path, base)?;
            let m = mesher(&req).map_err(|source| ScenarioError::Tool {
                path: path.into(),
                field: "mesh.path".into(),
                source,
            })?;
            if let Some(n) = expect_tets.filter(|&n| n != m.tets.len()) {
                return Err(invalid(
                    "mesh.expect_tets",
                    format!(
                        "the tags were painted on {n} tetrahedra but meshing gave {}: re-mesh and re-paint in the editor",
                        m.tets.len()
                    ),
                ));
            }
            let mut t = crate::mesh::TetMesh::new(m.nodes.iter().map(|p| p.map(|x| x * u)).collect(), m.tets);
            t.fix_orientation();
            Ok((t, Some(m.report)))
        }
    }
}

/// A source's mesh after regions and carving, with its node groups: everything the editor
/// shows, without the model's precompute.
#[derive(Clone, Debug)]
pub struct Tagged {
    /// Compacted mesh, SI units, region per tetrahedron (index into the source's materials).
    pub mesh: crate::mesh::TetMesh,
    /// Node groups on the compacted mesh.
    pub groups: Vec<ConstraintGroup>,
    /// For each tetrahedron of the compacted mesh, its index in the grid (what region lists and
    /// the editor's brush refer to).
    pub grid_tet: Vec<u32>,
}

/// Applies the source's regions, carving and groups to `grid` (from [`build_grid`]).
pub fn tag(
    src: &ScenarioSource,
    grid: &crate::mesh::TetMesh,
    path: &str,
    surfaces: &SurfaceTests,
) -> Result<Tagged, ScenarioError> {
    let invalid = |field: &str, what: String| ScenarioError::Invalid { path: path.into(), field: field.into(), what };
    if src.materials.is_empty() {
        return Err(invalid("materials", "at least one material is needed".into()));
    }
    let u = src.units.scale();
    let in_file = |p: [f64; 3]| p.map(|x| x / u);
    let centroids: Vec<[f64; 3]> = grid
        .tets
        .iter()
        .map(|nodes| {
            let mut c = [0.0; 3];
            for &n in nodes {
                for k in 0..3 {
                    c[k] += 0.25 * grid.rest[n as usize][k];
                }
            }
            in_file(c)
        })
        .collect();
    let material_index = |name: &str| src.materials.iter().position(|m| m.name == name);
    let mut region = vec![0u16; grid.num_tets()];
    for (i, rule) in src.regions.iter().enumerate() {
        let m = material_index(&rule.material).ok_or_else(|| {
            invalid(&format!("regions[{i}].material"), format!("'{}' is not among the materials", rule.material))
        })?;
        if let Selector::List(ids) = &rule.select
            && let Some(bad) = ids.iter().find(|&&t| t as usize >= grid.num_tets())
        {
            return Err(invalid(
                &format!("regions[{i}].select"),
                format!("tetrahedron {bad} is out of range (the mesh has {})", grid.num_tets()),
            ));
        }
        for (t, hit) in rule.select.mask(&centroids, surfaces).into_iter().enumerate() {
            if hit {
                region[t] = m as u16;
            }
        }
    }
    let mut keep = vec![true; grid.num_tets()];
    for s in &src.carve {
        keep.iter_mut().zip(s.mask(&centroids, surfaces)).for_each(|(k, hit)| *k &= !hit);
    }
    let mut tagged = grid.clone();
    tagged.region = region;
    let mesh = crate::mesh::compact(&tagged, &keep);
    if mesh.tets.is_empty() {
        return Err(invalid("carve", "removes every tetrahedron".into()));
    }
    let grid_tet = (0..grid.num_tets() as u32).filter(|&t| keep[t as usize]).collect();
    let mut groups = Vec::new();
    let node_positions: Vec<[f64; 3]> = mesh.rest.iter().map(|&p| in_file(p)).collect();
    for (i, g) in src.groups.iter().enumerate() {
        let nodes: Vec<u32> = g
            .select
            .mask(&node_positions, surfaces)
            .into_iter()
            .enumerate()
            .filter_map(|(n, hit)| hit.then_some(n as u32))
            .collect();
        if nodes.is_empty() {
            return Err(invalid(&format!("groups[{i}] '{}'", g.name), "selects no node".into()));
        }
        let motion = match g.velocity_per_s {
            Some(v) => Motion::Translate { velocity_m_per_s: v.map(|x| x * u) },
            None => Motion::Fixed,
        };
        groups.push(ConstraintGroup::new(g.name.clone(), nodes, motion).with_axes(g.axes));
    }
    Ok(Tagged { mesh, groups, grid_tet })
}

/// An instrument of the source in SI units.
pub fn instrument(src: &ScenarioSource, s: &InstrumentSource) -> Instrument {
    let u = src.units.scale();
    let pose = |p: &PoseSource| InstrumentPose::aligned(p.position.map(|x| x * u), p.length_axis, p.thickness_axis);
    Instrument {
        name: s.name.clone(),
        length_m: s.length * u,
        width_m: s.width * u,
        thickness_m: s.thickness * u,
        motion: match &s.motion {
            MotionSource::Velocity { start, velocity_per_s } => InstrumentMotion::Velocity {
                start: pose(start),
                velocity_m_per_s: velocity_per_s.map(|x| x * u),
                angular_velocity_rad_per_s: [0.0; 3],
            },
            MotionSource::Keyframes(k) => InstrumentMotion::Keyframes(
                k.iter().map(|k| Keyframe { time_s: k.time_s, pose: pose(&k.pose) }).collect(),
            ),
            MotionSource::Pivot { start, pivot, axis, rate_rad_per_s } => InstrumentMotion::Pivot {
                start: pose(start),
                pivot_m: pivot.map(|x| x * u),
                axis: *axis,
                rate_rad_per_s: *rate_rad_per_s,
            },
        },
        friction: s.friction,
    }
}

/// The scene: the model's precompute, instruments and solver settings on a tagged mesh.
pub fn finish(src: &ScenarioSource, tagged: Tagged, path: &str) -> Result<SceneSpec, ScenarioError> {
    let invalid = |field: &str, what: String| ScenarioError::Invalid { path: path.into(), field: field.into(), what };
    let materials: Vec<Material> = src
        .materials
        .iter()
        .map(|m| Material {
            young_modulus_pa: m.young_modulus_pa,
            poisson_ratio: m.poisson_ratio,
            density_kg_per_m3: m.density_kg_per_m3,
            fracture_threshold_pa: m.fracture_threshold_pa,
        })
        .collect();
    let model =
        Model::new(tagged.mesh, materials).map_err(|source| ScenarioError::Model { path: path.into(), source })?;
    for (i, s) in src.instruments.iter().enumerate() {
        if let Friction::Coulomb(mu) = s.friction
            && !(mu.is_finite() && mu >= 0.0)
        {
            let what = format!("instrument '{}': coulomb coefficient {mu} (expected a finite number >= 0)", s.name);
            return Err(invalid(&format!("instruments[{i}].friction"), what));
        }
    }
    let instruments = src.instruments.iter().map(|s| instrument(src, s)).collect();
    let settings = src.solver;
    settings.validate().map_err(|e| invalid(&format!("solver.{}", e.field), e.to_string()))?;
    Ok(SceneSpec { name: src.name.clone(), model, groups: tagged.groups, instruments, settings, surface_nodes: None })
}
