//! Mode pooling and the estimators (issue 14) on synthetic data with known
//! answers. Seeds are fixed, so every run of these tests sees the same
//! numbers; each tolerance is derived from the statistics in its test.

mod common;

use common::{complex_ou, mean_std};
use granflux_analysis::fit::{FitWindow, fit_exponential, integrated_time, weighted_decay_time};
use granflux_analysis::pipeline::{
    AnalysisConfig, Estimator, MODE_CHECK_QUANTITIES, Modes, PointAnalysis, RunSeries, analyze_point,
};
use granflux_analysis::transport::PointParams;

const DT: f64 = 0.1;
const TAU0: f64 = 1.0;
const AMPLITUDE: f64 = 500.0;

/// `n_runs` runs whose x mode is a complex OU process and whose y mode is
/// rho times it plus sqrt(1 - rho^2) times an independent one: both modes
/// are OU with the same C(l) = A exp(-l dt / tau0), and their equal-time
/// cross-correlation is rho. Analysed with both modes pooled.
fn analyze_pair(n_runs: usize, n: usize, rho: f64, seed: u64) -> PointAnalysis {
    let runs: Vec<[Vec<f64>; 4]> = (0..n_runs)
        .map(|r| {
            let s = seed.wrapping_mul(1000).wrapping_add(2 * r as u64);
            let (xr, xi) = complex_ou(n, DT, TAU0, AMPLITUDE, s);
            let (zr, zi) = complex_ou(n, DT, TAU0, AMPLITUDE, s + 1);
            let mix = |a: &[f64], b: &[f64]| -> Vec<f64> {
                a.iter().zip(b).map(|(a, b)| rho * a + (1.0 - rho * rho).sqrt() * b).collect()
            };
            let (yr, yi) = (mix(&xr, &zr), mix(&xi, &zi));
            [xr, xi, yr, yi]
        })
        .collect();
    let ones = vec![1.0; n];
    let series: Vec<RunSeries<'_>> = runs
        .iter()
        .map(|[xr, xi, yr, yi]| RunSeries { w_re: xr, w_im: xi, wy_re: yr, wy_im: yi, temperature: &ones, extra: &[] })
        .collect();
    // N = 2 A makes c_raw = C(0) / A: 1 in expectation.
    let params = PointParams::new((2.0 * AMPLITUDE) as usize, 0.01, 0.0).unwrap();
    let cfg = AnalysisConfig::new(DT, params);
    assert_eq!(cfg.modes, Modes::Both, "both modes are the default");
    analyze_point(&series, &cfg).unwrap()
}

