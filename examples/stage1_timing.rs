//! Times the parts of stage 1 at one size: `cargo run --release --example stage1_timing -- 1000000`.
use granpack::pipeline::{GenerateSettings, stage1, stage1_packing};
use std::time::Instant;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(100_000);
    let mut s = GenerateSettings::default();
    s.packing.n = Some(n);
    s.equilibrium.model = granpack::Model::None;
    let t = Instant::now();
    let p = stage1_packing(&s).unwrap();
    let t_pack = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let bed = stage1(&s).unwrap();
    let t_all = t.elapsed().as_secs_f64();
    println!(
        "n={n} pack {:.3} s ({:.3} us/disk), stage1 with contacts+metrics {:.3} s ({:.3} us/disk), phi {:?}, {:?}",
        t_pack,
        t_pack * 1e6 / n as f64,
        t_all,
        t_all * 1e6 / n as f64,
        bed.metrics.packing_fraction,
        p.stats
    );
}
