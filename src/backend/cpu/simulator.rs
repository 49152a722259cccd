//! The CPU step in f64 (the reference path): element phase, reduction-list assembly, boundary
//! conditions, PCG, update (METHOD 1-6), with `f_el = f0 - K x` assembled per node from
//! `-V R sigma g_a` (one SpMV cheaper than forming `f0` and `K x` separately).

use std::time::Instant;

use rayon::prelude::*;

use super::precond::ElementView;
use super::solve::{ConstrainedSolve, SolveOptions, SolveOutcome, ms};
use crate::constraints::{ConstraintGroup, DofMarks, GroupReaction, check_group_nodes, empty_reactions};
use crate::element::{self, ElementState};
use crate::model::Model;
use crate::solve::CgStats;
use crate::sparse::BlockCsr;
use crate::step::{Energy, State, StepError, StepReport, StepSettings};

/// Per-step buffers, allocated once.
#[derive(Clone, Debug, Default)]
struct Workspace {
    /// Warm-start rotation per element (unit quaternion).
    frames: Vec<element::Quaternion>,
    /// Per-element results of the element phase.
    elems: Vec<ElementState>,
    /// The system matrix (pattern of the model).
    a: BlockCsr,
    /// Right-hand side.
    b: Vec<f64>,
    /// Solution vector.
    sol: Vec<f64>,
    /// Diagonal-mass coefficient per node for assembly.
    diag: Vec<f64>,
    /// The prescribed DOFs, their owners and targets.
    marks: DofMarks,
    /// Prescribed value per DOF (velocity in a step, increment in a static iteration).
    dof_value: Vec<f64>,
    /// Force the tissue exerted on each constrained DOF in the last step (stale elsewhere).
    dof_force: Vec<f64>,
    /// The last marking's list (to clear per-node flags).
    previous: Vec<u32>,
    solve: ConstrainedSolve,
    v_prev: Vec<f64>,
    /// The marking's sliding nodes, in its order (the multigrid's correction around them).
    slide_nodes: Vec<u32>,
    /// `(c_k, c_m)` of the last assembly of `a`.
    coefficients: (f64, f64),
    /// What the last [`Simulator::add_slides`] changed, as it was before: diagonal blocks of
    /// `a` (by position) and entries of `b` (by node), in the order changed.
    slide_undo: Vec<SlideUndo>,
    /// The step whose element phase and assembly `a` and `b` (before the slides) hold, where
    /// nothing has changed them since (`valid`).
    assembled: Assembled,
    /// Set by [`Simulator::reuse_assembly`]: the next step starts from the state the assembled
    /// one did and reuses its element phase and assembly.
    reuse: bool,
}

/// A sliding node's diagonal block (its position in `a`) and right-hand side entries before its
/// spring was added.
#[derive(Clone, Copy, Debug)]
struct SlideUndo {
    node: usize,
    block: Option<(usize, [f64; 9])>,
    b: [f64; 3],
}

/// What a step's element phase and assembly depend on besides the state it starts from (whose
/// clock stands for it) and the element phase's results: compared before they are reused.
/// Overwritten in place each step (the external forces' copy keeps its allocation).
#[derive(Clone, Debug, Default)]
struct Assembled {
    /// Whether `a` and `b` still hold this step's assembly.
    valid: bool,
    clock: crate::step::Clock,
    settings: StepSettings,
    mask_generation: u64,
    external_force_n: Vec<f64>,
    /// The element phase's (inverted, non-finite) counts.
    flags: (usize, usize),
}

/// A scene being simulated on the CPU: the model, its boundary conditions and solver settings,
/// and the buffers the step reuses. `step` takes the state it advances explicitly.
pub struct Simulator {
    /// Precomputed scene data.
    pub model: Model,
    /// Boundary-condition groups; a DOF named by several groups follows the last.
    pub groups: Vec<ConstraintGroup>,
    /// Settings.
    pub settings: StepSettings,
    /// External nodal forces, newtons, flat (empty: none).
    pub external_force_n: Vec<f64>,
    /// Element mask: 1 for an active element, 0 for a removed one (same cost either way). Set
    /// it with [`Simulator::set_active`], which also takes the removed elements' mass away.
    active: Vec<f64>,
    /// Lumped node masses of the active elements; empty while none was removed (then the
    /// model's masses are used and nothing is stored).
    active_mass: Vec<f64>,
    /// Counts [`Simulator::set_active`] calls (what a reused assembly checks the mask by).
    mask_generation: u64,
    ws: Workspace,
}

