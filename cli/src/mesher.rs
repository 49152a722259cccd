//! The command line's progress bars for meshing ([`Bars`], which `fissure compile` hands to the
//! preprocess glue too) and `fissure mesh`.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use fissure::scenario::{MeshResolution, SurfaceRequest};
use fissure_preprocess::progress::Progress;
use fissure_preprocess::scenario::mesh_request;

/// One progress bar per meshing stage on stderr, each left showing its time when the next
/// starts (and the last when dropped); hidden when stderr is not a terminal.
pub(crate) struct Bars {
    visible: bool,
    current: Mutex<Option<(String, ProgressBar)>>,
}

impl Bars {
    pub(crate) fn new() -> Self {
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

    /// Finishes the current bar or spinner, leaving it on screen with its time.
    fn finish(&self) {
        if let Ok(mut current) = self.current.lock()
            && let Some((_, bar)) = current.take()
        {
            bar.finish();
        }
    }
}

impl Drop for Bars {
    fn drop(&mut self) {
        self.finish();
    }
}

impl Progress for Bars {
    /// A spinner for a step that does not report progress; the next stage finishes it.
    fn begin(&self, stage: &str) {
        self.finish();
        let bar = self.bar(None, "{spinner} {msg:40} {elapsed}");
        bar.set_message(stage.to_string());
        bar.enable_steady_tick(Duration::from_millis(100));
        if let Ok(mut current) = self.current.lock() {
            *current = Some((stage.to_string(), bar));
        }
    }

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

/// `--interfaces` (a scenario's `[mesh] interfaces`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LabelInterfacesArg {
    /// The lattice cut by the label interfaces: regions conform to the label map.
    Cut,
    /// Each tetrahedron labelled at its centroid (a staircase; keeps labels thinner than the
    /// lattice).
    Centroid,
}

/// `fissure mesh FILE`: check and mesh a surface, or check and repair a volume mesh; write the
/// tetrahedra as VTU.
#[derive(Args, Clone, Debug)]
pub struct MeshArgs {
    /// A surface (OBJ, STL, PLY, GIfTI, FreeSurfer) to mesh, a volume mesh (TetGen .node/.ele,
    /// Gmsh .msh, VTU) to check, or a label volume (NIfTI .nii, MGH .mgh/.mgz) to mesh with a
    /// region per label; optionally .gz.
    pub surface: PathBuf,
    /// Target node count (surfaces only; of the coarse lattice with `--refine`).
    #[arg(long, default_value_t = 10_000)]
    pub nodes: usize,
    /// Mesh a region finer (surfaces and label volumes), as a scenario's `[mesh] refine`, a TOML inline
    /// table: `--refine '{ select = { sphere = { centre = [-50.0, 10.0, 10.0], radius = 20.0 } },
    /// factor = 4 }'`.
    #[arg(long)]
    pub refine: Option<String>,
    /// How a label volume's regions follow the interfaces between labels.
    #[arg(long, value_enum, default_value_t = LabelInterfacesArg::Cut)]
    pub interfaces: LabelInterfacesArg,
    /// Write the tetrahedra here (.vtu).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The input file's length unit (default mm, as brain surfaces from FreeSurfer and most
    /// scanners; a volume mesh that records its unit, as `fissure`'s VTU files do, is read in
    /// it; label volumes are in mm by their format).
    #[arg(long, value_enum)]
    pub units: Option<crate::args::VtuUnits>,
    /// Length unit of the VTU file (as `fissure run --vtu-units`; the unit is recorded in it).
    #[arg(long, value_enum, default_value_t = crate::args::VtuUnits::M)]
    pub vtu_units: crate::args::VtuUnits,
}

/// The `--refine` table, checked.
fn parse_refine(text: &str) -> Result<fissure::scenario::Refine> {
    #[derive(serde::Deserialize)]
    struct Wrapper {
        refine: fissure::scenario::Refine,
    }
    let w: Wrapper = toml::from_str(&format!("refine = {text}")).with_context(|| {
        format!("--refine {text}: expected a TOML inline table {{ select = {{ ... }}, factor = 4 }}")
    })?;
    w.refine.check().map_err(|what| anyhow::anyhow!("--refine: {what}"))?;
    Ok(w.refine)
}

pub fn run(args: MeshArgs) -> Result<()> {
    let t = std::time::Instant::now();
    let volume = fissure_preprocess::import::is_volume_path(&args.surface);
    let labels = fissure_preprocess::import::is_label_path(&args.surface);
    if args.refine.is_some() && volume {
        anyhow::bail!(
            "--refine meshes a surface or a label volume finer in a region; {} is a volume mesh, which it does not apply to",
            args.surface.display()
        );
    }
    if volume {
        return run_volume(args, t);
    }
    if labels {
        return run_labels(args, t);
    }
    let refine = args.refine.as_deref().map(parse_refine).transpose()?;
    let req = SurfaceRequest { path: args.surface, resolution: MeshResolution::TargetNodes(args.nodes), refine };
    let m = mesh_request(&req, &Bars::new())?;
    println!("{}", m.text);
    println!("total {:.0} ms", t.elapsed().as_secs_f64() * 1e3);
    if let Some(out) = args.out {
        // Metres, as the runtime's positions, then the file's unit.
        let units = args.units.unwrap_or(crate::args::VtuUnits::Mm);
        let per_unit = 1.0 / fissure::output::VtuUnit::from(units).per_metre();
        let x: Vec<f64> = m.mesh.nodes.iter().flatten().map(|v| v * per_unit).collect();
        fissure::output::write_vtu(&out, &x, &m.mesh.tets, None, &[], &[], args.vtu_units.into())
            .with_context(|| format!("writing {}", out.display()))?;
        println!("wrote {}", out.display());
    }
    Ok(())
}

/// `fissure mesh` on a volume mesh: read, check, repair, report; the repaired mesh (with the
/// file's region ids as the `region` cell array) to `--out`.
fn run_volume(args: MeshArgs, t: std::time::Instant) -> Result<()> {
    let r = fissure_preprocess::scenario::read_volume(&args.surface)?;
    let given = args.units.map(|u| 1.0 / fissure::output::VtuUnit::from(u).per_metre());
    // The unit the file records, else `--units`, else mm.
    let per_unit = match (r.volume.metres_per_unit, given) {
        (Some(file), Some(given)) if (file / given - 1.0).abs() > 1e-9 => anyhow::bail!(
            "{}: the file records its length unit as {file} m, but --units says {given} m: leave --units out to read it in the file's unit",
            args.surface.display()
        ),
        (Some(file), _) => file,
        (None, given) => given.unwrap_or(1e-3),
    };
    // The VTU's region array is Int32: an id outside it is refused before anything is printed
    // or written, naming the tetrahedron.
    let ids: Option<Vec<i32>> = match (&args.out, &r.volume.regions) {
        (Some(out), Some(ids)) => {
            let wide: Vec<usize> = (0..ids.len()).filter(|&t| i32::try_from(ids[t]).is_err()).collect();
            if let Some(&t) = wide.first() {
                anyhow::bail!(
                    "{}: tetrahedron {t} (in the checked mesh's order) has region id {}, and {} tetrahedra in all have one outside -2147483648 to 2147483647; --out {} writes region ids as Int32: renumber the regions in the tool that made the file (or check the mesh without --out)",
                    args.surface.display(),
                    ids[t],
                    wide.len(),
                    out.display()
                );
            }
            Some(ids.iter().map(|&i| i as i32).collect())
        }
        _ => None,
    };
    println!("{}", r.text);
    if r.volume.metres_per_unit.is_none() {
        let unit = if per_unit == 1.0 { "metres" } else { "millimetres" };
        println!(
            "read in {unit} ({})",
            if given.is_some() { "--units" } else { "the default; --units to say otherwise" }
        );
    }
    println!("total {:.0} ms", t.elapsed().as_secs_f64() * 1e3);
    if let Some(out) = args.out {
        let m = &r.volume.mesh;
        let x: Vec<f64> = m.nodes.iter().flatten().map(|v| v * per_unit).collect();
        let cells: Vec<(&str, fissure::output::CellValues)> =
            ids.iter().map(|ids| ("region", fissure::output::CellValues::I32(ids))).collect();
        fissure::output::write_vtu(&out, &x, &m.tets, None, &cells, &[], args.vtu_units.into())
            .with_context(|| format!("writing {}", out.display()))?;
        println!("wrote {}", out.display());
    }
    Ok(())
}

/// `fissure mesh` on a label volume: every label but 0 meshed, each tetrahedron with its label
/// (the `region` cell array of `--out`).
fn run_labels(args: MeshArgs, t: std::time::Instant) -> Result<()> {
    if args.units.is_some_and(|u| u != crate::args::VtuUnits::Mm) {
        anyhow::bail!(
            "{}: a label volume's positions are in millimetres by its format (its header's own unit is converted); --units does not apply to it",
            args.surface.display()
        );
    }
    let req = fissure::scenario::LabelRequest {
        path: args.surface.clone(),
        resolution: MeshResolution::TargetNodes(args.nodes),
        include: Vec::new(),
        refine: args.refine.as_deref().map(parse_refine).transpose()?,
        interfaces: match args.interfaces {
            LabelInterfacesArg::Cut => fissure::scenario::LabelInterfaces::Cut,
            LabelInterfacesArg::Centroid => fissure::scenario::LabelInterfaces::Centroid,
        },
    };
    let (m, text) = fissure_preprocess::scenario::label_request(&req, &Bars::new())?;
    println!("{text}");
    println!("total {:.0} ms", t.elapsed().as_secs_f64() * 1e3);
    if let Some(out) = args.out {
        // Label volumes are in millimetres.
        let x: Vec<f64> = m.mesh.nodes.iter().flatten().map(|v| v * 1e-3).collect();
        let ids: Vec<i32> = m.labels.iter().map(|&l| i32::try_from(l)).collect::<Result<_, _>>()?;
        let cells = [("region", fissure::output::CellValues::I32(&ids))];
        fissure::output::write_vtu(&out, &x, &m.mesh.tets, None, &cells, &[], args.vtu_units.into())
            .with_context(|| format!("writing {}", out.display()))?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
