//! A pulled table (Parquet bytes from `PullTable`) decoded with arrow into
//! rows of cells, addressed by column name.

use std::collections::HashMap;

use arrow::array::{
    Array, BooleanArray, Float32Array, Float64Array, Int32Array, Int64Array, LargeStringArray, StringArray, UInt8Array,
    UInt32Array, UInt64Array,
};
use arrow::datatypes::DataType;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::{Map, Value, json};

use crate::DashboardError;

/// One value of a table.
#[derive(Debug, Clone, PartialEq)]
pub enum Cell {
    /// Every numeric column (integers widened to f64, booleans as 0 or 1).
    Num(f64),
    /// A text column.
    Text(String),
    /// A null (a field that does not apply), or a column type not shown.
    Null,
}

/// The rows of one table.
#[derive(Debug, Clone, Default)]
pub struct Table {
    index: HashMap<String, usize>,
    columns: Vec<String>,
    rows: Vec<Vec<Cell>>,
}

impl Table {
    /// Decodes Parquet bytes; `name` is for errors only.
    pub fn from_parquet(name: &str, bytes: Vec<u8>) -> Result<Table, DashboardError> {
        let err = |e: &dyn std::fmt::Display| DashboardError::Table { table: name.into(), message: e.to_string() };
        let reader = ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::from(bytes))
            .map_err(|e| err(&e))?
            .build()
            .map_err(|e| err(&e))?;
        let mut table = Table::default();
        for batch in reader {
            let batch = batch.map_err(|e| err(&e))?;
            if table.columns.is_empty() {
                table.columns = batch.schema().fields().iter().map(|f| f.name().clone()).collect();
                table.index = table.columns.iter().enumerate().map(|(i, c)| (c.clone(), i)).collect();
            }
            for r in 0..batch.num_rows() {
                table.rows.push(batch.columns().iter().map(|col| cell(col.as_ref(), r)).collect());
            }
        }
        Ok(table)
    }

    /// A table of `columns` holding `rows` (for tests of the pages).
    #[cfg(test)]
    pub(crate) fn from_cells(columns: &[&str], rows: Vec<Vec<Cell>>) -> Table {
        let columns: Vec<String> = columns.iter().map(|c| c.to_string()).collect();
        let index = columns.iter().enumerate().map(|(i, c)| (c.clone(), i)).collect();
        Table { index, columns, rows }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// True without rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The cell of `row` in `column` (Null when either is absent).
    pub fn get(&self, row: usize, column: &str) -> &Cell {
        self.index.get(column).and_then(|&c| self.rows.get(row).and_then(|r| r.get(c))).unwrap_or(&Cell::Null)
    }

    /// A finite number, or None.
    pub fn num(&self, row: usize, column: &str) -> Option<f64> {
        match self.get(row, column) {
            Cell::Num(x) if x.is_finite() => Some(*x),
            _ => None,
        }
    }

    /// A text cell, or None.
    pub fn text(&self, row: usize, column: &str) -> Option<&str> {
        match self.get(row, column) {
            Cell::Text(s) => Some(s),
            _ => None,
        }
    }

    /// The rows as JSON objects (non-finite numbers as null).
    pub fn to_json(&self) -> Value {
        let rows = self.rows.iter().map(|row| {
            let obj: Map<String, Value> = self
                .columns
                .iter()
                .zip(row)
                .map(|(c, v)| {
                    let v = match v {
                        Cell::Num(x) if x.is_finite() => json!(x),
                        Cell::Text(s) => json!(s),
                        _ => Value::Null,
                    };
                    (c.clone(), v)
                })
                .collect();
            Value::Object(obj)
        });
        Value::Array(rows.collect())
    }
}

fn cell(col: &dyn Array, r: usize) -> Cell {
    if col.is_null(r) {
        return Cell::Null;
    }
    macro_rules! num {
        ($t:ty) => {
            col.as_any().downcast_ref::<$t>().map_or(Cell::Null, |a| Cell::Num(a.value(r) as f64))
        };
    }
    match col.data_type() {
        DataType::Float64 => num!(Float64Array),
        DataType::Float32 => num!(Float32Array),
        DataType::UInt64 => num!(UInt64Array),
        DataType::UInt32 => num!(UInt32Array),
        DataType::UInt8 => num!(UInt8Array),
        DataType::Int64 => num!(Int64Array),
        DataType::Int32 => num!(Int32Array),
        DataType::Boolean => col
            .as_any()
            .downcast_ref::<BooleanArray>()
            .map_or(Cell::Null, |a| Cell::Num(if a.value(r) { 1.0 } else { 0.0 })),
        DataType::Utf8 => {
            col.as_any().downcast_ref::<StringArray>().map_or(Cell::Null, |a| Cell::Text(a.value(r).to_string()))
        }
        DataType::LargeUtf8 => {
            col.as_any().downcast_ref::<LargeStringArray>().map_or(Cell::Null, |a| Cell::Text(a.value(r).to_string()))
        }
        _ => Cell::Null,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow::array::RecordBatch;
    use arrow::datatypes::{Field, Schema};
    use std::sync::Arc;

    fn parquet(batch: &RecordBatch) -> Vec<u8> {
        let mut out = Vec::new();
        let mut w = parquet::arrow::ArrowWriter::try_new(&mut out, batch.schema(), None).unwrap();
        w.write(batch).unwrap();
        w.close().unwrap();
        out
    }

    #[test]
    fn decodes_numbers_text_and_nulls_by_column_name() {
        let schema = Arc::new(Schema::new(vec![
            Field::new("n", DataType::UInt64, false),
            Field::new("nu_tilde", DataType::Float64, true),
            Field::new("engine", DataType::Utf8, false),
        ]));
        let batch = RecordBatch::try_new(
            schema,
            vec![
                Arc::new(UInt64Array::from(vec![500, 1000])),
                Arc::new(Float64Array::from(vec![Some(0.25), None])),
                Arc::new(StringArray::from(vec!["md", "dsmc"])),
            ],
        )
        .unwrap();
        let t = Table::from_parquet("points", parquet(&batch)).unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(t.num(1, "n"), Some(1000.0));
        assert_eq!(t.num(0, "nu_tilde"), Some(0.25));
        assert_eq!(t.num(1, "nu_tilde"), None);
        assert_eq!(t.text(1, "engine"), Some("dsmc"));
        assert_eq!(t.get(0, "no_such_column"), &Cell::Null);
        assert_eq!(t.to_json()[1]["nu_tilde"], Value::Null);
        assert_eq!(t.to_json()[0]["engine"], json!("md"));
    }

    #[test]
    fn bad_bytes_name_the_table() {
        let e = Table::from_parquet("runs", b"not parquet".to_vec()).unwrap_err().to_string();
        assert!(e.starts_with("table runs: "), "{e}");
    }
}
