// Shared declarations for every Fissure compute kernel. Prepended to each kernel's source.

// Scene and step constants; mirrored by `GpuParams` in src/backend/gpu/mod.rs (size and
// offsets checked by a test).
struct Params {
    n_nodes: u32,
    n_elems: u32,
    n_upper: u32,
    n_fixed: u32,
    // A = c_k K + c_m M
    c_k: f32,
    c_m: f32,
    dt: f32,
    use_gravity: u32,
    gravity_x: f32,
    gravity_y: f32,
    gravity_z: f32,
    n_partials: u32,
    max_iter: u32,
    // (rel_tol |b|)^2 is computed on the GPU from this relative tolerance.
    rel_tol: f32,
    n_dofs: u32,
    // 0 none, 1 Jacobi, 2 block-Jacobi, 3 multigrid, 4 multigrid with the sliding nodes' correction
    precond_kind: u32,
    // 0: CG from zero, 1: from the last velocity, 2: extrapolated from the last two
    warm_start: u32,
    // Absolute residual floor (see Model::residual_floor).
    abs_tol: f32,
    // Sliding contact nodes (slide.wgsl).
    n_slides: u32,
    // Nodes of the multigrid cycle's sliding correction (mg_slide.wgsl): those sliding now and
    // those whose spring the hierarchy's matrix carried.
    n_corrected: u32,
}

// Scalars of the PCG loop, kept on the GPU between iterations.
struct CgScalars {
    rz: f32,
    pq: f32,
    alpha: f32,
    beta: f32,
    rr: f32,
    bnorm2: f32,
    rr0: f32,
    done: u32,
    iterations: u32,
    breakdown: u32,
    // 1 when this solve's warm start was dropped for zero (reduce_start).
    zero_start: u32,
    _pad1: u32,
}

// Global invocation index for 1-D work dispatched as a 2-D grid of 64-wide workgroups.
fn flat_index(id: vec3<u32>, nwg: vec3<u32>, wg_size: u32) -> u32 {
    return id.x + id.y * nwg.x * wg_size;
}
