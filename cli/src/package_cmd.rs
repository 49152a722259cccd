//! `fissure compile`, `fissure inspect`, `fissure validate`: scenario sources to packages.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;

use fissure::{package, scenario, scenes};

/// `fissure compile SOURCE -o OUT`.
#[derive(Args, Clone, Debug)]
pub struct CompileArgs {
    /// Scenario source (.toml) or a built-in scene name.
    pub source: String,
    /// Package to write (.fsp).
    #[arg(short, long)]
    pub out: PathBuf,
}

/// Loads a scene from a package (.fsp), a scenario source (.toml) or a built-in name.
pub fn load_scene(source: &str, scale: f64) -> Result<fissure::scene::SceneSpec> {
    let path = Path::new(source);
    match path.extension().and_then(|e| e.to_str()) {
        Some("fsp") => Ok(package::read(path)?),
        Some("toml") => {
            // The preprocess glue, with progress bars while meshing.
            let mesher = |req: &scenario::SurfaceRequest| -> Result<scenario::MeshedSurface, scenario::ToolError> {
                Ok(fissure_preprocess::scenario::mesh_request(req, &crate::mesher::Bars::new())?.into())
            };
            let labels = |req: &scenario::LabelRequest| {
                fissure_preprocess::scenario::label_mesher_with(req, &crate::mesher::Bars::new())
            };
            let tools = scenario::Tools {
                mesher: Some(&mesher),
                volume: Some(&fissure_preprocess::scenario::volume_loader),
                labels: Some(&labels),
                inside: Some(&fissure_preprocess::scenario::inside_loader),
            };
            let (spec, report) = scenario::load_with_tools(path, tools)?;
            if let Some(r) = report {
                println!("{r}");
            }
            Ok(spec)
        }
        _ => match scenes::built_in(source, scale) {
            Some(s) => Ok(s.with_context(|| format!("building scene '{source}'"))?),
            None => anyhow::bail!(
                "'{source}' is neither a package (.fsp), a scenario source (.toml) nor a built-in scene ({})",
                scenes::BUILT_IN.join(", ")
            ),
        },
    }
}

/// Prints the scene's warnings ([`fissure::scene::SceneSpec::warnings`]) on standard error.
pub fn print_warnings(spec: &fissure::scene::SceneSpec) {
    for w in spec.warnings() {
        eprintln!("warning: {}: {w}", spec.name);
    }
}

pub fn compile(args: CompileArgs) -> Result<()> {
    let t = std::time::Instant::now();
    let spec = load_scene(&args.source, 1.0)?;
    let compiled_ms = t.elapsed().as_secs_f64() * 1e3;
    print_warnings(&spec);
    package::write(&spec, &args.out)?;
    let bytes = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    let (lo, hi) = spec.model.mesh.bounds();
    println!(
        "{}: bounding box [{:.2}, {:.2}, {:.2}] to [{:.2}, {:.2}, {:.2}] mm (SI in the package)",
        spec.name,
        lo[0] * 1e3,
        lo[1] * 1e3,
        lo[2] * 1e3,
        hi[0] * 1e3,
        hi[1] * 1e3,
        hi[2] * 1e3
    );
    println!(
        "{}: {} nodes, {} tets, {} groups, {} instruments, fracture {} -> {} ({:.2} MB, compiled in {compiled_ms:.0} ms)",
        spec.name,
        spec.model.num_nodes(),
        spec.model.num_tets(),
        spec.groups.len(),
        spec.instruments.len(),
        if spec.has_fracture() { "on" } else { "absent" },
        args.out.display(),
        bytes as f64 / 1e6
    );
    Ok(())
}

