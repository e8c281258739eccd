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
use super::fire::{self, FireSettings};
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

/// Stiffness steps of the Newton continuation (each `k` ten times the last).
const STIFFEN: f64 = 10.0;
/// Residual (over `m g`) each softened stage is solved to.
const STAGE_TOL: f64 = 1e-3;
/// Residual FIRE relaxes each stage to before Newton (a softened stage is
/// then done): measured on the 1000-disk stage-1 bed of seed 1, Newton
/// needs 2 iterations after it at `k_n`.
const FIRE_TOL: f64 = 1e-3;
/// Deepest overlap (over the smallest radius) above which a start is far
/// from any equilibrium and is relaxed like a stage-1 bed.
const FAR_OVERLAP: f64 = 1e-2;
/// FIRE steps per stage at most (Newton goes on from wherever it stops).
/// Measured at 1e4 disks: with 2e5 the third stage stopped at residual 7.8
/// and Newton needed 1121 iterations there (490 s in all); uncapped, FIRE
/// took 376 981 steps and Newton 2 iterations at the end (324 s).
const FIRE_MAX_STEPS: usize = 2_000_000;

/// First stiffness of the continuation: soft enough that the deepest
/// overlap is ~1 % of a mean radius (estimated from the weight of one
/// column of disks over the floor), never stiffer than `k_n`, never softer
/// than `1e-4 k_n`.
fn start_stiffness(bed: &Bed, k: f64) -> f64 {
    let n = bed.disks.len() as f64;
    let g = bed.material.g.abs().max(f64::MIN_POSITIVE);
    let rmean = bed.disks.iter().map(|d| d.r).sum::<f64>() / n;
    let weight: f64 = bed.disks.iter().map(|d| d.m * g).sum();
    let column = weight * 2.0 * rmean / bed.container.width;
    let soft = column / (0.01 * rmean);
    soft.clamp(1e-4 * k, k)
}

/// The stiffnesses of the continuation: from [`start_stiffness`] up by
/// `STIFFEN` to `k`, or `k` alone for a start that is not softened.
fn stiffness_ladder(bed: &Bed, k: f64, softened: bool) -> Vec<f64> {
    let mut kk = if softened { start_stiffness(bed, k) } else { k };
    let mut ladder = vec![kk];
    while kk < k {
        kk = (kk * STIFFEN).min(k);
        ladder.push(kk);
    }
    ladder
}

/// Whether a start is relaxed from a softened bed: one without overlaps (a
/// stage-1 bed) or far from any equilibrium (an overlap of `FAR_OVERLAP`
/// r, a thousand times those of a settled bed: `multistart`'s perturbed
/// starts). A bed near equilibrium sits in some basin, and softening it
/// would let it leave that basin.
fn needs_softening(e: &Energy) -> bool {
    let (pairs, walls) = e.loaded_terms(&vec![0.0; 2 * e.n()]);
    let rmin = e.r.iter().copied().fold(f64::INFINITY, f64::min);
    let deepest = pairs
        .iter()
        .map(|p| p.2)
        .chain(walls.iter().map(|w| w.2))
        .fold(0.0, f64::max);
    deepest <= 1e-9 * rmin || deepest > FAR_OVERLAP * rmin
}

/// FIRE's part of a relaxation (the contact model's continuation, the
/// bonded model's start): what it did, stage by stage.
#[derive(Default)]
pub(crate) struct FireLog {
    steps: usize,
    restarts: usize,
    stages: Vec<serde_json::Value>,
}

impl FireLog {
    /// Relaxes `u` by FIRE at the current stiffness `e.k` to `FIRE_TOL`.
    pub(crate) fn stage(&mut self, e: &Energy, u: Vec<f64>) -> Vec<f64> {
        let fire = FireSettings {
            tol: FIRE_TOL,
            max_steps: FIRE_MAX_STEPS,
        };
        let relaxed = fire::minimise(e, u, &fire);
        self.steps += relaxed.steps;
        self.restarts += relaxed.restarts;
        self.stages.push(json!({
            "k_n": e.k,
            "fire_steps": relaxed.steps,
            "fire_residual": relaxed.residual,
        }));
        let mut u = relaxed.u;
        e.fold(&mut u);
        u
    }

    /// Writes `fire_steps`, `fire_restarts` and the per-stage `stages`.
    pub(crate) fn record(self, diag: &mut serde_json::Map<String, serde_json::Value>) {
        diag.insert("fire_steps".into(), json!(self.steps));
        diag.insert("fire_restarts".into(), json!(self.restarts));
        diag.insert("stages".into(), json!(self.stages));
    }
}

/// The start the `lbfgs` and `qp` solvers take on a bed that
/// [`needs_softening`]: the stiffness continuation relaxed by FIRE alone,
/// ending within `FIRE_TOL` at `k_n` (zero displacements otherwise), and
/// FIRE's account for the diagnostics. Each solver then converges from
/// there, as Newton does.
pub(crate) fn fire_start(
    bed: &Bed,
    e: &mut Energy,
) -> (Vec<f64>, serde_json::Map<String, serde_json::Value>) {
    let mut u = vec![0.0; 2 * e.n()];
    let mut fire = FireLog::default();
    if needs_softening(e) {
        let k = e.k;
        for kk in stiffness_ladder(bed, k, true) {
            e.k = kk;
            u = fire.stage(e, u);
        }
        e.k = k;
    }
    let mut diag = serde_json::Map::new();
    fire.record(&mut diag);
    (u, diag)
}

