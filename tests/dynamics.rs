//! Dynamics: a released block oscillates and comes to rest with energy never growing; a stiff
//! and extreme matrix (E, nu, dt) stays finite with bounded energy and honest convergence
//! flags; large compression, a half twist and inverted starting elements stay finite (and the
//! inversion recovers); a NaN is refused without touching the state; CG capped far below
//! convergence does not feed its error back through the extrapolated warm start.

mod common;

use common::{material, max_abs, norm3, plane, pushed_box, settings};
use fissure::element::deformation_gradient;
use fissure::mesh::generate::cube;
use fissure::step::StepError;
use fissure::{ConstraintGroup, Model, Motion, Simulator, State, StepReport};

/// A step the CPU's residual floor stopped above the tolerance is at most this fraction of its
/// largest node motion off a tol-1e-12 solve of the same step.
const FLOOR_STEP_TOL: f64 = 1e-3;

fn all_finite(state: &State) -> bool {
    state.x.iter().chain(&state.v).all(|v| v.is_finite()) && state.clock.time_s.is_finite()
}

fn report_finite(r: &StepReport) -> bool {
    r.non_finite == 0
        && r.max_displacement_m.is_finite()
        && r.cg.rel_residual.is_finite()
        && r.reactions.iter().all(|g| g.force_n.iter().chain(&g.torque_n_m).all(|v| v.is_finite()))
}

/// Elements with `det F <= 0` at `x`, counted independently of the step.
fn inverted_count(sim: &Simulator, x: &[f64]) -> usize {
    sim.model
        .mesh
        .tets
        .iter()
        .enumerate()
        .filter(|(e, tet)| {
            let xe = tet.map(|n| common::node3(x, n as usize));
            deformation_gradient(&xe, &sim.model.elements.grads[*e]).determinant() <= 0.0
        })
        .count()
}

#[test]
fn released_block_oscillates_then_comes_to_rest() {
    let (w, h) = (0.02, 0.03);
    let compression = 0.05;
    let mut s = settings(1e-3, 1e-12, 5000);
    let mut sim = pushed_box(
        [4, 4, 6],
        [w, w, h],
        material(1000.0, 0.4),
        Motion::Translate { velocity_m_per_s: [0.0, 0.0, -compression * h] },
        s,
    );
    let mut compressed = sim.rest_state();
    compressed.clock.time_s = 1.0;
    let r = sim.solve_static(&mut compressed, 30, 1e-12).expect("static compression");
    assert!(r.cg.converged);
    compressed.clock.time_s = 0.0;
    let probe = sim.model.mesh.nearest_node([w / 2.0, w / 2.0, h]) as usize;
    let z0 = sim.model.mesh.rest[probe][2];
    let u0 = compressed.x[3 * probe + 2] - z0;
    // The plate's force lies between the uniaxial-stress and uniaxial-strain answers, E A eps and
    // M A eps with the constrained modulus M = E (1 - nu) / ((1 + nu)(1 - 2 nu)): the clamped
    // faces restrain the lateral expansion partly.
    let (e, nu, area) = (1000.0, 0.4, w * w);
    let m = e * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu));
    let f_top = common::reaction(&r, "top")[2];
    assert!(
        f_top > e * area * compression && f_top < m * area * compression,
        "plate force {f_top:e} N outside [{:e}, {:e}]",
        e * area * compression,
        m * area * compression
    );
    // Release the top.
    sim.groups.retain(|g| g.name != "top");
    assert_eq!(sim.groups.len(), 1);
    let e0 = sim.energy(&compressed);
    assert!(e0.kinetic_j == 0.0 && e0.elastic_j > 0.0);

    // Undamped: the top overshoots past the rest position (the equilibrium without load).
    s.rayleigh_mass = 0.0;
    s.rayleigh_stiffness = 0.0;
    sim.settings = s;
    let mut state = compressed.clone();
    let (mut u_max, mut crossings, mut prev) = (f64::NEG_INFINITY, 0, u0);
    for _ in 0..400 {
        let r = sim.step(&mut state).expect("undamped step");
        assert!(r.cg.converged && all_finite(&state));
        let u = state.x[3 * probe + 2] - z0;
        u_max = u_max.max(u);
        if (u > 0.0) != (prev > 0.0) {
            crossings += 1;
        }
        prev = u;
    }
    println!(
        "released block, undamped, dt 1 ms, 400 steps: initial top displacement {u0:.4e} m, \
         largest overshoot above rest {u_max:.4e} m ({:.1} % of the initial), {crossings} crossings of the rest position",
        100.0 * u_max / u0.abs()
    );
    assert!(u_max > 0.2 * u0.abs(), "no overshoot: largest {u_max:e} vs initial {u0:e}");
    assert!(crossings >= 2, "{crossings} crossings");

    // Damped (default Rayleigh coefficients): total energy never grows and decays to rest.
    sim.settings = settings(2e-3, 1e-12, 5000);
    assert_eq!((sim.settings.rayleigh_mass, sim.settings.rayleigh_stiffness), (0.1, 0.01));
    let mut state = compressed.clone();
    let total0 = e0.kinetic_j + e0.elastic_j;
    let (mut prev_total, mut worst_growth, mut ke_peak, mut ke_last) = (total0, f64::NEG_INFINITY, 0.0f64, 0.0);
    let steps = 1000;
    for i in 0..steps {
        let r = sim.step(&mut state).expect("damped step");
        assert!(r.cg.converged && all_finite(&state), "step {i}: {:?}", r.cg);
        let e = sim.energy(&state);
        let total = e.kinetic_j + e.elastic_j;
        worst_growth = worst_growth.max((total - prev_total) / total0);
        assert!(total <= prev_total + 1e-9 * total0, "step {i}: energy grew from {prev_total:e} to {total:e} J");
        prev_total = total;
        ke_peak = ke_peak.max(e.kinetic_j);
        ke_last = e.kinetic_j;
    }
    println!(
        "released block, damped (alpha 0.1, beta 0.01), dt 2 ms, {steps} steps: initial energy {total0:.4e} J, \
         largest step-to-step change {worst_growth:+.3e} (relative to initial), final total {prev_total:.3e} J; \
         kinetic peak {ke_peak:.4e} J, final {ke_last:.3e} J (ratio {:.3e})",
        ke_last / ke_peak
    );
    assert!(ke_peak > 0.0);
    assert!(ke_last < 1e-6 * ke_peak, "still moving: kinetic {ke_last:e} vs peak {ke_peak:e}");
}

