//! The CPU step's preconditioner: block inverses formed every step, or a multigrid hierarchy
//! kept from step to step and refreshed by a policy (METHOD 6; the solver issue's numbers in
//! `examples/amg_iterations.rs`).
//!
//! A hierarchy is set up once for the matrix pattern (again when the pattern changes: a new
//! rearrangement). Elements removed since the hierarchy last saw the mask, with nothing else
//! due, are taken out of it ([`Amg::subtract`]: their contribution at the rotations of the
//! hierarchy's last refresh, kept as a [`Snapshot`], carried down its kept prolongators; the
//! step reports [`PrecondRebuild::Updated`]). On the blunt dissection that is 0.3-0.4 ms median
//! against a 10 ms refresh, at 5.8 against 5.6 mean iterations, the same elements removed and
//! the same force error (6.0e-4 against 6.2e-4 of the peak, against a tol-1e-9 run). Without the elements at
//! hand (the rearranged path, or after a stalled solve's refresh) removals refresh (on the
//! worker, below; at once after a stall). It is refreshed numerically from the current
//! matrix when
//! - more than [`RELEASED_FRACTION`] of the DOFs are free now that the hierarchy holds as
//!   constrained (released contact nodes: captured nodes that slide, nodes the blade let go;
//!   the hierarchy's identity rows there would mis-scale them; fewer are left to the
//!   correction below, with the cycle kept off them),
//! - more than [`CAPTURED_FRACTION`] of the DOFs were captured or released since (their
//!   constraint now is not the hierarchy's), or
//! - `amg_refresh_every` steps have passed, or, where the scene sets no schedule (0, the
//!   default), the solves since the hierarchy was installed have wasted a refresh's worth of
//!   iterations ([`Excess`]), or
//! - a step's solve with the kept hierarchy stalls: past [`STALL_FACTOR`] times the iterations
//!   of the first solve after the last refresh (after a stalled solve's refresh, a quarter of
//!   that whole solve's; at least [`STALL_MIN_ITERATIONS`]) it is refreshed from the step's
//!   matrix and the solve goes on from its iterate.
//!
//! The first, the last and the released DOFs' past their fraction refresh at once, on the
//! step's thread. The schedule's, the excess rule's, the captured and released DOFs' and the
//! rearranged path's removals' refreshes are made from a copy of the step's matrix when
//! `amg_refresh_lag` is above zero: the step goes on with the hierarchy it has, and the
//! refreshed one lands at the start of the `lag`-th step after (a fixed lag, so that a run
//! repeats), with what it was made for (mask, removals, elements, springs); removals since
//! are then taken out of it as usual. Where the step's thread pool has a core to spare the
//! refresh runs on a worker thread, as the GPU's do (the landing step waits for it if it is
//! not done); where the pool has every core (the default) it runs in parts on
//! the step's own threads, a `1 / (lag + 1)` share of its work in each step from the one that
//! asks for it to the one it lands in ([`RefreshRunner`], [`crate::solve::amg::RefreshParts`]).
//! Either way the same hierarchy lands at the same step, so the runs are the same to the bit.
//! On this 2-core machine a worker competed with the step's threads: blunt dissection (300
//! steps, 5 runs each, each step's fastest of its runs) worst step 17.0 ms on the worker, 16.7
//! in parts, the 99th percentile 14.0 against 12.7, the median 6.6 against 6.8; in parts the
//! worst steps are a release's re-solve and fracture steps, no longer refreshes.
//!
//! Otherwise the last hierarchy is applied as `P V P` with the mask of this step (`P` zeroes
//! the DOFs constrained now, and those the hierarchy holds constrained): `V` is symmetric
//! positive definite on all DOFs, so `P V P` is on the DOFs free in both.
//!
//! Sliding contact nodes carry a stiff normal spring in this step's matrix that a kept
//! hierarchy has not seen. Their rows are wrapped around the cycle as a symmetric
//! multiplicative correction: a forward block Gauss-Seidel sweep over those nodes before the
//! cycle and a backward one after (each node's diagonal block inverted on its free DOFs), still
//! symmetric positive definite, and exact on a lone node's spring direction (see `patch.rs`).
//! The other way round, nodes that slid when the hierarchy was last refreshed and slide no more
//! still carry their spring in it: they are in the sweeps too, with this step's diagonal
//! blocks, until the next refresh. So are nodes with DOFs the hierarchy holds constrained that
//! are free now (released), on which `P V P` is zero: the sweeps alone reach them. On the brain
//! retraction the 54 nodes the spatulas capture at step 16 slide at step 17; that step
//! refreshed at once for them (9-10 ms); on the 100k-node hemisphere press nodes are captured
//! and slide at every contact step, and each step refreshed at once (230-380 ms).

use std::time::Instant;

