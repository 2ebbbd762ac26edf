//! Retries on real processes (issue 17): `granflux retry` queues a sweep's
//! failed jobs again (authorised by the token like every user call), and a
//! worker stopped with SIGTERM sends a final checkpoint, hands its job back
//! without using up an attempt, and exits 0.

use crate::common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::{BIN, Proc, wait_for_file};
use serde_json::Value;

const LONG: Duration = Duration::from_secs(180);
const TOKEN: &str = "retries-test-token-0123456789abcdef";

/// One MD job of 12,000 samples (N = 1000, 1200 t*, a few seconds).
const ONE_JOB: &str =
    "name = \"one\"\ntau = 1200.0\nseeds = 1\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [1000]\n";

struct Cluster {
    dir: tempfile::TempDir,
    url: String,
    _coordinator: Proc,
}

impl Cluster {
    /// A coordinator with a token, a 2 s lease, one attempt and one expiry
    /// per job.
    fn start() -> Cluster {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("token"), TOKEN).unwrap();
        let c = Proc(
            Command::new(BIN)
                .args(["coordinator", "--listen", "127.0.0.1:0", "--data", "data", "--address-file", "addr"])
                .args(["--lease-timeout", "2", "--max-attempts", "1", "--max-expiries", "1", "--token-file", "token"])
                .current_dir(dir.path())
                .env_remove("GRANFLUX_TOKEN")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap(),
        );
        let url = wait_for_file(&dir.path().join("addr"), Duration::from_secs(30));
        Cluster { dir, url, _coordinator: c }
    }

    fn cli(&self, args: &[&str]) -> std::process::Output {
        Command::new(BIN)
            .args(args)
            .args(["--coordinator", &self.url, "--token-file", "token"])
            .current_dir(self.dir.path())
            .env_remove("GRANFLUX_TOKEN")
            .output()
            .unwrap()
    }

    fn worker(&self, extra: &[&str]) -> Proc {
        Proc(
            Command::new(BIN)
                .args(["worker", "--coordinator", &self.url, "--token-file", "token", "--slots", "1"])
                .args(extra)
                .current_dir(self.dir.path())
                .env_remove("GRANFLUX_TOKEN")
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap(),
        )
    }

    fn status(&self) -> Value {
        let out = self.cli(&["status", "1", "--json"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    }

    fn wait(&self, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
        let start = std::time::Instant::now();
        loop {
            let s = self.status();
            if pred(&s) {
                return s;
            }
            assert!(start.elapsed() < LONG, "timed out waiting for {what}: {s}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn submit(&self) {
        std::fs::write(self.dir.path().join("one.toml"), ONE_JOB).unwrap();
        let out = self.cli(&["submit", "one.toml"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }

    /// The runs table's column `name` of the only job.
    fn run_column(&self, name: &str) -> u64 {
        let out = self.cli(&["pull", "1", "--table", "runs", "--out", "runs.parquet"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let file = std::fs::File::open(self.dir.path().join("runs.parquet")).unwrap();
        let mut reader =
            parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
        let batch = reader.next().unwrap().unwrap();
        let col = batch.column_by_name(name).unwrap();
        col.as_any().downcast_ref::<arrow::array::Int64Array>().unwrap().value(0) as u64
    }
}

#[test]
fn a_failed_job_is_queued_again_by_retry_with_the_token() {
    let c = Cluster::start();
    c.submit();
    // The only attempt dies with its worker: the job fails for good.
    let mut victim = c.worker(&["--chunk-samples", "256"]);
    c.wait("chunks", |s| s["samples_received"].as_u64().unwrap_or(0) >= 256);
    victim.kill9();
    let s = c.wait("the job to fail", |s| s["state"] != "running");
    assert_eq!(s["state"], "failed", "{s}");

    // Without the token: refused, nothing changes.
    let out = Command::new(BIN).args(["retry", "1", "--coordinator", &c.url]).env_remove("GRANFLUX_TOKEN").output();
    let out = out.unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(c.status()["state"], "failed");
    // A job that is not the sweep's, or not failed, is refused by name.
    let out = c.cli(&["retry", "1", "--job", "7"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("job 7 is not a job of sweep 1"));

    let out = c.cli(&["retry", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("1 jobs queued"), "{}", String::from_utf8_lossy(&out.stdout));
    assert_eq!(c.status()["state"], "running");
    let _w = c.worker(&[]);
    let s = c.wait("the retried job", |s| s["state"] != "running");
    assert_eq!(s["state"], "done", "{s}");
    assert_eq!(c.run_column("attempts"), 1, "the retry reset the attempt count");
    let out = c.cli(&["retry", "1", "--job", "1"]);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("is done, not failed"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn sigterm_on_a_worker_hands_its_job_back_at_a_checkpoint_and_exits_zero() {
    let c = Cluster::start();
    c.submit();
    let mut w = c.worker(&["--chunk-samples", "256", "--checkpoint-interval", "1"]);
    c.wait("chunks", |s| s["samples_received"].as_u64().unwrap_or(0) >= 1024);
    let term = Command::new("kill").args(["-TERM", &w.0.id().to_string()]).status().unwrap();
    assert!(term.success());
    let exit = w.0.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut w.0.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(exit.code(), Some(0), "a worker stopped with SIGTERM exits 0: {err}");
    assert!(err.contains("SIGTERM received: stopping the running jobs at their next checkpoint"), "logged: {err}");
    // Handed back at once (no lease expiry): queued, not failed, although
    // the coordinator allows one attempt only.
    let s = c.status();
    assert_eq!((s["jobs_queued"].as_u64(), s["jobs_failed"].as_u64()), (Some(1), Some(0)), "{s}");
    let _w = c.worker(&[]);
    let s = c.wait("the handed-back job", |s| s["state"] != "running");
    assert_eq!(s["state"], "done", "{s}");
    assert_eq!(c.run_column("attempts"), 1, "the handed-back attempt does not count");
    assert!(c.run_column("resumed_from_sample") > 0, "resumed from the final checkpoint");
}
