//! Checking a tetrahedral mesh read from a file before it is simulated: what the surface path's
//! mesher guarantees by construction (every node used, every tetrahedron positive and not flat)
//! is checked here, repaired where the repair is unambiguous, and reported.
//!
//! - Nodes no tetrahedron uses are dropped (they would have no mass and make the system
//!   singular), with a warning giving the count.
//! - A tetrahedron on the same four corners as an earlier one is dropped, with a warning (it
//!   would double the element's stiffness and mass; Gmsh writes an element once per physical
//!   group it is in); where the copies' region ids differ, the first's is kept.
//! - Inverted tetrahedra (negative volume in the file's corner order) are flipped, with a
//!   warning; a file whose every tetrahedron is inverted uses the other corner convention.
//! - A mesh whose extent is outside [`MIN_EXTENT`] to [`MAX_EXTENT`] in its unit is refused.
//! - A tetrahedron with a repeated corner, or flat (volume at most [`FLAT_VOLUME`] times its
//!   longest edge cubed), is refused: it has no stiffness to give, and dropping it would open a
//!   hole. The error names the first one (file order) and counts them all.
//! - Reported: dihedral angle range and how many tetrahedra have one under
//!   [`SLIVER_DIHEDRAL_DEG`], the radius-ratio histogram, volume, connected pieces, boundary
//!   faces, faces shared by more than two tetrahedra (overlaps), nodes at another node's
//!   position (a seam: warned, not merged, since a cut may be meant), and the regions with
//!   their tetrahedron counts and volumes.

use std::collections::BTreeMap;
use std::path::Path;

use rayon::prelude::*;

use crate::check::{
    MAX_REPORTED_INTERSECTIONS, RELATIVE_TOLERANCE, coincident_representatives, self_intersecting_pairs,
};
use crate::geometry::{norm, sub, tet_signed_volume};
use crate::import::{FileRegions, ImportError, VolumeMesh};
use crate::stuffing::{TetMeshOut, TetQuality, tet_quality};

/// A tetrahedron whose volume is at most this times its longest edge cubed is flat (a regular
/// tetrahedron's is 0.118; TetGen's worst slivers seen here, 0.8 degrees, about 1e-3).
pub const FLAT_VOLUME: f64 = 1e-12;

/// A volume mesh's bounding-box diagonal is refused outside `MIN_EXTENT..=MAX_EXTENT` in its
/// file's unit: no unit makes tissue of it, and its figures overflow or underflow.
pub const MIN_EXTENT: f64 = 1e-12;
/// See [`MIN_EXTENT`].
pub const MAX_EXTENT: f64 = 1e12;

/// Dihedral angles under this are counted as slivers in the report.
pub const SLIVER_DIHEDRAL_DEG: f64 = 5.0;

/// What checking a volume mesh found. Lengths are in the file's unit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VolumeReport {
    /// Nodes kept.
    pub nodes: usize,
    /// Tetrahedra.
    pub tets: usize,
    /// Nodes no tetrahedron used, dropped.
    pub unused_nodes: usize,
    /// Tetrahedra that were inverted, flipped.
    pub inverted: usize,
    /// Tetrahedra on the corners of an earlier one, dropped.
    pub repeated: usize,
    /// Smallest dihedral angle, degrees.
    pub min_dihedral_deg: f64,
    /// Largest dihedral angle, degrees.
    pub max_dihedral_deg: f64,
    /// Tetrahedra with a dihedral angle under [`SLIVER_DIHEDRAL_DEG`].
    pub slivers: usize,
    /// Radius ratio histogram over [0, 1] in 10 bins.
    pub radius_ratio_histogram: [usize; 10],
    /// Total volume.
    pub volume: f64,
    /// Bounding box.
    pub bounds: ([f64; 3], [f64; 3]),
    /// Connected pieces (tetrahedra joined through shared nodes).
    pub pieces: usize,
    /// Faces on the boundary (in one tetrahedron).
    pub boundary_faces: usize,
    /// Faces in more than two tetrahedra (overlapping elements).
    pub overlapping_faces: usize,
    /// Faces in two tetrahedra that lie on the same side of it: the mesh folds over there, and
    /// the two overlap.
    pub folded_faces: usize,
    /// Pairs of boundary faces that cross or touch away from a shared corner: pieces of the
    /// mesh pass into each other (the search stops at [`MAX_REPORTED_INTERSECTIONS`] pairs of
    /// each kind, and then says "or more"). Coincident nodes count as one corner, so a seam's
    /// faces, which touch by design, are not counted; a part passing through another across a
    /// seam is.
    pub boundary_crossings: usize,
    /// Whether the boundary search stopped at its cap.
    pub boundary_crossings_capped: bool,
    /// Nodes at the position of a lower-numbered node (within [`RELATIVE_TOLERANCE`] of the
    /// bounding-box diagonal): the tetrahedra around the two are not joined there.
    pub coincident_nodes: usize,
    /// Where the region ids came from, if the file has them.
    pub region_source: Option<String>,
    /// Region id, tetrahedra, volume.
    pub regions: Vec<(i64, usize, f64)>,
}

