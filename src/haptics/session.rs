//! Physics and the haptic loop together, for one device driving one instrument.
//!
//! Each physics step takes the device's newest pose as the instrument's pose at the step's
//! end (the sweep from the previous one is tested for capture), steps, and leaves a
//! [`LocalModel`] (reaction, condensed stiffness, proxy). Between steps the haptic loop renders
//! that model at the device's pose ([`Renderer`]). Two clocks:
//!
//! - [`run_simulated`]: deterministic, in simulated time. The haptic samples of step `k`'s
//!   period use the model of step `k - 1`, as on a real-time run where a step takes its whole
//!   period to compute; for tests and for the prediction figures.
//! - [`run_wall_clock`]: the haptic loop on its own thread at its rate in wall-clock time, the
//!   physics on the calling thread as fast as it can (never ahead of real time); what a
//!   training app runs, and what the loop-period figures come from.

use std::time::{Duration, Instant};

use serde::Serialize;

use super::{
    Condensed, HapticDevice, HapticLoop, HapticsError, LocalModel, Proxy, RenderSettings, Renderer, Sample,
    condensed_stiffness, condensed_wrench, point_stiffness,
};
use crate::backend::BackendError;
use crate::contact::InstrumentPose;
use crate::pipeline::{ScenePipeline, SceneReport};

/// How far from the blade the proxy looks for the nearest tissue surface node, metres.
pub const PROXY_RANGE_M: f64 = 0.005;

/// What one physics step left for the haptic loop.
#[derive(Clone, Debug, Serialize)]
pub struct PhysicsRecord {
    /// Step number.
    pub step: u64,
    /// Simulated time at its end, seconds.
    pub time_s: f64,
    /// Wall-clock time at which its model was ready, seconds from the start (simulated runs:
    /// the end of its period).
    pub ready_s: f64,
    /// Its model.
    pub model: LocalModel,
    /// The condensed stiffness as computed (before symmetrising and clamping), N/m.
    pub raw_stiffness_n_per_m: [[f64; 3]; 3],
    /// CG iterations of the three stiffness solves.
    pub stiffness_iterations: usize,
    /// Whether all three converged.
    pub stiffness_converged: bool,
    /// Contact nodes of the instrument.
    pub contact_nodes: usize,
    /// The step had a contact event (a node of the instrument captured or released) or
    /// removed elements: a change no local model foresees.
    pub event: bool,
    /// Milliseconds the step took (the scene step, then the stiffness).
    pub step_ms: f64,
    /// Milliseconds the condensed stiffness took.
    pub stiffness_ms: f64,
}

/// A run's logs.
#[derive(Clone, Debug, Default, Serialize)]
pub struct HapticRun {
    /// Physics steps, in order.
    pub physics: Vec<PhysicsRecord>,
    /// Haptic samples, in order.
    pub samples: Vec<Sample>,
    /// Wall-clock period of each haptic loop iteration, seconds (wall-clock runs only).
    pub periods_s: Vec<f64>,
    /// Whether the condensed stiffness was available (false on a backend that cannot give the
    /// system's rows or solve with it; the loop then renders the held force plus the proxy).
    pub stiffness_available: bool,
}

impl HapticRun {
    /// How well each step's local model predicts the next step's reaction: per step pair
    /// with contact in both and a force over `floor` of the peak, `|f_k(p_{k+1}, t_{k+1}) -
    /// f_{k+1}| / |f_{k+1}|`, and the same for holding the force (`|f_k - f_{k+1}| /
    /// |f_{k+1}|`). `events`: `Some(false)` only the pairs whose second step had no event,
    /// `Some(true)` only those that had one, `None` all.
    pub fn prediction_errors(&self, floor: f64, events: Option<bool>) -> (Vec<f64>, Vec<f64>) {
        let norm = |a: [f64; 3]| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        let diff = |a: [f64; 3], b: [f64; 3]| norm([a[0] - b[0], a[1] - b[1], a[2] - b[2]]);
        let peak = self.physics.iter().map(|p| norm(p.model.force_n)).fold(0.0, f64::max);
        let (mut local, mut hold) = (Vec::new(), Vec::new());
        for w in self.physics.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let fb = norm(b.model.force_n);
            if a.contact_nodes == 0
                || b.contact_nodes == 0
                || fb <= floor * peak
                || fb == 0.0
                || events.is_some_and(|e| e != b.event)
            {
                continue;
            }
            // At step k+1's pose: its translation and, for a 6-DOF model, its orientation.
            let q = b.model.rotation.map_or([1.0, 0.0, 0.0, 0.0], |r| r.orientation);
            let (predicted, _) = a.model.wrench_at(b.model.position_m, q, b.model.pose_time_s);
            local.push(diff(predicted, b.model.force_n) / fb);
            hold.push(diff(a.model.force_n, b.model.force_n) / fb);
        }
        (local, hold)
    }

    /// Energy the environment absorbed over the run as the device felt it, joules: each force
    /// (and rendered torque) held over the motion to the next sample, `-sum F_{n-1} . (p_n -
    /// p_{n-1}) + tau_{n-1} . dtheta_n`; and the largest magnitude of one sample's term.
    pub fn absorbed_energy_j(&self) -> (f64, f64) {
        let (mut e, mut one): (f64, f64) = (0.0, 0.0);
        for w in self.samples.windows(2) {
            let mut de: f64 = -(0..3).map(|k| w[0].force_n[k] * (w[1].position_m[k] - w[0].position_m[k])).sum::<f64>();
            if w[0].torque_rendered {
                let th = super::model::rotation_between(w[0].orientation, w[1].orientation);
                de -= (0..3).map(|k| w[0].torque_n_m[k] * th[k]).sum::<f64>();
            }
            e += de;
            one = one.max(de.abs());
        }
        (e, one)
    }
}

