//! Run specifications and on-disk formats of granflux.
//!
//! [`RunSpec`] is one run fully specified (what `granflux simulate` takes and
//! a coordinator job carries); it builds the engine and the file metadata.
//!
//! A run's time series is one Parquet file with the columns of
//! [`TIMESERIES_COLUMNS`] and file key-value metadata holding every parameter,
//! the seed, the versions and the git revision (keys prefixed `granflux.`),
//! plus `granflux.schema_version`. Files are written to a temporary name in
//! the same directory and renamed when complete, so a reader never sees a
//! torn file and a failed run leaves nothing at the output path.
//!
//! ```
//! use std::collections::BTreeMap;
//! use granflux_engine::Sample;
//! use granflux_format::{TimeSeriesWriter, read_timeseries};
//!
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("run.parquet");
//! let mut meta = BTreeMap::new();
//! meta.insert("engine".to_string(), "md".to_string());
//! let mut w = TimeSeriesWriter::create(&path, &meta).unwrap();
//! w.push(&Sample { tau: 0.0, temperature: 1.0, ..Default::default() }).unwrap();
//! w.finish().unwrap();
//! let ts = read_timeseries(&path).unwrap();
//! assert_eq!(ts.tau.len(), 1);
//! assert_eq!(ts.meta["engine"], "md");
//! ```

pub mod atomic;

/// The run specification lives in `granflux-spec` (no Arrow, so the worker
/// need not link it); re-exported here for the file readers' users.
pub use granflux_spec::{
    AnyEngine, AnyStats, DEFAULT_SHELLS, DsmcParams, EngineChoice, EngineKind, EngineTuning, RunSpec,
};

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{Array, ArrayRef, Float64Array, RecordBatch, UInt64Array};
use arrow::datatypes::{DataType, Field, Schema};
use granflux_engine::{ModeSet, Modes, Sample, Shells, WaveVector};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use thiserror::Error;

/// Version of the time-series layout; bump on any incompatible change.
pub const SCHEMA_VERSION: &str = "1";

/// Prefix of every granflux key in the Parquet key-value metadata.
pub const META_PREFIX: &str = "granflux.";

/// Columns of a time-series file, in order: name and meaning.
pub const TIMESERIES_COLUMNS: [(&str, &str); 8] = [
    ("tau", "time since the start of the measurement, units of t* = lambda0 / v_th"),
    ("w_re", "Re W_perp = Re sum_j v_yj exp(i k_m x_j), units of v_th"),
    ("w_im", "Im W_perp"),
    ("wy_re", "Re of the equivalent mode sum_j v_xj exp(i k_m y_j)"),
    ("wy_im", "Im of the equivalent mode"),
    ("temperature", "granular temperature T_g / T0"),
    ("collisions", "collisions since the start of the measurement"),
    ("momentum", "|total momentum| per particle, units of m v_th"),
];

/// Rows per Parquet row group (bounds the writer's memory).
const ROW_GROUP_ROWS: usize = 65_536;