pub fn inspect(path: &Path) -> Result<()> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let m = package::manifest(&bytes, &path.display().to_string())?;
    println!(
        "{}: schema {}, scene '{}', written by {}, units {}",
        path.display(),
        m.schema,
        m.name,
        m.created_by,
        m.units
    );
    println!(
        "  {} nodes, {} tets; stages: dynamics {}, contact {}, fracture {}",
        m.num_nodes, m.num_tets, m.stages.dynamics, m.stages.contact, m.stages.fracture
    );
    for (i, mat) in m.materials.iter().enumerate() {
        println!(
            "  material {i}: E {} Pa, nu {}, rho {} kg/m^3, threshold {}",
            mat.young_modulus_pa,
            mat.poisson_ratio,
            mat.density_kg_per_m3,
            mat.fracture_threshold_pa.map_or("none".into(), |t| format!("{t} Pa"))
        );
    }
    // The whole package for what the manifest does not say (the bounding box); a package that
    // does not load still has its manifest listed, with the reason.
    match package::from_bytes(&bytes, &path.display().to_string()) {
        Ok(spec) => {
            let (lo, hi) = spec.model.mesh.bounds();
            let mm = |v: [f64; 3]| format!("[{:.2}, {:.2}, {:.2}]", v[0] * 1e3, v[1] * 1e3, v[2] * 1e3);
            println!(
                "  bounding box {} to {} mm ({:.2} x {:.2} x {:.2} mm, diagonal {:.4} m)",
                mm(lo),
                mm(hi),
                (hi[0] - lo[0]) * 1e3,
                (hi[1] - lo[1]) * 1e3,
                (hi[2] - lo[2]) * 1e3,
                spec.model.size_m
            );
            for w in spec.warnings() {
                println!("  warning: {w}");
            }
        }
        Err(e) => println!("  does not load: {e}"),
    }
    let count = |name: &str| {
        m.arrays
            .iter()
            .find(|a| a.name == name)
            .map_or(0, |a| a.shape.iter().try_fold(1u64, |c, &d| c.checked_mul(d)).unwrap_or(u64::MAX))
    };
    for g in &m.groups {
        println!(
            "  group '{}': {} nodes (array '{}'), axes {:?}, motion {}",
            g.group.name,
            count(&g.nodes_array),
            g.nodes_array,
            g.group.axes,
            serde_json::to_string(&g.group.motion).unwrap_or_default()
        );
    }
    if m.stages.contact {
        println!("  surface nodes (contact candidates): {}", count("surface_nodes"));
    }
    for i in &m.instruments {
        let p = i.motion.pose(0.0);
        let kind = match &i.motion {
            fissure::contact::InstrumentMotion::Keyframes(k) => {
                format!("{} keyframes over {} s", k.len(), k.last().map_or(0.0, |k| k.time_s))
            }
            fissure::contact::InstrumentMotion::Velocity { velocity_m_per_s: v, .. } => {
                format!("velocity [{:.3}, {:.3}, {:.3}] mm/s", v[0] * 1e3, v[1] * 1e3, v[2] * 1e3)
            }
            fissure::contact::InstrumentMotion::Pivot { rate_rad_per_s, .. } => {
                format!("pivot at {rate_rad_per_s} rad/s")
            }
            fissure::contact::InstrumentMotion::Live(_) => "live (moved by the device)".into(),
        };
        println!(
            "  instrument '{}': {:.2} x {:.2} x {:.2} mm, {:?} friction, at t = 0 centre [{:.2}, {:.2}, {:.2}] mm, orientation (w, x, y, z) [{:.4}, {:.4}, {:.4}, {:.4}], {kind}",
            i.name,
            i.length_m * 1e3,
            i.width_m * 1e3,
            i.thickness_m * 1e3,
            i.friction,
            p.position_m[0] * 1e3,
            p.position_m[1] * 1e3,
            p.position_m[2] * 1e3,
            p.orientation[0],
            p.orientation[1],
            p.orientation[2],
            p.orientation[3]
        );
    }
    println!(
        "  solver: dt {} s, CG tol {:e}, cap {}, {:?}",
        m.solver.dt_s, m.solver.rel_tol, m.solver.max_iter, m.solver.preconditioner
    );
    match &m.report {
        None => {
            println!("  report: none recorded (`fissure report {} --record` measures and records one)", path.display())
        }
        Some(r) => {
            let stale = if r.matches(&m.solver) { "" } else { " (STALE: measured at other solver settings)" };
            println!("  report{stale}:");
            for line in r.lines() {
                println!("    {line}");
            }
        }
    }
    println!("  {:<20} {:>4} {:>14} {:>10} {:>10}", "array", "type", "shape", "bytes", "crc32");
    for a in &m.arrays {
        println!(
            "  {:<20} {:>4} {:>14} {:>10} {:>10}",
            a.name,
            format!("{:?}", a.dtype).to_lowercase(),
            format!("{:?}", a.shape),
            a.bytes,
            format!("{:08x}", a.crc32)
        );
    }
    Ok(())
}

pub fn validate(path: &Path) -> Result<()> {
    let t = std::time::Instant::now();
    let spec = package::read(path)?;
    print_warnings(&spec);
    println!(
        "{}: valid (schema {}, every checksum and index range checked), '{}' {} nodes {} tets, loaded in {:.1} ms",
        path.display(),
        package::SCHEMA_VERSION,
        spec.name,
        spec.model.num_nodes(),
        spec.model.num_tets(),
        t.elapsed().as_secs_f64() * 1e3
    );
    Ok(())
}
