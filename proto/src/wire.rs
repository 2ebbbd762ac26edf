//! The edge between the protobuf messages and the domain types, shared by
//! the coordinator and the worker: message limits, the job specification
//! and the chunk of samples in both directions. Everything a peer sends is
//! validated here before it becomes a domain value.

use granflux_engine::dsmc::CollisionScheme;
use granflux_engine::{MAX_EXTRA_VECTORS, Modes, Sample, Shells};
use granflux_spec::{DsmcParams, EngineChoice, EngineKind, RunSpec};

use crate::v1 as pb;

/// Largest number of samples one chunk may carry.
pub const MAX_CHUNK_SAMPLES: usize = 65_536;

/// Largest gRPC message either side accepts: a chunk of
/// [`MAX_CHUNK_SAMPLES`] samples (8 columns of 8 bytes, 4 MiB) plus a
/// checkpoint (a few hundred kB at the sizes sweeps use), with room to spare.
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;

/// Largest checkpoint a worker sends with a chunk (bytes): a bigger one is
/// skipped, and the job resumes from an earlier one or from zero. With a
/// full chunk's 4 MiB of samples it stays under [`MAX_MESSAGE_BYTES`].
pub const MAX_CHECKPOINT_BYTES: usize = 48 << 20;

/// Most job slots one worker may register (a node with more cores runs
/// several workers).
pub const MAX_WORKER_SLOTS: u32 = 1024;

/// Longest hostname and version a worker may register with, in bytes (a DNS
/// name is at most 253).
pub const MAX_WORKER_NAME_BYTES: usize = 255;

/// Bytes of a samples digest (SHA-256).
pub const SAMPLES_DIGEST_BYTES: usize = 32;

/// The digest of a sequence of samples, computed the same way by a worker
/// (over the samples it computed) and by the coordinator (over the rows it
/// stored): SHA-256 over each sample's eight values in the order of
/// [`Sample`]'s fields, then its modes beyond shell 1 (re, im of each
/// vector), each as its 8 little-endian bytes (a float's IEEE bits, so two
/// digests agree exactly when every bit of every sample does; a shell-1
/// sample hashes as before the modes existed).
#[derive(Clone, Default)]
pub struct SampleDigest {
    hasher: sha2::Sha256,
    samples: u64,
}

impl SampleDigest {
    /// A digest of no samples yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one sample.
    pub fn push(&mut self, s: &Sample) {
        use sha2::Digest;
        let mut bytes = [0u8; 64];
        let words = [
            s.tau.to_bits(),
            s.w_re.to_bits(),
            s.w_im.to_bits(),
            s.wy_re.to_bits(),
            s.wy_im.to_bits(),
            s.temperature.to_bits(),
            s.collisions,
            s.momentum.to_bits(),
        ];
        for (k, w) in words.iter().enumerate() {
            bytes[8 * k..8 * k + 8].copy_from_slice(&w.to_le_bytes());
        }
        self.hasher.update(bytes);
        for &(re, im) in s.modes.as_slice() {
            self.hasher.update(re.to_bits().to_le_bytes());
            self.hasher.update(im.to_bits().to_le_bytes());
        }
        self.samples += 1;
    }

    /// The digest of `samples`, in one call.
    pub fn of(samples: &[Sample]) -> [u8; SAMPLES_DIGEST_BYTES] {
        let mut d = SampleDigest::new();
        samples.iter().for_each(|s| d.push(s));
        d.finish()
    }

    /// Samples added so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// The digest.
    pub fn finish(self) -> [u8; SAMPLES_DIGEST_BYTES] {
        use sha2::Digest;
        self.hasher.finalize().into()
    }
}

/// Whether two secrets (or digests) are equal, in time that depends only
/// on their lengths, never on where they first differ (a caller timing
/// refusals learns nothing about a secret). Lengths are not secret.
/// (`subtle`'s `ConstantTimeEq`, which also returns false for unequal
/// lengths without looking at the bytes.)
pub fn same_secret(a: &[u8], b: &[u8]) -> bool {
    use subtle::ConstantTimeEq;
    bool::from(a.ct_eq(b))
}

