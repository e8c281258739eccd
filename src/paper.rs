//! The paper's tables and figures (`granpack tables`): Table 1 (DEM vs
//! advancing front vs granpack, with the complexity exponent measured over
//! N = 1e3..1e5), Table 2 (four size distributions over an ensemble of
//! seeds), Table 3 (packing fraction and overlaps against the stiffness ratio
//! `k_n r / (m g)` and the friction coefficient), the figures, and the
//! `paper/README.md` that puts them next to the draft's numbers.
//!
//! Every number is computed here; the only typed-in numbers are the draft's
//! own (in [`draft`]), quoted for comparison. Stage-2 failures (a model not
//! built, an infeasible friction coefficient) are reported in the cells, not
//! raised: a table with a cell that says why is more useful than no table.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::bed::{Bed, Disk, Metrics, Model, Provenance, SCHEMA, Support};
use crate::container::{Container, Wall};
use crate::ensemble::{RunRecord, Shard, Summary};
use crate::equilibrium::EquilibriumSettings;
use crate::error::{Error, Result};
use crate::front::{Arrange, Laminae};
use crate::io::svg::{Panel, SvgOptions};
use crate::io::write_atomic;
use crate::multistart::{MultistartReport, MultistartSettings};
use crate::pipeline::{GenerateSettings, generate};
use crate::sizes::{DistKind, SizeSettings};

/// The draft paper's numbers (seed paper, Tables 1-2), quoted for comparison.
pub mod draft {
    /// Table 1: (column, time, "porosity" (= solid fraction), gravity, complexity).
    pub const TABLE1: [(&str, &str, f64, &str, &str); 3] = [
        ("DEM (\"cooling\")", ">3600 s", 0.815, "no", "O(n^2)"),
        ("AFT", "0.046 s", 0.801, "no", "O(n log n)"),
        ("our method", "1.437 s", 0.825, "yes", "O(n log n)"),
    ];
    /// Table 2: (distribution, "porosity" (= solid fraction), time in s).
    pub const TABLE2: [(&str, f64, f64); 4] = [
        ("normal", 0.8254996, 1.437),
        ("bernoulli", 0.8165472, 1.439),
        ("exponential", 0.8002267, 2.084),
        ("uniform", 0.7979509, 1.256),
    ];
}

/// What `granpack tables` runs.
#[derive(Debug, Clone, PartialEq)]
pub struct TablesSettings {
    /// Output directory (`tables/` and `figures/` are made inside).
    pub out: PathBuf,
    /// CI-sized run.
    pub quick: bool,
    /// Disks per bed in Tables 1-3 and the figures (the paper: 1000).
    pub n: usize,
    /// Seeds per distribution in Table 2.
    pub seeds: usize,
    /// Master seed (Table 1 bed, figures; Table 2 derives its seeds from it).
    pub seed: u64,
    /// Bed sizes of the complexity fit.
    pub scaling_n: Vec<usize>,
    /// Time cap (s) of one stage-1 + stage-2 scaling point. With
    /// [`TablesSettings::exe`] each point runs in a child process killed at
    /// the cap; in process, a point predicted to exceed it is skipped.
    pub scaling_budget_s: f64,
    /// The `granpack` executable that runs capped scaling points
    /// (`generate` in a child process); `None`: run them in process.
    pub exe: Option<PathBuf>,
    /// Repeats per stage-1 timing (the median is reported).
    pub repeats: usize,
    /// Repeats per stage-1 + stage-2 timing at up to 3000 disks.
    pub repeats2: usize,
    /// Normal stiffnesses of Table 3 (N/m).
    pub k_n_sweep: Vec<f64>,
    /// Friction coefficients of Table 3.
    pub mu_sweep: Vec<f64>,
    /// Fig. 5: distinct equilibria of one packing.
    pub fig5: Fig5Settings,
    /// The DEM column; `None`: skipped (the table says so and why).
    pub dem: Option<DemSettings>,
    /// Why the DEM column is skipped, when it is.
    pub dem_skipped: String,
    /// The command line, recorded in the README.
    pub command: String,
}

impl TablesSettings {
    /// The full run: the paper's sizes, 20 seeds, N = 1e3..1e5.
    pub fn full(out: PathBuf) -> TablesSettings {
        TablesSettings {
            out,
            quick: false,
            n: 1000,
            seeds: 20,
            seed: 1,
            scaling_n: vec![1000, 2000, 5000, 10_000, 20_000, 100_000],
            scaling_budget_s: 3600.0,
            exe: None,
            repeats: 5,
            repeats2: 3,
            k_n_sweep: vec![1e2, 1e3, 1e4, 1e5, 1e6],
            mu_sweep: vec![0.1, 0.2, 0.3, 30f64.to_radians().tan(), 1.0],
            fig5: Fig5Settings {
                n: 200,
                starts: [10, 4, 6],
                amplitude: 0.05,
                seeds: 6,
            },
            dem: None,
            dem_skipped: "lmp not found on PATH".into(),
            command: "granpack tables --out paper/".into(),
        }
    }

    /// The CI-sized run: small beds, few seeds, no DEM.
    pub fn quick(out: PathBuf) -> TablesSettings {
        TablesSettings {
            quick: true,
            n: 200,
            seeds: 3,
            scaling_n: vec![200, 600, 2000],
            scaling_budget_s: 5.0,
            repeats: 5,
            repeats2: 1,
            k_n_sweep: vec![1e2, 1e4, 1e6],
            mu_sweep: vec![1.0],
            fig5: Fig5Settings {
                n: 20,
                starts: [4, 2, 3],
                amplitude: 0.05,
                seeds: 3,
            },
            dem_skipped: "skipped with --quick".into(),
            command: "granpack tables --quick".into(),
            ..TablesSettings::full(out)
        }
    }
}

/// Fig. 5: one stage-1 packing solved from many starts with each model, and
/// the same model over front seeds for comparison.
#[derive(Debug, Clone, PartialEq)]
pub struct Fig5Settings {
    /// Disks of the packing.
    pub n: usize,
    /// Starts per model: bonded, contact, frictional.
    pub starts: [usize; 3],
    /// Random displacement of the bonded and contact starts (radii);
    /// frictional starts are displaced by
    /// [`crate::multistart::FRICTIONAL_AMPLITUDE`], the scale of its overlaps.
    pub amplitude: f64,
    /// Front seeds of the across-seeds comparison (same model, same N).
    pub seeds: usize,
}

/// The LAMMPS pour-and-settle run of the DEM column.
#[derive(Debug, Clone, PartialEq)]
pub struct DemSettings {
    /// The LAMMPS executable.
    pub lmp: PathBuf,
    /// Disks (the radii of the granpack bed of the same seed and size).
    pub n: usize,
    /// Cap on the LAMMPS run (s, its elapsed `cpu` time); the run stops there, settled or not.
    pub cap_s: f64,
    /// Settled when the kinetic energy per disk is below `ke_tol * m g d`.
    pub ke_tol: f64,
    /// Reuse an earlier run in the work directory if its deck and data are
    /// identical (the result says so).
    pub reuse: bool,
}

/// Finds `lmp` on `PATH`.
pub fn find_lmp() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join("lmp"))
        .find(|p| p.is_file())
}

/// A measured value, or why there is none.
pub type Cell = std::result::Result<f64, String>;

fn fmt_cell(c: &Cell, digits: usize) -> String {
    match c {
        Ok(v) => fmt_num(*v, digits),
        Err(_) => "n/a".into(),
    }
}

fn fmt_num(v: f64, digits: usize) -> String {
    if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e5) {
        format!("{v:.*e}", digits.saturating_sub(1).max(1))
    } else {
        format!("{v:.digits$}")
    }
}

fn csv_cell(c: &Cell) -> String {
    c.as_ref().map_or(String::new(), |v| format!("{v:?}"))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Settings of a bed of the paper: `n` disks of `dist`, 40-400 um radii, `seed`.
pub fn bed_settings(n: usize, dist: DistKind, seed: u64, model: Model) -> GenerateSettings {
    let mut s = GenerateSettings {
        seed,
        sizes: SizeSettings {
            dist,
            ..SizeSettings::default()
        },
        ..GenerateSettings::default()
    };
    s.packing.n = Some(n);
    s.equilibrium.model = model;
    s
}

/// Stage 1 and stage 2 of one bed, timed.
#[derive(Debug, Clone)]
pub struct Timed {
    /// The bed (stage 1 only if stage 2 failed).
    pub bed: Option<Bed>,
    /// Median stage-1 time (s).
    pub t1: f64,
    /// Median stage-2 time (s), or why there is none.
    pub t2: Cell,
    /// Stage-2 status name, or the error.
    pub status: String,
}

/// Runs `settings` `repeats` times; median times. A stage-2 error is kept in
/// `t2`/`status`, with the stage-1 bed returned instead.
pub fn timed_run(settings: &GenerateSettings, repeats: usize) -> Timed {
    let mut t1 = Vec::new();
    let mut t2 = Vec::new();
    let mut out = None;
    let mut status = String::from("stage1");
    let mut err = None;
    for _ in 0..repeats.max(1) {
        match generate(settings, true) {
            Ok((bed, st)) => {
                t1.push(bed.metrics.time_stage1_s.unwrap_or(f64::NAN));
                if let Some(t) = bed.metrics.time_stage2_s {
                    t2.push(t);
                }
                status = st.map_or("stage1".into(), |s| s.name().into());
                out = Some(bed);
            }
            Err(e) => {
                err = Some(e.to_string());
                break;
            }
        }
    }
    if let Some(e) = err {
        // Stage 1 alone, to still report what can be reported.
        let mut s1 = settings.clone();
        s1.equilibrium.model = Model::None;
        let r = timed_run(&s1, repeats);
        return Timed {
            bed: r.bed,
            t1: r.t1,
            t2: Err(e.clone()),
            status: format!("error: {e}"),
        };
    }
    Timed {
        bed: out,
        t1: median(t1),
        t2: if settings.equilibrium.model == Model::None {
            Err("no stage 2".into())
        } else {
            Ok(median(t2))
        },
        status,
    }
}

/// One point of the complexity fit.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalingPoint {
    /// Disks.
    pub n: usize,
    /// Stage-1 time (s).
    pub t1: f64,
    /// Stage-1 + stage-2 time (s), or why there is none.
    pub total: Cell,
    /// Packing fraction of the relaxed bed (stage 1 if stage 2 failed).
    pub packing_fraction: Option<f64>,
    /// Stage-2 status, or the error, or why it was skipped.
    pub status: String,
}

