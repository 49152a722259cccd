//! The Fissure runtime behind a C ABI, for training apps in C, C++, C# (Unity) or Python.
//!
//! `capi/include/fissure.h` is generated from this file by cbindgen (the crate's test
//! `header_is_current` fails when the two differ; `UPDATE_HEADER=1` rewrites it). The samples in
//! `capi/examples/` (C, C#, Python) run in CI and must give the same forces as `fissure run`.
//!
//! Conventions, for every function:
//! - It returns a [`FissureStatus`]; on anything but `FISSURE_OK` the reason is in
//!   [`fissure_last_error`] (per thread, until that thread's next failing call).
//! - No panic crosses the boundary: each entry point catches it and returns
//!   `FISSURE_ERROR_PANIC` with the message. A scene whose call panicked may be half-updated:
//!   free it.
//! - A null pointer where a value is required is `FISSURE_ERROR_ARGUMENT`, never a crash.
//! - Handles are opaque. A [`FissureScene`] is not thread-safe: calls on one scene must not
//!   overlap (one thread at a time; it may move between threads). A [`FissureHaptics`] handle
//!   may be sampled from one other thread (the 1 kHz loop) while the scene steps.
//! - Units are SI (metres, seconds, newtons, pascals) in the scene's frame: right-handed, the axes
//!   those of the mesh file the scenario meshed (see `docs/package-format.md` for converting to
//!   Unity's left-handed, y-up frame). Orientations are unit quaternions `w, x, y, z`.
//! - Pointers returned into a scene's buffers stay valid until the next call that is documented
//!   to change them (`fissure_step`, `fissure_free`).

mod scene;

use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, Mutex, Weak};

use fissure::backend::BackendKind;
use fissure::contact::{InstrumentMotion, InstrumentPose};
use fissure::haptics::DeviceLimits;
use fissure::haptics::render::{RenderSettings, Renderer};
use fissure::haptics::session::ModelBuilder;
use fissure::pipeline::{ScenePipeline, SceneReport};

/// What a call did.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FissureStatus {
    /// Done.
    FissureOk = 0,
    /// A null pointer, a string that is not UTF-8, a value out of its range (an instrument index,
    /// a non-finite or non-unit pose, a buffer too small).
    FissureErrorArgument = 1,
    /// The package or scenario could not be read or is invalid (the message names the file and
    /// the field).
    FissureErrorLoad = 2,
    /// The step failed (non-finite values; the state is left as it was before the step).
    FissureErrorStep = 3,
    /// The backend does not offer this (the haptic force's condensed stiffness on a backend
    /// without `solve_many`).
    FissureErrorUnsupported = 4,
    /// A panic inside the library (a bug): the message says where. Free the scene.
    FissureErrorPanic = 5,
}

/// `fissure_open`'s backend: the CPU (f64, the reference).
pub const FISSURE_BACKEND_CPU: u32 = 0;
/// `fissure_open`'s backend: the GPU (f32, wgpu); without a usable adapter the scene runs on
/// the CPU and [`fissure_backend_message`] says why.
pub const FISSURE_BACKEND_GPU: u32 = 1;

/// A rigid pose.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FissurePose {
    /// Position of the blade's centre, metres.
    pub position_m: [f64; 3],
    /// Orientation, unit quaternion `w, x, y, z` (blade length along local x, width along
    /// local y, thickness along local z).
    pub orientation_wxyz: [f64; 4],
}

/// A force and a torque.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FissureWrench {
    /// Newtons.
    pub force_n: [f64; 3],
    /// Newton metres.
    pub torque_n_m: [f64; 3],
}

/// An instrument's blade: a box `length x width x thickness` whose edges and corners are rounded
/// with radius `edge_radius_m` = thickness / 2 (the Minkowski sum of a flat rectangle
/// `(length - thickness) x (width - thickness)` and a ball of that radius), centred on the pose's
/// position.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FissureBlade {
    /// Along local x, metres.
    pub length_m: f64,
    /// Along local y, metres.
    pub width_m: f64,
    /// Along local z, metres.
    pub thickness_m: f64,
    /// Rounding radius of the edges and corners, metres.
    pub edge_radius_m: f64,
}

