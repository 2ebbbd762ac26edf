//! `granflux alloc slurm` end to end.
//!
//! Two tests drive the real binary against a real coordinator with stand-in
//! `sbatch`/`squeue`/`scancel` scripts (no Slurm needed): repeated sbatch
//! failures end in exit 1 naming the command and its stderr; submissions
//! follow the queue up to the maximum, and the allocator exits when the
//! queue stays empty, cancelling its pending tasks.
//!
//! The third runs `deploy/slurm/test-cluster.sh` with this build: a real
//! single-node Slurm (munged, slurmctld, slurmd) on 127.0.0.1, the
//! coordinator as a Slurm job, and array tasks (from alloc, and by hand
//! through the address file) running small sweeps. Without Slurm it is skipped with a message,
//! unless GRANFLUX_REQUIRE_SLURM=1 (CI), where it fails.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{BIN, Proc, wait_for_file};

const TOKEN: &str = "slurm-test-token-0123456789";

const SWEEP: &str = r#"
name = "alloc"
tau = 10.0
sample_interval = 0.05
seeds = 3
seed = 5
relax = 10.0

[[scan]]
engine = "md"
alpha = [0.9]
n = [200, 300]
"#;

fn script(dir: &Path, name: &str, body: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, format!("#!/bin/sh\n{body}")).unwrap();
    Command::new("chmod").arg("+x").arg(&p).status().unwrap();
    p
}

