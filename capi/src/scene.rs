//! The scene behind a [`FissureScene`] handle: opening, the live drive, the step with its
//! removed-element events, the lazily rebuilt boundary and the haptic model, and the positions'
//! stable copy. The `extern "C"` functions in `lib.rs` only check arguments and call these.

use std::path::Path;

use fissure::backend::BackendKind;
use fissure::contact::{InstrumentMotion, InstrumentPose};
use fissure::pipeline::ScenePipeline;
use fissure::scene::SceneSpec;

use std::ffi::CString;

use crate::{
    FISSURE_BACKEND_CPU, FISSURE_BACKEND_GPU, Failure, FissureScene, FissureStatus, FissureStepReport, FissureWrench,
    arg_error, fail,
};

impl FissureScene {
    pub(crate) fn open(path: &str, backend: u32) -> Result<Self, Failure> {
        let kind = match backend {
            FISSURE_BACKEND_CPU => BackendKind::Cpu,
            FISSURE_BACKEND_GPU => BackendKind::Gpu,
            other => {
                return arg_error(format!(
                    "backend {other}: expected FISSURE_BACKEND_CPU (0) or FISSURE_BACKEND_GPU (1)"
                ));
            }
        };
        let spec = load(path)?;
        Self::from_spec(spec, kind)
    }

    pub(crate) fn from_spec(spec: SceneSpec, kind: BackendKind) -> Result<Self, Failure> {
        let scripted: Vec<InstrumentMotion> = spec.instruments.iter().map(|i| i.motion.clone()).collect();
        let names =
            spec.instruments.iter().map(|i| CString::new(i.name.replace('\0', " ")).unwrap_or_default()).collect();
        let mesh = &spec.model.mesh;
        let rest: Vec<f64> = mesh.rest.iter().flatten().copied().collect();
        let tets: Vec<u32> = mesh.tets.iter().flatten().copied().collect();
        let region: Vec<u32> = mesh.region.iter().map(|&r| u32::from(r)).collect();
        let has_fracture = spec.has_fracture();
        let ne = mesh.num_tets();
        let (pipeline, fallback) =
            ScenePipeline::new(spec, kind).or_else(|e| fail(FissureStatus::FissureErrorLoad, e.to_string()))?;
        Ok(Self {
            pending: vec![None; scripted.len()],
            scripted,
            names,
            pipeline,
            last: None,
            backend_message: fallback.map(|m| CString::new(m.replace('\0', " ")).unwrap_or_default()),
            positions: rest.clone(),
            positions_stale: false,
            rest,
            tets,
            region,
            active: if has_fracture { vec![1.0; ne] } else { Vec::new() },
            removed_last: Vec::new(),
            boundary: Vec::new(),
            boundary_region: Vec::new(),
            boundary_version: 1,
            boundary_stale: true,
            haptics: None,
        })
    }

    pub(crate) fn refresh_boundary(&mut self) {
        let mesh = &self.pipeline.backend().model().mesh;
        let active = &self.active;
        let faces = fissure::mesh::boundary_faces(&mesh.tets, |t| active.get(t).is_none_or(|&a| a != 0.0));
        self.boundary = faces.iter().flat_map(|f| f.nodes).collect();
        self.boundary_region = faces.iter().map(|f| self.region[f.tet as usize]).collect();
        self.boundary_stale = false;
    }

    pub(crate) fn instrument(&self, i: u64) -> Result<usize, Failure> {
        let n = self.scripted.len();
        match usize::try_from(i) {
            Ok(i) if i < n => Ok(i),
            _ => arg_error(format!("instrument {i}: the scene has {n} (0 to {})", n.saturating_sub(1) as i64)),
        }
    }

    pub(crate) fn current_pose(&self, i: usize) -> InstrumentPose {
        let t = self.pipeline.time_s();
        self.pipeline.contact.as_ref().map_or_else(|| self.scripted[i].pose(t), |c| c.instruments[i].motion.pose(t))
    }