/// What a scene holds.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FissureSceneInfo {
    /// Nodes (positions hold 3 doubles per node).
    pub num_nodes: u64,
    /// Tetrahedra.
    pub num_tets: u64,
    /// Instruments (0: the scene has no contact stage).
    pub num_instruments: u64,
    /// Constraint groups that are not instruments (a fixed base).
    pub num_groups: u64,
    /// 1 when some region can fracture (elements are then removed during the run).
    pub has_fracture: u32,
    /// The backend the scene runs on: `FISSURE_BACKEND_CPU` or `FISSURE_BACKEND_GPU`.
    pub backend: u32,
    /// The time step, seconds.
    pub dt_s: f64,
    /// Simulated time now, seconds.
    pub time_s: f64,
}

/// What one `fissure_step` did.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FissureStepReport {
    /// Step number (1 for the first step).
    pub step: u64,
    /// Simulated time at the end of the step, seconds.
    pub time_s: f64,
    /// Wall-clock time of the step, milliseconds.
    pub step_ms: f64,
    /// CG iterations of the step's solve.
    pub cg_iterations: u64,
    /// The solve's true relative residual `|b - A x| / |b|`.
    pub rel_residual: f64,
    /// 1 when the solve reached the scene's tolerance, 0 when it stopped at the iteration cap.
    pub converged: u32,
    /// Elements with `det F <= 0` at the start of the step.
    pub inverted_elements: u32,
    /// Largest node displacement from rest, metres.
    pub max_displacement_m: f64,
    /// Nodes held by instruments after the step.
    pub contact_nodes: u64,
    /// Nodes captured this step.
    pub captured: u64,
    /// Nodes released this step.
    pub released: u64,
    /// Elements removed this step (their ids: `fissure_removed_elements`).
    pub removed_elements: u64,
    /// Elements removed so far.
    pub removed_total: u64,
    /// 1 when this step changed the boundary triangles (`fissure_boundary`).
    pub boundary_changed: u32,
    /// Reserved, 0.
    pub reserved: u32,
}

/// Device limits of the haptic force (`fissure_haptics_start`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FissureDeviceLimits {
    /// Largest force rendered, newtons.
    pub max_force_n: f64,
    /// Stiffest spring rendered stably, N/m.
    pub max_stiffness_n_per_m: f64,
    /// Largest torque rendered, N m (0: force only, a 3-DOF device).
    pub max_torque_n_m: f64,
    /// Stiffest rotational spring rendered stably, N m / rad.
    pub max_rotational_stiffness_n_m_per_rad: f64,
}

/// An open scene (opaque).
pub struct FissureScene {
    pipeline: ScenePipeline,
    /// The motion each instrument had when the scene was opened (the package's script).
    scripted: Vec<InstrumentMotion>,
    names: Vec<CString>,
    /// Instruments' poses to reach by the end of the next step (live drive).
    pending: Vec<Option<InstrumentPose>>,
    last: Option<SceneReport>,
    backend_message: Option<CString>,
    /// A copy of the positions, refreshed on demand after a step.
    positions: Vec<f64>,
    positions_stale: bool,
    rest: Vec<f64>,
    tets: Vec<u32>,
    region: Vec<u32>,
    /// The element mask as of the last step (only with fracture).
    active: Vec<f64>,
    removed_last: Vec<u32>,
    boundary: Vec<u32>,
    boundary_region: Vec<u32>,
    /// Grows with every step that removed elements.
    boundary_version: u64,
    /// Elements were removed since `boundary` was built: rebuilt when next asked for (a scene
    /// whose app never draws it from here never pays for it).
    boundary_stale: bool,
    haptics: Option<HapticsLink>,
}

/// The scene's side of a haptic handle.
struct HapticsLink {
    instrument: usize,
    builder: ModelBuilder,
    renderer: Weak<Mutex<Renderer>>,
}

