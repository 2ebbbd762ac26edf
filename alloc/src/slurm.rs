//! The thin adapter over the Slurm commands (`sbatch`, `squeue`,
//! `scancel`), and the parsers of their output as pure functions.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::Tasks;

/// A Slurm command that failed (the message names the command line).
#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    /// The command could not be started (not found, not executable).
    #[error("`{command}` did not start: {source}")]
    DidNotStart {
        /// The command line.
        command: String,
        /// Why.
        source: std::io::Error,
    },
    /// The command exited unsuccessfully.
    #[error("`{command}` exited with {status}: {}", if stderr.is_empty() { "(no stderr)" } else { stderr })]
    Failed {
        /// The command line.
        command: String,
        /// `status N`, or the signal that ended it.
        status: String,
        /// Its standard error, lines joined with ` / `.
        stderr: String,
    },
    /// `sbatch` succeeded but printed no job id.
    #[error("`{command}` printed no job id: {stdout:?}")]
    NoJobId {
        /// The command line.
        command: String,
        /// What it printed.
        stdout: String,
    },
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
pub fn parse_squeue(stdout: &str, ours: &BTreeSet<u64>) -> (Tasks, BTreeSet<u64>) {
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
pub fn parse_job_id(stdout: &str) -> Option<u64> {
    let line = stdout.lines().map(str::trim).rfind(|l| !l.is_empty())?;
    line.split(';').next()?.trim().parse().ok()
}

/// What the workers are told through `--export`.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkerEnv {
    /// The coordinator's URL.
    pub coordinator: String,
    /// The token file's path (never the token itself).
    pub token_file: Option<PathBuf>,
    /// The CA certificate's path.
    pub ca_cert: Option<PathBuf>,
    /// Seconds a worker waits without work before exiting.
    pub idle_timeout: f64,
}

/// The sbatch arguments for an array of `k` tasks (k >= 1).
pub fn sbatch_args(k: u64, cpus: u64, env: &WorkerEnv, extra: &[String], script: &Path) -> Vec<String> {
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

/// A command line as one string, for logs and errors.
pub fn shell_line(program: &Path, args: &[String]) -> String {
    std::iter::once(program.display().to_string()).chain(args.iter().cloned()).collect::<Vec<_>>().join(" ")
}

/// Runs a command to its end: its stdout, or the error naming it.
fn run_command(program: &Path, args: &[String]) -> Result<String, SlurmError> {
    let command = shell_line(program, args);
    let out = match Command::new(program).args(args).output() {
        Ok(out) => out,
        Err(source) => return Err(SlurmError::DidNotStart { command, source }),
    };
    if out.status.success() {
        return Ok(String::from_utf8_lossy(&out.stdout).into_owned());
    }
    // One line: stderr's lines joined.
    let stderr = String::from_utf8_lossy(&out.stderr)
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" / ");
    let status = match out.status.code() {
        Some(c) => format!("status {c}"),
        None => out.status.to_string(),
    };
    Err(SlurmError::Failed { command, status, stderr })
}

/// The Slurm commands to call (paths or names on `PATH`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Slurm {
    /// `sbatch`.
    pub sbatch: PathBuf,
    /// `squeue`.
    pub squeue: PathBuf,
    /// `scancel`.
    pub scancel: PathBuf,
}

impl Slurm {
    /// Submits with these `sbatch` arguments: the array's job id.
    pub fn submit(&self, args: &[String]) -> Result<u64, SlurmError> {
        let stdout = run_command(&self.sbatch, args)?;
        parse_job_id(&stdout).ok_or_else(|| SlurmError::NoJobId {
            command: shell_line(&self.sbatch, args),
            stdout: stdout.trim().to_string(),
        })
    }

    /// The alive tasks of the array jobs `ours`, and which of them are
    /// still alive.
    pub fn tasks(&self, ours: &BTreeSet<u64>) -> Result<(Tasks, BTreeSet<u64>), SlurmError> {
        if ours.is_empty() {
            return Ok((Tasks::default(), BTreeSet::new()));
        }
        let ids = ours.iter().map(u64::to_string).collect::<Vec<_>>().join(",");
        let args: Vec<String> =
            ["-h", "-r", "-t", "all", "-o", "%F|%T", "-j", &ids].iter().map(|s| s.to_string()).collect();
        match run_command(&self.squeue, &args) {
            Ok(stdout) => Ok(parse_squeue(&stdout, ours)),
            // Every id has left slurmctld's memory (MinJobAge): none alive.
            Err(SlurmError::Failed { stderr, .. }) if stderr.contains("Invalid job id") => {
                Ok((Tasks::default(), BTreeSet::new()))
            }
            Err(e) => Err(e),
        }
    }

    /// Cancels the pending tasks of the array jobs `ours`.
    pub fn cancel_pending(&self, ours: &BTreeSet<u64>) -> Result<(), SlurmError> {
        if ours.is_empty() {
            return Ok(());
        }
        let mut args = vec!["--state=PENDING".to_string()];
        args.extend(ours.iter().map(u64::to_string));
        run_command(&self.scancel, &args).map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    /// A command that cannot start, or that fails, is named with its
    /// arguments and (for a failure) its status and stderr.
    #[test]
    fn failed_commands_name_the_command_line_and_stderr() {
        let missing = Slurm {
            sbatch: "/nonexistent/sbatch".into(),
            squeue: "/nonexistent/squeue".into(),
            scancel: "/nonexistent/scancel".into(),
        };
        let e = missing.submit(&["--parsable".into()]).unwrap_err().to_string();
        assert!(e.starts_with("`/nonexistent/sbatch --parsable` did not start: "), "{e}");
        let e = run_command(Path::new("sh"), &["-c".into(), "echo one >&2; echo two >&2; exit 3".into()])
            .unwrap_err()
            .to_string();
        assert_eq!(e, "`sh -c echo one >&2; echo two >&2; exit 3` exited with status 3: one / two");
    }
}
