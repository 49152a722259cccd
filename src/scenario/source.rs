//! The scenario source as written in the file (what the editor edits and saves): its TOML
//! types, parsing with the schema check, and writing back.

use serde::{Deserialize, Serialize};

use super::{ScenarioError, Selector};
use crate::contact::Friction;
use crate::step::StepSettings;

/// Length unit of a source file.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(rename_all = "lowercase")]
pub enum LengthUnit {
    /// Millimetres.
    Mm,
    /// Metres.
    M,
}

impl LengthUnit {
    /// Metres per unit.
    pub fn scale(self) -> f64 {
        match self {
            LengthUnit::Mm => 1e-3,
            LengthUnit::M => 1.0,
        }
    }
}

/// A scenario source as written in the file: what the editor edits and saves. Lengths are in
/// [`ScenarioSource::units`].
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSource {
    /// Schema version (this build reads 1).
    pub schema: u32,
    /// Scene name.
    pub name: String,
    /// Length unit of every length in the file.
    pub units: LengthUnit,
    /// Where the tetrahedra come from.
    pub mesh: MeshSource,
    /// Materials, by name; the first is the default region's.
    pub materials: Vec<MaterialSource>,
    /// Region rules, applied in order (later rules win).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub regions: Vec<RegionRule>,
    /// Tetrahedra removed before anything else.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub carve: Vec<Selector>,
    /// Node groups with a prescribed motion (fixed base...).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub groups: Vec<GroupSource>,
    /// Instruments (none: the scene has no contact stage).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub instruments: Vec<InstrumentSource>,
    /// Time step and solver: the step settings themselves, SI names (`dt_s`, `rel_tol`, ...);
    /// `dt_ms` (milliseconds) is read too, for sources written before schema 1 had `dt_s`.
    #[serde(default)]
    pub solver: StepSettings,
}

/// A region of a surface mesh meshed on a finer lattice ([`MeshSource::Surface`]'s `refine`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Refine {
    /// Where, by position: any selector but `list` (there are no tetrahedra to list yet) and
    /// `inside-surface`.
    pub select: Selector,
    /// How many times finer the cells are there: 2, 4, 8 or 16.
    pub factor: u32,
}

impl Refine {
    /// Why this refinement cannot be meshed, if it cannot.
    pub fn check(&self) -> Result<(), String> {
        if !(2..=16).contains(&self.factor) || !self.factor.is_power_of_two() {
            return Err(format!(
                "factor = {}: expected 2, 4, 8 or 16 (how many times finer the cells are)",
                self.factor
            ));
        }
        if !self.select.by_position() {
            return Err("select: expected a selector by position (box, sphere, ellipsoid, half-space, plane, band, not, any, all); `list` and `inside-surface` cannot pick a region before there is a mesh".into());
        }
        self.select.check()
    }
}