use super::patch::SlidePatch;
use crate::element::ElementState;
use crate::model::Model;
use crate::solve::amg::{Amg, AmgSettings, RefreshParts};
use crate::solve::{BlockDiagonal, Preconditioner, PreconditionerKind};
use crate::sparse::{Block, BlockCsr};
use crate::step::{PrecondRebuild, RefreshRunner};

pub(crate) use super::super::refresh::{
    BURST_FRACTION, CAPTURED_FRACTION, Excess, RELEASED_FRACTION, STALL_FACTOR, STALL_MIN_ITERATIONS,
};

/// What the policy needs to know of this step.
#[derive(Clone, Copy, Debug)]
pub(super) struct PrecondRequest<'a> {
    pub kind: PreconditionerKind,
    pub amg: AmgSettings,
    pub refresh_every: u32,
    /// A refresh the schedule, captured DOFs or removals ask for runs on a worker thread and
    /// lands this many steps later (0: at once, on this thread, and so do released DOFs). More
    /// released DOFs than [`RELEASED_FRACTION`] and a stalled solve refresh at once either way.
    pub refresh_lag: u32,
    /// Where such a refresh runs.
    pub refresh_runner: RefreshRunner,
    /// Elements removed so far (a change triggers a refresh).
    pub removed_elements: usize,
    /// The matrix pattern is new (a rebuilt rearrangement): set up afresh.
    pub new_pattern: bool,
    /// Rest positions of the matrix's nodes, in its order (the rigid-body modes).
    pub rest: &'a [[f64; 3]],
    /// Nodes whose diagonal block carries a sliding contact spring this step.
    pub stiffened: &'a [u32],
    /// A step's own solve (`true`) or another with the same step's matrix (`false`: the
    /// haptics' condensed stiffness through `solve_many`): only a step's solve ages a kept
    /// hierarchy and refreshes it on the schedule, after a fracture or for captured DOFs, so
    /// that extra solves between steps leave the simulation's results as they were. DOFs
    /// released since the hierarchy was built past [`RELEASED_FRACTION`] (or with no lag)
    /// refresh it either way (the patch or a refresh: `P V P` needs one).
    pub advance: bool,
    /// The elements behind the matrix, where a kept hierarchy may take removed elements out
    /// of itself instead of a refresh (`None`: a refresh; the rearranged path numbers its
    /// nodes otherwise).
    pub elements: Option<ElementView<'a>>,
}

/// The elements of this step's matrix `A = c_k K + c_m M`: what a kept hierarchy needs to
/// subtract the contribution of elements removed since its last refresh
/// ([`StepPreconditioner::prepare`]).
#[derive(Clone, Copy, Debug)]
pub(super) struct ElementView<'a> {
    pub model: &'a Model,
    /// This step's element records (their rotated gradients are the hierarchy's snapshot at a
    /// refresh).
    pub states: &'a [ElementState],
    pub active: &'a [f64],
    pub c_k: f64,
    pub c_m: f64,
}

/// What a hierarchy's finest operator was made of at its last setup or refresh: each
/// element's rotated gradients and mask value.
#[derive(Clone, Debug)]
struct Snapshot {
    h: Vec<[[f64; 3]; 4]>,
    active: Vec<f64>,
}

impl Snapshot {
    fn of(view: &ElementView<'_>) -> Self {
        Self { h: view.states.iter().map(|s| s.h).collect(), active: view.active.to_vec() }
    }

    /// The contribution to the snapshot's operator of the elements active in it and removed
    /// in `view`: `c_k K_e` at the snapshot's rotations, and `c_m` times each node's share of
    /// the element's lumped mass. Appends to `out`.
    fn removed(&self, view: &ElementView<'_>, out: &mut Vec<(u32, u32, Block)>) {
        let (model, c_k, c_m) = (view.model, view.c_k, view.c_m);
        let el = &model.elements;
        for (e, (&was, &now)) in self.active.iter().zip(view.active).enumerate() {
            if was == 0.0 || now != 0.0 {
                continue;
            }
            let (nodes, k, h) = (&model.mesh.tets[e], &el.coef[e], &self.h[e]);
            let s = c_k * was;
            for a in 0..4 {
                for b in 0..4 {
                    let g = k.gg[crate::element::pair_index(a, b)];
                    out.push((
                        nodes[a],
                        nodes[b],
                        crate::element::stiffness_block(&h[a], &h[b], s * k.vl, s * k.vm, s * g),
                    ));
                }
            }
            let density = model.materials[model.mesh.region[e] as usize].density_kg_per_m3;
            let m = c_m * 0.25 * density * el.volume[e] * was;
            for &n in nodes {
                out.push((n, n, [m, 0.0, 0.0, 0.0, m, 0.0, 0.0, 0.0, m]));
            }
        }
    }
}

