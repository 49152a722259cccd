//! The time step: element data, reduction-list assembly, boundary conditions, PCG, update
//! (METHOD 1-6), on the CPU in f64 (the reference path).
//!
//! Implicit Euler with lumped mass `M` and Rayleigh damping `C = alpha M + beta K`, linearised
//! once per step at `x_i` (METHOD 4):
//!
//! `((1 + alpha dt) M + (beta dt + dt^2) K) v_{i+1} = M v_i + dt (f_ext + f_el(x_i))`,
//! `x_{i+1} = x_i + dt v_{i+1}`,
//!
//! with `f_el = f0 - K x` the corotated elastic force, assembled per node from
//! `-V R sigma g_a` (one SpMV cheaper than forming `f0` and `K x` separately). Prescribed DOFs
//! get `v_d = (target(t + dt) - x_d) / dt`; the force the tissue exerts on them is
//! `(b - A v)_d / dt`.

use std::time::Instant;

use nalgebra::Matrix3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::constraints::{ConstraintGroup, GroupReaction};
use crate::element;
use crate::model::Model;
use crate::solve::{BlockDiagonal, CgSettings, CgStats, CgWorkspace, PreconditionerKind, Projected, pcg};
use crate::sparse::{BlockCsr, Rearrangement};

/// How constrained DOFs are taken out of the solve (METHOD 5-6). Both give the same answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum BoundaryPath {
    /// Projected (filtered) PCG on the full matrix, constrained DOFs held fixed.
    Projected,
    /// The paper's COO rearrangement into `A_ff, A_fd, A_df, A_dd` and CG on `A_ff`. Needs every
    /// constrained node to have all three axes prescribed.
    Rearranged,
}

/// Solver and integrator settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepSettings {
    /// Time step, seconds.
    pub dt_s: f64,
    /// Rayleigh mass coefficient alpha, 1/s.
    pub rayleigh_mass: f64,
    /// Rayleigh stiffness coefficient beta, s.
    pub rayleigh_stiffness: f64,
    /// Gravity, m/s^2 (`None`: no body force computed).
    pub gravity_m_per_s2: Option<[f64; 3]>,
    /// CG stopping rule.
    pub cg: CgSettings,
    /// Preconditioner.
    pub preconditioner: PreconditionerKind,
    /// Start CG from the last step's velocity (else from zero).
    pub warm_start: bool,
    /// With `warm_start`, start from the linear extrapolation `2 v_i - v_(i-1)` of the last two
    /// velocities instead (about 40% fewer iterations in the blunt-dissection scene).
    pub extrapolate: bool,
    /// How constrained DOFs are handled.
    pub boundary: BoundaryPath,
    /// Rebuild the rearrangement every step even if the constrained set did not change (what a
    /// contact scene pays each step; used by the benchmark).
    pub rearrange_every_step: bool,
}

impl Default for StepSettings {
    fn default() -> Self {
        Self {
            dt_s: 0.02,
            rayleigh_mass: 0.1,
            rayleigh_stiffness: 0.01,
            gravity_m_per_s2: None,
            cg: CgSettings { rel_tol: 1e-6, max_iter: 500 },
            preconditioner: PreconditionerKind::BlockJacobi,
            warm_start: true,
            extrapolate: true,
            boundary: BoundaryPath::Projected,
            rearrange_every_step: false,
        }
    }
}

/// The dynamic state: positions and velocities (flat, 3 per node), time.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    /// Positions, metres.
    pub x: Vec<f64>,
    /// Velocities, m/s.
    pub v: Vec<f64>,
    /// Time, seconds.
    pub time_s: f64,
    /// Steps taken.
    pub step: u64,
}

/// Wall time of each phase of a step, milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PhaseTimes {
    /// Deformation gradients, rotations, rotated gradients and stresses.
    pub element_ms: f64,
    /// Reduction-list assembly of the system matrix and right-hand side.
    pub assembly_ms: f64,
    /// Boundary conditions: prescribed values, reduced right-hand side, preconditioner, and the
    /// rearrangement on that path.
    pub boundary_ms: f64,
    /// PCG.
    pub solve_ms: f64,
    /// Update, reactions, checks.
    pub rest_ms: f64,
    /// The whole step.
    pub total_ms: f64,
}

