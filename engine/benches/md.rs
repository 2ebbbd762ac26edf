//! Criterion benchmark of the MD engine: collisions per second on one core
//! at n sigma^2 = 0.01, alpha = 0.8, N = 1000 and 10000.
//!
//! `cargo bench -p granflux-engine --bench md`. Each iteration advances a
//! relaxed system by 0.5 t* (about 625 collisions per 1000 disks) and takes
//! one sample; the throughput is reported in collisions.

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use granflux_engine::Engine;
use granflux_engine::md::{MdConfig, MdEngine};

fn omega0(alpha: f64) -> f64 {
    let a2 = 16.0 * (1.0 - alpha) * (1.0 - 2.0 * alpha * alpha)
        / (57.0 - 25.0 * alpha + 30.0 * alpha * alpha - 30.0 * alpha.powi(3));
    0.5 * (1.0 - alpha * alpha) * (std::f64::consts::PI / 2.0).sqrt() * (1.0 + 3.0 * a2 / 16.0)
}

fn bench_md(c: &mut Criterion) {
    let mut group = c.benchmark_group("md_collisions");
    group.sample_size(20);
    for n in [1000usize, 10_000] {
        let cfg = MdConfig::new(n, 0.01, 0.8, omega0(0.8), 1).unwrap();
        let mut engine = MdEngine::new(&cfg).unwrap();
        engine.advance_to(10.0).unwrap();
        // Every iteration replays the same 0.5 t* from the same relaxed
        // state (a clone), so the work per iteration is fixed and known:
        // N = 10^4 at alpha = 0.8 is shear-unstable and would otherwise
        // drift into a state with another collision rate.
        let mut probe = engine.clone();
        probe.advance_to(10.5).unwrap();
        group.throughput(Throughput::Elements(probe.collisions() - engine.collisions()));
        group.bench_function(format!("n{n}"), |b| {
            b.iter_batched(
                || engine.clone(),
                |mut e| {
                    e.advance_to(10.5).unwrap();
                    std::hint::black_box(e.sample());
                    e
                },
                BatchSize::LargeInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, bench_md);
criterion_main!(benches);