#[test]
fn stiff_and_extreme_parameters_stay_finite_with_bounded_energy() {
    let (n, side) = (5, 0.04);
    let speed = 0.005;
    let (tol, cap) = (1e-6, 500);
    let steps = 20;
    let mut total_unconverged = 0;
    let mut worst_ratio = 0.0f64;
    // Steps the residual floor stopped above the tolerance, and their worst distance from a
    // tol-1e-12 solve relative to the step's largest motion.
    let (mut floor_steps, mut floor_worst) = (0, 0.0f64);
    println!("E [Pa]    nu     dt [ms] | unconverged  max CG its  worst rel_residual | final energy / work");
    for e_pa in [10.0, 1e3, 1e6] {
        for nu in [0.3, 0.45, 0.49, 0.499] {
            for dt in [1e-3, 20e-3, 100e-3] {
                let mut sim = pushed_box(
                    [n; 3],
                    [side; 3],
                    material(e_pa, nu),
                    Motion::Translate { velocity_m_per_s: [0.0, 0.0, -speed] },
                    settings(dt, tol, cap),
                );
                let mut state = sim.rest_state();
                let mut exact = pushed_box(
                    [n; 3],
                    [side; 3],
                    material(e_pa, nu),
                    Motion::Translate { velocity_m_per_s: [0.0, 0.0, -speed] },
                    settings(dt, 1e-12, 20_000),
                );
                let (mut unconverged, mut max_its, mut worst_res) = (0, 0, 0.0f64);
                let mut work = 0.0;
                let mut ratio: f64 = 0.0;
                for i in 0..steps {
                    let before = state.clone();
                    let r = sim.step(&mut state).unwrap_or_else(|e| panic!("E {e_pa} nu {nu} dt {dt} step {i}: {e}"));
                    assert!(all_finite(&state) && report_finite(&r), "E {e_pa} nu {nu} dt {dt} step {i}: not finite");
                    // The report's convergence flag is honest: above the tolerance only where
                    // the residual floor stopped the solve, which says so; and such a step is
                    // where a tol-1e-12 solve of it is.
                    if r.cg.rel_residual > tol {
                        assert!(!r.cg.converged || r.cg.floor_limited, "step {i}: {:?} flagged converged", r.cg);
                    }
                    if r.cg.floor_limited {
                        // The same step from the same state by a tol-1e-12 simulator of the
                        // same scene (its own warm start: only the answer counts at 1e-12).
                        let mut reference = before;
                        let start = reference.x.clone();
                        exact.step(&mut reference).expect("the tol-1e-12 step");
                        let apart =
                            |a: &[f64], b: &[f64]| a.iter().zip(b).fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
                        let (moved, off) = (apart(&reference.x, &start), apart(&state.x, &reference.x));
                        floor_worst = floor_worst.max(off / moved.max(1e-300));
                        floor_steps += 1;
                        assert!(
                            off <= FLOOR_STEP_TOL * moved,
                            "E {e_pa} nu {nu} dt {dt} step {i}: the floor stopped the solve {off:e} m off a tol-1e-12 solve of the step (which moves {moved:e} m)"
                        );
                    }
                    if r.cg.converged && !r.cg.floor_limited {
                        assert!(r.cg.rel_residual <= tol, "{:?}", r.cg);
                    } else if !r.cg.converged {
                        assert!(
                            r.cg.iterations == cap || r.cg.breakdown,
                            "stopped early without converging: {:?}",
                            r.cg
                        );
                        unconverged += 1;
                    }
                    assert!(r.cg.iterations <= cap);
                    max_its = max_its.max(r.cg.iterations);
                    worst_res = worst_res.max(r.cg.rel_residual);
                    // Work done on the tissue by the top plate this step: the plate moves by
                    // (0, 0, -speed dt) and the tissue pushes on it with the reaction.
                    let f_top = common::reaction(&r, "top");
                    work += f_top[2] * speed * dt;
                    let en = sim.energy(&state);
                    let total = en.kinetic_j + en.elastic_j;
                    assert!(total.is_finite() && total >= 0.0);
                    // What the scheme guarantees: implicit Euler dissipates, so the energy is at
                    // most the work done on the tissue (multiply the step's equation by
                    // v_{n+1}: E_{n+1} - E_n = W_n - dt v C v - |dv|_M^2 / 2 - |dx|_K^2 / 2),
                    // up to the CG tolerance on that work and a rounding floor. (Until issue 14
                    // this allowed twice the work.)
                    let floor = 1e-12 * e_pa * side.powi(3);
                    assert!(
                        total <= work.max(0.0) * (1.0 + 10.0 * tol) + floor,
                        "E {e_pa} nu {nu} dt {dt} step {i}: energy {total:e} J exceeds the work {work:e} J"
                    );
                    ratio = total / work;
                    worst_ratio = worst_ratio.max(ratio);
                }
                total_unconverged += unconverged;
                println!(
                    "{e_pa:<9.0e} {nu:<6} {:<7.0} | {unconverged:>5}/{steps}  {max_its:>9}  {worst_res:>18.3e} | {ratio:.4}",
                    dt * 1e3
                );
            }
        }
    }
    println!(
        "stiff matrix: {total_unconverged} unconverged steps in total (CG cap {cap}, tol {tol:e}); largest energy / work over every step {worst_ratio:.6}"
    );
    // 75 free nodes, 225 DOFs: CG meets the tolerance within the cap (above the DOF count) in
    // every case, nu = 0.499 included.
    assert_eq!(total_unconverged, 0, "unconverged steps with a cap above the number of free DOFs");
    println!(
        "{floor_steps} steps stopped by the residual floor above the tolerance, at most {floor_worst:.3e} of their motion off a tol-1e-12 solve"
    );

    // With a cap too small for the stiffest case, unconverged steps must be reported as such
    // (and still be finite): the flag is checked where it matters.
    let tight = 5;
    let mut sim = pushed_box(
        [n; 3],
        [side; 3],
        material(1e6, 0.499),
        Motion::Translate { velocity_m_per_s: [0.0, 0.0, -speed] },
        settings(0.1, tol, tight),
    );
    let mut state = sim.rest_state();
    let mut flagged = 0;
    let mut worst_res: f64 = 0.0;
    for i in 0..steps {
        let r = sim.step(&mut state).expect("capped step");
        assert!(all_finite(&state) && report_finite(&r), "capped step {i}");
        assert!(r.cg.iterations <= tight);
        assert_eq!(r.cg.converged, r.cg.rel_residual <= tol, "step {i}: flag disagrees with the residual: {:?}", r.cg);
        flagged += usize::from(!r.cg.converged);
        worst_res = worst_res.max(r.cg.rel_residual);
    }
    println!(
        "stiff matrix, E 1e6 nu 0.499 dt 100 ms with CG cap {tight}: {flagged}/{steps} steps flagged unconverged, worst rel_residual {worst_res:.3e}"
    );
    assert!(flagged > 0, "a cap of {tight} iterations converged every step");
}