/// Which instrument the device drives and how the loop renders.
#[derive(Clone, Debug)]
pub struct SessionSettings {
    /// The instrument, by index in the scene.
    pub instrument: usize,
    /// Rendering.
    pub render: RenderSettings,
    /// Physics steps to run.
    pub steps: usize,
    /// Relative tolerance of the condensed-stiffness solves (`None`: the step's). A few
    /// per cent of error in `S` is a few per cent of the force change between steps.
    pub stiffness_rel_tol: Option<f64>,
    /// Start the condensed-stiffness solves from the last step's solutions (else from zero;
    /// off only to measure what the warm start saves).
    pub stiffness_warm_start: bool,
    /// Wall-clock runs: how long the physics waits for the device's first pose, seconds
    /// (a bridge with no client), before the run stops with [`HapticsError::NoDevice`].
    pub wait_for_device_s: f64,
    /// Model the instrument's rotation too (a device that reads its orientation): six
    /// condensed-stiffness solves per step instead of three, and a force and torque that
    /// follow the rotation between steps ([`LocalModel::with_rotation`]).
    pub rotation: bool,
}

/// Builds each physics step's local model for one instrument (what the physics side keeps
/// from step to step: the previous model for the drift, whether the backend gives a condensed
/// stiffness).
pub struct ModelBuilder {
    instrument: usize,
    limits: super::DeviceLimits,
    rel_tol: Option<f64>,
    warm_start: bool,
    /// Whether the backend gave a condensed stiffness (unknown before the first contact).
    pub stiffness: Option<bool>,
    /// Model the rotation too ([`SessionSettings::rotation`]).
    pub rotation: bool,
    /// The last model, with its contact node count and how many of them slid.
    previous: Option<(LocalModel, usize, usize)>,
    /// The last step's condensed-stiffness solutions: this step's starting guesses.
    guess: Vec<Vec<f64>>,
}

impl ModelBuilder {
    /// A builder for instrument `instrument` (index in the scene) and a device with `limits`;
    /// `rel_tol`: the condensed-stiffness solves' tolerance (`None`: the step's).
    pub fn new(instrument: usize, limits: super::DeviceLimits, rel_tol: Option<f64>) -> Self {
        Self {
            instrument,
            limits,
            rel_tol,
            warm_start: true,
            stiffness: None,
            rotation: false,
            previous: None,
            guess: Vec::new(),
        }
    }

