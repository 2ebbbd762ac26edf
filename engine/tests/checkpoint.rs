//! Exact checkpoint and resume: a run resumed from a checkpoint
//! emits the same samples, bit for bit, as the uninterrupted run; taking
//! checkpoints does not change a run; checkpoints of another engine, point
//! or plan, and corrupted bytes, are refused with an error naming
//! `checkpoint`.

use std::ops::ControlFlow;

use granflux_engine::dsmc::{CollisionScheme, DsmcConfig, DsmcEngine};
use granflux_engine::md::{MdConfig, MdEngine};
use granflux_engine::{
    Checkpoint, Engine, EngineError, Observer, RunPlan, RunSummary, Sample, resume, run, run_checkpointed,
};

/// Keeps every sample and every checkpoint (as bytes, as a worker would
/// send them).
#[derive(Default)]
struct Recorder {
    /// Index of the first sample this observer sees (a resumed run's).
    first: u64,
    samples: Vec<Sample>,
    checkpoints: Vec<(u64, Vec<u8>)>,
}

impl Observer for Recorder {
    fn on_sample(&mut self, sample: &Sample) -> ControlFlow<()> {
        self.samples.push(*sample);
        ControlFlow::Continue(())
    }
    fn checkpoint(&mut self, samples_emitted: u64, cp: &Checkpoint) {
        assert_eq!(cp.samples_emitted(), samples_emitted);
        assert_eq!(samples_emitted, self.first + self.samples.len() as u64);
        self.checkpoints.push((samples_emitted, cp.to_bytes()));
    }
}

fn bits(s: &Sample) -> [u64; 8] {
    [
        s.tau.to_bits(),
        s.w_re.to_bits(),
        s.w_im.to_bits(),
        s.wy_re.to_bits(),
        s.wy_im.to_bits(),
        s.temperature.to_bits(),
        s.collisions,
        s.momentum.to_bits(),
    ]
}

fn assert_same(a: &[Sample], b: &[Sample], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: sample counts");
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        assert_eq!(bits(x), bits(y), "{what}: sample {k} differs: {x:?} vs {y:?}");
    }
}

fn summary_bits(s: &RunSummary) -> (u64, u64, u64, u64, u64, bool) {
    (s.samples, s.tau_relax.to_bits(), s.relax_collisions, s.collisions, s.momentum_max.to_bits(), s.stopped_early)
}

fn omega0(alpha: f64) -> f64 {
    let a2 = 16.0 * (1.0 - alpha) * (1.0 - 2.0 * alpha * alpha)
        / (57.0 - 25.0 * alpha + 30.0 * alpha * alpha - 30.0 * alpha.powi(3));
    0.5 * (1.0 - alpha * alpha) * (std::f64::consts::PI / 2.0).sqrt() * (1.0 + 3.0 * a2 / 16.0)
}

/// Runs `make()` uninterrupted with checkpoints every `every` samples, and
/// without any; resumes from the checkpoints at positions `picks` of the
/// list (after a round trip through bytes) on a fresh engine; everything
/// after the checkpoint must match bit for bit, later checkpoints
/// included.
fn check_resume<E: Engine>(make: impl Fn() -> E, plan: &RunPlan, every: u64, picks: &[usize], what: &str) {
    let mut full = Recorder::default();
    let full_summary = run_checkpointed(&mut make(), plan, every, &mut full).unwrap();
    assert!(
        full.checkpoints.len() > picks.iter().copied().max().unwrap(),
        "{what}: {} checkpoints",
        full.checkpoints.len()
    );
    let mut plain = Recorder::default();
    let plain_summary = run(&mut make(), plan, &mut plain).unwrap();
    assert!(plain.checkpoints.is_empty());
    assert_same(&full.samples, &plain.samples, &format!("{what}: with and without checkpoints"));
    assert_eq!(summary_bits(&full_summary), summary_bits(&plain_summary));
    for &pick in picks {
        let (at, bytes) = &full.checkpoints[pick];
        let cp = Checkpoint::from_bytes(bytes).unwrap();
        assert_eq!(cp.to_bytes(), *bytes, "{what}: re-encoding changes the bytes");
        let mut resumed = Recorder { first: *at, ..Recorder::default() };
        let summary = resume(&mut make(), plan, every, &cp, &mut resumed).unwrap();
        let k = *at as usize;
        assert_same(&resumed.samples, &full.samples[k..], &format!("{what}: resumed at sample {k}"));
        assert_eq!(resumed.checkpoints, full.checkpoints[pick + 1..], "{what}: later checkpoints");
        assert_eq!(summary_bits(&summary), summary_bits(&full_summary), "{what}: summary");
    }
}

