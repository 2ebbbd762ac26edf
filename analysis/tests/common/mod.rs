//! Synthetic data shared by the integration tests.

#![allow(dead_code)]

use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

/// A stationary complex Ornstein-Uhlenbeck series sampled every `dt`:
/// W(t + dt) = phi W(t) + sqrt(A (1 - phi^2)) xi, phi = exp(-dt / tau0), with
/// xi complex Gaussian of E|xi|^2 = 1 and W(0) drawn from the stationary law.
/// Then E[W(t) W*(t + l dt)] = A exp(-l dt / tau0) exactly (real, no
/// discretisation error: the sampled OU process is an exact AR(1)).
pub(crate) fn complex_ou(n: usize, dt: f64, tau0: f64, amplitude: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let phi = (-dt / tau0).exp();
    let half = std::f64::consts::FRAC_1_SQRT_2;
    let mut gauss = move || -> f64 { rng.sample::<f64, _>(StandardNormal) * half };
    let kick = (amplitude * (1.0 - phi * phi)).sqrt();
    let mut re = Vec::with_capacity(n);
    let mut im = Vec::with_capacity(n);
    let (mut x, mut y) = (amplitude.sqrt() * gauss(), amplitude.sqrt() * gauss());
    for _ in 0..n {
        re.push(x);
        im.push(y);
        x = phi * x + kick * gauss();
        y = phi * y + kick * gauss();
    }
    (re, im)
}

/// Sample mean and sample standard deviation (n - 1).
pub(crate) fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}
