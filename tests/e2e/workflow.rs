//! The physicist's workflow (issue 18) with the real binary: results and
//! tables out of a data directory without a server (and beside a live
//! one), Parquet or CSV by extension, `GRANFLUX_COORDINATOR` for every
//! client, `granflux workers`, the coordinator's and the worker's logs,
//! and server reflection in both versions.

use crate::common;

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use arrow::array::RecordBatch;
use common::{BIN, Proc, wait_for_file, wait_until};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;

/// Three MD sizes, two seeds each: a few CPU-seconds, enough for an
/// extrapolation with one degree of freedom (so a chi2 per dof).
const SWEEP: &str = r#"
name = "wf"
tau = 20.0
sample_interval = 0.04
seeds = 2
seed = 5
relax = 10.0

[[scan]]
engine = "md"
alpha = [0.9]
n = [200, 250, 300]
"#;

/// The binary with `env` set and the client variables of the caller's
/// environment removed, so a developer's own settings cannot leak in.
fn granflux(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(BIN);
    c.args(args).env_remove("GRANFLUX_COORDINATOR").env_remove("GRANFLUX_TOKEN").env_remove("GRANFLUX_LOG");
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("binary runs")
}

fn ok(out: &Output) -> String {
    assert!(out.status.success(), "exit {:?}, stderr: {}", out.status.code(), String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout.clone()).unwrap()
}

fn refused(out: &Output) -> String {
    assert_eq!(out.status.code(), Some(2), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stderr.clone()).unwrap()
}

/// A child with its stderr in `log` and `env` set (client variables
/// removed first, as in [`granflux`]).
fn spawn_logged(args: &[&str], log: &Path, env: &[(&str, &str)]) -> Proc {
    let mut c = Command::new(BIN);
    c.args(args).env_remove("GRANFLUX_COORDINATOR").env_remove("GRANFLUX_TOKEN").env_remove("GRANFLUX_LOG");
    for (k, v) in env {
        c.env(k, v);
    }
    Proc(c.stdout(Stdio::null()).stderr(File::create(log).unwrap()).spawn().expect("binary starts"))
}

/// A coordinator on 127.0.0.1:0 over `data`; returns it and its URL.
fn coordinator(dir: &Path, data: &Path, extra: &[&str]) -> (Proc, String, PathBuf) {
    let addr = dir.join(format!("addr-{}", extra.len()));
    let log = dir.join(format!("coordinator-{}.log", extra.len()));
    let mut args = vec![
        "coordinator",
        "--listen",
        "127.0.0.1:0",
        "--data",
        data.to_str().unwrap(),
        "--address-file",
        addr.to_str().unwrap(),
        "--lease-timeout",
        "2",
    ];
    args.extend_from_slice(extra);
    let p = spawn_logged(&args, &log, &[]);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    (p, url, log)
}

