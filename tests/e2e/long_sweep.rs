//! A long sweep's rough edges, each on the real binary: output cut short by
//! its reader (`| head`), an empty CSV, `status` with no sweeps, `cancel
//! --json`, no ETA or rate after a cancel, the signals and the workers'
//! comings and goings in the coordinator's log, what it recovered at
//! start-up, `watch` across a coordinator restart, and the wall and CPU
//! time at the end of `run`.

use crate::common;

use std::io::BufRead;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::{BIN, Proc, coordinator, run, spawn, status, submit, wait_for_file, wait_until};
use serde_json::Value;

const LONG: Duration = Duration::from_secs(180);

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// One point (so no extrapolation: an empty table), two short runs.
const SMALL: &str = "name = \"small\"\ntau = 20.0\nseeds = 2\nrelax = 0.0\nseed = 3\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n";

/// One job long enough to be cancelled while it runs.
const SLOW: &str = "name = \"slow\"\ntau = 3000.0\nseeds = 1\nrelax = 0.0\nseed = 4\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [2000]\n";

/// Runs `args` with its stdout closed before it prints anything (the pipe
/// a reader left, like `head -1` after its line).
fn with_stdout_closed(args: &[&str]) -> Output {
    let mut child = Command::new(BIN).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    drop(child.stdout.take());
    child.wait_with_output().unwrap()
}

