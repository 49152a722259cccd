// Projected preconditioned CG on the GPU (METHOD 5), f32, with the scalars kept on the GPU.
//
// Per iteration: q = P A p; pq = p.q (workgroup partial sums, then one reducing workgroup that
// also forms alpha = rz / pq); x += alpha p, r -= alpha q; z = M^-1 r with r.z and r.r partials;
// reduce: beta = rz_new / rz, iterations += 1, done when |r|^2 <= (tol |b|)^2 or at the cap.
// Once done, alpha is 0 and nothing moves (every kernel of an iteration returns at once), so the
// host checks `done` only now and then: first after as many iterations as the last solve took,
// then as the convergence rate so far predicts, never fewer than k iterations apart.
// P zeroes the constrained DOFs (dof_mask = 1); M^-1 is block-Jacobi (or Jacobi) with
// constrained rows and columns removed.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> row_ptr: array<u32>;
@group(0) @binding(2) var<storage, read> cols: array<u32>;
@group(0) @binding(3) var<storage, read> values: array<f32>;
@group(0) @binding(4) var<storage, read> dof_mask: array<u32>;
@group(0) @binding(5) var<storage, read> diag_pos: array<u32>;
@group(0) @binding(6) var<storage, read_write> minv: array<f32>;
@group(0) @binding(7) var<storage, read_write> scalars: CgScalars;
@group(0) @binding(8) var<storage, read_write> partials: array<f32>;
@group(0) @binding(9) var<storage, read> vec_a: array<f32>;
@group(0) @binding(10) var<storage, read> vec_b: array<f32>;
@group(0) @binding(11) var<storage, read_write> vec_out: array<f32>;
@group(0) @binding(12) var<storage, read_write> sol: array<f32>;
@group(0) @binding(13) var<storage, read_write> res: array<f32>;
@group(0) @binding(14) var<storage, read_write> zvec: array<f32>;
@group(0) @binding(15) var<storage, read_write> pvec: array<f32>;
@group(0) @binding(16) var<storage, read_write> qvec: array<f32>;
// Per DOF, 1 where the multigrid hierarchy held it constrained when it was built (its finest
// mask); bound to dof_mask without a hierarchy.
@group(0) @binding(17) var<storage, read> held: array<u32>;

var<workgroup> red0: array<f32, 256>;
var<workgroup> wg_done: u32;

// Whether the solve is done, uniform over the workgroup (so that a workgroup that reduces can
// return before its barriers). The host clears `done` before a solve's first kernel.
fn solve_done(lid: u32) -> bool {
    if (lid == 0u) {
        wg_done = scalars.done;
    }
    return workgroupUniformLoad(&wg_done) != 0u;
}

// Sum of `value` over the 256 invocations of the workgroup (every invocation gets it). Must be
// called in uniform control flow; `red0` is free again when it returns.
fn tree_sum(lid: u32, value: f32) -> f32 {
    red0[lid] = value;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s = s >> 1u) {
        if (lid < s) {
            red0[lid] += red0[lid + s];
        }
        workgroupBarrier();
    }
    let total = red0[0];
    workgroupBarrier();
    return total;
}

// The workgroup's sum of `value` into its partial (uniform control flow).
fn write_partial(lid: u32, wid: vec3<u32>, nwg: vec3<u32>, value: f32) {
    let total = tree_sum(lid, value);
    if (lid == 0u) {
        partials[2u * (wid.x + wid.y * nwg.x)] = total;
    }
}

// out = P (vec_b - A vec_a), one invocation per block row.
@compute @workgroup_size(64)
fn residual_masked(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(id, nwg, 64u);
    if (i >= params.n_nodes) {
        return;
    }
    var acc = vec3<f32>(0.0, 0.0, 0.0);
    for (var k = row_ptr[i]; k < row_ptr[i + 1u]; k++) {
        let j = cols[k];
        let x = vec3<f32>(vec_a[3u * j], vec_a[3u * j + 1u], vec_a[3u * j + 2u]);
        let o = 9u * k;
        acc += vec3<f32>(
            values[o] * x.x + values[o + 1u] * x.y + values[o + 2u] * x.z,
            values[o + 3u] * x.x + values[o + 4u] * x.y + values[o + 5u] * x.z,
            values[o + 6u] * x.x + values[o + 7u] * x.y + values[o + 8u] * x.z,
        );
    }
    for (var c = 0u; c < 3u; c++) {
        let d = 3u * i + c;
        vec_out[d] = select(vec_b[d] - acc[c], 0.0, dof_mask[d] != 0u);
    }
}

