//! Boundary conditions: groups of nodes whose displacement is known (fixed, or moved by a
//! prescribed motion). An instrument or a fixed base is one group; its reaction force is the
//! sum of the constraint forces on its nodes.

use serde::{Deserialize, Serialize};

/// How a group's nodes move, as a function of time from the start of the simulation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum Motion {
    /// Held at the rest position.
    Fixed,
    /// Translated at a constant velocity (m/s) from the rest position.
    Translate {
        /// Velocity, m/s.
        velocity_m_per_s: [f64; 3],
    },
    /// Rotated about an axis through `centre_m` at a constant rate.
    Rotate {
        /// A point on the axis, metres.
        centre_m: [f64; 3],
        /// Axis direction (normalised on use).
        axis: [f64; 3],
        /// Angular rate, rad/s (right-hand rule about `axis`).
        rate_rad_per_s: f64,
    },
}

impl Motion {
    /// Position at time `t_s` of a node whose rest position is `p`.
    pub fn position(&self, p: [f64; 3], t_s: f64) -> [f64; 3] {
        match *self {
            Motion::Fixed => p,
            Motion::Translate { velocity_m_per_s: v } => [p[0] + v[0] * t_s, p[1] + v[1] * t_s, p[2] + v[2] * t_s],
            Motion::Rotate { centre_m: c, axis, rate_rad_per_s } => {
                let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
                let k = nalgebra::Vector3::new(axis[0] / n, axis[1] / n, axis[2] / n);
                let rot = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_unchecked(k), rate_rad_per_s * t_s);
                let d = rot * nalgebra::Vector3::new(p[0] - c[0], p[1] - c[1], p[2] - c[2]);
                [c[0] + d.x, c[1] + d.y, c[2] + d.z]
            }
        }
    }
}

/// A node held against a plane by a stiff spring along the plane's normal and free along the
/// plane (a sliding contact node): the normal displacement is held up to `force / stiffness`,
/// the tangential one is free. The spring goes into the step's matrix (implicit), so a stiff
/// spring is stable.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SlidingNode {
    /// The node.
    pub node: u32,
    /// A point of the plane (the node's place on the instrument's surface), metres.
    pub anchor_m: [f64; 3],
    /// The plane's unit normal.
    pub normal: [f64; 3],
    /// Spring stiffness along the normal, N/m.
    pub stiffness_n_per_m: f64,
    /// A force on the node along the plane for the step (kinetic friction), newtons.
    pub friction_n: [f64; 3],
}

impl SlidingNode {
    /// The force the tissue exerts on the plane's owner at node position `x`:
    /// `k n (n . (x - anchor)) - friction`.
    pub fn force_on_support(&self, x: [f64; 3]) -> [f64; 3] {
        let (n, a) = (self.normal, self.anchor_m);
        let gap = n[0] * (x[0] - a[0]) + n[1] * (x[1] - a[1]) + n[2] * (x[2] - a[2]);
        std::array::from_fn(|k| self.stiffness_n_per_m * gap * n[k] - self.friction_n[k])
    }
}

/// A named group of nodes with prescribed displacement on some axes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ConstraintGroup {
    /// Name shown in reports ("base", "plate", "spatula-left").
    pub name: String,
    /// The nodes.
    pub nodes: Vec<u32>,
    /// Which axes are prescribed (all three for a fixed base or an instrument; one for a
    /// roller support).
    pub axes: [bool; 3],
    /// How the prescribed axes move.
    pub motion: Motion,
    /// Point about which the reaction torque is reported, metres.
    pub torque_point_m: [f64; 3],
    /// Explicit target position of each node (same order as `nodes`), metres; when not empty
    /// it replaces `motion` (contact nodes moved with an instrument).
    #[serde(default)]
    pub targets_m: Vec<[f64; 3]>,
    /// Nodes held against a plane and free along it (sliding contact nodes of the instrument
    /// this group is); not in `nodes`. Their forces count in the group's reaction.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sliding: Vec<SlidingNode>,
}

impl ConstraintGroup {
    /// Target position at time `t_s` of the group's `k`-th node, whose rest position is `rest`.
    pub fn target(&self, k: usize, rest: [f64; 3], t_s: f64) -> [f64; 3] {
        match self.targets_m.get(k) {
            Some(t) => *t,
            None => self.motion.position(rest, t_s),
        }
    }

