//! Uniform cell grid over the container for neighbour search: insert in O(1),
//! query the 3 x 3 cells around a point. Cell side `>= 2 rmax`, so every disk
//! that can touch a disk of radius `<= rmax` centred in a cell is found.

const NONE: u32 = u32::MAX;

/// Most cells a grid allocates (64 MB of heads). Rows beyond the cap fold into
/// the top row: clamping is monotone, so two points within one cell side
/// still land in adjacent rows and every query stays a superset. It keeps a
/// disk flung to `y = 1e300` by a failed solve, or typed into a bed file,
/// from asking for an absurd allocation.
const MAX_CELLS: usize = 1 << 24;

/// The highest row index a grid of `cols` columns uses.
fn max_row(cols: usize) -> usize {
    (MAX_CELLS / cols).max(2) - 1
}

/// A grid of square cells over `[0, width] x [0, inf)` holding disk indices.
/// Rows are added as disks are inserted higher up.
#[derive(Debug, Clone)]
pub struct Grid {
    cell: f64,
    inv_cell: f64,
    cols: usize,
    /// Highest row index ([`MAX_CELLS`]).
    top: usize,
    /// First disk of each cell (row-major), `NONE` when empty.
    head: Vec<u32>,
    /// Next disk in the same cell, by disk index.
    next: Vec<u32>,
}

impl Grid {
    /// An empty grid for a container of `width` with cells of side `cell`.
    pub fn new(width: f64, cell: f64) -> Self {
        let cols = ((width / cell).ceil() as usize).max(1);
        Grid {
            cell,
            inv_cell: 1.0 / cell,
            cols,
            top: max_row(cols),
            head: Vec::new(),
            next: Vec::new(),
        }
    }

    /// A grid holding the points `xy`, indexed by position in the slice.
    pub fn from_points(width: f64, cell: f64, xy: impl IntoIterator<Item = [f64; 2]>) -> Self {
        let mut g = Grid::new(width, cell);
        for (k, p) in xy.into_iter().enumerate() {
            g.insert(k, p[0], p[1]);
        }
        g
    }

    /// Cell side (m).
    pub fn cell(&self) -> f64 {
        self.cell
    }

    #[inline]
    fn col_of(&self, x: f64) -> usize {
        ((x * self.inv_cell).max(0.0) as usize).min(self.cols - 1)
    }

    #[inline]
    fn row_of(&self, y: f64) -> usize {
        ((y * self.inv_cell).max(0.0) as usize).min(self.top)
    }

    /// Adds disk `k` (indices must be inserted in increasing order) at `(x, y)`.
    pub fn insert(&mut self, k: usize, x: f64, y: f64) {
        debug_assert_eq!(k, self.next.len());
        let (c, r) = (self.col_of(x), self.row_of(y));
        let needed = (r + 1) * self.cols;
        if self.head.len() < needed {
            self.head.resize(needed, NONE);
        }
        let cell = r * self.cols + c;
        self.next.push(self.head[cell]);
        self.head[cell] = k as u32;
    }

    /// Calls `f(k)` for every disk in the 3 x 3 cells around `(x, y)`: a
    /// superset of the disks within one cell side of the point.
    #[inline]
    pub fn for_each_near(&self, x: f64, y: f64, mut f: impl FnMut(usize)) {
        let (c, r) = (self.col_of(x), self.row_of(y));
        let rows = self.head.len() / self.cols;
        let (c0, c1) = (c.saturating_sub(1), (c + 1).min(self.cols - 1));
        let (r0, r1) = (r.saturating_sub(1), (r + 1).min(rows.saturating_sub(1)));
        if rows == 0 || r0 > r1 {
            return;
        }
        for row in r0..=r1 {
            for col in c0..=c1 {
                let mut k = self.head[row * self.cols + col];
                while k != NONE {
                    f(k as usize);
                    k = self.next[k as usize];
                }
            }
        }
    }
}

