//! DSMC throughput as sweeps run it, for paired comparisons of builds:
//! `cargo run --release -p granflux-engine --example dsmc_run -- SCHEME F TAU [CELLS]`.
//! N = 1000, n sigma^2 = 0.01, alpha = 0.8, dt = 0.02 t*, CELLS x CELLS cells
//! (default 20); relaxes 20 t*, then advances TAU t* sampling every 0.1 t*
//! (5 steps). Prints the particle-steps per CPU second of this thread over
//! the sampled phase (`rate=`), and a checksum of the bits of every sample:
//! the same seed and build print the same value, and a change that keeps
//! the trajectories must not move it.
use granflux_engine::Engine;
use granflux_engine::dsmc::{CollisionScheme, DsmcConfig, DsmcEngine};

#[path = "common/cpu.rs"]
mod cpu;
use cpu::thread_cpu_seconds;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scheme: CollisionScheme = args.get(1).map_or("paper", String::as_str).parse().unwrap();
    let f: f64 = args.get(2).map_or(10.0, |s| s.parse().unwrap());
    let tau: f64 = args.get(3).map_or(20.0, |s| s.parse().unwrap());
    let cells: usize = args.get(4).map_or(20, |s| s.parse().unwrap());
    let cfg = DsmcConfig::new(1000, 0.01, 0.8, 0.22467, 1, f, cells, 0.02, scheme).unwrap();
    let mut e = DsmcEngine::new(&cfg).unwrap();
    e.advance_to(20.0).unwrap();
    let s0 = e.stats();
    let t0 = thread_cpu_seconds();
    let mut checksum = 0u64;
    let n_samples = (tau / 0.1).round() as u64;
    for k in 1..=n_samples {
        e.advance_to(20.0 + k as f64 * 0.1).unwrap();
        let x = e.sample();
        for v in [x.w.0, x.w.1, x.wy.0, x.wy.1, x.temperature, x.momentum] {
            checksum = (checksum.rotate_left(7) ^ v.to_bits()).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    let cpu = thread_cpu_seconds() - t0;
    let s = e.stats().since(&s0);
    println!(
        "dsmc {scheme} fN={} cells={cells} rate={:.4e} cpu={cpu:.3} collisions={} total_particle_steps={} checksum={checksum:016x}",
        e.n_fictive(),
        s.particle_steps as f64 / cpu,
        s.collisions,
        e.stats().particle_steps
    );
}
