//! Scenario sources a designer gets wrong or an attacker writes: each is refused by `compile`
//! with a message naming the file and the field, none panics, none allocates without bound, and
//! what `compile` accepts the package reader accepts too (one shared check).

use std::path::Path;

use fissure::{package, scenario};

fn base() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/blunt-dissection.toml"))
        .expect("read")
}

const LEFT_START: &str =
    "position = [22.285714285714285, 24.0, 43.0], length_axis = [0.0, 0.0, 1.0], thickness_axis = [1.0, 0.0, 0.0]";

/// `text` with `from` replaced by `to` (which must occur: a case that edits nothing is a bug).
fn edit(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "the base source has no '{from}'");
    text.replacen(from, to, 1)
}

#[test]
fn hostile_and_mistaken_sources_are_refused_naming_the_field() {
    let b = base();
    let plane = "select = { plane = { axis = 2, value = 0.0 } }";
    let cases: Vec<(&str, String, &str)> = vec![
        ("plane axis 3", edit(&b, plane, "select = { plane = { axis = 3, value = 0.0 } }"), "plane axis = 3"),
        (
            "negative plane tolerance",
            edit(&b, plane, "select = { plane = { axis = 2, value = 0.0, tolerance = -1.0 } }"),
            "plane tolerance",
        ),
        ("zero length axis", edit(&b, "length_axis = [0.0, 0.0, 1.0]", "length_axis = [0.0, 0.0, 0.0]"), "length_axis"),
        (
            "axes not perpendicular",
            edit(
                &b,
                "thickness_axis = [1.0, 0.0, 0.0] }, velocity_per_s = [-2.5",
                "thickness_axis = [1.0, 0.0, 0.2] }, velocity_per_s = [-2.5",
            ),
            "perpendicular",
        ),
        (
            "NaN position",
            edit(&b, "position = [22.285714285714285, 24.0, 43.0]", "position = [nan, 24.0, 43.0]"),
            "position_m",
        ),
        (
            "infinite velocity",
            edit(&b, "velocity_per_s = [-2.5, 0.0, 0.0]", "velocity_per_s = [-inf, 0.0, 0.0]"),
            "velocity_m_per_s",
        ),
        ("huge blade", edit(&b, "length = 30.0", "length = 1e300"), "length_m"),
        ("zero-width blade", edit(&b, "width = 16.0", "width = 0.0"), "width_m"),
        (
            "blade a kilometre away",
            edit(&b, "position = [22.285714285714285, 24.0, 43.0]", "position = [1e6, 24.0, 43.0]"),
            "position_m",
        ),
        (
            "keyframes out of order",
            edit(
                &b,
                &format!(
                    "motion = {{ velocity = {{ start = {{ {LEFT_START} }}, velocity_per_s = [-2.5, 0.0, 0.0] }} }}"
                ),
                &format!(
                    "motion = {{ keyframes = [ {{ time_s = 1.0, pose = {{ {LEFT_START} }} }}, {{ time_s = 0.5, pose = {{ {LEFT_START} }} }} ] }}"
                ),
            ),
            "keyframes[1].time_s",
        ),
        (
            "no keyframes",
            edit(
                &b,
                &format!(
                    "motion = {{ velocity = {{ start = {{ {LEFT_START} }}, velocity_per_s = [-2.5, 0.0, 0.0] }} }}"
                ),
                "motion = { keyframes = [] }",
            ),
            "no keyframes",
        ),
        (
            "instrument named as the group",
            edit(&b, "name = \"spatula-left\"", "name = \"base\""),
            "names must be unique",
        ),
        ("tolerance 1", edit(&b, "rel_tol = 1e-6", "rel_tol = 1.0"), "solver.rel_tol"),
        ("no iterations", edit(&b, "max_iter = 500", "max_iter = 0"), "solver.max_iter"),
        ("NaN time step", edit(&b, "dt_s = 0.02", "dt_s = nan"), "solver.dt_s"),
        ("box of 10^15 nodes", edit(&b, "nodes = [15, 15, 21]", "nodes = [100000, 100000, 100000]"), "mesh.nodes"),
        (
            "box whose count overflows",
            edit(&b, "nodes = [15, 15, 21]", "nodes = [4294967296, 4294967296, 4294967296]"),
            "more than 2^64",
        ),
        (
            "inverted box selector",
            edit(
                &b,
                "min = [20.6, -1.0, 16.0], max = [27.4, 49.0, 49.0]",
                "min = [27.4, -1.0, 16.0], max = [20.6, 49.0, 49.0]",
            ),
            "selects nothing",
        ),
        (
            "zero half-space normal",
            edit(&b, plane, "select = { half-space = { point = [0.0, 0.0, 1.0], normal = [0.0, 0.0, 0.0] } }"),
            "normal is zero",
        ),
        ("empty any", edit(&b, plane, "select = { any = [] }"), "selects nothing"),
        (
            "a group list past the mesh's nodes",
            edit(&b, plane, "select = { list = [0, 1, 4725] }"),
            "node 4725 is out of range",
        ),
        (
            "a carve list past the mesh's tetrahedra",
            edit(&b, "units = \"mm\"", "units = \"mm\"\ncarve = [ { list = [19600] } ]"),
            "carve[0]: tetrahedron 19600 is out of range",
        ),
        (
            "a plane between node layers",
            edit(&b, plane, "select = { plane = { axis = 2, value = 5.0 } }"),
            "the nearest are 2.000000e-1 away, at 4.8",
        ),
        // The scene's name names files in the output folder (`NAME.pvd`): a path, a hidden
        // file, or control characters for the terminal are refused.
        ("scene name an absolute path", edit(&b, "name = \"blunt-dissection\"", "name = \"/tmp/x\""), "path separator"),
        ("scene name climbing out", edit(&b, "name = \"blunt-dissection\"", "name = \"../../x\""), "starts with a dot"),
        ("scene name a subfolder", edit(&b, "name = \"blunt-dissection\"", "name = \"a/b\""), "path separator"),
        ("empty scene name", edit(&b, "name = \"blunt-dissection\"", "name = \"\""), "an empty name"),
        // A package made here is opened on Windows too.
        (
            "scene name with a colon",
            edit(&b, "name = \"blunt-dissection\"", "name = \"case:1\""),
            "Windows does not allow",
        ),
        (
            "scene name with a star",
            edit(&b, "name = \"blunt-dissection\"", "name = \"case*\""),
            "Windows does not allow",
        ),
        ("scene name ending in a dot", edit(&b, "name = \"blunt-dissection\"", "name = \"case.\""), "ends in a dot"),
        ("scene name a device", edit(&b, "name = \"blunt-dissection\"", "name = \"con\""), "device name"),
        (
            "scene name a device with a suffix",
            edit(&b, "name = \"blunt-dissection\"", "name = \"LPT1.case\""),
            "device name",
        ),
        ("scene name port 0", edit(&b, "name = \"blunt-dissection\"", "name = \"com0\""), "device name"),
        ("scene name a console", edit(&b, "name = \"blunt-dissection\"", "name = \"CONOUT$\""), "device name"),
        ("scene name with ESC", edit(&b, "name = \"blunt-dissection\"", "name = \"x\\u001b[2J\""), "control"),
        ("group name with NUL", edit(&b, "name = \"base\"", "name = \"ba\\u0000se\""), "control character"),
        (
            "two materials of one name",
            edit(&b, "name = \"connective\"", "name = \"body\""),
            "materials[1].name: 'body' is also the name of materials[0]",
        ),
        (
            "zero ellipsoid radius",
            edit(&b, plane, "select = { ellipsoid = { centre = [0.0, 0.0, 0.0], radii = [1.0, 0.0, 1.0] } }"),
            "ellipsoid radius",
        ),
    ];
    let mut failed = Vec::new();
    for (what, text, expect) in &cases {
        let r = std::panic::catch_unwind(|| scenario::compile(text, "bad.toml"));
        let msg = match r {
            Err(_) => {
                failed.push(format!("{what}: panicked"));
                continue;
            }
            Ok(Ok(_)) => {
                failed.push(format!("{what}: compiled"));
                continue;
            }
            Ok(Err(e)) => e.to_string(),
        };
        println!("{what}: {msg}");
        if !(msg.starts_with("bad.toml") && msg.contains(expect)) {
            failed.push(format!("{what}: expected '{expect}' in: {msg}"));
        }
    }
    assert!(failed.is_empty(), "{} of {} cases not refused:\n{}", failed.len(), cases.len(), failed.join("\n"));
    // A name that starts like a device name is a name.
    for name in ["console", "com10", "nul-case", "aux_1"] {
        let text = edit(&b, "name = \"blunt-dissection\"", &format!("name = \"{name}\""));
        scenario::compile(&text, "ok.toml").unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

#[test]
fn a_band_of_a_million_points_and_a_thousand_nested_selectors_are_refused_before_the_work() {
    let b = base();
    let plane = "select = { plane = { axis = 2, value = 0.0 } }";
    let points: Vec<String> = (0..1_000_000).map(|i| format!("[{}.0, 0.0, 0.0]", i % 48)).collect();
    let band =
        edit(&b, plane, &format!("select = {{ band = {{ polyline = [{}], radius = 1.0 }} }}", points.join(", ")));
    let t = std::time::Instant::now();
    let msg = scenario::compile(&band, "bad.toml").expect_err("refused").to_string();
    assert!(msg.contains("band polyline of 1000000 points"), "{msg}");
    println!("band: {msg} ({:.0} ms)", t.elapsed().as_secs_f64() * 1e3);
    let mut nested = "{ all = {} }".to_string();
    nested = (0..1_001).fold(nested, |s, _| format!("{{ any = [{s}] }}"));
    let deep = edit(&b, plane, &format!("select = {nested}"));
    match scenario::compile(&deep, "bad.toml") {
        Err(e) => {
            let msg = e.to_string();
            println!("nested: {msg}");
            assert!(msg.starts_with("bad.toml"), "{msg}");
        }
        Ok(_) => panic!("1,001 nested selectors compiled"),
    }
}

#[test]
fn an_any_selector_selects_the_union() {
    let b = base();
    let plane = "select = { plane = { axis = 2, value = 0.0 } }";
    let one = scenario::compile(&b, "one.toml").expect("base compiles");
    let base_nodes = one.groups[0].nodes.len();
    let union = edit(
        &b,
        plane,
        "select = { any = [ { plane = { axis = 2, value = 0.0 } }, { plane = { axis = 0, value = 0.0 } } ] }",
    );
    let two = scenario::compile(&union, "two.toml").expect("union compiles");
    // The base (15 x 15) and the x = 0 face (15 x 21) share one line of 15 nodes.
    assert_eq!(base_nodes, 15 * 15);
    assert_eq!(two.groups[0].nodes.len(), 15 * 15 + 15 * 21 - 15);
}

#[test]
fn what_compile_accepts_the_package_reader_accepts() {
    let spec = scenario::compile(&base(), "ok.toml").expect("compiles");
    spec.check().expect("the shared check passes on a compiled scene");
    let bytes = package::to_bytes(&spec);
    package::from_bytes(&bytes, "ok.fsp").expect("the package of a compiled source reads");
}

#[cfg(unix)]
#[test]
fn a_source_or_package_that_is_a_pipe_or_device_is_refused_without_reading() {
    let dir = std::env::temp_dir().join(format!("fissure-fifo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let fifo = dir.join("pipe.toml");
    let status = std::process::Command::new("mkfifo").arg(&fifo).status().expect("mkfifo runs");
    assert!(status.success(), "mkfifo");
    let zero = dir.join("zero.fsp");
    std::os::unix::fs::symlink("/dev/zero", &zero).expect("symlink");
    let msg = scenario::load(&fifo).expect_err("fifo refused").to_string();
    assert!(msg.contains("pipe.toml") && msg.contains("not a regular file"), "{msg}");
    let msg = package::read(&zero).expect_err("device refused").to_string();
    assert!(msg.contains("zero.fsp") && msg.contains("not a regular file"), "{msg}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_scene_built_in_code_gets_the_same_check_before_it_runs() {
    use fissure::backend::BackendKind;
    use fissure::pipeline::ScenePipeline;
    let mut spec = fissure::scenes::built_in("blunt-dissection", 1.0).expect("known").expect("builds");
    spec.instruments[0].length_m = 1e300;
    let r = std::panic::catch_unwind(move || ScenePipeline::new(spec, BackendKind::Cpu).map(|_| ()));
    let msg = r.expect("no panic").expect_err("refused").to_string();
    assert!(msg.contains("blunt-dissection") && msg.contains("length_m"), "{msg}");
}

#[test]
fn a_source_over_the_size_limit_is_refused_before_parsing() {
    let b = base();
    let filler = "#".repeat(1 << 20) + "\n";
    let big = b.clone() + &filler.repeat(scenario::MAX_SOURCE_BYTES / filler.len() + 1);
    let t = std::time::Instant::now();
    let msg = scenario::compile(&big, "big.toml").expect_err("refused").to_string();
    let ms = t.elapsed().as_secs_f64() * 1e3;
    println!("{msg} ({ms:.1} ms)");
    assert!(msg.starts_with("big.toml") && msg.contains(&format!("at most {}", scenario::MAX_SOURCE_BYTES)), "{msg}");
}
