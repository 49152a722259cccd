//! The time integrator against closed forms (issue 14, item 4): one step of free fall, the
//! implicit-Euler amplification of a single mode and of a rigid translation, the base reaction of
//! a body at rest under gravity, and the lumped mass. The scheme is
//! `((1 + alpha dt) M + (beta dt + dt^2) K) v1 = M v0 + dt (f_ext + f_el(x0))`, `x1 = x0 + dt v1`
//! (METHOD 1); each test states the closed form it checks and holds it to 1e-9 or better.

mod common;

use common::{material, plane, settings};
use fissure::mesh::TetMesh;
use fissure::{ConstraintGroup, Model, Motion, Simulator};

const G: [f64; 3] = [0.0, 0.0, -9.81];

#[test]
fn one_step_of_free_fall_gives_g_dt_over_one_plus_alpha_dt() {
    // A free body (no group): K annihilates the uniform velocity, so
    // (1 + alpha dt) M v1 = dt M g, v1 = g dt / (1 + alpha dt) at every node.
    let mesh = fissure::mesh::generate::box_grid([4, 4, 5], [0.02, 0.02, 0.03]);
    let model = Model::new(mesh, vec![material(1000.0, 0.4)]).expect("model");
    let mut s = settings(0.01, 1e-13, 1000);
    s.gravity_m_per_s2 = Some(G);
    let (alpha, dt) = (s.rayleigh_mass, s.dt_s);
    assert!(alpha > 0.0 && s.rayleigh_stiffness > 0.0, "with damping, so that its factor shows");
    let mut sim = Simulator::new(model, vec![], s).expect("simulator");
    let mut state = sim.rest_state();
    let r = sim.step(&mut state).expect("step");
    assert!(r.cg.converged);
    let expected = G[2] * dt / (1.0 + alpha * dt);
    let worst = (0..state.v.len() / 3)
        .map(|i| {
            let v = &state.v[3 * i..3 * i + 3];
            (v[0].abs() + v[1].abs() + (v[2] - expected).abs()) / expected.abs()
        })
        .fold(0.0f64, f64::max);
    println!(
        "free fall, one step: v_z = {:.12e} expected {expected:.12e}, worst relative error {worst:.2e}",
        state.v[2]
    );
    assert!(worst < 1e-9, "{worst:e}");
}

#[test]
fn a_rigid_translation_decays_by_one_over_one_plus_alpha_dt_per_step() {
    // No load, initial uniform velocity: K v = 0, so v_n = v0 / (1 + alpha dt)^n exactly.
    let mesh = fissure::mesh::generate::box_grid([3, 3, 3], [0.01, 0.01, 0.01]);
    let model = Model::new(mesh, vec![material(1000.0, 0.3)]).expect("model");
    let s = settings(0.02, 1e-13, 1000);
    let (alpha, dt) = (s.rayleigh_mass, s.dt_s);
    let mut sim = Simulator::new(model, vec![], s).expect("simulator");
    let mut state = sim.rest_state();
    let v0 = [0.01, -0.02, 0.005];
    for i in 0..state.v.len() / 3 {
        state.v[3 * i..3 * i + 3].copy_from_slice(&v0);
    }
    let mut worst = 0.0f64;
    for n in 1..=50 {
        sim.step(&mut state).expect("step");
        let factor = (1.0 + alpha * dt).powi(-n);
        for i in 0..state.v.len() / 3 {
            for k in 0..3 {
                worst = worst.max((state.v[3 * i + k] - v0[k] * factor).abs() / (v0[k].abs() * factor));
            }
        }
    }
    println!("rigid translation, 50 steps: worst relative error against v0 / (1 + alpha dt)^n: {worst:.2e}");
    assert!(worst < 1e-9, "{worst:e}");
}

