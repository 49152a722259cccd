//! The contact update's broad phase as a query a backend can answer where the positions live:
//! which nodes' positions the update needs ([`ContactQuery`]), and those positions
//! ([`GatheredPositions`]). On the GPU this replaces the download of every position per step
//! by the download of the nodes near the instruments.
//!
//! The update ([`super::ContactStage::update`]) tests a free surface node for capture only when
//! its path over the step, in the blade's frame, comes within the blade's bounding radius
//! `rho` ([`super::Instrument::reach_m`]) of the blade's centre: the chord `l0 l1` (the node
//! at the step's start and end poses) or the node's own path `lp l0` since the last update.
//! Each is implied by a world-frame sphere about the blade's centre `c0` at the start pose:
//!
//! - chord: `l1 - l0 = (R1^T - R0^T)(x - c0) - R1^T (c1 - c0)`, and `|R1 - R0| <= theta`, the
//!   angle between the two orientations; a chord within `rho` of the origin has `|l0| <= rho +
//!   |l1 - l0|`, so `|x - c0| <= (rho + |c1 - c0|) / (1 - theta)`;
//! - own path: in the same way, `|x - c0| <= (rho + |c0 - cp| + |x - x_last|) / (1 - theta_p)`,
//!   with `cp`, `theta_p` the blade's centre and turn since the last update's start pose.
//!
//! A node outside both spheres of every instrument cannot pass the update's own test, so a
//! backend that returns at least the nodes inside them (it may return more) changes nothing.
//! A turn of half a radian or more in one step gives an unbounded sphere (every surface node).

use parry3d_f64::math::{Pose, Vec3};

/// A turn per step from which the spheres are unbounded (the bound's `1 / (1 - theta)` grows).
const MAX_TURN_RAD: f64 = 0.5;

/// One instrument's spheres of [`ContactQuery`], about the blade's centre at the step's start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BroadSphere {
    /// The blade's centre at the step's start pose, metres.
    pub centre_m: [f64; 3],
    /// Radius for the blade's sweep over the step, metres (infinite for a large turn).
    pub sweep_radius_m: f64,
    /// The own-path sphere's radius is `(path_base_m + |x - x_last|) * path_factor`; `None`
    /// before the first update (no own path is tested then).
    pub path: Option<(f64, f64)>,
}

impl BroadSphere {
    /// The spheres of a blade of bounding radius `reach_m` moving from `start` to `end` over the
    /// step, whose last update started at `last` (when there was one).
    pub fn new(reach_m: f64, start: &Pose, end: &Pose, last: Option<&Pose>) -> Self {
        let bound = |moved: f64, turn: f64| {
            if turn >= MAX_TURN_RAD { f64::INFINITY } else { (reach_m + moved) / (1.0 - turn) }
        };
        let c0 = start.translation;
        let turn = |a: &Pose, b: &Pose| a.rotation.angle_between(b.rotation);
        Self {
            centre_m: c0.to_array(),
            sweep_radius_m: bound((end.translation - c0).length(), turn(start, end)),
            path: last.map(|p| {
                let t = turn(p, start);
                if t >= MAX_TURN_RAD {
                    (f64::INFINITY, 1.0)
                } else {
                    (reach_m + (c0 - p.translation).length(), 1.0 / (1.0 - t))
                }
            }),
        }
    }

    /// Whether a node at `x` that was at `x_last` at the last update may pass the update's test.
    pub fn may_reach(&self, x: [f64; 3], x_last: [f64; 3]) -> bool {
        let (x, xl) = (Vec3::from_array(x), Vec3::from_array(x_last));
        let d = (x - Vec3::from_array(self.centre_m)).length();
        d <= self.sweep_radius_m || self.path.is_some_and(|(base, factor)| d <= (base + (x - xl).length()) * factor)
    }
}

/// What a contact update needs to know of the positions.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ContactQuery<'a> {
    /// The free-surface nodes to test against the spheres (ascending).
    pub surface: &'a [u32],
    /// Nodes whose positions are needed whatever the spheres say: the contact nodes held, and
    /// the nodes with no element left (ascending, no repeats).
    pub always: Vec<u32>,
    /// One entry per instrument.
    pub spheres: Vec<BroadSphere>,
    /// Whether the positions now become the next query's `last`: the contact update's query
    /// does; a look between two updates (the haptics proxy's) does not.
    pub advance: bool,
}

/// A backend's answer to a [`ContactQuery`]: positions of some nodes, metres.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GatheredPositions {
    /// The surface nodes inside some sphere (ascending; a superset of those that can be
    /// captured).
    pub candidates: Vec<u32>,
    /// Every node gathered (the candidates and the `always` nodes), ascending, no repeats.
    pub nodes: Vec<u32>,
    /// Their positions now.
    pub now: Vec<[f64; 3]>,
    /// Their positions at the last query (the last update); meaningless before the first.
    pub last: Vec<[f64; 3]>,
}

