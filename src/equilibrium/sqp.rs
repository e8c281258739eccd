//! Sequential QPs in Clarabel for the `contact` model and its rigid limit.
//!
//! Each outer step linearises the overlaps about the current displacements
//! `u` and solves, for the step `du` under a box trust region `|du_k| <= D`,
//!
//! * contact: `min sum_c k/2 s_c^2 + sum_i m_i g du_iy` s.t. `s_c >= 0`,
//!   `s_c >= o_c - n_c.(du_j - du_i)` (walls: `s >= o + e.du_i`), so that
//!   `s = max(0, linearised overlap)` at the optimum;
//! * rigid: `min sum_i m_i g du_iy + eps/2 |du|^2 + c sum_c s_c` s.t.
//!   `o_c - n_c.(du_j - du_i) <= s_c`, `s_c >= 0`. The small proximal term
//!   makes each step well posed (a free disk's sideways position is
//!   otherwise arbitrary); it vanishes at the fixed point. The priced slack
//!   `s` keeps every linearisation feasible (zero wherever the hard
//!   constraints can be met, [`RIGID_SLACK_PRICE`]).
//!
//! Candidate pairs are every pair within `R_i + R_j + 2 sqrt(2) D` of each other, so no
//! contact can appear unseen inside the trust region. Variables are scaled
//! (lengths by `L = mean(m) g / k_n`, or the mean radius for rigid; forces by
//! the mean weight) so the QP data are O(1).
//!
//! Rigid forces. The forces are the multipliers of the non-penetration
//! rows. Clarabel's multipliers are accurate to its
//! tolerance, ~1e-8 of the mean weight, which does not meet a 1e-9 residual;
//! so, once the steps have stopped, the forces are recomputed on the QP's
//! active set (rows whose multiplier exceeds 1e-9 of the largest) as the
//! weighted least-squares solution of the balance of every disk with the
//! normals of the *final* positions. Listed `force` is that value (N, >= 0
//! checked); `overlap` is from the final positions, and the bed is
//! converged only when each listed one is within 1e-9 r of zero (the
//! second-order error of the last linearisation, reported).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use serde_json::json;

use super::contact::{assemble, finish};
use super::energy::Energy;
use super::newton::{Factoriser, max_move};
use super::{Equilibrium, EquilibriumSettings, SolverKind, Status};
use crate::bed::{Bed, Contact, Model, WallContact};
use crate::container::Wall;

/// A linearised term: disk pair or disk-wall, with its current overlap and normal.
#[derive(Debug, Clone, Copy)]
enum Term {
    Pair {
        i: usize,
        j: usize,
        o: f64,
        n: [f64; 2],
    },
    Wall {
        i: usize,
        w: Wall,
        o: f64,
        dir: [f64; 2],
    },
}

/// Terms that can become active within a move of `reach` of every disk.
fn terms(e: &Energy, u: &[f64], reach: f64) -> Vec<Term> {
    let mut t = Vec::new();
    for (i, j) in e.candidates(u, reach) {
        let (d, l, o) = e.pair_geometry(u, i, j);
        t.push(Term::Pair {
            i,
            j,
            o,
            n: [d[0] / l, d[1] / l],
        });
    }
    for i in 0..e.n() {
        for w in Wall::ALL {
            let (o, dir) = e.wall_term(u, i, w);
            if o > -2.0 * reach {
                t.push(Term::Wall { i, w, o, dir });
            }
        }
    }
    t
}

struct Qp {
    /// Step, in metres.
    du: Vec<f64>,
    /// Multipliers of the linearised overlap rows (N), one per term.
    force: Vec<f64>,
    status: SolverStatus,
    iterations: u32,
}

