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
/// The shift of the iterations' matrices, larger: it also bounds the
/// multipliers' (displacements') steps along near-mechanisms, where the
/// matrix has eigenvalues far below it and the steps are otherwise
/// arbitrary (an inexact re-linearisation step took those multipliers as
/// its increment until the compatible increment replaced them, session 15).
/// Measured on the 20 bernoulli beds of Table 2 then: with 1e-12
/// the inexact steps rolled light floor disks by 0.24 r and 11 converged,
/// with 1e-10 14 (the same statuses on 16 other beds of 2000-3000 disks and
/// the 1e4 bed; 1e-8 stalls them).
const ITER_SHIFT: f64 = 1e-10;
/// Largest merit (relative residuals and gap) whose iterate is handed to the polish.
pub(crate) const ACCEPT: f64 = 1e-4;
/// Floor of a warm start's slacks and multipliers, as a fraction of the
/// mean contact's friction limit.
const WARM_PUSH: f64 = 0.1;
/// Merit below which each direction gets a step of iterative refinement
/// (above it the reduction's error is far below the step's own: measured
/// on the default 1e3- and 3000-disk beds, the same iterations with 13 %
/// fewer instructions at 1e3).
const REFINE_BELOW: f64 = 1e-5;
/// Fraction of the distance to the boundary a step may go.
const STEP_TO_BOUNDARY: f64 = 0.99;
/// Below [`ACCEPT`], iterations after which a merit that has not halved
/// ends the solve. The balance rows have a floor: the iterations' shift
/// times the displacements along soft modes (measured on the default
/// 1e5-disk bed: the merit stuck at 5e-8, from the primal residual, from
/// iteration ~40 to the cap of 80, the steps blocked at the boundary).
/// The polish that follows is exact.
const STALL_ITERATIONS: usize = 4;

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
    /// Merit (largest relative residual or gap) of the best iterate.
    pub merit: f64,
    /// The best iterate's forces and cone multipliers, to warm-start the
    /// next re-linearisation step.
    pub warm: IpmWarm,
    /// How far the multipliers `y` went past the best iterate (last minus
    /// best): where no admissible forces exist they grow along a Farkas
    /// direction, and this is the candidate certificate.
    pub ray: Vec<f64>,
}

