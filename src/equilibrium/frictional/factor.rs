//! The reduced balance system `K = B D H^-1 D^T B^T` (a stiffness matrix,
//! 3 x 3 blocks per disk) on a fixed pattern: symbolic analysis once per
//! contact network, numeric factorisations reused by ADMM and every
//! active-set round of the polish.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::linalg::{SupernodalThreshold, amd};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Par, Side};

use super::network::{Operator, WALL};

/// How a contact takes part in the reduced system.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Class {
    /// Normal and tangential springs both active (inside the cone).
    Stick,
    /// On the cone boundary: `f_t = s mu f_n` with `s = +-1`.
    Slide(f64),
    /// No force.
    Open,
    /// An open contact that the increment would close: a normal spring
    /// without friction, for the polish only. Where a disk is free to roll
    /// (a row of light disks on the floor, pushed by a heavy one) a sticking
    /// spring locks the neighbours' rolling and carries hundreds of their
    /// weights, while without any spring the least-norm increment pushes one
    /// disk into the next; the frictionless spring lets the rolling disk
    /// move out of the way and carries (nearly) nothing. A guard that does
    /// carry load becomes a contact of its own class.
    Guard,
}

/// Contact blocks with a contact's springs where it holds and none where it
/// slips: both springs sticking, the normal one alone sliding or guarded,
/// none open. The non-associated solve's preconditioner and the weights of
/// the compatible increment.
pub(crate) fn slip_free_blocks(classes: &[Class], kappa: f64) -> Vec<[f64; 3]> {
    classes
        .iter()
        .map(|class| match *class {
            Class::Stick => [1.0, 0.0, kappa],
            Class::Slide(_) | Class::Guard => [1.0, 0.0, 0.0],
            Class::Open => [0.0; 3],
        })
        .collect()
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

/// Assembly pattern, symbolic factorisation and reusable numeric storage.
///
/// The fill-reducing order is applied once, to the pattern: the values are
/// assembled straight into the permuted lower triangle through a scatter
/// map, and the factorisation runs with the identity order, so no
/// factorisation re-sorts or re-permutes the matrix (measured: faer's
/// per-factorisation permutation and triplet sort were ~8 % of a solve).
pub(crate) struct Stiffness {
    n: usize,
    /// Permuted position of each dof.
    position: Vec<usize>,
    /// Lower triangle of the permuted matrix.
    pattern: SymbolicSparseColMat<usize>,
    /// Where each assembled entry (the diagonal, then the contacts' dof
    /// pairs in assembly order) goes in the pattern's values.
    scatter: Vec<usize>,
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    factor_mem: MemBuffer,
    /// The factor's supernodes, for the triangular solves.
    supernodes: Vec<Supernode>,
    /// Gathered off-diagonal entries of the right-hand side, per supernode.
    gathered: Vec<f64>,
    values: Vec<f64>,
    /// Diagonal added in the last assembly, per dof (original order).
    shift: Vec<f64>,
    /// The assembled diagonal before the shift (reused storage).
    diag: Vec<f64>,
    /// Right-hand side in permuted order.
    work: Vec<f64>,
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
    ///
    /// The fill-reducing order is computed on the disk graph and each disk's
    /// three dofs kept together (their 3 x 3 blocks are dense), and the
    /// permuted patterns are built block by block (measured at 1e3 disks:
    /// 5-7 ms with AMD on the scalar pattern and faer's triplet sorts,
    /// 2 ms so; 1.6 s and 0.5 s at 1e5).
    pub fn new(op: &Operator) -> Result<Self, String> {
        let nb = op.n_disks;
        let n = 3 * nb;
        let symbolic_params = CholeskySymbolicParams {
            // faer's flop heuristic picks the simplicial variant below
            // ~1e4 disks, where it spends ~half of a 1e3-disk solve;
            // the 3 x 3 disk blocks make supernodes from the start.
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        };
        // Approximate minimum degree on the disk graph: `block_inv[disk]`
        // is the disk's place in the order, `block_fwd` its inverse.
        let (adj_ptr, adj) = disk_graph(op);
        let graph = SymbolicSparseColMat::new_checked(nb, nb, adj_ptr, None, adj);
        let (adj_ptr, adj) = (graph.col_ptr(), graph.row_idx());
        let (mut block_fwd, mut block_inv) = (vec![0usize; nb], vec![0usize; nb]);
        if nb > 0 {
            let mut mem = MemBuffer::new(amd::order_scratch::<usize>(nb, adj.len()));
            amd::order(
                &mut block_fwd,
                &mut block_inv,
                graph.as_ref(),
                amd::Control::default(),
                MemStack::new(&mut mem),
            )
            .map_err(|e| format!("fill-reducing order: {e:?}"))?;
        }
        let position: Vec<usize> = (0..n).map(|d| 3 * block_inv[d / 3] + d % 3).collect();
        // Neighbours of each permuted block, in permuted numbering, sorted.
        let mut nbr_ptr = vec![0usize; nb + 1];
        let mut nbr = Vec::with_capacity(adj.len());
        for (b, &disk) in block_fwd.iter().enumerate() {
            let start = nbr.len();
            nbr.extend(
                adj[adj_ptr[disk]..adj_ptr[disk + 1]]
                    .iter()
                    .map(|&k| block_inv[k]),
            );
            nbr[start..].sort_unstable();
            nbr_ptr[b + 1] = nbr.len();
        }
        // Lower triangle (column 3B+q: rows 3B+q..3B+2, then the blocks
        // below) and upper triangle (the blocks above, then 3B..=3B+q).
        let (mut lo_ptr, mut lo_idx) = (Vec::with_capacity(n + 1), Vec::new());
        let (mut up_ptr, mut up_idx) = (Vec::with_capacity(n + 1), Vec::new());
        lo_ptr.push(0);
        up_ptr.push(0);
        for b in 0..nb {
            let around = &nbr[nbr_ptr[b]..nbr_ptr[b + 1]];
            let split = around.partition_point(|&k| k < b);
            for q in 0..3 {
                lo_idx.extend(3 * b + q..3 * b + 3);
                for &k in &around[split..] {
                    lo_idx.extend(3 * k..3 * k + 3);
                }
                lo_ptr.push(lo_idx.len());
                for &k in &around[..split] {
                    up_idx.extend(3 * k..3 * k + 3);
                }
                up_idx.extend(3 * b..=3 * b + q);
                up_ptr.push(up_idx.len());
            }
        }
        // Where each assembled entry goes: the diagonal first (each lower
        // column starts at it), then every contact's local pairs `b <= a`
        // in the order `factor_blocks` adds them.
        let mut scatter: Vec<usize> = position.iter().map(|&p| lo_ptr[p]).collect();
        for c in 0..op.n_contacts() {
            let (m, dof, _, _) = op.local(c);
            for a in 0..m {
                for b in 0..=a {
                    let (pa, pb) = (position[dof[a]], position[dof[b]]);
                    let (row, col) = (pa.max(pb), pa.min(pb));
                    let rows = &lo_idx[lo_ptr[col]..lo_ptr[col + 1]];
                    scatter.push(
                        lo_ptr[col] + rows.binary_search(&row).expect("entry in its own pattern"),
                    );
                }
            }
        }
        let nnz = lo_idx.len();
        let pattern = SymbolicSparseColMat::new_checked(n, n, lo_ptr, None, lo_idx);
        // With the identity order faer's analysis reads the upper triangle
        // whatever side it is told (the numeric factorisation takes the lower).
        let upper = SymbolicSparseColMat::new_checked(n, n, up_ptr, None, up_idx);
        let symbolic = factorize_symbolic_cholesky(
            upper.as_ref(),
            Side::Upper,
            SymmetricOrdering::Identity,
            symbolic_params,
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
        let supernodes = match symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(sym) => (0..sym.n_supernodes())
                .map(|k| {
                    let sn = sym.supernode(k);
                    let ncols = sym.supernode_end()[k] - sym.supernode_begin()[k];
                    Supernode {
                        start: sn.start(),
                        ncols,
                        below: sn.pattern().len(),
                        rows: sym.col_ptr_for_row_idx()[k],
                        values: sym.col_ptr_for_val()[k],
                    }
                })
                .collect::<Vec<_>>(),
            SymbolicCholeskyRaw::Simplicial(_) => {
                return Err("symbolic factorisation: not supernodal".into());
            }
        };
        let gathered = vec![0.0; supernodes.iter().map(|s| s.below).max().unwrap_or(0)];
        Ok(Stiffness {
            n,
            position,
            l_values: vec![0.0; symbolic.len_val()],
            values: vec![0.0; nnz],
            pattern,
            scatter,
            symbolic,
            factor_mem,
            supernodes,
            gathered,
            shift: vec![0.0; n],
            diag: vec![0.0; n],
            work: vec![0.0; n],
            par,
            factorisations: 0,
            dynamic_regularization: false,
        })
    }

    /// The diagonal added in the last assembly, per dof: the shift, or a
    /// unit-scale pivot where the dof has no stiffness.
    pub fn diagonal_shift(&self) -> &[f64] {
        &self.shift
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
        self.values.iter_mut().for_each(|v| *v = 0.0);
        let mut diag = std::mem::take(&mut self.diag);
        diag.iter_mut().for_each(|v| *v = 0.0);
        // The diagonal's entries come first in the scatter order (the shift).
        let mut k = self.n;
        for (c, m_c) in blocks.iter().enumerate() {
            let (m, dof, bn, bt) = op.local(c);
            let len = m * (m + 1) / 2;
            let scatter = &self.scatter[k..k + len];
            k += len;
            if *m_c == [0.0; 3] {
                continue;
            }
            let mut e = 0;
            for a in 0..m {
                // Row a of [b_n b_t] M: entry (a, b) is its product with (b_n, b_t)_b.
                let ua = m_c[0] * bn[a] + m_c[1] * bt[a];
                let wa = m_c[1] * bn[a] + m_c[2] * bt[a];
                for b in 0..=a {
                    let v = ua * bn[b] + wa * bt[b];
                    self.values[scatter[e]] += v;
                    e += 1;
                    if a == b {
                        diag[dof[a]] += v;
                    }
                }
            }
        }
        let out = self.finish(&diag, rel_shift);
        self.diag = diag;
        out
    }

    /// Sets the diagonal shift (a disk with no stiffness at all gets a unit
    /// pivot) and factors the assembled values.
    fn finish(&mut self, diag: &[f64], rel_shift: f64) -> Result<(), String> {
        let dmax = diag.iter().copied().fold(0.0, f64::max).max(1e-300);
        let shift = rel_shift * dmax;
        for (k, d) in diag.iter().enumerate() {
            self.shift[k] = if *d > 0.0 { shift } else { dmax.max(1.0) };
            self.values[self.scatter[k]] += self.shift[k];
        }
        let a = SparseColMatRef::new(self.pattern.as_ref(), &self.values);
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
                a,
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
                Class::Guard => [1.0, 0.0, 0.0],
                Class::Open => [0.0; 3],
            })
            .collect();
        self.factor_blocks(op, &blocks, rel_shift)
    }

    /// Solves `(K + shift I) x = rhs` in place with the last factorisation.
    ///
    /// The two triangular solves run over the supernodes here: faer's
    /// (`LltRef::solve_in_place_with_conj`) calls its dense triangular
    /// solve and matrix product per supernode, and on the ~400 supernodes of
    /// ~7 columns of a 1e3-disk factor that overhead made a solve cost a
    /// fifth of a factorisation.
    pub fn solve_in_place(&mut self, x: &mut [f64]) {
        for (v, &p) in x.iter().zip(&self.position) {
            self.work[p] = *v;
        }
        let SymbolicCholeskyRaw::Supernodal(sym) = self.symbolic.raw() else {
            unreachable!("built supernodal");
        };
        let (row_idx, l, w) = (sym.row_idx(), &self.l_values, &mut self.work);
        // L y = b, column by column: each supernode's dense part is
        // column-major with its diagonal block on top.
        for sn in &self.supernodes {
            let (c, p) = (sn.ncols, sn.below);
            let ld = c + p;
            let rows = &row_idx[sn.rows..sn.rows + p];
            let tmp = &mut self.gathered[..p];
            tmp.iter_mut().for_each(|t| *t = 0.0);
            let x = &mut w[sn.start..sn.start + c];
            for j in 0..c {
                let col = &l[sn.values + j * ld..sn.values + (j + 1) * ld];
                let xj = x[j] / col[j];
                x[j] = xj;
                for (xi, li) in x[j + 1..].iter_mut().zip(&col[j + 1..c]) {
                    *xi -= li * xj;
                }
                for (t, li) in tmp.iter_mut().zip(&col[c..]) {
                    *t += li * xj;
                }
            }
            for (&r, t) in rows.iter().zip(tmp.iter()) {
                w[r] -= t;
            }
        }
        // L^T x = y, supernodes in reverse.
        for sn in self.supernodes.iter().rev() {
            let (c, p) = (sn.ncols, sn.below);
            let ld = c + p;
            let rows = &row_idx[sn.rows..sn.rows + p];
            let tmp = &mut self.gathered[..p];
            for (t, &r) in tmp.iter_mut().zip(rows) {
                *t = w[r];
            }
            let x = &mut w[sn.start..sn.start + c];
            for j in (0..c).rev() {
                let col = &l[sn.values + j * ld..sn.values + (j + 1) * ld];
                let mut acc = x[j];
                for (xi, li) in x[j + 1..].iter().zip(&col[j + 1..c]) {
                    acc -= li * xi;
                }
                x[j] = (acc - dot(tmp, &col[c..])) / col[j];
            }
        }
        for (v, &p) in x.iter_mut().zip(&self.position) {
            *v = self.work[p];
        }
    }
}

