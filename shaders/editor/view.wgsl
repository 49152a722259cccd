// The editor's viewport: tissue surface (smooth shaded from the boundary's vertex normals,
// flat where a vertex has none; per-face colours), a translucent overlay (the scan), lines (wireframe,
// instruments, markers, force arrows). Positions come from storage buffers: the rest positions
// and the displacements, which during a GPU preview are the simulator's own buffer (nothing is
// copied back to the CPU). A vertex names a node (offset added: crosses at fixed nodes) or, with
// node = 0xffffffff, an absolute position (instruments, arrows).

struct View {
    view_proj: mat4x4<f32>,
    // Light direction (towards the light), world frame, w unused: a head light, from the
    // camera's side.
    light: vec4<f32>,
    // x: displacement scale (0 at rest, 1 simulated); y: 1 colours by displacement magnitude
    // (the simulator's buffer, so the GPU preview needs no download for it); z: the magnitude
    // shown red.
    params: vec4<f32>,
}

@group(0) @binding(0) var<uniform> view: View;
@group(0) @binding(1) var<storage, read> rest: array<f32>;
@group(0) @binding(2) var<storage, read> disp: array<f32>;

struct VertexIn {
    @location(0) node: u32,
    @location(1) offset: vec3<f32>,
    @location(2) colour: vec4<f32>,
    @location(3) normal: vec3<f32>,
}

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) colour: vec4<f32>,
    @location(2) normal: vec3<f32>,
}

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var p = v.offset;
    if v.node != 0xffffffffu {
        let i = 3u * v.node;
        p += vec3<f32>(rest[i], rest[i + 1u], rest[i + 2u]) + view.params.x * vec3<f32>(disp[i], disp[i + 1u], disp[i + 2u]);
    }
    var out: VertexOut;
    out.clip = view.view_proj * vec4<f32>(p, 1.0);
    out.world = p;
    out.colour = v.colour;
    out.normal = v.normal;
    if view.params.y > 0.5 && v.node != 0xffffffffu {
        let i = 3u * v.node;
        let d = vec3<f32>(disp[i], disp[i + 1u], disp[i + 2u]);
        out.colour = vec4<f32>(colour_map(length(d) / max(view.params.z, 1e-12)), 1.0);
    }
    return out;
}

// Blue (0) - cyan - green - yellow - red (1).
fn colour_map(t: f32) -> vec3<f32> {
    let s = clamp(t, 0.0, 1.0) * 4.0;
    let r = clamp(s - 2.0, 0.0, 1.0);
    let g = clamp(s, 0.0, 1.0) - clamp(s - 3.0, 0.0, 1.0);
    let b = 1.0 - clamp(s - 1.0, 0.0, 1.0);
    return vec3<f32>(r, g, b);
}

// Smooth shading from the interpolated vertex normal; flat, from the screen-space derivatives
// of the world position, where the vertex has none. Two-sided, so clipped interiors light too;
// a little specular highlight shows the curvature of the cortex.
@fragment
fn fs_lit(v: VertexOut) -> @location(0) vec4<f32> {
    let flat_n = normalize(cross(dpdx(v.world), dpdy(v.world)));
    var n = flat_n;
    if dot(v.normal, v.normal) > 0.25 {
        n = normalize(v.normal);
    }
    let l = normalize(view.light.xyz);
    let diffuse = abs(dot(n, l));
    let specular = pow(diffuse, 32.0);
    return vec4<f32>(v.colour.rgb * (0.3 + 0.7 * diffuse) + vec3<f32>(0.12 * specular), 1.0);
}

@fragment
fn fs_flat(v: VertexOut) -> @location(0) vec4<f32> {
    return v.colour;
}
