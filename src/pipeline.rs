//! A scene's step: the stages the scene has, composed around the backend's implicit step.
//!
//! `contact` exists only when the scene has instruments and `fracture` only when some region
//! has a fracture threshold: a stage a scene lacks is not there, rather than skipped by a flag
//! in a hot loop. Order per step: contact update (poses at the end of the step, release, capture)
//! -> implicit step -> fracture (criterion at the step's stresses, singularity avoidance on the
//! CPU, mask upload, surface refresh, orphan nodes held). The pipeline holds the backend as a
//! [`Backend`] and never asks which one it is; the time is the backend's clock.

use std::borrow::Cow;
use std::time::Instant;

use serde::Serialize;

use crate::backend::{self, Backend, BackendError, BackendKind, GpuDevice};
use crate::constraints::{ConstraintGroup, Motion};
use crate::contact::{ContactCounts, ContactQuery, ContactStage, NodePositions};
use crate::fracture;
use crate::scene::{SceneError, SceneSpec};
use crate::step::{StepReport, Transfers};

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
    /// Of those, elements of regions that never break (no fracture threshold), which
    /// avoidance removed because both sides of a pinch held such elements.
    pub avoidance_protected: usize,
    /// Elements removed so far.
    pub removed_total: usize,
    /// Nodes with no element left (held where they are, out of the solve).
    pub orphan_nodes: usize,
    /// What crossed between the host and the device in this step, its contact update,
    /// re-solves and fracture read-back included (zero on the CPU, and then not serialised).
    #[serde(skip_serializing_if = "Transfers::is_zero")]
    pub transfers: Transfers,
    /// Wall-clock times of the scene step around the implicit step (whose own phases are in
    /// `step.phases`).
    pub phases: ScenePhases,
}

/// Where a scene step spends its wall-clock time besides the implicit step that counts, ms.
/// `total_ms` is what a caller of [`ScenePipeline::step`] waits for: the implicit step's own
/// `total_ms` plus these parts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ScenePhases {
    /// The contact update before the step: positions gathered, captures, releases and sweeps,
    /// the constraint groups set.
    pub contact_ms: f64,
    /// After the step, the check for held nodes that pull on their instrument and, when it
    /// releases some, the steps undone and solved again (all but the last solve, which is the
    /// implicit step reported).
    pub resolve_ms: f64,
    /// The fracture stage: candidates read back, singularity avoidance, the removal applied,
    /// the surface and orphan nodes updated.
    pub fracture_ms: f64,
    /// The whole scene step.
    pub total_ms: f64,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// The fracture stage's state.
struct FractureStage {
    incidence: fracture::Incidence,
    /// Per element: its region has no fracture threshold (never breaks).
    protected: Vec<bool>,
    active: Vec<f64>,
    removed_total: usize,
    orphans: Vec<u32>,
    /// The face neighbours, for the contact stage's surface after a removal (only with a
    /// contact stage).
    faces: Option<crate::contact::FaceNeighbours>,
}

/// A scene running on a backend with its stages.
pub struct ScenePipeline {
    backend: Box<dyn Backend>,
    /// Scene name.
    pub name: String,
    /// Groups that are not contact (fixed base...).
    pub base_groups: Vec<ConstraintGroup>,
    /// Contact stage, when the scene has instruments.
    pub contact: Option<ContactStage>,
    fracture: Option<FractureStage>,
    /// What setting the first step's preconditioner up at load took, ms (`None`: nothing was).
    prepared_ms: Option<f64>,
}

/// How many times a step is solved again at most because contact nodes would pull an
/// instrument (each time without the nodes that did).
pub const MAX_RELEASE_RESOLVES: usize = 3;

impl ScenePipeline {
    /// Builds the scene on `kind`; returns the fallback message when the GPU was asked for and
    /// could not be used.
    pub fn new(spec: SceneSpec, kind: BackendKind) -> Result<(Self, Option<String>), SceneError> {
        Self::new_on(spec, kind, None)
    }

