//! The bed: disks, contacts, material and metrics, as written to and read from
//! a `granpack-bed/1` file (see the README for the format).

use serde::{Deserialize, Serialize};

use crate::container::{Container, Wall};
use crate::error::{Error, Result};

/// Schema tag written in every bed file.
pub const SCHEMA: &str = "granpack-bed/1";

/// How a disk's mass follows from its radius.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MassModel {
    /// `4/3 pi r^3 rho`: a sphere seen in a 2D section (LAMMPS 2D `atom_style sphere`).
    #[default]
    Sphere,
    /// `pi r^2 rho`: a disk of unit thickness.
    Disk,
}

impl MassModel {
    /// Mass of a grain of radius `r` (m) and density `rho` (kg/m^3).
    pub fn mass(self, r: f64, rho: f64) -> f64 {
        match self {
            MassModel::Sphere => 4.0 / 3.0 * std::f64::consts::PI * r * r * r * rho,
            MassModel::Disk => std::f64::consts::PI * r * r * rho,
        }
    }
}

/// Contact and body-force parameters, SI units, all resolved (no defaults left open).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Normal contact stiffness `k_n` (N/m, > 0).
    pub k_n: f64,
    /// Tangential contact stiffness `k_t` (N/m, > 0).
    pub k_t: f64,
    /// Coulomb friction coefficient (>= 0).
    pub mu: f64,
    /// Grain density (kg/m^3, > 0).
    pub density: f64,
    /// Gravity along `-y` (m/s^2, >= 0).
    pub g: f64,
    /// Mass model.
    pub mass: MassModel,
}

impl Default for Material {
    fn default() -> Self {
        let k_n = 1e4;
        Material {
            k_n,
            k_t: 2.0 / 7.0 * k_n,
            mu: 30f64.to_radians().tan(),
            density: 2650.0,
            g: 9.8,
            mass: MassModel::Sphere,
        }
    }
}

impl Material {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        positive("--k-n", self.k_n)?;
        positive("--k-t", self.k_t)?;
        non_negative("--mu", self.mu)?;
        positive("--density", self.density)?;
        non_negative("--g", self.g)?;
        Ok(())
    }
}

/// Fails unless `v` is finite and > 0.
pub(crate) fn positive(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::setting(
            name,
            format!("must be finite and > 0, got {v}"),
        ))
    }
}

/// Fails unless `v` is finite and >= 0.
pub(crate) fn non_negative(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::setting(
            name,
            format!("must be finite and >= 0, got {v}"),
        ))
    }
}

/// Which stage-2 model produced the bed (`none`: a stage-1 bed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Model {
    /// Stage 1 only: tangent disks, no overlaps.
    None,
    /// Coulomb friction on the stage-1 contacts (the default).
    #[default]
    Frictional,
    /// Frictionless one-sided soft disks over all pairs.
    Contact,
    /// Frictionless, non-penetrating (rigid-grain) limit of `contact`.
    Rigid,
    /// The paper's equation (1): two-sided springs on the stage-1 pairs.
    Bonded,
}

impl Model {
    /// Name used in bed files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Model::None => "none",
            Model::Frictional => "frictional",
            Model::Contact => "contact",
            Model::Rigid => "rigid",
            Model::Bonded => "bonded",
        }
    }
}

/// What a disk rests on in stage 1: an earlier disk (its index) or a wall.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Support {
    /// Index of an earlier disk.
    Disk(usize),
    /// A wall of the container.
    Wall(Wall),
}

/// One disk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disk {
    /// Centre x (m).
    pub x: f64,
    /// Centre y (m).
    pub y: f64,
    /// Radius (m).
    pub r: f64,
    /// Mass (kg).
    pub m: f64,
    /// The two entities it was placed on in stage 1, left one first.
    pub supports: [Support; 2],
    /// Rotation (rad), for frictional beds solved by a route that yields it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub theta: Option<f64>,
}

/// A disk-disk contact (or near pair).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Contact {
    /// First disk.
    pub i: usize,
    /// Second disk.
    pub j: usize,
    /// `R_i + R_j - d` (m); negative is a gap.
    pub overlap: f64,
    /// Normal force (N), > 0 pushes apart.
    pub force: f64,
    /// Friction force on `i` along `t = (-n_y, n_x)`, `n` from `i` to `j` (N).
    pub tangential: f64,
}

/// A disk-wall contact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallContact {
    /// The disk.
    pub i: usize,
    /// The wall.
    pub wall: Wall,
    /// `r - distance to the wall` (m).
    pub overlap: f64,
    /// Normal force (N), > 0 pushes the disk away from the wall.
    pub force: f64,
    /// Friction force on the disk along `t = (-n_y, n_x)`, `n` from the disk into the wall (N).
    pub tangential: f64,
}

/// Where the bed came from.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Provenance {
    /// granpack version that wrote the file.
    pub version: String,
    /// The command line, as typed.
    pub command: String,
    /// Seed of the random size draws.
    pub seed: u64,
    /// The full resolved settings, so the bed can be regenerated (`generate --from`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settings: Option<crate::pipeline::GenerateSettings>,
}

