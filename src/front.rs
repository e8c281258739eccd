//! Stage 1: the gravity advancing front (Feng, Han & Owen 2003, with the
//! support and repose rules of the paper's Fig. 3).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Which pocket of the front is filled next.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Order {
    /// Lowest pocket first (priority queue keyed by the landing height of a reference radius).
    #[default]
    Lowest,
    /// The paper's "in turn": pockets one after another along the front; successive sweeps alternate direction (a one-way sweep builds a ramp).
    Sweep,
}

/// How the drawn sizes are ordered for placement (size-coherent structures).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Arrange {
    /// In the order drawn.
    #[default]
    Random,
    /// Sorted coarse to fine: the bed fines upward.
    GradedUp,
    /// Sorted fine to coarse: the bed coarsens upward.
    GradedDown,
    /// The order of a radius-list file.
    File,
    /// Alternating layers: the main size distribution and [`PackingSettings::laminae`]'s.
    Laminae,
}

/// Alternating layers of two size distributions (the paper's Fig. 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Laminae {
    /// Thickness of the layers drawn from the main distribution (m).
    pub thickness: f64,
    /// The other layers' size distribution.
    pub other: crate::sizes::SizeSettings,
    /// Thickness of the other layers (m).
    pub other_thickness: f64,
}

/// Stage-1 settings. Lengths in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PackingSettings {
    /// Number of disks (default 1000 unless `height` is set).
    pub n: Option<usize>,
    /// Container width; default a roughly square bed for `n` disks.
    pub width: Option<f64>,
    /// Stop once no disk fits below this height (m).
    pub height: Option<f64>,
    /// Pocket order.
    pub order: Order,
    /// Repose angle in degrees, in [0, 90]; 90 turns the repose rule off.
    pub repose_deg: f64,
    /// Size arrangement.
    pub arrange: Arrange,
    /// Layers for [`Arrange::Laminae`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub laminae: Option<Laminae>,
}

impl Default for PackingSettings {
    fn default() -> Self {
        PackingSettings {
            n: None,
            width: None,
            height: None,
            order: Order::Lowest,
            repose_deg: 30.0,
            arrange: Arrange::Random,
            laminae: None,
        }
    }
}

/// Default number of disks: the paper's Table 1 bed.
pub const DEFAULT_N: usize = 1000;

impl PackingSettings {
    /// Checks ranges that do not depend on the sizes.
    pub fn validate(&self) -> Result<()> {
        if self.n == Some(0) {
            return Err(Error::setting("--n", "must be >= 1"));
        }
        if let Some(w) = self.width {
            crate::bed::positive("--width", w)?;
        }
        if let Some(h) = self.height {
            crate::bed::positive("--height", h)?;
        }
        if self.arrange == Arrange::Laminae {
            let l = self.laminae.as_ref().ok_or_else(|| Error::setting("--laminae", "--arrange laminae needs --laminae THICK,OTHER_THICK and the other layers' sizes"))?;
            crate::bed::positive("--laminae", l.thickness)?;
            crate::bed::positive("--laminae", l.other_thickness)?;
            if self.width.is_none() {
                return Err(Error::setting(
                    "--width",
                    "--arrange laminae needs --width (layer thickness is measured across it)",
                ));
            }
        }
        if !(self.repose_deg.is_finite() && (0.0..=90.0).contains(&self.repose_deg)) {
            return Err(Error::setting(
                "--repose",
                format!("must lie in [0, 90] degrees, got {}", self.repose_deg),
            ));
        }
        Ok(())
    }
}

use crate::bed::Support;
use crate::container::Wall;
use crate::grid::{DiskSlotGrid, Grid};

/// Entity ids on the front: the three walls, then disk `k` as `k + FIRST_DISK`.
const LEFT: u32 = 0;
const BOTTOM: u32 = 1;
const RIGHT: u32 = 2;
const FIRST_DISK: u32 = 3;
const NONE: u32 = u32::MAX;

/// Relative tolerance of every contact and overlap test: `TOL (ri + rj)`.
pub const TOL: f64 = 1e-9;
/// A disk on a disk and a side wall must lean on the wall: its centre
/// nearer the wall than its disk support's centre by this fraction of its
/// radius. With the two centres on one vertical (equal radii at the wall,
/// common in bimodal beds) the wall carries nothing, and the support's
/// elastic settlement into the wall tilts the disk away from it (~1e-8 rad
/// measured, more under load). Leaning away, no forces hold it when mu < 1:
/// the wall's friction must balance the torque of the support's friction,
/// which must exceed the wall's push. These were the disks that fell in the
/// bernoulli beds stage 2 could not settle. 1e-3 r leans by ~5e-4 rad.
pub const WALL_LEAN: f64 = 1e-3;
/// Longest walk along the front when looking for the overlapped front entity.
const MAX_WALK: usize = 256;
/// Steps of that walk tried before the grid is asked whether anything overlaps.
/// The first step finds 99 % of the re-placements (1e6 disks); a second one
/// found 0.8 % more for two extra overlap tests on every accepted candidate.
const NEAR_WALK: usize = 1;
/// Most re-placements of one candidate before the attempt is aborted.
const MAX_REPLACE: usize = 64;
/// Most pockets one disk tries before the fallback placement is taken.
const MAX_ATTEMPTS: usize = 128;