/// Errors reading or writing granflux files.
#[derive(Debug, Error)]
pub enum FormatError {
    /// The file system refused an operation.
    #[error("{path}: {source}")]
    Io {
        /// File concerned.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// Parquet or Arrow failed to encode or decode.
    #[error("{path}: {message}")]
    Parquet {
        /// File concerned.
        path: PathBuf,
        /// What the Parquet library said.
        message: String,
    },
    /// The file is readable but is not a granflux time series of a known version.
    #[error("{path}: {message}")]
    Schema {
        /// File concerned.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// The shells a file's metadata declares (key `shells`; absent: shell 1,
/// as in every file written before runs sampled other shells).
pub fn shells_of(meta: &BTreeMap<String, String>) -> Result<Shells, String> {
    match meta.get("shells") {
        None => Ok(Shells::ONE),
        Some(v) => {
            let s: u32 = v.parse().map_err(|_| format!("metadata shells = {v:?} is not an integer"))?;
            Shells::new(s).map_err(|e| format!("metadata {e}"))
        }
    }
}

/// The columns of the vectors beyond shell 1, after [`TIMESERIES_COLUMNS`]:
/// `w_{m}_{n}_re` and `_im` per vector of [`ModeSet::vectors`], each
/// field's metadata naming its `shell`, `m` and `n`.
fn mode_fields(modes: &ModeSet) -> Vec<Field> {
    modes
        .vectors()
        .iter()
        .flat_map(|k| {
            ["re", "im"].map(|part| {
                let meta: std::collections::HashMap<String, String> = [
                    ("shell".to_string(), k.shell().to_string()),
                    ("m".to_string(), k.m.to_string()),
                    ("n".to_string(), k.n.to_string()),
                ]
                .into();
                Field::new(format!("{}_{part}", k.column_stem()), DataType::Float64, false).with_metadata(meta)
            })
        })
        .collect()
}

fn schema(modes: &ModeSet) -> Arc<Schema> {
    let mut fields: Vec<Field> = TIMESERIES_COLUMNS
        .iter()
        .map(|(name, _)| {
            let ty = if *name == "collisions" { DataType::UInt64 } else { DataType::Float64 };
            Field::new(*name, ty, false)
        })
        .collect();
    fields.extend(mode_fields(modes));
    Arc::new(Schema::new(fields))
}

/// Streams samples into a Parquet file under a temporary name; `finish`
/// renames it into place. Dropped unfinished, it removes the temporary file.
pub struct TimeSeriesWriter {
    path: PathBuf,
    tmp: PathBuf,
    writer: Option<ArrowWriter<File>>,
    modes: ModeSet,
    buf: Vec<Sample>,
    rows: u64,
}

impl std::fmt::Debug for TimeSeriesWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TimeSeriesWriter").field("path", &self.path).field("rows", &self.rows).finish()
    }
}

impl TimeSeriesWriter {
    /// Creates `path`'s temporary sibling and writes the header. `meta` keys
    /// are stored with the `granflux.` prefix; the schema version is added.
    /// `meta`'s `shells` (absent: 1) sets the mode columns, and every
    /// sample pushed must carry exactly those modes.
    pub fn create(path: &Path, meta: &BTreeMap<String, String>) -> Result<Self, FormatError> {
        path.file_name().ok_or_else(|| FormatError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file path"),
        })?;
        let shells = shells_of(meta).map_err(|message| FormatError::Schema { path: path.to_path_buf(), message })?;
        let modes = ModeSet::new(shells);
        let tmp = atomic::partial_path(path);
        let file = File::create(&tmp).map_err(|source| FormatError::Io { path: tmp.clone(), source })?;
        let mut kv: Vec<KeyValue> =
            meta.iter().map(|(k, v)| KeyValue::new(format!("{META_PREFIX}{k}"), v.clone())).collect();
        kv.push(KeyValue::new(format!("{META_PREFIX}schema_version"), SCHEMA_VERSION.to_string()));
        kv.push(KeyValue::new(format!("{META_PREFIX}kind"), "timeseries".to_string()));
        let props = WriterProperties::builder()
            .set_key_value_metadata(Some(kv))
            .set_compression(parquet::basic::Compression::SNAPPY)
            .build();
        let writer = ArrowWriter::try_new(file, schema(&modes), Some(props)).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            FormatError::Parquet { path: tmp.clone(), message: e.to_string() }
        })?;
        Ok(TimeSeriesWriter { path: path.to_path_buf(), tmp, writer: Some(writer), modes, buf: Vec::new(), rows: 0 })
    }

    /// Appends one sample (refused when its modes are not the file's).
    pub fn push(&mut self, sample: &Sample) -> Result<(), FormatError> {
        if sample.modes.len() != self.modes.vectors().len() {
            return Err(FormatError::Schema {
                path: self.path.clone(),
                message: format!(
                    "sample {} carries {} modes beyond shell 1; this file (shells = {}) has {}",
                    self.rows,
                    sample.modes.len(),
                    self.modes.shells().get(),
                    self.modes.vectors().len()
                ),
            });
        }
        self.buf.push(*sample);
        self.rows += 1;
        if self.buf.len() >= ROW_GROUP_ROWS {
            self.flush()?;
        }
        Ok(())
    }

    /// Rows pushed so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    fn flush(&mut self) -> Result<(), FormatError> {
        if self.buf.is_empty() {
            return Ok(());
        }
        let batch = samples_to_batch(&self.buf, &self.modes);
        self.buf.clear();
        let writer = self.writer.as_mut().expect("writer present until finish");
        writer.write(&batch).map_err(|e| FormatError::Parquet { path: self.tmp.clone(), message: e.to_string() })
    }

    /// Writes the footer, syncs and renames the file into place.
    pub fn finish(mut self) -> Result<PathBuf, FormatError> {
        self.flush()?;
        let writer = self.writer.take().expect("writer present until finish");
        let file =
            writer.into_inner().map_err(|e| FormatError::Parquet { path: self.tmp.clone(), message: e.to_string() })?;
        drop(file);
        atomic::commit(&self.tmp, &self.path).map_err(|source| {
            let _ = std::fs::remove_file(&self.tmp);
            FormatError::Io { path: self.path.clone(), source }
        })?;
        Ok(self.path.clone())
    }
}

