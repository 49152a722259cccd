//! Label volumes as clinicians have them: NIfTI-1 (little- and big-endian, gzipped, sform or
//! qform) and FreeSurfer's MGH/MGZ, read with their affine and labels; bad files refused naming
//! the file and the field; anisotropic voxels and oblique frames noted.

mod common;

use common::{gzip, write};
use fissure_preprocess::import::{ImportError, read_labels};

/// A 6 x 5 x 4 label map: 0 outside, 2 (white matter) in a core, 3 (cortex) around it, 41 in one
/// corner voxel.
fn labels() -> Vec<i16> {
    let mut v = vec![0i16; 6 * 5 * 4];
    for k in 0..4 {
        for j in 0..5 {
            for i in 0..6 {
                let l = if (1..5).contains(&i) && (1..4).contains(&j) && (1..3).contains(&k) {
                    if (2..4).contains(&i) && j == 2 { 2 } else { 3 }
                } else {
                    0
                };
                v[i + 6 * (j + 5 * k)] = l;
            }
        }
    }
    v[0] = 41;
    v
}

/// A NIfTI-1 single file of `labels()` as int16, with voxel sizes 1 x 1 x 2.5 mm and either the
/// sform (an oblique one: rotated 30 degrees about z, shifted) or only the qform (identity
/// rotation, shifted).
fn nifti(big: bool, sform: bool) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    let put_i32 = |h: &mut Vec<u8>, o: usize, v: i32| {
        h[o..o + 4].copy_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() })
    };
    let put_i16 = |h: &mut Vec<u8>, o: usize, v: i16| {
        h[o..o + 2].copy_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() })
    };
    let put_f32 = |h: &mut Vec<u8>, o: usize, v: f32| {
        h[o..o + 4].copy_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() })
    };
    put_i32(&mut h, 0, 348);
    for (k, d) in [3, 6, 5, 4, 1, 1, 1, 1].into_iter().enumerate() {
        put_i16(&mut h, 40 + 2 * k, d);
    }
    put_i16(&mut h, 70, 4);
    put_i16(&mut h, 72, 16);
    for (k, p) in [1.0, 1.0, 1.0, 2.5].into_iter().enumerate() {
        put_f32(&mut h, 76 + 4 * k, p);
    }
    put_f32(&mut h, 108, 352.0);
    put_f32(&mut h, 112, 1.0);
    h[123] = 2; // millimetres
    put_i16(&mut h, 252, 1);
    put_f32(&mut h, 268, -10.0);
    put_f32(&mut h, 272, 20.0);
    put_f32(&mut h, 276, -30.0);
    if sform {
        put_i16(&mut h, 254, 4);
        let (c, s) = (30f32.to_radians().cos(), 30f32.to_radians().sin());
        let rows = [[c, -s, 0.0, 5.0], [s, c, 0.0, 6.0], [0.0, 0.0, 2.5, 7.0]];
        for (r, row) in rows.iter().enumerate() {
            for (k, &x) in row.iter().enumerate() {
                put_f32(&mut h, 280 + 16 * r + 4 * k, x);
            }
        }
    }
    h[344..348].copy_from_slice(b"n+1\0");
    for l in labels() {
        h.extend(if big { l.to_be_bytes() } else { l.to_le_bytes() });
    }
    h
}

/// The same map as MGH (big-endian, int type), 1 mm voxels, identity directions, centre at
/// (1, 2, 3).
fn mgh() -> Vec<u8> {
    let mut h = Vec::new();
    for v in [1i32, 6, 5, 4, 1, 1, 0] {
        h.extend(v.to_be_bytes());
    }
    h.extend(1i16.to_be_bytes());
    for v in [1.0f32, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 2.0, 3.0] {
        h.extend(v.to_be_bytes());
    }
    h.resize(284, 0);
    for l in labels() {
        h.extend(i32::from(l).to_be_bytes());
    }
    h
}

fn expected_counts() -> Vec<(i64, usize)> {
    let v = labels();
    let n = |l: i16| v.iter().filter(|&&x| x == l).count();
    vec![(2, n(2)), (3, n(3)), (41, 1)]
}

