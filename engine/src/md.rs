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
//! the partner's collision count at prediction) and its next cell crossing.
//! The earlier of the two is its key in a complete binary tournament tree, so
//! finding the next event is O(1) and updating a disk is O(log N). A
//! collision prediction is stale when the partner has collided since
//! (counts differ); a stale event makes the disk rescan its 3 x 3 cells. A
//! cell crossing scans only the 3 newly adjacent cells: partners in the cells
//! the disk stays next to were scanned before and their predictions kept, and
//! a pair at contact always sits in adjacent cells because cells are at least
//! sigma wide.
//!
//! # Cells
//!
//! The gas is dilute (n sigma^2 = 0.01: about 0.01 disks in a sigma x sigma
//! cell), so the cell side is chosen for cost, not for contact: by default
//! about [`DEFAULT_CELL_OCCUPANCY`] disks per cell on average (see
//! BENCHMARKS.md for the measurement behind that default).
//!
//! # Robustness
//!
//! An overlapping pair that approaches collides at once; an overlapping pair
//! that recedes is left alone. Overlaps beyond rounding are counted in
//! [`MdStats::overlaps`] and must stay zero.

use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::driver::{Engine, StateSample};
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

#[derive(Debug, Clone, Copy)]
struct Disk {
    /// Position at the disk's local time `t`.
    x: f64,
    y: f64,
    /// Velocity in the internal clock (constant between collisions).
    ux: f64,
    uy: f64,
    /// Local time (internal clock s) at which x, y are valid.
    t: f64,
    /// Collisions this disk took part in (stale-event detection).
    count: u32,
    /// Cell index cy * m + cx.
    cell: u32,
}

#[derive(Debug, Clone, Copy)]
struct Prediction {
    coll_t: f64,
    partner: u32,
    partner_count: u32,
    cross_t: f64,
    /// 0: +x, 1: -x, 2: +y, 3: -y.
    cross_dir: u8,
}

impl Prediction {
    const NONE: Prediction = Prediction {
        coll_t: f64::INFINITY,
        partner: NO_PARTNER,
        partner_count: 0,
        cross_t: f64::INFINITY,
        cross_dir: 0,
    };
    fn key(&self) -> f64 {
        self.coll_t.min(self.cross_t)
    }
}

/// Complete binary tournament tree over per-disk keys: every node holds the
/// earliest (key, disk) of its subtree, so the root is the next event.
/// Keys live in the nodes to avoid an indirection per comparison.
#[derive(Debug, Clone)]
struct Tournament {
    leaves: usize,
    tree: Vec<(f64, u32)>,
}

impl Tournament {
    fn new(n: usize) -> Self {
        let leaves = n.next_power_of_two().max(2);
        let mut tree = vec![(f64::INFINITY, 0u32); 2 * leaves];
        for i in 0..leaves {
            tree[leaves + i] = (f64::INFINITY, i as u32);
        }
        for node in (1..leaves).rev() {
            tree[node] = Self::winner(tree[2 * node], tree[2 * node + 1]);
        }
        Tournament { leaves, tree }
    }
    #[inline]
    fn winner(a: (f64, u32), b: (f64, u32)) -> (f64, u32) {
        if b.0 < a.0 { b } else { a }
    }
    /// Sets disk i's key. A decrease climbs only while it wins; an increase
    /// replays the matches on the path to the root.
    #[inline]
    fn set(&mut self, i: usize, key: f64) {
        let leaf = self.leaves + i;
        let old = self.tree[leaf].0;
        self.tree[leaf].0 = key;
        let mut node = leaf >> 1;
        if key <= old {
            while node >= 1 {
                let cur = self.tree[node];
                if cur.1 as usize == i || key < cur.0 {
                    self.tree[node] = (key, i as u32);
                    node >>= 1;
                } else {
                    break;
                }
            }
        } else {
            while node >= 1 {
                self.tree[node] = Self::winner(self.tree[2 * node], self.tree[2 * node + 1]);
                node >>= 1;
            }
        }
    }
    #[inline]
    fn min(&self) -> (usize, f64) {
        let (key, i) = self.tree[1];
        (i as usize, key)
    }
}