/// The haptic force of one instrument, sampled at the device's rate (opaque).
pub struct FissureHaptics {
    renderer: Arc<Mutex<Renderer>>,
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

/// An error with its status.
struct Failure(FissureStatus, String);

fn fail<T>(status: FissureStatus, message: impl Into<String>) -> Result<T, Failure> {
    Err(Failure(status, message.into()))
}

fn set_error(message: &str) {
    let c = CString::new(message.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// Runs `f`, turning its error or panic into a status and the thread's message.
fn guard(what: &str, f: impl FnOnce() -> Result<(), Failure>) -> FissureStatus {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => FissureStatus::FissureOk,
        Ok(Err(Failure(status, message))) => {
            set_error(&format!("{what}: {message}"));
            status
        }
        Err(panic) => {
            let text = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            set_error(&format!("{what}: internal error (panic): {text}"));
            FissureStatus::FissureErrorPanic
        }
    }
}

fn arg_error<T>(message: impl Into<String>) -> Result<T, Failure> {
    fail(FissureStatus::FissureErrorArgument, message)
}

/// `ptr` as a reference, or an argument error naming `name`.
///
/// # Safety
/// `ptr` is null or points to a valid `T`.
unsafe fn deref<'a, T>(ptr: *const T, name: &str) -> Result<&'a T, Failure> {
    // SAFETY: the caller's contract.
    match unsafe { ptr.as_ref() } {
        Some(r) => Ok(r),
        None => arg_error(format!("{name} is null")),
    }
}

/// # Safety
/// `ptr` is null or points to a valid, unaliased `T`.
unsafe fn deref_mut<'a, T>(ptr: *mut T, name: &str) -> Result<&'a mut T, Failure> {
    // SAFETY: the caller's contract.
    match unsafe { ptr.as_mut() } {
        Some(r) => Ok(r),
        None => arg_error(format!("{name} is null")),
    }
}

/// # Safety
/// `ptr` is null or a NUL-terminated string.
unsafe fn string<'a>(ptr: *const c_char, name: &str) -> Result<&'a str, Failure> {
    if ptr.is_null() {
        return arg_error(format!("{name} is null"));
    }
    // SAFETY: the caller's contract.
    let c = unsafe { CStr::from_ptr(ptr) };
    c.to_str().or_else(|_| arg_error(format!("{name} is not UTF-8")))
}

fn pose_in(p: &FissurePose, name: &str) -> Result<InstrumentPose, Failure> {
    if !p.position_m.iter().chain(&p.orientation_wxyz).all(|v| v.is_finite()) {
        return arg_error(format!("{name}: expected finite values, got {p:?}"));
    }
    let norm = p.orientation_wxyz.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > 1e-6 {
        return arg_error(format!("{name}: the orientation is not a unit quaternion (norm {norm})"));
    }
    Ok(InstrumentPose { position_m: p.position_m, orientation: p.orientation_wxyz })
}

fn pose_out(p: InstrumentPose) -> FissurePose {
    FissurePose { position_m: p.position_m, orientation_wxyz: p.orientation }
}

/// The library's version, a static NUL-terminated string (`"0.1.0"`).
#[unsafe(no_mangle)]
pub extern "C" fn fissure_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// The message of this thread's last failed call (empty if none failed yet): valid until this
/// thread's next failing call. Thread-safe.
#[unsafe(no_mangle)]
pub extern "C" fn fissure_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// Opens a package (`.fsp`), a scenario source (`.toml`) or a built-in scene by name
/// (`"blunt-dissection"`), and builds it on `backend` (`FISSURE_BACKEND_CPU` or
/// `FISSURE_BACKEND_GPU`). On success `*out` is the scene, to be freed with `fissure_free`.
///
/// # Safety
/// `path` is a NUL-terminated UTF-8 string; `out` points to writable storage for a pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_open(path: *const c_char, backend: u32, out: *mut *mut FissureScene) -> FissureStatus {
    guard("fissure_open", || {
        // SAFETY: the function's contract.
        let out = unsafe { deref_mut(out, "out") }?;
        *out = std::ptr::null_mut();
        // SAFETY: the function's contract.
        let path = unsafe { string(path, "path") }?;
        let scene = FissureScene::open(path, backend)?;
        *out = Box::into_raw(Box::new(scene));
        Ok(())
    })
}

/// Frees a scene (null is allowed). Pointers into it become invalid. A haptic handle of the
/// scene stays valid and keeps its last model.
///
/// # Safety
/// `scene` is null or came from `fissure_open` and was not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_free(scene: *mut FissureScene) {
    if !scene.is_null() {
        // SAFETY: the function's contract.
        let _ = catch_unwind(AssertUnwindSafe(|| drop(unsafe { Box::from_raw(scene) })));
    }
}

