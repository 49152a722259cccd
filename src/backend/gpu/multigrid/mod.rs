//! Multigrid on the GPU: the smoothed-aggregation hierarchy ([`Amg`]) is built and refreshed
//! on the host from the device's system matrix (one download), uploaded in f32, and its
//! V-cycle runs on the device as a list of passes (`shaders/multigrid.wgsl`, the steps of
//! [`Amg::level_data`]) before `precond_apply` in the CG, which then only masks its output
//! and forms `r . z` (`precond_kind` 3).
//!
//! Between refreshes the cycle is the hierarchy's own, the finest level included (its operator
//! is the matrix of the last refresh): a fixed symmetric positive definite operator whatever the
//! step's matrix is now, so the CG stays valid; the DOFs constrained now are zeroed after it
//! (on a step with sliding nodes, the correction below adds the step's own blocks).
//! When it is refreshed: see [`GpuMultigrid::due`]. A refresh runs on a worker thread from a
//! step's matrix (downloaded after that step: one host wait) while the steps go on with the
//! cycle they have, and lands, uploaded, `amg_refresh_lag` steps after it was asked for
//! (the step waits for the worker if it is not done; at least one step later): the cycle a
//! step uses is from an earlier step's matrix, as in Courtecuisse et al.'s asynchronous
//! preconditioners, and a run does not depend on the threads' timing. The setup, from the
//! first step's matrix, is the only refresh on a step's path.
//!
//! A step with sliding contact nodes (or with nodes whose spring the hierarchy's matrix
//! carried and that slide no more) wraps the cycle in their correction ([`slide`]): block
//! Jacobi on their rows with the step's own matrix, symmetric again, and positive definite
//! where symmetric block Jacobi on those rows converges (`2 D_ss - A_ss` positive definite,
//! `D_ss` their diagonal blocks), the condition of the CPU's correction too: the springs on
//! those diagonals, 1000 times the tissue's stiffness, dominate their rows.

mod slide;

use bytemuck::{Pod, Zeroable};
use wgpu::util::DeviceExt;

use super::GpuError;
use super::buffers::{Buffers, STORAGE, f32s, zeros};
use super::kernels::{Kernel, Pass, Pipelines, Threads};
use super::passes::precond_apply_entries;
use crate::backend::refresh::{Excess, STALL_FACTOR, STALL_MIN_ITERATIONS};
use crate::solve::amg::{Amg, LevelData, SweepStep};
use crate::sparse::{Block, BlockCsr};
use slide::SlideCorrection;

/// The constants of one multigrid pass; mirrors `MgParams` in `shaders/multigrid.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct MgParams {
    /// Block rows of the product (DOFs, for the coarse solve).
    pub rows: u32,
    /// Bit 0: the update sets `x = d`.
    pub flags: u32,
    /// `d = c1 d + c2 D^-1 src`.
    pub c1: f32,
    /// See `c1`.
    pub c2: f32,
}

/// Which matrix a pass multiplies by.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Mat {
    A(usize),
    Restrict(usize),
    Prolong(usize),
    Coarse,
}

/// Which level vector a pass reads or writes (`B(0)` is the CG's residual, `X(0)` its `z`).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Vector {
    B(usize),
    X(usize),
    R(usize),
    D(usize),
}

/// One pass of the cycle.
#[derive(Clone, Copy, Debug)]
struct Op {
    kernel: Kernel,
    mat: Option<Mat>,
    /// The block inverses of this level (updates).
    dinv: Option<usize>,
    src: Vector,
    rhs: Option<Vector>,
    dst: Vector,
    upd: Option<Vector>,
    params: MgParams,
}

/// Steps after a refresh was asked for before a release asks for another.
const RELEASE_MIN_STEPS: u32 = 4;

/// `mg_product`'s flags: what the product does to `dst` (`shaders/multigrid.wgsl`).
const SET: u32 = 0;
const RESIDUAL: u32 = 2;
const ADD: u32 = 4;
const SUBTRACT: u32 = 8;

