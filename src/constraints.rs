//! Boundary conditions: groups of nodes whose displacement is known (fixed, or moved by a
//! prescribed motion). An instrument or a fixed base is one group; its reaction force is the
//! sum of the constraint forces on its nodes.

use serde::{Deserialize, Serialize};

/// How a group's nodes move, as a function of time from the start of the simulation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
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

/// A named group of nodes with prescribed displacement on some axes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
        Self { name: name.into(), nodes, axes: [true; 3], motion, torque_point_m: [0.0; 3], targets_m: Vec::new() }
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
