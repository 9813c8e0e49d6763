//! Particle-steps per second of this machine, measured once and cached, so that `silo plan`
//! (and `silo submit`'s time limits) can price a run before it starts.
//!
//! The measurement: the paper's column (R = 0.5 ± 0.1 cm, μ = μ_w = 0.6, L = 20 cm), filled and
//! settled for `settle` seconds on the CPU, then `steps` steps timed after a warm-up on the
//! chosen backend. The result goes to `$XDG_CACHE_HOME/silo/bench.json` (else
//! `~/.cache/silo/bench.json`), one entry per backend, with the host it was measured on.

use crate::report::Reporter;
use serde::{Deserialize, Serialize};
use silo_dem::{Backend, CpuBackend, Model, init};
use silo_plan::{CPU_RATE_PER_THREAD, GPU_ALONE_GRAINS, GPU_RATE_ALONE, GPU_RATE_ENSEMBLE, Plan};
use std::path::PathBuf;
use std::time::Instant;

/// What to measure.
#[derive(Debug, Clone)]
pub struct BenchRequest {
    /// `cpu` or `cuda`.
    pub cuda: bool,
    /// Grains in the column.
    pub grains: usize,
    /// CPU threads (0: all cores).
    pub threads: usize,
    /// Simulated settling time before timing [s].
    pub settle: f64,
    /// Timed steps.
    pub steps: u64,
}

/// One cached measurement.
#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct Measured {
    /// `cpu` or `cuda`.
    pub backend: String,
    /// The device, in words.
    pub device: String,
    /// The host it was measured on.
    pub host: String,
    /// CPU threads.
    pub threads: usize,
    /// Grains.
    pub grains: usize,
    /// The rate.
    pub particle_steps_per_second: f64,
    /// When.
    pub measured_unix_s: u64,
}

fn cache_path() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("silo").join("bench.json"))
}

fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_default()
}

/// The cached measurement of `backend` on this host, if any.
pub fn cached(backend: &str) -> Option<Measured> {
    let bytes = std::fs::read(cache_path()?).ok()?;
    let all: Vec<Measured> = serde_json::from_slice(&bytes).ok()?;
    let h = host();
    all.into_iter()
        .find(|m| m.backend == backend && m.host == h && m.particle_steps_per_second > 0.0)
}

/// Adds `m` to the cache (replacing this host's entry for its backend); the cache's path.
pub fn store(m: &Measured) -> Result<PathBuf, String> {
    let p = cache_path().ok_or("no cache folder (neither XDG_CACHE_HOME nor HOME is set)")?;
    let mut all: Vec<Measured> = std::fs::read(&p)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or_default();
    all.retain(|x| !(x.backend == m.backend && x.host == m.host));
    all.push(m.clone());
    let bytes = serde_json::to_vec_pretty(&all).map_err(|e| e.to_string())?;
    if let Some(d) = p.parent() {
        std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
    }
    silo_io::write_atomic(&p, &bytes).map_err(|e| format!("{}: {e}", p.display()))?;
    Ok(p)
}

/// Estimated wall time [s] of `plans` on the CPU with `threads`, and on `gpus` GPUs (the points
/// spread over them by cost; 1: one GPU), with where each rate came from.
pub fn estimate(plans: &[Plan], threads: usize, gpus: usize) -> ((f64, String), (f64, String)) {
    let total: f64 = plans.iter().map(silo_plan::particle_steps).sum();
    let cpu = match cached("cpu") {
        // Measured with m.threads; scale to `threads` as the fallback does.
        Some(m) => (
            m.particle_steps_per_second
                * (threads.max(1) as f64 / m.threads.max(1) as f64).powf(0.8),
            format!("`silo bench` on this machine ({} threads)", m.threads),
        ),
        None => (
            CPU_RATE_PER_THREAD * (threads.max(1) as f64).powf(0.8),
            format!(
                "{CPU_RATE_PER_THREAD:.1e} particle-steps/s per thread (documented; run `silo bench` to measure)"
            ),
        ),
    };
    // A lone silo's rate gives a step's least wall time (its grains / its rate).
    let (alone, grains, src) = match cached("cuda") {
        Some(m) => (
            m.particle_steps_per_second,
            m.grains.max(1),
            format!("`silo bench --backend cuda` on {}", m.device),
        ),
        None => (
            GPU_RATE_ALONE,
            GPU_ALONE_GRAINS,
            "one H100, documented: 5e8 alone (4 000 grains), 3.6e9 as an ensemble".to_string(),
        ),
    };
    // On several GPUs the points are spread by cost; the run takes the slowest device's share.
    let gpu = silo_plan::gpu_seconds_at(
        plans,
        gpus,
        GPU_RATE_ENSEMBLE.max(alone),
        grains as f64 / alone,
    );
    ((total / cpu.0, cpu.1), (gpu, src))
}

