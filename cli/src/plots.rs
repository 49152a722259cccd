//! The report's plots, each as SVG and PNG (plotters): error against ms per step with the Pareto
//! front and the real-time budgets, force over time, and iterations and ms per step.

use std::path::{Path, PathBuf};

use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;

use fissure::report::{REAL_TIME_MS, Report, RunResult};

const SIZE: (u32, u32) = (960, 600);
/// Errors below this are drawn at it (a log axis has no zero).
const ERROR_FLOOR: f64 = 1e-9;

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing a plot: {e}")
}

/// Registers the font the PNG plots are written with: egui's own Ubuntu Light (its licence is in
/// `epaint_default_fonts`), so that no system font is needed.
fn register_font() -> Result<()> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT).is_ok()
    });
    if ok { Ok(()) } else { Err(anyhow!("the plots' font could not be loaded")) }
}

/// Writes `name.svg` and `name.png` into `dir` with `draw`; returns both paths. Each is drawn
/// whole first (the SVG into a string, the PNG into a hidden file beside it) and then moved into
/// place, so that a failure leaves no half-drawn plot.
fn both(
    dir: &Path,
    name: &str,
    draw: impl Fn(&DrawingArea<SVGBackend, Shift>) -> Result<()>,
    draw_png: impl Fn(&DrawingArea<BitMapBackend, Shift>) -> Result<()>,
) -> Result<Vec<PathBuf>> {
    register_font()?;
    let svg = dir.join(format!("{name}.svg"));
    let png = dir.join(format!("{name}.png"));
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        draw(&root)?;
        root.present().map_err(err)?;
    }
    fissure::io::write_atomic(&svg, text.as_bytes())?;
    // The bitmap backend picks the encoder by the extension: the partial file ends in .png too.
    let partial = dir.join(format!(".{name}.partial.png"));
    let drawn = (|| {
        let root = BitMapBackend::new(&partial, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        draw_png(&root)?;
        root.present().map_err(err)
    })();
    if let Err(e) = drawn {
        let _ = std::fs::remove_file(&partial);
        return Err(e);
    }
    std::fs::rename(&partial, &png).map_err(|e| anyhow!("moving {} into place: {e}", png.display()))?;
    Ok(vec![svg, png])
}

/// Writes every plot of the report into `dir`; returns the files.
pub fn write_all(report: &Report, dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files = both(dir, "error_vs_time", |a| error_vs_time(a, report), |a| error_vs_time(a, report))?;
    files.extend(both(dir, "force", |a| force(a, report), |a| force(a, report))?);
    files.extend(both(dir, "solver", |a| solver(a, report), |a| solver(a, report))?);
    Ok(files)
}

fn knob_colour(knob: &str) -> RGBColor {
    match knob {
        "scene" => RGBColor(0, 0, 0),
        "tolerance" => RGBColor(31, 119, 180),
        "preconditioner" => RGBColor(255, 127, 14),
        "warm start" => RGBColor(44, 160, 44),
        "iteration cap" => RGBColor(214, 39, 40),
        "time step" => RGBColor(148, 103, 189),
        "backend" => RGBColor(140, 86, 75),
        _ => RGBColor(127, 127, 127),
    }
}

fn worst(r: &RunResult) -> f64 {
    r.worst_error().max(ERROR_FLOOR)
}

