//! `granflux alloc slurm ...`: submits worker job arrays through `sbatch`
//! while the coordinator has queued jobs and no free worker slot.
//!
//! The decision ([`decide`]) is a pure function of the coordinator's counts
//! (`GetCluster`), the array tasks this process submitted that Slurm still
//! holds (pending or running, from `squeue`), and the limits. The Slurm
//! commands are a thin adapter ([`Slurm`]) around `sbatch` and `squeue`.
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

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::Context;
use granflux_proto::auth::BearerToken;
use granflux_proto::v1 as pb;
use granflux_proto::v1::sweeps_client::SweepsClient;

use crate::cmd::runner::Conn;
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

/// What the coordinator reports (`GetCluster`), as a domain type.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Cluster {
    pub(crate) jobs_queued: u64,
    pub(crate) jobs_running: u64,
    pub(crate) workers_live: u64,
    pub(crate) slots_free: u64,
}

/// This allocator's array tasks that Slurm still holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Tasks {
    /// Waiting for resources or starting (PENDING, CONFIGURING, REQUEUED...).
    pub(crate) pending: u64,
    /// Running (RUNNING, SUSPENDED...).
    pub(crate) running: u64,
}

impl Tasks {
    fn alive(&self) -> u64 {
        self.pending + self.running
    }
}

/// Limits of one allocator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Limits {
    pub(crate) max_workers: u64,
    pub(crate) array_size: u64,
    pub(crate) slots_per_worker: u64,
}

/// The outcome of one decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Decision {
    /// Nothing is queued.
    NothingQueued,
    /// Jobs are queued but some worker slot is free (it will lease them).
    SlotsFree(u64),
    /// Tasks already submitted and not yet serving cover the queue.
    Covered { starting: u64 },
    /// The maximum number of tasks is alive.
    AtMax { alive: u64 },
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
pub(crate) fn decide(c: Cluster, t: Tasks, l: Limits) -> Decision {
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

/// Classifies one Slurm job state (`squeue -o %T`): Some(true) pending-like,
/// Some(false) running-like, None ended or ending.
fn state_class(state: &str) -> Option<bool> {
    match state {
        "PENDING" | "CONFIGURING" | "REQUEUED" | "REQUEUE_HOLD" | "REQUEUE_FED" | "RESV_DEL_HOLD" => Some(true),
        "RUNNING" | "SUSPENDED" | "STOPPED" | "RESIZING" | "SIGNALING" => Some(false),
        _ => None,
    }
}

/// Parses `squeue -h -r -t all -o %F|%T` (array job id, state; one line per
/// task): the alive tasks among `ours`, and the array job ids still alive.
pub(crate) fn parse_squeue(stdout: &str, ours: &BTreeSet<u64>) -> (Tasks, BTreeSet<u64>) {
    let mut tasks = Tasks::default();
    let mut alive = BTreeSet::new();
    for line in stdout.lines() {
        let Some((id, state)) = line.trim().split_once('|') else { continue };
        let Ok(id) = id.trim().parse::<u64>() else { continue };
        if !ours.contains(&id) {
            continue;
        }
        match state_class(state.trim()) {
            Some(true) => tasks.pending += 1,
            Some(false) => tasks.running += 1,
            None => continue,
        }
        alive.insert(id);
    }
    (tasks, alive)
}

/// The job id in `sbatch --parsable` output (`ID` or `ID;CLUSTER`).
pub(crate) fn parse_job_id(stdout: &str) -> Option<u64> {
    let line = stdout.lines().map(str::trim).rfind(|l| !l.is_empty())?;
    line.split(';').next()?.trim().parse().ok()
}

/// What the workers are told through `--export`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct WorkerEnv {
    pub(crate) coordinator: String,
    pub(crate) token_file: Option<PathBuf>,
    pub(crate) ca_cert: Option<PathBuf>,
    pub(crate) idle_timeout: f64,
}

