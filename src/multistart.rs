//! Multiple equilibria of one stage-1 packing: solves from perturbed starts
//! (random displacements, and for `bonded` the mirrored root of a disk's
//! placement), clustered into distinct equilibria.

use rand::RngExt;
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use crate::bed::{Bed, Model, Support};
use crate::container::Wall;
use crate::equilibrium::{EquilibriumSettings, Status};
use crate::error::{Error, Result};

/// Settings of a multistart study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MultistartSettings {
    /// Number of starts (the first is the unperturbed packing).
    pub starts: usize,
    /// Random displacement of each disk, uniform in a disk of radius `amplitude * r`.
    pub amplitude: f64,
    /// Seed of the perturbations.
    pub seed: u64,
    /// Two results are the same equilibrium when no disk differs by more than `tol * mean radius`.
    pub cluster_tol: f64,
    /// Stage-2 model and solver.
    pub equilibrium: EquilibriumSettings,
}

impl Default for MultistartSettings {
    fn default() -> Self {
        MultistartSettings {
            starts: 20,
            amplitude: 0.05,
            seed: 1,
            cluster_tol: 1e-6,
            equilibrium: EquilibriumSettings {
                model: Model::Bonded,
                ..Default::default()
            },
        }
    }
}

/// One distinct equilibrium.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Equilibrium {
    /// Index of the first start that reached it.
    pub first_start: usize,
    /// How many starts reached it.
    pub starts: usize,
    /// Energy (J).
    pub energy: f64,
    /// Packing fraction after relaxation.
    pub packing_fraction: Option<f64>,
    /// Max residual.
    pub max_residual: f64,
    /// Solver status.
    pub status: String,
    /// Whether the Hessian there is positive definite (`None`: the solver does not say).
    pub minimum: Option<bool>,
    /// Largest distance of a disk from its stage-1 position, over the mean radius.
    pub max_displacement_over_r: f64,
}

/// Result of a multistart study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultistartReport {
    /// Starts run.
    pub starts: usize,
    /// Starts whose solve failed with an error (not counted in any equilibrium).
    pub failed: usize,
    /// Distinct equilibria, most visited first.
    pub equilibria: Vec<Equilibrium>,
    /// The relaxed bed of each distinct equilibrium, same order.
    #[serde(skip)]
    pub beds: Vec<Bed>,
}

/// The other root of disk `k`'s tangent placement: its centre reflected
/// across the line of its two disk supports (or the horizontal / vertical
/// line through a disk support for wall and floor pockets). `None` for a
/// corner disk, whose placement has one root.
pub fn mirrored_centre(bed: &Bed, k: usize) -> Option<[f64; 2]> {
    let d = &bed.disks[k];
    let c = |s: Support| match s {
        Support::Disk(j) => Some([bed.disks[j].x, bed.disks[j].y]),
        Support::Wall(_) => None,
    };
    match (d.supports, c(d.supports[0]), c(d.supports[1])) {
        (_, Some(a), Some(b)) => {
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            let l2 = ex * ex + ey * ey;
            let t = ((d.x - a[0]) * ex + (d.y - a[1]) * ey) / l2;
            let (px, py) = (a[0] + t * ex, a[1] + t * ey);
            Some([2.0 * px - d.x, 2.0 * py - d.y])
        }
        ([Support::Wall(Wall::Bottom), _], None, Some(b))
        | ([_, Support::Wall(Wall::Bottom)], Some(b), None) => Some([2.0 * b[0] - d.x, d.y]),
        (_, None, Some(b)) | (_, Some(b), None) => Some([d.x, 2.0 * b[1] - d.y]),
        _ => None,
    }
}

