//! Numerical stability: strongly inelastic MD, the collapse
//! guard, alpha = 1 exactly, sizes near the critical size, DSMC dt
//! convergence. The long runs (10^9 collisions) are commands recorded in
//! STABILITY.md; these are their fast siblings (each a few seconds in
//! release mode).

use std::ops::ControlFlow;

use granflux_engine::dsmc::{CollisionScheme, DsmcConfig, DsmcEngine, DsmcStats};
use granflux_engine::md::{MdConfig, MdEngine};
use granflux_engine::{Engine, EngineError, RunPlan, Sample, SampleBuffer, run};

const DENSITY: f64 = 0.01;

fn a2(alpha: f64) -> f64 {
    16.0 * (1.0 - alpha) * (1.0 - 2.0 * alpha * alpha)
        / (57.0 - 25.0 * alpha + 30.0 * alpha * alpha - 30.0 * alpha.powi(3))
}

/// omega0 = zeta_H(0) / 2 in 1/t* (docs/physics.md (2.12), (2.13)).
fn omega0(alpha: f64) -> f64 {
    0.5 * (1.0 - alpha * alpha) * (std::f64::consts::PI / 2.0).sqrt() * (1.0 + 3.0 * a2(alpha) / 16.0)
}

/// Critical size N_c = (2 pi)^2 nu~ / (n sigma^2 omega0) (docs/physics.md
/// section 6: shear stability needs nu~ k~^2 > omega0 with
/// k~ = 2 pi / sqrt(N n)), standard first Sonine eta*; duplicated from
/// granflux-analysis so the engine's tests do not depend on it.
fn n_critical(alpha: f64) -> f64 {
    let a2 = a2(alpha);
    let zeta = (1.0 - alpha * alpha) * (1.0 + 3.0 * a2 / 16.0) / 2.0;
    let nu_eta = (7.0 - 3.0 * alpha) * (1.0 + alpha) * (1.0 - a2 / 32.0) / 8.0;
    let eta = 1.0 / (nu_eta - zeta / 2.0);
    let nu = eta / (2.0 * (2.0 * std::f64::consts::PI).sqrt());
    (2.0 * std::f64::consts::PI).powi(2) * nu / (DENSITY * omega0(alpha))
}

/// Enskog chi for hard disks (Henderson).
fn chi(density: f64) -> f64 {
    let phi = std::f64::consts::PI * density / 4.0;
    (1.0 - 7.0 * phi / 16.0) / ((1.0 - phi) * (1.0 - phi))
}

fn batch_mean(x: &[f64], n_batches: usize) -> (f64, f64) {
    let len = x.len() / n_batches;
    let means: Vec<f64> = x.chunks_exact(len).map(|c| c.iter().sum::<f64>() / len as f64).collect();
    let m = means.iter().sum::<f64>() / means.len() as f64;
    let var = means.iter().map(|b| (b - m).powi(2)).sum::<f64>() / (means.len() - 1) as f64;
    (m, (var / means.len() as f64).sqrt())
}

fn md(n: usize, density: f64, alpha: f64, seed: u64) -> MdEngine {
    MdEngine::new(&MdConfig::new(n, density, alpha, omega0(alpha), seed).unwrap()).unwrap()
}

/// Every sample a run delivers is finite and inside the homogeneous range
/// (the guard stops a run before it would deliver one outside it).
fn assert_sane(samples: &[Sample], what: &str) {
    for s in samples {
        let finite = [s.w_re, s.w_im, s.wy_re, s.wy_im, s.temperature, s.momentum].iter().all(|x| x.is_finite());
        assert!(finite && (0.1..=10.0).contains(&s.temperature), "{what}: sample {s:?}");
    }
}

/// alpha = 0.5 and 0.3 at the paper's density and N = 1000 (below the
/// critical sizes, N_c = 1970 and 1780): the runs complete. Measured over
/// ~3900 t* (STABILITY.md): T_g = 1.0046 +- 0.0013 (0.5) and 1.0406 +-
/// 0.0016 (0.3), the first-Sonine omega0 being less accurate at strong
/// inelasticity. Over 200 t* the SE is ~0.006, so the band [0.97, 1.08]
/// (at least 5 SE from both measured values) is a real check, and
/// garbage or a collapse would be far outside it. The collision rate per
/// particle per t* must match Enskog, chi sqrt(2 pi T_g) (1 - a2/16) (the
/// first Sonine correction to the mean relative speed) within 3 %: the
/// measured deviation is 0.1 % (0.5) and 0.8 % (0.3), the statistical
/// error ~0.3 %.
#[test]
fn strongly_inelastic_dilute_runs_complete_with_sane_samples() {
    let plan = RunPlan { relax_collisions_per_particle: 20.0, duration: 200.0, sample_interval: 0.5 };
    for alpha in [0.5, 0.3] {
        assert!(1000.0 < n_critical(alpha));
        let mut e = md(1000, DENSITY, alpha, 21);
        let mut buf = SampleBuffer::default();
        let summary = run(&mut e, &plan, &mut buf).unwrap();
        assert_sane(&buf.samples, &format!("alpha = {alpha}"));
        let t: Vec<f64> = buf.samples.iter().map(|s| s.temperature).collect();
        let (t_mean, se) = batch_mean(&t, 10);
        let rate = 2.0 * summary.collisions as f64 / (1000.0 * plan.duration);
        let enskog = chi(DENSITY) * (2.0 * std::f64::consts::PI * t_mean).sqrt() * (1.0 - a2(alpha) / 16.0);
        eprintln!("alpha = {alpha}: T_g = {t_mean:.4} +- {se:.4}, rate {rate:.4} vs Enskog {enskog:.4}");
        assert!((0.97..=1.08).contains(&t_mean), "alpha = {alpha}: T_g = {t_mean}");
        assert!((rate / enskog - 1.0).abs() < 0.03, "alpha = {alpha}: rate {rate} vs {enskog}");
        assert_eq!(e.overlaps(), 0);
        assert_eq!(e.count_overlaps_brute_force(), 0);
        assert!(summary.momentum_max < 1e-12, "momentum {}", summary.momentum_max);
    }
}

