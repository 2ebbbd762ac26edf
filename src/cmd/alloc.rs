//! `granflux alloc slurm ...`: submits worker job arrays through `sbatch`
//! while the coordinator has queued jobs and no free worker slot.
//!
//! The policy lives in `granflux-alloc`: the decision (`decide`) is a pure
//! function of the coordinator's counts (`GetCluster`), the array tasks this
//! process submitted that Slurm still holds (pending or running, from
//! `squeue`), and the limits; the Slurm commands are a thin adapter
//! (`granflux_alloc::slurm::Slurm`) around `sbatch` and `squeue`. This file
//! is the command: its flags, the connection, the poll loop and its log.
//!
//! Stop rule: the command exits 0 once the coordinator has reported no
//! queued and no running job at every poll for `--exit-after-idle` seconds
//! in a row (counted from the start, so an allocator with nothing to do
//! exits too; 0 means never), after cancelling its own tasks still pending
//! in Slurm (running workers drain by their `--idle-timeout`). With `--once`
//! it exits after one decision. It exits 1 after `--max-failures`
//! consecutive failed calls (`sbatch`, `squeue` or the coordinator), with
//! exponential backoff between them, naming the command and its stderr; 2
//! on bad flags or a refused token.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use granflux_alloc::slurm::{Slurm, WorkerEnv};
use granflux_alloc::{Allocator, Cluster, Decision, Event, Limits, Submission, backoff};
use granflux_proto::auth::BearerToken;
use granflux_proto::v1 as pb;
use granflux_proto::v1::sweeps_client::SweepsClient;

use crate::cmd::client::Conn;
use crate::usage::usage;

/// Cluster schedulers `alloc` can place workers through.
#[derive(Debug, clap::Subcommand)]
pub(crate) enum AllocCommand {
    /// Submit worker job arrays through `sbatch` while jobs are queued and no
    /// worker slot is free (see DEPLOY.md, "Slurm").
    Slurm(SlurmArgs),
}

/// Arguments of `granflux alloc slurm`.
#[derive(Debug, clap::Args)]
pub(crate) struct SlurmArgs {
    /// The coordinator, as the workers reach it too (its URL, token and CA
    /// are passed to them through `sbatch --export`; the token as a file
    /// path, never its value).
    #[command(flatten)]
    conn: Conn,
    /// The worker batch script.
    #[arg(long, default_value = "deploy/slurm/workers.sbatch")]
    script: PathBuf,
    /// Most worker array tasks of this allocator alive in Slurm at once
    /// (pending or running).
    #[arg(long, default_value_t = 16)]
    max_workers: u64,
    /// Most tasks per submitted array.
    #[arg(long, default_value_t = 8)]
    array_size: u64,
    /// CPUs per array task (`sbatch --cpus-per-task`); each worker runs one
    /// job per CPU.
    #[arg(long, default_value_t = 1)]
    cpus_per_worker: u64,
    /// Seconds a worker waits without work before exiting (passed to the
    /// workers as GRANFLUX_IDLE).
    #[arg(long, default_value_t = 300.0)]
    idle_timeout: f64,
    /// The sbatch command.
    #[arg(long, default_value = "sbatch")]
    sbatch: PathBuf,
    /// The squeue command.
    #[arg(long, default_value = "squeue")]
    squeue: PathBuf,
    /// The scancel command (used on exit for this allocator's tasks still pending).
    #[arg(long, default_value = "scancel")]
    scancel: PathBuf,
    /// An extra sbatch argument, after granflux's own (repeat for several:
    /// `--sbatch-arg=--partition=short --sbatch-arg=--time=2:00:00`).
    #[arg(long = "sbatch-arg", allow_hyphen_values = true)]
    sbatch_args: Vec<String>,
    /// Seconds between decisions.
    #[arg(long, default_value_t = 10.0)]
    poll: f64,
    /// Consecutive failed calls (sbatch, squeue, the coordinator) before
    /// giving up with exit code 1.
    #[arg(long, default_value_t = 5)]
    max_failures: u32,
    /// Exit 0 after this many seconds in a row without queued or running
    /// jobs (0: never).
    #[arg(long, default_value_t = 600.0)]
    exit_after_idle: f64,
    /// Make one decision (and submission) and exit.
    #[arg(long)]
    once: bool,
}

