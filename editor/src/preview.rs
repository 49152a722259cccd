//! The preview: the scene's pipeline stepping on its own thread, so the UI stays responsive.
//! The UI sends commands; the thread sends back one frame per step with what the viewport and
//! the readouts need. On the GPU backend the frame carries no positions: the viewport draws the
//! simulator's displacement buffer directly.
//!
//! With an instrument driven by the mouse, the runtime's haptic loop runs too, at 1 kHz on a
//! thread of its own, with the mouse as its device: each step leaves the instrument's local
//! contact model ([`fissure::haptics::ModelBuilder`]) and the loop renders it at the mouse's
//! pose; the UI draws and plots the loop's force.

use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use fissure::backend::{BackendKind, GpuDevice};
use fissure::contact::InstrumentPose;
use fissure::haptics::{DeviceLimits, HapticDevice, HapticLoop, LoopHandle, ModelBuilder, RenderSettings, Sample};
use fissure::pipeline::ScenePipeline;
use fissure::scene::SceneSpec;

/// What the UI asks of the preview thread.
#[derive(Clone, Debug)]
pub enum Command {
    /// Run continuously.
    Play,
    /// Stop after the current step.
    Pause,
    /// Run this many steps, then pause.
    Step(usize),
    /// Simulated seconds per wall second (`f64::INFINITY`: as fast as it goes).
    Speed(f64),
    /// Pose of a live-driven instrument (index into the scene's instruments).
    LivePose(usize, InstrumentPose),
    /// Whether frames should carry element stress ratios (stress colouring).
    WantStress(bool),
}

/// Per-step readout.
#[derive(Clone, Debug, Default)]
pub struct StepInfo {
    /// Steps done.
    pub step: u64,
    /// Simulated time, s.
    pub time_s: f64,
    /// Wall time of the step, ms.
    pub ms: f64,
    /// CG iterations.
    pub iterations: usize,
    /// Final relative residual.
    pub residual: f64,
    /// Whether CG converged.
    pub converged: bool,
    /// Elements removed so far.
    pub removed_total: usize,
    /// Contact nodes held.
    pub contact_nodes: usize,
    /// Reaction force on each instrument (the haptic force), N, in instrument order.
    pub instrument_force_n: Vec<[f64; 3]>,
    /// Instrument poses at the end of the step.
    pub instrument_poses: Vec<InstrumentPose>,
    /// Inverted elements.
    pub inverted: usize,
}

/// One step's frame.
#[derive(Clone, Debug, Default)]
pub struct Frame {
    /// Readout.
    pub info: StepInfo,
    /// Displacements (f32, flat) on the CPU backend; none on the GPU backend.
    pub displacements: Option<Vec<f32>>,
    /// The element mask, when elements were removed this step.
    pub active: Option<Vec<f64>>,
    /// Stress ratios per element, when asked for and the scene has a fracture stage.
    pub stress: Option<Vec<f32>>,
    /// A step failed (the preview pauses).
    pub error: Option<String>,
}

/// Haptic samples the UI keeps for its plot (2 s at 1 kHz).
const RECENT_SAMPLES: usize = 2000;

/// The mouse as a haptic device: its pose is the drive tool's; the force it is sent is what
/// the UI draws (from the loop's recent samples).
pub struct MouseDevice {
    pose: Arc<Mutex<Option<InstrumentPose>>>,
}

impl HapticDevice for MouseDevice {
    fn limits(&self) -> DeviceLimits {
        DeviceLimits::default()
    }

