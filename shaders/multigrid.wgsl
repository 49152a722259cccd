// The V-cycle of smoothed-aggregation multigrid (METHOD 6), f32: the steps of the CPU's cycle
// (src/solve/amg/export.rs), each a kernel over one level's block rows. The host uploads the
// hierarchy it built or refreshed (the finest operator is the system matrix of that refresh,
// the constrained DOFs as identity rows), binds each step to its level's buffers with its own
// constants, and `precond_apply` (cg.wgsl, precond_kind 3) zeroes the cycle's output on the
// DOFs constrained now and forms r.z and r.r (on a step with sliding nodes the cycle runs inside
// their correction, mg_slide.wgsl, precond_kind 4). Every kernel returns at once when the solve
// is done.

struct MgParams {
    // Block rows of the product (or DOFs, for the coarse solve).
    rows: u32,
    // mg_update, bit 0: x = d instead of x += d (the first step from x = 0); mg_product: what
    // the product does to dst (see there).
    flags: u32,
    // d = c1 d + c2 D^-1 src (c1 = 0: d is not read).
    c1: f32,
    c2: f32,
}

@group(0) @binding(0) var<uniform> mp: MgParams;
@group(0) @binding(1) var<storage, read> m_ptr: array<u32>;
@group(0) @binding(2) var<storage, read> m_cols: array<u32>;
@group(0) @binding(3) var<storage, read> m_vals: array<f32>;
@group(0) @binding(4) var<storage, read> dinv: array<f32>;
@group(0) @binding(5) var<storage, read> src: array<f32>;
@group(0) @binding(6) var<storage, read> rhs: array<f32>;
@group(0) @binding(7) var<storage, read_write> dst: array<f32>;
@group(0) @binding(8) var<storage, read_write> upd: array<f32>;
@group(0) @binding(9) var<storage, read> mg_scalars: CgScalars;

// Row i of M src (M: the bound block matrix).
fn times(i: u32) -> vec3<f32> {
    var acc = vec3<f32>(0.0, 0.0, 0.0);
    for (var k = m_ptr[i]; k < m_ptr[i + 1u]; k++) {
        let j = m_cols[k];
        let x = vec3<f32>(src[3u * j], src[3u * j + 1u], src[3u * j + 2u]);
        let o = 9u * k;
        acc += vec3<f32>(
            m_vals[o] * x.x + m_vals[o + 1u] * x.y + m_vals[o + 2u] * x.z,
            m_vals[o + 3u] * x.x + m_vals[o + 4u] * x.y + m_vals[o + 5u] * x.z,
            m_vals[o + 6u] * x.x + m_vals[o + 7u] * x.y + m_vals[o + 8u] * x.z,
        );
    }
    return acc;
}

// dst = M src, with flags: bit 1 adds rhs and subtracts the product (a level's residual
// rhs - M src; `rhs` is bound to `src` when unused), bit 2 adds the product to dst (the
// prolongation), bit 3 subtracts it from dst (a Chebyshev sweep's r -= A d).
@compute @workgroup_size(64)
fn mg_product(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(id, nwg, 64u);
    if (i >= mp.rows || mg_scalars.done != 0u) {
        return;
    }
    let v = times(i);
    for (var c = 0u; c < 3u; c++) {
        let d = 3u * i + c;
        if ((mp.flags & 2u) != 0u) {
            dst[d] = rhs[d] - v[c];
        } else if ((mp.flags & 4u) != 0u) {
            dst[d] += v[c];
        } else if ((mp.flags & 8u) != 0u) {
            dst[d] -= v[c];
        } else {
            dst[d] = v[c];
        }
    }
}

// upd = c1 upd + c2 D^-1 src, then dst = upd (flags bit 0) or dst += upd: every update of a
// polynomial smoother (d and x of the level).
@compute @workgroup_size(64)
fn mg_update(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(id, nwg, 64u);
    if (i >= mp.rows || mg_scalars.done != 0u) {
        return;
    }
    let r = vec3<f32>(src[3u * i], src[3u * i + 1u], src[3u * i + 2u]);
    let o = 9u * i;
    let z = vec3<f32>(
        dinv[o] * r.x + dinv[o + 1u] * r.y + dinv[o + 2u] * r.z,
        dinv[o + 3u] * r.x + dinv[o + 4u] * r.y + dinv[o + 5u] * r.z,
        dinv[o + 6u] * r.x + dinv[o + 7u] * r.y + dinv[o + 8u] * r.z,
    );
    for (var c = 0u; c < 3u; c++) {
        let d = 3u * i + c;
        var u = mp.c2 * z[c];
        if (mp.c1 != 0.0) {
            u += mp.c1 * upd[d];
        }
        upd[d] = u;
        if ((mp.flags & 1u) != 0u) {
            dst[d] = u;
        } else {
            dst[d] += u;
        }
    }
}

// dst = C src with C the coarsest level's dense inverse (row-major, mp.rows DOFs).
@compute @workgroup_size(64)
fn mg_coarse(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(id, nwg, 64u);
    if (i >= mp.rows || mg_scalars.done != 0u) {
        return;
    }
    var acc = 0.0;
    for (var j = 0u; j < mp.rows; j++) {
        acc += m_vals[i * mp.rows + j] * src[j];
    }
    dst[i] = acc;
}
