//! Worker allocation for cluster schedulers, as `granflux alloc slurm` does
//! it: submit worker job arrays while the coordinator has queued jobs and no
//! free worker slot.
//!
//! - [`decide`]: how many worker tasks to submit now, a pure function of
//!   the coordinator's counts ([`Cluster`], from `GetCluster`), the array
//!   tasks this allocator submitted that the cluster still holds
//!   ([`Tasks`]) and the [`Limits`];
//! - [`slurm`]: the thin adapter over `sbatch`, `squeue` and `scancel`
//!   (`std::process::Command`), with the parsers of their output as pure
//!   functions;
//! - [`Allocator`]: one poll (our tasks from `squeue`, the decision, the
//!   submission), reporting what it did to the caller's sink as
//!   [`Event`]s: this crate never prints.
//!
//! It knows the coordinator only through the counts the caller passes in:
//! no gRPC, no database.
//!
//! ```
//! use granflux_alloc::{Cluster, Decision, Limits, Tasks, decide};
//!
//! let limits = Limits { max_workers: 4, array_size: 3, slots_per_worker: 1 };
//! let cluster = Cluster { jobs_queued: 10, jobs_running: 0, workers_live: 0, slots_free: 0 };
//! assert_eq!(decide(cluster, Tasks::default(), limits), Decision::Submit(3));
//! ```

#![warn(missing_docs)]

use std::collections::BTreeSet;
use std::path::Path;
use std::time::Duration;

pub mod slurm;

use slurm::{Slurm, SlurmError, WorkerEnv, sbatch_args, shell_line};

/// What the coordinator reports (`GetCluster`), as a domain type.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Cluster {
    /// Jobs waiting for a worker, over all sweeps.
    pub jobs_queued: u64,
    /// Jobs leased right now.
    pub jobs_running: u64,
    /// Workers that called in within the lease timeout.
    pub workers_live: u64,
    /// Slots of the live workers not holding a lease.
    pub slots_free: u64,
}

/// This allocator's array tasks that the cluster still holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tasks {
    /// Waiting for resources or starting (PENDING, CONFIGURING, REQUEUED...).
    pub pending: u64,
    /// Running (RUNNING, SUSPENDED...).
    pub running: u64,
}

impl Tasks {
    /// Pending and running together.
    pub fn alive(&self) -> u64 {
        self.pending + self.running
    }
}

/// Limits of one allocator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Most worker tasks of this allocator alive at once.
    pub max_workers: u64,
    /// Most tasks per submitted array.
    pub array_size: u64,
    /// Job slots of one worker task (its CPUs).
    pub slots_per_worker: u64,
}

/// The outcome of one decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Nothing is queued.
    NothingQueued,
    /// Jobs are queued but some worker slot is free (it will lease them).
    SlotsFree(u64),
    /// Tasks already submitted and not yet serving cover the queue.
    Covered {
        /// Tasks submitted and not yet counted among the live workers.
        starting: u64,
    },
    /// The maximum number of tasks is alive.
    AtMax {
        /// This allocator's tasks alive.
        alive: u64,
    },
    /// Submit an array of this many tasks.
    Submit(u64),
}

impl std::fmt::Display for Decision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Decision::NothingQueued => write!(f, "nothing queued"),
            Decision::SlotsFree(n) => write!(f, "{n} free worker slot(s) will lease the queued jobs"),
            Decision::Covered { starting } => write!(f, "{starting} submitted task(s) still starting cover the queue"),
            Decision::AtMax { alive } => write!(f, "at the maximum ({alive} of our tasks alive)"),
            Decision::Submit(k) => write!(f, "submit {k} task(s)"),
        }
    }
}

/// How many worker tasks to submit now.
///
/// Nothing while no job is queued or some slot is free. Otherwise the queue
/// wants `ceil(queued / slots_per_worker)` workers; tasks that are pending,
/// or running but not yet counted among the live workers, are already on
/// their way and are subtracted (`pending + running - workers_live`, which
/// undercounts them when workers from elsewhere are live: the maximum bounds
/// the excess). The array is capped by `array_size` and by the room left
/// under `max_workers`.
pub fn decide(c: Cluster, t: Tasks, l: Limits) -> Decision {
    if c.jobs_queued == 0 {
        return Decision::NothingQueued;
    }
    if c.slots_free > 0 {
        return Decision::SlotsFree(c.slots_free);
    }
    let starting = t.pending + t.running.saturating_sub(c.workers_live);
    let wanted = c.jobs_queued.div_ceil(l.slots_per_worker.max(1));
    let needed = wanted.saturating_sub(starting);
    if needed == 0 {
        return Decision::Covered { starting };
    }
    let room = l.max_workers.saturating_sub(t.alive());
    if room == 0 {
        return Decision::AtMax { alive: t.alive() };
    }
    Decision::Submit(needed.min(room).min(l.array_size))
}

/// The wait after `failures` (>= 1) consecutive failed calls: the poll
/// interval doubled per failure, at most 32 times it, and at most 5 minutes.
pub fn backoff(poll: Duration, failures: u32) -> Duration {
    poll.saturating_mul(1 << failures.saturating_sub(1).min(5)).min(Duration::from_secs(300))
}

/// What one poll did, reported to the caller's sink in order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// An array job this allocator submitted has no task left in the cluster.
    ArrayGone(u64),
    /// An array was submitted.
    Submitted {
        /// Its job id.
        array_job: u64,
        /// Its tasks.
        tasks: u64,
        /// Jobs queued when it was decided.
        jobs_queued: u64,
        /// This allocator's tasks alive before it.
        alive_before: u64,
        /// The command line that submitted it.
        command: String,
    },
}

