//! End-to-end test of the distributed runner with real processes: a
//! coordinator on 127.0.0.1:0 and two workers, a small MD + DSMC sweep
//! submitted, watched to the end, every table pulled, and each job's stored
//! time series compared bit for bit with `granflux simulate` at the job's
//! seed.

use crate::common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::{coordinator_args, run, spawn, wait_for_file};

use arrow::array::{Array, Float64Array, Int64Array, StringArray};
use granflux_format::read_timeseries;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;

const SWEEP: &str = r#"
name = "e2e"
tau = 20.0
sample_interval = 0.04
seeds = 2
seed = 99
relax = 10.0

[[scan]]
engine = "md"
alpha = [0.9]
n = [200, 300]

[[scan]]
engine = "dsmc"
alpha = [0.9]
n = [200, 300]
f = [5.0]
cells = [4]
dt = [0.02]
collisions = ["ntc"]
"#;

struct Table {
    rows: usize,
    batch: arrow::array::RecordBatch,
}

fn read_table(path: &Path) -> Table {
    let file = std::fs::File::open(path).unwrap();
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
    let meta = builder.metadata().file_metadata().key_value_metadata().cloned().unwrap_or_default();
    assert!(meta.iter().any(|kv| kv.key == "granflux.schema_version"), "{} lacks a schema version", path.display());
    let schema = builder.schema().clone();
    let batches: Vec<_> = builder.build().unwrap().collect::<Result<_, _>>().unwrap();
    let batch = arrow::compute::concat_batches(&schema, &batches).unwrap();
    Table { rows: batch.num_rows(), batch }
}

