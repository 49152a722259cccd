//! `fissure accuracy`: error of displacement and reaction force against run time.
//!
//! The reference is the same scene solved with CG to a relative tolerance of 1e-12. Each
//! configuration (tolerance x warm start x preconditioner x boundary path) runs the same steps;
//! at every step the displacement error `max_i |x_i - x_ref,i| / max_i |x_ref,i - X_i|` and the
//! reaction error `|F_top - F_top,ref| / |F_top,ref|` are taken, and the table shows their
//! maximum over the run with the median step time and mean CG iterations.

use anyhow::{Context, Result};
use clap::Args;
use serde::Serialize;

use fissure::backend::{self, BackendKind};
use fissure::scenes::CubeProblem;
use fissure::solve::PreconditionerKind;
use fissure::step::{BoundaryPath, StepSettings};

use crate::stats::median;

/// What to sweep.
#[derive(Args, Clone, Debug)]
pub struct AccuracyArgs {
    /// Box grid nodes along x, y, z (in a 48 mm cube).
    #[arg(long, value_delimiter = ',', default_value = "15,15,21")]
    pub nodes: Vec<usize>,
    /// Steps per run.
    #[arg(long, default_value_t = 50)]
    pub steps: usize,
    /// CG tolerances to try.
    #[arg(long, value_delimiter = ',', default_value = "1e-2,1e-3,1e-4,1e-5,1e-6,1e-7,1e-8,1e-9,1e-10")]
    pub tols: Vec<f64>,
    /// Preconditioners to try.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "none,jacobi,block-jacobi,amg")]
    pub preconditioners: Vec<crate::args::Preconditioner>,
    /// Boundary paths to try.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "projected,rearranged")]
    pub paths: Vec<crate::args::Path>,
    /// CG iteration cap.
    #[arg(long, default_value_t = 2000)]
    pub max_iter: usize,
    /// Also run the GPU backend (f32, projected path) against the same f64 reference, for
    /// these tolerances (what f32 can reach).
    #[arg(long)]
    pub gpu: bool,
    /// Tolerances of the GPU rows.
    #[arg(long, value_delimiter = ',', default_value = "1e-2,1e-3,1e-4,1e-5,1e-6,1e-7")]
    pub gpu_tols: Vec<f64>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Row {
    backend: BackendKind,
    tol: f64,
    warm_start: bool,
    preconditioner: PreconditionerKind,
    path: BoundaryPath,
    median_step_ms: f64,
    mean_iterations: f64,
    max_displacement_error: f64,
    final_displacement_error: f64,
    max_force_error: f64,
    unconverged_steps: usize,
}

struct Trajectory {
    x: Vec<Vec<f64>>,
    force: Vec<f64>,
    step_ms: Vec<f64>,
    iterations: Vec<usize>,
    unconverged: usize,
}

fn simulate(problem: &CubeProblem, settings: StepSettings, steps: usize, backend: BackendKind) -> Result<Trajectory> {
    let (mut runner, fallback) = backend::from_simulator(problem.build(settings)?, backend, None);
    if let Some(msg) = fallback {
        anyhow::bail!("{msg}");
    }
    let mut t =
        Trajectory { x: Vec::new(), force: Vec::new(), step_ms: Vec::new(), iterations: Vec::new(), unconverged: 0 };
    for _ in 0..steps {
        let r = runner.step()?;
        t.x.push(runner.positions()?.into_owned());
        t.force.push(r.reactions.iter().find(|g| g.name == "top").map_or(0.0, |g| g.force_n[2]));
        t.step_ms.push(r.phases.total_ms);
        t.iterations.push(r.cg.iterations);
        t.unconverged += usize::from(!r.cg.converged);
    }
    Ok(t)
}

pub fn run(args: AccuracyArgs) -> Result<()> {
    if args.nodes.len() != 3 {
        anyhow::bail!("--nodes {:?}: expected three counts NX,NY,NZ", args.nodes);
    }
    let problem = CubeProblem { nodes: [args.nodes[0], args.nodes[1], args.nodes[2]], ..CubeProblem::default() };
    let base = StepSettings::default();
    let reference_settings = StepSettings {
        rel_tol: 1e-12,
        max_iter: 20_000,
        preconditioner: PreconditionerKind::BlockJacobi,
        boundary: BoundaryPath::Projected,
        ..base
    };
    let reference = simulate(&problem, reference_settings, args.steps, BackendKind::Cpu).context("reference run")?;
    let rest: Vec<f64> =
        fissure::mesh::generate::box_grid(problem.nodes, [problem.side_m; 3]).rest.iter().flatten().copied().collect();
    if !args.json {
        println!(
            "fissure accuracy: {}x{}x{} nodes ({} nodes), 48 mm cube, top pushed 5 mm/s, dt 20 ms, {} steps; reference: CG tol 1e-12, {} unconverged steps",
            problem.nodes[0],
            problem.nodes[1],
            problem.nodes[2],
            rest.len() / 3,
            args.steps,
            reference.unconverged
        );
        println!(
            "{:>7} {:>5} {:>12} {:>10} | {:>8} {:>7} | {:>10} {:>10} {:>10} | {:>6}",
            "tol", "warm", "precond", "path", "ms/step", "iters", "max du", "final du", "max dF", "unconv"
        );
    }
    let mut configs = Vec::new();
    for &path in &args.paths {
        for &pre in &args.preconditioners {
            for warm in [true, false] {
                for &tol in &args.tols {
                    configs.push((BackendKind::Cpu, path.into(), pre.into(), warm, tol));
                }
            }
        }
    }
    if args.gpu {
        for &pre in &args.preconditioners {
            for warm in [true, false] {
                for &tol in &args.gpu_tols {
                    configs.push((BackendKind::Gpu, BoundaryPath::Projected, pre.into(), warm, tol));
                }
            }
        }
    }
    let mut rows = Vec::new();
    {
        {
            {
                for (backend, path, pre, warm, tol) in configs {
                    let settings = StepSettings {
                        rel_tol: tol,
                        max_iter: args.max_iter,
                        preconditioner: pre,
                        warm_start: warm,
                        boundary: path,
                        ..base
                    };
                    let t = simulate(&problem, settings, args.steps, backend)?;
                    let mut max_du: f64 = 0.0;
                    let mut final_du = 0.0;
                    let mut max_df: f64 = 0.0;
                    for s in 0..args.steps {
                        let (xr, x) = (&reference.x[s], &t.x[s]);
                        let mut err: f64 = 0.0;
                        let mut scale: f64 = 0.0;
                        for i in 0..rest.len() / 3 {
                            let d2 = (0..3).map(|k| (x[3 * i + k] - xr[3 * i + k]).powi(2)).sum::<f64>();
                            let u2 = (0..3).map(|k| (xr[3 * i + k] - rest[3 * i + k]).powi(2)).sum::<f64>();
                            err = err.max(d2);
                            scale = scale.max(u2);
                        }
                        let du = (err / scale.max(f64::MIN_POSITIVE)).sqrt();
                        max_du = max_du.max(du);
                        final_du = du;
                        let fr = reference.force[s];
                        max_df = max_df.max((t.force[s] - fr).abs() / fr.abs().max(f64::MIN_POSITIVE));
                    }
                    let row = Row {
                        backend,
                        tol,
                        warm_start: warm,
                        preconditioner: pre,
                        path,
                        median_step_ms: median(&t.step_ms),
                        mean_iterations: t.iterations.iter().sum::<usize>() as f64 / t.iterations.len() as f64,
                        max_displacement_error: max_du,
                        final_displacement_error: final_du,
                        max_force_error: max_df,
                        unconverged_steps: t.unconverged,
                    };
                    if !args.json {
                        println!(
                            "{:>4} {:>7.0e} {:>5} {:>12} {:>10} | {:>8.2} {:>7.1} | {:>10.2e} {:>10.2e} {:>10.2e} | {:>6}",
                            format!("{backend:?}").to_lowercase(),
                            row.tol,
                            row.warm_start,
                            format!("{pre:?}").to_lowercase(),
                            format!("{path:?}").to_lowercase(),
                            row.median_step_ms,
                            row.mean_iterations,
                            row.max_displacement_error,
                            row.final_displacement_error,
                            row.max_force_error,
                            row.unconverged_steps
                        );
                    }
                    rows.push(row);
                }
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        println!(
            "du: displacement error relative to the largest reference displacement; dF: top-face force error relative to the reference force (max over steps)"
        );
    }
    Ok(())
}