    /// A group with all three axes prescribed and torque reported about the origin.
    pub fn new(name: impl Into<String>, nodes: Vec<u32>, motion: Motion) -> Self {
        Self {
            name: name.into(),
            nodes,
            axes: [true; 3],
            motion,
            torque_point_m: [0.0; 3],
            targets_m: Vec::new(),
            sliding: Vec::new(),
        }
    }

    /// The same group with only the given axes prescribed.
    pub fn with_axes(mut self, axes: [bool; 3]) -> Self {
        self.axes = axes;
        self
    }
}

/// Reaction of one group: the force and torque the tissue exerts on it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct GroupReaction {
    /// Group name.
    pub name: String,
    /// Force the tissue exerts on the group, newtons.
    pub force_n: [f64; 3],
    /// Torque of that force about the group's torque point, N m.
    pub torque_n_m: [f64; 3],
}

impl GroupReaction {
    /// Adds the force `f_n` the tissue exerts along axis `k` on a node at `position_m`: to the
    /// force, and `(position - torque_point) x f` to the torque.
    pub fn add_dof_force(&mut self, k: usize, f_n: f64, position_m: [f64; 3], torque_point_m: [f64; 3]) {
        self.force_n[k] += f_n;
        let arm =
            [position_m[0] - torque_point_m[0], position_m[1] - torque_point_m[1], position_m[2] - torque_point_m[2]];
        let mut fv = [0.0; 3];
        fv[k] = f_n;
        let t = crate::mesh::cross(arm, fv);
        for j in 0..3 {
            self.torque_n_m[j] += t[j];
        }
    }
}

/// One zeroed reaction per group, named after it.
pub fn empty_reactions(groups: &[ConstraintGroup]) -> Vec<GroupReaction> {
    groups.iter().map(|g| GroupReaction { name: g.name.clone(), ..Default::default() }).collect()
}

/// A constraint group names a node that does not exist.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("constraint group '{group}': node {node} out of range (mesh has {nodes} nodes)")]
pub struct GroupNodeError {
    /// The group.
    pub group: String,
    /// The node.
    pub node: u32,
    /// Node count.
    pub nodes: usize,
}

/// Checks that every group names nodes of a mesh with `num_nodes` nodes.
pub fn check_group_nodes(groups: &[ConstraintGroup], num_nodes: usize) -> Result<(), GroupNodeError> {
    for g in groups {
        if let Some(node) =
            g.nodes.iter().copied().chain(g.sliding.iter().map(|s| s.node)).find(|&k| k as usize >= num_nodes)
        {
            return Err(GroupNodeError { group: g.name.clone(), node, nodes: num_nodes });
        }
    }
    Ok(())
}

/// The DOFs a list of groups prescribes at one time, with the group that owns each and its
/// target position, and the groups' sliding nodes: what both backends mark before a step. A
/// DOF named by several groups follows the last. Buffers are allocated once and reused (the
/// per-node sliding index with the first sliding node); marking costs the prescribed DOFs and
/// sliding nodes of this and the last call, not the mesh.
#[derive(Clone, Debug, Default)]
pub struct DofMarks {
    /// Per DOF: prescribed.
    pub fixed: Vec<bool>,
    /// Per DOF: the owning group's index (meaningful where `fixed`).
    pub owner: Vec<u32>,
    /// Per DOF: target position, metres (meaningful where `fixed`).
    pub target_m: Vec<f64>,
    /// The prescribed DOFs, ascending.
    pub list: Vec<u32>,
    /// The groups' sliding nodes, each with its owning group's index, in group order.
    pub sliding: Vec<(u32, SlidingNode)>,
    /// Per node: its index in `sliding` (`u32::MAX`: none); empty until a node slides.
    slide_index: Vec<u32>,
    /// Two entries of `sliding` (their indices) that name the same node, when some do: the
    /// node is held against two planes (the contact stage gives a node one instrument; groups
    /// set by hand may not).
    pub repeated_slide: Option<(usize, usize)>,
}

