//! The contact stage: capture (swept), release (with hysteresis) and slip of contact nodes.

use parry3d_f64::math::{Pose, Vec3};
use parry3d_f64::shape::RoundCuboid;
use serde::Serialize;

use super::blade;
use super::broad::{BroadSphere, ContactQuery, NodePositions};
use super::{Friction, Instrument, InstrumentMotion, InstrumentPose, Keyframe};
use crate::constraints::{ConstraintGroup, Motion, SlidingNode};
use crate::model::Model;
use crate::step::StepSettings;

/// A contact node is released when it pulls its instrument by more than this fraction of the
/// mean push of that instrument's contact nodes (hysteresis: a node at the edge of the contact
/// patch whose force flickers around zero stays, and all nodes go when the instrument moves
/// away and every force turns into a pull). On the built-in retraction (frictionless blades
/// advancing 40 um a step) the nodes released in alternate steps pulled by 0.25-0.54 of the
/// mean push (203 releases in 300 steps at 0.05, 48 at 0.25); a pulling node that the blade
/// would be inside again by the step's end is kept too (4 releases).
pub const RELEASE_PULL_FRACTION: f64 = 0.25;

/// Penalty factor of a sliding contact node's normal spring: the spring is this many times the
/// node's own stiffness (the diagonal of the step's system over `dt^2`), so the node sinks
/// into the blade by at most about 1/this of the motion its force would cause on it alone.
pub const SLIDE_PENALTY: f64 = 1000.0;

/// A contact node: the node and where it sits in the instrument's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Attached {
    node: u32,
    local: Vec3,
    /// Outward normal of the instrument at the attachment, instrument frame.
    normal: Vec3,
    /// Held by a normal spring and free along the blade (else held on all three axes).
    sliding: bool,
    /// Kinetic friction on the tissue node while it slides (Coulomb), world frame, newtons.
    friction: Vec3,
}

impl Attached {
    fn new(node: u32, local: Vec3, normal: Vec3, sliding: bool) -> Self {
        Self { node, local, normal, sliding, friction: Vec3::ZERO }
    }
}

/// What contact did for one instrument in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct InstrumentCounts {
    /// Contact nodes held after the update.
    pub contact_nodes: usize,
    /// Nodes captured this step.
    pub captured: usize,
    /// Of those, nodes the blade passed over during the step (outside it at both poses), or
    /// that went through it over the last step (outside it before and after).
    pub swept: usize,
    /// Nodes released this step.
    pub released: usize,
    /// Of the contact nodes, those free to slide along the blade this step (held by a normal
    /// spring only).
    pub sliding: usize,
    /// Deepest a captured node was inside the blade at the end pose, metres (how far tissue
    /// got into the blade before it was caught).
    pub capture_depth_m: f64,
    /// Of the last step's contact forces (read at this update, before release), the share
    /// along the blade: `sum |f_t| / sum |f|` over the instrument's contact nodes (0 without
    /// contact). Near 1 for a sticking blade dragging tissue; a sliding blade drives it to 0.
    pub tangential_fraction: f64,
}

/// Counts of what contact did in one step: totals and per instrument.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ContactCounts {
    /// Contact nodes held after the update.
    pub contact_nodes: usize,
    /// Nodes captured this step.
    pub captured: usize,
    /// Nodes released this step.
    pub released: usize,
    /// Times the step was solved again because contact nodes would have pulled an instrument
    /// (released in the same step).
    pub resolves: usize,
    /// Per instrument, in the scene's order.
    pub per_instrument: Vec<InstrumentCounts>,
}

/// The contact stage of a scene: its instruments and their contact nodes.
#[derive(Clone, Debug, Default)]
pub struct ContactStage {
    /// The instruments.
    pub instruments: Vec<Instrument>,
    attached: Vec<Vec<Attached>>,
    /// The tissue's surface nodes (where contact is tested; ascending, no repeats); refreshed
    /// when elements are removed.
    pub surface_nodes: Vec<u32>,
    /// Nodes other groups already constrain (fixed base): never captured.
    pub excluded: Vec<bool>,
    /// Per node: force per metre of its own displacement with every other node held (the
    /// largest eigenvalue of the diagonal block of the step's system over `dt^2`, from the rest
    /// stiffness); empty when every instrument sticks (nothing slides).
    node_stiffness: Vec<f64>,
    /// Per node, during an update: held, released or captured in it (not captured again in it).
    busy: Vec<bool>,
    /// Nodes released after the last step (it pulled): not captured in the next update either.
    released_after_step: Vec<u32>,
    /// The positions (flat) at the last update, the step's start: where a released node is
    /// judged from, and the start of each node's own path over the step for the next update's
    /// capture (tissue that moved through a blade). Empty before the first update. From
    /// gathered positions, only the gathered nodes' entries are set (the held nodes' among
    /// them, which is all that release reads; a candidate's own path starts from the backend's
    /// record instead).
    x_start: Vec<f64>,
    /// Each instrument's pose at the last update's start time (with `x_start`).
    pose_start: Vec<Pose>,
    /// Per node: a free surface node at the last update (tested for capture then), the only
    /// nodes whose own path over the step is tested now (not one a fracture exposed since, or
    /// one held or just released then, whose path the blade's sweep was not tested against).
    free_start: Vec<bool>,
    /// The same, being filled by this update.
    free_now: Vec<bool>,
}

