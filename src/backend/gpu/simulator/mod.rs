//! The simulation of one scene on the GPU: the implicit step as a sequence of compute passes,
//! projected PCG with its scalars kept on the GPU and checked every `gpu_check_every` iterations.

mod many;
mod multigrid;

use std::cell::Cell;
use std::time::Instant;

use super::GpuError;
use super::buffers::{Buffers, SLIDE_LEN, check_limits, f32s, slide_record};
use super::contact::{self, ContactGather, RECORD_WORDS};
use super::context::{self, GpuContext};
use super::kernels::{Pass, Pipelines};
use super::layout::{GpuCgScalars, GpuParams};
use super::multigrid::GpuMultigrid;
use super::passes::{FractureStage, PassSet};
use super::readback::{self, TIMESTAMPS, Timer, Traffic};
use crate::constraints::{ConstraintGroup, DofMarks, check_group_nodes, empty_reactions};
use crate::contact::{ContactQuery, GatheredPositions};
use crate::model::Model;
use crate::solve::{CgStats, PreconditionerKind};
use crate::sparse::{Block, BlockCsr};
use crate::step::{BoundaryPath, Clock, StepReport, StepSettings, Transfers};

/// The simulation of one scene on the GPU. Positions and velocities live on the GPU; the
/// host keeps only what it needs to set boundary conditions and to report.
pub struct GpuSimulator {
    pub(crate) ctx: GpuContext,
    /// Precomputed scene data (the same as the CPU path's).
    pub model: Model,
    /// Boundary-condition groups; a DOF named by several groups follows the last.
    pub groups: Vec<ConstraintGroup>,
    /// Settings (`boundary` must be projected; the rearrangement is CPU-only).
    pub settings: StepSettings,
    pipelines: Pipelines,
    bufs: Buffers,
    passes: PassSet,
    params: GpuParams,
    /// Constrained DOFs of the last step (uploaded), their owners and targets.
    fixed: Vec<u32>,
    owner: Vec<u32>,
    targets: Vec<f32>,
    /// The marking of the prescribed DOFs (host side, allocated once).
    marks: DofMarks,
    /// Per DOF: 1 where prescribed (uploaded when the set changes).
    mask: Vec<u32>,
    /// Per DOF: the force the tissue exerted in the last step (where prescribed).
    force: Vec<f64>,
    pub(crate) fracture: Option<FractureStage>,
    timer: Option<Timer>,
    abs_floor: f64,
    /// The simulation's clock.
    pub(crate) clock: Clock,
    n_partials: u32,
    /// The sliding nodes' records as uploaded.
    slide_records: Vec<f32>,
    /// Copies of the state before the last step, when kept ([`GpuSimulator::keep_undo`]).
    undo: Option<UndoBuffers>,
    /// What has crossed between the host and the device so far.
    traffic: Traffic,
    /// The contact broad phase, from the first query on.
    gather: Option<ContactGather>,
    /// CG iterations of the last step's solve (the first convergence check comes after as
    /// many).
    last_iterations: usize,
    /// Whether the last step's solve converged: only then does the next step extrapolate its
    /// warm start (`2 v_i - v_(i-1)` after a capped solve doubles what it left of the error
    /// along the last change, and the steps feed on it), as on the CPU.
    last_converged: bool,
    /// Iterations of each right-hand side of the last [`Self::solve_many`] (its first checks).
    many_iterations: Vec<usize>,
    /// The fracture candidates' count of the last step's stresses, read with the step's end;
    /// taken by [`GpuSimulator::fracture_candidates`], dropped when the state changes.
    fracture_count: Cell<Option<u32>>,
    /// The multigrid hierarchy (`preconditioner = "amg"`), from the first step on (or from
    /// [`GpuSimulator::prepare_first_step`]).
    multigrid: Option<GpuMultigrid>,
    /// What the hierarchy set up before the first step was made for, until that step.
    multigrid_ahead: Option<AheadToken>,
    /// This step's hierarchy is the one set up ahead for it: its own setup.
    multigrid_own: bool,
}

/// What a hierarchy set up before the first step ([`GpuSimulator::prepare_first_step`]) was
/// made for: the step's constants (coefficients, time step, counts), the DOF mask and the
/// sliding nodes. The first step takes it as its own where all three are its own and neither
/// the element mask nor the state was set since; else it is set up afresh in that step.
#[derive(Debug)]
pub(super) struct AheadToken {
    pub(super) params: GpuParams,
    pub(super) mask: Vec<u32>,
    pub(super) sliding: Vec<u32>,
}

/// Copies each `(from, to)` buffer pair whole, in one submission.
fn copy_buffers(ctx: &GpuContext, traffic: &Traffic, pairs: [(&wgpu::Buffer, &wgpu::Buffer); 3]) {
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    for (from, to) in pairs {
        enc.copy_buffer_to_buffer(from, 0, to, 0, from.size());
    }
    ctx.queue.submit([enc.finish()]);
    traffic.submitted();
}

