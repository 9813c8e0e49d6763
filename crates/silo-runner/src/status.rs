//! Where a sweep stands: each point's state from its folder (completed, running, interrupted,
//! failed, not started), with the scheduler's view of submitted tasks folded in.

use crate::layout::{experiment_root, point_dir, point_dirs};
use crate::lock;
use crate::manifest::Manifest;
use crate::slurm::{Record, TASK_FAILED, TaskView, job_state, read_record, scheduler_view};
use serde::Serialize;
use silo_dem::RunStatus;
use silo_lang::{FsLoader, check_with};
use std::path::{Path, PathBuf};

/// What we know of an experiment's folder: the plans, the source and the point count.
pub struct Sweep {
    /// The experiment's folder.
    pub root: PathBuf,
    /// The experiment.
    pub experiment: String,
    /// The .silo file, if known.
    pub source: Option<String>,
    /// The run's overrides.
    pub overrides: Vec<String>,
    /// The plans as JSON (from the record, else from checking the source again); empty when
    /// neither is available.
    pub plans: Vec<serde_json::Value>,
    /// Sweep points.
    pub points: usize,
    /// The submit record, if `silo submit` made the folder.
    pub record: Option<Record>,
}

/// Reads an experiment's folder: its record if `silo submit` made it, else its manifests and
/// the source they name.
pub fn sweep_of(root: &Path) -> Result<Sweep, String> {
    let record = read_record(root)?;
    if let Some(r) = &record {
        return Ok(Sweep {
            root: root.to_path_buf(),
            experiment: r.experiment.clone(),
            source: Some(r.source.clone()),
            overrides: r.overrides.clone(),
            plans: r.plans.clone(),
            points: r.points,
            record: record.clone(),
        });
    }
    let dirs = point_dirs(root)?;
    let m = std::iter::once(root.to_path_buf())
        .chain(dirs.iter().cloned())
        .find_map(|d| Manifest::read(&d).ok().flatten())
        .ok_or_else(|| format!("{} holds no manifest.json", root.display()))?;
    let experiment = m.experiment().unwrap_or("").to_string();
    let source = m.source.clone();
    let overrides = m.overrides.clone();
    let mut plans = Vec::new();
    if let Some(src) = &source {
        let checked = check_with(src, &FsLoader, &overrides);
        if !checked.has_errors()
            && let Some(e) = checked.experiments.iter().find(|e| e.name == experiment)
        {
            plans = e
                .plans
                .iter()
                .filter_map(|p| serde_json::to_value(p).ok())
                .collect();
        }
    }
    let points = if !plans.is_empty() {
        plans.len()
    } else if dirs.is_empty() {
        1
    } else {
        dirs.iter()
            .filter_map(|d| {
                d.file_name()?
                    .to_string_lossy()
                    .strip_prefix("point_")?
                    .parse::<usize>()
                    .ok()
            })
            .max()
            .map_or(1, |k| k + 1)
    };
    Ok(Sweep {
        root: root.to_path_buf(),
        experiment,
        source,
        overrides,
        plans,
        points,
        record: None,
    })
}

/// The state of one point, from its folder.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum PointState {
    /// Every stage done.
    Completed,
    /// A `silo run` holds the point's lock now.
    Running {
        /// Who holds it (pid, host, since when).
        holder: String,
    },
    /// Stopped by a signal, resumable; or its process is gone without saying so (`gone`).
    Interrupted {
        /// Whether a checkpoint is there to resume from.
        checkpoint: bool,
        /// Whether its process ended without a word.
        gone: bool,
    },
    /// Ended in an error.
    Failed {
        /// The error.
        error: String,
    },
    /// Nothing written yet.
    NotStarted,
}

impl PointState {
    /// The state in one or two words, as `silo status` prints it.
    pub fn word(&self) -> &'static str {
        match self {
            PointState::Completed => "completed",
            PointState::Running { .. } => "running",
            PointState::Interrupted { .. } => "interrupted",
            PointState::Failed { .. } => "failed",
            PointState::NotStarted => "not started",
        }
    }
}

