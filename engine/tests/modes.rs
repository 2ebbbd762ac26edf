//! The modes of every small wavevector (docs/physics.md 5b) against a
//! direct O(N) sum, and the promise that sampling more shells changes
//! nothing else.
//!
//! Run in release mode (`cargo test --release --test modes`); a few seconds.

use std::f64::consts::TAU;

use granflux_engine::dsmc::{CollisionScheme, DsmcConfig, DsmcEngine};
use granflux_engine::md::{MdConfig, MdEngine};
use granflux_engine::{Engine, MAX_SHELL, ModeSet, RunPlan, SampleBuffer, Shells, StateSample, run};

/// W_k = sum_j (v_j . t) e^{i k . r_j} with t = (-n, m) / |(m, n)|, by
/// `f64::sin_cos` of the whole angle: the definition, with none of the
/// engines' power products.
fn direct(pos: &[(f64, f64)], vel: &[(f64, f64)], side: f64, m: i32, n: i32) -> (f64, f64) {
    let norm = f64::from(m * m + n * n).sqrt();
    let (tx, ty) = (-f64::from(n) / norm, f64::from(m) / norm);
    let (mut re, mut im) = (0.0, 0.0);
    for (&(x, y), &(vx, vy)) in pos.iter().zip(vel) {
        let (s, c) = (TAU * (f64::from(m) * x + f64::from(n) * y) / side).sin_cos();
        let a = tx * vx + ty * vy;
        re += a * c;
        im += a * s;
    }
    (re, im)
}

/// Each mode of the sample within 1e-12 of the direct sum, relative to the
/// scale sqrt(N) of |W| (the engines' phases err by ~5e-16 per term at
/// shell 1 and by about p times that for a power p <= 4, and positions
/// enter angles of up to 2 pi * 4 turns: a few 1e-15 of sqrt(N) in all;
/// 1e-12 leaves a wide margin but catches any wrong vector, sign,
/// transverse direction or scale, which err by O(1)).
fn check(sample: &StateSample, set: &ModeSet, pos: &[(f64, f64)], vel: &[(f64, f64)], side: f64, weight: f64) {
    assert_eq!(sample.modes.len(), set.vectors().len());
    let scale = (pos.len() as f64).sqrt() * weight;
    for (k, &(re, im)) in set.vectors().iter().zip(sample.modes.as_slice()) {
        let (dr, di) = direct(pos, vel, side, k.m, k.n);
        let (dr, di) = (dr * weight, di * weight);
        assert!(
            (re - dr).abs() < 1e-12 * scale && (im - di).abs() < 1e-12 * scale,
            "vector {k:?}: engine ({re}, {im}), direct ({dr}, {di})"
        );
    }
    // Shell 1 as before: w is (1, 0) with t = (0, 1); wy is (0, 1) with
    // t = (1, 0) (the convention of the first runs, the sign of -t).
    let (wr, wi) = direct(pos, vel, side, 1, 0);
    let (yr, yi) = direct(pos, vel, side, 0, 1);
    assert!((sample.w.0 - wr * weight).abs() < 1e-12 * scale && (sample.w.1 - wi * weight).abs() < 1e-12 * scale);
    assert!((sample.wy.0 + yr * weight).abs() < 1e-12 * scale && (sample.wy.1 + yi * weight).abs() < 1e-12 * scale);
}

#[test]
fn md_modes_match_the_direct_sum() {
    let shells = Shells::new(MAX_SHELL).unwrap();
    let mut cfg = MdConfig::new(700, 0.01, 0.8, 0.224_67, 11).unwrap();
    cfg.shells = shells;
    let mut e = MdEngine::new(&cfg).unwrap();
    let set = ModeSet::new(shells);
    for tau in [0.0, 0.37, 3.0, 11.1] {
        e.advance_to(tau).unwrap();
        check(&e.sample(), &set, &e.positions_now(), &e.velocities_now(), e.box_side(), 1.0);
    }
}

#[test]
fn dsmc_modes_match_the_direct_sum() {
    let shells = Shells::new(MAX_SHELL).unwrap();
    for f in [1.0, 3.7] {
        let mut cfg = DsmcConfig::new(500, 0.01, 0.8, 0.224_67, 5, f, 7, 0.02, CollisionScheme::Paper).unwrap();
        cfg.shells = shells;
        let mut e = DsmcEngine::new(&cfg).unwrap();
        let set = ModeSet::new(shells);
        for tau in [0.0, 0.02, 1.0, 7.3] {
            e.advance_to(tau).unwrap();
            // Fictive particles weigh f^{-1/2} (docs/physics.md 4).
            let weight = 1.0 / e.effective_f().sqrt();
            check(&e.sample(), &set, &e.positions_now(), &e.velocities_now(), e.box_side(), weight);
        }
    }
}

/// Sampling more shells reads the state and changes nothing: the dynamics
/// and every shell-1 column are the same bits with shells = 1 and 18, and
/// the same seed gives the same modes twice.
#[test]
fn more_shells_change_no_other_bit() {
    let plan = RunPlan { relax_collisions_per_particle: 2.0, duration: 6.0, sample_interval: 0.2 };
    let md = |shells: u32| {
        let mut cfg = MdConfig::new(400, 0.01, 0.9, 0.118_47, 3).unwrap();
        cfg.shells = Shells::new(shells).unwrap();
        let mut buf = SampleBuffer::default();
        run(&mut MdEngine::new(&cfg).unwrap(), &plan, &mut buf).unwrap();
        buf.samples
    };
    let dsmc = |shells: u32| {
        let mut cfg = DsmcConfig::new(400, 0.01, 0.9, 0.118_47, 3, 2.0, 5, 0.02, CollisionScheme::Ntc).unwrap();
        cfg.shells = Shells::new(shells).unwrap();
        let mut buf = SampleBuffer::default();
        run(&mut DsmcEngine::new(&cfg).unwrap(), &plan, &mut buf).unwrap();
        buf.samples
    };
    for (one, many, again) in [(md(1), md(MAX_SHELL), md(MAX_SHELL)), (dsmc(1), dsmc(MAX_SHELL), dsmc(MAX_SHELL))] {
        assert_eq!(one.len(), many.len());
        assert_eq!(many, again, "same seed, same modes");
        for (a, b) in one.iter().zip(&many) {
            assert!(a.modes.is_empty() && b.modes.len() == 28);
            let bits = |s: &granflux_engine::Sample| {
                [s.tau, s.w_re, s.w_im, s.wy_re, s.wy_im, s.temperature, s.momentum].map(f64::to_bits)
            };
            assert_eq!(bits(a), bits(b));
            assert_eq!(a.collisions, b.collisions);
        }
    }
}