impl ContactStage {
    /// A contact stage for `instruments` on a tissue with the given surface nodes. A
    /// non-sticking instrument's nodes stick until [`ContactStage::set_node_stiffness`] gives
    /// their springs a stiffness (the pipeline does).
    pub fn new(instruments: Vec<Instrument>, mut surface_nodes: Vec<u32>, num_nodes: usize) -> Self {
        let attached = vec![Vec::new(); instruments.len()];
        // Tested in this order, on the host and on a device alike.
        surface_nodes.sort_unstable();
        surface_nodes.dedup();
        Self {
            instruments,
            attached,
            surface_nodes,
            excluded: vec![false; num_nodes],
            node_stiffness: Vec::new(),
            busy: vec![false; num_nodes],
            released_after_step: Vec::new(),
            x_start: Vec::new(),
            pose_start: Vec::new(),
            free_start: Vec::new(),
            free_now: Vec::new(),
        }
    }

    /// Computes the per-node stiffness (for the sliding nodes' springs) from the model's rest
    /// stiffness and mass and the step's coefficients, when some instrument lets its nodes
    /// slide (else nothing is stored).
    pub fn set_node_stiffness(&mut self, model: &Model, settings: &StepSettings) {
        if self.instruments.iter().all(|i| i.friction == Friction::Sticking) {
            self.node_stiffness.clear();
            return;
        }
        let c = settings.system_coefficients();
        let dt2 = settings.dt_s * settings.dt_s;
        let mut k: Vec<f64> = model.mass.iter().map(|m| c.mass * m / dt2).collect();
        for (e, nodes) in model.mesh.tets.iter().enumerate() {
            let coef = &model.elements.coef[e];
            for (a, &n) in nodes.iter().enumerate() {
                let g = model.elements.grads[e][a];
                let g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
                // Largest eigenvalue of the rest block K_aa = V((lambda + mu) g g^T + mu |g|^2 I).
                k[n as usize] += c.stiffness / dt2 * (coef.vl + 2.0 * coef.vm) * g2;
            }
        }
        self.node_stiffness = k;
    }

    /// The contact nodes of instrument `i`.
    pub fn contact_nodes(&self, i: usize) -> Vec<u32> {
        self.attached[i].iter().map(|a| a.node).collect()
    }

    /// How many contact nodes instrument `i` holds.
    pub fn num_contact_nodes(&self, i: usize) -> usize {
        self.attached[i].len()
    }

    /// How many of instrument `i`'s contact nodes slide along it.
    pub fn num_sliding_nodes(&self, i: usize) -> usize {
        self.attached[i].iter().filter(|a| a.sliding).count()
    }

    /// Drives instrument `i` from outside (a haptic device): it moves from `start` at
    /// `t_start_s` to `end` at `t_end_s` in the coming step (so the blade's sweep over the step
    /// is tested for capture as for a scripted motion).
    pub fn drive(&mut self, i: usize, t_start_s: f64, start: InstrumentPose, t_end_s: f64, end: InstrumentPose) {
        self.instruments[i].motion = InstrumentMotion::Keyframes(vec![
            Keyframe { time_s: t_start_s, pose: start },
            Keyframe { time_s: t_end_s.max(t_start_s), pose: end },
        ]);
    }

    /// The free surface node nearest to instrument `i`'s blade at `pose` (positions `x`: all,
    /// or those [`ContactStage::proxy_query`] gathered): the node, its distance to the blade
    /// (metres, 0 inside) and the unit vector from it to the blade's nearest point; `None`
    /// without a free surface node within `range_m` of the blade.
    pub fn nearest_surface(
        &self,
        i: usize,
        pose: InstrumentPose,
        x: NodePositions<'_>,
        range_m: f64,
    ) -> Option<(u32, f64, [f64; 3])> {
        let inst = &self.instruments[i];
        let shape = inst.shape();
        let pose = pose.to_parry();
        let reach = inst.reach_m() + range_m;
        let mut best: Option<(u32, f64, Vec3)> = None;
        let nodes = match &x {
            NodePositions::All(_) => &self.surface_nodes[..],
            NodePositions::Gathered(g) => &g.candidates[..],
        };
        for &node in nodes {
            if self.excluded[node as usize] {
                continue;
            }
            let local = pose.inverse_transform_point(x.vec(node));
            if local.length() > reach {
                continue;
            }
            let proj = blade::project(&shape, local);
            let d = if proj.is_inside { 0.0 } else { (proj.point - local).length() };
            if d <= range_m && best.is_none_or(|(_, b, _)| d < b) {
                let dir = if d > 0.0 { (proj.point - local) / d } else { -blade::outward_normal(&shape, proj.point) };
                best = Some((node, d, pose.rotation * dir));
            }
        }
        best.map(|(node, d, n)| (node, d, n.to_array()))
    }

