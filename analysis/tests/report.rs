//! The point record (`granflux_analysis::report`): what it says about an
//! analysis, and that its JSON form reads back as itself (NaN included),
//! so the coordinator's stored record and `granflux analyze --json` are one
//! type with one set of field names.

mod common;

use common::complex_ou;
use granflux_analysis::pipeline::{AnalysisConfig, Modes, RunSeries, analyze_point};
use granflux_analysis::report::{NEAR_CRITICAL, PointReport};
use granflux_analysis::theory::Theory;
use granflux_analysis::transport::PointParams;

const DT: f64 = 0.1;

/// Eight runs of two independent complex OU modes (tau0 = 1, amplitude
/// 500), analysed at N particles and restitution alpha with `modes`.
fn report(n: usize, alpha: f64, modes: Modes) -> PointReport {
    let runs: Vec<[Vec<f64>; 4]> = (0..8u64)
        .map(|r| {
            let (xr, xi) = complex_ou(4000, DT, 1.0, 500.0, 2 * r + 1);
            let (yr, yi) = complex_ou(4000, DT, 1.0, 500.0, 2 * r + 2);
            [xr, xi, yr, yi]
        })
        .collect();
    let ones = vec![1.0; 4000];
    let series: Vec<RunSeries<'_>> = runs
        .iter()
        .map(|[xr, xi, yr, yi]| RunSeries { w_re: xr, w_im: xi, wy_re: yr, wy_im: yi, temperature: &ones, extra: &[] })
        .collect();
    let mut cfg = AnalysisConfig::new(DT, PointParams::new(n, 0.01, 0.0).unwrap());
    cfg.modes = modes;
    let a = analyze_point(&series, &cfg).unwrap();
    let r = PointReport::new(&a, &cfg, alpha);
    // The record carries the analysis' numbers unchanged.
    assert_eq!((r.nu_tilde_paper, r.nu_tilde_paper_err), (a.nu_tilde.value, a.nu_tilde.err));
    assert_eq!((r.c_raw, r.c_raw_err), (a.c_raw.value, a.c_raw.err));
    assert_eq!((r.temperature_mean, r.temperature_mean_err), (a.temperature_mean.value, a.temperature_mean.err));
    assert_eq!(r.n_runs, 8);
    assert_eq!(r.modes, modes.name());
    r
}

#[test]
fn the_json_form_reads_back_as_the_same_record() {
    for modes in [Modes::Both, Modes::X] {
        let r = report(1000, 0.8, modes);
        let text = serde_json::to_string(&r).unwrap();
        let back: PointReport = serde_json::from_str(&text).unwrap();
        assert_eq!(serde_json::to_string(&back).unwrap(), text);
        assert_eq!(back.mode_check.is_some(), modes == Modes::Both);
    }
}

#[test]
fn a_number_that_could_not_be_computed_is_null_in_json_and_nan_again_on_reading() {
    let mut r = report(1000, 0.8, Modes::Both);
    r.c0_fit_err = f64::NAN;
    r.mode_check.as_mut().unwrap().c_integral_y = f64::NAN;
    let v = serde_json::to_value(&r).unwrap();
    assert!(v["c0_fit_err"].is_null());
    assert!(v["c_integral_y"].is_null());
    let back: PointReport = serde_json::from_value(v).unwrap();
    assert!(back.c0_fit_err.is_nan());
    assert!(back.mode_check.unwrap().c_integral_y.is_nan());
}

