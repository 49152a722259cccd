//! Error against run time for any scene ([`run`]) and its stability under stiff and extreme
//! variants ([`stability`]): what a designer reads before exporting a case.
//!
//! A *reference* run solves the scene on the CPU in f64 to a CG tolerance of 1e-12. Each
//! configuration of the sweep (tolerance, iteration cap, warm start, preconditioner, time step,
//! backend) runs the same simulated time and is compared with it at the same instants:
//! - displacement error `max_t max_i |x_i - x_ref,i| / max_t max_i |x_ref,i - X_i|`;
//! - force error per instrument `max_t |F - F_ref| / max_t |F_ref|` (vectors), the worst
//!   instrument counted (scenes without instruments: their moving groups, else every group);
//! - the fracture outcome: elements removed and the time of the first removal.
//!
//! The recommended setting is the fastest (median ms per step) whose errors are within the
//! [`Budget`] and whose fracture outcome matches the reference; the Pareto front is the set of
//! runs no other run beats in both time and worst error. Nothing here is computed unless a
//! report is asked for: a scene's step never touches it.

pub mod stability;
mod summary;

pub use summary::{ReportSummary, VariantSummary};

use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

use crate::backend::BackendKind;
use crate::constraints::Motion;
use crate::pipeline::{ScenePipeline, SceneReport};
use crate::scene::{SceneError, SceneSpec};
use crate::solve::PreconditionerKind;
use crate::step::StepSettings;

/// The CG tolerance of the reference run.
pub const REFERENCE_TOL: f64 = 1e-12;
/// The reference run's iteration cap.
pub const REFERENCE_MAX_ITER: usize = 20_000;
/// Real-time budgets drawn on the plots, ms per step (60 Hz and 30 Hz).
pub const REAL_TIME_MS: [f64; 2] = [1000.0 / 60.0, 1000.0 / 30.0];

/// The error a setting may have and still be recommended, relative.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Budget {
    /// Of the peak reference force of each instrument.
    pub force: f64,
    /// Of the largest reference displacement.
    pub displacement: f64,
    /// Of the elements the reference removed (at least one element either way), and the first
    /// removal no later or earlier than one reference step.
    pub fracture: f64,
}

impl Default for Budget {
    fn default() -> Self {
        Self { force: 0.01, displacement: 0.01, fracture: 0.05 }
    }
}

/// What to measure.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// Reference steps (the run's simulated time is `steps * dt`).
    pub steps: usize,
    /// The short sweep (a dozen settings) instead of the full one.
    pub quick: bool,
    /// Also run the GPU backend (f32); an error when no adapter can be opened.
    pub gpu: bool,
    /// The error budget of the recommendation.
    pub budget: Budget,
    /// Times the fastest settings within the budget (and the scene's own) are run again,
    /// interleaved, before one is recommended: one sweep's timings on a shared machine differ by
    /// 30% between identical settings.
    pub confirm_rounds: usize,
}

impl Default for ReportOptions {
    fn default() -> Self {
        Self { steps: 100, quick: false, gpu: false, budget: Budget::default(), confirm_rounds: 2 }
    }
}

/// At most this many settings are timed again ([`ReportOptions::confirm_rounds`]): the scene's
/// own and the fastest within the budget, up to this many in all.
pub const CONFIRM_MAX: usize = 4;
/// Settings within the budget whose first median is within this factor of the fastest one's are
/// timed again.
pub const CONFIRM_WITHIN: f64 = 1.3;

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The caller cancelled it.
    #[error("cancelled")]
    Cancelled,
    /// A variant of the scene could not be built.
    #[error("{what}: {source}")]
    Scene {
        /// Which run.
        what: String,
        /// Why.
        source: SceneError,
    },
    /// The GPU was asked for and cannot be used.
    #[error("the GPU rows were asked for: {0}")]
    NoGpu(String),
    /// The reference run itself failed: nothing can be measured against it.
    #[error("the reference run (CG tol {REFERENCE_TOL:e}) failed at step {step}: {message}")]
    Reference {
        /// The step.
        step: u64,
        /// Why.
        message: String,
    },
    /// Options that measure nothing.
    #[error("{0}")]
    Options(String),
}

/// Progress of a report: runs done of the total, and what runs now.
#[derive(Clone, Debug)]
pub struct Progress {
    /// Runs finished.
    pub done: usize,
    /// Runs in all.
    pub total: usize,
    /// The run in progress.
    pub label: String,
}

