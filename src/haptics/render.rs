//! The haptic loop's force for one instrument: the local model at the device's pose, a blend
//! from the previous model when a new physics step arrives, a passivity controller, and the
//! device's force limit.
//!
//! Passivity (time-domain passivity, Hannaford and Ryu 2002): the device holds each force
//! until the next sample, so over the sample ending at `n` the environment absorbs
//! `e_n = -F_{n-1} . (p_n - p_{n-1})` joules. Their running sum `E_n` is what the hand has put
//! in; a passive environment never gives back more than it was given, `E_n >= 0`. A local
//! model rendered with a lag (the physics step is one period old, and a sampled spring is
//! active by itself) can break that. When `E_n < 0`, the controller adds a damping force
//! `F_pc = (E_n / |dp_n|^2) dp_n` against the motion for the next sample, sized to dissipate
//! the deficit if the device keeps moving as it did (its force capped at the device's maximum,
//! motion below [`PC_NOISE_M`] ignored); the energy it takes is counted when it has acted. When
//! the motion reverses right after, that one sample's damping pushes along the new motion: the
//! energy a run can end with is bounded below by about one sample's `|F| |dp|`.
//!
//! Hand-over: when a new step's model arrives, the difference between what the loop was sending
//! and what the new model gives there fades out linearly over the hand-over time, so the force
//! is continuous whatever blend was under way.

use serde::Serialize;

use super::{DeviceLimits, LocalModel};

/// Device motion between two samples below which the passivity controller does not act,
/// metres (sensor noise).
pub const PC_NOISE_M: f64 = 1e-9;

/// Settings of the haptic loop's rendering.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RenderSettings {
    /// Loop rate, Hz.
    pub rate_hz: f64,
    /// How long the force takes to go over from the previous local model to a new one,
    /// seconds (0: it switches at once).
    pub handover_s: f64,
    /// Run the passivity controller.
    pub passivity: bool,
    /// Render the local model (false: hold the last physics step's force, the paper's way).
    pub local_model: bool,
    /// The loop's thread busy-waits between ticks (holding a core), instead of sleeping until
    /// just before each: on a loaded machine a sleeping thread gives its core away and wakes
    /// late (measured on this 2-core machine: p99 period 1.0 ms spinning, 1.7-3.3 ms sleeping).
    pub spin: bool,
}

impl RenderSettings {
    /// Checks the values a loop cannot run with; the error names the field and what was
    /// expected.
    pub fn validate(&self, limits: &DeviceLimits) -> Result<(), String> {
        let check = |ok: bool, field: &str, value: f64, expected: &str| {
            if ok { Ok(()) } else { Err(format!("{field} = {value}: expected {expected}")) }
        };
        check((1.0..=100_000.0).contains(&self.rate_hz), "rate_hz", self.rate_hz, "a loop rate from 1 Hz to 100 kHz")?;
        check(
            self.handover_s.is_finite() && self.handover_s >= 0.0,
            "handover_s",
            self.handover_s,
            "a hand-over >= 0 s",
        )?;
        check(
            limits.max_force_n.is_finite() && limits.max_force_n > 0.0,
            "max_force_n",
            limits.max_force_n,
            "a force > 0 N",
        )?;
        let k = limits.max_stiffness_n_per_m;
        check(k.is_finite() && k >= 0.0, "max_stiffness_n_per_m", k, "a stiffness >= 0 N/m")?;
        let t = limits.max_torque_n_m;
        check(t.is_finite() && t >= 0.0, "max_torque_n_m", t, "a torque >= 0 N m (0: none rendered)")?;
        let kr = limits.max_rotational_stiffness_n_m_per_rad;
        check(kr.is_finite() && kr >= 0.0, "max_rotational_stiffness_n_m_per_rad", kr, "a stiffness >= 0 N m/rad")
    }
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self { rate_hz: 1000.0, handover_s: 0.005, passivity: true, local_model: true, spin: true }
    }
}

/// One haptic sample.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Sample {
    /// Loop time, seconds.
    pub time_s: f64,
    /// The device's translation, metres.
    pub position_m: [f64; 3],
    /// Its orientation, unit quaternion `[w, x, y, z]` (identity for a device whose rotation
    /// is not read).
    pub orientation: [f64; 4],
    /// The force sent to the device, newtons (the tissue's push on the instrument).
    pub force_n: [f64; 3],
    /// The blended local models' force before passivity and saturation, newtons.
    pub model_force_n: [f64; 3],
    /// The passivity controller's damping force, newtons.
    pub passivity_force_n: [f64; 3],
    /// The torque for the device, N m: rendered (with the passivity controller's and cut to
    /// its maximum) when it renders torque, else the blended models' torque, for information.
    pub torque_n_m: [f64; 3],
    /// The torque was rendered (the device renders torque and its rotation is read): its work
    /// counts in the energy.
    pub torque_rendered: bool,
    /// The force was cut to the device's maximum.
    pub saturated: bool,
    /// The physics step of the newest model in use (0: none yet).
    pub model_step: u64,
    /// Energy the environment has absorbed so far, joules (`E_n`).
    pub energy_j: f64,
}

