//! Physics checks of the whole analysis on event-driven MD (docs/physics.md
//! section 5): equipartition for elastic disks, and the FDR violation c > 1
//! at alpha = 0.8. Meant for release builds (`cargo test --release`); a debug
//! build runs the same checks on a quarter of the data, which they are
//! designed to survive (the bounds scale with the measured error bars).

use granflux_analysis::pipeline::{AnalysisConfig, Modes, Normalization, PointAnalysis, RunSeries, analyze_point};
use granflux_analysis::theory;
use granflux_analysis::transport::PointParams;
use granflux_engine::md::{MdConfig, MdEngine};
use granflux_engine::{RunPlan, SampleBuffer, run};

const N: usize = 1000;
const DENSITY: f64 = 0.01;
const DT: f64 = 0.1;
/// Independent runs per point (the jackknife groups): 24, so that the
/// jackknife error has 23 degrees of freedom and the bounds below are tails
/// of t_23 (with 6 runs, t_5's heavy tails made a 3-error bound fail 3 % of
/// fresh trajectories).
const RUNS: usize = 24;
/// Jackknife errors allowed in the equipartition checks (t_23 tails).
const Z_EQUIPARTITION: f64 = 5.5;
/// Runs of the FDR-violation test: twice as many, for the margin derived there.
const RUNS_FDR: usize = 48;
/// Data per run: 4x less in debug builds, where MD is ~4x slower.
const SCALE: f64 = if cfg!(debug_assertions) { 0.25 } else { 1.0 };
/// Significance (in jackknife standard errors) demanded of c - 1 at
/// alpha = 0.8. With a quarter of the data the error doubles, so a debug
/// build asks for half the significance of the same effect.
const Z_FDR: f64 = if cfg!(debug_assertions) { 1.0 } else { 2.0 };

struct Runs {
    series: Vec<granflux_engine::Sample>,
    n_runs: usize,
    n_samples: usize,
}

/// `n_runs` independent MD runs (seeds seed0..), each relaxed 50 collisions
/// per particle, then sampled every 0.1 t* for `duration` t*.
fn simulate(alpha: f64, n_runs: usize, duration: f64, seed0: u64) -> Runs {
    let omega0 = theory::omega0(alpha);
    let plan = RunPlan { relax_collisions_per_particle: 50.0, duration, sample_interval: DT };
    let mut series = Vec::new();
    let mut n_samples = 0;
    for r in 0..n_runs {
        let cfg = MdConfig::new(N, DENSITY, alpha, omega0, seed0 + r as u64).unwrap();
        let mut engine = MdEngine::new(&cfg).unwrap();
        let mut buf = SampleBuffer::default();
        run(&mut engine, &plan, &mut buf).unwrap();
        n_samples = buf.samples.len();
        series.extend(buf.samples);
    }
    Runs { series, n_runs, n_samples }
}

fn analyze(runs: &Runs, alpha: f64, normalization: Normalization) -> PointAnalysis {
    let col = |f: fn(&granflux_engine::Sample) -> f64| -> Vec<f64> { runs.series.iter().map(f).collect() };
    let (w_re, w_im, wy_re, wy_im, temp) =
        (col(|s| s.w_re), col(|s| s.w_im), col(|s| s.wy_re), col(|s| s.wy_im), col(|s| s.temperature));
    let n = runs.n_samples;
    let series: Vec<RunSeries<'_>> = (0..runs.n_runs)
        .map(|r| {
            let s = r * n..(r + 1) * n;
            RunSeries {
                w_re: &w_re[s.clone()],
                w_im: &w_im[s.clone()],
                wy_re: &wy_re[s.clone()],
                wy_im: &wy_im[s.clone()],
                temperature: &temp[s],
                extra: &[],
            }
        })
        .collect();
    let mut cfg = AnalysisConfig::new(DT, PointParams::new(N, DENSITY, theory::omega0(alpha)).unwrap());
    cfg.normalization = normalization;
    // Both transverse modes: statistically equivalent, sqrt(2) smaller errors.
    cfg.modes = Modes::Both;
    analyze_point(&series, &cfg).unwrap()
}

