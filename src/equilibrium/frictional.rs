//! Placeholder until the frictional model lands.

use super::{Equilibrium, EquilibriumSettings, SolverKind};
use crate::bed::Bed;
use crate::error::{Error, Result};

/// Solves the frictional model.
pub fn solve(
    _bed: &Bed,
    _settings: &EquilibriumSettings,
    _solver: SolverKind,
) -> Result<Equilibrium> {
    Err(Error::setting(
        "--model",
        "the frictional model is not built yet",
    ))
}
