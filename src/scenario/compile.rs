//! Compiling a source: its mesh (generated, or from the surface mesher), the tags (regions,
//! carving, groups) its selectors give, and the scene with the model's precompute.

use super::{
    InstrumentSource, MeshSource, MotionSource, PoseSource, ScenarioError, ScenarioSource, SurfaceTests, Tools,
    surface_request,
};
use crate::constraints::{ConstraintGroup, Motion};
use crate::contact::{Friction, Instrument, InstrumentMotion, InstrumentPose, Keyframe};
use crate::material::Material;
use crate::mesh::generate::box_grid;
use crate::model::Model;
use crate::scene::SceneSpec;

/// The untagged tetrahedra of the source's `[mesh]` (SI units), with the mesher's or the volume
/// reader's report. A volume mesh's regions map (`mesh.regions`) sets the tetrahedra's starting
/// regions; every other mesh starts in the first material.
pub fn build_grid(
    src: &ScenarioSource,
    path: &str,
    base: &std::path::Path,
    tools: &Tools,
) -> Result<(crate::mesh::TetMesh, Option<String>), ScenarioError> {
    build_grid_measured(src, path, base, tools).map(|(grid, report, _)| (grid, report))
}

/// [`build_grid`], with each grid node's distance between the boundary and the surface a
/// surface mesh was meshed from (metres, NaN off the boundary; empty for other meshes, or when
/// the mesher did not measure it: [`super::MeshedSurface::boundary_distance`]).
pub fn build_grid_measured(
    src: &ScenarioSource,
    path: &str,
    base: &std::path::Path,
    tools: &Tools,
) -> Result<(crate::mesh::TetMesh, Option<String>, Vec<f32>), ScenarioError> {
    let invalid = |field: &str, what: String| ScenarioError::Invalid { path: path.into(), field: field.into(), what };
    let u = src.units.scale();
    match &src.mesh {
        MeshSource::Box { nodes, size } => {
            if nodes.iter().any(|&n| n < 2) || size.iter().any(|&s| !(s > 0.0 && s.is_finite())) {
                return Err(invalid("mesh", format!("nodes {nodes:?} (each >= 2) and size {size:?} (each > 0)")));
            }
            let count = nodes.iter().try_fold(1u64, |c, &n| c.checked_mul(n as u64));
            if count.is_none_or(|c| c > super::MAX_BOX_NODES) {
                return Err(invalid(
                    "mesh.nodes",
                    format!(
                        "{nodes:?} is {} nodes: at most {}",
                        count.map_or("more than 2^64".into(), |c| c.to_string()),
                        super::MAX_BOX_NODES
                    ),
                ));
            }
            Ok((box_grid(*nodes, size.map(|s| s * u)), None, Vec::new()))
        }
        MeshSource::Volume { path: file, regions, expect_tets } => {
            let Some(loader) = tools.volume else {
                return Err(invalid(
                    "mesh",
                    "a volume mesh needs the preprocess reader (use the fissure command line)".into(),
                ));
            };
            let v = loader(&base.join(file)).map_err(|source| ScenarioError::Tool {
                path: path.into(),
                field: "mesh.path".into(),
                source,
            })?;
            loaded_grid(src, file, regions, *expect_tets, v)
                .map(|(grid, report)| (grid, report, Vec::new()))
                .map_err(|(field, what)| invalid(&field, what))
        }
        MeshSource::Labels { path: file, target_nodes, spacing, include, refine, interfaces, regions, expect_tets } => {
            let Some(mesher) = tools.labels else {
                return Err(invalid(
                    "mesh",
                    "a label volume needs the preprocess mesher (use the fissure command line)".into(),
                ));
            };
            let resolution = super::MeshResolution::from_keys(*target_nodes, *spacing)
                .ok_or_else(|| invalid("mesh", "give exactly one of target_nodes and spacing".into()))?;
            if let Some(Err(what)) = refine.as_ref().map(super::Refine::check) {
                return Err(invalid("mesh.refine", what));
            }
            let req = super::LabelRequest {
                path: base.join(file),
                resolution,
                include: include.clone(),
                refine: refine.clone(),
                interfaces: super::LabelInterfaces::resolve(*interfaces, *expect_tets),
            };
            let v = mesher(&req).map_err(|source| ScenarioError::Tool {
                path: path.into(),
                field: "mesh.path".into(),
                source,
            })?;
            loaded_grid(src, file, regions, *expect_tets, v)
                .map(|(grid, report)| (grid, report, Vec::new()))
                .map_err(|(field, what)| invalid(&field, what))
        }
        MeshSource::Surface { path: file, target_nodes, spacing, refine, expect_tets } => {
            let Some(mesher) = tools.mesher else {
                return Err(invalid(
                    "mesh",
                    "a surface mesh needs the preprocess mesher (use the fissure command line)".into(),
                ));
            };
            let req = surface_request(file, *target_nodes, *spacing, refine.as_ref(), path, base)?;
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
            let distance = if m.boundary_distance.len() == t.num_nodes() {
                m.boundary_distance.iter().map(|&d| (f64::from(d) * u) as f32).collect()
            } else {
                Vec::new()
            };
            Ok((t, Some(m.report), distance))
        }
    }
}