#[test]
fn output_cut_short_exits_quietly_an_empty_csv_keeps_its_header_and_run_prints_its_times() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let sweep = dir.path().join("small.toml");
    std::fs::write(&sweep, SMALL).unwrap();
    let out = run(&["run", sweep.to_str().unwrap(), "--workers", "1", "--data", data.to_str().unwrap()]);
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    let last = err.lines().last().unwrap_or("");
    assert!(last.starts_with("run: ") && last.contains(" s wall, ") && last.ends_with(" s CPU"), "{err}");

    let d = data.to_str().unwrap();
    for args in [
        vec!["results", d],
        vec!["results", d, "--json"],
        vec!["pull", "1", "--data", d, "--table", "points", "--out", "-"],
        vec!["pull", "1", "--data", d, "--table", "extrapolations", "--out", "-"],
    ] {
        let out = with_stdout_closed(&args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
        assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{args:?}: {err}");
    }

    // One N: no extrapolation. The CSV still names its columns.
    let csv = dir.path().join("extrapolations.csv");
    let out = run(&["pull", "1", "--data", d, "--table", "extrapolations", "--out", csv.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 1, "{text}");
    assert!(text.contains("group_key") && text.contains("c_inf"), "the header: {text}");
    let out = run(&["pull", "1", "--data", d, "--table", "extrapolations", "--out", "-"]);
    assert_eq!(String::from_utf8_lossy(&out.stdout), text, "stdout and the file agree");

    // The same file again reuses both runs; the runs table keeps where and
    // when they ran (the attempt that produced each).
    let out = run(&["run", sweep.to_str().unwrap(), "--workers", "1", "--data", d, "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let first: Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().next().unwrap()).unwrap();
    assert_eq!(first["reused"], 2, "{first}");
    let end: Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap()).unwrap();
    assert!(end["wall_seconds"].as_f64().is_some() && end["cpu_seconds"].as_f64().is_some(), "{end}");
    let mut runs = Vec::new();
    for sweep_id in ["1", "2"] {
        let out = run(&["pull", sweep_id, "--data", d, "--table", "runs", "--out", "-"]);
        assert!(out.status.success(), "{}", stderr(&out));
        let csv = String::from_utf8_lossy(&out.stdout).into_owned();
        // The last three columns (earlier ones may hold quoted commas).
        let last3 = |line: &str| -> Vec<String> { line.rsplitn(4, ',').take(3).map(str::to_string).collect() };
        assert_eq!(last3(csv.lines().next().unwrap()), ["ended_at", "started_at", "host"], "{csv}");
        for line in csv.lines().skip(1) {
            let cells = last3(line);
            assert!(cells.iter().all(|c| !c.is_empty()), "{csv}");
            runs.push((cells[2].clone(), cells[1].clone(), cells[0].clone()));
        }
    }
    runs.sort();
    assert_eq!(runs.len(), 4);
    assert!(runs[0] == runs[1] && runs[2] == runs[3], "a reused run shows its producer's host and times: {runs:?}");
}

/// Collects a child's stderr lines as they come.
fn lines_of(child: &mut std::process::Child) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    let err = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    rx
}

/// Waits for a line containing `what`; returns every line read so far.
fn wait_for_line(rx: &mpsc::Receiver<String>, seen: &mut Vec<String>, what: &str) {
    let start = Instant::now();
    while !seen.iter().any(|l| l.contains(what)) {
        let left = LONG.checked_sub(start.elapsed()).unwrap_or_else(|| panic!("no line with {what:?}: {seen:#?}"));
        match rx.recv_timeout(left) {
            Ok(line) => seen.push(line),
            Err(_) => panic!("no line with {what:?}: {seen:#?}"),
        }
    }
}

fn logged_coordinator(data: &Path, listen: &str, addr: &Path) -> Proc {
    let _ = std::fs::remove_file(addr);
    Proc(
        Command::new(BIN)
            .args(["coordinator", "--listen", listen, "--data", data.to_str().unwrap()])
            .args(["--address-file", addr.to_str().unwrap(), "--lease-timeout", "2"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    )
}

fn signal(p: &Proc, name: &str) {
    let ok = Command::new("kill").args([&format!("-{name}"), &p.0.id().to_string()]).status().unwrap();
    assert!(ok.success());
}

#[test]
fn status_cancel_signals_and_the_coordinators_log_of_workers_and_recovery() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let mut c = logged_coordinator(&data, "127.0.0.1:0", &addr);
    let mut log = lines_of(&mut c.0);
    let mut seen = Vec::new();
    let url = wait_for_file(&addr, Duration::from_secs(30));
    wait_for_line(&log, &mut seen, "nothing stored yet");

    let out = run(&["status", "--coordinator", &url]);
    assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).contains("no sweeps"), "{out:?}");
    let out = run(&["status", "--coordinator", &url, "--json"]);
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "[]");

    let id = submit(dir.path(), &url, SLOW);
    let mut w = Proc(
        Command::new(BIN)
            .args(["worker", "--coordinator", &url, "--slots", "1", "--chunk-samples", "64"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let worker_log = lines_of(&mut w.0);
    wait_until(&url, &id, "a rate", LONG, |s| s["collisions_per_second"].as_f64().unwrap_or(0.0) > 0.0);
    let out = run(&["cancel", &id, "--coordinator", &url, "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let cancelled: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (cancelled["sweep_id"].as_u64(), cancelled["state"].as_str()),
        (Some(1), Some("cancelled")),
        "{cancelled}"
    );
    let s = status(&url, &id).unwrap();
    assert_eq!((&s["eta_seconds"], &s["collisions_per_second"]), (&Value::Null, &Value::Null), "{s}");

    // SIGINT on the worker: logged, then it says goodbye, which the
    // coordinator logs.
    signal(&w, "INT");
    assert!(w.0.wait().unwrap().success());
    let worker_said: Vec<String> = worker_log.iter().collect();
    assert!(worker_said.iter().any(|l| l.contains("SIGINT received: leasing nothing more")), "{worker_said:#?}");
    wait_for_line(&log, &mut seen, "left: it unregistered");

    // A worker that stops calling in is logged as gone after the lease timeout.
    let mut w2 = spawn(&["worker", "--coordinator", &url, "--slots", "1"]);
    wait_for_line(&log, &mut seen, "worker 2 registered");
    w2.kill9();
    wait_for_line(&log, &mut seen, "left: no call within the lease timeout");

    signal(&c, "TERM");
    wait_for_line(&log, &mut seen, "SIGTERM received: stopping");
    let exit = c.0.wait().unwrap();
    assert!(exit.success(), "a coordinator stopped with SIGTERM exits 0: {exit:?} {seen:#?}");

    let mut c = logged_coordinator(&data, "127.0.0.1:0", &addr);
    log = lines_of(&mut c.0);
    seen.clear();
    wait_for_line(&log, &mut seen, "recovered from");
    let line = seen.iter().find(|l| l.contains("recovered from")).unwrap();
    assert!(line.contains("1 sweeps (0 running), 1 jobs"), "{line}");
}

#[test]
fn watch_survives_a_coordinator_restart_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let mut c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let listen = url.trim_start_matches("http://").to_string();
    let id = submit(dir.path(), &url, SMALL);
    let mut watch = Command::new(BIN)
        .args(["watch", &id, "--coordinator", &url])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let said = lines_of(&mut watch);
    let mut seen = Vec::new();
    wait_for_line(&said, &mut seen, "sweep 1 running");
    c.kill9();
    wait_for_line(&said, &mut seen, "lost the coordinator");
    // Back on the same address, with a worker to finish the sweep.
    let _c = coordinator(&data, &listen, &addr);
    wait_for_file(&addr, Duration::from_secs(30));
    let _w = spawn(&["worker", "--coordinator", &url, "--slots", "1"]);
    wait_for_line(&said, &mut seen, "coordinator back after");
    let out = watch.wait_with_output().unwrap();
    seen.extend(said.iter());
    assert!(out.status.success(), "watch follows the sweep to its end: {seen:#?}");
    assert!(seen.iter().any(|l| l.contains("sweep 1 done")), "{seen:#?}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("points:"), "the results after the end");
}
