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

/// Compares a viewport image with `tests/snapshots/NAME` (written there instead when it is
/// missing or `UPDATE_SNAPSHOTS` is set, and then a missing one fails). The tolerance:
/// rasterisation differences between drivers move edges by a pixel, so the mean channel
/// difference under 2/255 and under 1% of pixels off by more than 24/255.
#[allow(dead_code, reason = "not every test binary compares images")]
pub fn snapshot(name: &str, w: u32, h: u32, px: &[u8]) {
    let reference = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/snapshots").join(name);
    let current = image::RgbaImage::from_raw(w, h, px.to_vec()).expect("image");
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() || !reference.exists() {
        current.save(&reference).expect("write the snapshot");
        assert!(std::env::var_os("UPDATE_SNAPSHOTS").is_some(), "no reference snapshot: wrote {}", reference.display());
        return;
    }
    let want = image::open(&reference).expect("read the snapshot").to_rgba8();
    assert_eq!((want.width(), want.height()), (w, h), "viewport size changed");
    let (mut sum, mut bad) = (0u64, 0usize);
    for (a, b) in want.as_raw().chunks(4).zip(px.chunks(4)) {
        let d = a.iter().zip(b).take(3).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0);
        sum += u64::from(d);
        bad += usize::from(d > 24);
    }
    let n = (px.len() / 4).max(1) as f64;
    let (mean, bad) = (sum as f64 / n, bad as f64 / n);
    println!("{name}: mean channel difference {mean:.3}/255, {:.3}% of pixels off by > 24/255", 100.0 * bad);
    assert!(mean < 2.0 && bad < 0.01, "{name} differs from its snapshot: mean {mean}, bad share {bad}");
}
