//! VTK XML unstructured grids (`.vtu`): what `fissure mesh` and `fissure run` write, and what
//! meshio, ParaView and 3D Slicer write. Read: every `<Piece>`'s points and cells; tetrahedra
//! (VTK cell type 10, and the corners of type 24, the 10-node tetrahedron) are kept, other cells
//! are counted in a note; a region id per tetrahedron comes from the first single-component cell
//! array whose name is one of [`REGION_ARRAYS`].
//!
//! Data arrays may be `ascii`, inline `binary` (base64, the header and the data encoded together
//! or apart) or `appended` (raw or base64), uncompressed or zlib-compressed
//! (`compressor="vtkZLibDataCompressor"`), little- or big-endian, with a 32- or 64-bit header.
//! Decompression is capped as for `.gz` files ([`super::max_decompressed_bytes`]).

use std::io::Read;
use std::path::Path;

use super::error::{ImportError, Result, check_finite, invalid};
use super::limits::max_decompressed_bytes;
use super::ply::PlyType;
use super::{FileRegions, VolumeMesh};

/// Cell array names read as region ids, in order of preference (compared ignoring case): this
/// project's, meshio's for Gmsh, Medit and TetGen, VTK's and ParaView's, deal.II's, FEniCS's.
pub const REGION_ARRAYS: [&str; 9] = [
    "region",
    "gmsh:physical",
    "cellentityids",
    "medit:ref",
    "tetgen:ref",
    "regionid",
    "materialids",
    "material",
    "subdomain",
];

const VTK_TETRA: i64 = 10;
const VTK_QUADRATIC_TETRA: i64 = 24;

/// How the file stores binary data: byte order, header integer, compression.
struct Encoding {
    big: bool,
    header: PlyType,
    zlib: bool,
}

/// The bytes after `<AppendedData ...>_` (raw, or base64 text when the flag is set).
type Appended<'a> = Option<(&'a [u8], bool)>;

/// The file's parts that array readers need: its path, encoding and appended bytes.
struct Ctx<'a> {
    path: &'a Path,
    enc: Encoding,
    /// The appended data, if any.
    appended: Appended<'a>,
}

