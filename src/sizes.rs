//! Size distributions of the disk radii (SI), truncated to `[rmin, rmax]` by
//! rejection, plus radius lists and sieve curves read from files.

use std::path::{Path, PathBuf};

use rand::RngExt;
use rand_distr::{Bernoulli, Distribution as _, Exp, LogNormal, Normal};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Family of the radius distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DistKind {
    /// Normal, mean `--mean` (default `(rmin+rmax)/2`), sd `--sd` (default `(rmax-rmin)/6`).
    #[default]
    Normal,
    /// Uniform on `[rmin, rmax]`.
    Uniform,
    /// `rmin + Exp`, mean radius `--mean` (default `rmin + (rmax-rmin)/4`).
    Exponential,
    /// `rmax` with probability `--p` (default 0.5), else `rmin`.
    Bernoulli,
    /// Log-normal, median `--median` (default `sqrt(rmin rmax)`), log-sd `--sigma` (default `ln(rmax/rmin)/4`).
    Lognormal,
    /// Radii (one per line) or a sieve curve (diameter, cumulative mass % passing) from `file`.
    File,
}

impl DistKind {
    /// Name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            DistKind::Normal => "normal",
            DistKind::Uniform => "uniform",
            DistKind::Exponential => "exponential",
            DistKind::Bernoulli => "bernoulli",
            DistKind::Lognormal => "lognormal",
            DistKind::File => "file",
        }
    }
}

/// Settings of the radius distribution. Lengths in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SizeSettings {
    /// Distribution family.
    pub dist: DistKind,
    /// File of radii or of a sieve curve, for [`DistKind::File`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    /// Smallest radius (m, > 0). Default 40 um; for a file, the file's smallest.
    pub rmin: Option<f64>,
    /// Largest radius (m, > rmin). Default 400 um; for a file, the file's largest.
    pub rmax: Option<f64>,
    /// Mean radius (normal, exponential).
    pub mean: Option<f64>,
    /// Standard deviation (normal, > 0).
    pub sd: Option<f64>,
    /// Probability of `rmax` (bernoulli, in [0, 1]).
    pub p: f64,
    /// Median (lognormal, > 0).
    pub median: Option<f64>,
    /// Log-space standard deviation (lognormal, > 0).
    pub sigma: Option<f64>,
}

impl Default for SizeSettings {
    fn default() -> Self {
        SizeSettings {
            dist: DistKind::Normal,
            file: None,
            rmin: None,
            rmax: None,
            mean: None,
            sd: None,
            p: 0.5,
            median: None,
            sigma: None,
        }
    }
}

/// Default smallest radius: the paper's 80 um diameter.
pub const DEFAULT_RMIN: f64 = 40e-6;
/// Default largest radius: the paper's 800 um diameter.
pub const DEFAULT_RMAX: f64 = 400e-6;

/// What a size file holds.
#[derive(Debug, Clone, PartialEq)]
pub enum SizeFile {
    /// Radii in the order given (m).
    Radii(Vec<f64>),
    /// Sieve curve: `(diameter in m, cumulative mass fraction passing in [0, 1])`, increasing.
    Sieve(Vec<(f64, f64)>),
}

/// Reads a size file: one radius per line, or CSV lines `diameter, % passing`.
/// Lengths accept unit suffixes. `#` starts a comment; a non-numeric first line is a header.
///
/// # Errors
/// Unreadable file, empty file, non-numeric cells, wrong column count,
/// non-positive sizes, a sieve curve that is not monotone or exceeds 100 %.
pub fn read_size_file(path: &Path) -> Result<SizeFile> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    parse_size_file(&bytes, path)
}