/// What one step did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StepReport {
    /// Step number (1 for the first step).
    pub step: u64,
    /// Time at the end of the step, seconds.
    pub time_s: f64,
    /// Phase times.
    pub phases: PhaseTimes,
    /// The linear solve.
    pub cg: CgStats,
    /// Largest node displacement from rest, metres.
    pub max_displacement_m: f64,
    /// Reaction per constraint group.
    pub reactions: Vec<GroupReaction>,
    /// Elements with `det F <= 0` at the start of the step.
    pub inverted_elements: usize,
    /// Non-finite values met (the step is rejected when any is).
    pub non_finite: usize,
    /// Constrained DOFs.
    pub constrained_dofs: usize,
    /// The phase times (not the total) are GPU timestamp-query spans (GPU backend on an adapter
    /// that has them); otherwise they are host wall-clock times.
    pub gpu_timestamps: bool,
}

/// A step that could not be taken. The state is left as it was before the step.
#[derive(Debug, Error)]
pub enum StepError {
    /// The solve produced NaN or infinite values.
    #[error("step {}: {} non-finite values (CG: {} iterations, residual {:e}); state left unchanged", .0.step, .0.non_finite, .0.cg.iterations, .0.cg.rel_residual)]
    NonFinite(Box<StepReport>),
    /// The rearranged path needs whole-node constraints.
    #[error("node {node}: only some axes are prescribed; the rearranged path needs all three (use the projected path)")]
    PartialConstraint {
        /// The node.
        node: usize,
    },
    /// A constraint group names a node that does not exist.
    #[error("constraint group '{group}': node {node} out of range (mesh has {nodes} nodes)")]
    BadGroupNode {
        /// The group.
        group: String,
        /// The node.
        node: u32,
        /// Node count.
        nodes: usize,
    },
}

/// Kinetic and elastic energy, joules.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Energy {
    /// `sum m v^2 / 2`.
    pub kinetic_j: f64,
    /// Corotational elastic energy.
    pub elastic_j: f64,
}

/// What the element phase leaves for assembly, one record per element (read together).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C)]
pub struct ElementState {
    /// Rotated gradients `h_a = R g_a`.
    pub h: [[f64; 3]; 4],
    /// `V R sigma R^T` (xx, yy, zz, xy, xz, yz).
    pub s: [f64; 6],
    /// The element's mask value (1 active, 0 removed).
    pub w: f64,
    /// Padding to 160 bytes.
    pub pad: f64,
}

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
    /// Reduced right-hand side (projected path).
    b_red: Vec<f64>,
    /// Solution vector.
    sol: Vec<f64>,
    /// Diagonal-mass coefficient per node for assembly.
    diag: Vec<f64>,
    /// Per-DOF constraint flag, owner group and prescribed value.
    dof_fixed: Vec<bool>,
    dof_owner: Vec<u32>,
    dof_value: Vec<f64>,
    /// The constrained DOFs, sorted.
    fixed_list: Vec<u32>,
    /// Force the tissue exerted on each constrained DOF in the last step (stale elsewhere).
    dof_force: Vec<f64>,
    /// Per-node constraint flag (rearranged path) and the one the rearrangement was built for.
    node_fixed: Vec<bool>,
    rearranged_for: Vec<bool>,
    rearr: Option<Rearrangement>,
    /// Reduced vectors of the rearranged path.
    bf: Vec<f64>,
    xf: Vec<f64>,
    vd: Vec<f64>,
    yd: Vec<f64>,
    pre: BlockDiagonal,
    cg: CgWorkspace,
    v_prev: Vec<f64>,
}

/// A scene being simulated: the model, its boundary conditions and solver settings, and the
/// buffers the step reuses. `step` takes the state it advances explicitly.
pub struct Simulator {
    /// Precomputed scene data.
    pub model: Model,
    /// Boundary-condition groups; a DOF named by several groups follows the last.
    pub groups: Vec<ConstraintGroup>,
    /// Settings.
    pub settings: StepSettings,
    /// External nodal forces, newtons, flat (empty: none).
    pub external_force_n: Vec<f64>,
    /// Element mask: 1 for an active element, 0 for a removed one (same cost either way).
    pub active: Vec<f64>,
    ws: Workspace,
}