/// Runs [`SWEEP`] with `granflux run` into `dir/data`.
fn run_sweep(dir: &Path) -> PathBuf {
    let data = dir.join("data");
    let sweep = dir.join("sweep.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    ok(&granflux(&["run", sweep.to_str().unwrap(), "--workers", "2", "--data", data.to_str().unwrap()], &[]));
    data
}

fn batches(path: &Path) -> Vec<RecordBatch> {
    let reader = ParquetRecordBatchReaderBuilder::try_new(File::open(path).unwrap()).unwrap().build().unwrap();
    reader.collect::<Result<_, _>>().unwrap()
}

fn rows(path: &Path) -> usize {
    batches(path).iter().map(RecordBatch::num_rows).sum()
}

#[test]
fn results_and_tables_come_out_of_a_data_directory_without_a_server() {
    let dir = tempfile::tempdir().unwrap();
    let data = run_sweep(dir.path());
    let d = data.to_str().unwrap();

    // `results` prints what `run` prints at the end, with theory and chi2.
    let text = ok(&granflux(&["results", d], &[]));
    assert!(text.starts_with("sweep 1 (wf), done"), "{text}");
    for part in ["points:", "nu~ th", "c th", "N/N_c", "extrapolations (N -> infinity):", "chi2/dof", "theory"] {
        assert!(text.contains(part), "no {part:?} in\n{text}");
    }
    assert_eq!(text.lines().filter(|l| l.starts_with("  md ")).count(), 3, "{text}");
    // A shell-1 sweep has no per-shell rows or k -> 0 limits to show.
    assert!(!text.contains("shells (every") && !text.contains("k -> 0 limits"), "{text}");
    let v: Value = serde_json::from_str(&ok(&granflux(&["results", d, "--sweep", "wf", "--json"], &[]))).unwrap();
    assert_eq!((v["shells"].as_array().map(Vec::len), v["k_limits"].as_array().map(Vec::len)), (Some(0), Some(0)));
    let points = v["points"].as_array().unwrap();
    assert_eq!((points.len(), v["state"].as_str()), (3, Some("done")), "{v}");
    for p in points {
        assert!(p["nu_tilde_theory"].as_f64().is_some_and(|x| x > 0.0), "{p}");
        assert!(p["n_over_n_critical"].as_f64().is_some_and(|x| x > 0.0 && x < 1.0), "{p}");
        assert!(p["nu_tilde"].as_f64().is_some_and(f64::is_finite), "{p}");
    }
    let ex = &v["extrapolations"][0];
    assert!(ex["nu_tilde_chi2_per_dof"].as_f64().is_some_and(|x| x >= 0.0), "{ex}");
    assert!(ex["c_theory"].as_f64().is_some_and(|x| x > 0.0), "{ex}");
    let err = refused(&granflux(&["results", d, "--sweep", "nope"], &[]));
    assert!(err.contains("--sweep nope: no such sweep") && err.contains("1 (wf)"), "{err}");
    let err = refused(&granflux(&["results", dir.path().join("missing").to_str().unwrap()], &[]));
    assert!(err.contains("no such data directory"), "{err}");

    // `pull --data`: CSV by extension, several tables with {table}, stdout.
    let csv = dir.path().join("points.csv");
    ok(&granflux(&["pull", "1", "--data", d, "--table", "points", "--out", csv.to_str().unwrap()], &[]));
    let csv_text = std::fs::read_to_string(&csv).unwrap();
    let header: Vec<&str> = csv_text.lines().next().unwrap().split(',').collect();
    for col in ["point_id", "engine", "alpha", "n", "nu_tilde", "nu_tilde_err", "nu_tilde_theory"] {
        assert!(header.contains(&col), "no {col} in the CSV header {header:?}");
    }
    assert_eq!(csv_text.lines().count(), 1 + 3, "{csv_text}");
    let pattern = dir.path().join("{table}.parquet");
    ok(&granflux(
        &[
            "pull",
            "1",
            "--data",
            d,
            "--table",
            "points",
            "--table",
            "extrapolations",
            "--out",
            pattern.to_str().unwrap(),
        ],
        &[],
    ));
    assert_eq!(rows(&dir.path().join("points.parquet")), 3);
    assert_eq!(rows(&dir.path().join("extrapolations.parquet")), 1);
    let stdout = ok(&granflux(&["pull", "1", "--data", d, "--table", "points", "--out", "-"], &[]));
    assert_eq!(stdout, csv_text, "--out - writes the same CSV to stdout");

    // Refused by name, nothing written.
    let txt = dir.path().join("points.txt");
    let err = refused(&granflux(&["pull", "1", "--data", d, "--table", "points", "--out", txt.to_str().unwrap()], &[]));
    assert!(err.contains("points.txt") && err.contains(".parquet or .csv"), "{err}");
    assert!(!txt.exists());
    let err =
        refused(&granflux(&["pull", "1", "--data", d, "--table", "points", "--table", "runs", "--out", "x.csv"], &[]));
    assert!(err.contains("{table}"), "{err}");
    let err = refused(&granflux(&["pull", "7", "--data", d, "--table", "points", "--out", "x.csv"], &[]));
    assert!(err.contains("sweep 7: no such sweep"), "{err}");
}

#[test]
fn beside_a_live_coordinator_clients_take_its_url_from_the_environment() {
    let dir = tempfile::tempdir().unwrap();
    let data = run_sweep(dir.path());
    let d = data.to_str().unwrap();
    let (_coordinator, url, _) = coordinator(dir.path(), &data, &[]);
    let env = [("GRANFLUX_COORDINATOR", url.as_str())];

    // The same table from the server (URL from the environment) and from
    // the directory it serves, read while it runs.
    let served = dir.path().join("served.parquet");
    ok(&granflux(&["pull", "1", "--table", "points", "--out", served.to_str().unwrap()], &env));
    let local = dir.path().join("local.parquet");
    ok(&granflux(&["pull", "1", "--data", d, "--table", "points", "--out", local.to_str().unwrap()], &[]));
    assert_eq!(batches(&served), batches(&local));
    assert_eq!(rows(&local), 3);

    // `status ID` and `watch` print the results of a finished sweep.
    let status = ok(&granflux(&["status", "1"], &env));
    assert!(status.contains(" done ") && status.contains("points:") && status.contains("chi2/dof"), "{status}");
    let watched = ok(&granflux(&["watch", "1"], &env));
    assert!(watched.contains("points:") && watched.contains("extrapolations (N -> infinity):"), "{watched}");
    assert_eq!(watched.lines().filter(|l| l.starts_with("  md ")).count(), 3, "{watched}");

    // The variable is the default; the flag beats it.
    let dead = [("GRANFLUX_COORDINATOR", "http://127.0.0.1:1")];
    let out = granflux(&["status"], &dead);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("http://127.0.0.1:1"), "{out:?}");
    ok(&granflux(&["status", "--coordinator", &url], &dead));

    // A worker started with the variable alone is listed by `workers`.
    let _worker = spawn_logged(&["worker", "--slots", "3"], &dir.path().join("worker.log"), &env);
    let start = Instant::now();
    let listed = loop {
        let v: Value = serde_json::from_str(&ok(&granflux(&["workers", "--json"], &env))).unwrap();
        if v["workers_live"] == 1 {
            break v;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "the worker never showed up: {v}");
        std::thread::sleep(Duration::from_millis(100));
    };
    let w = &listed["workers"][0];
    let host = std::fs::read_to_string("/etc/hostname").map(|h| h.trim().to_string()).unwrap_or("unknown".into());
    assert_eq!((w["slots"].as_u64(), w["running"].as_u64(), w["hostname"].as_str()), (Some(3), Some(0), Some(&*host)));
    assert!(w["last_seen_seconds_ago"].as_f64().is_some_and(|s| s < 2.0), "{w}");
    assert_eq!((listed["slots_live"].as_u64(), listed["slots_free"].as_u64()), (Some(3), Some(3)));
    let table = ok(&granflux(&["workers"], &env));
    assert!(table.contains(&host) && table.contains("1 live workers, 3 slots (3 free)"), "{table}");
}

