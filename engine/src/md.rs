//! Event-driven molecular dynamics of inelastic hard disks in the stationary
//! representation of the homogeneous cooling state (physics.md sections 2, 3).
//!
//! # Integration
//!
//! Between collisions the stationary representation has dv/dtau = omega0 v.
//! With u = v e^{-omega0 tau} and the internal clock ds = e^{omega0 tau} dtau
//! the disks move on straight lines with constant u, and the collision rule
//! (2.1), being linear in the velocities, acts on u unchanged. So this engine
//! runs plain free-flight inelastic dynamics in s and converts:
//! tau = ln(1 + omega0 s) / omega0, v = u (1 + omega0 s). Every `rebase`
//! folds the factor (1 + omega0 s) into u, resets s to 0 and accumulates tau,
//! which keeps event times and velocities O(1). A rebase also removes the
//! centre-of-mass velocity (rounding noise would otherwise grow as
//! e^{omega0 tau}, physics.md 4b) and re-predicts every event, since all
//! trajectories changed.
//!
//! # Events
//!
//! Each disk keeps two predictions: its best known collision (time, partner,
//! the partner's collision count at prediction) and its next cell crossings
//! along x and y. The earliest is its key in a calendar queue (`queue`,
//! O(1) per update and per minimum). A collision prediction is stale when
//! the partner has collided since (counts differ); a stale event makes the
//! disk rescan its 3 x 3 cells. A cell crossing scans only the 3 newly
//! adjacent cells: partners in the cells the disk stays next to were scanned
//! before and their predictions kept, and a pair at contact always sits in
//! adjacent cells because cells are at least sigma wide. A crossing changes
//! no trajectory, so it moves neither the disk's reference point (only the
//! periodic wrap shifts it) nor needs a division: the next crossing along
//! the same axis is one cell time later.
//!
//! # Cells
//!
//! The gas is dilute (n sigma^2 = 0.01: about 0.01 disks in a sigma x sigma
//! cell), so the cell side is chosen for cost, not for contact: by default
//! about [`DEFAULT_CELL_OCCUPANCY`] disks per cell on average (see
//! BENCHMARKS.md for the measurement behind that default). Cells are
//! fixed-stride arrays (count, then members), not linked lists; a scan
//! copies the members of all its cells into one list first, so its pair loop
//! has a single, mispredicted, exit, and a branch-free first pass picks the
//! pairs that approach and meet instead of branching on the coin-toss sign
//! of the approach speed. With about 9
//! crossings per collision the cost is dominated by crossings, mispredicted
//! branches and cache misses, not by instructions or the queue
//! (BENCHMARKS.md).
//!
//! # Sampling
//!
//! `sample` needs sin and cos of k x and k y for every disk; the library
//! sin_cos branches on its argument's range and quadrant, so the calls are
//! made in order of the phase (128 disks at a time) and summed in disk
//! order: the same values and the same sums, with far fewer mispredicted
//! branches (BENCHMARKS.md).
//!
//! # Robustness
//!
//! An overlapping pair that approaches collides at once; an overlapping pair
//! that recedes is left alone. Overlaps beyond rounding are counted in
//! [`MdStats::overlaps`] and must stay zero.
//!
//! # Collapse and clustering guard
//!
//! Every `advance_to` stops with the collapse error
//! ([`crate::EngineError::is_collapse`]) instead of hanging or returning
//! garbage, in two cases. (1) The collisions (or events) of the advance
//! exceed [`COLLAPSE_RATE_FACTOR`] = 100 times what the Enskog rate at the
//! temperature of the last rebase predicts, plus 100 per disk: inelastic
//! collapse (infinitely many collisions in finite time) passes any such
//! bound, a dense cluster at finite temperature does not (the constant's
//! docs give the reasoning). Checked every 4096 events, so the cost is a
//! counter. (2) With omega0 > 0, the kinetic temperature at the end of an
//! advance is outside [`HOMOGENEOUS_TEMPERATURE_RANGE`] = [0.1, 10] T0:
//! the stationary representation keeps T_g near T0 only while the gas is
//! homogeneous; once clusters or the shear mode grow (beyond the critical
//! size, or at strong inelasticity and density) the disks outside the
//! clusters heat as e^{2 omega0 tau} and T_g runs away. The temperature is
//! the energy at the last rebase minus the tracked collisional losses
//! since, times the clock's growth: O(1), no pass over the disks. Both
//! messages give the largest cell occupancy against the mean
//! ([`MdEngine::clustering`], 5 to 7 for a homogeneous gas at N = 1000).
//! Measured outcomes are in STABILITY.md.
//!
//! # Checkpoints
//!
//! [`crate::Engine::save_state`] is Some right after a rebase, where the
//! whole continuation follows from the disks, the cell lists in their
//! member order, the clock offset and the counters; `restore_state` puts
//! those back and runs the same full re-prediction as the rebase did. See
//! `crate::checkpoint` for why this is exact and what it costs.

use std::hint::select_unpredictable;

use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

mod queue;
mod snapshot;

use queue::CalendarQueue;
pub(crate) use snapshot::MdState;

use crate::driver::{Engine, StateSample};
use crate::phase::{BATCH, Phase};
use crate::units::{Units, V_TH};
use crate::{Density, EngineError, Restitution};

/// Default mean number of disks per MD cell (cell side = sqrt(occupancy / n)).
pub const DEFAULT_CELL_OCCUPANCY: f64 = 1.0;

/// Default interval between rebases of the internal clock, in t*.
pub const DEFAULT_REBASE_INTERVAL: f64 = 5.0;

