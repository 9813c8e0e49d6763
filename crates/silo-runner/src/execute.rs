//! One point, or one ensemble group of points, from its prepared start to its summary: the
//! backend, the Parquet sink, the hooks, checkpoints and the manifest's run fields.

use crate::error::PointError;
use crate::options::{Backend as Choice, RunOptions};
use crate::report::Ctx;
use crate::resume::{Ckpt, Prepared, prepare};
use silo_dem::run::{Progress, Summary, run_from};
use silo_dem::{
    Backend, CpuBackend, CpuGroup, Group, Lockstep, Model, RunStatus, Snapshot, report,
};
use silo_io::ParquetSink;
use silo_plan::Plan;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Hook `log()` lines passed on in full before the rate limit starts.
const LOG_BURST: u64 = 50;
/// Afterwards, at most one line per this many seconds (the others are counted, not shown).
const LOG_INTERVAL_S: f64 = 1.0;
/// Seconds between two progress lines of a stage (run log, and displays without bars).
const PROGRESS_LINE_S: f64 = 10.0;

/// A point's progress, passed to the reporter; hook log lines rate-limited so that a hook that
/// logs every step does not flood a terminal or a Slurm log.
pub(crate) struct PointProgress<'c, 'r> {
    ctx: &'c Ctx<'r>,
    /// The point's folder, for the run log.
    label: String,
    stage: String,
    /// Settle stages: their total is the time limit; they may end sooner.
    settles: Vec<String>,
    last: Instant,
    started: Instant,
    grains: usize,
    /// Passes no progress on (the other points of an ensemble: the first stands for all).
    quiet: bool,
    logged: u64,
    dropped: u64,
    last_log: Instant,
}

impl<'c, 'r> PointProgress<'c, 'r> {
    fn new(ctx: &'c Ctx<'r>, plan: &Plan, dir: &Path, quiet: bool) -> Self {
        PointProgress {
            ctx,
            label: dir.display().to_string(),
            stage: String::new(),
            settles: plan
                .stages
                .iter()
                .filter(|s| matches!(s.kind, silo_plan::StageKind::Settle(_)))
                .map(|s| s.name.clone())
                .collect(),
            last: Instant::now(),
            started: Instant::now(),
            grains: plan.grains.count,
            quiet,
            logged: 0,
            dropped: 0,
            last_log: Instant::now(),
        }
    }
}

impl Drop for PointProgress<'_, '_> {
    fn drop(&mut self) {
        if self.dropped > 0 {
            self.ctx.say(&format!(
                "  hook: ({} more log lines not shown: at most one per second after the first {LOG_BURST})",
                self.dropped
            ));
        }
    }
}

impl Progress for PointProgress<'_, '_> {
    fn update(&mut self, stage: &str, done: u64, total: u64, time: f64) {
        if self.quiet {
            return;
        }
        let rate =
            self.grains as f64 * done as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
        if stage != self.stage {
            self.ctx.log(&format!(
                "  {}: stage `{stage}` running, t = {time:.4} s",
                self.label
            ));
            self.stage = stage.to_string();
            self.started = Instant::now();
            let open = self.settles.iter().any(|s| s == stage);
            self.ctx.reporter.stage_started(stage, total, open);
        }
        self.ctx.reporter.stage_progress(done, time, rate);
        if self.last.elapsed().as_secs_f64() > PROGRESS_LINE_S {
            self.last = Instant::now();
            let line = format!(
                "  {stage}: {done}/{total} steps, t = {time:.4} s, {rate:.2e} particle-steps/s"
            );
            self.ctx.log(&line);
            self.ctx.reporter.progress_line(&line);
        }
    }
    fn log(&mut self, line: &str) {
        if self.logged >= LOG_BURST && self.last_log.elapsed().as_secs_f64() < LOG_INTERVAL_S {
            self.dropped += 1;
            return;
        }
        let note = match self.dropped {
            0 => String::new(),
            n => format!("  ({n} log lines not shown since the last)"),
        };
        self.ctx.say(&format!("  hook: {line}{note}"));
        self.logged += 1;
        self.dropped = 0;
        self.last_log = Instant::now();
    }
    fn interrupted(&self) -> bool {
        self.ctx.reporter.interrupted()
    }
}

