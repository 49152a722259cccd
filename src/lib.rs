//! Fissure: real-time corotational FEM for neurosurgery training cases.
//!
//! The simulation core and runtime (after Sase et al. 2015, "GPU-accelerated surgery simulation
//! for opening a brain fissure"): linear tetrahedra with corotation ([`element`]), reduction-list
//! assembly ([`sparse`]), implicit Euler with Rayleigh damping and boundary-condition contact
//! ([`step`], [`constraints`]), and PCG ([`solve`]). The CPU path in f64 is the reference.
//!
//! Layers, each importing only from below: [`mesh`], [`material`], [`solve`], [`constraints`]
//! at the ground; [`element`] and [`sparse`] kernels; [`model`] (per-scene precompute); the
//! [`step`]; [`scenes`] (built-in scenes) and the `fissure` command line on top.

pub mod backend;
pub mod constraints;
pub mod element;
pub mod material;
pub mod mesh;
pub mod model;
pub mod scenes;
pub mod solve;
pub mod sparse;
pub mod step;

pub use constraints::{ConstraintGroup, GroupReaction, Motion};
pub use material::Material;
pub use mesh::TetMesh;
pub use model::Model;
pub use step::{BoundaryPath, Simulator, State, StepReport, StepSettings};
