//! The condensed stiffness of an instrument: how the reaction force of the last implicit step
//! changes when the instrument's translation changes, with the rest of the tissue solved for
//! (the Schur complement of the step's system onto the instrument's rigid DOFs).
//!
//! The step solves `A v = b` for the velocities, `A = c_m M + c_k K` (+ the sliding nodes'
//! springs `dt^2 k n n^T`), `b = M v0 + dt f(x0)` (+ `dt k n (n . (a - x0))` per sliding node).
//! Neither `A` nor the held nodes' rows of `b` depend on where the instrument is: only the
//! prescribed velocities `v_d = (target_d - x_d) / dt` (sticking contact nodes) and the
//! sliding nodes' anchors `a` do. For a translation `dp` of the instrument (metres):
//!
//! - a held DOF `d` of the instrument moves with it, `dv_d = T dp / dt`, `T` the 3-column
//!   rigid map (identity per node);
//! - a sliding node's anchor moves by `dp`, so its right-hand side changes by `dt k n n^T dp`;
//! - the free DOFs answer `dv_f = A_ff^-1 (g - A_fd dv_d)`, `g` the sliding nodes' change;
//! - the held DOF's reaction (force of the tissue on the instrument, N) is
//!   `f_d = (b_d - (A v)_d) / dt`, so `df_d = -(A dv)_d / dt`; a sliding node's is
//!   `k n (n . (x0 + dt v - a))`, so `df = k n n^T (dt dv - dp)`.
//!
//! Summed over the instrument's nodes, `dF = S dp` with `S` a 3x3 matrix in N/m. With only
//! held nodes this is `S = -T^T (A_dd - A_df A_ff^-1 A_fd) T / dt^2`: minus the Schur
//! complement, over `dt^2` because `A` carries `dt^2 K` and `v` is a displacement over `dt`.
//! `S` is symmetric and negative semidefinite (the tissue pushes back); it includes the inertia
//! of the tissue over one step (`c_m M / dt^2`), as the next step's reaction does. It costs three
//! solves with the step's matrix and preconditioner ([`Backend::solve_many`]).

use crate::backend::{Backend, BackendError};
use crate::solve::CgStats;

/// An instrument's condensed stiffness at the last step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Condensed {
    /// `dF / dp`: change of the reaction force on the instrument (N) per metre of its
    /// translation, row `k` the force's axis, column `j` the motion's. Negative semidefinite.
    pub stiffness_n_per_m: [[f64; 3]; 3],
    /// The three solves.
    pub solves: [CgStats; 3],
    /// The three rotation solves, when the rotation was condensed too (empty otherwise).
    pub rotation_solves: Vec<CgStats>,
    /// Their solutions (flat, `3 n` each; empty without contact), the next step's starting
    /// guesses.
    pub solutions: Vec<Vec<f64>>,
}

/// An instrument's condensed stiffness for its full rigid motion (a 6-DOF device): how the
/// reaction force and its torque change with the instrument's translation and rotation.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CondensedWrench {
    /// `d(F, tau) / d(p, theta)`: rows the force (N) then the torque about the instrument's
    /// origin (N m); columns the translation (per metre) then the rotation about the origin
    /// (per radian, world axes). With the load terms of a rotation (the torque arm and a
    /// sliding node's normal turn with the blade), so not symmetric.
    pub stiffness: [[f64; 6]; 6],
    /// The six solves.
    pub solves: Vec<CgStats>,
    /// Their solutions (flat, `3 n` each; empty without contact), the next step's starting
    /// guesses.
    pub solutions: Vec<Vec<f64>>,
}

/// The condensed stiffness of constraint group `group` (an instrument's: held nodes and
/// sliding nodes) at the last step of `backend`, its solves to `rel_tol` (`None`: the
/// step's) from `guess` (the last step's [`Condensed::solutions`]; `None`: from zero). Zero
/// without contact nodes (no solve); [`BackendError::Unsupported`] where the backend cannot
/// give the matrix rows ([`Backend::system_rows`]). On the GPU the rows and the solves are
/// f32 (the step's own precision).
pub fn condensed_stiffness(
    backend: &mut dyn Backend,
    group: usize,
    rel_tol: Option<f64>,
    guess: Option<&[Vec<f64>]>,
) -> Result<Condensed, BackendError> {
    Ok(condense(backend, group, false, rel_tol, guess)?.into())
}

