//! FIRE (fast inertial relaxation, Bitzek et al. 2006, with the
//! semi-implicit Euler step and restart correction of Guénolé et al. 2020)
//! on the frictionless energy: damped dynamics with a velocity mixed towards
//! the force and a time step that grows while the power `F . v` stays
//! positive.
//!
//! Why here: a stage-1 bed of frictionless disks collapses by radii. Newton
//! moves a rolling disk only as far as its curvature allows per step (the
//! step cap), so the soft stage of the continuation took ~540 iterations
//! and ~8000 factorisations at 1e3 disks. One FIRE step is one gradient
//! (O(N) on the neighbour list), and the fall of a disk takes as many steps
//! as the dynamics needs, whatever the bed's size; Newton then finishes
//! from next to the minimum.

use super::energy::Energy;

/// Settings of one FIRE run.
#[derive(Debug, Clone, Copy)]
pub struct FireSettings {
    /// Stop at this residual (max `|dU/du_i| / (m_i g)`).
    pub tol: f64,
    /// Largest number of steps.
    pub max_steps: usize,
}

/// Result of a FIRE run.
#[derive(Debug, Clone)]
pub struct FireOutcome {
    /// Final displacements.
    pub u: Vec<f64>,
    /// Residual at `u`.
    pub residual: f64,
    /// Steps taken (gradient evaluations).
    pub steps: usize,
    /// Restarts (steps where the power turned negative).
    pub restarts: usize,
}

/// Steps with positive power before the time step may grow.
const N_DELAY: usize = 20;
const F_INC: f64 = 1.1;
const F_DEC: f64 = 0.5;
const ALPHA0: f64 = 0.25;
const F_ALPHA: f64 = 0.99;
/// Inertia floor, as a fraction of the mean mass: the lightest disks would
/// otherwise set the stable time step of the whole bed (any positive
/// inertia has the same minima; the forces stay the true gradient).
/// Measured on the soft stage of the 1000-disk bed of seed 1: 60 101 steps
/// with a floor of 0.05, 13 829 with 1.
const INERTIA_FLOOR: f64 = 1.0;

/// Minimises `e` from `u0` by FIRE until the residual is at most `s.tol`
/// or `s.max_steps` steps are spent.
pub fn minimise(e: &Energy, u0: Vec<f64>, s: &FireSettings) -> FireOutcome {
    let n = e.n();
    let mean_m = e.m.iter().sum::<f64>() / n.max(1) as f64;
    let inertia: Vec<f64> = e.m.iter().map(|&m| m.max(INERTIA_FLOOR * mean_m)).collect();
    let m_min = inertia.iter().copied().fold(f64::INFINITY, f64::min);
    let inv_inertia: Vec<f64> = (0..2 * n).map(|k| 1.0 / inertia[k / 2]).collect();
    // Residual per disk as `|grad_i|^2 / (m_i g)^2`, without a square root.
    let g = if e.g > 0.0 { e.g } else { 1.0 };
    let inv_weight2: Vec<f64> = e.m.iter().map(|m| 1.0 / (m * g).powi(2)).collect();
    // A disk's stiffest mode is below ~12 k (six contacts, Gershgorin);
    // symplectic Euler is stable for dt < 2 / omega.
    let dt_max = 0.5 * (m_min / e.k).sqrt();
    let dt_min = 0.002 * dt_max;
    let mut dt = 0.1 * dt_max;
    let mut alpha = ALPHA0;
    let mut u = u0;
    let mut v = vec![0.0; 2 * n];
    let mut grad = vec![0.0; 2 * n];
    let mut acc = vec![0.0; 2 * n];
    let (mut positive, mut restarts) = (0usize, 0usize);
    let mut residual2 = f64::INFINITY;
    let tol2 = s.tol * s.tol;
    let mut steps = 0;
    while steps < s.max_steps {
        e.gradient_plain(&u, &mut grad);
        residual2 = residual_squared(&grad, &inv_weight2);
        if residual2 <= tol2 {
            break;
        }
        steps += 1;
        // Power of the force on the current velocity.
        let power: f64 = -grad.iter().zip(&v).map(|(q, w)| q * w).sum::<f64>();
        if power > 0.0 {
            positive += 1;
            if positive > N_DELAY {
                dt = (dt * F_INC).min(dt_max);
                alpha *= F_ALPHA;
            }
        } else {
            positive = 0;
            restarts += 1;
            if steps > N_DELAY {
                dt = (dt * F_DEC).max(dt_min);
                alpha = ALPHA0;
            }
            // Step back half a step: the last one went uphill.
            for (x, w) in u.iter_mut().zip(&v) {
                *x -= 0.5 * dt * w;
            }
            v.iter_mut().for_each(|w| *w = 0.0);
        }
        // Semi-implicit Euler: velocity first, mixed towards the
        // acceleration's direction, then the position.
        let (mut vv, mut aa) = (0.0, 0.0);
        for k in 0..2 * n {
            let a = -grad[k] * inv_inertia[k];
            acc[k] = a;
            v[k] += dt * a;
            vv += v[k] * v[k];
            aa += a * a;
        }
        if power > 0.0 && aa > 0.0 {
            let mix = alpha * (vv / aa).sqrt();
            for (w, a) in v.iter_mut().zip(&acc) {
                *w = (1.0 - alpha) * *w + mix * a;
            }
        }
        for (x, w) in u.iter_mut().zip(&v) {
            *x += dt * w;
        }
    }
    if residual2 > tol2 {
        // Out of steps: the residual of where the last step landed.
        e.gradient_plain(&u, &mut grad);
        residual2 = residual_squared(&grad, &inv_weight2);
    }
    let residual = residual2.sqrt();
    FireOutcome {
        u,
        residual,
        steps,
        restarts,
    }
}

/// Largest per-disk `|grad_i|^2 / (m_i g)^2`.
fn residual_squared(grad: &[f64], inv_weight2: &[f64]) -> f64 {
    grad.chunks_exact(2)
        .zip(inv_weight2)
        .map(|(q, w)| (q[0] * q[0] + q[1] * q[1]) * w)
        .fold(0.0, f64::max)
}