/// The sbatch arguments for an array of `k` tasks (k >= 1).
pub(crate) fn sbatch_args(k: u64, cpus: u64, env: &WorkerEnv, extra: &[String], script: &Path) -> Vec<String> {
    let mut export =
        format!("--export=ALL,GRANFLUX_COORDINATOR={},GRANFLUX_IDLE={}", env.coordinator, env.idle_timeout);
    if let Some(f) = &env.token_file {
        export.push_str(&format!(",GRANFLUX_TOKEN_FILE={}", f.display()));
    }
    if let Some(f) = &env.ca_cert {
        export.push_str(&format!(",GRANFLUX_CA_CERT={}", f.display()));
    }
    let mut args = vec![
        "--parsable".to_string(),
        format!("--array=0-{}", k.max(1) - 1),
        format!("--cpus-per-task={cpus}"),
        export,
    ];
    args.extend(extra.iter().cloned());
    args.push(script.display().to_string());
    args
}

/// A failed external command, for the log and the final error.
#[derive(Debug)]
struct CallError(String);

/// The thin adapter over the Slurm commands.
struct Slurm {
    sbatch: PathBuf,
    squeue: PathBuf,
    scancel: PathBuf,
}

fn shell_line(program: &Path, args: &[String]) -> String {
    std::iter::once(program.display().to_string()).chain(args.iter().cloned()).collect::<Vec<_>>().join(" ")
}

fn run_command(program: &Path, args: &[String]) -> Result<(String, String), CallError> {
    let line = shell_line(program, args);
    let out =
        Command::new(program).args(args).output().map_err(|e| CallError(format!("`{line}` did not start: {e}")))?;
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    // One line: stderr's lines joined.
    let stderr = String::from_utf8_lossy(&out.stderr)
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" / ");
    if out.status.success() {
        Ok((stdout, stderr))
    } else {
        let status = match out.status.code() {
            Some(c) => format!("status {c}"),
            None => out.status.to_string(),
        };
        Err(CallError(format!(
            "`{line}` exited with {status}: {}",
            if stderr.is_empty() { "(no stderr)" } else { &stderr }
        )))
    }
}

impl Slurm {
    fn submit(&self, args: &[String]) -> Result<u64, CallError> {
        let (stdout, _) = run_command(&self.sbatch, args)?;
        parse_job_id(&stdout).ok_or_else(|| {
            CallError(format!("`{}` printed no job id: {:?}", shell_line(&self.sbatch, args), stdout.trim()))
        })
    }

    fn tasks(&self, ours: &BTreeSet<u64>) -> Result<(Tasks, BTreeSet<u64>), CallError> {
        if ours.is_empty() {
            return Ok((Tasks::default(), BTreeSet::new()));
        }
        let ids = ours.iter().map(u64::to_string).collect::<Vec<_>>().join(",");
        let args: Vec<String> =
            ["-h", "-r", "-t", "all", "-o", "%F|%T", "-j", &ids].iter().map(|s| s.to_string()).collect();
        match run_command(&self.squeue, &args) {
            Ok((stdout, _)) => Ok(parse_squeue(&stdout, ours)),
            // Every id has left slurmctld's memory (MinJobAge): none alive.
            Err(CallError(m)) if m.contains("Invalid job id") => Ok((Tasks::default(), BTreeSet::new())),
            Err(e) => Err(e),
        }
    }

