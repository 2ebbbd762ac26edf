//! Physics and robustness tests of the event-driven MD engine.
//!
//! Run in release mode (`cargo test --release`): the statistical tests need
//! 10^5 - 10^6 collisions each.

use granflux_engine::md::{CollisionRescan, MdConfig, MdEngine, MdStats};
use granflux_engine::{Engine, RunPlan, Sample, SampleBuffer, run};

const DENSITY: f64 = 0.01;

/// omega0 = zeta_H(0) / 2 in 1/t* (docs/physics.md (2.12), (2.13)); duplicated
/// from granflux-analysis so the engine's tests do not depend on it.
fn omega0(alpha: f64) -> f64 {
    let a2 = 16.0 * (1.0 - alpha) * (1.0 - 2.0 * alpha * alpha)
        / (57.0 - 25.0 * alpha + 30.0 * alpha * alpha - 30.0 * alpha.powi(3));
    0.5 * (1.0 - alpha * alpha) * (std::f64::consts::PI / 2.0).sqrt() * (1.0 + 3.0 * a2 / 16.0)
}

/// Enskog pair correlation at contact for hard disks (Henderson):
/// chi = (1 - 7 phi / 16) / (1 - phi)^2, phi = pi n sigma^2 / 4.
fn chi(density: f64) -> f64 {
    let phi = std::f64::consts::PI * density / 4.0;
    (1.0 - 7.0 * phi / 16.0) / ((1.0 - phi) * (1.0 - phi))
}

fn engine(n: usize, alpha: f64, seed: u64) -> MdEngine {
    MdEngine::new(&MdConfig::new(n, DENSITY, alpha, omega0(alpha), seed).unwrap()).unwrap()
}

/// Mean and standard error from batch means.
fn batch_mean(x: &[f64], n_batches: usize) -> (f64, f64) {
    let len = x.len() / n_batches;
    let means: Vec<f64> = x.chunks_exact(len).map(|c| c.iter().sum::<f64>() / len as f64).collect();
    let m = means.iter().sum::<f64>() / means.len() as f64;
    let var = means.iter().map(|b| (b - m).powi(2)).sum::<f64>() / (means.len() - 1) as f64;
    (m, (var / means.len() as f64).sqrt())
}

/// Elastic disks conserve kinetic energy and momentum exactly; in floating
/// point each collision changes them by a few ulps, a random walk of
/// ~sqrt(10^6) * 1e-16 ~ 1e-13 relative after 10^6 collisions. The bounds
/// (1e-11 energy, 1e-13 momentum per particle) leave a factor ~100 margin and
/// would catch any systematic error in the collision rule or integration.
#[test]
fn elastic_conserves_energy_and_momentum_over_a_million_collisions() {
    for rescan in [CollisionRescan::Separate, CollisionRescan::Shared] {
        let mut cfg = MdConfig::new(1000, DENSITY, 1.0, 0.0, 11).unwrap();
        cfg.remove_drift = false;
        cfg.collision_rescan = rescan;
        let mut e = MdEngine::new(&cfg).unwrap();
        let e0 = e.kinetic_energy_per_particle();
        let mut tau = 0.0;
        while e.collisions() < 1_000_000 {
            tau += 10.0;
            e.advance_to(tau).unwrap();
            let rel = (e.kinetic_energy_per_particle() - e0).abs() / e0;
            assert!(rel < 1e-11, "{rescan:?}: energy drift {rel:e} after {} collisions", e.collisions());
            assert!(e.sample().momentum < 1e-13, "{rescan:?}: momentum {}", e.sample().momentum);
        }
        assert_eq!(e.overlaps(), 0);
        assert_eq!(e.count_overlaps_brute_force(), 0);
    }
}

