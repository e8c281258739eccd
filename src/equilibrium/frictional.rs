//! The `frictional` model: static equilibrium of the stage-1 contact network
//! (walls included) with Coulomb friction, as the convex least-energy program
//!
//! ```text
//! min  sum_c f_n^2 / 2 k_n + f_t^2 / 2 k_t + g_c f_n
//! s.t. B f = load (force x, y and torque of every disk)
//!      f_n >= 0,  |f_t| <= mu f_n
//! ```
//!
//! whose balance multipliers are the displacements `u` and `R theta`. `g_c`
//! is the gap of a potential contact (a near pair or wall, found with the
//! cell grid, that the displacement could close).
//!
//! # Scaling
//! Forces are scaled by the mean weight `W`, lengths by `L = W / k_n` and the
//! torque rows divided by each disk's radius, so the objective is O(1) and
//! the reduced stiffness is well conditioned (raw SI: condition ~8e9, and an
//! objective of ~1e-14 that sinks below solver tolerances).
//!
//! # Routes
//! First the *support tree* (module `tree`): stage 1 made every contact the
//! support of one disk, so the program's forces (without gap or history
//! terms) fix the positions, disk by disk in placement order, with every
//! overlap exactly `f_n / k_n`; forces and positions alternate until the
//! residual in the final geometry is within the tolerance (3-4 rounds).
//! Where that does not apply or converge, the re-linearisation below.
//!
//! The first solve of a route:
//! * [`SolverKind::Qp`]: Clarabel solves the QP (the reference).
//! * [`SolverKind::Admm`]: the interior-point method of module `ipm` on the
//!   stiffness pattern; where it does not settle (an infeasible or
//!   degenerate program), Clarabel on beds of up to 5000 disks (its
//!   certificate in seconds), ADMM on `f = z`, `z` in the cones, with the
//!   all-sticking stiffness factored once by faer above that or where
//!   Clarabel's classes defeat the polish. Later re-linearisation steps
//!   start from the previous classes and go down the same list when those
//!   do not settle, the interior-point method warm-started from the
//!   previous step's iterate. Far from the end (residual above 1e-4 of the
//!   weight) a step whose polish does not settle takes the interior-point
//!   iterate as it is: the next linearisation corrects it, and the last
//!   steps are exact. (At 1e4 disks degenerate contacts defeat the polish
//!   on most early steps; each of those used to go to ADMM, 35-70 s.)
//!
//! Both then *polish*: with the classes (stick / slide with sign / open) fixed
//! the problem is equality constrained and reduces to one sparse SPD solve
//! with the stiffness `K = B D H^-1 D^T B^T` (symbolic analysis once per
//! network); the trial forces are projected on the cones, classes that
//! disagree are repaired and the solve repeated until force and
//! complementarity are exact. Interior-point forces are accurate to ~1e-10
//! only, and the bed must balance to 1e-9 of the lightest disk's weight.
//!
//! # Re-linearisation
//! Displacements reach ~1e-3 r through soft modes while overlaps are ~1e-5 r,
//! so normals and lever arms from stage-1 geometry leave residuals of order
//! 1e-2 m g. Each outer step linearises about the current positions: the
//! linear terms are the current overlaps (`a_n = -overlap`) and the current
//! tangential spring stretch (`a_t = -f_t / k_t`, the friction history), and
//! the step's increment is added to the displacement.
//!
//! The convex program's multipliers are *associated* displacements: a
//! sliding contact dilates (its overlap falls short of `f_n / k_n` by
//! `mu` times its slip), and the bed file is checked against
//! `f_n = k_n overlap` from the final positions. Re-linearising about the
//! true overlaps lets the bed creep until no contact slips any further: the
//! fixed point is the non-associated (no dilatancy) equilibrium. Near it
//! (residual <= 1e-4) a step first tries the non-associated system directly
//! (sliding normal force from the overlap, `f_t = s mu f_n`; a non-symmetric
//! block, solved by GMRES preconditioned with the stiffness factor), which
//! reaches the fixed point in one step when the classes hold. Later steps
//! start from the previous classes (both routes, so both follow the same
//! path); Clarabel or ADMM run again only when those
//! classes cannot be repaired. The solve stops when the residual from the
//! final positions and listed forces (the contract of
//! [`crate::balance::residuals`]) is within the tolerance *and* every loaded
//! contact has `f_n = k_n overlap` well inside what `verify` accepts.
//!
//! The creep is what costs: the residual falls 5-20 % a step. Below 1e-2
//! the next linearisation point is Anderson's mix of the last six
//! (module `anderson`) rather than the last solved configuration, with plain
//! steps after any step that does not cut the residual (measured: a
//! 3000-disk bed in 34 outer steps instead of 59, a 1e4-disk bed in 53
//! instead of 117).

//! # Displacements
//! A step's forces are unique; its displacements are not once contacts open
//! or slide (a disk left free to roll). Each step takes the least-norm
//! increment (in scaled `u`, `R theta`) among those that fit its forces;
//! both routes take the same, so their positions agree too. The
//! equilibrium the steps end in is not unique: it depends on the loading
//! path, which the tangential springs remember ([`solve_from`] starts
//! another one).
//!
//! # Infeasibility
//! If no admissible forces balance the load the packing cannot stand at this
//! `mu`: [`Status::Infeasible`], with the mechanism's disks in the
//! diagnostics. The certificate (Clarabel's, or the direction along which
//! the interior point's or ADMM's multipliers diverge) is checked directly
//! (`B^T w` in the dual cones, `load . w < 0`) and cross-checked with a
//! Farkas LP on the same constraints.

mod admm;
mod anderson;
mod factor;
mod ipm;
mod network;
mod problem;
mod qp;
mod tree;

#[cfg(test)]
mod tests;

use std::collections::HashSet;
use std::time::Instant;

use serde_json::json;

use super::{Equilibrium, EquilibriumSettings, SolverKind, Status};
use crate::bed::{Bed, Contact, Model, WallContact};
use crate::container::Wall;
use crate::error::{Error, Result};

use admm::{AdmmState, AdmmStop};
use anderson::Anderson;
use factor::{Class, NonAssociated, Stiffness};
use network::{Link, Other};
use problem::{PolishOptions, Polished, Problem};

