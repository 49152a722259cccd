//! The C ABI runs a package to the forces `fissure run` writes: the package is compiled and run
//! by the command line, then stepped through the ABI's functions with each instrument driven
//! live to its scripted pose (as the C, Python and C# samples do). The instrument forces agree
//! to 1e-12 of the run's peak at every step; the samples are checked against the same pipeline
//! in `samples.rs`.
//!
//! The command line is the `fissure` binary cargo built beside this test (`cargo test
//! --workspace` builds it for the command line's own tests); a missing one fails the test.

use std::ffi::CString;
use std::process::Command;
use std::ptr;

use fissure_capi::*;

const STEPS: usize = 60;

/// `target/<profile>/fissure`.
fn fissure_binary() -> std::path::PathBuf {
    let exe = std::env::current_exe().expect("the test's path");
    let dir = exe.parent().and_then(std::path::Path::parent).expect("target/<profile>/deps/<test>");
    let bin = dir.join(format!("fissure{}", std::env::consts::EXE_SUFFIX));
    assert!(
        bin.exists(),
        "{} is missing: run the workspace's tests (cargo test --release --workspace), which build it",
        bin.display()
    );
    bin
}

fn run(args: &[&str]) {
    let o = Command::new(fissure_binary()).args(args).output().expect("fissure runs");
    assert!(o.status.success(), "fissure {args:?}: {}\n{}", o.status, String::from_utf8_lossy(&o.stderr));
}

#[test]
fn the_c_abi_gives_the_forces_fissure_run_writes() {
    let dir = tempfile::tempdir().expect("dir");
    let pkg = dir.path().join("blunt.fsp");
    let out = dir.path().join("run");
    let (pkg_s, out_s) = (pkg.to_str().expect("utf-8"), out.to_str().expect("utf-8"));
    run(&["compile", "blunt-dissection", "-o", pkg_s]);
    run(&["run", pkg_s, "--steps", &STEPS.to_string(), "--out", out_s]);
    let csv = std::fs::read_to_string(out.join("steps.csv")).expect("steps.csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap_or(f64::NAN)).collect()).collect();
    assert_eq!(rows.len(), STEPS);

    let c = CString::new(pkg_s).expect("no NUL");
    let mut scene = ptr::null_mut();
    let mut info = FissureSceneInfo::default();
    // SAFETY: valid pointers; the scene is freed at the end.
    unsafe {
        assert_eq!(fissure_open(c.as_ptr(), FISSURE_BACKEND_CPU, &mut scene), FissureStatus::FissureOk);
        assert_eq!(fissure_info(scene, &mut info), FissureStatus::FissureOk);
    }
    let names: Vec<String> = (0..info.num_instruments)
        .map(|i| {
            let mut p = ptr::null();
            // SAFETY: a live scene; the name lives as long as it.
            unsafe {
                assert_eq!(fissure_instrument_name(scene, i, &mut p), FissureStatus::FissureOk);
                std::ffi::CStr::from_ptr(p).to_string_lossy().into_owned()
            }
        })
        .collect();
    assert_eq!(names, ["spatula-left", "spatula-right"]);
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    let peak =
        rows.iter().flat_map(|r| names.iter().map(|n| r[column(&format!("{n}_fx_n"))].abs())).fold(0.0, f64::max);
    assert!(peak > 1e-3, "the spatulas press the tissue (peak {peak} N)");
    let mut worst = 0.0f64;
    for row in &rows {
        let mut report = FissureStepReport::default();
        // SAFETY: a live scene and valid pointers.
        unsafe {
            for i in 0..info.num_instruments {
                let mut pose = FissurePose::default();
                assert_eq!(
                    fissure_scripted_pose(scene, i, info.time_s + info.dt_s, &mut pose),
                    FissureStatus::FissureOk
                );
                assert_eq!(fissure_set_instrument_pose(scene, i, &pose), FissureStatus::FissureOk);
            }
            assert_eq!(fissure_step(scene, &mut report), FissureStatus::FissureOk);
        }
        info.time_s = report.time_s;
        assert_eq!(report.step as f64, row[column("step")]);
        assert_eq!(report.cg_iterations as f64, row[column("cg_iterations")], "step {}", report.step);
        for (i, n) in names.iter().enumerate() {
            let mut w = FissureWrench::default();
            // SAFETY: as above.
            unsafe { assert_eq!(fissure_instrument_wrench(scene, i as u64, &mut w), FissureStatus::FissureOk) };
            for (k, axis) in ["fx_n", "fy_n", "fz_n"].iter().enumerate() {
                worst = worst.max((w.force_n[k] - row[column(&format!("{n}_{axis}"))]).abs() / peak);
            }
        }
    }
    // SAFETY: freed once.
    unsafe { fissure_free(scene) };
    assert!(worst <= 1e-12, "the ABI's forces differ from fissure run's by {worst:.3e} of the peak");
}
