//! Potential energy of the frictionless stage-2 models (`contact`, `bonded`)
//! as a function of the displacements `u` from the stage-1 positions, with
//! its gradient and sparse Hessian.
//!
//! Everything is written in displacements, never absolute coordinates: the
//! overlaps are ~1e-5 of a radius, so `R_i + R_j - |p_j - p_i|` computed from
//! absolute positions would keep only ~5 significant digits of the force. The
//! pair vector is `(x0_j - x0_i) + (u_j - u_i)`, whose first part is exact
//! stage-1 geometry.
//!
//! Energy *differences* are computed term by term in difference form
//! ([`Energy::delta`]), so a line search can still compare energies when the
//! change is 1e-18 of the total.

use std::cell::RefCell;

use crate::bed::Bed;
use crate::container::Wall;
use crate::grid::Grid;

/// One spring between disks `i < j`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pair {
    /// First disk.
    pub i: usize,
    /// Second disk.
    pub j: usize,
    /// Rest length `R_i + R_j` (m).
    pub rest: f64,
    /// Two-sided (a bond that also pulls) or one-sided (contact only).
    pub two_sided: bool,
}

/// Neighbour (Verlet) list for the one-sided all-pairs model: every pair
/// closer than `R_i + R_j + skin` at `u_build`. It stays complete while no
/// disk has moved more than `skin / 2` from `u_build`.
#[derive(Debug, Clone, Default)]
struct Verlet {
    pairs: Vec<(u32, u32)>,
    u_build: Vec<f64>,
    skin: f64,
    builds: usize,
}

/// The energy `U(u) = sum_pairs k/2 o^2 (+ walls) + sum m g (y0 + u_y)`,
/// `o = rest - d` (one-sided terms only where `o > 0`).
#[derive(Debug)]
pub struct Energy {
    /// Stage-1 centres.
    pub x0: Vec<[f64; 2]>,
    /// Radii (m).
    pub r: Vec<f64>,
    /// Masses (kg).
    pub m: Vec<f64>,
    /// Container width (m).
    pub width: f64,
    /// Spring stiffness `k_n` (N/m).
    pub k: f64,
    /// Gravity (m/s^2).
    pub g: f64,
    /// Fixed springs (bonded model). Empty for the contact model.
    pub bonds: Vec<Pair>,
    /// Per disk, a bit per wall (`1 << wall_bit(w)`) that is a two-sided bond.
    pub wall_bonds: Vec<u8>,
    /// One-sided contacts between all pairs (contact model), via a Verlet list.
    pub all_pairs: bool,
    verlet: RefCell<Verlet>,
    /// Folded displacement: the variables `u` are measured from `x0 + shift`.
    shift: RefCell<Vec<f64>>,
    /// Scratch of [`Energy::gradient_plain`]: absolute centres.
    plain_positions: RefCell<Vec<[f64; 2]>>,
}

/// `a + b` as an unevaluated sum `s + e`, exactly (Knuth).
#[inline]
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

/// `a * b` as an unevaluated sum `p + e`, exactly (with a fused multiply-add).
#[inline]
fn two_prod(a: f64, b: f64) -> (f64, f64) {
    let p = a * b;
    (p, a.mul_add(b, -p))
}

/// Bit of a wall in [`Energy::wall_bonds`].
pub fn wall_bit(w: Wall) -> u8 {
    match w {
        Wall::Left => 1,
        Wall::Right => 2,
        Wall::Bottom => 4,
    }
}

/// Overlap of a disk at `x, y` (absolute centre) with a wall; and the outward
/// derivative `d overlap / d (x, y)`.
#[inline]
fn wall_geometry(w: Wall, width: f64, x: f64, y: f64, r: f64) -> (f64, [f64; 2]) {
    match w {
        // Written so that each subtraction is exact near contact (Sterbenz):
        // `r - (width - x)` would lose ~1e-16 width.
        Wall::Left => (r - x, [-1.0, 0.0]),
        Wall::Right => ((x - width) + r, [1.0, 0.0]),
        Wall::Bottom => (r - y, [0.0, -1.0]),
    }
}