/// The bits of a matrix's values folded together (FNV-1a, a word at a time): whether the first
/// step's matrix is the one a hierarchy was set up ahead for. One pass over the values, once.
fn fingerprint(a: &BlockCsr) -> u64 {
    a.values.iter().flatten().fold(0xcbf2_9ce4_8422_2325, |h, v| (h ^ v.to_bits()).wrapping_mul(0x0100_0000_01b3))
}

/// Whether a hierarchy's `mask` (one flag per DOF) is `constrained` (`None`: nothing).
fn same_mask(mask: &[bool], constrained: Option<&[bool]>) -> bool {
    match constrained {
        Some(c) => mask == c,
        None => !mask.contains(&true),
    }
}

/// A kept hierarchy and what it was built for.
#[derive(Debug)]
struct Kept {
    amg: Amg,
    settings: AmgSettings,
    /// The constraint mask the hierarchy holds.
    mask: Vec<bool>,
    removed: usize,
    age: u32,
    /// Iterations of the first step's solve after the last setup or refresh (after a stalled
    /// solve's refresh, a quarter of that whole solve's; `None` until one ran).
    baseline: Option<usize>,
    /// The solves since the hierarchy was installed (set up, refreshed or landed).
    excess: Excess,
    /// The elements at the last setup or refresh (`None`: not known, removals refresh).
    snapshot: Option<Snapshot>,
    /// The nodes whose sliding spring the hierarchy's matrix carried (at its last setup or
    /// refresh), sorted.
    springs: Vec<u32>,
    /// A refresh in flight (on the worker thread or in parts), when one was asked for.
    pending: InFlight,
    /// The refreshes' copy of the hierarchy between them (the one in use before the last
    /// landed).
    spare: Option<Amg>,
    /// The refreshes' copy of the step's matrix between them (its pattern is the
    /// hierarchy's): the next request copies the values into it. Cloned afresh, the brain
    /// retraction's matrix took 1-5 ms of the requesting step on this machine (its pages
    /// faulted in anew each time), against about 1 ms copied. It is kept for the run, as the
    /// spare hierarchy is: one more copy of the matrix (about 7 MB on the brain retraction, on
    /// the order of 100 MB on the 100k-node press).
    spare_matrix: Option<BlockCsr>,
}

/// A copy of a kept hierarchy leaves out the worker's spares (a copy asks for its own refresh
/// and makes them again; see [`InFlight`]).
impl Clone for Kept {
    fn clone(&self) -> Self {
        Self {
            amg: self.amg.clone(),
            settings: self.settings,
            mask: self.mask.clone(),
            removed: self.removed,
            age: self.age,
            baseline: self.baseline,
            excess: self.excess,
            snapshot: self.snapshot.clone(),
            springs: self.springs.clone(),
            pending: self.pending.clone(),
            spare: None,
            spare_matrix: None,
        }
    }
}

/// The worker's own pool of one thread: a refresh's parallel loops in the step's pool would
/// queue among the step's own and hold them up.
fn refresh_pool() -> &'static rayon::ThreadPool {
    static POOL: std::sync::OnceLock<rayon::ThreadPool> = std::sync::OnceLock::new();
    POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(|_| "fissure-amg-refresh".into())
            .build()
            .expect("a one-thread pool")
    })
}

/// Whether a refresh asked for with `runner` runs in parts on the step's threads: where the
/// step's pool (the one this runs in) has every core, a worker thread would take one from the
/// step's threads. On this 2-core machine it did, and more: the blunt dissection's steps beside
/// a refresh on the worker took 22-33 ms against 9-14 for their neighbours, their products
/// about twice as slow, and still 28-32 ms with the step's pool cut to one thread.
fn in_parts(runner: RefreshRunner) -> bool {
    match runner {
        RefreshRunner::Worker => false,
        RefreshRunner::InParts => true,
        RefreshRunner::Auto => {
            let cores = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
            rayon::current_num_threads() >= cores
        }
    }
}

/// A refresh's work: on the worker thread, or in parts at each step until it lands (the
/// hierarchy, the matrix copy and mask it is refreshed from, and the parts done).
#[derive(Debug)]
enum Job {
    Worker(std::thread::JoinHandle<(Amg, BlockCsr)>),
    InParts(Box<(Amg, BlockCsr, Option<Vec<bool>>, RefreshParts)>),
}

impl Job {
    /// Runs the parts of an in-parts refresh until `share` of its work is done.
    fn advance(&mut self, share: f64) {
        if let Job::InParts(j) = self {
            let (amg, a, mask, parts) = &mut **j;
            amg.refresh_some(parts, a, mask.as_deref(), share);
        }
    }

