//! A typed table builder with named columns: every row gives each column exactly one value of
//! the column's type, by name, or the row is refused with an error naming the column — never
//! a value dropped or a column shifted. Units go into each field's Parquet metadata under the
//! key `unit`.

use crate::OutputError;
use arrow_array::{
    ArrayRef, Float64Array, Int64Array, RecordBatch, StringArray, UInt32Array, UInt64Array,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use std::collections::HashMap;
use std::sync::Arc;

/// The type of a column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// 64-bit float, never null.
    F64,
    /// 64-bit float or null (a quantity that was not measured).
    OptF64,
    /// Unsigned 64-bit integer.
    U64,
    /// Unsigned 32-bit integer.
    U32,
    /// Signed 64-bit integer or null.
    OptI64,
    /// UTF-8 text.
    Str,
}

/// One value of a row.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// For [`Kind::F64`] (or [`Kind::OptF64`]).
    F64(f64),
    /// For [`Kind::OptF64`].
    OptF64(Option<f64>),
    /// For [`Kind::U64`].
    U64(u64),
    /// For [`Kind::U32`].
    U32(u32),
    /// For [`Kind::OptI64`].
    OptI64(Option<i64>),
    /// For [`Kind::Str`].
    Str(String),
}

impl Value {
    fn kind(&self) -> Kind {
        match self {
            Value::F64(_) => Kind::F64,
            Value::OptF64(_) => Kind::OptF64,
            Value::U64(_) => Kind::U64,
            Value::U32(_) => Kind::U32,
            Value::OptI64(_) => Kind::OptI64,
            Value::Str(_) => Kind::Str,
        }
    }
}

impl From<f64> for Value {
    fn from(v: f64) -> Value {
        Value::F64(v)
    }
}
impl From<Option<f64>> for Value {
    fn from(v: Option<f64>) -> Value {
        Value::OptF64(v)
    }
}
impl From<u64> for Value {
    fn from(v: u64) -> Value {
        Value::U64(v)
    }
}
impl From<u32> for Value {
    fn from(v: u32) -> Value {
        Value::U32(v)
    }
}
impl From<&str> for Value {
    fn from(v: &str) -> Value {
        Value::Str(v.to_string())
    }
}

/// A column's values (serialised as is in checkpoints: keep the variants' names).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) enum Col {
    F64(Vec<f64>),
    U64(Vec<u64>),
    U32(Vec<u32>),
    Str(Vec<String>),
    OptF64(Vec<Option<f64>>),
    OptI64(Vec<Option<i64>>),
}

impl Col {
    fn new(kind: Kind) -> Col {
        match kind {
            Kind::F64 => Col::F64(Vec::new()),
            Kind::OptF64 => Col::OptF64(Vec::new()),
            Kind::U64 => Col::U64(Vec::new()),
            Kind::U32 => Col::U32(Vec::new()),
            Kind::OptI64 => Col::OptI64(Vec::new()),
            Kind::Str => Col::Str(Vec::new()),
        }
    }
    fn kind(&self) -> Kind {
        match self {
            Col::F64(_) => Kind::F64,
            Col::OptF64(_) => Kind::OptF64,
            Col::U64(_) => Kind::U64,
            Col::U32(_) => Kind::U32,
            Col::OptI64(_) => Kind::OptI64,
            Col::Str(_) => Kind::Str,
        }
    }
    #[cfg(feature = "engine")]
    fn len(&self) -> usize {
        match self {
            Col::F64(v) => v.len(),
            Col::OptF64(v) => v.len(),
            Col::U64(v) => v.len(),
            Col::U32(v) => v.len(),
            Col::OptI64(v) => v.len(),
            Col::Str(v) => v.len(),
        }
    }
    /// Whether `v` may be stored here (a plain float also goes into a nullable float column).
    fn accepts(&self, v: &Value) -> bool {
        v.kind() == self.kind() || matches!((self, v), (Col::OptF64(_), Value::F64(_)))
    }
    fn push(&mut self, v: Value) {
        match (self, v) {
            (Col::F64(c), Value::F64(x)) => c.push(x),
            (Col::OptF64(c), Value::F64(x)) => c.push(Some(x)),
            (Col::OptF64(c), Value::OptF64(x)) => c.push(x),
            (Col::U64(c), Value::U64(x)) => c.push(x),
            (Col::U32(c), Value::U32(x)) => c.push(x),
            (Col::OptI64(c), Value::OptI64(x)) => c.push(x),
            (Col::Str(c), Value::Str(x)) => c.push(x),
            _ => unreachable!("checked by accepts"),
        }
    }
    fn array(&self) -> (DataType, bool, ArrayRef) {
        match self {
            Col::F64(v) => (
                DataType::Float64,
                false,
                Arc::new(Float64Array::from(v.clone())),
            ),
            Col::OptF64(v) => (
                DataType::Float64,
                true,
                Arc::new(Float64Array::from(v.clone())),
            ),
            Col::U64(v) => (
                DataType::UInt64,
                false,
                Arc::new(UInt64Array::from(v.clone())),
            ),
            Col::U32(v) => (
                DataType::UInt32,
                false,
                Arc::new(UInt32Array::from(v.clone())),
            ),
            Col::OptI64(v) => (DataType::Int64, true, Arc::new(Int64Array::from(v.clone()))),
            Col::Str(v) => (
                DataType::Utf8,
                false,
                Arc::new(StringArray::from(v.clone())),
            ),
        }
    }
}

