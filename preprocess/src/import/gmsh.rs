//! Gmsh `.msh`, format 2.2 or 4.1, ASCII: nodes, and the tetrahedra among the elements, with
//! their region: the physical group (format 2.2: an element's first tag; 4.1: the first physical
//! tag of the volume entity its block belongs to, from `$Entities`), else the elementary (entity)
//! tag when the file has no physical groups.

use std::collections::HashMap;
use std::path::Path;

use super::error::{ImportError, Result, check_finite, invalid, syntax, with_line};
use super::limits::check_count;
use super::text::{Lines, Record};
use super::{FileRegions, VolumeMesh};

pub(super) fn read_gmsh(path: &Path, data: &[u8]) -> Result<VolumeMesh> {
    let mut lines = Lines::new(data);
    let mut r = lines.expect_record(path, None, "$MeshFormat")?;
    if r.word() != Some("$MeshFormat") {
        return Err(syntax(path, r.line, "$MeshFormat", "something else"));
    }
    let mut r = lines.expect_record(path, None, "version file-type data-size")?;
    let version = r.expect_word("a version number")?;
    let file_type = r.u64("a file type (0 for ASCII)")?;
    // The version and the file type are checked before the next line: a binary file has its
    // binary check number there.
    let v4 = match version {
        "2" | "2.0" | "2.1" | "2.2" => false,
        "4.1" => true,
        other => {
            return Err(ImportError::Unsupported {
                path: path.to_owned(),
                what: format!("Gmsh format version {other}"),
                instead: "expected 2.2 or 4.1".into(),
            });
        }
    };
    if file_type != 0 {
        return Err(ImportError::Unsupported {
            path: path.to_owned(),
            what: "a binary Gmsh file".into(),
            instead: "expected ASCII (file-type 0): save it again from Gmsh as ASCII (its option Mesh.Binary = 0; in the window, File > Export without 'Save all elements in binary format')".into(),
        });
    }
    let mut end = lines.expect_record(path, None, "$EndMeshFormat")?;
    if end.word() != Some("$EndMeshFormat") {
        return Err(syntax(path, end.line, "$EndMeshFormat", "more data"));
    }
    let mut tag_index: HashMap<u64, u32> = HashMap::new();
    let mut nodes: Vec<[f64; 3]> = Vec::new();
    let mut elements: Vec<Element> = Vec::new();
    // Format 4.1: the physical tags of each volume entity.
    let mut volume_physical: HashMap<i64, Vec<i64>> = HashMap::new();
    let mut saw_nodes = false;
    let mut saw_entities = false;
    while let Some(mut r) = lines.next_record(path, None)? {
        let Some(word) = r.word() else { continue };
        match word {
            "$Nodes" => {
                saw_nodes = true;
                if v4 {
                    gmsh4_nodes(path, &mut lines, &mut tag_index, &mut nodes)?;
                } else {
                    gmsh2_nodes(path, &mut lines, &mut tag_index, &mut nodes)?;
                }
                let mut end = lines.expect_record(path, None, "$EndNodes")?;
                if end.word() != Some("$EndNodes") {
                    return Err(syntax(path, end.line, "$EndNodes", "more data"));
                }
            }
            "$Elements" => {
                if v4 {
                    gmsh4_elements(path, &mut lines, &mut elements)?;
                } else {
                    gmsh2_elements(path, &mut lines, &mut elements)?;
                }
                let mut end = lines.expect_record(path, None, "$EndElements")?;
                if end.word() != Some("$EndElements") {
                    return Err(syntax(path, end.line, "$EndElements", "more data"));
                }
            }
            "$Entities" if v4 => {
                saw_entities = true;
                gmsh4_entities(path, &mut lines, &mut volume_physical)?;
                let mut end = lines.expect_record(path, None, "$EndEntities")?;
                if end.word() != Some("$EndEntities") {
                    return Err(syntax(path, end.line, "$EndEntities", "more data"));
                }
            }
            section if section.starts_with('$') && !section.starts_with("$End") => {
                let end = format!("$End{}", &section[1..]);
                loop {
                    let mut r = lines.expect_record(path, None, &end)?;
                    if r.word() == Some(end.as_str()) {
                        break;
                    }
                }
            }
            other => return Err(syntax(path, r.line, "a section such as $Nodes or $Elements", format!("{other:?}"))),
        }
    }
    if !saw_nodes {
        return Err(invalid(path, "file", "no $Nodes section; expected one"));
    }
    // Physical groups where the file has them, else the elementary (entity) tags. A block of
    // tetrahedra on a volume `$Entities` does not list has no physical group to read (meshio
    // writes `$Entities` from the nodes' entities alone; a partitioned mesh's blocks are on the
    // partitions' entities, in `$PartitionedEntities`, which is not read): noted, with no group.
    let mut unlisted: std::collections::BTreeMap<i64, usize> = std::collections::BTreeMap::new();
    if v4 && saw_entities {
        for e in &mut elements {
            match volume_physical.get(&e.entity) {
                Some(tags) => e.physical = tags.first().copied().unwrap_or(0),
                None => *unlisted.entry(e.entity).or_default() += 1,
            }
        }
    }
    let physical = elements.iter().any(|e| e.physical != 0);
    let mut notes = Vec::new();
    if !unlisted.is_empty() {
        let shown: Vec<String> = unlisted.keys().take(8).map(i64::to_string).collect();
        let more = if unlisted.len() > 8 { ", ..." } else { "" };
        notes.push(format!(
            "{}: {} tetrahedra are in blocks on volume entities that $Entities does not list ({}{more}): read without a physical group (meshio lists only the entities that hold nodes; a partitioned mesh's blocks are on $PartitionedEntities, which is not read)",
            path.display(),
            unlisted.values().sum::<usize>(),
            shown.join(", ")
        ));
    }
    let ungrouped = elements.iter().filter(|e| e.physical == 0).count();
    if physical && ungrouped > 0 {
        notes.push(format!(
            "{}: {ungrouped} of {} tetrahedra are in no physical group (saved with Mesh.SaveAll): they are region 0",
            path.display(),
            elements.len()
        ));
    }
    let regions = if physical {
        Some(FileRegions { ids: elements.iter().map(|e| e.physical).collect(), source: "Gmsh physical groups".into() })
    } else if elements.iter().any(|e| e.entity != 0) {
        Some(FileRegions {
            ids: elements.iter().map(|e| e.entity).collect(),
            source: "Gmsh elementary entities (the file has no physical groups)".into(),
        })
    } else {
        None
    };
    let mut tets = Vec::with_capacity(elements.len());
    for Element { tag, line, corners, .. } in elements {
        let mut tet = [0u32; 4];
        for (slot, node_tag) in tet.iter_mut().zip(corners) {
            *slot = *tag_index.get(&node_tag).ok_or_else(|| ImportError::IndexOutOfRange {
                path: path.to_owned(),
                at: with_line(format!("element {tag}"), Some(line)),
                index: node_tag as i64,
                expected: "the tag of a node in $Nodes".into(),
            })?;
        }
        tets.push(tet);
    }
    if tets.is_empty() {
        return Err(ImportError::Empty { path: path.to_owned(), what: "tetrahedra (element type 4 or 11)" });
    }
    Ok(VolumeMesh { nodes, tets, regions, notes, metres_per_unit: None })
}