/// The haptic force of one instrument.
#[derive(Clone, Debug)]
pub struct Renderer {
    settings: RenderSettings,
    limits: DeviceLimits,
    current: Option<LocalModel>,
    /// At a hand-over, the force the loop was sending minus the new model's there; it fades
    /// out over the hand-over time.
    offset: [f64; 3],
    /// The same for the torque.
    offset_torque: [f64; 3],
    since_s: f64,
    last: Option<Sample>,
    /// The device's orientation at the last sample (a 6-DOF device).
    last_orientation: Option<[f64; 4]>,
    /// The blended models' torque at the last sample.
    last_model_torque: [f64; 3],
    energy_j: f64,
    pc_force: [f64; 3],
}

impl Renderer {
    /// A renderer for a device with `limits`.
    pub fn new(settings: RenderSettings, limits: DeviceLimits) -> Self {
        Self {
            settings,
            limits,
            current: None,
            offset: [0.0; 3],
            offset_torque: [0.0; 3],
            since_s: 0.0,
            last: None,
            last_orientation: None,
            last_model_torque: [0.0; 3],
            energy_j: 0.0,
            pc_force: [0.0; 3],
        }
    }

    /// The settings.
    pub fn settings(&self) -> &RenderSettings {
        &self.settings
    }

    /// A new physics step's model, arrived at loop time `time_s`.
    pub fn set_model(&mut self, model: LocalModel, time_s: f64) {
        if self.current.is_some_and(|c| c.step == model.step) {
            return;
        }
        // Continuous at the switch, whatever blend was under way: the new model plus what the
        // loop sent beyond it at the last sample, fading out.
        (self.offset, self.offset_torque) = match &self.last {
            Some(last) => {
                let (f, t) = self.eval(&model, last.time_s, last.position_m, self.last_orientation);
                (
                    std::array::from_fn(|k| last.model_force_n[k] - f[k]),
                    std::array::from_fn(|k| self.last_model_torque[k] - t[k]),
                )
            }
            None => ([0.0; 3], [0.0; 3]),
        };
        self.current = Some(model);
        self.since_s = time_s;
    }

    fn eval(&self, m: &LocalModel, time_s: f64, p: [f64; 3], q: Option<[f64; 4]>) -> ([f64; 3], [f64; 3]) {
        if !self.settings.local_model {
            return (m.force_n, m.torque_n_m);
        }
        match (q, m.rotation) {
            (Some(q), Some(_)) => m.wrench_at(p, q, time_s),
            _ => (m.force_at(p, time_s), m.torque_n_m),
        }
    }

    /// The newest model.
    pub fn model(&self) -> Option<&LocalModel> {
        self.current.as_ref()
    }

    fn model_wrench(&self, time_s: f64, p: [f64; 3], q: Option<[f64; 4]>) -> ([f64; 3], [f64; 3]) {
        let Some(cur) = &self.current else { return ([0.0; 3], [0.0; 3]) };
        let (f, t) = self.eval(cur, time_s, p, q);
        let alpha =
            if self.settings.handover_s > 0.0 { (time_s - self.since_s) / self.settings.handover_s } else { 1.0 };
        let fade = 1.0 - alpha.clamp(0.0, 1.0);
        (
            std::array::from_fn(|k| f[k] + fade * self.offset[k]),
            std::array::from_fn(|k| t[k] + fade * self.offset_torque[k]),
        )
    }

    /// The force for the device at loop time `time_s` and translation `p_m` (a device whose
    /// rotation is not read: the model's torque is held, not sent).
    pub fn sample(&mut self, time_s: f64, p_m: [f64; 3]) -> Sample {
        self.sample_pose(time_s, p_m, None)
    }

