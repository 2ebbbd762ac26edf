//! A real Prometheus server (Debian's `prometheus` package) scrapes the
//! dashboard's `/metrics` every second during a sweep, with the
//! coordinator's token as its bearer credential; its HTTP API then shows
//! the job counters rising to the sweep's job count. Before the sweep, the
//! text itself has a `# HELP` for every family, every counter at zero and
//! `granflux_build_info`; Prometheus' metadata API shows the same HELP.
//!
//! Without the `prometheus` binary the test prints why and passes, except
//! where `GRANFLUX_REQUIRE_PROMETHEUS=1` (set by `.ci/run`, which installs
//! it) makes a missing server a failure.

mod common;
mod httpc;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use common::{BIN, Proc, wait_for_file};
use serde_json::Value;

const TOKEN: &str = "prometheus-test-token-0123456789";

fn prometheus() -> Option<PathBuf> {
    let found = std::env::var_os("PATH")
        .and_then(|p| p.to_str().map(|p| p.split(':').map(|d| Path::new(d).join("prometheus")).find(|p| p.is_file())))
        .flatten();
    if found.is_none() {
        assert!(
            std::env::var("GRANFLUX_REQUIRE_PROMETHEUS").as_deref() != Ok("1"),
            "GRANFLUX_REQUIRE_PROMETHEUS=1 but no prometheus on PATH (apt-get install prometheus; .ci/run does)"
        );
        eprintln!("skipping the Prometheus test: no prometheus on PATH (Debian: apt-get install prometheus)");
    }
    found
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// `query` percent-encoded for a URL's query string.
fn encode(query: &str) -> String {
    query
        .bytes()
        .map(|b| match b {
            b'a'..=b'z' | b'A'..=b'Z' | b'0'..=b'9' | b'_' | b'.' | b'-' => (b as char).to_string(),
            _ => format!("%{b:02X}"),
        })
        .collect()
}

/// The counters the coordinator creates at start-up, each series as it is
/// written (name and labels).
const ZERO_AT_START: &[&str] = &[
    "granflux_leases_total",
    "granflux_jobs_completed_total",
    "granflux_jobs_failed_total",
    "granflux_attempt_failures_total",
    "granflux_workers_registered_total",
    "granflux_chunks_ingested_total",
    "granflux_samples_ingested_total",
    "granflux_ingested_bytes_total",
    "granflux_storage_pauses_total",
    "granflux_spot_checks_total{outcome=\"confirmed\"}",
    "granflux_spot_checks_total{outcome=\"mismatch\"}",
    "granflux_spot_checks_total{outcome=\"settled\"}",
    "granflux_runs_quarantined_total",
    "granflux_workers_found_odd_total",
    "granflux_request_latency_seconds_count{method=\"LeaseJob\"}",
    "granflux_request_latency_seconds_count{method=\"CompleteJob\"}",
];

/// Checks the text of a scrape before any sweep: every family (a `# TYPE`
/// line) has a non-empty `# HELP`, every counter of [`ZERO_AT_START`] is
/// there at 0, `granflux_build_info` is 1 with its labels, and the process
/// metrics are there. Returns the families.
fn check_text_at_start_up(text: &str) -> Vec<String> {
    let mut families = Vec::new();
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# TYPE ") {
            let name = rest.split(' ').next().unwrap();
            let help = text.lines().find_map(|l| l.strip_prefix(&format!("# HELP {name} ")));
            assert!(help.is_some_and(|h| !h.trim().is_empty()), "{name} has no HELP line:\n{text}");
            families.push(name.to_string());
        }
    }
    for series in ZERO_AT_START {
        let value = text.lines().find_map(|l| l.strip_prefix(series).and_then(|v| v.strip_prefix(' ')));
        assert_eq!(value, Some("0"), "{series} is not 0 at start-up:\n{text}");
    }
    let build = text.lines().find(|l| l.starts_with("granflux_build_info{")).expect("granflux_build_info");
    assert!(build.contains(&format!("version=\"{}\"", env!("CARGO_PKG_VERSION"))), "{build}");
    let revision = build.split("git_revision=\"").nth(1).and_then(|r| r.split('"').next()).unwrap_or("");
    assert!(!revision.is_empty(), "{build}");
    assert!(build.ends_with(" 1"), "{build}");
    for name in
        ["process_resident_memory_bytes", "process_cpu_seconds_total", "process_open_fds", "process_start_time_seconds"]
    {
        assert!(families.iter().any(|f| f == name), "no {name}:\n{text}");
    }
    assert!(
        !text.lines().any(|l| !l.starts_with('#') && l.contains("sweep_id=")),
        "per-sweep series without a sweep:\n{text}"
    );
    families
}

