//! `fissure bench`: the paper's cube benchmark.

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;

use fissure::backend::{self, BackendKind};
use fissure::material::Material;
use fissure::scenes::CubeProblem;
use fissure::step::{BoundaryPath, StepReport, StepSettings};

use crate::stats::{median, triad_bandwidth};

/// The benchmark problem and how to run it. Defaults are the paper's cube problem.
#[derive(Args, Clone, Debug)]
pub struct BenchArgs {
    /// Nodes per side of each cube, comma-separated (e.g. 5,10,15,20,25,40,50).
    #[arg(long, value_delimiter = ',', default_value = "25")]
    pub n: Vec<usize>,
    /// A box grid instead of cubes: nodes along x, y, z (e.g. 15,15,21), in the same cube.
    #[arg(long, value_delimiter = ',')]
    pub nodes: Option<Vec<usize>>,
    /// Cube side, mm.
    #[arg(long, default_value_t = 48.0)]
    pub side_mm: f64,
    /// Young's modulus, Pa.
    #[arg(long, default_value_t = 1000.0)]
    pub young_pa: f64,
    /// Poisson ratio.
    #[arg(long, default_value_t = 0.4)]
    pub poisson: f64,
    /// Density, kg/m^3.
    #[arg(long, default_value_t = 1000.0)]
    pub density: f64,
    /// Rayleigh mass coefficient, 1/s.
    #[arg(long, default_value_t = 0.1)]
    pub alpha: f64,
    /// Rayleigh stiffness coefficient, s.
    #[arg(long, default_value_t = 0.01)]
    pub beta: f64,
    /// Time step, ms.
    #[arg(long, default_value_t = 20.0)]
    pub dt_ms: f64,
    /// Steps per run (medians are over these; at least 20).
    #[arg(long, default_value_t = 100)]
    pub steps: usize,
    /// Speed of the top face, mm/s (downwards).
    #[arg(long, default_value_t = 5.0)]
    pub push_mm_per_s: f64,
    /// CG relative tolerance.
    #[arg(long, default_value_t = 1e-6)]
    pub tol: f64,
    /// CG iteration cap.
    #[arg(long, default_value_t = 500)]
    pub max_iter: usize,
    /// Preconditioner.
    #[arg(long, value_enum, default_value_t = crate::args::Preconditioner::BlockJacobi)]
    pub preconditioner: crate::args::Preconditioner,
    /// Multigrid options (with `--preconditioner amg`).
    #[command(flatten)]
    pub amg: crate::args::AmgArgs,
    /// GPU backend options over the scene's.
    #[command(flatten)]
    pub gpu: crate::args::GpuArgs,
    /// Start each CG from zero instead of the last velocity.
    #[arg(long)]
    pub cold: bool,
    /// Warm-start from the last velocity only, not extrapolated from the last two.
    #[arg(long)]
    pub no_extrapolate: bool,
    /// Thread counts to run with, comma-separated (0 = all).
    #[arg(long, value_delimiter = ',', default_value = "1,0")]
    pub threads: Vec<usize>,
    /// Boundary paths to run.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "projected,rearranged")]
    pub paths: Vec<crate::args::Path>,
    /// Backend: cpu runs every thread count and path; gpu runs the projected path once per
    /// size (threads and the rearranged path do not apply).
    #[arg(long, value_enum, default_value_t = crate::args::Backend::Cpu)]
    pub backend: crate::args::Backend,
    /// Print JSON instead of tables.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Medians {
    element_ms: f64,
    assembly_ms: f64,
    element_plus_assembly_ms: f64,
    boundary_ms: f64,
    solve_ms: f64,
    precond_setup_ms: f64,
    precond_apply_ms: f64,
    rest_ms: f64,
    total_ms: f64,
    iterations: f64,
    ms_per_iteration: f64,
}

#[derive(Serialize)]
struct Bounds {
    element: f64,
    assembly: f64,
    cg_iteration: f64,
}

#[derive(Serialize)]
struct RunResult {
    nodes: [usize; 3],
    num_nodes: usize,
    num_tets: usize,
    matrix_blocks: usize,
    threads: usize,
    backend: String,
    path: BoundaryPath,
    steps: usize,
    medians: Medians,
    /// Phase time / (bytes the phase must move / measured bandwidth).
    bandwidth_multiple: Bounds,
    unconverged_steps: usize,
    max_inverted: usize,
    top_force_n: [f64; 3],
    centre_displacement_mm: [f64; 3],
    lateral_displacement_mm: [f64; 3],
}

#[derive(Serialize)]
struct BenchOutput {
    bandwidth_gb_per_s: Vec<(usize, f64)>,
    settings: String,
    runs: Vec<RunResult>,
}

