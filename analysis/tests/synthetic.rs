//! The pipeline on synthetic complex Ornstein-Uhlenbeck series, whose
//! C(l) = A exp(-l dt / tau0) is known exactly. Seeds are fixed, so every
//! run of these tests sees the same numbers; the tolerances are statistical
//! and derived in each test.

mod common;

use common::{complex_ou, mean_std};
use granflux_analysis::pipeline::{AnalysisConfig, ErrorMethod, Modes, PointAnalysis, RunSeries, analyze_point};
use granflux_analysis::transport::PointParams;
use proptest::prelude::*;

const DT: f64 = 0.1;

/// Analyses `n_runs` OU runs of `n` samples each (the y mode and T are
/// dummies: mode x only, v_th(0) normalisation).
fn analyze_ou(n_runs: usize, n: usize, tau0: f64, amplitude: f64, seed: u64) -> PointAnalysis {
    let series: Vec<_> = (0..n_runs)
        .map(|r| complex_ou(n, DT, tau0, amplitude, seed.wrapping_mul(1000).wrapping_add(r as u64)))
        .collect();
    let zeros = vec![0.0; n];
    let ones = vec![1.0; n];
    let runs: Vec<RunSeries<'_>> = series
        .iter()
        .map(|(re, im)| RunSeries { w_re: re, w_im: im, wy_re: &zeros, wy_im: &zeros, temperature: &ones, extra: &[] })
        .collect();
    // N = 2 A makes c0_fit / (N/2) = c: the transport numbers follow too.
    let params = PointParams::new((2.0 * amplitude).round() as usize, 0.01, 0.0).unwrap();
    // The y mode is a dummy here: analyse the x mode alone.
    let mut cfg = AnalysisConfig::new(DT, params);
    cfg.modes = Modes::X;
    analyze_point(&runs, &cfg).unwrap()
}

/// Runs per experiment in the recovery property: many short runs rather than
/// a few long ones, so that the jackknife error has 63 degrees of freedom and
/// the bound below is a tail of Student's t_63, not t_3.
const RECOVERY_RUNS: usize = 64;

proptest! {
    #![proptest_config(granflux_testkit::proptest_config(8, 20240601))]

    /// The fit recovers tau0 and the amplitude of a synthetic OU process
    /// (64 runs of 250 tau0 each, whatever tau0: the relative errors are then
    /// the same at every tau0, about 2.3 % on tau0; with runs of a fixed
    /// 125 t*, 7 of 20 explored seeds drew a tau0 near 3 whose error failed
    /// the teeth check below).
    ///
    /// Bound: 5.5 jackknife standard errors. (estimate - truth) / jackknife
    /// error follows Student's t with 63 degrees of freedom, whose two-sided
    /// tail beyond 5.5 is 7.4e-7; 8 cases of 3 checks: at most 1.8e-5 for a
    /// fresh draw of seeds. The seed is fixed, so on a given tree the outcome
    /// is the same every run (false-failure rate per CI run: 0). (Until
    /// 2026-12-16 this test used 4 runs and 4 errors, whose t_3 tail is 2.8 %
    /// per check, not the normal 6e-5 its comment claimed.) That the jackknife
    /// error is the right size is tested separately below; here we also check
    /// that it is small (< 5 % of tau0), so the bound has teeth. The
    /// estimator's bias (ln of an unbiased C, window selection) is O(var) ~
    /// 1e-3 relative, far below the bound.
    #[test]
    fn fit_recovers_ou_parameters(tau0 in 0.5..3.0f64, amplitude in 50.0..2000.0f64, seed in 0u64..1000) {
        let samples_per_run = (250.0 * tau0 / DT).round() as usize;
        let a = analyze_ou(RECOVERY_RUNS, samples_per_run, tau0, amplitude, seed);
        let z = 5.5;
        prop_assert!(a.tau0.err < 0.05 * tau0, "tau0 error {} too large to test", a.tau0.err);
        prop_assert!((a.tau0.value - tau0).abs() < z * a.tau0.err, "tau0 {} +- {} vs {tau0}", a.tau0.value, a.tau0.err);
        prop_assert!((a.c0_fit.value - amplitude).abs() < z * a.c0_fit.err,
            "C0 fit {} +- {} vs {amplitude}", a.c0_fit.value, a.c0_fit.err);
        prop_assert!((a.c0_raw.value - amplitude).abs() < z * a.c0_raw.err,
            "C0 raw {} +- {} vs {amplitude}", a.c0_raw.value, a.c0_raw.err);
        prop_assert_eq!(a.error_method, ErrorMethod::JackknifeRuns { n_runs: RECOVERY_RUNS });
        // Window 0.8 .. 0.2 of C(0): lags tau0 ln(1/0.8) .. tau0 ln 5.
        let first = a.fit.first_lag as f64 * DT;
        let last = a.fit.last_lag as f64 * DT;
        prop_assert!((first - tau0 * 1.25f64.ln()).abs() < 0.3 * tau0 + DT && (last - tau0 * 5f64.ln()).abs() < 0.3 * tau0 + DT);
    }
}

type Pick = fn(&PointAnalysis) -> (f64, f64);