/// A disk stored in a [`DiskGrid`] cell: centre, radius and index.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    /// Centre x (m).
    pub x: f64,
    /// Centre y (m).
    pub y: f64,
    /// Radius (m).
    pub r: f64,
    /// Disk index.
    pub k: u32,
}

/// Like [`Grid`], but each cell keeps its disks' centres and radii inline, so
/// a query reads contiguous memory instead of chasing indices into the disk
/// arrays. Used for the contacts of a finished bed; stage 1 uses the
/// allocation-free [`DiskSlotGrid`] (this one costs ~52 B/disk at 3 disks per
/// cell: a header and a heap block per cell).
#[derive(Debug, Clone)]
pub struct DiskGrid {
    inv_cell: f64,
    cols: usize,
    /// Highest row index ([`MAX_CELLS`]).
    top: usize,
    cells: Vec<Vec<Cell>>,
}

impl DiskGrid {
    /// An empty grid for a container of `width` with cells of side `cell` (`>= 2 rmax`).
    pub fn new(width: f64, cell: f64) -> Self {
        let cols = ((width / cell).ceil() as usize).max(1);
        DiskGrid {
            inv_cell: 1.0 / cell,
            cols,
            top: max_row(cols),
            cells: Vec::new(),
        }
    }

    /// A grid holding `disks` (`[x, y, r]`), indexed by position.
    pub fn from_disks(width: f64, cell: f64, disks: impl IntoIterator<Item = [f64; 3]>) -> Self {
        let mut g = DiskGrid::new(width, cell);
        for (k, [x, y, r]) in disks.into_iter().enumerate() {
            g.insert(k, x, y, r);
        }
        g
    }

    #[inline]
    fn cell_of(&self, x: f64, y: f64) -> (usize, usize) {
        (
            ((x * self.inv_cell).max(0.0) as usize).min(self.cols - 1),
            ((y * self.inv_cell).max(0.0) as usize).min(self.top),
        )
    }

    /// Adds disk `k` at `(x, y)` with radius `r`.
    pub fn insert(&mut self, k: usize, x: f64, y: f64, r: f64) {
        let (c, row) = self.cell_of(x, y);
        let needed = (row + 1) * self.cols;
        if self.cells.len() < needed {
            self.cells.resize_with(needed, Vec::new);
        }
        self.cells[row * self.cols + c].push(Cell {
            x,
            y,
            r,
            k: k as u32,
        });
    }

    /// Calls `f` for every disk in the 3 x 3 cells around `(x, y)`.
    #[inline]
    pub fn for_each_near(&self, x: f64, y: f64, mut f: impl FnMut(&Cell)) {
        let rows = self.cells.len() / self.cols;
        if rows == 0 {
            return;
        }
        let (c, r) = self.cell_of(x, y);
        let (c0, c1) = (c.saturating_sub(1), (c + 1).min(self.cols - 1));
        let (r0, r1) = (r.saturating_sub(1), (r + 1).min(rows - 1));
        for row in r0..=r1 {
            for cell in &self.cells[row * self.cols + c0..=row * self.cols + c1] {
                cell.iter().for_each(&mut f);
            }
        }
    }

    /// Calls `f` for every disk in the cells that overlap the square of half
    /// side `reach` around `(x, y)`: a superset of the disks whose centres are
    /// within `reach`, and at most the 3 x 3 cells of [`DiskGrid::for_each_near`]
    /// when `reach` is at most one cell side.
    #[inline]
    pub fn for_each_within(&self, x: f64, y: f64, reach: f64, mut f: impl FnMut(&Cell)) {
        let rows = self.cells.len() / self.cols;
        if rows == 0 {
            return;
        }
        let (c0, r0) = self.cell_of(x - reach, y - reach);
        let (c1, r1) = self.cell_of(x + reach, y + reach);
        let r1 = r1.min(rows - 1);
        if r0 > r1 {
            return;
        }
        for row in r0..=r1 {
            for cell in &self.cells[row * self.cols + c0..=row * self.cols + c1] {
                cell.iter().for_each(&mut f);
            }
        }
    }

