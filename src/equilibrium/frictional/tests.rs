//! Checks of the balance operator against `balance.rs` and against finite
//! differences of the geometry, over random small configurations.

use proptest::prelude::*;

use super::factor::Class;
use super::network::{self, Link, Operator, Other};
use super::problem::project;
use crate::balance;
use crate::bed::{Bed, Contact, Disk, Material, Model, Provenance, SCHEMA, Support, WallContact};
use crate::container::{Container, Wall};

fn bed_at(points: &[(f64, f64, f64)], width: f64) -> Bed {
    Bed {
        schema: SCHEMA.into(),
        provenance: Provenance::default(),
        container: Container { width },
        material: Material::default(),
        model: Model::None,
        disks: points
            .iter()
            .map(|&(x, y, r)| Disk {
                x,
                y,
                r,
                m: 1.0,
                supports: [Support::Wall(Wall::Bottom), Support::Wall(Wall::Bottom)],
                theta: None,
            })
            .collect(),
        contacts: vec![],
        wall_contacts: vec![],
        metrics: Default::default(),
    }
}

/// Every pair and every wall of every disk, whether touching or not.
fn all_links(n: usize) -> Vec<Link> {
    let mut out = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            out.push(Link {
                i,
                other: Other::Disk(j),
                potential: false,
            });
        }
        for w in Wall::ALL {
            out.push(Link {
                i,
                other: Other::Wall(w),
                potential: false,
            });
        }
    }
    out
}

/// Disks `(x, y, r)`, forces per link, and a displacement per disk.
type Config = (Vec<(f64, f64, f64)>, Vec<f64>, Vec<f64>);

fn config() -> impl Strategy<Value = Config> {
    (2usize..5).prop_flat_map(|n| {
        let nl = n * (n - 1) / 2 + 3 * n;
        (
            prop::collection::vec((0.5f64..9.5, 0.5f64..9.5, 0.2f64..1.0), n),
            prop::collection::vec(-1.0f64..1.0, 2 * nl),
            prop::collection::vec(-1.0f64..1.0, 3 * n),
        )
    })
}

/// The bed of disks `pts` in a 10-wide box, every pair and wall linked,
/// with its geometry and operator at the placed positions.
fn network_at(pts: &[(f64, f64, f64)]) -> (Bed, Vec<Link>, network::Geometry, Operator) {
    let bed = bed_at(pts, 10.0);
    let links = all_links(pts.len());
    let geom = network::geometry(&bed, &links, &vec![[0.0; 2]; pts.len()]);
    let op = Operator::new(pts.len(), &links, &geom);
    (bed, links, geom, op)
}

