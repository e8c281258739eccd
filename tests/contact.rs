//! The `contact` and `rigid` models: closed-form statics, derivatives against
//! finite differences, and the three solvers against each other.

use granpack::balance;
use granpack::bed::{Bed, Disk, Material, Metrics, Model, Provenance, SCHEMA, Support};
use granpack::container::{Container, Wall};
use granpack::equilibrium::{self, Equilibrium, EquilibriumSettings, SolverKind, Status};

const B: Support = Support::Wall(Wall::Bottom);

fn mass(r: f64) -> f64 {
    4.0 / 3.0 * std::f64::consts::PI * r.powi(3) * 2650.0
}

fn disk(x: f64, y: f64, r: f64, supports: [Support; 2]) -> Disk {
    Disk {
        x,
        y,
        r,
        m: mass(r),
        supports,
        theta: None,
    }
}

fn bed(width: f64, disks: Vec<Disk>) -> Bed {
    Bed {
        schema: SCHEMA.into(),
        provenance: Provenance::default(),
        container: Container { width },
        material: Material::default(),
        model: Model::None,
        disks,
        contacts: Vec::new(),
        wall_contacts: Vec::new(),
        metrics: Metrics::default(),
    }
}

fn settings(model: Model) -> EquilibriumSettings {
    EquilibriumSettings {
        model,
        ..Default::default()
    }
}

/// Solves and checks what every relaxed bed must satisfy: converged, and the
/// residual measured from the listed forces within the tolerance.
fn relax(b: &Bed, model: Model, solver: SolverKind) -> Equilibrium {
    relax_to(b, model, solver, settings(model).tol)
}

/// [`relax`] to the residual tolerance `tol`.
fn relax_to(b: &Bed, model: Model, solver: SolverKind, tol: f64) -> Equilibrium {
    let s = EquilibriumSettings {
        tol,
        ..settings(model)
    };
    let eq = equilibrium::relax(
        b,
        &EquilibriumSettings {
            solver: Some(solver),
            ..s.clone()
        },
    )
    .unwrap();
    let res = balance::residuals(&eq.applied_to(b, model)).max();
    assert_eq!(
        eq.status,
        Status::Converged,
        "{:?} {}",
        solver,
        eq.diagnostics
    );
    assert!(res <= s.tol, "residual {res} with {solver:?}");
    eq
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs()
}

const CONTACT_SOLVERS: [SolverKind; 3] = [SolverKind::Newton, SolverKind::Qp, SolverKind::Lbfgs];

#[test]
fn one_disk_on_the_floor_overlaps_by_its_weight_over_k_n() {
    let r = 2e-4;
    let b = bed(10.0 * r, vec![disk(5.0 * r, r, r, [B, B])]);
    let w = mass(r) * 9.8;
    for solver in CONTACT_SOLVERS {
        let eq = relax(&b, Model::Contact, solver);
        assert!(eq.contacts.is_empty());
        assert_eq!(eq.wall_contacts.len(), 1);
        let c = &eq.wall_contacts[0];
        assert_eq!(c.wall, Wall::Bottom);
        assert!(close(c.overlap, w / 1e4, 1e-9), "{solver:?}: {}", c.overlap);
        assert!(close(c.force, w, 1e-9));
        assert!((eq.positions[0][0] - 5.0 * r).abs() < 1e-12 * r);
    }
}

/// n equal disks stacked in a box exactly one diameter wide: the walls touch
/// every disk but carry nothing, contact i from the top carries i m g.
fn column(n: usize, r: f64) -> Bed {
    let disks = (0..n)
        .map(|k| {
            let s = if k == 0 {
                [B, B]
            } else {
                [Support::Disk(k - 1), Support::Disk(k - 1)]
            };
            disk(r, r + 2.0 * r * k as f64, r, s)
        })
        .collect();
    bed(2.0 * r, disks)
}

