// The contact update's broad phase (src/contact/broad.rs): the free-surface nodes inside some
// instrument's spheres, and the nodes whose positions are always needed (held contact nodes,
// orphans), appended as records with their displacements now and at the last query. Only the
// count and these records come back to the host, not every position. f32, with a margin on
// each radius for the rounding (the host's exact test decides).

struct ContactQuery {
    n_surface: u32,
    n_always: u32,
    n_spheres: u32,
    capacity: u32,
}

// One instrument: the blade's centre at the step's start and the sweep radius; the own-path
// radius base, its factor, and 1 when a last update exists.
struct ContactSphere {
    centre_sweep: vec4<f32>,
    path: vec4<f32>,
}

@group(0) @binding(0) var<storage, read> query: ContactQuery;
@group(0) @binding(1) var<storage, read> spheres: array<ContactSphere>;
@group(0) @binding(2) var<storage, read> nodes: array<u32>;        // surface nodes, then always nodes
@group(0) @binding(3) var<storage, read> rest: array<f32>;
@group(0) @binding(4) var<storage, read> disp: array<f32>;
@group(0) @binding(5) var<storage, read> disp_last: array<f32>;
@group(0) @binding(6) var<storage, read_write> records: array<atomic<u32>>; // [0] count, then 7 per record

// Record: node (bit 31 set for an always node), displacement now (3), at the last query (3).
@compute @workgroup_size(64)
fn contact_broad(@builtin(global_invocation_id) id: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(id, nwg, 64u);
    if (i >= query.n_surface + query.n_always) {
        return;
    }
    let node = nodes[i];
    let u = vec3<f32>(disp[3u * node], disp[3u * node + 1u], disp[3u * node + 2u]);
    let ul = vec3<f32>(disp_last[3u * node], disp_last[3u * node + 1u], disp_last[3u * node + 2u]);
    let always = i >= query.n_surface;
    var keep = always;
    if (!keep) {
        let x = vec3<f32>(rest[3u * node], rest[3u * node + 1u], rest[3u * node + 2u]) + u;
        let moved = length(u - ul);
        for (var s = 0u; s < query.n_spheres; s++) {
            let sp = spheres[s];
            let d = length(x - sp.centre_sweep.xyz);
            let path = (sp.path.x + moved) * sp.path.y;
            if (d <= sp.centre_sweep.w || (sp.path.z != 0.0 && d <= path)) {
                keep = true;
            }
        }
    }
    if (!keep) {
        return;
    }
    let k = atomicAdd(&records[0], 1u);
    if (k >= query.capacity) {
        return;
    }
    let o = 1u + 7u * k;
    atomicStore(&records[o], node | select(0u, 0x80000000u, always));
    for (var c = 0u; c < 3u; c++) {
        atomicStore(&records[o + 1u + c], bitcast<u32>(u[c]));
        atomicStore(&records[o + 4u + c], bitcast<u32>(ul[c]));
    }
}
