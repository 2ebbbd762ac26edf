//! Long MD stress run (numerical stability; results in STABILITY.md):
//!
//! ```text
//! cargo run --release -p granflux-engine --example stress -- \
//!     [--n 1000] [--alpha 0.8] [--collisions 1e9] [--seed 1] \
//!     [--sample-interval 0.5] [--overlap-checks 100]
//! ```
//!
//! Relaxes 50 collisions per particle, then runs until the requested number
//! of collisions, sampling every `--sample-interval` t*. Checks, and prints:
//! overlaps (the engine's counter, and an O(N^2) brute-force check at
//! `--overlap-checks` evenly spaced points), the largest |momentum| per
//! particle, T_g stationarity (mean of the first half against the second,
//! batch-means errors), and the energy balance of the stationary
//! representation: with E the total kinetic energy, dE/dtau = 2 omega0 E - D'
//! (anti-drag in, collisions out), so over the run
//! D = 2 omega0 int E dtau - (E_end - E_start), with D the engine's exact
//! tally of (1 - alpha^2) / 4 (s . v_ij)^2 and the integral a trapezoid
//! over the samples. Exit code 1 if any check fails, 2 on bad arguments;
//! a collapse (MD guard) is printed and exits 3.

use std::process::ExitCode;
use std::time::Instant;

use granflux_engine::Engine;
use granflux_engine::md::{MdConfig, MdEngine};

const DENSITY: f64 = 0.01;

struct Args {
    n: usize,
    alpha: f64,
    collisions: u64,
    seed: u64,
    sample_interval: f64,
    overlap_checks: u64,
}

fn parse() -> Result<Args, String> {
    let mut a =
        Args { n: 1000, alpha: 0.8, collisions: 1_000_000_000, seed: 1, sample_interval: 0.5, overlap_checks: 100 };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().ok_or(format!("{flag} needs a value"))?;
        let bad = |e: &dyn std::fmt::Display| format!("{flag} {value}: {e}");
        match flag.as_str() {
            "--n" => a.n = value.parse().map_err(|e| bad(&e))?,
            "--alpha" => a.alpha = value.parse().map_err(|e| bad(&e))?,
            "--collisions" => a.collisions = value.parse::<f64>().map_err(|e| bad(&e))? as u64,
            "--seed" => a.seed = value.parse().map_err(|e| bad(&e))?,
            "--sample-interval" => a.sample_interval = value.parse().map_err(|e| bad(&e))?,
            "--overlap-checks" => a.overlap_checks = value.parse().map_err(|e| bad(&e))?,
            _ => return Err(format!("unknown flag {flag}")),
        }
    }
    Ok(a)
}

/// omega0 = zeta_H(0) / 2 in 1/t* (docs/physics.md (2.12), (2.13)).
fn omega0(alpha: f64) -> f64 {
    let a2 = 16.0 * (1.0 - alpha) * (1.0 - 2.0 * alpha * alpha)
        / (57.0 - 25.0 * alpha + 30.0 * alpha * alpha - 30.0 * alpha.powi(3));
    0.5 * (1.0 - alpha * alpha) * (std::f64::consts::PI / 2.0).sqrt() * (1.0 + 3.0 * a2 / 16.0)
}

/// Mean and standard error from `n_batches` batch means.
fn batch_mean(x: &[f64], n_batches: usize) -> (f64, f64) {
    let len = x.len() / n_batches;
    let means: Vec<f64> = x.chunks_exact(len).map(|c| c.iter().sum::<f64>() / len as f64).collect();
    let m = means.iter().sum::<f64>() / means.len() as f64;
    let var = means.iter().map(|b| (b - m).powi(2)).sum::<f64>() / (means.len() - 1) as f64;
    (m, (var / means.len() as f64).sqrt())
}

