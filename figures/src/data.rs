//! The public tables (`points`, `correlations`, `extrapolations`,
//! `timeseries`, `runs`, `shells`: what `granflux pull` writes) as the figures read
//! them. Columns are found by name; numbers are read from any numeric or
//! boolean Arrow type and cast to f64, so a table written with unsigned or
//! signed integers, or flags as integers or booleans, reads the same.

use std::collections::HashMap;

use arrow::array::{Array, AsArray, RecordBatch};
use arrow::datatypes::{DataType, Float64Type};
use bytes::Bytes;
use granflux_analysis::pipeline::{Estimator, RouteColumns};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use crate::FiguresError;

/// The tables the figures read. Add the tables of the newest sweep first:
/// a parameter point (same group and N) or a group stored by several
/// sweeps counts once, the first added.
#[derive(Debug, Default, Clone)]
pub struct Tables {
    points: Vec<RecordBatch>,
    correlations: Vec<RecordBatch>,
    extrapolations: Vec<RecordBatch>,
    timeseries: Vec<RecordBatch>,
    runs: Vec<RecordBatch>,
    shells: Vec<RecordBatch>,
}

/// The table names [`Tables::add`] accepts.
pub const TABLE_NAMES: [&str; 6] = ["points", "correlations", "extrapolations", "timeseries", "runs", "shells"];

impl Tables {
    /// No tables.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one record batch of the table `table` (one of [`TABLE_NAMES`]).
    pub fn add(&mut self, table: &str, batch: RecordBatch) -> Result<(), FiguresError> {
        let list = match table {
            "points" => &mut self.points,
            "correlations" => &mut self.correlations,
            "extrapolations" => &mut self.extrapolations,
            "timeseries" => &mut self.timeseries,
            "runs" => &mut self.runs,
            "shells" => &mut self.shells,
            other => return Err(FiguresError::UnknownTable { name: other.to_string() }),
        };
        if batch.num_rows() > 0 {
            list.push(batch);
        }
        Ok(())
    }

    /// Adds a table from Parquet bytes; which table it is comes from the
    /// file's `granflux.table` metadata. `origin` names the bytes in errors
    /// (a file name). Returns the table's name.
    pub fn add_parquet(&mut self, bytes: Bytes, origin: &str) -> Result<String, FiguresError> {
        let parquet =
            |e: &dyn std::fmt::Display| FiguresError::Parquet { origin: origin.to_string(), message: e.to_string() };
        let builder = ParquetRecordBatchReaderBuilder::try_new(bytes).map_err(|e| parquet(&e))?;
        let table = builder
            .metadata()
            .file_metadata()
            .key_value_metadata()
            .and_then(|kv| kv.iter().find(|k| k.key == "granflux.table"))
            .and_then(|k| k.value.clone())
            .ok_or_else(|| FiguresError::NotATable { origin: origin.to_string() })?;
        if !TABLE_NAMES.contains(&table.as_str()) {
            return Err(FiguresError::UnknownTable { name: table });
        }
        let version = builder
            .metadata()
            .file_metadata()
            .key_value_metadata()
            .and_then(|kv| kv.iter().find(|k| k.key == "granflux.schema_version"))
            .and_then(|k| k.value.clone());
        // Schema 3 holds the chosen route under the plain names; the figures
        // read those, so older points, shells and extrapolations are refused.
        let routed = ["points", "shells", "extrapolations"].contains(&table.as_str());
        if let Some(v) = version.filter(|v| routed && v.parse::<u32>().is_ok_and(|v| v < 3)) {
            return Err(FiguresError::OldLayout { origin: origin.to_string(), table, version: v });
        }
        for batch in builder.build().map_err(|e| parquet(&e))? {
            self.add(&table, batch.map_err(|e| parquet(&e))?)?;
        }
        Ok(table)
    }

    /// Whether no table has a row.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty() && self.extrapolations.is_empty() && self.shells.is_empty()
    }
}

/// A column read as numbers.
type Column = Vec<Option<f64>>;

/// A numeric (or boolean) column as f64, nulls and non-finite values `None`.
fn numbers(batch: &RecordBatch, table: &str, column: &str) -> Result<Vec<Option<f64>>, FiguresError> {
    let col = batch
        .column_by_name(column)
        .ok_or_else(|| FiguresError::MissingColumn { table: table.to_string(), column: column.to_string() })?;
    let wrong = || FiguresError::ColumnType {
        table: table.to_string(),
        column: column.to_string(),
        found: col.data_type().to_string(),
        expected: "a number or a boolean",
    };
    if !(col.data_type().is_numeric() || *col.data_type() == DataType::Boolean || *col.data_type() == DataType::Null) {
        return Err(wrong());
    }
    let cast = arrow::compute::cast(col, &DataType::Float64).map_err(|_| wrong())?;
    let arr = cast.as_primitive::<Float64Type>();
    Ok((0..arr.len()).map(|i| arr.is_valid(i).then(|| arr.value(i)).filter(|v| v.is_finite())).collect())
}

