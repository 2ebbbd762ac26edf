//! The DSMC engine: particle storage, the step, observables.

use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

use super::collide::{Cell, CellTally, paper_target};
use super::{CollisionScheme, DsmcConfig, DsmcStats, G_MAX_INITIAL, STEP_TOLERANCE};
use crate::EngineError;
use crate::driver::{Engine, StateSample};
use crate::modes::{ModeSet, PhaseBlock};
use crate::phase::{BATCH, Phase};
use crate::units::{Units, V_TH};

mod snapshot;
mod stream;

pub(crate) use snapshot::DsmcState;
use stream::{CellCounts, FlowSums, Mover, floor_index};

/// Independent counters per cell in the sort (see `DsmcEngine::sort`).
const SORT_LANES: usize = stream::LANES;

/// Cells whose `paper` collision counts are computed together before their
/// collisions (see `DsmcEngine::collide`).
const COLLIDE_BLOCK: usize = 8;

/// Exact streaming over one interval h (internal units):
/// r += v (e^{omega h} - 1) / omega, v *= e^{omega h}.
#[derive(Debug, Clone, Copy)]
struct Flight {
    displacement: f64,
    growth: f64,
}

impl Flight {
    fn new(omega: f64, h: f64) -> Self {
        if omega == 0.0 {
            Flight { displacement: h, growth: 1.0 }
        } else {
            Flight { displacement: (omega * h).exp_m1() / omega, growth: (omega * h).exp() }
        }
    }
}

/// One fictive particle: position (sigma) and velocity (internal units). Array
/// of structures on purpose: the per-step sort moves whole particles, one
/// 32-byte record per move instead of four scattered array writes (faster per
/// step than four arrays: docs/benchmarks-log.md, "Notes moved from the
/// engine's code comments"), and a collision touches one record per partner.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C, align(32))]
pub(crate) struct Particle {
    pub(crate) x: f64,
    pub(crate) y: f64,
    pub(crate) vx: f64,
    pub(crate) vy: f64,
}

/// The DSMC engine (see the [module docs](crate::dsmc) for the model and
/// every choice made).
#[derive(Debug, Clone)]
pub struct DsmcEngine {
    cfg: DsmcConfig,
    n_fictive: usize,
    f_eff: f64,
    side: f64,
    /// Cells per side M.
    m: usize,
    inv_cell_side: f64,
    /// (1 + alpha) / 2.
    restitution_factor: f64,
    /// sigma sqrt(4 pi) dt / (2 f l_c^2): `paper` target = this N~_k^2 sqrt(T_k).
    paper_rate_factor: f64,
    /// sigma dt / (f l_c^2): `ntc` candidates = this N~_k (N~_k - 1) g_max.
    ntc_pair_factor: f64,
    full_step: Flight,
    half_step: Flight,
    /// Current particles, sorted by cell; `spare` is the sort's target.
    p: Vec<Particle>,
    spare: Vec<Particle>,
    /// Cell of each particle of `p` after streaming (before the sort).
    cell_of: Vec<u32>,
    /// Particles of cell k are `p[cell_start[k]..cell_start[k + 1]]`.
    cell_start: Vec<u32>,
    /// Scratch for the sort: [`SORT_LANES`] counters per cell.
    cursor: Vec<u32>,
    g_max: Vec<f64>,
    remainder: Vec<f64>,
    /// Scratch for `paper`: collisions each cell performs this step.
    owed: Vec<u64>,
    /// Mean velocity measured in the last streaming pass (internal units).
    drift: (f64, f64),
    rng: Xoshiro256PlusPlus,
    phase: Phase,
    /// The vectors beyond shell 1 that the samples carry.
    modes: ModeSet,
    stats: DsmcStats,
}

