//! The MD state at a rebase, for exact checkpoints (`crate::checkpoint`
//! explains why a rebase is where MD checkpoints are exact).

use super::{CellLists, Disk, Flight, GATHER_STRIDE, MdConfig, MdEngine, MdStats, NO_PARTNER, cells_per_side};
use crate::checkpoint::{EngineState, Reader, StateKind, Writer, bad, check_same_config};
use crate::{Density, EngineError, Restitution};

/// One disk as a checkpoint holds it (predictions are rebuilt).
#[derive(Debug, Clone, Copy, PartialEq)]
struct DiskRecord {
    x: f64,
    y: f64,
    ux: f64,
    uy: f64,
    t: f64,
    count: u32,
    /// Kept although a rebuild overwrites it whenever the disk gets a
    /// prediction: a disk left without one keeps its old value.
    partner_count: u32,
    cx: u16,
    cy: u16,
}

/// Bytes of one encoded disk.
const DISK_BYTES: usize = 5 * 8 + 2 * 4 + 2 * 2;

/// The MD engine's state right after a rebase.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct MdState {
    cfg: MdConfig,
    s_now: f64,
    tau_base: f64,
    stats: MdStats,
    energy_dissipated: f64,
    stride: u32,
    disks: Vec<DiskRecord>,
    /// Number of disks in each cell, then all cells' members in order.
    cell_len: Vec<u32>,
    members: Vec<u32>,
}

pub(super) fn encode_config(cfg: &MdConfig, w: &mut Writer) {
    w.u64(cfg.n_particles as u64);
    w.f64(cfg.density.get());
    w.f64(cfg.alpha.get());
    w.f64(cfg.omega0);
    w.u64(cfg.seed);
    w.f64(cfg.cell_occupancy);
    w.f64(cfg.rebase_interval);
    w.bool(cfg.remove_drift);
}

fn describe_config(cfg: &MdConfig) -> String {
    format!(
        "MD N = {}, density = {}, alpha = {}, omega0 = {}, seed = {}, cell occupancy = {}, rebase interval = {}, remove drift = {}",
        cfg.n_particles,
        cfg.density.get(),
        cfg.alpha.get(),
        cfg.omega0,
        cfg.seed,
        cfg.cell_occupancy,
        cfg.rebase_interval,
        cfg.remove_drift
    )
}

impl MdState {
    pub(crate) fn describe(&self) -> String {
        describe_config(&self.cfg)
    }

    /// About the size of the encoded state, to size the buffer once.
    pub(crate) fn encoded_len_hint(&self) -> usize {
        self.disks.len() * (DISK_BYTES + 4) + self.cell_len.len() * 4 + 128
    }

    pub(crate) fn encode_config(&self, w: &mut Writer) {
        encode_config(&self.cfg, w);
    }

    pub(crate) fn encode(&self, w: &mut Writer) {
        w.f64(self.s_now);
        w.f64(self.tau_base);
        let s = &self.stats;
        for v in [s.collisions, s.crossings, s.stale_events, s.predictions, s.rebases, s.overlaps] {
            w.u64(v);
        }
        w.f64(self.energy_dissipated);
        w.u32(self.stride);
        w.u64(self.disks.len() as u64);
        for d in &self.disks {
            for v in [d.x, d.y, d.ux, d.uy, d.t] {
                w.f64(v);
            }
            w.u32(d.count);
            w.u32(d.partner_count);
            w.u16(d.cx);
            w.u16(d.cy);
        }
        w.u64(self.cell_len.len() as u64);
        for &l in &self.cell_len {
            w.u32(l);
        }
        for &k in &self.members {
            w.u32(k);
        }
    }