pub fn run(args: BenchArgs) -> Result<()> {
    if args.steps < 20 {
        bail!("--steps {}: medians need at least 20 steps", args.steps);
    }
    let all = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads: Vec<usize> = args.threads.iter().map(|&t| if t == 0 { all } else { t }).collect();
    let mut bandwidth = Vec::new();
    for &t in &threads {
        if !bandwidth.iter().any(|(u, _)| *u == t) {
            bandwidth.push((t, triad_bandwidth(t, 5)));
        }
    }
    let sizes: Vec<[usize; 3]> = match &args.nodes {
        Some(v) if v.len() == 3 => vec![[v[0], v[1], v[2]]],
        Some(v) => bail!("--nodes {v:?}: expected three counts NX,NY,NZ"),
        None => args.n.iter().map(|&n| [n; 3]).collect(),
    };
    let settings_line = format!(
        "cube {} mm, E {} Pa, nu {}, rho {} kg/m^3, Rayleigh {} / {}, dt {} ms, {} steps, top pushed at {} mm/s, CG tol {:e} cap {}, {:?}, {} start",
        args.side_mm,
        args.young_pa,
        args.poisson,
        args.density,
        args.alpha,
        args.beta,
        args.dt_ms,
        args.steps,
        args.push_mm_per_s,
        args.tol,
        args.max_iter,
        args.preconditioner,
        if args.cold {
            "cold"
        } else if args.no_extrapolate {
            "warm"
        } else {
            "warm (extrapolated)"
        }
    );
    let mut settings_line = settings_line;
    if args.preconditioner == crate::args::Preconditioner::Amg {
        let mut s = StepSettings::default();
        args.amg.apply(&mut s);
        args.gpu.apply(&mut s);
        settings_line.push_str(&format!(
            ", multigrid: {:?} smoother, aggressive {}, f32 cycle {}, refresh every {} steps",
            s.amg_smoother, s.amg_aggressive, s.amg_single_precision, s.amg_refresh_every
        ));
    }
    if !args.json {
        println!("fissure bench: {settings_line}");
        for (t, bw) in &bandwidth {
            println!("memory bandwidth (triad, {t} threads): {:.1} GB/s", bw / 1e9);
        }
        println!(
            "{:>11} {:>7} {:>8} {:>3} {:>10} | {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>8} {:>5} | {:>5} {:>5} {:>5} | {:>6}",
            "nodes",
            "tets",
            "blocks",
            "thr",
            "path",
            "elem",
            "assem",
            "el+as",
            "bc",
            "solve",
            "pc-set",
            "pc-app",
            "rest",
            "total",
            "iters",
            "xEl",
            "xAs",
            "xIt",
            "unconv"
        );
    }
    let mut runs = Vec::new();
    let (threads, paths): (Vec<usize>, Vec<BoundaryPath>) = match BackendKind::from(args.backend) {
        BackendKind::Cpu => (threads.clone(), args.paths.iter().map(|&p| p.into()).collect()),
        BackendKind::Gpu => (vec![all], vec![BoundaryPath::Projected]),
    };
    for &nodes in &sizes {
        for &t in &threads {
            let bw = bandwidth.iter().find(|(u, _)| *u == t).map_or(1e10, |x| x.1);
            for &path in &paths {
                let r = run_one(&args, nodes, t, path, bw)
                    .with_context(|| format!("cube {nodes:?}, {t} threads, {path:?}"))?;
                if !args.json {
                    let m = &r.medians;
                    let b = &r.bandwidth_multiple;
                    println!(
                        "{:>11} {:>7} {:>8} {:>3} {:>10} | {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>8.2} {:>5.0} | {:>5.1} {:>5.1} {:>5.1} | {:>6}",
                        format!("{}x{}x{}", nodes[0], nodes[1], nodes[2]),
                        r.num_tets,
                        r.matrix_blocks,
                        t,
                        format!("{path:?}").to_lowercase(),
                        m.element_ms,
                        m.assembly_ms,
                        m.element_plus_assembly_ms,
                        m.boundary_ms,
                        m.solve_ms,
                        m.precond_setup_ms,
                        m.precond_apply_ms,
                        m.rest_ms,
                        m.total_ms,
                        m.iterations,
                        b.element,
                        b.assembly,
                        b.cg_iteration,
                        r.unconverged_steps
                    );
                }
                runs.push(r);
            }
        }
    }
    if args.json {
        let out = BenchOutput {
            bandwidth_gb_per_s: bandwidth.iter().map(|(t, b)| (*t, b / 1e9)).collect(),
            settings: settings_line,
            runs,
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "phase times are medians over the steps, ms (pc-set: preconditioner setup or refresh, part of bc; pc-app: its application, part of solve); xEl/xAs/xIt: element, assembly and one CG iteration as multiples of their bandwidth bound"
        );
        println!("at the last step (for comparison with other FEM codes):");
        for r in &runs {
            println!(
                "  {}x{}x{} {} {:?}: top-face force {:+.6e} N (z), centre node u = ({:+.5}, {:+.5}, {:+.5}) mm, lateral-face node u = ({:+.5}, {:+.5}, {:+.5}) mm",
                r.nodes[0],
                r.nodes[1],
                r.nodes[2],
                r.threads,
                r.path,
                r.top_force_n[2],
                r.centre_displacement_mm[0],
                r.centre_displacement_mm[1],
                r.centre_displacement_mm[2],
                r.lateral_displacement_mm[0],
                r.lateral_displacement_mm[1],
                r.lateral_displacement_mm[2]
            );
        }
    }
    Ok(())
}

