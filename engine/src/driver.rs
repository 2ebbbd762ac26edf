//! The engine-independent run loop: relaxation, then sampling at fixed times.

use std::ops::ControlFlow;

use crate::EngineError;

/// One measurement of the system state.
///
/// Velocities are in units of v_th(0) = sqrt(2 T0 / m), so that
/// C_perp(tau) = Re <W(0) W*(tau)> needs no further normalisation
/// (physics.md section 5). For DSMC the sums carry the f^{-1/2} factor of
/// physics.md section 4, so `w` has the scale of an N-particle system.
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
}

/// Receives samples as a run produces them. Returning `ControlFlow::Break`
/// stops the run after this sample (e.g. a cancelled job).
pub trait Observer {
    /// Called once per sample, in time order.
    fn on_sample(&mut self, sample: &Sample) -> ControlFlow<()>;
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
/// `plan.duration`, reporting each sample to `observer`.
pub fn run<E: Engine + ?Sized, O: Observer + ?Sized>(
    engine: &mut E,
    plan: &RunPlan,
    observer: &mut O,
) -> Result<RunSummary, EngineError> {
    plan.validate()?;
    relax(engine, plan)?;
    let tau_relax = engine.tau();
    let relax_collisions = engine.collisions();
    let n_samples = plan.n_samples();
    let mut summary =
        RunSummary { samples: 0, tau_relax, relax_collisions, collisions: 0, momentum_max: 0.0, stopped_early: false };
    for k in 0..n_samples {
        // Sample times are computed from k, never accumulated, so they do
        // not drift over long runs.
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
        };
        if ![sample.w_re, sample.w_im, sample.wy_re, sample.wy_im, sample.temperature].iter().all(|x| x.is_finite()) {
            return Err(EngineError::Numerical { tau: engine.tau(), what: "non-finite sample".into() });
        }
        summary.samples += 1;
        summary.collisions = sample.collisions;
        summary.momentum_max = summary.momentum_max.max(sample.momentum);
        if observer.on_sample(&sample).is_break() {
            summary.stopped_early = true;
            break;
        }
    }
    Ok(summary)
}