impl GatheredPositions {
    fn index(&self, node: u32) -> usize {
        self.nodes.binary_search(&node).unwrap_or_else(|_| panic!("node {node} was not gathered"))
    }

    /// Where gathered `node` was at the last query.
    pub fn last_of(&self, node: u32) -> [f64; 3] {
        self.last[self.index(node)]
    }
}

/// The positions a contact update reads: all of them (the CPU), or those a backend gathered.
#[derive(Clone, Copy, Debug)]
pub enum NodePositions<'a> {
    /// Every position, flat (3 per node).
    All(&'a [f64]),
    /// The gathered ones; reading another node is a bug (it panics).
    Gathered(&'a GatheredPositions),
}

impl NodePositions<'_> {
    /// Where `node` is now.
    pub fn at(&self, node: u32) -> [f64; 3] {
        match self {
            NodePositions::All(x) => {
                let n = 3 * node as usize;
                [x[n], x[n + 1], x[n + 2]]
            }
            NodePositions::Gathered(g) => g.now[g.index(node)],
        }
    }

    pub(super) fn vec(&self, node: u32) -> Vec3 {
        Vec3::from_array(self.at(node))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d_f64::math::Rot3;

    /// A blade of bounding radius 1 turning by `turn` about z and moving by `shift` along x: the
    /// sphere holds every point whose chord between the two local frames comes within 1 of the
    /// origin (sampled on a grid).
    #[test]
    fn the_sweep_sphere_holds_every_node_whose_chord_comes_near_the_blade() {
        for (turn, shift) in [(0.0, 0.0), (0.0, 0.7), (0.2, 0.0), (0.3, 0.5), (0.45, 1.5)] {
            let start = Pose::from_parts(Vec3::new(0.1, -0.2, 0.3), Rot3::from_rotation_x(0.4));
            let end = Pose::from_parts(
                start.translation + Vec3::new(shift, 0.0, 0.0),
                start.rotation * Rot3::from_rotation_z(turn),
            );
            let s = BroadSphere::new(1.0, &start, &end, None);
            let mut near = 0;
            for i in -20..=20 {
                for j in -20..=20 {
                    for k in -20..=20 {
                        let x = Vec3::new(i as f64, j as f64, k as f64) * 0.15;
                        let (l0, l1) = (start.inverse_transform_point(x), end.inverse_transform_point(x));
                        let d = l1 - l0;
                        let t = if d.length_squared() > 0.0 {
                            (-l0.dot(d) / d.length_squared()).clamp(0.0, 1.0)
                        } else {
                            0.0
                        };
                        if (l0 + d * t).length() <= 1.0 {
                            near += 1;
                            assert!(s.may_reach(x.to_array(), x.to_array()), "turn {turn}, shift {shift}: {x:?}");
                        }
                    }
                }
            }
            assert!(near > 100, "the grid reaches the blade ({near} points)");
        }
    }

    /// The own-path sphere holds every node whose path since the last update (in the blade's
    /// frame then and now) comes within the radius of the origin.
    #[test]
    fn the_path_sphere_holds_every_node_whose_own_path_comes_near_the_blade() {
        let last = Pose::from_parts(Vec3::new(0.0, 0.0, 0.0), Rot3::from_rotation_y(0.1));
        let start = Pose::from_parts(Vec3::new(0.2, 0.1, 0.0), Rot3::from_rotation_y(0.35));
        let s = BroadSphere::new(1.0, &start, &start, Some(&last));
        let mut near = 0;
        for i in -12..=12 {
            for j in -12..=12 {
                for k in -12..=12 {
                    let x = Vec3::new(i as f64, j as f64, k as f64) * 0.25;
                    for m in [Vec3::new(2.0, 0.0, 0.0), Vec3::new(-0.5, 1.5, 0.3), Vec3::ZERO] {
                        let xl = x + m;
                        let (lp, l0) = (last.inverse_transform_point(xl), start.inverse_transform_point(x));
                        let d = l0 - lp;
                        let t = (-lp.dot(d) / d.length_squared().max(1e-300)).clamp(0.0, 1.0);
                        if (lp + d * t).length() <= 1.0 {
                            near += 1;
                            assert!(s.may_reach(x.to_array(), xl.to_array()), "{x:?} from {xl:?}");
                        }
                    }
                }
            }
        }
        assert!(near > 100, "the grid reaches the blade ({near} paths)");
        let far = BroadSphere::new(1.0, &start, &start, None);
        assert!(!far.may_reach([10.0, 0.0, 0.0], [0.0, 0.0, 0.0]), "no own path before a first update");
    }

    #[test]
    fn a_large_turn_holds_every_node() {
        let start = Pose::from_parts(Vec3::ZERO, Rot3::IDENTITY);
        let end = Pose::from_parts(Vec3::ZERO, Rot3::from_rotation_z(0.8));
        assert!(BroadSphere::new(1.0, &start, &end, None).may_reach([1e3, 0.0, 0.0], [1e3, 0.0, 0.0]));
    }
}