/// Runs the plan and returns the error, which must be the collapse guard's,
/// after checking that every sample delivered before it was sane.
fn collapse(mut e: MdEngine, what: &str) -> String {
    let plan = RunPlan { relax_collisions_per_particle: 2.0, duration: 500.0, sample_interval: 0.5 };
    let mut seen = Vec::new();
    let mut observer = |s: &Sample| {
        seen.push(*s);
        ControlFlow::Continue(())
    };
    let err = run(&mut e, &plan, &mut observer).expect_err(what);
    assert_sane(&seen, what);
    assert!(err.is_collapse(), "{what}: {err}");
    let EngineError::Collapse { tau, what: msg } = err else { unreachable!() };
    assert!(tau < 500.0 && msg.contains("largest cell holds"), "{msg}");
    msg
}

/// Where the dilute homogeneous dynamics cannot run, the guard stops the
/// run with the collapse error, quickly and deterministically (same seed,
/// same outcome), in both of its forms:
/// - inelastic collapse: alpha = 0.1 at n sigma^2 = 0.3 collapses within
///   1 t*: the collision count passes 100 times the Enskog rate (measured:
///   over 700 collisions per particle per t* against 5 expected);
/// - lost homogeneity: beyond the critical size (alpha = 0.3, N = 4000 =
///   2.2 N_c; alpha = 0.8, N = 6000 = 1.6 N_c) shear and clusters grow,
///   the disks outside the clusters heat as e^{2 omega0 tau}, and T_g
///   leaves [0.1, 10] T0 (measured at tau = 15 and about 100 t*).
#[test]
fn beyond_the_dilute_homogeneous_regime_the_guard_stops_the_run() {
    let msg = collapse(md(400, 0.3, 0.1, 1), "alpha = 0.1, density 0.3");
    assert!(msg.contains("times the Enskog rate"), "{msg}");
    // At alpha = 0.3 the clusters that grow beyond N_c can also push the
    // collision rate past the Enskog guard before T_g leaves its range:
    // which form fires first depends on the trajectory (seen: T_g form with
    // one rounding of the pair arithmetic, rate form with another), and both
    // are this regime's clustering. At alpha = 0.8 the T_g form fired with
    // both roundings.
    for (n, alpha, forms) in [
        (4000, 0.3, &["homogeneous state is lost", "times the Enskog rate"][..]),
        (6000, 0.8, &["homogeneous state is lost"][..]),
    ] {
        assert!(n as f64 > 1.5 * n_critical(alpha));
        let msg = collapse(md(n, DENSITY, alpha, 1), &format!("N = {n}, alpha = {alpha}"));
        assert!(forms.iter().any(|f| msg.contains(f)), "expected one of {forms:?}: {msg}");
    }
}

/// Just below the critical size at alpha = 0.8 (N = 3500 = 0.94 N_c,
/// N_c = 3700) the transverse mode is strongly enhanced and slow, but the
/// gas stays homogeneous: the run completes with sane samples and T_g
/// within 10 % of T0 (measured 1.02 to 1.08 at 60 t* intervals: the
/// enhanced mode carries extra kinetic energy).
#[test]
fn just_below_the_critical_size_runs_fine() {
    let n = 3500;
    let ratio = n as f64 / n_critical(0.8);
    assert!((0.9..1.0).contains(&ratio), "N / N_c = {ratio}");
    let mut e = md(n, DENSITY, 0.8, 3);
    let plan = RunPlan { relax_collisions_per_particle: 10.0, duration: 120.0, sample_interval: 0.5 };
    let mut buf = SampleBuffer::default();
    run(&mut e, &plan, &mut buf).unwrap();
    assert_sane(&buf.samples, "N = 3500");
    let t = buf.samples.iter().map(|s| s.temperature).sum::<f64>() / buf.samples.len() as f64;
    assert!((0.9..1.1).contains(&t), "T_g = {t}");
    assert_eq!(e.overlaps(), 0);
}

