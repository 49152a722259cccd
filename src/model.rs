//! A scene's immutable simulation data: the mesh with its per-element precompute (gradients,
//! volumes, Lame-scaled coefficients), lumped masses, the matrix pattern and reduction lists.
//! Built once per scene; the step reads it and never changes it.

use thiserror::Error;

pub use crate::element::StiffnessCoef;
use crate::element::{self, PAIRS};
use crate::material::{Material, MaterialError};
use crate::mesh::{MeshError, TetMesh};
use crate::sparse::{BlockCsr, ReductionLists};
use crate::step::Energy;

/// Why a model could not be built.
#[derive(Debug, Error)]
pub enum ModelError {
    /// The mesh failed validation.
    #[error("mesh: {0}")]
    Mesh(#[from] MeshError),
    /// A material is out of range.
    #[error("{0}")]
    Material(#[from] MaterialError),
    /// Precomputed parts that do not fit the mesh (a stored model).
    #[error("{what}: {got} values for {expected}")]
    Inconsistent {
        /// Which part.
        what: &'static str,
        /// How many it has.
        got: usize,
        /// What the mesh needs.
        expected: String,
    },
    /// A stored part that is not what the mesh and materials give (a package written wrong,
    /// or edited): the part, the first item that differs and by how much.
    #[error("{what}: {detail}")]
    Stored {
        /// Which item ("element 17", "node 4", "stiffness_scale").
        what: String,
        /// What differs.
        detail: String,
    },
    /// The stored matrix pattern or reduction lists do not fit the mesh.
    #[error("{array}: {what}")]
    Lists {
        /// The array (package name).
        array: &'static str,
        /// What is wrong.
        what: String,
    },
    /// A tetrahedron names a region with no material.
    #[error("tetrahedron {tet}: region {region} has no material (the scene defines {materials})")]
    MissingMaterial {
        /// The tetrahedron.
        tet: usize,
        /// Its region.
        region: u16,
        /// How many materials there are.
        materials: usize,
    },
}

/// Per-element constants of the corotational kernels (METHOD 10): 4 gradients, `V lambda`,
/// `V mu` and the 10 values `V mu (g_a . g_b)` (25 numbers) instead of the 78 values of `K0_e`:
/// each rotated block `R K0_ab R^T` is rebuilt from them in about 20 multiply-adds.
#[derive(Clone, Debug, Default)]
pub struct ElementConstants {
    /// Shape-function gradients `g_0..g_3`.
    pub grads: Vec<[[f64; 3]; 4]>,
    /// Rest volume.
    pub volume: Vec<f64>,
    /// Stiffness coefficients, packed so that assembly reads one record per element.
    pub coef: Vec<StiffnessCoef>,
}

/// Everything precomputed for a scene.
#[derive(Clone, Debug)]
pub struct Model {
    /// The mesh (rest configuration).
    pub mesh: TetMesh,
    /// Materials, indexed by region id.
    pub materials: Vec<Material>,
    /// Per-element constants.
    pub elements: ElementConstants,
    /// Lumped mass per node, kg.
    pub mass: Vec<f64>,
    /// Pattern of the global matrix (values unused).
    pub pattern: BlockCsr,
    /// Reduction lists for the matrix and for nodal vectors.
    pub lists: ReductionLists,
    /// The largest mean diagonal entry of the rest stiffness over the nodes, N/m: the scale of
    /// the CG residual floor.
    pub stiffness_scale: f64,
    /// Diagonal of the rest bounding box, metres.
    pub size_m: f64,
}

/// Everything [`Model::new`] computes, as stored (a package): [`Model::from_parts`] checks
/// that the parts fit each other instead of computing them again.
#[derive(Clone, Debug)]
pub struct ModelParts {
    /// The mesh.
    pub mesh: TetMesh,
    /// Materials, by region.
    pub materials: Vec<Material>,
    /// Per-element constants.
    pub elements: ElementConstants,
    /// Lumped mass per node, kg.
    pub mass: Vec<f64>,
    /// Pattern of the global matrix.
    pub pattern: BlockCsr,
    /// Reduction lists.
    pub lists: ReductionLists,
    /// [`Model::stiffness_scale`].
    pub stiffness_scale: f64,
    /// [`Model::size_m`].
    pub size_m: f64,
}

impl Model {
    /// A model from stored parts: validates the mesh and materials, that every region has a
    /// material, and that the per-element and per-node arrays and the pattern have the mesh's
    /// sizes. Index ranges inside the lists are the reader's to check (it names the array).
    pub fn from_parts(p: ModelParts) -> Result<Model, ModelError> {
        p.mesh.validate()?;
        for (i, m) in p.materials.iter().enumerate() {
            m.validate(i)?;
        }
        if let Some((tet, &region)) = p.mesh.region.iter().enumerate().find(|(_, r)| **r as usize >= p.materials.len())
        {
            return Err(ModelError::MissingMaterial { tet, region, materials: p.materials.len() });
        }
        let (n, ne) = (p.mesh.num_nodes(), p.mesh.num_tets());
        let tets = || format!("{ne} tetrahedra");
        let sizes = [
            ("element gradients", p.elements.grads.len(), ne, tets()),
            ("element volumes", p.elements.volume.len(), ne, tets()),
            ("stiffness coefficients", p.elements.coef.len(), ne, tets()),
            ("masses", p.mass.len(), n, format!("{n} nodes")),
            ("pattern rows", p.pattern.nrows, n, format!("{n} nodes")),
            ("node lists", p.lists.node_ptr.len(), n + 1, format!("{n} nodes (+1)")),
        ];
        if let Some((what, got, _, expected)) = sizes.into_iter().find(|(_, got, want, _)| got != want) {
            return Err(ModelError::Inconsistent { what, got, expected });
        }
        check_stored(&p)?;
        Ok(Model {
            mesh: p.mesh,
            materials: p.materials,
            elements: p.elements,
            mass: p.mass,
            pattern: p.pattern,
            lists: p.lists,
            stiffness_scale: p.stiffness_scale,
            size_m: p.size_m,
        })
    }

    /// Validates the mesh and materials and precomputes everything the step needs.
    pub fn new(mesh: TetMesh, materials: Vec<Material>) -> Result<Model, ModelError> {
        mesh.validate()?;
        for (i, m) in materials.iter().enumerate() {
            m.validate(i)?;
        }
        let el = element_constants(&mesh, &materials)?;
        let mass = lumped_masses(&mesh, &materials, &el.volume, |_| 1.0);
        let (pattern, lists) = ReductionLists::build(mesh.num_nodes(), &mesh.tets);
        let (stiffness_scale, size_m) = scales(&mesh, &el);
        Ok(Model { mesh, materials, elements: el, mass, pattern, lists, stiffness_scale, size_m })
    }

    /// Number of nodes.
    pub fn num_nodes(&self) -> usize {
        self.mesh.num_nodes()
    }

    /// Whether any region can fracture (has a threshold): the scene's fracture stage exists.
    pub fn can_fracture(&self) -> bool {
        self.materials.iter().any(|m| m.fracture_threshold_pa.is_some())
    }

    /// Number of tetrahedra.
    pub fn num_tets(&self) -> usize {
        self.mesh.num_tets()
    }

    /// The CG residual floor for a system `c_k K + c_m M` whose unknown is a displacement
    /// (`per_time_s = 1`) or a velocity (`per_time_s = dt`): the residual of an error of
    /// `relative * size_m` in every DOF. The CPU uses `relative = max(1e-4 tol, 1e-14)` for a
    /// solve to `tol` ([`crate::backend::cpu::FLOOR_PER_TOL`]), the GPU (f32) `1e-10`.
    pub fn residual_floor(&self, c_k: f64, c_m: f64, per_time_s: f64, relative: f64) -> f64 {
        let max_mass = self.mass.iter().fold(0.0f64, |m, &v| m.max(v));
        let n = (3 * self.num_nodes()) as f64;
        relative * n.sqrt() * (c_k * self.stiffness_scale + c_m * max_mass) * self.size_m / per_time_s
    }

    /// Lumped node masses of the active elements only (`active[e]` 1 or 0): what removed
    /// tissue leaves. Equal to [`Model::mass`] with every element active.
    pub fn active_mass(&self, active: &[f64]) -> Vec<f64> {
        lumped_masses(&self.mesh, &self.materials, &self.elements.volume, |e| active[e])
    }

    /// Kinetic and corotational elastic energy at positions `x` and velocities `v` (flat, 3 per
    /// node), of the elements with `active[e] = 1`, with node masses `mass`:
    /// `sum_e V_e psi(F_e, R_e) + sum_i m_i |v_i|^2 / 2`, the rotations computed afresh by polar
    /// decomposition. Any backend's positions can be rated (the stability check downloads them).
    pub fn energy(&self, x: &[f64], v: &[f64], active: &[f64], mass: &[f64]) -> Energy {
        use rayon::prelude::*;
        let el = &self.elements;
        // Summed in fixed chunks, then the chunks in order: the same total on any thread count
        // and in any run.
        const CHUNK: usize = 1024;
        let partials: Vec<f64> = self
            .mesh
            .tets
            .par_chunks(CHUNK)
            .enumerate()
            .map(|(c, tets)| {
                let mut sum = 0.0;
                for (k, nodes) in tets.iter().enumerate() {
                    let e = c * CHUNK + k;
                    if active[e] == 0.0 {
                        continue;
                    }
                    let xe = nodes.map(|n| {
                        let k = 3 * n as usize;
                        [x[k], x[k + 1], x[k + 2]]
                    });
                    let f = element::deformation_gradient(&xe, &el.grads[e]);
                    let (r, _) = element::rotation(&f, &mut nalgebra::Matrix3::identity());
                    let (lambda, mu) = (el.coef[e].vl / el.volume[e], el.coef[e].vm / el.volume[e]);
                    sum += active[e] * element::corotated_energy(&f, &r, el.volume[e], lambda, mu);
                }
                sum
            })
            .collect();
        let elastic = partials.iter().sum();
        let kinetic =
            v.chunks_exact(3).zip(mass).map(|(v, m)| 0.5 * m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])).sum();
        Energy { kinetic_j: kinetic, elastic_j: elastic }
    }

