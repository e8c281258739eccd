//! One linearised frictional problem in scaled units, the cone projection,
//! and the exact active-set polish shared by both routes.
//!
//! Problem: `min sum_c 1/2 f_n^2 + 1/2 f_t^2 / kappa + a_c . f_c` subject to
//! `B f = b` and `|f_t| <= mu f_n` (with `f_n >= 0`), `kappa = k_t / k_n`.
//! Its stationarity `C^-1 f + a + B^T delta + nu = 0` (`C = diag(1, kappa)`,
//! `nu` in the normal cone) makes `delta` the scaled displacement increment
//! and `f = -C (a + B^T delta)` the force of a sticking contact.

use super::factor::{Class, Reduced};
use super::network::Operator;

/// A scaled, linearised problem.
pub(crate) struct Problem {
    /// Balance operator at the linearisation point.
    pub op: Operator,
    /// Linear terms per contact: `a_n = -overlap / L`, `a_t = -(f_t / k_t) / L`.
    pub a: Vec<f64>,
    /// Load per disk row: `(0, m g / W, 0)`.
    pub b: Vec<f64>,
    /// Residual scale per disk: `m g / W` (`g` replaced by 1 when it is 0).
    pub scale: Vec<f64>,
    /// Friction coefficient.
    pub mu: f64,
    /// `k_t / k_n`.
    pub kappa: f64,
    /// Geometric term per contact, `a = (f_n t + f_t n) / d` (`d` the centre
    /// distance, `t` the tangent): as the normal of a pair turns with the
    /// relative translation `du = delta_j - delta_i`, the load of the
    /// linearisation point's forces on disk `i` changes by `-(t . du) a`
    /// (on `j` by the opposite); zero for walls (their normals stay). Empty
    /// where no non-associated solve is due.
    pub geometric: Vec<[f64; 2]>,
}

/// Projection of `(f_n, f_t)` onto the cone `|f_t| <= mu f_n` in the metric
/// `C^-1` (the energy norm), with the face it lands on.
#[inline]
pub(crate) fn project(fn_: f64, ft: f64, mu: f64, kappa: f64) -> (f64, f64, Class) {
    if mu == 0.0 {
        // The cone is the ray f_t = 0: no interior, and both slide signs coincide.
        return if fn_ > 0.0 {
            (fn_, 0.0, Class::Slide(1.0))
        } else {
            (0.0, 0.0, Class::Open)
        };
    }
    let sk = kappa.sqrt();
    // In y = C^-1/2 f the metric is Euclidean and the cone has slope mu / sqrt(kappa).
    let (a, b) = (fn_, ft / sk);
    let m = mu / sk;
    if b.abs() <= m * a {
        return (fn_, ft, Class::Stick);
    }
    if m * b.abs() <= -a {
        return (0.0, 0.0, Class::Open);
    }
    let s = if b >= 0.0 { 1.0 } else { -1.0 };
    let phi = (a + m * b.abs()) / (1.0 + m * m);
    (phi, s * mu * phi, Class::Slide(s))
}

impl Problem {
    /// Number of contacts.
    pub fn n_contacts(&self) -> usize {
        self.op.n_contacts()
    }

    /// Forces of the given classes at increment `delta`, from `g = B^T delta`.
    /// Associated: a sliding contact's force is the cone projection of its
    /// trial force (the convex program's KKT point, with dilatancy).
    /// Non-associated: its normal force follows the overlap, `f_t = s mu f_n`.
    pub fn forces(&self, classes: &[Class], g: &[f64], f: &mut [f64], associated: bool) {
        let (mu, kappa) = (self.mu, self.kappa);
        let h = 1.0 + mu * mu / kappa;
        for (c, class) in classes.iter().enumerate() {
            let gn = self.a[2 * c] + g[2 * c];
            let gt = self.a[2 * c + 1] + g[2 * c + 1];
            let (fn_, ft) = match *class {
                Class::Stick => (-gn, -kappa * gt),
                Class::Slide(s) => {
                    let phi = if associated {
                        -(gn + s * mu * gt) / h
                    } else {
                        -gn
                    };
                    (phi, s * mu * phi)
                }
                Class::Guard => (-gn, 0.0),
                Class::Open => (0.0, 0.0),
            };
            f[2 * c] = fn_;
            f[2 * c + 1] = ft;
        }
    }

