//! The stability check of a scene: the scene run as it is and under stiff and extreme variants
//! (stiffness x0.1 / x10 / x1000, Poisson 0.45 / 0.49 / 0.499, time step x0.25 / x5, instrument
//! speed x10, a push to 50% compression, heavy fracture), each with a verdict.
//!
//! Per step of each run it takes the energy `E = sum m |v|^2 / 2 + sum_e V_e psi(F_e, R_e)`
//! (velocities `(x_(i+1) - x_i) / dt`, which implicit Euler makes exact) and the work done on the
//! tissue `W = sum_steps (sum_(held nodes) -f_support . dx + sum_nodes m g . dx)`. Implicit Euler
//! with Rayleigh damping dissipates: multiplying the step's equation by `v_(i+1)` gives
//! `E_(i+1) - E_i <= W_i` for the linearised energy, so `E_t <= E_0 + W_t` up to the corotational
//! energy's departure from its linearisation within a step ([`ENERGY_SLACK`]) and the CG's
//! tolerance. A run is *unstable* when a step fails (non-finite values) or the energy exceeds
//! [`ENERGY_UNSTABLE`] times that bound; it *warns* when the energy exceeds the bound by less, a
//! solve did not converge or an element inverted; otherwise it is *stable*. A variant that does not apply to the scene (heavy fracture without a fracture
//! threshold, a push without a moving instrument) says so instead of passing.

use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

use super::{Progress, ReportError, median_of};
use crate::backend::BackendKind;
use crate::constraints::Motion;
use crate::contact::{InstrumentMotion, Keyframe};
use crate::material::Material;
use crate::model::Model;
use crate::pipeline::{ScenePipeline, SceneReport};
use crate::scene::SceneSpec;

/// The energy may exceed `E_0 + W` by this fraction of the largest of `E_0 + W` over the run
/// (the corotational energy is not the linearised one the scheme's bound holds for).
pub const ENERGY_SLACK: f64 = 0.02;

/// Energy above `ENERGY_UNSTABLE` times the bound `E_0 + W` is growth no linearisation explains:
/// unstable. Between the slack and this it is a warning.
pub const ENERGY_UNSTABLE: f64 = 1.1;

/// A stability verdict, ordered from the best.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// The variant does not apply to this scene.
    NotApplicable,
    /// Finite, energy bounded by the work, every solve converged, no inverted element.
    Stable,
    /// Finite, but some solve did not converge, some element inverted, or the energy exceeded
    /// the work by more than [`ENERGY_SLACK`] and at most [`ENERGY_UNSTABLE`] times.
    Warning,
    /// A step failed or the energy grew past [`ENERGY_UNSTABLE`] times the work done.
    Unstable,
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Verdict::Stable => "stable",
            Verdict::Warning => "warning",
            Verdict::Unstable => "UNSTABLE",
            Verdict::NotApplicable => "not applicable",
        })
    }
}

/// One variant's run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct VariantResult {
    /// Short name ("stiffness x1000").
    pub name: String,
    /// What was changed, in words.
    pub change: String,
    /// The verdict.
    pub verdict: Verdict,
    /// Why: the reasons behind a warning, an unstable run or a variant that does not apply.
    pub reasons: Vec<String>,
    /// Steps asked for and steps taken.
    pub steps: usize,
    /// Steps taken.
    pub steps_run: usize,
    /// Every value finite.
    pub finite: bool,
    /// `max_t E_t / (E_0 + W_t)` over the steps where the work is positive.
    pub max_energy_ratio: f64,
    /// The energy stayed within the bound.
    pub energy_bounded: bool,
    /// Largest count of inverted elements in a step.
    pub max_inverted: usize,
    /// Steps whose solve did not converge.
    pub unconverged_steps: usize,
    /// Most CG iterations in a step.
    pub max_iterations: usize,
    /// The first step that failed or broke the energy bound, with why.
    pub first_failure: Option<(u64, String)>,
    /// Elements removed by the end.
    pub removed_elements: usize,
    /// Median ms per step.
    pub median_step_ms: f64,
    /// Per step taken: the energy `E_t`, J.
    pub energy_j: Vec<f64>,
    /// Per step taken: the bound `E_0 + W_t`, J.
    pub work_j: Vec<f64>,
}

