//! The preview sub-state: the simulation thread ([`crate::preview`]) and what its frames left
//! (last step, displacements, removed elements, stress, force and step-time traces); starting,
//! playing, stepping and resetting it.

use std::time::{Duration, Instant};

use fissure::backend::BackendKind;
use fissure::contact::InstrumentPose;

use crate::preview::{Command, Frame, Preview, StepInfo};
use crate::render::Displacements;

use super::EditorApp;
use super::view::ColourMode;

/// Reaction force history of one instrument.
#[derive(Clone, Debug, Default)]
pub struct ForceTrace {
    /// The instrument's name.
    pub name: String,
    /// (time s, |force| N).
    pub points: Vec<[f64; 2]>,
}

/// The preview and what it showed.
pub struct PreviewState {
    /// The running preview (none: stopped; started on play or step).
    pub(crate) run: Option<Preview>,
    /// Backend the preview runs on.
    pub backend: BackendKind,
    /// Simulated seconds per wall second.
    pub speed: f64,
    /// Playing (not paused).
    pub(crate) playing: bool,
    /// Last step's readout.
    pub last_step: Option<StepInfo>,
    /// Steps received since the preview started.
    pub steps_seen: u64,
    /// Displacements of the last frame (CPU backend), metres.
    pub displacements: Option<Vec<f32>>,
    /// The element mask (after removals).
    pub(crate) active: Option<Vec<f64>>,
    /// Stress ratios per element (stress colouring).
    pub(crate) stress: Option<Vec<f32>>,
    /// Reaction force per instrument over time.
    pub(crate) forces: Vec<ForceTrace>,
    /// (time s, ms per step).
    pub(crate) ms_trace: Vec<[f64; 2]>,
    /// Instrument driven live (index), if any.
    pub live: Option<usize>,
    /// The live instrument's pose.
    pub(crate) live_pose: Option<InstrumentPose>,
    /// The haptic loop's force on the live instrument, the last 2 s at 1 kHz: (loop time s,
    /// |force| N), and the newest force, N.
    pub(crate) haptic: Vec<[f64; 2]>,
    pub(crate) haptic_force_n: Option<[f64; 3]>,
}

impl Default for PreviewState {
    fn default() -> Self {
        Self {
            run: None,
            backend: BackendKind::Cpu,
            speed: 1.0,
            playing: false,
            last_step: None,
            steps_seen: 0,
            displacements: None,
            active: None,
            stress: None,
            forces: Vec::new(),
            ms_trace: Vec::new(),
            live: None,
            live_pose: None,
            haptic: Vec::new(),
            haptic_force_n: None,
        }
    }
}

impl PreviewState {
    /// Forgets the run and what it showed (the backend, speed and live choice stay).
    fn clear(&mut self) {
        self.run = None;
        self.playing = false;
        self.last_step = None;
        self.steps_seen = 0;
        self.displacements = None;
        self.active = None;
        self.stress = None;
        self.forces.clear();
        self.ms_trace.clear();
        self.live_pose = None;
        self.haptic.clear();
        self.haptic_force_n = None;
    }

    /// Takes one frame in. Returns whether the geometry must be rebuilt (elements removed,
    /// new stress), or the error the step reported (the preview pauses).
    fn apply_frame(&mut self, f: Frame) -> Result<bool, String> {
        if let Some(e) = f.error {
            self.playing = false;
            return Err(e);
        }
        self.steps_seen += 1;
        let t = f.info.time_s;
        for (trace, force) in self.forces.iter_mut().zip(&f.info.instrument_force_n) {
            trace.points.push([t, force.iter().map(|x| x * x).sum::<f64>().sqrt()]);
        }
        self.ms_trace.push([t, f.info.ms]);
        if f.displacements.is_some() {
            self.displacements = f.displacements;
        }
        let mut dirty = false;
        if f.active.is_some() {
            self.active = f.active;
            dirty = true;
        }
        if f.stress.is_some() {
            self.stress = f.stress;
            dirty = true;
        }
        self.last_step = Some(f.info);
        Ok(dirty)
    }
}

impl EditorApp {
    /// Stops and forgets the preview.
    pub fn reset_preview(&mut self) {
        self.preview.clear();
        self.view.geometry_dirty = true;
        if let Some(v) = &mut self.view.target
            && let Some(g) = &self.gpu
        {
            v.renderer.set_displacement_source(&g.device, Displacements::Own);
            v.renderer.write_displacements(&g.queue, &vec![0.0; 3 * v.nodes_for.unwrap_or(0)]);
        }
    }

