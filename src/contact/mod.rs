//! Instruments and contact as boundary conditions (METHOD 3).
//!
//! An instrument is a rigid spatula (a thin blade with rounded edges and a rounded tip: a
//! parry round cuboid) moved by a [`InstrumentMotion`]. Each step, with the instrument at its
//! pose for the end of the step, every tissue surface node that the blade reached during the
//! step becomes a contact node: it is placed on the blade's surface where it met the blade,
//! remembered in the instrument's frame, and from then on moved with the instrument (its
//! displacement is known, its force unknown). The force the tissue exerts on the instrument is
//! the sum of the constraint forces on its contact nodes, which is what a haptic device renders.
//! [`ContactStage`] (in `stage.rs`) holds the contact nodes and updates them.
//!
//! - Capture: a node is reached when it is inside the blade at the step's end pose, or when the
//!   blade passed over it during the step (the node's path in the blade's frame, from the start
//!   pose to the end pose, crosses the blade), so a blade thinner than the node spacing cannot
//!   pass through the tissue. The candidates are the nodes within the blade's bounding sphere of
//!   that path (the sphere reaches the rounded corners).
//! - Release, with hysteresis: a contact node is let go when its constraint force pulls the
//!   instrument (adhesion) by more than [`RELEASE_PULL_FRACTION`] of the mean push of that
//!   instrument's contact nodes, which is what happens when the instrument moves away. A node
//!   released in an update is not captured again in the same update; it is captured again only
//!   when the blade reaches it again.
//! - Slip ([`Friction`]): the paper's contact nodes stick to the blade (all three axes held).
//!   Here an instrument's contact nodes stick, slide freely (the default), or stick until their
//!   tangential force exceeds a Coulomb limit. A sliding node is a
//!   [`crate::constraints::SlidingNode`]: held on the blade's tangent plane by a stiff spring
//!   ([`SLIDE_PENALTY`] times its own stiffness) in the step's matrix, free along it, and
//!   re-anchored on the blade's surface where it is at each update.

use parry3d_f64::math::{Pose, Rot3, Vec3};
use parry3d_f64::shape::{Cuboid, RoundCuboid, RoundShape};
use serde::{Deserialize, Serialize};

/// A rigid pose: position (metres) and orientation (unit quaternion `w, x, y, z`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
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
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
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

mod blade;
mod broad;
mod stage;

pub use broad::{BroadSphere, ContactQuery, GatheredPositions, NodePositions};
pub use stage::{ContactCounts, ContactStage, InstrumentCounts, RELEASE_PULL_FRACTION, SLIDE_PENALTY};

/// How contact nodes move along the blade's surface.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Friction {
    /// Contact nodes stay where they touched the blade (the paper's model: "the contact nodes
    /// move together with the instrument"); the blade drags the tissue along itself.
    Sticking,
    /// Contact nodes slide along the blade: only the normal force is held (wet brain on a
    /// polished spatula). The default.
    #[default]
    Frictionless,
    /// Coulomb friction with this coefficient: a node slides where its tangential force exceeds
    /// the coefficient times its normal push.
    Coulomb(f64),
}

/// A rigid spatula: a blade of the given length (local x), width (local y) and thickness
/// (local z), its edges and tip rounded with radius `thickness / 2`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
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
    /// Tangential behaviour of its contact nodes (absent in packages written before it
    /// existed: frictionless).
    #[serde(default)]
    pub friction: Friction,
}

impl Instrument {
    /// The parry shape in the instrument's frame.
    pub fn shape(&self) -> RoundCuboid {
        let r = 0.5 * self.thickness_m;
        let half = Vec3::new((0.5 * self.length_m - r).max(0.0), (0.5 * self.width_m - r).max(0.0), 0.0);
        RoundShape { inner_shape: Cuboid::new(half), border_radius: r }
    }

    /// Radius of the blade's bounding sphere about its centre, metres: the rounded corners'
    /// reach, `sqrt((L/2 - r)^2 + (W/2 - r)^2) + r` with `r = thickness / 2`.
    pub fn reach_m(&self) -> f64 {
        let shape = self.shape();
        shape.inner_shape.half_extents.length() + shape.border_radius
    }