impl Energy {
    /// The contact model of a bed: one-sided springs between all pairs and
    /// against all walls.
    pub fn contact(bed: &Bed) -> Self {
        let mut e = Self::bare(bed);
        e.all_pairs = true;
        e.verlet.borrow_mut().skin = 0.25 * e.r.iter().copied().fold(f64::INFINITY, f64::min);
        e
    }

    /// The bonded model (the paper's eq. 1): two-sided springs on the stage-1
    /// disk-disk pairs, one-sided walls, or two-sided springs on the stage-1
    /// wall supports with `bonded_walls`.
    pub fn bonded(bed: &Bed, bonded_walls: bool) -> Self {
        let mut e = Self::bare(bed);
        let (pairs, walls) = bed.support_contacts();
        e.bonds = pairs
            .into_iter()
            .map(|(i, j)| Pair {
                i,
                j,
                rest: e.r[i] + e.r[j],
                two_sided: true,
            })
            .collect();
        if bonded_walls {
            for (i, w) in walls {
                e.wall_bonds[i] |= wall_bit(w);
            }
        }
        e
    }

    fn bare(bed: &Bed) -> Self {
        let n = bed.disks.len();
        Energy {
            x0: bed.disks.iter().map(|d| [d.x, d.y]).collect(),
            r: bed.disks.iter().map(|d| d.r).collect(),
            m: bed.disks.iter().map(|d| d.m).collect(),
            width: bed.container.width,
            k: bed.material.k_n,
            g: bed.material.g,
            bonds: Vec::new(),
            wall_bonds: vec![0; n],
            all_pairs: false,
            verlet: RefCell::new(Verlet::default()),
            shift: RefCell::new(vec![0.0; 2 * n]),
            plain_positions: RefCell::new(Vec::new()),
        }
    }

    /// Number of disks.
    pub fn n(&self) -> usize {
        self.x0.len()
    }

    /// Absolute centre of disk `i` at displacement `u`.
    #[inline]
    pub fn position(&self, u: &[f64], i: usize) -> [f64; 2] {
        let sh = self.shift.borrow();
        [
            self.x0[i][0] + (sh[2 * i] + u[2 * i]),
            self.x0[i][1] + (sh[2 * i + 1] + u[2 * i + 1]),
        ]
    }

    /// Displacement of disk `i` from its stage-1 position.
    pub fn total_displacement(&self, u: &[f64], i: usize) -> [f64; 2] {
        let sh = self.shift.borrow();
        [sh[2 * i] + u[2 * i], sh[2 * i + 1] + u[2 * i + 1]]
    }

    /// Moves `u` into the reference frame exactly (`shift + u` as a
    /// rounded sum plus its exact error, which stays in `u`). The variable
    /// itself is quantised at 1e-16 of its size: after a rearrangement of ten
    /// radii that is 5e-19 m, and `k_n` times it is 5e-9 of a grain's weight.
    /// Folding keeps `u` small, so the resolution follows the last steps.
    pub fn fold(&self, u: &mut [f64]) {
        let mut sh = self.shift.borrow_mut();
        for (s, v) in sh.iter_mut().zip(u.iter_mut()) {
            let (a, b) = two_sum(*s, *v);
            *s = a;
            *v = b;
        }
        // The list was built in the old frame.
        self.verlet.borrow_mut().u_build.clear();
    }

    /// Pair vector `p_j - p_i` in displacement form.
    #[inline]
    fn pair_vector(&self, u: &[f64], i: usize, j: usize) -> [f64; 2] {
        let sh = self.shift.borrow();
        [
            (self.x0[j][0] - self.x0[i][0]) + (sh[2 * j] - sh[2 * i]) + (u[2 * j] - u[2 * i]),
            (self.x0[j][1] - self.x0[i][1])
                + (sh[2 * j + 1] - sh[2 * i + 1])
                + (u[2 * j + 1] - u[2 * i + 1]),
        ]
    }