/// The grid of a loaded volume or label mesh (file unit scaled to metres), its regions from
/// `map`, after the unit and `expect_tets` checks. Errors: (field, what).
fn loaded_grid(
    src: &ScenarioSource,
    file: &str,
    map: &std::collections::BTreeMap<String, String>,
    expect_tets: Option<usize>,
    v: super::LoadedVolume,
) -> Result<(crate::mesh::TetMesh, Option<String>), (String, String)> {
    let u = src.units.scale();
    if let Some(m) = v.metres_per_unit.filter(|m| (m / u - 1.0).abs() > 1e-9) {
        return Err((
            "units".into(),
            format!(
                "{file} records its lengths in units of {m} m, the source's `units` are {u} m: set `units` to match the file (or write the mesh in the source's unit)"
            ),
        ));
    }
    if let Some(n) = expect_tets.filter(|&n| n != v.tets.len()) {
        return Err((
            "mesh.expect_tets".into(),
            format!("the tags were painted on {n} tetrahedra but {file} has {}: re-paint in the editor", v.tets.len()),
        ));
    }
    let region = volume_regions(src, file, map, v.regions.as_deref(), v.tets.len())?;
    let mut t = crate::mesh::TetMesh::new(v.nodes.iter().map(|p| p.map(|x| x * u)).collect(), v.tets);
    t.region = region;
    t.fix_orientation();
    Ok((t, Some(v.report)))
}

