//! The stored states of sweeps, jobs and attempts, and the sweep lifecycle
//! as pure transitions beside [`crate::sched`]: when a sweep is done, failed
//! or still running, what a job becomes after an attempt ends, what a stored
//! job is when the coordinator restarts. No network, database or clock: the
//! service gathers the facts, asks here, and persists the answer.
//!
//! Each state is one enum; its `as_str` is the text in SQLite and in the
//! tables users pull, and `FromStr` refuses any other text, naming it. On
//! the wire, sweep and target states are the proto's enums, converted here
//! in both directions (`From`, `TryFrom`); the proto's `label` of each is
//! the same text.

use std::fmt;
use std::str::FromStr;

use granflux_proto::v1 as pb;

use crate::CoordinatorError;
use crate::sched::{JobState, Retry};
use crate::target::TargetState;

macro_rules! text_enum {
    ($(#[$doc:meta])* $name:ident, $what:literal { $($(#[$vdoc:meta])* $variant:ident => $text:literal),+ $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vdoc])* $variant),+
        }

        impl $name {
            /// Every state, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The stored and displayed name.
            pub fn as_str(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl FromStr for $name {
            type Err = CoordinatorError;
            fn from_str(s: &str) -> Result<Self, Self::Err> {
                match s {
                    $($text => Ok($name::$variant),)+
                    other => Err(CoordinatorError::Storage(format!(
                        "{} state {other:?} is not one of {}",
                        $what,
                        [$($text),+].join(", ")
                    ))),
                }
            }
        }
    };
}

text_enum! {
    /// Where a sweep is.
    SweepState, "sweep" {
        /// Jobs, analyses or target decisions are outstanding.
        Running => "running",
        /// Every job done, every point analysed, every target settled.
        Done => "done",
        /// Finished, with at least one job failed for good.
        Failed => "failed",
        /// Cancelled by a user.
        Cancelled => "cancelled",
    }
}

text_enum! {
    /// A job's state as stored (the scheduler's [`JobState`] without the
    /// attempt a running job is leased as).
    JobStatus, "job" {
        /// Waiting for a worker.
        Queued => "queued",
        /// Leased.
        Running => "running",
        /// Finished; its run file is stored.
        Done => "done",
        /// Failed for good.
        Failed => "failed",
        /// Cancelled with its sweep.
        Cancelled => "cancelled",
    }
}

text_enum! {
    /// How an attempt ended (or that it has not).
    AttemptState, "attempt" {
        /// Leased, not ended.
        Running => "running",
        /// Completed; its samples are the job's run.
        Done => "done",
        /// The worker reported a failure, or its completion was refused.
        Failed => "failed",
        /// No heartbeat or chunk within the lease timeout.
        Expired => "expired",
        /// Running when the coordinator stopped.
        Lost => "lost",
    }
}

text_enum! {
    /// Where a done job's spot check stands, as stored in `jobs.check_state`
    /// (none: the job was not selected, or was stored before checks).
    CheckState, "check" {
        /// Its run waits for (or is being re-run on) a second worker.
        Pending => "pending",
        /// A second worker's run agreed bit for bit (or a third settled a
        /// dispute in its favour).
        Confirmed => "confirmed",
        /// Selected, but the coordinator runs no checks (`granflux run`
        /// with one local worker).
        Skipped => "skipped",
        /// The check's attempts failed `--max-attempts` times: given up,
        /// the run kept unconfirmed.
        GaveUp => "gave_up",
    }
}

/// Why a run was quarantined (`quarantined_runs.cause`, whose CHECK
/// constraint allows exactly these).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum QuarantineCause {
    /// Its spot check disagreed (the stored run and the check's both).
    CheckMismatch,
    /// Its worker was found odd: its run disagreed with two others.
    OddWorker,
}

impl QuarantineCause {
    /// The stored name.
    pub(crate) fn as_str(self) -> &'static str {
        match self {
            QuarantineCause::CheckMismatch => "check_mismatch",
            QuarantineCause::OddWorker => "odd_worker",
        }
    }
}

impl From<JobState> for JobStatus {
    fn from(s: JobState) -> Self {
        match s {
            JobState::Queued => JobStatus::Queued,
            JobState::Running(_) => JobStatus::Running,
            JobState::Done => JobStatus::Done,
            JobState::Failed => JobStatus::Failed,
            JobState::Cancelled => JobStatus::Cancelled,
        }
    }
}