/// Where a job sits in its sweep, carried with its specification.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JobPlace {
    /// The job's id.
    pub job: u64,
    /// Its sweep.
    pub sweep: u64,
    /// Its point in the sweep.
    pub point: u64,
    /// Which independent-seed replica of the point it is.
    pub replica: u32,
}

/// A job's specification in its protobuf form (the coordinator's side).
pub fn spec_to_pb(place: JobPlace, s: &RunSpec) -> pb::JobSpec {
    let d = s.engine.dsmc();
    pb::JobSpec {
        job_id: place.job,
        engine: s.engine.as_str().into(),
        alpha: s.alpha,
        n: s.n as u64,
        density: s.density,
        tau: s.tau,
        sample_interval: s.sample_interval,
        relax: s.relax,
        seed: s.seed,
        f: d.map_or(0.0, |d| d.f),
        cells: d.map_or(0, |d| d.cells as u64),
        dt: d.map_or(0.0, |d| d.dt),
        collisions_scheme: d.map_or(String::new(), |d| d.scheme.as_str().into()),
        sweep_id: place.sweep,
        point_id: place.point,
        replica: place.replica,
        shells: s.shells.get(),
    }
}

/// A job specification from its protobuf form (the worker's side). The
/// engine's own validation still runs when the engine is built.
pub fn spec_from_pb(j: &pb::JobSpec) -> Result<RunSpec, String> {
    let kind: EngineKind = j.engine.parse().map_err(|e: granflux_engine::EngineError| e.to_string())?;
    let engine = match kind {
        EngineKind::Md => EngineChoice::Md,
        EngineKind::Dsmc => {
            let scheme: CollisionScheme =
                j.collisions_scheme.parse().map_err(|_| format!("collisions_scheme {:?}", j.collisions_scheme))?;
            EngineChoice::Dsmc(DsmcParams { f: j.f, cells: j.cells as usize, dt: j.dt, scheme, force: false })
        }
    };
    Ok(RunSpec {
        engine,
        alpha: j.alpha,
        n: j.n as usize,
        density: j.density,
        tau: j.tau,
        sample_interval: j.sample_interval,
        relax: j.relax,
        seed: j.seed,
        // 0: a coordinator that predates shells (shell 1 only).
        shells: Shells::new(j.shells.max(1)).map_err(|e| e.to_string())?,
    })
}

/// One chunk of an attempt's samples, numbered `seq`, whose first sample is
/// the run's sample number `first`, carrying the attempt's secret (the
/// worker's side).
pub fn chunk_from_samples(attempt: u64, secret: &[u8], seq: u64, first: u64, s: &[Sample]) -> pb::Chunk {
    pb::Chunk {
        attempt_id: attempt,
        attempt_secret: secret.to_vec(),
        seq,
        first_sample: first,
        tau: s.iter().map(|x| x.tau).collect(),
        w_re: s.iter().map(|x| x.w_re).collect(),
        w_im: s.iter().map(|x| x.w_im).collect(),
        wy_re: s.iter().map(|x| x.wy_re).collect(),
        wy_im: s.iter().map(|x| x.wy_im).collect(),
        temperature: s.iter().map(|x| x.temperature).collect(),
        collisions: s.iter().map(|x| x.collisions).collect(),
        momentum: s.iter().map(|x| x.momentum).collect(),
        checkpoint: Vec::new(),
        modes: s.iter().flat_map(|x| x.modes.as_slice().iter().flat_map(|&(re, im)| [re, im])).collect(),
    }
}

