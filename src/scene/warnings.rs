//! What is probably a designer's mistake in a scene that can run: one function
//! ([`scene_warnings`]) that the editor's export prompt, `fissure compile`, `validate` and `run`
//! all call, each warning with the numbers behind it. What cannot run is an error instead
//! ([`SceneSpec::check`](super::SceneSpec::check), the model's checks).

use std::fmt;

use crate::constraints::ConstraintGroup;
use crate::contact::{Instrument, InstrumentMotion};
use crate::mesh::TetMesh;

/// A tissue whose bounding-box diagonal is outside these bounds (metres) is not a brain or a
/// piece of one: a brain is about 0.17 m across, a training block a few centimetres.
pub const PLAUSIBLE_SIZE_M: (f64, f64) = (1e-3, 1.0);

/// A group holding more than this fraction of the nodes is probably a selector that picked the
/// wrong side (a half-space whose normal points the wrong way).
pub const MOST_NODES_FRACTION: f64 = 0.5;

/// How long an instrument with a constant motion is followed to see whether it reaches the
/// tissue, seconds (a training case's motions last seconds).
pub const REACH_HORIZON_S: f64 = 60.0;

/// Something that is probably a mistake. `Display` gives the sentence shown to the designer.
#[derive(Clone, Debug, PartialEq)]
pub enum SceneWarning {
    /// A connected body with no node in any group: it drifts under any load.
    FreeBody {
        /// The body, counted from 1.
        body: usize,
        /// Its node count.
        nodes: usize,
    },
    /// The scene has no group at all: nothing holds the tissue.
    NoGroup,
    /// An instrument starts inside the tissue: its nodes are captured in the first step and jump
    /// onto the blade.
    InstrumentInside {
        /// The instrument's name.
        name: String,
        /// Surface nodes inside the blade at t = 0.
        surface_nodes: usize,
        /// Whether the blade's centre is inside the tissue's volume.
        centre_inside: bool,
    },
    /// An instrument that never comes within its reach of the tissue's bounding box.
    NeverReaches {
        /// The instrument's name.
        name: String,
        /// The closest its centre comes to the bounding box, metres.
        closest_m: f64,
        /// Over how long, seconds.
        horizon_s: f64,
    },
    /// A group holding most of the nodes.
    GroupHoldsMost {
        /// The group's name.
        name: String,
        /// Its nodes.
        nodes: usize,
        /// All nodes.
        of: usize,
    },
    /// A tissue size that is not a brain's: wrong units.
    ImplausibleSize {
        /// The bounding-box diagonal, metres.
        size_m: f64,
    },
    /// An instrument larger than the tissue.
    InstrumentLargerThanTissue {
        /// The instrument's name.
        name: String,
        /// Its largest dimension, metres.
        size_m: f64,
        /// The tissue's bounding-box diagonal, metres.
        tissue_m: f64,
    },
    /// The scene has no instrument: the package has no contact stage.
    NoInstrument,
}

impl fmt::Display for SceneWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SceneWarning::FreeBody { body, nodes } => {
                write!(f, "body {body} ({nodes} nodes) has no node in any group: it will move freely")
            }
            SceneWarning::NoGroup => write!(f, "no group holds any node: the tissue will drift under any load"),
            SceneWarning::InstrumentInside { name, surface_nodes, centre_inside } => {
                write!(f, "instrument '{name}' starts inside the tissue:")?;
                if *surface_nodes > 0 {
                    write!(
                        f,
                        " {surface_nodes} surface nodes are inside the blade and jump onto it in the first step"
                    )?;
                }
                if *centre_inside {
                    let and = if *surface_nodes > 0 { ";" } else { "" };
                    write!(
                        f,
                        "{and} its centre is inside the tissue's volume (right for a blade inserted into a fissure; otherwise the nodes it overlaps jump onto it in the first step)"
                    )?;
                }
                Ok(())
            }
            SceneWarning::NeverReaches { name, closest_m, horizon_s } => write!(
                f,
                "instrument '{name}' never reaches the tissue: its centre comes no closer than {:.1} mm to the tissue's bounding box beyond its reach (over {horizon_s} s)",
                closest_m * 1e3
            ),
            SceneWarning::GroupHoldsMost { name, nodes, of } => write!(
                f,
                "group '{name}' holds {nodes} of {of} nodes ({:.0}%): a selector on the wrong side (a half-space's normal points away from what it selects)?",
                100.0 * *nodes as f64 / *of as f64
            ),
            SceneWarning::ImplausibleSize { size_m } => write!(
                f,
                "the tissue is {size_m:.3e} m across (a brain is about 0.17 m): are the source's units right?"
            ),
            SceneWarning::InstrumentLargerThanTissue { name, size_m, tissue_m } => write!(
                f,
                "instrument '{name}' is {:.1} mm long, larger than the tissue ({:.1} mm across): wrong units?",
                size_m * 1e3,
                tissue_m * 1e3
            ),
            SceneWarning::NoInstrument => write!(f, "no instrument: the package has no contact stage"),
        }
    }
}