    /// The configuration block; the state is read by `decode_state`.
    pub(crate) fn decode_config(r: &mut Reader<'_>) -> Result<MdState, EngineError> {
        let n_particles = r.u64("n")?;
        let n_particles = usize::try_from(n_particles).map_err(|_| bad(n_particles, "n does not fit this machine"))?;
        let density = Density::new(r.f64("density")?)?;
        let alpha = Restitution::new(r.f64("alpha")?)?;
        let cfg = MdConfig {
            n_particles,
            density,
            alpha,
            omega0: r.f64("omega0")?,
            seed: r.u64("seed")?,
            cell_occupancy: r.f64("cell occupancy")?,
            rebase_interval: r.f64("rebase interval")?,
            remove_drift: r.bool("remove drift")?,
            // Which modes are sampled is not dynamics: a checkpoint restores
            // into an engine that keeps its own.
            shells: crate::Shells::ONE,
            // A cost knob: either choice continues the same dynamics.
            collision_rescan: Default::default(),
        };
        cfg.validate().map_err(|e| bad("MD configuration", format!("a valid configuration: {e}")))?;
        Ok(MdState {
            cfg,
            s_now: 0.0,
            tau_base: 0.0,
            stats: MdStats::default(),
            energy_dissipated: 0.0,
            stride: 0,
            disks: Vec::new(),
            cell_len: Vec::new(),
            members: Vec::new(),
        })
    }

    /// Reads and checks the state against the configuration already read:
    /// every index in range, the cell lists a partition of the disks that
    /// agrees with each disk's cell.
    pub(crate) fn decode_state(&mut self, r: &mut Reader<'_>) -> Result<(), EngineError> {
        self.s_now = r.finite("clock")?;
        self.tau_base = r.finite("time at the last rebase")?;
        let mut c = [0u64; 6];
        for (v, what) in
            c.iter_mut().zip(["collisions", "crossings", "stale events", "predictions", "rebases", "overlaps"])
        {
            *v = r.u64(what)?;
        }
        self.stats = MdStats {
            collisions: c[0],
            crossings: c[1],
            stale_events: c[2],
            predictions: c[3],
            rebases: c[4],
            overlaps: c[5],
        };
        self.energy_dissipated = r.finite("dissipated energy")?;
        let n = self.cfg.n_particles;
        let stride = r.u32("cell stride")?;
        let largest = (n + 2).next_power_of_two().max(GATHER_STRIDE);
        if !stride.is_power_of_two() || (stride as usize) < GATHER_STRIDE || stride as usize > largest {
            return Err(bad(stride, format!("cell stride must be a power of two in [{GATHER_STRIDE}, {largest}]")));
        }
        self.stride = stride;
        let n_disks = r.count("disks", DISK_BYTES)?;
        if n_disks != n {
            return Err(bad(n_disks, format!("the state must hold N = {n} disks")));
        }
        let m = cells_per_side(&self.cfg);
        self.disks = Vec::with_capacity(n);
        for _ in 0..n {
            let d = DiskRecord {
                x: r.finite("x")?,
                y: r.finite("y")?,
                ux: r.finite("u_x")?,
                uy: r.finite("u_y")?,
                t: r.finite("reference time")?,
                count: r.u32("collision count")?,
                partner_count: r.u32("partner count")?,
                cx: r.u16("cell x")?,
                cy: r.u16("cell y")?,
            };
            if d.cx as usize >= m || d.cy as usize >= m {
                return Err(bad(format!("cell ({}, {})", d.cx, d.cy), format!("cells must be below {m} per side")));
            }
            self.disks.push(d);
        }
        let n_cells = r.count("cells", 4)?;
        if n_cells != m * m {
            return Err(bad(n_cells, format!("the state must hold {} cells", m * m)));
        }
        self.cell_len = (0..n_cells).map(|_| r.u32("cell occupancy")).collect::<Result<_, _>>()?;
        let total: u64 = self.cell_len.iter().map(|&l| l as u64).sum();
        if total != n as u64 || self.cell_len.iter().any(|&l| l >= stride) {
            return Err(bad(total, format!("cell lists must hold the N = {n} disks, fewer than {stride} per cell")));
        }
        self.members = (0..n).map(|_| r.u32("cell member")).collect::<Result<_, _>>()?;
        let mut seen = vec![false; n];
        let mut at = 0;
        for (cell, &len) in self.cell_len.iter().enumerate() {
            for &k in &self.members[at..at + len as usize] {
                let k = k as usize;
                if k >= n || seen[k] {
                    return Err(bad(k, format!("cell lists must name each of the {n} disks once")));
                }
                seen[k] = true;
                let d = &self.disks[k];
                if d.cy as usize * m + d.cx as usize != cell {
                    return Err(bad(k, format!("disk {k} is listed in cell {cell}, not in its own")));
                }
            }
            at += len as usize;
        }
        Ok(())
    }
}