fn error_vs_time<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, report: &Report) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let done: Vec<&RunResult> =
        report.runs.iter().filter(|r| r.status == fissure::report::RunStatus::Completed).collect();
    let x_max = done.iter().map(|r| r.median_step_ms).fold(REAL_TIME_MS[1], f64::max) * 1.15;
    let y_min = done.iter().map(|r| worst(r)).fold(report.budget.force.min(report.budget.displacement), f64::min) / 3.0;
    let y_max = done.iter().map(|r| worst(r)).fold(report.budget.force.max(report.budget.displacement), f64::max) * 3.0;
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!("{}: worst error against ms per step ({} nodes, {})", report.scene, report.nodes, report.cpu),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..x_max, (y_min..y_max).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("median ms per step")
        .y_desc("worst error (force: of peak; displacement: of largest)")
        .y_label_formatter(&|v| format!("{:.0e}", v))
        .draw()
        .map_err(err)?;
    for (ms, name) in REAL_TIME_MS.iter().zip(["60 Hz", "30 Hz"]) {
        chart
            .draw_series(LineSeries::new([(*ms, y_min), (*ms, y_max)], RGBColor(160, 160, 160).stroke_width(2)))
            .map_err(err)?
            .label(format!("{name} ({ms:.1} ms)"))
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RGBColor(160, 160, 160)));
    }
    let budget = report.budget.force.min(report.budget.displacement);
    chart
        .draw_series(LineSeries::new([(0.0, budget), (x_max, budget)], RED.stroke_width(1)))
        .map_err(err)?
        .label(format!("budget {}%", 100.0 * budget))
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
    let mut front: Vec<(f64, f64)> = done.iter().filter(|r| r.pareto).map(|r| (r.median_step_ms, worst(r))).collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    chart
        .draw_series(LineSeries::new(front, BLACK.stroke_width(2)))
        .map_err(err)?
        .label("Pareto front")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    for knob in ["scene", "tolerance", "preconditioner", "warm start", "iteration cap", "time step", "backend"] {
        let pts: Vec<(f64, f64)> =
            done.iter().filter(|r| r.config.knob == knob).map(|r| (r.median_step_ms, worst(r))).collect();
        if pts.is_empty() {
            continue;
        }
        let c = knob_colour(knob);
        chart
            .draw_series(pts.into_iter().map(move |p| Circle::new(p, 5, c.filled())))
            .map_err(err)?
            .label(knob)
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
    }
    if let Some(r) = report.recommended_run() {
        chart
            .draw_series([Circle::new((r.median_step_ms, worst(r)), 10, RED.stroke_width(2))])
            .map_err(err)?
            .label("recommended")
            .legend(|(x, y)| Circle::new((x + 10, y), 6, RED.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(err)?;
    Ok(())
}

fn force<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, report: &Report) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let t_max = report.time_s.last().copied().unwrap_or(1.0).max(1e-9);
    let mut series: Vec<(String, &RunResult, RGBColor)> = vec![("reference".into(), &report.reference, BLACK)];
    series.push(("scene setting".into(), report.scene_setting(), RGBColor(31, 119, 180)));
    if let Some(r) = report.recommended_run() {
        series.push(("recommended".into(), r, RGBColor(214, 39, 40)));
    }
    let f_max = report.peak_force_n.iter().copied().fold(0.0, f64::max).max(1e-12);
    let mut chart = ChartBuilder::on(root)
        .caption(format!("{}: instrument force over time", report.scene), ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_max, 0.0..1.1 * f_max)
        .map_err(err)?;
    chart.configure_mesh().x_desc("time, s").y_desc("|F|, N").draw().map_err(err)?;
    let dt_ref = report.dt_s;
    for (name, run, colour) in series {
        // A run's samples are at the reference's times from its own first sample on.
        let per = (run.config.settings.dt_s / dt_ref).round().max(1.0) as usize;
        for (g, group) in report.force_groups.iter().enumerate() {
            let pts: Vec<(f64, f64)> =
                run.force_n.iter().enumerate().map(|(j, f)| (((j + 1) * per) as f64 * dt_ref, f[g])).collect();
            let width = if g == 0 { 2 } else { 1 };
            chart
                .draw_series(LineSeries::new(pts, colour.stroke_width(width)))
                .map_err(err)?
                .label(format!("{name}: {group}"))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(width)));
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(err)?;
    Ok(())
}

fn solver<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, report: &Report) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (top, bottom) = root.split_vertically(SIZE.1 / 2);
    let mut runs: Vec<(&str, &RunResult, RGBColor)> =
        vec![("scene setting", report.scene_setting(), RGBColor(31, 119, 180))];
    if let Some(r) = report.recommended_run() {
        runs.push(("recommended", r, RGBColor(214, 39, 40)));
    }
    let steps = runs.iter().map(|r| r.1.iterations.len()).max().unwrap_or(1).max(1) as f64;
    let it_max = runs.iter().flat_map(|r| r.1.iterations.iter()).copied().max().unwrap_or(1).max(1) as f64;
    let ms_max = runs.iter().flat_map(|r| r.1.step_ms.iter()).copied().fold(1e-3, f64::max);
    let mut a = ChartBuilder::on(&top)
        .caption(format!("{}: CG iterations and ms per step over the run", report.scene), ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..steps, 0.0..1.1 * it_max)
        .map_err(err)?;
    a.configure_mesh().y_desc("iterations").draw().map_err(err)?;
    for (name, r, c) in &runs {
        let pts: Vec<(f64, f64)> = r.iterations.iter().enumerate().map(|(i, &v)| ((i + 1) as f64, v as f64)).collect();
        let c = *c;
        a.draw_series(LineSeries::new(pts, c.stroke_width(2)))
            .map_err(err)?
            .label(format!("{name}: {}", r.config.label))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    a.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(err)?;
    let mut b = ChartBuilder::on(&bottom)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..steps, 0.0..1.1 * ms_max)
        .map_err(err)?;
    b.configure_mesh().x_desc("step").y_desc("ms per step").draw().map_err(err)?;
    for (_, r, c) in &runs {
        let pts: Vec<(f64, f64)> = r.step_ms.iter().enumerate().map(|(i, &v)| ((i + 1) as f64, v)).collect();
        b.draw_series(LineSeries::new(pts, c.stroke_width(2))).map_err(err)?;
    }
    for ms in REAL_TIME_MS {
        if ms < 1.1 * ms_max {
            b.draw_series(LineSeries::new([(0.0, ms), (steps, ms)], RGBColor(160, 160, 160))).map_err(err)?;
        }
    }
    Ok(())
}
