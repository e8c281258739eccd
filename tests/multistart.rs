//! Multiple equilibria of one packing: frictional has several, one per
//! loading path (each step's convex program has unique forces, the springs'
//! history does not), bonded (the paper's eq. 1) has several too.

use granpack::Model;
use granpack::equilibrium::{EquilibriumSettings, SolverKind};
use granpack::multistart::{MultistartSettings, default_amplitude, run};
use granpack::pipeline::{GenerateSettings, stage1};

fn packing(n: usize) -> granpack::Bed {
    let mut s = GenerateSettings::default();
    s.packing.n = Some(n);
    s.equilibrium.model = Model::None;
    stage1(&s).unwrap()
}

/// A frictional study of the 30-disk packing in which every start converges.
fn frictional_study(
    starts: usize,
    amplitude: f64,
) -> (granpack::multistart::MultistartReport, MultistartSettings) {
    let settings = MultistartSettings {
        starts,
        amplitude,
        equilibrium: EquilibriumSettings {
            model: Model::Frictional,
            ..Default::default()
        },
        ..Default::default()
    };
    let report = run(&packing(30), &settings).unwrap();
    assert_eq!(report.failed + report.unconverged, 0, "{report:?}");
    (report, settings)
}

/// Frictional starts are loading paths: the re-linearisation from displaced
/// disks, its friction springs unstretched there. Each converges to a
/// verified equilibrium of the same packing; they differ (the tangential
/// springs carry the path), and the default solve's, the support tree's
/// statically admissible forces of least complementary energy, has the
/// least energy of all (measured on this 30-disk packing: 4 distinct
/// equilibria from 4 starts, energies 4.56e-14 to 6.57e-14 J).
#[test]
fn frictional_starts_are_loading_paths_to_distinct_equilibria() {
    let (report, settings) = frictional_study(4, default_amplitude(Model::Frictional));
    assert!(report.equilibria.len() >= 2, "{:?}", report.equilibria);
    let least = report
        .equilibria
        .iter()
        .find(|e| e.first_start == 0)
        .unwrap();
    for (e, b) in report.equilibria.iter().zip(&report.beds) {
        let v = granpack::verify::verify(b, &Default::default());
        assert!(v.violations.is_empty(), "{}", v.summary());
        assert!(
            e.energy >= least.energy * (1.0 - 1e-9),
            "{e:?} below {least:?}"
        );
        assert!(e.max_displacement_over_r < 1e-3, "{e:?}");
    }
    assert_eq!(report.equilibria[0].distance_to_first_over_r, 0.0);
    assert_eq!(report.equilibria[0].force_difference_to_first, Some(0.0));
    for e in &report.equilibria[1..] {
        assert!(e.distance_to_first_over_r > settings.cluster_tol, "{e:?}");
        // The force networks differ, not only the positions.
        assert!(e.force_difference_to_first.unwrap() > 1e-3, "{e:?}");
    }
}

/// With no perturbation every frictional start after the first takes the
/// same path (the re-linearisation from the packing), so they reach one
/// equilibrium, apart from the default solve's when the support tree
/// serves (its forces carry no spring history).
#[test]
fn unperturbed_frictional_starts_reach_one_equilibrium() {
    let (report, _) = frictional_study(3, 0.0);
    assert_eq!(report.equilibria.len(), 2, "{:?}", report.equilibria);
    assert_eq!(report.equilibria[0].starts, 2);
    assert_eq!(report.equilibria[1].first_start, 0);
}

#[test]
fn a_frictional_start_must_give_every_disk_a_finite_displacement() {
    let bed = packing(10);
    let settings = EquilibriumSettings::default();
    let solve = |u: &[[f64; 2]]| {
        granpack::equilibrium::frictional::solve_from(&bed, &settings, SolverKind::Admm, u)
    };
    let e = solve(&[[0.0; 2]; 9]).unwrap_err().to_string();
    assert!(e.contains("10 disks, 9 given"), "{e}");
    let mut u = vec![[0.0; 2]; 10];
    u[3][1] = f64::NAN;
    let e = solve(&u).unwrap_err().to_string();
    assert!(e.contains("disk 3"), "{e}");
    assert!(
        granpack::equilibrium::frictional::solve_from(
            &bed,
            &settings,
            SolverKind::Newton,
            &[[0.0; 2]; 10]
        )
        .is_err()
    );
}

