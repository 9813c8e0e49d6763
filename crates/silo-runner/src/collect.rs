//! `collect`: a sweep's `summary.parquet` from whatever of its points are complete (the merge
//! after the slices of a job array). Returns what it found; fitting is the caller's (the
//! command line fits a Table I series with `silo fit`).

use crate::layout::point_dir;
use crate::lock::{FolderLock, Mode};
use crate::resume::plan_difference;
use crate::status::{PointState, experiment_sweep, point_state};
use silo_dem::run::Summary;
use std::path::{Path, PathBuf};

/// What [`collect`] did.
#[derive(Debug, Clone)]
pub struct Collected {
    /// The experiment's folder.
    pub root: PathBuf,
    /// The experiment.
    pub experiment: String,
    /// Its sweep points.
    pub points: usize,
    /// The points merged.
    pub collected: usize,
    /// The points not complete, as `point_0003 (failed)`.
    pub missing: Vec<String>,
    /// Completed points that could not be merged, with why (another plan than the sweep's, no
    /// readable summary).
    pub refused: Vec<String>,
    /// The summary written (none for a one-point experiment: its own is the experiment's).
    pub summary: Option<PathBuf>,
    /// Distinct column heights (grain counts) among the merged points.
    pub heights: usize,
    /// For a one-point experiment: its state.
    pub single: Option<PointState>,
}

impl Collected {
    /// Whether every point was merged.
    pub fn complete(&self) -> bool {
        self.missing.is_empty()
            && self.refused.is_empty()
            && self
                .single
                .as_ref()
                .is_none_or(|s| *s == PointState::Completed)
    }
}

impl Collected {
    /// What was merged and what was not, in lines for people.
    pub fn summary(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(state) = &self.single {
            out.push(format!(
                "{}: one point; its summary.parquet is the experiment's (nothing to merge)",
                self.root.display()
            ));
            if *state != PointState::Completed {
                out.push(format!("  it is {}", state.word()));
            }
            return out;
        }
        out.extend(self.refused.iter().map(|r| format!("error: {r}")));
        if let Some(path) = &self.summary {
            out.push(format!(
                "collected {} of {} points of `{}` into {}",
                self.collected,
                self.points,
                self.experiment,
                path.display()
            ));
        }
        if !self.missing.is_empty() {
            let shown: Vec<&str> = self.missing.iter().take(20).map(String::as_str).collect();
            out.push(format!(
                "  not complete: {}{}",
                shown.join(", "),
                if self.missing.len() > 20 {
                    format!(" and {} more", self.missing.len() - 20)
                } else {
                    String::new()
                }
            ));
        }
        out
    }
}

/// Why [`collect`] merged nothing.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// Not an experiment's folder (nor one holding exactly one).
    #[error("{0}")]
    Folder(String),
    /// A whole-sweep run writes there now.
    #[error("{0}")]
    Locked(String),
    /// No point is complete.
    #[error("no completed point in {} to collect (of {points})", .root.display())]
    NothingComplete {
        /// The experiment's folder.
        root: PathBuf,
        /// Its sweep points.
        points: usize,
    },
    /// The summary could not be written.
    #[error("{0}")]
    Write(String),
}

/// Merges the completed points of the experiment at or in `dir` into its `summary.parquet`.
/// An error when nothing can be merged (no such folder, no completed point, the summary cannot
/// be written).
pub fn collect(dir: &Path) -> Result<Collected, CollectError> {
    let (root, sw) = experiment_sweep(dir).map_err(CollectError::Folder)?;
    let mut out = Collected {
        root: root.clone(),
        experiment: sw.experiment.clone(),
        points: sw.points,
        collected: 0,
        missing: Vec::new(),
        refused: Vec::new(),
        summary: None,
        heights: 0,
        single: None,
    };
    if sw.points == 1 {
        out.single = Some(point_state(&root).0);
        return Ok(out);
    }
    // Not beside a whole-sweep run, which writes the same file.
    let _lock = FolderLock::acquire(&root, Mode::Shared).map_err(CollectError::Locked)?;
    let mut rows: Vec<(serde_json::Value, Summary)> = Vec::new();
    for k in 0..sw.points {
        let dir = point_dir(&root, sw.points, k);
        let (state, man) = point_state(&dir);
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        match (state, man) {
            (PointState::Completed, Some(m)) => {
                if let Some(plan) = sw.plans.get(k)
                    && let Some(diff) = plan_difference(&m.plan, plan)
                {
                    out.refused.push(format!(
                        "{name} was run with another plan than the sweep's ({diff}); not collected"
                    ));
                    continue;
                }
                match m.summary() {
                    Ok(s) => rows.push((m.plan.clone(), s)),
                    Err(e) => out.refused.push(format!(
                        "{name}: its manifest has no readable summary ({e})"
                    )),
                }
            }
            (s, _) => out.missing.push(format!("{name} ({})", s.word())),
        }
    }
    if rows.is_empty() {
        return Err(CollectError::NothingComplete {
            root,
            points: sw.points,
        });
    }
    let path = root.join("summary.parquet");
    silo_io::write_sweep_summary_json(&path, &rows)
        .map_err(|e| CollectError::Write(e.to_string()))?;
    let mut heights: Vec<usize> = rows.iter().map(|(_, s)| s.grains).collect();
    heights.sort_unstable();
    heights.dedup();
    out.collected = rows.len();
    out.heights = heights.len();
    out.summary = Some(path);
    Ok(out)
}