    /// As [`ScenePipeline::new`], on a GPU context the caller opened. The first step's
    /// preconditioner is set up here ([`ScenePipeline::prepare_first_step`]); where the device
    /// failed at that, the second value says so (the first step sets it up itself).
    pub fn new_on(
        spec: SceneSpec,
        kind: BackendKind,
        ctx: Option<GpuDevice>,
    ) -> Result<(Self, Option<String>), SceneError> {
        let (mut scene, mut note) = Self::new_unprepared_on(spec, kind, ctx)?;
        if let Some(why) = scene.prepare_first_step()? {
            note = Some(note.map_or_else(|| why.clone(), |n| format!("{n}; {why}")));
        }
        Ok((scene, note))
    }

    /// As [`ScenePipeline::new_on`] without the first step's setup: for a caller that builds
    /// the scene on one thread (the editor's UI) and steps it on another, where it calls
    /// [`ScenePipeline::prepare_first_step`] (the setup is 40-80 ms on the blunt dissection).
    pub fn new_unprepared_on(
        mut spec: SceneSpec,
        kind: BackendKind,
        ctx: Option<GpuDevice>,
    ) -> Result<(Self, Option<String>), SceneError> {
        // A scene built in code gets the check compile and the package reader make (an
        // instrument of size 1e300 or a NaN pose must not reach the contact geometry).
        spec.check().map_err(|source| SceneError::Value { name: spec.name.clone(), source })?;
        let has_fracture = spec.has_fracture();
        let known_surface = spec.surface_nodes.take();
        let n = spec.model.num_nodes();
        let ne = spec.model.num_tets();
        // The face neighbours, built once: for the surface here where none came with the scene,
        // and for the fracture stage's surface after each removal.
        let mut faces = (spec.has_contact() && (has_fracture || known_surface.is_none()))
            .then(|| crate::contact::FaceNeighbours::new(&spec.model.mesh.tets));
        let contact = spec.has_contact().then(|| {
            let surface = known_surface.unwrap_or_else(|| {
                let faces = faces.as_ref().expect("built for a contact scene without a surface");
                faces.surface_nodes(n, &spec.model.mesh.tets, &vec![1.0; ne])
            });
            let mut c = ContactStage::new(spec.instruments.clone(), surface, n);
            c.set_node_stiffness(&spec.model, &spec.settings);
            for g in &spec.groups {
                for &node in &g.nodes {
                    c.excluded[node as usize] = true;
                }
            }
            c
        });
        let fracture = has_fracture.then(|| FractureStage {
            incidence: fracture::Incidence::new(n, &spec.model.mesh.tets),
            protected: spec
                .model
                .mesh
                .region
                .iter()
                .map(|&r| spec.model.materials[r as usize].fracture_threshold_pa.is_none())
                .collect(),
            active: vec![1.0; ne],
            removed_total: 0,
            orphans: Vec::new(),
            faces: faces.take(),
        });
        let (mut backend, fallback) = backend::open(spec.model, spec.groups.clone(), spec.settings, kind, ctx)?;
        // Contact nodes that would pull an instrument are released in the step itself, which
        // is then solved again from the state before it.
        backend.keep_undo(contact.is_some());
        let scene = Self { backend, name: spec.name, base_groups: spec.groups, contact, fracture, prepared_ms: None };
        Ok((scene, fallback))
    }

    /// Sets the first step's multigrid hierarchy up now, not in that step
    /// ([`Backend::prepare_first_step`]); a scene with contact or fracture will likely refresh
    /// it, and its worker's copy is made now too. Before the first step only (nothing after).
    /// Returns a note where the device failed at it (a read-back, a buffer it could not make):
    /// that leaves no hierarchy, and the first step sets one up itself, reporting the failure
    /// if it comes again. An error where the constraints cannot be marked (as the first step's
    /// would be).
    pub fn prepare_first_step(&mut self) -> Result<Option<String>, SceneError> {
        let refreshes = self.contact.is_some() || self.fracture.is_some();
        match self.backend.prepare_first_step(refreshes) {
            Ok(t) => {
                self.prepared_ms = self.prepared_ms.or(t);
                Ok(None)
            }
            Err(BackendError::Step(e)) => Err(e.into()),
            Err(e) => {
                Ok(Some(format!("the multigrid setup before the first step failed ({e}): the first step sets it up")))
            }
        }
    }

