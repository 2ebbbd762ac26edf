//! Scale benchmark (issue 17): the real `granflux coordinator` binary on
//! 127.0.0.1:0 and W simulated workers (lightweight tonic clients in this
//! process, one connection each, no engine) on a sweep of J tiny jobs (10
//! samples each, in points of at most 1000 seeds). Each worker registers,
//! then leases, uploads one chunk and completes until the queue is
//! drained. Reports jobs (leases) per second from the first lease to the
//! last completion, p50/p99 of the LeaseJob call, the coordinator's CPU
//! seconds and peak RSS (`/proc/PID/stat`, `VmHWM` of `/proc/PID/status`),
//! its RSS after the sweep was submitted, and the database size per job.
//!
//! `cargo run --release -p granflux-coordinator --example scale -- WORKERS JOBS [GRANFLUX_BINARY]`
//! (the binary defaults to `target/release/granflux`; build it first).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use granflux_proto::v1 as pb;
use granflux_proto::v1::sweeps_client::SweepsClient;
use granflux_proto::v1::workers_client::WorkersClient;

/// Samples per job (tau = 1.0 at the default interval 0.1).
const SAMPLES: usize = 10;
/// Seeds per point (at most the sweep format's 10,000).
const SEEDS_PER_POINT: u64 = 1000;

