//! [`repair`]: the fixes that are safe to make without judgement, and the [`RepairLog`] of what
//! they did.

use std::fmt;

use super::tolerance::{RELATIVE_TOLERANCE, duplicate_representatives, is_flat, tolerance};
use super::topology::{EdgeTable, orient_consistently, orient_outward, repeats_index, sorted};
use crate::Surface;

/// [`repair`] closes holes whose boundary has at most this many edges.
pub const MAX_HOLE_EDGES: usize = 8;

/// Settings for [`repair_with`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RepairOptions {
    /// Close holes whose boundary has at most this many edges.
    pub max_hole_edges: usize,
    /// Positions closer than this fraction of the bounding-box diagonal are merged.
    pub relative_tolerance: f64,
}

impl Default for RepairOptions {
    fn default() -> Self {
        Self { max_hole_edges: MAX_HOLE_EDGES, relative_tolerance: RELATIVE_TOLERANCE }
    }
}

/// What [`repair`] did, step by step.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RepairLog {
    /// Triangles dropped for an index out of range or a non-finite corner.
    pub invalid_triangles_dropped: usize,
    /// Vertices merged into an earlier vertex at the same position.
    pub vertices_merged: usize,
    /// Degenerate triangles dropped (repeated index after merging, or zero area).
    pub degenerate_triangles_dropped: usize,
    /// Extra copies of a triangle dropped.
    pub repeated_triangles_dropped: usize,
    /// Triangles flipped so that neighbours across manifold edges agree.
    pub triangles_flipped_for_consistency: usize,
    /// Manifold edges where no flip can make the neighbours agree (a non-orientable patch such
    /// as a Möbius strip); left as they are.
    pub orientation_conflicts: usize,
    /// Components flipped because their signed volume was negative.
    pub components_flipped_outward: usize,
    /// Holes closed.
    pub holes_closed: usize,
    /// Holes left open: longer than the limit, pinched, or not fillable without a degenerate
    /// triangle.
    pub holes_left_open: usize,
    /// Triangles added to close holes.
    pub triangles_added: usize,
    /// Vertices added to close holes (one at the centroid of each hole of 4 or more edges).
    pub vertices_added: usize,
    /// Vertices dropped because no triangle used them any more.
    pub unreferenced_vertices_dropped: usize,
}

impl RepairLog {
    /// Whether the repair changed nothing.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

impl fmt::Display for RepairLog {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            return write!(f, "repair: nothing to do");
        }
        write!(f, "repair:")?;
        let lines = [
            (self.invalid_triangles_dropped, "invalid triangles dropped"),
            (self.vertices_merged, "duplicate vertices merged"),
            (self.degenerate_triangles_dropped, "degenerate triangles dropped"),
            (self.repeated_triangles_dropped, "repeated triangles dropped"),
            (self.triangles_flipped_for_consistency, "triangles flipped for consistent winding"),
            (self.orientation_conflicts, "edges left inconsistent (non-orientable)"),
            (self.components_flipped_outward, "components flipped to face outward"),
            (self.holes_closed, "holes closed"),
            (self.holes_left_open, "holes left open"),
            (self.triangles_added, "triangles added"),
            (self.vertices_added, "vertices added"),
            (self.unreferenced_vertices_dropped, "unreferenced vertices dropped"),
        ];
        for (count, what) in lines {
            if count > 0 {
                write!(f, "\n  {what}: {count}")?;
            }
        }
        Ok(())
    }
}

/// Repairs a surface with the default [`RepairOptions`]; see [`repair_with`].
pub fn repair(surface: &Surface) -> (Surface, RepairLog) {
    repair_with(surface, &RepairOptions::default())
}

