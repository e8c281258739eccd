//! The contact network of one linearisation and its balance operator `B`.
//!
//! Units are scaled (see the module doc of `frictional`): forces by the mean
//! weight `W`, lengths by `L = W / k_n`, torque rows divided by the disk's
//! radius. In these units `B` is dimensionless and the rotation multiplier
//! of a disk is `R theta / L`.

use std::collections::HashSet;

use crate::balance::contact_frame;
use crate::bed::Bed;
use crate::container::{Container, Wall};
use crate::grid::Grid;

/// What a contact joins its disk `i` to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) enum Other {
    /// A later disk `j` (normal from `i` to `j`).
    Disk(usize),
    /// A wall (normal from the disk into the wall).
    Wall(Wall),
}

/// One contact of the network: a stage-1 support or a potential contact
/// (a near pair that the displacement could close).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Link {
    /// The disk (for a disk pair, the one with the smaller index).
    pub i: usize,
    /// The other body.
    pub other: Other,
    /// Not a stage-1 support: only listed in the output if it carries load.
    pub potential: bool,
}

/// Stage-1 supports, then the near pairs and near walls with a gap below
/// `gap_factor * min radius`, found with the cell grid (never all pairs).
pub(crate) fn links(bed: &Bed, gap_factor: f64) -> Vec<Link> {
    let (pairs, walls) = bed.support_contacts();
    let mut out: Vec<Link> = pairs
        .iter()
        .map(|&(i, j)| Link {
            i: i.min(j),
            other: Other::Disk(i.max(j)),
            potential: false,
        })
        .collect();
    out.extend(walls.iter().map(|&(i, w)| Link {
        i,
        other: Other::Wall(w),
        potential: false,
    }));
    let pair_set: HashSet<(usize, usize)> = out
        .iter()
        .filter_map(|l| match l.other {
            Other::Disk(j) => Some((l.i, j)),
            Other::Wall(_) => None,
        })
        .collect();
    let wall_set: HashSet<(usize, Wall)> = walls.iter().copied().collect();
    let zero = vec![[0.0; 2]; bed.disks.len()];
    out.extend(near_links(bed, &zero, gap_factor, &pair_set, &wall_set));
    out
}

/// Pairs and walls not in the given sets whose gap at displacement `u` is
/// below `gap_factor * min radius` (a negative factor finds only overlaps
/// deeper than that).
pub(crate) fn near_links(
    bed: &Bed,
    u: &[[f64; 2]],
    gap_factor: f64,
    pair_set: &HashSet<(usize, usize)>,
    wall_set: &HashSet<(usize, Wall)>,
) -> Vec<Link> {
    let rmax = bed.rmax();
    let mut out = Vec::new();
    if bed.disks.is_empty() {
        return out;
    }
    let reach = 2.0 * rmax * (1.0 + gap_factor.max(0.0)) * 1.0001;
    let grid = Grid::from_points(
        bed.container.width,
        reach,
        bed.disks
            .iter()
            .zip(u)
            .map(|(d, u)| [d.x + u[0], (d.y + u[1]).max(0.0)]),
    );
    let width = bed.container.width;
    for (k, d) in bed.disks.iter().enumerate() {
        let (xk, yk) = (d.x + u[k][0], d.y + u[k][1]);
        grid.for_each_near(xk, yk.max(0.0), |m| {
            if m >= k || pair_set.contains(&(m, k)) {
                return;
            }
            let e = &bed.disks[m];
            let dx = (e.x - d.x) + (u[m][0] - u[k][0]);
            let dy = (e.y - d.y) + (u[m][1] - u[k][1]);
            let gap = dx.hypot(dy) - d.r - e.r;
            if gap < gap_factor * d.r.min(e.r) {
                out.push(Link {
                    i: m,
                    other: Other::Disk(k),
                    potential: true,
                });
            }
        });
        let wall_gap = [
            (Wall::Left, xk - d.r),
            (Wall::Right, width - xk - d.r),
            (Wall::Bottom, yk - d.r),
        ];
        for (w, gap) in wall_gap {
            if gap < gap_factor * d.r && !wall_set.contains(&(k, w)) {
                out.push(Link {
                    i: k,
                    other: Other::Wall(w),
                    potential: true,
                });
            }
        }
    }
    out
}

/// Geometry of every link at one configuration.
#[derive(Debug, Clone)]
pub(crate) struct Geometry {
    /// Unit normal per link (from `i` to `j`, or from the disk into the wall).
    pub normal: Vec<[f64; 2]>,
    /// Overlap per link (m): `R_i + R_j - d`, or `r - distance to the wall`.
    pub overlap: Vec<f64>,
}

/// Normals and overlaps at the stage-1 positions plus `u`. The overlaps
/// take their differences from stage-1 coordinates and displacements
/// separately, so they (~1e-5 r) do not drown in the round-off of absolute
/// coordinates. The normals are those of the written positions
/// ([`contact_frame`] of `x + u`), bit for bit, so forces balanced here are
/// balanced in the bed file (the two normals differ by an ulp of the
/// coordinates over the centre distance: on the default 1e5-disk bed,
/// 14 cm wide, ~2e-13 for the finest disks, against a residual tolerance
/// of 1e-9 m g where a contact carries ~1000 weights).
pub(crate) fn geometry(bed: &Bed, links: &[Link], u: &[[f64; 2]]) -> Geometry {
    let mut normal = Vec::with_capacity(links.len());
    let mut overlap = Vec::with_capacity(links.len());
    for l in links {
        let a = &bed.disks[l.i];
        match l.other {
            Other::Disk(j) => {
                let b = &bed.disks[j];
                let dx = (b.x - a.x) + (u[j][0] - u[l.i][0]);
                let dy = (b.y - a.y) + (u[j][1] - u[l.i][1]);
                let (n, _, _) = contact_frame(
                    a.x + u[l.i][0],
                    a.y + u[l.i][1],
                    b.x + u[j][0],
                    b.y + u[j][1],
                );
                normal.push(n);
                overlap.push(a.r + b.r - dx.hypot(dy));
            }
            Other::Wall(w) => {
                normal.push(Container::wall_normal(w));
                let (x, y) = (a.x + u[l.i][0], a.y + u[l.i][1]);
                let ov = match w {
                    Wall::Left => a.r - x,
                    Wall::Right => a.r - (bed.container.width - x),
                    Wall::Bottom => a.r - y,
                };
                overlap.push(ov);
            }
        }
    }
    Geometry { normal, overlap }
}