    /// Calls `f(i, j)` once for every pair `i < j` closer than one cell side
    /// apart (a superset of the touching pairs), cell by cell.
    pub fn for_each_pair(&self, mut f: impl FnMut(&Cell, &Cell)) {
        let rows = self.cells.len() / self.cols;
        for row in 0..rows {
            for col in 0..self.cols {
                let here = &self.cells[row * self.cols + col];
                for (a_idx, a) in here.iter().enumerate() {
                    for b in &here[a_idx + 1..] {
                        f(a, b);
                    }
                }
                // Half of the 8 neighbours, so each pair of cells is visited once.
                for (dc, dr) in [(1isize, 0isize), (-1, 1), (0, 1), (1, 1)] {
                    let (nc, nr) = (col as isize + dc, row as isize + dr);
                    if nc < 0 || nc as usize >= self.cols || nr as usize >= rows {
                        continue;
                    }
                    let there = &self.cells[nr as usize * self.cols + nc as usize];
                    for a in here {
                        for b in there {
                            f(a, b);
                        }
                    }
                }
            }
        }
    }
}

/// Slots per cell of a [`DiskSlotGrid`]: at stage 1's cell side (four mean
/// disk areas, `2 rmax` for normal sizes) a bed has ~3.2 disks per cell,
/// and a normal-size one 3 % of its disks beyond the fourth (measured).
pub const SLOTS: usize = 4;

/// One [`DiskSlotGrid`] cell: its disks' coordinates in lanes (x of every
/// slot, then y, then r) so that the overlap test of a cell is one
/// vectorised pass with no loads through ids, then the slots' ids and the
/// head of the cell's spill list, so that a query reads one run of cells per
/// row. A free slot is at infinity with radius 0 and overlaps nothing.
#[derive(Debug, Clone, Copy)]
struct SlotCell {
    x: [f64; SLOTS],
    y: [f64; SLOTS],
    r: [f64; SLOTS],
    /// The slots' ids, 0 when free.
    ids: [u32; SLOTS],
    /// First entry of the cell's spill list in `spill`, `NONE` when none.
    spill_head: u32,
}

const FREE: SlotCell = SlotCell {
    x: [f64::INFINITY; SLOTS],
    y: [f64::INFINITY; SLOTS],
    r: [0.0; SLOTS],
    ids: [0; SLOTS],
    spill_head: NONE,
};

/// A disk beyond the [`SLOTS`] of its cell.
#[derive(Debug, Clone, Copy)]
struct Spilled {
    x: f64,
    y: f64,
    r: f64,
    id: u32,
    next: u32,
}

/// Whether `(cx, cy, cr)` overlaps `(x, y, r)`: closer than `(cr + r) shrink`.
#[inline(always)]
fn overlaps(cx: f64, cy: f64, cr: f64, x: f64, y: f64, r: f64, shrink: f64) -> bool {
    let lim = (cr + r) * shrink;
    let (dx, dy) = (cx - x, cy - y);
    dx * dx + dy * dy < lim * lim
}

/// Stage 1's overlap grid: [`SLOTS`] per cell inline (row-major, so the
/// cells of one row of a query are one contiguous run), the rest spilled,
/// and each slot holds its disk's centre and radius besides its id, so that
/// "does this candidate overlap anything" reads a few
/// contiguous cells and tests four slots at a time, instead of loading each
/// id's disk from the disk arrays (measured: that test was ~20 % of stage
/// 1). Costs ~38 B per disk at 0.32 cells per disk (normal sizes, cell side
/// `2 rmax`), against ~7 for a grid of ids alone (the previous version).
#[derive(Debug, Clone)]
pub struct DiskSlotGrid {
    inv_cell: f64,
    cols: usize,
    /// Rows allocated: `cells.len() / cols`, kept to spare a division per query.
    rows: usize,
    cells: Vec<SlotCell>,
    spill: Vec<Spilled>,
}