impl Simulator {
    /// A simulator for `model` with the given groups and settings.
    pub fn new(model: Model, groups: Vec<ConstraintGroup>, settings: StepSettings) -> Result<Self, StepError> {
        let n = model.num_nodes();
        for g in &groups {
            if let Some(&node) = g.nodes.iter().find(|&&k| k as usize >= n) {
                return Err(StepError::BadGroupNode { group: g.name.clone(), node, nodes: n });
            }
        }
        let ne = model.num_tets();
        let ws = Workspace {
            frames: vec![[1.0, 0.0, 0.0, 0.0]; ne],
            elems: vec![ElementState::default(); ne],
            a: model.pattern.clone(),
            b: vec![0.0; 3 * n],
            b_red: vec![0.0; 3 * n],
            sol: vec![0.0; 3 * n],
            diag: vec![0.0; n],
            dof_fixed: vec![false; 3 * n],
            dof_owner: vec![0; 3 * n],
            dof_value: vec![0.0; 3 * n],
            dof_force: vec![0.0; 3 * n],
            node_fixed: vec![false; n],
            ..Default::default()
        };
        Ok(Self { active: vec![1.0; ne], model, groups, settings, external_force_n: Vec::new(), ws })
    }

    /// The state at rest at time zero.
    pub fn rest_state(&self) -> State {
        let x = self.model.rest_flat();
        State { v: vec![0.0; x.len()], x, time_s: 0.0, step: 0 }
    }

    /// The assembled system matrix of the last step (or static iteration).
    pub fn matrix(&self) -> &BlockCsr {
        &self.ws.a
    }

    /// Element phase: `F`, `R`, `h_a = R g_a`, `V R sigma R^T`. Returns (inverted, non-finite).
    fn element_pass(&mut self, x: &[f64]) -> (usize, usize) {
        let m = &self.model;
        let el = &m.elements;
        let tets = &m.mesh.tets;
        let ws = &mut self.ws;
        let active = &self.active;
        ws.frames
            .par_iter_mut()
            .zip(ws.elems.par_iter_mut())
            .enumerate()
            .with_min_len(256)
            .map(|(e, (frame, out))| {
                let ElementState { h, s, w, .. } = out;
                *w = active[e];
                let nodes = tets[e];
                let xe = nodes.map(|n| {
                    let k = 3 * n as usize;
                    [x[k], x[k + 1], x[k + 2]]
                });
                let g = &el.grads[e];
                let f = element::deformation_gradient(&xe, g);
                let det = f.determinant();
                let (r, _) = element::rotation_warm(&f, frame);
                for a in 0..4 {
                    let v = r * nalgebra::Vector3::from(g[a]);
                    h[a] = [v.x, v.y, v.z];
                }
                // sigma from eps = sym(R^T F) - I; rotated back and scaled by V:
                // S = V R sigma R^T = 2 vm (sym(F R^T) - I) + vl tr(eps) I.
                let frt = f * r.transpose();
                let tr = frt.trace() - 3.0; // tr(R^T F) = tr(F R^T)
                let (vl, vm) = (el.coef[e].vl, el.coef[e].vm);
                let sym = |i: usize, j: usize| 0.5 * (frt[(i, j)] + frt[(j, i)]);
                *s = [
                    2.0 * vm * (sym(0, 0) - 1.0) + vl * tr,
                    2.0 * vm * (sym(1, 1) - 1.0) + vl * tr,
                    2.0 * vm * (sym(2, 2) - 1.0) + vl * tr,
                    2.0 * vm * sym(0, 1),
                    2.0 * vm * sym(0, 2),
                    2.0 * vm * sym(1, 2),
                ];
                let finite = det.is_finite() && s.iter().all(|v| v.is_finite());
                (usize::from(det <= 0.0), usize::from(!finite))
            })
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
    }