/// The state before a step: displacement, velocity, warm-start history, clock.
struct UndoBuffers {
    disp: wgpu::Buffer,
    vel: wgpu::Buffer,
    vel_prev: wgpu::Buffer,
    clock: Clock,
    valid: bool,
}

impl GpuSimulator {
    /// Uploads the scene. Fails for settings the GPU path does not support.
    pub fn new(
        ctx: GpuContext,
        model: Model,
        groups: Vec<ConstraintGroup>,
        settings: StepSettings,
    ) -> Result<Self, GpuError> {
        if settings.boundary != BoundaryPath::Projected {
            return Err(GpuError::Unsupported(
                "the rearranged boundary path (it is CPU-only; the GPU uses projection)",
            ));
        }
        if settings.preconditioner == PreconditionerKind::Amg && settings.amg().smoother.is_sequential() {
            return Err(GpuError::Unsupported(
                "the Gauss-Seidel multigrid smoother (sequential; the GPU's cycle has jacobi and chebyshev)",
            ));
        }
        let n = model.num_nodes();
        check_group_nodes(&groups, n)?;
        let dev = &ctx.device;
        let params = GpuParams::for_scene(&model);
        let n_partials = params.n_partials;
        check_limits(&model, n_partials, &dev.limits())?;
        // Errors of creation come back through the scopes as a value, not through wgpu's
        // default handler (which panics); the caller then falls back to the CPU.
        let (bufs, pipelines, passes, fracture) = context::created(dev, || {
            let bufs = Buffers::new(dev, &model, n_partials);
            let pipelines = Pipelines::new(dev);
            let passes = PassSet::new(dev, &pipelines, &bufs);
            let fracture = FractureStage::new(dev, &pipelines, &bufs, &model);
            (bufs, pipelines, passes, fracture)
        })?;
        let timer = Timer::new(&ctx);
        Ok(Self {
            ctx,
            model,
            groups,
            settings,
            pipelines,
            bufs,
            passes,
            params,
            fixed: Vec::new(),
            owner: Vec::new(),
            targets: Vec::new(),
            marks: DofMarks::new(n),
            mask: vec![0; 3 * n],
            force: vec![0.0; 3 * n],
            fracture,
            timer,
            abs_floor: 0.0,
            clock: Clock::default(),
            n_partials,
            slide_records: Vec::new(),
            undo: None,
            traffic: Traffic::default(),
            gather: None,
            last_iterations: 0,
            last_converged: true,
            many_iterations: Vec::new(),
            fracture_count: Cell::new(None),
            multigrid: None,
            multigrid_ahead: None,
            multigrid_own: false,
        })
    }

    /// The adapter this runs on.
    pub fn adapter(&self) -> String {
        self.ctx.describe()
    }

    fn record(&self, cpass: &mut wgpu::ComputePass<'_>, pass: &Pass) {
        self.pipelines.record(cpass, pass, pass.threads.count(&self.params));
    }

