//! Anderson acceleration of the re-linearisation's fixed-point iteration.
//!
//! Each outer step maps the linearisation point `x` (displacements,
//! rotations and tangential spring stretches, in units of the overlap scale
//! `L`) to the solved configuration `F(x)`. Near the end the map contracts
//! slowly (the creep: the residual falls ~20 % a step), so the next
//! linearisation point is taken as the combination of the last few that
//! best cancels the step `F(x) - x` in least squares (Anderson's type-II
//! mixing with full relaxation).

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

/// History of the last points and their steps.
pub(crate) struct Anderson {
    depth: usize,
    /// Last point `x_k` and step `g_k = F(x_k) - x_k`.
    last: Option<(Vec<f64>, Vec<f64>)>,
    /// Differences `x_k - x_{k-1}` and `g_k - g_{k-1}`, oldest first.
    dx: Vec<Vec<f64>>,
    dg: Vec<Vec<f64>>,
}

impl Anderson {
    pub fn new(depth: usize) -> Self {
        Anderson {
            depth,
            last: None,
            dx: Vec::new(),
            dg: Vec::new(),
        }
    }

    /// Forgets the history (the unknowns changed, or the map jumped).
    pub fn reset(&mut self) {
        self.last = None;
        self.dx.clear();
        self.dg.clear();
    }

    /// The next point from the point `x` and its image `fx`; `fx` itself
    /// until there is history.
    pub fn next(&mut self, x: &[f64], fx: &[f64]) -> Vec<f64> {
        if x.len() != fx.len() {
            self.reset();
            return fx.to_vec();
        }
        let g: Vec<f64> = fx.iter().zip(x).map(|(a, b)| a - b).collect();
        if let Some((x0, g0)) = self.last.take() {
            if x0.len() == x.len() {
                self.dx
                    .push(x.iter().zip(&x0).map(|(a, b)| a - b).collect());
                self.dg
                    .push(g.iter().zip(&g0).map(|(a, b)| a - b).collect());
                if self.dx.len() > self.depth {
                    self.dx.remove(0);
                    self.dg.remove(0);
                }
            } else {
                self.dx.clear();
                self.dg.clear();
            }
        }
        self.last = Some((x.to_vec(), g.clone()));
        let m = self.dg.len();
        if m == 0 {
            return fx.to_vec();
        }
        // Normal equations of min |g - dG gamma|, regularised relative to
        // their diagonal (the columns become nearly dependent as it converges).
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
        let mut a = Mat::<f64>::from_fn(m, m, |i, j| dot(&self.dg[i], &self.dg[j]));
        let scale = (0..m).map(|i| a[(i, i)]).fold(0.0, f64::max).max(1e-300);
        for i in 0..m {
            a[(i, i)] += 1e-10 * scale;
        }
        let rhs = Mat::<f64>::from_fn(m, 1, |i, _| dot(&self.dg[i], &g));
        let Ok(llt) = a.llt(Side::Lower) else {
            self.reset();
            return fx.to_vec();
        };
        let gamma = llt.solve(&rhs);
        let mut out = fx.to_vec();
        for k in 0..m {
            let gk = gamma[(k, 0)];
            for (o, (dx, dg)) in out.iter_mut().zip(self.dx[k].iter().zip(&self.dg[k])) {
                *o -= gk * (dx + dg);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::Anderson;

    /// A slowly contracting affine map `x -> A x + b` (diagonal `A`, factors
    /// 0.5-0.99, as the creep's 5-20 % a step): the mixed iteration reaches
    /// the fixed point to 1e-10 in ~130 steps, the plain one needs
    /// thousands. For an affine map Anderson's mixing is GMRES in disguise.
    #[test]
    fn mixing_solves_a_slow_affine_fixed_point_in_few_steps() {
        let n = 40;
        let a: Vec<f64> = (0..n)
            .map(|i| 0.5 + 0.49 * i as f64 / (n - 1) as f64)
            .collect();
        let b: Vec<f64> = (0..n).map(|i| 1.0 + (i % 7) as f64).collect();
        let fixed: Vec<f64> = a.iter().zip(&b).map(|(a, b)| b / (1.0 - a)).collect();
        let map = |x: &[f64]| -> Vec<f64> {
            x.iter()
                .zip(&a)
                .zip(&b)
                .map(|((x, a), b)| a * x + b)
                .collect()
        };
        let err = |x: &[f64]| {
            x.iter()
                .zip(&fixed)
                .map(|(x, f)| ((x - f) / f).abs())
                .fold(0.0, f64::max)
        };
        let steps = |mut mix: Option<Anderson>| {
            let mut x = vec![0.0; n];
            for k in 1..=5000 {
                let fx = map(&x);
                if err(&fx) <= 1e-10 {
                    return k;
                }
                x = match mix.as_mut() {
                    Some(m) => m.next(&x, &fx),
                    None => fx,
                };
            }
            usize::MAX
        };
        let plain = steps(None);
        let mixed = steps(Some(Anderson::new(6)));
        // Measured: 131 mixed, plain over 2000.
        assert!(
            mixed <= 200 && 10 * mixed <= plain,
            "mixed {mixed}, plain {plain} steps"
        );
    }

    /// A change of the number of unknowns (near pairs joining the network)
    /// drops the history instead of mixing vectors of different lengths.
    #[test]
    fn a_new_length_restarts_the_history() {
        let mut m = Anderson::new(3);
        assert_eq!(m.next(&[0.0, 0.0], &[1.0, 1.0]), vec![1.0, 1.0]);
        let _ = m.next(&[1.0, 1.0], &[1.5, 1.5]);
        assert_eq!(
            m.next(&[1.0, 1.0, 0.0], &[2.0, 2.0, 2.0]),
            vec![2.0, 2.0, 2.0]
        );
        assert_eq!(m.next(&[1.0, 1.0], &[3.0, 3.0, 3.0]), vec![3.0, 3.0, 3.0]);
    }
}