    /// The force and torque for the device at loop time `time_s`, translation `p_m` and (a
    /// 6-DOF device) orientation `q`. With a torque to render (`max_torque_n_m > 0`) the
    /// rotation's work counts in the passivity controller's energy, a rotation weighed as a
    /// translation of `L theta` ([`DeviceLimits::rotation_length_m`]) in its damping.
    pub fn sample_pose(&mut self, time_s: f64, p_m: [f64; 3], q: Option<[f64; 4]>) -> Sample {
        let torque_out = self.limits.max_torque_n_m > 0.0 && q.is_some();
        let l = self.limits.rotation_length_m();
        let mut pc_torque = [0.0; 3];
        if let Some(last) = &self.last {
            let dp: [f64; 3] = std::array::from_fn(|k| p_m[k] - last.position_m[k]);
            let dth = match (torque_out, q, self.last_orientation) {
                (true, Some(q), Some(q0)) => super::model::rotation_between(q0, q),
                _ => [0.0; 3],
            };
            self.energy_j -= dot(last.force_n, dp) + dot(last.torque_n_m, dth);
            // The motion in (p, L theta), metres.
            let dq2 = dot(dp, dp) + l * l * dot(dth, dth);
            // Its force is capped at the device's maximum (the sum is cut to it below too), and
            // motion below 1 nm is sensor noise, not a velocity to damp.
            let (f, t) = if self.settings.passivity && self.energy_j < 0.0 && dq2 > PC_NOISE_M * PC_NOISE_M {
                let alpha = (-self.energy_j / dq2).min(self.limits.max_force_n / dq2.sqrt());
                (dp.map(|d| -alpha * d), dth.map(|d| -alpha * l * l * d))
            } else {
                ([0.0; 3], [0.0; 3])
            };
            self.pc_force = f;
            pc_torque = t;
        }
        let (model, model_torque) = self.model_wrench(time_s, p_m, q);
        let mut f: [f64; 3] = std::array::from_fn(|k| model[k] + self.pc_force[k]);
        let norm = dot(f, f).sqrt();
        let mut saturated = norm > self.limits.max_force_n;
        if saturated {
            f = f.map(|c| c * self.limits.max_force_n / norm);
        }
        if !f.iter().all(|c| c.is_finite()) {
            f = [0.0; 3];
        }
        // A device that renders no torque is told the model's, for information.
        let mut t = if torque_out { std::array::from_fn(|k| model_torque[k] + pc_torque[k]) } else { model_torque };
        let tn = dot(t, t).sqrt();
        if torque_out && tn > self.limits.max_torque_n_m {
            saturated = true;
            t = t.map(|c| c * self.limits.max_torque_n_m / tn);
        }
        if !t.iter().all(|c| c.is_finite()) {
            t = [0.0; 3];
        }
        let s = Sample {
            time_s,
            position_m: p_m,
            force_n: f,
            model_force_n: model,
            passivity_force_n: self.pc_force,
            orientation: q.unwrap_or([1.0, 0.0, 0.0, 0.0]),
            torque_n_m: t,
            torque_rendered: torque_out,
            saturated,
            model_step: self.current.map_or(0, |m| m.step),
            energy_j: self.energy_j,
        };
        self.last = Some(s);
        self.last_orientation = q;
        self.last_model_torque = model_torque;
        s
    }
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spring(step: u64, at: f64, k: f64) -> LocalModel {
        // A wall at z = 0 seen from the model's pose z = at: f = -k z.
        LocalModel::new(
            step,
            [0.0, 0.0, at],
            0.0,
            [0.0, 0.0, -k * at],
            [0.0; 3],
            [[0.0; 3], [0.0; 3], [0.0, 0.0, -k]],
            &DeviceLimits::default(),
        )
    }

    /// A stiff wall rendered over a push and a pull from models one period old gives energy
    /// back: held (the paper's way) by the lag, as a local model by the zero-order hold alone.
    /// The passivity controller takes it out, up to the last sample's worth (it acts one
    /// sample after the deficit is seen).
    #[test]
    fn the_passivity_controller_keeps_a_sampled_stiff_wall_passive() {
        let run = |passivity: bool, local_model: bool| {
            let settings = RenderSettings { passivity, local_model, handover_s: 0.0, ..RenderSettings::default() };
            let mut r = Renderer::new(settings, DeviceLimits { max_force_n: 100.0, ..DeviceLimits::default() });
            let mut one_sample: f64 = 0.0;
            let mut last: Option<Sample> = None;
            for n in 0..=400 {
                let t = n as f64 * 1e-3;
                // In 2 mm and out again over 0.4 s; the model is refreshed every 20 samples
                // from the pose of one period before (the physics' lag).
                let z = |t: f64| -0.002 * (std::f64::consts::PI * t / 0.4).sin();
                if n % 20 == 0 {
                    r.set_model(spring(n as u64 / 20 + 1, z((t - 0.02).max(0.0)), 800.0), t);
                }
                let s = r.sample(t, [0.0, 0.0, z(t)]);
                if let Some(l) = last {
                    one_sample = one_sample.max((l.force_n[2] * (s.position_m[2] - l.position_m[2])).abs());
                }
                last = Some(s);
            }
            (r.energy_j, one_sample)
        };
        for local in [false, true] {
            let (raw, _) = run(false, local);
            let (pc, one) = run(true, local);
            println!(
                "closed path over an 800 N/m wall, {}: energy absorbed {raw:.3e} J raw, {pc:.3e} J with the controller (one sample: {one:.3e} J)",
                if local { "local model" } else { "held force" }
            );
            assert!(raw < -1e-5, "the rendering is active on its own: {raw}");
            assert!(pc >= -one, "the controller leaves at most one sample's energy: {pc} vs {one}");
        }
    }

