//! The `generate` pipeline: sizes, stage 1, stage 2, metrics, in one call.

use serde::{Deserialize, Serialize};

use crate::bed::{MassModel, Material};
use crate::equilibrium::EquilibriumSettings;
use crate::error::Result;
use crate::front::PackingSettings;
use crate::sizes::SizeSettings;

/// Material settings as given: `k_t` and `mu` may be left to their defaults
/// (`2/7 k_n` and `tan(repose angle)`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MaterialSettings {
    /// Normal stiffness (N/m).
    pub k_n: f64,
    /// Tangential stiffness (N/m); default `2/7 k_n`.
    pub k_t: Option<f64>,
    /// Friction coefficient; default `tan(repose angle)`.
    pub mu: Option<f64>,
    /// Density (kg/m^3).
    pub density: f64,
    /// Gravity (m/s^2).
    pub g: f64,
    /// Mass model.
    pub mass: MassModel,
}

impl Default for MaterialSettings {
    fn default() -> Self {
        let m = Material::default();
        MaterialSettings {
            k_n: m.k_n,
            k_t: None,
            mu: None,
            density: m.density,
            g: m.g,
            mass: m.mass,
        }
    }
}

impl MaterialSettings {
    /// Resolves the defaults; `repose_deg` gives the default friction.
    ///
    /// # Errors
    /// Out-of-range values.
    pub fn resolve(&self, repose_deg: f64) -> Result<Material> {
        let mu = self.mu.unwrap_or_else(|| {
            // tan(90 deg) is infinite: a bed built without the repose rule gets
            // the friction of the default 30 deg instead of "no limit".
            let deg = if repose_deg < 90.0 { repose_deg } else { 30.0 };
            deg.to_radians().tan()
        });
        let m = Material {
            k_n: self.k_n,
            k_t: self.k_t.unwrap_or(2.0 / 7.0 * self.k_n),
            mu,
            density: self.density,
            g: self.g,
            mass: self.mass,
        };
        m.validate()?;
        Ok(m)
    }
}

/// Everything `generate` needs, resolved and serialisable (recorded in every bed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GenerateSettings {
    /// Seed of the size draws.
    pub seed: u64,
    /// Radius distribution.
    pub sizes: SizeSettings,
    /// Stage 1.
    pub packing: PackingSettings,
    /// Material.
    pub material: MaterialSettings,
    /// Stage 2.
    pub equilibrium: EquilibriumSettings,
}

impl Default for GenerateSettings {
    fn default() -> Self {
        GenerateSettings {
            seed: 1,
            sizes: SizeSettings::default(),
            packing: PackingSettings::default(),
            material: MaterialSettings::default(),
            equilibrium: EquilibriumSettings::default(),
        }
    }
}

use rand::SeedableRng;
use rand::rngs::StdRng;
use std::time::Instant;

use crate::bed::{Bed, Disk, Metrics, Model, Provenance, SCHEMA};
use crate::container::Container;
use crate::equilibrium::Status;
use crate::error::Error;
use crate::front::{Arrange, DEFAULT_N, Radii, TOL};
use crate::sizes::SizeSampler;

/// Target packing fraction used to size the default container (roughly square bed).
const DEFAULT_FILL: f64 = 0.82;

/// Largest bed `generate` accepts without asking (memory estimate, see [`estimate_bytes`]).
pub const MAX_DISKS: usize = 50_000_000;

/// Rough peak memory of a run with `n` disks (bytes): stage 1 plus the stage-2
/// factorisation, from measured per-disk costs.
pub fn estimate_bytes(n: usize, model: Model) -> u64 {
    let per_disk: u64 = match model {
        // Measured: 310 B/disk for the whole `--model none` process at 1e6.
        Model::None => 350,
        _ => 2500,
    };
    n as u64 * per_disk
}

/// Memory the machine has available (bytes), from `/proc/meminfo`; `None` elsewhere.
fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Refuses up front a bed whose estimated peak memory exceeds what the machine
/// has, or [`MAX_DISKS`].
fn check_memory(option: &str, n: usize, model: Model) -> Result<()> {
    let need = estimate_bytes(n, model);
    let gb = |b: u64| b as f64 / 1e9;
    if n > MAX_DISKS {
        return Err(Error::setting(
            option,
            format!(
                "{n} disks would need about {:.1} GB; at most {MAX_DISKS} are accepted",
                gb(need)
            ),
        ));
    }
    if let Some(avail) = available_memory()
        && need > avail
    {
        return Err(Error::setting(
            option,
            format!(
                "{n} disks would need about {:.1} GB with model {}, but only {:.1} GB are available",
                gb(need),
                model.name(),
                gb(avail)
            ),
        ));
    }
    Ok(())
}