    /// The step's report, and the failure to build its haptic model if that failed (the step
    /// itself was taken then).
    pub(crate) fn step(&mut self) -> Result<(FissureStepReport, Option<Failure>), Failure> {
        let t_start = self.pipeline.time_s();
        let t_end = t_start + self.pipeline.backend().settings().dt_s;
        for i in 0..self.pending.len() {
            if let Some(end) = self.pending[i].take() {
                let start = self.current_pose(i);
                if let Some(c) = &mut self.pipeline.contact {
                    c.drive(i, t_start, start, t_end, end);
                }
            }
        }
        let clock = std::time::Instant::now();
        let report = self.pipeline.step().or_else(|e| fail(FissureStatus::FissureErrorStep, e.to_string()))?;
        let step_ms = clock.elapsed().as_secs_f64() * 1e3;
        self.positions_stale = true;
        self.removed_last.clear();
        let mut boundary_changed = 0;
        if report.removed_elements > 0 {
            let now = self.pipeline.active();
            self.removed_last =
                (0..now.len()).filter(|&e| now[e] == 0.0 && self.active[e] != 0.0).map(|e| e as u32).collect();
            self.active = now;
            self.boundary_stale = true;
            self.boundary_version += 1;
            boundary_changed = 1;
        }
        // A haptic model that cannot be built does not undo the step: the step's results are kept
        // and the call fails saying so (the device keeps the last model).
        let mut haptic_error = None;
        if let Some(link) = &mut self.haptics {
            match link.renderer.upgrade() {
                Some(renderer) => {
                    let i = link.instrument;
                    let pose = self.pipeline.contact.as_ref().map(|c| c.instruments[i].motion.pose(t_end));
                    if let Some(pose) = pose {
                        match link.builder.build(&mut self.pipeline, pose, t_start, &report) {
                            Ok((model, _, _)) => {
                                let mut r = renderer.lock().unwrap_or_else(|p| p.into_inner());
                                r.set_model(model, t_end);
                            }
                            Err(e) => haptic_error = Some(e),
                        }
                    }
                }
                // The app freed its handle: stop building the model.
                None => self.haptics = None,
            }
        }
        let s = &report.step;
        let out = FissureStepReport {
            step: s.step,
            time_s: s.time_s,
            step_ms,
            cg_iterations: s.cg.iterations as u64,
            rel_residual: s.cg.rel_residual,
            converged: u32::from(s.cg.converged),
            inverted_elements: s.inverted_elements.try_into().unwrap_or(u32::MAX),
            max_displacement_m: s.max_displacement_m,
            contact_nodes: report.contact.contact_nodes as u64,
            captured: report.contact.captured as u64,
            released: report.contact.released as u64,
            removed_elements: report.removed_elements as u64,
            removed_total: report.removed_total as u64,
            boundary_changed,
            reserved: 0,
        };
        self.last = Some(report);
        let haptic_error = haptic_error.map(|e| {
            Failure(
                FissureStatus::FissureErrorStep,
                format!("step {} was taken, but its haptic model could not be built: {e}", out.step),
            )
        });
        Ok((out, haptic_error))
    }

    pub(crate) fn reaction(&self, name: &str) -> FissureWrench {
        self.last
            .as_ref()
            .and_then(|r| r.step.reactions.iter().find(|g| g.name == name))
            .map_or_else(FissureWrench::default, |g| FissureWrench { force_n: g.force_n, torque_n_m: g.torque_n_m })
    }

    pub(crate) fn positions(&mut self) -> Result<&[f64], Failure> {
        if self.positions_stale {
            let x = self.pipeline.positions().or_else(|e| fail(FissureStatus::FissureErrorStep, e.to_string()))?;
            self.positions.copy_from_slice(&x);
            self.positions_stale = false;
        }
        Ok(&self.positions)
    }
}

/// A package (`.fsp`), a scenario source (`.toml`, meshed here if it names a surface) or a
/// built-in scene's name.
fn load(path: &str) -> Result<SceneSpec, Failure> {
    let p = Path::new(path);
    let loaded = match p.extension().and_then(|e| e.to_str()) {
        Some("fsp") => fissure::package::read(p).map_err(|e| e.to_string()),
        Some("toml") => fissure::scenario::load_with_tools(p, fissure_preprocess::scenario::tools())
            .map(|(s, _)| s)
            .map_err(|e| e.to_string()),
        _ => match fissure::scenes::built_in(path, 1.0) {
            Some(s) => s.map_err(|e| format!("{path}: {e}")),
            None => Err(format!(
                "'{path}' is neither a package (.fsp), a scenario source (.toml) nor a built-in scene ({})",
                fissure::scenes::BUILT_IN.join(", ")
            )),
        },
    };
    loaded.or_else(|e| fail(FissureStatus::FissureErrorLoad, e))
}