/// Least-squares slope of `ln y` against `ln x` over the positive finite points.
pub fn fit_slope(points: &[(f64, f64)]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| x.is_finite() && y.is_finite() && *x > 0.0 && *y > 0.0)
        .map(|&(x, y)| (x.ln(), y.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let k = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / k,
        pts.iter().map(|p| p.1).sum::<f64>() / k,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    (sxx > 0.0).then_some(sxy / sxx)
}

/// Least-squares slope of `ln t` against `ln n`, with the `n` range used.
pub fn fit_exponent(points: &[(usize, f64)]) -> Option<(f64, usize, usize)> {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|(_, t)| t.is_finite() && *t > 0.0)
        .map(|&(n, t)| ((n as f64).ln(), t.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let k = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / k,
        pts.iter().map(|p| p.1).sum::<f64>() / k,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let ns = points.iter().filter(|(_, t)| t.is_finite() && *t > 0.0);
    let lo = ns.clone().map(|p| p.0).min()?;
    let hi = ns.map(|p| p.0).max()?;
    (sxx > 0.0).then_some((sxy / sxx, lo, hi))
}

/// Runs `exe generate` for the default pipeline's bed of `n` disks in a
/// child process, killed after `cap_s`. Returns the total (stage 1 + stage
/// 2) time from the bed's own metrics, its packing fraction and status.
fn capped_generate(exe: &Path, n: usize, seed: u64, cap_s: f64) -> (Cell, Option<f64>, String) {
    let dir = std::env::temp_dir().join(format!(
        "granpack-scaling-{}-{n}-{seed}",
        std::process::id()
    ));
    let _ = std::fs::create_dir_all(&dir);
    let out = dir.join("bed.json");
    let mut cmd = std::process::Command::new(exe);
    cmd.args(["generate", "--quiet", "--dist", "normal", "--n"])
        .arg(n.to_string())
        .arg("--seed")
        .arg(seed.to_string())
        .arg("--out")
        .arg(&out);
    let result = match run_capped(cmd, cap_s) {
        Err(e) => (Err(e.clone()), None, format!("error: {e}")),
        Ok(None) => {
            let why = format!("not finished within the cap of {cap_s:.0} s");
            (Err(why.clone()), None, why)
        }
        Ok(Some(st)) if !matches!(st.code(), Some(0 | 3)) => {
            let why = format!("error: generate exited with {st}");
            (Err(why.clone()), None, why)
        }
        Ok(Some(_)) => match crate::io::read_bed(&out) {
            Ok(bed) => {
                let m = &bed.metrics;
                let total = match (m.time_stage1_s, m.time_stage2_s) {
                    (Some(a), Some(b)) => Ok(a + b),
                    _ => Err("no times recorded".to_string()),
                };
                let status = m.status.clone().unwrap_or_else(|| "stage1".into());
                (total, m.packing_fraction, status)
            }
            Err(e) => (Err(e.to_string()), None, format!("error: {e}")),
        },
    };
    let _ = std::fs::remove_dir_all(&dir);
    result
}

/// Runs `cmd` (output discarded) and waits at most `cap_s`: `None` if it
/// was killed at the cap.
fn run_capped(
    mut cmd: std::process::Command,
    cap_s: f64,
) -> std::result::Result<Option<std::process::ExitStatus>, String> {
    let mut child = cmd
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .map_err(|e| e.to_string())?;
    let t0 = Instant::now();
    loop {
        if let Some(st) = child.try_wait().map_err(|e| e.to_string())? {
            return Ok(Some(st));
        }
        if t0.elapsed().as_secs_f64() > cap_s {
            let _ = child.kill();
            let _ = child.wait();
            return Ok(None);
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Times stage 1 (median of `repeats1`, in process) and the default
/// pipeline (median of `repeats2` up to 3000 disks, one run above) at every
/// size of `ns`. With `exe`, each pipeline run is a child `generate` killed
/// at `budget_s` (the cell then says so, and larger sizes are skipped); a
/// point whose time, extrapolated from the previous one with the exponent
/// measured between the last two points (clamped to [1, 3]), would exceed
/// five times the cap is skipped and says so. Without `exe` (in process, no
/// way to stop a solve) the threshold is the cap itself, and before two
/// points the exponent is 2.3 (the reference solver's).
pub fn scaling(
    ns: &[usize],
    seed: u64,
    repeats1: usize,
    repeats2: usize,
    budget_s: f64,
    exe: Option<&Path>,
) -> Vec<ScalingPoint> {
    let mut out: Vec<ScalingPoint> = Vec::new();
    let mut done: Vec<(usize, f64)> = Vec::new();
    let mut stage2_dead: Option<String> = None;
    // In process a solve cannot be stopped, so a point predicted past the
    // cap is skipped; a capped child only when the exponent measured
    // between two earlier sizes predicts five times the cap.
    let threshold = if exe.is_some() {
        5.0 * budget_s
    } else {
        budget_s
    };
    for &n in ns {
        let reps = if n <= 10_000 { repeats1 } else { 1 };
        let s1 = timed_run(&bed_settings(n, DistKind::Normal, seed, Model::None), reps);
        let phi1 = s1.bed.as_ref().and_then(|b| b.metrics.packing_fraction);
        let exponent = match done.as_slice() {
            [.., (n0, t0), (n1, t1)] => {
                ((t1 / t0).ln() / (*n1 as f64 / *n0 as f64).ln()).clamp(1.0, 3.0)
            }
            _ => 2.3,
        };
        let predicted = done
            .last()
            .filter(|_| exe.is_none() || done.len() >= 2)
            .map(|&(m, t)| t * (n as f64 / m as f64).powf(exponent));
        let reps2 = if n <= 3000 { repeats2.max(1) } else { 1 };
        let (total, phi, status) = if let Some(why) = &stage2_dead {
            (Err(why.clone()), phi1, why.clone())
        } else if predicted.is_some_and(|p| p > threshold) {
            let why = format!(
                "skipped: predicted {:.0} s > {threshold:.0} s",
                predicted.unwrap_or(0.0)
            );
            (Err(why.clone()), phi1, why)
        } else if let Some(exe) = exe {
            let runs: Vec<(Cell, Option<f64>, String)> = (0..reps2)
                .map(|_| capped_generate(exe, n, seed, budget_s))
                .collect();
            let times: Vec<f64> = runs.iter().filter_map(|r| r.0.clone().ok()).collect();
            let last = runs
                .last()
                .cloned()
                .unwrap_or((Err("no run".into()), None, "".into()));
            if times.len() == runs.len() {
                let t = median(times);
                done.push((n, t));
                (Ok(t), last.1, last.2)
            } else {
                let failed = runs.iter().find(|r| r.0.is_err()).cloned().unwrap_or(last);
                stage2_dead = Some(format!("skipped: N = {n} {}", failed.2));
                (failed.0, failed.1.or(phi1), failed.2)
            }
        } else {
            let r = timed_run(
                &bed_settings(n, DistKind::Normal, seed, Model::Frictional),
                reps2,
            );
            let phi = r.bed.as_ref().and_then(|b| b.metrics.packing_fraction);
            match r.t2 {
                Ok(t2) => {
                    done.push((n, r.t1 + t2));
                    (Ok(r.t1 + t2), phi, r.status)
                }
                Err(e) => {
                    stage2_dead = Some(r.status.clone());
                    (Err(e), phi, r.status)
                }
            }
        };
        out.push(ScalingPoint {
            n,
            t1: s1.t1,
            total,
            packing_fraction: phi,
            status,
        });
    }
    out
}

/// The DEM column's result.
#[derive(Debug, Clone, PartialEq)]
pub struct DemResult {
    /// Disks poured.
    pub n: usize,
    /// Whether `KE / N < ke_tol m g d` was reached before the cap.
    pub settled: bool,
    /// The settling criterion (KE per disk over `m g d`).
    pub ke_tol: f64,
    /// Wall-clock time of the LAMMPS process (s).
    pub wall_s: f64,
    /// Simulated time reached (s).
    pub sim_time_s: f64,
    /// Time steps run.
    pub steps: u64,
    /// Time step (s).
    pub dt: f64,
    /// Final kinetic energy per disk over `m g d` (mean mass, mean
    /// diameter), averaged over the last window of `ke_window_s`.
    pub ke_over_mgd: f64,
    /// Window of the kinetic-energy average (s), [`dem_ke_window`].
    pub ke_window_s: f64,
    /// Packing fraction of the final positions (granpack's window and lens rules).
    pub packing_fraction: Option<f64>,
    /// Max over disks of `|net force| / (m g)` in the final state.
    pub max_residual: f64,
    /// Max disk-disk or disk-wall overlap over the smaller radius.
    pub max_overlap_over_r: f64,
    /// Mean overlap over r of overlapping pairs.
    pub mean_overlap_over_r: f64,
    /// Atoms LAMMPS lost (left the box).
    pub lost: usize,
    /// Free-fall time of the start's height, `sqrt(2 h / g)` (s): a lower
    /// bound on the simulated time a pour needs.
    pub fall_time_s: f64,
    /// Solid area fraction of the loose start (disk area over width times
    /// the start's top).
    pub start_fraction: f64,
    /// Lowest "% CPU use" LAMMPS reported for its runs (a loaded machine
    /// slows the wall clock, not the physics).
    pub cpu_share: Option<f64>,
    /// Taken from an identical earlier run (`reuse`).
    pub reused: bool,
    /// The settled bed (model `none`, geometric contacts with their overlaps).
    pub bed: Bed,
}

/// The loose start of the DEM pour: disks in placement order, left to right
/// in rows across the width, each dropped straight down onto the disks
/// already there (no rolling) and left `gap` of its radius above them and
/// from its row neighbour. Returns the centres and the top of the start.
pub fn pour_start(radii: &[f64], width: f64, gap: f64) -> (Vec<[f64; 2]>, f64) {
    let mut out: Vec<[f64; 2]> = Vec::with_capacity(radii.len());
    let mut x = 0.0;
    for &r in radii {
        let g = gap * r;
        if x + 2.0 * (r + g) > width {
            x = 0.0;
        }
        let xc = (x + r + g).min(width - r);
        x = xc + r + g;
        let mut y = r + g;
        for (p, &rj) in out.iter().zip(radii) {
            let dx = (xc - p[0]).abs();
            let s = r + rj + g;
            if dx < s {
                y = y.max(p[1] + (s * s - dx * dx).sqrt());
            }
        }
        out.push([xc, y]);
    }
    let top = out
        .iter()
        .zip(radii)
        .map(|(p, r)| p[1] + r)
        .fold(0.0, f64::max);
    (out, top)
}

/// Mass classes of the DEM run: atom type (1-based) of each disk and the
/// class's mass (geometric centre of its bin), `classes` log-spaced bins
/// over the bed's masses. `fix viscous ... scale` then gives every class
/// the drag `m / tau`: one damping time for all grains.
pub fn mass_classes(bed: &Bed, classes: usize) -> (Vec<usize>, Vec<f64>) {
    let (lo, hi) = bed.disks.iter().fold((f64::INFINITY, 0.0f64), |(a, b), d| {
        (a.min(d.m), b.max(d.m))
    });
    if bed.disks.is_empty() || hi <= lo {
        return (vec![1; bed.disks.len()], vec![hi.max(lo).max(0.0)]);
    }
    let (l0, span) = (lo.ln(), hi.ln() - lo.ln());
    let types = bed
        .disks
        .iter()
        .map(|d| (((d.m.ln() - l0) / span * classes as f64) as usize).min(classes - 1) + 1)
        .collect();
    let masses = (0..classes)
        .map(|b| (l0 + (b as f64 + 0.5) * span / classes as f64).exp())
        .collect();
    (types, masses)
}

/// Mass classes of the DEM run.
const DEM_CLASSES: usize = 16;
/// Damping times (s) of the DEM run's mass-proportional drag: while the
/// start falls (light: terminal velocity 0.2 m/s), then while it settles
/// (strong: kinetic energy decays ~ exp(-2 t / tau)). Measured on the
/// 1000-disk bed: a single 0.01 s took ~0.09 s simulated to approach the
/// criterion, 0.002 s slowed the last rearrangements to its terminal
/// velocity, 0.02 s then 0.004 s settled fastest. Re-measured with the
/// 1/5 step from one state at 0.077 s: 0.004 s met the criterion 0.027 s
/// later, 0.002 s had not at 0.031 s (a region still creeping), 0.001 s
/// left a region sinking at ~1/3 of its terminal velocity for 0.02 s.
pub const DEM_DRAG_TAU: [f64; 2] = [0.02, 0.004];
/// Gap of the loose start, in radii.
const DEM_START_GAP: f64 = 0.05;

/// Fraction of the lightest pair's contact time taken as the DEM time step.
/// Velocity Verlet is stable for `omega dt < 2`; at 1/5 a light disk
/// pressed by six heavy neighbours has `omega dt ~ 1.1`, and the statics
/// (the settled forces) do not depend on the step. Measured on the
/// 1000-disk bed: 1/5 runs as 1/10 did (no atoms lost, same decay), in
/// half the steps; with the normal damping at critical for the lightest
/// pair it blows up, so that stays at 1/10 critical.
pub const DEM_DT_FRACTION: f64 = 0.2;

/// Time step of the DEM run: [`DEM_DT_FRACTION`] of the contact time of
/// the two lightest grains, `pi sqrt(m_eff / k_n)`, `m_eff = m_min / 2`.
fn dem_dt(m_min: f64, k_n: f64) -> f64 {
    std::f64::consts::PI * (0.5 * m_min / k_n).sqrt() * DEM_DT_FRACTION
}

/// Samples of the kinetic energy per window of the settling criterion.
const DEM_KE_SAMPLES: u64 = 80;

/// Window (s) over which the DEM's kinetic energy is averaged before it is
/// compared with the criterion: twice the period of the bed's slowest
/// elastic mode, estimated `4 H / c` with the wave speed
/// `c = d sqrt(k_n / m)` (mean d, mean m) and `H` the bed's height. An
/// instantaneous check stops at a zero crossing of an oscillation: measured
/// on the 1000-disk bed, it stopped with KE/N at 2e-9 m g d once while the
/// window's mean was ~1e-5 m g d and a grain's net force was 0.5 m g.
pub fn dem_ke_window(height: f64, d_mean: f64, m_mean: f64, k_n: f64) -> f64 {
    2.0 * 4.0 * height / (d_mean * (k_n / m_mean).sqrt())
}

/// The LAMMPS data file of the loose start (`atom_style sphere`, 2D):
/// diameters and densities of the granpack bed's disks, one atom type per
/// mass class ([`mass_classes`]).
pub fn lammps_data(bed: &Bed, start: &[[f64; 2]], top: f64) -> String {
    let rmax = bed.rmax();
    let w = bed.container.width;
    let (types, masses) = mass_classes(bed, DEM_CLASSES);
    let mut s = String::new();
    s += "granpack tables: DEM pour-and-settle start (disks dropped in rows, loose)\n\n";
    s += &format!("{} atoms\n{} atom types\n\n", bed.disks.len(), masses.len());
    s += &format!("{:?} {:?} xlo xhi\n", -0.05 * w, 1.05 * w);
    s += &format!("{:?} {:?} ylo yhi\n", -rmax, top);
    s += &format!("{:?} {:?} zlo zhi\n\nAtoms # sphere\n\n", -rmax, rmax);
    for (k, (d, p)) in bed.disks.iter().zip(start).enumerate() {
        s += &format!(
            "{} {} {:?} {:?} {:?} {:?} 0.0\n",
            k + 1,
            types[k],
            2.0 * d.r,
            bed.material.density,
            p[0],
            p[1]
        );
    }
    s
}

/// The LAMMPS input deck: Hookean contacts with history (the bed's `k_n`,
/// `k_t`, `mu`), granular walls at `x = 0`, `x = W`, `y = 0`, gravity,
/// normal damping of 1/10 critical for the lightest pair, and a drag
/// `m v / tau` on every grain ([`DEM_DRAG_TAU`]; `fix viscous` scaled per
/// mass class) to settle in reasonable time; it adds no force at rest. A
/// pour phase of `t_gate` (light drag), then a settling phase (strong drag)
/// until the kinetic energy per disk, averaged over `window_s`
/// (`DEM_KE_SAMPLES` samples, checked at the end of each window), is
/// below `ke_ref`, or the wall-clock time reaches `cap_s`; then the drag is
/// removed and the forces are evaluated once more (`run 0`) for the dump,
/// so the residual is that of contacts and gravity.
pub fn lammps_deck(
    bed: &Bed,
    dt: f64,
    ke_ref: f64,
    t_gate: f64,
    window_s: f64,
    cap_s: f64,
) -> String {
    let m = &bed.material;
    let m_min = bed.disks.iter().map(|d| d.m).fold(f64::INFINITY, f64::min);
    let omega = (m.k_n / (0.5 * m_min)).sqrt();
    let gamma_n = 0.2 * omega;
    let w = bed.container.width;
    let skin = 0.2 * bed.rmax();
    let gran = format!("{:?} {:?} {:?} NULL {:?} 1", m.k_n, m.k_t, gamma_n, m.mu);
    let (_, masses) = mass_classes(bed, DEM_CLASSES);
    let m0 = masses
        .first()
        .copied()
        .unwrap_or(1.0)
        .max(f64::MIN_POSITIVE);
    let scales: String = masses
        .iter()
        .enumerate()
        .map(|(k, mk)| format!(" scale {} {:?}", k + 1, mk / m0))
        .collect();
    let drag = |tau: f64| format!("{:?}{scales}", m0 / tau);
    let pour_steps = (t_gate / dt).ceil().max(1.0) as u64;
    // KE/N sampled every `every` steps, averaged over `DEM_KE_SAMPLES`.
    let every = ((window_s / dt / DEM_KE_SAMPLES as f64).ceil() as u64).max(1);
    let window = every * DEM_KE_SAMPLES;
    format!(
        "# granpack tables: DEM pour-and-settle of the granpack bed's radii\n\
units si\n\
dimension 2\n\
atom_style sphere\n\
boundary f f p\n\
comm_modify vel yes\n\
atom_modify map array\n\
read_data dem.data\n\
neighbor {skin:?} bin\n\
neigh_modify delay 0 every 1 check yes\n\
pair_style gran/hooke/history {gran}\n\
pair_coeff * *\n\
fix walls all wall/gran hooke/history {gran} xplane 0.0 {w:?}\n\
fix floor all wall/gran hooke/history {gran} yplane 0.0 NULL\n\
fix grav all gravity {g:?} vector 0 -1 0\n\
fix integ all nve/sphere\n\
# pour: drag m v / tau, tau = {tau1:?} s, for every mass class (type)\n\
fix drag all viscous {drag1}\n\
fix twod all enforce2d\n\
timestep {dt:?}\n\
compute ke all ke\n\
compute rot all erotate/sphere\n\
variable kepn equal (c_ke+c_rot)/atoms\n\
# KE/N averaged over a window of {window} steps ({window_s:.3e} s)\n\
fix keavg all ave/time {every} {samples} {window} v_kepn file dem.ke\n\
variable crit equal f_keavg/{ke_ref:?}+(time<{t_gate:?})\n\
thermo_style custom step time c_ke c_rot v_kepn atoms cpu\n\
thermo_modify lost ignore norm no flush yes\n\
thermo 20000\n\
# one wall-clock cap over both runs (a run's cpu restarts at 0)\n\
timer timeout {cap:.0} every 500\n\
run {pour_steps}\n\
# settle: tau = {tau2:?} s until the window's KE/N < ke_ref (or the time cap)\n\
unfix drag\n\
fix drag all viscous {drag2}\n\
fix settle all halt {window} v_crit < 1.0 error continue\n\
run 2000000000\n\
timer timeout off\n\
unfix drag\n\
unfix settle\n\
unfix keavg\n\
run 0\n\
print \"GRANPACK_END $(step) $(time:%.10e) $(v_kepn:%.10e) $(atoms)\"\n\
write_dump all custom dem.dump id radius mass x y vx vy fx fy tqz modify sort id format float %.17g\n",
        g = m.g,
        samples = DEM_KE_SAMPLES,
        cap = cap_s.ceil().max(1.0),
        tau1 = DEM_DRAG_TAU[0],
        tau2 = DEM_DRAG_TAU[1],
        drag1 = drag(DEM_DRAG_TAU[0]),
        drag2 = drag(DEM_DRAG_TAU[1]),
    )
}

/// One atom of a LAMMPS dump.
#[derive(Debug, Clone, PartialEq)]
pub struct DumpAtom {
    /// LAMMPS id (1-based, = placement order + 1).
    pub id: usize,
    /// Radius.
    pub r: f64,
    /// Mass.
    pub m: f64,
    /// Centre.
    pub x: f64,
    /// Centre.
    pub y: f64,
    /// Net force (contacts, walls and gravity; enforce2d zeroes z).
    pub f: [f64; 2],
    /// Net torque about z.
    pub tq: f64,
}

/// Parses a `write_dump ... custom` file with columns `id radius mass x y ... fx fy tqz`.
///
/// # Errors
/// A missing column or an unparsable number (named).
pub fn read_dump(text: &str) -> std::result::Result<Vec<DumpAtom>, String> {
    let mut lines = text.lines();
    let header = loop {
        match lines.next() {
            Some(l) if l.starts_with("ITEM: ATOMS") => break l,
            Some(_) => {}
            None => return Err("no ITEM: ATOMS section".into()),
        }
    };
    let cols: Vec<&str> = header.split_whitespace().skip(2).collect();
    let col = |name: &str| {
        cols.iter()
            .position(|c| *c == name)
            .ok_or_else(|| format!("dump has no column {name}"))
    };
    let idx = [
        col("id")?,
        col("radius")?,
        col("mass")?,
        col("x")?,
        col("y")?,
        col("fx")?,
        col("fy")?,
        col("tqz")?,
    ];
    let mut out = Vec::new();
    for (k, l) in lines.enumerate() {
        let v: Vec<&str> = l.split_whitespace().collect();
        if v.len() != cols.len() {
            return Err(format!("atom line {}: {} columns", k + 1, v.len()));
        }
        let num = |i: usize| {
            v[i].parse::<f64>()
                .map_err(|_| format!("atom line {}: {:?} is not a number", k + 1, v[i]))
        };
        out.push(DumpAtom {
            id: num(idx[0])? as usize,
            r: num(idx[1])?,
            m: num(idx[2])?,
            x: num(idx[3])?,
            y: num(idx[4])?,
            f: [num(idx[5])?, num(idx[6])?],
            tq: num(idx[7])?,
        });
    }
    Ok(out)
}

/// Runs LAMMPS on `work/in.pour` (log `work/dem.log`), with a wall-clock
/// backstop of 1.5 x the cap + 60 s (the deck stops itself at the cap).
fn run_lammps(lmp: &Path, work: &Path, cap_s: f64) -> Result<(std::process::ExitStatus, f64)> {
    let io = |source| Error::Io {
        path: lmp.to_path_buf(),
        source,
    };
    let t0 = Instant::now();
    let mut child = std::process::Command::new(lmp)
        .current_dir(work)
        .args([
            "-in", "in.pour", "-log", "dem.log", "-screen", "none", "-nocite",
        ])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .map_err(io)?;
    let hard = std::time::Duration::from_secs_f64(cap_s * 1.5 + 60.0);
    loop {
        if let Some(st) = child.try_wait().map_err(io)? {
            return Ok((st, t0.elapsed().as_secs_f64()));
        }
        if t0.elapsed() > hard {
            let _ = child.kill();
            let _ = child.wait();
            return Err(Error::setting(
                "lmp",
                format!(
                    "LAMMPS ran past {:.0} s and was stopped",
                    hard.as_secs_f64()
                ),
            ));
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// Pours the radii of `settings`' stage-1 bed into the same container with
/// LAMMPS (in a work directory under `work`) and measures the settled bed
/// with granpack's metrics.
///
/// # Errors
/// LAMMPS missing or failing (its last log lines), a dump that does not
/// match the radii or masses.
pub fn run_dem(settings: &GenerateSettings, dem: &DemSettings, work: &Path) -> Result<DemResult> {
    let mut s = settings.clone();
    s.packing.n = Some(dem.n);
    s.equilibrium.model = Model::None;
    let (bed, _) = generate(&s, false)?;
    let io = |path: &Path| {
        let p = path.to_path_buf();
        move |source| Error::Io { path: p, source }
    };
    std::fs::create_dir_all(work).map_err(io(work))?;
    let radii: Vec<f64> = bed.disks.iter().map(|d| d.r).collect();
    let (start, start_top) = pour_start(&radii, bed.container.width, DEM_START_GAP);
    let start_fraction = radii
        .iter()
        .map(|r| std::f64::consts::PI * r * r)
        .sum::<f64>()
        / (bed.container.width * start_top).max(f64::MIN_POSITIVE);
    let top = start_top + 2.0 * bed.rmax();
    let n = bed.disks.len() as f64;
    let m_mean = bed.disks.iter().map(|d| d.m).sum::<f64>() / n;
    let d_mean = bed.disks.iter().map(|d| 2.0 * d.r).sum::<f64>() / n;
    let m_min = bed.disks.iter().map(|d| d.m).fold(f64::INFINITY, f64::min);
    let g = bed.material.g;
    let ke_ref = dem.ke_tol * m_mean * g * d_mean;
    let dt = dem_dt(m_min, bed.material.k_n);
    // The pour phase: the free fall of the start's top to the height of a
    // bed at solid fraction 0.8 (at least one largest diameter).
    let bed_height = radii
        .iter()
        .map(|r| std::f64::consts::PI * r * r)
        .sum::<f64>()
        / (0.8 * bed.container.width);
    let t_gate = (2.0 * (start_top - bed_height).max(2.0 * bed.rmax()) / g).sqrt();
    let window = dem_ke_window(bed_height, d_mean, m_mean, bed.material.k_n);
    let write = |name: &str, text: &str| {
        let p = work.join(name);
        std::fs::write(&p, text).map_err(io(&p))
    };
    let data = lammps_data(&bed, &start, top);
    let deck = lammps_deck(&bed, dt, ke_ref, t_gate, window, dem.cap_s);
    let same =
        |name: &str, text: &str| std::fs::read_to_string(work.join(name)).is_ok_and(|t| t == text);
    let earlier_wall = std::fs::read_to_string(work.join("dem.wall"))
        .ok()
        .and_then(|t| t.trim().parse::<f64>().ok());
    let reused = dem.reuse
        && earlier_wall.is_some()
        && same("dem.data", &data)
        && same("in.pour", &deck)
        && work.join("dem.dump").is_file();
    let wall_s = if reused {
        earlier_wall.unwrap_or(f64::NAN)
    } else {
        write("dem.data", &data)?;
        write("in.pour", &deck)?;
        let _ = std::fs::remove_file(work.join("dem.dump"));
        let _ = std::fs::remove_file(work.join("dem.wall"));
        let (status, wall) = run_lammps(&dem.lmp, work, dem.cap_s)?;
        if !status.success() {
            let log = std::fs::read_to_string(work.join("dem.log")).unwrap_or_default();
            let tail = log.lines().rev().take(3).collect::<Vec<_>>().join(" | ");
            return Err(Error::setting(
                "lmp",
                format!("LAMMPS failed ({status}): {tail}"),
            ));
        }
        write("dem.wall", &format!("{wall:?}\n"))?;
        wall
    };
    let log = std::fs::read_to_string(work.join("dem.log")).unwrap_or_default();
    let tail = || log.lines().rev().take(3).collect::<Vec<_>>().join(" | ");
    let end = log
        .lines()
        .find_map(|l| l.strip_prefix("GRANPACK_END "))
        .ok_or_else(|| Error::setting("lmp", format!("no end line in dem.log: {}", tail())))?;
    let f: Vec<f64> = end
        .split_whitespace()
        .map(|v| v.parse().unwrap_or(f64::NAN))
        .collect();
    let (steps, sim_time, kepn, atoms) = (f[0] as u64, f[1], f[2], f[3] as usize);
    // Settled: the halt fired (its value is the window's mean KE/N over
    // ke_ref); otherwise the last window's mean from `dem.ke`.
    let halt = log.lines().find_map(|l| {
        let rest = l.strip_prefix("Fix halt condition for fix-id settle met on step ")?;
        let v = rest
            .split_once(" with value ")?
            .1
            .split_whitespace()
            .next()?;
        v.parse::<f64>().ok()
    });
    let last_window = std::fs::read_to_string(work.join("dem.ke"))
        .ok()
        .and_then(|t| {
            t.lines()
                .rev()
                .find(|l| !l.starts_with('#') && !l.trim().is_empty())
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        });
    let ke_window = halt.map(|v| v * ke_ref).or(last_window).unwrap_or(kepn);
    // LAMMPS's "% CPU use" of its runs: the lowest says how much of a core
    // a loaded machine left it.
    let cpu_share = log
        .lines()
        .filter_map(|l| {
            l.split_once("% CPU use")
                .and_then(|(a, _)| a.trim().parse::<f64>().ok())
        })
        .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.min(v))));
    let dump_path = work.join("dem.dump");
    let dump = std::fs::read_to_string(&dump_path).map_err(io(&dump_path))?;
    let atoms_v = read_dump(&dump).map_err(|reason| Error::Format {
        path: dump_path.clone(),
        line: None,
        reason,
    })?;
    let mut disks = Vec::with_capacity(atoms_v.len());
    let mut max_res: f64 = 0.0;
    for a in &atoms_v {
        let d0 = bed
            .disks
            .get(a.id.wrapping_sub(1))
            .ok_or_else(|| Error::Format {
                path: dump_path.clone(),
                line: None,
                reason: format!("atom id {} out of range", a.id),
            })?;
        if (a.r - d0.r).abs() > 1e-12 * d0.r || (a.m - d0.m).abs() > 1e-9 * d0.m {
            return Err(Error::Format {
                path: dump_path.clone(),
                line: None,
                reason: format!(
                    "atom {}: radius/mass {:e}/{:e} differ from granpack's {:e}/{:e}",
                    a.id, a.r, a.m, d0.r, d0.m
                ),
            });
        }
        max_res = max_res
            .max(a.f[0].hypot(a.f[1]) / (a.m * g))
            .max(a.tq.abs() / (a.m * g * a.r));
        disks.push(Disk {
            x: a.x,
            y: a.y,
            r: a.r,
            m: a.m,
            supports: [Support::Wall(Wall::Bottom); 2],
            theta: None,
        });
    }
    let mut settled_bed = Bed {
        schema: SCHEMA.into(),
        provenance: Provenance {
            version: env!("CARGO_PKG_VERSION").into(),
            command: "LAMMPS pour-and-settle (granpack tables)".into(),
            seed: settings.seed,
            settings: None,
        },
        container: Container {
            width: bed.container.width,
        },
        material: bed.material,
        model: Model::None,
        disks,
        contacts: Vec::new(),
        wall_contacts: Vec::new(),
        metrics: Metrics::default(),
    };
    let (contacts, walls) = crate::metrics::touching(&settled_bed, 1e-9);
    let ov: Vec<f64> = contacts
        .iter()
        .map(|c| c.overlap / settled_bed.disks[c.i].r.min(settled_bed.disks[c.j].r))
        .chain(walls.iter().map(|c| c.overlap / settled_bed.disks[c.i].r))
        .collect();
    settled_bed.contacts = contacts;
    settled_bed.wall_contacts = walls;
    settled_bed.metrics = crate::metrics::measure(&settled_bed);
    let pressed: Vec<f64> = ov.iter().copied().filter(|o| *o > 0.0).collect();
    Ok(DemResult {
        n: bed.disks.len(),
        settled: halt.is_some_and(|v| v < 1.0),
        ke_tol: dem.ke_tol,
        wall_s,
        sim_time_s: sim_time,
        steps,
        dt,
        ke_over_mgd: ke_window / (m_mean * g * d_mean),
        ke_window_s: window,
        packing_fraction: settled_bed.metrics.packing_fraction,
        max_residual: max_res,
        max_overlap_over_r: pressed.iter().copied().fold(0.0, f64::max),
        mean_overlap_over_r: if pressed.is_empty() {
            0.0
        } else {
            pressed.iter().sum::<f64>() / pressed.len() as f64
        },
        lost: bed.disks.len().saturating_sub(atoms),
        fall_time_s: (2.0 * top / g).sqrt(),
        start_fraction,
        cpu_share,
        reused,
        bed: settled_bed,
    })
}

/// Table 1's measurements.
#[derive(Debug, Clone)]
pub struct Table1 {
    /// Disks.
    pub n: usize,
    /// Stage 1 only.
    pub aft: Timed,
    /// The default pipeline.
    pub granpack: Timed,
    /// The DEM column, or why it is missing.
    pub dem: std::result::Result<DemResult, String>,
    /// The complexity fit's points.
    pub scaling: Vec<ScalingPoint>,
}

fn report_bed(t1: &Table1) -> Option<Bed> {
    t1.granpack.t2.as_ref().ok()?;
    t1.granpack.bed.clone()
}

fn phi_of(t: &Timed) -> Cell {
    t.bed
        .as_ref()
        .and_then(|b| b.metrics.packing_fraction)
        .ok_or_else(|| "window empty".to_string())
}

impl Table1 {
    fn rows(&self) -> Vec<(&'static str, [String; 3], [String; 3])> {
        let g = &self.granpack;
        let g_ok = g.t2.is_ok();
        let gm = g.bed.as_ref().map(|b| &b.metrics);
        let gcell = |v: Option<f64>| -> Cell {
            if g_ok {
                v.ok_or_else(|| "n/a".to_string())
            } else {
                Err(g.status.clone())
            }
        };
        let aft_exp = fit_exponent(&self.scaling.iter().map(|p| (p.n, p.t1)).collect::<Vec<_>>());
        // Only sizes whose stage 2 converged within the cap enter the fit.
        let g_exp = fit_exponent(
            &self
                .scaling
                .iter()
                .filter(|p| p.status == "converged")
                .filter_map(|p| p.total.as_ref().ok().map(|t| (p.n, *t)))
                .collect::<Vec<_>>(),
        );
        let left_out: Vec<String> = self
            .scaling
            .iter()
            .filter(|p| p.status != "converged")
            .map(|p| format!("N = {}: {}", p.n, p.status))
            .collect();
        let exp = |e: Option<(f64, usize, usize)>, with_left_out: bool| {
            let tail = if with_left_out && !left_out.is_empty() {
                format!("; left out: {}", left_out.join("; "))
            } else {
                String::new()
            };
            e.map_or(
                format!("n/a (fewer than 2 sizes converged within the time cap{tail})"),
                |(a, lo, hi)| format!("N^{a:.2} (N = {lo}..{hi}{tail})"),
            )
        };
        let d = self.dem.as_ref();
        let dem_time = d.map_or("n/a".into(), |r| {
            if r.settled {
                format!("{:.1} s", r.wall_s)
            } else {
                format!("> {:.0} s (not settled at the cap)", r.wall_s)
            }
        });
        let csv = |c: &Cell| csv_cell(c);
        let dcell = |f: &dyn Fn(&DemResult) -> Option<f64>| -> Cell {
            d.ok().and_then(f).ok_or_else(|| "n/a".to_string())
        };
        let total = g.t2.as_ref().map(|t2| g.t1 + t2).map_err(|e| e.clone());
        let unsettled = match d {
            Ok(r) if !r.settled && r.packing_fraction.is_some() => " (unsettled)",
            _ => "",
        };
        vec![
            (
                "time",
                [
                    dem_time,
                    format!("{} s", fmt_num(self.aft.t1, 4)),
                    total
                        .as_ref()
                        .map_or("n/a".into(), |t| format!("{} s", fmt_num(*t, 4))),
                ],
                [
                    csv(&dcell(&|r| Some(r.wall_s))),
                    format!("{:?}", self.aft.t1),
                    csv(&total),
                ],
            ),
            (
                "packing fraction",
                [
                    fmt_cell(&dcell(&|r| r.packing_fraction), 4) + unsettled,
                    fmt_cell(&phi_of(&self.aft), 4),
                    fmt_cell(&gcell(gm.and_then(|m| m.packing_fraction)), 4),
                ],
                [
                    csv(&dcell(&|r| r.packing_fraction)),
                    csv(&phi_of(&self.aft)),
                    csv(&gcell(gm.and_then(|m| m.packing_fraction))),
                ],
            ),
            (
                "porosity",
                [
                    fmt_cell(&dcell(&|r| r.packing_fraction.map(|p| 1.0 - p)), 4) + unsettled,
                    fmt_cell(&phi_of(&self.aft).map(|p| 1.0 - p), 4),
                    fmt_cell(&gcell(gm.and_then(|m| m.porosity)), 4),
                ],
                [
                    csv(&dcell(&|r| r.packing_fraction.map(|p| 1.0 - p))),
                    csv(&phi_of(&self.aft).map(|p| 1.0 - p)),
                    csv(&gcell(gm.and_then(|m| m.porosity))),
                ],
            ),
            (
                "gravity overlaps",
                [
                    d.map_or("n/a".into(), |r| {
                        if r.max_overlap_over_r > 0.0 {
                            "yes"
                        } else {
                            "no"
                        }
                        .into()
                    }),
                    "no".into(),
                    if g_ok {
                        if gm.and_then(|m| m.max_overlap_over_r).unwrap_or(0.0) > 0.0 {
                            "yes"
                        } else {
                            "no"
                        }
                        .into()
                    } else {
                        "n/a".into()
                    },
                ],
                [
                    d.map_or(String::new(), |r| (r.max_overlap_over_r > 0.0).to_string()),
                    "false".into(),
                    if g_ok {
                        (gm.and_then(|m| m.max_overlap_over_r).unwrap_or(0.0) > 0.0).to_string()
                    } else {
                        String::new()
                    },
                ],
            ),
            (
                "mean overlap / r",
                [
                    fmt_cell(&dcell(&|r| Some(r.mean_overlap_over_r)), 3),
                    "0".into(),
                    fmt_cell(&gcell(gm.and_then(|m| m.mean_overlap_over_r)), 3),
                ],
                [
                    csv(&dcell(&|r| Some(r.mean_overlap_over_r))),
                    "0.0".into(),
                    csv(&gcell(gm.and_then(|m| m.mean_overlap_over_r))),
                ],
            ),
            (
                "max overlap / r",
                [
                    fmt_cell(&dcell(&|r| Some(r.max_overlap_over_r)), 3),
                    "0".into(),
                    fmt_cell(&gcell(gm.and_then(|m| m.max_overlap_over_r)), 3),
                ],
                [
                    csv(&dcell(&|r| Some(r.max_overlap_over_r))),
                    "0.0".into(),
                    csv(&gcell(gm.and_then(|m| m.max_overlap_over_r))),
                ],
            ),
            (
                "max residual |F| / mg",
                [
                    fmt_cell(&dcell(&|r| Some(r.max_residual)), 2) + unsettled,
                    "n/a (no forces)".into(),
                    fmt_cell(&gcell(gm.and_then(|m| m.max_residual)), 2),
                ],
                [
                    csv(&dcell(&|r| Some(r.max_residual))),
                    String::new(),
                    csv(&gcell(gm.and_then(|m| m.max_residual))),
                ],
            ),
            (
                "measured complexity",
                [
                    "not measured (one size)".into(),
                    exp(aft_exp, false),
                    exp(g_exp, true),
                ],
                [
                    String::new(),
                    aft_exp.map_or(String::new(), |e| format!("{:?}", e.0)),
                    g_exp.map_or(String::new(), |e| format!("{:?}", e.0)),
                ],
            ),
        ]
    }

    /// Writes the Markdown table (with the draft's numbers and notes).
    pub fn write_md(&self, dem_note: &str, w: &mut dyn Write) -> std::io::Result<()> {
        writeln!(
            w,
            "**Table 1.** {} disks, radii normal on [40, 400] um (diameters 80-800 um), seed as recorded; times are wall-clock on this machine (median of repeats).\n",
            self.n
        )?;
        writeln!(
            w,
            "| | DEM (LAMMPS pour-and-settle) | AFT only (stage 1) | granpack (stage 1 + 2, default model) |"
        )?;
        writeln!(w, "|---|---|---|---|")?;
        for (name, md, _) in self.rows() {
            writeln!(w, "| {name} | {} | {} | {} |", md[0], md[1], md[2])?;
        }
        writeln!(w)?;
        writeln!(w, "Notes:\n")?;
        match &self.dem {
            Ok(r) => {
                let rate = r.steps as f64 / r.wall_s.max(1e-9);
                writeln!(
                    w,
                    "- DEM: {} disks (the granpack bed's radii, same seed) in the same container. Loose start: in placement order, rows across the width, each disk dropped straight down onto those below without rolling and left 5 % of its radius apart (solid fraction {:.3} up to the start's top). Hookean contacts with history (same k_n, k_t = 2/7 k_n, mu), granular walls, normal damping 1/10 critical for the lightest pair, and a drag m v / tau on every grain (`fix viscous` scaled over {} mass classes: one damping time for all sizes; tau = {} s while the start falls, then {} s; no force at rest, removed before the final force evaluation). Time step {:.3e} s (1/{:.0} of the lightest pair's contact time), {} steps ({:.0} steps/s{}), {:.4} s simulated; {}; KE/N = {:.2e} m g d averaged over the last {:.2} ms (criterion {:e}, on the mean over windows of that length, twice the estimated period of the bed's slowest elastic mode){}. The run is deterministic (a rerun of the same deck takes the same steps; only its wall-clock time depends on the machine's load).",
                    r.n,
                    r.start_fraction,
                    DEM_CLASSES,
                    DEM_DRAG_TAU[0],
                    DEM_DRAG_TAU[1],
                    r.dt,
                    1.0 / DEM_DT_FRACTION,
                    r.steps,
                    rate,
                    r.cpu_share.map_or(String::new(), |c| format!(
                        "; LAMMPS got as little as {c:.0} % of a core on this shared machine"
                    )),
                    r.sim_time_s,
                    if r.settled {
                        "settled"
                    } else {
                        "stopped at the wall-clock cap, not settled: its packing fraction, overlaps and residual describe grains still moving"
                    },
                    r.ke_over_mgd,
                    r.ke_window_s * 1e3,
                    r.ke_tol,
                    if r.lost > 0 {
                        format!(", {} atoms lost", r.lost)
                    } else {
                        String::new()
                    }
                )?;
                if !r.settled {
                    writeln!(
                        w,
                        "- Lower bound for the DEM to settle: the free fall of the start's height alone is {:.3} s simulated = {:.0} steps, i.e. about {:.0} s of wall-clock at the measured rate.",
                        r.fall_time_s,
                        r.fall_time_s / r.dt,
                        r.fall_time_s / r.dt / rate
                    )?;
                }
                if r.reused {
                    writeln!(
                        w,
                        "- The DEM run was reused from an earlier run with identical deck and data (`--reuse-dem`); its time is that run's."
                    )?;
                }
                if !dem_note.is_empty() {
                    writeln!(w, "- {dem_note}")?;
                }
            }
            Err(e) => writeln!(w, "- DEM column not run: {e}.")?,
        }
        if let Err(e) = &self.granpack.t2 {
            writeln!(w, "- granpack column: stage 2 unavailable ({e}).")?;
        }
        writeln!(
            w,
            "- Complexity: least-squares slope of ln(time) against ln(N) over the sizes in `scaling.csv` (normal radii, same seed)."
        )?;
        writeln!(
            w,
            "\nThe draft's Table 1 (its \"porosity\" is the solid fraction):\n"
        )?;
        writeln!(
            w,
            "| | time | \"porosity\" | consider gravity | complexity |"
        )?;
        writeln!(w, "|---|---|---|---|---|")?;
        for (c, t, p, g, o) in draft::TABLE1 {
            writeln!(w, "| {c} | {t} | {p} | {g} | {o} |")?;
        }
        Ok(())
    }

    /// Writes the CSV (one row per quantity).
    pub fn write_csv(&self, w: &mut dyn Write) -> std::io::Result<()> {
        writeln!(w, "quantity,dem,aft,granpack")?;
        for (name, _, c) in self.rows() {
            writeln!(
                w,
                "{},{},{},{}",
                name.replace(' ', "_").replace('/', "over").replace('|', ""),
                c[0],
                c[1],
                c[2]
            )?;
        }
        writeln!(
            w,
            "dem_settled,{},,",
            self.dem
                .as_ref()
                .map_or(String::new(), |r| r.settled.to_string())
        )?;
        writeln!(
            w,
            "n_disks,{},{},{}",
            self.dem.as_ref().map_or(String::new(), |r| r.n.to_string()),
            self.n,
            self.n
        )
    }
}

/// Writes the scaling points.
pub fn write_scaling_csv(points: &[ScalingPoint], w: &mut dyn Write) -> std::io::Result<()> {
    writeln!(w, "n,time_stage1_s,time_total_s,packing_fraction,status")?;
    for p in points {
        writeln!(
            w,
            "{},{:?},{},{},{}",
            p.n,
            p.t1,
            csv_cell(&p.total),
            p.packing_fraction
                .map_or(String::new(), |v| format!("{v:?}")),
            p.status.replace(',', ";")
        )?;
    }
    Ok(())
}

/// One row of Table 2.
#[derive(Debug, Clone)]
pub struct Table2Row {
    /// Distribution.
    pub dist: DistKind,
    /// Stage-1 ensemble.
    pub stage1: Vec<RunRecord>,
    /// Default-pipeline ensemble.
    pub relaxed: Vec<RunRecord>,
}

fn summary(records: &[RunRecord], f: impl Fn(&RunRecord) -> Option<f64>) -> Option<Summary> {
    let v: Vec<f64> = records
        .iter()
        .filter(|r| !r.status.starts_with("error"))
        .filter_map(f)
        .collect();
    Summary::of(&v)
}

fn pm(s: &Option<Summary>, digits: usize) -> String {
    s.as_ref().map_or("n/a".into(), |s| {
        format!(
            "{} +- {}",
            fmt_num(s.mean, digits),
            fmt_num(s.sd, digits.clamp(1, 2) + 2)
        )
    })
}

impl Table2Row {
    fn failed(&self) -> usize {
        self.relaxed
            .iter()
            .filter(|r| r.status != "converged")
            .count()
    }
    fn stage2_error(&self) -> Option<String> {
        self.relaxed
            .iter()
            .find(|r| r.status.starts_with("error"))
            .map(|r| r.status.clone())
    }
    /// The runs whose stage 2 converged (the packing-fraction statistics use these only).
    pub fn converged(&self) -> Vec<RunRecord> {
        self.relaxed
            .iter()
            .filter(|r| r.status == "converged")
            .cloned()
            .collect()
    }
    /// The stage-2 statuses other than `converged`, with their counts.
    fn other_statuses(&self) -> String {
        let mut v: Vec<String> = self
            .relaxed
            .iter()
            .filter(|r| r.status != "converged" && !r.status.starts_with("error"))
            .map(|r| r.status.clone())
            .collect();
        v.sort();
        let mut out: Vec<String> = Vec::new();
        let mut k = 0;
        while k < v.len() {
            let c = v[k..].iter().take_while(|x| **x == v[k]).count();
            out.push(format!("{c} {}", v[k]));
            k += c;
        }
        out.join("; ")
    }
    fn total_time(&self) -> Option<Summary> {
        summary(&self.relaxed, |r| Some(r.time_stage1_s? + r.time_stage2_s?))
    }
}

/// Runs Table 2: `seeds` beds of each distribution, stage 1 and the default pipeline.
///
/// # Errors
/// Invalid settings.
pub fn table2(n: usize, seeds: usize, seed: u64) -> Result<Vec<Table2Row>> {
    let dists = [
        DistKind::Normal,
        DistKind::Bernoulli,
        DistKind::Exponential,
        DistKind::Uniform,
    ];
    dists
        .iter()
        .map(|&dist| {
            let s1 = bed_settings(n, dist, seed, Model::None);
            let s2 = bed_settings(n, dist, seed, Model::Frictional);
            Ok(Table2Row {
                dist,
                stage1: crate::ensemble::run(&s1, seeds, Shard::ALL, true, &|| {})?,
                relaxed: crate::ensemble::run(&s2, seeds, Shard::ALL, true, &|| {})?,
            })
        })
        .collect()
}

/// Writes Table 2 as Markdown.
pub fn write_table2_md(rows: &[Table2Row], n: usize, w: &mut dyn Write) -> std::io::Result<()> {
    let seeds = rows.first().map_or(0, |r| r.relaxed.len());
    writeln!(
        w,
        "**Table 2.** {n} disks, radii on [40, 400] um, {seeds} seeds per distribution (mean +- sd over seeds; the granpack packing fraction and porosity over the runs whose stage 2 converged); time = stage 1 + stage 2 wall-clock per bed over all runs, beds run two at a time on 2 cores.\n"
    )?;
    writeln!(
        w,
        "| distribution | packing fraction (granpack) | porosity | time (s) | packing fraction (stage 1 only) | stage-1 time (s) | not converged | draft \"porosity\" | draft time (s) |"
    )?;
    writeln!(w, "|---|---|---|---|---|---|---|---|---|")?;
    for r in rows {
        let d = draft::TABLE2
            .iter()
            .find(|d| d.0 == r.dist.name())
            .copied()
            .unwrap_or(("", f64::NAN, f64::NAN));
        writeln!(
            w,
            "| {} | {} | {} | {} | {} | {} | {} / {}{} | {} | {} |",
            r.dist.name(),
            pm(&summary(&r.converged(), |x| x.packing_fraction), 4),
            pm(&summary(&r.converged(), |x| x.porosity), 4),
            pm(&r.total_time(), 3),
            pm(&summary(&r.stage1, |x| x.packing_fraction), 4),
            pm(&summary(&r.stage1, |x| x.time_stage1_s), 4),
            r.failed(),
            r.relaxed.len(),
            match r.other_statuses() {
                o if o.is_empty() => String::new(),
                o => format!(" ({o})"),
            },
            d.1,
            d.2
        )?;
    }
    let mut errors: Vec<String> = rows.iter().filter_map(Table2Row::stage2_error).collect();
    errors.sort();
    errors.dedup();
    if !errors.is_empty() {
        writeln!(w, "\nStage 2 did not run: {}.", errors.join("; "))?;
    }
    Ok(())
}

/// Writes Table 2 as CSV.
pub fn write_table2_csv(rows: &[Table2Row], w: &mut dyn Write) -> std::io::Result<()> {
    writeln!(
        w,
        "distribution,runs,not_converged,phi_mean,phi_sd,porosity_mean,porosity_sd,time_total_mean_s,time_total_sd_s,phi_stage1_mean,phi_stage1_sd,time_stage1_mean_s,draft_porosity_column,draft_time_s"
    )?;
    let ms = |s: Option<Summary>| s.map_or(",".to_string(), |s| format!("{:?},{:?}", s.mean, s.sd));
    for r in rows {
        let d = draft::TABLE2
            .iter()
            .find(|d| d.0 == r.dist.name())
            .copied()
            .unwrap_or(("", f64::NAN, f64::NAN));
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{:?},{:?}",
            r.dist.name(),
            r.relaxed.len(),
            r.failed(),
            ms(summary(&r.converged(), |x| x.packing_fraction)),
            ms(summary(&r.converged(), |x| x.porosity)),
            ms(r.total_time()),
            ms(summary(&r.stage1, |x| x.packing_fraction)),
            summary(&r.stage1, |x| x.time_stage1_s)
                .map_or(String::new(), |s| format!("{:?}", s.mean)),
            d.1,
            d.2
        )?;
    }
    Ok(())
}

/// One row of Table 3.
#[derive(Debug, Clone)]
pub struct Table3Row {
    /// `k_n` or `mu`.
    pub sweep: &'static str,
    /// Normal stiffness (N/m).
    pub k_n: f64,
    /// Friction coefficient.
    pub mu: f64,
    /// `k_n mean(r) / (mean(m) g)`.
    pub stiffness_ratio: f64,
    /// The result.
    pub result: Timed,
}

/// Runs Table 3: the default bed with each `k_n` (mu default) and each `mu` (k_n default).
pub fn table3(n: usize, seed: u64, k_ns: &[f64], mus: &[f64]) -> Vec<Table3Row> {
    let base = bed_settings(n, DistKind::Normal, seed, Model::Frictional);
    let mu0 = base
        .material
        .resolve(base.packing.repose_deg)
        .map_or(0.577, |m| m.mu);
    let k0 = base.material.k_n;
    let mut cases: Vec<(&'static str, f64, f64)> = k_ns.iter().map(|&k| ("k_n", k, mu0)).collect();
    cases.extend(mus.iter().map(|&mu| ("mu", k0, mu)));
    cases
        .into_iter()
        .map(|(sweep, k_n, mu)| {
            let mut s = base.clone();
            s.material.k_n = k_n;
            s.material.k_t = None;
            s.material.mu = Some(mu);
            let result = timed_run(&s, 1);
            let ratio = result.bed.as_ref().map_or(f64::NAN, |b| {
                let n = b.disks.len() as f64;
                let r = b.disks.iter().map(|d| d.r).sum::<f64>() / n;
                let m = b.disks.iter().map(|d| d.m).sum::<f64>() / n;
                k_n * r / (m * b.material.g)
            });
            Table3Row {
                sweep,
                k_n,
                mu,
                stiffness_ratio: ratio,
                result,
            }
        })
        .collect()
}

impl Table3Row {
    /// The residual where stage 2 ran, converged or not (it says how far from balance it ended).
    fn residual(&self) -> Cell {
        if self.result.t2.is_err() {
            return Err(self.result.status.clone());
        }
        self.result
            .bed
            .as_ref()
            .and_then(|b| b.metrics.max_residual)
            .ok_or_else(|| "n/a".into())
    }

    /// A stage-2 measure; only for converged rows (an infeasible or
    /// unfinished solve has no meaningful overlaps), see [`Table3Row::residual`].
    fn metric(&self, f: impl Fn(&Metrics) -> Option<f64>) -> Cell {
        if self.result.t2.is_err() || self.result.status != "converged" {
            return Err(self.result.status.clone());
        }
        self.result
            .bed
            .as_ref()
            .and_then(|b| f(&b.metrics))
            .ok_or_else(|| "n/a".into())
    }
}

/// Writes Table 3 as Markdown.
pub fn write_table3_md(rows: &[Table3Row], n: usize, w: &mut dyn Write) -> std::io::Result<()> {
    writeln!(
        w,
        "**Table 3.** {n} disks, normal radii on [40, 400] um, one stage-1 packing (repose 30 deg) relaxed with the default frictional model; stiffness ratio = k_n mean(r) / (mean(m) g). Upper block: k_n varied (k_t = 2/7 k_n, mu = tan 30 deg); lower block: mu varied (k_n = 1e4 N/m).\n"
    )?;
    writeln!(
        w,
        "| sweep | k_n (N/m) | mu | k_n r / (m g) | packing fraction | mean overlap / r | max overlap / r | max residual | status | stage-2 time (s) |"
    )?;
    writeln!(w, "|---|---|---|---|---|---|---|---|---|---|")?;
    for r in rows {
        writeln!(
            w,
            "| {} | {:.0e} | {:.3} | {:.2e} | {} | {} | {} | {} | {} | {} |",
            r.sweep,
            r.k_n,
            r.mu,
            r.stiffness_ratio,
            fmt_cell(&r.metric(|m| m.packing_fraction), 5),
            fmt_cell(&r.metric(|m| m.mean_overlap_over_r), 3),
            fmt_cell(&r.metric(|m| m.max_overlap_over_r), 3),
            fmt_cell(&r.residual(), 2),
            r.result.status,
            fmt_cell(&r.result.t2, 3)
        )?;
    }
    Ok(())
}

/// Writes Table 3 as CSV.
pub fn write_table3_csv(rows: &[Table3Row], w: &mut dyn Write) -> std::io::Result<()> {
    writeln!(
        w,
        "sweep,k_n,mu,stiffness_ratio,packing_fraction,mean_overlap_over_r,max_overlap_over_r,max_residual,status,time_stage2_s"
    )?;
    for r in rows {
        writeln!(
            w,
            "{},{:?},{:?},{:?},{},{},{},{},{},{}",
            r.sweep,
            r.k_n,
            r.mu,
            r.stiffness_ratio,
            csv_cell(&r.metric(|m| m.packing_fraction)),
            csv_cell(&r.metric(|m| m.mean_overlap_over_r)),
            csv_cell(&r.metric(|m| m.max_overlap_over_r)),
            csv_cell(&r.residual()),
            r.result.status.replace(',', ";"),
            csv_cell(&r.result.t2)
        )?;
    }
    Ok(())
}

/// One model's part of Fig. 5.
#[derive(Debug, Clone)]
pub struct Fig5Model {
    /// The model.
    pub model: Model,
    /// The multistart study of the packing, or why it failed.
    pub report: std::result::Result<MultistartReport, String>,
    /// The same model over front seeds (same N).
    pub seeds: Vec<RunRecord>,
    /// Wall-clock time of the multistart study (s).
    pub seconds: f64,
}

impl Fig5Model {
    /// Packing fraction reached by each start that converged (an
    /// equilibrium's value once per start that reached it).
    pub fn start_fractions(&self) -> Vec<f64> {
        self.report.as_ref().map_or(Vec::new(), |r| {
            r.equilibria
                .iter()
                .filter_map(|e| e.packing_fraction.map(|p| (p, e.starts)))
                .flat_map(|(p, k)| std::iter::repeat_n(p, k))
                .collect()
        })
    }
    /// Packing fraction of each front seed whose stage 2 converged.
    pub fn seed_fractions(&self) -> Vec<f64> {
        self.seeds
            .iter()
            .filter(|r| r.status == "converged")
            .filter_map(|r| r.packing_fraction)
            .collect()
    }
}

/// Fig. 5: distinct equilibria of one stage-1 packing, per model.
#[derive(Debug, Clone)]
pub struct Fig5 {
    /// Disks of the packing.
    pub n: usize,
    /// Its packing fraction (stage 1).
    pub stage1_fraction: Option<f64>,
    /// Random displacement of the bonded and contact starts (radii).
    pub amplitude: f64,
    /// Per model: bonded, contact, frictional.
    pub models: Vec<Fig5Model>,
    /// Pictures written.
    pub figures: Vec<Figure>,
}

/// Runs Fig. 5: the stage-1 packing of `ts.fig5.n` disks (seed `ts.seed`)
/// solved from `ts.fig5.starts` starts with each model
/// ([`crate::multistart::run`]), the same model over `ts.fig5.seeds` front
/// seeds, and one picture per model of its distinct equilibria
/// (`figures/fig5-<model>.svg`) drawn over the packing.
///
/// # Errors
/// Stage-1 failures or unwritable files; a model's failure is kept in its
/// [`Fig5Model::report`].
pub fn figure5(ts: &TablesSettings) -> Result<Fig5> {
    let f = &ts.fig5;
    let packing =
        crate::pipeline::stage1(&bed_settings(f.n, DistKind::Normal, ts.seed, Model::None))?;
    let dir = ts.out.join("figures");
    let mut models = Vec::new();
    let mut figures = Vec::new();
    for (model, starts) in [Model::Bonded, Model::Contact, Model::Frictional]
        .into_iter()
        .zip(f.starts)
    {
        let settings = MultistartSettings {
            starts,
            amplitude: if model == Model::Frictional {
                crate::multistart::default_amplitude(model)
            } else {
                f.amplitude
            },
            seed: ts.seed,
            equilibrium: EquilibriumSettings {
                model,
                ..Default::default()
            },
            ..Default::default()
        };
        let t0 = Instant::now();
        let report = crate::multistart::run(&packing, &settings).map_err(|e| e.to_string());
        let seconds = t0.elapsed().as_secs_f64();
        let seeds = crate::ensemble::run(
            &bed_settings(f.n, DistKind::Normal, ts.seed, model),
            f.seeds,
            Shard::ALL,
            true,
            &|| {},
        )?;
        if let Ok(r) = &report
            && !r.beds.is_empty()
        {
            let shown = r.beds.len().min(6);
            let panels: Vec<Panel> = r
                .equilibria
                .iter()
                .zip(&r.beds)
                .take(shown)
                .enumerate()
                .map(|(k, (e, b))| Panel {
                    bed: b,
                    reference: &packing,
                    caption: format!(
                        "#{k}: {} of {} starts, E = {:.4e} J, phi = {}, min {}",
                        e.starts,
                        r.starts,
                        e.energy,
                        e.packing_fraction
                            .map_or("n/a".into(), |p| format!("{p:.4}")),
                        e.minimum.map_or("?", |m| if m { "yes" } else { "no" })
                    ),
                })
                .collect();
            let file = format!("fig5-{}.svg", model.name());
            let title = format!(
                "Fig. 5 ({} model): {} distinct {} of one {}-disk packing from {} starts{}",
                model.name(),
                r.equilibria.len(),
                if r.equilibria.len() == 1 {
                    "equilibrium"
                } else {
                    "equilibria"
                },
                f.n,
                r.starts,
                if shown < r.beds.len() {
                    format!(", the {shown} most visited shown")
                } else {
                    String::new()
                }
            );
            let opt = SvgOptions {
                title: title.clone(),
                width_px: 360.0,
                ..SvgOptions::default()
            };
            write_atomic(&dir.join(&file), |w| {
                crate::io::svg::write_panels(&panels, 3, &opt, w)
            })?;
            figures.push(Figure {
                file,
                caption: format!(
                    "{title}; grey outlines: the stage-1 packing; colour: distance of each disk from its stage-1 position"
                ),
            });
        }
        models.push(Fig5Model {
            model,
            report,
            seeds,
            seconds,
        });
    }
    Ok(Fig5 {
        n: f.n,
        stage1_fraction: packing.metrics.packing_fraction,
        amplitude: f.amplitude,
        models,
        figures,
    })
}

fn spread(v: &[f64]) -> String {
    match Summary::of(v) {
        Some(s) if s.count >= 2 => format!(
            "{:.4} +- {:.2e} [{:.4}, {:.4}] (n = {})",
            s.mean, s.sd, s.min, s.max, s.count
        ),
        Some(s) => format!("{:.4} (n = 1)", s.mean),
        None => "n/a".into(),
    }
}

/// Writes the Fig. 5 tables as Markdown: the distinct equilibria of each
/// model, then the packing-fraction spread across starts vs across seeds.
pub fn write_fig5_md(f: &Fig5, w: &mut dyn Write) -> std::io::Result<()> {
    writeln!(
        w,
        "**Fig. 5 data.** One stage-1 packing of {} disks (normal radii on [40, 400] um, stage-1 packing fraction {}), relaxed from many starts with each model (`granpack multistart`: random displacements of every disk by up to {} r, and for `bonded` also the mirrored root of one disk's placement; `frictional` starts keep the packing's contact network and start its re-linearisation from disks displaced by up to {:e} r, the scale of its overlaps, the friction springs unstretched there: loading paths; its start 0 is the default solve). Starts whose result is within 1e-6 mean radii of each other are one equilibrium; a start that does not reach the residual tolerance 1e-9 counts in no equilibrium.\n",
        f.n,
        f.stage1_fraction
            .map_or("n/a (bed too small for the window)".into(), |p| format!(
                "{p:.4}"
            )),
        f.amplitude,
        crate::multistart::FRICTIONAL_AMPLITUDE,
    )?;
    writeln!(
        w,
        "| model | # | starts reaching it | energy (J) | packing fraction | max residual | minimum (Hessian pos. def.) | max disk displacement / r | max distance to #0 / r | median normal-force difference to #0 | solver status |"
    )?;
    writeln!(w, "|---|---|---|---|---|---|---|---|---|---|---|")?;
    for m in &f.models {
        match &m.report {
            Ok(r) if r.equilibria.is_empty() => writeln!(
                w,
                "| {} | - | none of {} ({} not converged, {} failed) | | | | | | | | |",
                m.model.name(),
                r.starts,
                r.unconverged,
                r.failed
            )?,
            Ok(r) => {
                for (k, e) in r.equilibria.iter().enumerate() {
                    writeln!(
                        w,
                        "| {} | {k} | {} of {} | {:.6e} | {} | {:.1e} | {} | {:.2e} | {:.2e} | {} | {} |",
                        m.model.name(),
                        e.starts,
                        r.starts,
                        e.energy,
                        e.packing_fraction
                            .map_or("n/a".into(), |p| format!("{p:.5}")),
                        e.max_residual,
                        e.minimum
                            .map_or("not reported", |x| if x { "yes" } else { "no" }),
                        e.max_displacement_over_r,
                        e.distance_to_first_over_r,
                        e.force_difference_to_first
                            .map_or("n/a".into(), |d| format!("{:.1} %", 100.0 * d)),
                        e.status
                    )?;
                }
            }
            Err(e) => writeln!(w, "| {} | - | error: {e} | | | | | | | | |", m.model.name())?,
        }
    }
    writeln!(
        w,
        "\nPacking fraction across starts (one packing) vs across front seeds (same model, same N; runs whose stage 2 converged): mean +- sd [min, max].\n"
    )?;
    writeln!(
        w,
        "| model | starts | converged / not converged / failed | distinct equilibria | across starts | across seeds | seeds converged | multistart time (s) |"
    )?;
    writeln!(w, "|---|---|---|---|---|---|---|---|")?;
    for m in &f.models {
        let (starts, counts, distinct) = match &m.report {
            Ok(r) => (
                r.starts.to_string(),
                format!(
                    "{} / {} / {}",
                    r.starts - r.unconverged - r.failed,
                    r.unconverged,
                    r.failed
                ),
                r.equilibria.len().to_string(),
            ),
            Err(e) => ("-".into(), format!("error: {e}"), "-".into()),
        };
        let conv = m.seeds.iter().filter(|r| r.status == "converged").count();
        writeln!(
            w,
            "| {} | {starts} | {counts} | {distinct} | {} | {} | {conv} of {} | {:.1} |",
            m.model.name(),
            spread(&m.start_fractions()),
            spread(&m.seed_fractions()),
            m.seeds.len(),
            m.seconds
        )?;
    }
    Ok(())
}

/// Writes the Fig. 5 equilibria as CSV (one row per distinct equilibrium).
pub fn write_fig5_csv(f: &Fig5, w: &mut dyn Write) -> std::io::Result<()> {
    writeln!(
        w,
        "model,equilibrium,starts_reaching,starts,unconverged,failed,energy_j,packing_fraction,max_residual,minimum,max_displacement_over_r,distance_to_first_over_r,force_difference_to_first,status"
    )?;
    for m in &f.models {
        if let Ok(r) = &m.report {
            for (k, e) in r.equilibria.iter().enumerate() {
                writeln!(
                    w,
                    "{},{k},{},{},{},{},{:?},{},{:?},{},{:?},{:?},{},{}",
                    m.model.name(),
                    e.starts,
                    r.starts,
                    r.unconverged,
                    r.failed,
                    e.energy,
                    e.packing_fraction
                        .map_or(String::new(), |p| format!("{p:?}")),
                    e.max_residual,
                    e.minimum.map_or(String::new(), |x| x.to_string()),
                    e.max_displacement_over_r,
                    e.distance_to_first_over_r,
                    e.force_difference_to_first
                        .map_or(String::new(), |d| format!("{d:?}")),
                    e.status
                )?;
            }
        }
    }
    Ok(())
}

/// The multiplicity findings in words, each one read off the measurements.
fn write_fig5_findings(f: &Fig5, w: &mut dyn Write) -> std::io::Result<()> {
    for m in &f.models {
        let Ok(r) = &m.report else {
            writeln!(w, "- `{}`: the study failed.", m.model.name())?;
            continue;
        };
        let conv = r.starts - r.unconverged - r.failed;
        let d = r.equilibria.len();
        let minima = r
            .equilibria
            .iter()
            .filter(|e| e.minimum == Some(true))
            .count();
        let saddles = r
            .equilibria
            .iter()
            .filter(|e| e.minimum == Some(false))
            .count();
        let e_range = r
            .equilibria
            .iter()
            .map(|e| e.energy)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), e| {
                (a.min(e), b.max(e))
            });
        let what = match m.model {
            Model::Frictional => {
                let least = r.equilibria.iter().find(|e| e.first_start == 0);
                let lowest = least.is_some_and(|l| {
                    r.equilibria
                        .iter()
                        .all(|e| e.energy >= l.energy * (1.0 - 1e-9))
                });
                let apart = r
                    .equilibria
                    .iter()
                    .map(|e| e.distance_to_first_over_r)
                    .fold(0.0, f64::max);
                let forces = r
                    .equilibria
                    .iter()
                    .skip(1)
                    .filter_map(|e| e.force_difference_to_first)
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), d| {
                        (a.min(d), b.max(d))
                    });
                let force_text = if forces.0.is_finite() {
                    format!(
                        ", their normal forces a median {:.1}-{:.1} % from its",
                        100.0 * forces.0,
                        100.0 * forces.1
                    )
                } else {
                    String::new()
                };
                if d <= 1 {
                    format!(
                        "{d} equilibrium from {conv} converged starts: no path dependence seen at this size and amplitude"
                    )
                } else {
                    format!(
                        "{d} distinct equilibria from {conv} converged starts, up to {apart:.2e} r from the first listed{force_text}, energies {:.4e} to {:.4e} J; {}. Each step's convex program has unique forces, but the equilibrium depends on the loading path (the tangential springs carry it): the uniqueness a strictly convex problem suggests does not hold for the bed",
                        e_range.0,
                        e_range.1,
                        if lowest {
                            "the default solve's (start 0) has the least energy (where the support tree serves, its forces are the admissible ones of least complementary energy, so none can be lower)"
                        } else {
                            "the default solve's (start 0) is not the least energy one"
                        }
                    )
                }
            }
            _ if d == 0 => format!(
                "no start reached the residual tolerance ({} not converged, {} failed), so this run says nothing about its multiplicity",
                r.unconverged, r.failed
            ),
            _ if d == 1 => format!(
                "one equilibrium from {conv} converged starts: no multiplicity seen at this size and amplitude"
            ),
            _ => format!(
                "{d} distinct equilibria from {conv} converged starts ({minima} minima, {saddles} not minima, {} not classified), energies {:.4e} to {:.4e} J",
                d - minima - saddles,
                e_range.0,
                e_range.1
            ),
        };
        let disp = r
            .equilibria
            .iter()
            .map(|e| e.max_displacement_over_r)
            .fold(0.0, f64::max);
        writeln!(
            w,
            "- `{}`: {} of {} starts converged; {what}. Largest disk displacement from the packing {:.2e} r{}.",
            m.model.name(),
            conv,
            r.starts,
            disp,
            if disp > 1.0 {
                " (the equilibrium is not near the packing: disks moved by more than a radius)"
            } else {
                ""
            }
        )?;
        let (a, b) = (
            Summary::of(&m.start_fractions()),
            Summary::of(&m.seed_fractions()),
        );
        match (a, b) {
            (Some(a), Some(b)) if a.count >= 2 && b.count >= 2 => writeln!(
                w,
                "  Packing fraction: sd {:.2e} across {} converged starts vs {:.2e} across {} front seeds ({}).",
                a.sd,
                a.count,
                b.sd,
                b.count,
                if a.sd < b.sd {
                    "the choice of equilibrium moves it less than the packing does"
                } else {
                    "the choice of equilibrium moves it as much as or more than the packing does"
                }
            )?,
            (a, b) => writeln!(
                w,
                "  Packing fraction spread not comparable here: {} values across starts, {} across seeds (need two of each; the interior window needs a bed of a few hundred disks).",
                a.map_or(0, |s| s.count),
                b.map_or(0, |s| s.count)
            )?,
        }
    }
    Ok(())
}

/// A figure written, with what it shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// File name under `figures/`.
    pub file: String,
    /// Caption (what the picture shows, including any fallback).
    pub caption: String,
}