/// Near pairs with a stage-1 gap below this fraction of the smaller radius
/// enter as potential contacts from the start; pairs that overlap later are
/// added when found.
const NEAR_GAP: f64 = 1e-3;
/// Disks listed in `worst_balanced` and `largest_moves` of a bed that did
/// not converge.
const WORST_LISTED: usize = 5;
/// Where the program with [`NEAR_GAP`] is certified infeasible, it is solved
/// again with near pairs up to this gap: a disk that cannot stand on its
/// stage-1 contacts may stand after a slip onto a neighbour a little
/// farther away (measured on bimodal beds: a light disk 1.7e-2 of the
/// smallest radius from the one that holds it). The first certificate is
/// reported if that does not converge: it says more than a failure does.
const WIDE_NEAR_GAP: f64 = 2e-2;
/// Residual below which a re-linearisation step first tries the
/// non-associated solve (far from convergence the classes still change and
/// it rarely holds). Measured: from 1e-4 rather than 1e-6 a 3000-disk bed
/// took 36 steps instead of 64, a 1e4-disk bed 107 instead of 167; with the
/// back-off of [`NONASSOCIATED_RETRY`] they took more (59, 117) cheaper ones,
/// before the Anderson mixing cut those to 32 and 74-82. From 1e-5 rather
/// than 1e-4 (surveyed in session 21, landed in session 22), over 160
/// survey beds: the same statuses, 60 706 GMRES iterations against 83 387
/// (the tries between the two converged 6 times in 87) and 2090 steps
/// against 2074; the default 3000-disk bed in 2.44-2.48 s against
/// 2.69-2.85 s (session 21), 2.49-2.54 s against 2.63-2.95 s (session 22).
const NONASSOCIATED_BELOW: f64 = 1e-5;
/// After a failed non-associated try, the factor by which the residual must
/// fall before the next. Measured against 0.3 (with session 20's retry of a
/// try GMRES gave up on) over 160 survey beds: the same statuses, 1902
/// steps against 1874 on the 77 beds that changed, and 76 157 GMRES
/// iterations against 140 451; at 1e4 disks the same 24 steps.
const NONASSOCIATED_RETRY: f64 = 0.1;
/// Largest [`force_overlap_mismatch`] accepted as converged (a share of
/// verify's tolerance, which allows 1). Not lower: round-off of the
/// positions alone gave ~0.1 on a 1e4-disk bed (measured 0.095, with the
/// residual at 1e-10 for 30 steps, against `1e-12 r` alone). Since
/// session 16 the measure is verify's own tolerance (the radii's sum, and
/// the coordinates' round-off), where it was `1e-12` of the smaller
/// radius, a bound that half an ulp of a 14 cm coordinate (the default
/// 1e5-disk bed) fills to a third. The same bound holds where a step's
/// forces stand unmoved: on that bed (session 17) the solve ended so at
/// step 54, with this at 0.21, after 14 steps whose moved residual stayed
/// at 0.8-7.6e-9.
const MISMATCH_TOL: f64 = 0.25;
/// Steps a solve may take by a converged interior point's iterate in place
/// of ADMM (at or below [`LP_CHECK_MAX_DISKS`] disks). The beds it helped
/// took 1-3; where it goes on, the residual creeps at the iterate's
/// accuracy floor (its merit is relative to the mean weight, the residual
/// to each disk's own): on the bernoulli 5000-disk bed of seed 4 the wider
/// near pairs' retry crept at ~1e-6 to the 200-step cap, each step with a
/// Clarabel solve, 493 s against ADMM's 50 s to the same verdict. With
/// `qp` it also caps the inexact steps Clarabel's forces take nearer the
/// end (the same count, not tuned for them: the Table-2 beds that needed
/// them converged with it).
const MAX_INEXACT_FALLBACKS: usize = 5;
/// Relative accuracy of the interior-point solve (the polish makes it exact).
const IPM_EPS: f64 = 1e-9;
/// Largest interior-point merit whose iterate may stand in for an exact
/// step: [`INEXACT_SHARE`] of the residual the step starts from, at least
/// this and at most the interior point's acceptance (this alone on the
/// first step).
const INEXACT_MERIT: f64 = 1e-7;
/// An inexact step's error against the error it corrects. The balance rows
/// of the interior point have a floor on large beds (the shift times the
/// displacements along soft modes): measured on the default 1e5-disk bed,
/// the third step's iterate stalled at merit 1.16e-7, its residual 12.8,
/// and with the fixed bound of 1e-7 the step went to ADMM (still there
/// 15 minutes later, when the run was stopped).
const INEXACT_SHARE: f64 = 1e-3;
/// Residual (from the final positions) above which a re-linearisation step
/// may be inexact: below it the steps are polished, so the last one is exact.
const INEXACT_ABOVE: f64 = 1e-4;
/// Anderson acceleration of the re-linearisation ([`anderson`]): the
/// number of past steps mixed, and the residual below which it starts
/// (above it hundreds of classes change a step and the history misleads).
/// Measured on the default 3000-disk bed in session 5, with the first guard
/// below: 32 outer steps instead of 59 (3, 6 or 10 steps mixed alike; from
/// the first step, 71).
const ANDERSON_DEPTH: usize = 6;
const ANDERSON_BELOW: f64 = 1e-2;
/// The history is dropped after a step that does not cut the residual (by
/// this factor), and the next [`ANDERSON_COOLDOWN`] steps are plain ones
/// (they follow the new classes, and the history restarts from them); the
/// mixing stops for good once the best residual is [`ANDERSON_STALL`] steps
/// old. Measured on the default beds of 1500-3000 disks, seeds 1-6 (20
/// that take the re-linearisation): with a guard of 0.9 and no cool-down
/// the history was dropped at every other step on one (seed 1, 2000
/// disks) and its residual stalled near 5e-5 until the step cap (200), where
/// plain steps converge in 34; with these, 888 steps in all against 1124
/// (seeds 1-3 alone: 476 against 702, and 741 plain).
const ANDERSON_GUARD: f64 = 1.0;
const ANDERSON_COOLDOWN: usize = 2;
const ANDERSON_STALL: usize = 20;
/// Rounds of the polish warm-started from the previous step's classes
/// (measured at 1e4 disks: 2-6 when it settles; the rest ran to any cap).
const WARM_ROUNDS: usize = 6;
/// Residual above which a warm polish is not tried again after a failure:
/// the interior point finds the classes instead. Measured on 160 survey
/// beds and the 1e4 bed: none of the 437 that followed a failure above 1e-2
/// settled, 26 of 312 between 1e-3 and 1e-2 (three rounds each, against the
/// ~15 factorisations of an interior point and its polish). Over the 160
/// beds: the same statuses, steps and GMRES iterations, and 3.6 % fewer
/// factorisations (from 1e-3, 4.7 %, but one bed took 58 steps instead of
/// 49: an interior point's increment is not the polish's).
const WARM_RETRY_BELOW: f64 = 1e-2;
/// Largest balance residual of a settled polish, relative to the
/// tolerance, taken as the solve's round-off floor rather than as a class
/// set that cannot carry the load ([`Solve::at_round_off_floor`]).
const ROUND_OFF_FLOOR: f64 = 1e3;
/// Cap on interior-point iterations before ADMM takes over.
const IPM_MAX_ITER: usize = 80;
/// Cap on force/position rounds of the support-tree route.
const MAX_TREE_ROUNDS: usize = 30;
/// Cap on re-linearisations.
const MAX_OUTER: usize = 200;
/// Default cap on inner (ADMM) iterations over the whole solve.
const DEFAULT_INNER: usize = 20_000;
/// Largest bed for which an ADMM infeasibility certificate is also
/// cross-checked with the Farkas LP (Clarabel's time grows ~N^2.3).
const LP_CHECK_MAX_DISKS: usize = 5_000;

/// Solves the frictional model with `solver` ([`SolverKind::Admm`] or [`SolverKind::Qp`]).
///
/// # Errors
/// A solver that does not fit the model, or a bed that fails validation.
/// Non-convergence and infeasibility are a [`Status`], not an error.
pub fn solve(bed: &Bed, settings: &EquilibriumSettings, solver: SolverKind) -> Result<Equilibrium> {
    check(bed, solver)?;
    // The support-tree route first; the re-linearisation with near pairs
    // where it does not apply or does not converge.
    let mut tree = Solve::new(bed, settings, solver, NEAR_GAP);
    let eq = match tree.run_tree() {
        Ok(eq) => return Ok(eq),
        Err(why) => {
            // Its first round solved the same program as the first step
            // below, the near pairs aside: that iterate starts the
            // interior point there (measured on the default 1e5-disk bed:
            // two cold solves of ~40 iterations, ~1 s each, one after the
            // other).
            let warm = tree.tree_warm.take().map(|w| (tree.links.clone(), w));
            drop(tree);
            let mut eq = relinearise(bed, settings, solver, NEAR_GAP, None, warm);
            if let Some(obj) = eq.diagnostics.as_object_mut() {
                obj.insert("support_tree_declined".into(), json!(why));
            }
            eq
        }
    };
    Ok(retry_wide_if_infeasible(eq, bed, settings, solver, None))
}

/// A solver that fits the model, and a valid bed.
fn check(bed: &Bed, solver: SolverKind) -> Result<()> {
    if !matches!(solver, SolverKind::Admm | SolverKind::Qp) {
        return Err(Error::setting(
            "--solver",
            format!(
                "{} does not fit model frictional (use admm or qp)",
                solver.name()
            ),
        ));
    }
    bed.validate()
}

/// The re-linearisation started from the displacement `start` (m, per
/// disk) instead of the stage-1 positions, its friction springs unstretched
/// there: another loading path of the same packing and contact network.
/// (The support-tree route has no start and is not tried.) Each step's
/// convex program has unique forces, but the equilibrium the steps settle
/// in, where no contact slips any further, depends on the path: the
/// tangential springs carry its history (`multistart` measures how much).
///
/// # Errors
/// As [`solve`], and a start without one finite displacement per disk.
pub fn solve_from(
    bed: &Bed,
    settings: &EquilibriumSettings,
    solver: SolverKind,
    start: &[[f64; 2]],
) -> Result<Equilibrium> {
    check(bed, solver)?;
    if start.len() != bed.disks.len() {
        return Err(Error::setting(
            "start",
            format!(
                "needs one displacement per disk ({} disks, {} given)",
                bed.disks.len(),
                start.len()
            ),
        ));
    }
    if let Some(k) = start
        .iter()
        .position(|u| !u[0].is_finite() || !u[1].is_finite())
    {
        return Err(Error::setting(
            "start",
            format!("disk {k}'s displacement is not finite"),
        ));
    }
    let eq = relinearise(bed, settings, solver, NEAR_GAP, Some(start), None);
    Ok(retry_wide_if_infeasible(
        eq,
        bed,
        settings,
        solver,
        Some(start),
    ))
}

/// The re-linearisation with near pairs up to `gap`, from the stage-1
/// positions or from the displacement `start`; `warm`, an interior-point
/// iterate of the first step's program on the stage-1 supports alone (the
/// links it was solved on), starts that step.
fn relinearise(
    bed: &Bed,
    settings: &EquilibriumSettings,
    solver: SolverKind,
    gap: f64,
    start: Option<&[[f64; 2]]>,
    warm: Option<(Vec<Link>, ipm::IpmWarm)>,
) -> Equilibrium {
    let mut solve = Solve::new(bed, settings, solver, gap);
    if let Some(u) = start {
        solve.u = u.to_vec();
    }
    if let Some(w) = warm {
        solve.ipm_warm = solve.extend_warm(w);
    }
    solve.run()
}