/// Parses the content of a size file (see [`read_size_file`]); `path` names
/// the file in errors.
///
/// # Errors
/// As [`read_size_file`].
pub fn parse_size_file(bytes: &[u8], path: &Path) -> Result<SizeFile> {
    let fmt = |line: Option<usize>, reason: String| Error::Format {
        path: path.into(),
        line,
        reason,
    };
    let text = std::str::from_utf8(bytes)
        .map_err(|_| fmt(None, "not a text file (invalid UTF-8)".into()))?;
    let mut rows: Vec<(usize, Vec<&str>)> = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let cells: Vec<&str> = line
            .split([',', ';', '\t', ' '])
            .map(str::trim)
            .filter(|c| !c.is_empty())
            .collect();
        // A line of separators only (found by fuzzing: "\n\n;") holds nothing.
        if cells.is_empty() {
            continue;
        }
        rows.push((k + 1, cells));
    }
    // A header: first row whose first cell does not start like a number.
    if let Some((_, cells)) = rows.first()
        && !cells[0].starts_with(|c: char| c.is_ascii_digit() || c == '.' || c == '-' || c == '+')
    {
        rows.remove(0);
    }
    if rows.is_empty() {
        return Err(fmt(None, "no sizes in the file".into()));
    }
    let ncol = rows[0].1.len();
    if !(1..=2).contains(&ncol) {
        return Err(fmt(
            Some(rows[0].0),
            format!("expected 1 column (radius) or 2 (diameter, % passing), found {ncol}"),
        ));
    }
    let mut radii = Vec::new();
    let mut sieve = Vec::new();
    for (line, cells) in &rows {
        if cells.len() != ncol {
            return Err(fmt(
                Some(*line),
                format!("expected {ncol} column(s), found {}", cells.len()),
            ));
        }
        let size = crate::units::parse_length("size", cells[0])
            .map_err(|_| fmt(Some(*line), format!("{:?} is not a size", cells[0])))?;
        if size <= 0.0 {
            return Err(fmt(Some(*line), format!("size {size} is not > 0")));
        }
        if ncol == 1 {
            radii.push(size);
        } else {
            let pct: f64 = cells[1]
                .trim_end_matches('%')
                .parse()
                .map_err(|_| fmt(Some(*line), format!("{:?} is not a percentage", cells[1])))?;
            if !(pct.is_finite() && (0.0..=100.0).contains(&pct)) {
                return Err(fmt(
                    Some(*line),
                    format!("percentage passing {pct} is outside [0, 100]"),
                ));
            }
            sieve.push((*line, size, pct / 100.0));
        }
    }
    if ncol == 1 {
        return Ok(SizeFile::Radii(radii));
    }
    sieve.sort_by(|a, b| a.1.total_cmp(&b.1));
    for w in sieve.windows(2) {
        if w[1].1 == w[0].1 {
            return Err(fmt(
                Some(w[1].0),
                format!("diameter {} appears twice", w[1].1),
            ));
        }
        if w[1].2 < w[0].2 {
            return Err(fmt(
                Some(w[1].0),
                "cumulative % passing decreases with diameter (not monotone)".into(),
            ));
        }
    }
    if sieve.len() < 2 || sieve.last().unwrap().2 <= sieve[0].2 {
        return Err(fmt(
            None,
            "a sieve curve needs at least two sizes with increasing % passing".into(),
        ));
    }
    Ok(SizeFile::Sieve(
        sieve.into_iter().map(|(_, d, f)| (d, f)).collect(),
    ))
}

/// A ready-to-draw radius distribution.
#[derive(Debug, Clone)]
pub struct SizeSampler {
    rmin: f64,
    rmax: f64,
    kind: Sampler,
}

#[derive(Debug, Clone)]
enum Sampler {
    Normal(Normal<f64>),
    Uniform,
    Exponential(Exp<f64>),
    Bernoulli(Bernoulli),
    Lognormal(LogNormal<f64>),
    /// Radii drawn uniformly from the list; the list itself is kept for `--arrange file`.
    List(Vec<f64>),
    /// Sieve classes: cumulative number weights and (radius) bounds `[a, b]`;
    /// within a class the mass is uniform in size, so the number density is `~ r^-3`.
    Sieve {
        cumulative: Vec<f64>,
        bounds: Vec<(f64, f64)>,
    },
}

