//! Label volumes: NIfTI-1 (`.nii`, `.nii.gz`; FreeSurfer, SynthSeg, 3D Slicer and FSL write it)
//! and FreeSurfer's MGH (`.mgh`, `.mgz` = gzipped: `aseg.mgz`), read into a [`LabelVolume`]: the
//! voxel grid, its voxel-to-world affine in millimetres (NIfTI: the sform where its code is set,
//! else the qform, else the voxel sizes alone, as the standard orders them; MGH: its direction
//! cosines, voxel sizes and centre), and one integer label per voxel.
//!
//! Refused, naming the file and the field: a truncated file, a wrong magic number or header
//! size (NIfTI-2 says so), fewer or more than 3 spatial dimensions with data (a 4-D series beyond
//! its first frame is refused), an unsupported data type, values that are not whole numbers (an
//! intensity image, not a label map), labels outside the 32-bit range (a label is stored in 4
//! bytes, whatever the file's type: a 512^3 map takes 512 MiB, not the 1 GiB of 8-byte labels),
//! and a volume whose every voxel is 0. Noted: anisotropic
//! voxels and an oblique affine, which the report shows. A scaling slope other than 1 (or an
//! intercept other than 0) is refused: labels are stored as they are.

use std::path::Path;

use super::error::{ImportError, Result, invalid};
use super::ply::PlyType;

/// More labels than this in a label volume is said in its report: likely not a label map.
pub const MANY_LABELS: usize = 2000;

/// A label volume: `dims` voxels, x fastest; the affine maps voxel indices `(i, j, k, 1)` to
/// world millimetres.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LabelVolume {
    /// Voxels along i, j, k.
    pub dims: [usize; 3],
    /// Voxel edge lengths, millimetres.
    pub voxel_mm: [f64; 3],
    /// Rows of the 3 x 4 voxel-to-world affine, millimetres.
    pub affine: [[f64; 4]; 3],
    /// Which frame the affine is in, as the file says ("NIfTI sform: scanner", "MGH RAS", ...).
    pub frame: String,
    /// The label of each voxel, i fastest, then j, then k (32 bits: label maps' types are 8 to 32
    /// bits, and a wider label is refused).
    pub labels: Vec<i32>,
    /// What the reader noticed that the user should know: sentences.
    pub notes: Vec<String>,
}

impl LabelVolume {
    /// The labels present other than 0, ascending, with their voxel counts.
    pub fn label_counts(&self) -> Vec<(i64, usize)> {
        // By runs of one label (long along i in a label map): a map lookup a run, not a voxel.
        let mut m = std::collections::BTreeMap::new();
        for run in self.labels.chunk_by(|a, b| a == b).filter(|r| r[0] != 0) {
            *m.entry(i64::from(run[0])).or_insert(0usize) += run.len();
        }
        m.into_iter().collect()
    }

    /// The label of voxel `(i, j, k)`, which must be in the grid.
    #[inline]
    pub fn label(&self, i: usize, j: usize, k: usize) -> i64 {
        i64::from(self.labels[i + self.dims[0] * (j + self.dims[1] * k)])
    }

    /// One voxel's volume, cubic millimetres.
    pub fn voxel_volume_mm3(&self) -> f64 {
        self.voxel_mm.iter().product()
    }

    /// A report: grid, voxel size, frame, affine, and each label's voxels and volume.
    pub fn report(&self) -> String {
        let mut s = format!(
            "label volume: {} x {} x {} voxels of {:.4} x {:.4} x {:.4} mm\nframe: {}\naffine (voxel to mm): {:?}\nlabels (voxels, volume in mm^3):",
            self.dims[0],
            self.dims[1],
            self.dims[2],
            self.voxel_mm[0],
            self.voxel_mm[1],
            self.voxel_mm[2],
            self.frame,
            self.affine
        );
        let counts = self.label_counts();
        let lines: Vec<(f64, String)> = counts
            .iter()
            .map(|&(l, n)| (n as f64, format!("{l}: {n} voxels, {:.1} mm^3", n as f64 * self.voxel_volume_mm3())))
            .collect();
        s += &crate::listing::capped_lines(&lines, "voxels");
        // A label map has tens to a few hundred labels; an intensity image read as one has a
        // label for every grey level.
        if counts.len() > MANY_LABELS {
            s += &format!(
                "\n{} labels: a label map (segmentation) has tens to hundreds; is this an intensity image (a T1 or T2 scan)?",
                counts.len()
            );
        }
        s
    }
}

