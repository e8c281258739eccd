//! Force and torque balance of every disk, computed from a bed's final
//! positions and listed forces alone. Used by stage 2 to report its residual
//! and by `verify` to check a file independently of any solver state.

use crate::bed::Bed;
use crate::container::Container;

/// Unit normal `n` from `(xi, yi)` to `(xj, yj)`, tangent `t = (-n_y, n_x)` and distance.
pub fn contact_frame(xi: f64, yi: f64, xj: f64, yj: f64) -> ([f64; 2], [f64; 2], f64) {
    let (dx, dy) = (xj - xi, yj - yi);
    let d = dx.hypot(dy);
    let n = [dx / d, dy / d];
    (n, [-n[1], n[0]], d)
}

/// Net force and torque on every disk: contact and wall forces plus gravity.
#[derive(Debug, Clone, PartialEq)]
pub struct NetLoads {
    /// Net force per disk (N).
    pub force: Vec<[f64; 2]>,
    /// Net torque per disk (N m), counter-clockwise positive.
    pub torque: Vec<f64>,
}

/// Per-disk equilibrium residuals, dimensionless.
#[derive(Debug, Clone, PartialEq)]
pub struct Residuals {
    /// `|net force| / (m g)` per disk.
    pub force: Vec<f64>,
    /// `|net torque| / (m g r)` per disk.
    pub torque: Vec<f64>,
}

impl Residuals {
    /// Residual of disk `i`: the larger of the force and torque residuals
    /// (NaN if either is).
    pub fn of(&self, i: usize) -> f64 {
        if self.force[i].is_nan() || self.torque[i].is_nan() {
            return f64::NAN;
        }
        self.force[i].max(self.torque[i])
    }

    /// Maximum over all disks (0 for an empty bed).
    /// NaN if any disk's is (a failed solve's non-finite force must not read
    /// as balanced: `f64::max` drops NaN, and the maximum was 0).
    pub fn max(&self) -> f64 {
        (0..self.force.len()).map(|i| self.of(i)).fold(0.0, |m, r| {
            if m.is_nan() || r.is_nan() {
                f64::NAN
            } else {
                m.max(r)
            }
        })
    }

    /// Mean over all disks (0 for an empty bed).
    pub fn mean(&self) -> f64 {
        let n = self.force.len();
        if n == 0 {
            return 0.0;
        }
        (0..n).map(|i| self.of(i)).sum::<f64>() / n as f64
    }
}

/// Sums the listed contact forces (normals and lever arms from the bed's
/// positions; lever arm `R_i`) and gravity on every disk.
pub fn net_loads(bed: &Bed) -> NetLoads {
    let n = bed.disks.len();
    let mut force = vec![[0.0, 0.0]; n];
    let mut torque = vec![0.0; n];
    for (i, d) in bed.disks.iter().enumerate() {
        force[i][1] -= d.m * bed.material.g;
    }
    for c in &bed.contacts {
        let (a, b) = (&bed.disks[c.i], &bed.disks[c.j]);
        let (nrm, t, _) = contact_frame(a.x, a.y, b.x, b.y);
        // On i: -f_n n + f_t t; on j the opposite. Both torques are +R f_t.
        let fi = [
            -c.force * nrm[0] + c.tangential * t[0],
            -c.force * nrm[1] + c.tangential * t[1],
        ];
        force[c.i][0] += fi[0];
        force[c.i][1] += fi[1];
        force[c.j][0] -= fi[0];
        force[c.j][1] -= fi[1];
        torque[c.i] += a.r * c.tangential;
        torque[c.j] += b.r * c.tangential;
    }
    for c in &bed.wall_contacts {
        let d = &bed.disks[c.i];
        let nrm = Container::wall_normal(c.wall);
        let t = [-nrm[1], nrm[0]];
        force[c.i][0] += -c.force * nrm[0] + c.tangential * t[0];
        force[c.i][1] += -c.force * nrm[1] + c.tangential * t[1];
        torque[c.i] += d.r * c.tangential;
    }
    NetLoads { force, torque }
}

/// Residuals of every disk, scaled by its weight `m g` (and `m g r` for torque).
/// With `g = 0` the scale falls back to `m * 1 m/s^2`, so the residual stays finite.
pub fn residuals(bed: &Bed) -> Residuals {
    let loads = net_loads(bed);
    let g = if bed.material.g > 0.0 {
        bed.material.g
    } else {
        1.0
    };
    let force = bed
        .disks
        .iter()
        .zip(&loads.force)
        .map(|(d, f)| f[0].hypot(f[1]) / (d.m * g))
        .collect();
    let torque = bed
        .disks
        .iter()
        .zip(&loads.torque)
        .map(|(d, t)| t.abs() / (d.m * g * d.r))
        .collect();
    Residuals { force, torque }
}

#[cfg(test)]
mod tests {
    use super::Residuals;

    #[test]
    fn a_non_finite_residual_is_never_balanced() {
        let r = Residuals {
            force: vec![1e-12, f64::NAN, 1e-11],
            torque: vec![0.0, 0.0, f64::NAN],
        };
        assert!(r.max().is_nan());
        assert!(r.of(1).is_nan() && r.of(2).is_nan());
        // The solvers' test: `residual <= tol` means converged.
        let converged = r.max() <= 1e-9;
        assert!(
            !converged,
            "a NaN residual compared as within the tolerance"
        );
        let ok = Residuals {
            force: vec![1e-12, 3e-11],
            torque: vec![2e-12, 0.0],
        };
        assert_eq!(ok.max(), 3e-11);
    }
}