    /// Rest positions as a flat vector.
    pub fn rest_flat(&self) -> Vec<f64> {
        self.mesh.rest.iter().flatten().copied().collect()
    }
}

/// The per-element constants of a validated mesh (the region of every element has a material).
fn element_constants(mesh: &TetMesh, materials: &[Material]) -> Result<ElementConstants, ModelError> {
    let ne = mesh.num_tets();
    let mut el = ElementConstants {
        grads: Vec::with_capacity(ne),
        volume: Vec::with_capacity(ne),
        coef: Vec::with_capacity(ne),
    };
    for (t, nodes) in mesh.tets.iter().enumerate() {
        let region = mesh.region[t];
        let mat = materials.get(region as usize).ok_or(ModelError::MissingMaterial {
            tet: t,
            region,
            materials: materials.len(),
        })?;
        let rest = element::rest_element(nodes.map(|n| mesh.rest[n as usize]))
            .ok_or(ModelError::Mesh(MeshError::Degenerate { tet: t, volume: mesh.tet_volume(t), min: 0.0 }))?;
        let (lambda, mu) = mat.lame();
        let g = rest.grads;
        el.coef.push(StiffnessCoef {
            vl: rest.volume * lambda,
            vm: rest.volume * mu,
            gg: PAIRS.map(|(a, b)| rest.volume * mu * (g[a][0] * g[b][0] + g[a][1] * g[b][1] + g[a][2] * g[b][2])),
        });
        el.grads.push(g);
        el.volume.push(rest.volume);
    }
    Ok(el)
}

