//! A primal-dual interior-point method (Mehrotra predictor-corrector) for
//! the frictional program, built on the reduced stiffness pattern.
//!
//! Per contact the cone is two half-planes, `A_c f = (mu f_n - f_t,
//! mu f_n + f_t) >= 0`. Eliminating the slacks, their multipliers and the
//! forces leaves `B W^-1 B^T dy = rhs` with `W` block diagonal (2 x 2 per
//! contact), which has the pattern of the stiffness matrix: one faer
//! numeric Cholesky per iteration on the symbolic analysis done once, and
//! the iteration count (~20-40) barely grows with the bed. Its classes seed
//! the exact polish. Clarabel solves the same program with a general KKT
//! factorisation (its time grows ~N^2.3 here); ADMM's iteration count grows
//! with the bed's size.

use super::factor::{Class, Stiffness};
use super::problem::Problem;

/// Relative shift of the reduced matrix (a disk free to roll on open or
/// sliding contacts makes it singular in the limit).
const REL_SHIFT: f64 = 1e-12;
/// Largest merit (relative residuals and gap) whose iterate is handed to the polish.
const ACCEPT: f64 = 1e-4;
/// Fraction of the distance to the boundary a step may go.
const STEP_TO_BOUNDARY: f64 = 0.99;

/// Outcome of the interior-point solve.
pub(crate) struct IpmSolution {
    /// Scaled forces of the best iterate.
    pub f: Vec<f64>,
    /// Classes from the active half-planes (a half-plane is active where
    /// its multiplier exceeds its slack): the forces are unique and well
    /// determined, the displacements are not (soft modes), so these are
    /// what the polish starts from.
    pub classes: Vec<Class>,
    /// Interior-point iterations.
    pub iterations: usize,
    /// Whether the residuals and the gap reached the tolerance.
    pub converged: bool,
}

