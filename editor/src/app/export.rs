//! Export: what is wrong or suspicious before a package is written (a pure function of the
//! document and its tagged mesh), compiling the document into a scene, and writing the package.

use std::fmt;
use std::path::Path;

use fissure::scenario::{self, ScenarioSource, Tagged};
use fissure::scene::SceneWarning;

use super::EditorApp;
use super::tagging::region_counts;

/// Something the export prompt warns about. `Display` gives the sentence the editor shows.
#[derive(Clone, Debug, PartialEq)]
pub enum Warning {
    /// Tagging failed (or the mesh is not there yet); the text says why.
    DoesNotCompile(String),
    /// A material's values are out of their physical range.
    MaterialOutOfRange {
        /// Index in the source's materials.
        index: usize,
        /// Its name.
        name: String,
        /// Which value and what was expected.
        reason: String,
    },
    /// A region rule names a material the source does not have.
    UnknownMaterial(String),
    /// A material (other than the first, the default region's) has no tetrahedra.
    EmptyMaterial(String),
    /// What [`fissure::scene::scene_warnings`] finds on the tagged mesh (the list `fissure
    /// compile`, `validate` and `run` print): free bodies, instruments inside or out of reach of
    /// the tissue, a group holding most nodes, a size that is not a brain's, no instrument.
    Scene(SceneWarning),
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Warning::DoesNotCompile(e) => write!(f, "the scenario does not compile: {e}"),
            Warning::MaterialOutOfRange { index, name, reason } => write!(f, "material {index} '{name}': {reason}"),
            Warning::UnknownMaterial(m) => write!(f, "a region rule names '{m}', which has no material"),
            Warning::EmptyMaterial(m) => write!(f, "material '{m}' has no tetrahedra"),
            Warning::Scene(w) => write!(f, "{w}"),
        }
    }
}

/// What is wrong or suspicious in `src` before export: `tagged` is its tagged mesh (none: not
/// tagged, `tag_error` says why). The checks that need the mesh (empty materials, free bodies,
/// instruments inside the tissue) are skipped without one; so is the instrument check.
pub fn export_warnings(src: &ScenarioSource, tagged: Option<&Tagged>, tag_error: Option<&str>) -> Vec<Warning> {
    let mut w = Vec::new();
    if let Some(e) = tag_error {
        w.push(Warning::DoesNotCompile(e.to_string()));
    }
    for (i, m) in src.materials.iter().enumerate() {
        let t = fissure::Material {
            young_modulus_pa: m.young_modulus_pa,
            poisson_ratio: m.poisson_ratio,
            density_kg_per_m3: m.density_kg_per_m3,
            fracture_threshold_pa: m.fracture_threshold_pa,
        };
        if let Err(e) = t.validate(i) {
            w.push(Warning::MaterialOutOfRange { index: i, name: m.name.clone(), reason: e.to_string() });
        }
    }
    for r in &src.regions {
        if !src.materials.iter().any(|m| m.name == r.material) {
            w.push(Warning::UnknownMaterial(r.material.clone()));
        }
    }
    let Some(t) = tagged else { return w };
    let counts = region_counts(src.materials.len(), Some(t));
    for (i, m) in src.materials.iter().enumerate() {
        if counts[i] == 0 && i > 0 {
            w.push(Warning::EmptyMaterial(m.name.clone()));
        }
    }
    let instruments = super::instruments::instruments_si(src);
    w.extend(fissure::scene::scene_warnings(&t.mesh, &t.groups, &instruments).into_iter().map(Warning::Scene));
    w
}

impl EditorApp {
    /// What is wrong or suspicious before export ([`export_warnings`] of the document), as the
    /// sentences the editor shows.
    pub fn warnings(&self) -> Vec<String> {
        export_warnings(&self.doc.source, self.mesh.tagged.as_ref(), self.mesh.tag_error.as_deref())
            .iter()
            .map(Warning::to_string)
            .collect()
    }

