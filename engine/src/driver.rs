//! The engine-independent run loop: relaxation, then sampling at fixed times.

use std::ops::ControlFlow;

use crate::EngineError;
use crate::checkpoint::{Checkpoint, EngineState, RunState};
use crate::modes::Modes;

/// One measurement of the system state.
///
/// Velocities are in units of v_th(0) = sqrt(2 T0 / m), so that
/// C_perp(tau) = Re <W(0) W*(tau)> needs no further normalisation
/// (docs/physics.md section 5). For DSMC the sums carry the f^{-1/2} factor of
/// docs/physics.md section 4, so `w` has the scale of an N-particle system.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Time since the start of the measurement, in t*.
    pub tau: f64,
    /// Re W_perp = Re sum_j v_{y,j} exp(i k_m x_j), in v_th.
    pub w_re: f64,
    /// Im W_perp.
    pub w_im: f64,
    /// Re of the equivalent mode sum_j v_{x,j} exp(i k_m y_j).
    pub wy_re: f64,
    /// Im of the equivalent mode.
    pub wy_im: f64,
    /// Granular temperature T_g / T0 (velocity variance about the mean).
    pub temperature: f64,
    /// Collisions since the start of the measurement (fictive-pair
    /// collisions for DSMC).
    pub collisions: u64,
    /// |total momentum| per particle, in m v_th (rounding diagnostic).
    pub momentum: f64,
    /// W of every vector of the shells 2..=S that the engine samples
    /// (empty for shell 1 only), in v_th like `w`.
    pub modes: Modes,
}

/// Instantaneous state an engine reports; the driver adds the time origin.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StateSample {
    /// W_perp (re, im) in v_th.
    pub w: (f64, f64),
    /// The transverse mode along y (re, im) in v_th.
    pub wy: (f64, f64),
    /// T_g / T0.
    pub temperature: f64,
    /// |total momentum| per particle, in m v_th.
    pub momentum: f64,
    /// The modes of the shells beyond the first.
    pub modes: Modes,
}

/// Receives samples as a run produces them. Returning `ControlFlow::Break`
/// stops the run after this sample (e.g. a cancelled job).
pub trait Observer {
    /// Called once per sample, in time order.
    fn on_sample(&mut self, sample: &Sample) -> ControlFlow<()>;

    /// Called by [`run_checkpointed`] and [`resume`] right after the sample
    /// that makes `samples_emitted` samples delivered, with a checkpoint
    /// from which [`resume`] continues at sample index `samples_emitted`,
    /// bit-identical to this run. The default ignores it.
    fn checkpoint(&mut self, samples_emitted: u64, checkpoint: &Checkpoint) {
        let _ = (samples_emitted, checkpoint);
    }
}

/// An observer that keeps every sample in memory.
#[derive(Debug, Default, Clone)]
pub struct SampleBuffer {
    /// The samples received so far.
    pub samples: Vec<Sample>,
}

impl Observer for SampleBuffer {
    fn on_sample(&mut self, sample: &Sample) -> ControlFlow<()> {
        self.samples.push(*sample);
        ControlFlow::Continue(())
    }
}

impl<F: FnMut(&Sample) -> ControlFlow<()>> Observer for F {
    fn on_sample(&mut self, sample: &Sample) -> ControlFlow<()> {
        self(sample)
    }
}

/// What both engines provide to the run loop.
pub trait Engine {
    /// Number of real particles N.
    fn n_particles(&self) -> usize;
    /// Current time since the engine was created, in t*.
    fn tau(&self) -> f64;
    /// Advances the dynamics to time `tau` (t*, >= the current time). DSMC
    /// engines may stop at the last whole time step not after `tau`.
    fn advance_to(&mut self, tau: f64) -> Result<(), EngineError>;
    /// The observables at the current time.
    fn sample(&self) -> StateSample;
    /// Collisions since creation (for DSMC: collisions between fictive
    /// particles).
    fn collisions(&self) -> u64;
    /// Collisions per (fictive) particle since creation: 2 collisions / N_sim.
    fn collisions_per_particle(&self) -> f64;
    /// Overlapping pairs detected (MD); 0 for DSMC.
    fn overlaps(&self) -> u64 {
        0
    }
    /// The full state, if the engine is at a point where resuming from it
    /// is exact (MD: right after a clock rebase; DSMC: always), else None.
    /// The default (an engine without checkpoints) is None, which makes
    /// [`run_checkpointed`] take none.
    fn save_state(&self) -> Option<EngineState> {
        None
    }
    /// Replaces the state by one saved from an engine of the same kind and
    /// configuration (checked: an `InvalidParameter` named `checkpoint`
    /// otherwise).
    fn restore_state(&mut self, state: &EngineState) -> Result<(), EngineError> {
        Err(EngineError::invalid("checkpoint", state.describe(), "this engine cannot restore checkpoints"))
    }
}