fn rms(xs: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = xs.collect();
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// Tolerance for rms(jackknife error) / spread with E experiments of G
/// groups (as in synthetic.rs): sample spread relative error
/// 1 / sqrt(2 (E - 1)), mean squared jackknife error 1 / sqrt(2 E (G - 1));
/// [`Z`] combined standard deviations.
fn calibration_tolerance(e: usize, g: usize) -> f64 {
    let (e, g) = (e as f64, g as f64);
    Z * (1.0 / (2.0 * (e - 1.0)) + 1.0 / (2.0 * e * (g - 1.0))).sqrt()
}

/// Standard deviations allowed in every pooling check. The two-sided normal
/// tail beyond 4.8 is 1.6e-6; the two pooling tests make 28 checks, so a
/// fresh draw of seeds fails correct code with probability < 5e-5 (union
/// bound). The seeds are fixed: on a given tree the outcome is the same every
/// run. 200 experiments keep the bounds tight enough to have teeth (the
/// calibration tolerance is 0.26; each is printed).
const Z: f64 = 4.8;

/// Experiments of the pooling checks.
const EXPERIMENTS: usize = 200;

/// Checks, over E experiments of G runs with modes correlated by rho:
/// (a) the jackknife over runs of the pooled estimate is calibrated against
///     the spread of repeated experiments (so a correlation between the
///     modes is accounted for: each group holds both modes of its run);
/// (b) the mean jackknife correlation of the x-only and y-only estimates is
///     rho^2 (for Gaussian modes, the estimates of any lag sum correlate as
///     |E[W_x W_y*]|^2 / A^2 = rho^2, and smooth functions of them inherit it
///     to first order);
/// (c) the pooled error over the single-mode error is sqrt((1 + rho^2) / 2).
fn check_pooling(rho: f64, seed: u64) {
    let (e, g) = (EXPERIMENTS, 8);
    let experiments: Vec<PointAnalysis> = (0..e).map(|k| analyze_pair(g, 20_000, rho, seed + k as u64)).collect();
    let r_expected = rho * rho;
    let ratio_expected = ((1.0 + r_expected) / 2.0).sqrt();
    // (a) calibration of the pooled error, for each route.
    let tol = calibration_tolerance(e, g);
    for est in [Estimator::Paper, Estimator::Raw, Estimator::Weighted, Estimator::Integral] {
        for (name, pick) in [
            ("nu_tilde", (|a: &PointAnalysis, est| a.route(est).nu_tilde) as fn(&PointAnalysis, Estimator) -> _),
            ("c", |a, est| a.route(est).c),
        ] {
            let values: Vec<f64> = experiments.iter().map(|a| pick(a, est).value).collect();
            let (_, spread) = mean_std(&values);
            let ratio = rms(experiments.iter().map(|a| pick(a, est).err)) / spread;
            eprintln!("rho {rho} {} {name}: jackknife / spread {ratio:.3} (tol {tol:.3})", est.name());
            // c is identically 1 for the raw route only in expectation; all
            // three have a spread here (C(0) fluctuates).
            assert!((ratio - 1.0).abs() < tol, "rho {rho}, {} {name}: jackknife / spread {ratio:.3}", est.name());
        }
    }
    for (q, name) in MODE_CHECK_QUANTITIES.iter().enumerate() {
        let checks: Vec<_> = experiments.iter().map(|a| a.mode_check.expect("both modes give a mode check")).collect();
        // (b) The jackknife correlation of G groups scatters by about
        // (1 - r^2) / sqrt(G - 1) per experiment, so its mean over E by
        // (1 - r^2) / sqrt(E (G - 1)); a sample correlation is biased low by
        // about r (1 - r^2) / (2 G). Bound: [`Z`] standard deviations plus
        // that bias.
        let r_mean = checks.iter().map(|m| m.correlation[q]).sum::<f64>() / e as f64;
        let one_minus = 1.0 - r_expected;
        let tol_r = Z * one_minus / ((e * (g - 1)) as f64).sqrt() + r_expected * one_minus / (2.0 * g as f64);
        eprintln!("rho {rho} {name}: mode correlation {r_mean:.3} (expected {r_expected:.3} +- {tol_r:.3})");
        assert!((r_mean - r_expected).abs() < tol_r, "rho {rho} {name}: mode correlation {r_mean:.3}");
        // (c) The ratio of rms errors, pooled over x-only. Each rms error over
        // E experiments of G groups has relative error 1 / sqrt(2 E (G - 1));
        // treating the two as independent (they are positively correlated,
        // which only narrows the ratio), the ratio's relative error is
        // 1 / sqrt(E (G - 1)); bound: [`Z`] of those.
        let pooled = rms(experiments.iter().map(|a| {
            let i = [a.nu_tilde.err, a.c.err, a.c_raw.err, a.c_int.err];
            i[q]
        }));
        let single = rms(checks.iter().map(|m| m.x[q].err));
        let ratio = pooled / single;
        let tol_ratio = Z * ratio_expected / ((e * (g - 1)) as f64).sqrt();
        eprintln!(
            "rho {rho} {name}: pooled / single error {ratio:.3} (expected {ratio_expected:.3} +- {tol_ratio:.3})"
        );
        assert!((ratio - ratio_expected).abs() < tol_ratio, "rho {rho} {name}: pooled / single {ratio:.3}");
    }
}

/// Independent modes: pooling halves the variance (error x 1/sqrt(2)).
#[test]
fn pooling_independent_modes_gains_sqrt_two() {
    check_pooling(0.0, 31_000);
}

/// Strongly correlated modes (rho = 0.8, estimate correlation 0.64): the
/// gain shrinks to sqrt(0.82) = 0.91 and the jackknife still says so.
#[test]
fn pooling_correlated_modes_keeps_the_error_calibrated() {
    check_pooling(0.8, 47_000);
}

/// The integral route on an OU process (a pure exponential): tau_int is
/// tau0 and nu~_int is nu~. The mean of tau_int over 200 experiments must
/// lie within 4 standard errors of the mean (spread / sqrt(E)) plus the
/// trapezoid bias (dt / tau0)^2 / 12 = 8e-4 of tau0 (two-sided t_199 tail
/// beyond 4: 9e-5 for a fresh draw of seeds; with 40 experiments, t_39's
/// was 3e-4).
#[test]
fn integral_route_recovers_tau0_of_an_exponential() {
    let e = EXPERIMENTS;
    let experiments: Vec<PointAnalysis> = (0..e).map(|k| analyze_pair(4, 20_000, 0.0, 5_000 + k as u64)).collect();
    let values: Vec<f64> = experiments.iter().map(|a| a.tau_int.value).collect();
    let (mean, spread) = mean_std(&values);
    let tol = 4.0 * spread / (e as f64).sqrt() + (DT / TAU0).powi(2) / 12.0 * TAU0;
    eprintln!("tau_int mean {mean:.5} spread {spread:.5} tol {tol:.5}");
    assert!((mean - TAU0).abs() < tol, "tau_int {mean} vs tau0 {TAU0} (tol {tol})");
    // It is a different estimator from the fitted tau0 (sums of C, not a
    // slope of ln C), with an error of the same order.
    let fit_spread = mean_std(&experiments.iter().map(|a| a.tau0.value).collect::<Vec<_>>()).1;
    eprintln!("spread tau_int {spread:.5} tau0 fit {fit_spread:.5}");
    assert!(spread < 3.0 * fit_spread && fit_spread < 3.0 * spread);
}

/// Rates l1, l2, C(0) and the lag step of the flat-started correlation.
const FLAT_START: (f64, f64, f64, f64) = (20.0, 1.0, 500.0, 0.01);

/// C(t) = C0 (l1 e^{-l2 t} - l2 e^{-l1 t}) / (l1 - l2) at 2000 lags of
/// [`FLAT_START`] (see the integral test for what it models).
fn flat_start_correlation() -> Vec<f64> {
    let (l1, l2, c0, dt) = FLAT_START;
    (0..2000)
        .map(|k| {
            let t = k as f64 * dt;
            c0 * (l1 * (-l2 * t).exp() - l2 * (-l1 * t).exp()) / (l1 - l2)
        })
        .collect()
}

/// A correlation with a flat start, as at finite k~ (the short-time decay is
/// slower than exponential): C(t) = C0 (l1 e^{-l2 t} - l2 e^{-l1 t}) /
/// (l1 - l2), the correlation of white noise through two low-pass filters of
/// rates l1 > l2. Exactly: C'(0) = 0, the tail is C0 l1 / (l1 - l2) e^{-l2 t},
/// so the fitted amplitude overestimates C(0) by l1 / (l1 - l2) (this is the
/// paper's estimator's bias: +5.3 % with l1 = 20 l2), while
/// int C / C(0) = 1 / l1 + 1 / l2 exactly, and the integral route recovers
/// it. Tolerance 1e-3 relative: within the 0.8..0.2 window the fast term is
/// below l2 / (l1 - l2) e^{-l1 t_first} = 3.5e-4 of C, which bounds the
/// fit's error in the tail amplitude (the tail is ~1/5 of the integral), and
/// the trapezoid error is O(dt^2) with C'(0) = 0 (dt = 0.01: below 1e-5).
#[test]
fn integral_route_is_exact_on_a_flat_start_where_the_fit_is_biased() {
    let (l1, l2, c0, dt) = FLAT_START;
    let c = flat_start_correlation();
    let fit = fit_exponential(&c, dt, &FitWindow::default()).unwrap();
    let tau_int = integrated_time(&c, dt, &fit);
    let exact = 1.0 / l1 + 1.0 / l2;
    eprintln!("tau_int {tau_int:.6} exact {exact:.6}; tau0 fit {:.6}; C0 fit / C(0) {:.6}", fit.tau0, fit.c0_fit / c0);
    assert!((tau_int / exact - 1.0).abs() < 1e-3, "tau_int {tau_int} vs {exact}");
    assert!((fit.tau0 * l2 - 1.0).abs() < 1e-3, "the fit sees the slow tail: tau0 {}", fit.tau0);
    let bias = l1 / (l1 - l2);
    assert!((fit.c0_fit / c0 / bias - 1.0).abs() < 1e-3, "fitted C0 / C(0) {} vs {bias}", fit.c0_fit / c0);
}

/// The weighted route on an OU process (a pure exponential, so both fits
/// estimate the same tau0): (a) the mean of its tau0 over 200 experiments
/// lies within 4 standard errors of the true tau0 (two-sided t_199 tail beyond
/// 4: 9e-5 for a fresh draw of seeds); (b) its jackknife error is calibrated
/// against the spread (tolerance as in the pooling checks); (c) it is the
/// more precise of the two: the ratio of the spreads of the weighted and the
/// unweighted tau0, with its delete-one jackknife error over the experiments
/// (the two estimates are paired, so their correlation is in it), is below 1
/// by more than [`Z`] of those errors. For an exponential the relative error
/// of ln C grows as 1 / C across the window (Bartlett), which the weights
/// undo; how much that buys depends on the window and tau0 / dt, so only the
/// sign is asserted, not a size.
#[test]
fn weighted_route_recovers_tau0_with_less_error_than_the_unweighted_fit() {
    let (e, g) = (EXPERIMENTS, 4);
    let experiments: Vec<PointAnalysis> = (0..e).map(|k| analyze_pair(g, 20_000, 0.0, 7_000 + k as u64)).collect();
    let w: Vec<f64> = experiments.iter().map(|a| a.tau0_w.value).collect();
    let u: Vec<f64> = experiments.iter().map(|a| a.tau0.value).collect();
    let (mean, spread) = mean_std(&w);
    let tol = 4.0 * spread / (e as f64).sqrt();
    eprintln!("weighted tau0 mean {mean:.5} spread {spread:.5} tol {tol:.5}");
    assert!((mean - TAU0).abs() < tol, "weighted tau0 {mean} vs {TAU0} (tol {tol})");
    let calibration = rms(experiments.iter().map(|a| a.tau0_w.err)) / spread;
    let tol_cal = calibration_tolerance(e, g);
    eprintln!("weighted tau0: jackknife / spread {calibration:.3} (tol {tol_cal:.3})");
    assert!((calibration - 1.0).abs() < tol_cal, "weighted tau0: jackknife / spread {calibration:.3}");
    let ratio_of = |skip: Option<usize>| -> f64 {
        let keep = |xs: &[f64]| -> Vec<f64> {
            xs.iter().enumerate().filter(|(k, _)| Some(*k) != skip).map(|(_, x)| *x).collect()
        };
        mean_std(&keep(&w)).1 / mean_std(&keep(&u)).1
    };
    let ratio = ratio_of(None);
    let loo: Vec<f64> = (0..e).map(|k| ratio_of(Some(k))).collect();
    let loo_mean = loo.iter().sum::<f64>() / e as f64;
    let ratio_err = ((e as f64 - 1.0) / e as f64 * loo.iter().map(|r| (r - loo_mean).powi(2)).sum::<f64>()).sqrt();
    eprintln!("spread weighted / unweighted tau0: {ratio:.4} +- {ratio_err:.4}");
    assert!(ratio + Z * ratio_err < 1.0, "weighted / unweighted spread {ratio:.4} +- {ratio_err:.4}");
}

/// The weighted fit on the flat-started correlation of the integral test:
/// inside the 0.8..0.2 window the fast term is below 3.5e-4 of C, so the
/// weighted fit sees the slow tail as the unweighted one does: tau0 within
/// 1e-3 of 1 / l2 (the weights only move the fit towards the start of the
/// window, where the fast term is largest, and it is still below 3.5e-4).
#[test]
fn weighted_fit_sees_the_slow_tail_of_a_flat_start() {
    let (_, l2, _, dt) = FLAT_START;
    let c = flat_start_correlation();
    let fit = fit_exponential(&c, dt, &FitWindow::default()).unwrap();
    let tau0_w = weighted_decay_time(&c, dt, &fit).unwrap();
    eprintln!("tau0 weighted {tau0_w:.6}, unweighted {:.6}", fit.tau0);
    assert!((tau0_w * l2 - 1.0).abs() < 1e-3, "weighted tau0 {tau0_w}");
}
