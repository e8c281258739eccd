//! The frictional model against closed forms, and its two solvers against
//! each other.

use granpack::balance;
use granpack::bed::{Bed, Disk, Material, Model, Provenance, SCHEMA};
use granpack::equilibrium::{Equilibrium, EquilibriumSettings, SolverKind, Status, frictional};
use granpack::pipeline::GenerateSettings;
use granpack::{Container, Support, Wall};

const R: f64 = 1e-3;

/// A stage-1 bed built by hand: `(x, y, r, supports)`, masses from the
/// material's density (sphere model).
fn bed(width: f64, material: Material, disks: &[(f64, f64, f64, [Support; 2])]) -> Bed {
    Bed {
        schema: SCHEMA.into(),
        provenance: Provenance::default(),
        container: Container { width },
        material,
        model: Model::None,
        disks: disks
            .iter()
            .map(|&(x, y, r, supports)| Disk {
                x,
                y,
                r,
                m: material.mass.mass(r, material.density),
                supports,
                theta: None,
            })
            .collect(),
        contacts: vec![],
        wall_contacts: vec![],
        metrics: Default::default(),
    }
}

fn material(mu: f64) -> Material {
    Material {
        mu,
        ..Material::default()
    }
}

fn solve(b: &Bed, solver: SolverKind) -> Equilibrium {
    frictional::solve(b, &EquilibriumSettings::default(), solver).expect("valid input")
}

fn residual(b: &Bed, eq: &Equilibrium) -> f64 {
    balance::residuals(&eq.applied_to(b, Model::Frictional)).max()
}

/// Converged, balanced to the tolerance, every loaded overlap `f_n / k_n`
/// from the final positions, and every force inside its cone.
fn assert_sound(b: &Bed, eq: &Equilibrium) {
    assert_eq!(eq.status, Status::Converged, "{:#}", eq.diagnostics);
    let res = residual(b, eq);
    assert!(res <= 1e-9, "residual {res:e}");
    let k_n = b.material.k_n;
    let mu = b.material.mu;
    let pairs = eq.contacts.iter().map(|c| {
        let r = b.disks[c.i].r.min(b.disks[c.j].r);
        (c.overlap, c.force, c.tangential, r)
    });
    let walls = eq
        .wall_contacts
        .iter()
        .map(|c| (c.overlap, c.force, c.tangential, b.disks[c.i].r));
    for (ov, f, t, r) in pairs.chain(walls) {
        assert!(f >= 0.0);
        assert!(
            t.abs() <= mu * f * (1.0 + 1e-12) + 1e-300,
            "cone: {t} vs {}",
            mu * f
        );
        // verify's tolerance: 1e-6 of the force plus the rounding of the overlap.
        let f_tol = 1e-6 * f + k_n * 1e-12 * r;
        if f > 0.0 {
            assert!((ov * k_n - f).abs() <= f_tol, "overlap {ov} force {f}");
        } else {
            assert!(ov * k_n <= f_tol, "open contact overlaps by {ov}");
        }
    }
}

/// The relaxed bed, as written to a file, passes `verify`.
fn assert_verifies(b: &Bed, eq: &Equilibrium) {
    let mut relaxed = eq.applied_to(b, Model::Frictional);
    relaxed.metrics = granpack::metrics::measure(&relaxed);
    let report = granpack::verify::verify(&relaxed, &Default::default());
    assert!(report.violations.is_empty(), "{}", report.summary());
}

/// `(sin a, cos a)` of the angle between the line of centres `i -> j` and the vertical.
fn half_angle_frame(eq: &Equilibrium, i: usize, j: usize) -> (f64, f64) {
    let (p, q) = (eq.positions[i], eq.positions[j]);
    let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
    let d = dx.hypot(dy);
    (dx.abs() / d, dy / d)
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-300)
}

fn wall(eq: &Equilibrium, i: usize, w: Wall) -> (f64, f64) {
    eq.wall_contacts
        .iter()
        .find(|c| c.i == i && c.wall == w)
        .map(|c| (c.force, c.tangential))
        .unwrap_or((0.0, 0.0))
}

fn pair(eq: &Equilibrium, i: usize, j: usize) -> (f64, f64) {
    eq.contacts
        .iter()
        .find(|c| c.i == i && c.j == j)
        .map(|c| (c.force, c.tangential))
        .expect("listed contact")
}

