//! Stage 2: static equilibrium of a stage-1 bed under gravity, with every
//! overlap. Three models (see the README, "Models"):
//!
//! * [`Model::Frictional`] (default): contact forces with Coulomb friction on
//!   the stage-1 contacts, as the convex least-complementary-energy program;
//! * [`Model::Contact`] / [`Model::Rigid`]: frictionless one-sided soft disks
//!   over all pairs, contacts found anew as disks move;
//! * [`Model::Bonded`]: the paper's equation (1), two-sided springs on the
//!   stage-1 pairs, with its zero-energy modes detected and reported.
//!
//! Solvers return an [`Equilibrium`]; non-convergence is a [`Status`], never
//! an `Err` (an `Err` means the input was invalid).

use serde::{Deserialize, Serialize};

use crate::bed::{Bed, Contact, Model, WallContact};
use crate::error::{Error, Result};

/// Stage-2 solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SolverKind {
    /// Clarabel interior point: the frictional reference, and the contact SQP.
    Qp,
    /// The scalable frictional method: the support-tree route with an
    /// interior-point first solve on the stiffness pattern (faer), or ADMM
    /// on a reused factorisation of it, each made exact by an active-set polish.
    Admm,
    /// Newton steps with faer's sparse Cholesky/LDLT and a line search.
    Newton,
    /// argmin's L-BFGS (a cross-check; slow on stiff beds).
    Lbfgs,
}

impl SolverKind {
    /// Name on the command line and in bed files.
    pub fn name(self) -> &'static str {
        match self {
            SolverKind::Qp => "qp",
            SolverKind::Admm => "admm",
            SolverKind::Newton => "newton",
            SolverKind::Lbfgs => "lbfgs",
        }
    }

    /// The default (fastest sound) solver of a model.
    pub fn default_for(model: Model) -> Option<SolverKind> {
        match model {
            Model::None => None,
            Model::Frictional => Some(SolverKind::Admm),
            Model::Contact | Model::Bonded => Some(SolverKind::Newton),
            Model::Rigid => Some(SolverKind::Qp),
        }
    }

    /// Solvers that fit a model.
    pub fn allowed_for(model: Model) -> &'static [SolverKind] {
        match model {
            Model::None => &[],
            Model::Frictional => &[SolverKind::Admm, SolverKind::Qp],
            Model::Contact => &[SolverKind::Newton, SolverKind::Lbfgs, SolverKind::Qp],
            Model::Rigid => &[SolverKind::Qp],
            Model::Bonded => &[SolverKind::Newton, SolverKind::Lbfgs],
        }
    }
}

/// Outcome of a stage-2 solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Status {
    /// The residual from the final configuration is within the tolerance.
    Converged,
    /// The iteration cap was reached first.
    MaxIterations,
    /// The packing cannot stand at this friction coefficient (certificate in the diagnostics).
    Infeasible,
    /// The energy has zero-energy (or negative-curvature) modes; the result is not a unique minimum.
    ZeroModes,
    /// A numerical failure (factorisation, stalled line search); see the diagnostics.
    NumericalFailure,
}

impl Status {
    /// Name in bed files and summaries.
    pub fn name(self) -> &'static str {
        match self {
            Status::Converged => "converged",
            Status::MaxIterations => "max-iterations",
            Status::Infeasible => "infeasible",
            Status::ZeroModes => "zero-modes",
            Status::NumericalFailure => "numerical-failure",
        }
    }
}

/// Stage-2 settings. Material parameters live in [`crate::bed::Material`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EquilibriumSettings {
    /// Model to relax with (`none` skips stage 2).
    pub model: Model,
    /// Solver; `None` picks [`SolverKind::default_for`] the model.
    pub solver: Option<SolverKind>,
    /// Residual tolerance: max over disks of |net force| / (m g) (and torque / (m g r)).
    pub tol: f64,
    /// Iteration cap; `None` uses the solver's own default.
    pub max_iter: Option<usize>,
    /// `bonded` model: walls as two-sided springs instead of one-sided contacts.
    pub bonded_walls: bool,
}

