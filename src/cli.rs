//! Command-line arguments (clap derive) and their one conversion into library settings.

use std::path::{Path, PathBuf};

use clap::{Args, Parser, Subcommand, ValueEnum};

use granpack::bed::{MassModel, Model};
use granpack::equilibrium::SolverKind;
use granpack::front::{Arrange, Order};
use granpack::pipeline::GenerateSettings;
use granpack::sizes::DistKind;

/// granpack: initial configurations of 2D granular beds (disks settled under
/// gravity, with the overlap of every contact).
#[derive(Debug, Parser)]
#[command(name = "granpack", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// One bed: stage 1 + stage 2; writes the bed file(s) and a picture.
    Generate(Box<GenerateArgs>),
    /// Independent checks of a bed file (balance, overlaps, cones, containment).
    Verify(VerifyArgs),
    /// Picture of a bed file.
    Render(RenderArgs),
    /// Many front seeds: packing-fraction statistics (parallel; shardable).
    Ensemble(Box<EnsembleArgs>),
    /// Combine shard tables of `ensemble --shard` into one table and summary.
    EnsembleMerge(MergeArgs),
    /// Reproduce the paper's Tables 1-3 and figures (writes tables/, figures/, README.md).
    Tables(TablesArgs),
    /// One stage-1 packing, many starts: the distinct equilibria.
    Multistart(MultistartArgs),
}

/// Lengths take unit suffixes: `40um`, `0.4mm`, `0.01` (metres).
fn length(s: &str) -> Result<f64, String> {
    granpack::units::parse_length("length", s)
        .map_err(|e| e.to_string().replace("invalid length: ", ""))
}

/// `normal|uniform|exponential|bernoulli|lognormal|file:PATH`.
fn dist(s: &str) -> Result<(DistKind, Option<PathBuf>), String> {
    if let Some(p) = s.strip_prefix("file:") {
        if p.is_empty() {
            return Err("file: needs a path (file:PATH)".into());
        }
        return Ok((DistKind::File, Some(PathBuf::from(p))));
    }
    let kind = match s {
        "normal" => DistKind::Normal,
        "uniform" => DistKind::Uniform,
        "exponential" => DistKind::Exponential,
        "bernoulli" => DistKind::Bernoulli,
        "lognormal" => DistKind::Lognormal,
        _ => {
            return Err(format!(
                "unknown distribution {s:?} (use normal, uniform, exponential, bernoulli, lognormal or file:PATH)"
            ));
        }
    };
    Ok((kind, None))
}

/// Pocket order.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum OrderArg {
    /// Lowest pocket first.
    Lowest,
    /// Pockets in turn along the front (the paper), alternating direction each sweep.
    Sweep,
}

/// Size arrangement.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ArrangeArg {
    /// As drawn.
    Random,
    /// Fining upward (coarse first).
    GradedUp,
    /// Coarsening upward (fine first).
    GradedDown,
    /// The order of a radius-list file.
    File,
    /// Alternating layers of the main sizes and the `--other-*` sizes (needs --laminae, --width).
    Laminae,
}

/// Stage-2 model.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ModelArg {
    /// Stage 1 only.
    None,
    /// Coulomb friction on the stage-1 contacts (default).
    Frictional,
    /// Frictionless one-sided soft disks over all pairs.
    Contact,
    /// The paper's eq. (1): two-sided springs on the stage-1 pairs.
    Bonded,
}

/// Stage-2 solver.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SolverArg {
    /// Clarabel interior point.
    Qp,
    /// Scalable frictional method (ADMM + exact polish).
    Admm,
    /// Sparse Newton (faer).
    Newton,
    /// L-BFGS (argmin).
    Lbfgs,
}

/// Mass model.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum MassArg {
    /// 4/3 pi r^3 rho.
    Sphere,
    /// pi r^2 rho.
    Disk,
}

/// `generate` options.
#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct GenerateArgs {
    /// Re-run the settings recorded in this bed file (other options override them).
    #[arg(long, value_name = "BED")]
    pub from: Option<PathBuf>,
    /// The bed's options.
    #[command(flatten)]
    pub bed: BedArgs,
    /// Output file(s); format from the extension: .json bed file, .csv (+ -contacts.csv),
    /// .data or .in (LAMMPS data file + input deck, both <stem>.data and <stem>.in),
    /// .vtk / .vtu (ParaView), .yade (x y z r), .svg [default: bed.json].
    #[arg(long, value_name = "FILE")]
    pub out: Vec<PathBuf>,
    /// Also write an SVG picture here [default: bed.svg when --out is not given].
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Leave the wall-clock times out, so equal runs give byte-identical files.
    #[arg(long)]
    pub no_timing: bool,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