fn make_backend(
    ctx: &Ctx,
    kind: Choice,
    model: Model,
    start: &Snapshot,
    threads: usize,
    device: usize,
) -> Result<Box<dyn Backend>, String> {
    match kind {
        Choice::Cpu => Ok(Box::new(
            CpuBackend::new(model, start, threads).map_err(|e| e.to_string())?,
        )),
        Choice::Cuda => Ok(Box::new(
            silo_cuda::CudaBackend::on_device(model, start, device)
                .map_err(|e| format!("{e} (use --backend cpu to run without a GPU)"))?,
        )),
        Choice::Auto => match silo_cuda::device_available() {
            Ok(_) => make_backend(ctx, Choice::Cuda, model, start, threads, device),
            Err(why) => {
                if ctx.first_cpu_note() {
                    ctx.say(&format!("note: running on the CPU ({why})"));
                }
                make_backend(ctx, Choice::Cpu, model, start, threads, device)
            }
        },
    }
}

/// What every point of one invocation shares.
pub(crate) struct Job<'a> {
    pub file: &'a Path,
    pub opts: &'a RunOptions,
    /// Whether the points go to CUDA.
    pub gpu: bool,
    /// The GPU ordinals the points spread over (`[0]` on the CPU: no device).
    pub devices: Vec<usize>,
    /// Most grains one ensemble group may hold: what the cards' memory allows
    /// (`crate::ensemble::memory_group_grains`; `usize::MAX` on the CPU).
    pub group_grains: usize,
}

/// Runs one point alone, on GPU `device` where it goes to CUDA; `bar`: whether it drives the
/// progress bar (one device's points do when several devices run at once).
pub(crate) fn run_point(
    ctx: &Ctx,
    job: &Job,
    plan: &Plan,
    dir: &Path,
    device: usize,
    bar: bool,
) -> Result<Summary, PointError> {
    let prep = prepare(ctx, plan, dir, job.opts.resume)?;
    if let Some(done) = prep.done {
        return Ok(done);
    }
    let mut backend = make_backend(
        ctx,
        job.opts.backend,
        prep.model,
        &prep.start,
        job.opts.threads,
        device,
    )?;
    let progress = PointProgress::new(ctx, plan, dir, !bar);
    execute(ctx, job, plan, dir, prep, backend.as_mut(), progress, None)
}

