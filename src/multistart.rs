//! Multiple equilibria of one stage-1 packing: solves from perturbed starts
//! (random displacements, and for `bonded` the mirrored root of a disk's
//! placement), clustered into distinct equilibria.
//!
//! A `frictional` start keeps the packing and its contact network and
//! starts the re-linearisation from the displaced disks, its friction
//! springs unstretched there ([`crate::equilibrium::frictional::solve_from`]):
//! a different loading path. Start 0 is the default solve (for small beds
//! the support-tree route: the statically admissible forces of least
//! energy, no spring history).

use rand::RngExt;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rayon::prelude::*;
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
    /// Random displacement of each disk, uniform in a disk of radius
    /// `amplitude * r`. For `frictional` the scale that keeps the packing is
    /// that of the overlaps (~1e-5 r at the default stiffness): the default
    /// 0.05 suits `bonded` and `contact`.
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

/// The start amplitude (radii) that suits `model`: the overlap scale for
/// `frictional`, whose equilibria are a few overlaps from the packing
/// (measured on the default 200-disk packing: at 0.05 r three of five
/// perturbed starts did not converge and the others moved disks by 0.32 r);
/// 0.05 for the models that rearrange.
pub fn default_amplitude(model: Model) -> f64 {
    if model == Model::Frictional {
        FRICTIONAL_AMPLITUDE
    } else {
        MultistartSettings::default().amplitude
    }
}

/// [`default_amplitude`] of `frictional`.
pub const FRICTIONAL_AMPLITUDE: f64 = 1e-5;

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
    /// Largest distance of a disk from its position in the first listed
    /// (most visited) equilibrium, over the mean radius: how far apart the
    /// equilibria are (0 for the first).
    pub distance_to_first_over_r: f64,
    /// Median over the contacts loaded in the first listed equilibrium of
    /// `|f_n - f_n,first| / f_n,first` (disk and wall contacts; one that is
    /// not listed here counts as unloaded): how far apart the force
    /// networks are (0 for the first; `None` when the first has no loaded
    /// contact).
    pub force_difference_to_first: Option<f64>,
}

/// Result of a multistart study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultistartReport {
    /// Starts run.
    pub starts: usize,
    /// Random displacement of the starts (radii), as run.
    pub amplitude: f64,
    /// Seed of the perturbations.
    pub seed: u64,
    /// Clustering tolerance (mean radii).
    pub cluster_tol: f64,
    /// Starts whose solve failed with an error (not counted in any equilibrium).
    pub failed: usize,
    /// Starts whose result did not reach the residual tolerance (not counted either).
    pub unconverged: usize,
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

/// The solve of start `s`. Frictional starts keep the packing and its
/// contact network and start the re-linearisation from displaced disks
/// (its friction springs unstretched there); start 0 is the default solve.
fn solve_start(
    bed: &Bed,
    s: usize,
    settings: &MultistartSettings,
) -> Result<crate::equilibrium::Equilibrium> {
    if settings.equilibrium.model == Model::Frictional && s > 0 {
        let moved = start(bed, s, settings);
        let u: Vec<[f64; 2]> = bed
            .disks
            .iter()
            .zip(&moved.disks)
            .map(|(a, b)| [b.x - a.x, b.y - a.y])
            .collect();
        let solver = settings
            .equilibrium
            .resolved_solver()
            .expect("a frictional model has a solver");
        crate::equilibrium::frictional::solve_from(bed, &settings.equilibrium, solver, &u)
    } else {
        crate::equilibrium::relax(&start(bed, s, settings), &settings.equilibrium)
    }
}

/// Median relative difference of the normal forces of `b` from those of
/// `first`, over the contacts loaded in `first`.
fn median_force_difference(first: &Bed, b: &Bed) -> Option<f64> {
    use std::collections::HashMap;
    let pairs: HashMap<(usize, usize), f64> =
        b.contacts.iter().map(|c| ((c.i, c.j), c.force)).collect();
    let walls: HashMap<(usize, Wall), f64> = b
        .wall_contacts
        .iter()
        .map(|c| ((c.i, c.wall), c.force))
        .collect();
    let mut rel: Vec<f64> = first
        .contacts
        .iter()
        .filter(|c| c.force > 0.0)
        .map(|c| (pairs.get(&(c.i, c.j)).copied().unwrap_or(0.0) - c.force).abs() / c.force)
        .chain(
            first
                .wall_contacts
                .iter()
                .filter(|c| c.force > 0.0)
                .map(|c| {
                    (walls.get(&(c.i, c.wall)).copied().unwrap_or(0.0) - c.force).abs() / c.force
                }),
        )
        .collect();
    if rel.is_empty() {
        return None;
    }
    rel.sort_by(f64::total_cmp);
    Some(rel[rel.len() / 2])
}

/// Largest distance between a disk's positions in two beds of the same disks (m).
fn max_distance(a: &Bed, b: &Bed) -> f64 {
    a.disks
        .iter()
        .zip(&b.disks)
        .map(|(p, q)| (p.x - q.x).hypot(p.y - q.y))
        .fold(0.0, f64::max)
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
    // The starts are independent: solved in parallel, clustered in start
    // order, so the report does not depend on the thread count.
    let solved: Vec<Result<crate::equilibrium::Equilibrium>> = (0..settings.starts)
        .into_par_iter()
        .map(|s| solve_start(bed, s, settings))
        .collect();
    let mut found: Vec<(Equilibrium, Bed)> = Vec::new();
    let (mut failed, mut unconverged) = (0, 0);
    for (s, result) in solved.into_iter().enumerate() {
        let eq = match result {
            Ok(eq) => eq,
            Err(_) => {
                failed += 1;
                continue;
            }
        };
        let mut relaxed = eq.applied_to(bed, settings.equilibrium.model);
        relaxed.metrics = crate::metrics::measure(&relaxed);
        let residual = crate::balance::residuals(&relaxed).max();
        if residual > settings.equilibrium.tol {
            unconverged += 1;
            continue;
        }
        let same = found
            .iter_mut()
            .find(|(_, b)| max_distance(b, &relaxed) <= settings.cluster_tol * rmean);
        if let Some((e, _)) = same {
            e.starts += 1;
            continue;
        }
        let max_disp = max_distance(bed, &relaxed) / rmean;
        // Positive definite Hessian at the result: no zero and no negative pivots.
        let count = |key: &str| eq.diagnostics.get(key).and_then(|v| v.as_u64());
        let minimum = match (count("hessian_negative"), count("hessian_zero")) {
            (Some(neg), Some(zero)) => Some(neg == 0 && zero == 0),
            _ => None,
        };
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
                distance_to_first_over_r: 0.0,
                force_difference_to_first: None,
            },
            relaxed,
        ));
    }
    found.sort_by(|a, b| {
        b.0.starts
            .cmp(&a.0.starts)
            .then(a.0.first_start.cmp(&b.0.first_start))
    });
    let (mut equilibria, beds): (Vec<Equilibrium>, Vec<Bed>) = found.into_iter().unzip();
    if let Some(first) = beds.first() {
        for (e, b) in equilibria.iter_mut().zip(&beds) {
            e.distance_to_first_over_r = max_distance(first, b) / rmean;
            e.force_difference_to_first = median_force_difference(first, b);
        }
    }
    Ok(MultistartReport {
        starts: settings.starts,
        amplitude: settings.amplitude,
        seed: settings.seed,
        cluster_tol: settings.cluster_tol,
        failed,
        unconverged,
        equilibria,
        beds,
    })
}
