//! The DSMC state after a whole step, for exact checkpoints (see
//! `crate::checkpoint`): particles in storage order, per-cell bounds and
//! remainders, the drift of the last streaming pass, the counters and the
//! random generator's 256-bit state.

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

use super::{DsmcEngine, Particle};
use crate::checkpoint::{EngineState, Reader, StateKind, Writer, bad, check_same_config};
use crate::dsmc::{CollisionScheme, DsmcConfig, DsmcStats};
use crate::{Density, EngineError, Restitution};

/// The DSMC engine's state between two steps.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct DsmcState {
    cfg: DsmcConfig,
    particles: Vec<Particle>,
    g_max: Vec<f64>,
    remainder: Vec<f64>,
    drift: (f64, f64),
    rng: [u8; 32],
    stats: DsmcStats,
}

fn encode_config(cfg: &DsmcConfig, w: &mut Writer) {
    w.u64(cfg.n_particles as u64);
    w.f64(cfg.density.get());
    w.f64(cfg.alpha.get());
    w.f64(cfg.omega0);
    w.u64(cfg.seed);
    w.f64(cfg.f);
    w.u64(cfg.cells_per_side as u64);
    w.f64(cfg.dt);
    w.u8(match cfg.scheme {
        CollisionScheme::Paper => 0,
        CollisionScheme::Ntc => 1,
    });
    w.bool(cfg.force);
    w.bool(cfg.remove_drift);
}

fn describe_config(cfg: &DsmcConfig) -> String {
    format!(
        "DSMC N = {}, density = {}, alpha = {}, omega0 = {}, seed = {}, f = {}, cells = {} x {}, dt = {}, collisions = {}, force = {}, remove drift = {}",
        cfg.n_particles,
        cfg.density.get(),
        cfg.alpha.get(),
        cfg.omega0,
        cfg.seed,
        cfg.f,
        cfg.cells_per_side,
        cfg.cells_per_side,
        cfg.dt,
        cfg.scheme,
        cfg.force,
        cfg.remove_drift
    )
}

impl DsmcState {
    pub(crate) fn describe(&self) -> String {
        describe_config(&self.cfg)
    }

    /// About the size of the encoded state, to size the buffer once.
    pub(crate) fn encoded_len_hint(&self) -> usize {
        self.particles.len() * 32 + self.g_max.len() * 16 + 160
    }

    pub(crate) fn encode_config(&self, w: &mut Writer) {
        encode_config(&self.cfg, w);
    }

    pub(crate) fn encode(&self, w: &mut Writer) {
        let s = &self.stats;
        for v in [s.n_fictive, s.steps, s.particle_steps, s.collisions, s.candidates, s.acceptance_bound_raises] {
            w.u64(v);
        }
        w.u64(s.candidate_cap_hits);
        w.f64(s.elapsed);
        w.f64(s.sqrt_temperature_time);
        w.f64(self.drift.0);
        w.f64(self.drift.1);
        w.buf.extend_from_slice(&self.rng);
        w.u64(self.particles.len() as u64);
        for p in &self.particles {
            for v in [p.x, p.y, p.vx, p.vy] {
                w.f64(v);
            }
        }
        w.u64(self.g_max.len() as u64);
        for (&g, &rem) in self.g_max.iter().zip(&self.remainder) {
            w.f64(g);
            w.f64(rem);
        }
    }

