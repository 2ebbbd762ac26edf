//! Physics, robustness and contract tests of the DSMC engine.
//!
//! Run in release mode (`cargo test --release --test dsmc`): the
//! statistical tests need 10^8 - 10^9 particle-steps in all (about 20 s on
//! one core). Every tolerance says how it follows from the standard error
//! of the quantity (batch means over 20 blocks for time series, counting
//! statistics for collision numbers) and from the known systematic effects
//! worked out in the `granflux_engine::dsmc` module docs.

use std::f64::consts::{PI, TAU};

use granflux_engine::dsmc::{CollisionScheme, DsmcConfig, DsmcEngine, DsmcStats};
use granflux_engine::{Engine, EngineError, RunPlan, SampleBuffer, run};

const DENSITY: f64 = 0.01;

/// First Sonine coefficient a2 (docs/physics.md (2.13)); duplicated from
/// granflux-analysis so the engine's tests do not depend on it.
fn a2(alpha: f64) -> f64 {
    16.0 * (1.0 - alpha) * (1.0 - 2.0 * alpha * alpha)
        / (57.0 - 25.0 * alpha + 30.0 * alpha * alpha - 30.0 * alpha.powi(3))
}

/// omega0 = zeta_H(0) / 2 in 1/t* (docs/physics.md (2.12)).
fn omega0(alpha: f64) -> f64 {
    0.5 * (1.0 - alpha * alpha) * (PI / 2.0).sqrt() * (1.0 + 3.0 * a2(alpha) / 16.0)
}

fn config(n: usize, alpha: f64, f: f64, cells: usize, dt: f64, scheme: CollisionScheme, seed: u64) -> DsmcConfig {
    DsmcConfig::new(n, DENSITY, alpha, omega0(alpha), seed, f, cells, dt, scheme).unwrap()
}

/// Mean and standard error from batch means (blocks much longer than the
/// correlation time of T_g, which is a few t*).
fn batch_mean(x: &[f64], n_batches: usize) -> (f64, f64) {
    let len = x.len() / n_batches;
    let means: Vec<f64> = x.chunks_exact(len).map(|c| c.iter().sum::<f64>() / len as f64).collect();
    let m = means.iter().sum::<f64>() / means.len() as f64;
    let var = means.iter().map(|b| (b - m).powi(2)).sum::<f64>() / (means.len() - 1) as f64;
    (m, (var / means.len() as f64).sqrt())
}

/// What a steady-state measurement gives.
struct Steady {
    temperature: f64,
    temperature_se: f64,
    /// |W|^2 / N pooled over both modes (re^2 + im^2, so 1/2 at equilibrium).
    w2_per_particle: f64,
    w2_se: f64,
    stats: DsmcStats,
}

/// Relaxes `relax` t* (about 2.5 collisions per particle per t*), then
/// samples every 0.1 t* for `tau` t*.
fn steady(cfg: &DsmcConfig, relax: f64, tau: f64) -> Steady {
    let mut e = DsmcEngine::new(cfg).unwrap();
    e.advance_to(relax).unwrap();
    let before = e.stats();
    let n_samples = (tau / 0.1).round() as u64;
    let mut temps = Vec::with_capacity(n_samples as usize);
    let mut w2 = Vec::with_capacity(n_samples as usize);
    for k in 1..=n_samples {
        e.advance_to(relax + k as f64 * 0.1).unwrap();
        let s = e.sample();
        temps.push(s.temperature);
        let n = cfg.n_particles as f64;
        w2.push(0.5 * (s.w.0.powi(2) + s.w.1.powi(2) + s.wy.0.powi(2) + s.wy.1.powi(2)) / n);
    }
    let (temperature, temperature_se) = batch_mean(&temps, 20);
    let (w2_per_particle, w2_se) = batch_mean(&w2, 20);
    Steady { temperature, temperature_se, w2_per_particle, w2_se, stats: e.stats().since(&before) }
}