fn md_config(alpha: f64, seed: u64) -> MdConfig {
    MdConfig::new(300, 0.01, alpha, omega0(alpha), seed).unwrap()
}

/// MD checkpoints fall on rebases (every 5 t* by default): 40 t* of
/// samples every 0.1 t* give 7 of them with checkpoint_every = 10.
#[test]
fn md_resumes_bit_identically() {
    let plan = RunPlan { relax_collisions_per_particle: 5.0, duration: 40.0, sample_interval: 0.1 };
    for alpha in [0.8, 1.0] {
        let cfg = md_config(alpha, 5);
        check_resume(|| MdEngine::new(&cfg).unwrap(), &plan, 10, &[0, 3], &format!("MD alpha = {alpha}"));
    }
    // A short rebase interval and a sample interval above it: every sample
    // is a rebase, so checkpoints come exactly every `every` samples.
    let mut cfg = md_config(0.8, 9);
    cfg.rebase_interval = 0.3;
    let plan = RunPlan { relax_collisions_per_particle: 2.0, duration: 30.0, sample_interval: 0.5 };
    let mut rec = Recorder::default();
    run_checkpointed(&mut MdEngine::new(&cfg).unwrap(), &plan, 4, &mut rec).unwrap();
    let at: Vec<u64> = rec.checkpoints.iter().map(|c| c.0).collect();
    assert_eq!(at, (1..15).map(|i| 4 * i).collect::<Vec<_>>());
    check_resume(|| MdEngine::new(&cfg).unwrap(), &plan, 4, &[1, 12], "MD short rebase interval");
}

fn dsmc_config(scheme: CollisionScheme, f: f64, cells: usize, seed: u64) -> DsmcConfig {
    DsmcConfig::new(200, 0.01, 0.8, omega0(0.8), seed, f, cells, 0.02, scheme).unwrap()
}

/// DSMC checkpoints come exactly every `every` samples (any step is exact).
#[test]
fn dsmc_resumes_bit_identically() {
    let plan = RunPlan { relax_collisions_per_particle: 3.0, duration: 20.0, sample_interval: 0.1 };
    for scheme in [CollisionScheme::Paper, CollisionScheme::Ntc] {
        for (f, cells) in [(10.0, 1), (10.0, 5), (1.5, 4)] {
            let cfg = dsmc_config(scheme, f, cells, 11);
            let what = format!("DSMC {scheme} f = {f} M = {cells}");
            check_resume(|| DsmcEngine::new(&cfg).unwrap(), &plan, 7, &[0, 13, 27], &what);
        }
    }
}

/// A resumed run may be longer than the original (samples placed by index).
#[test]
fn resume_with_a_longer_duration_extends_the_run() {
    let cfg = dsmc_config(CollisionScheme::Ntc, 10.0, 3, 4);
    let short = RunPlan { relax_collisions_per_particle: 2.0, duration: 6.0, sample_interval: 0.1 };
    let long = RunPlan { duration: 12.0, ..short };
    let mut a = Recorder::default();
    run_checkpointed(&mut DsmcEngine::new(&cfg).unwrap(), &short, 20, &mut a).unwrap();
    let mut b = Recorder::default();
    run(&mut DsmcEngine::new(&cfg).unwrap(), &long, &mut b).unwrap();
    let (at, bytes) = a.checkpoints.last().unwrap();
    let mut c = Recorder { first: *at, ..Recorder::default() };
    resume(&mut DsmcEngine::new(&cfg).unwrap(), &long, 0, &Checkpoint::from_bytes(bytes).unwrap(), &mut c).unwrap();
    assert_same(&c.samples, &b.samples[*at as usize..], "extended");
}

fn first_checkpoint<E: Engine>(mut e: E, plan: &RunPlan) -> Checkpoint {
    let mut rec = Recorder::default();
    run_checkpointed(&mut e, plan, 1, &mut rec).unwrap();
    Checkpoint::from_bytes(&rec.checkpoints[0].1).unwrap()
}

fn checkpoint_error(r: Result<RunSummary, EngineError>) -> String {
    match r {
        Err(EngineError::InvalidParameter { name: "checkpoint", value, allowed }) => format!("{value}: {allowed}"),
        other => panic!("expected a checkpoint error, got {other:?}"),
    }
}

