//! Stage 1 alone: median wall time and peak memory of the advancing front,
//! without building the bed (contacts, metrics, JSON):
//! `cargo run --release --example stage1 -- N REPEATS [lowest|sweep] [DIST]`.
//!
//! Time is that of `pipeline::stage1_packing` (size draws + packing), as wall
//! time and as this thread's CPU time (which a loaded machine inflates less,
//! since it leaves out the time other processes hold the core). Memory
//! is the peak resident set (`VmHWM`) of the first run, reset just before it
//! (`/proc/self/clear_refs`), so it counts stage 1 and nothing built before;
//! the radii list (8 B/disk) is included. A hash of the placements (centres,
//! radii, supports, bit for bit) shows whether a change moved any disk.

use std::hash::{Hash, Hasher};
use std::time::Instant;

use granpack::front::Order;
use granpack::pipeline::{GenerateSettings, stage1_packing};
use granpack::sizes::DistKind;
use granpack::{Model, Support};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// A `kB` field of `/proc/self/status`, in bytes.
fn status_bytes(field: &str) -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(field))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb * 1024.0)
}

/// CPU time this thread has run (s), from `/proc/thread-self/schedstat`:
/// unlike wall time it leaves out the time other processes hold the core.
fn cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(f64::NAN, |ns| ns * 1e-9)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args
        .next()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000);
    let repeats: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(3);
    let order = match args.next().as_deref() {
        Some("sweep") => Order::Sweep,
        _ => Order::Lowest,
    };
    let dist = match args.next().as_deref() {
        Some("uniform") => DistKind::Uniform,
        Some("exponential") => DistKind::Exponential,
        Some("bernoulli") => DistKind::Bernoulli,
        Some("lognormal") => DistKind::Lognormal,
        _ => DistKind::Normal,
    };
    let mut s = GenerateSettings::default();
    s.packing.n = Some(n);
    s.packing.order = order;
    s.sizes.dist = dist;
    s.equilibrium.model = Model::None;

    // Reset the high-water mark to the current RSS (Linux >= 4.0).
    let _ = std::fs::write("/proc/self/clear_refs", "5");
    let before = status_bytes("VmRSS:");
    let mut times = Vec::new();
    let mut cpu = Vec::new();
    let mut peak = f64::NAN;
    let mut hash = 0;
    let mut stats = None;
    for run in 0..repeats.max(1) {
        let (start, cpu_start) = (Instant::now(), cpu_seconds());
        let p = stage1_packing(&s).expect("valid settings");
        times.push(start.elapsed().as_secs_f64());
        cpu.push(cpu_seconds() - cpu_start);
        if run == 0 {
            peak = status_bytes("VmHWM:");
            let mut h = std::hash::DefaultHasher::new();
            for ((xy, r), sup) in p.xy.iter().zip(&p.r).zip(&p.supports) {
                (xy[0].to_bits(), xy[1].to_bits(), r.to_bits()).hash(&mut h);
                for x in sup {
                    match x {
                        Support::Disk(j) => j.hash(&mut h),
                        Support::Wall(w) => (usize::MAX, *w).hash(&mut h),
                    }
                }
            }
            hash = h.finish();
            stats = Some(p.stats);
        }
    }
    let t = median(times.clone());
    println!(
        "N={n} order={order:?} dist={dist:?} runs={} stage1 median {t:.4} s ({:.3} us/disk) min {:.4} s, CPU median {:.3} us/disk; peak RSS {:.1} MB ({:.0} B/disk), of which stage 1 {:.0} B/disk; placements {hash:016x}",
        times.len(),
        t * 1e6 / n as f64,
        times.iter().copied().fold(f64::INFINITY, f64::min),
        median(cpu) * 1e6 / n as f64,
        peak / 1048576.0,
        peak / n as f64,
        (peak - before) / n as f64,
    );
    println!("stats {:?}", stats.expect("one run"));
}
