//! Exact checkpoints of a run: the engine state and the run loop's
//! position, as opaque bytes the caller stores or sends anywhere.
//!
//! # What "exact" means
//!
//! A run resumed from a checkpoint taken after sample k emits samples
//! k, k + 1, ... bit-identical (`f64::to_bits`, every [`crate::Sample`]
//! field, cumulative collision counts included) to those of the
//! uninterrupted run with the same seed and plan. Taking checkpoints does
//! not change the run: the samples of a run with checkpoints are the
//! samples of the same run without them, so a job that never died, one
//! that was resumed, and `granflux simulate` all agree.
//!
//! # Where checkpoints are taken
//!
//! Only at points where the whole continuation is a function of a small,
//! fully captured state:
//!
//! - **MD**: right after a rebase of the internal clock (every
//!   [`crate::md::MdConfig::rebase_interval`] t*, 5 by default, always at
//!   the end of an `advance_to`, i.e. at a sample time). A rebase brings
//!   every disk to the current time, folds the clock into the velocities,
//!   removes the centre-of-mass velocity and rebuilds every event
//!   prediction and the event queue from scratch. So the state after it is
//!   the disks (position, velocity, collision count, cell), the cell lists
//!   *in their current member order* (a scan visits partners in that order
//!   and equal contact times go to the first found), the clock offset and
//!   the counters; a resumed engine restores these and runs the same
//!   rebuild (`predict_all`), reaching the same queue and predictions bit
//!   for bit. Between rebases the state also holds every pending
//!   prediction and the calendar queue's list order; capturing those is
//!   possible but not needed: rebases come every few t* anyway, which is
//!   why the checkpoint sits there instead of forcing an extra rebuild
//!   (an extra rebuild would change the run's rounding and make the
//!   samples depend on the checkpoint schedule).
//! - **DSMC**: after any whole step (every `advance_to` ends on one).
//!   The state is the particles in storage order, the per-cell acceptance
//!   bounds and fractional remainders, the drift measured in the last
//!   streaming pass, the counters and the random generator, whose 256-bit
//!   state `rand_xoshiro` exports ([`rand_xoshiro::Xoshiro256PlusPlus::state`])
//!   and restores through `from_seed`, so no reseeding is needed and the
//!   random stream is the one of an uninterrupted run. Cell lists, sort
//!   counters and cell starts are rebuilt by the next step before they are
//!   read.
//!
//! The run loop ([`crate::run_checkpointed`]) takes a checkpoint right
//! after delivering a sample, when at least `checkpoint_every` samples
//! were delivered since the last one and the engine is at such a point:
//! DSMC checkpoints fall exactly every `checkpoint_every` samples, MD ones
//! on the first rebase after that (so at most `rebase_interval /
//! sample_interval` samples later).
//!
//! # Encoding
//!
//! Hand-written little-endian, no serde (the engine stays free of it):
//!
//! ```text
//! magic      8 bytes  "GFLXCKPT"
//! version    u32      FORMAT_VERSION
//! engine     u32 len + UTF-8   ENGINE_VERSION of the build that wrote it
//! kind       u8       1 = MD, 2 = DSMC
//! config     kind-specific: every configuration field (N, density, alpha,
//!            omega0, seed and the engine's own fields), f64 as raw bits
//! run        relax, sample interval (f64 bits), samples delivered, tau at
//!            the start of the measurement, collisions at that point,
//!            largest momentum so far
//! state      kind-specific (see md/snapshot.rs, dsmc/engine.rs)
//! checksum   u64      FNV-1a 64 of every byte before it
//! ```
//!
//! Decoding checks the magic, the version, the checksum (any accidental
//! corruption of the bytes is caught there; it is not a cryptographic
//! signature), then every length against the bytes left and every index
//! against its range, so garbage gives an error, never a panic or a huge
//! allocation. Resuming checks that the checkpoint's engine kind,
//! configuration (bit for bit), engine version and plan (relaxation and
//! sample interval; the duration may differ, samples are placed by index)
//! are those of the run being resumed, and says which differs.
//!
//! # Cost
//!
//! Size: MD, N = 1000 (31 x 31 cells): 60 071 bytes (56 bytes a disk, 4 a
//! cell). DSMC, f N = 10^4 (N = 1000, f = 10, 20 x 20 cells): 326 681 bytes (32
//! bytes a fictive particle, 16 a cell). Encoding, decoding and restoring take
//! milliseconds, a few percent of a run at the most frequent cadence (one
//! checkpoint every 5 t*, the most often MD can take them) and far less at a
//! worker's; `engine/examples/checkpoint_cost.rs` measures them, and its figures are
//! in docs/benchmarks-log.md, "Notes moved from the engine's code comments"
//! (the current ones in BENCHMARKS.md, "Distributed runner"). The
//! uninterrupted run pays no rebuild for a checkpoint: the rebuild is the
//! rebase's, which happens anyway.

