//! The samples in `capi/examples/` (C, Python with ctypes, C# on Mono) are built and run here
//! on the blunt-dissection package for 100 steps (fracture starts at step 41), and must print
//! the same instrument forces, contact nodes and removed elements as the runtime's own pipeline
//! on that package (what `fissure run` runs; `fissure_run.rs` checks the two agree) to
//! 1e-12 of the run's peak force. A run with the blade pushed 1 mm deeper must differ: the
//! samples really drive the instrument.
//!
//! A missing toolchain skips its test, or fails it with `FISSURE_REQUIRE_TOOLCHAINS=1`
//! (`.ci/run` installs them: gcc, python3, mono-mcs).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use fissure::pipeline::ScenePipeline;
use fissure::skip::{Requirement, missing};
use fissure::{BackendKind, package, scenes};

const STEPS: usize = 100;
const REL_TOL: f64 = 1e-12;

/// One printed line: step, instrument, force, contact nodes, removed elements so far.
#[derive(Clone, Debug, PartialEq)]
struct Row {
    step: u64,
    instrument: String,
    force_n: [f64; 3],
    contact_nodes: u64,
    removed_total: u64,
}

/// Where cargo put the `libfissure_capi` it built with these tests: `target/<profile>/deps`,
/// beside the test (`cargo test` does not copy it up to `target/<profile>`, where a `cargo build`
/// of an older source may have left another).
fn library_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test's path");
    let dir = exe.parent().expect("target/<profile>/deps/<test>").to_path_buf();
    let lib = dir.join(format!("{}fissure_capi{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX));
    assert!(lib.exists(), "{} is missing: cargo builds it with this crate's tests", lib.display());
    dir
}

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples")
}

/// The package and the reference rows, made once per test process.
fn fixture() -> &'static (tempfile::TempDir, PathBuf, Vec<Row>) {
    static FIXTURE: OnceLock<(tempfile::TempDir, PathBuf, Vec<Row>)> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temporary folder");
        let path = dir.path().join("blunt-dissection.fsp");
        let spec = scenes::built_in("blunt-dissection", 1.0).expect("a built-in scene").expect("it builds");
        package::write(&spec, &path).expect("write the package");
        // What `fissure run` does with a package: read it, build the pipeline, step.
        let spec = package::read(&path).expect("read the package back");
        let names: Vec<String> = spec.instruments.iter().map(|i| i.name.clone()).collect();
        let (mut scene, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("the scene builds");
        let mut rows = Vec::new();
        for _ in 0..STEPS {
            let r = scene.step().expect("the step");
            for name in &names {
                let g = r.step.reactions.iter().find(|g| &g.name == name).expect("a reaction per instrument");
                rows.push(Row {
                    step: r.step.step,
                    instrument: name.clone(),
                    force_n: g.force_n,
                    contact_nodes: r.contact.contact_nodes as u64,
                    removed_total: r.removed_total as u64,
                });
            }
        }
        (dir, path, rows)
    })
}

fn parse(what: &str, out: &str) -> Vec<Row> {
    let mut lines = out.lines();
    assert_eq!(
        lines.next(),
        Some("step,time_s,instrument,fx_n,fy_n,fz_n,contact_nodes,removed_total"),
        "{what}: the header"
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 8, "{what}: line '{l}'");
            let num = |s: &str| s.parse::<f64>().unwrap_or_else(|e| panic!("{what}: '{s}' in '{l}': {e}"));
            let int = |s: &str| s.parse::<u64>().unwrap_or_else(|e| panic!("{what}: '{s}' in '{l}': {e}"));
            Row {
                step: int(f[0]),
                instrument: f[2].to_string(),
                force_n: [num(f[3]), num(f[4]), num(f[5])],
                contact_nodes: int(f[6]),
                removed_total: int(f[7]),
            }
        })
        .collect()
}

/// The largest force difference over the run relative to the run's peak force, after checking
/// that the rows match one to one in everything else.
fn compare(what: &str, got: &[Row], want: &[Row]) -> f64 {
    assert_eq!(got.len(), want.len(), "{what}: rows");
    let peak = want.iter().flat_map(|r| r.force_n).fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(peak > 1e-3, "the reference's peak force {peak} N: the spatulas must press the tissue");
    let mut worst = 0.0f64;
    for (g, w) in got.iter().zip(want) {
        assert_eq!((g.step, &g.instrument), (w.step, &w.instrument), "{what}: row order");
        assert_eq!(
            (g.contact_nodes, g.removed_total),
            (w.contact_nodes, w.removed_total),
            "{what}: step {} contact nodes and removed elements",
            w.step
        );
        for k in 0..3 {
            worst = worst.max((g.force_n[k] - w.force_n[k]).abs() / peak);
        }
    }
    worst
}

