//! The step contract every backend implements: settings ([`StepSettings`], with the one
//! [`StepSettings::system_coefficients`]), the dynamic [`State`] (the simulation's one clock),
//! what a step did ([`StepReport`]) and why it could not be taken ([`StepError`]).
//!
//! Implicit Euler with lumped mass `M` and Rayleigh damping `C = alpha M + beta K`, linearised
//! once per step at `x_i` (METHOD 4):
//!
//! `((1 + alpha dt) M + (beta dt + dt^2) K) v_{i+1} = M v_i + dt (f_ext + f_el(x_i))`,
//! `x_{i+1} = x_i + dt v_{i+1}`,
//!
//! with `f_el = f0 - K x` the corotated elastic force. Prescribed DOFs get
//! `v_d = (target(t + dt) - x_d) / dt`; the force the tissue exerts on them is
//! `(b - A v)_d / dt`. The backends ([`crate::backend`]) implement it: the CPU in f64 (the
//! reference) and the GPU in f32.

mod report;
mod settings;

pub use report::{Energy, PhaseTimes, PrecondRebuild, StepError, StepReport, Transfers};
pub use settings::{BoundaryPath, RefreshRunner, SettingsError, StepSettings, SystemCoefficients};

/// Simulated time and steps taken: one per running simulation, owned by its backend (in the
/// CPU's [`State`], beside the GPU's device buffers); the scene pipeline reads it from there.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Clock {
    /// Time, seconds.
    pub time_s: f64,
    /// Steps taken.
    pub step: u64,
}

impl Clock {
    /// Advances by one step of `dt_s` (the only place simulated time moves).
    pub fn tick(&mut self, dt_s: f64) {
        self.time_s += dt_s;
        self.step += 1;
    }
}

/// The dynamic state: positions and velocities (flat, 3 per node) and the clock.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    /// Positions, metres.
    pub x: Vec<f64>,
    /// Velocities, m/s.
    pub v: Vec<f64>,
    /// Time and steps taken.
    pub clock: Clock,
}

impl State {
    /// At rest at `x`, time zero.
    pub fn at_rest(x: Vec<f64>) -> Self {
        Self { v: vec![0.0; x.len()], x, clock: Clock::default() }
    }
}
