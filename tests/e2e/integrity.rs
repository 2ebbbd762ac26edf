//! Stored run files that change on disk are caught, never served (issue 17):
//! one flipped bit, and another job's run file swapped in, make `pull` exit
//! non-zero with a message naming the file, and a new sweep that would reuse
//! the damaged run is refused likewise.

use crate::common;

use std::path::Path;
use std::time::Duration;

use common::{coordinator, run, spawn, submit, wait_for_file, wait_until};

const SWEEP: &str =
    "name = \"i\"\ntau = 4.0\nseeds = 2\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n";

fn pull(dir: &Path, url: &str, id: &str, table: &str) -> std::process::Output {
    let out = dir.join(format!("{table}.parquet"));
    run(&["pull", id, "--coordinator", url, "--table", table, "--out", out.to_str().unwrap()])
}

fn assert_refused_naming(out: &std::process::Output, file: &str, what: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{what}: exit 0");
    assert!(err.contains(file), "{what}: the message does not name {file}: {err}");
}

#[test]
fn flipped_bit_and_swapped_run_file_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let _c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let id = submit(dir.path(), &url, SWEEP);
    let _w = spawn(&["worker", "--coordinator", &url, "--slots", "2"]);
    let done = wait_until(&url, &id, "the sweep", Duration::from_secs(120), |s| s["state"] != "running");
    assert_eq!(done["state"], "done", "{done}");
    for table in ["runs", "timeseries"] {
        let out = pull(dir.path(), &url, &id, table);
        assert!(out.status.success(), "{table}: {}", String::from_utf8_lossy(&out.stderr));
    }

    let job1 = data.join("runs/sweep-1/job-1.parquet");
    let job2 = data.join("runs/sweep-1/job-2.parquet");
    let original = std::fs::read(&job1).unwrap();
    assert_ne!(original, std::fs::read(&job2).unwrap());

    // One bit flipped in the middle of job 1's file.
    let mut flipped = original.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x10;
    std::fs::write(&job1, &flipped).unwrap();
    for table in ["timeseries", "runs"] {
        let out = pull(dir.path(), &url, &id, table);
        assert_refused_naming(&out, "job-1.parquet", &format!("pull {table} of a flipped bit"));
        assert!(String::from_utf8_lossy(&out.stderr).contains("sha256"), "{}", String::from_utf8_lossy(&out.stderr));
    }
    // Reuse by an identical sweep checks the file too.
    let sweep = dir.path().join("again.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    let out = run(&["submit", sweep.to_str().unwrap(), "--coordinator", &url, "--json"]);
    assert_refused_naming(&out, "job-1.parquet", "reuse of a flipped bit");

    // Job 2's (intact, valid) file swapped in for job 1's.
    std::fs::copy(&job2, &job1).unwrap();
    let out = pull(dir.path(), &url, &id, "timeseries");
    assert_refused_naming(&out, "job-1.parquet", "pull of a swapped file");

    // Restored, everything is served again and reused.
    std::fs::write(&job1, &original).unwrap();
    let out = pull(dir.path(), &url, &id, "timeseries");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = run(&["submit", sweep.to_str().unwrap(), "--coordinator", &url, "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["reused"], 2, "{v}");
}