    /// The refreshed hierarchy and the matrix copy, once all of the work is done (waiting for
    /// the worker; a panic there goes on here, as it would have in a refresh on this thread).
    fn finish(mut self) -> (Amg, BlockCsr) {
        self.advance(1.0);
        match self {
            Job::Worker(w) => w.join().unwrap_or_else(|e| std::panic::resume_unwind(e)),
            Job::InParts(j) => {
                let (amg, a, _, _) = *j;
                (amg, a)
            }
        }
    }
}

/// A refresh in flight (see [`Job`]), the steps since it was asked for, and what the
/// hierarchy holds once it lands (the mask, removals, elements and springs of the step whose
/// matrix it is refreshed from).
#[derive(Debug)]
struct Pending {
    job: Job,
    steps: u32,
    mask: Vec<bool>,
    removed: usize,
    snapshot: Option<Snapshot>,
    springs: Vec<u32>,
    /// Set when this is dropped unlanded.
    _cancel: Cancel,
}

/// A kept hierarchy's refresh in flight. A copy of the preconditioner has none (a thread's
/// result cannot be shared, and a job in parts is not copied with it): it asks for its own at
/// its next step.
#[derive(Debug, Default)]
struct InFlight {
    pending: Option<Pending>,
    /// A copy's: the original had a refresh in flight.
    lost: bool,
}

impl Clone for InFlight {
    fn clone(&self) -> Self {
        Self { pending: None, lost: self.lost || self.pending.is_some() }
    }
}

/// Tells a refresh that nobody waits for it any more (its hierarchy was dropped: a new
/// pattern, another preconditioner) to skip the work if it has not started.
#[derive(Debug, Default)]
struct Cancel(std::sync::Arc<std::sync::atomic::AtomicBool>);