/// `ensemble` options.
#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct EnsembleArgs {
    /// Number of runs (beds) in the whole ensemble.
    #[arg(long, default_value_t = 20)]
    pub runs: usize,
    /// Run only shard K of N (runs i with i mod N = K - 1), e.g. for a job array.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// The bed's options (`--seed` is the master seed).
    #[command(flatten)]
    pub bed: BedArgs,
    /// Per-run table [default: ensemble.csv].
    #[arg(long, value_name = "FILE", default_value = "ensemble.csv")]
    pub csv: PathBuf,
    /// Histogram of the packing fraction [default: the table's name with .svg].
    #[arg(long, value_name = "FILE")]
    pub hist: Option<PathBuf>,
    /// Leave the wall-clock times out of the table (byte-identical tables).
    #[arg(long)]
    pub no_timing: bool,
    /// Print nothing but errors (no progress bar).
    #[arg(long, short)]
    pub quiet: bool,
}

/// `multistart` options.
#[derive(Debug, Args)]
pub struct MultistartArgs {
    /// A stage-1 bed (`generate --model none`).
    pub bed: PathBuf,
    /// Number of starts (the first is the unperturbed packing).
    #[arg(long, default_value_t = 20)]
    pub starts: usize,
    /// Random displacement of each disk at the start, in radii [default:
    /// 0.05; 1e-5 for frictional, the scale of its overlaps].
    #[arg(long)]
    pub amplitude: Option<f64>,
    /// Seed of the perturbations.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Model [default: bonded].
    #[arg(long, value_enum)]
    pub model: Option<ModelArg>,
    /// Solver [default: the model's].
    #[arg(long, value_enum)]
    pub solver: Option<SolverArg>,
    /// Residual tolerance.
    #[arg(long, default_value_t = 1e-9)]
    pub tol: f64,
    /// Two results are one equilibrium when no disk differs by more than this many mean radii.
    #[arg(long, default_value_t = 1e-6)]
    pub cluster_tol: f64,
    /// Report (JSON).
    #[arg(long, value_name = "FILE", default_value = "multistart.json")]
    pub out: PathBuf,
    /// Write each distinct equilibrium as FILE-<k>.json and FILE-<k>.svg with this prefix.
    #[arg(long, value_name = "PREFIX")]
    pub beds: Option<PathBuf>,
}

/// `ensemble-merge` options.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Shard tables written by `ensemble --shard`.
    #[arg(required = true)]
    pub tables: Vec<PathBuf>,
    /// Merged table [default: ensemble.csv].
    #[arg(long, value_name = "FILE", default_value = "ensemble.csv")]
    pub csv: PathBuf,
    /// Histogram of the packing fraction [default: the table's name with .svg].
    #[arg(long, value_name = "FILE")]
    pub hist: Option<PathBuf>,
}

/// `tables` options.
#[derive(Debug, Args)]
pub struct TablesArgs {
    /// Output directory (tables/, figures/, README.md are written inside).
    #[arg(long, value_name = "DIR", default_value = "paper")]
    pub out: PathBuf,
    /// CI-sized run: small beds, few seeds, no DEM unless --dem-n is given.
    #[arg(long)]
    pub quick: bool,
    /// Seeds per distribution in Table 2 [default: 20; quick 3].
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Skip the LAMMPS DEM column even if `lmp` is on PATH.
    #[arg(long)]
    pub no_dem: bool,
    /// Disks of the DEM pour [default: as Table 1's bed].
    #[arg(long)]
    pub dem_n: Option<usize>,
    /// Wall-clock cap of the DEM run in seconds (the deck's `timer timeout`; the 1000-disk
    /// pour settles after 760480 steps: 221 s at half a core here, ~60 s at the ~14k steps/s
    /// of a free one).
    #[arg(long, default_value_t = 600.0)]
    pub dem_cap: f64,
    /// Reuse the DEM run in OUT/dem if its deck and data are identical (the table says so).
    #[arg(long)]
    pub reuse_dem: bool,
    /// Largest bed of the complexity fit (sizes 1e3, 1e4, 1e5) [default: 100000; quick 2000].
    #[arg(long)]
    pub max_n: Option<usize>,
    /// Time cap (s) of each stage-1 + stage-2 scaling point: a run is stopped there and the
    /// table says so [default: 3600; quick 5].
    #[arg(long)]
    pub scaling_budget: Option<f64>,
}