/// Builds and solves one QP. `len` is the length unit, `fscale` the force
/// unit; `rigid` selects s = 0.
fn solve_qp(e: &Energy, t: &[Term], len: f64, fscale: f64, radius: f64, rigid: bool) -> Qp {
    let n = e.n();
    let nu = 2 * n;
    // Both models have a variable per term: the compression `s` of the
    // contact model, and for the rigid limit an elastic slack that lets a
    // step penetrate at a price (below).
    let ns = t.len();
    let nv = nu + ns;
    // Objective.
    let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
    if rigid {
        for k in 0..nu {
            pi.push(k);
            pj.push(k);
            pv.push(1e-3);
        }
    } else {
        for k in 0..ns {
            pi.push(nu + k);
            pj.push(nu + k);
            pv.push(1.0);
        }
    }
    // With lengths in `len` and forces in `fscale`, the energy unit is
    // fscale * len; k s^2 / 2 becomes (k len / fscale) s~^2 / 2 = s~^2 / 2 for contact.
    let mut q = vec![0.0; nv];
    for i in 0..n {
        q[2 * i + 1] = e.m[i] * e.g / fscale;
    }
    if rigid {
        for k in 0..ns {
            q[nu + k] = RIGID_SLACK_PRICE;
        }
    }
    let p = CscMatrix::new_from_triplets(nv, nv, pi, pj, pv);
    // Constraints A z <= b.
    let (mut ai, mut aj, mut av, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut row = 0;
    for (k, term) in t.iter().enumerate() {
        match *term {
            Term::Pair { i, j, o, n: nn } => {
                for (a, &na) in nn.iter().enumerate() {
                    ai.push(row);
                    aj.push(2 * j + a);
                    av.push(-na);
                    ai.push(row);
                    aj.push(2 * i + a);
                    av.push(na);
                }
                ai.push(row);
                aj.push(nu + k);
                av.push(-1.0);
                b.push(-o / len);
            }
            Term::Wall { i, o, dir, .. } => {
                for (a, &da) in dir.iter().enumerate() {
                    if da != 0.0 {
                        ai.push(row);
                        aj.push(2 * i + a);
                        av.push(da);
                    }
                }
                ai.push(row);
                aj.push(nu + k);
                av.push(-1.0);
                b.push(-o / len);
            }
        }
        row += 1;
    }
    let n_overlap_rows = row;
    for k in 0..ns {
        ai.push(row);
        aj.push(nu + k);
        av.push(-1.0);
        b.push(0.0);
        row += 1;
    }
    let box_ = radius / len;
    for k in 0..nu {
        for sgn in [1.0, -1.0] {
            ai.push(row);
            aj.push(k);
            av.push(sgn);
            b.push(box_);
            row += 1;
        }
    }
    let a = CscMatrix::new_from_triplets(row, nv, ai, aj, av);
    let cones = [NonnegativeConeT(row)];
    let settings = DefaultSettingsBuilder::<f64>::default()
        .verbose(false)
        .max_iter(200)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .tol_ktratio(1e-8)
        .presolve_enable(false)
        .build()
        .expect("valid Clarabel settings");
    let mut solver = match DefaultSolver::new(&p, &q, &a, &b, &cones, settings) {
        Ok(s) => s,
        Err(_) => {
            return Qp {
                du: vec![0.0; nu],
                force: vec![0.0; t.len()],
                status: SolverStatus::NumericalError,
                iterations: 0,
            };
        }
    };
    solver.solve();
    let sol = &solver.solution;
    let du = sol.x[..nu].iter().map(|v| v * len).collect();
    let force = sol.z[..n_overlap_rows].iter().map(|z| z * fscale).collect();
    Qp {
        du,
        force,
        status: sol.status,
        iterations: sol.iterations,
    }
}

/// Price of the rigid limit's penetration slack, in mean weights per mean
/// radius (the QP's units). Where the hard rows can be met by contacts
/// carrying less than ten thousand mean weights, the slack stays zero and
/// the step is the hard-constrained one. It makes every linearisation
/// feasible: a row of disks on the floor pressed between the walls cannot
/// lose its horizontal overlaps by any first-order move (the disks must
/// rise, a second-order effect), and from the settled 1e4-disk bed the LP
/// without it stopped at Clarabel's iteration cap on the first step.
const RIGID_SLACK_PRICE: f64 = 1e4;

/// Statuses whose iterate is worth trying: the outer acceptance test
/// (energy or residual decrease) decides, so a QP stopped for lack of
/// progress at its tight tolerances still moves the bed.
fn usable(s: SolverStatus) -> bool {
    matches!(
        s,
        SolverStatus::Solved | SolverStatus::AlmostSolved | SolverStatus::InsufficientProgress
    )
}

/// Whether a QP's step is finite and within ten times its trust region (a
/// solved QP keeps to it). An iterate Clarabel gave up on can be far
/// outside: accepted, one at 1e4 disks moved disks off the grid and the
/// neighbour search panicked.
fn sane_step(du: &[f64], radius: f64) -> bool {
    du.iter().all(|v| v.is_finite() && v.abs() <= 10.0 * radius)
}

/// Why a QP's outcome cannot be taken as a step, if it cannot.
fn refused(status: SolverStatus, du: &[f64], radius: f64) -> Option<String> {
    if !usable(status) {
        Some(format!("Clarabel: {status:?}"))
    } else if !sane_step(du, radius) {
        Some(format!(
            "Clarabel: {status:?}, but its step is not finite or beyond ten trust radii"
        ))
    } else {
        None
    }
}

/// Residual below which the QPs' active set is polished by Newton steps on
/// it (was 1e-4); a QP loop whose trust region has collapsed stops and is
/// polished at any residual. From FIRE's end (1e-3) on the 1000-disk
/// stage-1 bed the trust region collapsed and the QPs crept to 1.1e-4 in
/// 500 steps; one polish step from there reaches 5e-12.
const POLISH_BELOW: f64 = 2e-3;

/// Solves the contact model by sequential QPs.
pub fn solve_contact(bed: &Bed, settings: &EquilibriumSettings) -> Equilibrium {
    let mut e = Energy::contact(bed);
    // The rearrangement of a stage-1 bed by FIRE, as for Newton.
    let (u0, fire) = super::contact::fire_start(bed, &mut e);
    let n = bed.disks.len();
    let g = if e.g > 0.0 { e.g } else { 1.0 };
    let mean_m = e.m.iter().sum::<f64>() / n as f64;
    let fscale = mean_m * g;
    let len = fscale / e.k;
    let rmin = e.r.iter().copied().fold(f64::INFINITY, f64::min);
    let radius_max = 0.05 * rmin;
    let mut radius = radius_max;
    let target = 0.5 * settings.tol;
    let max_outer = settings.max_iter.unwrap_or(500);
    let mut u = u0;
    let mut grad = vec![0.0; 2 * n];
    e.gradient(&u, &mut grad);
    let mut res = e.residual(&grad);
    let (mut outer, mut ip_iterations, mut rejected) = (0, 0u64, 0);
    let mut status = Status::MaxIterations;
    let mut failure = None;
    let mut last_qp = None;
    // The trust region collapsed: the QPs have stopped improving.
    let mut stalled = false;
    while outer < max_outer {
        if res <= target {
            status = Status::Converged;
            break;
        }
        if radius < 1e-9 * rmin {
            // Polish below, at any residual. Measured at 1e4 disks: from
            // FIRE's 1e-3 the trust region shrank to 1.5e-12 rmin with the
            // residual at 9.3e-3, and the steps crept there to the
            // 500-step cap (734 s).
            stalled = true;
            break;
        }
        outer += 1;
        let t = terms(&e, &u, std::f64::consts::SQRT_2 * radius);
        let qp = solve_qp(&e, &t, len, fscale, radius, false);
        ip_iterations += u64::from(qp.iterations);
        last_qp = Some(format!("{:?}", qp.status));
        if let Some(why) = refused(qp.status, &qp.du, radius) {
            failure = Some(format!("{why} at outer step {outer}"));
            status = Status::NumericalFailure;
            break;
        }
        let de = e.delta(&u, &qp.du);
        let trial: Vec<f64> = u.iter().zip(&qp.du).map(|(a, b)| a + b).collect();
        let mut g1 = vec![0.0; 2 * n];
        e.gradient(&trial, &mut g1);
        let res1 = e.residual(&g1);
        if de <= 0.0 || res1 < res {
            let at_bound = max_move(&qp.du) > 0.9 * radius;
            u = trial;
            grad = g1;
            res = res1;
            if at_bound {
                radius = (2.0 * radius).min(radius_max);
            }
        } else {
            rejected += 1;
            radius *= 0.25;
        }
    }
    // Polish. Clarabel's accuracy (~1e-10 of the mean weight on the scaled
    // problem, worse per light grain) leaves a residual floor near 1e-9; the
    // QP has found the active set, so solve its equality system exactly
    // (the KKT system of the QP with those rows as equalities, i.e. the
    // Hessian of the springs the QP compressed) for a few steps while the
    // residual falls. Reported as `polish_steps`.
    let mut polish_steps = 0;
    if status != Status::Converged && (res < POLISH_BELOW || stalled) {
        let mut fac = Factoriser::default();
        for _ in 0..10 {
            if res <= target {
                status = Status::Converged;
                break;
            }
            let mut trip = e.hessian(&u, true);
            trip.extend((0..2 * n).map(|k| (k, k, 1e-9 * e.k)));
            let mut d: Vec<f64> = grad.iter().map(|v| -v).collect();
            if fac.solve(2 * n, &trip, &mut d).is_err() {
                break;
            }
            let trial: Vec<f64> = u.iter().zip(&d).map(|(a, b)| a + b).collect();
            let mut g1 = vec![0.0; 2 * n];
            e.gradient(&trial, &mut g1);
            let res1 = e.residual(&g1);
            if res1 >= res || res1.is_nan() {
                break;
            }
            polish_steps += 1;
            u = trial;
            grad = g1;
            res = res1;
        }
        if res <= target {
            status = Status::Converged;
        }
    }
    if stalled && status != Status::Converged && res >= POLISH_BELOW {
        failure = Some(format!("trust region collapsed at residual {res:.2e}"));
        status = Status::NumericalFailure;
    }
    let mut diag = json!({
        "polish_steps": polish_steps,
        "outer_steps": outer,
        "interior_point_iterations": ip_iterations,
        "rejected_steps": rejected,
        "trust_radius_m": radius,
        "last_qp_status": last_qp,
        "failure": failure,
    });
    if let Some(obj) = diag.as_object_mut() {
        obj.extend(fire);
    }
    finish(
        bed,
        &e,
        &u,
        status,
        SolverKind::Qp,
        outer,
        diag,
        Model::Contact,
        settings.tol,
    )
}

/// Solves the rigid (non-penetrating, frictionless) limit by sequential LPs
/// with a proximal term, then polishes the forces (see the module doc).
pub fn solve_rigid(bed: &Bed, settings: &EquilibriumSettings) -> Equilibrium {
    let mut e = Energy::contact(bed);
    // The rearrangement of a stage-1 bed (radii) by FIRE on the soft bed at
    // `k_n`, as for the contact model: its overlaps (~1e-5 r) are what the
    // LPs then remove. From the stage-1 positions the LPs' trust region
    // (0.05 r a step) crept through the fall: measured at 1000 disks, the
    // 500-step cap at residual 1.0 in 59 s.
    let (u0, fire) = super::contact::fire_start(bed, &mut e);
    let n = bed.disks.len();
    let g = if e.g > 0.0 { e.g } else { 1.0 };
    let mean_m = e.m.iter().sum::<f64>() / n as f64;
    let fscale = mean_m * g;
    let rmean = e.r.iter().sum::<f64>() / n as f64;
    let rmin = e.r.iter().copied().fold(f64::INFINITY, f64::min);
    let radius_max = 0.05 * rmin;
    let mut radius = radius_max;
    let max_outer = settings.max_iter.unwrap_or(500);
    let mut u = u0;
    let (mut outer, mut ip_iterations) = (0, 0u64);
    let mut status = Status::MaxIterations;
    let mut failure = None;
    let mut polished: Option<(Vec<Term>, Vec<f64>, f64)> = None;
    let mut qp_force_gap = f64::NAN;
    while outer < max_outer {
        outer += 1;
        let t = terms(&e, &u, std::f64::consts::SQRT_2 * radius);
        let qp = solve_qp(&e, &t, rmean, fscale, radius, true);
        ip_iterations += u64::from(qp.iterations);
        if let Some(why) = refused(qp.status, &qp.du, radius) {
            failure = Some(format!("{why} at outer step {outer}"));
            status = Status::NumericalFailure;
            break;
        }
        let step = max_move(&qp.du);
        u.iter_mut().zip(&qp.du).for_each(|(a, b)| *a += b);
        if step > 0.9 * radius {
            radius = (2.0 * radius).min(radius_max);
        } else {
            radius = (2.0 * step).clamp(1e-9 * rmin, radius_max);
        }
        // Polish on the active set at the new positions; done when it balances.
        let fmax = qp.force.iter().copied().fold(0.0, f64::max);
        let active: Vec<(Term, f64)> = t
            .iter()
            .zip(&qp.force)
            .filter(|(_, f)| **f > 1e-9 * fmax)
            .map(|(t, f)| (*t, *f))
            .collect();
        if let Some((ts, lam, res)) = polish(&e, &u, &active) {
            qp_force_gap = active
                .iter()
                .zip(&lam)
                .map(|((_, f), l)| (f - l).abs())
                .fold(0.0, f64::max)
                / fmax.max(f64::MIN_POSITIVE);
            // The listed contacts must touch: a step larger than its
            // linearisation holds leaves gaps on rows it took as closed
            // (measured before this test: listed contacts up to 5.2e-5 r
            // apart on the default 1000-disk bed).
            let touching = ts.iter().all(|t| match *t {
                Term::Pair { i, j, o, .. } => o.abs() <= RIGID_OVERLAP * e.r[i].min(e.r[j]),
                Term::Wall { i, o, .. } => o.abs() <= RIGID_OVERLAP * e.r[i],
            });
            let ok = res <= 0.25 * settings.tol && lam.iter().all(|l| *l >= 0.0) && touching;
            polished = Some((ts, lam, res));
            // Done when the listed forces balance and nothing penetrates
            // beyond round-off: a KKT point. Waiting for the steps to stop
            // as well does not end on beds of ~1e3 disks, where the LPs at
            // a balanced point go on moving disks back and forth by
            // 1e-9-1e-6 r (Clarabel's accuracy on degenerate rows; measured:
            // 2e-8 r net over nine steps, the 500-step cap in 173 s).
            if ok && (step <= 1e-10 * rmin || penetration(&e, &u) <= RIGID_OVERLAP) {
                status = Status::Converged;
                break;
            }
        }
    }
    let positions: Vec<[f64; 2]> = (0..n).map(|i| e.position(&u, i)).collect();
    let (mut contacts, mut wall_contacts) = (Vec::new(), Vec::new());
    let mut worst_overlap: f64 = 0.0;
    if let Some((ts, lam, _)) = &polished {
        for (term, f) in ts.iter().zip(lam) {
            match *term {
                Term::Pair { i, j, .. } => {
                    let (_, _, o) = e.pair_geometry(&u, i, j);
                    worst_overlap = worst_overlap.max(o.abs() / e.r[i].min(e.r[j]));
                    contacts.push(Contact {
                        i,
                        j,
                        overlap: o,
                        force: *f,
                        tangential: 0.0,
                    });
                }
                Term::Wall { i, w, .. } => {
                    let (o, _) = e.wall_term(&u, i, w);
                    worst_overlap = worst_overlap.max(o.abs() / e.r[i]);
                    wall_contacts.push(WallContact {
                        i,
                        wall: w,
                        overlap: o,
                        force: *f,
                        tangential: 0.0,
                    });
                }
            }
        }
    }
    // Penetration anywhere (not only among the active pairs).
    let max_penetration = penetration(&e, &u);
    let mut diag = json!({
        "outer_steps": outer,
        "interior_point_iterations": ip_iterations,
        "force_meaning": "least-squares balance forces on the QP's active set at the final positions (N)",
        "qp_multiplier_max_rel_diff": qp_force_gap,
        "max_abs_overlap_over_r_listed": worst_overlap,
        "max_penetration_over_r": max_penetration,
        "failure": failure,
    });
    if let Some(obj) = diag.as_object_mut() {
        obj.extend(fire);
    }
    assemble(
        bed,
        Model::Rigid,
        settings.tol,
        Equilibrium {
            positions,
            theta: None,
            contacts,
            wall_contacts,
            status,
            solver: SolverKind::Qp,
            iterations: outer,
            energy: (0..n).map(|i| e.m[i] * e.g * e.position(&u, i)[1]).sum(),
            diagnostics: diag,
        },
    )
}

/// Deepest penetration (over the smaller radius) a rigid bed may end with.
const RIGID_OVERLAP: f64 = 1e-9;

/// Deepest penetration at `u`, over the smaller radius of the pair.
fn penetration(e: &Energy, u: &[f64]) -> f64 {
    let (pairs, walls) = e.loaded_terms(u);
    pairs
        .iter()
        .map(|p| p.2 / e.r[p.0].min(e.r[p.1]))
        .chain(walls.iter().map(|w| w.2 / e.r[w.0]))
        .fold(0.0, f64::max)
}

/// Refinement steps of the rigid polish's least-squares solve at most.
const POLISH_REFINE_STEPS: usize = 8;

/// Forces on `active` that balance every disk at `u` (weighted least squares,
/// rows scaled by each disk's weight). Returns the terms re-linearised at `u`,
/// the forces (N) and the max scaled residual.
fn polish(e: &Energy, u: &[f64], active: &[(Term, f64)]) -> Option<(Vec<Term>, Vec<f64>, f64)> {
    let n = e.n();
    let g = if e.g > 0.0 { e.g } else { 1.0 };
    let m = active.len();
    if m == 0 {
        return None;
    }
    // Columns of G: force direction on each disk per unit multiplier.
    let mut cols: Vec<Vec<(usize, f64)>> = Vec::with_capacity(m);
    let mut ts = Vec::with_capacity(m);
    for (term, _) in active {
        match *term {
            Term::Pair { i, j, .. } => {
                let (d, l, o) = e.pair_geometry(u, i, j);
                let nn = [d[0] / l, d[1] / l];
                ts.push(Term::Pair { i, j, o, n: nn });
                let (wi, wj) = (1.0 / (e.m[i] * g), 1.0 / (e.m[j] * g));
                cols.push(vec![
                    (2 * i, -nn[0] * wi),
                    (2 * i + 1, -nn[1] * wi),
                    (2 * j, nn[0] * wj),
                    (2 * j + 1, nn[1] * wj),
                ]);
            }
            Term::Wall { i, w, .. } => {
                let (o, dir) = e.wall_term(u, i, w);
                ts.push(Term::Wall { i, w, o, dir });
                let wi = 1.0 / (e.m[i] * g);
                cols.push(vec![(2 * i, -dir[0] * wi), (2 * i + 1, -dir[1] * wi)]);
            }
        }
    }
    // Weighted balance W G lam = W (0, m g): the rhs is 1 on every y row.
    let mut rhs = vec![0.0; 2 * n];
    for i in 0..n {
        rhs[2 * i + 1] = 1.0;
    }
    // Normal equations G^T G lam = G^T rhs, lower triangle, via a dof -> columns map.
    let mut by_dof: Vec<Vec<(usize, f64)>> = vec![Vec::new(); 2 * n];
    for (c, col) in cols.iter().enumerate() {
        for &(r, v) in col {
            by_dof[r].push((c, v));
        }
    }
    let mut trip = Vec::new();
    for entries in &by_dof {
        for &(a, va) in entries {
            for &(b, vb) in entries {
                if a >= b {
                    trip.push((a, b, va * vb));
                }
            }
        }
    }
    let scale = trip.iter().map(|t| t.2.abs()).fold(0.0, f64::max);
    trip.extend((0..m).map(|c| (c, c, 1e-14 * scale)));
    let mut lam: Vec<f64> = cols
        .iter()
        .map(|col| col.iter().map(|&(r, v)| v * rhs[r]).sum())
        .collect();
    let mut factor = Factoriser::default();
    factor.factor(m, &trip).ok()?;
    factor.solve_factored(&mut lam);
    // Iterative refinement against the regularisation and the normal
    // equations' squared condition, until the residual stops falling by
    // half (measured on a 1000-disk bed: one step left 5.7e-10 of a large
    // disk's weight, above the 2.5e-10 the solve needs; more reach ~1e-14).
    let residual_of = |lam: &[f64], resid: &mut Vec<f64>| -> f64 {
        resid.copy_from_slice(&rhs);
        for (c, col) in cols.iter().enumerate() {
            for &(r, v) in col {
                resid[r] -= v * lam[c];
            }
        }
        resid
            .chunks_exact(2)
            .map(|v| v[0].hypot(v[1]))
            .fold(0.0, f64::max)
    };
    let mut resid = vec![0.0; 2 * n];
    let mut res = residual_of(&lam, &mut resid);
    for _ in 0..POLISH_REFINE_STEPS {
        let mut corr: Vec<f64> = cols
            .iter()
            .map(|col| col.iter().map(|&(r, v)| v * resid[r]).sum())
            .collect();
        factor.solve_factored(&mut corr);
        let next: Vec<f64> = lam.iter().zip(&corr).map(|(l, c)| l + c).collect();
        let mut next_resid = vec![0.0; 2 * n];
        let next_res = residual_of(&next, &mut next_resid);
        if next_res >= res {
            break;
        }
        let falling = next_res < 0.5 * res;
        lam = next;
        resid = next_resid;
        res = next_res;
        if !falling {
            break;
        }
    }
    Some((ts, lam, res))
}

#[cfg(test)]
mod tests {
    use super::sane_step;

    /// A step with a non-finite entry or far outside its trust region is
    /// refused (it would carry disks off the neighbour grid).
    #[test]
    fn steps_that_are_not_finite_or_leave_the_trust_region_far_behind_are_refused() {
        assert!(sane_step(&[0.5, -1.0, 1.0], 1.0));
        assert!(sane_step(&[9.9, 0.0], 1.0));
        assert!(!sane_step(&[0.0, 10.5], 1.0));
        assert!(!sane_step(&[f64::NAN, 0.0], 1.0));
        assert!(!sane_step(&[0.0, f64::NEG_INFINITY], 1.0));
    }
}
