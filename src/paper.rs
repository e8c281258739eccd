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
use crate::error::{Error, Result};
use crate::front::{Arrange, Laminae};
use crate::io::svg::SvgOptions;
use crate::io::write_atomic;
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
    /// A scaling point whose predicted time exceeds this (s) is skipped.
    pub scaling_budget_s: f64,
    /// Repeats per stage-1 timing (the median is reported).
    pub repeats: usize,
    /// Repeats per stage-1 + stage-2 timing at up to 3000 disks.
    pub repeats2: usize,
    /// Normal stiffnesses of Table 3 (N/m).
    pub k_n_sweep: Vec<f64>,
    /// Friction coefficients of Table 3.
    pub mu_sweep: Vec<f64>,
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
            scaling_n: vec![1000, 3000, 10_000, 30_000, 100_000],
            scaling_budget_s: 120.0,
            repeats: 5,
            repeats2: 3,
            k_n_sweep: vec![1e2, 1e3, 1e4, 1e5, 1e6],
            mu_sweep: vec![0.1, 0.2, 0.3, 30f64.to_radians().tan(), 1.0],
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
            dem_skipped: "skipped with --quick".into(),
            command: "granpack tables --quick".into(),
            ..TablesSettings::full(out)
        }
    }
}

/// The LAMMPS pour-and-settle run of the DEM column.
#[derive(Debug, Clone, PartialEq)]
pub struct DemSettings {
    /// The LAMMPS executable.
    pub lmp: PathBuf,
    /// Disks (the radii of the granpack bed of the same seed and size).
    pub n: usize,
    /// Cap on LAMMPS's CPU time (s); the run stops there, settled or not.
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

/// Times stage 1 (median of `repeats1`) and the full pipeline (median of
/// `repeats2` up to 3000 disks, one run above) at every size of `ns`. A
/// stage-2 point whose time, extrapolated from the previous one with the
/// exponent measured between the last two points (2.3, the reference
/// solver's, before there are two; clamped to [1, 3]), would exceed
/// `budget_s` is skipped and says so.
pub fn scaling(
    ns: &[usize],
    seed: u64,
    repeats1: usize,
    repeats2: usize,
    budget_s: f64,
) -> Vec<ScalingPoint> {
    let mut out: Vec<ScalingPoint> = Vec::new();
    let mut done: Vec<(usize, f64)> = Vec::new();
    let mut stage2_dead: Option<String> = None;
    for &n in ns {
        let reps = if n <= 10_000 { repeats1 } else { 1 };
        let s1 = timed_run(&bed_settings(n, DistKind::Normal, seed, Model::None), reps);
        let exponent = match done.as_slice() {
            [.., (n0, t0), (n1, t1)] => {
                ((t1 / t0).ln() / (*n1 as f64 / *n0 as f64).ln()).clamp(1.0, 3.0)
            }
            _ => 2.3,
        };
        let predicted = done
            .last()
            .map(|&(m, t)| t * (n as f64 / m as f64).powf(exponent));
        let (total, phi, status) = if let Some(why) = &stage2_dead {
            (
                Err(why.clone()),
                s1.bed.as_ref().and_then(|b| b.metrics.packing_fraction),
                why.clone(),
            )
        } else if predicted.is_some_and(|p| p > budget_s) {
            let why = format!(
                "skipped: predicted {:.0} s > budget {budget_s:.0} s",
                predicted.unwrap_or(0.0)
            );
            (
                Err(why.clone()),
                s1.bed.as_ref().and_then(|b| b.metrics.packing_fraction),
                why,
            )
        } else {
            let r = timed_run(
                &bed_settings(n, DistKind::Normal, seed, Model::Frictional),
                if n <= 3000 { repeats2 } else { 1 },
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
    /// Final kinetic energy per disk over `m g d` (mean mass, mean diameter).
    pub ke_over_mgd: f64,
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
    /// Taken from an identical earlier run (`reuse`).
    pub reused: bool,
    /// The settled bed (model `none`, geometric contacts with their overlaps).
    pub bed: Bed,
}

/// Radius of the LAMMPS start: a square lattice of pitch `2.04 rmax`, filled
/// row by row in placement order, with a small deterministic jitter.
fn lattice(radii: &[f64], width: f64) -> Vec<[f64; 2]> {
    let rmax = radii.iter().copied().fold(0.0, f64::max);
    let pitch = 2.04 * rmax;
    let cols = ((width / pitch).floor() as usize).max(1);
    let x0 = 0.5 * (width - (cols as f64 - 1.0) * pitch);
    radii
        .iter()
        .enumerate()
        .map(|(k, _)| {
            let (row, col) = (k / cols, k % cols);
            // Golden-ratio jitter: +-1 % of the pitch, deterministic.
            let j = ((k as f64 * 0.618_033_988_749_895).fract() - 0.5) * 0.02 * pitch;
            [
                x0 + col as f64 * pitch + j,
                rmax * 1.02 + row as f64 * pitch,
            ]
        })
        .collect()
}

/// Time step of the DEM run: 1/25 of the contact time of the two lightest
/// grains, `pi sqrt(m_eff / k_n)`.
fn dem_dt(m_min: f64, k_n: f64) -> f64 {
    std::f64::consts::PI * (0.5 * m_min / k_n).sqrt() / 25.0
}

/// The LAMMPS data file of the loose start (`atom_style sphere`, 2D):
/// diameters and densities of the granpack bed's disks.
pub fn lammps_data(bed: &Bed, start: &[[f64; 2]], top: f64) -> String {
    let rmax = bed.rmax();
    let w = bed.container.width;
    let mut s = String::new();
    s += "granpack tables: DEM pour-and-settle start (loose lattice)\n\n";
    s += &format!("{} atoms\n1 atom types\n\n", bed.disks.len());
    s += &format!("{:?} {:?} xlo xhi\n", -0.05 * w, 1.05 * w);
    s += &format!("{:?} {:?} ylo yhi\n", -rmax, top);
    s += &format!("{:?} {:?} zlo zhi\n\nAtoms # sphere\n\n", -rmax, rmax);
    for (k, (d, p)) in bed.disks.iter().zip(start).enumerate() {
        s += &format!(
            "{} 1 {:?} {:?} {:?} {:?} 0.0\n",
            k + 1,
            2.0 * d.r,
            bed.material.density,
            p[0],
            p[1]
        );
    }
    s
}

/// The LAMMPS input deck: Hookean contacts with history (the bed's `k_n`,
/// `k_t`, `mu`), granular walls at `x = 0`, `x = W`, `y = 0`, gravity, normal
/// damping of 1/10 critical for the lightest pair, run until the kinetic
/// energy per disk is below `ke_ref` or the CPU time reaches `cap_s`.
pub fn lammps_deck(bed: &Bed, dt: f64, ke_ref: f64, t_gate: f64, cap_s: f64) -> String {
    let m = &bed.material;
    let m_min = bed.disks.iter().map(|d| d.m).fold(f64::INFINITY, f64::min);
    let omega = (m.k_n / (0.5 * m_min)).sqrt();
    let gamma_n = 0.2 * omega;
    let w = bed.container.width;
    let skin = 0.2 * bed.rmax();
    let gran = format!("{:?} {:?} {:?} NULL {:?} 1", m.k_n, m.k_t, gamma_n, m.mu);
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
fix twod all enforce2d\n\
timestep {dt:?}\n\
compute ke all ke\n\
compute rot all erotate/sphere\n\
variable kepn equal (c_ke+c_rot)/atoms\n\
variable crit equal v_kepn/{ke_ref:?}+(time<{t_gate:?})\n\
variable over equal cpu>{cap_s:?}\n\
thermo_style custom step time c_ke c_rot v_kepn atoms cpu\n\
thermo_modify lost ignore norm no flush yes\n\
thermo 20000\n\
fix settle all halt 500 v_crit < 1.0 error continue\n\
fix cap all halt 500 v_over > 0.5 error continue\n\
run 2000000000\n\
print \"GRANPACK_END $(step) $(time:%.10e) $(v_kepn:%.10e) $(atoms)\"\n\
write_dump all custom dem.dump id radius mass x y vx vy fx fy tqz modify sort id format float %.17g\n",
        g = m.g,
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
    let start = lattice(&radii, bed.container.width);
    let top = start.iter().map(|p| p[1]).fold(0.0, f64::max) + 2.0 * bed.rmax();
    let n = bed.disks.len() as f64;
    let m_mean = bed.disks.iter().map(|d| d.m).sum::<f64>() / n;
    let d_mean = bed.disks.iter().map(|d| 2.0 * d.r).sum::<f64>() / n;
    let m_min = bed.disks.iter().map(|d| d.m).fold(f64::INFINITY, f64::min);
    let g = bed.material.g;
    let ke_ref = dem.ke_tol * m_mean * g * d_mean;
    let dt = dem_dt(m_min, bed.material.k_n);
    // Settling is only checked once the grains had time to fall half the start's height.
    let t_gate = 0.5 * (2.0 * top / g).sqrt();
    let write = |name: &str, text: &str| {
        let p = work.join(name);
        std::fs::write(&p, text).map_err(io(&p))
    };
    let data = lammps_data(&bed, &start, top);
    let deck = lammps_deck(&bed, dt, ke_ref, t_gate, dem.cap_s);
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
        settled: kepn < ke_ref,
        ke_tol: dem.ke_tol,
        wall_s,
        sim_time_s: sim_time,
        steps,
        dt,
        ke_over_mgd: kepn / (m_mean * g * d_mean),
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
        let g_exp = fit_exponent(
            &self
                .scaling
                .iter()
                .filter_map(|p| p.total.as_ref().ok().map(|t| (p.n, *t)))
                .collect::<Vec<_>>(),
        );
        let exp = |e: Option<(f64, usize, usize)>| {
            e.map_or(
                "n/a (fewer than 2 sizes within the time budget, see scaling.csv)".to_string(),
                |(a, lo, hi)| format!("N^{a:.2} (N = {lo}..{hi})"),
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
                ["not measured (one size)".into(), exp(aft_exp), exp(g_exp)],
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
                    "- DEM: {} disks (the granpack bed's radii, same seed), loose square-lattice start (pitch 2.04 rmax) in the same container, Hookean contacts with history (same k_n, k_t = 2/7 k_n, mu), granular walls, normal damping 1/10 critical for the lightest pair, time step {:.3e} s (1/25 of the lightest pair's contact time), {} steps ({:.0} steps/s), {:.4} s simulated; {}; final KE/N = {:.2e} m g d (criterion {:e}){}.",
                    r.n,
                    r.dt,
                    r.steps,
                    rate,
                    r.sim_time_s,
                    if r.settled {
                        "settled"
                    } else {
                        "stopped at the CPU-time cap, not settled: its packing fraction, overlaps and residual describe grains still falling"
                    },
                    r.ke_over_mgd,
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

/// Fig. 5 of the draft: distinct equilibria of one stage-1 packing. It needs
/// [`crate::multistart::run`] on the bonded model, not wired in yet; this
/// hook says so instead of drawing something else under the figure's name.
///
/// # Errors
/// Always, until it is wired to `multistart`.
pub fn figure5_distinct_equilibria(_settings: &GenerateSettings) -> Result<Vec<Bed>> {
    Err(Error::setting(
        "figure 5",
        "needs the distinct equilibria of `granpack multistart`, not wired into `tables` yet",
    ))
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
    );
    let dem = match &ts.dem {
        Some(d) => {
            log(&format!(
                "table 1: LAMMPS pour of {} disks (CPU cap {:.0} s)",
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

    log("figures");
    let t1_bed = report_bed(&t1);
    let figures = figures(ts, &t2, width, t1_bed.as_ref())?;
    files.extend(figures.iter().map(|f| format!("figures/{}", f.file)));

    let mut report = Report {
        table1: t1,
        table2: t2,
        table3: t3,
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
        "\nDifferences from the draft: the draft's DEM (\"cooling\") time is a bound (>3600 s); here the DEM is a LAMMPS pour-and-settle of the very same radii in the same container, stopped when KE/N < 1e-8 m g d (mean m, mean d) or at a CPU-time cap, with its packing fraction measured by granpack on the final positions. The complexity row is measured (slope of ln t against ln N over the sizes in `tables/scaling.csv`), not asserted.\n"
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
    writeln!(w, "## Figures\n")?;
    for f in &r.figures {
        writeln!(w, "- `figures/{}`: {}", f.file, f.caption)?;
    }
    writeln!(
        w,
        "- Fig. 5 of the draft (distinct equilibria of one packing) is **not drawn** by `tables`: it needs the distinct equilibria of `granpack multistart` (bonded model, the draft's eq. (1)), which is not wired into `tables` yet (hook: `granpack::paper::figure5_distinct_equilibria`). Meanwhile: `granpack generate --model none --out s1.json` then `granpack multistart s1.json`."
    )?;
    writeln!(w, "\n## Files\n")?;
    for f in &r.files {
        writeln!(w, "- `{f}`")?;
    }
    Ok(())
}