/// Why the scene runs on the CPU though the GPU was asked for, or null when it runs where asked.
/// The string lives as long as the scene.
///
/// # Safety
/// `scene` is null or a live scene.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_backend_message(scene: *const FissureScene) -> *const c_char {
    // SAFETY: the function's contract.
    match unsafe { scene.as_ref() }.and_then(|s| s.backend_message.as_ref()) {
        Some(m) => m.as_ptr(),
        None => std::ptr::null(),
    }
}

/// What the scene holds.
///
/// # Safety
/// `scene` is a live scene; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_info(scene: *const FissureScene, out: *mut FissureSceneInfo) -> FissureStatus {
    guard("fissure_info", || {
        // SAFETY: the function's contract.
        let (scene, out) = unsafe { (deref(scene, "scene")?, deref_mut(out, "out")?) };
        let b = scene.pipeline.backend();
        let model = b.model();
        *out = FissureSceneInfo {
            num_nodes: model.num_nodes() as u64,
            num_tets: model.num_tets() as u64,
            num_instruments: scene.scripted.len() as u64,
            num_groups: scene.pipeline.base_groups.len() as u64,
            has_fracture: u32::from(scene.pipeline.has_fracture()),
            backend: if b.kind() == BackendKind::Gpu { FISSURE_BACKEND_GPU } else { FISSURE_BACKEND_CPU },
            dt_s: b.settings().dt_s,
            time_s: scene.pipeline.time_s(),
        };
        Ok(())
    })
}

/// Instrument `i`'s name (a NUL-terminated string that lives as long as the scene).
///
/// # Safety
/// `scene` is a live scene; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_instrument_name(
    scene: *const FissureScene,
    instrument: u64,
    out: *mut *const c_char,
) -> FissureStatus {
    guard("fissure_instrument_name", || {
        // SAFETY: the function's contract.
        let (scene, out) = unsafe { (deref(scene, "scene")?, deref_mut(out, "out")?) };
        *out = scene.names[scene.instrument(instrument)?].as_ptr();
        Ok(())
    })
}

/// The index of the instrument named `name`.
///
/// # Safety
/// `scene` is a live scene; `name` a NUL-terminated string; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_instrument_index(
    scene: *const FissureScene,
    name: *const c_char,
    out: *mut u64,
) -> FissureStatus {
    guard("fissure_instrument_index", || {
        // SAFETY: the function's contract.
        let (scene, name, out) = unsafe { (deref(scene, "scene")?, string(name, "name")?, deref_mut(out, "out")?) };
        match scene.names.iter().position(|n| n.to_bytes() == name.as_bytes()) {
            Some(i) => {
                *out = i as u64;
                Ok(())
            }
            None => {
                let all: Vec<String> = scene.names.iter().map(|n| n.to_string_lossy().into_owned()).collect();
                arg_error(format!("no instrument named '{name}' (the scene has: {})", all.join(", ")))
            }
        }
    })
}

/// Instrument `i`'s blade.
///
/// # Safety
/// `scene` is a live scene; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_instrument_blade(
    scene: *const FissureScene,
    instrument: u64,
    out: *mut FissureBlade,
) -> FissureStatus {
    guard("fissure_instrument_blade", || {
        // SAFETY: the function's contract.
        let (scene, out) = unsafe { (deref(scene, "scene")?, deref_mut(out, "out")?) };
        let i = scene.instrument(instrument)?;
        let inst =
            &scene.pipeline.contact.as_ref().expect("a scene with instruments has a contact stage").instruments[i];
        *out = FissureBlade {
            length_m: inst.length_m,
            width_m: inst.width_m,
            thickness_m: inst.thickness_m,
            edge_radius_m: 0.5 * inst.thickness_m,
        };
        Ok(())
    })
}

/// Instrument `i`'s pose now (at the scene's time): where the last step left it.
///
/// # Safety
/// `scene` is a live scene; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_instrument_pose(
    scene: *const FissureScene,
    instrument: u64,
    out: *mut FissurePose,
) -> FissureStatus {
    guard("fissure_instrument_pose", || {
        // SAFETY: the function's contract.
        let (scene, out) = unsafe { (deref(scene, "scene")?, deref_mut(out, "out")?) };
        *out = pose_out(scene.current_pose(scene.instrument(instrument)?));
        Ok(())
    })
}

