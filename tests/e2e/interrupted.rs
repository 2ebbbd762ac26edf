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
    assert_eq!(out.status.code(), Some(130), "an interrupted run exits 130 (128 + SIGINT): {err}");
    assert!(err.contains("interrupted: sweep 1 cancelled"), "{err}");
    assert!(err.contains(" s wall, ") && err.contains(" s CPU"), "the run's times: {err}");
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

/// One row of a sweep's runs table: (seed, state, attempts, run_path).
type RunRow = (String, String, i64, String);

/// The runs table of sweep `id`, read from the data directory (a reader:
/// nothing in it is written), or None when there is no such sweep.
fn runs_of(dir: &Path, data: &Path, id: u64) -> Option<Vec<RunRow>> {
    let out = dir.join(format!("runs-{id}.parquet"));
    let r =
        run(&["pull", &id.to_string(), "--data", data.to_str().unwrap(), "--table", "runs", "--out", out.to_str()?]);
    if !r.status.success() {
        assert!(String::from_utf8_lossy(&r.stderr).contains("no such sweep"), "{}", String::from_utf8_lossy(&r.stderr));
        return None;
    }
    let file = std::fs::File::open(&out).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
    let mut rows = Vec::new();
    for batch in reader {
        let batch = batch.unwrap();
        let s = |name: &str| {
            batch.column_by_name(name).unwrap().as_any().downcast_ref::<arrow::array::StringArray>().unwrap().clone()
        };
        let attempts = batch
            .column_by_name("attempts")
            .unwrap()
            .as_any()
            .downcast_ref::<arrow::array::Int64Array>()
            .unwrap()
            .clone();
        let (seeds, states, paths) = (s("seed"), s("state"), s("run_path"));
        for i in 0..batch.num_rows() {
            let path = if arrow::array::Array::is_null(&paths, i) { String::new() } else { paths.value(i).to_string() };
            rows.push((seeds.value(i).to_string(), states.value(i).to_string(), attempts.value(i), path));
        }
    }
    Some(rows)
}

/// Every sweep's runs table, by sweep id.
fn all_runs(dir: &Path, data: &Path) -> Vec<Vec<RunRow>> {
    (1..).map_while(|id| runs_of(dir, data, id)).collect()
}