fn solve_newton(bed: &Bed, settings: &EquilibriumSettings) -> Equilibrium {
    let mut e = Energy::contact(bed);
    let k = e.k;
    let mut ns = newton_settings(bed, 0.25 * settings.tol, settings.max_iter);
    let cap = ns.max_iter;
    // Continuation in stiffness. A stage-1 bed rearranges by radii, and
    // with stiff disks each Newton step can move a rolling disk only as far
    // as its curvature allows before the penetration `s^2 / 2 d` exceeds a
    // few equilibrium overlaps: steps of ~sqrt(2 d m g / k). Softer disks
    // rearrange in proportionally fewer, longer steps; each stiffening then
    // starts next to its minimum. Only the last stage, at the true `k_n`,
    // decides the result and its residual.
    // Within each stage FIRE does the rearranging (one gradient a step, as
    // many steps as the fall needs) and Newton the last digits: measured on
    // 1000-disk stage-1 beds, seeds 1-6, 4.8-12.5 s against 23-37 s of
    // Newton alone (1101-1672 iterations), and 3000-disk beds that Newton
    // alone left at its 2000-iteration cap converge.
    // Which starts are softened: [`needs_softening`].
    let softened = needs_softening(&e);
    let ladder = stiffness_ladder(bed, k, softened);
    let mut u = vec![0.0; 2 * bed.disks.len()];
    let (mut iterations, mut stages) = (0usize, 0usize);
    let mut totals = [0usize; 6];
    let mut fire = FireLog::default();
    let out = loop {
        let kk = ladder[stages];
        e.k = kk;
        let last = stages + 1 == ladder.len();
        ns.tol = if last { 0.25 * settings.tol } else { STAGE_TOL };
        ns.max_iter = cap.saturating_sub(iterations).max(1);
        if softened {
            // The rearrangement by radii is FIRE's; Newton finishes the stage.
            u = fire.stage(&e, u);
        }
        let out = newton::minimise_contact(&e, u, &ns);
        if !softened {
            fire.stages.push(json!({ "k_n": kk }));
        }
        if let Some(serde_json::Value::Object(m)) = fire.stages.last_mut() {
            m.insert("newton_iterations".into(), json!(out.iterations));
            m.insert("newton_residual".into(), json!(out.residual));
        }
        iterations += out.iterations;
        stages += 1;
        for (t, v) in totals.iter_mut().zip([
            out.symbolic_analyses,
            out.factorisations,
            out.backtracks,
            out.corrections,
            out.capped_steps,
            out.gauss_newton_steps,
        ]) {
            *t += v;
        }
        if last || out.status == Status::NumericalFailure || iterations >= cap {
            break out;
        }
        u = out.u;
    };
    e.k = k;
    // Stopped before the last stage: not a result at `k_n`.
    let status = if stages == ladder.len() {
        out.status
    } else {
        Status::MaxIterations
    };
    let mut diag = out.diagnostics(&ns);
    diag.insert("step_cap_m".into(), json!(ns.step_cap));
    diag.insert("continuation_stages".into(), json!(stages));
    diag.insert("symbolic_analyses".into(), json!(totals[0]));
    diag.insert("factorisations".into(), json!(totals[1]));
    diag.insert("backtracks".into(), json!(totals[2]));
    diag.insert("second_order_corrections".into(), json!(totals[3]));
    diag.insert("capped_steps".into(), json!(totals[4]));
    diag.insert("gauss_newton_steps".into(), json!(totals[5]));
    diag.insert("final_stage_iterations".into(), json!(out.iterations));
    fire.record(&mut diag);
    let diag = serde_json::Value::Object(diag);
    finish(
        bed,
        &e,
        &out.u,
        status,
        SolverKind::Newton,
        iterations,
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
    if let Some(obj) = diag.as_object_mut() {
        obj.insert("max_displacement_over_r".into(), json!(max_move_over_r));
        obj.insert("neighbour_list_builds".into(), json!(e.list_builds()));
        obj.insert(
            "disks_under_two_contacts".into(),
            json!(count.iter().filter(|&&c| c < 2).count()),
        );
        if model == Model::Contact {
            // Whether the result is a strict minimum (what `multistart`
            // reports): a disk held by nothing sideways (on the floor
            // alone) or a rattler leaves zero eigenvalues, an unstable
            // stationary point negative ones. (`bonded` records its own.)
            let tol = super::bonded::ZERO_TOL * e.k;
            newton::record_inertia(obj, 2 * n, &e.hessian(u, true), tol);
        }
    }
    assemble(
        bed,
        model,
        tol,
        Equilibrium {
            positions,
            theta: None,
            contacts,
            wall_contacts,
            status,
            solver,
            iterations,
            energy: e.value(u),
            diagnostics: diag,
        },
    )
}

/// The one place a frictionless result (`contact`, `rigid`) becomes an
/// [`Equilibrium`]: the residual is measured from the listed forces at the
/// listed positions ([`crate::balance::residuals`]) and written into the
/// diagnostics as `max_residual`; a solver that says `Converged` while the
/// measurement exceeds `tol` (or is NaN) is reported as `MaxIterations`.
pub(crate) fn assemble(bed: &Bed, model: Model, tol: f64, mut eq: Equilibrium) -> Equilibrium {
    let residual = crate::balance::residuals(&eq.applied_to(bed, model)).max();
    if eq.status == Status::Converged && (residual > tol || residual.is_nan()) {
        eq.status = Status::MaxIterations;
    }
    if let Some(obj) = eq.diagnostics.as_object_mut() {
        obj.insert("max_residual".into(), json!(residual));
    }
    eq
}
