//! The cell grid: its size, the fixed-stride cell lists, the periodic
//! neighbour lines, and the cell crossings (the most frequent event).

use super::MdEngine;
use super::config::MdConfig;
use crate::units::Units;

/// Cells per side of the grid for a validated configuration: about
/// `cell_occupancy` disks per cell, cells at least sigma wide, at least 3.
pub(super) fn cells_per_side(cfg: &MdConfig) -> usize {
    let density = cfg.density.get();
    let side = Units::box_side(cfg.n_particles, density);
    let target_side = (cfg.cell_occupancy / density).sqrt().max(1.0);
    ((side / target_side).floor() as usize).clamp(3, u16::MAX as usize)
}

/// Next cell crossings of a disk, stepped incrementally: after a crossing
/// along x the next one along x is one cell time (cell side / |u_x|) later
/// and the one along y is unchanged. The cell times are not stored: the
/// division they save does not pay for an array twice as large
/// (docs/benchmarks-log.md, "Notes moved from the engine's code comments").
#[derive(Debug, Clone, Copy)]
pub(super) struct Crossings {
    pub(super) tx: f64,
    pub(super) ty: f64,
}

impl Crossings {
    #[inline(always)]
    pub(super) fn next(&self) -> f64 {
        self.tx.min(self.ty)
    }
}

/// A neighbour column or row: its index (rows premultiplied by the number of
/// cells per side) and the periodic shift to add to coordinates in it.
pub(super) type Line = (u32, f64);

/// Cell lists as fixed-stride arrays: cell c owns `slots[c * stride ..
/// (c + 1) * stride]`, whose first entry is the number of disks and the rest
/// their indices. A scan reads one contiguous run (no pointer chase); the
/// stride doubles when a cell fills up, so any clustering is handled.
#[derive(Debug, Clone)]
pub(super) struct CellLists {
    pub(super) stride: usize,
    pub(super) slots: Vec<u32>,
    /// Position of each disk within its cell's run.
    pub(super) pos: Vec<u32>,
}

impl CellLists {
    pub(super) fn new(n_cells: usize, n_disks: usize) -> Self {
        let stride = GATHER_STRIDE;
        CellLists { stride, slots: vec![0; n_cells * stride], pos: vec![0; n_disks] }
    }

    #[inline(always)]
    pub(super) fn members(&self, cell: usize) -> &[u32] {
        let base = cell * self.stride;
        let len = self.slots[base] as usize;
        &self.slots[base + 1..base + 1 + len]
    }

    #[inline]
    pub(super) fn insert(&mut self, cell: usize, i: usize) {
        let mut base = cell * self.stride;
        let mut len = self.slots[base] as usize;
        if len + 1 == self.stride {
            self.grow();
            base = cell * self.stride;
            len = self.slots[base] as usize;
        }
        self.slots[base + 1 + len] = i as u32;
        self.slots[base] = len as u32 + 1;
        self.pos[i] = len as u32;
    }

    /// Moves disk i from cell `from` to cell `to`.
    #[inline(always)]
    pub(super) fn relink(&mut self, from: usize, to: usize, i: usize) {
        let base = from * self.stride;
        let last = self.slots[base] as usize;
        let at = self.pos[i] as usize;
        let moved = self.slots[base + last];
        self.slots[base + 1 + at] = moved;
        self.pos[moved as usize] = at as u32;
        self.slots[base] = last as u32 - 1;
        let base = to * self.stride;
        let len = self.slots[base] as usize;
        if len + 1 == self.stride {
            self.insert(to, i);
            return;
        }
        self.slots[base + 1 + len] = i as u32;
        self.slots[base] = len as u32 + 1;
        self.pos[i] = len as u32;
    }

    #[cold]
    pub(super) fn grow(&mut self) {
        let (old, stride) = (self.stride, 2 * self.stride);
        let n_cells = self.slots.len() / old;
        let mut slots = vec![0; n_cells * stride];
        for c in 0..n_cells {
            slots[c * stride..c * stride + old].copy_from_slice(&self.slots[c * old..(c + 1) * old]);
        }
        self.slots = slots;
        self.stride = stride;
    }
}

/// Initial cell stride (count + 7 disks); a cell holding more makes every
/// stride double.
pub(super) const GATHER_STRIDE: usize = 8;

/// Wraps a cell coordinate and returns the shift to add to a coordinate of a
/// disk in that cell to get its image next to the unwrapped cell.
#[inline]
pub(super) fn wrap(c: isize, m: isize, side: f64) -> (isize, f64) {
    if c < 0 {
        (c + m, -side)
    } else if c >= m {
        (c - m, side)
    } else {
        (c, 0.0)
    }
}

