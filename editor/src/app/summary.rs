//! The case at a glance: what the document's mesh, tags, instruments and package come to
//! ([`CaseSummary`]), computed again only after an edit.

use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use fissure::scenario::{MotionSource, ScenarioSource};

use super::EditorApp;

/// A region's share of the mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct RegionSummary {
    /// Material name.
    pub material: String,
    /// Tetrahedra.
    pub tets: usize,
    /// Volume, cubic file units.
    pub volume: f64,
    /// It breaks (has a fracture threshold).
    pub breaks: bool,
}

/// An instrument's part in the case.
#[derive(Clone, Debug, PartialEq)]
pub struct InstrumentSummary {
    /// Name.
    pub name: String,
    /// How it moves, in words.
    pub motion: String,
    /// When its motion ends (the last keyframe), seconds; none for an open-ended motion.
    pub until_s: Option<f64>,
    /// Path length of its centre over its keyframes, file units.
    pub travel: f64,
}

/// The package the document would export.
#[derive(Clone, Debug, PartialEq)]
pub struct PackageSummary {
    /// Stages it holds (dynamics, contact, fracture).
    pub stages: Vec<&'static str>,
    /// Its size, bytes.
    pub bytes: usize,
}

/// The case at a glance.
#[derive(Clone, Debug, PartialEq)]
pub struct CaseSummary {
    /// Nodes and tetrahedra of the tagged mesh.
    pub nodes: usize,
    /// Tetrahedra.
    pub tets: usize,
    /// Bounding box size, file units.
    pub size: [f64; 3],
    /// Regions, by material.
    pub regions: Vec<RegionSummary>,
    /// Nodes held by a group (fixed or moved).
    pub fixed_nodes: usize,
    /// Groups (name, nodes).
    pub groups: Vec<(String, usize)>,
    /// Instruments.
    pub instruments: Vec<InstrumentSummary>,
    /// The package, or why it does not compile.
    pub package: Result<PackageSummary, String>,
}

/// The summary and the source it is of, and the package measured for it in the background
/// (compiling a large mesh takes long enough to stall a frame). The package is measured again
/// once an edit has settled (a drag edits every frame).
#[derive(Default)]
pub(crate) struct SummaryCache {
    of: Option<ScenarioSource>,
    summary: Option<CaseSummary>,
    changed_at: Option<Instant>,
    /// The package being measured, for the source it is of.
    job: Option<(ScenarioSource, Receiver<Result<PackageSummary, String>>)>,
}

const SETTLE: Duration = Duration::from_millis(400);

/// What `package` says while it is measured.
pub const MEASURING: &str = "being measured";

/// What the package of `src` tagged as `tagged` holds and weighs.
fn package_summary(src: &ScenarioSource, tagged: fissure::scenario::Tagged) -> Result<PackageSummary, String> {
    let spec = fissure::scenario::finish(src, tagged, &src.name).map_err(|e| e.to_string())?;
    let bytes = fissure::package::to_bytes(&spec).len();
    let mut stages = vec!["dynamics"];
    if !spec.instruments.is_empty() {
        stages.push("contact");
    }
    if spec.has_fracture() {
        stages.push("fracture");
    }
    Ok(PackageSummary { stages, bytes })
}

fn motion_summary(i: &fissure::scenario::InstrumentSource) -> InstrumentSummary {
    let (motion, until_s, centres) = match &i.motion {
        MotionSource::Keyframes(k) => (
            format!("{} keyframes", k.len()),
            k.last().map(|k| k.time_s),
            k.iter().map(|k| k.pose.position).collect::<Vec<_>>(),
        ),
        MotionSource::Velocity { velocity_per_s, .. } => {
            let v = velocity_per_s.iter().map(|x| x * x).sum::<f64>().sqrt();
            (format!("constant velocity {v:.3} /s"), None, Vec::new())
        }
        MotionSource::Pivot { .. } => ("turning about a pivot".to_string(), None, Vec::new()),
    };
    let travel = centres.windows(2).map(|w| (0..3).map(|k| (w[1][k] - w[0][k]).powi(2)).sum::<f64>().sqrt()).sum();
    InstrumentSummary { name: i.name.clone(), motion, until_s, travel }
}

impl EditorApp {
    /// The case summary, for the document as it is; its package figures arrive from the
    /// background (until then `package` says it is being measured).
    pub fn case_summary(&mut self) -> Option<CaseSummary> {
        if let Some((of, rx)) = &self.summary.job
            && let Ok(package) = rx.try_recv()
        {
            if let Some(s) = self.summary.summary.as_mut().filter(|_| Some(of) == self.summary.of.as_ref()) {
                s.package = package;
            }
            self.summary.job = None;
        }
        let stale = self.summary.of.as_ref() != Some(&self.doc.source);
        if stale {
            let now = Instant::now();
            let since = *self.summary.changed_at.get_or_insert(now);
            if self.summary.summary.is_none() || now.duration_since(since) >= SETTLE {
                let mut summary = self.summary_without_package()?;
                summary.package = Err(MEASURING.into());
                if let Some(t) = self.mesh.tagged.clone() {
                    let src = self.doc.source.clone();
                    let (tx, rx) = mpsc::channel();
                    let of = src.clone();
                    std::thread::spawn(move || {
                        let _ = tx.send(package_summary(&src, t));
                    });
                    self.summary.job = Some((of, rx));
                }
                self.summary.summary = Some(summary);
                self.summary.of = Some(self.doc.source.clone());
                self.summary.changed_at = None;
            }
        }
        if self.summary.job.is_some() {
            // The package arrives without an input event.
            self.repaint_soon = true;
        }
        self.summary.summary.clone()
    }

    /// Computes the summary now, the package too (tests, batch use).
    pub fn compute_summary(&self) -> Option<CaseSummary> {
        let mut s = self.summary_without_package()?;
        s.package = package_summary(&self.doc.source, self.mesh.tagged.clone()?);
        Some(s)
    }

    /// The summary but for the package (cheap: counts and sums over the mesh).
    fn summary_without_package(&self) -> Option<CaseSummary> {
        let t = self.mesh.tagged.as_ref()?;
        let src = &self.doc.source;
        let u = src.units.scale();
        let (lo, hi) = self.bounds()?;
        let mut volume = vec![0.0; src.materials.len()];
        let mut tets = vec![0usize; src.materials.len()];
        for k in 0..t.mesh.num_tets() {
            let v = t.mesh.tet_volume(k).abs();
            if let Some(r) = volume.get_mut(t.mesh.region[k] as usize) {
                *r += v / (u * u * u);
                tets[t.mesh.region[k] as usize] += 1;
            }
        }
        let regions = src
            .materials
            .iter()
            .enumerate()
            .map(|(i, m)| RegionSummary {
                material: m.name.clone(),
                tets: tets[i],
                volume: volume[i],
                breaks: m.fracture_threshold_pa.is_some(),
            })
            .collect();
        Some(CaseSummary {
            nodes: t.mesh.num_nodes(),
            tets: t.mesh.num_tets(),
            size: [0, 1, 2].map(|k| (hi[k] - lo[k]) / u),
            regions,
            fixed_nodes: self.fixed_nodes().len(),
            groups: t.groups.iter().map(|g| (g.name.clone(), g.nodes.len())).collect(),
            instruments: src.instruments.iter().map(motion_summary).collect(),
            package: Err(MEASURING.into()),
        })
    }
}