fn col<'a, T: 'static>(t: &'a Table, name: &str) -> &'a T {
    t.batch.column_by_name(name).unwrap_or_else(|| panic!("column {name}")).as_any().downcast_ref::<T>().unwrap()
}

#[test]
fn coordinator_and_two_workers_run_a_sweep_reproducibly() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr_file = dir.path().join("addr");
    let _coordinator = spawn(&coordinator_args(&data, "127.0.0.1:0", &addr_file));
    let url = wait_for_file(&addr_file, Duration::from_secs(30));
    let _w1 = spawn(&["worker", "--coordinator", &url, "--slots", "1", "--chunk-samples", "64"]);
    let _w2 = spawn(&["worker", "--coordinator", &url, "--slots", "1", "--chunk-samples", "64"]);

    // A bad sweep is refused with exit code 2 naming the key; nothing is stored.
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        SWEEP.replace("alpha = [0.9]\nn = [200, 300]\n\n[[scan]]", "alpha = [1.9]\nn = [200, 300]\n\n[[scan]]"),
    )
    .unwrap();
    let out = run(&["submit", bad.to_str().unwrap(), "--coordinator", &url]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("scan[0].alpha = 1.9"));
    let listed = run(&["status", "--coordinator", &url, "--json"]);
    assert!(listed.status.success());
    assert_eq!(String::from_utf8_lossy(&listed.stdout).trim(), "[]", "a refused sweep must not be stored");

    let sweep = dir.path().join("sweep.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    let out = run(&["submit", sweep.to_str().unwrap(), "--coordinator", &url, "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let submitted: Value = serde_json::from_slice(&out.stdout).unwrap();
    let id = submitted["sweep_id"].as_u64().unwrap().to_string();
    assert_eq!(submitted["jobs"], 8);

    let watch = run(&["watch", &id, "--coordinator", &url, "--json"]);
    assert!(watch.status.success(), "watch: {}", String::from_utf8_lossy(&watch.stderr));
    let events: Vec<Value> =
        String::from_utf8_lossy(&watch.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let last = events.last().unwrap();
    assert_eq!(last["state"], "done", "{last}");
    assert_eq!(last["jobs_done"], 8);
    assert_eq!(last["points_analyzed"], 4);
    // The status counts the stored extrapolations (it always said 0).
    assert_eq!(last["extrapolations"], 2, "{last}");

    let pull = |table: &str| -> Table {
        let out_path = dir.path().join(format!("{table}.parquet"));
        let out = run(&["pull", &id, "--coordinator", &url, "--table", table, "--out", out_path.to_str().unwrap()]);
        assert!(out.status.success(), "pull {table}: {}", String::from_utf8_lossy(&out.stderr));
        read_table(&out_path)
    };
    let runs = pull("runs");
    let points = pull("points");
    let correlations = pull("correlations");
    let extrapolations = pull("extrapolations");
    let timeseries = pull("timeseries");
    assert_eq!(runs.rows, 8);
    assert_eq!(points.rows, 4);
    assert!(correlations.rows >= 4 * 10, "{} correlation rows", correlations.rows);
    assert_eq!(extrapolations.rows, 2, "one per (engine, alpha, ...) group");
    assert_eq!(timeseries.rows, 8 * 500);
    let n_runs = col::<Int64Array>(&points, "n_runs");
    assert!((0..4).all(|i| n_runs.value(i) == 2));
    let c_inf = col::<Float64Array>(&extrapolations, "c_inf");
    assert!((0..2).all(|i| c_inf.is_valid(i) && c_inf.value(i).is_finite()));

    // Every job reproduces with `granflux simulate` at its seed, bit for bit.
    let engines = col::<StringArray>(&runs, "engine");
    let ns = col::<Int64Array>(&runs, "n");
    let seeds = col::<StringArray>(&runs, "seed");
    let paths = col::<StringArray>(&runs, "run_path");
    let states = col::<StringArray>(&runs, "state");
    for i in 0..runs.rows {
        assert_eq!(states.value(i), "done");
        let stored = read_timeseries(&data.join(paths.value(i))).unwrap();
        let fresh: PathBuf = dir.path().join(format!("fresh-{i}.parquet"));
        let (n, seed) = (ns.value(i).to_string(), seeds.value(i).to_string());
        let mut args = vec![
            "simulate",
            "--engine",
            engines.value(i),
            "--alpha",
            "0.9",
            "--n",
            &n,
            "--tau",
            "20",
            "--seed",
            &seed,
            "--sample-interval",
            "0.04",
            "--relax",
            "10",
            "--out",
            fresh.to_str().unwrap(),
        ];
        if engines.value(i) == "dsmc" {
            args.extend(["--f", "5", "--cells", "4", "--dt", "0.02", "--collisions", "ntc"]);
        }
        let out = run(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let again = read_timeseries(&fresh).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(stored.tau.len(), 500);
        assert_eq!(bits(&stored.w_re), bits(&again.w_re), "job {i} w_re");
        assert_eq!(bits(&stored.wy_im), bits(&again.wy_im), "job {i} wy_im");
        assert_eq!(bits(&stored.temperature), bits(&again.temperature), "job {i} temperature");
        assert_eq!(stored.collisions, again.collisions, "job {i} collisions");
        assert_eq!(stored.meta["seed"], seed);
    }
}

#[test]
fn run_embedded_reports_points_and_extrapolations() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = dir.path().join("sweep.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    let data = dir.path().join("d");
    let out = run(&["run", sweep.to_str().unwrap(), "--workers", "2", "--data", data.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let last: Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap()).unwrap();
    assert_eq!(last["state"], "done");
    assert_eq!(last["points"].as_array().unwrap().len(), 4);
    assert_eq!(last["extrapolations"].as_array().unwrap().len(), 2);
    assert!(data.join("granflux.sqlite").exists());
    // A point's stored run files analyse together with `granflux analyze`
    // (jobs 1 and 2 are the two replicas of the first point).
    let runs = data.join("runs/sweep-1");
    let analyzed = run(&[
        "analyze",
        runs.join("job-1.parquet").to_str().unwrap(),
        runs.join("job-2.parquet").to_str().unwrap(),
        "--json",
    ]);
    assert!(analyzed.status.success(), "{}", String::from_utf8_lossy(&analyzed.stderr));

    // Reuse (issue 9): the same sweep again computes nothing; more seeds
    // compute only the new replicas; --force recomputes everything.
    let first: Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().next().unwrap()).unwrap();
    assert_eq!(first["reused"], 0);
    let again = run(&["run", sweep.to_str().unwrap(), "--workers", "1", "--data", data.to_str().unwrap(), "--json"]);
    assert!(again.status.success());
    let lines: Vec<Value> =
        String::from_utf8_lossy(&again.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines[0]["reused"], 8, "{}", lines[0]);
    assert_eq!(lines.last().unwrap()["state"], "done");
    assert_eq!(lines.last().unwrap()["extrapolations"].as_array().unwrap().len(), 2);
    std::fs::write(&sweep, SWEEP.replace("seeds = 2", "seeds = 3")).unwrap();
    let more = run(&["run", sweep.to_str().unwrap(), "--workers", "2", "--data", data.to_str().unwrap(), "--json"]);
    let lines: Vec<Value> =
        String::from_utf8_lossy(&more.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!((lines[0]["jobs"].as_u64(), lines[0]["reused"].as_u64()), (Some(12), Some(8)), "{}", lines[0]);
    assert!(lines.last().unwrap()["points"].as_array().unwrap().iter().all(|p| p["n_runs"] == 3));
    let forced =
        run(&["run", sweep.to_str().unwrap(), "--workers", "2", "--data", data.to_str().unwrap(), "--json", "--force"]);
    let first: Value = serde_json::from_str(String::from_utf8_lossy(&forced.stdout).lines().next().unwrap()).unwrap();
    assert_eq!(first["reused"], 0);
    // A bad file fails before anything starts.
    std::fs::write(&sweep, "name = \"x\"\ntau = 1.0\nseeds = 1\nscan = []\n").unwrap();
    let out = run(&["run", sweep.to_str().unwrap(), "--data", data.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
}
