//! Why a run did not start, and why one point gave no summary.

use silo_dem::FailureClass;
use std::path::PathBuf;

/// Why [`crate::run_experiment`] ran nothing (or stopped before an experiment): each message
/// says what, where and how to fix it. The command line exits with 1 for [`RunError::Check`]
/// and 2 for the rest.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A folder was given where a `.silo` file was expected (and no resume was asked).
    #[error(
        "{} is a folder: give a .silo file, or `--resume` to continue the run in that folder",
        .0.display()
    )]
    FolderNotFile(PathBuf),
    /// A folder to resume that is not a silo results folder (or names no source).
    #[error("{0}")]
    Resume(String),
    /// The file has errors (its diagnostics, rendered for a terminal).
    #[error("{} has errors; nothing was run", .file.display())]
    Check {
        /// The `.silo` file.
        file: PathBuf,
        /// Each diagnostic as `silo check` prints it.
        diagnostics: Vec<String>,
    },
    /// `--backend cuda` where no GPU can be used.
    #[error(
        "--backend cuda, but no GPU can be used here ({0}); nothing was run: use --backend cpu (or auto)"
    )]
    NoGpu(String),
    /// The file has no `experiment` block.
    #[error(
        "no experiment in {0}; did you mean to import it? (a file without an `experiment {{ … }}` \
         block is a library: `import \"{0}\"` from an experiment)"
    )]
    Library(String),
    /// `--experiment NAME` names none of the file's experiments.
    #[error("no experiment `{name}` in {file}; its experiments are: {names}")]
    NoSuchExperiment {
        /// The name asked for.
        name: String,
        /// The file.
        file: String,
        /// Its experiments, comma-separated.
        names: String,
    },
    /// A point needs more memory than this process may use (CPU backend).
    #[error("{0}")]
    TooLarge(String),
    /// An experiment name that is not one plain folder name.
    #[error("experiment name `{0}` is not a plain folder name; nothing was run")]
    BadName(String),
    /// `--out` is a file.
    #[error(
        "--out {} is a file, not a folder: give a folder (made if missing); nothing was run",
        .0.display()
    )]
    OutIsFile(PathBuf),
    /// A point list that does not fit the experiment.
    #[error(
        "{why} (experiment `{experiment}` has {points} sweep point{}: 0..{points})",
        if *.points == 1 { "" } else { "s" }
    )]
    Points {
        /// What is wrong with the list.
        why: String,
        /// The experiment.
        experiment: String,
        /// Its number of sweep points.
        points: usize,
    },
    /// Another run holds the results folder.
    #[error("{0}")]
    Locked(String),
    /// `--gpus` that this machine or this backend cannot honour.
    #[error("{0}; nothing was run")]
    Gpus(String),
}

/// Why one point gave no summary: the message for the terminal and, when the engine failed,
/// the kind of failure (which sets the exit code; none: the point could not start).
#[derive(Debug, Clone)]
pub struct PointError {
    /// One line: what failed and where its files stand.
    pub message: String,
    /// The engine's failure class; `None` for a point that could not start (its folder, its
    /// checkpoint, its backend).
    pub class: Option<FailureClass>,
}

impl PointError {
    pub(crate) fn dem(e: &silo_dem::DemError, message: String) -> PointError {
        PointError {
            message,
            class: Some(e.class()),
        }
    }
}

impl From<String> for PointError {
    fn from(message: String) -> PointError {
        PointError {
            message,
            class: None,
        }
    }
}

impl std::fmt::Display for PointError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}
