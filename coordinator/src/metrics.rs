//! The coordinator's Prometheus counters and histograms, named once: the
//! service reports to these through the `metrics` facade, and
//! [`register`] describes each family (`# HELP`) and creates every
//! counter at zero when the coordinator starts, so a scrape sees each
//! series from the start (a rate over a counter that appears at its first
//! increment misses that increment). Without a recorder installed (no
//! `--http`), every call here does nothing.

use metrics::{Unit, counter, describe_counter, describe_histogram, histogram};

/// Leases handed out (runs and spot checks).
pub(crate) const LEASES: &str = "granflux_leases_total";
/// Jobs completed (a run stored and its digest checked).
pub(crate) const JOBS_COMPLETED: &str = "granflux_jobs_completed_total";
/// Jobs given up (failed for good).
pub(crate) const JOBS_FAILED: &str = "granflux_jobs_failed_total";
/// Attempts that ended in a reported failure.
pub(crate) const ATTEMPT_FAILURES: &str = "granflux_attempt_failures_total";
/// Worker registrations.
pub(crate) const WORKERS_REGISTERED: &str = "granflux_workers_registered_total";
/// Chunks stored.
pub(crate) const CHUNKS_INGESTED: &str = "granflux_chunks_ingested_total";
/// Samples stored.
pub(crate) const SAMPLES_INGESTED: &str = "granflux_samples_ingested_total";
/// Bytes received in stored chunks (samples and checkpoints).
pub(crate) const INGESTED_BYTES: &str = "granflux_ingested_bytes_total";
/// Times leasing paused because the data directory could not be written.
pub(crate) const STORAGE_PAUSES: &str = "granflux_storage_pauses_total";
/// Spot checks by outcome ([`SPOT_CHECK_OUTCOMES`]).
pub(crate) const SPOT_CHECKS: &str = "granflux_spot_checks_total";
/// Runs quarantined.
pub(crate) const RUNS_QUARANTINED: &str = "granflux_runs_quarantined_total";
/// Workers found odd by a settled dispute.
pub(crate) const WORKERS_FOUND_ODD: &str = "granflux_workers_found_odd_total";
/// Latency of the workers' calls, by gRPC method ([`LATENCY_METHODS`]).
pub(crate) const REQUEST_LATENCY: &str = "granflux_request_latency_seconds";

/// The values of [`SPOT_CHECKS`]'s `outcome` label.
pub(crate) const SPOT_CHECK_OUTCOMES: [&str; 3] = ["confirmed", "mismatch", "settled"];
/// The values of [`REQUEST_LATENCY`]'s `method` label.
pub(crate) const LATENCY_METHODS: [&str; 2] = ["LeaseJob", "CompleteJob"];

/// Every counter with its description.
const COUNTERS: [(&str, &str); 11] = [
    (LEASES, "Leases handed out to workers (runs and spot checks)."),
    (JOBS_COMPLETED, "Jobs completed: a run stored and its digest checked."),
    (JOBS_FAILED, "Jobs given up after their last allowed attempt or expiry."),
    (ATTEMPT_FAILURES, "Attempts that ended in a failure reported by a worker."),
    (WORKERS_REGISTERED, "Worker registrations."),
    (CHUNKS_INGESTED, "Chunks of samples stored."),
    (SAMPLES_INGESTED, "Samples stored."),
    (STORAGE_PAUSES, "Times leasing paused because the data directory could not be written."),
    (SPOT_CHECKS, "Spot checks (a second worker's run of a job) by outcome."),
    (RUNS_QUARANTINED, "Runs quarantined (never served, analysed or reused)."),
    (WORKERS_FOUND_ODD, "Workers whose runs disagreed with two others' and get no more jobs."),
];

/// Describes every family and creates every counter and latency series at
/// zero; called once at start-up.
pub(crate) fn register() {
    for (name, help) in COUNTERS {
        describe_counter!(name, Unit::Count, help);
        if name == SPOT_CHECKS {
            for outcome in SPOT_CHECK_OUTCOMES {
                counter!(name, "outcome" => outcome).increment(0);
            }
        } else {
            counter!(name).increment(0);
        }
    }
    describe_counter!(INGESTED_BYTES, Unit::Bytes, "Bytes received in stored chunks (samples and checkpoints).");
    counter!(INGESTED_BYTES).increment(0);
    describe_histogram!(
        REQUEST_LATENCY,
        Unit::Seconds,
        "Time the coordinator took to answer a worker's call, by gRPC method."
    );
    for method in LATENCY_METHODS {
        let _ = histogram!(REQUEST_LATENCY, "method" => method);
    }
}

/// Records the latency of one call of `method` (one of [`LATENCY_METHODS`]).
pub(crate) fn request_latency(method: &'static str, started: std::time::Instant) {
    histogram!(REQUEST_LATENCY, "method" => method).record(started.elapsed().as_secs_f64());
}
