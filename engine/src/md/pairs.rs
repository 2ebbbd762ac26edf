//! Pair prediction and the collision rule: the per-disk records a pair test
//! reads, the scans of neighbour cells (gathered, branch-free first pass),
//! and the inelastic collision (2.1) in the internal clock.

use std::hint::select_unpredictable;

use super::queue::CalendarQueue;
use super::{CollisionRescan, MdEngine, NO_PARTNER};

/// Relative overlap beyond which a pair counts as overlapping (rounding is
/// about 1e-15 relative at O(1) coordinates; 1e-9 leaves a wide margin).
pub(super) const OVERLAP_TOLERANCE: f64 = 1e-9;

/// A disk's free flight, all that a pair test reads: the position is
/// (x0 + ux s, y0 + uy s) at internal time s. 32 bytes, two to a cache line:
/// the flights of N = 1000 disks fit in 32 KB, and a pair test loads half
/// the bytes a whole disk record would cost it (the first touch of a
/// partner's line was the pair loop's largest stall: docs/benchmarks-log.md,
/// "Notes moved from the engine's code comments").
#[derive(Debug, Clone, Copy)]
#[repr(align(32))]
pub(super) struct Flight {
    /// Position extrapolated back to s = 0 along the current velocity (set
    /// at each collision, shifted by the box side at a periodic wrap;
    /// crossings do not move it).
    pub(super) x0: f64,
    pub(super) y0: f64,
    /// Velocity in the internal clock (constant between collisions).
    pub(super) ux: f64,
    pub(super) uy: f64,
}

impl Flight {
    /// Position at internal time s.
    #[inline(always)]
    pub(super) fn at(&self, s: f64) -> (f64, f64) {
        (self.x0 + self.ux * s, self.y0 + self.uy * s)
    }
}

/// The rest of a disk: its best known collision, collision count and cell
/// (read by offers, stale checks and crossings, not by pair tests).
#[derive(Debug, Clone, Copy)]
pub(super) struct Disk {
    /// Best known collision: time, partner, partner's count at prediction.
    pub(super) coll_t: f64,
    pub(super) partner: u32,
    pub(super) partner_count: u32,
    /// Collisions this disk took part in (stale-event detection).
    pub(super) count: u32,
    /// Cell coordinates (kept apart: splitting a flat index would cost an
    /// integer division per event).
    pub(super) cx: u16,
    pub(super) cy: u16,
}

/// The moving side of a scan: disk `i` at s_now and its best collision so
/// far, kept in registers while cells are scanned.
#[derive(Debug, Clone, Copy)]
pub(super) struct Probe {
    pub(super) i: usize,
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) ux: f64,
    pub(super) uy: f64,
    pub(super) count: u32,
    pub(super) best_t: f64,
    pub(super) best_k: u32,
    pub(super) best_count: u32,
}

/// Largest cell stride for which scans gather with fixed-size copies (cells
/// reach 8 or more disks within a few t* at occupancy 1, so 16 is the usual
/// stride in a run).
pub(super) const MAX_GATHER_STRIDE: usize = 32;

/// Capacity of the gather lists: 9 cells of up to 31 disks, plus one block
/// of slack because every copy moves a whole block.
pub(super) const GATHER_CAPACITY: usize = 9 * (MAX_GATHER_STRIDE - 1) + MAX_GATHER_STRIDE;

/// Capacity of a scan's list of meeting pairs: a power of two at least
/// GATHER_CAPACITY, so that a masked index needs no bounds check.
pub(super) const CANDIDATE_CAPACITY: usize = GATHER_CAPACITY.next_power_of_two();

/// Size of a scan's table of periodic shifts (9 cells), a power of two.
pub(super) const SHIFT_TABLE: usize = 16;

impl MdEngine {
    #[inline(always)]
    pub(super) fn probe(&self, i: usize) -> Probe {
        let (d, f) = (&self.disks[i], &self.flights[i]);
        let (x, y) = f.at(self.s_now);
        Probe {
            i,
            x,
            y,
            ux: f.ux,
            uy: f.uy,
            count: d.count,
            best_t: d.coll_t,
            best_k: d.partner,
            best_count: d.partner_count,
        }
    }