    /// Updates the contact nodes for a step from `t_start_s` to `t_end_s` and returns one
    /// constraint group per instrument (named after it, with explicit per-node targets), to be
    /// placed in the simulator's groups.
    ///
    /// `x` is the current positions (flat); `node_force(node)` is the force the tissue exerted
    /// on the instrument at that node in the last step (zero for new nodes). First release
    /// (hysteresis, [`RELEASE_PULL_FRACTION`]), then slip of the nodes kept ([`Friction`]),
    /// then capture of the free surface nodes the blade reached between the two poses, or that
    /// went through the blade over the last step (the node's own path from the last update's
    /// positions, in the blade's frame at each end: tissue driven through a resting thin blade).
    pub fn update(
        &mut self,
        t_start_s: f64,
        t_end_s: f64,
        x: NodePositions<'_>,
        node_force: impl Fn(u32) -> [f64; 3],
    ) -> (Vec<ConstraintGroup>, ContactCounts) {
        let mut per = vec![InstrumentCounts::default(); self.instruments.len()];
        let mut released = std::mem::take(&mut self.released_after_step);
        // A node let go after the last step because it pulled is not caught again at once.
        for &n in &released {
            self.busy[n as usize] = true;
        }
        for (i, inst) in self.instruments.iter().enumerate() {
            let pose = inst.motion.pose(t_end_s).to_parry();
            let shape = inst.shape();
            let (forces, normals, threshold) = pulls(&self.attached[i], &pose, &node_force);
            let (mut along, mut total) = (0.0, 0.0);
            for (f, n) in forces.iter().zip(&normals) {
                along += (*f - *n * f.dot(*n)).length();
                total += f.length();
            }
            per[i].tangential_fraction = if total > 0.0 { along / total } else { 0.0 };
            let start = inst.motion.pose(t_start_s).to_parry();
            let slides = !self.node_stiffness.is_empty();
            let mut kept = Vec::with_capacity(self.attached[i].len());
            for ((a, f), n) in self.attached[i].iter().zip(&forces).zip(&normals) {
                let pull = f.dot(*n);
                let p = x.vec(a.node);
                // A pulling node is let go unless the blade, advancing, would be inside it again
                // by the step's end: released, it would be caught at once (the period-two
                // chatter of a node at the edge of an advancing blade's patch).
                self.busy[a.node as usize] = true;
                if pull > threshold + 1e-12 * (1.0 + f.length()) && !advancing_into(&shape, &pose, p) {
                    released.push(a.node);
                    per[i].released += 1;
                    continue;
                }
                let mut a = *a;
                if slides {
                    let here = start.inverse_transform_point(p);
                    slip(&mut a, &shape, &start, here, *f, *n, inst.friction);
                }
                per[i].sliding += usize::from(a.sliding);
                kept.push(a);
            }
            self.attached[i] = kept;
        }
        // The free surface nodes, before this update captures any.
        self.free_now.clear();
        self.free_now.resize(self.busy.len(), false);
        for &node in &self.surface_nodes {
            let nu = node as usize;
            self.free_now[nu] = !self.excluded[nu] && !self.busy[nu];
        }
        for (i, inst) in self.instruments.iter().enumerate() {
            let shape = inst.shape();
            let (start, end) = (inst.motion.pose(t_start_s).to_parry(), inst.motion.pose(t_end_s).to_parry());
            let reach = inst.reach_m();
            // The last step: where each node was at its start, in the blade's frame then.
            let (tested, last) = match x {
                NodePositions::All(x) => {
                    (&self.surface_nodes[..], (self.x_start.len() == x.len()).then(|| self.pose_start.get(i)).flatten())
                }
                NodePositions::Gathered(g) => (&g.candidates[..], self.pose_start.get(i)),
            };
            for &node in tested {
                let nu = node as usize;
                if self.excluded[nu] || self.busy[nu] {
                    continue;
                }
                let p = x.vec(node);
                // The node's path in the blade's frame over the step (a chord for a rotation).
                let (l0, l1) = (start.inverse_transform_point(p), end.inverse_transform_point(p));
                let before = last.filter(|_| self.free_start.get(nu).copied().unwrap_or(false)).map(|pose| {
                    let q = match x {
                        NodePositions::All(_) => {
                            Vec3::new(self.x_start[3 * nu], self.x_start[3 * nu + 1], self.x_start[3 * nu + 2])
                        }
                        NodePositions::Gathered(g) => Vec3::from_array(g.last_of(node)),
                    };
                    pose.inverse_transform_point(q)
                });
                let near = segment_distance_to_origin(l0, l1) <= reach
                    || before.is_some_and(|lp| segment_distance_to_origin(lp, l0) <= reach);
                if !near {
                    continue;
                }
                let Some(hit) = before.and_then(|lp| crossed(&shape, lp, l0)).or_else(|| reached(&shape, l0, l1))
                else {
                    continue;
                };
                if hit.swept {
                    per[i].swept += 1;
                }
                per[i].capture_depth_m = per[i].capture_depth_m.max(hit.depth);
                // A new contact node is held on all axes for its first step, placed exactly on the
                // surface; a frictionless blade lets it slide from the next update. (Caught
                // inside the blade by the spring instead, it is thrown out past the surface in
                // one step, pulls, is released and falls back in: a two-step chatter.)
                self.attached[i].push(Attached::new(
                    node,
                    hit.surface,
                    blade::outward_normal(&shape, hit.surface),
                    false,
                ));
                self.busy[nu] = true;
                per[i].captured += 1;
            }
        }
        for n in released.iter().copied().chain(self.attached.iter().flatten().map(|a| a.node)) {
            self.busy[n as usize] = false;
        }
        match x {
            NodePositions::All(x) => {
                self.x_start.clear();
                self.x_start.extend_from_slice(x);
            }
            NodePositions::Gathered(g) => {
                self.x_start.resize(self.busy.len() * 3, f64::NAN);
                for (&node, p) in g.nodes.iter().zip(&g.now) {
                    self.x_start[3 * node as usize..3 * node as usize + 3].copy_from_slice(p);
                }
            }
        }
        self.pose_start.clear();
        self.pose_start.extend(self.instruments.iter().map(|inst| inst.motion.pose(t_start_s).to_parry()));
        std::mem::swap(&mut self.free_start, &mut self.free_now);
        let groups = self.groups(t_end_s);
        for (c, att) in per.iter_mut().zip(&self.attached) {
            c.contact_nodes = att.len();
        }
        let counts = ContactCounts {
            contact_nodes: per.iter().map(|c| c.contact_nodes).sum(),
            captured: per.iter().map(|c| c.captured).sum(),
            released: per.iter().map(|c| c.released).sum(),
            resolves: 0,
            per_instrument: per,
        };
        (groups, counts)
    }