#[test]
fn one_disk_on_the_floor_overlaps_by_its_weight_over_k_n_without_friction() {
    let b = bed(
        10.0 * R,
        material(0.5),
        &[(5.0 * R, R, R, [Support::Wall(Wall::Bottom); 2])],
    );
    for solver in [SolverKind::Qp, SolverKind::Admm] {
        let eq = solve(&b, solver);
        assert_sound(&b, &eq);
        let mg = b.disks[0].m * b.material.g;
        let c = &eq.wall_contacts[0];
        assert!(close(c.force, mg, 1e-12), "{} vs {mg}", c.force);
        assert!(close(c.overlap, mg / b.material.k_n, 1e-9));
        assert!(c.tangential.abs() <= 1e-12 * mg);
        assert!((eq.positions[0][0] - 5.0 * R).abs() < 1e-15);
    }
}

/// Two floor disks of radius `R` against the walls of a box `4R` wide, a
/// disk of radius `r` in their pocket.
fn pocket(mu: f64, r: f64) -> Bed {
    let h = ((R + r).powi(2) - R * R).sqrt();
    bed(
        4.0 * R,
        material(mu),
        &[
            (
                R,
                R,
                R,
                [Support::Wall(Wall::Left), Support::Wall(Wall::Bottom)],
            ),
            (
                3.0 * R,
                R,
                R,
                [Support::Disk(0), Support::Wall(Wall::Right)],
            ),
            (2.0 * R, R + h, r, [Support::Disk(0), Support::Disk(1)]),
        ],
    )
}

#[test]
fn frictionless_disk_in_a_symmetric_pocket_takes_half_its_weight_over_cos_a_per_contact() {
    let b = pocket(0.0, 0.7 * R);
    let (m_top, m_floor) = (b.disks[2].m, b.disks[0].m);
    let g = b.material.g;
    for solver in [SolverKind::Qp, SolverKind::Admm] {
        let eq = solve(&b, solver);
        assert_sound(&b, &eq);
        // The angle from the final (deformed) positions: balance holds there.
        let (sin_a, cos_a) = half_angle_frame(&eq, 0, 2);
        let f = m_top * g / (2.0 * cos_a);
        for (i, j) in [(0, 2), (1, 2)] {
            let (fn_, ft) = pair(&eq, i, j);
            assert!(close(fn_, f, 1e-9), "{fn_} vs {f}");
            assert_eq!(ft, 0.0);
        }
        // The floor disks are wedged apart: their contact opens, the walls
        // take the horizontal push and the floor the weight above.
        assert_eq!(pair(&eq, 0, 1).0, 0.0);
        for (i, w) in [(0, Wall::Left), (1, Wall::Right)] {
            assert!(close(wall(&eq, i, w).0, f * sin_a, 1e-9));
            assert!(close(
                wall(&eq, i, Wall::Bottom).0,
                m_floor * g + f * cos_a,
                1e-9
            ));
        }
    }
}

#[test]
fn pocket_with_little_friction_slides_at_the_cone_on_the_top_contacts() {
    let b = pocket(0.1, 0.7 * R);
    let qp = solve(&b, SolverKind::Qp);
    let admm = solve(&b, SolverKind::Admm);
    assert_sound(&b, &qp);
    assert_sound(&b, &admm);
    let mut binding = 0;
    for (i, j) in [(0, 2), (1, 2)] {
        let (fq, tq) = pair(&qp, i, j);
        let (fa, ta) = pair(&admm, i, j);
        assert!(close(fq, fa, 1e-9) && close(tq, ta, 1e-9));
        if close(ta.abs(), 0.1 * fa, 1e-12) {
            binding += 1;
        }
    }
    assert_eq!(binding, 2, "{:?}", admm.contacts);
}

/// Equal disks: two on the floor touching, one on top (a = 30 deg).
fn pyramid(mu: f64) -> Bed {
    let x0 = 5.0 * R;
    bed(
        20.0 * R,
        material(mu),
        &[
            (x0, R, R, [Support::Wall(Wall::Bottom); 2]),
            (
                x0 + 2.0 * R,
                R,
                R,
                [Support::Disk(0), Support::Wall(Wall::Bottom)],
            ),
            (
                x0 + R,
                R + 3f64.sqrt() * R,
                R,
                [Support::Disk(0), Support::Disk(1)],
            ),
        ],
    )
}

