//! Sweeps on a cluster: `silo submit --slurm` (a sweep as one Slurm job array plus a dependent
//! merge job), `silo status` (per point: completed, running, interrupted, failed, not started;
//! with the scheduler's view when `scontrol` is there) and `silo collect` (the sweep's
//! `summary.parquet` from whatever points are complete, and the Janssen fit of a Table I series).
//!
//! Nothing here schedules or runs anything itself: each array task is a plain
//! `silo run FILE --points SLICE --resume` into the sweep's folder, so results are those of
//! `silo run` on one machine, byte for byte, and any scheduler (or a shell loop) can run the
//! same slices. The record of what was submitted is `submit.json` in the experiment's folder.

use crate::lock::{self, FolderLock, Mode};
use serde::{Deserialize, Serialize};
use silo_dem::run::Summary;
use silo_lang::{FsLoader, check_with};
use silo_plan::Plan;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

/// The record `silo submit` keeps in the experiment's folder.
pub const RECORD: &str = "submit.json";

use crate::bench::{CPU_RATE_PER_THREAD, GPU_RATE_ALONE, GPU_RATE_ENSEMBLE};

/// Options of `silo submit`.
#[derive(clap::Args)]
pub struct SubmitArgs {
    /// The .silo file; with --resume, the experiment's results folder instead.
    pub file: PathBuf,
    /// Submit to Slurm (the only scheduler for now; docs/cluster.md says how to run the
    /// `--points` slices under any other).
    #[arg(long)]
    pub slurm: bool,
    /// Output folder, as for `silo run` (default: results/); the sweep goes to DIR/<experiment>.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Only this experiment of the file (needed when it has several).
    #[arg(long)]
    pub experiment: Option<String>,
    /// Override a key, `let`, stage setting or sweep axis (repeatable), as in `silo run`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Sweep points per array task (default 1). On CUDA a task's points run as one ensemble,
    /// so K is a GPU's worth of small silos.
    #[arg(long, value_name = "K")]
    pub points_per_task: Option<usize>,
    /// Array tasks running at once (`--array=…%P`; default: no limit).
    #[arg(long, value_name = "P")]
    pub max_parallel: Option<usize>,
    /// Slurm partition.
    #[arg(long)]
    pub partition: Option<String>,
    /// Slurm account.
    #[arg(long)]
    pub account: Option<String>,
    /// Time limit per task, in Slurm's format (`MM`, `HH:MM:SS`, `D-HH`…). Default: the
    /// task's particle-steps (settle stages at their time limit) over --rate, doubled, + 10 min.
    #[arg(long)]
    pub time: Option<String>,
    /// Particle-steps per second one task sustains, for the default time limit (default: the
    /// slowest rate measured by completed points of this sweep, else a documented figure).
    #[arg(long)]
    pub rate: Option<f64>,
    /// GPUs per task; the tasks then run on CUDA (unless --backend says otherwise).
    #[arg(long, value_name = "G")]
    pub gpus_per_task: Option<u32>,
    /// CPU threads per task (`--cpus-per-task` and `silo run --threads`; default 1).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Backend of the tasks: cpu or cuda (default: cuda with --gpus-per-task, else cpu).
    #[arg(long, value_parser = ["cpu", "cuda"])]
    pub backend: Option<String>,
    /// Steps between checkpoints in the tasks (a requeued or resubmitted task continues there).
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// One more `#SBATCH` line, verbatim (repeatable), e.g. `--sbatch-arg=--qos=long`.
    #[arg(long = "sbatch-arg", value_name = "ARG", allow_hyphen_values = true)]
    pub sbatch_args: Vec<String>,
    /// Print the batch scripts and the array size; submit nothing, write nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Resubmit the points of the sweep in FILE (its results folder) that are not completed;
    /// they continue from their checkpoints. Options given now replace the recorded ones.
    #[arg(long)]
    pub resume: bool,
}

/// Options of `silo status`.
#[derive(clap::Args)]
pub struct StatusArgs {
    /// An experiment's results folder (as `silo run` or `silo submit` printed it), or an
    /// output folder holding experiments.
    pub dir: PathBuf,
    /// Output: a table, or JSON on stdout.
    #[arg(long, default_value = "human", value_parser = ["human", "json"])]
    pub format: String,
}

/// Options of `silo collect`.
#[derive(clap::Args)]
pub struct CollectArgs {
    /// An experiment's results folder, or an output folder holding experiments.
    pub dir: PathBuf,
    /// Do not fit Janssen's law, even when the sweep is a Table I series.
    #[arg(long)]
    pub no_fit: bool,
}

/// What was submitted, kept as `submit.json` beside the points.
#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct Record {
    pub silo_version: String,
    /// The .silo file (absolute).
    pub source: String,
    pub experiment: String,
    /// The `--set` overrides.
    pub overrides: Vec<String>,
    /// The experiment's folder (absolute).
    pub root: String,
    /// Sweep points in the experiment.
    pub points: usize,
    pub options: Options,
    /// One entry per `silo submit` (the first, then each `--resume`).
    pub submissions: Vec<Submission>,
    /// The submitted plans, one per point (CGS), as `silo plan --json` prints them.
    pub plans: Vec<serde_json::Value>,
}