    /// `r = b - B f` and the largest per-disk residual `|r_i| / scale_i`
    /// (force norm and torque, as `balance` measures them).
    pub fn balance_residual(&self, f: &[f64], r: &mut [f64]) -> f64 {
        self.unbalanced_load(f, r);
        worst_residual(&self.scale, r)
    }

    /// `r = b - B f`.
    fn unbalanced_load(&self, f: &[f64], r: &mut [f64]) {
        self.op.apply(f, r);
        for (rk, bk) in r.iter_mut().zip(&self.b) {
            *rk = bk - *rk;
        }
    }

    /// Classes from the projection of the trial (sticking) forces at `g = B^T delta`.
    pub fn classify(&self, g: &[f64], classes: &mut [Class]) {
        for (c, class) in classes.iter_mut().enumerate() {
            let tn = -(self.a[2 * c] + g[2 * c]);
            let tt = -self.kappa * (self.a[2 * c + 1] + g[2 * c + 1]);
            *class = project(tn, tt, self.mu, self.kappa).2;
        }
    }
}

/// The geometric term of forces `f` on `op`'s contacts (see
/// [`Problem::geometric`]), `distance` the centre distance of each pair
/// in the units of the increment (walls: unused).
pub(crate) fn geometric_term(op: &Operator, distance: &[f64], f: &[f64]) -> Vec<[f64; 2]> {
    (0..op.n_contacts())
        .map(|c| {
            if op.j[c] == super::network::WALL {
                return [0.0; 2];
            }
            let n = op.normal[c];
            let (fn_, ft) = (f[2 * c], f[2 * c + 1]);
            let d = distance[c];
            [(-fn_ * n[1] + ft * n[0]) / d, (fn_ * n[0] + ft * n[1]) / d]
        })
        .collect()
}

/// `out += sign * G delta` for the geometric term `geo` of `op`'s contacts
/// (none if `geo` is empty).
pub(crate) fn add_geometric(
    op: &Operator,
    geo: &[[f64; 2]],
    delta: &[f64],
    sign: f64,
    out: &mut [f64],
) {
    for (c, a) in geo.iter().enumerate() {
        let j = op.j[c];
        if j == super::network::WALL {
            continue;
        }
        let (i, j) = (3 * op.i[c], 3 * j);
        let n = op.normal[c];
        // t . du, t = (-n_y, n_x).
        let s = sign * (n[0] * (delta[j + 1] - delta[i + 1]) - n[1] * (delta[j] - delta[i]));
        out[i] -= s * a[0];
        out[i + 1] -= s * a[1];
        out[j] += s * a[0];
        out[j + 1] += s * a[1];
    }
}

/// The per-disk worst of `r` over `scale` (force norm and torque).
fn worst_residual(scale: &[f64], r: &[f64]) -> f64 {
    let mut worst = 0.0f64;
    for (k, s) in scale.iter().enumerate() {
        let force = r[3 * k].hypot(r[3 * k + 1]);
        worst = worst.max(force.max(r[3 * k + 2].abs()) / s);
    }
    worst
}

