//! Median wall times of the pipeline at one size, for the README's table:
//! `cargo run --release --example timing -- N MODEL REPEATS [SOLVER]`
//! (MODEL: none, frictional, contact, rigid, bonded; SOLVER: the model's default,
//! or qp, admm, newton, lbfgs). Prints the medians of stage 1 and stage 2,
//! the status, and the peak memory of the process (one run's worth: each
//! run's bed is dropped before the next). For stage 1 alone see
//! `examples/stage1.rs`.

use granpack::Model;
use granpack::equilibrium::SolverKind;
use granpack::pipeline::{GenerateSettings, generate};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(1000);
    let model = match args.next().as_deref() {
        Some("none") => Model::None,
        Some("contact") => Model::Contact,
        Some("bonded") => Model::Bonded,
        Some("rigid") => Model::Rigid,
        _ => Model::Frictional,
    };
    let repeats: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(5);
    let solver = match args.next().as_deref() {
        Some("qp") => Some(SolverKind::Qp),
        Some("admm") => Some(SolverKind::Admm),
        Some("newton") => Some(SolverKind::Newton),
        Some("lbfgs") => Some(SolverKind::Lbfgs),
        _ => None,
    };
    let mut s = GenerateSettings::default();
    s.packing.n = Some(n);
    s.equilibrium.model = model;
    s.equilibrium.solver = solver;
    let (mut t1, mut t2) = (Vec::new(), Vec::new());
    let mut last = None;
    for _ in 0..repeats {
        // Drop the previous bed first: two beds alive at once would double the peak.
        drop(last.take());
        let (bed, status) = generate(&s, true).expect("valid settings");
        t1.push(bed.metrics.time_stage1_s.unwrap_or(0.0));
        t2.push(bed.metrics.time_stage2_s.unwrap_or(0.0));
        last = Some((bed, status));
    }
    let (bed, status) = last.expect("at least one run");
    println!(
        "N={n} model={} solver={} runs={repeats} stage1 median {:.4} s ({:.3} us/disk) stage2 median {:.4} s status {} iterations {} residual {:.2e} phi {:?} peak RSS {:.0} MB ({:.0} B/disk)",
        model.name(),
        s.equilibrium.resolved_solver().map_or("-", |k| k.name()),
        median(t1.clone()),
        median(t1) * 1e6 / n as f64,
        median(t2),
        status.map_or("-", |s| s.name()),
        bed.metrics.iterations.unwrap_or(0),
        bed.metrics.max_residual.unwrap_or(0.0),
        bed.metrics.packing_fraction,
        peak_rss_mb(),
        peak_rss_mb() * 1048576.0 / n as f64
    );
}