#[test]
fn half_height_compression_stays_finite() {
    let (n, side) = (5, 0.04);
    let (dt, steps) = (0.02, 25);
    let speed = 0.5 * side / (steps as f64 * dt);
    let mut sim = pushed_box(
        [n; 3],
        [side; 3],
        material(1000.0, 0.4),
        Motion::Translate { velocity_m_per_s: [0.0, 0.0, -speed] },
        settings(dt, 1e-6, 500),
    );
    let mut state = sim.rest_state();
    let (mut max_inv, mut unconverged, mut max_its) = (0, 0, 0);
    let mut work = 0.0;
    for i in 0..steps {
        let r = sim.step(&mut state).expect("step");
        assert!(all_finite(&state) && report_finite(&r), "step {i} not finite");
        max_inv = max_inv.max(r.inverted_elements);
        unconverged += usize::from(!r.cg.converged);
        max_its = max_its.max(r.cg.iterations);
        // The plate moves down by speed dt; the tissue pushes it up.
        work += common::reaction(&r, "top")[2] * speed * dt;
    }
    let top = plane(&sim.model.mesh, 2, side);
    let z_top = state.x[3 * top[0] as usize + 2];
    let height = z_top / side;
    let en = sim.energy(&state);
    println!(
        "50 % compression in {steps} steps: final top height {height:.4} of the rest height, \
         energy {:.4e} J, max inverted elements {max_inv}, {unconverged} unconverged steps, max CG its {max_its}, \
         inverted at the end (independent count) {}",
        en.elastic_j + en.kinetic_j,
        inverted_count(&sim, &state.x)
    );
    assert_eq!(unconverged, 0, "225 free DOFs, cap 500");
    // Energy balance: what the plate did on the tissue, less what damping took, is there.
    let energy = en.elastic_j + en.kinetic_j;
    assert!(energy > 0.0 && energy <= work, "energy {energy:e} J against the plate's work {work:e} J");
    // The interior stays between the plates.
    for i in 0..sim.model.num_nodes() {
        let z = state.x[3 * i + 2];
        assert!(z > -0.01 * side && z < z_top + 0.01 * side, "node {i} left the slab: z {z}");
    }
}

