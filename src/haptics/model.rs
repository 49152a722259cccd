//! The local contact model one physics step leaves for the haptic loop:
//! `f(p, t) = f_k + S_k (p - p_k) + r_k (t - t_k)`, plus a one-sided proxy for contact that
//! begins between steps.
//!
//! `S_k` answers "what would the step have given with the instrument elsewhere"; the next step
//! also starts from a tissue that has moved on (it relaxes or loads at the pose it is held at).
//! `r_k` is that drift, measured as what the pose change does not explain: `r_k = (f_k -
//! f_{k-1} - S_{k-1} (p_k - p_{k-1})) / (t_k - t_{k-1})`, kept only while the contact does not
//! change (a capture, a release or a fracture is an event, not a trend: the last trend goes on
//! through it). On the blunt-dissection scene it takes the
//! next-step prediction error from 2.7% (median) to 0.03% (see `fissure haptics`).

use serde::{Deserialize, Serialize};

use super::DeviceLimits;

/// Contact that has not begun yet: the nearest tissue surface node to a blade without contact
/// nodes, so that a push between two physics steps meets a surface instead of passing through
/// it unfelt. While the blade is within `gap_m` of it, nothing is felt; past it, a one-sided
/// spring pushes the blade back along `normal`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Proxy {
    /// Unit vector from the node to the blade's nearest surface point (the way out), world.
    pub normal: [f64; 3],
    /// Distance between them at the model's pose, metres (> 0: apart).
    pub gap_m: f64,
    /// Stiffness of the one-sided spring, N/m.
    pub stiffness_n_per_m: f64,
}

impl Proxy {
    /// Force on the blade at a translation `dp` from the model's pose, newtons.
    pub fn force_at(&self, dp: [f64; 3]) -> [f64; 3] {
        let n = self.normal;
        let gap = self.gap_m + n[0] * dp[0] + n[1] * dp[1] + n[2] * dp[2];
        if gap >= 0.0 {
            return [0.0; 3];
        }
        n.map(|c| -gap * self.stiffness_n_per_m * c)
    }
}

/// What the haptic loop renders for one instrument between two physics steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LocalModel {
    /// The physics step it comes from.
    pub step: u64,
    /// The instrument's translation at that step, metres.
    pub position_m: [f64; 3],
    /// Loop time at which that pose was read, seconds (`t_k`).
    pub pose_time_s: f64,
    /// `r_k`: the force's drift at a held pose, newtons per second of loop time.
    pub drift_n_per_s: [f64; 3],
    /// The drift is extrapolated this far past `t_k` at most, seconds (two physics periods).
    pub horizon_s: f64,
    /// The reaction force of that step on the instrument, newtons.
    pub force_n: [f64; 3],
    /// Its torque about the instrument's origin, N m (held between steps).
    pub torque_n_m: [f64; 3],
    /// `dF / dp`, N/m: the step's condensed stiffness, symmetrised and clamped to the device
    /// ([`LocalModel::new`]).
    pub stiffness_n_per_m: [[f64; 3]; 3],
    /// Contact that may begin before the next step (only for a blade without contact nodes).
    pub proxy: Option<Proxy>,
    /// `S` symmetrised but not clamped, N/m (for the logs: how much the clamp took; the drift
    /// is measured against the model as rendered, clamp included).
    pub unclamped_n_per_m: [[f64; 3]; 3],
    /// The rotation's part, for a device whose rotation is read (a 6-DOF model); `None`: the
    /// model is translational and its torque is held.
    pub rotation: Option<Rotational>,
}

