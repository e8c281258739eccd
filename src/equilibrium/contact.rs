//! The `contact` model (frictionless one-sided soft disks over all pairs,
//! contacts found anew as disks move) and its non-penetrating limit `rigid`.
//!
//! `U = sum_{all pairs} k_n/2 max(0, R_i + R_j - d_ij)^2 + walls alike + sum m g y`.
//! Solvers: `newton` ([`super::newton`]), `lbfgs` ([`super::lbfgs`]) and
//! `qp` ([`super::sqp`], sequential QPs in Clarabel, also the only solver of
//! `rigid`). All of them solve for the displacements from the stage-1
//! positions. The listed contacts are every overlapping pair at the final
//! positions, found anew with a grid, with `force = k_n * overlap`, so the
//! residual of [`crate::balance::residuals`] measures exactly the state returned.

use serde_json::json;

use super::energy::Energy;
use super::newton::{self, NewtonSettings};
use super::{Equilibrium, EquilibriumSettings, SolverKind, Status};
use crate::bed::{Bed, Contact, Model, WallContact};
use crate::error::{Error, Result};

/// Solves the contact (or rigid) model of a stage-1 bed.
///
/// # Errors
/// A solver that does not fit the model, or an invalid bed.
pub fn solve(bed: &Bed, settings: &EquilibriumSettings, solver: SolverKind) -> Result<Equilibrium> {
    bed.validate()?;
    let model = match settings.model {
        Model::Rigid => Model::Rigid,
        _ => Model::Contact,
    };
    if !SolverKind::allowed_for(model).contains(&solver) {
        return Err(Error::setting(
            "--solver",
            format!("{} does not fit model {}", solver.name(), model.name()),
        ));
    }
    if bed.disks.is_empty() {
        return Ok(empty(solver));
    }
    match (model, solver) {
        (Model::Contact, SolverKind::Newton) => Ok(solve_newton(bed, settings)),
        (Model::Contact, SolverKind::Lbfgs) => Ok(super::lbfgs::solve_contact(bed, settings)),
        (Model::Contact, SolverKind::Qp) => Ok(super::sqp::solve_contact(bed, settings)),
        (Model::Rigid, SolverKind::Qp) => Ok(super::sqp::solve_rigid(bed, settings)),
        _ => unreachable!("checked against allowed_for above"),
    }
}

fn empty(solver: SolverKind) -> Equilibrium {
    Equilibrium {
        positions: Vec::new(),
        theta: None,
        contacts: Vec::new(),
        wall_contacts: Vec::new(),
        status: Status::Converged,
        solver,
        iterations: 0,
        energy: 0.0,
        diagnostics: json!({}),
    }
}

/// Newton settings shared by the contact and bonded models.
pub(crate) fn newton_settings(bed: &Bed, tol: f64, max_iter: Option<usize>) -> NewtonSettings {
    let rmin = bed.disks.iter().map(|d| d.r).fold(f64::INFINITY, f64::min);
    NewtonSettings {
        tol,
        max_iter: max_iter.unwrap_or(2000),
        step_cap: 0.2 * rmin,
        reg: 1e-9,
    }
}

fn solve_newton(bed: &Bed, settings: &EquilibriumSettings) -> Equilibrium {
    let e = Energy::contact(bed);
    let ns = newton_settings(bed, 0.25 * settings.tol, settings.max_iter);
    let out = newton::minimise(&e, vec![0.0; 2 * bed.disks.len()], &ns);
    let mut diag = out.diagnostics(&ns);
    diag.insert("step_cap_m".into(), json!(ns.step_cap));
    let diag = serde_json::Value::Object(diag);
    finish(
        bed,
        &e,
        &out.u,
        out.status,
        SolverKind::Newton,
        out.iterations,
        diag,
        Model::Contact,
        settings.tol,
    )
}

/// Builds the result from final displacements: contacts found anew, forces
/// `k_n * overlap`, the residual measured from them, and common diagnostics
/// (largest move in radii, neighbour-list rebuilds, disks with fewer than two
/// contacts, whose Hessian block is singular). A solver that says
/// `Converged` but whose measured residual exceeds `tol` is reported as
/// `MaxIterations`: the measurement wins.
#[allow(clippy::too_many_arguments)]
pub(crate) fn finish(
    bed: &Bed,
    e: &Energy,
    u: &[f64],
    status: Status,
    solver: SolverKind,
    iterations: usize,
    mut diag: serde_json::Value,
    model: Model,
    tol: f64,
) -> Equilibrium {
    let n = bed.disks.len();
    let (pairs, walls) = e.loaded_terms(u);
    let mut count = vec![0usize; n];
    let contacts: Vec<Contact> = pairs
        .iter()
        .map(|&(i, j, overlap, force)| {
            count[i] += 1;
            count[j] += 1;
            Contact {
                i,
                j,
                overlap,
                force,
                tangential: 0.0,
            }
        })
        .collect();
    let wall_contacts: Vec<WallContact> = walls
        .iter()
        .map(|&(i, wall, overlap, force)| {
            count[i] += 1;
            WallContact {
                i,
                wall,
                overlap,
                force,
                tangential: 0.0,
            }
        })
        .collect();
    let positions: Vec<[f64; 2]> = (0..n).map(|i| e.position(u, i)).collect();
    let max_move_over_r = (0..n)
        .map(|i| {
            let d = e.total_displacement(u, i);
            d[0].hypot(d[1]) / bed.disks[i].r
        })
        .fold(0.0, f64::max);
    let mut eq = Equilibrium {
        positions,
        theta: None,
        contacts,
        wall_contacts,
        status,
        solver,
        iterations,
        energy: e.value(u),
        diagnostics: serde_json::Value::Null,
    };
    let residual = crate::balance::residuals(&eq.applied_to(bed, model)).max();
    if eq.status == Status::Converged && (residual > tol || residual.is_nan()) {
        eq.status = Status::MaxIterations;
    }
    if let Some(obj) = diag.as_object_mut() {
        obj.insert("max_residual".into(), json!(residual));
        obj.insert("max_displacement_over_r".into(), json!(max_move_over_r));
        obj.insert("neighbour_list_builds".into(), json!(e.list_builds()));
        obj.insert(
            "disks_under_two_contacts".into(),
            json!(count.iter().filter(|&&c| c < 2).count()),
        );
    }
    eq.diagnostics = diag;
    eq
}
