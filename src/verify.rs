//! Independent checks of a bed, from the file alone (positions, radii,
//! material, listed forces): force and torque balance, overlap = geometry,
//! `f_n = k_n overlap`, the friction cone, no unlisted overlaps, containment,
//! packing fraction. Shares no state with any solver.

use crate::bed::{Bed, Model};
use crate::container::Wall;
use crate::grid::Grid;

/// Tolerances of [`verify`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerifySettings {
    /// Residual tolerance (max over disks of |net force| / m g and |net torque| / m g r).
    pub tol: f64,
}

impl Default for VerifySettings {
    fn default() -> Self {
        VerifySettings { tol: 1e-9 }
    }
}

/// What [`verify`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct VerifyReport {
    /// Disks checked.
    pub n_disks: usize,
    /// Maximum residual recomputed from the file.
    pub max_residual: f64,
    /// Packing fraction recomputed from the file.
    pub packing_fraction: Option<f64>,
    /// Every violation, one sentence each.
    pub violations: Vec<String>,
    /// Overlapping pairs that a `bonded` bed does not list: its model lets
    /// pairs it did not bond pass through each other (not a violation).
    pub passed_through: usize,
}

impl VerifyReport {
    /// One line: `ok: ...` or `violation: <first> (and N more)`.
    pub fn summary(&self) -> String {
        let phi = self
            .packing_fraction
            .map_or("n/a".into(), |p| format!("{p:.6}"));
        match self.violations.first() {
            None => format!(
                "ok: {} disks, max residual {:.3e}, packing fraction {phi}{}",
                self.n_disks,
                self.max_residual,
                if self.passed_through > 0 {
                    format!(
                        "; {} unbonded pairs pass through each other, as the bonded model allows",
                        self.passed_through
                    )
                } else {
                    String::new()
                }
            ),
            Some(first) if self.violations.len() == 1 => format!("violation: {first}"),
            Some(first) => format!(
                "violation: {first} (and {} more)",
                self.violations.len() - 1
            ),
        }
    }
}

