//! Every small wavevector from `simulate --shells` to `analyze --shell`
//! (docs/physics.md 5b), on a real elastic MD run.

use std::process::Output;

use serde_json::Value;

use crate::common::run as granflux;

fn json_of(out: &Output) -> Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("one JSON object on stdout")
}

/// At alpha = 1 the raw C(0) of every shell is N/2 by equipartition
/// (positions and velocities are independent in equilibrium, and the
/// transverse velocity of each disk has variance 1/2 in v_th units), so
/// c_raw = 1 in every shell: a check of each shell's vectors, transverse
/// directions and normalisation through the whole pipeline (not of the fit
/// or of any limit). One run of N = 1000 over 1500 t*, sampled every
/// 0.05 t* so that the fit window (0.8:0.2, ln 4 tau0 long) of shell 8,
/// tau0 = 1 / (nu~ k~^2) ~ 0.16 t*, holds 4 lags: the block jackknife
/// gives c_raw to about 3 % at shell 1 and better above; the tolerance is
/// 4 of those errors, and the errors themselves must be below 5 % so that
/// the check can fail. k~ and n_equivalent are the shell's by definition.
#[test]
fn every_shell_is_at_equipartition_in_the_elastic_gas() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("run.parquet");
    let file = file.to_str().unwrap();
    let args =
        "simulate --engine md --alpha 1 --n 1000 --tau 1500 --sample-interval 0.05 --relax 20 --shells 8 --seed 5";
    let mut args: Vec<&str> = args.split(' ').collect();
    args.extend(["--out", file, "--json"]);
    let sim = granflux(&args);
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let k1 = 2.0 * std::f64::consts::PI / (1000.0f64 * 0.01).sqrt();
    for shell in [1u32, 2, 4, 5, 8] {
        let s = shell.to_string();
        let a = json_of(&granflux(&["analyze", file, "--shell", &s, "--json"]));
        assert_eq!(a["shell"], shell);
        let k = a["k_tilde"].as_f64().unwrap();
        assert!((k - k1 * f64::from(shell).sqrt()).abs() < 1e-12, "shell {shell}: k~ = {k}, k1 = {k1}");
        assert!((a["n_equivalent"].as_f64().unwrap() - 1000.0 / f64::from(shell)).abs() < 1e-12);
        let (c, err) = (a["c_raw"].as_f64().unwrap(), a["c_raw_err"].as_f64().unwrap());
        assert!(err > 0.0 && err < 0.05, "shell {shell}: c_raw error {err}");
        assert!((c - 1.0).abs() < 4.0 * err, "shell {shell}: c_raw = {c} +- {err}");
    }
    // A shell the file does not hold is refused, naming what it holds.
    let out = granflux(&["analyze", file, "--shell", "3", "--json"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--shell 3") && err.contains("[1, 2, 4, 5, 8]"), "{err}");
}

/// A sweep with `shells = 5` analyses every occupied shell (1, 2, 4, 5) of
/// every point and serves them as the `shells` table, one row per (point,
/// shell) with k~^2 = shell k~_1^2 and n_equivalent = N / shell; the
/// `points` table keeps one row per point; a shell-1 sweep has one row per
/// point there too. Small, real runs (MD, alpha = 0.9, N = 300 and 500).
#[test]
fn a_sweep_serves_one_row_per_point_and_shell() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = dir.path().join("s.toml");
    std::fs::write(
        &sweep,
        "name = \"shells\"\ntau = 200.0\nsample_interval = 0.05\nrelax = 5.0\nseeds = 3\nshells = 5\nk2_max = 100.0\n\
         [[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [300, 500]\n",
    )
    .unwrap();
    let data = dir.path().join("data");
    let (sweep, data_s) = (sweep.to_str().unwrap(), data.to_str().unwrap());
    let run = granflux(&["run", sweep, "--workers", "2", "--data", data_s, "--json"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    // `run --json` prints one JSON object per line, the submission first.
    let first: Value = serde_json::from_str(String::from_utf8_lossy(&run.stdout).lines().next().unwrap()).unwrap();
    let id = first["sweep_id"].to_string();
    // A table's numeric columns by name, as f64.
    let pull = |table: &str| -> std::collections::BTreeMap<String, Vec<f64>> {
        let path = dir.path().join(format!("{table}.parquet"));
        let out = granflux(&["pull", &id, "--data", data_s, "--table", table, "--out", path.to_str().unwrap()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let file = std::fs::File::open(&path).unwrap();
        let reader =
            parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
        let mut cols = std::collections::BTreeMap::<String, Vec<f64>>::new();
        for batch in reader {
            let batch = batch.unwrap();
            for (field, column) in batch.schema().fields().iter().zip(batch.columns()) {
                if let Ok(c) = arrow::compute::cast(column, &arrow::datatypes::DataType::Float64) {
                    let c = c.as_any().downcast_ref::<arrow::array::Float64Array>().unwrap();
                    cols.entry(field.name().clone()).or_default().extend((0..c.len()).map(|i| c.value(i)));
                }
            }
        }
        cols
    };
    let t = pull("shells");
    assert_eq!(t["shell"].len(), 2 * 4, "two points x shells 1, 2, 4, 5");
    for (r, (&s, &n)) in t["shell"].iter().zip(&t["n"]).enumerate() {
        let k1_sq = 4.0 * std::f64::consts::PI.powi(2) / (n * 0.01);
        assert!((t["k_tilde_sq"][r] - s * k1_sq).abs() < 1e-9 * k1_sq * s, "row {r}");
        assert!((t["n_equivalent"][r] - n / s).abs() < 1e-9);
        assert!(t["c"][r].is_finite() && t["c_err"][r] > 0.0, "c of shell {s} at N = {n}");
        assert_eq!((t["c"][r], t["c_err"][r]), (t["c_weighted"][r], t["c_weighted_err"][r]), "the sweep's route");
    }
    let mut shells: Vec<u32> = t["shell"].iter().map(|&s| s as u32).collect();
    shells.sort_unstable();
    shells.dedup();
    assert_eq!(shells, [1, 2, 4, 5]);
    assert_eq!(pull("points")["n"].len(), 2, "the points table keeps one row per point");
    // The table is what `klimit` reads: one series, its 8 points, every form.
    let table = dir.path().join("shells.parquet");
    let k = json_of(&granflux(&["klimit", table.to_str().unwrap(), "--k2-max", "100", "--json"]));
    let series = k["series"].as_array().unwrap();
    assert_eq!(series.len(), 1);
    assert_eq!(series[0]["points"].as_array().unwrap().len(), 8);
    let c = &series[0]["c_inf"];
    assert!(c["value"].as_f64().unwrap().is_finite() && c["total_err"].as_f64().unwrap() > 0.0, "{c}");
    // The three shapes in k~^2, and the joint (N, k) forms (two sizes, so the box term is determined).
    assert!(c["models"].as_array().unwrap().len() >= 3, "{c}");
    // The sweep's extrapolations table carries the same limits: the
    // coordinator fits the stored analyses, klimit the pulled table, so
    // agreement to rounding checks that table and store hold the same
    // points and route, and that the sweep's k2_max reached the fit.
    let x = pull("extrapolations");
    assert_eq!(x["k2_max"], [100.0]);
    assert_eq!(x["k_candidates"], [8.0]);
    for (q, col) in
        [("c_inf", "c_inf_k"), ("nu_tilde_inf", "nu_tilde_inf_k"), ("nu_tilde_prime_inf", "nu_tilde_prime_inf_k")]
    {
        let l = &series[0][q];
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1e-12);
        assert!(close(x[col][0], l["value"].as_f64().unwrap()), "{q}: table {} vs klimit {l}", x[col][0]);
        assert!(close(x[&format!("{col}_err")][0], l["total_err"].as_f64().unwrap()), "{q} total error");
        assert!(close(x[&format!("{col}_stat_err")][0], l["stat_err"].as_f64().unwrap()), "{q} stat error");
        assert_eq!(x[&format!("{col}_n_points")], [8.0]);
        assert!(x[&format!("{col}_err")][0] >= x[&format!("{col}_stat_err")][0]);
        let linear = l["models"][0]["intercept"].as_f64().unwrap();
        assert!(close(x[&format!("{col}_linear")][0], linear), "{q} linear form");
    }

    // `results` shows the per-shell rows and, per series, the same k -> 0
    // limits as `klimit` on the pulled table (same route: the sweep's
    // default, weighted, is klimit's default too).
    let r = json_of(&granflux(&["results", data_s, "--k2-max", "100", "--json"]));
    assert_eq!(r["shells"].as_array().unwrap().len(), 8, "{}", r["shells"]);
    let limits = r["k_limits"].as_array().unwrap();
    assert_eq!(limits.len(), 1, "{}", r["k_limits"]);
    assert_eq!(limits[0]["route"], "weighted");
    for q in ["c_inf", "nu_tilde_inf", "nu_tilde_prime_inf"] {
        for field in ["value", "stat_err", "model_err", "total_err", "chosen", "n_points"] {
            assert_eq!(
                limits[0][q][field], series[0][q][field],
                "{q}.{field}: results {} vs klimit {}",
                limits[0][q], series[0][q]
            );
        }
    }
    let text = String::from_utf8(granflux(&["results", data_s, "--k2-max", "100"]).stdout).unwrap();
    assert!(text.contains("shells (every wavevector shell"), "{text}");
    assert_eq!(text.lines().filter(|l| l.starts_with("  md ") && l.ends_with("weighted")).count(), 8, "{text}");
    let value = c["value"].as_f64().unwrap();
    let limits_text = &text[text.find("k -> 0 limits").unwrap_or_else(|| panic!("{text}"))..];
    let line = limits_text.lines().find(|l| l.trim_start().starts_with("c_inf ")).unwrap_or_else(|| panic!("{text}"));
    assert!(line.contains(&format!("{value:.5} +- ")) && line.contains(c["chosen"].as_str().unwrap()), "{line}");
    // With the default cutoff (k~^2 <= 12) only one of these small boxes'
    // points is left: the limit says why it is not fitted.
    let text = String::from_utf8(granflux(&["results", data_s]).stdout).unwrap();
    assert!(text.contains("not fitted") && text.contains("at least 3 points"), "{text}");

    // The k-spectrum figure is drawn from the same sweep.
    let figs = dir.path().join("figs");
    let out = granflux(&["figures", data_s, "--out", figs.to_str().unwrap(), "--k2-max", "100"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for ext in ["png", "svg"] {
        let f = figs.join(format!("k_spectrum.{ext}"));
        let len = std::fs::metadata(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display())).len();
        assert!(len > 20_000, "{}: {len} bytes", f.display());
    }
}