/// Result of the polish.
pub(crate) struct Polished {
    /// Scaled forces.
    pub f: Vec<f64>,
    /// Scaled displacement increment `(u_x, u_y, R theta) / L` per disk.
    pub delta: Vec<f64>,
    /// Final classes.
    pub classes: Vec<Class>,
    /// Active-set rounds (one factorisation each, but a first round that
    /// reused the previous factorisation).
    pub rounds: usize,
    /// Whether the classes are consistent with the cones (an exact KKT point).
    pub converged: bool,
    /// Whether the classes settled (consistent with the cones), balanced or
    /// not: a class set that does not balance to the target only because the
    /// solve has reached its round-off floor is settled but not converged.
    pub settled: bool,
    /// Largest per-disk balance residual of the linearised problem.
    pub residual: f64,
    /// Whether `delta` is already compatible with `f` (non-associated
    /// sliding: no dilatancy), so the caller keeps it.
    pub compatible: bool,
}

impl Polished {
    /// A step from a solver's forces without the polish's exactness (an
    /// inexact step): the forces clamped into their cones, so that they are
    /// admissible as listed; the caller takes the increment compatible with
    /// them and `classes`.
    pub fn unpolished(mut f: Vec<f64>, classes: Vec<Class>, mu: f64, residual: f64) -> Self {
        for fc in f.chunks_mut(2) {
            fc[0] = fc[0].max(0.0);
            fc[1] = fc[1].clamp(-mu * fc[0], mu * fc[0]);
        }
        Polished {
            f,
            delta: Vec::new(),
            classes,
            rounds: 0,
            converged: true,
            settled: true,
            residual,
            compatible: false,
        }
    }
}

/// Relative size of the diagonal shift that keeps zero-energy modes factorable.
const REL_SHIFT: f64 = 1e-12;
/// A round counts as balanced at this multiple of its target: the
/// refinement stops at the solve's round-off floor (~1e-11 at 1e3 disks,
/// ~3e-10 at 1e4), above the target of 1e-3 of the tolerance.
const BALANCED: f64 = 500.0;
/// A guard that carries more than this fraction of its lighter disk's
/// weight is a contact that bears load, not a rolling disk's neighbour.
const GUARD_LOAD: f64 = 1e-6;
/// Refinement steps of a round on its own factorisation.
const REFINE_STEPS: usize = 12;
/// Refinement steps of a first round on a reused factorisation.
const REUSE_STEPS: usize = 20;

/// How the polish runs.
#[derive(Clone, Copy)]
pub(crate) struct PolishOptions {
    /// Active-set rounds allowed.
    pub max_rounds: usize,
    /// Balance residual (scaled, per disk) each round refines to.
    pub target: f64,
    /// Associated (the convex program) or non-associated sliding.
    pub strict: bool,
    /// The reduced system's current factorisation is of a matrix close to
    /// the first round's (the same classes at a nearby geometry), so the
    /// first round refines on it and factorises only if that does not
    /// balance. Measured on the default 1e3-disk bed: a factorisation costs
    /// ~5 triangular solves, and on the previous tree round's factor the
    /// refinement balances in 3-4 (the interior point's last factor is no
    /// such matrix: its refinement stalled at 1e-2).
    pub reuse: bool,
    /// Balance with the geometric term (a Newton step on the nonlinear
    /// balance); the reduced system must include it too.
    pub geometric: bool,
}

/// Refines `delta` from zero on the current factorisation until the balance
/// residual reaches `target` or stops falling by half a step; returns it.
#[allow(clippy::too_many_arguments)]
fn refine(
    p: &Problem,
    stiff: &mut dyn Reduced,
    classes: &[Class],
    associated: bool,
    geometric: bool,
    target: f64,
    steps: usize,
    delta: &mut [f64],
    g: &mut [f64],
    f: &mut [f64],
    r: &mut [f64],
) -> f64 {
    delta.iter_mut().for_each(|v| *v = 0.0);
    g.iter_mut().for_each(|v| *v = 0.0);
    p.forces(classes, g, f, associated);
    let mut residual = p.balance_residual(f, r);
    let mut best = f64::INFINITY;
    let geometric = geometric && !p.geometric.is_empty();
    for _ in 0..steps {
        if residual <= target || residual > 0.5 * best {
            break;
        }
        best = best.min(residual);
        // K d = -(b - B f): the change of B f(delta) is -K d.
        r.iter_mut().for_each(|v| *v = -*v);
        stiff.solve(r);
        for (d, s) in delta.iter_mut().zip(r.iter()) {
            *d += s;
        }
        p.op.apply_t(delta, g);
        p.forces(classes, g, f, associated);
        p.unbalanced_load(f, r);
        if geometric {
            add_geometric(&p.op, &p.geometric, delta, -1.0, r);
        }
        residual = worst_residual(&p.scale, r);
    }
    residual
}