#[test]
fn nifti_and_mgh_label_maps_read_with_their_affine() {
    let dir = tempfile::tempdir().expect("dir");
    let want: Vec<i32> = labels().into_iter().map(i32::from).collect();
    // The qform: identity rotation, the offset, the voxel sizes.
    for (name, bytes) in
        [("le.nii", nifti(false, false)), ("be.nii", nifti(true, false)), ("z.nii.gz", gzip(&nifti(false, false)))]
    {
        let v = read_labels(&write(dir.path(), name, &bytes)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(v.dims, [6, 5, 4], "{name}");
        assert_eq!(v.labels, want, "{name}");
        assert_eq!(v.affine, [[1.0, 0.0, 0.0, -10.0], [0.0, 1.0, 0.0, 20.0], [0.0, 0.0, 2.5, -30.0]], "{name}");
        assert_eq!(v.label_counts(), expected_counts());
        assert!(v.frame.contains("qform (scanner)"), "{}", v.frame);
        assert!(v.notes.iter().any(|n| n.contains("anisotropic voxels")), "{:?}", v.notes);
        assert!(!v.notes.iter().any(|n| n.contains("oblique")), "{:?}", v.notes);
        assert!(!v.notes.iter().any(|n| n.contains("converted to millimetres")), "{:?}", v.notes);
        let r = v.report();
        assert!(
            r.contains("6 x 5 x 4 voxels of 1.0000 x 1.0000 x 2.5000 mm") && r.contains("  41: 1 voxels, 2.5 mm^3"),
            "{r}"
        );
    }
    // A qform quaternion (b, c, d) of norm above 1, (5, 5, 5): a rotation by 180 degrees about
    // (1, 1, 1) / sqrt(3) (as nifti1_io reads it), voxel sizes kept, and a note; unit-length
    // (0, 0, 1) is the same rotation about z, without one.
    for (q, note) in [([5f32, 5.0, 5.0], true), ([0.0, 0.0, 1.0], false)] {
        let mut bad = nifti(false, false);
        for (k, x) in q.iter().enumerate() {
            bad[256 + 4 * k..260 + 4 * k].copy_from_slice(&x.to_le_bytes());
        }
        let v = read_labels(&write(dir.path(), "quaternion.nii", &bad)).expect("read");
        let n = 1.0 / 3.0;
        let want_r = if note {
            [[2.0 * n - 1.0, 2.0 * n, 2.0 * n], [2.0 * n, 2.0 * n - 1.0, 2.0 * n], [2.0 * n, 2.0 * n, 2.0 * n - 1.0]]
        } else {
            [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]
        };
        let pix = [1.0, 1.0, 2.5];
        for r in 0..3 {
            for c in 0..3 {
                assert!((v.affine[r][c] - want_r[r][c] * pix[c]).abs() < 1e-6, "{q:?}: {:?}", v.affine);
            }
        }
        assert!((v.voxel_mm[2] - 2.5).abs() < 1e-6, "{:?}", v.voxel_mm);
        let said = v.notes.iter().any(|n| n.contains("quatern_b, c, d (5, 5, 5) have norm 8.660254 > 1"));
        assert_eq!(said, note, "{:?}", v.notes);
    }
    // A header in metres: converted, and said.
    let mut metres = nifti(false, false);
    metres[123] = 1;
    let v = read_labels(&write(dir.path(), "metres.nii", &metres)).expect("read");
    assert_eq!(v.affine, [[1e3, 0.0, 0.0, -1e4], [0.0, 1e3, 0.0, 2e4], [0.0, 0.0, 2.5e3, -3e4]]);
    assert!(
        v.notes
            .iter()
            .any(|n| n.contains("metres.nii: the header gives its lengths in metres (xyzt_units): converted")),
        "{:?}",
        v.notes
    );
    // The sform wins over the qform; an oblique one is noted.
    let v = read_labels(&write(dir.path(), "oblique.nii", &nifti(false, true))).expect("read");
    assert!(v.frame.contains("sform (MNI 152)"), "{}", v.frame);
    assert!((v.affine[0][1] + 0.5).abs() < 1e-6 && (v.affine[1][0] - 0.5).abs() < 1e-6, "{:?}", v.affine);
    assert!((v.voxel_mm[0] - 1.0).abs() < 1e-6 && (v.voxel_mm[2] - 2.5).abs() < 1e-6, "{:?}", v.voxel_mm);
    assert!(v.notes.iter().any(|n| n.contains("oblique")), "{:?}", v.notes);
    // MGH and MGZ: the centre of the grid at c_ras.
    for (name, bytes) in [("aseg.mgh", mgh()), ("aseg.mgz", gzip(&mgh()))] {
        let v = read_labels(&write(dir.path(), name, &bytes)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(v.labels, want, "{name}");
        assert_eq!(v.affine, [[1.0, 0.0, 0.0, -2.0], [0.0, 1.0, 0.0, -0.5], [0.0, 0.0, 1.0, 1.0]], "{name}");
        assert!(v.frame.contains("MGH scanner RAS"), "{}", v.frame);
    }
}

#[test]
fn bad_label_maps_are_refused_naming_the_file_and_the_field() {
    let dir = tempfile::tempdir().expect("dir");
    let good = nifti(false, false);
    let with = |o: usize, b: &[u8]| {
        let mut v = good.clone();
        v[o..o + b.len()].copy_from_slice(b);
        v
    };
    let mut zeros = good.clone();
    zeros[352..].fill(0);
    let mut float = with(70, &16i16.to_le_bytes());
    float.truncate(352);
    float.extend(std::iter::repeat_n(0.5f32.to_le_bytes(), 120).flatten());
    // int64 labels, one of them past the 32 bits a label is stored in.
    let mut wide = with(70, &1024i16.to_le_bytes());
    wide.truncate(352);
    wide.extend((0..120i64).flat_map(|i| if i == 7 { 1i64 << 40 } else { 2 }.to_le_bytes()));
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("cut.nii", good[..400].to_vec(), "the file ends early: reading the voxel data"),
        ("short.nii", good[..200].to_vec(), "the NIfTI-1 header"),
        ("magic.nii", with(344, b"xyz\0"), "magic"),
        ("pair.nii", with(344, b"ni1\0"), "separate .img file"),
        ("nifti2.nii", with(0, &540i32.to_le_bytes()), "NIfTI-2"),
        ("size.nii", with(0, &100i32.to_le_bytes()), "sizeof_hdr"),
        ("zeros.nii", zeros, "every voxel is 0"),
        ("float.nii", float, "voxel 0: value 0.5; expected whole-number labels"),
        ("wide.nii", wide, "voxel 7: label 1099511627776; expected labels from -2147483648 to 2147483647"),
        (
            "series.nii",
            {
                let mut s = with(40, &4i16.to_le_bytes());
                s[48..50].copy_from_slice(&3i16.to_le_bytes());
                s
            },
            "time series",
        ),
        (
            "negative.nii",
            {
                let mut s = with(40, &4i16.to_le_bytes());
                s[48..50].copy_from_slice(&(-2i16).to_le_bytes());
                s
            },
            "a negative size",
        ),
        ("type.nii", with(70, &32i16.to_le_bytes()), "NIfTI datatype 32"),
        ("scaled.nii", with(112, &2f32.to_le_bytes()), "scl_slope"),
        (
            "version.mgh",
            {
                let mut m = mgh();
                m[3] = 2;
                m
            },
            "version",
        ),
        ("cut.mgz", gzip(&mgh()[..300]), "the voxel data"),
        ("offset.nii", with(108, &1e7f32.to_le_bytes()), "the voxel data (from vox_offset 10000000)"),
        // Affines that cannot place a mesh: named as the header's, not found later as a flat
        // mesh.
        ("pixdim.nii", with(80, &0f32.to_le_bytes()), "(NIfTI qform (scanner), millimetres)"),
        ("sform.nii", with(254, &1i16.to_le_bytes()), "maps axis 0 to zero length"),
        (
            "nan.nii",
            {
                let mut v = with(254, &1i16.to_le_bytes());
                for (k, x) in [1f32, 0.0, 0.0, f32::NAN, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0].into_iter().enumerate()
                {
                    v[280 + 4 * k..284 + 4 * k].copy_from_slice(&x.to_le_bytes());
                }
                v
            },
            "has an offset that is not a finite number",
        ),
        (
            "flat.nii",
            {
                let mut v = with(254, &1i16.to_le_bytes());
                for (k, x) in [1f32, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 2.0, 0.0].into_iter().enumerate() {
                    v[280 + 4 * k..284 + 4 * k].copy_from_slice(&x.to_le_bytes());
                }
                v
            },
            "is singular",
        ),
        (
            "voxel.mgh",
            {
                let mut m = mgh();
                m[30..34].copy_from_slice(&0f32.to_be_bytes());
                m
            },
            "maps axis 0 to zero length",
        ),
        (
            "negative.mgh",
            {
                let mut m = mgh();
                m[34..38].copy_from_slice(&(-1f32).to_be_bytes());
                m
            },
            "voxel sizes (xsize, ysize, zsize)",
        ),
    ];
    for (name, bytes, want) in cases {
        let err = read_labels(&write(dir.path(), name, &bytes)).expect_err(name);
        let msg = err.to_string();
        assert!(msg.contains(name) && msg.contains(want), "{name}: {msg}");
        assert!(!matches!(err, ImportError::Io { .. }), "{name}");
    }
    // Direction cosines of length 2 on axis 1: made unit, the voxel size kept, and said.
    let mut long = mgh();
    long[58..62].copy_from_slice(&2f32.to_be_bytes());
    let v = read_labels(&write(dir.path(), "long.mgh", &long)).expect("read");
    assert_eq!(v.affine, read_labels(&write(dir.path(), "unit.mgh", &mgh())).expect("read").affine);
    assert!(
        v.notes.iter().any(|n| n.contains("long.mgh: the direction cosines of axis 1 have length 2")),
        "{:?}",
        v.notes
    );
    // A 4-D header with no frames along its fourth axis: read as the one volume its data holds,
    // and said.
    let mut empty_axis = with(40, &4i16.to_le_bytes());
    empty_axis[48..50].copy_from_slice(&0i16.to_le_bytes());
    let v = read_labels(&write(dir.path(), "no_frames.nii", &empty_axis)).expect("read");
    assert_eq!(v.dims, [6, 5, 4]);
    assert!(
        v.notes.iter().any(|n| n.contains("no_frames.nii: dim [4, 6, 5, 4, 0] gives an axis of no voxels")),
        "{:?}",
        v.notes
    );
}

/// A little-endian NIfTI-1 of int16 `labels` on a `dims` grid of 1 mm voxels, its sform a shift
/// by `offset` mm.
fn nifti_of(dims: [usize; 3], labels: &[i16], offset: [f32; 3]) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    h[0..4].copy_from_slice(&348i32.to_le_bytes());
    for (k, d) in [3, dims[0] as i16, dims[1] as i16, dims[2] as i16, 1, 1, 1, 1].into_iter().enumerate() {
        h[40 + 2 * k..42 + 2 * k].copy_from_slice(&d.to_le_bytes());
    }
    h[70..72].copy_from_slice(&4i16.to_le_bytes());
    for (k, p) in [1.0f32, 1.0, 1.0, 1.0].into_iter().enumerate() {
        h[76 + 4 * k..80 + 4 * k].copy_from_slice(&p.to_le_bytes());
    }
    h[108..112].copy_from_slice(&352f32.to_le_bytes());
    h[123] = 2;
    h[254..256].copy_from_slice(&1i16.to_le_bytes());
    let rows = [[1.0f32, 0.0, 0.0, offset[0]], [0.0, 1.0, 0.0, offset[1]], [0.0, 0.0, 1.0, offset[2]]];
    for (r, row) in rows.iter().enumerate() {
        for (k, &x) in row.iter().enumerate() {
            h[280 + 16 * r + 4 * k..284 + 16 * r + 4 * k].copy_from_slice(&x.to_le_bytes());
        }
    }
    h[344..348].copy_from_slice(b"n+1\0");
    h.extend(labels.iter().flat_map(|l| l.to_le_bytes()));
    h
}