    pub(crate) fn decode_config(r: &mut Reader<'_>) -> Result<DsmcState, EngineError> {
        let n_particles = r.u64("n")?;
        let n_particles = usize::try_from(n_particles).map_err(|_| bad(n_particles, "n does not fit this machine"))?;
        let density = Density::new(r.f64("density")?)?;
        let alpha = Restitution::new(r.f64("alpha")?)?;
        let omega0 = r.f64("omega0")?;
        let seed = r.u64("seed")?;
        let f = r.f64("f")?;
        let cells = r.u64("cells")?;
        let cells_per_side = usize::try_from(cells).map_err(|_| bad(cells, "cells does not fit this machine"))?;
        let dt = r.f64("dt")?;
        let scheme = match r.u8("collision scheme")? {
            0 => CollisionScheme::Paper,
            1 => CollisionScheme::Ntc,
            v => return Err(bad(v, "collision scheme must be 0 (paper) or 1 (ntc)")),
        };
        let cfg = DsmcConfig {
            n_particles,
            density,
            alpha,
            omega0,
            seed,
            f,
            cells_per_side,
            dt,
            scheme,
            force: r.bool("force")?,
            remove_drift: r.bool("remove drift")?,
            // Which modes are sampled is not dynamics: a checkpoint restores
            // into an engine that keeps its own.
            shells: crate::Shells::ONE,
        };
        cfg.validate().map_err(|e| bad("DSMC configuration", format!("a valid configuration: {e}")))?;
        Ok(DsmcState {
            cfg,
            particles: Vec::new(),
            g_max: Vec::new(),
            remainder: Vec::new(),
            drift: (0.0, 0.0),
            rng: [0; 32],
            stats: DsmcStats::default(),
        })
    }

    pub(crate) fn decode_state(&mut self, r: &mut Reader<'_>) -> Result<(), EngineError> {
        let mut c = [0u64; 7];
        for (v, what) in c.iter_mut().zip([
            "fictive particles",
            "steps",
            "particle steps",
            "collisions",
            "candidates",
            "bound raises",
            "cap hits",
        ]) {
            *v = r.u64(what)?;
        }
        self.stats = DsmcStats {
            n_fictive: c[0],
            steps: c[1],
            particle_steps: c[2],
            collisions: c[3],
            candidates: c[4],
            acceptance_bound_raises: c[5],
            candidate_cap_hits: c[6],
            elapsed: r.finite("elapsed time")?,
            sqrt_temperature_time: r.finite("temperature integral")?,
        };
        self.drift = (r.finite("drift x")?, r.finite("drift y")?);
        for b in self.rng.iter_mut() {
            *b = r.u8("random generator state")?;
        }
        let n_fictive = self.cfg.n_fictive();
        if self.stats.n_fictive != n_fictive as u64 {
            return Err(bad(self.stats.n_fictive, format!("the counters must be for f N = {n_fictive} particles")));
        }
        let n = r.count("particles", 32)?;
        if n != n_fictive {
            return Err(bad(n, format!("the state must hold f N = {n_fictive} particles")));
        }
        // Finite is all the next step needs: it wraps any finite position.
        self.particles = Vec::with_capacity(n);
        for _ in 0..n {
            let p = Particle { x: r.finite("x")?, y: r.finite("y")?, vx: r.finite("v_x")?, vy: r.finite("v_y")? };
            self.particles.push(p);
        }
        let n_cells = r.count("cells", 16)?;
        let m = self.cfg.cells_per_side;
        if n_cells != m * m {
            return Err(bad(n_cells, format!("the state must hold {} cells", m * m)));
        }
        for _ in 0..n_cells {
            let g = r.finite("acceptance bound")?;
            if g <= 0.0 {
                return Err(bad(g, "acceptance bounds must be > 0"));
            }
            self.g_max.push(g);
            self.remainder.push(r.finite("remainder")?);
        }
        Ok(())
    }
}

impl DsmcEngine {
    /// The state between two steps (always exact).
    pub(super) fn snapshot(&self) -> EngineState {
        EngineState(StateKind::Dsmc(Box::new(DsmcState {
            cfg: self.cfg.clone(),
            particles: self.p.clone(),
            g_max: self.g_max.clone(),
            remainder: self.remainder.clone(),
            drift: self.drift,
            rng: self.rng.state(),
            stats: self.stats,
        })))
    }

    /// Replaces the state by a snapshot of an engine with the same
    /// configuration.
    pub(super) fn restore(&mut self, state: &EngineState) -> Result<(), EngineError> {
        let s = match &state.0 {
            StateKind::Dsmc(s) => s,
            StateKind::Md(s) => {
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
        self.p.copy_from_slice(&s.particles);
        self.g_max.copy_from_slice(&s.g_max);
        self.remainder.copy_from_slice(&s.remainder);
        self.drift = s.drift;
        self.rng = Xoshiro256PlusPlus::from_seed(s.rng);
        self.stats = s.stats;
        Ok(())
    }
}