/// R(N~_c) of the module docs: how much more often the `paper` rule
/// (N~_k^2 sqrt(T_k), T_k the 1/N~_k variance) collides than the
/// Boltzmann rate (N~_k (N~_k - 1) <|v_ij|>) for Maxwellian velocities and
/// Poisson occupancies of mean `nc`.
fn paper_overcollision(nc: f64) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    let mut p = (-nc).exp(); // Poisson P(0)
    // E sqrt(chi^2_{2(N-1)} / (2N)) / sqrt(1) = Gamma(N - 1/2) / (Gamma(N - 1) sqrt(N)).
    let mut gamma_ratio = PI.sqrt() / 2.0; // Gamma(3/2) / Gamma(1), for N = 2
    for k in 0..2000usize {
        if k > 0 {
            p *= nc / k as f64;
        }
        if k >= 2 {
            if k > 2 {
                let kf = k as f64;
                gamma_ratio *= (kf - 1.5) / (kf - 2.0);
            }
            let kf = k as f64;
            num += p * kf * kf * gamma_ratio / kf.sqrt();
            den += p * kf * (kf - 1.0);
        }
    }
    num / den
}

#[test]
fn paper_overcollision_factor_matches_the_documented_values() {
    for (nc, r) in [(2.5, 1.112), (1000.0 / 225.0, 1.074), (25.0, 1.0147), (250.0, 1.0015)] {
        assert!((paper_overcollision(nc) - r).abs() < 5e-4, "R({nc}) = {}", paper_overcollision(nc));
    }
}

/// m_c = 1, f = 10 (N = 1000, alpha = 0.8, dt = 0.02): the homogeneous gas
/// must collide at the Boltzmann rate and settle at T_g = T0.
///
/// Collision frequency ratio (measured / sigma n sqrt(4 pi T / m) at the
/// measured T):
/// - `ntc`: expected 1 - a2/16 = 1.00137 (first Sonine correction to the
///   mean relative speed, which is 1 - a2/16 in 2D as in 3D). The count is
///   a sum of Bernoulli acceptances, so its relative standard error is at
///   most 1 / sqrt(collisions) = 5e-4 for 3.75e6 collisions; bound 4 SE.
/// - `paper`: the count is fixed from T just before each collision phase,
///   which exceeds the time-averaged T by e^{omega0 dt}, so the ratio is
///   e^{omega0 dt / 2} = 1.00225 up to a (1 - 1/(2 N~)) estimator factor
///   and the noise of the energy lost in a phase: bound 5e-4.
///
/// Temperature: expected 1 (ntc) and (1 - a2/16)^2 e^{-omega0 dt} = 0.998
/// (paper: Maxwellian collision count, and the scheme's own O(dt) bias).
/// Tolerance 4 SE (SE ~ 1e-3 from 20 batch means over 300 t*) plus 0.004
/// for the truncation of zeta_H(0) at first Sonine order (a relative error
/// delta in zeta shifts T by 2 delta; first-Sonine zeta is good to ~0.2 %
/// at alpha = 0.8; measured offset of ntc here: +0.002).
#[test]
fn homogeneous_gas_collides_at_the_boltzmann_rate_and_keeps_t0() {
    let alpha = 0.8;
    let dt = 0.02;
    let w0dt = omega0(alpha) * dt;
    for scheme in [CollisionScheme::Ntc, CollisionScheme::Paper] {
        let cfg = config(1000, alpha, 10.0, 1, dt, scheme, 5);
        let r = steady(&cfg, 20.0, 300.0);
        let ratio = r.stats.collision_frequency_ratio();
        let (expected_ratio, ratio_tol) = match scheme {
            CollisionScheme::Ntc => (1.0 - a2(alpha) / 16.0, 4.0 / (r.stats.collisions as f64).sqrt()),
            CollisionScheme::Paper => ((0.5 * w0dt).exp(), 5e-4),
        };
        eprintln!(
            "{scheme}: ratio {ratio:.5} (expected {expected_ratio:.5} +- {ratio_tol:.5}), T {:.5} +- {:.5}, freq {:.4}/t*, raises {}",
            r.temperature,
            r.temperature_se,
            r.stats.collision_frequency(),
            r.stats.acceptance_bound_raises
        );
        assert!((ratio - expected_ratio).abs() < ratio_tol, "{scheme}: ratio {ratio}");
        // Both schemes also give a ratio of 1 within statistics:
        assert!((ratio - 1.0).abs() < ratio_tol + 0.003, "{scheme}: ratio {ratio}");
        let expected_t = match scheme {
            CollisionScheme::Ntc => 1.0,
            CollisionScheme::Paper => (1.0 - a2(alpha) / 16.0).powi(2) * (-w0dt).exp(),
        };
        assert!(r.temperature_se < 0.003, "{scheme}: SE {}", r.temperature_se);
        let tol = 4.0 * r.temperature_se + 0.004;
        assert!((r.temperature - expected_t).abs() < tol, "{scheme}: T = {} +- {}", r.temperature, r.temperature_se);
        assert_eq!(r.stats.candidate_cap_hits, 0);
    }
}