#[test]
fn a_column_of_equal_disks_carries_i_m_g_at_contact_i_from_the_top() {
    let (n, r) = (8, 3e-4);
    let w = mass(r) * 9.8;
    let b = column(n, r);
    for solver in CONTACT_SOLVERS {
        let eq = relax(&b, Model::Contact, solver);
        assert_eq!(eq.contacts.len(), n - 1, "{solver:?}");
        for c in &eq.contacts {
            let from_top = n - 1 - c.i.min(c.j);
            assert!(
                close(c.overlap, from_top as f64 * w / 1e4, 1e-8),
                "{solver:?} {c:?}"
            );
        }
        let floor: Vec<_> = eq
            .wall_contacts
            .iter()
            .filter(|c| c.wall == Wall::Bottom)
            .collect();
        assert_eq!(floor.len(), 1);
        assert!(close(floor[0].force, n as f64 * w, 1e-9));
        // The side walls are touched, never pressed.
        for c in eq.wall_contacts.iter().filter(|c| c.wall != Wall::Bottom) {
            assert!(c.force.abs() <= 1e-9 * w);
        }
    }
}

/// Two floor disks pressed into the corners hold a third in their pocket at
/// half-angle `a` from the vertical.
fn pocket(r: f64, a: f64) -> Bed {
    let w = 2.0 * r + 4.0 * r * a.sin();
    bed(
        w,
        vec![
            disk(r, r, r, [Support::Wall(Wall::Left), B]),
            disk(w - r, r, r, [B, Support::Wall(Wall::Right)]),
            disk(
                w / 2.0,
                r + 2.0 * r * a.cos(),
                r,
                [Support::Disk(0), Support::Disk(1)],
            ),
        ],
    )
}

#[test]
fn a_disk_in_a_symmetric_pocket_presses_each_support_with_m_g_over_two_cos_a() {
    let (r, a) = (2.5e-4, 35f64.to_radians());
    let wgt = mass(r) * 9.8;
    let b = pocket(r, a);
    for solver in CONTACT_SOLVERS {
        let eq = relax(&b, Model::Contact, solver);
        assert_eq!(eq.contacts.len(), 2, "{solver:?}");
        for c in &eq.contacts {
            // Statics at the final positions, and the stage-1 angle to first order.
            let (p, q) = (eq.positions[c.i], eq.positions[c.j]);
            let cos_final = (q[1] - p[1]).abs() / (q[0] - p[0]).hypot(q[1] - p[1]);
            assert!(
                close(c.force, wgt / (2.0 * cos_final), 1e-9),
                "{solver:?} {c:?}"
            );
            assert!(close(c.force, wgt / (2.0 * a.cos()), 1e-5));
        }
        let f = wgt / (2.0 * a.cos());
        for c in &eq.wall_contacts {
            let expect = match c.wall {
                Wall::Bottom => wgt + f * a.cos(),
                _ => f * a.sin(),
            };
            assert!(close(c.force, expect, 1e-5), "{solver:?} {c:?}");
        }
        assert_eq!(eq.wall_contacts.len(), 4);
    }
}

fn stage1_bed(n: usize, seed: u64) -> Bed {
    let mut s = granpack::pipeline::GenerateSettings {
        seed,
        ..Default::default()
    };
    s.packing.n = Some(n);
    granpack::pipeline::stage1(&s).unwrap()
}

/// A hexagonal crystal of `rows` rows of equal disks in a box exactly
/// `cols` diameters wide: rows of `cols` and `cols - 1` disks alternate, the
/// long rows touch both walls. Frictionless, it stands as placed (every
/// disk sits in a pocket or against a wall), so the contact model only
/// compresses it and its minimum is unique near the start.
fn crystal(cols: usize, rows: usize, r: f64) -> Bed {
    let h = 3f64.sqrt() * r;
    let mut disks: Vec<Disk> = Vec::new();
    let mut prev: Vec<usize> = Vec::new();
    for row in 0..rows {
        let long = row % 2 == 0;
        let count = if long { cols } else { cols - 1 };
        let mut this = Vec::new();
        for c in 0..count {
            let x = if long {
                r + 2.0 * r * c as f64
            } else {
                2.0 * r * (c + 1) as f64
            };
            let supports = if row == 0 {
                [B, B]
            } else if long {
                let a = prev[c.min(prev.len() - 1)];
                let b = prev[c.saturating_sub(1).min(prev.len() - 1)];
                [Support::Disk(b.min(a)), Support::Disk(a.max(b))]
            } else {
                [Support::Disk(prev[c]), Support::Disk(prev[c + 1])]
            };
            this.push(disks.len());
            disks.push(disk(x, r + h * row as f64, r, supports));
        }
        prev = this;
    }
    bed(2.0 * r * cols as f64, disks)
}