#[test]
fn checkpoints_of_another_engine_point_or_plan_are_refused() {
    let plan = RunPlan { relax_collisions_per_particle: 2.0, duration: 12.0, sample_interval: 0.5 };
    let md_cfg = md_config(0.8, 1);
    let md_cp = first_checkpoint(MdEngine::new(&md_cfg).unwrap(), &plan);
    let dsmc_cfg = dsmc_config(CollisionScheme::Paper, 10.0, 4, 1);
    let dsmc_cp = first_checkpoint(DsmcEngine::new(&dsmc_cfg).unwrap(), &plan);
    let sink = &mut Recorder::default();

    let msg = checkpoint_error(resume(&mut DsmcEngine::new(&dsmc_cfg).unwrap(), &plan, 0, &md_cp, sink));
    assert!(msg.contains("MD N = 300") && msg.contains("another engine"), "{msg}");
    let msg = checkpoint_error(resume(&mut MdEngine::new(&md_cfg).unwrap(), &plan, 0, &dsmc_cp, sink));
    assert!(msg.contains("DSMC N = 200") && msg.contains("another engine"), "{msg}");
    // Another point: seed, alpha, or an engine-specific field.
    for other in [md_config(0.8, 2), md_config(0.85, 1), MdConfig { cell_occupancy: 2.0, ..md_config(0.8, 1) }] {
        let msg = checkpoint_error(resume(&mut MdEngine::new(&other).unwrap(), &plan, 0, &md_cp, sink));
        assert!(msg.contains("another point"), "{msg}");
    }
    for other in [dsmc_config(CollisionScheme::Ntc, 10.0, 4, 1), dsmc_config(CollisionScheme::Paper, 10.0, 5, 1)] {
        let msg = checkpoint_error(resume(&mut DsmcEngine::new(&other).unwrap(), &plan, 0, &dsmc_cp, sink));
        assert!(msg.contains("another point"), "{msg}");
    }
    // Another plan.
    let other_plan = RunPlan { sample_interval: 0.25, ..plan };
    let msg = checkpoint_error(resume(&mut MdEngine::new(&md_cfg).unwrap(), &other_plan, 0, &md_cp, sink));
    assert!(msg.contains("sample-interval = 0.5") && msg.contains("sample-interval = 0.25"), "{msg}");
    let other_plan = RunPlan { relax_collisions_per_particle: 3.0, ..plan };
    checkpoint_error(resume(&mut DsmcEngine::new(&dsmc_cfg).unwrap(), &other_plan, 0, &dsmc_cp, sink));
    assert!(sink.samples.is_empty());
}

/// Every single-byte corruption and every truncation of real checkpoints
/// (MD and DSMC) is refused; the checksum catches them (FNV-1a changes
/// with any single byte).
#[test]
fn corrupted_or_truncated_checkpoints_are_refused() {
    let plan = RunPlan { relax_collisions_per_particle: 1.0, duration: 6.0, sample_interval: 0.5 };
    let small_md = MdConfig::new(60, 0.01, 0.8, omega0(0.8), 3).unwrap();
    let small_dsmc = DsmcConfig::new(20, 0.01, 0.8, omega0(0.8), 3, 2.0, 2, 0.025, CollisionScheme::Ntc).unwrap();
    for cp in [
        first_checkpoint(MdEngine::new(&small_md).unwrap(), &plan),
        first_checkpoint(DsmcEngine::new(&small_dsmc).unwrap(), &plan),
    ] {
        let bytes = cp.to_bytes();
        for len in 0..bytes.len() {
            assert!(Checkpoint::from_bytes(&bytes[..len]).is_err(), "truncated to {len} bytes");
        }
        for i in 0..bytes.len() {
            for flip in [0x01u8, 0x80, 0xff] {
                let mut bad = bytes.clone();
                bad[i] ^= flip;
                let err = Checkpoint::from_bytes(&bad).unwrap_err();
                assert!(matches!(err, EngineError::InvalidParameter { name: "checkpoint", .. }), "{err}");
            }
        }
        let mut longer = bytes.clone();
        longer.insert(20, 0);
        assert!(Checkpoint::from_bytes(&longer).is_err());
        let mut v2 = bytes.clone();
        v2[8] = 2;
        let err = Checkpoint::from_bytes(&v2).unwrap_err().to_string();
        assert!(err.contains("format version 2"), "{err}");
        assert!(Checkpoint::from_bytes(b"PAR1 not a checkpoint at all").unwrap_err().to_string().contains("GFLXCKPT"));
    }
}