#[test]
fn a_single_mode_follows_the_implicit_euler_recurrence() {
    // One tetrahedron with three nodes fixed: the free node a has the 3x3 stiffness
    // K_aa = (lambda + mu) V g_a g_a^T + mu V |g_a|^2 I, with the eigenvector g_a / |g_a| and the
    // eigenvalue k = (lambda + 2 mu) V |g_a|^2, and the lumped mass m = rho V / 4. Displaced along
    // that eigenvector by u0, the node stays on it, and the scheme is the scalar recurrence
    //   (m (1 + alpha dt) + (beta dt + dt^2) k) v1 = m v0 - dt k u0,   u1 = u0 + dt v1,
    // whose amplification matrix has the eigenvalues the implicit-Euler analysis gives. Along
    // g_a the deformation gradient I + (u / |g_a|) g_a g_a^T is symmetric, so the corotational
    // rotation is exactly I and the model is linear there at any amplitude.
    let rest = vec![[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0], [0.002, 0.003, 0.009]];
    let mesh = TetMesh::new(rest, vec![[0, 1, 2, 3]]);
    let mat = material(2000.0, 0.35);
    let model = Model::new(mesh, vec![mat]).expect("model");
    let (lambda, mu) = mat.lame();
    let volume = model.elements.volume[0];
    let g = model.elements.grads[0][3];
    let g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
    let (k, m) = ((lambda + 2.0 * mu) * volume * g2, model.mass[3]);
    assert!((m - 1000.0 * volume / 4.0).abs() < 1e-15 * m);
    let e = g.map(|x| x / g2.sqrt());
    let s = settings(0.005, 1e-14, 100);
    let (alpha, beta, dt) = (s.rayleigh_mass, s.rayleigh_stiffness, s.dt_s);
    let fixed = ConstraintGroup::new("fixed", vec![0, 1, 2], Motion::Fixed);
    let mut sim = Simulator::new(model, vec![fixed], s).expect("simulator");
    let mut state = sim.rest_state();
    let u0 = 1e-5;
    for c in 0..3 {
        state.x[9 + c] += u0 * e[c];
    }
    let (mut u, mut v) = (u0, 0.0);
    let mut worst = 0.0f64;
    let omega = (k / m).sqrt();
    for _ in 0..200 {
        sim.step(&mut state).expect("step");
        v = (m * v - dt * k * u) / (m * (1.0 + alpha * dt) + (beta * dt + dt * dt) * k);
        u += dt * v;
        let du: Vec<f64> = (0..3).map(|c| state.x[9 + c] - sim.model.mesh.rest[3][c]).collect();
        let along = du[0] * e[0] + du[1] * e[1] + du[2] * e[2];
        let across =
            ((du[0] - along * e[0]).powi(2) + (du[1] - along * e[1]).powi(2) + (du[2] - along * e[2]).powi(2)).sqrt();
        worst = worst.max(((along - u).abs() + across) / u0);
    }
    println!(
        "single mode (omega dt = {:.3}): worst error against the recurrence {worst:.2e} of the initial displacement over 200 steps (final amplitude {:.2e} of it)",
        omega * dt,
        u.abs() / u0
    );
    assert!(omega * dt > 0.5, "a mode the damping of the scheme acts on: omega dt = {}", omega * dt);
    assert!(u.abs() / u0 < 0.5, "the mode decays");
    assert!(worst < 1e-9, "{worst:e}");
}

#[test]
fn the_base_reaction_of_a_body_at_rest_under_gravity_is_its_weight() {
    let mesh = fissure::mesh::generate::box_grid([5, 5, 7], [0.02, 0.02, 0.03]);
    let model = Model::new(mesh, vec![material(1000.0, 0.4)]).expect("model");
    let weight: f64 = model.mass.iter().sum::<f64>() * G[2];
    let base = plane(&model.mesh, 2, 0.0);
    let mut s = settings(0.01, 1e-13, 5000);
    s.gravity_m_per_s2 = Some(G);
    let mut sim = Simulator::new(model, vec![ConstraintGroup::new("base", base, Motion::Fixed)], s).expect("simulator");
    let mut state = sim.rest_state();
    let r = sim.solve_static(&mut state, 50, 1e-13).expect("static");
    assert!(r.cg.converged);
    // The report gives the force the tissue exerts on the group (what an instrument's device
    // renders): on the base, the body's weight, M g summed.
    let f = common::reaction(&r, "base");
    let err = (f[0].abs() + f[1].abs() + (f[2] - weight).abs()) / weight.abs();
    println!("base reaction {f:?} N, weight {weight:.6e} N: relative error {err:.2e}");
    assert!(err < 1e-9, "{err:e}");
}

#[test]
fn the_lumped_mass_totals_rho_v() {
    for (nodes, size) in [([4, 4, 5], [0.02, 0.02, 0.03]), ([9, 5, 3], [0.05, 0.01, 0.004])] {
        let mesh = fissure::mesh::generate::box_grid(nodes, size);
        let model = Model::new(mesh, vec![material(1000.0, 0.4)]).expect("model");
        let total: f64 = model.mass.iter().sum();
        let rho_v = 1000.0 * size[0] * size[1] * size[2];
        let volumes: f64 = model.elements.volume.iter().sum();
        println!("{nodes:?}: total mass {total:.15e} kg, rho V {rho_v:.15e} kg");
        assert!((total - rho_v).abs() < 1e-12 * rho_v, "{total} vs {rho_v}");
        assert!((volumes - size[0] * size[1] * size[2]).abs() < 1e-12 * volumes);
    }
}