/// Whether `path` names a label volume format (`.nii`, `.nii.gz`, `.mgh`, `.mgz`).
pub fn is_label_path(path: &Path) -> bool {
    let (ext, _) = super::extension(path);
    matches!(ext.as_str(), "nii" | "mgh" | "mgz")
}

/// Reads a label volume by its extension: NIfTI-1 (`.nii`, `.nii.gz`; the sform where its code is
/// set, else the qform, else the voxel sizes) or MGH (`.mgh`, `.mgz`; its direction cosines,
/// voxel sizes and centre). Refuses truncated files, wrong magic numbers (NIfTI-2 named), 4-D
/// series, scaled data, values that are not whole numbers and all-zero volumes, naming the file
/// and the field; notes anisotropic voxels and oblique frames.
pub fn read_labels(path: &Path) -> Result<LabelVolume> {
    let (ext, gz) = super::extension(path);
    let mut v = match ext.as_str() {
        "nii" => read_nifti(path, &super::gz::read_bytes(path, gz, "nii")?)?,
        "mgh" => read_mgh(path, &super::gz::read_bytes(path, gz, "mgh")?)?,
        "mgz" => read_mgh(path, &super::gz::read_bytes(path, true, "mgh")?)?,
        _ => {
            return Err(ImportError::UnknownFormat { path: path.to_owned(), expected: ".nii, .nii.gz, .mgh or .mgz" });
        }
    };
    let axes = std::array::from_fn(|r| [v.affine[r][0], v.affine[r][1], v.affine[r][2]]);
    let offset_finite = v.affine.iter().all(|row| row[3].is_finite());
    if let Some(why) = super::unusable_axes(axes)
        .or_else(|| (!offset_finite).then(|| "has an offset that is not a finite number".into()))
    {
        return Err(invalid(
            path,
            format!("the voxel-to-world affine ({})", v.frame),
            format!(
                "{:?} {why}; expected three independent voxel axes of non-zero size (fix the header's pixdim / srow / quatern fields, or the MGH voxel sizes and direction cosines, in the tool that wrote it)",
                v.affine
            ),
        ));
    }
    if v.labels.iter().all(|&l| l == 0) {
        return Err(invalid(
            path,
            "voxels",
            "every voxel is 0: no labels; expected a label map (aseg, a segmentation)",
        ));
    }
    let (lo, hi) = v.voxel_mm.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
    if hi > 1.01 * lo {
        v.notes.push(format!(
            "{}: anisotropic voxels {:?} mm: interfaces are resolved to {hi:.3} mm along the coarsest axis",
            path.display(),
            v.voxel_mm
        ));
    }
    let oblique = (0..3).any(|c| {
        let col = [v.affine[0][c], v.affine[1][c], v.affine[2][c]];
        let n = col.iter().map(|x| x * x).sum::<f64>().sqrt();
        col.iter().filter(|x| x.abs() > 1e-3 * n).count() > 1
    });
    if oblique {
        v.notes.push(format!(
            "{}: the voxel axes are oblique to the world axes (the affine has off-axis terms): positions are mapped through it",
            path.display()
        ));
    }
    Ok(v)
}

/// The bytes `at..at + n` of `data`, or a truncation error naming `what`.
fn take<'a>(path: &Path, data: &'a [u8], at: usize, n: usize, what: &str) -> Result<&'a [u8]> {
    data.get(at..at.saturating_add(n)).ok_or_else(|| ImportError::Truncated {
        path: path.to_owned(),
        what: what.to_owned(),
        needed: (at.saturating_add(n)) as u64,
        available: data.len() as u64,
    })
}

/// `count` voxel values of type `ty` from `bytes`, each a whole number in the 32-bit range.
fn voxel_labels(path: &Path, bytes: &[u8], ty: PlyType, big: bool) -> Result<Vec<i32>> {
    let mut out = Vec::with_capacity(bytes.len() / ty.size());
    for (i, b) in bytes.chunks_exact(ty.size()).enumerate() {
        let v = ty.decode(b, big);
        if !(v.is_finite() && v.fract() == 0.0) {
            return Err(invalid(
                path,
                format!("voxel {i}"),
                format!(
                    "value {v}; expected whole-number labels (is this an intensity image rather than a label map?)"
                ),
            ));
        }
        if !(f64::from(i32::MIN)..=f64::from(i32::MAX)).contains(&v) {
            return Err(invalid(
                path,
                format!("voxel {i}"),
                format!(
                    "label {v}; expected labels from {} to {} (renumber the labels, for example with FreeSurfer's mri_binarize --replace or nibabel)",
                    i32::MIN,
                    i32::MAX
                ),
            ));
        }
        out.push(v as i32);
    }
    Ok(out)
}

