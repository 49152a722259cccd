//! A two-label map made from a real surface, meshed with its interface cut into the lattice:
//! the voxels inside the surface, label 2 deeper than DEPTH below it (a "white matter" core
//! whose interface follows the folding at an offset), label 3 the rest (a "cortex" shell).
//! Prints the mesh report with the per-label volumes and the interface figures, and the time.
//!
//! `cargo run --release -p fissure-preprocess --example label_cut -- SURFACE VOXEL_MM DEPTH_MM NODES`

use std::time::Instant;

use fissure_preprocess::import::read_surface;
use fissure_preprocess::labelmesh::{LabelInterfaces, layered_labels, mesh_labels};
use fissure_preprocess::stuffing::{NoProgress, Resolution};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [path, voxel, depth, nodes] = &args[..] else {
        eprintln!("usage: label_cut SURFACE VOXEL_MM DEPTH_MM NODES");
        std::process::exit(2);
    };
    let surface = read_surface(std::path::Path::new(path)).expect("a surface");
    let (h, depth, nodes): (f64, f64, usize) =
        (voxel.parse().expect("a size"), depth.parse().expect("a depth"), nodes.parse().expect("a count"));
    let t0 = Instant::now();
    let v = layered_labels(&surface, h, &[(depth, 2)], 3);
    let dims = v.dims;
    println!("label volume {dims:?} at {h} mm in {:.2} s", t0.elapsed().as_secs_f64());
    let t1 = Instant::now();
    let m =
        mesh_labels(&v, &[], Resolution::TargetNodes(nodes), None, LabelInterfaces::Cut, &NoProgress).expect("mesh");
    println!("meshed in {:.2} s\n{}\n{}", t1.elapsed().as_secs_f64(), m.report, m.volume_lines());
}
