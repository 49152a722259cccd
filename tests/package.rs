//! Scenario sources and packages: the sources in `scenarios/` compile to the built-in scenes,
//! packages round-trip bit for bit and run to the same result, and bad files give clear errors.

use std::path::Path;

use fissure::backend::BackendKind;
use fissure::package;
use fissure::pipeline::ScenePipeline;
use fissure::scenario;
use fissure::scene::SceneSpec;
use fissure::scenes;

fn source(name: &str) -> SceneSpec {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios").join(format!("{name}.toml"));
    scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// `steps` steps at CG tolerance 1e-10, so that what differs between two runs is their input
/// (node positions that agree to rounding), not where the solver stopped: the sliding contact
/// nodes' stiff springs amplify a loose solve's stopping error.
fn run(mut spec: SceneSpec, steps: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    spec.settings.rel_tol = 1e-10;
    let (mut p, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    let mut forces = Vec::new();
    for _ in 0..steps {
        let r = p.step().expect("step");
        forces.extend(r.step.reactions.iter().flat_map(|g| g.force_n));
    }
    (p.positions().expect("positions").into_owned(), forces, p.active())
}

fn max_rel(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = a.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-300);
    a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / scale
}

#[test]
fn scenario_sources_compile_to_the_built_in_scenes() {
    for name in ["blunt-dissection", "brain-retraction"] {
        let from_source = source(name);
        let built_in = scenes::built_in(name, 1.0).expect("known").expect("builds");
        let (a, b) = (&from_source.model, &built_in.model);
        assert_eq!(a.mesh.tets, b.mesh.tets, "{name}: same tetrahedra");
        assert_eq!(a.mesh.region, b.mesh.region, "{name}: same regions");
        let dx = a
            .mesh
            .rest
            .iter()
            .flatten()
            .zip(b.mesh.rest.iter().flatten())
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        assert!(dx < 1e-12, "{name}: nodes differ by {dx} m");
        assert_eq!(
            from_source.groups.iter().map(|g| &g.nodes).collect::<Vec<_>>(),
            built_in.groups.iter().map(|g| &g.nodes).collect::<Vec<_>>()
        );
        for (i, j) in from_source.instruments.iter().zip(&built_in.instruments) {
            for t in [0.0, 1.0, 3.0, 5.0] {
                let (p, q) = (i.motion.pose(t), j.motion.pose(t));
                let d = (0..3).map(|k| (p.position_m[k] - q.position_m[k]).abs()).fold(0.0, f64::max);
                let dq = (0..4).map(|k| (p.orientation[k] - q.orientation[k]).abs()).fold(0.0, f64::max);
                assert!(d < 1e-12 && dq < 1e-12, "{name} {}: pose at {t} s differs by {d} m, {dq}", i.name);
            }
        }
        println!(
            "{name}: {} nodes, {} tets from scenarios/{name}.toml match the built-in scene (nodes within {dx:.1e} m)",
            a.num_nodes(),
            a.num_tets()
        );
    }
}

#[test]
fn package_round_trips_and_runs_to_the_same_result_as_the_built_in_scene() {
    let built_in = scenes::built_in("blunt-dissection", 1.0).expect("known").expect("builds");
    let bytes = package::to_bytes(&source("blunt-dissection"));
    let t = std::time::Instant::now();
    let loaded = package::from_bytes(&bytes, "memory").unwrap_or_else(|e| panic!("{e}"));
    println!("package: {:.2} MB, loaded in {:.1} ms", bytes.len() as f64 / 1e6, t.elapsed().as_secs_f64() * 1e3);
    // Bit for bit: the loaded scene serialises to the same bytes.
    let again = package::to_bytes(&loaded);
    let first_diff = again.iter().zip(&bytes).position(|(a, b)| a != b);
    assert!(
        again.len() == bytes.len() && first_diff.is_none(),
        "round trip changes the package: lengths {} / {}, first difference at byte {first_diff:?} (context: {:?})",
        again.len(),
        bytes.len(),
        first_diff
            .map(|i| String::from_utf8_lossy(&bytes[i.saturating_sub(60)..(i + 40).min(bytes.len())]).to_string())
    );
    let m = &loaded.model;
    let src = source("blunt-dissection");
    assert_eq!(m.elements.coef, src.model.elements.coef);
    assert_eq!(m.lists.upper_src, src.model.lists.upper_src);
    assert_eq!(m.pattern.cols, src.model.pattern.cols);
    assert_eq!(m.mass, src.model.mass);
    // It runs to the same result as the built-in scene it was made from (60 steps: contact on).
    let (xa, fa, aa) = run(loaded, 60);
    let (xb, fb, ab) = run(built_in, 60);
    let (dx, df) = (max_rel(&xb, &xa), max_rel(&fb, &fa));
    println!(
        "package vs built-in after 60 steps: positions {dx:.1e}, forces {df:.1e} (relative to their largest value)"
    );
    assert!(dx < 1e-9 && df < 1e-6, "positions {dx}, forces {df}");
    assert_eq!(aa, ab);
}

#[test]
fn bad_packages_give_clear_errors_and_never_panic() {
    let good = package::to_bytes(&scenes::built_in("demo-block", 1.0).expect("known").expect("builds"));
    let mut cases: Vec<(String, Vec<u8>)> = vec![
        ("empty".into(), vec![]),
        ("not a package".into(), b"solid cube\nfacet normal 0 0 1\n".to_vec()),
        ("header only".into(), good[..24].to_vec()),
    ];
    for frac in [0.1, 0.5, 0.9, 0.999] {
        cases.push((format!("truncated at {frac}"), good[..(good.len() as f64 * frac) as usize].to_vec()));
    }
    let mut newer = good.clone();
    newer[8..12].copy_from_slice(&(package::SCHEMA_VERSION + 1).to_le_bytes());
    cases.push(("newer schema".into(), newer));
    let mut json = good.clone();
    json[30] ^= 0x40;
    cases.push(("manifest byte flipped".into(), json));
    // A bit flip inside every array.
    let manifest = package::manifest(&good, "good").expect("manifest");
    for a in &manifest.arrays {
        if a.bytes == 0 {
            continue;
        }
        let mut b = good.clone();
        b[(a.offset + a.bytes / 2) as usize] ^= 0x10;
        cases.push((format!("bit flip in {}", a.name), b));
    }
    for (what, bytes) in &cases {
        let r = std::panic::catch_unwind(|| package::from_bytes(bytes, "case.fsp"));
        let r = r.unwrap_or_else(|_| panic!("{what}: panicked"));
        let err = r.err().unwrap_or_else(|| panic!("{what}: accepted"));
        let msg = err.to_string();
        assert!(msg.starts_with("case.fsp"), "{what}: message does not name the file: {msg}");
        println!("{what}: {msg}");
    }
    assert!(cases.iter().any(|(w, _)| w.starts_with("bit flip")), "bit flips were tried");
}

#[test]
fn bad_scenario_sources_name_the_field() {
    let base = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/blunt-dissection.toml"))
        .expect("read");
    let cases = [
        ("unknown field", base.replace("units = \"mm\"", "units = \"mm\"\ncolour = \"red\""), "colour"),
        ("wrong unit", base.replace("units = \"mm\"", "units = \"furlong\""), "units"),
        ("newer schema", base.replace("schema = 1", "schema = 2"), "schema"),
        ("unknown material", base.replace("material = \"connective\"", "material = \"dura\""), "dura"),
        ("empty group", base.replace("value = 0.0 } }", "value = -5.0 } }"), "selects no node"),
        ("bad Poisson ratio", base.replace("poisson_ratio = 0.4", "poisson_ratio = 0.5"), "poisson_ratio"),
        ("one node per side", base.replace("nodes = [15, 15, 21]", "nodes = [1, 15, 21]"), "mesh"),
    ];
    for (what, text, expect) in cases {
        let err = scenario::compile(&text, "bad.toml").err().unwrap_or_else(|| panic!("{what}: accepted"));
        let msg = err.to_string();
        println!("{what}: {msg}");
        assert!(msg.starts_with("bad.toml") && msg.contains(expect), "{what}: {msg}");
    }
}

#[test]
fn package_write_is_atomic() {
    let dir = std::env::temp_dir().join(format!("fissure-pkg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let spec = scenes::built_in("demo-block", 1.0).expect("known").expect("builds");
    let path = dir.join("demo.fsp");
    package::write(&spec, &path).expect("write");
    let back = package::read(&path).expect("read back");
    assert_eq!(back.model.mesh, spec.model.mesh);
    assert_eq!(std::fs::read_dir(&dir).expect("list").count(), 1, "no temporary file left");
    let err = package::write(&spec, &dir.join("missing/demo.fsp")).expect_err("missing folder");
    assert!(err.to_string().contains("missing"), "{err}");
    assert_eq!(std::fs::read_dir(&dir).expect("list").count(), 1);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn band_and_list_selectors_tag_what_they_name() {
    let text = r#"
schema = 1
name = "selectors"
units = "mm"
[mesh]
kind = "box"
nodes = [9, 9, 9]
size = [40.0, 40.0, 40.0]
[[materials]]
name = "body"
young_modulus_pa = 1000.0
poisson_ratio = 0.4
density_kg_per_m3 = 1000.0
[[materials]]
name = "connective"
young_modulus_pa = 100.0
poisson_ratio = 0.4
density_kg_per_m3 = 1000.0
fracture_threshold_pa = 100.0
[[regions]]
material = "connective"
select = { band = { polyline = [[20.0, 0.0, 40.0], [20.0, 40.0, 40.0]], radius = 6.0 } }
[[regions]]
material = "connective"
select = { list = [0, 1, 2] }
[[groups]]
name = "brushed"
select = { list = [3, 7, 11] }
"#;
    let spec = scenario::compile(text, "selectors.toml").unwrap_or_else(|e| panic!("{e}"));
    let m = &spec.model;
    for t in 0..m.num_tets() {
        let c = (0..3)
            .map(|k| m.mesh.tets[t].iter().map(|&n| m.mesh.rest[n as usize][k]).sum::<f64>() / 4.0 * 1e3)
            .collect::<Vec<_>>();
        let in_band = ((c[0] - 20.0).powi(2) + (c[2] - 40.0).powi(2)).sqrt() <= 6.0;
        assert_eq!(m.mesh.region[t] == 1, in_band || t < 3, "tet {t} at {c:?}");
    }
    assert_eq!(spec.groups[0].nodes, vec![3, 7, 11]);
    let tagged = m.mesh.region.iter().filter(|&&r| r == 1).count();
    println!("band + list: {tagged} of {} tetrahedra tagged connective", m.num_tets());
    assert!(tagged > 3);
}

/// A closed octahedron-subdivided sphere (radius `r`, centre `c`, mm) as OBJ text.
fn sphere_obj(c: [f64; 3], r: f64) -> String {
    // Icosphere-like: a UV sphere is enough for a winding-number test.
    let (nu, nv) = (24, 12);
    let mut s = format!("v {} {} {}\n", c[0], c[1], c[2] + r);
    for j in 1..nv {
        let v = std::f64::consts::PI * j as f64 / nv as f64;
        for i in 0..nu {
            let u = 2.0 * std::f64::consts::PI * i as f64 / nu as f64;
            s += &format!(
                "v {} {} {}\n",
                c[0] + r * v.sin() * u.cos(),
                c[1] + r * v.sin() * u.sin(),
                c[2] + r * v.cos()
            );
        }
    }
    s += &format!("v {} {} {}\n", c[0], c[1], c[2] - r);
    let ring = |j: usize, i: usize| 2 + (j - 1) * nu + (i % nu);
    for i in 0..nu {
        s += &format!("f 1 {} {}\n", ring(1, i), ring(1, i + 1));
    }
    for j in 1..nv - 1 {
        for i in 0..nu {
            let (a, b, c2, d) = (ring(j, i), ring(j, i + 1), ring(j + 1, i + 1), ring(j + 1, i));
            s += &format!("f {a} {d} {c2}\nf {a} {c2} {b}\n");
        }
    }
    let last = 2 + (nv - 1) * nu;
    for i in 0..nu {
        s += &format!("f {last} {} {}\n", ring(nv - 1, i + 1), ring(nv - 1, i));
    }
    s
}

#[test]
fn inside_surface_selects_the_tetrahedra_inside_a_second_surface() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(dir.path().join("ball.obj"), sphere_obj([20.0, 20.0, 20.0], 10.0)).unwrap_or_else(|e| panic!("{e}"));
    let text = r#"
schema = 1
name = "inside"
units = "mm"
[mesh]
kind = "box"
nodes = [11, 11, 11]
size = [40.0, 40.0, 40.0]
[[materials]]
name = "body"
young_modulus_pa = 1000.0
poisson_ratio = 0.4
density_kg_per_m3 = 1000.0
[[materials]]
name = "tumour"
young_modulus_pa = 5000.0
poisson_ratio = 0.45
density_kg_per_m3 = 1000.0
colour = [200, 60, 60]
[[regions]]
material = "tumour"
select = { inside-surface = { path = "ball.obj" } }
[[groups]]
name = "base"
select = { plane = { axis = 2, value = 0.0 } }
"#;
    // Without a loader: a clear error naming the selector.
    let err = scenario::compile_in(text, "inside.toml", dir.path(), None).err().map(|e| e.to_string());
    assert!(err.as_deref().is_some_and(|e| e.contains("inside-surface 'ball.obj'")), "{err:?}");
    let tools = scenario::Tools { inside: Some(&fissure_preprocess::scenario::inside_loader), ..Default::default() };
    let (spec, _) = scenario::compile_with(text, "inside.toml", dir.path(), tools).unwrap_or_else(|e| panic!("{e}"));
    let m = &spec.model;
    let mut wrong = 0;
    for t in 0..m.num_tets() {
        let c: Vec<f64> = (0..3)
            .map(|k| m.mesh.tets[t].iter().map(|&n| m.mesh.rest[n as usize][k]).sum::<f64>() / 4.0 * 1e3)
            .collect();
        let r = ((c[0] - 20.0).powi(2) + (c[1] - 20.0).powi(2) + (c[2] - 20.0).powi(2)).sqrt();
        // The faceted sphere lies between 0.966 r (its flattest facets) and r.
        if (r < 9.6 && m.mesh.region[t] != 1) || (r > 10.0 && m.mesh.region[t] == 1) {
            wrong += 1;
        }
    }
    let inside = m.mesh.region.iter().filter(|&&r| r == 1).count();
    println!("inside-surface: {inside} of {} tetrahedra inside the ball, {wrong} misclassified", m.num_tets());
    assert_eq!(wrong, 0);
    assert!(inside > 100);
    // The source round-trips through the editor's serialisation.
    let src = scenario::ScenarioSource::parse(text, "inside.toml").unwrap_or_else(|e| panic!("{e}"));
    let again = scenario::ScenarioSource::parse(&src.to_toml(), "again.toml").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(src, again);
}

#[test]
fn every_scenario_source_round_trips_through_its_toml() {
    for name in ["blunt-dissection", "brain-retraction"] {
        let path = format!("{}/scenarios/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let src = scenario::ScenarioSource::parse(&text, &path).unwrap_or_else(|e| panic!("{e}"));
        let written = src.to_toml();
        let again = scenario::ScenarioSource::parse(&written, "written").unwrap_or_else(|e| panic!("{e}\n{written}"));
        assert_eq!(src, again, "{name}");
        // And compiles to the same scene.
        let a = fissure::package::to_bytes(&scenario::compile(&text, &path).unwrap_or_else(|e| panic!("{e}")));
        let b = fissure::package::to_bytes(&scenario::compile(&written, "written").unwrap_or_else(|e| panic!("{e}")));
        assert!(a == b, "{name}: the rewritten source compiles to a different package");
    }
}

/// `docs/package-manifest.schema.json` is the schema generated from the manifest's types now;
/// `UPDATE_GOLDEN=1 cargo test --release -p fissure --test package` rewrites it. (It is
/// validated against real manifests in `cli/tests/golden_package.rs`.)
#[test]
fn the_manifest_schema_in_docs_is_current() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/package-manifest.schema.json");
    let now = package::manifest_schema();
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, &now).expect("write the schema");
        return;
    }
    let checked_in = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        checked_in == now,
        "{} is not the schema of the manifest's types: UPDATE_GOLDEN=1 cargo test --release -p fissure --test package, and commit it",
        path.display()
    );
    let v: serde_json::Value = serde_json::from_str(&now).expect("JSON");
    assert_eq!(v["additionalProperties"], serde_json::json!(false), "the manifest refuses unknown fields");
}