/// A column written with the same value on every row (a sweep coordinate of the point that
/// wrote the table).
#[derive(Debug, Clone, PartialEq)]
pub struct Constant {
    /// Column name.
    pub name: String,
    /// CGS unit ("" for none).
    pub unit: String,
    /// The value ([`Value::F64`], [`Value::U64`], [`Value::OptI64`] or [`Value::Str`]).
    pub value: Value,
}

/// A table: named, typed columns with units, appended row by row.
#[derive(Debug, Clone)]
pub struct Table {
    name: String,
    cols: Vec<(String, String, Col)>,
    rows: usize,
    constants: Vec<Constant>,
}

impl Table {
    /// An empty table with columns `(name, unit, kind)`, in that order.
    pub fn new(name: &str, spec: &[(&str, &str, Kind)]) -> Table {
        Table {
            name: name.to_string(),
            cols: spec
                .iter()
                .map(|&(n, u, k)| (n.to_string(), u.to_string(), Col::new(k)))
                .collect(),
            rows: 0,
            constants: Vec::new(),
        }
    }

    /// Adds columns holding one value on every row, after the others. A constant whose name
    /// is already a column's is written as `axis_<name>`.
    pub fn with_constants(mut self, constants: &[Constant]) -> Table {
        for c in constants {
            let mut c = c.clone();
            if self.cols.iter().any(|(n, _, _)| *n == c.name) {
                c.name = format!("axis_{}", c.name);
            }
            self.constants.push(c);
        }
        self
    }

    /// The table's name (its file is `<name>.parquet`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Rows so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Column names, constants included, in file order.
    pub fn column_names(&self) -> Vec<String> {
        self.cols
            .iter()
            .map(|(n, _, _)| n.clone())
            .chain(self.constants.iter().map(|c| c.name.clone()))
            .collect()
    }

    fn row_err(&self, column: &str, problem: impl Into<String>) -> OutputError {
        OutputError::Row {
            table: self.name.clone(),
            column: column.to_string(),
            problem: problem.into(),
        }
    }

    /// Appends one row: every column exactly once, by name, with a value of its type. A row
    /// that does not fit is refused whole (the table is unchanged).
    pub fn push(&mut self, row: Vec<(&str, Value)>) -> Result<(), OutputError> {
        for (k, (name, _)) in row.iter().enumerate() {
            if row[..k].iter().any(|(n, _)| n == name) {
                return Err(self.row_err(name, "given twice in one row"));
            }
            match self.cols.iter().find(|(n, _, _)| n == name) {
                None => return Err(self.row_err(name, "no such column")),
                Some((_, _, c)) if !c.accepts(&row[k].1) => {
                    return Err(self.row_err(
                        name,
                        format!("a {:?} value for a {:?} column", row[k].1.kind(), c.kind()),
                    ));
                }
                Some(_) => {}
            }
        }
        if let Some((n, _, _)) = self
            .cols
            .iter()
            .find(|(n, _, _)| !row.iter().any(|(m, _)| m == n))
        {
            return Err(self.row_err(n, "missing from the row"));
        }
        for (name, v) in row {
            let col = self
                .cols
                .iter_mut()
                .find(|(n, _, _)| n == name)
                .map(|(_, _, c)| c);
            if let Some(c) = col {
                c.push(v);
            }
        }
        self.rows += 1;
        Ok(())
    }