/// The paper's Fig. 1 effect at 20 x 20 cells, N = 1000 (N_c = 2.5).
///
/// `paper`: with f = 1 (N~_c = 2.5) the N~_k^2 collision count over-collides
/// by R = 1.112 (module docs), so T_g ~ T0 / R^2 = 0.81, and recollision
/// correlations lower it further (measured 0.78); f = 10 (N~_c = 25,
/// R = 1.0147) gives ~0.97 (measured 0.963). Asserted conservatively: f = 1
/// below 0.88, at least 0.10 below f = 10, and f = 10 within 0.06 of T0.
/// The measured collision-frequency ratio must equal R e^{omega0 dt / 2}
/// within 1 % (the derivation assumes uncorrelated Maxwellian cells).
///
/// `ntc` has no N~_k^2 bias; its T_g at f = 1 is *not* visibly off
/// (measured 0.998 +- 0.004 vs 1.002 +- 0.001 at f = 10): the fake
/// recollisions alone barely move the temperature. Asserted: both within
/// 0.02 of T0 (~5 SE of the f = 1 run) and within 0.02 of each other.
#[test]
fn small_cells_need_fictive_particles_with_the_paper_rule() {
    let (alpha, dt) = (0.8, 0.02);
    let w0dt = omega0(alpha) * dt;
    let mut t = std::collections::HashMap::new();
    for scheme in [CollisionScheme::Paper, CollisionScheme::Ntc] {
        for f in [1.0, 10.0] {
            let cfg = config(1000, alpha, f, 20, dt, scheme, 21);
            let r = steady(&cfg, 20.0, 200.0);
            let ratio = r.stats.collision_frequency_ratio();
            eprintln!(
                "{scheme} f = {f}: T {:.4} +- {:.4}, ratio {ratio:.4}, |W|^2/N {:.3} +- {:.3}, raises {}",
                r.temperature, r.temperature_se, r.w2_per_particle, r.w2_se, r.stats.acceptance_bound_raises
            );
            if scheme == CollisionScheme::Paper {
                let predicted = paper_overcollision(cfg.fictive_per_cell()) * (0.5 * w0dt).exp();
                assert!((ratio / predicted - 1.0).abs() < 0.01, "f = {f}: ratio {ratio} vs {predicted}");
            }
            t.insert((scheme, f as u32), r.temperature);
        }
    }
    let paper1 = t[&(CollisionScheme::Paper, 1)];
    let paper10 = t[&(CollisionScheme::Paper, 10)];
    assert!(paper1 < 0.88, "paper f = 1: T = {paper1}");
    assert!(paper10 - paper1 > 0.10, "paper: f = 10 ({paper10}) not clearly above f = 1 ({paper1})");
    assert!((paper10 - 1.0).abs() < 0.06, "paper f = 10: T = {paper10}");
    let ntc1 = t[&(CollisionScheme::Ntc, 1)];
    let ntc10 = t[&(CollisionScheme::Ntc, 10)];
    assert!((ntc1 - 1.0).abs() < 0.02 && (ntc10 - 1.0).abs() < 0.02, "ntc: {ntc1}, {ntc10}");
    assert!((ntc1 - ntc10).abs() < 0.02, "ntc: {ntc1} vs {ntc10}");
}