impl DsmcEngine {
    /// Builds the initial state: uniform random positions, Gaussian
    /// velocities at T0 with the total momentum removed, sorted into cells.
    pub fn new(cfg: &DsmcConfig) -> Result<Self, EngineError> {
        cfg.validate()?;
        let n_fictive = cfg.n_fictive();
        let f_eff = cfg.effective_f();
        let density = cfg.density.get();
        let units = Units::new(density);
        let side = cfg.box_side();
        let m = cfg.cells_per_side;
        let cell_side = side / m as f64;
        let cell_area = cell_side * cell_side;
        let dt = cfg.dt * units.t_star;
        let omega = cfg.omega0 / units.t_star;
        let n_cells = m * m;
        let mut engine = DsmcEngine {
            cfg: cfg.clone(),
            n_fictive,
            f_eff,
            side,
            m,
            inv_cell_side: 1.0 / cell_side,
            restitution_factor: 0.5 * (1.0 + cfg.alpha.get()),
            paper_rate_factor: (4.0 * std::f64::consts::PI).sqrt() * dt / (2.0 * f_eff * cell_area),
            ntc_pair_factor: dt / (f_eff * cell_area),
            full_step: Flight::new(omega, dt),
            half_step: Flight::new(omega, 0.5 * dt),
            p: vec![Particle::default(); n_fictive],
            spare: vec![Particle::default(); n_fictive],
            cell_of: vec![0; n_fictive],
            cell_start: vec![0; n_cells + 1],
            cursor: vec![0; n_cells * SORT_LANES],
            g_max: vec![G_MAX_INITIAL; n_cells],
            remainder: vec![0.0; n_cells],
            owed: vec![0; n_cells],
            drift: (0.0, 0.0),
            rng: Xoshiro256PlusPlus::seed_from_u64(cfg.seed),
            phase: Phase::new(side),
            modes: ModeSet::new(cfg.shells),
            stats: DsmcStats { n_fictive: n_fictive as u64, ..DsmcStats::default() },
        };
        let rng = &mut engine.rng;
        for p in &mut engine.p {
            p.x = rng.random::<f64>() * side;
            p.y = rng.random::<f64>() * side;
            p.vx = rng.sample(StandardNormal);
            p.vy = rng.sample(StandardNormal);
        }
        let nf = n_fictive as f64;
        let mx = engine.p.iter().map(|p| p.vx).sum::<f64>() / nf;
        let my = engine.p.iter().map(|p| p.vy).sum::<f64>() / nf;
        for p in &mut engine.p {
            p.vx -= mx;
            p.vy -= my;
        }
        for i in 0..n_fictive {
            engine.cell_of[i] = engine.cell_index(engine.p[i].x, engine.p[i].y);
        }
        engine.sort();
        Ok(engine)
    }

    #[inline(always)]
    fn cell_index(&self, x: f64, y: f64) -> u32 {
        let last = self.m - 1;
        let cx = floor_index(x * self.inv_cell_side).min(last);
        let cy = floor_index(y * self.inv_cell_side).min(last);
        (cy * self.m + cx) as u32
    }

    /// Streams every particle over `flight` and sorts them by cell into
    /// `spare` (then swaps): removes the drift measured in the previous
    /// pass, moves, wraps, scales the velocity. Returns the global T_g / T0
    /// after streaming.
    ///
    /// Two passes, the counting sort fused into the streaming: the first
    /// streams each particle in place, records its cell and counts it; the
    /// second copies the particles into their sorted slots (the alternatives
    /// that cost more are listed in docs/benchmarks-log.md, "Notes moved from
    /// the engine's code comments").
    ///
    /// The particles arrive nearly sorted (most stay in their cell), so a
    /// plain counting sort increments the same counter for long runs of
    /// particles, and each increment waits for the previous one to reach
    /// memory. Particle i therefore uses one of [`SORT_LANES`] counters per
    /// cell (lane i mod SORT_LANES), which breaks the chain; within a cell
    /// the particles end up grouped by lane, a deterministic permutation
    /// that the uniform pair draws do not care about.
    // Out of line (one call per step) so that profiles show the streaming
    // and the collisions apart.
    #[inline(never)]
    fn stream_and_sort(&mut self, flight: Flight) -> f64 {
        let mover = Mover {
            drift: if self.cfg.remove_drift { self.drift } else { (0.0, 0.0) },
            displacement: flight.displacement,
            growth: flight.growth,
            side: self.side,
            inv_cell: self.inv_cell_side,
            last: self.m - 1,
            m: self.m,
        };
        if self.m == 1 {
            // One cell: no cells to find or count. The sort's permutation is
            // then fixed (lane l = the particles i = l, l + 4, ... in order),
            // so it is applied as a plain strided copy: the same order as
            // the counting sort, without its chain of increments of the
            // same four counters.
            let sums = mover.stream(&mut self.p, None);
            let n = self.n_fictive;
            let mut start = [0; SORT_LANES];
            let mut next = 0;
            for (lane, first) in start.iter_mut().enumerate() {
                *first = next;
                next += (n + SORT_LANES - 1 - lane) / SORT_LANES;
            }
            for (k, group) in self.p.chunks(SORT_LANES).enumerate() {
                for (&first, particle) in start.iter().zip(group) {
                    self.spare[first + k] = *particle;
                }
            }
            std::mem::swap(&mut self.p, &mut self.spare);
            return self.finish_stream(sums);
        }
        self.cursor.fill(0);
        let cells = CellCounts { cell_of: &mut self.cell_of, cursor: &mut self.cursor };
        let sums = mover.stream(&mut self.p, Some(cells));
        self.scatter_by_cell();
        self.finish_stream(sums)
    }

