//! Compute backends. The CPU path in f64 ([`crate::step::Simulator`]) is the reference; the GPU
//! path ([`gpu`], feature `gpu`) runs the same step in f32 compute kernels through wgpu.

#[cfg(feature = "gpu")]
pub mod gpu;
