//! The summary section: the case at a glance (mesh, regions with volumes, fixed nodes,
//! instruments with their travel and timing, the package's stages and size, the report).

use eframe::egui;

use crate::app::EditorApp;

impl EditorApp {
    /// The summary section.
    pub(crate) fn summary_panel_ui(&mut self, ui: &mut egui::Ui) {
        let Some(s) = self.case_summary() else {
            ui.label("no mesh yet");
            return;
        };
        let unit = self.unit_name();
        ui.label(format!(
            "{} nodes, {} tetrahedra; {:.1} x {:.1} x {:.1} {unit}",
            s.nodes, s.tets, s.size[0], s.size[1], s.size[2]
        ));
        egui::Grid::new("summary regions").striped(true).show(ui, |ui| {
            ui.label("region");
            ui.label("tetrahedra");
            ui.label(format!("volume ({unit}^3)"));
            ui.end_row();
            for r in s.regions.iter().filter(|r| r.tets > 0) {
                ui.label(if r.breaks { format!("{} (breaks)", r.material) } else { r.material.clone() });
                ui.label(r.tets.to_string());
                ui.label(format!("{:.4e}", r.volume));
                ui.end_row();
            }
        });
        let groups: Vec<String> = s.groups.iter().map(|(n, k)| format!("{n} {k}")).collect();
        ui.label(format!(
            "held nodes: {} ({})",
            s.fixed_nodes,
            if groups.is_empty() { "no group".into() } else { groups.join(", ") }
        ));
        for i in &s.instruments {
            let until = i.until_s.map_or("open-ended".into(), |t| format!("until {t:.2} s"));
            ui.label(format!("{}: {}, {until}, travels {:.2} {unit}", i.name, i.motion, i.travel));
        }
        match &s.package {
            Ok(p) => ui.label(format!("package: {} ({:.2} MB)", p.stages.join(" + "), p.bytes as f64 / 1e6)),
            Err(e) if e == crate::app::summary::MEASURING => ui.label("package: being measured..."),
            Err(e) => ui.label(format!("package: does not compile: {e}")),
        };
        match self.report_summary() {
            Some(r) => ui.label(format!(
                "report: {:.1} ms/step median, force error {:.1e}, {}",
                r.median_step_ms,
                r.force_error,
                if r.within_budget { "within its budget" } else { "over its budget" }
            )),
            None => ui.label("report: not measured (Export... measures it)"),
        };
    }
}
