//! The `bonded` model (the paper's eq. 1): closed-form statics, derivatives
//! against finite differences, and its zero-energy modes detected.

use granpack::balance;
use granpack::bed::{Bed, Model};
use granpack::equilibrium::{self, Equilibrium, EquilibriumSettings, SolverKind, Status};

fn stage1_bed(n: usize, seed: u64) -> Bed {
    let mut s = granpack::pipeline::GenerateSettings {
        seed,
        ..Default::default()
    };
    s.packing.n = Some(n);
    granpack::pipeline::stage1(&s).unwrap()
}

fn relax(b: &Bed, solver: SolverKind, bonded_walls: bool) -> Equilibrium {
    let s = EquilibriumSettings {
        model: Model::Bonded,
        solver: Some(solver),
        bonded_walls,
        ..Default::default()
    };
    let eq = equilibrium::relax(b, &s).unwrap();
    let res = balance::residuals(&eq.applied_to(b, Model::Bonded)).max();
    assert!(res <= s.tol, "residual {res}: {}", eq.diagnostics);
    eq
}

fn diag(eq: &Equilibrium, key: &str) -> f64 {
    eq.diagnostics[key]
        .as_f64()
        .unwrap_or_else(|| panic!("no {key} in {}", eq.diagnostics))
}

#[test]
fn the_floor_sliding_zero_mode_of_a_small_stage1_bed_is_detected_and_reported() {
    let b = stage1_bed(30, 1);
    let eq = relax(&b, SolverKind::Newton, false);
    // As placed, a side wall would have to pull; let go, the bed has a
    // zero-energy motion (it slides on the frictionless floor)...
    assert!(
        diag(&eq, "stage1_walls_pulling") >= 1.0,
        "{}",
        eq.diagnostics
    );
    assert!(
        diag(&eq, "stage1_hessian_zero") >= 1.0,
        "{}",
        eq.diagnostics
    );
    // ...and the minimiser follows it: disks travel radii and pass through
    // disks they were not bonded to. Both are reported.
    assert!(diag(&eq, "max_displacement_over_r") > 1.0);
    assert!(diag(&eq, "new_overlaps") > 0.0);
    assert!(matches!(eq.status, Status::Converged | Status::ZeroModes));
    // The status follows the Hessian at the result.
    let singular = diag(&eq, "hessian_zero") + diag(&eq, "hessian_negative") > 0.0;
    assert_eq!(eq.status == Status::ZeroModes, singular);
}

#[test]
fn with_bonded_walls_the_same_bed_has_no_zero_modes() {
    let b = stage1_bed(30, 1);
    let eq = relax(&b, SolverKind::Newton, true);
    assert_eq!(eq.status, Status::Converged, "{}", eq.diagnostics);
    assert_eq!(diag(&eq, "stage1_hessian_zero"), 0.0);
    assert_eq!(diag(&eq, "hessian_zero"), 0.0);
    assert_eq!(diag(&eq, "hessian_negative"), 0.0);
    assert_eq!(diag(&eq, "new_overlaps"), 0.0);
    assert!(diag(&eq, "max_displacement_over_r") < 1e-2);
    // Two-sided springs: every stage-1 pair is listed, some of them pulling.
    assert_eq!(eq.contacts.len(), b.support_contacts().0.len());
}

#[test]
fn lbfgs_and_newton_agree_on_the_bonded_bed_with_bonded_walls() {
    let b = stage1_bed(30, 2);
    let a = relax(&b, SolverKind::Newton, true);
    let l = relax(&b, SolverKind::Lbfgs, true);
    let r = b.disks.iter().map(|d| d.r).fold(f64::INFINITY, f64::min);
    for (p, q) in a.positions.iter().zip(&l.positions) {
        assert!((p[0] - q[0]).abs() <= 1e-9 * r && (p[1] - q[1]).abs() <= 1e-9 * r);
    }
    for (c, d) in a.contacts.iter().zip(&l.contacts) {
        assert!((c.force - d.force).abs() <= 1e-7 * c.force.abs().max(1e-3 * b.disks[c.i].m * 9.8));
    }
}