pub(super) fn read_vtu(path: &Path, data: &[u8]) -> Result<VolumeMesh> {
    // Raw appended data is binary: cut it out so that the rest parses as XML.
    let (xml_bytes, appended) = split_appended(path, data)?;
    let text = std::str::from_utf8(&xml_bytes)
        .map_err(|e| invalid(path, format!("byte {}", e.valid_up_to()), "not UTF-8 text; expected VTK XML"))?;
    let doc = roxmltree::Document::parse(text)
        .map_err(|e| invalid(path, format!("line {}", e.pos().row), format!("not well-formed XML ({e})")))?;
    let root = doc.root_element();
    if !root.has_tag_name("VTKFile") {
        return Err(invalid(path, "root element", format!("<{}>; expected <VTKFile>", root.tag_name().name())));
    }
    match root.attribute("type") {
        Some("UnstructuredGrid") => {}
        other => {
            return Err(ImportError::Unsupported {
                path: path.to_owned(),
                what: format!("a VTK file of type {:?}", other.unwrap_or("(none)")),
                instead: "expected an UnstructuredGrid (.vtu) holding tetrahedra".into(),
            });
        }
    }
    let big = match root.attribute("byte_order").unwrap_or("LittleEndian") {
        "LittleEndian" => false,
        "BigEndian" => true,
        other => {
            return Err(invalid(path, "VTKFile", format!("byte_order {other:?}; expected LittleEndian or BigEndian")));
        }
    };
    let header = match root.attribute("header_type").unwrap_or("UInt32") {
        "UInt32" => PlyType::U32,
        "UInt64" => PlyType::U64,
        other => return Err(invalid(path, "VTKFile", format!("header_type {other:?}; expected UInt32 or UInt64"))),
    };
    let zlib = match root.attribute("compressor").unwrap_or("") {
        "" => false,
        "vtkZLibDataCompressor" => true,
        other => {
            return Err(ImportError::Unsupported {
                path: path.to_owned(),
                what: format!("compressor {other}"),
                instead: "expected no compression or vtkZLibDataCompressor (save again with zlib or none)".into(),
            });
        }
    };
    let ctx = Ctx { path, enc: Encoding { big, header, zlib }, appended };
    let grid = root
        .children()
        .find(|n| n.has_tag_name("UnstructuredGrid"))
        .ok_or_else(|| invalid(path, "VTKFile", "no <UnstructuredGrid>; expected one"))?;
    let mut mesh = VolumeMesh::default();
    // The unit fissure's writer records (`metres_per_length_unit` field data).
    if let Some(field) = grid.children().find(|n| n.has_tag_name("FieldData"))
        && let Some(a) = field
            .children()
            .find(|n| n.has_tag_name("DataArray") && n.attribute("Name") == Some("metres_per_length_unit"))
    {
        let v = read_array(&ctx, a, "<FieldData> metres_per_length_unit", 1, "one length")?[0];
        if !(v.is_finite() && v > 0.0) {
            return Err(invalid(path, "<FieldData> metres_per_length_unit", format!("{v}; expected a length > 0")));
        }
        mesh.metres_per_unit = Some(v);
    }
    let mut region_ids: Option<(Vec<i64>, String)> = None;
    let mut skipped: std::collections::BTreeMap<i64, usize> = std::collections::BTreeMap::new();
    let mut region_missing = false;
    let mut arrays_seen = Vec::new();
    for (p, piece) in grid.children().filter(|n| n.has_tag_name("Piece")).enumerate() {
        let at = |what: &str| format!("Piece {p}: {what}");
        let count = |name: &str| -> Result<u64> {
            piece
                .attribute(name)
                .ok_or_else(|| invalid(path, at("<Piece>"), format!("no {name} attribute; expected a count")))?
                .trim()
                .parse()
                .map_err(|_| invalid(path, at("<Piece>"), format!("{name} is not a count")))
        };
        let (n_points, n_cells) = (count("NumberOfPoints")?, count("NumberOfCells")?);
        let base = mesh.nodes.len() as u64;
        let points = child(path, piece, "Points", &at("<Piece>"))?;
        let point_array = points
            .children()
            .find(|n| n.has_tag_name("DataArray"))
            .ok_or_else(|| invalid(path, at("<Points>"), "no <DataArray>; expected the point coordinates"))?;
        let coords =
            read_array(&ctx, point_array, &at("<Points> DataArray"), n_points.saturating_mul(3), "3 x NumberOfPoints")?;
        for (i, c) in coords.chunks_exact(3).enumerate() {
            let q = [c[0], c[1], c[2]];
            check_finite(path, q, || at(&format!("point {i}")))?;
            mesh.nodes.push(q);
        }
        let cells = child(path, piece, "Cells", &at("<Piece>"))?;
        let named = |name: &str| {
            cells
                .children()
                .find(|n| n.has_tag_name("DataArray") && n.attribute("Name") == Some(name))
                .ok_or_else(|| invalid(path, at("<Cells>"), format!("no DataArray named {name:?}; expected one")))
        };
        let offsets = read_array(&ctx, named("offsets")?, &at("<Cells> offsets"), n_cells, "NumberOfCells")?;
        let types = read_array(&ctx, named("types")?, &at("<Cells> types"), n_cells, "NumberOfCells")?;
        let total = offsets.last().copied().unwrap_or(0.0);
        if !(total >= 0.0 && total.fract() == 0.0) {
            return Err(invalid(path, at("<Cells> offsets"), format!("last offset {total}; expected a count")));
        }
        let connectivity = read_array(
            &ctx,
            named("connectivity")?,
            &at("<Cells> connectivity"),
            total as u64,
            "the last of <Cells> offsets",
        )?;
        // The region array of this piece, by the first name on the list it has.
        let cell_data: Vec<roxmltree::Node> = piece
            .children()
            .find(|n| n.has_tag_name("CellData"))
            .map(|c| c.children().filter(|n| n.has_tag_name("DataArray")).collect())
            .unwrap_or_default();
        let region_array = REGION_ARRAYS.iter().find_map(|want| {
            cell_data.iter().find(|a| {
                a.attribute("Name").is_some_and(|n| n.eq_ignore_ascii_case(want))
                    && a.attribute("NumberOfComponents").unwrap_or("1").trim() == "1"
            })
        });
        arrays_seen.extend(cell_data.iter().filter_map(|a| a.attribute("Name").map(str::to_owned)));
        let regions = match region_array {
            Some(a) => {
                let name = a.attribute("Name").unwrap_or_default().to_owned();
                Some((read_array(&ctx, *a, &at(&format!("<CellData> {name}")), n_cells, "NumberOfCells")?, name))
            }
            None => {
                region_missing = true;
                None
            }
        };
        let mut start = 0usize;
        for c in 0..n_cells as usize {
            let end = offsets[c];
            if !(end.fract() == 0.0 && end >= start as f64 && end <= connectivity.len() as f64) {
                let why = if c > 0 && end < start as f64 {
                    " (the previous cell's offset: offsets are where each cell ends, so they do not decrease)"
                        .to_owned()
                } else {
                    String::new()
                };
                return Err(invalid(
                    path,
                    at(&format!("cell {c}")),
                    format!("offset {end}; expected a whole number from {start}{why} to {}", connectivity.len()),
                ));
            }
            let end = end as usize;
            let ty = types[c] as i64;
            let corners = &connectivity[start..end];
            let at_cell = at(&format!("cell {c}"));
            start = end;
            let needed = match ty {
                VTK_TETRA => 4,
                VTK_QUADRATIC_TETRA => 10,
                _ => {
                    *skipped.entry(ty).or_default() += 1;
                    continue;
                }
            };
            if corners.len() != needed {
                return Err(invalid(
                    path,
                    at_cell,
                    format!("a tetrahedron (VTK type {ty}) with {} nodes; expected {needed}", corners.len()),
                ));
            }
            let mut tet = [0u32; 4];
            for (slot, &k) in tet.iter_mut().zip(corners) {
                if !(k >= 0.0 && k < n_points as f64 && k.fract() == 0.0) {
                    return Err(ImportError::IndexOutOfRange {
                        path: path.to_owned(),
                        at: at_cell,
                        index: k as i64,
                        expected: format!("a point index from 0 to {}", n_points as i64 - 1),
                    });
                }
                *slot = (base + k as u64) as u32;
            }
            mesh.tets.push(tet);
            if let Some((ids, name)) = &regions {
                let v = ids[c];
                if !(v.fract() == 0.0 && v.abs() < 2f64.powi(53)) {
                    return Err(invalid(
                        path,
                        at(&format!("<CellData> {name}, cell {c}")),
                        format!("{v}; expected a whole-number region id"),
                    ));
                }
                let (all, _) = region_ids.get_or_insert_with(|| (Vec::new(), name.clone()));
                all.push(v as i64);
            }
        }
        if mesh.nodes.len() > u32::MAX as usize {
            return Err(invalid(path, at("<Points>"), format!("more than {} points in all", u32::MAX)));
        }
    }
    if mesh.tets.is_empty() {
        return Err(ImportError::Empty { path: path.to_owned(), what: "tetrahedra (VTK cell type 10 or 24)" });
    }
    if !skipped.is_empty() {
        let list: Vec<String> = skipped.iter().map(|(ty, n)| format!("{n} of VTK type {ty}")).collect();
        mesh.notes.push(format!(
            "{}: {} cells left out ({}): only tetrahedra make the volume",
            path.display(),
            skipped.values().sum::<usize>(),
            list.join(", ")
        ));
    }
    match region_ids {
        Some((ids, name)) if ids.len() == mesh.tets.len() => {
            mesh.regions = Some(FileRegions { ids, source: format!("cell data `{name}`") });
        }
        Some(_) => mesh
            .notes
            .push(format!("{}: some pieces have a region array and some do not: region ids left out", path.display())),
        None if region_missing => {
            arrays_seen.dedup();
            let seen = if arrays_seen.is_empty() { "none".to_owned() } else { arrays_seen.join(", ") };
            mesh.notes.push(format!(
                "{}: no region ids (cell arrays: {seen}; read as regions: {})",
                path.display(),
                REGION_ARRAYS.join(", ")
            ));
        }
        None => {}
    }
    Ok(mesh)
}

