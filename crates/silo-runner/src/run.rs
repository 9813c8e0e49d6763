//! [`run_experiment`]: every sweep point of a checked file, stage after stage, into Parquet.

use crate::devices::{Work, share_out};
use crate::ensemble::{AUTO_GROUP_GRAINS, ensemble_groups, memory_group_grains};
use crate::error::{PointError, RunError};
use crate::execute::{Job, run_group, run_point};
use crate::layout::point_dir;
use crate::lock::{FolderLock, Mode};
use crate::options::{Backend, RunOptions};
use crate::points::parse_points;
use crate::report::{Ctx, Reporter};
use crate::resume::resume_target;
use silo_dem::FailureClass;
use silo_dem::run::Summary;
use silo_io::write_sweep_summary;
use silo_lang::{FsLoader, check_with};
use silo_plan::Plan;
use std::path::{Path, PathBuf};

/// What a run did, experiment by experiment.
#[derive(Debug)]
pub struct SweepOutcome {
    /// The experiments run, in file order.
    pub experiments: Vec<ExperimentOutcome>,
    /// Whether the reporter asked to stop (the points left write what they measured and end
    /// `interrupted`; the rest did not start).
    pub interrupted: bool,
}

/// One experiment's points and its sweep summary.
#[derive(Debug)]
pub struct ExperimentOutcome {
    /// The experiment's name.
    pub name: String,
    /// Its results folder.
    pub root: PathBuf,
    /// The points that ran (or were found complete), in the order they ended.
    pub points: Vec<PointOutcome>,
    /// The sweep's `summary.parquet`: written (`Ok(Some)`), not written (a slice, one point, or
    /// no point gave a summary), or an error writing it.
    pub summary: Result<Option<PathBuf>, String>,
}

/// One point: its index, folder and summary (or why there is none).
#[derive(Debug)]
pub struct PointOutcome {
    /// The sweep point (0-based).
    pub point: usize,
    /// Its folder.
    pub dir: PathBuf,
    /// Its summary (whose `status` says whether it completed), or why it gave none.
    pub result: Result<Summary, PointError>,
}

impl SweepOutcome {
    /// Every point that ended without completing (its summary or its error).
    pub fn unfinished(&self) -> impl Iterator<Item = &PointOutcome> {
        self.experiments.iter().flat_map(|e| &e.points).filter(|p| {
            p.result.as_ref().is_ok_and(|s| !s.status.is_completed()) || p.result.is_err()
        })
    }
}

