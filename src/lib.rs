//! Fissure: real-time corotational FEM for neurosurgery training cases.
//!
//! The simulation core and runtime (after Sase et al. 2015, "GPU-accelerated surgery simulation
//! for opening a brain fissure"): linear tetrahedra with corotation ([`element`]), reduction-list
//! assembly ([`sparse`]), implicit Euler with Rayleigh damping and boundary-condition contact
//! ([`step`], [`constraints`]), and PCG ([`solve`]). The CPU path in f64 is the reference.
//!
//! Layers, each importing only from below:
//! - ground: [`mesh`], [`material`], [`constraints`];
//! - kernels: [`element`] (rotation, stiffness blocks, stress, the per-element record),
//!   [`sparse`] (block pattern, reduction lists, the paper's COO rearrangement), [`solve`] (PCG
//!   on a linear-operator trait), [`contact`] (instruments, motions, detection), and [`model`]
//!   (a scene's precompute);
//! - the contract: [`step`] (settings, state with its clock, report, errors) and the
//!   [`backend::Backend`] trait;
//! - stages: [`backend`] (`cpu`, `gpu`), [`fracture`], [`pipeline`] (composes only the stages a
//!   scene has), [`scene`] (the spec every stage takes), [`scenes`] (the built-in scenes);
//! - runtime: [`haptics`] (the 1 kHz force loop between physics steps, devices, the UDP
//!   bridge);
//! - formats: [`scenario`] (TOML sources), [`package`] (the file a training app loads),
//!   [`output`] (VTU, CSV, JSON), [`io`] (atomic writes);
//! - for tests: [`skip`] (a missing GPU adapter or shared data skips loudly, or fails where
//!   required).

pub mod backend;
pub mod constraints;
pub mod contact;
pub mod element;
pub mod fracture;
pub mod haptics;
pub mod io;
pub mod material;
pub mod mesh;
pub mod model;
pub mod output;
pub mod package;
pub mod pipeline;
pub mod report;
pub mod scenario;
pub mod scene;
pub mod scenes;
pub mod skip;
pub mod solve;
pub mod sparse;
pub mod step;

pub use backend::{Backend, BackendKind, CpuBackend, Simulator};
pub use constraints::{ConstraintGroup, GroupReaction, Motion};
pub use material::Material;
pub use mesh::TetMesh;
pub use model::Model;
pub use step::{BoundaryPath, State, StepReport, StepSettings};