    /// The local model of the last step for the instrument driven to `pose` (read at loop
    /// time `pose_time_s`), with its condensed stiffness and the milliseconds that took (the
    /// condensed stiffness, the drift and the proxy).
    pub fn build(
        &mut self,
        scene: &mut ScenePipeline,
        pose: InstrumentPose,
        pose_time_s: f64,
        report: &SceneReport,
    ) -> Result<(LocalModel, Condensed, f64), BackendError> {
        let i = self.instrument;
        let Some(contact) = &scene.contact else {
            return Ok((LocalModel::default(), Condensed::default(), 0.0));
        };
        let name = contact.instruments[i].name.clone();
        let nodes = contact.num_contact_nodes(i);
        let reaction = report.step.reactions.iter().find(|g| g.name == name);
        let (force, torque) = reaction.map_or(([0.0; 3], [0.0; 3]), |g| (g.force_n, g.torque_n_m));
        let t = Instant::now();
        let group = scene.backend().groups().iter().position(|g| g.name == name);
        let mut wrench = None;
        let condensed = match (group, self.stiffness) {
            (Some(g), None | Some(true)) if nodes > 0 => {
                let guess = (self.warm_start && !self.guess.is_empty()).then_some(&self.guess[..]);
                let solved = if self.rotation {
                    condensed_wrench(scene.backend_mut(), g, self.rel_tol, guess).map(|w| {
                        wrench = Some(w.stiffness);
                        Condensed::from(w)
                    })
                } else {
                    condensed_stiffness(scene.backend_mut(), g, self.rel_tol, guess)
                };
                match solved {
                    Ok(mut c) => {
                        self.stiffness = Some(true);
                        self.guess = std::mem::take(&mut c.solutions);
                        c
                    }
                    Err(BackendError::Unsupported { .. }) => {
                        self.stiffness = Some(false);
                        Condensed::default()
                    }
                    Err(e) => return Err(e),
                }
            }
            _ => Condensed::default(),
        };
        let mut model = LocalModel::new(
            report.step.step,
            pose.position_m,
            pose_time_s,
            force,
            torque,
            condensed.stiffness_n_per_m,
            &self.limits,
        );
        if self.rotation {
            model = model.with_rotation(pose.orientation, wrench.unwrap_or([[0.0; 6]; 6]), &self.limits);
        }
        // The same patch: as many nodes, as many of them sliding (a new node is held for its
        // first step, then slides), nothing captured, released or broken.
        let sliding = report.contact.per_instrument.get(i).map_or(0, |c| c.sliding);
        if let Some((prev, prev_nodes, prev_sliding)) = &self.previous {
            let same = nodes > 0 && nodes == *prev_nodes && sliding == *prev_sliding && !had_event(report, i);
            model.set_drift(prev, same);
        }
        if nodes == 0
            && let Some((node, gap, normal)) = scene.nearest_surface(i, pose, PROXY_RANGE_M)?
            && let Some((k, _)) = point_stiffness(scene.backend_mut(), node, normal, self.rel_tol)?
        {
            let k = k.min(self.limits.max_stiffness_n_per_m);
            model.proxy = Some(Proxy { normal, gap_m: gap, stiffness_n_per_m: k });
        }
        let stiffness_ms = t.elapsed().as_secs_f64() * 1e3;
        self.previous = Some((model, nodes, sliding));
        Ok((model, condensed, stiffness_ms))
    }
}

fn record(
    step: &SceneReport,
    model: LocalModel,
    c: &Condensed,
    nodes: usize,
    ready_s: f64,
    ms: (f64, f64),
) -> PhysicsRecord {
    PhysicsRecord {
        step: step.step.step,
        time_s: step.step.time_s,
        ready_s,
        model,
        raw_stiffness_n_per_m: c.stiffness_n_per_m,
        stiffness_iterations: c.solves.iter().chain(&c.rotation_solves).map(|s| s.iterations).sum(),
        stiffness_converged: c.solves.iter().chain(&c.rotation_solves).all(|s| s.converged || s.iterations == 0),
        contact_nodes: nodes,
        event: false,
        step_ms: ms.0,
        stiffness_ms: ms.1,
    }
}

/// Whether step `report` captured or released a node of instrument `i` or removed elements.
fn had_event(report: &SceneReport, i: usize) -> bool {
    let counts = report.contact.per_instrument.get(i).copied().unwrap_or_default();
    counts.captured > 0 || counts.released > 0 || report.removed_elements > 0
}

fn contact_nodes(scene: &ScenePipeline, i: usize) -> usize {
    scene.contact.as_ref().map_or(0, |c| c.num_contact_nodes(i))
}

/// Runs `settings.steps` physics steps with the device driving instrument
/// `settings.instrument`, in simulated time (see the module's doc).
pub fn run_simulated(
    scene: &mut ScenePipeline,
    device: &mut dyn HapticDevice,
    settings: &SessionSettings,
) -> Result<HapticRun, HapticsError> {
    let i = check_instrument(scene, settings.instrument)?;
    let limits = device.limits();
    settings.render.validate(&limits).map_err(HapticsError::Settings)?;
    let dt = scene.backend().settings().dt_s;
    let per_step = ((settings.render.rate_hz * dt).round() as usize).max(1);
    let h = dt / per_step as f64;
    let mut renderer = Renderer::new(settings.render, limits);
    let mut run = HapticRun::default();
    let mut builder = ModelBuilder::new(i, limits, settings.stiffness_rel_tol);
    builder.warm_start = settings.stiffness_warm_start;
    builder.rotation = settings.rotation;
    let t0 = scene.time_s();
    let mut previous = device.read_pose(t0).unwrap_or_else(|| current_pose(scene, i, t0));
    for _ in 0..settings.steps {
        let t_start = scene.time_s();
        let t_end = t_start + dt;
        // The pose the device has when the step starts is the step's end pose.
        let pose = device.read_pose(t_start).unwrap_or(previous);
        if let Some(c) = &mut scene.contact {
            c.drive(i, t_start, previous, t_end, pose);
        }
        previous = pose;
        let t = Instant::now();
        let report = scene.step()?;
        let step_ms = t.elapsed().as_secs_f64() * 1e3;
        let (model, condensed, stiffness_ms) = builder.build(scene, pose, t_start, &report)?;
        for j in 1..=per_step {
            let ts = t_start + j as f64 * h;
            let p = device.read_pose(ts).unwrap_or(pose);
            let s = renderer.sample_pose(ts, p.position_m, Some(p.orientation));
            device.write_force(ts, s.force_n, s.torque_n_m);
            run.samples.push(s);
        }
        renderer.set_model(model, t_end);
        let nodes = contact_nodes(scene, i);
        let mut rec = record(&report, model, &condensed, nodes, t_end - t0, (step_ms, stiffness_ms));
        rec.event = had_event(&report, i);
        run.physics.push(rec);
    }
    run.stiffness_available = builder.stiffness.unwrap_or(true);
    Ok(run)
}