/// Instrument `i`'s pose at time `t_s` in the motion the package scripted (whether or not it is
/// being driven live now): for a training app that replays the package's motion, or offsets it.
///
/// # Safety
/// `scene` is a live scene; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_scripted_pose(
    scene: *const FissureScene,
    instrument: u64,
    t_s: f64,
    out: *mut FissurePose,
) -> FissureStatus {
    guard("fissure_scripted_pose", || {
        // SAFETY: the function's contract.
        let (scene, out) = unsafe { (deref(scene, "scene")?, deref_mut(out, "out")?) };
        if !t_s.is_finite() {
            return arg_error(format!("t_s = {t_s}: expected a finite time"));
        }
        *out = pose_out(scene.scripted[scene.instrument(instrument)?].pose(t_s));
        Ok(())
    })
}

/// Drives instrument `i` live: it moves from its pose now to `pose` over the next step (the
/// blade's sweep is tested for capture as for a scripted motion), and stays there until set
/// again. From the first call on, the instrument no longer follows the package's script. Call it
/// before each `fissure_step` with the device's pose.
///
/// # Safety
/// `scene` is a live scene; `pose` is readable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_set_instrument_pose(
    scene: *mut FissureScene,
    instrument: u64,
    pose: *const FissurePose,
) -> FissureStatus {
    guard("fissure_set_instrument_pose", || {
        // SAFETY: the function's contract.
        let (scene, pose) = unsafe { (deref_mut(scene, "scene")?, deref(pose, "pose")?) };
        let i = scene.instrument(instrument)?;
        scene.pending[i] = Some(pose_in(pose, "pose")?);
        Ok(())
    })
}

/// One time step. `out` may be null. Invalidates the pointers from `fissure_positions`,
/// `fissure_removed_elements` and (when the report's `boundary_changed` is 1) `fissure_boundary`.
/// A failed step leaves the scene as it was; with a haptic handle, a haptic model that cannot
/// be built fails the call after the step was taken (the message says so, `*out` is filled).
///
/// # Safety
/// `scene` is a live scene; `out` is null or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_step(scene: *mut FissureScene, out: *mut FissureStepReport) -> FissureStatus {
    guard("fissure_step", || {
        // SAFETY: the function's contract.
        let scene = unsafe { deref_mut(scene, "scene") }?;
        let (report, haptic_error) = scene.step()?;
        // SAFETY: the function's contract.
        if let Some(out) = unsafe { out.as_mut() } {
            *out = report;
        }
        haptic_error.map_or(Ok(()), Err)
    })
}

/// The force the tissue exerted on instrument `i` in the last step, and its torque about the
/// blade's centre (zero before the first step or without contact). This is what the surgeon
/// feels through the instrument.
///
/// # Safety
/// `scene` is a live scene; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_instrument_wrench(
    scene: *const FissureScene,
    instrument: u64,
    out: *mut FissureWrench,
) -> FissureStatus {
    guard("fissure_instrument_wrench", || {
        // SAFETY: the function's contract.
        let (scene, out) = unsafe { (deref(scene, "scene")?, deref_mut(out, "out")?) };
        let i = scene.instrument(instrument)?;
        *out = scene.reaction(&scene.names[i].to_string_lossy());
        Ok(())
    })
}

/// The reaction of the constraint group named `group` (a fixed base: the force the tissue
/// exerts on it, torque about its torque point) in the last step.
///
/// # Safety
/// `scene` is a live scene; `group` a NUL-terminated string; `out` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_group_wrench(
    scene: *const FissureScene,
    group: *const c_char,
    out: *mut FissureWrench,
) -> FissureStatus {
    guard("fissure_group_wrench", || {
        // SAFETY: the function's contract.
        let (scene, group, out) = unsafe { (deref(scene, "scene")?, string(group, "group")?, deref_mut(out, "out")?) };
        if !scene.pipeline.base_groups.iter().any(|g| g.name == group) {
            let all: Vec<&str> = scene.pipeline.base_groups.iter().map(|g| g.name.as_str()).collect();
            return arg_error(format!("no group named '{group}' (the scene has: {})", all.join(", ")));
        }
        *out = scene.reaction(group);
        Ok(())
    })
}

