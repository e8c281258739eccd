//! ADMM on the splitting `f = z`, `z` in the friction cones, to find the
//! active set (stick / slide with sign / open) that the polish then solves
//! exactly.
//!
//! The augmented term is weighted by the compliance metric `rho C^-1`, so the
//! `f`-update (an equality-constrained QP) reduces to the all-sticking
//! stiffness `K0 = B C B^T` for every `rho`: one factorisation serves all
//! iterations and every change of `rho`. The `z`-update is the closed-form
//! cone projection in the same metric.

use super::factor::{Class, Stiffness};
use super::problem::{Problem, project};

/// ADMM iterates, kept between calls for warm starts.
#[derive(Debug, Clone)]
pub(crate) struct AdmmState {
    /// Cone iterate (scaled forces).
    pub z: Vec<f64>,
    /// Scaled dual of `f = z`.
    pub y: Vec<f64>,
    /// Penalty.
    pub rho: f64,
}

impl AdmmState {
    /// A cold start for `nc` contacts.
    pub fn cold(nc: usize) -> Self {
        AdmmState {
            z: vec![0.0; 2 * nc],
            y: vec![0.0; 2 * nc],
            rho: 1.0,
        }
    }
}

/// Why ADMM stopped.
pub(crate) enum AdmmStop {
    /// The classes of `z` have been stable and the residuals small: worth a polish.
    Stable(Vec<Class>),
    /// The iterates diverge along a mechanism: the candidate Farkas direction.
    Diverging(Vec<f64>),
    /// Iteration budget spent.
    Budget(Vec<Class>),
}

/// Over-relaxation (the usual 1.6).
const ALPHA: f64 = 1.6;

/// Runs up to `budget` iterations. `stiff` must hold the factor of `K0`.
/// Stops once the classes have not changed for `stable_for` iterations and
/// the relative primal and dual residuals are below `eps`.
pub(crate) fn run(
    p: &Problem,
    stiff: &mut Stiffness,
    st: &mut AdmmState,
    budget: usize,
    stable_for: usize,
    eps: f64,
    iterations: &mut usize,
) -> AdmmStop {
    let nc = p.n_contacts();
    let nd = 3 * p.op.n_disks;
    let (mu, kappa) = (p.mu, p.kappa);
    let mut f = vec![0.0; 2 * nc];
    let mut g = vec![0.0; 2 * nc];
    let mut rhs = vec![0.0; nd];
    let mut w = vec![0.0; 2 * nc];
    let mut lambda_prev = vec![0.0; nd];
    let mut classes = vec![Class::Stick; nc];
    let mut unchanged = 0usize;
    // C a, fixed.
    let ca: Vec<f64> = (0..2 * nc)
        .map(|k| if k % 2 == 0 { p.a[k] } else { kappa * p.a[k] })
        .collect();
    let norm = |x: &[f64]| -> f64 {
        x.chunks_exact(2)
            .map(|c| c[0] * c[0] + c[1] * c[1] / kappa)
            .sum::<f64>()
            .sqrt()
    };
    for it in 0..budget {
        *iterations += 1;
        let rho = st.rho;
        // f-update: w = rho (z - y) - C a; K0 lambda = B w - (1 + rho) b;
        // f = (w - C B^T lambda) / (1 + rho).
        for k in 0..2 * nc {
            w[k] = rho * (st.z[k] - st.y[k]) - ca[k];
        }
        p.op.apply(&w, &mut rhs);
        for (r, b) in rhs.iter_mut().zip(&p.b) {
            *r -= (1.0 + rho) * b;
        }
        stiff.solve_in_place(&mut rhs);
        p.op.apply_t(&rhs, &mut g);
        for c in 0..nc {
            f[2 * c] = (w[2 * c] - g[2 * c]) / (1.0 + rho);
            f[2 * c + 1] = (w[2 * c + 1] - kappa * g[2 * c + 1]) / (1.0 + rho);
        }
        // z-update with over-relaxation, then the dual.
        let mut changes = 0usize;
        let mut dz2 = 0.0;
        let mut pr2 = 0.0;
        for c in 0..nc {
            let (z0n, z0t) = (st.z[2 * c], st.z[2 * c + 1]);
            let rn = ALPHA * f[2 * c] + (1.0 - ALPHA) * z0n;
            let rt = ALPHA * f[2 * c + 1] + (1.0 - ALPHA) * z0t;
            let (zn, zt, class) = project(rn + st.y[2 * c], rt + st.y[2 * c + 1], mu, kappa);
            st.y[2 * c] += rn - zn;
            st.y[2 * c + 1] += rt - zt;
            dz2 += (zn - z0n).powi(2) + (zt - z0t).powi(2) / kappa;
            pr2 += (f[2 * c] - zn).powi(2) + (f[2 * c + 1] - zt).powi(2) / kappa;
            st.z[2 * c] = zn;
            st.z[2 * c + 1] = zt;
            if class != classes[c] {
                classes[c] = class;
                changes += 1;
            }
        }
        // On large beds a handful of degenerate contacts keep flipping
        // between faces for long; the polish settles those, so a few per
        // thousand count as stable.
        unchanged = if changes <= nc / 1000 {
            unchanged + 1
        } else {
            0
        };
        let zn = norm(&st.z).max(1e-300);
        let primal = pr2.sqrt() / zn;
        let dual = rho * dz2.sqrt() / (rho * norm(&st.y)).max(zn);
        if unchanged >= stable_for && primal <= eps && dual <= eps {
            return AdmmStop::Stable(classes);
        }
        // An infeasible problem shows as multipliers growing along a fixed
        // direction while ADMM does not settle; a local mechanism (a few
        // disks) barely moves the global residuals, so ask on a schedule.
        if it >= 300 && it % 300 == 0 {
            let dl: Vec<f64> = rhs.iter().zip(&lambda_prev).map(|(a, b)| a - b).collect();
            return AdmmStop::Diverging(dl);
        }
        lambda_prev.copy_from_slice(&rhs);
        // Balance the residuals; K0 does not depend on rho, so this is free.
        if it % 10 == 9 {
            let ratio = (primal / dual.max(1e-300)).sqrt();
            if !(0.2..=5.0).contains(&ratio) {
                let new_rho = (rho * ratio).clamp(1e-6, 1e6);
                let s = rho / new_rho;
                st.y.iter_mut().for_each(|v| *v *= s);
                st.rho = new_rho;
            }
        }
    }
    AdmmStop::Budget(classes)
}
