//! The Fissure case editor: import a scanned surface, mesh it, tag regions and fixed nodes,
//! add instruments, preview the simulation in the viewport, export the package a training
//! app loads.
//!
//! [`document`] is the scenario being edited (with autosave and recovery); [`meshing`] runs
//! the preprocess mesher in the background; [`geometry`] and [`camera`] are the viewport's CPU
//! side (boundary faces, picking, the brush), [`render`] its wgpu side; [`preview`] runs the
//! simulation off the UI thread; [`app`] is the eframe application: its sub-states (document,
//! undo history, mesh, view, tools, preview, dialogs) and what acts on them. `panels` draws
//! them, one file per panel.

pub mod app;
pub mod camera;
pub mod document;
pub mod geometry;
pub mod meshing;
mod panels;
pub mod preview;
pub mod render;
pub mod report;

pub use app::EditorApp;

use std::sync::Arc;

use eframe::egui_wgpu;
use eframe::wgpu;

/// The wgpu setup the editor asks eframe (or a test harness) for: the adapter's own limits and
/// timestamp queries, which the GPU simulator needs to share the renderer's device.
/// `prefer_software` picks a CPU adapter (lavapipe) first, for reproducible snapshots.
pub fn wgpu_setup(prefer_software: bool) -> egui_wgpu::WgpuSetup {
    let mut setup = egui_wgpu::WgpuSetupCreateNew::without_display_handle();
    setup.device_descriptor = Arc::new(|adapter: &wgpu::Adapter| wgpu::DeviceDescriptor {
        label: Some("fissure editor"),
        required_features: adapter.features() & wgpu::Features::TIMESTAMP_QUERY,
        required_limits: adapter.limits(),
        ..Default::default()
    });
    if prefer_software {
        setup.native_adapter_selector = Some(Arc::new(|adapters: &[wgpu::Adapter], _surface| {
            let mut a: Vec<&wgpu::Adapter> = adapters.iter().collect();
            a.sort_by_key(|a| match a.get_info().device_type {
                wgpu::DeviceType::Cpu => 0,
                wgpu::DeviceType::DiscreteGpu => 1,
                _ => 2,
            });
            a.first().map(|a| (*a).clone()).ok_or_else(|| "no wgpu adapter found".to_string())
        }));
    }
    egui_wgpu::WgpuSetup::CreateNew(setup)
}
