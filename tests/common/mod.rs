//! Helpers shared by the end-to-end tests: the real binary as child
//! processes that die with the test.

#![allow(dead_code)]

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

pub(crate) const BIN: &str = env!("CARGO_BIN_EXE_granflux");

/// A child process, killed with SIGKILL when dropped.
pub(crate) struct Proc(pub(crate) Child);

impl Proc {
    /// SIGKILL (std's `kill` on Unix) and reap.
    pub(crate) fn kill9(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill9();
    }
}

pub(crate) fn spawn(args: &[&str]) -> Proc {
    Proc(Command::new(BIN).args(args).stdout(Stdio::null()).stderr(Stdio::null()).spawn().expect("binary starts"))
}

pub(crate) fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("binary runs")
}

/// Waits for a file ending in a newline (an address file) and returns it trimmed.
pub(crate) fn wait_for_file(path: &Path, timeout: Duration) -> String {
    let start = Instant::now();
    loop {
        if let Ok(s) = std::fs::read_to_string(path)
            && s.ends_with('\n')
        {
            return s.trim().to_string();
        }
        assert!(start.elapsed() < timeout, "{} did not appear", path.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `granflux status ID --json`, or None when the coordinator does not answer.
pub(crate) fn status(url: &str, id: &str) -> Option<Value> {
    let out = run(&["status", id, "--coordinator", url, "--json"]);
    if !out.status.success() {
        return None;
    }
    serde_json::from_slice(&out.stdout).ok()
}

/// Polls the sweep's status until `pred` holds.
pub(crate) fn wait_until(url: &str, id: &str, what: &str, timeout: Duration, pred: impl Fn(&Value) -> bool) -> Value {
    let start = Instant::now();
    loop {
        if let Some(s) = status(url, id)
            && pred(&s)
        {
            return s;
        }
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The arguments of a coordinator on `listen` over `data`, writing its
/// address to `addr_file` (the default lease timeout).
pub(crate) fn coordinator_args<'a>(data: &'a Path, listen: &'a str, addr_file: &'a Path) -> [&'a str; 7] {
    ["coordinator", "--listen", listen, "--data", data.to_str().unwrap(), "--address-file", addr_file.to_str().unwrap()]
}

/// A coordinator on `listen` over `data` with a 2 s lease timeout, writing
/// its address to `addr_file`.
pub(crate) fn coordinator(data: &Path, listen: &str, addr_file: &Path) -> Proc {
    let _ = std::fs::remove_file(addr_file);
    let mut args = coordinator_args(data, listen, addr_file).to_vec();
    args.extend(["--lease-timeout", "2"]);
    spawn(&args)
}

/// Submits a sweep text; returns its id.
pub(crate) fn submit(dir: &Path, url: &str, toml: &str) -> String {
    let sweep = dir.join("sweep.toml");
    std::fs::write(&sweep, toml).unwrap();
    let out = run(&["submit", sweep.to_str().unwrap(), "--coordinator", url, "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    v["sweep_id"].as_u64().unwrap().to_string()
}

/// Pulls the `runs` table and, for every job, checks that its stored series
/// is bit-identical to `granflux simulate --engine md --alpha 0.8` with the
/// job's seed. Returns (attempts per job, bytes compared).
pub(crate) fn check_md_runs_reproduce(
    dir: &Path,
    data: &Path,
    url: &str,
    id: &str,
    tau: &str,
    n: &str,
) -> (Vec<u64>, u64) {
    let runs_path = dir.join("runs.parquet");
    let out = run(&["pull", id, "--coordinator", url, "--table", "runs", "--out", runs_path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let file = std::fs::File::open(&runs_path).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
    let mut attempts = Vec::new();
    let mut bytes = 0u64;
    for batch in reader {
        let batch = batch.unwrap();
        let get_u = |name: &str| {
            batch.column_by_name(name).unwrap().as_any().downcast_ref::<arrow::array::Int64Array>().unwrap().clone()
        };
        let get_s = |name: &str| {
            batch.column_by_name(name).unwrap().as_any().downcast_ref::<arrow::array::StringArray>().unwrap().clone()
        };
        let (seeds, paths, states, tries) = (get_s("seed"), get_s("run_path"), get_s("state"), get_u("attempts"));
        for i in 0..batch.num_rows() {
            assert_eq!(states.value(i), "done");
            attempts.push(tries.value(i) as u64);
            let stored = granflux_format::read_timeseries(&data.join(paths.value(i))).unwrap();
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
            let again = granflux_format::read_timeseries(&fresh).unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(stored.tau.len(), again.tau.len());
            for (name, a, b) in [
                ("tau", &stored.tau, &again.tau),
                ("w_re", &stored.w_re, &again.w_re),
                ("w_im", &stored.w_im, &again.w_im),
                ("wy_re", &stored.wy_re, &again.wy_re),
                ("wy_im", &stored.wy_im, &again.wy_im),
                ("temperature", &stored.temperature, &again.temperature),
                ("momentum", &stored.momentum, &again.momentum),
            ] {
                assert_eq!(bits(a), bits(b), "seed {seed}: column {name}");
            }
            assert_eq!(stored.collisions, again.collisions, "seed {seed}: collisions");
            bytes += 64 * stored.tau.len() as u64;
        }
    }
    (attempts, bytes)
}