#[test]
fn bonded_starts_are_clustered_and_every_equilibrium_is_balanced() {
    let bed = packing(20);
    let settings = MultistartSettings {
        starts: 5,
        amplitude: 0.1,
        ..Default::default()
    };
    let report = run(&bed, &settings).unwrap();
    let visits: usize = report.equilibria.iter().map(|e| e.starts).sum();
    assert_eq!(visits + report.failed + report.unconverged, 5);
    assert!(!report.equilibria.is_empty());
    for (e, b) in report.equilibria.iter().zip(&report.beds) {
        assert!(e.max_residual <= 1e-9, "{e:?}");
        assert_eq!(granpack::balance::residuals(b).max(), e.max_residual);
    }
    // Distinct means distinct: representatives differ by more than the clustering tolerance.
    let rmean = bed.disks.iter().map(|d| d.r).sum::<f64>() / bed.disks.len() as f64;
    for a in 0..report.beds.len() {
        for b in a + 1..report.beds.len() {
            let diff = report.beds[a]
                .disks
                .iter()
                .zip(&report.beds[b].disks)
                .map(|(p, q)| (p.x - q.x).hypot(p.y - q.y))
                .fold(0.0, f64::max);
            assert!(diff > settings.cluster_tol * rmean);
        }
    }
}

#[test]
fn multistart_refuses_a_relaxed_bed() {
    let mut bed = packing(10);
    bed.model = Model::Frictional;
    assert!(run(&bed, &MultistartSettings::default()).is_err());
}

/// Perturbed starts of a frictionless bed overlap by up to twice the
/// amplitude (far from any equilibrium) and are relaxed like a stage-1 bed
/// (softened, FIRE, Newton): every start converges. Newton alone at `k_n`
/// from them left 3 of 4 starts of a 200-disk packing unconverged.
#[test]
fn contact_starts_far_from_equilibrium_all_converge_to_verified_minima() {
    let bed = packing(200);
    let settings = MultistartSettings {
        starts: 4,
        equilibrium: EquilibriumSettings {
            model: Model::Contact,
            ..Default::default()
        },
        ..Default::default()
    };
    let report = run(&bed, &settings).unwrap();
    assert_eq!(report.failed + report.unconverged, 0, "{report:?}");
    let visits: usize = report.equilibria.iter().map(|e| e.starts).sum();
    assert_eq!(visits, 4);
    for (e, b) in report.equilibria.iter().zip(&report.beds) {
        let v = granpack::verify::verify(b, &Default::default());
        assert!(v.violations.is_empty(), "{}", v.summary());
        // The Hessian's inertia at each result is measured, not left open.
        assert!(e.minimum.is_some(), "{e:?}");
    }
}

/// The bonded network buckles by ~10 radii from each start; with FIRE
/// before Newton every start of the default 200-disk packing converges
/// (Newton alone: 2 of 10), to several distinct stationary points.
#[test]
fn every_bonded_start_of_a_200_disk_packing_converges() {
    let bed = packing(200);
    let settings = MultistartSettings {
        starts: 10,
        ..Default::default()
    };
    let report = run(&bed, &settings).unwrap();
    assert_eq!(report.failed + report.unconverged, 0, "{report:?}");
    assert!(report.equilibria.len() >= 2, "{:?}", report.equilibria);
    for (e, b) in report.equilibria.iter().zip(&report.beds) {
        assert!(e.max_residual <= 1e-9, "{e:?}");
        assert_eq!(granpack::balance::residuals(b).max(), e.max_residual);
    }
}