fn child<'a, 'i>(
    path: &Path,
    parent: roxmltree::Node<'a, 'i>,
    name: &str,
    at: &str,
) -> Result<roxmltree::Node<'a, 'i>> {
    parent
        .children()
        .find(|n| n.has_tag_name(name))
        .ok_or_else(|| invalid(path, at, format!("no <{name}>; expected one")))
}

/// The file with its appended section's contents cut out (the XML), and those contents (after
/// the `_` marker) with whether they are base64.
fn split_appended<'a>(path: &Path, data: &'a [u8]) -> Result<(std::borrow::Cow<'a, [u8]>, Appended<'a>)> {
    let find = |hay: &[u8], needle: &[u8]| hay.windows(needle.len()).position(|w| w == needle);
    let Some(open) = find(data, b"<AppendedData") else { return Ok((data.into(), None)) };
    let bad = |what: &str| invalid(path, "<AppendedData>", what.to_owned());
    let gt = open + find(&data[open..], b">").ok_or_else(|| bad("no end of the opening tag"))?;
    let tag = std::str::from_utf8(&data[open..gt]).map_err(|_| bad("its opening tag is not UTF-8"))?;
    let base64 = tag.contains("encoding=\"base64\"");
    let close = data.windows(16).rposition(|w| w == b"</AppendedData>\n" || w.starts_with(b"</AppendedData>"));
    let close = close.ok_or_else(|| bad("no </AppendedData>"))?;
    let body = &data[gt + 1..close];
    let underscore = body.iter().position(|&b| b == b'_').ok_or_else(|| bad("no `_` before the data"))?;
    if !body[..underscore].iter().all(u8::is_ascii_whitespace) {
        return Err(bad("something other than whitespace before the `_` marker"));
    }
    let mut xml = data[..gt + 1].to_vec();
    xml.extend_from_slice(&data[close..]);
    Ok((xml.into(), Some((&body[underscore + 1..], base64))))
}

