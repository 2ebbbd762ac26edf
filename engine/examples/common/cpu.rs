//! Shared by the rate examples (included with `#[path]`).

/// CPU time of this thread in seconds (Linux schedstat, nanoseconds), or
/// NaN where it is not available.
pub(crate) fn thread_cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(f64::NAN, |ns| ns * 1e-9)
}
