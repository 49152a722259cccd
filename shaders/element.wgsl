// Element phase, one invocation per tetrahedron (METHOD 1 and 10), f32.
//   F = I + sum_a u_a g_a^T                      (u: displacement from rest)
//   R = U C V^T from the SVD of F, C = diag(1, 1, det(U V^T))   (inversion-safe)
//   h_a = R g_a,  S = V R sigma R^T = 2 V mu (sym(F R^T) - I) + V lambda (tr(R^T F) - 3) I
// V (the eigenbasis of F^T F) is warm-started from the previous step; U's first two columns
// come from F v1, F v2 by Gram-Schmidt and the third is their cross product, so R is a proper
// rotation for inverted, flat and singular elements too. Removed elements (mask 0) are computed
// all the same (constant cost) and carry w = 0 into assembly.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> tets: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read> grads: array<f32>;       // 12 per element
@group(0) @binding(3) var<storage, read> coef: array<f32>;        // vl, vm, gg[10]
@group(0) @binding(4) var<storage, read> disp: array<f32>;        // 3 per node
@group(0) @binding(5) var<storage, read_write> frames: array<f32>; // 9 per element, V column-major
@group(0) @binding(6) var<storage, read> mask: array<f32>;
@group(0) @binding(7) var<storage, read_write> elem_out: array<f32>; // 20 per element
@group(0) @binding(8) var<storage, read_write> counters: array<atomic<u32>, 4>; // inverted, non-finite

var<private> b: array<array<f32, 3>, 3>;
var<private> vm3: mat3x3<f32>;

fn jacobi_rotate(p: u32, q: u32, r: u32) {
    let bpq = b[p][q];
    if (bpq == 0.0 || abs(bpq) <= 1e-9 * (abs(b[p][p]) + abs(b[q][q]))) {
        b[p][q] = 0.0;
        b[q][p] = 0.0;
        return;
    }
    let theta = (b[q][q] - b[p][p]) / (2.0 * bpq);
    var t: f32;
    if (abs(theta) > 1e18) {
        t = 0.5 / theta;
    } else {
        t = sign(theta) / (abs(theta) + sqrt(theta * theta + 1.0));
    }
    if (theta == 0.0) {
        t = 1.0;
    }
    let c = 1.0 / sqrt(t * t + 1.0);
    let s = t * c;
    let brp = b[r][p];
    let brq = b[r][q];
    b[p][p] = b[p][p] - t * bpq;
    b[q][q] = b[q][q] + t * bpq;
    b[p][q] = 0.0;
    b[q][p] = 0.0;
    b[r][p] = c * brp - s * brq;
    b[p][r] = b[r][p];
    b[r][q] = s * brp + c * brq;
    b[q][r] = b[r][q];
    let vp = vm3[p];
    let vq = vm3[q];
    vm3[p] = c * vp - s * vq;
    vm3[q] = s * vp + c * vq;
}

fn any_orthogonal(a: vec3<f32>) -> vec3<f32> {
    var axis = vec3<f32>(1.0, 0.0, 0.0);
    if (abs(a.x) > abs(a.y) || abs(a.x) > abs(a.z)) {
        if (abs(a.y) <= abs(a.z)) {
            axis = vec3<f32>(0.0, 1.0, 0.0);
        } else {
            axis = vec3<f32>(0.0, 0.0, 1.0);
        }
    }
    return normalize(cross(a, axis));
}