use crate::EngineError;

/// First bytes of every checkpoint.
pub(crate) const MAGIC: [u8; 8] = *b"GFLXCKPT";

/// Version of the checkpoint encoding; a reader refuses any other.
pub const FORMAT_VERSION: u32 = 1;

/// Engine kinds in the encoding.
pub(crate) const KIND_MD: u8 = 1;
pub(crate) const KIND_DSMC: u8 = 2;

/// The error every decoding and matching failure becomes: an
/// `InvalidParameter` named `checkpoint`, saying what was expected.
/// Refuses a snapshot whose engine configuration (encoded by the engine's
/// own `encode_config`) differs from this engine's: resuming another point
/// would not be exact. `describe` names this engine's configuration.
pub(crate) fn check_same_config(
    mine: &Writer,
    theirs: &Writer,
    snapshot: String,
    describe: impl FnOnce() -> String,
) -> Result<(), EngineError> {
    if mine.buf != theirs.buf {
        return Err(bad(snapshot, format!("a checkpoint of this run ({}); this one is for another point", describe())));
    }
    Ok(())
}

pub(crate) fn bad(value: impl ToString, allowed: impl Into<String>) -> EngineError {
    EngineError::invalid("checkpoint", value, allowed)
}

/// FNV-1a, 64 bits: cheap, no dependency, catches accidental corruption.
pub(crate) fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Little-endian writer.
#[derive(Debug, Default)]
pub(crate) struct Writer {
    pub(crate) buf: Vec<u8>,
}

impl Writer {
    pub(crate) fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub(crate) fn u16(&mut self, v: u16) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    pub(crate) fn bool(&mut self, v: bool) {
        self.u8(v as u8);
    }
    pub(crate) fn bytes(&mut self, v: &[u8]) {
        self.u32(v.len() as u32);
        self.buf.extend_from_slice(v);
    }
}

/// Little-endian reader over untrusted bytes: every read is bounds-checked.
#[derive(Debug)]
pub(crate) struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Self {
        Reader { bytes, pos: 0 }
    }

    pub(crate) fn remaining(&self) -> usize {
        self.bytes.len() - self.pos
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], EngineError> {
        if self.remaining() < n {
            return Err(bad(
                format!("{} bytes", self.bytes.len()),
                format!(
                    "truncated checkpoint: {what} needs {n} bytes at offset {}, {} left",
                    self.pos,
                    self.remaining()
                ),
            ));
        }
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    pub(crate) fn u8(&mut self, what: &str) -> Result<u8, EngineError> {
        Ok(self.take(1, what)?[0])
    }
    pub(crate) fn u16(&mut self, what: &str) -> Result<u16, EngineError> {
        Ok(u16::from_le_bytes(self.take(2, what)?.try_into().expect("2 bytes")))
    }
    pub(crate) fn u32(&mut self, what: &str) -> Result<u32, EngineError> {
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().expect("4 bytes")))
    }
    pub(crate) fn u64(&mut self, what: &str) -> Result<u64, EngineError> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().expect("8 bytes")))
    }
    pub(crate) fn f64(&mut self, what: &str) -> Result<f64, EngineError> {
        Ok(f64::from_bits(self.u64(what)?))
    }
    /// A finite f64 (positions, velocities, times of a state).
    pub(crate) fn finite(&mut self, what: &str) -> Result<f64, EngineError> {
        let v = self.f64(what)?;
        if v.is_finite() { Ok(v) } else { Err(bad(v, format!("{what} must be finite"))) }
    }
    pub(crate) fn bool(&mut self, what: &str) -> Result<bool, EngineError> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(bad(v, format!("{what} must be 0 or 1"))),
        }
    }
    pub(crate) fn bytes(&mut self, what: &str) -> Result<&'a [u8], EngineError> {
        let n = self.u32(what)? as usize;
        self.take(n, what)
    }
    /// A count of records of `record_bytes` each that must fit in the
    /// bytes left (so a corrupt count cannot make us allocate).
    pub(crate) fn count(&mut self, what: &str, record_bytes: usize) -> Result<usize, EngineError> {
        let n = self.u64(what)?;
        let fits = (self.remaining() / record_bytes.max(1)) as u64;
        if n > fits {
            return Err(bad(
                n,
                format!(
                    "{what}: {n} records of {record_bytes} bytes do not fit in the {} bytes left",
                    self.remaining()
                ),
            ));
        }
        Ok(n as usize)
    }
    pub(crate) fn finish(&self) -> Result<(), EngineError> {
        if self.remaining() == 0 {
            Ok(())
        } else {
            Err(bad(
                format!("{} bytes", self.bytes.len()),
                format!("{} unexpected bytes after the state", self.remaining()),
            ))
        }
    }
}

