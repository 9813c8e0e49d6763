//! What can go wrong while writing a run's outputs.

use std::path::PathBuf;
use thiserror::Error;

/// An output that could not be written: which file or table, and why.
#[derive(Debug, Error)]
pub enum OutputError {
    /// A file could not be written (disk full, no permission…); the previous complete file
    /// at `path`, if any, is untouched and no temporary is left behind.
    #[error("{}: {source} (writing {bytes} bytes)", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// How many bytes it needed.
        bytes: usize,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// A folder could not be created.
    #[error("cannot create {}: {source}", path.display())]
    CreateDir {
        /// The folder.
        path: PathBuf,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// A table could not be encoded as Parquet.
    #[error("table {table}: cannot encode it as Parquet: {message}")]
    Encode {
        /// Table name.
        table: String,
        /// What arrow or parquet said.
        message: String,
    },
    /// A row did not fit its table's columns (a missing, unknown, repeated or mistyped
    /// value): a bug in silo, reported instead of writing a wrong table.
    #[error("table {table}, column `{column}`: {problem}")]
    Row {
        /// Table name.
        table: String,
        /// Column name.
        column: String,
        /// What is wrong with the value.
        problem: String,
    },
    /// Something could not be encoded as JSON (a manifest, the sink's checkpointed state).
    #[error("{what}: cannot encode it as JSON: {source}")]
    Json {
        /// What was being encoded.
        what: &'static str,
        /// What serde_json said.
        #[source]
        source: serde_json::Error,
    },
    /// A point's `manifest.json` cannot be read as this version's plan and summary.
    #[error("{0}")]
    Manifest(String),
    /// The sink's state in a checkpoint does not match this version's tables.
    #[error("checkpoint (sink state): {0}")]
    State(String),
}

#[cfg(feature = "engine")]
impl From<OutputError> for silo_dem::DemError {
    fn from(e: OutputError) -> silo_dem::DemError {
        silo_dem::DemError::Output(silo_dem::Cause::new(e))
    }
}