fn positive(name: &str, v: f64) -> anyhow::Result<Duration> {
    if v.is_finite() && v > 0.0 {
        Ok(Duration::from_secs_f64(v))
    } else {
        Err(usage(format!("{name} {v}: must be > 0 seconds")))
    }
}

fn export_safe(flag: &str, v: &str) -> anyhow::Result<()> {
    if v.contains(',') || v.chars().any(char::is_whitespace) {
        return Err(usage(format!("{flag} {v}: cannot be passed through sbatch --export (no commas or white space)")));
    }
    Ok(())
}

fn absolute(flag: &str, p: &Path) -> anyhow::Result<PathBuf> {
    let abs = std::path::absolute(p).map_err(|e| usage(format!("{flag} {}: {e}", p.display())))?;
    export_safe(flag, &abs.display().to_string())?;
    Ok(abs)
}

/// Runs the allocator.
pub(crate) fn run(cmd: AllocCommand) -> anyhow::Result<()> {
    match cmd {
        AllocCommand::Slurm(args) => slurm(args),
    }
}

fn log(start: Instant, msg: impl std::fmt::Display) {
    eprintln!("alloc [{:7.1}s] {msg}", start.elapsed().as_secs_f64());
}

fn slurm(args: SlurmArgs) -> anyhow::Result<()> {
    let poll = positive("--poll", args.poll)?;
    positive("--idle-timeout", args.idle_timeout)?;
    if !(args.exit_after_idle.is_finite() && args.exit_after_idle >= 0.0) {
        return Err(usage(format!("--exit-after-idle {}: must be >= 0 seconds (0: never)", args.exit_after_idle)));
    }
    for (flag, v) in [
        ("--max-workers", args.max_workers),
        ("--array-size", args.array_size),
        ("--cpus-per-worker", args.cpus_per_worker),
    ] {
        if v == 0 {
            return Err(usage(format!("{flag} 0: must be at least 1")));
        }
    }
    if args.max_failures == 0 {
        return Err(usage("--max-failures 0: must be at least 1"));
    }
    if !args.script.is_file() {
        return Err(usage(format!("--script {}: no such file", args.script.display())));
    }
    export_safe("--coordinator", &args.conn.coordinator)?;
    let token = args.conn.token()?;
    let ca = args.conn.ca()?;
    let env = WorkerEnv {
        coordinator: args.conn.coordinator.clone(),
        token_file: args.conn.token_file.as_deref().map(|p| absolute("--token-file", p)).transpose()?,
        ca_cert: args.conn.ca_cert.as_deref().map(|p| absolute("--ca-cert", p)).transpose()?,
        idle_timeout: args.idle_timeout,
    };
    let script = absolute("--script", &args.script)?;
    let limits =
        Limits { max_workers: args.max_workers, array_size: args.array_size, slots_per_worker: args.cpus_per_worker };
    let slurm = Slurm { sbatch: args.sbatch.clone(), squeue: args.squeue.clone(), scancel: args.scancel.clone() };
    let submission = Submission { script: &script, env: &env, extra_args: &args.sbatch_args };
    let exit_after_idle = (args.exit_after_idle > 0.0).then(|| Duration::from_secs_f64(args.exit_after_idle));

    let rt =
        tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    let url = &args.conn.coordinator;
    let endpoint =
        granflux_proto::auth::endpoint(url, ca.as_deref()).map_err(|e| usage(format!("--coordinator {url}: {e}")))?;
    let mut client = {
        let _guard = rt.enter();
        SweepsClient::with_interceptor(endpoint.connect_lazy(), BearerToken::new(token.as_ref()))
    };

    let start = Instant::now();
    log(
        start,
        format_args!(
            "coordinator {url}; script {}; at most {} workers, arrays of at most {}, {} CPU(s) each; poll {:?}",
            script.display(),
            limits.max_workers,
            limits.array_size,
            limits.slots_per_worker,
            poll
        ),
    );
    let mut allocator = Allocator::new();
    let mut failures = 0u32;
    let mut idle_since = Instant::now();
    let mut last_decision = None;
    loop {
        let step = rt.block_on(client.get_cluster(pb::GetClusterRequest {})).map_err(|s| {
            if matches!(s.code(), tonic::Code::Unauthenticated | tonic::Code::PermissionDenied) {
                Failure::Refused(s.message().to_string())
            } else {
                Failure::Call(format!("GetCluster on {url}: {} ({:?})", s.message(), s.code()))
            }
        });
        let step = step.and_then(|c| {
            let c = c.into_inner();
            let c = Cluster {
                jobs_queued: c.jobs_queued,
                jobs_running: c.jobs_running,
                workers_live: c.workers_live,
                slots_free: c.slots_free,
            };
            let step = allocator.step(c, &slurm, limits, &submission, &mut |e: Event| log_event(start, &e));
            step.map(|s| (c, s.tasks, s.decision)).map_err(|e| Failure::Call(e.to_string()))
        });
        match step {
            Ok((c, t, d)) => {
                failures = 0;
                if last_decision != Some(d) && !matches!(d, Decision::Submit(_)) {
                    log(
                        start,
                        format_args!(
                            "{d}: {} queued, {} running jobs; {} live workers, {} free slots; our tasks {} pending, {} running",
                            c.jobs_queued, c.jobs_running, c.workers_live, c.slots_free, t.pending, t.running
                        ),
                    );
                }
                last_decision = Some(d);
                if args.once {
                    return Ok(());
                }
                if c.jobs_queued + c.jobs_running > 0 {
                    idle_since = Instant::now();
                } else if let Some(limit) = exit_after_idle
                    && idle_since.elapsed() >= limit
                {
                    if let Err(m) = allocator.cancel_pending(&slurm) {
                        log(start, format_args!("could not cancel our pending tasks: {m}"));
                    }
                    log(
                        start,
                        format_args!(
                            "no queued or running job for {limit:?}: exiting ({} worker tasks submitted in all; \
                             running ones exit after their idle timeout)",
                            allocator.submitted_tasks()
                        ),
                    );
                    return Ok(());
                }
                std::thread::sleep(poll);
            }
            Err(Failure::Refused(msg)) => {
                return Err(usage(format!(
                    "the coordinator at {url} refused the call: {msg} (check --token-file / GRANFLUX_TOKEN)"
                )));
            }
            Err(Failure::Call(m)) => {
                failures += 1;
                if failures >= args.max_failures || args.once {
                    anyhow::bail!("giving up after {failures} consecutive failure(s); the last: {m}");
                }
                let wait = backoff(poll, failures);
                log(start, format_args!("failure {failures}/{}: {m}; retrying in {wait:?}", args.max_failures));
                std::thread::sleep(wait);
            }
        }
    }
}

/// A failed poll.
enum Failure {
    /// The coordinator refused the token (exit 2 at once).
    Refused(String),
    /// A call failed (the coordinator's or a Slurm command): retried.
    Call(String),
}

/// The log line of what a poll did.
fn log_event(start: Instant, e: &Event) {
    match e {
        Event::ArrayGone(id) => log(start, format_args!("array job {id}: no task left in Slurm")),
        Event::Submitted { array_job, tasks, jobs_queued, alive_before, command } => log(
            start,
            format_args!(
                "submitted array job {array_job} ({tasks} task(s)) for {jobs_queued} queued jobs, 0 free slots, {alive_before} of our tasks alive before: `{command}`"
            ),
        ),
    }
}
