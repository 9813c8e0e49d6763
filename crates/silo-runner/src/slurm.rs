//! Sweeps on a cluster: a sweep as one Slurm job array plus a dependent merge job
//! (`silo submit --slurm`), the scheduler's view of its tasks (`scontrol`), and the scripts.
//!
//! Nothing here schedules or runs anything itself: each array task is a plain
//! `silo run FILE --points SLICE --resume` into the sweep's folder, so results are those of
//! `silo run` on one machine, byte for byte, and any scheduler (or a shell loop) can run the
//! same slices. The record of what was submitted is `submit.json` in the experiment's folder.

use crate::layout::{RECORD, point_dir};
use crate::manifest::Manifest;
use crate::points::points_spec;
use crate::report::Reporter;
use crate::status::{PointState, experiment_sweep, status_rows};
use serde::{Deserialize, Serialize};
use silo_lang::{FsLoader, check_with};
use silo_plan::{CPU_RATE_PER_THREAD, GPU_RATE_ENSEMBLE, GPU_STEP_SECONDS, Plan};
use std::path::{Path, PathBuf};
use std::process::Command;

/// What to submit: `silo submit`'s options, one for one.
#[derive(Debug, Clone, Default)]
pub struct SubmitRequest {
    /// The .silo file; with `resume`, the experiment's results folder instead.
    pub file: PathBuf,
    /// Output root, as for a run (default `results/`).
    pub out: Option<PathBuf>,
    /// Only this experiment of the file (needed when it has several).
    pub experiment: Option<String>,
    /// `KEY=VALUE` overrides.
    pub sets: Vec<String>,
    /// Sweep points per array task (default 1).
    pub points_per_task: Option<usize>,
    /// Array tasks running at once.
    pub max_parallel: Option<usize>,
    /// Slurm partition.
    pub partition: Option<String>,
    /// Slurm account.
    pub account: Option<String>,
    /// Time limit per task, in Slurm's format.
    pub time: Option<String>,
    /// Particle-steps per second one task sustains, for the default time limit.
    pub rate: Option<f64>,
    /// GPUs per task (the tasks then run on CUDA unless `backend` says otherwise).
    pub gpus_per_task: Option<u32>,
    /// CPU threads per task.
    pub threads: Option<usize>,
    /// `cpu` or `cuda`.
    pub backend: Option<String>,
    /// Steps between checkpoints in the tasks.
    pub checkpoint_every: Option<u64>,
    /// More `#SBATCH` lines, verbatim.
    pub sbatch_args: Vec<String>,
    /// Write out the scripts; submit nothing, write nothing.
    pub dry_run: bool,
    /// Resubmit the points of a submitted sweep that are not completed.
    pub resume: bool,
}

/// Where a dry run's time limit comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeFrom {
    /// `--time`.
    Given,
    /// `--rate`.
    Rate,
    /// The rate the sweep's completed points measured.
    Measured,
    /// The documented rates.
    Documented,
}

/// What [`submit`] did.
#[derive(Debug, Clone)]
pub enum SubmitOutcome {
    /// Every point of the sweep is completed or running.
    NothingToDo {
        /// The experiment's folder.
        root: PathBuf,
    },
    /// The scripts, not submitted.
    DryRun {
        /// Points to run.
        points: usize,
        /// Array tasks.
        tasks: usize,
        /// Time limit per task.
        time: String,
        /// Where that limit comes from.
        time_from: TimeFrom,
        /// The array's batch script.
        array_script: String,
        /// The merge job's batch script.
        collect_script: String,
    },
    /// Submitted.
    Submitted {
        /// The experiment.
        experiment: String,
        /// Points submitted.
        points: usize,
        /// Array tasks.
        tasks: usize,
        /// Time limit per task.
        time: String,
        /// Tasks at once, if limited.
        max_parallel: Option<usize>,
        /// The array job's id.
        array_job: String,
        /// The merge job's id, if it was accepted.
        collect_job: Option<String>,
        /// The experiment's folder.
        root: PathBuf,
        /// Where the scripts are.
        slurm_dir: PathBuf,
    },
}

/// What was submitted, kept as `submit.json` beside the points.
#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct Record {
    /// The silo version that submitted.
    pub silo_version: String,
    /// The .silo file (absolute).
    pub source: String,
    /// The experiment.
    pub experiment: String,
    /// The `--set` overrides.
    pub overrides: Vec<String>,
    /// The experiment's folder (absolute).
    pub root: String,
    /// Sweep points in the experiment.
    pub points: usize,
    /// The scheduler options.
    pub options: Options,
    /// One entry per `silo submit` (the first, then each `--resume`).
    pub submissions: Vec<Submission>,
    /// The submitted plans, one per point (CGS), as `silo plan --json` prints them.
    pub plans: Vec<serde_json::Value>,
}

