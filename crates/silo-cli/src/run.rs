//! `silo run`: every sweep point of a checked file, stage after stage, into Parquet.

use crate::lock::{FolderLock, Mode};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use silo_dem::report;
use silo_dem::run::{Checkpointer, Progress, RunState, Sink, Summary, run_from};
use silo_dem::{Backend, CpuBackend, CpuGroup, Group, Lockstep, Model, Snapshot, init};
use silo_io::{ParquetSink, write_atomic, write_sweep_summary};
use silo_lang::{FsLoader, check_with};
use silo_plan::Plan;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// The experiment's `run.log` while a run writes into it: what the terminal shows, without the
/// bars — plain progress lines, notes, stage starts, timings and each point's summary — as
/// `log.lammps` is for LAMMPS. Appended to, one header line per invocation.
static RUN_LOG: std::sync::Mutex<Option<std::fs::File>> = std::sync::Mutex::new(None);

/// Appends `line` to the open run log (if any); a log that cannot be written is dropped with
/// one warning, never failing the run.
fn log_line(line: &str) {
    use std::io::Write;
    if let Ok(mut g) = RUN_LOG.lock()
        && let Some(f) = g.as_mut()
        && let Err(e) = writeln!(f, "{line}")
    {
        *g = None;
        errln!("warning: run.log can no longer be written ({e}); the run goes on");
    }
}

/// Opens `path` as the run log (appending), with a header naming this invocation.
fn open_log(path: &Path) {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path);
    match file {
        Ok(f) => {
            if let Ok(mut g) = RUN_LOG.lock() {
                *g = Some(f);
            }
            let args: Vec<String> = std::env::args().collect();
            log_line(&format!(
                "== silo {} at unix time {:.0}, pid {}: {}",
                env!("CARGO_PKG_VERSION"),
                now(),
                std::process::id(),
                args.join(" ")
            ));
        }
        Err(e) => errln!("warning: cannot open {} ({e}); no run log", path.display()),
    }
}

fn close_log() {
    if let Ok(mut g) = RUN_LOG.lock() {
        *g = None;
    }
}

