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

use faer::prelude::*;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use faer::{MatMut, Side};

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
}

/// Sparse `LL^T` with the symbolic analysis kept while the pattern repeats.
#[derive(Default)]
pub struct Factoriser {
    last: Option<(Vec<usize>, Vec<usize>, SymbolicLlt<usize>)>,
    /// Symbolic analyses done.
    pub analyses: usize,
    /// Numeric factorisations tried.
    pub numeric: usize,
}

impl Factoriser {
    /// Factorises the symmetric matrix given by its lower-triangle triplets
    /// and solves `A x = rhs` in place. `Err` if it is not positive definite.
    pub fn solve(
        &mut self,
        n: usize,
        trip: &[(usize, usize, f64)],
        rhs: &mut [f64],
    ) -> Result<(), String> {
        let t: Vec<Triplet<usize, usize, f64>> = trip
            .iter()
            .map(|&(r, c, v)| Triplet::new(r, c, v))
            .collect();
        let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &t)
            .map_err(|e| format!("{e:?}"))?;
        let same = matches!(&self.last, Some((cp, ri, _))
            if cp.as_slice() == a.symbolic().col_ptr() && ri.as_slice() == a.symbolic().row_idx());
        if !same {
            let sym =
                SymbolicLlt::try_new(a.symbolic(), Side::Lower).map_err(|e| format!("{e:?}"))?;
            self.last = Some((
                a.symbolic().col_ptr().to_vec(),
                a.symbolic().row_idx().to_vec(),
                sym,
            ));
            self.analyses += 1;
        }
        let sym = self.last.as_ref().map(|l| l.2.clone()).unwrap();
        self.numeric += 1;
        let llt = Llt::try_new_with_symbolic(sym, a.as_ref(), Side::Lower)
            .map_err(|e| format!("{e:?}"))?;
        llt.solve_in_place(MatMut::from_column_major_slice_mut(rhs, n, 1));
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

/// Minimises `e` from `u0` with damped, regularised Newton steps.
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
                let (mut trip, sig) = e.hessian_ahead(&u, exact, ahead.as_deref(), 0.0);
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