fn read_nifti(path: &Path, data: &[u8]) -> Result<LabelVolume> {
    let head = take(path, data, 0, 348, "the NIfTI-1 header (348 bytes)")?;
    let size_le = i32::from_le_bytes(head[0..4].try_into().unwrap_or_default());
    let size_be = i32::from_be_bytes(head[0..4].try_into().unwrap_or_default());
    let big = match (size_le, size_be) {
        (348, _) => false,
        (_, 348) => true,
        (540, _) | (_, 540) => {
            return Err(ImportError::Unsupported {
                path: path.to_owned(),
                what: "NIfTI-2".into(),
                instead: "expected NIfTI-1 (convert with nibabel: nib.Nifti1Image(img.dataobj, img.affine))".into(),
            });
        }
        _ => return Err(invalid(path, "sizeof_hdr", format!("{size_le}; expected 348 (a NIfTI-1 header)"))),
    };
    let magic = &head[344..348];
    if magic != b"n+1\0" {
        let what = if magic == b"ni1\0" {
            "a header with its data in a separate .img file (magic ni1); expected a single .nii file (magic n+1)"
                .to_owned()
        } else {
            format!("magic {magic:?}; expected \"n+1\"")
        };
        return Err(invalid(path, "magic", what));
    }
    let i16_at = |o: usize| {
        let b = [head[o], head[o + 1]];
        if big { i16::from_be_bytes(b) } else { i16::from_le_bytes(b) }
    };
    let f32_at = |o: usize| {
        let b = [head[o], head[o + 1], head[o + 2], head[o + 3]];
        f64::from(if big { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) })
    };
    let dim: Vec<i64> = (0..8).map(|k| i64::from(i16_at(40 + 2 * k))).collect();
    let ndim = dim[0];
    if !(3..=7).contains(&ndim) || dim[1..4].iter().any(|&d| d < 1) {
        return Err(invalid(
            path,
            "dim",
            format!("{:?}; expected 3 spatial dimensions of at least 1 voxel", &dim[..4]),
        ));
    }
    if dim[4..=ndim as usize].iter().any(|&d| d < 0) {
        return Err(invalid(
            path,
            "dim",
            format!("{:?}: a negative size; expected sizes of 0 or more", &dim[..=ndim as usize]),
        ));
    }
    if dim[4..=ndim as usize].iter().any(|&d| d > 1) {
        return Err(invalid(
            path,
            "dim",
            format!(
                "{:?}: more than one volume (a time series); expected a single 3-D label map",
                &dim[..=ndim as usize]
            ),
        ));
    }
    let ty = match i16_at(70) {
        2 => PlyType::U8,
        4 => PlyType::I16,
        8 => PlyType::I32,
        16 => PlyType::F32,
        64 => PlyType::F64,
        256 => PlyType::I8,
        512 => PlyType::U16,
        768 => PlyType::U32,
        1024 => PlyType::I64,
        1280 => PlyType::U64,
        other => {
            return Err(ImportError::Unsupported {
                path: path.to_owned(),
                what: format!("NIfTI datatype {other}"),
                instead: "expected an integer or float type (uint8 .. uint64, float32, float64)".into(),
            });
        }
    };
    let (slope, inter) = (f32_at(112), f32_at(116));
    if !(slope == 0.0 || slope == 1.0) || inter != 0.0 {
        return Err(invalid(
            path,
            "scl_slope",
            format!("scaling {slope} x + {inter}; expected labels stored as they are (slope 0 or 1, intercept 0)"),
        ));
    }
    let empty_axis = dim[4..=ndim as usize].contains(&0);
    let dims = [dim[1] as usize, dim[2] as usize, dim[3] as usize];
    let pix = [f32_at(80).abs(), f32_at(84).abs(), f32_at(88).abs()];
    // Spatial units: mm (2), m (1), um (3); unknown (0) taken as mm.
    let unit = match head[123] & 0x07 {
        1 => 1000.0,
        3 => 1e-3,
        _ => 1.0,
    };
    let (qform, sform) = (i16_at(252), i16_at(254));
    let code = |c: i16| match c {
        1 => "scanner",
        2 => "aligned",
        3 => "Talairach",
        4 => "MNI 152",
        5 => "template",
        _ => "unknown",
    };
    let mut quaternion_note = None;
    let (affine, frame) = if sform > 0 {
        let row = |o: usize| [f32_at(o) * unit, f32_at(o + 4) * unit, f32_at(o + 8) * unit, f32_at(o + 12) * unit];
        ([row(280), row(296), row(312)], format!("NIfTI sform ({}), millimetres", code(sform)))
    } else if qform > 0 {
        let (mut b, mut c, mut d) = (f32_at(256), f32_at(260), f32_at(264));
        // As nifti1_io's quatern_to_mat44: (b, c, d) of norm 1 or more is a rotation by 180
        // degrees (a = 0) about (b, c, d) normalised; a norm well above 1 is a corrupt header,
        // said in a note (it once gave a non-orthogonal frame of 75 mm voxels silently).
        let n2 = b * b + c * c + d * d;
        let a = if 1.0 - n2 < 1e-7 {
            if n2 > 1.0 + 1e-6 {
                quaternion_note = Some(format!(
                    "{}: the qform's quatern_b, c, d ({b}, {c}, {d}) have norm {:.6} > 1 (no unit quaternion): read as a rotation by 180 degrees about their direction, as nifti1_io does; check the header",
                    path.display(),
                    n2.sqrt()
                ));
            }
            let k = 1.0 / n2.sqrt();
            (b, c, d) = (b * k, c * k, d * k);
            0.0
        } else {
            (1.0 - n2).sqrt()
        };
        let qfac = if f32_at(76) < 0.0 { -1.0 } else { 1.0 };
        let r = [
            [a * a + b * b - c * c - d * d, 2.0 * (b * c - a * d), 2.0 * (b * d + a * c)],
            [2.0 * (b * c + a * d), a * a + c * c - b * b - d * d, 2.0 * (c * d - a * b)],
            [2.0 * (b * d - a * c), 2.0 * (c * d + a * b), a * a + d * d - c * c - b * b],
        ];
        let s = [pix[0], pix[1], pix[2] * qfac];
        let off = [f32_at(268), f32_at(272), f32_at(276)];
        let rows: [[f64; 4]; 3] = std::array::from_fn(|i| {
            [r[i][0] * s[0] * unit, r[i][1] * s[1] * unit, r[i][2] * s[2] * unit, off[i] * unit]
        });
        (rows, format!("NIfTI qform ({}), millimetres", code(qform)))
    } else {
        let rows = [[pix[0] * unit, 0.0, 0.0, 0.0], [0.0, pix[1] * unit, 0.0, 0.0], [0.0, 0.0, pix[2] * unit, 0.0]];
        (rows, "voxel sizes only (the file sets neither sform nor qform): not a scanner frame".into())
    };
    let voxel_mm = std::array::from_fn(|c| (0..3).map(|r| affine[r][c] * affine[r][c]).sum::<f64>().sqrt());
    let offset = f32_at(108);
    if !(offset >= 348.0 && offset.fract() == 0.0) {
        return Err(invalid(path, "vox_offset", format!("{offset}; expected a whole number of bytes >= 348")));
    }
    let count = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).unwrap_or(usize::MAX);
    let what = format!("the voxel data (from vox_offset {offset})");
    let bytes = take(path, data, offset as usize, count.saturating_mul(ty.size()), &what)?;
    let labels = voxel_labels(path, bytes, ty, big)?;
    let mut notes: Vec<String> = quaternion_note.into_iter().collect();
    if empty_axis {
        notes.push(format!(
            "{}: dim {:?} gives an axis of no voxels past the three spatial ones: read as the single volume its data holds",
            path.display(),
            &dim[..=ndim as usize]
        ));
    }
    if unit != 1.0 {
        let given = if unit > 1.0 { "metres" } else { "micrometres" };
        notes.push(format!(
            "{}: the header gives its lengths in {given} (xyzt_units): converted to millimetres",
            path.display()
        ));
    }
    Ok(LabelVolume { dims, voxel_mm, affine, frame, labels, notes })
}

