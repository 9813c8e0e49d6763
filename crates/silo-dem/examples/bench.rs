//! Benchmark: particle-steps per second of a settled column on the CPU backend.
//!
//!     cargo run --release -p silo-dem --example bench -- --grains 4000 --threads 2
//!
//! The column is filled with the paper's protocol (R = 0.5 ± 0.1 cm, μ = μ_w = 0.6,
//! dt = t_coll/150) and settled first; the settled state is cached under
//! `target/silo-bench-cache/` so later runs time the same state without settling again.
//! Prints human-readable lines to stderr and, last, one JSON line to stdout.

use clap::Parser;
use silo_dem::{Backend, CpuBackend, Model, Snapshot, init};
use silo_plan::Plan;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Number of grains.
    #[arg(long, default_value_t = 4000)]
    grains: usize,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Timed steps.
    #[arg(long, default_value_t = 5000)]
    steps: u64,
    /// Silo width [cm]; default 20 up to 4 000 grains, else 20·√(N/4000).
    #[arg(long)]
    width: Option<f64>,
    /// Simulated settling time before timing [s].
    #[arg(long, default_value_t = 0.6)]
    settle: f64,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Do not read or write the settled-state cache.
    #[arg(long)]
    no_cache: bool,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a = Args::parse();
    let width = a.width.unwrap_or(if a.grains <= 4000 {
        20.0
    } else {
        20.0 * (a.grains as f64 / 4000.0).sqrt()
    });
    let mut plan = Plan::paper(a.grains, a.seed);
    plan.silo.width = width;
    let model = Model::from_plan(&plan)?;
    let cache =
        PathBuf::from(std::env::var("CARGO_TARGET_DIR").unwrap_or_else(|_| "target".into()))
            .join("silo-bench-cache")
            .join(format!(
                "settled-n{}-w{}-s{}-t{}.json",
                a.grains, width, a.seed, a.settle
            ));
    let settled: Snapshot = match std::fs::read(&cache).ok().filter(|_| !a.no_cache) {
        Some(bytes) => serde_json::from_slice(&bytes)?,
        None => {
            let mut b = CpuBackend::new(model, &init::initial_snapshot(&plan)?, 0)?;
            let steps = (a.settle / model.dt).round() as u64;
            eprintln!(
                "settling {} grains in a {width} cm silo for {} s ({steps} steps)...",
                a.grains, a.settle
            );
            let t = Instant::now();
            let chunk = 50_000;
            let mut done = 0;
            while done < steps {
                let n = chunk.min(steps - done);
                b.advance(n)?;
                done += n;
                let o = b.observe(&Default::default())?;
                eprintln!(
                    "  t = {:.3} s  KE = {:.3e} erg  base force = {:.4e} dyn  ({:.1} s)",
                    b.time(),
                    o.kinetic_energy,
                    o.walls.base_normal,
                    t.elapsed().as_secs_f64()
                );
            }
            let snap = b.download()?;
            if !a.no_cache {
                std::fs::create_dir_all(cache.parent().unwrap())?;
                std::fs::write(&cache, serde_json::to_vec(&snap)?)?;
            }
            snap
        }
    };
    let mut b = CpuBackend::new(model, &settled, a.threads)?;
    b.advance(200)?; // warm-up
    let t = Instant::now();
    b.advance(a.steps)?;
    let seconds = t.elapsed().as_secs_f64();
    let o = b.observe(&Default::default())?;
    let contacts = b.download()?.history.pairs.len();
    eprintln!(
        "mean list length {:.2}, sliding-history pairs {contacts}",
        b.mean_list_len()
    );
    let rate = a.grains as f64 * a.steps as f64 / seconds;
    eprintln!(
        "{} grains, L = {width} cm, {} on {}: {} steps in {seconds:.3} s = {rate:.3e} particle-steps/s (KE {:.2e} erg, {} list builds)",
        a.grains,
        b.name(),
        b.device(),
        a.steps,
        o.kinetic_energy,
        b.neighbor_builds()
    );
    println!(
        "{}",
        serde_json::json!({
            "backend": b.name(),
            "device": b.device(),
            "grains": a.grains,
            "width_cm": width,
            "threads": a.threads,
            "steps": a.steps,
            "seconds": seconds,
            "particle_steps_per_second": rate,
            "kinetic_energy_erg": o.kinetic_energy,
            "neighbor_builds": b.neighbor_builds(),
        })
    );
    Ok(())
}