/// (user + system CPU seconds, VmHWM kB, VmRSS kB) of a process.
fn proc_usage(pid: u32) -> (f64, u64, u64) {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the command name (which ends at the last ')').
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(0.0);
    // utime and stime are fields 14 and 15 of stat: 11 and 12 after ')'.
    let cpu = (ticks(11) + ticks(12)) / 100.0;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let kb = |key: &str| {
        status
            .lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    (cpu, kb("VmHWM:"), kb("VmRSS:"))
}

fn file_size(p: &Path) -> u64 {
    std::fs::metadata(p).map_or(0, |m| m.len())
}

fn dir_size(p: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(p) else { return 0 };
    entries
        .flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => dir_size(&e.path()),
            _ => e.metadata().map_or(0, |m| m.len()),
        })
        .sum()
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    let workers: usize = args.get(1).map_or(200, |s| s.parse().expect("WORKERS: a number"));
    let jobs: u64 = args.get(2).map_or(20_000, |s| s.parse().expect("JOBS: a number"));
    let bin = PathBuf::from(args.get(3).map_or("target/release/granflux", String::as_str));
    assert!(bin.is_file(), "{}: no such binary (cargo build --release first)", bin.display());
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let coordinator = Child(
        Command::new(&bin)
            .args(["coordinator", "--listen", "127.0.0.1:0", "--lease-timeout", "60"])
            .arg("--data")
            .arg(&data)
            .arg("--address-file")
            .arg(&addr)
            .env("GRANFLUX_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("coordinator starts"),
    );
    let pid = coordinator.0.id();
    let url = loop {
        if let Ok(s) = std::fs::read_to_string(&addr)
            && s.ends_with('\n')
        {
            break s.trim().to_string();
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let (_, _, rss_idle) = proc_usage(pid);
    // Points of up to SEEDS_PER_POINT seeds, one alpha each.
    let points = jobs.div_ceil(SEEDS_PER_POINT);
    let seeds = jobs / points;
    let alphas: Vec<String> = (0..points).map(|k| format!("{:.4}", 0.5 + 0.45 * k as f64 / points as f64)).collect();
    let toml = format!(
        "name = \"scale\"\ntau = 1.0\nseeds = {seeds}\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [{}]\nn = [100]\n",
        alphas.join(", ")
    );
    let mut sweeps = SweepsClient::connect(url.clone()).await.unwrap();
    let t_submit = Instant::now();
    let reply = sweeps
        .submit_sweep(pb::SubmitSweepRequest { toml, source_name: "scale".into(), force: true })
        .await
        .unwrap()
        .into_inner();
    let submit_s = t_submit.elapsed().as_secs_f64();
    let (cpu_submitted, _, rss_submitted) = proc_usage(pid);
    let started = Instant::now();
    let mut tasks = Vec::new();
    for w in 0..workers {
        let url = url.clone();
        tasks.push(tokio::spawn(async move {
            let mut client = WorkersClient::connect(url).await.unwrap();
            let id = client
                .register_worker(pb::RegisterWorkerRequest {
                    hostname: format!("sim-{w}"),
                    slots: 1,
                    version: "bench".into(),
                })
                .await
                .unwrap()
                .into_inner();
            let mut latencies = Vec::new();
            loop {
                let t = Instant::now();
                let req = pb::LeaseJobRequest { worker_id: id.worker_id, worker_secret: id.worker_secret.clone() };
                let lease = client.lease_job(req).await.unwrap().into_inner();
                latencies.push(t.elapsed().as_secs_f64());
                if lease.job.is_none() {
                    if lease.drained {
                        break;
                    }
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
                let x: Vec<f64> = (0..SAMPLES).map(|k| (k as f64 * 0.37).sin()).collect();
                let chunk = pb::Chunk {
                    attempt_id: lease.attempt_id,
                    attempt_secret: lease.attempt_secret.clone(),
                    seq: 0,
                    first_sample: 0,
                    tau: (0..SAMPLES).map(|k| k as f64 * 0.1).collect(),
                    w_re: x.clone(),
                    w_im: x.clone(),
                    wy_re: x.clone(),
                    wy_im: x,
                    temperature: vec![0.98; SAMPLES],
                    collisions: (0..SAMPLES as u64).collect(),
                    momentum: vec![0.0; SAMPLES],
                    checkpoint: Vec::new(),
                    modes: Vec::new(),
                };
                let samples = granflux_proto::wire::samples_from_chunk(&chunk, 0).unwrap();
                let samples_sha256 = granflux_proto::wire::SampleDigest::of(&samples).to_vec();
                client.upload_chunks(tokio_stream::iter(vec![chunk])).await.unwrap();
                client
                    .complete_job(pb::CompleteJobRequest {
                        attempt_id: lease.attempt_id,
                        attempt_secret: lease.attempt_secret,
                        samples: SAMPLES as u64,
                        chunks: 1,
                        samples_sha256,
                        ..Default::default()
                    })
                    .await
                    .unwrap();
            }
            latencies
        }));
    }
    let mut latencies = Vec::new();
    for t in tasks {
        latencies.extend(t.await.unwrap());
    }
    let wall = started.elapsed().as_secs_f64();
    let (cpu_done, hwm_done, _) = proc_usage(pid);
    // The points' analyses run after the last completion.
    let mut analysed = 0;
    let t_analysis = Instant::now();
    while t_analysis.elapsed() < Duration::from_secs(600) {
        let s = sweeps.get_sweep(pb::GetSweepRequest { sweep_id: reply.sweep_id }).await.unwrap().into_inner();
        analysed = s.points_analyzed;
        if s.points_analyzed >= s.points_total {
            break;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let analysis_s = t_analysis.elapsed().as_secs_f64();
    let (cpu_end, hwm_end, _) = proc_usage(pid);
    latencies.sort_by(f64::total_cmp);
    let db = file_size(&data.join("granflux.sqlite")) + file_size(&data.join("granflux.sqlite-wal"));
    let runs = dir_size(&data.join("runs"));
    let n_jobs = reply.jobs;
    println!("workers {workers}, jobs {n_jobs} ({points} points of {seeds} seeds, {SAMPLES} samples each)");
    println!(
        "submit: {submit_s:.2} s, coordinator CPU {cpu_submitted:.2} s, RSS idle {rss_idle} kB -> {rss_submitted} kB after submit"
    );
    println!(
        "run: {wall:.2} s, {:.0} jobs/s (lease + chunk + completion each); LeaseJob p50 {:.2} ms, p99 {:.2} ms over {} calls",
        n_jobs as f64 / wall,
        percentile(&latencies, 0.5) * 1e3,
        percentile(&latencies, 0.99) * 1e3,
        latencies.len()
    );
    println!(
        "coordinator CPU {:.1} s during the run ({:.2} ms a job), {:.1} s total; peak RSS (VmHWM) {hwm_done} kB at the last completion, {hwm_end} kB after the analyses ({analysis_s:.1} s, {analysed} of {points} points analysed)",
        cpu_done - cpu_submitted,
        (cpu_done - cpu_submitted) * 1e3 / n_jobs as f64,
        cpu_end
    );
    println!(
        "database {db} bytes ({:.0} bytes a job); run files {runs} bytes ({:.0} bytes a job)",
        db as f64 / n_jobs as f64,
        runs as f64 / n_jobs as f64
    );
    drop(coordinator);
}