/// Halving dt (0.02 -> 0.01) at 20 x 20 cells, f = 10. First-order
/// analysis (module docs): `paper`'s time-averaged T_g is T0 (1 - omega0 dt)
/// times dt-independent factors, so halving moves it by
/// omega0 dt / 2 = +0.0022; `ntc` moves by O(dt^2). Each run has SE ~1e-3
/// (200 t*), the difference ~1.6e-3; bound: 0.008 = prediction + 3.6 SE,
/// and the stated guarantee is "dt halving from 0.02 moves T_g by < 0.008"
/// (measured: paper +0.0034, ntc +0.0019).
#[test]
fn halving_dt_moves_the_temperature_little() {
    let alpha = 0.8;
    for scheme in [CollisionScheme::Paper, CollisionScheme::Ntc] {
        let coarse = steady(&config(1000, alpha, 10.0, 20, 0.02, scheme, 31), 20.0, 200.0);
        let fine = steady(&config(1000, alpha, 10.0, 20, 0.01, scheme, 32), 20.0, 200.0);
        let shift = fine.temperature - coarse.temperature;
        eprintln!(
            "{scheme}: T(0.02) = {:.4} +- {:.4}, T(0.01) = {:.4} +- {:.4}, shift {shift:+.4}",
            coarse.temperature, coarse.temperature_se, fine.temperature, fine.temperature_se
        );
        assert!(coarse.temperature_se < 0.003 && fine.temperature_se < 0.003);
        assert!(shift.abs() < 0.008, "{scheme}: halving dt moved T_g by {shift}");
    }
}

/// Equipartition and the f^{-1/2} normalisation: for elastic disks
/// (alpha = 1, omega0 = 0) in equilibrium, W_perp is a sum of independent
/// terms with <v_y^2> = T / (2 T0) (v_th units), so <|W|^2> = N T / (2 T0)
/// for any f (without the f^{-1/2} it would be f N T / (2 T0)); T is the
/// run's conserved temperature, which differs from T0 by the initial
/// sampling (relative SD 1 / sqrt(f N)). |W|^2 per mode is
/// exponentially distributed (relative SD 1) and decorrelates within
/// ~1 t* at N = 200, so 400 t* of two modes give SE ~0.01 (batch means);
/// bound 4 SE.
#[test]
fn w_perp_has_the_scale_of_n_real_particles() {
    for f in [1.0, 10.0] {
        let cfg = DsmcConfig::new(200, DENSITY, 1.0, 0.0, 41, f, 4, 0.02, CollisionScheme::Ntc).unwrap();
        let r = steady(&cfg, 10.0, 400.0);
        eprintln!("f = {f}: |W|^2 / N = {:.4} +- {:.4}, T {:.4}", r.w2_per_particle, r.w2_se, r.temperature);
        assert!(r.w2_se < 0.03);
        let expected = 0.5 * r.temperature;
        assert!((r.w2_per_particle - expected).abs() < 4.0 * r.w2_se, "f = {f}: {} vs {expected}", r.w2_per_particle);
    }
}

/// The fast phases against `f64::sin_cos` on a whole sample: W, T_g and
/// momentum recomputed from the public state. The per-term error of the
/// table + polynomial is ~5e-16 (phase.rs), so the relative error on W is
/// ~1e-15; bound 1e-12.
#[test]
fn sample_matches_a_direct_computation_with_std_sin_cos() {
    for f in [1.0, 3.7] {
        let cfg = config(500, 0.8, f, 7, 0.02, CollisionScheme::Paper, 51);
        let mut e = DsmcEngine::new(&cfg).unwrap();
        for tau in [0.0, 0.02, 1.0, 7.3] {
            e.advance_to(tau).unwrap();
            let k = TAU / e.box_side();
            let (pos, vel) = (e.positions_now(), e.velocities_now());
            let (mut w, mut wy, mut p, mut v2) = ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 0.0);
            for (&(x, y), &(vx, vy)) in pos.iter().zip(&vel) {
                let (sx, cx) = (k * x).sin_cos();
                let (sy, cy) = (k * y).sin_cos();
                w = (w.0 + vy * cx, w.1 + vy * sx);
                wy = (wy.0 + vx * cy, wy.1 + vx * sy);
                p = (p.0 + vx, p.1 + vy);
                v2 += vx * vx + vy * vy;
            }
            let norm = e.effective_f().sqrt();
            let nf = e.n_fictive() as f64;
            let s = e.sample();
            let scale = (w.0.hypot(w.1) + wy.0.hypot(wy.1)) / norm;
            for (got, want) in [(s.w.0, w.0), (s.w.1, w.1), (s.wy.0, wy.0), (s.wy.1, wy.1)] {
                assert!((got - want / norm).abs() < 1e-12 * scale, "tau {tau}: {got} vs {}", want / norm);
            }
            let temperature = v2 / nf - (p.0 * p.0 + p.1 * p.1) / (nf * nf);
            assert!((s.temperature - temperature).abs() < 1e-12);
            assert!((s.momentum - p.0.hypot(p.1) / nf).abs() < 1e-15);
        }
    }
}

