//! The per-scene report ([`fissure::report`]): its errors are the ones an independent comparison
//! of two runs gives, the recommendation is the fastest setting within the budget, the Pareto
//! marks are the non-dominated runs; the stability check's energy bound holds on a contact scene
//! (it counts the sliding contact nodes' springs), its push variant is the push it says; a
//! package records the summary and refuses a wrong one.

use std::sync::atomic::AtomicBool;

use fissure::BackendKind;
use fissure::package;
use fissure::pipeline::ScenePipeline;
use fissure::report::stability::{self, ENERGY_SLACK, Verdict};
use fissure::report::{self, ReportOptions, ReportSummary, RunStatus};
use fissure::scene::SceneSpec;
use fissure::scenes;

fn demo_block() -> SceneSpec {
    scenes::built_in("demo-block", 1.0).expect("built in").expect("builds")
}

/// Positions and plate force of `spec` over `steps` steps.
fn trajectory(spec: SceneSpec, steps: usize) -> (Vec<Vec<f64>>, Vec<[f64; 3]>) {
    let (mut p, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("scene");
    let mut xs = Vec::new();
    let mut fs = Vec::new();
    for _ in 0..steps {
        let r = p.step().expect("step");
        xs.push(p.positions().expect("x").into_owned());
        fs.push(r.step.reactions.iter().find(|g| g.name == "plate").expect("plate").force_n);
    }
    (xs, fs)
}

#[test]
fn the_report_errors_are_an_independent_comparison_and_the_recommendation_is_the_fastest_within_budget() {
    let spec = demo_block();
    let steps = 10;
    let options = ReportOptions { steps, quick: true, ..ReportOptions::default() };
    let r = report::run(&spec, &options, &|_| {}, &AtomicBool::new(false)).expect("report");
    assert_eq!(r.runs[0].config.settings, spec.settings, "the scene's own setting comes first");
    assert_eq!(r.force_groups, vec!["plate".to_string()]);
    assert_eq!(r.reference.displacement_error, 0.0);
    assert_eq!(r.time_s.len(), steps);

    // The loosest tolerance's errors, recomputed here from two runs of the scene.
    let loose =
        r.runs.iter().find(|x| x.config.knob == "tolerance" && x.config.settings.rel_tol == 1e-2).expect("1e-2");
    let (xr, fr) = trajectory(SceneSpec { settings: r.reference.config.settings, ..spec.clone() }, steps);
    let (xl, fl) = trajectory(SceneSpec { settings: loose.config.settings, ..spec.clone() }, steps);
    let rest = spec.model.rest_flat();
    let n = rest.len() / 3;
    let node_max = |a: &[f64], b: &[f64]| {
        (0..n).map(|i| (0..3).map(|k| (a[3 * i + k] - b[3 * i + k]).powi(2)).sum::<f64>().sqrt()).fold(0.0, f64::max)
    };
    let largest = xr.iter().map(|x| node_max(x, &rest)).fold(0.0, f64::max);
    let du = xr.iter().zip(&xl).map(|(a, b)| node_max(a, b)).fold(0.0, f64::max) / largest;
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let peak = fr.iter().map(|&f| norm(f)).fold(0.0, f64::max);
    let df = fr.iter().zip(&fl).map(|(a, b)| norm([a[0] - b[0], a[1] - b[1], a[2] - b[2]])).fold(0.0, f64::max) / peak;
    println!(
        "tol 1e-2: displacement error {du:.4e} (report {:.4e}), force {df:.4e} (report {:.4e})",
        loose.displacement_error, loose.force_error
    );
    assert!((loose.displacement_error - du).abs() <= 1e-9 * du, "{} vs {du}", loose.displacement_error);
    assert!((loose.force_error - df).abs() <= 1e-9 * df, "{} vs {df}", loose.force_error);
    assert!((r.peak_force_n[0] - peak).abs() <= 1e-12 * peak);
    // The scene's own tolerance is 1e-6 (its row is the scene setting's).
    let tight = &r.runs[0];
    assert_eq!(tight.config.settings.rel_tol, 1e-6);
    assert!(
        loose.displacement_error > 10.0 * tight.displacement_error,
        "{} vs {}",
        loose.displacement_error,
        tight.displacement_error
    );

    // The time step knob runs the same simulated time and is compared at the same instants.
    let dt2 = r.runs.iter().find(|x| x.config.knob == "time step").expect("dt x2");
    assert_eq!(dt2.steps, steps / 2);
    assert_eq!(dt2.force_n.len(), steps / 2);
    assert!(dt2.displacement_error > tight.displacement_error, "a longer step has a time-discretisation error");

    // The recommendation is the fastest within every budget.
    let within: Vec<_> = r.runs.iter().filter(|x| x.within_budget).collect();
    assert!(!within.is_empty());
    let best = r.recommended_run().expect("recommended");
    assert!(best.within_budget);
    assert!(within.iter().all(|x| x.median_step_ms >= best.median_step_ms));
    for x in &r.runs {
        let b = &r.budget;
        let fits =
            x.status == RunStatus::Completed && x.displacement_error <= b.displacement && x.force_error <= b.force;
        assert_eq!(x.within_budget, fits, "{}", x.config.label);
    }
    // Pareto: a marked run is beaten by none in both time and error; an unmarked one is.
    let done: Vec<_> = r.runs.iter().filter(|x| x.status == RunStatus::Completed).collect();
    for x in &done {
        let dominated = done.iter().any(|y| {
            y.median_step_ms <= x.median_step_ms
                && y.worst_error() <= x.worst_error()
                && (y.median_step_ms < x.median_step_ms || y.worst_error() < x.worst_error())
        });
        assert_eq!(x.pareto, !dominated, "{}", x.config.label);
    }

    // The summary a package records is the scene setting's run.
    let s = ReportSummary::of(&r, &spec.settings, None).expect("summary");
    assert_eq!(s.displacement_error, r.runs[0].displacement_error);
    assert!(s.lines().iter().any(|l| l.contains("stability: not checked")));
}

#[test]
fn a_cancelled_report_stops_with_cancelled() {
    let e =
        report::run(&demo_block(), &ReportOptions::default(), &|_| {}, &AtomicBool::new(true)).expect_err("cancelled");
    assert!(matches!(e, report::ReportError::Cancelled), "{e}");
    let e = report::run(
        &demo_block(),
        &ReportOptions { steps: 0, ..ReportOptions::default() },
        &|_| {},
        &AtomicBool::new(false),
    )
    .expect_err("0 steps");
    assert!(e.to_string().contains("steps 0"), "{e}");
}

#[test]
fn the_stability_variants_of_the_block_are_the_changes_they_name() {
    let spec = demo_block();
    let steps = 8;
    let vs = stability::variants(&spec, steps);
    let names: Vec<&str> = vs.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "scene",
            "stiffness x0.1",
            "stiffness x10",
            "stiffness x1000",
            "Poisson 0.45",
            "Poisson 0.49",
            "Poisson 0.499",
            "time step x0.25",
            "time step x5",
            "speed x10",
            "push to 50%",
            "heavy fracture"
        ]
    );
    let get = |name: &str| vs.iter().find(|v| v.name == name).expect(name).run.as_ref();
    let (stiff, _) = get("stiffness x1000").expect("applies");
    assert_eq!(stiff.model.materials[0].young_modulus_pa, 1000.0 * spec.model.materials[0].young_modulus_pa);
    assert!(
        (stiff.model.stiffness_scale / spec.model.stiffness_scale - 1000.0).abs() < 1e-9,
        "the precompute follows the material"
    );
    let (small_dt, n) = get("time step x0.25").expect("applies");
    assert_eq!((small_dt.settings.dt_s, *n), (0.25 * spec.settings.dt_s, 4 * steps));
    let (big_dt, n) = get("time step x5").expect("applies");
    assert_eq!((big_dt.settings.dt_s, *n), (5.0 * spec.settings.dt_s, 2));
    assert!(get("heavy fracture").is_err(), "the block has no fracture threshold");
    // The push moves the plate half of the block's height over the run.
    let (push, _) = get("push to 50%").expect("applies");
    let plate = push.groups.iter().find(|g| g.name == "plate").expect("plate");
    let fissure::Motion::Translate { velocity_m_per_s: v } = plate.motion else { panic!("{:?}", plate.motion) };
    let (lo, hi) = spec.model.mesh.bounds();
    let travel = v.iter().map(|c| c * c).sum::<f64>().sqrt() * steps as f64 * spec.settings.dt_s;
    assert!((travel - 0.5 * (hi[2] - lo[2])).abs() < 1e-12, "travel {travel} m, height {} m", hi[2] - lo[2]);

    let results = stability::check(&spec, steps, BackendKind::Cpu, &|_| {}, &AtomicBool::new(false)).expect("check");
    for r in &results {
        println!("{:<16} {:<15} E/W {:.4} {:?}", r.name, r.verdict.to_string(), r.max_energy_ratio, r.reasons);
        if r.name == "heavy fracture" {
            assert_eq!(r.verdict, Verdict::NotApplicable);
            continue;
        }
        assert!(r.finite && r.energy_bounded, "{}: {:?}", r.name, r.reasons);
        assert_ne!(r.verdict, Verdict::Unstable, "{}", r.name);
        assert!(
            r.max_energy_ratio > 0.0 && r.max_energy_ratio <= 1.0 + ENERGY_SLACK,
            "{}: {}",
            r.name,
            r.max_energy_ratio
        );
        assert_eq!(r.steps_run, r.steps);
    }
}