impl VariantResult {
    /// A result with nothing run yet: stable until [`judge`] says otherwise.
    fn blank(name: String, change: String, steps: usize) -> Self {
        Self {
            name,
            change,
            verdict: Verdict::Stable,
            reasons: Vec::new(),
            steps,
            steps_run: 0,
            finite: true,
            max_energy_ratio: 0.0,
            energy_bounded: true,
            max_inverted: 0,
            unconverged_steps: 0,
            max_iterations: 0,
            first_failure: None,
            removed_elements: 0,
            median_step_ms: 0.0,
            energy_j: Vec::new(),
            work_j: Vec::new(),
        }
    }
}

/// A variant of the scene, built ([`variants`]).
pub struct Variant {
    /// Short name.
    pub name: String,
    /// What changes, in words.
    pub change: String,
    /// The scene to run and its steps, or why the variant does not apply.
    pub run: Result<(SceneSpec, usize), String>,
}

fn with_materials(spec: &SceneSpec, f: impl Fn(&Material) -> Material) -> Result<SceneSpec, String> {
    let materials: Vec<Material> = spec.model.materials.iter().map(f).collect();
    let model = Model::new(spec.model.mesh.clone(), materials).map_err(|e| e.to_string())?;
    Ok(SceneSpec { model, ..spec.clone() })
}

/// The motion run `factor` times as fast.
fn faster(motion: &InstrumentMotion, factor: f64) -> InstrumentMotion {
    match motion {
        InstrumentMotion::Keyframes(k) => InstrumentMotion::Keyframes(
            k.iter().map(|k| Keyframe { time_s: k.time_s / factor, pose: k.pose }).collect(),
        ),
        InstrumentMotion::Velocity { start, velocity_m_per_s, angular_velocity_rad_per_s } => {
            InstrumentMotion::Velocity {
                start: *start,
                velocity_m_per_s: velocity_m_per_s.map(|v| v * factor),
                angular_velocity_rad_per_s: angular_velocity_rad_per_s.map(|v| v * factor),
            }
        }
        InstrumentMotion::Pivot { start, pivot_m, axis, rate_rad_per_s } => InstrumentMotion::Pivot {
            start: *start,
            pivot_m: *pivot_m,
            axis: *axis,
            rate_rad_per_s: rate_rad_per_s * factor,
        },
        InstrumentMotion::Live(p) => InstrumentMotion::Live(*p),
    }
}

fn group_faster(m: &Motion, factor: f64) -> Motion {
    match *m {
        Motion::Fixed => Motion::Fixed,
        Motion::Translate { velocity_m_per_s } => {
            Motion::Translate { velocity_m_per_s: velocity_m_per_s.map(|v| v * factor) }
        }
        Motion::Rotate { centre_m, axis, rate_rad_per_s } => {
            Motion::Rotate { centre_m, axis, rate_rad_per_s: rate_rad_per_s * factor }
        }
    }
}

fn speed_up(spec: &SceneSpec, factor: f64) -> Result<SceneSpec, String> {
    let moves = spec.instruments.iter().any(|i| !matches!(i.motion, InstrumentMotion::Live(_)))
        || spec.groups.iter().any(|g| !matches!(g.motion, Motion::Fixed));
    if !moves {
        return Err("nothing moves: no scripted instrument and no moving group".into());
    }
    let mut s = spec.clone();
    for i in &mut s.instruments {
        i.motion = faster(&i.motion, factor);
    }
    for g in &mut s.groups {
        g.motion = group_faster(&g.motion, factor);
    }
    Ok(s)
}

