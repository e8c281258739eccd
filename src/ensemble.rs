//! Ensembles over front seeds: R beds whose seeds derive from a master seed,
//! run in parallel (rayon), one record per run, and the packing-fraction
//! statistics. Shards (`K/N`) let a cluster job array split the runs; merging
//! the shard tables gives the same table as one run.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::pipeline::{GenerateSettings, generate};

/// Seed of run `i` of an ensemble with `master` seed (SplitMix64 of both:
/// neighbouring runs get unrelated streams).
pub fn run_seed(master: u64, i: u64) -> u64 {
    let mut z = master ^ i.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Which part of the ensemble this process runs: shard `k` of `n` (1-based)
/// takes the runs `i` with `i % n == k - 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, 1..=n.
    pub k: usize,
    /// Number of shards.
    pub n: usize,
}

impl Shard {
    /// The whole ensemble.
    pub const ALL: Shard = Shard { k: 1, n: 1 };

    /// Parses `K/N`.
    ///
    /// # Errors
    /// Not of the form `K/N` with `1 <= K <= N`.
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = || Error::setting("--shard", format!("{s:?} is not K/N with 1 <= K <= N"));
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n): (usize, usize) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if k == 0 || n == 0 || k > n {
            return Err(bad());
        }
        Ok(Shard { k, n })
    }

    /// Whether run `i` belongs to this shard.
    pub fn contains(&self, i: usize) -> bool {
        i % self.n == self.k - 1
    }
}

/// One run of an ensemble.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Run index in the ensemble, 0-based.
    pub run: usize,
    /// Seed used for the run.
    pub seed: u64,
    /// Disks placed.
    pub n_disks: usize,
    /// Packing fraction (empty if the window is empty or the run failed).
    pub packing_fraction: Option<f64>,
    /// Porosity.
    pub porosity: Option<f64>,
    /// Coordination number.
    pub coordination: Option<f64>,
    /// Mean overlap over r.
    pub mean_overlap_over_r: Option<f64>,
    /// Max overlap over r.
    pub max_overlap_over_r: Option<f64>,
    /// Max residual.
    pub max_residual: Option<f64>,
    /// `converged`, another stage-2 status, `stage1` (no stage 2) or `error: ...`.
    pub status: String,
    /// Stage-1 wall time (s), unless timing is off.
    pub time_stage1_s: Option<f64>,
    /// Stage-2 wall time (s), unless timing is off.
    pub time_stage2_s: Option<f64>,
}

/// Runs the runs of `shard` among `runs`, in parallel; `progress` is called
/// once per finished run (from worker threads). A failed run is recorded with
/// its error, not fatal. Records come back in run order, so the table does not
/// depend on the thread count or the scheduling.
///
/// # Errors
/// Invalid base settings (checked once, before any run).
pub fn run(
    base: &GenerateSettings,
    runs: usize,
    shard: Shard,
    timing: bool,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<RunRecord>> {
    if runs == 0 {
        return Err(Error::setting("--runs", "must be >= 1"));
    }
    base.packing.validate()?;
    base.equilibrium.validate()?;
    crate::sizes::SizeSampler::new(&base.sizes)?;
    base.material.resolve(base.packing.repose_deg)?;
    let master = base.seed;
    let ids: Vec<usize> = (0..runs).filter(|&i| shard.contains(i)).collect();
    let records = ids
        .par_iter()
        .map(|&i| {
            let seed = run_seed(master, i as u64);
            let settings = GenerateSettings {
                seed,
                ..base.clone()
            };
            let rec = match generate(&settings, timing) {
                Ok((bed, status)) => {
                    let m = &bed.metrics;
                    RunRecord {
                        run: i,
                        seed,
                        n_disks: m.n_disks,
                        packing_fraction: m.packing_fraction,
                        porosity: m.porosity,
                        coordination: Some(m.coordination_number),
                        mean_overlap_over_r: m.mean_overlap_over_r,
                        max_overlap_over_r: m.max_overlap_over_r,
                        max_residual: m.max_residual,
                        status: status.map_or("stage1".into(), |s| s.name().into()),
                        time_stage1_s: m.time_stage1_s,
                        time_stage2_s: m.time_stage2_s,
                    }
                }
                Err(e) => RunRecord {
                    run: i,
                    seed,
                    n_disks: 0,
                    packing_fraction: None,
                    porosity: None,
                    coordination: None,
                    mean_overlap_over_r: None,
                    max_overlap_over_r: None,
                    max_residual: None,
                    status: format!("error: {e}"),
                    time_stage1_s: None,
                    time_stage2_s: None,
                },
            };
            progress();
            rec
        })
        .collect();
    Ok(records)
}

/// Mean, standard deviation, 95 % confidence interval of the mean, min, max.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Number of values.
    pub count: usize,
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one value).
    pub sd: f64,
    /// Half width of the 95 % confidence interval of the mean (Student t).
    pub ci95: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

