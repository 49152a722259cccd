//! What the editor's harness tests share: the wgpu adapter check and the harness.

use std::path::Path;

use eframe::egui::Vec2;
use egui_kittest::Harness;
use fissure_editor::EditorApp;
use fissure_editor::document::StateDir;

/// The harness's window size.
pub const SIZE: Vec2 = Vec2::new(1280.0, 860.0);

/// Whether wgpu finds an adapter; without one, prints why `test` skips (a failure under
/// `FISSURE_REQUIRE_GPU`, as in CI).
pub fn adapter_available(test: &str) -> bool {
    let instance = eframe::wgpu::Instance::new(eframe::wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let ok = pollster::block_on(instance.request_adapter(&Default::default())).is_ok();
    if !ok {
        let what = "no wgpu adapter (install mesa-vulkan-drivers for lavapipe)";
        fissure::skip::missing(fissure::skip::Requirement::GpuAdapter, test, what);
    }
    ok
}

/// The editor in a harness on wgpu (a software adapter first), its state in `state`.
pub fn harness(state: &Path) -> Harness<'static, EditorApp> {
    let state = StateDir { dir: state.to_path_buf() };
    Harness::builder()
        .with_size(SIZE)
        .wgpu_setup(fissure_editor::wgpu_setup(true))
        .with_max_steps(50)
        .build_eframe(move |cc| EditorApp::new(state, cc.wgpu_render_state.clone()))
}
