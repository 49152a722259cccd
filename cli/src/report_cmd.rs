//! `fissure report SCENE --out DIR`: error against run time for a scene, with its plots, a table
//! (`report.md`, `report.json`) and the recommended setting; `--stability` adds the stiff and
//! extreme variants; `--apply` writes the recommendation into the scenario's `[solver]` (a
//! `.toml`) or rewrites the package with it and the report's summary (a `.fsp`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result};
use clap::Args;

use fissure::BackendKind;
use fissure::package;
use fissure::report::stability::{self, VariantResult, Verdict};
use fissure::report::{self, Budget, Report, ReportOptions, ReportSummary, RunStatus};
use fissure::step::StepSettings;

/// What to measure and where to write it.
#[derive(Args, Clone, Debug)]
pub struct ReportArgs {
    /// A built-in scene (blunt-dissection, brain-retraction, demo-block), a scenario source
    /// (.toml) or a package (.fsp).
    pub scene: String,
    /// Output folder (report.md, report.json, the plots as SVG and PNG).
    #[arg(long, default_value = "report")]
    pub out: PathBuf,
    /// The short sweep (about a dozen settings) over fewer steps.
    #[arg(long)]
    pub quick: bool,
    /// Reference steps (default 100, or 40 with --quick).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Also run the stability variants (stiffness, Poisson, time step, speed, push, fracture).
    #[arg(long)]
    pub stability: bool,
    /// Also run the GPU backend (f32); an error when no adapter can be opened.
    #[arg(long)]
    pub gpu: bool,
    /// Force error budget, relative to each instrument's peak force.
    #[arg(long, default_value_t = 0.01)]
    pub force_budget: f64,
    /// Displacement error budget, relative to the largest displacement.
    #[arg(long, default_value_t = 0.01)]
    pub displacement_budget: f64,
    /// Write the recommended setting into the scenario's `[solver]` (.toml), or rewrite the
    /// package with it and the report's summary (.fsp).
    #[arg(long)]
    pub apply: bool,
    /// With a package and without --apply: record the summary at the package's own settings.
    #[arg(long)]
    pub record: bool,
    /// Size scale of a built-in scene.
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Write into `--out` even when it holds files that `report` does not write.
    #[arg(long)]
    pub force: bool,
}

fn written_by_report(name: &str) -> bool {
    matches!(name, "report.md" | "report.json" | "stability.json")
        || name.ends_with(".svg") && !name.contains('/')
        || name.ends_with(".png") && !name.contains('/')
}