/// Forces and cone multipliers of a previous solve.
#[derive(Clone, Default)]
pub(crate) struct IpmWarm {
    pub f: Vec<f64>,
    pub z: Vec<f64>,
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
    warm: Option<&IpmWarm>,
) -> Result<IpmSolution, String> {
    let nc = p.n_contacts();
    let nd = 3 * p.op.n_disks;
    let (mu, kappa) = (p.mu, p.kappa);
    let m = 2 * nc;
    let mut f = vec![0.0; 2 * nc];
    let warm = warm.filter(|w| w.f.len() == 2 * nc && w.z.len() == m);
    let mut y = vec![0.0; nd];
    let mut s = vec![0.0; m];
    let mut z = vec![0.0; m];
    let fmean;
    if let Some(w) = warm {
        // The previous step's forces and multipliers, the increment zero:
        // pushed off the boundary, since the old complementary pairs would
        // pin the iterates to the old active set (measured at 3000 disks: a
        // push of 1e-3 of the mean friction limit took 30-50 iterations on
        // the early steps, 1e-1 took 14-24).
        f.copy_from_slice(&w.f);
        fmean = mean_normal(&f);
        cone_rows(&f, mu, &mut s);
        let tau = WARM_PUSH * mu * fmean;
        for k in 0..m {
            s[k] = s[k].max(tau);
            z[k] = w.z[k].max(tau);
        }
    } else {
        // The all-sticking elastic forces: the least-energy balanced forces
        // without cones, one solve. Start there (balanced: no primal
        // residual; its multipliers make the dual one vanish too), with the
        // slacks of the cone rows it violates raised to, and their
        // multipliers set at, a fraction of the contact's friction limit:
        // about half as many iterations as a start pushed inside the cones
        // (measured 13-16 vs 21-24 at 1e3 disks, 22 vs 44 at 1e4).
        stiff.factor_blocks(&p.op, &vec![[1.0, 0.0, kappa]; nc], REL_SHIFT)?;
        y.copy_from_slice(&p.b);
        stiff.solve_in_place(&mut y);
        p.op.apply_t(&y, &mut f);
        for c in 0..nc {
            f[2 * c + 1] *= kappa;
        }
        fmean = mean_normal(&f);
        cone_rows(&f, mu, &mut s);
        for c in 0..nc {
            let tau = mu * f[2 * c].abs().max(fmean);
            for k in [2 * c, 2 * c + 1] {
                let v = s[k];
                s[k] = v.max(tau);
                z[k] = (-v).max(tau);
            }
        }
    }
    let bnorm = p.b.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(1e-300);
    let anorm = p.a.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let mut r_d = vec![0.0; 2 * nc];
    let mut r_p = vec![0.0; nd];
    let mut r_s = vec![0.0; m];
    let mut w_inv = vec![[0.0; 3]; nc];
    let mut work_f = vec![0.0; 2 * nc];
    let mut bt_y = vec![0.0; 2 * nc];
    let mut rhs = vec![0.0; nd];
    let mut bt_dy = vec![0.0; 2 * nc];
    let (mut aff, mut step, mut fix) = (
        Direction::new(nc, nd),
        Direction::new(nc, nd),
        Direction::new(nc, nd),
    );
    let mut res = Rows {
        d: vec![0.0; 2 * nc],
        p: vec![0.0; nd],
        s: vec![0.0; m],
        c: vec![0.0; m],
    };
    let (mut neg_r_d, mut neg_r_p, mut neg_r_s) = (vec![0.0; 2 * nc], vec![0.0; nd], vec![0.0; m]);
    let mut rc = vec![0.0; m];
    let mut best = Best {
        merit: f64::INFINITY,
        f: Vec::new(),
        classes: Vec::new(),
        y: Vec::new(),
        z: Vec::new(),
    };
    let mut iterations = 0;
    // The merit at its last halving, and the iterations since.
    let (mut mark, mut stalled) = (f64::INFINITY, 0);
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
            // residual stops improving (then grows): keep the best iterate
            // (its classes seed the polish; it is also the inexact step and
            // the next step's warm start).
            let merit = pres.max(dres).max(gap / fscale);
            if merit < best.merit {
                best = Best {
                    merit,
                    f: f.clone(),
                    classes: classes(&s, &z),
                    y: y.clone(),
                    z: z.clone(),
                };
            }
            if merit <= 0.5 * mark {
                (mark, stalled) = (merit, 0);
            } else {
                stalled += 1;
            }
            if merit <= eps
                || merit > 1e3 * best.merit
                || !merit.is_finite()
                || (best.merit <= ACCEPT && stalled >= STALL_ITERATIONS)
            {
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
            stiff.factor_blocks(&p.op, &w_inv, ITER_SHIFT)?;
            // The Newton system
            //   C^-1 df - B^T dy - A^T dz = e_d,  B df = e_p,
            //   A df - ds = e_s,                  Z ds + S dz = e_c,
            // reduced to (B W^-1 B^T) dy = e_p - B W^-1 q with
            // q = e_d + A^T S^-1 (e_c + Z e_s). Near the end W spans ~12
            // decades and the reduced solve loses accuracy in dy (the
            // shifted, regularised factor); one step of iterative
            // refinement on the full system restores it (below
            // REFINE_BELOW; above, the reduction's error is far below the step).
            let mut reduced = |e: [&[f64]; 4], d: &mut Direction| {
                let [e_d, e_p, e_s, e_c] = e;
                for c in 0..nc {
                    let t1 = (e_c[2 * c] + z[2 * c] * e_s[2 * c]) / s[2 * c];
                    let t2 = (e_c[2 * c + 1] + z[2 * c + 1] * e_s[2 * c + 1]) / s[2 * c + 1];
                    work_f[2 * c] = e_d[2 * c] + mu * (t1 + t2);
                    work_f[2 * c + 1] = e_d[2 * c + 1] + (t2 - t1);
                }
                apply_blocks(&w_inv, &mut work_f);
                p.op.apply(&work_f, &mut rhs);
                for (r, ep) in rhs.iter_mut().zip(e_p) {
                    *r = ep - *r;
                }
                stiff.solve_in_place(&mut rhs);
                d.y.copy_from_slice(&rhs);
                p.op.apply_t(&d.y, &mut bt_dy);
                d.f.copy_from_slice(&bt_dy);
                apply_blocks(&w_inv, &mut d.f);
                for (v, w) in d.f.iter_mut().zip(&work_f) {
                    *v += w;
                }
                cone_rows(&d.f, mu, &mut d.s);
                for c in 0..nc {
                    let (k1, k2) = (2 * c, 2 * c + 1);
                    d.s[k1] -= e_s[k1];
                    d.s[k2] -= e_s[k2];
                    if z[k1] > s[k1] || z[k2] > s[k2] {
                        // An active half-plane: dz from the dual row,
                        // A^T dz = C^-1 df - B^T dy - e_d (A is 2 x 2 and
                        // invertible per contact). The complementarity row,
                        // dz = (e_c - Z ds) / S, multiplies the round-off of
                        // ds by z / s, up to ~1e12 near the end: measured,
                        // the dual residual then grew from 1e-5 to 1 over
                        // the last iterations (a 3000-disk uniform bed, the
                        // default 1e5-disk bed) and the solve stopped there.
                        // In exact arithmetic both rows give the same dz.
                        let sum = (d.f[k1] - bt_dy[k1] - e_d[k1]) / mu;
                        let diff = d.f[k2] / kappa - bt_dy[k2] - e_d[k2];
                        d.z[k1] = 0.5 * (sum - diff);
                        d.z[k2] = 0.5 * (sum + diff);
                    } else {
                        for k in [k1, k2] {
                            d.z[k] = (e_c[k] - z[k] * d.s[k]) / s[k];
                        }
                    }
                }
            };
            let refine = merit < REFINE_BELOW;
            let mut direction = |e: [&[f64]; 4], d: &mut Direction, fix: &mut Direction| {
                reduced(e, d);
                if !refine {
                    return;
                }
                let [e_d, e_p, e_s, e_c] = e;
                // Residuals of the full system at d.
                p.op.apply_t(&d.y, &mut fix.f);
                for c in 0..nc {
                    let (z1, z2) = (d.z[2 * c], d.z[2 * c + 1]);
                    res.d[2 * c] = e_d[2 * c] - (d.f[2 * c] - fix.f[2 * c] - mu * (z1 + z2));
                    res.d[2 * c + 1] =
                        e_d[2 * c + 1] - (d.f[2 * c + 1] / kappa - fix.f[2 * c + 1] - (z2 - z1));
                }
                p.op.apply(&d.f, &mut res.p);
                for (r, ep) in res.p.iter_mut().zip(e_p) {
                    *r = ep - *r;
                }
                cone_rows(&d.f, mu, &mut res.s);
                for k in 0..m {
                    res.s[k] = e_s[k] - (res.s[k] - d.s[k]);
                    res.c[k] = e_c[k] - (z[k] * d.s[k] + s[k] * d.z[k]);
                }
                reduced([&res.d, &res.p, &res.s, &res.c], fix);
                d.add(fix);
            };
            for k in 0..m {
                neg_r_s[k] = -r_s[k];
            }
            for (v, r) in neg_r_d.iter_mut().zip(&r_d) {
                *v = -r;
            }
            for (v, r) in neg_r_p.iter_mut().zip(&r_p) {
                *v = -r;
            }
            // Predictor.
            for k in 0..m {
                rc[k] = -s[k] * z[k];
            }
            direction([&neg_r_d, &neg_r_p, &neg_r_s, &rc], &mut aff, &mut fix);
            let a_aff = max_step(&s, &aff.s).min(max_step(&z, &aff.z)).min(1.0);
            let gap_aff: f64 = (0..m)
                .map(|k| (s[k] + a_aff * aff.s[k]) * (z[k] + a_aff * aff.z[k]))
                .sum::<f64>()
                / m as f64;
            let sigma = (gap_aff / gap).powi(3).clamp(0.0, 1.0);
            // Corrector.
            for k in 0..m {
                rc[k] = -s[k] * z[k] - aff.s[k] * aff.z[k] + sigma * gap;
            }
            direction([&neg_r_d, &neg_r_p, &neg_r_s, &rc], &mut step, &mut fix);
            let alpha =
                (STEP_TO_BOUNDARY * max_step(&s, &step.s).min(max_step(&z, &step.z))).min(1.0);
            for (v, d) in f.iter_mut().zip(&step.f) {
                *v += alpha * d;
            }
            for (v, d) in y.iter_mut().zip(&step.y) {
                *v += alpha * d;
            }
            for k in 0..m {
                s[k] += alpha * step.s[k];
                z[k] += alpha * step.z[k];
            }
        }
        Ok(())
    })();
    stiff.dynamic_regularization = false;
    out?;
    let converged = best.merit <= ACCEPT;
    let ray = if best.y.len() == y.len() {
        y.iter().zip(&best.y).map(|(a, b)| a - b).collect()
    } else {
        y.clone()
    };
    Ok(IpmSolution {
        ray,
        iterations,
        converged,
        merit: best.merit,
        warm: IpmWarm {
            f: best.f.clone(),
            z: best.z,
        },
        f: best.f,
        classes: best.classes,
    })
}