/// The radii in placement order, drawn from the size distribution (and
/// arranged), for a run with a known number of disks.
fn draw_radii(
    sampler: &SizeSampler,
    settings: &GenerateSettings,
    rng: &mut StdRng,
) -> Result<Vec<f64>> {
    let p = &settings.packing;
    let mut radii = match (p.arrange, sampler.listed()) {
        (Arrange::File, Some(list)) => {
            let n = p.n.unwrap_or(list.len());
            if n > list.len() {
                return Err(Error::setting(
                    "--n",
                    format!("{n} disks asked, the file lists {}", list.len()),
                ));
            }
            list[..n].to_vec()
        }
        (Arrange::File, None) => {
            return Err(Error::setting(
                "--arrange",
                "file order needs --dist file:PATH with one radius per line",
            ));
        }
        (Arrange::Laminae, _) => {
            let l = p.laminae.as_ref().expect("validated");
            let other = SizeSampler::new(&l.other)?;
            let width = p.width.expect("validated");
            // A layer ends when its disks would cover its thickness across the
            // width at the stage-1 packing fraction; the lowest-pocket order fills
            // bottom-up, so the layers come out at about those heights.
            let n = p.n.unwrap_or(DEFAULT_N);
            let (mut out, mut main_layer, mut area) = (Vec::with_capacity(n), true, 0.0);
            while out.len() < n {
                let (layer, t) = if main_layer {
                    (sampler, l.thickness)
                } else {
                    (&other, l.other_thickness)
                };
                let r = layer.sample(rng)?;
                out.push(r);
                area += std::f64::consts::PI * r * r;
                if area >= DEFAULT_FILL * width * t {
                    main_layer = !main_layer;
                    area = 0.0;
                }
            }
            out
        }
        _ => {
            let n = p.n.unwrap_or(DEFAULT_N);
            (0..n)
                .map(|_| sampler.sample(rng))
                .collect::<Result<Vec<_>>>()?
        }
    };
    match p.arrange {
        Arrange::GradedUp => radii.sort_by(|a, b| b.total_cmp(a)),
        Arrange::GradedDown => radii.sort_by(|a, b| a.total_cmp(b)),
        Arrange::Random | Arrange::File | Arrange::Laminae => {}
    }
    Ok(radii)
}

/// Stage 1 only: draws the sizes and packs them with the gravity advancing
/// front. The bed has `model: none`, its geometric contacts and metrics.
///
/// # Errors
/// Invalid settings (named), or a disk that fits nowhere.
pub fn stage1(settings: &GenerateSettings) -> Result<Bed> {
    stage1_timed(settings).map(|(bed, _)| bed)
}

/// Draws the sizes and runs the advancing front: the raw stage-1 result
/// (with the per-disk valley flags and counters that the bed file leaves out).
///
/// # Errors
/// As [`stage1`].
pub fn stage1_packing(settings: &GenerateSettings) -> Result<crate::front::Packing> {
    settings.packing.validate()?;
    settings.material.resolve(settings.packing.repose_deg)?;
    settings.equilibrium.validate()?;
    let sampler = SizeSampler::new(&settings.sizes)?;
    let n_known = settings.packing.n.is_some() || settings.packing.height.is_none();
    if let Some(n) = settings.packing.n {
        check_memory("--n", n, settings.equilibrium.model)?;
    }
    let mut rng = StdRng::seed_from_u64(settings.seed);
    let radii = if n_known {
        Some(draw_radii(&sampler, settings, &mut rng)?)
    } else {
        None
    };
    let rmax = radii
        .as_ref()
        .map_or(sampler.rmax(), |r| r.iter().copied().fold(0.0, f64::max));
    let width = match (settings.packing.width, &radii) {
        (Some(w), _) => w,
        (None, Some(r)) => {
            let area: f64 = r.iter().map(|r| std::f64::consts::PI * r * r).sum();
            (area / DEFAULT_FILL).sqrt().max(4.0 * rmax)
        }
        (None, None) => {
            return Err(Error::setting(
                "--width",
                "needed when --height is given without --n",
            ));
        }
    };
    if width < 2.0 * rmax {
        return Err(Error::setting(
            "--width",
            format!(
                "container width {width} m is narrower than the largest disk (diameter {} m)",
                2.0 * rmax
            ),
        ));
    }
    let r_ref = 0.5 * (sampler.rmin() + rmax.max(sampler.rmin()));
    let packing = match &radii {
        Some(r) => crate::front::pack(width, rmax, Radii::List(r), &settings.packing, r_ref)?,
        None => {
            let height = settings.packing.height.unwrap_or(f64::INFINITY);
            let cap =
                (width * height / (std::f64::consts::PI * sampler.rmin().powi(2)) * 1.5) as usize;
            check_memory("--height", cap, settings.equilibrium.model)?;
            let mut draw = || sampler.sample(&mut rng).map(Some);
            crate::front::pack(
                width,
                rmax,
                Radii::Lazy(&mut draw),
                &settings.packing,
                r_ref,
            )?
        }
    };
    Ok(packing)
}

