//! Linear elasticity checks against exact and analytical solutions: the patch test on an
//! irregular mesh, uniaxial compression with free lateral faces, a cantilever under a tip load
//! (mesh convergence towards Euler-Bernoulli), and invariance of the elastic force under rigid
//! rotation.

mod common;

use common::{material, max_abs, node3, norm3, plane, reaction, settings};
use fissure::element::deformation_gradient;
use fissure::mesh::generate::{SplitMix64, box_grid, jitter_interior};
use fissure::solve::PreconditionerKind;
use fissure::{BoundaryPath, ConstraintGroup, Model, Motion, Simulator};
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

/// `x = A X + c` applied to every node of `model`, flat.
fn affine_positions(model: &Model, a: &Matrix3<f64>, c: Vector3<f64>) -> Vec<f64> {
    model
        .mesh
        .rest
        .iter()
        .flat_map(|p| {
            let y = a * Vector3::from(*p) + c;
            [y.x, y.y, y.z]
        })
        .collect()
}

/// Whether rest position `p` lies on the boundary of the box `[lo, hi]`.
fn on_box_boundary(p: [f64; 3], lo: [f64; 3], hi: [f64; 3]) -> bool {
    let tol = 1e-9 * (hi[0] - lo[0]);
    (0..3).any(|k| (p[k] - lo[k]).abs() < tol || (p[k] - hi[k]).abs() < tol)
}

#[test]
fn patch_test_linear_field_on_irregular_mesh() {
    let side = 0.04;
    let regular = box_grid([6, 5, 7], [side, 0.8 * side, 1.2 * side]);
    let mut mesh = regular.clone();
    jitter_interior(&mut mesh, 0.2, 42);
    let (lo, hi) = mesh.bounds();
    // The jitter must actually make the mesh irregular: most element volumes change.
    let changed = (0..mesh.num_tets())
        .filter(|&t| (mesh.tet_volume(t) - regular.tet_volume(t)).abs() > 1e-3 * regular.tet_volume(t))
        .count();
    assert!(changed > mesh.num_tets() / 2, "mesh is not irregular: {changed} changed");
    let model = Model::new(mesh, vec![material(1000.0, 0.4)]).expect("jittered mesh is valid");

    // A small general (non-symmetric) gradient and a translation.
    let mut rng = SplitMix64(7);
    let g = Matrix3::from_fn(|_, _| 1e-4 * (2.0 * rng.next_f64() - 1.0));
    let c = Vector3::new(3e-6, -2e-6, 5e-6);
    let sym_g = (g + g.transpose()) * 0.5;
    let x = affine_positions(&model, &(Matrix3::identity() + g), c);

    // (a) every element's linear strain sym(sum_a u_a g_a^T) equals sym(G).
    let mut worst_strain: f64 = 0.0;
    for (e, tet) in model.mesh.tets.iter().enumerate() {
        let u = tet.map(|n| {
            let n = n as usize;
            let p = model.mesh.rest[n];
            [x[3 * n] - p[0], x[3 * n + 1] - p[1], x[3 * n + 2] - p[2]]
        });
        let du = deformation_gradient(&u, &model.elements.grads[e]);
        let eps = (du + du.transpose()) * 0.5;
        worst_strain = worst_strain.max((eps - sym_g).norm() / sym_g.norm());
    }
    println!(
        "patch test: {} nodes, {} tets; |sym(G)| = {:.3e}; worst element strain error (relative) = {:.3e}",
        model.num_nodes(),
        model.num_tets(),
        sym_g.norm(),
        worst_strain
    );
    assert!(worst_strain < 1e-10, "strain error {worst_strain:e}");

    // (b) elastic forces vanish at interior nodes (constant stress is in equilibrium).
    let mut sim = Simulator::new(model, vec![], settings(0.02, 1e-10, 1000)).expect("simulator");
    let f = sim.elastic_forces(&x);
    let (mut boundary_max, mut interior_max): (f64, f64) = (0.0, 0.0);
    let mut interior_nodes = 0;
    for (i, p) in sim.model.mesh.rest.iter().enumerate() {
        let fi = norm3(node3(&f, i));
        if on_box_boundary(*p, lo, hi) {
            boundary_max = boundary_max.max(fi);
        } else {
            interior_max = interior_max.max(fi);
            interior_nodes += 1;
        }
    }
    println!(
        "patch test: {interior_nodes} interior nodes; largest boundary force {boundary_max:.3e} N, \
         largest interior force {interior_max:.3e} N, ratio {:.3e}",
        interior_max / boundary_max
    );
    assert!(interior_nodes > 0);
    assert!(boundary_max > 0.0, "stress-free: the test would be empty");
    assert!(interior_max <= 1e-10 * boundary_max, "interior force {interior_max:e} vs boundary {boundary_max:e}");
    // Global equilibrium of the elastic forces.
    let total: [f64; 3] = std::array::from_fn(|k| (0..sim.model.num_nodes()).map(|i| f[3 * i + k]).sum());
    assert!(norm3(total) <= 1e-10 * boundary_max, "net force {total:?}");
}