impl Simulator {
    /// A simulator for `model` with the given groups and settings.
    pub fn new(model: Model, groups: Vec<ConstraintGroup>, settings: StepSettings) -> Result<Self, StepError> {
        let n = model.num_nodes();
        check_group_nodes(&groups, n)?;
        let ne = model.num_tets();
        let ws = Workspace {
            frames: vec![[1.0, 0.0, 0.0, 0.0]; ne],
            elems: vec![ElementState::default(); ne],
            a: model.pattern.clone(),
            b: vec![0.0; 3 * n],
            sol: vec![0.0; 3 * n],
            diag: vec![0.0; n],
            marks: DofMarks::new(n),
            dof_value: vec![0.0; 3 * n],
            dof_force: vec![0.0; 3 * n],
            solve: ConstrainedSolve::new(n),
            ..Default::default()
        };
        Ok(Self {
            active: vec![1.0; ne],
            active_mass: Vec::new(),
            mask_generation: 0,
            model,
            groups,
            settings,
            external_force_n: Vec::new(),
            ws,
        })
    }

    /// Sets the element mask (1 active, 0 removed): removed elements add neither stiffness
    /// nor mass (their quarter of `rho V` leaves each of their nodes).
    pub fn set_active(&mut self, active: &[f64]) {
        self.active.copy_from_slice(active);
        self.mask_generation += 1;
        self.active_mass = if active.iter().all(|&a| a == 1.0) { Vec::new() } else { self.model.active_mass(active) };
    }

    /// The element mask (1 active, 0 removed), as [`Simulator::set_active`] last set it.
    pub fn active(&self) -> &[f64] {
        &self.active
    }

    /// Lumped node masses: of the active elements.
    pub fn mass(&self) -> &[f64] {
        if self.active_mass.is_empty() { &self.model.mass } else { &self.active_mass }
    }

    /// The state at rest at time zero.
    pub fn rest_state(&self) -> State {
        State::at_rest(self.model.rest_flat())
    }

    /// The assembled system matrix of the last step (or static iteration).
    pub fn matrix(&self) -> &BlockCsr {
        &self.ws.a
    }

    /// Per-DOF flags of the last marking (true: prescribed): the constraint mask of the last
    /// step's solve.
    pub fn constrained_dofs(&self) -> &[bool] {
        &self.ws.marks.fixed
    }