/// The samples of a chunk (the coordinator's side): at least one and at most
/// [`MAX_CHUNK_SAMPLES`], every column as long as `tau`, `modes` holding
/// `vectors` modes a sample (the job's [`granflux_engine::ModeSet`]), every
/// value finite. The error names the chunk, the attempt and what is wrong.
pub fn samples_from_chunk(c: &pb::Chunk, vectors: usize) -> Result<Vec<Sample>, String> {
    let n = c.tau.len();
    if n == 0 {
        return Err(format!("chunk {} of attempt {}: no samples", c.seq, c.attempt_id));
    }
    if n > MAX_CHUNK_SAMPLES {
        return Err(format!("chunk {} of attempt {}: {n} samples (at most {MAX_CHUNK_SAMPLES})", c.seq, c.attempt_id));
    }
    for (name, len) in [
        ("w_re", c.w_re.len()),
        ("w_im", c.w_im.len()),
        ("wy_re", c.wy_re.len()),
        ("wy_im", c.wy_im.len()),
        ("temperature", c.temperature.len()),
        ("collisions", c.collisions.len()),
        ("momentum", c.momentum.len()),
    ] {
        if len != n {
            return Err(format!(
                "chunk {} of attempt {}: column {name} has {len} values, tau has {n}",
                c.seq, c.attempt_id
            ));
        }
    }
    if vectors > MAX_EXTRA_VECTORS || c.modes.len() != 2 * vectors * n {
        return Err(format!(
            "chunk {} of attempt {}: {} mode values for {n} samples; the job's shells need {} ({vectors} vectors a sample)",
            c.seq,
            c.attempt_id,
            c.modes.len(),
            2 * vectors * n
        ));
    }
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let row = &c.modes[2 * vectors * k..2 * vectors * (k + 1)];
        let pairs: Vec<(f64, f64)> = row.chunks_exact(2).map(|p| (p[0], p[1])).collect();
        let modes = Modes::from_slice(&pairs).expect("vectors checked against the capacity");
        if !row.iter().all(|x| x.is_finite()) {
            return Err(format!("chunk {} of attempt {}: a mode of sample {k} is not finite", c.seq, c.attempt_id));
        }
        let s = Sample {
            tau: c.tau[k],
            w_re: c.w_re[k],
            w_im: c.w_im[k],
            wy_re: c.wy_re[k],
            wy_im: c.wy_im[k],
            temperature: c.temperature[k],
            collisions: c.collisions[k],
            momentum: c.momentum[k],
            modes,
        };
        if ![s.tau, s.w_re, s.w_im, s.wy_re, s.wy_im, s.temperature, s.momentum].iter().all(|x| x.is_finite()) {
            return Err(format!("chunk {} of attempt {}: sample {k} is not finite", c.seq, c.attempt_id));
        }
        out.push(s);
    }
    Ok(out)
}

/// The name users see for a sweep state: the value's name without its
/// `SWEEP_STATE_` prefix, in lower case (`running`, `done`, `failed`,
/// `cancelled`; `unspecified` for a value this build does not know).
impl pb::SweepState {
    /// `running`, `done`, `failed`, `cancelled` or `unspecified`.
    pub fn label(self) -> &'static str {
        match self {
            pb::SweepState::Unspecified => "unspecified",
            pb::SweepState::Running => "running",
            pb::SweepState::Done => "done",
            pb::SweepState::Failed => "failed",
            pb::SweepState::Cancelled => "cancelled",
        }
    }
}

impl std::fmt::Display for pb::SweepState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.label())
    }
}

/// The name users see for a target state: the value's name without its
/// `TARGET_STATE_` prefix, in lower case.
impl pb::TargetState {
    /// `running`, `met`, `max_runs` or `unspecified`.
    pub fn label(self) -> &'static str {
        match self {
            pb::TargetState::Unspecified => "unspecified",
            pb::TargetState::Running => "running",
            pb::TargetState::Met => "met",
            pb::TargetState::MaxRuns => "max_runs",
        }
    }
}