    /// Records `passes` as one compute pass, writing timestamps `begin`/`end` when timed.
    fn encode(&self, enc: &mut wgpu::CommandEncoder, passes: &[&Pass], begin: Option<u32>, end: Option<u32>) {
        // A pass timed at neither end writes no timestamps (wgpu refuses writes with neither).
        let timed = begin.is_some() || end.is_some();
        let timestamp_writes = self.timer.as_ref().filter(|_| timed).map(|t| wgpu::ComputePassTimestampWrites {
            query_set: &t.set,
            beginning_of_pass_write_index: begin,
            end_of_pass_write_index: end,
        });
        let mut cp = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes });
        for p in passes {
            self.record(&mut cp, p);
        }
    }

    fn submit(&self, passes: &[&Pass]) {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut cp = enc.begin_compute_pass(&Default::default());
            for p in passes {
                self.record(&mut cp, p);
            }
        }
        self.submit_encoder(enc);
    }

    /// Submits a recorded encoder (counted).
    fn submit_encoder(&self, enc: wgpu::CommandEncoder) {
        self.traffic.submitted();
        self.ctx.queue.submit([enc.finish()]);
    }

    /// Writes `data` into `buffer` at `offset` (counted).
    fn upload(&self, buffer: &wgpu::Buffer, offset: u64, data: &[u8]) {
        self.traffic.uploaded(data.len());
        self.ctx.queue.write_buffer(buffer, offset, data);
    }

    fn wait(&self) -> Result<(), GpuError> {
        readback::wait(&self.ctx.device, &self.traffic)
    }

    fn read(&self, sources: &[(&wgpu::Buffer, u64)]) -> Result<Vec<u8>, GpuError> {
        readback::read(&self.ctx.device, &self.ctx.queue, &self.traffic, &self.bufs.readback, sources)
    }

    /// As [`Self::read`], for (buffer, offset, length) ranges.
    fn read_ranges<'a>(
        &self,
        sources: impl Iterator<Item = (&'a wgpu::Buffer, u64, u64)> + Clone,
    ) -> Result<Vec<u8>, GpuError> {
        readback::read_ranges(&self.ctx.device, &self.ctx.queue, &self.traffic, &self.bufs.readback, sources)
    }

    /// Clears the CG scalars' `done` before a solve (the kernels of an iteration return at once
    /// while it is set, and `precond_apply` starts a solve).
    fn clear_done(&self) {
        self.upload(&self.bufs.scalars, std::mem::offset_of!(GpuCgScalars, done) as u64, &[0u8; 4]);
    }

    /// What has crossed between the host and the device since the simulator was made.
    pub fn transfers(&self) -> Transfers {
        self.traffic.get()
    }

    /// A step's constants for the constraints marked (uploaded), and its CG residual floor:
    /// what the step uploads, and what the setup before the first step runs that step's passes
    /// with and compares it against.
    fn step_params(&self, extrapolate_from: bool) -> (GpuParams, f64) {
        let s = &self.settings;
        let c = s.system_coefficients();
        // The GPU works on displacements, so a scene at rest has b = 0 exactly; the floor only
        // has to stay far below what f32 CG reaches (about 1e-7 of the motion).
        let floor = self.model.residual_floor(c.stiffness, c.mass, s.dt_s, 1e-10);
        let mut params = self.params.with_step(s, self.fixed.len() as u32, extrapolate_from, floor);
        params.n_slides = self.marks.sliding.len() as u32;
        (params, floor)
    }

    /// Uploads the marked DOFs' mask and list when the set changed, their targets and the
    /// sliding nodes' records.
    fn upload_constraints(&mut self) {
        let c = &mut self.marks;
        let up = self.traffic.writer(&self.ctx.queue);
        if c.list != self.fixed {
            for &d in &self.fixed {
                self.mask[d as usize] = 0;
            }
            for &d in &c.list {
                self.mask[d as usize] = 1;
            }
            up(&self.bufs.dof_mask, bytemuck::cast_slice(&self.mask));
            if !c.list.is_empty() {
                up(&self.bufs.fixed_dofs, bytemuck::cast_slice(&c.list));
            }
            self.fixed.clone_from(&c.list);
        }
        self.owner.clear();
        self.owner.extend(self.fixed.iter().map(|&d| c.owner[d as usize]));
        self.targets.clear();
        self.targets.extend(self.fixed.iter().map(|&d| c.target_m[d as usize] as f32));
        if !self.targets.is_empty() {
            up(&self.bufs.targets, bytemuck::cast_slice(&self.targets));
        }
        if c.sliding.is_empty() {
            return;
        }
        self.slide_records.clear();
        let rest = &self.model.mesh.rest;
        for (_, s) in &c.sliding {
            self.slide_records.extend(slide_record(s, rest[s.node as usize]));
        }
        drop(up);
        // Groups set by hand, not by the contact stage (which makes room first), may hold more.
        self.reserve_slides(self.marks.sliding.len());
        self.upload(&self.bufs.slides, 0, bytemuck::cast_slice(&self.slide_records));
    }

    /// Makes room for `count` sliding nodes (a new buffer, bound again; by the contact stage
    /// before a step, or by the step for groups given more by hand).
    pub(crate) fn reserve_slides(&mut self, count: usize) {
        let capacity = self.bufs.slides.size() as usize / (4 * SLIDE_LEN);
        if count <= capacity {
            return;
        }
        // Room for four times as many (at most one per node), so that a growing contact patch
        // does not reallocate on every update.
        let want = (4 * count).min(self.model.num_nodes()).max(count);
        self.bufs.grow_slides(&self.ctx.device, want);
        self.passes.rebind_slides(&self.ctx.device, &self.pipelines, &self.bufs);
    }

    /// Advances one implicit Euler step on the GPU.
    pub fn step(&mut self) -> Result<StepReport, GpuError> {
        let t_start = Instant::now();
        let s = self.settings;
        let dt = s.dt_s;
        let mut report = StepReport { step: self.clock.step + 1, time_s: self.clock.time_s + dt, ..Default::default() };
        self.marks.mark(&self.groups, &self.model.mesh.rest, self.clock.time_s + dt);
        if let Some((a, b)) = self.marks.repeated_slide {
            let (ga, s) = self.marks.sliding[a];
            let name = |g: u32| self.groups[g as usize].name.clone();
            let (first, second) = (name(ga), name(self.marks.sliding[b].0));
            return Err(GpuError::RepeatedSlide { step: report.step, node: s.node, first, second });
        }
        self.save_undo();
        self.upload_constraints();
        let extrapolate_from = self.clock.step > 0 && self.last_converged;
        (self.params, self.abs_floor) = self.step_params(extrapolate_from);
        if let Some(t) = self.multigrid_ahead.take() {
            let sliding = self.marks.sliding.iter().map(|(_, s)| s.node);
            self.multigrid_own =
                t.params == self.params && t.mask == self.mask && t.sliding.iter().copied().eq(sliding);
            if !self.multigrid_own {
                // Not this step's matrix: set up afresh, as without the setup ahead.
                self.multigrid = None;
            }
        }
        if self.multigrid.is_some() {
            // The kind and the preconditioner's passes from one place: this step's sliding nodes.
            self.set_multigrid_sliding()?;
        }
        self.upload(&self.bufs.params, 0, bytemuck::bytes_of(&self.params));
        self.upload(&self.bufs.counters, 0, &[0u8; 16]);
        self.clear_done();

        // With timestamp queries the phases go in one submission and the GPU times them;
        // without, each phase is submitted and waited for, and timed on the host.
        let timed = self.timer.is_some();
        let dev = &self.ctx.device;
        let t = Instant::now();
        let mut enc = dev.create_command_encoder(&Default::default());
        self.encode(&mut enc, &[&self.passes.element], Some(0), Some(1));
        if !timed {
            self.submit_encoder(enc);
            self.wait()?;
            report.phases.element_ms = ms(t);
            enc = dev.create_command_encoder(&Default::default());
        }
        let t = Instant::now();
        let p = &self.passes;
        self.encode(&mut enc, &[&p.matrix, &p.rhs, &p.slide_add], Some(2), Some(3));
        if !timed {
            self.submit_encoder(enc);
            self.wait()?;
            report.phases.assembly_ms = ms(t);
            enc = dev.create_command_encoder(&Default::default());
        }
        let t = Instant::now();
        if s.preconditioner == PreconditionerKind::Amg {
            // The first step's hierarchy from its matrix (the assembly submitted and the matrix
            // read back), or a refreshed one uploaded.
            self.submit_encoder(enc);
            report.precond_rebuild = self.prepare_multigrid()?;
            report.phases.precond_setup_ms = ms(t);
            if self.set_multigrid_sliding()? {
                // The first step's kind, or a landed refresh's corrected nodes (later steps
                // upload them with the step's constants).
                self.upload(&self.bufs.params, 0, bytemuck::bytes_of(&self.params));
            }
            enc = self.ctx.device.create_command_encoder(&Default::default());
        }
        let (dev, p) = (&self.ctx.device, &self.passes);
        let precond = self.precond();
        // The preconditioner's first application in a compute pass of its own, timed (the
        // solve's are as many again as its iterations, the same passes each).
        let (before, after) = p.boundary_parts();
        self.encode(&mut enc, &before, Some(4), None);
        self.encode(&mut enc, &precond, Some(10), Some(11));
        self.encode(&mut enc, &after, None, Some(5));
        let scalars_len = std::mem::size_of::<GpuCgScalars>() as u64;
        let read_scalars = |sim: &Self| -> Result<GpuCgScalars, GpuError> {
            let bytes = sim.read(&[(&sim.bufs.scalars, scalars_len)])?;
            Ok(bytemuck::pod_read_unaligned(&bytes[..scalars_len as usize]))
        };
        let check = s.gpu_check_every.max(1) as usize;
        let legacy = s.gpu_legacy_transfers;
        let mut batches = 0;
        // The first check comes after as many iterations as the last solve took (the warm start
        // keeps them close from step to step), submitted with the boundary phase when the GPU
        // times the phases (without timestamp queries the boundary phase is read on its own, to
        // time it); the rest as the convergence rate so far predicts, never fewer than `check`.
        // The iterations past convergence cost little (every kernel of an iteration returns at
        // once).
        let first = self.last_iterations.min(s.max_iter);
        let mut sc = if timed && !legacy && first > 0 {
            self.encode(&mut enc, &p.cg_batch(&precond, first as u32), Some(6), Some(7));
            self.submit_encoder(enc);
            batches += 1;
            read_scalars(self)?
        } else {
            self.submit_encoder(enc);
            let sc = read_scalars(self)?;
            if !timed {
                report.phases.boundary_ms = ms(t);
            }
            sc
        };

        let t = Instant::now();
        while sc.done == 0 && (sc.iterations as usize) < s.max_iter {
            let k = match (legacy, batches) {
                (true, _) => check,
                (false, 0) => first.max(check),
                // At least `check`, at most what is left of the cap, and at most as many again
                // as have run (a slow start predicts far more than the solve will take).
                (false, _) => remaining_iterations(&sc, &self.params)
                    .min(sc.iterations as usize)
                    .min(s.max_iter - sc.iterations as usize)
                    .max(check),
            };
            let mut enc = dev.create_command_encoder(&Default::default());
            self.encode(&mut enc, &p.cg_batch(&precond, k as u32), (batches == 0).then_some(6), Some(7));
            self.submit_encoder(enc);
            sc = read_scalars(self)?;
            batches += 1;
            if batches > s.max_iter + 1 {
                break;
            }
        }
        self.last_iterations = sc.iterations as usize;
        if let Some(m) = &mut self.multigrid {
            m.record(self.last_iterations);
        }
        report.phases.solve_ms = ms(t);
        let bnorm = (sc.bnorm2 as f64).sqrt();
        let rel = |rr: f32| if bnorm == 0.0 { 0.0 } else { (rr as f64).sqrt() / bnorm };
        report.cg = CgStats {
            iterations: sc.iterations as usize,
            initial_rel_residual: rel(sc.rr0),
            breakdown: sc.breakdown != 0,
            ..CgStats::default()
        };

        let t = Instant::now();
        let mut enc = dev.create_command_encoder(&Default::default());
        self.encode(&mut enc, &p.finish_phase(), Some(8), Some(9));
        // The fracture criterion on this step's stresses, its count read with the step's end
        // (then `fracture_candidates` reads only a list that is not empty).
        let fracture = self.fracture.as_ref().filter(|_| !legacy);
        if let Some(f) = fracture {
            self.upload(&f.candidates, 0, &[0u8; 4]);
            let mut cp = enc.begin_compute_pass(&Default::default());
            self.record(&mut cp, &f.pass);
        }
        if let Some(timer) = &self.timer {
            enc.resolve_query_set(&timer.set, 0..TIMESTAMPS, &timer.resolve, 0);
        }
        self.submit_encoder(enc);
        let nf = self.fixed.len() as u64;
        let ns = self.marks.sliding.len() as u64;
        let mut sources = vec![
            (&self.bufs.scalars, scalars_len),
            (&self.bufs.counters, 16),
            (&self.bufs.react, 4 * (nf + 3 * ns)),
            (&self.bufs.partials, 8 * self.n_partials as u64),
        ];
        if let Some(f) = fracture {
            sources.push((&f.candidates, 4));
        }
        if let Some(timer) = &self.timer {
            sources.push((&timer.resolve, 8 * TIMESTAMPS as u64));
        }
        let bytes = self.read(&sources)?;
        let fracture_at = 16 + 4 * (nf + 3 * ns) as usize + 8 * self.n_partials as usize;
        self.fracture_count.set(fracture.map(|_| {
            let off = scalars_len as usize + fracture_at;
            bytemuck::pod_read_unaligned::<u32>(&bytes[off..off + 4])
        }));
        if let Some(timer) = &self.timer {
            let off = bytes.len() - 8 * TIMESTAMPS as usize;
            let ts: Vec<u64> = bytemuck::pod_collect_to_vec(&bytes[off..off + 8 * TIMESTAMPS as usize]);
            let span = |a: usize| ts[a + 1].saturating_sub(ts[a]) as f64 * timer.period_ns * 1e-6;
            report.phases.element_ms = span(0);
            report.phases.assembly_ms = span(2);
            report.phases.boundary_ms = span(4);
            report.phases.solve_ms = if batches > 0 { span(6) } else { 0.0 };
            report.phases.rest_ms = span(8);
            report.phases.precond_apply_ms = span(10) * self.last_iterations as f64;
            report.gpu_timestamps = true;
        }
        let after: GpuCgScalars = bytemuck::pod_read_unaligned(&bytes[..scalars_len as usize]);
        let bytes = &bytes[scalars_len as usize..];
        // The true residual |P (b - A x)|, recomputed after the loop (the loop's recursive one
        // can drift far below it in f32).
        let true_abs = f64::from(after.bnorm2).sqrt();
        // 0 for b = 0; NaN when b or the residual is not finite (counted below).
        report.cg.rel_residual = if bnorm == 0.0 && true_abs.is_finite() { 0.0 } else { true_abs / bnorm };
        let met = report.cg.rel_residual <= s.rel_tol;
        report.cg.converged = !report.cg.breakdown && (met || true_abs <= self.abs_floor);
        report.cg.floor_limited = report.cg.converged && !met;
        self.last_converged = report.cg.converged;
        let counters: Vec<u32> = bytemuck::pod_collect_to_vec(&bytes[..16]);
        let nr = 4 * (nf + 3 * ns) as usize;
        let all_react: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes[16..16 + nr]);
        let (react, slide_react) = all_react.split_at(nf as usize);
        let partials: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes[16 + nr..16 + nr + 8 * self.n_partials as usize]);
        report.inverted_elements = counters[0] as usize;
        let bad_react = all_react.iter().filter(|f| !f.is_finite()).count();
        report.non_finite = counters[1] as usize + bad_react + usize::from(!report.cg.rel_residual.is_finite());
        report.max_displacement_m = partials.iter().step_by(2).fold(0.0f64, |m, &v| m.max(v as f64)).sqrt();
        report.constrained_dofs = self.fixed.len();
        report.reactions = empty_reactions(&self.groups);
        for ((&d, &o), &f) in self.fixed.iter().zip(&self.owner).zip(react) {
            self.force[d as usize] = f as f64;
            let node = d as usize / 3;
            let x = self.targets_position(node);
            report.reactions[o as usize].add_dof_force(
                d as usize % 3,
                f as f64,
                x,
                self.groups[o as usize].torque_point_m,
            );
        }
        report.sliding_nodes = self.marks.sliding.len();
        for ((o, sl), f) in self.marks.sliding.iter().zip(slide_react.chunks_exact(3)) {
            // Torque arm: the anchor (the node is on the plane within force / stiffness).
            let (node, o) = (sl.node as usize, *o as usize);
            for (k, &fk) in f.iter().enumerate() {
                self.force[3 * node + k] = f64::from(fk);
                report.reactions[o].add_dof_force(k, f64::from(fk), sl.anchor_m, self.groups[o].torque_point_m);
            }
        }
        if report.non_finite == 0 {
            report.phases.precond_setup_ms += self.request_multigrid_refresh()?;
        }
        if self.timer.is_none() {
            report.phases.rest_ms = ms(t);
        }
        report.phases.total_ms = ms(t_start);
        if report.non_finite > 0 {
            return Err(GpuError::NonFinite { step: report.step, count: report.non_finite as u32 });
        }
        self.clock.tick(dt);
        Ok(report)
    }

    /// The last step's system matrix on the block rows of `nodes` (in that order), in f64 from
    /// the device's f32 values, the columns those of the model's pattern: what a condensed
    /// stiffness needs of the matrix (the contact patch's rows), one download of those ranges.
    pub fn system_rows(&self, nodes: &[usize]) -> Result<BlockCsr, GpuError> {
        let pat = &self.model.pattern;
        let ranges: Vec<(usize, usize)> =
            nodes.iter().map(|&i| (pat.row_ptr[i] as usize, pat.row_ptr[i + 1] as usize)).collect();
        let mut rows = pat.rows_of(nodes);
        rows.values.clear();
        // In pieces that fit the read-back buffer (no staging buffer per physics step).
        rows.values.reserve(rows.cols.len());
        let room = self.bufs.readback.size() as usize / 36;
        let mut piece = 0;
        while piece < ranges.len() {
            let (mut end, mut blocks) = (piece, 0);
            while end < ranges.len() && (blocks + ranges[end].1 - ranges[end].0 <= room || end == piece) {
                blocks += ranges[end].1 - ranges[end].0;
                end += 1;
            }
            let values = &self.bufs.values;
            let bytes = self.read_ranges(
                ranges[piece..end].iter().map(|&(lo, hi)| (values, 36 * lo as u64, 36 * (hi - lo) as u64)),
            )?;
            let v: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes[..36 * blocks]);
            rows.values.extend(v.chunks_exact(9).map(|b| -> Block { std::array::from_fn(|k| f64::from(b[k])) }));
            piece = end;
        }
        Ok(rows)
    }

    /// Per DOF, whether the last step prescribed it.
    pub fn constrained_mask(&self) -> Vec<bool> {
        self.mask.iter().map(|&m| m != 0).collect()
    }

    /// Position used as the torque arm of constrained DOF `d` of `node`: where the step put it
    /// (its targets on the constrained axes; the rest position on unconstrained axes of a
    /// partially constrained node, an approximation the CPU path does not make).
    fn targets_position(&self, node: usize) -> [f64; 3] {
        let mut x = self.model.mesh.rest[node];
        for (k, xk) in x.iter_mut().enumerate() {
            if let Ok(pos) = self.fixed.binary_search(&(3 * node as u32 + k as u32)) {
                *xk = self.targets[pos] as f64;
            }
        }
        x
    }

    /// Force the tissue exerted on the support at `node` in the last step, newtons (zero on
    /// axes that were not prescribed).
    pub fn constraint_force(&self, node: u32) -> [f64; 3] {
        let n = node as usize;
        let sliding = self.marks.is_sliding(n);
        [0, 1, 2].map(|k| if sliding || self.mask[3 * n + k] != 0 { self.force[3 * n + k] } else { 0.0 })
    }

    /// The displacement buffer (f32, 3 per node, metres; storage usage), for drawing the
    /// simulated positions without a copy to the CPU.
    pub fn displacement_buffer(&self) -> &wgpu::Buffer {
        &self.bufs.disp
    }

    /// Answers a contact update's query on the device (`contact.wgsl`): the nodes it always
    /// needs and the surface nodes inside its spheres, with their positions now and at the last
    /// query, in one read-back when their count is near the last one's; the displacements are
    /// then kept on the device as the next query's "last". `None` for a query of more
    /// instruments than the broad phase binds, or with `gpu_legacy_transfers` (then read every
    /// position).
    pub fn gather_positions(&mut self, q: &ContactQuery<'_>) -> Result<Option<GatheredPositions>, GpuError> {
        if self.settings.gpu_legacy_transfers {
            return Ok(None);
        }
        let n = self.model.num_nodes();
        let mut g =
            self.gather.take().unwrap_or_else(|| ContactGather::new(&self.ctx.device, &self.pipelines, &self.bufs, n));
        let Some((uploads, threads)) = g.uploads(q) else {
            self.gather = Some(g);
            return Ok(None);
        };
        for (buffer, offset, bytes) in &uploads {
            self.upload(buffer, *offset, bytes);
        }
        drop(uploads);
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        g.record(&mut enc, &self.pipelines, threads);
        if q.advance {
            enc.copy_buffer_to_buffer(&self.bufs.disp, 0, &g.disp_last, 0, 12 * n as u64);
        }
        self.submit_encoder(enc);
        // The count and as many records as the last query had (and a quarter more) in one
        // read-back; the rest, if more came, in pieces that fit the read-back buffer.
        let record = 4 * RECORD_WORDS as u64;
        let room = (self.bufs.readback.size() - 4) / record;
        let want = (g.expect as u64).min(g.capacity as u64).min(room);
        let bytes = self.read(&[(&g.records, 4 + record * want)])?;
        let count = u64::from(bytemuck::pod_read_unaligned::<u32>(&bytes[..4])).min(g.capacity as u64);
        let mut words: Vec<u32> = bytemuck::pod_collect_to_vec(&bytes[4..4 + (record * count.min(want)) as usize]);
        self.read_records(&g.records, record, count, &mut words)?;
        g.expect = (count as usize + count as usize / 4 + 16).min(g.capacity);
        self.gather = Some(g);
        Ok(Some(contact::decode(&words, &self.model.mesh.rest)))
    }

    /// Reads the records of `stride` bytes that follow the leading `u32` count of a counted
    /// list in `buf`, from the first not yet in `words` to the `count`-th, in pieces that fit
    /// the read-back buffer, appended to `words`.
    fn read_records(&self, buf: &wgpu::Buffer, stride: u64, count: u64, words: &mut Vec<u32>) -> Result<(), GpuError> {
        let room = (self.bufs.readback.size() / stride).max(1);
        let mut done = 4 * words.len() as u64 / stride;
        while done < count {
            let len = room.min(count - done);
            let bytes = self.read_ranges(std::iter::once((buf, 4 + stride * done, stride * len)))?;
            words.extend(bytemuck::pod_collect_to_vec::<u8, u32>(&bytes[..(stride * len) as usize]));
            done += len;
        }
        Ok(())
    }

    /// Downloads the current positions (metres, flat).
    pub fn positions(&self) -> Result<Vec<f64>, GpuError> {
        let n = self.model.num_nodes();
        let bytes = self.read(&[(&self.bufs.disp, 12 * n as u64)])?;
        let u: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes[..12 * n]);
        Ok(self.model.rest_flat().iter().zip(&u).map(|(x, u)| x + f64::from(*u)).collect())
    }

    /// Sets external nodal forces (newtons, flat, 3 per node).
    pub fn set_external_force(&mut self, f: &[f64]) {
        self.upload(&self.bufs.fext, 0, bytemuck::cast_slice(&f32s(f.iter().copied())));
    }

    /// Sets the element mask (1 active, 0 removed) and the node masses of the active elements
    /// (removed tissue adds no inertia or weight); only they are uploaded.
    pub fn set_active(&mut self, active: &[f64]) {
        self.fracture_count.set(None);
        self.drop_ahead();
        self.upload(&self.bufs.mask, 0, bytemuck::cast_slice(&f32s(active.iter().copied())));
        let mass = self.model.active_mass(active);
        self.upload(&self.bufs.mass, 0, bytemuck::cast_slice(&f32s(mass)));
    }

    /// Keeps copies of the state before each step (three buffers of the state's size, made
    /// here and not in a step), or drops them.
    pub fn keep_undo(&mut self, on: bool) {
        if !on {
            self.undo = None;
            return;
        }
        if self.undo.is_none() {
            let bytes = 12 * self.model.num_nodes();
            let dev = &self.ctx.device;
            self.undo = Some(UndoBuffers {
                disp: super::buffers::zeros(dev, "undo disp", bytes),
                vel: super::buffers::zeros(dev, "undo vel", bytes),
                vel_prev: super::buffers::zeros(dev, "undo vel_prev", bytes),
                clock: self.clock,
                valid: false,
            });
        }
    }

    /// Copies the state into the undo buffers (before a step).
    fn save_undo(&mut self) {
        let Some(u) = &mut self.undo else { return };
        let b = &self.bufs;
        copy_buffers(&self.ctx, &self.traffic, [(&b.disp, &u.disp), (&b.vel, &u.vel), (&b.vel_prev, &u.vel_prev)]);
        u.clock = self.clock;
        u.valid = true;
    }

    /// Puts the state from before the last step back; false when none is kept.
    pub fn undo_step(&mut self) -> bool {
        self.fracture_count.set(None);
        let Some(u) = &mut self.undo else { return false };
        if !u.valid {
            return false;
        }
        let b = &self.bufs;
        copy_buffers(&self.ctx, &self.traffic, [(&u.disp, &b.disp), (&u.vel, &b.vel), (&u.vel_prev, &b.vel_prev)]);
        self.clock = u.clock;
        u.valid = false;
        true
    }

    /// Sets positions and velocities (flat, metres and m/s), e.g. to start from a CPU state.
    pub fn set_state(&mut self, x: &[f64], v: &[f64], time_s: f64) {
        self.fracture_count.set(None);
        self.drop_ahead();
        let rest = self.model.rest_flat();
        let u: Vec<f32> = x.iter().zip(&rest).map(|(x, r)| (x - r) as f32).collect();
        self.upload(&self.bufs.disp, 0, bytemuck::cast_slice(&u));
        self.upload(&self.bufs.vel, 0, bytemuck::cast_slice(&f32s(v.iter().copied())));
        self.upload(&self.bufs.vel_prev, 0, bytemuck::cast_slice(&f32s(v.iter().copied())));
        self.clock.time_s = time_s;
    }

    /// Runs only the element kernel at the current positions and returns, per element, the
    /// 20 floats it writes (`h_0..h_3`, `V R sigma R^T` as xx yy zz xy xz yz, mask, pad).
    pub fn element_data(&mut self) -> Result<Vec<f32>, GpuError> {
        self.fracture_count.set(None);
        self.params.n_elems = self.model.num_tets() as u32;
        self.upload(&self.bufs.params, 0, bytemuck::bytes_of(&self.params));
        self.submit(&[&self.passes.element]);
        let ne = self.model.num_tets() as u64;
        let bytes = self.read(&[(&self.bufs.elem_out, 80 * ne)])?;
        Ok(bytemuck::pod_collect_to_vec(&bytes[..80 * ne as usize]))
    }

    /// Fracture criterion on the stresses of the last element phase: returns the active
    /// elements with `max |s_i| / s_max > 1` (ascending), or `None` when the scene has no
    /// fracture stage (then nothing is computed).
    pub fn fracture_candidates(&self) -> Result<Option<Vec<u32>>, GpuError> {
        let Some(f) = &self.fracture else { return Ok(None) };
        // The count first (read with the step's end when the step ran the criterion), then
        // only the candidates, in pieces that fit the read-back buffer: no buffer is created
        // inside the step.
        let count = match self.fracture_count.take() {
            Some(count) => u64::from(count),
            None => {
                self.upload(&f.candidates, 0, &[0u8; 4]);
                self.submit(&[&f.pass]);
                bytemuck::pod_read_unaligned::<u32>(&self.read(&[(&f.candidates, 4)])?[..4]) as u64
            }
        };
        let count = count.min(self.model.num_tets() as u64);
        let mut list: Vec<u32> = Vec::with_capacity(count as usize);
        self.read_records(&f.candidates, 4, count, &mut list)?;
        list.sort_unstable();
        Ok(Some(list))
    }

    /// `max |s_i| / s_max` per element as the last step's fracture check wrote them (the stress
    /// colouring of the paper's Fig. 14); `None` without a fracture stage.
    pub fn fracture_ratios(&self) -> Result<Option<Vec<f32>>, GpuError> {
        let Some(f) = &self.fracture else { return Ok(None) };
        let ne = self.model.num_tets() as u64;
        let bytes = self.read(&[(&f.ratio, 4 * ne)])?;
        Ok(Some(bytemuck::pod_collect_to_vec(&bytes[..4 * ne as usize])))
    }

    /// The last step's solve as the GPU held it (f32), with [`Self::matrix_values`] enough to
    /// recompute the residual `|P (b - A x)|` the step reported (a diagnostic: two downloads).
    pub fn last_solve(&self) -> Result<LastSolve, GpuError> {
        let nd = 12 * self.model.num_nodes() as u64;
        let bytes = self.read(&[(&self.bufs.b_red, nd), (&self.bufs.sol, nd)])?;
        let (b, x) = bytes[..2 * nd as usize].split_at(nd as usize);
        Ok(LastSolve {
            rhs: bytemuck::pod_collect_to_vec(b),
            solution: bytemuck::pod_collect_to_vec(x),
            mask: self.mask.clone(),
        })
    }

    /// The system matrix values of the last step (9 per stored block, the model's pattern).
    pub fn matrix_values(&self) -> Result<Vec<f32>, GpuError> {
        let nnz = self.model.pattern.nnz() as u64;
        let bytes = self.read(&[(&self.bufs.values, 36 * nnz)])?;
        Ok(bytemuck::pod_collect_to_vec(&bytes[..36 * nnz as usize]))
    }
}

