//! The tables users pull, as Parquet bytes: `runs`, `points`,
//! `correlations`, `extrapolations`, `timeseries`, each built from the
//! typed records of [`crate::record`] and [`PointRecord`]. Column names are
//! snake_case; integers are signed (Int64), flags Boolean, seeds decimal
//! text (they use all 64 bits); parameters that do not apply (DSMC fields
//! of MD rows, results not yet computed) are null. Every column carries
//! its unit and a description as field metadata (`unit`, `description`),
//! and every table the same schema metadata (`granflux.schema_version`,
//! `.table`, `.sweep_id`, `.sweep_name`, `.version`, `.git_revision`,
//! `.analysis_settings`, `.sweep_file`), in the embedded Arrow schema that
//! pyarrow, polars and DuckDB read as well as in the Parquet footer. A
//! table with no rows still has every column.

use std::collections::HashMap;
use std::sync::Arc;

use arrow::array::{ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow::datatypes::{DataType, Field, Schema};
use granflux_analysis::pipeline::Estimator;
use granflux_analysis::report::{PointRecord, PointReport};
use granflux_format::{RunSpec, read_timeseries};
use parquet::arrow::ArrowWriter;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;

use crate::CoordinatorError;
use crate::ids::{JobId, PointId, SweepId};
use crate::record::{DesignEntry, GroupRecord};
use crate::store::{JobRow, PointRow, Store};

/// Table names accepted by [`build_table_with`].
pub(crate) const TABLES: [&str; 6] = ["runs", "points", "correlations", "extrapolations", "timeseries", "shells"];

/// The version of the pulled tables' layout. 2: signed integers, Boolean
/// flags, seeds as text, field units, schema metadata in the Arrow schema,
/// parameter columns in `timeseries`, host and times in `runs`, typed empty
/// tables. (1: unsigned integers, flags as 0/1, no field metadata.)
/// 3: the plain `nu_tilde`, `c`, `nu_tilde_prime` hold the route in
/// `estimator`, every route under its own suffix (`_paper`, `_raw`,
/// `_weighted`, `_integral`); the paper's route is named `paper`.
pub(crate) const TABLE_SCHEMA_VERSION: &str = "3";

/// What a table records about the code that built it.
#[derive(Debug, Clone, Default)]
pub struct TableContext {
    /// The git revision of the build serving the table (`unknown` if not known).
    pub git_revision: String,
}

enum Col {
    F(Vec<Option<f64>>),
    I(Vec<Option<i64>>),
    B(Vec<Option<bool>>),
    S(Vec<Option<String>>),
}

impl Col {
    fn clear(&mut self) {
        match self {
            Col::F(v) => v.clear(),
            Col::I(v) => v.clear(),
            Col::B(v) => v.clear(),
            Col::S(v) => v.clear(),
        }
    }
}

/// Columns in the order of their first push; a row pushes every column,
/// null or not, so the row functions define the schema.
#[derive(Default)]
struct Table {
    cols: Vec<(String, Col)>,
}

impl Table {
    fn col(&mut self, name: &str, make: fn() -> Col) -> &mut Col {
        if let Some(i) = self.cols.iter().position(|(n, _)| n == name) {
            return &mut self.cols[i].1;
        }
        self.cols.push((name.to_string(), make()));
        &mut self.cols.last_mut().expect("just pushed").1
    }
    fn f(&mut self, name: &str, v: Option<f64>) {
        if let Col::F(c) = self.col(name, || Col::F(Vec::new())) {
            c.push(v.filter(|x| !x.is_nan()));
        }
    }
    fn i(&mut self, name: &str, v: Option<i64>) {
        if let Col::I(c) = self.col(name, || Col::I(Vec::new())) {
            c.push(v);
        }
    }
    /// An unsigned count as Int64 (counts here are far below 2^63).
    fn n(&mut self, name: &str, v: Option<u64>) {
        self.i(name, v.map(|x| i64::try_from(x).unwrap_or(i64::MAX)));
    }
    fn b(&mut self, name: &str, v: Option<bool>) {
        if let Col::B(c) = self.col(name, || Col::B(Vec::new())) {
            c.push(v);
        }
    }
    fn s(&mut self, name: &str, v: Option<String>) {
        if let Col::S(c) = self.col(name, || Col::S(Vec::new())) {
            c.push(v);
        }
    }
    fn rows(&self) -> usize {
        self.cols.first().map_or(0, |(_, c)| match c {
            Col::F(v) => v.len(),
            Col::I(v) => v.len(),
            Col::B(v) => v.len(),
            Col::S(v) => v.len(),
        })
    }

    /// Gives an empty table the columns of `template` (one row of the
    /// table's kind, removed again).
    fn typed_if_empty(&mut self, template: impl FnOnce(&mut Table)) {
        if self.rows() == 0 {
            let mut t = Table::default();
            template(&mut t);
            for (_, c) in &mut t.cols {
                c.clear();
            }
            *self = t;
        }
    }

    fn into_parquet(self, table: &str, meta: &[(String, String)]) -> Result<Vec<u8>, CoordinatorError> {
        let mut fields = Vec::new();
        let mut arrays: Vec<ArrayRef> = Vec::new();
        for (name, col) in self.cols {
            let (unit, description) = column_doc(&name);
            let (ty, array): (DataType, ArrayRef) = match col {
                Col::F(v) => (DataType::Float64, Arc::new(Float64Array::from(v))),
                Col::I(v) => (DataType::Int64, Arc::new(Int64Array::from(v))),
                Col::B(v) => (DataType::Boolean, Arc::new(BooleanArray::from(v))),
                Col::S(v) => (DataType::Utf8, Arc::new(StringArray::from(v))),
            };
            let field_meta =
                HashMap::from([("unit".to_string(), unit.to_string()), ("description".to_string(), description)]);
            fields.push(Field::new(name, ty, true).with_metadata(field_meta));
            arrays.push(array);
        }
        let schema_meta: HashMap<String, String> = meta.iter().cloned().collect();
        let schema = Arc::new(Schema::new(fields).with_metadata(schema_meta));
        let props = WriterProperties::builder()
            .set_key_value_metadata(Some(meta.iter().map(|(k, v)| KeyValue::new(k.clone(), v.clone())).collect()))
            .build();
        let perr = |e: &dyn std::fmt::Display| CoordinatorError::Storage(format!("table {table}: {e}"));
        let mut buf = Vec::new();
        let mut w = ArrowWriter::try_new(&mut buf, schema.clone(), Some(props)).map_err(|e| perr(&e))?;
        let batch = if arrays.is_empty() {
            RecordBatch::new_empty(schema)
        } else {
            RecordBatch::try_new(schema, arrays).map_err(|e| perr(&e))?
        };
        w.write(&batch).map_err(|e| perr(&e))?;
        w.close().map_err(|e| perr(&e))?;
        Ok(buf)
    }
}

/// The unit and description of a column, by name (shared by every table).
fn column_doc(name: &str) -> (&'static str, String) {
    written_column_doc(name).unwrap_or_else(|| ("", name.replace('_', " ")))
}

/// The unit and the description written for a column, by name (None for a
/// column nobody described: the tables' test fails on one).
fn written_column_doc(name: &str) -> Option<(&'static str, String)> {
    if let Some(what) = k_column_doc(name) {
        return Some(("", what));
    }
    if name == "design_projected_err" {
        return Some(("", "projected c_inf error of the group's c_inf target design".into()));
    }
    let stem = name.strip_suffix("_err").unwrap_or(name);
    let err = stem.len() != name.len();
    if let Some(what) = route_column_doc(stem) {
        return Some(("", if err { format!("one standard error of {stem} ({what})") } else { what }));
    }
    let (unit, what): (&str, &str) = match stem {
        "job_id" | "sweep_id" | "point_id" => ("", "id in the coordinator's database"),
        "replica" => ("", "replica index of the job within its point"),
        "seed" => ("", "the job's 64-bit seed, decimal; granflux simulate --seed reproduces the run"),
        "state" => ("", "job state: queued, running, done, failed or cancelled"),
        "attempts" => ("", "attempts made at the job"),
        "engine" => ("", "md (event-driven MD) or dsmc"),
        "alpha" => ("", "coefficient of normal restitution"),
        "n" => ("", "number of disks N"),
        "density" => ("sigma^-2", "reduced density n sigma^2"),
        "tau" => ("t*", "sampled duration of the run (timeseries: the sample's time since sampling began)"),
        "tau_total" => ("t*", "sampled duration of the run"),
        "sample_interval" => ("t*", "interval between samples"),
        "relax" => ("collisions per particle", "relaxation before sampling"),
        "f" => ("", "DSMC: fictive particles per real one"),
        "cells" => ("", "DSMC: cells per side m_c"),
        "dt" => ("t*", "DSMC: time step"),
        "fictive_per_cell" => ("", "DSMC: fictive particles per cell f N / m_c^2"),
        "collisions_scheme" => ("", "DSMC: collision count scheme (paper or ntc)"),
        "samples" | "resumed_from_sample" => {
            ("samples", "samples of the run (resumed: where the last attempt resumed)")
        }
        "collisions" => ("", "collisions (timeseries: collisions so far)"),
        "temperature_mean" => ("T0", "mean granular temperature over the run(s)"),
        "temperature" => ("T0", "granular temperature"),
        "wall_seconds" | "overhead_seconds" => ("s", "wall-clock seconds (overhead: outside the engine)"),
        "tau_relax" => ("t*", "duration of the relaxation"),
        "momentum_max" | "momentum" => ("m v_th(0)", "total momentum (a conservation check)"),
        "overlaps" => ("", "overlapping pairs found (MD; must be 0)"),
        "run_path" => ("", "the run's Parquet file, relative to the data directory"),
        "error" | "analysis_error" => ("", "why it failed"),
        "host" => ("", "host name of the worker that ran the job"),
        "started_at" | "ended_at" => ("unix seconds", "when the job's successful attempt started / ended"),
        "group_key" => ("", "the extrapolation group: every setting but N"),
        "n_runs" => ("", "independent runs analysed"),
        "tau0" => ("t*", "decay time tau0 of C_perp from the (unweighted) exponential fit of the window"),
        "tau0_weighted" => {
            ("t*", "decay time tau0 of C_perp from the inverse-variance weighted fit (the weighted route)")
        }
        "c0_fit" => ("v_th^2", "C_perp(0) of the exponential fit (the paper's eq. 2.11 amplitude)"),
        "c0_raw" => ("v_th^2", "C_perp(0) measured at lag 0"),
        "nu_tilde" => ("", "reduced shear viscosity nu~ (eq. 2.10) by the route in `estimator`: use this column"),
        "c" => ("", "FDR-violation coefficient c (eq. 2.11) by the route in `estimator`: use this column"),
        "nu_tilde_prime" => ("", "nu~' = c nu~, the noise amplitude's viscosity, by the route in `estimator`"),
        "cov_nu_tilde_nu_tilde_prime" => ("", "jackknife covariance of nu~ and nu~' of the route in `estimator`"),
        "tau_int" => ("t*", "integrated correlation time"),
        "fit_residual_rms" => ("", "RMS residual of the exponential fit in ln C_perp over the fit window"),
        "fit_window" => (
            "",
            "the lags of the exponential fit: from C_perp / C_perp(0) = upper down to lower (0.8:0.2), or lags A:B t*",
        ),
        "modes" => (
            "",
            "transverse modes pooled: both (k along x and along y, every vector of the shell) or x (the paper's one)",
        ),
        "estimator" => {
            ("", "the route of the plain nu_tilde, c and nu_tilde_prime columns: weighted, paper, raw or integral")
        }
        "error_method" => ("", "how errors were estimated: jackknife-runs (one run left out) or block-jackknife"),
        "n_points" => ("", "sizes N in the 1/N fit"),
        "nu_tilde_chi2_per_dof" | "nu_tilde_prime_chi2_per_dof" => {
            ("", "chi^2 per degree of freedom of the 1/N line (null with two sizes)")
        }
        "cov_intercepts" => ("", "covariance of the nu~ and nu~' intercepts at N -> infinity"),
        "w_re" | "w_im" => {
            ("v_th", "W_perp = sum_j v_y,j exp(i k x_j) of the first shell's k = (2 pi / L, 0): real, imaginary part")
        }
        "wy_re" | "wy_im" => {
            ("v_th", "the twin mode sum_j v_x,j exp(i k y_j) of k = (0, 2 pi / L): real, imaginary part")
        }
        "n_over_n_critical" | "max_n_over_n_critical" => ("", "N / N_c, N_c the shear-instability size"),
        "near_critical" => ("", "N / N_c >= 0.8: finite-N fits unreliable"),
        "fit_first_lag_tau" | "fit_last_lag_tau" | "max_lag_tau" | "lag_tau" => ("t*", "lag"),
        "omega0" => ("1/t*", "the stationary representation's omega0"),
        "k_tilde" => ("", "k lambda0 of the transverse mode (shells: of the row's shell)"),
        "k_tilde_sq" => ("", "(k lambda0)^2 of the row's shell: the abscissa of the k -> 0 limit"),
        "shell" => ("", "wavevector shell m^2 + n^2 (1: the paper's mode and its twin)"),
        "n_equivalent" => ("", "N / shell: the box whose first shell has this k at the same density"),
        "nu_tilde_theory" | "nu_tilde_theory_modified" => ("", "nu~ from kinetic theory (Sonine, modified Sonine)"),
        "c_theory" | "c_theory_white" => ("", "c from theory (coloured noise, white noise)"),
        "n_pairs" => ("", "sample pairs behind the lag"),
        "normalization" => ("", "W_perp normalisation: t0 (v_th(0)^2) or measured (v_th(T)^2)"),
        "c_inf" => {
            ("", "c at N -> infinity from the 1/N lines of nu~ and nu~' of shell 1, by the route in `estimator`")
        }
        "c_inf_paper" | "c_inf_raw" | "c_inf_integral" | "c_inf_weighted" => {
            ("", "c at N -> infinity from the 1/N lines of shell 1 by the route the suffix names")
        }
        "c_inf_elastic_control" | "c_inf_paper_elastic_control" => {
            ("", "c_inf of the same method at alpha = 1 (must be 1: the bias check)")
        }
        "nu_tilde_inf" | "nu_tilde_prime_inf" => {
            ("", "intercept at N -> infinity of the 1/N line of shell 1, by the route in `estimator`")
        }
        "nu_tilde_inf_paper" | "nu_tilde_inf_raw" | "nu_tilde_inf_integral" | "nu_tilde_inf_weighted" => {
            ("", "nu~ at N -> infinity (1/N line of shell 1) by the route the suffix names")
        }
        "nu_tilde_slope" | "nu_tilde_prime_slope" => ("", "slope in 1/N"),
        "design" => ("", "c_inf target design per size: N:runs->planned:role:efficiency"),
        "design_planned_runs" => ("", "runs the c_inf design plans at this size"),
        "design_efficiency" => ("", "information per CPU relative to the group's best size"),
        "design_role" => ("", "grow, hold or costly"),
        "k2_max" => ("", "the cutoff in (k lambda0)^2 of the k -> 0 limit's points"),
        "k_candidates" => ("", "analysed (N, shell) points of the group, below the cutoff or not"),
        _ => return None,
    };
    Some((unit, if err { format!("one standard error of {stem} ({what})") } else { what.to_string() }))
}

fn params(t: &mut Table, spec: &RunSpec) {
    params_named(t, spec, "tau");
}

/// The run's parameters, its length under `tau_name` (the `timeseries`
/// table's `tau` is the sample's time, so the length is `tau_total` there).
fn params_named(t: &mut Table, spec: &RunSpec, tau_name: &str) {
    t.s("engine", Some(spec.engine.as_str().into()));
    t.f("alpha", Some(spec.alpha));
    t.n("n", Some(spec.n as u64));
    t.f("density", Some(spec.density));
    t.f(tau_name, Some(spec.tau));
    t.f("sample_interval", Some(spec.sample_interval));
    t.f("relax", Some(spec.relax));
    let d = spec.engine.dsmc();
    t.f("f", d.map(|d| d.f));
    t.n("cells", d.map(|d| d.cells as u64));
    t.f("dt", d.map(|d| d.dt));
    t.s("collisions_scheme", d.map(|d| d.scheme.as_str().to_string()));
}

/// A spec for the columns of an empty table (any valid one: a row's
/// columns do not depend on its values).
fn template_spec() -> RunSpec {
    RunSpec {
        engine: granflux_format::EngineChoice::Dsmc(granflux_format::DsmcParams {
            f: 1.0,
            cells: 1,
            dt: 0.01,
            scheme: granflux_engine::dsmc::CollisionScheme::Paper,
            force: false,
        }),
        alpha: 1.0,
        n: 1,
        density: 0.01,
        tau: 1.0,
        sample_interval: 0.1,
        relax: 0.0,
        seed: 0,
        shells: granflux_engine::Shells::ONE,
    }
}

/// Builds one table of a sweep as Parquet bytes.
pub async fn build_table_with(
    store: &Store,
    sweep: SweepId,
    table: &str,
    ctx: &TableContext,
) -> Result<Vec<u8>, CoordinatorError> {
    if !TABLES.contains(&table) {
        return Err(CoordinatorError::InvalidData(format!("table {table:?}: must be one of {}", TABLES.join(", "))));
    }
    let points = store.points(Some(sweep)).await?;
    let spec_of = |p: PointId| points.iter().find(|x| x.id == p).map(|x| x.spec.clone());
    let mut t = Table::default();
    match table {
        "runs" => {
            let hosts = store.job_hosts(sweep).await?;
            for j in store.jobs(Some(sweep)).await? {
                let Some(spec) = spec_of(j.point) else { continue };
                store.verify_job_run(&j).await?;
                run_row(&mut t, &j, &spec, hosts.get(&j.id));
            }
            t.typed_if_empty(|t| run_row(t, &template_job(), &template_spec(), None));
        }
        "points" => {
            let extrapolations = store.extrapolations(sweep).await?;
            for p in &points {
                // The c_inf design's entry for this point, when its group has a target.
                let design = extrapolations
                    .iter()
                    .find(|(k, _)| *k == p.group_key)
                    .and_then(|(_, v)| v.design.as_ref())
                    .and_then(|d| d.iter().find(|e| e.n == p.spec.n));
                point_row(&mut t, p, design);
            }
            t.typed_if_empty(|t| point_row(t, &template_point(), None));
        }
        "shells" => {
            for p in &points {
                shell_rows(&mut t, p);
            }
            t.typed_if_empty(|t| shell_rows(t, &template_point_with_shell()));
        }
        "correlations" => {
            for p in &points {
                let Some(a) = &p.analysis else { continue };
                correlation_rows(&mut t, p.id, &p.spec, a);
            }
            t.typed_if_empty(|t| {
                let record = PointRecord { lag_tau: vec![0.0], ..Default::default() };
                correlation_rows(t, PointId(0), &template_spec(), &record)
            });
        }
        "extrapolations" => {
            let rows = store.extrapolations(sweep).await?;
            for (key, v) in &rows {
                // The elastic control of the same method: the group with
                // alpha = 1 and every other setting equal, when the sweep has it.
                let control = elastic_key(key).and_then(|k| rows.iter().find(|(other, _)| *other == k)).map(|(_, c)| c);
                extrapolation_row(&mut t, key, v, control);
            }
            t.typed_if_empty(|t| {
                let record: GroupRecord = serde_json::from_str("{}").expect("every field has a default");
                extrapolation_row(t, "", &record, None)
            });
        }
        "timeseries" => {
            let dir = store.dir().to_path_buf();
            for j in store.jobs(Some(sweep)).await? {
                let Some(path) = &j.run_path else { continue };
                let Some(spec) = spec_of(j.point) else { continue };
                store.verify_job_run(&j).await?;
                let ts = read_timeseries(&dir.join(path))?;
                for k in 0..ts.tau.len() {
                    t.n("job_id", Some(j.id.0));
                    t.n("point_id", Some(j.point.0));
                    t.s("seed", Some(j.seed.to_string()));
                    params_named(&mut t, &spec, "tau_total");
                    t.f("tau", Some(ts.tau[k]));
                    t.f("w_re", Some(ts.w_re[k]));
                    t.f("w_im", Some(ts.w_im[k]));
                    t.f("wy_re", Some(ts.wy_re[k]));
                    t.f("wy_im", Some(ts.wy_im[k]));
                    t.f("temperature", Some(ts.temperature[k]));
                    t.n("collisions", Some(ts.collisions[k]));
                    t.f("momentum", Some(ts.momentum[k]));
                }
            }
            t.typed_if_empty(|t| {
                for (name, v) in [("job_id", 0u64), ("point_id", 0)] {
                    t.n(name, Some(v));
                }
                t.s("seed", None);
                params_named(t, &template_spec(), "tau_total");
                for name in ["tau", "w_re", "w_im", "wy_re", "wy_im", "temperature"] {
                    t.f(name, None);
                }
                t.n("collisions", None);
                t.f("momentum", None);
            });
        }
        _ => unreachable!("checked against TABLES above"),
    }
    let meta = table_meta(store, sweep, table, &points, ctx).await?;
    t.into_parquet(table, &meta)
}

/// The schema metadata of a table of `sweep`.
async fn table_meta(
    store: &Store,
    sweep: SweepId,
    table: &str,
    points: &[PointRow],
    ctx: &TableContext,
) -> Result<Vec<(String, String)>, CoordinatorError> {
    let (name, toml) = store.sweep_source(sweep).await?.unwrap_or_default();
    let mut settings: Vec<String> = points.iter().map(|p| p.settings.to_json()).collect();
    settings.sort();
    settings.dedup();
    let kv = |k: &str, v: String| (format!("granflux.{k}"), v);
    Ok(vec![
        kv("schema_version", TABLE_SCHEMA_VERSION.to_string()),
        kv("table", table.to_string()),
        kv("sweep_id", sweep.to_string()),
        kv("sweep_name", name),
        kv("version", env!("CARGO_PKG_VERSION").to_string()),
        kv("git_revision", ctx.git_revision.clone()),
        kv(
            "analysis_settings",
            if settings.len() == 1 { settings.remove(0) } else { format!("[{}]", settings.join(",")) },
        ),
        kv("sweep_file", toml),
    ])
}

/// The group key of the elastic control of `key`: the same text with
/// `alpha=1`; `None` for an elastic group itself.
fn elastic_key(key: &str) -> Option<String> {
    let mut found = false;
    let parts: Vec<String> = key
        .split(' ')
        .map(|part| match part.strip_prefix("alpha=") {
            Some(a) if a.parse::<f64>().is_ok_and(|a| a != 1.0) => {
                found = true;
                "alpha=1".to_string()
            }
            _ => part.to_string(),
        })
        .collect();
    found.then(|| parts.join(" "))
}

fn template_job() -> JobRow {
    JobRow {
        id: JobId(0),
        sweep: SweepId(0),
        point: PointId(0),
        replica: 0,
        seed: 0,
        state: crate::lifecycle::JobStatus::Queued,
        attempts: 0,
        summary: None,
        error: None,
        run_path: None,
        run_sha256: None,
        run_job: None,
        checkpoint: None,
        run_worker: None,
        samples_sha256: None,
        check: None,
    }
}

fn template_point() -> PointRow {
    PointRow {
        id: PointId(0),
        sweep: SweepId(0),
        spec: template_spec(),
        group_key: String::new(),
        analysis: None,
        analysis_error: None,
        target: None,
        target_state: None,
        settings: crate::sweep::AnalysisSettings::default(),
    }
}

/// A point with an (empty) analysis, for the columns of an empty `shells`
/// table.
fn template_point_with_shell() -> PointRow {
    PointRow { analysis: Some(PointRecord::default()), ..template_point() }
}

fn run_row(t: &mut Table, j: &JobRow, spec: &RunSpec, host: Option<&crate::store::JobHost>) {
    t.n("job_id", Some(j.id.0));
    t.n("sweep_id", Some(j.sweep.0));
    t.n("point_id", Some(j.point.0));
    t.n("replica", Some(u64::from(j.replica)));
    t.s("seed", Some(j.seed.to_string()));
    t.s("state", Some(j.state.as_str().to_string()));
    t.n("attempts", Some(u64::from(j.attempts)));
    params(t, spec);
    let s = j.summary.as_ref();
    t.n("samples", s.map(|s| s.samples));
    t.f("temperature_mean", s.map(|s| s.temperature_mean));
    t.n("collisions", s.map(|s| s.collisions));
    t.f("wall_seconds", s.map(|s| s.wall_seconds));
    t.f("overhead_seconds", s.map(|s| s.overhead_seconds));
    t.f("tau_relax", s.map(|s| s.tau_relax));
    t.f("momentum_max", s.map(|s| s.momentum_max));
    t.n("overlaps", s.map(|s| s.overlaps));
    t.n("resumed_from_sample", s.map(|s| s.resumed_from_sample));
    t.s("run_path", j.run_path.clone());
    t.s("error", j.error.clone());
    t.s("host", host.and_then(|h| h.hostname.clone()));
    t.i("started_at", host.map(|h| h.started_at));
    t.i("ended_at", host.and_then(|h| h.ended_at));
}

fn point_row(t: &mut Table, p: &PointRow, design: Option<&DesignEntry>) {
    t.n("point_id", Some(p.id.0));
    t.n("sweep_id", Some(p.sweep.0));
    params(t, &p.spec);
    t.s("group_key", Some(p.group_key.clone()));
    let a = p.analysis.as_ref().map(|a| &a.report);
    t.n("n_runs", a.map(|a| a.n_runs as u64));
    // Every number of the analysis, the mode check's included (null where
    // not computed or without both modes).
    let numbers = a.map(PointReport::numbers).unwrap_or_default();
    for name in PointReport::number_names() {
        t.f(name, numbers.iter().find(|(k, _)| *k == name).map(|(_, v)| *v));
    }
    let s = |f: fn(&PointReport) -> &String| a.map(|a| f(a).clone()).filter(|x| !x.is_empty());
    t.s("fit_window", s(|a| &a.fit_window));
    t.s("modes", s(|a| &a.modes));
    t.s("estimator", s(|a| &a.estimator));
    t.s("normalization", s(|a| &a.normalization));
    t.s("error_method", s(|a| &a.error_method));
    t.s("analysis_error", p.analysis_error.clone());
    // Theory at the point, for plotting next to the measurement.
    let th = granflux_analysis::theory::Theory::new(p.spec.alpha, p.spec.n, p.spec.density);
    t.f("omega0", Some(th.omega0));
    t.f("k_tilde", Some(th.k_tilde));
    t.f("nu_tilde_theory", Some(th.nu_tilde_theory));
    t.f("nu_tilde_theory_modified", Some(th.nu_tilde_theory_modified));
    t.f("c_theory", Some(th.c_theory));
    t.f("c_theory_white", Some(th.c_theory_white));
    t.b("near_critical", Some(p.spec.n as f64 / th.n_critical >= granflux_analysis::report::NEAR_CRITICAL));
    // The c_inf target's design (coordinator/src/target.rs): runs planned,
    // information per CPU relative to the group's best size, grow/hold/costly.
    t.n("design_planned_runs", design.map(|d| u64::from(d.planned_runs)));
    t.f("design_efficiency", design.map(|d| d.efficiency));
    t.s("design_role", design.map(|d| d.role.clone()));
}

/// One row per (point, shell): shell 1 from the point's own analysis, then
/// every further shell its runs sample (docs/physics.md 5b), with the
/// numbers of the same analysis settings. The `points` table keeps one row
/// per point (shell 1) for the 1/N figures and printouts.
fn shell_rows(t: &mut Table, p: &PointRow) {
    let th = granflux_analysis::theory::Theory::new(p.spec.alpha, p.spec.n, p.spec.density);
    let first =
        p.analysis.as_ref().map(|a| (1, th.k_tilde, p.spec.n as f64, Some(&a.report), p.analysis_error.clone()));
    let rest = p
        .analysis
        .iter()
        .flat_map(|a| &a.shells)
        .map(|s| (s.shell, s.k_tilde, s.n_equivalent, s.report.as_ref(), s.error.clone()));
    for (shell, k_tilde, n_equivalent, report, error) in first.into_iter().chain(rest) {
        t.n("point_id", Some(p.id.0));
        t.n("sweep_id", Some(p.sweep.0));
        params(t, &p.spec);
        t.s("group_key", Some(p.group_key.clone()));
        t.n("shell", Some(u64::from(shell)));
        t.f("k_tilde", Some(k_tilde));
        t.f("k_tilde_sq", Some(k_tilde * k_tilde));
        t.f("n_equivalent", Some(n_equivalent));
        t.n("n_runs", report.map(|a| a.n_runs as u64));
        let numbers = report.map(PointReport::numbers).unwrap_or_default();
        for name in PointReport::number_names() {
            t.f(name, numbers.iter().find(|(k, _)| *k == name).map(|(_, v)| *v));
        }
        t.s("estimator", report.map(|a| a.estimator.clone()).filter(|x| !x.is_empty()));
        t.s("analysis_error", error);
        t.b("near_critical", Some(p.spec.n as f64 / th.n_critical >= granflux_analysis::report::NEAR_CRITICAL));
    }
}

fn correlation_rows(t: &mut Table, point: PointId, spec: &RunSpec, a: &PointRecord) {
    for (k, lag) in a.lag_tau.iter().enumerate() {
        t.n("point_id", Some(point.0));
        params(t, spec);
        t.f("lag_tau", Some(*lag));
        t.f("c", a.c_lag.get(k).copied());
        t.f("c_err", a.c_lag_err.get(k).copied());
        t.n("n_pairs", a.n_pairs.get(k).copied());
        t.s("normalization", Some(a.report.normalization.clone()).filter(|x| !x.is_empty()));
    }
}

fn extrapolation_row(t: &mut Table, key: &str, v: &GroupRecord, control: Option<&GroupRecord>) {
    t.s("group_key", Some(key.to_string()));
    t.s("estimator", Some(v.fit.estimator.clone()).filter(|x| !x.is_empty()));
    t.s("modes", v.fit.modes.clone());
    t.s("fit_window", v.fit.fit_window.clone());
    t.s("engine", Some(v.engine.clone()).filter(|x| !x.is_empty()));
    t.f("alpha", Some(v.alpha));
    t.f("f", v.f);
    t.f("fictive_per_cell", v.fictive_per_cell);
    t.f("dt", v.dt);
    t.n("cells", v.cells.map(|c| c as u64));
    t.s("collisions_scheme", v.collisions_scheme.clone());
    t.n("n_points", Some(v.fit.n_points as u64));
    for (name, x) in v.fit.numbers() {
        t.f(name, Some(x));
    }
    t.f("max_n_over_n_critical", Some(v.max_n_over_n_critical));
    // The c_inf target's design: "N:runs->planned:role:efficiency" per size.
    t.s(
        "design",
        v.design.as_ref().map(|d| {
            d.iter()
                .map(|e| format!("{}:{}->{}:{}:{:.3}", e.n, e.runs, e.planned_runs, e.role, e.efficiency))
                .collect::<Vec<_>>()
                .join(" ")
        }),
    );
    t.f("design_projected_err", v.design_projected_err);
    // Beside every c_inf, its elastic control (same route).
    t.f("c_inf_elastic_control", control.map(|c| c.fit.c_inf));
    t.f("c_inf_elastic_control_err", control.map(|c| c.fit.c_inf_err));
    t.f("c_inf_paper_elastic_control", control.map(|c| c.fit.c_inf_paper));
    t.f("c_inf_paper_elastic_control_err", control.map(|c| c.fit.c_inf_paper_err));
    // The c theory curves at this alpha, next to c_inf.
    let alpha = Some(v.alpha).filter(|a| !a.is_nan());
    t.f("c_theory", alpha.map(granflux_analysis::theory::c_coloured_noise));
    t.f("c_theory_white", alpha.map(granflux_analysis::theory::c_white_noise));
    k_limit_columns(t, v.k_limit.as_ref());
}

/// The quantities of the k -> 0 limit, in column order.
const K_QUANTITIES: [&str; 3] = ["c_inf", "nu_tilde_inf", "nu_tilde_prime_inf"];

/// The limit k -> 0 of a group (`GroupRecord::k_limit`): per quantity the
/// chosen form's value with its total, statistical and model errors, the
/// form, and every form's intercept, chi^2 and leave-one-out score.
fn k_limit_columns(t: &mut Table, k: Option<&crate::record::GroupKLimit>) {
    use granflux_analysis::klimit::KModel;
    t.f("k2_max", k.map(|k| k.k2_max));
    t.n("k_candidates", k.map(|k| k.n_candidates as u64));
    for q in K_QUANTITIES {
        let outcome = k.and_then(|k| k.quantities().into_iter().find(|(name, _)| *name == q).map(|(_, o)| o));
        let l = outcome.and_then(|o| o.limit.as_ref());
        t.f(&format!("{q}_k"), l.map(|l| l.value));
        t.f(&format!("{q}_k_err"), l.map(|l| l.total_err));
        t.f(&format!("{q}_k_stat_err"), l.map(|l| l.stat_err));
        t.f(&format!("{q}_k_model_err"), l.map(|l| l.model_err));
        t.s(&format!("{q}_k_form"), l.map(|l| l.chosen.clone()));
        t.b(&format!("{q}_k_none_passed"), l.map(|l| l.none_passed));
        t.n(&format!("{q}_k_n_points"), l.map(|l| l.n_points as u64));
        t.s(&format!("{q}_k_error"), outcome.and_then(|o| o.error.clone()));
        for m in KModel::ALL {
            let f = l.and_then(|l| l.model(m));
            let name = m.name();
            t.f(&format!("{q}_k_{name}"), f.map(|f| f.intercept));
            t.f(&format!("{q}_k_{name}_err"), f.map(|f| f.intercept_err));
            t.f(&format!("{q}_k_{name}_chi2"), f.map(|f| f.chi2));
            t.n(&format!("{q}_k_{name}_dof"), f.map(|f| f.dof as u64));
            t.f(&format!("{q}_k_{name}_p"), f.map(|f| f.p_value));
            t.f(&format!("{q}_k_{name}_cv"), f.map(|f| f.cv_score));
        }
    }
}

/// What a route's quantity is, for column descriptions.
fn route_quantity_doc(q: &str) -> Option<&'static str> {
    Some(match q {
        "nu_tilde" => "reduced shear viscosity nu~ (eq. 2.10)",
        "c" => "FDR-violation coefficient c (eq. 2.11)",
        "nu_tilde_prime" => "nu~' = c nu~",
        "cov_nu_tilde_nu_tilde_prime" => "jackknife covariance of nu~ and nu~'",
        _ => return None,
    })
}