impl DiskSlotGrid {
    /// An empty grid for a container of `width` with cells of side `cell`.
    pub fn new(width: f64, cell: f64) -> Self {
        DiskSlotGrid {
            inv_cell: 1.0 / cell,
            cols: ((width / cell).ceil() as usize).max(1),
            rows: 0,
            cells: Vec::new(),
            spill: Vec::new(),
        }
    }

    /// Column of `x`, clamped to the grid. Through `i64`: the float-to-`usize`
    /// conversion saturates at both ends and costs twice the instructions,
    /// for the same result after the clamp.
    #[inline]
    fn col_of(&self, x: f64) -> usize {
        ((x * self.inv_cell) as i64).clamp(0, self.cols as i64 - 1) as usize
    }

    /// Row of `y` (0 below the floor; may lie above the allocated rows).
    /// Not capped like the other grids' rows: stage 1 only places disks on
    /// supports inside the bed, and the clamp cost 3 % of stage 1 (median of
    /// 7 at 2e5 disks, 0.0786 -> 0.0808 s).
    #[inline]
    fn row_of(&self, y: f64) -> usize {
        ((y * self.inv_cell) as i64).max(0) as usize
    }

    /// Reserves the rows up to height `height` (m), so that inserts below it
    /// never reallocate. Capped at 2^28 cells; a non-finite height reserves none.
    pub fn reserve_height(&mut self, height: f64) {
        if !(height.is_finite() && height > 0.0) {
            return;
        }
        let cells = ((height * self.inv_cell).ceil() + 1.0) * self.cols as f64;
        let cells = (cells.min((1u64 << 28) as f64) as usize).saturating_sub(self.cells.len());
        self.cells.reserve_exact(cells);
    }

    /// Adds disk `id` (not 0) centred at `(x, y)` with radius `r`.
    pub fn insert(&mut self, id: u32, x: f64, y: f64, r: f64) {
        debug_assert_ne!(id, 0);
        let (c, row) = (self.col_of(x), self.row_of(y));
        let needed = (row + 1) * self.cols;
        if self.cells.len() < needed {
            // Grow by a quarter at least: amortised O(1) with little overshoot.
            let target = needed.max(self.cells.len() + self.cells.len() / 4);
            self.cells.reserve_exact(target - self.cells.len());
            self.cells.resize(needed, FREE);
            self.rows = row + 1;
        }
        let cell = &mut self.cells[row * self.cols + c];
        if let Some(k) = cell.ids.iter().position(|&s| s == 0) {
            cell.ids[k] = id;
            (cell.x[k], cell.y[k], cell.r[k]) = (x, y, r);
        } else {
            self.spill.push(Spilled {
                x,
                y,
                r,
                id,
                next: cell.spill_head,
            });
            cell.spill_head = (self.spill.len() - 1) as u32;
        }
    }

