//! The scenario package a training app loads (`.fsp`): one file holding everything the runtime
//! needs, precomputed, and nothing a stage the scene lacks would need. The format is documented
//! in `docs/package-format.md`:
//!
//! ```text
//! 0   8  magic  "FISSPKG\0"
//! 8   4  u32 LE schema version
//! 12  4  u32 LE CRC-32 of the manifest's M bytes (schema 1: reserved, 0)
//! 16  8  u64 LE manifest length M
//! 24  M  manifest, UTF-8 JSON
//! ..     arrays, little-endian, each starting at a multiple of 8 (offsets in the manifest are
//!        from the start of the file), each with a CRC-32 in the manifest
//! ```
//!
//! Loading checks the magic, the version, the manifest's checksum and every array's, refuses a
//! field or an array this schema does not have, checks every index range and what the arrays
//! mean (the precomputed values against the rest positions and materials, the lists against the
//! elements: `Model::from_parts`), and the values of the scene ([`crate::scene::SceneSpec::check`],
//! the same check `compile` makes). Schema 3 adds the optional report summary
//! ([`ReportSummary`]), schema 4 the tissue's boundary triangles with their region ids (for a
//! training app to render; checked against the elements); schemas 1 (no manifest checksum) to 3
//! are still read.

use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::constraints::ConstraintGroup;
use crate::contact::Instrument;
use crate::material::Material;
use crate::mesh::TetMesh;
use crate::model::{ElementConstants, Model, ModelParts, StiffnessCoef};
use crate::report::ReportSummary;
use crate::scene::SceneSpec;
use crate::sparse::{BlockCsr, ReductionLists};
use crate::step::StepSettings;

/// The file's first 8 bytes.
pub const MAGIC: &[u8; 8] = b"FISSPKG\0";
/// The schema version this build writes (it reads every one from [`OLDEST_SCHEMA`]). Schema 2
/// added the manifest checksum, schema 3 the optional report summary, schema 4 the boundary
/// triangles (`boundary.triangles`, `boundary.region`), schema 5 the optional solver field
/// `amg_refresh_lag`.
pub const SCHEMA_VERSION: u32 = 5;
/// The first schema whose solver records may hold `amg_refresh_lag`.
pub const REFRESH_LAG_SCHEMA: u32 = 5;
/// The first schema whose packages hold the boundary triangles.
pub const BOUNDARY_SCHEMA: u32 = 4;
/// The oldest schema this build reads: schema 1 has no manifest checksum (its header's bytes
/// 12..16 are 0).
pub const OLDEST_SCHEMA: u32 = 1;

/// What is wrong with a package, naming the file and the part.
#[derive(Debug, Error)]
pub enum PackageError {
    /// The file could not be read or written.
    #[error("{path}: {what}: {source}")]
    Io {
        /// File.
        path: String,
        /// What was being done.
        what: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not a package, or cut short.
    #[error("{path}: {what}")]
    Format {
        /// File.
        path: String,
        /// What is wrong.
        what: String,
    },
    /// Written by a newer schema.
    #[error("{path}: schema version {found}, this build reads version {SCHEMA_VERSION} (update fissure)")]
    NewerSchema {
        /// File.
        path: String,
        /// Version found.
        found: u32,
    },
    /// The manifest's checksum does not match.
    #[error("{path}: the manifest is corrupt (CRC-32 {found:08x}, the header says {expected:08x})")]
    ManifestChecksum {
        /// File.
        path: String,
        /// Computed.
        found: u32,
        /// Recorded.
        expected: u32,
    },
    /// An array's checksum does not match.
    #[error("{path}: array '{array}' is corrupt (CRC-32 {found:08x}, manifest says {expected:08x})")]
    Checksum {
        /// File.
        path: String,
        /// Array.
        array: String,
        /// Computed.
        found: u32,
        /// Recorded.
        expected: u32,
    },
    /// An array has the wrong size or an index out of range.
    #[error("{path}: array '{array}': {what}")]
    Array {
        /// File.
        path: String,
        /// Array.
        array: String,
        /// What is wrong.
        what: String,
    },
    /// A value of the scene is invalid (the check `compile` makes too).
    #[error("{path}: {source}")]
    Scene {
        /// File.
        path: String,
        /// The check's error.
        source: crate::scene::SpecError,
    },
    /// The model inside is invalid.
    #[error("{path}: {source}")]
    Model {
        /// File.
        path: String,
        /// The model error.
        source: crate::model::ModelError,
    },
}

/// Element type of an array.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum DType {
    /// IEEE 754 binary64, little-endian.
    F64,
    /// Unsigned 32-bit, little-endian.
    U32,
}

