//! The designer's mistakes that still run, caught where they are made: one warnings function
//! ([`fissure::scene::scene_warnings`]) that the editor, `compile`, `validate` and `run` share,
//! tried on the mistakes a new designer makes with a real case's source.

use std::path::Path;

use fissure::scenario;
use fissure::scene::SceneWarning;

fn base() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/brain-retraction.toml"))
        .expect("read")
}

fn edit(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "the base source has no '{from}'");
    text.replacen(from, to, 1)
}

fn warnings(text: &str) -> Vec<SceneWarning> {
    let spec = scenario::compile(text, "case.toml").unwrap_or_else(|e| panic!("{e}"));
    let w = spec.warnings();
    for x in &w {
        println!("{x}");
    }
    w
}

#[test]
fn the_shipped_retraction_case_has_no_warning() {
    assert_eq!(warnings(&base()), vec![]);
}

#[test]
fn each_mistake_gets_its_warning_with_its_numbers() {
    let b = base();
    let group = "[[groups]]\nname = \"base\"\nselect = { plane = { axis = 2, value = 0.0 } }\n";
    // No group at all.
    let w = warnings(&edit(&b, group, ""));
    assert_eq!(w, vec![SceneWarning::NoGroup], "{w:?}");
    // Millimetre numbers under `units = "m"`: a tissue 150 m across.
    let w = warnings(&edit(&b, "units = \"mm\"", "units = \"m\""));
    assert!(
        matches!(&w[..], [SceneWarning::ImplausibleSize { size_m }] if *size_m > 100.0 && *size_m < 200.0),
        "{w:?}"
    );
    assert!(w[0].to_string().contains("are the source's units right?"), "{}", w[0]);
    // A half-space whose normal points the wrong way: the "base" holds everything above z = 1.
    let w = warnings(&edit(
        &b,
        "select = { plane = { axis = 2, value = 0.0 } }",
        "select = { half-space = { point = [0.0, 0.0, 1.0], normal = [0.0, 0.0, -1.0] } }",
    ));
    assert!(
        matches!(&w[..], [SceneWarning::GroupHoldsMost { name, nodes, of }] if name == "base" && *nodes > of / 2 && *of == 7893),
        "{w:?}"
    );
    // The left spatula lifted 100 mm: it never comes near the tissue in its 6 s of keyframes.
    let lifted = ["[35.42, 60.06, 48.0]", "[31.42, 60.06, 48.0]", "[27.42, 60.06, 48.0]"]
        .iter()
        .fold(b.clone(), |t, p| t.replace(p, &p.replace("48.0]", "148.0]")));
    let w = warnings(&lifted);
    // Closest: the blade's centre at z = 148 mm over the box's top at 46.2 mm, less its reach.
    let reach = scenario::compile(&lifted, "case.toml").expect("compiles").instruments[0].reach_m();
    let expected = 0.148 - 0.0462 - reach;
    assert!(
        matches!(&w[..], [SceneWarning::NeverReaches { name, closest_m, horizon_s }]
            if name == "spatula-left" && (*closest_m - expected).abs() < 1e-9 && *horizon_s == 6.0),
        "{w:?}, expected {expected}"
    );
    // The left spatula's first pose 8 mm deep in the brain, beside the fissure, on a plane of
    // nodes: surface nodes inside the blade, and its centre inside the volume.
    let w = warnings(&edit(&b, "position = [35.42, 60.06, 48.0]", "position = [21.56, 60.06, 38.0]"));
    assert!(
        matches!(&w[..], [SceneWarning::InstrumentInside { name, surface_nodes, centre_inside: true }]
            if name == "spatula-left" && *surface_nodes > 0),
        "{w:?}"
    );
    // A blade a metre long (its length typed in the wrong unit).
    let w = warnings(&edit(&b, "length = 30.0", "length = 1000.0"));
    assert!(
        w.iter().any(|x| matches!(x, SceneWarning::InstrumentLargerThanTissue { name, .. } if name == "spatula-left")),
        "{w:?}"
    );
    // A layer carved away above the base: the brain above it is a free body.
    let w = warnings(&edit(
        &b,
        "carve = [",
        "carve = [\n  { box = { min = [-1.0, -1.0, 4.0], max = [80.0, 125.0, 9.0] } },",
    ));
    assert!(w.iter().any(|x| matches!(x, SceneWarning::FreeBody { nodes, .. } if *nodes > 0)), "{w:?}");
}

#[test]
fn the_editor_and_the_command_line_share_the_function() {
    // `SceneSpec::warnings` is `scene_warnings` of the spec's parts (the editor calls the latter
    // with its tagged mesh): the same list.
    let spec = scenario::compile(&edit(&base(), "units = \"mm\"", "units = \"m\""), "case.toml").expect("compiles");
    let direct = fissure::scene::scene_warnings(&spec.model.mesh, &spec.groups, &spec.instruments);
    assert_eq!(spec.warnings(), direct);
    assert!(!direct.is_empty());
}