/// What a stored job is to the scheduler when the coordinator (re)starts:
/// no lease survives a restart, so a job stored as running waits for a
/// worker again.
pub(crate) fn job_state_on_restart(stored: JobStatus) -> JobState {
    match stored {
        JobStatus::Done => JobState::Done,
        JobStatus::Failed => JobState::Failed,
        JobStatus::Cancelled => JobState::Cancelled,
        JobStatus::Queued | JobStatus::Running => JobState::Queued,
    }
}

/// A job's state after one of its attempts ended without completing
/// (expired, failed, refused): queued again while attempts remain.
pub(crate) fn job_status_after(retry: Retry) -> JobStatus {
    match retry {
        Retry::Requeued => JobStatus::Queued,
        Retry::GaveUp => JobStatus::Failed,
    }
}

/// What decides whether a sweep is finished, gathered by the service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SweepFacts {
    /// A user cancelled it.
    pub cancelled: bool,
    /// Every job is done, failed or cancelled.
    pub jobs_finished: bool,
    /// Jobs failed for good.
    pub jobs_failed: u64,
    /// Point analyses scheduled and not yet finished.
    pub pending_analyses: u64,
    /// A precision target is still deciding (between the last job of a
    /// round and the decision on the next one every job is done, but the
    /// sweep is not).
    pub target_deciding: bool,
    /// Points whose jobs are all done but which are not analysed yet.
    pub unanalysed_done_points: u64,
}

impl SweepState {
    /// The state of a sweep with these facts. A cancelled sweep stays
    /// cancelled; otherwise it is finished only when nothing more can
    /// happen to it: no job outstanding, no analysis pending, every done
    /// point analysed, no target deciding.
    pub fn of(f: SweepFacts) -> SweepState {
        if f.cancelled {
            SweepState::Cancelled
        } else if f.jobs_finished && f.pending_analyses == 0 && !f.target_deciding && f.unanalysed_done_points == 0 {
            if f.jobs_failed > 0 { SweepState::Failed } else { SweepState::Done }
        } else {
            SweepState::Running
        }
    }

    /// True once nothing more happens to the sweep.
    pub fn is_terminal(self) -> bool {
        self != SweepState::Running
    }
}

impl From<SweepState> for pb::SweepState {
    fn from(s: SweepState) -> Self {
        match s {
            SweepState::Running => pb::SweepState::Running,
            SweepState::Done => pb::SweepState::Done,
            SweepState::Failed => pb::SweepState::Failed,
            SweepState::Cancelled => pb::SweepState::Cancelled,
        }
    }
}

impl TryFrom<pb::SweepState> for SweepState {
    type Error = CoordinatorError;
    /// Refuses `SWEEP_STATE_UNSPECIFIED`.
    fn try_from(s: pb::SweepState) -> Result<Self, Self::Error> {
        match s {
            pb::SweepState::Running => Ok(SweepState::Running),
            pb::SweepState::Done => Ok(SweepState::Done),
            pb::SweepState::Failed => Ok(SweepState::Failed),
            pb::SweepState::Cancelled => Ok(SweepState::Cancelled),
            pb::SweepState::Unspecified => {
                Err(CoordinatorError::InvalidData("sweep state SWEEP_STATE_UNSPECIFIED is not a state".into()))
            }
        }
    }
}

impl From<TargetState> for pb::TargetState {
    fn from(s: TargetState) -> Self {
        match s {
            TargetState::Running => pb::TargetState::Running,
            TargetState::Met => pb::TargetState::Met,
            TargetState::MaxRuns => pb::TargetState::MaxRuns,
        }
    }
}