/// Solves the equality-constrained problem of fixed classes exactly
/// (refined), checks the cones and complementarity through the projection
/// of the trial forces, repairs the classes where they disagree, and repeats.
///
/// Starting each round's refinement from `delta = 0` keeps the increment in
/// the range of the reduced stiffness: where contacts open or slide and a
/// disk can roll, the increment chosen is the least-norm one (scaled
/// `u, R theta`); the forces are unique either way.
pub(crate) fn polish(
    p: &Problem,
    stiff: &mut dyn Reduced,
    mut classes: Vec<Class>,
    opts: PolishOptions,
) -> Result<Polished, String> {
    let PolishOptions {
        max_rounds,
        target,
        strict,
        reuse,
        geometric,
    } = opts;
    // Strict rounds solve the convex program (associated); the others are
    // the non-associated re-linearisation steps.
    let associated = strict;
    let (nc, nd) = (p.n_contacts(), 3 * p.op.n_disks);
    let mut f = vec![0.0; 2 * nc];
    let mut g = vec![0.0; 2 * nc];
    let mut r = vec![0.0; nd];
    let mut delta = vec![0.0; nd];
    let mut rounds = 0;
    let mut residual = f64::INFINITY;
    let mut prev_sets: Vec<Vec<Class>> = Vec::new();
    loop {
        rounds += 1;
        // A reused factorisation serves the first round only if its
        // refinement reaches the target; otherwise the round factorises.
        let reused = rounds == 1 && reuse && {
            residual = refine(
                p,
                stiff,
                &classes,
                associated,
                geometric,
                target,
                REUSE_STEPS,
                &mut delta,
                &mut g,
                &mut f,
                &mut r,
            );
            residual <= BALANCED * target
        };
        if !reused {
            stiff.factor_classes(&p.op, &classes, p.mu, p.kappa, REL_SHIFT)?;
            residual = refine(
                p,
                stiff,
                &classes,
                associated,
                geometric,
                target,
                REFINE_STEPS,
                &mut delta,
                &mut g,
                &mut f,
                &mut r,
            );
        }
        // Complementarity: each contact's force must be the cone projection
        // of its trial force. Contacts that differ only by round-off keep
        // their class, so degenerate contacts (trial force on the cone's
        // edge) do not flip back and forth.
        let mut changed = false;
        let mut next = classes.clone();
        let sk = p.kappa.sqrt();
        for c in 0..nc {
            let tn = -(p.a[2 * c] + g[2 * c]);
            let tt = -p.kappa * (p.a[2 * c + 1] + g[2 * c + 1]);
            if !associated {
                // Repair real violations only: a sticking force outside the
                // cone, a negative normal force, an open contact that closes.
                let floor = 1e-12 * contact_scale(p, c);
                let next_class = match classes[c] {
                    Class::Stick if tn < -floor => Some(Class::Open),
                    Class::Stick if tt.abs() > p.mu * tn * (1.0 + 1e-12) + floor => {
                        Some(Class::Slide(if tt >= 0.0 { 1.0 } else { -1.0 }))
                    }
                    Class::Slide(_) if f[2 * c] < -floor => Some(Class::Open),
                    Class::Open if tn > floor => Some(Class::Guard),
                    Class::Guard => guard_next(tn, contact_scale(p, c), Class::Stick),
                    _ => None,
                };
                if let Some(nc_) = next_class {
                    next[c] = nc_;
                    changed = true;
                }
                continue;
            }
            let (pn, pt, class) = project(tn, tt, p.mu, p.kappa);
            match (classes[c], class) {
                // Closing: guarded first, so that a disk free to roll moves
                // out of the way instead of locking.
                (Class::Open, Class::Stick | Class::Slide(_)) => {
                    if pn.hypot(pt / sk) > 1e-11 * contact_scale(p, c) {
                        next[c] = Class::Guard;
                        changed = true;
                    }
                    continue;
                }
                (Class::Guard, _) => {
                    if let Some(to) = guard_next(tn, contact_scale(p, c), class) {
                        next[c] = to;
                        changed = true;
                    }
                    continue;
                }
                _ => {}
            }
            if class == classes[c] {
                continue;
            }
            let (fn_, ft) = (f[2 * c], f[2 * c + 1]);
            let diff = (fn_ - pn).hypot((ft - pt) / sk);
            let size = fn_.hypot(ft / sk).max(pn.hypot(pt / sk));
            let floor = contact_scale(p, c);
            if diff > 1e-11 * size.max(floor) {
                next[c] = class;
                changed = true;
            }
        }
        // The class set must also be able to carry the load (a set that
        // leaves a disk unsupported has no balanced solution).
        // Balanced well inside the caller's tolerance.
        let balanced = residual <= BALANCED * target;
        if !changed {
            return Ok(Polished {
                f,
                delta,
                classes,
                rounds,
                converged: balanced,
                settled: true,
                residual,
                compatible: !associated,
            });
        }
        let cycle = prev_sets.contains(&next);
        if rounds >= max_rounds || cycle {
            // A cycle between sets that differ only at contacts whose trial
            // force sits (nearly) on the cone's edge: the re-linearisation
            // drives sliding contacts there (its fixed point has no further
            // slip), so either set gives admissible, balanced forces. Accept
            // the current one if it is admissible.
            let admissible = (0..nc).all(|c| {
                let (fn_, ft) = (f[2 * c], f[2 * c + 1]);
                let floor = 1e-12 * contact_scale(p, c);
                fn_ >= -floor && ft.abs() <= p.mu * fn_ * (1.0 + 1e-12) + floor
            });
            return Ok(Polished {
                f,
                delta,
                classes,
                rounds,
                converged: admissible && balanced,
                // At the round cap with classes still changing they did not settle.
                settled: admissible && cycle,
                residual,
                compatible: !associated,
            });
        }
        prev_sets.push(std::mem::replace(&mut classes, next));
    }
}