/// Centre distance (m) of each disk pair at `geom`, `R_i + R_j - overlap`
/// (walls: 0, unused).
pub(crate) fn centre_distances(bed: &Bed, links: &[Link], geom: &Geometry) -> Vec<f64> {
    links
        .iter()
        .zip(&geom.overlap)
        .map(|(l, ov)| match l.other {
            Other::Disk(j) => bed.disks[l.i].r + bed.disks[j].r - ov,
            Other::Wall(_) => 0.0,
        })
        .collect()
}

/// The balance operator at one configuration: `B f` is the net contact load
/// on every disk (rows `Fx, Fy, T / R` per disk), `B^T delta` the change of
/// `-overlap` and the tangential slip per contact.
#[derive(Debug, Clone)]
pub(crate) struct Operator {
    /// Number of disks (3 rows each).
    pub n_disks: usize,
    /// First disk of each link.
    pub i: Vec<usize>,
    /// Second disk of each link (`usize::MAX` for a wall).
    pub j: Vec<usize>,
    /// Unit normal per link.
    pub normal: Vec<[f64; 2]>,
}

/// Marker for "no second disk".
pub(crate) const WALL: usize = usize::MAX;

impl Operator {
    /// The operator of `links` with the normals of `geom`.
    pub fn new(n_disks: usize, links: &[Link], geom: &Geometry) -> Self {
        let i = links.iter().map(|l| l.i).collect();
        let j = links
            .iter()
            .map(|l| match l.other {
                Other::Disk(j) => j,
                Other::Wall(_) => WALL,
            })
            .collect();
        Operator {
            n_disks,
            i,
            j,
            normal: geom.normal.clone(),
        }
    }

    /// Number of contacts (2 force components each).
    pub fn n_contacts(&self) -> usize {
        self.i.len()
    }

    /// Columns of contact `c` on its first disk: `(b_n, b_t)` as 3-vectors.
    /// On the second disk `b_n` and the force part of `b_t` change sign; the
    /// torque part of `b_t` is `+1` on both (the lever arm is each disk's radius).
    #[inline]
    pub fn columns(&self, c: usize) -> ([f64; 3], [f64; 3]) {
        let n = self.normal[c];
        ([-n[0], -n[1], 0.0], [-n[1], n[0], 1.0])
    }

    /// `out = B f` (3 rows per disk), `f = (f_n, f_t)` per contact.
    pub fn apply(&self, f: &[f64], out: &mut [f64]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        for c in 0..self.n_contacts() {
            let (bn, bt) = self.columns(c);
            let (fn_, ft) = (f[2 * c], f[2 * c + 1]);
            let i = 3 * self.i[c];
            for r in 0..3 {
                out[i + r] += bn[r] * fn_ + bt[r] * ft;
            }
            if self.j[c] != WALL {
                let j = 3 * self.j[c];
                out[j] -= bn[0] * fn_ + bt[0] * ft;
                out[j + 1] -= bn[1] * fn_ + bt[1] * ft;
                out[j + 2] += ft;
            }
        }
    }

    /// `out = B^T delta` (2 entries per contact).
    pub fn apply_t(&self, delta: &[f64], out: &mut [f64]) {
        for c in 0..self.n_contacts() {
            let (bn, bt) = self.columns(c);
            let i = 3 * self.i[c];
            let mut sn = bn[0] * delta[i] + bn[1] * delta[i + 1];
            let mut st = bt[0] * delta[i] + bt[1] * delta[i + 1] + delta[i + 2];
            if self.j[c] != WALL {
                let j = 3 * self.j[c];
                sn -= bn[0] * delta[j] + bn[1] * delta[j + 1];
                st += -bt[0] * delta[j] - bt[1] * delta[j + 1] + delta[j + 2];
            }
            out[2 * c] = sn;
            out[2 * c + 1] = st;
        }
    }

    /// Degrees of freedom of contact `c` and its columns `b_n`, `b_t` on them
    /// (3 entries for a wall, 6 for a pair).
    pub fn local(&self, c: usize) -> (usize, [usize; 6], [f64; 6], [f64; 6]) {
        let (bn, bt) = self.columns(c);
        let i = 3 * self.i[c];
        if self.j[c] == WALL {
            (
                3,
                [i, i + 1, i + 2, 0, 0, 0],
                [bn[0], bn[1], bn[2], 0.0, 0.0, 0.0],
                [bt[0], bt[1], bt[2], 0.0, 0.0, 0.0],
            )
        } else {
            let j = 3 * self.j[c];
            (
                6,
                [i, i + 1, i + 2, j, j + 1, j + 2],
                [bn[0], bn[1], 0.0, -bn[0], -bn[1], 0.0],
                [bt[0], bt[1], 1.0, -bt[0], -bt[1], 1.0],
            )
        }
    }
}
