//! Placeholder until the contact model lands.

use super::{Equilibrium, EquilibriumSettings, SolverKind};
use crate::bed::Bed;
use crate::error::{Error, Result};

/// Solves the contact model.
pub fn solve(
    _bed: &Bed,
    _settings: &EquilibriumSettings,
    _solver: SolverKind,
) -> Result<Equilibrium> {
    Err(Error::setting(
        "--model",
        "the contact model is not built yet",
    ))
}