/// A tetrahedron of the file: its tag, line, corner node tags, physical and elementary tags (0
/// where the file gives none).
struct Element {
    tag: u64,
    line: usize,
    corners: [u64; 4],
    physical: i64,
    entity: i64,
}

/// Format 4.1 `$Entities`: the physical tags of each volume (points, curves and surfaces are
/// skipped, one line each).
fn gmsh4_entities<'a>(path: &'a Path, lines: &mut Lines<'a>, volumes: &mut HashMap<i64, Vec<i64>>) -> Result<()> {
    let mut h = lines.expect_record(path, None, "numPoints numCurves numSurfaces numVolumes")?;
    let counts =
        [h.u64("a point count")?, h.u64("a curve count")?, h.u64("a surface count")?, h.u64("a volume count")?];
    for &n in &counts {
        check_count(path, || format!("$Entities (line {})", h.line), n, 8, lines.remaining())?;
    }
    for _ in 0..counts[0] + counts[1] + counts[2] {
        lines.expect_record(path, None, "an entity line")?;
    }
    for _ in 0..counts[3] {
        let mut r = lines.expect_record(path, None, "a volume: tag box numPhysicalTags tags... surfaces...")?;
        let tag = r.i64("a volume tag")?;
        for _ in 0..6 {
            r.f64("a bounding box coordinate")?;
        }
        let n = r.u64("the number of physical tags")?;
        check_count(path, || with_line(format!("volume {tag}"), Some(r.line)), n, 2, lines.remaining())?;
        let tags = (0..n).map(|_| r.i64("a physical tag")).collect::<Result<Vec<_>>>()?;
        volumes.insert(tag, tags);
    }
    Ok(())
}