    /// Element phase ([`element::element_record`] per element, four at a time by
    /// [`element::element_records`]). Returns (inverted, non-finite).
    fn element_pass(&mut self, x: &[f64]) -> (usize, usize) {
        /// Elements per parallel task (a multiple of the lanes, so that only the last task has
        /// elements left over for the scalar kernel).
        const CHUNK: usize = 256;
        const _: () = assert!(CHUNK.is_multiple_of(element::lanes::LANES));
        self.ws.assembled.valid = false;
        let m = &self.model;
        let el = &m.elements;
        let tets = &m.mesh.tets;
        let ws = &mut self.ws;
        let active = &self.active;
        ws.frames
            .par_chunks_mut(CHUNK)
            .zip(ws.elems.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, (frames, out))| {
                let s = c * CHUNK..c * CHUNK + frames.len();
                let inputs = element::ElementInputs {
                    x,
                    tets: &tets[s.clone()],
                    grads: &el.grads[s.clone()],
                    coef: &el.coef[s.clone()],
                    active: &active[s],
                };
                element::element_records(inputs, frames, out)
            })
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
    }

    /// Assembly of `A = c_k K + diag(c_m m) I` through the matrix reduction lists.
    fn assemble_matrix(&mut self, c_k: f64, c_m: f64) {
        self.ws.assembled.valid = false;
        // No slides on the new matrix yet (a step that fails before adding them leaves none
        // to take off).
        self.ws.slide_undo.clear();
        let m = &self.model;
        let el = &m.elements;
        let elems = &self.ws.elems;
        self.ws.coefficients = (c_k, c_m);
        let masses = if self.active_mass.is_empty() { &m.mass } else { &self.active_mass };
        for (d, mass) in self.ws.diag.iter_mut().zip(masses) {
            *d = c_m * mass;
        }
        let diag = (c_m != 0.0).then_some(&self.ws.diag[..]);
        m.lists.assemble_blocks(&mut self.ws.a.values, diag, |slot| {
            let e = (slot >> 4) as usize;
            let (a, b) = (((slot >> 2) & 3) as usize, (slot & 3) as usize);
            let pair = element::PAIR_OF_SLOT[(slot & 15) as usize] as usize;
            element::rotated_block_rows(&elems[e], &el.coef[e], a, b, pair, c_k)
        });
    }

    /// Assembly of `out_i = finish(i, f_el_i)` with `f_el_i = -sum (V R sigma R^T) h_a`.
    fn assemble_force<G: Fn(usize, [f64; 3]) -> [f64; 3] + Sync>(&self, out: &mut [f64], finish: G) {
        let elems = &self.ws.elems;
        self.model.lists.assemble_nodes(
            out,
            |slot| {
                let (e, a) = ((slot >> 2) as usize, (slot & 3) as usize);
                element::node_force(&elems[e], a)
            },
            finish,
        );
    }

    /// Force the tissue exerted on the support at `node` in the last step, newtons (zero on
    /// axes that were not prescribed; the spring force at a sliding node).
    pub fn constraint_force(&self, node: u32) -> [f64; 3] {
        let n = node as usize;
        let sliding = self.ws.marks.is_sliding(n);
        [0, 1, 2].map(|k| if sliding || self.ws.marks.fixed[3 * n + k] { self.ws.dof_force[3 * n + k] } else { 0.0 })
    }

    /// Adds the sliding nodes' springs to the system: `c_a k n n^T` to the node's diagonal
    /// block and `c_b (k n (n . (anchor - x)) + friction)` to its right-hand side (`c_a = dt^2`,
    /// `c_b = dt` in a step; 1 and 1 in a static iteration).
    fn add_slides(&mut self, x: &[f64], c_a: f64, c_b: f64) {
        let ws = &mut self.ws;
        ws.slide_undo.clear();
        for (_, s) in &ws.marks.sliding {
            let i = s.node as usize;
            let (n, k) = (s.normal, s.stiffness_n_per_m);
            let pos = ws.a.find(i, i);
            ws.slide_undo.push(SlideUndo {
                node: i,
                block: pos.map(|p| (p, ws.a.values[p])),
                b: [ws.b[3 * i], ws.b[3 * i + 1], ws.b[3 * i + 2]],
            });
            if let Some(pos) = pos {
                let block = &mut ws.a.values[pos];
                for r in 0..3 {
                    for c in 0..3 {
                        block[3 * r + c] += c_a * k * n[r] * n[c];
                    }
                }
            }
            let gap: f64 = (0..3).map(|r| n[r] * (s.anchor_m[r] - x[3 * i + r])).sum();
            for r in 0..3 {
                ws.b[3 * i + r] += c_b * (k * gap * n[r] + s.friction_n[r]);
            }
        }
    }

    /// The per-element records of the last element phase (rotated gradients, rotated stress).
    pub fn element_states(&self) -> &[ElementState] {
        &self.ws.elems
    }

    /// The corotated elastic force at positions `x` (flat), newtons.
    pub fn elastic_forces(&mut self, x: &[f64]) -> Vec<f64> {
        self.element_pass(x);
        let mut out = vec![0.0; x.len()];
        self.assemble_force(&mut out, |_, f| f);
        out
    }

    /// Marks the DOFs prescribed at time `t_s` and their values: velocities
    /// `(target - x) / dt` when `dt` is given, else displacement increments `target - x`.
    fn mark_constraints(&mut self, x: &[f64], t_s: f64, dt: Option<f64>) -> Result<(), StepError> {
        let ws = &mut self.ws;
        ws.previous.clone_from(&ws.marks.list);
        ws.marks.mark(&self.groups, &self.model.mesh.rest, t_s);
        ws.solve.mark_nodes(&ws.previous, &ws.marks);
        ws.slide_nodes.clear();
        ws.slide_nodes.extend(ws.marks.sliding.iter().map(|(_, s)| s.node));
        for &d in &ws.marks.list {
            let d = d as usize;
            let delta = ws.marks.target_m[d] - x[d];
            ws.dof_value[d] = dt.map_or(delta, |dt| delta / dt);
        }
        if self.settings.boundary == crate::step::BoundaryPath::Rearranged
            && let Some(node) = ws.marks.partial_node()
        {
            return Err(StepError::PartialConstraint { node });
        }
        Ok(())
    }

    /// Solves the marked system; the initial guess is in `sol`.
    fn solve_constrained(&mut self, floor: f64) -> SolveOutcome {
        let ws = &mut self.ws;
        let elements = (&ws.elems[..], ws.coefficients);
        let opt = solve_options(&self.settings, &self.model, &self.active, floor, &ws.slide_nodes, elements);
        ws.solve.solve(&ws.a, &ws.b, &ws.marks, &ws.dof_value, &mut ws.sol, opt)
    }

    /// Force the tissue exerts on each group: `(b - A sol)_d / scale`, and its torque about the
    /// group's torque point with the node at `x`.
    fn reactions(&mut self, x: &[f64], scale: f64) -> Vec<GroupReaction> {
        let ws = &mut self.ws;
        let mut out = empty_reactions(&self.groups);
        for &d in &ws.marks.list {
            let d = d as usize;
            let node = d / 3;
            let av = ws.solve.constraint_row(&ws.a, &ws.sol, self.settings.boundary, d);
            let f = (ws.b[d] - av) / scale;
            ws.dof_force[d] = f;
            let owner = ws.marks.owner[d] as usize;
            let p = [x[3 * node], x[3 * node + 1], x[3 * node + 2]];
            out[owner].add_dof_force(d % 3, f, p, self.groups[owner].torque_point_m);
        }
        for (owner, s) in &ws.marks.sliding {
            let i = s.node as usize;
            let p = [x[3 * i], x[3 * i + 1], x[3 * i + 2]];
            let f = s.force_on_support(p);
            let owner = *owner as usize;
            for (k, &fk) in f.iter().enumerate() {
                ws.dof_force[3 * i + k] = fk;
                out[owner].add_dof_force(k, fk, p, self.groups[owner].torque_point_m);
            }
        }
        out
    }

    /// The velocity the warm start extrapolates from (the one before the last step's start;
    /// empty after an unconverged solve, when the next step starts from the last velocity
    /// alone); saved and put back with the state when a step is undone.
    pub(crate) fn warm_start_history(&mut self) -> &mut Vec<f64> {
        &mut self.ws.v_prev
    }

    /// Sets up now what the first step from `state` would set up inside itself: the multigrid
    /// hierarchy (projected path), from the matrix that step assembles and the constraints it
    /// marks, so that the first step costs what the others do (its setup took 26-29 ms of the
    /// blunt dissection's first step, against about 5 ms for a step). That step reports the
    /// setup (a fraction of a millisecond of it) and gives the same results to the bit. Where
    /// its matrix, mask or sliding nodes are not those of the setup (the groups, the element
    /// mask, the state or the settings changed before it, or a static solve came first), it
    /// sets the hierarchy up afresh, as without this. With `refreshes` (a scene that will likely
    /// refresh its hierarchy: contact, fracture) the worker's copies are made now too. The
    /// element phase's warm-start rotations are left as they were; the matrix and the marks
    /// ([`Self::matrix`], [`Self::constrained_dofs`]) are then the coming step's. The time, ms;
    /// `None` where there is nothing to set up (block inverses, the rearranged path, a state
    /// past its first step, a hierarchy kept already), and nothing is changed then.
    pub fn prepare_first_step(&mut self, state: &State, refreshes: bool) -> Result<Option<f64>, StepError> {
        let s = self.settings;
        let kind = s.preconditioner.for_cpu(self.model.num_nodes(), self.model.can_fracture());
        if kind != crate::solve::PreconditionerKind::Amg
            || s.boundary != crate::step::BoundaryPath::Projected
            || state.clock.step > 0
            || self.ws.solve.has_hierarchy()
        {
            return Ok(None);
        }
        let t = Instant::now();
        let (dt, c) = (s.dt_s, s.system_coefficients());
        let frames = self.ws.frames.clone();
        self.element_pass(&state.x);
        self.ws.frames = frames;
        self.assemble_matrix(c.stiffness, c.mass);
        self.mark_constraints(&state.x, state.clock.time_s + dt, Some(dt))?;
        self.add_slides(&state.x, dt * dt, dt);
        let floor = self.model.residual_floor(c.stiffness, c.mass, dt, floor_relative(s.rel_tol));
        let ws = &mut self.ws;
        let elements = (&ws.elems[..], ws.coefficients);
        let opt = solve_options(&s, &self.model, &self.active, floor, &ws.slide_nodes, elements);
        Ok(ws.solve.prepare_ahead(&ws.a, &ws.marks, opt, refreshes).map(|_| ms(t)))
    }

    /// Has the next [`Self::step`] reuse this step's element phase and assembly: it must start
    /// from the state this one started from (an undone step's, solved again with other
    /// boundary conditions). Checked against the clock, the settings, the element mask and the
    /// external forces, and taken back by anything that changes the matrix; otherwise the step
    /// assembles as always. The slides this step added are taken off and the new ones added.
    pub(crate) fn reuse_assembly(&mut self) {
        self.ws.reuse = self.ws.assembled.valid;
    }

    /// A step's element phase and assembly of `A` and `b` at `state` (the report's element and
    /// assembly phases, and the counts of inverted and non-finite elements).
    fn element_phase_and_assembly(&mut self, state: &State, report: &mut StepReport) {
        let s = self.settings;
        let (dt, c) = (s.dt_s, s.system_coefficients());
        let t = Instant::now();
        let (inverted, bad) = self.element_pass(&state.x);
        report.inverted_elements = inverted;
        report.non_finite = bad;
        report.phases.element_ms = ms(t);

        let t = Instant::now();
        self.assemble_matrix(c.stiffness, c.mass);
        let mut b = std::mem::take(&mut self.ws.b);
        let (mass, v, fext) = (self.mass(), &state.v, &self.external_force_n);
        let g = s.gravity_m_per_s2;
        self.assemble_force(&mut b, |i, fel| {
            let mut out = [0.0; 3];
            for k in 0..3 {
                let mut f = fel[k];
                if !fext.is_empty() {
                    f += fext[3 * i + k];
                }
                if let Some(g) = g {
                    f += mass[i] * g[k];
                }
                out[k] = mass[i] * v[3 * i + k] + dt * f;
            }
            out
        });
        self.ws.b = b;
        report.phases.assembly_ms = ms(t);
    }

    /// Advances `state` by one implicit Euler step.
    pub fn step(&mut self, state: &mut State) -> Result<StepReport, StepError> {
        let t_start = Instant::now();
        let s = self.settings;
        let dt = s.dt_s;
        let c = s.system_coefficients();
        let mut report =
            StepReport { step: state.clock.step + 1, time_s: state.clock.time_s + dt, ..Default::default() };

        // Solved again after an undo (a release): the element phase and the assembly are those
        // of the undone step, which started from this state; only its slides are taken off.
        let reuse = std::mem::take(&mut self.ws.reuse);
        let a = &self.ws.assembled;
        let same = reuse
            && a.valid
            && a.clock == state.clock
            && a.settings == s
            && a.mask_generation == self.mask_generation
            && a.external_force_n == self.external_force_n;
        if same {
            let t = Instant::now();
            (report.inverted_elements, report.non_finite) = a.flags;
            let ws = &mut self.ws;
            for u in ws.slide_undo.drain(..).rev() {
                if let Some((pos, block)) = u.block {
                    ws.a.values[pos] = block;
                }
                ws.b[3 * u.node..3 * u.node + 3].copy_from_slice(&u.b);
            }
            report.phases.assembly_ms = ms(t);
        } else {
            self.element_phase_and_assembly(state, &mut report);
            let a = &mut self.ws.assembled;
            (a.valid, a.clock, a.settings, a.mask_generation) = (true, state.clock, s, self.mask_generation);
            a.external_force_n.clone_from(&self.external_force_n);
            a.flags = (report.inverted_elements, report.non_finite);
        }

        let t = Instant::now();
        self.mark_constraints(&state.x, state.clock.time_s + dt, Some(dt))?;
        self.add_slides(&state.x, dt * dt, dt);
        report.constrained_dofs = self.ws.marks.list.len();
        report.sliding_nodes = self.ws.marks.sliding.len();
        if s.warm_start {
            self.ws.sol.copy_from_slice(&state.v);
            if s.extrapolate && self.ws.v_prev.len() == state.v.len() {
                for (s, p) in self.ws.sol.iter_mut().zip(&self.ws.v_prev) {
                    *s = 2.0 * *s - p;
                }
            }
            self.ws.v_prev.clone_from(&state.v);
        } else {
            self.ws.sol.fill(0.0);
        }
        let marking = ms(t);
        let floor = self.model.residual_floor(c.stiffness, c.mass, dt, floor_relative(self.settings.rel_tol));
        let out = self.solve_constrained(floor);
        let cg = out.cg;
        if !cg.converged {
            // The next step does not extrapolate from this velocity: `2 v_i - v_(i-1)` would
            // double what the capped solve left of its error, and the steps would feed on it.
            self.ws.v_prev.clear();
        }
        report.cg = cg;
        report.phases.boundary_ms = marking + out.boundary_ms;
        report.phases.solve_ms = out.solve_ms;
        report.phases.precond_setup_ms = out.precond_setup_ms;
        report.phases.precond_apply_ms = out.precond_apply_ms;
        report.precond_rebuild = out.rebuild;

        let t = Instant::now();
        let bad_sol = self.ws.sol.iter().filter(|v| !v.is_finite()).count();
        report.non_finite += bad_sol;
        if report.non_finite > 0 || cg.rel_residual.is_nan() {
            report.non_finite = report.non_finite.max(1);
            report.phases.total_ms = ms(t_start);
            return Err(StepError::NonFinite(Box::new(report)));
        }
        state.v.copy_from_slice(&self.ws.sol);
        let rest = &self.model.mesh.rest;
        let mut max_u: f64 = 0.0;
        for (i, (x, v)) in state.x.chunks_exact_mut(3).zip(state.v.chunks_exact(3)).enumerate() {
            let mut u2 = 0.0;
            for k in 0..3 {
                x[k] += dt * v[k];
                u2 += (x[k] - rest[i][k]) * (x[k] - rest[i][k]);
            }
            max_u = max_u.max(u2);
        }
        report.max_displacement_m = max_u.sqrt();
        // Torque arms: the constrained nodes where the step put them.
        report.reactions = self.reactions(&state.x, dt);
        state.clock.tick(dt);
        report.phases.rest_ms = ms(t);
        report.phases.total_ms = ms(t_start);
        Ok(report)
    }

    /// Solves the last step's system `A x = b` (the matrix of the last [`Self::step`], its
    /// prescribed DOFs held at zero) for each right-hand side of `rhs` (flat, `3 n` each), from
    /// `guess` (one per right-hand side; a zero start without) with the step's preconditioner
    /// and stopping rule. What a condensed stiffness at the instruments needs (several solves
    /// per physics step, each close to the last step's); the answer is `A_ff^-1 b_f` on the
    /// free DOFs and zero on the prescribed ones. `rel_tol` replaces the step's tolerance.
    pub fn solve_many(
        &mut self,
        rhs: &[Vec<f64>],
        rel_tol: Option<f64>,
        guess: Option<&[Vec<f64>]>,
    ) -> Vec<(Vec<f64>, CgStats)> {
        let c = self.settings.system_coefficients();
        let tol = rel_tol.unwrap_or(self.settings.rel_tol);
        let floor = self.model.residual_floor(c.stiffness, c.mass, self.settings.dt_s, floor_relative(tol));
        let ws = &mut self.ws;
        let elements = (&ws.elems[..], ws.coefficients);
        let mut opt = solve_options(&self.settings, &self.model, &self.active, floor, &ws.slide_nodes, elements);
        if let Some(tol) = rel_tol {
            opt.cg.rel_tol = tol;
        }
        rhs.iter()
            .enumerate()
            .map(|(k, b)| {
                let mut x = match guess.and_then(|g| g.get(k)).filter(|g| g.len() == b.len()) {
                    Some(g) => g.clone(),
                    None => vec![0.0; b.len()],
                };
                let st = ws.solve.solve_free(&ws.a, b, &ws.marks, &mut x, opt);
                (x, st)
            })
            .collect()
    }

    /// Static equilibrium `f_el(x) + f_ext = 0` with the groups' targets at the state's time, by
    /// repeated linearisation: `K(x_k) dx = f_ext + f_el(x_k)`, `x_{k+1} = x_k + dx`, until
    /// `|dx| <= tol |x - X|` or `max_iter`. Returns the last linearisation's report; velocities
    /// are left at zero.
    pub fn solve_static(&mut self, state: &mut State, max_iter: usize, tol: f64) -> Result<StepReport, StepError> {
        let mut report = StepReport::default();
        let rest = self.model.rest_flat();
        for it in 0..max_iter {
            let t_start = Instant::now();
            let (inverted, bad) = self.element_pass(&state.x);
            self.assemble_matrix(1.0, 0.0);
            let mut b = std::mem::take(&mut self.ws.b);
            let (fext, mass, g) = (&self.external_force_n, self.mass(), self.settings.gravity_m_per_s2);
            self.assemble_force(&mut b, |i, fel| {
                let mut out = fel;
                for k in 0..3 {
                    if !fext.is_empty() {
                        out[k] += fext[3 * i + k];
                    }
                    if let Some(g) = g {
                        out[k] += mass[i] * g[k];
                    }
                }
                out
            });
            self.ws.b = b;
            self.mark_constraints(&state.x, state.clock.time_s, None)?;
            self.add_slides(&state.x, 1.0, 1.0);
            self.ws.sol.fill(0.0);
            let floor = self.model.residual_floor(1.0, 0.0, 1.0, 1e-14);
            let cg = self.solve_constrained(floor).cg;
            report = StepReport {
                step: it as u64 + 1,
                time_s: state.clock.time_s,
                cg,
                inverted_elements: inverted,
                non_finite: bad,
                ..Default::default()
            };
            report.non_finite += self.ws.sol.iter().filter(|v| !v.is_finite()).count();
            if report.non_finite > 0 {
                return Err(StepError::NonFinite(Box::new(report)));
            }
            report.reactions = self.reactions(&state.x, 1.0);
            report.constrained_dofs = self.ws.marks.list.len();
            let mut dx2 = 0.0;
            let mut u2 = 0.0;
            for ((x, dx), x0) in state.x.iter_mut().zip(&self.ws.sol).zip(&rest) {
                *x += dx;
                dx2 += dx * dx;
                u2 += (*x - x0) * (*x - x0);
            }
            report.max_displacement_m = u2.sqrt();
            report.phases.total_ms = ms(t_start);
            if dx2.sqrt() <= tol * u2.sqrt().max(f64::MIN_POSITIVE) {
                break;
            }
        }
        state.v.fill(0.0);
        Ok(report)
    }

    /// Kinetic and corotational elastic energy of `state` ([`Model::energy`] with this
    /// simulator's element mask and masses).
    pub fn energy(&self, state: &State) -> Energy {
        self.model.energy(&state.x, &state.v, &self.active, self.mass())
    }

    /// Bytes each phase must move at least (for bandwidth-bound multiples): element, assembly,
    /// and one CG iteration.
    pub fn traffic_bytes(&self) -> (usize, usize, usize) {
        let ne = self.model.num_tets();
        let n = self.model.num_nodes();
        // Element: tets (16), gradients (96), vl/vm (16), mask (8), quaternion in+out (64),
        // element state out (160), positions (24 per node).
        let element = ne * (16 + 96 + 16 + 8 + 64 + 160) + 24 * n;
        // Assembly: lists, element state read twice (matrix and force), coefficients (96),
        // matrix writes, right-hand side (v, f_ext, mass in; b out).
        let assembly = self.model.lists.matrix_list_bytes()
            + self.model.lists.node_list_bytes()
            + ne * (2 * 160 + 96)
            + self.ws.a.nnz() * 72
            + n * 3 * 8 * 4;
        // CG iteration: one SpMV (values, columns, x, y) and about 10 vector passes.
        let cg = self.ws.a.bytes() + 3 * n * 8 * 12;
        (element, assembly, cg)
    }
}