    /// What setting the first step's preconditioner up at load took, ms: the multigrid
    /// hierarchy ([`ScenePipeline::prepare_first_step`]); `None` where nothing was set up.
    pub fn prepared_ms(&self) -> Option<f64> {
        self.prepared_ms
    }

    /// The backend the scene runs on.
    pub fn backend(&self) -> &dyn Backend {
        self.backend.as_ref()
    }

    /// The backend, for computations on the last step's system ([`Backend::solve_many`]: the
    /// condensed stiffness at an instrument). Groups set here are replaced at the next step.
    pub fn backend_mut(&mut self) -> &mut dyn Backend {
        self.backend.as_mut()
    }

    /// Simulated time, s (the backend's clock).
    pub fn time_s(&self) -> f64 {
        self.backend.clock().time_s
    }

    /// Whether the scene has a fracture stage.
    pub fn has_fracture(&self) -> bool {
        self.fracture.is_some()
    }

    /// Current positions, metres, flat (borrowed on the CPU, downloaded from the GPU).
    pub fn positions(&self) -> Result<Cow<'_, [f64]>, BackendError> {
        self.backend.positions()
    }

    /// The free surface node nearest to instrument `i`'s blade at `pose`, within `range_m`
    /// ([`ContactStage::nearest_surface`]; `None` without a contact stage). On a device only
    /// the positions near the blade come back, and the next step's contact update is left as
    /// it was.
    pub fn nearest_surface(
        &mut self,
        i: usize,
        pose: crate::contact::InstrumentPose,
        range_m: f64,
    ) -> Result<Option<(u32, f64, [f64; 3])>, BackendError> {
        let Some(c) = &self.contact else { return Ok(None) };
        Ok(match self.backend.gather_positions(&c.proxy_query(i, pose, range_m))? {
            Some(g) => c.nearest_surface(i, pose, NodePositions::Gathered(&g), range_m),
            None => c.nearest_surface(i, pose, NodePositions::All(&self.backend.positions()?), range_m),
        })
    }

    /// The element mask (all ones without a fracture stage).
    pub fn active(&self) -> Vec<f64> {
        match &self.fracture {
            Some(f) => f.active.clone(),
            None => vec![1.0; self.backend.model().num_tets()],
        }
    }

    /// `max |s_i| / s_max` per element at the last step's stresses (the paper's Fig. 14
    /// colouring); `None` without a fracture stage, where no stress is computed.
    pub fn stress_ratios(&self) -> Result<Option<Vec<f64>>, BackendError> {
        if self.fracture.is_none() {
            return Ok(None);
        }
        self.backend.stress_ratios()
    }

    /// One step of the scene.
    pub fn step(&mut self) -> Result<SceneReport, BackendError> {
        let t_start = self.backend.clock().time_s;
        let t_end = t_start + self.backend.settings().dt_s;
        let mut report = SceneReport::default();
        let t_scene = Instant::now();
        let traffic = self.backend.transfers();
        let orphans = self.fracture.as_ref().map_or(0, |f| f.orphans.len());
        if self.contact.is_some() || orphans > 0 {
            let orphan_nodes = self.fracture.as_ref().map_or(&[][..], |f| &f.orphans[..]);
            // Where the positions live on a device, only those near the instruments, the held
            // nodes' and the orphans' come back; on the CPU they are borrowed, not copied.
            let query = match &self.contact {
                Some(c) => c.query(t_start, t_end, orphan_nodes),
                None => ContactQuery { always: orphan_nodes.to_vec(), advance: true, ..ContactQuery::default() },
            };
            let gathered = self.backend.gather_positions(&query)?;
            let all = {
                let backend = self.backend.as_ref();
                let all_x;
                let x = match &gathered {
                    Some(g) => NodePositions::Gathered(g),
                    None => {
                        all_x = backend.positions()?;
                        NodePositions::All(&all_x)
                    }
                };
                let mut all = self.base_groups.clone();
                if !orphan_nodes.is_empty() {
                    let mut g = ConstraintGroup::new("detached", orphan_nodes.to_vec(), Motion::Fixed);
                    g.targets_m = orphan_nodes.iter().map(|&n| x.at(n)).collect();
                    all.push(g);
                }
                if let Some(contact) = &mut self.contact {
                    let (groups, counts) = contact.update(t_start, t_end, x, |n| backend.constraint_force(n));
                    report.contact = counts;
                    all.extend(groups);
                }
                all
            };
            self.backend.set_groups(all)?;
        }
        report.phases.contact_ms = ms(t_scene);
        report.step = self.backend.step()?;
        let (t_resolve, first_ms) = (Instant::now(), report.step.phases.total_ms);
        if let Some(contact) = &mut self.contact {
            for _ in 0..MAX_RELEASE_RESOLVES {
                let backend = self.backend.as_ref();
                let released = contact.release_pulling(t_end, |n| backend.constraint_force(n));
                if released.iter().all(|&r| r == 0) {
                    break;
                }
                for (c, r) in report.contact.per_instrument.iter_mut().zip(&released) {
                    c.released += r;
                    c.contact_nodes -= r;
                }
                let total: usize = released.iter().sum();
                report.contact.released += total;
                report.contact.contact_nodes -= total;
                report.contact.resolves += 1;
                let n_contact = contact.instruments.len();
                let mut all: Vec<ConstraintGroup> = self.backend.groups().to_vec();
                let keep = all.len() - n_contact;
                all.truncate(keep);
                all.extend(contact.groups(t_end));
                self.backend.undo_step()?;
                self.backend.set_groups(all)?;
                report.step = self.backend.step()?;
                for (k, c) in report.contact.per_instrument.iter_mut().enumerate() {
                    c.sliding = contact.num_sliding_nodes(k);
                }
            }
        }
        // Solved again: the first solve is discarded and the last one is the step reported.
        let redone = if report.contact.resolves > 0 { first_ms - report.step.phases.total_ms } else { 0.0 };
        report.phases.resolve_ms = ms(t_resolve) + redone;
        let t_fracture = Instant::now();
        if let Some(f) = &mut self.fracture {
            let candidates = self.backend.fracture_candidates(&f.active)?;
            if !candidates.is_empty() {
                let model = self.backend.model();
                // The smaller side of a pinch by volume, sparing regions that never break.
                let rule = fracture::SideRule { volume: &model.elements.volume, protected: &f.protected };
                let removal =
                    fracture::close_singularities_by(&model.mesh.tets, &f.incidence, &f.active, &candidates, &rule);
                fracture::apply(&mut f.active, &removal);
                report.removed_elements = removal.removed.len();
                report.avoidance_removed = removal.extra;
                report.avoidance_protected = removal.protected;
                f.removed_total += removal.removed.len();
                f.orphans = fracture::orphan_nodes(model.num_nodes(), &model.mesh.tets, &f.active);
                if let (Some(contact), Some(faces)) = (&mut self.contact, &f.faces) {
                    contact.surface_nodes = faces.surface_nodes(model.num_nodes(), &model.mesh.tets, &f.active);
                }
                self.backend.set_active(&f.active)?;
            }
            report.removed_total = f.removed_total;
            report.orphan_nodes = f.orphans.len();
        }
        report.phases.fracture_ms = ms(t_fracture);
        report.transfers = self.backend.transfers().since(traffic);
        report.phases.total_ms = ms(t_scene);
        Ok(report)
    }
}
