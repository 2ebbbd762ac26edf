//! Crash tests on real processes: a worker killed with SIGKILL mid-job, and
//! the coordinator killed with SIGKILL mid-sweep and restarted on the same
//! data directory. In both cases the sweep completes and every stored time
//! series is bit-identical to `granflux simulate` with the job's seed.

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use granflux_format::read_timeseries;
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_granflux");

struct Proc(Child);

impl Proc {
    /// SIGKILL (std's `kill` sends SIGKILL on Unix) and reap.
    fn kill9(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill9();
    }
}

fn spawn(args: &[&str]) -> Proc {
    Proc(Command::new(BIN).args(args).stdout(Stdio::null()).stderr(Stdio::null()).spawn().expect("binary starts"))
}

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("binary runs")
}

fn wait_for_file(path: &Path) -> String {
    let start = Instant::now();
    loop {
        if let Ok(s) = std::fs::read_to_string(path)
            && s.ends_with('\n')
        {
            return s.trim().to_string();
        }
        assert!(start.elapsed() < Duration::from_secs(30), "{} did not appear", path.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn status(url: &str, id: &str) -> Option<Value> {
    let out = run(&["status", id, "--coordinator", url, "--json"]);
    if !out.status.success() {
        return None;
    }
    serde_json::from_slice(&out.stdout).ok()
}

fn wait_until(url: &str, id: &str, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
    let start = Instant::now();
    loop {
        if let Some(s) = status(url, id)
            && pred(&s)
        {
            return s;
        }
        assert!(start.elapsed() < Duration::from_secs(120), "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn coordinator(data: &Path, listen: &str, addr_file: &Path) -> Proc {
    let _ = std::fs::remove_file(addr_file);
    spawn(&[
        "coordinator",
        "--listen",
        listen,
        "--data",
        data.to_str().unwrap(),
        "--address-file",
        addr_file.to_str().unwrap(),
        "--lease-timeout",
        "2",
    ])
}

/// Every job of the sweep is done once and reproduces with `simulate`.
fn check_runs_reproduce(dir: &Path, data: &Path, url: &str, id: &str, tau: &str, n: &str) -> Vec<u64> {
    let runs_path = dir.join("runs.parquet");
    let out = run(&["pull", id, "--coordinator", url, "--table", "runs", "--out", runs_path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let file = std::fs::File::open(&runs_path).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
    let mut attempts = Vec::new();
    for batch in reader {
        let batch = batch.unwrap();
        let get_u = |name: &str| {
            batch.column_by_name(name).unwrap().as_any().downcast_ref::<arrow::array::UInt64Array>().unwrap().clone()
        };
        let get_s = |name: &str| {
            batch.column_by_name(name).unwrap().as_any().downcast_ref::<arrow::array::StringArray>().unwrap().clone()
        };
        let (seeds, paths, states, tries) = (get_u("seed"), get_s("run_path"), get_s("state"), get_u("attempts"));
        for i in 0..batch.num_rows() {
            assert_eq!(states.value(i), "done");
            attempts.push(tries.value(i));
            let stored = read_timeseries(&data.join(paths.value(i))).unwrap();
            let fresh = dir.join(format!("fresh-{}.parquet", seeds.value(i)));
            let seed = seeds.value(i).to_string();
            let out = run(&[
                "simulate",
                "--engine",
                "md",
                "--alpha",
                "0.8",
                "--n",
                n,
                "--tau",
                tau,
                "--seed",
                &seed,
                "--relax",
                "20",
                "--out",
                fresh.to_str().unwrap(),
            ]);
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            let again = read_timeseries(&fresh).unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(stored.tau.len(), again.tau.len());
            assert_eq!(bits(&stored.w_re), bits(&again.w_re), "seed {seed}");
            assert_eq!(bits(&stored.w_im), bits(&again.w_im), "seed {seed}");
            assert_eq!(bits(&stored.temperature), bits(&again.temperature), "seed {seed}");
            assert_eq!(stored.collisions, again.collisions, "seed {seed}");
        }
    }
    attempts
}

fn submit(dir: &Path, url: &str, toml: &str) -> String {
    let sweep = dir.join("sweep.toml");
    std::fs::write(&sweep, toml).unwrap();
    let out = run(&["submit", sweep.to_str().unwrap(), "--coordinator", url, "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    v["sweep_id"].as_u64().unwrap().to_string()
}

#[test]
fn worker_killed_mid_job_is_replaced_and_data_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let _c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr);
    // One job long enough (~2 s of MD) to be killed in the middle.
    let id = submit(
        dir.path(),
        &url,
        "name = \"k\"\ntau = 600.0\nseeds = 1\nrelax = 20.0\nseed = 4\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [1000]\n",
    );
    let mut victim = spawn(&["worker", "--coordinator", &url, "--slots", "1", "--chunk-samples", "256"]);
    let mid = wait_until(&url, &id, "the first chunks", |s| s["samples_received"].as_u64().unwrap_or(0) >= 512);
    assert_eq!(mid["jobs_done"], 0, "the job must still be running when the worker dies");
    victim.kill9();
    let _rescuer = spawn(&["worker", "--coordinator", &url, "--slots", "1"]);
    let done = wait_until(&url, &id, "completion", |s| s["state"] != "running");
    assert_eq!(done["state"], "done", "{done}");
    let attempts = check_runs_reproduce(dir.path(), &data, &url, &id, "600", "1000");
    assert_eq!(attempts, vec![2], "the dead attempt was superseded by a second one");
}

#[test]
fn coordinator_killed_and_restarted_completes_the_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let mut c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr);
    let id = submit(
        dir.path(),
        &url,
        "name = \"r\"\ntau = 150.0\nseeds = 6\nrelax = 20.0\nseed = 5\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [500]\n",
    );
    let _w1 = spawn(&["worker", "--coordinator", &url, "--slots", "1", "--chunk-samples", "128"]);
    let _w2 = spawn(&["worker", "--coordinator", &url, "--slots", "1", "--chunk-samples", "128"]);
    wait_until(&url, &id, "some finished jobs", |s| s["jobs_done"].as_u64().unwrap_or(0) >= 1);
    c.kill9();
    // Same address, same data directory; the workers reconnect by themselves.
    let listen = url.trim_start_matches("http://").to_string();
    let _c2 = coordinator(&data, &listen, &addr);
    wait_for_file(&addr);
    let done = wait_until(&url, &id, "completion after restart", |s| s["state"] != "running");
    assert_eq!(done["state"], "done", "{done}");
    assert_eq!(done["jobs_done"], 6);
    let attempts = check_runs_reproduce(dir.path(), &data, &url, &id, "150", "500");
    assert_eq!(attempts.len(), 6, "each job stored exactly once");
}
