//! Probe of strongly inelastic MD runs: prints the collision rate and the
//! clustering indicator every t* until `TAU` or the collapse guard stops
//! the run: `cargo run --release -p granflux-engine --example collapse_probe -- N DENSITY ALPHA TAU [SEED]`.
use granflux_engine::Engine;
use granflux_engine::md::{MdConfig, MdEngine};
use std::time::Instant;

fn omega0(alpha: f64) -> f64 {
    let a2 = 16.0 * (1.0 - alpha) * (1.0 - 2.0 * alpha * alpha)
        / (57.0 - 25.0 * alpha + 30.0 * alpha * alpha - 30.0 * alpha.powi(3));
    0.5 * (1.0 - alpha * alpha) * (std::f64::consts::PI / 2.0).sqrt() * (1.0 + 3.0 * a2 / 16.0)
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let n: usize = a[1].parse().unwrap();
    let density: f64 = a[2].parse().unwrap();
    let alpha: f64 = a[3].parse().unwrap();
    let tau: f64 = a[4].parse().unwrap();
    let seed: u64 = a.get(5).map_or(1, |s| s.parse().unwrap());
    let mut e = MdEngine::new(&MdConfig::new(n, density, alpha, omega0(alpha), seed).unwrap()).unwrap();
    let start = Instant::now();
    let mut last = 0;
    let mut t = 0.0;
    let mut k = 0;
    while t < tau {
        t += 1.0;
        k += 1;
        if let Err(err) = e.advance_to(t) {
            println!("tau {t}: {err} (collapse: {}) after {:.1} s", err.is_collapse(), start.elapsed().as_secs_f64());
            return;
        }
        let c = e.collisions();
        if k % 10 == 0 || t >= tau {
            println!(
                "tau {t}: {:.3} coll/particle/t*, T_g {:.4}, clustering {:.1}, {:.1} s",
                2.0 * (c - last) as f64 / n as f64,
                e.sample().temperature,
                e.clustering(),
                start.elapsed().as_secs_f64()
            );
        }
        last = c;
    }
    println!("completed {tau} t*, {} collisions, {} overlaps", e.collisions(), e.overlaps());
}