/// alpha = 1 exactly (omega0 = 0): no energy is lost at all (the
/// restitution factor is exactly 1, the loss factor exactly 0), the
/// temperature is constant up to rounding (each collision changes the
/// energy by a few ulps: a random walk of ~sqrt(3e5) 1e-16 ~ 1e-13;
/// bound 1e-11) and nothing overlaps.
#[test]
fn alpha_one_exactly_conserves_energy() {
    let mut e = md(500, DENSITY, 1.0, 8);
    assert_eq!(omega0(1.0), 0.0);
    let e0 = e.kinetic_energy_per_particle();
    let plan = RunPlan { relax_collisions_per_particle: 0.0, duration: 400.0, sample_interval: 1.0 };
    let mut buf = SampleBuffer::default();
    let summary = run(&mut e, &plan, &mut buf).unwrap();
    assert!(summary.collisions > 200_000);
    assert_eq!(e.energy_dissipated(), 0.0);
    let t0 = buf.samples[0].temperature;
    for s in &buf.samples {
        assert!(((s.temperature - t0) / t0).abs() < 1e-11, "T_g {} vs {t0}", s.temperature);
    }
    assert!(((e.kinetic_energy_per_particle() - e0) / e0).abs() < 1e-11);
    assert_eq!(e.overlaps(), 0);
    assert_eq!(e.count_overlaps_brute_force(), 0);
}

fn dsmc_steady(scheme: CollisionScheme, dt: f64, seed: u64) -> (f64, f64, DsmcStats) {
    let alpha = 0.8;
    let cfg = DsmcConfig::new(1000, DENSITY, alpha, omega0(alpha), seed, 10.0, 1, dt, scheme).unwrap();
    let mut e = DsmcEngine::new(&cfg).unwrap();
    let plan = RunPlan { relax_collisions_per_particle: 20.0, duration: 120.0, sample_interval: 0.3 };
    granflux_engine::relax(&mut e, &plan).unwrap();
    let before = e.stats();
    let mut buf = SampleBuffer::default();
    run(&mut e, &plan, &mut buf).unwrap();
    let t: Vec<f64> = buf.samples.iter().map(|s| s.temperature).collect();
    let (m, se) = batch_mean(&t, 12);
    (m, se, e.stats().since(&before))
}

/// DSMC dt convergence with one cell and f N = 10^4 (no cell or small-N~_c
/// effects), dt = 0.03 and 0.015 (module docs of `dsmc` for the analysis):
/// - collision frequency / kinetic prediction: `paper` e^{omega0 dt / 2}
///   (its count uses the temperature before the collision phase), `ntc`
///   1 - a2/16 at any dt. `paper` fixes its count from the temperature,
///   so the ratio has almost no noise (measured within 1e-5 of the
///   prediction): tolerance 5e-4, a third of the dt effect it resolves
///   (1.7e-3 between the two dt). `ntc` counts are random: ~1.5e6
///   collisions per run give a Poisson relative error of 8e-4; tolerance
///   3e-3 (measured deviations 1.4e-4 and 1.2e-3).
/// - T_g: `paper` is first order, T0 (1 - omega0 dt) times a factor
///   independent of dt, so halving dt raises T_g by omega0 dt / 2 =
///   0.0034; `ntc` is second order, the shift is O(omega0^2 dt^2) ~ 5e-5.
///   Tolerance: 4 standard errors of the difference (batch means).
#[test]
fn dsmc_converges_in_dt_as_each_scheme_predicts() {
    let w0 = omega0(0.8);
    for scheme in [CollisionScheme::Paper, CollisionScheme::Ntc] {
        let (dt, half) = (0.03, 0.015);
        let coarse = dsmc_steady(scheme, dt, 41);
        let fine = dsmc_steady(scheme, half, 42);
        for (h, (t, se, stats)) in [(dt, &coarse), (half, &fine)] {
            let ratio = stats.collision_frequency_ratio();
            let expected = match scheme {
                CollisionScheme::Paper => (w0 * h / 2.0).exp(),
                CollisionScheme::Ntc => 1.0 - a2(0.8) / 16.0,
            };
            eprintln!("{scheme} dt = {h}: T_g = {t:.4} +- {se:.4}, ratio {ratio:.5} (expected {expected:.5})");
            let tolerance = if scheme == CollisionScheme::Paper { 5e-4 } else { 3e-3 };
            assert!((ratio - expected).abs() < tolerance, "{scheme} dt = {h}: ratio {ratio} vs {expected}");
        }
        let shift = fine.0 - coarse.0;
        let se = (coarse.1 * coarse.1 + fine.1 * fine.1).sqrt();
        let expected = match scheme {
            CollisionScheme::Paper => w0 * dt / 2.0,
            CollisionScheme::Ntc => 0.0,
        };
        eprintln!("{scheme}: T_g shift {shift:+.4} +- {se:.4}, expected {expected:+.4}");
        assert!(se < 0.003, "{scheme}: SE {se}");
        assert!((shift - expected).abs() < 4.0 * se, "{scheme}: shift {shift} vs {expected} +- {se}");
    }
}