/// Where the program with [`NEAR_GAP`] is certified infeasible, the same
/// solve with near pairs up to [`WIDE_NEAR_GAP`] (from the same start); the
/// first certificate is kept if that does not converge.
fn retry_wide_if_infeasible(
    eq: Equilibrium,
    bed: &Bed,
    settings: &EquilibriumSettings,
    solver: SolverKind,
    start: Option<&[[f64; 2]]>,
) -> Equilibrium {
    if eq.status != Status::Infeasible {
        return eq;
    }
    let wide = relinearise(bed, settings, solver, WIDE_NEAR_GAP, start, None);
    let (mut kept, note) = if wide.status == Status::Converged {
        let note = json!({ "near_gap": WIDE_NEAR_GAP, "certificate_at_near_gap": eq.diagnostics });
        (wide, note)
    } else {
        (
            eq,
            json!({ "near_gap": WIDE_NEAR_GAP, "status": wide.status.name() }),
        )
    };
    if let Some(obj) = kept.diagnostics.as_object_mut() {
        obj.insert("wider_near_pairs".into(), note);
    }
    kept
}

/// State of one solve.
struct Solve<'a> {
    bed: &'a Bed,
    solver: SolverKind,
    tol: f64,
    inner_cap: usize,
    links: Vec<Link>,
    /// Displacement from the stage-1 positions (m).
    u: Vec<[f64; 2]>,
    /// Rotation (rad).
    theta: Vec<f64>,
    /// Physical forces `(f_n, f_t)` per link (N).
    force: Vec<[f64; 2]>,
    /// Classes of the last polish (warm start of the next).
    classes: Option<Vec<Class>>,
    admm: Option<AdmmState>,
    stiff: Option<Stiffness>,
    /// The last converged interior-point iterate (warm start of the next step).
    ipm_warm: Option<ipm::IpmWarm>,
    /// A converged interior point's iterate whose classes did not polish
    /// (its `residual` the merit): the step if Clarabel's do not polish either.
    inexact_fallback: Option<Polished>,
    /// Steps taken so far by that iterate.
    fallbacks: usize,
    /// The support-tree route's first converged interior-point iterate (at
    /// the stage-1 geometry), kept for the re-linearisation if the route
    /// declines.
    tree_warm: Option<ipm::IpmWarm>,
    /// Residual after the last step.
    last_residual: f64,
    /// Residual at or below which the next step tries the non-associated
    /// solve: [`NONASSOCIATED_BELOW`], lowered after a failed try.
    nonassociated_below: f64,
    /// Whether the last warm polish failed to settle.
    warm_failed: bool,
    /// Whether the non-associated solve takes the geometric term (a Newton
    /// step on the nonlinear balance); off for the rest of the solve once
    /// such a step raised the residual.
    geometric: bool,
    /// Mean weight `W` (N) and length scale `L = W / k_n` (m).
    weight: f64,
    length: f64,
    iterations: usize,
    log: Vec<serde_json::Value>,
    /// The support-tree route: the program without gap or history terms
    /// (forces only), positions from the overlaps.
    pure_forces: bool,
}

/// One linearised step's outcome.
enum Step {
    Solved(Polished),
    Infeasible(serde_json::Value),
    Failed(Status, String),
}

impl<'a> Solve<'a> {
    fn new(
        bed: &'a Bed,
        settings: &EquilibriumSettings,
        solver: SolverKind,
        near_gap: f64,
    ) -> Self {
        let n = bed.disks.len();
        let g = effective_g(bed);
        let weight = if n == 0 {
            1.0
        } else {
            bed.disks.iter().map(|d| d.m * g).sum::<f64>() / n as f64
        };
        let links = network::links(bed, near_gap);
        let nl = links.len();
        Solve {
            bed,
            solver,
            tol: settings.tol,
            inner_cap: settings.max_iter.unwrap_or(DEFAULT_INNER),
            links,
            u: vec![[0.0; 2]; n],
            theta: vec![0.0; n],
            force: vec![[0.0; 2]; nl],
            classes: None,
            admm: None,
            stiff: None,
            ipm_warm: None,
            inexact_fallback: None,
            fallbacks: 0,
            tree_warm: None,
            last_residual: f64::INFINITY,
            nonassociated_below: NONASSOCIATED_BELOW,
            warm_failed: false,
            geometric: true,
            weight,
            length: weight / bed.material.k_n,
            iterations: 0,
            log: Vec::new(),
            pure_forces: false,
        }
    }

    /// An interior-point iterate on a prefix of this solve's links (the
    /// stage-1 supports, which come first in both lists) extended to all
    /// of them, the near pairs unloaded; `None` if the links differ.
    fn extend_warm(&self, (links, mut w): (Vec<Link>, ipm::IpmWarm)) -> Option<ipm::IpmWarm> {
        if !self.links.starts_with(&links) {
            return None;
        }
        w.f.resize(2 * self.links.len(), 0.0);
        w.z.resize(2 * self.links.len(), 0.0);
        Some(w)
    }

    /// The scaled problem linearised at the current displacement.
    fn linearise(&self) -> Problem {
        let bed = self.bed;
        let mat = &bed.material;
        let geom = network::geometry(bed, &self.links, &self.u);
        let op = network::Operator::new(bed.disks.len(), &self.links, &geom);
        // The geometric term about the last step's forces, where the
        // non-associated solve is due.
        let geometric = if !(self.geometric && self.nonassociated_due()) {
            Vec::new()
        } else {
            let distance: Vec<f64> = network::centre_distances(bed, &self.links, &geom)
                .into_iter()
                .map(|d| d / self.length)
                .collect();
            let f: Vec<f64> = self
                .force
                .iter()
                .flatten()
                .map(|v| v / self.weight)
                .collect();
            problem::geometric_term(&op, &distance, &f)
        };
        let mut a = Vec::with_capacity(2 * self.links.len());
        for (c, ov) in geom.overlap.iter().enumerate() {
            if self.pure_forces {
                a.extend([0.0, 0.0]);
            } else {
                a.push(-ov / self.length);
                a.push(-(self.force[c][1] / mat.k_t) / self.length);
            }
        }
        let g = effective_g(bed);
        let mut b = Vec::with_capacity(3 * bed.disks.len());
        let mut scale = Vec::with_capacity(bed.disks.len());
        for d in &bed.disks {
            b.extend([0.0, d.m * mat.g / self.weight, 0.0]);
            scale.push(d.m * g / self.weight);
        }
        Problem {
            op,
            a,
            b,
            scale,
            mu: mat.mu,
            kappa: mat.k_t / mat.k_n,
            geometric,
        }
    }