fn scalar_type(name: &str) -> Option<PlyType> {
    Some(match name {
        "Int8" | "Char" => PlyType::I8,
        "UInt8" | "UnsignedChar" => PlyType::U8,
        "Int16" => PlyType::I16,
        "UInt16" => PlyType::U16,
        "Int32" => PlyType::I32,
        "UInt32" => PlyType::U32,
        "Int64" => PlyType::I64,
        "UInt64" => PlyType::U64,
        "Float32" => PlyType::F32,
        "Float64" => PlyType::F64,
        _ => return None,
    })
}

/// One DataArray's values (all components, in order), exactly `count` of them.
/// `count_from` says where `count` comes from, for the message when the array holds another
/// number of values.
fn read_array(ctx: &Ctx, array: roxmltree::Node, at: &str, count: u64, count_from: &str) -> Result<Vec<f64>> {
    let path = ctx.path;
    let bad = |problem: String| invalid(path, at, problem);
    let ty_name = array.attribute("type").unwrap_or("");
    let ty = scalar_type(ty_name)
        .ok_or_else(|| bad(format!("type {ty_name:?}; expected Int8 .. UInt64, Float32 or Float64")))?;
    let text = || array.text().unwrap_or("");
    // The bytes the values take: a binary block's header must say as much before anything is
    // decoded or decompressed (a 1.4 MB file's zlib block of 1 GiB was inflated first).
    let need = count.saturating_mul(ty.size() as u64);
    let values = match array.attribute("format").unwrap_or("ascii") {
        "ascii" => {
            let text = text();
            if count > text.len() as u64 / 2 + 1 {
                return Err(bad(format!("{count} values expected, but the text holds fewer")));
            }
            let mut v = Vec::with_capacity(count as usize);
            for w in text.split_ascii_whitespace() {
                v.push(w.parse::<f64>().map_err(|_| bad(format!("{w:?}; expected a number")))?);
            }
            v
        }
        "binary" => {
            let compact: Vec<u8> = text().bytes().filter(|b| !b.is_ascii_whitespace()).collect();
            decode_base64_block(ctx, &compact, at, need)?
                .chunks_exact(ty.size())
                .map(|b| ty.decode(b, ctx.enc.big))
                .collect()
        }
        "appended" => {
            let Some((bytes, base64)) = ctx.appended else {
                return Err(bad("format appended, but the file has no <AppendedData>".into()));
            };
            let offset: usize = array
                .attribute("offset")
                .and_then(|o| o.trim().parse().ok())
                .ok_or_else(|| bad("format appended without an offset; expected offset=\"N\"".into()))?;
            let rest = bytes.get(offset..).ok_or_else(|| {
                bad(format!(
                    "offset {offset} is past the end of the appended data ({} bytes after the '_'); expected an offset below that",
                    bytes.len()
                ))
            })?;
            // A wrong offset reads another array's header, or the middle of one: every message
            // says where the block was read.
            let at = &format!("{at} (appended data from offset {offset} of {})", bytes.len());
            let raw = if base64 {
                let compact: Vec<u8> =
                    rest.iter().copied().take_while(|&b| b != b'<').filter(|b| !b.is_ascii_whitespace()).collect();
                decode_base64_block(ctx, &compact, at, need)?
            } else {
                decode_raw_block(ctx, rest, at, need)?
            };
            raw.chunks_exact(ty.size()).map(|b| ty.decode(b, ctx.enc.big)).collect()
        }
        other => return Err(bad(format!("format {other:?}; expected ascii, binary or appended"))),
    };
    if values.len() as u64 != count {
        return Err(bad(format!("{} values; expected {count} ({count_from})", values.len())));
    }
    Ok(values)
}