fn stage1_timed(settings: &GenerateSettings) -> Result<(Bed, f64)> {
    settings.packing.validate()?;
    let material = settings.material.resolve(settings.packing.repose_deg)?;
    let start = Instant::now();
    let packing = stage1_packing(settings)?;
    let width = packing.width;
    let t1 = start.elapsed().as_secs_f64();
    let disks = packing
        .xy
        .iter()
        .zip(&packing.r)
        .zip(&packing.supports)
        .map(|((xy, &r), s)| Disk {
            x: xy[0],
            y: xy[1],
            r,
            m: material.mass.mass(r, material.density),
            supports: *s,
            theta: None,
        })
        .collect();
    // Record the settings with every default resolved, so the bed documents
    // itself and `generate --from` reproduces it exactly.
    let mut resolved = settings.clone();
    let sampler = SizeSampler::new(&settings.sizes)?;
    resolved.sizes.rmin = Some(sampler.rmin());
    resolved.sizes.rmax = Some(sampler.rmax());
    if settings.packing.height.is_none() {
        resolved.packing.n = Some(packing.xy.len());
    }
    resolved.packing.width = Some(width);
    resolved.material.k_t = Some(material.k_t);
    resolved.material.mu = Some(material.mu);
    resolved.equilibrium.solver = settings.equilibrium.resolved_solver();
    let mut bed = Bed {
        schema: SCHEMA.into(),
        provenance: Provenance {
            version: env!("CARGO_PKG_VERSION").into(),
            command: String::new(),
            seed: settings.seed,
            settings: Some(resolved),
        },
        container: Container { width },
        material,
        model: Model::None,
        disks,
        contacts: Vec::new(),
        wall_contacts: Vec::new(),
        metrics: Metrics::default(),
    };
    let (contacts, walls) = crate::metrics::touching(&bed, 10.0 * TOL);
    bed.contacts = contacts;
    bed.wall_contacts = walls;
    bed.metrics = crate::metrics::measure(&bed);
    bed.metrics.diagnostics =
        Some(serde_json::json!({ "stage1_fallbacks": packing.fallbacks, "stage1": packing.stats }));
    Ok((bed, t1))
}

/// The full pipeline: stage 1, then stage 2 with `settings.equilibrium.model`
/// (skipped for `none`), metrics and residual. With `timing`, wall-clock
/// times are recorded in the metrics.
///
/// Returns the bed and the stage-2 status (`None` for `model: none`).
///
/// # Errors
/// Invalid settings or a stage-1 failure. A solver that does not converge is
/// not an error: its status is returned and recorded in the bed.
pub fn generate(settings: &GenerateSettings, timing: bool) -> Result<(Bed, Option<Status>)> {
    let (stage1_bed, t1) = stage1_timed(settings)?;
    let mut bed = stage1_bed;
    let mut status = None;
    let mut t2 = None;
    if settings.equilibrium.model != Model::None {
        let start = Instant::now();
        let eq = crate::equilibrium::relax(&bed, &settings.equilibrium)?;
        t2 = Some(start.elapsed().as_secs_f64());
        let mut relaxed = eq.applied_to(&bed, settings.equilibrium.model);
        let res = crate::balance::residuals(&relaxed);
        let mut m = Metrics {
            status: Some(eq.status.name().into()),
            solver: Some(eq.solver.name().into()),
            iterations: Some(eq.iterations),
            energy: Some(eq.energy),
            max_residual: Some(res.max()),
            mean_residual: Some(res.mean()),
            ..Metrics::default()
        };
        if !eq.diagnostics.is_null() {
            m.diagnostics = Some(eq.diagnostics.clone());
        }
        relaxed.metrics = m;
        relaxed.metrics = crate::metrics::measure(&relaxed);
        status = Some(eq.status);
        bed = relaxed;
    }
    if timing {
        bed.metrics.time_stage1_s = Some(t1);
        bed.metrics.time_stage2_s = t2;
    } else if let Some(d) = bed.metrics.diagnostics.as_mut() {
        strip_times(d);
    }
    Ok((bed, status))
}

/// Removes the solvers' wall-clock entries from their diagnostics (keys `s`
/// and `*_s`, the convention they log times under), so that the same seed
/// gives the same bytes.
fn strip_times(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(map) => {
            map.retain(|k, _| k != "s" && !k.ends_with("_s"));
            map.values_mut().for_each(strip_times);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(strip_times),
        _ => {}
    }
}