    /// Stores the probe's best collision into disk i and rekeys it.
    #[inline(always)]
    pub(super) fn store_probe(&mut self, p: &Probe) {
        let d = &mut self.disks[p.i];
        d.coll_t = p.best_t;
        d.partner = p.best_k;
        d.partner_count = p.best_count;
        let key = p.best_t.min(self.crossings[p.i].next());
        self.queue.set(p.i, key);
    }

    /// Predicts collisions of the probe with every disk of `cells` (each with
    /// the periodic shift to add to its disks' coordinates); each side keeps
    /// a prediction that beats its own best. The probe's own disk may be
    /// among them: it is rejected like any receding pair (r = v = 0).
    ///
    /// The members of all cells are first copied into one list (fixed-size
    /// block copies for the strides up to `MAX_GATHER_STRIDE`), so the pair
    /// loop has one exit instead of one per cell: cell occupancies are
    /// random, and each loop exit was a mispredicted branch.
    #[inline(always)]
    pub(super) fn scan(&mut self, p: &mut Probe, cells: &[(u32, f64, f64)]) {
        match self.cells.stride {
            8 => self.scan_gathered::<8>(p, cells),
            16 => self.scan_gathered::<16>(p, cells),
            32 => self.scan_gathered::<32>(p, cells),
            _ => {
                let s_now = self.s_now;
                let mut overlaps = 0;
                for &(cell, sx, sy) in cells {
                    let members = self.cells.members(cell as usize);
                    self.stats.predictions += members.len() as u64;
                    for &k in members {
                        overlaps += offer(p, k, &self.flights, &mut self.disks, &mut self.queue, sx, sy, s_now);
                    }
                }
                self.stats.overlaps += overlaps;
            }
        }
    }

    /// `scan` for cell stride S: copies S - 1 slots per cell (whatever the
    /// count) and advances by the count. Then two passes: a branch-free one
    /// that keeps the pairs which approach and meet (a few in ten), and one
    /// that computes their contact times (square root, division) and offers
    /// them. The same tests and formula as `offer`, without a coin-toss
    /// branch on the approach and without a square root for every pair.
    #[inline(always)]
    pub(super) fn scan_gathered<const S: usize>(&mut self, p: &mut Probe, cells: &[(u32, f64, f64)]) {
        debug_assert!(cells.len() <= 9 && S <= MAX_GATHER_STRIDE);
        let s_now = self.s_now;
        let mut n = 0;
        for (c, &(cell, _, _)) in cells.iter().enumerate() {
            let base = cell as usize * S;
            let block: &[u32; S] = self.cells.slots[base..base + S].try_into().expect("fixed stride");
            self.gather_disk[n..n + S - 1].copy_from_slice(&block[1..]);
            self.gather_cell[n..n + S - 1].fill(c as u8);
            n += block[0] as usize;
        }
        self.stats.predictions += n as u64;
        // The probe's image next to each cell (its position less the cell's
        // periodic shift), in a table the cell index is masked into (no
        // bounds check in the pair loop; one subtraction fewer per pair).
        let shifts = &mut self.shifts;
        for (c, &(_, sx, sy)) in cells.iter().enumerate() {
            shifts[c] = (p.x - sx, p.y - sy);
        }
        let shifts = &self.shifts;
        // Pass 1, branch-free: which pairs approach and meet (few do). It keeps
        // only their list positions; pass 2 recomputes the same numbers from
        // the same inputs for those few. Slices and masked indices keep bounds
        // checks out of this loop, whose instructions are most of a scan's cost
        // (docs/benchmarks-log.md, "Notes moved from the engine's code comments").
        let members = &self.gather_disk[..n];
        let in_cell = &self.gather_cell[..n];
        let flights = &self.flights;
        let hits = &mut *self.candidates;
        let mut m = 0;
        for (e, (&k, &c)) in members.iter().zip(in_cell).enumerate() {
            let (nbb, _, disc) = pair_terms(p, &flights[k as usize], shifts[c as usize & (SHIFT_TABLE - 1)], s_now);
            // Approaching (nbb > 0) and meeting (disc > 0): for an
            // approaching pair an overlap or contact (c <= 0) has
            // disc = nbb^2 - v^2 c >= nbb^2 > 0, so the test needs no c.
            // min(nbb, disc) > 0 is one compare (a NaN fails it).
            let meets = (if nbb < disc { nbb } else { disc }) > 0.0;
            hits[m & (CANDIDATE_CAPACITY - 1)] = e as u16;
            m += meets as usize;
        }
        // Pass 2: contact times and offers for the pairs that meet; an
        // overlap always meets (c < 0 while approaching), so it is counted
        // here.
        let mut overlaps = 0;
        for q in 0..m {
            let e = self.candidates[q] as usize;
            let k = self.gather_disk[e];
            let shift = shifts[self.gather_cell[e] as usize & (SHIFT_TABLE - 1)];
            let (nbb, c, disc) = pair_terms(p, &self.flights[k as usize], shift, s_now);
            overlaps += (c < -OVERLAP_TOLERANCE) as u64;
            let t = if c <= 0.0 { s_now } else { s_now + c / (disc.sqrt() + nbb) };
            accept(p, k, t, &mut self.disks, &mut self.queue);
        }
        self.stats.overlaps += overlaps;
    }