pub fn run(args: ReportArgs) -> Result<()> {
    let steps = args.steps.unwrap_or(if args.quick { 40 } else { 100 });
    anyhow::ensure!(steps >= 1, "--steps {steps}: nothing to measure (expected at least 1 step)");
    for (name, v) in [("--force-budget", args.force_budget), ("--displacement-budget", args.displacement_budget)] {
        anyhow::ensure!(v.is_finite() && v > 0.0, "{name} {v}: expected a relative error > 0 (0.01 is 1%)");
    }
    let is_package = args.scene.ends_with(".fsp");
    let is_source = args.scene.ends_with(".toml");
    anyhow::ensure!(
        !args.apply || is_package || is_source,
        "--apply: '{}' is a built-in scene; apply needs a scenario source (.toml) or a package (.fsp)",
        args.scene
    );
    anyhow::ensure!(!args.record || is_package, "--record: only a package (.fsp) records a summary");
    crate::run::check_out_folder(&args.out, args.force, "report", written_by_report)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let spec = crate::package_cmd::load_scene(&args.scene, args.scale)?;
    crate::package_cmd::print_warnings(&spec);
    let options = ReportOptions {
        steps,
        quick: args.quick,
        gpu: args.gpu,
        budget: Budget { force: args.force_budget, displacement: args.displacement_budget, ..Budget::default() },
        confirm_rounds: args_rounds(&args),
    };
    let cancel = AtomicBool::new(false);
    let bar = indicatif::ProgressBar::new(1);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
            .map(|s| s.progress_chars("=> "))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let progress = |p: report::Progress| {
        bar.set_length(p.total as u64);
        bar.set_position(p.done as u64);
        bar.set_message(p.label);
    };
    let t = std::time::Instant::now();
    let report = report::run(&spec, &options, &progress, &cancel)?;
    let sweep_s = t.elapsed().as_secs_f64();
    // The stability variants run at the settings the package will have: the recommendation
    // with --apply, else the scene's own.
    let measured = if args.apply {
        report.recommended_run().map(|r| r.config.settings).with_context(|| {
            format!(
                "--apply: no setting is within the budget (force {}%, displacement {}%); nothing written",
                100.0 * options.budget.force,
                100.0 * options.budget.displacement
            )
        })?
    } else {
        spec.settings
    };
    let variants = if args.stability {
        bar.set_position(0);
        let at = fissure::scene::SceneSpec { settings: measured, ..spec.clone() };
        Some(stability::check(&at, steps, BackendKind::Cpu, &progress, &cancel)?)
    } else {
        None
    };
    bar.finish_and_clear();
    let total_s = t.elapsed().as_secs_f64();
    let plots = crate::plots::write_all(&report, &args.out)?;
    let md = markdown(&report, variants.as_deref(), &label_of(&report, &measured), &args, sweep_s, total_s);
    fissure::io::write_atomic(&args.out.join("report.md"), md.as_bytes())?;
    let json = serde_json::json!({ "report": &report, "stability": &variants, "sweep_s": sweep_s, "total_s": total_s });
    fissure::io::write_atomic(&args.out.join("report.json"), serde_json::to_string_pretty(&json)?.as_bytes())?;
    print_table(&report, variants.as_deref());
    println!(
        "wrote report.md, report.json and {} plots into {} ({:.1} s for the sweep, {:.1} s in all)",
        plots.len(),
        args.out.display(),
        sweep_s,
        total_s
    );
    let stab = variants.as_deref().map(|v| (&measured, v));
    if args.apply {
        let label = label_of(&report, &measured);
        if is_source {
            apply_to_source(Path::new(&args.scene), &measured)?;
            println!("applied to {}: [solver] {label}", args.scene);
        } else {
            let summary = ReportSummary::of(&report, &measured, stab).context("the recommended run's summary")?;
            let mut spec = spec;
            spec.settings = measured;
            package::write_with_report(&spec, Some(&summary), Path::new(&args.scene))?;
            println!("rewrote {} with [solver] {label} and the report's summary", args.scene);
        }
    } else if args.record {
        let summary = ReportSummary::of(&report, &spec.settings, stab).context("the scene setting's summary")?;
        package::write_with_report(&spec, Some(&summary), Path::new(&args.scene))?;
        println!("recorded the report's summary in {}", args.scene);
    }
    Ok(())
}

/// The label of the run with `settings`.
fn label_of(report: &Report, settings: &StepSettings) -> String {
    report.runs.iter().find(|r| &r.config.settings == settings).map_or_else(String::new, |r| r.config.label.clone())
}

/// Rewrites the scenario source's `[solver]` table with `settings`, keeping the rest of the file
/// (comments, order) as it is; written to a temporary file, then renamed.
fn apply_to_source(path: &Path, settings: &StepSettings) -> Result<()> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut doc: toml_edit::DocumentMut =
        text.parse().with_context(|| format!("{}: not TOML the editor can rewrite", path.display()))?;
    let new: toml_edit::DocumentMut =
        toml::to_string(settings).context("the settings as TOML")?.parse().context("the settings as TOML")?;
    let solver = doc.entry("solver").or_insert(toml_edit::table());
    let table = solver.as_table_mut().with_context(|| format!("{}: `solver` is not a table", path.display()))?;
    for (key, value) in new.as_table().iter() {
        table.insert(key, value.clone());
    }
    let out = doc.to_string();
    // The result must still compile to the same scene with the new settings.
    let check = fissure::scenario::ScenarioSource::parse(&out, &path.display().to_string())
        .context("the rewritten source does not parse (nothing written)")?;
    anyhow::ensure!(check.solver == *settings, "{}: the rewritten [solver] does not read back", path.display());
    Ok(fissure::io::write_atomic(path, out.as_bytes())?)
}