/// The event-driven MD engine.
#[derive(Debug, Clone)]
pub struct MdEngine {
    cfg: MdConfig,
    units: Units,
    side: f64,
    /// Cells per side.
    m: usize,
    cell_side: f64,
    /// (1 + alpha) / 2.
    restitution_factor: f64,
    /// omega0 in internal time units.
    omega: f64,
    disks: Vec<Disk>,
    pred: Vec<Prediction>,
    /// Doubly linked cell lists.
    head: Vec<u32>,
    next: Vec<u32>,
    prev: Vec<u32>,
    queue: Tournament,
    /// Internal clock now, since the last rebase.
    s_now: f64,
    /// Physical time (internal units) at the last rebase.
    tau_base: f64,
    stats: MdStats,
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
        let target_side = (cfg.cell_occupancy / density).sqrt().max(1.0);
        let m = ((side / target_side).floor() as usize).max(3);
        let cell_side = side / m as f64;
        debug_assert!(cell_side >= 1.0);
        let mut engine = MdEngine {
            cfg: cfg.clone(),
            units,
            side,
            m,
            cell_side,
            restitution_factor: 0.5 * (1.0 + cfg.alpha.get()),
            omega: cfg.omega0 / units.t_star,
            disks: Vec::with_capacity(n),
            pred: vec![Prediction::NONE; n],
            head: vec![NO_PARTNER; m * m],
            next: vec![NO_PARTNER; n],
            prev: vec![NO_PARTNER; n],
            queue: Tournament::new(n),
            s_now: 0.0,
            tau_base: 0.0,
            stats: MdStats::default(),
        };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(cfg.seed);
        engine.place(&mut rng)?;
        engine.remove_mean_velocity();
        engine.predict_all();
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
            let mut free = true;
            'scan: for (ncell, sx, sy) in self.neighbour_cells(cx, cy) {
                let mut k = self.head[ncell];
                while k != NO_PARTNER {
                    let d = &self.disks[k as usize];
                    let dx = d.x + sx - x;
                    let dy = d.y + sy - y;
                    if dx * dx + dy * dy < 1.0 {
                        free = false;
                        break 'scan;
                    }
                    k = self.next[k as usize];
                }
            }
            if !free {
                continue;
            }
            let i = self.disks.len();
            let ux: f64 = rng.sample(StandardNormal);
            let uy: f64 = rng.sample(StandardNormal);
            self.disks.push(Disk { x, y, ux, uy, t: 0.0, count: 0, cell: (cy * self.m + cx) as u32 });
            self.link(i);
        }
        Ok(())
    }

    /// The 3 x 3 block of cells around (cx, cy) with the periodic shift to
    /// add to a neighbour's coordinates.
    #[inline]
    fn neighbour_cells(&self, cx: usize, cy: usize) -> impl Iterator<Item = (usize, f64, f64)> + use<> {
        let m = self.m as isize;
        let side = self.side;
        let (cx, cy) = (cx as isize, cy as isize);
        (0..9).map(move |k| {
            let (dx, dy) = (k % 3 - 1, k / 3 - 1);
            let (nx, sx) = wrap(cx + dx, m, side);
            let (ny, sy) = wrap(cy + dy, m, side);
            ((ny * m + nx) as usize, sx, sy)
        })
    }

    fn link(&mut self, i: usize) {
        let c = self.disks[i].cell as usize;
        let h = self.head[c];
        self.next[i] = h;
        self.prev[i] = NO_PARTNER;
        if h != NO_PARTNER {
            self.prev[h as usize] = i as u32;
        }
        self.head[c] = i as u32;
    }

    fn unlink(&mut self, i: usize) {
        let c = self.disks[i].cell as usize;
        let (p, nx) = (self.prev[i], self.next[i]);
        if p != NO_PARTNER {
            self.next[p as usize] = nx;
        } else {
            self.head[c] = nx;
        }
        if nx != NO_PARTNER {
            self.prev[nx as usize] = p;
        }
    }

    /// Subtracts the mean of u from every disk (total momentum to rounding).
    fn remove_mean_velocity(&mut self) {
        let n = self.disks.len() as f64;
        let (sx, sy) = self.disks.iter().fold((0.0, 0.0), |(a, b), d| (a + d.ux, b + d.uy));
        let (mx, my) = (sx / n, sy / n);
        for d in &mut self.disks {
            d.ux -= mx;
            d.uy -= my;
        }
    }

    /// Moves disk i to the current clock.
    #[inline]
    fn bring_to_now(&mut self, i: usize) {
        let s = self.s_now;
        let d = &mut self.disks[i];
        let dt = s - d.t;
        d.x += d.ux * dt;
        d.y += d.uy * dt;
        d.t = s;
    }

    /// Time of the next cell crossing of disk i (which must be at s_now).
    #[inline]
    fn predict_crossing(&mut self, i: usize) {
        let d = self.disks[i];
        let m = self.m as u32;
        let (cx, cy) = ((d.cell % m) as f64, (d.cell / m) as f64);
        let (tx, dir_x) = axis_exit(d.x, d.ux, cx * self.cell_side, (cx + 1.0) * self.cell_side);
        let (ty, dir_y) = axis_exit(d.y, d.uy, cy * self.cell_side, (cy + 1.0) * self.cell_side);
        let p = &mut self.pred[i];
        if tx <= ty {
            p.cross_t = self.s_now + tx;
            p.cross_dir = dir_x;
        } else {
            p.cross_t = self.s_now + ty;
            p.cross_dir = 2 + dir_y;
        }
    }

    /// Predicted collision time of disks i (at s_now, at position (xi, yi))
    /// and k, with k's coordinates shifted by (sx, sy); infinity if none.
    #[inline]
    fn pair_time(&mut self, xi: f64, yi: f64, i: usize, k: usize, sx: f64, sy: f64) -> f64 {
        self.stats.predictions += 1;
        let a = &self.disks[i];
        let b = &self.disks[k];
        let dtk = self.s_now - b.t;
        let rx = xi - (b.x + b.ux * dtk + sx);
        let ry = yi - (b.y + b.uy * dtk + sy);
        let vx = a.ux - b.ux;
        let vy = a.uy - b.uy;
        let bb = rx * vx + ry * vy;
        if bb >= 0.0 {
            return f64::INFINITY;
        }
        let r2 = rx * rx + ry * ry;
        let c = r2 - 1.0;
        if c <= 0.0 {
            if c < -OVERLAP_TOLERANCE {
                self.stats.overlaps += 1;
            }
            return self.s_now;
        }
        let v2 = vx * vx + vy * vy;
        let disc = bb * bb - v2 * c;
        if disc <= 0.0 {
            return f64::INFINITY;
        }
        self.s_now + c / (-bb + disc.sqrt())
    }

    /// Offers the pair (i, k) a collision at time t: each keeps it if it is
    /// earlier than its own best collision.
    #[inline]
    fn offer(&mut self, i: usize, k: usize, t: f64) {
        if t < self.pred[i].coll_t {
            let pc = self.disks[k].count;
            let p = &mut self.pred[i];
            p.coll_t = t;
            p.partner = k as u32;
            p.partner_count = pc;
        }
        if t < self.pred[k].coll_t {
            let pc = self.disks[i].count;
            let p = &mut self.pred[k];
            let old_key = p.key();
            p.coll_t = t;
            p.partner = i as u32;
            p.partner_count = pc;
            if t < old_key {
                self.queue.set(k, t);
            }
        }
    }

    /// Scans the cells listed for collisions of disk i (which is at s_now).
    #[inline]
    fn scan_cell(&mut self, i: usize, cell: usize, sx: f64, sy: f64) {
        let (xi, yi) = (self.disks[i].x, self.disks[i].y);
        let mut k = self.head[cell];
        while k != NO_PARTNER {
            let ku = k as usize;
            if ku != i {
                let t = self.pair_time(xi, yi, i, ku, sx, sy);
                if t.is_finite() {
                    self.offer(i, ku, t);
                }
            }
            k = self.next[ku];
        }
    }

    /// Forgets disk i's collision prediction and rescans its 3 x 3 cells.
    fn rescan(&mut self, i: usize) {
        self.pred[i].coll_t = f64::INFINITY;
        self.pred[i].partner = NO_PARTNER;
        let m = self.m as u32;
        let cell = self.disks[i].cell;
        let (cx, cy) = ((cell % m) as usize, (cell / m) as usize);
        for (c, sx, sy) in self.neighbour_cells(cx, cy) {
            self.scan_cell(i, c, sx, sy);
        }
        let key = self.pred[i].key();
        self.queue.set(i, key);
    }

    /// Re-predicts every event from scratch (after a rebase).
    fn predict_all(&mut self) {
        for p in &mut self.pred {
            *p = Prediction::NONE;
        }
        for i in 0..self.disks.len() {
            self.predict_crossing(i);
        }
        // Each disk scans only the disks after it in its cells, so each pair
        // is predicted once; `offer` gives the result to both.
        let m = self.m as u32;
        for i in 0..self.disks.len() {
            let (xi, yi) = (self.disks[i].x, self.disks[i].y);
            let cell = self.disks[i].cell;
            let (cx, cy) = ((cell % m) as usize, (cell / m) as usize);
            for (c, sx, sy) in self.neighbour_cells(cx, cy) {
                let mut k = self.head[c];
                while k != NO_PARTNER {
                    let ku = k as usize;
                    if ku > i {
                        let t = self.pair_time(xi, yi, i, ku, sx, sy);
                        if t.is_finite() {
                            self.offer(i, ku, t);
                        }
                    }
                    k = self.next[ku];
                }
            }
        }
        for i in 0..self.disks.len() {
            let key = self.pred[i].key();
            self.queue.set(i, key);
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
        let p = self.pred[i];
        if p.coll_t <= p.cross_t {
            let j = p.partner as usize;
            if self.disks[j].count != p.partner_count {
                self.stats.stale_events += 1;
                self.bring_to_now(i);
                self.rescan(i);
            } else {
                self.collide(i, j);
            }
        } else {
            self.cross(i, p.cross_dir);
        }
        true
    }

    fn collide(&mut self, i: usize, j: usize) {
        self.bring_to_now(i);
        self.bring_to_now(j);
        let (a, b) = (self.disks[i], self.disks[j]);
        // Image of j nearest to i (they are in adjacent cells, so within
        // half a box of each other whenever the box has >= 3 cells of >= 1).
        let mut rx = a.x - b.x;
        let mut ry = a.y - b.y;
        rx -= self.side * (rx / self.side).round();
        ry -= self.side * (ry / self.side).round();
        let r = (rx * rx + ry * ry).sqrt();
        let (nx, ny) = (rx / r, ry / r);
        let vn = (a.ux - b.ux) * nx + (a.uy - b.uy) * ny;
        if vn < 0.0 {
            let q = self.restitution_factor * vn;
            let di = &mut self.disks[i];
            di.ux -= q * nx;
            di.uy -= q * ny;
            di.count = di.count.wrapping_add(1);
            let dj = &mut self.disks[j];
            dj.ux += q * nx;
            dj.uy += q * ny;
            dj.count = dj.count.wrapping_add(1);
            self.stats.collisions += 1;
        }
        self.predict_crossing(i);
        self.predict_crossing(j);
        self.rescan(i);
        self.rescan(j);
    }

    fn cross(&mut self, i: usize, dir: u8) {
        self.stats.crossings += 1;
        self.bring_to_now(i);
        self.unlink(i);
        let m = self.m;
        let cell = self.disks[i].cell as usize;
        let (mut cx, mut cy) = (cell % m, cell / m);
        let d = &mut self.disks[i];
        match dir {
            0 => {
                cx += 1;
                if cx == m {
                    cx = 0;
                    d.x -= self.side;
                }
            }
            1 => {
                if cx == 0 {
                    cx = m - 1;
                    d.x += self.side;
                } else {
                    cx -= 1;
                }
            }
            2 => {
                cy += 1;
                if cy == m {
                    cy = 0;
                    d.y -= self.side;
                }
            }
            _ => {
                if cy == 0 {
                    cy = m - 1;
                    d.y += self.side;
                } else {
                    cy -= 1;
                }
            }
        }
        d.cell = (cy * m + cx) as u32;
        self.link(i);
        // Only the row or column of cells that just became adjacent can hold
        // partners not yet predicted.
        let (mi, side) = (m as isize, self.side);
        let (cxi, cyi) = (cx as isize, cy as isize);
        for k in -1..=1isize {
            let (nx, ny) = match dir {
                0 => (cxi + 1, cyi + k),
                1 => (cxi - 1, cyi + k),
                2 => (cxi + k, cyi + 1),
                _ => (cxi + k, cyi - 1),
            };
            let (wx, sx) = wrap(nx, mi, side);
            let (wy, sy) = wrap(ny, mi, side);
            self.scan_cell(i, (wy * mi + wx) as usize, sx, sy);
        }
        self.predict_crossing(i);
        let key = self.pred[i].key();
        self.queue.set(i, key);
    }

    /// Brings every disk to s_now, folds (1 + omega s) into u, resets the
    /// clock, removes the mean velocity and re-predicts all events.
    fn rebase(&mut self) {
        let s = self.s_now;
        let growth = 1.0 + self.omega * s;
        for i in 0..self.disks.len() {
            self.bring_to_now(i);
            let d = &mut self.disks[i];
            d.ux *= growth;
            d.uy *= growth;
            d.t = 0.0;
        }
        self.tau_base += self.tau_of(s);
        self.s_now = 0.0;
        if self.cfg.remove_drift {
            self.remove_mean_velocity();
        }
        self.predict_all();
        self.stats.rebases += 1;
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
        self.disks
            .iter()
            .map(|d| {
                let dt = self.s_now - d.t;
                (d.x + d.ux * dt, d.y + d.uy * dt)
            })
            .collect()
    }

    /// Velocities in units of v_th at the current time.
    pub fn velocities_now(&self) -> Vec<(f64, f64)> {
        let g = (1.0 + self.omega * self.s_now) / V_TH;
        self.disks.iter().map(|d| (d.ux * g, d.uy * g)).collect()
    }

    /// Kinetic energy per disk in units of T0 (sum of v^2 / 2 over N).
    pub fn kinetic_energy_per_particle(&self) -> f64 {
        let g = 1.0 + self.omega * self.s_now;
        let sum: f64 = self.disks.iter().map(|d| d.ux * d.ux + d.uy * d.uy).sum();
        0.5 * sum * g * g / self.disks.len() as f64
    }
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

/// Time to leave [lo, hi) along one axis and the direction (0: up, 1: down).
#[inline]
fn axis_exit(x: f64, u: f64, lo: f64, hi: f64) -> (f64, u8) {
    if u > 0.0 {
        (((hi - x) / u).max(0.0), 0)
    } else if u < 0.0 {
        (((lo - x) / u).max(0.0), 1)
    } else {
        (f64::INFINITY, 0)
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
        if !(s_target >= self.s_now) {
            if (s_target - self.s_now).abs() <= 1e-12 * self.s_now.abs().max(1.0) {
                return Ok(());
            }
            return Err(EngineError::Numerical {
                tau: self.tau(),
                what: format!("advance_to({tau}) goes back in time"),
            });
        }
        while self.step(s_target) {}
        self.s_now = s_target;
        if dtau >= self.cfg.rebase_interval * self.units.t_star {
            self.rebase();
        }
        Ok(())
    }

    fn sample(&self) -> StateSample {
        let k = 2.0 * std::f64::consts::PI / self.side;
        let g = (1.0 + self.omega * self.s_now) / V_TH;
        let (mut wr, mut wi, mut wyr, mut wyi) = (0.0, 0.0, 0.0, 0.0);
        let (mut px, mut py, mut v2) = (0.0, 0.0, 0.0);
        for d in &self.disks {
            let dt = self.s_now - d.t;
            let x = d.x + d.ux * dt;
            let y = d.y + d.uy * dt;
            let (vx, vy) = (d.ux * g, d.uy * g);
            let (sx, cx) = (k * x).sin_cos();
            let (sy, cy) = (k * y).sin_cos();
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

    fn collisions(&self) -> u64 {
        self.stats.collisions
    }

    fn collisions_per_particle(&self) -> f64 {
        2.0 * self.stats.collisions as f64 / self.disks.len() as f64
    }

    fn overlaps(&self) -> u64 {
        self.stats.overlaps
    }
}