/// Same seed, same samples, bit for bit (through the run driver); another
/// seed differs.
#[test]
fn same_seed_gives_bit_identical_samples() {
    let plan = RunPlan { relax_collisions_per_particle: 5.0, duration: 5.0, sample_interval: 0.1 };
    for scheme in [CollisionScheme::Paper, CollisionScheme::Ntc] {
        let go = |seed| {
            let mut e = DsmcEngine::new(&config(300, 0.8, 3.5, 6, 0.02, scheme, seed)).unwrap();
            let mut buf = SampleBuffer::default();
            run(&mut e, &plan, &mut buf).unwrap();
            (buf.samples, e.stats())
        };
        let (a, sa) = go(7);
        let (b, sb) = go(7);
        let (c, _) = go(8);
        assert_eq!(a.len(), 50);
        assert!(a.iter().zip(&b).all(|(x, y)| x == y), "{scheme}: repeat differs");
        assert_eq!(sa, sb);
        assert_ne!(a, c, "{scheme}: another seed gave the same samples");
    }
}

/// docs/physics.md 4b: the anti-drag amplifies momentum rounding noise as
/// e^{omega0 tau} (e^{2247} over 10^4 t* at alpha = 0.8). With the drift
/// removed every step the momentum per particle stays at rounding level
/// (bound 1e-12 m v_th, observed ~1e-17) over 10^4 t*; without removal it
/// has grown past 1e-6 after 200 t* (e^{45} times the ~1e-16 rounding).
#[test]
fn momentum_stays_bounded_over_a_long_run() {
    let cfg = config(100, 0.8, 2.0, 3, 0.02, CollisionScheme::Ntc, 61);
    let mut e = DsmcEngine::new(&cfg).unwrap();
    let mut worst: f64 = 0.0;
    for k in 1..=1000 {
        e.advance_to(10.0 * k as f64).unwrap();
        let s = e.sample();
        worst = worst.max(s.momentum);
        assert!(s.temperature.is_finite() && s.temperature > 0.1 && s.temperature < 10.0);
    }
    assert!(worst < 1e-12, "momentum per particle reached {worst:e}");

    let mut loose = cfg.clone();
    loose.remove_drift = false;
    let mut e = DsmcEngine::new(&loose).unwrap();
    e.advance_to(200.0).unwrap();
    assert!(e.sample().momentum > 1e-6, "drift did not grow: {:e}", e.sample().momentum);
}

/// Elastic disks without anti-drag: collisions conserve kinetic energy
/// and momentum exactly, so after ~10^6 collisions the energy has moved by
/// rounding only (~sqrt(10^6) * 1e-16 ~ 1e-13 relative; bound 1e-11).
#[test]
fn elastic_collisions_conserve_energy() {
    let cfg = DsmcConfig::new(1000, DENSITY, 1.0, 0.0, 71, 2.0, 10, 0.02, CollisionScheme::Paper).unwrap();
    let mut e = DsmcEngine::new(&cfg).unwrap();
    let e0 = e.kinetic_energy_per_particle();
    e.advance_to(400.0).unwrap();
    assert!(e.collisions() > 1_000_000, "{}", e.collisions());
    let rel = (e.kinetic_energy_per_particle() - e0).abs() / e0;
    assert!(rel < 1e-11, "energy drift {rel:e}");
    assert!(e.sample().momentum < 1e-13);
}

