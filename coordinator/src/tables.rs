//! The tables users pull, as Parquet bytes: `runs`, `points`,
//! `correlations`, `extrapolations`, `timeseries`. Column names are
//! snake_case; parameters that do not apply (DSMC fields of MD rows,
//! results not yet computed) are null. Every file carries
//! `granflux.schema_version`, `granflux.table` and `granflux.sweep_id`.

use std::sync::Arc;

use arrow::array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow::datatypes::{DataType, Field, Schema};
use granflux_format::{RunSpec, SCHEMA_VERSION, read_timeseries};
use parquet::arrow::ArrowWriter;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use serde_json::Value;

use crate::CoordinatorError;
use crate::ids::SweepId;
use crate::store::{JobRow, PointRow, Store};

/// Table names accepted by [`build_table`].
pub const TABLES: [&str; 5] = ["runs", "points", "correlations", "extrapolations", "timeseries"];

enum Col {
    F(Vec<Option<f64>>),
    U(Vec<Option<u64>>),
    S(Vec<Option<String>>),
}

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
    fn u(&mut self, name: &str, v: Option<u64>) {
        if let Col::U(c) = self.col(name, || Col::U(Vec::new())) {
            c.push(v);
        }
    }
    fn s(&mut self, name: &str, v: Option<String>) {
        if let Col::S(c) = self.col(name, || Col::S(Vec::new())) {
            c.push(v);
        }
    }

    fn into_parquet(self, table: &str, sweep: SweepId) -> Result<Vec<u8>, CoordinatorError> {
        let mut fields = Vec::new();
        let mut arrays: Vec<ArrayRef> = Vec::new();
        for (name, col) in self.cols {
            match col {
                Col::F(v) => {
                    fields.push(Field::new(name, DataType::Float64, true));
                    arrays.push(Arc::new(Float64Array::from(v)));
                }
                Col::U(v) => {
                    fields.push(Field::new(name, DataType::UInt64, true));
                    arrays.push(Arc::new(UInt64Array::from(v)));
                }
                Col::S(v) => {
                    fields.push(Field::new(name, DataType::Utf8, true));
                    arrays.push(Arc::new(StringArray::from(v)));
                }
            }
        }
        let schema = Arc::new(Schema::new(fields));
        let props = WriterProperties::builder()
            .set_key_value_metadata(Some(vec![
                KeyValue::new("granflux.schema_version".into(), SCHEMA_VERSION.to_string()),
                KeyValue::new("granflux.table".into(), table.to_string()),
                KeyValue::new("granflux.sweep_id".into(), sweep.to_string()),
            ]))
            .build();
        let perr = |e: &dyn std::fmt::Display| CoordinatorError::Storage(format!("table {table}: {e}"));
        let mut buf = Vec::new();
        let mut w = ArrowWriter::try_new(&mut buf, schema.clone(), Some(props)).map_err(|e| perr(&e))?;
        if !arrays.is_empty() {
            let batch = RecordBatch::try_new(schema, arrays).map_err(|e| perr(&e))?;
            w.write(&batch).map_err(|e| perr(&e))?;
        }
        w.close().map_err(|e| perr(&e))?;
        Ok(buf)
    }
}

fn params(t: &mut Table, spec: &RunSpec) {
    t.s("engine", Some(spec.engine.as_str().into()));
    t.f("alpha", Some(spec.alpha));
    t.u("n", Some(spec.n as u64));
    t.f("density", Some(spec.density));
    t.f("tau", Some(spec.tau));
    t.f("sample_interval", Some(spec.sample_interval));
    t.f("relax", Some(spec.relax));
    let d = spec.dsmc.as_ref();
    t.f("f", d.map(|d| d.f));
    t.u("cells", d.map(|d| d.cells as u64));
    t.f("dt", d.map(|d| d.dt));
    t.s("collisions_scheme", d.map(|d| d.scheme.as_str().to_string()));
}

fn num(v: &Value, k: &str) -> Option<f64> {
    v.get(k).and_then(Value::as_f64)
}