/// The rotational part of a 6-DOF local model: with `dtheta` the rotation vector from the
/// model's orientation to the device's, `f += force_per_rad dtheta` and `tau = tau_k +
/// torque_per_m dp + torque_per_rad dtheta`. Symmetrised and clamped with the translation
/// ([`LocalModel::with_rotation`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rotational {
    /// The instrument's orientation at the model's step, unit quaternion `[w, x, y, z]`.
    pub orientation: [f64; 4],
    /// `dF / dtheta`, N / rad.
    pub force_per_rad: [[f64; 3]; 3],
    /// `dtau / dp`, N m / m.
    pub torque_per_m: [[f64; 3]; 3],
    /// `dtau / dtheta`, N m / rad.
    pub torque_per_rad: [[f64; 3]; 3],
    /// The torque's drift at a held pose, N m per second of loop time (as the force's,
    /// [`LocalModel::drift_n_per_s`]).
    pub torque_drift_n_m_per_s: [f64; 3],
}

/// The rotation vector (radians, world axes) that turns orientation `from` into `to` (unit
/// quaternions `[w, x, y, z]`): `to = exp(theta) from`.
pub fn rotation_between(from: [f64; 4], to: [f64; 4]) -> [f64; 3] {
    // d = to * conj(from)
    let (a, b) = (to, [from[0], -from[1], -from[2], -from[3]]);
    let mut d = [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ];
    if d[0] < 0.0 {
        d = d.map(|v| -v);
    }
    let s = (d[1] * d[1] + d[2] * d[2] + d[3] * d[3]).sqrt();
    if s < 1e-300 {
        return [0.0; 3];
    }
    let angle = 2.0 * s.atan2(d[0]);
    [d[1] * angle / s, d[2] * angle / s, d[3] * angle / s]
}

impl LocalModel {
    /// A model from a step's reaction and condensed stiffness. `S` is symmetrised and its
    /// eigenvalues clamped to `[-max_stiffness, 0]`: a positive one would make the model push
    /// the device along its motion (an active, energy-creating spring), and one stiffer than
    /// the device can render stably would make the loop ring.
    pub fn new(
        step: u64,
        position_m: [f64; 3],
        pose_time_s: f64,
        force_n: [f64; 3],
        torque_n_m: [f64; 3],
        stiffness_n_per_m: [[f64; 3]; 3],
        limits: &DeviceLimits,
    ) -> Self {
        let s = nalgebra::Matrix3::from_fn(|i, j| 0.5 * (stiffness_n_per_m[i][j] + stiffness_n_per_m[j][i]));
        let s = if s.iter().all(|v| v.is_finite()) { s } else { nalgebra::Matrix3::zeros() };
        let mut eig = s.symmetric_eigen();
        for l in eig.eigenvalues.iter_mut() {
            *l = l.clamp(-limits.max_stiffness_n_per_m, 0.0);
        }
        let c = eig.recompose();
        let unclamped = std::array::from_fn(|i| std::array::from_fn(|j| s[(i, j)]));
        Self {
            step,
            position_m,
            pose_time_s,
            drift_n_per_s: [0.0; 3],
            horizon_s: 0.0,
            force_n,
            torque_n_m,
            stiffness_n_per_m: std::array::from_fn(|i| std::array::from_fn(|j| c[(i, j)])),
            proxy: None,
            unclamped_n_per_m: unclamped,
            rotation: None,
        }
    }