/// The current node positions: `*out` points to `*len` = 3 x nodes doubles (x, y, z per node,
/// metres), owned by the scene, valid until the next `fissure_step` or `fissure_free`. On the GPU
/// this downloads them (once per step, however often it is called).
///
/// # Safety
/// `scene` is a live scene; `out` and `len` are writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_positions(
    scene: *mut FissureScene,
    out: *mut *const f64,
    len: *mut u64,
) -> FissureStatus {
    guard("fissure_positions", || {
        // SAFETY: the function's contract.
        let (scene, out, len) = unsafe { (deref_mut(scene, "scene")?, deref_mut(out, "out")?, deref_mut(len, "len")?) };
        let x = scene.positions()?;
        *out = x.as_ptr();
        *len = x.len() as u64;
        Ok(())
    })
}

/// Copies the current positions into `dst`, which holds `capacity` doubles (at least 3 x nodes).
///
/// # Safety
/// `scene` is a live scene; `dst` is writable for `capacity` doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_copy_positions(
    scene: *mut FissureScene,
    dst: *mut f64,
    capacity: u64,
) -> FissureStatus {
    guard("fissure_copy_positions", || {
        // SAFETY: the function's contract.
        let scene = unsafe { deref_mut(scene, "scene") }?;
        if dst.is_null() {
            return arg_error("dst is null");
        }
        let x = scene.positions()?;
        if capacity < x.len() as u64 {
            return arg_error(format!("capacity {capacity}: expected at least {} doubles (3 per node)", x.len()));
        }
        // SAFETY: `dst` holds `capacity >= x.len()` doubles (the function's contract).
        unsafe { std::ptr::copy_nonoverlapping(x.as_ptr(), dst, x.len()) };
        Ok(())
    })
}

/// The mesh: rest positions (`*rest`: 3 x nodes doubles, metres), tetrahedra (`*tets`: 4 x tets
/// node indices, positively oriented) and each tetrahedron's region id (`*region`: tets values).
/// Any of the out pointers may be null. Valid until `fissure_free`.
///
/// # Safety
/// `scene` is a live scene; each out pointer is null or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_mesh(
    scene: *const FissureScene,
    rest: *mut *const f64,
    tets: *mut *const u32,
    region: *mut *const u32,
) -> FissureStatus {
    guard("fissure_mesh", || {
        // SAFETY: the function's contract.
        let scene = unsafe { deref(scene, "scene") }?;
        // SAFETY: the function's contract: each is null or writable.
        unsafe {
            if let Some(r) = rest.as_mut() {
                *r = scene.rest.as_ptr();
            }
            if let Some(t) = tets.as_mut() {
                *t = scene.tets.as_ptr();
            }
            if let Some(g) = region.as_mut() {
                *g = scene.region.as_ptr();
            }
        }
        Ok(())
    })
}

/// The boundary of the tissue now, to render it: `*count` triangles, `*triangles` their 3 x count
/// node indices (counter-clockwise seen from outside), `*region` the region id of each (that of
/// the tetrahedron it bounds). When fracture removes elements, `*version` grows and the boundary
/// of the remaining ones (the faces a removed element shared appear, its own go) is rebuilt at
/// the next call; the pointers are valid until a step that changes it (`boundary_changed` in the
/// step report) or `fissure_free`. `region` and `version` may be null.
///
/// # Safety
/// `scene` is a live scene; `triangles` and `count` are writable, `region` and `version` null or
/// writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_boundary(
    scene: *mut FissureScene,
    triangles: *mut *const u32,
    region: *mut *const u32,
    count: *mut u64,
    version: *mut u64,
) -> FissureStatus {
    guard("fissure_boundary", || {
        // SAFETY: the function's contract.
        let (scene, triangles, count) =
            unsafe { (deref_mut(scene, "scene")?, deref_mut(triangles, "triangles")?, deref_mut(count, "count")?) };
        if scene.boundary_stale {
            scene.refresh_boundary();
        }
        *triangles = scene.boundary.as_ptr();
        *count = scene.boundary_region.len() as u64;
        // SAFETY: the function's contract: null or writable.
        unsafe {
            if let Some(r) = region.as_mut() {
                *r = scene.boundary_region.as_ptr();
            }
            if let Some(v) = version.as_mut() {
                *v = scene.boundary_version;
            }
        }
        Ok(())
    })
}