    fn read_pose(&mut self, _time_s: f64) -> Option<InstrumentPose> {
        *self.pose.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn write_force(&mut self, _time_s: f64, _force_n: [f64; 3], _torque_n_m: [f64; 3]) {}
}

/// The haptic loop of a mouse-driven instrument.
struct MouseHaptics {
    haptic: HapticLoop<MouseDevice>,
    pose: Arc<Mutex<Option<InstrumentPose>>>,
    instrument: usize,
}

/// What the preview thread needs to feed the haptic loop.
struct HapticFeed {
    instrument: usize,
    builder: ModelBuilder,
    link: LoopHandle,
}

/// A running preview.
pub struct Preview {
    tx: Sender<Command>,
    rx: Receiver<Frame>,
    handle: Option<JoinHandle<()>>,
    /// The simulator's displacement buffer when it runs on the GPU.
    pub gpu_displacements: Option<eframe::wgpu::Buffer>,
    /// Which backend it runs on, and why when not the one asked for.
    pub backend: String,
    /// The scene's instrument names.
    pub instruments: Vec<String>,
    haptics: Option<MouseHaptics>,
}

impl Preview {
    /// Starts the scene on `kind`, paused. `gpu` is the renderer's device for the GPU backend.
    /// `live`: the instrument the mouse drives, which gets the haptic loop.
    pub fn start(
        spec: SceneSpec,
        kind: BackendKind,
        gpu: Option<GpuDevice>,
        live: Option<usize>,
    ) -> Result<Self, String> {
        let instruments: Vec<String> = spec.instruments.iter().map(|i| i.name.clone()).collect();
        let (haptics, feed) = match live.and_then(|i| spec.instruments.get(i).map(|inst| (i, inst.motion.pose(0.0)))) {
            Some((i, pose)) => {
                let pose = Arc::new(Mutex::new(Some(pose)));
                let device = MouseDevice { pose: Arc::clone(&pose) };
                let haptic = HapticLoop::spawn(device, RenderSettings::default(), false, 0, RECENT_SAMPLES)
                    .map_err(|e| e.to_string())?;
                let feed = HapticFeed {
                    instrument: i,
                    builder: ModelBuilder::new(i, DeviceLimits::default(), Some(1e-3)),
                    link: haptic.handle(),
                };
                (Some(MouseHaptics { haptic, pose, instrument: i }), Some(feed))
            }
            None => (None, None),
        };
        let dt = spec.settings.dt_s;
        // The first step's setup is left to the preview thread (40-80 ms on the blunt
        // dissection), so that starting a preview does not hold the UI up for it.
        let (pipeline, fallback) = ScenePipeline::new_unprepared_on(spec, kind, gpu).map_err(|e| e.to_string())?;
        let backend = match fallback {
            Some(why) => why,
            None => pipeline.backend().describe(),
        };
        // The GPU backend's own displacement buffer is drawn directly (no copy back).
        let gpu_displacements = pipeline.backend().gpu_displacement().cloned();
        let (tx, thread_rx) = mpsc::channel();
        let (thread_tx, rx) = mpsc::channel();
        let handle = std::thread::Builder::new()
            .name("fissure-preview".into())
            .spawn(move || run(pipeline, dt, thread_rx, thread_tx, feed))
            .map_err(|e| format!("starting the preview thread: {e}"))?;
        Ok(Self { tx, rx, handle: Some(handle), gpu_displacements, backend, instruments, haptics })
    }

    /// Moves the mouse-driven instrument `i` to `pose`: the next step's pose, and at once the
    /// haptic loop's.
    pub fn set_live_pose(&self, i: usize, pose: InstrumentPose) {
        if let Some(h) = self.haptics.as_ref().filter(|h| h.instrument == i) {
            *h.pose.lock().unwrap_or_else(|e| e.into_inner()) = Some(pose);
        }
        self.send(Command::LivePose(i, pose));
    }

    /// The haptic loop's newest samples (2 s), oldest first; empty without a driven instrument.
    pub fn haptic_samples(&self) -> Vec<Sample> {
        self.haptics.as_ref().map(|h| h.haptic.handle().recent()).unwrap_or_default()
    }

    /// Sends a command (ignored when the thread has ended).
    pub fn send(&self, c: Command) {
        let _ = self.tx.send(c);
    }

    /// Frames that arrived since the last call, oldest first.
    pub fn frames(&self) -> Vec<Frame> {
        self.rx.try_iter().collect()
    }

