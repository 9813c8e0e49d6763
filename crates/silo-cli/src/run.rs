//! `silo run`: the arguments, progress bars and exit codes around `silo_runner::run_experiment`.

use clap::ValueEnum;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use silo_dem::FailureClass;
use silo_runner::{Reporter, RunError, RunOptions, SweepOutcome, run_experiment};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

/// Where the points step.
#[derive(Clone, Copy, ValueEnum, PartialEq, Eq, Debug)]
pub enum BackendArg {
    /// CUDA when a GPU is present, else the CPU.
    Auto,
    /// The CPU.
    Cpu,
    /// An NVIDIA GPU.
    Cuda,
}

/// Progress display.
#[derive(Clone, Copy, ValueEnum, PartialEq, Eq, Debug)]
pub enum ProgressArg {
    /// Bars at a terminal (not under CI), plain lines otherwise.
    Auto,
    /// Bars.
    Always,
    /// Plain lines.
    Never,
}

/// Options of `silo run`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// The .silo file (or, with --resume, a results folder to continue).
    pub file: PathBuf,
    /// Output folder (default: results/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// auto (CUDA when a GPU is present), cpu or cuda.
    #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
    pub backend: BackendArg,
    /// CPU threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Progress display: auto, always (bars), never (plain lines).
    #[arg(long, value_enum, default_value_t = ProgressArg::Auto)]
    pub progress: ProgressArg,
    /// Only this sweep point (0-based).
    #[arg(long, conflicts_with = "points")]
    pub point: Option<usize>,
    /// Only these sweep points (0-based): `K`, `A..B` (B excluded), `A..=B`, or a comma list of
    /// those, e.g. `0..4,9`. A slice writes only its points' folders, never the sweep's
    /// `summary.parquet` (slices run side by side, as a job array does); `silo collect DIR`
    /// merges the points. On CUDA the slice's fresh points run as one ensemble.
    #[arg(long, value_name = "LIST")]
    pub points: Option<String>,
    /// Only this experiment.
    #[arg(long)]
    pub experiment: Option<String>,
    /// Continue from the checkpoints in the output folder: finished points are kept,
    /// interrupted ones continue where their last checkpoint left them.
    #[arg(long)]
    pub resume: bool,
    /// Steps between checkpoints (0: none). A checkpoint holds the full state.
    #[arg(long, default_value_t = 200_000)]
    pub checkpoint_every: u64,
    /// Sweep points stepped together as one ensemble (silos side by side in one set of GPU
    /// arrays and launches; each point keeps its own stages, probes, hooks and outputs, and
    /// its results are bitwise those it has alone). 0: automatic — on CUDA, all points
    /// that share a time step, up to 4 million grains a group; on the CPU, one at a time.
    /// K: at most K points a group. 1: one point at a time. On CUDA no group holds more
    /// grains than 80 % of a GPU's free memory holds. Points resumed from a checkpoint run
    /// one at a time.
    #[arg(long, default_value_t = 0)]
    pub ensemble: usize,
    /// Override a key, `let`, stage setting or sweep axis (repeatable), e.g.
    /// `--set seed=1..=4 --set grains.count=400 --set stage.lower.duration=1.5s`. Checked like
    /// the file itself and recorded in each manifest (`overrides`); `--resume DIR` reapplies them.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// GPUs to spread the sweep over on CUDA (default: every visible one; `CUDA_VISIBLE_DEVICES`
    /// applies first): a count (`--gpus 2`: the first two) or device ordinals (`--gpus 0,2`;
    /// one alone: `--gpus 1,`). Each GPU runs its own ensembles, the longest first to whichever
    /// is free; a point's results are the same whichever GPU ran it. A GPU that fails takes
    /// no more points and the others finish the sweep.
    #[arg(long, value_name = "N|LIST", value_parser = silo_runner::Gpus::parse)]
    pub gpus: Option<silo_runner::Gpus>,
}

impl RunArgs {
    /// The runner's options (the low-level half of the arguments).
    fn options(&self) -> RunOptions {
        RunOptions {
            out: self.out.clone(),
            backend: match self.backend {
                BackendArg::Auto => silo_runner::Backend::Auto,
                BackendArg::Cpu => silo_runner::Backend::Cpu,
                BackendArg::Cuda => silo_runner::Backend::Cuda,
            },
            threads: self.threads,
            points: self
                .point
                .map(|k| k.to_string())
                .or_else(|| self.points.clone()),
            experiment: self.experiment.clone(),
            resume: self.resume,
            checkpoint_every: self.checkpoint_every,
            ensemble: self.ensemble,
            sets: self.sets.clone(),
            gpus: self.gpus.clone().unwrap_or_default(),
        }
    }
}

/// The exit code of a point that failed so (docs/outputs.md).
pub fn failure_code(class: Option<FailureClass>) -> u8 {
    match class {
        None | Some(FailureClass::Simulation) => 1,
        Some(FailureClass::Hook) => 3,
        Some(FailureClass::Output) => 4,
        Some(FailureClass::Device) => 5,
    }
}

