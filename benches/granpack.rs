//! Criterion benches: stage 1 per disk at N = 1e3 .. 1e6 and the stage-2
//! models on stage-1 beds. Run: `cargo bench -p granpack-bench`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use granpack::Model;
use granpack::equilibrium::SolverKind;
use granpack::pipeline::{GenerateSettings, stage1_packing};

fn settings(n: usize, model: Model) -> GenerateSettings {
    let mut s = GenerateSettings::default();
    s.packing.n = Some(n);
    s.equilibrium.model = model;
    s
}

fn stage1_bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("stage1");
    g.sample_size(10);
    for n in [1_000usize, 10_000, 100_000, 1_000_000] {
        let s = settings(n, Model::None);
        g.throughput(Throughput::Elements(n as u64));
        // Stage 1 alone (size draws and packing), not the bed built from it
        // (contacts, metrics): that is what the per-disk figure is about.
        g.bench_with_input(BenchmarkId::from_parameter(n), &s, |b, s| {
            b.iter(|| stage1_packing(s).unwrap())
        });
    }
    g.finish();
}

fn stage2_bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("pipeline");
    g.sample_size(10);
    // Each model with its solvers at the sizes that finish within a bench's
    // budget here (the README's tables give the larger ones, timed once:
    // frictional 1e4 takes ~11 s, contact/newton 1e3 4.8 s,
    // rigid 1e3 4.4 s). Measured in session 18 with `generate --n 100`:
    // contact/qp 0.15 s, contact/lbfgs 0.09 s, rigid 0.06 s; bonded/lbfgs
    // ends at its 200 000-iteration cap after 8.7 s, so it is left out.
    let cases = [
        (Model::Frictional, SolverKind::Admm, 1_000usize),
        // The smallest default bed that takes the re-linearisation (~2.6 s).
        (Model::Frictional, SolverKind::Admm, 3_000),
        (Model::Frictional, SolverKind::Qp, 1_000),
        (Model::Contact, SolverKind::Newton, 100),
        (Model::Contact, SolverKind::Lbfgs, 100),
        (Model::Contact, SolverKind::Qp, 100),
        (Model::Rigid, SolverKind::Qp, 100),
        (Model::Bonded, SolverKind::Newton, 1_000),
    ];
    for (model, solver, n) in cases {
        let mut s = settings(n, model);
        s.equilibrium.solver = Some(solver);
        let id = BenchmarkId::new(format!("{}/{}", model.name(), solver.name()), n);
        g.bench_with_input(id, &s, |b, s| {
            b.iter(|| granpack::pipeline::generate(s, false).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, stage1_bench, stage2_bench);
criterion_main!(benches);