#[test]
fn three_disk_pyramid_matches_the_hand_solution() {
    // Statically determinate once the floor contact of the two bottom
    // disks opens: the top disk's contacts carry f = m g / 2 and friction
    // (m g / 2) tan 15 deg; the floor carries m g + m g / 2 under each.
    let b = pyramid(0.5);
    let m = b.disks[0].m;
    let g = b.material.g;
    let f = m * g / 2.0;
    for solver in [SolverKind::Qp, SolverKind::Admm] {
        let eq = solve(&b, solver);
        assert_sound(&b, &eq);
        // tan(a / 2) = sin a / (1 + cos a), a from the final positions (~30 deg).
        let (sin_a, cos_a) = half_angle_frame(&eq, 0, 2);
        let s = f * sin_a / (1.0 + cos_a);
        let (fl, tl) = pair(&eq, 0, 2);
        let (fr, tr) = pair(&eq, 1, 2);
        assert!(close(fl, f, 1e-9) && close(fr, f, 1e-9), "{fl} {fr} vs {f}");
        assert!(
            close(tl, -s, 1e-9) && close(tr, s, 1e-9),
            "{tl} {tr} vs {s}"
        );
        assert_eq!(pair(&eq, 0, 1).0, 0.0);
        for i in [0, 1] {
            let (n, t) = wall(&eq, i, Wall::Bottom);
            assert!(close(n, m * g + f, 1e-9));
            assert!(close(t.abs(), s, 1e-9));
        }
    }
}

#[test]
fn pyramid_below_tan_15_degrees_is_infeasible_with_a_certificate_naming_all_three_disks() {
    // Needs mu >= tan(a / 2) = 0.268 at the top contacts.
    let b = pyramid(0.25);
    for solver in [SolverKind::Qp, SolverKind::Admm] {
        let eq = solve(&b, solver);
        assert_eq!(eq.status, Status::Infeasible, "{:#}", eq.diagnostics);
        let d = &eq.diagnostics;
        assert_eq!(d["certificate_valid"], true, "{d:#}");
        assert_eq!(d["lp_confirmed"], true, "{d:#}");
        assert_eq!(d["infeasible_disks"], serde_json::json!([0, 1, 2]), "{d:#}");
    }
}

fn stage1_bed(n: usize, seed: u64) -> Bed {
    stage1_bed_of(n, seed, granpack::sizes::DistKind::default())
}

/// A stage-1 bed of `n` disks with radii from `dist` (defaults otherwise).
fn stage1_bed_of(n: usize, seed: u64, dist: granpack::sizes::DistKind) -> Bed {
    let s = GenerateSettings {
        seed,
        sizes: granpack::sizes::SizeSettings {
            dist,
            ..Default::default()
        },
        packing: granpack::front::PackingSettings {
            n: Some(n),
            ..Default::default()
        },
        ..Default::default()
    };
    granpack::pipeline::stage1(&s).expect("stage 1 packs")
}

/// Both routes converge, pass `verify`, and agree on every force and the
/// energy; returns the scalable route's equilibrium.
fn routes_agree(n: usize, seed: u64) -> Equilibrium {
    let b = stage1_bed(n, seed);
    let admm = solve(&b, SolverKind::Admm);
    let qp = solve(&b, SolverKind::Qp);
    for eq in [&admm, &qp] {
        assert_sound(&b, eq);
        assert_verifies(&b, eq);
    }
    assert!(
        close(admm.energy, qp.energy, 1e-6),
        "{} vs {}",
        admm.energy,
        qp.energy
    );
    assert_eq!(admm.contacts.len(), qp.contacts.len());
    let fmax = admm.contacts.iter().map(|c| c.force).fold(0.0, f64::max);
    for (a, q) in admm.contacts.iter().zip(&qp.contacts) {
        assert_eq!((a.i, a.j), (q.i, q.j));
        assert!((a.force - q.force).abs() <= 1e-6 * fmax);
        assert!((a.tangential - q.tangential).abs() <= 1e-6 * fmax);
    }
    for (a, q) in admm.wall_contacts.iter().zip(&qp.wall_contacts) {
        assert!((a.force - q.force).abs() <= 1e-6 * fmax);
        assert!((a.tangential - q.tangential).abs() <= 1e-6 * fmax);
    }
    admm
}

#[test]
fn admm_and_clarabel_agree_on_a_100_disk_stage1_bed() {
    routes_agree(100, 1);
}

#[test]
fn admm_and_clarabel_agree_on_a_1000_disk_stage1_bed() {
    routes_agree(1000, 1);
}

