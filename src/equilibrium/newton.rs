//! Active-set Newton for the frictionless energies of [`super::energy`]:
//! sparse Hessian of the springs that carry force, faer's sparse Cholesky
//! with the symbolic analysis reused while the pattern is unchanged, and a
//! line search on accurate energy differences plus the directional derivative.
//!
//! The Hessian is singular where a disk has fewer than two contacts in some
//! direction (a floor disk can slide; a disk can fall free). A small
//! diagonal shift `reg k_n I` is added on purpose: along a zero mode with no
//! force it moves nothing, along one with a force the step grows large and is
//! capped (`step_cap`, in metres of the largest disk move) instead of
//! becoming infinite. Where the exact Hessian is indefinite (compressed
//! springs have negative geometric stiffness `-k o/d` across the normal) the
//! step falls back to the Gauss-Newton matrix, which drops that term.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::{Argsort, Pair, SparseColMat, SymbolicSparseColMat, Triplet};
use faer::{Conj, MatMut, Par, Side};

use super::Status;
use super::energy::Energy;

/// Settings of [`minimise`].
#[derive(Debug, Clone, Copy)]
pub struct NewtonSettings {
    /// Stop when max over disks of `|dU/du_i| / (m_i g)` is below this.
    pub tol: f64,
    /// Iteration cap.
    pub max_iter: usize,
    /// Largest move of any disk in one step (m).
    pub step_cap: f64,
    /// Diagonal shift, as a fraction of `k_n`.
    pub reg: f64,
}

/// What [`minimise`] did.
#[derive(Debug, Clone)]
pub struct NewtonOutcome {
    /// Final displacements.
    pub u: Vec<f64>,
    /// How it ended (`Converged` means the gradient test passed).
    pub status: Status,
    /// Newton iterations.
    pub iterations: usize,
    /// Final max scaled gradient.
    pub residual: f64,
    /// Symbolic analyses (new Hessian patterns).
    pub symbolic_analyses: usize,
    /// Numeric factorisations.
    pub factorisations: usize,
    /// Steps that used the Gauss-Newton matrix because the exact Hessian was not positive definite.
    pub gauss_newton_steps: usize,
    /// Steps shortened by `step_cap`.
    pub capped_steps: usize,
    /// Line-search halvings, in all.
    pub backtracks: usize,
    /// Why it failed, if it did.
    pub failure: Option<String>,
    /// Active-set predictions (re-solves with the springs a step would close).
    pub predictions: usize,
    /// Levenberg-Marquardt shift at the end, over `k_n`.
    pub final_shift_over_k: f64,
    /// Line searches that bent the step with a second-order correction.
    pub corrections: usize,
}

/// Sparse `LL^T` with the symbolic analysis kept while the pattern repeats.
///
/// The triplet index sequence of the last call is remembered: when the next
/// call has the same sequence (the Hessian of one neighbour list, inactive
/// springs present as explicit zeros), only the values are moved into the
/// matrix (faer's argsort) and one numeric factorisation is done, into
/// buffers kept across calls. A different sequence with the same
/// compressed pattern still reuses the symbolic analysis. Small systems
/// factorise on one thread (thread hand-offs cost more than they save).
#[derive(Default)]
pub struct Factoriser {
    idx: Vec<(usize, usize)>,
    pattern: Option<(SymbolicSparseColMat<usize>, Argsort<usize>)>,
    sym: Option<SymbolicCholesky<usize>>,
    l: Vec<f64>,
    fmem: Option<MemBuffer>,
    smem: Option<MemBuffer>,
    factored: bool,
    /// Symbolic analyses done.
    pub analyses: usize,
    /// Numeric factorisations tried.
    pub numeric: usize,
}

/// Unknowns from which the factorisation runs on all threads.
const PARALLEL_FROM: usize = 40_000;

impl Factoriser {
    fn par(n: usize) -> Par {
        if n >= PARALLEL_FROM {
            Par::rayon(0)
        } else {
            Par::Seq
        }
    }