    /// Assembly of `A = c_k K + diag(c_m m) I` through the matrix reduction lists.
    fn assemble_matrix(&mut self, c_k: f64, c_m: f64) {
        let m = &self.model;
        let el = &m.elements;
        let elems = &self.ws.elems;
        for (d, mass) in self.ws.diag.iter_mut().zip(&m.mass) {
            *d = c_m * mass;
        }
        let diag = (c_m != 0.0).then_some(&self.ws.diag[..]);
        m.lists.assemble_blocks(&mut self.ws.a.values, diag, |slot| {
            let e = (slot >> 4) as usize;
            let (a, b) = (((slot >> 2) & 3) as usize, (slot & 3) as usize);
            let (st, k) = (&elems[e], &el.coef[e]);
            let s = c_k * st.w;
            element::stiffness_block(&st.h[a], &st.h[b], s * k.vl, s * k.vm, s * k.gg[element::pair_index(a, b)])
        });
    }

    /// Assembly of `out_i = finish(i, f_el_i)` with `f_el_i = -sum (V R sigma R^T) h_a`.
    fn assemble_force<G: Fn(usize, [f64; 3]) -> [f64; 3] + Sync>(&self, out: &mut [f64], finish: G) {
        let elems = &self.ws.elems;
        self.model.lists.assemble_nodes(
            out,
            |slot| {
                let (e, a) = ((slot >> 2) as usize, (slot & 3) as usize);
                let el = &elems[e];
                let (st, ha, w) = (&el.s, &el.h[a], -el.w);
                [
                    w * (st[0] * ha[0] + st[3] * ha[1] + st[4] * ha[2]),
                    w * (st[3] * ha[0] + st[1] * ha[1] + st[5] * ha[2]),
                    w * (st[4] * ha[0] + st[5] * ha[1] + st[2] * ha[2]),
                ]
            },
            finish,
        );
    }

    /// Force the tissue exerted on the support at `node` in the last step, newtons (zero on
    /// axes that were not prescribed).
    pub fn constraint_force(&self, node: u32) -> [f64; 3] {
        let n = node as usize;
        [0, 1, 2].map(|k| if self.ws.dof_fixed[3 * n + k] { self.ws.dof_force[3 * n + k] } else { 0.0 })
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
        for &d in &ws.fixed_list {
            ws.dof_fixed[d as usize] = false;
            ws.node_fixed[d as usize / 3] = false;
        }
        ws.fixed_list.clear();
        let rest = &self.model.mesh.rest;
        for (gi, g) in self.groups.iter().enumerate() {
            for (j, &n) in g.nodes.iter().enumerate() {
                let target = g.target(j, rest[n as usize], t_s);
                for k in 0..3 {
                    if !g.axes[k] {
                        continue;
                    }
                    let d = 3 * n as usize + k;
                    if !ws.dof_fixed[d] {
                        ws.dof_fixed[d] = true;
                        ws.fixed_list.push(d as u32);
                    }
                    ws.node_fixed[n as usize] = true;
                    ws.dof_owner[d] = gi as u32;
                    let delta = target[k] - x[d];
                    ws.dof_value[d] = dt.map_or(delta, |dt| delta / dt);
                }
            }
        }
        ws.fixed_list.sort_unstable();
        if self.settings.boundary == BoundaryPath::Rearranged {
            for &d in &ws.fixed_list {
                let n = d as usize / 3;
                if !(0..3).all(|k| ws.dof_fixed[3 * n + k]) {
                    return Err(StepError::PartialConstraint { node: n });
                }
            }
        }
        Ok(())
    }