/// Two concentric balls on a 26^3 grid of 1 mm voxels centred at the origin: label 2 within
/// 6 mm, label 3 from 6 to 10 mm, label 24 (to be left out) from 10 to 11 mm.
fn balls() -> Vec<u8> {
    let n = 26;
    let mut l = vec![0i16; n * n * n];
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = [i, j, k].map(|x| x as f64 - 12.5);
                let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                l[i + n * (j + n * k)] = if r < 6.0 {
                    2
                } else if r < 10.0 {
                    3
                } else if r < 11.0 {
                    24
                } else {
                    0
                };
            }
        }
    }
    nifti_of([n, n, n], &l, [-12.5, -12.5, -12.5])
}

#[test]
fn a_label_map_meshes_with_a_region_per_label_and_compiles_in_a_scenario() {
    use fissure_preprocess::labelmesh::{LabelInterfaces, mesh_labels};
    use fissure_preprocess::stuffing::Resolution;
    let dir = tempfile::tempdir().expect("dir");
    let path = write(dir.path(), "balls.nii.gz", &gzip(&balls()));
    let v = read_labels(&path).expect("read");
    let m = mesh_labels(
        &v,
        &[2, 3],
        Resolution::TargetNodes(3000),
        None,
        LabelInterfaces::Cut,
        &fissure_preprocess::progress::NoProgress,
    )
    .expect("mesh");
    println!("{}\n{}", m.report, m.volume_lines());
    // Each label's meshed volume near its voxel volume (the regions are whole tetrahedra of a
    // ~1.3 mm lattice: within 15%), and near the analytic balls (voxels: within 5%).
    let ball = |r: f64| 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    let want = [(2, ball(6.0)), (3, ball(10.0) - ball(6.0))];
    assert_eq!(m.volumes.iter().map(|v| v.0).collect::<Vec<_>>(), vec![2, 3], "24 left out");
    for ((l, voxels, meshed), (wl, analytic)) in m.volumes.iter().zip(want) {
        assert_eq!(*l, wl);
        assert!((voxels / analytic - 1.0).abs() < 0.05, "{l}: voxels {voxels} vs {analytic}");
        assert!((meshed / voxels - 1.0).abs() < 0.15, "{l}: meshed {meshed} vs voxels {voxels}");
    }
    // The lattice cut by the interface: the faces between the labels have their nodes on the
    // voxel interface (to the cut's bisection), near the sphere the voxels sample, each label's
    // volume closer to its voxels' than the centroid labels left it, nothing added or lost.
    let f = &m.interfaces;
    assert_eq!(f.pairs.len(), 1);
    let (before, after) = (f.pairs[0].before, f.pairs[0].after);
    let c = f.counts.expect("cut");
    assert!(c.split > 0 && c.coned == 0, "{c:?}");
    assert!(after.vertex_mean < 0.5 * before.vertex_mean, "{before:?} -> {after:?}");
    let radii: Vec<f64> =
        interface_vertices(&m, 2, 3).iter().map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()).collect();
    let off = radii.iter().map(|r| (r - 6.0).abs()).fold(0.0, f64::max);
    let mean_off = radii.iter().map(|r| (r - 6.0).abs()).sum::<f64>() / radii.len() as f64;
    println!("2|3 interface vertices to the r = 6 sphere: max {off:.3}, mean {mean_off:.3} mm");
    assert!(off < 0.5 && mean_off < 0.2, "{off} {mean_off}");
    let ball2 = ball(6.0);
    let (meshed2, before2) = (m.volumes[0].2, m.volumes_before[0]);
    assert!((meshed2 - ball2).abs() < (before2 - ball2).abs(), "{meshed2} vs {ball2}, before {before2}");
    assert_label_mesh(&m, None);
    // Every tetrahedron's label is the voxel label at its centroid, apart from the boundary ones
    // that borrowed a neighbour's: few of them.
    assert!(m.labels.iter().all(|l| [2, 3].contains(l)));
    assert!(m.borrowed * 10 < m.labels.len(), "{} of {}", m.borrowed, m.labels.len());
    // Inner tetrahedra (centroid within 5 mm) are label 2, outer ones (beyond 7 mm) label 3.
    for (t, &l) in m.mesh.tets.iter().zip(&m.labels) {
        let c: [f64; 3] = std::array::from_fn(|k| t.iter().map(|&n| m.mesh.nodes[n as usize][k]).sum::<f64>() / 4.0);
        let r = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        assert!((r >= 5.0 || l == 2) && (r <= 7.0 || l == 3), "tetrahedron at r = {r:.2}: label {l}");
    }
    // The scenario: labels mapped to materials, units millimetres.
    let source = |units: &str, regions: &str| {
        format!(
            "schema = 1\nname = \"balls\"\nunits = \"{units}\"\n[mesh]\nkind = \"labels\"\npath = \"balls.nii.gz\"\ntarget_nodes = 3000\ninclude = [2, 3]\n{regions}\n[[materials]]\nname = \"white\"\nyoung_modulus_pa = 3000.0\npoisson_ratio = 0.45\ndensity_kg_per_m3 = 1000.0\n[[materials]]\nname = \"grey\"\nyoung_modulus_pa = 1500.0\npoisson_ratio = 0.45\ndensity_kg_per_m3 = 1000.0\n[[groups]]\nname = \"base\"\nselect = {{ half-space = {{ point = [0.0, 0.0, -8.0], normal = [0.0, 0.0, 1.0] }} }}\n"
        )
    };
    let compile = |text: String| {
        fissure::scenario::compile_with(&text, "balls.toml", dir.path(), fissure_preprocess::scenario::tools())
    };
    let (spec, report) =
        compile(source("mm", "regions = { 2 = \"white\", 3 = \"grey\" }")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(spec.model.mesh.region, m.labels.iter().map(|&l| (l - 2) as u16).collect::<Vec<_>>());
    assert!(report.is_some_and(|r| r.contains("labels (voxel volume vs meshed volume")));
    let err = compile(source("m", "regions = { 2 = \"white\", 3 = \"grey\" }"))
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.contains("units") && err.contains("0.001 m"), "{err}");
    let err = compile(source("mm", "regions = { 2 = \"white\" }")).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(err.contains("mesh.regions") && err.contains("3 ("), "{err}");
    // `interfaces = "centroid"`: the uncut mesh, labelled at centroids; an unknown mode refused.
    let (spec, report) = compile(source("mm", "interfaces = \"centroid\"\nregions = { 2 = \"white\", 3 = \"grey\" }"))
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(spec.model.num_tets() < m.mesh.tets.len());
    assert!(report.is_some_and(|r| r.contains("label interfaces not cut")));
    // A source from before cutting existed, its lists pinned to the centroid-labelled mesh
    // (`expect_tets`, no `interfaces`), keeps that mesh; the cut one would not match its lists.
    let pinned = |extra: &str| {
        compile(source(
            "mm",
            &format!("{extra}expect_tets = {}\nregions = {{ 2 = \"white\", 3 = \"grey\" }}", spec.model.num_tets()),
        ))
    };
    assert_eq!(pinned("").unwrap_or_else(|e| panic!("{e}")).0.model.num_tets(), spec.model.num_tets());
    let err = pinned("interfaces = \"cut\"\n").err().map(|e| e.to_string()).unwrap_or_default();
    assert!(err.contains("expect_tets") || err.contains("painted"), "{err}");
    let err = compile(source("mm", "interfaces = \"smooth\"\nregions = { 2 = \"white\", 3 = \"grey\" }"))
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.starts_with("balls.toml") && err.contains("[mesh]") && err.contains("`cut` or `centroid`"), "{err}");
}