/// Result of stage 1: centres, radii and supports, in placement order.
#[derive(Debug, Clone, PartialEq)]
pub struct Packing {
    /// Container width (m).
    pub width: f64,
    /// Centres (m).
    pub xy: Vec<[f64; 2]>,
    /// Radii (m).
    pub r: Vec<f64>,
    /// The two supports of each disk, left first.
    pub supports: Vec<[Support; 2]>,
    /// Disks that no pocket could hold under the gravity rules and were put
    /// at the lowest overlap-free candidate instead (should be 0; reported).
    pub fallbacks: usize,
    /// The final front between the side walls, left to right: disks, and the
    /// bottom while part of it is still uncovered.
    pub front: Vec<Support>,
    /// Disks put at the fallback (lowest overlap-free) position because no
    /// pocket could hold them under the gravity rules; counted in `fallbacks`.
    pub fallback: Vec<bool>,
    /// Disks resting in a valley of the front (supports steeper than repose,
    /// but no lower pocket to roll into).
    pub valley: Vec<bool>,
    /// Counters of what happened during placement (for diagnostics and tuning).
    pub stats: PackStats,
}

/// Counters of stage-1 events.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PackStats {
    /// Pockets tried.
    pub attempts: usize,
    /// Re-placements against an overlapped front entity.
    pub replacements: usize,
    /// Attempts aborted: overlap with a buried entity.
    pub buried: usize,
    /// Attempts aborted: no tangent position.
    pub no_tangent: usize,
    /// Roll steps taken.
    pub rolls: usize,
    /// Rolls stopped by a reversal of direction.
    pub reversals: usize,
    /// Rolls stopped because the next pocket was not lower.
    pub not_lower: usize,
    /// Disks that came to rest in a valley.
    pub valley_rests: usize,
}

/// A placement of one disk: centre and the two front entities it touches.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    x: f64,
    y: f64,
    left: u32,
    right: u32,
    /// Held in a local minimum of the front although its supports are steeper than repose.
    valley: bool,
    /// Put here by the fallback: no pocket holds it under the gravity rules.
    fallback: bool,
}

/// Why a candidate was not taken.
enum Verdict {
    Stable,
    /// Rolls toward the left (-1) or right (+1) neighbouring pocket: the
    /// support rule fails (`true`) or only the repose rule does (`false`).
    Roll(i8, bool),
}