fn read_mgh(path: &Path, data: &[u8]) -> Result<LabelVolume> {
    let head = take(path, data, 0, 284, "the MGH header (284 bytes)")?;
    let i32_at = |o: usize| i32::from_be_bytes([head[o], head[o + 1], head[o + 2], head[o + 3]]);
    let f32_at = |o: usize| f64::from(f32::from_be_bytes([head[o], head[o + 1], head[o + 2], head[o + 3]]));
    if i32_at(0) != 1 {
        return Err(invalid(path, "version", format!("{}; expected 1 (an MGH volume, big-endian)", i32_at(0))));
    }
    let d = [i32_at(4), i32_at(8), i32_at(12), i32_at(16)];
    if d.iter().any(|&x| x < 1) {
        return Err(invalid(path, "dimensions", format!("{d:?}; expected width, height, depth, frames of at least 1")));
    }
    if d[3] > 1 {
        return Err(invalid(path, "frames", format!("{}; expected a single 3-D label map", d[3])));
    }
    let ty = match i32_at(20) {
        0 => PlyType::U8,
        1 => PlyType::I32,
        3 => PlyType::F32,
        4 => PlyType::I16,
        other => {
            return Err(ImportError::Unsupported {
                path: path.to_owned(),
                what: format!("MGH type {other}"),
                instead: "expected 0 (uchar), 1 (int), 3 (float) or 4 (short)".into(),
            });
        }
    };
    let dims = [d[0] as usize, d[1] as usize, d[2] as usize];
    let good_ras = i16::from_be_bytes([head[28], head[29]]) != 0;
    let mut notes = Vec::new();
    let (affine, voxel_mm, frame) = if good_ras {
        let size = [f32_at(30), f32_at(34), f32_at(38)];
        // A negative size is no mirroring FreeSurfer writes (the cosines carry the axes'
        // directions), and it would give the mesher a negative voxel.
        if size.iter().any(|&s| s < 0.0 || !s.is_finite()) {
            return Err(invalid(
                path,
                "voxel sizes (xsize, ysize, zsize)",
                format!(
                    "{size:?}; expected positive sizes in millimetres (the direction cosines give the axes' directions)"
                ),
            ));
        }
        // Direction cosines: x_r x_a x_s, y_r ..., z_r ... (columns of the rotation).
        let mut mdc: [[f64; 3]; 3] = std::array::from_fn(|c| std::array::from_fn(|r| f32_at(42 + 12 * c + 4 * r)));
        // Cosines of another length than 1 would scale the voxels past their sizes: made unit,
        // as FreeSurfer takes them, with a note (a zero or non-finite one is left to the affine
        // check, which names the axis).
        for (c, col) in mdc.iter_mut().enumerate() {
            let len = col.iter().map(|v| v * v).sum::<f64>().sqrt();
            if len.is_finite() && len > 0.0 && (len - 1.0).abs() > 1e-4 {
                notes.push(format!(
                    "{}: the direction cosines of axis {c} have length {len:.6}, not 1: made unit (the voxel size {} mm stands)",
                    path.display(),
                    size[c]
                ));
                col.iter_mut().for_each(|v| *v /= len);
            }
        }
        let c_ras = [f32_at(78), f32_at(82), f32_at(86)];
        let m: [[f64; 3]; 3] = std::array::from_fn(|r| std::array::from_fn(|c| mdc[c][r] * size[c]));
        let half = [dims[0] as f64 / 2.0, dims[1] as f64 / 2.0, dims[2] as f64 / 2.0];
        let rows: [[f64; 4]; 3] = std::array::from_fn(|r| {
            let p0 = c_ras[r] - (0..3).map(|c| m[r][c] * half[c]).sum::<f64>();
            [m[r][0], m[r][1], m[r][2], p0]
        });
        (rows, size, "MGH scanner RAS, millimetres".to_owned())
    } else {
        let rows = [
            [-1.0, 0.0, 0.0, dims[0] as f64 / 2.0],
            [0.0, 0.0, 1.0, -(dims[2] as f64) / 2.0],
            [0.0, -1.0, 0.0, dims[1] as f64 / 2.0],
        ];
        (rows, [1.0; 3], "FreeSurfer's default (the file has no RAS: 1 mm coronal conformed), millimetres".to_owned())
    };
    let count = dims.iter().try_fold(1usize, |a, &x| a.checked_mul(x)).unwrap_or(usize::MAX);
    let bytes = take(path, data, 284, count.saturating_mul(ty.size()), "the voxel data")?;
    let labels = voxel_labels(path, bytes, ty, true)?;
    Ok(LabelVolume { dims, voxel_mm, affine, frame, labels, notes })
}
