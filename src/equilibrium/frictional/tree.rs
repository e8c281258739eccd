//! Positions from overlaps. Stage 1 placed every disk on two supports
//! (earlier disks or walls) and those are all its contacts, so the two
//! overlaps of a disk's supports fix its position relative to them: in
//! placement order each disk is the intersection of two circles (or a
//! circle and a wall line, or a corner), found by a 2 x 2 Newton solve in
//! displacements (overlaps are ~1e-5 r; absolute coordinates would drown
//! them). O(N), exact to round-off: `f_n = k_n overlap` holds by
//! construction, whatever the forces.

use super::network::{Link, Other};
use crate::bed::{Bed, Support};
use crate::container::Wall;

/// One support of a disk: the link that carries it and what it is.
#[derive(Debug, Clone, Copy)]
struct Held {
    link: usize,
    on: Support,
}

/// The two supports of every disk, as links.
pub(crate) struct SupportTree {
    held: Vec<[Held; 2]>,
}

impl SupportTree {
    /// `None` when some disk's supports do not fix its position (both on one
    /// wall, parallel walls, a support later than the disk, or a support
    /// missing from the links).
    pub fn new(bed: &Bed, links: &[Link]) -> Option<Self> {
        use std::collections::HashMap;
        let mut index: HashMap<(usize, Other), usize> = HashMap::with_capacity(links.len());
        for (c, l) in links.iter().enumerate() {
            if !l.potential {
                index.insert((l.i, l.other), c);
            }
        }
        let mut held = Vec::with_capacity(bed.disks.len());
        for (k, d) in bed.disks.iter().enumerate() {
            let mut pair = [Held {
                link: 0,
                on: Support::Wall(Wall::Bottom),
            }; 2];
            for (slot, s) in pair.iter_mut().zip(d.supports) {
                let key = match s {
                    Support::Disk(j) if j < k => (j, Other::Disk(k)),
                    Support::Disk(_) => return None,
                    Support::Wall(w) => (k, Other::Wall(w)),
                };
                *slot = Held {
                    link: *index.get(&key)?,
                    on: s,
                };
            }
            let walls = |s: Support| match s {
                Support::Wall(Wall::Bottom) => 1,
                Support::Wall(_) => 2,
                Support::Disk(_) => 0,
            };
            let (a, b) = (walls(pair[0].on), walls(pair[1].on));
            if a != 0 && a == b {
                // One wall twice, or the two side walls: no unique point.
                return None;
            }
            held.push(pair);
        }
        Some(SupportTree { held })
    }

    /// Displacements `u` (from the stage-1 positions) at which every support
    /// link `c` overlaps by `overlap[c]` (m). `Err(k)`: disk `k` cannot be
    /// placed (its circles do not meet).
    pub fn place(&self, bed: &Bed, overlap: &[f64], u: &mut [[f64; 2]]) -> Result<(), usize> {
        let width = bed.container.width;
        for (k, pair) in self.held.iter().enumerate() {
            let d = &bed.disks[k];
            // Each support gives phi(u) = 0 with gradient grad(u).
            let phi = |s: &Held, v: [f64; 2]| -> (f64, [f64; 2]) {
                let o = overlap[s.link];
                match s.on {
                    Support::Disk(j) => {
                        let e = &bed.disks[j];
                        let d0 = [d.x - e.x, d.y - e.y];
                        let du = [v[0] - u[j][0], v[1] - u[j][1]];
                        let rr = d.r + e.r;
                        let n0 = d0[0].hypot(d0[1]);
                        // |d0 + du|^2 - (R - o)^2, without cancellation.
                        let value = 2.0 * (d0[0] * du[0] + d0[1] * du[1])
                            + du[0] * du[0]
                            + du[1] * du[1]
                            + (n0 - rr) * (n0 + rr)
                            + o * (2.0 * rr - o);
                        (value, [2.0 * (d0[0] + du[0]), 2.0 * (d0[1] + du[1])])
                    }
                    Support::Wall(Wall::Left) => (v[0] - ((d.r - d.x) - o), [1.0, 0.0]),
                    Support::Wall(Wall::Right) => (v[0] - ((width - d.r - d.x) + o), [1.0, 0.0]),
                    Support::Wall(Wall::Bottom) => (v[1] - ((d.r - d.y) - o), [0.0, 1.0]),
                }
            };
            // Start from the supports' mean displacement (the disk rides on them).
            let mut v = [0.0f64; 2];
            let mut count = 0.0;
            for s in pair {
                if let Support::Disk(j) = s.on {
                    v[0] += u[j][0];
                    v[1] += u[j][1];
                    count += 1.0;
                }
            }
            if count > 0.0 {
                v = [v[0] / count, v[1] / count];
            }
            let scale = d.r * d.r;
            let mut ok = false;
            for _ in 0..50 {
                let (p0, g0) = phi(&pair[0], v);
                let (p1, g1) = phi(&pair[1], v);
                let det = g0[0] * g1[1] - g0[1] * g1[0];
                if det.abs() <= 1e-12 * g0[0].hypot(g0[1]) * g1[0].hypot(g1[1]) {
                    return Err(k);
                }
                let dx = (p0 * g1[1] - p1 * g0[1]) / det;
                let dy = (g0[0] * p1 - g1[0] * p0) / det;
                v[0] -= dx;
                v[1] -= dy;
                // Round-off bounds the last corrections near 1e-15 r; 1e-12 r
                // is 1e-7 of a typical overlap.
                let size = dx.abs().max(dy.abs());
                if size <= 1e-12 * d.r && p0.abs().max(p1.abs()) <= 1e-3 * scale {
                    ok = true;
                    break;
                }
            }
            if !ok || !v[0].is_finite() || !v[1].is_finite() {
                return Err(k);
            }
            u[k] = v;
        }
        Ok(())
    }
}