    /// Solves `A sol = b` with the prescribed DOFs at `dof_value`, by the selected path; the
    /// initial guess is in `sol` on entry. Returns CG statistics and the boundary time (ms).
    fn solve_constrained(&mut self, floor: f64) -> (CgStats, f64, f64) {
        let t0 = Instant::now();
        let settings = self.settings;
        let ws = &mut self.ws;
        match settings.boundary {
            BoundaryPath::Projected => {
                // b_red = P (b - A_{:,d} v_d): column d of A is row d transposed.
                ws.b_red.copy_from_slice(&ws.b);
                let a = &ws.a;
                for &d in &ws.fixed_list {
                    let (node, k) = (d as usize / 3, d as usize % 3);
                    let vd = ws.dof_value[d as usize];
                    if vd == 0.0 {
                        continue;
                    }
                    for p in a.row_ptr[node] as usize..a.row_ptr[node + 1] as usize {
                        let i = a.cols[p] as usize;
                        let blk = &a.values[p];
                        for r in 0..3 {
                            ws.b_red[3 * i + r] -= blk[3 * k + r] * vd;
                        }
                    }
                }
                for &d in &ws.fixed_list {
                    ws.b_red[d as usize] = 0.0;
                    ws.sol[d as usize] = 0.0;
                }
                ws.pre.update(settings.preconditioner, diag_iter(a), Some(&ws.dof_fixed));
                let t_bc = t0.elapsed().as_secs_f64() * 1e3;
                let t1 = Instant::now();
                let op = Projected { a, constrained: &ws.dof_fixed };
                let st = pcg(&op, &ws.pre, &ws.b_red, &mut ws.sol, settings.cg, floor, &mut ws.cg);
                for &d in &ws.fixed_list {
                    ws.sol[d as usize] = ws.dof_value[d as usize];
                }
                (st, t_bc, t1.elapsed().as_secs_f64() * 1e3)
            }
            BoundaryPath::Rearranged => {
                if ws.rearr.is_none() || settings.rearrange_every_step || ws.rearranged_for != ws.node_fixed {
                    ws.rearr = Some(Rearrangement::build(&ws.a, &ws.node_fixed));
                    ws.rearranged_for.clone_from(&ws.node_fixed);
                }
                let r = ws.rearr.as_mut().expect("built above");
                r.gather(&ws.a);
                let nf = r.num_free;
                let nd = ws.a.nrows - nf;
                ws.bf.resize(3 * nf, 0.0);
                ws.xf.resize(3 * nf, 0.0);
                ws.vd.resize(3 * nd, 0.0);
                ws.yd.resize(3 * nd, 0.0);
                for (new, &old) in r.old_index.iter().enumerate() {
                    let old = old as usize;
                    for k in 0..3 {
                        if new < nf {
                            ws.bf[3 * new + k] = ws.b[3 * old + k];
                            ws.xf[3 * new + k] = ws.sol[3 * old + k];
                        } else {
                            ws.vd[3 * (new - nf) + k] = ws.dof_value[3 * old + k];
                        }
                    }
                }
                // rhs = b_f - A_fd v_d (A_fd v_d into yd-sized scratch: reuse b_red).
                let tmp = &mut ws.b_red[..3 * nf];
                r.fd.spmv(&ws.vd, tmp);
                for (bi, ti) in ws.bf.iter_mut().zip(tmp.iter()) {
                    *bi -= ti;
                }
                ws.pre.update(settings.preconditioner, diag_iter(&r.ff), None);
                let t_bc = t0.elapsed().as_secs_f64() * 1e3;
                let t1 = Instant::now();
                let st = pcg(&r.ff, &ws.pre, &ws.bf, &mut ws.xf, settings.cg, floor, &mut ws.cg);
                let t_solve = t1.elapsed().as_secs_f64() * 1e3;
                for (new, &old) in r.old_index.iter().enumerate() {
                    let old = old as usize;
                    for k in 0..3 {
                        ws.sol[3 * old + k] = if new < nf { ws.xf[3 * new + k] } else { ws.vd[3 * (new - nf) + k] };
                    }
                }
                // Constraint rows (METHOD 3): y_d = A_df x_f + A_dd x_d, kept for the reactions.
                r.df.spmv(&ws.xf, &mut ws.yd);
                r.dd.spmv_add(&ws.vd, &mut ws.yd);
                (st, t_bc, t_solve)
            }
        }
    }

    /// Force the tissue exerts on each group: `(b - A sol)_d / scale`, and its torque.
    fn reactions(&mut self, x: &[f64], scale: f64) -> Vec<GroupReaction> {
        let ws = &mut self.ws;
        let mut out: Vec<GroupReaction> =
            self.groups.iter().map(|g| GroupReaction { name: g.name.clone(), ..Default::default() }).collect();
        let rearranged = self.settings.boundary == BoundaryPath::Rearranged;
        for &d in &ws.fixed_list {
            let (node, k) = (d as usize / 3, d as usize % 3);
            let av = if rearranged {
                let r = ws.rearr.as_ref().expect("rearranged path has a rearrangement");
                ws.yd[3 * (r.new_index[node] as usize - r.num_free) + k]
            } else {
                ws.a.row_times(node, &ws.sol)[k]
            };
            let f = (ws.b[d as usize] - av) / scale;
            ws.dof_force[d as usize] = f;
            let g = &mut out[ws.dof_owner[d as usize] as usize];
            g.force_n[k] += f;
            let p = self.groups[ws.dof_owner[d as usize] as usize].torque_point_m;
            let arm = [x[3 * node] - p[0], x[3 * node + 1] - p[1], x[3 * node + 2] - p[2]];
            let mut fv = [0.0; 3];
            fv[k] = f;
            let t = crate::mesh::cross(arm, fv);
            for j in 0..3 {
                g.torque_n_m[j] += t[j];
            }
        }
        out
    }