/// One array's entry in the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ArrayEntry {
    /// Name.
    pub name: String,
    /// Element type.
    pub dtype: DType,
    /// Shape (row-major); the product is the element count.
    pub shape: Vec<u64>,
    /// Byte offset from the start of the file (a multiple of 8).
    pub offset: u64,
    /// Byte length.
    pub bytes: u64,
    /// CRC-32 (IEEE) of the bytes.
    pub crc32: u32,
}

/// Which stages the scene has (and so which data the package holds).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Stages {
    /// Implicit dynamics (always).
    pub dynamics: bool,
    /// Instruments and contact: the package holds the surface nodes.
    pub contact: bool,
    /// Fracture: some region has a threshold.
    pub fracture: bool,
}

/// A constraint group as stored: its nodes are the array `group.<index>.nodes`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GroupManifest {
    /// The group with its node list emptied.
    pub group: ConstraintGroup,
    /// Array holding its nodes.
    pub nodes_array: String,
}

/// The JSON manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Schema version.
    pub schema: u32,
    /// Scene name.
    pub name: String,
    /// Units of every stored value.
    pub units: String,
    /// What wrote it.
    pub created_by: String,
    /// Stages present.
    pub stages: Stages,
    /// Counts.
    pub num_nodes: u64,
    /// Counts.
    pub num_tets: u64,
    /// Materials by region id.
    pub materials: Vec<Material>,
    /// Boundary-condition groups.
    pub groups: Vec<GroupManifest>,
    /// Instruments (empty without contact).
    pub instruments: Vec<Instrument>,
    /// Solver settings.
    /// The step settings ([`StepSettings`], serialised flat with SI names).
    pub solver: StepSettings,
    /// `Model::stiffness_scale`.
    pub stiffness_scale: f64,
    /// `Model::size_m`.
    pub size_m: f64,
    /// The arrays.
    pub arrays: Vec<ArrayEntry>,
    /// What `fissure report` measured of the scene at these solver settings (schema 3; absent
    /// when no report was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub report: Option<ReportSummary>,
}

