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
//!
//! Module layout: one convention across the crate, the one the Rust
//! reference encourages: a module with submodules is a file `foo.rs` next to
//! a directory `foo/` holding its submodules (`md.rs` and `md/`, `dsmc.rs`
//! and `dsmc/`, `dsmc/engine.rs` and `dsmc/engine/`); there is no `mod.rs`
//! (clippy's `mod_module_files` lint, set in the crate's Cargo.toml, keeps it
//! so). `md.rs` holds the MD engine and its event loop, `md/` the parts a
//! change usually touches alone: configuration, cells and crossings, pair
//! tests and the collision rule, the collapse guard, sampling, the calendar
//! queue and checkpoint snapshots.
//!
//! Exact checkpoints ([`Checkpoint`]): an observer that keeps
//! them, bytes that survive anywhere, and a resumed run that continues
//! bit-identically (see `checkpoint`'s module docs for where they are
//! taken and why resuming is exact):
//!
//! ```
//! use std::ops::ControlFlow;
//! use granflux_engine::{md::{MdConfig, MdEngine}, resume, run_checkpointed, Checkpoint, Observer, RunPlan, Sample};
//!
//! #[derive(Default)]
//! struct Keep { samples: Vec<Sample>, last: Option<Vec<u8>> }
//! impl Observer for Keep {
//!     fn on_sample(&mut self, s: &Sample) -> ControlFlow<()> { self.samples.push(*s); ControlFlow::Continue(()) }
//!     fn checkpoint(&mut self, _emitted: u64, cp: &Checkpoint) { self.last = Some(cp.to_bytes()); }
//! }
//!
//! let cfg = MdConfig::new(100, 0.01, 0.9, 0.11847, 7).unwrap();
//! let plan = RunPlan { relax_collisions_per_particle: 2.0, duration: 12.0, sample_interval: 0.5 };
//! let mut full = Keep::default();
//! run_checkpointed(&mut MdEngine::new(&cfg).unwrap(), &plan, 4, &mut full).unwrap();
//! let cp = Checkpoint::from_bytes(full.last.as_ref().unwrap()).unwrap();
//! let mut rest = Keep::default();
//! resume(&mut MdEngine::new(&cfg).unwrap(), &plan, 4, &cp, &mut rest).unwrap();
//! assert_eq!(rest.samples, full.samples[cp.samples_emitted() as usize..]);
//! ```

pub mod dsmc;
pub mod md;
pub mod modes;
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
pub use modes::{MAX_EXTRA_VECTORS, MAX_SHELL, ModeSet, Modes, Shells, WaveVector};
pub use params::{Density, Restitution};

/// Version of the engine crate, recorded with every result.
pub const ENGINE_VERSION: &str = env!("CARGO_PKG_VERSION");