/// The CPU's CG residual floor, as [`Model::residual_floor`]'s `relative`, for a solve to
/// `rel_tol`: the residual of an error of [`FLOOR_PER_TOL`] `rel_tol` of the scene's size in
/// every DOF, and never under f64 rounding (1e-14).
fn floor_relative(rel_tol: f64) -> f64 {
    (FLOOR_PER_TOL * rel_tol).max(1e-14)
}

/// The CG residual floor of a solve to `tol` is the residual of an error of this times `tol`
/// of the scene's size in every DOF, and never under f64 rounding (1e-14).
///
/// While the blades hold still the right-hand side shrinks as the tissue settles, `tol |b|`
/// with it, and the solve ran to f64 rounding (a floor of 1e-14) for nothing: on the shipped
/// hemisphere press (250 steps, block Jacobi at tol 1e-6, against a tol-1e-12 run) 87 steps
/// stopped at that floor, with 128 iterations median and 51.8 ms per step; with this floor
/// (1e-10 of the size there) 35 iterations mean and 22.1 ms, the instrument force 8.5e-4 of
/// its peak off the reference against 8.4e-4 before. 1e-2 (17 iterations) was 3.6e-3 off.
/// Blunt dissection and brain retraction: the force error 6.3e-4 and 2.7e-4 of the peak,
/// against 6.2e-4 and 2.2e-4 with the old floor; retraction 12.6 iterations mean against 23.7.
pub const FLOOR_PER_TOL: f64 = 1e-4;