/// A GPU step's linear solve as the device held it ([`GpuSimulator::last_solve`]).
#[derive(Clone, Debug)]
pub struct LastSolve {
    /// The right-hand side the CG solved for, `P (b - A v_d)` (3 per node).
    pub rhs: Vec<f32>,
    /// Its answer (warm-started from the last step's), the prescribed DOFs not used.
    pub solution: Vec<f32>,
    /// Per DOF, 1 where it is prescribed.
    pub mask: Vec<u32>,
}

/// Iterations still to run, from the convergence rate so far: `|r|^2` fell from `rr0` to `rr`
/// in `iterations` iterations, and has to reach `(tol |b|)^2` (or the absolute floor). 0 when
/// the rate is not known yet (no iteration, or no fall): the caller raises it to its check
/// interval.
fn remaining_iterations(sc: &GpuCgScalars, params: &GpuParams) -> usize {
    let target2 = f64::from(params.rel_tol).powi(2) * f64::from(sc.bnorm2);
    let target2 = target2.max(f64::from(params.abs_tol).powi(2));
    let (rr0, rr) = (f64::from(sc.rr0), f64::from(sc.rr));
    if sc.iterations == 0 || !(rr < rr0 && rr > target2 && target2 > 0.0) {
        return 0;
    }
    let per_iteration = (rr / rr0).ln() / f64::from(sc.iterations);
    ((target2 / rr).ln() / per_iteration).ceil().max(1.0) as usize
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