    fn cancel_pending(&self, ours: &BTreeSet<u64>) -> Result<(), CallError> {
        if ours.is_empty() {
            return Ok(());
        }
        let mut args = vec!["--state=PENDING".to_string()];
        args.extend(ours.iter().map(u64::to_string));
        run_command(&self.scancel, &args).map(|_| ())
    }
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
    let mut state = State { ours: BTreeSet::new(), submitted_tasks: 0 };
    let mut failures = 0u32;
    let mut idle_since = Instant::now();
    let mut last_decision = None;
    loop {
        let step = rt.block_on(client.get_cluster(pb::GetClusterRequest {})).map_err(|s| {
            if matches!(s.code(), tonic::Code::Unauthenticated | tonic::Code::PermissionDenied) {
                Failure::Refused(s.message().to_string())
            } else {
                Failure::Call(CallError(format!("GetCluster on {url}: {} ({:?})", s.message(), s.code())))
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
            state.step(start, c, &slurm, limits, &env, &args.sbatch_args, &script).map_err(Failure::Call)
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
                    if let Err(CallError(m)) = slurm.cancel_pending(&state.ours) {
                        log(start, format_args!("could not cancel our pending tasks: {m}"));
                    }
                    log(
                        start,
                        format_args!(
                            "no queued or running job for {limit:?}: exiting ({} worker tasks submitted in all; \
                             running ones exit after their idle timeout)",
                            state.submitted_tasks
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
            Err(Failure::Call(CallError(m))) => {
                failures += 1;
                if failures >= args.max_failures || args.once {
                    anyhow::bail!("giving up after {failures} consecutive failure(s); the last: {m}");
                }
                let wait = poll.saturating_mul(1 << (failures - 1).min(5)).min(Duration::from_secs(300));
                log(start, format_args!("failure {failures}/{}: {m}; retrying in {wait:?}", args.max_failures));
                std::thread::sleep(wait);
            }
        }
    }
}

enum Failure {
    Refused(String),
    Call(CallError),
}

/// What the allocator remembers between polls.
struct State {
    /// Array job ids it submitted that still have tasks in Slurm.
    ours: BTreeSet<u64>,
    submitted_tasks: u64,
}

impl State {
    /// One poll: our tasks from squeue, the decision, the submission.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        start: Instant,
        c: Cluster,
        slurm: &Slurm,
        limits: Limits,
        env: &WorkerEnv,
        extra: &[String],
        script: &Path,
    ) -> Result<(Cluster, Tasks, Decision), CallError> {
        let (t, alive) = slurm.tasks(&self.ours)?;
        for gone in self.ours.difference(&alive) {
            log(start, format_args!("array job {gone}: no task left in Slurm"));
        }
        self.ours = alive;
        let d = decide(c, t, limits);
        if let Decision::Submit(k) = d {
            let sargs = sbatch_args(k, limits.slots_per_worker, env, extra, script);
            let id = slurm.submit(&sargs)?;
            self.ours.insert(id);
            self.submitted_tasks += k;
            log(
                start,
                format_args!(
                    "submitted array job {id} ({k} task(s)) for {} queued jobs, 0 free slots, {} of our tasks alive before: `{}`",
                    c.jobs_queued,
                    t.alive(),
                    shell_line(&slurm.sbatch, &sargs)
                ),
            );
        }
        Ok((c, t, d))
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
    fn squeue_output_counts_only_our_alive_tasks() {
        let ours: BTreeSet<u64> = [7, 9].into_iter().collect();
        let out = "7|PENDING\n7|RUNNING\n7|COMPLETED\n8|RUNNING\n9|COMPLETING\n9|CONFIGURING\ngarbage\n";
        let (t, alive) = parse_squeue(out, &ours);
        assert_eq!(t, Tasks { pending: 2, running: 1 });
        assert_eq!(alive, ours);
        let (t, alive) = parse_squeue("9|COMPLETED\n", &ours);
        assert_eq!((t, alive.len()), (Tasks::default(), 0));
    }

    #[test]
    fn sbatch_job_ids_parse_with_or_without_a_cluster() {
        assert_eq!(parse_job_id("1234\n"), Some(1234));
        assert_eq!(parse_job_id("55;cluster\n"), Some(55));
        assert_eq!(parse_job_id("Submitted batch job 5\n"), None);
        assert_eq!(parse_job_id(""), None);
    }

    #[test]
    fn sbatch_arguments_export_paths_not_the_token() {
        let env = WorkerEnv {
            coordinator: "http://h:7070".into(),
            token_file: Some("/s/token".into()),
            ca_cert: None,
            idle_timeout: 30.0,
        };
        let a = sbatch_args(3, 2, &env, &["--partition=short".into()], Path::new("/x/workers.sbatch"));
        assert_eq!(
            a,
            [
                "--parsable",
                "--array=0-2",
                "--cpus-per-task=2",
                "--export=ALL,GRANFLUX_COORDINATOR=http://h:7070,GRANFLUX_IDLE=30,GRANFLUX_TOKEN_FILE=/s/token",
                "--partition=short",
                "/x/workers.sbatch"
            ]
        );
    }
}
