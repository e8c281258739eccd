//! The reduced balance system `K = B D H^-1 D^T B^T` (a stiffness matrix,
//! 3 x 3 blocks per disk) on a fixed pattern: symbolic analysis once per
//! contact network, numeric factorisations reused by ADMM and every
//! active-set round of the polish.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::{Argsort, Pair, SparseColMat, SymbolicSparseColMat};
use faer::{Conj, MatMut, Par, Side};

use super::network::Operator;

/// How a contact takes part in the reduced system.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Class {
    /// Normal and tangential springs both active (inside the cone).
    Stick,
    /// On the cone boundary: `f_t = s mu f_n` with `s = +-1`.
    Slide(f64),
    /// No force.
    Open,
}

/// A factorisable reduced system: assemble for a class set, then solve.
pub(crate) trait Reduced {
    /// Assembles the system of `classes` (plus a relative diagonal shift) and factors it.
    fn factor_classes(
        &mut self,
        op: &Operator,
        classes: &[Class],
        mu: f64,
        kappa: f64,
        rel_shift: f64,
    ) -> Result<(), String>;
    /// Solves with the last factorisation, in place.
    fn solve(&mut self, x: &mut [f64]);
}

impl Reduced for Stiffness {
    fn factor_classes(
        &mut self,
        op: &Operator,
        classes: &[Class],
        mu: f64,
        kappa: f64,
        rel_shift: f64,
    ) -> Result<(), String> {
        self.factor(op, classes, mu, kappa, rel_shift)
    }
    fn solve(&mut self, x: &mut [f64]) {
        self.solve_in_place(x)
    }
}

impl Reduced for Unsymmetric {
    fn factor_classes(
        &mut self,
        op: &Operator,
        classes: &[Class],
        mu: f64,
        kappa: f64,
        rel_shift: f64,
    ) -> Result<(), String> {
        self.factor(op, classes, mu, kappa, rel_shift)
    }
    fn solve(&mut self, x: &mut [f64]) {
        self.solve_in_place(x)
    }
}

/// Assembly pattern, symbolic factorisation and reusable numeric storage.
pub(crate) struct Stiffness {
    n: usize,
    pattern: SymbolicSparseColMat<usize>,
    argsort: Argsort<usize>,
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    factor_mem: MemBuffer,
    solve_mem: MemBuffer,
    vals: Vec<f64>,
    /// Diagonal shift of the last factorisation (removed by refinement).
    pub shift: f64,
    par: Par,
    /// Numeric factorisations done.
    pub factorisations: usize,
    /// Replace pivots below `1e-12` of the largest diagonal by `1e-8` of it
    /// (interior-point matrices lose definiteness along mechanisms near the
    /// solution; the iteration absorbs the perturbation).
    pub dynamic_regularization: bool,
}

