//! Micro-benchmark of the correlation kernel: lag sums of 10^6 complex
//! samples for 512 lags (the default first max lag), FFT versus direct.
//! `cargo bench -p granflux-analysis --bench correlation`

use criterion::{Criterion, criterion_group, criterion_main};
use granflux_analysis::correlation::{lag_sums, lag_sums_direct};
use std::hint::black_box;

fn series(n: usize) -> (Vec<f64>, Vec<f64>) {
    // A deterministic, decorrelating signal (no RNG needed for timing).
    let re = (0..n).map(|t| ((t as f64) * 0.7).sin() + ((t * t % 1009) as f64) / 1009.0).collect();
    let im = (0..n).map(|t| ((t as f64) * 1.3).cos() - ((t * 7 % 997) as f64) / 997.0).collect();
    (re, im)
}

fn bench(c: &mut Criterion) {
    let (re, im) = series(1_000_000);
    let mut group = c.benchmark_group("lag_sums_1e6_samples_512_lags");
    group.sample_size(10);
    group.bench_function("fft", |b| b.iter(|| lag_sums(black_box(&re), black_box(&im), 0, re.len(), 512).unwrap()));
    group.bench_function("direct", |b| {
        b.iter(|| lag_sums_direct(black_box(&re), black_box(&im), 0, re.len(), 512).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