/// The scheduler options of a submission.
#[derive(Serialize, Deserialize, Clone, Debug, Default)]
pub struct Options {
    pub points_per_task: usize,
    pub max_parallel: Option<usize>,
    pub partition: Option<String>,
    pub account: Option<String>,
    pub time: Option<String>,
    pub rate: Option<f64>,
    pub gpus_per_task: Option<u32>,
    pub threads: usize,
    pub backend: String,
    pub checkpoint_every: u64,
    pub sbatch_args: Vec<String>,
}

/// One submitted array and its merge job.
#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct Submission {
    pub array_job: String,
    pub collect_job: Option<String>,
    pub submitted_unix_s: u64,
    /// The points of each array task, by task id.
    pub tasks: Vec<Vec<usize>>,
    /// The time limit asked per task.
    pub time_limit: String,
    /// The batch scripts (in the experiment's `slurm/` folder).
    pub array_script: String,
    pub collect_script: String,
}

fn now_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

fn absolute(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| {
        std::env::current_dir()
            .map(|d| d.join(p))
            .unwrap_or_else(|_| p.to_path_buf())
    })
}

/// `s` as one word for bash, whatever it holds.
fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// A sorted point list in `--points` syntax: contiguous runs as `A..=B`.
pub fn points_spec(points: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < points.len() {
        let mut j = i;
        while j + 1 < points.len() && points[j + 1] == points[j] + 1 {
            j += 1;
        }
        parts.push(if j == i {
            points[i].to_string()
        } else {
            format!("{}..={}", points[i], points[j])
        });
        i = j + 1;
    }
    parts.join(",")
}

/// Folder of point `k` of an experiment of `n` points rooted at `root` (as `silo run` lays it out).
pub fn point_dir(root: &Path, n: usize, k: usize) -> PathBuf {
    if n == 1 {
        root.to_path_buf()
    } else {
        root.join(format!("point_{k:04}"))
    }
}

/// Slurm's time format for `secs` (rounded up to the minute).
fn slurm_time(secs: f64) -> String {
    let m = (secs / 60.0).ceil().max(1.0) as u64;
    let (d, h, mm) = (m / 1440, (m % 1440) / 60, m % 60);
    if d > 0 {
        format!("{d}-{h:02}:{mm:02}:00")
    } else {
        format!("{h:02}:{mm:02}:00")
    }
}

/// The default time limit of a task of `plans`: its particle-steps at `rate` (or the documented
/// rates), twice over plus 10 minutes.
fn time_limit(plans: &[&Plan], o: &Options, measured: Option<f64>) -> String {
    let ps: Vec<f64> = plans
        .iter()
        .map(|p| crate::cost(std::slice::from_ref(*p)).1)
        .collect();
    let total: f64 = ps.iter().sum();
    let secs = if let Some(r) = o.rate.or(measured) {
        total / r
    } else if o.backend == "cuda" {
        (total / GPU_RATE_ENSEMBLE).max(ps.iter().cloned().fold(0.0, f64::max) / GPU_RATE_ALONE)
    } else {
        total / (CPU_RATE_PER_THREAD * (o.threads.max(1) as f64).powf(0.8))
    };
    slurm_time(2.0 * secs + 600.0)
}

/// The array script of one submission.
fn array_script(rec: &Record, tasks: &[Vec<usize>], time: &str, exe: &Path) -> String {
    let o = &rec.options;
    let root = Path::new(&rec.root);
    let out = root.parent().unwrap_or(root);
    let mut s = String::from("#!/bin/bash\n");
    s += &format!(
        "# Written by silo submit (silo {}): experiment `{}` of {}, {} of its {} points in {} \
         task{} of at most {} point{}.\n# Each task is a plain `silo run --points SLICE --resume`; \
         `silo status {}` follows them.\n",
        rec.silo_version,
        rec.experiment,
        rec.source,
        tasks.iter().map(Vec::len).sum::<usize>(),
        rec.points,
        tasks.len(),
        if tasks.len() == 1 { "" } else { "s" },
        o.points_per_task,
        if o.points_per_task == 1 { "" } else { "s" },
        rec.root
    );
    let mut sb = vec![
        format!("--job-name=silo-{}", rec.experiment),
        format!(
            "--array=0-{}{}",
            tasks.len() - 1,
            o.max_parallel.map(|p| format!("%{p}")).unwrap_or_default()
        ),
        format!("--time={time}"),
        format!("--cpus-per-task={}", o.threads),
        format!("--output={}/slurm/task-%A_%a.out", rec.root),
    ];
    if let Some(p) = &o.partition {
        sb.push(format!("--partition={p}"));
    }
    if let Some(a) = &o.account {
        sb.push(format!("--account={a}"));
    }
    if let Some(g) = o.gpus_per_task {
        sb.push(format!("--gpus-per-task={g}"));
    }
    sb.extend(o.sbatch_args.iter().cloned());
    for l in sb {
        s += &format!("#SBATCH {l}\n");
    }
    s += "set -euo pipefail\n";
    s += "# The points of each task, by SLURM_ARRAY_TASK_ID.\nslices=(";
    s += &tasks
        .iter()
        .map(|t| shell_quote(&points_spec(t)))
        .collect::<Vec<_>>()
        .join(" ");
    s += ")\n";
    let mut cmd = vec![
        shell_quote(&exe.to_string_lossy()),
        "run".into(),
        shell_quote(&rec.source),
        "--out".into(),
        shell_quote(&out.to_string_lossy()),
        "--experiment".into(),
        shell_quote(&rec.experiment),
        "--points".into(),
        "\"${slices[$SLURM_ARRAY_TASK_ID]}\"".into(),
        "--resume".into(),
        "--backend".into(),
        o.backend.clone(),
        "--threads".into(),
        o.threads.to_string(),
        "--checkpoint-every".into(),
        o.checkpoint_every.to_string(),
        "--progress".into(),
        "never".into(),
    ];
    for set in &rec.overrides {
        cmd.push("--set".into());
        cmd.push(shell_quote(set));
    }
    s += &format!("exec {}\n", cmd.join(" "));
    s
}

