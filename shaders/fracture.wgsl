// Fracture criterion per element (METHOD 7), f32: principal stresses of
// sigma = (V R sigma R^T) / V by the closed-form eigenvalues of a symmetric 3x3 matrix
// (trigonometric form), ratio = max |s_i| / s_max. Elements with s_max = 0 never fracture
// (ratio 0). Active elements whose ratio exceeds 1 are appended to a candidate list (the
// atomic counter compacts the list; no assembly uses atomics). The singularity avoidance that
// follows runs on the CPU, as in the paper; only the changed mask comes back up.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> elem_out: array<f32>;     // 20 per element
@group(0) @binding(2) var<storage, read> volume: array<f32>;
@group(0) @binding(3) var<storage, read> threshold: array<f32>;
@group(0) @binding(4) var<storage, read_write> ratio: array<f32>;
@group(0) @binding(5) var<storage, read_write> candidates: array<atomic<u32>>; // [0] count, then indices

fn eigenvalues_sym(a: mat3x3<f32>) -> vec3<f32> {
    let p1 = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
    let q = (a[0][0] + a[1][1] + a[2][2]) / 3.0;
    let d = vec3<f32>(a[0][0] - q, a[1][1] - q, a[2][2] - q);
    let p2 = dot(d, d) + 2.0 * p1;
    if (p2 <= 1e-30 * (q * q + 1e-30)) {
        return vec3<f32>(q, q, q);
    }
    let p = sqrt(p2 / 6.0);
    let b = (a - mat3x3<f32>(vec3<f32>(q, 0.0, 0.0), vec3<f32>(0.0, q, 0.0), vec3<f32>(0.0, 0.0, q))) * (1.0 / p);
    let r = clamp(determinant(b) / 2.0, -1.0, 1.0);
    let phi = acos(r) / 3.0;
    let e1 = q + 2.0 * p * cos(phi);
    let e3 = q + 2.0 * p * cos(phi + 2.0943951);
    let e2 = 3.0 * q - e1 - e3;
    return vec3<f32>(e3, e2, e1);
}

@compute @workgroup_size(64)
fn fracture_check(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = flat_index(id, nwg, 64u);
    if (e >= params.n_elems) {
        return;
    }
    let base = 20u * e;
    let inv_v = 1.0 / volume[e];
    let sxx = elem_out[base + 12u] * inv_v;
    let syy = elem_out[base + 13u] * inv_v;
    let szz = elem_out[base + 14u] * inv_v;
    let sxy = elem_out[base + 15u] * inv_v;
    let sxz = elem_out[base + 16u] * inv_v;
    let syz = elem_out[base + 17u] * inv_v;
    let m = mat3x3<f32>(vec3<f32>(sxx, sxy, sxz), vec3<f32>(sxy, syy, syz), vec3<f32>(sxz, syz, szz));
    let ev = eigenvalues_sym(m);
    let smax = threshold[e];
    var r = 0.0;
    if (smax > 0.0) {
        r = max(abs(ev.x), abs(ev.z)) / smax;
    }
    ratio[e] = r;
    if (r > 1.0 && elem_out[base + 18u] > 0.0) {
        let k = atomicAdd(&candidates[0], 1u);
        atomicStore(&candidates[k + 1u], e);
    }
}