impl Default for EquilibriumSettings {
    fn default() -> Self {
        EquilibriumSettings {
            model: Model::Frictional,
            solver: None,
            tol: 1e-9,
            max_iter: None,
            bonded_walls: false,
        }
    }
}

impl EquilibriumSettings {
    /// The solver that will run.
    pub fn resolved_solver(&self) -> Option<SolverKind> {
        self.solver.or_else(|| SolverKind::default_for(self.model))
    }

    /// Checks ranges and that the solver fits the model.
    pub fn validate(&self) -> Result<()> {
        if !(self.tol.is_finite() && self.tol > 0.0) {
            return Err(Error::setting(
                "--tol",
                format!("must be finite and > 0, got {}", self.tol),
            ));
        }
        if self.max_iter == Some(0) {
            return Err(Error::setting("--max-iter", "must be >= 1"));
        }
        if let Some(s) = self.solver
            && !SolverKind::allowed_for(self.model).contains(&s)
        {
            let names: Vec<_> = SolverKind::allowed_for(self.model)
                .iter()
                .map(|s| s.name())
                .collect();
            return Err(Error::setting(
                "--solver",
                format!(
                    "{} does not fit model {} (use one of: {})",
                    s.name(),
                    self.model.name(),
                    if names.is_empty() {
                        "none".into()
                    } else {
                        names.join(", ")
                    }
                ),
            ));
        }
        Ok(())
    }
}

/// A stage-2 result: final positions and every contact force.
#[derive(Debug, Clone, PartialEq)]
pub struct Equilibrium {
    /// Final centres, same order as the input disks.
    pub positions: Vec<[f64; 2]>,
    /// Rotations (rad), where the route yields them (frictional).
    pub theta: Option<Vec<f64>>,
    /// Disk-disk contacts with overlap, force and tangential force from the final positions.
    pub contacts: Vec<Contact>,
    /// Disk-wall contacts.
    pub wall_contacts: Vec<WallContact>,
    /// How the solve ended.
    pub status: Status,
    /// Solver that ran.
    pub solver: SolverKind,
    /// Iterations, as the solver counts them.
    pub iterations: usize,
    /// Energy at the solution (J).
    pub energy: f64,
    /// Solver-specific diagnostics (a JSON object).
    pub diagnostics: serde_json::Value,
}

/// Relaxes a stage-1 bed with `settings.model`.
///
/// # Errors
/// Invalid settings, or a model that cannot take this bed (e.g. `none`).
pub fn relax(bed: &Bed, settings: &EquilibriumSettings) -> Result<Equilibrium> {
    settings.validate()?;
    bed.material.validate()?;
    let solver = settings
        .resolved_solver()
        .ok_or_else(|| Error::setting("--model", "model none has no stage 2"))?;
    match settings.model {
        Model::None => Err(Error::setting("--model", "model none has no stage 2")),
        Model::Frictional => frictional::solve(bed, settings, solver),
        Model::Contact | Model::Rigid => contact::solve(bed, settings, solver),
        Model::Bonded => bonded::solve(bed, settings, solver),
    }
}

pub mod bonded;
pub mod contact;
pub mod energy;
pub mod fire;
pub mod frictional;
pub mod lbfgs;
pub mod newton;
pub mod sqp;

impl Equilibrium {
    /// The bed with this solution's positions, rotations and contacts, marked
    /// with `model`. Metrics are left as they were (the pipeline recomputes them).
    pub fn applied_to(&self, bed: &Bed, model: Model) -> Bed {
        let mut out = bed.clone();
        out.model = model;
        for (k, d) in out.disks.iter_mut().enumerate() {
            d.x = self.positions[k][0];
            d.y = self.positions[k][1];
            d.theta = self.theta.as_ref().map(|t| t[k]);
        }
        out.contacts = self.contacts.clone();
        out.wall_contacts = self.wall_contacts.clone();
        out
    }
}