fn args_rounds(args: &ReportArgs) -> usize {
    if args.quick { 1 } else { 2 }
}

/// A relative error in percent, with three significant digits (`0` when exactly zero).
fn pct(v: f64) -> String {
    let p = 100.0 * v;
    if v == 0.0 {
        "0".into()
    } else if p.abs() < 0.01 {
        format!("{p:.2e}%")
    } else {
        format!("{p:.3}%")
    }
}

fn status(r: &report::RunResult) -> String {
    match &r.status {
        RunStatus::Completed => String::new(),
        RunStatus::Failed { step, message } => format!("failed at step {step}: {message}"),
    }
}

fn markdown(
    report: &Report,
    variants: Option<&[VariantResult]>,
    stability_at: &str,
    args: &ReportArgs,
    sweep_s: f64,
    total_s: f64,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Report: {}\n", report.scene);
    let _ = writeln!(
        s,
        "{} nodes, {} tetrahedra, {} steps of {} ms; measured by {} on {}; the sweep took {:.1} s ({:.1} s in all).\n",
        report.nodes,
        report.tets,
        report.steps,
        report.dt_s * 1e3,
        report.measured_by,
        report.cpu,
        sweep_s,
        total_s
    );
    let _ = writeln!(
        s,
        "Reference run: `{}` (median {:.2} ms per step, {} unconverged steps, {} elements removed). Errors are the maximum over \
         the run: displacement relative to the largest reference displacement ({:.3} mm), force relative to each \
         instrument's peak reference force ({}), the worst instrument counted; (RMS) is the root-mean-square \
         over the nodes at the worst instant, small beside the maximum when a few nodes carry the error (a contact \
         node captured in one run only, a weakly attached piece of the mesh). Budget: force {}%, displacement {}%, \
         fracture within {}% of the elements removed and one step of the first removal.\n",
        report.reference.config.label,
        report.reference.median_step_ms,
        report.reference.unconverged_steps,
        report.reference.removed_elements,
        report.max_displacement_m * 1e3,
        report
            .force_groups
            .iter()
            .zip(&report.peak_force_n)
            .map(|(g, f)| format!("{g} {f:.4e} N"))
            .collect::<Vec<_>>()
            .join(", "),
        100.0 * report.budget.force,
        100.0 * report.budget.displacement,
        100.0 * report.budget.fracture
    );
    match report.recommended_run() {
        Some(r) => {
            let d = report.scene_setting();
            let _ = writeln!(
                s,
                "**Recommended:** `{}`: {:.2} ms per step median ({:.2}x the scene setting's {:.2} ms), force error {}, \
                 displacement error {} (scene setting: {}, {}).\n",
                r.config.label,
                r.median_step_ms,
                r.median_step_ms / d.median_step_ms.max(1e-12),
                d.median_step_ms,
                pct(r.force_error),
                pct(r.displacement_error),
                pct(d.force_error),
                pct(d.displacement_error)
            );
            let _ = writeln!(s, "`fissure report {} --apply` writes it into the scenario's `[solver]`.\n", args.scene);
        }
        None => {
            let _ = writeln!(s, "**No setting is within the budget.** Loosen the budget or refine the settings.\n");
        }
    }
    let _ = writeln!(s, "![error against ms per step](error_vs_time.svg)\n");
    let _ = writeln!(s, "![force over time](force.svg)\n");
    let _ = writeln!(s, "![iterations and ms per step](solver.svg)\n");
    let _ = writeln!(
        s,
        "ms/step is the median over the run; the scene's setting and the fastest within the budget were run again \
         ({} more round(s), interleaved) and show the median of their rounds' medians (timed: rounds). The time step rows are compared \
         with the reference at the scene's time step, so their error includes the time discretisation's.\n",
        args_rounds(args)
    );
    let _ = writeln!(
        s,
        "| setting | knob | ms/step (median) | timed | max ms | iterations (mean / max) | unconverged | displacement error | (RMS) | worst node | force error | removed | first removal | Pareto | in budget | |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---|---|---|");
    for (i, r) in report.runs.iter().enumerate() {
        let mark = if Some(i) == report.recommended { " **(recommended)**" } else { "" };
        let _ = writeln!(
            s,
            "| `{}`{mark} | {} | {:.2} | {} | {:.2} | {:.1} / {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.config.label,
            r.config.knob,
            r.median_step_ms,
            r.round_medians_ms.len(),
            r.max_step_ms,
            r.mean_iterations,
            r.max_iterations,
            r.unconverged_steps,
            pct(r.displacement_error),
            pct(r.displacement_rms_error),
            r.worst_node.map_or("-".into(), |w| format!(
                "{} at {:.2} s ({:.2e} mm)",
                w.node,
                w.time_s,
                w.error_m * 1e3
            )),
            pct(r.force_error),
            r.removed_elements,
            r.first_removal_s.map_or("-".into(), |t| format!("{t:.2} s")),
            if r.pareto { "yes" } else { "" },
            if r.within_budget { "yes" } else { "no" },
            status(r)
        );
    }
    if let Some(v) = variants {
        let _ = writeln!(s, "\n## Stability\n");
        let _ = writeln!(s, "At `{stability_at}`, on the CPU.\n");
        let _ = writeln!(
            s,
            "Energy bound: `E_t <= E_0 + W_t` plus {}% of the run's largest bound (the corotational energy against the \
             linearised one the scheme's bound holds for).\n",
            100.0 * stability::ENERGY_SLACK
        );
        let _ = writeln!(
            s,
            "| variant | change | verdict | steps | finite | max E/W | max inverted | unconverged | max iterations | first failure | median ms | why |"
        );
        let _ = writeln!(s, "|---|---|---|---:|---|---:|---:|---:|---:|---|---:|---|");
        for r in v {
            let _ = writeln!(
                s,
                "| {} | {} | **{}** | {} / {} | {} | {:.3} | {} | {} | {} | {} | {:.2} | {} |",
                r.name,
                r.change,
                r.verdict,
                r.steps_run,
                r.steps,
                if r.finite { "yes" } else { "NO" },
                r.max_energy_ratio,
                r.max_inverted,
                r.unconverged_steps,
                r.max_iterations,
                r.first_failure.as_ref().map_or("-".into(), |(k, m)| format!("step {k}: {m}")),
                r.median_step_ms,
                r.reasons.join("; ")
            );
        }
    }
    s
}

