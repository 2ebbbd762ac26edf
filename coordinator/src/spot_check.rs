//! Spot checks: which jobs a second worker runs again to check the first
//! one's samples bit for bit (a run is fully defined by its seed, so two
//! honest workers give the same digest), and the types the scheduler
//! judges runs by. Pure: no I/O, no clock, no randomness but the job's key.
//!
//! The choice is a pure function of the job's key (its canonical
//! parameters, seed and engine version, [`crate::store::job_key`]), so the
//! same sweep picks the same jobs on every submission and every
//! coordinator, and a worker cannot tell a checked job from another one.

use sha2::{Digest as _, Sha256};

use crate::ids::WorkerId;

/// The sweep key `verify_fraction`'s default: one job in 50 is run twice.
/// Small (the cost is this fraction of the engine time), but not zero, so
/// a worker that alters its samples is caught on any sweep of a few
/// hundred jobs.
pub const DEFAULT_VERIFY_FRACTION: f64 = 0.02;

/// The digest of a run's samples (`granflux_proto::wire::SampleDigest`,
/// every sample from index 0).
pub(crate) type RunDigest = [u8; granflux_proto::wire::SAMPLES_DIGEST_BYTES];

/// One run of a job: the worker that computed it and its samples' digest.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Produced {
    /// The worker whose attempt completed the run.
    pub worker: WorkerId,
    /// Its samples' digest, as the coordinator read them back from its
    /// store.
    pub digest: RunDigest,
}

/// Whether the job with this key is spot-checked at `fraction`: a
/// uniform number in [0, 1) drawn from the SHA-256 of the key is below
/// the fraction (0 checks nothing, 1 everything).
pub(crate) fn selected(job_key: &str, fraction: f64) -> bool {
    let h = Sha256::new().chain_update(b"granflux spot check\0").chain_update(job_key.as_bytes()).finalize();
    let mut top = [0u8; 8];
    top.copy_from_slice(&h[..8]);
    // 53 bits: every value exactly representable, uniform in [0, 1).
    let u = (u64::from_le_bytes(top) >> 11) as f64 / (1u64 << 53) as f64;
    u < fraction
}

/// Lowercase hex of a digest, as stored.
pub(crate) fn hex(d: &RunDigest) -> String {
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// A stored hex digest read back; None for text that is not 32 bytes of
/// hex.
pub(crate) fn from_hex(text: &str) -> Option<RunDigest> {
    if text.len() != 2 * granflux_proto::wire::SAMPLES_DIGEST_BYTES || !text.is_ascii() {
        return None;
    }
    let mut out = [0u8; granflux_proto::wire::SAMPLES_DIGEST_BYTES];
    for (k, b) in out.iter_mut().enumerate() {
        *b = u8::from_str_radix(&text[2 * k..2 * k + 2], 16).ok()?;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys(n: usize) -> Vec<String> {
        (0..n).map(|k| format!("md alpha=0.8 n=500 seed={} engine=1", 1000 + 7 * k)).collect()
    }

    #[test]
    fn the_choice_is_a_function_of_the_key_alone() {
        let ks = keys(2000);
        let first: Vec<bool> = ks.iter().map(|k| selected(k, 0.1)).collect();
        let again: Vec<bool> = ks.iter().map(|k| selected(k, 0.1)).collect();
        assert_eq!(first, again);
        // A larger fraction keeps every job a smaller one picked.
        for k in &ks {
            if selected(k, 0.1) {
                assert!(selected(k, 0.3), "{k}");
            }
        }
        assert!(ks.iter().all(|k| !selected(k, 0.0)));
        assert!(ks.iter().all(|k| selected(k, 1.0)));
    }

    #[test]
    fn the_fraction_is_respected_within_the_binomial_error() {
        // n = 20,000 keys: the count picked at fraction p is binomial
        // (n, p) if the hash is uniform; 5 standard deviations
        // (sqrt(n p (1 - p))) bound it with a chance of about 6e-7 per
        // fraction that a uniform hash falls outside. The keys are fixed,
        // so the outcome is the same every run.
        let ks = keys(20_000);
        let n = ks.len() as f64;
        for p in [DEFAULT_VERIFY_FRACTION, 0.1, 0.5, 0.9] {
            let picked = ks.iter().filter(|k| selected(k, p)).count() as f64;
            let sd = (n * p * (1.0 - p)).sqrt();
            assert!(
                (picked - n * p).abs() < 5.0 * sd,
                "fraction {p}: {picked} of {n} picked, expected {} +- {sd}",
                n * p
            );
        }
    }

    #[test]
    fn digests_round_trip_through_hex() {
        let mut d = [0u8; 32];
        d[0] = 0xab;
        d[31] = 0x01;
        assert_eq!(from_hex(&hex(&d)), Some(d));
        assert_eq!(from_hex("zz"), None);
        assert_eq!(from_hex(&"g".repeat(64)), None);
    }
}