    fn ensure_preview(&mut self) -> bool {
        if self.preview.run.is_some() {
            return true;
        }
        let mut spec = match self.compile() {
            Ok(s) => s,
            Err(e) => {
                self.message(format!("cannot preview: {e}"));
                return false;
            }
        };
        if let Some(i) = self.preview.live
            && let Some(inst) = spec.instruments.get_mut(i)
        {
            let p = inst.motion.pose(0.0);
            inst.motion = fissure::contact::InstrumentMotion::Live(p);
            self.preview.live_pose = Some(p);
        }
        let gpu = match (self.preview.backend, &self.gpu) {
            (BackendKind::Gpu, Some(g)) => Some(fissure::backend::gpu::GpuContext::from_device(
                g.device.clone(),
                g.queue.clone(),
                g.adapter.get_info(),
            )),
            _ => None,
        };
        match Preview::start(spec, self.preview.backend, gpu, self.preview.live) {
            Ok(p) => {
                self.message(format!("preview on {}", p.backend));
                self.preview.forces =
                    p.instruments.iter().map(|n| ForceTrace { name: n.clone(), points: Vec::new() }).collect();
                if let (Some(buf), Some(v), Some(g)) = (&p.gpu_displacements, &mut self.view.target, &self.gpu) {
                    v.renderer.set_displacement_source(&g.device, Displacements::Shared(buf.clone()));
                }
                self.preview.run = Some(p);
                true
            }
            Err(e) => {
                self.message(format!("cannot preview: {e}"));
                false
            }
        }
    }

    /// Whether frames should carry stress (the stress colouring is on).
    fn want_stress(&self) -> Command {
        Command::WantStress(self.view.colour_mode == ColourMode::Stress)
    }

    /// Starts or pauses the preview.
    pub fn toggle_play(&mut self) {
        if self.preview.playing {
            if let Some(p) = &self.preview.run {
                p.send(Command::Pause);
            }
            self.preview.playing = false;
        } else if self.ensure_preview() {
            if let Some(p) = &self.preview.run {
                p.send(Command::Speed(self.preview.speed));
                p.send(self.want_stress());
                p.send(Command::Play);
            }
            self.preview.playing = true;
        }
    }

    /// Runs `n` preview steps.
    pub fn step_preview(&mut self, n: usize) {
        if self.ensure_preview()
            && let Some(p) = &self.preview.run
        {
            p.send(self.want_stress());
            p.send(Command::Step(n));
        }
    }

    /// Tells a running preview the playback speed.
    pub(crate) fn set_speed(&mut self, s: f64) {
        self.preview.speed = s;
        if let Some(p) = &self.preview.run {
            p.send(Command::Speed(s));
        }
    }

    /// Tells a running preview whether to send stress (after a colour-mode change).
    pub(crate) fn send_want_stress(&self) {
        if let Some(p) = &self.preview.run {
            p.send(self.want_stress());
        }
    }

    /// Takes the frames the preview sent.
    pub fn poll_preview(&mut self) {
        let Some(p) = &self.preview.run else { return };
        let samples = p.haptic_samples();
        self.preview.haptic_force_n = samples.last().map(|s| s.force_n);
        self.preview.haptic =
            samples.iter().map(|s| [s.time_s, s.force_n.iter().map(|f| f * f).sum::<f64>().sqrt()]).collect();
        let frames: Vec<Frame> = p.frames();
        for f in frames {
            self.apply_frame(f);
        }
    }

    /// Waits until `steps` steps have arrived (tests).
    pub fn wait_steps(&mut self, steps: u64, timeout: Duration) -> bool {
        let start = Instant::now();
        while self.preview.steps_seen < steps && start.elapsed() < timeout {
            let Some(p) = &self.preview.run else { return false };
            if let Some(f) = p.wait_frame(Duration::from_millis(100)) {
                self.apply_frame(f);
            }
        }
        self.preview.steps_seen >= steps
    }

    fn apply_frame(&mut self, f: Frame) {
        match self.preview.apply_frame(f) {
            Ok(dirty) => self.view.geometry_dirty |= dirty,
            Err(e) => self.message(e),
        }
    }
}