/// The re-linearisation route too (the support tree declines on this bed):
/// Clarabel's first solve and the interior point's polish to the same
/// classes, and the later steps follow the same path (measured: identical
/// forces; Clarabel's route ~40 s, the scalable one ~8 s).
#[test]
fn admm_and_clarabel_agree_on_a_3000_disk_bed_through_the_re_linearisation() {
    let eq = routes_agree(3000, 1);
    assert!(
        eq.diagnostics.get("support_tree_declined").is_some(),
        "{:#}",
        eq.diagnostics
    );
}

/// Beds on which the support tree declines (a disk wedged between supports
/// ~170 deg apart) go through the re-linearisation: warm-started
/// interior-point steps (inexact far from the end), the creep, then the
/// non-associated solve. They must converge and pass `verify` without
/// falling back to ADMM (the slow path: 35-70 s a step at 1e4 disks, where
/// the solve did not finish before).
fn converges_by_re_linearisation_without_admm(n: usize, seed: u64) -> Equilibrium {
    let eq = converges_by_re_linearisation(n, seed);
    let steps = step_log(&eq);
    assert!(
        steps.iter().all(|e| e.get("admm_iterations").is_none()),
        "{:#}",
        eq.diagnostics
    );
    eq
}

/// Converged and verified through the re-linearisation, whatever solved its steps.
fn converges_by_re_linearisation(n: usize, seed: u64) -> Equilibrium {
    let b = stage1_bed(n, seed);
    let eq = solve(&b, SolverKind::Admm);
    assert_sound(&b, &eq);
    let d = &eq.diagnostics;
    assert!(
        d["outer_iterations"].is_u64(),
        "not the re-linearisation: {d:#}"
    );
    assert_verifies(&b, &eq);
    eq
}

/// Measured 2.6e-11 (8.5e-11 before session 17).
#[test]
fn a_3000_disk_bed_converges_by_re_linearisation_without_admm() {
    let eq = converges_by_re_linearisation_without_admm(3000, GenerateSettings::default().seed);
    let r = eq.diagnostics["residual"].as_f64().expect("a residual");
    assert!(r <= 1e-10, "residual {r:e}");
}

/// Its last step's forces stand at the positions they were solved at,
/// balanced there to the solve's accuracy (measured 2.3e-13, 13 steps): the
/// solve ends there instead of moving by that step's increment. (A normal
/// Table-2 bed.)
#[test]
fn a_bed_whose_last_step_stands_unmoved_ends_there() {
    let b = stage1_bed_of(1000, 7532132519142351463, granpack::sizes::DistKind::Normal);
    let eq = converges_and_verifies(&b);
    let steps = step_log(&eq);
    let last = steps.last().expect("a step");
    assert_eq!(last["unmoved"], true, "{last:#}");
    let r = eq.diagnostics["residual"].as_f64().expect("a residual");
    assert!(r <= 1e-11, "residual {r:e}");
}

/// The bed on which Anderson's mixing, its history dropped at every other
/// step, held the residual near 5e-5 until the step cap (200 steps; plain
/// steps converge in 34). With the cool-down after a drop it converges in
/// ~35 steps, and the stall guard would end the mixing if it stalled again.
/// (Since session 15 one of its 21 steps, whose polishes from the interior
/// point's and from Clarabel's classes cycle, is settled by ADMM: 312
/// iterations.)
#[test]
fn the_2000_disk_bed_where_the_mixing_stalled_converges() {
    let eq = converges_by_re_linearisation(2000, 1);
    let steps = eq.diagnostics["outer_iterations"].as_u64().expect("steps");
    assert!(steps < 100, "{steps} steps: {:#}", eq.diagnostics);
}

/// About 11 s of stage 2 in release on this 2-core machine (session 21).
#[test]
fn a_10000_disk_bed_converges_by_re_linearisation_without_admm() {
    converges_by_re_linearisation_without_admm(10_000, GenerateSettings::default().seed);
}

/// A polydisperse bed with a light disk that is nearly a mechanism (one
/// sticking contact at 97 % of its cone, one sliding): its polish settles
/// but balances only to the round-off floor of the solve (2e-9 of the
/// disk's weight), which used to send the step to ADMM and end the bed at
/// the iteration cap. The step now stands and the bed converges.
#[test]
fn a_polish_at_its_round_off_floor_does_not_end_at_the_admm_cap() {
    let b = stage1_bed_of(2000, 1, granpack::sizes::DistKind::Exponential);
    let eq = solve(&b, SolverKind::Admm);
    assert_sound(&b, &eq);
    assert_verifies(&b, &eq);
}