/// Solves `min 1/2 f^T C^-1 f + a . f` s.t. `B f = b`, `|f_t| <= mu f_n`
/// to relative accuracy `eps` (needs `mu > 0`: at `mu = 0` the cone has no
/// interior).
///
/// # Errors
/// A failed factorisation.
pub(crate) fn solve(
    p: &Problem,
    stiff: &mut Stiffness,
    eps: f64,
    max_iter: usize,
) -> Result<IpmSolution, String> {
    let nc = p.n_contacts();
    let nd = 3 * p.op.n_disks;
    let (mu, kappa) = (p.mu, p.kappa);
    let m = 2 * nc;
    // Start: the all-sticking elastic forces (the least-energy balanced
    // forces without cones, one solve), pushed inside the cones by raising
    // normal forces; unit multipliers scaled to the forces.
    let mut f = vec![0.0; 2 * nc];
    {
        stiff.factor_blocks(&p.op, &vec![[1.0, 0.0, kappa]; nc], REL_SHIFT)?;
        let mut lambda = p.b.clone();
        stiff.solve_in_place(&mut lambda);
        p.op.apply_t(&lambda, &mut f);
        for c in 0..nc {
            f[2 * c + 1] *= kappa;
        }
    }
    let fmean = f.chunks_exact(2).map(|c| c[0].abs()).sum::<f64>() / nc.max(1) as f64;
    for c in 0..nc {
        let margin = 0.1 * f[2 * c].abs().max(fmean).max(1e-3);
        f[2 * c] = f[2 * c].max((f[2 * c + 1].abs() + margin) / mu);
    }
    let mut y = vec![0.0; nd];
    let mut s = vec![0.0; m];
    cone_rows(&f, mu, &mut s);
    let mut z: Vec<f64> = s.iter().map(|v| 1.0 / v.max(1e-300)).collect();
    let bnorm = p.b.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(1e-300);
    let anorm = p.a.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let mut r_d = vec![0.0; 2 * nc];
    let mut r_p = vec![0.0; nd];
    let mut r_s = vec![0.0; m];
    let mut w_inv = vec![[0.0; 3]; nc];
    let mut work_f = vec![0.0; 2 * nc];
    let mut bt_y = vec![0.0; 2 * nc];
    let mut rhs = vec![0.0; nd];
    let (mut df, mut ds, mut dz) = (vec![0.0; 2 * nc], vec![0.0; m], vec![0.0; m]);
    let (mut df_a, mut ds_a, mut dz_a) = (vec![0.0; 2 * nc], vec![0.0; m], vec![0.0; m]);
    let mut dy = vec![0.0; nd];
    let mut rc = vec![0.0; m];
    let mut best = (f64::INFINITY, Vec::new(), Vec::new());
    let mut iterations = 0;
    stiff.dynamic_regularization = true;
    let out = (|| -> Result<(), String> {
        for _ in 0..max_iter {
            // Residuals: r_d = C^-1 f + a - B^T y - A^T z; r_p = B f - b; r_s = A f - s.
            p.op.apply_t(&y, &mut bt_y);
            for c in 0..nc {
                let (z1, z2) = (z[2 * c], z[2 * c + 1]);
                r_d[2 * c] = f[2 * c] + p.a[2 * c] - bt_y[2 * c] - mu * (z1 + z2);
                r_d[2 * c + 1] =
                    f[2 * c + 1] / kappa + p.a[2 * c + 1] - bt_y[2 * c + 1] - (z2 - z1);
            }
            p.op.apply(&f, &mut r_p);
            for (r, b) in r_p.iter_mut().zip(&p.b) {
                *r -= b;
            }
            cone_rows(&f, mu, &mut r_s);
            for (r, si) in r_s.iter_mut().zip(&s) {
                *r -= si;
            }
            let gap: f64 = s.iter().zip(&z).map(|(a, b)| a * b).sum::<f64>() / m as f64;
            let fscale = f.iter().fold(1.0f64, |a, v| a.max(v.abs()));
            let pres = r_p.iter().fold(0.0f64, |a, v| a.max(v.abs())) / bnorm;
            let dres = r_d.iter().fold(0.0f64, |a, v| a.max(v.abs())) / (1.0 + anorm).max(fscale);
            // Near the end the reduced matrix spans ~12 decades and the dual
            // residual stops improving (then grows): keep the best iterate; the
            // polish only needs its classes.
            let merit = pres.max(dres).max(gap / fscale);
            if merit < best.0 {
                best = (merit, f.clone(), classes(&s, &z));
            }
            if merit <= eps || merit > 1e3 * best.0 || !merit.is_finite() {
                break;
            }
            iterations += 1;
            // W = C^-1 + A^T (Z / S) A per contact, and its inverse.
            for c in 0..nc {
                let d1 = z[2 * c] / s[2 * c];
                let d2 = z[2 * c + 1] / s[2 * c + 1];
                let wnn = 1.0 + mu * mu * (d1 + d2);
                let wnt = mu * (d2 - d1);
                let wtt = 1.0 / kappa + d1 + d2;
                // wnn wtt - wnt^2 as a sum of positive terms (no cancellation
                // when one half-plane is far more active than the other).
                let det =
                    1.0 / kappa + (d1 + d2) * (1.0 + mu * mu / kappa) + 4.0 * mu * mu * d1 * d2;
                w_inv[c] = [wtt / det, -wnt / det, wnn / det];
            }
            stiff.factor_blocks(&p.op, &w_inv, REL_SHIFT)?;
            let mut direction =
                |rc: &[f64], df: &mut [f64], ds: &mut [f64], dz: &mut [f64], dy: &mut [f64]| {
                    // q = -r_d + A^T S^-1 (rc - Z r_s).
                    for c in 0..nc {
                        let t1 = (rc[2 * c] - z[2 * c] * r_s[2 * c]) / s[2 * c];
                        let t2 = (rc[2 * c + 1] - z[2 * c + 1] * r_s[2 * c + 1]) / s[2 * c + 1];
                        work_f[2 * c] = -r_d[2 * c] + mu * (t1 + t2);
                        work_f[2 * c + 1] = -r_d[2 * c + 1] + (t2 - t1);
                    }
                    // W^-1 q, then (B W^-1 B^T) dy = -r_p - B W^-1 q.
                    apply_blocks(&w_inv, &mut work_f);
                    p.op.apply(&work_f, &mut rhs);
                    for (r, rp) in rhs.iter_mut().zip(&r_p) {
                        *r = -rp - *r;
                    }
                    stiff.solve_in_place(&mut rhs);
                    dy.copy_from_slice(&rhs);
                    // df = W^-1 (q + B^T dy) = W^-1 q + W^-1 B^T dy.
                    p.op.apply_t(dy, df);
                    apply_blocks(&w_inv, df);
                    for (d, w) in df.iter_mut().zip(&work_f) {
                        *d += w;
                    }
                    // ds = A df + r_s; dz = S^-1 (rc - Z ds).
                    cone_rows(df, mu, ds);
                    for k in 0..m {
                        ds[k] += r_s[k];
                        dz[k] = (rc[k] - z[k] * ds[k]) / s[k];
                    }
                };
            // Predictor.
            for k in 0..m {
                rc[k] = -s[k] * z[k];
            }
            direction(&rc, &mut df_a, &mut ds_a, &mut dz_a, &mut dy);
            let a_aff = max_step(&s, &ds_a).min(max_step(&z, &dz_a)).min(1.0);
            let gap_aff: f64 = (0..m)
                .map(|k| (s[k] + a_aff * ds_a[k]) * (z[k] + a_aff * dz_a[k]))
                .sum::<f64>()
                / m as f64;
            let sigma = (gap_aff / gap).powi(3).clamp(0.0, 1.0);
            // Corrector.
            for k in 0..m {
                rc[k] = -s[k] * z[k] - ds_a[k] * dz_a[k] + sigma * gap;
            }
            direction(&rc, &mut df, &mut ds, &mut dz, &mut dy);
            let alpha = (STEP_TO_BOUNDARY * max_step(&s, &ds).min(max_step(&z, &dz))).min(1.0);
            for (v, d) in f.iter_mut().zip(&df) {
                *v += alpha * d;
            }
            for (v, d) in y.iter_mut().zip(&dy) {
                *v += alpha * d;
            }
            for k in 0..m {
                s[k] += alpha * ds[k];
                z[k] += alpha * dz[k];
            }
        }
        Ok(())
    })();
    stiff.dynamic_regularization = false;
    out?;
    let converged = best.0 <= ACCEPT;
    Ok(IpmSolution {
        classes: best.2,
        f: best.1,
        iterations,
        converged,
    })
}

