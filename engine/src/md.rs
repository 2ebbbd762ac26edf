//! Event-driven molecular dynamics of inelastic hard disks in the stationary
//! representation of the homogeneous cooling state (docs/physics.md sections 2, 3).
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
//! e^{omega0 tau}, docs/physics.md 4b) and re-predicts every event, since all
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
//! docs/benchmarks-log.md, "MD engine", for the measurements behind that default). Cells
//! are fixed-stride arrays (count, then members), not linked lists; a scan
//! copies the members of all its cells into one list first, so its pair loop
//! has a single, mispredicted, exit, and a branch-free first pass picks the
//! pairs that approach and meet instead of branching on the coin-toss sign of
//! the approach speed. Crossings are most of the events, so the cost is in
//! crossings, mispredicted branches and cache misses rather than in
//! instructions or the queue (profiles: docs/benchmarks-log.md, "Notes moved
//! from the engine's code comments").
//!
//! # Sampling
//!
//! `sample` needs e^{i k x} and e^{i k y} for every disk. They come from the
//! table-and-polynomial phases shared with DSMC (`crate::phase`: within
//! ~5e-16 of `sin_cos` per term, no data-dependent branch); on CPUs with
//! AVX2 the phases of a block of disks are computed together in 4-wide
//! registers, with the same values and the sums in disk order, so both
//! paths give the same bits.
//!
//! # Layout
//!
//! This file holds the engine's state, its construction, the event loop
//! (`step`, `advance_to`) and the rebase. Each part a performance change
//! usually touches alone has a file of its own under `md/`: `config.rs`
//! (the parameters and their validation), `cells.rs` (the cell grid, the
//! cell lists, crossings), `pairs.rs` (the per-disk records, pair
//! prediction, the scans and the collision rule), `guard.rs` (the collapse
//! guard and the diagnostics it reports), `sample.rs` (the sample),
//! `queue.rs` (the calendar queue) and `snapshot.rs` (checkpoints).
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

use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

mod cells;
mod config;
mod guard;
mod pairs;
mod queue;
mod sample;
mod snapshot;

use cells::{CellLists, Crossings, GATHER_STRIDE, Line, cells_per_side, wrap};
pub use config::{CollisionRescan, DEFAULT_CELL_OCCUPANCY, DEFAULT_REBASE_INTERVAL, MdConfig};
use guard::GUARD_CHECK_EVENTS;
pub use guard::{COLLAPSE_PREFIX, COLLAPSE_RATE_FACTOR, COLLAPSE_SLACK_PER_DISK, HOMOGENEOUS_TEMPERATURE_RANGE};
use pairs::{CANDIDATE_CAPACITY, Disk, Flight, GATHER_CAPACITY, SHIFT_TABLE};
use queue::CalendarQueue;
pub(crate) use snapshot::MdState;

use crate::EngineError;
use crate::driver::{Engine, StateSample};
use crate::modes::ModeSet;
use crate::phase::Phase;
use crate::units::{Units, V_TH};

const NO_PARTNER: u32 = u32::MAX;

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

/// Bucket width of the calendar queue in units of the mean time between
/// events (widths of 1 to 4 cost about the same: docs/benchmarks-log.md, "MD engine").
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
    /// The vectors beyond shell 1 that the samples carry.
    modes: ModeSet,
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
    /// Pairs of a scan that approach and meet (and of the second disk of
    /// a shared collision rescan).
    candidates: Box<[u16; CANDIDATE_CAPACITY]>,
    candidates_other: Box<[u16; CANDIDATE_CAPACITY]>,
    /// The probe's image next to each cell of a scan. Kept between scans
    /// (only the entries of the current scan's cells are read), so that a
    /// scan does not clear 256 bytes first.
    shifts: [(f64, f64); SHIFT_TABLE],
    /// The same for the second disk of a shared collision rescan.
    shifts_other: [(f64, f64); SHIFT_TABLE],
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
            modes: ModeSet::new(cfg.shells),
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
            candidates_other: Box::new([0; CANDIDATE_CAPACITY]),
            shifts: [(0.0, 0.0); SHIFT_TABLE],
            shifts_other: [(0.0, 0.0); SHIFT_TABLE],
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
        // t*, so the doubled work is a small share of a run.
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

    /// Event-queue key updates since creation (or the last checkpoint
    /// restore), and how many of them moved the disk to another bucket:
    /// diagnostics for the cost model, not part of the state.
    pub fn queue_updates(&self) -> (u64, u64) {
        (self.queue.sets, self.queue.relinks)
    }

    /// Box side L in sigma.
    pub fn box_side(&self) -> f64 {
        self.side
    }

    /// Cells per side of the cell grid.
    pub fn cells_per_side(&self) -> usize {
        self.m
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
        // registers (the same bits). Baseline x86-64 takes the scalar path: its
        // 2-wide registers do not make blocks pay (docs/benchmarks-log.md, "Notes
        // moved from the engine's code comments").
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
