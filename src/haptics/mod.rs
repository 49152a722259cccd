//! Force feedback at the haptic rate (1 kHz) between physics steps (50 Hz).
//!
//! The paper renders each instrument's reaction force at the physics rate and low-passes it at
//! 1 Hz to hide its steps. Here each physics step `k` leaves a local model of the contact,
//!
//! ```text
//! f(p) = f_k + S_k (p - p_k)
//! ```
//!
//! (`f_k` the step's reaction force on the instrument in newtons, `p_k` the instrument's
//! translation in metres, `S_k` the condensed stiffness in N/m), and a loop on its own thread
//! renders it at the device's pose at 1 kHz:
//!
//! - [`stiffness`]: `S_k`, the Schur complement of the implicit step's system onto the
//!   instrument's translation through its contact nodes, `S = -T^T (A_dd - A_df A_ff^-1 A_fd)
//!   T / dt^2` for held nodes (the derivation, with the sliding nodes, is in that module's
//!   doc), from three solves with the backend's [`crate::backend::Backend::solve_many`];
//! - [`model`]: the local model, `S` symmetrised and clamped to `[-k_max, 0]` (no active
//!   direction, no stiffer than the device renders), and a one-sided proxy for a blade with no
//!   contact yet, so that a push between two physics steps meets the surface;
//! - [`render`]: the loop's force: a blend from the previous model over the hand-over time
//!   when a step arrives, a time-domain passivity controller, the device's force limit;
//! - [`device`]: the [`HapticDevice`] trait and a scripted device; [`udp`]: the network bridge
//!   for an external driver program (its protocol is documented there);
//! - [`haptic_loop`]: the loop's thread; [`session`]: physics and the loop together, in
//!   simulated or wall-clock time ([`ModelBuilder`] builds each step's model).
//!
//! Rotation (a 6-DOF device, [`SessionSettings::rotation`]): six solves
//! ([`condensed_wrench`]) and a model whose force and torque follow the device's orientation
//! ([`LocalModel::with_rotation`]); without it the model is translational and the torque of
//! step `k` is held until the next step.

pub mod device;
pub mod haptic_loop;
pub mod model;
pub mod render;
pub mod session;
pub mod stiffness;
pub mod udp;

pub use device::{DeviceError, DeviceLimits, HapticDevice, ScriptedDevice};
pub use haptic_loop::{HapticLoop, LoopHandle, LoopLog};
pub use model::{LocalModel, Proxy};
pub use render::{RenderSettings, Renderer, Sample};
pub use session::{HapticRun, ModelBuilder, PhysicsRecord, SessionSettings, run_simulated, run_wall_clock};
pub use stiffness::{Condensed, CondensedWrench, condensed_stiffness, condensed_wrench, point_stiffness};

/// Why a haptic session stopped.
#[derive(Debug, thiserror::Error)]
pub enum HapticsError {
    /// The physics failed.
    #[error(transparent)]
    Backend(#[from] crate::backend::BackendError),
    /// The haptic loop's thread could not start or panicked.
    #[error("haptic loop: {0}")]
    Thread(String),
    /// A setting the loop cannot run with (names the field and what was expected).
    #[error("haptic loop settings: {0}")]
    Settings(String),
    /// The device gave no pose in time (a bridge no client connected to).
    #[error("no pose from the device within {0} s (is the driver program running and sending to this port?)")]
    NoDevice(f64),
    /// The device failed.
    #[error(transparent)]
    Device(#[from] DeviceError),
}