impl MdEngine {
    /// The state at a rebase (None between rebases: see `crate::checkpoint`).
    pub(super) fn snapshot(&self) -> Option<EngineState> {
        if !self.synced {
            return None;
        }
        // The record keeps a position and the time it is valid at (now).
        let disks = self
            .disks
            .iter()
            .zip(&self.flights)
            .map(|(d, f)| DiskRecord {
                x: f.at(self.s_now).0,
                y: f.at(self.s_now).1,
                ux: f.ux,
                uy: f.uy,
                t: self.s_now,
                count: d.count,
                partner_count: d.partner_count,
                cx: d.cx,
                cy: d.cy,
            })
            .collect();
        let n_cells = self.m * self.m;
        let cell_len = (0..n_cells).map(|c| self.cells.members(c).len() as u32).collect();
        let members = (0..n_cells).flat_map(|c| self.cells.members(c).iter().copied()).collect();
        Some(EngineState(StateKind::Md(Box::new(MdState {
            cfg: self.cfg.clone(),
            s_now: self.s_now,
            tau_base: self.tau_base,
            stats: self.stats,
            energy_dissipated: self.energy_dissipated,
            stride: self.cells.stride as u32,
            disks,
            cell_len,
            members,
        }))))
    }

    /// Replaces the state by a snapshot of an engine with the same
    /// configuration and rebuilds the predictions as the rebase did.
    pub(super) fn restore(&mut self, state: &EngineState) -> Result<(), EngineError> {
        let s = match &state.0 {
            StateKind::Md(s) => s,
            StateKind::Dsmc(s) => {
                return Err(bad(
                    s.describe(),
                    format!(
                        "a checkpoint of this run ({}); this one is for another engine",
                        describe_config(&self.cfg)
                    ),
                ));
            }
        };
        let (mut mine, mut theirs) = (Writer::default(), Writer::default());
        encode_config(&self.cfg, &mut mine);
        encode_config(&s.cfg, &mut theirs);
        check_same_config(&mine, &theirs, s.describe(), || describe_config(&self.cfg))?;
        // x0 = x - u t is exact at a rebase, where t = 0.
        self.flights =
            s.disks.iter().map(|d| Flight { x0: d.x - d.ux * d.t, y0: d.y - d.uy * d.t, ux: d.ux, uy: d.uy }).collect();
        self.disks = s
            .disks
            .iter()
            .map(|d| Disk {
                coll_t: f64::INFINITY,
                partner: NO_PARTNER,
                partner_count: d.partner_count,
                count: d.count,
                cx: d.cx,
                cy: d.cy,
            })
            .collect();
        let stride = s.stride as usize;
        let mut cells = CellLists { stride, slots: vec![0; s.cell_len.len() * stride], pos: vec![0; s.disks.len()] };
        let mut at = 0;
        for (cell, &len) in s.cell_len.iter().enumerate() {
            let base = cell * stride;
            cells.slots[base] = len;
            for (slot, &k) in s.members[at..at + len as usize].iter().enumerate() {
                cells.slots[base + 1 + slot] = k;
                cells.pos[k as usize] = slot as u32;
            }
            at += len as usize;
        }
        self.cells = cells;
        self.s_now = s.s_now;
        self.tau_base = s.tau_base;
        self.energy_dissipated = s.energy_dissipated;
        // The same rebuild as at the rebase; its counters were already in
        // the snapshot's.
        self.predict_all();
        self.stats = s.stats;
        self.synced = true;
        Ok(())
    }
}