/// Two floor disks of radius `R` in the corners of a box `4R` wide and a
/// disk of radius `r` on the left one, against the left wall.
fn wall_column(mu: f64, r: f64) -> Bed {
    let y = R + ((R + r).powi(2) - (r - R).powi(2)).sqrt();
    bed(
        4.0 * R,
        material(mu),
        &[
            (
                R,
                R,
                R,
                [Support::Wall(Wall::Left), Support::Wall(Wall::Bottom)],
            ),
            (
                3.0 * R,
                R,
                R,
                [Support::Wall(Wall::Bottom), Support::Wall(Wall::Right)],
            ),
            (r, y, r, [Support::Wall(Wall::Left), Support::Disk(0)]),
        ],
    )
}

/// Stage 1's wall-lean rule (`front::WALL_LEAN`): a disk on a disk at a side
/// wall whose centre is farther from the wall than the support's (a larger
/// disk on a smaller one) cannot stand when mu < 1 (the wall's friction
/// must balance the torque of the support's friction, which must exceed the
/// wall's push); leaning on the wall it stands; with mu > 1 it stands either
/// way.
#[test]
fn a_disk_on_a_wall_column_stands_leaning_on_the_wall_and_falls_leaning_away_below_mu_1() {
    let lean = 1e-3 * R;
    for solver in [SolverKind::Qp, SolverKind::Admm] {
        for mu in [0.577, 0.95] {
            let away = wall_column(mu, R + lean);
            let eq = solve(&away, solver);
            assert_eq!(eq.status, Status::Infeasible, "{:#}", eq.diagnostics);
            assert_eq!(eq.diagnostics["falling_disks"], serde_json::json!([2]));
        }
        let on = wall_column(0.577, R - lean);
        assert_sound(&on, &solve(&on, solver));
        let rough = wall_column(1.2, R + lean);
        assert_sound(&rough, &solve(&rough, solver));
    }
}

/// A 1000-disk stage-1 bed with bimodal (bernoulli) radii.
fn bernoulli_stage1_bed(seed: u64) -> Bed {
    stage1_bed_of(1000, seed, granpack::sizes::DistKind::Bernoulli)
}

/// `infeasible` claims that the packing cannot stand, so it is reported only
/// when the linearisation about the stage-1 geometry has no admissible
/// forces. Here a disk stands exactly above an equal one at the right wall
/// (what stage 1 no longer builds, `front::WALL_LEAN`): admissible with its
/// wall contact idle. A big corner disk pushes the lower one into the wall,
/// which moves it by its overlap, so the upper one leans away from the wall
/// in the moved bed and no forces hold it there: a failure to find the
/// equilibrium, with the certificate kept aside.
#[test]
fn infeasibility_found_after_the_bed_has_moved_is_a_failure_not_a_verdict_on_the_packing() {
    let big = 3.0 * R;
    let width = 6.5 * R;
    let (xb, yb) = (
        width - R,
        big + ((big + R).powi(2) - (width - R - big).powi(2)).sqrt(),
    );
    let b = bed(
        width,
        material(0.577),
        &[
            (
                big,
                big,
                big,
                [Support::Wall(Wall::Left), Support::Wall(Wall::Bottom)],
            ),
            (xb, yb, R, [Support::Disk(0), Support::Wall(Wall::Right)]),
            (
                xb,
                yb + 2.0 * R,
                R,
                [Support::Disk(1), Support::Wall(Wall::Right)],
            ),
        ],
    );
    let eq = solve(&b, SolverKind::Admm);
    let d = &eq.diagnostics;
    assert_eq!(eq.status, Status::NumericalFailure, "{d:#}");
    assert!(
        d["outer_iterations"].as_u64().is_some_and(|k| k > 1),
        "{d:#}"
    );
    assert_eq!(
        d["late_certificate"]["falling_disks"],
        serde_json::json!([2]),
        "{d:#}"
    );
    // Leaning on the wall by 2e-3 of its radius, it stands.
    let mut lean = b.clone();
    let r = R * (1.0 - 2e-3);
    lean.disks[2].r = r;
    lean.disks[2].m = lean.material.mass.mass(r, lean.material.density);
    lean.disks[2].x = width - r;
    lean.disks[2].y = yb + ((R + r).powi(2) - (R - r).powi(2)).sqrt();
    assert_sound(&lean, &solve(&lean, SolverKind::Admm));
}