    /// Factorises the symmetric matrix given by its lower-triangle triplets
    /// (duplicates summed). `Err` if it is not positive definite; the factor
    /// is then unusable until the next successful call.
    pub fn factor(&mut self, n: usize, trip: &[(usize, usize, f64)]) -> Result<(), String> {
        self.factored = false;
        let same_idx = self.pattern.is_some()
            && self.idx.len() == trip.len()
            && self
                .idx
                .iter()
                .zip(trip)
                .all(|(a, b)| a.0 == b.0 && a.1 == b.1);
        if !same_idx {
            let pairs: Vec<Pair<usize, usize>> =
                trip.iter().map(|&(r, c, _)| Pair::new(r, c)).collect();
            let (pat, argsort) = SymbolicSparseColMat::<usize>::try_new_from_indices(n, n, &pairs)
                .map_err(|e| format!("{e:?}"))?;
            let same_pattern = match (&self.pattern, &self.sym) {
                (Some((old, _)), Some(_)) => {
                    old.col_ptr() == pat.col_ptr() && old.row_idx() == pat.row_idx()
                }
                _ => false,
            };
            if !same_pattern {
                let sym = factorize_symbolic_cholesky(
                    pat.as_ref(),
                    Side::Lower,
                    SymmetricOrdering::Amd,
                    CholeskySymbolicParams::default(),
                )
                .map_err(|e| format!("{e:?}"))?;
                let par = Self::par(n);
                self.l = vec![0.0; sym.len_val()];
                self.fmem = Some(MemBuffer::new(
                    sym.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
                ));
                self.smem = Some(MemBuffer::new(sym.solve_in_place_scratch::<f64>(1, par)));
                self.sym = Some(sym);
                self.analyses += 1;
            }
            self.idx = trip.iter().map(|&(r, c, _)| (r, c)).collect();
            self.pattern = Some((pat, argsort));
        }
        let (pat, argsort) = self.pattern.as_ref().expect("set above");
        let vals: Vec<f64> = trip.iter().map(|t| t.2).collect();
        let a = SparseColMat::new_from_argsort(pat.clone(), argsort, &vals)
            .map_err(|e| format!("{e:?}"))?;
        let sym = self.sym.as_ref().expect("set above");
        let fmem = self.fmem.as_mut().expect("set above");
        self.numeric += 1;
        sym.factorize_numeric_llt(
            &mut self.l,
            a.as_ref(),
            Side::Lower,
            LltRegularization::default(),
            Self::par(n),
            MemStack::new(fmem),
            Default::default(),
        )
        .map_err(|e| format!("{e:?}"))?;
        self.factored = true;
        Ok(())
    }