/// Where a scenario's tetrahedra come from.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum MeshSource {
    /// A box of `nodes` lattice nodes per axis, 5 tetrahedra per hexahedron, corner at 0.
    Box {
        /// Nodes per axis (each >= 2).
        nodes: [usize; 3],
        /// Edge lengths.
        size: [f64; 3],
    },
    /// A closed surface meshed by the preprocess mesher.
    Surface {
        /// The surface file, relative to the scenario file.
        path: String,
        /// About this many nodes...
        #[serde(default, skip_serializing_if = "Option::is_none")]
        target_nodes: Option<usize>,
        /// ...or this lattice spacing.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        spacing: Option<f64>,
        /// A finer lattice in a region (the fissure band, the instrument's path):
        /// `refine = { select = { band = { ... } }, factor = 4 }`. The resolution above is that
        /// of the coarse lattice elsewhere.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        refine: Option<Refine>,
        /// The tetrahedron count the index lists below were painted on; compiling checks it, so
        /// a changed mesher or surface cannot silently shift painted tags.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        expect_tets: Option<usize>,
    },
    /// A tetrahedral mesh file (TetGen `.node`/`.ele`, Gmsh `.msh`, VTU), read by the preprocess
    /// reader and checked: unused nodes dropped, inverted tetrahedra flipped, repeated ones
    /// dropped (each with a warning in the report), degenerate ones refused.
    Volume {
        /// The mesh file, relative to the scenario file.
        path: String,
        /// The file's region ids (Gmsh physical groups, the TetGen attribute, a VTU cell array)
        /// mapped to material names: `regions = { 1 = "brain", 2 = "arachnoid" }`. Empty: every
        /// tetrahedron starts in the first material. The `[[regions]]` rules apply after it.
        #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
        regions: std::collections::BTreeMap<String, String>,
        /// The tetrahedron count the index lists were painted on (as for `surface`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        expect_tets: Option<usize>,
    },
    /// A label volume (NIfTI `.nii`/`.nii.gz`, FreeSurfer `.mgh`/`.mgz`: `aseg.mgz`, a SynthSeg
    /// or Slicer segmentation) meshed by the preprocess mesher: the voxels whose label is in
    /// `include` (default: every label but 0) are the tissue; the lattice is cut by the
    /// interfaces between labels (`interfaces = "cut"`, the default) or each tetrahedron takes
    /// the label at its centroid (`"centroid"`), each label mapped to a material by `regions`.
    /// Its affine is in millimetres, so the source's `units` must be `"mm"`.
    Labels {
        /// The label volume, relative to the scenario file.
        path: String,
        /// About this many nodes...
        #[serde(default, skip_serializing_if = "Option::is_none")]
        target_nodes: Option<usize>,
        /// ...or this lattice spacing (mm).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        spacing: Option<f64>,
        /// The labels that make the tissue (empty: every label but 0).
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        include: Vec<i64>,
        /// A finer lattice in a region, as for `surface`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        refine: Option<Refine>,
        /// How the regions follow the label interfaces (default `"cut"`; `"centroid"` for a
        /// source without the key whose lists are pinned by `expect_tets`, saved before cutting
        /// existed: [`super::LabelInterfaces::resolve`]).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        interfaces: Option<super::LabelInterfaces>,
        /// Labels mapped to material names, as for `volume`: `regions = { 2 = "white", 3 = "grey" }`.
        #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
        regions: std::collections::BTreeMap<String, String>,
        /// The tetrahedron count the index lists were painted on.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        expect_tets: Option<usize>,
    },
}

/// A material as written in the file.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MaterialSource {
    /// Name regions refer to.
    pub name: String,
    /// Young's modulus, Pa.
    pub young_modulus_pa: f64,
    /// Poisson's ratio.
    pub poisson_ratio: f64,
    /// Density, kg/m^3.
    pub density_kg_per_m3: f64,
    /// Maximum principal stress before an element breaks, Pa (none: never breaks by stress;
    /// singularity avoidance spares it unless both sides of a pinch hold such elements, and
    /// counts those removals as `avoidance_protected`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fracture_threshold_pa: Option<f64>,
    /// Display colour in the editor (sRGB); compiling ignores it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour: Option<[u8; 3]>,
}

/// Tetrahedra the selector picks (by centroid) get the material.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RegionRule {
    /// Material name.
    pub material: String,
    /// Which tetrahedra.
    pub select: Selector,
}

/// A node group with a prescribed motion.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GroupSource {
    /// Name (shown in reports).
    pub name: String,
    /// Which nodes.
    pub select: Selector,
    /// Constrained axes (default all three).
    #[serde(default = "all_axes")]
    pub axes: [bool; 3],
    /// Prescribed velocity (file unit per second); none: fixed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_per_s: Option<[f64; 3]>,
}

fn all_axes() -> [bool; 3] {
    [true; 3]
}

/// An instrument pose in the file: position and two orthogonal axes of the blade.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PoseSource {
    /// Blade centre.
    pub position: [f64; 3],
    /// Along the blade's length.
    pub length_axis: [f64; 3],
    /// Along its thickness (the blade's normal).
    pub thickness_axis: [f64; 3],
}

