//! How often cold starts of the three contact solvers (each from the
//! stage-1 positions) land in the same minimum, for the README:
//! `cargo run --release --example cold_starts -- N SEEDS` (defaults 100
//! and 10). Prints, per seed, each solver's status, iterations, time,
//! energy and largest position difference from Newton's result.

use granpack::Model;
use granpack::equilibrium::{self, EquilibriumSettings, SolverKind};
use granpack::pipeline::{GenerateSettings, stage1};

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(100);
    let seeds: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(10);
    let solvers = [SolverKind::Newton, SolverKind::Qp, SolverKind::Lbfgs];
    for seed in 1..=seeds {
        let mut s = GenerateSettings {
            seed,
            ..Default::default()
        };
        s.packing.n = Some(n);
        let b = stage1(&s).expect("valid settings");
        let sols: Vec<_> = solvers
            .iter()
            .map(|&solver| {
                let t = std::time::Instant::now();
                let eq = equilibrium::relax(
                    &b,
                    &EquilibriumSettings {
                        model: Model::Contact,
                        solver: Some(solver),
                        ..Default::default()
                    },
                )
                .expect("a contact solver");
                (solver, eq, t.elapsed().as_secs_f64())
            })
            .collect();
        let newton = &sols[0].1;
        let mut line = format!("N={n} seed={seed}");
        for (solver, eq, dt) in &sols {
            let dist = eq
                .positions
                .iter()
                .zip(&newton.positions)
                .zip(&b.disks)
                .map(|((p, q), d)| (p[0] - q[0]).hypot(p[1] - q[1]) / d.r)
                .fold(0.0, f64::max);
            line += &format!(
                " | {} {} it={} t={dt:.2}s E={:.9e} max|dx|/r vs newton={dist:.2e}",
                solver.name(),
                eq.status.name(),
                eq.iterations,
                eq.energy
            );
        }
        println!("{line}");
    }
}