#[test]
fn half_twist_of_the_top_face_stays_finite() {
    let (n, side) = (5, 0.04);
    let (dt, steps) = (0.02, 40);
    let rate = std::f64::consts::PI / (steps as f64 * dt);
    let centre = [side / 2.0, side / 2.0, side];
    let mut sim = pushed_box(
        [n; 3],
        [side; 3],
        material(1000.0, 0.4),
        Motion::Rotate { centre_m: centre, axis: [0.0, 0.0, 1.0], rate_rad_per_s: rate },
        settings(dt, 1e-6, 500),
    );
    let mut state = sim.rest_state();
    let (mut max_inv, mut unconverged) = (0, 0);
    let mut last = StepReport::default();
    let mut first_torque = 0.0;
    for i in 0..steps {
        let r = sim.step(&mut state).expect("step");
        assert!(all_finite(&state) && report_finite(&r), "step {i} not finite");
        max_inv = max_inv.max(r.inverted_elements);
        unconverged += usize::from(!r.cg.converged);
        if i == 0 {
            first_torque = r.reactions[1].torque_n_m[2];
        }
        last = r;
    }
    // Held statically at the first step's twist (pi/40), the torque the tissue puts on the
    // plate opposes the twist, near the torsion of a square bar, G J theta / L with
    // J = 0.1406 a^4 (within a factor of two: the clamped faces restrain warping on a bar as
    // short as it is wide, and a coarse mesh is stiffer).
    let mut held = sim.rest_state();
    held.clock.time_s = dt;
    let r = sim.solve_static(&mut held, 20, 1e-10).expect("static twist");
    let torque = r.reactions[1].torque_n_m[2];
    let g = 1000.0 / (2.0 * 1.4);
    let elastic = g * 0.1406 * side.powi(4) * (rate * dt) / side;
    println!(
        "static twist of pi/40: torque {torque:+.4e} N m, G J theta / L {elastic:.4e} N m (first dynamic step {first_torque:+.4e})"
    );
    assert!(torque < 0.0, "the tissue resists the twist: {torque:e}");
    assert!((0.5 * elastic..2.0 * elastic).contains(&torque.abs()), "torque {torque:e} against {elastic:e}");
    assert_eq!(unconverged, 0, "225 free DOFs, cap 500");
    // The top corner (side, side, side) ends opposite its start: (0, 0, side).
    let corner = sim.model.mesh.nearest_node([side, side, side]) as usize;
    let p = common::node3(&state.x, corner);
    let d = norm3([p[0], p[1], p[2] - side]);
    let top = common::reaction(&last, "top");
    println!(
        "half twist in {steps} steps: top corner ends {d:.3e} m from (0, 0, side); max inverted elements {max_inv}, \
         {unconverged} unconverged steps; final top reaction {top:?} N, torque {:.4e} N m",
        last.reactions[1].torque_n_m[2]
    );
}