/// The header integers at the start of `bytes`.
fn header_values(enc: &Encoding, bytes: &[u8], n: usize) -> Option<Vec<u64>> {
    let s = enc.header.size();
    (bytes.len() >= n * s).then(|| (0..n).map(|i| enc.header.decode(&bytes[i * s..], enc.big) as u64).collect())
}

/// Refuses a binary block whose header says `bytes` where the array's values take `need`.
fn expect_bytes(ctx: &Ctx, at: &str, bytes: u64, need: u64) -> Result<()> {
    if bytes != need {
        return Err(invalid(
            ctx.path,
            at,
            format!("its header says {bytes} bytes of data; the array's values take {need}"),
        ));
    }
    Ok(())
}

/// A binary block encoded in base64: the header (its own base64 run, as VTK writes it, or one
/// run with the data, as meshio writes uncompressed arrays) then the data, decompressed where
/// the file says so; its header must give `need` bytes of data. `text` may run on past the
/// block (appended data): only the block is read.
fn decode_base64_block(ctx: &Ctx, text: &[u8], at: &str, need: u64) -> Result<Vec<u8>> {
    let bad = |problem: String| invalid(ctx.path, at, problem);
    let engine = super::base64_engine();
    let decode = |t: &[u8]| base64::Engine::decode(&engine, t).map_err(|e| bad(format!("not base64 ({e})")));
    let short = || bad("shorter than its header".into());
    let s = ctx.enc.header.size();
    let chars = |bytes: u64| bytes.div_ceil(3).saturating_mul(4);
    let run = |from: u64, bytes: u64| -> Result<&[u8]> {
        let end = from.saturating_add(chars(bytes)).min(text.len() as u64);
        text.get(from as usize..end as usize).ok_or_else(short)
    };
    if !ctx.enc.zlib {
        let head = decode(run(0, s as u64)?)?;
        let n = header_values(&ctx.enc, &head, 1).ok_or_else(short)?[0];
        expect_bytes(ctx, at, n, need)?;
        // A header of 4 or 8 bytes encoded on its own ends in padding; one run with the data
        // does not.
        let apart = text.get(chars(s as u64) as usize - 1) == Some(&b'=');
        let data = if apart {
            decode(run(chars(s as u64), n)?)?
        } else {
            let all = decode(run(0, s as u64 + n)?)?;
            all.get(s..).map(<[u8]>::to_vec).unwrap_or_default()
        };
        if (data.len() as u64) < n {
            return Err(bad(format!("{} bytes after the header; it says {n}", data.len())));
        }
        return Ok(data[..n as usize].to_vec());
    }
    let first = decode(run(0, 3 * s as u64)?)?;
    let blocks = header_values(&ctx.enc, &first, 1).ok_or_else(short)?[0];
    if blocks > text.len() as u64 {
        return Err(bad(format!("a header of {blocks} compressed blocks, more than the text could hold")));
    }
    let head_bytes = (3 + blocks) * s as u64;
    let head = decode(run(0, head_bytes)?)?;
    let sizes = header_values(&ctx.enc, &head, 3 + blocks as usize).ok_or_else(short)?;
    let compressed: u64 = sizes[3..].iter().fold(0u64, |a, &b| a.saturating_add(b));
    let data = decode(run(chars(head_bytes), compressed)?)?;
    inflate_blocks(ctx, &head, &data, at, need)
}