mod derivatives {
    use granpack::bed::{Bed, Disk, Material, Metrics, Model, Provenance, SCHEMA, Support};
    use granpack::container::{Container, Wall};
    use granpack::equilibrium::energy::Energy;
    use proptest::prelude::*;

    /// 2-5 disks of radius 100-200 um crowded into 0.4 mm x 0.4 mm of a 1 mm
    /// box, each bonded (supported) to its predecessor and to disk 0.
    pub fn small_bed() -> impl Strategy<Value = (Bed, Vec<f64>)> {
        (2usize..6).prop_flat_map(|n| {
            (
                prop::collection::vec((2e-4..6e-4f64, 1.2e-4..5e-4f64, 1e-4..2e-4f64), n),
                prop::collection::vec(-2e-5..2e-5f64, 2 * n),
            )
                .prop_map(|(xyr, u)| {
                    let disks = xyr
                        .iter()
                        .enumerate()
                        .map(|(k, &(x, y, r))| Disk {
                            x,
                            y,
                            r,
                            m: 4.0 / 3.0 * std::f64::consts::PI * r.powi(3) * 2650.0,
                            supports: if k == 0 {
                                [Support::Wall(Wall::Bottom), Support::Wall(Wall::Left)]
                            } else {
                                [Support::Disk(0), Support::Disk(k - 1)]
                            },
                            theta: None,
                        })
                        .collect();
                    let bed = Bed {
                        schema: SCHEMA.into(),
                        provenance: Provenance::default(),
                        container: Container { width: 8e-4 },
                        material: Material::default(),
                        model: Model::None,
                        disks,
                        contacts: Vec::new(),
                        wall_contacts: Vec::new(),
                        metrics: Metrics::default(),
                    };
                    (bed, u)
                })
        })
    }

    /// Smallest |overlap| of any one-sided term: finite differences across a
    /// kink of max(0, o)^2 are meaningless, so such cases are skipped.
    fn kink_distance(e: &Energy, u: &[f64]) -> f64 {
        let n = e.n();
        let mut m = f64::INFINITY;
        for i in 0..n {
            for j in i + 1..n {
                m = m.min(e.pair_geometry(u, i, j).2.abs());
            }
            for w in Wall::ALL {
                m = m.min(e.wall_term(u, i, w).0.abs());
            }
        }
        m
    }

    /// Gradient and Hessian against central differences (energy differences
    /// in difference form; gradient differences for the Hessian).
    pub fn check(e: &Energy, u: &[f64]) -> Result<(), TestCaseError> {
        let n = u.len();
        let h = 1e-10;
        prop_assume!(kink_distance(e, u) > 1e3 * h);
        let mut g = vec![0.0; n];
        e.gradient(u, &mut g);
        let mut dense = vec![0.0; n * n];
        for (r, c, v) in e.hessian(u, true) {
            dense[r * n + c] += v;
            if r != c {
                dense[c * n + r] += v;
            }
        }
        let fscale = e.k * 1e-4;
        for k in 0..n {
            let mut du = vec![0.0; n];
            du[k] = h;
            let up = e.delta(u, &du);
            du[k] = -h;
            let down = e.delta(u, &du);
            let fd = (up - down) / (2.0 * h);
            prop_assert!(
                (fd - g[k]).abs() <= 1e-6 * (fscale + g[k].abs()),
                "dof {k}: fd {fd} vs {}",
                g[k]
            );
            let (mut gp, mut gm) = (vec![0.0; n], vec![0.0; n]);
            let mut up_u = u.to_vec();
            up_u[k] += h;
            e.gradient(&up_u, &mut gp);
            let mut dn_u = u.to_vec();
            dn_u[k] -= h;
            e.gradient(&dn_u, &mut gm);
            for r in 0..n {
                let fd = (gp[r] - gm[r]) / (2.0 * h);
                let an = dense[r * n + k];
                prop_assert!((fd - an).abs() <= 1e-5 * e.k, "H[{r},{k}]: fd {fd} vs {an}");
            }
        }
        Ok(())
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    #[test]
    fn bonded_gradient_and_hessian_match_central_differences((b, u) in derivatives::small_bed(), walls in proptest::bool::ANY) {
        let e = granpack::equilibrium::energy::Energy::bonded(&b, walls);
        derivatives::check(&e, &u)?;
    }
}