/// Where a guard with trial normal force `tn` goes: open when pulled,
/// `loaded` (the class its trial force asks for) once it carries
/// [`GUARD_LOAD`] of the lighter weight `scale`, else nowhere.
fn guard_next(tn: f64, scale: f64, loaded: Class) -> Option<Class> {
    if tn < -1e-12 * scale {
        Some(Class::Open)
    } else if tn > GUARD_LOAD * scale {
        Some(loaded)
    } else {
        None
    }
}

/// The weight scale of the lighter disk of contact `c`.
fn contact_scale(p: &Problem, c: usize) -> f64 {
    let i = p.op.i[c];
    let j = p.op.j[c];
    let si = p.scale[i];
    if j == super::network::WALL {
        si
    } else {
        si.min(p.scale[j])
    }
}

/// The increment compatible with forces `f` without dilatancy: least
/// squares of every loaded contact's overlap against `f_n` and every
/// sticking contact's stretch against `f_t / kappa` (sliding contacts slip
/// freely), each solve refined on its factorisation; an open contact that it would
/// close is held at touching, and the solve repeated. Least-norm along
/// mechanisms.
pub(crate) fn compatible_increment(
    p: &Problem,
    stiff: &mut super::factor::Stiffness,
    classes: &[Class],
    f: &[f64],
) -> Result<Vec<f64>, String> {
    let (nc, nd) = (p.n_contacts(), 3 * p.op.n_disks);
    let mut blocks = super::factor::slip_free_blocks(classes, p.kappa);
    let mut delta = vec![0.0; nd];
    let mut g = vec![0.0; 2 * nc];
    for _ in 0..COMPATIBLE_ROUNDS {
        solve_compatible(p, stiff, &blocks, f, &mut delta, &mut g)?;
        let mut closed = false;
        for c in 0..nc {
            // Open contacts carry no force: one that the increment closes
            // (trial normal force above round-off) is held at touching.
            if classes[c] == Class::Open && blocks[c][0] == 0.0 && closes(p, c, &g) {
                blocks[c] = [1.0, 0.0, 0.0];
                closed = true;
            }
        }
        if !closed {
            break;
        }
    }
    Ok(delta)
}

