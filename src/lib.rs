//! Fissure: real-time corotational FEM for neurosurgery training cases.
//!
//! The simulation core and runtime (after Sase et al. 2015, "GPU-accelerated surgery simulation
//! for opening a brain fissure"): linear tetrahedra with corotation ([`element`]), reduction-list
//! assembly ([`sparse`]), implicit Euler with Rayleigh damping and boundary-condition contact
//! ([`step`], [`constraints`]), and PCG ([`solve`]). The CPU path in f64 is the reference.
//!
//! Layers, each importing only from below: [`mesh`], [`material`], [`solve`], [`constraints`]
//! at the ground; [`element`], [`sparse`] and [`contact`] kernels; [`model`] (per-scene
//! precompute); the [`step`] and its [`backend`]s (CPU reference, GPU); [`fracture`]; the
//! [`pipeline`] that composes a scene's stages; [`scenes`], [`scenario`] (TOML sources),
//! [`package`] (the file a training app loads), [`output`] and the `fissure` command line on top.

pub mod backend;
pub mod constraints;
pub mod contact;
pub mod element;
pub mod fracture;
pub mod material;
pub mod mesh;
pub mod model;
pub mod output;
pub mod package;
pub mod pipeline;
pub mod scenario;
pub mod scenes;
pub mod solve;
pub mod sparse;
pub mod step;

pub use constraints::{ConstraintGroup, GroupReaction, Motion};
pub use material::Material;
pub use mesh::TetMesh;
pub use model::Model;
pub use step::{BoundaryPath, Simulator, State, StepReport, StepSettings};
