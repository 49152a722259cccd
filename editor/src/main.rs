//! `fissure-editor [SCENARIO.toml | SURFACE]`: opens the editor, on the built-in
//! blunt-dissection case unless a file is given.

use fissure_editor::EditorApp;
use fissure_editor::document::StateDir;

fn main() -> eframe::Result {
    let arg = std::env::args_os().nth(1).map(std::path::PathBuf::from);
    let options = eframe::NativeOptions {
        viewport: eframe::egui::ViewportBuilder::default().with_inner_size([1400.0, 900.0]).with_drag_and_drop(true),
        wgpu_options: eframe::egui_wgpu::WgpuConfiguration {
            wgpu_setup: fissure_editor::wgpu_setup(false),
            ..Default::default()
        },
        ..Default::default()
    };
    eframe::run_native(
        "Fissure editor",
        options,
        Box::new(move |cc| {
            let mut app = EditorApp::new(StateDir::default_location(), cc.wgpu_render_state.clone());
            if let Some(p) = &arg {
                app.drop_file(p);
            }
            Ok(Box::new(app))
        }),
    )
}