/// No pair may ever overlap: checked by brute force (O(N^2), independent of
/// the cell lists) every t* during an inelastic run, and by the engine's own
/// counter of overlapping predictions.
#[test]
fn no_overlap_ever_inelastic() {
    for (alpha, seed) in [(0.8, 3), (0.5, 4)] {
        let mut e = engine(500, alpha, seed);
        assert_eq!(e.count_overlaps_brute_force(), 0, "initial placement");
        for k in 1..=60 {
            e.advance_to(k as f64).unwrap();
            assert_eq!(e.count_overlaps_brute_force(), 0, "alpha {alpha} at tau {k}");
        }
        assert!(e.collisions() > 30_000, "{} collisions", e.collisions());
        assert_eq!(e.overlaps(), 0);
    }
}

/// Elastic collision frequency against Enskog kinetic theory.
///
/// Boltzmann rate per particle for hard disks: sigma n sqrt(4 pi T / m)
/// (docs/physics.md 4), i.e. sqrt(2 pi) sqrt(T/T0) per t*. At finite density the
/// rate is multiplied by the pair correlation at contact, chi = 1.0124 at
/// n sigma^2 = 0.01 (Henderson's chi for disks), and the density seen by one
/// disk is (N - 1) / L^2 (0.1% at N = 1000). The statistical error comes from
/// batch means of the per-interval collision counts; we allow 4 standard
/// errors. The test also asserts that the Enskog correction is resolved:
/// the plain Boltzmann prediction must be further away than Enskog's.
#[test]
fn elastic_collision_frequency_matches_enskog() {
    let n = 1000;
    let mut e = engine(n, 1.0, 5);
    let plan = RunPlan { relax_collisions_per_particle: 20.0, duration: 400.0, sample_interval: 1.0 };
    let mut buf = SampleBuffer::default();
    run(&mut e, &plan, &mut buf).unwrap();
    let s = &buf.samples;
    let rates: Vec<f64> = s
        .windows(2)
        .map(|w| 2.0 * (w[1].collisions - w[0].collisions) as f64 / n as f64 / plan.sample_interval)
        .collect();
    let (rate, rate_err) = batch_mean(&rates, 20);
    let temperature = s.iter().map(|x| x.temperature).sum::<f64>() / s.len() as f64;
    let boltzmann = (2.0 * std::f64::consts::PI * temperature).sqrt() * (n - 1) as f64 / n as f64;
    let enskog = boltzmann * chi(DENSITY);
    assert!(
        (rate - enskog).abs() < 4.0 * rate_err,
        "rate {rate} +- {rate_err}, Enskog {enskog}, Boltzmann {boltzmann}"
    );
    assert!((rate - boltzmann).abs() > (rate - enskog).abs(), "rate {rate}: Enskog correction not resolved");
}

/// At alpha = 0.8 the steady state is stationary: the means of the four
/// quarters of a 1000 t* run agree with the overall mean within 4 batch
/// standard errors (each quarter has 1/4 of the data, so its error is twice
/// the overall one; 4 sigma of the difference ~ 4 * sqrt(4+1) * err_total).
/// The level: cooling at Enskog's rate chi zeta_H sqrt(T) balances the
/// heating 2 omega0 T at T / T0 = 1 / chi^2 = 0.9756, times (N / (N - 1))^2
/// because a disk sees N - 1 others (0.9776 at N = 1000). Four 1000 t* runs
/// measured 0.9805 +- 0.0010 together, so first-order Enskog theory is good
/// to ~0.3% here; we require agreement within 4 standard errors plus 0.5%
/// for what it neglects (velocity correlations, a2 corrections to chi). The
/// error (T relaxes at rate omega0, correlation time ~4.5 t*) is ~0.002, so
/// "below T0" is resolved at ~10 sigma.
#[test]
fn inelastic_steady_temperature_is_stationary_and_enskog_like() {
    let mut e = engine(1000, 0.8, 6);
    let plan = RunPlan { relax_collisions_per_particle: 50.0, duration: 1000.0, sample_interval: 0.5 };
    let mut buf = SampleBuffer::default();
    run(&mut e, &plan, &mut buf).unwrap();
    let t: Vec<f64> = buf.samples.iter().map(|s| s.temperature).collect();
    let (mean, err) = batch_mean(&t, 20);
    for (q, quarter) in t.chunks(t.len() / 4).take(4).enumerate() {
        let (qm, _) = batch_mean(quarter, 5);
        assert!((qm - mean).abs() < 4.0 * 5f64.sqrt() * err, "quarter {q}: {qm} vs {mean} +- {err}");
    }
    let finite_n = 1000.0 / 999.0;
    let predicted = finite_n * finite_n / (chi(DENSITY) * chi(DENSITY));
    assert!((mean - predicted).abs() < 4.0 * err + 0.005, "T = {mean} +- {err}, predicted {predicted}");
    assert!(mean < 1.0 - 4.0 * err, "T = {mean} +- {err} should sit below T0");
    assert!(buf.samples.iter().all(|s| s.momentum < 1e-12), "momentum drift");
}