// q = P A p; nothing once the solve is done (the batches the host submits past convergence
// then cost little: the products, the bulk of an iteration, are skipped).
@compute @workgroup_size(64)
fn spmv_p(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(id, nwg, 64u);
    if (i >= params.n_nodes || scalars.done != 0u) {
        return;
    }
    var acc = vec3<f32>(0.0, 0.0, 0.0);
    for (var k = row_ptr[i]; k < row_ptr[i + 1u]; k++) {
        let j = cols[k];
        let x = vec3<f32>(pvec[3u * j], pvec[3u * j + 1u], pvec[3u * j + 2u]);
        let o = 9u * k;
        acc += vec3<f32>(
            values[o] * x.x + values[o + 1u] * x.y + values[o + 2u] * x.z,
            values[o + 3u] * x.x + values[o + 4u] * x.y + values[o + 5u] * x.z,
            values[o + 6u] * x.x + values[o + 7u] * x.y + values[o + 8u] * x.z,
        );
    }
    for (var c = 0u; c < 3u; c++) {
        let d = 3u * i + c;
        qvec[d] = select(acc[c], 0.0, dof_mask[d] != 0u);
    }
}

// Inverse of each node's diagonal block with constrained rows/columns replaced by identity,
// then zeroed there. params.precond_kind selects the kind: 0 none, 1 Jacobi, 2 block-Jacobi;
// 3 and 4 multigrid, which has its own block inverses (nothing to do here).
@compute @workgroup_size(64)
fn precond_setup(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(id, nwg, 64u);
    if (i >= params.n_nodes || params.precond_kind >= 3u) {
        return;
    }
    let o = 9u * diag_pos[i];
    var fixed: array<bool, 3>;
    for (var c = 0u; c < 3u; c++) {
        fixed[c] = dof_mask[3u * i + c] != 0u;
    }
    var m: mat3x3<f32>;
    for (var r = 0u; r < 3u; r++) {
        for (var c = 0u; c < 3u; c++) {
            var v = values[o + 3u * r + c];
            let keep = !(fixed[r] || fixed[c]) && (params.precond_kind == 2u || r == c);
            if (!keep) {
                v = select(0.0, 1.0, r == c && fixed[r]);
            }
            m[c][r] = v;
        }
    }
    var inv = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    if (params.precond_kind == 1u) {
        for (var c = 0u; c < 3u; c++) {
            inv[c][c] = select(1.0, 1.0 / m[c][c], m[c][c] > 0.0);
        }
    } else if (params.precond_kind == 2u) {
        let det = determinant(m);
        if (abs(det) > 0.0) {
            // Adjugate / determinant.
            let c0 = cross(m[1], m[2]);
            let c1 = cross(m[2], m[0]);
            let c2 = cross(m[0], m[1]);
            inv = transpose(mat3x3<f32>(c0, c1, c2)) * (1.0 / det);
        }
    }
    for (var r = 0u; r < 3u; r++) {
        for (var c = 0u; c < 3u; c++) {
            minv[9u * i + 3u * r + c] = select(inv[c][r], 0.0, fixed[r] || fixed[c]);
        }
    }
}

