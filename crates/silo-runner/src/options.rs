//! How to run: a plain struct the command line fills from its arguments (and a Rust user by
//! hand), passed down by reference; nothing below it knows about argument parsing.

use std::path::{Path, PathBuf};

/// Where the points step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// CUDA when a GPU can be used, else the CPU (said once).
    #[default]
    Auto,
    /// The CPU (rayon threads).
    Cpu,
    /// An NVIDIA GPU; refused before anything is written when none can be used.
    Cuda,
}

/// Options of one run of an experiment file (`silo run`'s, one for one).
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Output root; the experiment goes to `OUT/<experiment>` (default `results/`).
    pub out: Option<PathBuf>,
    /// Where the points step.
    pub backend: Backend,
    /// CPU threads (0: all cores; more than the cores: the cores, with a warning).
    pub threads: usize,
    /// Only these sweep points, in `--points` syntax (`K`, `A..B`, `A..=B`, comma-separated).
    /// A slice writes only its points' folders, never the sweep's `summary.parquet`.
    pub points: Option<String>,
    /// Only this experiment of the file.
    pub experiment: Option<String>,
    /// Continue from the checkpoints in the output folder.
    pub resume: bool,
    /// Steps between checkpoints (0: none).
    pub checkpoint_every: u64,
    /// Sweep points stepped together as one ensemble (0: automatic, 1: one at a time).
    pub ensemble: usize,
    /// `KEY=VALUE` overrides, checked like the file itself and recorded in each manifest.
    pub sets: Vec<String>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            out: None,
            backend: Backend::Auto,
            threads: 0,
            points: None,
            experiment: None,
            resume: false,
            checkpoint_every: 200_000,
            ensemble: 0,
            sets: Vec::new(),
        }
    }
}

impl RunOptions {
    /// The output root (`out`, else `results`).
    pub fn out_root(&self) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| Path::new("results").to_path_buf())
    }
}