    fn run(mut self) -> Equilibrium {
        let start = Instant::now();
        let n = self.bed.disks.len();
        let mut status = Status::MaxIterations;
        let mut residual = f64::INFINITY;
        let mut history = Vec::new();
        let mut mismatch_history = Vec::new();
        let mut extra = json!({});
        let mut outer = 0;
        let mut anderson = Anderson::new(ANDERSON_DEPTH);
        let mut anderson_resets = 0;
        let mut cooldown = 0;
        let mut anderson_off_at: Option<usize> = None;
        while outer < MAX_OUTER && n > 0 {
            outer += 1;
            let x_k = self.state_vector();
            let p = self.linearise();
            let step = match self.solver {
                SolverKind::Qp => self.step_qp(&p),
                _ => self.step_scalable(&p),
            };
            let pol = match step {
                Step::Solved(pol) => pol,
                Step::Infeasible(cert) if outer == 1 => {
                    status = Status::Infeasible;
                    extra = cert;
                    break;
                }
                Step::Infeasible(cert) => {
                    // Certified about the moved bed, not the packing: the
                    // stage-1 geometry had admissible forces (step 1), and
                    // a large first step (measured on bimodal beds: 1e-2 r,
                    // residual 2.5 m g) can move it where none exist. That
                    // is a failure to find the equilibrium, not a proof
                    // that the packing cannot stand.
                    status = Status::NumericalFailure;
                    extra = json!({
                        "failure": format!(
                            "the linearisation at step {outer} (about the bed as moved by the \
                             steps before) has no admissible forces; the stage-1 geometry had"
                        ),
                        "late_certificate": cert,
                    });
                    break;
                }
                Step::Failed(s, why) => {
                    status = s;
                    extra = json!({ "failure": why });
                    break;
                }
            };
            // The step's forces, but not its increment: the convex
            // program's multipliers dilate every sliding contact by mu times
            // its slip (measured on the default 3e4-disk bed: a contact
            // carrying 160 times its disk's weight opened by 340 times the
            // overlap its force asks for in the first step, and two disks
            // on it then rolled off by 2 r). The increment taken is the one
            // compatible with the forces without dilatancy.
            let mut pol = pol;
            let newton = pol.compatible && self.geometric;
            // A Newton step can run along a near-mechanism that only the
            // geometric term holds (measured on a uniform 1000-disk bed: from
            // residual 3.8e-5 to 8.2e-3, then 48), so it is undone if it
            // does not cut the residual.
            let before = newton.then(|| {
                (
                    self.u.clone(),
                    self.theta.clone(),
                    self.force.clone(),
                    self.classes.clone(),
                )
            });
            match self.stiffness(&p).and_then(|stiff| {
                // A non-associated polish at its round cap can leave an
                // open contact closed (measured: 2e-14 m on an exponential
                // Table-2 bed, which `verify` then failed); the compatible
                // increment holds it at touching.
                if pol.compatible && !problem::closes_an_open_contact(&p, &pol.classes, &pol.delta)
                {
                    return Ok(std::mem::take(&mut pol.delta));
                }
                problem::compatible_increment(&p, stiff, &pol.classes, &pol.f)
            }) {
                Ok(delta) => pol.delta = delta,
                Err(e) => {
                    status = Status::NumericalFailure;
                    extra = json!({ "failure": e });
                    break;
                }
            }
            for (c, fc) in self.force.iter_mut().enumerate() {
                *fc = [pol.f[2 * c] * self.weight, pol.f[2 * c + 1] * self.weight];
            }
            // The forces stand where they were solved if the overlaps there
            // already fit them (the same acceptance as after the move):
            // there they balance the written normals to the solve's
            // accuracy, after the move only to the normals' turn by the
            // increment. The search for closed pairs (a grid) goes last:
            // far from the end the mismatch alone fails.
            let eq = self.assemble(Status::MaxIterations, 0.0, json!({}));
            let here = crate::balance::residuals(&eq.applied_to(self.bed, Model::Frictional)).max();
            let mismatch = force_overlap_mismatch(self.bed, &eq);
            if let Some(entry) = self.log.last_mut() {
                entry["unmoved_residual"] = json!(here);
                entry["unmoved_mismatch"] = json!(mismatch);
            }
            if here <= self.tol && mismatch <= MISMATCH_TOL && self.closed_pairs().is_empty() {
                if let Some(entry) = self.log.last_mut() {
                    entry["unmoved"] = json!(true);
                }
                self.classes = Some(pol.classes);
                history.push(here);
                residual = here;
                status = Status::Converged;
                break;
            }
            // Apply the increment.
            for (k, d) in self.bed.disks.iter().enumerate() {
                self.u[k][0] += pol.delta[3 * k] * self.length;
                self.u[k][1] += pol.delta[3 * k + 1] * self.length;
                self.theta[k] += pol.delta[3 * k + 2] * self.length / d.r;
            }
            if let Some(entry) = self.log.last_mut() {
                let dmax = pol.delta.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                entry["max_increment_over_l"] = json!(dmax);
                let count =
                    |f: &dyn Fn(&Class) -> bool| pol.classes.iter().filter(|c| f(c)).count();
                entry["stick"] = json!(count(&|c| *c == Class::Stick));
                entry["slide"] = json!(count(&|c| matches!(c, Class::Slide(_))));
                entry["open"] = json!(count(&|c| *c == Class::Open));
                entry["guard"] = json!(count(&|c| *c == Class::Guard));
            }
            self.classes = Some(pol.classes);
            let eq = self.assemble(Status::MaxIterations, 0.0, json!({}));
            residual = crate::balance::residuals(&eq.applied_to(self.bed, Model::Frictional)).max();
            if let Some((u, theta, force, classes)) = before
                && residual > self.last_residual
            {
                (self.u, self.theta, self.force, self.classes) = (u, theta, force, classes);
                self.geometric = false;
                if let Some(entry) = self.log.last_mut() {
                    entry["undone"] = json!(residual);
                }
                continue;
            }
            history.push(residual);
            self.last_residual = residual;
            let added = self.add_closed_pairs();
            if added > 0 {
                continue;
            }
            let mismatch = force_overlap_mismatch(self.bed, &eq);
            mismatch_history.push(mismatch);
            if residual <= self.tol && mismatch <= MISMATCH_TOL {
                status = Status::Converged;
                break;
            }
            if self.iterations >= self.inner_cap {
                break;
            }
            // A Newton step (the non-associated solve with the geometric
            // term) is no step of the fixed-point map the mixing extrapolates.
            if newton {
                anderson.reset();
                continue;
            }
            // Not after the last step: the bed reported is a solved one.
            if residual <= ANDERSON_BELOW && outer < MAX_OUTER && anderson_off_at.is_none() {
                // A step that did not cut the residual: the classes moved
                // under the history (or the non-associated solve jumped), so
                // it no longer describes the map; plain steps rebuild it.
                if history.len() >= 2 && residual > ANDERSON_GUARD * history[history.len() - 2] {
                    anderson.reset();
                    anderson_resets += 1;
                    cooldown = ANDERSON_COOLDOWN;
                }
                if since_best(&history) >= ANDERSON_STALL {
                    anderson.reset();
                    anderson_off_at = Some(outer);
                } else if cooldown > 0 {
                    cooldown -= 1;
                } else {
                    let solved = self.state_vector();
                    let next = anderson.next(&x_k, &solved);
                    self.set_state_vector(&next);
                }
            }
        }
        if n == 0 {
            status = Status::Converged;
            residual = 0.0;
        }
        let mut diag = json!({
            "outer_iterations": outer,
            "inner_iterations": self.iterations,
            "anderson_resets": anderson_resets,
            "anderson_off_at": anderson_off_at,
            "residual_history": history,
            "force_overlap_mismatch_history": mismatch_history,
            "residual": if residual.is_finite() { json!(residual) } else { json!(null) },
            "steps": self.log,
            "n_links": self.links.len(),
            "n_potential": self.links.iter().filter(|l| l.potential).count(),
            "factor_nnz": self.stiff.as_ref().map(|s| s.factor_nnz()),
            "displacements": "per re-linearisation, the increment compatible with its forces (least squares, no dilatancy)",
            "time_s": start.elapsed().as_secs_f64(),
        });
        if let (Some(obj), Some(more)) = (diag.as_object_mut(), extra.as_object()) {
            for (k, v) in more {
                obj.insert(k.clone(), v.clone());
            }
        }
        if !matches!(status, Status::Converged | Status::Infeasible) && n > 0 {
            // Where a failed solve left the bed out of balance, for the user
            // to look at (a chain of light disks that ran away, a wedge).
            let eq = self.assemble(status, 0.0, json!({}));
            let res = crate::balance::residuals(&eq.applied_to(self.bed, Model::Frictional));
            let moved = |k: usize| self.u[k][0].hypot(self.u[k][1]) / self.bed.disks[k].r;
            let top = |key: &dyn Fn(usize) -> f64| {
                let mut order: Vec<usize> = (0..n).collect();
                order.sort_by(|&a, &b| key(b).total_cmp(&key(a)));
                order
                    .iter()
                    .take(WORST_LISTED)
                    .map(|&k| json!({ "disk": k, "residual": res.of(k), "move_over_r": moved(k) }))
                    .collect::<Vec<_>>()
            };
            diag["worst_balanced"] = json!(top(&|k| res.of(k)));
            diag["largest_moves"] = json!(top(&moved));
        }
        if status == Status::Infeasible {
            // No forces stand: report the stage-1 configuration, unloaded.
            self.u.iter_mut().for_each(|v| *v = [0.0; 2]);
            self.theta.iter_mut().for_each(|v| *v = 0.0);
            self.force.iter_mut().for_each(|v| *v = [0.0; 2]);
        }
        let energy = self.energy();
        self.assemble(status, energy, diag)
    }

