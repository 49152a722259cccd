//! The golden package `tests/golden/small-press.fsp`: what `fissure compile
//! scenarios/small-press.toml` writes today, byte for byte; `fissure inspect` of it, line for
//! line (`tests/golden/small-press.inspect.txt`); and the numpy reader
//! (`capi/examples/python/read_package.py`, no Rust) reads it to the same array table, checks its
//! CRCs and refuses a flipped byte. A deliberate format change: `UPDATE_GOLDEN=1 cargo test
//! --release -p fissure-cli --test golden_package` rewrites both files.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use fissure::skip::{Requirement, missing};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

const GOLDEN: &str = "tests/golden/small-press.fsp";
const INSPECT: &str = "tests/golden/small-press.inspect.txt";

fn fissure(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fissure")).args(args).current_dir(root()).output().expect("fissure runs")
}

fn ok(what: &str, o: Output) -> String {
    assert!(o.status.success(), "{what}: {}\n{}", o.status, String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).expect("UTF-8")
}

#[test]
fn the_golden_package_is_what_compile_writes_and_inspect_prints() {
    let dir = tempfile::tempdir().expect("dir");
    let fresh = dir.path().join("small-press.fsp");
    ok("compile", fissure(&["compile", "scenarios/small-press.toml", "-o", fresh.to_str().expect("utf-8")]));
    let bytes = std::fs::read(&fresh).expect("compiled package");
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(root().join(GOLDEN), &bytes).expect("write the golden package");
        let text = ok("inspect", fissure(&["inspect", GOLDEN]));
        std::fs::write(root().join(INSPECT), text).expect("write the golden inspect output");
        return;
    }
    let golden = std::fs::read(root().join(GOLDEN)).expect(GOLDEN);
    assert!(
        bytes == golden,
        "fissure compile scenarios/small-press.toml no longer writes {GOLDEN} ({} bytes against {}): if the format changed on purpose, bump the schema, document it and UPDATE_GOLDEN=1",
        bytes.len(),
        golden.len()
    );
    let text = ok("inspect", fissure(&["inspect", GOLDEN]));
    let want = std::fs::read_to_string(root().join(INSPECT)).expect(INSPECT);
    assert_eq!(text, want, "fissure inspect {GOLDEN} differs from {INSPECT}");
}

/// The array table's lines of an output (from the `array type shape` header on, while indented).
fn table(text: &str) -> Vec<String> {
    text.lines()
        .skip_while(|l| !l.trim_start().starts_with("array "))
        .take_while(|l| l.starts_with("  "))
        .map(str::to_string)
        .collect()
}

#[test]
fn the_numpy_reader_reads_the_golden_package_as_inspect_does() {
    let has_numpy = Command::new("python3").args(["-c", "import numpy"]).output().is_ok_and(|o| o.status.success());
    if !has_numpy {
        return missing(
            Requirement::Toolchain,
            "the_numpy_reader_reads_the_golden_package_as_inspect_does",
            "no python3 with numpy",
        );
    }
    let script = root().join("capi/examples/python/read_package.py");
    let python = |pkg: &Path| Command::new("python3").arg(&script).arg(pkg).output().expect("python3 runs");
    let out = ok("read_package.py", python(&root().join(GOLDEN)));
    let inspect = ok("inspect", fissure(&["inspect", GOLDEN]));
    let (a, b) = (table(&out), table(&inspect));
    assert!(b.len() >= 17, "inspect's table: {b:?}");
    assert_eq!(a, b, "the numpy reader's array table against fissure inspect's");
    // The boundary, wound outwards, encloses the mesh's volume.
    let number = |after: &str| -> f64 {
        let rest = &out[out.find(after).unwrap_or_else(|| panic!("'{after}' in:\n{out}")) + after.len()..];
        rest.split_whitespace().next().and_then(|v| v.parse().ok()).expect("a number")
    };
    let (enclosed, volume) = (number("triangles enclosing "), number("volume "));
    assert!(
        (enclosed - volume).abs() <= 1e-5 * volume,
        "boundary encloses {enclosed} m^3, the tetrahedra {volume} m^3"
    );
    // A flipped bit in an array's bytes: refused, naming the array.
    let mut bytes = std::fs::read(root().join(GOLDEN)).expect(GOLDEN);
    let last = bytes.len() - 5;
    bytes[last] ^= 0x10;
    let dir = tempfile::tempdir().expect("dir");
    let bad = dir.path().join("flipped.fsp");
    std::fs::write(&bad, &bytes).expect("write");
    let o = python(&bad);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("boundary.region") && err.contains("CRC-32"), "{}: {err}", o.status);
}

/// Real manifests (the golden package; blunt dissection, with fracture and two spatulas) validate
/// against
/// `docs/package-manifest.schema.json` with Python's jsonschema; an unknown or misspelt field
/// does not, as the reader refuses it.
#[test]
fn manifests_validate_against_the_published_schema() {
    let has = Command::new("python3").args(["-c", "import jsonschema"]).output().is_ok_and(|o| o.status.success());
    if !has {
        return missing(
            Requirement::Toolchain,
            "manifests_validate_against_the_published_schema",
            "no python3 with jsonschema",
        );
    }
    let dir = tempfile::tempdir().expect("dir");
    let blunt = dir.path().join("blunt.fsp");
    ok("compile", fissure(&["compile", "blunt-dissection", "-o", blunt.to_str().expect("utf-8")]));
    let manifest = |path: &Path| -> serde_json::Value {
        let b = std::fs::read(path).expect("package");
        let len = u64::from_le_bytes(b[16..24].try_into().expect("8")) as usize;
        serde_json::from_slice(&b[24..24 + len]).expect("manifest JSON")
    };
    let good = [manifest(&root().join(GOLDEN)), manifest(&blunt)];
    let mut unknown = good[1].clone();
    unknown["colour"] = serde_json::json!("red");
    let mut misspelt = good[1].clone();
    let m0 = misspelt["materials"][0].as_object_mut().expect("material");
    let t = m0.remove("fracture_threshold_pa").expect("a threshold");
    m0.insert("fracture_threshold_pz".into(), t);
    let cases = [(&good[0], true), (&good[1], true), (&unknown, false), (&misspelt, false)];
    for (i, (m, _)) in cases.iter().enumerate() {
        std::fs::write(dir.path().join(format!("m{i}.json")), serde_json::to_vec(m).expect("json")).expect("write");
    }
    let script = r#"
import json, sys, jsonschema
schema = json.load(open(sys.argv[1]))
jsonschema.Draft202012Validator.check_schema(schema)
v = jsonschema.Draft202012Validator(schema)
for p in sys.argv[2:]:
    errors = list(v.iter_errors(json.load(open(p))))
    print("valid" if not errors else "invalid: " + errors[0].message)
"#;
    let mut cmd = Command::new("python3");
    cmd.arg("-c").arg(script).arg(root().join("docs/package-manifest.schema.json"));
    for i in 0..cases.len() {
        cmd.arg(dir.path().join(format!("m{i}.json")));
    }
    let out = cmd.output().expect("python3 runs");
    let text = ok("jsonschema", out);
    let verdicts: Vec<&str> = text.lines().collect();
    assert_eq!(verdicts.len(), cases.len(), "{text}");
    for ((_, valid), v) in cases.iter().zip(&verdicts) {
        assert_eq!(v.starts_with("valid"), *valid, "{v}");
    }
    assert!(verdicts[2].contains("colour") && verdicts[3].contains("fracture_threshold_pz"), "{text}");
}