/// Radius source: a fixed list (known `n`) or lazy draws (stop by height).
pub enum Radii<'a> {
    /// Radii in placement order.
    List(&'a [f64]),
    /// Draw the next radius; `None` means no more disks.
    Lazy(&'a mut dyn FnMut() -> Result<Option<f64>>),
}

/// Front state: a doubly linked list of entities over the container.
///
/// Positions and radii are indexed by entity id: the walls' entries come
/// first, at infinity with radius 0, so that they overlap nothing (the grid's
/// free slots hold the left wall's id) and are cut off when packing ends.
struct Front {
    width: f64,
    tan_repose: f64,
    xy: Vec<[f64; 2]>,
    r: Vec<f64>,
    /// The two supports of each disk as entity ids (8 bytes, not the 32 of `[Support; 2]`).
    supports: Vec<[u32; 2]>,
    next: Vec<u32>,
    prev: Vec<u32>,
    grid: DiskSlotGrid,
    rmax: f64,
    valley: Vec<bool>,
    fallback: Vec<bool>,
    stats: PackStats,
}

impl Front {
    fn new(width: f64, rmax: f64, cell: f64, repose_deg: f64, capacity: usize) -> Self {
        let mut f = Front {
            width,
            tan_repose: if repose_deg >= 90.0 {
                f64::INFINITY
            } else {
                repose_deg.to_radians().tan()
            },
            xy: Vec::with_capacity(capacity + FIRST_DISK as usize),
            r: Vec::with_capacity(capacity + FIRST_DISK as usize),
            supports: Vec::with_capacity(capacity),
            next: Vec::with_capacity(capacity + FIRST_DISK as usize),
            prev: Vec::with_capacity(capacity + FIRST_DISK as usize),
            grid: DiskSlotGrid::new(width, cell),
            rmax,
            valley: Vec::with_capacity(capacity),
            fallback: Vec::with_capacity(capacity),
            stats: PackStats::default(),
        };
        for _ in 0..FIRST_DISK {
            f.xy.push([f64::INFINITY; 2]);
            f.r.push(0.0);
            f.next.push(NONE);
            f.prev.push(NONE);
        }
        f.next[LEFT as usize] = BOTTOM;
        f.prev[BOTTOM as usize] = LEFT;
        f.next[BOTTOM as usize] = RIGHT;
        f.prev[RIGHT as usize] = BOTTOM;
        f
    }

    /// Index of entity `e` into `xy` and `r` if it is a disk.
    #[inline]
    fn disk(e: u32) -> Option<usize> {
        (e >= FIRST_DISK).then_some(e as usize)
    }

    /// Number of disks placed.
    #[inline]
    fn len(&self) -> usize {
        self.xy.len() - FIRST_DISK as usize
    }

    #[inline]
    fn on_front(&self, e: u32) -> bool {
        e == LEFT || self.prev[e as usize] != NONE
    }

    /// Centre tangent to the entities `a` (left) and `b` (right) on the outer
    /// side of the front, closed form. `None` when no such centre exists.
    #[inline]
    fn tangent(&self, a: u32, b: u32, r: f64) -> Option<(f64, f64)> {
        // Two disks is the case of nearly every call: inlined, apart from the walls.
        if a >= FIRST_DISK && b >= FIRST_DISK {
            self.disk_tangent(a as usize, b as usize, r)
        } else {
            self.wall_tangent(a, b, r)
        }
    }

    /// [`Front::tangent`] of disks `i` (left) and `j` (right).
    #[inline(always)]
    fn disk_tangent(&self, i: usize, j: usize, r: f64) -> Option<(f64, f64)> {
        let pair = self.disk_pair(i, j, r);
        if pair.apart() {
            return None;
        }
        Some(pair.centre())
    }

    #[inline(always)]
    fn disk_pair(&self, i: usize, j: usize, r: f64) -> DiskPair {
        let ([xa, ya], [xb, yb]) = (self.xy[i], self.xy[j]);
        let (dx, dy) = (xb - xa, yb - ya);
        let d2 = dx * dx + dy * dy;
        DiskPair {
            xa,
            ya,
            dx,
            dy,
            d2,
            d: d2.sqrt(),
            ra: self.r[i] + r,
            rb: self.r[j] + r,
        }
    }

    /// [`Front::tangent`] when `a` or `b` is a wall.
    #[inline(never)]
    fn wall_tangent(&self, a: u32, b: u32, r: f64) -> Option<(f64, f64)> {
        let w = self.width;
        match (Self::disk(a), Self::disk(b)) {
            (Some(i), Some(j)) => self.disk_tangent(i, j, r),
            (None, Some(j)) => {
                let ([xb, yb], rb) = (self.xy[j], self.r[j] + r);
                match a {
                    LEFT => {
                        let dx = r - xb;
                        let h2 = rb * rb - dx * dx;
                        (h2 >= 0.0).then(|| (r, yb + h2.sqrt()))
                    }
                    BOTTOM => {
                        let dy = r - yb;
                        let h2 = rb * rb - dy * dy;
                        (h2 >= 0.0).then(|| (xb - h2.sqrt(), r))
                    }
                    _ => None,
                }
            }
            (Some(i), None) => {
                let ([xa, ya], ra) = (self.xy[i], self.r[i] + r);
                match b {
                    RIGHT => {
                        let dx = (w - r) - xa;
                        let h2 = ra * ra - dx * dx;
                        (h2 >= 0.0).then(|| (w - r, ya + h2.sqrt()))
                    }
                    BOTTOM => {
                        let dy = r - ya;
                        let h2 = ra * ra - dy * dy;
                        (h2 >= 0.0).then(|| (xa + h2.sqrt(), r))
                    }
                    _ => None,
                }
            }
            (None, None) => match (a, b) {
                (LEFT, BOTTOM) => Some((r, r)),
                (BOTTOM, RIGHT) => Some((w - r, r)),
                _ => None,
            },
        }
    }

    /// Whether the disk `(x, y, r)` overlaps some entity other than the
    /// supports `a` and `b`. The grid scan stops at the first overlap.
    fn any_hit(&self, x: f64, y: f64, r: f64, a: u32, b: u32) -> bool {
        let tw = TOL * r;
        if (x - r < -tw && a != LEFT && b != LEFT)
            || (x + r > self.width + tw && a != RIGHT && b != RIGHT)
            || (y - r < -tw && a != BOTTOM && b != BOTTOM)
        {
            return true;
        }
        self.grid
            .any_overlap(x, y, r, r + self.rmax, 1.0 - TOL, [a, b])
    }

    /// Whether the disk `(x, y, r)` overlaps entity `e` (the same test as
    /// [`Front::any_hit`] applies to each entity).
    fn hits(&self, e: u32, x: f64, y: f64, r: f64) -> bool {
        let tw = TOL * r;
        match e {
            LEFT => x - r < -tw,
            RIGHT => x + r > self.width + tw,
            BOTTOM => y - r < -tw,
            _ => {
                let [cx, cy] = self.xy[e as usize];
                let lim = (self.r[e as usize] + r) * (1.0 - TOL);
                let (dx, dy) = (cx - x, cy - y);
                dx * dx + dy * dy < lim * lim
            }
        }
    }

    /// Places a disk of radius `r` in pocket `(a, b)`, re-placing it against
    /// the overlapped front entity nearest along the front until it overlaps
    /// nothing (Feng, Han & Owen). `None`: overlap with a buried entity, or no
    /// tangent position.
    fn resolve(&mut self, r: f64, mut a: u32, mut b: u32) -> Option<Candidate> {
        for _ in 0..MAX_REPLACE {
            let Some((x, y)) = self.tangent(a, b, r) else {
                self.stats.no_tangent += 1;
                return None;
            };
            let accept = Candidate {
                x,
                y,
                left: a,
                right: b,
                valley: false,
                fallback: false,
            };
            // Walk outward from the pocket, alternating sides, to the nearest
            // overlapped entity on the front. The overlapped entity is nearly
            // always a near neighbour, so the first steps are tried before the
            // grid: a hit there settles the walk without a grid scan. The grid
            // decides only whether anything overlaps at all.
            let (mut l, mut rr) = (a, b);
            let mut found = None;
            let mut overlapped = false;
            for step in 0..MAX_WALK {
                if step == NEAR_WALK {
                    if !self.any_hit(x, y, r, a, b) {
                        return Some(accept);
                    }
                    overlapped = true;
                }
                if l != NONE {
                    l = self.prev[l as usize];
                    if l != NONE && self.hits(l, x, y, r) {
                        found = Some((l, true));
                        break;
                    }
                }
                if rr != NONE {
                    rr = self.next[rr as usize];
                    if rr != NONE && self.hits(rr, x, y, r) {
                        found = Some((rr, false));
                        break;
                    }
                }
                if l == NONE && rr == NONE {
                    break;
                }
            }
            if found.is_none() && !overlapped && !self.any_hit(x, y, r, a, b) {
                return Some(accept);
            }
            self.stats.replacements += 1;
            let Some(found) = found else {
                self.stats.buried += 1;
                return None;
            };
            match found {
                (c, true) => a = c,
                (c, false) => b = c,
            }
        }
        None
    }

    /// Support rule, then repose rule, for a resolved candidate.
    fn verdict(&self, c: &Candidate, r: f64) -> Verdict {
        if c.left == BOTTOM || c.right == BOTTOM {
            return Verdict::Stable;
        }
        let tol = TOL * r;
        let xl = Self::disk(c.left).map_or(f64::NEG_INFINITY, |i| self.xy[i][0]);
        let xr = Self::disk(c.right).map_or(f64::INFINITY, |j| self.xy[j][0]);
        // Between two disks the boundary holds (a support right below); on
        // a side wall the disk must lean on the wall ([`WALL_LEAN`]).
        let (slack_l, slack_r) = match (c.left, c.right) {
            (_, RIGHT) => (-WALL_LEAN * r, tol),
            (LEFT, _) => (tol, -WALL_LEAN * r),
            _ => (tol, tol),
        };
        if c.x < xl - slack_l {
            return Verdict::Roll(-1, true);
        }
        if c.x > xr + slack_r {
            return Verdict::Roll(1, true);
        }
        if let (Some(i), Some(j)) = (Self::disk(c.left), Self::disk(c.right)) {
            let ([xa, ya], [xb, yb]) = (self.xy[i], self.xy[j]);
            let rise = (yb - ya).abs();
            if rise > self.tan_repose * (xb - xa) + TOL * (self.r[i] + self.r[j]) {
                return Verdict::Roll(if ya > yb { 1 } else { -1 }, false);
            }
        }
        Verdict::Stable
    }

    /// Tries pocket `(a, b)` for radius `r`, rolling down the front as the
    /// gravity rules demand. A disk that cannot roll lower (a reversal of
    /// direction, or the next pocket is not lower) rests where it is if its
    /// centre lies between its supports: it sits in a valley of the front.
    /// `Err` carries the last overlap-free candidate (for the fallback).
    fn attempt(&mut self, r: f64, a: u32, b: u32) -> Result<Candidate, Option<Candidate>> {
        self.stats.attempts += 1;
        let mut cur = self.resolve(r, a, b).ok_or(None)?;
        let mut dir = 0i8;
        let in_valley = |mut c: Candidate, support_fails: bool| {
            if support_fails {
                Err(Some(c))
            } else {
                c.valley = true;
                Ok(c)
            }
        };
        for _ in 0..self.len() + 3 {
            let (d, support_fails) = match self.verdict(&cur, r) {
                Verdict::Stable => return Ok(cur),
                Verdict::Roll(d, s) => (d, s),
            };
            if dir != 0 && d != dir {
                self.stats.reversals += 1;
                return in_valley(cur, support_fails);
            }
            dir = d;
            let (na, nb) = if d < 0 {
                (self.prev[cur.left as usize], cur.left)
            } else {
                (cur.right, self.next[cur.right as usize])
            };
            if na == NONE || nb == NONE {
                return in_valley(cur, support_fails);
            }
            self.stats.rolls += 1;
            match self.resolve(r, na, nb) {
                Some(n) if n.y < cur.y => cur = n,
                _ => {
                    self.stats.not_lower += 1;
                    return in_valley(cur, support_fails);
                }
            }
        }
        Err(Some(cur))
    }

    /// Adds the disk at candidate `c`, removing the front span it hides. Returns its entity id.
    fn commit(&mut self, c: &Candidate, r: f64) -> u32 {
        let e = self.xy.len() as u32;
        let mut s = self.next[c.left as usize];
        while s != c.right {
            let n = self.next[s as usize];
            self.prev[s as usize] = NONE;
            self.next[s as usize] = NONE;
            s = n;
        }
        self.next.push(c.right);
        self.prev.push(c.left);
        self.next[c.left as usize] = e;
        self.prev[c.right as usize] = e;
        self.xy.push([c.x, c.y]);
        self.r.push(r);
        self.supports.push([c.left, c.right]);
        self.valley.push(c.valley);
        self.fallback.push(c.fallback);
        self.stats.valley_rests += c.valley as usize;
        self.grid.insert(e, c.x, c.y, r);
        e
    }

    /// Priority of a pocket: landing height of the reference radius.
    fn key(&self, a: u32, b: u32, r_ref: f64) -> f64 {
        self.tangent(a, b, r_ref).map_or(f64::INFINITY, |(_, y)| y)
    }

    /// [`Front::key`] of the pockets `(a, e)` and `(e, b)` either side of disk `e`.
    fn keys_around(&self, a: u32, e: u32, b: u32, r_ref: f64) -> (f64, f64) {
        if a < FIRST_DISK || b < FIRST_DISK {
            return (self.key(a, e, r_ref), self.key(e, b, r_ref));
        }
        let (a, e, b) = (a as usize, e as usize, b as usize);
        (self.disk_key(a, e, r_ref), self.disk_key(e, b, r_ref))
    }

    /// [`Front::key`] of the pocket of disks `i` and `j`, with no branch on
    /// whether the disks are too far apart, so that the two keys of a new
    /// disk run side by side (measured -2 % instructions).
    #[inline(always)]
    fn disk_key(&self, i: usize, j: usize, r: f64) -> f64 {
        let pair = self.disk_pair(i, j, r);
        let y = pair.centre().1;
        if pair.apart() { f64::INFINITY } else { y }
    }
}

/// Two disks' centres `a`, `b` (offset `d`, length `d`) and the distances
/// `ra`, `rb` a new disk's centre keeps from them.
struct DiskPair {
    xa: f64,
    ya: f64,
    dx: f64,
    dy: f64,
    d2: f64,
    d: f64,
    ra: f64,
    rb: f64,
}

impl DiskPair {
    /// Whether the two circles miss each other (no tangent centre).
    #[inline(always)]
    fn apart(&self) -> bool {
        let (d, ra, rb) = (self.d, self.ra, self.rb);
        d > ra + rb || d < (ra - rb).abs() || d == 0.0
    }

    /// The centre on the outer side of the front (to the left of a -> b);
    /// meaningless when [`DiskPair::apart`].
    #[inline(always)]
    fn centre(&self) -> (f64, f64) {
        let (ra, rb, d) = (self.ra, self.rb, self.d);
        let along = (ra * ra - rb * rb + self.d2) / (2.0 * d);
        let h = (ra * ra - along * along).max(0.0).sqrt();
        let (ex, ey) = (self.dx / d, self.dy / d);
        (self.xa + along * ex - h * ey, self.ya + along * ey + h * ex)
    }
}

/// Queue entry ordered by landing height, then by entity ids (deterministic
/// ties): `order_key << 64 | a << 32 | b`, one integer comparison.
type Entry = u128;

fn entry(key: u64, a: u32, b: u32) -> Entry {
    ((key as u128) << 64) | ((a as u128) << 32) | b as u128
}

/// Key and pocket `(a, b)` of a queue entry.
fn parts(e: Entry) -> (u64, u32, u32) {
    ((e >> 64) as u64, (e >> 32) as u32, e as u32)
}

/// Min-heap of pocket entries with four children per node. It pops exactly
/// what any priority queue of the same entries pops (the least `u128`; equal
/// entries are indistinguishable), but in half the levels of a binary heap:
/// at ~1400 entries (1e6 disks) and two pops per disk, sifting down a binary
/// heap was ~15 % of stage 1. A pop moves the hole down to a leaf along the
/// least children, then sifts the last entry up from there (few steps: it
/// came from the bottom).
struct PocketQueue {
    heap: Vec<Entry>,
    /// The last entry pushed, held outside the heap: the next pop either
    /// returns it or puts it at the root in the popped entry's place, which
    /// spares its sift up from the bottom and the last entry's.
    held: Option<Entry>,
}

impl PocketQueue {
    fn new() -> Self {
        PocketQueue {
            heap: Vec::new(),
            held: None,
        }
    }

    fn push(&mut self, e: Entry) {
        if let Some(older) = self.held.replace(e) {
            self.heap.push(older);
            self.sift_up(self.heap.len() - 1, older);
        }
    }

    /// Puts `e` at the hole `i` or above it.
    #[inline]
    fn sift_up(&mut self, mut i: usize, e: Entry) {
        let h = &mut self.heap;
        while i > 0 {
            let p = (i - 1) / 4;
            if h[p] <= e {
                break;
            }
            h[i] = h[p];
            i = p;
        }
        h[i] = e;
    }

    fn pop(&mut self) -> Option<Entry> {
        let (top, fill) = match self.held.take() {
            Some(held) => match self.heap.first() {
                Some(&top) if top < held => (top, held),
                _ => return Some(held),
            },
            None => {
                let last = self.heap.pop()?;
                match self.heap.first() {
                    Some(&top) => (top, last),
                    None => return Some(last),
                }
            }
        };
        let h = &mut self.heap[..];
        let mut i = 0;
        // Full families of four: the least child without branching on the
        // comparisons (they go either way), moved up into the hole.
        while let Some(&[a, b, c, d]) = h.get(4 * i + 1..4 * i + 5) {
            let (ab, iab) = if b < a { (b, 2) } else { (a, 1) };
            let (cd, icd) = if d < c { (d, 4) } else { (c, 3) };
            let (m, im) = if cd < ab { (cd, icd) } else { (ab, iab) };
            h[i] = m;
            i = 4 * i + im;
        }
        // A last, partial family.
        if let Some(kids) = h.get(4 * i + 1..)
            && let Some((k, &m)) = kids.iter().enumerate().min_by_key(|&(_, &e)| e)
        {
            h[i] = m;
            i = 4 * i + 1 + k;
        }
        self.sift_up(i, fill);
        Some(top)
    }
}

/// The entity id `e` as a support.
fn support(e: u32) -> Support {
    match e {
        LEFT => Support::Wall(Wall::Left),
        RIGHT => Support::Wall(Wall::Right),
        BOTTOM => Support::Wall(Wall::Bottom),
        d => Support::Disk((d - FIRST_DISK) as usize),
    }
}

fn from_order_key(k: u64) -> f64 {
    f64::from_bits(if k >> 63 == 1 { k & !(1 << 63) } else { !k })
}

fn order_key(y: f64) -> u64 {
    // Monotone map of finite non-negative-or-negative f64 onto u64.
    let b = y.to_bits();
    if b >> 63 == 1 { !b } else { b | (1 << 63) }
}

/// Runs stage 1 for `radii` in a container of `width`.
///
/// # Errors
/// [`Error::Placement`] if some disk has no overlap-free position at all (it
/// does not fit the container), or an error from a lazy radius source.
///
/// # Runtime
/// `O(N log F)` with `F` the front length (~`sqrt N` for a square bed): each
/// disk costs a few closed-form placements and grid queries of 3 x 3 cells.
pub fn pack(
    width: f64,
    rmax: f64,
    radii: Radii<'_>,
    settings: &PackingSettings,
    r_ref: f64,
) -> Result<Packing> {
    let capacity = match &radii {
        Radii::List(r) => r.len(),
        Radii::Lazy(_) => 1024,
    };
    // Grid cells sized for ~3 disks each (its 4 slots) at a packing
    // fraction near 0.8, whatever the size mix: at the usual `2 rmax` a
    // bimodal bed has 2 disks per cell and the grid's memory per disk is
    // half again as much (measured 109 B/disk in all for bernoulli at 1e6),
    // while many fines per cell spill. Any side works for the overlap test, which
    // looks `r + rmax` around a candidate. (`min`/`max`, not `clamp`: no
    // panic on a degenerate `rmax`.)
    let area = match &radii {
        Radii::List(r) => Some(r.iter().map(|r| std::f64::consts::PI * r * r).sum::<f64>()),
        Radii::Lazy(_) => None,
    };
    let cell = match area {
        Some(a) if a > 0.0 && capacity > 0 => (3.2 * a / (0.8 * capacity as f64))
            .sqrt()
            .min(4.0 * rmax)
            .max(rmax),
        _ => 2.0 * rmax,
    };
    let mut f = Front::new(width, rmax, cell, settings.repose_deg, capacity);
    // Reserve the grid's rows up front, generously (at packing fraction 0.5,
    // or up to the height limit): growing it by reallocation copied ~5 times
    // its final size (measured ~20 % of stage 1 at 1e6 disks); rows reserved
    // but never reached are never touched, so they cost no resident memory.
    let bed_height = match area {
        Some(a) => a / (0.5 * width) + 2.0 * rmax,
        None => settings.height.unwrap_or(0.0) + 2.0 * rmax,
    };
    f.grid.reserve_height(bed_height);
    let mut next_radius: Box<dyn FnMut(usize) -> Result<Option<f64>> + '_> = match radii {
        Radii::List(list) => Box::new(move |k| Ok(list.get(k).copied())),
        Radii::Lazy(draw) => Box::new(move |_| draw()),
    };
    let height = settings.height.unwrap_or(f64::INFINITY);
    let mut fallbacks = 0;
    match settings.order {
        Order::Lowest => {
            let mut heap = PocketQueue::new();
            let push = |heap: &mut PocketQueue, f: &Front, a: u32, b: u32| {
                heap.push(entry(order_key(f.key(a, b, r_ref)), a, b));
            };
            push(&mut heap, &f, LEFT, BOTTOM);
            push(&mut heap, &f, BOTTOM, RIGHT);
            let mut set_aside: Vec<Entry> = Vec::new();
            'disks: while let Some(r) = next_radius(f.len())? {
                let mut best: Option<Candidate> = None;
                let mut placed = None;
                let mut tries = 0;
                while tries < MAX_ATTEMPTS {
                    let Some(popped) = heap.pop() else { break };
                    let (key, a, b) = parts(popped);
                    if !f.on_front(a) || f.next[a as usize] != b {
                        continue; // stale: not counted as a try
                    }
                    tries += 1;
                    match f.attempt(r, a, b) {
                        Ok(c) if c.y + r > height => {
                            // Too high for the bed: this pocket is full for good.
                            continue;
                        }
                        Ok(c) => {
                            // The pocket stays queued if the disk rolled away from it.
                            set_aside.push(popped);
                            placed = Some(c);
                            break;
                        }
                        Err(c) => {
                            if let Some(c) = c
                                && c.y + r <= height
                                && best.is_none_or(|b| c.y < b.y)
                            {
                                best = Some(c);
                            }
                            // Re-queue one disk height above where the disk got stuck, so an
                            // unstable pocket does not swallow every following disk; it comes
                            // back once its surroundings have risen.
                            let stuck = c.map_or(f64::NEG_INFINITY, |c| c.y);
                            let raised = from_order_key(key).max(stuck) + r;
                            set_aside.push(entry(order_key(raised), a, b));
                        }
                    }
                }
                let c = match (placed, best) {
                    (Some(c), _) => c,
                    (None, Some(c)) => {
                        fallbacks += 1;
                        Candidate {
                            fallback: true,
                            ..c
                        }
                    }
                    (None, None) if settings.height.is_some() => break 'disks,
                    (None, None) => {
                        return Err(Error::Placement(format!(
                            "disk {} (radius {r}) has no overlap-free position in the container",
                            f.len()
                        )));
                    }
                };
                let e = f.commit(&c, r);
                for e in set_aside.drain(..) {
                    let (_, a, b) = parts(e);
                    if f.on_front(a) && f.next[a as usize] == b {
                        heap.push(e);
                    }
                }
                // Both keys before either push: the two tangents overlap, rather
                // than the second waiting on the first push's data-dependent branches.
                let (left_key, right_key) = f.keys_around(c.left, e, c.right, r_ref);
                heap.push(entry(order_key(left_key), c.left, e));
                heap.push(entry(order_key(right_key), e, c.right));
            }
        }
        Order::Sweep => {
            // Pockets in turn along the front. A sweep that always runs left to
            // right builds a ramp at about the repose angle (measured 33 deg at
            // N = 5000, restarting at the left wall after the right), so
            // successive sweeps alternate direction.
            let mut dir: i8 = 1;
            let mut cursor = LEFT;
            let mut sweep_x = f64::NEG_INFINITY;
            'disks: while let Some(r) = next_radius(f.len())? {
                let mut best: Option<Candidate> = None;
                let mut placed = None;
                let limit = MAX_ATTEMPTS.max(2 * f.len() + 4);
                for _ in 0..limit {
                    let (start, end) = if dir > 0 {
                        (LEFT, RIGHT)
                    } else {
                        (RIGHT, LEFT)
                    };
                    if cursor == end || !f.on_front(cursor) {
                        cursor = start;
                    }
                    let (a, b) = if dir > 0 {
                        (cursor, f.next[cursor as usize])
                    } else {
                        (f.prev[cursor as usize], cursor)
                    };
                    let ahead = if dir > 0 { b } else { a };
                    match f.attempt(r, a, b) {
                        Ok(c) if c.y + r <= height => {
                            placed = Some((c, ahead));
                            break;
                        }
                        Ok(_) => {}
                        Err(c) => {
                            if let Some(c) = c
                                && c.y + r <= height
                                && best.is_none_or(|b| c.y < b.y)
                            {
                                best = Some(c);
                            }
                        }
                    }
                    cursor = ahead;
                    if cursor == end {
                        dir = -dir;
                        cursor = end;
                        sweep_x = f64::NEG_INFINITY;
                    }
                }
                let (c, ahead) = match (placed, best) {
                    (Some(p), _) => p,
                    (None, Some(c)) => {
                        fallbacks += 1;
                        (
                            Candidate {
                                fallback: true,
                                ..c
                            },
                            if dir > 0 { c.right } else { c.left },
                        )
                    }
                    (None, None) if settings.height.is_some() => break 'disks,
                    (None, None) => {
                        return Err(Error::Placement(format!(
                            "disk {} (radius {r}) has no overlap-free position in the container",
                            f.len()
                        )));
                    }
                };
                f.commit(&c, r);
                // Each pocket of the front gets one disk per sweep: continue past the
                // new disk's support ahead (its own new pockets wait for the next
                // sweep), or past the pocket tried if the disk rolled back.
                let along = dir as f64 * c.x;
                let support_ahead = if dir > 0 { c.right } else { c.left };
                cursor = if along >= sweep_x || !f.on_front(ahead) {
                    sweep_x = along;
                    support_ahead
                } else {
                    ahead
                };
                let end = if dir > 0 { RIGHT } else { LEFT };
                if cursor == end {
                    dir = -dir;
                    sweep_x = f64::NEG_INFINITY;
                }
            }
        }
    }
    let mut front = Vec::new();
    let mut e = f.next[LEFT as usize];
    while e != RIGHT && e != NONE {
        front.push(support(e));
        e = f.next[e as usize];
    }
    let Front {
        mut xy,
        mut r,
        supports: ids,
        next,
        prev,
        grid,
        valley,
        fallback,
        stats,
        ..
    } = f;
    // Free the working state before the supports take their 32-byte form.
    drop((next, prev, grid));
    let supports = ids.iter().map(|&[a, b]| [support(a), support(b)]).collect();
    drop(ids);
    xy.drain(..FIRST_DISK as usize);
    r.drain(..FIRST_DISK as usize);
    Ok(Packing {
        width,
        front,
        xy,
        r,
        supports,
        fallbacks,
        valley,
        fallback,
        stats,
    })
}