impl Stiffness {
    /// Analyses the pattern of `op` (every contact, whatever its class, plus
    /// the diagonal, so classes can change without a new analysis).
    pub fn new(op: &Operator) -> Result<Self, String> {
        let n = 3 * op.n_disks;
        let pairs = pattern_pairs(op, true);
        let (pattern, argsort) = SymbolicSparseColMat::try_new_from_indices(n, n, &pairs)
            .map_err(|e| format!("stiffness pattern: {e:?}"))?;
        let symbolic = factorize_symbolic_cholesky(
            pattern.as_ref(),
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams {
                // faer's flop heuristic picks the simplicial variant below
                // ~1e4 disks, where it spends ~half of a 1e3-disk solve;
                // the 3 x 3 disk blocks make supernodes from the start.
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            },
        )
        .map_err(|e| format!("symbolic factorisation: {e:?}"))?;
        // Threads only pay off on large factors; on a shared 2-core machine
        // rayon's spinning costs more than it saves below that.
        let par = if n >= 150_000 {
            Par::rayon(0)
        } else {
            Par::Seq
        };
        let factor_mem =
            MemBuffer::new(symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()));
        let solve_mem = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, par));
        Ok(Stiffness {
            n,
            l_values: vec![0.0; symbolic.len_val()],
            pattern,
            argsort,
            symbolic,
            factor_mem,
            solve_mem,
            vals: Vec::with_capacity(pairs.len()),
            shift: 0.0,
            par,
            factorisations: 0,
            dynamic_regularization: false,
        })
    }

    /// Non-zeros of the factor.
    pub fn factor_nnz(&self) -> usize {
        self.l_values.len()
    }

    /// Assembles `sum_c [b_n b_t] M_c [b_n b_t]^T + shift I` for symmetric
    /// 2 x 2 contact blocks `M_c = [[m_nn, m_nt], [m_nt, m_tt]]` (given as
    /// `[m_nn, m_nt, m_tt]`) and factors it.
    pub fn factor_blocks(
        &mut self,
        op: &Operator,
        blocks: &[[f64; 3]],
        rel_shift: f64,
    ) -> Result<(), String> {
        let n = self.n;
        self.vals.clear();
        self.vals.resize(n, 0.0);
        let mut diag = vec![0.0; n];
        for (c, k) in blocks.iter().enumerate() {
            let (m, dof, bn, bt) = op.local(c);
            for a in 0..m {
                for b in 0..m {
                    if dof[a] >= dof[b] {
                        let v = k[0] * bn[a] * bn[b]
                            + k[1] * (bn[a] * bt[b] + bt[a] * bn[b])
                            + k[2] * bt[a] * bt[b];
                        self.vals.push(v);
                        if a == b {
                            diag[dof[a]] += v;
                        }
                    }
                }
            }
        }
        self.finish(&diag, rel_shift)
    }

    /// Sets the diagonal shift (a disk with no stiffness at all gets a unit
    /// pivot) and factors the assembled values.
    fn finish(&mut self, diag: &[f64], rel_shift: f64) -> Result<(), String> {
        let n = self.n;
        let dmax;
        (self.shift, dmax) = set_diagonal_shift(&mut self.vals[..n], diag, rel_shift);
        let a = SparseColMat::new_from_argsort(self.pattern.clone(), &self.argsort, &self.vals)
            .map_err(|e| format!("stiffness values: {e:?}"))?;
        let regularization = if self.dynamic_regularization {
            LltRegularization {
                dynamic_regularization_delta: 1e-8 * dmax,
                dynamic_regularization_epsilon: 1e-12 * dmax,
            }
        } else {
            LltRegularization::default()
        };
        self.symbolic
            .factorize_numeric_llt(
                &mut self.l_values,
                a.as_ref(),
                Side::Lower,
                regularization,
                self.par,
                MemStack::new(&mut self.factor_mem),
                Default::default(),
            )
            .map_err(|e| format!("numeric factorisation: {e:?}"))?;
        self.factorisations += 1;
        Ok(())
    }

    /// Assembles `K(classes) + shift I` in the pattern's order and factors it.
    /// `kappa = k_t / k_n`. The shift (relative `rel_shift` of the largest
    /// diagonal) keeps the factorisation defined where the classes leave
    /// zero-energy modes (a disk that can roll); refinement removes its effect.
    pub fn factor(
        &mut self,
        op: &Operator,
        classes: &[Class],
        mu: f64,
        kappa: f64,
        rel_shift: f64,
    ) -> Result<(), String> {
        // Per contact `[b_n b_t] M [b_n b_t]^T`: sticking `M = C`; sliding
        // the rank-one `d d^T / h` with `d = b_n + s mu b_t`, i.e.
        // `M = (1, s mu)^T (1, s mu) / h`; open nothing.
        let h = 1.0 + mu * mu / kappa;
        let blocks: Vec<[f64; 3]> = classes
            .iter()
            .map(|class| match *class {
                Class::Stick => [1.0, 0.0, kappa],
                Class::Slide(s) => [1.0 / h, s * mu / h, mu * mu / h],
                Class::Open => [0.0; 3],
            })
            .collect();
        self.factor_blocks(op, &blocks, rel_shift)
    }

    /// Solves `(K + shift I) x = rhs` in place with the last factorisation.
    pub fn solve_in_place(&mut self, x: &mut [f64]) {
        let llt = LltRef::new(&self.symbolic, &self.l_values);
        let n = self.n;
        llt.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(x, n, 1),
            self.par,
            MemStack::new(&mut self.solve_mem),
        );
    }
}

/// The non-associated reduced system of the re-linearisation steps: a
/// sliding contact's normal force follows its overlap exactly (no dilatancy)
/// and `f_t = s mu f_n`, so its block is `(b_n + s mu b_t) b_n^T`, which is
/// not symmetric. Sparse LU on the full pattern, symbolic analysis once.
pub(crate) struct Unsymmetric {
    n: usize,
    pattern: SymbolicSparseColMat<usize>,
    argsort: Argsort<usize>,
    symbolic: faer::sparse::linalg::solvers::SymbolicLu<usize>,
    lu: Option<faer::sparse::linalg::solvers::Lu<usize, f64>>,
    vals: Vec<f64>,
    /// Numeric factorisations done.
    pub factorisations: usize,
}

