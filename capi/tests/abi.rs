//! The C ABI called as C calls it (through the `extern "C"` functions): statuses and messages
//! for bad arguments and files, the removed-element events and the boundary after fracture, and
//! the haptic handle sampled from another thread while the scene steps.

use std::ffi::{CStr, CString, c_char};
use std::ptr;

use fissure_capi::*;

fn last_error() -> String {
    // SAFETY: the library returns a NUL-terminated string valid until this thread's next failure.
    unsafe { CStr::from_ptr(fissure_last_error()) }.to_string_lossy().into_owned()
}

fn open(path: &str) -> *mut FissureScene {
    let c = CString::new(path).expect("no NUL");
    let mut scene = ptr::null_mut();
    // SAFETY: valid string and out pointer.
    let s = unsafe { fissure_open(c.as_ptr(), FISSURE_BACKEND_CPU, &mut scene) };
    assert_eq!(s, FissureStatus::FissureOk, "{}", last_error());
    scene
}

fn step(scene: *mut FissureScene) -> FissureStepReport {
    let mut r = FissureStepReport::default();
    // SAFETY: a live scene.
    let s = unsafe { fissure_step(scene, &mut r) };
    assert_eq!(s, FissureStatus::FissureOk, "{}", last_error());
    r
}

#[test]
fn bad_arguments_get_a_status_and_a_message_naming_them() {
    let mut scene = ptr::null_mut();
    // SAFETY: null pointers are part of the contract's checked cases.
    unsafe {
        assert_eq!(fissure_open(ptr::null(), 0, &mut scene), FissureStatus::FissureErrorArgument);
        assert!(last_error().contains("path is null"), "{}", last_error());
        let missing = CString::new("/nonexistent/case.fsp").expect("no NUL");
        assert_eq!(fissure_open(missing.as_ptr(), 0, &mut scene), FissureStatus::FissureErrorLoad);
        assert!(last_error().contains("/nonexistent/case.fsp"), "the message names the file: {}", last_error());
        assert!(scene.is_null());
        let name = CString::new("demo-block").expect("no NUL");
        assert_eq!(fissure_open(name.as_ptr(), 7, &mut scene), FissureStatus::FissureErrorArgument);
        assert!(last_error().contains("backend 7"), "{}", last_error());
        assert_eq!(fissure_open(name.as_ptr(), 0, ptr::null_mut()), FissureStatus::FissureErrorArgument);
        let nonsense = CString::new("no-such-scene").expect("no NUL");
        assert_eq!(fissure_open(nonsense.as_ptr(), 0, &mut scene), FissureStatus::FissureErrorLoad);
        assert!(last_error().contains("blunt-dissection"), "lists the built-in scenes: {}", last_error());
        fissure_free(ptr::null_mut());
    }
    let scene = open("blunt-dissection");
    // SAFETY: a live scene; out pointers valid or deliberately null.
    unsafe {
        let mut pose = FissurePose::default();
        assert_eq!(fissure_instrument_pose(scene, 2, &mut pose), FissureStatus::FissureErrorArgument);
        assert!(last_error().contains("instrument 2: the scene has 2"), "{}", last_error());
        assert_eq!(fissure_instrument_pose(scene, 0, &mut pose), FissureStatus::FissureOk);
        let mut bad = pose;
        bad.orientation_wxyz = [1.0, 1.0, 0.0, 0.0];
        assert_eq!(fissure_set_instrument_pose(scene, 0, &bad), FissureStatus::FissureErrorArgument);
        assert!(last_error().contains("not a unit quaternion"), "{}", last_error());
        bad = pose;
        bad.position_m[1] = f64::NAN;
        assert_eq!(fissure_set_instrument_pose(scene, 0, &bad), FissureStatus::FissureErrorArgument);
        assert!(last_error().contains("finite"), "{}", last_error());
        assert_eq!(fissure_set_instrument_pose(scene, 0, ptr::null()), FissureStatus::FissureErrorArgument);
        let mut small = vec![0.0; 10];
        assert_eq!(fissure_copy_positions(scene, small.as_mut_ptr(), 10), FissureStatus::FissureErrorArgument);
        assert!(last_error().contains("expected at least 14175"), "{}", last_error());
        let name = CString::new("spatula-right").expect("no NUL");
        let mut index = 9;
        assert_eq!(fissure_instrument_index(scene, name.as_ptr(), &mut index), FissureStatus::FissureOk);
        assert_eq!(index, 1);
        let nope = CString::new("scalpel").expect("no NUL");
        assert_eq!(fissure_instrument_index(scene, nope.as_ptr(), &mut index), FissureStatus::FissureErrorArgument);
        assert!(last_error().contains("spatula-left, spatula-right"), "{}", last_error());
        let mut out: *const c_char = ptr::null();
        assert_eq!(fissure_instrument_name(scene, 0, &mut out), FissureStatus::FissureOk);
        assert_eq!(CStr::from_ptr(out).to_str(), Ok("spatula-left"));
        let mut blade = FissureBlade::default();
        assert_eq!(fissure_instrument_blade(scene, 0, &mut blade), FissureStatus::FissureOk);
        assert_eq!(blade.edge_radius_m, 0.5 * blade.thickness_m);
        let base = CString::new("nothing").expect("no NUL");
        let mut w = FissureWrench::default();
        assert_eq!(fissure_group_wrench(scene, base.as_ptr(), &mut w), FissureStatus::FissureErrorArgument);
        fissure_free(scene);
        assert_eq!(CStr::from_ptr(fissure_version()).to_str(), Ok(env!("CARGO_PKG_VERSION")));
    }
}