impl Drop for Cancel {
    fn drop(&mut self) {
        self.0.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

impl Kept {
    /// Installs the refresh in flight at the `lag`-th step after it was asked for (at least
    /// the first), waiting for the worker if it is not done: a fixed lag, so that a run is the
    /// same whatever the threads' timing. Whether it landed. A refresh in parts does its share
    /// of the work at each step from the one that asked for it to the one it lands in: `1 /
    /// (lag + 1)` each, by the parts' weights.
    fn land(&mut self, lag: u32) -> bool {
        let Some(p) = self.pending.pending.as_mut() else { return false };
        p.steps += 1;
        let lag = lag.max(1);
        if p.steps < lag {
            p.job.advance(f64::from(p.steps + 1) / f64::from(lag + 1));
            return false;
        }
        self.land_now()
    }

    /// Installs the refresh in flight now, waiting for the worker (see [`Self::land`]). The
    /// stall rule's baseline is kept: the landed hierarchy is from an earlier step's matrix.
    fn land_now(&mut self) -> bool {
        let Some(p) = self.pending.pending.take() else { return false };
        let (amg, a) = p.job.finish();
        self.spare = Some(std::mem::replace(&mut self.amg, amg));
        self.spare_matrix = Some(a);
        (self.mask, self.removed, self.snapshot, self.springs) = (p.mask, p.removed, p.snapshot, p.springs);
        self.excess = Excess::default();
        true
    }

    /// Refreshes the hierarchy on this thread from `a` (this step's matrix), `constrained` and
    /// `springs` (its sliding nodes), a refresh in flight superseded; the schedule counts from
    /// here.
    fn refresh_now(&mut self, a: &BlockCsr, constrained: Option<&[bool]>, springs: &[u32]) {
        self.settle();
        self.pending.lost = false;
        self.amg.refresh(a, constrained);
        self.excess = Excess::default();
        self.mask.clear();
        self.mask.extend_from_slice(constrained.unwrap_or(&[]));
        self.mask.resize(3 * a.nrows, false);
        self.age = 0;
        self.springs.clear();
        self.springs.extend_from_slice(springs);
    }

    /// Waits for a refresh in flight and keeps its hierarchy as the spare (a refresh on this
    /// thread from a newer matrix supersedes it). One in parts is finished first: a part done
    /// alone may leave the hierarchy's mask ahead of its prolongators, which the next refresh
    /// of that copy would take as fitted already.
    fn settle(&mut self) {
        if let Some(p) = self.pending.pending.take() {
            let (amg, a) = p.job.finish();
            (self.spare, self.spare_matrix) = (Some(amg), Some(a));
        }
    }

    /// Starts refreshing a copy of the hierarchy from `a` (this step's matrix) and
    /// `constrained`, on a worker thread or in parts, the first share now ([`in_parts`]); the
    /// hierarchy in use stays until [`Self::land`]. Nothing when a refresh is in flight
    /// already. The schedule counts from here.
    fn request(&mut self, a: &BlockCsr, constrained: Option<&[bool]>, req: &PrecondRequest<'_>, springs: &[u32]) {
        if self.pending.pending.is_some() {
            return;
        }
        let mut amg = self.spare.take().unwrap_or_else(|| self.amg.clone());
        let a = match self.spare_matrix.take() {
            Some(mut m) if m.row_ptr == a.row_ptr && m.cols == a.cols => {
                m.values.copy_from_slice(&a.values);
                m
            }
            _ => a.clone(),
        };
        let now = constrained.map(<[bool]>::to_vec);
        let mut mask = now.clone().unwrap_or_default();
        mask.resize(3 * a.nrows, false);
        let cancel = Cancel::default();
        let job = if in_parts(req.refresh_runner) {
            let parts = amg.refresh_parts();
            let mut job = Job::InParts(Box::new((amg, a, now, parts)));
            job.advance(1.0 / f64::from(req.refresh_lag.max(1) + 1));
            job
        } else {
            let dropped = std::sync::Arc::clone(&cancel.0);
            Job::Worker(std::thread::spawn(move || {
                refresh_pool().install(|| {
                    if !dropped.load(std::sync::atomic::Ordering::Relaxed) {
                        amg.refresh(&a, now.as_deref());
                    }
                });
                (amg, a)
            }))
        };
        self.pending.lost = false;
        self.pending.pending = Some(Pending {
            job,
            steps: 0,
            mask,
            removed: req.removed_elements,
            snapshot: req.elements.as_ref().map(Snapshot::of),
            springs: springs.to_vec(),
            _cancel: cancel,
        });
        self.age = 0;
    }
}

/// Block inverses or a multigrid hierarchy, and the mask of this step's solve.
#[derive(Clone, Debug, Default)]
pub(super) struct StepPreconditioner {
    block: BlockDiagonal,
    multigrid: Option<Kept>,
    use_multigrid: bool,
    /// This step's constraint mask (empty: none), for `P V P`.
    mask: Vec<bool>,
    /// The sliding and released nodes' correction around the cycle (empty: none).
    patch: SlidePatch,
    /// The DOFs the hierarchy holds constrained that are free this step.
    released: Vec<u32>,
    /// The patch's nodes (scratch of `set_patch`).
    patch_nodes: Vec<u32>,
    /// This step's sliding nodes, sorted.
    stiffened: Vec<u32>,
    /// Time spent in `apply` since the last [`Self::prepare`], ms.
    apply_ms: f64,
    /// What [`Self::prepare`] did for this step (a refresh of a stalled solve makes it
    /// `Refreshed`).
    rebuild: PrecondRebuild,
    /// Whether the hierarchy was set up or refreshed from this step's matrix (a refresh that
    /// landed from the worker is from an earlier step's: the stall rule still watches it).
    fresh: bool,
    /// The hierarchy was set up ahead of the first step ([`Self::prepare_ahead`]) and no step
    /// has used it yet: the [`fingerprint`] of the matrix it was set up from.
    ahead: Option<u64>,
}

impl StepPreconditioner {
    /// Prepares the preconditioner for this step's matrix `a` and mask (`None`: nothing
    /// constrained). Returns what was done and its time, ms.
    pub(super) fn prepare(
        &mut self,
        a: &BlockCsr,
        constrained: Option<&[bool]>,
        req: PrecondRequest<'_>,
    ) -> (PrecondRebuild, f64) {
        let t0 = Instant::now();
        self.apply_ms = 0.0;
        self.use_multigrid = req.kind == PreconditionerKind::Amg;
        self.rebuild = PrecondRebuild::Kept;
        if !self.use_multigrid {
            self.multigrid = None;
            self.block.update(req.kind, diagonal_blocks(a), constrained);
            return (PrecondRebuild::Kept, ms(t0));
        }
        // DOFs constrained now that the last step's mask left free: a capture's burst.
        // (An empty mask: the last step constrained nothing.)
        let was = |d: usize| self.mask.get(d).copied().unwrap_or(false);
        let burst = constrained.map_or(0, |c| (0..c.len()).filter(|&d| c[d] && !was(d)).count());
        self.mask.clear();
        self.mask.extend_from_slice(constrained.unwrap_or(&[]));
        self.stiffened.clear();
        self.stiffened.extend_from_slice(req.stiffened);
        self.stiffened.sort_unstable();
        self.stiffened.dedup();
        let mut fresh = false;
        // The first step, where the hierarchy was set up ahead of it: that step's own setup,
        // made earlier, where its matrix, mask, springs and removed elements are the ones it
        // was made for. Where not (the groups, the elements, the state or the coefficients
        // changed before the first step, or a static solve came first), it is dropped and set
        // up afresh below, as it would have been without the setup ahead.
        let first = if req.advance { self.ahead.take() } else { None };
        let own = match (first, &self.multigrid) {
            (Some(print), Some(k)) => {
                let own = !req.new_pattern
                    && k.settings == req.amg
                    && k.removed == req.removed_elements
                    && k.springs == self.stiffened
                    && same_mask(&k.mask, constrained)
                    && fingerprint(a) == print;
                if !own {
                    self.multigrid = None;
                }
                own
            }
            _ => false,
        };
        let rebuild = match &mut self.multigrid {
            Some(_) if own => {
                fresh = true;
                PrecondRebuild::Setup
            }
            Some(k) if !req.new_pattern && k.settings == req.amg => {
                let landed = req.advance && k.land(req.refresh_lag);
                // DOFs the hierarchy holds constrained that are free now (released), and free
                // in it that are constrained now (captured since).
                let (mut released, mut captured) = (0usize, 0usize);
                match constrained {
                    Some(c) => {
                        for (&held, &now) in k.mask.iter().zip(c) {
                            released += usize::from(held && !now);
                            captured += usize::from(now && !held);
                        }
                    }
                    None => released = k.mask.iter().filter(|&&m| m).count(),
                }
                if req.advance {
                    k.age += 1;
                }
                let scheduled = req.refresh_every > 0 && k.age >= req.refresh_every;
                // A burst refreshes at once: its solve would stall on the kept hierarchy first.
                let burst = burst as f64 > BURST_FRACTION * k.mask.len() as f64;
                let stale = (captured + released) as f64 > CAPTURED_FRACTION * k.mask.len() as f64 || burst;
                let removed = k.removed != req.removed_elements;
                // A copy of a preconditioner that had a refresh in flight asks for its own.
                let lost = k.pending.lost;
                if removed {
                    k.excess.note_fracture();
                }
                let wasteful = req.refresh_every == 0 && k.excess.due();
                let due = stale || scheduled || removed || lost || wasteful;
                // A refresh the policy asks for runs on the worker, unless the lag is zero (more
                // released DOFs than RELEASED_FRACTION refresh at once either way, and so do
                // removals the hierarchy cannot take out of itself for want of a snapshot: the
                // one a stalled solve's refresh left without).
                let untracked = removed && k.snapshot.is_none() && req.elements.is_some();
                let on_worker = req.refresh_lag > 0 && !untracked && !burst;
                // Released DOFs are left to the patch (set_patch) up to RELEASED_FRACTION of the
                // DOFs, where a refresh could go to the worker; they count towards `stale` as
                // captured ones do. More refresh at once.
                let patched =
                    released > 0 && req.refresh_lag > 0 && released as f64 <= RELEASED_FRACTION * k.mask.len() as f64;
                let released = released > 0 && !patched;
                // Elements removed: their contribution taken out of the kept hierarchy, where
                // nothing else refreshes it at once.
                let update = match (&k.snapshot, &req.elements) {
                    (Some(snap), Some(view))
                        if req.advance
                            && removed
                            && !released
                            && (on_worker || (!stale && !scheduled && !wasteful)) =>
                    {
                        let mut delta = Vec::new();
                        snap.removed(view, &mut delta);
                        Some((delta, view.active))
                    }
                    _ => None,
                };
                let rebuild = if let Some((delta, active)) = update {
                    k.amg.subtract(&delta);
                    if let Some(snap) = k.snapshot.as_mut() {
                        snap.active.copy_from_slice(active);
                    }
                    k.removed = req.removed_elements;
                    PrecondRebuild::Updated
                } else if released || (req.advance && due && !on_worker) {
                    fresh = true;
                    k.refresh_now(a, constrained, &self.stiffened);
                    k.removed = req.removed_elements;
                    k.baseline = None;
                    k.snapshot = req.elements.as_ref().map(Snapshot::of);
                    PrecondRebuild::Refreshed
                } else {
                    PrecondRebuild::Kept
                };
                let asked = stale || scheduled || lost || wasteful || (removed && rebuild == PrecondRebuild::Kept);
                if on_worker && req.advance && rebuild != PrecondRebuild::Refreshed && asked {
                    k.request(a, constrained, &req, &self.stiffened);
                }
                // A step where a refresh landed reports it (removals since it was asked for
                // may have been taken out of it too).
                if landed { PrecondRebuild::Refreshed } else { rebuild }
            }
            _ => {
                let mut mask = constrained.map_or_else(Vec::new, <[bool]>::to_vec);
                mask.resize(3 * a.nrows, false);
                self.multigrid = Some(Kept {
                    amg: Amg::new(a, req.rest, constrained, req.amg),
                    settings: req.amg,
                    mask,
                    removed: req.removed_elements,
                    age: 0,
                    baseline: None,
                    excess: Excess::default(),
                    snapshot: req.elements.as_ref().map(Snapshot::of),
                    springs: self.stiffened.clone(),
                    pending: InFlight::default(),
                    spare: None,
                    spare_matrix: None,
                });
                fresh = true;
                PrecondRebuild::Setup
            }
        };
        self.set_patch(a);
        if req.advance {
            self.rebuild = rebuild;
            self.fresh = fresh;
        }
        (rebuild, ms(t0))
    }

    /// Sets the multigrid hierarchy up for the first step's matrix `a` and mask, before that
    /// step (at scene load: [`super::Simulator::prepare_first_step`]). The first step then
    /// takes it as its own setup, reports it as such and costs no more than the others, where
    /// its matrix is the same (else it sets one up afresh, see [`Self::prepare`]); the results
    /// are the same to the bit either way. With `spare` (a scene that will likely refresh its
    /// hierarchy: contact, fracture) and refreshes on the worker (`amg_refresh_lag` above 0),
    /// the worker's copies of the hierarchy and the matrix are made now too, so that the first
    /// refresh asked for copies nothing on the step's thread: that copy's fresh pages took 18-24
    /// ms of the blunt dissection's step 43. Nothing where a hierarchy is kept already or the
    /// preconditioner is not multigrid. The time, ms.
    pub(super) fn prepare_ahead(
        &mut self,
        a: &BlockCsr,
        constrained: Option<&[bool]>,
        req: PrecondRequest<'_>,
        spare: bool,
    ) -> Option<f64> {
        if req.kind != PreconditionerKind::Amg || self.multigrid.is_some() {
            return None;
        }
        let t0 = Instant::now();
        self.prepare(a, constrained, PrecondRequest { advance: false, ..req });
        let k = self.multigrid.as_mut()?;
        if spare && req.refresh_lag > 0 {
            k.spare = Some(k.amg.clone());
            k.spare_matrix = Some(a.clone());
        }
        self.ahead = Some(fingerprint(a));
        Some(ms(t0))
    }

    /// Whether a multigrid hierarchy is kept.
    pub(super) fn has_hierarchy(&self) -> bool {
        self.multigrid.is_some()
    }

    /// The iterations a step's solve may run with a hierarchy kept from an earlier step before
    /// it counts as stalled: [`STALL_FACTOR`] times its baseline (the first solve's after the
    /// hierarchy's last setup or refresh, see [`Self::record`]), at least
    /// [`STALL_MIN_ITERATIONS`]; `None` where nothing is kept
    /// (block inverses, a hierarchy set up or refreshed for this step, no solve since) or the
    /// budget is not below `cap`. A hierarchy updated for removed elements is a kept one.
    ///
    /// A kept hierarchy is a stale preconditioner: on the 100k-node hemisphere press, when the
    /// blades stop and the contact nodes fall from 217 to 175, a kept one took 82-301
    /// iterations per step (up to 6.7 s), against about 10 before the stop; with the budget at
    /// most 83. Such a solve is refreshed from the step's matrix and goes on from where it is
    /// ([`Self::refresh_stalled`]).
    pub(super) fn stall_budget(&self, cap: usize) -> Option<usize> {
        let k = self.multigrid.as_ref().filter(|_| self.use_multigrid)?;
        if self.fresh {
            return None;
        }
        let budget = (STALL_FACTOR * k.baseline?).max(STALL_MIN_ITERATIONS);
        (budget < cap).then_some(budget)
    }

    /// Refreshes the kept hierarchy from `a` (this step's matrix, its mask `constrained`) for a
    /// stalled solve; returns the time, ms.
    pub(super) fn refresh_stalled(&mut self, a: &BlockCsr, constrained: Option<&[bool]>) -> f64 {
        let t0 = Instant::now();
        if let Some(k) = self.multigrid.as_mut() {
            if k.pending.pending.as_ref().is_some_and(|p| p.steps == 0) {
                // This step asked the worker for a refresh from this matrix already: that one.
                k.land_now();
            } else {
                k.refresh_now(a, constrained, &self.stiffened);
                // The step's elements are not at hand here: the next removal refreshes at once.
                k.snapshot = None;
            }
            k.baseline = None;
            self.rebuild = PrecondRebuild::Refreshed;
            self.fresh = true;
        }
        self.set_patch(a);
        ms(t0)
    }

    /// The correction's nodes for this step's matrix `a` ([`SlidePatch`]): the nodes sliding
    /// now; those whose spring the hierarchy's matrix carried but this step's does not
    /// (released from sliding since: the kept cycle holds them a thousand times too stiff, and
    /// left so they took 29-35 iterations a step on the blunt dissection until the next
    /// scheduled refresh, against 10-12 with a fresh hierarchy); and those with DOFs the
    /// hierarchy holds constrained that are free now (released since its refresh, where
    /// [`Self::prepare`] did not refresh for them), which the cycle is kept off.
    fn set_patch(&mut self, a: &BlockCsr) {
        let (springs, hmask) = self.multigrid.as_ref().map_or((&[][..], &[][..]), |k| (&k.springs[..], &k.mask[..]));
        let mask = &self.mask;
        let now = |d: usize| mask.get(d) == Some(&true);
        let fixed = |n: u32| (0..3).all(|c| now(3 * n as usize + c));
        let gone = |n: &u32| self.stiffened.binary_search(n).is_err() && !fixed(*n);
        self.released.clear();
        self.released.extend((0..hmask.len()).filter(|&d| hmask[d] && !now(d)).map(|d| d as u32));
        let nodes = &mut self.patch_nodes;
        nodes.clear();
        nodes.extend(self.stiffened.iter().chain(springs.iter().filter(|n| gone(n))).copied());
        let listed = nodes.len();
        // A released DOF's node, once (the DOFs are in order), unless listed already.
        for &d in &self.released {
            let n = d / 3;
            let known = self.stiffened.binary_search(&n).is_ok() || (springs.binary_search(&n).is_ok() && gone(&n));
            if !known && nodes[listed..].last() != Some(&n) {
                nodes.push(n);
            }
        }
        self.patch.set(a, mask, nodes, &self.released);
    }

    /// What this step did to the preconditioner, a stalled solve's refresh included.
    pub(super) fn rebuild(&self) -> PrecondRebuild {
        self.rebuild
    }

    /// Records the iterations of a step's solve (for a stalled one, with `stalled`, what its
    /// refresh's baseline is to be: see `step_pcg`): the first after a setup or refresh is the
    /// hierarchy's baseline, and the excess rule counts every solve but a stalled one
    /// ([`Excess`]).
    pub(super) fn record(&mut self, iterations: usize, stalled: bool) {
        if let Some(k) = self.multigrid.as_mut() {
            k.baseline.get_or_insert(iterations);
            if !stalled {
                k.excess.record(iterations);
            }
        }
    }

    /// Time spent applying since the last [`Self::prepare`], ms.
    pub(super) fn apply_ms(&self) -> f64 {
        self.apply_ms
    }
}

impl Preconditioner for StepPreconditioner {
    fn apply(&mut self, r: &[f64], z: &mut [f64]) -> f64 {
        let t0 = Instant::now();
        let rz = match (&mut self.multigrid, self.use_multigrid) {
            (Some(k), true) => {
                if self.patch.nodes().is_empty() {
                    // r vanishes on this step's constrained DOFs, so zeroing z there leaves r . z.
                    let rz = k.amg.apply(r, z);
                    for (z, &m) in z.iter_mut().zip(&self.mask) {
                        if m {
                            *z = 0.0;
                        }
                    }
                    rz
                } else {
                    self.patch.apply(&self.mask, r, z, |r1, z| {
                        k.amg.apply(r1, z);
                    })
                }
            }
            _ => self.block.apply(r, z),
        };
        self.apply_ms += ms(t0);
        rz
    }
}

fn diagonal_blocks(a: &BlockCsr) -> impl Iterator<Item = Block> + '_ {
    (0..a.nrows).map(move |i| a.find(i, i).map_or([0.0; 9], |k| a.values[k]))
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

#[cfg(test)]
mod tests {
    use super::*;

    fn recorded(iterations: &[usize]) -> Excess {
        let mut e = Excess::default();
        for &i in iterations {
            e.record(i);
        }
        e
    }

    #[test]
    fn the_excess_rule_waits_for_a_refresh_worth_of_iterations_and_a_quiet_step() {
        // Nothing recorded, or steady solves: never due.
        assert!(!Excess::default().due());
        assert!(!recorded(&[2; 500]).due());
        // 15 above the fewest (2) in all: not yet.
        assert!(!recorded(&[2, 8, 8, 5]).due());
        // 16: due, the last solve (3) being quiet (at most 2 * 2 + 1).
        assert!(recorded(&[2, 8, 8, 5, 3]).due());
        // A heavy last solve holds it back until a quiet one.
        let mut e = recorded(&[2, 20]);
        assert!(!e.due());
        e.record(6);
        assert!(!e.due());
        e.record(5);
        assert!(e.due());
        // The excess counts against the fewest so far: a first heavy solve is no waste.
        assert!(!recorded(&[20, 3, 3, 3]).due());
        // Solves of no iterations (nothing to solve) are left out: they would make every
        // later solve look heavy, and no later one quiet.
        assert!(!recorded(&[0, 0, 16, 8, 4, 2]).due());
        assert!(recorded(&[0, 2, 10, 10, 0, 2]).due());
        // After a fracture the sum alone decides.
        let mut e = recorded(&[2, 20]);
        assert!(!e.due());
        e.note_fracture();
        assert!(e.due());
        // A one-iteration scene that alternates 1 and 2 asks after 16 of the twos.
        let alternating: Vec<usize> = (0..40).map(|k| 1 + k % 2).collect();
        let first_due = (1..=alternating.len()).find(|&n| recorded(&alternating[..n]).due());
        assert_eq!(first_due, Some(32));
    }
}