    /// Compiles the document into the scene the package and the preview run.
    pub fn compile(&self) -> Result<fissure::scene::SceneSpec, String> {
        let t = self
            .mesh
            .tagged
            .clone()
            .ok_or_else(|| self.mesh.tag_error.clone().unwrap_or_else(|| "no mesh yet".into()))?;
        scenario::finish(&self.doc.source, t, &self.doc.source.name).map_err(|e| e.to_string())
    }

    /// Writes the package, with the report's summary when the last report measured the document
    /// as it is ([`EditorApp::report_summary`]).
    pub fn export(&mut self, path: &Path) -> bool {
        let summary = self.report_summary();
        let result = self.compile().and_then(|spec| {
            fissure::package::write_with_report(&spec, summary.as_ref(), path).map_err(|e| e.to_string())
        });
        match result {
            Ok(()) => {
                let with = if summary.is_some() { " with the report's summary" } else { "" };
                self.message(format!("exported {}{with}", path.display()));
                true
            }
            Err(e) => {
                self.message(format!("export failed: {e}"));
                false
            }
        }
    }

    /// Asks where to export, then opens the export dialog: the warnings, the report (run it,
    /// see its summary and plots) and export or cancel.
    pub(crate) fn ask_export(&mut self) {
        if let Some(p) = rfd::FileDialog::new().add_filter("Fissure package", &["fsp"]).save_file() {
            self.open_export_dialog(p);
        }
    }