/// On this bimodal bed one light disk (40 um) sits on a light disk at 39
/// degrees from the vertical and under the overhang of a heavy one (its
/// other stage-1 support, whose contact pushes it down): it cannot stand at
/// mu = tan 30 deg on its stage-1 contacts and near pairs within 1e-3 of the
/// smallest radius. The mechanism's work is ~1e-4 of the bed's weight (the
/// disk weighs 2e-3 of the mean), too small for a test against the whole
/// load, so the Farkas LP's direction is checked directly; the certificate
/// names the falling disk apart from those that only roll. With the near
/// pairs up to 2e-2 it stands (on disks 515 and 516): since session 22 that
/// retry's first step, where the interior point's iterate is too coarse for
/// an inexact step (merit 1.3e-6 after 43 iterations, against 1e-7) and the
/// polish settles neither from its classes nor from Clarabel's, is taken
/// inexact from Clarabel's forces. It used to run to ADMM's cap, and the bed
/// was reported `infeasible`.
#[test]
fn a_light_disk_that_cannot_stand_on_its_near_contacts_is_certified_and_stands_a_little_farther() {
    let b = bernoulli_stage1_bed(16_490_336_266_968_443_936);
    let eq = converges_and_verifies(&b);
    let d = &eq.diagnostics["wider_near_pairs"]["certificate_at_near_gap"];
    assert_eq!(d["certificate_valid"], true, "{d:#}");
    assert_eq!(d["lp_confirmed"], true, "{d:#}");
    assert_eq!(d["falling_disks"], serde_json::json!([517]), "{d:#}");
    let light = b.disks[517].r;
    assert!(light < 1.1 * b.disks.iter().map(|d| d.r).fold(f64::INFINITY, f64::min));
    let on = b.disks[517].supports;
    let above = on.iter().any(|s| match s {
        granpack::bed::Support::Disk(j) => b.disks[*j].y > b.disks[517].y,
        _ => false,
    });
    assert!(above, "one support is above the disk's centre: {on:?}");
}

/// On this 200-disk bimodal bed two light disks cannot stand on their
/// stage-1 contacts and near pairs within 1e-3 of the smallest radius (a
/// checked certificate), but can after slipping onto neighbours up to 2e-2
/// of it away: the solve with the wider near pairs converges, passes
/// `verify`, and keeps the first certificate in its diagnostics.
#[test]
fn a_bed_that_cannot_stand_on_its_near_contacts_stands_on_neighbours_a_little_farther() {
    let b = stage1_bed_of(200, 6, granpack::sizes::DistKind::Bernoulli);
    let eq = solve(&b, SolverKind::Admm);
    assert_sound(&b, &eq);
    assert_verifies(&b, &eq);
    let wide = &eq.diagnostics["wider_near_pairs"];
    assert_eq!(wide["near_gap"], 2e-2, "{wide:#}");
    let cert = &wide["certificate_at_near_gap"];
    assert_eq!(cert["certificate_valid"], true, "{cert:#}");
    assert_eq!(
        cert["falling_disks"],
        serde_json::json!([84, 156]),
        "{cert:#}"
    );
}

/// The default solver converges on `b` to the tolerance, and `verify`'s
/// checks pass.
fn converges_and_verifies(b: &Bed) -> Equilibrium {
    let eq = solve(b, SolverKind::Admm);
    assert_eq!(eq.status, Status::Converged, "{:#}", eq.diagnostics);
    let res = residual(b, &eq);
    assert!(res <= 1e-9, "residual {res:e}");
    assert_verifies(b, &eq);
    eq
}

/// A Table 2 bernoulli bed whose re-linearisation took only inexact steps
/// and wandered (residual 0.02-0.37 m g for 180 steps, light floor disks
/// rolled 0.24 r by the interior point's arbitrary multipliers along their
/// rolling modes) until the step cap: with those steps bounded by the
/// iterations' shift it converges (140 steps, ~10 s). Checked against
/// `verify`'s tolerances: one contact's friction (disks 400 and 427)
/// exceeds `mu f_n` by 4.9e-12 of it, within verify's 1e-9 but above
/// `assert_sound`'s 1e-12.
/// It is also the bed that needs the compatible increment to hold open
/// contacts at touching: without that hold one disk was pushed into
/// another by 0.126 r and the bed ended at the ADMM cap.
#[test]
fn a_bimodal_bed_whose_inexact_steps_wandered_converges() {
    converges_and_verifies(&bernoulli_stage1_bed(3840741419012094145));
}