/// A numeric column that older tables may lack: all `None` then.
fn optional_numbers(batch: &RecordBatch, table: &str, column: &str) -> Result<Column, FiguresError> {
    if batch.schema().column_with_name(column).is_none() {
        return Ok(vec![None; batch.num_rows()]);
    }
    numbers(batch, table, column)
}

/// A text column, nulls `None`.
fn texts(batch: &RecordBatch, table: &str, column: &str) -> Result<Vec<Option<String>>, FiguresError> {
    let col = batch
        .column_by_name(column)
        .ok_or_else(|| FiguresError::MissingColumn { table: table.to_string(), column: column.to_string() })?;
    let textual = matches!(col.data_type(), DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View | DataType::Null)
        || matches!(col.data_type(), DataType::Dictionary(_, v) if matches!(**v, DataType::Utf8 | DataType::LargeUtf8));
    let wrong = || FiguresError::ColumnType {
        table: table.to_string(),
        column: column.to_string(),
        found: col.data_type().to_string(),
        expected: "text",
    };
    if !textual {
        return Err(wrong());
    }
    let cast = arrow::compute::cast(col, &DataType::Utf8).map_err(|_| wrong())?;
    let arr = cast.as_string::<i32>();
    Ok((0..arr.len()).map(|i| arr.is_valid(i).then(|| arr.value(i).to_string())).collect())
}

/// A DSMC point's method parameters.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Dsmc {
    pub(crate) f: f64,
    pub(crate) cells: usize,
    pub(crate) dt: f64,
    pub(crate) scheme: String,
}

/// One parameter point, its analysis and its finished runs.
#[derive(Debug, Clone)]
pub(crate) struct Point {
    pub(crate) id: u64,
    pub(crate) group_key: String,
    pub(crate) alpha: f64,
    pub(crate) n: usize,
    pub(crate) density: f64,
    /// `None` for MD.
    pub(crate) dsmc: Option<Dsmc>,
    pub(crate) analysed: bool,
    pub(crate) nu_tilde: Option<(f64, f64)>,
    pub(crate) nu_tilde_prime: Option<(f64, f64)>,
    pub(crate) n_over_n_critical: Option<f64>,
    /// The exponential fitted to C_perp (the paper's unweighted fit), where
    /// the table has one.
    pub(crate) fit: Option<ExpFitShown>,
    /// (lag in t*, C_perp, its error), in lag order.
    pub(crate) correlation: Vec<(f64, f64, f64)>,
    /// Each finished run's (tau, T_g).
    pub(crate) runs: Vec<(Vec<f64>, Vec<f64>)>,
}

impl Point {
    pub(crate) fn is_md(&self) -> bool {
        self.dsmc.is_none()
    }
    pub(crate) fn near_critical(&self) -> bool {
        self.n_over_n_critical.is_some_and(|r| r >= granflux_analysis::report::NEAR_CRITICAL)
    }
}

/// The exponential fitted to a point's C_perp, as a figure draws it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ExpFitShown {
    /// Decay time (t*).
    pub(crate) tau0: f64,
    /// The fitted amplitude C0 (the curve is C0 e^{-tau / tau0}).
    pub(crate) c0: f64,
    /// The window as the analysis describes it (`0.8:0.2`, `lags 1:5 t*`).
    pub(crate) window: String,
    /// First and last lag of the window (t*).
    pub(crate) lags: (f64, f64),
}

/// One group's N -> infinity fit.
#[derive(Debug, Clone, Default)]
pub(crate) struct Extrapolation {
    pub(crate) group_key: String,
    pub(crate) alpha: Option<f64>,
    /// (value at 1/N = 0, its error, slope in 1/N).
    pub(crate) nu_tilde: Option<(f64, f64, f64)>,
    pub(crate) nu_tilde_prime: Option<(f64, f64, f64)>,
    pub(crate) c_inf: Option<(f64, f64)>,
    pub(crate) max_n_over_n_critical: Option<f64>,
    /// The route the fit was made by (`weighted`, `fit`, ...), where the
    /// table names it.
    pub(crate) estimator: Option<String>,
}