impl std::fmt::Display for pb::TargetState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.label())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn md_spec() -> RunSpec {
        RunSpec {
            engine: EngineChoice::Md,
            alpha: 0.8,
            n: 1000,
            density: 0.01,
            tau: 40.0,
            sample_interval: 0.1,
            relax: 5.0,
            seed: 7,
            shells: Shells::ONE,
        }
    }

    fn sample(k: u64) -> Sample {
        let x = k as f64;
        Sample {
            tau: 0.1 * x,
            w_re: x.sin(),
            w_im: x.cos(),
            wy_re: -x,
            wy_im: 2.0 * x,
            temperature: 1.0,
            collisions: 10 * k,
            momentum: 1e-15,
            modes: Modes::from_slice(&[(x, -x), (0.5 * x, 3.0)]).unwrap(),
        }
    }

    /// The digest depends on every bit of every sample and on their order,
    /// and not on how the samples were split into chunks.
    #[test]
    fn the_samples_digest_sees_every_bit_and_the_order() {
        let digest = |s: &[Sample]| {
            let mut d = SampleDigest::new();
            s.iter().for_each(|x| d.push(x));
            d.finish()
        };
        let run: Vec<Sample> = (0..50).map(sample).collect();
        let whole = digest(&run);
        let mut split = SampleDigest::new();
        run[..20].iter().chain(&run[20..]).for_each(|x| split.push(x));
        assert_eq!(split.samples(), 50);
        assert_eq!(split.finish(), whole);
        for field in 0..9 {
            let mut odd = run.clone();
            let s = &mut odd[33];
            match field {
                8 => {
                    let mut m = s.modes.as_slice().to_vec();
                    m[1].1 = f64::from_bits(m[1].1.to_bits() ^ 1);
                    s.modes = Modes::from_slice(&m).unwrap();
                }
                0 => s.tau = f64::from_bits(s.tau.to_bits() ^ 1),
                1 => s.w_re = f64::from_bits(s.w_re.to_bits() ^ 1),
                2 => s.w_im = f64::from_bits(s.w_im.to_bits() ^ 1),
                3 => s.wy_re = f64::from_bits(s.wy_re.to_bits() ^ 1),
                4 => s.wy_im = f64::from_bits(s.wy_im.to_bits() ^ 1),
                5 => s.temperature = f64::from_bits(s.temperature.to_bits() ^ 1),
                6 => s.collisions ^= 1,
                _ => s.momentum = f64::from_bits(s.momentum.to_bits() ^ 1),
            }
            assert_ne!(digest(&odd), whole, "one bit of field {field} flipped");
        }
        let mut swapped = run.clone();
        swapped.swap(3, 4);
        assert_ne!(digest(&swapped), whole);
        assert_ne!(digest(&run[..49]), whole);
    }

    #[test]
    fn secrets_compare_equal_only_when_identical() {
        assert!(same_secret(&[1, 2, 3], &[1, 2, 3]));
        assert!(!same_secret(&[1, 2, 3], &[1, 2, 4]));
        assert!(!same_secret(&[1, 2, 3], &[1, 2]));
        assert!(!same_secret(&[], &[0]));
    }

    #[test]
    fn a_spec_survives_the_wire_both_ways() {
        let place = JobPlace { job: 3, sweep: 1, point: 2, replica: 4 };
        let md = md_spec();
        let pb = spec_to_pb(place, &md);
        assert_eq!((pb.job_id, pb.sweep_id, pb.point_id, pb.replica), (3, 1, 2, 4));
        assert_eq!(spec_from_pb(&pb).unwrap(), md);
        let dsmc = RunSpec {
            engine: EngineChoice::Dsmc(DsmcParams {
                f: 10.0,
                cells: 20,
                dt: 0.01,
                scheme: CollisionScheme::Paper,
                force: false,
            }),
            ..md
        };
        assert_eq!(spec_from_pb(&spec_to_pb(place, &dsmc)).unwrap(), dsmc);
    }

    #[test]
    fn a_bad_engine_or_scheme_is_named() {
        let mut pb = spec_to_pb(JobPlace { job: 1, sweep: 1, point: 1, replica: 0 }, &md_spec());
        pb.engine = "lbm".into();
        assert!(spec_from_pb(&pb).unwrap_err().contains("lbm"));
        pb.engine = "dsmc".into();
        pb.collisions_scheme = "nope".into();
        assert!(spec_from_pb(&pb).unwrap_err().contains("collisions_scheme \"nope\""));
    }

    /// A state's label is its protobuf name without the prefix, in lower
    /// case (what the Python recipe computes from the generated code).
    #[test]
    fn state_labels_are_the_proto_names_in_lower_case() {
        for v in 0..=4 {
            let s = pb::SweepState::try_from(v).unwrap();
            assert_eq!(s.label(), s.as_str_name().strip_prefix("SWEEP_STATE_").unwrap().to_lowercase());
        }
        for v in 0..=3 {
            let s = pb::TargetState::try_from(v).unwrap();
            assert_eq!(s.label(), s.as_str_name().strip_prefix("TARGET_STATE_").unwrap().to_lowercase());
        }
        assert!(pb::SweepState::try_from(5).is_err() && pb::TargetState::try_from(4).is_err());
    }

    #[test]
    fn chunks_round_trip_and_bad_ones_are_refused() {
        let samples: Vec<Sample> =
            (0..5).map(|k| Sample { tau: k as f64, temperature: 1.0, collisions: k, ..Default::default() }).collect();
        let c = chunk_from_samples(9, b"secret", 2, 100, &samples);
        assert_eq!(samples_from_chunk(&c, 0).unwrap(), samples);
        assert_eq!(c.attempt_secret, b"secret");
        let mut short = c.clone();
        short.w_im.pop();
        assert!(samples_from_chunk(&short, 0).unwrap_err().contains("column w_im has 4 values, tau has 5"));
        let mut nan = c.clone();
        nan.momentum[3] = f64::NAN;
        assert!(samples_from_chunk(&nan, 0).unwrap_err().contains("sample 3 is not finite"));
        let empty = chunk_from_samples(9, b"secret", 2, 100, &[]);
        assert!(samples_from_chunk(&empty, 0).unwrap_err().contains("no samples"));
    }
}

