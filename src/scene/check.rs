//! The one check of a scene's values, shared by `compile` (a scenario source) and the package
//! reader, so that a package a reader would refuse is never written and a package edited or
//! written by another tool is held to the same rules: finite numbers, positive sizes, unit
//! quaternions, increasing keyframe times, unique names, node indices in range.

use super::SceneSpec;
use crate::constraints::{ConstraintGroup, Motion};
use crate::contact::{Friction, Instrument, InstrumentMotion, InstrumentPose};

/// An instrument's sizes and a pose's distance from the tissue are bounded by this many scene
/// sizes (the rest mesh's bounding-box diagonal): a blade 100 times the scene, or a pose 100
/// scenes away, is a unit or data error, and sizes like 1e300 make the contact geometry fail.
pub const MAX_SCENE_MULTIPLE: f64 = 100.0;

/// How far a stored quaternion's norm may be from 1 (writers store normalised ones; an edited or
/// corrupted one is off by far more).
pub const QUATERNION_NORM_TOL: f64 = 1e-6;

/// A scene value out of range: the field (a path like `instruments[1].motion.keyframes[2].time_s`)
/// and what was expected.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{field}: {what}")]
pub struct SpecError {
    /// The field.
    pub field: String,
    /// The value and what was expected.
    pub what: String,
}

fn err(field: impl Into<String>, what: impl Into<String>) -> SpecError {
    SpecError { field: field.into(), what: what.into() }
}