/// Rotates `v` by `a` radians.
fn rot(v: [f64; 2], a: f64) -> [f64; 2] {
    let (s, c) = a.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn balance_operator_equals_the_net_loads_that_balance_rs_sums((pts, f, _) in config()) {
        let bed = bed_at(&pts, 10.0);
        let links = all_links(pts.len());
        let u = vec![[0.0; 2]; pts.len()];
        let geom = network::geometry(&bed, &links, &u);
        let op = Operator::new(pts.len(), &links, &geom);
        let mut bf = vec![0.0; 3 * pts.len()];
        op.apply(&f, &mut bf);
        let mut listed = bed.clone();
        for (c, l) in links.iter().enumerate() {
            match l.other {
                Other::Disk(j) => listed.contacts.push(Contact {
                    i: l.i, j, overlap: 0.0, force: f[2 * c], tangential: f[2 * c + 1],
                }),
                Other::Wall(w) => listed.wall_contacts.push(WallContact {
                    i: l.i, wall: w, overlap: 0.0, force: f[2 * c], tangential: f[2 * c + 1],
                }),
            }
        }
        let loads = balance::net_loads(&listed);
        for (k, d) in bed.disks.iter().enumerate() {
            let g = d.m * bed.material.g;
            prop_assert!((bf[3 * k] - loads.force[k][0]).abs() < 1e-12);
            prop_assert!((bf[3 * k + 1] - (loads.force[k][1] + g)).abs() < 1e-12);
            prop_assert!((bf[3 * k + 2] - loads.torque[k] / d.r).abs() < 1e-12);
        }
    }

    #[test]
    fn transposed_operator_is_the_derivative_of_overlaps_and_tangential_slips(
        (pts, _, dir) in config()
    ) {
        let (bed, links, geom, op) = network_at(&pts);
        let n = pts.len();
        // delta holds (u_x, u_y, R theta) per disk, in metres.
        let mut bt = vec![0.0; 2 * links.len()];
        op.apply_t(&dir, &mut bt);
        let h = 1e-6;
        let shifted = |s: f64| -> (Vec<f64>, Vec<[f64; 2]>) {
            let u: Vec<[f64; 2]> = (0..n).map(|k| [s * dir[3 * k], s * dir[3 * k + 1]]).collect();
            let g = network::geometry(&bed, &links, &u);
            // Material points of each contact on either body, rigidly moved.
            let pts_c = links.iter().enumerate().map(|(c, l)| {
                let nrm = geom.normal[c];
                let (di, ri) = (&bed.disks[l.i], bed.disks[l.i].r);
                let ai = s * dir[3 * l.i + 2] / ri;
                let arm_i = rot([ri * nrm[0], ri * nrm[1]], ai);
                let pi = [di.x + u[l.i][0] + arm_i[0], di.y + u[l.i][1] + arm_i[1]];
                let pj = match l.other {
                    Other::Disk(j) => {
                        let dj = &bed.disks[j];
                        let aj = s * dir[3 * j + 2] / dj.r;
                        let arm_j = rot([-dj.r * nrm[0], -dj.r * nrm[1]], aj);
                        [dj.x + u[j][0] + arm_j[0], dj.y + u[j][1] + arm_j[1]]
                    }
                    Other::Wall(_) => [di.x + ri * nrm[0], di.y + ri * nrm[1]],
                };
                [pi[0] - pj[0], pi[1] - pj[1]]
            }).collect();
            (g.overlap, pts_c)
        };
        let (ovp, rp) = shifted(h);
        let (ovm, rm) = shifted(-h);
        for c in 0..links.len() {
            let dov = (ovp[c] - ovm[c]) / (2.0 * h);
            prop_assert!((dov + bt[2 * c]).abs() < 1e-6, "overlap c={c}: {dov} vs {}", -bt[2 * c]);
            let t = [-geom.normal[c][1], geom.normal[c][0]];
            let slip = ((rp[c][0] - rm[c][0]) * t[0] + (rp[c][1] - rm[c][1]) * t[1]) / (2.0 * h);
            prop_assert!((slip - bt[2 * c + 1]).abs() < 1e-6, "slip c={c}: {slip} vs {}", bt[2 * c + 1]);
        }
    }

    /// The geometric term is the derivative of the net loads `B f` of fixed
    /// forces as the pairs' normals turn with the disks' translations.
    #[test]
    fn the_geometric_term_is_the_derivative_of_the_net_loads_of_fixed_forces(
        (pts, f, dir) in config()
    ) {
        let (bed, links, geom, op) = network_at(&pts);
        let n = pts.len();
        let distance = network::centre_distances(&bed, &links, &geom);
        // Coincident centres have no normal.
        prop_assume!(links.iter().zip(&distance).all(|(l, d)| matches!(l.other, Other::Wall(_)) || *d > 1e-2));
        let geo = super::problem::geometric_term(&op, &distance, &f);
        let mut gd = vec![0.0; 3 * n];
        super::problem::add_geometric(&op, &geo, &dir, 1.0, &mut gd);
        let h = 1e-6;
        let loads = |s: f64| {
            let u: Vec<[f64; 2]> = (0..n).map(|k| [s * dir[3 * k], s * dir[3 * k + 1]]).collect();
            let op = Operator::new(n, &links, &network::geometry(&bed, &links, &u));
            let mut bf = vec![0.0; 3 * n];
            op.apply(&f, &mut bf);
            bf
        };
        let (bp, bm) = (loads(h), loads(-h));
        for k in 0..3 * n {
            let fd = (bp[k] - bm[k]) / (2.0 * h);
            prop_assert!((fd - gd[k]).abs() < 1e-5 * gd[k].abs().max(1.0), "row {k}: {fd} vs {}", gd[k]);
        }
    }

    /// The normals the program balances are the written positions' own, bit
    /// for bit, however far from the origin (fine disks 14 cm out, as on the
    /// default 1e5-disk bed): forces it balances are balanced in the file.
    #[test]
    fn the_linearised_normals_are_those_of_the_written_positions(
        (pts, _, dir) in config(), offset in 0.05f64..0.2, scale in 1e-5f64..1e-4
    ) {
        let far: Vec<(f64, f64, f64)> =
            pts.iter().map(|&(x, y, r)| (offset + scale * x, offset + scale * y, scale * r)).collect();
        let bed = bed_at(&far, 1.0);
        let n = far.len();
        let links = all_links(n);
        let u: Vec<[f64; 2]> =
            (0..n).map(|k| [1e-3 * scale * dir[3 * k], 1e-3 * scale * dir[3 * k + 1]]).collect();
        let geom = network::geometry(&bed, &links, &u);
        for (c, l) in links.iter().enumerate() {
            if let Other::Disk(j) = l.other {
                let (a, b) = (&bed.disks[l.i], &bed.disks[j]);
                let (nrm, _, _) = balance::contact_frame(
                    a.x + u[l.i][0], a.y + u[l.i][1], b.x + u[j][0], b.y + u[j][1],
                );
                prop_assert_eq!(geom.normal[c], nrm, "link {}", c);
            }
        }
    }

    #[test]
    fn cone_projection_is_idempotent_inside_the_cone_and_optimal_in_the_energy_metric(
        fn_ in -2.0f64..2.0, ft in -2.0f64..2.0, mu in 0.0f64..1.5, kappa in 0.1f64..1.0
    ) {
        let (pn, pt, _) = project(fn_, ft, mu, kappa);
        prop_assert!(pn >= 0.0 && pt.abs() <= mu * pn * (1.0 + 1e-12) + 1e-15);
        let (qn, qt, _) = project(pn, pt, mu, kappa);
        prop_assert!((qn - pn).abs() < 1e-12 && (qt - pt).abs() < 1e-12);
        // No cone point is closer in the metric diag(1, 1/kappa).
        let d = |a: f64, b: f64| (a - fn_).powi(2) + (b - ft).powi(2) / kappa;
        let best = d(pn, pt);
        for k in 0..50 {
            let s = k as f64 / 49.0 * 2.0 - 1.0;
            for r in [0.0, 0.3, 1.0, 2.5] {
                prop_assert!(d(r, s * mu * r) >= best - 1e-12);
            }
        }
    }
}