fn rotation(f: mat3x3<f32>) -> mat3x3<f32> {
    // Re-orthonormalise the warm start.
    var a0 = vm3[0];
    let na = length(a0);
    if (!(na > 1e-3)) {
        vm3 = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    } else {
        a0 = a0 / na;
        var a1 = vm3[1] - a0 * dot(a0, vm3[1]);
        if (!(length(a1) > 1e-3)) {
            a1 = any_orthogonal(a0);
        }
        a1 = normalize(a1);
        vm3 = mat3x3<f32>(a0, a1, cross(a0, a1));
    }
    let fv = f * vm3;
    for (var i = 0u; i < 3u; i++) {
        for (var j = 0u; j < 3u; j++) {
            b[i][j] = dot(fv[i], fv[j]);
        }
    }
    for (var sweep = 0u; sweep < 10u; sweep++) {
        let off = b[0][1] * b[0][1] + b[0][2] * b[0][2] + b[1][2] * b[1][2];
        let dg = b[0][0] * b[0][0] + b[1][1] * b[1][1] + b[2][2] * b[2][2];
        if (off <= 1e-13 * dg || off == 0.0) {
            break;
        }
        jacobi_rotate(0u, 1u, 2u);
        jacobi_rotate(0u, 2u, 1u);
        jacobi_rotate(1u, 2u, 0u);
    }
    let lam = vec3<f32>(b[0][0], b[1][1], b[2][2]);
    var i1 = 2u;
    if (lam.x >= lam.y && lam.x >= lam.z) {
        i1 = 0u;
    } else if (lam.y >= lam.z) {
        i1 = 1u;
    }
    let j = (i1 + 1u) % 3u;
    let k = (i1 + 2u) % 3u;
    var i2 = k;
    if (lam[j] >= lam[k]) {
        i2 = j;
    }
    let v1 = vm3[i1];
    let v2 = vm3[i2];
    let f1 = f * v1;
    let n1 = length(f1);
    if (!(n1 > 1e-30)) {
        return mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    }
    let u1 = f1 / n1;
    let f2 = f * v2;
    var w = f2 - u1 * dot(u1, f2);
    if (length(w) <= 1e-5 * n1) {
        w = v2 - u1 * dot(u1, v2);
        if (length(w) <= 1e-3) {
            w = any_orthogonal(u1);
        }
    }
    let u2 = normalize(w);
    let u3 = cross(u1, u2);
    let v3 = cross(v1, v2);
    // R = u1 v1^T + u2 v2^T + u3 v3^T (outer products; columns of R are u * v[c]).
    return mat3x3<f32>(
        u1 * v1.x + u2 * v2.x + u3 * v3.x,
        u1 * v1.y + u2 * v2.y + u3 * v3.y,
        u1 * v1.z + u2 * v2.z + u3 * v3.z,
    );
}

@compute @workgroup_size(64)
fn element_main(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let e = flat_index(id, nwg, 64u);
    if (e >= params.n_elems) {
        return;
    }
    let t = tets[e];
    let nodes = array<u32, 4>(t.x, t.y, t.z, t.w);
    var g: array<vec3<f32>, 4>;
    var f = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    for (var a = 0u; a < 4u; a++) {
        g[a] = vec3<f32>(grads[12u * e + 3u * a], grads[12u * e + 3u * a + 1u], grads[12u * e + 3u * a + 2u]);
        let n = nodes[a];
        let u = vec3<f32>(disp[3u * n], disp[3u * n + 1u], disp[3u * n + 2u]);
        // F += u g^T: column c of u g^T is u * g[c].
        f = f + mat3x3<f32>(u * g[a].x, u * g[a].y, u * g[a].z);
    }
    let det = determinant(f);
    for (var c = 0u; c < 3u; c++) {
        vm3[c] = vec3<f32>(frames[9u * e + 3u * c], frames[9u * e + 3u * c + 1u], frames[9u * e + 3u * c + 2u]);
    }
    let r = rotation(f);
    for (var c = 0u; c < 3u; c++) {
        frames[9u * e + 3u * c] = vm3[c].x;
        frames[9u * e + 3u * c + 1u] = vm3[c].y;
        frames[9u * e + 3u * c + 2u] = vm3[c].z;
    }
    let vl = coef[12u * e];
    let vmu = coef[12u * e + 1u];
    let base = 20u * e;
    for (var a = 0u; a < 4u; a++) {
        let h = r * g[a];
        elem_out[base + 3u * a] = h.x;
        elem_out[base + 3u * a + 1u] = h.y;
        elem_out[base + 3u * a + 2u] = h.z;
    }
    // sym(F R^T) - I, computed as sym((F - R) R^T) to keep small strains accurate in f32.
    let d = (f - r) * transpose(r);
    let tr = d[0][0] + d[1][1] + d[2][2];
    let s_xx = 2.0 * vmu * d[0][0] + vl * tr;
    let s_yy = 2.0 * vmu * d[1][1] + vl * tr;
    let s_zz = 2.0 * vmu * d[2][2] + vl * tr;
    let s_xy = vmu * (d[1][0] + d[0][1]);
    let s_xz = vmu * (d[2][0] + d[0][2]);
    let s_yz = vmu * (d[2][1] + d[1][2]);
    elem_out[base + 12u] = s_xx;
    elem_out[base + 13u] = s_yy;
    elem_out[base + 14u] = s_zz;
    elem_out[base + 15u] = s_xy;
    elem_out[base + 16u] = s_xz;
    elem_out[base + 17u] = s_yz;
    elem_out[base + 18u] = mask[e];
    elem_out[base + 19u] = 0.0;
    if (det <= 0.0) {
        atomicAdd(&counters[0], 1u);
    }
    let sum = s_xx + s_yy + s_zz + s_xy + s_xz + s_yz + det;
    // NaN and infinity are the only values for which x - x != 0.
    if (sum - sum != 0.0) {
        atomicAdd(&counters[1], 1u);
    }
}