fn relaxed_or_stage1(settings: &GenerateSettings) -> Result<(Bed, String)> {
    match generate(settings, false) {
        Ok((bed, st)) => {
            let st = st.map_or("stage 1".to_string(), |s| {
                format!("{} model, {}", settings.equilibrium.model.name(), s.name())
            });
            Ok((bed, st))
        }
        Err(e) => {
            let mut s1 = settings.clone();
            s1.equilibrium.model = Model::None;
            let (bed, _) = generate(&s1, false)?;
            Ok((bed, format!("stage 1 only: stage 2 failed ({e})")))
        }
    }
}

fn svg_figure(
    dir: &Path,
    file: &str,
    settings: &GenerateSettings,
    title: &str,
    forces: bool,
) -> Result<Figure> {
    let (bed, how) = relaxed_or_stage1(settings)?;
    svg_of_bed(dir, file, &bed, &how, title, forces)
}

fn svg_of_bed(
    dir: &Path,
    file: &str,
    bed: &Bed,
    how: &str,
    title: &str,
    forces: bool,
) -> Result<Figure> {
    let forces = forces && bed.model != Model::None;
    let opt = SvgOptions {
        title: format!("{title} ({how})"),
        forces,
        ..SvgOptions::default()
    };
    write_atomic(&dir.join(file), |w| crate::io::svg::write(bed, &opt, w))?;
    Ok(Figure {
        file: file.into(),
        caption: format!(
            "{title}: {} disks, {how}, phi = {}{}",
            bed.disks.len(),
            bed.metrics
                .packing_fraction
                .map_or("n/a".into(), |p| format!("{p:.4}")),
            if forces {
                ", contact forces drawn (line width ~ force)"
            } else {
                ""
            }
        ),
    })
}

