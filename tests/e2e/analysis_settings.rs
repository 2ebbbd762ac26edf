//! Analysis settings of a sweep (issue 14), end to end with the real
//! binary: both modes by default, recorded in the points and
//! extrapolations tables; a resubmission with other settings reuses every
//! stored run and only re-analyses; bad values are refused naming the key.

use crate::common;

use std::path::Path;

use common::run;
use serde_json::Value;

/// Small MD points: 200 and 300 disks, 40 t* per run (a fraction of a CPU
/// second each).
const BASE: &str = r#"
tau = 40.0
sample_interval = 0.04
relax = 10.0
seeds = 4
seed = 11
"#;

const SCAN: &str = "[[scan]]\nengine = \"md\"\nalpha = [0.9, 1.0]\nn = [200, 300]\n";

/// `granflux run --json`: (first line, final line).
fn run_sweep(dir: &Path, name: &str, settings: &str) -> (Value, Value) {
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, format!("name = \"{name}\"\n{BASE}{settings}{SCAN}")).unwrap();
    let data = dir.join("data");
    let out = run(&["run", file.to_str().unwrap(), "--workers", "2", "--data", data.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    (lines[0].clone(), lines.last().unwrap().clone())
}

/// Pulls the points and extrapolations tables of sweep `id` and checks that
/// `granflux extrapolate` through the points table reproduces the
/// extrapolations table: through the plain columns (its default, the
/// route the points record) the plain c_inf, nu~_inf and nu~'_inf, and
/// through each route's suffixed columns (`--amplitude`) that route's
/// c_inf and nu~_inf. Both sides run `analysis::extrapolate` on the same
/// numbers (Parquet and JSON carry f64 exactly), so they agree to rounding.
fn extrapolations_follow_the_points_table(dir: &Path, id: &str, route: &str) {
    let data = dir.join("data");
    let pull = |table: &str| {
        let path = dir.join(format!("{table}-{id}.parquet"));
        let out =
            run(&["pull", id, "--data", data.to_str().unwrap(), "--table", table, "--out", path.to_str().unwrap()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        path
    };
    let (points, extrapolations) = (pull("points"), pull("extrapolations"));
    use arrow::array::Array;
    // The extrapolations table's numeric columns, row by row.
    let file = std::fs::File::open(&extrapolations).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
    let mut table: Vec<std::collections::BTreeMap<String, f64>> = Vec::new();
    for batch in reader {
        let batch = batch.unwrap();
        let mut rows = vec![std::collections::BTreeMap::new(); batch.num_rows()];
        for (field, column) in batch.schema().fields().iter().zip(batch.columns()) {
            let Ok(c) = arrow::compute::cast(column, &arrow::datatypes::DataType::Float64) else { continue };
            let c = c.as_any().downcast_ref::<arrow::array::Float64Array>().unwrap();
            for (r, row) in rows.iter_mut().enumerate() {
                row.insert(field.name().clone(), if c.is_valid(r) { c.value(r) } else { f64::NAN });
            }
        }
        table.extend(rows);
    }
    assert_eq!(table.len(), 2, "two alpha groups");
    let cell = |row: &std::collections::BTreeMap<String, f64>, col: &str| -> f64 {
        *row.get(col).unwrap_or_else(|| panic!("no column {col}"))
    };
    let close = |a: f64, b: f64, what: &str| assert!((a - b).abs() <= 1e-9 * b.abs(), "{what}: {a} vs {b}");
    let extrapolate = |amplitude: Option<&str>| -> Vec<Value> {
        let mut args = vec!["extrapolate", points.to_str().unwrap(), "--json"];
        args.extend(amplitude.map(|a| ["--amplitude", a]).into_iter().flatten());
        let out = run(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        v["series"].as_array().unwrap().clone()
    };
    let by_alpha = |series: &[Value], alpha: f64| {
        series.iter().find(|s| s["series"]["alpha"].as_f64() == Some(alpha)).unwrap().clone()
    };
    // The default: the plain columns, the recorded route.
    let plain = extrapolate(None);
    for row in &table {
        let s = by_alpha(&plain, cell(row, "alpha"));
        assert_eq!(s["series"]["route"], route, "{s}");
        for q in ["c_inf", "nu_tilde_inf", "nu_tilde_prime_inf"] {
            close(s[q].as_f64().unwrap(), cell(row, q), q);
        }
    }
    for r in ["paper", "raw", "weighted", "integral"] {
        let series = extrapolate(Some(r));
        for row in &table {
            let s = by_alpha(&series, cell(row, "alpha"));
            close(s["c_inf"].as_f64().unwrap(), cell(row, &format!("c_inf_{r}")), &format!("c_inf_{r}"));
            close(s["nu_tilde_inf"].as_f64().unwrap(), cell(row, &format!("nu_tilde_inf_{r}")), r);
        }
    }
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} missing in {v}"))
}

fn rows(v: &Value, table: &str) -> Vec<Value> {
    v[table].as_array().unwrap_or_else(|| panic!("no {table} in {v}")).clone()
}

#[test]
fn settings_are_recorded_and_changing_them_reanalyses_stored_runs() {
    let dir = tempfile::tempdir().unwrap();
    // Defaults: both modes, the weighted estimator, window 0.8:0.2.
    let (first, both) = run_sweep(dir.path(), "defaults", "");
    assert_eq!(first["jobs"], 16);
    assert_eq!(first["reused"], 0);
    let points = rows(&both, "points");
    assert_eq!(points.len(), 4);
    for p in &points {
        assert_eq!(p["modes"], "both", "{p}");
        assert_eq!(p["estimator"], "weighted", "{p}");
        assert_eq!(p["fit_window"], "0.8:0.2", "{p}");
        // The single-mode comparison is in the table beside the pooled value.
        assert!(f(p, "c_paper_x_err") > 0.0 && f(p, "mode_correlation_c_paper").abs() <= 1.0, "{p}");
        // The plain columns are the chosen route's.
        assert_eq!((f(p, "c"), f(p, "nu_tilde")), (f(p, "c_weighted"), f(p, "nu_tilde_weighted")), "{p}");
    }
    let extrapolations = rows(&both, "extrapolations");
    assert_eq!(extrapolations.len(), 2, "two alpha groups");
    let inelastic = extrapolations.iter().find(|x| f(x, "alpha") == 0.9).unwrap();
    let elastic = extrapolations.iter().find(|x| f(x, "alpha") == 1.0).unwrap();
    for x in [inelastic, elastic] {
        assert_eq!(x["estimator"], "weighted");
        assert_eq!(x["modes"], "both");
        // c_inf is the weighted route's, the paper's beside it (another number).
        assert_eq!(f(x, "c_inf"), f(x, "c_inf_weighted"));
        assert_ne!(f(x, "c_inf"), f(x, "c_inf_paper"));
        assert!(x["c_inf_raw"].is_number() && x["c_inf_integral"].is_number(), "{x}");
    }
    // Every c_inf beside its elastic control (the alpha = 1 group of the
    // same method); none for the control itself.
    assert_eq!(f(inelastic, "c_inf_elastic_control"), f(elastic, "c_inf"));
    assert_eq!(f(inelastic, "c_inf_paper_elastic_control"), f(elastic, "c_inf_paper"));
    assert!(elastic["c_inf_elastic_control"].is_null());
    extrapolations_follow_the_points_table(dir.path(), &both["sweep_id"].to_string(), "weighted");

    // The paper's single mode and another estimator: nothing is simulated.
    let (first, single) = run_sweep(dir.path(), "single", "modes = \"x\"\nestimator = \"integral\"\n");
    assert_eq!(first["jobs"], 16);
    assert_eq!(first["reused"], 16, "every stored run is reused: {first}");
    let single_points = rows(&single, "points");
    for (p, q) in single_points.iter().zip(&points) {
        assert_eq!((p["modes"].as_str(), p["estimator"].as_str()), (Some("x"), Some("integral")));
        assert_eq!(p["n"], q["n"]);
        assert_eq!(p["alpha"], q["alpha"]);
        // The x-only analysis of the same runs is exactly the x mode of the
        // pooled analysis's comparison (same runs, same groups, same code).
        for k in ["c_paper", "c_raw", "c_integral", "nu_tilde_paper"] {
            let (x, x_in_both) = (f(p, k), f(q, &format!("{k}_x")));
            assert!((x - x_in_both).abs() <= 1e-10 * x.abs(), "{k}: {x} vs {x_in_both}");
            let (e, e_in_both) = (f(p, &format!("{k}_err")), f(q, &format!("{k}_x_err")));
            assert!((e - e_in_both).abs() <= 1e-8 * e, "{k} error: {e} vs {e_in_both}");
        }
        // No comparison for a single mode.
        assert!(p["mode_correlation_c_paper"].is_null(), "{p}");
        // The plain columns hold the chosen route.
        assert_eq!((f(p, "c"), f(p, "c_err")), (f(p, "c_integral"), f(p, "c_integral_err")));
    }
    for x in rows(&single, "extrapolations") {
        assert_eq!(x["estimator"], "integral");
        assert_eq!(x["modes"], "x");
        assert_eq!(f(&x, "c_inf"), f(&x, "c_inf_integral"));
        assert_ne!(f(&x, "c_inf"), f(&x, "c_inf_paper"), "a different route: {x}");
    }
    extrapolations_follow_the_points_table(dir.path(), &single["sweep_id"].to_string(), "integral");
}

#[test]
fn bad_analysis_settings_are_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    for (line, needle) in [
        ("modes = \"y\"", "modes = \"y\": must be \"both\""),
        ("estimator = \"median\"", "estimator = \"median\": must be \"weighted\""),
        ("fit_window = \"0.2:0.8\"", "fit_window = \"0.2:0.8\": must be \"UPPER:LOWER\""),
        ("fit_lags = \"0:0\"", "fit_lags = \"0:0\": must be \"START:END\""),
    ] {
        let file = dir.path().join("bad.toml");
        std::fs::write(&file, format!("name = \"bad\"\n{BASE}{line}\n{SCAN}")).unwrap();
        let out = run(&["run", file.to_str().unwrap(), "--data", dir.path().join("d").to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{line}: {err}");
        assert!(err.contains(needle), "{line}: expected {needle:?} in {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(!dir.path().join("d").join("granflux.sqlite").exists(), "nothing half-submitted");
}