/// The elements the last step removed (fracture): `*count` element indices at `*ids`, valid
/// until the next `fissure_step` or `fissure_free`.
///
/// # Safety
/// `scene` is a live scene; `ids` and `count` are writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_removed_elements(
    scene: *const FissureScene,
    ids: *mut *const u32,
    count: *mut u64,
) -> FissureStatus {
    guard("fissure_removed_elements", || {
        // SAFETY: the function's contract.
        let (scene, ids, count) =
            unsafe { (deref(scene, "scene")?, deref_mut(ids, "ids")?, deref_mut(count, "count")?) };
        *ids = scene.removed_last.as_ptr();
        *count = scene.removed_last.len() as u64;
        Ok(())
    })
}

/// Starts the haptic force of instrument `i` (`limits`: the device's, or null for a desktop
/// device's defaults: 3.3 N, 1 N/mm, no torque). After each `fissure_step` the scene builds the
/// step's local model (the force at the step, the condensed stiffness at the instrument from 3
/// extra solves), and `fissure_haptics_sample` turns a device pose into a force at the device's
/// rate between steps. One handle per scene: a second call replaces the first's link. Free the
/// handle with `fissure_haptics_free`.
///
/// # Safety
/// `scene` is a live scene; `limits` null or readable; `out` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_haptics_start(
    scene: *mut FissureScene,
    instrument: u64,
    limits: *const FissureDeviceLimits,
    out: *mut *mut FissureHaptics,
) -> FissureStatus {
    guard("fissure_haptics_start", || {
        // SAFETY: the function's contract.
        let (scene, out) = unsafe { (deref_mut(scene, "scene")?, deref_mut(out, "out")?) };
        *out = std::ptr::null_mut();
        let i = scene.instrument(instrument)?;
        // SAFETY: the function's contract: null or readable.
        let limits = match unsafe { limits.as_ref() } {
            Some(l) => DeviceLimits {
                max_force_n: l.max_force_n,
                max_stiffness_n_per_m: l.max_stiffness_n_per_m,
                max_torque_n_m: l.max_torque_n_m,
                max_rotational_stiffness_n_m_per_rad: l.max_rotational_stiffness_n_m_per_rad,
            },
            None => DeviceLimits::default(),
        };
        let render = RenderSettings::default();
        render.validate(&limits).or_else(|e| arg_error(format!("limits: {e}")))?;
        let renderer = Arc::new(Mutex::new(Renderer::new(render, limits)));
        scene.haptics = Some(HapticsLink {
            instrument: i,
            builder: ModelBuilder::new(i, limits, None),
            renderer: Arc::downgrade(&renderer),
        });
        *out = Box::into_raw(Box::new(FissureHaptics { renderer }));
        Ok(())
    })
}

/// The force (and torque, for a device with `max_torque_n_m > 0`) to render at simulated time
/// `t_s` for the device at `pose`, from the last step's local model (zero before the first step).
/// Call it at the device's rate with increasing times; the step's time runs one step ahead of the
/// samples (a sample at `t` uses the model of the step that ended at or before `t`). Thread-safe
/// against `fissure_step` on the scene (one sampling thread per handle).
///
/// # Safety
/// `haptics` is a live handle; `pose` readable; `out` writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_haptics_sample(
    haptics: *const FissureHaptics,
    t_s: f64,
    pose: *const FissurePose,
    out: *mut FissureWrench,
) -> FissureStatus {
    guard("fissure_haptics_sample", || {
        // SAFETY: the function's contract.
        let (h, pose, out) = unsafe { (deref(haptics, "haptics")?, deref(pose, "pose")?, deref_mut(out, "out")?) };
        let pose = pose_in(pose, "pose")?;
        if !t_s.is_finite() {
            return arg_error(format!("t_s = {t_s}: expected a finite time"));
        }
        let mut r = h.renderer.lock().unwrap_or_else(|p| p.into_inner());
        let s = r.sample_pose(t_s, pose.position_m, Some(pose.orientation));
        *out = FissureWrench { force_n: s.force_n, torque_n_m: s.torque_n_m };
        Ok(())
    })
}

/// Frees a haptic handle (null is allowed); the scene stops building its model.
///
/// # Safety
/// `haptics` is null or came from `fissure_haptics_start` and was not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fissure_haptics_free(haptics: *mut FissureHaptics) {
    if !haptics.is_null() {
        // SAFETY: the function's contract.
        let _ = catch_unwind(AssertUnwindSafe(|| drop(unsafe { Box::from_raw(haptics) })));
    }
}