/// Draws the figures: Fig. 4 (four distributions), Fig. 6 (laminae,
/// graded-up, graded-down), force chains, and the Table 2 histograms.
///
/// # Errors
/// Stage-1 failures or unwritable files.
/// `table1_bed` (the relaxed Table 1 bed, same settings as Fig. 4a) is drawn
/// instead of being computed again.
pub fn figures(
    ts: &TablesSettings,
    t2: &[Table2Row],
    width: f64,
    table1_bed: Option<&Bed>,
) -> Result<Vec<Figure>> {
    let cached = table1_bed.filter(|b| b.model != Model::None).map(|b| {
        let how = format!(
            "{} model, {}",
            b.model.name(),
            b.metrics.status.as_deref().unwrap_or("?")
        );
        (b, how)
    });
    let dir = ts.out.join("figures");
    let mut out = Vec::new();
    for (k, dist) in [
        DistKind::Normal,
        DistKind::Bernoulli,
        DistKind::Exponential,
        DistKind::Uniform,
    ]
    .into_iter()
    .enumerate()
    {
        let s = bed_settings(ts.n, dist, ts.seed, Model::Frictional);
        let file = format!("fig4{}-{}.svg", (b'a' + k as u8) as char, dist.name());
        let title = format!("Fig. 4{}: {} radii", (b'a' + k as u8) as char, dist.name());
        out.push(match (&cached, dist) {
            (Some((b, how)), DistKind::Normal) => svg_of_bed(&dir, &file, b, how, &title, false)?,
            _ => svg_figure(&dir, &file, &s, &title, false)?,
        });
    }
    let n6 = 2 * ts.n;
    let mut lam = bed_settings(n6, DistKind::Normal, ts.seed, Model::Frictional);
    lam.packing.arrange = Arrange::Laminae;
    lam.packing.width = Some(width);
    let fine = SizeSettings {
        dist: DistKind::Uniform,
        rmin: Some(40e-6),
        rmax: Some(100e-6),
        ..SizeSettings::default()
    };
    let unit = width / 7.0;
    lam.packing.laminae = Some(Laminae {
        thickness: unit,
        other: fine,
        other_thickness: 0.5 * unit,
    });
    out.push(svg_figure(
        &dir,
        "fig6a-laminae.svg",
        &lam,
        "Fig. 6a: laminae (normal 40-400 um / uniform 40-100 um)",
        false,
    )?);
    for (file, arrange, name) in [
        (
            "fig6b-graded-up.svg",
            Arrange::GradedUp,
            "Fig. 6b: graded, fining upward",
        ),
        (
            "fig6c-graded-down.svg",
            Arrange::GradedDown,
            "Fig. 6c: graded, coarsening upward",
        ),
    ] {
        let mut s = bed_settings(ts.n, DistKind::Normal, ts.seed, Model::Frictional);
        s.packing.arrange = arrange;
        out.push(svg_figure(&dir, file, &s, name, false)?);
    }
    let s = bed_settings(ts.n, DistKind::Normal, ts.seed, Model::Frictional);
    out.push(match &cached {
        Some((b, how)) => svg_of_bed(&dir, "force-chains.svg", b, how, "Force chains", true)?,
        None => svg_figure(&dir, "force-chains.svg", &s, "Force chains", true)?,
    });
    for r in t2 {
        let file = format!("hist-{}.svg", r.dist.name());
        let conv = r.converged();
        let (records, what) = if !conv.is_empty() {
            (&conv, "granpack, converged runs")
        } else {
            (&r.stage1, "stage 1 only")
        };
        let phi: Vec<f64> = records.iter().filter_map(|x| x.packing_fraction).collect();
        let caption = format!(
            "packing fraction over {} seeds, {} radii ({what})",
            phi.len(),
            r.dist.name()
        );
        write_atomic(&dir.join(&file), |w| {
            crate::io::plot::histogram(&phi, "packing fraction", &caption, w)
        })?;
        out.push(Figure { file, caption });
    }
    Ok(out)
}

