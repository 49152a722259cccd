//! Integrator and solver settings: the one place a setting is declared. The scenario source's
//! `[solver]` table, the package manifest's `solver` object and the GPU's `Params` uniform are
//! all derived from [`StepSettings`] (serde for the first two, [`StepSettings::system_coefficients`]
//! and the GPU backend's `Params::new` for the last), so a new knob is one field here.

use serde::{Deserialize, Serialize};

use crate::solve::amg::{AmgSettings, SmootherKind};
use crate::solve::{CgSettings, PreconditionerKind};

/// How constrained DOFs are taken out of the solve (METHOD 5-6). Both give the same answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum BoundaryPath {
    /// Projected (filtered) PCG on the full matrix, constrained DOFs held fixed.
    Projected,
    /// The paper's COO rearrangement into `A_ff, A_fd, A_df, A_dd` and CG on `A_ff`. Needs every
    /// constrained node to have all three axes prescribed.
    Rearranged,
}

/// Where the CPU runs a multigrid refresh that lands `amg_refresh_lag` steps after it was asked
/// for. Either way the hierarchy that lands, and so every step's result, is the same to the
/// bit; only when the work is done differs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum RefreshRunner {
    /// In parts where the step's thread pool has every core of the machine (a worker would
    /// compete with the step's threads for them), else on the worker.
    #[default]
    Auto,
    /// On a worker thread of its own, beside the steps.
    Worker,
    /// In parts on the step's own threads, a share of its work at each step from the one that
    /// asks for it to the one it lands in ([`crate::solve::amg::RefreshParts`]).
    InParts,
}

