//! `silo-analysis`: reads the tables `silo run` writes and turns them into the paper's results —
//! the modified-Janssen fit of σ_zz(H) with parameter errors ([`fit`]), internal-avalanche
//! detection in the wall-force series ([`avalanche`]), the wall friction's mobilisation
//! ([`mobilisation`]), the tallest column's hydrostatic ratio and internal stress peaks
//! ([`column`]) — and the Parquet/JSON files that carry
//! them. Knows no engine: it reads only the documented tables (docs/outputs.md).
#![forbid(unsafe_code)]
// `!(x > 0.0)` is meant: it is true for NaN too, which is how bad data are refused here.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod avalanche;
pub mod chart;
pub mod column;
pub mod fit;
pub mod mobilisation;
pub mod paper;
pub mod plot;
pub mod points;
pub mod report;
pub mod table;
pub mod table1;

/// What can go wrong in an analysis; every message says what is missing and how to get it.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    /// A file that cannot be read or parsed.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: String,
        /// Why.
        message: String,
    },
    /// The data do not allow the analysis asked for.
    #[error("{0}")]
    Data(String),
}

/// Results of this crate.
pub type Result<T> = std::result::Result<T, AnalysisError>;