/// [`Model::stiffness_scale`] and [`Model::size_m`].
fn scales(mesh: &TetMesh, el: &ElementConstants) -> (f64, f64) {
    // Mean diagonal of K_aa = V (lambda + 2 mu) |g_a|^2 / 3 + ... : tr(K_aa)/3 summed per node.
    let mut kdiag = vec![0.0; mesh.num_nodes()];
    for (t, nodes) in mesh.tets.iter().enumerate() {
        let c = &el.coef[t];
        for (a, &n) in nodes.iter().enumerate() {
            let g = el.grads[t][a];
            let g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
            kdiag[n as usize] += ((c.vl + c.vm) * g2 + 3.0 * c.gg[element::pair_index(a, a)]) / 3.0;
        }
    }
    let stiffness_scale = kdiag.iter().fold(0.0f64, |m, &k| m.max(k));
    let (lo, hi) = mesh.bounds();
    let size_m = ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt();
    (stiffness_scale, size_m)
}

/// How far stored precomputed values may be from what this build computes from the same mesh
/// and materials, relative to the item's scale: a writer on another platform or compiler rounds
/// differently (a few ulps), a corrupted or edited value is off by far more.
pub const STORED_REL_TOL: f64 = 1e-9;

/// Largest `|a - b|` over the largest `|b|` of an item (0 when both are 0, infinite when a
/// value is not finite).
fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let diff =
        a.iter().zip(b).fold(0.0f64, |m, (x, y)| if (x - y).is_nan() { f64::INFINITY } else { m.max((x - y).abs()) });
    if diff == 0.0 { 0.0 } else { diff / scale }
}

