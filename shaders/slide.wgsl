// Sliding contact nodes: each is held against its instrument's tangent plane by a normal spring
// of stiffness k, free along the plane (METHOD 3; the paper's contact nodes stick instead).
// A slide record is 12 f32: node (bits of a u32), k, normal n (3), anchor - rest a (3), the
// friction force on the node f_t (3), padding. u is the displacement at the step's start.
//   slide_add:   A_ii += dt^2 k n n^T;  b_i += dt (k n (n . (a - u_i)) + f_t)   (after assembly)
//   slide_force: the force the tissue exerts on the instrument, k n (n . (u_i - a)) - f_t, with
//                u after the step, into react[n_fixed + 3 s + c] (after the update)

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> slides: array<f32>;
@group(0) @binding(2) var<storage, read> diag_pos: array<u32>;
@group(0) @binding(3) var<storage, read_write> values: array<f32>;
@group(0) @binding(4) var<storage, read_write> rhs: array<f32>;
@group(0) @binding(5) var<storage, read> disp: array<f32>;
@group(0) @binding(6) var<storage, read_write> react: array<f32>;

struct Slide {
    node: u32,
    k: f32,
    n: vec3<f32>,
    a: vec3<f32>,
    f: vec3<f32>,
}

fn slide_at(s: u32) -> Slide {
    let o = 12u * s;
    return Slide(
        bitcast<u32>(slides[o]),
        slides[o + 1u],
        vec3<f32>(slides[o + 2u], slides[o + 3u], slides[o + 4u]),
        vec3<f32>(slides[o + 5u], slides[o + 6u], slides[o + 7u]),
        vec3<f32>(slides[o + 8u], slides[o + 9u], slides[o + 10u]),
    );
}

fn disp_at(i: u32) -> vec3<f32> {
    return vec3<f32>(disp[3u * i], disp[3u * i + 1u], disp[3u * i + 2u]);
}

// One invocation per slide; slide nodes are distinct, so no two write the same block.
@compute @workgroup_size(64)
fn slide_add(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = flat_index(id, nwg, 64u);
    if (s >= params.n_slides) {
        return;
    }
    let sl = slide_at(s);
    let i = sl.node;
    let o = 9u * diag_pos[i];
    let c = params.dt * params.dt * sl.k;
    for (var r = 0u; r < 3u; r++) {
        for (var q = 0u; q < 3u; q++) {
            values[o + 3u * r + q] += c * sl.n[r] * sl.n[q];
        }
    }
    let gap = dot(sl.n, sl.a - disp_at(i));
    for (var r = 0u; r < 3u; r++) {
        rhs[3u * i + r] += params.dt * (sl.k * gap * sl.n[r] + sl.f[r]);
    }
}

@compute @workgroup_size(64)
fn slide_force(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = flat_index(id, nwg, 64u);
    if (s >= params.n_slides) {
        return;
    }
    let sl = slide_at(s);
    let gap = dot(sl.n, disp_at(sl.node) - sl.a);
    for (var r = 0u; r < 3u; r++) {
        react[params.n_fixed + 3u * s + r] = sl.k * gap * sl.n[r] - sl.f[r];
    }
}
