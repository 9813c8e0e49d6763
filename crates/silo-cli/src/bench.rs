//! `silo bench`: particle-steps per second of this machine, measured once and cached, so that
//! `silo plan` (and `silo submit`'s time limits) can price a run before it starts.
//!
//! The measurement: the paper's column (R = 0.5 ± 0.1 cm, μ = μ_w = 0.6, L = 20 cm), filled and
//! settled for `--settle` seconds on the CPU, then `--steps` steps timed after a warm-up on the
//! chosen backend. The result goes to `$XDG_CACHE_HOME/silo/bench.json` (else
//! `~/.cache/silo/bench.json`), one entry per backend, with the host it was measured on.

use serde::{Deserialize, Serialize};
use silo_dem::{Backend, CpuBackend, Model, init};
use silo_plan::Plan;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

pub use silo_plan::{CPU_RATE_PER_THREAD, GPU_RATE_ALONE, GPU_RATE_ENSEMBLE};

/// Options of `silo bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// cpu or cuda.
    #[arg(long, default_value = "cpu", value_parser = ["cpu", "cuda"])]
    pub backend: String,
    /// Grains in the column.
    #[arg(long, default_value_t = 2000)]
    pub grains: usize,
    /// CPU threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Simulated settling time before timing [s].
    #[arg(long, default_value_t = 0.3)]
    pub settle: f64,
    /// Timed steps.
    #[arg(long, default_value_t = 4000)]
    pub steps: u64,
    /// Measure, print, but do not write the cache.
    #[arg(long)]
    pub no_cache: bool,
}

/// One cached measurement.
#[derive(Serialize, Deserialize, Clone, Debug)]
pub struct Measured {
    pub backend: String,
    pub device: String,
    pub host: String,
    pub threads: usize,
    pub grains: usize,
    pub particle_steps_per_second: f64,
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

fn store(m: &Measured) -> Result<PathBuf, String> {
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

/// Estimated wall time [s] of `plans` on the CPU with `threads`, and on one GPU, with where
/// each rate came from.
pub fn estimate(plans: &[Plan], threads: usize) -> ((f64, String), (f64, String)) {
    let ps: Vec<f64> = plans
        .iter()
        .map(|p| crate::cost(std::slice::from_ref(p)).1)
        .collect();
    let total: f64 = ps.iter().sum();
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
    let (alone, src) = match cached("cuda") {
        Some(m) => (
            m.particle_steps_per_second,
            format!("`silo bench --backend cuda` on {}", m.device),
        ),
        None => (
            GPU_RATE_ALONE,
            "one H100, documented: 5e8 alone, 3.6e9 as an ensemble".to_string(),
        ),
    };
    let ensemble = GPU_RATE_ENSEMBLE.max(alone);
    let longest = ps.iter().cloned().fold(0.0, f64::max);
    let gpu = (total / ensemble).max(longest / alone);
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

pub fn bench_cmd(a: BenchArgs) -> ExitCode {
    match bench(&a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            errln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

fn bench(a: &BenchArgs) -> Result<(), String> {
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
    errln!(
        "settling {} grains for {} s ({settle_steps} steps) on the CPU…",
        a.grains,
        a.settle
    );
    let mut cpu = CpuBackend::new(model, &start, threads).map_err(|e| e.to_string())?;
    cpu.advance(settle_steps).map_err(|e| e.to_string())?;
    let settled = cpu.download().map_err(|e| e.to_string())?;
    let mut b: Box<dyn Backend> = match a.backend.as_str() {
        "cuda" => Box::new(
            silo_cuda::CudaBackend::new(model, &settled)
                .map_err(|e| format!("{e} (use --backend cpu to run without a GPU)"))?,
        ),
        _ => Box::new(cpu),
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
    errln!(
        "{} grains on {} ({threads} thread{}): {} steps in {secs:.3} s = {rate:.3e} particle-steps/s",
        a.grains,
        m.device,
        if threads == 1 { "" } else { "s" },
        a.steps
    );
    if !a.no_cache {
        let p = store(&m)?;
        errln!(
            "cached in {} (`silo plan` prices runs with it)",
            p.display()
        );
    }
    outln!("{}", serde_json::to_string(&m).unwrap_or_default());
    Ok(())
}