/// One (point, shell) row of the `shells` table, with the numbers of the
/// route its analysis chose (the row's `estimator`).
#[derive(Debug, Clone)]
pub(crate) struct ShellRow {
    pub(crate) group_key: String,
    pub(crate) alpha: f64,
    pub(crate) n: usize,
    pub(crate) density: f64,
    pub(crate) shell: u32,
    pub(crate) k2: f64,
    /// The route's name (`weighted`, `fit`, `raw`, `integral`).
    pub(crate) route: String,
    pub(crate) c: Option<(f64, f64)>,
    pub(crate) nu_tilde: Option<(f64, f64)>,
    pub(crate) near_critical: bool,
    /// N / N_c of the row's box (0 where the table has none): the k -> 0
    /// limit's joint (N, k) forms read it.
    pub(crate) box_ratio: f64,
}

/// What the figures are drawn from, joined from the tables.
#[derive(Debug, Clone, Default)]
pub(crate) struct Data {
    pub(crate) points: Vec<Point>,
    pub(crate) extrapolations: Vec<Extrapolation>,
    pub(crate) shells: Vec<ShellRow>,
}

fn value_and_err(v: Option<f64>, e: Option<f64>) -> Option<(f64, f64)> {
    v.map(|v| (v, e.unwrap_or(0.0)))
}