/// A duration for people: `42 s`, `3.5 min`, `2.1 h`, `3.5 days`.
pub fn human(secs: f64) -> String {
    if !secs.is_finite() {
        "?".into()
    } else if secs < 90.0 {
        format!("{secs:.0} s")
    } else if secs < 5400.0 {
        format!("{:.1} min", secs / 60.0)
    } else if secs < 2.0 * 86400.0 {
        format!("{:.1} h", secs / 3600.0)
    } else {
        format!("{:.1} days", secs / 86400.0)
    }
}

/// Measures the rate of `a` (the settling and the result are said to `reporter`).
pub fn measure(a: &BenchRequest, reporter: &dyn Reporter) -> Result<Measured, String> {
    if a.grains == 0 || a.steps == 0 {
        return Err("--grains and --steps must be at least 1".into());
    }
    if !(a.settle.is_finite() && a.settle >= 0.0) {
        return Err(format!("--settle {} is not a time ≥ 0 [s]", a.settle));
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = if a.threads == 0 {
        cores
    } else {
        a.threads.min(cores)
    };
    let plan = Plan::paper(a.grains, 1);
    let model = Model::from_plan(&plan).map_err(|e| e.to_string())?;
    let start = init::initial_snapshot(&plan).map_err(|e| e.to_string())?;
    let settle_steps = (a.settle / model.dt).round() as u64;
    reporter.say(&format!(
        "settling {} grains for {} s ({settle_steps} steps) on the CPU…",
        a.grains, a.settle
    ));
    let mut cpu = CpuBackend::new(model, &start, threads).map_err(|e| e.to_string())?;
    cpu.advance(settle_steps).map_err(|e| e.to_string())?;
    let settled = cpu.download().map_err(|e| e.to_string())?;
    let mut b: Box<dyn Backend> = if a.cuda {
        Box::new(
            silo_cuda::CudaBackend::new(model, &settled)
                .map_err(|e| format!("{e} (use --backend cpu to run without a GPU)"))?,
        )
    } else {
        Box::new(cpu)
    };
    b.advance(200.min(a.steps)).map_err(|e| e.to_string())?; // warm-up
    b.observe(&Default::default()).map_err(|e| e.to_string())?; // a synchronising read
    let t = Instant::now();
    b.advance(a.steps).map_err(|e| e.to_string())?;
    b.observe(&Default::default()).map_err(|e| e.to_string())?;
    let secs = t.elapsed().as_secs_f64().max(1e-9);
    let rate = a.grains as f64 * a.steps as f64 / secs;
    let m = Measured {
        backend: b.name().to_string(),
        device: b.device(),
        host: host(),
        threads,
        grains: a.grains,
        particle_steps_per_second: rate,
        measured_unix_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
    };
    reporter.say(&format!(
        "{} grains on {} ({threads} thread{}): {} steps in {secs:.3} s = {rate:.3e} particle-steps/s",
        a.grains,
        m.device,
        if threads == 1 { "" } else { "s" },
        a.steps
    ));
    Ok(m)
}

/// What `silo plan` says a run costs: steps and particle-steps (settle stages at their time
/// limit), per stage, and the estimated wall time on this CPU and on one GPU.
#[derive(Debug, Clone)]
pub struct Price {
    /// The experiment.
    pub experiment: String,
    /// Its sweep points (all of them, whatever was priced).
    pub points: usize,
    /// The points priced.
    pub priced: usize,
    /// Steps at most.
    pub steps: u64,
    /// Particle-steps at most.
    pub particle_steps: f64,
    /// Per stage.
    pub stages: Vec<silo_plan::StageCost>,
    /// CPU threads of the CPU estimate (this machine's cores).
    pub cores: usize,
    /// Estimated seconds on this CPU, and where the rate came from.
    pub cpu: (f64, String),
    /// Estimated seconds on `gpus` GPUs (the points spread over them by cost), and where the
    /// rate came from.
    pub gpu: (f64, String),
    /// GPUs of the GPU estimate (`silo plan --gpus`, default 1).
    pub gpus: usize,
}

impl Price {
    /// The price of `plans`, points of experiment `experiment` (of `points` in all).
    pub fn of(experiment: &str, points: usize, plans: &[Plan], gpus: usize) -> Price {
        let (steps, particle_steps) = silo_plan::cost(plans);
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let gpus = gpus.max(1);
        let (cpu, gpu) = estimate(plans, cores, gpus);
        Price {
            gpus,
            experiment: experiment.to_string(),
            points,
            priced: plans.len(),
            steps,
            particle_steps,
            stages: silo_plan::stage_costs(plans),
            cores,
            cpu,
            gpu,
        }
    }

    /// The price as `silo plan` prints it.
    pub fn human(&self) -> String {
        let n = self.priced;
        let mut text = format!(
            "{}: {} point{}, {:.3e} particle-steps and {:.3e} steps at most (settle stages at their time limit)\n",
            self.experiment,
            n,
            if n == 1 { "" } else { "s" },
            self.particle_steps,
            self.steps as f64,
        );
        text += &format!(
            "  {:<14} {:<7} {:>16} {:>16}\n",
            "stage", "kind", "steps", "particle-steps"
        );
        for c in &self.stages {
            let show = |x: f64| match (x == 0.0, c.upper_bound) {
                (true, _) => "0".to_string(),
                (false, true) => format!("≤ {x:.3e}"),
                (false, false) => format!("{x:.3e}"),
            };
            text += &format!(
                "  {:<14} {:<7} {:>16} {:>16}\n",
                c.name,
                c.kind,
                show(c.steps as f64),
                show(c.particle_steps)
            );
        }
        text += &format!(
            "  estimated wall time: ≈ {} on this CPU ({} thread{}; rate: {}), ≈ {} on {} ({}); settle stages may end sooner\n",
            human(self.cpu.0),
            self.cores,
            if self.cores == 1 { "" } else { "s" },
            self.cpu.1,
            human(self.gpu.0),
            if self.gpus == 1 {
                "one GPU".to_string()
            } else {
                format!("{} GPUs, the points spread over them by cost", self.gpus)
            },
            self.gpu.1,
        );
        text
    }

    /// The price as `silo plan --json` gives it (the caller adds the plans).
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "experiment": self.experiment,
            "points": self.points,
            "cost": {
                "steps_max": self.steps,
                "particle_steps_max": self.particle_steps,
                "stages": self.stages.iter().map(|c| serde_json::json!({
                    "stage": c.name, "kind": c.kind, "steps": c.steps,
                    "particle_steps": c.particle_steps, "upper_bound": c.upper_bound,
                })).collect::<Vec<_>>(),
                "estimated_seconds": {
                    "cpu": self.cpu.0, "cpu_threads": self.cores, "cpu_rate_from": self.cpu.1,
                    "gpu": self.gpu.0, "gpus": self.gpus, "gpu_rate_from": self.gpu.1,
                },
            },
        })
    }
}