// z = M^-1 r per node; partials of r.z and r.r (two per workgroup of 256 nodes' DOFs). After a
// multigrid cycle (precond_kind 3, multigrid.wgsl), which wrote z itself: z zeroed on the DOFs
// constrained now, and z_d = r_d / A_dd on those free now that the hierarchy held constrained
// (it decoupled them as identity rows: its z there is r_d times the smoother's scale, not the
// DOF's own; the diagonal keeps M^-1 symmetric positive definite, a block of its own). After
// the cycle with the sliding nodes' correction (precond_kind 4, mg_slide.wgsl), which did all
// that itself: z masked.
@compute @workgroup_size(256)
fn precond_apply(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    if (solve_done(lid)) {
        return;
    }
    let i = flat_index(id, nwg, 256u);
    var rz = 0.0;
    var rr = 0.0;
    if (i < params.n_nodes) {
        let r = vec3<f32>(res[3u * i], res[3u * i + 1u], res[3u * i + 2u]);
        let o = 9u * i;
        var z: vec3<f32>;
        if (params.precond_kind == 4u) {
            for (var c = 0u; c < 3u; c++) {
                z[c] = select(zvec[3u * i + c], 0.0, dof_mask[3u * i + c] != 0u);
            }
        } else if (params.precond_kind == 3u) {
            for (var c = 0u; c < 3u; c++) {
                let d = 3u * i + c;
                var v = zvec[d];
                if (held[d] != 0u) {
                    let a = values[9u * diag_pos[i] + 4u * c];
                    v = select(0.0, r[c] / a, a > 0.0);
                }
                z[c] = select(v, 0.0, dof_mask[d] != 0u);
            }
        } else {
            z = vec3<f32>(
                minv[o] * r.x + minv[o + 1u] * r.y + minv[o + 2u] * r.z,
                minv[o + 3u] * r.x + minv[o + 4u] * r.y + minv[o + 5u] * r.z,
                minv[o + 6u] * r.x + minv[o + 7u] * r.y + minv[o + 8u] * r.z,
            );
        }
        zvec[3u * i] = z.x;
        zvec[3u * i + 1u] = z.y;
        zvec[3u * i + 2u] = z.z;
        rz = dot(r, z);
        rr = dot(r, r);
    }
    let rz_sum = tree_sum(lid, rz);
    let rr_sum = tree_sum(lid, rr);
    if (lid == 0u) {
        let w = wid.x + wid.y * nwg.x;
        partials[2u * w] = rz_sum;
        partials[2u * w + 1u] = rr_sum;
    }
}

// Partials of p.q.
@compute @workgroup_size(256)
fn dot_pq(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    if (solve_done(lid)) {
        return;
    }
    let i = flat_index(id, nwg, 256u);
    var acc = 0.0;
    if (i < params.n_nodes) {
        for (var c = 0u; c < 3u; c++) {
            acc += pvec[3u * i + c] * qvec[3u * i + c];
        }
    }
    write_partial(lid, wid, nwg, acc);
}

// Partials of a.a (for |b|).
@compute @workgroup_size(256)
fn dot_self(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
            @builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let i = flat_index(id, nwg, 256u);
    var acc = 0.0;
    if (i < params.n_nodes) {
        for (var c = 0u; c < 3u; c++) {
            acc += vec_a[3u * i + c] * vec_a[3u * i + c];
        }
    }
    write_partial(lid, wid, nwg, acc);
}

// Sums partials[2 k + which] over k = 0..n_partials into red0[0] (one workgroup).
fn reduce_partials(lid: u32, which: u32) -> f32 {
    var acc = 0.0;
    for (var k = lid; k < params.n_partials; k += 256u) {
        acc += partials[2u * k + which];
    }
    return tree_sum(lid, acc);
}

// The warm start's test: partials of sol.(b + r), b = vec_a and r its residual (reduce_start).
@compute @workgroup_size(256)
fn dot_start(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let i = flat_index(id, nwg, 256u);
    var acc = 0.0;
    if (i < params.n_nodes) {
        for (var c = 0u; c < 3u; c++) {
            let d = 3u * i + c;
            acc += sol[d] * (vec_a[d] + res[d]);
        }
    }
    write_partial(lid, wid, nwg, acc);
}

// phi(x) = x.A x / 2 - b.x = -x.(b + r) / 2: a start with phi > 0 = phi(0) is further from the
// solution than zero in the energy norm CG minimises; it is flagged, and drop_start replaces
// it by zero (as the CPU's pcg does: a warm start never makes a capped solve worse than a cold
// one).
@compute @workgroup_size(256)
fn reduce_start(@builtin(local_invocation_index) lid: u32) {
    let s = reduce_partials(lid, 0u);
    if (lid == 0u) {
        scalars.zero_start = select(0u, 1u, s < 0.0);
    }
}