    /// Keeps the drift of a streaming pass for the next one and returns
    /// T_g / T0 from the pass's sums of u_x, u_y and |u|^2.
    fn finish_stream(&mut self, FlowSums { sx, sy, s2 }: FlowSums) -> f64 {
        let nf = self.n_fictive as f64;
        let (mean_x, mean_y) = (sx / nf, sy / nf);
        self.drift = (mean_x, mean_y);
        // Internal units: T / T0 = <|v - v_mean|^2> / 2.
        0.5 * (s2 / nf - mean_x * mean_x - mean_y * mean_y)
    }

    /// With the per-lane counts in `cursor`: places every particle in its
    /// cell's lane (stable within a lane) in `spare`, and swaps it in.
    fn scatter_by_cell(&mut self) {
        self.prefix_sums();
        let (src, dst) = (&self.p, &mut self.spare);
        for (i, (&c, particle)) in self.cell_of.iter().zip(src).enumerate() {
            let slot = &mut self.cursor[c as usize * SORT_LANES + i % SORT_LANES];
            dst[*slot as usize] = *particle;
            *slot += 1;
        }
        std::mem::swap(&mut self.p, &mut self.spare);
    }

    /// Turns the per-lane counts in `cursor` into the first slot of each
    /// lane, and sets `cell_start`.
    fn prefix_sums(&mut self) {
        let mut start = 0u32;
        for (k, lanes) in self.cursor.chunks_exact_mut(SORT_LANES).enumerate() {
            self.cell_start[k] = start;
            for count in lanes {
                let n = *count;
                *count = start;
                start += n;
            }
        }
        *self.cell_start.last_mut().expect("m_c + 1 entries") = start;
    }

    /// Counting sort of `p` by `cell_of` into `spare`, then swap (for the
    /// initial state; the steps sort in [`DsmcEngine::stream_and_sort`],
    /// with the same lanes).
    fn sort(&mut self) {
        self.cursor.fill(0);
        for (i, &c) in self.cell_of.iter().enumerate() {
            self.cursor[c as usize * SORT_LANES + i % SORT_LANES] += 1;
        }
        self.scatter_by_cell();
    }