enum Data<'a> {
    F64(&'a [f64]),
    U32(&'a [u32]),
}

/// Serialises a scene into package bytes.
pub fn to_bytes(spec: &SceneSpec) -> Vec<u8> {
    to_bytes_with_report(spec, None)
}

/// The manifest's JSON Schema (draft 2020-12), generated from [`Manifest`] and the types in it,
/// pretty-printed: what `docs/package-manifest.schema.json` holds. Records that refuse unknown
/// fields say so (`additionalProperties: false`), as the reader does.
pub fn manifest_schema() -> String {
    let mut schema = serde_json::to_value(schemars::schema_for!(Manifest)).expect("a schema serialises");
    if let Some(o) = schema.as_object_mut() {
        o.insert(
            "description".into(),
            serde_json::Value::String(format!(
                "The manifest of a Fissure scenario package (.fsp), schema {SCHEMA_VERSION}: docs/package-format.md"
            )),
        );
    }
    let mut text = serde_json::to_string_pretty(&schema).expect("a schema serialises");
    text.push('\n');
    text
}

/// Serialises a scene and a report's summary into package bytes.
pub fn to_bytes_with_report(spec: &SceneSpec, report: Option<&ReportSummary>) -> Vec<u8> {
    let m = &spec.model;
    let el = &m.elements;
    let stages = Stages { dynamics: true, contact: !spec.instruments.is_empty(), fracture: spec.has_fracture() };
    let flat3: Vec<f64> = m.mesh.rest.iter().flatten().copied().collect();
    let tets: Vec<u32> = m.mesh.tets.iter().flatten().copied().collect();
    let region: Vec<u32> = m.mesh.region.iter().map(|&r| u32::from(r)).collect();
    let grads: Vec<f64> = el.grads.iter().flat_map(|g| g.iter().flatten().copied()).collect();
    let coef: Vec<f64> = el.coef.iter().flat_map(|c| [c.vl, c.vm].into_iter().chain(c.gg)).collect();
    let dst: Vec<u32> = m.lists.upper_dst.iter().flatten().copied().collect();
    let group_nodes: Vec<Vec<u32>> = spec.groups.iter().map(|g| g.nodes.clone()).collect();
    let surface =
        stages.contact.then(|| crate::contact::surface_nodes(m.num_nodes(), &m.mesh.tets, &vec![1.0; m.num_tets()]));
    let boundary = crate::mesh::boundary_faces(&m.mesh.tets, |_| true);
    let boundary_tris: Vec<u32> = boundary.iter().flat_map(|f| f.nodes).collect();
    let boundary_region: Vec<u32> = boundary.iter().map(|f| u32::from(m.mesh.region[f.tet as usize])).collect();
    let mut arrays: Vec<(String, Vec<u64>, Data)> = vec![
        ("rest_m".into(), vec![m.num_nodes() as u64, 3], Data::F64(&flat3)),
        ("tets".into(), vec![m.num_tets() as u64, 4], Data::U32(&tets)),
        ("region".into(), vec![m.num_tets() as u64], Data::U32(&region)),
        ("mass_kg".into(), vec![m.num_nodes() as u64], Data::F64(&m.mass)),
        ("grads".into(), vec![m.num_tets() as u64, 4, 3], Data::F64(&grads)),
        ("volume_m3".into(), vec![m.num_tets() as u64], Data::F64(&el.volume)),
        ("stiffness_coef".into(), vec![m.num_tets() as u64, 12], Data::F64(&coef)),
        ("pattern.row_ptr".into(), vec![m.pattern.row_ptr.len() as u64], Data::U32(&m.pattern.row_ptr)),
        ("pattern.cols".into(), vec![m.pattern.cols.len() as u64], Data::U32(&m.pattern.cols)),
        ("lists.upper_ptr".into(), vec![m.lists.upper_ptr.len() as u64], Data::U32(&m.lists.upper_ptr)),
        ("lists.upper_src".into(), vec![m.lists.upper_src.len() as u64], Data::U32(&m.lists.upper_src)),
        ("lists.upper_dst".into(), vec![m.lists.upper_dst.len() as u64, 2], Data::U32(&dst)),
        ("lists.upper_row".into(), vec![m.lists.upper_row.len() as u64], Data::U32(&m.lists.upper_row)),
        ("lists.node_ptr".into(), vec![m.lists.node_ptr.len() as u64], Data::U32(&m.lists.node_ptr)),
        ("lists.node_src".into(), vec![m.lists.node_src.len() as u64], Data::U32(&m.lists.node_src)),
    ];
    for (i, nodes) in group_nodes.iter().enumerate() {
        arrays.push((format!("group.{i}.nodes"), vec![nodes.len() as u64], Data::U32(nodes)));
    }
    if let Some(s) = &surface {
        arrays.push(("surface_nodes".into(), vec![s.len() as u64], Data::U32(s)));
    }
    arrays.push(("boundary.triangles".into(), vec![boundary.len() as u64, 3], Data::U32(&boundary_tris)));
    arrays.push(("boundary.region".into(), vec![boundary.len() as u64], Data::U32(&boundary_region)));
    // Lay out the arrays after a manifest whose size depends on their offsets: compute the
    // offsets relative to the data start, then fix them up once the manifest size is known.
    let mut entries = Vec::new();
    let mut blob: Vec<u8> = Vec::new();
    for (name, shape, data) in &arrays {
        while !blob.len().is_multiple_of(8) {
            blob.push(0);
        }
        let start = blob.len();
        match data {
            Data::F64(v) => v.iter().for_each(|x| blob.extend_from_slice(&x.to_le_bytes())),
            Data::U32(v) => v.iter().for_each(|x| blob.extend_from_slice(&x.to_le_bytes())),
        }
        let bytes = &blob[start..];
        entries.push(ArrayEntry {
            name: name.clone(),
            dtype: match data {
                Data::F64(_) => DType::F64,
                Data::U32(_) => DType::U32,
            },
            shape: shape.clone(),
            offset: start as u64,
            bytes: bytes.len() as u64,
            crc32: crc32fast::hash(bytes),
        });
    }
    let groups = spec
        .groups
        .iter()
        .enumerate()
        .map(|(i, g)| GroupManifest {
            group: ConstraintGroup { nodes: Vec::new(), ..g.clone() },
            nodes_array: format!("group.{i}.nodes"),
        })
        .collect();
    let mut manifest = Manifest {
        schema: SCHEMA_VERSION,
        name: spec.name.clone(),
        units: "SI: metres, kilograms, seconds, pascals, newtons".into(),
        created_by: format!("fissure {}", env!("CARGO_PKG_VERSION")),
        stages,
        num_nodes: m.num_nodes() as u64,
        num_tets: m.num_tets() as u64,
        materials: m.materials.clone(),
        groups,
        instruments: spec.instruments.clone(),
        solver: spec.settings,
        stiffness_scale: m.stiffness_scale,
        size_m: m.size_m,
        arrays: entries,
        report: report.cloned(),
    };
    // Offsets grow by the header + manifest + padding; the manifest's length changes with the
    // offsets' digits, so iterate to a fixed point (two rounds suffice).
    let mut data_start = 0u64;
    for _ in 0..4 {
        let json = serde_json::to_vec(&manifest).expect("manifest serialises");
        let start = (24 + json.len() as u64).next_multiple_of(8);
        if start == data_start {
            break;
        }
        for e in &mut manifest.arrays {
            e.offset = e.offset - data_start + start;
        }
        data_start = start;
    }
    let json = serde_json::to_vec(&manifest).expect("manifest serialises");
    let mut out = Vec::with_capacity(data_start as usize + blob.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&json).to_le_bytes());
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    out.resize(data_start as usize, 0);
    out.extend_from_slice(&blob);
    out
}