    /// Solves `A x = rhs` in place with the last successful factorisation.
    ///
    /// # Panics
    /// If the last [`Factoriser::factor`] failed or none was done.
    pub fn solve_factored(&mut self, rhs: &mut [f64]) {
        assert!(self.factored, "no valid factorisation");
        let sym = self.sym.as_ref().expect("factored");
        let n = rhs.len();
        let llt = LltRef::<usize, f64>::new(sym, &self.l);
        llt.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, n, 1),
            Self::par(n),
            MemStack::new(self.smem.as_mut().expect("factored")),
        );
    }

    /// Factorises the symmetric matrix given by its lower-triangle triplets
    /// and solves `A x = rhs` in place. `Err` if it is not positive definite.
    pub fn solve(
        &mut self,
        n: usize,
        trip: &[(usize, usize, f64)],
        rhs: &mut [f64],
    ) -> Result<(), String> {
        self.factor(n, trip)?;
        self.solve_factored(rhs);
        Ok(())
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Largest disk move in a displacement-like vector.
pub fn max_move(d: &[f64]) -> f64 {
    d.chunks_exact(2)
        .map(|v| v[0].hypot(v[1]))
        .fold(0.0, f64::max)
}

impl NewtonOutcome {
    /// The solve's counters and shifts as a diagnostics object (shared by the
    /// contact and bonded models).
    pub fn diagnostics(&self, s: &NewtonSettings) -> serde_json::Map<String, serde_json::Value> {
        let d = serde_json::json!({
            "symbolic_analyses": self.symbolic_analyses,
            "factorisations": self.factorisations,
            "gauss_newton_steps": self.gauss_newton_steps,
            "capped_steps": self.capped_steps,
            "backtracks": self.backtracks,
            "second_order_corrections": self.corrections,
            "active_set_predictions": self.predictions,
            "regularisation_over_k_n": s.reg,
            "final_shift_over_k_n": self.final_shift_over_k,
            "failure": self.failure,
        });
        match d {
            serde_json::Value::Object(m) => m,
            _ => unreachable!("a json object literal"),
        }
    }
}

/// Shift reduction per full step taken.
const LAMBDA_DOWN: f64 = 0.1;

/// Active-set predictions allowed per Newton step.
const PREDICTIONS_PER_STEP: usize = 3;

/// Largest disk move, relative to the smallest radius, of a step the line
/// search may take on a shrinking slope and residual although its energy
/// change exceeds the round-off bound: far too small to carry a disk over a
/// barrier (the failure the bound guards against threw one 0.1 r), and on
/// stiff beds the energy difference of such steps is round-off all the same.
const FLAT_MOVE: f64 = 1e-3;

/// Minimises the contact energy `e` from `u0` with damped, regularised
/// Newton steps, one shift per disk.
///
/// Each step: the Newton direction `d` (exact Hessian, else Gauss-Newton,
/// with the Levenberg-Marquardt shift raised until no disk moves more than
/// `step_cap`), then a line search. Where the full step fails, the search
/// bends: `u + t d + t^2 c` with the second-order correction
/// `c = -A^{-1} (g(u + d) - g(u) - A d)`, one more solve with the factor
/// already in hand. A disk that rolls round a neighbour along the tangent
/// `d` penetrates it by `|d|^2 / 2 (R_i + R_j)` (1e-8 m for a step of
/// 3 % of a radius, a force of hundreds of weights), so straight steps are
/// cut to ~1e-3 of a radius; `c` pushes it back out along the normals,
/// which is the arc the disk actually follows.
pub fn minimise_contact(e: &Energy, u0: Vec<f64>, s: &NewtonSettings) -> NewtonOutcome {
    let n = u0.len();
    let mut u = u0;
    let mut g = vec![0.0; n];
    let mut g1 = vec![0.0; n];
    let mut fac = Factoriser::default();
    let mut out = NewtonOutcome {
        u: Vec::new(),
        status: Status::MaxIterations,
        iterations: 0,
        residual: f64::INFINITY,
        symbolic_analyses: 0,
        factorisations: 0,
        gauss_newton_steps: 0,
        capped_steps: 0,
        backtracks: 0,
        failure: None,
        final_shift_over_k: 0.0,
        predictions: 0,
        corrections: 0,
    };
    e.gradient(&u, &mut g);
    let lambda_min = s.reg * e.k;
    // One shift per disk: a disk that would move too far is held back by
    // its own shift, the rest of the bed keeps its Newton step.
    let mut lambda = vec![lambda_min; n / 2];
    let rmin = e.r.iter().copied().fold(f64::INFINITY, f64::min);
    // Consecutive steps whose Newton direction did not descend.
    let mut non_descent_run = 0usize;
    for it in 0..=s.max_iter {
        if max_move(&u) > 1e-4 * rmin {
            e.fold(&mut u);
        }
        out.residual = e.residual(&g);
        if out.residual <= s.tol {
            out.status = Status::Converged;
            out.iterations = it;
            break;
        }
        if it == s.max_iter {
            out.iterations = it;
            break;
        }
        // Newton direction: exact Hessian if it is positive definite, else
        // Gauss-Newton; Levenberg-Marquardt shift raised until no disk moves
        // more than the cap. A larger shift only shortens the soft
        // directions (free or sliding disks, step ~ force / shift), stiff
        // ones keep their Newton step: capping by scaling the whole step
        // instead throttles the bed by its softest disk.
        //
        // Active set: the springs compressed now plus those the step itself
        // would close (linearised), iterated until the set assumed is the
        // set predicted. A Newton model without the contacts about to form
        // overshoots into them: a stage-1 bed starts with every contact at
        // exactly zero overlap.
        let mut d: Vec<f64> = Vec::new();
        let mut solved = false;
        let mut ahead: Option<Vec<f64>> = None;
        let mut last_sig = None;
        let mut predicted = 0;
        let mut closing = vec![0.0; n];
        // The last direction of the prediction rounds that descends (the
        // first round, without predicted springs, always does).
        let mut last_descent: Option<Vec<f64>> = None;
        'shift: for _ in 0..40 {
            for exact in [true, false] {
                let (mut trip, sig) =
                    e.hessian_ahead(&u, exact, ahead.as_deref(), 0.0, Some(&mut closing));
                trip.extend((0..n).map(|k| (k, k, lambda[k / 2])));
                // Every 2x2 diagonal block complete, so the pattern does not
                // depend on which terms are active.
                trip.extend((0..n / 2).map(|k| (2 * k + 1, 2 * k, 0.0)));
                if fac.factor(n, &trip).is_ok() {
                    let mut rhs: Vec<f64> = g.iter().zip(&closing).map(|(v, c)| -(v + c)).collect();
                    fac.solve_factored(&mut rhs);
                    if !exact {
                        out.gauss_newton_steps += 1;
                    }
                    let mv = max_move(&rhs);
                    if dot(&g, &rhs) < 0.0 {
                        last_descent = Some(rhs.clone());
                    }
                    d = rhs;
                    solved = true;
                    if mv > s.step_cap {
                        out.capped_steps += 1;
                        for (l, v) in lambda.iter_mut().zip(d.chunks_exact(2)) {
                            let m = v[0].hypot(v[1]);
                            if m > s.step_cap {
                                *l *= 4.0 * m / s.step_cap;
                            }
                        }
                        continue 'shift;
                    }
                    if last_sig != Some(sig) && predicted < PREDICTIONS_PER_STEP {
                        last_sig = Some(sig);
                        predicted += 1;
                        out.predictions += 1;
                        ahead = Some(d.clone());
                        continue 'shift;
                    }
                    break 'shift;
                }
            }
            // Neither factorised: more shift.
            lambda.iter_mut().for_each(|l| *l *= 100.0);
        }
        if !solved {
            out.failure = Some("neither the Hessian nor the Gauss-Newton matrix factorised".into());
            out.status = Status::NumericalFailure;
            out.iterations = it;
            break;
        }
        // `fac` holds the factor `A` of this `d = -A^{-1} g` unless d is replaced.
        let mut have_factor = fac.factored;
        let mut slope = dot(&g, &d);
        if slope >= 0.0 || slope.is_nan() {
            // Not a descent direction: round-off at a zero mode, or the
            // gradient of predicted springs outweighing the true one. Once,
            // steepest descent; when it recurs, the prediction is cycling and
            // steepest descent (steps of |g| / k) would crawl for the rest of
            // the iterations (measured: 4e-10 r per step at a residual of
            // 2e-2 m g, a 1000-disk bed), so the last descending prediction
            // round is taken instead.
            non_descent_run += 1;
            match last_descent.take() {
                Some(v) if non_descent_run > 2 => d = v,
                _ => d = g.iter().map(|v| -v / e.k).collect(),
            }
            slope = dot(&g, &d);
            have_factor = false;
        } else {
            non_descent_run = 0;
        }
        let mv = max_move(&d);
        // `d = -scale A^{-1} g`.
        let mut scale = 1.0;
        if mv > s.step_cap {
            scale = s.step_cap / mv;
            d.iter_mut().for_each(|v| *v *= scale);
            slope *= scale;
        }
        // Line search. Armijo on the difference-form energy change; near the
        // optimum that change is below round-off even in difference form, so a
        // step that also shrinks the slope and the residual is taken as well
        // (the directional derivative, not the energy alone, decides there).
        // Only there: a step that raises the energy by more than round-off
        // can carry a disk over a barrier into another minimum (measured: a
        // squeezed disk thrown 0.1 r off both its supports from a start
        // 1e-3 r from the minimum, with the max residual still falling).
        let res0 = out.residual;
        let mut t = 1.0;
        let mut accepted = false;
        let mut bend: Option<Vec<f64>> = None;
        let mut du = vec![0.0; n];
        for _ in 0..30 {
            match &bend {
                Some(c) => du
                    .iter_mut()
                    .zip(d.iter().zip(c))
                    .for_each(|(x, (a, b))| *x = t * a + t * t * b),
                None => du.iter_mut().zip(&d).for_each(|(x, a)| *x = t * a),
            }
            let (de, de_roundoff) = e.delta_and_roundoff(&u, &du);
            let trial: Vec<f64> = u.iter().zip(&du).map(|(a, b)| a + b).collect();
            e.gradient(&trial, &mut g1);
            let slope1 = dot(&g1, &d);
            let armijo = de <= 1e-4 * t * slope;
            let flat = (de <= de_roundoff || max_move(&du) <= FLAT_MOVE * rmin)
                && slope1.abs() <= 0.5 * slope.abs()
                && e.residual(&g1) < res0;
            if armijo || flat {
                if t == 1.0 {
                    lambda
                        .iter_mut()
                        .for_each(|l| *l = (LAMBDA_DOWN * *l).max(lambda_min));
                }
                u = trial;
                std::mem::swap(&mut g, &mut g1);
                accepted = true;
                break;
            }
            if t == 1.0 && bend.is_none() && have_factor {
                // Second-order correction: A d = -scale g, so the remainder
                // of the quadratic model at u + d is g1 - (1 - scale) g.
                let mut c: Vec<f64> = g1
                    .iter()
                    .zip(&g)
                    .map(|(a, b)| -(a - (1.0 - scale) * b))
                    .collect();
                fac.solve_factored(&mut c);
                let mc = max_move(&c);
                if mc.is_finite() {
                    if mc > s.step_cap {
                        let f = s.step_cap / mc;
                        c.iter_mut().for_each(|v| *v *= f);
                    }
                    out.corrections += 1;
                    bend = Some(c);
                    continue;
                }
            }
            out.backtracks += 1;
            // Safeguarded secant on the slope: the minimiser along d lies
            // where the directional derivative crosses zero.
            let ts = if slope1 > slope {
                t * slope / (slope - slope1)
            } else {
                0.5 * t
            };
            t = ts.clamp(0.1 * t, 0.5 * t);
        }
        if !accepted {
            lambda.iter_mut().for_each(|l| *l *= 10.0);
        }
        if !accepted && lambda.iter().any(|&l| l > 1e6 * e.k) {
            out.failure = Some(format!("line search stalled at iteration {it}"));
            out.status = Status::NumericalFailure;
            out.iterations = it;
            break;
        }
    }
    out.final_shift_over_k = lambda.iter().copied().fold(0.0, f64::max) / e.k;
    out.symbolic_analyses = fac.analyses;
    out.factorisations = fac.numeric;
    out.u = u;
    out
}