/// Ratio of the rms jackknife error to the spread of repeated experiments,
/// for tau0, C0 (fit) and C0 (raw).
fn jackknife_vs_spread(experiments: &[PointAnalysis]) -> [(f64, f64); 3] {
    let pick: [Pick; 3] =
        [|a| (a.tau0.value, a.tau0.err), |a| (a.c0_fit.value, a.c0_fit.err), |a| (a.c0_raw.value, a.c0_raw.err)];
    pick.map(|f| {
        let values: Vec<f64> = experiments.iter().map(|a| f(a).0).collect();
        let (_, spread) = mean_std(&values);
        let rms_err = (experiments.iter().map(|a| f(a).1.powi(2)).sum::<f64>() / experiments.len() as f64).sqrt();
        (rms_err / spread, spread)
    })
}

/// Standard deviations allowed in the calibration checks below. The two-sided
/// normal tail beyond 4.4 is 1.1e-5; the three tests make 7 checks, so a
/// fresh draw of seeds fails a correct jackknife with probability < 7.6e-5
/// (union bound). The seeds are fixed: on a given tree the outcome is the
/// same every run (false-failure rate per CI run: 0). Enough experiments
/// are run that the bound still has teeth (each tolerance is printed).
const CALIBRATION_Z: f64 = 4.4;

/// Tolerance for rms(jackknife error) / spread with E experiments of G
/// groups each: the sample spread has relative error 1 / sqrt(2 (E - 1)),
/// the mean squared jackknife error 1 / sqrt(2 E (G - 1)) (chi-square with
/// G - 1 degrees of freedom per experiment); [`CALIBRATION_Z`] combined
/// standard deviations.
fn tolerance(experiments: usize, groups: usize) -> f64 {
    let e = experiments as f64;
    let g = groups as f64;
    CALIBRATION_Z * (1.0 / (2.0 * (e - 1.0)) + 1.0 / (2.0 * e * (g - 1.0))).sqrt()
}

/// The jackknife over runs gives the error that repeated experiments show:
/// 200 experiments of 8 runs of 1500 tau0 each (fixed seeds; tolerance
/// 0.24).
#[test]
fn jackknife_over_runs_matches_repeated_experiments() {
    let (n_exp, n_runs) = (200, 8);
    let experiments: Vec<PointAnalysis> =
        (0..n_exp).map(|e| analyze_ou(n_runs, 15_000, 1.0, 500.0, 7_000 + e as u64)).collect();
    let tol = tolerance(n_exp, n_runs);
    for ((ratio, spread), name) in jackknife_vs_spread(&experiments).into_iter().zip(["tau0", "c0_fit", "c0_raw"]) {
        eprintln!("{name}: ratio {ratio:.3} spread {spread:.4} tol {tol:.3}");
        assert!(
            (ratio - 1.0).abs() < tol,
            "{name}: jackknife / spread = {ratio:.3} (spread {spread:.4}), tol {tol:.3}"
        );
    }
}

/// The block jackknife inside one run does the same: 200 single runs of
/// 8000 tau0 in 16 blocks of 500 tau0 (>> tau0, so neighbouring blocks are
/// nearly independent; tolerance 0.23).
#[test]
fn block_jackknife_matches_repeated_experiments() {
    let n_exp = 200;
    let experiments: Vec<PointAnalysis> =
        (0..n_exp).map(|e| analyze_ou(1, 80_000, 1.0, 500.0, 9_000 + e as u64)).collect();
    assert_eq!(experiments[0].error_method, ErrorMethod::BlockJackknife { n_blocks: 16, block_len: 5000 });
    assert!(experiments[0].warnings.is_empty(), "{:?}", experiments[0].warnings);
    let tol = tolerance(n_exp, 16);
    for ((ratio, spread), name) in jackknife_vs_spread(&experiments).into_iter().zip(["tau0", "c0_fit", "c0_raw"]) {
        eprintln!("{name}: ratio {ratio:.3} spread {spread:.4} tol {tol:.3}");
        assert!(
            (ratio - 1.0).abs() < tol,
            "{name}: block jackknife / spread = {ratio:.3} (spread {spread:.4}), tol {tol:.3}"
        );
    }
}

/// Per-lag errors: at every lag the jackknife error of C(l) agrees with the
/// Bartlett-type variance of a time-averaged complex OU correlation,
/// var C(l) = A^2 / (2 T) [tau0 + (2 l + tau0) exp(-2 l / tau0)] for total
/// time T (the Gaussian fourth moment of Re W(t) W*(t + l), integrated over
/// the origin separation). Checked in the rms over lags 0..3 tau0, within
/// 3 / sqrt(2 (G - 1)) relative with G = 8 runs (one experiment).
#[test]
fn per_lag_error_matches_gaussian_theory() {
    let (n_runs, n, tau0, amp) = (8, 40_000, 1.0, 100.0);
    let a = analyze_ou(n_runs, n, tau0, amp, 123);
    let total_time = (n_runs * n) as f64 * DT;
    let lags = (3.0 * tau0 / DT) as usize;
    let mut ratio_sq = 0.0;
    for l in 0..=lags {
        let s = l as f64 * DT;
        let var = amp * amp / (2.0 * total_time) * (tau0 + (2.0 * s + tau0) * (-2.0 * s / tau0).exp());
        ratio_sq += a.correlation_err[l].powi(2) / var;
    }
    let ratio = (ratio_sq / (lags + 1) as f64).sqrt();
    eprintln!("per-lag ratio {ratio:.3}");
    let tol = CALIBRATION_Z / (2.0 * (n_runs as f64 - 1.0)).sqrt();
    assert!((ratio - 1.0).abs() < tol, "per-lag jackknife / theory = {ratio:.3}, tol {tol:.3}");
    assert_eq!(a.n_pairs[0], (n_runs * n) as u64);
    assert_eq!(a.n_pairs[10], (n_runs * (n - 10)) as u64);
}