    /// Advances `state` by one implicit Euler step.
    pub fn step(&mut self, state: &mut State) -> Result<StepReport, StepError> {
        let t_start = Instant::now();
        let s = self.settings;
        let dt = s.dt_s;
        let mut report = StepReport { step: state.step + 1, time_s: state.time_s + dt, ..Default::default() };

        let t = Instant::now();
        let (inverted, bad) = self.element_pass(&state.x);
        report.inverted_elements = inverted;
        report.non_finite = bad;
        report.phases.element_ms = ms(t);

        let t = Instant::now();
        self.assemble_matrix(s.rayleigh_stiffness * dt + dt * dt, 1.0 + s.rayleigh_mass * dt);
        let mut b = std::mem::take(&mut self.ws.b);
        let (mass, v, fext) = (&self.model.mass, &state.v, &self.external_force_n);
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

        let t = Instant::now();
        self.mark_constraints(&state.x, state.time_s + dt, Some(dt))?;
        report.constrained_dofs = self.ws.fixed_list.len();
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
        let (c_k, c_m) = (s.rayleigh_stiffness * dt + dt * dt, 1.0 + s.rayleigh_mass * dt);
        let floor = self.model.residual_floor(c_k, c_m, dt, 1e-14);
        let (cg, t_bc, t_solve) = self.solve_constrained(floor);
        report.cg = cg;
        report.phases.boundary_ms = marking + t_bc;
        report.phases.solve_ms = t_solve;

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
        state.time_s += dt;
        state.step += 1;
        report.phases.rest_ms = ms(t);
        report.phases.total_ms = ms(t_start);
        Ok(report)
    }

    /// Static equilibrium `f_el(x) + f_ext = 0` with the groups' targets at `state.time_s`, by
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
            let (fext, mass, g) = (&self.external_force_n, &self.model.mass, self.settings.gravity_m_per_s2);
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
            self.mark_constraints(&state.x, state.time_s, None)?;
            self.ws.sol.fill(0.0);
            let floor = self.model.residual_floor(1.0, 0.0, 1.0, 1e-14);
            let (cg, _, _) = self.solve_constrained(floor);
            report = StepReport {
                step: it as u64 + 1,
                time_s: state.time_s,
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
            report.constrained_dofs = self.ws.fixed_list.len();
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

    /// Kinetic and corotational elastic energy of `state` (rotations computed afresh).
    pub fn energy(&self, state: &State) -> Energy {
        let el = &self.model.elements;
        let elastic = self
            .model
            .mesh
            .tets
            .par_iter()
            .enumerate()
            .map(|(e, nodes)| {
                let xe = nodes.map(|n| {
                    let k = 3 * n as usize;
                    [state.x[k], state.x[k + 1], state.x[k + 2]]
                });
                let f = element::deformation_gradient(&xe, &el.grads[e]);
                let (r, _) = element::rotation(&f, &mut Matrix3::identity());
                let (lambda, mu) = (el.coef[e].vl / el.volume[e], el.coef[e].vm / el.volume[e]);
                self.active[e] * element::corotated_energy(&f, &r, el.volume[e], lambda, mu)
            })
            .sum();
        let kinetic = state
            .v
            .chunks_exact(3)
            .zip(&self.model.mass)
            .map(|(v, m)| 0.5 * m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))
            .sum();
        Energy { kinetic_j: kinetic, elastic_j: elastic }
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

fn diag_iter(a: &BlockCsr) -> impl Iterator<Item = crate::sparse::Block> + '_ {
    (0..a.nrows).map(move |i| a.find(i, i).map_or([0.0; 9], |k| a.values[k]))
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
