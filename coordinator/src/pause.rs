//! Leasing paused while the data directory cannot be written (disk full,
//! quota, read-only, I/O error). A plain state machine with the clock
//! passed in (milliseconds), like [`crate::sched`]: the service reports a
//! write that failed with [`crate::CoordinatorError::cannot_write`], asks
//! whether a probe write is due, and reports the probe's outcome. While
//! paused, no job is leased (a lease the coordinator cannot record would
//! be an attempt lost for nothing) and attempts that end are not counted
//! toward the job's limit, so a full disk fails no job for good.

/// Milliseconds between two probe writes while paused.
pub(crate) const PROBE_EVERY_MS: u64 = 2_000;

/// Why and since when leasing is paused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Paused {
    /// The storage error that paused it (the latest one seen).
    pub cause: String,
    /// When it paused (ms).
    pub since_ms: u64,
    /// When the next probe write is due (ms).
    pub next_probe_ms: u64,
}

/// Whether leasing is paused for storage.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct StoragePause {
    paused: Option<Paused>,
}

impl StoragePause {
    /// A write the coordinator needed failed with a storage error. Returns
    /// true when this pauses leasing (it was not paused before): the caller
    /// logs that once.
    pub(crate) fn write_failed(&mut self, cause: &str, now_ms: u64) -> bool {
        match &mut self.paused {
            Some(p) => {
                p.cause = cause.to_string();
                false
            }
            None => {
                self.paused =
                    Some(Paused { cause: cause.to_string(), since_ms: now_ms, next_probe_ms: now_ms + PROBE_EVERY_MS });
                true
            }
        }
    }

    /// The pause in force, if any.
    pub(crate) fn paused(&self) -> Option<&Paused> {
        self.paused.as_ref()
    }

    /// True when paused and a probe write is due.
    pub(crate) fn probe_due(&self, now_ms: u64) -> bool {
        self.paused.as_ref().is_some_and(|p| now_ms >= p.next_probe_ms)
    }

    /// A probe write failed: still paused, the next probe later.
    pub(crate) fn probe_failed(&mut self, cause: &str, now_ms: u64) {
        if let Some(p) = &mut self.paused {
            p.cause = cause.to_string();
            p.next_probe_ms = now_ms + PROBE_EVERY_MS;
        }
    }

    /// A probe write succeeded: leasing resumes. Returns how long it was
    /// paused (ms), or None when it was not paused.
    pub(crate) fn probe_succeeded(&mut self, now_ms: u64) -> Option<u64> {
        self.paused.take().map(|p| now_ms.saturating_sub(p.since_ms))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pauses_once_probes_periodically_and_resumes() {
        let mut s = StoragePause::default();
        assert!(s.paused().is_none());
        assert!(!s.probe_due(1_000_000), "nothing to probe while leasing");
        assert!(s.write_failed("database or disk is full", 100), "the first failure pauses");
        assert!(!s.write_failed("No space left on device (os error 28)", 150), "a second one does not pause again");
        let p = s.paused().unwrap();
        assert_eq!((p.since_ms, p.cause.as_str()), (100, "No space left on device (os error 28)"));
        assert!(!s.probe_due(100 + PROBE_EVERY_MS - 1));
        assert!(s.probe_due(100 + PROBE_EVERY_MS));
        s.probe_failed("still full", 2_100);
        assert!(!s.probe_due(2_100 + PROBE_EVERY_MS - 1), "a failed probe waits a whole interval");
        assert!(s.probe_due(2_100 + PROBE_EVERY_MS));
        assert_eq!(s.probe_succeeded(5_000), Some(4_900), "paused from 100 to 5000 ms");
        assert!(s.paused().is_none());
        assert_eq!(s.probe_succeeded(6_000), None, "resuming twice says nothing");
        assert!(s.write_failed("full again", 7_000), "a new failure pauses again");
    }
}
