//! The regions section: the materials (the brush's choice, colour, name, tetrahedra painted,
//! elastic values, fracture threshold), removing and adding one.

use eframe::egui;
use fissure::scenario::{MaterialSource, ScenarioSource};

use crate::app::view::colour_of;

/// The regions section: edits `src`'s materials in place (renaming one renames it in the
/// region rules; removing one drops its rules) and the brush's material `paint_material`;
/// `counts` are the tetrahedra of each material.
pub(crate) fn regions_ui(ui: &mut egui::Ui, src: &mut ScenarioSource, paint_material: &mut usize, counts: &[usize]) {
    let mut rename: Option<(String, String)> = None;
    let mut remove = None;
    let n = src.materials.len();
    for (i, m) in src.materials.iter_mut().enumerate() {
        ui.push_id(i, |ui| {
            ui.horizontal(|ui| {
                ui.radio_value(paint_material, i, "").on_hover_text("the brush paints this region");
                let mut c = m.colour.unwrap_or_else(|| {
                    let f = colour_of(i, m);
                    [(f[0] * 255.0) as u8, (f[1] * 255.0) as u8, (f[2] * 255.0) as u8]
                });
                if ui.color_edit_button_srgb(&mut c).changed() {
                    m.colour = Some(c);
                }
                let old = m.name.clone();
                if ui
                    .add(egui::TextEdit::singleline(&mut m.name).desired_width(90.0).hint_text("material name"))
                    .changed()
                {
                    rename = Some((old, m.name.clone()));
                }
                ui.label(format!("{} tets", counts.get(i).copied().unwrap_or(0)));
                if n > 1 && i > 0 && ui.small_button("x").on_hover_text("remove").clicked() {
                    remove = Some(i);
                }
            });
            material_values_ui(ui, m);
        });
    }
    if let Some((old, new)) = rename {
        for r in &mut src.regions {
            if r.material == old {
                r.material = new.clone();
            }
        }
    }
    if let Some(i) = remove {
        let name = src.materials.remove(i).name;
        src.regions.retain(|r| r.material != name);
        *paint_material = (*paint_material).min(src.materials.len() - 1);
    }
    if ui.button("Add region").clicked() {
        let k = src.materials.len();
        // A name no material has (materials are named uniquely; after a removal `region-{k}`
        // may be taken).
        let name = (k..).map(|j| format!("region-{j}")).find(|n| src.materials.iter().all(|m| &m.name != n));
        src.materials.push(MaterialSource {
            name: name.expect("an unused name"),
            young_modulus_pa: 1000.0,
            poisson_ratio: 0.4,
            density_kg_per_m3: 1000.0,
            fracture_threshold_pa: None,
            colour: None,
        });
        *paint_material = k;
    }
}

/// A material's Young's modulus, Poisson ratio, density and fracture threshold.
fn material_values_ui(ui: &mut egui::Ui, m: &mut MaterialSource) {
    ui.horizontal(|ui| {
        ui.add(egui::DragValue::new(&mut m.young_modulus_pa).range(1.0..=1e9).prefix("E ").suffix(" Pa"));
        ui.add(egui::DragValue::new(&mut m.poisson_ratio).range(0.0..=0.499).speed(0.005).prefix("nu "));
    });
    ui.horizontal(|ui| {
        ui.add(egui::DragValue::new(&mut m.density_kg_per_m3).range(1.0..=1e5).prefix("rho ").suffix(" kg/m3"));
        let mut breaks = m.fracture_threshold_pa.is_some();
        if ui.checkbox(&mut breaks, "breaks at").changed() {
            m.fracture_threshold_pa = breaks.then_some(m.young_modulus_pa);
        }
        if let Some(t) = &mut m.fracture_threshold_pa {
            ui.add(egui::DragValue::new(t).range(1.0..=1e9).suffix(" Pa"));
        }
    });
}