/// Relative overlap beyond which a pair counts as overlapping (rounding is
/// about 1e-15 relative at O(1) coordinates; 1e-9 leaves a wide margin).
const OVERLAP_TOLERANCE: f64 = 1e-9;

const NO_PARTNER: u32 = u32::MAX;

/// Collapse guard: an `advance_to` fails once the gas has done more than this
/// many times the collisions (and events) that the Enskog rate at the
/// current temperature predicts for the interval, plus
/// [`COLLAPSE_SLACK_PER_DISK`] per disk.
///
/// Why 100: the Enskog rate per disk is chi(n) n sigma sqrt(4 pi T / m).
/// A cluster raises it locally by its density (at most ~115 times
/// n sigma^2 = 0.01, hexagonal packing) times its chi, but clustered
/// regions are also colder (they dissipate more), and only part of the gas
/// is in them; a whole-gas rate 100 times the dilute one at the global
/// temperature is beyond any cluster at finite temperature. Inelastic
/// collapse (infinitely many collisions in finite time, McNamara and Young)
/// passes any finite bound, so it is caught after a bounded amount of work
/// instead of hanging the event loop.
pub const COLLAPSE_RATE_FACTOR: f64 = 100.0;

/// Collisions (and events) per disk always allowed in one `advance_to`, so
/// short intervals with few expected collisions cannot trip the guard.
pub const COLLAPSE_SLACK_PER_DISK: f64 = 100.0;

/// Start of the message of the collapse error (see
/// [`crate::EngineError::is_collapse`]).
pub const COLLAPSE_PREFIX: &str = "inelastic collapse or clustering";

/// Range of T_g / T0 outside which a run with omega0 > 0 stops at a rebase
/// (the second half of the collapse guard). In the stationary
/// representation the anti-drag restores what the collisions take, so the
/// steady T_g stays near T0 (0.8 to 1.05 in every stable case measured,
/// STABILITY.md). Once clusters form, the disks outside them collide
/// rarely while the anti-drag heats every disk as e^{2 omega0 tau}: T_g
/// runs away (measured: 10^3 T0 within 20 t* at alpha = 0.3, N = 4000,
/// above the critical size), and the samples no longer describe a
/// homogeneous state. A factor 10 either way is far outside any
/// fluctuation of a homogeneous gas of a few hundred disks or more.
pub const HOMOGENEOUS_TEMPERATURE_RANGE: (f64, f64) = (0.1, 10.0);

/// Events between two checks of the collapse guard.
const GUARD_CHECK_EVENTS: u64 = 4096;

/// Limits of one `advance_to` (see [`MdEngine::collapse_guard`]).
#[derive(Debug, Clone, Copy)]
struct CollapseGuard {
    /// Internal-clock span of the advance.
    ds: f64,
    /// The same span in t*.
    dtau: f64,
    /// Expected collisions per disk per unit of s (Enskog).
    per_disk: f64,
    /// Largest number of collisions and of events allowed.
    collisions: f64,
    events: f64,
}

/// Cells per side of the grid for a validated configuration: about
/// `cell_occupancy` disks per cell, cells at least sigma wide, at least 3.
fn cells_per_side(cfg: &MdConfig) -> usize {
    let density = cfg.density.get();
    let side = Units::box_side(cfg.n_particles, density);
    let target_side = (cfg.cell_occupancy / density).sqrt().max(1.0);
    ((side / target_side).floor() as usize).clamp(3, u16::MAX as usize)
}

/// Enskog pair correlation at contact for hard disks (Henderson):
/// chi = (1 - 7 phi / 16) / (1 - phi)^2 with phi = pi n sigma^2 / 4.
fn enskog_chi(density: f64) -> f64 {
    let phi = std::f64::consts::PI * density / 4.0;
    (1.0 - 7.0 * phi / 16.0) / ((1.0 - phi) * (1.0 - phi))
}

/// Parameters of an MD run.
#[derive(Debug, Clone, PartialEq)]
pub struct MdConfig {
    /// Number of disks N (>= 2).
    pub n_particles: usize,
    /// Area density n sigma^2.
    pub density: Density,
    /// Restitution coefficient alpha.
    pub alpha: Restitution,
    /// Anti-drag rate omega0, in 1 / t* (from kinetic theory; 0 when elastic).
    pub omega0: f64,
    /// Seed of the initial state.
    pub seed: u64,
    /// Mean disks per cell; the cell side follows from it and the density.
    pub cell_occupancy: f64,
    /// Interval between clock rebases (and centre-of-mass removals), in t*.
    pub rebase_interval: f64,
    /// Remove the centre-of-mass velocity at every rebase (physics.md 4b).
    /// Only conservation tests turn this off.
    pub remove_drift: bool,
}

