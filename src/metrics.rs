//! Measures of a bed: packing fraction and porosity in the interior window,
//! surface height, coordination, overlap and force statistics. Pure functions
//! of the bed's disks and contacts.

use crate::bed::{Bed, Contact, Metrics, WallContact};
use crate::container::{Container, Wall};
use crate::grid::DiskGrid;

/// Mean surface height `h`: the mean over `floor(W / dmax)` equal columns of
/// the highest disk top `y + r` among disks centred in the column (0 for an
/// empty column).
pub fn surface_height(bed: &Bed) -> f64 {
    let dmax = 2.0 * bed.rmax();
    if bed.disks.is_empty() || dmax <= 0.0 {
        return 0.0;
    }
    let w = bed.container.width;
    let cols = ((w / dmax).floor() as usize).max(1);
    let cw = w / cols as f64;
    let mut top = vec![0.0f64; cols];
    for d in &bed.disks {
        let c = ((d.x / cw).max(0.0) as usize).min(cols - 1);
        top[c] = top[c].max(d.y + d.r);
    }
    top.iter().sum::<f64>() / cols as f64
}

/// The interior window `[2 dmax, W - 2 dmax] x [2 dmax, h - 2 dmax]`, or `None` if empty.
pub fn interior_window(bed: &Bed) -> Option<[f64; 4]> {
    let dmax = 2.0 * bed.rmax();
    let h = surface_height(bed);
    let (x0, x1, y0, y1) = (
        2.0 * dmax,
        bed.container.width - 2.0 * dmax,
        2.0 * dmax,
        h - 2.0 * dmax,
    );
    (x1 > x0 && y1 > y0).then_some([x0, x1, y0, y1])
}

/// Signed area of the intersection of the circle of radius `r` at the origin
/// with the triangle `(0, a, b)`.
fn circle_triangle_area(a: [f64; 2], b: [f64; 2], r: f64) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let (qa, qb, qc) = (
        d[0] * d[0] + d[1] * d[1],
        2.0 * (a[0] * d[0] + a[1] * d[1]),
        a[0] * a[0] + a[1] * a[1] - r * r,
    );
    let mut ts = [0.0, 1.0, 1.0, 1.0];
    let mut n = 1;
    let disc = qb * qb - 4.0 * qa * qc;
    if qa > 0.0 && disc > 0.0 {
        let s = disc.sqrt();
        for t in [(-qb - s) / (2.0 * qa), (-qb + s) / (2.0 * qa)] {
            if t > 0.0 && t < 1.0 {
                ts[n] = t;
                n += 1;
            }
        }
    }
    ts[n] = 1.0;
    let at = |t: f64| [a[0] + t * d[0], a[1] + t * d[1]];
    let mut area = 0.0;
    for k in 0..n {
        let (p, q) = (at(ts[k]), at(ts[k + 1]));
        let cross = p[0] * q[1] - p[1] * q[0];
        let mid = at(0.5 * (ts[k] + ts[k + 1]));
        if mid[0] * mid[0] + mid[1] * mid[1] <= r * r {
            area += 0.5 * cross;
        } else {
            area += 0.5 * r * r * cross.atan2(p[0] * q[0] + p[1] * q[1]);
        }
    }
    area
}

/// Exact area of a disk `(x, y, r)` inside the rectangle `[x0, x1] x [y0, y1]`.
pub fn disk_rect_area(x: f64, y: f64, r: f64, [x0, x1, y0, y1]: [f64; 4]) -> f64 {
    if x - r >= x0 && x + r <= x1 && y - r >= y0 && y + r <= y1 {
        return std::f64::consts::PI * r * r;
    }
    if x + r <= x0 || x - r >= x1 || y + r <= y0 || y - r >= y1 {
        return 0.0;
    }
    let corners = [
        [x0 - x, y0 - y],
        [x1 - x, y0 - y],
        [x1 - x, y1 - y],
        [x0 - x, y1 - y],
    ];
    (0..4)
        .map(|k| circle_triangle_area(corners[k], corners[(k + 1) % 4], r))
        .sum::<f64>()
        .abs()
}

/// Area of the circular segment of half-angle `theta` of a circle of radius `r`,
/// with a series for small angles (where `2 theta - sin 2 theta` cancels).
fn segment_area(r: f64, theta: f64) -> f64 {
    let u = 2.0 * theta;
    let f = if u < 1e-2 {
        u.powi(3) / 6.0 - u.powi(5) / 120.0 + u.powi(7) / 5040.0
    } else {
        u - u.sin()
    };
    0.5 * r * r * f
}