impl Unsymmetric {
    /// Analyses the full pattern of `op` plus the diagonal.
    pub fn new(op: &Operator) -> Result<Self, String> {
        let n = 3 * op.n_disks;
        let pairs = pattern_pairs(op, false);
        let (pattern, argsort) = SymbolicSparseColMat::try_new_from_indices(n, n, &pairs)
            .map_err(|e| format!("stiffness pattern: {e:?}"))?;
        let symbolic = faer::sparse::linalg::solvers::SymbolicLu::try_new(pattern.as_ref())
            .map_err(|e| format!("symbolic LU: {e:?}"))?;
        Ok(Unsymmetric {
            n,
            pattern,
            argsort,
            symbolic,
            lu: None,
            vals: Vec::with_capacity(pairs.len()),
            factorisations: 0,
        })
    }

    /// Assembles `M(classes) + shift I` and factors it.
    pub fn factor(
        &mut self,
        op: &Operator,
        classes: &[Class],
        mu: f64,
        kappa: f64,
        rel_shift: f64,
    ) -> Result<(), String> {
        let n = self.n;
        self.vals.clear();
        self.vals.resize(n, 0.0);
        let mut diag = vec![0.0f64; n];
        for (c, class) in classes.iter().enumerate() {
            let (m, dof, bn, bt) = op.local(c);
            for a in 0..m {
                for b in 0..m {
                    let v = match *class {
                        Class::Stick => bn[a] * bn[b] + kappa * bt[a] * bt[b],
                        Class::Slide(s) => (bn[a] + s * mu * bt[a]) * bn[b],
                        Class::Open => 0.0,
                    };
                    self.vals.push(v);
                    if a == b {
                        diag[dof[a]] += v.abs();
                    }
                }
            }
        }
        set_diagonal_shift(&mut self.vals[..n], &diag, rel_shift);
        let a = SparseColMat::new_from_argsort(self.pattern.clone(), &self.argsort, &self.vals)
            .map_err(|e| format!("stiffness values: {e:?}"))?;
        let lu = faer::sparse::linalg::solvers::Lu::try_new_with_symbolic(
            self.symbolic.clone(),
            a.as_ref(),
        )
        .map_err(|e| format!("numeric LU: {e:?}"))?;
        self.lu = Some(lu);
        self.factorisations += 1;
        Ok(())
    }

    /// Solves with the last factorisation.
    pub fn solve_in_place(&mut self, x: &mut [f64]) {
        use faer::linalg::solvers::SolveCore;
        let n = self.n;
        if let Some(lu) = &self.lu {
            lu.solve_in_place_with_conj(Conj::No, MatMut::from_column_major_slice_mut(x, n, 1));
        }
    }
}

/// The entries of the reduced matrix of `op`: the diagonal, then every
/// contact's dof pairs (the lower triangle only when `lower`), in the order
/// the value assemblies push them.
fn pattern_pairs(op: &Operator, lower: bool) -> Vec<Pair<usize, usize>> {
    let n = 3 * op.n_disks;
    let mut pairs: Vec<Pair<usize, usize>> = (0..n).map(|k| Pair::new(k, k)).collect();
    for c in 0..op.n_contacts() {
        let (m, dof, _, _) = op.local(c);
        for a in 0..m {
            for b in 0..m {
                if !lower || dof[a] >= dof[b] {
                    pairs.push(Pair::new(dof[a], dof[b]));
                }
            }
        }
    }
    pairs
}

/// Puts the diagonal shift into the diagonal slots `vals` (`rel_shift` of
/// the largest assembled diagonal `diag`; a dof with no stiffness at all
/// gets a unit-scale pivot). Returns the shift and that largest diagonal.
fn set_diagonal_shift(vals: &mut [f64], diag: &[f64], rel_shift: f64) -> (f64, f64) {
    let dmax = diag.iter().copied().fold(0.0, f64::max).max(1e-300);
    let shift = rel_shift * dmax;
    for (v, d) in vals.iter_mut().zip(diag) {
        *v = if *d > 0.0 { shift } else { dmax.max(1.0) };
    }
    (shift, dmax)
}