#[test]
fn field_names_are_the_ones_the_tables_and_scripts_read() {
    let v = serde_json::to_value(report(1000, 0.8, Modes::Both)).unwrap();
    for key in [
        "nu_tilde",
        "nu_tilde_err",
        "c",
        "c_raw",
        "c_integral_err",
        "c_paper",
        "c_weighted",
        "nu_tilde_prime_weighted_err",
        "cov_nu_tilde_nu_tilde_prime",
        "nu_tilde_prime_raw",
        "temperature_mean",
        "temperature_mean_err",
        "cov_nu_tilde_nu_tilde_prime_raw",
        "n_over_n_critical",
        "near_critical",
        "estimator",
        "modes",
        "fit_window",
        "nu_tilde_paper_x",
        "mode_correlation_c_raw",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    // The name the command line used to emit before the record was shared,
    // and the names of the old layout.
    for gone in ["temperature_err", "c_estimator", "c_w", "nu_tilde_int", "nu_tilde_x"] {
        assert!(v.get(gone).is_none(), "{gone} is a name of an older layout");
    }
}

#[test]
fn a_size_near_the_critical_one_is_flagged_and_warned_about() {
    // N_c at alpha = 0.8, n sigma^2 = 0.01 is about 3.7e3 (docs/physics.md
    // section 6): N = 1000 is well below 0.8 N_c, N = 3500 above it.
    let nc = Theory::new(0.8, 1000, 0.01).n_critical;
    assert!(1000.0 / nc < NEAR_CRITICAL && 3500.0 / nc >= NEAR_CRITICAL, "N_c = {nc}");
    let far = report(1000, 0.8, Modes::X);
    assert!(!far.near_critical);
    assert!(!far.warnings.iter().any(|w| w.contains("shear instability")));
    let near = report(3500, 0.8, Modes::X);
    assert!(near.near_critical);
    assert!((near.n_over_n_critical - 3500.0 / nc).abs() < 1e-12);
    assert!(near.warnings.iter().any(|w| w.contains("shear instability")));
    // Elastic disks have no instability.
    assert!(!report(3500, 1.0, Modes::X).near_critical);
}

/// `Estimator::columns` names, for every route, the report fields that
/// hold `PointAnalysis::route`'s numbers (a reader of the tables that picks
/// a route by these names gets the numbers the analysis chose), and the
/// routes' names differ where their numbers do.
#[test]
fn route_columns_name_the_routes_numbers() {
    use granflux_analysis::pipeline::Estimator;
    let runs: Vec<[Vec<f64>; 4]> = (0..6u64)
        .map(|r| {
            let (xr, xi) = complex_ou(3000, DT, 1.0, 500.0, 2 * r + 11);
            let (yr, yi) = complex_ou(3000, DT, 1.0, 500.0, 2 * r + 12);
            [xr, xi, yr, yi]
        })
        .collect();
    let ones = vec![1.0; 3000];
    let series: Vec<RunSeries<'_>> = runs
        .iter()
        .map(|[xr, xi, yr, yi]| RunSeries { w_re: xr, w_im: xi, wy_re: yr, wy_im: yi, temperature: &ones, extra: &[] })
        .collect();
    let cfg = AnalysisConfig::new(DT, PointParams::new(1000, 0.01, 0.1).unwrap());
    let a = analyze_point(&series, &cfg).unwrap();
    let numbers = PointReport::new(&a, &cfg, 0.8).numbers();
    let get = |name: &str| numbers.iter().find(|(k, _)| *k == name).map(|(_, v)| *v).unwrap();
    let mut seen = Vec::new();
    for e in [Estimator::Paper, Estimator::Raw, Estimator::Weighted, Estimator::Integral] {
        let (route, cols) = (a.route(e), e.columns());
        for (col, est) in
            [(cols.nu_tilde, route.nu_tilde), (cols.c, route.c), (cols.nu_tilde_prime, route.nu_tilde_prime)]
        {
            assert_eq!((get(col), get(&format!("{col}_err"))), (est.value, est.err), "{} {col}", e.name());
        }
        seen.push(route.c.value);
    }
    seen.dedup();
    assert_eq!(seen.len(), 4, "the four routes give four different c here: {seen:?}");
    // The plain names hold the chosen route, and the record says which.
    for e in Estimator::ALL {
        let mut cfg = cfg.clone();
        cfg.estimator = e;
        let r = PointReport::new(&a, &cfg, 0.8);
        let (route, numbers) = (a.route(e), r.numbers());
        let get = |name: &str| numbers.iter().find(|(k, _)| *k == name).map(|(_, v)| *v).unwrap();
        let plain = granflux_analysis::pipeline::RouteColumns::CHOSEN;
        for (col, est) in
            [(plain.nu_tilde, route.nu_tilde), (plain.c, route.c), (plain.nu_tilde_prime, route.nu_tilde_prime)]
        {
            assert_eq!((get(col), get(&format!("{col}_err"))), (est.value, est.err), "{} {col}", e.name());
        }
        assert_eq!(get(plain.cov), route.cov);
        assert_eq!(r.estimator().unwrap(), e);
    }
}