impl MdConfig {
    /// Validated configuration with default cell occupancy and rebase interval.
    pub fn new(n_particles: usize, density: f64, alpha: f64, omega0: f64, seed: u64) -> Result<Self, EngineError> {
        let cfg = MdConfig {
            n_particles,
            density: Density::new(density)?,
            alpha: Restitution::new(alpha)?,
            omega0,
            seed,
            cell_occupancy: DEFAULT_CELL_OCCUPANCY,
            rebase_interval: DEFAULT_REBASE_INTERVAL,
            remove_drift: true,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks the fields that the types do not.
    pub fn validate(&self) -> Result<(), EngineError> {
        if self.n_particles < 2 {
            return Err(EngineError::invalid("n", self.n_particles, "must be at least 2"));
        }
        if self.n_particles > (u32::MAX / 2) as usize {
            return Err(EngineError::invalid("n", self.n_particles, format!("must be at most {}", u32::MAX / 2)));
        }
        if !(self.omega0.is_finite() && self.omega0 >= 0.0) {
            return Err(EngineError::invalid("omega0", self.omega0, "must be a finite number >= 0"));
        }
        if !(self.cell_occupancy.is_finite() && self.cell_occupancy > 0.0) {
            return Err(EngineError::invalid("cell-occupancy", self.cell_occupancy, "must be > 0"));
        }
        if !(self.rebase_interval.is_finite() && self.rebase_interval > 0.0) {
            return Err(EngineError::invalid("rebase-interval", self.rebase_interval, "must be > 0"));
        }
        let side = Units::box_side(self.n_particles, self.density.get());
        if side < 3.0 {
            return Err(EngineError::invalid(
                "n",
                self.n_particles,
                format!(
                    "box side L = sqrt(N / density) = {side:.3} sigma; at least 3 sigma is needed (raise n or lower density)"
                ),
            ));
        }
        Ok(())
    }
}

/// Counters of what the engine did, for diagnostics and benchmarks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MdStats {
    /// Collisions performed.
    pub collisions: u64,
    /// Cell crossings processed (including periodic wraps).
    pub crossings: u64,
    /// Collision events found stale when they came due.
    pub stale_events: u64,
    /// Pair predictions computed.
    pub predictions: u64,
    /// Clock rebases (each with a centre-of-mass removal).
    pub rebases: u64,
    /// Pairs found overlapping beyond rounding.
    pub overlaps: u64,
}

/// A disk's free flight, all that a pair test reads: the position is
/// (x0 + ux s, y0 + uy s) at internal time s. 32 bytes, two to a cache line:
/// the flights of N = 1000 disks fit in 32 KB, half of what whole disk
/// records took, and the first touch of a partner's line was the largest
/// single stall of the pair loop (BENCHMARKS.md).
#[derive(Debug, Clone, Copy)]
#[repr(align(32))]
struct Flight {
    /// Position extrapolated back to s = 0 along the current velocity (set
    /// at each collision, shifted by the box side at a periodic wrap;
    /// crossings do not move it).
    x0: f64,
    y0: f64,
    /// Velocity in the internal clock (constant between collisions).
    ux: f64,
    uy: f64,
}

impl Flight {
    /// Position at internal time s.
    #[inline(always)]
    fn at(&self, s: f64) -> (f64, f64) {
        (self.x0 + self.ux * s, self.y0 + self.uy * s)
    }
}

/// The rest of a disk: its best known collision, collision count and cell
/// (read by offers, stale checks and crossings, not by pair tests).
#[derive(Debug, Clone, Copy)]
struct Disk {
    /// Best known collision: time, partner, partner's count at prediction.
    coll_t: f64,
    partner: u32,
    partner_count: u32,
    /// Collisions this disk took part in (stale-event detection).
    count: u32,
    /// Cell coordinates (kept apart: an integer division per event to
    /// split a flat index showed up in profiles).
    cx: u16,
    cy: u16,
}

/// Next cell crossings of a disk, stepped incrementally: after a crossing
/// along x the next one along x is one cell time (cell side / |u_x|) later
/// and the one along y is unchanged. (Storing the cell times as well saved
/// the division but not time, and made the array twice as large.)
#[derive(Debug, Clone, Copy)]
struct Crossings {
    tx: f64,
    ty: f64,
}

impl Crossings {
    #[inline(always)]
    fn next(&self) -> f64 {
        self.tx.min(self.ty)
    }
}

/// The moving side of a scan: disk `i` at s_now and its best collision so
/// far, kept in registers while cells are scanned.
#[derive(Debug, Clone, Copy)]
struct Probe {
    i: usize,
    x: f64,
    y: f64,
    ux: f64,
    uy: f64,
    count: u32,
    best_t: f64,
    best_k: u32,
    best_count: u32,
}

/// A neighbour column or row: its index (rows premultiplied by the number of
/// cells per side) and the periodic shift to add to coordinates in it.
type Line = (u32, f64);

/// Cell lists as fixed-stride arrays: cell c owns `slots[c * stride ..
/// (c + 1) * stride]`, whose first entry is the number of disks and the rest
/// their indices. A scan reads one contiguous run (no pointer chase); the
/// stride doubles when a cell fills up, so any clustering is handled.
#[derive(Debug, Clone)]
struct CellLists {
    stride: usize,
    slots: Vec<u32>,
    /// Position of each disk within its cell's run.
    pos: Vec<u32>,
}

impl CellLists {
    fn new(n_cells: usize, n_disks: usize) -> Self {
        let stride = GATHER_STRIDE;
        CellLists { stride, slots: vec![0; n_cells * stride], pos: vec![0; n_disks] }
    }

    #[inline(always)]
    fn members(&self, cell: usize) -> &[u32] {
        let base = cell * self.stride;
        let len = self.slots[base] as usize;
        &self.slots[base + 1..base + 1 + len]
    }