/// `a . b` with four partial sums (vectorised; the rows below a
/// supernode's diagonal block are ~20-30 long).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut acc = [0.0; 4];
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// One supernode of the factor: its first column and column count, the
/// number of rows below its diagonal block, and where its row indices and
/// values start in the factor's storage.
struct Supernode {
    start: usize,
    ncols: usize,
    below: usize,
    rows: usize,
    values: usize,
}

/// The non-associated reduced system of the re-linearisation steps: a
/// sliding contact's normal force follows its overlap exactly (no dilatancy)
/// and `f_t = s mu f_n`, so its block is `(b_n + s mu b_t) b_n^T`, which is
/// not symmetric. Solved by restarted GMRES preconditioned with the
/// Cholesky factor of the same system without the `s mu b_t b_n^T` coupling
/// (sliding contacts as normal springs only), on the stiffness's own
/// storage: a sparse LU of the full pattern raised the peak memory of a
/// 1e4-disk solve from 58 MB to 254-291 MB, for a solve needed only near
/// the end.
pub(crate) struct NonAssociated<'a> {
    stiff: &'a mut Stiffness,
    op: &'a Operator,
    /// The geometric term, subtracted from the system (empty: none).
    geometric: &'a [[f64; 2]],
    classes: Vec<Class>,
    mu: f64,
    kappa: f64,
    /// Per-contact work vector: `g = B^T x`, then the force change `w`.
    g: Vec<f64>,
    /// GMRES iterations done (for the log).
    pub iterations: usize,
    /// Solves that ended at the restart cap short of their tolerance, or
    /// stopped short of it when their rate could not reach it.
    pub capped: usize,
}