    /// Pair vector `D = p_j - p_i`, its length and the overlap `rest - |D|`.
    ///
    /// The overlap is computed as `(rest^2 - |D|^2) / (rest + |D|)` with the
    /// stage-1 difference, the squares and the cancelling sum carried in
    /// double-double (`two_sum`/`two_prod`), so its error is ~1e-16 of the
    /// overlap rather than ~1e-16 of the diameter. Plain doubles leave noise
    /// of `eps k_n r` in every force: 2e-10 of the weight of a 300 um grain
    /// and 1e-8 of a 40 um one, above the 1e-9 residual tolerance.
    #[inline]
    pub fn pair_geometry(&self, u: &[f64], i: usize, j: usize) -> ([f64; 2], f64, f64) {
        // Stage-1 difference and displacement difference, both exact, then
        // their sum as hi + lo: after a rearrangement of ten radii a rounded
        // `u_j - u_i` alone would leave 5e-9 of the weight as force noise.
        let (hx0, ex0) = two_sum(self.x0[j][0], -self.x0[i][0]);
        let (hy0, ey0) = two_sum(self.x0[j][1], -self.x0[i][1]);
        let sh = self.shift.borrow();
        let (hsx, esx) = two_sum(sh[2 * j], -sh[2 * i]);
        let (hsy, esy) = two_sum(sh[2 * j + 1], -sh[2 * i + 1]);
        drop(sh);
        let (hux0, eux0) = two_sum(u[2 * j], -u[2 * i]);
        let (huy0, euy0) = two_sum(u[2 * j + 1], -u[2 * i + 1]);
        let (hux, eux1) = two_sum(hsx, hux0);
        let (huy, euy1) = two_sum(hsy, huy0);
        let (eux, euy) = (eux1 + (esx + eux0), euy1 + (esy + euy0));
        let (hx, sx) = two_sum(hx0, hux);
        let (hy, sy) = two_sum(hy0, huy);
        let lx = sx + (ex0 + eux);
        let ly = sy + (ey0 + euy);
        let d = [hx + lx, hy + ly];
        let l = d[0].hypot(d[1]);
        let (rest_h, rest_l) = two_sum(self.r[i], self.r[j]);
        let (qh, ql) = two_prod(rest_h, rest_h);
        let (pxh, pxl) = two_prod(hx, hx);
        let (pyh, pyl) = two_prod(hy, hy);
        let (s1, e1) = two_sum(qh, -pxh);
        let (s2, e2) = two_sum(s1, -pyh);
        let small = ql + 2.0 * rest_h * rest_l
            - pxl
            - pyl
            - 2.0 * (hx * lx + hy * ly)
            - (lx * lx + ly * ly);
        let o = (s2 + (e1 + e2 + small)) / (rest_h + rest_l + l);
        (d, l, o)
    }

    /// How many times the neighbour list was rebuilt.
    pub fn list_builds(&self) -> usize {
        self.verlet.borrow().builds
    }

    /// Rebuilds the neighbour list at `u` with `skin`, from a cell grid.
    fn build_list(&self, u: &[f64], skin: f64) {
        let n = self.n();
        let rmax = self.r.iter().copied().fold(0.0, f64::max);
        let cell = 2.0 * rmax + skin;
        let grid = Grid::from_points(self.width, cell, (0..n).map(|i| self.position(u, i)));
        let mut pairs = Vec::with_capacity(4 * n);
        for i in 0..n {
            let p = self.position(u, i);
            let mut near = Vec::with_capacity(16);
            grid.for_each_near(p[0], p[1], |j| {
                if j > i {
                    let d = self.pair_vector(u, i, j);
                    let cut = self.r[i] + self.r[j] + skin;
                    if d[0] * d[0] + d[1] * d[1] < cut * cut {
                        near.push(j as u32);
                    }
                }
            });
            near.sort_unstable();
            pairs.extend(near.into_iter().map(|j| (i as u32, j)));
        }
        let mut v = self.verlet.borrow_mut();
        v.pairs = pairs;
        v.u_build = u.to_vec();
        v.skin = skin;
        v.builds += 1;
    }