fn gmsh_add_node(
    path: &Path,
    line: usize,
    tag: u64,
    p: [f64; 3],
    tags: &mut HashMap<u64, u32>,
    nodes: &mut Vec<[f64; 3]>,
) -> Result<()> {
    check_finite(path, p, || with_line(format!("node {tag}"), Some(line)))?;
    if tags.insert(tag, nodes.len() as u32).is_some() {
        return Err(invalid(
            path,
            with_line(format!("node {tag}"), Some(line)),
            "its tag was used before; expected unique tags",
        ));
    }
    nodes.push(p);
    Ok(())
}

fn gmsh2_nodes<'a>(
    path: &'a Path,
    lines: &mut Lines<'a>,
    tags: &mut HashMap<u64, u32>,
    nodes: &mut Vec<[f64; 3]>,
) -> Result<()> {
    let mut h = lines.expect_record(path, None, "the number of nodes")?;
    let n = h.u64("the number of nodes")?;
    check_count(path, || format!("$Nodes (line {})", h.line), n, 8, lines.remaining())?;
    nodes.reserve(n as usize);
    tags.reserve(n as usize);
    for _ in 0..n {
        let mut r = lines.expect_record(path, None, "a node line: tag x y z")?;
        let tag = r.u64("a node tag")?;
        let p = r.point("three coordinates x y z")?;
        gmsh_add_node(path, r.line, tag, p, tags, nodes)?;
    }
    Ok(())
}

fn gmsh4_nodes<'a>(
    path: &'a Path,
    lines: &mut Lines<'a>,
    tags: &mut HashMap<u64, u32>,
    nodes: &mut Vec<[f64; 3]>,
) -> Result<()> {
    let mut h = lines.expect_record(path, None, "numEntityBlocks numNodes minNodeTag maxNodeTag")?;
    let blocks = h.u64("the number of entity blocks")?;
    let n = h.u64("the number of nodes")?;
    check_count(path, || format!("$Nodes (line {})", h.line), n, 8, lines.remaining())?;
    check_count(path, || format!("$Nodes (line {})", h.line), blocks, 8, lines.remaining())?;
    nodes.reserve(n as usize);
    tags.reserve(n as usize);
    let mut block_tags = Vec::new();
    for _ in 0..blocks {
        let mut b = lines.expect_record(path, None, "entityDim entityTag parametric numNodesInBlock")?;
        let _dim = b.u64("an entity dimension")?;
        let _entity = b.i64("an entity tag")?;
        // Parametric nodes have u, v, w after x, y, z on their lines; they are not needed.
        let _parametric = b.u64("0 or 1 (parametric)")?;
        let k = b.u64("the number of nodes in the block")?;
        check_count(path, || format!("node block (line {})", b.line), k, 8, lines.remaining())?;
        block_tags.clear();
        // The format puts each tag on a line of its own; some writers put several on a line.
        // Either way, exactly `k` tags before the coordinates, and a line of them is whole.
        while (block_tags.len() as u64) < k {
            let mut r = lines.expect_record(path, None, "a node tag")?;
            let line = r.line;
            while let Some(w) = r.word() {
                if block_tags.len() as u64 == k {
                    return Err(syntax(
                        path,
                        line,
                        format!("the {k} node tags of the block on line {} and nothing more", b.line),
                        format!("{w:?} after them"),
                    ));
                }
                let tag = w.parse::<u64>().map_err(|_| syntax(path, line, "a node tag", format!("{w:?}")))?;
                block_tags.push((tag, line));
            }
        }
        for &(tag, _) in &block_tags {
            let mut r = lines.expect_record(path, None, "node coordinates x y z")?;
            let p = r.point("three coordinates x y z")?;
            gmsh_add_node(path, r.line, tag, p, tags, nodes)?;
        }
    }
    Ok(())
}

