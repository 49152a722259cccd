//! Graded meshing of a surface toward a ball or a band: node counts against the uniform mesh,
//! quality, time, and the surface's distance to the mesh boundary in the region.
//!
//! `cargo run --release -p fissure-preprocess --example graded -- SURFACE NODES FACTOR REGION`
//! where REGION is `ball:x,y,z,r`, `band:x,y,z;x,y,z;...:r` or `box:x,y,z;x,y,z` (min; max; the
//! surface's unit).

use std::time::Instant;

use fissure_preprocess::import::read_surface;
use fissure_preprocess::stuffing::{Grading, NoProgress, Resolution, mesh, mesh_graded};

fn parse_point(s: &str) -> [f64; 3] {
    let v: Vec<f64> = s.split(',').map(|x| x.trim().parse().expect("a number")).collect();
    [v[0], v[1], v[2]]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [path, nodes, factor, region] = &args[..] else {
        eprintln!("usage: graded SURFACE NODES FACTOR ball:x,y,z,r|band:x,y,z;x,y,z:r|box:x,y,z;x,y,z");
        std::process::exit(2);
    };
    let surface = read_surface(std::path::Path::new(path)).expect("a surface");
    let nodes: usize = nodes.parse().expect("a node count");
    let factor: u32 = factor.parse().expect("a factor");
    let (kind, spec) = region.split_once(':').expect("kind:spec");
    let test: Box<dyn Fn([f64; 3]) -> bool + Sync> = match kind {
        "ball" => {
            let v: Vec<f64> = spec.split(',').map(|x| x.parse().expect("a number")).collect();
            let (c, r) = ([v[0], v[1], v[2]], v[3]);
            Box::new(move |p: [f64; 3]| (0..3).map(|k| (p[k] - c[k]).powi(2)).sum::<f64>() <= r * r)
        }
        "band" => {
            let (line, r) = spec.rsplit_once(':').expect("points:radius");
            let r: f64 = r.parse().expect("a radius");
            let pts: Vec<[f64; 3]> = line.split(';').map(parse_point).collect();
            Box::new(move |p: [f64; 3]| {
                pts.windows(2).any(|w| {
                    let d = [0, 1, 2].map(|k| w[1][k] - w[0][k]);
                    let q = [0, 1, 2].map(|k| p[k] - w[0][k]);
                    let t = ((0..3).map(|k| q[k] * d[k]).sum::<f64>() / (0..3).map(|k| d[k] * d[k]).sum::<f64>())
                        .clamp(0.0, 1.0);
                    (0..3).map(|k| (q[k] - t * d[k]).powi(2)).sum::<f64>() <= r * r
                })
            })
        }
        "box" => {
            let (a, b) = spec.split_once(';').expect("min;max");
            let (lo, hi) = (parse_point(a), parse_point(b));
            Box::new(move |p: [f64; 3]| (0..3).all(|k| lo[k] <= p[k] && p[k] <= hi[k]))
        }
        _ => panic!("ball, band or box"),
    };
    let t0 = Instant::now();
    let (u, ur) = mesh(&surface, Resolution::TargetNodes(nodes)).expect("uniform");
    let tu = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let (g, gr) =
        mesh_graded(&surface, Resolution::Spacing(ur.spacing), &Grading { factor, region: &test }, &NoProgress)
            .expect("graded");
    let tg = t0.elapsed().as_secs_f64();
    // The uniform mesh at the region's spacing, for comparison, where it is not too large.
    let fine = (factor <= 4).then(|| {
        let t0 = Instant::now();
        let (f, fr) = mesh(&surface, Resolution::Spacing(ur.spacing / factor as f64)).expect("fine");
        (f, fr, t0.elapsed().as_secs_f64())
    });
    println!(
        "uniform h {:.3}: {} nodes, {:.2} s; dihedral {:.1}..{:.1}",
        ur.spacing,
        u.nodes.len(),
        tu,
        ur.min_dihedral_deg,
        ur.max_dihedral_deg
    );
    if let Some((f, fr, tf)) = &fine {
        println!(
            "uniform h/{factor}: {} nodes, {tf:.2} s; dihedral {:.1}..{:.1}",
            f.nodes.len(),
            fr.min_dihedral_deg,
            fr.max_dihedral_deg
        );
    }
    println!(
        "graded: {} nodes ({:.2}x uniform), {:.2} s\n{gr}",
        g.nodes.len(),
        g.nodes.len() as f64 / u.nodes.len() as f64,
        tg
    );
    // The uniform meshes' fidelity in the region, measured the same way.
    let mut meshes = vec![("uniform", &u)];
    if let Some((f, _, _)) = &fine {
        meshes.push(("uniform fine", f));
    }
    for (name, m) in meshes {
        let boundary = fissure_preprocess::Surface {
            vertices: m.nodes.clone(),
            triangles: fissure_preprocess::stuffing::boundary_faces(m),
        };
        let pts: Vec<[f64; 3]> = surface.vertices.iter().copied().filter(|&p| test(p)).collect();
        let d = boundary.distances(&pts);
        let max = d.iter().fold(0.0f64, |a, &b| a.max(b));
        let mean = d.iter().sum::<f64>() / d.len().max(1) as f64;
        println!("{name}: region surface vertices to boundary max {max:.3e}, mean {mean:.3e}");
    }
}