    /// The support-tree route. Stage 1 made every contact the support of
    /// one disk, so forces fix positions: the forces are the convex
    /// program's (least complementary energy within the cones, balanced in
    /// the current geometry, no gap or history terms), the positions those
    /// at which every contact overlaps by `f_n / k_n` ([`tree`]). Re-solving
    /// in the new geometry changes the forces by about (displacement / r)
    /// times themselves, so the alternation converges in a few rounds, each
    /// a warm-started polish. `Err` (with the reason) when the route does
    /// not apply or does not converge: the caller then runs the
    /// re-linearisation with near pairs.
    fn run_tree(&mut self) -> std::result::Result<Equilibrium, String> {
        let start = Instant::now();
        let n = self.bed.disks.len();
        if n == 0 {
            return Err("empty bed".into());
        }
        self.links.retain(|l| !l.potential);
        self.force = vec![[0.0; 2]; self.links.len()];
        self.pure_forces = true;
        let tree = tree::SupportTree::new(self.bed, &self.links)
            .ok_or("some disk's supports do not fix its position")?;
        let mut history = Vec::new();
        let mut overlap = vec![0.0; self.links.len()];
        let mut status = Status::MaxIterations;
        let mut residual = f64::INFINITY;
        let mut rounds = 0;
        while rounds < MAX_TREE_ROUNDS {
            rounds += 1;
            let t0 = Instant::now();
            let p = self.linearise();
            let step = if self.solver == SolverKind::Qp {
                self.step_qp(&p)
            } else {
                self.step_scalable(&p)
            };
            if rounds == 1 {
                self.tree_warm = self.ipm_warm.clone();
            }
            let pol = match step {
                Step::Solved(pol) => pol,
                Step::Infeasible(_) => {
                    // On its supports alone; near pairs (in the full route)
                    // may still hold it, and that route certifies.
                    return Err("cannot stand on the stage-1 supports alone".into());
                }
                Step::Failed(_, why) => return Err(why),
            };
            let mu = self.bed.material.mu;
            for (c, fc) in self.force.iter_mut().enumerate() {
                // The polish keeps a class whose trial force is off its
                // cone by round-off only (degenerate contacts would flip
                // otherwise), so its force may exceed the cone by as much
                // (measured: 2e-21 N of friction on an idle wall contact
                // when the refinement ran on the previous round's factor).
                let f_n = (pol.f[2 * c] * self.weight).max(0.0);
                let f_t = (pol.f[2 * c + 1] * self.weight).clamp(-mu * f_n, mu * f_n);
                *fc = [f_n, f_t];
                overlap[c] = f_n / self.bed.material.k_n;
            }
            self.classes = Some(pol.classes);
            if let Err(k) = tree.place(self.bed, &overlap, &mut self.u) {
                return Err(format!("disk {k} cannot be placed on its supports"));
            }
            let eq = self.assemble(Status::MaxIterations, 0.0, json!({}));
            residual = crate::balance::residuals(&eq.applied_to(self.bed, Model::Frictional)).max();
            history.push(residual);
            if let Some(e) = self.log.last_mut() {
                e["round_s"] = json!(t0.elapsed().as_secs_f64());
            }
            if residual <= self.tol {
                status = Status::Converged;
                break;
            }
        }
        // Pairs that are not supports must not overlap.
        let closed = self.closed_pairs();
        if !closed.is_empty() {
            return Err(format!(
                "{} pairs that are not supports overlap",
                closed.len()
            ));
        }
        if status != Status::Converged {
            return Err(format!("residual {residual:.2e} after {rounds} rounds"));
        }
        // Rotations are not part of this route: the forces are statically
        // admissible, the tangential springs' history is not modelled.
        self.theta.iter_mut().for_each(|t| *t = 0.0);
        let diag = json!({
            "route": "support-tree",
            "rounds": rounds,
            "residual_history": history,
            "steps": self.log,
            "n_links": self.links.len(),
            "factor_nnz": self.stiff.as_ref().map(|s| s.factor_nnz()),
            "factorisations": self.stiff.as_ref().map(|s| s.factorisations),
            "time_s": start.elapsed().as_secs_f64(),
        });
        let energy = self.energy();
        Ok(self.assemble(status, energy, diag))
    }

    /// The linearisation point in units of `L`: displacements, `R theta`,
    /// tangential stretches `f_t / k_t`.
    fn state_vector(&self) -> Vec<f64> {
        let l = self.length;
        let kt = self.bed.material.k_t;
        let mut x = Vec::with_capacity(3 * self.u.len() + self.force.len());
        for ((u, t), d) in self.u.iter().zip(&self.theta).zip(&self.bed.disks) {
            x.extend([u[0] / l, u[1] / l, t * d.r / l]);
        }
        x.extend(self.force.iter().map(|f| f[1] / kt / l));
        x
    }

    fn set_state_vector(&mut self, x: &[f64]) {
        let l = self.length;
        let kt = self.bed.material.k_t;
        let n = self.u.len();
        for (k, d) in self.bed.disks.iter().enumerate() {
            self.u[k] = [x[3 * k] * l, x[3 * k + 1] * l];
            self.theta[k] = x[3 * k + 2] * l / d.r;
        }
        for (c, f) in self.force.iter_mut().enumerate() {
            f[1] = x[3 * n + c] * kt * l;
        }
    }

    /// Elastic energy stored in the contacts (J).
    fn energy(&self) -> f64 {
        let m = &self.bed.material;
        self.force
            .iter()
            .map(|f| f[0] * f[0] / (2.0 * m.k_n) + f[1] * f[1] / (2.0 * m.k_t))
            .sum()
    }

    /// Pairs and walls outside the network that overlap at the current positions.
    fn closed_pairs(&self) -> Vec<Link> {
        let pair_set: HashSet<(usize, usize)> = self
            .links
            .iter()
            .filter_map(|l| match l.other {
                Other::Disk(j) => Some((l.i, j)),
                Other::Wall(_) => None,
            })
            .collect();
        let wall_set: HashSet<(usize, Wall)> = self
            .links
            .iter()
            .filter_map(|l| match l.other {
                Other::Wall(w) => Some((l.i, w)),
                Other::Disk(_) => None,
            })
            .collect();
        network::near_links(self.bed, &self.u, 0.0, &pair_set, &wall_set)
    }

    /// Pairs and walls outside the network that overlap at the current
    /// positions become potential contacts; returns how many.
    fn add_closed_pairs(&mut self) -> usize {
        let new = self.closed_pairs();
        let added = new.len();
        if added > 0 {
            self.links.extend(new);
            self.force.resize(self.links.len(), [0.0; 2]);
            if let Some(cl) = self.classes.as_mut() {
                cl.resize(self.links.len(), Class::Stick);
            }
            self.admm = None;
            self.stiff = None;
        }
        added
    }

    /// Whether the next step tries the non-associated solve first: near
    /// convergence, in the re-linearisation (the support-tree route keeps
    /// no forces between its rounds).
    fn nonassociated_due(&self) -> bool {
        !self.pure_forces && self.last_residual <= self.nonassociated_below
    }

    fn stiffness(&mut self, p: &Problem) -> std::result::Result<&mut Stiffness, String> {
        if self.stiff.is_none() {
            self.stiff = Some(Stiffness::new(&p.op)?);
        }
        Ok(self.stiff.as_mut().expect("just built"))
    }

    /// A re-linearisation step from the previous classes, in both routes
    /// (so both follow the same path): near convergence first the
    /// non-associated solve (sliding contacts without dilatancy: the fixed
    /// point the bed file is checked against, reached in one step when the
    /// classes still hold), else the exact convex program by the active-set
    /// polish warm-started from the previous classes. `None` when there are
    /// no classes yet or neither settles (the caller then runs Clarabel or ADMM).
    fn step_warm(&mut self, p: &Problem) -> Option<std::result::Result<Polished, String>> {
        let classes = self.classes.clone()?;
        let tol = self.tol;
        if self.nonassociated_due() {
            let t0 = Instant::now();
            let newton = self.geometric;
            let stiff = match self.stiffness(p) {
                Ok(s) => s,
                Err(e) => return Some(Err(e)),
            };
            // `p.geometric` is built only where `self.geometric` holds.
            let mut na = NonAssociated::new(stiff, &p.op, &p.geometric);
            let na_opts = PolishOptions {
                geometric: newton,
                ..opts(3, 1e-3 * tol, false)
            };
            let polished = problem::polish(p, &mut na, classes.clone(), na_opts);
            let mut entry = json!({
                "gmres_iterations": na.iterations,
                "geometric": newton,
                "s": t0.elapsed().as_secs_f64(),
            });
            match polished {
                Ok(pol) => {
                    self.iterations += pol.rounds;
                    entry["nonassociated_rounds"] = json!(pol.rounds);
                    entry["converged"] = json!(pol.converged);
                    entry["linear_residual"] = json!(pol.residual);
                    self.log.push(entry);
                    if pol.converged {
                        return Some(Ok(pol));
                    }
                }
                // GMRES gave up: the try failed, the step goes on. (Trying
                // the system again without the geometric term, as session
                // 20 did, gave the same steps on 43 of the 44 survey beds
                // where it ran, one fewer on the other, and 37 % more GMRES
                // iterations, once the back-off below was 0.1.)
                Err(e) if na.capped > 0 => {
                    entry["converged"] = json!(false);
                    entry["nonassociated_failure"] = json!(e);
                    self.log.push(entry);
                }
                Err(e) => return Some(Err(e)),
            }
            // Not again until the residual has fallen tenfold.
            self.nonassociated_below = NONASSOCIATED_RETRY * self.last_residual;
        }
        // After a failure, far from convergence the next polish does not
        // settle either: the interior point finds the classes.
        if self.warm_failed && self.last_residual > WARM_RETRY_BELOW {
            return None;
        }
        let t1 = Instant::now();
        // After a failure, only the quick settles are worth waiting for
        // (measured at 1e4 disks: 2-3 rounds for 83 of the 95 that settled).
        let rounds = if self.warm_failed { 3 } else { WARM_ROUNDS };
        // In the support-tree route consecutive rounds differ by the
        // geometry alone (from the third round on by ~1e-7 r at 1e3 disks)
        // and only the forces are kept, so the last factorisation may serve.
        let reuse = self.pure_forces;
        let pol = match self.stiffness(p).and_then(|s| {
            problem::polish(
                p,
                s,
                classes,
                PolishOptions {
                    reuse,
                    ..opts(rounds, 1e-3 * tol, true)
                },
            )
        }) {
            Ok(pol) => pol,
            Err(e) => return Some(Err(e)),
        };
        self.iterations += pol.rounds;
        self.log.push(json!({
            "warm_polish_rounds": pol.rounds,
            "converged": pol.converged,
            "s": t1.elapsed().as_secs_f64(),
            "linear_residual": pol.residual,
        }));
        self.warm_failed = !pol.converged;
        pol.converged.then_some(Ok(pol))
    }