fn gmsh_tet_type(ty: u64) -> bool {
    ty == 4 || ty == 11
}

fn gmsh2_elements<'a>(path: &'a Path, lines: &mut Lines<'a>, elements: &mut Vec<Element>) -> Result<()> {
    let mut h = lines.expect_record(path, None, "the number of elements")?;
    let m = h.u64("the number of elements")?;
    check_count(path, || format!("$Elements (line {})", h.line), m, 8, lines.remaining())?;
    for _ in 0..m {
        let mut r = lines.expect_record(path, None, "an element line: tag type ntags tags... nodes...")?;
        let tag = r.u64("an element tag")?;
        let ty = r.u64("an element type")?;
        if !gmsh_tet_type(ty) {
            continue;
        }
        let ntags = r.u64("the number of tags")?;
        let (mut physical, mut entity) = (0, 0);
        for k in 0..ntags {
            let t = r.i64("a tag")?;
            match k {
                0 => physical = t,
                1 => entity = t,
                _ => {}
            }
        }
        let corners = tet_corners(&mut r, ty, "its tags (is the number of tags right?)")?;
        elements.push(Element { tag, line: r.line, corners, physical, entity });
    }
    Ok(())
}

fn gmsh4_elements<'a>(path: &'a Path, lines: &mut Lines<'a>, elements: &mut Vec<Element>) -> Result<()> {
    let mut h = lines.expect_record(path, None, "numEntityBlocks numElements minElementTag maxElementTag")?;
    let blocks = h.u64("the number of entity blocks")?;
    let m = h.u64("the number of elements")?;
    check_count(path, || format!("$Elements (line {})", h.line), m, 4, lines.remaining())?;
    check_count(path, || format!("$Elements (line {})", h.line), blocks, 8, lines.remaining())?;
    for _ in 0..blocks {
        let mut b = lines.expect_record(path, None, "entityDim entityTag elementType numElementsInBlock")?;
        let _dim = b.u64("an entity dimension")?;
        let entity = b.i64("an entity tag")?;
        let ty = b.u64("an element type")?;
        let k = b.u64("the number of elements in the block")?;
        check_count(path, || format!("element block (line {})", b.line), k, 4, lines.remaining())?;
        for _ in 0..k {
            let mut r = lines.expect_record(path, None, "an element line: tag nodes...")?;
            if !gmsh_tet_type(ty) {
                continue;
            }
            let tag = r.u64("an element tag")?;
            let corners = tet_corners(&mut r, ty, "the element tag")?;
            elements.push(Element { tag, line: r.line, corners, physical: 0, entity });
        }
    }
    Ok(())
}

/// The corner node tags of a tetrahedron of Gmsh type `ty` (4: four nodes; 11: ten, the corners
/// first), and nothing after them on the line: a word left over, or a node tag missing, is a
/// count that does not match the line (`before`: what came before the nodes), which would
/// otherwise shift every corner by a word.
fn tet_corners(r: &mut Record<'_>, ty: u64, before: &str) -> Result<[u64; 4]> {
    let corners = [r.u64("a node tag")?, r.u64("a node tag")?, r.u64("a node tag")?, r.u64("a node tag")?];
    let n = if ty == 11 { 10 } else { 4 };
    for _ in 4..n {
        r.u64("a node tag (a type-11 tetrahedron has 10)")?;
    }
    r.expect_end(&format!("{before} and the {n} node tags of a type-{ty} tetrahedron"))?;
    Ok(corners)
}