/// Options that define a bed. Every option left out keeps its default (or
/// the value recorded in the `--from` bed).
#[derive(Debug, Args)]
pub struct BedArgs {
    /// Number of disks [default: 1000].
    #[arg(long)]
    pub n: Option<usize>,
    /// Size distribution: normal, uniform, exponential, bernoulli, lognormal, file:PATH.
    #[arg(long, value_parser = dist, value_name = "DIST")]
    pub dist: Option<(DistKind, Option<PathBuf>)>,
    /// Smallest radius [default: 40um].
    #[arg(long, value_parser = length, allow_hyphen_values = true)]
    pub rmin: Option<f64>,
    /// Largest radius [default: 400um].
    #[arg(long, value_parser = length, allow_hyphen_values = true)]
    pub rmax: Option<f64>,
    /// Mean radius (normal, exponential).
    #[arg(long, value_parser = length, allow_hyphen_values = true)]
    pub mean: Option<f64>,
    /// Standard deviation of the radius (normal).
    #[arg(long, value_parser = length, allow_hyphen_values = true)]
    pub sd: Option<f64>,
    /// Probability of rmax (bernoulli) [default: 0.5].
    #[arg(long)]
    pub p: Option<f64>,
    /// Median radius (lognormal).
    #[arg(long, value_parser = length, allow_hyphen_values = true)]
    pub median: Option<f64>,
    /// Log-space standard deviation (lognormal).
    #[arg(long)]
    pub sigma: Option<f64>,
    /// Container width [default: a roughly square bed].
    #[arg(long, value_parser = length, allow_hyphen_values = true)]
    pub width: Option<f64>,
    /// Fill up to this height instead of a number of disks (needs --width).
    #[arg(long, value_parser = length, allow_hyphen_values = true)]
    pub height: Option<f64>,
    /// Seed of the size draws [default: 1].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Pocket order [default: lowest].
    #[arg(long, value_enum)]
    pub order: Option<OrderArg>,
    /// Repose angle in degrees, 0-90 (90: rule off) [default: 30].
    #[arg(long, value_name = "DEG")]
    pub repose: Option<f64>,
    /// Size arrangement [default: random].
    #[arg(long, value_enum)]
    pub arrange: Option<ArrangeArg>,
    /// Layer thicknesses for `--arrange laminae`: main layers, other layers (e.g. 2mm,1mm).
    #[arg(long, value_name = "T1,T2")]
    pub laminae: Option<String>,
    /// Other layers' distribution [default: the main one's].
    #[arg(long, value_parser = dist, value_name = "DIST")]
    pub other_dist: Option<(DistKind, Option<PathBuf>)>,
    /// Other layers' smallest radius.
    #[arg(long, value_parser = length, allow_hyphen_values = true)]
    pub other_rmin: Option<f64>,
    /// Other layers' largest radius.
    #[arg(long, value_parser = length, allow_hyphen_values = true)]
    pub other_rmax: Option<f64>,
    /// Stage-2 model [default: frictional].
    #[arg(long, value_enum)]
    pub model: Option<ModelArg>,
    /// Frictionless non-penetrating limit of `--model contact`.
    #[arg(long)]
    pub rigid: bool,
    /// `--model bonded`: walls as two-sided springs.
    #[arg(long)]
    pub bonded_walls: bool,
    /// Stage-2 solver [default: the fastest sound one for the model].
    #[arg(long, value_enum)]
    pub solver: Option<SolverArg>,
    /// Normal stiffness k_n in N/m [default: 1e4].
    #[arg(long = "k-n")]
    pub k_n: Option<f64>,
    /// Tangential stiffness k_t in N/m [default: 2/7 k_n].
    #[arg(long = "k-t")]
    pub k_t: Option<f64>,
    /// Friction coefficient [default: tan(repose)].
    #[arg(long)]
    pub mu: Option<f64>,
    /// Density in kg/m^3 [default: 2650].
    #[arg(long)]
    pub density: Option<f64>,
    /// Gravity in m/s^2 [default: 9.8].
    #[arg(long)]
    pub g: Option<f64>,
    /// Mass model [default: sphere].
    #[arg(long, value_enum)]
    pub mass: Option<MassArg>,
    /// Residual tolerance (max |net force| / m g) [default: 1e-9].
    #[arg(long)]
    pub tol: Option<f64>,
    /// Iteration cap of the stage-2 solver.
    #[arg(long)]
    pub max_iter: Option<usize>,
}

/// `verify` options.
#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// The bed file.
    pub bed: PathBuf,
    /// Residual tolerance [default: 1e-9].
    #[arg(long, default_value_t = 1e-9)]
    pub tol: f64,
}

/// `render` options.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// The bed file.
    pub bed: PathBuf,
    /// The picture [default: the bed's name with .svg].
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Draw contact forces (line width ~ force).
    #[arg(long)]
    pub forces: bool,
}

impl ModelArg {
    /// The library's model.
    pub fn model(self) -> Model {
        match self {
            ModelArg::None => Model::None,
            ModelArg::Frictional => Model::Frictional,
            ModelArg::Contact => Model::Contact,
            ModelArg::Bonded => Model::Bonded,
        }
    }
}

impl SolverArg {
    /// The library's solver.
    pub fn kind(self) -> SolverKind {
        match self {
            SolverArg::Qp => SolverKind::Qp,
            SolverArg::Admm => SolverKind::Admm,
            SolverArg::Newton => SolverKind::Newton,
            SolverArg::Lbfgs => SolverKind::Lbfgs,
        }
    }
}