/// The run loop's position at a checkpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RunState {
    pub(crate) relax_collisions_per_particle: f64,
    pub(crate) sample_interval: f64,
    /// Samples delivered before the checkpoint (the next one has this index).
    pub(crate) samples_emitted: u64,
    pub(crate) tau_relax: f64,
    pub(crate) relax_collisions: u64,
    pub(crate) momentum_max: f64,
}

impl RunState {
    fn encode(&self, w: &mut Writer) {
        w.f64(self.relax_collisions_per_particle);
        w.f64(self.sample_interval);
        w.u64(self.samples_emitted);
        w.f64(self.tau_relax);
        w.u64(self.relax_collisions);
        w.f64(self.momentum_max);
    }

    fn decode(r: &mut Reader<'_>) -> Result<Self, EngineError> {
        Ok(RunState {
            relax_collisions_per_particle: r.f64("relax")?,
            sample_interval: r.f64("sample interval")?,
            samples_emitted: r.u64("samples delivered")?,
            tau_relax: r.finite("tau at the start of the measurement")?,
            relax_collisions: r.u64("relaxation collisions")?,
            momentum_max: r.f64("largest momentum")?,
        })
    }
}

/// The engine part of a checkpoint: opaque, made by
/// [`crate::Engine::save_state`] and consumed by
/// [`crate::Engine::restore_state`].
#[derive(Debug, Clone, PartialEq)]
pub struct EngineState(pub(crate) StateKind);

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum StateKind {
    Md(Box<crate::md::MdState>),
    Dsmc(Box<crate::dsmc::DsmcState>),
}

impl EngineState {
    /// "MD" or "DSMC" and the parameters, for messages.
    pub fn describe(&self) -> String {
        match &self.0 {
            StateKind::Md(s) => s.describe(),
            StateKind::Dsmc(s) => s.describe(),
        }
    }
}

/// A checkpoint of a run: engine state (with its random generator) and the
/// run loop's position, taken where resuming is exact (module docs).
///
/// Opaque: store [`Checkpoint::to_bytes`] anywhere and give the bytes back
/// to [`Checkpoint::from_bytes`], then to [`crate::resume`].
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    pub(crate) engine_version: String,
    pub(crate) run: RunState,
    pub(crate) state: EngineState,
}

impl Checkpoint {
    /// Samples delivered before this checkpoint: a resumed run's first
    /// sample has this index.
    pub fn samples_emitted(&self) -> u64 {
        self.run.samples_emitted
    }

    /// The engine part, as [`crate::Engine::restore_state`] takes it
    /// ([`crate::resume`] does this and restores the run position too).
    pub fn engine_state(&self) -> &EngineState {
        &self.state
    }

    /// Engine kind and parameters the checkpoint belongs to.
    pub fn describe(&self) -> String {
        self.state.describe()
    }

