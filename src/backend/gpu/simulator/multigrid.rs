//! The GPU step's multigrid: the hierarchy's setup from the first step's matrix, its refreshes
//! on the worker ([`GpuMultigrid`]), this step's sliding nodes, and the preconditioner's passes.

use std::time::Instant;

use super::super::GpuError;
use super::super::context;
use super::super::kernels::Pass;
use super::super::layout::{PRECOND_MULTIGRID, PRECOND_MULTIGRID_SLIDING};
use super::super::multigrid::GpuMultigrid;
use super::{AheadToken, GpuSimulator, ms};
use crate::solve::PreconditionerKind;
use crate::solve::amg::{Amg, AmgSettings};
use crate::sparse::BlockCsr;
use crate::step::PrecondRebuild;

impl GpuSimulator {
    /// The preconditioner's passes: `z = M^-1 res` with the partials of `r . z` and `r . r`.
    pub(super) fn precond(&self) -> Vec<&Pass> {
        match &self.multigrid {
            Some(m) => m.passes(),
            None => vec![&self.passes.precond_apply],
        }
    }

    /// The system matrix of the last step's assembly, in f64 (one download).
    pub(super) fn system_matrix(&self) -> Result<BlockCsr, GpuError> {
        let values = self.matrix_values()?;
        let mut a = self.model.pattern.clone();
        for (v, c) in a.values.iter_mut().zip(values.chunks_exact(9)) {
            *v = std::array::from_fn(|k| f64::from(c[k]));
        }
        Ok(a)
    }

    /// With multigrid, before a step's solve: sets the hierarchy up from this step's matrix
    /// (assembled and submitted: one download, the first step only), or uploads a refreshed
    /// one that the worker has finished ([`GpuMultigrid::land`]).
    pub(super) fn prepare_multigrid(&mut self) -> Result<PrecondRebuild, GpuError> {
        let s = &self.settings;
        if s.preconditioner != PreconditionerKind::Amg {
            return Ok(PrecondRebuild::Kept);
        }
        if let Some(m) = &mut self.multigrid {
            // Set up before the first step for its matrix (the step checked): its own setup.
            if std::mem::take(&mut self.multigrid_own) {
                return Ok(PrecondRebuild::Setup);
            }
            let landed = m.land(s.amg_refresh_lag.max(1), self.traffic.writer(&self.ctx.queue))?;
            return Ok(if landed { PrecondRebuild::Refreshed } else { PrecondRebuild::Kept });
        }
        let a = self.system_matrix()?;
        let mask: Vec<bool> = self.mask.iter().map(|&m| m != 0).collect();
        // The host's copy runs no cycle of its own: no f32 copy of it.
        let settings = AmgSettings { single_precision: false, ..self.settings.amg() };
        let amg = Amg::new(&a, &self.model.mesh.rest, Some(&mask), settings);
        let dev = &self.ctx.device;
        let mut made = context::created(dev, || GpuMultigrid::new(dev, &self.pipelines, &self.bufs, amg))??;
        made.set_springs(self.marks.sliding.iter().map(|(_, s)| s.node));
        self.traffic.uploaded(made.setup_bytes);
        self.multigrid = Some(made);
        Ok(PrecondRebuild::Setup)
    }

    /// Sets the multigrid hierarchy up before the first step, as that step would have (at scene
    /// load): the step's constraints marked and uploaded, its element phase and matrix run on
    /// the device (the element frames kept as they were), the matrix read back and the
    /// hierarchy made and uploaded. The first step then takes it as its own setup (reports it,
    /// at a fraction of a millisecond), where its constants, mask and sliding nodes are those it
    /// was made for and neither the element mask nor the state was set since; else that step
    /// sets one up afresh, as without this. With `refreshes` (a scene that will likely refresh
    /// its hierarchy: contact, fracture) the worker's copy of the host's hierarchy is made now
    /// too. The time, ms; `None` without multigrid, after the
    /// first step or where a node slides in two groups (the step refuses that, by name).
    pub fn prepare_first_step(&mut self, refreshes: bool) -> Result<Option<f64>, GpuError> {
        let s = self.settings;
        if s.preconditioner != PreconditionerKind::Amg || self.multigrid.is_some() || self.clock.step > 0 {
            return Ok(None);
        }
        let t = Instant::now();
        let dt = s.dt_s;
        self.marks.mark(&self.groups, &self.model.mesh.rest, self.clock.time_s + dt);
        if self.marks.repeated_slide.is_some() {
            return Ok(None);
        }
        self.upload_constraints();
        // As the first step makes them (it does not extrapolate).
        let (params, _) = self.step_params(false);
        self.upload(&self.bufs.params, 0, bytemuck::bytes_of(&params));
        self.upload(&self.bufs.counters, 0, &[0u8; 16]);
        let dev = &self.ctx.device;
        let size = self.bufs.frames.size();
        let saved = context::created(dev, || {
            dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("element frames before the first step's setup"),
                size,
                usage: wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        })?;
        let mut enc = dev.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(&self.bufs.frames, 0, &saved, 0, size);
        let p = &self.passes;
        self.encode(&mut enc, &[&p.element, &p.matrix, &p.slide_add], None, None);
        enc.copy_buffer_to_buffer(&saved, 0, &self.bufs.frames, 0, size);
        self.submit_encoder(enc);
        self.prepare_multigrid()?;
        if let Some(m) = &mut self.multigrid {
            if refreshes {
                m.make_spare();
            }
            let sliding = self.marks.sliding.iter().map(|(_, s)| s.node).collect();
            self.multigrid_ahead = Some(AheadToken { params, mask: self.mask.clone(), sliding });
        }
        Ok(Some(ms(t)))
    }

