//! Reading and writing Parquet tables as named float and string columns (units in each field's
//! metadata under `unit`, as `silo run` writes them).

use crate::{AnalysisError, Result};
use arrow_array::{Array, ArrayRef, Float64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// A table read into memory: column name → values.
#[derive(Debug, Default, Clone)]
pub struct Frame {
    /// Numeric columns (integers widened to f64), nulls as NaN.
    pub num: HashMap<String, Vec<f64>>,
    /// String columns.
    pub text: HashMap<String, Vec<String>>,
    /// Rows.
    pub rows: usize,
}

impl Frame {
    /// A numeric column, or an error naming the file and the column.
    pub fn f(&self, name: &str, path: &Path) -> Result<&[f64]> {
        self.num
            .get(name)
            .map(|v| v.as_slice())
            .ok_or_else(|| AnalysisError::File {
                path: path.display().to_string(),
                message: format!(
                    "has no column `{name}` (written by an older silo, or not a silo table?)"
                ),
            })
    }
    /// A string column, or an error.
    pub fn s(&self, name: &str, path: &Path) -> Result<&[String]> {
        self.text
            .get(name)
            .map(|v| v.as_slice())
            .ok_or_else(|| AnalysisError::File {
                path: path.display().to_string(),
                message: format!("has no column `{name}`"),
            })
    }
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> AnalysisError {
    AnalysisError::File {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Reads a Parquet file into a [`Frame`].
pub fn read(path: &Path) -> Result<Frame> {
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let file = std::fs::File::open(path).map_err(|e| file_err(path, e))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| file_err(path, format!("not a readable Parquet file: {e}")))?
        .build()
        .map_err(|e| file_err(path, e))?;
    let mut out = Frame::default();
    for batch in reader {
        let batch = batch.map_err(|e| file_err(path, e))?;
        out.rows += batch.num_rows();
        for (field, col) in batch.schema().fields().iter().zip(batch.columns()) {
            let name = field.name().clone();
            let as_f64 = arrow_cast(col);
            match as_f64 {
                Some(v) => out.num.entry(name).or_default().extend(v),
                None => {
                    if let Some(s) = col.as_any().downcast_ref::<StringArray>() {
                        out.text
                            .entry(name)
                            .or_default()
                            .extend((0..s.len()).map(|i| s.value(i).to_string()));
                    }
                }
            }
        }
    }
    Ok(out)
}

fn arrow_cast(col: &ArrayRef) -> Option<Vec<f64>> {
    use arrow_array::{Int64Array, UInt32Array, UInt64Array};
    let a = col.as_any();
    let get = |_i: usize, null: bool, v: f64| if null { f64::NAN } else { v };
    if let Some(x) = a.downcast_ref::<Float64Array>() {
        return Some(
            (0..x.len())
                .map(|i| get(i, x.is_null(i), x.value(i)))
                .collect(),
        );
    }
    if let Some(x) = a.downcast_ref::<UInt64Array>() {
        return Some(
            (0..x.len())
                .map(|i| get(i, x.is_null(i), x.value(i) as f64))
                .collect(),
        );
    }
    if let Some(x) = a.downcast_ref::<UInt32Array>() {
        return Some(
            (0..x.len())
                .map(|i| get(i, x.is_null(i), x.value(i) as f64))
                .collect(),
        );
    }
    if let Some(x) = a.downcast_ref::<Int64Array>() {
        return Some(
            (0..x.len())
                .map(|i| get(i, x.is_null(i), x.value(i) as f64))
                .collect(),
        );
    }
    None
}

/// A column to write.
pub enum Column {
    /// Floats with a unit ("" for none).
    F64(&'static str, &'static str, Vec<f64>),
    /// Strings.
    Str(&'static str, Vec<String>),
}

/// Writes columns as a Parquet file, atomically (units in the field metadata).
pub fn write(path: &Path, cols: Vec<Column>) -> Result<()> {
    use parquet::arrow::ArrowWriter;
    let mut fields = Vec::new();
    let mut arrays: Vec<ArrayRef> = Vec::new();
    for c in cols {
        match c {
            Column::F64(n, u, v) => {
                let mut f = Field::new(n, DataType::Float64, true);
                if !u.is_empty() {
                    f = f.with_metadata(HashMap::from([("unit".to_string(), u.to_string())]));
                }
                fields.push(f);
                let v: Vec<Option<f64>> =
                    v.into_iter().map(|x| x.is_finite().then_some(x)).collect();
                arrays.push(Arc::new(Float64Array::from(v)));
            }
            Column::Str(n, v) => {
                fields.push(Field::new(n, DataType::Utf8, false));
                arrays.push(Arc::new(StringArray::from(v)));
            }
        }
    }
    let batch = RecordBatch::try_new(Arc::new(Schema::new(fields)), arrays)
        .map_err(|e| file_err(path, e))?;
    let mut buf = Vec::new();
    {
        let mut w =
            ArrowWriter::try_new(&mut buf, batch.schema(), None).map_err(|e| file_err(path, e))?;
        w.write(&batch).map_err(|e| file_err(path, e))?;
        w.close().map_err(|e| file_err(path, e))?;
    }
    silo_io::write_atomic(path, &buf).map_err(|e| file_err(path, e))
}