impl Drop for TimeSeriesWriter {
    fn drop(&mut self) {
        if self.writer.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

fn samples_to_batch(samples: &[Sample], modes: &ModeSet) -> RecordBatch {
    let col = |f: fn(&Sample) -> f64| -> ArrayRef { Arc::new(Float64Array::from_iter_values(samples.iter().map(f))) };
    let mut columns: Vec<ArrayRef> = vec![
        col(|s| s.tau),
        col(|s| s.w_re),
        col(|s| s.w_im),
        col(|s| s.wy_re),
        col(|s| s.wy_im),
        col(|s| s.temperature),
        Arc::new(UInt64Array::from_iter_values(samples.iter().map(|s| s.collisions))),
        col(|s| s.momentum),
    ];
    for j in 0..modes.vectors().len() {
        columns.push(Arc::new(Float64Array::from_iter_values(samples.iter().map(|s| s.modes.as_slice()[j].0))));
        columns.push(Arc::new(Float64Array::from_iter_values(samples.iter().map(|s| s.modes.as_slice()[j].1))));
    }
    RecordBatch::try_new(schema(modes), columns).expect("columns match the schema")
}

/// A time series read back, column by column, with its metadata (keys
/// without the `granflux.` prefix).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TimeSeries {
    /// Metadata: parameters, seed, versions.
    pub meta: BTreeMap<String, String>,
    /// See [`TIMESERIES_COLUMNS`].
    pub tau: Vec<f64>,
    /// Re W_perp.
    pub w_re: Vec<f64>,
    /// Im W_perp.
    pub w_im: Vec<f64>,
    /// Re of the y mode.
    pub wy_re: Vec<f64>,
    /// Im of the y mode.
    pub wy_im: Vec<f64>,
    /// T_g / T0.
    pub temperature: Vec<f64>,
    /// Collisions since the start of the measurement.
    pub collisions: Vec<u64>,
    /// |momentum| per particle.
    pub momentum: Vec<f64>,
    /// The modes of the vectors beyond shell 1 (none in a shell-1 file).
    pub modes: Vec<ModeColumn>,
}

/// The time series of one wavevector beyond shell 1.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeColumn {
    /// The vector.
    pub vector: WaveVector,
    /// Re W_k, units of v_th.
    pub re: Vec<f64>,
    /// Im W_k.
    pub im: Vec<f64>,
}

impl TimeSeries {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.tau.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.tau.is_empty()
    }

    /// Sample `k` as the engine reported it.
    pub fn sample(&self, k: usize) -> Sample {
        Sample {
            tau: self.tau[k],
            w_re: self.w_re[k],
            w_im: self.w_im[k],
            wy_re: self.wy_re[k],
            wy_im: self.wy_im[k],
            temperature: self.temperature[k],
            collisions: self.collisions[k],
            momentum: self.momentum[k],
            modes: Modes::from_slice(&self.modes.iter().map(|c| (c.re[k], c.im[k])).collect::<Vec<_>>())
                .expect("a file holds at most MAX_EXTRA_VECTORS modes"),
        }
    }

    /// The shells the file samples (metadata `shells`, absent: 1).
    pub fn shells(&self) -> Shells {
        shells_of(&self.meta).unwrap_or_default()
    }

    /// The occupied shells the file holds (1, 2, 4, 5, 8, ...), in order.
    pub fn occupied_shells(&self) -> Vec<u32> {
        let mut s = vec![1];
        s.extend(self.modes.iter().map(|c| c.vector.shell()));
        s.dedup();
        s
    }

    /// Every mode of shell `shell` as (re, im) columns: for shell 1 `w` then
    /// `wy`, else its vectors in file order; empty when the file lacks it.
    pub fn shell_modes(&self, shell: u32) -> Vec<(&[f64], &[f64])> {
        if shell == 1 {
            return vec![(&self.w_re, &self.w_im), (&self.wy_re, &self.wy_im)];
        }
        self.modes.iter().filter(|c| c.vector.shell() == shell).map(|c| (&c.re[..], &c.im[..])).collect()
    }
}