impl Data {
    pub(crate) fn from_tables(t: &Tables) -> Result<Data, FiguresError> {
        let mut points: Vec<Point> = Vec::new();
        for b in &t.points {
            let tb = "points";
            let id = numbers(b, tb, "point_id")?;
            let key = texts(b, tb, "group_key")?;
            let engine = texts(b, tb, "engine")?;
            let (alpha, n, density) = (numbers(b, tb, "alpha")?, numbers(b, tb, "n")?, numbers(b, tb, "density")?);
            let (f, cells, dt) = (numbers(b, tb, "f")?, numbers(b, tb, "cells")?, numbers(b, tb, "dt")?);
            let scheme = texts(b, tb, "collisions_scheme")?;
            let n_runs = numbers(b, tb, "n_runs")?;
            let (nu, nu_e) = (numbers(b, tb, "nu_tilde")?, numbers(b, tb, "nu_tilde_err")?);
            let (nup, nup_e) = (numbers(b, tb, "nu_tilde_prime")?, numbers(b, tb, "nu_tilde_prime_err")?);
            let ratio = numbers(b, tb, "n_over_n_critical")?;
            let (tau0, c0_fit) = (optional_numbers(b, tb, "tau0")?, optional_numbers(b, tb, "c0_fit")?);
            let (first_lag, last_lag) =
                (optional_numbers(b, tb, "fit_first_lag_tau")?, optional_numbers(b, tb, "fit_last_lag_tau")?);
            let window = if b.schema().column_with_name("fit_window").is_some() {
                texts(b, tb, "fit_window")?
            } else {
                vec![None; b.num_rows()]
            };
            for r in 0..b.num_rows() {
                let (Some(id), Some(group_key), Some(alpha), Some(n)) = (id[r], key[r].clone(), alpha[r], n[r]) else {
                    continue;
                };
                let n = n as usize;
                // A point stored by an earlier (newer) sweep wins.
                if points.iter().any(|q| q.group_key == group_key && q.n == n) {
                    continue;
                }
                let dsmc = match engine[r].as_deref() {
                    Some("md") => None,
                    _ => Some(Dsmc {
                        f: f[r].unwrap_or(f64::NAN),
                        cells: cells[r].unwrap_or(0.0) as usize,
                        dt: dt[r].unwrap_or(f64::NAN),
                        scheme: scheme[r].clone().unwrap_or_default(),
                    }),
                };
                points.push(Point {
                    id: id as u64,
                    group_key,
                    alpha,
                    n,
                    density: density[r].unwrap_or(f64::NAN),
                    dsmc,
                    analysed: n_runs[r].is_some() || nu[r].is_some(),
                    nu_tilde: value_and_err(nu[r], nu_e[r]),
                    nu_tilde_prime: value_and_err(nup[r], nup_e[r]),
                    n_over_n_critical: ratio[r],
                    fit: match (tau0[r], c0_fit[r], first_lag[r], last_lag[r]) {
                        (Some(tau0), Some(c0), Some(a), Some(b)) if tau0 > 0.0 && c0 > 0.0 => {
                            Some(ExpFitShown { tau0, c0, window: window[r].clone().unwrap_or_default(), lags: (a, b) })
                        }
                        _ => None,
                    },
                    correlation: Vec::new(),
                    runs: Vec::new(),
                });
            }
        }
        let index: HashMap<u64, usize> = points.iter().enumerate().map(|(k, p)| (p.id, k)).collect();
        for b in &t.correlations {
            let tb = "correlations";
            let id = numbers(b, tb, "point_id")?;
            let (lag, c, ce) = (numbers(b, tb, "lag_tau")?, numbers(b, tb, "c")?, numbers(b, tb, "c_err")?);
            for r in 0..b.num_rows() {
                if let Some(&k) = id[r].and_then(|id| index.get(&(id as u64))) {
                    let nan = f64::NAN;
                    points[k].correlation.push((lag[r].unwrap_or(nan), c[r].unwrap_or(nan), ce[r].unwrap_or(0.0)));
                }
            }
        }
        // Runs that finished; without a `runs` table, every stored series.
        let mut done: Option<Vec<u64>> = None;
        for b in &t.runs {
            let (job, state) = (numbers(b, "runs", "job_id")?, texts(b, "runs", "state")?);
            let list = done.get_or_insert_with(Vec::new);
            for r in 0..b.num_rows() {
                if let (Some(j), Some("done")) = (job[r], state[r].as_deref()) {
                    list.push(j as u64);
                }
            }
        }
        let mut series: Vec<(u64, usize, Vec<f64>, Vec<f64>)> = Vec::new();
        let mut by_job: HashMap<u64, usize> = HashMap::new();
        for b in &t.timeseries {
            let tb = "timeseries";
            let (job, id) = (numbers(b, tb, "job_id")?, numbers(b, tb, "point_id")?);
            let (tau, temp) = (numbers(b, tb, "tau")?, numbers(b, tb, "temperature")?);
            for r in 0..b.num_rows() {
                let (Some(j), Some(&k)) = (job[r].map(|j| j as u64), id[r].and_then(|id| index.get(&(id as u64))))
                else {
                    continue;
                };
                if done.as_ref().is_some_and(|d| !d.contains(&j)) {
                    continue;
                }
                let s = *by_job.entry(j).or_insert_with(|| {
                    series.push((j, k, Vec::new(), Vec::new()));
                    series.len() - 1
                });
                series[s].2.push(tau[r].unwrap_or(f64::NAN));
                series[s].3.push(temp[r].unwrap_or(f64::NAN));
            }
        }
        for (_, k, tau, temp) in series {
            points[k].runs.push((tau, temp));
        }
        let mut extrapolations: Vec<Extrapolation> = Vec::new();
        for b in &t.extrapolations {
            let tb = "extrapolations";
            let key = texts(b, tb, "group_key")?;
            let col = |c: &str| numbers(b, tb, c);
            let alpha = col("alpha")?;
            let fit = |v: &str| -> Result<_, FiguresError> {
                Ok((col(&format!("{v}_inf"))?, col(&format!("{v}_inf_err"))?, col(&format!("{v}_slope"))?))
            };
            let (nu, nup) = (fit("nu_tilde")?, fit("nu_tilde_prime")?);
            let (c, ce, near) = (col("c_inf")?, col("c_inf_err")?, col("max_n_over_n_critical")?);
            let estimator = if b.schema().column_with_name("estimator").is_some() {
                texts(b, tb, "estimator")?
            } else {
                vec![None; b.num_rows()]
            };
            let triple = |(v, e, s): &(Column, Column, Column), r: usize| match (v[r], s[r]) {
                (Some(v), Some(s)) => Some((v, e[r].unwrap_or(0.0), s)),
                _ => None,
            };
            for r in 0..b.num_rows() {
                let Some(group_key) = key[r].clone() else { continue };
                if extrapolations.iter().any(|e| e.group_key == group_key) {
                    continue;
                }
                extrapolations.push(Extrapolation {
                    group_key,
                    alpha: alpha[r],
                    nu_tilde: triple(&nu, r),
                    nu_tilde_prime: triple(&nup, r),
                    c_inf: value_and_err(c[r], ce[r]),
                    max_n_over_n_critical: near[r],
                    estimator: estimator[r].clone().filter(|e| !e.is_empty()),
                });
            }
        }
        let shells = shell_rows(&t.shells)?;
        Ok(Data { points, extrapolations, shells })
    }
}