/// The vertices of the faces between a tetrahedron labelled `a` and one labelled `b`.
fn interface_vertices(m: &fissure_preprocess::labelmesh::LabelMesh, a: i64, b: i64) -> Vec<[f64; 3]> {
    let mut faces: Vec<([u32; 3], i64)> = Vec::new();
    for (t, &l) in m.mesh.tets.iter().zip(&m.labels) {
        for skip in 0..4 {
            let mut f = [0u32; 3];
            let mut k = 0;
            for (i, &n) in t.iter().enumerate() {
                if i != skip {
                    f[k] = n;
                    k += 1;
                }
            }
            f.sort_unstable();
            faces.push((f, l));
        }
    }
    faces.sort_unstable();
    let mut nodes: Vec<u32> = faces
        .chunk_by(|x, y| x.0 == y.0)
        .filter(|run| run.len() == 2 && [run[0].1.min(run[1].1), run[0].1.max(run[1].1)] == [a.min(b), a.max(b)])
        .flat_map(|run| run[0].0)
        .collect();
    nodes.sort_unstable();
    nodes.dedup();
    nodes.into_iter().map(|n| m.mesh.nodes[n as usize]).collect()
}

/// Three labels in a 30 x 24 x 20 block of 1 mm voxels: 2 and 3 on either side of a plane
/// oblique to every axis (normal `PLANE_NORMAL`, through `PLANE_POINT`), and 4 above z = 13.3
/// (a plane the lattice does not hold either): two interfaces oblique to the lattice and a line
/// where the three labels meet.
const PLANE_NORMAL: [f64; 3] = [0.8, 0.5, 0.33];
const PLANE_POINT: [f64; 3] = [15.0, 12.0, 10.0];