    /// The model with its rotational part, from the step's 6x6 condensed stiffness `k`
    /// (`d(F, tau) / d(p, theta)`, [`crate::haptics::CondensedWrench`]) at `orientation`. The
    /// whole is symmetrised (the load terms' antisymmetric part is dropped: the renderer needs
    /// a potential) and, with a rotation weighed as a translation of `L theta`
    /// ([`DeviceLimits::rotation_length_m`]), its eigenvalues clamped to `[-max_stiffness,
    /// 0]`: a conservative spring in pose that the device can render, whose rotational block
    /// is within the rotational limit. The translational block replaces the 3-DOF one.
    pub fn with_rotation(mut self, orientation: [f64; 4], k: [[f64; 6]; 6], limits: &DeviceLimits) -> Self {
        let l = limits.rotation_length_m();
        if !(l > 0.0) || !k.iter().flatten().all(|v| v.is_finite()) {
            return self;
        }
        let w = |i: usize| if i < 3 { 1.0 } else { 1.0 / l };
        let sym = nalgebra::Matrix6::from_fn(|i, j| 0.5 * (k[i][j] + k[j][i]));
        // In (p, L theta): forces (F, tau / L).
        let scaled = nalgebra::Matrix6::from_fn(|i, j| sym[(i, j)] * w(i) * w(j));
        let mut eig = scaled.symmetric_eigen();
        for v in eig.eigenvalues.iter_mut() {
            *v = v.clamp(-limits.max_stiffness_n_per_m, 0.0);
        }
        let c = eig.recompose();
        let back = |i: usize, j: usize| c[(i, j)] / (w(i) * w(j));
        self.stiffness_n_per_m = std::array::from_fn(|i| std::array::from_fn(|j| back(i, j)));
        self.unclamped_n_per_m = std::array::from_fn(|i| std::array::from_fn(|j| sym[(i, j)]));
        self.rotation = Some(Rotational {
            orientation,
            force_per_rad: std::array::from_fn(|i| std::array::from_fn(|j| back(i, 3 + j))),
            torque_per_m: std::array::from_fn(|i| std::array::from_fn(|j| back(3 + i, j))),
            torque_per_rad: std::array::from_fn(|i| std::array::from_fn(|j| back(3 + i, 3 + j))),
            torque_drift_n_m_per_s: [0.0; 3],
        });
        self
    }