/// The `shells` rows with a value and an error of c or nu~ by their route;
/// a (group, N, shell) stored by several sweeps counts once, the first.
fn shell_rows(batches: &[RecordBatch]) -> Result<Vec<ShellRow>, FiguresError> {
    let mut out: Vec<ShellRow> = Vec::new();
    for b in batches {
        let tb = "shells";
        let key = texts(b, tb, "group_key")?;
        let (alpha, n, density) = (numbers(b, tb, "alpha")?, numbers(b, tb, "n")?, numbers(b, tb, "density")?);
        let (shell, k2) = (numbers(b, tb, "shell")?, numbers(b, tb, "k_tilde_sq")?);
        let estimator = texts(b, tb, "estimator")?;
        let near = numbers(b, tb, "near_critical")?;
        let boxes = if b.schema().column_with_name("n_over_n_critical").is_some() {
            numbers(b, tb, "n_over_n_critical")?
        } else {
            vec![None; b.num_rows()]
        };
        // The plain columns hold the route of the row's `estimator`.
        let plain = RouteColumns::CHOSEN;
        let cols = [
            numbers(b, tb, plain.c)?,
            numbers(b, tb, &format!("{}_err", plain.c))?,
            numbers(b, tb, plain.nu_tilde)?,
            numbers(b, tb, &format!("{}_err", plain.nu_tilde))?,
        ];
        for r in 0..b.num_rows() {
            let (Some(group_key), Some(alpha), Some(n), Some(shell), Some(k2)) =
                (key[r].clone(), alpha[r], n[r], shell[r], k2[r])
            else {
                continue;
            };
            // A row without an analysis has no estimator; "" is the paper's (older records).
            let Some(name) = estimator[r].as_deref() else { continue };
            let Some(route) = Estimator::parse(if name.is_empty() { "paper" } else { name }) else { continue };
            let with_err = |v: &Column, e: &Column| match (v[r], e[r]) {
                (Some(v), Some(e)) if e > 0.0 => Some((v, e)),
                _ => None,
            };
            let row = ShellRow {
                group_key,
                alpha,
                n: n as usize,
                density: density[r].unwrap_or(f64::NAN),
                shell: shell as u32,
                k2,
                route: route.name().to_string(),
                c: with_err(&cols[0], &cols[1]),
                nu_tilde: with_err(&cols[2], &cols[3]),
                near_critical: near[r].is_some_and(|x| x != 0.0),
                box_ratio: boxes[r].filter(|x| x.is_finite()).unwrap_or(0.0),
            };
            if row.c.is_none() && row.nu_tilde.is_none() {
                continue;
            }
            if out.iter().any(|q| q.group_key == row.group_key && q.n == row.n && q.shell == row.shell) {
                continue;
            }
            out.push(row);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use arrow::array::{ArrayRef, BooleanArray, Float64Array, Int64Array, StringArray, UInt64Array};

    use super::*;

    fn batch(cols: Vec<(&str, ArrayRef)>) -> RecordBatch {
        RecordBatch::try_from_iter(cols).unwrap()
    }

    /// `n` as uint64 in one batch and int64 in another, a flag as a
    /// boolean: all read as numbers; a text where a number belongs is
    /// refused naming the table, the column and the type found.
    #[test]
    fn numbers_read_from_any_integer_or_boolean_type() {
        let u = batch(vec![("n", Arc::new(UInt64Array::from(vec![Some(200), None])) as ArrayRef)]);
        let i = batch(vec![("n", Arc::new(Int64Array::from(vec![300, -1])) as ArrayRef)]);
        let b = batch(vec![("n", Arc::new(BooleanArray::from(vec![true, false])) as ArrayRef)]);
        assert_eq!(numbers(&u, "points", "n").unwrap(), vec![Some(200.0), None]);
        assert_eq!(numbers(&i, "points", "n").unwrap(), vec![Some(300.0), Some(-1.0)]);
        assert_eq!(numbers(&b, "points", "n").unwrap(), vec![Some(1.0), Some(0.0)]);
        let s = batch(vec![("n", Arc::new(StringArray::from(vec!["200"])) as ArrayRef)]);
        let err = numbers(&s, "points", "n").unwrap_err().to_string();
        assert!(err.contains("points") && err.contains("\"n\"") && err.contains("Utf8"), "{err}");
        let err = numbers(&u, "points", "alpha").unwrap_err().to_string();
        assert!(err.contains("no column \"alpha\""), "{err}");
        let f = batch(vec![("x", Arc::new(Float64Array::from(vec![f64::NAN, 1.5])) as ArrayRef)]);
        assert_eq!(numbers(&f, "t", "x").unwrap(), vec![None, Some(1.5)]);
    }
}