/// A stage-1 bed of `n` disks on the default settings.
fn stage1_bed(n: usize) -> Bed {
    let settings = crate::pipeline::GenerateSettings {
        packing: crate::front::PackingSettings {
            n: Some(n),
            ..Default::default()
        },
        ..Default::default()
    };
    crate::pipeline::stage1(&settings).expect("stage 1 packs")
}

/// The support tree places every disk of a stage-1 bed so that each support
/// contact overlaps by its target, whatever the targets (here random, up to
/// 1e-4 of the smaller radius), to round-off.
#[test]
fn support_tree_places_every_disk_at_its_target_overlaps() {
    use super::tree::SupportTree;
    use rand::{RngExt, SeedableRng};
    let bed = stage1_bed(300);
    let links: Vec<Link> = network::links(&bed, 0.0)
        .into_iter()
        .filter(|l| !l.potential)
        .collect();
    let tree = SupportTree::new(&bed, &links).expect("a stage-1 bed is a support tree");
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let min_r = |l: &Link| match l.other {
        Other::Disk(j) => bed.disks[l.i].r.min(bed.disks[j].r),
        Other::Wall(_) => bed.disks[l.i].r,
    };
    let target: Vec<f64> = links
        .iter()
        .map(|l| rng.random_range(0.0..1e-4) * min_r(l))
        .collect();
    let mut u = vec![[0.0; 2]; bed.disks.len()];
    tree.place(&bed, &target, &mut u)
        .expect("every disk placed");
    let geom = network::geometry(&bed, &links, &u);
    for (c, l) in links.iter().enumerate() {
        let err = (geom.overlap[c] - target[c]).abs() / min_r(l);
        assert!(
            err <= 1e-12,
            "link {c}: overlap {} vs {}",
            geom.overlap[c],
            target[c]
        );
    }
}

/// `M x` for the reduced system of `classes`, assembled contact by contact
/// (not through `Operator::apply`): sticking `(g_n, kappa g_t)`, sliding
/// without dilatancy `(g_n, s mu g_n)`, guarded `(g_n, 0)`, open nothing.
fn assembled(op: &Operator, classes: &[Class], mu: f64, kappa: f64, x: &[f64]) -> Vec<f64> {
    let mut mx = vec![0.0; x.len()];
    for (c, class) in classes.iter().enumerate() {
        let (m, dof, bn, bt) = op.local(c);
        let gn: f64 = (0..m).map(|a| bn[a] * x[dof[a]]).sum();
        let gt: f64 = (0..m).map(|a| bt[a] * x[dof[a]]).sum();
        let (wn, wt) = match *class {
            Class::Stick => (gn, kappa * gt),
            Class::Slide(s) => (gn, s * mu * gn),
            Class::Guard => (gn, 0.0),
            Class::Open => (0.0, 0.0),
        };
        for a in 0..m {
            mx[dof[a]] += bn[a] * wn + bt[a] * wt;
        }
    }
    mx
}