/// Reads a time-series file written by [`TimeSeriesWriter`].
pub fn read_timeseries(path: &Path) -> Result<TimeSeries, FormatError> {
    let perr = |e: &dyn std::fmt::Display| FormatError::Parquet { path: path.to_path_buf(), message: e.to_string() };
    let file = File::open(path).map_err(|source| FormatError::Io { path: path.to_path_buf(), source })?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| perr(&e))?;
    let mut ts = TimeSeries::default();
    if let Some(kv) = builder.metadata().file_metadata().key_value_metadata() {
        for entry in kv {
            if let (Some(k), Some(v)) = (entry.key.strip_prefix(META_PREFIX), entry.value.as_ref()) {
                ts.meta.insert(k.to_string(), v.clone());
            }
        }
    }
    let schema_err = |message: String| FormatError::Schema { path: path.to_path_buf(), message };
    match ts.meta.get("schema_version").map(String::as_str) {
        Some(SCHEMA_VERSION) => {}
        Some(v) => {
            return Err(schema_err(format!("schema_version {v} is not supported (this build reads {SCHEMA_VERSION})")));
        }
        None => {
            return Err(schema_err("not a granflux time series (no granflux.schema_version metadata)".into()));
        }
    }
    let modes = ModeSet::new(shells_of(&ts.meta).map_err(schema_err)?);
    ts.modes = modes.vectors().iter().map(|&vector| ModeColumn { vector, re: Vec::new(), im: Vec::new() }).collect();
    let reader = builder.build().map_err(|e| perr(&e))?;
    for batch in reader {
        let batch = batch.map_err(|e| perr(&e))?;
        let f64_col = |name: &str| -> Result<Float64Array, FormatError> {
            let c = batch.column_by_name(name).ok_or_else(|| schema_err(format!("missing column `{name}`")))?;
            c.as_any()
                .downcast_ref::<Float64Array>()
                .cloned()
                .ok_or_else(|| schema_err(format!("column `{name}` is {} (expected Float64)", c.data_type())))
        };
        ts.tau.extend(f64_col("tau")?.values().iter());
        ts.w_re.extend(f64_col("w_re")?.values().iter());
        ts.w_im.extend(f64_col("w_im")?.values().iter());
        ts.wy_re.extend(f64_col("wy_re")?.values().iter());
        ts.wy_im.extend(f64_col("wy_im")?.values().iter());
        ts.temperature.extend(f64_col("temperature")?.values().iter());
        ts.momentum.extend(f64_col("momentum")?.values().iter());
        for column in &mut ts.modes {
            let stem = column.vector.column_stem();
            column.re.extend(f64_col(&format!("{stem}_re"))?.values().iter());
            column.im.extend(f64_col(&format!("{stem}_im"))?.values().iter());
        }
        let c = batch.column_by_name("collisions").ok_or_else(|| schema_err("missing column `collisions`".into()))?;
        let c = c
            .as_any()
            .downcast_ref::<UInt64Array>()
            .ok_or_else(|| schema_err(format!("column `collisions` is {} (expected UInt64)", c.data_type())))?;
        if c.null_count() > 0 {
            return Err(schema_err("column `collisions` has nulls".into()));
        }
        ts.collisions.extend(c.values().iter());
    }
    Ok(ts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_bit_exact_and_atomic() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.parquet");
        let mut meta = BTreeMap::new();
        meta.insert("seed".into(), "42".into());
        let mut w = TimeSeriesWriter::create(&path, &meta).unwrap();
        let samples: Vec<Sample> = (0..(ROW_GROUP_ROWS + 17))
            .map(|k| Sample {
                tau: k as f64 * 0.1,
                w_re: (k as f64).sin() * 1e-300,
                w_im: -(k as f64).cos(),
                wy_re: 1.0 / 3.0,
                wy_im: f64::MIN_POSITIVE,
                temperature: 0.97 + k as f64 * 1e-9,
                collisions: k as u64 * 1_000_000_007,
                momentum: 1e-17,
                modes: Default::default(),
            })
            .collect();
        for s in &samples {
            w.push(s).unwrap();
        }
        assert!(!path.exists(), "final path must not exist before finish");
        w.finish().unwrap();
        let ts = read_timeseries(&path).unwrap();
        assert_eq!(ts.meta["seed"], "42");
        assert_eq!(ts.meta["schema_version"], SCHEMA_VERSION);
        assert_eq!(ts.tau.len(), samples.len());
        for (k, s) in samples.iter().enumerate() {
            assert_eq!(ts.w_re[k].to_bits(), s.w_re.to_bits());
            assert_eq!(ts.temperature[k].to_bits(), s.temperature.to_bits());
            assert_eq!(ts.collisions[k], s.collisions);
        }
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file left");
    }

    /// A file of shells 1..=5 keeps every mode bit for bit, names each
    /// column's shell, and refuses a sample without its modes; a file
    /// without the `shells` key (every file written before) reads as
    /// shell 1.
    #[test]
    fn modes_round_trip_with_their_shells() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.parquet");
        let meta: BTreeMap<String, String> = [("shells".to_string(), "5".to_string())].into();
        let mut w = TimeSeriesWriter::create(&path, &meta).unwrap();
        let values: Vec<(f64, f64)> = (0..8).map(|j| (j as f64 + 0.5, -(j as f64) / 3.0)).collect();
        let sample = Sample { tau: 0.0, modes: Modes::from_slice(&values).unwrap(), ..Default::default() };
        w.push(&sample).unwrap();
        let err = w.push(&Sample::default()).unwrap_err().to_string();
        assert!(err.contains("0 modes") && err.contains("shells = 5") && err.contains("has 8"), "{err}");
        w.finish().unwrap();
        let ts = read_timeseries(&path).unwrap();
        assert_eq!(ts.shells().get(), 5);
        assert_eq!(ts.occupied_shells(), vec![1, 2, 4, 5]);
        assert_eq!(ts.sample(0), sample);
        assert_eq!(ts.shell_modes(5).len(), 4);
        assert_eq!(ts.shell_modes(2)[1].0, &[values[1].0]);
        let file = File::open(&path).unwrap();
        let schema = ParquetRecordBatchReaderBuilder::try_new(file).unwrap().schema().clone();
        let f = schema.field_with_name("w_2_-1_im").unwrap();
        assert_eq!((f.metadata()["shell"].as_str(), f.metadata()["n"].as_str()), ("5", "-1"));

        let old = dir.path().join("old.parquet");
        let mut w = TimeSeriesWriter::create(&old, &BTreeMap::new()).unwrap();
        w.push(&Sample::default()).unwrap();
        w.finish().unwrap();
        let ts = read_timeseries(&old).unwrap();
        assert_eq!((ts.shells(), ts.occupied_shells(), ts.modes.len()), (Shells::ONE, vec![1], 0));
    }

    #[test]
    fn dropped_writer_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.parquet");
        let mut w = TimeSeriesWriter::create(&path, &BTreeMap::new()).unwrap();
        w.push(&Sample::default()).unwrap();
        drop(w);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn foreign_parquet_is_refused_with_reason() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("other.parquet");
        let schema = Arc::new(Schema::new(vec![Field::new("a", DataType::Float64, false)]));
        let batch = RecordBatch::try_new(schema.clone(), vec![Arc::new(Float64Array::from(vec![1.0]))]).unwrap();
        let mut w = ArrowWriter::try_new(File::create(&path).unwrap(), schema, None).unwrap();
        w.write(&batch).unwrap();
        w.close().unwrap();
        let err = read_timeseries(&path).unwrap_err().to_string();
        assert!(err.contains("schema_version"), "{err}");
    }
}