/// How a sweep point is described in lines and messages: its coordinates, or "no sweep".
pub fn describe(p: &Plan) -> String {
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

/// Runs the experiments of `file` (a `.silo` file; or, with `opts.resume`, a results folder to
/// continue) into `opts.out`, telling `reporter` what happens. Checks the file first and refuses
/// what cannot run before any folder is made. A point that fails does not stop the sweep: its
/// error is in its [`PointOutcome`] and in its folder's manifest.
pub fn run_experiment(
    file: &Path,
    opts: &RunOptions,
    reporter: &dyn Reporter,
) -> Result<SweepOutcome, RunError> {
    let ctx = Ctx::new(reporter);
    let mut opts = opts.clone();
    let mut file = file.to_path_buf();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if opts.threads > cores {
        ctx.say(&format!(
            "warning: --threads {} is more than the {cores} cores this process may use; using {cores}",
            opts.threads
        ));
        opts.threads = cores;
    }
    if file.is_dir() {
        if !opts.resume {
            return Err(RunError::FolderNotFile(file));
        }
        let t = resume_target(&file).map_err(RunError::Resume)?;
        ctx.say(&format!(
            "resuming {} into {}",
            t.source.display(),
            t.out.display()
        ));
        if !t.sets.is_empty() && opts.sets.is_empty() {
            ctx.say(&format!(
                "  with the run's overrides: --set {}",
                t.sets.join(" --set ")
            ));
            opts.sets = t.sets;
        }
        file = t.source;
        opts.out = Some(t.out);
        opts.experiment = opts.experiment.or(t.experiment);
    }
    let checked = check_with(&file.to_string_lossy(), &FsLoader, &opts.sets);
    if checked.has_errors() {
        return Err(RunError::Check {
            diagnostics: checked
                .diagnostics
                .iter()
                .map(|d| checked.sources.render_human(d))
                .collect(),
            file,
        });
    }
    let gpu = match opts.backend {
        // Refused before any folder is made.
        Backend::Cuda => {
            silo_cuda::device_available().map_err(|why| RunError::NoGpu(why.to_string()))?;
            true
        }
        Backend::Auto => silo_cuda::device_available().is_ok(),
        Backend::Cpu => false,
    };
    // The devices the points spread over (one entry a CPU run: no device).
    let devices = if gpu {
        let visible = silo_cuda::device_count().map_err(RunError::NoGpu)?;
        opts.gpus.resolve(visible).map_err(RunError::Gpus)?
    } else if opts.gpus != crate::Gpus::All {
        return Err(RunError::Gpus(format!(
            "--gpus chooses GPUs, but this run steps on the CPU ({}): use --backend cuda on a machine with a GPU, or leave --gpus out",
            match opts.backend {
                Backend::Cpu => "--backend cpu".to_string(),
                _ => silo_cuda::device_available()
                    .err()
                    .unwrap_or_else(|| "no GPU".into()),
            }
        )));
    } else {
        vec![0]
    };
    if checked.library {
        return Err(RunError::Library(file.display().to_string()));
    }
    if let Some(x) = opts.experiment.as_deref()
        && !checked.experiments.iter().any(|e| e.name == x)
    {
        let names: Vec<&str> = checked
            .experiments
            .iter()
            .map(|e| e.name.as_str())
            .collect();
        return Err(RunError::NoSuchExperiment {
            name: x.to_string(),
            file: file.display().to_string(),
            names: names.join(", "),
        });
    }
    // A point this machine cannot hold is refused before anything runs.
    if !gpu
        && let Some(msg) = crate::memory::memory_refusal(
            &checked.experiments,
            opts.experiment.as_deref(),
            opts.points.as_deref(),
        )
    {
        return Err(RunError::TooLarge(msg));
    }
    let group_grains = if gpu {
        gpu_group_grains(&ctx, &devices)
    } else {
        usize::MAX
    };
    let job = Job {
        file: &file,
        opts: &opts,
        gpu,
        devices,
        group_grains,
    };
    let mut outcome = SweepOutcome {
        experiments: Vec::new(),
        interrupted: false,
    };
    for e in &checked.experiments {
        if opts.experiment.as_deref().is_some_and(|x| x != e.name) {
            continue;
        }
        let exp = run_one(&ctx, &job, e)?;
        outcome.experiments.push(exp);
        if reporter.interrupted() {
            outcome.interrupted = true;
        }
    }
    Ok(outcome)
}

/// The points of one experiment.
fn run_one(ctx: &Ctx, job: &Job, e: &silo_lang::Lowered) -> Result<ExperimentOutcome, RunError> {
    let opts = job.opts;
    // Results stay below --out whatever the names (experiment names are identifiers).
    if Path::new(&e.name).components().count() != 1
        || !matches!(
            Path::new(&e.name).components().next(),
            Some(std::path::Component::Normal(_))
        )
    {
        return Err(RunError::BadName(e.name.clone()));
    }
    if let Some(o) = opts.out.as_deref().filter(|o| o.exists() && !o.is_dir()) {
        return Err(RunError::OutIsFile(o.to_path_buf()));
    }
    let root = opts.out_root().join(&e.name);
    let n_points = e.plans.len();
    let slice = opts.points.is_some();
    let points: Vec<usize> = match opts.points.as_deref().map(|s| parse_points(s, n_points)) {
        None => (0..n_points).collect(),
        Some(Ok(p)) => p,
        Some(Err(why)) => {
            return Err(RunError::Points {
                why,
                experiment: e.name.clone(),
                points: n_points,
            });
        }
    };
    let dir_of = |k: usize| point_dir(&root, n_points, k);
    // The sweep's progress counts particle-steps (settle stages at their limit), not points:
    // points grow from hundreds to thousands of grains, so a point count would mislead an ETA.
    let price = |k: usize| silo_plan::particle_steps(&e.plans[k]).max(1.0) as u64;
    ctx.reporter
        .sweep_started(points.len(), points.iter().map(|&k| price(k)).sum());
    // One writer per folder (crate::lock): the whole experiment, or these points of it.
    let locks = if !slice || n_points == 1 {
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
    let locks = locks.map_err(RunError::Locked)?;
    for note in locks.iter().filter_map(|l| l.taken_over.as_deref()) {
        ctx.reporter.say(note);
    }
    ctx.open_log(&root.join("run.log"));
    let announce = |n: usize, k: usize| {
        let plan = &e.plans[k];
        ctx.say(&format!(
            "{} point {}/{} ({}): {} grains, seed {} → {}",
            e.name,
            n + 1,
            points.len(),
            describe(plan),
            plan.grains.count,
            plan.seed,
            dir_of(k).display()
        ));
    };
    let mut done: Vec<PointOutcome> = Vec::new();
    let mut report = |k: usize, result: Result<Summary, PointError>| {
        ctx.reporter
            .point_done(price(k), done.len() + 1, points.len());
        match &result {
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
                ctx.say(&format!(
                    "  {}: {stress}, height {:.2} cm, ρ_b = {:.3} g/cm², {}",
                    dir_of(k).display(),
                    s.column_height,
                    s.bulk_density,
                    s.status
                ));
            }
            Err(err) => ctx.say(&format!("error: {}", err.message)),
        }
        done.push(PointOutcome {
            point: k,
            dir: dir_of(k),
            result,
        });
    };
    // With resume, a point with a checkpoint continues alone; fresh ones may group.
    let fresh = |k: usize| !(opts.resume && dir_of(k).join("checkpoint.json").exists());
    let groups = ensemble_groups(
        &e.plans,
        &points,
        opts.ensemble,
        job.gpu,
        job.group_grains,
        &fresh,
    );
    let devices = &job.devices;
    let several = devices.len() > 1;
    let costs: Vec<u64> = groups
        .iter()
        .map(|g| g.iter().map(|&k| price(k)).sum())
        .collect();
    if several {
        ctx.say(&format!(
            "  {} ensemble group{} over {} GPUs ({}), longest first",
            groups.len(),
            if groups.len() == 1 { "" } else { "s" },
            devices.len(),
            devices
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let work = Work {
        groups: &groups,
        costs: &costs,
        devices,
        stop: &|| ctx.reporter.interrupted(),
        start: &|first, group| {
            for (i, &k) in group.iter().enumerate() {
                announce(first + i, k);
            }
        },
        run: &|lane, device, group| {
            let bar = lane == 0;
            if group.len() == 1 {
                let k = group[0];
                vec![run_point(ctx, job, &e.plans[k], &dir_of(k), device, bar)]
            } else {
                let dirs: Vec<PathBuf> = group.iter().map(|&k| dir_of(k)).collect();
                let plans: Vec<&Plan> = group.iter().map(|&k| &e.plans[k]).collect();
                run_group(ctx, job, &plans, &dirs, device, bar)
            }
        },
    };
    let (lanes, left) = share_out(&work, &mut report);
    if several {
        for l in &lanes {
            if l.failed {
                ctx.say(&format!(
                    "error: GPU {} failed and took no more points; the other GPUs ran the rest (`silo run --resume` reruns the failed ones)",
                    l.device
                ));
            }
            if l.points > 0 {
                ctx.say(&format!(
                    "  GPU {}: {} point{} ({:.3e} particle-steps at most) in {:.0} s, {:.2e} particle-steps/s",
                    l.device,
                    l.points,
                    if l.points == 1 { "" } else { "s" },
                    l.work as f64,
                    l.seconds,
                    l.work as f64 / l.seconds.max(1e-9)
                ));
            }
        }
    }
    // Every device failed with groups still to run: those points fail too, honestly.
    if !ctx.reporter.interrupted() {
        let lost: Vec<String> = lanes
            .iter()
            .filter(|l| l.failed)
            .map(|l| l.device.to_string())
            .collect();
        for g in left {
            for &k in &groups[g] {
                report(
                    k,
                    Err(PointError {
                        message: format!(
                            "{}: not run: every GPU of this run failed (GPU {}); `silo run --resume` runs it",
                            dir_of(k).display(),
                            lost.join(", ")
                        ),
                        class: Some(FailureClass::Device),
                    }),
                );
            }
        }
    }
    // In point order, whichever device finished first (as `silo collect` writes them).
    done.sort_by_key(|p| p.point);
    ctx.reporter.sweep_ended();
    let mut summary = Ok(None);
    let rows: Vec<(Plan, Summary)> = done
        .iter()
        .filter_map(|p| Some((e.plans[p.point].clone(), p.result.as_ref().ok()?.clone())))
        .collect();
    if slice && n_points > 1 {
        ctx.say(&format!(
            "points {} ran as a slice: merge the sweep's points with `silo collect {}`",
            opts.points.as_deref().unwrap_or_default(),
            root.display()
        ));
    } else if n_points > 1 && !rows.is_empty() {
        let p = root.join("summary.parquet");
        summary = match write_sweep_summary(&p, &rows) {
            Err(err) => {
                ctx.say(&format!("error: {err}"));
                Err(err.to_string())
            }
            Ok(()) => {
                ctx.say(&format!("sweep summary: {}", p.display()));
                Ok(Some(p))
            }
        };
    }
    // Never name a folder where nothing was written.
    if points
        .iter()
        .any(|&k| dir_of(k).join(crate::manifest::MANIFEST).exists())
    {
        ctx.reporter.results(&root);
        ctx.log(&format!("results: {}", root.display()));
    }
    ctx.close_log();
    Ok(ExperimentOutcome {
        name: e.name.clone(),
        root,
        points: done,
        summary,
    })
}

/// The most grains an ensemble group may hold on `devices` (their free memory, asked of the
/// driver once, before anything runs); says so in the run log where that is fewer than
/// [`AUTO_GROUP_GRAINS`], and where a card would not say.
fn gpu_group_grains(ctx: &Ctx, devices: &[usize]) -> usize {
    let mut free = std::collections::BTreeMap::new();
    for &d in devices {
        if free.contains_key(&d) {
            continue;
        }
        let mem = silo_cuda::device_memory(d);
        if let Err(why) = &mem {
            ctx.say(&format!(
                "warning: {why}; its ensembles are not sized to its memory"
            ));
        }
        free.insert(d, mem.ok().map(|(f, _)| f));
    }
    let per_grain = silo_cuda::ENSEMBLE_BYTES_PER_GRAIN;
    let cap = memory_group_grains(devices, &|d| free.get(&d).copied().flatten(), per_grain);
    if cap < AUTO_GROUP_GRAINS {
        let shown: Vec<String> = free
            .iter()
            .filter_map(|(d, f)| f.map(|f| format!("GPU {d} {:.1} GiB", f as f64 / GIB)))
            .collect();
        ctx.say(&format!(
            "  ensembles of at most {cap} grains: free memory {} ({:.0} % of a card's share, {per_grain} B a grain)",
            shown.join(", "),
            100.0 * crate::ensemble::MEMORY_SHARE
        ));
    }
    cap
}

/// Bytes in a GiB.
const GIB: f64 = (1u64 << 30) as f64;