    /// Both disks of a collision forget their predictions and rescan, the
    /// way `cfg.collision_rescan` says.
    #[inline(always)]
    pub(super) fn rescan_both(&mut self, i: usize, j: usize) {
        let (a, b) = (&self.disks[i], &self.disks[j]);
        let same_cell = a.cx == b.cx && a.cy == b.cy;
        if self.cfg.collision_rescan == CollisionRescan::Shared && same_cell {
            match self.cells.stride {
                8 => return self.rescan_shared::<8>(i, j),
                16 => return self.rescan_shared::<16>(i, j),
                32 => return self.rescan_shared::<32>(i, j),
                _ => {}
            }
        }
        self.rescan(i);
        self.rescan(j);
    }

    /// `rescan(i); rescan(j)` for two disks in the same cell, whose 3 x 3
    /// blocks (with their periodic shifts) are therefore the same: one
    /// gather, and pass 1 tests each member's flight against both probes.
    /// Each member gets i's offer before j's, as in two rescans; the probes
    /// see the members in the same order. So every prediction is the same;
    /// only the order of the queue updates differs (ties alone can tell).
    /// Out of line, so that the event loop it is called from stays as the
    /// separate path compiles it.
    #[inline(never)]
    fn rescan_shared<const S: usize>(&mut self, i: usize, j: usize) {
        let mut p = self.probe(i);
        p.best_t = f64::INFINITY;
        p.best_k = NO_PARTNER;
        let mut q = self.probe(j);
        q.best_t = f64::INFINITY;
        q.best_k = NO_PARTNER;
        let cells = self.block(i);
        let s_now = self.s_now;
        let mut n = 0;
        for (c, &(cell, _, _)) in cells.iter().enumerate() {
            let base = cell as usize * S;
            let block: &[u32; S] = self.cells.slots[base..base + S].try_into().expect("fixed stride");
            self.gather_disk[n..n + S - 1].copy_from_slice(&block[1..]);
            self.gather_cell[n..n + S - 1].fill(c as u8);
            n += block[0] as usize;
        }
        // Each disk's own cell counted it once.
        self.stats.predictions += 2 * n as u64 - 2;
        for (c, &(_, sx, sy)) in cells.iter().enumerate() {
            self.shifts[c] = (p.x - sx, p.y - sy);
            self.shifts_other[c] = (q.x - sx, q.y - sy);
        }
        let (shifts_p, shifts_q) = (&self.shifts, &self.shifts_other);
        let members = &self.gather_disk[..n];
        let in_cell = &self.gather_cell[..n];
        let flights = &self.flights;
        let (hits_p, hits_q) = (&mut *self.candidates, &mut *self.candidates_other);
        let (mut mp, mut mq) = (0, 0);
        for (e, (&k, &c)) in members.iter().zip(in_cell).enumerate() {
            let f = &flights[k as usize];
            let c = c as usize & (SHIFT_TABLE - 1);
            let (nbb, _, disc) = pair_terms(&p, f, shifts_p[c], s_now);
            let meets_p = (if nbb < disc { nbb } else { disc }) > 0.0;
            let (nbb, _, disc) = pair_terms(&q, f, shifts_q[c], s_now);
            let meets_q = (if nbb < disc { nbb } else { disc }) > 0.0;
            hits_p[mp & (CANDIDATE_CAPACITY - 1)] = e as u16;
            mp += meets_p as usize;
            hits_q[mq & (CANDIDATE_CAPACITY - 1)] = e as u16;
            mq += meets_q as usize;
        }
        // Pass 2, merged in list order: at a member both disks meet, i's
        // offer goes first, as in two rescans.
        let mut overlaps = 0;
        let (mut a, mut b) = (0, 0);
        while a < mp || b < mq {
            let ea = if a < mp { self.candidates[a] as usize } else { usize::MAX };
            let eb = if b < mq { self.candidates_other[b] as usize } else { usize::MAX };
            let (probe, shifts, e) = if ea <= eb {
                a += 1;
                (&mut p, &self.shifts, ea)
            } else {
                b += 1;
                (&mut q, &self.shifts_other, eb)
            };
            let k = self.gather_disk[e];
            let shift = shifts[self.gather_cell[e] as usize & (SHIFT_TABLE - 1)];
            let (nbb, c, disc) = pair_terms(probe, &self.flights[k as usize], shift, s_now);
            overlaps += (c < -OVERLAP_TOLERANCE) as u64;
            let t = if c <= 0.0 { s_now } else { s_now + c / (disc.sqrt() + nbb) };
            accept(probe, k, t, &mut self.disks, &mut self.queue);
        }
        self.stats.overlaps += overlaps;
        self.store_probe(&p);
        self.store_probe(&q);
    }