/// The scheduler options of a submission.
#[derive(Serialize, Deserialize, Clone, Debug, Default)]
#[allow(missing_docs)]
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
#[allow(missing_docs)]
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
/// rates), twice over plus 10 minutes. A CUDA task of G GPUs (`--gpus-per-task`) spreads its
/// points over them as `silo run` does (`silo_plan::partition_by_cost`): its time is that of
/// the slowest GPU's share, `rate` then being one GPU's.
fn time_limit(plans: &[&Plan], o: &Options, measured: Option<f64>) -> String {
    let owned: Vec<Plan> = plans.iter().map(|&p| p.clone()).collect();
    let cuda = o.backend == "cuda";
    let gpus = if cuda {
        o.gpus_per_task.unwrap_or(1).max(1) as usize
    } else {
        1
    };
    // One GPU-time rule for every case: a given rate (no lone-step bound: the rate is what a
    // task sustains) is the slowest share at that rate; the CPU is one "device" at its rate.
    let secs = if let Some(r) = o.rate.or(measured) {
        silo_plan::gpu_seconds_at(&owned, gpus, r, 0.0)
    } else if cuda {
        silo_plan::gpu_seconds_at(&owned, gpus, GPU_RATE_ENSEMBLE, GPU_STEP_SECONDS)
    } else {
        let rate = CPU_RATE_PER_THREAD * (o.threads.max(1) as f64).powf(0.8);
        silo_plan::gpu_seconds_at(&owned, 1, rate, 0.0)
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

impl SubmitOutcome {
    /// What happened, in lines for people (the command line prints them on stderr; the scripts
    /// of a dry run and the folder of a submission are its stdout).
    pub fn summary(&self) -> Vec<String> {
        let s = |n: usize| if n == 1 { "" } else { "s" };
        match self {
            SubmitOutcome::NothingToDo { root } => vec![format!(
                "nothing to resubmit: every point of {} is completed or running",
                root.display()
            )],
            SubmitOutcome::DryRun {
                points,
                tasks,
                time,
                time_from,
                ..
            } => {
                let from = match time_from {
                    TimeFrom::Given => "",
                    TimeFrom::Rate => ", from --rate",
                    TimeFrom::Measured => ", from the rate its completed points measured",
                    TimeFrom::Documented => ", from the documented rates",
                };
                vec![format!(
                    "dry run: {points} point{} in an array of {tasks} task{} (time limit {time} each{from}); nothing submitted",
                    s(*points),
                    s(*tasks)
                )]
            }
            SubmitOutcome::Submitted {
                experiment,
                points,
                tasks,
                time,
                max_parallel,
                array_job,
                collect_job,
                root,
                slurm_dir,
            } => vec![
                format!(
                    "submitted `{experiment}`: {points} point{} as array job {array_job} ({tasks} task{}, {time} each{}), merge job {}",
                    s(*points),
                    s(*tasks),
                    max_parallel
                        .map(|p| format!(", {p} at a time"))
                        .unwrap_or_default(),
                    collect_job.as_deref().unwrap_or("none")
                ),
                format!(
                    "  follow it with `silo status {}`; scripts in {}",
                    root.display(),
                    slurm_dir.display()
                ),
            ],
        }
    }
}

/// Runs `sbatch --parsable ARGS SCRIPT`; the job id.
pub fn sbatch(args: &[String], script: &Path, cwd: &Path) -> Result<String, String> {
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

/// One array task as the scheduler sees it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TaskView {
    /// The array job's id.
    pub job: String,
    /// The task's index in the array.
    pub task: usize,
    /// `JobState` (PENDING, RUNNING, COMPLETED, FAILED …).
    pub state: String,
    /// `ExitCode` (`code:signal`).
    pub exit_code: String,
    /// `Reason`.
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
pub fn scheduler_view(array_job: &str) -> Result<Vec<TaskView>, String> {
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
pub fn job_state(job: &str) -> String {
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

/// Task states that end a task without its work done.
pub const TASK_FAILED: [&str; 7] = [
    "FAILED",
    "TIMEOUT",
    "CANCELLED",
    "NODE_FAIL",
    "OUT_OF_MEMORY",
    "BOOT_FAIL",
    "DEADLINE",
];

/// The submit record of an experiment's folder, if `silo submit` made one.
pub fn read_record(root: &Path) -> Result<Option<Record>, String> {
    let p = root.join(RECORD);
    if !p.exists() {
        return Ok(None);
    }
    let bytes = std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))?;
    serde_json::from_slice(&bytes)
        .map(Some)
        .map_err(|e| format!("{} is damaged: {e}", p.display()))
}

/// Writes the submit record (atomically).
pub fn write_record(rec: &Record) -> Result<(), String> {
    let p = Path::new(&rec.root).join(RECORD);
    let bytes = serde_json::to_vec_pretty(rec).map_err(|e| e.to_string())?;
    silo_io::write_atomic(&p, &bytes).map_err(|e| format!("cannot write {}: {e}", p.display()))
}

/// The points of `all` in tasks of at most `k`, in order.
fn chunk(all: &[usize], k: usize) -> Vec<Vec<usize>> {
    all.chunks(k.max(1)).map(|c| c.to_vec()).collect()
}

/// Minimum `particle_steps_per_second` recorded by the completed points (on `backend`).
pub fn measured_rate(root: &Path, n: usize, backend: &str) -> Option<f64> {
    (0..n)
        .filter_map(|k| Manifest::read(&point_dir(root, n, k)).ok().flatten())
        .filter(|m| m.status.is_completed() && m.backend.as_deref() == Some(backend))
        .filter(|m| m.ensemble.as_ref().is_none_or(|e| e.is_null()))
        .filter_map(|m| m.particle_steps_per_second)
        .filter(|r| r.is_finite() && *r > 0.0)
        .reduce(f64::min)
}

/// Submits (or, with `dry_run`, only writes out) a sweep as a Slurm job array plus a dependent
/// merge job; with `resume`, the points of a submitted sweep's folder that are not completed.
/// Notes go to `reporter`.
pub fn submit(a: &SubmitRequest, reporter: &dyn Reporter) -> Result<SubmitOutcome, String> {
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
                a,
                reporter,
            )?,
        };
        if !a.sets.is_empty() && a.sets != rec.overrides {
            return Err(format!(
                "--set cannot change a submitted sweep (its overrides: {:?}); submit into another --out",
                rec.overrides
            ));
        }
        merge_options(&mut rec.options, a);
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
            reporter.say(&format!(
                "note: points {} are running now; they are left to their tasks",
                points_spec(&running)
            ));
        }
        if todo.is_empty() {
            return Ok(SubmitOutcome::NothingToDo { root });
        }
        (rec, todo)
    } else {
        let rec = new_record(
            &a.file.to_string_lossy(),
            &a.sets,
            a.experiment.as_deref(),
            a.out.as_deref(),
            a,
            reporter,
        )?;
        let root = Path::new(&rec.root);
        if crate::layout::is_experiment(root) {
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
        let time_from = if rec.options.time.is_some() {
            TimeFrom::Given
        } else if rec.options.rate.is_some() {
            TimeFrom::Rate
        } else if measured.is_some() {
            TimeFrom::Measured
        } else {
            TimeFrom::Documented
        };
        return Ok(SubmitOutcome::DryRun {
            points: todo.len(),
            tasks: tasks.len(),
            time,
            time_from,
            array_script: script,
            collect_script: merge,
        });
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
            reporter.say(&format!(
                "warning: the merge job was not submitted ({e}); run `silo collect {}` when the array is over",
                root.display()
            ));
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
    Ok(SubmitOutcome::Submitted {
        experiment: rec.experiment.clone(),
        points: todo.len(),
        tasks: tasks.len(),
        time,
        max_parallel: rec.options.max_parallel,
        array_job,
        collect_job,
        root,
        slurm_dir,
    })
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

fn merge_options(o: &mut Options, a: &SubmitRequest) {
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
    a: &SubmitRequest,
    reporter: &dyn Reporter,
) -> Result<Record, String> {
    let checked = check_with(source, &FsLoader, sets);
    if checked.has_errors() {
        for d in &checked.diagnostics {
            reporter.say(&checked.sources.render_human(d));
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

    /// A CUDA task of two GPUs gets about half the time of one for the same points (its
    /// slowest GPU's share), at the documented rates and at a given rate; the CPU ignores
    /// GPUs.
    #[test]
    fn a_task_of_several_gpus_is_timed_by_its_slowest_share() {
        // Many small points: the ensemble rate, not the longest point alone, sets the time.
        let plans: Vec<Plan> = (0..400).map(|k| Plan::paper(2_000, k + 1)).collect();
        let refs: Vec<&Plan> = plans.iter().collect();
        let o = |backend: &str, gpus: Option<u32>, rate: Option<f64>| Options {
            backend: backend.into(),
            gpus_per_task: gpus,
            rate,
            threads: 1,
            ..Options::default()
        };
        let minutes = |o: &Options| slurm_minutes(&time_limit(&refs, o, None)) as f64 - 10.0;
        for rate in [None, Some(1e9)] {
            let (one, two) = (
                minutes(&o("cuda", Some(1), rate)),
                minutes(&o("cuda", Some(2), rate)),
            );
            assert!(
                (two / one - 0.5).abs() < 0.05,
                "{rate:?}: {one} and {two} min"
            );
        }
        assert_eq!(
            time_limit(&refs, &o("cpu", Some(2), None), None),
            time_limit(&refs, &o("cpu", None, None), None)
        );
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