/// How long to relax and to measure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunPlan {
    /// Relaxation before measuring, in collisions per particle.
    pub relax_collisions_per_particle: f64,
    /// Length of the measurement, in t*.
    pub duration: f64,
    /// Sampling interval, in t*.
    pub sample_interval: f64,
}

impl RunPlan {
    /// Number of samples: one every `sample_interval` over `[0, duration)`.
    pub fn n_samples(&self) -> u64 {
        (self.duration / self.sample_interval).round().max(1.0) as u64
    }

    /// Checks that the plan is usable.
    pub fn validate(&self) -> Result<(), EngineError> {
        if !(self.duration.is_finite() && self.duration > 0.0) {
            return Err(EngineError::invalid("tau", self.duration, "must be a finite number > 0 (units of t*)"));
        }
        if !(self.sample_interval.is_finite() && self.sample_interval > 0.0) {
            return Err(EngineError::invalid(
                "sample-interval",
                self.sample_interval,
                "must be a finite number > 0 (units of t*)",
            ));
        }
        if self.sample_interval > self.duration {
            return Err(EngineError::invalid(
                "sample-interval",
                self.sample_interval,
                format!("must not exceed tau = {}", self.duration),
            ));
        }
        if !(self.relax_collisions_per_particle.is_finite() && self.relax_collisions_per_particle >= 0.0) {
            return Err(EngineError::invalid(
                "relax",
                self.relax_collisions_per_particle,
                "must be a finite number >= 0 (collisions per particle)",
            ));
        }
        Ok(())
    }
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSummary {
    /// Samples delivered to the observer.
    pub samples: u64,
    /// Engine time at which the measurement started, in t*.
    pub tau_relax: f64,
    /// Collisions during relaxation.
    pub relax_collisions: u64,
    /// Collisions during the measurement.
    pub collisions: u64,
    /// Largest |momentum| per particle seen in a sample.
    pub momentum_max: f64,
    /// True when the observer stopped the run early.
    pub stopped_early: bool,
}

/// Advances `engine` in steps of one sampling interval until it has done
/// `plan.relax_collisions_per_particle` collisions per particle since its
/// creation. [`run`] starts with this; calling it first (to look at the
/// engine after relaxation) and then `run` changes nothing.
pub fn relax<E: Engine + ?Sized>(engine: &mut E, plan: &RunPlan) -> Result<(), EngineError> {
    while engine.collisions_per_particle() < plan.relax_collisions_per_particle {
        let next = engine.tau() + plan.sample_interval;
        engine.advance_to(next)?;
    }
    Ok(())
}

/// Relaxes `engine`, then samples it every `plan.sample_interval` for
/// `plan.duration`, reporting each sample to `observer`. The same as
/// [`run_checkpointed`] with no checkpoints.
pub fn run<E: Engine + ?Sized, O: Observer + ?Sized>(
    engine: &mut E,
    plan: &RunPlan,
    observer: &mut O,
) -> Result<RunSummary, EngineError> {
    run_checkpointed(engine, plan, 0, observer)
}

/// [`run`], also giving `observer` a [`Checkpoint`] (through
/// [`Observer::checkpoint`]) after a sample whenever at least
/// `checkpoint_every` samples were delivered since the last checkpoint
/// (or the start) and the engine is at a point where resuming is exact;
/// 0 = never. Checkpoints do not change the samples: a run gives the same
/// samples whatever `checkpoint_every` is. None is taken after the last
/// sample.
pub fn run_checkpointed<E: Engine + ?Sized, O: Observer + ?Sized>(
    engine: &mut E,
    plan: &RunPlan,
    checkpoint_every: u64,
    observer: &mut O,
) -> Result<RunSummary, EngineError> {
    plan.validate()?;
    relax(engine, plan)?;
    let run = RunState {
        relax_collisions_per_particle: plan.relax_collisions_per_particle,
        sample_interval: plan.sample_interval,
        samples_emitted: 0,
        tau_relax: engine.tau(),
        relax_collisions: engine.collisions(),
        momentum_max: 0.0,
    };
    measure(engine, plan, checkpoint_every, run, observer)
}

/// Continues the run that took `checkpoint` (from its next sample, index
/// [`Checkpoint::samples_emitted`]) on `engine`, which must be built from
/// the same configuration (any fresh engine of it: its state is replaced).
/// The samples, checkpoints and summary are bit-identical to those of the
/// uninterrupted run. `plan` must have the checkpoint's relaxation and
/// sample interval; its duration may differ (samples are placed by index).
/// Errors: an `InvalidParameter` named `checkpoint` saying what differs.
pub fn resume<E: Engine + ?Sized, O: Observer + ?Sized>(
    engine: &mut E,
    plan: &RunPlan,
    checkpoint_every: u64,
    checkpoint: &Checkpoint,
    observer: &mut O,
) -> Result<RunSummary, EngineError> {
    plan.validate()?;
    let run = checkpoint.run;
    if checkpoint.engine_version != crate::ENGINE_VERSION {
        return Err(EngineError::invalid(
            "checkpoint",
            format!("engine version {}", checkpoint.engine_version),
            format!("a checkpoint written by engine version {}", crate::ENGINE_VERSION),
        ));
    }
    if run.relax_collisions_per_particle.to_bits() != plan.relax_collisions_per_particle.to_bits()
        || run.sample_interval.to_bits() != plan.sample_interval.to_bits()
    {
        return Err(EngineError::invalid(
            "checkpoint",
            format!("relax = {}, sample-interval = {}", run.relax_collisions_per_particle, run.sample_interval),
            format!(
                "a checkpoint of a run with relax = {}, sample-interval = {}",
                plan.relax_collisions_per_particle, plan.sample_interval
            ),
        ));
    }
    engine.restore_state(&checkpoint.state)?;
    measure(engine, plan, checkpoint_every, run, observer)
}

/// The measurement loop from sample `run.samples_emitted` on.
fn measure<E: Engine + ?Sized, O: Observer + ?Sized>(
    engine: &mut E,
    plan: &RunPlan,
    checkpoint_every: u64,
    mut run: RunState,
    observer: &mut O,
) -> Result<RunSummary, EngineError> {
    let (tau_relax, relax_collisions) = (run.tau_relax, run.relax_collisions);
    let n_samples = plan.n_samples();
    let mut summary = RunSummary {
        samples: run.samples_emitted,
        tau_relax,
        relax_collisions,
        collisions: engine.collisions() - relax_collisions,
        momentum_max: run.momentum_max,
        stopped_early: false,
    };
    let mut last_checkpoint = run.samples_emitted;
    for k in run.samples_emitted..n_samples {
        // Sample times are computed from k, never accumulated, so they do
        // not drift over long runs (and a resumed run places them alike).
        let target = tau_relax + k as f64 * plan.sample_interval;
        engine.advance_to(target)?;
        let state = engine.sample();
        let sample = Sample {
            tau: k as f64 * plan.sample_interval,
            w_re: state.w.0,
            w_im: state.w.1,
            wy_re: state.wy.0,
            wy_im: state.wy.1,
            temperature: state.temperature,
            collisions: engine.collisions() - relax_collisions,
            momentum: state.momentum,
            modes: state.modes,
        };
        let modes_finite = sample.modes.as_slice().iter().all(|(re, im)| re.is_finite() && im.is_finite());
        if !modes_finite
            || ![sample.w_re, sample.w_im, sample.wy_re, sample.wy_im, sample.temperature].iter().all(|x| x.is_finite())
        {
            return Err(EngineError::Numerical { tau: engine.tau(), what: "non-finite sample".into() });
        }
        summary.samples += 1;
        summary.collisions = sample.collisions;
        summary.momentum_max = summary.momentum_max.max(sample.momentum);
        if observer.on_sample(&sample).is_break() {
            summary.stopped_early = true;
            break;
        }
        let emitted = k + 1;
        let due = checkpoint_every > 0 && emitted - last_checkpoint >= checkpoint_every && emitted < n_samples;
        if due && let Some(state) = engine.save_state() {
            run.samples_emitted = emitted;
            run.momentum_max = summary.momentum_max;
            let cp = Checkpoint { engine_version: crate::ENGINE_VERSION.to_string(), run, state };
            observer.checkpoint(emitted, &cp);
            last_checkpoint = emitted;
        }
    }
    Ok(summary)
}