// sol = 0 and r = b (vec_a) where reduce_start flagged the start.
@compute @workgroup_size(64)
fn drop_start(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let d = flat_index(id, nwg, 64u);
    if (d >= params.n_dofs || scalars.zero_start == 0u) {
        return;
    }
    sol[d] = 0.0;
    res[d] = vec_a[d];
}

@compute @workgroup_size(256)
fn reduce_bnorm(@builtin(local_invocation_index) lid: u32) {
    let b2 = reduce_partials(lid, 0u);
    if (lid == 0u) {
        scalars.bnorm2 = b2;
    }
}

@compute @workgroup_size(256)
fn reduce_init(@builtin(local_invocation_index) lid: u32) {
    let rz = reduce_partials(lid, 0u);
    let rr = reduce_partials(lid, 1u);
    if (lid == 0u) {
        let target2 = max(params.rel_tol * params.rel_tol * scalars.bnorm2, params.abs_tol * params.abs_tol);
        scalars.rz = rz;
        scalars.rr = rr;
        scalars.rr0 = rr;
        scalars.iterations = 0u;
        scalars.breakdown = 0u;
        scalars.alpha = 0.0;
        scalars.beta = 0.0;
        scalars.done = select(0u, 1u, rr <= target2 || scalars.bnorm2 == 0.0 || params.max_iter == 0u);
    }
}

@compute @workgroup_size(256)
fn reduce_alpha(@builtin(local_invocation_index) lid: u32) {
    if (solve_done(lid)) {
        if (lid == 0u) {
            scalars.alpha = 0.0;
        }
        return;
    }
    let pq = reduce_partials(lid, 0u);
    if (lid == 0u) {
        scalars.pq = pq;
        if (scalars.done != 0u) {
            scalars.alpha = 0.0;
        } else if (!(pq > 0.0) || pq - pq != 0.0) {
            scalars.alpha = 0.0;
            scalars.done = 1u;
            scalars.breakdown = 1u;
        } else {
            scalars.alpha = scalars.rz / pq;
        }
    }
}

@compute @workgroup_size(256)
fn reduce_beta(@builtin(local_invocation_index) lid: u32) {
    if (solve_done(lid)) {
        if (lid == 0u) {
            scalars.beta = 0.0;
        }
        return;
    }
    let rz = reduce_partials(lid, 0u);
    let rr = reduce_partials(lid, 1u);
    if (lid == 0u) {
        if (scalars.done != 0u) {
            scalars.beta = 0.0;
        } else {
            let target2 = max(params.rel_tol * params.rel_tol * scalars.bnorm2, params.abs_tol * params.abs_tol);
            scalars.iterations += 1u;
            scalars.beta = rz / scalars.rz;
            scalars.rz = rz;
            scalars.rr = rr;
            if (rr <= target2 || scalars.iterations >= params.max_iter || rr - rr != 0.0) {
                scalars.done = 1u;
            }
        }
    }
}

// sol += alpha p; r -= alpha q.
@compute @workgroup_size(64)
fn update_xr(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let d = flat_index(id, nwg, 64u);
    if (d >= params.n_dofs || scalars.done != 0u) {
        return;
    }
    let alpha = scalars.alpha;
    sol[d] += alpha * pvec[d];
    res[d] -= alpha * qvec[d];
}

// p = z + beta p.
@compute @workgroup_size(64)
fn update_p(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let d = flat_index(id, nwg, 64u);
    if (d >= params.n_dofs || scalars.done != 0u) {
        return;
    }
    pvec[d] = zvec[d] + scalars.beta * pvec[d];
}

// Partial maxima of |u_i|^2 over each workgroup's 256 nodes (vec_a = displacement).
@compute @workgroup_size(256)
fn disp_max_partial(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let i = flat_index(id, nwg, 256u);
    var m = 0.0;
    if (i < params.n_nodes) {
        let u = vec3<f32>(vec_a[3u * i], vec_a[3u * i + 1u], vec_a[3u * i + 2u]);
        m = dot(u, u);
    }
    red0[lid] = m;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s = s >> 1u) {
        if (lid < s) {
            red0[lid] = max(red0[lid], red0[lid + s]);
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        partials[2u * (wid.x + wid.y * nwg.x)] = red0[0];
    }
}
