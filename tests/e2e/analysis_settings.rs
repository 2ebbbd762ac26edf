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
        assert!(f(p, "c_x_err") > 0.0 && f(p, "mode_correlation_c").abs() <= 1.0, "{p}");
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
        for k in ["c", "c_raw", "c_int", "nu_tilde"] {
            let (x, x_in_both) = (f(p, k), f(q, &format!("{k}_x")));
            assert!((x - x_in_both).abs() <= 1e-10 * x.abs(), "{k}: {x} vs {x_in_both}");
            let (e, e_in_both) = (f(p, &format!("{k}_err")), f(q, &format!("{k}_x_err")));
            assert!((e - e_in_both).abs() <= 1e-8 * e, "{k} error: {e} vs {e_in_both}");
        }
        // No comparison for a single mode.
        assert!(p["mode_correlation_c"].is_null(), "{p}");
    }
    for x in rows(&single, "extrapolations") {
        assert_eq!(x["estimator"], "integral");
        assert_eq!(x["modes"], "x");
        assert_eq!(f(&x, "c_inf"), f(&x, "c_inf_integral"));
        assert_ne!(f(&x, "c_inf"), f(&x, "c_inf_paper"), "a different route: {x}");
    }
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