/// What one poll saw and decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    /// This allocator's tasks the cluster held before the decision.
    pub tasks: Tasks,
    /// The decision.
    pub decision: Decision,
}

/// Where and how the workers are submitted.
#[derive(Debug, Clone, PartialEq)]
pub struct Submission<'a> {
    /// The worker batch script.
    pub script: &'a Path,
    /// What the workers are told.
    pub env: &'a WorkerEnv,
    /// Extra `sbatch` arguments, after granflux's own.
    pub extra_args: &'a [String],
}

/// What the allocator remembers between polls.
#[derive(Debug, Clone, Default)]
pub struct Allocator {
    /// Array job ids it submitted that still have tasks in the cluster.
    ours: BTreeSet<u64>,
    submitted_tasks: u64,
}

impl Allocator {
    /// An allocator that has submitted nothing.
    pub fn new() -> Self {
        Allocator::default()
    }

    /// Worker tasks submitted in all.
    pub fn submitted_tasks(&self) -> u64 {
        self.submitted_tasks
    }

    /// One poll: our tasks from `squeue`, the decision, the submission
    /// (each reported to `on_event` as it happens).
    pub fn step(
        &mut self,
        c: Cluster,
        slurm: &Slurm,
        limits: Limits,
        submission: &Submission<'_>,
        on_event: &mut dyn FnMut(Event),
    ) -> Result<Step, SlurmError> {
        let (t, alive) = slurm.tasks(&self.ours)?;
        for gone in self.ours.difference(&alive) {
            on_event(Event::ArrayGone(*gone));
        }
        self.ours = alive;
        let d = decide(c, t, limits);
        if let Decision::Submit(k) = d {
            let sargs =
                sbatch_args(k, limits.slots_per_worker, submission.env, submission.extra_args, submission.script);
            let id = slurm.submit(&sargs)?;
            self.ours.insert(id);
            self.submitted_tasks += k;
            on_event(Event::Submitted {
                array_job: id,
                tasks: k,
                jobs_queued: c.jobs_queued,
                alive_before: t.alive(),
                command: shell_line(&slurm.sbatch, &sargs),
            });
        }
        Ok(Step { tasks: t, decision: d })
    }

    /// Cancels this allocator's tasks still pending (running workers drain
    /// by their idle timeout).
    pub fn cancel_pending(&self, slurm: &Slurm) -> Result<(), SlurmError> {
        slurm.cancel_pending(&self.ours)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: Limits = Limits { max_workers: 4, array_size: 3, slots_per_worker: 1 };

    fn cl(queued: u64, live: u64, free: u64) -> Cluster {
        Cluster { jobs_queued: queued, jobs_running: live - free, workers_live: live, slots_free: free }
    }

    #[test]
    fn nothing_queued_or_a_free_slot_submits_nothing() {
        assert_eq!(decide(cl(0, 0, 0), Tasks::default(), L), Decision::NothingQueued);
        assert_eq!(decide(cl(5, 2, 1), Tasks::default(), L), Decision::SlotsFree(1));
    }

    #[test]
    fn queued_jobs_without_workers_submit_up_to_the_array_size() {
        assert_eq!(decide(cl(2, 0, 0), Tasks::default(), L), Decision::Submit(2));
        assert_eq!(decide(cl(10, 0, 0), Tasks::default(), L), Decision::Submit(3));
    }

    #[test]
    fn the_maximum_bounds_alive_tasks() {
        // 3 running and serving, 10 queued: one more fits under 4.
        let t = Tasks { pending: 0, running: 3 };
        assert_eq!(decide(cl(10, 3, 0), t, L), Decision::Submit(1));
        let t = Tasks { pending: 0, running: 4 };
        assert_eq!(decide(cl(10, 4, 0), t, L), Decision::AtMax { alive: 4 });
    }

    #[test]
    fn pending_and_starting_tasks_cover_the_queue() {
        // 2 queued, 2 tasks pending: nothing more.
        assert_eq!(decide(cl(2, 0, 0), Tasks { pending: 2, running: 0 }, L), Decision::Covered { starting: 2 });
        // Running in Slurm but not yet registered counts as starting.
        assert_eq!(decide(cl(1, 1, 0), Tasks { pending: 0, running: 2 }, L), Decision::Covered { starting: 1 });
        // 5 queued, 1 pending: 4 wanted, capped by the room (4 - 1 = 3) and the array size.
        assert_eq!(decide(cl(5, 0, 0), Tasks { pending: 1, running: 0 }, L), Decision::Submit(3));
    }

    #[test]
    fn several_slots_per_worker_divide_the_need() {
        let l = Limits { slots_per_worker: 4, ..L };
        assert_eq!(decide(cl(9, 0, 0), Tasks::default(), l), Decision::Submit(3));
        assert_eq!(decide(cl(4, 0, 0), Tasks::default(), l), Decision::Submit(1));
    }

    #[test]
    fn the_backoff_doubles_up_to_32_polls_and_five_minutes() {
        let poll = Duration::from_secs(1);
        assert_eq!(backoff(poll, 1), poll);
        assert_eq!(backoff(poll, 2), 2 * poll);
        assert_eq!(backoff(poll, 6), 32 * poll);
        assert_eq!(backoff(poll, 60), 32 * poll);
        assert_eq!(backoff(Duration::from_secs(20), 6), Duration::from_secs(300));
    }
}
