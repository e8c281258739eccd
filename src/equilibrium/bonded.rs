//! Placeholder until the bonded model lands.

use super::{Equilibrium, EquilibriumSettings, SolverKind};
use crate::bed::Bed;
use crate::error::{Error, Result};

/// Solves the bonded model.
pub fn solve(
    _bed: &Bed,
    _settings: &EquilibriumSettings,
    _solver: SolverKind,
) -> Result<Equilibrium> {
    Err(Error::setting(
        "--model",
        "the bonded model is not built yet",
    ))
}