    /// Clarabel, then the polish from its classes.
    fn step_qp(&mut self, p: &Problem) -> Step {
        match self.step_warm(p) {
            Some(Ok(pol)) => return Step::Solved(pol),
            Some(Err(e)) => return Step::Failed(Status::NumericalFailure, e),
            None => {}
        }
        let t0 = Instant::now();
        let out = match qp::solve(p) {
            Ok(o) => o,
            Err(e) => return Step::Failed(Status::NumericalFailure, e),
        };
        let t_qp = t0.elapsed().as_secs_f64();
        match out {
            qp::QpOutcome::Solved {
                f,
                delta,
                iterations,
                status,
            } => {
                self.iterations += iterations as usize;
                let mut g = vec![0.0; 2 * p.n_contacts()];
                p.op.apply_t(&delta, &mut g);
                let mut classes = vec![Class::Stick; p.n_contacts()];
                p.classify(&g, &mut classes);
                let t1 = Instant::now();
                let tol = self.tol;
                let pol = match self.stiffness(p).and_then(|s| {
                    problem::polish(p, s, classes.clone(), opts(30, 1e-3 * tol, true))
                }) {
                    Ok(pol) => pol,
                    Err(e) => return Step::Failed(Status::NumericalFailure, e),
                };
                self.iterations += pol.rounds;
                self.log.push(json!({
                    "clarabel_iterations": iterations,
                    "clarabel_status": format!("{status:?}"),
                    "clarabel_s": t_qp,
                    "polish_rounds": pol.rounds,
                    "polish_s": t1.elapsed().as_secs_f64(),
                    "linear_residual": pol.residual,
                }));
                if !pol.converged && !self.at_round_off_floor(&pol) {
                    // Far from the final geometry Clarabel's forces make
                    // an inexact step, as the interior point's do: with
                    // `qp` on the default 1e4-disk bed the polish from
                    // Clarabel's classes of the first step did not settle
                    // in 30 rounds, and the solve ended there; with `admm`
                    // on two bernoulli Table-2 beds, where the interior
                    // point's iterate was too coarse for an inexact step
                    // (merit 1.3e-6 against 1e-7), the step went to ADMM's
                    // cap. (The support tree declines instead.) Nearer the
                    // end, with `qp`, where nothing else is left, up to
                    // [`MAX_INEXACT_FALLBACKS`] such steps a solve, as the
                    // interior point's stand in for ADMM: on two bernoulli
                    // Table-2 beds a polish did not settle nearer the end
                    // (at residual 2.1e-5 on seed 8196980753821780235),
                    // and the solve ended there.
                    let far = self.last_residual > INEXACT_ABOVE;
                    let fallback =
                        self.solver == SolverKind::Qp && self.fallbacks < MAX_INEXACT_FALLBACKS;
                    if !self.pure_forces && (far || fallback) {
                        if !far {
                            self.fallbacks += 1;
                        }
                        let mut inexact = Polished::unpolished(f, classes, p.mu, 0.0);
                        let mut r = vec![0.0; 3 * p.op.n_disks];
                        inexact.residual = p.balance_residual(&inexact.f, &mut r);
                        self.log.push(json!({
                            "inexact_step": true,
                            "clarabel_linear_residual": inexact.residual,
                        }));
                        return Step::Solved(inexact);
                    }
                    return Step::Failed(
                        Status::NumericalFailure,
                        "the polish found no consistent active set from Clarabel's".into(),
                    );
                }
                Step::Solved(pol)
            }
            qp::QpOutcome::Infeasible { w, iterations } => {
                self.iterations += iterations as usize;
                let cert = self.certificate(p, &w, "clarabel", true);
                if cert["certificate_valid"] == json!(true) {
                    Step::Infeasible(cert)
                } else {
                    // Neither Clarabel's direction nor the Farkas LP's checks
                    // out: no proof that the packing cannot stand, only that
                    // the interior point and Clarabel both failed here.
                    self.log.push(json!({ "unverified_certificate": cert }));
                    Step::Failed(
                        Status::NumericalFailure,
                        "Clarabel reported the program infeasible, but neither its certificate \
                         nor the Farkas LP checks out"
                            .into(),
                    )
                }
            }
            qp::QpOutcome::Failed { status, iterations } => {
                self.iterations += iterations as usize;
                Step::Failed(
                    Status::NumericalFailure,
                    format!("Clarabel ended with {status:?}"),
                )
            }
        }
    }

    /// The interior-point solve ([`ipm`]) and the exact polish from its
    /// classes. `None` when it does not converge (then ADMM, with its
    /// infeasibility certificate, takes over) or `mu = 0` (no interior).
    fn step_ipm(&mut self, p: &Problem) -> Option<Step> {
        if p.mu <= 0.0 {
            return None;
        }
        let t0 = Instant::now();
        let tol = self.tol;
        let rounds = if self.last_residual > INEXACT_ABOVE {
            5
        } else {
            10
        };
        // Warm start from the previous step's iterate: consecutive steps
        // differ by the creep, and it saves ~35 % of the iterations
        // (measured at 3000 disks: 11-14 instead of ~20 once the first
        // few steps are past).
        let warm = self.ipm_warm.take();
        let stiff = match self.stiffness(p) {
            Ok(s) => s,
            Err(e) => return Some(Step::Failed(Status::NumericalFailure, e)),
        };
        let mut sol = match ipm::solve(p, stiff, IPM_EPS, IPM_MAX_ITER, warm.as_ref()) {
            Ok(s) => s,
            Err(e) => {
                // Near the solution the reduced matrix can lose definiteness
                // along a mechanism; ADMM takes over.
                self.log.push(json!({ "ipm_failed": e }));
                return None;
            }
        };
        let t_ipm = t0.elapsed().as_secs_f64();
        if sol.converged {
            self.ipm_warm = Some(sol.warm.clone());
        }
        let stiff = self.stiff.as_mut().expect("built above");
        if !sol.converged {
            self.iterations += sol.iterations;
            // A stalled primal residual is what infeasibility looks like
            // here (measured at 2e4 disks: merit stuck at 4.6e-3 after 80
            // iterations, all of it at one light disk, where Clarabel
            // certified the bed in 209 s and ADMM ran to its cap): check
            // the multipliers' growth as a certificate before going on.
            let mut cert = self.certificate(p, &sol.ray, "interior point", false);
            if cert["certificate_valid"] != json!(true) {
                // The growth is local (a few disks fall) and the rest is
                // round-off of the bounded part, which can spoil the check
                // (measured: cone violation 2.4e-6 against 1e-6): keep the
                // disks the direction moves.
                let wmax = sol.ray.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let local: Vec<f64> = sol
                    .ray
                    .chunks(3)
                    .flat_map(|d| {
                        let keep = d.iter().any(|v| v.abs() > 1e-3 * wmax);
                        d.iter().map(move |&v| if keep { v } else { 0.0 })
                    })
                    .collect();
                cert = self.certificate(p, &local, "interior point", false);
            }
            let valid = cert["certificate_valid"] == json!(true);
            self.log.push(json!({
                "ipm_iterations": sol.iterations,
                "ipm_converged": false,
                "ipm_merit": sol.merit,
                "ipm_s": t_ipm,
                "ipm_certificate_valid": valid,
            }));
            if valid {
                return Some(Step::Infeasible(cert));
            }
            return None;
        }
        // Where an inexact step will do, a polish that has not settled in a
        // few rounds is not going to (measured at 1e4 disks: 2-4 rounds
        // when it does, the cap of 10 when not, 0.7 s wasted).
        let pol = match problem::polish(
            p,
            stiff,
            sol.classes.clone(),
            opts(rounds, 1e-3 * tol, true),
        ) {
            Ok(pol) => pol,
            Err(e) => return Some(Step::Failed(Status::NumericalFailure, e)),
        };
        self.iterations += sol.iterations + pol.rounds;
        self.log.push(json!({
            "ipm_iterations": sol.iterations,
            "ipm_merit": sol.merit,
            "ipm_s": t_ipm,
            "polish_rounds": pol.rounds,
            "converged": pol.converged,
            "s": t0.elapsed().as_secs_f64(),
            "linear_residual": pol.residual,
        }));
        // Before the inexact step: a polish settled at its round-off floor
        // has exact complementarity and least-norm increments, where the
        // interior point's displacements (its balance multipliers) are
        // arbitrary along rolling modes.
        if !pol.converged && self.at_round_off_floor(&pol) {
            return Some(Step::Solved(pol));
        }
        let inexact_merit = if self.last_residual.is_finite() {
            (INEXACT_SHARE * self.last_residual).clamp(INEXACT_MERIT, ipm::ACCEPT)
        } else {
            INEXACT_MERIT
        };
        // Above LP_CHECK_MAX_DISKS the only step left is ADMM, whose
        // iterations grow with the bed: on the default 1e5-disk bed the
        // polish failed at residual 8.8e-5 (step 29) and the step was in
        // ADMM minutes later. There an inexact step stands at any
        // residual; the solve still ends only where the final geometry
        // balances.
        let far = self.last_residual > INEXACT_ABOVE || self.bed.disks.len() > LP_CHECK_MAX_DISKS;
        if !pol.converged && sol.merit <= inexact_merit {
            // Its forces are inside the cones to the solve's accuracy only;
            // with the compatible increment such a step can end the solve,
            // and the forces listed must be admissible. Only the ADMM start
            // below needs the raw forces kept.
            let f = if far {
                std::mem::take(&mut sol.f)
            } else {
                sol.f.clone()
            };
            let inexact =
                Polished::unpolished(f, std::mem::take(&mut sol.classes), p.mu, sol.merit);
            if far {
                // Far from the final geometry a step need not be exact: the
                // next re-linearisation corrects it, and the last steps are
                // polished. Degenerate contacts that defeat the polish here
                // (measured at 1e4 disks: every step from the third) would
                // otherwise send the step to ADMM, 35-70 s each.
                self.log
                    .push(json!({ "inexact_step": true, "ipm_merit": sol.merit }));
                return Some(Step::Solved(inexact));
            }
            // Nearer the end Clarabel's classes come first, and this iterate
            // stands in for ADMM if they do not polish either. Measured on
            // the default lognormal 3000-disk bed: light disks wedged in wide
            // pockets, both supports at the friction limit, are
            // near-mechanisms that no class set polishes; from step 12 ADMM
            // spent 19 428 iterations there and the bed ended at the
            // iteration cap (residual 3.3e-5). With this iterate it
            // converges in 23 steps. Taking it before Clarabel instead
            // turned two of Table 2's converged beds infeasible.
            self.inexact_fallback = Some(inexact);
        }
        if !pol.converged {
            // Degenerate contacts (on a cone's edge) can defeat the polish
            // from these classes; ADMM started at these forces settles them.
            let mut state = AdmmState::cold(p.n_contacts());
            state.z.copy_from_slice(&sol.f);
            self.admm = Some(state);
            return None;
        }
        Some(Step::Solved(pol))
    }