fn main() -> ExitCode {
    let args = match parse() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("stress: {e}");
            return ExitCode::from(2);
        }
    };
    let w0 = omega0(args.alpha);
    let cfg = match MdConfig::new(args.n, DENSITY, args.alpha, w0, args.seed) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("stress: {e}");
            return ExitCode::from(2);
        }
    };
    let mut e = MdEngine::new(&cfg).expect("placement at n sigma^2 = 0.01");
    println!(
        "stress: N = {} alpha = {} omega0 = {w0:.5} seed = {} target {:.3e} collisions, samples every {} t*",
        args.n, args.alpha, args.seed, args.collisions as f64, args.sample_interval
    );
    let started = Instant::now();
    let dt = args.sample_interval;
    // Relaxation: 50 collisions per particle.
    while e.collisions_per_particle() < 50.0 {
        let next = e.tau() + dt;
        if let Err(err) = e.advance_to(next) {
            println!("stopped during relaxation at tau = {:.1}: {err}", e.tau());
            return ExitCode::from(if err.is_collapse() { 3 } else { 1 });
        }
    }
    let tau0 = e.tau();
    let c0 = e.collisions();
    let d0 = e.energy_dissipated();
    let n = args.n as f64;
    let e_start = n * e.kinetic_energy_per_particle();
    let mut temps = Vec::new();
    let mut injected = 0.0;
    let mut e_prev = e_start;
    let mut momentum_max: f64 = 0.0;
    let mut clustering_max: f64 = 0.0;
    let mut brute_overlaps = 0usize;
    let check_every = (args.collisions / args.overlap_checks.max(1)).max(1);
    let mut next_check = c0 + check_every;
    let mut k = 0u64;
    while e.collisions() - c0 < args.collisions {
        k += 1;
        if let Err(err) = e.advance_to(tau0 + k as f64 * dt) {
            println!("stopped at tau = {:.1} after {} collisions: {err}", e.tau(), e.collisions() - c0);
            return ExitCode::from(if err.is_collapse() { 3 } else { 1 });
        }
        let s = e.sample();
        if !(s.temperature.is_finite() && s.w.0.is_finite() && s.w.1.is_finite()) {
            println!("non-finite sample at tau = {}", e.tau());
            return ExitCode::from(1);
        }
        temps.push(s.temperature);
        momentum_max = momentum_max.max(s.momentum);
        let e_now = n * e.kinetic_energy_per_particle();
        injected += 2.0 * w0 * 0.5 * (e_prev + e_now) * dt;
        e_prev = e_now;
        if e.collisions() >= next_check {
            next_check += check_every;
            let found = e.count_overlaps_brute_force();
            brute_overlaps += found;
            clustering_max = clustering_max.max(e.clustering());
            let done = (e.collisions() - c0) as f64;
            let wall = started.elapsed().as_secs_f64();
            // Running figures, so that a run cut short still reports them.
            let mean_t = temps.iter().sum::<f64>() / temps.len() as f64;
            let d = e.energy_dissipated() - d0;
            let bal = (d - (injected - (e_now - e_start))) / d;
            println!(
                "  {:.3e} collisions, tau = {:.0} t*, T_g = {:.4} (mean so far {mean_t:.5}), |p|/N = {:.2e} \
                 (max {momentum_max:.2e}), overlaps {} (engine {}), clustering {:.1}, energy balance {bal:+.2e}, \
                 {:.0} s, {:.3e} coll/s",
                done,
                e.tau() - tau0,
                s.temperature,
                s.momentum,
                found,
                e.overlaps(),
                e.clustering(),
                wall,
                done / wall
            );
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let collisions = e.collisions() - c0;
    let span = e.tau() - tau0;
    let half = temps.len() / 2;
    let (t1, se1) = batch_mean(&temps[..half], 20);
    let (t2, se2) = batch_mean(&temps[half..2 * half], 20);
    let (t_all, se_all) = batch_mean(&temps, 40);
    let z = (t1 - t2) / (se1 * se1 + se2 * se2).sqrt();
    let dissipated = e.energy_dissipated() - d0;
    let e_end = n * e.kinetic_energy_per_particle();
    let balance = injected - (e_end - e_start);
    let rel = (dissipated - balance) / dissipated;
    let rate = 2.0 * collisions as f64 / (n * span);
    println!(
        "result: {collisions} collisions over {span:.1} t* in {wall:.0} s ({:.3e} coll/s)",
        collisions as f64 / wall
    );
    println!("  collisions per particle per t* = {rate:.5}");
    println!(
        "  overlaps: engine counter {}, brute force {brute_overlaps} at {} checks",
        e.overlaps(),
        args.overlap_checks
    );
    println!("  max |momentum| per particle = {momentum_max:.3e} m v_th; max clustering {clustering_max:.1}");
    println!(
        "  T_g: all {t_all:.5} +- {se_all:.5}; first half {t1:.5} +- {se1:.5}, second half {t2:.5} +- {se2:.5}, z = {z:+.2}"
    );
    println!(
        "  energy: dissipated D = {dissipated:.6e}, 2 omega0 int E dtau - dE = {balance:.6e} \
         (injected {injected:.6e}, dE = {:.3e}), relative difference {rel:+.2e}",
        e_end - e_start
    );
    let ok = e.overlaps() == 0 && brute_overlaps == 0 && momentum_max < 1e-6 && z.abs() < 4.0 && rel.abs() < 1e-3;
    println!("  verdict: {}", if ok { "PASS" } else { "FAIL" });
    if ok { ExitCode::SUCCESS } else { ExitCode::from(1) }
}
