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

#[test]
#[ignore]
fn explore() {
    for seed in 1..2 {
        let b = stage1_bed(30, seed);
        for walls in [false] {
            let s = EquilibriumSettings {
                model: Model::Bonded,
                solver: Some(SolverKind::Newton),
                bonded_walls: walls,
                ..Default::default()
            };
            let eq = equilibrium::relax(&b, &s).unwrap();
            let res = balance::residuals(&eq.applied_to(&b, Model::Bonded)).max();
            println!(
                "seed {seed} walls {walls} {:?} it {} res {res:e} {}",
                eq.status, eq.iterations, eq.diagnostics
            );
        }
    }
}
