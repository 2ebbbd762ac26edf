//! Quick MD throughput probe: `cargo run --release -p granflux-engine --example md_rate -- N ALPHA OCCUPANCY TAU [DT_SAMPLE] [RESCAN]`
//! (RESCAN: `separate` or `shared`, `MdConfig::collision_rescan`; absent: the engine's default).
//! Relaxes to tau = 5 t*, then advances to TAU sampling every DT_SAMPLE
//! (0.1) t*. `coll/s=` is collisions per CPU second of this thread over the
//! sampled phase (`wall_coll/s=` the same per wall second).
use granflux_engine::{
    Engine,
    md::{MdConfig, MdEngine},
};
use std::time::Instant;

#[path = "common/cpu.rs"]
mod cpu;
use cpu::thread_cpu_seconds;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(1000, |s| s.parse().unwrap());
    let alpha: f64 = args.get(2).map_or(0.8, |s| s.parse().unwrap());
    let occ: f64 = args.get(3).map_or(1.0, |s| s.parse().unwrap());
    let tau: f64 = args.get(4).map_or(50.0, |s| s.parse().unwrap());
    let dts: f64 = args.get(5).map_or(0.1, |s| s.parse().unwrap());
    let omega0 = granflux_omega0(alpha);
    let mut cfg = MdConfig::new(n, 0.01, alpha, omega0, 1).unwrap();
    cfg.cell_occupancy = occ;
    if let Some(r) = args.get(6) {
        cfg.collision_rescan = r.parse().unwrap();
    }
    let mut e = MdEngine::new(&cfg).unwrap();
    e.advance_to(5.0).unwrap();
    let s0 = e.stats();
    let t = Instant::now();
    let cpu0 = thread_cpu_seconds();
    let mut k = 0;
    // Checksum of the bits of every sample: the same seed and build must
    // print the same value, and a pure layout change must not move it.
    let mut checksum = 0u64;
    while e.tau() < tau {
        k += 1;
        e.advance_to(5.0 + k as f64 * dts).unwrap();
        let x = e.sample();
        for v in [x.w.0, x.w.1, x.wy.0, x.wy.1, x.temperature, x.momentum] {
            checksum = (checksum.rotate_left(7) ^ v.to_bits()).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    let dt = t.elapsed().as_secs_f64();
    let cpu = thread_cpu_seconds() - cpu0;
    let s = e.stats();
    let c = (s.collisions - s0.collisions) as f64;
    println!(
        "n={n} alpha={alpha} occ={occ} cells={} coll/s={:.3e} wall_coll/s={:.3e} cross/coll={:.2} stale/coll={:.2} pred/coll={:.1} T={:.4} overlaps={} total_collisions={} checksum={checksum:016x}",
        e.cells_per_side(),
        c / cpu,
        c / dt,
        (s.crossings - s0.crossings) as f64 / c,
        (s.stale_events - s0.stale_events) as f64 / c,
        (s.predictions - s0.predictions) as f64 / c,
        e.sample().temperature,
        s.overlaps,
        s.collisions
    );
}

fn granflux_omega0(alpha: f64) -> f64 {
    let a2 = 16.0 * (1.0 - alpha) * (1.0 - 2.0 * alpha * alpha)
        / (57.0 - 25.0 * alpha + 30.0 * alpha * alpha - 30.0 * alpha.powi(3));
    0.5 * (1.0 - alpha * alpha) * (std::f64::consts::PI / 2.0).sqrt() * (1.0 + 3.0 * a2 / 16.0)
}