impl Packing {
    /// Checks the stage-1 invariants: every disk inside the container; no two
    /// disks overlap beyond the tolerance (grid search); each disk's supports
    /// were placed before it, touch it and hold it (`x_left <= x <= x_right`
    /// unless the bottom is a support); the repose rule holds for every disk
    /// not resting in a valley; consecutive front disks touch and the front
    /// polyline does not cross itself.
    ///
    /// # Errors
    /// A message naming the first violation.
    pub fn check_invariants(&self, repose_deg: f64) -> std::result::Result<(), String> {
        let n = self.xy.len();
        let tan_repose = if repose_deg >= 90.0 {
            f64::INFINITY
        } else {
            repose_deg.to_radians().tan()
        };
        let slack = 100.0 * TOL;
        let rmax = self.r.iter().copied().fold(0.0, f64::max);
        for k in 0..n {
            let ([x, y], r) = (self.xy[k], self.r[k]);
            if x - r < -slack * r || x + r > self.width + slack * r || y - r < -slack * r {
                return Err(format!("disk {k} is outside the container"));
            }
        }
        let grid = Grid::from_points(self.width, 2.0 * rmax, self.xy.iter().copied());
        for k in 0..n {
            let ([x, y], r) = (self.xy[k], self.r[k]);
            let mut bad = None;
            grid.for_each_near(x, y, |j| {
                if j != k {
                    let s = r + self.r[j];
                    let d = (self.xy[j][0] - x).hypot(self.xy[j][1] - y);
                    if d < s * (1.0 - slack) {
                        bad = Some(j);
                    }
                }
            });
            if let Some(j) = bad {
                return Err(format!("disks {k} and {j} overlap"));
            }
            let gap = |s: Support| match s {
                Support::Disk(j) => (self.xy[j][0] - x).hypot(self.xy[j][1] - y) - (r + self.r[j]),
                Support::Wall(Wall::Left) => x - r,
                Support::Wall(Wall::Right) => self.width - x - r,
                Support::Wall(Wall::Bottom) => y - r,
            };
            for s in self.supports[k] {
                if let Support::Disk(j) = s
                    && j >= k
                {
                    return Err(format!("disk {k} rests on disk {j}, placed later"));
                }
                if gap(s).abs() > slack * (r + rmax) {
                    return Err(format!(
                        "disk {k} does not touch its support {s:?} (gap {})",
                        gap(s)
                    ));
                }
            }
            let [a, b] = self.supports[k];
            // The gravity rules hold for every disk but the reported fallbacks.
            if a == Support::Wall(Wall::Bottom)
                || b == Support::Wall(Wall::Bottom)
                || self.fallback[k]
            {
                continue;
            }
            let xs = |s: Support, wall: f64| {
                if let Support::Disk(j) = s {
                    self.xy[j][0]
                } else {
                    wall
                }
            };
            let (xl, xr) = (xs(a, f64::NEG_INFINITY), xs(b, f64::INFINITY));
            if x < xl - slack * r || x > xr + slack * r {
                return Err(format!(
                    "disk {k} is not held: x = {x} outside its supports [{xl}, {xr}]"
                ));
            }
            let lean = (WALL_LEAN - slack) * r;
            if (b == Support::Wall(Wall::Right) && x < xl + lean)
                || (a == Support::Wall(Wall::Left) && x > xr - lean)
            {
                return Err(format!(
                    "disk {k} does not lean on its wall: x = {x}, its supports at [{xl}, {xr}]"
                ));
            }
            if let (Support::Disk(i), Support::Disk(j)) = (a, b)
                && !self.valley[k]
            {
                let rise = (self.xy[j][1] - self.xy[i][1]).abs();
                let run = self.xy[j][0] - self.xy[i][0];
                if rise > tan_repose * run + slack * (self.r[i] + self.r[j]) {
                    return Err(format!(
                        "disk {k} breaks the repose rule: supports {i}, {j} inclined {:.2} deg",
                        rise.atan2(run).to_degrees()
                    ));
                }
            }
        }
        for w in self.front.windows(2) {
            let (Support::Disk(i), Support::Disk(j)) = (w[0], w[1]) else {
                continue;
            };
            let d = (self.xy[j][0] - self.xy[i][0]).hypot(self.xy[j][1] - self.xy[i][1]);
            if (d - self.r[i] - self.r[j]).abs() > slack * (self.r[i] + self.r[j]) {
                return Err(format!(
                    "front disks {i} and {j} are adjacent but do not touch"
                ));
            }
        }
        // The front as a polyline of centres; the uncovered bottom as a floor point.
        let pts: Vec<[f64; 2]> = self
            .front
            .iter()
            .enumerate()
            .map(|(k, s)| match s {
                Support::Disk(i) => self.xy[*i],
                _ => {
                    // The uncovered floor lies between its neighbours; a missing
                    // neighbour is the side wall (found by fuzzing: taking the
                    // middle of the box there drew a crossing that is not one).
                    let x = |s: Option<&Support>, wall: f64| match s {
                        Some(Support::Disk(i)) => self.xy[*i][0],
                        _ => wall,
                    };
                    [
                        0.5 * (x(k.checked_sub(1).and_then(|p| self.front.get(p)), 0.0)
                            + x(self.front.get(k + 1), self.width)),
                        0.0,
                    ]
                }
            })
            .collect();
        let seg = |k: usize| (pts[k], pts[k + 1]);
        let orient = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
            (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
        };
        let m = pts.len().saturating_sub(1);
        if m <= 2000 {
            for s in 0..m {
                for t in s + 2..m {
                    let ((p1, p2), (q1, q2)) = (seg(s), seg(t));
                    let (d1, d2) = (orient(p1, p2, q1), orient(p1, p2, q2));
                    let (d3, d4) = (orient(q1, q2, p1), orient(q1, q2, p2));
                    if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
                        return Err(format!("the front crosses itself (segments {s} and {t})"));
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng, rngs::StdRng};
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;

    /// Wall corners: disks of radii `r0` and `r1` in the corners of a
    /// container one unit wide, each followed by a disk of radius `r` on it
    /// and the wall (left, then right). The verdict on each.
    fn on_wall_columns(r0: f64, r: f64) -> [bool; 2] {
        let mut f = Front::new(1.0, 0.2, 0.4, 30.0, 4);
        let corners = [(LEFT, BOTTOM, r0), (BOTTOM, RIGHT, r0)];
        let mut stable = [false; 2];
        for (k, (a, b, rc)) in corners.into_iter().enumerate() {
            let c = f.resolve(rc, a, b).expect("a corner");
            let e = f.commit(&c, rc);
            let (a, b) = if k == 0 { (LEFT, e) } else { (e, RIGHT) };
            let c = f.resolve(r, a, b).expect("a place on the corner disk");
            assert_eq!((c.left, c.right), (a, b));
            stable[k] = matches!(f.verdict(&c, r), Verdict::Stable);
        }
        stable
    }

    /// Right above an equal disk at a side wall, a disk is not held (it
    /// leans away from the wall once the one below settles into it); a
    /// smaller one leans on the wall and is; a larger one overhangs.
    #[test]
    fn a_disk_stands_on_a_wall_column_only_leaning_on_the_wall() {
        assert_eq!(on_wall_columns(0.1, 0.1), [false, false]);
        assert_eq!(
            on_wall_columns(0.1, 0.1 * (1.0 - 2.0 * WALL_LEAN)),
            [true, true]
        );
        assert_eq!(
            on_wall_columns(0.1, 0.1 * (1.0 - 0.5 * WALL_LEAN)),
            [false, false]
        );
        assert_eq!(on_wall_columns(0.1, 0.11), [false, false]);
    }

    /// The four-ary queue pops exactly the sequence a binary heap pops,
    /// repeated entries and every heap size included.
    #[test]
    fn pocket_queue_pops_like_a_binary_heap() {
        let mut rng = StdRng::seed_from_u64(3);
        let mut q = PocketQueue::new();
        let mut heap = BinaryHeap::new();
        for step in 0..200_000 {
            if rng.random_bool(0.5) || heap.is_empty() {
                let y = match rng.random_range(0..50) {
                    0 => f64::INFINITY,
                    _ => rng.random_range(-2.0..7.0),
                };
                let e = entry(order_key(y), rng.random_range(0..8), rng.random_range(0..8));
                q.push(e);
                heap.push(Reverse(e));
            } else {
                assert_eq!(q.pop(), heap.pop().map(|Reverse(e)| e), "step {step}");
            }
        }
        while let Some(Reverse(e)) = heap.pop() {
            assert_eq!(q.pop(), Some(e));
        }
        assert_eq!(q.pop(), None);
    }
}
