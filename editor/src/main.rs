//! `fissure-editor [SCENARIO.toml | SURFACE]`: opens the editor, on the built-in
//! blunt-dissection case unless a file is given.
//!
//! `FISSURE_EDITOR_BENCH=SECONDS` plays the preview at once, and after that many seconds prints
//! the UI's frame times and the simulation's progress and quits (the frame-time measurement of
//! a real window; under Xvfb here).
//!
//! Without a display (no `DISPLAY`, no `WAYLAND_DISPLAY`, or no window could be opened) it says
//! so in one line and exits with status 1.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use fissure_editor::EditorApp;
use fissure_editor::document::StateDir;

/// What to run instead without a display.
const HEADLESS_HINT: &str = "to run the simulation headless use: cargo run --release -- demo";

/// The Fissure case editor: import a scanned surface, mesh it, tag regions and fixed nodes, add
/// instruments, preview the simulation, export the package a training app loads.
#[derive(Parser, Debug)]
#[command(
    version,
    after_help = "Environment:\n  FISSURE_EDITOR_BENCH=SECONDS  play the preview at once, print the UI's frame times after \
                  SECONDS and quit\n  FISSURE_EDITOR_STATE=DIR      the state folder (recent files, autosave); default \
                  $XDG_STATE_HOME/fissure-editor"
)]
struct Args {
    /// A scenario (.toml) to open or a surface (.obj, .stl, .ply, .gii, optionally .gz) to
    /// import; none: the built-in blunt-dissection case.
    file: Option<PathBuf>,
}

/// Whether the environment names a display to open a window on, as winit looks for one (on X11
/// and Wayland systems; elsewhere the window system needs no variable, and eframe's own error
/// says what failed).
fn display_named() -> bool {
    if !cfg!(all(unix, not(any(target_os = "macos", target_os = "ios", target_os = "android")))) {
        return true;
    }
    ["DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"].iter().any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()))
}

fn main() -> ExitCode {
    let args = Args::parse();
    if !display_named() {
        eprintln!("fissure-editor: no display found (set DISPLAY or WAYLAND_DISPLAY); {HEADLESS_HINT}");
        return ExitCode::FAILURE;
    }
    let options = eframe::NativeOptions {
        viewport: eframe::egui::ViewportBuilder::default().with_inner_size([1400.0, 900.0]).with_drag_and_drop(true),
        wgpu_options: eframe::egui_wgpu::WgpuConfiguration {
            wgpu_setup: fissure_editor::wgpu_setup(false),
            ..Default::default()
        },
        ..Default::default()
    };
    let file = args.file;
    let result = eframe::run_native(
        "Fissure editor",
        options,
        Box::new(move |cc| {
            let mut app = EditorApp::new(StateDir::default_location(), cc.wgpu_render_state.clone());
            if let Some(p) = &file {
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
    );
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e @ (eframe::Error::Winit(_) | eframe::Error::WinitEventLoop(_))) => {
            // One line: winit's errors can span several.
            let why = e.to_string().replace('\n', " ");
            eprintln!("fissure-editor: no display found (could not open a window: {why}); {HEADLESS_HINT}");
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("fissure-editor: {e}");
            ExitCode::FAILURE
        }
    }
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
                let steps = self.app.preview.steps_seen;
                println!(
                    "UI frame time, median of the last {n} frames: {ms:.1} ms ({:.0} fps); preview: {steps} steps in {wall:.1} s, last step {:.1} ms",
                    1e3 / ms,
                    self.app.preview.last_step.as_ref().map_or(f64::NAN, |s| s.ms)
                );
            }
            ui.ctx().send_viewport_cmd(eframe::egui::ViewportCommand::Close);
        }
    }
}
