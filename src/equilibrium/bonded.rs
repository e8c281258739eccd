//! The `bonded` model: the paper's equation (1) exactly,
//! `U = sum_{(i,j) in J} k/2 (|x_i - x_j| - (R_i + R_j))^2 + sum m g y`, `J`
//! the stage-1 disk-disk contacts, two-sided; walls one-sided soft contacts
//! for every disk, or two-sided springs on the stage-1 wall supports with
//! `bonded_walls`.
//!
//! On stage-1 packings this network is isostatic (two supports per disk), so
//! it has zero-energy motions (a bottom row sliding on the frictionless
//! floor once a one-sided wall lets go), lets disks that were not in contact
//! pass through each other, and can buckle under its own prestress. The
//! solver does not hide this. It reports, in the diagnostics:
//! * the inertia of the network as placed (`stage1_hessian_zero`,
//!   `stage1_hessian_negative`: the Hessian at the stage-1 positions with
//!   touching walls closed), where the mechanisms show;
//! * the inertia of the exact Hessian at the result (`hessian_negative`,
//!   `hessian_zero`: eigenvalues below / within `1e-10 k_n`), all
//!   eigenvalues on small beds, shifted sparse `LDL^T` on large ones;
//! * `max_displacement_over_r`;
//! * `new_overlaps`: non-bonded pairs that overlap at the result (and the
//!   deepest, over the smaller radius);
//! * `bonds_in_tension`.
//!
//! Status `ZeroModes` when the balance holds but the Hessian is singular or
//! indefinite there: a stationary point that is not a unique minimum.

use serde_json::json;

use super::contact::{FireLog, finish, newton_settings};
use super::energy::Energy;
use super::newton::{self, inertia};
use super::{Equilibrium, EquilibriumSettings, SolverKind, Status};
use crate::bed::{Bed, Model};
use crate::error::{Error, Result};

/// Eigenvalues with `|lambda| <= ZERO_TOL k_n` count as zero modes. Physical
/// soft modes of a prestressed network have curvature ~ k_n overlap / d
/// (1e-6..1e-4 k_n), round-off ~1e-16 k_n times the condition number.
pub const ZERO_TOL: f64 = 1e-10;

