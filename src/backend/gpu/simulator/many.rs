//! The haptics' extra solves on the GPU: the last step's system for several right-hand sides.

use super::{GpuSimulator, remaining_iterations};
use crate::backend::gpu::GpuError;
use crate::backend::gpu::layout::{GpuCgScalars, GpuParams};
use crate::solve::CgStats;

/// Restarts of a [`GpuSimulator::solve_many`] solve from its true residual when the recursive
/// one ran below the tolerance without it (f32 drift; the CPU's PCG does the same).
const MAX_SOLVE_RESTARTS: usize = 3;

impl GpuSimulator {
    /// Solves the last step's system `A x = b` for each right-hand side of `rhs` (flat, `3 n`
    /// each), with the matrix, constraint mask and preconditioner the step left on the device:
    /// the answer is `A_ff^-1 b_f` on the free DOFs, zero on the prescribed ones, from `guess`
    /// (one per right-hand side; zero without), to `rel_tol` (`None`: the step's) in the true
    /// residual `|P (b - A x)| / |P b|`, recomputed after the loop as the step's is. What the
    /// instruments' condensed stiffnesses need (`haptics::condensed_stiffness`). The step's
    /// scratch vectors are reused (its answer was already applied): nothing is created.
    pub fn solve_many(
        &mut self,
        rhs: &[Vec<f64>],
        rel_tol: Option<f64>,
        guess: Option<&[Vec<f64>]>,
    ) -> Result<Vec<(Vec<f64>, CgStats)>, GpuError> {
        let n3 = 3 * self.model.num_nodes();
        if let Some(b) = rhs.iter().find(|b| b.len() != n3) {
            return Err(GpuError::Readback(format!("a right-hand side of {} values for {n3} DOFs", b.len())));
        }
        let tol = rel_tol.unwrap_or(self.settings.rel_tol);
        // No absolute floor: the stopping rule is relative to each right-hand side's own size.
        let params = GpuParams { rel_tol: tol as f32, abs_tol: 0.0, ..self.params };
        self.upload(&self.bufs.params, 0, bytemuck::bytes_of(&params));
        let (p, precond) = (&self.passes, self.precond());
        let mut start = vec![&p.bnorm, &p.reduce_bnorm];
        start.extend(p.start());
        start.extend(&precond);
        start.extend([&p.reduce_init, &p.update_p]);
        let end = [&p.r0, &p.true_rr, &p.reduce_bnorm];
        let (check, max_iter) = (self.settings.gpu_check_every.max(1) as usize, self.settings.max_iter);
        let legacy = self.settings.gpu_legacy_transfers;
        let mut iterations = Vec::with_capacity(rhs.len());
        let scalars_len = std::mem::size_of::<GpuCgScalars>() as u64;
        let masked = |v: &[f64]| -> Vec<f32> {
            v.iter().zip(&self.mask).map(|(&x, &m)| if m != 0 { 0.0 } else { x as f32 }).collect()
        };
        let mut out = Vec::with_capacity(rhs.len());
        for (k, b) in rhs.iter().enumerate() {
            let b = masked(b);
            if b.iter().all(|&v| v == 0.0) {
                // `A x = 0`: zero, whatever the guess.
                out.push((vec![0.0; n3], CgStats { converged: true, ..CgStats::default() }));
                iterations.push(0);
                continue;
            }
            self.upload(&self.bufs.b_red, 0, bytemuck::cast_slice(&b));
            let x0 = match guess.and_then(|g| g.get(k)).filter(|g| g.len() == n3) {
                Some(g) => masked(g),
                None => vec![0.0; n3],
            };
            self.upload(&self.bufs.sol, 0, bytemuck::cast_slice(&x0));
            let read_scalars = |sim: &Self, extra: u64| -> Result<(GpuCgScalars, Vec<u8>), GpuError> {
                let bytes = sim.read(&[(&sim.bufs.scalars, scalars_len), (&sim.bufs.sol, extra)])?;
                Ok((bytemuck::pod_read_unaligned(&bytes[..scalars_len as usize]), bytes))
            };
            // PCG, then the true residual; restarted from it (at most MAX_SOLVE_RESTARTS times)
            // when the recursive residual ran below the tolerance without the true one.
            let mut stats = CgStats::default();
            let mut bytes;
            // As in the step: the first check with the start, after as many iterations as this
            // right-hand side took last time (the haptics solve the same columns every step),
            // then as the convergence rate predicts.
            let first = if legacy { 0 } else { self.many_iterations.get(k).copied().unwrap_or(0).min(max_iter) };
            loop {
                self.clear_done();
                let mut passes = start.to_vec();
                if stats.restarts == 0 && first > 0 {
                    passes.extend(p.cg_batch(&precond, first as u32));
                }
                self.submit(&passes);
                let (mut sc, _) = read_scalars(self, 0)?;
                let bnorm = f64::from(sc.bnorm2).sqrt();
                if stats.restarts == 0 {
                    stats.initial_rel_residual = if bnorm == 0.0 { 0.0 } else { f64::from(sc.rr0).sqrt() / bnorm };
                }
                let mut batches = 0;
                while sc.done == 0 && stats.iterations + (sc.iterations as usize) < max_iter {
                    let ran = stats.iterations + sc.iterations as usize;
                    let next = if legacy {
                        check
                    } else {
                        remaining_iterations(&sc, &params).min(sc.iterations as usize).min(max_iter - ran).max(check)
                    };
                    self.submit(&p.cg_batch(&precond, next as u32));
                    sc = read_scalars(self, 0)?.0;
                    batches += 1;
                    if batches > max_iter {
                        break;
                    }
                }
                stats.iterations += sc.iterations as usize;
                stats.breakdown |= sc.breakdown != 0;
                self.submit(&end);
                let after;
                (after, bytes) = read_scalars(self, 4 * n3 as u64)?;
                let true_abs = f64::from(after.bnorm2).sqrt();
                stats.rel_residual = if bnorm == 0.0 && true_abs.is_finite() { 0.0 } else { true_abs / bnorm };
                stats.converged = !stats.breakdown && stats.rel_residual <= tol;
                let again = !stats.converged
                    && !stats.breakdown
                    && stats.rel_residual.is_finite()
                    && stats.iterations < self.settings.max_iter
                    && stats.restarts < MAX_SOLVE_RESTARTS;
                if !again {
                    break;
                }
                stats.restarts += 1;
            }
            let x: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes[scalars_len as usize..scalars_len as usize + 4 * n3]);
            let x = x.iter().zip(&self.mask).map(|(&v, &m)| if m != 0 { 0.0 } else { f64::from(v) }).collect();
            iterations.push(stats.iterations);
            out.push((x, stats));
        }
        self.upload(&self.bufs.params, 0, bytemuck::bytes_of(&self.params));
        self.many_iterations = iterations;
        Ok(out)
    }
}
