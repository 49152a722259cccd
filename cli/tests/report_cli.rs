//! `fissure report`: the files it writes (report.md, report.json, the plots as SVG and PNG), the
//! recommendation applied to a scenario source (comments kept, the setting read back) and to a
//! package (rewritten with the summary `fissure inspect` prints), and its refusals.

use std::path::Path;
use std::process::{Command, Output};

fn fissure(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fissure")).args(args).output().expect("fissure runs")
}

fn ok(o: &Output) -> String {
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "exit {:?}\n{out}\n{}", o.status, String::from_utf8_lossy(&o.stderr));
    out
}

/// The project's small scenario (an 8 mm cube pressed by a spatula), read from `scenarios/`.
fn small() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/small-press.toml");
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn utf8(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

#[test]
fn the_report_writes_its_tables_and_plots_and_applies_to_a_source() {
    let dir = tempfile::tempdir().expect("dir");
    let src = dir.path().join("small.toml");
    std::fs::write(&src, small()).expect("write source");
    let out = dir.path().join("rep");
    let text =
        ok(&fissure(&["report", utf8(&src), "--quick", "--steps", "8", "--stability", "--out", utf8(&out), "--apply"]));
    println!("{text}");
    for f in ["report.md", "report.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    for plot in ["error_vs_time", "force", "solver"] {
        let svg = std::fs::read_to_string(out.join(format!("{plot}.svg"))).expect("svg");
        assert!(svg.contains("<svg") && svg.contains("</svg>"), "{plot}.svg");
        let png = std::fs::read(out.join(format!("{plot}.png"))).expect("png");
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{plot}.png");
        assert!(png.len() > 10_000, "{plot}.png is {} bytes: blank?", png.len());
    }
    let md = std::fs::read_to_string(out.join("report.md")).expect("md");
    assert!(md.contains("**Recommended:**") && md.contains("## Stability") && md.contains("push to 50%"), "{md}");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).expect("json")).expect("parses");
    let runs = json["report"]["runs"].as_array().expect("runs");
    let rec = json["report"]["recommended"].as_u64().expect("a recommendation") as usize;
    let rec_tol = runs[rec]["config"]["settings"]["rel_tol"].as_f64().expect("tol");
    let rec_cap = runs[rec]["config"]["settings"]["max_iter"].as_u64().expect("cap");
    assert_eq!(json["stability"].as_array().expect("variants").len(), 12);

    // --apply rewrote [solver] with the recommendation and kept the comments.
    let applied = std::fs::read_to_string(&src).expect("source");
    assert!(applied.contains("# The solver: `fissure report --apply` rewrites this table"), "{applied}");
    assert!(applied.contains("# A small case for quick checks and the report's tests"), "{applied}");
    let parsed = fissure::scenario::ScenarioSource::parse(&applied, "small.toml").expect("parses");
    assert_eq!(parsed.solver.rel_tol, rec_tol);
    assert_eq!(parsed.solver.max_iter as u64, rec_cap);

    // A package: compile, record the summary, inspect prints it.
    let pkg = dir.path().join("small.fsp");
    ok(&fissure(&["compile", utf8(&src), "--out", utf8(&pkg)]));
    let before = ok(&fissure(&["inspect", utf8(&pkg)]));
    assert!(before.contains("report: none recorded"), "{before}");
    let out2 = dir.path().join("rep2");
    ok(&fissure(&["report", utf8(&pkg), "--quick", "--steps", "6", "--out", utf8(&out2), "--record"]));
    let after = ok(&fissure(&["inspect", utf8(&pkg)]));
    println!("{after}");
    assert!(after.contains("  report:") && after.contains("error: displacement"), "{after}");
    assert!(after.contains("stability: not checked"), "{after}");
    ok(&fissure(&["validate", utf8(&pkg)]));
}

#[test]
fn the_report_refuses_what_it_cannot_do() {
    let dir = tempfile::tempdir().expect("dir");
    let out = dir.path().join("rep");
    let o = fissure(&["report", "demo-block", "--apply", "--out", utf8(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--apply") && err.contains("built-in"), "{err}");
    let o = fissure(&["report", "demo-block", "--steps", "0", "--out", utf8(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--steps 0"), "{err}");
    let o = fissure(&["report", "demo-block", "--force-budget", "0", "--out", utf8(&out)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--force-budget"), "{err}");
    // A folder of someone else's files is not written into.
    let foreign = dir.path().join("notes");
    std::fs::create_dir_all(&foreign).expect("dir");
    std::fs::write(foreign.join("thesis.tex"), "x").expect("write");
    let o = fissure(&["report", "demo-block", "--quick", "--steps", "2", "--out", utf8(&foreign)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("thesis.tex"), "{err}");
}