/// Writes a scene's package to `path` atomically (temporary file, then rename).
///
/// The bytes are read back with [`from_bytes`] first, so a package that a reader would refuse is
/// never written: the error names the target file.
pub fn write(spec: &SceneSpec, path: &Path) -> Result<(), PackageError> {
    write_with_report(spec, None, path)
}

/// As [`write()`], with a report's summary; refused when the summary was measured at other solver
/// settings than the scene's.
pub fn write_with_report(spec: &SceneSpec, report: Option<&ReportSummary>, path: &Path) -> Result<(), PackageError> {
    if let Some(r) = report
        && !r.matches(&spec.settings)
    {
        return Err(PackageError::Format {
            path: path.display().to_string(),
            what: "the report summary was measured at other solver settings than the package's".into(),
        });
    }
    let bytes = to_bytes_with_report(spec, report);
    from_bytes(&bytes, &path.display().to_string())?;
    crate::io::write_atomic(path, &bytes).map_err(|e| PackageError::Io {
        path: path.display().to_string(),
        what: "writing the package",
        source: std::io::Error::other(e.to_string()),
    })
}

/// Reads and checks a package file.
pub fn read(path: &Path) -> Result<SceneSpec, PackageError> {
    let bytes = crate::io::read_regular(path, None).map_err(|source| PackageError::Io {
        path: path.display().to_string(),
        what: "reading",
        source,
    })?;
    from_bytes(&bytes, &path.display().to_string())
}