    /// Waits for the next frame (tests).
    pub fn wait_frame(&self, timeout: Duration) -> Option<Frame> {
        self.rx.recv_timeout(timeout).ok()
    }
}

impl Drop for Preview {
    fn drop(&mut self) {
        // Closing the channel ends the thread after its current step.
        let (tx, _) = mpsc::channel();
        drop(std::mem::replace(&mut self.tx, tx));
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn run(mut p: ScenePipeline, dt: f64, rx: Receiver<Command>, tx: Sender<Frame>, mut feed: Option<HapticFeed>) {
    // The first step's multigrid set up before it. What fails here (constraints that cannot be
    // marked, a device's read-back) fails again in the first step, which reports it in its
    // frame; a hierarchy not set up here is set up by that step.
    let _ = p.prepare_first_step();
    // Rest positions once, not per step (the CPU frames carry displacements).
    let rest = p.backend().model().rest_flat();
    let mut playing = false;
    let mut pending = 0usize;
    let mut speed = 1.0f64;
    let mut want_stress = false;
    let mut next_due = Instant::now();
    // Mouse-driven instruments: (index, newest pose, pose at the last step's end). Each step
    // moves the blade from the one to the other, so a fast drag sweeps the tissue for capture
    // as a scripted motion does.
    let mut live: Vec<(usize, InstrumentPose, InstrumentPose)> = Vec::new();
    loop {
        // Drain commands; block while idle.
        let idle = !playing && pending == 0;
        let first = if idle {
            match rx.recv() {
                Ok(c) => Some(c),
                Err(_) => return,
            }
        } else {
            None
        };
        let mut commands: Vec<Command> = first.into_iter().collect();
        loop {
            match rx.try_recv() {
                Ok(c) => commands.push(c),
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => return,
            }
        }
        for c in commands {
            match c {
                Command::Play => {
                    playing = true;
                    next_due = Instant::now();
                }
                Command::Pause => {
                    playing = false;
                    pending = 0;
                }
                Command::Step(n) => pending += n,
                Command::Speed(s) => speed = s,
                Command::LivePose(i, pose) => {
                    let t = p.time_s();
                    if let Some(inst) = p.contact.as_ref().and_then(|c| c.instruments.get(i)) {
                        match live.iter_mut().find(|l| l.0 == i) {
                            Some(l) => l.1 = pose,
                            None => live.push((i, pose, inst.motion.pose(t))),
                        }
                    }
                }
                Command::WantStress(w) => want_stress = w,
            }
        }
        if !playing && pending == 0 {
            continue;
        }
        if playing && speed.is_finite() {
            let now = Instant::now();
            if now < next_due {
                std::thread::sleep((next_due - now).min(Duration::from_millis(50)));
                continue;
            }
            next_due += Duration::from_secs_f64(dt / speed.max(1e-3));
            // Do not try to catch up after a slow stretch.
            next_due = next_due.max(now);
        }
        let (t0, t1) = (p.time_s(), p.time_s() + dt);
        if let Some(c) = p.contact.as_mut() {
            for (i, newest, last) in &mut live {
                c.drive(*i, t0, *last, t1, *newest);
                *last = *newest;
            }
        }
        let frame = step(&mut p, &rest, want_stress, feed.as_mut());
        if frame.error.is_some() {
            playing = false;
            pending = 0;
        } else {
            pending = pending.saturating_sub(1);
        }
        if tx.send(frame).is_err() {
            return;
        }
    }
}

fn step(p: &mut ScenePipeline, rest: &[f64], want_stress: bool, feed: Option<&mut HapticFeed>) -> Frame {
    let t = Instant::now();
    let pose_time = feed.as_ref().map_or(0.0, |f| f.link.time_s());
    let report = match p.step() {
        Ok(r) => r,
        Err(e) => return Frame { error: Some(format!("step failed: {e}")), ..Frame::default() },
    };
    let ms = t.elapsed().as_secs_f64() * 1e3;
    // The driven instrument's local model for the haptic loop.
    if let Some(f) = feed
        && let Some(pose) =
            p.contact.as_ref().and_then(|c| c.instruments.get(f.instrument)).map(|i| i.motion.pose(p.time_s()))
    {
        match f.builder.build(p, pose, pose_time, &report) {
            Ok((model, _, _)) => f.link.set_model(model),
            Err(e) => return Frame { error: Some(format!("haptic model failed: {e}")), ..Frame::default() },
        }
    }
    let instrument_force_n = p
        .contact
        .as_ref()
        .map(|c| {
            c.instruments
                .iter()
                .map(|i| report.step.reactions.iter().find(|r| r.name == i.name).map_or([0.0; 3], |r| r.force_n))
                .collect()
        })
        .unwrap_or_default();
    let time_s = p.time_s();
    let instrument_poses =
        p.contact.as_ref().map(|c| c.instruments.iter().map(|i| i.motion.pose(time_s)).collect()).unwrap_or_default();
    // Drawn from the GPU's buffer when there is one; otherwise the positions (borrowed).
    let displacements = match p.backend().gpu_displacement() {
        Some(_) => None,
        None => p.positions().ok().map(|x| x.iter().zip(rest).map(|(x, r)| (x - r) as f32).collect()),
    };
    let active = (report.removed_elements > 0).then(|| p.active());
    let stress = if want_stress {
        p.stress_ratios().ok().flatten().map(|r| r.into_iter().map(|x| x as f32).collect())
    } else {
        None
    };
    Frame {
        info: StepInfo {
            step: report.step.step,
            time_s,
            ms,
            iterations: report.step.cg.iterations,
            residual: report.step.cg.rel_residual,
            converged: report.step.cg.converged,
            removed_total: report.removed_total,
            contact_nodes: report.contact.contact_nodes,
            instrument_force_n,
            instrument_poses,
            inverted: report.step.inverted_elements,
        },
        displacements,
        active,
        stress,
        error: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A mouse-driven spatula pushed into the fissure wall: the haptic loop runs beside the
    /// preview, renders the steps' local models at the mouse's pose, and its force grows as
    /// the spatula presses (and follows the mouse between steps).
    #[test]
    fn a_mouse_driven_instrument_gets_the_haptic_loop() {
        let spec = fissure::scenes::blunt_dissection(0.5).expect("scene");
        let start = spec.instruments[0].motion.pose(0.0);
        let mut spec = spec;
        spec.instruments[0].motion = fissure::contact::InstrumentMotion::Live(start);
        let preview = Preview::start(spec, BackendKind::Cpu, None, Some(0)).expect("preview");
        // 2.5 mm/s towards the left wall, as the scripted spatula moves, one step at a time.
        let mut peak: f64 = 0.0;
        for k in 1..=80 {
            let mut pose = start;
            pose.position_m[0] -= 0.0025 * 0.02 * k as f64;
            preview.set_live_pose(0, pose);
            preview.send(Command::Step(1));
            let frame = preview.wait_frame(Duration::from_secs(20)).expect("a frame");
            assert!(frame.error.is_none(), "{:?}", frame.error);
            peak = peak.max(frame.info.instrument_force_n[0][0].abs());
        }
        std::thread::sleep(Duration::from_millis(50));
        let samples = preview.haptic_samples();
        let last = samples.last().expect("the loop ran");
        let newest_step = last.model_step;
        println!(
            "{} haptic samples kept, newest from step {newest_step}, force {:?} N (physics peak |fx| {peak:.3e} N)",
            samples.len(),
            last.force_n
        );
        assert!(samples.len() > 100, "the loop samples at 1 kHz");
        assert!(newest_step >= 70, "it renders the newest steps' models");
        assert!(peak > 1e-3 && last.force_n[0].abs() > 0.5 * peak, "the loop renders the contact force");
    }
}