/// Runs `cmd`, returning its standard output; panics with its standard error when it fails.
fn run(what: &str, cmd: &mut Command) -> String {
    let out = cmd.output().unwrap_or_else(|e| panic!("{what}: could not start {cmd:?}: {e}"));
    assert!(out.status.success(), "{what}: {cmd:?} failed: {}\n{}", out.status, String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).expect("UTF-8 output")
}

/// Whether `program` runs here (`args`: a harmless call such as `--version`).
fn available(program: &str, args: &[&str]) -> bool {
    Command::new(program).args(args).output().is_ok_and(|o| o.status.success())
}

fn check_sample(what: &str, zero: &str, pushed: &str) {
    let (_, _, want) = fixture();
    let got = parse(what, zero);
    let worst = compare(what, &got, want);
    assert!(
        worst <= REL_TOL,
        "{what}: force differs by {worst:.3e} of the peak from the runtime's (tolerance {REL_TOL:e})"
    );
    // Pushed 1 mm deeper, the last step's force is not the script's.
    let pushed = parse(&format!("{what}, offset 1 mm"), pushed);
    let (a, b) = (&pushed[pushed.len() - 2], &want[want.len() - 2]);
    let diff = (0..3).map(|k| (a.force_n[k] - b.force_n[k]).abs()).fold(0.0, f64::max);
    assert!(
        diff > 1e-4,
        "{what}: 1 mm deeper gave the same force ({:?} vs {:?} N): the pose was not used",
        a.force_n,
        b.force_n
    );
}

#[test]
fn c_sample_gives_the_runtimes_forces() {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    if !available(&cc, &["--version"]) {
        return missing(
            Requirement::Toolchain,
            "c_sample_gives_the_runtimes_forces",
            &format!("no C compiler ('{cc}')"),
        );
    }
    let (dir, pkg, _) = fixture();
    let lib = library_dir();
    let exe = dir.path().join("drive_spatula_c");
    let include = Path::new(env!("CARGO_MANIFEST_DIR")).join("include");
    run(
        "compile drive_spatula.c",
        Command::new(&cc)
            .args(["-std=c99", "-Wall", "-Wextra", "-Werror"])
            .arg(examples().join("c/drive_spatula.c"))
            .arg(format!("-I{}", include.display()))
            .arg(format!("-L{}", lib.display()))
            .arg("-lfissure_capi")
            .arg(format!("-Wl,-rpath,{}", lib.display()))
            .arg("-o")
            .arg(&exe),
    );
    // The loader's path first: cargo's own LD_LIBRARY_PATH for tests names target/<profile>,
    // where a `cargo build` may have left an older copy, and it outranks the executable's rpath.
    let c = |extra: &[&str]| {
        let mut c = Command::new(&exe);
        c.arg(pkg).arg(STEPS.to_string()).args(extra).env("LD_LIBRARY_PATH", &lib);
        c
    };
    let zero = run("C sample", &mut c(&[]));
    let pushed = run("C sample, 1 mm", &mut c(&["1"]));
    check_sample("C sample", &zero, &pushed);
}

#[test]
fn python_sample_gives_the_runtimes_forces() {
    if !available("python3", &["--version"]) {
        return missing(Requirement::Toolchain, "python_sample_gives_the_runtimes_forces", "no python3");
    }
    let (_, pkg, _) = fixture();
    let lib =
        library_dir().join(format!("{}fissure_capi{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX));
    let script = examples().join("python/drive_spatula.py");
    let python = |extra: &[&str]| {
        let mut c = Command::new("python3");
        c.arg(&script).arg(pkg).arg(STEPS.to_string()).args(extra).env("FISSURE_LIB", &lib);
        c
    };
    let zero = run("Python sample", &mut python(&[]));
    let pushed = run("Python sample, 1 mm", &mut python(&["1"]));
    check_sample("Python sample", &zero, &pushed);
}

#[test]
fn csharp_sample_gives_the_runtimes_forces() {
    if !available("mcs", &["--version"]) || !available("mono", &["--version"]) {
        return missing(
            Requirement::Toolchain,
            "csharp_sample_gives_the_runtimes_forces",
            "no Mono C# compiler and runtime (mcs, mono)",
        );
    }
    let (dir, pkg, _) = fixture();
    let lib = library_dir();
    let exe = dir.path().join("DriveSpatula.exe");
    run(
        "compile the C# sample",
        Command::new("mcs")
            .arg(format!("-out:{}", exe.display()))
            .arg(examples().join("csharp/Fissure.cs"))
            .arg(examples().join("csharp/DriveSpatula.cs")),
    );
    let mono = |extra: &[&str]| {
        let mut c = Command::new("mono");
        c.arg(&exe).arg(pkg).arg(STEPS.to_string()).args(extra).env("LD_LIBRARY_PATH", &lib);
        c
    };
    let zero = run("C# sample", &mut mono(&[]));
    let pushed = run("C# sample, 1 mm", &mut mono(&["1"]));
    check_sample("C# sample", &zero, &pushed);
}
