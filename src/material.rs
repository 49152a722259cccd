//! Isotropic linear-elastic materials, one per region.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Material of one region, SI units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Young's modulus E, pascals.
    pub young_modulus_pa: f64,
    /// Poisson ratio nu, in (-1, 0.5).
    pub poisson_ratio: f64,
    /// Density rho, kg/m^3.
    pub density_kg_per_m3: f64,
    /// Fracture threshold: an element is removed when its largest absolute principal stress
    /// exceeds this (pascals). `None`: the region never fractures.
    pub fracture_threshold_pa: Option<f64>,
}

/// A material parameter out of its physical range.
#[derive(Debug, Error, PartialEq)]
#[error("material {index}: {field} = {value} (expected {expected})")]
pub struct MaterialError {
    /// Index of the material in the scene's table.
    pub index: usize,
    /// The field.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// What was expected.
    pub expected: &'static str,
}

impl Material {
    /// Brain-like soft tissue as in the paper's body: E = 1000 Pa, nu = 0.4, rho = 1000 kg/m^3.
    pub const SOFT_TISSUE: Material = Material {
        young_modulus_pa: 1000.0,
        poisson_ratio: 0.4,
        density_kg_per_m3: 1000.0,
        fracture_threshold_pa: None,
    };

    /// Lame parameters `(lambda, mu)`:
    /// `lambda = E nu / ((1 + nu)(1 - 2 nu))`, `mu = E / (2 (1 + nu))`.
    pub fn lame(&self) -> (f64, f64) {
        let (e, nu) = (self.young_modulus_pa, self.poisson_ratio);
        (e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)), e / (2.0 * (1.0 + nu)))
    }

    /// Checks ranges: E > 0, -1 < nu < 0.5, rho > 0, threshold > 0; all finite.
    pub fn validate(&self, index: usize) -> Result<(), MaterialError> {
        let err = |field, value, expected| Err(MaterialError { index, field, value, expected });
        if !(self.young_modulus_pa.is_finite() && self.young_modulus_pa > 0.0) {
            return err("young_modulus_pa", self.young_modulus_pa, "finite and > 0");
        }
        if !(self.poisson_ratio > -1.0 && self.poisson_ratio < 0.5) {
            return err("poisson_ratio", self.poisson_ratio, "in (-1, 0.5)");
        }
        if !(self.density_kg_per_m3.is_finite() && self.density_kg_per_m3 > 0.0) {
            return err("density_kg_per_m3", self.density_kg_per_m3, "finite and > 0");
        }
        if let Some(s) = self.fracture_threshold_pa
            && !(s.is_finite() && s > 0.0)
        {
            return err("fracture_threshold_pa", s, "finite and > 0");
        }
        Ok(())
    }
}
