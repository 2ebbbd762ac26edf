//! Interrupted and cancelled work on real processes (issue 17): Ctrl-C on
//! `granflux run` cancels its sweep and a second `run` reuses what finished;
//! `cancel` removes the running attempts' chunk files and analyses the
//! points with finished runs; a job queued before its identical twin was
//! stored done takes the twin's run at lease time instead of running.

use crate::common;

use std::io::BufRead;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{BIN, coordinator, run, spawn, status, submit, wait_for_file, wait_until};
use serde_json::Value;

const LONG: Duration = Duration::from_secs(180);

/// Three MD jobs of ~2 s each (N = 1000, 600 t*).
const THREE_JOBS: &str =
    "name = \"three\"\ntau = 600.0\nseeds = 3\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [1000]\n";

/// Files under `dir` (recursively), relative names.
fn files_under(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else { return out };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(files_under(&p));
        } else {
            out.push(p.display().to_string());
        }
    }
    out
}

fn wait_for(what: &str, pred: impl Fn() -> bool) {
    let start = Instant::now();
    while !pred() {
        assert!(start.elapsed() < LONG, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn ctrl_c_on_run_cancels_its_sweep_and_a_second_run_reuses_the_finished_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let sweep = dir.path().join("three.toml");
    std::fs::write(&sweep, THREE_JOBS).unwrap();
    let mut child = Command::new(BIN)
        .args(["run", sweep.to_str().unwrap(), "--workers", "1", "--json", "--data", data.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Its stdout is read to the end (a closed pipe would stop it early).
    let (tx, rx) = std::sync::mpsc::channel();
    let stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines() {
            let _ = tx.send(line.unwrap());
        }
    });
    let first = rx.recv_timeout(LONG).unwrap();
    let submitted: Value = serde_json::from_str(&first).unwrap();
    assert_eq!(submitted["reused"], 0, "{submitted}");
    // One job stored done, the next one running.
    let url = submitted["coordinator"].as_str().unwrap().to_string();
    wait_for("the first finished job", || status(&url, "1").is_some_and(|s| s["jobs_done"].as_u64() >= Some(1)));
    let kill = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    reader.join().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "an interrupted run exits non-zero");
    assert!(err.contains("interrupted: sweep 1 cancelled"), "{err}");
    assert!(err.contains("reuses the finished runs"), "{err}");
    // Cancel removed the running attempt's chunks and checkpoints.
    assert_eq!(files_under(&data.join("chunks")), Vec::<String>::new());
    assert_eq!(files_under(&data.join("checkpoints")), Vec::<String>::new());

    // The sweep is stored cancelled, with its finished point analysed.
    {
        let addr = dir.path().join("addr");
        let _c = coordinator(&data, "127.0.0.1:0", &addr);
        let url = wait_for_file(&addr, Duration::from_secs(30));
        let s = status(&url, "1").expect("status");
        assert_eq!(s["state"], "cancelled", "{s}");
        let done = s["jobs_done"].as_u64().unwrap();
        assert!((1..3).contains(&done), "{s}");
        assert_eq!(s["jobs_cancelled"].as_u64().unwrap(), 3 - done, "{s}");
        assert_eq!(s["points_analyzed"], 1, "the point with finished runs is analysed: {s}");
    }

    // Running the same file again reuses the finished jobs and completes.
    let out = run(&["run", sweep.to_str().unwrap(), "--workers", "1", "--json", "--data", data.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let first: Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().next().unwrap()).unwrap();
    assert!(first["reused"].as_u64().unwrap() >= 1, "{first}");
}

#[test]
fn cancel_removes_the_running_attempts_chunks_and_analyses_finished_points() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let _c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let id = submit(dir.path(), &url, THREE_JOBS);
    let _w = spawn(&["worker", "--coordinator", &url, "--slots", "1", "--chunk-samples", "256"]);
    // The first job done and the second one's chunks stored.
    wait_until(&url, &id, "a finished job and chunks of the next", LONG, |s| {
        s["jobs_done"].as_u64().unwrap_or(0) >= 1 && s["samples_received"].as_u64().unwrap_or(0) >= 6000 + 512
    });
    assert!(!files_under(&data.join("chunks")).is_empty(), "the running attempt has chunk files");
    let out = run(&["cancel", &id, "--coordinator", &url]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(files_under(&data.join("chunks")), Vec::<String>::new(), "cancel removes the attempt's chunks");
    let s = status(&url, &id).unwrap();
    assert_eq!(s["state"], "cancelled");
    assert_eq!(s["points_analyzed"], 1, "the cancelled sweep's finished runs are analysed: {s}");
    let points = dir.path().join("points.parquet");
    let out = run(&["pull", &id, "--coordinator", &url, "--table", "points", "--out", points.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let reader =
        parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&points).unwrap())
            .unwrap()
            .build()
            .unwrap();
    let batch = reader.into_iter().next().unwrap().unwrap();
    // Analysed: either numbers from its finished runs or the reason it could
    // not be (one run is too few for an error estimate); never all null.
    let analysed = batch.column_by_name("n_runs").is_some_and(|c| c.null_count() == 0)
        || batch.column_by_name("analysis_error").is_some_and(|c| c.null_count() == 0);
    assert!(analysed, "{batch:?}");
}

#[test]
fn a_job_queued_before_its_twin_was_stored_takes_the_twins_run_instead_of_running() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let _c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let small =
        "name = \"twin\"\ntau = 20.0\nseeds = 2\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n";
    // Both submitted before any worker: nothing stored yet, nothing reused.
    let first = submit(dir.path(), &url, small);
    let second = submit(dir.path(), &url, small);
    let _w = spawn(&["worker", "--coordinator", &url, "--slots", "1"]);
    for id in [&first, &second] {
        let s = wait_until(&url, id, "the sweep", LONG, |s| s["state"] != "running");
        assert_eq!(s["state"], "done", "{s}");
    }
    let runs = dir.path().join("runs.parquet");
    let out = run(&["pull", &second, "--coordinator", &url, "--table", "runs", "--out", runs.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let reader =
        parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&runs).unwrap())
            .unwrap()
            .build()
            .unwrap();
    let batch = reader.into_iter().next().unwrap().unwrap();
    let attempts =
        batch.column_by_name("attempts").unwrap().as_any().downcast_ref::<arrow::array::Int64Array>().unwrap().clone();
    let paths =
        batch.column_by_name("run_path").unwrap().as_any().downcast_ref::<arrow::array::StringArray>().unwrap().clone();
    for i in 0..batch.num_rows() {
        assert_eq!(attempts.value(i), 0, "the second sweep's job {i} ran instead of taking its twin's run");
        assert!(paths.value(i).starts_with("runs/sweep-1/"), "{}", paths.value(i));
    }
    assert_eq!(files_under(&data.join("runs/sweep-2")), Vec::<String>::new());
}