    /// What the next [`ContactStage::update`] (from `t_start_s` to `t_end_s`) needs of the
    /// positions: the held nodes, `also` (ascending), and the free surface nodes within each
    /// instrument's spheres ([`BroadSphere`]).
    pub fn query(&self, t_start_s: f64, t_end_s: f64, also: &[u32]) -> ContactQuery<'_> {
        let mut always: Vec<u32> = self.attached.iter().flatten().map(|a| a.node).chain(also.iter().copied()).collect();
        always.sort_unstable();
        always.dedup();
        let spheres = self
            .instruments
            .iter()
            .enumerate()
            .map(|(i, inst)| {
                let (start, end) = (inst.motion.pose(t_start_s).to_parry(), inst.motion.pose(t_end_s).to_parry());
                BroadSphere::new(inst.reach_m(), &start, &end, self.pose_start.get(i))
            })
            .collect();
        ContactQuery { surface: &self.surface_nodes, always, spheres, advance: true }
    }

    /// What [`ContactStage::nearest_surface`] needs of the positions for instrument `i` at
    /// `pose`: the free surface nodes within its reach and `range_m` (a look between two
    /// updates, which leaves the next update's last positions as they are).
    pub fn proxy_query(&self, i: usize, pose: InstrumentPose, range_m: f64) -> ContactQuery<'_> {
        let pose = pose.to_parry();
        let sphere = BroadSphere::new(self.instruments[i].reach_m() + range_m, &pose, &pose, None);
        ContactQuery { surface: &self.surface_nodes, always: Vec::new(), spheres: vec![sphere], advance: false }
    }

    /// One constraint group per instrument for the step ending at `t_end_s`: its held nodes
    /// with their targets on the blade, its sliding nodes with their springs.
    pub fn groups(&self, t_end_s: f64) -> Vec<ConstraintGroup> {
        self.instruments
            .iter()
            .zip(&self.attached)
            .map(|(inst, att)| {
                let pose = inst.motion.pose(t_end_s).to_parry();
                let stuck = || att.iter().filter(|a| !a.sliding);
                let mut g = ConstraintGroup::new(inst.name.clone(), stuck().map(|a| a.node).collect(), Motion::Fixed);
                g.targets_m = stuck().map(|a| pose.transform_point(a.local).to_array()).collect();
                g.sliding = att
                    .iter()
                    .filter(|a| a.sliding)
                    .map(|a| SlidingNode {
                        node: a.node,
                        anchor_m: pose.transform_point(a.local).to_array(),
                        normal: (pose.rotation * a.normal).to_array(),
                        stiffness_n_per_m: SLIDE_PENALTY * self.node_stiffness[a.node as usize],
                        friction_n: a.friction.to_array(),
                    })
                    .collect();
                g.torque_point_m = pose.translation.to_array();
                g
            })
            .collect()
    }

    /// Releases, after a step, the contact nodes whose force in that step pulled their
    /// instrument by more than the release threshold ([`RELEASE_PULL_FRACTION`]; kept, as in
    /// [`ContactStage::update`], where the blade advances into the node's place at the step's
    /// start, `x_start`). Returns how many were released per instrument: the caller solves the
    /// step again without them, so that a retracting blade never pulls the tissue. They are not
    /// captured again in the next update (no capture, pull, release cycle).
    pub fn release_pulling(&mut self, t_end_s: f64, node_force: impl Fn(u32) -> [f64; 3]) -> Vec<usize> {
        let x_start = &self.x_start;
        let mut released = vec![0; self.instruments.len()];
        for (i, inst) in self.instruments.iter().enumerate() {
            let pose = inst.motion.pose(t_end_s).to_parry();
            let shape = inst.shape();
            let (forces, normals, threshold) = pulls(&self.attached[i], &pose, &node_force);
            let mut k = 0;
            self.attached[i].retain(|a| {
                let (f, n) = (forces[k], normals[k]);
                k += 1;
                let nu = 3 * a.node as usize;
                let p = Vec3::new(x_start[nu], x_start[nu + 1], x_start[nu + 2]);
                let pull = f.dot(n) > threshold + 1e-12 * (1.0 + f.length()) && !advancing_into(&shape, &pose, p);
                released[i] += usize::from(pull);
                if pull {
                    self.released_after_step.push(a.node);
                }
                !pull
            });
        }
        released
    }
}