    /// Opens the export dialog for `path` (what the menu's export does after the file
    /// dialog).
    pub fn open_export_dialog(&mut self, path: std::path::PathBuf) {
        let w = self.warnings();
        self.dialogs.export_prompt = Some((path, w));
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use fissure::scenario::{RegionRule, Selector, SurfaceTests};

    use super::*;

    /// A 4 mm cube (3 x 3 x 3 nodes), its base fixed, a spatula 1 mm above its top.
    const CLEAN: &str = r#"
schema = 1
name = "cube"
units = "mm"

[mesh]
kind = "box"
nodes = [3, 3, 3]
size = [4.0, 4.0, 4.0]

[[materials]]
name = "body"
young_modulus_pa = 1000.0
poisson_ratio = 0.4
density_kg_per_m3 = 1000.0

[[materials]]
name = "core"
young_modulus_pa = 500.0
poisson_ratio = 0.4
density_kg_per_m3 = 1000.0

[[regions]]
material = "core"
select = { box = { min = [0.0, 0.0, 0.0], max = [2.0, 2.0, 2.0] } }

[[groups]]
name = "base"
select = { plane = { axis = 2, value = 0.0 } }

[[instruments]]
name = "spatula"
length = 2.0
width = 1.0
thickness = 0.5
motion = { velocity = { start = { position = [2.0, 2.0, 6.0], length_axis = [0.0, 0.0, 1.0], thickness_axis = [1.0, 0.0, 0.0] }, velocity_per_s = [0.0, 0.0, -1.0] } }
"#;

    fn source(text: &str) -> ScenarioSource {
        ScenarioSource::parse(text, "test.toml").unwrap()
    }

    fn tagged(src: &ScenarioSource) -> Tagged {
        let (grid, _) = scenario::build_grid(src, "test.toml", Path::new("."), &Default::default()).unwrap();
        scenario::tag(src, &grid, "test.toml", &SurfaceTests::default()).unwrap()
    }

    fn warnings(src: &ScenarioSource) -> Vec<Warning> {
        export_warnings(src, Some(&tagged(src)), None)
    }

    #[test]
    fn a_clean_case_has_no_warning() {
        assert_eq!(warnings(&source(CLEAN)), vec![]);
    }

    #[test]
    fn a_body_with_no_fixed_node_is_a_free_body() {
        let mut src = source(CLEAN);
        src.groups.clear();
        assert_eq!(warnings(&src), vec![Warning::Scene(SceneWarning::NoGroup)]);
        assert_eq!(
            Warning::Scene(SceneWarning::FreeBody { body: 1, nodes: 27 }).to_string(),
            "body 1 (27 nodes) has no node in any group: it will move freely"
        );
    }

    #[test]
    fn a_second_body_without_a_fixed_node_is_named() {
        let mut src = source(CLEAN);
        // A 4 x 4 x 8 mm column with its second layer of hexahedra carved away: two bodies, only
        // the lower one on the fixed base. The upper one has 3 x 3 x 3 nodes.
        src.mesh = fissure::scenario::MeshSource::Box { nodes: [3, 3, 5], size: [4.0, 4.0, 8.0] };
        src.carve.push(Selector::Box { min: [-1.0, -1.0, 2.2], max: [5.0, 5.0, 3.8] });
        src.instruments.clear();
        assert_eq!(
            warnings(&src),
            vec![
                Warning::Scene(SceneWarning::FreeBody { body: 2, nodes: 27 }),
                Warning::Scene(SceneWarning::NoInstrument)
            ]
        );
    }

    #[test]
    fn material_values_out_of_range_are_named() {
        let mut src = source(CLEAN);
        src.materials[1].poisson_ratio = 0.5;
        let w = warnings(&src);
        assert!(
            matches!(&w[..], [Warning::MaterialOutOfRange { index: 1, name, reason }]
                if name == "core" && reason.contains("poisson_ratio")),
            "{w:?}"
        );
        assert!(w[0].to_string().starts_with("material 1 'core': "), "{}", w[0]);
    }

    #[test]
    fn a_material_with_no_tetrahedra_is_named() {
        let mut src = source(CLEAN);
        src.regions.clear();
        let w = warnings(&src);
        assert_eq!(w, vec![Warning::EmptyMaterial("core".into())]);
        assert_eq!(w[0].to_string(), "material 'core' has no tetrahedra");
    }

    #[test]
    fn the_first_material_may_have_no_tetrahedra() {
        let mut src = source(CLEAN);
        src.regions.push(RegionRule { material: "core".into(), select: Selector::All });
        assert_eq!(warnings(&src), vec![]);
    }

    #[test]
    fn a_rule_naming_a_missing_material_is_named() {
        let mut src = source(CLEAN);
        src.regions.push(RegionRule { material: "dura".into(), select: Selector::All });
        // Tagging fails on such a rule: the warning comes without a mesh, with the tag error.
        let err = scenario::tag(
            &src,
            &scenario::build_grid(&src, "test.toml", Path::new("."), &Default::default()).unwrap().0,
            "test.toml",
            &SurfaceTests::default(),
        )
        .err()
        .unwrap()
        .to_string();
        let w = export_warnings(&src, None, Some(&err));
        assert_eq!(w, vec![Warning::DoesNotCompile(err.clone()), Warning::UnknownMaterial("dura".into())]);
        assert_eq!(w[1].to_string(), "a region rule names 'dura', which has no material");
        assert_eq!(w[0].to_string(), format!("the scenario does not compile: {err}"));
    }

    #[test]
    fn an_instrument_starting_inside_the_tissue_is_named() {
        let mut src = source(CLEAN);
        if let fissure::scenario::MotionSource::Velocity { start, .. } = &mut src.instruments[0].motion {
            // Centred on the top face: the blade takes in the surface nodes around the centre.
            start.position = [2.0, 2.0, 4.0];
        }
        let w = warnings(&src);
        assert!(
            matches!(&w[..], [Warning::Scene(SceneWarning::InstrumentInside { name, surface_nodes, .. })] if name == "spatula" && *surface_nodes > 0),
            "{w:?}"
        );
        assert!(w[0].to_string().starts_with("instrument 'spatula' starts inside the tissue: "), "{}", w[0]);
    }

    #[test]
    fn no_instrument_is_a_warning() {
        let mut src = source(CLEAN);
        src.instruments.clear();
        let w = warnings(&src);
        assert_eq!(w, vec![Warning::Scene(SceneWarning::NoInstrument)]);
        assert_eq!(w[0].to_string(), "no instrument: the package has no contact stage");
    }

    #[test]
    fn without_a_mesh_only_the_source_checks_run() {
        let mut src = source(CLEAN);
        src.instruments.clear();
        src.groups.clear();
        let w = export_warnings(&src, None, Some("meshing..."));
        assert_eq!(w, vec![Warning::DoesNotCompile("meshing...".into())]);
    }
}