/// Reads just the manifest (for `fissure inspect`), after checking the header.
pub fn manifest(bytes: &[u8], path: &str) -> Result<Manifest, PackageError> {
    let fmt = |what: String| PackageError::Format { path: path.into(), what };
    if bytes.len() < 24 || &bytes[..8] != MAGIC {
        return Err(fmt("not a Fissure package (expected the magic bytes FISSPKG at the start)".into()));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if version > SCHEMA_VERSION {
        return Err(PackageError::NewerSchema { path: path.into(), found: version });
    }
    if version < OLDEST_SCHEMA {
        return Err(fmt(format!("schema version {version} is not valid (versions start at {OLDEST_SCHEMA})")));
    }
    let recorded = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes"));
    if version == 1 && recorded != 0 {
        return Err(fmt(format!("header bytes 12..16 are {recorded:08x}; schema 1 has 0 there")));
    }
    let len = u64::from_le_bytes(bytes[16..24].try_into().expect("8 bytes"));
    let end = 24u64.checked_add(len).filter(|&e| e <= bytes.len() as u64).ok_or_else(|| {
        fmt(format!("manifest of {len} bytes runs past the end of the file ({} bytes): truncated?", bytes.len()))
    })?;
    let json = &bytes[24..end as usize];
    if version >= 2 {
        let found = crc32fast::hash(json);
        if found != recorded {
            return Err(PackageError::ManifestChecksum { path: path.into(), found, expected: recorded });
        }
    }
    let m: Manifest = serde_json::from_slice(json).map_err(|e| fmt(format!("manifest: {e}")))?;
    if m.schema != version {
        return Err(fmt(format!("manifest says schema {} but the header says {version}", m.schema)));
    }
    if version < REFRESH_LAG_SCHEMA {
        let v: serde_json::Value = serde_json::from_slice(json).map_err(|e| fmt(format!("manifest: {e}")))?;
        let has = |s: &serde_json::Value| s.get("amg_refresh_lag").is_some();
        if has(&v["solver"]) || has(&v["report"]["settings"]) {
            return Err(fmt(format!(
                "solver has `amg_refresh_lag`, which schema {version} does not have (schema {REFRESH_LAG_SCHEMA} does)"
            )));
        }
    }
    if let Some(r) = &m.report {
        if version < 3 {
            return Err(fmt(format!("manifest has a `report`, which schema {version} does not have (schema 3 does)")));
        }
        check_report(r).map_err(|what| fmt(format!("report: {what}")))?;
    }
    Ok(m)
}

/// The summary's numbers: finite errors and times >= 0, valid settings.
fn check_report(r: &ReportSummary) -> Result<(), String> {
    for (field, v) in [
        ("median_step_ms", r.median_step_ms),
        ("displacement_error", r.displacement_error),
        ("force_error", r.force_error),
        ("budget.force", r.budget.force),
        ("budget.displacement", r.budget.displacement),
        ("budget.fracture", r.budget.fracture),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(format!("{field} = {v}: expected a finite value >= 0"));
        }
    }
    r.settings.validate().map_err(|e| e.to_string())
}

struct Reader<'a> {
    bytes: &'a [u8],
    path: &'a str,
    manifest: &'a Manifest,
}

impl Reader<'_> {
    fn entry(&self, name: &str, dtype: DType, len: Option<u64>) -> Result<&[u8], PackageError> {
        let err = |what: String| PackageError::Array { path: self.path.into(), array: name.into(), what };
        let e = self.manifest.arrays.iter().find(|e| e.name == name).ok_or_else(|| err("missing".into()))?;
        if e.dtype != dtype {
            return Err(err(format!("type {:?}, expected {dtype:?}", e.dtype)));
        }
        let count = e
            .shape
            .iter()
            .try_fold(1u64, |c, &d| c.checked_mul(d))
            .ok_or_else(|| err(format!("shape {:?} overflows a 64-bit count", e.shape)))?;
        let width = match dtype {
            DType::F64 => 8,
            DType::U32 => 4,
        };
        if count.checked_mul(width) != Some(e.bytes) {
            return Err(err(format!("{} bytes for shape {:?}", e.bytes, e.shape)));
        }
        if let Some(l) = len
            && count != l
        {
            return Err(err(format!("{count} values, expected {l}")));
        }
        let end = e
            .offset
            .checked_add(e.bytes)
            .filter(|&x| x <= self.bytes.len() as u64)
            .ok_or_else(|| err("runs past the end of the file (truncated?)".into()))?;
        let data = &self.bytes[e.offset as usize..end as usize];
        let found = crc32fast::hash(data);
        if found != e.crc32 {
            return Err(PackageError::Checksum {
                path: self.path.into(),
                array: name.into(),
                found,
                expected: e.crc32,
            });
        }
        Ok(data)
    }

    fn f64s(&self, name: &str, len: u64) -> Result<Vec<f64>, PackageError> {
        Ok(self
            .entry(name, DType::F64, Some(len))?
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8")))
            .collect())
    }

    fn u32s(&self, name: &str, len: Option<u64>) -> Result<Vec<u32>, PackageError> {
        Ok(self
            .entry(name, DType::U32, len)?
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().expect("4")))
            .collect())
    }

    fn range(&self, name: &str, v: &[u32], limit: u64) -> Result<(), PackageError> {
        if let Some((i, &x)) = v.iter().enumerate().find(|(_, x)| u64::from(**x) >= limit) {
            return Err(PackageError::Array {
                path: self.path.into(),
                array: name.into(),
                what: format!("entry {i} = {x} out of range (expected < {limit})"),
            });
        }
        Ok(())
    }

    fn ptr(&self, name: &str, v: &[u32], len: usize, total: usize) -> Result<(), PackageError> {
        let bad = |what: String| Err(PackageError::Array { path: self.path.into(), array: name.into(), what });
        if v.len() != len + 1 {
            return bad(format!("{} entries, expected {}", v.len(), len + 1));
        }
        if v[0] != 0 || v[len] as usize != total || v.windows(2).any(|w| w[0] > w[1]) {
            return bad(format!("not a monotone offset list from 0 to {total}"));
        }
        Ok(())
    }
}

