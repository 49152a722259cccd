//! The CPU backend: the step in f64 with rayon ([`Simulator`], the reference path), owning its
//! [`State`] behind the [`Backend`] contract.

mod precond;
mod simulator;
mod solve;

pub use simulator::Simulator;

use std::borrow::Cow;

use super::{Backend, BackendError, BackendKind, SolveResult};
use crate::constraints::{ConstraintGroup, check_group_nodes};
use crate::model::Model;
use crate::step::{Clock, State, StepReport, StepSettings};

/// A scene on the CPU: the simulator and the state it advances.
pub struct CpuBackend {
    /// The simulator.
    pub sim: Simulator,
    /// Its state (positions, velocities, the clock).
    pub state: State,
}

impl CpuBackend {
    /// Runs `sim` from rest.
    pub fn new(sim: Simulator) -> Self {
        let state = sim.rest_state();
        Self { sim, state }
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
        Ok(self.sim.step(&mut self.state)?)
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

    fn solve_many(&mut self, rhs: &[Vec<f64>], rel_tol: Option<f64>) -> Result<Vec<SolveResult>, BackendError> {
        Ok(self.sim.solve_many(rhs, rel_tol).into_iter().map(|(x, cg)| SolveResult { x, cg }).collect())
    }

    fn system_matrix(&self) -> Option<(&crate::sparse::BlockCsr, &[bool])> {
        Some((self.sim.matrix(), self.sim.constrained_dofs()))
    }
}
