//! DSMC throughput on a shared machine: best of 15 repeats of 20 x (0.1 t* = 5 steps [+ one sample]),
//! N = 1000, 20 x 20 cells, dt = 0.02, f = 10 and 100, both schemes; also a W sample with `f64::sin_cos`.
//! `cargo run --release -p granflux-engine --example dsmc_rate`
use granflux_engine::Engine;
use granflux_engine::dsmc::{CollisionScheme, DsmcConfig, DsmcEngine};
use std::time::Instant;
fn main() {
    for scheme in [CollisionScheme::Paper, CollisionScheme::Ntc] {
        for f in [10.0, 100.0] {
            let cfg = DsmcConfig::new(1000, 0.01, 0.8, 0.22467, 1, f, 20, 0.02, scheme).unwrap();
            let mut e = DsmcEngine::new(&cfg).unwrap();
            e.advance_to(20.0).unwrap();
            let (mut best_s, mut best_w) = (f64::MAX, f64::MAX);
            let mut best_sample = f64::MAX;
            for _ in 0..15 {
                let t = Instant::now();
                for _ in 0..20 {
                    let tt = e.tau() + 0.1;
                    e.advance_to(tt).unwrap();
                }
                best_s = best_s.min(t.elapsed().as_secs_f64());
                let t = Instant::now();
                for _ in 0..20 {
                    let tt = e.tau() + 0.1;
                    e.advance_to(tt).unwrap();
                    std::hint::black_box(e.sample());
                }
                best_w = best_w.min(t.elapsed().as_secs_f64());
                let t = Instant::now();
                for _ in 0..20 {
                    std::hint::black_box(e.sample());
                }
                best_sample = best_sample.min(t.elapsed().as_secs_f64());
            }
            let (pos, vel) = (e.positions_now(), e.velocities_now());
            let k = std::f64::consts::TAU / e.box_side();
            let mut best_std = f64::MAX;
            for _ in 0..15 {
                let t = Instant::now();
                for _ in 0..20 {
                    let mut acc = [0.0f64; 7];
                    for (&(x, y), &(vx, vy)) in pos.iter().zip(&vel) {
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
                    std::hint::black_box(acc);
                }
                best_std = best_std.min(t.elapsed().as_secs_f64());
            }
            println!("  std sin_cos sample {:.2} ns/particle", best_std / 20.0 / (f * 1000.0) * 1e9);
            let ps = 100.0 * f * 1000.0;
            println!(
                "{scheme} fN={}: steps {:.1} M/s, with sampling {:.1} M/s, sample {:.2} ns/particle, share {:.1}%",
                f * 1000.0,
                ps / best_s / 1e6,
                ps / best_w / 1e6,
                best_sample / 20.0 / (f * 1000.0) * 1e9,
                100.0 * (1.0 - best_s / best_w)
            );
        }
    }
}