impl SizeSampler {
    /// Validates `s` and builds the sampler (reads the file, if any).
    ///
    /// # Errors
    /// Any out-of-range parameter or malformed file, naming the option.
    pub fn new(s: &SizeSettings) -> Result<Self> {
        let file = match s.dist {
            DistKind::File => {
                let path = s
                    .file
                    .as_deref()
                    .ok_or_else(|| Error::setting("--dist", "file: needs a path (file:PATH)"))?;
                Some(read_size_file(path)?)
            }
            _ => None,
        };
        Self::build(s, file)
    }

    /// Builds the sampler of `s` with an already-parsed size file (the
    /// distribution is then the file's, whatever `s.dist` says).
    ///
    /// # Errors
    /// As [`SizeSampler::new`].
    pub fn from_file(s: &SizeSettings, file: SizeFile) -> Result<Self> {
        Self::build(
            &SizeSettings {
                dist: DistKind::File,
                ..s.clone()
            },
            Some(file),
        )
    }

    fn build(s: &SizeSettings, file: Option<SizeFile>) -> Result<Self> {
        let (fmin, fmax) = match &file {
            Some(SizeFile::Radii(r)) => (
                r.iter().copied().fold(f64::INFINITY, f64::min),
                r.iter().copied().fold(0.0, f64::max),
            ),
            Some(SizeFile::Sieve(c)) => (c[0].0 / 2.0, c[c.len() - 1].0 / 2.0),
            None => (DEFAULT_RMIN, DEFAULT_RMAX),
        };
        let rmin = s.rmin.unwrap_or(fmin);
        let rmax = s.rmax.unwrap_or(fmax);
        crate::bed::positive("--rmin", rmin)?;
        crate::bed::positive("--rmax", rmax)?;
        let single_size_file = matches!(&file, Some(SizeFile::Radii(_))) && fmin == fmax;
        if rmin > rmax || (rmin == rmax && !single_size_file) {
            return Err(Error::setting(
                "--rmin",
                format!("rmin ({rmin}) must be < rmax ({rmax})"),
            ));
        }
        let opt_pos =
            |name: &str, v: Option<f64>| v.map_or(Ok(()), |v| crate::bed::positive(name, v));
        opt_pos("--mean", s.mean)?;
        opt_pos("--sd", s.sd)?;
        opt_pos("--median", s.median)?;
        opt_pos("--sigma", s.sigma)?;
        let in_range = |name: &str, v: f64| {
            if (rmin..=rmax).contains(&v) {
                Ok(())
            } else {
                Err(Error::setting(
                    name,
                    format!("{v} is outside [rmin, rmax] = [{rmin}, {rmax}]"),
                ))
            }
        };
        let kind = match s.dist {
            DistKind::Normal => {
                let mean = s.mean.unwrap_or(0.5 * (rmin + rmax));
                in_range("--mean", mean)?;
                let sd = s.sd.unwrap_or((rmax - rmin) / 6.0);
                Sampler::Normal(
                    Normal::new(mean, sd).map_err(|e| Error::setting("--sd", e.to_string()))?,
                )
            }
            DistKind::Uniform => Sampler::Uniform,
            DistKind::Exponential => {
                let mean = s.mean.unwrap_or(rmin + 0.25 * (rmax - rmin));
                if mean <= rmin || mean > rmax {
                    return Err(Error::setting(
                        "--mean",
                        format!("{mean} must lie in (rmin, rmax]"),
                    ));
                }
                Sampler::Exponential(
                    Exp::new(1.0 / (mean - rmin))
                        .map_err(|e| Error::setting("--mean", e.to_string()))?,
                )
            }
            DistKind::Bernoulli => {
                if !(s.p.is_finite() && (0.0..=1.0).contains(&s.p)) {
                    return Err(Error::setting(
                        "--p",
                        format!("must lie in [0, 1], got {}", s.p),
                    ));
                }
                Sampler::Bernoulli(
                    Bernoulli::new(s.p).map_err(|e| Error::setting("--p", e.to_string()))?,
                )
            }
            DistKind::Lognormal => {
                let median = s.median.unwrap_or((rmin * rmax).sqrt());
                in_range("--median", median)?;
                let sigma = s.sigma.unwrap_or((rmax / rmin).ln() / 4.0);
                Sampler::Lognormal(
                    LogNormal::new(median.ln(), sigma)
                        .map_err(|e| Error::setting("--sigma", e.to_string()))?,
                )
            }
            DistKind::File => match file.expect("file read above") {
                SizeFile::Radii(r) => {
                    if let Some(bad) = r.iter().find(|&&x| x < rmin || x > rmax) {
                        return Err(Error::setting(
                            "--dist",
                            format!(
                                "radius {bad} in the file is outside [rmin, rmax] = [{rmin}, {rmax}]"
                            ),
                        ));
                    }
                    Sampler::List(r)
                }
                SizeFile::Sieve(curve) => {
                    let mut cumulative = Vec::new();
                    let mut bounds = Vec::new();
                    let mut acc = 0.0;
                    for w in curve.windows(2) {
                        let (a, b) = (w[0].0 / 2.0, w[1].0 / 2.0);
                        let (a, b) = (a.max(rmin), b.min(rmax));
                        let dm = w[1].1 - w[0].1;
                        if dm <= 0.0 || a >= b {
                            continue;
                        }
                        // Number per unit mass in the class: (dm / (b - a)) * integral of r^-3.
                        acc += dm / (b - a) * 0.5 * (a.powi(-2) - b.powi(-2));
                        cumulative.push(acc);
                        bounds.push((a, b));
                    }
                    if bounds.is_empty() {
                        return Err(Error::setting(
                            "--dist",
                            "the sieve curve has no mass inside [rmin, rmax]",
                        ));
                    }
                    Sampler::Sieve { cumulative, bounds }
                }
            },
        };
        Ok(SizeSampler { rmin, rmax, kind })
    }