fn run_one(args: &BenchArgs, nodes: [usize; 3], threads: usize, path: BoundaryPath, bw: f64) -> Result<RunResult> {
    let problem = CubeProblem {
        nodes,
        side_m: args.side_mm * 1e-3,
        material: Material {
            young_modulus_pa: args.young_pa,
            poisson_ratio: args.poisson,
            density_kg_per_m3: args.density,
            fracture_threshold_pa: None,
        },
        push_speed_m_per_s: args.push_mm_per_s * 1e-3,
    };
    let mut settings = StepSettings {
        dt_s: args.dt_ms * 1e-3,
        rayleigh_mass: args.alpha,
        rayleigh_stiffness: args.beta,
        rel_tol: args.tol,
        max_iter: args.max_iter,
        preconditioner: args.preconditioner.into(),
        warm_start: !args.cold,
        extrapolate: !args.no_extrapolate,
        boundary: path,
        rearrange_every_step: true,
        ..StepSettings::default()
    };
    args.amg.apply(&mut settings);
    args.gpu.apply(&mut settings);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    pool.install(|| {
        let sim = problem.build(settings)?;
        let probes = problem.probes(&sim.model);
        let (eb, ab, cb) = sim.traffic_bytes();
        let blocks = sim.matrix().nnz();
        let (mut runner, fallback) = backend::from_simulator(sim, args.backend.into(), None);
        if let Some(msg) = fallback {
            bail!("{msg}");
        }
        let backend = runner.describe();
        if !args.json && BackendKind::from(args.backend) == BackendKind::Gpu {
            println!("  ({backend}; phase times include a wait for the GPU after each phase)");
        }
        let mut reports: Vec<StepReport> = Vec::with_capacity(args.steps);
        for _ in 0..args.steps {
            reports.push(runner.step()?);
        }
        let x = runner.positions()?;
        let model = runner.model();
        let col = |f: fn(&StepReport) -> f64| median(&reports.iter().map(f).collect::<Vec<_>>());
        let iterations = col(|r| r.cg.iterations as f64);
        let solve_ms = col(|r| r.phases.solve_ms);
        let medians = Medians {
            element_ms: col(|r| r.phases.element_ms),
            assembly_ms: col(|r| r.phases.assembly_ms),
            element_plus_assembly_ms: col(|r| r.phases.element_ms + r.phases.assembly_ms),
            boundary_ms: col(|r| r.phases.boundary_ms),
            solve_ms,
            precond_setup_ms: col(|r| r.phases.precond_setup_ms),
            precond_apply_ms: col(|r| r.phases.precond_apply_ms),
            rest_ms: col(|r| r.phases.rest_ms),
            total_ms: col(|r| r.phases.total_ms),
            iterations,
            ms_per_iteration: col(|r| r.phases.solve_ms / (r.cg.iterations.max(1) as f64)),
        };
        let bound_ms = |bytes: usize| bytes as f64 / bw * 1e3;
        let bandwidth_multiple = Bounds {
            element: medians.element_ms / bound_ms(eb),
            assembly: medians.assembly_ms / bound_ms(ab),
            cg_iteration: medians.ms_per_iteration / bound_ms(cb),
        };
        let last = reports.last().context("no steps")?;
        let disp = |n: u32| {
            let p = model.mesh.rest[n as usize];
            [0, 1, 2].map(|k| (x[3 * n as usize + k] - p[k]) * 1e3)
        };
        Ok(RunResult {
            nodes,
            num_nodes: model.num_nodes(),
            num_tets: model.num_tets(),
            matrix_blocks: blocks,
            threads,
            backend,
            path,
            steps: args.steps,
            medians,
            bandwidth_multiple,
            unconverged_steps: reports.iter().filter(|r| !r.cg.converged).count(),
            max_inverted: reports.iter().map(|r| r.inverted_elements).max().unwrap_or(0),
            top_force_n: last.reactions.iter().find(|g| g.name == "top").map_or([0.0; 3], |g| g.force_n),
            centre_displacement_mm: disp(probes.centre),
            lateral_displacement_mm: disp(probes.lateral),
        })
    })
}