    /// The columns' data, for a checkpoint.
    #[cfg(feature = "engine")]
    pub(crate) fn data(&self) -> Vec<Col> {
        self.cols.iter().map(|(_, _, c)| c.clone()).collect()
    }

    /// Restores [`Table::data`]: the same columns, types and lengths, or an error.
    #[cfg(feature = "engine")]
    pub(crate) fn restore(&mut self, data: Vec<Col>) -> Result<(), OutputError> {
        let bad = |m: String| OutputError::State(format!("table {}: {m}", self.name));
        if data.len() != self.cols.len() {
            return Err(bad(format!(
                "{} columns, expected {}",
                data.len(),
                self.cols.len()
            )));
        }
        let rows = data.first().map_or(0, Col::len);
        for ((n, _, c), d) in self.cols.iter().zip(&data) {
            if d.kind() != c.kind() || d.len() != rows {
                return Err(bad(format!("column `{n}` has the wrong type or length")));
            }
        }
        for ((_, _, c), d) in self.cols.iter_mut().zip(data) {
            *c = d;
        }
        self.rows = rows;
        Ok(())
    }

    /// The table as an Arrow record batch.
    pub fn batch(&self) -> Result<RecordBatch, OutputError> {
        let unit = |f: Field, u: &str| {
            if u.is_empty() {
                f
            } else {
                f.with_metadata(HashMap::from([("unit".to_string(), u.to_string())]))
            }
        };
        let mut fields = Vec::new();
        let mut arrays: Vec<ArrayRef> = Vec::new();
        for (n, u, c) in &self.cols {
            let (t, nullable, a) = c.array();
            fields.push(unit(Field::new(n, t, nullable), u));
            arrays.push(a);
        }
        for c in &self.constants {
            let (t, a): (DataType, ArrayRef) = match &c.value {
                Value::OptI64(v) => (
                    DataType::Int64,
                    Arc::new(Int64Array::from(vec![*v; self.rows])),
                ),
                Value::U64(v) => (
                    DataType::UInt64,
                    Arc::new(UInt64Array::from(vec![*v; self.rows])),
                ),
                Value::F64(v) => (
                    DataType::Float64,
                    Arc::new(Float64Array::from(vec![*v; self.rows])),
                ),
                Value::Str(v) => (
                    DataType::Utf8,
                    Arc::new(StringArray::from(vec![v.as_str(); self.rows])),
                ),
                other => {
                    return Err(self.row_err(&c.name, format!("a constant cannot be {other:?}")));
                }
            };
            fields.push(unit(Field::new(&c.name, t, true), &c.unit));
            arrays.push(a);
        }
        RecordBatch::try_new(Arc::new(Schema::new(fields)), arrays).map_err(|e| {
            OutputError::Encode {
                table: self.name.clone(),
                message: e.to_string(),
            }
        })
    }