    /// Collision phase in every cell; returns the energy dissipated per
    /// fictive particle (T0).
    #[inline(never)]
    fn collide(&mut self) -> f64 {
        let mut tally = CellTally::default();
        let rng = &mut self.rng;
        let mut rest = &mut self.p[..];
        let n_cells = self.g_max.len();
        // Cells in blocks: `paper`'s counts for a whole block first (a
        // simple loop whose summation chains of successive cells overlap),
        // then the block's collisions while its particles are still in
        // cache (counts for all cells at once lost that at f N = 1e5).
        for block in (0..n_cells).step_by(COLLIDE_BLOCK) {
            let cells = block..(block + COLLIDE_BLOCK).min(n_cells);
            if self.cfg.scheme == CollisionScheme::Paper {
                let start = self.cell_start[block] as usize;
                for k in cells.clone() {
                    let span = self.cell_start[k] as usize - start..self.cell_start[k + 1] as usize - start;
                    self.owed[k] = paper_target(&rest[span], self.paper_rate_factor, &mut self.remainder[k]);
                }
            }
            for k in cells {
                let len = (self.cell_start[k + 1] - self.cell_start[k]) as usize;
                let (particles, tail) = std::mem::take(&mut rest).split_at_mut(len);
                rest = tail;
                let mut cell = Cell { particles, g_max: &mut self.g_max[k], remainder: &mut self.remainder[k] };
                match self.cfg.scheme {
                    CollisionScheme::Paper => {
                        cell.collide_paper(rng, self.owed[k], self.restitution_factor, &mut tally)
                    }
                    CollisionScheme::Ntc => {
                        cell.collide_ntc(rng, self.ntc_pair_factor, self.restitution_factor, &mut tally)
                    }
                }
            }
        }
        self.stats.collisions += tally.collisions;
        self.stats.candidates += tally.candidates;
        self.stats.acceptance_bound_raises += tally.bound_raises;
        self.stats.candidate_cap_hits += tally.cap_hits;
        let alpha = self.cfg.alpha.get();
        0.25 * (1.0 - alpha * alpha) * tally.normal_speed2 / self.n_fictive as f64
    }

    /// One step: stream (dt/2 the first time, so that collisions sit at
    /// half-integer times), sort, collide.
    fn step(&mut self) {
        let flight = if self.stats.steps == 0 { self.half_step } else { self.full_step };
        let before = self.stream_and_sort(flight);
        let dissipated = self.collide();
        self.stats.steps += 1;
        self.stats.particle_steps += self.n_fictive as u64;
        self.stats.elapsed = self.stats.steps as f64 * self.cfg.dt;
        // The temperature a sample now reports: collisions change the
        // energy by `dissipated` and not the momentum; then the half-step
        // of flight to the reported time.
        let growth = self.half_step.growth;
        let reported = (before - dissipated) * growth * growth;
        self.stats.sqrt_temperature_time += reported.max(0.0).sqrt() * self.cfg.dt;
    }

    /// Streaming still owed to the stored particles to reach the reported
    /// time (half a step after the last collision phase).
    #[inline]
    fn pending(&self) -> Flight {
        if self.stats.steps == 0 { Flight { displacement: 0.0, growth: 1.0 } } else { self.half_step }
    }

    /// Counters of the work done so far.
    pub fn stats(&self) -> DsmcStats {
        self.stats
    }

    /// The configuration the engine was built from.
    pub fn config(&self) -> &DsmcConfig {
        &self.cfg
    }

    /// Number of fictive particles N~ = round(f N).
    pub fn n_fictive(&self) -> usize {
        self.n_fictive
    }

    /// f_eff = N~ / N.
    pub fn effective_f(&self) -> f64 {
        self.f_eff
    }

    /// Box side L in sigma.
    pub fn box_side(&self) -> f64 {
        self.side
    }

    /// Cells per side M.
    pub fn cells_per_side(&self) -> usize {
        self.m
    }

    /// Time steps done.
    pub fn steps(&self) -> u64 {
        self.stats.steps
    }

    /// Current per-cell acceptance bounds on |v_ij|, in sqrt(T0 / m)
    /// (row-major, cell cy * M + cx).
    pub fn acceptance_bounds(&self) -> &[f64] {
        &self.g_max
    }

    /// Fictive particle positions (sigma) at the reported time, in the
    /// engine's storage order (by cell). They may lie up to one half-step
    /// flight outside [0, L): the stored positions are wrapped, the
    /// half-step is added on the fly.
    pub fn positions_now(&self) -> Vec<(f64, f64)> {
        let d = self.pending().displacement;
        self.p.iter().map(|p| (p.x + p.vx * d, p.y + p.vy * d)).collect()
    }

    /// Fictive particle velocities (v_th) at the reported time, same order
    /// as [`DsmcEngine::positions_now`].
    pub fn velocities_now(&self) -> Vec<(f64, f64)> {
        let g = self.pending().growth / V_TH;
        self.p.iter().map(|p| (p.vx * g, p.vy * g)).collect()
    }

