//! The haptic loop on its own thread: at its rate in wall-clock time it reads the device's
//! pose, renders the newest local model there ([`Renderer`]) and writes the force. The physics
//! side talks to it through a [`LoopHandle`]: the device's newest pose and the loop's clock
//! going out, local models coming in.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::{HapticDevice, HapticsError, LocalModel, RenderSettings, Renderer, Sample};
use crate::contact::InstrumentPose;

/// What the loop and the physics share.
#[derive(Default)]
struct Shared {
    pose: Option<InstrumentPose>,
    model: Option<LocalModel>,
    /// The newest samples, oldest first, at most `recent_len` (for a live plot).
    recent: std::collections::VecDeque<Sample>,
}

/// The physics side's handle on a running loop (cloneable, `Send`).
#[derive(Clone)]
pub struct LoopHandle {
    shared: Arc<Mutex<Shared>>,
    start: Instant,
}

impl LoopHandle {
    fn lock(&self) -> std::sync::MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The loop's clock, seconds since it started (the time local models are stamped in).
    pub fn time_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// The device's newest pose (`None` before it gave one).
    pub fn pose(&self) -> Option<InstrumentPose> {
        self.lock().pose
    }

    /// Hands the loop a new physics step's model (it blends in at the loop's next tick).
    pub fn set_model(&self, model: LocalModel) {
        self.lock().model = Some(model);
    }

    /// The newest samples, oldest first.
    pub fn recent(&self) -> Vec<Sample> {
        self.lock().recent.iter().copied().collect()
    }
}

/// What a loop did, given back when it stops.
pub struct LoopLog<D> {
    /// Every sample, when kept ([`HapticLoop::spawn`]'s `keep_all`).
    pub samples: Vec<Sample>,
    /// Wall-clock period of each iteration, seconds (when kept).
    pub periods_s: Vec<f64>,
    /// The device.
    pub device: D,
}

/// A running haptic loop.
pub struct HapticLoop<D: HapticDevice + 'static> {
    handle: LoopHandle,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<LoopLog<D>>>,
}

impl<D: HapticDevice + 'static> HapticLoop<D> {
    /// Starts the loop with `device` at `render.rate_hz`. `keep_all` keeps every sample and
    /// period (`capacity` reserved up front, so the loop does not allocate while it runs);
    /// otherwise only the newest `recent_len` samples are kept.
    pub fn spawn(
        mut device: D,
        render: RenderSettings,
        keep_all: bool,
        capacity: usize,
        recent_len: usize,
    ) -> Result<Self, HapticsError> {
        let limits = device.limits();
        render.validate(&limits).map_err(HapticsError::Settings)?;
        let start = Instant::now();
        let shared = Arc::new(Mutex::new(Shared {
            recent: std::collections::VecDeque::with_capacity(recent_len),
            ..Shared::default()
        }));
        let handle = LoopHandle { shared: Arc::clone(&shared), start };
        let stop = Arc::new(AtomicBool::new(false));
        let period = Duration::from_secs_f64(1.0 / render.rate_hz);
        let thread = {
            let (handle, stop) = (handle.clone(), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("haptics".into())
                .spawn(move || {
                    let mut renderer = Renderer::new(render, limits);
                    let cap = if keep_all { capacity } else { 0 };
                    let (mut samples, mut periods) = (Vec::with_capacity(cap), Vec::with_capacity(cap));
                    let mut last_tick: Option<Instant> = None;
                    let mut next = Instant::now();
                    let mut pose = None;
                    while !stop.load(Ordering::Relaxed) {
                        // Spin to the tick, or sleep to just before it and spin the rest (the OS's
                        // sleep is too coarse).
                        let now = Instant::now();
                        if !render.spin && next > now + Duration::from_micros(200) {
                            std::thread::sleep(next - now - Duration::from_micros(200));
                        }
                        while Instant::now() < next {
                            std::hint::spin_loop();
                        }
                        let tick = Instant::now();
                        if let (Some(l), true) = (last_tick, keep_all) {
                            periods.push((tick - l).as_secs_f64());
                        }
                        last_tick = Some(tick);
                        next += period;
                        if next < tick {
                            next = tick + period; // fell behind: do not burst
                        }
                        let t = (tick - start).as_secs_f64();
                        if let Some(p) = device.read_pose(t) {
                            pose = Some(p);
                        }
                        let model = {
                            let mut s = handle.lock();
                            if pose.is_some() {
                                s.pose = pose;
                            }
                            s.model.take()
                        };
                        if let Some(m) = model {
                            renderer.set_model(m, t);
                        }
                        let Some(p) = pose else { continue };
                        let sample = renderer.sample_pose(t, p.position_m, Some(p.orientation));
                        device.write_force(t, sample.force_n, sample.torque_n_m);
                        if keep_all {
                            samples.push(sample);
                        }
                        if recent_len > 0 {
                            let mut s = handle.lock();
                            if s.recent.len() == recent_len {
                                s.recent.pop_front();
                            }
                            s.recent.push_back(sample);
                        }
                    }
                    LoopLog { samples, periods_s: periods, device }
                })
                .map_err(|e| HapticsError::Thread(e.to_string()))?
        };
        Ok(Self { handle, stop, thread: Some(thread) })
    }

    /// The physics side's handle.
    pub fn handle(&self) -> LoopHandle {
        self.handle.clone()
    }

    /// Whether the loop's thread has ended (it only ends when stopped, or by a panic).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Stops the loop and returns what it kept and the device.
    pub fn stop(mut self) -> Result<LoopLog<D>, HapticsError> {
        self.stop.store(true, Ordering::Relaxed);
        let thread = self.thread.take().ok_or_else(|| HapticsError::Thread("the haptic loop was stopped".into()))?;
        thread.join().map_err(|_| HapticsError::Thread("the haptic loop panicked".into()))
    }
}

impl<D: HapticDevice + 'static> Drop for HapticLoop<D> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