/// Time to leave [lo, hi) along one axis from x at speed u (+inf when u = 0).
#[inline]
pub(super) fn axis_exit(x: f64, u: f64, lo: f64, hi: f64) -> f64 {
    if u > 0.0 {
        ((hi - x) / u).max(0.0)
    } else if u < 0.0 {
        ((lo - x) / u).max(0.0)
    } else {
        f64::INFINITY
    }
}

impl MdEngine {
    /// Next cell crossings of disk i from scratch: after a collision or a
    /// rebase, when u changed.
    #[inline]
    pub(super) fn predict_crossings(&mut self, i: usize) {
        let (d, f) = (&self.disks[i], &self.flights[i]);
        let (x, y) = f.at(self.s_now);
        let (cx, cy) = (d.cx as f64, d.cy as f64);
        let l = self.cell_side;
        let tx = axis_exit(x, f.ux, cx * l, (cx + 1.0) * l);
        let ty = axis_exit(y, f.uy, cy * l, (cy + 1.0) * l);
        self.crossings[i] = Crossings { tx: self.s_now + tx, ty: self.s_now + ty };
    }

    /// The 3 x 3 cells around disk i with their periodic shifts.
    #[inline(always)]
    pub(super) fn block(&self, i: usize) -> [(u32, f64, f64); 9] {
        let d = &self.disks[i];
        let (cols, rows) = (&self.cols[d.cx as usize], &self.rows[d.cy as usize]);
        std::array::from_fn(|k| {
            let ((col, sx), (row, sy)) = (cols[k % 3], rows[k / 3]);
            (row + col, sx, sy)
        })
    }

    /// Disk i crosses into the next cell along x (`X`) or y; its flight is
    /// unchanged, so only the wrap of its reference point, its cell and the
    /// next crossing along that axis change.
    pub(super) fn cross<const X: bool>(&mut self, i: usize) {
        self.stats.crossings += 1;
        let m = self.m as u16;
        let (d, f) = (&mut self.disks[i], &mut self.flights[i]);
        let old_cell = d.cy as usize * self.m + d.cx as usize;
        let (coord, u, cell) = if X { (&mut f.x0, f.ux, &mut d.cx) } else { (&mut f.y0, f.uy, &mut d.cy) };
        // Arithmetic, not branches: the direction is a coin toss per crossing.
        let up = (u > 0.0) as i32;
        let mut next = *cell as i32 + 2 * up - 1;
        let wrap = (next < 0) as i32 - (next == m as i32) as i32;
        next += wrap * m as i32;
        *coord += wrap as f64 * self.side;
        *cell = next as u16;
        let (cx, cy) = (d.cx as usize, d.cy as usize);
        let c = &mut self.crossings[i];
        if X {
            c.tx += self.cell_side / u.abs();
        } else {
            c.ty += self.cell_side / u.abs();
        }
        self.cells.relink(old_cell, cy * self.m + cx, i);
        // Only the row or column of cells that just became adjacent can hold
        // partners not yet predicted; the disk itself is never in it.
        let mut p = self.probe(i);
        let lead = 2 * up as usize;
        let cells: [(u32, f64, f64); 3] = if X {
            let (col, sx) = self.cols[cx][lead];
            self.rows[cy].map(|(row, sy)| (row + col, sx, sy))
        } else {
            let (row, sy) = self.rows[cy][lead];
            self.cols[cx].map(|(col, sx)| (row + col, sx, sy))
        };
        self.scan(&mut p, &cells);
        self.store_probe(&p);
    }
}

#[cfg(test)]
mod tests {
    use super::{CellLists, GATHER_STRIDE};
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    #[test]
    fn cell_lists_match_reference_under_random_moves() {
        let (n_cells, n_disks) = (6, 40);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let mut cells = CellLists::new(n_cells, n_disks);
        let mut reference = vec![Vec::new(); n_cells];
        // Cell 0 gets 10 disks: more than a stride of 8 holds.
        let mut cell_of: Vec<usize> =
            (0..n_disks).map(|i| if i < 10 { 0 } else { rng.random_range(0..n_cells) }).collect();
        for (i, &c) in cell_of.iter().enumerate() {
            cells.insert(c, i);
            reference[c].push(i as u32);
        }
        assert!(cells.stride > GATHER_STRIDE, "stride {} did not grow", cells.stride);
        for step in 0..20_000 {
            let i = rng.random_range(0..n_disks);
            let to = rng.random_range(0..n_cells);
            let from = cell_of[i];
            cells.relink(from, to, i);
            reference[from].retain(|&k| k != i as u32);
            reference[to].push(i as u32);
            cell_of[i] = to;
            if step % 97 == 0 {
                for (c, expected) in reference.iter().enumerate() {
                    let mut got = cells.members(c).to_vec();
                    let mut want = expected.clone();
                    got.sort_unstable();
                    want.sort_unstable();
                    assert_eq!(got, want, "cell {c} at step {step}");
                }
            }
        }
    }
}
