//! Cost of one warm-started rotation extraction (ns), and the Jacobi sweeps it needs, on
//! slowly changing deformation gradients (a small perturbation per call, as between steps).
use fissure::element::rotation;
use nalgebra::Matrix3;

fn main() {
    let n = 20_000;
    let fs: Vec<Matrix3<f64>> = (0..n)
        .map(|i| {
            let t = i as f64 * 0.37;
            Matrix3::new(
                1.0 + 0.1 * t.sin(),
                0.05 * t.cos(),
                0.02,
                -0.03,
                0.95,
                0.1 * (2.0 * t).sin(),
                0.01,
                0.02 * t.cos(),
                1.05,
            )
        })
        .collect();
    let mut frames = vec![Matrix3::identity(); n];
    let mut total_sweeps = 0u64;
    let mut acc = 0.0;
    let reps = 50;
    let t0 = std::time::Instant::now();
    for r in 0..reps {
        let d = 1e-3 * r as f64;
        for (f, fr) in fs.iter().zip(frames.iter_mut()) {
            let g = f + Matrix3::new(d, 0.0, 0.0, 0.0, 0.0, d, 0.0, -d, 0.0);
            let (rot, s) = rotation(&g, fr);
            total_sweeps += s as u64;
            acc += rot[(0, 1)];
        }
    }
    let ns = t0.elapsed().as_secs_f64() * 1e9 / (n * reps) as f64;
    println!(
        "Jacobi SVD, warm V: {ns:.1} ns per rotation, {:.2} sweeps on average (checksum {acc:.3})",
        total_sweeps as f64 / (n * reps) as f64
    );
    let mut quats = vec![[1.0, 0.0, 0.0, 0.0]; n];
    let (mut iters, mut fallbacks, mut acc2) = (0u64, 0u64, 0.0);
    let t0 = std::time::Instant::now();
    for r in 0..reps {
        let d = 1e-3 * r as f64;
        for (f, q) in fs.iter().zip(quats.iter_mut()) {
            let g = f + Matrix3::new(d, 0.0, 0.0, 0.0, 0.0, d, 0.0, -d, 0.0);
            let (rot, it) = fissure::element::rotation_warm(&g, q);
            if it == u32::MAX {
                fallbacks += 1
            } else {
                iters += it as u64
            }
            acc2 += rot[(0, 1)];
        }
    }
    let ns = t0.elapsed().as_secs_f64() * 1e9 / (n * reps) as f64;
    println!(
        "Newton, warm R: {ns:.1} ns per rotation, {:.2} iterations on average, {fallbacks} fallbacks (checksum {acc2:.3})",
        iters as f64 / (n * reps) as f64
    );
}