/// The operator of a 300-disk stage-1 bed at its stage-1 geometry.
fn stage1_operator() -> Operator {
    let bed = stage1_bed(300);
    let links = network::links(&bed, 0.0);
    let geom = network::geometry(&bed, &links, &vec![[0.0; 2]; bed.disks.len()]);
    Operator::new(bed.disks.len(), &links, &geom)
}

/// `|M x - b| / |b|` for the solution `x` of `solve` on `b = M x_true`
/// (a right-hand side in the range: random classes can leave a disk free to
/// roll, so the system may be singular; the polish's are consistent).
fn relative_residual(
    op: &Operator,
    classes: &[Class],
    (mu, kappa): (f64, f64),
    solve: &mut dyn FnMut(&mut [f64]),
) -> f64 {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let x_true: Vec<f64> = (0..3 * op.n_disks)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let b = assembled(op, classes, mu, kappa, &x_true);
    let mut x = b.clone();
    solve(&mut x);
    let mx = assembled(op, classes, mu, kappa, &x);
    let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    let diff: Vec<f64> = mx.iter().zip(&b).map(|(a, c)| a - c).collect();
    norm(&diff) / norm(&b)
}

/// The Cholesky factor of the sticking system (pattern permuted once,
/// values scattered into it) solves the system assembled contact by contact.
#[test]
fn stiffness_factor_solves_the_assembled_system() {
    use super::factor::Stiffness;
    let op = stage1_operator();
    // Every eleventh contact a frictionless guard.
    let classes: Vec<Class> = (0..op.n_contacts())
        .map(|c| {
            if c % 11 == 5 {
                Class::Guard
            } else {
                Class::Stick
            }
        })
        .collect();
    let (mu, kappa) = (0.5, 2.0 / 7.0);
    let mut stiff = Stiffness::new(&op).expect("pattern");
    stiff
        .factor(&op, &classes, mu, kappa, 1e-12)
        .expect("factorable");
    let rel = relative_residual(&op, &classes, (mu, kappa), &mut |x| stiff.solve_in_place(x));
    assert!(rel <= 1e-9, "relative residual {rel:e}");
}

/// GMRES on the non-associated system agrees with the system assembled
/// contact by contact, on a stage-1 bed with a fifth of its contacts
/// sliding either way and a tenth guarded.
#[test]
fn non_associated_gmres_solves_the_assembled_system() {
    use super::factor::{NonAssociated, Reduced, Stiffness};
    use rand::{RngExt, SeedableRng};
    let op = stage1_operator();
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let (mu, kappa) = (0.5, 2.0 / 7.0);
    let classes: Vec<Class> = (0..op.n_contacts())
        .map(|_| match rng.random_range(0..10) {
            0 => Class::Slide(1.0),
            1 => Class::Slide(-1.0),
            2 => Class::Guard,
            _ => Class::Stick,
        })
        .collect();
    let mut stiff = Stiffness::new(&op).expect("pattern");
    let mut na = NonAssociated::new(&mut stiff, &op, &[]);
    na.factor_classes(&op, &classes, mu, kappa, 1e-12)
        .expect("factorable");
    let rel = relative_residual(&op, &classes, (mu, kappa), &mut |x| na.solve(x));
    assert!(rel <= 1e-8, "relative residual {rel:e}");
}

/// The interior point reaches its tolerance on a polydisperse bed where the
/// cone multipliers' direction, taken from the complementarity rows, lost
/// the dual residual near the end (uniform radii, 3000 disks, seed 2: it
/// stalled at merit 4e-5 after 24 iterations and the bed ended at the ADMM
/// iteration cap; now 1e-10 in 24, and the bed converges).
#[test]
fn the_interior_point_converges_on_a_polydisperse_bed() {
    use super::{IPM_EPS, IPM_MAX_ITER, Solve, SolverKind, factor::Stiffness, ipm};
    let settings = crate::pipeline::GenerateSettings {
        seed: 2,
        sizes: crate::sizes::SizeSettings {
            dist: crate::sizes::DistKind::Uniform,
            ..Default::default()
        },
        packing: crate::front::PackingSettings {
            n: Some(3000),
            ..Default::default()
        },
        ..Default::default()
    };
    let bed = crate::pipeline::stage1(&settings).expect("stage 1 packs");
    let solve = Solve::new(
        &bed,
        &settings.equilibrium,
        SolverKind::Admm,
        super::NEAR_GAP,
    );
    let p = solve.linearise();
    let mut stiff = Stiffness::new(&p.op).expect("pattern");
    let sol = ipm::solve(&p, &mut stiff, IPM_EPS, IPM_MAX_ITER, None).expect("factorable");
    assert!(
        sol.merit <= IPM_EPS,
        "merit {:e} after {} iterations",
        sol.merit,
        sol.iterations
    );
}