impl Op {
    fn product(mat: Mat, src: Vector, dst: Vector, rows: usize, flags: u32) -> Self {
        let params = MgParams { rows: rows as u32, flags, ..MgParams::default() };
        Op { kernel: Kernel::MgProduct, mat: Some(mat), dinv: None, src, rhs: None, dst, upd: None, params }
    }

    /// `r = b - A x` on level `l`.
    fn residual(l: usize, rows: usize) -> Self {
        Op { rhs: Some(Vector::B(l)), ..Op::product(Mat::A(l), Vector::X(l), Vector::R(l), rows, RESIDUAL) }
    }

    fn update(l: usize, src: Vector, rows: usize, c1: f64, c2: f64, set: bool) -> Self {
        let params = MgParams { rows: rows as u32, flags: u32::from(set), c1: c1 as f32, c2: c2 as f32 };
        Op {
            kernel: Kernel::MgUpdate,
            mat: None,
            dinv: Some(l),
            src,
            rhs: None,
            dst: Vector::X(l),
            upd: Some(Vector::D(l)),
            params,
        }
    }
}

/// The cycle's passes below level `l` (the steps of `levels`, the coarsest solved with its
/// dense inverse of order `nc`).
fn plan(levels: &[LevelData<'_>], l: usize, nc: usize, ops: &mut Vec<Op>) {
    use Vector::{B, D, R, X};
    let lev = &levels[l];
    let n = lev.a.nrows;
    let Some((restrict, _)) = lev.down else {
        let coarse = Op::product(Mat::Coarse, B(l), X(l), nc, SET);
        ops.push(Op { kernel: Kernel::MgCoarse, ..coarse });
        return;
    };
    let sweep = |steps: &[SweepStep], ops: &mut Vec<Op>| {
        for s in steps {
            ops.push(match *s {
                SweepStep::FromRhs { scale } => Op::update(l, B(l), n, 0.0, scale, true),
                SweepStep::Residual => Op::residual(l, n),
                SweepStep::Correct { scale } => Op::update(l, R(l), n, 0.0, scale, false),
                SweepStep::SubtractAd => Op::product(Mat::A(l), D(l), R(l), n, SUBTRACT),
                SweepStep::Next { c1, c2 } => Op::update(l, R(l), n, c1, c2, false),
            });
        }
    };
    sweep(&lev.pre, ops);
    ops.push(Op::residual(l, n));
    ops.push(Op::product(Mat::Restrict(l), R(l), B(l + 1), restrict.nrows, SET));
    plan(levels, l + 1, nc, ops);
    ops.push(Op::product(Mat::Prolong(l), X(l + 1), X(l), n, ADD));
    sweep(&lev.post, ops);
}

/// The cycle's ops for `amg`.
fn cycle_ops(amg: &Amg) -> Vec<Op> {
    let levels = amg.level_data().expect("a polynomial smoother (checked at setup)");
    let mut ops = Vec::new();
    let nc = 3 * levels.last().expect("a level").a.nrows;
    plan(&levels, 0, nc, &mut ops);
    ops
}

/// A hierarchy refreshed on the worker thread, ready to upload.
struct Refreshed {
    amg: Amg,
    /// Every buffer's content ([`contents`]), every pass's constants and the finest mask.
    data: Vec<Vec<f32>>,
    params: Vec<MgParams>,
    held: Vec<u32>,
}

/// Refreshes `amg` from `a` and `mask` and makes what the device needs of it.
fn refreshed(mut amg: Amg, a: &BlockCsr, mask: &[bool]) -> Refreshed {
    amg.refresh(a, Some(mask));
    let levels = amg.level_data().expect("a polynomial smoother (checked at setup)");
    let data = contents(&amg, &levels);
    let params = cycle_ops(&amg).iter().map(|op| op.params).collect();
    Refreshed { held: held_mask(&amg), amg, data, params }
}

/// A refresh running on a worker thread, and the steps since it was asked for.
struct Pending {
    worker: std::thread::JoinHandle<Refreshed>,
    steps: u32,
    /// The nodes sliding at the step whose matrix it is refreshed from (their springs are in
    /// it), sorted.
    springs: Vec<u32>,
}

/// A block matrix on the device (the finest operator's pattern is the scene's).
struct DeviceMatrix {
    pattern: Option<(wgpu::Buffer, wgpu::Buffer)>,
    values: wgpu::Buffer,
}

/// A level's matrices and vectors on the device.
struct DeviceLevel {
    a: DeviceMatrix,
    dinv: wgpu::Buffer,
    /// Restriction and prolongation (not on the coarsest level).
    down: Option<(DeviceMatrix, DeviceMatrix)>,
    /// Right-hand side and iterate (unused on the finest level: the CG's residual and `z`).
    b: wgpu::Buffer,
    x: wgpu::Buffer,
    r: wgpu::Buffer,
    d: wgpu::Buffer,
}

fn blocks_f32(v: &[Block]) -> Vec<f32> {
    f32s(v.iter().flatten().copied())
}

/// The hierarchy's finest mask as `precond_apply`'s `held` (1 where constrained).
fn held_mask(amg: &Amg) -> Vec<u32> {
    amg.constrained().iter().map(|&m| u32::from(m)).collect()
}

/// Every buffer's content of a hierarchy: per level, the operator's, block inverses',
/// restriction's and prolongation's values, then the coarse inverse.
fn contents(amg: &Amg, levels: &[LevelData<'_>]) -> Vec<Vec<f32>> {
    let mut out = Vec::new();
    for lev in levels {
        out.push(blocks_f32(&lev.a.values));
        out.push(blocks_f32(lev.dinv));
        if let Some((r, p)) = lev.down {
            out.push(blocks_f32(&r.values));
            out.push(blocks_f32(&p.values));
        }
    }
    out.push(f32s(amg.coarse_inverse().1));
    out
}

/// The GPU's multigrid: the host hierarchy, its f32 copy on the device, the cycle's passes and
/// the refresh policy's state.
pub(crate) struct GpuMultigrid {
    amg: Amg,
    levels: Vec<DeviceLevel>,
    coarse: wgpu::Buffer,
    /// The hierarchy's finest mask, per DOF (`precond_apply`'s `held`).
    held: wgpu::Buffer,
    /// The cycle's passes with their constants' buffers, then `precond_apply` with `held`.
    passes: Vec<Pass>,
    uniforms: Vec<wgpu::Buffer>,
    /// The sliding nodes' correction and the cycle's passes from its `r1` (then
    /// `precond_apply`), from the first step with sliding nodes on.
    slide: Option<(SlideCorrection, Vec<Pass>)>,
    /// Whether this step has sliding nodes (the correction's passes are the preconditioner's).
    sliding: bool,
    /// Steps since the last setup or request.
    age: u32,
    /// Iterations of the first solve after it.
    baseline: Option<usize>,
    /// The solves since the hierarchy in use was installed (the CPU's rule).
    excess: Excess,
    /// Bytes the setup uploaded (the hierarchy's values, constants and mask).
    pub(crate) setup_bytes: usize,
    /// The refresh on the worker thread, when one was asked for.
    pending: Option<Pending>,
    /// The worker's copy of the hierarchy between refreshes (the last one the device used).
    spare: Option<Amg>,
    /// The nodes whose sliding spring the hierarchy's matrix carried, sorted: those that slide
    /// no more are corrected around the cycle with the step's own diagonal until the next
    /// refresh lands (the CPU's rule).
    springs: Vec<u32>,
}

impl GpuMultigrid {
    /// Uploads `amg` and binds its cycle to the scene's buffers; fails for a smoother with no
    /// GPU form (Gauss-Seidel) or a hierarchy over the device's limits.
    pub(crate) fn new(dev: &wgpu::Device, k: &Pipelines, b: &Buffers, amg: Amg) -> Result<Self, GpuError> {
        let levels = amg.level_data().ok_or(GpuError::Unsupported(
            "the Gauss-Seidel multigrid smoother (sequential; the GPU cycle has jacobi and chebyshev)",
        ))?;
        let data = contents(&amg, &levels);
        let setup_bytes = 4 * (data.iter().map(Vec::len).sum::<usize>() + amg.constrained().len());
        let limit = dev.limits().max_storage_buffer_binding_size;
        if let Some(big) = data.iter().map(|v| 4 * v.len() as u64).max().filter(|&s| s > limit) {
            return Err(GpuError::TooLarge {
                buffer: "multigrid hierarchy",
                bytes: big,
                limit_name: "max_storage_buffer_binding_size",
                limit,
            });
        }
        let mut data = data.into_iter();
        let mut values = |label: &str| {
            let v = data.next().expect("one content per buffer");
            let mut bytes = bytemuck::cast_slice::<f32, u8>(&v).to_vec();
            bytes.resize(bytes.len().max(16), 0);
            dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: &bytes,
                usage: STORAGE,
            })
        };
        let pattern = |m: &BlockCsr| {
            let ptr = super::buffers::init(dev, "mg ptr", bytemuck::cast_slice(&m.row_ptr));
            Some((ptr, super::buffers::init(dev, "mg cols", bytemuck::cast_slice(&m.cols))))
        };
        let mut dev_levels = Vec::with_capacity(levels.len());
        for (l, lev) in levels.iter().enumerate() {
            let a = DeviceMatrix { pattern: if l == 0 { None } else { pattern(lev.a) }, values: values("mg a") };
            let dinv = values("mg dinv");
            let down = lev.down.map(|(r, p)| {
                let r = DeviceMatrix { pattern: pattern(r), values: values("mg r") };
                (r, DeviceMatrix { pattern: pattern(p), values: values("mg p") })
            });
            let n = 12 * lev.a.nrows;
            let cycle = if l == 0 { 0 } else { n };
            dev_levels.push(DeviceLevel {
                a,
                dinv,
                down,
                b: zeros(dev, "mg b", cycle),
                x: zeros(dev, "mg x", cycle),
                r: zeros(dev, "mg r", n),
                d: zeros(dev, "mg d", n),
            });
        }
        let coarse = values("mg coarse inverse");
        let held = super::buffers::init(dev, "mg held", bytemuck::cast_slice(&held_mask(&amg)));
        let mut mg = Self {
            amg,
            levels: dev_levels,
            coarse,
            held,
            passes: Vec::new(),
            uniforms: Vec::new(),
            slide: None,
            sliding: false,
            age: 0,
            baseline: None,
            excess: Excess::default(),
            setup_bytes,
            pending: None,
            spare: None,
            springs: Vec::new(),
        };
        mg.bind(dev, k, b);
        mg.setup_bytes += 16 * mg.uniforms.len();
        Ok(mg)
    }

    /// The block matrix `m` names (`None`: the coarse inverse, dense).
    fn matrix(&self, m: Mat) -> Option<&DeviceMatrix> {
        match m {
            Mat::A(l) => Some(&self.levels[l].a),
            Mat::Restrict(l) => self.levels[l].down.as_ref().map(|d| &d.0),
            Mat::Prolong(l) => self.levels[l].down.as_ref().map(|d| &d.1),
            Mat::Coarse => None,
        }
    }

    /// Makes the passes (and their constants' buffers).
    fn bind(&mut self, dev: &wgpu::Device, k: &Pipelines, b: &Buffers) {
        self.uniforms = cycle_ops(&self.amg)
            .iter()
            .map(|op| {
                dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("mg params"),
                    contents: bytemuck::bytes_of(&op.params),
                    usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                })
            })
            .collect();
        self.passes = self.cycle_passes(dev, k, b, &b.res);
    }

    /// The cycle's passes from `input` (the finest right-hand side) into the CG's `z`, then
    /// `precond_apply` with `held`.
    fn cycle_passes(&self, dev: &wgpu::Device, k: &Pipelines, b: &Buffers, input: &wgpu::Buffer) -> Vec<Pass> {
        let ops = cycle_ops(&self.amg);
        let mut passes = Vec::with_capacity(ops.len() + 1);
        for (op, u) in ops.iter().zip(&self.uniforms) {
            let vector = |v: Vector| -> &wgpu::Buffer {
                match v {
                    Vector::B(0) => input,
                    Vector::X(0) => &b.z,
                    Vector::B(l) => &self.levels[l].b,
                    Vector::X(l) => &self.levels[l].x,
                    Vector::R(l) => &self.levels[l].r,
                    Vector::D(l) => &self.levels[l].d,
                }
            };
            let mut entries: Vec<(u32, &wgpu::Buffer)> = vec![(0, u), (5, vector(op.src)), (7, vector(op.dst))];
            entries.push((9, &b.scalars));
            match op.mat.map(|m| (m, self.matrix(m))) {
                Some((_, Some(mat))) => {
                    let (ptr, cols) = match &mat.pattern {
                        Some((p, c)) => (p, c),
                        None => (&b.row_ptr, &b.cols),
                    };
                    entries.extend([(1, ptr), (2, cols), (3, &mat.values)]);
                }
                Some((_, None)) => entries.push((3, &self.coarse)),
                None => {}
            }
            if let Some(l) = op.dinv {
                entries.push((4, &self.levels[l].dinv));
            }
            if op.kernel == Kernel::MgProduct {
                // Read only for a residual; bound to `src` otherwise (both read-only).
                entries.push((6, vector(op.rhs.unwrap_or(op.src))));
            }
            if let Some(v) = op.upd {
                entries.push((8, vector(v)));
            }
            passes.push(k.pass(dev, op.kernel, Threads::Count(op.params.rows), &entries));
        }
        passes.push(k.pass(dev, Kernel::PrecondApply, Threads::Nodes, &precond_apply_entries(b, &self.held)));
        passes
    }

    /// Whether [`Self::set_sliding`] makes the correction's buffers (the first step with
    /// corrected nodes, for `sliding` this step's sliding nodes).
    pub(crate) fn needs_correction(&self, sliding: bool) -> bool {
        (sliding || !self.springs.is_empty()) && self.slide.is_none()
    }

    /// The nodes this step's correction takes (empty: the cycle alone).
    pub(crate) fn corrected(&self) -> &[u32] {
        match (&self.slide, self.sliding) {
            (Some((c, _)), true) => c.nodes(),
            _ => &[],
        }
    }

    /// Records the nodes sliding at the setup's step (their springs are in its matrix).
    pub(crate) fn set_springs(&mut self, nodes: impl Iterator<Item = u32>) {
        self.springs = sorted(nodes);
    }

    /// Forgets the correction (its creation failed): the next step with corrected nodes makes
    /// it again.
    pub(crate) fn drop_correction(&mut self) {
        self.slide = None;
        self.sliding = false;
    }

    /// Sets this step's corrected nodes: its sliding nodes (`sliding`), then those whose
    /// spring the hierarchy's matrix carried that slide no more. The first step with some
    /// makes the correction, and a changed list is uploaded through `upload`. Returns how many
    /// (`n_corrected`; with some, `precond_kind` is
    /// [`PRECOND_MULTIGRID_SLIDING`](super::layout::PRECOND_MULTIGRID_SLIDING)).
    pub(crate) fn set_sliding(
        &mut self,
        dev: &wgpu::Device,
        k: &Pipelines,
        b: &Buffers,
        sliding: impl Iterator<Item = u32> + Clone,
        upload: impl Fn(&wgpu::Buffer, &[u8]),
    ) -> u32 {
        let now = sliding.clone();
        let nodes = sliding.chain(self.springs.iter().copied().filter(move |&n| !now.clone().any(|s| s == n)));
        let count = nodes.clone().count() as u32;
        self.sliding = count > 0;
        if !self.sliding {
            return 0;
        }
        if self.slide.is_none() {
            let correction = SlideCorrection::new(dev, k, b, &self.held, self.amg.constrained().len() / 3);
            let cycle = self.cycle_passes(dev, k, b, &correction.r1);
            self.slide = Some((correction, cycle));
        }
        if let Some((c, _)) = &mut self.slide {
            c.set(nodes, upload);
        }
        count
    }

    /// The preconditioner's passes: the cycle (`z = V res`), then `precond_apply`, which masks
    /// `z`, rescales the DOFs released since the refresh and forms `r . z`; on a step with
    /// sliding nodes, the cycle inside their correction ([`slide`]), which does the masking
    /// and the rescaling itself.
    pub(crate) fn passes(&self) -> Vec<&Pass> {
        match (&self.slide, self.sliding) {
            (Some((c, passes)), true) => {
                let (apply, cycle) = passes.split_last().expect("precond_apply comes last");
                c.before().chain(cycle).chain(c.after()).chain([apply]).collect()
            }
            _ => self.passes.iter().collect(),
        }
    }

    /// The host hierarchy (what the device's copy was made from).
    pub(crate) fn hierarchy(&self) -> &Amg {
        &self.amg
    }

    /// Makes the worker's copy of the host's hierarchy now (before the first step, for a scene
    /// whose hierarchy will be refreshed), so that the first request copies nothing on the
    /// step's thread.
    pub(crate) fn make_spare(&mut self) {
        if self.spare.is_none() {
            self.spare = Some(self.amg.clone());
        }
    }

    /// Starts refreshing the hierarchy from `a` (a step's matrix) and `mask` (its constrained
    /// DOFs) on a worker thread; the device keeps the cycle it has until [`Self::land`] uploads
    /// the new one. Nothing when a refresh is running already.
    /// `springs`: the nodes sliding at that step.
    pub(crate) fn request(&mut self, a: BlockCsr, mask: Vec<bool>, springs: impl Iterator<Item = u32>) {
        if self.pending.is_some() {
            return;
        }
        let amg = self.spare.take().unwrap_or_else(|| self.amg.clone());
        let worker = std::thread::spawn(move || refreshed(amg, &a, &mask));
        self.pending = Some(Pending { worker, steps: 0, springs: sorted(springs) });
        self.age = 0;
    }

    /// Uploads the refreshed hierarchy through `upload` (its values, the passes' constants and
    /// its mask; the patterns, level count and passes are kept: a numeric refresh keeps the
    /// aggregates) at the `lag`-th step after it was asked for, waiting for the worker if it
    /// is not done: a fixed lag, so that a run is the same whatever the threads' timing.
    /// Whether it landed; an error when the worker panicked (the device keeps the cycle it
    /// had, and the next refresh starts from a copy of it).
    pub(crate) fn land(&mut self, lag: u32, upload: impl Fn(&wgpu::Buffer, &[u8])) -> Result<bool, GpuError> {
        let Some(p) = self.pending.as_mut() else { return Ok(false) };
        p.steps += 1;
        if p.steps < lag {
            return Ok(false);
        }
        let p = self.pending.take().expect("checked above");
        let Ok(Refreshed { amg, data, params, held }) = p.worker.join() else {
            return Err(GpuError::Creation("the multigrid refresh on its worker thread panicked".into()));
        };
        self.springs = p.springs;
        let mut data = data.into_iter();
        let mut put = |buf: &wgpu::Buffer| upload(buf, bytemuck::cast_slice(&data.next().expect("one per buffer")));
        for lev in &self.levels {
            put(&lev.a.values);
            put(&lev.dinv);
            if let Some((r, p)) = &lev.down {
                put(&r.values);
                put(&p.values);
            }
        }
        put(&self.coarse);
        for (u, p) in self.uniforms.iter().zip(&params) {
            upload(u, bytemuck::bytes_of(p));
        }
        upload(&self.held, bytemuck::cast_slice(&held));
        self.spare = Some(std::mem::replace(&mut self.amg, amg));
        self.restart();
        Ok(true)
    }

    /// A refresh landed: the stall rule's baseline and the excess rule ([`Excess`]) start again.
    fn restart(&mut self) {
        self.baseline = None;
        self.excess = Excess::default();
    }

    /// Whether a refresh is asked for after this step (none is running): `refresh_every` steps
    /// have passed since the setup or the last request (0: never on a schedule), the last
    /// solve stalled: it took more than [`STALL_FACTOR`] times the first solve's iterations
    /// after the last refresh landed, and more than [`STALL_MIN_ITERATIONS`] (the CPU's rule;
    /// the GPU's solve is not interrupted for it), without a schedule the solves since it
    /// landed have run a refresh's worth of iterations above the fewest they needed
    /// ([`Excess`], the CPU's rule too), or some DOF of `mask` (this step's
    /// constraints, 1 where prescribed) is free that the hierarchy holds constrained, at least
    /// [`RELEASE_MIN_STEPS`] steps after the last request (a landed hierarchy's mask is that
    /// of `amg_refresh_lag` steps before, so a scene whose constraints change at every step
    /// would otherwise refresh at every landing).
    ///
    /// Until a refresh for a release lands, the released DOFs get their diagonal's inverse
    /// (`precond_apply`, or `mgs_mid` on a step with sliding nodes; the CPU refreshes at
    /// once). Measured on the hemisphere press (9,263 nodes, 250 steps, lavapipe, tol 1e-6),
    /// the only one of the three contact scenes whose contact nodes are released: asking for
    /// a refresh then took the mean iterations from 9.9 to 8.3 and the worst step from 85 to
    /// 65, with 28 refreshes instead of 25 (8.2 without the four-step minimum, also 28).
    ///
    /// Removed elements do not refresh it (the CPU takes them out of its hierarchy instead,
    /// [`Amg::subtract`]; the GPU keeps their stiffness in the cycle until the next refresh).
    /// Measured on the blunt dissection (4,725 nodes, 300 steps, 1,488 elements removed,
    /// lavapipe, tol 1e-6, before the sliding nodes' correction, with the schedule of 10 steps
    /// that was the default then): refreshing after every step
    /// that removed elements gave 107 refreshes and 6.9 mean iterations; the schedule alone
    /// 31 refreshes and 8.1 (2.8, 9.4, 8.8, 8.8 in steps 1-40, 40-100, 100-200, 200-300). With
    /// the correction, the schedule alone gives 7.0. The excess rule, the default since
    /// (150 steps, tol 1e-6): 5.14 mean iterations and 7 refreshes, against 5.25 and 15 with
    /// the schedule, and 4 steps reported unconverged against 1 (their true residual 1.002-1.021
    /// times the tolerance, the device's f32 recursive residual below it; measured before the
    /// CG loop stopped at 0.9 of the tolerance, which leaves none: 5.37 mean iterations). A refresh is a download of the
    /// matrix, the host's refresh and an upload of the hierarchy, about 36 ms here against
    /// one more V-cycle per step.
    pub(crate) fn due(&self, refresh_every: u32, last_iterations: usize, mask: &[u32]) -> bool {
        let stalled = self.baseline.is_some_and(|b| last_iterations > (STALL_FACTOR * b).max(STALL_MIN_ITERATIONS));
        let scheduled = refresh_every > 0 && self.age >= refresh_every;
        // The mask's scan last, only where it decides.
        let released = || {
            self.age >= RELEASE_MIN_STEPS
                && self.amg.constrained().iter().zip(mask).any(|(&held, &now)| held && now == 0)
        };
        let wasteful = refresh_every == 0 && self.excess.due();
        self.pending.is_none() && (scheduled || stalled || wasteful || released())
    }

    /// Records a step's solve (the first after a refresh is the baseline).
    pub(crate) fn record(&mut self, iterations: usize) {
        self.age += 1;
        self.baseline.get_or_insert(iterations);
        self.excess.record(iterations);
    }
}

fn sorted(nodes: impl Iterator<Item = u32>) -> Vec<u32> {
    let mut v: Vec<u32> = nodes.collect();
    v.sort_unstable();
    v
}
