//! Precision-targeted sweeps (issue 9), end to end with the real binary:
//! a target sweep stops once its jackknife error meets the goal, with fewer
//! runs than its maximum, and agrees with a fixed-seed sweep; a c_inf target
//! grows its group point by point up to `max_runs` and says so; resubmitting
//! computes nothing; a tighter target computes only the missing runs.

use crate::common;

use std::path::Path;

use common::run;
use serde_json::Value;

/// A small MD point: 200 disks, 40 t* per run (about 0.05 s of CPU), so
/// tens of runs take seconds.
const BASE: &str = r#"
tau = 40.0
sample_interval = 0.04
relax = 10.0
"#;

/// Runs a sweep with `granflux run --json`; returns (first line, last
/// status line with targets, final line).
fn run_sweep(dir: &Path, name: &str, body: &str) -> (Value, Value, Value) {
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, format!("name = \"{name}\"\n{BASE}{body}")).unwrap();
    let data = dir.join("data");
    let out = run(&["run", file.to_str().unwrap(), "--workers", "2", "--data", data.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let status = lines.iter().rev().find(|l| l.get("targets").is_some()).cloned().expect("a status line");
    (lines[0].clone(), status, lines.last().unwrap().clone())
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} missing in {v}"))
}

#[test]
fn point_target_stops_below_its_goal_and_agrees_with_fixed_seeds() {
    let dir = tempfile::tempdir().unwrap();
    let scan = "[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [200]\n";
    // Reference: 16 fixed seeds.
    let (_, _, fixed) = run_sweep(dir.path(), "fixed", &format!("seeds = 16\nseed = 7\n{scan}"));
    let p = &fixed["points"][0];
    let (v16, e16) = (f(p, "nu_tilde"), f(p, "nu_tilde_err"));
    // Goal: a third of the 16-run relative error, what about 16 * 9 = 144
    // runs reach on average. The target starts at min_runs = 16 and must
    // add runs: the 16-run jackknife error (15 degrees of freedom) meets a
    // goal a third of another 16-run error with probability 9.5e-5 (Monte
    // Carlo of the two chi-square variates, 2e5 draws), the false-failure
    // rate of this test for a fresh set of trajectories. (Until 2026-12-16
    // the goal was 1.6 x the 16-run error with min_runs = 4: a 4-run error,
    // 3 degrees of freedom, met it at once for ~40 % of fresh trajectories,
    // and pooling both modes drew such a set.) It must stop well before
    // max_runs = 512, where its error would be sqrt(144 / 512) = 0.53 of the
    // goal (the jackknife error scatters by ~4 % at 512 runs).
    let rel = e16 / v16.abs() / 3.0;
    let body = format!(
        "seed = 8\n{scan}target = {{ quantity = \"nu_tilde\", rel_error = {rel}, min_runs = 16, max_runs = 512 }}\n"
    );
    let (first, status, last) = run_sweep(dir.path(), "target", &body);
    assert_eq!(first["jobs"], 16, "a target starts with min_runs: {first}");
    assert_eq!(last["state"], "done");
    let t = &status["targets"][0];
    assert_eq!(t["state"], "met", "{t}");
    let runs = t["runs"].as_u64().unwrap();
    assert!(runs > 16 && runs < 512, "runs {runs}: more than min_runs (the goal needs ~144), fewer than max_runs");
    assert!(f(t, "error") <= f(t, "goal_error"), "{t}");
    let p = &last["points"][0];
    assert_eq!(p["n_runs"].as_u64(), Some(runs));
    let (vt, et) = (f(p, "nu_tilde"), f(p, "nu_tilde_err"));
    assert!(et <= rel * vt.abs() * (1.0 + 1e-12), "stored error {et} above the goal {}", rel * vt.abs());
    // Independent seeds (sweep seed 8 vs 7): agreement within 4 combined
    // standard errors (a false alarm has probability ~6e-5).
    let z = (vt - v16) / (et * et + e16 * e16).sqrt();
    assert!(z.abs() < 4.0, "target {vt} +- {et} vs fixed {v16} +- {e16}: z = {z}");

    // Resubmitting the finished target sweep computes nothing: every run it
    // asks for, round after round, is an identical stored job.
    let (first, status, _) = run_sweep(dir.path(), "target", &body);
    assert_eq!(first["reused"], 16, "{first}");
    assert_eq!(status["targets"][0]["runs"].as_u64(), Some(runs));
    assert_eq!(status["jobs_total"].as_u64(), Some(runs));
    assert_eq!(status["jobs_done"].as_u64(), Some(runs));

    // A tighter goal extends it: the stored runs are reused, only the
    // missing ones run (the reused count is what the first round took).
    // Capped at 1.5 x the runs already stored, to bound the test's cost.
    let cap = runs * 3 / 2;
    let tighter = body
        .replace(&format!("rel_error = {rel}"), &format!("rel_error = {}", rel / 1.5))
        .replace("max_runs = 512", &format!("max_runs = {cap}"));
    let (first, status, _) = run_sweep(dir.path(), "tighter", &tighter);
    assert_eq!(first["reused"], 16, "{first}");
    let t = &status["targets"][0];
    assert!(t["runs"].as_u64().unwrap() > runs, "a tighter goal needs more runs: {t}");
    assert!(t["state"] == "met" || t["runs"] == cap, "{t}");
}

