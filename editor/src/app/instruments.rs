//! Instruments: adding a spatula sized and placed for the mesh, the source's instruments in SI
//! units, and driving the live instrument with the mouse.

use eframe::egui::Vec2;
use fissure::TetMesh;
use fissure::scenario::{self, InstrumentSource, KeyframeSource, MotionSource, PoseSource, ScenarioSource};

use super::EditorApp;

/// The instruments of `src` in SI units.
pub fn instruments_si(src: &ScenarioSource) -> Vec<fissure::contact::Instrument> {
    src.instruments.iter().map(|i| scenario::instrument(src, i)).collect()
}

/// Mean edge length of a mesh's tetrahedra (each tetrahedron's six edges), metres.
fn mean_edge_length(mesh: &TetMesh) -> f64 {
    let d = |a: u32, b: u32| {
        let (p, q) = (mesh.rest[a as usize], mesh.rest[b as usize]);
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    let sum: f64 = mesh
        .tets
        .iter()
        .map(|t| d(t[0], t[1]) + d(t[0], t[2]) + d(t[0], t[3]) + d(t[1], t[2]) + d(t[1], t[3]) + d(t[2], t[3]))
        .sum();
    sum / (6 * mesh.tets.len()).max(1) as f64
}

impl EditorApp {
    /// A new spatula's length, width and thickness for the mesh, in the file's unit: a brain
    /// spatula's proportions (30 x 10 x 1.5 mm on a 150 mm hemisphere), but never thinner or
    /// narrower than the mesh spacing (contact captures surface nodes inside the blade, and a
    /// blade thinner than the node spacing slips between them).
    pub(crate) fn spatula_size(&self) -> (f64, f64, f64) {
        let u = self.doc.source.units.scale();
        let (lo, hi) = self.bounds().unwrap_or(([0.0; 3], [0.05; 3]));
        let size = (0..3).map(|k| (hi[k] - lo[k]) / u).fold(0.0, f64::max);
        let spacing = self.mesh.tagged.as_ref().map_or(0.0, |t| mean_edge_length(&t.mesh)) / u;
        let length = (size * 0.2).max(1e-3).max(2.0 * spacing);
        let width = (length * 0.35).max(2.0 * spacing);
        let thickness = (length * 0.05).max(spacing).max(1e-4);
        (length, width, thickness)
    }

    /// Adds a spatula above the mesh, pointing down.
    pub fn add_spatula(&mut self) {
        let u = self.doc.source.units.scale();
        let (lo, hi) = self.bounds().unwrap_or(([0.0; 3], [0.05; 3]));
        let c = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]) / u);
        let size = (0..3).map(|k| (hi[k] - lo[k]) / u).fold(0.0, f64::max);
        let tagged = self.mesh.tagged.as_ref();
        let (length, width, thickness) = self.spatula_size();
        // Above the highest surface node (contact captures surface nodes; nothing starts
        // inside the blade, and the first node it meets is on its axis).
        let apex = tagged.and_then(|t| {
            fissure::contact::surface_nodes(t.mesh.num_nodes(), &t.mesh.tets, &vec![1.0; t.mesh.num_tets()])
                .into_iter()
                .map(|n| t.mesh.rest[n as usize])
                .max_by(|a, b| a[2].total_cmp(&b[2]))
        });
        let (c, top) = match apex {
            Some(p) => ([p[0] / u, p[1] / u, p[2] / u], p[2] / u),
            None => (c, hi[2] / u),
        };
        let n = self.doc.source.instruments.len() + 1;
        let start = PoseSource {
            position: [c[0], c[1], top + 0.5 * length + 0.02 * size],
            length_axis: [0.0, 0.0, 1.0],
            thickness_axis: [1.0, 0.0, 0.0],
        };
        self.commit(|s| {
            s.instruments.push(InstrumentSource {
                name: format!("spatula-{n}"),
                length,
                width,
                thickness,
                motion: MotionSource::Keyframes(vec![
                    KeyframeSource { time_s: 0.0, pose: start },
                    // Down by 15% of the model's size in a second: touches after about 0.13 s.
                    KeyframeSource {
                        time_s: 1.0,
                        pose: PoseSource {
                            position: [start.position[0], start.position[1], start.position[2] - 0.15 * size],
                            ..start
                        },
                    },
                ]),
                friction: Default::default(),
            })
        });
    }

    /// The document's instruments in SI units.
    pub(crate) fn instruments_si(&self) -> Vec<fissure::contact::Instrument> {
        instruments_si(&self.doc.source)
    }

    /// Moves the live instrument by a drag in the view plane.
    pub fn drive(&mut self, delta: Vec2, height: f32) {
        let Some(i) = self.preview.live else { return };
        if self.preview.run.is_none() {
            return;
        }
        let Some(mut pose) = self.preview.live_pose else { return };
        let camera = &self.view.camera;
        let (r, u, _) = camera.basis();
        let per_px = 2.0 * camera.distance * (camera.fov_y / 2.0).tan() / f64::from(height.max(1.0));
        for k in 0..3 {
            pose.position_m[k] += (f64::from(delta.x) * r[k] - f64::from(delta.y) * u[k]) * per_px;
        }
        self.preview.live_pose = Some(pose);
        if let Some(p) = &self.preview.run {
            p.set_live_pose(i, pose);
        }
    }
}