#[test]
fn advance_to_stops_at_the_last_whole_step() {
    let mut e = DsmcEngine::new(&config(100, 0.9, 1.0, 2, 0.03, CollisionScheme::Paper, 1)).unwrap();
    e.advance_to(0.1).unwrap();
    assert_eq!(e.steps(), 3);
    assert!((e.tau() - 0.09).abs() < 1e-15);
    // 0.3 / 0.03 = 9.999999999999998 in floating point: still 10 steps.
    e.advance_to(0.3).unwrap();
    assert_eq!(e.steps(), 10);
    e.advance_to(0.3).unwrap();
    assert_eq!(e.steps(), 10);
    assert!(matches!(e.advance_to(0.2), Err(EngineError::Numerical { .. })));
    assert_eq!(e.stats().particle_steps, 1000);
    assert_eq!(e.stats().elapsed, 10.0 * 0.03);
}

fn invalid(result: Result<DsmcConfig, EngineError>) -> (String, String) {
    match result {
        Err(err @ EngineError::InvalidParameter { name, .. }) => (name.to_string(), err.to_string()),
        other => panic!("expected InvalidParameter, got {other:?}"),
    }
}

#[test]
fn bad_input_names_the_flag_the_value_and_the_limit() {
    let cfg = |f: f64, cells: usize, dt: f64| {
        DsmcConfig::new(1000, DENSITY, 0.8, 0.22, 1, f, cells, dt, CollisionScheme::Paper)
    };
    let (name, msg) = invalid(cfg(0.5, 20, 0.02));
    assert_eq!(name, "f");
    assert!(msg.contains("0.5") && msg.contains(">= 1"), "{msg}");
    let (name, msg) = invalid(cfg(10.0, 0, 0.02));
    assert_eq!(name, "cells");
    assert!(msg.contains("at least 1"), "{msg}");
    // L = sqrt(1000 / 0.01) = 316.2: 317 cells per side are smaller than sigma.
    let (name, msg) = invalid(cfg(10.0, 317, 0.02));
    assert_eq!(name, "cells");
    assert!(msg.contains("317") && msg.contains("at most 316"), "{msg}");
    assert!(cfg(1.0, 316, 0.02).is_ok());
    for dt in [0.0, -0.1, f64::NAN] {
        assert_eq!(invalid(cfg(10.0, 20, dt)).0, "dt");
    }
    // sqrt(2 pi) dt > 0.1 for dt > 0.0399.
    let (name, msg) = invalid(cfg(10.0, 20, 0.05));
    assert_eq!(name, "dt");
    assert!(msg.contains("0.05") && msg.contains("0.1") && msg.contains("0.03989") && msg.contains("force"), "{msg}");
    assert!(cfg(10.0, 20, 0.0398).is_ok());
    let mut forced = cfg(10.0, 20, 0.02).unwrap();
    forced.dt = 0.05;
    forced.force = true;
    assert!(forced.validate().is_ok());
    assert!(DsmcEngine::new(&forced).is_ok());
    let warnings = forced.warnings();
    assert!(warnings.len() == 1 && warnings[0].contains("dt = 0.05"), "{warnings:?}");

    // f N / m_c = 1000 / 40^2 = 0.625 < 1: allowed, with a warning naming N~_c.
    let sparse = cfg(1.0, 40, 0.02).unwrap();
    let warnings = sparse.warnings();
    assert!(warnings.len() == 1 && warnings[0].contains("N~_c") && warnings[0].contains("0.625"), "{warnings:?}");
    assert!(cfg(10.0, 20, 0.02).unwrap().warnings().is_empty());
    // Non-integer f N is rounded, and said so.
    let odd = DsmcConfig::new(1001, DENSITY, 0.8, 0.22, 1, 1.5, 10, 0.02, CollisionScheme::Ntc).unwrap();
    assert_eq!(odd.n_fictive(), 1502);
    assert!(odd.warnings().iter().any(|w| w.contains("1502")));

    assert_eq!("ntc".parse::<CollisionScheme>().unwrap(), CollisionScheme::Ntc);
    assert_eq!(CollisionScheme::default().to_string(), "paper");
    assert!(matches!("bird".parse::<CollisionScheme>(), Err(EngineError::InvalidParameter { name: "collisions", .. })));

    let good = cfg(10.0, 20, 0.02).unwrap();
    assert_eq!(good.steps_per_interval(0.1).unwrap(), 5);
    for bad in [0.01, 0.05, 0.0] {
        assert!(matches!(
            good.steps_per_interval(bad),
            Err(EngineError::InvalidParameter { name: "sample-interval", .. })
        ));
    }
}
