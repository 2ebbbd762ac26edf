//! Event counts of the MD event loop for the cost model (BENCHMARKS.md, "MD
//! cost model"):
//! `cargo run --release -p granflux-engine --example md_cost -- N DENSITY OCCUPANCY TAU_MEASURE [ALPHA] [RESCAN]`
//! (RESCAN: `separate` or `shared`, `MdConfig::collision_rescan`; absent: the engine's default).
//!
//! Relaxes to tau = 5 t*, then advances TAU_MEASURE t* more in steps of
//! 0.1 t* without sampling (the event loop alone) inside `measure`, which is
//! not inlined so that `valgrind --tool=callgrind --collect-atstart=no
//! --toggle-collect='*md_cost*measure*'` counts the instructions of that
//! phase only. Prints the counts per collision of that phase.
use granflux_engine::{
    Engine,
    md::{MdConfig, MdEngine},
};

#[inline(never)]
fn measure(e: &mut MdEngine, tau_end: f64) {
    let mut k = 0;
    while e.tau() < tau_end - 1e-9 {
        k += 1;
        e.advance_to((5.0 + k as f64 * 0.1).min(tau_end)).unwrap();
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |i: usize, default: f64| args.get(i).map_or(default, |s| s.parse::<f64>().unwrap());
    let n = arg(1, 1000.0) as usize;
    let density = arg(2, 0.01);
    let occ = arg(3, 1.0);
    let tau = arg(4, 20.0);
    let alpha = arg(5, 0.8);
    let a2 = 16.0 * (1.0 - alpha) * (1.0 - 2.0 * alpha * alpha)
        / (57.0 - 25.0 * alpha + 30.0 * alpha * alpha - 30.0 * alpha.powi(3));
    let omega0 = 0.5 * (1.0 - alpha * alpha) * (std::f64::consts::PI / 2.0).sqrt() * (1.0 + 3.0 * a2 / 16.0);
    let mut cfg = MdConfig::new(n, density, alpha, omega0, 1).unwrap();
    cfg.cell_occupancy = occ;
    if let Some(r) = args.get(6) {
        cfg.collision_rescan = r.parse().unwrap();
    }
    let mut e = MdEngine::new(&cfg).unwrap();
    e.advance_to(5.0).unwrap();
    let (s0, q0) = (e.stats(), e.queue_updates());
    measure(&mut e, 5.0 + tau);
    let (s, q) = (e.stats(), e.queue_updates());
    let c = (s.collisions - s0.collisions) as f64;
    let per = |a: u64, b: u64| (a - b) as f64 / c;
    let l = e.box_side() / e.cells_per_side() as f64;
    println!(
        "rescan={} n={n} density={density} occ={occ} cells={} cell_side={l:.3} occ_actual={:.4} collisions={} coll_per_disk_per_tstar={:.4} cross/coll={:.4} stale/coll={:.4} pred/coll={:.3} rebases={} qset/coll={:.3} qrelink/coll={:.3} T={:.4} overlaps={} stride={} max_occupancy={}",
        cfg.collision_rescan.name(),
        e.cells_per_side(),
        density * l * l,
        c,
        2.0 * c / n as f64 / tau,
        per(s.crossings, s0.crossings),
        per(s.stale_events, s0.stale_events),
        per(s.predictions, s0.predictions),
        s.rebases - s0.rebases,
        per(q.0, q0.0),
        per(q.1, q0.1),
        e.sample().temperature,
        s.overlaps,
        e.cell_stride(),
        e.max_cell_occupancy(),
    );
}
