//! The surface mesher the command line hands to scenario compilation, and `fissure mesh`.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use fissure::scenario::{MeshedSurface, SurfaceRequest};
use fissure_preprocess::stuffing::{self, Progress, Resolution};

/// One progress bar per meshing stage on stderr, each left showing its time when the next
/// starts; hidden when stderr is not a terminal.
struct Bars {
    visible: bool,
    current: Mutex<Option<(String, ProgressBar)>>,
}

impl Bars {
    fn new() -> Self {
        Self { visible: std::io::stderr().is_terminal(), current: Mutex::new(None) }
    }

    fn bar(&self, len: Option<u64>, template: &str) -> ProgressBar {
        if !self.visible {
            return ProgressBar::hidden();
        }
        let bar = match len {
            Some(n) => ProgressBar::new(n),
            None => ProgressBar::new_spinner(),
        };
        if let Ok(style) = ProgressStyle::with_template(template) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar
    }

    /// A spinner for a step that does not report progress; finish it when done.
    fn spinner(&self, message: &str) -> ProgressBar {
        self.finish();
        let bar = self.bar(None, "{spinner} {msg:40} {elapsed}");
        bar.set_message(message.to_string());
        bar.enable_steady_tick(Duration::from_millis(100));
        bar
    }

    fn finish(&self) {
        if let Ok(mut current) = self.current.lock()
            && let Some((_, bar)) = current.take()
        {
            bar.finish();
        }
    }
}

impl Progress for Bars {
    fn update(&self, stage: &str, fraction: f64) {
        let Ok(mut current) = self.current.lock() else { return };
        if current.as_ref().is_none_or(|(s, _)| s != stage) {
            if let Some((_, bar)) = current.take() {
                bar.finish();
            }
            let bar = self.bar(Some(1000), "  {msg:40} [{bar:30}] {percent:>3}% {elapsed}");
            bar.set_message(stage.to_string());
            *current = Some((stage.to_string(), bar));
        }
        if let Some((_, bar)) = current.as_ref() {
            bar.set_position((fraction.clamp(0.0, 1.0) * 1000.0) as u64);
        }
    }
}

/// Imports, checks and meshes the surface a scenario names.
pub fn mesh_surface(req: &SurfaceRequest) -> Result<MeshedSurface, String> {
    let bars = Bars::new();
    let spinner = bars.spinner(&format!("reading {}", req.path.display()));
    let surface = fissure_preprocess::import::read_surface(&req.path).map_err(|e| e.to_string())?;
    spinner.finish();
    let spinner = bars.spinner("checking the surface");
    let check = fissure_preprocess::check::check(&surface);
    spinner.finish();
    let resolution = match (req.target_nodes, req.spacing) {
        (Some(n), _) => Resolution::TargetNodes(n),
        (None, Some(h)) => Resolution::Spacing(h),
        (None, None) => Resolution::TargetNodes(10_000),
    };
    let meshed = stuffing::mesh_with(&surface, resolution, &bars);
    bars.finish();
    let (m, report) = meshed.map_err(|e| format!("{}: {e}", req.path.display()))?;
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