#[test]
fn newton_lbfgs_and_qp_agree_on_a_crystal_of_fifty_three_disks() {
    let r = 1.5e-4;
    let b = crystal(8, 7, r);
    assert_eq!(b.disks.len(), 53);
    let sols: Vec<Equilibrium> = CONTACT_SOLVERS
        .iter()
        .map(|&s| relax(&b, Model::Contact, s))
        .collect();
    let reference = &sols[0];
    for (eq, solver) in sols.iter().zip(CONTACT_SOLVERS).skip(1) {
        for (p, q) in eq.positions.iter().zip(&reference.positions) {
            assert!(
                (p[0] - q[0]).abs() <= 1e-9 * r && (p[1] - q[1]).abs() <= 1e-9 * r,
                "{solver:?}"
            );
        }
        assert_eq!(eq.contacts.len(), reference.contacts.len(), "{solver:?}");
        for (c, d) in eq.contacts.iter().zip(&reference.contacts) {
            assert_eq!((c.i, c.j), (d.i, d.j));
            assert!(close(c.force, d.force, 1e-7), "{solver:?} {c:?} {d:?}");
        }
        assert_eq!(
            eq.wall_contacts.len(),
            reference.wall_contacts.len(),
            "{solver:?}"
        );
        for (c, d) in eq.wall_contacts.iter().zip(&reference.wall_contacts) {
            assert_eq!((c.i, c.wall), (d.i, d.wall));
            assert!(close(c.force, d.force, 1e-7), "{solver:?} {c:?} {d:?}");
        }
    }
}

/// The relaxed bed passes `granpack verify` (recomputed from the bed alone).
fn assert_verifies(b: &Bed, eq: &Equilibrium, model: Model) {
    let mut relaxed = eq.applied_to(b, model);
    relaxed.metrics = granpack::metrics::measure(&relaxed);
    let report = granpack::verify::verify(&relaxed, &Default::default());
    assert!(report.violations.is_empty(), "{}", report.summary());
}

