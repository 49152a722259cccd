//! Meshes every OBJ surface in ../shared/meshes at 10,000 and 100,000 nodes and prints the
//! figures (time, quality, volume). Usage: cargo run --release -p fissure-preprocess --example mesh_shared
use fissure_preprocess::stuffing::{Resolution, mesh};

fn main() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/meshes");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        println!("skipping: {} not found", dir.display());
        return;
    };
    let mut files: Vec<_> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "obj" || x == "gz"))
        .collect();
    files.sort();
    for f in files {
        let s = match fissure_preprocess::import::read_surface(&f) {
            Ok(s) => s,
            Err(e) => {
                println!("{e}");
                continue;
            }
        };
        for target in [10_000, 100_000] {
            let t = std::time::Instant::now();
            let (m, r) = mesh(&s, Resolution::TargetNodes(target)).expect("mesh");
            let ms = t.elapsed().as_secs_f64() * 1e3;
            println!(
                "{}: target {target}: {} nodes {} tets in {ms:.0} ms; dihedral {:.1}..{:.1}; volume {:+.2}% of the surface's",
                f.file_name().unwrap().to_string_lossy(),
                m.nodes.len(),
                m.tets.len(),
                r.min_dihedral_deg,
                r.max_dihedral_deg,
                100.0 * (r.volume / r.surface_volume - 1.0)
            );
        }
    }
}