/// Why a non-associated system stops after its first solve that ends at
/// the restart cap (or stops short of it, its rate too slow): it then
/// returns zero (the polish's refinement stops) and refuses to factorise
/// again (the polish fails). Measured: none of
/// the tries that converged (3000 and 1e4 disks, 6 of 13) had such a
/// solve, and on the 1e5 bed every try failed after 466-2800 GMRES
/// iterations.
pub(crate) const GAVE_UP: &str = "GMRES reached its restart cap";

/// Krylov dimension before a restart (100 saved ~10 % of the iterations at
/// 3000 disks for 2.5 times the basis), and restarts per solve.
const GMRES_DIM: usize = 40;
const GMRES_RESTARTS: usize = 5;
/// Relative residual at which a GMRES solve stops (the polish refines).
const GMRES_TOL: f64 = 1e-10;

impl<'a> NonAssociated<'a> {
    /// The system of `op` (the one every later `factor_classes` is given),
    /// preconditioned on `stiff`'s storage.
    pub fn new(stiff: &'a mut Stiffness, op: &'a Operator, geometric: &'a [[f64; 2]]) -> Self {
        NonAssociated {
            stiff,
            op,
            geometric,
            classes: Vec::new(),
            mu: 0.0,
            kappa: 0.0,
            g: vec![0.0; 2 * op.n_contacts()],
            iterations: 0,
            capped: 0,
        }
    }