/// How a route computes its numbers, by the route's name.
fn route_doc(route: Estimator) -> &'static str {
    match route {
        Estimator::Paper => "the paper's route: tau0 and C(0) both from the exponential fit",
        Estimator::Raw => "the raw route: tau0 from the fit, C(0) measured at lag 0",
        Estimator::Weighted => {
            "the weighted route: tau0 from the inverse-variance weighted fit, C(0) measured at lag 0"
        }
        Estimator::Integral => "the integral route: the integrated correlation time, C(0) measured at lag 0",
    }
}

/// The description of a route-suffixed column (`c_weighted`, the mode
/// check's `c_paper_x` and `mode_correlation_c_paper`), if `stem` is one.
fn route_column_doc(stem: &str) -> Option<String> {
    let (mode, rest) = if let Some(r) = stem.strip_prefix("mode_correlation_") {
        (Some("correlation"), r)
    } else if let Some(r) = stem.strip_suffix("_x") {
        (Some("x"), r)
    } else if let Some(r) = stem.strip_suffix("_y") {
        (Some("y"), r)
    } else {
        (None, stem)
    };
    let route = Estimator::ALL.into_iter().find(|e| rest.ends_with(&format!("_{}", e.name())))?;
    let q = rest.strip_suffix(&format!("_{}", route.name()))?;
    let what = route_quantity_doc(q)?;
    let how = route_doc(route);
    Some(match mode {
        None => format!("{what} by {how}"),
        Some("correlation") => {
            format!("correlation over the jackknife groups of the x-only and y-only estimates of {what} ({how})")
        }
        Some(m) => format!("{what} from the {m} mode alone (k along {m}), by {how}"),
    })
}

