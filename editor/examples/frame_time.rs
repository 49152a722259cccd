//! UI frame time while the blunt-dissection preview runs, measured through the egui_kittest
//! harness with wgpu rendering (lavapipe here): each frame is the editor's UI pass, its viewport
//! render and egui's render of the window into a texture, read back. Optionally writes a
//! screenshot of the window.
//!
//! `cargo run --release -p fissure-editor --example frame_time -- [--frames N] [--idle] [--gpu] [--size 1400x900] [--scenario FILE] [--colour distance] [--screenshot docs/editor.png]`
//!
//! `--scenario` opens a scenario (a surface one is meshed first) instead of the built-in case;
//! `--colour distance` shows the distance to the scan; `--orbit` turns the camera a little every
//! frame (so the viewport is drawn again each frame, as while the user orbits).

use std::time::Instant;

use eframe::egui::Vec2;
use egui_kittest::Harness;
use fissure::backend::BackendKind;
use fissure_editor::EditorApp;
use fissure_editor::document::StateDir;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str| args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).cloned();
    let frames: usize = value("--frames").and_then(|v| v.parse().ok()).unwrap_or(150);
    let gpu = args.iter().any(|a| a == "--gpu");
    let size: (f32, f32) = value("--size")
        .and_then(|v| v.split_once('x').and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?))))
        .unwrap_or((1400.0, 900.0));
    let state =
        StateDir { dir: std::env::temp_dir().join(format!("fissure-editor-frame-time-{}", std::process::id())) };
    let mut h = Harness::builder()
        .with_size(Vec2::new(size.0, size.1))
        .wgpu_setup(fissure_editor::wgpu_setup(true))
        .build_eframe(move |cc| EditorApp::new(state, cc.wgpu_render_state.clone()));
    h.run_ok();
    if let Some(path) = value("--scenario") {
        h.state_mut().open(std::path::Path::new(&path));
        h.state_mut().wait_meshing();
        h.run_ok();
        if h.state().mesh.tagged.is_none() {
            eprintln!("{path} did not mesh: {:?}", h.state().dialogs.messages);
            return;
        }
    }
    if value("--colour").as_deref() == Some("distance") {
        h.state_mut().view.colour_mode = fissure_editor::app::ColourMode::ScanDistance;
        h.state_mut().retag();
        h.run_ok();
    }
    h.state_mut().preview.backend = if gpu { BackendKind::Gpu } else { BackendKind::Cpu };
    let idle = args.iter().any(|a| a == "--idle");
    if !idle {
        h.state_mut().toggle_play();
    }
    let mut ms = Vec::with_capacity(frames);
    let (mut ui_ms, mut render_ms) = (Vec::new(), Vec::new());
    let start = Instant::now();
    let orbit = args.iter().any(|a| a == "--orbit");
    for _ in 0..frames {
        if orbit {
            h.state_mut().view.camera.orbit(3.0, 0.0);
        }
        let t = Instant::now();
        h.step();
        let t_ui = t.elapsed().as_secs_f64() * 1e3;
        if let Err(e) = h.render() {
            eprintln!("render failed: {e}");
            return;
        }
        let total = t.elapsed().as_secs_f64() * 1e3;
        ms.push(total);
        ui_ms.push(t_ui);
        render_ms.push(total - t_ui);
    }
    let wall = start.elapsed().as_secs_f64();
    let app = h.state();
    let steps = app.preview.steps_seen;
    for v in [&mut ms, &mut ui_ms, &mut render_ms] {
        v.sort_by(f64::total_cmp);
    }
    println!(
        "of which: UI pass and viewport render (median) {:.1} ms, egui's window render and read-back {:.1} ms",
        ui_ms[ui_ms.len() / 2],
        render_ms[render_ms.len() / 2]
    );
    let q = |f: f64| ms[((ms.len() - 1) as f64 * f) as usize];
    println!(
        "{} preview{}{}, {frames} frames: median {:.1} ms ({:.0} fps), p10 {:.1}, p90 {:.1}, max {:.1} ms",
        if gpu { "GPU" } else { "CPU" },
        if idle { " not running" } else { "" },
        if orbit { ", camera orbiting" } else { "" },
        q(0.5),
        1e3 / q(0.5),
        q(0.1),
        q(0.9),
        q(1.0)
    );
    let step_ms = app.preview.last_step.as_ref().map_or(f64::NAN, |s| s.ms);
    println!(
        "simulation: {steps} steps in {wall:.1} s wall ({:.2} s simulated per s; real time = 1.00), last step {step_ms:.1} ms",
        steps as f64 * 0.02 / wall
    );
    if let Some(path) = value("--screenshot") {
        match h.render() {
            Ok(img) => match img.save(&path) {
                Ok(()) => println!("wrote {path}"),
                Err(e) => eprintln!("writing {path}: {e}"),
            },
            Err(e) => eprintln!("render failed: {e}"),
        }
    }
}