/// Area of the lens of two disks with radii `ri`, `rj` whose centres are `d`
/// apart (0 if they do not overlap), stable for tiny overlaps.
pub fn lens_area(ri: f64, rj: f64, d: f64) -> f64 {
    let delta = ri + rj - d;
    if delta <= 0.0 {
        return 0.0;
    }
    if d <= (ri - rj).abs() {
        let r = ri.min(rj);
        return std::f64::consts::PI * r * r;
    }
    // Half chord a and the chord's distance x from centre i, without cancellation.
    let ri_minus_x = delta * (rj + d - ri) / (2.0 * d);
    let ri_plus_x = (ri + d - rj) * (ri + d + rj) / (2.0 * d);
    let a = (ri_minus_x * ri_plus_x).max(0.0).sqrt();
    let xi = ri - ri_minus_x;
    let xj = d - xi;
    segment_area(ri, a.atan2(xi)) + segment_area(rj, a.atan2(xj))
}

/// Packing fraction in the interior window: exact disk areas inside it, minus
/// the lens of each overlapping listed pair whose contact point (on the line
/// of centres, `R_i` from `i`) lies in the window. `None` if the window is empty.
pub fn packing_fraction(bed: &Bed) -> Option<f64> {
    let win = interior_window(bed)?;
    let [x0, x1, y0, y1] = win;
    let mut solid: f64 = bed
        .disks
        .iter()
        .map(|d| disk_rect_area(d.x, d.y, d.r, win))
        .sum();
    for c in &bed.contacts {
        let (a, b) = (&bed.disks[c.i], &bed.disks[c.j]);
        let (dx, dy) = (b.x - a.x, b.y - a.y);
        let d = dx.hypot(dy);
        if d >= a.r + b.r || d == 0.0 {
            continue;
        }
        let (px, py) = (a.x + a.r * dx / d, a.y + a.r * dy / d);
        if (x0..=x1).contains(&px) && (y0..=y1).contains(&py) {
            solid -= lens_area(a.r, b.r, d);
        }
    }
    Some(solid / ((x1 - x0) * (y1 - y0)))
}

/// Geometric contacts of a bed: every disk pair and disk-wall pair closer
/// than `rel_tol (ri + rj)` (gap) or overlapping, found with a grid. Forces 0.
pub fn touching(bed: &Bed, rel_tol: f64) -> (Vec<Contact>, Vec<WallContact>) {
    let mut contacts = Vec::new();
    let mut walls = Vec::new();
    if bed.disks.is_empty() {
        return (contacts, walls);
    }
    let grid = DiskGrid::from_disks(
        bed.container.width,
        2.0 * bed.rmax(),
        bed.disks.iter().map(|d| [d.x, d.y, d.r]),
    );
    grid.for_each_pair(|a, b| {
        let s = a.r + b.r;
        let (dx, dy) = (a.x - b.x, a.y - b.y);
        let lim = s * (1.0 + rel_tol);
        if dx * dx + dy * dy <= lim * lim {
            let (i, j) = if a.k < b.k { (a.k, b.k) } else { (b.k, a.k) };
            let overlap = s - (dx * dx + dy * dy).sqrt();
            contacts.push(Contact {
                i: i as usize,
                j: j as usize,
                overlap,
                force: 0.0,
                tangential: 0.0,
            });
        }
    });
    contacts.sort_unstable_by_key(|c| ((c.i as u64) << 32) | c.j as u64);
    for (k, d) in bed.disks.iter().enumerate() {
        for wall in Wall::ALL {
            let overlap = bed.container.wall_overlap(wall, d.x, d.y, d.r);
            if overlap >= -rel_tol * d.r {
                walls.push(WallContact {
                    i: k,
                    wall,
                    overlap,
                    force: 0.0,
                    tangential: 0.0,
                });
            }
        }
    }
    (contacts, walls)
}

/// Fills the geometric metrics of `bed` (packing fraction, porosity, height,
/// coordination, contact counts) and, for a relaxed bed, the overlap and force
/// statistics. Stage-2 fields already set (status, solver, residual...) are kept.
pub fn measure(bed: &Bed) -> Metrics {
    let mut m = bed.metrics.clone();
    let n = bed.disks.len();
    m.n_disks = n;
    m.packing_fraction = packing_fraction(bed);
    m.porosity = m.packing_fraction.map(|p| 1.0 - p);
    m.bed_height = surface_height(bed);
    m.n_contacts = bed.contacts.len();
    m.n_wall_contacts = bed.wall_contacts.len();
    m.coordination_number = if n == 0 {
        0.0
    } else {
        (2 * bed.contacts.len() + bed.wall_contacts.len()) as f64 / n as f64
    };
    if bed.model != crate::bed::Model::None {
        overlap_statistics(bed, &mut m);
    }
    m
}

/// Overlap over the smaller radius per contact, with its contact point height.
fn overlaps_over_r(bed: &Bed) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(bed.contacts.len() + bed.wall_contacts.len());
    for c in &bed.contacts {
        let (a, b) = (&bed.disks[c.i], &bed.disks[c.j]);
        let d = (b.x - a.x).hypot(b.y - a.y).max(f64::MIN_POSITIVE);
        out.push((c.overlap / a.r.min(b.r), a.y + a.r * (b.y - a.y) / d));
    }
    for c in &bed.wall_contacts {
        let d = &bed.disks[c.i];
        let n = Container::wall_normal(c.wall);
        out.push((c.overlap / d.r, d.y + d.r * n[1]));
    }
    out
}