/// A point's state and its manifest.
pub fn point_state(dir: &Path) -> (PointState, Option<Manifest>) {
    let m = Manifest::read(dir).ok().flatten();
    let checkpoint = dir.join("checkpoint.json").exists();
    if let Some(holder) = lock::held(dir) {
        return (PointState::Running { holder }, m);
    }
    let Some(man) = m else {
        return if dir.join("manifest.json").exists() {
            (
                PointState::Failed {
                    error: format!("{} cannot be read", dir.join("manifest.json").display()),
                },
                None,
            )
        } else {
            (PointState::NotStarted, None)
        };
    };
    let st = match &man.status {
        RunStatus::Completed => PointState::Completed,
        RunStatus::Interrupted => PointState::Interrupted {
            checkpoint,
            gone: false,
        },
        // The manifest says running but nobody holds the lock: killed without a chance to say
        // so (SIGKILL, node lost). Its last checkpoint, if any, is good.
        RunStatus::Running => PointState::Interrupted {
            checkpoint,
            gone: true,
        },
        RunStatus::Failed(error) => PointState::Failed {
            error: error.clone(),
        },
    };
    (st, Some(man))
}

/// Row of `silo status`.
#[derive(Serialize)]
pub struct PointRow {
    /// The point.
    pub point: usize,
    /// Its folder.
    pub dir: String,
    /// Its state.
    #[serde(flatten)]
    pub state: PointState,
    /// Its latest array task, as the scheduler sees it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub task: Option<TaskView>,
    /// That task's log file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log: Option<String>,
}

/// The points' rows, their task views folded in (a task that failed before its point wrote
/// anything makes the point failed).
pub fn status_rows(sw: &Sweep) -> (Vec<PointRow>, Vec<String>) {
    let mut notes = Vec::new();
    // Latest submission's task for each point.
    let mut task_of: Vec<Option<TaskView>> = vec![None; sw.points];
    if let Some(rec) = &sw.record {
        for sub in &rec.submissions {
            match scheduler_view(&sub.array_job) {
                Ok(views) => {
                    for v in views {
                        for &k in sub.tasks.get(v.task).into_iter().flatten() {
                            if k < sw.points {
                                task_of[k] = Some(v.clone());
                            }
                        }
                    }
                }
                Err(e) => {
                    // Older submissions' tasks say nothing once forgotten.
                    for &k in sub.tasks.iter().flatten() {
                        if k < sw.points {
                            task_of[k] = None;
                        }
                    }
                    notes.push(format!("array {}: {e}", sub.array_job));
                }
            }
            if let Some(c) = &sub.collect_job {
                notes.push(format!("merge job {c}: {}", job_state(c)));
            }
        }
    }
    let rows = (0..sw.points)
        .map(|k| {
            let dir = point_dir(&sw.root, sw.points, k);
            let (mut state, _) = point_state(&dir);
            let task = task_of[k].clone();
            let log = task.as_ref().map(|t| {
                sw.root
                    .join("slurm")
                    .join(format!("task-{}_{}.out", t.job, t.task))
                    .display()
                    .to_string()
            });
            if let Some(t) = &task {
                let task_failed = TASK_FAILED.iter().any(|s| t.state.starts_with(s));
                let ended = t.state.starts_with("COMPLETED") || task_failed;
                match &state {
                    PointState::NotStarted | PointState::Interrupted { gone: true, .. }
                        if task_failed =>
                    {
                        state = PointState::Failed {
                            error: format!(
                                "task {}_{} ended {} (exit {}) before the point finished",
                                t.job, t.task, t.state, t.exit_code
                            ),
                        };
                    }
                    // On a file system where locks are not shared between nodes, the
                    // scheduler knows better.
                    PointState::Interrupted { gone: true, .. } | PointState::NotStarted
                        if !ended && t.state == "RUNNING" =>
                    {
                        state = PointState::Running {
                            holder: format!("task {}_{}", t.job, t.task),
                        };
                    }
                    _ => {}
                }
            }
            PointRow {
                point: k,
                dir: dir.display().to_string(),
                state,
                task,
                log,
            }
        })
        .collect();
    (rows, notes)
}