/// Solver and integrator settings. Serialised flat with SI names (`dt_s`, `rel_tol`, ...);
/// missing fields take their defaults, unknown fields are refused.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct StepSettings {
    /// Time step, seconds.
    pub dt_s: f64,
    /// Rayleigh mass coefficient alpha, 1/s.
    pub rayleigh_mass: f64,
    /// Rayleigh stiffness coefficient beta, s.
    pub rayleigh_stiffness: f64,
    /// Gravity, m/s^2 (`None`: no body force computed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gravity_m_per_s2: Option<[f64; 3]>,
    /// CG relative residual tolerance.
    pub rel_tol: f64,
    /// CG iteration cap.
    pub max_iter: usize,
    /// Preconditioner.
    pub preconditioner: PreconditionerKind,
    /// Start CG from the last step's velocity (else from zero).
    pub warm_start: bool,
    /// With `warm_start`, start from the linear extrapolation `2 v_i - v_(i-1)` of the last two
    /// velocities instead where the last step's solve converged (about 40% fewer iterations in
    /// the blunt-dissection scene); after an unconverged one from `v_i`, so that a capped
    /// solve's error is not doubled into the next start.
    pub extrapolate: bool,
    /// How constrained DOFs are handled.
    pub boundary: BoundaryPath,
    /// Multigrid (`preconditioner = "amg"`): the V-cycle's smoother (the GPU's cycle has
    /// Jacobi and Chebyshev).
    pub amg_smoother: SmootherKind,
    /// Multigrid: aggregate the finest level on the distance-2 graph (a sparser, cheaper
    /// hierarchy that needs more iterations).
    pub amg_aggressive: bool,
    /// Multigrid: run the V-cycle in f32 on a rounded copy of the hierarchy (less memory
    /// traffic; PCG, the hierarchy's setup and the answer stay in f64). CPU only: the GPU's
    /// cycle is f32 whatever this says.
    pub amg_single_precision: bool,
    /// Multigrid: recompute the hierarchy's operators from the current matrix every this many
    /// steps (1: every step). 0, the default, sets no schedule: the hierarchy is refreshed once
    /// the solves since the last refresh have run 16 iterations more, summed, than the fewest
    /// of them, at a quiet step, or four times that at any step (the excess rule; it replaced
    /// the default schedule of 10 steps: on the CPU the brain retraction's median step 0.90 of
    /// the schedule's, the blunt dissection 0.94 (its worst step worse), the hemisphere press
    /// 0.99). Either way a constrained DOF released (on the CPU past 2% of the DOFs, or with
    /// lag 0) or a stalled solve refreshes it, and so do
    /// removed elements on the CPU where the hierarchy cannot take them out of itself (it
    /// mostly does). Between refreshes the last hierarchy preconditions the rotated matrix. On
    /// the GPU a refresh (one download of the matrix, then a worker thread) is asked for on the
    /// schedule or by the excess rule, after a stalled solve and after a release, not after removals.
    pub amg_refresh_every: u32,
    /// Multigrid: a refresh computed on the worker thread (on the CPU, or in parts on the
    /// step's own threads) lands this many steps after it was asked for, the step waiting for
    /// the worker if it is not done (a fixed lag, so that runs repeat). On the CPU, 0 refreshes
    /// at once on the step's thread (the GPU takes 0 as 1), and released DOFs past 2% of the
    /// DOFs or a stalled solve refresh at once whatever the lag. On the CPU (2 cores, blunt
    /// dissection at tol 1e-7) lag 2 against 0: the same time in all, the 99th-percentile step 28-31 ms against
    /// 34-37 ms. A longer lag hides a longer refresh behind the steps, for a
    /// staler hierarchy. The blunt dissection on lavapipe (300 steps, refresh every 10): mean
    /// CG iterations 8.06 / 8.43 / 9.09 / 11.77 at lags 1 / 2 / 4 / 10, the landing step
    /// waiting 53 / 2.9 / 0.8 / 2.9 ms (median; the refresh takes about 50 ms there, a step
    /// about 250 ms). On a fast GPU, where a step takes a few ms, the lag that hides a refresh
    /// is longer; not measured yet. Written to a package (schema 5) only when it is not the
    /// default, so that a package with the default lag reads in a schema-4 reader.
    #[serde(skip_serializing_if = "is_default_lag")]
    pub amg_refresh_lag: u32,
    /// CPU multigrid: where a refresh with a lag runs (a property of the machine, not of the
    /// scene: never stored).
    #[serde(skip)]
    pub amg_refresh_runner: RefreshRunner,
    /// GPU backend: check CG convergence at least this many iterations apart (one read-back of
    /// the CG scalars each; more iterations may run past convergence between two checks).
    pub gpu_check_every: u32,
    /// Rebuild the rearrangement every step even if the constrained set did not change (what a
    /// contact scene pays each step; a benchmark knob, never stored).
    #[serde(skip)]
    pub rearrange_every_step: bool,
    /// GPU backend: download every position for the contact update, and check CG convergence
    /// every `gpu_check_every` iterations from the first, as the step did before the broad
    /// phase on the device and the first batch sized from the last step's iterations (a
    /// benchmark knob to measure them against, never stored).
    #[serde(skip)]
    pub gpu_legacy_transfers: bool,
}

/// The default `amg_refresh_lag`.
pub const DEFAULT_REFRESH_LAG: u32 = 2;

fn is_default_lag(lag: &u32) -> bool {
    *lag == DEFAULT_REFRESH_LAG
}

impl Default for StepSettings {
    fn default() -> Self {
        Self {
            dt_s: 0.02,
            rayleigh_mass: 0.1,
            rayleigh_stiffness: 0.01,
            gravity_m_per_s2: None,
            rel_tol: 1e-6,
            max_iter: 500,
            preconditioner: PreconditionerKind::Auto,
            warm_start: true,
            extrapolate: true,
            boundary: BoundaryPath::Projected,
            amg_smoother: SmootherKind::Chebyshev,
            amg_aggressive: true,
            amg_single_precision: true,
            amg_refresh_every: 0,
            amg_refresh_lag: DEFAULT_REFRESH_LAG,
            amg_refresh_runner: RefreshRunner::Auto,
            gpu_check_every: 8,
            rearrange_every_step: false,
            gpu_legacy_transfers: false,
        }
    }
}

/// The coefficients of the implicit Euler system `A = c_k K + c_m M` (METHOD 4).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SystemCoefficients {
    /// `c_k = beta dt + dt^2`, s^2.
    pub stiffness: f64,
    /// `c_m = 1 + alpha dt`.
    pub mass: f64,
}

impl StepSettings {
    /// The CG stopping rule.
    pub fn cg(&self) -> CgSettings {
        CgSettings { rel_tol: self.rel_tol, max_iter: self.max_iter }
    }