/// Waits until `path` contains `needle` (a log line written by a child).
fn wait_for_log(path: &Path, needle: &str) -> String {
    let start = Instant::now();
    loop {
        let text = std::fs::read_to_string(path).unwrap_or_default();
        if text.contains(needle) {
            return text;
        }
        assert!(start.elapsed() < Duration::from_secs(60), "no {needle:?} in {}:\n{text}", path.display());
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn coordinator_and_worker_log_each_event_at_info_without_colours_and_a_cancel_is_no_warning() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let (_coordinator, url, clog) = coordinator(dir.path(), &data, &[]);
    let wlog = dir.path().join("worker.log");
    let _worker = spawn_logged(&["worker", "--coordinator", &url, "--slots", "1"], &wlog, &[]);
    let sweep = dir.path().join("sweep.toml");
    std::fs::write(&sweep, SWEEP.replace("n = [200, 250, 300]", "n = [200]")).unwrap();
    ok(&granflux(&["submit", sweep.to_str().unwrap(), "--coordinator", &url], &[]));
    wait_until(&url, "1", "sweep 1 done", Duration::from_secs(60), |s| s["state"] == "done");
    // A long sweep, cancelled while its job runs.
    std::fs::write(&sweep, SWEEP.replace("tau = 20.0", "tau = 20000.0").replace("n = [200, 250, 300]", "n = [200]"))
        .unwrap();
    ok(&granflux(&["submit", sweep.to_str().unwrap(), "--coordinator", &url], &[]));
    wait_until(&url, "2", "a running job", Duration::from_secs(60), |s| s["jobs_running"].as_u64() >= Some(1));
    ok(&granflux(&["cancel", "2", "--coordinator", &url], &[]));
    let worker_text = wait_for_log(&wlog, "abandoning attempt");
    let coordinator_text = wait_for_log(&clog, "sweep 2 cancelled");

    for (what, text, lines) in [
        (
            "coordinator",
            &coordinator_text,
            &["sweep 1 (wf) submitted", "registered: host", "leased to worker", "completed (", "sweep 2 cancelled"][..],
        ),
        ("worker", &worker_text, &["registered with", "leased job", "completed (", "abandoning attempt"][..]),
    ] {
        for line in lines {
            assert!(text.contains(line), "{what} log lacks {line:?}:\n{text}");
        }
        assert!(text.lines().all(|l| l.contains(" INFO ")), "{what} log has a line other than INFO:\n{text}");
        assert!(!text.contains('\u{1b}'), "{what} log has ANSI escapes though stderr is a file:\n{text}");
    }
    // One line per job event: two jobs of sweep 1 completed, two leases (plus
    // the cancelled ones of sweep 2, which never complete).
    assert_eq!(coordinator_text.matches("completed (").count(), 2, "{coordinator_text}");
}

#[test]
fn log_format_json_gives_one_object_per_line() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let (_coordinator, url, log) = coordinator(dir.path(), &data, &["--log-format", "json"]);
    let sweep = dir.path().join("sweep.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    ok(&granflux(&["submit", sweep.to_str().unwrap(), "--coordinator", &url], &[]));
    let text = wait_for_log(&log, "submitted");
    let events: Vec<Value> = text.lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect();
    let submit = events.iter().find(|e| e["fields"]["message"].as_str().is_some_and(|m| m.contains("submitted")));
    let submit = submit.unwrap_or_else(|| panic!("no submit event in {text}"));
    assert_eq!(submit["level"], "INFO", "{submit}");
    assert!(submit["timestamp"].is_string(), "{submit}");
    // A malformed filter is bad input, named.
    let err = refused(&granflux(&["worker", "--coordinator", &url], &[("GRANFLUX_LOG", "info,=x=")]));
    assert!(err.contains("GRANFLUX_LOG=info,=x=") && err.contains("not a log filter"), "{err}");
}

/// Lists the services over server reflection v1alpha and v1.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reflection_answers_in_v1alpha_and_v1() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let (_coordinator, url, _) = coordinator(dir.path(), &data, &[]);
    let want = ["granflux.v1.Sweeps", "granflux.v1.Workers", "grpc.health.v1.Health"];

    use tonic_reflection::pb::v1alpha as a;
    let channel = tonic::transport::Endpoint::from_shared(url.clone()).unwrap().connect().await.unwrap();
    let mut client = a::server_reflection_client::ServerReflectionClient::new(channel.clone());
    let asks = vec![
        a::ServerReflectionRequest {
            host: String::new(),
            message_request: Some(a::server_reflection_request::MessageRequest::ListServices(String::new())),
        },
        a::ServerReflectionRequest {
            host: String::new(),
            message_request: Some(a::server_reflection_request::MessageRequest::FileContainingSymbol(
                "granflux.v1.Sweeps".into(),
            )),
        },
    ];
    let mut replies = client.server_reflection_info(tokio_stream::iter(asks)).await.unwrap().into_inner();
    let listed = match replies.message().await.unwrap().unwrap().message_response {
        Some(a::server_reflection_response::MessageResponse::ListServicesResponse(l)) => {
            l.service.into_iter().map(|s| s.name).collect::<Vec<_>>()
        }
        other => panic!("v1alpha answered {other:?}"),
    };
    for name in want {
        assert!(listed.iter().any(|s| s == name), "v1alpha lists {listed:?}, not {name}");
    }
    match replies.message().await.unwrap().unwrap().message_response {
        Some(a::server_reflection_response::MessageResponse::FileDescriptorResponse(f)) => {
            assert!(!f.file_descriptor_proto.is_empty())
        }
        other => panic!("v1alpha answered {other:?} for a symbol"),
    }

    use tonic_reflection::pb::v1 as b;
    let mut client = b::server_reflection_client::ServerReflectionClient::new(channel);
    let ask = b::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(b::server_reflection_request::MessageRequest::ListServices(String::new())),
    };
    let mut replies = client.server_reflection_info(tokio_stream::iter(vec![ask])).await.unwrap().into_inner();
    let listed = match replies.message().await.unwrap().unwrap().message_response {
        Some(b::server_reflection_response::MessageResponse::ListServicesResponse(l)) => {
            l.service.into_iter().map(|s| s.name).collect::<Vec<_>>()
        }
        other => panic!("v1 answered {other:?}"),
    };
    for name in want {
        assert!(listed.iter().any(|s| s == name), "v1 lists {listed:?}, not {name}");
    }
}