impl DofMarks {
    /// Empty marks for `num_nodes` nodes.
    pub fn new(num_nodes: usize) -> Self {
        Self {
            fixed: vec![false; 3 * num_nodes],
            owner: vec![0; 3 * num_nodes],
            target_m: vec![0.0; 3 * num_nodes],
            list: Vec::new(),
            sliding: Vec::new(),
            slide_index: Vec::new(),
            repeated_slide: None,
        }
    }

    /// Whether `node` slides in the last marking.
    pub fn is_sliding(&self, node: usize) -> bool {
        self.slide_index.get(node).is_some_and(|&i| i != u32::MAX)
    }

    /// Marks the DOFs `groups` prescribe at time `t_s` (`rest` gives each node's rest position)
    /// and their targets, replacing the last marking.
    pub fn mark(&mut self, groups: &[ConstraintGroup], rest: &[[f64; 3]], t_s: f64) {
        for &d in &self.list {
            self.fixed[d as usize] = false;
        }
        self.list.clear();
        for (gi, g) in groups.iter().enumerate() {
            for (j, &n) in g.nodes.iter().enumerate() {
                let target = g.target(j, rest[n as usize], t_s);
                for k in 0..3 {
                    if !g.axes[k] {
                        continue;
                    }
                    let d = 3 * n as usize + k;
                    if !self.fixed[d] {
                        self.fixed[d] = true;
                        self.list.push(d as u32);
                    }
                    self.owner[d] = gi as u32;
                    self.target_m[d] = target[k];
                }
            }
        }
        self.list.sort_unstable();
        for (_, s) in &self.sliding {
            self.slide_index[s.node as usize] = u32::MAX;
        }
        self.sliding.clear();
        for (gi, g) in groups.iter().enumerate() {
            self.sliding.extend(g.sliding.iter().map(|s| (gi as u32, *s)));
        }
        if !self.sliding.is_empty() && self.slide_index.is_empty() {
            self.slide_index = vec![u32::MAX; self.fixed.len() / 3];
        }
        self.repeated_slide = None;
        for (i, (_, s)) in self.sliding.iter().enumerate() {
            let before = std::mem::replace(&mut self.slide_index[s.node as usize], i as u32);
            if before != u32::MAX && self.repeated_slide.is_none() {
                self.repeated_slide = Some((before as usize, i));
            }
        }
    }

    /// The first node with some but not all of its axes prescribed.
    pub fn partial_node(&self) -> Option<usize> {
        self.list.iter().map(|&d| d as usize / 3).find(|&n| !(0..3).all(|k| self.fixed[3 * n + k]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marks_follow_the_last_group_and_are_cleared_between_calls() {
        let rest = vec![[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]];
        let a = ConstraintGroup::new("a", vec![0, 1], Motion::Fixed);
        let b = ConstraintGroup::new("b", vec![1], Motion::Translate { velocity_m_per_s: [1.0, 0.0, 0.0] })
            .with_axes([true, false, false]);
        let mut m = DofMarks::new(3);
        m.mark(&[a.clone(), b], &rest, 2.0);
        assert_eq!(m.list, vec![0, 1, 2, 3, 4, 5]);
        assert_eq!((m.owner[3], m.target_m[3]), (1, 3.0));
        assert_eq!((m.owner[4], m.target_m[4]), (0, 0.0));
        assert_eq!(m.partial_node(), None);
        let roller = ConstraintGroup::new("r", vec![2], Motion::Fixed).with_axes([false, true, false]);
        m.mark(&[roller], &rest, 0.0);
        assert_eq!(m.list, vec![7]);
        assert!(!m.fixed[0] && m.fixed[7]);
        assert_eq!(m.partial_node(), Some(2));
    }

    #[test]
    fn reactions_sum_force_and_torque_and_out_of_range_nodes_are_named() {
        let mut r = GroupReaction::default();
        r.add_dof_force(0, 2.0, [0.0, 1.0, 0.0], [0.0; 3]);
        assert_eq!(r.force_n, [2.0, 0.0, 0.0]);
        assert_eq!(r.torque_n_m, [0.0, 0.0, -2.0]);
        let g = ConstraintGroup::new("base", vec![0, 9], Motion::Fixed);
        let e = check_group_nodes(&[g], 4).expect_err("node 9");
        assert_eq!(e.node, 9);
        assert!(e.to_string().contains("'base'"), "{e}");
    }
}