/// The anti-drag amplifies any total momentum as e^{omega0 tau}: with the
/// periodic removal it stays at rounding level over a long run (10^4 t* at
/// alpha = 0.8 would amplify 1e-13 by e^{2247} without it).
#[test]
fn momentum_stays_bounded_over_long_run() {
    let mut e = engine(200, 0.8, 8);
    let mut worst: f64 = 0.0;
    for k in 1..=200 {
        e.advance_to(k as f64 * 10.0).unwrap();
        worst = worst.max(e.sample().momentum);
    }
    assert!(worst < 1e-12, "momentum per particle reached {worst}");
    let t = e.sample().temperature;
    assert!(t > 0.5 && t < 1.5, "temperature {t}");
}

fn samples(seed: u64) -> Vec<Sample> {
    samples_with(seed, CollisionRescan::Separate)
}

fn samples_with(seed: u64, rescan: CollisionRescan) -> Vec<Sample> {
    let mut cfg = MdConfig::new(300, DENSITY, 0.9, omega0(0.9), seed).unwrap();
    cfg.collision_rescan = rescan;
    let mut e = MdEngine::new(&cfg).unwrap();
    let plan = RunPlan { relax_collisions_per_particle: 10.0, duration: 20.0, sample_interval: 0.1 };
    let mut buf = SampleBuffer::default();
    run(&mut e, &plan, &mut buf).unwrap();
    buf.samples
}

fn bits(v: &[Sample]) -> Vec<[u64; 7]> {
    v.iter()
        .map(|s| {
            [
                s.tau.to_bits(),
                s.w_re.to_bits(),
                s.w_im.to_bits(),
                s.wy_re.to_bits(),
                s.wy_im.to_bits(),
                s.temperature.to_bits(),
                s.collisions,
            ]
        })
        .collect()
}

#[test]
fn same_seed_is_bit_identical_other_seed_differs() {
    let a = samples(42);
    let b = samples(42);
    let c = samples(43);
    assert_eq!(a.len(), 200);
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
}

/// The shared collision rescan is deterministic too: same seed, same bits.
#[test]
fn shared_rescan_same_seed_is_bit_identical_other_seed_differs() {
    let a = samples_with(42, CollisionRescan::Shared);
    let b = samples_with(42, CollisionRescan::Shared);
    let c = samples_with(43, CollisionRescan::Shared);
    assert_eq!(a.len(), 200);
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
}

/// Run of `cfg` under each collision rescan: samples every 0.1 t* to 30 t*
/// and the counters at the end.
fn run_both(cfg: &MdConfig) -> [(Vec<[u64; 6]>, MdStats); 2] {
    [CollisionRescan::Separate, CollisionRescan::Shared].map(|rescan| {
        let mut cfg = cfg.clone();
        cfg.collision_rescan = rescan;
        let mut e = MdEngine::new(&cfg).unwrap();
        let samples = (1..=300)
            .map(|k| {
                e.advance_to(k as f64 * 0.1).unwrap();
                let s = e.sample();
                [s.w.0, s.w.1, s.wy.0, s.wy.1, s.temperature, s.momentum].map(f64::to_bits)
            })
            .collect();
        (samples, e.stats())
    })
}

