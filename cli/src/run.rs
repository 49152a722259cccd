//! `fissure run SCENE`: runs a scene and writes its per-step table (CSV, JSON) and, with
//! `--vtu`, one VTU file per frame and a `.pvd` collection for ParaView.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use fissure::backend::BackendError;
use fissure::output;
use fissure::pipeline::{ScenePipeline, SceneReport};
use fissure::report::stability::{RunCheck, Verdict};
use fissure::step::StepError;

/// Which scene and what to write.
#[derive(Args, Clone, Debug)]
pub struct RunArgs {
    /// A built-in scene (blunt-dissection, brain-retraction, demo-block), a scenario source
    /// (.toml) or a package (.fsp).
    pub scene: String,
    /// Steps to run.
    #[arg(long, default_value_t = 300)]
    pub steps: usize,
    /// Backend (the GPU falls back to the CPU, with a message, when no adapter exists).
    #[arg(long, value_enum, default_value_t = crate::args::Backend::Cpu)]
    pub backend: crate::args::Backend,
    /// Size scale of the built-in scene (1 = the paper's size).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Output folder for steps.csv / steps.json (and frames with --vtu).
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Write a VTU file every this many steps (0: none) and a .pvd collection.
    #[arg(long, default_value_t = 0)]
    pub vtu: usize,
    /// Length unit of the VTU files' positions and displacements (the unit is recorded in each).
    #[arg(long, value_enum, default_value_t = crate::args::VtuUnits::M)]
    pub vtu_units: crate::args::VtuUnits,
    /// CG relative tolerance (default: the scene's).
    #[arg(long)]
    pub tol: Option<f64>,
    /// Warm-start CG from the last velocity only (not extrapolated from the last two).
    #[arg(long)]
    pub no_extrapolate: bool,
    /// Preconditioner (default: the scene's).
    #[arg(long, value_enum)]
    pub preconditioner: Option<crate::args::Preconditioner>,
    /// Multigrid options over the scene's.
    #[command(flatten)]
    pub amg: crate::args::AmgArgs,
    /// GPU backend options over the scene's.
    #[command(flatten)]
    pub gpu: crate::args::GpuArgs,
    /// Print one line per step.
    #[arg(long)]
    pub verbose: bool,
    /// Write into `--out` even when it holds files that `run` does not write.
    #[arg(long)]
    pub force: bool,
    /// Exit with an error (after writing the outputs) when any step's solve did not converge.
    /// Without it an unconverged step is counted in the summary; a step that fails (non-finite
    /// values) or a non-finite force always ends the run with an error.
    #[arg(long)]
    pub strict: bool,
    /// Evaluate the tissue's energy every this many steps (and at the last) against the work
    /// the supports and instruments did on it, for the run's stability verdict (0: no check).
    /// An energy past the work done ends the run with an error, after writing the outputs.
    /// The work is summed every step from the positions (downloaded on the GPU, outside the
    /// step's timings).
    #[arg(long, default_value_t = 10)]
    pub energy_every: usize,
}

/// Whether `name` is a file `run` writes (so a folder holding only such files is an earlier run's).
fn written_by_run(name: &str) -> bool {
    matches!(name, "steps.csv" | "steps.json") || name.ends_with(".vtu") || name.ends_with(".pvd")
}

/// Refuses an output folder that holds something `command` did not write (`written_by` says
/// which names it writes) unless `force`: a typo in `--out` must not mix a command's files into
/// another folder or overwrite a `steps.csv` there.
pub fn check_out_folder(
    out: &std::path::Path,
    force: bool,
    command: &str,
    written_by: impl Fn(&str) -> bool,
) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(out) else {
        anyhow::ensure!(!out.exists(), "--out {}: exists and is not a folder", out.display());
        return Ok(());
    };
    if force {
        return Ok(());
    }
    let foreign: Vec<String> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !written_by(n))
        .take(3)
        .collect();
    anyhow::ensure!(
        foreign.is_empty(),
        "--out {}: the folder holds files `fissure {command}` does not write ({}): choose another folder, or pass --force to write there anyway",
        out.display(),
        foreign.join(", ")
    );
    Ok(())
}

