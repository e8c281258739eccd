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
    let s = settings(model);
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

/// Stage-2 timings and iterations by hand:
/// `GRANPACK_N=1000 GRANPACK_MODEL=contact GRANPACK_SOLVER=newton cargo test --release --test contact timing -- --ignored --nocapture`
/// (models `contact`, `rigid`, `bonded`, `bonded-walls`; solvers `newton`, `lbfgs`, `qp`).
#[test]
#[ignore]
fn timing() {
    let n: usize = std::env::var("GRANPACK_N")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1000);
    let model_name = std::env::var("GRANPACK_MODEL").unwrap_or_default();
    let model = match model_name.as_str() {
        "rigid" => Model::Rigid,
        "bonded" | "bonded-walls" => Model::Bonded,
        _ => Model::Contact,
    };
    let solver = match std::env::var("GRANPACK_SOLVER").as_deref() {
        Ok("lbfgs") => SolverKind::Lbfgs,
        Ok("qp") => SolverKind::Qp,
        _ => SolverKind::Newton,
    };
    let b = stage1_bed(n, 1);
    let t = std::time::Instant::now();
    let eq = equilibrium::relax(
        &b,
        &EquilibriumSettings {
            model,
            solver: Some(solver),
            bonded_walls: model_name == "bonded-walls",
            ..Default::default()
        },
    )
    .unwrap();
    let dt = t.elapsed().as_secs_f64();
    let res = balance::residuals(&eq.applied_to(&b, model)).max();
    println!(
        "N={n} model={model:?} solver={solver:?} time_s={dt:.3} iterations={} status={:?} residual={res:e} contacts={} diag={}",
        eq.iterations,
        eq.status,
        eq.contacts.len(),
        eq.diagnostics
    );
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
