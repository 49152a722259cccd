//! Instruments and contact as boundary conditions (METHOD 3).
//!
//! An instrument is a rigid spatula (a thin blade with rounded edges and a rounded tip: a
//! parry round cuboid) moved by a [`InstrumentMotion`]. Each step, with the instrument at its
//! pose for the end of the step, every tissue surface node that touches or penetrates it
//! becomes a contact node: it is projected onto the instrument's surface, remembered in the
//! instrument's frame, and from then on moved with the instrument (its displacement is known,
//! its force unknown). The force the tissue exerts on the instrument is the sum of the
//! constraint forces on its contact nodes, which is what a haptic device renders.
//!
//! Release: a contact node is let go when its constraint force would pull the tissue towards
//! the instrument (adhesion), which is also what happens when the instrument moves away. A
//! released node is only captured again if it penetrates the instrument again, so nodes do not
//! chatter between steps.

use parry3d_f64::math::{Pose, Rot3, Vec3};
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::{Cuboid, RoundCuboid, RoundShape};
use serde::{Deserialize, Serialize};

use crate::constraints::{ConstraintGroup, Motion};

/// A rigid pose: position (metres) and orientation (unit quaternion `w, x, y, z`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct InstrumentPose {
    /// Position of the instrument's origin (the blade's centre), metres.
    pub position_m: [f64; 3],
    /// Orientation, unit quaternion `[w, x, y, z]`.
    pub orientation: [f64; 4],
}

impl InstrumentPose {
    /// A pose at `position_m` with the blade's length along `length_axis`, its thickness along
    /// `thickness_axis` (both unit vectors, orthogonal).
    pub fn aligned(position_m: [f64; 3], length_axis: [f64; 3], thickness_axis: [f64; 3]) -> Self {
        let x = Vec3::from_array(length_axis).normalize();
        let z = Vec3::from_array(thickness_axis).normalize();
        let y = z.cross(x);
        let q = Rot3::from_mat3(&parry3d_f64::math::Mat3::from_cols(x, y, z));
        Self { position_m, orientation: [q.w, q.x, q.y, q.z] }
    }

    fn to_parry(self) -> Pose {
        let [w, x, y, z] = self.orientation;
        Pose::from_parts(Vec3::from_array(self.position_m), Rot3::from_xyzw(x, y, z, w).normalize())
    }

    fn from_parry(p: &Pose) -> Self {
        let q = p.rotation;
        Self { position_m: p.translation.to_array(), orientation: [q.w, q.x, q.y, q.z] }
    }
}

/// A pose keyframe.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Keyframe {
    /// Time, seconds.
    pub time_s: f64,
    /// Pose at that time.
    pub pose: InstrumentPose,
}

/// A source of poses driven from outside (a haptic device, the editor's mouse).
pub trait PoseSource: Send {
    /// The pose at time `time_s`.
    fn pose(&mut self, time_s: f64) -> InstrumentPose;
}

/// How an instrument moves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InstrumentMotion {
    /// Piecewise-linear position and spherical-linear orientation between keyframes (held
    /// before the first and after the last).
    Keyframes(Vec<Keyframe>),
    /// Constant linear and angular velocity from a start pose.
    Velocity {
        /// Pose at time zero.
        start: InstrumentPose,
        /// Linear velocity, m/s.
        velocity_m_per_s: [f64; 3],
        /// Angular velocity about the instrument's origin, rad/s (world frame).
        angular_velocity_rad_per_s: [f64; 3],
    },
    /// Rotation about a fixed pivot at a constant rate (spatula tips opening apart).
    Pivot {
        /// Pose at time zero.
        start: InstrumentPose,
        /// The pivot point, metres.
        pivot_m: [f64; 3],
        /// Rotation axis (normalised on use).
        axis: [f64; 3],
        /// Rate, rad/s.
        rate_rad_per_s: f64,
    },
    /// The pose is set from outside each step ([`Instrument::set_live_pose`]).
    Live(InstrumentPose),
}