/// Classes from the slacks and multipliers of the two half-planes.
fn classes(s: &[f64], z: &[f64]) -> Vec<Class> {
    (0..s.len() / 2)
        .map(|c| {
            let lo = z[2 * c] > s[2 * c];
            let hi = z[2 * c + 1] > s[2 * c + 1];
            match (lo, hi) {
                (false, false) => Class::Stick,
                (true, false) => Class::Slide(1.0),
                (false, true) => Class::Slide(-1.0),
                (true, true) => Class::Open,
            }
        })
        .collect()
}

/// `out = A f`: per contact `(mu f_n - f_t, mu f_n + f_t)`.
fn cone_rows(f: &[f64], mu: f64, out: &mut [f64]) {
    for c in 0..f.len() / 2 {
        out[2 * c] = mu * f[2 * c] - f[2 * c + 1];
        out[2 * c + 1] = mu * f[2 * c] + f[2 * c + 1];
    }
}

/// `x <- M x` per contact for symmetric 2 x 2 blocks `[m_nn, m_nt, m_tt]`.
fn apply_blocks(blocks: &[[f64; 3]], x: &mut [f64]) {
    for (c, b) in blocks.iter().enumerate() {
        let (xn, xt) = (x[2 * c], x[2 * c + 1]);
        x[2 * c] = b[0] * xn + b[1] * xt;
        x[2 * c + 1] = b[1] * xn + b[2] * xt;
    }
}

/// Largest `alpha` with `v + alpha dv >= 0` (infinite if nothing decreases).
fn max_step(v: &[f64], dv: &[f64]) -> f64 {
    v.iter()
        .zip(dv)
        .filter(|(_, d)| **d < 0.0)
        .map(|(x, d)| -x / d)
        .fold(f64::INFINITY, f64::min)
}