#[test]
fn c_inf_target_grows_the_group_and_reports_max_runs() {
    let dir = tempfile::tempdir().unwrap();
    // A goal no run count reaches: the group must grow point by point (each
    // decision doubles one point) until every point is at max_runs = 8,
    // then stop and say max_runs, not met.
    let body = "seed = 3\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [200, 300]\n\
                target = { quantity = \"c_inf\", abs_error = 1e-9, min_runs = 4, max_runs = 8 }\n";
    let (first, status, last) = run_sweep(dir.path(), "cinf", body);
    assert_eq!(first["jobs"], 8, "two points start with 4 runs each: {first}");
    assert_eq!(last["state"], "done");
    let targets = status["targets"].as_array().unwrap();
    assert_eq!(targets.len(), 1, "one c_inf target per group: {targets:?}");
    let t = &targets[0];
    assert_eq!(
        (t["state"].as_str(), t["runs"].as_u64(), t["max_runs"].as_u64()),
        (Some("max_runs"), Some(16), Some(16))
    );
    assert!(f(t, "error") > f(t, "goal_error"), "{t}");
    let runs: Vec<u64> = last["points"].as_array().unwrap().iter().map(|p| p["n_runs"].as_u64().unwrap()).collect();
    assert_eq!(runs, vec![8, 8]);
    let x = &last["extrapolations"].as_array().unwrap()[0];
    assert!(
        (f(x, "c_inf_err") - f(t, "error")).abs() <= 1e-12 * f(x, "c_inf_err"),
        "watch shows the stored fit: {x} {t}"
    );

    // A goal the stored data meets: resubmitted, nothing runs and the target
    // is met at once.
    let loose = body.replace("abs_error = 1e-9", "abs_error = 10.0");
    let (first, status, _) = run_sweep(dir.path(), "cinf", &loose);
    assert_eq!(first["reused"], 8, "{first}");
    assert_eq!(status["targets"][0]["state"], "met", "{}", status["targets"][0]);
    assert_eq!(status["jobs_total"].as_u64(), Some(8));
}

#[test]
fn bad_targets_are_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let scan = "[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [200]\n";
    for (target, needle) in [
        ("{ quantity = \"viscosity\", rel_error = 0.1 }", "scan[0].target.quantity"),
        ("{ quantity = \"c\" }", "give rel_error or abs_error"),
        ("{ quantity = \"c\", rel_error = 0.1, abs_error = 0.1 }", "not both"),
        ("{ quantity = \"c\", rel_error = -1.0 }", "scan[0].target.rel_error = -1"),
        ("{ quantity = \"c\", rel_error = 0.1, min_runs = 1 }", "scan[0].target.min_runs = 1"),
        ("{ quantity = \"c\", rel_error = 0.1, min_runs = 8, max_runs = 4 }", "scan[0].target.max_runs = 4"),
        ("{ quantity = \"c\", rel_error = 0.1, runs = 4 }", "unknown field"),
    ] {
        let file = dir.path().join("bad.toml");
        std::fs::write(&file, format!("name = \"bad\"\n{BASE}{scan}target = {target}\n")).unwrap();
        let out = run(&["run", file.to_str().unwrap(), "--data", dir.path().join("d").to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{target}: {err}");
        assert!(err.contains(needle), "{target}: expected {needle:?} in {err}");
    }
    // Neither seeds nor a target.
    let file = dir.path().join("bad.toml");
    std::fs::write(&file, format!("name = \"bad\"\n{BASE}{scan}")).unwrap();
    let out = run(&["run", file.to_str().unwrap(), "--data", dir.path().join("d").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("scan[0].seeds = (missing)"));
    assert!(!dir.path().join("d").join("granflux.sqlite").exists(), "nothing half-submitted");
}