/// Fields of a point's analysis, in table order.
pub const POINT_FIELDS: [&str; 45] = [
    "tau0",
    "tau0_err",
    "c0_fit",
    "c0_fit_err",
    "c0_raw",
    "c0_raw_err",
    "nu_tilde",
    "nu_tilde_err",
    "c",
    "c_err",
    "c_raw",
    "c_raw_err",
    "nu_tilde_prime",
    "nu_tilde_prime_err",
    "temperature_mean",
    "temperature_mean_err",
    "n_over_n_critical",
    "fit_first_lag_tau",
    "fit_last_lag_tau",
    "cov_nu_tilde_nu_tilde_prime",
    "nu_tilde_prime_raw",
    "nu_tilde_prime_raw_err",
    "cov_nu_tilde_nu_tilde_prime_raw",
    "tau_int",
    "tau_int_err",
    "nu_tilde_int",
    "nu_tilde_int_err",
    "c_int",
    "c_int_err",
    "nu_tilde_prime_int",
    "nu_tilde_prime_int_err",
    "cov_nu_tilde_nu_tilde_prime_int",
    "nu_tilde_x_err",
    "c_x",
    "c_x_err",
    "c_raw_x",
    "c_raw_x_err",
    "c_int_x",
    "c_int_x_err",
    "mode_correlation_nu_tilde",
    "mode_correlation_c",
    "mode_correlation_c_raw",
    "mode_correlation_c_int",
    "nu_tilde_x",
    "nu_tilde_y",
];