/// Whether increment `delta` closes a contact of class open (its trial
/// normal force above round-off), which [`compatible_increment`] would hold
/// at touching.
pub(crate) fn closes_an_open_contact(p: &Problem, classes: &[Class], delta: &[f64]) -> bool {
    let mut g = vec![0.0; 2 * p.n_contacts()];
    p.op.apply_t(delta, &mut g);
    (0..p.n_contacts()).any(|c| classes[c] == Class::Open && closes(p, c, &g))
}

/// Whether contact `c` is closed at `g = B^T delta`: its trial normal force
/// is above round-off.
fn closes(p: &Problem, c: usize, g: &[f64]) -> bool {
    -(p.a[2 * c] + g[2 * c]) > 1e-12 * contact_scale(p, c)
}

/// Open contacts closed in turn by [`compatible_increment`], at most.
const COMPATIBLE_ROUNDS: usize = 8;

/// One least-squares solve of [`compatible_increment`] for the weights
/// `blocks`; leaves `g = B^T delta`.
fn solve_compatible(
    p: &Problem,
    stiff: &mut super::factor::Stiffness,
    blocks: &[[f64; 3]],
    f: &[f64],
    delta: &mut [f64],
    g: &mut [f64],
) -> Result<(), String> {
    let (nc, nd) = (p.n_contacts(), 3 * p.op.n_disks);
    let kappa = p.kappa;
    stiff.factor_blocks(&p.op, blocks, REL_SHIFT)?;
    // K delta = -B M (a + (f_n, f_t / kappa)), K = B M B^T.
    let mut w = vec![0.0; 2 * nc];
    for c in 0..nc {
        w[2 * c] = blocks[c][0] * (p.a[2 * c] + f[2 * c]);
        w[2 * c + 1] = blocks[c][2] * (p.a[2 * c + 1] + f[2 * c + 1] / kappa);
    }
    let mut rhs = vec![0.0; nd];
    p.op.apply(&w, &mut rhs);
    rhs.iter_mut().for_each(|v| *v = -*v);
    let bmax = rhs.iter().fold(1e-300f64, |m, v| m.max(v.abs()));
    delta.iter_mut().for_each(|v| *v = 0.0);
    let mut r = rhs.clone();
    let mut kd = vec![0.0; nd];
    for _ in 0..REFINE_STEPS {
        stiff.solve_in_place(&mut r);
        for (d, s) in delta.iter_mut().zip(&r) {
            *d += s;
        }
        p.op.apply_t(delta, g);
        for c in 0..nc {
            w[2 * c] = blocks[c][0] * g[2 * c];
            w[2 * c + 1] = blocks[c][2] * g[2 * c + 1];
        }
        p.op.apply(&w, &mut kd);
        let mut rn = 0.0f64;
        for ((ri, b), k) in r.iter_mut().zip(&rhs).zip(&kd) {
            *ri = b - k;
            rn = rn.max(ri.abs());
        }
        if rn <= 1e-13 * bmax {
            break;
        }
    }
    p.op.apply_t(delta, g);
    Ok(())
}
