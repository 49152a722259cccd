//! Small statistics helpers for the benchmarks.

/// Median of `v` (NaN for an empty slice): the core's [`fissure::report::median_of`].
pub fn median(v: &[f64]) -> f64 {
    fissure::report::median_of(v).unwrap_or(f64::NAN)
}

/// Memory bandwidth by a STREAM-like triad `a = b + s c` over arrays larger than the caches
/// (3 x 256 MiB; this machine reports a 300 MiB L3), best of `reps`, in bytes per second
/// (24 bytes per element counted, as STREAM does).
pub fn triad_bandwidth(threads: usize, reps: usize) -> f64 {
    use rayon::prelude::*;
    let n = 32 << 20;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool");
    pool.install(|| {
        let mut a = vec![0.0f64; n];
        let b = vec![1.0f64; n];
        let c = vec![2.0f64; n];
        let chunk = n / threads.max(1) / 4;
        let mut best = f64::INFINITY;
        for r in 0..reps {
            let s = 0.5 + r as f64;
            let t = std::time::Instant::now();
            a.par_chunks_mut(chunk.max(4096))
                .zip(b.par_chunks(chunk.max(4096)).zip(c.par_chunks(chunk.max(4096))))
                .for_each(|(a, (b, c))| {
                    for i in 0..a.len() {
                        a[i] = b[i] + s * c[i];
                    }
                });
            best = best.min(t.elapsed().as_secs_f64());
            std::hint::black_box(&a);
        }
        24.0 * n as f64 / best
    })
}