/// An instrument's motion.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum MotionSource {
    /// Constant velocity from a start pose.
    Velocity {
        /// Pose at t = 0.
        start: PoseSource,
        /// File unit per second.
        velocity_per_s: [f64; 3],
    },
    /// Poses at times, interpolated.
    Keyframes(Vec<KeyframeSource>),
    /// Rotation about an axis through a pivot.
    Pivot {
        /// Pose at t = 0.
        start: PoseSource,
        /// Pivot point.
        pivot: [f64; 3],
        /// Rotation axis.
        axis: [f64; 3],
        /// Rate, rad/s.
        rate_rad_per_s: f64,
    },
}

/// One keyframe.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct KeyframeSource {
    /// Time, s.
    pub time_s: f64,
    /// Pose then.
    pub pose: PoseSource,
}

/// A spatula: a rounded blade.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct InstrumentSource {
    /// Name.
    pub name: String,
    /// Blade length.
    pub length: f64,
    /// Blade width.
    pub width: f64,
    /// Blade thickness.
    pub thickness: f64,
    /// Motion.
    pub motion: MotionSource,
    /// Tangential contact: `"frictionless"` (the default), `"sticking"` (the paper's model) or
    /// `{ coulomb = mu }`.
    #[serde(default)]
    pub friction: Friction,
}

impl ScenarioSource {
    /// Parses source text (`path` names it in errors) and checks the schema version.
    pub fn parse(text: &str, path: &str) -> Result<Self, ScenarioError> {
        let parse_error = |e: toml::de::Error| ScenarioError::Parse { path: path.into(), message: e.to_string() };
        let src: Self = match legacy_dt_ms(text, path)? {
            // Deserialising from the rewritten table loses line numbers, only in this case.
            Some(table) => toml::Value::Table(table).try_into().map_err(parse_error)?,
            None => toml::from_str(text).map_err(parse_error)?,
        };
        if src.schema != 1 {
            return Err(ScenarioError::Invalid {
                path: path.into(),
                field: "schema".into(),
                what: format!("{} is not supported (this build reads schema 1)", src.schema),
            });
        }
        Ok(src)
    }

    /// The source as TOML text (what `parse` reads back to an equal value).
    pub fn to_toml(&self) -> String {
        // Serialising plain data with string keys cannot fail.
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# could not serialise: {e}\n"))
    }

    /// Paths of the surfaces `inside-surface` selectors name (regions, carve and groups).
    pub fn selector_surfaces(&self) -> Vec<String> {
        fn walk(s: &Selector, out: &mut Vec<String>) {
            match s {
                Selector::InsideSurface { path } if !out.contains(path) => out.push(path.clone()),
                Selector::Not(inner) => walk(inner, out),
                Selector::Any(v) => v.iter().for_each(|s| walk(s, out)),
                _ => {}
            }
        }
        let mut out = Vec::new();
        self.regions.iter().for_each(|r| walk(&r.select, &mut out));
        self.carve.iter().for_each(|s| walk(s, &mut out));
        self.groups.iter().for_each(|g| walk(&g.select, &mut out));
        out
    }
}

/// A source whose `[solver]` gives the time step as `dt_ms`: the table with it rewritten to
/// `dt_s` (seconds); `None` for any other source (or text that does not parse: the caller
/// reports that with line numbers).
fn legacy_dt_ms(text: &str, path: &str) -> Result<Option<toml::Table>, ScenarioError> {
    let Ok(mut table) = text.parse::<toml::Table>() else { return Ok(None) };
    let Some(solver) = table.get_mut("solver").and_then(toml::Value::as_table_mut) else { return Ok(None) };
    let Some(ms) = solver.remove("dt_ms") else { return Ok(None) };
    let invalid = |what: String| ScenarioError::Invalid { path: path.into(), field: "solver.dt_ms".into(), what };
    if solver.contains_key("dt_s") {
        return Err(invalid("give the time step once, as dt_s (seconds) or dt_ms".into()));
    }
    let ms = ms.as_float().or_else(|| ms.as_integer().map(|i| i as f64));
    let ms = ms.ok_or_else(|| invalid("expected a number of milliseconds".into()))?;
    solver.insert("dt_s".into(), toml::Value::Float(ms * 1e-3));
    Ok(Some(table))
}