impl TryFrom<pb::TargetState> for TargetState {
    type Error = CoordinatorError;
    /// Refuses `TARGET_STATE_UNSPECIFIED`.
    fn try_from(s: pb::TargetState) -> Result<Self, Self::Error> {
        match s {
            pb::TargetState::Running => Ok(TargetState::Running),
            pb::TargetState::Met => Ok(TargetState::Met),
            pb::TargetState::MaxRuns => Ok(TargetState::MaxRuns),
            pb::TargetState::Unspecified => {
                Err(CoordinatorError::InvalidData("target state TARGET_STATE_UNSPECIFIED is not a state".into()))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ids::AttemptId;

    /// Sweep and target states cross the wire as the proto's enums and
    /// back, and users see the same text on both sides.
    #[test]
    fn states_round_trip_through_the_proto_with_the_same_text() {
        for s in SweepState::ALL {
            let wire = pb::SweepState::from(*s);
            assert_eq!(wire.label(), s.as_str());
            assert_eq!(SweepState::try_from(wire).unwrap(), *s);
        }
        for s in [TargetState::Running, TargetState::Met, TargetState::MaxRuns] {
            let wire = pb::TargetState::from(s);
            assert_eq!(wire.label(), s.as_str());
            assert_eq!(TargetState::try_from(wire).unwrap(), s);
        }
        assert!(SweepState::try_from(pb::SweepState::Unspecified).is_err());
        assert!(TargetState::try_from(pb::TargetState::Unspecified).is_err());
    }

    fn finished() -> SweepFacts {
        SweepFacts { jobs_finished: true, ..Default::default() }
    }

    #[test]
    fn every_state_round_trips_through_its_text_and_nothing_else_parses() {
        for s in SweepState::ALL {
            assert_eq!(s.as_str().parse::<SweepState>().unwrap(), *s);
        }
        for s in JobStatus::ALL {
            assert_eq!(s.as_str().parse::<JobStatus>().unwrap(), *s);
        }
        for s in AttemptState::ALL {
            assert_eq!(s.as_str().parse::<AttemptState>().unwrap(), *s);
        }
        let e = "Done".parse::<SweepState>().unwrap_err().to_string();
        assert!(e.contains("sweep state \"Done\" is not one of running, done, failed, cancelled"), "{e}");
        assert!("leased".parse::<JobStatus>().is_err());
        assert!("".parse::<AttemptState>().is_err());
    }

    #[test]
    fn a_finished_sweep_is_done_or_failed_by_its_failed_jobs() {
        assert_eq!(SweepState::of(finished()), SweepState::Done);
        assert_eq!(SweepState::of(SweepFacts { jobs_failed: 1, ..finished() }), SweepState::Failed);
    }

    #[test]
    fn anything_outstanding_keeps_a_sweep_running() {
        let outstanding = [
            SweepFacts { jobs_finished: false, ..finished() },
            SweepFacts { pending_analyses: 1, ..finished() },
            SweepFacts { target_deciding: true, ..finished() },
            SweepFacts { unanalysed_done_points: 1, ..finished() },
            // A failed job does not end a sweep whose other jobs still run.
            SweepFacts { jobs_finished: false, jobs_failed: 3, ..finished() },
        ];
        for f in outstanding {
            assert_eq!(SweepState::of(f), SweepState::Running, "{f:?}");
            assert!(!SweepState::of(f).is_terminal());
        }
    }

    #[test]
    fn cancelled_wins_over_everything() {
        for f in [
            SweepFacts { cancelled: true, ..Default::default() },
            SweepFacts { cancelled: true, jobs_failed: 2, ..finished() },
            SweepFacts { cancelled: true, pending_analyses: 4, target_deciding: true, ..Default::default() },
        ] {
            assert_eq!(SweepState::of(f), SweepState::Cancelled);
        }
    }

    #[test]
    fn a_restart_requeues_running_jobs_and_keeps_finished_ones() {
        assert_eq!(job_state_on_restart(JobStatus::Running), JobState::Queued);
        assert_eq!(job_state_on_restart(JobStatus::Queued), JobState::Queued);
        assert_eq!(job_state_on_restart(JobStatus::Done), JobState::Done);
        assert_eq!(job_state_on_restart(JobStatus::Failed), JobState::Failed);
        assert_eq!(job_state_on_restart(JobStatus::Cancelled), JobState::Cancelled);
        // The stored status of every scheduler state restarts as itself,
        // except a lease, which does not survive.
        for s in [JobState::Queued, JobState::Done, JobState::Failed, JobState::Cancelled] {
            assert_eq!(job_state_on_restart(JobStatus::from(s)), s);
        }
        assert_eq!(job_state_on_restart(JobStatus::from(JobState::Running(AttemptId(7)))), JobState::Queued);
    }

    #[test]
    fn an_ended_attempt_requeues_its_job_until_the_scheduler_gives_up() {
        assert_eq!(job_status_after(Retry::Requeued), JobStatus::Queued);
        assert_eq!(job_status_after(Retry::GaveUp), JobStatus::Failed);
    }
}
