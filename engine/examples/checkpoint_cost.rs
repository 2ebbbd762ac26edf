//! Size and time of checkpoints (numbers quoted in `crate::checkpoint`'s
//! docs, STABILITY.md, BENCHMARKS.md, "Distributed runner", and
//! docs/benchmarks-log.md, "Notes moved from the engine's code comments"):
//! `cargo run --release -p granflux-engine --example checkpoint_cost`.
//!
//! MD N = 1000 and DSMC f N = 10^4 (N = 1000, f = 10, 20 x 20 cells,
//! dt = 0.02) at alpha = 0.8: bytes per checkpoint, the time to take one
//! (`save_state` + `to_bytes`), to decode it and to restore it into a fresh
//! engine (for MD this includes the rebuild of every prediction), against
//! the time the run needs between two checkpoints 5 t* apart with samples
//! every 0.1 t*.

use std::time::Instant;

use granflux_engine::dsmc::{CollisionScheme, DsmcConfig, DsmcEngine};
use granflux_engine::md::{MdConfig, MdEngine};
use std::ops::ControlFlow;

use granflux_engine::{Checkpoint, Engine, Observer, RunPlan, Sample, run_checkpointed};

fn omega0(alpha: f64) -> f64 {
    let a2 = 16.0 * (1.0 - alpha) * (1.0 - 2.0 * alpha * alpha)
        / (57.0 - 25.0 * alpha + 30.0 * alpha * alpha - 30.0 * alpha.powi(3));
    0.5 * (1.0 - alpha * alpha) * (std::f64::consts::PI / 2.0).sqrt() * (1.0 + 3.0 * a2 / 16.0)
}

/// Times `to_bytes` and `from_bytes` of the checkpoints a run hands over.
#[derive(Default)]
struct Timer {
    encode: f64,
    decode: f64,
    count: usize,
    size: usize,
    last: Option<Checkpoint>,
}

impl Observer for Timer {
    fn on_sample(&mut self, _: &Sample) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
    fn checkpoint(&mut self, _: u64, cp: &Checkpoint) {
        let t = Instant::now();
        let bytes = cp.to_bytes();
        self.encode += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let back = Checkpoint::from_bytes(&bytes).unwrap();
        self.decode += t.elapsed().as_secs_f64();
        self.size = bytes.len();
        self.count += 1;
        self.last = Some(back);
    }
}

fn measure<E: Engine>(name: &str, fresh: impl Fn() -> E) {
    const REPS: usize = 20;
    // Walk in 5 t* blocks of samples every 0.1 t*: MD rebases at the end
    // of each block (rebase interval 5 t*), where save_state is exact.
    let mut e = fresh();
    let mut tau = 0.0;
    let (mut t_run, mut t_save) = (0.0, 0.0);
    for rep in 0..REPS + 4 {
        let t = Instant::now();
        for _ in 0..50 {
            tau += 0.1;
            e.advance_to(tau).unwrap();
            std::hint::black_box(e.sample());
        }
        // Rounding in the summed times can put the rebase one sample later.
        while e.save_state().is_none() {
            tau += 0.1;
            e.advance_to(tau).unwrap();
        }
        let run = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let state = e.save_state().expect("at an exact point");
        let save = t.elapsed().as_secs_f64();
        std::hint::black_box(state);
        if rep >= 4 {
            t_run += run;
            t_save += save;
        }
    }
    let plan = RunPlan { relax_collisions_per_particle: 10.0, duration: 5.0 * (REPS + 1) as f64, sample_interval: 0.1 };
    let mut timer = Timer::default();
    run_checkpointed(&mut fresh(), &plan, 50, &mut timer).unwrap();
    let cp = timer.last.take().expect("checkpoints");
    let mut t_restore = 0.0;
    for _ in 0..REPS {
        let mut other = fresh();
        let t = Instant::now();
        other.restore_state(cp.engine_state()).unwrap();
        t_restore += t.elapsed().as_secs_f64();
    }
    let ms = |x: f64, n: usize| 1e3 * x / n as f64;
    let take = ms(t_save, REPS) + ms(timer.encode, timer.count);
    println!(
        "{name}: {} bytes; save_state {:.3} ms + to_bytes {:.3} ms, from_bytes {:.3} ms, restore_state {:.3} ms; \
         5 t* of run between checkpoints {:.1} ms (taking one = {:.2e} of it, restoring = {:.2e})",
        timer.size,
        ms(t_save, REPS),
        ms(timer.encode, timer.count),
        ms(timer.decode, timer.count),
        ms(t_restore, REPS),
        ms(t_run, REPS),
        take / ms(t_run, REPS),
        ms(t_restore, REPS) / ms(t_run, REPS),
    );
}

fn main() {
    let alpha = 0.8;
    let md = MdConfig::new(1000, 0.01, alpha, omega0(alpha), 1).unwrap();
    measure("MD N = 1000", || MdEngine::new(&md).unwrap());
    let dsmc = DsmcConfig::new(1000, 0.01, alpha, omega0(alpha), 1, 10.0, 20, 0.02, CollisionScheme::Ntc).unwrap();
    measure("DSMC f N = 10^4, 20 x 20", || DsmcEngine::new(&dsmc).unwrap());
}