fn finite(field: &str, v: &[f64]) -> Result<(), SpecError> {
    match v.iter().find(|x| !x.is_finite()) {
        Some(x) => Err(err(field, format!("{x} in {v:?}: expected finite values"))),
        None => Ok(()),
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn axis(field: &str, v: [f64; 3]) -> Result<(), SpecError> {
    finite(field, &v)?;
    if norm(&v) == 0.0 {
        return Err(err(field, "the zero vector: expected a direction"));
    }
    Ok(())
}

struct Bounds {
    centre: [f64; 3],
    size_m: f64,
}

impl Bounds {
    fn position(&self, field: &str, p: [f64; 3]) -> Result<(), SpecError> {
        finite(field, &p)?;
        let d = norm(&[p[0] - self.centre[0], p[1] - self.centre[1], p[2] - self.centre[2]]);
        if d > MAX_SCENE_MULTIPLE * self.size_m {
            return Err(err(
                field,
                format!(
                    "{p:?} m is {d:.3e} m from the tissue's centre, over {MAX_SCENE_MULTIPLE} times the scene's size ({:.3e} m): wrong units or a corrupt value?",
                    self.size_m
                ),
            ));
        }
        Ok(())
    }

    fn pose(&self, field: &str, p: &InstrumentPose) -> Result<(), SpecError> {
        self.position(&format!("{field}.position_m"), p.position_m)?;
        let q = p.orientation;
        finite(&format!("{field}.orientation"), &q)?;
        let n = norm(&q);
        if (n - 1.0).abs() > QUATERNION_NORM_TOL {
            return Err(err(
                format!("{field}.orientation"),
                format!(
                    "quaternion {q:?} has norm {n}: expected a unit quaternion [w, x, y, z] (within {QUATERNION_NORM_TOL:e})"
                ),
            ));
        }
        Ok(())
    }
}

/// The longest scene name, bytes (it names files: `NAME.pvd` beside a run's CSV).
pub const MAX_SCENE_NAME_BYTES: usize = 200;

/// A scene's name names files in the output folder (`fissure run --vtu` writes `NAME.pvd`), so
/// it is one plain file name: not empty, no path separator, not `.` or `..` nor starting with
/// a dot (a hidden file), no control character (one would also reach a terminal raw), and at
/// most [`MAX_SCENE_NAME_BYTES`]. A name `/tmp/x` or `../../x` wrote the collection outside the
/// output folder. A package made here is opened on Windows too: none of `<>:"|?*`, no dot or
/// space at the end, and not a device name (`CON`, `NUL`, `COM1`, `lpt9.case`, `CONIN$`, ...).
fn scene_name(name: &str) -> Result<(), SpecError> {
    let refuse = |why: String| Err(err("name", format!("{name:?}: {why}; expected a plain file name")));
    if name.trim().is_empty() {
        return refuse("an empty name".into());
    }
    if name.len() > MAX_SCENE_NAME_BYTES {
        return refuse(format!("{} bytes, over {MAX_SCENE_NAME_BYTES}", name.len()));
    }
    if name.starts_with('.') {
        return refuse("starts with a dot (a hidden file, or a path)".into());
    }
    if let Some(c) = name.chars().find(|c| c.is_control() || matches!(c, '/' | '\\')) {
        return refuse(format!("holds {c:?} (a path separator or a control character)"));
    }
    // A package made here is opened on Windows too, where these do not make a file name.
    if let Some(c) = name.chars().find(|c| matches!(c, '<' | '>' | ':' | '"' | '|' | '?' | '*')) {
        return refuse(format!("holds {c:?}, which Windows does not allow in a file name"));
    }
    if name.ends_with(['.', ' ']) {
        return refuse("ends in a dot or a space, which Windows drops from a file name".into());
    }
    let stem = name.split('.').next().unwrap_or_default().trim_end();
    // Windows's reserved device names, with or without a suffix (its documentation lists
    // COM0-9 and LPT0-9 and the superscript digits 1-3 after them).
    let device = |s: &str| {
        let upper = s.to_uppercase();
        let port = ["COM", "LPT"].iter().find_map(|p| upper.strip_prefix(p));
        matches!(upper.as_str(), "CON" | "PRN" | "AUX" | "NUL" | "CONIN$" | "CONOUT$")
            || port.is_some_and(|d| {
                let mut c = d.chars();
                matches!((c.next(), c.next()), (Some('0'..='9' | '¹' | '²' | '³'), None))
            })
    };
    if device(stem) {
        return refuse(format!("'{stem}' is a device name on Windows, not a file name there"));
    }
    Ok(())
}

impl SceneSpec {
    /// Checks every value the model's own checks do not: the solver settings, the groups, the
    /// instruments and the stored surface nodes. The mesh, materials and precomputed arrays are
    /// [`crate::model::Model`]'s to check (when it is built or read).
    pub fn check(&self) -> Result<(), SpecError> {
        scene_name(&self.name)?;
        self.settings.validate().map_err(|e| err(format!("solver.{}", e.field), e.to_string()))?;
        let n = self.model.num_nodes();
        let (lo, hi) = self.model.mesh.bounds();
        let bounds = Bounds { centre: std::array::from_fn(|k| 0.5 * (lo[k] + hi[k])), size_m: self.model.size_m };
        let mut names: Vec<(String, String)> = Vec::new();
        let mut name = |field: String, name: &str| -> Result<(), SpecError> {
            if name.trim().is_empty() {
                return Err(err(field, "an empty name"));
            }
            if let Some(c) = name.chars().find(|c| c.is_control()) {
                return Err(err(field, format!("{name:?} holds the control character {c:?}")));
            }
            if let Some((_, other)) = names.iter().find(|(n, _)| n == name) {
                return Err(err(field, format!("'{name}' is also the name of {other}: names must be unique")));
            }
            names.push((name.to_string(), field.split('.').next().unwrap_or_default().to_string()));
            Ok(())
        };
        for (i, g) in self.groups.iter().enumerate() {
            let f = format!("groups[{i}] '{}'", g.name);
            name(format!("groups[{i}].name"), &g.name)?;
            check_group(&f, g, n, &bounds)?;
        }
        for (i, ins) in self.instruments.iter().enumerate() {
            let f = format!("instruments[{i}] '{}'", ins.name);
            name(format!("instruments[{i}].name"), &ins.name)?;
            check_instrument(&f, ins, &bounds)?;
        }
        if let Some(s) = &self.surface_nodes
            && let Some((k, &v)) = s.iter().enumerate().find(|(_, v)| **v as usize >= n)
        {
            return Err(err("surface_nodes", format!("entry {k} = {v}: expected a node index < {n}")));
        }
        Ok(())
    }
}

fn check_group(f: &str, g: &ConstraintGroup, n: usize, bounds: &Bounds) -> Result<(), SpecError> {
    if let Some((k, &v)) = g.nodes.iter().enumerate().find(|(_, v)| **v as usize >= n) {
        return Err(err(format!("{f}.nodes"), format!("entry {k} = {v}: expected a node index < {n}")));
    }
    if !g.targets_m.is_empty() && g.targets_m.len() != g.nodes.len() {
        return Err(err(
            format!("{f}.targets_m"),
            format!("{} targets for {} nodes: expected one per node, or none", g.targets_m.len(), g.nodes.len()),
        ));
    }
    for (k, t) in g.targets_m.iter().enumerate() {
        bounds.position(&format!("{f}.targets_m[{k}]"), *t)?;
    }
    finite(&format!("{f}.torque_point_m"), &g.torque_point_m)?;
    match g.motion {
        Motion::Fixed => {}
        Motion::Translate { velocity_m_per_s } => finite(&format!("{f}.motion.velocity_m_per_s"), &velocity_m_per_s)?,
        Motion::Rotate { centre_m, axis: a, rate_rad_per_s } => {
            finite(&format!("{f}.motion.centre_m"), &centre_m)?;
            axis(&format!("{f}.motion.axis"), a)?;
            finite(&format!("{f}.motion.rate_rad_per_s"), &[rate_rad_per_s])?;
        }
    }
    for (k, s) in g.sliding.iter().enumerate() {
        let sf = format!("{f}.sliding[{k}]");
        if s.node as usize >= n {
            return Err(err(format!("{sf}.node"), format!("{}: expected a node index < {n}", s.node)));
        }
        finite(&format!("{sf}.anchor_m"), &s.anchor_m)?;
        finite(&format!("{sf}.friction_n"), &s.friction_n)?;
        let len = norm(&s.normal);
        if !((len - 1.0).abs() <= QUATERNION_NORM_TOL) {
            return Err(err(
                format!("{sf}.normal"),
                format!("{:?} has length {len}: expected a unit vector", s.normal),
            ));
        }
        if !(s.stiffness_n_per_m.is_finite() && s.stiffness_n_per_m > 0.0) {
            return Err(err(
                format!("{sf}.stiffness_n_per_m"),
                format!("{}: expected finite and > 0", s.stiffness_n_per_m),
            ));
        }
    }
    Ok(())
}

fn check_instrument(f: &str, ins: &Instrument, bounds: &Bounds) -> Result<(), SpecError> {
    let max = MAX_SCENE_MULTIPLE * bounds.size_m;
    for (field, v) in [("length_m", ins.length_m), ("width_m", ins.width_m), ("thickness_m", ins.thickness_m)] {
        if !(v.is_finite() && v > 0.0 && v <= max) {
            return Err(err(
                format!("{f}.{field}"),
                format!("{v:e} m: expected > 0 and at most {MAX_SCENE_MULTIPLE} times the scene's size ({max:.3e} m)"),
            ));
        }
    }
    let m = format!("{f}.motion");
    match &ins.motion {
        InstrumentMotion::Keyframes(k) => {
            if k.is_empty() {
                return Err(err(format!("{m}.keyframes"), "no keyframes: expected at least one"));
            }
            for (i, kf) in k.iter().enumerate() {
                finite(&format!("{m}.keyframes[{i}].time_s"), &[kf.time_s])?;
                if i > 0 && !(kf.time_s > k[i - 1].time_s) {
                    return Err(err(
                        format!("{m}.keyframes[{i}].time_s"),
                        format!("{} s after {} s: expected strictly increasing times", kf.time_s, k[i - 1].time_s),
                    ));
                }
                bounds.pose(&format!("{m}.keyframes[{i}].pose"), &kf.pose)?;
            }
        }
        InstrumentMotion::Velocity { start, velocity_m_per_s, angular_velocity_rad_per_s } => {
            bounds.pose(&format!("{m}.start"), start)?;
            finite(&format!("{m}.velocity_m_per_s"), velocity_m_per_s)?;
            finite(&format!("{m}.angular_velocity_rad_per_s"), angular_velocity_rad_per_s)?;
        }
        InstrumentMotion::Pivot { start, pivot_m, axis: a, rate_rad_per_s } => {
            bounds.pose(&format!("{m}.start"), start)?;
            bounds.position(&format!("{m}.pivot_m"), *pivot_m)?;
            axis(&format!("{m}.axis"), *a)?;
            finite(&format!("{m}.rate_rad_per_s"), &[*rate_rad_per_s])?;
        }
        InstrumentMotion::Live(p) => bounds.pose(&format!("{m}.live"), p)?,
    }
    if let Friction::Coulomb(mu) = ins.friction
        && !(mu.is_finite() && mu >= 0.0)
    {
        return Err(err(format!("{f}.friction"), format!("Coulomb coefficient {mu}: expected finite and >= 0")));
    }
    Ok(())
}