    /// Makes the neighbour list valid at every point of `points` (each a full
    /// displacement vector), rebuilding it when some disk left the skin.
    fn ensure_list(&self, points: &[&[f64]]) {
        if !self.all_pairs {
            return;
        }
        let fresh = self.verlet.borrow().u_build.is_empty();
        let covered = |v: &Verlet, p: &[f64]| {
            let lim = 0.25 * v.skin * v.skin;
            p.chunks_exact(2)
                .zip(v.u_build.chunks_exact(2))
                .all(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) <= lim)
        };
        if !fresh && points.iter().all(|p| covered(&self.verlet.borrow(), p)) {
            return;
        }
        // Build at the first point; widen the skin so the others are covered
        // too (a line search evaluates the base point and a trial point).
        let base = points[0];
        let mut spread: f64 = 0.0;
        for p in &points[1..] {
            for (a, b) in p.chunks_exact(2).zip(base.chunks_exact(2)) {
                spread = spread.max((a[0] - b[0]).hypot(a[1] - b[1]));
            }
        }
        let default_skin = 0.25 * self.r.iter().copied().fold(f64::INFINITY, f64::min);
        let skin = default_skin.max(2.2 * spread);
        self.build_list(base, skin);
    }

    /// Calls `f(i, j, rest, two_sided)` for every spring that can carry force
    /// near the current list (bonds, or list pairs for the contact model).
    fn for_each_pair(&self, mut f: impl FnMut(usize, usize, f64, bool)) {
        for b in &self.bonds {
            f(b.i, b.j, b.rest, b.two_sided);
        }
        if self.all_pairs {
            let v = self.verlet.borrow();
            for &(i, j) in &v.pairs {
                let (i, j) = (i as usize, j as usize);
                f(i, j, self.r[i] + self.r[j], false);
            }
        }
    }

    /// Calls `f(i, wall, overlap, dir, two_sided)` for every wall term that carries
    /// force at `u` (one-sided with overlap > 0, or bonded).
    fn for_each_wall(&self, u: &[f64], mut f: impl FnMut(usize, Wall, f64, [f64; 2], bool)) {
        for i in 0..self.n() {
            let p = self.position(u, i);
            for w in Wall::ALL {
                let two = self.wall_bonds[i] & wall_bit(w) != 0;
                let (o, dir) = self.wall_overlap(u, i, w, p);
                if two || o > 0.0 {
                    f(i, w, o, dir, two);
                }
            }
        }
    }

    /// Candidate pairs at `u` for a step that moves no disk by more than
    /// `reach`: every pair closer than `R_i + R_j + 2 reach` (contact model).
    pub fn candidates(&self, u: &[f64], reach: f64) -> Vec<(usize, usize)> {
        self.build_list(u, 2.0 * reach);
        let v = self.verlet.borrow();
        v.pairs
            .iter()
            .map(|&(i, j)| (i as usize, j as usize))
            .collect()
    }

    /// Wall overlap of disk `i` at `u` and the derivative direction
    /// `d overlap / d u_i` (a unit vector pointing into the wall).
    pub fn wall_term(&self, u: &[f64], i: usize, w: Wall) -> (f64, [f64; 2]) {
        self.wall_overlap(u, i, w, [0.0; 2])
    }

    /// Wall overlap in displacement form (stage-1 overlap minus the move).
    #[inline]
    fn wall_overlap(&self, u: &[f64], i: usize, w: Wall, _p: [f64; 2]) -> (f64, [f64; 2]) {
        let (o0, dir) = wall_geometry(w, self.width, self.x0[i][0], self.x0[i][1], self.r[i]);
        let sh = self.shift.borrow();
        // Each sum ends near zero at contact, so each is nearly exact.
        let o1 = o0 + (dir[0] * sh[2 * i] + dir[1] * sh[2 * i + 1]);
        (o1 + (dir[0] * u[2 * i] + dir[1] * u[2 * i + 1]), dir)
    }

    /// Total energy at `u` (J): springs plus `m g y` with absolute heights.
    pub fn value(&self, u: &[f64]) -> f64 {
        self.ensure_list(&[u]);
        let mut e = 0.0;
        self.for_each_pair(|i, j, _, two| {
            let (_, _, o) = self.pair_geometry(u, i, j);
            if two || o > 0.0 {
                e += 0.5 * self.k * o * o;
            }
        });
        self.for_each_wall(u, |_, _, o, _, _| e += 0.5 * self.k * o * o);
        for i in 0..self.n() {
            e += self.m[i] * self.g * self.position(u, i)[1];
        }
        e
    }

    /// `U(u + du) - U(u)`, term by term in difference form, so it keeps its
    /// relative accuracy when the change is far below the round-off of `U`.
    pub fn delta(&self, u: &[f64], du: &[f64]) -> f64 {
        self.delta_and_roundoff(u, du).0
    }

    /// [`Energy::delta`] and a bound on its round-off: every term is exact to
    /// a few ulps of itself, so the sum carries at most ~eps times the sum of
    /// the terms' magnitudes (a change below that has no sign).
    pub fn delta_and_roundoff(&self, u: &[f64], du: &[f64]) -> (f64, f64) {
        let trial: Vec<f64> = u.iter().zip(du).map(|(a, b)| a + b).collect();
        self.ensure_list(&[u, &trial]);
        let mut e = 0.0;
        let mut size = 0.0;
        self.for_each_pair(|i, j, _, two| {
            let (d0, l0, o0) = self.pair_geometry(u, i, j);
            let dd = [du[2 * j] - du[2 * i], du[2 * j + 1] - du[2 * i + 1]];
            let d1 = [d0[0] + dd[0], d0[1] + dd[1]];
            let l1 = d1[0].hypot(d1[1]);
            // l1 - l0 = (l1^2 - l0^2) / (l1 + l0), without cancellation.
            let dl =
                (2.0 * (d0[0] * dd[0] + d0[1] * dd[1]) + dd[0] * dd[0] + dd[1] * dd[1]) / (l1 + l0);
            let o1 = o0 - dl;
            let on0 = two || o0 > 0.0;
            let on1 = two || o1 > 0.0;
            let term = 0.5
                * self.k
                * match (on0, on1) {
                    (true, true) => -dl * (o0 + o1),
                    (true, false) => -o0 * o0,
                    (false, true) => o1 * o1,
                    (false, false) => 0.0,
                };
            e += term;
            size += term.abs();
        });
        for i in 0..self.n() {
            for w in Wall::ALL {
                let two = self.wall_bonds[i] & wall_bit(w) != 0;
                let (o0, dir) = self.wall_overlap(u, i, w, [0.0; 2]);
                let dov = dir[0] * du[2 * i] + dir[1] * du[2 * i + 1];
                let o1 = o0 + dov;
                let (on0, on1) = (two || o0 > 0.0, two || o1 > 0.0);
                let term = 0.5
                    * self.k
                    * match (on0, on1) {
                        (true, true) => dov * (o0 + o1),
                        (true, false) => -o0 * o0,
                        (false, true) => o1 * o1,
                        (false, false) => 0.0,
                    };
                e += term;
                size += term.abs();
            }
            let term = self.m[i] * self.g * du[2 * i + 1];
            e += term;
            size += term.abs();
        }
        (e, 8.0 * f64::EPSILON * size)
    }

    /// Gradient `dU/du` at `u` (N): minus the net force on every disk.
    pub fn gradient(&self, u: &[f64], grad: &mut [f64]) {
        self.ensure_list(&[u]);
        grad.iter_mut().for_each(|v| *v = 0.0);
        self.for_each_pair(|i, j, _, two| {
            let (d, l, o) = self.pair_geometry(u, i, j);
            if two || o > 0.0 {
                // dU/dp_j = -k o n, dU/dp_i = +k o n.
                let c = self.k * o / l;
                grad[2 * i] += c * d[0];
                grad[2 * i + 1] += c * d[1];
                grad[2 * j] -= c * d[0];
                grad[2 * j + 1] -= c * d[1];
            }
        });
        self.for_each_wall(u, |i, _, o, dir, _| {
            grad[2 * i] += self.k * o * dir[0];
            grad[2 * i + 1] += self.k * o * dir[1];
        });
        for i in 0..self.n() {
            grad[2 * i + 1] += self.m[i] * self.g;
        }
    }

    /// [`Energy::gradient`] in plain doubles from absolute positions
    /// (measured: a FIRE step on 1000 disks 100 us against 245 us with the
    /// double-double gradient). Its force noise (`eps k_n` times the bed's
    /// size) is far below what a relaxation to a residual of ~1e-3 needs,
    /// not below the final tolerance: FIRE's bulk phase only.
    pub fn gradient_plain(&self, u: &[f64], grad: &mut [f64]) {
        self.ensure_list(&[u]);
        let n = self.n();
        let mut pos = self.plain_positions.borrow_mut();
        pos.clear();
        {
            let sh = self.shift.borrow();
            pos.extend((0..n).map(|i| {
                [
                    self.x0[i][0] + (sh[2 * i] + u[2 * i]),
                    self.x0[i][1] + (sh[2 * i + 1] + u[2 * i + 1]),
                ]
            }));
        }
        let p = &*pos;
        grad.iter_mut().for_each(|v| *v = 0.0);
        self.for_each_pair(|i, j, rest, two| {
            let d = [p[j][0] - p[i][0], p[j][1] - p[i][1]];
            let l2 = d[0] * d[0] + d[1] * d[1];
            if two || l2 < rest * rest {
                let l = l2.sqrt();
                let c = self.k * (rest - l) / l;
                grad[2 * i] += c * d[0];
                grad[2 * i + 1] += c * d[1];
                grad[2 * j] -= c * d[0];
                grad[2 * j + 1] -= c * d[1];
            }
        });
        for (i, q) in p.iter().enumerate() {
            for w in Wall::ALL {
                let (o, dir) = wall_geometry(w, self.width, q[0], q[1], self.r[i]);
                if o > 0.0 || self.wall_bonds[i] & wall_bit(w) != 0 {
                    grad[2 * i] += self.k * o * dir[0];
                    grad[2 * i + 1] += self.k * o * dir[1];
                }
            }
            grad[2 * i + 1] += self.m[i] * self.g;
        }
    }

    /// Per-disk residual `|dU/du_i| / (m_i g)` from a gradient, maximum over disks.
    pub fn residual(&self, grad: &[f64]) -> f64 {
        let g = if self.g > 0.0 { self.g } else { 1.0 };
        grad.chunks_exact(2)
            .zip(&self.m)
            .map(|(v, m)| v[0].hypot(v[1]) / (m * g))
            .fold(0.0, f64::max)
    }

    /// Lower triangle of the Hessian at `u` as `(row, col, value)` triplets,
    /// duplicates to be summed. `exact = false` drops the negative geometric
    /// stiffness `-k o / d (I - n n^T)` of compressed springs (a Gauss-Newton
    /// matrix, positive semidefinite); `exact = true` keeps it.
    pub fn hessian(&self, u: &[f64], exact: bool) -> Vec<(usize, usize, f64)> {
        self.hessian_ahead(u, exact, None, 0.0, None).0
    }

    /// The Hessian with one-sided walls counted as closed where the disk
    /// touches them within `gap` (m): the stiffness of the contact network
    /// as placed (stage-1 wall contacts sit at exactly zero overlap).
    pub fn hessian_touching(&self, u: &[f64], gap: f64) -> Vec<(usize, usize, f64)> {
        self.hessian_ahead(u, true, None, gap, None).0
    }

    /// [`Energy::hessian`], with the one-sided terms that would be
    /// compressed after the step `ahead` (to first order) included as if
    /// closed. Also returns a signature of the included term set, so a
    /// caller can iterate until the set it assumed is the set it gets.
    ///
    /// Every neighbour-list pair and every wall is present in the triplets
    /// (as explicit zeros where it carries nothing), so the sequence of
    /// indices only changes when the list is rebuilt.
    ///
    /// A term that is open at `u` but predicted closed enters the quadratic
    /// model as a spring at its current (negative) overlap: with
    /// `closing_grad` given, its gradient `k o do/du` (which pulls the pair
    /// together, up to contact) is added there, so that the model step
    /// crosses the gap instead of treating it as closed already.
    pub fn hessian_ahead(
        &self,
        u: &[f64],
        exact: bool,
        ahead: Option<&[f64]>,
        wall_gap: f64,
        mut closing_grad: Option<&mut [f64]>,
    ) -> (Vec<(usize, usize, f64)>, u64) {
        if let Some(cg) = closing_grad.as_deref_mut() {
            cg.iter_mut().for_each(|v| *v = 0.0);
        }
        match ahead {
            Some(a) => {
                let trial: Vec<f64> = u.iter().zip(a).map(|(x, y)| x + y).collect();
                self.ensure_list(&[u, &trial]);
            }
            None => self.ensure_list(&[u]),
        }
        let mut sig: u64 = 0;
        let mix = |sig: &mut u64, a: usize, b: usize| {
            let h = (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ (b as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
            *sig = sig.wrapping_add(h.rotate_left(17) ^ h);
        };
        let mut t = Vec::with_capacity(12 * self.n());
        self.for_each_pair(|i, j, _, two| {
            let (d, l, o) = self.pair_geometry(u, i, j);
            let n = [d[0] / l, d[1] / l];
            let closing = ahead.is_some_and(|a| {
                let rel = [a[2 * j] - a[2 * i], a[2 * j + 1] - a[2 * i + 1]];
                o - (n[0] * rel[0] + n[1] * rel[1]) > 0.0
            });
            let on = two || o > 0.0 || closing;
            let (a, b) = (2 * i, 2 * j);
            if !on {
                // Explicit zeros: the pattern is that of the neighbour list,
                // so its symbolic factorisation serves every step until the
                // list is rebuilt.
                for (r, c) in [(a, a), (a + 1, a), (a + 1, a + 1), (b, b), (b + 1, b)] {
                    t.push((r, c, 0.0));
                }
                t.push((b + 1, b + 1, 0.0));
                for p in 0..2 {
                    for q in 0..2 {
                        t.push((b + p, a + q, 0.0));
                    }
                }
                return;
            }
            mix(&mut sig, i, j);
            if !(two || o > 0.0)
                && let Some(cg) = closing_grad.as_deref_mut()
            {
                let c = self.k * o / l;
                cg[a] += c * d[0];
                cg[a + 1] += c * d[1];
                cg[b] -= c * d[0];
                cg[b + 1] -= c * d[1];
            }
            let mut geo = -o / l;
            if !exact {
                geo = geo.max(0.0);
            }
            let kk = |a: usize, b: usize| {
                let nn = n[a] * n[b];
                let id = if a == b { 1.0 } else { 0.0 };
                self.k * (nn + geo * (id - nn))
            };
            t.push((a, a, kk(0, 0)));
            t.push((a + 1, a, kk(1, 0)));
            t.push((a + 1, a + 1, kk(1, 1)));
            t.push((b, b, kk(0, 0)));
            t.push((b + 1, b, kk(1, 0)));
            t.push((b + 1, b + 1, kk(1, 1)));
            // i < j, so j's rows lie below i's columns.
            for p in 0..2 {
                for q in 0..2 {
                    t.push((b + p, a + q, -kk(p, q)));
                }
            }
        });
        for i in 0..self.n() {
            for w in Wall::ALL {
                let two = self.wall_bonds[i] & wall_bit(w) != 0;
                let (o, dir) = self.wall_overlap(u, i, w, [0.0; 2]);
                let closing =
                    ahead.is_some_and(|a| o + dir[0] * a[2 * i] + dir[1] * a[2 * i + 1] > 0.0);
                let c = if dir[0] != 0.0 { 2 * i } else { 2 * i + 1 };
                if two || o > 0.0 || closing || (wall_gap > 0.0 && o > -wall_gap) {
                    mix(&mut sig, i, usize::MAX - w as usize);
                    if !(two || o > 0.0)
                        && closing
                        && let Some(cg) = closing_grad.as_deref_mut()
                    {
                        cg[2 * i] += self.k * o * dir[0];
                        cg[2 * i + 1] += self.k * o * dir[1];
                    }
                    t.push((c, c, self.k));
                } else {
                    // Same pattern whether the wall touches or not.
                    t.push((c, c, 0.0));
                }
            }
        }
        (t, sig)
    }

    /// Forces of every spring and wall term that carries one at `u`, in
    /// displacement form: `(i, j, overlap, force)` and `(i, wall, overlap, force)`.
    /// One-sided terms are listed when `overlap > 0`; bonds always.
    #[allow(clippy::type_complexity)]
    pub fn loaded_terms(
        &self,
        u: &[f64],
    ) -> (Vec<(usize, usize, f64, f64)>, Vec<(usize, Wall, f64, f64)>) {
        // A fresh list at u: the final contacts are found anew, not trusted
        // from the last rebuild.
        if self.all_pairs {
            let skin = self.verlet.borrow().skin.max(1e-300);
            self.build_list(u, skin);
        }
        let mut pairs = Vec::new();
        self.for_each_pair(|i, j, _, two| {
            let (_, _, o) = self.pair_geometry(u, i, j);
            if two || o > 0.0 {
                pairs.push((i, j, o, self.k * o));
            }
        });
        let mut walls = Vec::new();
        self.for_each_wall(u, |i, w, o, _, _| walls.push((i, w, o, self.k * o)));
        (pairs, walls)
    }

    /// Pairs that are not bonds and overlap at `u` (bonded model's
    /// interpenetrations), found with a grid.
    pub fn unbonded_overlaps(&self, u: &[f64]) -> Vec<(usize, usize, f64)> {
        let n = self.n();
        let rmax = self.r.iter().copied().fold(0.0, f64::max);
        let grid = Grid::from_points(self.width, 2.0 * rmax, (0..n).map(|i| self.position(u, i)));
        let mut bonded: Vec<(usize, usize)> = self.bonds.iter().map(|b| (b.i, b.j)).collect();
        bonded.sort_unstable();
        let mut out = Vec::new();
        for i in 0..n {
            let p = self.position(u, i);
            grid.for_each_near(p[0], p[1], |j| {
                if j > i && bonded.binary_search(&(i, j)).is_err() {
                    let (_, _, o) = self.pair_geometry(u, i, j);
                    if o > 0.0 {
                        out.push((i, j, o));
                    }
                }
            });
        }
        out.sort_by_key(|a| (a.0, a.1));
        out
    }
}