    /// Forgets disk i's collision prediction and rescans its 3 x 3 cells.
    pub(super) fn rescan(&mut self, i: usize) {
        let mut p = self.probe(i);
        p.best_t = f64::INFINITY;
        p.best_k = NO_PARTNER;
        let cells = self.block(i);
        self.scan(&mut p, &cells);
        // The disk's own cell counted it once.
        self.stats.predictions -= 1;
        self.store_probe(&p);
    }

    pub(super) fn collide(&mut self, i: usize, j: usize) {
        let s = self.s_now;
        let (a, b) = (self.flights[i], self.flights[j]);
        let ((ax, ay), (bx, by)) = (a.at(s), b.at(s));
        // Image of j nearest to i (they are in adjacent cells, so within
        // half a box of each other whenever the box has >= 3 cells of >= 1).
        let mut rx = ax - bx;
        let mut ry = ay - by;
        rx -= self.side * (rx * self.inv_side).round();
        ry -= self.side * (ry * self.inv_side).round();
        let r = (rx * rx + ry * ry).sqrt();
        let (nx, ny) = (rx / r, ry / r);
        let vn = (a.ux - b.ux) * nx + (a.uy - b.uy) * ny;
        if vn < 0.0 {
            let g = 1.0 + self.omega * self.s_now;
            let loss = self.loss_factor * vn * vn;
            self.u_energy_lost += loss;
            self.energy_dissipated += loss * g * g;
            let q = self.restitution_factor * vn;
            // New velocities, and x0 re-anchored so that each disk is where
            // it is now on its new flight.
            let fi = &mut self.flights[i];
            fi.ux -= q * nx;
            fi.uy -= q * ny;
            fi.x0 = ax - fi.ux * s;
            fi.y0 = ay - fi.uy * s;
            let fj = &mut self.flights[j];
            fj.ux += q * nx;
            fj.uy += q * ny;
            fj.x0 = bx - fj.ux * s;
            fj.y0 = by - fj.uy * s;
            let di = &mut self.disks[i];
            di.count = di.count.wrapping_add(1);
            let dj = &mut self.disks[j];
            dj.count = dj.count.wrapping_add(1);
            self.stats.collisions += 1;
        }
        self.predict_crossings(i);
        self.predict_crossings(j);
        self.rescan_both(i, j);
    }
}