/// The contact nodes' forces on the instrument (`node_force`), the blade's outward normals at
/// them (world, at `pose`), and the pull beyond which a node is released: the tissue pushes
/// the instrument along `-n`, a pull has `f . n > 0`; the threshold is
/// [`RELEASE_PULL_FRACTION`] of the mean push.
fn pulls(attached: &[Attached], pose: &Pose, node_force: &impl Fn(u32) -> [f64; 3]) -> (Vec<Vec3>, Vec<Vec3>, f64) {
    let forces: Vec<Vec3> = attached.iter().map(|a| Vec3::from_array(node_force(a.node))).collect();
    let normals: Vec<Vec3> = attached.iter().map(|a| pose.rotation * a.normal).collect();
    let push: f64 = forces.iter().zip(&normals).map(|(f, n)| (-f.dot(*n)).max(0.0)).sum();
    let threshold = RELEASE_PULL_FRACTION * push / forces.len().max(1) as f64;
    (forces, normals, threshold)
}

/// The tangential state of a kept contact node for the coming step, from the force `f` it put
/// on the instrument in the last step (world, `n` the world normal) and where it is now in the
/// instrument's frame at the step's start (`here`).
///
/// - A sliding node is re-anchored at the blade surface point nearest to where it is (its place
///   along the blade is its own; the spring holds it on the surface). Under Coulomb friction it
///   carries the kinetic friction `mu * push` against its slip since the last update, and sticks
///   again where it barely moved (less than 1e-3 of the blade's thickness).
/// - A sticking node under Coulomb friction starts to slide where its tangential force exceeds
///   `mu * push`.
fn slip(a: &mut Attached, shape: &RoundCuboid, start: &Pose, here: Vec3, f: Vec3, n: Vec3, friction: Friction) {
    let push = (-f.dot(n)).max(0.0);
    let tangential = f - n * f.dot(n);
    match friction {
        Friction::Sticking => return,
        Friction::Frictionless => a.sliding = true,
        Friction::Coulomb(mu) if !a.sliding => {
            if tangential.length() <= mu * push {
                return;
            }
            // The tissue drags the blade along its tangential force; friction on it opposes.
            a.sliding = true;
            a.friction = -tangential.normalize() * (mu * push);
        }
        Friction::Coulomb(mu) => {
            let moved = here - a.local;
            let local_n = a.normal;
            let along = moved - local_n * moved.dot(local_n);
            if along.length() < 1e-3 * 2.0 * shape.border_radius {
                a.sliding = false;
                a.friction = Vec3::ZERO;
            } else {
                a.friction = -(start.rotation * along.normalize()) * (mu * push);
            }
        }
    }
    let surface = blade::project(shape, here).point;
    a.local = surface;
    a.normal = blade::outward_normal(shape, surface);
}

/// Whether the blade at its end pose `pose` holds the point `p` inside it by more than rounding
/// (it advances into where the node is now).
fn advancing_into(shape: &RoundCuboid, pose: &Pose, p: Vec3) -> bool {
    let local = pose.inverse_transform_point(p);
    let proj = blade::project(shape, local);
    proj.is_inside && (proj.point - local).length() > 1e-9
}

/// Where a node met the blade.
struct Hit {
    /// The attachment point on the blade's surface, instrument frame.
    surface: Vec3,
    /// How deep the node is inside the blade at the end pose (0 when it is not).
    depth: f64,
    /// The blade passed over the node (outside at both poses).
    swept: bool,
}

/// Whether the blade reached a node whose instrument-frame position went from `l0` (start
/// pose) to `l1` (end pose), and where: the first crossing of the blade's surface along the
/// path when it started outside, else (a node inside at the start, such as tissue that moved
/// into a resting blade) the nearest surface point at the end.
fn reached(shape: &RoundCuboid, l0: Vec3, l1: Vec3) -> Option<Hit> {
    let end = blade::project(shape, l1);
    let depth = if end.is_inside { (end.point - l1).length() } else { 0.0 };
    let on_surface = !end.is_inside && (end.point - l1).length() <= 1e-12;
    if blade::contains(shape, l0) {
        return (end.is_inside || on_surface).then_some(Hit { surface: end.point, depth, swept: false });
    }
    let d = l1 - l0;
    let len = d.length();
    if len > 0.0
        && let Some(toi) = blade::cast_ray(shape, l0, d / len, len)
    {
        let swept = !end.is_inside && !on_surface;
        return Some(Hit { surface: l0 + d * (toi / len), depth, swept });
    }
    (end.is_inside || on_surface).then_some(Hit { surface: end.point, depth, swept: false })
}