/// With Clarabel as the solver (`--solver qp`, the reference), a step whose
/// polish does not settle from Clarabel's classes is taken inexact, as the
/// interior point's is by default: far from the final geometry always,
/// nearer it up to five times a solve. On the first of these bernoulli
/// Table-2 beds the route ended in `numerical-failure` at the first such
/// polish. The second cannot stand on its stage-1 contacts and near pairs
/// (certified); its retry with the wider near pairs failed the same way, so
/// the route reported `infeasible` where the default one converges. The
/// third failed nearer the end (residual 2.1e-5). All three converge now
/// (14, 35 and 23 steps).
#[test]
fn the_clarabel_route_takes_an_inexact_step_where_its_polish_does_not_settle() {
    for seed in [
        15040563541741120241,
        128728123335686875,
        8196980753821780235,
    ] {
        let b = bernoulli_stage1_bed(seed);
        let eq = solve(&b, SolverKind::Qp);
        assert_eq!(
            eq.status,
            Status::Converged,
            "seed {seed}: {:#}",
            eq.diagnostics
        );
        let res = residual(&b, &eq);
        assert!(res <= 1e-9, "seed {seed}: residual {res:e}");
        assert_verifies(&b, &eq);
        let inexact = step_log(&eq)
            .iter()
            .filter(|e| e.get("clarabel_linear_residual").is_some())
            .count();
        assert!(inexact > 0, "seed {seed}: no inexact Clarabel step");
    }
}

/// Table 2's bernoulli run 19: rows of light disks on the floor beside
/// heavy ones, each light disk free to roll. The polish used to close an
/// open contact between two of them as a sticking one, which locks their
/// rolling and made it carry hundreds of their weights; every polish
/// cascaded and the bed ended at the 200-step cap (residual 1.4e-4). The
/// frictionless guard lets the row roll aside (`problem::polish`).
#[test]
fn a_bimodal_bed_whose_light_floor_disks_roll_aside_converges() {
    converges_and_verifies(&bernoulli_stage1_bed(16312908901713405192));
}

/// Table 2's bernoulli runs 16 and 18 ended at the 200-step cap from
/// session 9 to 14 (residuals 3.6e-2 and 0.18 m g), taking the convex
/// program's increments, which dilate every sliding contact by mu times
/// its slip. With the increment compatible with each step's forces (no
/// dilatancy) both converge.
#[test]
fn the_bimodal_beds_whose_dilated_contacts_let_a_light_disk_fall_converge() {
    converges_and_verifies(&bernoulli_stage1_bed(7532132519142351463));
    converges_and_verifies(&bernoulli_stage1_bed(2526727519677639171));
}

/// The default lognormal bed of 3000 disks has light disks wedged in wide
/// pockets (844 and 2845), both support contacts at the friction limit
/// with opposite slips: classed sliding, each is a near-mechanism, and no
/// polish of the interior point's classes or of Clarabel's balances it.
/// Below residual 1e-4 the step went to ADMM, which spent 19 428
/// iterations and the solve's iteration cap (`max-iterations`, residual
/// 3.3e-5). The interior point's own iterate now stands in for ADMM.
#[test]
fn a_lognormal_bed_with_light_disks_wedged_at_the_friction_limit_converges() {
    converges_and_verifies(&stage1_bed_of(
        3000,
        1,
        granpack::sizes::DistKind::Lognormal,
    ));
}

/// Converged and verified; returns the number of re-linearisation steps
/// and the non-associated tries (whether with the geometric term, whether
/// converged) from the step log.
fn steps_and_tries(b: &Bed) -> (u64, Vec<(bool, bool)>) {
    let eq = converges_and_verifies(b);
    let steps = eq.diagnostics["outer_iterations"].as_u64().expect("steps");
    let tries = nonassociated_tries(&eq)
        .iter()
        .map(|e| (e["geometric"] == true, e["converged"] == true))
        .collect();
    (steps, tries)
}

/// The solve's step log.
fn step_log(eq: &Equilibrium) -> &[serde_json::Value] {
    eq.diagnostics["steps"].as_array().expect("a step log")
}

/// The step log's non-associated tries.
fn nonassociated_tries(eq: &Equilibrium) -> Vec<&serde_json::Value> {
    step_log(eq)
        .iter()
        .filter(|e| e.get("gmres_iterations").is_some())
        .collect()
}