impl std::fmt::Display for VolumeReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "volume mesh: {} nodes, {} tetrahedra", self.nodes, self.tets)?;
        let (lo, hi) = self.bounds;
        let diagonal = (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt();
        writeln!(f, "bounding box {lo:?} to {hi:?} in the file's unit (diagonal {diagonal:.6e})")?;
        writeln!(
            f,
            "repaired: {} unused nodes dropped, {} inverted tetrahedra flipped, {} repeated tetrahedra dropped",
            self.unused_nodes, self.inverted, self.repeated
        )?;
        writeln!(
            f,
            "dihedral angles {:.1} .. {:.1} degrees; {} tetrahedra with one under {SLIVER_DIHEDRAL_DEG} degrees",
            self.min_dihedral_deg, self.max_dihedral_deg, self.slivers
        )?;
        writeln!(f, "radius ratio histogram (0..1 in tenths): {:?}", self.radius_ratio_histogram)?;
        write!(
            f,
            "volume {:.6e} in {} connected piece(s); {} boundary faces, {} faces shared by more than two tetrahedra; {} nodes at another node's position",
            self.volume, self.pieces, self.boundary_faces, self.overlapping_faces, self.coincident_nodes
        )?;
        let more = if self.boundary_crossings_capped { " or more" } else { "" };
        let crossings = format!("{}{more} pairs", self.boundary_crossings);
        write!(
            f,
            "\ninterpenetration: {} faces with both tetrahedra on one side (folds); boundary faces crossing each other: {crossings}",
            self.folded_faces
        )?;
        match &self.region_source {
            Some(source) => {
                write!(f, "\nregions (from {source}):")?;
                let lines: Vec<(f64, String)> = self
                    .regions
                    .iter()
                    .map(|(id, n, v)| (*n as f64, format!("{id}: {n} tetrahedra, volume {v:.6e}")))
                    .collect();
                write!(f, "{}", crate::listing::capped_lines(&lines, "tetrahedra"))?;
            }
            None => write!(f, "\nregions: none in the file")?,
        }
        Ok(())
    }
}

/// A checked volume mesh: positive tetrahedra over used nodes, the file's region ids, the
/// report and the warnings to show.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckedVolume {
    /// Nodes (file unit) and positively oriented tetrahedra, in file order.
    pub mesh: TetMeshOut,
    /// The file's region id of each tetrahedron.
    pub regions: Option<Vec<i64>>,
    /// The length unit the file records, in metres (`None`: not recorded).
    pub metres_per_unit: Option<f64>,
    /// The figures.
    pub report: VolumeReport,
    /// What was repaired or looks wrong, as sentences.
    pub warnings: Vec<String>,
}

