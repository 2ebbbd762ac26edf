//! Crash tests on real processes: a worker killed with SIGKILL mid-job, and
//! the coordinator killed with SIGKILL mid-sweep and restarted on the same
//! data directory. In both cases the sweep completes and every stored time
//! series is bit-identical to `granflux simulate` with the job's seed.

use crate::common;

use std::time::Duration;

use common::{check_md_runs_reproduce, coordinator, spawn, submit, wait_for_file, wait_until};

const LONG: Duration = Duration::from_secs(120);

/// A coordinator with one long MD job (~2 s at N = 1000, 600 t*) whose
/// first worker (`victim_args`) is killed with SIGKILL once `samples` are
/// stored; a second worker finishes it. Returns the finished sweep's runs
/// checked bit for bit against `simulate`, and the attempt counts.
fn kill_worker_mid_job(seed: u64, victim_args: &[&str], samples: u64) -> (tempfile::TempDir, Vec<u64>) {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let _c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let id = submit(
        dir.path(),
        &url,
        &format!(
            "name = \"k\"\ntau = 600.0\nseeds = 1\nrelax = 20.0\nseed = {seed}\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [1000]\n"
        ),
    );
    let mut args = vec!["worker", "--coordinator", &url, "--slots", "1"];
    args.extend_from_slice(victim_args);
    let mut victim = spawn(&args);
    let mid =
        wait_until(&url, &id, "the first chunks", LONG, |s| s["samples_received"].as_u64().unwrap_or(0) >= samples);
    assert_eq!(mid["jobs_done"], 0, "the job must still be running when the worker dies");
    victim.kill9();
    let _rescuer = spawn(&["worker", "--coordinator", &url, "--slots", "1"]);
    let done = wait_until(&url, &id, "completion", LONG, |s| s["state"] != "running");
    assert_eq!(done["state"], "done", "{done}");
    let (attempts, _) = check_md_runs_reproduce(dir.path(), &data, &url, &id, "600", "1000");
    (dir, attempts)
}

#[test]
fn worker_killed_mid_job_is_replaced_and_data_is_exact() {
    let (_dir, attempts) = kill_worker_mid_job(4, &["--chunk-samples", "256"], 512);
    assert_eq!(attempts, vec![2], "the dead attempt was superseded by a second one");
}

/// Issue 6: a re-leased job resumes from the last checkpoint its dead
/// worker sent with a chunk, not from zero, and the stored series is still
/// bit-identical to an uninterrupted `granflux simulate`.
#[test]
fn resumed_job_continues_from_its_checkpoint_and_is_exact() {
    // A checkpoint with every chunk (the MD engine offers one at the first
    // clock rebase after each 256 samples).
    let (dir, attempts) = kill_worker_mid_job(5, &["--chunk-samples", "256", "--checkpoint-interval", "0"], 1024);
    assert_eq!(attempts, vec![2]);
    let data = dir.path().join("data");
    // check_md_runs_reproduce pulled the runs table: the second attempt
    // resumed after at least the 1024 samples seen before the kill minus a
    // chunk and a rebase (256 + 50 samples), and before the end (6000).
    let file = std::fs::File::open(dir.path().join("runs.parquet")).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
    let mut resumed = Vec::new();
    for batch in reader {
        let batch = batch.unwrap();
        let col = batch.column_by_name("resumed_from_sample").expect("runs table has resumed_from_sample");
        let col = col.as_any().downcast_ref::<arrow::array::Int64Array>().unwrap();
        resumed.extend(col.iter().map(|v| v.unwrap_or(0)));
    }
    assert_eq!(resumed.len(), 1);
    assert!((1024 - 306..6000).contains(&resumed[0]), "resumed from sample {}", resumed[0]);
    // Nothing of the dead attempt or its checkpoints is left behind.
    let leftovers: Vec<_> = ["chunks", "checkpoints"]
        .iter()
        .flat_map(|d| std::fs::read_dir(data.join(d)).into_iter().flatten().flatten().map(|e| e.path()))
        .collect();
    assert!(leftovers.is_empty(), "left behind: {leftovers:?}");
}

#[test]
fn coordinator_killed_and_restarted_completes_the_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let mut c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let id = submit(
        dir.path(),
        &url,
        "name = \"r\"\ntau = 150.0\nseeds = 6\nrelax = 20.0\nseed = 5\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [500]\n",
    );
    let _w1 = spawn(&["worker", "--coordinator", &url, "--slots", "1", "--chunk-samples", "128"]);
    let _w2 = spawn(&["worker", "--coordinator", &url, "--slots", "1", "--chunk-samples", "128"]);
    wait_until(&url, &id, "some finished jobs", LONG, |s| s["jobs_done"].as_u64().unwrap_or(0) >= 1);
    c.kill9();
    // Same address, same data directory; the workers reconnect by themselves.
    let listen = url.trim_start_matches("http://").to_string();
    let _c2 = coordinator(&data, &listen, &addr);
    wait_for_file(&addr, Duration::from_secs(30));
    let done = wait_until(&url, &id, "completion after restart", LONG, |s| s["state"] != "running");
    assert_eq!(done["state"], "done", "{done}");
    assert_eq!(done["jobs_done"], 6);
    let (attempts, _) = check_md_runs_reproduce(dir.path(), &data, &url, &id, "150", "500");
    assert_eq!(attempts.len(), 6, "each job stored exactly once");
}
