//! DSMC throughput in particle-steps per second (criterion reports
//! "elements/s" = fictive particles x steps / s).
//!
//! Setup: N = 1000, n sigma^2 = 0.01, alpha = 0.8, 20 x 20 cells,
//! dt = 0.02 t*, f = 10 (f N = 1e4) and f = 100 (f N = 1e5). One iteration
//! advances 0.1 t* (5 steps) and, in `with_sampling`, takes the W_perp
//! sample the run driver takes every 0.1 t*. `sample_only` isolates the
//! cost of a sample and `sample_std_sin_cos` the same sums with
//! `f64::sin_cos` (both per fictive particle). The engines are relaxed for
//! 20 t* first.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use granflux_engine::Engine;
use granflux_engine::dsmc::{CollisionScheme, DsmcConfig, DsmcEngine};
use std::hint::black_box;
use std::time::Duration;

const ALPHA: f64 = 0.8;
/// omega0(0.8) from docs/physics.md section 2.
const OMEGA0: f64 = 0.22467;
const DT: f64 = 0.02;
const INTERVAL: f64 = 0.1;

fn engine(f: f64, scheme: CollisionScheme) -> DsmcEngine {
    let cfg = DsmcConfig::new(1000, 0.01, ALPHA, OMEGA0, 1, f, 20, DT, scheme).unwrap();
    let mut e = DsmcEngine::new(&cfg).unwrap();
    e.advance_to(20.0).unwrap();
    e
}

/// W_perp, its y twin, momentum and v^2 as `DsmcEngine::sample` computes
/// them, with `f64::sin_cos`.
fn w_with_std_sin_cos(pos: &[(f64, f64)], vel: &[(f64, f64)], side: f64) -> [f64; 7] {
    let k = std::f64::consts::TAU / side;
    let mut acc = [0.0; 7];
    for (&(x, y), &(vx, vy)) in pos.iter().zip(vel) {
        let (sx, cx) = (k * x).sin_cos();
        let (sy, cy) = (k * y).sin_cos();
        acc[0] += vy * cx;
        acc[1] += vy * sx;
        acc[2] += vx * cy;
        acc[3] += vx * sy;
        acc[4] += vx;
        acc[5] += vy;
        acc[6] += vx * vx + vy * vy;
    }
    acc
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("dsmc");
    group.sample_size(20).measurement_time(Duration::from_secs(4)).warm_up_time(Duration::from_secs(1));
    let steps_per_iter = (INTERVAL / DT).round() as u64;
    for scheme in [CollisionScheme::Paper, CollisionScheme::Ntc] {
        for f in [10.0, 100.0] {
            let n_fictive = (f * 1000.0) as u64;
            let label = format!("{scheme}/fN={n_fictive}");
            group.throughput(Throughput::Elements(n_fictive * steps_per_iter));
            let mut e = engine(f, scheme);
            group.bench_function(BenchmarkId::new("with_sampling", &label), |b| {
                b.iter(|| {
                    let t = e.tau() + INTERVAL;
                    e.advance_to(t).unwrap();
                    black_box(e.sample())
                })
            });
            let mut e = engine(f, scheme);
            group.bench_function(BenchmarkId::new("steps_only", &label), |b| {
                b.iter(|| {
                    let t = e.tau() + INTERVAL;
                    e.advance_to(t).unwrap();
                    black_box(e.collisions())
                })
            });
            if scheme == CollisionScheme::Paper {
                let e = engine(f, scheme);
                group.throughput(Throughput::Elements(n_fictive));
                group.bench_function(BenchmarkId::new("sample_only", &label), |b| b.iter(|| black_box(e.sample())));
                // The same sums with `f64::sin_cos`, for the cost comparison
                // (state copied out once, outside the timing).
                let (pos, vel, side) = (e.positions_now(), e.velocities_now(), e.box_side());
                group.bench_function(BenchmarkId::new("sample_std_sin_cos", &label), |b| {
                    b.iter(|| black_box(w_with_std_sin_cos(&pos, &vel, side)))
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