/// Checks and repairs `mesh`, read from `path` (named in errors and warnings); see the
/// [module](self) docs.
pub fn check_volume(path: &Path, mesh: VolumeMesh) -> Result<CheckedVolume, ImportError> {
    let VolumeMesh { nodes, mut tets, mut regions, notes, metres_per_unit } = mesh;
    let mut warnings = notes;
    let invalid = |at: String, problem: String| ImportError::Invalid { path: path.to_owned(), at, problem };
    // Flat and repeated-corner tetrahedra: refused, the first named.
    let flat: Vec<usize> = (0..tets.len())
        .into_par_iter()
        .filter(|&t| {
            let c = tets[t];
            let repeated = (0..4).any(|i| (i + 1..4).any(|j| c[i] == c[j]));
            // NaN (edges that overflow) counts as flat too.
            repeated || !(normalised_volume(c.map(|n| nodes[n as usize])).abs() > FLAT_VOLUME)
        })
        .collect();
    if let Some(&first) = flat.first() {
        let c = tets[first];
        let what = if (0..4).any(|i| (i + 1..4).any(|j| c[i] == c[j])) { "repeat a node" } else { "lie in one plane" };
        return Err(invalid(
            format!("tetrahedron {first} (file order)"),
            format!(
                "its corners {c:?} {what}: expected four distinct corners enclosing a volume above {FLAT_VOLUME:e} x the longest edge cubed; {} such tetrahedra in all (remove them or re-mesh)",
                flat.len()
            ),
        ));
    }
    // A mesh far outside any unit's range of sizes: its volumes and angles would overflow or
    // underflow in the figures and the simulation (1e120 gave a volume of inf, 1e-120 angles
    // of 0), and no unit makes it tissue.
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for &n in tets.iter().flatten() {
        for k in 0..3 {
            lo[k] = lo[k].min(nodes[n as usize][k]);
            hi[k] = hi[k].max(nodes[n as usize][k]);
        }
    }
    // (No tetrahedra: the readers refuse that first.)
    let diagonal = if tets.is_empty() { 1.0 } else { norm(sub(hi, lo)) };
    if !(MIN_EXTENT..=MAX_EXTENT).contains(&diagonal) {
        return Err(invalid(
            "nodes".into(),
            format!(
                "the mesh spans {diagonal:e} in the file's unit (bounding box {lo:?} to {hi:?}): expected {MIN_EXTENT:e} to {MAX_EXTENT:e} (wrong units, or corrupt coordinates)"
            ),
        ));
    }
    // Repeated: a tetrahedron on the corners of an earlier one is dropped, the first kept.
    let repeated = repeated_tets(&tets);
    if let Some(&(t, of)) = repeated.first() {
        let ids = regions.as_ref().map(|r| &r.ids);
        let differ = ids.map_or(0, |ids| repeated.iter().filter(|&&(t, of)| ids[t] != ids[of]).count());
        let mut keep = vec![true; tets.len()];
        repeated.iter().for_each(|&(t, _)| keep[t] = false);
        let mut k = keep.iter();
        tets.retain(|_| *k.next().expect("one flag a tetrahedron"));
        if let Some(r) = regions.as_mut() {
            let mut k = keep.iter();
            r.ids.retain(|_| *k.next().expect("one flag a tetrahedron"));
        }
        warnings.push(format!(
            "{}: {} tetrahedra repeat the corners of an earlier one (the first: tetrahedron {t} repeats {of}, file order) and were dropped: a repeat doubles the element's stiffness and mass (Gmsh writes an element once for each physical group it is in); the tetrahedra after the first are renumbered, so lists painted on the file's numbering do not carry over{}",
            path.display(),
            repeated.len(),
            if differ > 0 { format!("; {differ} of the repeats had another region id than their first, whose is kept") } else { String::new() }
        ));
    }
    // Inverted: flipped (two corners swapped; the region id is the tetrahedron's, unchanged).
    let mut inverted = 0;
    for c in &mut tets {
        if normalised_volume(c.map(|n| nodes[n as usize])) < 0.0 {
            c.swap(2, 3);
            inverted += 1;
        }
    }
    if inverted == tets.len() {
        warnings.push(format!(
            "{}: every tetrahedron is inverted (the file orders corners the other way round): all {inverted} flipped",
            path.display()
        ));
    } else if inverted > 0 {
        warnings.push(format!(
            "{}: {inverted} of {} tetrahedra were inverted (negative volume in the file's corner order) and were flipped; a mesh with some inverted elements may have been edited or tangled: check it",
            path.display(),
            tets.len()
        ));
    }
    // Unused nodes: dropped, the rest renumbered in file order.
    let mut used = vec![false; nodes.len()];
    tets.iter().flatten().for_each(|&n| used[n as usize] = true);
    let mut new_index = vec![u32::MAX; nodes.len()];
    let mut kept = Vec::with_capacity(nodes.len());
    for (i, p) in nodes.iter().enumerate() {
        if used[i] {
            new_index[i] = kept.len() as u32;
            kept.push(*p);
        }
    }
    let unused_nodes = nodes.len() - kept.len();
    if unused_nodes > 0 {
        warnings.push(format!(
            "{}: {unused_nodes} nodes belong to no tetrahedron and were dropped (the nodes are renumbered: node lists painted on the file's numbering do not carry over)",
            path.display()
        ));
        tets.iter_mut().flatten().for_each(|n| *n = new_index[*n as usize]);
    }
    let mesh = TetMeshOut { nodes: kept, tets };
    let report = VolumeReport { inverted, unused_nodes, repeated: repeated.len(), ..measure(&mesh, regions.as_ref()) };
    if report.pieces > 1 {
        warnings.push(format!(
            "{}: the mesh is in {} separate pieces: each piece needs its own fixed nodes, or it floats",
            path.display(),
            report.pieces
        ));
    }
    if report.coincident_nodes > 0 {
        warnings.push(format!(
            "{}: {} nodes lie at the position of another node (within {RELATIVE_TOLERANCE:e} of the bounding-box diagonal): the tetrahedra around the two are not joined there, so the tissue is cut along those nodes (a seam or a duplicated region the file's tool left; the boundary has {} faces with it); merge the nodes in that tool if the tissue should be whole",
            path.display(),
            report.coincident_nodes,
            report.boundary_faces
        ));
    }
    let pinched = crate::stuffing::pinch_removal(&mesh).0.removed.len();
    if pinched > 0 {
        warnings.push(format!(
            "{}: parts of the mesh touch at a vertex or along an edge only (pinches): closing them would remove {pinched} tetrahedra; a part held by a vertex or an edge alone turns about it at no elastic cost, slows the solver and lets it stop far from the answer (the surface mesher closes its own; fix this one in the tool that made the file)",
            path.display()
        ));
    }
    if report.overlapping_faces > 0 {
        warnings.push(format!(
            "{}: {} faces are shared by more than two tetrahedra: elements overlap there",
            path.display(),
            report.overlapping_faces
        ));
    }
    if report.folded_faces > 0 {
        warnings.push(format!(
            "{}: at {} faces both tetrahedra lie on the same side of the face: the mesh folds over itself there and the elements overlap (a tangled mesh: its mass and stiffness count that volume twice); untangle it in the tool that made it",
            path.display(),
            report.folded_faces
        ));
    }
    if report.boundary_crossings > 0 {
        let n = report.boundary_crossings;
        let capped = if report.boundary_crossings_capped { " or more" } else { "" };
        warnings.push(format!(
            "{}: {n}{capped} pairs of boundary faces cross, or touch away from a shared corner: parts of the mesh pass into each other, or meet without sharing nodes (not joined there, and not pushed apart when simulated); fix it in the tool that made the file",
            path.display()
        ));
    }
    if report.slivers > 0 {
        warnings.push(format!(
            "{}: {} tetrahedra have a dihedral angle under {SLIVER_DIHEDRAL_DEG} degrees (smallest {:.2}): slivers stiffen the system and slow the solver",
            path.display(),
            report.slivers,
            report.min_dihedral_deg
        ));
    }
    Ok(CheckedVolume { mesh, regions: regions.map(|r| r.ids), metres_per_unit, report, warnings })
}