/// One setting of the sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Config {
    /// What it shows ("cpu tol 1e-4 block-jacobi warm+extrapolated cap 500 dt 20 ms").
    pub label: String,
    /// The knob varied from the scene's setting ("scene", "tolerance", "preconditioner",
    /// "warm start", "iteration cap", "time step", "backend").
    pub knob: String,
    /// Backend.
    pub backend: BackendKind,
    /// The settings.
    pub settings: StepSettings,
}

/// The node and time of a run's largest displacement error.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorstNode {
    /// The node.
    pub node: usize,
    /// The time, s.
    pub time_s: f64,
    /// Its distance from the reference's position, m.
    pub error_m: f64,
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "status")]
pub enum RunStatus {
    /// Every step was taken.
    Completed,
    /// A step failed (non-finite values); the run stopped there.
    Failed {
        /// The step.
        step: u64,
        /// Why.
        message: String,
    },
}

/// One run of a setting, compared with the reference.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunResult {
    /// The setting.
    pub config: Config,
    /// How it ended.
    pub status: RunStatus,
    /// Steps taken.
    pub steps: usize,
    /// Median wall time per scene step (contact and fracture stages included), ms (with timing
    /// rounds: the median of the rounds' medians).
    pub median_step_ms: f64,
    /// Each timing round's median ms per step (the sweep's first; more when the setting was
    /// timed again before the recommendation).
    pub round_medians_ms: Vec<f64>,
    /// Slowest step, ms.
    pub max_step_ms: f64,
    /// Mean CG iterations per step.
    pub mean_iterations: f64,
    /// Most CG iterations in a step.
    pub max_iterations: usize,
    /// Steps whose solve did not reach the tolerance.
    pub unconverged_steps: usize,
    /// Displacement error (see the module), relative.
    pub displacement_error: f64,
    /// The root-mean-square over the nodes of the displacement error, at its worst sample,
    /// relative to the largest reference displacement: small beside `displacement_error` when a
    /// few nodes carry the error (a contact node captured in one run only, a weakly attached
    /// piece of the mesh).
    pub displacement_rms_error: f64,
    /// Where the displacement error is largest.
    pub worst_node: Option<WorstNode>,
    /// Force error per force group (see the module), relative, in [`Report::force_groups`]
    /// order.
    pub force_errors: Vec<f64>,
    /// The worst of `force_errors` (0 without force groups).
    pub force_error: f64,
    /// Elements removed by the end.
    pub removed_elements: usize,
    /// Time of the first removal, s.
    pub first_removal_s: Option<f64>,
    /// Within every budget, fracture outcome included.
    pub within_budget: bool,
    /// On the Pareto front of time against the worst error.
    pub pareto: bool,
    /// Per step: wall time, ms.
    pub step_ms: Vec<f64>,
    /// Per step: CG iterations.
    pub iterations: Vec<usize>,
    /// Per sample time (the reference's steps): force magnitude per force group, N.
    pub force_n: Vec<Vec<f64>>,
}

impl RunResult {
    /// The worst error relative to its budget (1: at the budget).
    pub fn budget_ratio(&self, b: &Budget) -> f64 {
        (self.displacement_error / b.displacement).max(self.force_error / b.force)
    }

    /// The worst of the displacement and force errors.
    pub fn worst_error(&self) -> f64 {
        self.displacement_error.max(self.force_error)
    }
}

/// The report of a scene.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Report {
    /// Scene name.
    pub scene: String,
    /// What measured it (`fissure <version>`).
    pub measured_by: String,
    /// Nodes.
    pub nodes: usize,
    /// Tetrahedra.
    pub tets: usize,
    /// Reference steps.
    pub steps: usize,
    /// The scene's time step, s.
    pub dt_s: f64,
    /// The CPU backend, in words (threads).
    pub cpu: String,
    /// The GPU backend, in words, when its rows were run.
    pub gpu: Option<String>,
    /// The budget of the recommendation.
    pub budget: Budget,
    /// The groups whose force is compared (instruments, else moving groups, else all).
    pub force_groups: Vec<String>,
    /// Peak reference force magnitude per force group, N.
    pub peak_force_n: Vec<f64>,
    /// Largest reference displacement, m.
    pub max_displacement_m: f64,
    /// The reference run (its errors are zero by definition).
    pub reference: RunResult,
    /// The sweep; the scene's own setting first.
    pub runs: Vec<RunResult>,
    /// Index into `runs` of the recommended setting (`None`: no setting is within the budget).
    pub recommended: Option<usize>,
    /// Sample times, s (the reference's step ends).
    pub time_s: Vec<f64>,
    /// Wall time the report took, s.
    pub wall_s: f64,
}