/// The shared rescan makes the same predictions as two separate rescans
/// (each member sees the same offers in the same order; only the order of
/// queue updates differs, which can tell only between exactly equal keys),
/// so the trajectory is the same to the bit and so are the counters,
/// pair predictions included. Cases: the default grid; a box of 3 x 3
/// cells, where every block is the whole box and wraps through the
/// periodic images; crowded cells (occupancy 10: up to ~17 disks in a
/// cell, so the lists grow to stride 32); elastic disks.
#[test]
fn shared_rescan_gives_the_separate_path_bits() {
    let mut small = MdConfig::new(12, 0.1, 0.8, omega0(0.8), 3).unwrap();
    small.cell_occupancy = 1.2;
    let mut crowded = MdConfig::new(1000, DENSITY, 0.8, omega0(0.8), 5).unwrap();
    crowded.cell_occupancy = 10.0;
    for cfg in [MdConfig::new(1000, DENSITY, 0.8, omega0(0.8), 4).unwrap(), small, crowded, {
        MdConfig::new(500, DENSITY, 1.0, 0.0, 6).unwrap()
    }] {
        let [(a, sa), (b, sb)] = run_both(&cfg);
        // About 37 collisions per disk in 30 t*; 20 per disk leaves room.
        assert!(sa.collisions > 20 * cfg.n_particles as u64, "{cfg:?}: only {} collisions", sa.collisions);
        assert_eq!(sa, sb, "counters differ for {cfg:?}");
        assert_eq!(a, b, "samples differ for {cfg:?}");
    }
}

/// Equipartition in the elastic gas: each velocity component has variance
/// T/m, so <|W_perp|^2> = N <v_y^2> = N T / 2 in v_th units. Over 200 t* the
/// mode (correlation time ~ 1/(nu k^2) ~ 1.3 t* at N = 1000) gives ~ 150
/// independent values of |W|^2, an exponential variable: relative error
/// ~ 1/sqrt(150) = 8%; we allow 30% (about 4 sigma).
#[test]
fn elastic_mode_amplitude_obeys_equipartition() {
    let n = 1000;
    let mut e = engine(n, 1.0, 9);
    let plan = RunPlan { relax_collisions_per_particle: 10.0, duration: 200.0, sample_interval: 0.5 };
    let mut buf = SampleBuffer::default();
    run(&mut e, &plan, &mut buf).unwrap();
    let s = &buf.samples;
    let w2 = s.iter().map(|x| x.w_re * x.w_re + x.w_im * x.w_im).sum::<f64>() / s.len() as f64;
    let wy2 = s.iter().map(|x| x.wy_re * x.wy_re + x.wy_im * x.wy_im).sum::<f64>() / s.len() as f64;
    let t = s.iter().map(|x| x.temperature).sum::<f64>() / s.len() as f64;
    let expected = n as f64 * t / 2.0;
    for (name, v) in [("x mode", w2), ("y mode", wy2)] {
        assert!((v / expected - 1.0).abs() < 0.3, "{name}: <|W|^2> = {v}, expected {expected}");
    }
}

/// Cell occupancy is a cost knob only: different cell grids give the same
/// trajectory as long as it stays non-chaotic, i.e. for a short time (event
/// order is the same; rounding in positions differs slightly because the
/// cell-crossing events split free flights differently).
#[test]
fn cell_size_does_not_change_the_physics() {
    let mut cfgs = Vec::new();
    for occ in [0.5, 1.0, 4.0] {
        let mut cfg = MdConfig::new(400, DENSITY, 0.9, omega0(0.9), 12).unwrap();
        cfg.cell_occupancy = occ;
        cfgs.push(cfg);
    }
    let mut results = Vec::new();
    for cfg in &cfgs {
        let mut e = MdEngine::new(cfg).unwrap();
        e.advance_to(0.5).unwrap();
        results.push((e.collisions(), e.sample().temperature, e.cells_per_side()));
    }
    assert!(results[0].2 != results[2].2, "grids must differ: {results:?}");
    for r in &results[1..] {
        assert_eq!(r.0, results[0].0, "collision count {results:?}");
        assert!((r.1 - results[0].1).abs() < 1e-9, "temperature {results:?}");
    }
}