/// Solves the bonded model of a stage-1 bed.
///
/// # Errors
/// A solver that does not fit the model, or an invalid bed.
pub fn solve(bed: &Bed, settings: &EquilibriumSettings, solver: SolverKind) -> Result<Equilibrium> {
    bed.validate()?;
    if !SolverKind::allowed_for(Model::Bonded).contains(&solver) {
        return Err(Error::setting(
            "--solver",
            format!("{} does not fit model bonded", solver.name()),
        ));
    }
    let e = Energy::bonded(bed, settings.bonded_walls);
    let n = bed.disks.len();
    let (u, status, iterations, mut diag) = match solver {
        SolverKind::Lbfgs => {
            super::lbfgs::minimise(&e, vec![0.0; 2 * n], settings.tol, settings.max_iter)
        }
        _ => {
            let ns = newton_settings(bed, 0.25 * settings.tol, settings.max_iter);
            // The network buckles by ~10 radii from the placed positions:
            // FIRE does that, Newton the last digits (measured on the
            // 200-disk packing of Fig. 5, 10 multistart starts: 10 converge
            // in 16 s, against 2 in 38 s with Newton alone). A start already
            // within FIRE's tolerance takes no FIRE step.
            let mut fire = FireLog::default();
            let u0 = fire.stage(&e, vec![0.0; 2 * n]);
            let out = newton::minimise(&e, u0, &ns);
            let mut d = out.diagnostics(&ns);
            fire.record(&mut d);
            let d = serde_json::Value::Object(d);
            (out.u, out.status, out.iterations, d)
        }
    };
    let trip = e.hessian(&u, true);
    let obj = diag.as_object_mut().expect("diagnostics are an object");
    // The network as placed: where the zero modes come from. With every
    // touching wall closed it is rigid; but a one-sided wall cannot pull, so
    // solve the linear statics once, let go of the walls that would pull, and
    // count the zero modes left (a floor row that can slide, held sideways by
    // nothing).
    match placed_network_modes(&Energy::bonded(bed, settings.bonded_walls)) {
        Ok((pulling, i)) => {
            obj.insert("stage1_walls_pulling".into(), json!(pulling));
            obj.insert("stage1_hessian_negative".into(), json!(i.negative));
            obj.insert("stage1_hessian_zero".into(), json!(i.zero));
        }
        Err(msg) => {
            obj.insert("stage1_inertia_error".into(), json!(msg));
        }
    }
    // A failed factorisation at the result is itself a sign of a singular
    // Hessian: counted as one mode rather than a guessed count.
    let modes = newton::record_inertia(obj, 2 * n, &trip, ZERO_TOL * e.k)
        .map_or(1, |i| i.negative + i.zero);
    obj.insert("zero_tol_over_k_n".into(), json!(ZERO_TOL));
    let overlaps = e.unbonded_overlaps(&u);
    let deepest = overlaps
        .iter()
        .map(|&(i, j, o)| o / e.r[i].min(e.r[j]))
        .fold(0.0, f64::max);
    obj.insert("new_overlaps".into(), json!(overlaps.len()));
    obj.insert("deepest_new_overlap_over_r".into(), json!(deepest));
    obj.insert("bonded_walls".into(), json!(settings.bonded_walls));
    let mut eq = finish(
        bed,
        &e,
        &u,
        status,
        solver,
        iterations,
        diag,
        Model::Bonded,
        settings.tol,
    );
    let tension = eq.contacts.iter().filter(|c| c.force < 0.0).count();
    if let Some(o) = eq.diagnostics.as_object_mut() {
        o.insert("bonds_in_tension".into(), json!(tension));
    }
    if eq.status == Status::Converged && modes > 0 {
        eq.status = Status::ZeroModes;
    }
    Ok(eq)
}

/// Inertia of the stage-1 network after the one-sided walls that would have
/// to pull are let go; and how many there were. `e` must be fresh (not
/// folded by a solve), so that `u = 0` is the stage-1 configuration.
fn placed_network_modes(e: &Energy) -> std::result::Result<(usize, newton::Inertia), String> {
    use crate::container::Wall;
    let n = e.n();
    let u0 = vec![0.0; 2 * n];
    let rmin = e.r.iter().copied().fold(f64::INFINITY, f64::min);
    let base = e.hessian(&u0, true);
    // One-sided walls the disks touch as placed (stage-1 overlap is 0 up to round-off).
    let mut touching = Vec::new();
    for i in 0..n {
        for w in Wall::ALL {
            let bonded = e.wall_bonds[i] & super::energy::wall_bit(w) != 0;
            let (o, dir) = e.wall_term(&u0, i, w);
            if !bonded && o > -1e-9 * rmin {
                touching.push((i, o, dir));
            }
        }
    }
    let wall_entry = |&(i, _, dir): &(usize, f64, [f64; 2])| {
        let c = if dir[0] != 0.0 { 2 * i } else { 2 * i + 1 };
        (c, c, e.k)
    };
    let mut closed = base.clone();
    closed.extend(touching.iter().map(wall_entry));
    closed.extend((0..2 * n).map(|k| (k, k, 1e-9 * e.k)));
    let mut grad = vec![0.0; 2 * n];
    e.gradient(&u0, &mut grad);
    let mut d: Vec<f64> = grad.iter().map(|g| -g).collect();
    newton::Factoriser::default().solve(2 * n, &closed, &mut d)?;
    let holding: Vec<_> = touching
        .iter()
        .filter(|(i, o, dir)| o + dir[0] * d[2 * i] + dir[1] * d[2 * i + 1] > 0.0)
        .copied()
        .collect();
    let mut open = base;
    open.extend(holding.iter().map(wall_entry));
    let i = inertia(2 * n, &open, ZERO_TOL * e.k)?;
    Ok((touching.len() - holding.len(), i))
}