/// Deterministic uniform numbers in [-1, 1) (splitmix64).
fn jitter(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed;
    move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// Positions to 1e-9 of the smaller radius, the same loaded contacts, forces
/// to 1e-7 relative (of the larger of the two, or of 1e-3 of the mean weight
/// for a contact that carries almost nothing).
fn assert_same_minimum(b: &Bed, a: &Equilibrium, c: &Equilibrium, what: &str) {
    let w = b.disks.iter().map(|d| d.m).sum::<f64>() / b.disks.len() as f64 * 9.8;
    let mut side = vec![false; b.disks.len()];
    for x in &a.contacts {
        side[x.i] = true;
        side[x.j] = true;
    }
    for x in a.wall_contacts.iter().filter(|x| x.wall != Wall::Bottom) {
        side[x.i] = true;
    }
    let (mut worst_x, mut worst_y) = (0.0f64, 0.0f64);
    for (k, (p, q)) in a.positions.iter().zip(&c.positions).enumerate() {
        let r = b.disks[k].r;
        worst_y = worst_y.max((p[1] - q[1]).abs() / r);
        if side[k] {
            worst_x = worst_x.max((p[0] - q[0]).abs() / r);
        }
    }
    assert!(
        worst_y <= 1e-9 && worst_x <= 1e-6,
        "{what}: heights differ by {worst_y:.2e} r, sideways by {worst_x:.2e} r"
    );
    eprintln!("{what}: heights agree to {worst_y:.2e} r, sideways to {worst_x:.2e} r");
    let force_close = |f: f64, g: f64| (f - g).abs() <= 1e-7 * f.abs().max(g.abs()).max(1e-3 * w);
    // Contacts are compared where they carry force: one at zero force (an
    // overlap of round-off, 1e-68 m measured) is the same minimum touched
    // or not. The floor is the force criterion's own absolute tolerance, so
    // every contact it could tell apart is matched, from either side.
    let floor = 1e-7 * 1e-3 * w;
    let pair_force = |eq: &Equilibrium, i: usize, j: usize| {
        eq.contacts
            .iter()
            .find(|x| (x.i, x.j) == (i, j))
            .map_or(0.0, |x| x.force)
    };
    let wall_force = |eq: &Equilibrium, i: usize, wall: Wall| {
        eq.wall_contacts
            .iter()
            .find(|x| (x.i, x.wall) == (i, wall))
            .map_or(0.0, |x| x.force)
    };
    for (p, q) in [(a, c), (c, a)] {
        for x in p.contacts.iter().filter(|x| x.force > floor) {
            let f = pair_force(q, x.i, x.j);
            assert!(force_close(x.force, f), "{what}: {x:?} vs {f}");
        }
        for x in p.wall_contacts.iter().filter(|x| x.force > floor) {
            let f = wall_force(q, x.i, x.wall);
            assert!(force_close(x.force, f), "{what}: {x:?} vs {f}");
        }
    }
}

/// A frictionless stage-1 bed rearranges by radii, and solvers started from
/// the stage-1 positions may settle in different minima (README, "contact":
/// measured). Inside one basin the minimum is unique: Newton's equilibrium
/// of a stage-1 bed, every disk moved by up to 1e-3 r (a hundred times the
/// overlaps), is the common start of all three solvers, and each must return
/// to the same minimum, pass `verify`, and agree with the others.
///
///
/// The minimum is unique in energy and forces but not fully in positions:
/// a floor disk touched by nothing but the floor slides freely (a zero
/// mode), and soft modes leave positions uncertain by (residual / stiffness)
/// (measured: 1e-7 r at a residual of 1e-9 m g; qp moved a free floor disk
/// by 0.09 r at equal energy). So positions are compared to 1e-9 r in
/// height and, sideways, only for disks with a side contact, to 1e-6 r.
fn solvers_return_to_one_minimum(n: usize, seed: u64) {
    let b = stage1_bed(n, seed);
    let settled = relax(&b, Model::Contact, SolverKind::Newton);
    assert_verifies(&b, &settled, Model::Contact);
    let mut start = settled.applied_to(&b, Model::None);
    start.contacts.clear();
    start.wall_contacts.clear();
    let mut rnd = jitter(seed);
    for d in &mut start.disks {
        d.x += 1e-3 * d.r * rnd();
        d.y += 1e-3 * d.r * rnd();
        // Stay inside the container: a disk pushed through a wall by the
        // jitter is another problem.
        d.x = d.x.clamp(d.r, start.container.width - d.r);
        d.y = d.y.max(d.r);
    }
    let sols: Vec<Equilibrium> = CONTACT_SOLVERS
        .iter()
        .map(|&s| relax(&start, Model::Contact, s))
        .collect();
    for (eq, solver) in sols.iter().zip(CONTACT_SOLVERS) {
        assert_verifies(&start, eq, Model::Contact);
        assert_same_minimum(&b, &settled, eq, &format!("{solver:?} vs the settled bed"));
    }
    assert_same_minimum(&b, &sols[1], &sols[2], "qp vs lbfgs");
}

#[test]
fn newton_lbfgs_and_qp_return_to_one_minimum_of_a_sixty_disk_stage1_bed() {
    solvers_return_to_one_minimum(60, 3);
}

/// Newton left this basin (3e-2 r, to another minimum) while its line
/// search still took steps that raised the energy beyond round-off (15 %
/// of the predicted decrease, throwing a squeezed disk 0.1 r off both its
/// supports).
#[test]
fn newton_lbfgs_and_qp_return_to_one_minimum_of_a_120_disk_stage1_bed() {
    solvers_return_to_one_minimum(120, 2);
}

/// The stage-1 settle that stalled under the round-off acceptance alone
/// (2000-iteration cap, residual 18 m g); Newton alone needed 1095
/// iterations (~23 s) once flat steps of at most 1e-3 of the smallest
/// radius were allowed, FIRE's rearrangement and 2 Newton iterations ~7 s.
#[test]
fn newton_settles_the_1000_disk_stage1_bed_of_seed_5() {
    let b = stage1_bed(1000, 5);
    let eq = relax(&b, Model::Contact, SolverKind::Newton);
    assert_verifies(&b, &eq, Model::Contact);
}

/// Cold starts: every solver takes a stage-1 bed through the same FIRE
/// continuation and converges from its end, so all three settle it into
/// one minimum (measured: 1e-14 r apart on 100-disk beds of seeds 1-4;
/// before, L-BFGS did not finish a 1000-disk bed in 120 s and qp ended
/// at its cap).
#[test]
fn newton_lbfgs_and_qp_settle_a_100_disk_stage1_bed_into_one_minimum() {
    let b = stage1_bed(100, 2);
    let sols: Vec<Equilibrium> = CONTACT_SOLVERS
        .iter()
        .map(|&s| relax(&b, Model::Contact, s))
        .collect();
    for (eq, solver) in sols.iter().zip(CONTACT_SOLVERS) {
        assert_eq!(eq.status, Status::Converged, "{solver:?}");
        assert_verifies(&b, eq, Model::Contact);
        assert!(
            eq.diagnostics["fire_steps"].as_u64().unwrap() > 0,
            "{solver:?}"
        );
    }
    assert_same_minimum(&b, &sols[0], &sols[1], "qp vs newton");
    assert_same_minimum(&b, &sols[0], &sols[2], "lbfgs vs newton");
}

/// A bed Newton alone left at its 2000-iteration cap (residual 145 m g):
/// with FIRE doing the rearrangement of each stiffness stage it converges
/// (~26 s, 3 Newton iterations).
#[test]
fn newton_settles_the_3000_disk_stage1_bed_of_seed_1() {
    let b = stage1_bed(3000, 1);
    let eq = relax(&b, Model::Contact, SolverKind::Newton);
    assert_eq!(eq.status, Status::Converged);
    assert_verifies(&b, &eq, Model::Contact);
    let fire = eq.diagnostics["fire_steps"].as_u64().expect("fire steps");
    assert!(
        fire > 0 && eq.iterations < 20,
        "{fire} FIRE steps, {} Newton iterations",
        eq.iterations
    );
}

/// FIRE alone drops a disk from three radii above the floor onto it: the
/// overlap of the rest it finds is m g / k_n to the residual it was asked for.
#[test]
fn fire_drops_a_disk_onto_the_floor_and_rests_at_m_g_over_k_n() {
    use granpack::equilibrium::energy::Energy;
    use granpack::equilibrium::fire::{FireSettings, minimise};
    let r = 2.5e-4;
    let b = bed(4.0 * r, vec![disk(2.0 * r, 4.0 * r, r, [B, B])]);
    let e = Energy::contact(&b);
    let tol = 1e-6;
    let out = minimise(
        &e,
        vec![0.0; 2],
        &FireSettings {
            tol,
            max_steps: 1_000_000,
        },
    );
    assert!(
        out.residual <= tol,
        "residual {:e} after {} steps",
        out.residual,
        out.steps
    );
    let settle = mass(r) * 9.8 / b.material.k_n;
    let overlap = r - (4.0 * r + out.u[1]);
    assert!(
        (overlap - settle).abs() <= 2.0 * tol * settle,
        "{overlap:e} vs {settle:e}"
    );
    assert!(out.u[0].abs() <= 1e-12 * r, "{:e}", out.u[0]);
}

#[path = "common/derivatives.rs"]
mod derivatives;

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    #[test]
    fn contact_gradient_and_hessian_match_central_differences((b, u) in derivatives::small_bed()) {
        let e = granpack::equilibrium::energy::Energy::contact(&b);
        derivatives::check(&e, &u)?;
    }

    /// FIRE's plain-double gradient is the double-double one up to round-off
    /// of absolute coordinates (eps k_n times the bed's size).
    #[test]
    fn the_plain_gradient_matches_the_exact_one((b, u) in derivatives::small_bed()) {
        let e = granpack::equilibrium::energy::Energy::contact(&b);
        let (mut exact, mut plain) = (vec![0.0; u.len()], vec![0.0; u.len()]);
        e.gradient(&u, &mut exact);
        e.gradient_plain(&u, &mut plain);
        let size = b.container.width + b.disks.iter().map(|d| d.y + d.r).fold(0.0, f64::max);
        let floor = 64.0 * f64::EPSILON * e.k * size;
        for (a, c) in exact.iter().zip(&plain) {
            proptest::prop_assert!((a - c).abs() <= floor + 1e-12 * a.abs(), "{a:e} vs {c:e}");
        }
    }
}