#[cfg(test)]
mod fuzz {
    //! Property-based fuzzing of the chunk decoder: any chunk either decodes
    //! to finite samples of consistent length or is refused, never a panic.
    use super::*;
    use proptest::prelude::*;

    /// The fixed proptest seed of this block (granflux_testkit's policy).
    const SEED: u64 = 0x6368_756e;

    fn vec_f64() -> impl Strategy<Value = Vec<f64>> {
        proptest::collection::vec(any::<f64>(), 0..8)
    }

    proptest! {
        #![proptest_config(granflux_testkit::proptest_config(512, SEED))]
        #[test]
        fn chunk_decoder_never_panics(
            tau in vec_f64(), w_re in vec_f64(), w_im in vec_f64(), wy_re in vec_f64(), wy_im in vec_f64(),
            temperature in vec_f64(), momentum in vec_f64(),
            collisions in proptest::collection::vec(any::<u64>(), 0..8),
            seq in any::<u64>(), attempt in any::<u64>(),
        ) {
            let c = pb::Chunk { attempt_id: attempt, seq, first_sample: 0, tau, w_re, w_im, wy_re, wy_im, temperature, collisions, momentum, checkpoint: Vec::new(), attempt_secret: Vec::new(), modes: Vec::new() };
            if let Ok(samples) = samples_from_chunk(&c, 0) {
                prop_assert_eq!(samples.len(), c.tau.len());
                prop_assert!(!samples.is_empty());
                prop_assert!(samples.iter().all(|s| s.tau.is_finite() && s.w_re.is_finite() && s.temperature.is_finite()));
            }
        }
    }

    #[test]
    fn oversized_chunks_are_refused() {
        let n = MAX_CHUNK_SAMPLES + 1;
        let c = pb::Chunk {
            tau: vec![0.0; n],
            w_re: vec![0.0; n],
            w_im: vec![0.0; n],
            wy_re: vec![0.0; n],
            wy_im: vec![0.0; n],
            temperature: vec![1.0; n],
            collisions: vec![0; n],
            momentum: vec![0.0; n],
            ..Default::default()
        };
        assert!(samples_from_chunk(&c, 0).unwrap_err().contains("at most"));
    }
}