fn unit(d: [f64; 3]) -> Option<[f64; 3]> {
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    (n > 1e-12).then(|| d.map(|v| v / n))
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Each instrument (or moving group) pushed along its direction of travel over the run, at a
/// constant speed, to half of the tissue's depth ahead of it: a push to 50% compression.
fn push_half(spec: &SceneSpec, duration_s: f64) -> Result<SceneSpec, String> {
    let rest = &spec.model.mesh.rest;
    let depth = |from: [f64; 3], dir: [f64; 3]| {
        rest.iter().map(|p| dot([p[0] - from[0], p[1] - from[1], p[2] - from[2]], dir)).fold(0.0, f64::max)
    };
    let mut s = spec.clone();
    let mut pushed = 0;
    for i in &mut s.instruments {
        if matches!(i.motion, InstrumentMotion::Live(_)) {
            continue;
        }
        let (a, b) = (i.motion.pose(0.0), i.motion.pose(duration_s));
        let d = [0, 1, 2].map(|k| b.position_m[k] - a.position_m[k]);
        let Some(dir) = unit(d) else { continue };
        let reach = depth(a.position_m, dir);
        if reach <= 0.0 {
            continue;
        }
        let speed = 0.5 * reach / duration_s;
        i.motion = InstrumentMotion::Velocity {
            start: a,
            velocity_m_per_s: dir.map(|v| v * speed),
            angular_velocity_rad_per_s: [0.0; 3],
        };
        pushed += 1;
    }
    for g in &mut s.groups {
        let Motion::Translate { velocity_m_per_s } = g.motion else { continue };
        let Some(dir) = unit(velocity_m_per_s) else { continue };
        let c = g.nodes.iter().fold([0.0; 3], |c, &n| {
            let p = rest[n as usize];
            [c[0] + p[0], c[1] + p[1], c[2] + p[2]]
        });
        let c = c.map(|v| v / g.nodes.len().max(1) as f64);
        let reach = depth(c, dir);
        if reach <= 0.0 {
            continue;
        }
        g.motion = Motion::Translate { velocity_m_per_s: dir.map(|v| v * 0.5 * reach / duration_s) };
        pushed += 1;
    }
    if pushed == 0 {
        return Err("nothing to push: no instrument or group translates over the run".into());
    }
    Ok(s)
}

/// The variants of the stability check, the scene itself first; `steps` at the scene's time
/// step (a time-step variant runs the same simulated time).
pub fn variants(spec: &SceneSpec, steps: usize) -> Vec<Variant> {
    let dt = spec.settings.dt_s;
    let duration = steps as f64 * dt;
    let mut out = vec![Variant { name: "scene".into(), change: "as it is".into(), run: Ok((spec.clone(), steps)) }];
    let mut add = |name: String, change: String, run: Result<(SceneSpec, usize), String>| {
        out.push(Variant { name, change, run });
    };
    for k in [0.1, 10.0, 1000.0] {
        add(
            format!("stiffness x{k}"),
            format!("every Young's modulus x{k} (fracture thresholds as they are)"),
            with_materials(spec, |m| Material { young_modulus_pa: m.young_modulus_pa * k, ..*m }).map(|s| (s, steps)),
        );
    }
    for nu in [0.45, 0.49, 0.499] {
        add(
            format!("Poisson {nu}"),
            format!("every Poisson ratio {nu} (nearly incompressible)"),
            with_materials(spec, |m| Material { poisson_ratio: nu, ..*m }).map(|s| (s, steps)),
        );
    }
    for (m, name) in [(0.25, "x0.25"), (5.0, "x5")] {
        let mut s = spec.clone();
        s.settings.dt_s = dt * m;
        let n = ((steps as f64 / m).round() as usize).max(1);
        add(
            format!("time step {name}"),
            format!("dt {} ms, {n} steps (same simulated time)", dt * m * 1e3),
            Ok((s, n)),
        );
    }
    add(
        "speed x10".into(),
        "instruments and moving groups 10x as fast".into(),
        speed_up(spec, 10.0).map(|s| (s, steps)),
    );
    add(
        "push to 50%".into(),
        format!("each instrument pushed along its travel to half the tissue's depth ahead of it over {duration:.2} s"),
        push_half(spec, duration).map(|s| (s, steps)),
    );
    let heavy = if spec.has_fracture() {
        with_materials(spec, |m| Material { fracture_threshold_pa: m.fracture_threshold_pa.map(|t| t / 10.0), ..*m })
            .map(|s| (s, steps))
    } else {
        Err("no region has a fracture threshold".into())
    };
    add("heavy fracture".into(), "every fracture threshold / 10".into(), heavy);
    out
}

/// Runs the variants of [`variants`] on `kind`.
pub fn check(
    spec: &SceneSpec,
    steps: usize,
    kind: BackendKind,
    progress: &(dyn Fn(Progress) + Sync),
    cancel: &AtomicBool,
) -> Result<Vec<VariantResult>, ReportError> {
    let vs = variants(spec, steps);
    let total = vs.len();
    let mut out = Vec::with_capacity(total);
    for (k, v) in vs.into_iter().enumerate() {
        progress(Progress { done: k, total, label: format!("stability: {}", v.name) });
        out.push(check_variant(v, kind, cancel)?);
    }
    Ok(out)
}

/// Runs one variant on `kind` (a variant that does not apply gives its verdict at once).
pub fn check_variant(v: Variant, kind: BackendKind, cancel: &AtomicBool) -> Result<VariantResult, ReportError> {
    let (name, change) = (v.name, v.change);
    let (spec, steps) = match v.run {
        Ok(run) => run,
        Err(why) => {
            let mut r = VariantResult::blank(name, change, 0);
            r.verdict = Verdict::NotApplicable;
            r.reasons.push(why);
            return Ok(r);
        }
    };
    let mut scene = super::open(spec, kind, &name)?;
    let mut check = RunCheck::new(&scene, 1);
    for _ in 0..steps {
        if cancel.load(Ordering::Relaxed) {
            return Err(ReportError::Cancelled);
        }
        let rep = match scene.step() {
            Ok(rep) => rep,
            Err(e) => {
                check.fail_next(e.to_string());
                break;
            }
        };
        if !check.record(&scene, &rep) {
            break;
        }
    }
    Ok(check.finish(name, change, steps))
}

/// The checks of a run, step by step: every value finite, the energy within the work done on
/// the tissue (module docs), the solves converged, no inverted element. [`check_variant`] runs
/// it on every step; `fissure run` on a scene's own run, with the energy evaluated every few
/// steps (the work is summed every step: it needs only the held nodes and the displacement).
pub struct RunCheck {
    dt: f64,
    gravity: Option<[f64; 3]>,
    /// The energy is evaluated every this many steps, and at the last ([`RunCheck::finish`]).
    every: usize,
    mass: Vec<f64>,
    /// The element mask, fetched again only when fracture removed elements.
    active: Vec<f64>,
    /// Positions after the last step recorded, and the step's (swapped each step).
    x0: Vec<f64>,
    x1: Vec<f64>,
    v: Vec<f64>,
    work_j: f64,
    /// The last step recorded and whether its energy was evaluated.
    last: Option<(u64, bool)>,
    result: VariantResult,
    ms: Vec<f64>,
    /// `(step, E_t, E_0 + W_t)` where the energy was evaluated.
    energies: Vec<(u64, f64, f64)>,
}

impl RunCheck {
    /// Starts at the rest state of `scene` (no step run yet), evaluating the energy every
    /// `every` steps (at least 1).
    pub fn new(scene: &ScenePipeline, every: usize) -> Self {
        let model = scene.backend().model();
        let x0 = model.rest_flat();
        Self {
            dt: scene.backend().settings().dt_s,
            gravity: scene.backend().settings().gravity_m_per_s2,
            every: every.max(1),
            mass: model.mass.clone(),
            active: scene.active(),
            x1: vec![0.0; x0.len()],
            v: vec![0.0; x0.len()],
            x0,
            work_j: 0.0,
            last: None,
            result: VariantResult::blank(String::new(), String::new(), 0),
            ms: Vec::new(),
            energies: Vec::new(),
        }
    }

    /// Records that the step after the last recorded failed (`why`): the run is not finite.
    pub fn fail_next(&mut self, why: String) {
        let step = self.last.map_or(0, |l| l.0) + 1;
        self.fail(step, why);
    }

    fn fail(&mut self, step: u64, why: String) {
        self.result.finite = false;
        self.result.first_failure.get_or_insert((step, why));
    }

    /// Records the step `rep` that `scene` just took. False when the run cannot go on (a
    /// non-finite position, energy or work: recorded as the first failure).
    pub fn record(&mut self, scene: &ScenePipeline, rep: &SceneReport) -> bool {
        let r = &mut self.result;
        let step = rep.step.step;
        r.steps_run += 1;
        self.ms.push(rep.phases.total_ms);
        r.max_inverted = r.max_inverted.max(rep.step.inverted_elements);
        r.unconverged_steps += usize::from(!rep.step.cg.converged);
        r.max_iterations = r.max_iterations.max(rep.step.cg.iterations);
        r.removed_elements = rep.removed_total;
        match scene.positions() {
            Ok(x) => self.x1.copy_from_slice(&x),
            Err(e) => {
                self.fail(step, e.to_string());
                return false;
            }
        }
        if !self.x1.iter().all(|v| v.is_finite()) {
            self.fail(step, "non-finite positions".into());
            return false;
        }
        let (x0, x1) = (&self.x0, &self.x1);
        // Work on the tissue this step: the supports' forces on their nodes' displacement, and
        // gravity on every node's (masses before any removal this step).
        let backend = scene.backend();
        for g in backend.groups() {
            for node in g.nodes.iter().copied().chain(g.sliding.iter().map(|s| s.node)) {
                let f = backend.constraint_force(node);
                let k = 3 * node as usize;
                self.work_j -= (0..3).map(|a| f[a] * (x1[k + a] - x0[k + a])).sum::<f64>();
            }
        }
        if let Some(g) = self.gravity {
            self.work_j += self
                .mass
                .iter()
                .enumerate()
                .map(|(n, m)| m * (0..3).map(|a| g[a] * (x1[3 * n + a] - x0[3 * n + a])).sum::<f64>())
                .sum::<f64>();
        }
        let model = backend.model();
        if rep.removed_elements > 0 {
            self.active = scene.active();
            self.mass = model.active_mass(&self.active);
        }
        let evaluate = self.result.steps_run.is_multiple_of(self.every);
        self.last = Some((step, evaluate));
        if evaluate && !self.evaluate(model, step) {
            return false;
        }
        std::mem::swap(&mut self.x0, &mut self.x1);
        true
    }

    /// The energy at `step` from `x1` (and the velocity from `x0`), against the work so far.
    fn evaluate(&mut self, model: &Model, step: u64) -> bool {
        for ((v, a), b) in self.v.iter_mut().zip(&self.x1).zip(&self.x0) {
            *v = (a - b) / self.dt;
        }
        let en = model.energy(&self.x1, &self.v, &self.active, &self.mass);
        let (total, work) = (en.kinetic_j + en.elastic_j, self.work_j);
        if !total.is_finite() || !work.is_finite() {
            self.fail(step, format!("non-finite energy {total:e} J or work {work:e} J"));
            return false;
        }
        self.energies.push((step, total, work));
        true
    }

    /// Evaluates the energy at the last step recorded if the schedule left it out (`scene` is
    /// the one recorded, still at that step).
    pub fn evaluate_last(&mut self, scene: &ScenePipeline) {
        if let Some((step, false)) = self.last
            && self.result.finite
        {
            // `record` swapped the last step's positions into `x0` and kept the step before's.
            std::mem::swap(&mut self.x0, &mut self.x1);
            self.evaluate(scene.backend().model(), step);
            std::mem::swap(&mut self.x0, &mut self.x1);
            self.last = Some((step, true));
        }
    }

    /// The first step that failed or could not be rated (non-finite values), with why.
    pub fn first_failure(&self) -> Option<&(u64, String)> {
        self.result.first_failure.as_ref()
    }

    /// `(step, E_t, E_0 + W_t)` at the steps where the energy was evaluated.
    pub fn energies(&self) -> &[(u64, f64, f64)] {
        &self.energies
    }

    /// The result of the steps recorded, judged ([`Verdict`]).
    pub fn finish(self, name: String, change: String, steps: usize) -> VariantResult {
        let mut r = self.result;
        r.name = name;
        r.change = change;
        r.steps = steps;
        r.median_step_ms = median_of(&self.ms).unwrap_or(0.0);
        r.energy_j = self.energies.iter().map(|e| e.1).collect();
        r.work_j = self.energies.iter().map(|e| e.2).collect();
        let steps: Vec<u64> = self.energies.iter().map(|e| e.0).collect();
        judge(&mut r, &steps);
        r
    }
}

/// The largest `E_t / (E_0 + W_t)` over the steps with positive work (`f64::MAX` where energy
/// exceeds a bound of no work, or is not finite), and the first step whose
/// energy exceeds the bound (with [`ENERGY_SLACK`] of the run's largest bound and a rounding
/// floor), from the per-step energies and bounds of `r`.
pub fn energy_bound(steps: &[u64], energy_j: &[f64], bound_j: &[f64]) -> (f64, Option<(u64, String)>) {
    let peak = bound_j.iter().copied().fold(0.0, f64::max);
    // The floor: rounding of the energy sum, far below any physical energy of a tissue.
    let slack = ENERGY_SLACK * peak + 1e-15;
    let mut ratio: f64 = 0.0;
    let mut first = None;
    for ((&step, &e), &w) in steps.iter().zip(energy_j).zip(bound_j) {
        if w > 1e-12 * peak && w > 0.0 {
            ratio = ratio.max(e / w);
        }
        if !(e <= w + slack) {
            // Energy with no work to bound it (or not finite): no ratio measures that.
            if !(w > 1e-12 * peak && w > 0.0 && e.is_finite()) {
                ratio = f64::MAX;
            }
            if first.is_none() {
                first = Some((step, format!("energy {e:.3e} J exceeds the work done {w:.3e} J")));
            }
        }
    }
    (ratio, first)
}

/// Sets the verdict and its reasons from what the run recorded.
fn judge(r: &mut VariantResult, steps: &[u64]) {
    let (ratio, past) = energy_bound(steps, &r.energy_j, &r.work_j);
    r.max_energy_ratio = ratio;
    r.energy_bounded = past.is_none();
    if r.first_failure.is_none() {
        r.first_failure = past;
    }
    r.verdict = Verdict::Stable;
    r.reasons.clear();
    if !r.finite {
        r.verdict = Verdict::Unstable;
        r.reasons.push("a step failed".into());
    }
    if !r.energy_bounded {
        if r.max_energy_ratio > ENERGY_UNSTABLE {
            r.verdict = Verdict::Unstable;
            r.reasons.push(if r.max_energy_ratio == f64::MAX {
                "energy with no positive work done on the tissue to bound it".into()
            } else {
                format!("energy grew past the work done (max E / W {:.3})", r.max_energy_ratio)
            });
        } else {
            r.verdict = r.verdict.max(Verdict::Warning);
            r.reasons.push(format!(
                "energy up to {:.1}% above the work done (past the {}% slack, within {}x)",
                100.0 * (r.max_energy_ratio - 1.0),
                100.0 * ENERGY_SLACK,
                ENERGY_UNSTABLE
            ));
        }
    }
    if r.unconverged_steps > 0 {
        r.verdict = r.verdict.max(Verdict::Warning);
        r.reasons.push(format!("{} of {} steps did not converge", r.unconverged_steps, r.steps_run));
    }
    if r.max_inverted > 0 {
        r.verdict = r.verdict.max(Verdict::Warning);
        r.reasons.push(format!("up to {} inverted elements in a step", r.max_inverted));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(energy_j: Vec<f64>, work_j: Vec<f64>) -> VariantResult {
        let n = energy_j.len();
        VariantResult { steps_run: n, energy_j, work_j, ..VariantResult::blank("t".into(), String::new(), n) }
    }

    #[test]
    fn energy_past_the_work_is_unstable_at_its_first_step() {
        let mut r = result(vec![0.5, 0.9, 1.5, 3.0], vec![1.0, 1.0, 1.0, 1.0]);
        judge(&mut r, &[1, 2, 3, 4]);
        assert_eq!(r.verdict, Verdict::Unstable);
        assert_eq!(r.first_failure.as_ref().map(|f| f.0), Some(3));
        assert!((r.max_energy_ratio - 3.0).abs() < 1e-12);
        // A little past the slack warns.
        let mut r = result(vec![0.5, 1.05], vec![1.0, 1.0]);
        judge(&mut r, &[1, 2]);
        assert_eq!(r.verdict, Verdict::Warning, "{:?}", r.reasons);
        assert!(r.reasons[0].contains("5.0% above"), "{:?}", r.reasons);
        // Within the slack it is not.
        let mut r = result(vec![0.5, 1.0 + 0.5 * ENERGY_SLACK], vec![1.0, 1.0]);
        judge(&mut r, &[1, 2]);
        assert_eq!(r.verdict, Verdict::Stable, "{:?}", r.reasons);
    }

    #[test]
    fn energy_without_work_is_unstable_and_rounding_is_not() {
        let mut r = result(vec![1e-30, 1e-6], vec![0.0, 0.0]);
        judge(&mut r, &[1, 2]);
        assert_eq!(r.verdict, Verdict::Unstable);
        assert_eq!(r.first_failure.map(|f| f.0), Some(2));
        let mut r = result(vec![3.5e-32], vec![0.0]);
        judge(&mut r, &[1]);
        assert_eq!(r.verdict, Verdict::Stable);
    }

    #[test]
    fn unconverged_or_inverted_warns_and_a_failed_step_is_unstable() {
        let mut r = result(vec![0.5], vec![1.0]);
        r.unconverged_steps = 2;
        judge(&mut r, &[1]);
        assert_eq!(r.verdict, Verdict::Warning);
        assert!(r.reasons[0].contains("did not converge"), "{:?}", r.reasons);
        let mut r = result(vec![0.5], vec![1.0]);
        r.max_inverted = 3;
        judge(&mut r, &[1]);
        assert_eq!(r.verdict, Verdict::Warning);
        let mut r = result(vec![0.5], vec![1.0]);
        r.finite = false;
        r.unconverged_steps = 1;
        judge(&mut r, &[1]);
        assert_eq!(r.verdict, Verdict::Unstable);
        assert_eq!(r.reasons.len(), 2, "every reason is given: {:?}", r.reasons);
    }

    /// The energy evaluated every 20 steps and at the last is the every-step check's at those
    /// steps, and the work is summed the same way in between.
    #[test]
    fn a_check_every_few_steps_rates_the_same_energies_at_its_steps() {
        let spec = crate::scenes::built_in("blunt-dissection", 0.5).expect("built-in").expect("scene builds");
        let run = |every: usize| {
            let mut scene = crate::report::open(spec.clone(), BackendKind::Cpu, "t").expect("scene");
            let mut check = RunCheck::new(&scene, every);
            // The blades reach the tissue at about step 40.
            for _ in 0..55 {
                let rep = scene.step().expect("step");
                assert!(check.record(&scene, &rep));
            }
            check.evaluate_last(&scene);
            check.evaluate_last(&scene);
            let energies = check.energies().to_vec();
            (energies, check.finish("t".into(), String::new(), 55))
        };
        let (all, r_all) = run(1);
        let (few, r_few) = run(20);
        assert_eq!(all.len(), 55);
        assert_eq!(few.iter().map(|e| e.0).collect::<Vec<_>>(), [20, 40, 55], "the schedule and the last step, once");
        for e in &few {
            let same = all.iter().find(|a| a.0 == e.0).expect("the step is in the every-step check");
            assert_eq!(same, e, "step {}", e.0);
        }
        assert!(few.iter().any(|e| e.1 > 0.0 && e.2 > 0.0), "something moved: {few:?}");
        assert_eq!(r_all.verdict, Verdict::Stable, "{:?}", r_all.reasons);
        assert_eq!(r_few.verdict, Verdict::Stable, "{:?}", r_few.reasons);
        assert!(r_few.max_energy_ratio <= r_all.max_energy_ratio);
    }

    #[test]
    fn a_nan_energy_breaks_the_bound() {
        let (_, past) = energy_bound(&[1], &[f64::NAN], &[1.0]);
        assert!(past.is_some());
    }
}