/// Builds one table of a sweep as Parquet bytes.
pub async fn build_table(store: &Store, sweep: SweepId, table: &str) -> Result<Vec<u8>, CoordinatorError> {
    let points = store.points(Some(sweep)).await?;
    let spec_of = |p: crate::ids::PointId| points.iter().find(|x| x.id == p).map(|x| x.spec.clone());
    let mut t = Table::default();
    match table {
        "runs" => {
            for j in store.jobs(Some(sweep)).await? {
                let Some(spec) = spec_of(j.point) else { continue };
                store.verify_job_run(&j).await?;
                run_row(&mut t, &j, &spec);
            }
        }
        "points" => {
            let extrapolations = store.extrapolations(sweep).await?;
            for p in &points {
                // The c_inf design's entry for this point, when its group has a target.
                let design = extrapolations
                    .iter()
                    .find(|(k, _)| *k == p.group_key)
                    .and_then(|(_, v)| v.get("design").and_then(Value::as_array))
                    .and_then(|d| d.iter().find(|e| e.get("n").and_then(Value::as_u64) == Some(p.spec.n as u64)));
                point_row(&mut t, p, design);
            }
        }
        "correlations" => {
            for p in &points {
                let Some(a) = &p.analysis else { continue };
                let lags = a.get("lag_tau").and_then(Value::as_array).cloned().unwrap_or_default();
                let c = a.get("c_lag").and_then(Value::as_array).cloned().unwrap_or_default();
                let ce = a.get("c_lag_err").and_then(Value::as_array).cloned().unwrap_or_default();
                let np = a.get("n_pairs").and_then(Value::as_array).cloned().unwrap_or_default();
                for (k, lag) in lags.iter().enumerate() {
                    t.u("point_id", Some(p.id.0));
                    params(&mut t, &p.spec);
                    t.f("lag_tau", lag.as_f64());
                    t.f("c", c.get(k).and_then(Value::as_f64));
                    t.f("c_err", ce.get(k).and_then(Value::as_f64));
                    t.u("n_pairs", np.get(k).and_then(Value::as_u64));
                    t.s("normalization", a.get("normalization").and_then(Value::as_str).map(str::to_string));
                }
            }
        }
        "extrapolations" => {
            let rows = store.extrapolations(sweep).await?;
            for (key, v) in &rows {
                // The elastic control of the same method: the group with
                // alpha = 1 and every other setting equal, when the sweep has it.
                let control = elastic_key(key).and_then(|k| rows.iter().find(|(other, _)| *other == k)).map(|(_, c)| c);
                t.s("group_key", Some(key.clone()));
                for k in ["estimator", "modes", "fit_window"] {
                    t.s(k, v.get(k).and_then(Value::as_str).map(str::to_string));
                }
                t.s("engine", v.get("engine").and_then(Value::as_str).map(str::to_string));
                for k in ["alpha", "f", "fictive_per_cell", "dt"] {
                    t.f(k, num(v, k));
                }
                t.u("cells", v.get("cells").and_then(Value::as_u64));
                t.s("collisions_scheme", v.get("collisions_scheme").and_then(Value::as_str).map(str::to_string));
                t.u("n_points", v.get("n_points").and_then(Value::as_u64));
                for k in [
                    "nu_tilde_inf",
                    "nu_tilde_inf_err",
                    "nu_tilde_slope",
                    "nu_tilde_slope_err",
                    "nu_tilde_chi2_per_dof",
                    "nu_tilde_prime_inf",
                    "nu_tilde_prime_inf_err",
                    "nu_tilde_prime_slope",
                    "nu_tilde_prime_slope_err",
                    "nu_tilde_prime_chi2_per_dof",
                    "c_inf",
                    "c_inf_err",
                    "c_inf_paper",
                    "c_inf_paper_err",
                    "c_inf_fit",
                    "c_inf_fit_err",
                    "c_inf_raw",
                    "c_inf_raw_err",
                    "c_inf_integral",
                    "c_inf_integral_err",
                    "nu_tilde_inf_fit",
                    "nu_tilde_inf_fit_err",
                    "nu_tilde_inf_integral",
                    "nu_tilde_inf_integral_err",
                    "max_n_over_n_critical",
                ] {
                    t.f(k, num(v, k));
                }
                // The c_inf target's design: "N:runs->planned:role:efficiency" per size.
                t.s(
                    "design",
                    v.get("design").and_then(Value::as_array).map(|d| {
                        d.iter()
                            .map(|e| {
                                let u = |k: &str| e.get(k).and_then(Value::as_u64).unwrap_or(0);
                                let role = e.get("role").and_then(Value::as_str).unwrap_or("?");
                                let eff = num(e, "efficiency").unwrap_or(f64::NAN);
                                format!("{}:{}->{}:{role}:{eff:.3}", u("n"), u("runs"), u("planned_runs"))
                            })
                            .collect::<Vec<_>>()
                            .join(" ")
                    }),
                );
                t.f("design_projected_err", num(v, "design_projected_err"));
                // Beside every c_inf, its elastic control (same route).
                t.f("c_inf_elastic_control", control.and_then(|c| num(c, "c_inf")));
                t.f("c_inf_elastic_control_err", control.and_then(|c| num(c, "c_inf_err")));
                t.f("c_inf_paper_elastic_control", control.and_then(|c| num(c, "c_inf_paper")));
                t.f("c_inf_paper_elastic_control_err", control.and_then(|c| num(c, "c_inf_paper_err")));
                // The c theory curves at this alpha, next to c_inf.
                let alpha = num(v, "alpha");
                t.f("c_theory", alpha.map(granflux_analysis::theory::c_coloured_noise));
                t.f("c_theory_white", alpha.map(granflux_analysis::theory::c_white_noise));
            }
        }
        "timeseries" => {
            let dir = store.dir().to_path_buf();
            for j in store.jobs(Some(sweep)).await? {
                let Some(path) = &j.run_path else { continue };
                store.verify_job_run(&j).await?;
                let ts = read_timeseries(&dir.join(path))?;
                for k in 0..ts.tau.len() {
                    t.u("job_id", Some(j.id.0));
                    t.u("point_id", Some(j.point.0));
                    t.u("seed", Some(j.seed));
                    t.f("tau", Some(ts.tau[k]));
                    t.f("w_re", Some(ts.w_re[k]));
                    t.f("w_im", Some(ts.w_im[k]));
                    t.f("wy_re", Some(ts.wy_re[k]));
                    t.f("wy_im", Some(ts.wy_im[k]));
                    t.f("temperature", Some(ts.temperature[k]));
                    t.u("collisions", Some(ts.collisions[k]));
                    t.f("momentum", Some(ts.momentum[k]));
                }
            }
        }
        other => {
            return Err(CoordinatorError::InvalidData(format!(
                "table {other:?}: must be one of {}",
                TABLES.join(", ")
            )));
        }
    }
    t.into_parquet(table, sweep)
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

fn run_row(t: &mut Table, j: &JobRow, spec: &RunSpec) {
    t.u("job_id", Some(j.id.0));
    t.u("sweep_id", Some(j.sweep.0));
    t.u("point_id", Some(j.point.0));
    t.u("replica", Some(j.replica as u64));
    t.u("seed", Some(j.seed));
    t.s("state", Some(j.state.as_str().to_string()));
    t.u("attempts", Some(j.attempts as u64));
    params(t, spec);
    let s = j.summary.as_ref();
    let g = |k: &str| s.and_then(|s| num(s, k));
    t.u("samples", s.and_then(|s| s.get("samples").and_then(Value::as_u64)));
    t.f("temperature_mean", g("temperature_mean"));
    t.u("collisions", s.and_then(|s| s.get("collisions").and_then(Value::as_u64)));
    t.f("wall_seconds", g("wall_seconds"));
    t.f("overhead_seconds", g("overhead_seconds"));
    t.f("tau_relax", g("tau_relax"));
    t.f("momentum_max", g("momentum_max"));
    t.u("overlaps", s.and_then(|s| s.get("overlaps").and_then(Value::as_u64)));
    t.u("resumed_from_sample", s.and_then(|s| s.get("resumed_from_sample").and_then(Value::as_u64)));
    t.s("run_path", j.run_path.clone());
    t.s("error", j.error.clone());
}

fn point_row(t: &mut Table, p: &PointRow, design: Option<&Value>) {
    t.u("point_id", Some(p.id.0));
    t.u("sweep_id", Some(p.sweep.0));
    params(t, &p.spec);
    t.s("group_key", Some(p.group_key.clone()));
    let a = p.analysis.as_ref();
    t.u("n_runs", a.and_then(|a| a.get("n_runs").and_then(Value::as_u64)));
    for k in POINT_FIELDS {
        t.f(k, a.and_then(|a| num(a, k)));
    }
    let s = |k: &str| a.and_then(|a| a.get(k).and_then(Value::as_str).map(str::to_string));
    t.s("fit_window", s("fit_window"));
    t.s("modes", s("modes"));
    t.s("estimator", s("estimator"));
    t.s("normalization", s("normalization"));
    t.s("error_method", s("error_method"));
    t.s("analysis_error", p.analysis_error.clone());
    // Theory at the point, for plotting next to the measurement.
    let th = granflux_analysis::theory::Theory::new(p.spec.alpha, p.spec.n, p.spec.density);
    t.f("omega0", Some(th.omega0));
    t.f("k_tilde", Some(th.k_tilde));
    t.f("nu_tilde_theory", Some(th.nu_tilde_theory));
    t.f("nu_tilde_theory_modified", Some(th.nu_tilde_theory_modified));
    t.f("c_theory", Some(th.c_theory));
    t.f("c_theory_white", Some(th.c_theory_white));
    t.u("near_critical", Some((p.spec.n as f64 / th.n_critical >= granflux_analysis::report::NEAR_CRITICAL) as u64));
    // The c_inf target's design (coordinator/src/target.rs): runs planned,
    // information per CPU relative to the group's best size, grow/hold/costly.
    t.u("design_planned_runs", design.and_then(|d| d.get("planned_runs").and_then(Value::as_u64)));
    t.f("design_efficiency", design.and_then(|d| num(d, "efficiency")));
    t.s("design_role", design.and_then(|d| d.get("role").and_then(Value::as_str).map(str::to_string)));
}

/// The migration versions recorded in `dir`'s database and those this build
/// applies, `(applied, known)`, read over a read-only connection. A reader
/// such as `granflux figures` checks them before [`Store::open`], which
/// would otherwise migrate a database written by an older granflux (perhaps
/// under a live coordinator of that version).
pub async fn schema_versions(dir: &std::path::Path) -> Result<(Vec<i64>, Vec<i64>), CoordinatorError> {
    use sqlx::ConnectOptions;
    use sqlx::Connection;
    let mut conn = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(dir.join(crate::store::DB_FILE))
        .read_only(true)
        .busy_timeout(std::time::Duration::from_secs(10))
        .connect()
        .await?;
    let applied: Vec<i64> = sqlx::query_scalar("SELECT version FROM _sqlx_migrations WHERE success ORDER BY version")
        .fetch_all(&mut conn)
        .await?;
    conn.close().await?;
    let known = sqlx::migrate!("./migrations").iter().map(|m| m.version).collect();
    Ok((applied, known))
}