/// Minimises `e` from `u0` with damped, regularised Newton steps (the
/// bonded model's route: one shift for the whole bed, straight line search).
pub fn minimise(e: &Energy, u0: Vec<f64>, s: &NewtonSettings) -> NewtonOutcome {
    let n = u0.len();
    let mut u = u0;
    let mut g = vec![0.0; n];
    let mut g1 = vec![0.0; n];
    let mut fac = Factoriser::default();
    let mut out = NewtonOutcome {
        u: Vec::new(),
        status: Status::MaxIterations,
        iterations: 0,
        residual: f64::INFINITY,
        symbolic_analyses: 0,
        factorisations: 0,
        gauss_newton_steps: 0,
        capped_steps: 0,
        backtracks: 0,
        failure: None,
        final_shift_over_k: 0.0,
        predictions: 0,
        corrections: 0,
    };
    e.gradient(&u, &mut g);
    let lambda_min = s.reg * e.k;
    let mut lambda = lambda_min;
    let rmin = e.r.iter().copied().fold(f64::INFINITY, f64::min);
    for it in 0..=s.max_iter {
        if max_move(&u) > 1e-4 * rmin {
            e.fold(&mut u);
        }
        out.residual = e.residual(&g);
        if out.residual <= s.tol {
            out.status = Status::Converged;
            out.iterations = it;
            break;
        }
        if it == s.max_iter {
            out.iterations = it;
            break;
        }
        // Newton direction: exact Hessian if it is positive definite, else
        // Gauss-Newton; Levenberg-Marquardt shift raised until no disk moves
        // more than the cap. A larger shift only shortens the soft
        // directions (free or sliding disks, step ~ force / shift), stiff
        // ones keep their Newton step: capping by scaling the whole step
        // instead throttles the bed by its softest disk.
        //
        // Active set: the springs compressed now plus those the step itself
        // would close (linearised), iterated until the set assumed is the
        // set predicted. A Newton model without the contacts about to form
        // overshoots into them: a stage-1 bed starts with every contact at
        // exactly zero overlap.
        let mut d: Vec<f64> = Vec::new();
        let mut solved = false;
        let mut ahead: Option<Vec<f64>> = None;
        let mut last_sig = None;
        'shift: for _ in 0..40 {
            for exact in [true, false] {
                let (mut trip, sig) = e.hessian_ahead(&u, exact, ahead.as_deref(), 0.0, None);
                trip.extend((0..n).map(|k| (k, k, lambda)));
                let mut rhs: Vec<f64> = g.iter().map(|v| -v).collect();
                if fac.solve(n, &trip, &mut rhs).is_ok() {
                    if !exact {
                        out.gauss_newton_steps += 1;
                    }
                    let mv = max_move(&rhs);
                    d = rhs;
                    solved = true;
                    if mv > s.step_cap {
                        out.capped_steps += 1;
                        lambda *= 4.0 * mv / s.step_cap;
                        continue 'shift;
                    }
                    if last_sig != Some(sig) && out.predictions < 8 * (it + 1) {
                        last_sig = Some(sig);
                        out.predictions += 1;
                        ahead = Some(d.clone());
                        continue 'shift;
                    }
                    break 'shift;
                }
            }
            // Neither factorised: more shift.
            lambda *= 100.0;
        }
        if !solved {
            out.failure = Some("neither the Hessian nor the Gauss-Newton matrix factorised".into());
            out.status = Status::NumericalFailure;
            out.iterations = it;
            break;
        }
        let mut slope = dot(&g, &d);
        if slope >= 0.0 || slope.is_nan() {
            // Not a descent direction (round-off at a zero mode): steepest descent.
            d = g.iter().map(|v| -v / e.k).collect();
            slope = dot(&g, &d);
        }
        let mv = max_move(&d);
        if mv > s.step_cap {
            let f = s.step_cap / mv;
            d.iter_mut().for_each(|v| *v *= f);
            slope *= f;
        }
        // Line search. Armijo on the difference-form energy change; near the
        // optimum that change is below round-off even in difference form, so a
        // step that also shrinks the slope and the residual is taken as well.
        let mut t = 1.0;
        let mut accepted = false;
        let res0 = out.residual;
        for _ in 0..30 {
            let du: Vec<f64> = d.iter().map(|v| t * v).collect();
            let de = e.delta(&u, &du);
            let trial: Vec<f64> = u.iter().zip(&du).map(|(a, b)| a + b).collect();
            e.gradient(&trial, &mut g1);
            let slope1 = dot(&g1, &d);
            let armijo = de <= 1e-4 * t * slope;
            let flat = slope1.abs() <= 0.5 * slope.abs() && e.residual(&g1) < res0;
            if armijo || flat {
                if t == 1.0 {
                    lambda = (0.1 * lambda).max(lambda_min);
                }
                u = trial;
                std::mem::swap(&mut g, &mut g1);
                accepted = true;
                break;
            }
            out.backtracks += 1;
            // Safeguarded secant on the slope: the minimiser along d lies
            // where the directional derivative crosses zero.
            let ts = if slope1 > slope {
                t * slope / (slope - slope1)
            } else {
                0.5 * t
            };
            t = ts.clamp(0.1 * t, 0.5 * t);
        }
        if !accepted {
            lambda *= 10.0;
        }
        if !accepted && lambda > 1e6 * e.k {
            out.failure = Some(format!("line search stalled at iteration {it}"));
            out.status = Status::NumericalFailure;
            out.iterations = it;
            break;
        }
    }
    out.final_shift_over_k = lambda / e.k;
    out.symbolic_analyses = fac.analyses;
    out.factorisations = fac.numeric;
    out.u = u;
    out
}

