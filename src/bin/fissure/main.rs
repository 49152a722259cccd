//! The `fissure` command line: `demo` (the built-in default scene), `bench` (the paper's cube
//! benchmark with bandwidth bounds), `accuracy` (error against run time).

mod accuracy;
mod bench;
mod stats;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use fissure::backend::{BackendKind, Runner};
use fissure::scenes;

#[derive(Parser)]
#[command(name = "fissure", version, about = "Corotational FEM for neurosurgery training cases")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the built-in default scene headless and print a per-step table and a summary.
    Demo {
        /// Steps to run.
        #[arg(long, default_value_t = 50)]
        steps: usize,
        /// Backend (the GPU falls back to the CPU, with a message, when no adapter exists).
        #[arg(long, value_enum, default_value_t = BackendKind::Cpu)]
        backend: BackendKind,
    },
    /// The paper's cube benchmark: per-phase medians, 1 thread and all threads, both boundary
    /// paths, with each phase's time as a multiple of its memory-bandwidth bound.
    Bench(bench::BenchArgs),
    /// Error against run time on the 15x15x21-node cube under dynamic compression.
    Accuracy(accuracy::AccuracyArgs),
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Demo { steps, backend } => demo(steps, backend),
        Command::Bench(args) => bench::run(args),
        Command::Accuracy(args) => accuracy::run(args),
    }
}

fn demo(steps: usize, backend: BackendKind) -> Result<()> {
    let sim = scenes::demo_block().context("building the demo scene")?;
    let dt_ms = sim.settings.dt_s * 1e3;
    let (mut runner, fallback) = Runner::new(sim, backend);
    if let Some(msg) = fallback {
        eprintln!("{msg}");
    }
    println!(
        "demo: tissue block {} nodes, {} tets, base fixed, plate pressing at 5 mm/s, dt {dt_ms} ms, {}",
        runner.model().num_nodes(),
        runner.model().num_tets(),
        runner.describe()
    );
    println!(
        "{:>5} {:>8} {:>8} {:>5} {:>10} {:>9} {:>11} {:>9} {:>5}",
        "step", "t [s]", "ms", "iters", "residual", "conv", "plate Fz[N]", "max u[mm]", "inv"
    );
    let mut times = Vec::new();
    let mut unconverged = 0;
    let mut last = None;
    for _ in 0..steps {
        let r = runner.step().context("demo step")?;
        times.push(r.phases.total_ms);
        unconverged += usize::from(!r.cg.converged);
        let fz = r.reactions.iter().find(|g| g.name == "plate").map_or(0.0, |g| g.force_n[2]);
        println!(
            "{:>5} {:>8.3} {:>8.2} {:>5} {:>10.2e} {:>9} {:>11.4e} {:>9.3} {:>5}",
            r.step,
            r.time_s,
            r.phases.total_ms,
            r.cg.iterations,
            r.cg.rel_residual,
            if r.cg.converged { "yes" } else { "NO" },
            fz,
            r.max_displacement_m * 1e3,
            r.inverted_elements
        );
        last = Some(r);
    }
    let last = last.context("no steps run")?;
    println!(
        "summary: {} steps, median {:.2} ms/step, max {:.2} ms, {} unconverged, final plate force {:?} N, base force {:?} N",
        steps,
        stats::median(&times),
        times.iter().copied().fold(0.0, f64::max),
        unconverged,
        last.reactions.iter().find(|g| g.name == "plate").map(|g| g.force_n),
        last.reactions.iter().find(|g| g.name == "base").map(|g| g.force_n),
    );
    Ok(())
}
