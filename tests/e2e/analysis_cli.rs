//! End-to-end tests of `granflux analyze` and `granflux extrapolate` on
//! synthetic inputs with known answers (complex Ornstein-Uhlenbeck series
//! written as time-series files; exact 1/N lines for the extrapolation).

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;

use arrow::array::{Array, ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow::datatypes::{DataType, Field, Schema};
use granflux_engine::Sample;
use granflux_format::TimeSeriesWriter;
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::{Value, json};

fn granflux(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_granflux")).args(args).output().expect("binary runs")
}

fn json_of(out: &Output) -> Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("one JSON object on stdout")
}

fn usage_error(out: &Output) -> String {
    assert_eq!(
        out.status.code(),
        Some(2),
        "stdout {} stderr {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    err
}

/// splitmix64 uniforms and Box-Muller normals: enough for test data, no
/// dependency.
struct Gauss(u64);

impl Gauss {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        let u = 1.0 - self.uniform();
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// Writes a run whose W is a complex OU process with C(l) = amp exp(-l dt / tau0)
/// (both modes), T = 1, and `granflux simulate`-like metadata.
fn write_ou_run(
    path: &Path,
    n_particles: usize,
    seed: u64,
    tau0: f64,
    amp: f64,
    samples: usize,
    extra: &[(&str, &str)],
) {
    let dt = 0.1;
    let mut meta = BTreeMap::new();
    for (k, v) in [
        ("engine", "md".to_string()),
        ("alpha", "1".to_string()),
        ("n", n_particles.to_string()),
        ("density", "0.01".to_string()),
        ("omega0", "0".to_string()),
        ("tau", (samples as f64 * dt).to_string()),
        ("sample_interval", dt.to_string()),
        ("relax", "50".to_string()),
        ("engine_version", "0.1.0".to_string()),
        ("git_revision", format!("rev{seed}")),
        ("seed", seed.to_string()),
    ] {
        meta.insert(k.to_string(), v);
    }
    for (k, v) in extra {
        meta.insert(k.to_string(), v.to_string());
    }
    let mut g = Gauss(seed.wrapping_mul(7919));
    let phi = (-dt / tau0).exp();
    let s = (amp / 2.0).sqrt();
    let kick = s * (1.0 - phi * phi).sqrt();
    let mut w = [s * g.normal(), s * g.normal(), s * g.normal(), s * g.normal()];
    let mut writer = TimeSeriesWriter::create(path, &meta).unwrap();
    for k in 0..samples {
        writer
            .push(&Sample {
                tau: k as f64 * dt,
                w_re: w[0],
                w_im: w[1],
                wy_re: w[2],
                wy_im: w[3],
                temperature: 1.0,
                collisions: k as u64,
                momentum: 0.0,
                modes: Default::default(),
            })
            .unwrap();
        for x in &mut w {
            *x = phi * *x + kick * g.normal();
        }
    }
    writer.finish().unwrap();
}

fn ou_runs(dir: &Path, n_particles: usize, tau0: f64, seeds: &[u64], samples: usize) -> Vec<PathBuf> {
    seeds
        .iter()
        .map(|&s| {
            let p = dir.join(format!("n{n_particles}-s{s}.parquet"));
            write_ou_run(&p, n_particles, s, tau0, n_particles as f64 / 2.0, samples, &[]);
            p
        })
        .collect()
}

fn strs(paths: &[PathBuf]) -> Vec<&str> {
    paths.iter().map(|p| p.to_str().unwrap()).collect()
}

/// The JSON contract, and values right within 4 jackknife errors (OU with
/// amplitude N/2 and omega0 = 0: c = c_raw = 1 exactly, nu~ = 1 / (tau0 k~^2)).
#[test]
fn analyze_recovers_synthetic_parameters_and_writes_the_correlation() {
    let dir = tempfile::tempdir().unwrap();
    let files = ou_runs(dir.path(), 1000, 1.5, &[1, 2, 3, 4], 30_000);
    let corr = dir.path().join("C.parquet");
    let mut args = vec!["analyze"];
    args.extend(strs(&files));
    args.extend(["--json", "--correlation-out", corr.to_str().unwrap()]);
    let v = json_of(&granflux(&args));
    for key in [
        "n_runs",
        "tau0",
        "tau0_err",
        "c0_fit",
        "c0_raw",
        "nu_tilde",
        "nu_tilde_err",
        "c",
        "c_err",
        "c_raw",
        "c_raw_err",
        "nu_tilde_prime",
        "nu_tilde_prime_err",
        "temperature_mean",
        "fit_window",
        "normalization",
        "error_method",
        "modes",
        "cov_nu_tilde_nu_tilde_prime",
        "n_over_n_critical",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    assert_eq!(v["n_runs"], 4);
    assert_eq!(v["error_method"], "jackknife_runs");
    assert_eq!(v["normalization"], "t0");
    // Both equivalent modes are the default (issue 14); these runs' y mode
    // is an independent OU process of the same law, so the answers below
    // hold for the pooled C as well.
    assert_eq!(v["modes"], "both");
    assert_eq!(v["estimator"], "weighted");
    assert_eq!((&v["c"], &v["c_err"]), (&v["c_weighted"], &v["c_weighted_err"]));
    assert_eq!(v["nu_tilde_prime"], v["nu_tilde_prime_weighted"]);
    assert_eq!(v["fit_window"], "0.8:0.2");
    let f = |k: &str| v[k].as_f64().unwrap();
    let k2 = (2.0 * std::f64::consts::PI / 10f64.sqrt()).powi(2);
    for (key, truth) in [
        ("tau0", 1.5),
        ("tau0_weighted", 1.5),
        ("c", 1.0),
        ("c_paper", 1.0),
        ("c_raw", 1.0),
        ("c_weighted", 1.0),
        ("nu_tilde", 1.0 / (1.5 * k2)),
        ("nu_tilde_paper", 1.0 / (1.5 * k2)),
        ("nu_tilde_weighted", 1.0 / (1.5 * k2)),
    ] {
        let (x, e) = (f(key), f(&format!("{key}_err")));
        assert!(e > 0.0 && e < 0.1 * truth, "{key} error {e}");
        assert!((x - truth).abs() < 4.0 * e, "{key} {x} +- {e} vs {truth}");
    }
    assert_eq!(f("temperature_mean"), 1.0);

    let file = File::open(&corr).unwrap();
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
    let kv: BTreeMap<String, String> = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .unwrap()
        .iter()
        .map(|e| (e.key.clone(), e.value.clone().unwrap_or_default()))
        .collect();
    assert_eq!(kv["granflux.schema_version"], "1");
    assert_eq!(kv["granflux.kind"], "correlation");
    assert_eq!(kv["granflux.normalization"], "t0");
    let batch = builder.build().unwrap().next().unwrap().unwrap();
    let col = |name: &str| batch.column_by_name(name).unwrap().as_any().downcast_ref::<Float64Array>().unwrap().clone();
    let pairs = batch.column_by_name("n_pairs").unwrap().as_any().downcast_ref::<UInt64Array>().unwrap().clone();
    assert_eq!(col("lag_tau").value(0), 0.0);
    assert!((col("c").value(0) - f("c0_raw")).abs() < 1e-9 * f("c0_raw"));
    assert!(col("c_err").value(1) > 0.0);
    // Both modes pooled: each lag counts the pairs of both.
    assert_eq!(pairs.value(0), 2 * 4 * 30_000);
    assert_eq!(pairs.value(3), 2 * 4 * (30_000 - 3));
    assert!((col("lag_tau").value(10) - 1.0).abs() < 1e-12);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 5, "no temporary file left");
}

/// One run: the block jackknife, said so; --modes both and --normalize
/// measured are recorded.
#[test]
fn analyze_single_run_uses_block_jackknife() {
    let dir = tempfile::tempdir().unwrap();
    let files = ou_runs(dir.path(), 1000, 1.0, &[5], 60_000);
    let v = json_of(&granflux(&[
        "analyze",
        files[0].to_str().unwrap(),
        "--json",
        "--modes",
        "both",
        "--normalize",
        "measured",
        "--fit-lags",
        "0.3:1.5",
    ]));
    assert_eq!(v["error_method"], "block_jackknife");
    assert_eq!(v["n_groups"], 16);
    assert_eq!(v["modes"], "both");
    assert_eq!(v["normalization"], "measured");
    assert_eq!(v["fit_window_kind"], "lags");
    assert!((v["fit_first_lag_tau"].as_f64().unwrap() - 0.3).abs() < 1e-12);
    let (tau0, err) = (v["tau0"].as_f64().unwrap(), v["tau0_err"].as_f64().unwrap());
    assert!((tau0 - 1.0).abs() < 4.0 * err && err < 0.05, "{tau0} +- {err}");
}

/// `--modes x` is the paper's single mode, recorded; the route named by
/// `--estimator` is reported under the plain `c`, every route under its own
/// suffix (`c_paper`, `c_integral`, ...); the
/// pooled analysis carries each mode alone, and the x mode alone equals the
/// `--modes x` analysis of the same files (same lag sums, same groups).
#[test]
fn analyze_modes_and_estimator_are_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let files = ou_runs(dir.path(), 1000, 1.0, &[21, 22, 23, 24], 20_000);
    let mut args = vec!["analyze"];
    args.extend(strs(&files));
    args.extend(["--json", "--estimator", "integral"]);
    let both = json_of(&granflux(&args));
    args.extend(["--modes", "x"]);
    let single = json_of(&granflux(&args));
    assert_eq!((both["modes"].as_str(), single["modes"].as_str()), (Some("both"), Some("x")));
    assert_eq!(both["estimator"], "integral");
    assert_eq!(both["c"], both["c_integral"]);
    assert_eq!(both["nu_tilde"], both["nu_tilde_integral"]);
    assert!(single.get("mode_correlation_c_paper").is_none());
    for k in ["c_paper", "c_raw", "c_integral", "nu_tilde_paper"] {
        let (a, b) = (both[format!("{k}_x")].as_f64().unwrap(), single[k].as_f64().unwrap());
        assert!((a - b).abs() <= 1e-10 * b.abs(), "{k}: {a} vs {b}");
    }
    // The OU tau0 is 1 for every route: tau_int within 4 errors of it.
    let (t, e) = (both["tau_int"].as_f64().unwrap(), both["tau_int_err"].as_f64().unwrap());
    assert!((t - 1.0).abs() < 4.0 * e && e < 0.05, "tau_int {t} +- {e}");
    let err = String::from_utf8_lossy(&granflux(&["analyze", strs(&files)[0], "--modes", "y"]).stderr).to_string();
    assert!(err.contains("--modes") && err.contains("'y'") && err.contains("both"), "{err}");
}

/// Files of different points, repeated seeds and bad flags are refused with
/// exit code 2 and one line naming the field or flag.
#[test]
fn analyze_refuses_mixed_points_and_bad_flags() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.parquet");
    let b = dir.path().join("b.parquet");
    let c = dir.path().join("c.parquet");
    let d = dir.path().join("d.parquet");
    write_ou_run(&a, 1000, 1, 1.0, 500.0, 2000, &[]);
    write_ou_run(&b, 1000, 2, 1.0, 500.0, 2000, &[("alpha", "0.9")]);
    write_ou_run(&c, 1000, 1, 1.0, 500.0, 2000, &[]);
    write_ou_run(&d, 1000, 3, 1.0, 500.0, 2000, &[("wall_seconds", "12.5"), ("git_revision", "other")]);
    let (a, b, c, d) = (a.to_str().unwrap(), b.to_str().unwrap(), c.to_str().unwrap(), d.to_str().unwrap());
    let err = usage_error(&granflux(&["analyze", a, b]));
    assert!(err.contains("`alpha`") && err.contains("0.9") && err.contains("b.parquet"), "{err}");
    let err = usage_error(&granflux(&["analyze", a, c]));
    assert!(err.contains("seed 1"), "{err}");
    // Wall-clock fields and the git revision may differ.
    assert!(granflux(&["analyze", a, d, "--json"]).status.success());
    let err = usage_error(&granflux(&["analyze", a, "--fit-window", "0.2:0.8"]));
    assert!(err.contains("--fit-window 0.2:0.8"), "{err}");
    let err = usage_error(&granflux(&["analyze", a, "--fit-lags", "3"]));
    assert!(err.contains("--fit-lags 3"), "{err}");
    let err = usage_error(&granflux(&["analyze", a, "--max-lag", "0"]));
    assert!(err.contains("--max-lag 0"), "{err}");
    let missing = dir.path().join("missing.parquet");
    let err = usage_error(&granflux(&["analyze", missing.to_str().unwrap()]));
    assert!(err.contains("missing.parquet"), "{err}");
}

