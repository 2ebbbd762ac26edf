//! Event-driven MD and DSMC of inelastic hard disks in the stationary
//! representation of the homogeneous cooling state (HCS).
//!
//! The crate does no I/O, no async, no serialization and reads no clock: an
//! engine advances a state and reports [`Sample`]s to an [`Observer`] that
//! the caller supplies. Randomness comes only from the seed in the
//! configuration, so the same seed gives bit-identical samples.
//!
//! Units (see [`units`]): internally sigma = m = T0 = 1. Every time that
//! crosses this crate's public API is in units of the mean free time
//! t* = lambda0 / v_th, and omega0 is in units of 1 / t*.
//!
//! ```
//! use granflux_engine::{md::{MdConfig, MdEngine}, run, RunPlan, Sample, SampleBuffer};
//!
//! let cfg = MdConfig::new(100, 0.01, 0.9, 0.11847, 7).unwrap();
//! let mut engine = MdEngine::new(&cfg).unwrap();
//! let plan = RunPlan { relax_collisions_per_particle: 5.0, duration: 2.0, sample_interval: 0.1 };
//! let mut samples = SampleBuffer::default();
//! let summary = run(&mut engine, &plan, &mut samples).unwrap();
//! assert_eq!(samples.samples.len(), summary.samples as usize);
//! assert!(samples.samples.iter().all(|s: &Sample| s.temperature > 0.0));
//! ```

pub mod dsmc;
pub mod md;
pub mod units;

mod checkpoint;
mod driver;
mod error;
mod params;
mod phase;

pub use checkpoint::{Checkpoint, EngineState, FORMAT_VERSION as CHECKPOINT_FORMAT_VERSION};
pub use driver::{
    Engine, Observer, RunPlan, RunSummary, Sample, SampleBuffer, StateSample, relax, resume, run, run_checkpointed,
};
pub use error::EngineError;
pub use params::{Density, Restitution};

/// Version of the engine crate, recorded with every result.
pub const ENGINE_VERSION: &str = env!("CARGO_PKG_VERSION");
