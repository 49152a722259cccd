//! The command line under misuse: nothing panics, every refusal exits non-zero with a message
//! that says what was expected, a run that fails writes what it has and then fails, and
//! `--strict` turns unconverged steps into a failing exit status; a run whose energy grows past
//! the work done on the tissue fails too.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Output, Stdio};

fn fissure(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fissure")).args(args).output().expect("fissure runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn zero_steps_is_refused_not_a_panic() {
    for cmd in [&["run", "demo-block", "--steps", "0"][..], &["demo", "--steps", "0"][..]] {
        let o = fissure(cmd);
        let err = stderr(&o);
        assert!(!o.status.success(), "{cmd:?} succeeded");
        assert!(!err.contains("panicked"), "{cmd:?}: {err}");
        assert!(err.contains("--steps 0") && err.contains("at least 1"), "{cmd:?}: {err}");
    }
}

#[test]
fn command_line_overrides_get_the_scenes_checks() {
    let dir = tempfile::tempdir().expect("dir");
    let out = dir.path().join("out");
    let o = fissure(&["run", "demo-block", "--steps", "2", "--tol", "1", "--out", out.to_str().expect("utf-8")]);
    let err = stderr(&o);
    assert!(!o.status.success() && err.contains("rel_tol") && err.contains("(0, 1)"), "{err}");
}

/// Runs `fissure args` with its output read as `| head -1` reads it: one line, then the pipe
/// closed. Returns the line and the standard error.
fn head_one(args: &[&str]) -> (String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_fissure"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fissure");
    let mut first = String::new();
    BufReader::new(child.stdout.take().expect("stdout")).read_line(&mut first).expect("a line");
    let o = child.wait_with_output().expect("ends");
    (first, stderr(&o))
}