/// The merge job's script: `silo collect` once the array is over (dependency `afterany`).
fn collect_script(rec: &Record, exe: &Path) -> String {
    let o = &rec.options;
    let mut s = String::from("#!/bin/bash\n");
    s += &format!(
        "# Written by silo submit: merges the points of `{}` once its array is over.\n",
        rec.experiment
    );
    let mut sb = vec![
        format!("--job-name=silo-{}-collect", rec.experiment),
        "--time=00:30:00".to_string(),
        "--cpus-per-task=1".to_string(),
        format!("--output={}/slurm/collect-%j.out", rec.root),
    ];
    if let Some(p) = &o.partition {
        sb.push(format!("--partition={p}"));
    }
    if let Some(a) = &o.account {
        sb.push(format!("--account={a}"));
    }
    for l in sb {
        s += &format!("#SBATCH {l}\n");
    }
    s += &format!(
        "exec {} collect {}\n",
        shell_quote(&exe.to_string_lossy()),
        shell_quote(&rec.root)
    );
    s
}

/// Runs `sbatch --parsable ARGS SCRIPT`; the job id.
fn sbatch(args: &[String], script: &Path, cwd: &Path) -> Result<String, String> {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .arg(script)
        .current_dir(cwd)
        .output()
        .map_err(|e| {
            format!(
                "cannot run sbatch ({e}): is this a Slurm login node? (`--dry-run` prints the \
                 scripts without submitting)"
            )
        })?;
    if !out.status.success() {
        return Err(format!(
            "sbatch refused {}: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let id = text
        .trim()
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit() || c == '_') {
        return Err(format!(
            "sbatch printed no job id (it printed `{}`)",
            text.trim()
        ));
    }
    Ok(id)
}

/// An experiment's folder from a path that is one, or an output folder holding one.
fn experiment_root(dir: &Path) -> Result<PathBuf, String> {
    let is_exp = |d: &Path| {
        d.join(RECORD).exists()
            || d.join("manifest.json").exists()
            || std::fs::read_dir(d).is_ok_and(|r| {
                r.filter_map(|e| e.ok()).any(|e| {
                    e.file_name().to_string_lossy().starts_with("point_")
                        && e.path().join("manifest.json").exists()
                })
            })
    };
    if !dir.is_dir() {
        return Err(format!("no such folder: {}", dir.display()));
    }
    if is_exp(dir) {
        return Ok(dir.to_path_buf());
    }
    let subs: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir() && is_exp(p))
        .collect();
    match subs.len() {
        1 => Ok(subs[0].clone()),
        0 => Err(format!(
            "{} holds no silo results (no {RECORD}, manifest.json or point_*/manifest.json)",
            dir.display()
        )),
        _ => Err(format!(
            "{} holds several experiments; name one: {}",
            dir.display(),
            subs.iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )),
    }
}

fn read_json(p: &Path) -> Option<serde_json::Value> {
    serde_json::from_slice(&std::fs::read(p).ok()?).ok()
}

fn read_record(root: &Path) -> Result<Option<Record>, String> {
    let p = root.join(RECORD);
    if !p.exists() {
        return Ok(None);
    }
    let bytes = std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))?;
    serde_json::from_slice(&bytes)
        .map(Some)
        .map_err(|e| format!("{} is damaged: {e}", p.display()))
}

fn write_record(rec: &Record) -> Result<(), String> {
    let p = Path::new(&rec.root).join(RECORD);
    let bytes = serde_json::to_vec_pretty(rec).map_err(|e| e.to_string())?;
    silo_io::write_atomic(&p, &bytes).map_err(|e| format!("cannot write {}: {e}", p.display()))
}

/// What we know of an experiment's folder: the plans, the source and the point count.
struct Sweep {
    root: PathBuf,
    experiment: String,
    source: Option<String>,
    overrides: Vec<String>,
    /// The plans as JSON (from the record, else from checking the source again); empty when
    /// neither is available.
    plans: Vec<serde_json::Value>,
    points: usize,
    record: Option<Record>,
}

