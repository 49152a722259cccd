//! How far tissue gets into the blades: after every step of a built-in contact scene, the
//! deepest a tissue surface node sits inside an instrument (depth below the blade's surface),
//! and the capture/release counts. The blade-corner check of the contact issue.
//!
//! `cargo run --release --example contact_penetration -- [scene] [steps]`: a built-in scene or
//! a scenario source (`.toml`; default brain-retraction, 300 steps).

use fissure::backend::BackendKind;
use fissure::pipeline::ScenePipeline;
use parry3d_f64::math::{Pose, Rot3, Vec3};
use parry3d_f64::query::PointQuery;

fn main() {
    let mut args = std::env::args().skip(1);
    let scene = args.next().unwrap_or_else(|| "brain-retraction".into());
    let steps: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(300);
    let spec = if scene.ends_with(".toml") {
        let tools = fissure_preprocess::scenario::tools();
        fissure::scenario::load_with_tools(std::path::Path::new(&scene), tools).expect("scenario compiles").0
    } else {
        fissure::scenes::built_in(&scene, 1.0).expect("known scene").expect("scene builds")
    };
    let instruments = spec.instruments.clone();
    let surface = fissure::contact::surface_nodes(
        spec.model.num_nodes(),
        &spec.model.mesh.tets,
        &vec![1.0; spec.model.num_tets()],
    );
    let (mut p, _) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    let (mut worst, mut worst_step, mut captured, mut released) = (0.0f64, 0, 0, 0);
    let mut worst_at = Vec3::ZERO;
    for _ in 0..steps {
        let r = p.step().expect("step");
        captured += r.contact.captured;
        released += r.contact.released;
        let t = p.time_s();
        let x = p.positions().expect("positions");
        for inst in &instruments {
            let pose = inst.motion.pose(t);
            let [w, qx, qy, qz] = pose.orientation;
            let pose = Pose::from_parts(Vec3::from_array(pose.position_m), Rot3::from_xyzw(qx, qy, qz, w).normalize());
            let shape = inst.shape();
            for &n in &surface {
                let k = 3 * n as usize;
                let local = pose.inverse_transform_point(Vec3::new(x[k], x[k + 1], x[k + 2]));
                let proj = shape.project_local_point(local, false);
                if proj.is_inside {
                    let depth = (proj.point - local).length();
                    if depth > worst {
                        (worst, worst_step, worst_at) = (depth, r.step.step, local);
                    }
                }
            }
        }
    }
    println!(
        "{scene}, {steps} steps: deepest surface node inside a blade {:.4} mm (step {worst_step}, at ({:.2}, {:.2}, {:.2}) mm in the blade's frame); {captured} captures, {released} releases",
        worst * 1e3,
        worst_at.x * 1e3,
        worst_at.y * 1e3,
        worst_at.z * 1e3
    );
}