/// Blunt dissection until elements break: the step reports them, their ids are the elements
/// that went from active to removed, and the boundary is rebuilt to the active elements' one.
#[test]
fn removed_elements_and_the_boundary_follow_fracture() {
    let scene = open("blunt-dissection");
    let spec = fissure::scenes::built_in("blunt-dissection", 1.0).expect("built in").expect("builds");
    let tets = &spec.model.mesh.tets;
    let (mut tris, mut region, mut count, mut version) = (ptr::null(), ptr::null(), 0u64, 0u64);
    // SAFETY: a live scene, valid out pointers.
    unsafe {
        assert_eq!(fissure_boundary(scene, &mut tris, &mut region, &mut count, &mut version), FissureStatus::FissureOk);
    }
    let first_version = version;
    assert_eq!(count as usize, fissure::mesh::boundary_faces(tets, |_| true).len());
    let mut active = vec![true; tets.len()];
    let mut removed_steps = 0;
    for _ in 0..60 {
        let r = step(scene);
        let (mut ids, mut n) = (ptr::null(), 0u64);
        // SAFETY: as above; the ids live until the next step.
        let ids = unsafe {
            assert_eq!(fissure_removed_elements(scene, &mut ids, &mut n), FissureStatus::FissureOk);
            std::slice::from_raw_parts(ids, n as usize).to_vec()
        };
        assert_eq!(n, r.removed_elements, "step {}", r.step);
        assert_eq!(r.boundary_changed, u32::from(n > 0));
        for &e in &ids {
            assert!(active[e as usize], "step {}: element {e} reported removed twice", r.step);
            active[e as usize] = false;
        }
        if n > 0 {
            removed_steps += 1;
            // SAFETY: as above.
            let (t, g) = unsafe {
                assert_eq!(
                    fissure_boundary(scene, &mut tris, &mut region, &mut count, &mut version),
                    FissureStatus::FissureOk
                );
                (
                    std::slice::from_raw_parts(tris, 3 * count as usize),
                    std::slice::from_raw_parts(region, count as usize),
                )
            };
            let want = fissure::mesh::boundary_faces(tets, |e| active[e]);
            let got: Vec<[u32; 3]> = t.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
            assert_eq!(got, want.iter().map(|f| f.nodes).collect::<Vec<_>>(), "step {}", r.step);
            let regions: Vec<u32> = want.iter().map(|f| u32::from(spec.model.mesh.region[f.tet as usize])).collect();
            assert_eq!(g, &regions[..]);
        }
        assert_eq!(r.removed_total as usize, active.iter().filter(|a| !**a).count());
    }
    assert!(removed_steps > 0, "blunt dissection breaks elements within 60 steps");
    assert_eq!(version, first_version + removed_steps);
    // SAFETY: a live scene.
    unsafe { fissure_free(scene) };
}

