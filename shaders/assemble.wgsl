// Reduction-list assembly (METHOD 2), one invocation per output entry, no atomics.
//
// assemble_matrix: for upper block u = (i, j),
//   A_ij = sum over its slots (16 e + 4 a + b) of c_k w_e K_ab(e)  (+ c_m m_i I when i = j),
//   K_ab = V lambda h_a h_b^T + V mu (g_a . g_b) I + V mu h_b h_a^T,
// written to its position and, transposed, to its mirror's.
// assemble_rhs: for node i, b_i = m_i v_i + dt (f_el_i + f_ext_i + m_i g),
//   f_el_i = - sum over its slots (4 e + a) of w_e S_e h_a.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> list_ptr: array<u32>;
@group(0) @binding(2) var<storage, read> list_src: array<u32>;
@group(0) @binding(3) var<storage, read> elem_out: array<f32>;  // 20 per element
@group(0) @binding(4) var<storage, read> mass: array<f32>;
@group(0) @binding(5) var<storage, read> coef: array<f32>;      // vl, vm, gg[10] (matrix)
@group(0) @binding(6) var<storage, read> upper_dst: array<vec2<u32>>;
@group(0) @binding(7) var<storage, read> upper_row: array<u32>;
@group(0) @binding(8) var<storage, read_write> values: array<f32>; // 9 per block

fn pair_index(a: u32, b: u32) -> u32 {
    let lo = min(a, b);
    let hi = max(a, b);
    return lo * 4u - (lo * select(0u, lo - 1u, lo > 0u)) / 2u + (hi - lo);
}

fn h_of(e: u32, a: u32) -> vec3<f32> {
    let k = 20u * e + 3u * a;
    return vec3<f32>(elem_out[k], elem_out[k + 1u], elem_out[k + 2u]);
}

@compute @workgroup_size(64)
fn assemble_matrix(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let u = flat_index(id, nwg, 64u);
    if (u >= params.n_upper) {
        return;
    }
    var k: array<f32, 9>;
    for (var s = list_ptr[u]; s < list_ptr[u + 1u]; s++) {
        let slot = list_src[s];
        let e = slot >> 4u;
        let a = (slot >> 2u) & 3u;
        let b = slot & 3u;
        let w = params.c_k * elem_out[20u * e + 18u];
        let vl = w * coef[12u * e];
        let vm = w * coef[12u * e + 1u];
        let gab = w * coef[12u * e + 2u + pair_index(a, b)];
        let ha = h_of(e, a);
        let hb = h_of(e, b);
        for (var i = 0u; i < 3u; i++) {
            for (var j = 0u; j < 3u; j++) {
                k[3u * i + j] += vl * ha[i] * hb[j] + vm * hb[i] * ha[j];
            }
            k[4u * i] += gab;
        }
    }
    let dst = upper_dst[u];
    if (dst.x == dst.y) {
        let m = params.c_m * mass[upper_row[u]];
        k[0] += m;
        k[4] += m;
        k[8] += m;
        for (var i = 0u; i < 9u; i++) {
            values[9u * dst.x + i] = k[i];
        }
    } else {
        for (var i = 0u; i < 3u; i++) {
            for (var j = 0u; j < 3u; j++) {
                values[9u * dst.x + 3u * i + j] = k[3u * i + j];
                values[9u * dst.y + 3u * j + i] = k[3u * i + j];
            }
        }
    }
}