fn unix_now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_secs_f64()
}

/// `/api/v1/query_range` of `query` over [start, end] at 1 s: the values
/// of each series found.
fn query_range(prom: &str, query: &str, start: f64, end: f64) -> Vec<Vec<f64>> {
    let path = format!("/api/v1/query_range?query={query}&start={start:.3}&end={end:.3}&step=1");
    let r = httpc::get(prom, &path, &[]);
    assert_eq!(r.status, 200, "{path}: {r:?}");
    let v: Value = serde_json::from_str(&r.body).unwrap();
    assert_eq!(v["status"], "success", "{}", r.body);
    v["data"]["result"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["values"].as_array().unwrap().iter().map(|p| p[1].as_str().unwrap().parse().unwrap()).collect())
        .collect()
}

#[test]
fn prometheus_scrapes_the_job_counters_rising_during_a_sweep() {
    let Some(prometheus) = prometheus() else { return };
    let dir = tempfile::tempdir().unwrap();
    let token = dir.path().join("token");
    std::fs::write(&token, format!("{TOKEN}\n")).unwrap();
    let (grpc_file, http_file) = (dir.path().join("grpc.addr"), dir.path().join("http.addr"));
    let _coord = Proc(
        Command::new(BIN)
            .args(["coordinator", "--listen", "127.0.0.1:0", "--http", "127.0.0.1:0", "--data"])
            .arg(dir.path().join("data"))
            .arg("--address-file")
            .arg(&grpc_file)
            .arg("--http-address-file")
            .arg(&http_file)
            .arg("--token-file")
            .arg(&token)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let url = wait_for_file(&grpc_file, Duration::from_secs(30));
    let http = wait_for_file(&http_file, Duration::from_secs(30)).trim_start_matches("http://").to_string();
    let bearer = format!("Bearer {TOKEN}");
    let scraped = httpc::get(&http, "/metrics", &[("authorization", &bearer)]);
    assert_eq!(scraped.status, 200, "{scraped:?}");
    let families = check_text_at_start_up(&scraped.body);

    let port = free_port();
    let prom = format!("127.0.0.1:{port}");
    let config = dir.path().join("prometheus.yml");
    std::fs::write(
        &config,
        format!(
            "global:\n  scrape_interval: 1s\n  scrape_timeout: 1s\n  evaluation_interval: 1s\nscrape_configs:\n  - job_name: granflux\n    metrics_path: /metrics\n    authorization:\n      type: Bearer\n      credentials_file: {}\n    static_configs:\n      - targets: ['{http}']\n",
            token.display()
        ),
    )
    .unwrap();
    let _prometheus = Proc(
        Command::new(&prometheus)
            .arg(format!("--config.file={}", config.display()))
            .arg(format!("--storage.tsdb.path={}", dir.path().join("tsdb").display()))
            .arg(format!("--web.listen-address={prom}"))
            .arg("--log.level=warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("prometheus starts"),
    );
    let start = Instant::now();
    while std::net::TcpStream::connect(&prom).is_err() || httpc::get(&prom, "/-/ready", &[]).status != 200 {
        assert!(start.elapsed() < Duration::from_secs(60), "prometheus on {prom} not ready after 60 s");
        std::thread::sleep(Duration::from_millis(200));
    }

    // Prometheus scrapes its first time up to one interval after it is
    // ready: wait for a scrape before the sweep starts, so every completion
    // falls between scrapes (on a quiet core the whole sweep once took 8 s
    // and the first scrape saw all six jobs done).
    let ready = Instant::now();
    while query_range(&prom, "up", unix_now() - 5.0, unix_now()).is_empty() {
        assert!(ready.elapsed() < Duration::from_secs(60), "prometheus did not scrape {http} within 60 s");
        std::thread::sleep(Duration::from_millis(250));
    }
    let t0 = unix_now();
    let sweep = dir.path().join("sweep.toml");
    std::fs::write(
        &sweep,
        "name = \"scraped\"\ntau = 6000.0\nseeds = 3\nseed = 5\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [200, 400]\n",
    )
    .unwrap();
    let out = Command::new(BIN)
        .args(["submit", sweep.to_str().unwrap(), "--coordinator", &url, "--token-file", token.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let _worker = Proc(
        Command::new(BIN)
            .args(["worker", "--coordinator", &url, "--slots", "1", "--token-file", token.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    // Followed through the dashboard's JSON (it holds the token).
    let start = Instant::now();
    loop {
        let r = httpc::get(&http, "/api/sweeps/1", &[("authorization", &bearer)]);
        let v: Value = serde_json::from_str(&r.body).unwrap_or(Value::Null);
        if v["state"] == "done" {
            break;
        }
        assert!(v["state"] != "failed", "the sweep failed: {v}");
        assert!(start.elapsed() < Duration::from_secs(600), "the sweep did not finish in 600 s: {v}");
        std::thread::sleep(Duration::from_millis(500));
    }
    // Two more scrapes after the end.
    std::thread::sleep(Duration::from_secs(3));
    let t1 = unix_now();

    let up = query_range(&prom, "up", t0, t1);
    assert!(up.len() == 1 && up[0].iter().all(|v| *v == 1.0), "scrapes failed (up): {up:?}");
    let completed = query_range(&prom, "granflux_jobs_completed_total", t0, t1);
    assert_eq!(completed.len(), 1, "granflux_jobs_completed_total: {completed:?}");
    let c = &completed[0];
    assert_eq!(c.first().copied(), Some(0.0), "the counter is scraped at 0 before the first completion: {c:?}");
    assert!(c.windows(2).all(|w| w[0] <= w[1]), "the counter went down: {c:?}");
    assert_eq!(c.last().copied(), Some(6.0), "6 jobs completed: {c:?}");
    let distinct = c.windows(2).filter(|w| w[1] > w[0]).count();
    assert!(distinct >= 2, "the counter was not seen rising during the sweep: {c:?}");
    let done = query_range(&prom, "granflux_jobs%7Bstate%3D%22done%22%7D", t0, t1);
    assert_eq!(done.len(), 1);
    assert!(done[0].first() < done[0].last() && done[0].last() == Some(&6.0), "{done:?}");
    for (metric, least) in [
        ("granflux_leases_total", 6.0),
        ("granflux_samples_ingested_total", 6.0 * 3000.0),
        ("granflux_ingested_bytes_total", 6.0 * 3000.0 * 64.0),
        ("granflux_request_latency_seconds_count{method=\"LeaseJob\"}", 6.0),
        ("granflux_request_latency_seconds_count{method=\"CompleteJob\"}", 6.0),
    ] {
        let s = query_range(&prom, &encode(metric), t0, t1);
        let last = s.first().and_then(|v| v.last()).copied().unwrap_or(0.0);
        assert!(last >= least, "{metric}: {last} < {least} ({s:?})");
    }
    let build = query_range(&prom, "granflux_build_info", t0, t1);
    assert!(build.len() == 1 && build[0].iter().all(|v| *v == 1.0), "granflux_build_info: {build:?}");
    // The sweep's series ended with it: none in the last scrape.
    let progress = httpc::get(&http, "/metrics", &[("authorization", &bearer)]);
    assert!(!progress.body.contains("granflux_sweep_progress_ratio{"), "{}", progress.body);

    // Prometheus read a HELP for every family it scraped.
    let r = httpc::get(&prom, "/api/v1/metadata", &[]);
    assert_eq!(r.status, 200, "{r:?}");
    let meta: Value = serde_json::from_str(&r.body).unwrap();
    for family in &families {
        let help = meta["data"][family.as_str()][0]["help"].as_str().unwrap_or("");
        assert!(!help.is_empty(), "Prometheus has no HELP for {family}: {}", meta["data"][family.as_str()]);
    }
}
