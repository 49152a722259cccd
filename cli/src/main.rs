//! The `fissure` command line: `demo` (the built-in default scene), `bench` (the paper's cube
//! benchmark with bandwidth bounds), `accuracy` (error against run time), `haptics` (the
//! 1 kHz force loop with a device).

mod accuracy;
mod args;
mod bench;
mod haptics_cmd;
mod mesher;
mod package_cmd;
mod plots;
mod report_cmd;
mod run;
mod stats;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use fissure::pipeline::ScenePipeline;
use fissure::scenes;

#[derive(Parser)]
#[command(name = "fissure", version, about = "Corotational FEM for neurosurgery training cases")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the built-in default scene (blunt dissection) headless and print a per-step table and
    /// a summary.
    Demo {
        /// Steps to run.
        #[arg(long, default_value_t = 100)]
        steps: usize,
        /// Backend (the GPU falls back to the CPU, with a message, when no adapter exists).
        #[arg(long, value_enum, default_value_t = args::Backend::Cpu)]
        backend: args::Backend,
    },
    /// The paper's cube benchmark: per-phase medians, 1 thread and all threads, both boundary
    /// paths, with each phase's time as a multiple of its memory-bandwidth bound.
    Bench(bench::BenchArgs),
    /// Error against run time on the 15x15x21-node cube under dynamic compression.
    Accuracy(accuracy::AccuracyArgs),
    /// Error against run time for a scene: a reference run, a sweep of the solver settings,
    /// plots, report.md / report.json and the recommended setting; `--stability` adds the stiff
    /// and extreme variants, `--apply` writes the recommendation into the scenario or package.
    Report(report_cmd::ReportArgs),
    /// Run a scene (built-in name, scenario .toml or package .fsp) and write its per-step
    /// CSV/JSON (and VTU frames with --vtu).
    Run(run::RunArgs),
    /// Physics and the 1 kHz haptic loop together with a scripted or network (UDP) device;
    /// writes the loop's force log next to the physics-rate forces.
    Haptics(haptics_cmd::HapticsArgs),
    /// Compile a scenario source (or built-in scene) into a package.
    Compile(package_cmd::CompileArgs),
    /// Check and mesh a surface file (OBJ, STL, PLY, GIfTI) and report the mesh's quality.
    Mesh(mesher::MeshArgs),
    /// Print what a package holds.
    Inspect {
        /// The package.
        package: std::path::PathBuf,
    },
    /// Check a package: header, schema, checksums, index ranges.
    Validate {
        /// The package.
        package: std::path::PathBuf,
    },
}

fn main() -> std::process::ExitCode {
    // Rust ignores SIGPIPE, so a write to a closed pipe (`fissure inspect X | head`) is an error
    // that `println!` turns into a panic. Restore the default action: the process ends quietly,
    // as other command-line tools do.
    #[cfg(unix)]
    // SAFETY: setting a signal's action to its default before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    match run_command(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // The chain of causes, without a backtrace: the message names the file and the part.
            eprintln!("error: {}", causes(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes, `: `-separated as `{e:#}` writes them, leaving out a cause whose
/// text the message already holds: the libraries' typed errors write their source's text into
/// their own message and also return it as `source()`.
fn causes(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let cause = cause.to_string();
        if !text.contains(&cause) {
            text = format!("{text}: {cause}");
        }
    }
    text
}

fn run_command(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo { steps, backend } => demo(steps, backend),
        Command::Bench(args) => bench::run(args),
        Command::Accuracy(args) => accuracy::run(args),
        Command::Report(args) => report_cmd::run(args),
        Command::Run(args) => run::run(args),
        Command::Haptics(args) => haptics_cmd::run(args),
        Command::Compile(args) => package_cmd::compile(args),
        Command::Mesh(args) => mesher::run(args),
        Command::Inspect { package } => package_cmd::inspect(&package),
        Command::Validate { package } => package_cmd::validate(&package),
    }
}

fn demo(steps: usize, backend: args::Backend) -> Result<()> {
    anyhow::ensure!(steps >= 1, "--steps {steps}: nothing to run (expected at least 1 step)");
    let spec = scenes::blunt_dissection(1.0).context("building the blunt-dissection scene")?;
    let dt_ms = spec.settings.dt_s * 1e3;
    let tol = spec.settings.rel_tol;
    let (mut scene, fallback) = ScenePipeline::new(spec, backend.into())?;
    if let Some(msg) = fallback {
        eprintln!("{msg}");
    }
    println!(
        "demo: blunt dissection, {} nodes, {} tets, base fixed, two spatula tips opening at 5 mm/s in a fissure of connective tissue, dt {dt_ms} ms, CG tol {tol:e}, {}",
        scene.backend().model().num_nodes(),
        scene.backend().model().num_tets(),
        scene.backend().describe()
    );
    println!(
        "{:>5} {:>7} {:>8} {:>5} {:>9} {:>5} {:>7} {:>7} {:>12} {:>12} {:>5}",
        "step", "t [s]", "ms", "iters", "residual", "conv", "contact", "removed", "left Fx[N]", "right Fx[N]", "inv"
    );
    let mut times = Vec::new();
    let mut unconverged = 0;
    let mut first_removal = None;
    let mut last = None;
    for _ in 0..steps {
        let r = scene.step().context("demo step")?;
        times.push(r.phases.total_ms);
        unconverged += usize::from(!r.step.cg.converged);
        if r.removed_elements > 0 && first_removal.is_none() {
            first_removal = Some(r.step.step);
        }
        let fx = |name: &str| r.step.reactions.iter().find(|g| g.name == name).map_or(0.0, |g| g.force_n[0]);
        println!(
            "{:>5} {:>7.3} {:>8.2} {:>5} {:>9.2e} {:>5} {:>7} {:>7} {:>12.4e} {:>12.4e} {:>5}",
            r.step.step,
            r.step.time_s,
            r.phases.total_ms,
            r.step.cg.iterations,
            r.step.cg.rel_residual,
            if r.step.cg.converged { "yes" } else { "NO" },
            r.contact.contact_nodes,
            r.removed_elements,
            fx("spatula-left"),
            fx("spatula-right"),
            r.step.inverted_elements
        );
        last = Some(r);
    }
    let last = last.context("no steps run")?;
    println!(
        "summary: {} steps, median {:.2} ms/step, max {:.2} ms, {} unconverged, {} elements removed (first at step {}), final spatula forces {:?} N",
        steps,
        stats::median(&times),
        times.iter().copied().fold(0.0, f64::max),
        unconverged,
        last.removed_total,
        first_removal.map_or("none".into(), |s| s.to_string()),
        last.step.reactions.iter().filter(|g| g.name.starts_with("spatula")).map(|g| g.force_n).collect::<Vec<_>>(),
    );
    Ok(())
}