/// Recomputes what a package stores from its mesh and materials (O(elements), no matrix) and
/// checks the stored parts against it: the gradients (which then sum to zero and invert the rest
/// edges), volumes (`|det Dm| / 6`), stiffness coefficients, lumped masses (which then total
/// `rho V`), the two scales, and the pattern and reduction lists' meaning.
fn check_stored(p: &ModelParts) -> Result<(), ModelError> {
    let el = element_constants(&p.mesh, &p.materials)?;
    let differs = |what: String, part: &str, d: f64| ModelError::Stored {
        what,
        detail: format!(
            "stored {part}: off by {d:.3e} (relative) from what the rest positions and materials give (expected within {STORED_REL_TOL:e})"
        ),
    };
    for e in 0..p.mesh.num_tets() {
        let flat = |g: &[[f64; 3]; 4]| -> [f64; 12] { std::array::from_fn(|k| g[k / 3][k % 3]) };
        let d = rel_diff(&flat(&p.elements.grads[e]), &flat(&el.grads[e]));
        if !(d <= STORED_REL_TOL) {
            return Err(differs(format!("element {e}"), "gradients", d));
        }
        let d = rel_diff(&[p.elements.volume[e]], &[el.volume[e]]);
        if !(d <= STORED_REL_TOL) {
            return Err(differs(format!("element {e}"), "volume", d));
        }
        let coef = |c: &StiffnessCoef| -> [f64; 12] {
            std::array::from_fn(|k| if k < 2 { [c.vl, c.vm][k] } else { c.gg[k - 2] })
        };
        let d = rel_diff(&coef(&p.elements.coef[e]), &coef(&el.coef[e]));
        if !(d <= STORED_REL_TOL) {
            return Err(differs(format!("element {e}"), "stiffness coefficients", d));
        }
    }
    let mass = lumped_masses(&p.mesh, &p.materials, &el.volume, |_| 1.0);
    for (n, (a, b)) in p.mass.iter().zip(&mass).enumerate() {
        let d = rel_diff(&[*a], &[*b]);
        if !(d <= STORED_REL_TOL) {
            return Err(differs(format!("node {n}"), "mass", d));
        }
    }
    let (stiffness_scale, size_m) = scales(&p.mesh, &el);
    for (what, a, b) in [("stiffness_scale", p.stiffness_scale, stiffness_scale), ("size_m", p.size_m, size_m)] {
        let d = rel_diff(&[a], &[b]);
        if !(d <= STORED_REL_TOL) {
            return Err(differs(what.into(), "value", d));
        }
    }
    p.lists.check(&p.pattern, &p.mesh.tets).map_err(|(array, what)| ModelError::Lists { array, what })
}

/// Lumped node masses: each node gets a quarter of `rho V` of every element around it, times
/// the element's `weight` (1 for the model's masses, the mask value for the active ones).
fn lumped_masses(mesh: &TetMesh, materials: &[Material], volume: &[f64], weight: impl Fn(usize) -> f64) -> Vec<f64> {
    let mut mass = vec![0.0; mesh.num_nodes()];
    for (e, nodes) in mesh.tets.iter().enumerate() {
        let density = materials[mesh.region[e] as usize].density_kg_per_m3;
        let m = 0.25 * density * volume[e] * weight(e);
        for &n in nodes {
            mass[n as usize] += m;
        }
    }
    mass
}