#[test]
fn uniaxial_compression_with_free_lateral_faces() {
    let (lx, ly, lz) = (0.02, 0.03, 0.04);
    let (e_pa, nu) = (1000.0, 0.4);
    let strain = -1e-3; // 0.1 % compression along z
    let mesh = box_grid([4, 5, 6], [lx, ly, lz]);
    let model = Model::new(mesh, vec![material(e_pa, nu)]).expect("model");
    let bottom = plane(&model.mesh, 2, 0.0);
    let top = plane(&model.mesh, 2, lz);
    let origin = model.mesh.nearest_node([0.0, 0.0, 0.0]);
    let x_corner = model.mesh.nearest_node([lx, 0.0, 0.0]);
    let groups = vec![
        // Roller: the bottom face slides freely in x and y.
        ConstraintGroup::new("bottom", bottom, Motion::Fixed).with_axes([false, false, true]),
        // Rigid-body pins on the bottom face: origin in x and y, the (lx, 0, 0) corner in y.
        ConstraintGroup::new("pin", vec![origin], Motion::Fixed).with_axes([true, true, false]),
        ConstraintGroup::new("pin-y", vec![x_corner], Motion::Fixed).with_axes([false, true, false]),
        // Top face moved in z only: displacement strain * lz at t = 1 s.
        ConstraintGroup::new("top", top, Motion::Translate { velocity_m_per_s: [0.0, 0.0, strain * lz] })
            .with_axes([false, false, true]),
    ];
    let mut s = settings(0.02, 1e-12, 5000);
    s.boundary = BoundaryPath::Projected;
    let mut sim = Simulator::new(model, groups, s).expect("simulator");
    let mut state = sim.rest_state();
    state.clock.time_s = 1.0;
    let report = sim.solve_static(&mut state, 20, 1e-12).expect("static solve");
    assert!(report.cg.converged, "{:?}", report.cg);

    let area = lx * ly;
    let expected = -e_pa * area * strain; // the tissue pushes the top plate up (+z)
    let f_top = reaction(&report, "top");
    let f_bottom = reaction(&report, "bottom");
    let force_err = (f_top[2] - expected) / expected;
    // Lateral strain measured at the node in the middle of the face x = lx and of y = ly.
    let probe_x = sim.model.mesh.nearest_node([lx, ly / 2.0, lz / 2.0]) as usize;
    let probe_y = sim.model.mesh.nearest_node([lx / 2.0, ly, lz / 2.0]) as usize;
    let ux = state.x[3 * probe_x] - sim.model.mesh.rest[probe_x][0];
    let uy = state.x[3 * probe_y + 1] - sim.model.mesh.rest[probe_y][1];
    let lateral_x = ux / lx;
    let lateral_y = uy / ly;
    let expected_lateral = -nu * strain;
    println!(
        "uniaxial: strain {strain:e}; top reaction {:.6e} N vs E A eps {expected:.6e} N \
         (error {:.3e}); bottom reaction {:.6e} N",
        f_top[2], force_err, f_bottom[2]
    );
    println!(
        "uniaxial: lateral strain x {lateral_x:.6e}, y {lateral_y:.6e} vs -nu eps {expected_lateral:.6e} \
         (errors {:.3e}, {:.3e}); static iterations {}, CG {} its",
        (lateral_x - expected_lateral) / expected_lateral,
        (lateral_y - expected_lateral) / expected_lateral,
        report.step,
        report.cg.iterations
    );
    // Linear tetrahedra hold a uniform strain exactly, and the corotational rotation of a pure
    // stretch is the identity: the answer is exact up to the solve's tolerance (issue 14 asked
    // for 1e-9 instead of the 1% this test had).
    assert!(force_err.abs() < 1e-9, "reaction error {force_err:e}");
    assert!(((lateral_x - expected_lateral) / expected_lateral).abs() < 1e-9, "lateral strain x {lateral_x:e}");
    assert!(((lateral_y - expected_lateral) / expected_lateral).abs() < 1e-9, "lateral strain y {lateral_y:e}");
    // Equilibrium: the supports carry what the top carries.
    assert!((f_top[2] + f_bottom[2]).abs() < 1e-6 * expected.abs(), "top {} + bottom {}", f_top[2], f_bottom[2]);
}

