//! The instruments section: each instrument's name, blade size and motion (start pose and
//! velocity, or keyframes), driving one live, removing one, adding a spatula.

use eframe::egui;
use fissure::contact::Friction;
use fissure::scenario::{InstrumentSource, KeyframeSource, MotionSource, PoseSource};

use crate::app::{EditorApp, Tool};

impl EditorApp {
    /// The instruments section.
    pub(crate) fn instruments_panel_ui(&mut self, ui: &mut egui::Ui) {
        self.timeline_ui(ui);
        let depths = self.keyframe_depths();
        let u = self.doc.source.units.scale();
        let unit = self.unit_name();
        let mut remove = None;
        for (i, inst) in self.doc.source.instruments.iter_mut().enumerate() {
            ui.push_id(("instrument", i), |ui| {
                ui.horizontal(|ui| {
                    let selected = self.tools.selected_instrument == Some(i);
                    if ui
                        .selectable_label(selected, "select")
                        .on_hover_text("the place tool and the gizmo act on it")
                        .clicked()
                    {
                        self.tools.selected_instrument = if selected { None } else { Some(i) };
                        self.view.geometry_dirty = true;
                    }
                    ui.add(egui::TextEdit::singleline(&mut inst.name).hint_text("instrument name"));
                    if ui.small_button("x").on_hover_text("remove").clicked() {
                        remove = Some(i);
                    }
                });
                instrument_ui(ui, inst);
                for k in depths.get(i).into_iter().flatten() {
                    if let Some(d) = k.depth_m {
                        ui.colored_label(
                            egui::Color32::from_rgb(240, 190, 80),
                            format!("at {:.2} s the blade is {:.2} {unit} inside the tissue", k.time_s, d / u),
                        );
                    }
                }
                let mut live = self.preview.live == Some(i);
                if ui.checkbox(&mut live, "drive live with the mouse (tool 4)").changed() {
                    self.preview.live = live.then_some(i);
                    // The next preview starts with this instrument live (or scripted again).
                    self.preview.run = None;
                    if live {
                        self.tools.tool = Tool::Drive;
                    }
                }
            });
            ui.separator();
        }
        if let Some(i) = remove {
            self.doc.source.instruments.remove(i);
            self.preview.live = None;
            self.tools.selected_instrument = None;
        }
        if ui.button("Add spatula").clicked() {
            self.add_spatula();
        }
    }
}

impl EditorApp {
    /// The timeline: the time instruments are drawn at (while no preview runs) and where placing
    /// and the gizmo set the selected instrument's keyframe; a keyframe there, now.
    fn timeline_ui(&mut self, ui: &mut egui::Ui) {
        let end = self.doc.source.instruments.iter().flat_map(crate::app::authoring::key_times).fold(1.0f64, f64::max);
        ui.horizontal(|ui| {
            let slider = egui::Slider::new(&mut self.tools.timeline_s, 0.0..=end).text("s").max_decimals(2);
            if ui.add(slider).on_hover_text("timeline: instruments are drawn at this time").changed() {
                self.view.geometry_dirty = true;
            }
            let t_s = self.tools.timeline_s;
            if let Some(i) = self.tools.selected_instrument
                && i < self.doc.source.instruments.len()
                && ui
                    .button("Keyframe here, now")
                    .on_hover_text("a keyframe of the selected instrument at this time, where it is")
                    .clicked()
            {
                let pose = crate::app::authoring::pose_at(&self.doc.source, &self.doc.source.instruments[i], t_s);
                self.commit(|s| crate::app::authoring::set_pose_at(&mut s.instruments[i], t_s, pose));
            }
        });
    }
}

/// An instrument's blade size and motion.
fn instrument_ui(ui: &mut egui::Ui, inst: &mut InstrumentSource) {
    ui.horizontal(|ui| {
        ui.add(egui::DragValue::new(&mut inst.length).range(0.01..=1e3).speed(0.1).prefix("L "));
        ui.add(egui::DragValue::new(&mut inst.width).range(0.01..=1e3).speed(0.1).prefix("W "));
        ui.add(egui::DragValue::new(&mut inst.thickness).range(0.01..=1e3).speed(0.05).prefix("T "));
    });
    friction_ui(ui, &mut inst.friction);
    match &mut inst.motion {
        MotionSource::Velocity { start, velocity_per_s } => {
            pose_ui(ui, "start", start);
            vec_ui(ui, "velocity /s", velocity_per_s);
        }
        MotionSource::Pivot { start, .. } => pose_ui(ui, "start", start),
        MotionSource::Keyframes(keys) => keyframes_ui(ui, keys),
    }
}

/// How the blade holds the tissue along itself: sticking (the paper), frictionless, Coulomb.
fn friction_ui(ui: &mut egui::Ui, f: &mut Friction) {
    ui.horizontal(|ui| {
        ui.label("contact");
        ui.selectable_value(f, Friction::Frictionless, "frictionless")
            .on_hover_text("the tissue slides along the blade; only the normal force is held");
        ui.selectable_value(f, Friction::Sticking, "sticking")
            .on_hover_text("the tissue moves with the blade where it touched it (the paper's model)");
        let mu = match *f {
            Friction::Coulomb(mu) => mu,
            _ => 0.2,
        };
        if ui.selectable_label(matches!(f, Friction::Coulomb(_)), "Coulomb").clicked() {
            *f = Friction::Coulomb(mu);
        }
        if let Friction::Coulomb(mu) = f {
            ui.add(egui::DragValue::new(mu).range(0.0..=2.0).speed(0.01).prefix("mu "));
        }
    });
}

/// Keyframes: time and position of each, removing one (not the last left), adding one.
fn keyframes_ui(ui: &mut egui::Ui, keys: &mut Vec<KeyframeSource>) {
    let mut drop_key = None;
    for (k, key) in keys.iter_mut().enumerate() {
        ui.push_id(k, |ui| {
            ui.horizontal(|ui| {
                ui.add(egui::DragValue::new(&mut key.time_s).range(0.0..=1e4).speed(0.05).prefix("t ").suffix(" s"));
                if ui.small_button("x").clicked() {
                    drop_key = Some(k);
                }
            });
            pose_ui(ui, "at", &mut key.pose);
        });
    }
    if let Some(k) = drop_key.filter(|_| keys.len() > 1) {
        keys.remove(k);
    }
    if ui.button("Add keyframe").clicked()
        && let Some(last) = keys.last().copied()
    {
        keys.push(KeyframeSource { time_s: last.time_s + 1.0, pose: last.pose });
    }
}

/// A labelled row of three values.
fn vec_ui(ui: &mut egui::Ui, label: &str, v: &mut [f64; 3]) {
    ui.horizontal(|ui| {
        ui.label(label);
        for (x, axis) in v.iter_mut().zip(["x ", "y ", "z "]) {
            ui.add(egui::DragValue::new(x).speed(0.1).prefix(axis));
        }
    });
}

/// A pose's position (the axes are not edited here).
fn pose_ui(ui: &mut egui::Ui, label: &str, p: &mut PoseSource) {
    vec_ui(ui, label, &mut p.position);
}