/// Two-sided 95 % quantile of Student's t with `df` degrees of freedom.
fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => T[df - 1],
        // 1/df interpolation between df = 30 (2.042) and infinity (1.960).
        _ => 1.960 + (2.042 - 1.960) * 30.0 / df as f64,
    }
}

impl Summary {
    /// Statistics of `values`; `None` if empty.
    pub fn of(values: &[f64]) -> Option<Summary> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        let ci95 = if n > 1 {
            t975(n - 1) * sd / (n as f64).sqrt()
        } else {
            0.0
        };
        Some(Summary {
            count: n,
            mean,
            sd,
            ci95,
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
    }
}

/// Header of the per-run table.
pub const CSV_HEADER: &str = "run,seed,n_disks,packing_fraction,porosity,coordination,mean_overlap_over_r,max_overlap_over_r,max_residual,status,time_stage1_s,time_stage2_s";

fn cell(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v:?}"))
}

/// Writes the per-run table (header + one row per record, in the given order).
pub fn write_csv(records: &[RunRecord], w: &mut dyn std::io::Write) -> std::io::Result<()> {
    writeln!(w, "{CSV_HEADER}")?;
    for r in records {
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            r.run,
            r.seed,
            r.n_disks,
            cell(r.packing_fraction),
            cell(r.porosity),
            cell(r.coordination),
            cell(r.mean_overlap_over_r),
            cell(r.max_overlap_over_r),
            cell(r.max_residual),
            r.status.replace(',', ";"),
            cell(r.time_stage1_s),
            cell(r.time_stage2_s)
        )?;
    }
    Ok(())
}

/// Reads a per-run table written by [`write_csv`].
///
/// # Errors
/// Wrong header, wrong column count, unparsable numbers (naming the line).
pub fn read_csv(path: &std::path::Path) -> Result<Vec<RunRecord>> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    let fmt = |line: usize, reason: String| Error::Format {
        path: path.into(),
        line: Some(line),
        reason,
    };
    let mut lines = text.lines();
    if lines.next() != Some(CSV_HEADER) {
        return Err(fmt(
            1,
            "not a granpack ensemble table (header differs)".into(),
        ));
    }
    let mut out = Vec::new();
    for (k, line) in lines.enumerate() {
        let no = k + 2;
        let c: Vec<&str> = line.split(',').collect();
        if c.len() != 12 {
            return Err(fmt(no, format!("expected 12 columns, found {}", c.len())));
        }
        let opt = |s: &str| -> Result<Option<f64>> {
            if s.is_empty() {
                Ok(None)
            } else {
                s.parse()
                    .map(Some)
                    .map_err(|_| fmt(no, format!("{s:?} is not a number")))
            }
        };
        let int = |s: &str| {
            s.parse::<u64>()
                .map_err(|_| fmt(no, format!("{s:?} is not an integer")))
        };
        out.push(RunRecord {
            run: int(c[0])? as usize,
            seed: int(c[1])?,
            n_disks: int(c[2])? as usize,
            packing_fraction: opt(c[3])?,
            porosity: opt(c[4])?,
            coordination: opt(c[5])?,
            mean_overlap_over_r: opt(c[6])?,
            max_overlap_over_r: opt(c[7])?,
            max_residual: opt(c[8])?,
            status: c[9].to_string(),
            time_stage1_s: opt(c[10])?,
            time_stage2_s: opt(c[11])?,
        });
    }
    Ok(out)
}