/// The instrument index if the scene has it.
fn check_instrument(scene: &ScenePipeline, i: usize) -> Result<usize, HapticsError> {
    let n = scene.contact.as_ref().map_or(0, |c| c.instruments.len());
    if i < n {
        Ok(i)
    } else {
        Err(HapticsError::Settings(format!("instrument = {i}: expected an instrument of the scene, which has {n}")))
    }
}

fn current_pose(scene: &ScenePipeline, i: usize, t_s: f64) -> InstrumentPose {
    scene.contact.as_ref().map_or(InstrumentPose { position_m: [0.0; 3], orientation: [1.0, 0.0, 0.0, 0.0] }, |c| {
        c.instruments[i].motion.pose(t_s)
    })
}

/// Runs `settings.steps` physics steps on the calling thread and the haptic loop on its own
/// thread in wall-clock time (see the module's doc). The device moves to the loop's thread for
/// the run and is given back with the logs.
pub fn run_wall_clock<D: HapticDevice + 'static>(
    scene: &mut ScenePipeline,
    device: D,
    settings: &SessionSettings,
) -> Result<(HapticRun, D), HapticsError> {
    let i = check_instrument(scene, settings.instrument)?;
    let limits = device.limits();
    let dt = scene.backend().settings().dt_s;
    // Reserved so that the loop does not allocate while it runs; capped at ten minutes at the
    // rate (a longer run grows its log).
    let expected = ((settings.steps as f64 * dt * settings.render.rate_hz * 2.0) as usize + 1024)
        .min((600.0 * settings.render.rate_hz) as usize);
    let haptic = HapticLoop::spawn(device, settings.render, true, expected, 0)?;
    let link = haptic.handle();
    let mut run = HapticRun::default();
    let mut builder = ModelBuilder::new(i, limits, settings.stiffness_rel_tol);
    builder.warm_start = settings.stiffness_warm_start;
    builder.rotation = settings.rotation;
    let mut previous: Option<InstrumentPose> = None;
    let result: Result<(), HapticsError> = (|| {
        for _ in 0..settings.steps {
            // Never ahead of real time: the step ending at t_end starts at wall time t_start.
            let t_start = scene.time_s();
            let ahead = t_start - link.time_s();
            if ahead > 0.0 {
                std::thread::sleep(Duration::from_secs_f64(ahead));
            }
            let (pose, pose_time) = loop {
                if let Some(p) = link.pose() {
                    break (p, link.time_s());
                }
                if haptic.is_finished() {
                    return Ok(());
                }
                if previous.is_none() && link.time_s() > settings.wait_for_device_s {
                    return Err(HapticsError::NoDevice(settings.wait_for_device_s));
                }
                std::thread::sleep(Duration::from_millis(1));
            };
            let from = previous.unwrap_or(pose);
            if let Some(c) = &mut scene.contact {
                c.drive(i, t_start, from, t_start + dt, pose);
            }
            previous = Some(pose);
            let t = Instant::now();
            let report = scene.step()?;
            let step_ms = t.elapsed().as_secs_f64() * 1e3;
            let (model, condensed, stiffness_ms) = builder.build(scene, pose, pose_time, &report)?;
            link.set_model(model);
            let nodes = contact_nodes(scene, i);
            let mut rec = record(&report, model, &condensed, nodes, link.time_s(), (step_ms, stiffness_ms));
            rec.event = had_event(&report, i);
            run.physics.push(rec);
        }
        Ok(())
    })();
    let log = haptic.stop();
    result?;
    let log = log?;
    run.samples = log.samples;
    run.periods_s = log.periods_s;
    run.stiffness_available = builder.stiffness.unwrap_or(true);
    Ok((run, log.device))
}