/// The arrays a package of this manifest holds: the fixed ones, each group's node list, with
/// contact the surface nodes, and from schema 4 the boundary triangles.
fn expected_arrays(m: &Manifest) -> Vec<String> {
    let mut names: Vec<String> = FIXED_ARRAYS.iter().map(|s| s.to_string()).collect();
    names.extend(m.groups.iter().map(|g| g.nodes_array.clone()));
    if m.stages.contact {
        names.push("surface_nodes".into());
    }
    if m.schema >= BOUNDARY_SCHEMA {
        names.extend(BOUNDARY_ARRAYS.map(String::from));
    }
    names
}

/// The boundary arrays (schema 4 on).
const BOUNDARY_ARRAYS: [&str; 2] = ["boundary.triangles", "boundary.region"];

/// The arrays every package holds.
const FIXED_ARRAYS: [&str; 15] = [
    "rest_m",
    "tets",
    "region",
    "mass_kg",
    "grads",
    "volume_m3",
    "stiffness_coef",
    "pattern.row_ptr",
    "pattern.cols",
    "lists.upper_ptr",
    "lists.upper_src",
    "lists.upper_dst",
    "lists.upper_row",
    "lists.node_ptr",
    "lists.node_src",
];

/// The array table: each name once and one this manifest needs, each array after the
/// manifest, aligned to 8, and no two arrays sharing bytes.
fn check_table(m: &Manifest, data_start: u64, path: &str) -> Result<(), PackageError> {
    let err = |array: &str, what: String| PackageError::Array { path: path.into(), array: array.into(), what };
    let expected = expected_arrays(m);
    let mut seen = std::collections::HashSet::new();
    for e in &m.arrays {
        if !seen.insert(e.name.as_str()) {
            return Err(err(&e.name, "listed twice in the manifest".into()));
        }
        if !expected.contains(&e.name) {
            return Err(err(&e.name, "not an array this package has (unknown name, or a stage it lacks)".into()));
        }
        if e.offset < data_start || !e.offset.is_multiple_of(8) {
            return Err(err(
                &e.name,
                format!("offset {} is not a multiple of 8 at or after the manifest's end ({data_start})", e.offset),
            ));
        }
    }
    let mut spans: Vec<(u64, u64, &str)> =
        m.arrays.iter().map(|e| (e.offset, e.offset.saturating_add(e.bytes), e.name.as_str())).collect();
    spans.sort_unstable();
    if let Some(w) = spans.windows(2).find(|w| w[0].1 > w[1].0) {
        return Err(err(
            w[1].2,
            format!("bytes {}..{} overlap array '{}' ({}..{})", w[1].0, w[1].1, w[0].2, w[0].0, w[0].1),
        ));
    }
    let mut names = std::collections::HashSet::new();
    for g in &m.groups {
        if !names.insert(g.nodes_array.as_str())
            || FIXED_ARRAYS.contains(&g.nodes_array.as_str())
            || BOUNDARY_ARRAYS.contains(&g.nodes_array.as_str())
            || g.nodes_array == "surface_nodes"
        {
            return Err(err(&g.nodes_array, format!("group '{}' names an array another part uses", g.group.name)));
        }
    }
    if m.materials.len() > usize::from(u16::MAX) + 1 {
        return Err(PackageError::Format {
            path: path.into(),
            what: format!("{} materials; a region id holds at most {}", m.materials.len(), usize::from(u16::MAX) + 1),
        });
    }
    Ok(())
}

