//! A scene's step: the stages the scene has, composed around the backend's implicit step.
//!
//! `contact` exists only when the scene has instruments and `fracture` only when some region
//! has a fracture threshold: a stage a scene lacks is not there, rather than skipped by a flag
//! in a hot loop. Order per step: contact update (poses at the end of the step, release, capture)
//! -> implicit step -> fracture (criterion at the step's stresses, singularity avoidance on the
//! CPU, mask upload, surface refresh, orphan nodes held).

use serde::Serialize;

use crate::backend::{BackendError, BackendKind, Runner};
use crate::constraints::{ConstraintGroup, Motion};
use crate::contact::{ContactCounts, ContactStage};
use crate::fracture;
use crate::scenes::SceneSpec;
use crate::step::{Simulator, StepReport};

/// What one scene step did beyond the implicit step.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SceneReport {
    /// The implicit step.
    pub step: StepReport,
    /// Contact (zero without a contact stage).
    pub contact: ContactCounts,
    /// Elements removed this step (criterion plus singularity avoidance).
    pub removed_elements: usize,
    /// Of those, removed by singularity avoidance.
    pub avoidance_removed: usize,
    /// Elements removed so far.
    pub removed_total: usize,
    /// Nodes with no element left (held where they are, out of the solve).
    pub orphan_nodes: usize,
}

/// The fracture stage's state.
struct FractureStage {
    incidence: fracture::Incidence,
    active: Vec<f64>,
    removed_total: usize,
    orphans: Vec<u32>,
}

/// A scene running on a backend with its stages.
pub struct ScenePipeline {
    /// The backend.
    pub runner: Runner,
    /// Scene name.
    pub name: String,
    /// Groups that are not contact (fixed base...).
    pub base_groups: Vec<ConstraintGroup>,
    /// Contact stage, when the scene has instruments.
    pub contact: Option<ContactStage>,
    fracture: Option<FractureStage>,
    time_s: f64,
    dt_s: f64,
}

impl ScenePipeline {
    /// Builds the scene on `kind`; returns the fallback message when the GPU was asked for and
    /// could not be used.
    pub fn new(spec: SceneSpec, kind: BackendKind) -> Result<(Self, Option<String>), crate::scenes::SceneError> {
        Self::new_on(spec, kind, None)
    }

    /// As [`ScenePipeline::new`], on a GPU context the caller opened.
    pub fn new_on(
        spec: SceneSpec,
        kind: BackendKind,
        ctx: Option<crate::backend::GpuDevice>,
    ) -> Result<(Self, Option<String>), crate::scenes::SceneError> {
        let has_fracture = spec.has_fracture();
        let n = spec.model.num_nodes();
        let ne = spec.model.num_tets();
        let contact = (!spec.instruments.is_empty()).then(|| {
            let surface = crate::contact::surface_nodes(n, &spec.model.mesh.tets, &vec![1.0; ne]);
            let mut c = ContactStage::new(spec.instruments.clone(), surface, n);
            for g in &spec.groups {
                for &node in &g.nodes {
                    c.excluded[node as usize] = true;
                }
            }
            c
        });
        let fracture = has_fracture.then(|| FractureStage {
            incidence: fracture::Incidence::new(n, &spec.model.mesh.tets),
            active: vec![1.0; ne],
            removed_total: 0,
            orphans: Vec::new(),
        });
        let dt_s = spec.settings.dt_s;
        let sim = Simulator::new(spec.model, spec.groups.clone(), spec.settings)?;
        let (runner, fallback) = Runner::new_on(sim, kind, ctx);
        Ok((Self { runner, name: spec.name, base_groups: spec.groups, contact, fracture, time_s: 0.0, dt_s }, fallback))
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Whether the scene has a fracture stage.
    pub fn has_fracture(&self) -> bool {
        self.fracture.is_some()
    }

    /// The element mask (all ones without a fracture stage).
    pub fn active(&self) -> Vec<f64> {
        match &self.fracture {
            Some(f) => f.active.clone(),
            None => vec![1.0; self.runner.model().num_tets()],
        }
    }

    /// `max |s_i| / s_max` per element at the last step's stresses (the paper's Fig. 14
    /// colouring); `None` without a fracture stage, where no stress is computed.
    pub fn stress_ratios(&self) -> Result<Option<Vec<f64>>, BackendError> {
        if self.fracture.is_none() {
            return Ok(None);
        }
        match &self.runner {
            Runner::Cpu { sim, .. } => {
                let m = &sim.model;
                Ok(Some(
                    sim.element_states()
                        .iter()
                        .enumerate()
                        .map(|(e, st)| match m.materials[m.mesh.region[e] as usize].fracture_threshold_pa {
                            Some(t) => crate::element::fracture_ratio(&st.s.map(|x| x / m.elements.volume[e]), t),
                            None => 0.0,
                        })
                        .collect(),
                ))
            }
            #[cfg(feature = "gpu")]
            Runner::Gpu(g) => Ok(g.fracture_ratios()?.map(|r| r.into_iter().map(f64::from).collect())),
        }
    }

    /// One step of the scene.
    pub fn step(&mut self) -> Result<SceneReport, BackendError> {
        let t_end = self.time_s + self.dt_s;
        let mut report = SceneReport::default();
        let orphans = self.fracture.as_ref().map_or(0, |f| f.orphans.len());
        if self.contact.is_some() || orphans > 0 {
            // Borrowed on the CPU: no copy of the positions per step.
            let x = self.runner.positions_view()?;
            let mut all = self.base_groups.clone();
            if let Some(f) = self.fracture.as_ref().filter(|f| !f.orphans.is_empty()) {
                let mut g = ConstraintGroup::new("detached", f.orphans.clone(), Motion::Fixed);
                g.targets_m = f
                    .orphans
                    .iter()
                    .map(|&n| [x[3 * n as usize], x[3 * n as usize + 1], x[3 * n as usize + 2]])
                    .collect();
                all.push(g);
            }
            if let Some(contact) = &mut self.contact {
                let runner = &self.runner;
                let (groups, counts) = contact.update(t_end, &x, |n| runner.constraint_force(n));
                report.contact = counts;
                all.extend(groups);
            }
            self.runner.set_groups(all);
        }
        report.step = self.runner.step()?;
        if let Some(f) = &mut self.fracture {
            let candidates = self.runner.fracture_candidates(&f.active)?;
            if !candidates.is_empty() {
                let model = self.runner.model();
                let removal = fracture::close_singularities(&model.mesh.tets, &f.incidence, &f.active, &candidates);
                fracture::apply(&mut f.active, &removal);
                report.removed_elements = removal.removed.len();
                report.avoidance_removed = removal.extra;
                f.removed_total += removal.removed.len();
                f.orphans = fracture::orphan_nodes(model.num_nodes(), &model.mesh.tets, &f.active);
                if let Some(contact) = &mut self.contact {
                    contact.surface_nodes =
                        crate::contact::surface_nodes(model.num_nodes(), &model.mesh.tets, &f.active);
                }
                self.runner.set_active(&f.active)?;
            }
            report.removed_total = f.removed_total;
            report.orphan_nodes = f.orphans.len();
        }
        self.time_s = t_end;
        Ok(report)
    }
}