#[test]
fn the_rigid_limit_holds_a_disk_in_a_pocket_with_m_g_over_two_cos_a_and_no_overlap() {
    let (r, a) = (2.5e-4, 35f64.to_radians());
    let wgt = mass(r) * 9.8;
    let b = pocket(r, a);
    let eq = relax(&b, Model::Rigid, SolverKind::Qp);
    let pair: Vec<_> = eq.contacts.iter().collect();
    assert_eq!(pair.len(), 2, "{}", eq.diagnostics);
    for c in pair {
        assert!(close(c.force, wgt / (2.0 * a.cos()), 1e-7), "{c:?}");
        assert!(c.overlap.abs() <= 1e-9 * r, "{c:?}");
    }
}

#[test]
fn the_rigid_limit_carries_i_m_g_down_a_column() {
    let (n, r) = (6, 3e-4);
    let w = mass(r) * 9.8;
    let b = column(n, r);
    let eq = relax(&b, Model::Rigid, SolverKind::Qp);
    for c in &eq.contacts {
        let from_top = n - 1 - c.i.min(c.j);
        assert!(close(c.force, from_top as f64 * w, 1e-7), "{c:?}");
    }
    let floor: Vec<_> = eq
        .wall_contacts
        .iter()
        .filter(|c| c.wall == Wall::Bottom)
        .collect();
    assert!(close(floor[0].force, n as f64 * w, 1e-7));
}

