//! Meshes every surface in ../shared/meshes at 10,000 and 100,000 nodes and prints the figures
//! (time, quality, volume, boundary distance). Usage:
//! `cargo run --release -p fissure-preprocess --example mesh_shared [TARGET ...]`
use fissure_preprocess::stuffing::{Resolution, mesh};

fn main() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/meshes");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        println!("skipping: {} not found", dir.display());
        return;
    };
    let targets: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let targets = if targets.is_empty() { vec![10_000, 100_000] } else { targets };
    let mut files: Vec<_> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "obj" || x == "gz"))
        .collect();
    files.sort();
    println!(
        "| mesh | target | nodes | tets | dihedral (deg) | volume | boundary->surface max / mean | surface->boundary max / mean | time |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for f in files {
        let s = match fissure_preprocess::import::read_surface(&f) {
            Ok(s) => s,
            Err(e) => {
                println!("{e}");
                continue;
            }
        };
        let name = f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        for &target in &targets {
            let t = std::time::Instant::now();
            let (m, r) = match mesh(&s, Resolution::TargetNodes(target)) {
                Ok(x) => x,
                Err(e) => {
                    println!("| {name} | {target} | {e} |");
                    continue;
                }
            };
            let s_ = t.elapsed().as_secs_f64();
            println!(
                "| {name} | {target} | {} | {} | {:.1} .. {:.1} | {:+.2}% | {:.1e} / {:.1e} mm | {:.2} / {:.3} mm | {s_:.2} s |",
                m.nodes.len(),
                m.tets.len(),
                r.min_dihedral_deg,
                r.max_dihedral_deg,
                100.0 * (r.volume / r.surface_volume - 1.0),
                r.boundary_to_surface_max,
                r.boundary_to_surface_mean,
                r.surface_to_boundary_max,
                r.surface_to_boundary_mean,
            );
        }
    }
}