/// Checks `bed` (see the module doc). Stage-1 beds (`model: none`) are
/// checked for overlaps, containment, supports and packing fraction only.
pub fn verify(bed: &Bed, settings: &VerifySettings) -> VerifyReport {
    let mut v = Vec::new();
    let mat = &bed.material;
    let n = bed.disks.len();
    let round_off = coordinate_round_off(bed);
    let len_tol = |s: f64| length_tolerance(s, round_off);
    let relaxed = bed.model != Model::None;
    let residual = crate::balance::residuals(bed);
    let max_residual = if relaxed { residual.max() } else { 0.0 };
    if relaxed {
        let worst = (0..n).max_by(|&a, &b| residual.of(a).total_cmp(&residual.of(b)));
        if let Some(k) = worst
            && residual.of(k) > settings.tol
        {
            v.push(format!(
                "disk {k} is out of balance: residual {:.3e} > {:.1e}",
                residual.of(k),
                settings.tol
            ));
        }
    }
    let frictionless = matches!(
        bed.model,
        Model::Contact | Model::Rigid | Model::Bonded | Model::None
    );
    let mut passed_through = 0;
    let mut listed = std::collections::HashSet::with_capacity(bed.contacts.len());
    for (c, ct) in bed.contacts.iter().enumerate() {
        let (a, b) = (&bed.disks[ct.i], &bed.disks[ct.j]);
        let s = a.r + b.r;
        listed.insert((ct.i.min(ct.j), ct.i.max(ct.j)));
        let geom = s - (b.x - a.x).hypot(b.y - a.y);
        if (ct.overlap - geom).abs() > len_tol(s) {
            v.push(format!(
                "contact {c} ({}, {}): listed overlap {:e} but geometry gives {:e}",
                ct.i, ct.j, ct.overlap, geom
            ));
        }
        check_law(
            &mut v,
            bed.model,
            mat,
            &format!("contact {c} ({}, {})", ct.i, ct.j),
            geom,
            ct.force,
            ct.tangential,
            s,
            round_off,
        );
        if frictionless && ct.tangential != 0.0 {
            v.push(format!(
                "contact {c}: frictional force {:e} in a frictionless model",
                ct.tangential
            ));
        }
    }
    let mut listed_walls = std::collections::HashSet::new();
    for (c, ct) in bed.wall_contacts.iter().enumerate() {
        let d = &bed.disks[ct.i];
        listed_walls.insert((ct.i, ct.wall));
        let geom = bed.container.wall_overlap(ct.wall, d.x, d.y, d.r);
        if (ct.overlap - geom).abs() > len_tol(d.r) {
            v.push(format!(
                "wall contact {c} (disk {}, {}): listed overlap {:e} but geometry gives {:e}",
                ct.i,
                ct.wall.name(),
                ct.overlap,
                geom
            ));
        }
        check_law(
            &mut v,
            bed.model,
            mat,
            &format!("wall contact {c} (disk {}, {})", ct.i, ct.wall.name()),
            geom,
            ct.force,
            ct.tangential,
            d.r,
            round_off,
        );
        if frictionless && ct.tangential != 0.0 {
            v.push(format!(
                "wall contact {c}: frictional force {:e} in a frictionless model",
                ct.tangential
            ));
        }
    }
    // Unlisted overlaps and containment. Stage-1 beds are tangent to 1e-9 of the radii.
    let allowed = |s: f64| if relaxed { len_tol(s) } else { 1e-8 * s };
    if n > 0 {
        let grid = Grid::from_points(
            bed.container.width,
            2.0 * bed.rmax(),
            bed.disks.iter().map(|d| [d.x, d.y]),
        );
        for (k, d) in bed.disks.iter().enumerate() {
            grid.for_each_near(d.x, d.y, |j| {
                if j < k {
                    let o = &bed.disks[j];
                    let s = d.r + o.r;
                    let ov = s - (d.x - o.x).hypot(d.y - o.y);
                    if ov > allowed(s) && !listed.contains(&(j, k)) {
                        if bed.model == Model::Bonded {
                            // Eq. (1) has no force between pairs it did not bond:
                            // they pass through each other, which the model allows.
                            passed_through += 1;
                        } else {
                            v.push(format!(
                                "disks {j} and {k} overlap by {ov:e} m but no contact is listed"
                            ));
                        }
                    }
                }
            });
            for wall in Wall::ALL {
                let ov = bed.container.wall_overlap(wall, d.x, d.y, d.r);
                if ov > allowed(d.r) && !listed_walls.contains(&(k, wall)) {
                    v.push(format!(
                        "disk {k} crosses the {} wall by {ov:e} m but no wall contact is listed",
                        wall.name()
                    ));
                }
            }
        }
    }
    let phi = crate::metrics::packing_fraction(bed);
    match (phi, bed.metrics.packing_fraction) {
        (Some(a), Some(b)) if (a - b).abs() > 1e-9 => {
            v.push(format!("packing fraction is {a} but the file says {b}"))
        }
        (None, Some(b)) => v.push(format!(
            "the file gives packing fraction {b} but the window is empty"
        )),
        _ => {}
    }
    VerifyReport {
        n_disks: n,
        max_residual,
        packing_fraction: phi,
        violations: v,
        passed_through,
    }
}

/// Round-off (m) of a length recomputed from the bed's absolute
/// coordinates: each is known to half an ulp, and a centre distance or a
/// wall gap combines a few. On the default 1e5-disk bed (14 cm) an ulp is
/// 2.8e-17 m, against the 4e-17 m of `1e-12 r` for the smallest disks.
pub(crate) fn coordinate_round_off(bed: &Bed) -> f64 {
    let extent = bed.disks.iter().fold(bed.container.width, |m, d| {
        m.max(d.x.abs() + d.r).max(d.y.abs() + d.r)
    });
    8.0 * f64::EPSILON * extent
}

/// Tolerance of a listed overlap against the geometry, for a contact of
/// length scale `scale` (the radii's sum, or the radius at a wall).
pub(crate) fn length_tolerance(scale: f64, round_off: f64) -> f64 {
    1e-12 * scale + round_off
}