/// Measured properties of a bed. Missing values are `None` (never NaN or inf).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Metrics {
    /// Number of disks.
    pub n_disks: usize,
    /// Solid area fraction in the interior window (None if the window is empty).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub packing_fraction: Option<f64>,
    /// `1 - packing_fraction`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub porosity: Option<f64>,
    /// Mean surface height `h` (m).
    pub bed_height: f64,
    /// Mean number of contacts per disk, walls included.
    pub coordination_number: f64,
    /// Disk-disk contacts listed.
    pub n_contacts: usize,
    /// Disk-wall contacts listed.
    pub n_wall_contacts: usize,
    /// Stage-2 solve status (None for a stage-1 bed).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub status: Option<String>,
    /// Stage-2 solver used.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solver: Option<String>,
    /// Stage-2 iterations (outer re-linearisations x inner iterations, as the solver counts them).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iterations: Option<usize>,
    /// Energy at the solution (J; per unit thickness for `mass: disk`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub energy: Option<f64>,
    /// Maximum over disks of the force (and torque) residual.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_residual: Option<f64>,
    /// Mean over disks of the residual.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_residual: Option<f64>,
    /// Maximum contact overlap over the smaller radius.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_overlap_over_r: Option<f64>,
    /// Mean overlap over the smaller radius, over compressed contacts.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_overlap_over_r: Option<f64>,
    /// Mean overlap over r in ten equal depth bands from the bottom.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub overlap_by_depth: Option<Vec<f64>>,
    /// Share of loaded contacts with `|f_t| = mu f_n` (frictional model).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub friction_limit_share: Option<f64>,
    /// Share of listed contacts that carry no force.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub open_share: Option<f64>,
    /// Solver diagnostics (zero modes, pivots, displacements, infeasible disks...).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub diagnostics: Option<serde_json::Value>,
    /// Wall-clock time of stage 1 (s); left out with `--no-timing`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_stage1_s: Option<f64>,
    /// Wall-clock time of stage 2 (s); left out with `--no-timing`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_stage2_s: Option<f64>,
}

/// A granular bed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bed {
    /// Always [`SCHEMA`].
    pub schema: String,
    /// Where it came from.
    pub provenance: Provenance,
    /// The container.
    pub container: Container,
    /// Material parameters.
    pub material: Material,
    /// The model that relaxed it.
    pub model: Model,
    /// Disks, in placement order.
    pub disks: Vec<Disk>,
    /// Disk-disk contacts.
    pub contacts: Vec<Contact>,
    /// Disk-wall contacts.
    pub wall_contacts: Vec<WallContact>,
    /// Measured properties.
    pub metrics: Metrics,
}

impl Bed {
    /// Largest radius present (0 for an empty bed).
    pub fn rmax(&self) -> f64 {
        self.disks.iter().map(|d| d.r).fold(0.0, f64::max)
    }

    /// Checks what a reader must be able to rely on: schema, finite numbers,
    /// positive radii and masses, supports pointing backwards, contact indices in range.
    pub fn validate(&self) -> Result<()> {
        let bad = |reason: String| Error::setting("bed", reason);
        if self.schema != SCHEMA {
            return Err(bad(format!(
                "schema is {:?}, expected {SCHEMA:?}",
                self.schema
            )));
        }
        if !(self.container.width.is_finite() && self.container.width > 0.0) {
            return Err(bad(format!(
                "container width {} is not > 0",
                self.container.width
            )));
        }
        self.material.validate()?;
        for (k, d) in self.disks.iter().enumerate() {
            let finite = d.x.is_finite() && d.y.is_finite() && d.r.is_finite() && d.m.is_finite();
            if !finite || d.r <= 0.0 || d.m <= 0.0 || d.theta.is_some_and(|t| !t.is_finite()) {
                return Err(bad(format!(
                    "disk {k} has a non-finite or non-positive value"
                )));
            }
            for s in d.supports {
                if let Support::Disk(j) = s
                    && j >= k
                {
                    return Err(bad(format!(
                        "disk {k} has support {j}, which is not an earlier disk"
                    )));
                }
            }
        }
        let n = self.disks.len();
        for (c, ct) in self.contacts.iter().enumerate() {
            if ct.i >= n || ct.j >= n || ct.i == ct.j {
                return Err(bad(format!(
                    "contact {c} has disks ({}, {}) out of range",
                    ct.i, ct.j
                )));
            }
            if !(ct.overlap.is_finite() && ct.force.is_finite() && ct.tangential.is_finite()) {
                return Err(bad(format!("contact {c} has a non-finite value")));
            }
        }
        for (c, ct) in self.wall_contacts.iter().enumerate() {
            if ct.i >= n {
                return Err(bad(format!(
                    "wall contact {c} has disk {} out of range",
                    ct.i
                )));
            }
            if !(ct.overlap.is_finite() && ct.force.is_finite() && ct.tangential.is_finite()) {
                return Err(bad(format!("wall contact {c} has a non-finite value")));
            }
        }
        Ok(())
    }
}

/// Disk-disk pairs `(i, j)` with `i < j` and disk-wall pairs of the stage-1 contact network.
pub type SupportNetwork = (Vec<(usize, usize)>, Vec<(usize, Wall)>);

impl Bed {
    /// The stage-1 contact network from the `supports` of every disk:
    /// disk-disk pairs `(support, disk)` and disk-wall pairs, each once, in
    /// placement order.
    pub fn support_contacts(&self) -> SupportNetwork {
        let mut pairs = Vec::with_capacity(2 * self.disks.len());
        let mut walls = Vec::new();
        for (k, d) in self.disks.iter().enumerate() {
            for s in d.supports {
                match s {
                    Support::Disk(j) => pairs.push((j, k)),
                    Support::Wall(w) => walls.push((k, w)),
                }
            }
        }
        pairs.sort_unstable();
        pairs.dedup();
        walls.dedup();
        (pairs, walls)
    }
}