fn print_table(report: &Report, variants: Option<&[VariantResult]>) {
    println!(
        "report: {} ({} nodes, {} tets), {} steps, reference {:.2} ms/step; budget force {}%, displacement {}%",
        report.scene,
        report.nodes,
        report.tets,
        report.steps,
        report.reference.median_step_ms,
        100.0 * report.budget.force,
        100.0 * report.budget.displacement
    );
    println!("{:<58} {:>9} {:>7} {:>10} {:>10} {:>7} {:>6}", "setting", "ms/step", "iters", "du", "dF", "removed", "");
    for (i, r) in report.runs.iter().enumerate() {
        println!(
            "{:<58} {:>9.2} {:>7.1} {:>10} {:>10} {:>7} {}{}{} {}",
            r.config.label,
            r.median_step_ms,
            r.mean_iterations,
            pct(r.displacement_error),
            pct(r.force_error),
            r.removed_elements,
            if r.pareto { "P" } else { " " },
            if r.within_budget { "B" } else { " " },
            if Some(i) == report.recommended { " <- recommended" } else { "" },
            status(r)
        );
    }
    println!("P: on the Pareto front; B: within the budget");
    if let Some(v) = variants {
        for r in v {
            let why = if r.reasons.is_empty() { String::new() } else { format!(" ({})", r.reasons.join("; ")) };
            println!("stability {:<16} {:<15}{why}", r.name, r.verdict.to_string());
        }
        let unstable = v.iter().filter(|r| r.verdict == Verdict::Unstable).count();
        if unstable > 0 {
            println!("{unstable} variant(s) UNSTABLE");
        }
    }
}