    #[inline]
    fn insert(&mut self, cell: usize, i: usize) {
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
    fn relink(&mut self, from: usize, to: usize, i: usize) {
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
    fn grow(&mut self) {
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
const GATHER_STRIDE: usize = 8;

/// Largest cell stride for which scans gather with fixed-size copies (cells
/// reach 8 or more disks within a few t* at occupancy 1, so 16 is the usual
/// stride in a run).
const MAX_GATHER_STRIDE: usize = 32;

/// Capacity of the gather lists: 9 cells of up to 31 disks, plus one block
/// of slack because every copy moves a whole block.
const GATHER_CAPACITY: usize = 9 * (MAX_GATHER_STRIDE - 1) + MAX_GATHER_STRIDE;

/// Capacity of a scan's list of meeting pairs: a power of two at least
/// GATHER_CAPACITY, so that a masked index needs no bounds check.
const CANDIDATE_CAPACITY: usize = GATHER_CAPACITY.next_power_of_two();

/// Size of a scan's table of periodic shifts (9 cells), a power of two.
const SHIFT_TABLE: usize = 16;

/// Bucket width of the calendar queue in units of the mean time between
/// events (measured: see BENCHMARKS.md).
const QUEUE_BUCKET_EVENTS: f64 = 2.0;

/// Calendar buckets per disk (the ring then spans about this many times the
/// mean time between two events of one disk).
const QUEUE_BUCKETS_PER_DISK: usize = 2;

/// The event-driven MD engine.
#[derive(Debug, Clone)]
pub struct MdEngine {
    cfg: MdConfig,
    units: Units,
    side: f64,
    inv_side: f64,
    /// e^{i 2 pi x / L} for the samples.
    phase: Phase,
    /// Cells per side.
    m: usize,
    cell_side: f64,
    /// (1 + alpha) / 2.
    restitution_factor: f64,
    /// omega0 in internal time units.
    omega: f64,
    flights: Vec<Flight>,
    disks: Vec<Disk>,
    crossings: Vec<Crossings>,
    cells: CellLists,
    /// Neighbour columns of each column and neighbour rows of each row.
    cols: Vec<[Line; 3]>,
    rows: Vec<[Line; 3]>,
    queue: CalendarQueue,
    /// Scratch lists of a scan: candidate disks and the index of their cell.
    gather_disk: Box<[u32; GATHER_CAPACITY]>,
    gather_cell: Box<[u8; GATHER_CAPACITY]>,
    /// Pairs of a scan that approach and meet.
    candidates: Box<[u16; CANDIDATE_CAPACITY]>,
    /// The probe's image next to each cell of a scan. Kept between scans
    /// (only the entries of the current scan's cells are read), so that a
    /// scan does not clear 256 bytes first.
    shifts: [(f64, f64); SHIFT_TABLE],
    /// Internal clock now, since the last rebase.
    s_now: f64,
    /// Physical time (internal units) at the last rebase.
    tau_base: f64,
    stats: MdStats,
    /// (1 - alpha^2) / 4: energy lost per collision over (s . v_ij)^2.
    loss_factor: f64,
    /// Kinetic energy lost in collisions since creation, in T0 (physical
    /// velocities, all disks together).
    energy_dissipated: f64,
    /// Sums over disks of |u_x| + |u_y| and of |u|^2 at the last full
    /// prediction (rebase): the event and collision rates the collapse
    /// guard compares with.
    rate_abs_u: f64,
    rate_u2: f64,
    /// Energy of u lost in collisions since the last full prediction, so
    /// that the temperature is known at any time without a pass over the
    /// disks: E_u = rate_u2 / 2 - u_energy_lost.
    u_energy_lost: f64,
    /// True when the state is exactly what a rebase leaves (every disk at
    /// s = 0, every prediction rebuilt from scratch): the points where a
    /// checkpoint is exact.
    synced: bool,
}

impl MdEngine {
    /// Builds the initial state: uniform random non-overlapping positions,
    /// Gaussian velocities at T0 with the total momentum removed.
    pub fn new(cfg: &MdConfig) -> Result<Self, EngineError> {
        cfg.validate()?;
        let n = cfg.n_particles;
        let density = cfg.density.get();
        let units = Units::new(density);
        let side = Units::box_side(n, density);
        let m = cells_per_side(cfg);
        let cell_side = side / m as f64;
        debug_assert!(cell_side >= 1.0);
        let line = |c: usize, scale: usize| -> [Line; 3] {
            [-1isize, 0, 1].map(|d| {
                let (w, shift) = wrap(c as isize + d, m as isize, side);
                ((w as usize * scale) as u32, shift)
            })
        };
        let mut engine = MdEngine {
            cfg: cfg.clone(),
            units,
            side,
            inv_side: 1.0 / side,
            phase: Phase::new(side),
            m,
            cell_side,
            restitution_factor: 0.5 * (1.0 + cfg.alpha.get()),
            omega: cfg.omega0 / units.t_star,
            flights: Vec::with_capacity(n),
            disks: Vec::with_capacity(n),
            crossings: vec![Crossings { tx: f64::INFINITY, ty: f64::INFINITY }; n],
            cells: CellLists::new(m * m, n),
            cols: (0..m).map(|c| line(c, 1)).collect(),
            rows: (0..m).map(|c| line(c, m)).collect(),
            queue: CalendarQueue::new(n, QUEUE_BUCKETS_PER_DISK * n),
            gather_disk: Box::new([0; GATHER_CAPACITY]),
            gather_cell: Box::new([0; GATHER_CAPACITY]),
            candidates: Box::new([0; CANDIDATE_CAPACITY]),
            shifts: [(0.0, 0.0); SHIFT_TABLE],
            s_now: 0.0,
            tau_base: 0.0,
            stats: MdStats::default(),
            loss_factor: 0.25 * (1.0 - cfg.alpha.get() * cfg.alpha.get()),
            energy_dissipated: 0.0,
            rate_abs_u: 0.0,
            rate_u2: 0.0,
            u_energy_lost: 0.0,
            synced: false,
        };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(cfg.seed);
        engine.place(&mut rng)?;
        engine.remove_mean_velocity();
        engine.predict_all();
        engine.synced = true;
        Ok(engine)
    }

    /// Random sequential placement with the cell grid as overlap index.
    fn place(&mut self, rng: &mut Xoshiro256PlusPlus) -> Result<(), EngineError> {
        let n = self.cfg.n_particles;
        let max_attempts = 1000 * n as u64 + 10_000;
        let mut attempts = 0u64;
        while self.disks.len() < n {
            attempts += 1;
            if attempts > max_attempts {
                return Err(EngineError::PlacementFailed { n_particles: n, density: self.cfg.density.get(), attempts });
            }
            let x = rng.random::<f64>() * self.side;
            let y = rng.random::<f64>() * self.side;
            let cx = ((x / self.cell_side) as usize).min(self.m - 1);
            let cy = ((y / self.cell_side) as usize).min(self.m - 1);
            let free = self.rows[cy].iter().all(|&(row, sy)| {
                self.cols[cx].iter().all(|&(col, sx)| {
                    self.cells.members((row + col) as usize).iter().all(|&k| {
                        let d = &self.flights[k as usize];
                        let (dx, dy) = (d.x0 + sx - x, d.y0 + sy - y);
                        dx * dx + dy * dy >= 1.0
                    })
                })
            });
            if !free {
                continue;
            }
            let i = self.disks.len();
            let ux: f64 = rng.sample(StandardNormal);
            let uy: f64 = rng.sample(StandardNormal);
            // Placed at s = 0, so x0 is the position.
            self.flights.push(Flight { x0: x, y0: y, ux, uy });
            self.disks.push(Disk {
                coll_t: f64::INFINITY,
                partner: NO_PARTNER,
                partner_count: 0,
                count: 0,
                cx: cx as u16,
                cy: cy as u16,
            });
            self.cells.insert(cy * self.m + cx, i);
        }
        Ok(())
    }

    /// Subtracts the mean of u from every disk (total momentum to rounding).
    /// Only at s = 0, where x0 is the position whatever the velocity.
    fn remove_mean_velocity(&mut self) {
        debug_assert_eq!(self.s_now, 0.0);
        let n = self.flights.len() as f64;
        let (sx, sy) = self.flights.iter().fold((0.0, 0.0), |(a, b), d| (a + d.ux, b + d.uy));
        let (mx, my) = (sx / n, sy / n);
        for d in &mut self.flights {
            d.ux -= mx;
            d.uy -= my;
        }
    }

    /// Next cell crossings of disk i from scratch: after a collision or a
    /// rebase, when u changed.
    #[inline]
    fn predict_crossings(&mut self, i: usize) {
        let (d, f) = (&self.disks[i], &self.flights[i]);
        let (x, y) = f.at(self.s_now);
        let (cx, cy) = (d.cx as f64, d.cy as f64);
        let l = self.cell_side;
        let tx = axis_exit(x, f.ux, cx * l, (cx + 1.0) * l);
        let ty = axis_exit(y, f.uy, cy * l, (cy + 1.0) * l);
        self.crossings[i] = Crossings { tx: self.s_now + tx, ty: self.s_now + ty };
    }

    #[inline(always)]
    fn probe(&self, i: usize) -> Probe {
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
    fn store_probe(&mut self, p: &Probe) {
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
    fn scan(&mut self, p: &mut Probe, cells: &[(u32, f64, f64)]) {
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
    fn scan_gathered<const S: usize>(&mut self, p: &mut Probe, cells: &[(u32, f64, f64)]) {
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
        // Pass 1, branch-free: which pairs approach and meet (few do). It
        // keeps only their list positions; pass 2 recomputes the same
        // numbers from the same inputs for those few. Slices and masked
        // indices keep bounds checks out of this loop, whose instruction
        // count is most of a scan's cost (measured, BENCHMARKS.md).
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

    /// Forgets disk i's collision prediction and rescans its 3 x 3 cells.
    fn rescan(&mut self, i: usize) {
        let mut p = self.probe(i);
        p.best_t = f64::INFINITY;
        p.best_k = NO_PARTNER;
        let cells = self.block(i);
        self.scan(&mut p, &cells);
        // The disk's own cell counted it once.
        self.stats.predictions -= 1;
        self.store_probe(&p);
    }

    /// The 3 x 3 cells around disk i with their periodic shifts.
    #[inline(always)]
    fn block(&self, i: usize) -> [(u32, f64, f64); 9] {
        let d = &self.disks[i];
        let (cols, rows) = (&self.cols[d.cx as usize], &self.rows[d.cy as usize]);
        std::array::from_fn(|k| {
            let ((col, sx), (row, sy)) = (cols[k % 3], rows[k / 3]);
            (row + col, sx, sy)
        })
    }

    /// Re-predicts every event from scratch (after a rebase).
    fn predict_all(&mut self) {
        // Bucket width: the mean time between events, estimated from the
        // crossing rate sum (|u_x| + |u_y|) / l (crossings are most events).
        self.rate_abs_u = self.flights.iter().map(|d| d.ux.abs() + d.uy.abs()).sum::<f64>();
        self.rate_u2 = self.flights.iter().map(|d| d.ux * d.ux + d.uy * d.uy).sum::<f64>();
        self.u_energy_lost = 0.0;
        let rate = self.rate_abs_u / self.cell_side;
        let width = if rate > 0.0 { QUEUE_BUCKET_EVENTS / rate } else { 1.0 };
        self.queue.reset(self.s_now, width);
        for i in 0..self.disks.len() {
            let d = &mut self.disks[i];
            d.coll_t = f64::INFINITY;
            d.partner = NO_PARTNER;
            self.predict_crossings(i);
            self.queue.set(i, self.crossings[i].next());
        }
        // Each pair is predicted from both sides; a rebase happens every few
        // t*, so the doubled work is a small share (see BENCHMARKS.md).
        for i in 0..self.disks.len() {
            let mut p = self.probe(i);
            let cells = self.block(i);
            self.scan(&mut p, &cells);
            self.stats.predictions -= 1;
            self.store_probe(&p);
        }
    }

    /// Processes the earliest event if it is not after `s_limit`; returns
    /// false when there is none.
    #[inline]
    fn step(&mut self, s_limit: f64) -> bool {
        let (i, t) = self.queue.min();
        if t > s_limit {
            return false;
        }
        self.s_now = t;
        let d = &self.disks[i];
        let c = &self.crossings[i];
        if d.coll_t <= c.next() {
            let j = d.partner as usize;
            if self.disks[j].count != d.partner_count {
                self.stats.stale_events += 1;
                self.rescan(i);
            } else {
                self.collide(i, j);
            }
        } else if c.tx <= c.ty {
            self.cross::<true>(i);
        } else {
            self.cross::<false>(i);
        }
        true
    }

    fn collide(&mut self, i: usize, j: usize) {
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
        self.rescan(i);
        self.rescan(j);
    }

    /// Disk i crosses into the next cell along x (`X`) or y; its flight is
    /// unchanged, so only the wrap of its reference point, its cell and the
    /// next crossing along that axis change.
    fn cross<const X: bool>(&mut self, i: usize) {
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

    /// Brings every disk to s_now, folds (1 + omega s) into u, resets the
    /// clock, removes the mean velocity and re-predicts all events.
    fn rebase(&mut self) {
        let s = self.s_now;
        let growth = 1.0 + self.omega * s;
        for f in &mut self.flights {
            (f.x0, f.y0) = f.at(s);
            f.ux *= growth;
            f.uy *= growth;
        }
        self.tau_base += self.tau_of(s);
        self.s_now = 0.0;
        if self.cfg.remove_drift {
            self.remove_mean_velocity();
        }
        self.predict_all();
        self.stats.rebases += 1;
        self.synced = true;
    }

    /// Limits on the collisions and events of one `advance_to` over `ds` of
    /// the internal clock, from the Enskog rate at the temperature of the
    /// last rebase (see [`COLLAPSE_RATE_FACTOR`]).
    fn collapse_guard(&self, ds: f64) -> CollapseGuard {
        let n = self.disks.len() as f64;
        let density = self.cfg.density.get();
        // Temperature of u at the last rebase: T = <|u|^2> / 2 (m = 1, the
        // mean is removed); the Enskog frequency per disk is
        // chi n sigma sqrt(4 pi T / m) (physics.md section 4, times chi).
        let t_u = (self.rate_u2 / (2.0 * n)).max(0.0);
        let per_disk = enskog_chi(density) * density * (4.0 * std::f64::consts::PI * t_u).sqrt();
        let expected_collisions = 0.5 * n * per_disk * ds.max(0.0);
        let expected_crossings = self.rate_abs_u / self.cell_side * ds.max(0.0);
        let slack = COLLAPSE_SLACK_PER_DISK * n;
        CollapseGuard {
            ds,
            dtau: (self.tau_of(self.s_now + ds.max(0.0)) - self.tau_of(self.s_now)) / self.units.t_star,
            per_disk,
            collisions: COLLAPSE_RATE_FACTOR * expected_collisions + slack,
            // Each collision is one event plus about one stale event.
            events: COLLAPSE_RATE_FACTOR * (3.0 * expected_collisions + expected_crossings) + 3.0 * slack,
        }
    }

    /// Fails with the collapse error when the collisions or events since
    /// `start` exceed the guard's limits.
    fn check_guard(&self, guard: &CollapseGuard, events: u64, start: u64) -> Result<(), EngineError> {
        let collisions = self.stats.collisions - start;
        if (collisions as f64) <= guard.collisions && (events as f64) <= guard.events {
            return Ok(());
        }
        let n = self.disks.len() as f64;
        // Both rates over the whole interval (the collisions seen so far
        // give a lower bound on the rate).
        let dtau = guard.dtau.max(f64::MIN_POSITIVE);
        let expected = guard.per_disk * guard.ds / dtau;
        let seen = 2.0 * collisions as f64 / n / dtau;
        Err(EngineError::Numerical {
            tau: self.tau(),
            what: format!(
                "{COLLAPSE_PREFIX}: {collisions} collisions and {events} events in an advance of {:.4} t*, \
                 over {COLLAPSE_RATE_FACTOR} times the Enskog rate ({expected:.3} collisions per particle per t* \
                 expected at the temperature of the last rebase, at least {seen:.1} seen); largest cell holds {} \
                 disks, {:.1} times the mean; alpha = {}, density = {}, N = {} are beyond what this event-driven \
                 dynamics can run (raise alpha, lower the density or N)",
                guard.dtau,
                self.max_cell_occupancy(),
                self.clustering(),
                self.cfg.alpha.get(),
                self.cfg.density.get(),
                self.disks.len(),
            ),
        })
    }

    /// Fails with the collapse error when, with omega0 > 0, the kinetic
    /// temperature now (from the energy at the last rebase minus what the
    /// collisions took since, times the clock's growth: O(1), no pass over
    /// the disks) is outside [`HOMOGENEOUS_TEMPERATURE_RANGE`]. Checked at
    /// the end of every `advance_to`, so no sample outside it is ever
    /// taken.
    fn check_homogeneous(&self) -> Result<(), EngineError> {
        let g = 1.0 + self.omega * self.s_now;
        let t = (0.5 * self.rate_u2 - self.u_energy_lost) * g * g / self.disks.len() as f64;
        let (lo, hi) = HOMOGENEOUS_TEMPERATURE_RANGE;
        if self.omega == 0.0 || (lo..=hi).contains(&t) {
            return Ok(());
        }
        Err(EngineError::Numerical {
            tau: self.tau(),
            what: format!(
                "{COLLAPSE_PREFIX}: T_g = {t:.4e} T0, outside [{lo}, {hi}] T0: the homogeneous state is lost \
                 (the stationary representation keeps T_g near T0 only while the gas stays homogeneous); \
                 largest cell holds {} disks, {:.1} times the mean; alpha = {}, density = {}, N = {} \
                 (raise alpha, lower the density or N)",
                self.max_cell_occupancy(),
                self.clustering(),
                self.cfg.alpha.get(),
                self.cfg.density.get(),
                self.disks.len(),
            ),
        })
    }

    /// Largest number of disks in one cell right now.
    pub fn max_cell_occupancy(&self) -> usize {
        (0..self.m * self.m).map(|c| self.cells.members(c).len()).max().unwrap_or(0)
    }

    /// Clustering indicator: the largest cell occupancy over the mean
    /// (N / cells). For a homogeneous gas it is the maximum of about
    /// N / occupancy Poisson counts, 5 to 7 at N = 1000 and the default
    /// occupancy of 1; clusters raise it.
    pub fn clustering(&self) -> f64 {
        let mean = self.disks.len() as f64 / (self.m * self.m) as f64;
        self.max_cell_occupancy() as f64 / mean
    }

    /// Kinetic energy lost in collisions since creation, in T0, summed over
    /// all disks (physical velocities): each collision adds
    /// (1 - alpha^2) / 4 (s . v_ij)^2.
    pub fn energy_dissipated(&self) -> f64 {
        self.energy_dissipated
    }

    /// Physical time elapsed (internal units) at internal clock s.
    #[inline]
    fn tau_of(&self, s: f64) -> f64 {
        if self.omega == 0.0 { s } else { (self.omega * s).ln_1p() / self.omega }
    }

    /// Internal clock reading after physical time dtau (internal units).
    #[inline]
    fn s_of(&self, dtau: f64) -> f64 {
        if self.omega == 0.0 { dtau } else { (self.omega * dtau).exp_m1() / self.omega }
    }

    /// Counters of the work done so far.
    pub fn stats(&self) -> MdStats {
        self.stats
    }

    /// Box side L in sigma.
    pub fn box_side(&self) -> f64 {
        self.side
    }

    /// Cells per side of the cell grid.
    pub fn cells_per_side(&self) -> usize {
        self.m
    }

    /// Number of pairs closer than sigma (1 - 1e-9) right now, by an
    /// O(N^2) check independent of the cell lists (for tests).
    pub fn count_overlaps_brute_force(&self) -> usize {
        let pos = self.positions_now();
        let mut count = 0;
        for i in 0..pos.len() {
            for j in i + 1..pos.len() {
                let mut dx = pos[i].0 - pos[j].0;
                let mut dy = pos[i].1 - pos[j].1;
                dx -= self.side * (dx / self.side).round();
                dy -= self.side * (dy / self.side).round();
                if dx * dx + dy * dy < 1.0 - OVERLAP_TOLERANCE {
                    count += 1;
                }
            }
        }
        count
    }

    /// Positions (sigma) at the current time.
    pub fn positions_now(&self) -> Vec<(f64, f64)> {
        self.flights.iter().map(|f| f.at(self.s_now)).collect()
    }

    /// Velocities in units of v_th at the current time.
    pub fn velocities_now(&self) -> Vec<(f64, f64)> {
        let g = (1.0 + self.omega * self.s_now) / V_TH;
        self.flights.iter().map(|d| (d.ux * g, d.uy * g)).collect()
    }

    /// Kinetic energy per disk in units of T0 (sum of v^2 / 2 over N).
    pub fn kinetic_energy_per_particle(&self) -> f64 {
        let g = 1.0 + self.omega * self.s_now;
        let sum: f64 = self.flights.iter().map(|d| d.ux * d.ux + d.uy * d.uy).sum();
        0.5 * sum * g * g / self.disks.len() as f64
    }
}

/// Predicts the probe against disk k (coordinates shifted by (sx, sy)): an
/// overlapping, approaching pair collides now; a receding pair (nbb <= 0) or
/// one that misses (disc <= 0) never. Each side keeps the prediction if it
/// beats its own best (k's event key is lowered when it does). Returns 1 if
/// the pair overlaps beyond rounding. The probe's own disk is rejected as
/// receding (r = v = 0).
///
/// Selects, not branches: the sign of nbb is a coin toss, so a branch on it
/// is mispredicted for about half the pairs; computing the square root and
/// division for every pair costs more instructions but less time once the
/// scans are gathered (measured, BENCHMARKS.md). Only the rare "this beats a
/// best" tests branch.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn offer(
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
fn accept(p: &mut Probe, k: u32, t: f64, disks: &mut [Disk], queue: &mut CalendarQueue) {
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
fn pair_terms(p: &Probe, b: &Flight, (qx, qy): (f64, f64), s_now: f64) -> (f64, f64, f64) {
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

/// Wraps a cell coordinate and returns the shift to add to a coordinate of a
/// disk in that cell to get its image next to the unwrapped cell.
#[inline]
fn wrap(c: isize, m: isize, side: f64) -> (isize, f64) {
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
fn axis_exit(x: f64, u: f64, lo: f64, hi: f64) -> f64 {
    if u > 0.0 {
        ((hi - x) / u).max(0.0)
    } else if u < 0.0 {
        ((lo - x) / u).max(0.0)
    } else {
        f64::INFINITY
    }
}

impl MdEngine {
    /// [`Engine::sample`] one disk at a time.
    fn sample_scalar(&self) -> StateSample {
        // e^{i k_m x} by the table-and-polynomial phases shared with DSMC
        // (within ~5e-16 of sin_cos per term, no data-dependent branch):
        // sampling with the library sin_cos was about a quarter of the time
        // of a run sampling every 0.1 t* (BENCHMARKS.md).
        let g = (1.0 + self.omega * self.s_now) / V_TH;
        let (mut wr, mut wi, mut wyr, mut wyi) = (0.0, 0.0, 0.0, 0.0);
        let (mut px, mut py, mut v2) = (0.0, 0.0, 0.0);
        for d in &self.flights {
            let (x, y) = d.at(self.s_now);
            let (cx, sx) = self.phase.cis(x);
            let (cy, sy) = self.phase.cis(y);
            let (vx, vy) = (d.ux * g, d.uy * g);
            wr += vy * cx;
            wi += vy * sx;
            wyr += vx * cy;
            wyi += vx * sy;
            px += vx;
            py += vy;
            v2 += vx * vx + vy * vy;
        }
        let n = self.disks.len() as f64;
        // T = m <|v - v_mean|^2> / 2 in 2D; v is in v_th = sqrt(2 T0), so
        // T / T0 = <|v - v_mean|^2>_{v_th units}.
        let temperature = v2 / n - (px * px + py * py) / (n * n);
        StateSample { w: (wr, wi), wy: (wyr, wyi), temperature, momentum: (px * px + py * py).sqrt() / n }
    }

    /// [`Engine::sample`] with the phases of [`BATCH`] disks at a time,
    /// compiled for AVX2: the same values and sums in the same order as
    /// [`MdEngine::sample_scalar`], bit for bit.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn sample_avx2(&self) -> StateSample {
        let g = (1.0 + self.omega * self.s_now) / V_TH;
        let (mut wr, mut wi, mut wyr, mut wyi) = (0.0, 0.0, 0.0, 0.0);
        let (mut px, mut py, mut v2) = (0.0, 0.0, 0.0);
        let (mut xs, mut ys) = ([0.0; BATCH], [0.0; BATCH]);
        let (mut cxs, mut sxs, mut cys, mut sys) = ([0.0; BATCH], [0.0; BATCH], [0.0; BATCH], [0.0; BATCH]);
        for block in self.flights.chunks(BATCH) {
            for (k, d) in block.iter().enumerate() {
                (xs[k], ys[k]) = d.at(self.s_now);
            }
            self.phase.cis_batch(&xs, &mut cxs, &mut sxs);
            self.phase.cis_batch(&ys, &mut cys, &mut sys);
            for (k, d) in block.iter().enumerate() {
                let (vx, vy) = (d.ux * g, d.uy * g);
                wr += vy * cxs[k];
                wi += vy * sxs[k];
                wyr += vx * cys[k];
                wyi += vx * sys[k];
                px += vx;
                py += vy;
                v2 += vx * vx + vy * vy;
            }
        }
        let n = self.disks.len() as f64;
        let temperature = v2 / n - (px * px + py * py) / (n * n);
        StateSample { w: (wr, wi), wy: (wyr, wyi), temperature, momentum: (px * px + py * py).sqrt() / n }
    }
}

impl Engine for MdEngine {
    fn n_particles(&self) -> usize {
        self.disks.len()
    }

    fn tau(&self) -> f64 {
        (self.tau_base + self.tau_of(self.s_now)) / self.units.t_star
    }

    fn advance_to(&mut self, tau: f64) -> Result<(), EngineError> {
        let dtau = tau * self.units.t_star - self.tau_base;
        let s_target = self.s_of(dtau);
        if s_target.is_nan() || s_target < self.s_now {
            if (s_target - self.s_now).abs() <= 1e-12 * self.s_now.abs().max(1.0) {
                return Ok(());
            }
            return Err(EngineError::Numerical {
                tau: self.tau(),
                what: format!("advance_to({tau}) goes back in time"),
            });
        }
        let guard = self.collapse_guard(s_target - self.s_now);
        let start = self.stats.collisions;
        let mut events = 0u64;
        while self.step(s_target) {
            events += 1;
            if events.is_multiple_of(GUARD_CHECK_EVENTS) {
                self.check_guard(&guard, events, start)?;
            }
        }
        self.check_guard(&guard, events, start)?;
        if events > 0 || s_target != self.s_now {
            self.synced = false;
        }
        self.s_now = s_target;
        if dtau >= self.cfg.rebase_interval * self.units.t_star {
            self.rebase();
        }
        self.check_homogeneous()
    }

    fn sample(&self) -> StateSample {
        // With AVX2 the phases of a block of disks at a time, in 4-wide
        // registers (the same bits; with baseline x86-64's 2-wide ones the
        // blocks did not pay, BENCHMARKS.md).
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked on the line above).
            #[allow(unsafe_code)]
            return unsafe { self.sample_avx2() };
        }
        self.sample_scalar()
    }

    fn collisions(&self) -> u64 {
        self.stats.collisions
    }

    fn collisions_per_particle(&self) -> f64 {
        2.0 * self.stats.collisions as f64 / self.disks.len() as f64
    }

    fn overlaps(&self) -> u64 {
        self.stats.overlaps
    }

    fn save_state(&self) -> Option<crate::EngineState> {
        self.snapshot()
    }

    fn restore_state(&mut self, state: &crate::EngineState) -> Result<(), EngineError> {
        self.restore(state)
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