/// The warnings of a scene: its rest mesh (SI units), its groups and its instruments.
pub fn scene_warnings(mesh: &TetMesh, groups: &[ConstraintGroup], instruments: &[Instrument]) -> Vec<SceneWarning> {
    let mut w = Vec::new();
    let n = mesh.num_nodes();
    if n == 0 || mesh.tets.is_empty() {
        return w;
    }
    let (lo, hi) = mesh.bounds();
    let size_m = ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt();
    if !(size_m >= PLAUSIBLE_SIZE_M.0 && size_m <= PLAUSIBLE_SIZE_M.1) {
        w.push(SceneWarning::ImplausibleSize { size_m });
    }
    if groups.iter().all(|g| g.nodes.is_empty()) {
        w.push(SceneWarning::NoGroup);
    } else {
        let comps = components(mesh);
        let mut held = vec![false; comps.count];
        for &node in groups.iter().flat_map(|g| &g.nodes) {
            if let Some(&c) = comps.of_node.get(node as usize)
                && c != u32::MAX
            {
                held[c as usize] = true;
            }
        }
        for (c, ok) in held.iter().enumerate() {
            if !ok {
                let nodes = comps.of_node.iter().filter(|&&k| k as usize == c).count();
                w.push(SceneWarning::FreeBody { body: c + 1, nodes });
            }
        }
    }
    for g in groups {
        if g.nodes.len() as f64 > MOST_NODES_FRACTION * n as f64 {
            w.push(SceneWarning::GroupHoldsMost { name: g.name.clone(), nodes: g.nodes.len(), of: n });
        }
    }
    if instruments.is_empty() {
        w.push(SceneWarning::NoInstrument);
        return w;
    }
    let surface = crate::contact::surface_nodes(n, &mesh.tets, &vec![1.0; mesh.num_tets()]);
    for inst in instruments {
        let largest = inst.length_m.max(inst.width_m).max(inst.thickness_m);
        let smallest = inst.length_m.min(inst.width_m).min(inst.thickness_m);
        let start = inst.motion.pose(0.0);
        let finite = start.position_m.iter().chain(&start.orientation).all(|x| x.is_finite());
        // Sizes or poses the scene's check refuses: the geometry queries below would not mean
        // anything (and parry's fail on sizes like 1e300).
        if !(finite && smallest > 0.0 && largest <= super::MAX_SCENE_MULTIPLE * size_m) {
            continue;
        }
        if largest > size_m {
            w.push(SceneWarning::InstrumentLargerThanTissue {
                name: inst.name.clone(),
                size_m: largest,
                tissue_m: size_m,
            });
        }
        let inside = surface.iter().filter(|&&k| inst.contains(0.0, mesh.rest[k as usize])).count();
        let centre_inside = inside_volume(mesh, inst.motion.pose(0.0).position_m);
        if inside > 0 || centre_inside {
            w.push(SceneWarning::InstrumentInside { name: inst.name.clone(), surface_nodes: inside, centre_inside });
        }
        let horizon_s = match &inst.motion {
            InstrumentMotion::Keyframes(k) => k.last().map_or(0.0, |k| k.time_s.max(0.0)),
            InstrumentMotion::Live(_) => continue, // moved by the trainee
            _ => REACH_HORIZON_S,
        };
        let samples = 600;
        let closest_m = (0..=samples)
            .map(|i| {
                let p = inst.motion.pose(horizon_s * i as f64 / samples as f64).position_m;
                let d2: f64 = (0..3).map(|k| (lo[k] - p[k]).max(p[k] - hi[k]).max(0.0).powi(2)).sum();
                d2.sqrt() - inst.reach_m()
            })
            .fold(f64::INFINITY, f64::min);
        if closest_m > 0.0 {
            w.push(SceneWarning::NeverReaches { name: inst.name.clone(), closest_m, horizon_s });
        }
    }
    w
}

/// Whether `p` is inside some tetrahedron of the mesh (barycentric coordinates all >= 0).
fn inside_volume(mesh: &TetMesh, p: [f64; 3]) -> bool {
    mesh.tets.iter().any(|t| {
        let x = t.map(|k| mesh.rest[k as usize]);
        let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let det = |a: [f64; 3], b: [f64; 3], c: [f64; 3]| {
            a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0])
        };
        let (e1, e2, e3, q) = (sub(x[1], x[0]), sub(x[2], x[0]), sub(x[3], x[0]), sub(p, x[0]));
        let d = det(e1, e2, e3);
        if d == 0.0 {
            return false;
        }
        let (l1, l2, l3) = (det(q, e2, e3) / d, det(e1, q, e3) / d, det(e1, e2, q) / d);
        l1 >= 0.0 && l2 >= 0.0 && l3 >= 0.0 && l1 + l2 + l3 <= 1.0
    })
}

/// Connected components of a mesh (nodes sharing a tetrahedron).
pub struct Components {
    /// Component of each node (`u32::MAX` for a node in no tetrahedron).
    pub of_node: Vec<u32>,
    /// How many.
    pub count: usize,
}

/// The connected components of `mesh`'s tetrahedra (union-find over their nodes).
pub fn components(mesh: &TetMesh) -> Components {
    components_of(mesh.num_nodes(), &mesh.tets)
}

/// [`components`] of the tetrahedra `tets` over `n` nodes.
pub fn components_of(n: usize, tets: &[[u32; 4]]) -> Components {
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    for t in tets {
        for k in 1..4 {
            let (a, b) = (find(&mut parent, t[0]), find(&mut parent, t[k]));
            if a != b {
                parent[a as usize] = b;
            }
        }
    }
    let mut used = vec![false; n];
    tets.iter().flatten().for_each(|&i| used[i as usize] = true);
    let mut label = vec![u32::MAX; n];
    let mut count = 0;
    let mut of_node = vec![u32::MAX; n];
    for i in 0..n {
        if used[i] {
            let r = find(&mut parent, i as u32) as usize;
            if label[r] == u32::MAX {
                label[r] = count;
                count += 1;
            }
            of_node[i] = label[r];
        }
    }
    Components { of_node, count: count as usize }
}