/// Reads an experiment's folder: its record if `silo submit` made it, else its manifests and
/// the source they name.
fn sweep_of(root: &Path) -> Result<Sweep, String> {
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
    let mut manifests: Vec<PathBuf> = vec![root.join("manifest.json")];
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(root)
        .map_err(|e| format!("{}: {e}", root.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("point_"))
        })
        .collect();
    dirs.sort();
    manifests.extend(dirs.iter().map(|d| d.join("manifest.json")));
    let m = manifests
        .iter()
        .find_map(|p| read_json(p))
        .ok_or_else(|| format!("{} holds no manifest.json", root.display()))?;
    let experiment = m["plan"]["name"].as_str().unwrap_or("").to_string();
    let source = m["source"].as_str().map(String::from);
    let overrides: Vec<String> = m["overrides"]
        .as_array()
        .map(|v| {
            v.iter()
                .filter_map(|s| s.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default();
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
    Completed,
    /// A `silo run` holds the point's lock now.
    Running {
        holder: String,
    },
    /// Stopped by a signal, resumable; or its process is gone without saying so (`gone`).
    Interrupted {
        checkpoint: bool,
        gone: bool,
    },
    Failed {
        error: String,
    },
    NotStarted,
}

impl PointState {
    fn word(&self) -> &'static str {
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
fn point_state(dir: &Path) -> (PointState, Option<serde_json::Value>) {
    let m = read_json(&dir.join("manifest.json"));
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
    let status = man["status"].as_str().unwrap_or("").to_string();
    let st = if status == "completed" {
        PointState::Completed
    } else if status == "interrupted" {
        PointState::Interrupted {
            checkpoint,
            gone: false,
        }
    } else if status == "running" {
        // The manifest says running but nobody holds the lock: killed without a chance to say
        // so (SIGKILL, node lost). Its last checkpoint, if any, is good.
        PointState::Interrupted {
            checkpoint,
            gone: true,
        }
    } else {
        let error = status
            .strip_prefix("failed: ")
            .unwrap_or(&status)
            .to_string();
        PointState::Failed { error }
    };
    (st, Some(man))
}

/// One array task as the scheduler sees it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TaskView {
    pub job: String,
    pub task: usize,
    pub state: String,
    pub exit_code: String,
    pub reason: String,
}

/// Array task ids of an `ArrayTaskId=` value: `3`, `2-5`, `2-5%2`, `1,3-4`.
fn task_ids(v: &str) -> Vec<usize> {
    let v = v.split('%').next().unwrap_or("");
    let mut out = Vec::new();
    for part in v.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                if let (Ok(a), Ok(b)) = (a.parse::<usize>(), b.parse::<usize>()) {
                    out.extend(a..=b);
                }
            }
            None => out.extend(part.parse::<usize>().ok()),
        }
    }
    out
}

/// Parses `scontrol show job -o ARRAY_ID`: one line per task (pending tasks may share a line).
pub fn parse_scontrol(job: &str, text: &str) -> Vec<TaskView> {
    let mut out = Vec::new();
    for line in text.lines() {
        let field = |k: &str| -> String {
            line.split_whitespace()
                .find_map(|w| w.strip_prefix(k))
                .unwrap_or("")
                .to_string()
        };
        let ids = field("ArrayTaskId=");
        for task in task_ids(&ids) {
            out.push(TaskView {
                job: job.to_string(),
                task,
                state: field("JobState="),
                exit_code: field("ExitCode="),
                reason: field("Reason="),
            });
        }
    }
    out
}