/// The rigid limit of a stage-1 bed: FIRE settles the soft bed, the LPs
/// remove its overlaps (~1e-5 r). Converged, verified, nothing penetrating
/// beyond 1e-9 r, every contact that carries a force touching to within
/// 1e-9 r (on the session-start code of session 18, `generate` on the same
/// bed listed contacts up to 5.2e-5 r apart: the last step had moved the
/// bed by more than its linearisation holds), and
/// its centre of mass above the contact model's, by
/// less than 1e-3 r (the same rearrangement; the two equilibria differ by up to
/// ~1e-2 r along the bed's soft modes). Before the FIRE start the
/// 1000-disk bed ended at the 500-step cap.
#[test]
fn the_rigid_limit_of_a_1000_disk_stage1_bed_is_the_settled_soft_bed_without_overlaps() {
    let b = stage1_bed(1000, 1);
    let rigid = relax(&b, Model::Rigid, SolverKind::Qp);
    assert_verifies(&b, &rigid, Model::Rigid);
    let pen = rigid.diagnostics["max_penetration_over_r"]
        .as_f64()
        .unwrap();
    assert!(pen <= 1e-9, "penetration {pen:e} r");
    for c in &rigid.contacts {
        let r = b.disks[c.i].r.min(b.disks[c.j].r);
        assert!(c.overlap.abs() <= 1e-9 * r, "{c:?} does not touch");
    }
    for c in &rigid.wall_contacts {
        let r = b.disks[c.i].r;
        assert!(c.overlap.abs() <= 1e-9 * r, "{c:?} does not touch");
    }
    let soft = relax(&b, Model::Contact, SolverKind::Newton);
    let mass: f64 = b.disks.iter().map(|d| d.m).sum();
    let rmean = b.disks.iter().map(|d| d.r).sum::<f64>() / b.disks.len() as f64;
    let height = |eq: &Equilibrium| -> f64 {
        b.disks
            .iter()
            .zip(&eq.positions)
            .map(|(d, p)| d.m * p[1])
            .sum::<f64>()
            / mass
    };
    let dh = (height(&rigid) - height(&soft)) / rmean;
    // Measured: 6.4e-4 r higher (the soft bed's overlaps, summed up a column).
    assert!(dh > 0.0 && dh <= 1e-3, "centres of mass differ by {dh:e} r");
}
