//! What a package records of a report ([`ReportSummary`]): the error measured at the package's
//! own solver settings, the stability verdicts and what measured them. `fissure inspect` prints
//! it and the editor's export dialog shows it.

use serde::{Deserialize, Serialize};

use super::stability::{VariantResult, Verdict};
use super::{Budget, Report};
use crate::step::StepSettings;

/// One stability variant as a package records it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct VariantSummary {
    /// The variant ("stiffness x1000").
    pub name: String,
    /// Its verdict.
    pub verdict: Verdict,
    /// Why, in words (empty when stable).
    #[serde(default)]
    pub reasons: Vec<String>,
}

/// A report's summary, recorded in a package.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReportSummary {
    /// What measured it (`fissure <version>`).
    pub measured_by: String,
    /// The solver settings measured: the package's own when it is written.
    pub settings: StepSettings,
    /// The machine's CPU backend, in words.
    pub machine: String,
    /// Reference steps compared.
    pub steps: usize,
    /// Median ms per step at `settings` on that machine.
    pub median_step_ms: f64,
    /// Displacement error relative to the largest displacement.
    pub displacement_error: f64,
    /// Worst instrument force error relative to its peak force.
    pub force_error: f64,
    /// Elements removed, and by the reference.
    pub removed_elements: [usize; 2],
    /// The budget it was held to.
    pub budget: Budget,
    /// Within the budget.
    pub within_budget: bool,
    /// The stability verdicts (empty when the check was not run).
    #[serde(default)]
    pub stability: Vec<VariantSummary>,
}

impl ReportSummary {
    /// The summary of `report` at the run with `settings` (the recommended one after `--apply`,
    /// else the scene's own), with the stability verdicts when they were taken at those same
    /// settings (`stability`: the settings they ran at, and the variants); `None` when no run of
    /// the report had those settings.
    pub fn of(
        report: &Report,
        settings: &StepSettings,
        stability: Option<(&StepSettings, &[VariantResult])>,
    ) -> Option<Self> {
        let stability = stability.filter(|(s, _)| *s == settings).map_or(&[][..], |(_, v)| v);
        let run = report
            .runs
            .iter()
            .find(|r| r.config.backend == crate::BackendKind::Cpu && &r.config.settings == settings)?;
        Some(Self {
            measured_by: report.measured_by.clone(),
            settings: *settings,
            machine: report.cpu.clone(),
            steps: report.steps,
            median_step_ms: run.median_step_ms,
            displacement_error: run.displacement_error,
            force_error: run.force_error,
            removed_elements: [run.removed_elements, report.reference.removed_elements],
            budget: report.budget,
            within_budget: run.within_budget,
            stability: stability
                .iter()
                .map(|v| VariantSummary { name: v.name.clone(), verdict: v.verdict, reasons: v.reasons.clone() })
                .collect(),
        })
    }

    /// Whether the summary was measured at `settings` (a package whose solver settings were
    /// changed afterwards no longer matches its summary).
    pub fn matches(&self, settings: &StepSettings) -> bool {
        &self.settings == settings
    }

    /// The lines `fissure inspect` prints and the editor shows.
    pub fn lines(&self) -> Vec<String> {
        let mut out = vec![
            format!(
                "measured by {} on {} over {} steps at CG tol {:e}, {}",
                self.measured_by,
                self.machine,
                self.steps,
                self.settings.rel_tol,
                super::preconditioner_name(self.settings.preconditioner)
            ),
            format!(
                "error: displacement {:.3}% of the largest, force {:.3}% of the peak (budget {}% / {}%): {}",
                100.0 * self.displacement_error,
                100.0 * self.force_error,
                100.0 * self.budget.displacement,
                100.0 * self.budget.force,
                if self.within_budget { "within" } else { "OVER the budget" }
            ),
            format!(
                "median {:.2} ms per step; elements removed {} (reference {})",
                self.median_step_ms, self.removed_elements[0], self.removed_elements[1]
            ),
        ];
        if self.stability.is_empty() {
            out.push("stability: not checked".into());
        }
        for v in &self.stability {
            let why = if v.reasons.is_empty() { String::new() } else { format!(": {}", v.reasons.join("; ")) };
            out.push(format!("stability {}: {}{why}", v.name, v.verdict));
        }
        out
    }
}
