//! Every small wavevector from `simulate --shells` to `analyze --shell`
//! (docs/physics.md 5b), on a real elastic MD run.

use std::process::{Command, Output};

use serde_json::Value;

fn granflux(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_granflux")).args(args).output().expect("binary runs")
}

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