    /// The table encoded as a Parquet file (zstd).
    pub fn to_parquet(&self) -> Result<Vec<u8>, OutputError> {
        let enc = |e: parquet::errors::ParquetError| OutputError::Encode {
            table: self.name.clone(),
            message: e.to_string(),
        };
        let batch = self.batch()?;
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::default()))
            .build();
        let mut buf = Vec::new();
        let mut w = ArrowWriter::try_new(&mut buf, batch.schema(), Some(props)).map_err(enc)?;
        w.write(&batch).map_err(enc)?;
        w.close().map_err(enc)?;
        Ok(buf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::Array;

    fn table() -> Table {
        Table::new(
            "t",
            &[
                ("step", "", Kind::U64),
                ("time", "s", Kind::F64),
                ("stage", "", Kind::Str),
                ("stress", "dyn/cm", Kind::OptF64),
            ],
        )
    }

    #[test]
    fn rows_go_by_name_in_any_order() {
        let mut t = table();
        t.push(vec![
            ("stage", "fill".into()),
            ("stress", None.into()),
            ("time", 0.5.into()),
            ("step", 7u64.into()),
        ])
        .unwrap();
        t.push(vec![
            ("step", 8u64.into()),
            ("time", 0.6.into()),
            ("stage", "fill".into()),
            ("stress", 2.5.into()),
        ])
        .unwrap();
        let b = t.batch().unwrap();
        assert_eq!(b.num_rows(), 2);
        let time = b.column(1).as_any().downcast_ref::<Float64Array>().unwrap();
        assert_eq!(time.values(), &[0.5, 0.6]);
        let stress = b.column(3).as_any().downcast_ref::<Float64Array>().unwrap();
        assert!(stress.is_null(0) && stress.value(1) == 2.5);
        assert_eq!(
            b.schema()
                .field(1)
                .metadata()
                .get("unit")
                .map(String::as_str),
            Some("s")
        );
        assert!(b.schema().field(0).metadata().is_empty());
    }

    #[test]
    fn a_row_that_does_not_fit_is_refused_whole() {
        let mut t = table();
        let ok = |t: &mut Table| {
            t.push(vec![
                ("step", 1u64.into()),
                ("time", 0.0.into()),
                ("stage", "a".into()),
                ("stress", 1.0.into()),
            ])
        };
        ok(&mut t).unwrap();
        type Case<'a> = (Vec<(&'a str, Value)>, &'a str, &'a str);
        let cases: Vec<Case> = vec![
            (
                vec![
                    ("step", 1.0.into()),
                    ("time", 0.0.into()),
                    ("stage", "a".into()),
                    ("stress", 1.0.into()),
                ],
                "step",
                "F64 value for a U64",
            ),
            (
                vec![
                    ("step", 1u64.into()),
                    ("stage", "a".into()),
                    ("stress", 1.0.into()),
                ],
                "time",
                "missing",
            ),
            (
                vec![
                    ("step", 1u64.into()),
                    ("time", 0.0.into()),
                    ("stage", "a".into()),
                    ("stress", 1.0.into()),
                    ("extra", 1.0.into()),
                ],
                "extra",
                "no such column",
            ),
            (
                vec![
                    ("step", 1u64.into()),
                    ("step", 2u64.into()),
                    ("time", 0.0.into()),
                    ("stage", "a".into()),
                    ("stress", 1.0.into()),
                ],
                "step",
                "twice",
            ),
        ];
        for (row, col, what) in cases {
            match t.push(row) {
                Err(OutputError::Row {
                    column, problem, ..
                }) => {
                    assert_eq!(column, col);
                    assert!(problem.contains(what), "{problem}");
                }
                other => panic!("expected a row error for {col}, got {other:?}"),
            }
        }
        assert_eq!(t.rows(), 1);
        let b = t.batch().unwrap();
        assert!(b.columns().iter().all(|c| c.len() == 1), "no ragged column");
    }

    #[test]
    fn constants_repeat_and_are_renamed_on_a_clash() {
        let mut t = table().with_constants(&[
            Constant {
                name: "seed".into(),
                unit: String::new(),
                value: Value::OptI64(Some(3)),
            },
            Constant {
                name: "time".into(),
                unit: "s".into(),
                value: Value::F64(2.0),
            },
        ]);
        for k in 0..3u64 {
            t.push(vec![
                ("step", k.into()),
                ("time", 0.0.into()),
                ("stage", "a".into()),
                ("stress", 1.0.into()),
            ])
            .unwrap();
        }
        assert_eq!(
            t.column_names(),
            ["step", "time", "stage", "stress", "seed", "axis_time"]
        );
        let b = t.batch().unwrap();
        let seed = b.column(4).as_any().downcast_ref::<Int64Array>().unwrap();
        assert_eq!(seed.values(), &[3, 3, 3]);
        let bytes = t.to_parquet().unwrap();
        assert_eq!(&bytes[..4], b"PAR1");
    }

    #[test]
    fn checkpointed_data_round_trips_and_bad_state_is_refused() {
        let mut t = table();
        t.push(vec![
            ("step", 1u64.into()),
            ("time", 0.25.into()),
            ("stage", "a".into()),
            ("stress", None.into()),
        ])
        .unwrap();
        let json = serde_json::to_string(&t.data()).unwrap();
        let mut u = table();
        u.restore(serde_json::from_str(&json).unwrap()).unwrap();
        assert_eq!(u.rows(), 1);
        assert_eq!(u.data(), t.data());
        let mut short = t.data();
        short.pop();
        assert!(matches!(u.restore(short), Err(OutputError::State(_))));
        let mut wrong = t.data();
        wrong[0] = Col::F64(vec![1.0]);
        assert!(matches!(u.restore(wrong), Err(OutputError::State(_))));
    }
}