    /// Drops a hierarchy set up before the first step (the element mask or the state changed
    /// since): the first step sets one up afresh.
    pub(super) fn drop_ahead(&mut self) {
        if self.multigrid_ahead.take().is_some() {
            self.multigrid = None;
        }
    }

    /// With multigrid, after a step: asks the worker for a refresh from this step's matrix
    /// when the policy says so (one download). Returns the time it took, ms.
    pub(super) fn request_multigrid_refresh(&mut self) -> Result<f64, GpuError> {
        let t = Instant::now();
        let due = self
            .multigrid
            .as_ref()
            .is_some_and(|m| m.due(self.settings.amg_refresh_every, self.last_iterations, &self.mask));
        if due {
            let a = self.system_matrix()?;
            let mask = self.mask.iter().map(|&m| m != 0).collect();
            if let Some(m) = &mut self.multigrid {
                m.request(a, mask, self.marks.sliding.iter().map(|(_, s)| s.node));
            }
        }
        Ok(ms(t))
    }

    /// The multigrid hierarchy the device's cycle was made from (`None` without multigrid, or
    /// before the first step unless [`Self::prepare_first_step`] set it up).
    pub fn multigrid(&self) -> Option<&Amg> {
        self.multigrid.as_ref().map(GpuMultigrid::hierarchy)
    }

    /// `z = M^-1 r` with the preconditioner the last step left on the device (its block
    /// inverses, or the multigrid cycle, inside the sliding nodes' correction where the step
    /// had some), `r` taken as zero on the constrained DOFs; `z` is
    /// zero there. For tests and diagnostics: one upload, one submission, one download.
    pub fn apply_preconditioner(&mut self, r: &[f64]) -> Result<Vec<f64>, GpuError> {
        let n3 = 3 * self.model.num_nodes();
        if r.len() != n3 {
            return Err(GpuError::Readback(format!("a residual of {} values for {n3} DOFs", r.len())));
        }
        let r: Vec<f32> = r.iter().zip(&self.mask).map(|(&v, &m)| if m != 0 { 0.0 } else { v as f32 }).collect();
        self.upload(&self.bufs.res, 0, bytemuck::cast_slice(&r));
        self.clear_done();
        self.submit(&self.precond());
        let bytes = self.read(&[(&self.bufs.z, 4 * n3 as u64)])?;
        let z: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes[..4 * n3]);
        Ok(z.into_iter().map(f64::from).collect())
    }

    /// Gives the hierarchy this step's sliding nodes (the correction around its cycle, made at
    /// the first step that has some, its buffers' creation checked as the hierarchy's; it also
    /// takes the nodes whose spring the hierarchy's matrix carried that slide no more) and
    /// sets the step's `precond_kind` and `n_corrected`: [`PRECOND_MULTIGRID_SLIDING`] when
    /// some node is corrected, else [`PRECOND_MULTIGRID`]. Whether either changed (nothing
    /// without a hierarchy).
    pub(super) fn set_multigrid_sliding(&mut self) -> Result<bool, GpuError> {
        let nodes = self.marks.sliding.iter().map(|(_, s)| s.node);
        let (dev, k, b) = (&self.ctx.device, &self.pipelines, &self.bufs);
        let upload = self.traffic.writer(&self.ctx.queue);
        let Some(m) = &mut self.multigrid else { return Ok(false) };
        let corrected = if m.needs_correction(nodes.len() > 0) {
            let made = context::created(dev, || m.set_sliding(dev, k, b, nodes, upload));
            if made.is_err() {
                m.drop_correction();
            }
            made?
        } else {
            m.set_sliding(dev, k, b, nodes, upload)
        };
        let kind = if corrected > 0 { PRECOND_MULTIGRID_SLIDING } else { PRECOND_MULTIGRID };
        let changed = (self.params.precond_kind, self.params.n_corrected) != (kind, corrected);
        (self.params.precond_kind, self.params.n_corrected) = (kind, corrected);
        Ok(changed)
    }

    /// The nodes the last step's multigrid correction took, in the order the device holds
    /// them: its sliding nodes, then those whose spring the hierarchy's matrix carried that
    /// slide no more (empty without multigrid or without either).
    pub fn corrected_nodes(&self) -> Vec<u32> {
        self.multigrid.as_ref().map_or_else(Vec::new, |m| m.corrected().to_vec())
    }

    /// The sliding nodes of the last step (the instruments' contact nodes held against their
    /// planes), in the order the device holds them.
    pub fn sliding_nodes(&self) -> Vec<u32> {
        self.marks.sliding.iter().map(|(_, s)| s.node).collect()
    }
}
