//! Both collision rescans on one ensemble of seeds (BENCHMARKS.md, "MD cost
//! model"): `cargo run --release -p granflux-engine --example md_ensemble -- N ALPHA TAU SEEDS`.
//!
//! Each seed runs as `granflux simulate` does (relax 50 collisions per disk,
//! then TAU t* sampled every 0.1 t*) once with `separate` and once with
//! `shared`; prints, per path, the mean steady temperature over seeds with
//! its standard error from the spread of the seeds, the collisions, and
//! whether the two paths' samples are the same to the bit.
use granflux_engine::md::{CollisionRescan, MdConfig, MdEngine};
use granflux_engine::{Engine, RunPlan, Sample, SampleBuffer, run};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(1000, |s| s.parse().unwrap());
    let alpha: f64 = args.get(2).map_or(0.8, |s| s.parse().unwrap());
    let tau: f64 = args.get(3).map_or(1000.0, |s| s.parse().unwrap());
    let seeds: u64 = args.get(4).map_or(16, |s| s.parse().unwrap());
    let a2 = 16.0 * (1.0 - alpha) * (1.0 - 2.0 * alpha * alpha)
        / (57.0 - 25.0 * alpha + 30.0 * alpha * alpha - 30.0 * alpha.powi(3));
    let omega0 = 0.5 * (1.0 - alpha * alpha) * (std::f64::consts::PI / 2.0).sqrt() * (1.0 + 3.0 * a2 / 16.0);
    let plan = RunPlan { relax_collisions_per_particle: 50.0, duration: tau, sample_interval: 0.1 };
    let paths = [CollisionRescan::Separate, CollisionRescan::Shared];
    let mut t_means = [Vec::new(), Vec::new()];
    let mut collisions = [0u64; 2];
    let mut identical = 0;
    for seed in 1..=seeds {
        let runs: Vec<Vec<Sample>> = paths
            .iter()
            .enumerate()
            .map(|(p, &rescan)| {
                let mut cfg = MdConfig::new(n, 0.01, alpha, omega0, seed).unwrap();
                cfg.collision_rescan = rescan;
                let mut e = MdEngine::new(&cfg).unwrap();
                let mut buf = SampleBuffer::default();
                run(&mut e, &plan, &mut buf).unwrap();
                collisions[p] += e.collisions();
                assert_eq!(e.overlaps(), 0);
                let t = buf.samples.iter().map(|s| s.temperature).sum::<f64>() / buf.samples.len() as f64;
                t_means[p].push(t);
                buf.samples
            })
            .collect();
        let bits = |v: &[Sample]| -> Vec<u64> {
            v.iter()
                .flat_map(|s| [s.tau, s.w_re, s.w_im, s.wy_re, s.wy_im, s.temperature].map(f64::to_bits))
                .chain(v.iter().map(|s| s.collisions))
                .collect()
        };
        identical += (bits(&runs[0]) == bits(&runs[1])) as u64;
    }
    for (p, rescan) in paths.iter().enumerate() {
        let t = &t_means[p];
        let m = t.iter().sum::<f64>() / t.len() as f64;
        let var = t.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (t.len() - 1) as f64;
        println!(
            "rescan={} seeds={seeds} T_g={m:.6} err={:.6} rel_err={:.5} collisions={}",
            rescan.name(),
            (var / t.len() as f64).sqrt(),
            (var / t.len() as f64).sqrt() / m,
            collisions[p]
        );
    }
    println!("identical_seeds={identical}/{seeds}");
}