    /// `out = M x` plus the preconditioner's diagonal shift: per contact
    /// `w = (g_n, kappa g_t)` sticking, `(g_n, s mu g_n)` sliding.
    fn apply(&mut self, x: &[f64], out: &mut [f64]) {
        self.op.apply_t(x, &mut self.g);
        for (c, class) in self.classes.iter().enumerate() {
            let (gn, gt) = (self.g[2 * c], self.g[2 * c + 1]);
            let (wn, wt) = match *class {
                Class::Stick => (gn, self.kappa * gt),
                Class::Slide(s) => (gn, s * self.mu * gn),
                Class::Guard => (gn, 0.0),
                Class::Open => (0.0, 0.0),
            };
            self.g[2 * c] = wn;
            self.g[2 * c + 1] = wt;
        }
        self.op.apply(&self.g, out);
        for ((o, d), v) in out.iter_mut().zip(self.stiff.diagonal_shift()).zip(x) {
            *o += d * v;
        }
        super::problem::add_geometric(self.op, self.geometric, x, -1.0, out);
    }
}

impl Reduced for NonAssociated<'_> {
    fn factor_classes(
        &mut self,
        op: &Operator,
        classes: &[Class],
        mu: f64,
        kappa: f64,
        rel_shift: f64,
    ) -> Result<(), String> {
        debug_assert!(std::ptr::eq(op, self.op), "one operator per system");
        if self.capped > 0 {
            return Err(GAVE_UP.into());
        }
        self.classes.clear();
        self.classes.extend_from_slice(classes);
        (self.mu, self.kappa) = (mu, kappa);
        // Measured at 3000 disks: 4x fewer GMRES iterations than with the
        // associated (rank-one cone face) block for sliding contacts.
        let precond = slip_free_blocks(classes, kappa);
        self.stiff.factor_blocks(op, &precond, rel_shift)
    }

    fn solve(&mut self, x: &mut [f64]) {
        let n = x.len();
        let b = x.to_vec();
        let bnorm = b.iter().map(|v| v * v).sum::<f64>().sqrt();
        x.iter_mut().for_each(|v| *v = 0.0);
        if bnorm == 0.0 || self.capped > 0 {
            return;
        }
        let mut r = b.clone();
        let mut w = vec![0.0; n];
        let mut z = vec![0.0; n];
        let mut last = bnorm;
        for cycle in 0..GMRES_RESTARTS {
            let beta = r.iter().map(|v| v * v).sum::<f64>().sqrt();
            if beta <= GMRES_TOL * bnorm {
                return;
            }
            // A solve whose rate per restart would not reach the tolerance
            // within the restarts left stops now, as it would at the cap:
            // measured on the default 1e4-disk bed, the try with 922 sliding
            // contacts had cut its residual to 0.23 in the first restart and
            // to 0.04 by the fifth. On it and the 3000-disk bed every solve
            // that cut its residual less than 100 times in a restart was in
            // a try that failed.
            if cycle > 0 {
                let rate = beta / last;
                let needed = if rate < 1.0 {
                    (GMRES_TOL * bnorm / beta).ln() / rate.ln()
                } else {
                    f64::INFINITY
                };
                if needed > 2.0 * (GMRES_RESTARTS - cycle) as f64 {
                    self.capped += 1;
                    return;
                }
            }
            last = beta;
            // Arnoldi on M P^-1 (right preconditioning), Givens rotations
            // on the Hessenberg columns as they come.
            let mut basis: Vec<Vec<f64>> = vec![r.iter().map(|v| v / beta).collect()];
            let mut h: Vec<Vec<f64>> = Vec::new();
            let (mut cs, mut sn): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
            let mut g = vec![beta];
            for j in 0..GMRES_DIM {
                z.copy_from_slice(&basis[j]);
                self.stiff.solve_in_place(&mut z);
                self.apply(&z, &mut w);
                self.iterations += 1;
                let mut col = vec![0.0; j + 2];
                for (i, v) in basis.iter().enumerate() {
                    let hij = v.iter().zip(&w).map(|(a, b)| a * b).sum::<f64>();
                    col[i] = hij;
                    for (wk, vk) in w.iter_mut().zip(v) {
                        *wk -= hij * vk;
                    }
                }
                let wn = w.iter().map(|v| v * v).sum::<f64>().sqrt();
                col[j + 1] = wn;
                for i in 0..j {
                    let (a, bb) = (col[i], col[i + 1]);
                    col[i] = cs[i] * a + sn[i] * bb;
                    col[i + 1] = -sn[i] * a + cs[i] * bb;
                }
                let rho = col[j].hypot(col[j + 1]);
                let (c, s) = if rho == 0.0 {
                    (1.0, 0.0)
                } else {
                    (col[j] / rho, col[j + 1] / rho)
                };
                col[j] = rho;
                col[j + 1] = 0.0;
                cs.push(c);
                sn.push(s);
                g.push(-s * g[j]);
                g[j] *= c;
                h.push(col);
                let done = g[j + 1].abs() <= GMRES_TOL * bnorm || wn == 0.0;
                if !done {
                    basis.push(w.iter().map(|v| v / wn).collect());
                }
                if done || j + 1 == GMRES_DIM {
                    // y = H^-1 g, x += P^-1 V y.
                    let k = j + 1;
                    let mut y = vec![0.0; k];
                    for i in (0..k).rev() {
                        let mut acc = g[i];
                        for l in i + 1..k {
                            acc -= h[l][i] * y[l];
                        }
                        y[i] = if h[i][i] != 0.0 { acc / h[i][i] } else { 0.0 };
                    }
                    z.iter_mut().for_each(|v| *v = 0.0);
                    for (yi, v) in y.iter().zip(&basis) {
                        for (zk, vk) in z.iter_mut().zip(v) {
                            *zk += yi * vk;
                        }
                    }
                    self.stiff.solve_in_place(&mut z);
                    for (xk, zk) in x.iter_mut().zip(&z) {
                        *xk += zk;
                    }
                    if done {
                        return;
                    }
                    break;
                }
            }
            // True residual for the restart.
            self.apply(x, &mut w);
            for ((rk, bk), wk) in r.iter_mut().zip(&b).zip(&w) {
                *rk = bk - wk;
            }
        }
        if r.iter().map(|v| v * v).sum::<f64>().sqrt() > GMRES_TOL * bnorm {
            self.capped += 1;
        }
    }
}