    /// Smallest radius that can be drawn.
    pub fn rmin(&self) -> f64 {
        self.rmin
    }

    /// Largest radius that can be drawn.
    pub fn rmax(&self) -> f64 {
        self.rmax
    }

    /// The file's radii in their order, for a radius-list file.
    pub fn listed(&self) -> Option<&[f64]> {
        match &self.kind {
            Sampler::List(r) => Some(r),
            _ => None,
        }
    }

    /// Draws one radius in `[rmin, rmax]`.
    ///
    /// # Errors
    /// If rejection sampling accepts nothing in a million tries (a distribution
    /// with almost no mass inside the truncation window).
    pub fn sample(&self, rng: &mut impl rand::Rng) -> Result<f64> {
        const TRIES: usize = 1_000_000;
        let within = |r: f64| r >= self.rmin && r <= self.rmax;
        let draw = |rng: &mut _, f: &dyn Fn(&mut _) -> f64| {
            for _ in 0..TRIES {
                let r = f(rng);
                if within(r) {
                    return Ok(r);
                }
            }
            Err(Error::setting(
                "--dist",
                "almost no probability inside [rmin, rmax]: truncation rejects every draw",
            ))
        };
        match &self.kind {
            Sampler::Normal(d) => draw(rng, &|rng: &mut _| d.sample(rng)),
            Sampler::Uniform => Ok(rng.random_range(self.rmin..=self.rmax)),
            Sampler::Exponential(d) => draw(rng, &|rng: &mut _| self.rmin + d.sample(rng)),
            Sampler::Bernoulli(d) => Ok(if d.sample(rng) { self.rmax } else { self.rmin }),
            Sampler::Lognormal(d) => draw(rng, &|rng: &mut _| d.sample(rng)),
            Sampler::List(r) => Ok(r[rng.random_range(0..r.len())]),
            Sampler::Sieve { cumulative, bounds } => {
                let u = rng.random::<f64>() * cumulative[cumulative.len() - 1];
                let k = cumulative.partition_point(|&c| c < u).min(bounds.len() - 1);
                let (a, b) = bounds[k];
                // Inverse CDF of the density ~ r^-3 on [a, b].
                let v: f64 = rng.random();
                let inv2 = a.powi(-2) - v * (a.powi(-2) - b.powi(-2));
                Ok((1.0 / inv2.sqrt()).clamp(a, b))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    fn draws(s: &SizeSettings, n: usize) -> Vec<f64> {
        let sampler = SizeSampler::new(s).unwrap();
        let mut rng = StdRng::seed_from_u64(7);
        (0..n).map(|_| sampler.sample(&mut rng).unwrap()).collect()
    }

    #[test]
    fn every_distribution_stays_in_range_with_expected_mean() {
        let (a, b) = (DEFAULT_RMIN, DEFAULT_RMAX);
        for (dist, mean) in [
            (DistKind::Normal, 0.5 * (a + b)),
            (DistKind::Uniform, 0.5 * (a + b)),
            (DistKind::Bernoulli, 0.5 * (a + b)),
        ] {
            let r = draws(
                &SizeSettings {
                    dist,
                    ..Default::default()
                },
                20_000,
            );
            assert!(r.iter().all(|&x| (a..=b).contains(&x)));
            let m = r.iter().sum::<f64>() / r.len() as f64;
            assert!(
                (m - mean).abs() < 0.02 * mean,
                "{dist:?}: mean {m} vs {mean}"
            );
        }
        for dist in [DistKind::Exponential, DistKind::Lognormal] {
            let r = draws(
                &SizeSettings {
                    dist,
                    ..Default::default()
                },
                5_000,
            );
            assert!(r.iter().all(|&x| (a..=b).contains(&x)));
        }
    }

    #[test]
    fn bad_parameters_name_the_option() {
        let cases = [
            (
                SizeSettings {
                    rmin: Some(1e-3),
                    rmax: Some(1e-4),
                    ..Default::default()
                },
                "--rmin",
            ),
            (
                SizeSettings {
                    rmin: Some(-1.0),
                    ..Default::default()
                },
                "--rmin",
            ),
            (
                SizeSettings {
                    sd: Some(0.0),
                    ..Default::default()
                },
                "--sd",
            ),
            (
                SizeSettings {
                    dist: DistKind::Bernoulli,
                    p: 1.5,
                    ..Default::default()
                },
                "--p",
            ),
            (
                SizeSettings {
                    rmax: Some(f64::NAN),
                    ..Default::default()
                },
                "--rmax",
            ),
        ];
        for (s, name) in cases {
            let e = SizeSampler::new(&s).unwrap_err().to_string();
            assert!(e.contains(name), "{e}");
        }
    }

    #[test]
    fn sieve_curve_matches_its_mass_distribution() {
        let dir = std::env::temp_dir().join(format!("granpack-sieve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("sieve.csv");
        // Half the mass below 0.4 mm diameter, half between 0.4 and 0.8 mm.
        std::fs::write(&path, "diameter,passing\n0.2mm,0\n0.4mm,50\n0.8mm,100\n").unwrap();
        let s = SizeSettings {
            dist: DistKind::File,
            file: Some(path),
            ..Default::default()
        };
        let r = draws(&s, 40_000);
        let mass =
            |f: &dyn Fn(f64) -> bool| r.iter().filter(|&&x| f(x)).map(|x| x.powi(3)).sum::<f64>();
        let fine = mass(&|x| x < 0.2e-3);
        let total = mass(&|_| true);
        assert!(
            (fine / total - 0.5).abs() < 0.03,
            "fine mass share {}",
            fine / total
        );
        std::fs::remove_dir_all(dir).ok();
    }
}
