//! argmin's L-BFGS (More-Thuente line search, `vec` backend) on the contact
//! energy: a cross-check of Newton, expected to be slow on stiff beds.
//!
//! Two things make it reach a 1e-9 residual at all:
//! * the variables are scaled to `L = mean(m) g / k_n` (a typical overlap)
//!   and the energy to `k_n L^2`, so its gradient is the net force over the
//!   mean weight;
//! * the cost handed to argmin is the energy change from the start of the
//!   current run, summed term by term in difference form
//!   ([`Energy::delta`]). The absolute energy changes by ~1e-18 of itself near
//!   the optimum, below round-off, and More-Thuente's sufficient-decrease
//!   test would fail on noise. Runs are restarted (memory dropped) from the
//!   current point every `RUN` iterations or when the line search gives up,
//!   which re-centres the difference and keeps it small.

use std::cell::RefCell;

use argmin::core::{
    CostFunction, Error as ArgminError, Executor, Gradient, State, TerminationReason,
};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use serde_json::json;

use super::contact::finish;
use super::energy::Energy;
use super::{Equilibrium, EquilibriumSettings, SolverKind, Status};
use crate::bed::{Bed, Model};

/// Iterations per L-BFGS run before a restart.
const RUN: u64 = 1000;
/// Stored correction pairs.
const MEMORY: usize = 10;

/// The scaled energy seen by argmin, relative to `base`.
struct Scaled<'a> {
    e: &'a Energy,
    base: Vec<f64>,
    len: f64,
    /// Lowest cost seen and its point: a run that errs still hands back progress.
    best: &'a RefCell<(f64, Vec<f64>)>,
    evaluations: &'a RefCell<usize>,
}

impl Scaled<'_> {
    fn displacement(&self, v: &[f64]) -> Vec<f64> {
        v.iter().map(|x| x * self.len).collect()
    }
}

/// argmin's L-BFGS divides by `y.y`, which is 0 when two iterates have the
/// same gradient (a step that only moved force-free disks), and then carries
/// NaN on; stop the run there and restart from the best point.
fn finite(v: &[f64]) -> Result<(), ArgminError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(argmin::core::ArgminError::ConditionViolated {
            text: "non-finite parameter".into(),
        }
        .into())
    }
}

impl CostFunction for Scaled<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, v: &Vec<f64>) -> Result<f64, ArgminError> {
        *self.evaluations.borrow_mut() += 1;
        finite(v)?;
        let c = self.e.delta(&self.base, &self.displacement(v)) / (self.e.k * self.len * self.len);
        let mut b = self.best.borrow_mut();
        if c < b.0 {
            *b = (c, v.clone());
        }
        Ok(c)
    }
}

impl Gradient for Scaled<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, v: &Vec<f64>) -> Result<Vec<f64>, ArgminError> {
        finite(v)?;
        let u: Vec<f64> = self
            .base
            .iter()
            .zip(v)
            .map(|(b, x)| b + x * self.len)
            .collect();
        let mut g = vec![0.0; u.len()];
        self.e.gradient(&u, &mut g);
        let s = 1.0 / (self.e.k * self.len);
        g.iter_mut().for_each(|x| *x *= s);
        Ok(g)
    }
}

/// Solves the contact model with L-BFGS.
pub fn solve_contact(bed: &Bed, settings: &EquilibriumSettings) -> Equilibrium {
    let mut e = Energy::contact(bed);
    // The rearrangement of a stage-1 bed by FIRE, as for Newton.
    let (u0, fire) = super::contact::fire_start(bed, &mut e);
    let (u, status, iterations, mut diag) = minimise(&e, u0, settings.tol, settings.max_iter);
    if let Some(obj) = diag.as_object_mut() {
        obj.extend(fire);
    }
    finish(
        bed,
        &e,
        &u,
        status,
        SolverKind::Lbfgs,
        iterations,
        diag,
        Model::Contact,
        settings.tol,
    )
}

/// Minimises `e` from displacements `u0` until the max scaled gradient
/// is below `tol / 4`: displacements, status, iterations, diagnostics.
pub fn minimise(
    e: &Energy,
    u0: Vec<f64>,
    tol: f64,
    max_iter: Option<usize>,
) -> (Vec<f64>, Status, usize, serde_json::Value) {
    let n = e.n();
    let g = if e.g > 0.0 { e.g } else { 1.0 };
    let mean_m = e.m.iter().sum::<f64>() / n as f64;
    let min_m = e.m.iter().copied().fold(f64::INFINITY, f64::min);
    let len = mean_m * g / e.k;
    let target = 0.25 * tol;
    let max_iter = max_iter.unwrap_or(200_000) as u64;
    let mut u = u0;
    let mut grad = vec![0.0; 2 * n];
    let (mut iterations, mut runs, mut evaluations, mut line_search_exits) =
        (0u64, 0usize, 0usize, 0usize);
    let mut status = Status::MaxIterations;
    let mut failure: Option<String> = None;
    loop {
        e.gradient(&u, &mut grad);
        if e.residual(&grad) <= target {
            status = Status::Converged;
            break;
        }
        if iterations >= max_iter {
            break;
        }
        let best = RefCell::new((0.0, vec![0.0; 2 * n]));
        let evals = RefCell::new(0usize);
        let problem = Scaled {
            e,
            base: u.clone(),
            len,
            best: &best,
            evaluations: &evals,
        };
        // The L2 norm bounds every disk's force, so this test is sufficient
        // for the per-disk residual (scaled by the lightest disk).
        let tol_grad = target * min_m / mean_m;
        let ls = MoreThuenteLineSearch::new()
            .with_c(1e-4, 0.9)
            .expect("valid constants");
        let solver = LBFGS::new(ls, MEMORY)
            .with_tolerance_grad(tol_grad)
            .expect("tolerance >= 0")
            .with_tolerance_cost(0.0)
            .expect("tolerance >= 0");
        let chunk = RUN.min(max_iter - iterations);
        let res = Executor::new(problem, solver)
            .configure(|s| s.param(vec![0.0; 2 * n]).max_iters(chunk))
            .run();
        runs += 1;
        evaluations += *evals.borrow();
        let (v, ended_early) = match res {
            Ok(r) => {
                iterations += r.state.get_iter();
                let stalled = matches!(
                    r.state.get_termination_reason(),
                    Some(TerminationReason::SolverExit(_))
                );
                match r.state.get_param() {
                    Some(v) if v.iter().all(|x| x.is_finite()) => (v.clone(), stalled),
                    _ => (best.borrow().1.clone(), true),
                }
            }
            Err(_) => {
                // The iterations of a run that errs are not reported by
                // argmin; count the evaluations instead (2 per iteration, roughly).
                iterations += (*evals.borrow() / 2) as u64;
                (best.borrow().1.clone(), true)
            }
        };
        if ended_early {
            line_search_exits += 1;
        }
        if v.iter().all(|x| *x == 0.0) {
            failure = Some("an L-BFGS run made no progress".into());
            status = Status::NumericalFailure;
            break;
        }
        u = u.iter().zip(&v).map(|(b, x)| b + x * len).collect();
    }
    let diag = json!({
        "runs": runs,
        "run_length": RUN,
        "memory": MEMORY,
        "cost_evaluations": evaluations,
        "line_search_exits": line_search_exits,
        "length_scale_m": len,
        "failure": failure,
    });
    (u, status, iterations as usize, diag)
}