/// Tip deflection of a clamped beam `8h x h x h` under a tip load, for `k` elements through
/// the thickness; returns (deflection, Euler-Bernoulli deflection).
fn cantilever_tip_deflection(k: usize) -> (f64, f64, usize) {
    let (h, ratio) = (0.01, 8usize);
    let l = ratio as f64 * h;
    let (e_pa, nu) = (1.0e4, 0.3);
    let mesh = box_grid([ratio * k + 1, k + 1, k + 1], [l, h, h]);
    let model = Model::new(mesh, vec![material(e_pa, nu)]).expect("model");
    let clamp = plane(&model.mesh, 0, 0.0);
    let tip = plane(&model.mesh, 0, l);
    let inertia = h.powi(4) / 12.0;
    // A load giving an Euler-Bernoulli deflection of 1e-4 L: well inside the linear range.
    let delta_eb = 1e-4 * l;
    let p = delta_eb * 3.0 * e_pa * inertia / l.powi(3);
    let n = model.num_nodes();
    let mut s = settings(0.02, 1e-11, 50_000);
    s.preconditioner = PreconditionerKind::BlockJacobi;
    let mut sim =
        Simulator::new(model, vec![ConstraintGroup::new("clamp", clamp, Motion::Fixed)], s).expect("simulator");
    let mut fext = vec![0.0; 3 * n];
    for &t in &tip {
        fext[3 * t as usize + 2] = -p / tip.len() as f64;
    }
    sim.external_force_n = fext;
    let mut state = sim.rest_state();
    let report = sim.solve_static(&mut state, 10, 1e-9).expect("static solve");
    assert!(report.cg.converged, "k = {k}: {:?}", report.cg);
    let deflection =
        -tip.iter().map(|&t| state.x[3 * t as usize + 2] - sim.model.mesh.rest[t as usize][2]).sum::<f64>()
            / tip.len() as f64;
    // The clamp carries the load.
    let f_clamp = reaction(&report, "clamp");
    assert!((f_clamp[2] + p).abs() < 1e-6 * p, "k = {k}: clamp reaction {} vs load {p}", f_clamp[2]);
    (deflection, delta_eb, n)
}

#[test]
fn cantilever_tip_deflection_converges_to_euler_bernoulli() {
    let mut errors = Vec::new();
    for k in 1..=5 {
        let (d, d_eb, n) = cantilever_tip_deflection(k);
        let err = (d - d_eb) / d_eb;
        println!(
            "cantilever L/h = 8, {k} element(s) through the thickness ({n} nodes): tip deflection \
             {d:.6e} m, Euler-Bernoulli {d_eb:.6e} m, relative error {err:+.4}"
        );
        assert!(d > 0.0, "the beam bends the wrong way: {d:e}");
        errors.push(err.abs());
    }
    for w in errors.windows(2) {
        assert!(w[1] < w[0], "error did not fall with refinement: {errors:?}");
    }
    let last = *errors.last().expect("errors");
    assert!(last < 0.1, "finest mesh still {last:.3} away from Euler-Bernoulli");
}

#[test]
fn rigid_rotation_gives_no_force_and_rotates_stretched_forces() {
    let side = 0.03;
    let n = 5;
    let spacing = side / (n - 1) as f64;
    let mut mesh = box_grid([n, n, n], [side; 3]);
    jitter_interior(&mut mesh, 0.25, 3);
    let (e_pa, nu) = (1000.0, 0.45);
    let model = Model::new(mesh, vec![material(e_pa, nu)]).expect("model");
    let mut sim = Simulator::new(model, vec![], settings(0.02, 1e-10, 100)).expect("simulator");
    let scale = e_pa * spacing * spacing;
    let c = Vector3::new(0.01, -0.02, 0.005);
    let stretch = Matrix3::new(1.02, 0.004, 0.0, 0.004, 0.99, -0.003, 0.0, -0.003, 1.01);
    let f_stretched = sim.elastic_forces(&affine_positions(&sim.model, &stretch, Vector3::zeros()));
    let f_stretched_max = max_abs(&f_stretched);
    assert!(f_stretched_max > 1e-3 * scale, "stretch gives no force: {f_stretched_max:e}");
    let axes = [Vector3::z(), Vector3::x(), Vector3::new(1.0, 2.0, 3.0), Vector3::new(-1.0, 0.5, 0.2)];
    for axis in axes {
        let q = *Rotation3::from_axis_angle(&Unit::new_normalize(axis), std::f64::consts::FRAC_PI_2).matrix();
        // Rigid rotation: no force.
        let f = sim.elastic_forces(&affine_positions(&sim.model, &q, c));
        let rigid = max_abs(&f) / scale;
        // Rotated stretch: the stretched forces, rotated.
        let f_rs = sim.elastic_forces(&affine_positions(&sim.model, &(q * stretch), c));
        let mut worst: f64 = 0.0;
        for i in 0..sim.model.num_nodes() {
            let expected = q * Vector3::from(node3(&f_stretched, i));
            let got = Vector3::from(node3(&f_rs, i));
            worst = worst.max((got - expected).norm());
            // Magnitudes agree too.
            assert!((got.norm() - expected.norm()).abs() <= 1e-10 * scale);
        }
        println!(
            "rigid 90 deg about {:?}: max |f| / (E h^2) = {rigid:.3e}; rotated stretch: max |f - Q f_s| / (E h^2) = {:.3e} (max |f_s| / (E h^2) = {:.3e})",
            axis.normalize().as_slice(),
            worst / scale,
            f_stretched_max / scale
        );
        assert!(rigid <= 1e-10, "rigid rotation force {rigid:e} E h^2");
        assert!(worst <= 1e-10 * scale, "rotated stretch force differs by {:e} E h^2", worst / scale);
    }
}