/// The starting material of each tetrahedron of a volume mesh: `map` (file region id, as text,
/// to material name) applied to the file's `ids`; all the first material when `map` is empty.
/// Errors: (field, what), naming the ids with no material and how many tetrahedra they hold.
fn volume_regions(
    src: &ScenarioSource,
    file: &str,
    map: &std::collections::BTreeMap<String, String>,
    ids: Option<&[i64]>,
    tets: usize,
) -> Result<Vec<u16>, (String, String)> {
    if map.is_empty() {
        return Ok(vec![0; tets]);
    }
    let Some(ids) = ids else {
        return Err((
            "mesh.regions".into(),
            format!(
                "{file} gives no region ids (physical groups, a TetGen attribute or a region cell array): remove `regions` or add them to the file"
            ),
        ));
    };
    let mut by_id = std::collections::HashMap::new();
    for (key, material) in map {
        let field = format!("mesh.regions.{key}");
        let id: i64 =
            key.trim().parse().map_err(|_| (field.clone(), format!("{key:?} is not a region id (a whole number)")))?;
        let m = src
            .materials
            .iter()
            .position(|m| &m.name == material)
            .ok_or_else(|| (field, format!("'{material}' is not among the materials")))?;
        by_id.insert(id, m as u16);
    }
    if ids.len() != tets {
        return Err(("mesh.path".into(), format!("{file}: {} region ids for {tets} tetrahedra", ids.len())));
    }
    let mut region = Vec::with_capacity(ids.len());
    let mut missing: std::collections::BTreeMap<i64, usize> = std::collections::BTreeMap::new();
    for id in ids {
        match by_id.get(id) {
            Some(&m) => region.push(m),
            None => {
                *missing.entry(*id).or_default() += 1;
                region.push(0);
            }
        }
    }
    if !missing.is_empty() {
        let list: Vec<String> = missing.iter().map(|(id, n)| format!("{id} ({n} tetrahedra)")).collect();
        return Err((
            "mesh.regions".into(),
            format!("{file} has region ids with no material: {}; map each to a material", list.join(", ")),
        ));
    }
    Ok(region)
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
    // Regions and label maps name materials: a name given twice would silently pick the first.
    let mut seen = std::collections::HashMap::new();
    for (i, m) in src.materials.iter().enumerate() {
        if let Some(first) = seen.insert(m.name.as_str(), i) {
            return Err(invalid(
                &format!("materials[{i}].name"),
                format!("'{}' is also the name of materials[{first}]; give each material a name of its own", m.name),
            ));
        }
    }
    if src.materials.len() > usize::from(u16::MAX) + 1 {
        return Err(invalid(
            "materials",
            format!("{} materials: a region id holds at most {}", src.materials.len(), usize::from(u16::MAX) + 1),
        ));
    }
    let rules = src.regions.len() + src.carve.len() + src.groups.len();
    if rules > super::MAX_RULES {
        return Err(invalid(
            "regions",
            format!(
                "{rules} region, carve and group rules: at most {} (each costs a pass over the mesh)",
                super::MAX_RULES
            ),
        ));
    }
    let selectors = src
        .regions
        .iter()
        .enumerate()
        .map(|(i, r)| (format!("regions[{i}].select"), &r.select))
        .chain(src.carve.iter().enumerate().map(|(i, s)| (format!("carve[{i}]"), s)))
        .chain(src.groups.iter().enumerate().map(|(i, g)| (format!("groups[{i}] '{}'.select", g.name), &g.select)));
    for (field, sel) in selectors {
        sel.check().map_err(|what| invalid(&field, what))?;
    }
    if grid.tets.is_empty() {
        return Err(invalid("mesh", "the mesh has no tetrahedra".into()));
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
    let mut region = grid.region.clone();
    for (i, rule) in src.regions.iter().enumerate() {
        let m = material_index(&rule.material).ok_or_else(|| {
            invalid(&format!("regions[{i}].material"), format!("'{}' is not among the materials", rule.material))
        })?;
        if let Some(bad) = rule.select.list_index_out_of_range(grid.num_tets()) {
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
    for (i, s) in src.carve.iter().enumerate() {
        if let Some(bad) = s.list_index_out_of_range(grid.num_tets()) {
            return Err(invalid(
                &format!("carve[{i}]"),
                format!("tetrahedron {bad} is out of range (the mesh has {})", grid.num_tets()),
            ));
        }
    }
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
        if let Some(bad) = g.select.list_index_out_of_range(mesh.num_nodes()) {
            return Err(invalid(
                &format!("groups[{i}] '{}'.select", g.name),
                format!("node {bad} is out of range (the compiled mesh has {} nodes)", mesh.num_nodes()),
            ));
        }
        let nodes: Vec<u32> = g
            .select
            .mask(&node_positions, surfaces)
            .into_iter()
            .enumerate()
            .filter_map(|(n, hit)| hit.then_some(n as u32))
            .collect();
        if nodes.is_empty() {
            let why = g.select.why_empty(&node_positions).map_or(String::new(), |w| format!(": {w}"));
            return Err(invalid(&format!("groups[{i}] '{}'", g.name), format!("selects no node{why}")));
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
    for (i, s) in src.instruments.iter().enumerate() {
        let poses: Vec<(String, &PoseSource)> = match &s.motion {
            MotionSource::Velocity { start, .. } | MotionSource::Pivot { start, .. } => {
                vec![(format!("instruments[{i}] '{}'.motion.start", s.name), start)]
            }
            MotionSource::Keyframes(k) => k
                .iter()
                .enumerate()
                .map(|(j, k)| (format!("instruments[{i}] '{}'.motion.keyframes[{j}].pose", s.name), &k.pose))
                .collect(),
        };
        for (field, p) in poses {
            check_axes(&p.length_axis, &p.thickness_axis).map_err(|what| invalid(&field, what))?;
        }
    }
    let instruments = src.instruments.iter().map(|s| instrument(src, s)).collect();
    let settings = src.solver;
    settings.validate().map_err(|e| invalid(&format!("solver.{}", e.field), e.to_string()))?;
    let spec =
        SceneSpec { name: src.name.clone(), model, groups: tagged.groups, instruments, settings, surface_nodes: None };
    // The package reader's check: a source that compiles gives a package that loads.
    spec.check().map_err(|e| {
        // The check sees SI values: say so where the source's lengths were scaled.
        let scaled = e.field.contains("_m") && src.units.scale() != 1.0;
        invalid(&e.field, if scaled { format!("{} (in metres: the source's lengths scaled)", e.what) } else { e.what })
    })?;
    Ok(spec)
}

/// How far from perpendicular a blade's two axes may be (the cosine of their angle): the pose is
/// the rotation that takes x to the length axis and z to the thickness axis, which exists only for
/// perpendicular axes.
pub const AXES_COS_TOL: f64 = 1e-6;

/// A pose's `length_axis` and `thickness_axis`: finite, not zero, perpendicular.
fn check_axes(length: &[f64; 3], thickness: &[f64; 3]) -> Result<(), String> {
    let norm = |v: &[f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    for (name, v) in [("length_axis", length), ("thickness_axis", thickness)] {
        if !v.iter().all(|x| x.is_finite()) || norm(v) == 0.0 {
            return Err(format!("{name} = {v:?}: expected a finite, non-zero direction"));
        }
    }
    let cos = (length[0] * thickness[0] + length[1] * thickness[1] + length[2] * thickness[2])
        / (norm(length) * norm(thickness));
    if cos.abs() > AXES_COS_TOL {
        return Err(format!(
            "length_axis {length:?} and thickness_axis {thickness:?} are {:.4} degrees apart: expected perpendicular axes (within cos {AXES_COS_TOL:e})",
            cos.clamp(-1.0, 1.0).acos().to_degrees()
        ));
    }
    Ok(())
}
