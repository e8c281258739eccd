//! The `generate` pipeline: sizes, stage 1, stage 2, metrics, in one call.

use serde::{Deserialize, Serialize};

use crate::bed::{MassModel, Material};
use crate::equilibrium::EquilibriumSettings;
use crate::error::Result;
use crate::front::PackingSettings;
use crate::sizes::SizeSettings;

/// Material settings as given: `k_t` and `mu` may be left to their defaults
/// (`2/7 k_n` and `tan(repose angle)`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MaterialSettings {
    /// Normal stiffness (N/m).
    pub k_n: f64,
    /// Tangential stiffness (N/m); default `2/7 k_n`.
    pub k_t: Option<f64>,
    /// Friction coefficient; default `tan(repose angle)`.
    pub mu: Option<f64>,
    /// Density (kg/m^3).
    pub density: f64,
    /// Gravity (m/s^2).
    pub g: f64,
    /// Mass model.
    pub mass: MassModel,
}

impl Default for MaterialSettings {
    fn default() -> Self {
        let m = Material::default();
        MaterialSettings {
            k_n: m.k_n,
            k_t: None,
            mu: None,
            density: m.density,
            g: m.g,
            mass: m.mass,
        }
    }
}

impl MaterialSettings {
    /// Resolves the defaults; `repose_deg` gives the default friction.
    ///
    /// # Errors
    /// Out-of-range values.
    pub fn resolve(&self, repose_deg: f64) -> Result<Material> {
        let mu = self.mu.unwrap_or_else(|| {
            // tan(90 deg) is infinite: a bed built without the repose rule gets
            // the friction of the default 30 deg instead of "no limit".
            let deg = if repose_deg < 90.0 { repose_deg } else { 30.0 };
            deg.to_radians().tan()
        });
        let m = Material {
            k_n: self.k_n,
            k_t: self.k_t.unwrap_or(2.0 / 7.0 * self.k_n),
            mu,
            density: self.density,
            g: self.g,
            mass: self.mass,
        };
        m.validate()?;
        Ok(m)
    }
}

/// Everything `generate` needs, resolved and serialisable (recorded in every bed).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GenerateSettings {
    /// Seed of the size draws.
    pub seed: u64,
    /// Radius distribution.
    pub sizes: SizeSettings,
    /// Stage 1.
    pub packing: PackingSettings,
    /// Material.
    pub material: MaterialSettings,
    /// Stage 2.
    pub equilibrium: EquilibriumSettings,
}