    /// The multigrid setup these settings ask for.
    pub fn amg(&self) -> AmgSettings {
        AmgSettings {
            smoother: self.amg_smoother.smoother(),
            aggressive_levels: usize::from(self.amg_aggressive),
            single_precision: self.amg_single_precision,
            ..AmgSettings::default()
        }
    }

    /// `(c_k, c_m) = (beta dt + dt^2, 1 + alpha dt)`: implicit Euler with Rayleigh damping
    /// `C = alpha M + beta K`, linearised at `x_i`, solved for `v_{i+1}`:
    /// `((1 + alpha dt) M + (beta dt + dt^2) K) v_{i+1} = M v_i + dt (f_ext + f_el(x_i))`.
    pub fn system_coefficients(&self) -> SystemCoefficients {
        let dt = self.dt_s;
        SystemCoefficients { stiffness: self.rayleigh_stiffness * dt + dt * dt, mass: 1.0 + self.rayleigh_mass * dt }
    }

    /// Checks the values a step cannot run with; names the field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let bad = |field: &'static str, value: f64, expected: &'static str| SettingsError { field, value, expected };
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return Err(bad("dt_s", self.dt_s, "a finite time step > 0 s"));
        }
        if !(self.rel_tol > 0.0 && self.rel_tol < 1.0) {
            return Err(bad("rel_tol", self.rel_tol, "a relative tolerance in (0, 1): at 1 or more no iteration runs"));
        }
        if self.max_iter == 0 {
            return Err(bad("max_iter", 0.0, "at least 1 iteration"));
        }
        if self.gpu_check_every == 0 {
            return Err(bad("gpu_check_every", 0.0, "at least 1 (iterations between the GPU's convergence checks)"));
        }
        for (field, v) in [("rayleigh_mass", self.rayleigh_mass), ("rayleigh_stiffness", self.rayleigh_stiffness)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, v, "a finite coefficient >= 0"));
            }
        }
        if let Some(g) = self.gravity_m_per_s2
            && let Some(&v) = g.iter().find(|v| !v.is_finite())
        {
            return Err(bad("gravity_m_per_s2", v, "finite components"));
        }
        Ok(())
    }
}

/// A setting out of range.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("solver setting `{field}` = {value}: expected {expected}")]
pub struct SettingsError {
    /// The field.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// What was expected.
    pub expected: &'static str,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn system_coefficients_are_implicit_euler_with_rayleigh_damping() {
        let s = StepSettings { dt_s: 0.01, rayleigh_mass: 0.5, rayleigh_stiffness: 0.02, ..StepSettings::default() };
        let c = s.system_coefficients();
        assert_eq!(c.stiffness, 0.02 * 0.01 + 0.01 * 0.01);
        assert_eq!(c.mass, 1.0 + 0.5 * 0.01);
    }

    #[test]
    fn settings_round_trip_through_toml_and_json_and_refuse_unknown_fields() {
        let s = StepSettings { gravity_m_per_s2: Some([0.0, 0.0, -9.81]), warm_start: false, ..Default::default() };
        let toml_text = toml::to_string(&s).expect("toml");
        assert_eq!(toml::from_str::<StepSettings>(&toml_text).expect("parse"), s);
        let json = serde_json::to_string(&s).expect("json");
        assert_eq!(serde_json::from_str::<StepSettings>(&json).expect("parse"), s);
        // Missing fields take their defaults; the benchmark-only knob is never stored.
        assert_eq!(toml::from_str::<StepSettings>("").expect("empty"), StepSettings::default());
        assert!(!toml_text.contains("rearrange"));
        let err = toml::from_str::<StepSettings>("rel_tl = 1e-3").expect_err("typo");
        assert!(err.to_string().contains("rel_tl"), "{err}");
    }

    #[test]
    fn validate_names_the_field() {
        let e = StepSettings { dt_s: 0.0, ..Default::default() }.validate().expect_err("dt 0");
        assert_eq!(e.field, "dt_s");
        let e = StepSettings { rel_tol: f64::NAN, ..Default::default() }.validate().expect_err("nan");
        assert_eq!(e.field, "rel_tol");
        assert!(StepSettings::default().validate().is_ok());
    }
}
