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

#[path = "common/derivatives.rs"]
mod derivatives;

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    #[test]
    fn bonded_gradient_and_hessian_match_central_differences((b, u) in derivatives::small_bed(), walls in proptest::bool::ANY) {
        let e = granpack::equilibrium::energy::Energy::bonded(&b, walls);
        derivatives::check(&e, &u)?;
    }
}
