//! The CPU backend: the step in f64 with rayon ([`Simulator`], the reference path), owning its
//! [`State`] behind the [`Backend`] contract.

mod patch;
pub(crate) mod precond;
mod simulator;
mod solve;

pub use simulator::{FLOOR_PER_TOL, Simulator};

use std::borrow::Cow;

use super::{Backend, BackendError, BackendKind, SolveResult};
use crate::constraints::{ConstraintGroup, check_group_nodes};
use crate::model::Model;
use crate::step::{Clock, State, StepReport, StepSettings};

/// A scene on the CPU: the simulator and the state it advances.
pub struct CpuBackend {
    /// The simulator.
    pub sim: Simulator,
    /// Its state (positions, velocities, the clock). Left as [`Backend::undo_step`] puts it
    /// until the next step: that step reuses the undone one's element phase and assembly,
    /// which are of this state (checked by its clock alone).
    pub state: State,
    /// The state and warm-start history before the last step, when kept.
    undo: Option<(State, Vec<f64>, bool)>,
}

impl CpuBackend {
    /// Runs `sim` from rest.
    pub fn new(sim: Simulator) -> Self {
        let state = sim.rest_state();
        Self { sim, state, undo: None }
    }
}

impl Backend for CpuBackend {
    fn kind(&self) -> BackendKind {
        BackendKind::Cpu
    }

    fn describe(&self) -> String {
        format!("cpu ({} threads)", rayon::current_num_threads())
    }

    fn model(&self) -> &Model {
        &self.sim.model
    }

    fn settings(&self) -> &StepSettings {
        &self.sim.settings
    }

    fn clock(&self) -> Clock {
        self.state.clock
    }

    fn step(&mut self) -> Result<StepReport, BackendError> {
        if let Some((state, history, valid)) = &mut self.undo {
            state.clone_from(&self.state);
            history.clone_from(self.sim.warm_start_history());
            *valid = true;
        }
        // The step runs on a worker of the thread pool, so that its parallel loops (a few
        // dozen per CG iteration with multigrid) are split among the workers from within
        // instead of each being handed to the pool from outside and waited for. Blunt
        // dissection, tol 1e-7, 2 cores: the step's median 0.74-0.98 of the step called from
        // outside (3 paired runs), whole runs 0.966 (0.92-1.09, 7 pairs); results to the bit.
        let (sim, state) = (&mut self.sim, &mut self.state);
        Ok(rayon::scope(|_| sim.step(state))?)
    }

    fn prepare_first_step(&mut self, refreshes: bool) -> Result<Option<f64>, BackendError> {
        if self.state.clock.step > 0 {
            return Ok(None);
        }
        let (sim, state) = (&mut self.sim, &self.state);
        Ok(rayon::scope(|_| sim.prepare_first_step(state, refreshes))?)
    }

    fn keep_undo(&mut self, on: bool) {
        self.undo = on.then(|| (self.state.clone(), Vec::new(), false));
    }

    fn undo_step(&mut self) -> Result<(), BackendError> {
        match &mut self.undo {
            Some((state, history, valid)) if *valid => {
                self.state.clone_from(state);
                self.sim.warm_start_history().clone_from(history);
                *valid = false;
                // The step is solved again from the state it started from: its element phase
                // and assembly hold (release re-solves, 4 ms of the brain retraction's 30).
                self.sim.reuse_assembly();
                Ok(())
            }
            _ => Err(BackendError::Unsupported { backend: "cpu", what: "undo without a kept step" }),
        }
    }

    fn positions(&self) -> Result<Cow<'_, [f64]>, BackendError> {
        Ok(Cow::Borrowed(&self.state.x))
    }

    fn groups(&self) -> &[ConstraintGroup] {
        &self.sim.groups
    }

    fn set_groups(&mut self, groups: Vec<ConstraintGroup>) -> Result<(), BackendError> {
        check_group_nodes(&groups, self.sim.model.num_nodes()).map_err(crate::step::StepError::from)?;
        self.sim.groups = groups;
        Ok(())
    }

    fn set_active(&mut self, active: &[f64]) -> Result<(), BackendError> {
        self.sim.set_active(active);
        Ok(())
    }

    fn constraint_force(&self, node: u32) -> [f64; 3] {
        self.sim.constraint_force(node)
    }

    fn fracture_candidates(&self, active: &[f64]) -> Result<Vec<u32>, BackendError> {
        Ok(crate::fracture::detect(&self.sim.model, self.sim.element_states(), active))
    }

    fn stress_ratios(&self) -> Result<Option<Vec<f64>>, BackendError> {
        Ok(Some(crate::fracture::stress_ratios(&self.sim.model, self.sim.element_states())))
    }

    fn solve_many(
        &mut self,
        rhs: &[Vec<f64>],
        rel_tol: Option<f64>,
        guess: Option<&[Vec<f64>]>,
    ) -> Result<Vec<SolveResult>, BackendError> {
        if self.sim.settings.boundary == crate::step::BoundaryPath::Rearranged {
            // Its preconditioner is built for the rearranged free block, not the full matrix.
            return Err(BackendError::Unsupported {
                backend: "cpu",
                what: "solve_many on the rearranged boundary path",
            });
        }
        // On a worker of the pool, as the step.
        let sim = &mut self.sim;
        let solved = rayon::scope(|_| sim.solve_many(rhs, rel_tol, guess));
        Ok(solved.into_iter().map(|(x, cg)| SolveResult { x, cg }).collect())
    }

    fn system_matrix(&self) -> Option<(&crate::sparse::BlockCsr, &[bool])> {
        Some((self.sim.matrix(), self.sim.constrained_dofs()))
    }
}