/// The signed volume of the tetrahedron `p` scaled to a longest edge of 1 (0 for a point): scale
/// free, so that a mesh in units of 1e120 or 1e-120 is not taken as flat (its volume and its
/// longest edge cubed overflowed, or underflowed, before they were compared).
fn normalised_volume(p: [[f64; 3]; 4]) -> f64 {
    let longest =
        (0..4).flat_map(|i| (i + 1..4).map(move |j| (i, j))).map(|(i, j)| norm(sub(p[i], p[j]))).fold(0.0, f64::max);
    if longest == 0.0 {
        return 0.0;
    }
    let q = p.map(|x| sub(x, p[0]).map(|v| v / longest));
    tet_signed_volume([[0.0; 3], q[1], q[2], q[3]])
}

/// The tetrahedra whose four corners are those of an earlier one, with that earlier one (the
/// first in file order), by file order.
fn repeated_tets(tets: &[[u32; 4]]) -> Vec<(usize, usize)> {
    let mut keyed: Vec<([u32; 4], usize)> = tets
        .iter()
        .enumerate()
        .map(|(t, c)| {
            let mut k = *c;
            k.sort_unstable();
            (k, t)
        })
        .collect();
    keyed.par_sort_unstable();
    let mut out: Vec<(usize, usize)> =
        keyed.chunk_by(|a, b| a.0 == b.0).flat_map(|run| run[1..].iter().map(move |r| (r.1, run[0].1))).collect();
    out.sort_unstable();
    out
}