#[test]
fn inverted_start_recovers() {
    let (n, side) = (5, 0.04);
    let h = side / (n - 1) as f64;
    let id = |i: usize, j: usize, k: usize| i + n * (j + n * k);
    // Interior nodes pushed through the far side of their neighbourhood.
    let pushed_through = vec![
        (id(2, 2, 2), [1.6 * h, 0.0, 0.0]),
        (id(1, 1, 1), [0.0, 0.0, -1.5 * h]),
        (id(3, 1, 3), [0.0, 1.7 * h, 0.0]),
    ];
    // The eight corners of one interior cell collapsed onto its centre: exactly singular
    // (det F = 0) elements.
    let collapsed = [0, 1]
        .into_iter()
        .flat_map(|a| [0, 1].into_iter().flat_map(move |b| [0, 1].map(|c| (a, b, c))))
        .map(|(a, b, c)| {
            let d = |o: usize| if o == 0 { 0.5 * h } else { -0.5 * h };
            (id(1 + a, 1 + b, 1 + c), [d(a), d(b), d(c)])
        })
        .collect();
    // The interior nodes of one layer lifted past the next layer (a whole band inverted).
    let lifted_layer = (1..n - 1)
        .flat_map(|i| (1..n - 1).map(move |j| (i, j)))
        .map(|(i, j)| (id(i, j, 2), [0.0, 0.0, 1.5 * h]))
        .collect();
    for (label, moves) in
        [("pushed through", pushed_through), ("collapsed cell", collapsed), ("lifted layer", lifted_layer)]
    {
        let model = Model::new(cube(n, side), vec![material(1000.0, 0.4)]).expect("model");
        let base = plane(&model.mesh, 2, 0.0);
        let mut sim =
            Simulator::new(model, vec![ConstraintGroup::new("base", base, Motion::Fixed)], settings(0.02, 1e-8, 1000))
                .expect("simulator");
        let mut state = sim.rest_state();
        for (node, d) in &moves {
            for (x, dk) in state.x[3 * node..3 * node + 3].iter_mut().zip(d) {
                *x += dk;
            }
        }
        let inverted_at_start = inverted_count(&sim, &state.x);
        let mut reports = Vec::new();
        for i in 0..150 {
            let r = sim.step(&mut state).expect("step");
            assert!(all_finite(&state) && report_finite(&r), "{label}: step {i} not finite");
            reports.push(r);
        }
        let counts: Vec<usize> = reports.iter().map(|r| r.inverted_elements).collect();
        let first_zero = counts.iter().position(|&c| c == 0);
        let inverted_at_end = inverted_count(&sim, &state.x);
        println!(
            "inverted start, {label} ({} nodes moved): {inverted_at_start} inverted elements (independent count), \
             first report {}; counts over the first 8 steps {:?}; first step with none: {first_zero:?}; \
             at the end {} (independent {inverted_at_end}); final max displacement {:.3e} m",
            moves.len(),
            counts[0],
            &counts[..8],
            counts[counts.len() - 1],
            reports.last().map_or(0.0, |r| r.max_displacement_m)
        );
        assert!(inverted_at_start > 0, "{label}: nothing inverted");
        assert_eq!(counts[0], inverted_at_start, "{label}: first report miscounts");
        assert_eq!(counts[counts.len() - 1], 0, "{label}: still inverted: {counts:?}");
        assert_eq!(inverted_at_end, 0, "{label}");
    }
}

