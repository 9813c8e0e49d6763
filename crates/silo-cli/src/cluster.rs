//! `silo submit`, `silo status` and `silo collect`: arguments and terminal output around
//! `silo_runner::slurm`, `silo_runner::status` and `silo_runner::collect` (docs/cluster.md).

use silo_runner::collect::{CollectError, collect};
use silo_runner::slurm::{SubmitOutcome, SubmitRequest, submit};
use silo_runner::status::{Counts, experiment_sweep, render, status_rows};
use std::path::PathBuf;
use std::process::ExitCode;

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
    /// Particle-steps per second one task sustains (one of its GPUs, with --gpus-per-task:
    /// the task's time is its slowest GPU's share), for the default time limit (default: the
    /// slowest rate measured by completed points of this sweep, else a documented figure).
    #[arg(long)]
    pub rate: Option<f64>,
    /// GPUs per task; the tasks then run on CUDA (unless --backend says otherwise), and each
    /// task's `silo run` spreads its points over all of them (Slurm binds them through
    /// CUDA_VISIBLE_DEVICES).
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

pub fn status_cmd(a: StatusArgs) -> ExitCode {
    let (_, sw) = match experiment_sweep(&a.dir) {
        Ok(x) => x,
        Err(e) => {
            errln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let (rows, notes) = status_rows(&sw);
    let c = Counts::of(&rows);
    let failed = c.failed;
    if a.format == "json" {
        let j = serde_json::json!({
            "experiment": sw.experiment,
            "root": sw.root,
            "points": rows,
            "notes": notes,
            "counts": c,
        });
        outln!("{}", serde_json::to_string_pretty(&j).unwrap_or_default());
    } else {
        out!("{}", render(&sw, &rows, &notes));
    }
    if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

impl SubmitArgs {
    fn request(&self) -> SubmitRequest {
        SubmitRequest {
            file: self.file.clone(),
            out: self.out.clone(),
            experiment: self.experiment.clone(),
            sets: self.sets.clone(),
            points_per_task: self.points_per_task,
            max_parallel: self.max_parallel,
            partition: self.partition.clone(),
            account: self.account.clone(),
            time: self.time.clone(),
            rate: self.rate,
            gpus_per_task: self.gpus_per_task,
            threads: self.threads,
            backend: self.backend.clone(),
            checkpoint_every: self.checkpoint_every,
            sbatch_args: self.sbatch_args.clone(),
            dry_run: self.dry_run,
            resume: self.resume,
        }
    }
}

/// Says a line on stderr.
pub struct Stderr;

impl silo_runner::Reporter for Stderr {
    fn say(&self, line: &str) {
        errln!("{line}");
    }
}

/// `silo submit`.
pub fn submit_cmd(a: SubmitArgs) -> ExitCode {
    if !a.slurm && !a.resume {
        errln!(
            "error: say which scheduler: `--slurm` (the only one for now). Under another, run the \
             slices yourself: `silo run FILE --points A..B --resume` (docs/cluster.md)"
        );
        return ExitCode::from(2);
    }
    match submit(&a.request(), &Stderr) {
        Ok(o) => {
            for line in o.summary() {
                errln!("{line}");
            }
            match o {
                SubmitOutcome::DryRun {
                    array_script,
                    collect_script,
                    ..
                } => {
                    outln!("{array_script}");
                    outln!(
                        "# ---- merge job, submitted with --dependency=afterany:<array job>\n{collect_script}"
                    );
                }
                SubmitOutcome::Submitted { root, .. } => outln!("{}", root.display()),
                SubmitOutcome::NothingToDo { .. } => {}
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            errln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

/// `silo collect`.
pub fn collect_cmd(a: CollectArgs) -> ExitCode {
    let c = match collect(&a.dir) {
        Ok(c) => c,
        Err(e) => {
            errln!("error: {e}");
            return ExitCode::from(match e {
                CollectError::Folder(_) | CollectError::Locked(_) => 2,
                CollectError::NothingComplete { .. } | CollectError::Write(_) => 1,
            });
        }
    };
    for line in c.summary() {
        errln!("{line}");
    }
    if c.single.is_some() {
        return if c.complete() {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        };
    }
    // A Table I series (three heights or more): fit it, as `silo fit DIR` would.
    if !a.no_fit && c.heights >= 3 {
        errln!(
            "  {} column heights: fitting Janssen's law (`silo fit`)",
            c.heights
        );
        let code = crate::fit::fit_cmd(crate::fit::FitArgs::defaults(vec![c.root.clone()]));
        if code != ExitCode::SUCCESS {
            errln!("note: the fit did not succeed (above); the summary stands");
        }
    }
    if c.complete() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}