/// A binary block of raw appended data: the header, then the (compressed) data, `need` bytes.
fn decode_raw_block(ctx: &Ctx, bytes: &[u8], at: &str, need: u64) -> Result<Vec<u8>> {
    let bad = |problem: String| invalid(ctx.path, at, problem);
    let s = ctx.enc.header.size();
    if !ctx.enc.zlib {
        let n = header_values(&ctx.enc, bytes, 1).ok_or_else(|| bad("shorter than its header".into()))?[0];
        expect_bytes(ctx, at, n, need)?;
        return bytes
            .get(s..s.saturating_add(n as usize))
            .map(<[u8]>::to_vec)
            .ok_or_else(|| bad(format!("its header says {n} bytes; the appended data ends first")));
    }
    let blocks = header_values(&ctx.enc, bytes, 1).ok_or_else(|| bad("shorter than its header".into()))?[0];
    if blocks > bytes.len() as u64 {
        return Err(bad(format!("a header of {blocks} compressed blocks, more than the file could hold")));
    }
    let head_len = (3 + blocks as usize) * s;
    let head = bytes.get(..head_len).ok_or_else(|| bad("shorter than its header".into()))?;
    inflate_blocks(ctx, head, &bytes[head_len..], at, need)
}

/// Decompresses the blocks a compressed header (`[blocks, block size, last block size, sizes...]`)
/// describes from `data`, which must come to `need` bytes (checked before any is inflated),
/// capped at [`max_decompressed_bytes`].
fn inflate_blocks(ctx: &Ctx, head: &[u8], data: &[u8], at: &str, need: u64) -> Result<Vec<u8>> {
    let bad = |problem: String| invalid(ctx.path, at, problem);
    let h = header_values(&ctx.enc, head, 3).ok_or_else(|| bad("shorter than its header".into()))?;
    let (blocks, block, last) = (h[0] as usize, h[1], h[2]);
    let sizes = header_values(&ctx.enc, head, 3 + blocks).ok_or_else(|| bad("shorter than its header".into()))?;
    let total = if blocks == 0 {
        0
    } else {
        block.saturating_mul(blocks as u64 - 1).saturating_add(if last == 0 { block } else { last })
    };
    let cap = max_decompressed_bytes();
    if total <= cap {
        expect_bytes(ctx, at, total, need)?;
    }
    if total > cap {
        return Err(ImportError::CountTooLarge {
            path: ctx.path.to_owned(),
            what: format!("{at}: decompressed bytes"),
            count: total,
            available: cap,
        });
    }
    // Reserved up to 64 MiB: a header may claim more than the data holds.
    let mut out = Vec::with_capacity(total.min(1 << 26) as usize);
    let mut pos = 0usize;
    for (b, &size) in sizes[3..].iter().enumerate() {
        let end = pos.checked_add(size as usize).filter(|&e| e <= data.len());
        let chunk = &data[pos..end.ok_or_else(|| bad(format!("compressed block {b} runs past the data")))?];
        pos += size as usize;
        let want = if b + 1 == blocks && last != 0 { last } else { block };
        let before = out.len();
        flate2::read::ZlibDecoder::new(chunk)
            .take(want + 1)
            .read_to_end(&mut out)
            .map_err(|e| bad(format!("compressed block {b} does not decompress ({e}); expected zlib data")))?;
        if (out.len() - before) as u64 != want {
            return Err(bad(format!(
                "compressed block {b} holds {} bytes; its header says {want}",
                out.len() - before
            )));
        }
    }
    Ok(out)
}