/// A polish that reuses the factorisation of the same classes at a nearby
/// geometry (the support tree's later rounds) reaches the forces of a
/// polish that factorises, without factorising.
#[test]
fn a_polish_on_the_previous_geometrys_factor_gives_the_fresh_polishs_forces() {
    use super::problem::{PolishOptions, polish};
    use super::{IPM_EPS, IPM_MAX_ITER, Solve, SolverKind, factor::Stiffness, ipm};
    use rand::{RngExt, SeedableRng};
    let bed = stage1_bed(300);
    let settings = crate::equilibrium::EquilibriumSettings::default();
    let mut solve = Solve::new(&bed, &settings, SolverKind::Admm, 0.0);
    solve.links.retain(|l| !l.potential);
    solve.pure_forces = true;
    let opts = |reuse| PolishOptions {
        max_rounds: 10,
        target: 1e-12,
        strict: true,
        reuse,
        geometric: false,
    };
    let p0 = solve.linearise();
    let mut stiff = Stiffness::new(&p0.op).expect("pattern");
    let sol = ipm::solve(&p0, &mut stiff, IPM_EPS, IPM_MAX_ITER, None).expect("factorable");
    let first = polish(&p0, &mut stiff, sol.classes, opts(false)).expect("factorable");
    assert!(first.converged);
    // Displacements of 1e-7 r, the size of the change between later rounds.
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    for (u, d) in solve.u.iter_mut().zip(&bed.disks) {
        *u = [
            rng.random_range(-1e-7..1e-7) * d.r,
            rng.random_range(-1e-7..1e-7) * d.r,
        ];
    }
    let p1 = solve.linearise();
    let before = stiff.factorisations;
    let reused = polish(&p1, &mut stiff, first.classes.clone(), opts(true)).expect("factorable");
    assert_eq!(stiff.factorisations, before, "the reused round factorised");
    let fresh = polish(&p1, &mut stiff, first.classes, opts(false)).expect("factorable");
    assert!(reused.converged && fresh.converged);
    let fmax = largest(&fresh.f);
    let diff = largest_difference(&reused.f, &fresh.f);
    assert!(
        diff <= 1e-9 * fmax,
        "forces differ by {:e} of the largest",
        diff / fmax
    );
}