fn point(engine: &str, alpha: f64, n: f64, nu: (f64, f64), nup: (f64, f64)) -> Value {
    json!({
        "engine": engine, "alpha": alpha, "n": n, "density": 0.01,
        "nu_tilde": nu.0, "nu_tilde_err": nu.1, "nu_tilde_prime": nup.0, "nu_tilde_prime_err": nup.1,
        "normalization": "t0", "fit_window": "0.8:0.2", "modes": "x",
    })
}

/// Exact lines in 1/N are extrapolated exactly (chi2 = 0), c_inf is the
/// ratio of intercepts, the elastic control is attached, points near N_c
/// are flagged; JSON lines, JSON arrays and Parquet tables give the same.
#[test]
fn extrapolate_fits_exact_lines_from_json_and_parquet() {
    let dir = tempfile::tempdir().unwrap();
    let line = |a: f64, b: f64, n: f64| a + b / n;
    let mut lines = String::new();
    let mut array = Vec::new();
    for (alpha, a_nu, a_nup) in [(0.8, 0.21, 0.235), (1.0, 0.2, 0.2)] {
        for n in [1000.0, 1500.0, 2000.0, 3000.0] {
            let p = point("md", alpha, n, (line(a_nu, -30.0, n), 0.002), (line(a_nup, 40.0, n), 0.003));
            lines.push_str(&format!("{p}\n"));
            array.push(p);
        }
    }
    let jl = dir.path().join("points.jsonl");
    std::fs::write(&jl, &lines).unwrap();
    let ja = dir.path().join("points.json");
    std::fs::write(&ja, serde_json::to_string(&array).unwrap()).unwrap();
    // The same points as a Parquet table of fits.
    let pq = dir.path().join("fits.parquet");
    let num = |k: &str| -> ArrayRef {
        Arc::new(Float64Array::from_iter_values(array.iter().map(|p| p[k].as_f64().unwrap())))
    };
    let text = |k: &str| -> ArrayRef {
        Arc::new(StringArray::from_iter_values(array.iter().map(|p| p[k].as_str().unwrap().to_string())))
    };
    let names = [
        "engine",
        "alpha",
        "n",
        "density",
        "nu_tilde",
        "nu_tilde_err",
        "nu_tilde_prime",
        "nu_tilde_prime_err",
        "normalization",
        "fit_window",
        "modes",
    ];
    let is_text = |k: &str| ["engine", "normalization", "fit_window", "modes"].contains(&k);
    let schema = Arc::new(Schema::new(
        names
            .iter()
            .map(|k| Field::new(*k, if is_text(k) { DataType::Utf8 } else { DataType::Float64 }, false))
            .collect::<Vec<_>>(),
    ));
    let cols: Vec<ArrayRef> = names.iter().map(|k| if is_text(k) { text(k) } else { num(k) }).collect();
    let batch = RecordBatch::try_new(schema.clone(), cols).unwrap();
    let mut w = ArrowWriter::try_new(File::create(&pq).unwrap(), schema, None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();

    let mut results = Vec::new();
    for input in [&jl, &ja, &pq] {
        let v = json_of(&granflux(&["extrapolate", input.to_str().unwrap(), "--json"]));
        let series = v["series"].as_array().unwrap().clone();
        assert_eq!(series.len(), 2, "{v}");
        let s08 = series.iter().find(|s| s["series"]["alpha"] == 0.8).unwrap().clone();
        results.push(s08);
    }
    let s = &results[0];
    let f = |k: &str| s[k].as_f64().unwrap();
    assert!((f("nu_tilde_inf") - 0.21).abs() < 1e-10);
    assert!((f("nu_tilde_prime_inf") - 0.235).abs() < 1e-10);
    assert!((f("c_inf") - 0.235 / 0.21).abs() < 1e-9);
    assert!(f("c_inf_err") > 0.0);
    assert!(s["nu_tilde_fit"]["chi2"].as_f64().unwrap() < 1e-12);
    assert_eq!(s["nu_tilde_fit"]["dof"], 2);
    assert!((s["nu_tilde_fit"]["slope"].as_f64().unwrap() + 30.0).abs() < 1e-6);
    assert!((s["elastic_control"]["c_inf"].as_f64().unwrap() - 1.0).abs() < 1e-9);
    assert!(s["covariance"].as_str().unwrap().starts_with("not available"));
    // N = 3000 at alpha = 0.8: N / N_c = 0.81 (N_c ~ 3705).
    let last = &s["points"][3];
    assert_eq!(last["near_critical"], true);
    assert_eq!(s["points"][0]["near_critical"], false);
    for other in &results[1..] {
        assert_eq!(other["c_inf"], s["c_inf"]);
        assert_eq!(other["c_inf_err"], s["c_inf_err"]);
    }
}

/// The covariance of nu~ and nu~' is propagated: with perfectly correlated
/// nu~ and nu~' (cov = err err'), c_inf's error drops below the uncorrelated one.
#[test]
fn extrapolate_uses_the_covariance() {
    let dir = tempfile::tempdir().unwrap();
    let mut with = String::new();
    let mut without = String::new();
    for n in [1000.0, 2000.0] {
        let mut p = point("md", 0.9, n, (0.2 - 20.0 / n, 0.004), (0.22 - 10.0 / n, 0.005));
        without.push_str(&format!("{p}\n"));
        p["cov_nu_tilde_nu_tilde_prime"] = json!(0.9 * 0.004 * 0.005);
        with.push_str(&format!("{p}\n"));
    }
    let (a, b) = (dir.path().join("with.json"), dir.path().join("without.json"));
    std::fs::write(&a, with).unwrap();
    std::fs::write(&b, without).unwrap();
    let err_of = |p: &Path| {
        json_of(&granflux(&["extrapolate", p.to_str().unwrap(), "--json"]))["series"][0]["c_inf_err"].as_f64().unwrap()
    };
    let (e_with, e_without) = (err_of(&a), err_of(&b));
    assert!(e_with < 0.7 * e_without, "{e_with} vs {e_without}");
}

/// A series with a single N, a point without an error, and a file that is
/// not JSON are refused with exit code 2 naming the problem.
#[test]
fn extrapolate_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let one = dir.path().join("one.json");
    std::fs::write(&one, point("md", 0.8, 1000.0, (0.2, 0.01), (0.22, 0.01)).to_string()).unwrap();
    let err = usage_error(&granflux(&["extrapolate", one.to_str().unwrap()]));
    assert!(err.contains("at least 2 distinct N"), "{err}");
    let mut p = point("md", 0.8, 1000.0, (0.2, 0.01), (0.22, 0.01));
    p.as_object_mut().unwrap().remove("nu_tilde_err");
    let noerr = dir.path().join("noerr.json");
    std::fs::write(&noerr, p.to_string()).unwrap();
    let err = usage_error(&granflux(&["extrapolate", noerr.to_str().unwrap()]));
    assert!(err.contains("`nu_tilde_err`"), "{err}");
    let junk = dir.path().join("junk.json");
    std::fs::write(&junk, "not json").unwrap();
    let err = usage_error(&granflux(&["extrapolate", junk.to_str().unwrap()]));
    assert!(err.contains("junk.json"), "{err}");
}