    /// Whether the disk `(x, y, r)` overlaps a disk of the grid other than
    /// `a` and `b`: one closer than `(r + its radius) shrink`. Looks at the
    /// cells that overlap the square of half side `reach` around `(x, y)`,
    /// so `reach` must be at least `r` plus the largest radius.
    #[inline]
    pub fn any_overlap(
        &self,
        x: f64,
        y: f64,
        r: f64,
        reach: f64,
        shrink: f64,
        [a, b]: [u32; 2],
    ) -> bool {
        if self.rows == 0 {
            return false;
        }
        let (c0, c1) = (self.col_of(x - reach), self.col_of(x + reach));
        let (r0, r1) = (self.row_of(y - reach), self.row_of(y + reach));
        let r1 = r1.min(self.rows - 1);
        for row in r0..=r1 {
            let base = row * self.cols;
            for cell in &self.cells[base + c0..=base + c1] {
                // Every slot is tested, free ones too: no branch on how full a
                // cell is. The supports touch the candidate, so they seldom
                // pass the test; they are excluded only when something did.
                let mut hit = false;
                for k in 0..SLOTS {
                    hit |= overlaps(cell.x[k], cell.y[k], cell.r[k], x, y, r, shrink);
                }
                if hit
                    && (0..SLOTS).any(|k| {
                        cell.ids[k] != a
                            && cell.ids[k] != b
                            && overlaps(cell.x[k], cell.y[k], cell.r[k], x, y, r, shrink)
                    })
                {
                    return true;
                }
                let mut s = cell.spill_head;
                while s != NONE {
                    let d = &self.spill[s as usize];
                    if d.id != a && d.id != b && overlaps(d.x, d.y, d.r, x, y, r, shrink) {
                        return true;
                    }
                    s = d.next;
                }
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `any_overlap` agrees with a test of every disk, spilled cells,
    /// excluded supports and queries near the edges included.
    #[test]
    fn disk_slot_grid_finds_the_overlaps_a_full_scan_finds() {
        // A plain LCG: the test needs spread-out disks, not a distribution.
        let mut state = 99u64;
        let mut rnd = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (width, rmax, shrink) = (10.0, 0.25, 1.0 - 1e-9);
        let mut disks = vec![[f64::INFINITY, f64::INFINITY, 0.0]];
        for k in 0..600 {
            let r = 0.02 + 0.23 * rnd();
            // Every third disk crowds one cell, which spills.
            let (x, y) = if k % 3 == 0 {
                (3.0 + 0.9 * rnd(), 3.0 + 0.9 * rnd())
            } else {
                (width * rnd(), 12.0 * rnd())
            };
            disks.push([x, y, r]);
        }
        let mut grid = DiskSlotGrid::new(width, 2.0 * rmax);
        grid.reserve_height(5.0);
        for (id, &[x, y, r]) in disks.iter().enumerate().skip(1) {
            grid.insert(id as u32, x, y, r);
        }
        let mut hits = 0;
        for _ in 0..3000 {
            let (x, y, r) = (width * rnd(), 13.0 * rnd() - 0.5, 0.05 + 0.45 * rnd());
            let (a, b) = (1 + (rnd() * 1500.0) as u32, 1 + (rnd() * 1500.0) as u32);
            let full = disks.iter().enumerate().skip(1).any(|(id, &[cx, cy, cr])| {
                id as u32 != a && id as u32 != b && overlaps(cx, cy, cr, x, y, r, shrink)
            });
            hits += full as usize;
            assert_eq!(grid.any_overlap(x, y, r, r + rmax, shrink, [a, b]), full);
        }
        assert!(
            hits > 100 && hits < 2900,
            "{hits} hits: the test must see both outcomes"
        );
    }

    /// Points far above the bed fold into the top row: no allocation beyond
    /// the cap, and neighbours up there still find each other.
    #[test]
    fn grids_cap_their_rows_and_still_find_far_neighbours() {
        let (width, cell) = (1.0, 0.01);
        let xy = [
            [0.5, 0.005],
            [0.5, 1e300],
            [0.505, 1e300],
            [0.5, 1e17],
            [0.1, 1e17],
        ];
        let grid = Grid::from_points(width, cell, xy);
        assert!(grid.head.len() <= MAX_CELLS);
        let mut near = Vec::new();
        grid.for_each_near(0.5, 1e300, |k| near.push(k));
        near.sort_unstable();
        // A superset: the folded disks share the top row, and the query
        // must see both close ones.
        assert!(near.contains(&1) && near.contains(&2) && !near.contains(&0));

        let dg = DiskGrid::from_disks(width, cell, xy.map(|[x, y]| [x, y, 0.004]));
        assert!(dg.cells.len() <= MAX_CELLS);
        let mut found = Vec::new();
        dg.for_each_within(0.5, 1e300, cell, |c| found.push(c.k));
        assert!(found.contains(&1) && found.contains(&2) && !found.contains(&0));
    }
}