/// The scheduler's view of a submission's array, or why there is none.
fn scheduler_view(array_job: &str) -> Result<Vec<TaskView>, String> {
    let out = Command::new("scontrol")
        .args(["show", "job", "-o", array_job])
        .output()
        .map_err(|_| "scontrol is not here".to_string())?;
    if !out.status.success() {
        return Err(format!(
            "the scheduler no longer knows job {array_job} ({})",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(parse_scontrol(
        array_job,
        &String::from_utf8_lossy(&out.stdout),
    ))
}

/// State of one plain job (the merge job), as `JobState` or why unknown.
fn job_state(job: &str) -> String {
    match Command::new("scontrol")
        .args(["show", "job", "-o", job])
        .output()
    {
        Ok(o) if o.status.success() => {
            let t = String::from_utf8_lossy(&o.stdout);
            let f = |k: &str| {
                t.split_whitespace()
                    .find_map(|w| w.strip_prefix(k))
                    .unwrap_or("?")
                    .to_string()
            };
            let reason = f("Reason=");
            if reason == "None" || reason == "?" {
                f("JobState=")
            } else {
                format!("{} ({reason})", f("JobState="))
            }
        }
        _ => "unknown to the scheduler now".into(),
    }
}

const TASK_FAILED: [&str; 7] = [
    "FAILED",
    "TIMEOUT",
    "CANCELLED",
    "NODE_FAIL",
    "OUT_OF_MEMORY",
    "BOOT_FAIL",
    "DEADLINE",
];

/// Row of `silo status`.
#[derive(Serialize)]
struct PointRow {
    point: usize,
    dir: String,
    #[serde(flatten)]
    state: PointState,
    #[serde(skip_serializing_if = "Option::is_none")]
    task: Option<TaskView>,
    #[serde(skip_serializing_if = "Option::is_none")]
    log: Option<String>,
}

/// The points' rows, their task views folded in (a task that failed before its point wrote
/// anything makes the point failed).
fn status_rows(sw: &Sweep) -> (Vec<PointRow>, Vec<String>) {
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
fn experiment_sweep(dir: &Path) -> Result<(PathBuf, Sweep), String> {
    let root = experiment_root(dir)?;
    let sw = sweep_of(&root)?;
    Ok((root, sw))
}

pub fn status_cmd(a: StatusArgs) -> ExitCode {
    let (_, sw) = match experiment_sweep(&a.dir) {
        Ok(x) => x,
        Err(e) => {
            errln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let (rows, notes) = status_rows(&sw);
    let count = |w: &str| rows.iter().filter(|r| r.state.word() == w).count();
    let failed = count("failed");
    if a.format == "json" {
        let j = serde_json::json!({
            "experiment": sw.experiment,
            "root": sw.root,
            "points": rows,
            "notes": notes,
            "counts": {
                "completed": count("completed"), "running": count("running"),
                "interrupted": count("interrupted"), "failed": failed,
                "not_started": count("not started"),
            }
        });
        outln!("{}", serde_json::to_string_pretty(&j).unwrap_or_default());
    } else {
        outln!(
            "{} ({}): {} point{} — {} completed, {} running, {} interrupted, {} failed, {} not started",
            sw.experiment,
            sw.root.display(),
            sw.points,
            if sw.points == 1 { "" } else { "s" },
            count("completed"),
            count("running"),
            count("interrupted"),
            failed,
            count("not started")
        );
        for r in &rows {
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
            outln!("{}", line.trim_end());
            if matches!(r.state, PointState::Failed { .. })
                && let Some(l) = &r.log
            {
                outln!("              log: {l}");
            }
        }
        for n in &notes {
            outln!("  {n}");
        }
        let queued = rows.iter().any(|r| {
            r.task.as_ref().is_some_and(|t| {
                !t.state.starts_with("COMPLETED")
                    && !TASK_FAILED.iter().any(|s| t.state.starts_with(s))
            })
        });
        if !queued && (failed > 0 || count("interrupted") > 0 || count("not started") > 0) {
            let how = if sw.record.is_some() {
                format!("silo submit --resume {}", sw.root.display())
            } else {
                format!("silo run --resume {}", sw.root.display())
            };
            outln!("  to finish it: `{how}`");
        }
    }
    if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

pub fn collect_cmd(a: CollectArgs) -> ExitCode {
    let (root, sw) = match experiment_sweep(&a.dir) {
        Ok(x) => x,
        Err(e) => {
            errln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if sw.points == 1 {
        errln!(
            "{}: one point; its summary.parquet is the experiment's (nothing to merge)",
            root.display()
        );
        return match point_state(&root).0 {
            PointState::Completed => ExitCode::SUCCESS,
            s => {
                errln!("  it is {}", s.word());
                ExitCode::from(1)
            }
        };
    }
    // Not beside a whole-sweep `silo run`, which writes the same file.
    let _lock = match FolderLock::acquire(&root, Mode::Shared) {
        Ok(l) => l,
        Err(e) => {
            errln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut rows: Vec<(serde_json::Value, Summary)> = Vec::new();
    let mut missing = Vec::new();
    let mut bad = false;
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
                    && let Some(diff) = crate::run::plan_difference(&m["plan"], plan)
                {
                    errln!(
                        "error: {name} was run with another plan than the sweep's ({diff}); not collected"
                    );
                    bad = true;
                    continue;
                }
                match serde_json::from_value::<Summary>(m["summary"].clone()) {
                    Ok(s) => rows.push((m["plan"].clone(), s)),
                    Err(e) => {
                        errln!("error: {name}: its manifest has no readable summary ({e})");
                        bad = true;
                    }
                }
            }
            (s, _) => missing.push(format!("{name} ({})", s.word())),
        }
    }
    let path = root.join("summary.parquet");
    if rows.is_empty() {
        errln!(
            "error: no completed point in {} to collect (of {})",
            root.display(),
            sw.points
        );
        return ExitCode::from(1);
    }
    if let Err(e) = silo_io::write_sweep_summary_json(&path, &rows) {
        errln!("error: {e}");
        return ExitCode::from(1);
    }
    errln!(
        "collected {} of {} points of `{}` into {}",
        rows.len(),
        sw.points,
        sw.experiment,
        path.display()
    );
    if !missing.is_empty() {
        errln!(
            "  not complete: {}{}",
            missing
                .iter()
                .take(20)
                .cloned()
                .collect::<Vec<_>>()
                .join(", "),
            if missing.len() > 20 {
                format!(" and {} more", missing.len() - 20)
            } else {
                String::new()
            }
        );
    }
    // A Table I series (three heights or more): fit it, as `silo fit DIR` would.
    let mut heights: Vec<usize> = rows.iter().map(|(_, s)| s.grains).collect();
    heights.sort_unstable();
    heights.dedup();
    if !a.no_fit && heights.len() >= 3 {
        errln!(
            "  {} column heights: fitting Janssen's law (`silo fit`)",
            heights.len()
        );
        let code = crate::fit::fit_cmd(crate::fit::FitArgs::defaults(vec![root.clone()]));
        if code != ExitCode::SUCCESS {
            errln!("note: the fit did not succeed (above); the summary stands");
        }
    }
    if !missing.is_empty() || bad {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

/// The points of `all` in tasks of at most `k`, in order.
fn chunk(all: &[usize], k: usize) -> Vec<Vec<usize>> {
    all.chunks(k.max(1)).map(|c| c.to_vec()).collect()
}

/// Minimum `particle_steps_per_second` recorded by the completed points (on `backend`).
fn measured_rate(root: &Path, n: usize, backend: &str) -> Option<f64> {
    (0..n)
        .filter_map(|k| read_json(&point_dir(root, n, k).join("manifest.json")))
        .filter(|m| m["status"] == "completed" && m["backend"].as_str() == Some(backend))
        .filter(|m| m["ensemble"].is_null())
        .filter_map(|m| m["particle_steps_per_second"].as_f64())
        .filter(|r| r.is_finite() && *r > 0.0)
        .reduce(f64::min)
}

pub fn submit_cmd(a: SubmitArgs) -> ExitCode {
    match submit(a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            errln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn submit(a: SubmitArgs) -> Result<(), String> {
    if !a.slurm && !a.resume {
        return Err(
            "say which scheduler: `--slurm` (the only one for now). Under another, run the \
             slices yourself: `silo run FILE --points A..B --resume` (docs/cluster.md)"
                .into(),
        );
    }
    for s in &a.sbatch_args {
        if s.contains('\n') || s.contains('\r') {
            return Err(format!(
                "--sbatch-arg `{}` holds a line break",
                s.escape_debug()
            ));
        }
    }
    if a.points_per_task == Some(0) {
        return Err("--points-per-task must be at least 1".into());
    }
    if a.max_parallel == Some(0) {
        return Err("--max-parallel must be at least 1".into());
    }
    if a.threads == Some(0) {
        return Err(
            "--threads must be at least 1 on a cluster (a task's CPUs are asked for)".into(),
        );
    }
    if let Some(r) = a.rate
        && !(r.is_finite() && r > 0.0)
    {
        return Err(format!(
            "--rate {r} is not a positive number of particle-steps per second"
        ));
    }
    let exe = std::env::current_exe()
        .map_err(|e| format!("cannot tell where the silo binary is: {e}"))?;
    let (mut rec, todo) = if a.resume {
        let (root, sw) = experiment_sweep(&a.file)?;
        let source = sw
            .source
            .clone()
            .ok_or_else(|| format!("{} does not name its .silo file", root.display()))?;
        let mut rec = match sw.record.clone() {
            Some(r) => r,
            None => new_record(
                &source,
                &sw.overrides,
                Some(&sw.experiment),
                root.parent(),
                &a,
            )?,
        };
        if !a.sets.is_empty() && a.sets != rec.overrides {
            return Err(format!(
                "--set cannot change a submitted sweep (its overrides: {:?}); submit into another --out",
                rec.overrides
            ));
        }
        merge_options(&mut rec.options, &a);
        let mut todo = Vec::new();
        let mut running = Vec::new();
        for (k, row) in status_rows(&sw).0.into_iter().enumerate() {
            match row.state {
                PointState::Completed => {}
                PointState::Running { .. } => running.push(k),
                _ => todo.push(k),
            }
        }
        if !running.is_empty() {
            errln!(
                "note: points {} are running now; they are left to their tasks",
                points_spec(&running)
            );
        }
        if todo.is_empty() {
            errln!(
                "nothing to resubmit: every point of {} is completed or running",
                root.display()
            );
            return Ok(());
        }
        (rec, todo)
    } else {
        let rec = new_record(
            &a.file.to_string_lossy(),
            &a.sets,
            a.experiment.as_deref(),
            a.out.as_deref(),
            &a,
        )?;
        let root = Path::new(&rec.root);
        if root.join(RECORD).exists()
            || root.join("manifest.json").exists()
            || std::fs::read_dir(root).is_ok_and(|r| {
                r.filter_map(|e| e.ok()).any(|e| {
                    e.file_name().to_string_lossy().starts_with("point_")
                        && e.path().join("manifest.json").exists()
                })
            })
        {
            return Err(format!(
                "{} already holds results: `silo submit --resume {}` completes them; \
                 or give another --out",
                root.display(),
                root.display()
            ));
        }
        let todo = (0..rec.points).collect();
        (rec, todo)
    };
    let root = PathBuf::from(&rec.root);
    let tasks = chunk(&todo, rec.options.points_per_task);
    let plans: Vec<Plan> = rec
        .plans
        .iter()
        .map(|p| serde_json::from_value(p.clone()).map_err(|e| format!("recorded plan: {e}")))
        .collect::<Result<_, _>>()?;
    let measured = measured_rate(&root, rec.points, &rec.options.backend);
    let time = match &rec.options.time {
        Some(t) => t.clone(),
        None => tasks
            .iter()
            .map(|t| {
                let ps: Vec<&Plan> = t.iter().map(|&k| &plans[k]).collect();
                time_limit(&ps, &rec.options, measured)
            })
            .max_by_key(|t| slurm_minutes(t))
            .unwrap_or_else(|| "00:10:00".into()),
    };
    let script = array_script(&rec, &tasks, &time, &exe);
    let merge = collect_script(&rec, &exe);
    if a.dry_run {
        errln!(
            "dry run: {} point{} in an array of {} task{} (time limit {time} each{}); nothing submitted",
            todo.len(),
            if todo.len() == 1 { "" } else { "s" },
            tasks.len(),
            if tasks.len() == 1 { "" } else { "s" },
            if rec.options.time.is_some() {
                ""
            } else if rec.options.rate.is_some() {
                ", from --rate"
            } else if measured.is_some() {
                ", from the rate its completed points measured"
            } else {
                ", from the documented rates"
            }
        );
        outln!("{script}");
        outln!("# ---- merge job, submitted with --dependency=afterany:<array job>\n{merge}");
        return Ok(());
    }
    let slurm_dir = root.join("slurm");
    std::fs::create_dir_all(&slurm_dir)
        .map_err(|e| format!("cannot create {}: {e}", slurm_dir.display()))?;
    let n = rec.submissions.len();
    let array_path = slurm_dir.join(format!("array-{n}.sh"));
    let collect_path = slurm_dir.join(format!("collect-{n}.sh"));
    for (p, s) in [(&array_path, &script), (&collect_path, &merge)] {
        silo_io::write_atomic(p, s.as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
    }
    // Recorded before submitting, so a crash in between leaves the folder resumable.
    write_record(&rec)?;
    let array_job = sbatch(&[], &array_path, &root)?;
    let dep = format!("--dependency=afterany:{array_job}");
    let collect_job = match sbatch(&[dep], &collect_path, &root) {
        Ok(id) => Some(id),
        Err(e) => {
            errln!(
                "warning: the merge job was not submitted ({e}); run `silo collect {}` when the array is over",
                root.display()
            );
            None
        }
    };
    rec.submissions.push(Submission {
        array_job: array_job.clone(),
        collect_job: collect_job.clone(),
        submitted_unix_s: now_s(),
        tasks: tasks.clone(),
        time_limit: time.clone(),
        array_script: array_path.display().to_string(),
        collect_script: collect_path.display().to_string(),
    });
    write_record(&rec)?;
    errln!(
        "submitted `{}`: {} point{} as array job {array_job} ({} task{}, {time} each{}), merge job {}",
        rec.experiment,
        todo.len(),
        if todo.len() == 1 { "" } else { "s" },
        tasks.len(),
        if tasks.len() == 1 { "" } else { "s" },
        rec.options
            .max_parallel
            .map(|p| format!(", {p} at a time"))
            .unwrap_or_default(),
        collect_job.as_deref().unwrap_or("none")
    );
    errln!(
        "  follow it with `silo status {}`; scripts in {}",
        root.display(),
        slurm_dir.display()
    );
    outln!("{}", root.display());
    Ok(())
}

fn slurm_minutes(t: &str) -> u64 {
    // D-HH:MM:SS, HH:MM:SS, MM:SS, MM (as written by slurm_time or a user).
    let (d, rest) = match t.split_once('-') {
        Some((d, r)) => (d.parse::<u64>().unwrap_or(0), r),
        None => (0, t),
    };
    let f: Vec<u64> = rest.split(':').map(|x| x.parse().unwrap_or(0)).collect();
    let m = match f.len() {
        3 => f[0] * 60 + f[1],
        2 if d > 0 => f[0] * 60 + f[1],
        2 => f[0],
        1 if d > 0 => f[0] * 60,
        1 => f[0],
        _ => 0,
    };
    d * 1440 + m
}

fn merge_options(o: &mut Options, a: &SubmitArgs) {
    if let Some(k) = a.points_per_task {
        o.points_per_task = k;
    }
    if a.max_parallel.is_some() {
        o.max_parallel = a.max_parallel;
    }
    if a.partition.is_some() {
        o.partition = a.partition.clone();
    }
    if a.account.is_some() {
        o.account = a.account.clone();
    }
    if a.time.is_some() {
        o.time = a.time.clone();
    }
    if a.rate.is_some() {
        o.rate = a.rate;
    }
    if a.gpus_per_task.is_some() {
        o.gpus_per_task = a.gpus_per_task;
    }
    if let Some(t) = a.threads {
        o.threads = t;
    }
    if let Some(b) = &a.backend {
        o.backend = b.clone();
    } else if a.gpus_per_task.is_some_and(|g| g > 0) {
        o.backend = "cuda".into();
    }
    if let Some(c) = a.checkpoint_every {
        o.checkpoint_every = c;
    }
    if !a.sbatch_args.is_empty() {
        o.sbatch_args = a.sbatch_args.clone();
    }
}

/// Checks `source` and makes the record of a new submission of its experiment.
fn new_record(
    source: &str,
    sets: &[String],
    experiment: Option<&str>,
    out: Option<&Path>,
    a: &SubmitArgs,
) -> Result<Record, String> {
    let checked = check_with(source, &FsLoader, sets);
    if checked.has_errors() {
        for d in &checked.diagnostics {
            errln!("{}", checked.sources.render_human(d));
        }
        return Err(format!("{source} has errors; nothing was submitted"));
    }
    if checked.library {
        return Err(format!(
            "no experiment in {source} (a file without an `experiment {{ … }}` block is a library)"
        ));
    }
    let names: Vec<&str> = checked
        .experiments
        .iter()
        .map(|e| e.name.as_str())
        .collect();
    let e = match experiment {
        Some(x) => checked
            .experiments
            .iter()
            .find(|e| e.name == x)
            .ok_or_else(|| {
                format!(
                    "no experiment `{x}` in {source}; its experiments are: {}",
                    names.join(", ")
                )
            })?,
        None if checked.experiments.len() == 1 => &checked.experiments[0],
        None => {
            return Err(format!(
                "{source} has {} experiments ({}): submit one at a time with --experiment NAME",
                names.len(),
                names.join(", ")
            ));
        }
    };
    if Path::new(&e.name).components().count() != 1 {
        return Err(format!(
            "experiment name `{}` is not a plain folder name",
            e.name
        ));
    }
    let out = absolute(out.unwrap_or(Path::new("results")));
    let mut o = Options {
        points_per_task: 1,
        threads: 1,
        backend: "cpu".into(),
        checkpoint_every: 200_000,
        ..Options::default()
    };
    merge_options(&mut o, a);
    Ok(Record {
        silo_version: env!("CARGO_PKG_VERSION").into(),
        source: absolute(Path::new(source)).to_string_lossy().into_owned(),
        experiment: e.name.clone(),
        overrides: sets.to_vec(),
        root: out.join(&e.name).to_string_lossy().into_owned(),
        points: e.plans.len(),
        options: o,
        submissions: Vec::new(),
        plans: e
            .plans
            .iter()
            .map(|p| serde_json::to_value(p).map_err(|e| e.to_string()))
            .collect::<Result<_, _>>()?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_lists_round_trip_through_the_spec() {
        for pts in [vec![0], vec![0, 1, 2, 3], vec![1, 3, 4, 5, 9], vec![2, 7]] {
            let spec = points_spec(&pts);
            assert_eq!(crate::run::parse_points(&spec, 10).unwrap(), pts, "{spec}");
        }
        assert_eq!(points_spec(&[1, 3, 4, 5, 9]), "1,3..=5,9");
    }

    #[test]
    fn scontrol_lines_give_one_view_per_task() {
        let text = "JobId=12 ArrayJobId=11 ArrayTaskId=1 JobName=x JobState=FAILED Reason=NonZeroExitCode Dependency=(null) ExitCode=3:0 DerivedExitCode=0:0\n\
                    JobId=11 ArrayJobId=11 ArrayTaskId=2-4%2 JobName=x JobState=PENDING Reason=JobArrayTaskLimit ExitCode=0:0 DerivedExitCode=0:0\n";
        let v = parse_scontrol("11", text);
        assert_eq!(v.len(), 4);
        assert_eq!(
            (v[0].task, v[0].state.as_str(), v[0].exit_code.as_str()),
            (1, "FAILED", "3:0")
        );
        assert_eq!(v.iter().map(|t| t.task).collect::<Vec<_>>(), [1, 2, 3, 4]);
        assert_eq!(v[3].reason, "JobArrayTaskLimit");
        assert_eq!(task_ids("1,3-4"), [1, 3, 4]);
    }

    #[test]
    fn slurm_times_are_minutes_rounded_up() {
        assert_eq!(slurm_time(59.0), "00:01:00");
        assert_eq!(slurm_time(3601.0), "01:01:00");
        assert_eq!(slurm_time(90000.0), "1-01:00:00");
        for t in ["00:01:00", "01:01:00", "1-01:00:00"] {
            assert_eq!(slurm_time(slurm_minutes(t) as f64 * 60.0), t);
        }
        assert_eq!(slurm_minutes("90"), 90);
    }

    #[test]
    fn quoting_survives_bash() {
        for s in ["plain", "a b", "it's", "grains.count=[1, 2]", "$HOME", ""] {
            let out = Command::new("bash")
                .arg("-c")
                .arg(format!("printf %s {}", shell_quote(s)))
                .output()
                .unwrap();
            assert_eq!(String::from_utf8_lossy(&out.stdout), s);
        }
    }
}