impl Report {
    /// The scene's own setting (always `runs[0]`).
    pub fn scene_setting(&self) -> &RunResult {
        &self.runs[0]
    }

    /// The recommended run.
    pub fn recommended_run(&self) -> Option<&RunResult> {
        self.recommended.map(|i| &self.runs[i])
    }
}

/// The groups whose reaction is the scene's force output: its instruments; without instruments,
/// the groups that move; without those, every group.
pub fn force_groups(spec: &SceneSpec) -> Vec<String> {
    if !spec.instruments.is_empty() {
        return spec.instruments.iter().map(|i| i.name.clone()).collect();
    }
    let moving: Vec<String> =
        spec.groups.iter().filter(|g| !matches!(g.motion, Motion::Fixed)).map(|g| g.name.clone()).collect();
    if moving.is_empty() { spec.groups.iter().map(|g| g.name.clone()).collect() } else { moving }
}

/// A short name of a preconditioner.
pub fn preconditioner_name(p: PreconditionerKind) -> &'static str {
    match p {
        PreconditionerKind::None => "none",
        PreconditionerKind::Jacobi => "jacobi",
        PreconditionerKind::BlockJacobi => "block-jacobi",
        PreconditionerKind::Amg => "amg",
        PreconditionerKind::Auto => "auto",
    }
}

/// The label of a setting.
pub fn label(backend: BackendKind, s: &StepSettings) -> String {
    let warm = match (s.warm_start, s.extrapolate) {
        (false, _) => "cold",
        (true, false) => "warm",
        (true, true) => "warm+extrapolated",
    };
    format!(
        "{} tol {:.0e} {} {warm} cap {} dt {} ms",
        match backend {
            BackendKind::Cpu => "cpu",
            BackendKind::Gpu => "gpu",
        },
        s.rel_tol,
        preconditioner_name(s.preconditioner),
        s.max_iter,
        s.dt_s * 1e3
    )
}

/// The settings as the backend runs them on `nodes` nodes that can or cannot `fracture`
/// (`auto` resolved).
fn resolved(backend: BackendKind, s: &StepSettings, nodes: usize, fracture: bool) -> StepSettings {
    let preconditioner = match backend {
        BackendKind::Cpu => s.preconditioner.for_cpu(nodes, fracture),
        BackendKind::Gpu => s.preconditioner.for_gpu(),
    };
    StepSettings { preconditioner, ..*s }
}

/// The settings of the sweep on a scene of `nodes` nodes that can or cannot `fracture`: the
/// scene's own first, then one knob at a time from it; a setting that runs as one already
/// listed (`auto` runs as multigrid or block Jacobi: [`crate::solve::PreconditionerKind::for_cpu`])
/// is left out.
pub fn sweep(scene: &StepSettings, nodes: usize, fracture: bool, options: &ReportOptions) -> Vec<Config> {
    let mut out: Vec<Config> = Vec::new();
    let mut add = |knob: &str, backend: BackendKind, settings: StepSettings| {
        let runs_as = resolved(backend, &settings, nodes, fracture);
        if out.iter().any(|c| c.backend == backend && resolved(c.backend, &c.settings, nodes, fracture) == runs_as) {
            return;
        }
        let mut label = label(backend, &settings);
        if settings.preconditioner == PreconditionerKind::Auto {
            label = label.replacen(" auto ", &format!(" auto={} ", preconditioner_name(runs_as.preconditioner)), 1);
        }
        out.push(Config { label, knob: knob.into(), backend, settings });
    };
    let cpu = BackendKind::Cpu;
    add("scene", cpu, *scene);
    let tols: &[f64] = if options.quick { &[1e-2, 1e-3, 1e-4, 1e-6] } else { &[1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-8] };
    for &rel_tol in tols {
        add("tolerance", cpu, StepSettings { rel_tol, ..*scene });
    }
    let pre_tols: &[f64] = if options.quick { &[1e-3] } else { &[1e-3, 1e-4, 1e-6, 1e-8] };
    for p in [PreconditionerKind::Jacobi, PreconditionerKind::BlockJacobi, PreconditionerKind::Amg] {
        for &rel_tol in pre_tols {
            add("preconditioner", cpu, StepSettings { preconditioner: p, rel_tol, ..*scene });
        }
    }
    let warm: &[(bool, bool)] =
        if options.quick { &[(false, false)] } else { &[(false, false), (true, false), (true, true)] };
    for &(warm_start, extrapolate) in warm {
        add("warm start", cpu, StepSettings { warm_start, extrapolate, ..*scene });
    }
    let caps: &[usize] = if options.quick { &[25] } else { &[10, 25, 50, 100] };
    for &max_iter in caps {
        add("iteration cap", cpu, StepSettings { max_iter, ..*scene });
    }
    let dts: &[f64] = if options.quick { &[2.0] } else { &[0.5, 2.0] };
    for &m in dts {
        add("time step", cpu, StepSettings { dt_s: scene.dt_s * m, ..*scene });
    }
    if options.gpu {
        let gpu_tols: &[f64] = if options.quick { &[1e-3, 1e-4] } else { &[1e-3, 1e-4, 1e-5] };
        for &rel_tol in gpu_tols {
            add("backend", BackendKind::Gpu, StepSettings { rel_tol, ..*scene });
        }
    }
    out
}