fn oblique_labels() -> Vec<u8> {
    let n = [30usize, 24, 20];
    let len = PLANE_NORMAL.iter().map(|x| x * x).sum::<f64>().sqrt();
    let mut l = vec![0i16; n[0] * n[1] * n[2]];
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let p = [i as f64, j as f64, k as f64];
                let s: f64 = (0..3).map(|c| (p[c] - PLANE_POINT[c]) * PLANE_NORMAL[c] / len).sum();
                l[i + n[0] * (j + n[1] * k)] = if p[2] > 13.3 {
                    4
                } else if s < 0.0 {
                    2
                } else {
                    3
                };
            }
        }
    }
    nifti_of(n, &l, [0.0; 3])
}

/// Total volume and boundary area of a tetrahedral mesh, and whether every face is shared by at
/// most two tetrahedra.
fn volume_area(m: &fissure_preprocess::stuffing::TetMeshOut) -> (f64, f64, bool) {
    let p = |n: u32| m.nodes[n as usize];
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross =
        |a: [f64; 3], b: [f64; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let mut volume = 0.0;
    let mut faces = Vec::new();
    for t in &m.tets {
        let (a, b, c, d) = (p(t[0]), p(t[1]), p(t[2]), p(t[3]));
        let n = cross(sub(b, a), sub(c, a));
        let e = sub(d, a);
        volume += (n[0] * e[0] + n[1] * e[1] + n[2] * e[2]) / 6.0;
        for f in [[t[1], t[2], t[3]], [t[0], t[2], t[3]], [t[0], t[1], t[3]], [t[0], t[1], t[2]]] {
            let mut f = f;
            f.sort_unstable();
            faces.push(f);
        }
    }
    faces.sort_unstable();
    let mut area = 0.0;
    let mut manifold = true;
    for run in faces.chunk_by(|a, b| a == b) {
        manifold &= run.len() <= 2;
        if run.len() == 1 {
            let f = run[0];
            let n = cross(sub(p(f[1]), p(f[0])), sub(p(f[2]), p(f[0])));
            area += 0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        }
    }
    (volume, area, manifold)
}

/// The cut mesh conforms: every tetrahedron positive, no face shared by more than two, the
/// volume the mesher's (`volume`), and (where given) the boundary area: a piece not matched by
/// its neighbour would leave a crack, whose two sides add area.
fn assert_label_mesh(m: &fissure_preprocess::labelmesh::LabelMesh, area: Option<f64>) {
    use fissure_preprocess::stuffing::{MAX_DIHEDRAL_DEG, MIN_DIHEDRAL_DEG};
    assert_conforming(&m.mesh, m.report.volume, area);
    // The mesher's bound kept (or its own range, where its output is outside the rounded
    // bound); the report's figures of the cut mesh.
    let r = &m.report;
    let (lo, hi) = m.interfaces.uncut_dihedral_deg;
    assert!(r.min_dihedral_deg >= lo.min(MIN_DIHEDRAL_DEG) && r.max_dihedral_deg <= hi.max(MAX_DIHEDRAL_DEG), "{r}");
    assert_eq!((r.nodes, r.tets), (m.mesh.nodes.len(), m.mesh.tets.len()));
    assert_eq!(r.boundary_distance.len(), m.mesh.nodes.len());
    assert_eq!(m.labels.len(), m.mesh.tets.len());
}

fn assert_conforming(m: &fissure_preprocess::stuffing::TetMeshOut, volume: f64, area: Option<f64>) {
    let (v, a, manifold) = volume_area(m);
    println!("cut mesh: volume {v:.6} (mesher's {volume:.6}), boundary area {a:.6}");
    assert!(manifold, "a face shared by three tetrahedra");
    assert!((v / volume - 1.0).abs() < 1e-9, "volume {v} against {volume}");
    if let Some(want) = area {
        assert!((a / want - 1.0).abs() < 1e-6, "boundary area {a} against {want}: a crack");
    }
    for t in &m.tets {
        let p = t.map(|n| m.nodes[n as usize]);
        let e = |k: usize| [0, 1, 2].map(|c| p[k][c] - p[0][c]);
        let (a, b, c) = (e(1), e(2), e(3));
        let det = a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
            + a[2] * (b[0] * c[1] - b[1] * c[0]);
        assert!(det > 0.0, "a tetrahedron not positive: {t:?}");
    }
}

/// Region boundaries follow label interfaces the lattice does not hold: the lattice cut by
/// them puts the faces between labels 2 and 3 (away from where the three labels meet) on the
/// voxel staircase of the oblique plane, each label's volume within 1% of its voxels' (against
/// up to 4.8% labelled at centroids), and the mesh conforms (no crack: the block's boundary
/// area is its 3,600 mm^2).
#[test]
fn the_lattice_cut_by_label_interfaces_oblique_to_it_conforms_to_them() {
    use fissure_preprocess::labelmesh::{CUT_ALPHA, LabelInterfaces, mesh_labels};
    use fissure_preprocess::progress::NoProgress;
    use fissure_preprocess::stuffing::Resolution;
    let dir = tempfile::tempdir().expect("dir");
    let path = write(dir.path(), "oblique.nii", &oblique_labels());
    let v = read_labels(&path).expect("read");
    let m = mesh_labels(&v, &[], Resolution::Spacing(2.0), None, LabelInterfaces::Cut, &NoProgress).expect("mesh");
    println!("{}\n{}", m.report, m.volume_lines());
    assert_label_mesh(&m, Some(2.0 * (30.0 * 24.0 + 30.0 * 20.0 + 24.0 * 20.0)));
    let f = &m.interfaces;
    assert_eq!(f.pairs.iter().map(|p| p.labels).collect::<Vec<_>>(), vec![[2, 3], [2, 4], [3, 4]]);
    let c = f.counts.expect("cut");
    assert!(c.split > 0 && c.cut_points > 0, "{c:?}");
    for p in &f.pairs {
        assert!(p.after.faces > 0 && p.after.vertex_mean < 0.5 * p.before.vertex_mean, "{p:?}");
    }
    // Against the plane itself, below where the three labels meet: inside the block within a
    // voxel half-diagonal (the smoothed label map's interface is within that of the plane); on
    // the block's faces, where a node the interface crowds may not leave its place on the
    // surface, within CUT_ALPHA of an edge (2.83 mm here) more.
    let len = PLANE_NORMAL.iter().map(|x| x * x).sum::<f64>().sqrt();
    let to_plane = |p: &[f64; 3]| (0..3).map(|c| (p[c] - PLANE_POINT[c]) * PLANE_NORMAL[c] / len).sum::<f64>().abs();
    let on_face =
        |p: &[f64; 3]| (0..3).any(|c| (p[c] + 0.5).abs() < 1e-6 || (p[c] - [29.5, 23.5, 19.5][c]).abs() < 1e-6);
    let below: Vec<[f64; 3]> = interface_vertices(&m, 2, 3).into_iter().filter(|p| p[2] < 12.0).collect();
    let stats =
        |d: Vec<f64>| (d.len(), d.iter().copied().fold(0.0, f64::max), d.iter().sum::<f64>() / d.len().max(1) as f64);
    let inner = stats(below.iter().filter(|p| !on_face(p)).map(to_plane).collect());
    let face = stats(below.iter().filter(|p| on_face(p)).map(to_plane).collect());
    println!(
        "2|3 interface vertices below z = 12 to the plane (count, max, mean mm): inside {inner:?}, on the block's faces {face:?}"
    );
    assert!(inner.0 > 20 && inner.1 < 0.87 && inner.2 < 0.3, "{inner:?}");
    assert!(face.1 < 0.87 + CUT_ALPHA * 2.0 * 2f64.sqrt(), "{face:?}");
    for ((l, voxels, meshed), before) in m.volumes.iter().zip(&m.volumes_before) {
        assert!((meshed / voxels - 1.0).abs() < 0.01, "{l}: {meshed} vs {voxels} (before {before})");
    }
}

/// A fissure as a label map has it: two blocks of brain (labels 2 and 3) with a 4 mm band of CSF
/// (label 24) between them, 1 mm voxels, 32 x 20 x 16 mm.
fn fissure_labels() -> Vec<u8> {
    let n = [32usize, 20, 16];
    let mut l = vec![0i16; n[0] * n[1] * n[2]];
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                l[i + n[0] * (j + n[1] * k)] = match i {
                    0..14 => 2,
                    14..18 => 24,
                    _ => 3,
                };
            }
        }
    }
    nifti_of(n, &l, [0.0; 3])
}