    /// The same for a rotational wall (a 6-DOF model rendering torque, sampled: the zero-order
    /// hold alone makes it active), turned in 0.2 rad and back about z: the torque's work
    /// counts in the energy and the controller's rotational damping takes the deficit out.
    #[test]
    fn the_passivity_controller_keeps_a_sampled_rotational_wall_passive() {
        let limits = DeviceLimits { max_force_n: 100.0, max_torque_n_m: 10.0, ..DeviceLimits::default() };
        let k = 0.5 * limits.max_rotational_stiffness_n_m_per_rad;
        let turn = |a: f64| [(0.5 * a).cos(), 0.0, 0.0, (0.5 * a).sin()];
        let run = |passivity: bool| {
            let settings = RenderSettings { passivity, handover_s: 0.0, ..RenderSettings::default() };
            let mut r = Renderer::new(settings, limits);
            let mut one_sample: f64 = 0.0;
            let mut last: Option<Sample> = None;
            for n in 0..=400 {
                let t = n as f64 * 1e-3;
                let a = |t: f64| 0.2 * (std::f64::consts::PI * t / 0.4).sin();
                if n % 20 == 0 {
                    let at = a((t - 0.02).max(0.0));
                    let mut w = [[0.0; 6]; 6];
                    w[5][5] = -k;
                    let m = LocalModel::new(
                        n as u64 / 20 + 1,
                        [0.0; 3],
                        t,
                        [0.0; 3],
                        [0.0, 0.0, -k * at],
                        [[0.0; 3]; 3],
                        &limits,
                    )
                    .with_rotation(turn(at), w, &limits);
                    r.set_model(m, t);
                }
                let s = r.sample_pose(t, [0.0; 3], Some(turn(a(t))));
                if let Some(l) = last {
                    one_sample = one_sample.max((l.torque_n_m[2] * (a(t) - a(t - 1e-3))).abs());
                }
                last = Some(s);
            }
            (r.energy_j, one_sample)
        };
        let ((raw, _), (pc, one)) = (run(false), run(true));
        println!(
            "closed turn against a {k:.3e} N m/rad wall: energy absorbed {raw:.3e} J raw, {pc:.3e} J with the controller (one sample {one:.3e} J)"
        );
        assert!(raw < 0.0, "the sampled rendering is active on its own: {raw}");
        assert!(pc >= -one, "the controller leaves at most one sample's energy: {pc} vs {one}");
    }

    #[test]
    fn a_new_model_blends_in_over_the_handover() {
        let settings = RenderSettings { handover_s: 0.004, passivity: false, ..RenderSettings::default() };
        let mut r = Renderer::new(settings, DeviceLimits::default());
        r.set_model(spring(1, -0.001, 1000.0), 0.0);
        let f0 = r.sample(0.0, [0.0, 0.0, -0.001]).force_n[2];
        r.set_model(spring(2, -0.002, 500.0), 0.001);
        let f: Vec<f64> = (1..=6).map(|n| r.sample(n as f64 * 1e-3, [0.0, 0.0, -0.001]).force_n[2]).collect();
        // From 1 N (old model) to 0.5 N (new) in four equal steps.
        assert!((f0 - 1.0).abs() < 1e-12);
        for (got, want) in f.iter().zip([1.0, 0.875, 0.75, 0.625, 0.5, 0.5]) {
            assert!((got - want).abs() < 1e-9, "{f:?}");
        }
    }

    #[test]
    fn settings_a_loop_cannot_run_with_are_named() {
        let limits = DeviceLimits::default();
        let e = RenderSettings { rate_hz: 0.0, ..RenderSettings::default() }.validate(&limits).expect_err("rate 0");
        assert!(e.contains("rate_hz"), "{e}");
        let e = RenderSettings::default().validate(&DeviceLimits { max_force_n: f64::NAN, ..limits }).expect_err("nan");
        assert!(e.contains("max_force_n"), "{e}");
        assert!(RenderSettings::default().validate(&limits).is_ok());
    }

    #[test]
    fn the_force_is_cut_to_the_device_maximum() {
        let mut r =
            Renderer::new(RenderSettings::default(), DeviceLimits { max_force_n: 0.5, ..DeviceLimits::default() });
        r.set_model(spring(1, -0.001, 1000.0), 0.0);
        let s = r.sample(0.0, [0.0, 0.0, -0.003]);
        assert!(s.saturated && (s.force_n[2] - 0.5).abs() < 1e-12, "{s:?}");
    }
}