    /// Kinetic energy per fictive particle, in T0 (sum m v^2 / 2 over N~).
    pub fn kinetic_energy_per_particle(&self) -> f64 {
        let g = self.pending().growth;
        let sum: f64 = self.p.iter().map(|p| p.vx * p.vx + p.vy * p.vy).sum();
        0.5 * sum * g * g / self.n_fictive as f64
    }
}

impl DsmcEngine {
    /// [`Engine::sample`] compiled for AVX2 (the phases of a block in
    /// 4-wide registers; the same bits).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn sample_avx2(&self) -> StateSample {
        self.sample_portable()
    }

    #[inline(always)]
    fn sample_portable(&self) -> StateSample {
        let Flight { displacement: d, growth } = self.pending();
        let (mut wr, mut wi, mut wyr, mut wyi) = (0.0, 0.0, 0.0, 0.0);
        let (mut px, mut py, mut v2) = (0.0, 0.0, 0.0);
        let mut sums = self.modes.zero();
        // Phases a block at a time (vectorised, the same values as one at a
        // time); the sums stay in particle order, so the samples are the
        // same bits as with `Phase::cis` per particle.
        let (mut xs, mut ys) = ([0.0; BATCH], [0.0; BATCH]);
        let mut b = PhaseBlock::default();
        for block in self.p.chunks(BATCH) {
            for (k, p) in block.iter().enumerate() {
                xs[k] = p.x + p.vx * d;
                ys[k] = p.y + p.vy * d;
            }
            self.phase.cis_batch(&xs, &mut b.cx, &mut b.sx);
            self.phase.cis_batch(&ys, &mut b.cy, &mut b.sy);
            for (k, p) in block.iter().enumerate() {
                let (vx, vy) = (p.vx, p.vy);
                wr += vy * b.cx[k];
                wi += vy * b.sx[k];
                wyr += vx * b.cy[k];
                wyi += vx * b.sy[k];
                px += vx;
                py += vy;
                v2 += vx * vx + vy * vy;
                (b.vx[k], b.vy[k]) = (vx, vy);
            }
            self.modes.add_block(&mut sums, &mut b, block.len());
        }
        let nf = self.n_fictive as f64;
        // Velocities to v_th, and the f^{-1/2} weight of docs/physics.md 4.
        let g = growth / V_TH;
        let w_scale = g / self.f_eff.sqrt();
        let (px, py) = (px * g / nf, py * g / nf);
        let temperature = v2 * g * g / nf - (px * px + py * py);
        StateSample {
            w: (wr * w_scale, wi * w_scale),
            wy: (wyr * w_scale, wyi * w_scale),
            temperature,
            momentum: (px * px + py * py).sqrt(),
            modes: self.modes.finish(&sums, w_scale),
        }
    }
}

impl Engine for DsmcEngine {
    fn n_particles(&self) -> usize {
        self.cfg.n_particles
    }

    fn tau(&self) -> f64 {
        self.stats.steps as f64 * self.cfg.dt
    }

    /// Runs whole steps up to the last one not after `tau` (within
    /// [`STEP_TOLERANCE`] of a step, so rounding in tau / dt does not lose
    /// a step).
    fn advance_to(&mut self, tau: f64) -> Result<(), EngineError> {
        let target = (tau / self.cfg.dt + STEP_TOLERANCE).floor();
        if !(target.is_finite() && target >= self.stats.steps as f64) {
            return Err(EngineError::Numerical {
                tau: self.tau(),
                what: format!("advance_to({tau}) goes back in time"),
            });
        }
        let target = target as u64;
        while self.stats.steps < target {
            self.step();
        }
        Ok(())
    }

    fn sample(&self) -> StateSample {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked on the line above).
            #[allow(unsafe_code)]
            return unsafe { self.sample_avx2() };
        }
        self.sample_portable()
    }

    fn collisions(&self) -> u64 {
        self.stats.collisions
    }

    fn collisions_per_particle(&self) -> f64 {
        2.0 * self.stats.collisions as f64 / self.n_fictive as f64
    }

    fn save_state(&self) -> Option<crate::EngineState> {
        Some(self.snapshot())
    }

    fn restore_state(&mut self, state: &crate::EngineState) -> Result<(), EngineError> {
        self.restore(state)
    }
}