#[test]
fn a_closed_pipe_ends_the_command_quietly() {
    let dir = tempfile::tempdir().expect("dir");
    let pkg = dir.path().join("demo.fsp");
    let o = fissure(&["compile", "demo-block", "-o", pkg.to_str().expect("utf-8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (first, err) = head_one(&["inspect", pkg.to_str().expect("utf-8")]);
    assert!(first.contains("schema"), "{first}");
    assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "inspect: {err}");
    // Output well past a pipe's buffer (64 KiB on Linux), so the write after the close happens.
    let src = capped_source(dir.path());
    let out = dir.path().join("out");
    let args =
        ["run", src.to_str().expect("utf-8"), "--steps", "2000", "--verbose", "--out", out.to_str().expect("utf-8")];
    let (first, err) = head_one(&args);
    assert!(first.contains("blunt-dissection"), "{first}");
    assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "run --verbose: {err}");
}

/// A small blunt-dissection source under gravity with `[solver]` capped at one CG iteration.
fn capped_source(dir: &Path) -> std::path::PathBuf {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/blunt-dissection.toml");
    let text = std::fs::read_to_string(base).expect("read");
    assert!(text.contains("max_iter = 500"));
    // Under gravity from the first step, so that every step has something to solve.
    let text = text
        .replace("max_iter = 500", "max_iter = 1\ngravity_m_per_s2 = [0.0, 0.0, -9.81]")
        .replace("nodes = [15, 15, 21]", "nodes = [6, 6, 8]");
    let path = dir.join("capped.toml");
    std::fs::write(&path, text).expect("write");
    path
}

#[test]
fn strict_fails_a_run_with_unconverged_steps_after_writing_it() {
    let dir = tempfile::tempdir().expect("dir");
    let src = capped_source(dir.path());
    let out = dir.path().join("out");
    let args = ["run", src.to_str().expect("utf-8"), "--steps", "3", "--out", out.to_str().expect("utf-8")];
    let lax = fissure(&args);
    assert!(lax.status.success(), "{}", stderr(&lax));
    let summary = String::from_utf8_lossy(&lax.stdout).into_owned();
    assert!(summary.contains("3 unconverged"), "{summary}");
    std::fs::remove_dir_all(&out).expect("clean");
    let strict = fissure(&[&args[..], &["--strict"]].concat());
    let err = stderr(&strict);
    assert!(!strict.status.success(), "--strict passed: {err}");
    assert!(err.contains("--strict: 3 of 3 steps did not converge"), "{err}");
    assert!(out.join("steps.csv").exists(), "the outputs are written before the failure");
}

#[test]
fn compile_validate_and_run_print_the_scenes_warnings() {
    let dir = tempfile::tempdir().expect("dir");
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/brain-retraction.toml");
    let text = std::fs::read_to_string(base).expect("read").replace("units = \"mm\"", "units = \"m\"");
    let src = dir.path().join("metres.toml");
    std::fs::write(&src, text).expect("write");
    let pkg = dir.path().join("metres.fsp");
    let out = dir.path().join("out");
    let (src, pkg, out) = (src.to_str().expect("utf-8"), pkg.to_str().expect("utf-8"), out.to_str().expect("utf-8"));
    for args in
        [&["compile", src, "-o", pkg][..], &["validate", pkg][..], &["run", pkg, "--steps", "1", "--out", out][..]]
    {
        let o = fissure(args);
        let err = stderr(&o);
        assert!(o.status.success(), "{args:?}: {err}");
        assert!(err.contains("warning: brain-retraction: the tissue is 1.484e2 m across"), "{args:?}: {err}");
    }
}

#[test]
fn inspect_shows_the_box_the_groups_and_the_instruments() {
    let dir = tempfile::tempdir().expect("dir");
    let pkg = dir.path().join("bd.fsp");
    let o = fissure(&["compile", "blunt-dissection", "-o", pkg.to_str().expect("utf-8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = fissure(&["inspect", pkg.to_str().expect("utf-8")]);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{}", stderr(&o));
    for expect in [
        "bounding box [0.00, 0.00, 0.00] to [48.00, 48.00, 48.00] mm",
        "group 'base': 225 nodes",
        "surface nodes (contact candidates): ",
        "instrument 'spatula-left': 30.00 x 16.00 x 2.00 mm",
        "at t = 0 centre [22.29, 24.00, 43.00] mm",
        "velocity [-2.500, 0.000, 0.000] mm/s",
    ] {
        assert!(text.contains(expect), "no '{expect}' in:\n{text}");
    }
}

#[test]
fn run_refuses_an_output_folder_it_did_not_write_unless_forced() {
    let dir = tempfile::tempdir().expect("dir");
    let out = dir.path().join("papers");
    std::fs::create_dir_all(&out).expect("dir");
    std::fs::write(out.join("notes.txt"), "mine").expect("write");
    let o = out.to_str().expect("utf-8");
    let refused = fissure(&["run", "demo-block", "--steps", "1", "--out", o]);
    let err = stderr(&refused);
    assert!(!refused.status.success() && err.contains("notes.txt") && err.contains("--force"), "{err}");
    assert!(!out.join("steps.csv").exists());
    let forced = fissure(&["run", "demo-block", "--steps", "1", "--out", o, "--force"]);
    assert!(forced.status.success(), "{}", stderr(&forced));
    // A folder holding only an earlier run's files is written again without --force.
    let again = fissure(&["run", "demo-block", "--steps", "1", "--vtu", "1", "--out", &format!("{o}/run")]);
    assert!(again.status.success(), "{}", stderr(&again));
    let again = fissure(&["run", "demo-block", "--steps", "1", "--out", &format!("{o}/run")]);
    assert!(again.status.success(), "{}", stderr(&again));
    let vtu = std::fs::read_to_string(out.join("run/frame_00001.vtu")).expect("frame");
    assert!(
        vtu.contains("positions and length arrays in m,") && vtu.contains("metres_per_length_unit"),
        "the VTU says its unit"
    );
}

#[test]
fn a_run_whose_step_fails_writes_what_it_has_and_exits_non_zero() {
    // Brain retraction with a Young's modulus of 1e165 Pa: finite, so it compiles, but once the
    // spatulas reach the banks (about step 15) the forces' squares overflow and the step refuses
    // its non-finite result.
    let dir = tempfile::tempdir().expect("dir");
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/brain-retraction.toml");
    let text = std::fs::read_to_string(base).expect("read");
    assert!(text.contains("young_modulus_pa = 1000.0"));
    let src = dir.path().join("stiff.toml");
    std::fs::write(&src, text.replace("young_modulus_pa = 1000.0", "young_modulus_pa = 1e165")).expect("write");
    let out = dir.path().join("out");
    let o = fissure(&["run", src.to_str().expect("utf-8"), "--steps", "60", "--out", out.to_str().expect("utf-8")]);
    let err = stderr(&o);
    assert!(!o.status.success(), "a failed step exited 0: {err}");
    assert!(err.contains("the run stopped after") && err.contains("(outputs written)"), "{err}");
    // The error names the source and the values a step overflows from.
    assert!(err.contains("stiff.toml (scene brain-retraction), whose largest values are"), "{err}");
    assert!(err.contains("young_modulus_pa 1e165"), "{err}");
    let csv = std::fs::read_to_string(out.join("steps.csv")).expect("the steps before the failure are written");
    let rows = csv.lines().count() - 1;
    assert!((1..60).contains(&rows), "{rows} rows");
    println!("{err}");
}

/// The small press with `[solver]` lines added and the Poisson ratio `nu`.
fn press_source(dir: &Path, solver: &str, nu: &str) -> std::path::PathBuf {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/small-press.toml");
    let text = std::fs::read_to_string(base).expect("read");
    assert!(text.contains("rel_tol = 1e-6") && text.contains("poisson_ratio = 0.4"));
    let text = text
        .replace("rel_tol = 1e-6", &format!("rel_tol = 1e-6\n{solver}"))
        .replace("poisson_ratio = 0.4", &format!("poisson_ratio = {nu}"));
    let path = dir.join("press.toml");
    std::fs::write(&path, text).expect("write");
    path
}

/// The energy column of a run's `steps.csv`: `(step, energy, bound)` where it was evaluated.
fn energies(csv: &str) -> Vec<(u64, f64, f64)> {
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no {name} column"));
    let (e, w) = (col("energy_j"), col("energy_bound_j"));
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[e] != "nan")
        .map(|f| (f[0].parse().expect("step"), f[e].parse().expect("energy"), f[w].parse().expect("bound")))
        .collect()
}

#[test]
fn a_run_whose_energy_grows_past_the_work_done_fails_after_writing_it() {
    let dir = tempfile::tempdir().expect("dir");
    let out = dir.path().join("out");
    let o = out.to_str().expect("utf-8");
    // As shipped: within the work done (a warning only for the elements the blade's three
    // nodes invert), the energy rated every 10 steps and at the last.
    let src = press_source(dir.path(), "", "0.4");
    let run = fissure(&["run", src.to_str().expect("utf-8"), "--steps", "45", "--out", o]);
    let text = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(text.contains("stability: ") && text.contains("(energy at most 0."), "{text}");
    assert!(!text.contains("UNSTABLE"), "{text}");
    let e = energies(&std::fs::read_to_string(out.join("steps.csv")).expect("csv"));
    assert_eq!(e.iter().map(|e| e.0).collect::<Vec<_>>(), [10, 20, 30, 40, 45]);
    assert!(e.iter().all(|&(_, en, w)| en > 0.0 && en <= w), "{e:?}");
    // Nearly incompressible, plain CG capped at 3 iterations: every step is left unconverged, and
    // the energy grows past what the spatula put in (about 3 times it by step 140).
    let src = press_source(dir.path(), "max_iter = 3\npreconditioner = \"none\"", "0.499");
    let run = fissure(&["run", src.to_str().expect("utf-8"), "--steps", "200", "--out", o]);
    let (text, err) = (String::from_utf8_lossy(&run.stdout).into_owned(), stderr(&run));
    assert!(!run.status.success(), "an unstable run exited 0: {text}");
    assert!(text.contains("stability: UNSTABLE: energy grew past the work done (max E / W "), "{text}");
    assert!(err.contains("small-press: unstable by step ") && err.contains("exceeds the work done"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let e = energies(&std::fs::read_to_string(out.join("steps.csv")).expect("the outputs are written first"));
    assert!(e.iter().any(|&(_, en, w)| en > 1.1 * w), "{e:?}");
    // Without the check the same run ends as before: counted unconverged, not judged.
    let run = fissure(&["run", src.to_str().expect("utf-8"), "--steps", "200", "--out", o, "--energy-every", "0"]);
    let text = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(text.contains("200 unconverged") && !text.contains("stability:"), "{text}");
    let csv = std::fs::read_to_string(out.join("steps.csv")).expect("csv");
    assert!(!csv.lines().next().expect("header").contains("energy_j"), "no energy column without the check");
}