/// A step's forces that are not finite (the step itself refuses non-finite positions).
fn non_finite_forces(r: &SceneReport) -> Vec<String> {
    r.step
        .reactions
        .iter()
        .filter(|g| !g.force_n.iter().chain(&g.torque_n_m).all(|x| x.is_finite()))
        .map(|g| format!("{} ({:?} N)", g.name, g.force_n))
        .collect()
}

pub fn run(args: RunArgs) -> Result<()> {
    anyhow::ensure!(args.steps >= 1, "--steps {}: nothing to run (expected at least 1 step)", args.steps);
    check_out_folder(&args.out, args.force, "run", written_by_run)?;
    let mut spec = crate::package_cmd::load_scene(&args.scene, args.scale)?;
    crate::package_cmd::print_warnings(&spec);
    if let Some(tol) = args.tol {
        spec.settings.rel_tol = tol;
    }
    if args.no_extrapolate {
        spec.settings.extrapolate = false;
    }
    if let Some(p) = args.preconditioner {
        spec.settings.preconditioner = p.into();
    }
    args.amg.apply(&mut spec.settings);
    args.gpu.apply(&mut spec.settings);
    // The command line's overrides get the check the scene's own values got.
    spec.settings.validate().context("the solver settings after the command line's options")?;
    let dt = spec.settings.dt_s;
    let extremes = extreme_values(&spec);
    let (nodes, tets) = (spec.model.num_nodes(), spec.model.num_tets());
    let (mut scene, fallback) = ScenePipeline::new(spec, args.backend.into())?;
    if let Some(msg) = fallback {
        eprintln!("{msg}");
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating output folder {}", args.out.display()))?;
    println!(
        "{}: {nodes} nodes, {tets} tets, {} instruments, fracture stage {}, dt {} ms, {} steps, {}",
        scene.name,
        scene.contact.as_ref().map_or(0, |c| c.instruments.len()),
        if scene.has_fracture() { "on" } else { "absent" },
        // Plain for any sensible step, in exponent form past (1e300 s wrote 300 digits).
        if (1e-3..1e6).contains(&(dt * 1e3)) { format!("{}", dt * 1e3) } else { format!("{:e}", dt * 1e3) },
        args.steps,
        scene.backend().describe()
    );
    if let Some(t) = scene.prepared_ms() {
        println!("multigrid hierarchy set up at load for the first step: {t:.1} ms");
    }
    let mut reports: Vec<SceneReport> = Vec::with_capacity(args.steps);
    let mut frames: Vec<(f64, String)> = Vec::new();
    let mut first_removal = None;
    let mut check = (args.energy_every > 0).then(|| RunCheck::new(&scene, args.energy_every));
    // A step that fails ends the loop; what the run has is written first, then the error.
    let mut failure: Option<anyhow::Error> = None;
    for k in 0..args.steps {
        let r = match scene.step() {
            Ok(r) => r,
            Err(e) => {
                if let Some(c) = check.as_mut() {
                    c.fail_next(e.to_string());
                }
                // A step of non-finite values names the step itself; the scene's source and the
                // values a step overflows from are what a designer needs besides.
                let overflow = matches!(e, BackendError::Step(StepError::NonFinite(_)));
                failure = Some(if overflow {
                    anyhow::Error::new(e)
                        .context(format!("{} (scene {}), whose largest values are {extremes}", args.scene, scene.name))
                } else {
                    anyhow::Error::new(e).context(format!("{} step {}", scene.name, k + 1))
                });
                break;
            }
        };
        let bad = non_finite_forces(&r);
        if !bad.is_empty() {
            failure = Some(anyhow::anyhow!("{} step {}: non-finite force on {}", scene.name, k + 1, bad.join(", ")));
        }
        if let Some(c) = check.as_mut()
            && !c.record(&scene, &r)
            && failure.is_none()
        {
            let why = c.first_failure().map_or("non-finite values", |f| f.1.as_str());
            failure = Some(anyhow::anyhow!("{} step {}: {why}", scene.name, k + 1));
        }
        if r.removed_elements > 0 && first_removal.is_none() {
            first_removal = Some(r.step.step);
        }
        if args.verbose {
            let forces: Vec<String> = r
                .step
                .reactions
                .iter()
                .filter(|g| g.name.starts_with("spatula"))
                .map(|g| format!("{} {:+.3e} {:+.3e} {:+.3e}", g.name, g.force_n[0], g.force_n[1], g.force_n[2]))
                .collect();
            println!(
                "step {:>4} {:>7.2} ms {:>4} it res {:.1e}{} contact {:>4} removed {:>3} (total {:>4}) {}",
                r.step.step,
                r.phases.total_ms,
                r.step.cg.iterations,
                r.step.cg.rel_residual,
                if r.step.cg.converged { "" } else { " UNCONVERGED" },
                r.contact.contact_nodes,
                r.removed_elements,
                r.removed_total,
                forces.join("  ")
            );
        }
        if args.vtu > 0 && (k + 1) % args.vtu == 0 {
            let name = format!("frame_{:05}.vtu", k + 1);
            let x = scene.positions()?;
            let model = scene.backend().model();
            let region: Vec<i32> = model.mesh.region.iter().map(|&r| i32::from(r)).collect();
            let ratios = scene.stress_ratios()?;
            let active = scene.active();
            let rest = model.rest_flat();
            let disp: Vec<f64> = x.iter().zip(&rest).map(|(a, b)| a - b).collect();
            let element: Vec<i32> = (0..model.num_tets()).map(|e| e as i32).collect();
            // The stress in pascals where a threshold makes the ratio meaningful; NaN (not
            // computed) in regions that never break.
            let stress_pa: Option<Vec<f64>> = ratios.as_ref().map(|r| {
                r.iter()
                    .zip(&model.mesh.region)
                    .map(|(q, &g)| model.materials[g as usize].fracture_threshold_pa.map_or(f64::NAN, |t| q * t))
                    .collect()
            });
            let mut cells: Vec<(&str, output::CellValues)> =
                vec![("region", output::CellValues::I32(&region)), ("element", output::CellValues::I32(&element))];
            if let (Some(r), Some(pa)) = (&ratios, &stress_pa) {
                cells.push(("max_principal_stress_over_threshold", output::CellValues::F64(r)));
                cells.push(("max_principal_stress_pa", output::CellValues::F64(pa)));
            }
            let points = [output::PointArray { name: "displacement", values: &disp, components: 3, length: true }];
            output::write_vtu(
                &args.out.join(&name),
                &x,
                &model.mesh.tets,
                Some(&active),
                &cells,
                &points,
                args.vtu_units.into(),
            )?;
            frames.push((r.step.time_s, name));
        }
        reports.push(r);
        if failure.is_some() {
            break;
        }
    }
    if reports.is_empty() {
        return Err(failure.unwrap_or_else(|| anyhow::anyhow!("no step ran")));
    }
    let steps: Vec<_> = reports.iter().map(|r| r.step.clone()).collect();
    let column = |f: &dyn Fn(&SceneReport) -> usize| reports.iter().map(|r| f(r) as f64).collect::<Vec<_>>();
    let mut named: Vec<(String, Vec<f64>)> = vec![
        ("contact_nodes".into(), column(&|r| r.contact.contact_nodes)),
        ("captured".into(), column(&|r| r.contact.captured)),
        ("released".into(), column(&|r| r.contact.released)),
        ("contact_resolves".into(), column(&|r| r.contact.resolves)),
    ];
    // Per instrument: where chatter or sliding shows.
    let names: Vec<String> =
        scene.contact.as_ref().map_or(Vec::new(), |c| c.instruments.iter().map(|i| i.name.clone()).collect());
    for (i, name) in names.iter().enumerate() {
        let per = |f: fn(&fissure::contact::InstrumentCounts) -> usize| {
            column(&|r: &SceneReport| r.contact.per_instrument.get(i).map_or(0, f))
        };
        named.push((format!("{name}_contact_nodes"), per(|c| c.contact_nodes)));
        named.push((format!("{name}_captured"), per(|c| c.captured)));
        named.push((format!("{name}_swept"), per(|c| c.swept)));
        named.push((format!("{name}_released"), per(|c| c.released)));
        named.push((format!("{name}_sliding"), per(|c| c.sliding)));
        let real = |f: fn(&fissure::contact::InstrumentCounts) -> f64| {
            reports.iter().map(|r| r.contact.per_instrument.get(i).map_or(0.0, f)).collect::<Vec<_>>()
        };
        named.push((format!("{name}_capture_depth_m"), real(|c| c.capture_depth_m)));
        named.push((format!("{name}_tangential_fraction"), real(|c| c.tangential_fraction)));
    }
    let scene_ms = |f: fn(&fissure::pipeline::ScenePhases) -> f64| reports.iter().map(|r| f(&r.phases)).collect();
    named.extend([
        ("contact_ms".into(), scene_ms(|p| p.contact_ms)),
        ("resolve_ms".into(), scene_ms(|p| p.resolve_ms)),
        ("fracture_ms".into(), scene_ms(|p| p.fracture_ms)),
        ("scene_total_ms".into(), scene_ms(|p| p.total_ms)),
    ]);
    named.extend([
        ("removed_elements".into(), column(&|r| r.removed_elements)),
        ("avoidance_removed".into(), column(&|r| r.avoidance_removed)),
        ("avoidance_protected".into(), column(&|r| r.avoidance_protected)),
        ("removed_total".into(), column(&|r| r.removed_total)),
        ("orphan_nodes".into(), column(&|r| r.orphan_nodes)),
    ]);
    if scene.backend().kind() == fissure::backend::BackendKind::Gpu {
        let moved = |f: fn(&fissure::step::Transfers) -> u64| column(&|r| f(&r.transfers) as usize);
        named.extend([
            ("host_waits".into(), moved(|t| t.host_waits)),
            ("submissions".into(), moved(|t| t.submissions)),
            ("bytes_down".into(), moved(|t| t.bytes_down)),
            ("bytes_up".into(), moved(|t| t.bytes_up)),
        ]);
    }
    let stability = check.map(|mut c| {
        c.evaluate_last(&scene);
        // Per step: the energy and its bound where they were evaluated (NaN elsewhere).
        let (mut energy, mut bound) = (vec![f64::NAN; reports.len()], vec![f64::NAN; reports.len()]);
        for &(step, e, w) in c.energies() {
            if let Some(k) = reports.iter().position(|r| r.step.step == step) {
                (energy[k], bound[k]) = (e, w);
            }
        }
        named.push(("energy_j".into(), energy));
        named.push(("energy_bound_j".into(), bound));
        c.finish(scene.name.clone(), "as it is".into(), args.steps)
    });
    let extra: Vec<(&str, Vec<f64>)> = named.iter().map(|(n, v)| (n.as_str(), v.clone())).collect();
    output::write_steps_csv(&args.out.join("steps.csv"), &steps, &extra)?;
    output::write_steps_json(&args.out.join("steps.json"), &steps, &extra)?;
    if !frames.is_empty() {
        let entries: Vec<(f64, &str)> = frames.iter().map(|(t, n)| (*t, n.as_str())).collect();
        output::write_pvd(&args.out.join(format!("{}.pvd", scene.name)), &entries)?;
    }
    // What a caller of the scene step waits for: the implicit step and the contact and
    // fracture stages around it.
    let mut ms: Vec<f64> = reports.iter().map(|r| r.phases.total_ms).collect();
    ms.sort_by(f64::total_cmp);
    let mut implicit: Vec<f64> = steps.iter().map(|s| s.phases.total_ms).collect();
    implicit.sort_by(f64::total_cmp);
    let unconverged = steps.iter().filter(|s| !s.cg.converged).count();
    let floor_limited = steps.iter().filter(|s| s.cg.floor_limited).count();
    let peak = reports.iter().max_by_key(|r| r.removed_elements);
    println!(
        "summary: median {:.2} ms/step, max {:.2} ms (the implicit step: median {:.2}, max {:.2}), {} unconverged, {} stopped by the residual floor above the tolerance, {} removed in all, first removal at step {}, peak {} removed at step {}",
        ms[ms.len() / 2],
        ms[ms.len() - 1],
        implicit[implicit.len() / 2],
        implicit[implicit.len() - 1],
        unconverged,
        floor_limited,
        reports.last().map_or(0, |r| r.removed_total),
        first_removal.map_or("none".to_string(), |s| s.to_string()),
        peak.map_or(0, |r| r.removed_elements),
        peak.map_or(0, |r| r.step.step)
    );
    let median = |f: &dyn Fn(&fissure::step::StepReport) -> f64| {
        let mut v: Vec<f64> = steps.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let rebuilds = |k: fissure::step::PrecondRebuild| steps.iter().filter(|s| s.precond_rebuild == k).count();
    println!(
        "phases (median ms): element {:.2}, assembly {:.2}, boundary {:.2} (preconditioner setup {:.2}), solve {:.2} (preconditioner apply {:.2}); CG iterations median {} max {}; {:?} preconditioner: {} set up, {} refreshed, {} updated for removed elements",
        median(&|s| s.phases.element_ms),
        median(&|s| s.phases.assembly_ms),
        median(&|s| s.phases.boundary_ms),
        median(&|s| s.phases.precond_setup_ms),
        median(&|s| s.phases.solve_ms),
        median(&|s| s.phases.precond_apply_ms),
        median(&|s| s.cg.iterations as f64),
        steps.iter().map(|s| s.cg.iterations).max().unwrap_or(0),
        {
            let (b, kind) = (scene.backend(), scene.backend().settings().preconditioner);
            match b.kind() {
                fissure::backend::BackendKind::Cpu => kind.for_cpu(b.model().num_nodes(), b.model().can_fracture()),
                fissure::backend::BackendKind::Gpu => kind.for_gpu(),
            }
        },
        rebuilds(fissure::step::PrecondRebuild::Setup),
        rebuilds(fissure::step::PrecondRebuild::Refreshed),
        rebuilds(fissure::step::PrecondRebuild::Updated),
    );
    let stage = |f: fn(&fissure::pipeline::ScenePhases) -> f64| {
        let mut v: Vec<f64> = reports.iter().map(|r| f(&r.phases)).collect();
        v.sort_by(f64::total_cmp);
        format!("{:.2} / {:.2}", v[v.len() / 2], v[v.len() - 1])
    };
    println!(
        "scene stages around the implicit step (median / max ms): contact {}, release re-solves {}, fracture {}",
        stage(|p| p.contact_ms),
        stage(|p| p.resolve_ms),
        stage(|p| p.fracture_ms)
    );
    if scene.backend().kind() == fissure::backend::BackendKind::Gpu {
        let per_step = |f: fn(&fissure::step::Transfers) -> u64| {
            let mut v: Vec<u64> = reports.iter().map(|r| f(&r.transfers)).collect();
            v.sort_unstable();
            (v[v.len() / 2], v[v.len() - 1])
        };
        let (waits, downs, ups) = (per_step(|t| t.host_waits), per_step(|t| t.bytes_down), per_step(|t| t.bytes_up));
        println!(
            "host and GPU per step (median / max): {} / {} host waits, {} / {} submissions, {} / {} bytes down, {} / {} bytes up",
            waits.0,
            waits.1,
            per_step(|t| t.submissions).0,
            per_step(|t| t.submissions).1,
            downs.0,
            downs.1,
            ups.0,
            ups.1
        );
    }
    if let Some(st) = &stability {
        let ratio = if st.max_energy_ratio == f64::MAX {
            "energy with no positive work done to bound it".to_string()
        } else if !st.work_j.iter().any(|&w| w > 0.0) {
            let top = st.energy_j.iter().copied().fold(0.0, f64::max);
            format!("no work done on the tissue, energy at most {top:.3e} J")
        } else {
            format!("energy at most {:.3} of the work done on the tissue", st.max_energy_ratio)
        };
        println!(
            "stability: {}{} ({ratio}, evaluated at {} steps)",
            st.verdict,
            if st.reasons.is_empty() { String::new() } else { format!(": {}", st.reasons.join("; ")) },
            st.energy_j.len(),
        );
    }
    for g in reports.last().map(|r| r.step.reactions.clone()).unwrap_or_default() {
        println!(
            "  final force on {}: ({:+.4e}, {:+.4e}, {:+.4e}) N",
            g.name, g.force_n[0], g.force_n[1], g.force_n[2]
        );
    }
    println!("wrote {}", args.out.join("steps.csv").display());
    if let Some(e) = failure {
        return Err(e.context(format!(
            "the run stopped after {} of {} steps (outputs written)",
            reports.len(),
            args.steps
        )));
    }
    if let Some(st) = &stability
        && st.verdict == Verdict::Unstable
    {
        let (step, why) = st.first_failure.clone().unwrap_or((0, st.reasons.join("; ")));
        anyhow::bail!(
            "{}: unstable by step {step}: {why} (outputs written; energy and its bound in steps.csv as energy_j and energy_bound_j)",
            scene.name
        );
    }
    if args.strict && unconverged > 0 {
        anyhow::bail!(
            "--strict: {unconverged} of {} steps did not converge to the tolerance {:e} (see steps.csv)",
            steps.len(),
            scene.backend().settings().rel_tol
        );
    }
    Ok(())
}

/// The scene's values a step's overflow comes from, as a phrase: the time step, the largest
/// Young's modulus and density, the gravity and damping, and the fastest prescribed speed (a
/// step of non-finite values names none of them; `dt_s = 1e300` passes every check of its own).
fn extreme_values(spec: &fissure::scene::SceneSpec) -> String {
    let s = &spec.settings;
    let most = |v: &mut dyn Iterator<Item = f64>| v.fold(0.0f64, |m, x| m.max(x.abs()));
    let m = &spec.model.materials;
    let norm = |v: [f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let speed = most(
        &mut spec
            .groups
            .iter()
            .filter_map(|g| match g.motion {
                fissure::Motion::Translate { velocity_m_per_s } => Some(norm(velocity_m_per_s)),
                _ => None,
            })
            .chain(spec.instruments.iter().filter_map(|i| match &i.motion {
                fissure::contact::InstrumentMotion::Velocity { velocity_m_per_s, .. } => Some(norm(*velocity_m_per_s)),
                _ => None,
            })),
    );
    format!(
        "solver.dt_s {:e} s, young_modulus_pa {:e}, density_kg_per_m3 {:e}, gravity {:e} m/s^2, rayleigh_mass {:e} and rayleigh_stiffness {:e}, prescribed speeds up to {:e} m/s",
        s.dt_s,
        most(&mut m.iter().map(|m| m.young_modulus_pa)),
        most(&mut m.iter().map(|m| m.density_kg_per_m3)),
        s.gravity_m_per_s2.map_or(0.0, norm),
        s.rayleigh_mass,
        s.rayleigh_stiffness,
        speed
    )
}
