//! The one policy for granflux's randomized tests (a dev-dependency only),
//! and [`disk::SmallDisk`], a real small filesystem for disk-full tests.
//!
//! Every property test takes its configuration from [`proptest_config`], so
//! that every run of the suite on a clean tree draws the same inputs:
//!
//! - **A fixed seed per test block.** CI sees the same cases every run, so a
//!   CI run can fail only because the code changed, never by the luck of the
//!   draw. To explore other inputs, set `PROPTEST_RNG_SEED=<u64>` (proptest
//!   reads it over the fixed seed); the seed in force is printed to the test's
//!   stderr, which `cargo test` shows for a failing test, so any failure can
//!   be replayed with the same variable.
//! - **No failure persistence.** proptest's default writes a
//!   `*.proptest-regressions` file next to the test after a failure and
//!   replays it first on every later run; for integration tests it cannot
//!   find the crate root and drops the file beside the test, where it turned
//!   one flaky failure into a permanent one on that machine. With fixed seeds
//!   the failing case is already reproducible, so nothing is written: a
//!   failure found by exploration is kept as a named, explicit regression test.
//!
//! In a test file:
//!
//! ```text
//! proptest! {
//!     #![proptest_config(granflux_testkit::proptest_config(16, 7))]
//!     #[test]
//!     fn addition_commutes(a in 0u32..1000, b in 0u32..1000) {
//!         prop_assert_eq!(a + b, b + a);
//!     }
//! }
//! ```
//!
//! ```
//! let cfg = granflux_testkit::proptest_config(16, 7);
//! assert_eq!(cfg.cases, 16);
//! assert!(cfg.failure_persistence.is_none());
//! ```

use proptest::test_runner::{Config, RngSeed};

pub mod disk;

/// The environment variable that replaces a block's fixed seed.
pub const SEED_VAR: &str = "PROPTEST_RNG_SEED";

/// A proptest configuration of `cases` cases drawn from the fixed `seed`
/// (or from `PROPTEST_RNG_SEED` when it is set), with no failure
/// persistence. Prints the seed in force to stderr.
pub fn proptest_config(cases: u32, seed: u64) -> Config {
    let from_env = std::env::var(SEED_VAR).ok().and_then(|s| s.trim().parse::<u64>().ok());
    let used = from_env.unwrap_or(seed);
    eprintln!("proptest seed {used} (replay: {SEED_VAR}={used})");
    Config { cases, rng_seed: RngSeed::Fixed(used), failure_persistence: None, ..Config::default() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_is_fixed_and_nothing_persists() {
        let c = proptest_config(5, 42);
        assert_eq!(c.cases, 5);
        assert!(c.failure_persistence.is_none());
        if std::env::var_os(SEED_VAR).is_none() {
            assert_eq!(c.rng_seed, RngSeed::Fixed(42));
        }
    }
}