#[test]
fn bad_parameters_are_named() {
    let err = |r: Result<MdConfig, granflux_engine::EngineError>| r.unwrap_err().to_string();
    assert!(err(MdConfig::new(1, DENSITY, 0.8, 0.2, 1)).starts_with("n = 1"));
    assert!(err(MdConfig::new(100, DENSITY, 0.0, 0.2, 1)).starts_with("alpha = 0"));
    assert!(err(MdConfig::new(100, DENSITY, 1.1, 0.2, 1)).starts_with("alpha = 1.1"));
    assert!(err(MdConfig::new(100, -0.01, 0.8, 0.2, 1)).starts_with("density = -0.01"));
    assert!(err(MdConfig::new(100, 0.6, 0.8, 0.2, 1)).starts_with("density = 0.6"));
    assert!(err(MdConfig::new(100, DENSITY, 0.8, f64::NAN, 1)).starts_with("omega0 = NaN"));
    assert!(err(MdConfig::new(2, 0.5, 0.8, 0.2, 1)).contains("at least 3 sigma"));
}

/// Very large cells (about 30 disks each) overfill the 8-slot cell arrays:
/// the stride grows and scans take the per-cell path. The trajectory must
/// be the one of the default grid over a short, non-chaotic time (as in
/// `cell_size_does_not_change_the_physics`), with no overlaps.
#[test]
fn crowded_cells_grow_and_keep_the_physics() {
    let mut results = Vec::new();
    for occ in [1.0, 30.0] {
        let mut cfg = MdConfig::new(400, DENSITY, 0.9, omega0(0.9), 13).unwrap();
        cfg.cell_occupancy = occ;
        let mut e = MdEngine::new(&cfg).unwrap();
        e.advance_to(0.5).unwrap();
        assert_eq!(e.count_overlaps_brute_force(), 0, "occupancy {occ}");
        assert_eq!(e.overlaps(), 0, "occupancy {occ}");
        results.push((e.collisions(), e.sample().temperature, e.cells_per_side()));
    }
    assert!(results[1].2 <= 4, "cells per side {results:?}");
    assert_eq!(results[0].0, results[1].0, "collision count {results:?}");
    assert!((results[0].1 - results[1].1).abs() < 1e-9, "temperature {results:?}");
}

/// The sampled W (table-and-polynomial phases) against a direct sum with
/// the library sin_cos over the engine's own positions and velocities: each
/// phase term is within ~5e-16 (engine/src/phase.rs), so whole sums of
/// O(sqrt(N)) size from N terms of O(1) agree to better than 1e-12 relative
/// to N; the temperature and momentum use no phases and agree to rounding.
#[test]
fn sample_matches_a_direct_sum_with_std_sin_cos() {
    let mut e = engine(1000, 0.8, 21);
    e.advance_to(7.3).unwrap();
    let s = e.sample();
    let k = 2.0 * std::f64::consts::PI / e.box_side();
    let (mut wr, mut wi, mut wyr, mut wyi) = (0.0, 0.0, 0.0, 0.0);
    for ((x, y), (vx, vy)) in e.positions_now().into_iter().zip(e.velocities_now()) {
        let (sx, cx) = (k * x).sin_cos();
        let (sy, cy) = (k * y).sin_cos();
        wr += vy * cx;
        wi += vy * sx;
        wyr += vx * cy;
        wyi += vx * sy;
    }
    let scale = 1000.0;
    for (got, want) in [(s.w.0, wr), (s.w.1, wi), (s.wy.0, wyr), (s.wy.1, wyi)] {
        assert!((got - want).abs() < 1e-12 * scale, "{got} vs {want}");
    }
}