    /// Whether a polish that settled its classes but did not balance to its
    /// target stopped at the solve's round-off floor, so that its step can
    /// stand (the next linearisation corrects it; the bed is converged only
    /// when the final geometry balances to the tolerance). Measured on a
    /// 2000-disk exponential bed: a light disk on one sticking contact at 97 %
    /// of its cone and one sliding one is nearly a mechanism, its increment
    /// ~1e5 overlap scales, and the forces recovered from it lose digits to
    /// cancellation: 2e-9 of its weight, above the polish's 5e-10, sent the
    /// step to ADMM, which never settled (the bed ended at the iteration cap).
    fn at_round_off_floor(&self, pol: &Polished) -> bool {
        pol.settled && pol.residual <= ROUND_OFF_FLOOR * self.tol
    }

    /// A step of the scalable method: the warm polish from the previous
    /// classes; where there are none or they do not settle (a large change
    /// of geometry flips hundreds of classes and the repair cascades), the
    /// interior-point solve from scratch; where that does not settle (an
    /// infeasible or degenerate program), Clarabel on beds small enough for
    /// it (a certificate in ~0.1 s at 1e3 disks where ADMM needs its
    /// iteration cap), then the interior point's converged iterate (up to
    /// [`MAX_INEXACT_FALLBACKS`] a solve), else ADMM.
    fn step_scalable(&mut self, p: &Problem) -> Step {
        self.inexact_fallback = None;
        match self.step_warm(p) {
            Some(Ok(pol)) => return Step::Solved(pol),
            Some(Err(e)) => return Step::Failed(Status::NumericalFailure, e),
            None => {}
        }
        if let Some(s) = self.step_ipm(p) {
            return s;
        }
        // Neither route below starts from the classes that failed.
        self.classes = None;
        if self.bed.disks.len() <= LP_CHECK_MAX_DISKS {
            match self.step_qp(p) {
                // Clarabel's classes can defeat the polish too (degenerate
                // contacts); ADMM settles those.
                Step::Failed(..) => self.classes = None,
                s => return s,
            }
        }
        if let Some(inexact) = self
            .inexact_fallback
            .take()
            .filter(|_| self.fallbacks < MAX_INEXACT_FALLBACKS)
        {
            self.fallbacks += 1;
            self.log.push(json!({
                "inexact_step": true,
                "ipm_merit": inexact.residual,
                "in_place_of": "admm",
            }));
            return Step::Solved(inexact);
        }
        self.step_admm(p)
    }

    /// Warm-started polish from the previous classes; ADMM (warm-started)
    /// when there are none or they no longer fit.
    fn step_admm(&mut self, p: &Problem) -> Step {
        let t0 = Instant::now();
        let tol = self.tol;
        let nc = p.n_contacts();
        let mut admm_iters = 0usize;
        let mut rounds = 0usize;
        match self.step_warm(p) {
            Some(Ok(pol)) => return Step::Solved(pol),
            Some(Err(e)) => return Step::Failed(Status::NumericalFailure, e),
            None => {}
        }
        let mut state = self.admm.take().unwrap_or_else(|| AdmmState::cold(nc));
        if state.z.len() != 2 * nc {
            state = AdmmState::cold(nc);
        }
        let (mut stable_for, mut eps) = (10usize, 1e-4);
        // Whether the factor holds K0 (the polish refactors it for its classes).
        let mut k0_ready = false;
        let mut diverging = 0usize;
        loop {
            let budget = self.inner_cap.saturating_sub(self.iterations);
            if budget == 0 {
                self.admm = Some(state);
                return Step::Failed(Status::MaxIterations, "ADMM iteration cap reached".into());
            }
            let stiff = match self.stiffness(p) {
                Ok(s) => s,
                Err(e) => return Step::Failed(Status::NumericalFailure, e),
            };
            // The small shift keeps a bed with a free rolling mode (a lone
            // disk on one contact) factorable; ADMM only needs the active set.
            if !k0_ready {
                if let Err(e) = stiff.factor(&p.op, &vec![Class::Stick; nc], p.mu, p.kappa, 1e-12) {
                    return Step::Failed(Status::NumericalFailure, e);
                }
                k0_ready = true;
            }
            let mut it = 0usize;
            let stop = admm::run(p, stiff, &mut state, budget, stable_for, eps, &mut it);
            admm_iters += it;
            self.iterations += it;
            let classes = match stop {
                AdmmStop::Stable(c) => c,
                AdmmStop::Budget(c) => c,
                AdmmStop::Diverging(w) => {
                    diverging += 1;
                    // The multipliers' direction converges slowly when the
                    // mechanism is local; after a few stalls let the Farkas
                    // LP decide where it is affordable.
                    let lp = diverging == 3 && p.op.n_disks <= LP_CHECK_MAX_DISKS;
                    let cert = self.certificate(p, &w, "admm", lp);
                    if cert["certificate_valid"] == json!(true) {
                        self.admm = Some(state);
                        return Step::Infeasible(cert);
                    }
                    continue;
                }
            };
            let stiff = self.stiff.as_mut().expect("built above");
            k0_ready = false;
            let pol = match problem::polish(p, stiff, classes, opts(30, 1e-3 * tol, true)) {
                Ok(pol) => pol,
                Err(e) => return Step::Failed(Status::NumericalFailure, e),
            };
            rounds += pol.rounds;
            self.iterations += pol.rounds;
            if pol.converged {
                // Warm start of the next ADMM call: the exact forces, the
                // dual kept (it carries the cone multipliers).
                state.z.copy_from_slice(&pol.f);
                self.admm = Some(state);
                self.log.push(json!({
                    "admm_iterations": admm_iters,
                    "polish_rounds": rounds,
                    "s": t0.elapsed().as_secs_f64(),
                    "linear_residual": pol.residual,
                }));
                return Step::Solved(pol);
            }
            stable_for *= 2;
            eps *= 0.1;
        }
    }