/// The increment compatible with a step's forces: where no contact slides
/// it is the convex program's own increment; where contacts slide it fits
/// the overlaps and sticking stretches the forces ask for at least as well
/// as the program's increment, which dilates the sliding contacts.
#[test]
fn the_compatible_increment_fits_the_forces_without_dilatancy() {
    use super::problem::{PolishOptions, compatible_increment, polish};
    use super::{IPM_EPS, IPM_MAX_ITER, Solve, SolverKind, factor::Stiffness, ipm};
    let bed = stage1_bed(300);
    let settings = crate::equilibrium::EquilibriumSettings::default();
    let solve = Solve::new(&bed, &settings, SolverKind::Admm, super::NEAR_GAP);
    let p = solve.linearise();
    let nc = p.n_contacts();
    let mut stiff = Stiffness::new(&p.op).expect("pattern");
    let opts = PolishOptions {
        max_rounds: 30,
        target: 1e-12,
        strict: true,
        reuse: false,
        geometric: false,
    };
    // Misfit of the overlaps (loaded contacts) and stretches (sticking ones).
    let misfit = |classes: &[Class], f: &[f64], delta: &[f64]| {
        let mut g = vec![0.0; 2 * nc];
        p.op.apply_t(delta, &mut g);
        (0..nc)
            .map(|c| {
                let normal = match classes[c] {
                    Class::Open => 0.0,
                    _ => (p.a[2 * c] + g[2 * c] + f[2 * c]).powi(2),
                };
                let tangential = match classes[c] {
                    Class::Stick => {
                        p.kappa * (p.a[2 * c + 1] + g[2 * c + 1] + f[2 * c + 1] / p.kappa).powi(2)
                    }
                    _ => 0.0,
                };
                normal + tangential
            })
            .sum::<f64>()
    };
    // All sticking: one compatible increment, the program's.
    let one_round = PolishOptions {
        max_rounds: 1,
        ..opts
    };
    let stick = polish(&p, &mut stiff, vec![Class::Stick; nc], one_round).expect("factorable");
    assert!(stick.classes.iter().all(|c| *c == Class::Stick));
    let compatible =
        compatible_increment(&p, &mut stiff, &stick.classes, &stick.f).expect("factorable");
    let dmax = largest(&stick.delta);
    let diff = largest_difference(&compatible, &stick.delta);
    assert!(
        diff <= 1e-8 * dmax,
        "increments differ by {:e}",
        diff / dmax
    );
    // Within the cones: the program's increment dilates what slides.
    let sol = ipm::solve(&p, &mut stiff, IPM_EPS, IPM_MAX_ITER, None).expect("factorable");
    let cone = polish(&p, &mut stiff, sol.classes, opts).expect("factorable");
    assert!(cone.converged);
    let sliding = cone
        .classes
        .iter()
        .filter(|c| matches!(c, Class::Slide(_)))
        .count();
    assert!(sliding > 0, "no contact slides: the check below is empty");
    let compatible =
        compatible_increment(&p, &mut stiff, &cone.classes, &cone.f).expect("factorable");
    let (fit, program) = (
        misfit(&cone.classes, &cone.f, &compatible),
        misfit(&cone.classes, &cone.f, &cone.delta),
    );
    assert!(
        fit <= program * (1.0 + 1e-9) && fit < 0.5 * program,
        "misfit {fit:e} against the program's {program:e}"
    );
    // Open contacts (the near pairs among them) stay open or touch. (The
    // hold at touching is what the bernoulli bed of seed
    // 3840741419012094145 needs: `tests/frictional.rs`.)
    let mut g = vec![0.0; 2 * nc];
    p.op.apply_t(&compatible, &mut g);
    let fmax = largest(&cone.f);
    let deepest = (0..nc)
        .filter(|&c| cone.classes[c] == Class::Open)
        .map(|c| -(p.a[2 * c] + g[2 * c]))
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        deepest <= 1e-9 * fmax,
        "an open contact closes by {deepest:e}"
    );
}

/// Largest magnitude of `v`.
fn largest(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

/// Largest magnitude of `a - b`, entry by entry.
fn largest_difference(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
}

/// Where the support tree declines, its first round's interior-point
/// iterate starts the re-linearisation's first step: the same program but
/// for the near pairs, so a warm start takes fewer iterations than a cold
/// one (measured on this bed: 13 against 20) to the same accuracy.
#[test]
fn the_declined_support_trees_iterate_starts_the_first_step() {
    use super::{IPM_EPS, IPM_MAX_ITER, NEAR_GAP, Solve, SolverKind, factor::Stiffness, ipm};
    let bed = stage1_bed(3000);
    let settings = crate::equilibrium::EquilibriumSettings::default();
    let mut tree = Solve::new(&bed, &settings, SolverKind::Admm, NEAR_GAP);
    assert!(tree.run_tree().is_err(), "the support tree declines here");
    let from = (
        tree.links.clone(),
        tree.tree_warm.take().expect("an iterate"),
    );
    let solve = Solve::new(&bed, &settings, SolverKind::Admm, NEAR_GAP);
    assert!(solve.links.len() > from.0.len(), "near pairs on top");
    let warm = solve.extend_warm(from).expect("the supports come first");
    let p = solve.linearise();
    let mut stiff = Stiffness::new(&p.op).expect("pattern");
    let cold = ipm::solve(&p, &mut stiff, IPM_EPS, IPM_MAX_ITER, None).expect("factorable");
    let warm = ipm::solve(&p, &mut stiff, IPM_EPS, IPM_MAX_ITER, Some(&warm)).expect("factorable");
    assert!(cold.merit <= IPM_EPS && warm.merit <= IPM_EPS);
    assert!(
        2 * warm.iterations <= cold.iterations + cold.iterations / 2,
        "warm {} cold {} iterations",
        warm.iterations,
        cold.iterations
    );
    assert!(largest_difference(&warm.f, &cold.f) <= 1e-6 * largest(&cold.f));
}