/// The description of a k -> 0 limit column (`{quantity}_k...`), if `name` is one.
fn k_column_doc(name: &str) -> Option<String> {
    let (q, rest) =
        K_QUANTITIES.iter().find_map(|q| name.strip_prefix(q).and_then(|r| r.strip_prefix("_k")).map(|r| (*q, r)))?;
    let what = match q {
        "c_inf" => "c",
        "nu_tilde_inf" => "nu~",
        _ => "nu~'",
    };
    use granflux_analysis::klimit::KModel;
    let limit = format!("the limit k -> 0 of {what} over every (N, shell) point with k~^2 <= k2_max");
    Some(match rest {
        "" => format!("{limit}: the chosen form's value (the answer with a total error)"),
        "_err" => format!("total error of {limit}: statistical and model (the spread of the forms that pass chi^2)"),
        "_stat_err" => format!("statistical error of the chosen form of {limit}"),
        "_model_err" => format!("model error of {limit}: what the other passing forms add to the statistical"),
        "_form" => format!(
            "the form chosen by leave-one-out for {limit}: linear, quadratic or bounded in k~^2, with _box or _box2 \
             when joint in (N, k) (plus e N/N_c or e (N/N_c)^2)"
        ),
        "_none_passed" => format!("no form passed chi^2 (p >= 0.05) in {limit}"),
        "_n_points" => format!("points fitted in {limit}"),
        "_error" => format!("why there is no {limit}"),
        other => {
            let other = other.strip_prefix('_')?;
            // The longest form name that prefixes the rest (`linear_box2` before `linear`).
            let m = KModel::ALL.iter().map(|m| m.name()).filter(|m| other.starts_with(m)).max_by_key(|m| m.len())?;
            let field = other[m.len()..].strip_prefix('_').unwrap_or("");
            if !other[m.len()..].is_empty() && !other[m.len()..].starts_with('_') {
                return None;
            }
            let m = m.replace('_', " + ").replace("box2", "(N/N_c)^2 box term").replace("box", "N/N_c box term");
            let form = |m: &str| format!("the {m} form's intercept (of {limit})");
            match field {
                "" => form(&m),
                "err" => format!("one standard error of {}", form(&m)),
                "chi2" => format!("chi^2 of the {m} form in {limit}"),
                "dof" => format!("degrees of freedom of the {m} form in {limit}"),
                "p" => format!("probability of a larger chi^2 for the {m} form in {limit}"),
                "cv" => format!("leave-one-out score (sum of squared pulls) of the {m} form in {limit}"),
                _ => return None,
            }
        }
    })
}