/// Ctrl-C on `granflux run` at 20 moments drawn at random (from a fixed
/// seed, printed on failure) while its workers lease, run and complete
/// short jobs, on one data directory: after each, no job of any sweep is
/// `running` or `queued`, the sweeps interrupted before stay exactly as
/// they were (nothing of a cancelled sweep is computed later), no finished
/// run is computed twice (each seed's run is computed once and then
/// reused), every run file belongs to a job stored done, and a last
/// uninterrupted `run` finishes.
///
/// The moments are taken from the run's own progress (its `--json` status
/// lines), not from the clock: each Ctrl-C comes once a drawn number of its
/// jobs are done or running, so it lands while six workers lease and
/// complete jobs of ~30 ms, where a cancel meets leases being recorded.
/// (Timed by the clock, 0 to 2.5 s after the start, with eight jobs of a
/// few hundred ms on two workers, it mostly came before the sweep was
/// submitted or after it ended, and passed on the code before the cancel
/// fixes too.) Two rounds share each sweep file, so the second run of a
/// file reuses what the first finished and computes the rest.
#[test]
fn ctrl_c_on_run_at_random_moments_leaves_nothing_running_and_recomputes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let sweep_file = |k: u64| {
        let path = dir.path().join(format!("short-{k}.toml"));
        std::fs::write(
            &path,
            format!(
                "name = \"short\"\ntau = 40.0\nseeds = 40\nrelax = 0.0\nseed = {k}\nverify_fraction = 0\n\
                 [[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n"
            ),
        )
        .unwrap();
        path
    };
    let run_args = |file: &Path| -> Vec<String> {
        ["run", file.to_str().unwrap(), "--workers", "6", "--json", "--data", data.to_str().unwrap()]
            .map(String::from)
            .to_vec()
    };
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let mut moments = Vec::new();
    let mut before: Vec<Vec<RunRow>> = Vec::new();
    for round in 0..20u64 {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        // Ctrl-C once this many of the sweep's jobs are done or running.
        let at = rng % 24;
        moments.push(at);
        let args = run_args(&sweep_file(round / 2));
        let mut child = Command::new(BIN).args(&args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
        // The status lines are read to their end on a thread of their own
        // (a closed pipe would fail the run's printing), and their job
        // counts passed on here.
        let stdout = std::io::BufReader::new(child.stdout.take().unwrap());
        let (tx, rx) = std::sync::mpsc::channel::<u64>();
        let reader = std::thread::spawn(move || {
            for line in stdout.lines() {
                let Ok(line) = line else { break };
                let Ok(v) = serde_json::from_str::<Value>(&line) else { continue };
                if v.get("jobs_done").is_some() {
                    let _ = tx.send(v["jobs_done"].as_u64().unwrap_or(0) + v["jobs_running"].as_u64().unwrap_or(0));
                }
            }
        });
        while let Ok(busy) = rx.recv_timeout(LONG) {
            if busy >= at {
                break;
            }
        }
        let kill = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
        assert!(kill.success());
        let delays = &moments;
        let start = Instant::now();
        let exit = loop {
            if let Some(e) = child.try_wait().unwrap() {
                break e;
            }
            assert!(start.elapsed() < LONG, "round {round}: run did not stop after Ctrl-C (delays {delays:?})");
            std::thread::sleep(Duration::from_millis(20));
        };
        reader.join().unwrap();
        let mut err = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
        let ctx = format!("round {round}, moments {delays:?}, exit {exit:?}: {err}");
        let now = all_runs(dir.path(), &data);
        // It finished, or it says it was interrupted; or the signal came
        // before `run` caught it, when it had submitted nothing.
        let killed_early = std::os::unix::process::ExitStatusExt::signal(&exit).is_some() && now.len() == before.len();
        assert!(exit.success() || err.contains("interrupted") || killed_early, "{ctx}");
        for (id, rows) in now.iter().enumerate() {
            for r in rows {
                assert!(r.1 != "running" && r.1 != "queued", "sweep {}: {r:?} ({ctx})", id + 1);
            }
        }
        assert!(now.len() >= before.len(), "{ctx}");
        assert_eq!(&now[..before.len()], &before[..], "a sweep interrupted before changed ({ctx})");
        // Each seed's run computed once: a done job has its own run file
        // (under its sweep's directory) for one sweep only, the others reuse it.
        let mut computed: std::collections::BTreeMap<&str, usize> = Default::default();
        let mut files = std::collections::BTreeSet::new();
        for (id, rows) in now.iter().enumerate() {
            for (seed, state, _, path) in rows {
                if state == "done" {
                    files.insert(path.clone());
                    if path.starts_with(&format!("runs/sweep-{}/", id + 1)) {
                        *computed.entry(seed).or_default() += 1;
                    }
                }
            }
        }
        assert!(computed.values().all(|n| *n == 1), "a finished run was computed again: {computed:?} ({ctx})");
        let on_disk: std::collections::BTreeSet<String> = files_under(&data.join("runs"))
            .into_iter()
            .map(|p| Path::new(&p).strip_prefix(&data).unwrap().display().to_string())
            .collect();
        assert_eq!(on_disk, files, "run files without a done job, or done jobs without one ({ctx})");
        before = now;
    }
    let args = run_args(&sweep_file(9));
    let out = run(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let now = all_runs(dir.path(), &data);
    assert_eq!(&now[..before.len()], &before[..], "the last run changed an earlier sweep");
    assert!(now.last().unwrap().iter().all(|r| r.1 == "done"), "{:?}", now.last());
}