/// The haptic force: zero before the first step, then near the step's force at the step's pose,
/// sampled from another thread while the scene steps.
#[test]
fn haptic_force_follows_the_steps_from_another_thread() {
    let scene = open("blunt-dissection");
    let mut h = ptr::null_mut();
    let mut pose = FissurePose::default();
    let mut w = FissureWrench::default();
    // SAFETY: a live scene; valid pointers.
    unsafe {
        assert_eq!(fissure_haptics_start(scene, 0, ptr::null(), &mut h), FissureStatus::FissureOk, "{}", last_error());
        assert_eq!(fissure_instrument_pose(scene, 0, &mut pose), FissureStatus::FissureOk);
        assert_eq!(fissure_haptics_sample(h, 0.001, &pose, &mut w), FissureStatus::FissureOk);
    }
    assert_eq!(w.force_n, [0.0; 3]);
    struct Handle(*mut FissureHaptics);
    // SAFETY: the handle is documented as usable from one other thread.
    unsafe impl Send for Handle {}
    let handle = Handle(h);
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sampler = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let h = handle;
            let mut samples = 0u64;
            let mut t = 0.0;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let mut out = FissureWrench::default();
                // Times that stay below the final sample's (the loop's clock only goes forwards).
                t = (t + 1e-7f64).min(0.5);
                // SAFETY: a live handle (freed after this thread is joined).
                let s = unsafe { fissure_haptics_sample(h.0, t, &pose, &mut out) };
                assert_eq!(s, FissureStatus::FissureOk);
                assert!(out.force_n.iter().all(|f| f.is_finite()));
                samples += 1;
            }
            (h, samples)
        })
    };
    let mut last = FissureStepReport::default();
    for _ in 0..30 {
        last = step(scene);
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let (handle, samples) = sampler.join().expect("the sampling thread");
    assert!(samples > 0);
    // After the last step: the device held at the blade's pose, a little after the step.
    // SAFETY: live scene and handle.
    unsafe {
        assert_eq!(fissure_instrument_pose(scene, 0, &mut pose), FissureStatus::FissureOk);
        assert_eq!(fissure_instrument_wrench(scene, 0, &mut w), FissureStatus::FissureOk);
    }
    let step_force = w.force_n;
    assert!(last.contact_nodes > 0 && step_force[0].abs() > 1e-4, "the blade presses the tissue: {step_force:?}");
    let mut rendered = FissureWrench::default();
    // The device moves to the blade's pose and rests there for 10 ms at 1 kHz (the jump from
    // where the sampler held it is damped by the passivity controller in the first samples).
    for j in 1..=10 {
        // SAFETY: live handle.
        let s = unsafe { fissure_haptics_sample(handle.0, last.time_s + 1e-3 * j as f64, &pose, &mut rendered) };
        assert_eq!(s, FissureStatus::FissureOk);
    }
    let err = (0..3).map(|k| (rendered.force_n[k] - step_force[k]).abs()).fold(0.0, f64::max);
    assert!(
        err <= 0.2 * step_force[0].abs(),
        "rendered {:?} N against the step's {step_force:?} N at the step's pose",
        rendered.force_n
    );
    // SAFETY: free each once.
    unsafe {
        fissure_haptics_free(handle.0);
        fissure_free(scene);
    }
}

/// `FISSURE_BACKEND_GPU` runs the scene on the GPU (lavapipe in CI) to the CPU's forces within
/// f32's reach: 1e-3 of the peak force over 15 steps of the small press.
#[cfg(feature = "gpu")]
#[test]
fn the_gpu_backend_runs_through_the_abi_near_the_cpu() {
    if let Err(e) = fissure::backend::gpu::GpuContext::new() {
        return fissure::skip::missing(fissure::skip::Requirement::GpuAdapter, "capi GPU scene", &format!("{e}"));
    }
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/small-press.toml");
    let c = CString::new(path.to_str().expect("utf-8")).expect("no NUL");
    let forces = |backend: u32| -> (Vec<f64>, FissureSceneInfo) {
        let mut scene = ptr::null_mut();
        let mut info = FissureSceneInfo::default();
        // SAFETY: valid pointers; the scene is freed below.
        unsafe {
            assert_eq!(fissure_open(c.as_ptr(), backend, &mut scene), FissureStatus::FissureOk, "{}", last_error());
            assert_eq!(fissure_info(scene, &mut info), FissureStatus::FissureOk);
            assert!(fissure_backend_message(scene).is_null(), "no fallback");
        }
        let mut out = Vec::new();
        for _ in 0..15 {
            step(scene);
            let mut w = FissureWrench::default();
            // SAFETY: a live scene.
            unsafe { assert_eq!(fissure_instrument_wrench(scene, 0, &mut w), FissureStatus::FissureOk) };
            out.push(w.force_n[2]);
        }
        let (mut x, mut n) = (ptr::null(), 0u64);
        // SAFETY: a live scene; freed once.
        unsafe {
            assert_eq!(fissure_positions(scene, &mut x, &mut n), FissureStatus::FissureOk);
            assert_eq!(n, 3 * info.num_nodes);
            assert!(std::slice::from_raw_parts(x, n as usize).iter().all(|v| v.is_finite()));
            fissure_free(scene);
        }
        (out, info)
    };
    let (cpu, ci) = forces(FISSURE_BACKEND_CPU);
    let (gpu, gi) = forces(FISSURE_BACKEND_GPU);
    assert_eq!((ci.backend, gi.backend), (FISSURE_BACKEND_CPU, FISSURE_BACKEND_GPU));
    let peak = cpu.iter().fold(0.0f64, |m, f| m.max(f.abs()));
    assert!(peak > 0.0, "the spatula presses the cube");
    let worst = cpu.iter().zip(&gpu).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) / peak;
    assert!(worst <= 1e-3, "GPU force differs from the CPU's by {worst:.2e} of the peak: {gpu:?} vs {cpu:?}");
}