/// Steps of `dt_run` per reference step of `dt_ref` (`k`, run steps per sample) or reference
/// steps per run step (`1 / k`): the time step knob takes whole multiples or fractions only.
fn sample_ratio(dt_ref: f64, dt_run: f64) -> (usize, usize) {
    let r = dt_ref / dt_run;
    if r >= 1.0 { (r.round() as usize, 1) } else { (1, (1.0 / r).round() as usize) }
}

/// What one run recorded.
struct Trace {
    failure: Option<(u64, String)>,
    step_ms: Vec<f64>,
    iterations: Vec<usize>,
    unconverged: usize,
    /// Per sample, per force group: force vector.
    force: Vec<Vec<[f64; 3]>>,
    removed: usize,
    first_removal_s: Option<f64>,
    describe: String,
}

/// Builds `spec` on `kind` (`what`: the run, for the error); a GPU that cannot be used is an
/// error, never a silent CPU run.
pub(crate) fn open(spec: SceneSpec, kind: BackendKind, what: &str) -> Result<ScenePipeline, ReportError> {
    let (scene, fallback) =
        ScenePipeline::new(spec, kind).map_err(|source| ReportError::Scene { what: what.into(), source })?;
    match fallback {
        Some(msg) => Err(ReportError::NoGpu(msg)),
        None => Ok(scene),
    }
}