/// The terminal: lines on stderr (above the bars), the results folder on stdout, a bar for
/// the sweep (by particle-steps) above one for the stage that runs.
struct Terminal {
    multi: Option<MultiProgress>,
    sweep: Mutex<Option<ProgressBar>>,
    stage: Mutex<Option<ProgressBar>>,
    stop: Arc<AtomicBool>,
}

fn style(template: &str) -> ProgressStyle {
    ProgressStyle::with_template(template)
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ")
}

impl Reporter for Terminal {
    fn say(&self, line: &str) {
        match &self.multi {
            Some(m) => m.suspend(|| errln!("{line}")),
            None => errln!("{line}"),
        }
    }
    fn results(&self, root: &Path) {
        outln!("results: {}", root.display());
    }
    fn sweep_started(&self, points: usize, particle_steps: u64) {
        let Some(m) = &self.multi else { return };
        if points < 2 {
            return;
        }
        let b = m.add(ProgressBar::new(particle_steps.max(1)));
        b.set_style(style(
            "   sweep [{bar:30}] {msg}  ETA {eta} (by particle-steps)",
        ));
        b.set_message(format!("0/{points} points"));
        b.tick();
        if let Ok(mut s) = self.sweep.lock() {
            *s = Some(b);
        }
    }
    fn point_done(&self, particle_steps: u64, done: usize, points: usize) {
        if let Ok(s) = self.sweep.lock()
            && let Some(b) = s.as_ref()
        {
            b.inc(particle_steps);
            b.set_message(format!("{done}/{points} points"));
        }
    }
    fn sweep_ended(&self) {
        if let Ok(mut s) = self.sweep.lock() {
            *s = None;
        }
    }
    fn stage_started(&self, stage: &str, total: u64, open_ended: bool) {
        let Some(m) = &self.multi else { return };
        let b = m.add(ProgressBar::new(total.min(u64::MAX / 8)));
        b.set_style(style(if open_ended {
            "{prefix:>8} [{bar:30}] {pos}/{len} steps  {msg}  ETA ≤ {eta} (ends on its condition, maybe sooner)"
        } else {
            "{prefix:>8} [{bar:30}] {pos}/{len} steps  {msg}  ETA {eta}"
        }));
        b.set_prefix(stage.to_string());
        if let Ok(mut s) = self.stage.lock()
            && let Some(old) = s.replace(b)
        {
            old.finish_and_clear();
        }
    }
    fn stage_progress(&self, done: u64, time: f64, rate: f64) {
        if let Ok(s) = self.stage.lock()
            && let Some(b) = s.as_ref()
        {
            b.set_position(done);
            b.set_message(format!("t = {time:.4} s  {rate:.2e} particle-steps/s"));
        }
    }
    fn point_stepped(&self) {
        if let Ok(mut s) = self.stage.lock()
            && let Some(b) = s.take()
        {
            b.finish_and_clear();
        }
    }
    fn progress_line(&self, line: &str) {
        if self.multi.is_none() {
            errln!("{line}");
        }
    }
    fn interrupted(&self) -> bool {
        let stop = self.stop.load(Ordering::Relaxed);
        if stop {
            crate::signals::announce();
        }
        stop
    }
}

/// `silo run`.
pub fn run_file(a: RunArgs) -> ExitCode {
    let stop = match crate::signals::install() {
        Ok(s) => s,
        Err(e) => {
            errln!("error: cannot install the signal handlers: {e}");
            return ExitCode::from(2);
        }
    };
    let plain = match a.progress {
        ProgressArg::Always => false,
        ProgressArg::Never => true,
        ProgressArg::Auto => !std::io::stderr().is_terminal() || std::env::var_os("CI").is_some(),
    };
    let term = Terminal {
        multi: (!plain).then(MultiProgress::new),
        sweep: Mutex::new(None),
        stage: Mutex::new(None),
        stop,
    };
    let outcome = run_experiment(&a.file, &a.options(), &term);
    let code = match outcome {
        Ok(o) => exit_code(&o),
        Err(RunError::Check { file, diagnostics }) => {
            for d in &diagnostics {
                errln!("{d}");
            }
            errln!("error: {} has errors; nothing was run", file.display());
            1
        }
        Err(e) => {
            errln!("error: {e}");
            2
        }
    };
    if let Some(code) = crate::signals::exit_code() {
        errln!("stopped by a signal: resume with `silo run --resume DIR`");
        ExitCode::from(code)
    } else {
        ExitCode::from(code)
    }
}

/// 0, or the largest exit code of the failed points' classes (docs/outputs.md); 4 when the
/// sweep's summary could not be written.
fn exit_code(o: &SweepOutcome) -> u8 {
    let mut code = 0;
    for p in o.unfinished() {
        code = code.max(match &p.result {
            Ok(s) => failure_code(s.failure),
            Err(e) => failure_code(e.class),
        });
    }
    if o.experiments.iter().any(|e| e.summary.is_err()) {
        code = code.max(4);
    }
    code
}