/// Parses and checks package bytes (`path` names the source in errors).
pub fn from_bytes(bytes: &[u8], path: &str) -> Result<SceneSpec, PackageError> {
    let manifest = manifest(bytes, path)?;
    let data_start = 24 + u64::from_le_bytes(bytes[16..24].try_into().expect("manifest checked the header"));
    check_table(&manifest, data_start, path)?;
    let r = Reader { bytes, path, manifest: &manifest };
    let (n, ne) = (manifest.num_nodes, manifest.num_tets);
    let count = |what: &str, k: u64, of: u64| {
        of.checked_mul(k).ok_or_else(|| PackageError::Format {
            path: path.into(),
            what: format!("{what} = {of} is too large (its arrays' sizes overflow)"),
        })
    };
    let rest = r.f64s("rest_m", count("num_nodes", 3, n)?)?;
    let tets = r.u32s("tets", Some(count("num_tets", 4, ne)?))?;
    r.range("tets", &tets, n)?;
    let region = r.u32s("region", Some(ne))?;
    r.range("region", &region, manifest.materials.len() as u64)?;
    let mass = r.f64s("mass_kg", n)?;
    let grads = r.f64s("grads", 12 * ne)?;
    let volume = r.f64s("volume_m3", ne)?;
    let coef = r.f64s("stiffness_coef", 12 * ne)?;
    let row_ptr = r.u32s("pattern.row_ptr", Some(n + 1))?;
    let cols = r.u32s("pattern.cols", None)?;
    r.ptr("pattern.row_ptr", &row_ptr, n as usize, cols.len())?;
    r.range("pattern.cols", &cols, n)?;
    let upper_row = r.u32s("lists.upper_row", None)?;
    let nu = upper_row.len();
    r.range("lists.upper_row", &upper_row, n)?;
    let upper_ptr = r.u32s("lists.upper_ptr", Some(nu as u64 + 1))?;
    let upper_src = r.u32s("lists.upper_src", None)?;
    r.ptr("lists.upper_ptr", &upper_ptr, nu, upper_src.len())?;
    if let Some((i, &s)) = upper_src.iter().enumerate().find(|(_, s)| u64::from(**s >> 4) >= ne) {
        return Err(PackageError::Array {
            path: path.into(),
            array: "lists.upper_src".into(),
            what: format!("slot {i} = {s} names an element out of range"),
        });
    }
    let dst = r.u32s("lists.upper_dst", Some(2 * nu as u64))?;
    r.range("lists.upper_dst", &dst, cols.len() as u64)?;
    // Assembly writes through these positions from parallel tasks: each stored block must be
    // named exactly once (its own upper position, or the mirror of exactly one upper block).
    let mut seen = vec![false; cols.len()];
    for (u, pair) in dst.chunks_exact(2).enumerate() {
        let targets: &[u32] = if pair[0] == pair[1] { &pair[..1] } else { pair };
        for &d in targets {
            if std::mem::replace(&mut seen[d as usize], true) {
                return Err(PackageError::Array {
                    path: path.into(),
                    array: "lists.upper_dst".into(),
                    what: format!("upper block {u} writes block {d}, which another block writes too"),
                });
            }
        }
    }
    if let Some(d) = seen.iter().position(|s| !s) {
        return Err(PackageError::Array {
            path: path.into(),
            array: "lists.upper_dst".into(),
            what: format!("no upper block writes block {d}"),
        });
    }
    let node_ptr = r.u32s("lists.node_ptr", Some(n + 1))?;
    let node_src = r.u32s("lists.node_src", None)?;
    r.ptr("lists.node_ptr", &node_ptr, n as usize, node_src.len())?;
    r.range("lists.node_src", &node_src, 4 * ne)?;
    let mut groups = Vec::new();
    for g in &manifest.groups {
        let nodes = r.u32s(&g.nodes_array, None)?;
        r.range(&g.nodes_array, &nodes, n)?;
        if !g.group.targets_m.is_empty() && g.group.targets_m.len() != nodes.len() {
            return Err(PackageError::Array {
                path: path.into(),
                array: g.nodes_array.clone(),
                what: "targets and nodes differ in length".into(),
            });
        }
        groups.push(ConstraintGroup { nodes, ..g.group.clone() });
    }
    let surface_nodes = if manifest.stages.contact {
        let s = r.u32s("surface_nodes", None)?;
        r.range("surface_nodes", &s, n)?;
        Some(s)
    } else {
        None
    };
    let boundary = if manifest.schema >= BOUNDARY_SCHEMA {
        let tris = r.u32s("boundary.triangles", None)?;
        let region = r.u32s("boundary.region", Some(tris.len() as u64 / 3))?;
        Some((tris, region))
    } else {
        None
    };
    let mesh = TetMesh {
        rest: rest.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        tets: tets.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect(),
        region: region.iter().map(|&r| r as u16).collect(),
    };
    let elements = ElementConstants {
        grads: grads
            .chunks_exact(12)
            .map(|c| [[c[0], c[1], c[2]], [c[3], c[4], c[5]], [c[6], c[7], c[8]], [c[9], c[10], c[11]]])
            .collect(),
        volume,
        coef: coef
            .chunks_exact(12)
            .map(|c| StiffnessCoef {
                vl: c[0],
                vm: c[1],
                gg: [c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11]],
            })
            .collect(),
    };
    if let Some((tris, region)) = &boundary {
        check_boundary(&mesh, tris, region, path)?;
    }
    let nnz = cols.len();
    let pattern = BlockCsr { nrows: n as usize, ncols: n as usize, row_ptr, cols, values: vec![[0.0; 9]; nnz] };
    let lists = ReductionLists {
        upper_ptr,
        upper_src,
        upper_dst: dst.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
        upper_row,
        nnz,
        node_ptr,
        node_src,
    };
    let model = Model::from_parts(ModelParts {
        mesh,
        materials: manifest.materials.clone(),
        elements,
        mass,
        pattern,
        lists,
        stiffness_scale: manifest.stiffness_scale,
        size_m: manifest.size_m,
    })
    .map_err(|source| PackageError::Model { path: path.into(), source })?;
    let spec = SceneSpec {
        name: manifest.name.clone(),
        model,
        groups,
        instruments: manifest.instruments.clone(),
        settings: manifest.solver,
        surface_nodes,
    };
    spec.check().map_err(|source| PackageError::Scene { path: path.into(), source })?;
    Ok(spec)
}