/// The figures of a checked mesh.
fn measure(mesh: &TetMeshOut, regions: Option<&FileRegions>) -> VolumeReport {
    let q: TetQuality = tet_quality(mesh, SLIVER_DIHEDRAL_DEG);
    let mut r = VolumeReport {
        nodes: mesh.nodes.len(),
        tets: mesh.tets.len(),
        min_dihedral_deg: q.min_dihedral_deg,
        max_dihedral_deg: q.max_dihedral_deg,
        slivers: q.slivers,
        radius_ratio_histogram: q.radius_ratio_histogram,
        volume: q.volume,
        ..Default::default()
    };
    r.bounds = crate::geometry::bounds(&mesh.nodes);
    let (boundary, overlapping, folded) = faces(mesh);
    (r.boundary_faces, r.overlapping_faces, r.folded_faces) = (boundary.len(), overlapping, folded);
    r.pieces = pieces(mesh);
    let same = coincident_representatives(&mesh.nodes);
    r.coincident_nodes = same.iter().enumerate().filter(|&(i, &s)| s as usize != i).count();
    let surface = crate::Surface { vertices: mesh.nodes.clone(), triangles: seamless(boundary, &same) };
    let found = self_intersecting_pairs(&surface, MAX_REPORTED_INTERSECTIONS);
    r.boundary_crossings = found.pairs.len() + found.folded.len();
    r.boundary_crossings_capped = found.capped;
    if let Some(regions) = regions {
        let mut by: BTreeMap<i64, (usize, f64)> = BTreeMap::new();
        for (id, t) in regions.ids.iter().zip(&mesh.tets) {
            let e = by.entry(*id).or_default();
            e.0 += 1;
            e.1 += tet_signed_volume(t.map(|n| mesh.nodes[n as usize]));
        }
        r.region_source = Some(regions.source.clone());
        r.regions = by.into_iter().map(|(id, (n, v))| (id, n, v)).collect();
    }
    r
}

/// The boundary faces as the crossing search sees them where nodes are coincident: each corner
/// taken as the lowest-numbered node at its position (`same`), so that faces meeting at a seam's
/// copies share their corners; the two sides of a seam (one face's corners, outward both ways)
/// cancel, and a face that collapses to an edge is left out. Faces a seam only touches are then
/// neighbours, not a crossing, and a face that passes through a part across a seam is still
/// found. Without coincident nodes the faces as they are.
fn seamless(boundary: Vec<[u32; 3]>, same: &[u32]) -> Vec<[u32; 3]> {
    if same.iter().enumerate().all(|(i, &s)| s as usize == i) {
        return boundary;
    }
    let mut keyed: Vec<([u32; 3], bool, [u32; 3])> = boundary
        .iter()
        .map(|f| f.map(|n| same[n as usize]))
        .filter(|f| f[0] != f[1] && f[1] != f[2] && f[0] != f[2])
        .map(|f| {
            let mut k = f;
            k.sort_unstable();
            let even = f == k || f == [k[1], k[2], k[0]] || f == [k[2], k[0], k[1]];
            (k, even, f)
        })
        .collect();
    keyed.sort_unstable();
    let mut out = Vec::with_capacity(keyed.len());
    for run in keyed.chunk_by(|a, b| a.0 == b.0) {
        // Outward one way and the other pair off; what is left over is kept, once a copy.
        let even = run.iter().filter(|f| f.1).count();
        let odd = run.len() - even;
        let side = even > odd;
        out.extend(run.iter().filter(|f| f.1 == side).take(even.abs_diff(odd)).map(|f| f.2));
    }
    out
}

