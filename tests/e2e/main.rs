//! The end-to-end tests of the real `granflux` binary, as one test binary
//! (one link instead of one per file). Each module is one area; shared
//! helpers are in `tests/common` and `tests/httpc`. A few tests that
//! drive outside programs with timing of their own (Slurm, Chromium,
//! Prometheus, the Python recipe, the SIGKILL chaos run) stay binaries of
//! their own, so they never share the machine with this one's tests.
//!
//! Run one area with `cargo test --release --test e2e MODULE::`.

#[path = "../common/mod.rs"]
mod common;
#[path = "../httpc/mod.rs"]
mod httpc;

mod analysis_cli;
mod analysis_settings;
mod architecture;
mod cli;
mod edges;
mod faults;
mod figures;
mod integrity;
mod interrupted;
mod long_sweep;
mod ownership;
mod readers;
mod reliability;
mod retries;
mod runner;
mod security;
mod shells;
mod spot_checks;
mod targets;
mod workflow;
