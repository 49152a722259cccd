//! The multigrid hierarchy of a scene's system (the blunt dissection's at step 20 unless named:
//! a built-in scene or a scenario source, and a step): per level the unknowns,
//! stored blocks of the operator and of the prolongator, and the time of one product with
//! each, against the finest matrix's product (what a V-cycle's cost is made of), with the cycle
//! in f64 and in f32; the setup's and a refresh's phases; and the strength threshold against
//! the iterations and time of a PCG solve to 1e-6 from zero.
//!
//! `cargo run --release -p fissure --example amg_levels [SCENE [STEP]]`

use std::time::Instant;

use fissure::backend::BackendKind;
use fissure::pipeline::ScenePipeline;
use fissure::solve::amg::{Amg, AmgSettings};

fn main() {
    let scene = std::env::args().nth(1).unwrap_or_else(|| "blunt-dissection".into());
    let steps: usize = std::env::args().nth(2).map_or(20, |s| s.parse().expect("a step number"));
    let spec = if scene.ends_with(".toml") {
        let mesher = |req: &fissure::scenario::SurfaceRequest| {
            Ok(fissure_preprocess::scenario::mesh_request(req, &fissure_preprocess::progress::NoProgress)?.into())
        };
        let tools = fissure::scenario::Tools { mesher: Some(&mesher), ..Default::default() };
        fissure::scenario::load_with_tools(std::path::Path::new(&scene), tools).expect("scenario loads").0
    } else {
        fissure::scenes::built_in(&scene, 1.0).expect("built-in").expect("scene builds")
    };
    let rest = spec.model.mesh.rest.clone();
    let (mut pipeline, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    println!("{scene} at step {steps}");
    for _ in 0..steps {
        pipeline.step().expect("step");
    }
    let (a, mask) = pipeline.backend().system_matrix().expect("CPU");
    // The strength threshold against the cost of a solve: PCG from zero to 1e-6 of a fixed
    // right-hand side on the step's system. (0.2 is left out: on the blunt dissection at step
    // 150 its first coarse level held 520,088 blocks, operator complexity 10.2, a 60 s setup.)
    let n = 3 * a.nrows;
    let rhs: Vec<f64> =
        (0..n).map(|i| if mask[i] { 0.0 } else { ((i * 104_729) % 2000) as f64 / 1000.0 - 1.0 }).collect();
    let op = fissure::solve::Projected { a, constrained: mask };
    for theta in [0.0, 0.02, 0.05, 0.1] {
        let settings = AmgSettings { strength_threshold: theta, ..Default::default() };
        let mut amg = Amg::new(a, &rest, Some(mask), settings);
        let mut x = vec![0.0; n];
        let cg = fissure::solve::CgSettings { rel_tol: 1e-6, max_iter: 500 };
        let t = Instant::now();
        let st = fissure::solve::pcg(&op, &mut amg, &rhs, &mut x, cg, 0.0, &mut fissure::solve::CgWorkspace::default());
        let solve_ms = t.elapsed().as_secs_f64() * 1e3;
        let levels: Vec<String> = amg.levels().iter().map(|l| format!("{}/{}", l.dofs, l.blocks)).collect();
        println!(
            "theta {theta}: operator complexity {:.2}, levels (dofs/blocks) {}, setup {:.1} ms, PCG to 1e-6 from zero {} iterations in {solve_ms:.1} ms",
            amg.operator_complexity(),
            levels.join(" "),
            amg.setup_times().total_ms(),
            st.iterations
        );
    }
    for (aggressive, single) in [(0, false), (0, true), (1, false), (1, true)] {
        let settings = AmgSettings { aggressive_levels: aggressive, single_precision: single, ..Default::default() };
        let mut amg = Amg::new(a, &rest, Some(mask), settings);
        println!(
            "aggressive levels {aggressive}, {}: operator complexity {:.2}",
            if single { "f32 cycle" } else { "f64 cycle" },
            amg.operator_complexity()
        );
        for (l, info) in amg.levels().iter().enumerate() {
            println!(
                "  level {l}: {} dofs, {} operator blocks, {} prolongator blocks",
                info.dofs, info.blocks, info.prolongator_blocks
            );
        }
        let n = 3 * a.nrows;
        let r: Vec<f64> =
            (0..n).map(|i| if mask[i] { 0.0 } else { ((i * 7919) % 1000) as f64 / 1000.0 - 0.5 }).collect();
        let mut z = vec![0.0; n];
        let mut t_v = Vec::new();
        let mut t_a = Vec::new();
        for _ in 0..50 {
            let t = Instant::now();
            amg.vcycle(&r, &mut z);
            t_v.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            a.spmv(&r, &mut z);
            t_a.push(t.elapsed().as_secs_f64() * 1e3);
        }
        t_v.sort_by(f64::total_cmp);
        t_a.sort_by(f64::total_cmp);
        println!("  V-cycle {:.3} ms, finest SpMV {:.3} ms (medians of 50)", t_v[25], t_a[25]);
        println!("  setup: {}", phases(&amg.setup_times()));
        let mut t_r = Vec::new();
        let mut last = amg.setup_times();
        for _ in 0..9 {
            let t = Instant::now();
            amg.refresh(a, Some(mask));
            t_r.push(t.elapsed().as_secs_f64() * 1e3);
            last = amg.setup_times();
        }
        t_r.sort_by(f64::total_cmp);
        println!("  refresh {:.2} ms (median of 9); the last: {}", t_r[4], phases(&last));
    }
}

/// A setup's or refresh's phases, ms.
fn phases(t: &fissure::solve::amg::SetupTimes) -> String {
    format!(
        "copy {:.2}, aggregation {:.2}, tentative {:.2}, symbolic {:.2}, smoother {:.2}, galerkin {:.2}, coarse {:.2}, rounding {:.2} (total {:.2} ms)",
        t.copy_ms,
        t.aggregation_ms,
        t.tentative_ms,
        t.symbolic_ms,
        t.smoother_ms,
        t.galerkin_ms,
        t.coarse_ms,
        t.rounding_ms,
        t.total_ms()
    )
}