/// Repairs what can be repaired without judgement, in this order: drops invalid triangles;
/// merges duplicate vertices (each into the lowest-numbered vertex at its position); drops
/// degenerate and repeated triangles; makes the winding consistent in each patch connected
/// through manifold edges (breadth-first, flipping the minority); closes holes of at most
/// `max_hole_edges` edges (one triangle for three edges, otherwise a fan around a new vertex at
/// the loop's centroid); flips each connected component whose signed volume is negative (a
/// hollow object's inner wall is therefore turned outward too); drops unreferenced vertices,
/// keeping the order of the others.
pub fn repair_with(surface: &Surface, options: &RepairOptions) -> (Surface, RepairLog) {
    let mut log = RepairLog::default();
    let n = surface.vertices.len();
    let finite: Vec<bool> = surface.vertices.iter().map(|p| p.iter().all(|c| c.is_finite())).collect();
    let tol = tolerance(&surface.vertices, &finite, options.relative_tolerance);
    let mut vertices = surface.vertices.clone();

    let mut tris: Vec<[u32; 3]> = surface
        .triangles
        .iter()
        .copied()
        .filter(|t| t.iter().all(|&i| (i as usize) < n && finite[i as usize]))
        .collect();
    log.invalid_triangles_dropped = surface.triangles.len() - tris.len();

    let representative = duplicate_representatives(&vertices, &finite, tol);
    log.vertices_merged = representative.iter().enumerate().filter(|&(i, &r)| r as usize != i).count();
    for t in &mut tris {
        *t = t.map(|i| representative[i as usize]);
    }

    let before = tris.len();
    tris.retain(|t| !repeats_index(t) && !is_flat(&t.map(|i| vertices[i as usize]), tol));
    log.degenerate_triangles_dropped = before - tris.len();

    let before = tris.len();
    let mut seen = std::collections::HashSet::with_capacity(tris.len());
    tris.retain(|t| seen.insert(sorted(t)));
    log.repeated_triangles_dropped = before - tris.len();

    let (flipped, conflicts) = orient_consistently(&mut tris);
    log.triangles_flipped_for_consistency = flipped;
    log.orientation_conflicts = conflicts;

    close_holes(&mut vertices, &mut tris, options.max_hole_edges, tol, &mut log);

    log.components_flipped_outward = orient_outward(&vertices, &mut tris);

    let mut new_index = vec![u32::MAX; vertices.len()];
    for t in &tris {
        for &i in t {
            new_index[i as usize] = 0;
        }
    }
    let mut kept = Vec::with_capacity(vertices.len());
    for (i, p) in vertices.iter().enumerate() {
        if new_index[i] == 0 {
            new_index[i] = kept.len() as u32;
            kept.push(*p);
        }
    }
    log.unreferenced_vertices_dropped = vertices.len() - kept.len();
    for t in &mut tris {
        *t = t.map(|i| new_index[i as usize]);
    }
    (Surface { vertices: kept, triangles: tris }, log)
}

/// Closes boundary loops of at most `max_edges` edges (after the winding is consistent, so each
/// boundary edge has a direction from its triangle).
fn close_holes(
    vertices: &mut Vec<[f64; 3]>,
    tris: &mut Vec<[u32; 3]>,
    max_edges: usize,
    tol: f64,
    log: &mut RepairLog,
) {
    let edges = EdgeTable::new(tris);
    // Boundary half-edges, directed as their triangle uses them.
    let mut half: Vec<[u32; 2]> = edges
        .groups()
        .filter(|g| g.len() == 1)
        .map(|g| if g[0].forward { [g[0].lo, g[0].hi] } else { [g[0].hi, g[0].lo] })
        .collect();
    if half.is_empty() {
        return;
    }
    half.sort_unstable();
    let out_of = |v: u32| {
        let lo = half.partition_point(|e| e[0] < v);
        let hi = half.partition_point(|e| e[0] <= v);
        lo..hi
    };
    let mut used = vec![false; half.len()];
    let mut new_tris = Vec::new();
    for first in 0..half.len() {
        if used[first] {
            continue;
        }
        used[first] = true;
        let start = half[first][0];
        let mut ring = vec![start];
        let mut cur = half[first][1];
        let mut simple = true;
        while cur != start {
            let outs = out_of(cur);
            if outs.len() != 1 || used[outs.start] {
                simple = false;
                // Use up whatever is left of this chain so that it is counted once.
                for e in outs {
                    used[e] = true;
                }
                break;
            }
            used[outs.start] = true;
            ring.push(cur);
            cur = half[outs.start][1];
        }
        if !simple || ring.len() > max_edges || ring.len() < 3 {
            log.holes_left_open += 1;
            continue;
        }
        // The existing triangles use ring[i] -> ring[i+1]; the patch uses the reverse.
        let k = ring.len();
        let mut patch: Vec<[u32; 3]> = Vec::new();
        let mut extra = None;
        if k == 3 {
            patch.push([ring[2], ring[1], ring[0]]);
        } else {
            let mut c = [0.0; 3];
            for &v in &ring {
                for (a, b) in c.iter_mut().zip(vertices[v as usize]) {
                    *a += b / k as f64;
                }
            }
            let m = vertices.len() as u32;
            extra = Some(c);
            for i in 0..k {
                patch.push([ring[(i + 1) % k], ring[i], m]);
            }
        }
        let new_vertex = vertices.len() as u32;
        let position = |i: u32| match extra {
            Some(c) if i == new_vertex => c,
            _ => vertices[i as usize],
        };
        if patch.iter().any(|t| is_flat(&t.map(position), tol)) {
            log.holes_left_open += 1;
            continue;
        }
        if let Some(c) = extra {
            vertices.push(c);
            log.vertices_added += 1;
        }
        log.holes_closed += 1;
        log.triangles_added += patch.len();
        new_tris.extend(patch);
    }
    tris.extend(new_tris);
}