    /// The encoding described in the module docs.
    pub fn to_bytes(&self) -> Vec<u8> {
        let hint = match &self.state.0 {
            StateKind::Md(s) => s.encoded_len_hint(),
            StateKind::Dsmc(s) => s.encoded_len_hint(),
        };
        let mut w = Writer { buf: Vec::with_capacity(hint + 256) };
        w.buf.extend_from_slice(&MAGIC);
        w.u32(FORMAT_VERSION);
        w.bytes(self.engine_version.as_bytes());
        match &self.state.0 {
            StateKind::Md(s) => {
                w.u8(KIND_MD);
                s.encode_config(&mut w);
                self.run.encode(&mut w);
                s.encode(&mut w);
            }
            StateKind::Dsmc(s) => {
                w.u8(KIND_DSMC);
                s.encode_config(&mut w);
                self.run.encode(&mut w);
                s.encode(&mut w);
            }
        }
        let sum = fnv1a64(&w.buf);
        w.u64(sum);
        w.buf
    }

    /// Decodes [`Checkpoint::to_bytes`]. Errors (never panics) on anything
    /// else: wrong magic, unknown version, bad checksum, truncation,
    /// out-of-range fields.
    pub fn from_bytes(bytes: &[u8]) -> Result<Checkpoint, EngineError> {
        let size = || format!("{} bytes", bytes.len());
        if bytes.len() < MAGIC.len() + 4 + 8 || bytes[..MAGIC.len()] != MAGIC {
            return Err(bad(size(), "not a granflux engine checkpoint (no GFLXCKPT header)"));
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if version != FORMAT_VERSION {
            return Err(bad(
                format!("format version {version}"),
                format!("this build reads checkpoint format version {FORMAT_VERSION} only"),
            ));
        }
        let (body, tail) = bytes.split_at(bytes.len() - 8);
        let stored = u64::from_le_bytes(tail.try_into().expect("8 bytes"));
        if fnv1a64(body) != stored {
            return Err(bad(size(), "checksum mismatch: the checkpoint is corrupted or truncated"));
        }
        let mut r = Reader::new(&body[12..]);
        let engine_version = std::str::from_utf8(r.bytes("engine version")?)
            .map_err(|_| bad("engine version", "must be UTF-8"))?
            .to_string();
        let kind = r.u8("engine kind")?;
        let (run, state) = match kind {
            KIND_MD => {
                let mut s = crate::md::MdState::decode_config(&mut r)?;
                let run = RunState::decode(&mut r)?;
                s.decode_state(&mut r)?;
                (run, StateKind::Md(Box::new(s)))
            }
            KIND_DSMC => {
                let mut s = crate::dsmc::DsmcState::decode_config(&mut r)?;
                let run = RunState::decode(&mut r)?;
                s.decode_state(&mut r)?;
                (run, StateKind::Dsmc(Box::new(s)))
            }
            other => return Err(bad(other, "engine kind must be 1 (MD) or 2 (DSMC)")),
        };
        r.finish()?;
        Ok(Checkpoint { engine_version, run, state: EngineState(state) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Wraps arbitrary bytes as a checkpoint body with a valid header and
    /// checksum, so the parser behind the checksum sees garbage too.
    fn framed(body: &[u8]) -> Vec<u8> {
        let mut v = MAGIC.to_vec();
        v.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        v.extend_from_slice(body);
        let sum = fnv1a64(&v);
        v.extend_from_slice(&sum.to_le_bytes());
        v
    }

    proptest! {
        #![proptest_config(granflux_testkit::proptest_config(2000, 0x636b_7074))]

        #[test]
        fn random_bytes_are_rejected(bytes in proptest::collection::vec(any::<u8>(), 0..4096)) {
            prop_assert!(Checkpoint::from_bytes(&bytes).is_err());
        }

        #[test]
        fn framed_garbage_is_rejected_without_panic(body in proptest::collection::vec(any::<u8>(), 0..4096)) {
            prop_assert!(Checkpoint::from_bytes(&framed(&body)).is_err());
        }

        /// Plausible prefixes: a valid version string and kind, then garbage.
        #[test]
        fn framed_garbage_after_a_valid_prefix_is_rejected(
            kind in 0u8..4,
            rest in proptest::collection::vec(any::<u8>(), 0..2048),
        ) {
            let mut body = Vec::new();
            let v = crate::ENGINE_VERSION.as_bytes();
            body.extend_from_slice(&(v.len() as u32).to_le_bytes());
            body.extend_from_slice(v);
            body.push(kind);
            body.extend_from_slice(&rest);
            prop_assert!(Checkpoint::from_bytes(&framed(&body)).is_err());
        }
    }
}