#[test]
fn the_energy_of_a_contact_scene_is_bounded_by_the_instruments_work() {
    // The spatulas meet the fissure walls after ~14 steps; their sliding contact nodes' springs do
    // work that the bound must count (without them the energy is 300x the counted work).
    let spec = scenes::blunt_dissection(1.0).expect("scene");
    let v = stability::variants(&spec, 30).into_iter().next().expect("the scene itself");
    let r = stability::check_variant(v, BackendKind::Cpu, &AtomicBool::new(false)).expect("runs");
    let work = r.work_j.last().copied().unwrap_or(0.0);
    println!("blunt dissection, 30 steps: E/W {:.4}, work {work:.3e} J, {:?}", r.max_energy_ratio, r.reasons);
    assert!(work > 1e-7, "the spatulas did work on the tissue ({work:e} J)");
    assert!(r.energy_bounded, "{:?}", r.first_failure);
    assert!(r.max_energy_ratio <= 1.0 + ENERGY_SLACK, "{}", r.max_energy_ratio);
}

#[test]
fn a_package_records_the_summary_and_refuses_a_wrong_one() {
    let spec = demo_block();
    let options = ReportOptions { steps: 4, quick: true, ..ReportOptions::default() };
    let r = report::run(&spec, &options, &|_| {}, &AtomicBool::new(false)).expect("report");
    let summary = ReportSummary::of(&r, &spec.settings, None).expect("summary");
    let tmp = tempfile::tempdir().expect("tmp");
    let path = tmp.path().join("block.fsp");
    package::write_with_report(&spec, Some(&summary), &path).expect("write");
    let bytes = std::fs::read(&path).expect("read");
    let m = package::manifest(&bytes, "block.fsp").expect("manifest");
    assert_eq!(m.schema, package::SCHEMA_VERSION);
    assert_eq!(m.report.as_ref(), Some(&summary));
    package::read(&path).expect("the package loads");

    // Measured at other settings than the package's: refused, nothing written.
    let other = tmp.path().join("other.fsp");
    let loose = fissure::StepSettings { rel_tol: 1e-2, ..spec.settings };
    let wrong = ReportSummary { settings: loose, ..summary.clone() };
    let e = package::write_with_report(&spec, Some(&wrong), &other).expect_err("other settings");
    assert!(e.to_string().contains("other solver settings"), "{e}");
    assert!(!other.exists());

    // A summary in a schema-2 package, or a NaN error in it, is refused on load.
    let rewrite = |edit: &dyn Fn(&mut serde_json::Value), schema: u32| {
        let len = u64::from_le_bytes(bytes[16..24].try_into().expect("8")) as usize;
        let mut v: serde_json::Value = serde_json::from_slice(&bytes[24..24 + len]).expect("json");
        edit(&mut v);
        v["schema"] = schema.into();
        if schema < package::BOUNDARY_SCHEMA {
            // Older schemas have no boundary arrays (their bytes stay, unlisted).
            let arrays = v["arrays"].as_array_mut().expect("arrays");
            arrays.retain(|a| !a["name"].as_str().is_some_and(|n| n.starts_with("boundary.")));
        }
        let mut json = serde_json::to_vec(&v).expect("json");
        // Same length keeps the array offsets: pad with spaces (or fail the test if longer).
        assert!(json.len() <= len, "the edit grew the manifest");
        json.resize(len, b' ');
        let mut out = bytes.clone();
        out[8..12].copy_from_slice(&schema.to_le_bytes());
        out[12..16].copy_from_slice(&crc32fast_hash(&json).to_le_bytes());
        out[24..24 + len].copy_from_slice(&json);
        out
    };
    let old = rewrite(&|_| {}, 2);
    let e = package::from_bytes(&old, "old.fsp").expect_err("schema 2 with a report");
    assert!(e.to_string().contains("schema 2 does not have"), "{e}");
    let nan = rewrite(&|v| v["report"]["force_error"] = serde_json::json!(-1.0), 3);
    let e = package::from_bytes(&nan, "nan.fsp").expect_err("negative error");
    assert!(e.to_string().contains("force_error"), "{e}");
    let ok = rewrite(&|_| {}, 3);
    package::from_bytes(&ok, "ok.fsp").expect("the same manifest rewritten loads");
    // A schema-2 package (no report) still reads.
    let old_plain = rewrite(&|v| v.as_object_mut().map(|o| o.remove("report")).map(drop).unwrap_or(()), 2);
    let spec2 = package::from_bytes(&old_plain, "plain.fsp").expect("schema 2 without a report reads");
    assert_eq!(spec2.model.mesh, spec.model.mesh);
}

