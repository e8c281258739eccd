//! The Clarabel reference: the linearised problem as one QP, and the Farkas
//! LP that cross-checks an infeasibility certificate.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use super::problem::Problem;

/// What Clarabel returned.
pub(crate) enum QpOutcome {
    /// Solved (possibly to reduced accuracy): the scaled forces, and the
    /// balance multipliers (the scaled displacement increment), from which
    /// the polish classifies.
    Solved {
        f: Vec<f64>,
        delta: Vec<f64>,
        iterations: u32,
        status: SolverStatus,
    },
    /// Primal infeasible: the multipliers of the balance rows are the
    /// Farkas certificate (a collapse mechanism).
    Infeasible { w: Vec<f64>, iterations: u32 },
    /// Anything else (iteration cap, numerical error).
    Failed {
        status: SolverStatus,
        iterations: u32,
    },
}

/// `B` as triplets (rows: disk rows; columns: 2 per contact).
fn b_triplets(p: &Problem, rows: &mut Vec<usize>, cols: &mut Vec<usize>, vals: &mut Vec<f64>) {
    for c in 0..p.n_contacts() {
        let (m, dof, bn, bt) = p.op.local(c);
        for a in 0..m {
            if bn[a] != 0.0 {
                rows.push(dof[a]);
                cols.push(2 * c);
                vals.push(bn[a]);
            }
            if bt[a] != 0.0 {
                rows.push(dof[a]);
                cols.push(2 * c + 1);
                vals.push(bt[a]);
            }
        }
    }
}

fn settings(max_iter: u32) -> clarabel::solver::DefaultSettings<f64> {
    DefaultSettingsBuilder::<f64>::default()
        .verbose(false)
        .max_iter(max_iter)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .build()
        .expect("static Clarabel settings are valid")
}

/// Solves the problem with Clarabel. Rows: balance (zero cone), then per
/// contact `-f_n <= 0` (kept although the cone implies it: without it
/// Clarabel once declared a feasible bed infeasible) and `+-f_t - mu f_n <= 0`.
pub(crate) fn solve(p: &Problem) -> Result<QpOutcome, String> {
    let nc = p.n_contacts();
    let nd = 3 * p.op.n_disks;
    let nv = 2 * nc;
    let colptr: Vec<usize> = (0..=nv).collect();
    let rowval: Vec<usize> = (0..nv).collect();
    let nzval: Vec<f64> = (0..nv)
        .map(|k| if k % 2 == 0 { 1.0 } else { 1.0 / p.kappa })
        .collect();
    let pm = CscMatrix::new(nv, nv, colptr, rowval, nzval);
    let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
    b_triplets(p, &mut rows, &mut cols, &mut vals);
    for c in 0..nc {
        let r0 = nd + 3 * c;
        let entries = [
            (r0, 2 * c, -1.0),
            (r0 + 1, 2 * c, -p.mu),
            (r0 + 1, 2 * c + 1, 1.0),
            (r0 + 2, 2 * c, -p.mu),
            (r0 + 2, 2 * c + 1, -1.0),
        ];
        for (r, k, v) in entries {
            if v != 0.0 {
                rows.push(r);
                cols.push(k);
                vals.push(v);
            }
        }
    }
    let a = CscMatrix::new_from_triplets(nd + 3 * nc, nv, rows, cols, vals);
    let mut rhs = p.b.clone();
    rhs.extend(std::iter::repeat_n(0.0, 3 * nc));
    let cones = [
        SupportedConeT::ZeroConeT(nd),
        SupportedConeT::NonnegativeConeT(3 * nc),
    ];
    let mut solver = DefaultSolver::new(&pm, &p.a, &a, &rhs, &cones, settings(200))
        .map_err(|e| format!("Clarabel setup: {e}"))?;
    solver.solve();
    let sol = &solver.solution;
    let iterations = sol.iterations;
    Ok(match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => QpOutcome::Solved {
            f: sol.x.clone(),
            delta: sol.z[..nd].to_vec(),
            iterations,
            status: sol.status,
        },
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            QpOutcome::Infeasible {
                w: sol.z[..nd].to_vec(),
                iterations,
            }
        }
        status => QpOutcome::Failed { status, iterations },
    })
}

/// The Farkas LP on the same constraints: `min b^T w` over mechanisms `w`
/// (`|w| <= 1` per entry) whose contact motions `(a_n, a_t) = B^T w` lie in
/// the dual cone `a_n >= mu |a_t|` (and `a_n >= 0`). A negative optimum
/// proves that no admissible forces balance the load; `w` is the mechanism.
pub(crate) fn farkas_lp(p: &Problem) -> Result<(f64, Vec<f64>, SolverStatus), String> {
    let nc = p.n_contacts();
    let nd = 3 * p.op.n_disks;
    let pm = CscMatrix::new(nd, nd, vec![0; nd + 1], vec![], vec![]);
    // B^T as triplets: row = contact component, col = disk row.
    let (mut br, mut bc, mut bv) = (Vec::new(), Vec::new(), Vec::new());
    b_triplets(p, &mut br, &mut bc, &mut bv);
    let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
    for ((&disk_row, &comp), &v) in br.iter().zip(&bc).zip(&bv) {
        let c = comp / 2;
        let normal = comp % 2 == 0;
        // Rows per contact: -a_n <= 0, -(a_n - mu a_t) <= 0, -(a_n + mu a_t) <= 0.
        let coef = if normal {
            [-v, -v, -v]
        } else {
            [0.0, p.mu * v, -p.mu * v]
        };
        for (q, cv) in coef.iter().enumerate() {
            if *cv != 0.0 {
                rows.push(3 * c + q);
                cols.push(disk_row);
                vals.push(*cv);
            }
        }
    }
    let box0 = 3 * nc;
    for k in 0..nd {
        rows.push(box0 + 2 * k);
        cols.push(k);
        vals.push(1.0);
        rows.push(box0 + 2 * k + 1);
        cols.push(k);
        vals.push(-1.0);
    }
    let m = box0 + 2 * nd;
    let a = CscMatrix::new_from_triplets(m, nd, rows, cols, vals);
    let mut rhs = vec![0.0; box0];
    rhs.extend(std::iter::repeat_n(1.0, 2 * nd));
    let cones = [SupportedConeT::NonnegativeConeT(m)];
    let mut solver = DefaultSolver::new(&pm, &p.b, &a, &rhs, &cones, settings(200))
        .map_err(|e| format!("Clarabel setup (Farkas LP): {e}"))?;
    solver.solve();
    let sol = &solver.solution;
    Ok((sol.obj_val, sol.x.clone(), sol.status))
}