/// The label map's CSF band becomes the breakable connective tissue: mapped to a material with a
/// fracture threshold (the brain's has none), two spatulas inserted into the band and opening it
/// break elements of the band only, as blunt dissection does.
#[test]
fn the_csf_band_of_a_label_map_is_the_tissue_that_breaks() {
    use fissure::backend::BackendKind;
    use fissure::pipeline::ScenePipeline;
    let dir = tempfile::tempdir().expect("dir");
    write(dir.path(), "fissure.nii", &fissure_labels());
    let blade = |x: f64, v: f64| {
        format!(
            "[[instruments]]\nname = \"s{x}\"\nlength = 10.0\nwidth = 12.0\nthickness = 1.0\nfriction = \"sticking\"\nmotion = {{ velocity = {{ start = {{ position = [{x}, 10.0, 13.0], length_axis = [0.0, 0.0, 1.0], thickness_axis = [1.0, 0.0, 0.0] }}, velocity_per_s = [{v}, 0.0, 0.0] }} }}\n"
        )
    };
    let text = format!(
        "schema = 1\nname = \"label-fissure\"\nunits = \"mm\"\n[mesh]\nkind = \"labels\"\npath = \"fissure.nii\"\nspacing = 2.0\nregions = {{ 2 = \"brain\", 3 = \"brain\", 24 = \"csf\" }}\n\
         [[materials]]\nname = \"brain\"\nyoung_modulus_pa = 1000.0\npoisson_ratio = 0.4\ndensity_kg_per_m3 = 1000.0\n\
         [[materials]]\nname = \"csf\"\nyoung_modulus_pa = 100.0\npoisson_ratio = 0.4\ndensity_kg_per_m3 = 1000.0\nfracture_threshold_pa = 100.0\n\
         [[groups]]\nname = \"base\"\nselect = {{ half-space = {{ point = [0.0, 0.0, 1.0], normal = [0.0, 0.0, 1.0] }} }}\n{}{}",
        blade(15.3, -2.5),
        blade(16.7, 2.5)
    );
    let (spec, _) =
        fissure::scenario::compile_with(&text, "label-fissure.toml", dir.path(), fissure_preprocess::scenario::tools())
            .unwrap_or_else(|e| panic!("{e}"));
    let region = spec.model.mesh.region.clone();
    let csf = region.iter().filter(|&&r| r == 1).count();
    println!("{} tetrahedra, {csf} of them CSF", region.len());
    assert!(csf > 0 && csf < region.len() / 2, "{csf}");
    let (mut p, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("scene");
    assert!(p.has_fracture());
    for _ in 0..60 {
        let r = p.step().expect("step");
        assert_eq!(r.step.non_finite, 0);
    }
    let active = p.active();
    let removed: Vec<usize> = (0..active.len()).filter(|&t| active[t] == 0.0).collect();
    println!(
        "after 60 steps: {} elements removed, regions {:?}",
        removed.len(),
        removed.iter().map(|&t| region[t]).collect::<std::collections::BTreeSet<_>>()
    );
    assert!(!removed.is_empty(), "nothing broke");
    assert!(removed.iter().all(|&t| region[t] == 1), "a brain element broke");
}

/// Mean edge length of the tetrahedra of `m` that `pick` selects by label and centroid.
fn mean_edge_of(m: &fissure_preprocess::labelmesh::LabelMesh, pick: impl Fn(i64, [f64; 3]) -> bool) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (t, &l) in m.mesh.tets.iter().zip(&m.labels) {
        let p = t.map(|v| m.mesh.nodes[v as usize]);
        let c: [f64; 3] = std::array::from_fn(|k| 0.25 * (p[0][k] + p[1][k] + p[2][k] + p[3][k]));
        if pick(l, c) {
            for (a, b) in [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)] {
                sum += (0..3).map(|k| (p[a][k] - p[b][k]).powi(2)).sum::<f64>().sqrt();
                n += 1;
            }
        }
    }
    sum / n.max(1) as f64
}

