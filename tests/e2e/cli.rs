//! End-to-end tests of the real `granflux` binary: `theory`, `simulate`,
//! and every bad input of the foundation issue (exit code 2, one line that
//! names the flag, the value and what is allowed, nothing left at --out).

use std::path::Path;
use std::process::{Command, Output};

use granflux_format::read_timeseries;
use serde_json::Value;

fn granflux(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_granflux")).args(args).output().expect("binary runs")
}

fn json_of(out: &Output) -> Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("one JSON object on stdout")
}

#[test]
fn theory_json_has_the_contract_fields_and_values() {
    let v = json_of(&granflux(&["theory", "--alpha", "0.8", "--n", "1000", "--json"]));
    for key in [
        "a2",
        "zeta_h",
        "omega0",
        "eta_star",
        "eta_star_modified",
        "nu_tilde_theory",
        "nu_tilde_theory_modified",
        "k_tilde",
        "n_critical",
        "stable",
        "c_theory",
        "c_theory_white",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    // docs/physics.md check value and hand-computed numbers (see analysis::theory tests).
    assert!((v["omega0"].as_f64().unwrap() - 0.22467).abs() < 1e-5);
    assert!((v["zeta_h"].as_f64().unwrap() - 2.0 * 0.22467).abs() < 2e-5);
    assert!((v["k_tilde"].as_f64().unwrap() - 2.0 * std::f64::consts::PI / 10f64.sqrt()).abs() < 1e-12);
    assert_eq!(v["stable"], Value::Bool(true));
    let unstable = json_of(&granflux(&["theory", "--alpha", "0.8", "--n", "4000", "--json"]));
    assert_eq!(unstable["stable"], Value::Bool(false));
    let elastic = json_of(&granflux(&["theory", "--alpha", "1", "--json"]));
    assert_eq!(elastic["omega0"].as_f64().unwrap(), 0.0);
    assert_eq!(elastic["eta_star"].as_f64().unwrap(), 1.0);
}

#[test]
fn simulate_writes_parquet_with_metadata_and_json_summary() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.parquet");
    let out_s = out.to_str().unwrap();
    let args = [
        "simulate", "--engine", "md", "--alpha", "0.9", "--n", "200", "--tau", "5", "--seed", "17", "--relax", "5",
        "--out", out_s, "--json",
    ];
    let v = json_of(&granflux(&args));
    for key in [
        "engine",
        "alpha",
        "n",
        "seed",
        "tau",
        "samples",
        "collisions",
        "collisions_per_particle",
        "wall_seconds",
        "collisions_per_second",
        "temperature_mean",
        "temperature_mean_err",
        "momentum_max",
        "overlaps",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    assert_eq!(v["engine"], "md");
    assert_eq!(v["samples"], 50);
    assert_eq!(v["overlaps"], 0);
    let ts = read_timeseries(&out).unwrap();
    assert_eq!(ts.tau.len(), 50);
    assert_eq!(ts.tau[1], 0.1);
    for key in ["engine", "alpha", "n", "density", "tau", "seed", "sample_interval", "relax", "omega0", "git_revision"]
    {
        assert!(ts.meta.contains_key(key), "metadata lacks {key}: {:?}", ts.meta);
    }
    assert_eq!(ts.meta["seed"], "17");
    assert_eq!(ts.meta["engine_version"], env!("CARGO_PKG_VERSION"));
    assert!(ts.temperature.iter().all(|t| *t > 0.5 && *t < 1.5));

    // Same seed, same bits, through the whole binary and Parquet.
    let again = dir.path().join("again.parquet");
    let mut args2 = args.to_vec();
    let pos = args2.iter().position(|a| *a == out_s).unwrap();
    args2[pos] = again.to_str().unwrap();
    json_of(&granflux(&args2));
    let ts2 = read_timeseries(&again).unwrap();
    assert_eq!(
        ts.w_re.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        ts2.w_re.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(ts.collisions, ts2.collisions);
}

#[test]
fn simulate_readable_summary_without_json() {
    let out = granflux(&["simulate", "--engine", "md", "--alpha", "1", "--n", "100", "--tau", "1", "--relax", "1"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("T_g/T0"), "{text}");
    assert!(text.contains("collisions"), "{text}");
}

/// Runs a bad command and checks: exit code 2, one stderr line naming `flag`
/// and `value`, and nothing at the output path.
fn check_bad(extra: &[&str], flag: &str, value: &str, out_dir: &Path) {
    let out_path = out_dir.join("bad.parquet");
    let mut args = vec!["simulate", "--engine", "md", "--alpha", "0.8", "--n", "1000", "--tau", "1"];
    // Later flags override earlier ones for clap's single-valued options? No:
    // clap rejects duplicates, so replace instead.
    let mut i = 0;
    while i < extra.len() {
        if let Some(p) = args.iter().position(|a| *a == extra[i]) {
            args[p + 1] = extra[i + 1];
        } else {
            args.push(extra[i]);
            args.push(extra[i + 1]);
        }
        i += 2;
    }
    let op = out_path.to_str().unwrap().to_string();
    if !args.contains(&"--out") {
        args.push("--out");
        args.push(&op);
    }
    let out = granflux(&args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: stderr {stderr}");
    let first = stderr.lines().next().unwrap_or("");
    assert!(first.contains(flag) && first.contains(value), "{args:?}: '{first}' should name {flag} and {value}");
    assert!(!out_path.exists(), "{args:?} left {out_path:?}");
    assert_eq!(std::fs::read_dir(out_dir).unwrap().count(), 0, "{args:?} left files");
}

#[test]
fn bad_input_is_refused_with_exit_code_2_naming_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    check_bad(&["--alpha", "0"], "--alpha", "0", d);
    check_bad(&["--alpha", "1.5"], "--alpha", "1.5", d);
    check_bad(&["--alpha", "-0.2"], "--alpha", "-0.2", d);
    check_bad(&["--n", "1"], "--n", "1", d);
    check_bad(&["--density", "0"], "--density", "0", d);
    check_bad(&["--density", "-1"], "--density", "-1", d);
    check_bad(&["--density", "0.9"], "--density", "0.9", d);
    check_bad(&["--tau", "0"], "--tau", "0", d);
    check_bad(&["--tau", "-3"], "--tau", "-3", d);
    check_bad(&["--sample-interval", "0"], "--sample-interval", "0", d);
    check_bad(&["--sample-interval", "-0.1"], "--sample-interval", "-0.1", d);
    check_bad(&["--engine", "lattice"], "--engine", "lattice", d);
    check_bad(&["--n", "5000"], "--n", "5000", d);
    check_bad(&["--relax", "-1"], "--relax", "-1", d);
    check_bad(&["--out", "/nonexistent-dir/x.parquet"], "--out", "/nonexistent-dir/x.parquet", d);
    // A box a few sigma wide cannot hold N disks at random at this density.
    check_bad(&["--n", "2", "--density", "0.5"], "--n", "2", d);
}

#[test]
fn allow_unstable_overrides_the_stability_check() {
    let out = granflux(&[
        "simulate",
        "--engine",
        "md",
        "--alpha",
        "0.8",
        "--n",
        "4000",
        "--tau",
        "0.2",
        "--relax",
        "0",
        "--allow-unstable",
        "--json",
    ]);
    let v = json_of(&out);
    assert!(v["n_over_n_critical"].as_f64().unwrap() > 1.0);
}

/// Bounds on what a worker and a coordinator are started with (issue 17):
/// each refused with exit code 2 naming the flag, the value and the range,
/// before anything connects or listens.
#[test]
fn worker_and_coordinator_bounds_are_refused_with_exit_code_2() {
    for (args, needle) in [
        (vec!["worker", "--coordinator", "http://127.0.0.1:9", "--slots", "5000"], "--slots 5000: must be 1 to 1024"),
        (vec!["worker", "--coordinator", "http://127.0.0.1:9", "--slots", "0"], "--slots 0: must be 1 to 1024"),
        (vec!["coordinator", "--listen", "127.0.0.1:0", "--max-attempts", "0"], "--max-attempts 0: must be 1 to 100"),
        (vec!["coordinator", "--listen", "127.0.0.1:0", "--max-attempts", "1000"], "--max-attempts 1000"),
        (
            vec!["coordinator", "--listen", "127.0.0.1:0", "--lease-timeout", "1e12"],
            "--lease-timeout 1000000000000: must be 0.3 to 86400 seconds",
        ),
        (vec!["coordinator", "--listen", "127.0.0.1:0", "--lease-timeout", "0.01"], "must be 0.3 to 86400 seconds"),
        (vec!["coordinator", "--listen", "127.0.0.1:0", "--lease-timeout", "NaN"], "--lease-timeout NaN"),
        (
            vec!["coordinator", "--listen", "127.0.0.1:0", "--max-expiries", "0"],
            "--max-expiries 0: must be 1 to 100000",
        ),
        (
            vec!["worker", "--coordinator", "http://127.0.0.1:9", "--idle-timeout", "1e9"],
            "--idle-timeout 1000000000: must be 0 to 2592000 seconds",
        ),
        (
            vec!["worker", "--coordinator", "http://127.0.0.1:9", "--checkpoint-interval=-1"],
            "--checkpoint-interval -1: must be 0 to 2592000 seconds",
        ),
        (vec!["coordinator", "--listen", "127.0.0.1:0", "--bogus-flag"], "unexpected argument"),
    ] {
        let out = granflux(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: expected {needle:?} in {stderr}");
    }
}