/// The iterate of least merit so far.
struct Best {
    merit: f64,
    f: Vec<f64>,
    classes: Vec<Class>,
    y: Vec<f64>,
    z: Vec<f64>,
}

/// A Newton direction: forces, displacements, slacks and multipliers.
struct Direction {
    f: Vec<f64>,
    y: Vec<f64>,
    s: Vec<f64>,
    z: Vec<f64>,
}

impl Direction {
    fn new(nc: usize, nd: usize) -> Self {
        Direction {
            f: vec![0.0; 2 * nc],
            y: vec![0.0; nd],
            s: vec![0.0; 2 * nc],
            z: vec![0.0; 2 * nc],
        }
    }

    fn add(&mut self, o: &Direction) {
        for (a, b) in [
            (&mut self.f, &o.f),
            (&mut self.y, &o.y),
            (&mut self.s, &o.s),
            (&mut self.z, &o.z),
        ] {
            a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
        }
    }
}

/// Residuals of the four block rows of the Newton system at a direction
/// (dual, balance, slack and complementarity rows).
struct Rows {
    d: Vec<f64>,
    p: Vec<f64>,
    s: Vec<f64>,
    c: Vec<f64>,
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

/// Mean magnitude of the normal forces.
fn mean_normal(f: &[f64]) -> f64 {
    let nc = f.len() / 2;
    f.chunks_exact(2).map(|c| c[0].abs()).sum::<f64>() / nc.max(1) as f64
}