/// Everything `tables` produced, for the README and the caller.
#[derive(Debug, Clone)]
pub struct Report {
    /// Table 1.
    pub table1: Table1,
    /// Table 2.
    pub table2: Vec<Table2Row>,
    /// Table 3.
    pub table3: Vec<Table3Row>,
    /// Fig. 5's measurements.
    pub fig5: Fig5,
    /// Figures written.
    pub figures: Vec<Figure>,
    /// Files written, relative to the output directory.
    pub files: Vec<String>,
    /// Wall-clock time of the whole run (s).
    pub seconds: f64,
}

/// Runs everything and writes `tables/`, `figures/` and `README.md` under
/// `ts.out`. `log` receives one line per step.
///
/// # Errors
/// Invalid settings, stage-1 failures, unwritable files.
pub fn run(ts: &TablesSettings, log: &mut dyn FnMut(&str)) -> Result<Report> {
    let start = Instant::now();
    let tables = ts.out.join("tables");
    let figs = ts.out.join("figures");
    for d in [&tables, &figs] {
        std::fs::create_dir_all(d).map_err(|source| Error::Io {
            path: d.clone(),
            source,
        })?;
    }
    let mut files = Vec::new();
    let mut put =
        |name: &str, fill: &dyn Fn(&mut dyn Write) -> std::io::Result<()>| -> Result<()> {
            write_atomic(&ts.out.join(name), |w| fill(w))?;
            files.push(name.to_string());
            Ok(())
        };

    log("table 1: stage 1 and the default pipeline");
    let aft = timed_run(
        &bed_settings(ts.n, DistKind::Normal, ts.seed, Model::None),
        ts.repeats,
    );
    let granpack = timed_run(
        &bed_settings(ts.n, DistKind::Normal, ts.seed, Model::Frictional),
        ts.repeats2,
    );
    let width = aft.bed.as_ref().map_or(0.014, |b| b.container.width);
    log("table 1: complexity sweep");
    let scaling_pts = scaling(
        &ts.scaling_n,
        ts.seed,
        ts.repeats,
        ts.repeats2,
        ts.scaling_budget_s,
        ts.exe.as_deref(),
    );
    let dem = match &ts.dem {
        Some(d) => {
            log(&format!(
                "table 1: LAMMPS pour of {} disks (time cap {:.0} s)",
                d.n, d.cap_s
            ));
            let work = ts.out.join("dem");
            run_dem(
                &bed_settings(d.n, DistKind::Normal, ts.seed, Model::None),
                d,
                &work,
            )
            .map_err(|e| e.to_string())
        }
        None => Err(ts.dem_skipped.clone()),
    };
    let dem_note = if ts.dem.is_some() {
        "Deck and data in `dem/` (`in.pour`, `dem.data`), log `dem/dem.log`."
    } else {
        ""
    };
    let t1 = Table1 {
        n: ts.n,
        aft,
        granpack,
        dem,
        scaling: scaling_pts,
    };
    if let Ok(r) = &t1.dem {
        put("dem/settled-bed.svg", &|w| {
            crate::io::svg::write(
                &r.bed,
                &SvgOptions {
                    title: "DEM (LAMMPS) final positions".into(),
                    ..SvgOptions::default()
                },
                w,
            )
        })?;
    }
    put("tables/table1.md", &|w| t1.write_md(dem_note, w))?;
    put("tables/table1.csv", &|w| t1.write_csv(w))?;
    put("tables/scaling.csv", &|w| write_scaling_csv(&t1.scaling, w))?;

    log(&format!("table 2: 4 distributions x {} seeds", ts.seeds));
    let t2 = table2(ts.n, ts.seeds, ts.seed)?;
    put("tables/table2.md", &|w| write_table2_md(&t2, ts.n, w))?;
    put("tables/table2.csv", &|w| write_table2_csv(&t2, w))?;
    for r in &t2 {
        put(&format!("tables/ensemble-{}.csv", r.dist.name()), &|w| {
            crate::ensemble::write_csv(&r.relaxed, w)
        })?;
    }

    log("table 3: stiffness and friction sweeps");
    let t3 = table3(ts.n, ts.seed, &ts.k_n_sweep, &ts.mu_sweep);
    put("tables/table3.md", &|w| write_table3_md(&t3, ts.n, w))?;
    put("tables/table3.csv", &|w| write_table3_csv(&t3, w))?;

    log(&format!(
        "figure 5: multistart of one {}-disk packing, starts {:?} (bonded, contact, frictional), {} seeds",
        ts.fig5.n, ts.fig5.starts, ts.fig5.seeds
    ));
    let fig5 = figure5(ts)?;
    put("tables/fig5.md", &|w| write_fig5_md(&fig5, w))?;
    put("tables/fig5.csv", &|w| write_fig5_csv(&fig5, w))?;

    log("figures");
    let t1_bed = report_bed(&t1);
    let mut figures = figures(ts, &t2, width, t1_bed.as_ref())?;
    figures.extend(fig5.figures.iter().cloned());
    files.extend(figures.iter().map(|f| format!("figures/{}", f.file)));

    let mut report = Report {
        table1: t1,
        table2: t2,
        table3: t3,
        fig5,
        figures,
        files,
        seconds: 0.0,
    };
    report.seconds = start.elapsed().as_secs_f64();
    let readme = ts.out.join("README.md");
    write_atomic(&readme, |w| write_readme(ts, &report, w))?;
    report.files.push("README.md".into());
    Ok(report)
}