/// A label map graded toward its CSF band (the fissure): the band's tetrahedra 4 times finer,
/// the brain's far from it as coarse as on the uniform lattice, and the scenario's `refine` key
/// reaching the label mesher.
#[test]
fn a_label_map_graded_toward_its_csf_band_meshes_the_band_finer() {
    use fissure_preprocess::labelmesh::{LabelInterfaces, mesh_labels};
    use fissure_preprocess::progress::NoProgress;
    use fissure_preprocess::stuffing::{Grading, Resolution};
    let dir = tempfile::tempdir().expect("dir");
    let path = write(dir.path(), "fissure.nii", &fissure_labels());
    let v = read_labels(&path).expect("read");
    let band = |p: [f64; 3]| (12.0..=20.0).contains(&p[0]);
    let uniform =
        mesh_labels(&v, &[], Resolution::Spacing(2.0), None, LabelInterfaces::Cut, &NoProgress).expect("uniform");
    let grading = Grading { factor: 4, region: &band };
    let graded = mesh_labels(&v, &[], Resolution::Spacing(2.0), Some(&grading), LabelInterfaces::Cut, &NoProgress)
        .expect("graded");
    println!("uniform:\n{}\ngraded:\n{}\n{}", uniform.report, graded.report, graded.volume_lines());
    let csf = |l: i64, _: [f64; 3]| l == 24;
    let far = |_: i64, c: [f64; 3]| c[0] < 6.0;
    let (band_u, band_g) = (mean_edge_of(&uniform, csf), mean_edge_of(&graded, csf));
    let (far_u, far_g) = (mean_edge_of(&uniform, far), mean_edge_of(&graded, far));
    println!("mean edge: CSF {band_u:.3} uniform, {band_g:.3} graded; far brain {far_u:.3} uniform, {far_g:.3} graded");
    assert!((band_u / band_g / 4.0 - 1.0).abs() < 0.15, "{band_g} in the band against {band_u}");
    assert!((far_g / far_u - 1.0).abs() < 0.05, "{far_g} far from the band against {far_u}");
    assert!(
        graded.labels.iter().filter(|&&l| l == 24).count() > 10 * uniform.labels.iter().filter(|&&l| l == 24).count()
    );
    // The same through a scenario's `refine`.
    let text = "schema = 1\nname = \"graded-labels\"\nunits = \"mm\"\n[mesh]\nkind = \"labels\"\npath = \"fissure.nii\"\nspacing = 2.0\nrefine = { select = { box = { min = [12.0, -5.0, -5.0], max = [20.0, 25.0, 25.0] } }, factor = 4 }\nregions = { 2 = \"brain\", 3 = \"brain\", 24 = \"csf\" }\n[[materials]]\nname = \"brain\"\nyoung_modulus_pa = 1000.0\npoisson_ratio = 0.4\ndensity_kg_per_m3 = 1000.0\n[[materials]]\nname = \"csf\"\nyoung_modulus_pa = 100.0\npoisson_ratio = 0.4\ndensity_kg_per_m3 = 1000.0\n";
    let (spec, report) =
        fissure::scenario::compile_with(text, "graded.toml", dir.path(), fissure_preprocess::scenario::tools())
            .unwrap_or_else(|e| panic!("{e}"));
    assert!(report.is_some_and(|r| r.contains("graded: 4x finer")));
    assert_eq!(spec.model.num_tets(), graded.mesh.tets.len());
    let bad = text.replace("factor = 4", "factor = 5");
    let err = fissure::scenario::compile_with(&bad, "graded.toml", dir.path(), fissure_preprocess::scenario::tools())
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.starts_with("graded.toml: mesh.refine: factor = 5"), "{err}");
}

