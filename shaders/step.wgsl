// Boundary conditions and the update of the implicit step (METHOD 3-4).
//   init_solve: vd = 0; sol = the warm start (v, or 2 v - v_prev) on free DOFs, 0 on constrained.
//   prescribe:  vd_d = (target_d - (X_d + u_d)) / dt for each constrained DOF.
//   finish:     v_prev = v; v = sol (free) or vd (constrained); u += dt v; nothing at all when
//               the step produced a non-finite value (an element's, or the solve's true
//               residual), so that the state stays as before the step.
//   reactions:  force the tissue exerts on each constrained DOF, (b - A v)_d / dt.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> dof_mask: array<u32>;
@group(0) @binding(2) var<storage, read_write> vel: array<f32>;
@group(0) @binding(3) var<storage, read_write> sol: array<f32>;
@group(0) @binding(4) var<storage, read_write> vd: array<f32>;
@group(0) @binding(5) var<storage, read> fixed_dofs: array<u32>;
@group(0) @binding(6) var<storage, read> targets: array<f32>;
@group(0) @binding(7) var<storage, read> rest: array<f32>;
@group(0) @binding(8) var<storage, read_write> disp: array<f32>;
@group(0) @binding(9) var<storage, read> row_ptr: array<u32>;
@group(0) @binding(10) var<storage, read> cols: array<u32>;
@group(0) @binding(11) var<storage, read> values: array<f32>;
@group(0) @binding(12) var<storage, read> rhs: array<f32>;
@group(0) @binding(13) var<storage, read_write> react: array<f32>;
@group(0) @binding(14) var<storage, read_write> vel_prev: array<f32>;
@group(0) @binding(15) var<storage, read> counters: array<u32>;
@group(0) @binding(16) var<storage, read> scalars: CgScalars;

@compute @workgroup_size(64)
fn init_solve(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let d = flat_index(id, nwg, 64u);
    if (d >= params.n_dofs) {
        return;
    }
    vd[d] = 0.0;
    let free = dof_mask[d] == 0u;
    // warm_start: 0 from zero, 1 from the last velocity, 2 extrapolated 2 v_i - v_(i-1).
    var guess = vel[d];
    if (params.warm_start == 2u) {
        guess = 2.0 * vel[d] - vel_prev[d];
    }
    sol[d] = select(0.0, guess, free && params.warm_start != 0u);
}

@compute @workgroup_size(64)
fn prescribe(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = flat_index(id, nwg, 64u);
    if (k >= params.n_fixed) {
        return;
    }
    let d = fixed_dofs[k];
    vd[d] = (targets[k] - (rest[d] + disp[d])) / params.dt;
}

@compute @workgroup_size(64)
fn finish(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let d = flat_index(id, nwg, 64u);
    if (d >= params.n_dofs) {
        return;
    }
    // bnorm2 holds |P (b - A x)|^2 after the loop (PassSet::true_residual); NaN and inf fail.
    if (counters[1] != 0u || !(scalars.bnorm2 <= 3.0e38)) {
        return;
    }
    let v = select(sol[d], vd[d], dof_mask[d] != 0u);
    vel_prev[d] = vel[d];
    vel[d] = v;
    disp[d] += params.dt * v;
}

@compute @workgroup_size(64)
fn reactions(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = flat_index(id, nwg, 64u);
    if (k >= params.n_fixed) {
        return;
    }
    let d = fixed_dofs[k];
    let i = d / 3u;
    let c = d % 3u;
    var acc = 0.0;
    for (var p = row_ptr[i]; p < row_ptr[i + 1u]; p++) {
        let j = cols[p];
        let o = 9u * p + 3u * c;
        acc += values[o] * vel[3u * j] + values[o + 1u] * vel[3u * j + 1u] + values[o + 2u] * vel[3u * j + 2u];
    }
    react[k] = (rhs[d] - acc) / params.dt;
}