/// `eprintln!` that also goes to the run log.
macro_rules! say {
    ($($t:tt)*) => {{
        let line = format!($($t)*);
        errln!("{line}");
        log_line(&line);
    }};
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
    #[arg(long, default_value = "auto", value_parser = ["auto", "cpu", "cuda"])]
    pub backend: String,
    /// CPU threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Progress display: auto, always (bars), never (plain lines).
    #[arg(long, default_value = "auto", value_parser = ["auto", "always", "never"])]
    pub progress: String,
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
    /// 1: one point at a time. Points resumed from a checkpoint run one at a time.
    #[arg(long, default_value_t = 0)]
    pub ensemble: usize,
    /// Override a key, `let`, stage setting or sweep axis (repeatable), e.g.
    /// `--set seed=1..=4 --set grains.count=400 --set stage.lower.duration=1.5s`. Checked like
    /// the file itself and recorded in each manifest (`overrides`); `--resume DIR` reapplies them.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

/// Most grains in one ensemble group when `--ensemble 0` (automatic).
const AUTO_GROUP_GRAINS: usize = 4_000_000;

/// Writes `checkpoint.json` (plan, driver state, full backend snapshot, sink state) atomically.
struct Ckpt {
    path: PathBuf,
    plan: serde_json::Value,
    every: u64,
    next: u64,
    /// Step of the last checkpoint this run saved.
    saved_at: Option<u64>,
}

impl Checkpointer for Ckpt {
    fn due(&mut self, step: u64) -> bool {
        self.every > 0 && step >= self.next
    }
    fn save(
        &mut self,
        state: &RunState,
        backend: &dyn Backend,
        sink: &dyn Sink,
    ) -> silo_dem::Result<()> {
        let j = serde_json::json!({
            "version": 1,
            "plan": self.plan,
            "state": state,
            "snapshot": backend.download()?,
            "sink": sink.save_state()?,
        });
        let bytes = serde_json::to_vec(&j).map_err(ckpt_err)?;
        write_atomic(&self.path, &bytes).map_err(ckpt_err)?;
        self.next = backend.step() + self.every;
        self.saved_at = Some(backend.step());
        Ok(())
    }
    fn at_stage_start(&self) -> bool {
        self.every > 0
    }
    fn failed(
        &mut self,
        error: &silo_dem::DemError,
        backend: &dyn Backend,
    ) -> silo_dem::Result<()> {
        // checkpoint.json is the last good state; beside it, the state the error left, to
        // inspect (which grain, where), never to resume from.
        let path = self.path.with_file_name("failure.json");
        let j = serde_json::json!({
            "error": error.to_string(),
            "step": backend.step(),
            "last_good_checkpoint_step": self.saved_at,
            "snapshot": backend.download().ok(),
        });
        let bytes = serde_json::to_vec(&j).map_err(ckpt_err)?;
        write_atomic(&path, &bytes).map_err(ckpt_err)
    }
}

/// A checkpoint or failure record that cannot be encoded or written (write_atomic's errors
/// name the file and the bytes).
fn ckpt_err(e: impl std::error::Error + Send + Sync + 'static) -> silo_dem::DemError {
    silo_dem::DemError::Checkpoint(silo_dem::Cause::new(e))
}

struct Bars {
    /// The point's folder, for the run log.
    label: String,
    multi: Option<MultiProgress>,
    bar: Option<ProgressBar>,
    plain: bool,
    stage: String,
    /// Settle stages: their bar's total is the time limit; they may end sooner.
    settles: Vec<String>,
    last: Instant,
    started: Instant,
    grains: usize,
    stop: Arc<AtomicBool>,
    /// Show nothing (the other points of an ensemble: the first one's bar stands for all).
    quiet: bool,
    /// Hook log lines: how many were printed, and how many dropped since the last one printed.
    logged: u64,
    dropped: u64,
    last_log: Instant,
}

/// Hook `log()` lines printed in full before the rate limit starts.
const LOG_BURST: u64 = 50;
/// Afterwards, at most one line per this many seconds (the others are counted, not printed).
const LOG_INTERVAL_S: f64 = 1.0;

impl Bars {
    fn print(&self, line: &str) {
        match &self.bar {
            Some(b) => b.suspend(|| say!("{line}")),
            None => say!("{line}"),
        }
    }
}

impl Drop for Bars {
    fn drop(&mut self) {
        if self.dropped > 0 {
            self.print(&format!(
                "  hook: ({} more log lines not shown: at most one per second after the first {LOG_BURST})",
                self.dropped
            ));
        }
    }
}

impl Progress for Bars {
    fn update(&mut self, stage: &str, done: u64, total: u64, time: f64) {
        if self.quiet {
            return;
        }
        let rate =
            self.grains as f64 * done as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
        if stage != self.stage {
            log_line(&format!(
                "  {}: stage `{stage}` running, t = {time:.4} s",
                self.label
            ));
            self.stage = stage.to_string();
            self.started = Instant::now();
            if let Some(b) = &self.bar {
                b.finish_and_clear();
            }
            if !self.plain {
                let b = ProgressBar::new(total.min(u64::MAX / 8));
                let b = match &self.multi {
                    Some(m) => m.add(b),
                    None => b,
                };
                let template = if self.settles.iter().any(|s| s == stage) {
                    "{prefix:>8} [{bar:30}] {pos}/{len} steps  {msg}  ETA ≤ {eta} (ends on its condition, maybe sooner)"
                } else {
                    "{prefix:>8} [{bar:30}] {pos}/{len} steps  {msg}  ETA {eta}"
                };
                b.set_style(
                    ProgressStyle::with_template(template)
                        .unwrap_or_else(|_| ProgressStyle::default_bar())
                        .progress_chars("=> "),
                );
                b.set_prefix(stage.to_string());
                self.bar = Some(b);
            }
        }
        if let Some(b) = &self.bar {
            b.set_position(done);
            b.set_message(format!("t = {time:.4} s  {rate:.2e} particle-steps/s"));
        }
        if self.last.elapsed().as_secs_f64() > 10.0 {
            self.last = Instant::now();
            let line = format!(
                "  {stage}: {done}/{total} steps, t = {time:.4} s, {rate:.2e} particle-steps/s"
            );
            if self.plain {
                say!("{line}");
            } else {
                log_line(&line);
            }
        }
    }
    fn log(&mut self, line: &str) {
        // A hook that logs every step must not flood the terminal (or a Slurm log).
        if self.logged >= LOG_BURST && self.last_log.elapsed().as_secs_f64() < LOG_INTERVAL_S {
            self.dropped += 1;
            return;
        }
        let note = match self.dropped {
            0 => String::new(),
            n => format!("  ({n} log lines not shown since the last)"),
        };
        self.print(&format!("  hook: {line}{note}"));
        self.logged += 1;
        self.dropped = 0;
        self.last_log = Instant::now();
    }
    fn interrupted(&self) -> bool {
        let stop = self.stop.load(Ordering::Relaxed);
        if stop {
            crate::signals::announce();
        }
        stop
    }
}

fn make_backend(
    kind: &str,
    model: Model,
    start: &Snapshot,
    threads: usize,
) -> Result<Box<dyn Backend>, String> {
    match kind {
        "cpu" => Ok(Box::new(
            CpuBackend::new(model, start, threads).map_err(|e| e.to_string())?,
        )),
        "cuda" => Ok(Box::new(
            silo_cuda::CudaBackend::new(model, start)
                .map_err(|e| format!("{e} (use --backend cpu to run without a GPU)"))?,
        )),
        _ => match silo_cuda::device_available() {
            Ok(_) => make_backend("cuda", model, start, threads),
            Err(why) => {
                // Once per run, not once per point.
                static SAID: AtomicBool = AtomicBool::new(false);
                if !SAID.swap(true, Ordering::Relaxed) {
                    say!("note: running on the CPU ({why})");
                }
                make_backend("cpu", model, start, threads)
            }
        },
    }
}

fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// `silo run --resume DIR`: DIR is a results folder (an experiment's, or one point's); its
/// manifests name the `.silo` file and the output root they came from.
fn resume_target(dir: &Path) -> Result<(PathBuf, PathBuf, Option<String>, Vec<String>), String> {
    let mut manifest = dir.join("manifest.json");
    if !manifest.exists() {
        let mut points: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| format!("{}: {e}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path().join("manifest.json")))
            .filter(|p| p.exists())
            .collect();
        points.sort();
        manifest = points.into_iter().next().ok_or_else(|| {
            format!(
                "{} holds no manifest.json: not a silo results folder",
                dir.display()
            )
        })?;
    }
    let m: serde_json::Value = serde_json::from_slice(
        &std::fs::read(&manifest).map_err(|e| format!("{}: {e}", manifest.display()))?,
    )
    .map_err(|e| format!("{}: {e}", manifest.display()))?;
    let source = m["source"]
        .as_str()
        .ok_or_else(|| format!("{} does not name its .silo file", manifest.display()))?;
    let out = m["out"]
        .as_str()
        .ok_or_else(|| format!("{} does not name its output folder", manifest.display()))?;
    let sets = m["overrides"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|v| v.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default();
    Ok((
        PathBuf::from(source),
        PathBuf::from(out),
        m["plan"]["name"].as_str().map(String::from),
        sets,
    ))
}

pub fn run_file(mut a: RunArgs) -> ExitCode {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if a.threads > cores {
        say!(
            "warning: --threads {} is more than the {cores} cores this process may use; using {cores}",
            a.threads
        );
        a.threads = cores;
    }
    if a.file.is_dir() {
        if !a.resume {
            say!(
                "error: {} is a folder: give a .silo file, or `--resume` to continue the run in that folder",
                a.file.display()
            );
            return ExitCode::from(2);
        }
        match resume_target(&a.file) {
            Ok((file, out, experiment, sets)) => {
                say!("resuming {} into {}", file.display(), out.display());
                if !sets.is_empty() && a.sets.is_empty() {
                    say!("  with the run's overrides: --set {}", sets.join(" --set "));
                    a.sets = sets;
                }
                a.file = file;
                a.out = Some(out);
                a.experiment = a.experiment.or(experiment);
            }
            Err(e) => {
                say!("error: {e}");
                return ExitCode::from(2);
            }
        }
    }
    let checked = check_with(&a.file.to_string_lossy(), &FsLoader, &a.sets);
    if checked.has_errors() {
        for d in &checked.diagnostics {
            say!("{}", checked.sources.render_human(d));
        }
        say!("error: {} has errors; nothing was run", a.file.display());
        return ExitCode::from(1);
    }
    let stop = match crate::signals::install() {
        Ok(s) => s,
        Err(e) => {
            say!("error: cannot install the signal handlers: {e}");
            return ExitCode::from(2);
        }
    };
    let plain = match a.progress.as_str() {
        "always" => false,
        "never" => true,
        _ => !std::io::stderr().is_terminal() || std::env::var_os("CI").is_some(),
    };
    let gpu = match a.backend.as_str() {
        "cuda" => {
            // Refused before any folder is made.
            if let Err(why) = silo_cuda::device_available() {
                say!(
                    "error: --backend cuda, but no GPU can be used here ({why}); nothing was \
                     run: use --backend cpu (or auto)"
                );
                return ExitCode::from(2);
            }
            true
        }
        "auto" => silo_cuda::device_available().is_ok(),
        _ => false,
    };
    if checked.library {
        say!(
            "error: no experiment in {}; did you mean to import it? (a file without an \
             `experiment {{ … }}` block is a library: `import \"{}\"` from an experiment)",
            a.file.display(),
            a.file.display()
        );
        return ExitCode::from(2);
    }
    if let Some(x) = a.experiment.as_deref()
        && !checked.experiments.iter().any(|e| e.name == x)
    {
        let names: Vec<&str> = checked
            .experiments
            .iter()
            .map(|e| e.name.as_str())
            .collect();
        say!(
            "error: no experiment `{x}` in {}; its experiments are: {}",
            a.file.display(),
            names.join(", ")
        );
        return ExitCode::from(2);
    }
    // A point this machine cannot hold is refused before anything runs: the kernel's OOM
    // killer would end the whole sweep mid-run, without a word in the run's files.
    if !gpu && let Some(msg) = memory_refusal(&checked.experiments, &a) {
        say!("error: {msg}");
        return ExitCode::from(2);
    }
    // The exit code so far: 0, or the largest of the failed points' (docs/outputs.md).
    let mut failed: u8 = 0;
    for e in &checked.experiments {
        if a.experiment.as_deref().is_some_and(|x| x != e.name) {
            continue;
        }
        // Results stay below --out whatever the names (experiment names are identifiers).
        if Path::new(&e.name).components().count() != 1
            || !matches!(
                Path::new(&e.name).components().next(),
                Some(std::path::Component::Normal(_))
            )
        {
            say!(
                "error: experiment name `{}` is not a plain folder name; nothing was run",
                e.name
            );
            return ExitCode::from(2);
        }
        if let Some(o) = a.out.as_deref().filter(|o| o.exists() && !o.is_dir()) {
            say!(
                "error: --out {} is a file, not a folder: give a folder (made if missing); nothing was run",
                o.display()
            );
            return ExitCode::from(2);
        }
        let root = a
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("results"))
            .join(&e.name);
        let slice = a.point.is_some() || a.points.is_some();
        let spec = a.point.map(|k| k.to_string()).or_else(|| a.points.clone());
        let points: Vec<usize> = match spec.as_deref().map(|s| parse_points(s, e.plans.len())) {
            None => (0..e.plans.len()).collect(),
            Some(Ok(p)) => p,
            Some(Err(why)) => {
                say!(
                    "error: {why} (experiment `{}` has {} sweep point{}: 0..{})",
                    e.name,
                    e.plans.len(),
                    if e.plans.len() == 1 { "" } else { "s" },
                    e.plans.len()
                );
                return ExitCode::from(2);
            }
        };
        let mut rows: Vec<(Plan, Summary)> = Vec::new();
        // With bars: one for the sweep above one per stage.
        let multi = (!plain).then(MultiProgress::new);
        // The sweep bar counts particle-steps (settle stages at their limit), not points:
        // points grow from hundreds to thousands of grains, so a point count would mislead the
        // ETA. It is drawn at once, before the first point has finished.
        let price = |k: usize| crate::cost(std::slice::from_ref(&e.plans[k])).1.max(1.0) as u64;
        let sweep_total: u64 = points.iter().map(|&k| price(k)).sum();
        let mut points_done = 0usize;
        let sweep_bar = multi.as_ref().filter(|_| points.len() > 1).map(|m| {
            let b = m.add(ProgressBar::new(sweep_total.max(1)));
            b.set_style(
                ProgressStyle::with_template(
                    "   sweep [{bar:30}] {msg}  ETA {eta} (by particle-steps)",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            b.set_message(format!("0/{} points", points.len()));
            b.tick();
            b
        });
        let dir_of = |k: usize| {
            if e.plans.len() == 1 {
                root.clone()
            } else {
                root.join(format!("point_{k:04}"))
            }
        };
        // One writer per folder (crate::lock): the whole experiment, or these points of it.
        let locks = if !slice || e.plans.len() == 1 {
            FolderLock::acquire(&root, Mode::Exclusive).map(|l| vec![l])
        } else {
            FolderLock::acquire(&root, Mode::Shared).and_then(|l| {
                let mut held = vec![l];
                for &k in &points {
                    held.push(FolderLock::acquire(&dir_of(k), Mode::Exclusive)?);
                }
                Ok(held)
            })
        };
        let _locks = match locks {
            Ok(l) => l,
            Err(msg) => {
                say!("error: {msg}");
                return ExitCode::from(2);
            }
        };
        open_log(&root.join("run.log"));
        let announce = |n: usize, k: usize| {
            let plan = &e.plans[k];
            let line = format!(
                "{} point {}/{} ({}): {} grains, seed {} → {}",
                e.name,
                n + 1,
                points.len(),
                describe(plan),
                plan.grains.count,
                plan.seed,
                dir_of(k).display()
            );
            match &multi {
                Some(m) => m.suspend(|| say!("{line}")),
                None => say!("{line}"),
            }
        };
        let mut report = |k: usize, result: Result<Summary, PointError>, failed: &mut u8| {
            points_done += 1;
            if let Some(b) = &sweep_bar {
                b.inc(price(k));
                b.set_message(format!("{points_done}/{} points", points.len()));
            }
            match result {
                Ok(s) => {
                    let stress = if s.base_stress_samples == 0 {
                        "σ_zz(base) n/a (no wall_forces samples)".to_string()
                    } else {
                        format!(
                            "σ_zz(base) = {:.4e} ± {:.1e} dyn/cm (block sem, n_eff = {:.0} of {})",
                            s.base_stress,
                            s.base_stress_stderr,
                            s.base_stress_n_eff,
                            s.base_stress_samples
                        )
                    };
                    say!(
                        "  {}: {stress}, height {:.2} cm, ρ_b = {:.3} g/cm², {}",
                        dir_of(k).display(),
                        s.column_height,
                        s.bulk_density,
                        s.status
                    );
                    if s.status != "completed" {
                        let code = s.failure.map_or(1, |c| c.exit_code());
                        *failed = (*failed).max(code);
                    }
                    rows.push((e.plans[k].clone(), s));
                }
                Err(e) => {
                    say!("error: {}", e.msg);
                    *failed = (*failed).max(e.code);
                }
            }
        };
        // With --resume, a point with a checkpoint continues alone; fresh ones may group.
        let fresh = |k: usize| !(a.resume && dir_of(k).join("checkpoint.json").exists());
        let groups = ensemble_groups(&e.plans, &points, &a, gpu, &fresh);
        let mut n = 0;
        for group in groups {
            if group.len() == 1 {
                let k = group[0];
                announce(n, k);
                n += 1;
                let result = run_point(
                    &e.plans[k],
                    &dir_of(k),
                    &a,
                    plain,
                    stop.clone(),
                    multi.clone(),
                );
                report(k, result, &mut failed);
            } else {
                for &k in &group {
                    announce(n, k);
                    n += 1;
                }
                let dirs: Vec<PathBuf> = group.iter().map(|&k| dir_of(k)).collect();
                let plans: Vec<&Plan> = group.iter().map(|&k| &e.plans[k]).collect();
                let results = run_group(&plans, &dirs, &a, gpu, plain, stop.clone(), multi.clone());
                for (&k, result) in group.iter().zip(results) {
                    report(k, result, &mut failed);
                }
            }
            if stop.load(Ordering::Relaxed) {
                break;
            }
        }
        if slice && e.plans.len() > 1 {
            say!(
                "points {} ran as a slice: merge the sweep's points with `silo collect {}`",
                spec.as_deref().unwrap_or_default(),
                root.display()
            );
        } else if e.plans.len() > 1 && !rows.is_empty() {
            let p = root.join("summary.parquet");
            if let Err(err) = write_sweep_summary(&p, &rows) {
                say!("error: {err}");
                failed = failed.max(4);
            } else {
                say!("sweep summary: {}", p.display());
            }
        }
        // Never name a folder where nothing was written.
        if points
            .iter()
            .any(|&k| dir_of(k).join("manifest.json").exists())
        {
            outln!("results: {}", root.display());
            log_line(&format!("results: {}", root.display()));
        }
        close_log();
    }
    if let Some(code) = crate::signals::exit_code() {
        say!("stopped by a signal: resume with `silo run --resume DIR`");
        ExitCode::from(code)
    } else if failed > 0 {
        ExitCode::from(failed)
    } else {
        ExitCode::SUCCESS
    }
}

/// Memory this process may use [bytes] and where that figure comes from: physical memory and
/// swap (`/proc/meminfo`), or its control group's limit when lower (cgroup v2 `memory.max`, v1
/// `memory.limit_in_bytes`, of its group or any group above it, as under Slurm or in a
/// container). None where neither can be read.
pub(crate) fn memory_limit() -> Option<(f64, String)> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok();
    let mut best = meminfo
        .as_deref()
        .and_then(meminfo_bytes)
        .map(|b| (b, "memory and swap, /proc/meminfo".to_string()));
    let cgroup = std::fs::read_to_string("/proc/self/cgroup").unwrap_or_default();
    for (root, path, file) in cgroup_memory_files(&cgroup) {
        // The limit may sit on an ancestor (Slurm: on the job, above the step and the task).
        let own = Path::new(root).join(path.trim_start_matches('/'));
        for dir in own.ancestors().take_while(|d| d.starts_with(root)) {
            let f = dir.join(file);
            if let Some(max) = std::fs::read_to_string(&f)
                .ok()
                .as_deref()
                .and_then(cgroup_max)
                && best.as_ref().is_none_or(|(b, _)| max < *b)
            {
                best = Some((max, format!("its control group's limit, {}", f.display())));
            }
        }
    }
    best
}

/// MemTotal + SwapTotal of a `/proc/meminfo` text [bytes].
fn meminfo_bytes(text: &str) -> Option<f64> {
    let field = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(':'))
            .and_then(|v| v.trim().strip_suffix("kB")?.trim().parse::<f64>().ok())
    };
    Some((field("MemTotal")? + field("SwapTotal").unwrap_or(0.0)) * 1024.0)
}

/// From `/proc/self/cgroup`: (hierarchy root, group path, limit file) for the cgroup v2 group
/// (`0::PATH`) and the v1 memory controller's group (`N:memory:PATH`, or a list naming memory).
fn cgroup_memory_files(text: &str) -> Vec<(&'static str, &str, &'static str)> {
    let mut out = Vec::new();
    for l in text.lines() {
        if let Some(p) = l.strip_prefix("0::") {
            out.push(("/sys/fs/cgroup", p, "memory.max"));
        } else if let Some((ctrl, p)) = l.split_once(':').and_then(|(_, r)| r.split_once(':'))
            && ctrl.split(',').any(|c| c == "memory")
        {
            out.push(("/sys/fs/cgroup/memory", p, "memory.limit_in_bytes"));
        }
    }
    out
}

/// A cgroup limit [bytes]; None for `max` (v2's no limit) or anything unreadable (v1's "no
/// limit" is a huge number, which memory and swap undercut).
fn cgroup_max(text: &str) -> Option<f64> {
    text.trim().parse::<u64>().ok().map(|b| b as f64)
}

/// Why `silo run` refuses (CPU backend): the largest point to run needs more memory than this
/// process may use (`silo_plan::RESIDENT_BYTES_PER_GRAIN`, the estimate of the checker's W0305).
fn memory_refusal(experiments: &[silo_lang::Lowered], a: &RunArgs) -> Option<String> {
    let (limit, source) = memory_limit()?;
    let spec = a.point.map(|k| k.to_string()).or_else(|| a.points.clone());
    let mut worst: Option<(f64, String)> = None;
    for e in experiments {
        if a.experiment.as_deref().is_some_and(|x| x != e.name) {
            continue;
        }
        let points: Vec<usize> = match spec.as_deref() {
            None => (0..e.plans.len()).collect(),
            // A bad list is reported by the run itself.
            Some(s) => parse_points(s, e.plans.len()).unwrap_or_default(),
        };
        for k in points {
            let n = e.plans[k].grains.count;
            let need = n as f64 * silo_plan::RESIDENT_BYTES_PER_GRAIN;
            if need > limit && worst.as_ref().is_none_or(|(w, _)| need > *w) {
                let which = if e.plans.len() == 1 {
                    format!("experiment `{}`", e.name)
                } else {
                    format!("point {k} of `{}` ({})", e.name, describe(&e.plans[k]))
                };
                worst = Some((need, format!("{which} has {n} grains")));
            }
        }
    }
    let (need, which) = worst?;
    let gib = |b: f64| b / (1u64 << 30) as f64;
    Some(format!(
        "{which}: about {:.1} GiB of memory on the CPU ({:.0} B a grain), more than the {:.1} GiB \
         this process may use ({source}); nothing was run: run fewer grains, on a machine with \
         more memory, or with --backend cuda on a GPU that holds them",
        gib(need),
        silo_plan::RESIDENT_BYTES_PER_GRAIN,
        gib(limit)
    ))
}

fn describe(p: &Plan) -> String {
    if p.point.is_empty() {
        "no sweep".into()
    } else {
        p.point
            .iter()
            .map(|(k, v)| format!("{k} = {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Which points run together: groups of points sharing a time step, in point order, when an
/// ensemble applies (see `--ensemble`); otherwise one point a group.
/// `gpu`: whether the run's points go to CUDA.
/// `fresh(k)`: whether point `k` starts afresh (one resumed from a checkpoint runs alone).
fn ensemble_groups(
    plans: &[Plan],
    points: &[usize],
    a: &RunArgs,
    gpu: bool,
    fresh: &dyn Fn(usize) -> bool,
) -> Vec<Vec<usize>> {
    let alone = || points.iter().map(|&k| vec![k]).collect();
    if points.len() < 2 || a.ensemble == 1 || (a.ensemble == 0 && !gpu) {
        return alone();
    }
    let mut groups: Vec<(f64, Vec<usize>, usize)> = Vec::new();
    for &k in points {
        if !fresh(k) {
            groups.push((f64::NAN, vec![k], 0)); // NaN: no later point joins it
            continue;
        }
        let p = &plans[k];
        let dt = p.integrator.dt;
        let fits = |g: &(f64, Vec<usize>, usize)| {
            g.0 == dt
                && if a.ensemble == 0 {
                    g.2 + p.grains.count <= AUTO_GROUP_GRAINS
                } else {
                    g.1.len() < a.ensemble
                }
        };
        match groups.iter_mut().rev().find(|g| fits(g)) {
            Some(g) => {
                g.1.push(k);
                g.2 += p.grains.count;
            }
            None => groups.push((dt, vec![k], p.grains.count)),
        }
    }
    groups.into_iter().map(|g| g.1).collect()
}

/// The points of a `--points` list (`K`, `A..B`, `A..=B`, comma-separated) of an experiment
/// with `n` points: sorted, each once. Refuses empty ranges, points out of range, bad syntax.
pub fn parse_points(spec: &str, n: usize) -> Result<Vec<usize>, String> {
    let bad = |part: &str, why: &str| format!("--points `{spec}`: `{part}` {why}");
    let num = |part: &str, t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|_| bad(part, "is not a point number, `A..B` or `A..=B`"))
    };
    let mut out = Vec::new();
    for part in spec.split(',') {
        let part = part.trim();
        if part.is_empty() {
            return Err(bad(part, "is empty (a stray comma?)"));
        }
        let (lo, hi) = if let Some((a, b)) = part.split_once("..=") {
            (num(part, a)?, num(part, b)?)
        } else if let Some((a, b)) = part.split_once("..") {
            let b = num(part, b)?;
            if b == 0 {
                return Err(bad(part, "is an empty range"));
            }
            (num(part, a)?, b - 1)
        } else {
            let k = num(part, part)?;
            (k, k)
        };
        if lo > hi {
            return Err(bad(part, "is an empty range"));
        }
        if hi >= n {
            return Err(bad(part, &format!("reaches point {hi}, out of range")));
        }
        out.extend(lo..=hi);
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// Where two plans (as JSON) differ, as `key: old → new`; `None` when they are the same plan.
/// A hook's `origin` (the `file:line` it was read from, which depends on how the file was
/// named on the command line) is not part of the plan's identity: its source is; nor is
/// `point_meta` (how the tables type the sweep coordinates).
pub(crate) fn plan_difference(old: &serde_json::Value, new: &serde_json::Value) -> Option<String> {
    fn strip(v: &serde_json::Value) -> serde_json::Value {
        // Through `Plan`, so fields added since the checkpoint was written take their defaults.
        let mut v = serde_json::from_value::<Plan>(v.clone())
            .ok()
            .and_then(|p| serde_json::to_value(p).ok())
            .unwrap_or_else(|| v.clone());
        if let Some(hooks) = v.get_mut("hooks").and_then(|h| h.as_array_mut()) {
            for h in hooks {
                if let Some(o) = h.as_object_mut() {
                    o.remove("origin");
                }
            }
        }
        // How the sweep coordinates are typed in the tables changes no result (and plans
        // checkpointed before it existed lack it).
        if let Some(o) = v.as_object_mut() {
            o.remove("point_meta");
        }
        v
    }
    fn first_diff(a: &serde_json::Value, b: &serde_json::Value, path: &str) -> Option<String> {
        use serde_json::Value::{Array, Object};
        match (a, b) {
            (Object(x), Object(y)) => {
                let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
                keys.sort();
                keys.dedup();
                keys.into_iter().find_map(|k| {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    match (x.get(k), y.get(k)) {
                        (Some(u), Some(v)) => first_diff(u, v, &p),
                        (u, v) => Some(format!("{p}: {} → {}", show(u), show(v))),
                    }
                })
            }
            (Array(x), Array(y)) if x.len() == y.len() => x
                .iter()
                .zip(y)
                .enumerate()
                .find_map(|(i, (u, v))| first_diff(u, v, &format!("{path}[{i}]"))),
            _ if a == b => None,
            _ => Some(format!("{path}: {} → {}", show(Some(a)), show(Some(b)))),
        }
    }
    fn show(v: Option<&serde_json::Value>) -> String {
        match v {
            None => "(absent)".into(),
            Some(v) => {
                let s = v.to_string();
                if s.chars().count() > 60 {
                    format!("{}…", s.chars().take(60).collect::<String>())
                } else {
                    s
                }
            }
        }
    }
    first_diff(&strip(old), &strip(new), "")
}

/// A point ready to run: its model, where it starts, and what it resumes.
struct Prepared {
    model: Model,
    plan_json: serde_json::Value,
    ckpt_path: PathBuf,
    resume: Option<(RunState, String)>,
    start: Snapshot,
}

/// Reads a point's checkpoint when resuming. `Ok(Err(summary))`: the point had finished.
fn prepare(plan: &Plan, dir: &Path, a: &RunArgs) -> Result<Result<Prepared, Summary>, String> {
    let model = Model::from_plan(plan).map_err(|e| e.to_string())?;
    let plan_json = serde_json::to_value(plan).map_err(|e| e.to_string())?;
    let ckpt_path = dir.join("checkpoint.json");
    let mut resume: Option<(RunState, Snapshot, String)> = None;
    if a.resume && ckpt_path.exists() {
        let bytes =
            std::fs::read(&ckpt_path).map_err(|e| format!("{}: {e}", ckpt_path.display()))?;
        let j: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| format!("{} is not a valid checkpoint: {e}", ckpt_path.display()))?;
        if let Some(diff) = plan_difference(&j["plan"], &plan_json) {
            return Err(format!(
                "{} was written for a different plan (the .silo file changed: {diff}): run \
                 without --resume, or into another --out",
                ckpt_path.display()
            ));
        }
        let state: RunState = serde_json::from_value(j["state"].clone())
            .map_err(|e| format!("checkpoint state: {e}"))?;
        let snap_check: Snapshot = serde_json::from_value(j["snapshot"].clone())
            .map_err(|e| format!("checkpoint snapshot: {e}"))?;
        if state.stage < plan.stages.len() {
            silo_dem::run::validate_resume(plan, &state, &snap_check).map_err(|why| {
                format!(
                    "{} cannot be resumed: {why}; the file is damaged or was edited — run \
                     without --resume to start this point afresh",
                    ckpt_path.display()
                )
            })?;
        }
        if state.stage >= plan.stages.len() {
            let m: serde_json::Value = serde_json::from_slice(
                &std::fs::read(dir.join("manifest.json")).unwrap_or_default(),
            )
            .unwrap_or_default();
            say!("  already completed: {}", dir.display());
            return serde_json::from_value(m["summary"].clone())
                .map(Err)
                .map_err(|e| format!("{}: no summary in manifest.json: {e}", dir.display()));
        }
        let snap = snap_check;
        say!(
            "  resuming from step {} (stage `{}`)",
            snap.step,
            plan.stages[state.stage].name
        );
        resume = Some((
            state,
            snap,
            j["sink"].as_str().unwrap_or_default().to_string(),
        ));
    }
    let (start, resume) = match resume {
        Some((state, snap, sink)) => (snap, Some((state, sink))),
        None => (
            init::initial_snapshot(plan).map_err(|e| e.to_string())?,
            None,
        ),
    };
    Ok(Ok(Prepared {
        model,
        plan_json,
        ckpt_path,
        resume,
        start,
    }))
}

/// Why a point did not give a summary: the message for the terminal and the exit code of its
/// class (docs/outputs.md).
#[derive(Clone)]
struct PointError {
    msg: String,
    code: u8,
}

impl PointError {
    fn dem(e: &silo_dem::DemError, msg: String) -> PointError {
        PointError {
            msg,
            code: e.class().exit_code(),
        }
    }
}

impl From<String> for PointError {
    /// A point that could not start (its folder, its checkpoint, its backend): exit 1.
    fn from(msg: String) -> PointError {
        PointError { msg, code: 1 }
    }
}

fn run_point(
    plan: &Plan,
    dir: &Path,
    a: &RunArgs,
    plain: bool,
    stop: Arc<AtomicBool>,
    multi: Option<MultiProgress>,
) -> Result<Summary, PointError> {
    let prep = match prepare(plan, dir, a)? {
        Ok(p) => p,
        Err(done) => return Ok(done),
    };
    let mut backend = make_backend(&a.backend, prep.model, &prep.start, a.threads)?;
    let bars = bars(plan, plain, stop, multi, false);
    execute(plan, dir, a, prep, backend.as_mut(), bars, None)
}

/// Runs the points of one group together: one silo each in one ensemble, one thread each
/// driving its own point. Results in the order of `plans`.
fn run_group(
    plans: &[&Plan],
    dirs: &[PathBuf],
    a: &RunArgs,
    gpu: bool,
    plain: bool,
    stop: Arc<AtomicBool>,
    multi: Option<MultiProgress>,
) -> Vec<Result<Summary, PointError>> {
    let mut preps = Vec::new();
    for (plan, dir) in plans.iter().zip(dirs) {
        match prepare(plan, dir, a) {
            Ok(Ok(p)) => preps.push(p),
            Ok(Err(_)) | Err(_) => {
                // Not fresh (only fresh points are grouped) or not preparable: run them one
                // at a time, which reports each one's own error.
                return plans
                    .iter()
                    .zip(dirs)
                    .map(|(p, d)| run_point(p, d, a, plain, stop.clone(), multi.clone()))
                    .collect();
            }
        }
    }
    let models: Vec<Model> = preps.iter().map(|p| p.model).collect();
    let starts: Vec<Snapshot> = preps.iter().map(|p| p.start.clone()).collect();
    let group: Result<Box<dyn Group>, PointError> = if !gpu {
        CpuGroup::new(&models, &starts, a.threads)
            .map(|g| Box::new(g) as Box<dyn Group>)
            .map_err(|e| PointError::dem(&e, e.to_string()))
    } else {
        silo_cuda::CudaEnsemble::new(&models, &starts)
            .map(|g| Box::new(g) as Box<dyn Group>)
            .map_err(|e| {
                PointError::dem(&e, format!("{e} (use --backend cpu to run without a GPU)"))
            })
    };
    let group = match group {
        Ok(g) => g,
        Err(e) => return plans.iter().map(|_| Err(e.clone())).collect(),
    };
    let size = plans.len();
    say!(
        "  {size} points as one ensemble of {} grains on {} (the bar shows the first point)",
        starts.iter().map(|s| s.grains.len()).sum::<usize>(),
        group.device()
    );
    let members = Lockstep::members(group);
    std::thread::scope(|scope| {
        let handles: Vec<_> = members
            .into_iter()
            .zip(preps)
            .enumerate()
            .map(|(k, (mut member, prep))| {
                let (plan, dir) = (plans[k], &dirs[k]);
                let bars = bars(plan, plain, stop.clone(), multi.clone(), k > 0);
                scope.spawn(move || {
                    let r = execute(plan, dir, a, prep, &mut member, bars, Some((k, size)));
                    member.leave();
                    r
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(String::from("a point of the ensemble panicked").into())
                })
            })
            .collect()
    })
}

fn bars(
    plan: &Plan,
    plain: bool,
    stop: Arc<AtomicBool>,
    multi: Option<MultiProgress>,
    quiet: bool,
) -> Bars {
    Bars {
        label: String::new(),
        multi,
        bar: None,
        plain,
        stage: String::new(),
        last: Instant::now(),
        started: Instant::now(),
        grains: plan.grains.count,
        settles: plan
            .stages
            .iter()
            .filter(|s| matches!(s.kind, silo_plan::StageKind::Settle(_)))
            .map(|s| s.name.clone())
            .collect(),
        stop,
        quiet,
        logged: 0,
        dropped: 0,
        last_log: Instant::now(),
    }
}

/// Runs one prepared point on `backend` into `dir`; `ensemble` = (index, size) of its group.
fn execute(
    plan: &Plan,
    dir: &Path,
    a: &RunArgs,
    prep: Prepared,
    backend: &mut dyn Backend,
    mut bars: Bars,
    ensemble: Option<(usize, usize)>,
) -> Result<Summary, PointError> {
    bars.label = dir.display().to_string();
    let start_step = prep.start.step;
    let mut sink = ParquetSink::new(dir, plan).map_err(|e| PointError::dem(&e, report(&e)))?;
    if let Some((_, sink_state)) = &prep.resume {
        sink.load_state(sink_state)
            .map_err(|e| PointError::dem(&e, report(&e)))?;
        sink.manifest
            .insert("resumed_from_step".into(), start_step.into());
    }
    let mut ckpt = Ckpt {
        path: prep.ckpt_path,
        plan: prep.plan_json,
        every: a.checkpoint_every,
        next: backend.step() + a.checkpoint_every,
        saved_at: None,
    };
    let mut hooks = silo_script::RhaiHooks::new(plan).map_err(|e| e.to_string())?;
    let started = now();
    let wall = Instant::now();
    sink.manifest
        .insert("backend".into(), backend.name().into());
    sink.manifest
        .insert("device".into(), backend.device().into());
    if let Some((index, size)) = ensemble {
        sink.manifest.insert(
            "ensemble".into(),
            serde_json::json!({ "silos": size, "index": index }),
        );
    }
    sink.manifest.insert("start_unix_s".into(), started.into());
    let abs = |p: &Path| {
        std::fs::canonicalize(p)
            .unwrap_or_else(|_| p.to_path_buf())
            .to_string_lossy()
            .into_owned()
    };
    sink.manifest.insert("source".into(), abs(&a.file).into());
    sink.manifest
        .insert("overrides".into(), serde_json::json!(a.sets));
    sink.manifest.insert(
        "out".into(),
        abs(a.out.as_deref().unwrap_or(Path::new("results"))).into(),
    );
    // The manifest exists from the start, so even a run killed at once can be resumed by folder.
    sink.flush("running")
        .map_err(|e| PointError::dem(&e, report(&e)))?;
    let step0 = backend.step();
    let result = run_from(
        plan,
        backend,
        &mut sink,
        &mut hooks,
        &mut bars,
        &mut ckpt,
        prep.resume.map(|r| r.0),
    );
    if let Some(b) = &bars.bar {
        b.finish_and_clear();
    }
    let secs = wall.elapsed().as_secs_f64();
    sink.manifest.insert("end_unix_s".into(), now().into());
    sink.manifest.insert("wall_time_s".into(), secs.into());
    sink.manifest.insert(
        "particle_steps_per_second".into(),
        (plan.grains.count as f64 * (backend.step() - step0) as f64 / secs.max(1e-9)).into(),
    );
    log_line(&format!(
        "  {}: {} steps in {secs:.1} s of wall time ({:.3e} particle-steps/s{})",
        dir.display(),
        backend.step() - step0,
        plan.grains.count as f64 * (backend.step() - step0) as f64 / secs.max(1e-9),
        ensemble
            .map(|(_, n)| format!(", one of an ensemble of {n}"))
            .unwrap_or_default()
    ));
    let status = match &result {
        Ok(s) => s.status.clone(),
        Err(e) => format!("failed: {e}"),
    };
    let flushed = sink.flush(&status);
    if let (Ok(_), Err(e)) = (&result, &flushed) {
        return Err(PointError::dem(
            e,
            format!("{} (the manifest says `failed`)", report(e)),
        ));
    }
    result.map_err(|e| {
        PointError::dem(
            &e,
            format!(
                "{} — the files in {} are complete as of their last successful write",
                report(&e),
                dir.display()
            ),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_limit_reads_meminfo_and_cgroups() {
        let meminfo =
            "MemTotal:       24576000 kB\nMemFree:         1000 kB\nSwapTotal:       1024 kB\n";
        assert_eq!(
            meminfo_bytes(meminfo),
            Some((24_576_000.0 + 1024.0) * 1024.0)
        );
        assert_eq!(
            meminfo_bytes("MemTotal: 10 kB\n"),
            Some(10240.0),
            "no swap line: none"
        );
        assert_eq!(meminfo_bytes("SwapTotal: 10 kB\n"), None);
        assert_eq!(
            cgroup_memory_files("12:cpu:/x\n0::/slurm/job_7\n"),
            vec![("/sys/fs/cgroup", "/slurm/job_7", "memory.max")]
        );
        assert_eq!(
            cgroup_memory_files("4:memory:/slurm/uid_0/job_7\n3:cpu,cpuacct:/\n0::/\n"),
            vec![
                (
                    "/sys/fs/cgroup/memory",
                    "/slurm/uid_0/job_7",
                    "memory.limit_in_bytes"
                ),
                ("/sys/fs/cgroup", "/", "memory.max")
            ]
        );
        assert!(cgroup_memory_files("3:cpu,cpuacct:/\n").is_empty());
        assert_eq!(cgroup_max("max\n"), None, "no limit");
        assert_eq!(cgroup_max("8589934592\n"), Some(8589934592.0));
        // This machine: some figure, positive, when Linux answers.
        if std::path::Path::new("/proc/meminfo").exists() {
            let (b, from) = memory_limit().expect("a limit from /proc/meminfo");
            assert!(b > 0.0, "{b} from {from}");
        }
    }

    /// A plan's identity leaves out the hooks' origins and the tables' typing of the sweep
    /// coordinates, and names the first key that really differs.
    #[test]
    fn plan_identity_ignores_origins_and_point_meta() {
        let mut p = Plan::paper(100, 3);
        p.point = vec![("seed".into(), 3.0)];
        let old = serde_json::to_value(&p).unwrap(); // as checkpointed before point_meta
        p.point_meta = vec![silo_plan::AxisMeta {
            unit: String::new(),
            integer: true,
        }];
        let new = serde_json::to_value(&p).unwrap();
        assert!(new.get("point_meta").is_some());
        assert_eq!(plan_difference(&old, &new), None);
        let mut q = p.clone();
        q.grains.friction = 0.7;
        let d = plan_difference(&new, &serde_json::to_value(&q).unwrap()).unwrap();
        assert!(d.starts_with("grains.friction"), "{d}");
        // The default cap rule is not written, so a checkpoint from before `contact.cap`
        // existed is the same plan; another rule is a different one, named.
        assert!(new["contact"].get("cap").is_none());
        let mut c = p.clone();
        c.contact.cap = silo_plan::CapRule::Clamp;
        let clamped = serde_json::to_value(&c).unwrap();
        assert_eq!(clamped["contact"]["cap"], "clamp");
        let d = plan_difference(&new, &clamped).unwrap();
        assert!(d.starts_with("contact.cap"), "{d}");
    }
}
