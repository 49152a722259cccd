//! Volume meshes as another tool writes them: meshio (Python) writes a two-region tetrahedral
//! mesh as compressed VTU, Gmsh 2.2 (meshio keeps per-element physical groups only there) and
//! TetGen; `fissure mesh` checks and reports each (the same nodes, tetrahedra and region volumes
//! for all three), a scenario with `kind = "volume"` runs on each, and `fissure mesh --out`
//! writes a VTU that reads back as the same mesh.

use std::process::{Command, Output};

use fissure::skip::{Requirement, missing};

fn fissure(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fissure")).args(args).output().expect("fissure runs")
}

fn ok(what: &str, o: &Output) -> String {
    assert!(o.status.success(), "{what}: {}\n{}", o.status, String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A 4 x 4 x 7 node grid of 20 x 20 x 30 mm, 5 tetrahedra per cell, one of them listed
/// inverted, one unused node appended; region 1 below z = 15 mm, 2 above. Written by meshio as
/// VTU (zlib), Gmsh 2.2 (ASCII) and TetGen.
const WRITE: &str = r#"
import sys, meshio, numpy as np
n = (4, 4, 7); h = (20/3, 20/3, 30/6)
idx = lambda i, j, k: i + n[0] * (j + n[1] * k)
pts = np.array([(i*h[0], j*h[1], k*h[2]) for k in range(n[2]) for j in range(n[1]) for i in range(n[0])], float)
tets = []
for k in range(n[2]-1):
    for j in range(n[1]-1):
        for i in range(n[0]-1):
            c = [idx(i+a, j+b, k+d) for d in (0, 1) for b in (0, 1) for a in (0, 1)]
            if (i + j + k) % 2 == 0:
                five = [(0,1,2,4),(1,3,2,7),(1,4,7,5),(2,7,4,6),(1,2,4,7)]
            else:
                five = [(0,1,3,5),(0,3,2,6),(0,5,6,4),(3,6,5,7),(0,3,5,6)]
            tets += [[c[q] for q in t] for t in five]
tets = np.array(tets)
# Orient every tetrahedron positively, then invert the first one.
p = pts[tets]
vol = np.einsum('ij,ij->i', np.cross(p[:,1]-p[:,0], p[:,2]-p[:,0]), p[:,3]-p[:,0])
tets[vol < 0] = tets[vol < 0][:, [0, 1, 3, 2]]
tets[0] = tets[0][[1, 0, 2, 3]]
pts = np.vstack([pts, [[100.0, 100.0, 100.0]]])
z = pts[tets].mean(axis=1)[:, 2]
region = np.where(z < 15.0, 1, 2).astype(np.int32)
m = meshio.Mesh(pts, [("tetra", tets)], cell_data={"gmsh:physical": [region], "gmsh:geometrical": [region]})
out = sys.argv[1]
meshio.write(out + "/grid.vtu", m, compression="zlib")
meshio.write(out + "/grid.msh", m, file_format="gmsh22", binary=False)
mt = meshio.Mesh(pts, [("tetra", tets)], cell_data={"tetgen:ref": [region.astype(float)]})
meshio.write(out + "/grid.node", mt, file_format="tetgen")
print(len(tets), int((region == 1).sum()))
"#;

fn scenario(mesh: &str) -> String {
    format!(
        r#"schema = 1
name = "volume from {mesh}"
units = "mm"
[mesh]
kind = "volume"
path = "{mesh}"
regions = {{ 1 = "white", 2 = "grey" }}
[[materials]]
name = "white"
young_modulus_pa = 3000.0
poisson_ratio = 0.45
density_kg_per_m3 = 1000.0
[[materials]]
name = "grey"
young_modulus_pa = 1500.0
poisson_ratio = 0.45
density_kg_per_m3 = 1000.0
[[groups]]
name = "base"
select = {{ plane = {{ axis = 2, value = 0.0 }} }}
[[groups]]
name = "press"
select = {{ plane = {{ axis = 2, value = 30.0 }} }}
velocity_per_s = [0.0, 0.0, -5.0]
"#
    )
}

/// The report's region lines (`  1: 135 tetrahedra, volume ...`), the node and tetrahedron
/// counts, and the repairs.
fn figures(report: &str) -> Vec<String> {
    report
        .lines()
        .filter(|l| {
            l.starts_with("volume mesh:")
                || l.starts_with("repaired:")
                || l.trim_start().starts_with(|c: char| c.is_ascii_digit()) && l.contains("tetrahedra, volume")
        })
        .map(str::to_owned)
        .collect()
}

#[test]
fn meshio_written_volume_meshes_check_compile_and_run() {
    let has = Command::new("python3").args(["-c", "import meshio"]).output().is_ok_and(|o| o.status.success());
    if !has {
        return missing(
            Requirement::Toolchain,
            "meshio_written_volume_meshes_check_compile_and_run",
            "no python3 with meshio",
        );
    }
    let dir = tempfile::tempdir().expect("dir");
    let d = |n: &str| dir.path().join(n).to_str().expect("utf-8").to_string();
    let o = Command::new("python3").args(["-c", WRITE, &d("")]).output().expect("python runs");
    let counts = ok("meshio writes", &o);
    let counts: Vec<usize> = counts.split_whitespace().map(|w| w.parse().expect("count")).collect();
    assert_eq!(counts, [270, 135]);
    let mut seen = Vec::new();
    for file in ["grid.vtu", "grid.msh", "grid.node"] {
        let report = ok(file, &fissure(&["mesh", &d(file)]));
        let f = figures(&report);
        assert!(f.iter().any(|l| l == "volume mesh: 112 nodes, 270 tetrahedra"), "{file}: {report}");
        assert!(
            f.iter().any(|l| l
                == "repaired: 1 unused nodes dropped, 1 inverted tetrahedra flipped, 0 repeated tetrahedra dropped"),
            "{file}: {report}"
        );
        assert!(f.iter().any(|l| l.starts_with("  1: 135 tetrahedra, volume 6.0000")), "{file}: {report}");
        assert!(f.iter().any(|l| l.starts_with("  2: 135 tetrahedra, volume 6.0000")), "{file}: {report}");
        assert!(report.contains("warning:") && report.contains("were inverted"), "{file}: {report}");
        seen.push(f);
        // A scenario on it compiles (regions mapped) and runs 20 steps.
        std::fs::write(d("case.toml"), scenario(file)).expect("write scenario");
        let run =
            ok(&format!("run on {file}"), &fissure(&["run", &d("case.toml"), "--steps", "20", "--out", &d("out")]));
        assert!(!run.contains("NaN"), "{file}: {run}");
    }
    assert!(seen.windows(2).all(|w| w[0] == w[1]), "the three files disagree: {seen:#?}");
    // --out: the checked mesh with its regions, read back as the same figures (no repair left).
    ok("mesh --out", &fissure(&["mesh", &d("grid.vtu"), "--out", &d("checked.vtu"), "--vtu-units", "mm"]));
    let again = ok("re-read", &fissure(&["mesh", &d("checked.vtu")]));
    assert!(
        again
            .contains("repaired: 0 unused nodes dropped, 0 inverted tetrahedra flipped, 0 repeated tetrahedra dropped"),
        "{again}"
    );
    assert!(again.contains("the file records its unit: 0.001 m"), "{again}");
    assert_eq!(figures(&again)[2..], seen[0][2..], "{again}");
    // The file's recorded unit is checked against the scenario's.
    ok("mesh --out (m)", &fissure(&["mesh", &d("grid.vtu"), "--out", &d("metres.vtu")]));
    std::fs::write(d("case.toml"), scenario("metres.vtu")).expect("write scenario");
    let o = fissure(&["run", &d("case.toml"), "--steps", "1"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("metres.vtu records its lengths in units of 1 m"), "{err}");
}

/// A Gmsh region id past Int32 (the VTU's region array): `--out` refuses it before anything is
/// printed or written, naming the tetrahedron; without `--out` the mesh is checked and reported.
#[test]
fn a_region_id_past_int32_is_refused_by_out_before_the_report() {
    let dir = tempfile::tempdir().expect("dir");
    let d = |n: &str| dir.path().join(n).to_str().expect("utf-8").to_string();
    // The unit cube in five tetrahedra; the third's physical group 3000000000.
    let nodes = ["0 0 0", "1 0 0", "1 1 0", "0 1 0", "0 0 1", "1 0 1", "1 1 1", "0 1 1"];
    let tets = [[1, 2, 4, 5], [2, 3, 4, 7], [2, 5, 6, 7], [4, 5, 7, 8], [2, 4, 5, 7]];
    let mut msh = format!("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n{}\n", nodes.len());
    for (i, p) in nodes.iter().enumerate() {
        msh += &format!("{} {p}\n", i + 1);
    }
    msh += &format!("$EndNodes\n$Elements\n{}\n", tets.len());
    for (k, t) in tets.iter().enumerate() {
        let id: i64 = if k == 2 { 3_000_000_000 } else { 1 };
        msh += &format!("{} 4 2 {id} 1 {} {} {} {}\n", k + 1, t[0], t[1], t[2], t[3]);
    }
    msh += "$EndElements\n";
    std::fs::write(d("wide.msh"), msh).expect("write");
    let o = fissure(&["mesh", &d("wide.msh"), "--out", &d("wide.vtu")]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains(
            "wide.msh: tetrahedron 2 (in the checked mesh's order) has region id 3000000000, and 1 tetrahedra in all"
        ),
        "{err}"
    );
    assert!(o.stdout.is_empty(), "nothing printed before: {}", String::from_utf8_lossy(&o.stdout));
    assert!(!dir.path().join("wide.vtu").exists(), "nothing written");
    let report = ok("mesh without --out", &fissure(&["mesh", &d("wide.msh")]));
    assert!(report.contains("  3000000000: 1 tetrahedra"), "{report}");
}

/// `fissure mesh` on a label volume: meshed with a region per label, written with `--out`, and
/// read back as a volume mesh with those regions.
#[test]
fn a_label_volume_meshes_on_the_command_line() {
    let dir = tempfile::tempdir().expect("dir");
    let d = |n: &str| dir.path().join(n).to_str().expect("utf-8").to_string();
    // 12^3 voxels of 2 mm: label 5 in the lower half of a ball of radius 10 mm, 7 in the upper.
    let n = 12usize;
    let mut h = vec![0u8; 352];
    h[0..4].copy_from_slice(&348i32.to_le_bytes());
    for (k, v) in [3i16, 12, 12, 12, 1, 1, 1, 1].into_iter().enumerate() {
        h[40 + 2 * k..42 + 2 * k].copy_from_slice(&v.to_le_bytes());
    }
    h[70..72].copy_from_slice(&2i16.to_le_bytes());
    for (k, p) in [1f32, 2.0, 2.0, 2.0].into_iter().enumerate() {
        h[76 + 4 * k..80 + 4 * k].copy_from_slice(&p.to_le_bytes());
    }
    h[108..112].copy_from_slice(&352f32.to_le_bytes());
    h[123] = 2;
    h[344..348].copy_from_slice(b"n+1\0");
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = [i, j, k].map(|x| 2.0 * (x as f64 - 5.5));
                let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                h.push(if r >= 10.0 {
                    0
                } else if p[2] < 0.0 {
                    5
                } else {
                    7
                });
            }
        }
    }
    std::fs::write(d("ball.nii"), h).expect("write");
    let report = ok(
        "mesh labels",
        &fissure(&["mesh", &d("ball.nii"), "--nodes", "800", "--out", &d("ball.vtu"), "--vtu-units", "mm"]),
    );
    assert!(report.contains("label volume: 12 x 12 x 12 voxels of 2.0000 x 2.0000 x 2.0000 mm"), "{report}");
    assert!(report.contains("frame: voxel sizes only"), "{report}");
    assert!(
        report.contains("labels (voxel volume vs meshed volume")
            && report.contains("\n  5: ")
            && report.contains("\n  7: "),
        "{report}"
    );
    assert!(report.contains("label interfaces (the lattice cut by them"), "{report}");
    let back = ok("re-read", &fissure(&["mesh", &d("ball.vtu")]));
    assert!(back.contains("regions (from cell data `region`):\n  5: ") && back.contains("\n  7: "), "{back}");
    // A VTU read back is read in the unit it records (millimetres here), whatever unit it is
    // written in: the same positions in metres (the default unit of `--out` was applied to
    // them once before, so a mesh passed on shrank a thousandfold).
    ok("mesh the VTU", &fissure(&["mesh", &d("ball.vtu"), "--out", &d("again.vtu")]));
    let metres = |f: &str| {
        let v = fissure_preprocess::import::read_volume(std::path::Path::new(&d(f))).expect("reads");
        let unit = v.metres_per_unit.expect("a recorded unit");
        (unit, v.nodes.iter().map(|p| p.map(|c| c * unit)).collect::<Vec<_>>())
    };
    let ((u0, x0), (u1, x1)) = (metres("ball.vtu"), metres("again.vtu"));
    assert_eq!((u0, u1), (1e-3, 1.0));
    assert_eq!(x0.len(), x1.len());
    let worst = x0.iter().zip(&x1).flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs())).fold(0.0, f64::max);
    assert!(worst < 1e-12, "{worst:e} m apart");
    // A unit given against the recorded one, or for a label volume, is refused.
    for (file, what) in [
        ("ball.vtu", "records its length unit as 0.001 m, but --units says 1 m"),
        ("ball.nii", "--units does not apply"),
    ] {
        let o = fissure(&["mesh", &d(file), "--units", "m", "--out", &d("refused.vtu")]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(file) && err.contains(what), "{file}: {err}");
        assert!(!dir.path().join("refused.vtu").exists());
    }
    // The staircase of centroid labels on request.
    let staircase =
        ok("mesh labels, centroid", &fissure(&["mesh", &d("ball.nii"), "--nodes", "800", "--interfaces", "centroid"]));
    assert!(staircase.contains("label interfaces not cut"), "{staircase}");
}