/// What the constrained solve needs of the settings and the scene.
/// `elements` are this step's element records and the coefficients `(c_k, c_m)` the matrix was
/// assembled with.
fn solve_options<'a>(
    s: &StepSettings,
    model: &'a Model,
    active: &'a [f64],
    floor: f64,
    stiffened: &'a [u32],
    (states, (c_k, c_m)): (&'a [ElementState], (f64, f64)),
) -> SolveOptions<'a> {
    let preconditioner = s.preconditioner.for_cpu(model.num_nodes(), model.can_fracture());
    let multigrid = preconditioner == crate::solve::PreconditionerKind::Amg;
    let elements = (multigrid && model.can_fracture() && states.len() == model.num_tets()).then_some(ElementView {
        model,
        states,
        active,
        c_k,
        c_m,
    });
    SolveOptions {
        boundary: s.boundary,
        preconditioner,
        amg: s.amg(),
        amg_refresh_every: s.amg_refresh_every,
        amg_refresh_lag: s.amg_refresh_lag,
        amg_refresh_runner: s.amg_refresh_runner,
        removed_elements: if multigrid { active.iter().filter(|&&a| a == 0.0).count() } else { 0 },
        rest: &model.mesh.rest,
        cg: s.cg(),
        rearrange_every_step: s.rearrange_every_step,
        floor,
        stiffened,
        elements,
    }
}