/// The experiment folder at or above `dir`, and its sweep.
pub fn experiment_sweep(dir: &Path) -> Result<(PathBuf, Sweep), String> {
    let root = experiment_root(dir)?;
    let sw = sweep_of(&root)?;
    Ok((root, sw))
}

/// Counts of a sweep's points by state, and whether any array task is still queued or running.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Counts {
    #[allow(missing_docs)]
    pub completed: usize,
    #[allow(missing_docs)]
    pub running: usize,
    #[allow(missing_docs)]
    pub interrupted: usize,
    #[allow(missing_docs)]
    pub failed: usize,
    #[allow(missing_docs)]
    pub not_started: usize,
}

impl Counts {
    /// The counts of `rows`.
    pub fn of(rows: &[PointRow]) -> Counts {
        let count = |w: &str| rows.iter().filter(|r| r.state.word() == w).count();
        Counts {
            completed: count("completed"),
            running: count("running"),
            interrupted: count("interrupted"),
            failed: count("failed"),
            not_started: count("not started"),
        }
    }
}

/// Whether any row's array task is neither completed nor ended in failure.
pub fn queued(rows: &[PointRow]) -> bool {
    rows.iter().any(|r| {
        r.task.as_ref().is_some_and(|t| {
            !t.state.starts_with("COMPLETED") && !TASK_FAILED.iter().any(|s| t.state.starts_with(s))
        })
    })
}

/// `silo status` as a table for people: a header line with the counts, a line per point (its
/// error, its checkpoint, its task), the notes, and how to finish the sweep.
pub fn render(sw: &Sweep, rows: &[PointRow], notes: &[String]) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let c = Counts::of(rows);
    let _ = writeln!(
        out,
        "{} ({}): {} point{} — {} completed, {} running, {} interrupted, {} failed, {} not started",
        sw.experiment,
        sw.root.display(),
        sw.points,
        if sw.points == 1 { "" } else { "s" },
        c.completed,
        c.running,
        c.interrupted,
        c.failed,
        c.not_started
    );
    for r in rows {
        let what = match &r.state {
            PointState::Completed => String::new(),
            PointState::Running { holder } => format!("({holder})"),
            PointState::Interrupted { checkpoint, gone } => format!(
                "{}{}",
                if *gone {
                    "its process ended without a word (killed?); "
                } else {
                    ""
                },
                if *checkpoint {
                    "resumes from its checkpoint"
                } else {
                    "no checkpoint: restarts from the beginning"
                }
            ),
            PointState::Failed { error } => error.clone(),
            PointState::NotStarted => String::new(),
        };
        let task = r
            .task
            .as_ref()
            .map(|t| format!("  [task {}_{} {}]", t.job, t.task, t.state))
            .unwrap_or_default();
        let line = format!(
            "  point {:>4}  {:<11} {what}{task}",
            r.point,
            r.state.word()
        );
        let _ = writeln!(out, "{}", line.trim_end());
        if matches!(r.state, PointState::Failed { .. })
            && let Some(l) = &r.log
        {
            let _ = writeln!(out, "              log: {l}");
        }
    }
    for n in notes {
        let _ = writeln!(out, "  {n}");
    }
    if !queued(rows) && (c.failed > 0 || c.interrupted > 0 || c.not_started > 0) {
        let how = if sw.record.is_some() {
            format!("silo submit --resume {}", sw.root.display())
        } else {
            format!("silo run --resume {}", sw.root.display())
        };
        let _ = writeln!(out, "  to finish it: `{how}`");
    }
    out
}
