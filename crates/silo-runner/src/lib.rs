//! `silo-runner`: running silo experiments from Rust. Everything between a checked `.silo` file
//! and its results folder lives here — the results layout and typed manifests, sweep
//! preparation, resume from checkpoints, the memory refusal, ensemble grouping, the per-folder
//! locks, `collect` (returning data) and the Slurm scripts and status. The `silo` binary is a
//! thin shell over it: it turns its arguments into [`RunOptions`], implements [`Reporter`] with
//! progress bars, and maps [`RunError`] and the outcomes to its exit codes.
//!
//! ```no_run
//! use silo_runner::{RunOptions, Backend, Quiet, run_experiment};
//! let opts = RunOptions {
//!     backend: Backend::Cpu,
//!     out: Some("results".into()),
//!     sets: vec!["grains.count=200".into()],
//!     ..RunOptions::default()
//! };
//! let outcome = run_experiment("examples/quickstart.silo".as_ref(), &opts, &Quiet)?;
//! for e in &outcome.experiments {
//!     for p in &e.points {
//!         let s = p.result.as_ref().expect("the point ran");
//!         println!("{}: σ_zz(base) = {:.4e} dyn/cm", p.dir.display(), s.base_stress);
//!     }
//! }
//! # Ok::<(), silo_runner::RunError>(())
//! ```

pub mod bench;
pub mod collect;
mod devices;
pub mod ensemble;
mod error;
mod execute;
pub mod layout;
pub mod lock;
pub mod manifest;
pub mod memory;
mod options;
pub mod points;
mod report;
pub mod resume;
mod run;
pub mod slurm;
pub mod status;

pub use error::{PointError, RunError};
pub use layout::point_dir;
pub use manifest::Manifest;
pub use options::{Backend, Gpus, RunOptions};
pub use report::{Collect, Quiet, Reporter};
pub use run::{ExperimentOutcome, PointOutcome, SweepOutcome, describe, run_experiment};
pub use silo_dem::RunStatus;

/// Seconds since the Unix epoch (0 if the clock is before it).
pub(crate) fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}