impl From<CondensedWrench> for Condensed {
    /// The translational part: `dF / dp`, the three translation solves (the rotation solves,
    /// if any, in `rotation_solves`) and every solution.
    fn from(w: CondensedWrench) -> Self {
        let mut out = Condensed { solutions: w.solutions, ..Condensed::default() };
        for (k, row) in out.stiffness_n_per_m.iter_mut().enumerate() {
            row.copy_from_slice(&w.stiffness[k][..3]);
        }
        let mut solves = w.solves.into_iter();
        for (s, c) in out.solves.iter_mut().zip(solves.by_ref()) {
            *s = c;
        }
        out.rotation_solves = solves.collect();
        out
    }
}

/// [`condensed_stiffness`] for the translation and the rotation of the instrument: six
/// solves, and the torque as well as the force. A rotation `theta` about the instrument's
/// origin `c` (the group's torque point) moves a contact node at `x` by `theta x (x - c)`, a
/// sliding node's anchor likewise, and turns its normal by `theta x n`; the torque
/// `tau = sum (x_i - c) x f_i` changes with the forces and with the arms.
pub fn condensed_wrench(
    backend: &mut dyn Backend,
    group: usize,
    rel_tol: Option<f64>,
    guess: Option<&[Vec<f64>]>,
) -> Result<CondensedWrench, BackendError> {
    condense(backend, group, true, rel_tol, guess)
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The condensation for the translations (3 columns, force rows only) or for the full rigid
/// motion (6 columns, force and torque rows).
fn condense(
    backend: &mut dyn Backend,
    group: usize,
    rotation: bool,
    rel_tol: Option<f64>,
    guess: Option<&[Vec<f64>]>,
) -> Result<CondensedWrench, BackendError> {
    let dt = backend.settings().dt_s;
    let Some(g) = backend.groups().get(group).cloned() else {
        return Ok(CondensedWrench::default());
    };
    if g.nodes.is_empty() && g.sliding.is_empty() {
        return Ok(CondensedWrench::default());
    }
    // The matrix rows of the group's nodes (the contact patch): all the Schur complement needs
    // of the matrix besides the solves.
    let mut patch: Vec<usize> = g.nodes.iter().chain(g.sliding.iter().map(|s| &s.node)).map(|&n| n as usize).collect();
    patch.sort_unstable();
    patch.dedup();
    let Some((a, mask)) = backend.system_rows(&patch)? else {
        return Err(BackendError::Unsupported { backend: "this", what: "condensed stiffness (no system matrix rows)" });
    };
    let row = |i: usize| patch.binary_search(&i).expect("a contact node is one of the group's");
    let n3 = mask.len();
    // The instrument's held DOFs: those its group prescribes, the step held, and no later group
    // names (a DOF named by several groups follows the last).
    let later: std::collections::HashSet<usize> = backend.groups()[group + 1..]
        .iter()
        .flat_map(|l| l.nodes.iter().flat_map(move |&n| (0..3).filter(|&k| l.axes[k]).map(move |k| 3 * n as usize + k)))
        .collect();
    let mut held: Vec<usize> = g
        .nodes
        .iter()
        .flat_map(|&n| (0..3).filter(|&k| g.axes[k]).map(move |k| 3 * n as usize + k))
        .filter(|&d| mask[d] && !later.contains(&d))
        .collect();
    held.sort_unstable();
    held.dedup();
    let mut nodes: Vec<usize> = held.iter().map(|d| d / 3).collect();
    nodes.dedup();
    // For a rotation: where the contact nodes are after the step (the arms), and the forces
    // they put on the instrument (the torque's change with its arms).
    let c = g.torque_point_m;
    let (x, force) = if rotation {
        let x = backend.positions()?.into_owned();
        let f: Vec<[f64; 3]> = patch.iter().map(|&i| backend.constraint_force(i as u32)).collect();
        (x, f)
    } else {
        (Vec::new(), Vec::new())
    };
    let at = |x: &[f64], i: usize| [x[3 * i], x[3 * i + 1], x[3 * i + 2]];
    // Where column `j` moves a point `p` rigidly with the instrument (per unit of it).
    let motion = |j: usize, p: [f64; 3]| -> [f64; 3] {
        if j < 3 {
            std::array::from_fn(|k| if k == j { 1.0 } else { 0.0 })
        } else {
            let axis = std::array::from_fn(|k| if k == j - 3 { 1.0 } else { 0.0 });
            cross(axis, [p[0] - c[0], p[1] - c[1], p[2] - c[2]])
        }
    };
    let turn = |j: usize, n: [f64; 3]| -> [f64; 3] {
        if j < 3 { [0.0; 3] } else { cross(std::array::from_fn(|k| if k == j - 3 { 1.0 } else { 0.0 }), n) }
    };
    let columns = if rotation { 6 } else { 3 };
    // The sliding nodes are moved with the instrument too (`y_s = da / dt`, `da` their
    // anchor's motion), so that the solve answers only their correction `dv_s - y_s`: the
    // normal spring's stretch is then `n . dt (dv_s - y_s)`, read off the correction itself
    // instead of the difference of `dt dv_s` and `da` (which cancel to 1/SLIDE_PENALTY of
    // their size, leaving the f32 solves of the GPU a 1% error). The spring's term of `A y_s`
    // and the anchor's term of `g` cancel exactly.
    // `A y` with `y` non-zero only on the contact nodes, by their block rows (A is
    // symmetric): what the contact patch touches, not a product over the whole mesh.
    let mut moved_nodes = nodes.clone();
    moved_nodes.extend(g.sliding.iter().map(|s| s.node as usize));
    let mut moved = Vec::with_capacity(columns);
    let mut rhs = Vec::with_capacity(columns);
    for j in 0..columns {
        let mut y = vec![0.0; n3];
        for &d in &held {
            // A rotation moves a held node from where the step put it (on its target); a
            // translation moves every node alike.
            let p = if j < 3 { c } else { at(&x, d / 3) };
            y[d] = motion(j, p)[d % 3] / dt;
        }
        for s in &g.sliding {
            let m = motion(j, s.anchor_m);
            for k in 0..3 {
                y[3 * s.node as usize + k] = m[k] / dt;
            }
        }
        let mut r = vec![0.0; n3];
        for &i in &moved_nodes {
            let yi = [y[3 * i], y[3 * i + 1], y[3 * i + 2]];
            let r_i = row(i);
            for k in a.row_ptr[r_i] as usize..a.row_ptr[r_i + 1] as usize {
                // (A y)_c += A_ci y_i = A_ic^T y_i.
                let (c, b) = (a.cols[k] as usize, &a.values[k]);
                for col in 0..3 {
                    r[3 * c + col] -= b[col] * yi[0] + b[3 + col] * yi[1] + b[6 + col] * yi[2];
                }
            }
        }
        // The sliding nodes' right-hand side and matrix terms move with the anchor `a` and
        // turn with the normal `n`: `d(b - A v)_s = dt k [n (n . da) + dn (n . (a - x)) +
        // n (dn . (a - x))]`, `x` where the step put the node.
        for s in &g.sliding {
            let i = s.node as usize;
            let (n, da, dn) = (s.normal, motion(j, s.anchor_m), turn(j, s.normal));
            let gap = if rotation { std::array::from_fn(|k| s.anchor_m[k] - at(&x, i)[k]) } else { [0.0; 3] };
            let (nda, ngap, dngap) = (dot(n, da), dot(n, gap), dot(dn, gap));
            for k in 0..3 {
                r[3 * i + k] += dt * s.stiffness_n_per_m * (n[k] * nda + dn[k] * ngap + n[k] * dngap);
            }
        }
        moved.push(y);
        rhs.push(r);
    }
    let sols = backend.solve_many(&rhs, rel_tol, guess)?;
    let mut out = CondensedWrench::default();
    for (j, (mut dv, sol)) in moved.into_iter().zip(sols).enumerate() {
        for (v, s) in dv.iter_mut().zip(&sol.x) {
            *v += s;
        }
        // Each contact node's change of force, then the force's and the torque's.
        let mut add = |i: usize, df: [f64; 3]| {
            for k in 0..3 {
                out.stiffness[k][j] += df[k];
            }
            if rotation {
                // d((x_i - c) x f_i) = (dx_i - dc) x f_i + (x_i - c) x df_i.
                let dc = if j < 3 { motion(j, c) } else { [0.0; 3] };
                let dx = std::array::from_fn(|k| dt * dv[3 * i + k] - dc[k]);
                let arm = std::array::from_fn(|k| at(&x, i)[k] - c[k]);
                let f = force[row(i)];
                let (t1, t2) = (cross(dx, f), cross(arm, df));
                for k in 0..3 {
                    out.stiffness[3 + k][j] += t1[k] + t2[k];
                }
            }
        };
        // `(A dv)_d` on the held rows only.
        for &i in &nodes {
            let w = a.row_times(row(i), &dv);
            let df = std::array::from_fn(|k| if held.binary_search(&(3 * i + k)).is_ok() { -w[k] / dt } else { 0.0 });
            add(i, df);
        }
        // A sliding node's force `k n (n . (x - a))`: `df = k [dn (n . (x - a)) + n (dn . (x
        // - a)) + n (n . (dt dv - da))]`, where `dt dv - da = dt (dv - y)`, the solve's
        // correction at the node.
        for s in &g.sliding {
            let i = s.node as usize;
            let (n, dn) = (s.normal, turn(j, s.normal));
            let stretch = dt * dot(n, at(&sol.x, i));
            let gap = if rotation { std::array::from_fn(|k| at(&x, i)[k] - s.anchor_m[k]) } else { [0.0; 3] };
            let (ngap, dngap) = (dot(n, gap), dot(dn, gap));
            add(i, std::array::from_fn(|k| s.stiffness_n_per_m * (dn[k] * ngap + n[k] * dngap + n[k] * stretch)));
        }
        out.solves.push(sol.cg);
        out.solutions.push(sol.x);
    }
    Ok(out)
}

/// The stiffness of the tissue at a free node along the unit vector `normal`, N/m: the force
/// a step would need per metre of that node's displacement along it, the rest of the tissue
/// solved for, `1 / (n^T (A_ff^-1)_ii n dt^2)` (one solve). What a blade would feel on first
/// touching that node (the proxy's spring). `None` on a held node or a backend without the
/// matrix rows, or when the solve gives no positive compliance.
pub fn point_stiffness(
    backend: &mut dyn Backend,
    node: u32,
    normal: [f64; 3],
    rel_tol: Option<f64>,
) -> Result<Option<(f64, CgStats)>, BackendError> {
    let dt = backend.settings().dt_s;
    let i = 3 * node as usize;
    let Some((_, mask)) = backend.system_rows(&[])? else { return Ok(None) };
    if i + 2 >= mask.len() || mask[i..i + 3].iter().any(|&m| m) {
        return Ok(None);
    }
    let mut rhs = vec![0.0; mask.len()];
    rhs[i..i + 3].copy_from_slice(&normal);
    let sol = backend.solve_many(&[rhs], rel_tol, None)?;
    let Some(sol) = sol.into_iter().next() else { return Ok(None) };
    let compliance: f64 = (0..3).map(|k| normal[k] * sol.x[i + k]).sum();
    Ok((compliance > 0.0 && compliance.is_finite()).then(|| (1.0 / (compliance * dt * dt), sol.cg)))
}