    /// The force and torque at pose (`p_m`, `orientation`) and loop time `t_s`: the force of
    /// [`LocalModel::force_at`] plus the rotation's, and the torque (held when the model has
    /// no rotational part).
    pub fn wrench_at(&self, p_m: [f64; 3], orientation: [f64; 4], t_s: f64) -> ([f64; 3], [f64; 3]) {
        let mut f = self.force_at(p_m, t_s);
        let Some(r) = &self.rotation else { return (f, self.torque_n_m) };
        let dp: [f64; 3] = std::array::from_fn(|k| p_m[k] - self.position_m[k]);
        let dth = rotation_between(r.orientation, orientation);
        let mv = |m: &[[f64; 3]; 3], v: [f64; 3]| -> [f64; 3] {
            std::array::from_fn(|i| m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2])
        };
        let (fr, tp, tr) = (mv(&r.force_per_rad, dth), mv(&r.torque_per_m, dp), mv(&r.torque_per_rad, dth));
        for k in 0..3 {
            f[k] += fr[k];
        }
        let dt = (t_s - self.pose_time_s).clamp(0.0, self.horizon_s);
        (f, std::array::from_fn(|k| self.torque_n_m[k] + tp[k] + tr[k] + r.torque_drift_n_m_per_s[k] * dt))
    }

    /// Sets the drift from the model of the step before (`previous`) when the contact did not
    /// change between them (`same_contact`: no node captured or released, no element
    /// removed), else keeps the previous model's (an event is not a trend; the trend goes
    /// on).
    pub fn set_drift(&mut self, previous: &LocalModel, same_contact: bool) {
        let dt = self.pose_time_s - previous.pose_time_s;
        if !(dt > 0.0) {
            return;
        }
        if !same_contact {
            // The trend goes on through an event.
            self.drift_n_per_s = previous.drift_n_per_s;
            if let (Some(r), Some(p)) = (&mut self.rotation, &previous.rotation) {
                r.torque_drift_n_m_per_s = p.torque_drift_n_m_per_s;
            }
            self.horizon_s = 2.0 * dt;
            return;
        }
        // What the pose change alone explains (the previous model without its own drift).
        let orientation = self.rotation.or(previous.rotation).map_or([1.0, 0.0, 0.0, 0.0], |r| r.orientation);
        let mut plain = LocalModel { drift_n_per_s: [0.0; 3], proxy: None, ..*previous };
        if let Some(r) = &mut plain.rotation {
            r.torque_drift_n_m_per_s = [0.0; 3];
        }
        let (explained, explained_torque) = plain.wrench_at(self.position_m, orientation, self.pose_time_s);
        let r: [f64; 3] = std::array::from_fn(|k| (self.force_n[k] - explained[k]) / dt);
        let rt: [f64; 3] = std::array::from_fn(|k| (self.torque_n_m[k] - explained_torque[k]) / dt);
        if r.iter().chain(&rt).all(|v| v.is_finite()) {
            self.drift_n_per_s = r;
            if let (Some(rot), true) = (&mut self.rotation, previous.rotation.is_some()) {
                rot.torque_drift_n_m_per_s = rt;
            }
            self.horizon_s = 2.0 * dt;
        }
    }

    /// The force at translation `p_m` and loop time `t_s`, newtons: `f_k + S (p - p_k) + r (t -
    /// t_k)` (the time clamped to `[t_k, t_k + horizon]`), plus the proxy's push.
    pub fn force_at(&self, p_m: [f64; 3], t_s: f64) -> [f64; 3] {
        let dp: [f64; 3] = std::array::from_fn(|k| p_m[k] - self.position_m[k]);
        let proxy = self.proxy.map_or([0.0; 3], |p| p.force_at(dp));
        let dt = (t_s - self.pose_time_s).clamp(0.0, self.horizon_s);
        std::array::from_fn(|i| {
            let s = &self.stiffness_n_per_m[i];
            self.force_n[i] + s[0] * dp[0] + s[1] * dp[1] + s[2] * dp[2] + self.drift_n_per_s[i] * dt + proxy[i]
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_active_or_too_stiff_direction_is_clamped_and_the_rest_kept() {
        let limits = DeviceLimits { max_stiffness_n_per_m: 500.0, ..DeviceLimits::default() };
        // -100 N/m along x, +50 (active) along y, -2000 (too stiff) along z.
        let s = [[-100.0, 0.0, 0.0], [0.0, 50.0, 0.0], [0.0, 0.0, -2000.0]];
        let m = LocalModel::new(1, [0.0; 3], 0.0, [0.1, 0.0, 0.0], [0.0; 3], s, &limits);
        let f = m.force_at([0.001, 0.001, 0.001], 0.0);
        assert!((f[0] - (0.1 - 0.1)).abs() < 1e-12, "{f:?}");
        assert!(f[1].abs() < 1e-12, "the active direction is dropped: {f:?}");
        assert!((f[2] + 0.5).abs() < 1e-12, "clamped to the device's 500 N/m: {f:?}");
    }

    #[test]
    fn the_drift_is_what_the_last_model_missed_and_only_for_the_same_patch() {
        let limits = DeviceLimits::default();
        let s = [[-10.0, 0.0, 0.0], [0.0; 3], [0.0; 3]];
        let a = LocalModel::new(1, [0.0; 3], 0.0, [0.1, 0.0, 0.0], [0.0; 3], s, &limits);
        // Moved 1 mm: the model says 0.09 N; the step gave 0.095 N 20 ms later.
        let mut b = LocalModel::new(2, [0.001, 0.0, 0.0], 0.02, [0.095, 0.0, 0.0], [0.0; 3], s, &limits);
        b.set_drift(&a, true);
        assert!((b.drift_n_per_s[0] - 0.25).abs() < 1e-9, "{:?}", b.drift_n_per_s);
        // Held there one period on: 0.095 + 0.005; past the horizon it stops growing.
        assert!((b.force_at([0.001, 0.0, 0.0], 0.04)[0] - 0.1).abs() < 1e-12);
        assert!((b.force_at([0.001, 0.0, 0.0], 1.0)[0] - 0.105).abs() < 1e-12);
        let mut c = LocalModel::new(3, [0.001, 0.0, 0.0], 0.04, [0.2, 0.0, 0.0], [0.0; 3], s, &limits);
        c.set_drift(&b, false);
        assert_eq!(c.drift_n_per_s, b.drift_n_per_s, "a capture is not a trend: the last one goes on");
    }

    /// The 6-DOF model: a rotation changes the force and the torque by the clamped blocks; an
    /// active rotational direction is dropped and one stiffer than the device's rotational
    /// limit is cut to it (a rotation weighed as a translation of L theta).
    #[test]
    fn the_rotational_part_follows_the_orientation_within_the_device_limits() {
        let limits = DeviceLimits::default();
        let l = limits.rotation_length_m();
        let mut k = [[0.0; 6]; 6];
        k[0][0] = -100.0;
        // Force along x per radian about y, and the torque about y per metre along x (coupled).
        k[0][4] = 0.05;
        k[4][0] = 0.05;
        k[4][4] = -2e-3;
        // About x: active (+1e-3), dropped. About z: 10 times the device's limit.
        k[3][3] = 1e-3;
        k[5][5] = -10.0 * limits.max_rotational_stiffness_n_m_per_rad;
        let q0 = [1.0, 0.0, 0.0, 0.0];
        let m = LocalModel::new(1, [0.0; 3], 0.0, [0.1, 0.0, 0.0], [0.0, 1e-3, 0.0], [[0.0; 3]; 3], &limits)
            .with_rotation(q0, k, &limits);
        let r = m.rotation.expect("rotational part");
        assert!((r.torque_per_rad[1][1] + 2e-3).abs() < 1e-12 && (r.force_per_rad[0][1] - 0.05).abs() < 1e-12);
        assert!(r.torque_per_rad[0][0].abs() < 1e-15, "the active direction is dropped");
        assert!(
            (r.torque_per_rad[2][2] + limits.max_rotational_stiffness_n_m_per_rad).abs() < 1e-12,
            "cut to the limit"
        );
        assert!((m.stiffness_n_per_m[0][0] + 100.0).abs() < 1e-9 && l > 0.0);
        // Turned by 0.01 rad about y: the force and torque move by the coupling and stiffness.
        let half = 0.005f64;
        let (f, t) = m.wrench_at([0.0; 3], [half.cos(), 0.0, half.sin(), 0.0], 0.0);
        assert!((f[0] - (0.1 + 0.05 * 0.01)).abs() < 1e-9, "{f:?}");
        assert!((t[1] - (1e-3 - 2e-3 * 0.01)).abs() < 1e-9, "{t:?}");
        // The same orientation: the step's own wrench.
        assert_eq!(m.wrench_at([0.0; 3], q0, 0.0), ([0.1, 0.0, 0.0], [0.0, 1e-3, 0.0]));
    }

    #[test]
    fn rotation_between_inverts_a_turn() {
        let (a, s) = (0.3f64, (0.15f64).sin());
        let q = [0.15f64.cos(), s * 0.6, 0.0, s * 0.8];
        let th = rotation_between([1.0, 0.0, 0.0, 0.0], q);
        assert!((th[0] - 0.6 * a).abs() < 1e-12 && th[1].abs() < 1e-12 && (th[2] - 0.8 * a).abs() < 1e-12, "{th:?}");
        assert_eq!(rotation_between(q, q), [0.0; 3]);
    }

    #[test]
    fn the_proxy_pushes_back_only_past_the_surface() {
        let p = Proxy { normal: [0.0, 0.0, 1.0], gap_m: 0.001, stiffness_n_per_m: 200.0 };
        assert_eq!(p.force_at([0.0, 0.0, -0.0005]), [0.0; 3]);
        let f = p.force_at([0.0, 0.0, -0.0015]);
        assert!((f[2] - 0.1).abs() < 1e-12, "{f:?}");
    }
}