/// The start of number `s`: 0 is the packing itself; odd starts of a
/// `bonded` study also mirror one disk (the other root of its placement); all
/// others displace every disk randomly by up to `amplitude * r`.
fn start(bed: &Bed, s: usize, settings: &MultistartSettings) -> Bed {
    let mut out = bed.clone();
    if s == 0 {
        return out;
    }
    let mut rng = StdRng::seed_from_u64(crate::ensemble::run_seed(settings.seed, s as u64));
    if settings.equilibrium.model == Model::Bonded && s % 2 == 1 && !bed.disks.is_empty() {
        let k = rng.random_range(0..bed.disks.len());
        if let Some([x, y]) = mirrored_centre(bed, k) {
            out.disks[k].x = x;
            out.disks[k].y = y.max(out.disks[k].r);
        }
    }
    for d in &mut out.disks {
        let (rho, phi) = (
            settings.amplitude * d.r * rng.random::<f64>().sqrt(),
            std::f64::consts::TAU * rng.random::<f64>(),
        );
        d.x = (d.x + rho * phi.cos()).clamp(d.r, bed.container.width - d.r);
        d.y = (d.y + rho * phi.sin()).max(d.r);
    }
    out
}

/// Runs the study on the stage-1 `bed`.
///
/// # Errors
/// A bed that is not a stage-1 bed, or invalid settings.
pub fn run(bed: &Bed, settings: &MultistartSettings) -> Result<MultistartReport> {
    if bed.model != Model::None {
        return Err(Error::setting(
            "BED",
            format!(
                "multistart needs a stage-1 bed (model none), this one is {}",
                bed.model.name()
            ),
        ));
    }
    if settings.starts == 0 {
        return Err(Error::setting("--starts", "must be >= 1"));
    }
    if !(settings.amplitude.is_finite() && settings.amplitude >= 0.0) {
        return Err(Error::setting(
            "--amplitude",
            format!("must be finite and >= 0, got {}", settings.amplitude),
        ));
    }
    settings.equilibrium.validate()?;
    let rmean = bed.disks.iter().map(|d| d.r).sum::<f64>() / bed.disks.len().max(1) as f64;
    let mut found: Vec<(Equilibrium, Bed)> = Vec::new();
    let mut failed = 0;
    for s in 0..settings.starts {
        let start_bed = start(bed, s, settings);
        let eq = match crate::equilibrium::relax(&start_bed, &settings.equilibrium) {
            Ok(eq) => eq,
            Err(_) => {
                failed += 1;
                continue;
            }
        };
        let mut relaxed = eq.applied_to(bed, settings.equilibrium.model);
        relaxed.metrics = crate::metrics::measure(&relaxed);
        let residual = crate::balance::residuals(&relaxed).max();
        let same = found.iter_mut().find(|(_, b)| {
            b.disks
                .iter()
                .zip(&relaxed.disks)
                .all(|(p, q)| (p.x - q.x).hypot(p.y - q.y) <= settings.cluster_tol * rmean)
        });
        if let Some((e, _)) = same {
            e.starts += 1;
            continue;
        }
        let max_disp = bed
            .disks
            .iter()
            .zip(&relaxed.disks)
            .map(|(p, q)| (p.x - q.x).hypot(p.y - q.y))
            .fold(0.0, f64::max)
            / rmean;
        let minimum = eq
            .diagnostics
            .get("positive_definite")
            .and_then(|v| v.as_bool());
        found.push((
            Equilibrium {
                first_start: s,
                starts: 1,
                energy: eq.energy,
                packing_fraction: relaxed.metrics.packing_fraction,
                max_residual: residual,
                status: eq.status.name().into(),
                minimum: minimum.or_else(|| (eq.status == Status::ZeroModes).then_some(false)),
                max_displacement_over_r: max_disp,
            },
            relaxed,
        ));
    }
    found.sort_by(|a, b| {
        b.0.starts
            .cmp(&a.0.starts)
            .then(a.0.first_start.cmp(&b.0.first_start))
    });
    let (equilibria, beds) = found.into_iter().unzip();
    Ok(MultistartReport {
        starts: settings.starts,
        failed,
        equilibria,
        beds,
    })
}
