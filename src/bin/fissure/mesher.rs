//! The surface mesher the command line hands to scenario compilation, and `fissure mesh`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use fissure::scenario::{MeshedSurface, SurfaceRequest};
use fissure_preprocess::stuffing::{self, Resolution};

/// Imports, checks and meshes the surface a scenario names.
pub fn mesh_surface(req: &SurfaceRequest) -> Result<MeshedSurface, String> {
    let surface = fissure_preprocess::import::read_surface(&req.path).map_err(|e| e.to_string())?;
    let check = fissure_preprocess::check::check(&surface);
    let resolution = match (req.target_nodes, req.spacing) {
        (Some(n), _) => Resolution::TargetNodes(n),
        (None, Some(h)) => Resolution::Spacing(h),
        (None, None) => Resolution::TargetNodes(10_000),
    };
    let (m, report) = stuffing::mesh(&surface, resolution).map_err(|e| format!("{}: {e}", req.path.display()))?;
    Ok(MeshedSurface { nodes: m.nodes, tets: m.tets, report: format!("{}\n{check}\n{report}", req.path.display()) })
}

/// `fissure mesh SURFACE`: check and mesh a surface, write the tetrahedra as VTU.
#[derive(Args, Clone, Debug)]
pub struct MeshArgs {
    /// Surface file (OBJ, STL, PLY, GIfTI, optionally .gz).
    pub surface: PathBuf,
    /// Target node count.
    #[arg(long, default_value_t = 10_000)]
    pub nodes: usize,
    /// Write the tetrahedra here (.vtu).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(args: MeshArgs) -> Result<()> {
    let t = std::time::Instant::now();
    let req = SurfaceRequest { path: args.surface.clone(), target_nodes: Some(args.nodes), spacing: None };
    let m = mesh_surface(&req).map_err(anyhow::Error::msg)?;
    println!("{}", m.report);
    println!("total {:.0} ms", t.elapsed().as_secs_f64() * 1e3);
    if let Some(out) = args.out {
        let x: Vec<f64> = m.nodes.iter().flatten().copied().collect();
        fissure::output::write_vtu(&out, &x, &m.tets, None, &[], &[])
            .with_context(|| format!("writing {}", out.display()))?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
