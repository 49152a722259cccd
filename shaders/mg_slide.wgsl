// The sliding nodes' correction around the multigrid cycle (precond_kind 4), f32: the CPU's
// `SlidePatch` (src/backend/cpu/precond.rs). A sliding node's normal spring is far stiffer than
// the tissue and comes and goes from step to step, so a hierarchy refreshed a few steps ago
// does not know it; block Jacobi with the step's own diagonal blocks S on the sliding rows,
// before and after the cycle V, makes the preconditioner
//   z1 = S r;  r1 = P (r - A z1);  z = P V r1 + z1;  z_s += S (r - A z)_s
// (symmetric: the second correction is the first's transpose), with A the step's matrix. The
// nodes are those sliding now and those whose spring the hierarchy's matrix carried but this
// step's does not (released from sliding since the refresh), params.n_corrected in all.
// `zs` (z1 per DOF) is zero off the sliding nodes between applications: mgs_finish clears
// what mgs_pre wrote. Every kernel returns at once when the solve is done.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> row_ptr: array<u32>;
@group(0) @binding(2) var<storage, read> cols: array<u32>;
@group(0) @binding(3) var<storage, read> values: array<f32>;
@group(0) @binding(4) var<storage, read> dof_mask: array<u32>;
@group(0) @binding(5) var<storage, read> diag_pos: array<u32>;
// The corrected nodes, params.n_corrected of them (distinct).
@group(0) @binding(6) var<storage, read> nodes: array<u32>;
@group(0) @binding(7) var<storage, read> res: array<f32>;
// The cycle's input.
@group(0) @binding(8) var<storage, read_write> r1: array<f32>;
@group(0) @binding(9) var<storage, read_write> zvec: array<f32>;
@group(0) @binding(10) var<storage, read_write> zs: array<f32>;
@group(0) @binding(11) var<storage, read_write> dz: array<f32>;
// Per DOF, 1 where the hierarchy held it constrained (as precond_apply's).
@group(0) @binding(12) var<storage, read> held: array<u32>;
@group(0) @binding(13) var<storage, read> sc: CgScalars;

fn res_at(i: u32) -> vec3<f32> {
    return vec3<f32>(res[3u * i], res[3u * i + 1u], res[3u * i + 2u]);
}

fn block(k: u32) -> mat3x3<f32> {
    let o = 9u * k;
    // Columns of the row-major block.
    return mat3x3<f32>(
        vec3<f32>(values[o], values[o + 3u], values[o + 6u]),
        vec3<f32>(values[o + 1u], values[o + 4u], values[o + 7u]),
        vec3<f32>(values[o + 2u], values[o + 5u], values[o + 8u]),
    );
}

// The inverse of node i's diagonal block (zero for a singular one, as on the CPU).
fn diag_inverse(i: u32) -> mat3x3<f32> {
    let m = block(diag_pos[i]);
    let det = determinant(m);
    if (det == 0.0) {
        return mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    }
    // Adjugate / determinant.
    let c0 = cross(m[1], m[2]);
    let c1 = cross(m[2], m[0]);
    let c2 = cross(m[0], m[1]);
    return transpose(mat3x3<f32>(c0, c1, c2)) * (1.0 / det);
}

// zs_i = S_i r_i on each sliding node i.
@compute @workgroup_size(64)
fn mgs_pre(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = flat_index(id, nwg, 64u);
    if (s >= params.n_corrected || sc.done != 0u) {
        return;
    }
    let i = nodes[s];
    let z = diag_inverse(i) * res_at(i);
    for (var c = 0u; c < 3u; c++) {
        zs[3u * i + c] = z[c];
    }
}

// r1 = P (res - A zs), one invocation per block row; only the blocks of sliding columns are
// read (zs is zero elsewhere).
@compute @workgroup_size(64)
fn mgs_residual(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(id, nwg, 64u);
    if (i >= params.n_nodes || sc.done != 0u) {
        return;
    }
    var acc = vec3<f32>(0.0, 0.0, 0.0);
    for (var k = row_ptr[i]; k < row_ptr[i + 1u]; k++) {
        let j = cols[k];
        let x = vec3<f32>(zs[3u * j], zs[3u * j + 1u], zs[3u * j + 2u]);
        if (any(x != vec3<f32>(0.0))) {
            acc += block(k) * x;
        }
    }
    let r = res_at(i);
    for (var c = 0u; c < 3u; c++) {
        let d = 3u * i + c;
        r1[d] = select(r[c] - acc[c], 0.0, dof_mask[d] != 0u);
    }
}

// After the cycle (z = V r1): z masked, the DOFs the hierarchy held constrained and free now
// given r1_d / A_dd (as precond_apply's kind 3, on the cycle's input), then z += zs.
@compute @workgroup_size(64)
fn mgs_mid(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(id, nwg, 64u);
    if (i >= params.n_nodes || sc.done != 0u) {
        return;
    }
    for (var c = 0u; c < 3u; c++) {
        let d = 3u * i + c;
        var v = zvec[d];
        if (held[d] != 0u) {
            let a = values[9u * diag_pos[i] + 4u * c];
            v = select(0.0, r1[d] / a, a > 0.0);
        }
        zvec[d] = select(v, 0.0, dof_mask[d] != 0u) + zs[d];
    }
}

// dz_i = S_i (r - A z)_i on each sliding node, every node from the same z.
@compute @workgroup_size(64)
fn mgs_post(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = flat_index(id, nwg, 64u);
    if (s >= params.n_corrected || sc.done != 0u) {
        return;
    }
    let i = nodes[s];
    var acc = vec3<f32>(0.0, 0.0, 0.0);
    for (var k = row_ptr[i]; k < row_ptr[i + 1u]; k++) {
        let j = cols[k];
        acc += block(k) * vec3<f32>(zvec[3u * j], zvec[3u * j + 1u], zvec[3u * j + 2u]);
    }
    let z = diag_inverse(i) * (res_at(i) - acc);
    for (var c = 0u; c < 3u; c++) {
        dz[3u * i + c] = z[c];
    }
}

// z_i += dz_i on each sliding node, and zs_i = 0 again.
@compute @workgroup_size(64)
fn mgs_finish(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = flat_index(id, nwg, 64u);
    if (s >= params.n_corrected || sc.done != 0u) {
        return;
    }
    let i = nodes[s];
    for (var c = 0u; c < 3u; c++) {
        let d = 3u * i + c;
        zvec[d] += dz[d];
        zs[d] = 0.0;
    }
}