impl BedArgs {
    /// Applies the options given over `base` (defaults, or a bed's recorded settings).
    ///
    /// # Errors
    /// A malformed `--laminae`.
    pub fn apply(&self, mut s: GenerateSettings) -> Result<GenerateSettings, granpack::Error> {
        macro_rules! set {
            ($field:expr, $value:expr) => {
                if let Some(v) = $value {
                    $field = v;
                }
            };
        }
        if let Some((kind, file)) = &self.dist {
            s.sizes.dist = *kind;
            s.sizes.file = file.clone();
        }
        s.sizes.rmin = self.rmin.or(s.sizes.rmin);
        s.sizes.rmax = self.rmax.or(s.sizes.rmax);
        s.sizes.mean = self.mean.or(s.sizes.mean);
        s.sizes.sd = self.sd.or(s.sizes.sd);
        set!(s.sizes.p, self.p);
        s.sizes.median = self.median.or(s.sizes.median);
        s.sizes.sigma = self.sigma.or(s.sizes.sigma);
        s.packing.n = self.n.or(s.packing.n);
        s.packing.width = self.width.or(s.packing.width);
        s.packing.height = self.height.or(s.packing.height);
        set!(s.seed, self.seed);
        set!(
            s.packing.order,
            self.order.map(|o| match o {
                OrderArg::Lowest => Order::Lowest,
                OrderArg::Sweep => Order::Sweep,
            })
        );
        set!(s.packing.repose_deg, self.repose);
        set!(
            s.packing.arrange,
            self.arrange.map(|a| match a {
                ArrangeArg::Random => Arrange::Random,
                ArrangeArg::GradedUp => Arrange::GradedUp,
                ArrangeArg::GradedDown => Arrange::GradedDown,
                ArrangeArg::File => Arrange::File,
                ArrangeArg::Laminae => Arrange::Laminae,
            })
        );
        set!(s.equilibrium.model, self.model.map(ModelArg::model));
        if self.rigid {
            s.equilibrium.model = Model::Rigid;
        }
        if self.bonded_walls {
            s.equilibrium.bonded_walls = true;
        }
        if let Some(solver) = self.solver {
            s.equilibrium.solver = Some(solver.kind());
        }
        set!(s.material.k_n, self.k_n);
        s.material.k_t = self.k_t.or(s.material.k_t);
        s.material.mu = self.mu.or(s.material.mu);
        set!(s.material.density, self.density);
        set!(s.material.g, self.g);
        set!(
            s.material.mass,
            self.mass.map(|m| match m {
                MassArg::Sphere => MassModel::Sphere,
                MassArg::Disk => MassModel::Disk,
            })
        );
        set!(s.equilibrium.tol, self.tol);
        s.equilibrium.max_iter = self.max_iter.or(s.equilibrium.max_iter);
        if let Some(spec) = &self.laminae {
            let bad = || {
                granpack::Error::setting(
                    "--laminae",
                    format!("{spec:?} is not T1,T2 (two lengths, e.g. 2mm,1mm)"),
                )
            };
            let (a, b) = spec.split_once(',').ok_or_else(bad)?;
            let (a, b) = (length(a).map_err(|_| bad())?, length(b).map_err(|_| bad())?);
            let mut other = s.sizes.clone();
            if let Some((kind, file)) = &self.other_dist {
                other.dist = *kind;
                other.file = file.clone();
            }
            other.rmin = self.other_rmin.or(other.rmin);
            other.rmax = self.other_rmax.or(other.rmax);
            // The main distribution's shape parameters do not carry over.
            (other.mean, other.sd, other.median, other.sigma) = (None, None, None, None);
            s.packing.laminae = Some(granpack::front::Laminae {
                thickness: a,
                other,
                other_thickness: b,
            });
        }
        Ok(s)
    }
}

/// Every file `generate` writes for one `--out` path, as `write_bed` names
/// them: `.data` and `.in` both give the LAMMPS pair (`<stem>.data`,
/// `<stem>.in`), a `.csv` also gets `<stem>-contacts.csv` beside it.
pub fn files_written(path: &Path) -> Vec<PathBuf> {
    match granpack::io::Format::from_path(path) {
        Ok(granpack::io::Format::LammpsData | granpack::io::Format::LammpsInput) => {
            let (data, deck) = granpack::io::lammps_pair(path);
            vec![data, deck]
        }
        Ok(granpack::io::Format::Csv) => {
            let stem = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            vec![
                path.to_path_buf(),
                path.with_file_name(format!("{stem}-contacts.csv")),
            ]
        }
        _ => vec![path.to_path_buf()],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_definition_is_consistent() {
        Cli::command().debug_assert();
    }
}