/// Merges shard tables into the table of the whole ensemble (sorted by run).
///
/// # Errors
/// A run present twice.
pub fn merge(mut parts: Vec<Vec<RunRecord>>) -> Result<Vec<RunRecord>> {
    let mut all: Vec<RunRecord> = parts.drain(..).flatten().collect();
    all.sort_by_key(|r| r.run);
    if let Some(w) = all.windows(2).find(|w| w[0].run == w[1].run) {
        return Err(Error::setting(
            "ensemble-merge",
            format!("run {} appears in two tables", w[0].run),
        ));
    }
    Ok(all)
}

/// The summary text of an ensemble: counts and statistics of packing fraction,
/// porosity, coordination and times.
pub fn summary_text(records: &[RunRecord]) -> String {
    let ok: Vec<&RunRecord> = records
        .iter()
        .filter(|r| !r.status.starts_with("error"))
        .collect();
    let mut s = format!(
        "runs {}, failed {}\n",
        records.len(),
        records.len() - ok.len()
    );
    let field = |name: &str, get: &dyn Fn(&RunRecord) -> Option<f64>| {
        let v: Vec<f64> = ok.iter().filter_map(|r| get(r)).collect();
        match Summary::of(&v) {
            Some(m) => format!(
                "{name}: mean {:.6} sd {:.6} ci95 +-{:.6} min {:.6} max {:.6} (n = {})\n",
                m.mean, m.sd, m.ci95, m.min, m.max, m.count
            ),
            None => format!("{name}: no values\n"),
        }
    };
    s += &field("packing_fraction", &|r| r.packing_fraction);
    s += &field("porosity", &|r| r.porosity);
    s += &field("coordination", &|r| r.coordination);
    s += &field("mean_overlap_over_r", &|r| r.mean_overlap_over_r);
    s += &field("max_residual", &|r| r.max_residual);
    if ok.iter().any(|r| r.time_stage1_s.is_some()) {
        s += &field("time_stage1_s", &|r| r.time_stage1_s);
        s += &field("time_stage2_s", &|r| r.time_stage2_s);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_matches_hand_computed_statistics() {
        let s = Summary::of(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!(s.mean, 2.5);
        assert!((s.sd - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert!((s.ci95 - 3.182 * s.sd / 2.0).abs() < 1e-12);
        assert_eq!((s.min, s.max), (1.0, 4.0));
        assert!(Summary::of(&[]).is_none());
    }

    #[test]
    fn shards_partition_the_runs() {
        let shards: Vec<Shard> = (1..=4).map(|k| Shard { k, n: 4 }).collect();
        for i in 0..50 {
            assert_eq!(shards.iter().filter(|s| s.contains(i)).count(), 1);
        }
        assert!(
            Shard::parse("0/3").is_err()
                && Shard::parse("4/3").is_err()
                && Shard::parse("x").is_err()
        );
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { k: 2, n: 3 });
    }

    #[test]
    fn run_seeds_differ_and_are_stable() {
        let a: Vec<u64> = (0..100).map(|i| run_seed(1, i)).collect();
        let mut b = a.clone();
        b.sort_unstable();
        b.dedup();
        assert_eq!(b.len(), 100);
        assert_eq!(run_seed(1, 0), run_seed(1, 0));
    }
}
