//! Connectivity of a triangle list: union-find components, the table of edge uses (boundary,
//! non-manifold and inconsistently wound edges), boundary loops, non-manifold vertices, and the
//! orientation fixes (consistent winding, components turned outward).

use std::collections::HashMap;

use crate::geometry::cone_signed_volume;

/// Whether the triangle names one vertex twice (or three times).
pub(super) fn repeats_index(t: &[u32; 3]) -> bool {
    t[0] == t[1] || t[1] == t[2] || t[0] == t[2]
}

/// The triangle's indices ascending: one key for both windings.
pub(super) fn sorted(t: &[u32; 3]) -> [u32; 3] {
    let mut s = *t;
    s.sort_unstable();
    s
}

/// Disjoint sets of `0..n` with path halving; each set's root is its lowest member.
pub(super) struct UnionFind {
    parent: Vec<u32>,
}

impl UnionFind {
    /// `n` singletons.
    pub(super) fn new(n: usize) -> Self {
        Self { parent: (0..n as u32).collect() }
    }

    /// The root of `x`'s set.
    pub(super) fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let p = self.parent[x as usize];
            self.parent[x as usize] = self.parent[p as usize];
            x = self.parent[x as usize];
        }
        x
    }

    /// Joins the sets of `a` and `b`.
    pub(super) fn union(&mut self, a: u32, b: u32) {
        let (a, b) = (self.find(a), self.find(b));
        if a != b {
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            self.parent[hi as usize] = lo;
        }
    }
}

/// One use of an undirected edge `lo < hi` by triangle `tri`, in the direction lo -> hi
/// (`forward`) or hi -> lo.
#[derive(Clone, Copy)]
pub(super) struct EdgeUse {
    pub(super) lo: u32,
    pub(super) hi: u32,
    pub(super) tri: u32,
    pub(super) forward: bool,
}

/// Every edge use of a triangle list, sorted so that the uses of one edge are adjacent.
pub(super) struct EdgeTable {
    uses: Vec<EdgeUse>,
}

impl EdgeTable {
    /// The edge uses of `tris` (edges between equal indices left out).
    pub(super) fn new(tris: &[[u32; 3]]) -> Self {
        let mut uses = Vec::with_capacity(3 * tris.len());
        for (t, tri) in tris.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                if a == b {
                    continue;
                }
                uses.push(EdgeUse { lo: a.min(b), hi: a.max(b), tri: t as u32, forward: a < b });
            }
        }
        uses.sort_unstable_by_key(|e| (u64::from(e.lo) << 32) | u64::from(e.hi));
        Self { uses }
    }

    /// The uses of each distinct edge, one slice per edge.
    pub(super) fn groups(&self) -> impl Iterator<Item = &[EdgeUse]> {
        self.uses.chunk_by(|a, b| a.lo == b.lo && a.hi == b.hi)
    }

    /// Distinct edges.
    pub(super) fn count(&self) -> usize {
        self.groups().count()
    }
}

/// Independent loops in the graph of boundary edges: per connected piece, its cyclomatic number
/// E - V + 1, and at least one.
pub(super) fn count_boundary_loops(n: usize, boundary: &[[u32; 2]]) -> usize {
    if boundary.is_empty() {
        return 0;
    }
    let mut uf = UnionFind::new(n);
    for e in boundary {
        uf.union(e[0], e[1]);
    }
    let mut pieces: HashMap<u32, (i64, i64)> = HashMap::new(); // root -> (edges, vertices)
    for e in boundary {
        pieces.entry(uf.find(e[0])).or_default().0 += 1;
    }
    let mut counted = vec![false; n];
    for e in boundary {
        for &v in e {
            if !counted[v as usize] {
                counted[v as usize] = true;
                pieces.entry(uf.find(v)).or_default().1 += 1;
            }
        }
    }
    pieces.values().map(|&(e, v)| (e - v + 1).max(1) as usize).sum()
}