fn overlap_statistics(bed: &Bed, m: &mut Metrics) {
    let ov = overlaps_over_r(bed);
    let pressed: Vec<_> = ov.iter().filter(|(o, _)| *o > 0.0).collect();
    m.max_overlap_over_r = Some(ov.iter().map(|(o, _)| *o).fold(0.0, f64::max));
    m.mean_overlap_over_r = Some(if pressed.is_empty() {
        0.0
    } else {
        pressed.iter().map(|(o, _)| *o).sum::<f64>() / pressed.len() as f64
    });
    let h = m.bed_height.max(f64::MIN_POSITIVE);
    let mut sum = [0.0; 10];
    let mut count = [0usize; 10];
    for (o, y) in &ov {
        let band = ((y / h * 10.0).max(0.0) as usize).min(9);
        sum[band] += o.max(0.0);
        count[band] += 1;
    }
    m.overlap_by_depth = Some(
        (0..10)
            .map(|b| {
                if count[b] > 0 {
                    sum[b] / count[b] as f64
                } else {
                    0.0
                }
            })
            .collect(),
    );
    let mu = bed.material.mu;
    let all = bed
        .contacts
        .iter()
        .map(|c| (c.force, c.tangential))
        .chain(bed.wall_contacts.iter().map(|c| (c.force, c.tangential)));
    let (mut loaded, mut at_limit, mut open, mut total) = (0usize, 0usize, 0usize, 0usize);
    for (f, t) in all {
        total += 1;
        if f > 0.0 {
            loaded += 1;
            if t.abs() >= mu * f * (1.0 - 1e-6) && t != 0.0 {
                at_limit += 1;
            }
        } else {
            open += 1;
        }
    }
    if bed.model == crate::bed::Model::Frictional {
        m.friction_limit_share = Some(if loaded > 0 {
            at_limit as f64 / loaded as f64
        } else {
            0.0
        });
    }
    m.open_share = Some(if total > 0 {
        open as f64 / total as f64
    } else {
        0.0
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn disk_rect_area_matches_halves_quarters_and_monte_carlo() {
        let win = [0.0, 10.0, 0.0, 10.0];
        assert!((disk_rect_area(5.0, 5.0, 1.0, win) - PI).abs() < 1e-14);
        assert!((disk_rect_area(0.0, 5.0, 1.0, win) - PI / 2.0).abs() < 1e-14);
        assert!((disk_rect_area(0.0, 0.0, 1.0, win) - PI / 4.0).abs() < 1e-14);
        assert_eq!(disk_rect_area(-2.0, 5.0, 1.0, win), 0.0);
        // A disk poking over a corner at an offset: compare with a fine quadrature.
        let (x, y, r) = (9.6, 0.3, 0.7);
        let n = 2000;
        let mut acc = 0.0;
        for i in 0..n {
            for j in 0..n {
                let px = x - r + (i as f64 + 0.5) * 2.0 * r / n as f64;
                let py = y - r + (j as f64 + 0.5) * 2.0 * r / n as f64;
                if (px - x).powi(2) + (py - y).powi(2) <= r * r
                    && (0.0..=10.0).contains(&px)
                    && (0.0..=10.0).contains(&py)
                {
                    acc += (2.0 * r / n as f64).powi(2);
                }
            }
        }
        assert!(
            (disk_rect_area(x, y, r, win) - acc).abs() < 2e-4,
            "{} vs {acc}",
            disk_rect_area(x, y, r, win)
        );
    }

    #[test]
    fn lens_area_is_stable_for_tiny_overlaps_and_exact_for_equal_disks() {
        // Equal disks: lens = 2 r^2 acos(d / 2r) - d/2 sqrt(4 r^2 - d^2).
        let (r, d) = (1.0f64, 1.2f64);
        let exact = 2.0 * r * r * (d / (2.0 * r)).acos() - d / 2.0 * (4.0 * r * r - d * d).sqrt();
        assert!((lens_area(r, r, d) - exact).abs() < 1e-14);
        // Tiny overlap delta: lens ~ (4/3) sqrt(2 r_eff) delta^1.5 ... check scaling 1.5.
        let a1 = lens_area(1.0, 0.5, 1.5 - 1e-6);
        let a2 = lens_area(1.0, 0.5, 1.5 - 4e-6);
        assert!(a1 > 0.0 && (a2 / a1 - 8.0).abs() < 1e-3, "{a1} {a2}");
        assert_eq!(lens_area(1.0, 1.0, 2.0), 0.0);
    }
}