    /// Whether the point `p_m` is inside the blade at time `t_s` (the editor warns when an
    /// instrument starts inside the tissue).
    pub fn contains(&self, t_s: f64, p_m: [f64; 3]) -> bool {
        let local = self.motion.pose(t_s).to_parry().inverse_transform_point(Vec3::from_array(p_m));
        blade::contains(&self.shape(), local)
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

/// Nodes on the boundary of the active tetrahedra (faces used by exactly one active element).
pub fn surface_nodes(num_nodes: usize, tets: &[[u32; 4]], active: &[f64]) -> Vec<u32> {
    FaceNeighbours::new(tets).surface_nodes(num_nodes, tets, active)
}

/// For each tetrahedron and each of its faces (face `k` is opposite node `k`), the tetrahedron
/// on the other side, if any: built once (a sort of the faces), so that the surface of the
/// active elements after a removal is one pass over them with no hashing (the blunt
/// dissection's 19,600 elements: a surface refresh at each removal took 3-8 ms through a hash
/// map of the faces).
#[derive(Clone, Debug)]
pub struct FaceNeighbours {
    across: Vec<[u32; 4]>,
}

impl FaceNeighbours {
    /// No neighbour across a face.
    const NONE: u32 = u32::MAX;

    /// The face neighbours of `tets` (a face shared by more than two, in a mesh that is not a
    /// manifold, pairs its first two and leaves the rest on the boundary).
    pub fn new(tets: &[[u32; 4]]) -> Self {
        let mut faces: Vec<([u32; 3], u32)> = Vec::with_capacity(4 * tets.len());
        for (t, nodes) in tets.iter().enumerate() {
            for k in 0..4 {
                let mut f = [0u32; 3];
                for (slot, j) in (0..4).filter(|&j| j != k).enumerate() {
                    f[slot] = nodes[j];
                }
                f.sort_unstable();
                faces.push((f, (4 * t + k) as u32));
            }
        }
        faces.sort_unstable();
        let mut across = vec![[Self::NONE; 4]; tets.len()];
        let mut i = 0;
        while i + 1 < faces.len() {
            if faces[i].0 == faces[i + 1].0 {
                let (a, b) = (faces[i].1, faces[i + 1].1);
                across[a as usize / 4][a as usize % 4] = b / 4;
                across[b as usize / 4][b as usize % 4] = a / 4;
                i += 2;
            } else {
                i += 1;
            }
        }
        Self { across }
    }

    /// Nodes on a face of an active tetrahedron whose neighbour across it is missing or
    /// inactive, ascending.
    pub fn surface_nodes(&self, num_nodes: usize, tets: &[[u32; 4]], active: &[f64]) -> Vec<u32> {
        assert_eq!(self.across.len(), tets.len(), "the neighbours of these tetrahedra");
        let mut on = vec![false; num_nodes];
        for (t, nodes) in tets.iter().enumerate() {
            if active[t] == 0.0 {
                continue;
            }
            for k in 0..4 {
                let n = self.across[t][k];
                if n == Self::NONE || active[n as usize] == 0.0 {
                    for j in (0..4).filter(|&j| j != k) {
                        on[nodes[j] as usize] = true;
                    }
                }
            }
        }
        (0..num_nodes as u32).filter(|&n| on[n as usize]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::{SplitMix64, box_grid};

    /// The faces of the active elements counted in a map: those used once.
    fn counted(num_nodes: usize, tets: &[[u32; 4]], active: &[f64]) -> Vec<u32> {
        let mut faces = std::collections::BTreeMap::<[u32; 3], u32>::new();
        for (_, nodes) in tets.iter().enumerate().filter(|&(t, _)| active[t] != 0.0) {
            for k in 0..4 {
                let mut f: Vec<u32> = (0..4).filter(|&j| j != k).map(|j| nodes[j]).collect();
                f.sort_unstable();
                *faces.entry([f[0], f[1], f[2]]).or_insert(0) += 1;
            }
        }
        let mut on = vec![false; num_nodes];
        for (f, c) in faces {
            if c == 1 {
                f.iter().for_each(|&n| on[n as usize] = true);
            }
        }
        (0..num_nodes as u32).filter(|&n| on[n as usize]).collect()
    }

    #[test]
    fn surface_nodes_are_those_of_faces_used_once() {
        let mesh = box_grid([4, 3, 5], [1.0; 3]);
        let n = mesh.num_nodes();
        let neighbours = FaceNeighbours::new(&mesh.tets);
        let mut rng = SplitMix64(11);
        let all = vec![1.0; mesh.num_tets()];
        let boundary = neighbours.surface_nodes(n, &mesh.tets, &all);
        // All of the box's nodes but its interior ones (2 x 1 x 3 of them).
        assert_eq!(boundary.len(), n - 6);
        assert_eq!(boundary, counted(n, &mesh.tets, &all));
        for fraction in [0.1, 0.5, 0.9] {
            let active: Vec<f64> =
                (0..mesh.num_tets()).map(|_| if rng.next_f64() < fraction { 0.0 } else { 1.0 }).collect();
            assert_eq!(neighbours.surface_nodes(n, &mesh.tets, &active), counted(n, &mesh.tets, &active));
        }
    }
}