/// Runs the points of one group together: one silo each in one ensemble (on GPU `device` where
/// they go to CUDA), one thread each driving its own point. Results in the order of `plans`.
pub(crate) fn run_group(
    ctx: &Ctx,
    job: &Job,
    plans: &[&Plan],
    dirs: &[PathBuf],
    device: usize,
    bar: bool,
) -> Vec<Result<Summary, PointError>> {
    let mut preps = Vec::new();
    for (plan, dir) in plans.iter().zip(dirs) {
        match prepare(ctx, plan, dir, job.opts.resume) {
            Ok(p) if p.done.is_none() => preps.push(p),
            _ => {
                // Not fresh (only fresh points are grouped) or not preparable: run them one
                // at a time, which reports each one's own error.
                return plans
                    .iter()
                    .zip(dirs)
                    .map(|(p, d)| run_point(ctx, job, p, d, device, bar))
                    .collect();
            }
        }
    }
    let models: Vec<Model> = preps.iter().map(|p| p.model).collect();
    let starts: Vec<Snapshot> = preps.iter().map(|p| p.start.clone()).collect();
    let group: Result<Box<dyn Group>, PointError> = if !job.gpu {
        CpuGroup::new(&models, &starts, job.opts.threads)
            .map(|g| Box::new(g) as Box<dyn Group>)
            .map_err(|e| PointError::dem(&e, e.to_string()))
    } else {
        silo_cuda::CudaGroup::on_device(&models, &starts, device)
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
    let device_name = group.device();
    ctx.say(&format!(
        "  {size} points as one ensemble of {} grains on {}{}",
        starts.iter().map(|s| s.grains.len()).sum::<usize>(),
        device_name,
        if bar {
            " (the bar shows the first point)"
        } else {
            ""
        }
    ));
    let members = Lockstep::members(group);
    let timing = members.first().map(|m| m.timing());
    let results = std::thread::scope(|scope| {
        let handles: Vec<_> = members
            .into_iter()
            .zip(preps)
            .enumerate()
            .map(|(k, (mut member, prep))| {
                let (plan, dir) = (plans[k], &dirs[k]);
                let progress = PointProgress::new(ctx, plan, dir, k > 0 || !bar);
                // Its files are written after it has read its last state: the others do not
                // wait for those writes.
                member.leave_on_release(true);
                scope.spawn(move || {
                    let r = execute(
                        ctx,
                        job,
                        plan,
                        dir,
                        prep,
                        &mut member,
                        progress,
                        Some((k, size)),
                    );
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
    });
    // Where the ensemble's wall time went (docs/performance.md, "The reproduction campaign").
    if let Some(t) = timing.and_then(|h| h.timing()) {
        ctx.log(&format!(
            "  ensemble of {size} on {device_name}: {}",
            t.summary()
        ));
    }
    results
}

/// Runs one prepared point on `backend` into `dir`; `ensemble` = (index, size) of its group.
#[allow(clippy::too_many_arguments)]
fn execute(
    ctx: &Ctx,
    job: &Job,
    plan: &Plan,
    dir: &Path,
    prep: Prepared,
    backend: &mut dyn Backend,
    mut progress: PointProgress,
    ensemble: Option<(usize, usize)>,
) -> Result<Summary, PointError> {
    let start_step = prep.start.step;
    let mut sink = ParquetSink::new(dir, plan).map_err(|e| PointError::dem(&e, report(&e)))?;
    if let Some((_, sink_state)) = &prep.resume {
        sink.load_state(sink_state)
            .map_err(|e| PointError::dem(&e, report(&e)))?;
        sink.manifest
            .insert("resumed_from_step".into(), start_step.into());
    }
    let every = job.opts.checkpoint_every;
    let mut ckpt = Ckpt::new(prep.ckpt_path, prep.plan_json, every, backend.step());
    let mut hooks = silo_script::RhaiHooks::new(plan).map_err(|e| e.to_string())?;
    let started = crate::now();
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
    sink.manifest.insert("source".into(), abs(job.file).into());
    sink.manifest
        .insert("overrides".into(), serde_json::json!(job.opts.sets));
    sink.manifest
        .insert("out".into(), abs(&job.opts.out_root()).into());
    // The manifest exists from the start, so even a run killed at once can be resumed by folder.
    sink.flush(&RunStatus::Running)
        .map_err(|e| PointError::dem(&e, report(&e)))?;
    let step0 = backend.step();
    let result = run_from(
        plan,
        backend,
        &mut sink,
        &mut hooks,
        &mut progress,
        &mut ckpt,
        prep.resume.map(|r| r.0),
    );
    // The last checkpoint's write, finished before the point is reported (it failed the point
    // if it failed, as a write in the run's own thread would have).
    let written = ckpt.finish();
    let result = match (result, written) {
        (Ok(_), Err(e)) => Err(e),
        (r, _) => r,
    };
    if ensemble.is_none_or(|(k, _)| k == 0) {
        ctx.reporter.point_stepped();
    }
    let secs = wall.elapsed().as_secs_f64();
    let rate = plan.grains.count as f64 * (backend.step() - step0) as f64 / secs.max(1e-9);
    sink.manifest
        .insert("end_unix_s".into(), crate::now().into());
    sink.manifest.insert("wall_time_s".into(), secs.into());
    sink.manifest
        .insert("particle_steps_per_second".into(), rate.into());
    ctx.log(&format!(
        "  {}: {} steps in {secs:.1} s of wall time ({rate:.3e} particle-steps/s{})",
        dir.display(),
        backend.step() - step0,
        ensemble
            .map(|(_, n)| format!(", one of an ensemble of {n}"))
            .unwrap_or_default()
    ));
    let status = match &result {
        Ok(s) => s.status.clone(),
        Err(e) => RunStatus::Failed(e.to_string()),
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
