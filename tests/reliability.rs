//! Crash tests on real processes: a worker killed with SIGKILL mid-job, and
//! the coordinator killed with SIGKILL mid-sweep and restarted on the same
//! data directory. In both cases the sweep completes and every stored time
//! series is bit-identical to `granflux simulate` with the job's seed.

mod common;

use std::time::Duration;

use common::{check_md_runs_reproduce, coordinator, spawn, submit, wait_for_file, wait_until};

const LONG: Duration = Duration::from_secs(120);

#[test]
fn worker_killed_mid_job_is_replaced_and_data_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let _c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    // One job long enough (~2 s of MD) to be killed in the middle.
    let id = submit(
        dir.path(),
        &url,
        "name = \"k\"\ntau = 600.0\nseeds = 1\nrelax = 20.0\nseed = 4\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [1000]\n",
    );
    let mut victim = spawn(&["worker", "--coordinator", &url, "--slots", "1", "--chunk-samples", "256"]);
    let mid = wait_until(&url, &id, "the first chunks", LONG, |s| s["samples_received"].as_u64().unwrap_or(0) >= 512);
    assert_eq!(mid["jobs_done"], 0, "the job must still be running when the worker dies");
    victim.kill9();
    let _rescuer = spawn(&["worker", "--coordinator", &url, "--slots", "1"]);
    let done = wait_until(&url, &id, "completion", LONG, |s| s["state"] != "running");
    assert_eq!(done["state"], "done", "{done}");
    let (attempts, _) = check_md_runs_reproduce(dir.path(), &data, &url, &id, "600", "1000");
    assert_eq!(attempts, vec![2], "the dead attempt was superseded by a second one");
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