/// The disk graph of `op` (disks sharing a contact) as sorted columns of a
/// symmetric pattern without its diagonal: column pointers and rows.
fn disk_graph(op: &Operator) -> (Vec<usize>, Vec<usize>) {
    let nb = op.n_disks;
    let mut count = vec![0usize; nb + 1];
    for (&i, &j) in op.i.iter().zip(&op.j) {
        if j != WALL {
            count[i + 1] += 1;
            count[j + 1] += 1;
        }
    }
    for k in 0..nb {
        count[k + 1] += count[k];
    }
    let mut fill = count.clone();
    let mut idx = vec![0usize; count[nb]];
    for (&i, &j) in op.i.iter().zip(&op.j) {
        if j != WALL {
            idx[fill[i]] = j;
            fill[i] += 1;
            idx[fill[j]] = i;
            fill[j] += 1;
        }
    }
    // Sort each column and drop repeated pairs, compacting in place.
    let mut ptr = vec![0usize; nb + 1];
    let mut end = 0;
    for k in 0..nb {
        let (a, b) = (count[k], count[k + 1]);
        idx[a..b].sort_unstable();
        let mut last = usize::MAX;
        for t in a..b {
            if idx[t] != last {
                last = idx[t];
                idx[end] = last;
                end += 1;
            }
        }
        ptr[k + 1] = end;
    }
    idx.truncate(end);
    (ptr, idx)
}