/// Predicts the probe against disk k (coordinates shifted by (sx, sy)): an
/// overlapping, approaching pair collides now; a receding pair (nbb <= 0) or
/// one that misses (disc <= 0) never. Each side keeps the prediction if it
/// beats its own best (k's event key is lowered when it does). Returns 1 if
/// the pair overlaps beyond rounding. The probe's own disk is rejected as
/// receding (r = v = 0).
///
/// Selects, not branches: the sign of nbb is a coin toss, so a branch on it is
/// mispredicted for about half the pairs; computing the square root and
/// division for every pair costs more instructions but less time once the scans
/// are gathered (docs/benchmarks-log.md, "Notes moved from the engine's code
/// comments").
/// Only the rare "this beats a best" tests branch.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn offer(
    p: &mut Probe,
    k: u32,
    flights: &[Flight],
    disks: &mut [Disk],
    queue: &mut CalendarQueue,
    sx: f64,
    sy: f64,
    s_now: f64,
) -> u64 {
    let ku = k as usize;
    // The same terms as the gathered scans compute (`pair_terms`).
    let (nbb, c, disc) = pair_terms(p, &flights[ku], (p.x - sx, p.y - sy), s_now);
    let flight = s_now + c / (disc.sqrt() + nbb);
    let flight = select_unpredictable(disc > 0.0, flight, f64::INFINITY);
    let t = select_unpredictable(c <= 0.0, s_now, flight);
    let approaching = nbb > 0.0;
    let t = select_unpredictable(approaching, t, f64::INFINITY);
    let overlap = (approaching & (c < -OVERLAP_TOLERANCE)) as u64;
    accept(p, k, t, disks, queue);
    overlap
}

/// Each side of the pair (probe, k) keeps the contact time t if it beats its
/// own best (k's event key is lowered when it does).
#[inline(always)]
pub(super) fn accept(p: &mut Probe, k: u32, t: f64, disks: &mut [Disk], queue: &mut CalendarQueue) {
    let ku = k as usize;
    let b = &mut disks[ku];
    if t < p.best_t {
        p.best_t = t;
        p.best_k = k;
        p.best_count = b.count;
    }
    if t < b.coll_t {
        b.coll_t = t;
        b.partner = p.i as u32;
        b.partner_count = p.count;
        if t < queue.key(ku) {
            queue.set(ku, t);
        }
    }
}

/// The terms of a pair prediction for probe p, whose image next to b's cell
/// is at (qx, qy), and disk b: nbb = -r . v with r = r_p - r_b and
/// v = u_p - u_b (positive when approaching), c = r^2 - 1 and the
/// discriminant nbb^2 - v^2 c.
/// The velocity difference is taken as u_b - u_p, which makes nbb the exact
/// negation of r . v (negation commutes with rounding). One function for
/// both passes of a scan, so that they agree to the bit.
#[inline(always)]
pub(super) fn pair_terms(p: &Probe, b: &Flight, (qx, qy): (f64, f64), s_now: f64) -> (f64, f64, f64) {
    let wx = b.ux - p.ux;
    let wy = b.uy - p.uy;
    let (bx, by) = b.at(s_now);
    let rx = qx - bx;
    let ry = qy - by;
    let nbb = rx * wx + ry * wy;
    let c = rx * rx + ry * ry - 1.0;
    let disc = nbb * nbb - (wx * wx + wy * wy) * c;
    (nbb, c, disc)
}
