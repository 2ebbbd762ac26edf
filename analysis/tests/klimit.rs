//! Calibration of the k -> 0 limit (`granflux_analysis::klimit`) on
//! synthetic (N, shell) designs with a known k dependence, curvature
//! included (issue 28, control 5a).
//!
//! The design is the one the sweeps use: N = 1000, 2000, 3000 at
//! n sigma^2 = 0.01 (k~^2 = 4 pi^2 / (0.01 N) = 3.95, 1.97, 1.32 for the
//! first shell) times the occupied shells 1, 2, 4, 5, 8, cut at
//! k~^2 <= 12. Each point gets Gaussian noise of a known error; 2000
//! experiments per truth.

use granflux_analysis::klimit::{KModel, KPoint, k_limit};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;

const EXPERIMENTS: usize = 2000;
const K2_MAX: f64 = 12.0;

/// N_c at alpha = 0.8, n sigma^2 = 0.01 (first Sonine; `granflux theory`).
const N_CRITICAL: f64 = 3704.8;

/// (k~^2, N / N_c) of every point of the design.
fn design() -> Vec<(f64, f64)> {
    let mut points = Vec::new();
    for n in [1000.0, 2000.0, 3000.0] {
        for s in [1.0, 2.0, 4.0, 5.0, 8.0] {
            points.push((4.0 * std::f64::consts::PI.powi(2) / (0.01 * n) * s, n / N_CRITICAL));
        }
    }
    points
}

/// (coverage of the total error, coverage of twice the total error,
/// coverage of the linear form's statistical error alone), for a truth
/// y(k~^2, N / N_c) whose limit is y(0, 0).
/// Points without their box (N / N_c = 0): the forms in k alone.
fn run(truth: impl Fn(f64) -> f64, seed: u64) -> (f64, f64, f64) {
    run_with(|k, _| truth(k), seed, false)
}

/// Points with their box: the joint (N, k) forms are fitted too.
fn run_joint(truth: impl Fn(f64, f64) -> f64, seed: u64) -> (f64, f64, f64) {
    run_with(truth, seed, true)
}

fn run_with(truth: impl Fn(f64, f64) -> f64, seed: u64, with_box: bool) -> (f64, f64, f64) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let design: Vec<(f64, f64)> = design().into_iter().map(|(k, b)| (k, if with_box { b } else { 0.0 })).collect();
    let (mut covered, mut pull2, mut line_covered) = (0usize, 0.0, 0usize);
    let a = truth(0.0, 0.0);
    for _ in 0..EXPERIMENTS {
        let points: Vec<KPoint> = design
            .iter()
            .map(|&(k, box_ratio)| {
                // Errors grow with k~^2 as the real ones do (fewer pairs in
                // a faster-decaying correlation's window).
                let err = 0.008 * (1.0 + 0.05 * k);
                let noise: f64 = StandardNormal.sample(&mut rng);
                KPoint { k2: k, value: truth(k, box_ratio) + err * noise, err, box_ratio }
            })
            .collect();
        let limit = k_limit(&points, K2_MAX).unwrap();
        let pull = (limit.value - a) / limit.total_err;
        covered += usize::from(pull.abs() <= 1.0);
        pull2 += usize::from(pull.abs() <= 2.0) as f64;
        let line = limit.fits.iter().find(|f| f.model == KModel::Linear).unwrap();
        line_covered += usize::from((line.intercept.value - a).abs() <= line.intercept.err);
    }
    let n = EXPERIMENTS as f64;
    (covered as f64 / n, pull2 / n, line_covered as f64 / n)
}

/// Coverage of one standard error is 0.683 for calibrated Gaussian errors;
/// over 2000 experiments its binomial standard error is 0.0104, so 3 of them
/// below 0.683 is 0.652. Two standard errors cover 0.954 (binomial error
/// 0.0047: at least 0.940). Errors so wide that even one covers 0.99 would
/// hide real disagreements and fail too. (The RMS pull is not a criterion:
/// a model choice gives the pulls heavier tails than a Gaussian's; two
/// standard errors bound what a reader infers from them.)
fn assert_calibrated(name: &str, (coverage, coverage2, line): (f64, f64, f64)) {
    eprintln!("{name}: coverage {coverage}, at 2 sigma {coverage2}, the line's statistical error {line}");
    assert!((0.652..=0.99).contains(&coverage), "{name}: coverage {coverage} of the total error");
    assert!(coverage2 >= 0.940, "{name}: coverage {coverage2} of twice the total error");
}

#[test]
fn a_straight_truth_is_recovered_with_calibrated_errors() {
    assert_calibrated("line", run(|k| 1.05 + 0.02 * k, 1));
}

#[test]
fn a_curved_truth_is_recovered_within_the_total_error() {
    let curved = |k: f64| 1.10 + 0.04 * k - 0.0025 * k * k;
    let result = run(curved, 2);
    assert_calibrated("quadratic", result);
    // The control that can fail: the line alone with its statistical error
    // (the paper's procedure) misses this truth far more often than 1 in 3.
    assert!(result.2 < 0.5, "the line's statistical error alone covers {} of the experiments", result.2);
}

#[test]
fn a_saturating_truth_is_recovered_within_the_total_error() {
    assert_calibrated("bounded", run(|k| 1.08 + 0.06 * k / (1.0 + 0.25 * k), 3));
}

/// A truth that depends on the box as well as on k (c at fixed k growing
/// with N / N_c, as measured at alpha = 0.8 in MD: e = 0.05 for
/// (N / N_c)^2; REPRODUCTION.md): the joint forms recover the limit with
/// calibrated errors, and the forms in k alone, which the same data would
/// otherwise leave to choose, fail chi^2 or miss.
#[test]
fn a_box_dependent_truth_is_recovered_by_the_joint_forms() {
    let truth = |k: f64, b: f64| 1.12 - 0.0077 * k + 0.05 * b * b;
    let result = run_joint(truth, 4);
    assert_calibrated("box", result);
    assert!(result.2 < 0.5, "the line in k alone covers {} of the experiments", result.2);
}

/// Truths without a box term keep their calibration when the points carry
/// their box (the joint forms are then fitted too and widen the model error
/// only as far as the data allow them).
#[test]
fn truths_in_k_alone_stay_calibrated_with_the_joint_forms_fitted() {
    assert_calibrated("line, joint forms fitted", run_joint(|k, _| 1.05 + 0.02 * k, 5));
    assert_calibrated("quadratic, joint forms fitted", run_joint(|k, _| 1.10 + 0.04 * k - 0.0025 * k * k, 6));
}