/// Inertia of a symmetric matrix around zero: how many eigenvalues lie
/// below `-tol` (negative curvature) and within `[-tol, tol]` (zero modes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Inertia {
    /// Eigenvalues `< -tol`.
    pub negative: usize,
    /// Eigenvalues in `[-tol, tol]`.
    pub zero: usize,
    /// How it was computed: `"dense-eigen"` or `"sparse-ldlt-shifted"`.
    pub method: &'static str,
}

/// Largest dimension for which [`inertia`] computes all eigenvalues densely.
pub const DENSE_INERTIA_MAX: usize = 1200;

/// Inertia of the matrix given by its lower-triangle triplets. Small
/// matrices: all eigenvalues (faer's dense self-adjoint solver). Larger ones:
/// Sylvester's law on two sparse `LDL^T` factorisations, of `A + tol I`
/// (negative pivots = eigenvalues below `-tol`) and `A - tol I` (below
/// `+tol`); the shifts keep the factorised matrices away from singular.
pub fn inertia(n: usize, trip: &[(usize, usize, f64)], tol: f64) -> Result<Inertia, String> {
    if n <= DENSE_INERTIA_MAX {
        let mut a = faer::Mat::<f64>::zeros(n, n);
        for &(r, c, v) in trip {
            a[(r, c)] += v;
            if r != c {
                a[(c, r)] += v;
            }
        }
        let ev = a
            .self_adjoint_eigenvalues(Side::Lower)
            .map_err(|e| format!("{e:?}"))?;
        return Ok(Inertia {
            negative: ev.iter().filter(|&&x| x < -tol).count(),
            zero: ev.iter().filter(|&&x| x.abs() <= tol).count(),
            method: "dense-eigen",
        });
    }
    let below = |shift: f64| -> Result<usize, String> {
        let mut t: Vec<Triplet<usize, usize, f64>> = trip
            .iter()
            .map(|&(r, c, v)| Triplet::new(r, c, v))
            .collect();
        t.extend((0..n).map(|k| Triplet::new(k, k, shift)));
        let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &t)
            .map_err(|e| format!("{e:?}"))?;
        negative_pivots(&a)
    };
    let neg = below(tol)?;
    let upto = below(-tol)?;
    Ok(Inertia {
        negative: neg,
        zero: upto.saturating_sub(neg),
        method: "sparse-ldlt-shifted",
    })
}

