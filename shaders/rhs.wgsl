// Right-hand side of the implicit step through the node reduction lists (see assemble.wgsl):
//   b_i = m_i v_i + dt (f_el_i + f_ext_i + m_i g),  f_el_i = - sum_(e,a) w_e S_e h_a.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> node_ptr: array<u32>;
@group(0) @binding(2) var<storage, read> node_src: array<u32>;
@group(0) @binding(3) var<storage, read> elem_out: array<f32>;
@group(0) @binding(4) var<storage, read> mass: array<f32>;
@group(0) @binding(5) var<storage, read> vel: array<f32>;
@group(0) @binding(6) var<storage, read> fext: array<f32>;
@group(0) @binding(7) var<storage, read_write> rhs: array<f32>;

@compute @workgroup_size(64)
fn assemble_rhs(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(id, nwg, 64u);
    if (i >= params.n_nodes) {
        return;
    }
    var f = vec3<f32>(0.0, 0.0, 0.0);
    for (var s = node_ptr[i]; s < node_ptr[i + 1u]; s++) {
        let slot = node_src[s];
        let e = slot >> 2u;
        let a = slot & 3u;
        let base = 20u * e;
        let h = vec3<f32>(elem_out[base + 3u * a], elem_out[base + 3u * a + 1u], elem_out[base + 3u * a + 2u]);
        let sxx = elem_out[base + 12u];
        let syy = elem_out[base + 13u];
        let szz = elem_out[base + 14u];
        let sxy = elem_out[base + 15u];
        let sxz = elem_out[base + 16u];
        let syz = elem_out[base + 17u];
        let w = elem_out[base + 18u];
        f -= w * vec3<f32>(sxx * h.x + sxy * h.y + sxz * h.z, sxy * h.x + syy * h.y + syz * h.z, sxz * h.x + syz * h.y + szz * h.z);
    }
    let m = mass[i];
    if (params.use_gravity != 0u) {
        f += m * vec3<f32>(params.gravity_x, params.gravity_y, params.gravity_z);
    }
    for (var k = 0u; k < 3u; k++) {
        rhs[3u * i + k] = m * vel[3u * i + k] + params.dt * (f[k] + fext[3u * i + k]);
    }
}