/// The stored boundary is the elements' ([`crate::mesh::boundary_faces`], in its order and
/// winding) and each triangle's region that of its element: a reader may render it as stored.
fn check_boundary(mesh: &TetMesh, tris: &[u32], region: &[u32], path: &str) -> Result<(), PackageError> {
    let err = |array: &str, what: String| PackageError::Array { path: path.into(), array: array.into(), what };
    let want = crate::mesh::boundary_faces(&mesh.tets, |_| true);
    if !tris.len().is_multiple_of(3) || tris.len() / 3 != want.len() {
        return Err(err(
            "boundary.triangles",
            format!("{} values, expected {} triangles of 3 (the boundary of the tetrahedra)", tris.len(), want.len()),
        ));
    }
    for (i, (got, f)) in tris.chunks_exact(3).zip(&want).enumerate() {
        if got != f.nodes {
            return Err(err(
                "boundary.triangles",
                format!(
                    "triangle {i} is {got:?}, expected {:?} (face of tetrahedron {}, wound outwards)",
                    f.nodes, f.tet
                ),
            ));
        }
        let r = u32::from(mesh.region[f.tet as usize]);
        if region[i] != r {
            return Err(err(
                "boundary.region",
                format!("entry {i} = {}, expected {r} (its tetrahedron's region)", region[i]),
            ));
        }
    }
    Ok(())
}