/// Tolerance of `f_n = k_n overlap`: the force known to the rounding of
/// the overlap, plus 1e-6 relative.
pub(crate) fn force_tolerance(k_n: f64, f_n: f64, scale: f64, round_off: f64) -> f64 {
    k_n * length_tolerance(scale, round_off) + 1e-6 * f_n.abs()
}

/// The force law of the model at one contact: `f_n = k_n overlap` (compressed
/// soft contacts; bonded: two-sided), `f_n >= 0`, `|f_t| <= mu f_n`.
#[allow(clippy::too_many_arguments)]
fn check_law(
    v: &mut Vec<String>,
    model: Model,
    mat: &crate::bed::Material,
    what: &str,
    overlap: f64,
    f_n: f64,
    f_t: f64,
    scale: f64,
    round_off: f64,
) {
    let f_tol = force_tolerance(mat.k_n, f_n, scale, round_off);
    match model {
        Model::None => {
            if f_n != 0.0 || f_t != 0.0 {
                v.push(format!("{what}: a stage-1 bed lists a force"));
            }
        }
        Model::Frictional | Model::Contact => {
            if f_n < 0.0 {
                v.push(format!("{what}: normal force {f_n:e} < 0 (tension)"));
            }
            let expected = mat.k_n * overlap.max(0.0);
            if (f_n - expected).abs() > f_tol {
                v.push(format!(
                    "{what}: force {f_n:e} but k_n * overlap = {expected:e}"
                ));
            }
        }
        Model::Bonded => {
            if (f_n - mat.k_n * overlap).abs() > f_tol && !(overlap < 0.0 && f_n == 0.0) {
                v.push(format!(
                    "{what}: force {f_n:e} but k * overlap = {:e}",
                    mat.k_n * overlap
                ));
            }
        }
        Model::Rigid => {
            if f_n < 0.0 {
                v.push(format!("{what}: normal force {f_n:e} < 0 (tension)"));
            }
        }
    }
    if model == Model::Frictional
        && f_t.abs() > mat.mu * f_n.max(0.0) * (1.0 + 1e-9) + 1e-12 * f_tol
    {
        v.push(format!(
            "{what}: friction {f_t:e} outside the cone mu f_n = {:e}",
            mat.mu * f_n
        ));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bed::{Disk, Material, Provenance, SCHEMA, Support};
    use crate::container::Container;

    /// Overlaps recomputed from the coordinates of fine disks in a wide bed
    /// (r = 4 um, 45 cm from the wall) differ from the exact ones by more
    /// than `1e-12` of the radii's sum, and by less than the tolerance with
    /// the coordinates' round-off.
    #[test]
    fn the_length_tolerance_covers_the_round_off_of_wide_beds() {
        let (r, overlap) = (4e-6, 3e-11);
        let disk = |x: f64| Disk {
            x,
            y: 0.3,
            r,
            m: 1.0,
            supports: [Support::Wall(Wall::Bottom); 2],
            theta: None,
        };
        let bed = Bed {
            schema: SCHEMA.into(),
            provenance: Provenance::default(),
            container: Container { width: 0.5 },
            material: Material::default(),
            model: Model::None,
            disks: vec![disk(0.45), disk(0.45 + 2.0 * r - overlap)],
            contacts: vec![],
            wall_contacts: vec![],
            metrics: Default::default(),
        };
        let tol = length_tolerance(2.0 * r, coordinate_round_off(&bed));
        let worst = (0..2000)
            .map(|k| {
                let overlap = overlap * (1.0 + 1e-4 * k as f64);
                let (xa, xb) = (0.45, 0.45 + (2.0 * r - overlap));
                let geom = 2.0 * r - (xb - xa).hypot(0.0);
                (geom - overlap).abs()
            })
            .fold(0.0f64, f64::max);
        assert!(
            worst > 1e-12 * 2.0 * r,
            "round-off {worst:e} of the overlap"
        );
        assert!(worst <= 0.5 * tol, "round-off {worst:e} against {tol:e}");
    }
}