/// A coordinator with a token and a queued 6-job sweep, no workers.
fn queued(dir: &Path) -> (Proc, String, PathBuf) {
    let token = dir.join("token");
    std::fs::write(&token, TOKEN).unwrap();
    let addr = dir.join("addr");
    let data = dir.join("data");
    let proc = Proc(
        Command::new(BIN)
            .args(["coordinator", "--listen", "127.0.0.1:0", "--data", data.to_str().unwrap()])
            .args(["--address-file", addr.to_str().unwrap(), "--token-file", token.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let sweep = dir.join("sweep.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    let out = Command::new(BIN)
        .args(["submit", sweep.to_str().unwrap(), "--coordinator", &url, "--token-file", token.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    (proc, url, token)
}

fn alloc(url: &str, token: &Path, worker_script: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(BIN);
    c.args(["alloc", "slurm", "--coordinator", url, "--token-file", token.to_str().unwrap()])
        .args(["--script", worker_script.to_str().unwrap()])
        .args(extra);
    c
}

#[test]
fn alloc_gives_up_after_repeated_sbatch_failures() {
    let dir = tempfile::tempdir().unwrap();
    let (_coord, url, token) = queued(dir.path());
    let workers = script(dir.path(), "workers.sbatch", "exit 0\n");
    let sbatch = script(
        dir.path(),
        "fake-sbatch",
        "echo 'sbatch: error: Batch job submission failed: fake outage' >&2\nexit 1\n",
    );
    let start = Instant::now();
    let out =
        alloc(&url, &token, &workers, &["--sbatch", sbatch.to_str().unwrap(), "--max-failures", "3", "--poll", "0.2"])
            .output()
            .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let last = stderr.lines().last().unwrap();
    assert!(last.contains("giving up after 3 consecutive failure"), "{last}");
    assert!(last.contains("fake-sbatch --parsable --array=0-5"), "{last}");
    assert!(last.contains("fake outage"), "{last}");
    // Backoff: 0.2 s then 0.4 s between the three attempts.
    assert_eq!(stderr.matches("retrying in").count(), 2, "{stderr}");
    assert!(start.elapsed() >= Duration::from_millis(600), "{:?}", start.elapsed());
    assert!(!stderr.contains(TOKEN), "the token leaked into the log");

    // --once: one decision, one submission, exit 0.
    let ok = script(dir.path(), "ok-sbatch", "echo 77\n");
    let out = alloc(&url, &token, &workers, &["--sbatch", ok.to_str().unwrap(), "--once", "--array-size", "4"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("submitted array job 77 (4 task(s)) for 6 queued jobs"), "{stderr}");
}

#[test]
fn alloc_follows_the_queue_up_to_the_maximum_and_exits_when_it_empties() {
    let dir = tempfile::tempdir().unwrap();
    let (_coord, url, token) = queued(dir.path());
    let workers = script(dir.path(), "workers.sbatch", "exit 0\n");
    let state = dir.path().join("submitted");
    let calls = dir.path().join("sbatch-calls");
    let cancels = dir.path().join("scancel-calls");
    // sbatch: job ids 41, 42, ...; remembers "ID TASKS" for squeue.
    let sbatch = script(
        dir.path(),
        "fake-sbatch",
        &format!(
            r#"echo "$@" >> {calls}
id=$((41 + $(cat {state} 2>/dev/null | wc -l)))
for a in "$@"; do case "$a" in --array=0-*) n=$((${{a#--array=0-}} + 1));; esac; done
echo "$id $n" >> {state}
echo "$id;testcluster"
"#,
            calls = calls.display(),
            state = state.display()
        ),
    );
    // squeue: every submitted task stays pending.
    let squeue = script(
        dir.path(),
        "fake-squeue",
        &format!(
            "while read id n; do i=0; while [ $i -lt $n ]; do echo \"$id|PENDING\"; i=$((i+1)); done; done < {}\n",
            state.display()
        ),
    );
    let scancel = script(dir.path(), "fake-scancel", &format!("echo \"$@\" >> {}\n", cancels.display()));
    let mut child = alloc(
        &url,
        &token,
        &workers,
        &[
            "--sbatch",
            sbatch.to_str().unwrap(),
            "--squeue",
            squeue.to_str().unwrap(),
            "--scancel",
            scancel.to_str().unwrap(),
            "--max-workers",
            "3",
            "--array-size",
            "2",
            "--idle-timeout",
            "7",
            "--poll",
            "0.2",
            "--exit-after-idle",
            "1",
            "--sbatch-arg=--partition=short",
        ],
    )
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    // Two arrays (2 tasks, then the 1 left under the maximum of 3), then nothing.
    let start = Instant::now();
    while std::fs::read_to_string(&state).map(|s| s.lines().count()).unwrap_or(0) < 2 {
        assert!(start.elapsed() < Duration::from_secs(20), "alloc did not submit twice");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_secs(1));
    let submitted = std::fs::read_to_string(&state).unwrap();
    assert_eq!(submitted, "41 2\n42 1\n");
    let sbatch_calls = std::fs::read_to_string(&calls).unwrap();
    let first = sbatch_calls.lines().next().unwrap();
    assert!(
        first.starts_with("--parsable --array=0-1 --cpus-per-task=1 --export=ALL,GRANFLUX_COORDINATOR="),
        "{first}"
    );
    assert!(first.contains("GRANFLUX_IDLE=7,GRANFLUX_TOKEN_FILE=/"), "{first}");
    assert!(first.ends_with(&format!("--partition=short {}", workers.display())), "{first}");
    assert!(!sbatch_calls.contains(TOKEN), "the token itself must not be exported");

    // The queue empties (cancelled): the allocator cancels its pending tasks and exits 0.
    let out = Command::new(BIN)
        .args(["cancel", "1", "--coordinator", &url, "--token-file", token.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            panic!("alloc did not exit after the queue emptied");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut log = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut log).unwrap();
    assert!(status.success(), "{log}");
    assert!(log.contains("submitted array job 41 (2 task(s))"), "{log}");
    assert!(log.contains("submitted array job 42 (1 task(s))"), "{log}");
    assert!(log.contains("at the maximum (3 of our tasks alive)"), "{log}");
    assert!(log.contains("no queued or running job for 1s: exiting"), "{log}");
    assert!(!log.contains(TOKEN));
    assert_eq!(std::fs::read_to_string(&cancels).unwrap(), "--state=PENDING 41 42\n");
    assert_eq!(std::fs::read_to_string(&calls).unwrap().lines().count(), 2);
}

fn slurm_installed() -> bool {
    let on_path = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join("slurmctld").is_file()))
        .unwrap_or(false);
    on_path || Path::new("/usr/sbin/slurmctld").is_file()
}

fn is_root() -> bool {
    Command::new("id").arg("-u").output().map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0").unwrap_or(false)
}

#[test]
fn real_slurm_cluster_runs_a_sweep_on_worker_array_tasks() {
    let required = std::env::var("GRANFLUX_REQUIRE_SLURM").is_ok_and(|v| v == "1");
    if !slurm_installed() || !is_root() {
        let why = if slurm_installed() {
            "the test cluster's daemons run as root"
        } else {
            "slurmctld not installed (apt-get install slurm-wlm munge)"
        };
        assert!(!required, "GRANFLUX_REQUIRE_SLURM=1 but {why}");
        eprintln!("skipped: {why}; set GRANFLUX_REQUIRE_SLURM=1 to make this a failure");
        return;
    }
    let results = tempfile::tempdir().unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/slurm/test-cluster.sh");
    let start = Instant::now();
    let mut child = Command::new("bash")
        .arg(&script)
        .arg(BIN)
        .env("GRANFLUX_SLURM_RESULTS", results.path())
        .env("PATH", format!("{}:/usr/sbin:/sbin", std::env::var("PATH").unwrap_or_default()))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The script bounds each of its waits; this is the last resort (SIGTERM
    // lets its trap stop the daemons it started).
    let pid = child.id().to_string();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(400) {
            let _ = Command::new("kill").args(["-TERM", &pid]).status();
            let _ = child.wait();
            panic!("test-cluster.sh still running after 400 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let mut stdout = String::new();
    let mut stderr = String::new();
    std::io::Read::read_to_string(child.stdout.as_mut().unwrap(), &mut stdout).unwrap();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    eprintln!("{stderr}{stdout}");
    assert!(status.success(), "test-cluster.sh failed ({status}):\n{stderr}");
    assert!(stdout.contains("test-cluster: OK"), "{stdout}");

    // The pulled runs table: every job done, one row each.
    let file = std::fs::File::open(results.path().join("runs.parquet")).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
    let mut rows = 0;
    for batch in reader {
        let batch = batch.unwrap();
        let states = batch
            .column_by_name("state")
            .unwrap()
            .as_any()
            .downcast_ref::<arrow::array::StringArray>()
            .unwrap()
            .clone();
        for i in 0..batch.num_rows() {
            assert_eq!(states.value(i), "done");
            rows += 1;
        }
    }
    assert_eq!(rows, 6);
    // Slurm's own record: completed tasks of granflux-workers arrays.
    let jobcomp = std::fs::read_to_string(results.path().join("jobcomp.txt")).unwrap();
    let workers: Vec<&str> = jobcomp.lines().filter(|l| l.contains("Name=granflux-workers")).collect();
    let tasks = workers.len();
    // At least one task from alloc and the one submitted by hand, all array
    // tasks that ended by themselves; and the coordinator job.
    assert!(tasks >= 2, "{jobcomp}");
    assert!(workers.iter().all(|l| l.contains("JobState=COMPLETED") && l.contains("ArrayTaskId=")), "{jobcomp}");
    assert!(jobcomp.contains("Name=granflux-coordinator"), "{jobcomp}");
    let alloc_log = std::fs::read_to_string(results.path().join("alloc.log")).unwrap();
    assert!(alloc_log.contains("submitted array job"), "{alloc_log}");
    eprintln!("real Slurm: {tasks} worker array tasks, {:.1} s in all", start.elapsed().as_secs_f64());
}