/// analyze --json lines concatenated feed extrapolate directly: OU runs
/// built with tau0(N) = 1 / (nu k~(N)^2) (elastic, omega0 = 0) and
/// amplitude N/2 extrapolate to nu~_inf = nu and c_inf = 1 within 4 errors.
#[test]
fn analyze_output_feeds_extrapolate() {
    let dir = tempfile::tempdir().unwrap();
    let nu = 0.2;
    let mut lines = String::new();
    for (k, n) in [500usize, 1000, 2000].into_iter().enumerate() {
        let k2 = (2.0 * std::f64::consts::PI).powi(2) / (n as f64 * 0.01);
        let tau0 = 1.0 / (nu * k2);
        let seeds: Vec<u64> = (0..4).map(|s| 100 * k as u64 + s).collect();
        let files = ou_runs(dir.path(), n, tau0, &seeds, 20_000);
        let mut args = vec!["analyze", "--json"];
        args.extend(strs(&files));
        let out = granflux(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        lines.push_str(&String::from_utf8_lossy(&out.stdout));
    }
    let points = dir.path().join("points.json");
    std::fs::write(&points, lines).unwrap();
    let v = json_of(&granflux(&["extrapolate", points.to_str().unwrap(), "--json"]));
    let s = &v["series"][0];
    assert_eq!(s["n_points"], 3);
    assert!(s["covariance"].as_str().unwrap().starts_with("jackknife"));
    let f = |k: &str| s[k].as_f64().unwrap();
    assert!((f("nu_tilde_inf") - nu).abs() < 4.0 * f("nu_tilde_inf_err"), "{s}");
    assert!((f("c_inf") - 1.0).abs() < 4.0 * f("c_inf_err"), "{s}");
    // The text table prints too.
    let out = granflux(&["extrapolate", points.to_str().unwrap()]);
    assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).contains("c_inf"));
}