impl InstrumentMotion {
    /// The pose at time `t_s`.
    pub fn pose(&self, t_s: f64) -> InstrumentPose {
        match self {
            InstrumentMotion::Keyframes(k) => {
                let Some(first) = k.first() else {
                    return InstrumentPose { position_m: [0.0; 3], orientation: [1.0, 0.0, 0.0, 0.0] };
                };
                if t_s <= first.time_s {
                    return first.pose;
                }
                for w in k.windows(2) {
                    let (a, b) = (&w[0], &w[1]);
                    if t_s <= b.time_s {
                        let s = if b.time_s > a.time_s { (t_s - a.time_s) / (b.time_s - a.time_s) } else { 1.0 };
                        let (pa, pb) = (a.pose.to_parry(), b.pose.to_parry());
                        let t = pa.translation.lerp(pb.translation, s);
                        let r = pa.rotation.slerp(pb.rotation, s);
                        return InstrumentPose::from_parry(&Pose::from_parts(t, r));
                    }
                }
                k[k.len() - 1].pose
            }
            InstrumentMotion::Velocity { start, velocity_m_per_s, angular_velocity_rad_per_s } => {
                let p = start.to_parry();
                let w = Vec3::from_array(*angular_velocity_rad_per_s) * t_s;
                let r = Rot3::from_scaled_axis(w) * p.rotation;
                let t = p.translation + Vec3::from_array(*velocity_m_per_s) * t_s;
                InstrumentPose::from_parry(&Pose::from_parts(t, r.normalize()))
            }
            InstrumentMotion::Pivot { start, pivot_m, axis, rate_rad_per_s } => {
                let p = start.to_parry();
                let c = Vec3::from_array(*pivot_m);
                let q = Rot3::from_axis_angle(Vec3::from_array(*axis).normalize(), rate_rad_per_s * t_s);
                let t = c + q * (p.translation - c);
                InstrumentPose::from_parry(&Pose::from_parts(t, (q * p.rotation).normalize()))
            }
            InstrumentMotion::Live(p) => *p,
        }
    }
}

/// A rigid spatula: a blade of the given length (local x), width (local y) and thickness
/// (local z), its edges and tip rounded with radius `thickness / 2`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Instrument {
    /// Name used for its constraint group and in reports.
    pub name: String,
    /// Blade length, metres.
    pub length_m: f64,
    /// Blade width, metres.
    pub width_m: f64,
    /// Blade thickness, metres.
    pub thickness_m: f64,
    /// Motion.
    pub motion: InstrumentMotion,
}

impl Instrument {
    /// The parry shape in the instrument's frame.
    pub fn shape(&self) -> RoundCuboid {
        let r = 0.5 * self.thickness_m;
        let half = Vec3::new((0.5 * self.length_m - r).max(0.0), (0.5 * self.width_m - r).max(0.0), 0.0);
        RoundShape { inner_shape: Cuboid::new(half), border_radius: r }
    }

    /// Whether the point `p_m` is inside the blade at time `t_s` (the editor warns when an
    /// instrument starts inside the tissue).
    pub fn contains(&self, t_s: f64, p_m: [f64; 3]) -> bool {
        self.shape().contains_point(&self.motion.pose(t_s).to_parry(), Vec3::from_array(p_m))
    }

    /// The blade's 8 box corners at time `t_s` (drawing; the rounding is not drawn).
    pub fn corners(&self, t_s: f64) -> [[f64; 3]; 8] {
        let pose = self.motion.pose(t_s).to_parry();
        let h = Vec3::new(0.5 * self.length_m, 0.5 * self.width_m, 0.5 * self.thickness_m);
        std::array::from_fn(|i| {
            let s = Vec3::new(
                if i & 1 == 0 { -h.x } else { h.x },
                if i & 2 == 0 { -h.y } else { h.y },
                if i & 4 == 0 { -h.z } else { h.z },
            );
            (pose * s).to_array()
        })
    }

    /// Sets the pose of a live-driven instrument (ignored for scripted motions).
    pub fn set_live_pose(&mut self, pose: InstrumentPose) {
        if let InstrumentMotion::Live(p) = &mut self.motion {
            *p = pose;
        }
    }
}

/// A contact node: the node and where it sits in the instrument's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Attached {
    node: u32,
    local: Vec3,
    /// Outward normal of the instrument at the attachment, instrument frame.
    normal: Vec3,
}

/// Counts of what contact did in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ContactCounts {
    /// Contact nodes held after the update.
    pub contact_nodes: usize,
    /// Nodes captured this step.
    pub captured: usize,
    /// Nodes released this step.
    pub released: usize,
}

/// The contact stage of a scene: its instruments and their contact nodes.
#[derive(Clone, Debug, Default)]
pub struct ContactStage {
    /// The instruments.
    pub instruments: Vec<Instrument>,
    attached: Vec<Vec<Attached>>,
    /// The tissue's surface nodes (where contact is tested); refreshed when elements are removed.
    pub surface_nodes: Vec<u32>,
    /// Nodes other groups already constrain (fixed base): never captured.
    pub excluded: Vec<bool>,
}

impl ContactStage {
    /// A contact stage for `instruments` on a tissue with the given surface nodes.
    pub fn new(instruments: Vec<Instrument>, surface_nodes: Vec<u32>, num_nodes: usize) -> Self {
        let attached = vec![Vec::new(); instruments.len()];
        Self { instruments, attached, surface_nodes, excluded: vec![false; num_nodes] }
    }

