//! Criterion benches: stage 1 per disk at N = 1e3 .. 1e6 and the stage-2
//! models on stage-1 beds. Run: `cargo bench -p granpack-bench`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use granpack::Model;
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
    for model in [Model::Frictional, Model::Contact, Model::Bonded] {
        for n in [1_000usize, 10_000] {
            let s = settings(n, model);
            // Only bench what runs: a model not built in this version is skipped.
            if granpack::pipeline::generate(&s, false).is_err() {
                continue;
            }
            g.bench_with_input(BenchmarkId::new(model.name(), n), &s, |b, s| {
                b.iter(|| granpack::pipeline::generate(s, false).unwrap())
            });
        }
    }
    g.finish();
}

criterion_group!(benches, stage1_bench, stage2_bench);
criterion_main!(benches);
