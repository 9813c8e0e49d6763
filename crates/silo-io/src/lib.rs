//! `silo-io`: the outputs of a run. [`ParquetSink`] collects measurements into Parquet tables
//! (built by [`table::Table`]: named, typed columns, units in each field's metadata under the
//! key `unit`), writes a `manifest.json`, and writes snapshots in LAMMPS dump format (OVITO
//! reads them, [`dump`]). Every file is written atomically ([`write_atomic`]) and tables are
//! re-written every few seconds while a run goes, so an interrupted run leaves complete,
//! readable files with everything measured so far. Every table of a sweep point carries the
//! point's sweep coordinates as typed columns ([`sink::axis_constants`]); [`summary`] writes
//! `summary.parquet`.

mod atomic;
#[cfg(feature = "engine")]
pub mod dump;
mod error;
#[cfg(feature = "engine")]
pub mod sink;
#[cfg(feature = "engine")]
pub mod summary;
pub mod table;

pub use atomic::write_atomic;
pub use error::OutputError;
#[cfg(feature = "engine")]
pub use sink::ParquetSink;
#[cfg(feature = "engine")]
pub use summary::{write_sweep_summary, write_sweep_summary_json};