/// What `silo plan FILE` reports: the price of each experiment (text for people), and the
/// prices with the plans as JSON.
#[derive(Debug, Clone)]
pub struct PriceReport {
    /// Each experiment's [`Price::human`], in file order.
    pub human: String,
    /// `{"units": …, "experiments": [price + "plans"]}`.
    pub json: serde_json::Value,
}

/// Why [`price_file`] priced nothing.
#[derive(Debug, thiserror::Error)]
pub enum PriceError {
    /// The file has errors (each diagnostic rendered for a terminal).
    #[error("the file has errors")]
    Check(Vec<String>),
    /// `point` is not a point of the experiment.
    #[error("experiment `{experiment}` has {points} sweep points; --point {point} is out of range")]
    Point {
        /// The experiment.
        experiment: String,
        /// Its points.
        points: usize,
        /// The point asked for.
        point: usize,
    },
    /// No experiment (of that name) in the file.
    #[error("no experiment{} in {}", .name.as_ref().map(|x| format!(" named `{x}`")).unwrap_or_default(), .file.display())]
    NoExperiment {
        /// The file.
        file: PathBuf,
        /// The name asked for.
        name: Option<String>,
    },
}

/// Checks `file` (with `sets`) and prices its experiments (or `experiment`), all points or
/// `point`, as `silo plan` does.
pub fn price_file(
    file: &std::path::Path,
    sets: &[String],
    point: Option<usize>,
    experiment: Option<&str>,
    gpus: usize,
) -> Result<PriceReport, PriceError> {
    let out = silo_lang::check_with(&file.to_string_lossy(), &silo_lang::FsLoader, sets);
    if out.has_errors() {
        return Err(PriceError::Check(
            out.diagnostics
                .iter()
                .map(|d| out.sources.render_human(d))
                .collect(),
        ));
    }
    let mut exps = Vec::new();
    let mut human = String::new();
    for e in &out.experiments {
        if experiment.is_some_and(|x| x != e.name) {
            continue;
        }
        let plans: Vec<Plan> = match point {
            Some(k) => vec![e.plans.get(k).cloned().ok_or_else(|| PriceError::Point {
                experiment: e.name.clone(),
                points: e.plans.len(),
                point: k,
            })?],
            None => e.plans.clone(),
        };
        let price = Price::of(&e.name, e.plans.len(), &plans, gpus);
        human.push_str(&price.human());
        let mut j = price.json();
        j["plans"] = serde_json::json!(plans);
        exps.push(j);
    }
    if exps.is_empty() {
        return Err(PriceError::NoExperiment {
            file: file.to_path_buf(),
            name: experiment.map(String::from),
        });
    }
    Ok(PriceReport {
        human,
        json: serde_json::json!({"units": "CGS (cm, g, s; dyn, erg)", "experiments": exps}),
    })
}