/// Vertices whose incident triangles fall into more than one fan (triangles around the vertex
/// connected through the edges at the vertex).
pub(super) fn count_non_manifold_vertices(n: usize, tris: &[[u32; 3]]) -> usize {
    let mut start = vec![0u32; n + 1];
    for t in tris {
        for &i in t {
            start[i as usize + 1] += 1;
        }
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut around = vec![0u32; start[n] as usize];
    for (ti, t) in tris.iter().enumerate() {
        for &i in t {
            around[fill[i as usize] as usize] = ti as u32;
            fill[i as usize] += 1;
        }
    }
    let mut count = 0;
    let mut spokes: Vec<(u32, u32)> = Vec::new();
    let mut parent: Vec<u32> = Vec::new();
    for v in 0..n {
        let incident = &around[start[v] as usize..start[v + 1] as usize];
        if incident.len() < 2 {
            continue;
        }
        spokes.clear();
        for (local, &t) in incident.iter().enumerate() {
            for &w in &tris[t as usize] {
                if w as usize != v {
                    spokes.push((w, local as u32));
                }
            }
        }
        spokes.sort_unstable();
        parent.clear();
        parent.extend(0..incident.len() as u32);
        fn root(parent: &mut [u32], mut x: u32) -> u32 {
            while parent[x as usize] != x {
                parent[x as usize] = parent[parent[x as usize] as usize];
                x = parent[x as usize];
            }
            x
        }
        for w in spokes.windows(2) {
            if w[0].0 == w[1].0 {
                let (a, b) = (root(&mut parent, w[0].1), root(&mut parent, w[1].1));
                if a != b {
                    parent[a.max(b) as usize] = a.min(b);
                }
            }
        }
        let fans = (0..incident.len() as u32).filter(|&i| root(&mut parent, i) == i).count();
        if fans > 1 {
            count += 1;
        }
    }
    count
}

/// Flips triangles so that every manifold edge is used once in each direction where possible.
/// Returns (triangles flipped, conflicting edges).
pub(super) fn orient_consistently(tris: &mut [[u32; 3]]) -> (usize, usize) {
    let edges = EdgeTable::new(tris);
    // Neighbours across manifold edges, and whether they use the edge in the same direction.
    let mut degree = vec![0u32; tris.len() + 1];
    for g in edges.groups() {
        if g.len() == 2 {
            degree[g[0].tri as usize + 1] += 1;
            degree[g[1].tri as usize + 1] += 1;
        }
    }
    for i in 0..tris.len() {
        degree[i + 1] += degree[i];
    }
    let start = degree;
    let mut fill = start.clone();
    let mut adjacency = vec![(0u32, false); start[tris.len()] as usize];
    for g in edges.groups() {
        if g.len() == 2 {
            let same = g[0].forward == g[1].forward;
            for (a, b) in [(g[0].tri, g[1].tri), (g[1].tri, g[0].tri)] {
                adjacency[fill[a as usize] as usize] = (b, same);
                fill[a as usize] += 1;
            }
        }
    }
    let mut flip = vec![false; tris.len()];
    let mut visited = vec![false; tris.len()];
    let mut conflicts = 0;
    let mut queue = std::collections::VecDeque::new();
    let mut patch = Vec::new();
    for seed in 0..tris.len() {
        if visited[seed] {
            continue;
        }
        visited[seed] = true;
        patch.clear();
        queue.push_back(seed);
        while let Some(t) = queue.pop_front() {
            patch.push(t);
            for &(u, same) in &adjacency[start[t] as usize..start[t + 1] as usize] {
                let u = u as usize;
                let wanted = flip[t] ^ same;
                if !visited[u] {
                    visited[u] = true;
                    flip[u] = wanted;
                    queue.push_back(u);
                } else if flip[u] != wanted && t < u {
                    conflicts += 1;
                }
            }
        }
        // Keep the majority's winding.
        let flipped = patch.iter().filter(|&&t| flip[t]).count();
        if 2 * flipped > patch.len() {
            for &t in &patch {
                flip[t] = !flip[t];
            }
        }
    }
    let mut count = 0;
    for (t, f) in tris.iter_mut().zip(&flip) {
        if *f {
            t.swap(1, 2);
            count += 1;
        }
    }
    (count, conflicts)
}

/// Flips every connected component whose signed volume is negative; returns how many.
pub(super) fn orient_outward(vertices: &[[f64; 3]], tris: &mut [[u32; 3]]) -> usize {
    let mut uf = UnionFind::new(vertices.len());
    for t in tris.iter() {
        uf.union(t[0], t[1]);
        uf.union(t[0], t[2]);
    }
    // Measured from a vertex of the component (its root): exact for a closed component wherever
    // it is, and without the cancellation of measuring from a far-away origin.
    let mut volume: HashMap<u32, f64> = HashMap::new();
    for t in tris.iter() {
        let root = uf.find(t[0]);
        *volume.entry(root).or_default() +=
            cone_signed_volume(&t.map(|i| vertices[i as usize]), vertices[root as usize]);
    }
    for t in tris.iter_mut() {
        if volume.get(&uf.find(t[0])).is_some_and(|v| *v < 0.0) {
            t.swap(1, 2);
        }
    }
    volume.values().filter(|v| **v < 0.0).count()
}