fn include(
    w: &mut dyn Write,
    f: &dyn Fn(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    f(w)
}

/// Writes `README.md`: the method as implemented, the differences from the
/// draft, the tables next to the draft's numbers, the command and its time.
pub fn write_readme(ts: &TablesSettings, r: &Report, w: &mut dyn Write) -> std::io::Result<()> {
    let stage2_ok = r.table1.granpack.t2.is_ok();
    writeln!(
        w,
        "# granpack: the draft paper's tables and figures, reproduced\n"
    )?;
    writeln!(
        w,
        "Everything in this directory is written by one command (the Markdown, the CSV, the SVG and this file):\n"
    )?;
    writeln!(
        w,
        "```sh\ncargo run --release -- {}\n```\n",
        ts.command.trim_start_matches("granpack ")
    )?;
    writeln!(
        w,
        "It took **{:.0} s** of wall-clock time on this machine (2 cores){}. The numbers below are copied in by the tool from `tables/*.csv`; the draft's numbers (seed paper, Tables 1-2) are quoted next to them.\n",
        r.seconds,
        if ts.quick {
            ", as a `--quick` (CI-sized) run: small beds, few seeds; not the paper's sizes"
        } else {
            ""
        }
    )?;
    if !stage2_ok {
        writeln!(
            w,
            "**Stage 2 did not run in this build** ({}): the granpack columns are empty and the figures show stage-1 beds. Regenerate once stage 2 is built.\n",
            r.table1.granpack.status
        )?;
    }
    writeln!(w, "## Method as implemented\n")?;
    writeln!(
        w,
        "1. **Stage 1, gravity advancing front.** Disks (radii drawn from the size distribution, truncated to [40, 400] um, i.e. the draft's 80-800 um diameters) are placed one at a time tangent to two neighbours on the front `L - A1 - ... - An - R` (Feng, Han & Owen 2003). Two gravity rules, as in the draft's Fig. 3: *support* (the new centre lies horizontally between its two supports, otherwise it rolls to the lower neighbouring pocket) and *repose* (if the line joining its supports is steeper than the repose angle, 30 deg by default, it moves on down the front until it is not). The draft leaves the repose criterion implicit; here it is explicit: the angle of the line through the two support centres, compared with the repose angle. Pockets are filled lowest first (`--order lowest`, the default; the draft's left-to-right sweep is `--order sweep`)."
    )?;
    writeln!(
        w,
        "2. **Stage 2, static equilibrium.** The draft minimises its eq. (1): two-sided springs on the stage-1 contacts plus gravity. On these packings that alone is not enough: stage 1 gives every disk exactly two contacts, so the frictionless network is isostatic; with walls that only push it has zero-energy modes (a bottom row slides on the frictionless floor) and it buckles under its own prestress. What holds a sand bed up is friction, which stage 1 already assumed through the repose rule. The default model is therefore `frictional`: normal forces f_n >= 0 with overlap f_n / k_n, Coulomb friction |f_t| <= mu f_n (mu = tan 30 deg), force and torque balance of every disk, solved as the convex least-complementary-energy program and re-linearised about the final positions until the residual max |net force| / (m g) computed from the final positions is <= 1e-9. The draft's eq. (1) is kept as `--model bonded` (with its zero-energy modes reported), and frictionless soft disks as `--model contact`."
    )?;
    writeln!(
        w,
        "3. **Measures.** Packing fraction = solid area fraction in the interior window [2 dmax, W - 2 dmax] x [2 dmax, h - 2 dmax] (h the mean surface height), exact disk/rectangle areas minus contact lenses; porosity = 1 - packing fraction. **The draft's column headed \"porosity\" (~0.8) is the solid area fraction**, so it compares with our packing fraction, not our porosity.\n"
    )?;
    writeln!(
        w,
        "Material: k_n = 1e4 N/m, k_t = 2/7 k_n, density 2650 kg/m^3, mass 4/3 pi r^3 rho (spheres seen in a 2D section, as LAMMPS's 2D `atom_style sphere`), g = 9.8 m/s^2.\n"
    )?;
    writeln!(w, "## Table 1: DEM, advancing front, granpack\n")?;
    include(w, &|w| r.table1.write_md("", w))?;
    writeln!(
        w,
        "\nDifferences from the draft: the draft's DEM (\"cooling\") time is a bound (>3600 s); here the DEM is a LAMMPS pour-and-settle of the very same radii in the same container, stopped when KE/N (mean m, mean d), averaged over windows of twice the bed's slowest elastic period, is below 1e-8 m g d, or at a time cap, with its packing fraction measured by granpack on the final positions. The complexity row is measured (slope of ln t against ln N over the sizes in `tables/scaling.csv`), not asserted.\n"
    )?;
    writeln!(w, "## Table 2: size distributions\n")?;
    include(w, &|w| write_table2_md(&r.table2, ts.n, w))?;
    writeln!(
        w,
        "\nThe draft gives one bed per distribution; here each entry is a mean and standard deviation over seeds (per-run values in `tables/ensemble-*.csv`, histograms in `figures/hist-*.svg`). The draft's times were on a 4 GHz PC with its own code; ours are this machine's.\n"
    )?;
    writeln!(w, "## Table 3 (new): stiffness and friction\n")?;
    include(w, &|w| write_table3_md(&r.table3, ts.n, w))?;
    let k_rows: Vec<&Table3Row> = r.table3.iter().filter(|x| x.sweep == "k_n").collect();
    let ov: Vec<(f64, f64)> = k_rows
        .iter()
        .filter_map(|x| Some((x.k_n, x.metric(|m| m.mean_overlap_over_r).ok()?)))
        .collect();
    let phis: Vec<f64> = k_rows
        .iter()
        .filter_map(|x| x.metric(|m| m.packing_fraction).ok())
        .collect();
    match fit_slope(&ov) {
        Some(a) => writeln!(
            w,
            "\nMeasured over the k_n sweep: mean overlap / r ~ k_n^{a:.3}; packing fraction between {:.5} and {:.5}. Rows whose status is not `converged` are reported as the solver ended (`infeasible` is a certificate that the packing cannot stand at that mu).\n",
            phis.iter().copied().fold(f64::INFINITY, f64::min),
            phis.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        )?,
        None => writeln!(w, "\nNo stage-2 values to fit.\n")?,
    }
    writeln!(w, "## Fig. 5: distinct equilibria of one packing\n")?;
    include(w, &|w| write_fig5_md(&r.fig5, w))?;
    writeln!(
        w,
        "\nFindings (each sentence is generated from the numbers above):\n"
    )?;
    include(w, &|w| write_fig5_findings(&r.fig5, w))?;
    writeln!(
        w,
        "\nThe draft's Fig. 5 shows different equilibria of its eq. (1) (here `bonded`); the pictures are `figures/fig5-*.svg`. Per-equilibrium values: `tables/fig5.csv`. The same study on any bed: `granpack generate --model none --out s1.json` then `granpack multistart s1.json --model bonded --starts K`.\n"
    )?;
    writeln!(w, "## Figures\n")?;
    for f in &r.figures {
        writeln!(w, "- `figures/{}`: {}", f.file, f.caption)?;
    }
    writeln!(w, "\n## Files\n")?;
    for f in &r.files {
        writeln!(w, "- `{f}`")?;
    }
    Ok(())
}
