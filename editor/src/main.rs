//! `fissure-editor [SCENARIO.toml | SURFACE]`: opens the editor, on the built-in
//! blunt-dissection case unless a file is given.
//!
//! `FISSURE_EDITOR_BENCH=SECONDS` plays the preview at once, and after that many seconds prints
//! the UI's frame times and the simulation's progress and quits (the frame-time measurement of
//! a real window; under Xvfb here).

use std::time::Instant;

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
            match std::env::var("FISSURE_EDITOR_BENCH").ok().and_then(|s| s.parse::<f64>().ok()) {
                Some(secs) => {
                    app.toggle_play();
                    Ok(Box::new(Bench { app, start: Instant::now(), secs }))
                }
                None => Ok(Box::new(app)),
            }
        }),
    )
}

/// The editor with the preview playing, measured for a while.
struct Bench {
    app: EditorApp,
    start: Instant,
    secs: f64,
}

impl eframe::App for Bench {
    fn ui(&mut self, ui: &mut eframe::egui::Ui, _frame: &mut eframe::Frame) {
        self.app.show(ui);
        ui.ctx().request_repaint();
        let wall = self.start.elapsed().as_secs_f64();
        if wall >= self.secs {
            if let Some((ms, n)) = self.app.frame_time_median_ms() {
                let steps = self.app.steps_seen;
                println!(
                    "UI frame time, median of the last {n} frames: {ms:.1} ms ({:.0} fps); preview: {steps} steps in {wall:.1} s, last step {:.1} ms",
                    1e3 / ms,
                    self.app.last_step.as_ref().map_or(f64::NAN, |s| s.ms)
                );
            }
            ui.ctx().send_viewport_cmd(eframe::egui::ViewportCommand::Close);
        }
    }
}