/// The non-associated solve is a Newton step (the geometric term in its
/// balance): on this exponential Table-2 bed its steps had cut the
/// residual a few times each and the bed took 60 steps; now 16 (30 with
/// session 20's threefold back-off, when one of them was a polish at its
/// round cap that left an open contact closed by 2e-14 m, which `verify`
/// failed until the compatible increment held it).
#[test]
fn the_newton_step_ends_the_creep_of_an_exponential_bed() {
    let b = stage1_bed_of(
        1000,
        17388166129998380965,
        granpack::sizes::DistKind::Exponential,
    );
    let (steps, tries) = steps_and_tries(&b);
    assert!(steps <= 40, "{steps} steps");
    assert!(tries.contains(&(true, true)), "{tries:?}");
}

/// A Newton step that raised the residual (4.6e-7 to 4.9e-7) is undone,
/// and the later tries go without the geometric term: the bed converges in
/// 32 steps. Without the undo every later try was a Newton step and it took
/// 54. (A uniform 1000-disk Table-2 bed, where the first such step went
/// from 3.8e-5 to 8.2e-3, had this case until session 22: 16 steps, 128
/// without the undo.)
#[test]
fn a_newton_step_that_raises_the_residual_is_undone() {
    let b = stage1_bed_of(2000, 6, granpack::sizes::DistKind::Uniform);
    let eq = converges_and_verifies(&b);
    let steps = step_log(&eq);
    assert!(steps.iter().any(|e| e.get("undone").is_some()));
    assert!(eq.diagnostics["outer_iterations"].as_u64().expect("steps") <= 40);
}

/// On this exponential Table-2 bed GMRES gives up on the first Newton
/// step's system (its restart cap, at residual 2.2e-6); the next try waits
/// for a tenfold fall and fails on its classes, the third converges: 22
/// steps. (Until session 22 the case was `--dist uniform --n 2000 --seed
/// 5`: 49 steps, 67 backing off threefold.)
#[test]
fn a_newton_step_that_gmres_gives_up_on_is_tried_again_after_a_tenfold_fall() {
    let b = stage1_bed_of(
        1000,
        3840741419012094145,
        granpack::sizes::DistKind::Exponential,
    );
    let eq = converges_and_verifies(&b);
    let steps = eq.diagnostics["outer_iterations"].as_u64().expect("steps");
    assert!(steps <= 30, "{steps} steps");
    let tries = nonassociated_tries(&eq);
    let gave_up = tries
        .iter()
        .position(|e| e.get("nonassociated_failure").is_some())
        .expect("a try GMRES gave up on");
    assert!(
        tries[gave_up + 1..]
            .iter()
            .any(|e| e["geometric"] == true && e["converged"] == true),
        "{tries:#?}"
    );
}

/// The default 2e4-disk bed cannot stand at mu = tan 30 deg: one light disk
/// near the top (19935) falls and three move with it. Clarabel certifies
/// that in 209 s (`--solver qp`, the same four disks, also with the wider
/// near pairs); the interior point's multipliers grow along the same
/// direction, and checking that growth as a certificate gives the verdict
/// in ~20 s, where the solve used to run ADMM to its cap (372-540 s,
/// `max-iterations`).
#[test]
fn the_interior_point_certifies_the_2e4_bed_that_cannot_stand() {
    let b = stage1_bed(20_000, 1);
    let eq = solve(&b, SolverKind::Admm);
    assert_eq!(eq.status, Status::Infeasible, "{:#}", eq.diagnostics);
    let d = &eq.diagnostics;
    assert_eq!(d["certificate_source"], "interior point");
    assert_eq!(d["certificate_valid"], true);
    assert_eq!(d["falling_disks"], serde_json::json!([19935]));
    assert_eq!(
        d["infeasible_disks"],
        serde_json::json!([19827, 19866, 19934, 19935])
    );
}

#[test]
fn a_stage1_bed_with_too_little_friction_is_infeasible_by_both_routes_with_a_confirmed_certificate()
{
    let mut b = stage1_bed(100, 1);
    b.material.mu = 0.05;
    for solver in [SolverKind::Qp, SolverKind::Admm] {
        let eq = solve(&b, solver);
        assert_eq!(eq.status, Status::Infeasible, "{:#}", eq.diagnostics);
        let d = &eq.diagnostics;
        assert_eq!(d["certificate_valid"], true, "{d:#}");
        assert_eq!(d["lp_confirmed"], true, "{d:#}");
        assert!(!d["infeasible_disks"].as_array().expect("listed").is_empty());
        assert!(eq.contacts.iter().all(|c| c.force == 0.0));
    }
}