/// [`inertia`] of the Hessian `trip` written into `diag` (`hessian_negative`,
/// `hessian_zero`, `inertia_method`, or `inertia_error` when it could not
/// be computed), and returned.
pub fn record_inertia(
    diag: &mut serde_json::Map<String, serde_json::Value>,
    n: usize,
    trip: &[(usize, usize, f64)],
    tol: f64,
) -> Option<Inertia> {
    match inertia(n, trip, tol) {
        Ok(i) => {
            diag.insert("hessian_negative".into(), i.negative.into());
            diag.insert("hessian_zero".into(), i.zero.into());
            diag.insert("inertia_method".into(), i.method.into());
            Some(i)
        }
        Err(msg) => {
            diag.insert("inertia_error".into(), msg.into());
            None
        }
    }
}

/// Number of negative pivots of an unpivoted sparse `LDL^T` of `a` (lower triangle).
fn negative_pivots(a: &SparseColMat<usize, f64>) -> Result<usize, String> {
    use faer::Par;
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
    use faer::sparse::linalg::cholesky::{
        CholeskySymbolicParams, SymbolicCholeskyRaw, SymmetricOrdering,
        factorize_symbolic_cholesky, supernodal::SupernodalLdltRef,
    };
    let n = a.nrows();
    let sym = factorize_symbolic_cholesky(
        a.symbolic(),
        Side::Lower,
        SymmetricOrdering::Amd,
        CholeskySymbolicParams::default(),
    )
    .map_err(|e| format!("{e:?}"))?;
    let mut l = vec![0.0f64; sym.len_val()];
    let par = Par::Seq;
    let mut mem =
        MemBuffer::new(sym.factorize_numeric_ldlt_scratch::<f64>(par, Default::default()));
    sym.factorize_numeric_ldlt(
        &mut l,
        a.as_ref(),
        Side::Lower,
        LdltRegularization::default(),
        par,
        MemStack::new(&mut mem),
        Default::default(),
    )
    .map_err(|e| format!("{e:?}"))?;
    let mut d = Vec::with_capacity(n);
    match sym.raw() {
        SymbolicCholeskyRaw::Simplicial(s) => {
            let (cp, ri) = (s.col_ptr(), s.row_idx());
            for j in 0..n {
                for k in cp[j]..cp[j + 1] {
                    if ri[k] == j {
                        d.push(l[k]);
                    }
                }
            }
        }
        SymbolicCholeskyRaw::Supernodal(s) => {
            let f = SupernodalLdltRef::new(s, &l);
            for k in 0..s.n_supernodes() {
                let node = f.supernode(k);
                let v = node.val();
                for c in 0..v.ncols() {
                    d.push(v[(c, c)]);
                }
            }
        }
    }
    if d.len() != n || d.iter().any(|x| !x.is_finite()) {
        return Err("LDL^T pivots are not all finite".into());
    }
    Ok(d.iter().filter(|&&x| x < 0.0).count())
}