/// CRC-32 (IEEE), bitwise: the header's checksum, computed here without the crate the core uses.
fn crc32fast_hash(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
        }
    }
    !crc
}

#[cfg(feature = "gpu")]
#[test]
fn the_gpu_rows_are_measured_against_the_f64_reference() {
    if let Err(e) = fissure::backend::gpu::GpuContext::new() {
        let what = format!("no adapter ({e})");
        fissure::skip::missing(fissure::skip::Requirement::GpuAdapter, "report GPU rows", &what);
        return;
    }
    let spec = demo_block();
    let options = ReportOptions { steps: 6, quick: true, gpu: true, ..ReportOptions::default() };
    let r = report::run(&spec, &options, &|_| {}, &AtomicBool::new(false)).expect("report with GPU rows");
    let gpu: Vec<_> = r.runs.iter().filter(|x| x.config.backend == BackendKind::Gpu).collect();
    assert_eq!(gpu.len(), 2, "tolerances 1e-3 and 1e-4");
    assert!(r.gpu.as_deref().is_some_and(|d| d.starts_with("gpu")), "{:?}", r.gpu);
    for x in &gpu {
        println!("{}: displacement {:.3e}, force {:.3e}", x.config.label, x.displacement_error, x.force_error);
        assert_eq!(x.status, RunStatus::Completed);
        // f32 with CG tolerance 1e-3..1e-4: well inside 1% of the f64 reference, and not zero.
        assert!(x.displacement_error > 0.0 && x.displacement_error < 1e-2, "{}", x.displacement_error);
        assert!(x.force_error < 1e-2, "{}", x.force_error);
    }
}
