//! The contact update's broad phase on the GPU (`contact.wgsl`): answers a [`ContactQuery`]
//! with the records of the nodes it names, so that a step downloads those nodes' positions and
//! not every position. The buffers are made at the first query (a scene without contact or
//! fracture has none) and never grow: the node list holds every node twice at most (as a
//! surface node and as an always-needed one).

use super::buffers::{Buffers, zeros};
use super::kernels::{Kernel, Pass, Pipelines};
use crate::contact::{ContactQuery, GatheredPositions};

/// u32 words per record: the node (bit 31: an always-needed node), its displacement now and
/// at the last query.
pub(crate) const RECORD_WORDS: usize = 7;

/// Most instruments a scene's query holds without binding a larger sphere buffer.
const SPHERES: usize = 16;

/// Relative and absolute (metres) margins on each radius for the f32 test: positions are
/// `rest + u` in f32 on the GPU, within about 1e-8 m of the host's f64 sums on a scene of
/// tenths of a metre.
const MARGIN_REL: f64 = 1e-5;
const MARGIN_ABS_M: f64 = 1e-6;

/// Writes of a query: (buffer, byte offset, bytes).
pub(crate) type Uploads<'a> = Vec<(&'a wgpu::Buffer, u64, Vec<u8>)>;

/// The broad phase's buffers and pass.
pub(crate) struct ContactGather {
    query: wgpu::Buffer,
    spheres: wgpu::Buffer,
    nodes: wgpu::Buffer,
    /// Displacements at the last query (copied from the state after each query).
    pub(crate) disp_last: wgpu::Buffer,
    /// `[count, records...]`.
    pub(crate) records: wgpu::Buffer,
    pub(crate) pass: Pass,
    /// Records the buffer holds (twice the nodes).
    pub(crate) capacity: usize,
    /// The surface list as uploaded (at the front of `nodes`).
    surface: Vec<u32>,
    /// Records read with the count (from the last query's count), so that one read-back
    /// usually answers.
    pub(crate) expect: usize,
}

impl ContactGather {
    /// The buffers for a scene of `n` nodes, bound to `b`'s positions.
    pub(crate) fn new(dev: &wgpu::Device, k: &Pipelines, b: &Buffers, n: usize) -> Self {
        let capacity = 2 * n;
        let query = zeros(dev, "contact query", 16);
        let spheres = zeros(dev, "contact spheres", 32 * SPHERES);
        let nodes = zeros(dev, "contact nodes", 4 * capacity);
        let disp_last = zeros(dev, "contact disp_last", 12 * n);
        let records = zeros(dev, "contact records", 4 + 4 * RECORD_WORDS * capacity);
        let pass = k.pass(
            dev,
            Kernel::ContactBroad,
            super::kernels::Threads::One,
            &[(0, &query), (1, &spheres), (2, &nodes), (3, &b.rest), (4, &b.disp), (5, &disp_last), (6, &records)],
        );
        Self { query, spheres, nodes, disp_last, records, pass, capacity, surface: Vec::new(), expect: 64 }
    }

    /// Records the broad phase over `threads` query nodes (after [`ContactGather::uploads`]).
    pub(crate) fn record(&self, enc: &mut wgpu::CommandEncoder, k: &Pipelines, threads: u32) {
        let mut cp = enc.begin_compute_pass(&Default::default());
        k.record(&mut cp, &self.pass, threads);
    }

    /// The uploads of `q` as (buffer, offset, bytes), and the thread count: the surface list
    /// only when it changed, then the always-needed nodes, the spheres and the counts. `None`
    /// when the query has more instruments than the sphere buffer holds, or more nodes than
    /// the node buffer.
    pub(crate) fn uploads(&mut self, q: &ContactQuery<'_>) -> Option<(Uploads<'_>, u32)> {
        if q.spheres.len() > SPHERES || q.surface.len() + q.always.len() > self.capacity {
            return None;
        }
        let mut out = Vec::new();
        if self.surface != q.surface {
            self.surface = q.surface.to_vec();
            if !q.surface.is_empty() {
                out.push((&self.nodes, 0, bytemuck::cast_slice(q.surface).to_vec()));
            }
        }
        if !q.always.is_empty() {
            out.push((&self.nodes, 4 * q.surface.len() as u64, bytemuck::cast_slice(&q.always).to_vec()));
        }
        let widen = |r: f64| if r.is_finite() { (r * (1.0 + MARGIN_REL) + MARGIN_ABS_M) as f32 } else { f32::MAX };
        let spheres: Vec<f32> = q
            .spheres
            .iter()
            .flat_map(|s| {
                let (base, factor, has) = match s.path {
                    Some((base, factor)) => (widen(base), (factor * (1.0 + MARGIN_REL)) as f32, 1.0),
                    None => (0.0, 0.0, 0.0),
                };
                let c = s.centre_m.map(|v| v as f32);
                [c[0], c[1], c[2], widen(s.sweep_radius_m), base, factor, has, 0.0]
            })
            .collect();
        if !spheres.is_empty() {
            out.push((&self.spheres, 0, bytemuck::cast_slice(&spheres).to_vec()));
        }
        let threads = (q.surface.len() + q.always.len()) as u32;
        let counts = [q.surface.len() as u32, q.always.len() as u32, q.spheres.len() as u32, self.capacity as u32];
        out.push((&self.query, 0, bytemuck::cast_slice(&counts).to_vec()));
        out.push((&self.records, 0, vec![0; 4]));
        Some((out, threads))
    }
}

/// The positions of the records `words` (7 per record), with the rest positions added.
pub(crate) fn decode(words: &[u32], rest: &[[f64; 3]]) -> GatheredPositions {
    let mut records: Vec<(u32, bool, [f64; 3], [f64; 3])> = words
        .chunks_exact(RECORD_WORDS)
        .map(|w| {
            let node = w[0] & 0x7fff_ffff;
            let at = |k: usize| std::array::from_fn(|c| rest[node as usize][c] + f64::from(f32::from_bits(w[k + c])));
            (node, w[0] & 0x8000_0000 != 0, at(1), at(4))
        })
        .collect();
    records.sort_unstable_by_key(|r| (r.0, r.1));
    let mut g = GatheredPositions::default();
    g.candidates.extend(records.iter().filter(|r| !r.1).map(|r| r.0));
    for (node, _, now, last) in records {
        if g.nodes.last() != Some(&node) {
            g.nodes.push(node);
            g.now.push(now);
            g.last.push(last);
        }
    }
    g
}