#[test]
fn nan_position_is_refused_and_state_kept() {
    let (n, side) = (4, 0.04);
    let make = || {
        pushed_box(
            [n; 3],
            [side; 3],
            material(1000.0, 0.4),
            Motion::Translate { velocity_m_per_s: [0.0, 0.0, -0.005] },
            settings(0.02, 1e-10, 1000),
        )
    };
    let mut sim = make();
    let mut reference = make();
    let mut state = sim.rest_state();
    let mut ref_state = reference.rest_state();
    for _ in 0..3 {
        sim.step(&mut state).expect("step");
        reference.step(&mut ref_state).expect("step");
    }
    let interior = sim.model.mesh.nearest_node([side / 3.0, side / 3.0, side / 3.0]) as usize;
    let good = state.x[3 * interior + 1];
    state.x[3 * interior + 1] = f64::NAN;
    let before = state.clone();
    let bits = |s: &State| -> Vec<u64> {
        s.x.iter().chain(&s.v).map(|v| v.to_bits()).chain([s.clock.time_s.to_bits(), s.clock.step]).collect()
    };
    match sim.step(&mut state) {
        Err(StepError::NonFinite(report)) => {
            println!(
                "NaN in x: refused with {} non-finite values (step {}, CG {} its)",
                report.non_finite, report.step, report.cg.iterations
            );
            assert!(report.non_finite > 0);
        }
        other => panic!("expected NonFinite, got {other:?}"),
    }
    assert_eq!(bits(&state), bits(&before), "state changed by a refused step");
    // The simulator is not poisoned: with the value restored it continues like one that never
    // saw the NaN.
    state.x[3 * interior + 1] = good;
    for _ in 0..3 {
        sim.step(&mut state).expect("step after recovery");
        reference.step(&mut ref_state).expect("reference step");
    }
    let scale = state.x.iter().zip(&sim.model.rest_flat()).map(|(x, x0)| (x - x0).abs()).fold(0.0, f64::max);
    let diff = common::max_diff(&state.x, &ref_state.x);
    println!("after recovery: max position difference to an untouched run {diff:.3e} (max displacement {scale:.3e})");
    assert!(diff <= 1e-8 * scale, "diverged from the reference: {diff:e}");
    assert!(max_abs(&state.v).is_finite());
}

#[test]
fn capped_solves_with_the_extrapolated_start_do_not_feed_back() {
    // A compressed block released under the scenes' time step, damped, with CG capped far below
    // convergence: the warm start extrapolates from the last two velocities, so whatever a
    // capped solve leaves of the error the next start carries forward. The energy must stay
    // bounded by the released energy (implicit Euler dissipates; a capped solve may add a
    // little, not feed on itself) and the block must come to rest.
    let (w, h) = (0.02, 0.03);
    let mat = material(1000.0, 0.45);
    let make =
        |s| pushed_box([5, 5, 8], [w, w, h], mat, Motion::Translate { velocity_m_per_s: [0.0, 0.0, -0.05 * h] }, s);
    let mut sim = make(settings(20e-3, 1e-12, 5000));
    let mut compressed = sim.rest_state();
    compressed.clock.time_s = 1.0;
    sim.solve_static(&mut compressed, 30, 1e-12).expect("static compression");
    compressed.clock.time_s = 0.0;
    sim.groups.retain(|g| g.name != "top");
    let e0 = sim.energy(&compressed).elastic_j;
    println!("cap | unconverged | largest energy / released | final kinetic / released");
    for cap in [1, 2, 3, 5, 10] {
        let mut s = settings(20e-3, 1e-6, cap);
        s.preconditioner = fissure::solve::PreconditionerKind::BlockJacobi;
        sim.settings = s;
        let mut state = compressed.clone();
        let (mut worst, mut unconverged) = (0.0f64, 0);
        let steps = 400;
        for i in 0..steps {
            let r = sim.step(&mut state).unwrap_or_else(|e| panic!("cap {cap} step {i}: {e}"));
            assert!(all_finite(&state) && report_finite(&r), "cap {cap} step {i}: not finite");
            unconverged += usize::from(!r.cg.converged);
            let e = sim.energy(&state);
            worst = worst.max((e.kinetic_j + e.elastic_j) / e0);
        }
        let ke = sim.energy(&state).kinetic_j / e0;
        println!("{cap:>3} | {unconverged:>5}/{steps} | {worst:.4} | {ke:.3e}");
        assert!(worst <= 1.05, "cap {cap}: the energy reached {worst:.3e} of the released energy");
        assert!(ke < 1e-6, "cap {cap}: still moving after {steps} steps (kinetic {ke:e} of the released energy)");
    }
}
