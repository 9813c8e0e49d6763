//! Benchmark of the CUDA backend (and the CPU one, for comparison): particle-steps per second
//! of a settled column, or of an ensemble of identical-size silos with different seeds.
//!
//!     gpu-bench --backend cuda --grains 64000 --width 80
//!     gpu-bench --backend cuda --grains 4000 --ensemble 64
//!
//! The columns are filled with the paper's protocol and settled (on the same backend) for
//! `--settle` simulated seconds, then timed over `--steps` steps after a warm-up, with a
//! device synchronisation at both ends. Prints one JSON line last.

use clap::Parser;
use silo_dem::{Backend, CpuBackend, Model, init};
use silo_plan::Plan;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// cpu or cuda.
    #[arg(long, default_value = "cuda")]
    backend: String,
    /// Grains per silo.
    #[arg(long, default_value_t = 4000)]
    grains: usize,
    /// Silo width [cm]; default 20·√(N/4000), at least 20.
    #[arg(long)]
    width: Option<f64>,
    /// Silos in the ensemble (cuda only).
    #[arg(long, default_value_t = 1)]
    ensemble: usize,
    /// Simulated settling time before timing [s].
    #[arg(long, default_value_t = 1.0)]
    settle: f64,
    /// Timed steps.
    #[arg(long, default_value_t = 10_000)]
    steps: u64,
    /// After settling one silo, place this many copies side by side in one silo `tile` times
    /// as wide (cuda only), relax it for `--relax` steps and time that: a settled very large
    /// system without simulating its whole fall.
    #[arg(long, default_value_t = 1)]
    tile: usize,
    /// After settling (and tiling), time an ensemble of this many copies of silo 0, each its own
    /// silo (cuda; with --ab and --state too): a sweep's ensemble of equal-size points.
    #[arg(long, default_value_t = 1)]
    copies: usize,
    /// Relaxation steps after tiling.
    #[arg(long, default_value_t = 20_000)]
    relax: u64,
    /// Also time one observation of every contact-resolved measurement (stress field, wall
    /// profile, wall contacts, ψ6) on silo 0: reduced on the GPU vs assembled on the host.
    #[arg(long)]
    observe: bool,
    /// After settling (and tiling), time the same state under each value of one environment
    /// variable read when an ensemble is built, alternated over three rounds, e.g.
    /// `--ab SILO_CUDA_COOP=0,1` or `--ab SILO_CUDA_BIN=every,due` (cuda, one silo), or of several
    /// set together, `--ab SILO_CUDA_HOIST+SILO_CUDA_PDL=0+0,auto+auto`: one JSON line per run;
    /// equal kinetic energies at the end mean the same trajectory.
    #[arg(long)]
    ab: Option<String>,
    /// Collect profiler data over the timed steps alone (cuda): for
    /// `ncu --profile-from-start off gpu-bench --profile ...`.
    #[arg(long)]
    profile: bool,
    /// The settled column (one silo, before tiling) is read from this JSON file if it exists,
    /// instead of settling; otherwise it is settled and written there. Two builds given the same
    /// file time the same state (equal kinetic energies at the end: the same trajectory).
    #[arg(long)]
    state: Option<std::path::PathBuf>,
    /// CPU threads (cpu only; 0 = all).
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a = Args::parse();
    let width = a
        .width
        .unwrap_or((20.0 * (a.grains as f64 / 4000.0).sqrt()).max(20.0));
    let plans: Vec<Plan> = (0..a.ensemble)
        .map(|k| {
            let mut p = Plan::paper(a.grains, 1 + k as u64);
            p.silo.width = width;
            p
        })
        .collect();
    let models: Vec<Model> = plans
        .iter()
        .map(Model::from_plan)
        .collect::<Result<_, _>>()?;
    let starts = plans
        .iter()
        .map(init::initial_snapshot)
        .collect::<Result<Vec<_>, _>>()?;
    if a.state.is_some() && (a.ensemble > 1 || a.backend != "cuda") {
        return Err(
            "--state holds one silo on cuda: leave out --ensemble and --backend cpu".into(),
        );
    }
    if a.ab.is_some() && (a.ensemble > 1 || a.backend != "cuda") {
        return Err("--ab times one silo on cuda: leave out --ensemble and --backend cpu".into());
    }
    // The model of one silo `tile` times as wide holding `grains` grains (tiling, --ab).
    let wide_model = |grains: usize| {
        let mut plan = plans[0].clone();
        plan.silo.width = width * a.tile as f64;
        plan.grains.count = grains;
        Model::from_plan(&plan)
    };
    let dt = models[0].dt;
    let settle_steps = (a.settle / dt).round() as u64;
    if a.copies == 0 {
        return Err("--copies 0: give at least 1 (the number of copies of silo 0 timed)".into());
    }
    if a.copies > 1 && a.ensemble > 1 {
        return Err(
            "--copies replaces the ensemble by copies of silo 0: leave out --ensemble".into(),
        );
    }
    let total = a.grains * a.ensemble * a.tile * a.copies;
    let t0 = Instant::now();
    let mut stepping = String::from("cpu");
    let (seconds, ke, device) = if a.backend == "cuda" {
        // The settled state of --state, when its file exists, replaces the fresh fill.
        let saved: Option<Vec<silo_dem::Snapshot>> = match &a.state {
            Some(path) if path.exists() => {
                let text = std::fs::read_to_string(path)?;
                let snap: silo_dem::Snapshot = serde_json::from_str(&text)
                    .map_err(|err| format!("{}: {err}", path.display()))?;
                eprintln!(
                    "state read from {} (t = {:.3} s): not settled again",
                    path.display(),
                    snap.time
                );
                Some(vec![snap])
            }
            _ => None,
        };
        let mut e = silo_cuda::CudaEnsemble::new(&models, saved.as_deref().unwrap_or(&starts))?;
        let saved = saved.is_some();
        eprintln!(
            "{}: {} silo(s) × {} grains, L = {width} cm, {} cells; stepping: {}; settling {} steps",
            e.device(),
            a.ensemble,
            a.grains,
            e.cells(),
            e.path(),
            if saved { 0 } else { settle_steps }
        );
        let chunk = 100_000;
        let mut done = if saved { settle_steps } else { 0 };
        while done < settle_steps {
            let k = chunk.min(settle_steps - done);
            e.advance(k)?;
            done += k;
            let o = e.observe(0, &Default::default())?;
            eprintln!(
                "  t = {:.3} s  KE[0] = {:.3e} erg  base[0] = {:.4e} dyn  ({:.1} s)",
                e.step() as f64 * dt,
                o.kinetic_energy,
                o.walls.base_normal,
                t0.elapsed().as_secs_f64()
            );
        }
        if let (Some(path), false) = (&a.state, saved) {
            std::fs::write(path, serde_json::to_string(&e.download(0)?)?)?;
            eprintln!("state written to {}", path.display());
        }
        if a.tile > 1 {
            let one = e.download(0)?;
            let mut tiled = one.clone();
            tiled.history = Default::default();
            let g = &mut tiled.grains;
            for k in 1..a.tile {
                let shift = k as f64 * width;
                g.x.extend(one.grains.x.iter().map(|x| x + shift));
                g.z.extend_from_slice(&one.grains.z);
                g.theta.extend_from_slice(&one.grains.theta);
                g.vx.extend_from_slice(&one.grains.vx);
                g.vz.extend_from_slice(&one.grains.vz);
                g.omega.extend_from_slice(&one.grains.omega);
                g.ax.extend_from_slice(&one.grains.ax);
                g.az.extend_from_slice(&one.grains.az);
                g.alpha.extend_from_slice(&one.grains.alpha);
                g.radius.extend_from_slice(&one.grains.radius);
                g.mass.extend_from_slice(&one.grains.mass);
                g.inertia.extend_from_slice(&one.grains.inertia);
            }
            let count = tiled.grains.len();
            let model = wide_model(count)?;
            drop(e);
            e = silo_cuda::CudaEnsemble::new(&[model], &[tiled])?;
            e.advance(a.relax)?;
            let o = e.observe(0, &Default::default())?;
            eprintln!(
                "tiled {} copies: {count} grains, L = {} cm; after {} relaxation steps KE = {:.3e} erg",
                a.tile, model.width, a.relax, o.kinetic_energy
            );
        }
        if a.copies > 1 {
            let one = e.download(0)?;
            let model = wide_model(one.grains.len())?;
            drop(e);
            e = silo_cuda::CudaEnsemble::new(&vec![model; a.copies], &vec![one; a.copies])?;
            eprintln!(
                "{} copies of silo 0 as an ensemble; stepping: {}",
                a.copies,
                e.path()
            );
        }
        if let Some(ab) = &a.ab {
            let (var, values) = ab.split_once('=').ok_or("--ab wants NAME=V1,V2,...")?;
            // NAME1+NAME2=A1+A2,B1+B2: several variables set together in each round.
            let names: Vec<&str> = var.split('+').collect();
            let settings = |v: &str| -> Result<Vec<(&str, String)>, String> {
                let vals: Vec<&str> = v.split('+').collect();
                if vals.len() != names.len() {
                    return Err(format!(
                        "--ab {ab}: {v} has {} values for {} variables",
                        vals.len(),
                        names.len()
                    ));
                }
                Ok(names
                    .iter()
                    .copied()
                    .zip(vals.iter().map(|x| x.to_string()))
                    .collect())
            };
            for v in values.split(',') {
                settings(v)?;
            }
            let snap = e.download(0)?;
            let model = wide_model(snap.grains.len())?;
            let models = vec![model; a.copies];
            let snaps = vec![snap; a.copies];
            drop(e);
            for round in 1..=3 {
                for v in values.split(',') {
                    for (name, value) in settings(v)? {
                        // SAFETY: single-threaded here; the variable is read by CudaEnsemble::new.
                        unsafe { std::env::set_var(name, value) };
                    }
                    let mut e = silo_cuda::CudaEnsemble::new(&models, &snaps)?;
                    e.advance(1000)?;
                    e.synchronize()?;
                    let t = Instant::now();
                    e.advance(a.steps)?;
                    e.synchronize()?;
                    let s = t.elapsed().as_secs_f64();
                    let ke = e.observe(0, &Default::default())?.kinetic_energy;
                    let n = snaps[0].grains.len() * a.copies;
                    eprintln!(
                        "ab {var}={v} round {round}: {n} grains, {} steps, {:.3} µs/step, {:.3e} particle-steps/s, KE {ke:e} erg; stepping: {}",
                        a.steps,
                        s / a.steps as f64 * 1e6,
                        n as f64 * a.steps as f64 / s,
                        e.path()
                    );
                    println!(
                        "{}",
                        serde_json::json!({
                            "ab": var, "value": v, "round": round, "device": e.device(), "grains": n, "silos": a.copies,
                            "steps": a.steps, "seconds": s, "us_per_step": s / a.steps as f64 * 1e6,
                            "particle_steps_per_second": n as f64 * a.steps as f64 / s,
                            "kinetic_energy_erg": ke, "stepping": e.path(),
                        })
                    );
                }
            }
            return Ok(());
        }
        stepping = e.path();
        e.advance(1000)?; // warm-up (the graph is captured on first use)
        e.synchronize()?;
        if a.profile {
            e.profiler(true)?;
        }
        let t = Instant::now();
        e.advance(a.steps)?;
        e.synchronize()?;
        let s = t.elapsed().as_secs_f64();
        if a.profile {
            e.profiler(false)?;
        }
        if a.observe {
            let req = silo_dem::ObserveRequest {
                stress: Some((20, silo_plan::StressAssignment::Branch)),
                wall_profile: Some(1.0),
                wall_contacts: true,
                psi6: true,
                contacts: false,
            };
            let time =
                |e: &mut silo_cuda::CudaEnsemble, host: bool| -> Result<f64, silo_dem::DemError> {
                    let mut best = f64::INFINITY;
                    for _ in 0..5 {
                        e.synchronize()?;
                        let t = Instant::now();
                        if host {
                            e.observe_host(0, &req)?;
                        } else {
                            e.observe(0, &req)?;
                        }
                        e.synchronize()?;
                        best = best.min(t.elapsed().as_secs_f64());
                    }
                    Ok(best)
                };
            let gpu_s = time(&mut e, false)?;
            let host_s = time(&mut e, true)?;
            let (same_stress, same_profile) = {
                let g = e.observe(0, &req)?;
                let h = e.observe_host(0, &req)?;
                (
                    g.stress == h.stress,
                    g.wall_profile == h.wall_profile && g.wall_contacts == h.wall_contacts,
                )
            };
            eprintln!(
                "observe (stress 20 across, wall profile, wall contacts, psi6) of silo 0: GPU {:.3} ms, host path {:.3} ms; stress bitwise equal: {same_stress}, profile/contacts: {same_profile}",
                gpu_s * 1e3,
                host_s * 1e3
            );
        }
        let mut ke = 0.0;
        for k in 0..e.silos() {
            ke += e.observe(k, &Default::default())?.kinetic_energy;
        }
        (s, ke, e.device().to_string())
    } else {
        let mut b = CpuBackend::new(models[0], &starts[0], a.threads)?;
        b.advance(settle_steps)?;
        b.advance(200)?;
        let t = Instant::now();
        b.advance(a.steps)?;
        let s = t.elapsed().as_secs_f64();
        (
            s,
            b.observe(&Default::default())?.kinetic_energy,
            b.device(),
        )
    };
    let rate = total as f64 * a.steps as f64 / seconds;
    eprintln!(
        "{total} grains ({} × {}), {} steps in {seconds:.3} s: {rate:.3e} particle-steps/s, {:.2} µs/step, KE {ke:.3e} erg",
        a.ensemble * a.copies,
        a.grains,
        a.steps,
        seconds / a.steps as f64 * 1e6
    );
    println!(
        "{}",
        serde_json::json!({
            "backend": a.backend, "device": device, "grains": total, "grains_per_silo": a.grains,
            "silos": a.ensemble * a.copies, "width_cm": width, "steps": a.steps, "seconds": seconds,
            "us_per_step": seconds / a.steps as f64 * 1e6, "particle_steps_per_second": rate,
            "kinetic_energy_erg": ke, "settle_s": a.settle, "tiled": a.tile, "stepping": stepping,
        })
    );
    Ok(())
}