/// The migration versions recorded in `dir`'s database and those this build
/// applies, `(applied, known)`, read as [`Store::open_reader`] reads
/// (nothing in `dir` is written). A reader such as `granflux figures`
/// checks them before opening the store: a database at another version is
/// not its to read (and [`Store::open`] would migrate it, perhaps under a
/// live coordinator of that version).
pub async fn schema_versions(dir: &std::path::Path) -> Result<(Vec<i64>, Vec<i64>), CoordinatorError> {
    use sqlx::ConnectOptions;
    use sqlx::Connection;
    // Read as a reader does: nothing in the directory is written.
    let (opts, _snapshot) = crate::reader::reader_options(dir)?;
    let mut conn = opts.connect().await?;
    let applied: Vec<i64> = sqlx::query_scalar("SELECT version FROM _sqlx_migrations WHERE success ORDER BY version")
        .fetch_all(&mut conn)
        .await?;
    conn.close().await?;
    let known = sqlx::migrate!("./migrations").iter().map(|m| m.version).collect();
    Ok((applied, known))
}

#[cfg(test)]
mod tests {
    use super::*;
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

    /// A sweep just submitted (nothing run yet): every table has all its
    /// columns with no rows, no column is unsigned, flags are Boolean,
    /// seeds text, every column has a unit and a description, and the
    /// embedded Arrow schema (what pyarrow reads) carries the metadata.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn tables_are_typed_documented_and_complete_when_empty() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).await.unwrap();
        let toml = "name = \"<b>t</b>\"\ntau = 10.0\nseeds = 2\nseed = 5\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100, 200]\n";
        let sweep = crate::sweep::parse_sweep(toml, "t.toml").unwrap();
        let seeds: Vec<Vec<u64>> = sweep
            .points
            .iter()
            .map(|p| (0..p.runs).map(|r| crate::sweep::job_seed(sweep.seed, &p.spec, r)).collect())
            .collect();
        let (id, _) = store.insert_sweep(&sweep, toml, &seeds, false, 0).await.unwrap();
        let ctx = TableContext { git_revision: "abc123".into() };
        let mut undocumented = Vec::new();
        for table in TABLES {
            let bytes = build_table_with(&store, id, table, &ctx).await.unwrap();
            let path = dir.path().join(format!("{table}.parquet"));
            std::fs::write(&path, bytes).unwrap();
            let builder = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&path).unwrap()).unwrap();
            let schema = builder.schema().clone();
            let meta = schema.metadata();
            assert_eq!(meta["granflux.schema_version"], TABLE_SCHEMA_VERSION, "{table}");
            assert_eq!(meta["granflux.git_revision"], "abc123");
            assert_eq!(meta["granflux.sweep_name"], "<b>t</b>");
            assert_eq!(meta["granflux.sweep_file"], toml);
            assert!(meta["granflux.analysis_settings"].contains("estimator"), "{meta:?}");
            assert!(schema.fields().len() > 5, "{table}: {} columns", schema.fields().len());
            for f in schema.fields() {
                assert!(
                    !matches!(f.data_type(), DataType::UInt8 | DataType::UInt16 | DataType::UInt32 | DataType::UInt64),
                    "{table}.{} is unsigned",
                    f.name()
                );
                assert!(!f.metadata()["description"].is_empty(), "{table}.{} has no description", f.name());
                if written_column_doc(f.name()).is_none() {
                    undocumented.push(format!("{table}.{}", f.name()));
                }
                assert!(f.metadata().contains_key("unit"), "{table}.{}", f.name());
            }
            let field = |name: &str| schema.field_with_name(name).map(|f| f.data_type().clone());
            match table {
                "runs" => {
                    assert_eq!(field("seed").unwrap(), DataType::Utf8);
                    assert_eq!(field("host").unwrap(), DataType::Utf8);
                    assert_eq!(field("started_at").unwrap(), DataType::Int64);
                    // Two points of two seeds, nothing run: four queued rows.
                    let rows: usize = builder.build().unwrap().map(|b| b.unwrap().num_rows()).sum();
                    assert_eq!(rows, 4);
                }
                "points" => {
                    assert_eq!(field("near_critical").unwrap(), DataType::Boolean);
                    assert_eq!(field("n").unwrap(), DataType::Int64);
                    assert_eq!(field("c_raw_err").unwrap(), DataType::Float64);
                    assert_eq!(schema.field_with_name("tau0").unwrap().metadata()["unit"], "t*");
                }
                "timeseries" => {
                    assert_eq!(field("tau_total").unwrap(), DataType::Float64);
                    assert_eq!(field("alpha").unwrap(), DataType::Float64);
                }
                "shells" => {
                    assert_eq!(field("shell").unwrap(), DataType::Int64);
                    assert_eq!(field("k_tilde_sq").unwrap(), DataType::Float64);
                    assert_eq!(field("c_weighted_err").unwrap(), DataType::Float64);
                    let rows: usize = builder.build().unwrap().map(|b| b.unwrap().num_rows()).sum();
                    assert_eq!(rows, 0, "nothing analysed, no shell rows");
                }
                "extrapolations" => {
                    assert_eq!(field("c_inf_paper").unwrap(), DataType::Float64);
                    assert_eq!(field("n_points").unwrap(), DataType::Int64);
                    assert_eq!(field("c_inf_k_err").unwrap(), DataType::Float64);
                    assert_eq!(field("nu_tilde_inf_k_form").unwrap(), DataType::Utf8);
                    assert_eq!(field("c_inf_k_bounded_chi2").unwrap(), DataType::Float64);
                    assert_eq!(field("nu_tilde_prime_inf_k_quadratic_dof").unwrap(), DataType::Int64);
                    let d = schema.field_with_name("c_inf_k_err").unwrap().metadata()["description"].clone();
                    assert!(d.starts_with("total error of the limit k -> 0 of c"), "{d}");
                }
                _ => {}
            }
        }
        assert!(undocumented.is_empty(), "columns without a written description: {}", undocumented.join(", "));
        assert!(
            build_table_with(&store, id, "nope", &TableContext { git_revision: "unknown".into() })
                .await
                .unwrap_err()
                .to_string()
                .contains("must be one of")
        );
    }
}