/// The faces, in one pass: the boundary faces (in one tetrahedron), outward; how many are in
/// more than two tetrahedra (overlaps); and how many are in two that both give it the same
/// orientation (folds: the two on one side of it, given positive tetrahedra).
fn faces(mesh: &TetMeshOut) -> (Vec<[u32; 3]>, usize, usize) {
    // Each face outward from its positive tetrahedron, as its sorted corners and whether
    // sorting them took an odd permutation.
    let mut faces: Vec<([u32; 3], bool)> = mesh
        .tets
        .par_iter()
        .flat_map_iter(|t| {
            [[t[1], t[2], t[3]], [t[0], t[3], t[2]], [t[0], t[1], t[3]], [t[0], t[2], t[1]]].map(|f| {
                let mut k = f;
                k.sort_unstable();
                // A rotation of the sorted corners is even; anything else is odd.
                let even = f == k || f == [k[1], k[2], k[0]] || f == [k[2], k[0], k[1]];
                (k, !even)
            })
        })
        .collect();
    faces.par_sort_unstable();
    let (mut boundary, mut overlapping, mut folded) = (Vec::new(), 0, 0);
    for run in faces.chunk_by(|a, b| a.0 == b.0) {
        match run {
            [(k, odd)] => boundary.push(if *odd { [k[0], k[2], k[1]] } else { *k }),
            [a, b] => folded += usize::from(a.1 == b.1),
            _ => overlapping += 1,
        }
    }
    (boundary, overlapping, folded)
}

/// Connected pieces: tetrahedra joined through shared nodes (union-find over nodes).
fn pieces(mesh: &TetMeshOut) -> usize {
    let mut parent: Vec<u32> = (0..mesh.nodes.len() as u32).collect();
    fn root(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let up = parent[parent[i as usize] as usize];
            parent[i as usize] = up;
            i = up;
        }
        i
    }
    for t in &mesh.tets {
        let a = root(&mut parent, t[0]);
        for &n in &t[1..] {
            let b = root(&mut parent, n);
            if a != b {
                parent[b as usize] = a;
            }
        }
    }
    (0..mesh.nodes.len() as u32).filter(|&i| root(&mut parent, i) == i).count()
}

#[cfg(test)]
mod tests {
    use super::seamless;

    #[test]
    fn a_seams_two_sides_cancel_and_collapsed_faces_go() {
        // Nodes 4 and 5 are copies of 1 and 2.
        let same = [0, 1, 2, 3, 1, 2, 6];
        // [0, 1, 2] outward one way, its copy [0, 5, 4] (= [0, 2, 1]) the other: they cancel.
        // [1, 4, 3] collapses to an edge. [2, 3, 6] has no copy and stays. [0, 1, 2] given a
        // second time the same way is an overlap: one copy of it stays.
        let faces = vec![[0, 1, 2], [0, 5, 4], [1, 4, 3], [2, 3, 6]];
        assert_eq!(seamless(faces.clone(), &same), vec![[2, 3, 6]]);
        let mut overlap = faces;
        overlap.push([1, 2, 0]);
        let mut kept = seamless(overlap, &same);
        kept.sort_unstable();
        assert_eq!(kept.len(), 2, "{kept:?}");
        assert!(kept.contains(&[2, 3, 6]) && kept.iter().any(|f| [[0, 1, 2], [1, 2, 0]].contains(f)), "{kept:?}");
        // Without copies the faces are as given.
        let plain = [0, 1, 2, 3, 4, 5, 6];
        assert_eq!(seamless(vec![[0, 1, 2], [0, 2, 1]], &plain), vec![[0, 1, 2], [0, 2, 1]]);
    }
}