/// A two-label map made from the hemisphere the project ships (`meshes/S1_lh_white_100k.obj`,
/// BSD-2) on 2 mm voxels: label 2 deeper than 3 mm below the surface, label 3 the shell above
/// it, an interface that follows the gyri at an offset. Meshed at about 10,000 nodes and cut by
/// the interface: conforming, within the mesher's bound, the region boundary's vertices four
/// times nearer the label interface than the centroid labels left them; and `centroid` leaves
/// the mesh uncut, with the volumes the cut's report gives as before cutting.
#[test]
fn a_label_map_made_from_the_shipped_hemisphere_is_cut_by_its_folded_interface() {
    use fissure_preprocess::import::read_surface;
    use fissure_preprocess::labelmesh::{LabelInterfaces, layered_labels, mesh_labels};
    use fissure_preprocess::progress::NoProgress;
    use fissure_preprocess::stuffing::Resolution;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../meshes/S1_lh_white_100k.obj");
    let surface = read_surface(&path).expect("the shipped hemisphere");
    let v = layered_labels(&surface, 2.0, &[(3.0, 2)], 3);
    let m =
        mesh_labels(&v, &[], Resolution::TargetNodes(10_000), None, LabelInterfaces::Cut, &NoProgress).expect("mesh");
    println!("{}\n{}", m.report, m.volume_lines());
    assert_label_mesh(&m, None);
    let f = &m.interfaces;
    assert_eq!(f.pairs.len(), 1);
    let c = f.counts.expect("cut");
    assert!(c.split > 100, "{c:?}");
    let (before, after) = (f.pairs[0].before, f.pairs[0].after);
    assert!(after.vertex_mean < 0.25 * before.vertex_mean, "{before:?} -> {after:?}");
    // At a 4.5 mm lattice the 3 mm shell and the core's thin parts fall between lattice points:
    // the cut drops them (measured 7.7% of the core), where centroid labels keep a staircase
    // whose volumes follow them on average. Both are in the report; `centroid` keeps the
    // staircase.
    for (l, voxels, meshed) in &m.volumes {
        assert!((meshed / voxels - 1.0).abs() < 0.15, "{l}: {meshed} vs {voxels}");
    }
    let staircase = mesh_labels(&v, &[], Resolution::TargetNodes(10_000), None, LabelInterfaces::Centroid, &NoProgress)
        .expect("mesh");
    let lines = staircase.volume_lines();
    println!("{lines}");
    assert!(staircase.interfaces.counts.is_none() && lines.contains("not cut"));
    assert_eq!(staircase.volumes.iter().map(|v| v.2).collect::<Vec<_>>(), m.volumes_before);
    assert!(staircase.mesh.tets.len() < m.mesh.tets.len());
    let (v_cut, _, _) = volume_area(&m.mesh);
    let (v_stair, _, _) = volume_area(&staircase.mesh);
    assert!((v_cut / v_stair - 1.0).abs() < 1e-9, "{v_cut} vs {v_stair}");
}

/// A label thinner than the lattice (a 0.25 mm sheet of label 5 between labels 2 and 3, at a
/// 2 mm lattice): each way of labelling keeps a different share of it (centroid labels none
/// here, the cut's coned pieces some), and the report lists it with both figures, each against
/// its own label, and says that no voxel face lies between 2 and 3.
#[test]
fn a_label_thinner_than_the_lattice_is_listed_with_both_volumes() {
    use fissure_preprocess::import::LabelVolume;
    use fissure_preprocess::labelmesh::{LabelInterfaces, mesh_labels};
    use fissure_preprocess::progress::NoProgress;
    use fissure_preprocess::stuffing::Resolution;
    let (n, h) = ([64usize, 32, 32], 0.25);
    let labels = (0..n[0] * n[1] * n[2])
        .map(|i| match i % n[0] {
            0..31 => 2,
            31 => 5,
            _ => 3,
        })
        .collect();
    let v = LabelVolume {
        dims: n,
        voxel_mm: [h; 3],
        affine: [[h, 0.0, 0.0, 0.0], [0.0, h, 0.0, 0.0], [0.0, 0.0, h, 0.0]],
        frame: "test".into(),
        labels,
        notes: Vec::new(),
    };
    let m = mesh_labels(&v, &[], Resolution::Spacing(2.0), None, LabelInterfaces::Cut, &NoProgress).expect("mesh");
    let lines = m.volume_lines();
    println!("{lines}");
    assert_eq!(m.volumes.iter().map(|v| v.0).collect::<Vec<_>>(), vec![2, 3, 5]);
    assert_eq!(m.volumes_before.len(), m.volumes.len());
    let staircase =
        mesh_labels(&v, &[], Resolution::Spacing(2.0), None, LabelInterfaces::Centroid, &NoProgress).expect("mesh");
    for (k, (l, voxels, meshed)) in m.volumes.iter().enumerate() {
        let before = staircase.volumes.iter().find(|v| v.0 == *l).map_or(0.0, |v| v.2);
        assert_eq!(m.volumes_before[k], before, "label {l}");
        assert!(*meshed < 2.0 * voxels, "label {l}: {meshed} vs {voxels}");
    }
    assert!(lines.contains("\n  5: 16.0 vs "), "{lines}");
    assert!(lines.contains("2|3: ") && lines.contains("no voxel face between them"), "{lines}");
}

/// An intensity image read as a label map has a label for each grey level: its report lists
/// the largest and sums the rest, and asks.
#[test]
fn a_volume_of_thousands_of_labels_reports_a_screenful_and_asks_what_it_is() {
    use fissure_preprocess::import::{LabelVolume, MANY_LABELS};
    use fissure_preprocess::listing::MAX_LISTED;
    let n = [100usize, 50, 1];
    // A label for each voxel (its index + 1), but label 7 on the 100 voxels of the first row,
    // the largest.
    let labels: Vec<i32> = (0..n[0] * n[1]).map(|i| if i < 100 { 7 } else { i as i32 + 1 }).collect();
    let distinct = 1 + (n[0] * n[1] - 100);
    assert!(distinct > MANY_LABELS);
    let v = LabelVolume {
        dims: n,
        voxel_mm: [1.0; 3],
        affine: [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]],
        frame: "test".into(),
        labels,
        notes: Vec::new(),
    };
    let report = v.report();
    println!("{report}");
    let listed: Vec<&str> = report.lines().filter(|l| l.starts_with("  ") && !l.contains("...")).collect();
    assert_eq!(listed.len(), MAX_LISTED, "{report}");
    assert_eq!(listed[0], "  7: 100 voxels, 100.0 mm^3", "the largest first (label order, and 7 is the lowest)");
    let rest = distinct - MAX_LISTED;
    assert!(report.contains(&format!("  ... and {rest} more ({rest} voxels in all): {distinct} in all")), "{report}");
    assert!(
        report.contains(&format!("{distinct} labels: a label map (segmentation) has tens to hundreds")),
        "{report}"
    );
    assert!(report.lines().count() < MAX_LISTED + 10, "{report}");
}