/// Runs `spec` on `kind` for `steps` steps; `sample` gets the positions and report every
/// `every` steps (the comparison with the reference happens there, so that no trajectory but the
/// reference's is kept).
#[allow(clippy::too_many_arguments)]
fn trace(
    spec: SceneSpec,
    kind: BackendKind,
    steps: usize,
    every: usize,
    groups: &[String],
    cancel: &AtomicBool,
    mut sample: impl FnMut(&[f64], &SceneReport),
    what: &str,
) -> Result<Trace, ReportError> {
    let mut scene = open(spec, kind, what)?;
    let mut t = Trace {
        failure: None,
        step_ms: Vec::with_capacity(steps),
        iterations: Vec::with_capacity(steps),
        unconverged: 0,
        force: Vec::new(),
        removed: 0,
        first_removal_s: None,
        describe: scene.backend().describe(),
    };
    for i in 0..steps {
        if cancel.load(Ordering::Relaxed) {
            return Err(ReportError::Cancelled);
        }
        let r = match scene.step() {
            Ok(r) => r,
            Err(e) => {
                t.failure = Some((i as u64 + 1, e.to_string()));
                break;
            }
        };
        t.step_ms.push(r.phases.total_ms);
        t.iterations.push(r.step.cg.iterations);
        t.unconverged += usize::from(!r.step.cg.converged);
        t.removed = r.removed_total;
        if r.removed_elements > 0 && t.first_removal_s.is_none() {
            t.first_removal_s = Some(r.step.time_s);
        }
        let forces: Vec<[f64; 3]> = groups
            .iter()
            .map(|name| r.step.reactions.iter().find(|g| &g.name == name).map_or([0.0; 3], |g| g.force_n))
            .collect();
        if forces.iter().flatten().any(|f| !f.is_finite()) {
            t.failure = Some((r.step.step, "a non-finite instrument force".into()));
            break;
        }
        if (i + 1) % every == 0 {
            let x = match scene.positions() {
                Ok(x) => x,
                Err(e) => {
                    t.failure = Some((r.step.step, e.to_string()));
                    break;
                }
            };
            sample(&x, &r);
            t.force.push(forces);
        }
    }
    Ok(t)
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Measures the scene's error against run time ([`ReportOptions`]); `progress` is called before
/// each run, `cancel` is checked before each step.
pub fn run(
    spec: &SceneSpec,
    options: &ReportOptions,
    progress: &(dyn Fn(Progress) + Sync),
    cancel: &AtomicBool,
) -> Result<Report, ReportError> {
    if options.steps == 0 {
        return Err(ReportError::Options("steps 0: nothing to measure (expected at least 1 step)".into()));
    }
    let started = std::time::Instant::now();
    let configs = sweep(&spec.settings, spec.model.num_nodes(), spec.has_fracture(), options);
    // The re-timing rounds are counted once their candidates are known.
    let mut total = configs.len() + 1;
    let groups = force_groups(spec);
    let rest = spec.model.rest_flat();
    let n = spec.model.num_nodes();
    progress(Progress { done: 0, total, label: format!("reference (CG tol {REFERENCE_TOL:e})") });
    let reference_settings = StepSettings {
        rel_tol: REFERENCE_TOL,
        max_iter: REFERENCE_MAX_ITER,
        // Block Jacobi: the preconditioner with no setting of its own to doubt.
        preconditioner: PreconditionerKind::BlockJacobi,
        ..spec.settings
    };
    let reference_config = Config {
        label: label(BackendKind::Cpu, &reference_settings),
        knob: "reference".into(),
        backend: BackendKind::Cpu,
        settings: reference_settings,
    };
    let mut ref_x: Vec<Vec<f64>> = Vec::with_capacity(options.steps);
    let mut time_s = Vec::with_capacity(options.steps);
    let mut reference_trace = trace(
        SceneSpec { settings: reference_settings, ..spec.clone() },
        BackendKind::Cpu,
        options.steps,
        1,
        &groups,
        cancel,
        |x, r| {
            ref_x.push(x.to_vec());
            time_s.push(r.step.time_s);
        },
        "reference",
    )?;
    if let Some((step, message)) = reference_trace.failure.take() {
        return Err(ReportError::Reference { step, message });
    }
    let max_u2 = ref_x
        .iter()
        .map(|x| {
            (0..n).map(|i| (0..3).map(|k| (x[3 * i + k] - rest[3 * i + k]).powi(2)).sum::<f64>()).fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    let max_displacement_m = max_u2.sqrt();
    let peak_force_n: Vec<f64> =
        (0..groups.len()).map(|g| reference_trace.force.iter().map(|f| norm(f[g])).fold(0.0, f64::max)).collect();
    let cpu = reference_trace.describe.clone();
    let reference = finish(
        reference_config,
        &reference_trace,
        0.0,
        vec![0.0; groups.len()],
        None,
        options.steps,
        reference_trace.removed,
        reference_trace.first_removal_s,
        &options.budget,
        spec.settings.dt_s,
    );
    let mut runs = Vec::with_capacity(configs.len());
    let mut gpu = None;
    for (k, config) in configs.into_iter().enumerate() {
        progress(Progress { done: k + 1, total, label: config.label.clone() });
        let (per_sample, ref_per_step) = sample_ratio(spec.settings.dt_s, config.settings.dt_s);
        let steps = options.steps * per_sample / ref_per_step;
        let mut max_d2: f64 = 0.0;
        let mut max_rms2: f64 = 0.0;
        let mut worst: Option<WorstNode> = None;
        let mut sample_index = 0;
        let t = trace(
            SceneSpec { settings: config.settings, ..spec.clone() },
            config.backend,
            steps,
            per_sample,
            &groups,
            cancel,
            |x, _| {
                // The reference sample at the same time.
                let s = (sample_index + 1) * ref_per_step - 1;
                sample_index += 1;
                if let Some(xr) = ref_x.get(s) {
                    let (mut node, mut d2_max, mut sum) = (0, 0.0f64, 0.0);
                    for i in 0..n {
                        let d2 = (0..3).map(|k| (x[3 * i + k] - xr[3 * i + k]).powi(2)).sum::<f64>();
                        sum += d2;
                        if d2 > d2_max {
                            (node, d2_max) = (i, d2);
                        }
                    }
                    max_rms2 = max_rms2.max(sum / n.max(1) as f64);
                    if d2_max > max_d2 {
                        max_d2 = d2_max;
                        worst = Some(WorstNode { node, time_s: time_s[s], error_m: d2_max.sqrt() });
                    }
                }
            },
            &config.label,
        )?;
        if config.backend == BackendKind::Gpu {
            gpu = Some(t.describe.clone());
        }
        let mut force_errors = vec![0.0; groups.len()];
        for (j, f) in t.force.iter().enumerate() {
            let Some(fr) = reference_trace.force.get((j + 1) * ref_per_step - 1) else { continue };
            for g in 0..groups.len() {
                let d = norm([f[g][0] - fr[g][0], f[g][1] - fr[g][1], f[g][2] - fr[g][2]]);
                force_errors[g] = f64::max(force_errors[g], d / peak_force_n[g].max(f64::MIN_POSITIVE));
            }
        }
        let scale = if max_displacement_m > 0.0 { max_displacement_m } else { 1.0 };
        let du = max_d2.sqrt() / scale;
        let first = reference_trace.first_removal_s;
        let mut run = finish(
            config,
            &t,
            du,
            force_errors,
            Some((reference_trace.removed, first)),
            steps,
            t.removed,
            t.first_removal_s,
            &options.budget,
            spec.settings.dt_s,
        );
        run.displacement_rms_error = max_rms2.sqrt() / scale;
        run.worst_node = worst;
        runs.push(run);
    }
    // Time the candidates again, interleaved, so that the recommendation is not one noisy
    // median's.
    let candidates = confirm_candidates(&runs);
    let mut done = total;
    total += candidates.len() * options.confirm_rounds;
    for round in 0..options.confirm_rounds {
        for &i in &candidates {
            progress(Progress {
                done,
                total,
                label: format!("timing again ({}): {}", round + 1, runs[i].config.label),
            });
            done += 1;
            let (per_sample, ref_per_step) = sample_ratio(spec.settings.dt_s, runs[i].config.settings.dt_s);
            let steps = options.steps * per_sample / ref_per_step;
            // Timing only: no sample is compared (nor downloaded from a GPU).
            let t = trace(
                SceneSpec { settings: runs[i].config.settings, ..spec.clone() },
                runs[i].config.backend,
                steps,
                steps + 1,
                &groups,
                cancel,
                |_, _| {},
                &runs[i].config.label,
            )?;
            if t.failure.is_none() {
                runs[i].round_medians_ms.push(median(&t.step_ms));
            }
        }
    }
    for r in &mut runs {
        r.median_step_ms = median(&r.round_medians_ms);
    }
    mark_pareto(&mut runs);
    let recommended = runs
        .iter()
        .enumerate()
        .filter(|(_, r)| r.within_budget)
        .min_by(|a, b| a.1.median_step_ms.total_cmp(&b.1.median_step_ms))
        .map(|(i, _)| i);
    Ok(Report {
        scene: spec.name.clone(),
        measured_by: measured_by(),
        nodes: n,
        tets: spec.model.num_tets(),
        steps: options.steps,
        dt_s: spec.settings.dt_s,
        cpu,
        gpu,
        budget: options.budget,
        force_groups: groups,
        peak_force_n,
        max_displacement_m,
        reference,
        runs,
        recommended,
        time_s,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// The runs to time again: the scene's own, then the fastest within the budget whose median is
/// within [`CONFIRM_WITHIN`] of the fastest one's, [`CONFIRM_MAX`] in all.
fn confirm_candidates(runs: &[RunResult]) -> Vec<usize> {
    let mut within: Vec<usize> = (0..runs.len()).filter(|&i| runs[i].within_budget).collect();
    within.sort_by(|&a, &b| runs[a].median_step_ms.total_cmp(&runs[b].median_step_ms));
    let fastest = within.first().map_or(0.0, |&i| runs[i].median_step_ms);
    let mut out = vec![0];
    for i in within {
        if out.len() >= CONFIRM_MAX || runs[i].median_step_ms > CONFIRM_WITHIN * fastest {
            break;
        }
        if i != 0 {
            out.push(i);
        }
    }
    out
}

/// `fissure <version>`: what measured a report.
pub fn measured_by() -> String {
    format!("fissure {}", env!("CARGO_PKG_VERSION"))
}

#[allow(clippy::too_many_arguments)]
fn finish(
    config: Config,
    t: &Trace,
    displacement_error: f64,
    force_errors: Vec<f64>,
    reference_fracture: Option<(usize, Option<f64>)>,
    steps: usize,
    removed_elements: usize,
    first_removal_s: Option<f64>,
    budget: &Budget,
    dt_ref: f64,
) -> RunResult {
    let force_error = force_errors.iter().copied().fold(0.0, f64::max);
    let status = match &t.failure {
        None => RunStatus::Completed,
        Some((step, message)) => RunStatus::Failed { step: *step, message: message.clone() },
    };
    let fracture_ok = match reference_fracture {
        None => true,
        Some((ref_removed, ref_first)) => {
            let allowed = (budget.fracture * ref_removed as f64).max(1.0);
            let count_ok = (removed_elements as f64 - ref_removed as f64).abs() <= allowed;
            let slack = dt_ref.max(config.settings.dt_s) + 1e-12;
            let first_ok = match (ref_first, first_removal_s) {
                (None, None) => true,
                (Some(a), Some(b)) => (a - b).abs() <= slack,
                _ => false,
            };
            count_ok && first_ok
        }
    };
    let within_budget = status == RunStatus::Completed
        && displacement_error <= budget.displacement
        && force_error <= budget.force
        && fracture_ok;
    let mean_iterations = if t.iterations.is_empty() {
        0.0
    } else {
        t.iterations.iter().sum::<usize>() as f64 / t.iterations.len() as f64
    };
    RunResult {
        config,
        status,
        steps,
        median_step_ms: median(&t.step_ms),
        round_medians_ms: vec![median(&t.step_ms)],
        max_step_ms: t.step_ms.iter().copied().fold(0.0, f64::max),
        mean_iterations,
        max_iterations: t.iterations.iter().copied().max().unwrap_or(0),
        unconverged_steps: t.unconverged,
        displacement_error,
        displacement_rms_error: 0.0,
        worst_node: None,
        force_errors,
        force_error,
        removed_elements,
        first_removal_s,
        within_budget,
        pareto: false,
        step_ms: t.step_ms.clone(),
        iterations: t.iterations.clone(),
        force_n: t.force.iter().map(|f| f.iter().map(|&v| norm(v)).collect()).collect(),
    }
}

/// The median of `v` (`None` when empty); the command line's benchmarks use it too.
pub fn median_of(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len() / 2;
    Some(if s.len() % 2 == 1 { s[m] } else { 0.5 * (s[m - 1] + s[m]) })
}

/// The median of `v`, 0 when empty (a run that failed at its first step has no time).
fn median(v: &[f64]) -> f64 {
    median_of(v).unwrap_or(0.0)
}

/// Marks the runs that no completed run beats in both median time and worst error.
fn mark_pareto(runs: &mut [RunResult]) {
    let mut order: Vec<usize> = (0..runs.len()).filter(|&i| runs[i].status == RunStatus::Completed).collect();
    order.sort_by(|&a, &b| {
        runs[a]
            .median_step_ms
            .total_cmp(&runs[b].median_step_ms)
            .then(runs[a].worst_error().total_cmp(&runs[b].worst_error()))
    });
    let mut best = f64::INFINITY;
    for i in order {
        if runs[i].worst_error() < best {
            best = runs[i].worst_error();
            runs[i].pareto = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_ratio_takes_multiples_and_fractions() {
        assert_eq!(sample_ratio(0.02, 0.01), (2, 1));
        assert_eq!(sample_ratio(0.02, 0.04), (1, 2));
        assert_eq!(sample_ratio(0.02, 0.02), (1, 1));
    }

    #[test]
    fn the_sweep_starts_with_the_scene_and_has_no_duplicates() {
        let scene = StepSettings::default();
        for quick in [true, false] {
            let s = sweep(&scene, 1000, false, &ReportOptions { quick, ..ReportOptions::default() });
            assert_eq!(s[0].settings, scene);
            // `auto` is block Jacobi at 1,000 nodes: no block-Jacobi row at the scene's tolerance.
            assert!(
                !s.iter()
                    .any(|c| c.settings == StepSettings { preconditioner: PreconditionerKind::BlockJacobi, ..scene })
            );
            assert_eq!(s[0].knob, "scene");
            for (i, a) in s.iter().enumerate() {
                assert!(s[..i].iter().all(|b| b.settings != a.settings || b.backend != a.backend), "{}", a.label);
            }
        }
    }
}