/// Whether a node went through the blade over the last step: outside it at the step's start
/// (instrument frame `lp`, by more than rounding: a node the blade let go sits on its surface)
/// and on the far side by the step's end (`l0`, outside again), its path crossing the blade. It
/// is attached where it entered, so it is put back on the side it came from.
fn crossed(shape: &RoundCuboid, lp: Vec3, l0: Vec3) -> Option<Hit> {
    let outside = |l: Vec3| {
        let proj = blade::project(shape, l);
        !proj.is_inside && (proj.point - l).length() > 1e-9
    };
    let d = l0 - lp;
    let len = d.length();
    if len == 0.0 || !outside(lp) || !outside(l0) {
        return None;
    }
    let toi = blade::cast_ray(shape, lp, d / len, len)?;
    Some(Hit { surface: lp + d * (toi / len), depth: 0.0, swept: true })
}

/// Distance from the origin to the segment `a`-`b`.
fn segment_distance_to_origin(a: Vec3, b: Vec3) -> f64 {
    let d = b - a;
    let len2 = d.length_squared();
    let s = if len2 > 0.0 { (-a.dot(d) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (a + d * s).length()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::{InstrumentMotion, InstrumentPose};

    /// The shipped retraction blade (30 x 20 x 1.848 mm), held at the origin, flat in xy.
    fn retraction_blade(motion: InstrumentMotion, friction: Friction) -> Instrument {
        Instrument { name: "spatula".into(), length_m: 0.030, width_m: 0.020, thickness_m: 0.001848, motion, friction }
    }

    fn held_at_origin() -> InstrumentMotion {
        InstrumentMotion::Live(InstrumentPose::aligned([0.0; 3], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]))
    }

    #[test]
    fn a_node_in_the_rounded_corner_is_captured() {
        let inst = retraction_blade(held_at_origin(), Friction::Sticking);
        let r = 0.5 * inst.thickness_m;
        // Just inside the corner's rounding, on the diagonal: beyond 0.5 max(L, W) + thickness.
        let (cx, cy) = (0.015 - r, 0.010 - r);
        let u = (cx * cx + cy * cy).sqrt();
        let p = [cx + 0.99 * r * cx / u, cy + 0.99 * r * cy / u, 0.0];
        let centre_distance = (p[0] * p[0] + p[1] * p[1]).sqrt();
        assert!(centre_distance > 0.5 * 0.030 + inst.thickness_m, "the node is outside the old cut-off");
        assert!(inst.contains(0.0, p), "and inside the blade");
        assert!((inst.reach_m() - ((0.015 - r).hypot(0.010 - r) + r)).abs() < 1e-15);
        let mut stage = ContactStage::new(vec![inst], vec![0], 1);
        let (_, counts) = stage.update(0.0, 0.01, NodePositions::All(&p), |_| [0.0; 3]);
        assert_eq!(counts.captured, 1, "the corner node is caught");
        assert!(counts.per_instrument[0].capture_depth_m > 0.0);
    }

    #[test]
    fn a_thin_blade_moving_past_a_node_in_one_step_captures_it_on_its_front_face() {
        // 0.2 mm thick, moving -z at 1 m/s: 10 mm per 10 ms step, past a node at the origin.
        let start = InstrumentPose::aligned([0.0, 0.0, 0.004], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
        let motion = InstrumentMotion::Velocity {
            start,
            velocity_m_per_s: [0.0, 0.0, -1.0],
            angular_velocity_rad_per_s: [0.0; 3],
        };
        let inst = Instrument { thickness_m: 0.0002, ..retraction_blade(motion, Friction::Sticking) };
        assert!(!inst.contains(0.0, [0.0; 3]) && !inst.contains(0.01, [0.0; 3]), "outside at both poses");
        let mut stage = ContactStage::new(vec![inst], vec![0], 1);
        let (groups, counts) = stage.update(0.0, 0.01, NodePositions::All(&[0.0; 3]), |_| [0.0; 3]);
        assert_eq!((counts.captured, counts.per_instrument[0].swept), (1, 1));
        // At the end pose the blade's centre is at z = -6 mm; its bottom (front) face at -6.1 mm.
        let z = groups[0].targets_m[0][2];
        assert!((z - (-0.006 - 0.0001)).abs() < 1e-9, "attached on the face that met the node: z = {z}");
    }

    /// Tissue driven through a resting blade thinner than its motion in one step: the node is
    /// outside the blade at both updates, on opposite sides. It is caught on the face it came
    /// from (before, only the blade's own sweep and the inside test could catch it: it passed).
    #[test]
    fn a_node_that_went_through_a_resting_thin_blade_is_caught_on_the_side_it_came_from() {
        let inst = Instrument { thickness_m: 0.0002, ..retraction_blade(held_at_origin(), Friction::Sticking) };
        let mut stage = ContactStage::new(vec![inst], vec![0, 1], 2);
        // Node 0 above the blade, node 1 beside it (beyond its 15 mm half-length).
        let before = [0.0, 0.0, 0.001, 0.020, 0.0, 0.001];
        assert_eq!(stage.update(0.0, 0.01, NodePositions::All(&before), |_| [0.0; 3]).1.captured, 0);
        // One step later both moved 2 mm down: node 0 through the blade, node 1 past its end.
        let after = [0.0, 0.0, -0.001, 0.020, 0.0, -0.001];
        let (groups, c) = stage.update(0.01, 0.02, NodePositions::All(&after), |_| [0.0; 3]);
        assert_eq!((c.captured, c.per_instrument[0].swept), (1, 1), "only the node that crossed the blade");
        assert_eq!(groups[0].nodes, vec![0]);
        let z = groups[0].targets_m[0][2];
        // parry casts rays on a rounded shape iteratively (to about 1e-10 m here).
        assert!((z - 0.0001).abs() < 1e-9, "attached on the top face it came through: z = {z}");
        // A node that comes close without crossing is not caught.
        let mut stage = ContactStage::new(
            vec![Instrument { thickness_m: 0.0002, ..retraction_blade(held_at_origin(), Friction::Sticking) }],
            vec![0],
            1,
        );
        stage.update(0.0, 0.01, NodePositions::All(&[0.0, 0.0, 0.001]), |_| [0.0; 3]);
        assert_eq!(stage.update(0.01, 0.02, NodePositions::All(&[0.0, 0.0, 0.0002]), |_| [0.0; 3]).1.captured, 0);
        // A node that was not a free surface node at the last update (here: interior then, on
        // the surface after a fracture) is not judged by its path: the blade was never tested
        // against it over that step.
        let thin = || Instrument { thickness_m: 0.0002, ..retraction_blade(held_at_origin(), Friction::Sticking) };
        let mut stage = ContactStage::new(vec![thin()], vec![], 1);
        stage.update(0.0, 0.01, NodePositions::All(&[0.0, 0.0, 0.001]), |_| [0.0; 3]);
        stage.surface_nodes = vec![0];
        assert_eq!(stage.update(0.01, 0.02, NodePositions::All(&[0.0, 0.0, -0.001]), |_| [0.0; 3]).1.captured, 0);
    }

    #[test]
    fn a_node_released_in_an_update_is_not_recaptured_in_it() {
        let inst = retraction_blade(held_at_origin(), Friction::Sticking);
        // Two nodes on the blade's top face: one pushes, one pulls slightly more than the
        // hysteresis allows.
        let x = [0.0, 0.0, 0.000924, 0.005, 0.0, 0.000924];
        let mut stage = ContactStage::new(vec![inst], vec![0, 1], 2);
        let (_, c) = stage.update(0.0, 0.01, NodePositions::All(&x), |_| [0.0; 3]);
        assert_eq!(c.captured, 2);
        let force = |n: u32| if n == 0 { [0.0, 0.0, -1.0] } else { [0.0, 0.0, 0.5] };
        let (_, c) = stage.update(0.01, 0.02, NodePositions::All(&x), force);
        assert_eq!((c.released, c.captured, c.contact_nodes), (1, 0, 1), "released and not taken back");
        // A pull below the hysteresis keeps the node.
        let mut stage = ContactStage::new(vec![retraction_blade(held_at_origin(), Friction::Sticking)], vec![0, 1], 2);
        stage.update(0.0, 0.01, NodePositions::All(&x), |_| [0.0; 3]);
        let weak = |n: u32| if n == 0 { [0.0, 0.0, -1.0] } else { [0.0, 0.0, 0.01] };
        let (_, c) = stage.update(0.01, 0.02, NodePositions::All(&x), weak);
        assert_eq!((c.released, c.contact_nodes), (0, 2));
    }

    /// A pulling node that the blade, advancing, would be inside again by the step's end is
    /// kept (released, it would be caught at once: a period-two chatter); the same pull on a
    /// blade at rest releases it.
    #[test]
    fn an_advancing_blade_keeps_a_pulling_node_that_it_would_catch_again() {
        // The blade's top face at z = 0.924 mm, moving up at 4 mm/s (40 um per 10 ms step).
        let start = InstrumentPose::aligned([0.0; 3], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
        let motion = InstrumentMotion::Velocity {
            start,
            velocity_m_per_s: [0.0, 0.0, 0.004],
            angular_velocity_rad_per_s: [0.0; 3],
        };
        let x = [0.0, 0.0, 0.000924, 0.005, 0.0, 0.000924];
        let pulls = |n: u32| if n == 0 { [0.0, 0.0, -1.0] } else { [0.0, 0.0, 0.5] };
        let mut stage = ContactStage::new(vec![retraction_blade(motion, Friction::Sticking)], vec![0, 1], 2);
        assert_eq!(stage.update(0.0, 0.0, NodePositions::All(&x), |_| [0.0; 3]).1.captured, 2);
        let (_, c) = stage.update(0.0, 0.01, NodePositions::All(&x), pulls);
        assert_eq!((c.released, c.contact_nodes), (0, 2), "kept: the blade advances into it");
        let mut stage = ContactStage::new(vec![retraction_blade(held_at_origin(), Friction::Sticking)], vec![0, 1], 2);
        stage.update(0.0, 0.01, NodePositions::All(&x), |_| [0.0; 3]);
        assert_eq!(
            stage.update(0.01, 0.02, NodePositions::All(&x), pulls).1.released,
            1,
            "released by a blade at rest"
        );
    }

    /// What a backend answers to a query, from every position (`x`, and `x_last` at the last
    /// query): the held and `also` nodes, and the surface nodes inside some sphere.
    fn gathered(q: &ContactQuery<'_>, x: &[f64], x_last: &[f64]) -> crate::contact::GatheredPositions {
        let at = |v: &[f64], n: u32| [v[3 * n as usize], v[3 * n as usize + 1], v[3 * n as usize + 2]];
        let candidates: Vec<u32> = q
            .surface
            .iter()
            .copied()
            .filter(|&n| q.spheres.iter().any(|s| s.may_reach(at(x, n), at(x_last, n))))
            .collect();
        let mut nodes: Vec<u32> = candidates.iter().chain(&q.always).copied().collect();
        nodes.sort_unstable();
        nodes.dedup();
        crate::contact::GatheredPositions {
            now: nodes.iter().map(|&n| at(x, n)).collect(),
            last: nodes.iter().map(|&n| at(x_last, n)).collect(),
            candidates,
            nodes,
        }
    }

    /// An update from the gathered positions decides as one from every position: two blades
    /// (one turning, one sliding) sweeping a sheet of surface nodes that moves under them,
    /// with pulls that release nodes, over 60 updates; the gathered set stays a small part of
    /// the sheet.
    #[test]
    fn an_update_from_gathered_positions_decides_as_one_from_every_position() {
        let (nx, ny) = (60usize, 40usize);
        let n = nx * ny;
        let mut x = vec![0.0; 3 * n];
        for j in 0..ny {
            for i in 0..nx {
                let k = 3 * (j * nx + i);
                x[k] = -0.03 + 0.001 * i as f64;
                x[k + 1] = -0.02 + 0.001 * j as f64;
                x[k + 2] = 0.0015;
            }
        }
        let turning = InstrumentMotion::Velocity {
            start: InstrumentPose::aligned([-0.01, 0.0, 0.004], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
            velocity_m_per_s: [0.0, 0.0, -0.01],
            angular_velocity_rad_per_s: [0.0, 0.0, 2.0],
        };
        let sliding = InstrumentMotion::Velocity {
            start: InstrumentPose::aligned([0.015, -0.01, 0.0025], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
            velocity_m_per_s: [0.0, 0.02, -0.002],
            angular_velocity_rad_per_s: [0.0; 3],
        };
        let blades = || {
            vec![
                Instrument {
                    name: "a".into(),
                    length_m: 0.012,
                    width_m: 0.006,
                    ..retraction_blade(turning.clone(), Friction::Sticking)
                },
                Instrument {
                    name: "b".into(),
                    length_m: 0.010,
                    width_m: 0.004,
                    ..retraction_blade(sliding.clone(), Friction::Sticking)
                },
            ]
        };
        let surface: Vec<u32> = (0..n as u32).collect();
        let mut all = ContactStage::new(blades(), surface.clone(), n);
        let mut some = ContactStage::new(blades(), surface, n);
        let mut x_last = x.clone();
        let (dt, mut captured, mut released, mut largest) = (0.01, 0, 0, 0);
        for step in 0..60 {
            let (t0, t1) = (step as f64 * dt, (step + 1) as f64 * dt);
            // The tissue drifts and ripples under the blades.
            for (k, v) in x.iter_mut().enumerate() {
                *v += 2e-5 * ((k as f64 * 0.37 + step as f64).sin());
            }
            // Nodes on the far side of each blade pull it (released), the rest push.
            let force = |node: u32| if node.is_multiple_of(5) { [0.0, 0.0, 1.0] } else { [0.0, 0.0, -0.3] };
            let q = some.query(t0, t1, &[]);
            let g = gathered(&q, &x, &x_last);
            largest = largest.max(g.nodes.len());
            let (ga, ca) = all.update(t0, t1, NodePositions::All(&x), force);
            let (gs, cs) = some.update(t0, t1, NodePositions::Gathered(&g), force);
            assert_eq!(ca, cs, "update {step}: counts");
            assert_eq!(ga, gs, "update {step}: groups");
            let (ra, rs) = (all.release_pulling(t1, force), some.release_pulling(t1, force));
            assert_eq!(ra, rs, "update {step}: released after the step");
            captured += ca.captured;
            released += ca.released + ra.iter().sum::<usize>();
            x_last.clone_from(&x);
        }
        assert!(captured > 50 && released > 5, "the blades capture ({captured}) and release ({released})");
        assert!(largest < n / 3, "the gathered set ({largest} of {n} nodes) stays near the blades");
    }
}