    /// Checks a candidate Farkas direction `w` (either sign), names the
    /// disks it moves, and cross-checks with the Farkas LP.
    fn certificate(
        &self,
        p: &Problem,
        w: &[f64],
        source: &str,
        always_lp: bool,
    ) -> serde_json::Value {
        let mut out = json!({ "certificate_source": source });
        let mut mechanism = checked_certificate(p, w);
        let valid = mechanism.is_some();
        out["certificate_valid"] = json!(valid);
        if always_lp || (valid && p.op.n_disks <= LP_CHECK_MAX_DISKS) {
            match qp::farkas_lp(p) {
                Ok((obj, x, st)) => {
                    // The LP's direction is checked directly too: a mechanism
                    // of light disks (bernoulli beds, 1e-3 of the mean weight)
                    // does work of ~1e-4 of the bed's total weight (measured
                    // -9.2e-5, the direction exactly in the dual cones), which
                    // the objective test alone misses.
                    let bnorm: f64 = p.b.iter().map(|b| b.abs()).sum::<f64>().max(1e-300);
                    let checked = checked_certificate(p, &x);
                    let confirmed = checked.is_some() || obj < -1e-7 * bnorm;
                    out["lp_objective"] = json!(obj);
                    out["lp_status"] = json!(format!("{st:?}"));
                    out["lp_confirmed"] = json!(confirmed);
                    if mechanism.is_none() && confirmed {
                        mechanism = Some(checked.unwrap_or(x));
                        out["certificate_valid"] = json!(true);
                    }
                }
                Err(e) => {
                    out["lp_error"] = json!(e);
                }
            }
        }
        if let Some(ws) = mechanism {
            let wmax = ws.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
            let disks: Vec<usize> = (0..p.op.n_disks)
                .filter(|&k| (0..3).any(|q| ws[3 * k + q].abs() > 1e-3 * wmax))
                .collect();
            out["infeasible_disks"] = json!(disks);
            // The disks whose weight does the mechanism's work (the ones that
            // fall); the list above also holds those that only roll or slide
            // along with it at no cost.
            let work: f64 = p.b.iter().zip(&ws).map(|(b, w)| b * w).sum();
            let falling: Vec<usize> = (0..p.op.n_disks)
                .filter(|&k| p.b[3 * k + 1] * ws[3 * k + 1] < 1e-3 * work)
                .collect();
            out["falling_disks"] = json!(falling);
        }
        out
    }

    /// The equilibrium at the current state, contacts measured from the
    /// final (absolute) positions as a reader of the bed file will.
    fn assemble(&self, status: Status, energy: f64, diagnostics: serde_json::Value) -> Equilibrium {
        let bed = self.bed;
        let positions: Vec<[f64; 2]> = bed
            .disks
            .iter()
            .zip(&self.u)
            .map(|(d, u)| [d.x + u[0], d.y + u[1]])
            .collect();
        let width = bed.container.width;
        let mut contacts = Vec::new();
        let mut wall_contacts = Vec::new();
        let (mut loaded, mut at_limit, mut open, mut listed) = (0usize, 0usize, 0usize, 0usize);
        for (l, f) in self.links.iter().zip(&self.force) {
            // A sticking force the polish accepted on its cone's edge within
            // round-off (1e-12 of its force or of its lighter disk's weight)
            // is listed on the edge: the file's forces are admissible.
            let fn_ = f[0].max(0.0);
            let ft = f[1].clamp(-bed.material.mu * fn_, bed.material.mu * fn_);
            if l.potential && fn_ <= 0.0 {
                continue;
            }
            listed += 1;
            if fn_ > 0.0 {
                loaded += 1;
                if ft.abs() >= bed.material.mu * fn_ * (1.0 - 1e-9) {
                    at_limit += 1;
                }
            } else {
                open += 1;
            }
            let a = &bed.disks[l.i];
            let pa = positions[l.i];
            match l.other {
                Other::Disk(j) => {
                    let pb = positions[j];
                    let d = (pb[0] - pa[0]).hypot(pb[1] - pa[1]);
                    contacts.push(Contact {
                        i: l.i,
                        j,
                        overlap: a.r + bed.disks[j].r - d,
                        force: fn_,
                        tangential: ft,
                    });
                }
                Other::Wall(w) => {
                    let overlap = match w {
                        Wall::Left => a.r - pa[0],
                        Wall::Right => a.r - (width - pa[0]),
                        Wall::Bottom => a.r - pa[1],
                    };
                    wall_contacts.push(WallContact {
                        i: l.i,
                        wall: w,
                        overlap,
                        force: fn_,
                        tangential: ft,
                    });
                }
            }
        }
        let mut diagnostics = diagnostics;
        if let Some(obj) = diagnostics.as_object_mut() {
            let share = |k: usize, of: usize| if of > 0 { k as f64 / of as f64 } else { 0.0 };
            obj.insert(
                "friction_limit_share".into(),
                json!(share(at_limit, loaded)),
            );
            obj.insert("open_share".into(), json!(share(open, listed)));
            let rel = bed
                .disks
                .iter()
                .zip(&self.u)
                .map(|(d, u)| u[0].hypot(u[1]) / d.r)
                .fold(0.0, f64::max);
            obj.insert("max_displacement_over_r".into(), json!(rel));
        }
        Equilibrium {
            positions,
            theta: Some(self.theta.clone()),
            contacts,
            wall_contacts,
            status,
            solver: self.solver,
            iterations: self.iterations,
            energy,
            diagnostics,
        }
    }
}

/// A Farkas direction `w` (either sign) that checks out directly: `B^T w`
/// in the dual cones (to 1e-6 of its largest contact motion) and
/// `load . w < 0` (beyond 1e-9 of the total load), scaled to a largest
/// entry of 1; `None` if neither sign does.
fn checked_certificate(p: &Problem, w: &[f64]) -> Option<Vec<f64>> {
    let nc = p.n_contacts();
    let bnorm: f64 = p.b.iter().map(|b| b.abs()).sum::<f64>().max(1e-300);
    let wmax = w.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if wmax == 0.0 || !wmax.is_finite() {
        return None;
    }
    let mut a = vec![0.0; 2 * nc];
    for sign in [1.0, -1.0] {
        let ws: Vec<f64> = w.iter().map(|v| sign * v / wmax).collect();
        p.op.apply_t(&ws, &mut a);
        let amax = a.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
        let viol = (0..nc)
            .map(|c| {
                (p.mu * a[2 * c + 1].abs() - a[2 * c])
                    .max(-a[2 * c])
                    .max(0.0)
            })
            .fold(0.0f64, f64::max)
            / amax;
        let work: f64 = p.b.iter().zip(&ws).map(|(b, w)| b * w).sum();
        if work < -1e-9 * bnorm && viol < 1e-6 {
            return Some(ws);
        }
    }
    None
}

/// Largest `|f_n - k_n overlap|` over loaded contacts as a fraction of what
/// `verify` accepts (`1e-6 f_n` plus the rounding of the overlap, `k_n 1e-12 r`).
/// The convex program's dilatancy at sliding contacts breaks this contract
/// until the re-linearisation has converged.
fn force_overlap_mismatch(bed: &Bed, eq: &Equilibrium) -> f64 {
    use crate::verify::{coordinate_round_off, force_tolerance};
    let k_n = bed.material.k_n;
    let round_off = coordinate_round_off(bed);
    let pairs = eq.contacts.iter().map(|c| {
        let s = bed.disks[c.i].r + bed.disks[c.j].r;
        (c.force, c.overlap, s)
    });
    let walls = eq
        .wall_contacts
        .iter()
        .map(|c| (c.force, c.overlap, bed.disks[c.i].r));
    pairs
        .chain(walls)
        .filter(|(f, _, _)| *f > 0.0)
        .map(|(f, ov, s)| (f - k_n * ov).abs() / force_tolerance(k_n, f, s, round_off))
        .fold(0.0, f64::max)
}

/// Gravity for scaling: `g`, or 1 m/s^2 when there is none (as `balance` does).
fn effective_g(bed: &Bed) -> f64 {
    if bed.material.g > 0.0 {
        bed.material.g
    } else {
        1.0
    }
}

/// Polish options that factorise every round.
fn opts(max_rounds: usize, target: f64, strict: bool) -> PolishOptions {
    PolishOptions {
        max_rounds,
        target,
        strict,
        reuse: false,
        geometric: false,
    }
}

/// Steps since the smallest residual of `history` (0: the last is the smallest).
fn since_best(history: &[f64]) -> usize {
    // The first of equal minima, as the residuals are finite.
    let best = history
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(i, _)| i);
    history.len().saturating_sub(1 + best)
}