fn report(label: &str, a: &PointAnalysis) {
    eprintln!(
        "{label}: runs {} tau0 {:.4}+-{:.4} c_raw {:.4}+-{:.4} c {:.4}+-{:.4} nu {:.4}+-{:.4} T {:.4}+-{:.4}",
        a.n_runs,
        a.tau0.value,
        a.tau0.err,
        a.c_raw.value,
        a.c_raw.err,
        a.c.value,
        a.c.err,
        a.nu_tilde.value,
        a.nu_tilde.err,
        a.temperature_mean.value,
        a.temperature_mean.err
    );
}

/// Elastic disks obey equipartition: <|W|^2> = N <v_y^2> = N T / m, so
/// c_raw = 2 C(0) / N = T / T0 with the v_th(0) normalisation and exactly 1
/// (up to O(1/N) from momentum conservation) with the measured one. With the
/// v_th(0) normalisation each run's T is its random initial energy
/// (relative spread 1 / sqrt(N) = 3 %), an error the jackknife over runs
/// includes. Bound: [`Z_EQUIPARTITION`] jackknife standard errors, plus a
/// check that the error is below 5 % so the test can fail. The two-sided
/// t_23 tail beyond 5.5 is 1.4e-5 per check; six checks (pooled, mode x,
/// mode y; two normalisations) make < 1e-4 for a fresh set of trajectories
/// (e.g. after an engine change). The seeds are fixed, so on a given tree
/// the outcome never changes.
#[test]
fn elastic_md_obeys_equipartition() {
    let runs = simulate(1.0, RUNS, 75.0 * SCALE, 101);
    for normalization in [Normalization::T0, Normalization::Measured] {
        let a = analyze(&runs, 1.0, normalization);
        report(&format!("alpha 1, {}", normalization.name()), &a);
        assert!(a.c_raw.err < 0.05, "c_raw error {} too large to test", a.c_raw.err);
        assert!(
            (a.c_raw.value - 1.0).abs() < Z_EQUIPARTITION * a.c_raw.err,
            "c_raw {} +- {}",
            a.c_raw.value,
            a.c_raw.err
        );
        // The integral route's c is 2 C(0) / (N (1 + omega0 tau_int)): with
        // omega0 = 0 it is the raw C(0)'s, so it obeys equipartition too
        // (the same numbers, delete-one values included).
        assert_eq!((a.c_int.value, a.c_int.err), (a.c_raw.value, a.c_raw.err));
        // Each mode alone obeys it as well (both are pooled by default),
        // within the same bound.
        let m = a.mode_check.expect("both modes give a mode check");
        for (label, e) in [("x", m.x[2]), ("y", m.y[2])] {
            assert!((e.value - 1.0).abs() < Z_EQUIPARTITION * e.err, "c_raw of mode {label}: {} +- {}", e.value, e.err);
        }
    }
}

/// At alpha = 0.8 the noise amplitude violates the FDR: c > 1 (the paper
/// finds about 12 % at N -> infinity; at N = 1000 we measure c_raw ~ 1.13
/// with v_th(0) and ~ 1.15 with the measured T). Checked on c from the raw
/// C(0) with both normalisations: at least [`Z_FDR`] jackknife standard
/// errors above 1. 24 runs of 150 t* gave c_raw - 1 = 0.108 +- 0.021 (v_th(0)
/// normalisation), a margin of 5.2 errors; 48 runs gave 0.084 +- 0.013, 6.4
/// errors (8.0 with the measured T). The bound fails when the t_47-distributed
/// error of the estimate falls below -(6.4 - 2) = -4.4 errors: 4e-5 for a
/// fresh set of trajectories (e.g. after an engine change; the two checks
/// share their trajectories). The seeds are fixed, so on a given tree the
/// outcome never changes.
#[test]
fn inelastic_md_violates_fdr() {
    let runs = simulate(0.8, RUNS_FDR, 150.0 * SCALE, 201);
    for normalization in [Normalization::T0, Normalization::Measured] {
        let a = analyze(&runs, 0.8, normalization);
        report(&format!("alpha 0.8, {}", normalization.name()), &a);
        assert!(a.c_raw.value - 1.0 > Z_FDR * a.c_raw.err, "c_raw {} +- {}", a.c_raw.value, a.c_raw.err);
    }
}