    /// The contact nodes of instrument `i`.
    pub fn contact_nodes(&self, i: usize) -> Vec<u32> {
        self.attached[i].iter().map(|a| a.node).collect()
    }

    /// Updates the contact nodes for a step ending at `t_end_s` and returns one constraint
    /// group per instrument (named after it, with explicit per-node targets), to be placed in
    /// the simulator's groups.
    ///
    /// `x` is the current positions (flat); `node_force(node)` is the force the tissue exerted
    /// on the instrument at that node in the last step (zero for new nodes). First release: a
    /// node whose force has a component along the instrument's outward normal (the instrument
    /// was pulling the tissue) is let go. Then capture: a free surface node inside or on the
    /// instrument at its new pose becomes a contact node, projected onto the surface.
    pub fn update(
        &mut self,
        t_end_s: f64,
        x: &[f64],
        node_force: impl Fn(u32) -> [f64; 3],
    ) -> (Vec<ConstraintGroup>, ContactCounts) {
        let mut counts = ContactCounts::default();
        let mut taken = std::collections::HashSet::new();
        for (i, inst) in self.instruments.iter().enumerate() {
            let pose = inst.motion.pose(t_end_s).to_parry();
            let rot = pose.rotation;
            let att = &mut self.attached[i];
            let before = att.len();
            att.retain(|a| {
                let f = Vec3::from_array(node_force(a.node));
                let n = rot * a.normal;
                // The tissue pushes the instrument along -n; a pull has f . n > 0.
                f.dot(n) <= 1e-12 * (1.0 + f.length())
            });
            counts.released += before - att.len();
            for a in att.iter() {
                taken.insert(a.node);
            }
        }
        for (i, inst) in self.instruments.iter().enumerate() {
            let shape = inst.shape();
            let pose = inst.motion.pose(t_end_s).to_parry();
            let reach = 0.5 * inst.length_m.max(inst.width_m) + inst.thickness_m;
            for &node in &self.surface_nodes {
                if self.excluded[node as usize] || taken.contains(&node) {
                    continue;
                }
                let k = 3 * node as usize;
                let p = Vec3::new(x[k], x[k + 1], x[k + 2]);
                if (p - pose.translation).length() > reach {
                    continue;
                }
                let local = pose.inverse_transform_point(p);
                let proj = shape.project_local_point(local, true);
                let inside = proj.is_inside || (proj.point - local).length() <= 1e-12;
                if !inside {
                    continue;
                }
                // On the surface: the nearest surface point (for a solid query inside the shape
                // parry returns the point itself; project onto the boundary instead).
                let surface = if proj.is_inside { shape.project_local_point(local, false).point } else { proj.point };
                let inner = shape.inner_shape.project_local_point(surface, true).point;
                let mut normal = surface - inner;
                if normal.length() < 1e-15 {
                    normal = Vec3::Z;
                }
                self.attached[i].push(Attached { node, local: surface, normal: normal.normalize() });
                taken.insert(node);
                counts.captured += 1;
            }
        }
        let groups = self
            .instruments
            .iter()
            .zip(&self.attached)
            .map(|(inst, att)| {
                let pose = inst.motion.pose(t_end_s).to_parry();
                let mut g =
                    ConstraintGroup::new(inst.name.clone(), att.iter().map(|a| a.node).collect(), Motion::Fixed);
                g.targets_m = att.iter().map(|a| pose.transform_point(a.local).to_array()).collect();
                g.torque_point_m = pose.translation.to_array();
                g
            })
            .collect();
        counts.contact_nodes = self.attached.iter().map(Vec::len).sum();
        (groups, counts)
    }
}

/// Nodes on the boundary of the active tetrahedra (faces used by exactly one active element).
pub fn surface_nodes(num_nodes: usize, tets: &[[u32; 4]], active: &[f64]) -> Vec<u32> {
    let mut faces: std::collections::HashMap<[u32; 3], u32> = std::collections::HashMap::new();
    for (t, nodes) in tets.iter().enumerate() {
        if active[t] == 0.0 {
            continue;
        }
        for skip in 0..4 {
            let mut f = [0u32; 3];
            let mut k = 0;
            for (j, &n) in nodes.iter().enumerate() {
                if j != skip {
                    f[k] = n;
                    k += 1;
                }
            }
            f.sort_unstable();
            *faces.entry(f).or_insert(0) += 1;
        }
    }
    let mut on = vec![false; num_nodes];
    for (f, c) in faces {
        if c == 1 {
            for n in f {
                on[n as usize] = true;
            }
        }
    }
    (0..num_nodes as u32).filter(|&n| on[n as usize]).collect()
}
